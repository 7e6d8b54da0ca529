"""Greedy matching of predictions to GTs, for many thresholds at once (no geometry, no AP).

The rule (NOCS lineage, and posebench's ``exact`` protocol with its own conditions and orders):
within each (image, category) group, predictions are processed in matching order; each one
takes the *first* GT in its own preference order that is still unmatched and satisfies the
threshold condition, or nothing. Every threshold is an independent matching.

Vectorisation: groups are bucketed by their number of GTs ``n`` and their number of predictions
(1, 2, 3-4, 5-8, ...: padding below 2x); in a bucket, step ``k`` processes the ``k``-th
prediction of every group that has one, for all thresholds at once, on ``(T, groups, n)``
boolean arrays (at most ``_GROUP_CHUNK`` groups at a time, which bounds the memory). Groups with
a single GT use a closed form (the first prediction whose condition holds takes it). The Python
loop runs over buckets, chunks and prediction ranks only.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from posebench.scoring.pairs import Layout

#: Groups processed together in one matching step (bounds the ``(T, groups, n)`` arrays).
_GROUP_CHUNK = 4096


def greedy_match(layout: Layout, pref_keys: tuple[np.ndarray, ...],
                 cond: Callable[[np.ndarray], np.ndarray], n_thr: int):
    """Match at ``n_thr`` thresholds simultaneously.

    Args:
        layout: the pairing (:func:`posebench.scoring.pairs.build_layout`).
        pref_keys: sort keys over the pairs (``np.lexsort`` convention: last key primary,
            ascending), giving each prediction's order of preference among its candidate GTs.
        cond: ``cond(pair_ids)`` with ``pair_ids`` an int array of any shape ``S`` returns a
            bool array ``(n_thr, *S)``: whether each pair may match at each threshold.
        n_thr: the number of thresholds ``T``.

    Returns:
        ``(tp, gt_hit)``: ``tp (T, M)`` bool, the prediction is matched (a true positive);
        ``gt_hit (T, N)`` bool, the GT is matched.
    """
    M, N = layout.n_pred, layout.n_gt
    # (T, M) views of (M, T) arrays: the matching writes whole columns (all thresholds of a
    # prediction), which are then contiguous (30 % less time at 61 x 101 pose thresholds)
    tp = np.zeros((M, n_thr), dtype=bool).T
    gt_hit = np.zeros((N, n_thr), dtype=bool).T
    if layout.n_pairs == 0:
        return tp, gt_hit

    pair_pred, pair_gt = layout.pair_pred, layout.pair_gt
    order = np.lexsort(tuple(pref_keys) + (pair_pred,))  # by prediction, then preference
    # Each prediction with candidates owns a contiguous run of `order` of length n_gt(group).
    n_cand = np.bincount(pair_pred, minlength=M)
    seg_start = np.cumsum(n_cand) - n_cand
    gt_rank = layout.gt_rank

    has = n_cand > 0
    for n in np.unique(n_cand[has]):
        n = int(n)
        preds_n = np.nonzero(n_cand == n)[0]                     # sorted by (group, rank)
        grp_n = layout.pred_group[preds_n]
        ug_n, g_size_n = np.unique(grp_n, return_counts=True)
        # Buckets of groups with 1, 2, 3-4, 5-8, ... predictions: padding stays below 2x.
        p_class = np.ceil(np.log2(g_size_n)).astype(np.int64)
        for pc in np.unique(p_class):
            keep_g = ug_n[p_class == pc]
            preds = preds_n[np.isin(grp_n, keep_g)]
            grp = layout.pred_group[preds]
            rank = layout.pred_rank[preds]
            ug, g_size = np.unique(grp, return_counts=True)
            # Groups by descending number of predictions, so the active groups are a prefix.
            by_p = np.argsort(-g_size, kind="stable")
            slot = np.empty(len(ug), dtype=np.int64)
            slot[by_p] = np.arange(len(ug))
            g_of_pred = slot[np.searchsorted(ug, grp)]
            B, P = len(ug), int(g_size.max())
            PI = np.zeros((B, P, n), dtype=np.int64)             # pair ids
            PR = np.full((B, P), -1, dtype=np.int64)             # prediction ids
            PI[g_of_pred, rank] = order[seg_start[preds][:, None] + np.arange(n)]
            PR[g_of_pred, rank] = preds
            GL = gt_rank[pair_gt[PI]]                            # local GT index in group
            g0 = pair_gt[PI[:, 0, 0]]                            # any GT of the group
            GID = (g0 - gt_rank[g0])[:, None] + np.arange(n)     # global GT ids, by local index
            p_of_slot = g_size[by_p]                             # descending
            for c0 in range(0, B, _GROUP_CHUNK):                 # bounds the memory per step
                c1 = min(B, c0 + _GROUP_CHUNK)
                _match_slots(tp, gt_hit, cond, n_thr, n, PI[c0:c1], PR[c0:c1], GL[c0:c1],
                             GID[c0:c1], p_of_slot[c0:c1])
    return tp, gt_hit


def _match_slots(tp, gt_hit, cond, n_thr, n, PI, PR, GL, GID, p_of_slot):
    """Greedy matching of the groups ``PI (B, P, n)`` (slots sorted by descending number of
    predictions ``p_of_slot``), writing into ``tp`` and ``gt_hit``."""
    B = PI.shape[0]
    P = int(p_of_slot[0]) if B else 0
    if n == 1:
        # One GT per group: the first prediction (in order) whose condition holds takes it.
        taken = np.zeros((n_thr, B), dtype=bool)
        for k in range(P):
            a = int(np.count_nonzero(p_of_slot > k))             # the first `a` slots
            c = cond(PI[:a, k, 0])                               # (T, a)
            tp[:, PR[:a, k]] = c & ~taken[:, :a]
            taken[:, :a] |= c
        gt_hit[:, GID[:, 0]] = taken
        return
    hit = np.zeros((n_thr, B, n), dtype=bool)
    for k in range(P):
        a = int(np.count_nonzero(p_of_slot > k))                 # the first `a` slots
        pk = PI[:a, k, :]
        gl = GL[:a, k, :]
        c = cond(pk)                                             # (T, a, n)
        used = np.take_along_axis(hit[:, :a, :], gl[None], axis=2)
        elig = c & ~used
        anyy = elig.any(axis=2)
        if not anyy.any():
            continue
        first = elig.argmax(axis=2)                              # (T, a)
        tt, aa = np.nonzero(anyy)
        hit[tt, aa, gl[aa, first[tt, aa]]] = True
        tp[:, PR[:a, k]] = anyy
    gt_hit[:, GID.ravel()] = hit.reshape(n_thr, -1)
