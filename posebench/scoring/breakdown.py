"""The failure breakdown of one evaluation: why each GT was missed and each prediction failed.

Every GT and every prediction lands in exactly one class (``docs/breakdown.md``):

1. **Association.** Within each (frame, category) group, predictions are taken in the protocol's
   matching order (its score order); each takes one still free GT that is *near* it (the pair's
   IoU is above 0, or the box centres are less than the GT box's diagonal apart), preferring a
   correct pair, then the highest IoU, then the smallest translation error, then the GT's rank.
2. **Classes of an associated pair** (the protocol's own IoU, rotation and translation error,
   symmetry-aware; the limits :data:`IOU`, :data:`DEGREE`, :data:`CM`, i.e. IoU 0.5 and
   10deg5cm):

   - ``correct``: IoU >= 0.5, rotation <= 10 deg, translation <= 5 cm;
   - ``size``: rotation and translation within 10deg5cm, IoU < 0.5 (a wrong size);
   - ``flip``: translation within 5 cm, rotation error >= :data:`FLIP_DEGREE` (a half-turn,
     typically a near-symmetric object seen without its distinguishing part, e.g. a mug whose
     handle is hidden, or an object upside down);
   - ``rotation``: translation within 5 cm, rotation error in (10, 150) deg;
   - ``depth`` / ``image_plane``: rotation within 10 deg, translation error > 5 cm, mostly along
     the GT's viewing ray (``depth``) or across it (``image_plane``);
   - ``rotation_translation``: both errors above their limits.
3. **The rest.** A GT no prediction took is ``missed``; a prediction that found no free GT is a
   ``duplicate`` when a GT near it was taken by a better-ranked prediction, else a
   ``false_positive``.

So per category ``gt == sum(associated classes) + missed`` and ``pred == sum(associated
classes) + duplicate + false_positive``. The same counts are given per bin of the object's
distance from the camera, its in-plane rotation and, when the caller has them, its visible
fraction (the GT's values; a prediction without a GT uses its own pose).

The breakdown is a diagnostic beside the protocol's numbers, not one of them: its association is
its own (one matching for all three criteria, where the protocols match IoU and pose
separately), so its ``correct`` count is not a headline TP count.
"""
from __future__ import annotations

import numpy as np

__all__ = ["BREAKDOWN_VERSION", "ASSOCIATED", "GT_CLASSES", "PRED_CLASSES", "CLASSES",
           "IOU", "DEGREE", "CM", "FLIP_DEGREE", "DISTANCE_EDGES", "IN_PLANE_EDGES",
           "VISIBLE_EDGES", "breakdown_of", "classify_pairs", "in_plane_deg",
           "format_breakdown_table"]

BREAKDOWN_VERSION = 1
IOU = 0.5
DEGREE = 10.0
CM = 5.0
#: A rotation error at least this large (degrees) is a ``flip``.
FLIP_DEGREE = 150.0
#: Classes of an associated (prediction, GT) pair, in the table's order.
ASSOCIATED = ("correct", "size", "rotation", "flip", "depth", "image_plane",
              "rotation_translation")
GT_CLASSES = ASSOCIATED + ("missed",)
PRED_CLASSES = ASSOCIATED + ("duplicate", "false_positive")
#: Every class; a row's ``class`` code in the block is its index here.
CLASSES = ASSOCIATED + ("missed", "duplicate", "false_positive")
_CODE = {c: i for i, c in enumerate(CLASSES)}

#: Bin edges: distance from the camera (metres), absolute in-plane rotation (degrees), visible
#: fraction. The last bin of each is closed on the right.
DISTANCE_EDGES = (0.0, 0.4, 0.6, 0.8, 1.0, 1.5, 2.0, 3.0, float("inf"))
IN_PLANE_EDGES = (0.0, 15.0, 30.0, 60.0, 90.0, 180.0)
VISIBLE_EDGES = (0.0, 0.25, 0.5, 0.75, 0.9, 1.0)

NO_VISIBILITY = ("no visible fractions: they need each GT object's visible mask and its full "
                 "(unoccluded) silhouette, which this dataset's reader does not provide")


def classify_pairs(iou, deg, cm, t_pred, t_gt) -> np.ndarray:
    """``(K,)`` class codes (indices into :data:`CLASSES`) of associated pairs from their
    protocol ``iou``, ``deg``, ``cm`` and translations ``t_pred``, ``t_gt`` ``(K, 3)`` (metres).
    NaN errors count as above the limit.

    >>> import numpy as np
    >>> t = np.array([[0.0, 0.0, 1.0]] * 3)
    >>> codes = classify_pairs(np.array([0.8, 0.3, 0.8]), np.array([2.0, 2.0, 179.0]),
    ...                        np.array([1.0, 1.0, 1.0]), t, t)
    >>> [CLASSES[c] for c in codes]
    ['correct', 'size', 'flip']
    """
    iou = np.asarray(iou, dtype=np.float64)
    deg = np.asarray(deg, dtype=np.float64)
    cm = np.asarray(cm, dtype=np.float64)
    rot_ok = deg <= DEGREE
    tr_ok = cm <= CM
    out = np.full(iou.shape, _CODE["rotation_translation"], dtype=np.int64)
    out[rot_ok & tr_ok] = np.where(iou[rot_ok & tr_ok] >= IOU, _CODE["correct"], _CODE["size"])
    rot = ~rot_ok & tr_ok
    out[rot] = np.where(deg[rot] >= FLIP_DEGREE, _CODE["flip"], _CODE["rotation"])
    tr = rot_ok & ~tr_ok
    along, across = _ray_split(np.asarray(t_pred, dtype=np.float64)[tr],
                               np.asarray(t_gt, dtype=np.float64)[tr])
    out[tr] = np.where(along >= across, _CODE["depth"], _CODE["image_plane"])
    return out


def _ray_split(t_pred: np.ndarray, t_gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(|error along the GT's viewing ray|, |error across it|)``, metres."""
    d = t_pred - t_gt
    n = np.linalg.norm(t_gt, axis=1, keepdims=True)
    ray = np.divide(t_gt, n, out=np.tile([0.0, 0.0, 1.0], (len(t_gt), 1)), where=n > 0)
    along = np.einsum("ij,ij->i", d, ray)
    across = np.linalg.norm(d - along[:, None] * ray, axis=1)
    return np.abs(along), across


def in_plane_deg(R) -> np.ndarray:
    """``(N,)`` in-plane rotation in degrees, ``[-180, 180)``: the angle of the object's up
    axis (its y axis, ``R[:, :, 1]``) projected onto the image, from the image's up direction
    (``-y`` of the OpenCV camera), positive clockwise as seen in the image.

    >>> import numpy as np
    >>> upright = np.diag([1.0, -1.0, -1.0])        # object y axis along camera -y
    >>> in_plane_deg(np.stack([upright, np.eye(3)])).tolist()
    [0.0, -180.0]
    """
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    up = R[:, :, 1]
    a = np.degrees(np.arctan2(up[:, 0], -up[:, 1]))
    return np.where(a >= 180.0, a - 360.0, a)


def _bin(values: np.ndarray, edges) -> np.ndarray:
    """Bin index of each value (-1: NaN or outside the edges); the last bin is closed."""
    e = np.asarray(edges, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    idx = np.searchsorted(e, v, side="right") - 1
    idx = np.where(v == e[-1], len(e) - 2, idx)
    return np.where(np.isnan(v) | (idx < 0) | (idx > len(e) - 2), -1, idx)


def _labels(edges, unit: str) -> list[str]:
    def f(x):
        return "inf" if x == float("inf") else f"{x:g}"
    return [f">={f(a)}{unit}" if b == float("inf") else f"{f(a)}-{f(b)}{unit}"
            for a, b in zip(edges[:-1], edges[1:])]


def _floats(a) -> str:
    return " ".join(repr(float(x)) for x in np.asarray(a, dtype=np.float64).tolist())


def _ints(a) -> str:
    return " ".join(map(str, np.asarray(a, dtype=np.int64).tolist()))


def _associate(lay, pv, gt_rank):
    """Per prediction the pair index it took (-1: none) and whether a GT near it was taken
    by a better-ranked prediction (``duplicate``)."""
    K = lay.n_pairs
    took = np.full(lay.n_pred, -1, dtype=np.int64)
    dup = np.zeros(lay.n_pred, dtype=bool)
    if K == 0:
        return took, dup
    pp, pg = lay.pair_pred, lay.pair_gt
    dist = np.linalg.norm(lay.pred.t[pp] - lay.gt.t[pg], axis=1)
    diag = np.linalg.norm(lay.gt.size[pg], axis=1)
    iou = np.nan_to_num(np.asarray(pv.iou, dtype=np.float64), nan=0.0)
    near = (iou > 0) | (dist < diag)
    correct = classify_pairs(pv.iou, pv.deg, pv.cm, lay.pred.t[pp], lay.gt.t[pg]) == 0
    cm = np.nan_to_num(np.asarray(pv.cm, dtype=np.float64), nan=np.inf)
    # within a prediction's pairs: correct first, then IoU, then cm, then GT rank
    order = np.lexsort((gt_rank, cm, -iou, ~correct, pp))
    taken = np.zeros(lay.n_gt, dtype=bool)
    # predictions in layout order = groups in order, within a group the matching order
    starts = np.searchsorted(pp[order], np.arange(lay.n_pred + 1))
    order_l, near_l, pg_l = order.tolist(), near[order].tolist(), pg[order].tolist()
    for p in range(lay.n_pred):
        for j in range(starts[p], starts[p + 1]):
            if not near_l[j]:
                continue
            if taken[pg_l[j]]:
                dup[p] = True
                continue
            took[p] = order_l[j]
            taken[pg_l[j]] = True
            break
    dup[took >= 0] = False
    return took, dup


def breakdown_of(evalset, protocol="exact", *, visible=None, pairs=None,
                 data_root=None) -> dict:
    """The ``breakdown`` block of a score file (module docstring; ``docs/breakdown.md``).

    Args:
        evalset: the GT, predictions and frames (as given to
            :func:`posebench.scoring.evaluate`).
        protocol: a protocol name or :class:`~posebench.protocols.base.Protocol`; its pair
            values (IoU, symmetry-aware errors) and matching order are used.
        visible: optional ``(N,)`` visible fraction in [0, 1] of each row of ``evalset.gt``
            (NaN where unknown), or a :class:`posebench.visibility.Visibility`. Without it,
            the dataset object's (``posebench.datasets``) method ``visible_fractions(data_root,
            gt)`` gives them (a ``Visibility``, an ``(N,)`` array or ``None``) when
            ``data_root`` is given; else the block says why there are none.
        data_root: the dataset's root (for the dataset's ``visible_fractions``).
        pairs: the evaluation's stage-1 :class:`~posebench.scoring.engine.Pairs` when the caller
            has them (else they are computed here, as :func:`~posebench.scoring.evaluate` does).

    Returns:
        ``{"version", "thresholds", "classes", "categories", "by", "frames", "rows"}``; counts
        per category and ``"total"``, and per bin of ``by``'s variables; ``rows`` (columns
        of space-separated numbers) has one row per prediction and per missed GT.
    """
    from posebench.errors import PosebenchError
    from posebench.protocols import get_protocol
    from posebench.scoring.engine import find_pairs

    proto = get_protocol(protocol) if isinstance(protocol, str) else protocol
    if pairs is None:
        pairs = find_pairs(proto.prepare_evalset(evalset), proto)
    lay, pv = pairs.layout, pairs.values
    vis_gt = None
    vis_reason, vis_extra = NO_VISIBILITY, {}
    if visible is None and data_root is not None:
        from posebench.datasets.registry import find_dataset

        fn = getattr(find_dataset(evalset.dataset), "visible_fractions", None)
        visible = fn(data_root, evalset.gt) if callable(fn) else None
    if visible is not None and hasattr(visible, "values") and hasattr(visible, "reason"):
        # a posebench.visibility.Visibility: the values, or why there are none
        vis_reason = visible.reason or vis_reason
        vis_extra = visible.block() if visible.values is not None else {}
        visible = visible.values
    if visible is not None:
        v = np.asarray(visible, dtype=np.float64).reshape(-1)
        if len(v) != len(evalset.gt):
            raise PosebenchError(f"breakdown: {len(v)} visible fractions for {len(evalset.gt)} "
                                 "GT rows", field="visible")
        bad = ~np.isnan(v) & ((v < 0) | (v > 1))
        if bad.any():
            raise PosebenchError(f"breakdown: visible fraction {v[bad][0]!r} outside [0, 1] "
                                 f"(GT row {int(np.flatnonzero(bad)[0])})", field="visible")
        vis_gt = _visible_of_layout(evalset, lay, v)

    took, dup = _associate(lay, pv, pairs.gt_rank)
    M, N = lay.n_pred, lay.n_gt
    has = took >= 0
    k = took[has]
    cls_p = np.where(dup, _CODE["duplicate"], _CODE["false_positive"]).astype(np.int64)
    cls_p[has] = classify_pairs(pv.iou[k], pv.deg[k], pv.cm[k], lay.pred.t[lay.pair_pred[k]],
                                lay.gt.t[lay.pair_gt[k]])
    gt_of = np.full(M, -1, dtype=np.int64)
    gt_of[has] = lay.pair_gt[k]
    gt_taken = np.zeros(N, dtype=bool)
    gt_taken[gt_of[has]] = True
    missed = np.flatnonzero(~gt_taken)

    # one row per prediction, then one per missed GT
    n_rows = M + len(missed)
    cat = np.concatenate([lay.pred_cat, lay.gt_cat[missed]]).astype(np.int64)
    frame = np.concatenate([lay.pred_frame, lay.gt_frame[missed]]).astype(np.int64)
    cls = np.concatenate([cls_p, np.full(len(missed), _CODE["missed"], dtype=np.int64)])
    pred_i = np.concatenate([np.arange(M), np.full(len(missed), -1)]).astype(np.int64)
    gt_i = np.concatenate([gt_of, missed]).astype(np.int64)
    nan = np.full(n_rows, np.nan)
    iou, deg, cm, along, across = nan.copy(), nan.copy(), nan.copy(), nan.copy(), nan.copy()
    iou[:M][has], deg[:M][has], cm[:M][has] = pv.iou[k], pv.deg[k], pv.cm[k]
    a, c = _ray_split(lay.pred.t[has], lay.gt.t[gt_of[has]])
    along[:M][has], across[:M][has] = a * 100.0, c * 100.0
    # the variables: the GT's where there is one, else the prediction's own pose
    with_gt = gt_i >= 0
    t, R = np.zeros((n_rows, 3)), np.tile(np.eye(3), (n_rows, 1, 1))
    t[with_gt], R[with_gt] = lay.gt.t[gt_i[with_gt]], lay.gt.R[gt_i[with_gt]]
    own = ~with_gt
    t[own], R[own] = lay.pred.t[pred_i[own]], lay.pred.R[pred_i[own]]
    distance = np.linalg.norm(t, axis=1)
    inplane = in_plane_deg(R)
    visible_r = np.full(n_rows, np.nan)
    if vis_gt is not None:
        visible_r[with_gt] = vis_gt[gt_i[with_gt]]
    score = np.full(n_rows, np.nan)
    score[:M] = lay.pred.score

    categories = {}
    for ci, name in enumerate(lay.categories):
        categories[name] = _counts(cls[cat == ci])
    categories["total"] = _counts(cls)
    by = {
        "distance": _binned(cls, distance, DISTANCE_EDGES, "m", "distance from the camera of "
                            "the GT's centre (a prediction without a GT: its own), metres"),
        "in_plane": _binned(cls, np.abs(inplane), IN_PLANE_EDGES, "deg", "absolute in-plane "
                            "rotation (the object's up axis in the image against image up), "
                            "degrees"),
    }
    if vis_gt is None:
        by["visible_fraction"] = {"available": False, "reason": vis_reason}
    else:
        by["visible_fraction"] = _binned(cls, visible_r, VISIBLE_EDGES, "", "visible fraction "
                                         "of the GT object (rows without a GT: unknown)")
        by["visible_fraction"].update(vis_extra)
    return {
        "version": BREAKDOWN_VERSION,
        "protocol": proto.name,
        "thresholds": {"iou": IOU, "degree": DEGREE, "cm": CM, "flip_degree": FLIP_DEGREE},
        "association": "per (frame, category), predictions in the protocol's matching order "
                       "each take a free GT near them (IoU > 0 or centres closer than the GT "
                       "box diagonal): a correct pair first, then the highest IoU",
        "classes": {"gt": list(GT_CLASSES), "pred": list(PRED_CLASSES), "codes": list(CLASSES)},
        "categories": categories,
        "by": by,
        "frames": [str(f) for f in lay.frames],
        "category_names": list(lay.categories),
        "rows": {
            "category": _ints(cat), "frame": _ints(frame), "class": _ints(cls),
            "pred": _ints(pred_i), "score": _floats(score),
            "iou": _floats(iou), "deg": _floats(deg), "cm": _floats(cm),
            "depth_cm": _floats(along), "plane_cm": _floats(across),
            "distance_m": _floats(distance), "in_plane_deg": _floats(inplane),
            "visible": _floats(visible_r),
        },
    }


def _visible_of_layout(evalset, lay, v: np.ndarray) -> np.ndarray:
    """The visible fractions of ``evalset.gt``'s rows, in the layout's (sorted, kept) order:
    rows are matched on their content (frame, category, pose)."""
    key = {}
    g = evalset.gt
    for i in range(len(g)):
        key.setdefault((str(g.image_id[i]), str(g.category[i]), g.t[i].tobytes(),
                        g.R[i].tobytes()), v[i])
    L = lay.gt
    return np.array([key.get((str(L.image_id[i]), str(L.category[i]), L.t[i].tobytes(),
                              L.R[i].tobytes()), np.nan) for i in range(len(L))],
                    dtype=np.float64)


def _counts(cls: np.ndarray) -> dict:
    n = np.bincount(cls, minlength=len(CLASSES)) if len(cls) else np.zeros(len(CLASSES), int)
    out = {c: int(n[i]) for i, c in enumerate(CLASSES)}
    out["gt"] = int(sum(out[c] for c in GT_CLASSES))
    out["pred"] = int(sum(out[c] for c in PRED_CLASSES))
    return out


def _binned(cls: np.ndarray, values: np.ndarray, edges, unit: str, what: str) -> dict:
    b = _bin(values, edges)
    nb = len(edges) - 1
    counts = {c: [int(((cls == i) & (b == j)).sum()) for j in range(nb)]
              for i, c in enumerate(CLASSES)}
    unknown = {c: int(((cls == i) & (b < 0)).sum()) for i, c in enumerate(CLASSES)}
    return {"available": True, "what": what, "unit": unit,
            "edges": [None if e == float("inf") else float(e) for e in edges],
            "bins": _labels(edges, unit), "counts": counts, "unknown": unknown}


_SHORT = {"correct": "ok", "size": "size", "rotation": "rot", "flip": "flip", "depth": "depth",
          "image_plane": "plane", "rotation_translation": "rot+tr", "missed": "missed",
          "duplicate": "dup", "false_positive": "FP"}


def format_breakdown_table(block: dict, title: str | None = None) -> str:
    """The breakdown as text tables: per category, then per bin of each variable."""
    cols = ["gt", "pred"] + list(CLASSES)
    head = ["category"] + [_SHORT.get(c, c) for c in cols]

    def table(rows, first):
        head[0] = first
        w = [max(len(str(r[i])) for r in [head] + rows) for i in range(len(head))]
        cells = [f"{{:<{w[0]}}}"] + [f"{{:>{x}}}" for x in w[1:]]
        return "\n".join("  ".join(c.format(v) for c, v in zip(cells, r)) for r in [head] + rows)

    t = block.get("thresholds", {})
    out = [title or f"#### Failure breakdown ({block.get('protocol')}; correct = IoU "
           f">= {t.get('iou')}, {t.get('degree'):g}deg{t.get('cm'):g}cm; flip >= "
           f"{t.get('flip_degree'):g}deg)"]
    rows = [[name] + [c.get(k, 0) for k in cols] for name, c in block["categories"].items()]
    out.append(table(rows, "category"))
    for var, b in block.get("by", {}).items():
        out.append("")
        if not b.get("available"):
            out.append(f"{var}: not available: {b.get('reason')}")
            continue
        rows = []
        for j, lab in enumerate(b["bins"]):
            cnt = {c: b["counts"][c][j] for c in CLASSES}
            cnt["gt"] = sum(cnt[c] for c in GT_CLASSES)
            cnt["pred"] = sum(cnt[c] for c in PRED_CLASSES)
            rows.append([lab] + [cnt[k] for k in cols])
        if any(b["unknown"].values()):
            cnt = dict(b["unknown"])
            cnt["gt"] = sum(cnt[c] for c in GT_CLASSES)
            cnt["pred"] = sum(cnt[c] for c in PRED_CLASSES)
            rows.append(["unknown"] + [cnt[k] for k in cols])
        out.append(table(rows, var))
        if b.get("computed"):
            out.append(_visible_cost_line(b))
    out.append("")
    out.append("gt = " + " + ".join(_SHORT[c] for c in GT_CLASSES) + "; pred = "
               + " + ".join(_SHORT[c] for c in PRED_CLASSES) + " (" + ", ".join(
                   f"{_SHORT[c]}: {c}" for c in CLASSES if _SHORT[c] != c) + "; docs/breakdown.md)")
    return "\n".join(out)


def _visible_cost_line(b: dict) -> str:
    """One line on how the visible fractions were computed and which GT have none."""
    c = b["computed"]
    line = (f"visible fractions: {c.get('renders', 0)} GT objects rendered in "
            f"{c.get('frames', 0)} frames, {c.get('seconds', 0.0):.1f} s")
    if c.get("mask_outside_silhouette"):
        line += f"; {c['mask_outside_silhouette']} with much of the mask outside the silhouette"
    if c.get("no_fraction"):
        line += "; no fraction (unknown): " + ", ".join(
            f"{k} {v}" for k, v in c["no_fraction"].items())
    for note in c.get("notes", []):
        line += f"\n  {note}"
    return line
