"""``evaluate(evalset, protocol)``: a protocol applied in four typed stages.

The stages read like the description of a protocol in ``docs/protocols.md``:

1. **pairs** (:func:`find_pairs` -> :class:`Pairs`): predictions and GTs grouped by
   (frame, category) and ordered (:mod:`~posebench.scoring.pairs`); every (prediction, GT) of a
   group is a candidate pair; the protocol computes each pair's IoU, rotation and translation
   error (:meth:`~posebench.protocols.base.Protocol.pair_values`).
2. **per-threshold matches** (:func:`match_pairs` -> :class:`Matches`): greedy matching
   (:mod:`~posebench.scoring.matching`) at every IoU threshold, then at every (degree, cm)
   threshold pair for each pose variant of the protocol's
   :class:`~posebench.protocols.base.Gating` (gated variants admit only the rows matched at the
   gate's IoU).
3. **per-category numbers** (:func:`category_numbers_of` -> :class:`CategoryNumbers`): AP,
   accuracy and recall per category and threshold (:mod:`~posebench.scoring.aggregate`).
4. **report**: :class:`Evaluation` (with counts, per-video numbers and notes), which
   :func:`posebench.scoring.report.to_json` turns into the JSON report.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

import numpy as np

from posebench.protocols.base import HEADLINE, PairValues, Protocol
from posebench.records import EvalSet
from posebench.scoring.aggregate import category_numbers, mean_over_categories
from posebench.scoring.fingerprint import predictions_fingerprint
from posebench.scoring.matching import PackedRows, greedy_match, greedy_match_grid
from posebench.scoring.pairs import Layout, build_layout

#: Below this many pairs no progress bar is shown even on a terminal.
PROGRESS_MIN_PAIRS = 2000

_KINDS = ("ap", "acc", "recall")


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
                               lay.gt_symmetric[lay.pair_gt],
                               progress=None if bar is None else bar.update)
    finally:
        if bar is not None:
            bar.close()
    timings["pair_values"] = time.perf_counter() - t0
    return Pairs(layout=lay, values=pv, gt_rank=lay.gt_rank[lay.pair_gt])


# ----- stage 2: per-threshold matches ------------------------------------------------------
@dataclass
class Gate:
    """The rows a gate admits: those matched by the IoU matching at the gate's threshold.

    Attributes (``M`` predictions, ``N`` GTs of the layout):
        pred: ``(M,)`` bool. gt: ``(N,)`` bool.
    """

    pred: np.ndarray
    gt: np.ndarray

    def admits_pairs(self, layout: Layout, pk: np.ndarray) -> np.ndarray:
        """``pk.shape`` bool: both the prediction and the GT of the pairs ``pk`` are admitted."""
        return self.pred[layout.pair_pred[pk]] & self.gt[layout.pair_gt[pk]]


@dataclass
class Matches:
    """Stage 2: the greedy matches at every threshold.

    Attributes (``Ti`` IoU thresholds, ``D`` x ``Cm`` pose thresholds, ``M`` predictions,
    ``N`` GTs):
        iou_tp: ``(Ti, M)`` bool, the prediction is matched at IoU threshold ``i``.
        iou_hit: ``(Ti, N)`` bool, the GT is matched at IoU threshold ``i``.
        gate: the rows matched at the gate's IoU threshold (:class:`Gate`).
        pose_tp: ``{variant: (D * Cm, M) bool}`` for each variant of
            ``protocol.gating.variants()`` (``"pose"``, and ``"pose_gated"`` where reported);
            thresholds in row-major (degree, cm) order; stored bit-packed
            (:class:`~posebench.scoring.matching.PackedRows`: index it by thresholds, or
            ``columns(predictions)``, or ``numpy.asarray`` for the whole matrix).
        gated: ``{variant: bool}``, whether the variant is gated (the same dict as
            ``protocol.gating.variants()``).
    """

    iou_tp: np.ndarray
    iou_hit: np.ndarray
    gate: Gate
    pose_tp: dict
    gated: dict

    def gate_of(self, variant: str) -> Gate | None:
        """The gate of a pose variant (``None`` when it is not gated)."""
        return self.gate if self.gated[variant] else None


def match_pairs(pairs: Pairs, proto: Protocol, *, timings: dict | None = None) -> Matches:
    """Stage 2: IoU matching at every IoU threshold, the gate, then pose matching at every
    (degree, cm) threshold pair for each pose variant of ``proto.gating``.

    ``timings`` (optional) receives the seconds of ``"match_iou"`` and ``"match_pose"``.
    """
    timings = {} if timings is None else timings
    lay, pv = pairs.layout, pairs.values
    t0 = time.perf_counter()
    thr_i = proto.iou_thresholds
    iou_tp, iou_hit = greedy_match(lay, proto.iou_pref(pv.iou, pairs.gt_rank),
                                   lambda pk: proto.iou_cond(pv.iou[pk], thr_i), len(thr_i))
    g = _thr_index(thr_i, proto.gating.iou)
    gate = Gate(pred=iou_tp[g], gt=iou_hit[g])
    timings["match_iou"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    pose_pref = proto.pose_pref(pv.deg, pv.cm, pairs.gt_rank)
    variants = proto.gating.variants()
    pose_tp = {}
    D, Cm = len(proto.degree_thresholds), len(proto.cm_thresholds)
    for name, gated in variants.items():
        factors = _pose_factors(pairs, proto, gate if gated else None)
        pose_tp[name] = greedy_match_grid(lay, pose_pref, factors, D, Cm, packed=True)
    timings["match_pose"] = time.perf_counter() - t0
    return Matches(iou_tp=iou_tp, iou_hit=iou_hit, gate=gate, pose_tp=pose_tp,
                   gated=dict(variants))


def _pose_factors(pairs: Pairs, proto: Protocol, gate: Gate | None):
    """``factors(pk) -> (deg_ok (D, *pk.shape), cm_ok (Cm, *pk.shape))`` bool for
    :func:`greedy_match_grid`: the protocol's pose condition (a product of a degree and a cm
    test), and (when ``gate`` is given) both rows of the pair admitted by the gate."""
    lay, pv = pairs.layout, pairs.values
    D, Cm = proto.degree_thresholds, proto.cm_thresholds

    def factors(pk):
        a, b = proto.pose_factors(pv.deg[pk], pv.cm[pk], D, Cm)
        if gate is not None:
            a = a & gate.admits_pairs(lay, pk)[None]
        return a, b

    return factors


# ----- stage 3: per-category numbers -------------------------------------------------------
@dataclass
class Numbers:
    """AP, accuracy and recall of one family of thresholds, per category (fractions in [0, 1],
    NaN = undefined).

    Attributes (``C`` categories, threshold grid shape ``G``: ``(Ti,)`` or ``(D, Cm)``):
        ap, acc, recall: ``(C, *G)`` float64.
        n_gt, n_pred: ``(C,)`` int64, the GTs and predictions counted.
    """

    ap: np.ndarray
    acc: np.ndarray
    recall: np.ndarray
    n_gt: np.ndarray
    n_pred: np.ndarray

    @staticmethod
    def empty(n_categories: int, grid: tuple) -> "Numbers":
        shape = (n_categories,) + tuple(grid)
        nan = [np.full(shape, np.nan) for _ in _KINDS]
        return Numbers(*nan, n_gt=np.zeros(n_categories, dtype=np.int64),
                       n_pred=np.zeros(n_categories, dtype=np.int64))

    def table(self) -> dict:
        """``{"ap", "acc", "recall"} -> (C, *G)`` (the layout of :class:`Evaluation`)."""
        return {"ap": self.ap, "acc": self.acc, "recall": self.recall}


@dataclass
class CategoryNumbers:
    """Stage 3: the numbers per category.

    Attributes:
        iou: :class:`Numbers` over the IoU thresholds, ``(C, Ti)``.
        pose: ``{variant: Numbers}`` over the pose thresholds, ``(C, D, Cm)``, one per
            variant of :attr:`Matches.pose_tp`.
    """

    iou: Numbers
    pose: dict


def counted_numbers(proto: Protocol, score: np.ndarray, tp: np.ndarray, ps: slice, gs: slice,
                    gate: Gate | None = None, pm: np.ndarray | None = None,
                    gm: np.ndarray | None = None) -> dict:
    """:func:`~posebench.scoring.aggregate.category_numbers` of one category's counted rows.

    Args:
        score: ``(M,)`` scores of all predictions (layout order); tp: ``(T, M)`` bool.
        ps, gs: the category's slices of the predictions and GTs.
        gate: only the rows the gate admits count (``None``: every row).
        pm, gm: optional bool masks over ``ps`` / ``gs`` (e.g. one video's rows).
    """
    if gate is not None:
        pm = gate.pred[ps] if pm is None else pm & gate.pred[ps]
        gm = gate.gt[gs] if gm is None else gm & gate.gt[gs]
    sc, t = score[ps], (tp.columns(ps) if isinstance(tp, PackedRows) else tp[:, ps])
    if pm is not None:
        sc, t = sc[pm], t[:, pm]
    n_gt = gs.stop - gs.start if gm is None else int(gm.sum())
    return category_numbers(proto, sc, t, n_gt)


def category_numbers_of(pairs: Pairs, matches: Matches, proto: Protocol) -> CategoryNumbers:
    """Stage 3: AP, accuracy and recall per category, for the IoU thresholds and each pose
    variant (a gated variant counts only the rows its gate admits)."""
    lay = pairs.layout
    C = len(lay.categories)
    grid_p = (len(proto.degree_thresholds), len(proto.cm_thresholds))
    iou = Numbers.empty(C, (len(proto.iou_thresholds),))
    pose = {name: Numbers.empty(C, grid_p) for name in matches.pose_tp}
    score = lay.pred.score
    tasks = [(c, name) for c in range(C) for name in (None, *matches.pose_tp)]

    def one(task):
        c, name = task
        ps, gs = lay.pred_slices[c], lay.gt_slices[c]
        if name is None:
            return counted_numbers(proto, score, matches.iou_tp, ps, gs)
        return counted_numbers(proto, score, matches.pose_tp[name], ps, gs, matches.gate_of(name))

    from posebench.parallel import map_ordered

    # each (category, family) is independent: over the cores for large inputs (the same
    # numbers for any job count; only the small results come back)
    results = (map_ordered(one, tasks) if lay.n_pred >= _PARALLEL_MIN_PREDICTIONS
               else [one(t) for t in tasks])
    for (c, name), r in zip(tasks, results):
        if name is None:
            _store(iou, c, r, None)
        else:
            _store(pose[name], c, r, grid_p)
    return CategoryNumbers(iou=iou, pose=pose)


#: From this many predictions on, the per-category numbers are computed over the cores.
_PARALLEL_MIN_PREDICTIONS = 2000


def _store(numbers: Numbers, c: int, r: dict, grid) -> None:
    for k in _KINDS:
        v = r[k]
        getattr(numbers, k)[c] = v if grid is None else v.reshape(grid)
    numbers.n_gt[c], numbers.n_pred[c] = r["n_gt"], r["n_pred"]


# ----- stage 4: the evaluation (input of the report) ---------------------------------------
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

    def mean(self, table: dict) -> dict:
        """``{key: mean over categories}`` of one of ``iou`` / ``pose`` / ``pose_gated``."""
        return {k: mean_over_categories(v) for k, v in table.items()}


def evaluate(evalset: EvalSet, protocol="exact", *, progress: bool = False,
             per_video: bool = True, jobs: int | None = 1) -> Evaluation:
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
        return _evaluate(evalset, proto, progress, per_video)


def _evaluate(evalset: EvalSet, proto: Protocol, progress: bool, per_video: bool) -> Evaluation:
    from posebench import parallel

    evalset = proto.prepare_evalset(evalset)
    timings: dict = {}
    # the fingerprint needs only the predictions: computed beside the scoring on another core
    fingerprint = parallel.Background(predictions_fingerprint, evalset.pred,
                                      inline=len(evalset.pred) < parallel.BACKGROUND_MIN_ROWS)
    pairs = find_pairs(evalset, proto, progress=progress, timings=timings)
    matches = match_pairs(pairs, proto, timings=timings)

    t0 = time.perf_counter()
    nums = category_numbers_of(pairs, matches, proto)
    timings["ap"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    videos = _per_video(proto, pairs.layout, matches) if per_video else None
    timings["per_video"] = time.perf_counter() - t0

    # per-prediction records (for bootstrap statistics) and summaries: posebench.statistics
    from posebench import statistics

    t0 = time.perf_counter()
    ev = _evaluation(evalset, proto, pairs.layout, nums, videos, timings, fingerprint.result())
    ev.records = statistics.records_of(pairs, matches, proto, evalset.dataset)
    ev.summaries = statistics.summaries_of(pairs, matches, proto, ev.iou["acc"], ev.pose["acc"])
    timings["records"] = time.perf_counter() - t0
    return ev


def _evaluation(evalset: EvalSet, proto: Protocol, lay: Layout, nums: CategoryNumbers,
                videos: dict | None, timings: dict, fingerprint: str) -> Evaluation:
    pose, gated = nums.pose["pose"], nums.pose.get("pose_gated")
    n = {"gt": nums.iou.n_gt, "pred": nums.iou.n_pred,
         "pose_gt": pose.n_gt, "pose_pred": pose.n_pred}
    if gated is not None:
        n["pose_gated_gt"], n["pose_gated_pred"] = gated.n_gt, gated.n_pred
    info = getattr(evalset, "info", None) or {}
    return Evaluation(protocol=proto, dataset=evalset.dataset, categories=lay.categories,
                      iou=nums.iou.table(), pose=pose.table(),
                      pose_gated=None if gated is None else gated.table(), n=n,
                      per_video=videos, counts=_counts(evalset, lay, n),
                      notes=[str(x) for x in info.get("notes", [])], timings=timings,
                      predictions_sha256=fingerprint, data=dict(info.get("data") or {}))


# ----- helpers -----------------------------------------------------------------------------
def _thr_index(grid: np.ndarray, value: float) -> int:
    hits = np.nonzero(np.isclose(grid, value, rtol=0, atol=1e-12))[0]
    if len(hits) == 0:
        raise ValueError(f"threshold {value} is not on the protocol's grid")
    return int(hits[0])


def _progress_bar(enabled: bool, total: int, desc: str):
    if not enabled or total < PROGRESS_MIN_PAIRS:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        return None
    return tqdm(total=total, desc=desc, unit="pair", file=sys.stderr, leave=False,
                disable=not sys.stderr.isatty())


def _video_ids(frames: list[str]) -> list[str] | None:
    """``<cat>/<obj>/<seq>`` per frame if every frame id looks like ``<cat>/<obj>/<seq>/<frame>``."""
    if not frames:
        return None
    out = []
    for f in frames:
        parts = str(f).split("/")
        if len(parts) != 4 or not all(parts):
            return None
        out.append("/".join(parts[:3]))
    return out


def _headline_indices(proto) -> dict:
    D, Cm = proto.degree_thresholds, proto.cm_thresholds
    out = {}
    for key, spec in HEADLINE.items():
        if spec[0] == "iou":
            out[key] = ("iou", _thr_index(proto.iou_thresholds, spec[1]))
        else:
            out[key] = ("pose", _thr_index(D, spec[1]) * len(Cm) + _thr_index(Cm, spec[2]))
    return out


def _per_video(proto, lay: Layout, matches: Matches) -> dict | None:
    """Headline AP and accuracy per video (the headline pose variant), or ``None`` when the
    frame ids are not Wild6D-style."""
    vids = _video_ids(lay.frames)
    if vids is None:
        return None
    names, frame_vid = np.unique(np.asarray(vids, dtype=object), return_inverse=True)
    heads = _headline_indices(proto)
    iou_keys = [k for k, (kind, _) in heads.items() if kind == "iou"]
    pose_keys = [k for k, (kind, _) in heads.items() if kind == "pose"]
    tp_iou = matches.iou_tp[[heads[k][1] for k in iou_keys]]
    tp_pose = matches.pose_tp["pose"][[heads[k][1] for k in pose_keys]]
    gate = matches.gate_of("pose")
    cat_index = {c: i for i, c in enumerate(lay.categories)}
    out = {}
    score = lay.pred.score
    for v, name in enumerate(names.tolist()):
        c = cat_index.get(name.split("/")[0])
        if c is None:
            continue
        ps, gs = lay.pred_slices[c], lay.gt_slices[c]
        pm = frame_vid[lay.pred_frame[ps]] == v
        gm = frame_vid[lay.gt_frame[gs]] == v
        ri = counted_numbers(proto, score, tp_iou, ps, gs, None, pm, gm)
        rp = counted_numbers(proto, score, tp_pose, ps, gs, gate, pm, gm)
        keys = iou_keys + pose_keys
        out[name] = {"category": lay.categories[c], "frames": int((frame_vid == v).sum()),
                     "gt": int(gm.sum()), "pred": int(pm.sum()),
                     "ap": dict(zip(keys, np.concatenate([ri["ap"], rp["ap"]]))),
                     "acc": dict(zip(keys, np.concatenate([ri["acc"], rp["acc"]])))}
    return out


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
