"""``evaluate(evalset, protocol)``: pairing -> pair quantities -> matching -> AP.

Each stage lives in its own module (:mod:`~posebench.scoring.pairs`,
:mod:`posebench.protocols` for the quantities, :mod:`~posebench.scoring.matching`,
:mod:`~posebench.scoring.aggregate`); this one wires them and times them.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

import numpy as np

from posebench.records import EvalSet
from posebench.protocols.base import HEADLINE
from posebench.scoring.aggregate import category_numbers, mean_over_categories
from posebench.scoring.fingerprint import predictions_fingerprint
from posebench.scoring.matching import greedy_match
from posebench.scoring.pairs import Layout, build_layout

#: Below this many pairs no progress bar is shown even on a terminal.
PROGRESS_MIN_PAIRS = 2000


@dataclass
class Scores:
    """The numbers of one evaluation (fractions in [0, 1], NaN = undefined).

    Attributes (``C`` categories, ``Ti`` IoU thresholds, ``D`` x ``Cm`` pose thresholds):
        protocol: the :class:`~posebench.protocols.base.Protocol` used.
        dataset, categories: from the :class:`~posebench.records.EvalSet`.
        iou: ``{"ap", "acc", "recall"}`` -> ``(C, Ti)``.
        pose: ``{"ap", "acc", "recall"}`` -> ``(C, D, Cm)``.
        pose_gated: the same for the gated pose variant (``exact`` only), else ``None``.
        n: per category counts: ``{"gt", "pred", "pose_gt", "pose_pred"}`` -> ``(C,)``, and
            ``"pose_gated_gt"``, ``"pose_gated_pred"`` when ``pose_gated`` is set.
        per_video: ``{video: {...}}`` headline numbers per video (Wild6D-style ids), or ``None``.
        counts: the report's ``counts`` (see ``docs/protocols.md``).
        notes: the loader's notes (``EvalSet.info["notes"]``: what was ignored and why).
        timings: seconds per stage (not part of the report).
        predictions_sha256: content hash of the counted predictions
            (:func:`~posebench.scoring.fingerprint.predictions_fingerprint`).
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

    def mean(self, table: dict) -> dict:
        """``{key: mean over categories}`` of one of ``iou`` / ``pose`` / ``pose_gated``."""
        return {k: mean_over_categories(v) for k, v in table.items()}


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


def evaluate(evalset: EvalSet, protocol="exact", *, progress: bool = False,
             per_video: bool = True) -> Scores:
    """Score ``evalset`` under ``protocol`` (a name or a Protocol).

    Args:
        evalset: the GT, the predictions and the evaluation frames.
        protocol: ``"exact"`` (default), ``"nocs"``, ``"nocs-fixed"``, or a Protocol object.
        progress: show a tqdm bar on stderr for long runs (only when stderr is a terminal).
        per_video: compute the per-video breakdown when frame ids are Wild6D-style.

    Returns:
        :class:`Scores`.
    """
    from posebench.protocols import get_protocol

    proto = get_protocol(protocol) if isinstance(protocol, str) else protocol
    timings = {}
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

    t0 = time.perf_counter()
    thr_i = proto.iou_thresholds
    gt_rank_p = lay.gt_rank[lay.pair_gt]
    tp_iou, hit_iou = greedy_match(
        lay, proto.iou_pref(pv.iou, gt_rank_p),
        lambda pk: proto.iou_cond(pv.iou[pk], thr_i), len(thr_i))
    gi = _thr_index(thr_i, proto.gate_iou)
    gate_pred, gate_gt = tp_iou[gi], hit_iou[gi]
    timings["match_iou"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    D, Cm = proto.degree_thresholds, proto.cm_thresholds
    n_pose = len(D) * len(Cm)
    pose_pref = proto.pose_pref(pv.deg, pv.cm, gt_rank_p)

    def pose_cond(pk, gated=False):
        a, b = proto.pose_factors(pv.deg[pk], pv.cm[pk], D, Cm)
        if gated:
            a &= (gate_pred[lay.pair_pred[pk]] & gate_gt[lay.pair_gt[pk]])[None]
        return (a[:, None] & b[None, :]).reshape((n_pose,) + np.shape(pk))

    def gated_pose_cond(pk):
        return pose_cond(pk, gated=True)

    tp_pose, _ = greedy_match(lay, pose_pref, gated_pose_cond if proto.gate_pose else pose_cond,
                              n_pose)
    tp_pose_g = None
    if proto.report_gated and not proto.gate_pose:
        tp_pose_g, _ = greedy_match(lay, pose_pref, gated_pose_cond, n_pose)
    timings["match_pose"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    C = len(lay.categories)
    shape_i, shape_p = (C, len(thr_i)), (C, len(D), len(Cm))

    def empty(shape):
        return {k: np.full(shape, np.nan) for k in ("ap", "acc", "recall")}

    iou, pose = empty(shape_i), empty(shape_p)
    pose_g = empty(shape_p) if tp_pose_g is not None else None
    n = {k: np.zeros(C, dtype=np.int64) for k in ("gt", "pred", "pose_gt", "pose_pred")}
    if pose_g is not None:
        n["pose_gated_gt"] = np.zeros(C, dtype=np.int64)
        n["pose_gated_pred"] = np.zeros(C, dtype=np.int64)
    score = lay.pred.score
    for c in range(C):
        ps, gs = lay.pred_slices[c], lay.gt_slices[c]
        n_gt = gs.stop - gs.start
        r = category_numbers(proto, score[ps], tp_iou[:, ps], n_gt)
        for k in iou:
            iou[k][c] = r[k]
        n["gt"][c], n["pred"][c] = n_gt, r["n_pred"]

        def pose_numbers(tp, gated):
            if gated:
                m = gate_pred[ps]
                return category_numbers(proto, score[ps][m], tp[:, ps][:, m],
                                        int(gate_gt[gs].sum()))
            return category_numbers(proto, score[ps], tp[:, ps], n_gt)

        r = pose_numbers(tp_pose, proto.gate_pose)
        for k in pose:
            pose[k][c] = r[k].reshape(len(D), len(Cm))
        n["pose_gt"][c], n["pose_pred"][c] = r["n_gt"], r["n_pred"]
        if pose_g is not None:
            r = pose_numbers(tp_pose_g, True)
            for k in pose_g:
                pose_g[k][c] = r[k].reshape(len(D), len(Cm))
            n["pose_gated_gt"][c], n["pose_gated_pred"][c] = r["n_gt"], r["n_pred"]
    timings["ap"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    videos = None
    if per_video:
        videos = _per_video(proto, lay, tp_iou, tp_pose, gate_pred, gate_gt)
    timings["per_video"] = time.perf_counter() - t0

    counts = _counts(evalset, lay, n)
    info = getattr(evalset, "info", None) or {}
    notes = [str(x) for x in info.get("notes", [])]
    return Scores(protocol=proto, dataset=evalset.dataset, categories=lay.categories,
                  iou=iou, pose=pose, pose_gated=pose_g, n=n, per_video=videos,
                  counts=counts, notes=notes, timings=timings,
                  predictions_sha256=predictions_fingerprint(evalset.pred))


def _headline_indices(proto) -> dict:
    D, Cm = proto.degree_thresholds, proto.cm_thresholds
    out = {}
    for key, spec in HEADLINE.items():
        if spec[0] == "iou":
            out[key] = ("iou", _thr_index(proto.iou_thresholds, spec[1]))
        else:
            out[key] = ("pose", _thr_index(D, spec[1]) * len(Cm) + _thr_index(Cm, spec[2]))
    return out


def _per_video(proto, lay: Layout, tp_iou, tp_pose, gate_pred, gate_gt) -> dict | None:
    vids = _video_ids(lay.frames)
    if vids is None:
        return None
    names, frame_vid = np.unique(np.asarray(vids, dtype=object), return_inverse=True)
    heads = _headline_indices(proto)
    iou_rows = [i for kind, i in heads.values() if kind == "iou"]
    pose_rows = [i for kind, i in heads.values() if kind == "pose"]
    iou_keys = [k for k, (kind, _) in heads.items() if kind == "iou"]
    pose_keys = [k for k, (kind, _) in heads.items() if kind == "pose"]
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
        n_gt = int(gm.sum())
        sc = score[ps][pm]
        entry = {"category": lay.categories[c], "frames": int((frame_vid == v).sum()),
                 "gt": n_gt, "pred": int(pm.sum())}
        ri = category_numbers(proto, sc, tp_iou[iou_rows][:, ps][:, pm], n_gt)
        if proto.gate_pose:
            pm2 = pm & gate_pred[ps]
            rp = category_numbers(proto, score[ps][pm2], tp_pose[pose_rows][:, ps][:, pm2],
                                  int((gm & gate_gt[gs]).sum()))
        else:
            rp = category_numbers(proto, sc, tp_pose[pose_rows][:, ps][:, pm], n_gt)
        entry["ap"] = dict(zip(iou_keys + pose_keys, np.concatenate([ri["ap"], rp["ap"]])))
        entry["acc"] = dict(zip(iou_keys + pose_keys, np.concatenate([ri["acc"], rp["acc"]])))
        out[name] = entry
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
