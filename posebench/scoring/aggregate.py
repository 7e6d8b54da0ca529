"""From matches to numbers: AP, accuracy and recall per category and threshold (no matching).

All values here are fractions in [0, 1]; NaN marks an undefined value (e.g. the AP of a category
without GT, the accuracy of a category without predictions). The report turns them into percent
and NaN into ``null``.
"""
from __future__ import annotations

import numpy as np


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
