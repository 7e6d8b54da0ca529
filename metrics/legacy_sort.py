"""The tie order of NumPy 1.x's default ``argsort``, reproduced exactly and build-independently.

Legacy evaluation scripts rank predictions with ``np.argsort(scores)[::-1]``. The default
``kind="quicksort"`` is not stable, so where scores are equal (the official Wild6D script sets
every score to 1.0) the AP depends on the order in which that particular sort returns the ties.
NumPy 2.x dispatches ``argsort`` of float64 to a SIMD sort on CPUs with AVX2 or AVX-512 (NumPy
1.25/1.26 did so with AVX-512 only), which returns ties in another order. NumPy 1.x up to 1.24,
on any CPU, and 1.25/1.26 on CPUs without AVX-512, run the introsort implemented here.

:func:`argsort_numpy1` returns what NumPy 1.x (checked against 1.23.5) returns for
``np.argsort(x)`` with the default kind, for a 1-D float64 ``x``, whatever NumPy is installed.
The algorithm (``aquicksort`` of NumPy 1.x ``npysort/quicksort``), stated in our own words:

- the comparison is ``a < b or (b is NaN and a is not NaN)``: NaNs are equal to each other
  and greater than every number; ``-0.0`` and ``0.0`` are equal;
- a partition ``[lo, hi]`` with more than 16 elements (``hi - lo > 15``) is split: the index
  array entries at ``lo``, ``mid = lo + (hi - lo) // 2`` and ``hi`` are put in order by three
  conditional swaps (``mid``/``lo``, ``hi``/``mid``, ``mid``/``lo``); the median's value is the
  pivot and its entry is swapped to ``hi - 1``; then ``i`` runs up from ``lo`` while the value
  is below the pivot and ``j`` down from ``hi - 1`` while the pivot is below the value, the two
  entries are swapped, until ``i >= j``; the entry at ``i`` is swapped with ``hi - 1``;
- the larger side (the left one when the two are equally large) is pushed on a stack, the
  smaller side is split further at once; every split lowers a depth budget that starts at
  ``2 * floor(log2(n))``; the pushed side remembers the budget left;
- a partition of at most 16 elements is finished by insertion sort (stable);
- a popped partition whose budget is negative is sorted by heapsort instead (the classic
  1-based sift-down heapsort over the index entries of that partition).

Pure Python over integer ranks of the values (the sort only compares, so ranks give the same
permutation): about a million comparisons per second, ~10 ms for 3000 equal values.
Validated against NumPy 1.23.5 on golden permutations (``tests/data/numpy1_argsort_golden.npz``)
for every length 1..3000 with several tie patterns, larger lengths, and inputs built to exhaust
the depth budget so that the heapsort branch runs (``tests/test_legacy_sort.py``).
"""
from __future__ import annotations

import numpy as np

#: A partition of at most ``SMALL_QUICKSORT + 1`` elements is insertion-sorted.
SMALL_QUICKSORT = 15

__all__ = ["argsort_numpy1", "argsort_numpy1_desc", "SMALL_QUICKSORT"]


def _ranks(x: np.ndarray) -> list:
    """Integer keys with the order of NumPy 1.x's float comparison (NaN above all, equal NaNs)."""
    nan = np.isnan(x)
    keys = np.empty(len(x), dtype=np.int64)
    if (~nan).any():
        _, inv = np.unique(x[~nan], return_inverse=True)  # -0.0 == 0.0 are merged
        keys[~nan] = inv.reshape(-1)
        keys[nan] = int(inv.max()) + 1
    else:
        keys[:] = 0
    return keys.tolist()


def _introsort(keys: list, stats: dict | None = None) -> list:
    """The index permutation NumPy 1.x ``aquicksort`` produces for ``keys`` (compared with
    ``<`` only, so any totally ordered objects work)."""
    n = len(keys)
    ts = list(range(n))
    if n < 2:
        return ts
    stack = []
    lo, hi = 0, n - 1
    budget = 2 * (n.bit_length() - 1)
    heaps = 0
    while True:
        if budget < 0:
            heaps += 1
            _heapsort(keys, ts, lo, hi - lo + 1)
        else:
            while hi - lo > SMALL_QUICKSORT:
                mid = lo + ((hi - lo) >> 1)
                if keys[ts[mid]] < keys[ts[lo]]:
                    ts[mid], ts[lo] = ts[lo], ts[mid]
                if keys[ts[hi]] < keys[ts[mid]]:
                    ts[hi], ts[mid] = ts[mid], ts[hi]
                if keys[ts[mid]] < keys[ts[lo]]:
                    ts[mid], ts[lo] = ts[lo], ts[mid]
                pivot = keys[ts[mid]]
                i, j = lo, hi - 1
                ts[mid], ts[j] = ts[j], ts[mid]
                while True:
                    i += 1
                    while keys[ts[i]] < pivot:
                        i += 1
                    j -= 1
                    while pivot < keys[ts[j]]:
                        j -= 1
                    if i >= j:
                        break
                    ts[i], ts[j] = ts[j], ts[i]
                k = hi - 1
                ts[i], ts[k] = ts[k], ts[i]
                budget -= 1
                if i - lo < hi - i:
                    stack.append((i + 1, hi, budget))
                    hi = i - 1
                else:
                    stack.append((lo, i - 1, budget))
                    lo = i + 1
            for i in range(lo + 1, hi + 1):
                e = ts[i]
                v = keys[e]
                j = i
                while j > lo and v < keys[ts[j - 1]]:
                    ts[j] = ts[j - 1]
                    j -= 1
                ts[j] = e
        if not stack:
            break
        lo, hi, budget = stack.pop()
    if stats is not None:
        stats["heapsorts"] = heaps
    return ts


def _heapsort(keys: list, ts: list, start: int, n: int) -> None:
    """In-place 1-based heapsort of ``ts[start:start + n]`` by ``keys`` (NumPy's ``aheapsort``)."""
    off = start - 1  # a[k] is ts[off + k], k = 1..n

    def sift(tmp, i, n):
        j = i << 1
        while j <= n:
            if j < n and keys[ts[off + j]] < keys[ts[off + j + 1]]:
                j += 1
            if keys[tmp] < keys[ts[off + j]]:
                ts[off + i] = ts[off + j]
                i = j
                j += j
            else:
                break
        ts[off + i] = tmp

    for l in range(n >> 1, 0, -1):
        sift(ts[off + l], l, n)
    while n > 1:
        tmp = ts[off + n]
        ts[off + n] = ts[off + 1]
        n -= 1
        sift(tmp, 1, n)


def argsort_numpy1(x) -> np.ndarray:
    """``np.argsort(x)`` (default kind) exactly as NumPy 1.x computes it for float64 ``x``.

    Args:
        x: ``(n,)`` array-like of numbers (converted to float64; NaN allowed).

    Returns:
        ``(n,)`` int64 permutation, identical to NumPy 1.x's on any CPU and to NumPy >= 1.25 only
        where that build does not dispatch to a SIMD sort.
    """
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise ValueError(f"argsort_numpy1 takes a 1-D array, got shape {a.shape}")
    if len(a) < 2:
        return np.arange(len(a), dtype=np.int64)
    return np.asarray(_introsort(_ranks(a)), dtype=np.int64)


def argsort_numpy1_desc(x) -> np.ndarray:
    """``np.argsort(x)[::-1]`` as NumPy 1.x computes it (the legacy "descending score" order)."""
    return argsort_numpy1(x)[::-1].copy()
