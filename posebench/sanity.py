"""Convention mistakes in a submission, found by comparing predictions with the ground truth.

A submission in the wrong convention is valid input (every number is finite, every rotation is a
rotation) and scores near zero without any error. With the GT at hand, the usual mistakes leave
a clear signature on the predictions matched to their GT (same frame, same category, nearest
centre):

=====================  =================================================================
check                  signature (medians over matched pairs)
=====================  =================================================================
``size-half``          predicted / GT extents near 0.5: half-extents instead of full ones
``size-normalised``    predicted extents near GT / GT diagonal: NOCS-normalised sizes
``size-unit``          predicted / GT extents near 10, 100, 1000 (or 0.1, 0.01, 0.001)
``translation-unit``   ``|t_pred| / |t_gt|`` near 10, 100, 1000 (or their inverses)
``rotation-transposed`` ``R^T`` fits the GT far better than ``R`` (camera-to-object given)
``rotation-flipped``   ``R`` with two object axes flipped (180 degrees about x, y or z) fits far
                       better: another object-frame convention
``camera-flipped``     ``diag(1, -1, -1) @ (R, t)`` fits far better: an OpenGL camera (y up,
                       z backwards) instead of OpenCV's
``category-missing``   a category with GT objects and no prediction at all
``no-predictions``     no prediction is scored at all: no prediction file in the folder, files
                       without a row, or every prediction ignored (on frames the GT does not
                       list, ...); one warning instead of one per category
``other-split``        the predictions are hardly closer to the GT of their own frame than to
                       the GT of other videos (:func:`split_check`): the GT may be another split
                       (another synth seed: same image ids, other objects) than the one the
                       predictions were made on; the GT fingerprint is shown to compare
=====================  =================================================================

The checks are pure numpy over arrays (no I/O); :func:`check_evalset` applies them to an
:class:`posebench.records.EvalSet` and adds what only the EvalSet knows (its counts for
``no-predictions``; for ``other-split`` the GT fingerprint and the data roots, compared on
disk). Conventions: ``docs/conventions.md``; rotations ``(N, 3, 3)``
object to camera, translations ``(N, 3)`` metres, sizes ``(N, 3)`` full extents in metres.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: A median ratio within this factor of a suspicious value (0.5, 100, ...) triggers a warning.
RATIO_TOL = 1.25
#: Unit factors checked for sizes and translations (cm, mm and a factor of ten).
UNIT_FACTORS = (10.0, 100.0, 1000.0, 0.1, 0.01, 0.001)
#: A rotation alternative is reported when its median error (degrees) is below this fraction of
#: the median error of the rotations as given, and the latter is at least MIN_ROT_ERR_DEG.
ROT_BETTER = 0.5
MIN_ROT_ERR_DEG = 15.0
#: Fewest matched pairs for a median-based check.
MIN_PAIRS = 5
#: :func:`split_check`: fewest matched pairs (and chance distances); the median centre error of
#: the matched pairs must be at least SPLIT_OFF GT diagonals and at least SPLIT_RATIO times the
#: median distance from a prediction to a GT of its category in another video or scene.
SPLIT_MIN_PAIRS = 10
SPLIT_OFF = 0.2
SPLIT_RATIO = 0.6

_FLIPS = {"x": np.diag([1.0, -1.0, -1.0]), "y": np.diag([-1.0, 1.0, -1.0]),
          "z": np.diag([-1.0, -1.0, 1.0])}
_GL = np.diag([1.0, -1.0, -1.0])
_UNIT_WORDS = {10.0: "a factor of 10", 100.0: "centimetres?", 1000.0: "millimetres?",
               0.1: "a factor of 1/10", 0.01: "metres divided by 100?",
               0.001: "metres divided by 1000?"}


@dataclass(frozen=True)
class SanityWarning:
    """One suspected convention mistake.

    Attributes:
        code: the check (``size-half``, ``rotation-transposed``, ...; see the module docstring).
        message: one line, with the numbers.
        category: the category it concerns, or ``None`` for all of them.
        numbers: the figures behind it (medians, counts).
    """

    code: str
    message: str
    category: str | None = None
    numbers: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"code": self.code, "category": self.category, "message": self.message,
                "numbers": dict(self.numbers)}


def match_nearest(gt_keys, gt_t, pred_keys, pred_t) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one matching of predictions to GT with the same key (frame and category), by
    increasing centre distance (greedy).

    Args:
        gt_keys: ``(G,)`` hashable keys (e.g. ``(image_id, category)``). gt_t: ``(G, 3)``.
        pred_keys: ``(P,)`` keys. pred_t: ``(P, 3)``.

    Returns:
        ``(gi, pi)``: indices of matched GT and predictions, equal lengths.
    """
    gt_t = np.asarray(gt_t, dtype=np.float64).reshape(-1, 3)
    pred_t = np.asarray(pred_t, dtype=np.float64).reshape(-1, 3)
    groups: dict = {}
    for i, k in enumerate(gt_keys):
        groups.setdefault(k, ([], []))[0].append(i)
    for j, k in enumerate(pred_keys):
        if k in groups:
            groups[k][1].append(j)
    out: list = []            # matched (gt, pred) pairs, group by group; None: filled below
    one_gt = []               # groups of one GT and several predictions: (slot, gt, preds)
    for g, p in groups.values():
        if not p:
            continue
        if len(g) == 1:
            if len(p) == 1:
                out.append((g[0], p[0]))
            else:
                one_gt.append((len(out), g[0], p))
                out.append(None)
            continue
        d = np.linalg.norm(gt_t[g][:, None, :] - pred_t[p][None, :, :], axis=2)
        order = np.argsort(d, axis=None, kind="stable")
        used_g, used_p = set(), set()
        for flat in order:
            a, b = divmod(int(flat), len(p))
            if a in used_g or b in used_p:
                continue
            used_g.add(a)
            used_p.add(b)
            out.append((g[a], p[b]))
            if len(used_g) == len(g) or len(used_p) == len(p):
                break
    if one_gt:  # all at once: the nearest prediction (the first on a tie, as the stable sort)
        slot = np.repeat([x[0] for x in one_gt], [len(x[2]) for x in one_gt])
        G = np.repeat([x[1] for x in one_gt], [len(x[2]) for x in one_gt])
        P = np.fromiter((j for x in one_gt for j in x[2]), dtype=np.int64, count=len(slot))
        d = np.linalg.norm(gt_t[G] - pred_t[P], axis=1)
        order = np.lexsort((P, d, slot))
        first = order[np.r_[True, slot[order][1:] != slot[order][:-1]]]
        for k in first:
            out[int(slot[k])] = (int(G[k]), int(P[k]))
    gi = [a for a, _ in out]
    pi = [b for _, b in out]
    return np.asarray(gi, dtype=np.int64), np.asarray(pi, dtype=np.int64)


def rotation_errors_deg(R_pred, R_gt, symmetric=None) -> np.ndarray:
    """``(N,)`` angles in degrees between ``R_pred (N, 3, 3)`` and ``R_gt (N, 3, 3)``; where
    ``symmetric (N,)`` is true, the angle between the y axes (symmetry about y)."""
    R_pred = np.asarray(R_pred, dtype=np.float64).reshape(-1, 3, 3)
    R_gt = np.asarray(R_gt, dtype=np.float64).reshape(-1, 3, 3)
    tr = np.einsum("nij,nij->n", R_pred, R_gt)
    full = np.degrees(np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0)))
    if symmetric is None:
        return full
    ydot = np.einsum("ni,ni->n", R_pred[:, :, 1], R_gt[:, :, 1])
    yang = np.degrees(np.arccos(np.clip(ydot, -1.0, 1.0)))
    return np.where(np.asarray(symmetric, dtype=bool), yang, full)


def _near(value: float, target: float, tol: float = RATIO_TOL) -> bool:
    return bool(np.isfinite(value) and value > 0 and abs(np.log(value / target)) <= np.log(tol))


def _gmean_ratio(a, b) -> np.ndarray:
    """Per-row geometric mean of ``a / b`` over the last axis (``(N, 3)`` -> ``(N,)``)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.exp(np.mean(np.log(np.abs(a) / np.abs(b)), axis=-1))


def size_checks(pred_size, gt_size, *, category=None) -> list[SanityWarning]:
    """Half-extents, diagonal-normalised sizes and unit factors, from matched ``(N, 3)``
    extents."""
    ps = np.asarray(pred_size, dtype=np.float64).reshape(-1, 3)
    gs = np.asarray(gt_size, dtype=np.float64).reshape(-1, 3)
    if len(ps) < MIN_PAIRS:
        return []
    r = float(np.median(_gmean_ratio(ps, gs)))
    diag = np.linalg.norm(gs, axis=1)
    r_norm = float(np.median(_gmean_ratio(ps, gs / diag[:, None])))
    med_diag = float(np.median(diag))
    where = f" ({category})" if category else ""
    n = len(ps)
    nums = {
        "pairs": n,
        "median_size_ratio": round(r, 4),
        "median_gt_diagonal_m": round(med_diag, 4),
    }
    if _near(r, 1.0):
        return []
    # The explanation closest to the observed ratio wins.
    cands = [("size-normalised", abs(np.log(r_norm)) if r_norm > 0 else np.inf)]
    cands.append(("size-half", abs(np.log(r / 0.5)) if r > 0 else np.inf))
    for f in UNIT_FACTORS:
        cands.append((f"size-unit:{f:g}", abs(np.log(r / f)) if r > 0 else np.inf))
    code, dist = min(cands, key=lambda c: c[1])
    if dist > np.log(RATIO_TOL):
        return []
    if code == "size-normalised" and not _near(med_diag, 1.0):
        return [SanityWarning(
            "size-normalised",
            f"predicted sizes{where} look normalised by the object diagonal: median predicted/GT "
            f"extent ratio {r:.3g}, i.e. {r_norm:.3g} x 1/(GT diagonal) (GT diagonals: median "
            f"{med_diag:.3g} m), over {n} matched pairs; the CSV wants full metric extents in "
            "metres", category, {**nums, "median_ratio_times_diagonal": round(r_norm, 4)})]
    if code == "size-half":
        return [SanityWarning(
            "size-half",
            f"predicted sizes{where} look like half-extents: median predicted/GT extent ratio "
            f"{r:.3g} over {n} matched pairs; the CSV wants full extents (2 x half)", category,
            nums)]
    if code.startswith("size-unit"):
        f = float(code.split(":")[1])
        unit = _UNIT_WORDS[f]
        return [SanityWarning(
            "size-unit",
            f"predicted sizes{where} are {r:.3g} x the GT extents (median over {n} matched "
            f"pairs): wrong unit ({unit}); the CSV wants metres", category,
            {**nums, "factor": f})]
    return []


def translation_checks(pred_t, gt_t, *, category=None) -> list[SanityWarning]:
    """``|t_pred| / |t_gt|`` near a unit factor, from matched ``(N, 3)`` translations."""
    pt = np.asarray(pred_t, dtype=np.float64).reshape(-1, 3)
    gt = np.asarray(gt_t, dtype=np.float64).reshape(-1, 3)
    if len(pt) < MIN_PAIRS:
        return []
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.linalg.norm(pt, axis=1) / np.linalg.norm(gt, axis=1)
    r = float(np.median(ratio[np.isfinite(ratio)])) if np.isfinite(ratio).any() else np.nan
    where = f" ({category})" if category else ""
    for f in UNIT_FACTORS:
        if _near(r, f):
            unit = _UNIT_WORDS[f]
            return [SanityWarning(
                "translation-unit",
                f"predicted translations{where} are {r:.3g} x as far as the GT (median "
                f"|t_pred|/|t_gt| over {len(pt)} matched pairs): wrong unit ({unit}); the CSV "
                "wants metres", category, {"pairs": len(pt), "median_distance_ratio":
                                           round(r, 4), "factor": f})]
    return []


def rotation_checks(pred_R, gt_R, symmetric=None, *, category=None) -> list[SanityWarning]:
    """Transposed rotations, flipped object axes, from matched ``(N, 3, 3)`` rotations."""
    pR = np.asarray(pred_R, dtype=np.float64).reshape(-1, 3, 3)
    gR = np.asarray(gt_R, dtype=np.float64).reshape(-1, 3, 3)
    n = len(pR)
    if n < MIN_PAIRS:
        return []
    sym = np.zeros(n, bool) if symmetric is None else np.asarray(symmetric, bool).reshape(n)
    base = float(np.median(rotation_errors_deg(pR, gR, sym)))
    if base < MIN_ROT_ERR_DEG:
        return []
    where = f" ({category})" if category else ""
    alts = {"rotation-transposed": rotation_errors_deg(np.swapaxes(pR, 1, 2), gR, sym)}
    for axis, D in _FLIPS.items():
        if axis == "y" or not sym.all():   # 180 degrees about y is invisible on symmetric objects
            alts[f"rotation-flipped:{axis}"] = rotation_errors_deg(pR @ D, gR, sym)
    meds = {k: float(np.median(v)) for k, v in alts.items()}
    code, med = min(meds.items(), key=lambda kv: kv[1])
    if med > ROT_BETTER * base:
        return []
    nums = {"pairs": n, "median_error_deg": round(base, 2), "median_error_alternative_deg":
            round(med, 2)}
    if code == "rotation-transposed":
        return [SanityWarning(
            code, f"rotations{where} fit far better transposed: median rotation error {base:.1f} "
                  f"deg as given, {med:.1f} deg as R^T over {n} matched pairs; R must map object "
                  "to camera coordinates (x_cam = R @ x_obj + t)", category, nums)]
    axis = code.split(":")[1]
    return [SanityWarning(
        "rotation-flipped",
        f"rotations{where} fit far better with the object frame turned 180 deg about {axis}: "
        f"median rotation error {base:.1f} deg as given, {med:.1f} deg turned, over {n} matched "
        "pairs; posebench's object frame is NOCS's (y up, mug handle along +x)", category,
        {**nums, "axis": axis})]


def camera_checks(pred_R, pred_t, gt_R, gt_t, symmetric=None) -> list[SanityWarning]:
    """An OpenGL camera (``diag(1, -1, -1)`` applied to the camera frame), from matched pairs."""
    pR = np.asarray(pred_R, dtype=np.float64).reshape(-1, 3, 3)
    pt = np.asarray(pred_t, dtype=np.float64).reshape(-1, 3)
    gR = np.asarray(gt_R, dtype=np.float64).reshape(-1, 3, 3)
    gt = np.asarray(gt_t, dtype=np.float64).reshape(-1, 3)
    n = len(pR)
    if n < MIN_PAIRS:
        return []
    d0 = float(np.median(np.linalg.norm(pt - gt, axis=1)))
    d1 = float(np.median(np.linalg.norm(pt @ _GL - gt, axis=1)))
    behind = int((pt[:, 2] < 0).sum())
    if not (d1 < 0.5 * d0 and d0 > 0.05):
        return []
    e1 = float(np.median(rotation_errors_deg(_GL @ pR, gR, symmetric)))
    return [SanityWarning(
        "camera-flipped",
        f"poses fit far better in a mirrored camera frame (y and z negated, OpenGL style): "
        f"median centre error {100 * d0:.1f} cm as given, {100 * d1:.1f} cm flipped "
        f"(rotation error {e1:.1f} deg flipped); {behind} of {n} matched predictions are behind "
        "the camera (z < 0); posebench uses the OpenCV camera (x right, y down, z forward)",
        None, {"pairs": n, "median_centre_error_m": round(d0, 4),
               "median_centre_error_flipped_m": round(d1, 4), "behind_camera": behind})]


def split_check(pred_t, gt_t, gt_size, frames, categories) -> list[SanityWarning]:
    """``other-split``: predictions that carry no information about *this* GT.

    From the matched pairs (``(N, 3)`` centres, GT extents, each pair's frame id and category):
    ``d`` is each prediction's distance to its GT's centre; the *chance distance* is its
    distance to the GT of another pair of the same category in another video or scene (the
    frame id without its last part): the pairs a quarter, half and three quarters of the
    category's pairs further on, in frame order, those of the same video or scene left out
    (their object barely moves between frames; a category seen in one video only gives no
    chance distance). Reported when, over at least :data:`SPLIT_MIN_PAIRS` (10) pairs and
    chance distances, the median ``d`` is at least :data:`SPLIT_OFF` (0.2) GT diagonals **and**
    at least :data:`SPLIT_RATIO` (0.6) times the median chance distance: the predictions are
    about as close to other videos' objects of their category as to their own, which is what
    predictions made on another split with the same image ids look like (another ``posebench
    synth`` seed). A hopeless method (centres off by as much as the objects are spread) looks
    the same, hence "may be ..., or hardly better than chance".

    Measured (``posebench synth`` wild splits; ratio, then median ``d`` in GT diagonals):
    predictions scored against the split they were made on: pca-box 0.02 at 0.01-0.02,
    prior-icp 0.04 at 0.02, nocs-oracle with ``--noise 0.15 --outliers 0.4 --inlier-threshold
    0.2`` / ``--noise 0.2 --outliers 0.5 --inlier-threshold 0.3`` (20 % / 53 % of the frames
    without a prediction) 0.10 / 0.14 at 0.07 / 0.09 (2 videos x 6 frames per category).
    Against another seed's split of the same shape: pca-box 0.78-1.48 at 0.71-1.07 (4 seed
    pairs, 2 x 6), the GT of one seed against another's 0.45-2.6 (median 1.05) at 0.49 or more
    (168 seed pairs, 2 x 3, 2 x 6 and 3 x 4), of which 86-93 % fire. Noise on the GT instead (30
    deg, 40 % size, 5 / 10 / 15 / 20 cm on each axis, on those splits): 0.14-0.37 / 0.28-0.63 /
    0.40-0.74 / 0.50-0.83; for objects spread over 0.5-1.5 m (``tests/test_sanity.py``) 0.16 /
    0.30 / 0.44 / 0.55. A method whose centres are off by 15 cm on every axis is as close to
    other videos' objects as to its own: the warning says "or hardly better than chance".
    """
    pt = np.asarray(pred_t, dtype=np.float64).reshape(-1, 3)
    gt = np.asarray(gt_t, dtype=np.float64).reshape(-1, 3)
    gs = np.asarray(gt_size, dtype=np.float64).reshape(-1, 3)
    n = len(pt)
    if n < SPLIT_MIN_PAIRS:
        return []
    d = np.linalg.norm(pt - gt, axis=1)
    off = float(np.median(d / np.linalg.norm(gs, axis=1)))
    if not off >= SPLIT_OFF:
        return []
    units = np.array([str(f).rpartition("/")[0] or str(f) for f in np.asarray(frames).tolist()],
                     dtype=object)
    cats = np.asarray(categories, dtype=object).reshape(-1)
    chance = [np.zeros(0)]
    for c in dict.fromkeys(cats.tolist()):
        idx = np.flatnonzero(cats == c)
        m = len(idx)
        for k in sorted({m // 4, m // 2, (3 * m) // 4} - {0}):
            other = np.roll(idx, k)
            apart = units[idx] != units[other]
            chance.append(np.linalg.norm(pt[idx[apart]] - gt[other[apart]], axis=1))
    chance = np.concatenate(chance)
    if len(chance) < SPLIT_MIN_PAIRS:
        return []
    med, med_chance = float(np.median(d)), float(np.median(chance))
    ratio = med / med_chance if med_chance > 0 else float("inf")
    if ratio < SPLIT_RATIO:
        return []
    return [SanityWarning(
        "other-split",
        f"the predictions may be of another split than this ground truth, or hardly better "
        f"than chance: their centres are a median {100 * med:.1f} cm ({off:.2f} GT diagonals) "
        f"from the matched GT, {ratio:.2f} x the median distance to a GT of the same category "
        f"in another video or scene ({100 * med_chance:.1f} cm), over {n} matched pairs", None,
        {"pairs": n, "median_centre_error_m": round(med, 4), "median_error_diagonals":
         round(off, 4), "median_chance_distance_m": round(med_chance, 4),
         "ratio": round(ratio, 4)})]


def missing_categories(categories, gt_category, pred_category) -> list[SanityWarning]:
    """Categories (of ``categories``) with GT objects and no prediction at all."""
    gt_c = np.asarray(gt_category, dtype=object)
    pr = set(np.asarray(pred_category, dtype=object).tolist())
    out = []
    for c in categories:
        n = int((gt_c == c).sum())
        if n and c not in pr:
            out.append(SanityWarning(
                "category-missing",
                f"no prediction for category {c} ({n} GT objects): its AP is 0 and pulls the "
                "mean down; score a subset with --categories if that is intended", c,
                {"gt_objects": n}))
    return out


def check_boxes(gt, pred, categories, *, symmetric_categories=(),
                symmetric=None) -> list[SanityWarning]:
    """Every check on ``gt`` and ``pred`` (:class:`posebench.records.BoxTable`), per category,
    plus the whole-set camera check; categories without GT or predictions are skipped except by
    :func:`missing_categories`. A GT object is symmetric (its rotation checks ignore the turn
    about its axis) when ``symmetric`` (``(len(gt),)`` bool) says so, else when its category is
    in ``symmetric_categories``."""
    out = missing_categories(categories, gt.category, pred.category)
    if len(gt) == 0 or len(pred) == 0:
        return out
    gkeys = list(zip(gt.image_id.tolist(), gt.category.tolist()))
    pkeys = list(zip(pred.image_id.tolist(), pred.category.tolist()))
    gi, pi = match_nearest(gkeys, gt.t, pkeys, pred.t)
    if len(gi) == 0:
        return out
    cats = gt.category[gi]
    if symmetric is not None:
        sym_all = np.asarray(symmetric, dtype=bool)[gi]
    else:
        sym_all = np.isin(cats, np.array(tuple(symmetric_categories), dtype=object))
    out.extend(camera_checks(pred.R[pi], pred.t[pi], gt.R[gi], gt.t[gi], sym_all))
    camera_flipped = any(w.code == "camera-flipped" for w in out)
    # far centres that a mirrored camera or a unit explains are not another split
    split = [] if camera_flipped or translation_checks(pred.t[pi], gt.t[gi]) else \
        split_check(pred.t[pi], gt.t[gi], gt.size[gi], gt.image_id[gi], cats)
    out.extend(split)

    def per_pairs(g, p, sym, category):
        ws = size_checks(pred.size[p], gt.size[g], category=category)
        ws += translation_checks(pred.t[p], gt.t[g], category=category)
        if not camera_flipped and not split:  # pairs of another split: no rotation to explain
            ws += rotation_checks(pred.R[p], gt.R[g], sym, category=category)
        return ws

    # A mistake made everywhere shows on the pooled pairs: one line for all categories; the
    # categories are then checked for the other mistakes only.
    pooled = per_pairs(gi, pi, sym_all, None)
    out.extend(pooled)
    fired = {w.code for w in pooled}
    for c in categories:
        m = cats == c
        if not m.any():
            continue
        out.extend(w for w in per_pairs(gi[m], pi[m], sym_all[m], c) if w.code not in fired)
    return out


#: What each ``pred_ignored_*`` / ``pred_excluded_*`` count of an EvalSet means, for
#: :func:`coverage_warning`.
_IGNORED = (("pred_ignored_unknown_frame", "on image ids the ground truth does not list"),
            ("pred_ignored_not_eval_frame", "on listed frames that are not evaluation frames"),
            ("pred_ignored_category", "of categories not evaluated"),
            ("pred_excluded_category", "of categories left out by --categories"),
            ("pred_ignored_background", "of class 0 (background)"),
            ("pred_rows_invalid", "invalid (dropped)"))


def coverage_warning(evalset) -> SanityWarning | None:
    """``no-predictions`` when not one prediction of ``evalset`` is scored, else ``None``.

    Says why, from the loader's counts: no prediction file in the folder (naming what the
    format expects: ``*.csv`` with the required header, or ``results_*.pkl`` searched
    recursively), files that hold no prediction, or predictions that were all ignored (each
    reason with its count); and how many evaluation frames get no prediction. An empty folder is
    still a valid, empty submission (it scores 0): this is a warning, not an error.
    """
    if len(evalset.pred):
        return None
    from posebench.formats.predictions import REQUIRED_COLUMNS

    c, info = evalset.counts, evalset.info
    fmt, preds = info.get("format"), info.get("preds")
    frames = int(c.get("frames", len(evalset.frames)))
    if frames:
        tail = f"{frames} evaluation frame{'s get' if frames > 1 else ' gets'} no prediction"
    elif fmt == "nocs-pkl":
        tail = "nothing is scored (the results pickles carry the ground truth too)"
    else:
        tail = "the evaluation frames are not known without --data-root"
    files = int(c.get("files_read", len(info.get("files", []))))
    ignored = [(int(c.get(k, 0)), why) for k, why in _IGNORED if int(c.get(k, 0))]
    read = int(c["pred_rows_read"]) if "pred_rows_read" in c else sum(n for n, _ in ignored)
    nums = {"files_read": files, "predictions_read": read, "frames": frames,
            **{k: int(c.get(k, 0)) for k, _ in _IGNORED if k in c}}
    if files == 0:
        expected = ("results_*.pkl files, searched recursively" if fmt == "nocs-pkl" else
                    f"*.csv files with the header {','.join(REQUIRED_COLUMNS)}")
        msg = f"no prediction file found in {preds} (expected {expected}); {tail}"
    elif read == 0:
        names = info.get("files") or []
        what = names[0] if len(names) == 1 else f"the {files} files read"
        msg = (f"no prediction in {preds}: {what} hold{'s' if len(names) == 1 else ''} no "
               f"prediction; {tail}")
    else:
        why = ", ".join(f"{n} {what}" for n, what in ignored) or "ignored"
        msg = (f"none of the {read} prediction{'s' if read > 1 else ''} read from {preds} is "
               f"scored: {why}; {tail}")
    return SanityWarning("no-predictions", msg, None, nums)


def symmetric_rows(gt) -> np.ndarray:
    """``(len(gt),)`` bool: the GT objects with a rotational symmetry, from each row's own
    symmetry label (the dataset's table or the loader's per-instance label), else the
    category's default (:func:`posebench.categories.default_symmetry`; unknown categories:
    none)."""
    from posebench.categories import SYMMETRY, default_symmetry

    n = len(gt)
    own = np.asarray(gt.symmetry, dtype=object).reshape(n) if gt.symmetry is not None else \
        np.full(n, None, dtype=object)
    cats = np.asarray(gt.category, dtype=object).reshape(n)
    # the defaults, for every row at once (categories without an entry: none)
    known = np.fromiter((c in SYMMETRY for c in cats.tolist()), dtype=bool, count=n)
    label = np.full(n, "none", dtype=object)
    if known.any():
        vis = np.asarray(gt.handle_visible).reshape(n).astype(bool)
        label[known] = default_symmetry(cats[known], vis[known])
    mine = np.fromiter((x is not None for x in own.tolist()), dtype=bool, count=n)
    label[mine] = own[mine]
    return np.fromiter((bool(x != "none") for x in label.tolist()), dtype=bool, count=n)


def check_evalset(evalset) -> list[SanityWarning]:
    """:func:`check_boxes` on a loaded :class:`posebench.records.EvalSet` (nothing to check
    without GT); with no prediction at all, only :func:`coverage_warning`."""
    empty = coverage_warning(evalset)
    if empty is not None:  # one line, not one "no prediction for category ..." per category
        return [empty]
    if len(evalset.gt) == 0:
        return []
    out = check_boxes(evalset.gt, evalset.pred, tuple(evalset.categories),
                      symmetric=symmetric_rows(evalset.gt))
    return [_with_provenance(w, evalset) if w.code == "other-split" else w for w in out]


def _with_provenance(w: SanityWarning, evalset) -> SanityWarning:
    """The ``other-split`` warning with what tells the splits apart: the scored GT's
    fingerprint (``records.gt_sha256`` of the score file) and, when the predictions'
    ``meta.json`` records the data root they were made on and it is not the scored one, both."""
    import dataclasses

    sha = scored_gt_fingerprint(evalset)
    msg = (f"{w.message}; the scored GT's fingerprint is {sha} (records.gt_sha256 of a score "
           "file): compare it with a score file of the split the predictions were made on")
    nums = dict(w.numbers, gt_sha256=sha)
    scored = evalset.info.get("data_root")
    for key, root in recorded_data_roots(evalset.meta):
        if scored is not None and not _same_folder(root, scored):
            msg += (f"; meta.json says they were made on data root {root} ({key}), they were "
                    f"scored against {scored}")
            nums[key] = root
    return dataclasses.replace(w, message=msg, numbers=nums)


def scored_gt_fingerprint(evalset) -> str:
    """:func:`posebench.scoring.fingerprint.gt_fingerprint` of the GT the protocols score (as
    ``records.gt_sha256``): without the GT of another category than a Wild6D-layout video's."""
    from posebench.scoring.fingerprint import gt_fingerprint
    from posebench.datasets.registry import has_video_ids
    from posebench.scoring.pairs import _video_category

    gt = evalset.gt
    if has_video_ids(evalset.dataset):
        vc = [_video_category(f) for f in gt.image_id.tolist()]
        keep = np.array([v is None or v == c for v, c in zip(vc, gt.category.tolist())],
                        dtype=bool)
        if not keep.all():
            gt = gt.take(np.flatnonzero(keep))
    return gt_fingerprint(gt)


def recorded_data_roots(meta) -> list[tuple[str, str]]:
    """The data roots a predictions ``meta.json`` records (``posebench baseline`` writes
    ``baseline.data_root``, ``reponet predict`` ``reponet.data_root``): ``[(key, root)]``."""
    if not isinstance(meta, dict):
        return []
    out = [("data_root", meta["data_root"])] if isinstance(meta.get("data_root"), str) else []
    out += [(f"{k}.data_root", v["data_root"]) for k, v in meta.items()
            if isinstance(v, dict) and isinstance(v.get("data_root"), str)]
    return out


def _same_folder(a: str, b: str) -> bool:
    import os

    if os.path.normpath(a) == os.path.normpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False
