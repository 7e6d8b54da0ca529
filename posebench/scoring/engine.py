"""``evaluate(evalset, protocol)``: a protocol applied as one pipeline of typed stages.

The stages read like the description of a protocol in ``docs/protocols.md``; each lives in its
own module, which :func:`evaluate` enters once, in this order (none of them calls back here):

1. **pairs** (:func:`find_pairs` -> :class:`Pairs`, here): predictions and GTs grouped by
   (frame, category) and ordered (:mod:`~posebench.scoring.pairs`); every (prediction, GT) of a
   group is a candidate pair; the protocol computes each pair's IoU, rotation and translation
   error (:meth:`~posebench.protocols.base.Protocol.pair_values`).
2. **per-threshold matches** (:func:`~posebench.scoring.matching.match_pairs` ->
   :class:`~posebench.scoring.matching.Matches`): greedy matching at every IoU threshold, then
   at every (degree, cm) threshold pair for each pose variant of the protocol's
   :class:`~posebench.protocols.base.Gating` (gated variants admit only the rows matched at the
   gate's IoU).
3. **numbers** (:func:`~posebench.scoring.aggregate.numbers_of` ->
   :class:`~posebench.scoring.aggregate.CategoryNumbers`): AP, accuracy and recall per category
   and threshold, and the headline numbers per video.
4. **records** (:func:`~posebench.scoring.records.records_and_summaries`): the per-prediction
   records (what :mod:`posebench.statistics` resamples) and the summaries.
5. **report**: :class:`Evaluation` (with counts, notes and the fingerprint), which
   :func:`posebench.scoring.report.to_json` turns into the JSON report.

Threshold positions (the gate, the headline columns) have one definition,
:mod:`posebench.scoring.thresholds`. ``evaluate`` runs in this process unless the caller asks
for worker processes (``jobs=``).
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

import numpy as np

from posebench.protocols.base import PairValues, Protocol
from posebench.records import EvalSet
from posebench.scoring.aggregate import (  # noqa: F401 - stage 3, also reachable from here
    CategoryNumbers,
    Numbers,
    category_numbers_of,
    counted_numbers,
    mean_over_categories,
    numbers_of,
)
from posebench.scoring.fingerprint import predictions_fingerprint
from posebench.scoring.matching import Gate, Matches, match_pairs  # noqa: F401 - stage 2
from posebench.scoring.pairs import Layout, build_layout
from posebench.scoring.records import records_and_summaries

#: Below this many pairs no progress bar is shown even on a terminal.
PROGRESS_MIN_PAIRS = 2000


# ----- stage 1: pairs ----------------------------------------------------------------------
@dataclass
class Pairs:
    """Stage 1: the candidate pairs of one evaluation and their quantities.

    Attributes (``M`` predictions, ``N`` GTs, ``K`` pairs):
        layout: the sorted rows and the pairs (``layout.pair_pred``, ``layout.pair_gt``: ``(K,)``).
        values: the protocol's pair quantities, ``iou``, ``deg``, ``cm``: ``(K,)`` each.
        gt_rank: ``(K,)`` position of each pair's GT within its (frame, category) group.
    """

    layout: Layout
    values: PairValues
    gt_rank: np.ndarray


def find_pairs(evalset: EvalSet, proto: Protocol, *, progress: bool = False,
               timings: dict | None = None) -> Pairs:
    """Stage 1: group, order and pair the rows of ``evalset``; compute the pair quantities.

    ``timings`` (optional) receives the seconds of ``"layout"`` and ``"pair_values"``.
    """
    timings = {} if timings is None else timings
    t0 = time.perf_counter()
    lay = build_layout(evalset, proto)
    timings["layout"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    bar = _progress_bar(progress, lay.n_pairs, f"scoring ({proto.name})")
    try:
        pv = proto.pair_values(lay.pred, lay.gt, lay.pair_pred, lay.pair_gt,
                               lay.gt_symmetry[lay.pair_gt],
                               progress=None if bar is None else bar.update)
    finally:
        if bar is not None:
            bar.close()
    timings["pair_values"] = time.perf_counter() - t0
    return Pairs(layout=lay, values=pv, gt_rank=lay.gt_rank[lay.pair_gt])


# ----- stage 5: the evaluation (input of the report) ---------------------------------------
@dataclass
class Evaluation:
    """The numbers of one evaluation (fractions in [0, 1], NaN = undefined).

    Attributes (``C`` categories, ``Ti`` IoU thresholds, ``D`` x ``Cm`` pose thresholds):
        protocol: the :class:`~posebench.protocols.base.Protocol` used.
        dataset, categories: from the :class:`~posebench.records.EvalSet`.
        iou: ``{"ap", "acc", "recall"}`` -> ``(C, Ti)``.
        pose: ``{"ap", "acc", "recall"}`` -> ``(C, D, Cm)``.
        pose_gated: the same for the separately reported gated pose variant (``exact``),
            else ``None``.
        n: per category counts: ``{"gt", "pred", "pose_gt", "pose_pred"}`` -> ``(C,)``, and
            ``"pose_gated_gt"``, ``"pose_gated_pred"`` when ``pose_gated`` is set.
        per_video: ``{video: {...}}`` headline numbers per video (Wild6D-style ids), or ``None``.
        counts: the report's ``counts`` (see ``docs/protocols.md``).
        notes: the loader's notes (``EvalSet.info["notes"]``: what was ignored and why).
        timings: seconds per stage (not part of the report).
        predictions_sha256: content hash of the counted predictions
            (:func:`~posebench.scoring.fingerprint.predictions_fingerprint`).
        data: where the GT came from (``EvalSet.info["data"]``; :mod:`posebench.provenance`).
        pairs: the stage-1 :class:`Pairs` when :func:`evaluate` was asked to keep them
            (``keep_pairs=True``: for a failure breakdown of the same run), else ``None``.
    """

    protocol: object
    dataset: str
    categories: tuple
    iou: dict
    pose: dict
    pose_gated: dict | None
    n: dict
    per_video: dict | None
    counts: dict
    notes: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    predictions_sha256: str = ""
    data: dict = field(default_factory=dict)
    records: dict | None = None
    summaries: dict | None = None
    pairs: object = None

    def mean(self, table: dict) -> dict:
        """``{key: mean over categories}`` of one of ``iou`` / ``pose`` / ``pose_gated``."""
        return {k: mean_over_categories(v) for k, v in table.items()}


def evaluate(evalset: EvalSet, protocol="exact", *, progress: bool = False,
             per_video: bool = True, jobs: int | None = 1,
             keep_pairs: bool = False) -> Evaluation:
    """Score ``evalset`` under ``protocol`` (a name or a Protocol).

    Args:
        evalset: the GT, the predictions and the evaluation frames.
        protocol: ``"exact"`` (default), ``"nocs"``, ``"nocs-fixed"``, or a Protocol object.
        progress: show a tqdm bar on stderr for long runs (only when stderr is a terminal).
        per_video: compute the per-video breakdown when frame ids are Wild6D-style.
        jobs: worker processes this call may fork (:mod:`posebench.parallel`). ``1`` (the
            default): none, everything runs in this process. ``N > 1``: up to ``N`` forked
            workers for the pair values (IoU and errors, when there is more than one chunk of
            pairs), the per-category numbers (from 2,000 predictions on) and, beside the
            scoring, the predictions fingerprint (from 2,000 predictions on). ``0`` or ``None``:
            all the cores this process may use (``posebench score``'s default). The numbers do
            not depend on ``jobs``; only the time does.
        keep_pairs: keep the pair values in ``Evaluation.pairs`` (memory: a few arrays of the
            pairs' length), so that a failure breakdown of the same run does not compute them
            again (:func:`posebench.scoring.breakdown.breakdown_of`, ``pairs=``).

    Returns:
        :class:`Evaluation`.

    Example (a bottle predicted 1 cm off, built in memory; from files use
    :func:`posebench.datasets.load_eval_set`):
        >>> import numpy as np
        >>> from posebench.records import BoxTable, EvalSet
        >>> from posebench.scoring import evaluate
        >>> def box(t, score=1.0):
        ...     return BoxTable.from_poses(["scene_1/0000"], ["bottle"], np.eye(3)[None],
        ...                                np.array([t]), np.array([[0.1, 0.2, 0.1]]),
        ...                                score=np.array([score]))
        >>> evalset = EvalSet(dataset="real275", categories=("bottle",), frames=["scene_1/0000"],
        ...                   gt=box([0.0, 0.0, 1.0]), pred=box([0.01, 0.0, 1.0], 0.9))
        >>> ev = evaluate(evalset, "exact")
        >>> ev.protocol.name, ev.categories
        ('exact', ('bottle',))
        >>> iou50, iou95 = ev.iou["ap"][0, 50], ev.iou["ap"][0, 95]  # IoU 0.818: a hit at 0.5 only
        >>> float(iou50), float(iou95)
        (1.0, 0.0)
    """
    from posebench import parallel
    from posebench.protocols import get_protocol

    proto = get_protocol(protocol) if isinstance(protocol, str) else protocol
    with parallel.using_jobs(jobs):
        return _evaluate(evalset, proto, progress, per_video, keep_pairs)


def _evaluate(evalset: EvalSet, proto: Protocol, progress: bool, per_video: bool,
              keep_pairs: bool = False) -> Evaluation:
    """The pipeline (module docstring), in the job count :func:`evaluate` set."""
    from posebench import parallel

    evalset = proto.prepare_evalset(evalset)
    timings: dict = {}
    # the fingerprint needs only the predictions: computed beside the scoring on another core
    fingerprint = parallel.Background(predictions_fingerprint, evalset.pred,
                                      inline=len(evalset.pred) < parallel.BACKGROUND_MIN_ROWS)
    pairs = find_pairs(evalset, proto, progress=progress, timings=timings)
    matches = match_pairs(pairs, proto, timings=timings)
    nums = numbers_of(pairs, matches, proto, per_video=per_video, timings=timings)
    t0 = time.perf_counter()
    records, summaries = records_and_summaries(pairs, matches, nums, proto, evalset.dataset)
    timings["records"] = time.perf_counter() - t0
    ev = _evaluation(evalset, proto, pairs.layout, nums, timings, fingerprint.result())
    ev.records, ev.summaries = records, summaries
    if keep_pairs:
        ev.pairs = pairs
    return ev


def _evaluation(evalset: EvalSet, proto: Protocol, lay: Layout, nums: CategoryNumbers,
                timings: dict, fingerprint: str) -> Evaluation:
    pose, gated = nums.pose["pose"], nums.pose.get("pose_gated")
    n = {"gt": nums.iou.n_gt, "pred": nums.iou.n_pred,
         "pose_gt": pose.n_gt, "pose_pred": pose.n_pred}
    if gated is not None:
        n["pose_gated_gt"], n["pose_gated_pred"] = gated.n_gt, gated.n_pred
    info = getattr(evalset, "info", None) or {}
    return Evaluation(protocol=proto, dataset=evalset.dataset, categories=lay.categories,
                      iou=nums.iou.table(), pose=pose.table(),
                      pose_gated=None if gated is None else gated.table(), n=n,
                      per_video=nums.per_video, counts=_counts(evalset, lay, n),
                      notes=[str(x) for x in info.get("notes", [])], timings=timings,
                      predictions_sha256=fingerprint, data=dict(info.get("data") or {}))


# ----- helpers -----------------------------------------------------------------------------
def _progress_bar(enabled: bool, total: int, desc: str):
    if not enabled or total < PROGRESS_MIN_PAIRS:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        return None
    return tqdm(total=total, desc=desc, unit="pair", file=sys.stderr, leave=False,
                disable=not sys.stderr.isatty())


def _counts(evalset: EvalSet, lay: Layout, n: dict) -> dict:
    cats = lay.categories
    frames_with_gt = int(len(np.unique(lay.gt_frame))) if lay.n_gt else 0
    per_cat = {k: {c: int(v[i]) for i, c in enumerate(cats)} for k, v in n.items()}
    counts = {
        "frames": len(lay.frames),
        "frames_with_gt": frames_with_gt,
        "frames_without_gt": len(lay.frames) - frames_with_gt,
        "gt": {**per_cat["gt"], "total": int(n["gt"].sum())},
        "pred": {**per_cat["pred"], "total": int(n["pred"].sum())},
        "pose_gt": per_cat["pose_gt"],
        "pose_pred": per_cat["pose_pred"],
        "pairs": lay.n_pairs,
        **lay.counts,
        "input": dict(evalset.counts),
    }
    if "pose_gated_gt" in per_cat:
        counts["pose_gated_gt"] = per_cat["pose_gated_gt"]
        counts["pose_gated_pred"] = per_cat["pose_gated_pred"]
    return counts
