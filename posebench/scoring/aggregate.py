"""From matches to numbers: AP, accuracy and recall per category and threshold (no matching).

All values here are fractions in [0, 1]; NaN marks an undefined value (e.g. the AP of a category
without GT, the accuracy of a category without predictions). The report turns them into percent
and NaN into ``null``.

Stage 3 of the scoring pipeline (:mod:`posebench.scoring.engine`) is :func:`numbers_of`: the
per-category numbers of the IoU thresholds and of every pose variant
(:func:`category_numbers_of`, over worker processes for large inputs when the caller asked for
jobs) and the per-video headline numbers (:func:`per_video_numbers`), as
:class:`CategoryNumbers`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from posebench.scoring.matching import PackedRows
from posebench.scoring.thresholds import headline_indices

_KINDS = ("ap", "acc", "recall")

#: From this many predictions on, the per-category numbers are computed over the worker
#: processes (when the job count is more than one: :mod:`posebench.parallel`).
PARALLEL_MIN_PREDICTIONS = 2000


#: Above this many thresholds, identical true-positive rows are evaluated once.
_DEDUP_MIN_ROWS = 32


def _ratio(num: np.ndarray, den) -> np.ndarray:
    num = np.asarray(num, dtype=np.float64)
    if den == 0:
        return np.full(num.shape, np.nan)
    return num / float(den)


def category_numbers(protocol, scores: np.ndarray, tp: np.ndarray, n_gt: int) -> dict:
    """AP, accuracy and recall of one category.

    Args:
        protocol: the protocol (its :meth:`average_precision` is used).
        scores: ``(M,)`` scores of the category's counted predictions, in matching order.
        tp: ``(T, M)`` bool, true positives per threshold.
        n_gt: number of counted GTs.

    Returns:
        ``{"ap": (T,), "acc": (T,), "recall": (T,), "n_pred": M, "n_gt": n_gt}``;
        ``acc`` is SPD's "Acc", TP / number of predictions; ``recall`` is TP / number of GTs.
    """
    tp = np.asarray(tp, dtype=bool)
    n_tp = tp.sum(axis=-1)
    scores = np.asarray(scores, dtype=np.float64)
    if tp.ndim == 2 and tp.shape[0] > _DEDUP_MIN_ROWS and tp.shape[1] > 0:
        # Many thresholds give the same true positives: compute each distinct row once.
        packed = np.ascontiguousarray(np.packbits(tp, axis=1))
        keys = packed.view(np.dtype((np.void, packed.shape[1]))).ravel()
        _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
        ap = np.asarray(protocol.average_precision(scores, tp[first], int(n_gt)),
                        dtype=np.float64)[inverse.ravel()]
    else:
        ap = protocol.average_precision(scores, tp, int(n_gt))
        ap = np.broadcast_to(np.asarray(ap, dtype=np.float64), n_tp.shape).copy()
    return {
        "ap": ap,
        "acc": _ratio(n_tp, tp.shape[-1]),
        "recall": _ratio(n_tp, n_gt),
        "n_pred": int(tp.shape[-1]),
        "n_gt": int(n_gt),
    }


def mean_over_categories(values: np.ndarray) -> np.ndarray:
    """Unweighted mean over axis 0 (the categories); NaN if any category is NaN (as the
    NOCS-lineage ``np.mean``); an empty category list gives NaN."""
    values = np.asarray(values, dtype=np.float64)
    if values.shape[0] == 0:
        return np.full(values.shape[1:], np.nan)
    return values.mean(axis=0)


# ----- stage 3 of the pipeline: per-category (and per-video) numbers ----------------------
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
        """``{"ap", "acc", "recall"} -> (C, *G)`` (the layout of
        :class:`~posebench.scoring.engine.Evaluation`)."""
        return {"ap": self.ap, "acc": self.acc, "recall": self.recall}


@dataclass
class CategoryNumbers:
    """Stage 3: the numbers per category (and per video).

    Attributes:
        iou: :class:`Numbers` over the IoU thresholds, ``(C, Ti)``.
        pose: ``{variant: Numbers}`` over the pose thresholds, ``(C, D, Cm)``, one per
            variant of :attr:`~posebench.scoring.matching.Matches.pose_tp`.
        per_video: :func:`per_video_numbers`, or ``None`` (not asked for, or frame ids that
            are not Wild6D-style).
    """

    iou: Numbers
    pose: dict
    per_video: dict | None = None


def numbers_of(pairs, matches, proto, *, per_video: bool = True,
               timings: dict | None = None) -> CategoryNumbers:
    """Stage 3: :func:`category_numbers_of`, and with ``per_video`` the
    :func:`per_video_numbers` of the headline thresholds.

    ``timings`` (optional) receives the seconds of ``"ap"`` and ``"per_video"``.
    """
    timings = {} if timings is None else timings
    t0 = time.perf_counter()
    nums = category_numbers_of(pairs, matches, proto)
    timings["ap"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    nums.per_video = per_video_numbers(proto, pairs.layout, matches) if per_video else None
    timings["per_video"] = time.perf_counter() - t0
    return nums


def counted_numbers(proto, score: np.ndarray, tp: np.ndarray, ps: slice, gs: slice,
                    gate=None, pm: np.ndarray | None = None,
                    gm: np.ndarray | None = None) -> dict:
    """:func:`category_numbers` of one category's counted rows.

    Args:
        score: ``(M,)`` scores of all predictions (layout order); tp: ``(T, M)`` bool.
        ps, gs: the category's slices of the predictions and GTs.
        gate: only the rows the gate (:class:`~posebench.scoring.matching.Gate`) admits count
            (``None``: every row).
        pm, gm: optional bool masks over ``ps`` / ``gs`` (e.g. one video's rows).
    """
    if gate is not None:
        pm = gate.pred[ps] if pm is None else pm & gate.pred[ps]
        gm = gate.gt[gs] if gm is None else gm & gate.gt[gs]
    n_gt = gs.stop - gs.start if gm is None else int(gm.sum())
    if isinstance(tp, PackedRows):  # never unpacked whole (packed_category_numbers)
        bits, sc = tp.bits[ps], score[ps]
        if pm is not None:
            bits, sc = bits[pm], sc[pm]
        return packed_category_numbers(proto, sc, bits, tp.n_rows, n_gt)
    sc, t = score[ps], tp[:, ps]
    if pm is not None:
        sc, t = sc[pm], t[:, pm]
    return category_numbers(proto, sc, t, n_gt)


#: Predictions unpacked at a time by :func:`packed_category_numbers` (a multiple of 8).
_PACKED_BLOCK = 1 << 15


def packed_category_numbers(protocol, scores: np.ndarray, bits: np.ndarray, n_rows: int,
                            n_gt: int) -> dict:
    """:func:`category_numbers` of the true positives ``bits (M, ceil(T / 8))``, bit-packed per
    prediction (:class:`~posebench.scoring.matching.PackedRows`, ``T = n_rows`` thresholds),
    without the ``(T, M)`` bool matrix: blocks of :data:`_PACKED_BLOCK` predictions are
    unpacked and packed again per threshold, which gives the very bytes
    :func:`category_numbers` compares to find the distinct rows; only those rows are unpacked.
    The same numbers as ``category_numbers(protocol, scores, PackedRows(bits, T).columns(...),
    n_gt)``."""
    M = bits.shape[0]
    if n_rows <= _DEDUP_MIN_ROWS or M == 0:
        tp = np.unpackbits(bits, axis=1, count=n_rows).view(bool).T
        return category_numbers(protocol, scores, tp, n_gt)
    by_row = np.empty((n_rows, (M + 7) // 8), dtype=np.uint8)
    for lo in range(0, M, _PACKED_BLOCK):
        block = np.unpackbits(bits[lo:lo + _PACKED_BLOCK], axis=1, count=n_rows).view(bool)
        by_row[:, lo // 8:(lo + len(block) + 7) // 8] = np.packbits(block.T, axis=1)
    n_tp = np.bitwise_count(by_row).sum(axis=1, dtype=np.int64)
    keys = by_row.view(np.dtype((np.void, by_row.shape[1]))).ravel()
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    distinct = np.unpackbits(by_row[first], axis=1, count=M).view(bool)
    ap = np.asarray(protocol.average_precision(np.asarray(scores, dtype=np.float64), distinct,
                                               int(n_gt)), dtype=np.float64)[inverse.ravel()]
    return {
        "ap": ap,
        "acc": _ratio(n_tp, M),
        "recall": _ratio(n_tp, n_gt),
        "n_pred": int(M),
        "n_gt": int(n_gt),
    }


def category_numbers_of(pairs, matches, proto) -> CategoryNumbers:
    """AP, accuracy and recall per category, for the IoU thresholds and each pose variant (a
    gated variant counts only the rows its gate admits)."""
    from posebench.parallel import get_jobs, map_ordered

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

    # each (category, family) is independent: over the worker processes for large inputs when
    # the caller asked for jobs (the same numbers for any job count; only the small results
    # come back)
    results = (map_ordered(one, tasks)
               if get_jobs() > 1 and lay.n_pred >= PARALLEL_MIN_PREDICTIONS
               else [one(t) for t in tasks])
    for (c, name), r in zip(tasks, results):
        if name is None:
            _store(iou, c, r, None)
        else:
            _store(pose[name], c, r, grid_p)
    return CategoryNumbers(iou=iou, pose=pose)


def _store(numbers: Numbers, c: int, r: dict, grid) -> None:
    for k in _KINDS:
        v = r[k]
        getattr(numbers, k)[c] = v if grid is None else v.reshape(grid)
    numbers.n_gt[c], numbers.n_pred[c] = r["n_gt"], r["n_pred"]


def video_ids(frames: list[str]) -> list[str] | None:
    """``<cat>/<obj>/<seq>`` per frame if every frame id looks like
    ``<cat>/<obj>/<seq>/<frame>``."""
    if not frames:
        return None
    out = []
    for f in frames:
        parts = str(f).split("/")
        if len(parts) != 4 or not all(parts):
            return None
        out.append("/".join(parts[:3]))
    return out


def per_video_numbers(proto, lay, matches) -> dict | None:
    """Headline AP and accuracy per video (the headline pose variant), or ``None`` when the
    frame ids are not Wild6D-style."""
    vids = video_ids(lay.frames)
    if vids is None:
        return None
    names, frame_vid = np.unique(np.asarray(vids, dtype=object), return_inverse=True)
    heads = headline_indices(proto)
    iou_keys = [k for k, (kind, _) in heads.items() if kind == "iou"]
    pose_keys = [k for k, (kind, _) in heads.items() if kind == "pose"]
    tp_iou = matches.iou_tp[[heads[k][1] for k in iou_keys]]
    tp_pose = matches.pose_tp["pose"][[heads[k][1] for k in pose_keys]]
    gate = matches.gate_of("pose")
    cat_index = {c: i for i, c in enumerate(lay.categories)}
    out = {}
    score = lay.pred.score
    n_frames = np.bincount(frame_vid.reshape(-1), minlength=len(names))
    rows = {}  # category -> its rows of each video (_video_rows)
    for v, name in enumerate(names.tolist()):
        c = cat_index.get(name.split("/")[0])
        if c is None:
            continue
        if c not in rows:
            rows[c] = _video_rows(lay, c, frame_vid, len(names), score, tp_iou, tp_pose, gate)
        cr = rows[c]
        # a video's rows, in layout order: what the mask frame_vid[...] == v selects
        pi = cr["p_order"][cr["p_bounds"][v]:cr["p_bounds"][v + 1]]
        gi = cr["g_order"][cr["g_bounds"][v]:cr["g_bounds"][v + 1]]
        ri = category_numbers(proto, cr["score"][pi], cr["iou"][:, pi], len(gi))
        pg = pi if cr["gate_p"] is None else pi[cr["gate_p"][pi]]
        n_gt_pose = len(gi) if cr["gate_g"] is None else int(cr["gate_g"][gi].sum())
        rp = category_numbers(proto, cr["score"][pg], cr["pose"][:, pg], n_gt_pose)
        keys = iou_keys + pose_keys
        out[name] = {"category": lay.categories[c], "frames": int(n_frames[v]),
                     "gt": len(gi), "pred": len(pi),
                     "ap": dict(zip(keys, np.concatenate([ri["ap"], rp["ap"]]))),
                     "acc": dict(zip(keys, np.concatenate([ri["acc"], rp["acc"]])))}
    return out


def _video_rows(lay, c: int, frame_vid: np.ndarray, n_videos: int, score, tp_iou, tp_pose,
                gate) -> dict:
    """Category ``c``'s rows grouped by video (stable: layout order within a video), so that
    each video's rows are one range instead of a mask over the category (which made the
    per-video numbers quadratic in the input)."""
    ps, gs = lay.pred_slices[c], lay.gt_slices[c]
    pv = frame_vid[lay.pred_frame[ps]]
    gv = frame_vid[lay.gt_frame[gs]]
    p_order = np.argsort(pv, kind="stable")
    g_order = np.argsort(gv, kind="stable")
    edges = np.arange(n_videos + 1)
    return {"score": score[ps], "iou": tp_iou[:, ps], "pose": tp_pose[:, ps],
            "p_order": p_order, "g_order": g_order,
            "p_bounds": np.searchsorted(pv[p_order], edges, side="left"),
            "g_bounds": np.searchsorted(gv[g_order], edges, side="left"),
            "gate_p": None if gate is None else gate.pred[ps],
            "gate_g": None if gate is None else gate.gt[gs]}
