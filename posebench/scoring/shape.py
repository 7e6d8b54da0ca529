"""Shape metrics of the matched (prediction, GT) pairs (``posebench score --shape``).

The pairs are the protocol's own: the greedy IoU matching at the protocol's gate threshold
(``protocol.gating.iou``, 0.1 for every built-in protocol), with the protocol's IoU, match
condition, preference order and prediction order (:func:`gate_matches`; it reproduces the
engine's gate exactly, which a test checks). For every matched pair whose prediction carries a
shape (the ``shape`` column, :mod:`posebench.shapes`) and whose GT has a model
(:class:`posebench.shapes.GTShapes`):

=========================  ======================================================================
``chamfer_nocs_x1e3``      Table 8's CD: both shapes NOCS-normalised (the GT by its model's box
                           diagonal, the prediction by its own centred box ``2 max |p|``),
                           squared distances, sum of the two means, x 1e3
                           (:func:`metrics.shape.chamfer_nocs_x1e3`)
``chamfer_l2_cm``          metric, object frame: ``(mean d_P + mean d_G) / 2`` in cm
                           (cpas-toolbox's ``symmetric_chamfer``, in cm)
``accuracy_1cm``,          metric, object frame, threshold 1 cm: fraction of predicted points
``completeness_1cm``,      within 1 cm of the GT, of GT points within 1 cm of the prediction,
``fscore_1cm``             their harmonic mean (percent)
``fscore_posed_1cm``       the same F-score with both shapes mapped to the camera by their own
                           pose (cpas-toolbox's joint-metric F-score; pose errors lower it)
=========================  ======================================================================

Per category: the mean over the pairs scored (and how many). Joint pose-and-shape accuracy
(cpas-toolbox ``correct_thresh``): ``10deg2cm_f60`` and ``5deg1cm_f80``, the percentage of the
category's GT objects whose matched prediction is within the rotation / translation thresholds
(the protocol's errors, symmetry included) **and** has ``fscore_posed_1cm >= 60 / 80 %``; an
unmatched GT or a matched prediction without a shape counts as wrong. The mean over categories
is ``null`` when a category has no value (as for AP).
"""
from __future__ import annotations

import math

import numpy as np

from posebench.errors import PosebenchError

__all__ = ["SHAPE_METRICS", "JOINT_METRICS", "gate_matches", "score_shapes", "format_shape_table",
           "format_methods_shape_table"]

#: Shape metric keys of the score file, in table order, with their unit.
SHAPE_METRICS = {
    "chamfer_nocs_x1e3": "x1e-3, NOCS units squared (Shape-Prior lineage, RePoNet Table 8)",
    "chamfer_l2_cm": "cm, metric object frame, unsquared mean of the two directions",
    "accuracy_1cm": "percent of predicted points within 1 cm of the GT (object frame)",
    "completeness_1cm": "percent of GT points within 1 cm of the prediction (object frame)",
    "fscore_1cm": "percent, F-score at 1 cm (object frame)",
    "fscore_posed_1cm": "percent, F-score at 1 cm with both shapes posed (camera frame)",
}
#: Joint pose-and-shape accuracies: key -> (degrees, cm, minimal posed F-score).
JOINT_METRICS = {"10deg2cm_f60": (10.0, 2.0, 0.6), "5deg1cm_f80": (5.0, 1.0, 0.8)}
_FS_TAU_M = 0.01


def gate_matches(pairs, proto) -> tuple[np.ndarray, np.ndarray]:
    """The (prediction, GT) pairs matched by the protocol's IoU matching at its gate threshold.

    Args:
        pairs: :class:`posebench.scoring.engine.Pairs` (from ``find_pairs``).
        proto: the protocol.

    Returns:
        ``(pred_idx (P,), gt_idx (P,))`` int64 row indices into ``pairs.layout.pred`` / ``gt``,
        sorted by prediction.
    """
    lay, pv = pairs.layout, pairs.values
    if lay.n_pairs == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    thr = np.array([proto.gating.iou], dtype=np.float64)
    ok = np.asarray(proto.iou_cond(pv.iou, thr))[0]
    order = np.lexsort(tuple(proto.iou_pref(pv.iou, pairs.gt_rank)) + (lay.pair_pred,))
    taken = np.zeros(lay.n_gt, dtype=bool)
    out_p, out_g = [], []
    pair_pred, pair_gt = lay.pair_pred[order], lay.pair_gt[order]
    ok = ok[order]
    # layout order is matching order within each (frame, category) group; groups never share GTs
    bounds = np.flatnonzero(np.diff(pair_pred)) + 1
    starts = np.concatenate([[0], bounds])
    ends = np.concatenate([bounds, [len(order)]])
    for s, e in zip(starts.tolist(), ends.tolist()):
        for k in range(s, e):
            g = pair_gt[k]
            if ok[k] and not taken[g]:
                taken[g] = True
                out_p.append(pair_pred[k])
                out_g.append(g)
                break
    return np.asarray(out_p, dtype=np.int64), np.asarray(out_g, dtype=np.int64)


def score_shapes(evalset, protocol="exact", *, gt_samples: int | None = None, seed: int = 0,
                 pairs=None) -> dict:
    """Shape metrics of ``evalset`` under ``protocol`` (a name or a Protocol).

    Args:
        evalset: the :class:`~posebench.records.EvalSet` (CSV predictions with a ``shape``
            column; GT shapes from ``evalset.info["data_root"]``).
        gt_samples: points sampled per GT model (default
            :data:`posebench.shapes.DEFAULT_SAMPLES`); also the number sampled from a
            predicted mesh.
        seed: sampling seed.
        pairs: precomputed ``find_pairs(evalset, protocol)`` (optional).

    Returns:
        The score file's ``shape`` entry: ``{"available", "reason", "protocol", "gate_iou",
        "variants", "metrics": {cat: {...}, "mean": {...}}, "counts": {...}, "notes"}``
        (metric values as documented in the module docstring; ``null`` = undefined).
    """
    from metrics.shape import (
        chamfer_from_distances,
        fscore_from_distances,
        nearest_distances,
        nocs_normalize,
        pose_shape_correct,
    )
    from posebench.protocols import get_protocol
    from posebench.scoring.engine import find_pairs
    from posebench.shapes import DEFAULT_SAMPLES, GTShapes, prediction_shape_paths, \
        read_shape_points

    proto = get_protocol(protocol) if isinstance(protocol, str) else protocol
    n_samples = DEFAULT_SAMPLES if gt_samples is None else int(gt_samples)
    if n_samples < 1:
        raise PosebenchError(f"--shape-samples must be >= 1, got {n_samples}")
    info = getattr(evalset, "info", None) or {}
    gts = GTShapes(evalset.dataset, info.get("data_root"), n_samples=n_samples, seed=seed)
    out = {"available": gts.available, "reason": gts.reason or None, "protocol": proto.name,
           "protocol_version": proto.version, "gate_iou": float(proto.gating.iou),
           "gt_samples": n_samples, "variants": dict(SHAPE_METRICS),
           "joint": {k: {"deg": d, "cm": c, "fscore_posed_1cm_min": f}
                     for k, (d, c, f) in JOINT_METRICS.items()},
           "metrics": {}, "counts": {}, "notes": []}
    cats = tuple(evalset.categories)
    keys = list(SHAPE_METRICS) + list(JOINT_METRICS)
    if not gts.available:
        out["metrics"] = {c: {k: None for k in keys} for c in cats + ("mean",)}
        return out

    if pairs is None:
        pairs = find_pairs(proto.prepare_evalset(evalset), proto)
    lay = pairs.layout
    pi, gi = gate_matches(pairs, proto)
    paths = prediction_shape_paths(lay.pred)
    pair_of = {}
    if lay.n_pairs:
        pair_of = {(int(p), int(g)): k for k, (p, g) in
                   enumerate(zip(lay.pair_pred.tolist(), lay.pair_gt.tolist()))}

    pred_cache: dict = {}
    per = {c: {k: [] for k in SHAPE_METRICS} for c in range(len(cats))}
    joint_ok = {k: np.zeros(lay.n_gt, dtype=bool) for k in JOINT_METRICS}
    n_no_shape = 0
    for p, g in zip(pi.tolist(), gi.tolist()):
        path = paths[p]
        if not path:
            n_no_shape += 1
            continue
        if path not in pred_cache:
            pred_cache[path] = read_shape_points(path, source=lay.pred.source[p],
                                                 n_samples=n_samples, seed=seed)
        P = pred_cache[path]
        G_nocs, G = gts.points(lay.gt, g)
        c = int(lay.gt_cat[g])
        P_nocs = nocs_normalize(P)
        dP, dG = nearest_distances(P_nocs, G_nocs)
        cd = 1e3 * float(chamfer_from_distances(dP, dG, squared=True, reduction="sum"))
        dP, dG = nearest_distances(P, G)
        l2 = 100.0 * float(chamfer_from_distances(dP, dG, squared=False, reduction="mean"))
        acc, comp, fs = fscore_from_distances(dP, dG, _FS_TAU_M)
        Pc = P @ lay.pred.R[p].T + lay.pred.t[p]
        Gc = G @ lay.gt.R[g].T + lay.gt.t[g]
        fpos = float(fscore_from_distances(*nearest_distances(Pc, Gc), _FS_TAU_M)[2])
        vals = {"chamfer_nocs_x1e3": cd, "chamfer_l2_cm": l2, "accuracy_1cm": 100 * acc,
                "completeness_1cm": 100 * comp, "fscore_1cm": 100 * fs,
                "fscore_posed_1cm": 100 * fpos}
        for k, v in vals.items():
            per[c][k].append(float(v))
        k_pair = pair_of[(p, g)]
        deg, cm = float(pairs.values.deg[k_pair]), float(pairs.values.cm[k_pair])
        for k, (d, cmt, f) in JOINT_METRICS.items():
            joint_ok[k][g] = bool(pose_shape_correct(deg, cm, fpos, d, cmt, f))

    metrics: dict = {}
    n_scored = {}
    for c, cat in enumerate(cats):
        vals = {k: (float(np.mean(v)) if v else None) for k, v in per[c].items()}
        gs = lay.gt_slices[c]
        n_gt = gs.stop - gs.start
        for k in JOINT_METRICS:
            vals[k] = 100.0 * float(joint_ok[k][gs].sum()) / n_gt if n_gt else None
        metrics[cat] = vals
        n_scored[cat] = len(per[c]["chamfer_nocs_x1e3"])
    mean = {}
    for k in keys:
        col = [metrics[c][k] for c in cats]
        mean[k] = (None if (not col or any(v is None for v in col))
                   else float(np.mean(col)))
    metrics["mean"] = mean
    out["metrics"] = metrics
    out["counts"] = {
        "pairs_matched": int(len(pi)),
        "pairs_scored": {**n_scored, "total": int(sum(n_scored.values()))},
        "pairs_without_pred_shape": int(n_no_shape),
        "pred_with_shape": int(sum(1 for x in paths if x)),
        "pred": int(lay.n_pred),
        "gt": int(lay.n_gt),
    }
    out["notes"] = list(gts.notes)
    if n_no_shape:
        out["notes"].append(f"{n_no_shape} matched prediction(s) carry no shape: not in the "
                            "shape means, wrong in the joint accuracies")
    return out


def format_shape_table(shape: dict, title: str | None = None) -> str:
    """A markdown table of a ``shape`` entry: one row per category and the mean."""
    if not shape.get("available", False):
        return f"shape metrics: not computed ({shape.get('reason')})"
    heads = {"chamfer_nocs_x1e3": "CD x1e3 (NOCS)", "chamfer_l2_cm": "CD-L2 cm",
             "fscore_1cm": "F@1cm", "fscore_posed_1cm": "F@1cm posed",
             "10deg2cm_f60": "10°2cm F≥.6", "5deg1cm_f80": "5°1cm F≥.8"}
    lines = []
    if title:
        lines += [title, ""]
    lines.append("| Category | pairs | " + " | ".join(heads.values()) + " |")
    lines.append("|:---|---:|" + "---:|" * len(heads))
    scored = shape.get("counts", {}).get("pairs_scored", {})
    for cat, vals in shape["metrics"].items():
        n = scored.get("total" if cat == "mean" else cat, "")
        cells = []
        for k in heads:
            v = vals.get(k)
            cells.append("–" if v is None or (isinstance(v, float) and math.isnan(v))
                         else f"{v:.2f}" if k.startswith("chamfer") else f"{v:.1f}")
        lines.append(f"| {cat} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def format_methods_shape_table(entries, protocol: str = "") -> str:
    """A markdown table with one row per method: ``entries`` is ``[(method, shape entry)]``
    (the ``shape`` of each score file); columns the mean over categories of the Chamfer
    distances, F-scores and joint accuracies; ``–`` where a method has no shapes."""
    heads = {"chamfer_nocs_x1e3": "CD x1e3 (NOCS)", "chamfer_l2_cm": "CD-L2 cm",
             "fscore_1cm": "F@1cm", "fscore_posed_1cm": "F@1cm posed",
             "10deg2cm_f60": "10°2cm F≥.6", "5deg1cm_f80": "5°1cm F≥.8"}
    lines = ["| Method | shapes | " + " | ".join(heads.values()) + " |",
             "|:---|---:|" + "---:|" * len(heads)]
    for method, sh in entries:
        if not sh.get("available", False):
            lines.append(f"| {method} | – | " + " | ".join("–" for _ in heads) + " |")
            continue
        n = sh.get("counts", {}).get("pairs_scored", {}).get("total", 0)
        mean = sh["metrics"].get("mean", {})
        cells = []
        for k in heads:
            v = mean.get(k)
            if v is None or (n == 0 and not k[0].isdigit()):
                cells.append("–")
            else:
                cells.append(f"{v:.2f}" if k.startswith("chamfer") else f"{v:.1f}")
        lines.append(f"| {method} | {n} | " + " | ".join(cells) + " |")
    first = next((sh for _, sh in entries if sh.get("available")), {})
    gate = first.get("gate_iou", 0.1)
    lines += ["", f"Shapes of the pairs matched at IoU {gate:g}"
              + (f" (protocol {protocol})" if protocol else "")
              + "; mean over categories; CD lower is better, F-scores and joint accuracies "
              f"(percent of GT) higher; GT sampled with {first.get('gt_samples', '?')} points; "
              "`shapes`: pairs scored (– : the method emits no shapes)."]
    return "\n".join(lines)
