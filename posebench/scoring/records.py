"""Stage 4 of the scoring pipeline: the per-prediction ``records`` and the ``summaries`` of a
score file (written by :func:`records_and_summaries`, which :mod:`posebench.scoring.engine`
calls once per evaluation).

The ``records`` block (format: ``docs/statistics.md``, "What a score file carries") keeps, per
prediction, its frame, category, score, rank in the AP order and its match outcome at each
headline threshold; per (frame, category) its GT count; per frame its resampling unit
(:func:`unit_of`). :mod:`posebench.statistics` reads it back (``Records``) for the bootstrap;
:data:`RECORDS_VERSION` and :data:`OUTCOME_BITS` are the definitions both sides use.
The ``summaries`` are the matched pairs' mean IoU and errors and the areas under the accuracy
curves, per category and the mean.
"""
from __future__ import annotations

import numpy as np

from posebench.protocols.headline import HEADLINE_KEYS
from posebench.scoring.fingerprint import FINGERPRINT_VERSION, frames_fingerprint, gt_fingerprint
from posebench.scoring.thresholds import headline_indices, thr_index

__all__ = ["RECORDS_VERSION", "OUTCOME_BITS", "unit_of", "ap_ranking", "records_and_summaries",
           "records_of", "summaries_of"]

RECORDS_VERSION = 1
#: Bit ``HEADLINE_KEYS.index(k)`` of ``outcome`` = matched at headline threshold ``k``.
OUTCOME_BITS = {k: i for i, k in enumerate(HEADLINE_KEYS)}


def records_and_summaries(pairs, matches, numbers, proto, dataset: str) -> tuple[dict, dict]:
    """Stage 4: ``(records, summaries)`` of one evaluation, from stage 1's pairs, stage 2's
    :class:`~posebench.scoring.matching.Matches` and stage 3's
    :class:`~posebench.scoring.aggregate.CategoryNumbers` (the accuracy curves of the
    summaries' areas)."""
    return (records_of(pairs, matches, proto, dataset),
            summaries_of(pairs, matches, proto, numbers.iou.acc, numbers.pose["pose"].acc))


# ----- resampling units ----------------------------------------------------------------------
def unit_of(dataset: str, frame_id: str) -> tuple[str, str]:
    """``(unit, kind)`` a frame is resampled with: ``("<cat>/<obj>/<seq>", "video")`` for
    Wild6D-layout ids, ``("scene_<n>", "scene")`` (REAL275), ``("<scene>", "scene")``
    (CAMERA25); otherwise the frame itself."""
    return _unit_fn(dataset)(frame_id)


def _unit_fn(dataset: str):
    """:func:`unit_of` of ``dataset`` as a function of the frame id (the dataset looked up
    once)."""
    from posebench.datasets.registry import find_dataset

    ds = find_dataset(dataset)
    if ds is None:               # an evaluation set under a name no dataset has: frames
        return lambda frame_id: (str(frame_id), "frame")
    return ds.unit_of


def _join(a) -> str:
    return " ".join(map(str, np.asarray(a, dtype=np.int64).tolist()))


def _rle(tp: np.ndarray) -> str:
    """The true-positive thresholds ``tp (T, M)`` of each prediction as runs of threshold
    indices: predictions separated by spaces, runs ``start:stop`` by commas, ``-`` for none."""
    T, M = tp.shape
    if M == 0:
        return ""
    pad = np.zeros((M, T + 2), dtype=np.int8)
    pad[:, 1:-1] = tp.T
    m, pos = np.nonzero(np.diff(pad, axis=1))          # run starts and stops, by prediction
    owner = m[0::2]
    # one token per run, "-" for a prediction without one, in prediction order; each followed
    # by "," (more runs of the same prediction) or " " (the next prediction)
    n_runs = np.bincount(owner, minlength=M)
    width = np.maximum(n_runs, 1)
    first = np.cumsum(width) - width                    # each prediction's first token
    tok = np.full(int(width.sum()), "-", dtype=object)
    tok[first[owner] + np.arange(len(owner)) - (np.cumsum(n_runs) - n_runs)[owner]] = [
        f"{a}:{b}," for a, b in zip(pos[0::2].tolist(), pos[1::2].tolist())]
    tok[first[n_runs == 0]] = "-,"
    last = first + width - 1
    tok[last] = [t[:-1] + " " for t in tok[last].tolist()]
    return "".join(tok.tolist())[:-1]


def ap_ranking(proto, scores: np.ndarray) -> tuple[np.ndarray, str]:
    """``(order, ties)``: the order in which ``proto``'s AP ranks predictions of one category
    given their ``scores`` (in matching order), and ``"group"`` (equal scores form one
    precision/recall point) or ``"each"`` (one point per prediction)."""
    fn = getattr(proto, "ap_ranking", None)
    if fn is not None:
        return fn(scores)
    from posebench.protocols._legacy import LegacyProtocol

    scores = np.asarray(scores, dtype=np.float64)
    if getattr(proto, "name", "") == "wild6d-official":
        import metrics

        return metrics.argsort_numpy1_desc(scores), "each"
    if isinstance(proto, LegacyProtocol):
        return np.argsort(scores, kind="stable")[::-1], "each"
    return np.argsort(-scores, kind="stable"), "group"


# ----- records (written into every score file) -----------------------------------------------
def _matched_pairs(pairs, matches, proto, t_index: int) -> np.ndarray:
    """Pair index of each prediction's IoU match at threshold ``t_index`` (-1: unmatched): the
    greedy rule replayed for that one threshold (and checked against the vectorised matching)."""
    lay, pv = pairs.layout, pairs.values
    K = lay.n_pairs
    out = np.full(lay.n_pred, -1, dtype=np.int64)
    if K == 0:
        return out
    keys = proto.iou_pref(pv.iou, pairs.gt_rank)
    order = np.lexsort(tuple(keys) + (lay.pair_pred,))
    ok = np.asarray(proto.iou_cond(pv.iou, proto.iou_thresholds[t_index:t_index + 1]))[0]
    tp = matches.iou_tp[t_index]
    # A matched prediction with a single candidate GT matched that pair (its group has one GT).
    n_cand = np.bincount(lay.pair_pred, minlength=lay.n_pred)
    single = tp & (n_cand == 1)
    first_pair = np.searchsorted(lay.pair_pred, np.arange(lay.n_pred))  # pairs are by prediction
    out[single] = first_pair[single]
    # The others: replay the greedy rule over their groups' pairs, in matching order.
    multi = np.flatnonzero(tp & (n_cand > 1))
    if len(multi):
        taken = np.zeros(lay.n_gt, dtype=bool)
        sel = order[np.isin(lay.pair_pred[order], multi)]
        pp, pg, okl = lay.pair_pred[sel].tolist(), lay.pair_gt[sel].tolist(), ok[sel].tolist()
        for k, (p, g) in enumerate(zip(pp, pg)):
            if out[p] >= 0 or taken[g] or not okl[k]:
                continue
            out[p] = sel[k]
            taken[g] = True
    if not np.array_equal(out >= 0, tp):  # pragma: no cover - the two matchings disagree
        raise AssertionError("replayed matching differs from the vectorised one")
    return out


def records_of(pairs, matches, proto, dataset: str) -> dict:
    """The ``records`` block of a score file (see the module docstring and docs/statistics.md).

    Columns are space-separated integers (or ``repr`` floats for ``score``) to stay small.
    """
    lay = pairs.layout
    heads = headline_indices(proto)
    M = lay.n_pred
    outcome = np.zeros(M, dtype=np.int64)
    for key, (kind, idx) in heads.items():
        tp = matches.iou_tp[idx] if kind == "iou" else matches.pose_tp["pose"][idx]
        outcome |= tp.astype(np.int64) << OUTCOME_BITS[key]
    gated = matches.gated["pose"]
    gate_p = matches.gate.pred if gated else np.ones(M, dtype=bool)
    gate_g = matches.gate.gt if gated else np.ones(lay.n_gt, dtype=bool)

    score = lay.pred.score
    rank_iou = np.full(M, -1, dtype=np.int64)
    rank_pose = np.full(M, -1, dtype=np.int64)
    ties = "group"
    for c in range(len(lay.categories)):
        ps = lay.pred_slices[c]
        idx = np.arange(ps.start, ps.stop)
        order, ties = ap_ranking(proto, score[idx])
        rank_iou[idx[order]] = np.arange(len(idx))
        sub = idx[gate_p[idx]]
        order, _ = ap_ranking(proto, score[sub])
        rank_pose[sub[order]] = np.arange(len(sub))

    # GT per (frame, category), and per frame its unit
    key = lay.gt_frame * max(len(lay.categories), 1) + lay.gt_cat
    uk, inv = np.unique(key, return_inverse=True)
    n_all = np.bincount(inv.reshape(-1), minlength=len(uk))
    n_gate = np.bincount(inv.reshape(-1), weights=gate_g.astype(np.float64),
                         minlength=len(uk)).astype(np.int64)
    nc = max(len(lay.categories), 1)
    units, kinds, frame_unit = [], set(), []
    index = {}
    unit = _unit_fn(dataset)
    for f in lay.frames:
        u, kind = unit(f)
        kinds.add(kind)
        if u not in index:
            index[u] = len(units)
            units.append(u)
        frame_unit.append(index[u])
    kind = kinds.pop() if len(kinds) == 1 else "frame"
    return {
        "version": RECORDS_VERSION,
        "unit": kind,
        "units": units,
        "frame_unit": _join(frame_unit),
        "fingerprint_version": FINGERPRINT_VERSION,
        "frames_sha256": frames_fingerprint(lay.frames),
        "gt_sha256": gt_fingerprint(lay.gt),
        "ap_ties": ties,
        "pose_gated": bool(gated),
        "outcome_bits": list(HEADLINE_KEYS),
        "pred": {
            "frame": _join(lay.pred_frame), "category": _join(lay.pred_cat),
            "score": " ".join(map(repr, np.asarray(score, dtype=np.float64).tolist())),
            "rank": _join(rank_iou), "rank_pose": _join(rank_pose),
            "outcome": _join(outcome),
        },
        "gt": {"frame": _join(uk // nc), "category": _join(uk % nc), "count": _join(n_all),
               "count_pose": _join(n_gate)},
        # true positives along the plotted curves (for bands): every IoU threshold; every
        # degree threshold at the last cm threshold; every cm threshold at the last degree one
        "curves": {"iou": _rle(matches.iou_tp),
                   "degree": _rle(matches.pose_tp["pose"][len(proto.cm_thresholds) - 1::
                                                          len(proto.cm_thresholds)]),
                   "cm": _rle(matches.pose_tp["pose"][-len(proto.cm_thresholds):])},
    }


def summaries_of(pairs, matches, proto, evaluation_acc_iou, evaluation_acc_pose) -> dict:
    """Per category and the mean: ``matched`` (pairs matched at the gate IoU), ``mean_iou``
    (protocol IoU, percent), ``mean_deg`` / ``median_deg``, ``mean_cm`` / ``median_cm`` of
    those pairs, and ``auc_iou``, ``auc_deg``, ``auc_cm``: the area under the accuracy (SPD Acc)
    curve over IoU 0..1, 0..60 degrees (at the last cm threshold), 0..10 cm (at the last degree
    threshold), normalised to percent of the range."""
    lay, pv = pairs.layout, pairs.values
    t = thr_index(proto.iou_thresholds, proto.gating.iou)
    pk = _matched_pairs(pairs, matches, proto, t)
    D, Cm, I = proto.degree_thresholds, proto.cm_thresholds, proto.iou_thresholds
    d_in = D <= 60
    c_in = Cm <= 10
    out = {}
    keys = ("matched", "mean_iou", "mean_deg", "median_deg", "mean_cm", "median_cm",
            "auc_iou", "auc_deg", "auc_cm")

    def nanstat(fn, a):
        a = a[~np.isnan(a)]
        return None if len(a) == 0 else float(fn(a))

    def auc(x, y):
        y = np.asarray(y, dtype=np.float64)
        if np.isnan(y).any():
            return None
        return float(np.trapezoid(y, x) / (x[-1] - x[0]) * 100.0) if hasattr(np, "trapezoid") \
            else float(np.trapz(y, x) / (x[-1] - x[0]) * 100.0)

    for c, cat in enumerate(lay.categories):
        ps = lay.pred_slices[c]
        sel = pk[ps.start:ps.stop]
        sel = sel[sel >= 0]
        iou, deg, cm = pv.iou[sel], pv.deg[sel], pv.cm[sel]
        out[cat] = {
            "matched": int(len(sel)),
            "mean_iou": nanstat(np.mean, iou * 100.0),
            "mean_deg": nanstat(np.mean, deg), "median_deg": nanstat(np.median, deg),
            "mean_cm": nanstat(np.mean, cm), "median_cm": nanstat(np.median, cm),
            "auc_iou": auc(I, evaluation_acc_iou[c]),
            "auc_deg": auc(D[d_in], evaluation_acc_pose[c][d_in, -1]),
            "auc_cm": auc(Cm[c_in], evaluation_acc_pose[c][-1, c_in]),
        }
    mean = {}
    for k in keys:
        vals = [out[c][k] for c in lay.categories]
        if k == "matched":
            mean[k] = int(sum(vals))
        else:
            mean[k] = None if (not vals or any(v is None for v in vals)) else float(np.mean(vals))
    out["mean"] = mean
    return out
