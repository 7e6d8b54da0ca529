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

Pose thresholds form a grid (degree x cm) whose condition is a product;
:func:`greedy_match_grid` matches each group once per distinct pair of its condition columns
(a group of ``K`` pairs has at most ``K + 1`` distinct columns per factor for monotone
thresholds, against 62 x 22 grid points) and spreads the result over the grid: 3-4x less time
than :func:`greedy_match` on the product, identical output (tested against it and the naive loop).

Compiled (``metrics._kernels_c.greedy``, optional: ``docs/performance.md``, "Compiled scoring
kernels"): when built, both matchers hand the same ordered pairs and the per-pair condition to
the kernel, which walks the predictions in matching order with every threshold of a prediction
as one bit set; the same matches bit for bit (``tests/test_kernels.py``). The numpy code here is
the reference and runs when the kernel is absent or ``POSEBENCH_KERNEL=numpy``.

Stage 2 of the scoring pipeline (:mod:`posebench.scoring.engine`) is :func:`match_pairs`: the
IoU matching at every IoU threshold, the :class:`Gate` of the rows matched at the protocol's
gate IoU, then the pose matching of every pose variant, as :class:`Matches`. The protocol's
conditions are applied here (the callbacks handed to the greedy matching live in this module).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from posebench.scoring.pairs import Layout
from posebench.scoring.thresholds import thr_index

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
    kern = _kernel()
    if kern is not None and layout.n_pairs and n_thr:
        return _greedy_match_compiled(kern, layout, pref_keys, cond, n_thr)
    return _greedy_match_numpy(layout, pref_keys, cond, n_thr)


def _greedy_match_numpy(layout: Layout, pref_keys, cond, n_thr: int):
    """:func:`greedy_match` in numpy (the reference of the compiled matcher)."""
    M, N = layout.n_pred, layout.n_gt
    # (T, M) views of (M, T) arrays: the matching writes whole columns (all thresholds of a
    # prediction), which are then contiguous (30 % less time at 61 x 101 pose thresholds)
    tp = np.zeros((M, n_thr), dtype=bool).T
    gt_hit = np.zeros((N, n_thr), dtype=bool).T
    if layout.n_pairs == 0:
        return tp, gt_hit

    for n, PI, PR, GL, GID, p_of_slot in _chunks(layout, pref_keys):
        _match_slots(tp, gt_hit, cond, n_thr, n, PI, PR, GL, GID, p_of_slot)
    return tp, gt_hit


class PackedRows:
    """A ``(T, M)`` bool matrix (thresholds x predictions) stored bit-packed per prediction,
    ``bits (M, ceil(T / 8))`` uint8 (``numpy.packbits`` order): 8x less memory than the bools
    (the pose matches of 10^6 predictions at 1,364 thresholds: 170 MB instead of 1.4 GB).

    Indexing by thresholds (an int, a list or array of ints, a slice) gives those bool rows,
    ``(M,)`` or ``(k, M)``; :meth:`columns` gives every threshold for some predictions, the
    ``(T, m)`` bool matrix; ``numpy.asarray`` the whole ``(T, M)`` matrix."""

    ndim = 2
    dtype = np.dtype(bool)

    def __init__(self, bits: np.ndarray, n_rows: int):
        self.bits, self.n_rows = bits, int(n_rows)

    @property
    def shape(self) -> tuple:
        return (self.n_rows, self.bits.shape[0])

    def __len__(self) -> int:
        return self.n_rows

    def __getitem__(self, key):
        if isinstance(key, tuple):
            raise TypeError("PackedRows is indexed by thresholds; use columns() for predictions")
        rows = np.arange(self.n_rows)[key]
        r = np.atleast_1d(rows)
        shift = (7 - (r & 7)).astype(np.uint8)
        out = np.ascontiguousarray((((self.bits[:, r >> 3] >> shift) & 1) != 0).T)
        return out[0] if rows.ndim == 0 else out

    def columns(self, sel) -> np.ndarray:
        """``(T, m)`` bool: every threshold for the predictions ``sel`` (slice, mask or ids)."""
        return np.unpackbits(self.bits[sel], axis=1, count=self.n_rows).view(bool).T

    def __array__(self, dtype=None, copy=None):
        full = self.columns(slice(None))
        return full if dtype is None else full.astype(dtype)


def greedy_match_grid(layout: Layout, pref_keys: tuple[np.ndarray, ...],
                      factors: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                      n_a: int, n_b: int, packed: bool = False) -> np.ndarray | PackedRows:
    """:func:`greedy_match` on a grid of thresholds whose condition is a product: pair ``k`` may
    match at threshold ``(i, j)`` iff ``a[i, k] & b[j, k]`` (degree x cm thresholds).

    The same result as ``greedy_match(layout, pref_keys, cond, n_a * n_b)[0]`` with ``cond`` the
    row-major product of the factors, computed on fewer thresholds: within one group of pairs
    the matching at ``(i, j)`` depends only on the group's column ``a[i, pairs]`` and
    ``b[j, pairs]``, and a group of ``K`` pairs has at most ``min(n_a, 2**K)`` distinct columns
    of ``a`` (``K + 1`` for monotone thresholds). Each group is matched once per distinct
    (column of ``a``, column of ``b``) and the result is spread over the grid; groups with many
    pairs (or as many distinct columns as thresholds) take the direct path.

    Args:
        layout, pref_keys: as :func:`greedy_match`.
        factors: ``factors(pair_ids)`` with ``pair_ids`` of any shape ``S`` returns
            ``(a (n_a, *S), b (n_b, *S))`` bool.
        n_a, n_b: the grid's shape.
        packed: return the result bit-packed (:class:`PackedRows`; it is never held as bools).

    Returns:
        ``tp (n_a * n_b, M)`` bool (row-major thresholds), the prediction is matched.
    """
    kern = _kernel()
    if kern is not None and layout.n_pairs and n_a * n_b and n_b <= 64:
        return _greedy_match_grid_compiled(kern, layout, pref_keys, factors, n_a, n_b, packed)
    return _greedy_match_grid_numpy(layout, pref_keys, factors, n_a, n_b, packed)


def _greedy_match_grid_numpy(layout: Layout, pref_keys, factors, n_a: int, n_b: int,
                             packed: bool = False):
    """:func:`greedy_match_grid` in numpy (the reference of the compiled matcher)."""
    M, T = layout.n_pred, n_a * n_b
    tp = np.zeros((M, (T + 7) // 8 if packed else T), dtype=np.uint8 if packed else bool)

    def done():
        return PackedRows(tp, T) if packed else tp.T

    def put(preds, rows):                                         # rows (len(preds), T) bool
        tp[preds] = np.packbits(rows, axis=1) if packed else rows

    if layout.n_pairs == 0:
        return done()

    def cond(pk):
        a, b = factors(pk)
        return (a[:, None] & b[None, :]).reshape((T,) + np.shape(pk))

    def direct(n, PI, PR, GL, p_of_slot):
        loc, _ = _match_local(lambda k, a: cond(PI[:a, k, :]), T, n, GL, p_of_slot)
        ok = PR >= 0
        put(PR[ok], loc[ok])

    for n, PI, PR, GL, GID, p_of_slot in _chunks(layout, pref_keys):
        B, P = PR.shape
        if P * n > _MAX_SIGNATURE_BITS:
            direct(n, PI, PR, GL, p_of_slot)
            continue
        a, b = factors(PI)                                        # (n_a, B, P, n), (n_b, ...)
        valid = (PR >= 0)[None, :, :, None]
        ua, ra, Ua = _distinct_columns(a & valid)                 # (n_a, B), (Ua, B)
        ub, rb, Ub = _distinct_columns(b & valid)
        if Ua * Ub >= T:
            direct(n, PI, PR, GL, p_of_slot)
            continue
        ac = np.take_along_axis(a, ra[:, :, None, None], axis=0)  # (Ua, B, P, n)
        bc = np.take_along_axis(b, rb[:, :, None, None], axis=0)  # (Ub, B, P, n)
        c = (ac[:, None] & bc[None, :]).reshape(Ua * Ub, B, P, n)
        loc, _ = _match_local(lambda k, a: c[:, :a, k, :], Ua * Ub, n, GL, p_of_slot)  # per cell
        # spread the cells over the grid: out[b, p, i, j] = loc[b, p, ua[i, b], ub[j, b]], first
        # along j (small: Ua rows), then whole rows of n_b along i
        z = np.take_along_axis(loc.reshape(B, P, Ua, Ub), ub.T[:, None, None, :], axis=3)
        y = z[np.arange(B)[:, None, None], np.arange(P)[None, :, None], ua.T[:, None, :]]
        ok = PR >= 0
        if ok.all():
            put(PR.ravel(), y.reshape(B * P, T))
        else:
            put(PR[ok], y.reshape(B, P, T)[ok])
    return done()


#: Groups with more pairs than this take :func:`greedy_match_grid`'s direct path.
_MAX_SIGNATURE_BITS = 62


def _distinct_columns(f: np.ndarray):
    """The distinct columns of ``f (n_t, B, *rest)`` bool per group ``B`` (``prod(rest)`` <= 62).

    Returns ``(u (n_t, B), rep (U, B), U)``: ``u[i, b]`` numbers threshold ``i``'s column
    among group ``b``'s distinct columns, ``rep[v, b]`` is a threshold with column ``v``
    (groups with fewer than ``U`` distinct columns repeat their first), ``U`` the largest count.
    """
    n_t, B = f.shape[:2]
    bits = f.reshape(n_t, B, -1)
    w = np.left_shift(np.int64(1), np.arange(bits.shape[2], dtype=np.int64))
    sig = bits.astype(np.int64) @ w if bits.shape[2] else np.zeros((n_t, B), dtype=np.int64)
    order = np.argsort(sig, axis=0, kind="stable")
    srt = np.take_along_axis(sig, order, axis=0)
    new = np.ones((n_t, B), dtype=bool)
    new[1:] = srt[1:] != srt[:-1]
    rank = np.cumsum(new, axis=0) - 1                             # (n_t, B), per sorted row
    u = np.empty((n_t, B), dtype=np.int64)
    np.put_along_axis(u, order, rank, axis=0)
    U = int(rank[-1].max()) + 1
    rep = np.broadcast_to(order[0], (U, B)).copy()
    ii, bb = np.nonzero(new)
    rep[rank[ii, bb], bb] = order[ii, bb]
    return u, rep, U


def _match_local(cond_at, n_thr, n, GL, p_of_slot):
    """The greedy matching of one chunk of groups (slots sorted by descending number of
    predictions ``p_of_slot``), the one loop both matchers run: each prediction slot ``k`` takes,
    at every threshold, the first GT in its preference order that is still free and whose
    condition holds. ``cond_at(k, a) -> (T, a, n)`` bool is the condition of slot ``k`` of the
    first ``a`` groups.

    Returns ``(loc (B, P, T), hit (T, B, n))``: slot matched, GT (by local index) matched.
    """
    B, P = GL.shape[0], GL.shape[1]
    loc = np.zeros((B, P, n_thr), dtype=bool)
    hit = np.zeros((n_thr, B, n), dtype=bool)
    for k in range(int(p_of_slot[0]) if B else 0):
        a = int(np.count_nonzero(p_of_slot > k))                 # the first `a` slots
        c = cond_at(k, a)                                        # (T, a, n)
        if n == 1:  # one GT per group: the first prediction whose condition holds takes it
            c = c[:, :, 0]
            loc[:a, k] = (c & ~hit[:, :a, 0]).T
            hit[:, :a, 0] |= c
            continue
        gl = GL[:a, k, :]
        used = np.take_along_axis(hit[:, :a, :], gl[None], axis=2)
        elig = c & ~used
        anyy = elig.any(axis=2)
        if not anyy.any():
            continue
        first = elig.argmax(axis=2)                              # (T, a)
        tt, aa = np.nonzero(anyy)
        hit[tt, aa, gl[aa, first[tt, aa]]] = True
        loc[:a, k] = anyy.T
    return loc, hit


def _chunks(layout: Layout, pref_keys):
    """The matching problems of ``layout``, in chunks of groups with the same number of GTs
    ``n`` and a similar number of predictions: yields ``(n, PI, PR, GL, GID, p_of_slot)`` with
    ``PI (B, P, n)`` pair ids (prediction slot ``p`` of group ``b`` tries them in that order),
    ``PR (B, P)`` prediction ids (-1: no prediction in that slot), ``GL (B, P, n)`` the local
    index of each pair's GT in its group, ``GID (B, n)`` the global GT ids by local index and
    ``p_of_slot (B,)`` the number of predictions of each group (descending)."""
    pair_pred, pair_gt = layout.pair_pred, layout.pair_gt
    M = layout.n_pred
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
                yield n, PI[c0:c1], PR[c0:c1], GL[c0:c1], GID[c0:c1], p_of_slot[c0:c1]


def _match_slots(tp, gt_hit, cond, n_thr, n, PI, PR, GL, GID, p_of_slot):
    """Greedy matching of the groups ``PI (B, P, n)`` (slots sorted by descending number of
    predictions ``p_of_slot``) on ``cond(pair ids)``, writing into ``tp`` and ``gt_hit``."""
    loc, hit = _match_local(lambda k, a: cond(PI[:a, k, :]), n_thr, n, GL, p_of_slot)
    ok = PR >= 0
    tp[:, PR[ok]] = loc[ok].T
    gt_hit[:, GID.ravel()] = hit.reshape(n_thr, -1)


# ----- the compiled matcher -----------------------------------------------------------------
#: The compiled matcher (``metrics._kernels_c.greedy``): None before the first call, then the
#: module or False (not built, or ``POSEBENCH_KERNEL=numpy``: :mod:`metrics.kernels`).
_KERNEL = None
#: Pairs per call of the compiled matcher (bounds the condition arrays of one call).
_PAIR_CHUNK = 1 << 16


def _kernel():
    global _KERNEL
    if _KERNEL is None:
        from metrics import kernels

        _KERNEL = kernels.load("_kernels_c") or False
    return _KERNEL or None


def _plan(layout: Layout, pref_keys):
    """What the compiled matcher reads: ``(order, seg, newgrp, gl, maxn, chunks)``: the pairs
    by prediction then preference (the reference's order), prediction ``p``'s run
    ``order[seg[p]:seg[p + 1]]``, ``newgrp (M,)`` uint8 (``p`` starts a group), each pair's GT
    by its index in the group, the most GTs of a group, and ``(p0, p1, k0, k1)`` chunks of whole
    groups (predictions ``p0:p1`` own the pairs ``k0:k1``: pairs are ordered by prediction)."""
    M = layout.n_pred
    order = np.lexsort(tuple(pref_keys) + (layout.pair_pred,))
    n_cand = np.bincount(layout.pair_pred, minlength=M)
    seg = np.zeros(M + 1, dtype=np.int64)
    np.cumsum(n_cand, out=seg[1:])
    newgrp = np.ones(M, dtype=np.uint8)
    newgrp[1:] = layout.pred_group[1:] != layout.pred_group[:-1]
    gl = np.ascontiguousarray(layout.gt_rank[layout.pair_gt], dtype=np.int64)
    starts = np.append(np.flatnonzero(newgrp), M)
    at = seg[starts]
    chunks, p0 = [], 0
    while p0 < M:
        i = int(np.searchsorted(at, seg[p0] + _PAIR_CHUNK, side="right")) - 1
        p1 = int(starts[i])
        if p1 <= p0:                              # one group above the chunk size: alone
            p1 = int(starts[np.searchsorted(starts, p0, side="right")])
        chunks.append((p0, p1, int(seg[p0]), int(seg[p1])))
        p0 = p1
    return order, seg, newgrp, gl, int(n_cand.max()) if M else 0, chunks


def _run(kern, plan, n_thr, tp, cond_of, gid=None, hit=None, msb=False):
    """The compiled matcher over the chunks of ``plan``; ``cond_of(k0, k1)`` gives
    ``(cond, a, b, n_a, n_b)`` of the pairs ``k0:k1``."""
    order, seg, newgrp, gl, maxn, chunks = plan
    for p0, p1, k0, k1 in chunks:
        cond, a, b, n_a, n_b = cond_of(k0, k1)
        kern.greedy(order[k0:k1] - k0, seg[p0:p1 + 1] - k0, newgrp[p0:p1], gl[k0:k1], maxn,
                    n_thr, cond, a, b, n_a, n_b, tp[p0:p1], msb,
                    None if gid is None else gid[k0:k1], hit)


def _greedy_match_compiled(kern, layout: Layout, pref_keys, cond, n_thr: int):
    """:func:`greedy_match` by the compiled matcher: the same ``(tp, gt_hit)``."""
    M, N = layout.n_pred, layout.n_gt
    nb = (n_thr + 7) // 8
    tp, hit = np.zeros((M, nb), dtype=np.uint8), np.zeros((N, nb), dtype=np.uint8)

    def cond_of(k0, k1):
        c = np.asarray(cond(np.arange(k0, k1)), dtype=bool).reshape(n_thr, k1 - k0)
        bits = np.ascontiguousarray(np.packbits(c.T, axis=1, bitorder="little"))
        return bits, None, None, 0, 0

    gid = np.ascontiguousarray(layout.pair_gt, dtype=np.int64)
    _run(kern, _plan(layout, pref_keys), n_thr, tp, cond_of, gid, hit)

    def unpack(bits):                       # (T, rows) views of (rows, T) arrays, as before
        return np.unpackbits(bits, axis=1, count=n_thr, bitorder="little").view(bool).T

    return unpack(tp), unpack(hit)


def _greedy_match_grid_compiled(kern, layout: Layout, pref_keys, factors, n_a: int, n_b: int,
                                packed: bool):
    """:func:`greedy_match_grid` by the compiled matcher: the same result."""
    M, T = layout.n_pred, n_a * n_b
    tp = np.zeros((M, (T + 7) // 8), dtype=np.uint8)

    def cond_of(k0, k1):
        a, b = factors(np.arange(k0, k1))
        a = np.ascontiguousarray(np.asarray(a, dtype=bool).reshape(n_a, k1 - k0))
        b = np.ascontiguousarray(np.asarray(b, dtype=bool).reshape(n_b, k1 - k0))
        return None, a.view(np.uint8), b.view(np.uint8), n_a, n_b

    _run(kern, _plan(layout, pref_keys), T, tp, cond_of, msb=True)
    if packed:
        return PackedRows(tp, T)
    return np.unpackbits(tp, axis=1, count=T).view(bool).T


# ----- stage 2 of the pipeline: per-threshold matches -------------------------------------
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
            (:class:`PackedRows`: index it by thresholds, or ``columns(predictions)``, or
            ``numpy.asarray`` for the whole matrix).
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


def match_pairs(pairs, proto, *, timings: dict | None = None) -> Matches:
    """Stage 2: IoU matching at every IoU threshold, the gate, then pose matching at every
    (degree, cm) threshold pair for each pose variant of ``proto.gating``.

    ``pairs`` is stage 1's :class:`~posebench.scoring.engine.Pairs`; ``timings`` (optional)
    receives the seconds of ``"match_iou"`` and ``"match_pose"``.
    """
    timings = {} if timings is None else timings
    lay, pv = pairs.layout, pairs.values
    t0 = time.perf_counter()
    thr_i = proto.iou_thresholds
    iou_tp, iou_hit = greedy_match(lay, proto.iou_pref(pv.iou, pairs.gt_rank),
                                   lambda pk: proto.iou_cond(pv.iou[pk], thr_i), len(thr_i))
    g = thr_index(thr_i, proto.gating.iou)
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


def _pose_factors(pairs, proto, gate: Gate | None):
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
