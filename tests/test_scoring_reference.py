"""Slow, literal reference implementations of the scoring protocols, and tests of them.

``legacy_compute_map`` follows the specification in ``docs/protocols.md`` (section *Legacy
protocols: specification*) line by line, with the
structure of the NOCS / Shape-Prior ``compute_mAP`` (loops per image, per class, per threshold,
per prediction, per GT). It shares no code with posebench or ``metrics``: corners, the legacy
"IoU", the errors and the AP are re-implemented here with plain loops. The golden tests of the
``nocs`` and ``nocs-fixed`` protocols compare the fast implementation with it.

``exact_compute_map`` is the same loop structure with the ``exact`` protocol's rules (exact IoU
and rotation error per pair from ``metrics``, no gating, content tie-breaks, grouped AP); it
checks the vectorised matching and aggregation, not the geometry.

Documented choices reproduced here (they are the posebench tie rule, see
``posebench/protocols/_legacy.py``): every ``argsort(x)[::-1]`` of the original is
``argsort(x, kind="stable")[::-1]`` and every ``argsort(x)`` is ``argsort(x, kind="stable")``;
the float32 IoU is compared with the Python-float threshold in float64, as NumPy 1.x did.

Also used by ``benchmarks/bench_score.py`` as the baseline.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

# the shared workload generators (also used by benchmarks/bench_score.py)
from posebench.testing.workloads import random_rotation, small_rotation  # noqa: F401

SYNSET = ["BG", "bottle", "bowl", "camera", "can", "laptop", "mug"]
SPD_DEGREES = list(range(0, 61, 1)) + [360]
SPD_CMS = [i / 2 for i in range(21)] + [100]
SPD_IOUS = [i / 100 for i in range(101)]


# --------------------------------------------------------------------------------------------
# Legacy geometry, literally
# --------------------------------------------------------------------------------------------
def ref_corners(size):
    """The 8 corners (+-x/2, +-y/2, +-z/2) as a (3, 8) array, in the legacy order."""
    x, y, z = size[0] / 2, size[1] / 2, size[2] / 2
    pts = [[+x, +y, +z], [+x, +y, -z], [-x, +y, +z], [-x, +y, -z],
           [+x, -y, +z], [+x, -y, -z], [-x, -y, +z], [-x, -y, -z]]
    return np.array(pts).transpose()


def ref_transform(coords, RT):
    """Map (3, N) points by a 4x4 matrix (homogeneous, divided by the last row)."""
    hom = np.vstack([coords, np.ones((1, coords.shape[1]), dtype=np.float32)])
    out = RT @ hom
    return out[:3, :] / out[3, :]


def ref_asym_iou(RT1, RT2, size1, size2, axis):
    b1 = ref_transform(ref_corners(size1), RT1)
    b2 = ref_transform(ref_corners(size2), RT2)
    mx1, mn1 = np.amax(b1, axis=axis), np.amin(b1, axis=axis)
    mx2, mn2 = np.amax(b2, axis=axis), np.amin(b2, axis=axis)
    omin = np.maximum(mn1, mn2)
    omax = np.minimum(mx1, mx2)
    if np.amin(omax - omin) < 0:
        inter = 0
    else:
        inter = np.prod(omax - omin)
    union = np.prod(mx1 - mn1) + np.prod(mx2 - mn2) - inter
    return inter / union


def ref_y_rotation(theta):
    return np.array([[np.cos(theta), 0, np.sin(theta), 0],
                     [0, 1, 0, 0],
                     [-np.sin(theta), 0, np.cos(theta), 0],
                     [0, 0, 0, 1]])


def ref_symmetric(cls_name, handle_visibility):
    return cls_name in ("bottle", "bowl", "can") or (cls_name == "mug" and handle_visibility == 0)


def ref_legacy_iou(RT1, RT2, size1, size2, cls_name, handle_visibility, axis):
    """Index 1 is the prediction (rotated when symmetric), index 2 the GT."""
    if ref_symmetric(cls_name, handle_visibility):
        n = 20
        best = 0
        for i in range(n):
            rotated = RT1 @ ref_y_rotation(2 * math.pi * i / float(n))
            best = max(best, ref_asym_iou(rotated, RT2, size1, size2, axis))
        return best
    return ref_asym_iou(RT1, RT2, size1, size2, axis)


def ref_pose_error(RT1, RT2, cls_name, handle_visibility):
    """(degrees, cm), cosine clipped to [-1, 1] (SPD)."""
    R1 = RT1[:3, :3] / np.cbrt(np.linalg.det(RT1[:3, :3]))
    T1 = RT1[:3, 3]
    R2 = RT2[:3, :3] / np.cbrt(np.linalg.det(RT2[:3, :3]))
    T2 = RT2[:3, 3]
    if ref_symmetric(cls_name, handle_visibility):
        y = np.array([0, 1, 0])
        y1, y2 = R1 @ y, R2 @ y
        cos = y1.dot(y2) / (np.linalg.norm(y1) * np.linalg.norm(y2))
    else:
        cos = (np.trace(R1 @ R2.transpose()) - 1) / 2
    theta = np.arccos(np.clip(cos, -1.0, 1.0)) * 180 / np.pi
    shift = np.linalg.norm(T1 - T2) * 100
    return np.array([theta, shift])


# --------------------------------------------------------------------------------------------
# Legacy matching and AP, literally
# --------------------------------------------------------------------------------------------
def ref_iou_matches(gt_ids, gt_RT, gt_size, gt_hv, pr_ids, pr_RT, pr_size, pr_scores,
                    thresholds, axis):
    num_pred, num_gt = len(pr_ids), len(gt_ids)
    indices = np.zeros(0, dtype=np.int64)
    if num_pred:
        indices = np.argsort(pr_scores, kind="stable")[::-1]
        pr_ids, pr_size, pr_RT = pr_ids[indices], pr_size[indices], pr_RT[indices]
    overlaps = np.zeros((num_pred, num_gt), dtype=np.float32)
    for i in range(num_pred):
        for j in range(num_gt):
            overlaps[i, j] = ref_legacy_iou(pr_RT[i], gt_RT[j], pr_size[i], gt_size[j],
                                            SYNSET[gt_ids[j]], gt_hv[j], axis)
    pred_matches = -1 * np.ones([len(thresholds), num_pred])
    gt_matches = -1 * np.ones([len(thresholds), num_gt])
    for s, thr in enumerate(thresholds):
        for i in range(num_pred):
            sorted_ixs = np.argsort(overlaps[i], kind="stable")[::-1]
            for j in sorted_ixs:
                if gt_matches[s, j] > -1:
                    continue
                iou = float(overlaps[i, j])  # NumPy 1.x: float32 scalar vs float in float64
                if iou < thr:
                    break
                if pr_ids[i] != gt_ids[j]:
                    continue
                if iou > thr:
                    gt_matches[s, j] = i
                    pred_matches[s, i] = j
                    break
    return gt_matches, pred_matches, indices


def ref_pose_matches(errors, pr_ids, gt_ids, degrees, cms):
    num_pred, num_gt = len(pr_ids), len(gt_ids)
    pred_matches = -1 * np.ones((len(degrees), len(cms), num_pred))
    gt_matches = -1 * np.ones((len(degrees), len(cms), num_gt))
    if num_pred == 0 or num_gt == 0:
        return gt_matches, pred_matches
    for d, dthr in enumerate(degrees):
        for s, cthr in enumerate(cms):
            for i in range(num_pred):
                order = np.argsort(np.sum(errors[i, :, :], axis=-1), kind="stable")
                for j in order:
                    if gt_matches[d, s, j] > -1 or pr_ids[i] != gt_ids[j]:
                        continue
                    if errors[i, j, 0] > dthr or errors[i, j, 1] > cthr:
                        continue
                    gt_matches[d, s, j] = i
                    pred_matches[d, s, i] = j
                    break
    return gt_matches, pred_matches


def ref_ap_acc(pred_matches, pred_scores, n_gt):
    """VOC AP with float32 recall and SPD's accuracy, as in the spec."""
    order = np.argsort(pred_scores, kind="stable")[::-1]
    pm = pred_matches[order]
    with np.errstate(divide="ignore", invalid="ignore"):
        precisions = np.cumsum(pm > -1) / (np.arange(len(pm)) + 1)
        recalls = np.cumsum(pm > -1).astype(np.float32) / n_gt
        precisions = np.concatenate([[0], precisions, [0]])
        recalls = np.concatenate([[0], recalls, [1]])
        for i in range(len(precisions) - 2, -1, -1):
            precisions[i] = np.maximum(precisions[i], precisions[i + 1])
        idx = np.where(recalls[:-1] != recalls[1:])[0] + 1
        ap = np.sum((recalls[idx] - recalls[idx - 1]) * precisions[idx])
        acc = np.sum(pm > -1) / len(pm)
    return ap, acc


def legacy_compute_map(results, axis=0, classes=(1, 2, 3, 4, 5, 6), ious=SPD_IOUS,
                       degrees=SPD_DEGREES, cms=SPD_CMS):
    """The NOCS/SPD ``compute_mAP(use_matches_for_pose=True, iou_pose_thres=0.1)``.

    Args:
        results: list of per-image dicts with ``gt_class_ids, gt_RTs, gt_scales,
            gt_handle_visibility, pred_class_ids, pred_RTs, pred_scales, pred_scores``.
        axis: 0 for ``nocs``, 1 for ``nocs-fixed``.
        classes: the class ids averaged in the mean.

    Returns:
        dict of ``iou_aps (len(classes)+1, Ti)``, ``pose_aps (len(classes)+1, D, C)`` and the
        accuracies, last row the mean (fractions).
    """
    gate = list(ious).index(0.1)
    iou_pm = {c: [] for c in classes}
    iou_ps = {c: [] for c in classes}
    iou_ng = {c: 0 for c in classes}
    pose_pm = {c: [] for c in classes}
    pose_ps = {c: [] for c in classes}
    pose_ng = {c: 0 for c in classes}
    for res in results:
        gt_ids = np.asarray(res["gt_class_ids"]).astype(np.int32)
        gt_RT = np.asarray(res["gt_RTs"], dtype=np.float64).reshape(-1, 4, 4)
        gt_size = np.asarray(res["gt_scales"], dtype=np.float64).reshape(-1, 3)
        gt_hv = np.asarray(res["gt_handle_visibility"]).reshape(-1)
        pr_ids = np.asarray(res["pred_class_ids"]).astype(np.int32)
        pr_RT = np.asarray(res["pred_RTs"], dtype=np.float64).reshape(-1, 4, 4)
        pr_size = np.asarray(res["pred_scales"], dtype=np.float64).reshape(-1, 3)
        pr_scores = np.asarray(res["pred_scores"]).reshape(-1)
        for cls in classes:
            gsel, psel = gt_ids == cls, pr_ids == cls
            c_gt_ids, c_gt_RT, c_gt_size = gt_ids[gsel], gt_RT[gsel], gt_size[gsel]
            c_gt_hv = gt_hv[gsel] if SYNSET[cls] == "mug" else np.ones(int(gsel.sum()))
            c_pr_ids, c_pr_RT, c_pr_size = pr_ids[psel], pr_RT[psel], pr_size[psel]
            c_pr_scores = pr_scores[psel]
            gm, pm, order = ref_iou_matches(c_gt_ids, c_gt_RT, c_gt_size, c_gt_hv, c_pr_ids,
                                            c_pr_RT, c_pr_size, c_pr_scores, ious, axis)
            if len(order):
                c_pr_ids, c_pr_RT, c_pr_scores = c_pr_ids[order], c_pr_RT[order], \
                    c_pr_scores[order]
            iou_pm[cls].append(pm)
            iou_ps[cls].append(np.tile(c_pr_scores, (len(ious), 1)))
            iou_ng[cls] += gm.shape[1]
            # pose gating: IoU matches at 0.1 only
            keep_p = pm[gate, :] > -1
            keep_g = gm[gate, :] > -1
            c_pr_ids, c_pr_RT, c_pr_scores = c_pr_ids[keep_p], c_pr_RT[keep_p], \
                c_pr_scores[keep_p]
            c_gt_ids, c_gt_RT, c_gt_hv = c_gt_ids[keep_g], c_gt_RT[keep_g], c_gt_hv[keep_g]
            errors = np.zeros((len(c_pr_ids), len(c_gt_ids), 2))
            for i in range(len(c_pr_ids)):
                for j in range(len(c_gt_ids)):
                    errors[i, j, :] = ref_pose_error(c_pr_RT[i], c_gt_RT[j],
                                                     SYNSET[c_gt_ids[j]], c_gt_hv[j])
            gmp, pmp = ref_pose_matches(errors, c_pr_ids, c_gt_ids, degrees, cms)
            pose_pm[cls].append(pmp)
            pose_ps[cls].append(c_pr_scores)
            pose_ng[cls] += gmp.shape[2]
    nc = len(classes)
    iou_aps = np.zeros((nc + 1, len(ious)))
    iou_acc = np.zeros((nc + 1, len(ious)))
    pose_aps = np.zeros((nc + 1, len(degrees), len(cms)))
    pose_acc = np.zeros((nc + 1, len(degrees), len(cms)))
    for k, cls in enumerate(classes):
        pm_all = np.concatenate(iou_pm[cls], axis=1) if iou_pm[cls] else np.zeros((len(ious), 0))
        ps_all = np.concatenate(iou_ps[cls], axis=1) if iou_ps[cls] else np.zeros((len(ious), 0))
        for s in range(len(ious)):
            iou_aps[k, s], iou_acc[k, s] = ref_ap_acc(pm_all[s], ps_all[s], iou_ng[cls])
        pp_all = np.concatenate(pose_pm[cls], axis=2) if pose_pm[cls] else \
            np.zeros((len(degrees), len(cms), 0))
        pps_all = np.concatenate(pose_ps[cls]) if pose_ps[cls] else np.zeros(0)
        for i in range(len(degrees)):
            for j in range(len(cms)):
                pose_aps[k, i, j], pose_acc[k, i, j] = ref_ap_acc(pp_all[i, j], pps_all,
                                                                  pose_ng[cls])
    with np.errstate(invalid="ignore"):
        iou_aps[-1] = np.mean(iou_aps[:-1], axis=0)
        iou_acc[-1] = np.mean(iou_acc[:-1], axis=0)
        pose_aps[-1] = np.mean(pose_aps[:-1], axis=0)
        pose_acc[-1] = np.mean(pose_acc[:-1], axis=0)
    return {"iou_aps": iou_aps, "pose_aps": pose_aps, "iou_acc": iou_acc, "pose_acc": pose_acc}


# --------------------------------------------------------------------------------------------
# The exact protocol, with the same loop structure
# --------------------------------------------------------------------------------------------
def _content_key(R, t, size, extra=()):
    return tuple(t.tolist()) + tuple(size.tolist()) + tuple(R.ravel().tolist()) + tuple(extra)


def ref_group_ap(tp, scores, n_gt):
    """VOC all-point AP with equal scores grouped (points only at group ends), float64."""
    if n_gt == 0:
        return float("nan")
    order = sorted(range(len(scores)), key=lambda i: -scores[i])
    rec, prec = [0.0], [0.0]
    n_tp = 0
    for r, i in enumerate(order):
        n_tp += bool(tp[i])
        last = r == len(order) - 1 or scores[order[r + 1]] != scores[i]
        if last:
            rec.append(n_tp / n_gt)
            prec.append(n_tp / (r + 1))
    rec.append(1.0)
    prec.append(0.0)
    for i in range(len(prec) - 2, -1, -1):
        prec[i] = max(prec[i], prec[i + 1])
    return sum((rec[i] - rec[i - 1]) * prec[i] for i in range(1, len(rec)) if rec[i] != rec[i - 1])


def exact_compute_map(frames, gt, pred, categories, symmetric_fn, ious=SPD_IOUS,
                      degrees=SPD_DEGREES, cms=SPD_CMS, gated=False):
    """The ``exact`` protocol with plain loops (per image, class, threshold, pred, GT).

    Args:
        frames: frame ids; gt, pred: ``BoxTable``s; categories: the category names.
        symmetric_fn: ``(category, handle_visible) -> bool``.
        gated: pose over IoU-0.1 matches only (the reported gated variant).

    Returns:
        ``{"iou_aps": (C+1, Ti), "pose_aps": (C+1, D, Cm)}`` fractions, last row the mean.
    """
    import metrics

    C = len(categories)
    iou_tp = {c: [[] for _ in ious] for c in categories}
    iou_sc = {c: [] for c in categories}
    pose_tp = {c: [[[] for _ in cms] for _ in degrees] for c in categories}
    pose_sc = {c: [] for c in categories}
    n_gt = {c: 0 for c in categories}
    n_gt_pose = {c: 0 for c in categories}
    for f in frames:
        for c in categories:
            gi = [j for j in range(len(gt)) if gt.image_id[j] == f and gt.category[j] == c]
            pi = [i for i in range(len(pred)) if pred.image_id[i] == f and pred.category[i] == c]
            gi.sort(key=lambda j: _content_key(gt.R[j], gt.t[j], gt.size[j],
                                               (float(gt.handle_visible[j]),)))
            pi.sort(key=lambda i: (-pred.score[i],) + _content_key(
                pred.R[i], pred.t[i], pred.size[i], (float(pred.handle_visible[i]),)))
            n_gt[c] += len(gi)
            iou = np.zeros((len(pi), len(gi)))
            err = np.zeros((len(pi), len(gi), 2))
            for a, i in enumerate(pi):
                for b, j in enumerate(gi):
                    sym = symmetric_fn(c, gt.handle_visible[j])
                    args = (pred.R[i][None], pred.t[i][None], pred.size[i][None],
                            gt.R[j][None], gt.t[j][None], gt.size[j][None])
                    if sym:
                        iou[a, b] = float(metrics.iou_3d_symmetric(*args, axis="y")[0])
                    else:
                        iou[a, b] = float(metrics.iou_3d(*args)[0])
                    err[a, b, 0] = float(metrics.rotation_error_deg(
                        pred.R[i][None], gt.R[j][None], symmetry="y" if sym else "none")[0])
                    err[a, b, 1] = float(metrics.translation_error_cm(pred.t[i][None],
                                                                      gt.t[j][None])[0])
            gate_p, gate_g = [False] * len(pi), set()
            for s, thr in enumerate(ious):
                used = set()
                hits = []
                for a in range(len(pi)):
                    cand = sorted(range(len(gi)), key=lambda b: (-iou[a, b], b))
                    hit = False
                    for b in cand:
                        if b in used:
                            continue
                        if iou[a, b] >= thr and iou[a, b] > 0:
                            used.add(b)
                            hit = True
                            break
                    hits.append(hit)
                iou_tp[c][s] += hits
                if thr == 0.1:
                    gate_p, gate_g = hits, set(used)
            iou_sc[c] += [pred.score[i] for i in pi]
            keep_p = [a for a in range(len(pi)) if (not gated) or gate_p[a]]
            keep_g = [b for b in range(len(gi)) if (not gated) or b in gate_g]
            n_gt_pose[c] += len(keep_g)
            for d, dthr in enumerate(degrees):
                for s, cthr in enumerate(cms):
                    used = set()
                    for a in keep_p:
                        cand = sorted(keep_g, key=lambda b: (err[a, b, 0] + err[a, b, 1], b))
                        hit = False
                        for b in cand:
                            if b in used:
                                continue
                            if err[a, b, 0] <= dthr and err[a, b, 1] <= cthr:
                                used.add(b)
                                hit = True
                                break
                        pose_tp[c][d][s].append(hit)
            pose_sc[c] += [pred.score[pi[a]] for a in keep_p]
    iou_aps = np.zeros((C + 1, len(ious)))
    pose_aps = np.zeros((C + 1, len(degrees), len(cms)))
    for k, c in enumerate(categories):
        for s in range(len(ious)):
            iou_aps[k, s] = ref_group_ap(iou_tp[c][s], iou_sc[c], n_gt[c])
        for d in range(len(degrees)):
            for s in range(len(cms)):
                pose_aps[k, d, s] = ref_group_ap(pose_tp[c][d][s], pose_sc[c], n_gt_pose[c])
    iou_aps[-1] = np.mean(iou_aps[:-1], axis=0)
    pose_aps[-1] = np.mean(pose_aps[:-1], axis=0)
    return {"iou_aps": iou_aps, "pose_aps": pose_aps}


# --------------------------------------------------------------------------------------------
# Fixtures: NOCS-style per-image results, and conversions to / from an EvalSet
# --------------------------------------------------------------------------------------------
def _legacy_box(rng, R, t, size, convention):
    """(RT, scale) of a metric box in the metric ([R|t], size) or NOCS (sR, size/s) form."""
    RT = np.eye(4)
    RT[:3, 3] = t
    if convention == "nocs":
        s = float(np.linalg.norm(size))
        RT[:3, :3] = s * R
        return RT, size / s
    RT[:3, :3] = R
    return RT, size.copy()


def make_results(seed, n_images=20, ties=False, max_objects=4):
    """Random NOCS-style per-image results dicts (both pose conventions, mixed per image).

    Per image: 0..max_objects GTs (classes may repeat), predictions that perturb GTs by up to
    ~20 deg / 6 cm / 25 % size (some GTs missed, some detected twice), false positives on
    random boxes (also on frames without GT), failed alignments (identity matrix), class
    confusions, mug handle visibility 0 or 1. ``ties=True`` rounds scores to one decimal.
    """
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_images):
        conv = "nocs" if rng.random() < 0.5 else "metric"
        n = int(rng.integers(0, max_objects + 1))
        gt = []
        for _ in range(n):
            cls = int(rng.integers(1, 7))
            R = random_rotation(rng)
            t = rng.uniform([-0.3, -0.3, 0.5], [0.3, 0.3, 1.5])
            size = rng.uniform(0.05, 0.3, size=3)
            gt.append((cls, R, t, size, int(rng.random() < 0.5)))
        preds = []
        for cls, R, t, size, _ in gt:
            for _ in range(int(rng.choice([0, 1, 1, 1, 2]))):
                Rp = small_rotation(rng, rng.choice([3, 8, 20])) @ R
                tp = t + rng.normal(size=3) * rng.choice([0.005, 0.02, 0.06])
                sp = size * rng.uniform(0.75, 1.25, size=3)
                pc = cls if rng.random() < 0.9 else int(rng.integers(1, 7))
                preds.append((pc, Rp, tp, sp))
        for _ in range(int(rng.integers(0, 3))):
            preds.append((int(rng.integers(1, 7)), random_rotation(rng),
                          rng.uniform([-0.3, -0.3, 0.5], [0.3, 0.3, 1.5]),
                          rng.uniform(0.05, 0.3, size=3)))
        rec = {"gt_class_ids": np.array([g[0] for g in gt], dtype=np.int64),
               "gt_handle_visibility": np.array([g[4] for g in gt], dtype=np.int64)}
        boxes = [_legacy_box(rng, g[1], g[2], g[3], conv) for g in gt]
        rec["gt_RTs"] = np.array([b[0] for b in boxes]).reshape(-1, 4, 4)
        rec["gt_scales"] = np.array([b[1] for b in boxes]).reshape(-1, 3)
        pboxes = []
        for pc, Rp, tp, sp in preds:
            if rng.random() < 0.05:  # failed alignment
                pboxes.append((np.eye(4), sp / np.linalg.norm(sp) if conv == "nocs" else sp))
            else:
                pboxes.append(_legacy_box(rng, Rp, tp, sp, conv))
        rec["pred_class_ids"] = np.array([p[0] for p in preds], dtype=np.int64)
        rec["pred_RTs"] = np.array([b[0] for b in pboxes]).reshape(-1, 4, 4)
        rec["pred_scales"] = np.array([b[1] for b in pboxes]).reshape(-1, 3)
        sc = rng.uniform(0.05, 1.0, size=len(preds))
        if ties:
            sc = np.round(sc, 1)
        rec["pred_scores"] = sc.astype(np.float32)
        out.append(rec)
    return out


def _metric_from_legacy(RT, scale):
    M = RT[:, :3, :3]
    s = np.cbrt(np.linalg.det(M)) if len(M) else np.zeros(0)
    R = M / s[:, None, None] if len(M) else np.zeros((0, 3, 3))
    return R, RT[:, :3, 3].copy(), scale * s[:, None] if len(M) else np.zeros((0, 3))


def results_to_evalset(results, dataset="real275", categories=tuple(SYNSET[1:]), frame_ids=None):
    """An EvalSet from per-image results dicts (every image an evaluation frame); keeps
    ``RT``/``scale`` exactly and derives the metric ``R, t, size``."""
    from posebench.records import BoxTable, EvalSet

    frames = list(frame_ids) if frame_ids is not None else \
        [f"img_{i:05d}" for i in range(len(results))]
    tables = {"gt": [], "pred": []}
    for f, res in zip(frames, results):
        for kind in ("gt", "pred"):
            ids = np.asarray(res[f"{kind}_class_ids"]).reshape(-1)
            RT = np.asarray(res[f"{kind}_RTs"], dtype=np.float64).reshape(-1, 4, 4)
            sc = np.asarray(res[f"{kind}_scales"], dtype=np.float64).reshape(-1, 3)
            R, t, size = _metric_from_legacy(RT, sc)
            kw = {}
            if kind == "gt":
                kw["handle_visible"] = np.asarray(res["gt_handle_visibility"]).reshape(-1) != 0
            else:
                kw["score"] = np.asarray(res["pred_scores"], dtype=np.float64).reshape(-1)
            tables[kind].append(BoxTable.from_poses(
                [f] * len(ids), [SYNSET[i] for i in ids], R, t, size, RT=RT, scale=sc, **kw))
    return EvalSet(dataset=dataset, categories=tuple(categories), frames=frames,
                   gt=BoxTable.concat(tables["gt"]), pred=BoxTable.concat(tables["pred"]))


def evalset_to_results(es):
    """Per-image results dicts (in ``es.frames`` order) from an EvalSet's legacy columns."""
    ids = {c: SYNSET.index(c) for c in SYNSET[1:]}
    out = []
    gt_rows = {f: [] for f in es.frames}
    pr_rows = {f: [] for f in es.frames}
    for i, f in enumerate(es.gt.image_id):
        gt_rows[f].append(i)
    for i, f in enumerate(es.pred.image_id):
        pr_rows[f].append(i)
    for f in es.frames:
        g, p = np.array(gt_rows[f], dtype=np.int64), np.array(pr_rows[f], dtype=np.int64)
        out.append({
            "gt_class_ids": np.array([ids[c] for c in es.gt.category[g]], dtype=np.int64),
            "gt_RTs": es.gt.RT[g], "gt_scales": es.gt.scale[g],
            "gt_handle_visibility": es.gt.handle_visible[g].astype(np.int64),
            "pred_class_ids": np.array([ids[c] for c in es.pred.category[p]], dtype=np.int64),
            "pred_RTs": es.pred.RT[p], "pred_scales": es.pred.scale[p],
            "pred_scores": es.pred.score[p].astype(np.float32),
        })
    return out


# --------------------------------------------------------------------------------------------
# Tests of the reference itself (hand-computed values)
# --------------------------------------------------------------------------------------------
def _rt(t, R=np.eye(3), s=1.0):
    M = np.eye(4)
    M[:3, :3] = s * R
    M[:3, 3] = t
    return M


def test_ref_asym_iou_axis1_is_aabb_iou():
    # Two axis-aligned unit cubes shifted by 0.5 along x: AABB IoU = 0.5 / 1.5.
    v = ref_asym_iou(_rt([0, 0, 0]), _rt([0.5, 0, 0]), np.ones(3), np.ones(3), axis=1)
    assert v == pytest.approx(1 / 3)


def test_ref_asym_iou_axis0_is_not_a_volume():
    # Axis 0: max/min over x,y,z of each corner. Cube [1,2]^3 vs cube shifted by 0.5 in x.
    RT1, RT2 = _rt([1.5, 1.5, 1.5]), _rt([2.0, 1.5, 1.5])
    c1 = ref_transform(ref_corners(np.ones(3)), RT1)
    c2 = ref_transform(ref_corners(np.ones(3)), RT2)
    mx1, mn1, mx2, mn2 = c1.max(0), c1.min(0), c2.max(0), c2.min(0)
    inter = np.prod(np.minimum(mx1, mx2) - np.maximum(mn1, mn2))
    want = inter / (np.prod(mx1 - mn1) + np.prod(mx2 - mn2) - inter)
    got = ref_asym_iou(RT1, RT2, np.ones(3), np.ones(3), axis=0)
    assert got == pytest.approx(want)
    assert abs(got - 1 / 3) > 1e-3  # it is not the volume IoU


def test_ref_ap_hand_case():
    # TP pattern [1, 0, 1] with 3 GTs: recall 1/3, 1/3, 2/3; precision 1, 1/2, 2/3.
    ap, acc = ref_ap_acc(np.array([0, -1, 1]), np.array([0.9, 0.8, 0.7]), 3)
    assert ap == pytest.approx(1 / 3 * 1 + 1 / 3 * 2 / 3, abs=1e-7)
    assert acc == pytest.approx(2 / 3)


def test_ref_group_ap_ties_are_one_point():
    # Two predictions with equal scores, one TP, 1 GT: a single point (recall 1, precision 1/2).
    assert ref_group_ap([True, False], [0.5, 0.5], 1) == pytest.approx(0.5)
    assert ref_group_ap([False, True], [0.5, 0.5], 1) == pytest.approx(0.5)


def test_ref_legacy_map_perfect_and_miss():
    R = np.eye(3)
    gt_RT = np.stack([_rt([0.1, 0.0, 1.0], R), _rt([-0.2, 0.1, 1.2], R)])
    res = {"gt_class_ids": np.array([3, 3]), "gt_RTs": gt_RT,
           "gt_scales": np.array([[0.1, 0.2, 0.15], [0.12, 0.1, 0.2]]),
           "gt_handle_visibility": np.array([1, 1]),
           "pred_class_ids": np.array([3]), "pred_RTs": gt_RT[:1],
           "pred_scales": np.array([[0.1, 0.2, 0.15]]), "pred_scores": np.array([0.9])}
    out = legacy_compute_map([res], axis=1, classes=(3,))
    # One of two GTs found: recall 1/2 at precision 1 -> IoU AP 0.5 ...
    assert out["iou_aps"][0, 50] == pytest.approx(0.5)
    # ... but the pose numbers only count the GT matched at IoU 0.1 (the legacy gating): 1.
    assert out["pose_aps"][0, 5, 10] == pytest.approx(1.0)
