"""Scoring: from an :class:`~posebench.records.EvalSet` to the numbers, under a named protocol.

Stages, one module each (bop_toolkit style: matching kept apart from errors and from AP):

- :mod:`~posebench.scoring.pairs`: group predictions and GTs by (image, category), order them,
  enumerate the candidate pairs;
- the protocol (:mod:`posebench.protocols`) computes the pair quantities (IoU, errors) and says
  which pairs may match at which threshold;
- :mod:`~posebench.scoring.matching`: greedy matching, vectorised over all thresholds;
- :mod:`~posebench.scoring.aggregate`: AP / accuracy / recall per category;
- :mod:`~posebench.scoring.report`: the JSON report and the printed table.

Typical use::

    from posebench.scoring import score
    report = score(evalset, "exact")        # JSON-ready dict, values in percent
"""
from __future__ import annotations

from posebench.scoring.engine import Scores, evaluate
from posebench.scoring.report import dumps, format_table, to_json


def score(evalset, protocol: str = "exact", *, meta: dict | None = None,
          progress: bool = False, per_video: bool = True) -> dict:
    """Evaluate ``evalset`` under ``protocol`` and return the report dict (see ``to_json``)."""
    return to_json(evaluate(evalset, protocol, progress=progress, per_video=per_video), meta=meta)


__all__ = ["Scores", "evaluate", "score", "to_json", "dumps", "format_table"]
