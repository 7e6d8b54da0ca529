"""Speed benchmarks: each prints a figure and a ratio against a baseline measured in the same run.

Run them as modules from the repository root, e.g. ``.venv/bin/python -m benchmarks.bench_iou``
(``make bench`` runs them all). Workloads come from :mod:`posebench.testing.workloads`, the same
generators the tests use; the slow readable references that serve as baselines are imported from
the tests (``tests.test_scoring_reference``, ``tests.test_synth_reference``), which is why the
repository root must be the working directory.
"""
