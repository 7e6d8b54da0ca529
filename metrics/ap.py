"""Average precision (VOC all-point, COCO 101-point) and accuracy, batched over thresholds.

Inputs are what a matching step produces for one class: the predictions' confidence ``scores``
``(M,)``, a true-positive indicator ``is_tp (..., M)`` (one row per threshold, e.g. the 101 IoU
thresholds or the 61 x 22 (degree, cm) pairs; the same predictions in the same order in every
row) and the number of ground-truth instances ``n_gt`` (a scalar, or one per row).

Convention:
    Predictions are ranked by descending score. Precision after rank ``k`` (1-based) is
    ``TP_k / k``; recall is ``TP_k / n_gt``. Three tie rules for equal scores (``ties=``):

    * ``"group"`` (posebench's ``exact`` protocol, the default unless ``legacy=True``):
      predictions with equal scores form one group and a precision/recall point is taken only at
      the end of each group (cumulative TP and rank over the whole group). The AP therefore does
      not depend on the order in which tied predictions are listed.
    * ``"stable-reversed"`` (the legacy default): the order of ``np.argsort(scores,
      kind="stable")[::-1]``: descending score and, among equal scores, the prediction listed
      **later** first. This pins the legacy ``np.argsort(scores)[::-1]``, whose tie order depends
      on numpy's default (unstable) sort and so on the numpy build; the two agree whenever that
      sort happens to keep equal scores in input order. One point per prediction.
    * ``"stable"``: ``np.argsort(-scores, kind="stable")``: among equal scores the prediction
      listed **earlier** first (COCO's ``mergesort`` rule). One point per prediction.

    With all scores equal (Wild6D's official script sets every score to 1.0) only ``"group"``
    gives an order-free number; the legacy numbers depend on the listing order.

    ``n_gt == 0``: the AP is undefined and posebench returns NaN (the protocols report it as
    ``null`` and the mean over the dataset's categories is then ``null`` too, as in the legacy code:
    a mean over fewer categories would not be comparable). With ``legacy=True`` the legacy behaviour
    is reproduced instead: NaN when there is at least one prediction (its recall is 0/0 or x/0), 0.0
    when there are none. No predictions with ``n_gt > 0`` gives AP 0 everywhere.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

#: The accepted tie rules (see the module docstring).
TIE_RULES = ("group", "stable-reversed", "stable")

# rows x predictions processed at once (keeps the float64 temporaries at ~0.5 MB: cache-friendly)
_CHUNK_ELEMENTS = 1 << 16
#: The same for the legacy AP, which keeps only the rank-ordered rows of a chunk.
_LEGACY_CHUNK_ELEMENTS = 1 << 22


# ----------------------------------------------------------------------------------------------
# validation
# ----------------------------------------------------------------------------------------------

def _as_scores(scores) -> np.ndarray:
    try:
        s = np.asarray(scores, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"scores: cannot convert to a float array ({exc})") from None
    if s.ndim != 1:
        raise ValueError(f"scores: expected shape (M,), got {tuple(s.shape)}")
    if not np.all(np.isfinite(s)):
        raise ValueError("scores: contains NaN or inf")
    return s


def _as_tp(is_tp, m: int, name: str = "is_tp") -> np.ndarray:
    a = np.asarray(is_tp)
    if a.ndim == 0:
        raise ValueError(f"{name}: expected shape (..., M), got a scalar")
    if m is not None and a.shape[-1] != m:
        raise ValueError(f"{name}: last dimension {a.shape[-1]} does not match the {m} scores")
    if a.dtype == bool:
        return a
    if a.dtype.kind in "iuf" and np.all((a == 0) | (a == 1)):
        return a.astype(bool)
    raise ValueError(f"{name}: expected booleans (or 0/1 values), got dtype {a.dtype}")


def _as_count(n, batch: tuple, name: str) -> np.ndarray:
    """Non-negative integer count(s) broadcast to ``batch``, as int64."""
    try:
        a = np.asarray(n)
    except Exception as exc:  # pragma: no cover - exotic input
        raise ValueError(f"{name}: cannot convert to an integer array ({exc})") from None
    if a.dtype == bool or a.dtype.kind not in "iuf":
        raise ValueError(f"{name}: expected a non-negative integer, got dtype {a.dtype}")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a) & (a == np.round(a))):
        raise ValueError(f"{name}: expected a non-negative integer, got {a.tolist()}")
    if np.any(a < 0):
        raise ValueError(
            f"{name}: must be >= 0, got {a.tolist() if a.size < 6 else 'negative values'}"
        )
    try:
        return np.broadcast_to(a.astype(np.int64), batch)
    except ValueError:
        raise ValueError(f"{name}: shape {a.shape} does not broadcast to the batch shape "
                         f"{batch} of is_tp") from None


def _check_ties(ties, legacy: bool) -> str:
    if ties is None:
        return "stable-reversed" if legacy else "group"
    if ties not in TIE_RULES:
        raise ValueError(f"ties: expected one of {TIE_RULES}, got {ties!r}")
    if legacy and ties == "group":
        raise ValueError("ties='group' is posebench's exact rule; legacy=True ranks one "
                         "prediction at a time: use 'stable-reversed' (default) or 'stable'")
    return ties


def _prepare(scores, is_tp, n_gt):
    s = _as_scores(scores)
    tp = _as_tp(is_tp, s.shape[0])
    batch = tp.shape[:-1]
    n = _as_count(n_gt, batch, "n_gt")
    n_tp = tp.sum(axis=-1)
    if np.any(n_tp > n):
        idx = tuple(int(i) for i in np.argwhere(np.asarray(n_tp > n))[0]) if batch else ()
        raise ValueError(
            f"is_tp: {int(np.asarray(n_tp)[idx])} true positives but n_gt = {int(n[idx])}"
            + (f" in row {idx}" if idx else "") + " (each ground truth is matched at most once)")
    rows = int(np.prod(batch, dtype=np.int64))
    return s, tp.reshape(rows, s.shape[0]), n.reshape(rows), batch


def _order(scores: np.ndarray, ties: str) -> np.ndarray:
    if ties == "stable-reversed":
        return np.argsort(scores, kind="stable")[::-1]
    return np.argsort(-scores, kind="stable")


def _point_ends(scores: np.ndarray, order: np.ndarray, ties: str) -> np.ndarray:
    """0-based ranks after which a precision/recall point is taken."""
    m = scores.shape[0]
    if ties != "group" or m == 0:
        return np.arange(m)
    s = scores[order]
    return np.append(np.flatnonzero(s[1:] != s[:-1]), m - 1)


def _chunks(n_rows: int, m: int, elements: int | None = None):
    step = max(1, (elements or _CHUNK_ELEMENTS) // max(m, 1))
    for a in range(0, n_rows, step):
        yield slice(a, min(n_rows, a + step))


def _finish(out: np.ndarray, batch: tuple):
    out = out.reshape(batch)
    return float(out) if out.ndim == 0 else out


def _curve_points(tp_sorted_chunk: np.ndarray, ends: np.ndarray):
    """Cumulative TP and the precision envelope at the points ``ends``: ``(R, G)`` each."""
    m = tp_sorted_chunk.shape[1]
    cum = np.cumsum(tp_sorted_chunk, axis=1, dtype=np.int32 if m < 2**31 - 1 else np.int64)
    tp_g = cum if ends.shape[0] == m else cum[:, ends]
    prec = tp_g / (ends + 1)
    env = np.ascontiguousarray(np.maximum.accumulate(prec[:, ::-1], axis=1)[:, ::-1])
    return tp_g, env


# ----------------------------------------------------------------------------------------------
# public API
# ----------------------------------------------------------------------------------------------

def average_precision_voc(scores: ArrayLike, is_tp: ArrayLike, n_gt: int | ArrayLike, *,
                          ties: str | None = None, legacy: bool = False) -> float | np.ndarray:
    """All-point (VOC 2010+) average precision: area under the monotone precision envelope.

    ``AP = sum over recall steps of (delta recall) * (max precision at any recall >= this one)``.

    ``legacy=True`` reproduces NOCS ``compute_ap_from_matches_scores`` / SPD
    ``compute_ap_and_acc`` bit for bit (given the same rank order, see ``ties``): precision =
    cumsum(TP) / rank in float64, recall = cumsum(TP) **in float32** / n_gt (float32 division),
    padded with (recall 0, precision 0) in front and (recall 1, precision 0) at the end, suffix-max
    envelope, and ``np.sum`` over the points where the (float32) recall changes of
    ``delta recall * precision``. The float32 recall makes it differ from the exact AP by up to
    ~1e-7 (e.g. TP pattern [1, 0, 1] with 3 GT: 0.5555555721 instead of 5/9).

    ``legacy=False`` (posebench's ``exact`` protocol): the same all-point definition in float64
    with integer recall steps, ``AP = sum_g (TP_g - TP_{g-1}) * envelope_g / n_gt`` over the
    curve points ``g`` of the tie rule (``"group"`` by default).

    Args:
        scores: ``(M,)`` finite confidences of the predictions.
        is_tp: ``(..., M)`` bool (or 0/1) true-positive flags; one row per threshold.
        n_gt: number of ground truths, a non-negative integer or an integer array broadcasting
            to ``is_tp.shape[:-1]``. Must be >= the TP count of every row.
        ties: ``"group"``, ``"stable-reversed"`` or ``"stable"`` (module docstring); default
            ``"stable-reversed"`` if ``legacy`` else ``"group"``. ``"group"`` is not accepted with
            ``legacy=True``.
        legacy: reproduce the NOCS/SPD arithmetic (float32 recall, legacy edge cases).

    Returns:
        A Python float for a single row (``is_tp`` 1-D and scalar ``n_gt``), else a float64 array
        of shape ``is_tp.shape[:-1]``. In [0, 1]; NaN when ``n_gt == 0`` (legacy: NaN if there
        are predictions, 0.0 if none).

    Raises:
        ValueError: bad shapes or dtypes, non-finite scores, negative / non-integer ``n_gt``,
            more TPs than ``n_gt``, an unknown tie rule.

    Example (three predictions, the first and the third correct, three GTs):
        >>> from metrics import average_precision_voc
        >>> scores, is_tp = [0.9, 0.8, 0.7], [True, False, True]
        >>> round(average_precision_voc(scores, is_tp, 3), 10)   # 1/3 * 1 + 1/3 * 2/3 = 5/9
        0.5555555556
        >>> round(average_precision_voc(scores, is_tp, 3, legacy=True), 10)  # float32 recall
        0.5555555721
        >>> average_precision_voc(scores, [[1, 0, 1], [1, 1, 1]], 3).round(6)  # two thresholds
        array([0.555556, 1.      ])
        >>> average_precision_voc([1.0, 1.0], [True, False], 2)  # one group of tied scores
        0.25
    """
    ties = _check_ties(ties, legacy)
    s, tp, n, batch = _prepare(scores, is_tp, n_gt)
    m = s.shape[0]
    order = _order(s, ties)
    out = np.empty(tp.shape[0], dtype=np.float64)
    if legacy:  # O(TP) work per row after the gather: larger chunks (bool rows, 4 MB)
        for sl in _chunks(tp.shape[0], m, _LEGACY_CHUNK_ELEMENTS):
            out[sl] = _voc_legacy_rows(tp[sl][:, order], n[sl])
        return _finish(out, batch)
    ends = _point_ends(s, order, ties)
    kern = _kernel()
    if kern is not None and m:   # the same terms, summed in the same order (C, no temporaries)
        flags = np.ascontiguousarray(tp if tp.dtype == bool else tp != 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            kern.voc_rows(flags.view(np.uint8), m, np.ascontiguousarray(order, dtype=np.int64),
                          np.ascontiguousarray(ends, dtype=np.int64),
                          np.ascontiguousarray(n, dtype=np.int64), out)
        out[n == 0] = np.nan
        return _finish(out, batch)
    for sl in _chunks(tp.shape[0], m):
        tp_g, env = _curve_points(tp[sl][:, order], ends)
        dtp = np.diff(tp_g, axis=1, prepend=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            out[sl] = (dtp * env).sum(axis=1) / n[sl]
    out[n == 0] = np.nan
    return _finish(out, batch)


#: The compiled legacy AP rows (``metrics._kernels_c.legacy_ap_rows``): None before the first
#: call, then the module or False (not built, or ``POSEBENCH_KERNEL=numpy``:
#: :mod:`metrics.kernels`).
_KERNEL = None


def _kernel():
    global _KERNEL
    if _KERNEL is None:
        from metrics import kernels

        _KERNEL = kernels.load("_kernels_c") or False
    return _KERNEL or None


def _voc_legacy_rows(tp_sorted: np.ndarray, n_gt: np.ndarray) -> np.ndarray:
    """The legacy AP of each row of ``tp_sorted (R, M)`` (already in rank order).

    Compiled (:func:`_voc_legacy_rows_compiled`): every row, the same numbers bit for bit.
    Else rows repeat a lot across thresholds (all false at tight ones, all matched at loose
    ones): each distinct (row, ``n_gt``) is computed once (the per-row sum below is a Python
    loop)."""
    kern = _kernel()
    if kern is not None:
        return _voc_legacy_rows_compiled(kern, tp_sorted, n_gt)
    r, m = tp_sorted.shape
    if r > 16:
        key = np.concatenate([np.packbits(tp_sorted.astype(bool, copy=False), axis=1),
                              np.ascontiguousarray(n_gt, dtype="<i8").view(np.uint8).reshape(r, 8)],
                             axis=1)
        seen: dict[bytes, int] = {}
        inv = np.fromiter((seen.setdefault(row.tobytes(), len(seen)) for row in key),
                          dtype=np.int64, count=r)
        if len(seen) < r:
            first = np.zeros(len(seen), dtype=np.int64)
            first[inv[::-1]] = np.arange(r - 1, -1, -1)             # first row of each key
            return _voc_legacy_rows_each(tp_sorted[first], n_gt[first])[inv]
    return _voc_legacy_rows_each(tp_sorted, n_gt)


def _voc_legacy_rows_each(tp_sorted: np.ndarray, n_gt: np.ndarray) -> np.ndarray:
    """:func:`_voc_legacy_rows` computed row by row, from each row's true positives only.

    The legacy sum runs over the points where the (float32) recall changes; those are the true
    positives, plus the final pad to recall 1 (a term ``(1 - recall) * 0``). At a true positive
    the envelope (suffix maximum of the precision) is the suffix maximum over the true positives
    alone: a false positive's precision is below that of the true positive before it. So the
    selected terms, in order, come from ``O(TP)`` work per row (after one scan for the true
    positives) and ``np.sum`` of them is bit for bit the legacy sum
    (:func:`_voc_legacy_rows_dense` computes every point; rows with ``n_gt <= 0`` go there)."""
    r, m = tp_sorted.shape
    n_gt = np.asarray(n_gt)
    out = np.empty(r, dtype=np.float64)
    dense = n_gt <= 0
    if dense.any():
        out[dense] = _voc_legacy_rows_dense(tp_sorted[dense], n_gt[dense])
    cum = np.arange(1, m + 1)                                       # int64, as np.cumsum(bool)
    per_n: dict = {}
    for i in np.flatnonzero(~dense).tolist():
        n = int(n_gt[i])
        if n not in per_n:  # what depends only on the TP count (the j-th TP has cum = j)
            rec = (cum.astype(np.float32) / np.float32(n)).astype(np.float64)  # float32 / f32
            prev = np.concatenate(([0.0], rec[:-1]))
            step = rec != prev
            # up to here every true positive is a recall step (float32 rounding can make two
            # recalls equal only for n_gt near 2^24)
            per_n[n] = (rec, rec - prev, step, m if step.all() else int(np.argmin(step)))
        rec, drec, step, all_steps = per_n[n]
        pos = np.flatnonzero(tp_sorted[i])                          # ranks of the true positives
        k = pos.size
        prec = cum[:k] / (pos + 1)                                  # float64
        env = np.maximum.accumulate(prec[::-1])[::-1]
        terms = drec[:k] * env
        if k > all_steps:
            terms = terms[step[:k]]
        last = rec[k - 1] if k else 0.0
        if last != 1.0:                                             # the pad to recall 1
            terms = np.concatenate((terms, [(1.0 - last) * 0.0]))
        out[i] = np.sum(terms)
    return out


def _voc_legacy_rows_compiled(kern, tp_sorted: np.ndarray, n_gt) -> np.ndarray:
    """:func:`_voc_legacy_rows_each` by the compiled kernel (rows with ``n_gt <= 0`` by
    :func:`_voc_legacy_rows_dense`): the same terms in the same order, summed in numpy's
    pairwise order, so the same numbers bit for bit."""
    r, m = tp_sorted.shape
    n_gt = np.broadcast_to(np.asarray(n_gt), (r,))
    out = np.empty(r, dtype=np.float64)
    dense = n_gt <= 0
    live = ~dense
    if dense.any():
        out[dense] = _voc_legacy_rows_dense(tp_sorted[dense], n_gt[dense])
        tp_sorted = tp_sorted[live]
    if tp_sorted.shape[0]:
        flags = np.ascontiguousarray(tp_sorted if tp_sorted.dtype == bool else tp_sorted != 0)
        res = np.empty(flags.shape[0], dtype=np.float64)
        kern.legacy_ap_rows(flags.view(np.uint8), m,
                            np.ascontiguousarray(n_gt[live], dtype=np.int64), res)
        out[live] = res
    return out


def _voc_legacy_rows_dense(tp_sorted: np.ndarray, n_gt: np.ndarray) -> np.ndarray:
    """:func:`_voc_legacy_rows` over every point of every row (the legacy arithmetic, array by
    array; also the reference of :func:`_voc_legacy_rows_each` in the tests)."""
    r, m = tp_sorted.shape
    with np.errstate(divide="ignore", invalid="ignore"):
        cum = np.cumsum(tp_sorted, axis=1)                          # int64, as np.cumsum(bool)
        precisions = cum / (np.arange(m) + 1)                       # float64
        recalls = cum.astype(np.float32) / n_gt.astype(np.float32)[:, None]   # float32 / float32
        # pad: np.concatenate([[0], precisions, [0]]) and np.concatenate([[0], recalls, [1]])
        # (the latter promotes to float64)
        zeros = np.zeros((r, 1))
        precisions = np.concatenate([zeros, precisions, zeros], axis=1)
        recalls = np.concatenate([zeros, recalls.astype(np.float64), np.ones((r, 1))], axis=1)
        # suffix max == the legacy backward loop precisions[i] = max(precisions[i], precisions[i+1])
        precisions = np.maximum.accumulate(precisions[:, ::-1], axis=1)[:, ::-1]
        steps = recalls[:, :-1] != recalls[:, 1:]
        terms = (recalls[:, 1:] - recalls[:, :-1]) * precisions[:, 1:]
    # np.sum of the selected 1-D terms, row by row: the same pairwise summation as the legacy code
    return np.array([np.sum(terms[i][steps[i]]) for i in range(r)], dtype=np.float64)


def average_precision_coco(scores: ArrayLike, is_tp: ArrayLike, n_gt: int | ArrayLike, *,
                           ties: str = "group") -> float | np.ndarray:
    """COCO-style 101-point interpolated average precision.

    ``AP = mean over r in {0, 0.01, ..., 1} of p_interp(r)``, where ``p_interp(r)`` is the
    precision envelope (max precision at any recall >= r) at the first curve point whose recall
    is >= r, and 0 if no point reaches r. The comparison ``recall >= k/100`` is done exactly in
    integers (``100 * TP >= k * n_gt``), unlike pycocotools' float ``searchsorted`` (which can
    miss a threshold such as 0.29 that a recall of exactly 29/100 reaches); ``TP / rank`` without
    pycocotools' ``eps``. ``r = 0`` takes the envelope at the first point (the best precision).

    Args:
        scores: ``(M,)`` finite confidences.
        is_tp: ``(..., M)`` bool (or 0/1) true-positive flags; one row per threshold.
        n_gt: non-negative integer or integer array broadcasting to ``is_tp.shape[:-1]``.
        ties: ``"group"`` (default, order-independent), ``"stable"`` (COCO's own rule: ties in
            input order) or ``"stable-reversed"``; see the module docstring.

    Returns:
        A Python float for a single row, else a float64 array ``is_tp.shape[:-1]``; NaN where
        ``n_gt == 0`` (pycocotools reports -1 for such a category).

    Raises:
        ValueError: as :func:`average_precision_voc`.
    """
    ties = _check_ties(ties, legacy=False)
    s, tp, n, batch = _prepare(scores, is_tp, n_gt)
    m = s.shape[0]
    order = _order(s, ties)
    ends = _point_ends(s, order, ties)
    out = np.empty(tp.shape[0], dtype=np.float64)
    nn = np.maximum(n, 1)[:, None]
    for sl in _chunks(tp.shape[0], m):
        tp_g, env = _curve_points(tp[sl][:, order], ends)
        # number of thresholds k in 0..100 with k / 100 <= TP_g / n_gt, i.e. k * n_gt <= 100 * TP_g
        reached = np.minimum((100 * tp_g.astype(np.int64)) // nn[sl], 100) + 1
        newly = np.diff(reached, axis=1, prepend=0)
        out[sl] = (newly * env).sum(axis=1) / 101
    out[n == 0] = np.nan
    return _finish(out, batch)


def accuracy(is_tp: ArrayLike, n: int | ArrayLike | None = None) -> float | np.ndarray:
    """Fraction of true positives, ``TP / n`` (SPD's "Acc").

    SPD prints ``Acc = sum(TP) / number of predictions`` (a precision over all predictions of
    the class, *not* a recall): pass ``n`` = the number of predictions (the default, ``M``). Use
    ``n = n_gt`` for a recall.

    Args:
        is_tp: ``(..., M)`` bool (or 0/1) true-positive flags.
        n: non-negative integer or integer array broadcasting to ``is_tp.shape[:-1]``;
            ``None`` means ``M``. Must be >= the TP count of every row.

    Returns:
        A Python float for a single row, else a float64 array ``is_tp.shape[:-1]``; NaN where
        ``n == 0`` (as SPD's 0/0).
    """
    tp = _as_tp(is_tp, None)
    batch = tp.shape[:-1]
    nn = _as_count(tp.shape[-1] if n is None else n, batch, "n")
    k = tp.sum(axis=-1)
    if np.any(k > nn):
        raise ValueError(f"is_tp: more true positives ({int(np.max(k))}) than n")
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.asarray(k / nn, dtype=np.float64)
    return float(out) if out.ndim == 0 else out


__all__ = ["TIE_RULES", "accuracy", "average_precision_coco", "average_precision_voc"]
