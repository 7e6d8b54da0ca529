"""Scoring: from an :class:`~posebench.records.EvalSet` to the numbers, under a named protocol.

One pipeline of typed stages, driven by :func:`~posebench.scoring.engine.evaluate`, each stage in
its own module and entered once (bop_toolkit style: matching kept apart from errors and from AP):

1. pairs (:class:`~posebench.scoring.engine.Pairs`): :mod:`~posebench.scoring.pairs` groups
   predictions and GTs by (image, category), orders them and enumerates the candidate pairs;
   the protocol (:mod:`posebench.protocols`) computes the pair quantities (IoU, errors);
2. per-threshold matches (:class:`~posebench.scoring.matching.Matches`):
   :mod:`~posebench.scoring.matching`, greedy matching vectorised over all thresholds, under
   the protocol's match conditions and gating;
3. numbers (:class:`~posebench.scoring.aggregate.CategoryNumbers`):
   :mod:`~posebench.scoring.aggregate`, AP / accuracy / recall per category, and per video;
4. records (:mod:`~posebench.scoring.records`): the per-prediction records that
   :mod:`posebench.statistics` resamples, and the summaries;
5. report (:class:`~posebench.scoring.engine.Evaluation`): :mod:`~posebench.scoring.report`,
   the JSON report and the printed table.

Threshold positions (the gate, the headline columns) are defined once in
:mod:`~posebench.scoring.thresholds`. Scoring runs in the calling process unless the caller
passes ``jobs=`` (:mod:`posebench.parallel`).

Typical use::

    from posebench.scoring import score
    report = score(evalset, "exact")        # JSON-ready dict, values in percent
"""
from __future__ import annotations

from posebench.scoring.engine import Evaluation, evaluate
from posebench.scoring.report import dumps, format_table, to_json


def score(evalset, protocol: str = "exact", *, meta: dict | None = None,
          progress: bool = False, per_video: bool = True, jobs: int | None = 1) -> dict:
    """Evaluate ``evalset`` under ``protocol`` and return the report dict (see ``to_json``);
    ``jobs`` as for :func:`~posebench.scoring.engine.evaluate` (default 1: no worker process)."""
    return to_json(evaluate(evalset, protocol, progress=progress, per_video=per_video,
                            jobs=jobs), meta=meta)


__all__ = ["Evaluation", "evaluate", "score", "to_json", "dumps", "format_table"]
