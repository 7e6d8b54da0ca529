"""``--jobs``: the pair values computed over worker processes give the same numbers as in one
process, for every protocol and job count (``posebench.parallel``)."""
from __future__ import annotations

import json

import pytest

from posebench import parallel
from posebench.protocols import base as protocols_base
from posebench.scoring import dumps, evaluate, to_json
from posebench.testing.workloads import real275_like_results
from test_scoring_reference import results_to_evalset


@pytest.fixture(scope="module")
def evalset():
    results, frames = real275_like_results(seed=3, n_images=40)
    return results_to_evalset(results, frame_ids=frames)


def _report(es, protocol):
    rep = to_json(evaluate(es, protocol, progress=False))
    return json.loads(dumps(rep))


@pytest.mark.parametrize("protocol", ["nocs", "exact"])
def test_any_job_count_gives_identical_numbers(evalset, protocol, monkeypatch):
    calls = []
    real_map = parallel.map_ordered

    def spy(fn, items):
        calls.append(len(items))
        return real_map(fn, items)

    monkeypatch.setattr(parallel, "map_ordered", spy)
    import posebench.protocols.exact as exact_mod
    import posebench.protocols._legacy as legacy_mod
    for mod in (exact_mod, legacy_mod):                 # small chunks: several per run
        if hasattr(mod, "_CHUNK"):
            monkeypatch.setattr(mod, "_CHUNK", 16)
    try:
        parallel.set_jobs(1)
        one = _report(evalset, protocol)
        parallel.set_jobs(3)
        three = _report(evalset, protocol)
    finally:
        parallel.set_jobs(1)
    assert calls and max(calls) > 3                     # the parallel path did run
    for d in (one, three):
        d.pop("timings", None)
    assert one == three


def test_set_jobs():
    try:
        assert parallel.set_jobs(0) == parallel.available_cores() >= 1
        assert parallel.set_jobs(2) == 2 == parallel.get_jobs()
        with pytest.raises(ValueError, match="jobs: expected a positive integer"):
            parallel.set_jobs(-1)
    finally:
        parallel.set_jobs(1)
    assert parallel.map_ordered(lambda x: x * x, [3, 1, 2]) == [9, 1, 4]


def test_map_ordered_over_processes_keeps_the_order():
    try:
        parallel.set_jobs(2)
        assert parallel.map_ordered(lambda x: x * 10, list(range(7))) == [0, 10, 20, 30, 40, 50,
                                                                          60]
    finally:
        parallel.set_jobs(1)
