"""The optional compiled kernels of the scoring path (``metrics._kernels_c``) against the numpy
paths they replace: the greedy matching (``posebench.scoring.matching``) and the legacy AP rows
(``metrics.ap``).

Matching is discrete and the AP rows must be the legacy sums bit for bit: each test runs the
numpy path (the reference) and the compiled one explicitly and requires *identical* results
(equal bool arrays; float64 bit patterns). Skipped when the kernels are not built
(``python setup.py build_ext --inplace``). The golden-file and reference tests run with
whichever path is active: ``POSEBENCH_KERNEL=numpy`` selects the numpy paths for all of them.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from metrics import ap as ap_mod
from metrics import kernels
from posebench.scoring import matching

from test_scoring import _random_layout

_kc = pytest.importorskip("metrics._kernels_c", reason="the compiled scoring kernels are not "
                          "built (python setup.py build_ext --inplace)")


def _layout(rng, n_frames, max_gt, max_pred):
    """The pairing (``exact``) of random GT and predictions of two categories, duplicate scores
    on purpose."""
    return _random_layout(rng, n_frames, max_gt, max_pred, tied_scores=True)


def _errors(rng, k):
    """Pair errors with ties, NaN and infinities."""
    v = rng.integers(0, 5, size=k).astype(float)
    special = rng.random(k)
    v[special < 0.1] = np.nan
    v[(special >= 0.1) & (special < 0.15)] = np.inf
    v[(special >= 0.15) & (special < 0.2)] = -np.inf
    return v


def _with_kernel(kern, fn):
    saved = matching._KERNEL
    matching._KERNEL = kern
    try:
        return fn()
    finally:
        matching._KERNEL = saved


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 10 ** 6), st.integers(1, 6), st.integers(0, 7), st.integers(0, 9),
       st.sampled_from([1, 7, 130, 1 << 16]), st.sampled_from([1, 7, 63, 64, 65, 101, 130]))
def test_greedy_match_compiled_equals_numpy(seed, n_frames, max_gt, max_pred, chunk, n_thr):
    """IoU-style matching (a threshold test on a value with ties, NaN, inf; a preference by
    that value with ties): the same TP and GT flags, thresholds across word borders, chunks of
    pairs down to one group per call."""
    rng = np.random.default_rng(seed)
    lay = _layout(rng, n_frames, max_gt, max_pred)
    val = _errors(rng, lay.n_pairs)
    thr = np.sort(rng.integers(0, 6, n_thr)).astype(float)
    keys = (lay.gt_rank[lay.pair_gt], -np.nan_to_num(val, nan=-1.0))

    def cond(pk):
        return val[pk][None] >= thr.reshape((-1,) + (1,) * np.ndim(pk))

    ref_tp, ref_hit = _with_kernel(False, lambda: matching.greedy_match(lay, keys, cond, n_thr))
    saved = matching._PAIR_CHUNK
    matching._PAIR_CHUNK = chunk
    try:
        tp, hit = _with_kernel(_kc, lambda: matching.greedy_match(lay, keys, cond, n_thr))
    finally:
        matching._PAIR_CHUNK = saved
    assert tp.shape == ref_tp.shape and tp.dtype == bool and hit.shape == ref_hit.shape
    np.testing.assert_array_equal(tp, ref_tp)
    np.testing.assert_array_equal(hit, ref_hit)


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 10 ** 6), st.integers(1, 6), st.integers(0, 7), st.integers(0, 9),
       st.sampled_from([1, 5, 1 << 16]), st.integers(1, 70), st.integers(1, 70), st.booleans(),
       st.booleans())
def test_greedy_match_grid_compiled_equals_numpy(seed, n_frames, max_gt, max_pred, chunk, n_a,
                                                 n_b, monotone, packed):
    """Grid matching (degree x cm, each factor a test on an error with ties, NaN, inf):
    identical matches, bool or packed, monotone and arbitrary thresholds, ``n_b`` above 64 (the
    numpy path then)."""
    rng = np.random.default_rng(seed)
    lay = _layout(rng, n_frames, max_gt, max_pred)
    K = lay.n_pairs
    da, db = _errors(rng, K), _errors(rng, K)
    if monotone:
        ta, tb = np.arange(n_a, dtype=float), np.arange(n_b, dtype=float)
    else:
        ta, tb = rng.integers(0, 5, n_a).astype(float), rng.integers(0, 5, n_b).astype(float)
    with np.errstate(invalid="ignore"):                    # inf + -inf: NaN, on purpose
        keys = (lay.gt_rank[lay.pair_gt], np.nan_to_num(da + db, nan=99.0))

    def factors(pk):
        shape = (-1,) + (1,) * np.ndim(pk)
        return da[pk][None] <= ta.reshape(shape), db[pk][None] <= tb.reshape(shape)

    def run():
        out = matching.greedy_match_grid(lay, keys, factors, n_a, n_b, packed=packed)
        return np.asarray(out)

    ref = _with_kernel(False, run)
    saved = matching._PAIR_CHUNK
    matching._PAIR_CHUNK = chunk
    try:
        got = _with_kernel(_kc, run)
    finally:
        matching._PAIR_CHUNK = saved
    assert got.shape == ref.shape == (n_a * n_b, lay.n_pred) and got.dtype == bool
    np.testing.assert_array_equal(got, ref)


def _bits(x):
    return np.asarray(x, dtype=np.float64).view(np.int64)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10 ** 6), st.sampled_from([1, 7, 8, 9, 127, 128, 129, 136, 255, 256, 257,
                                                 1000, 3000]))
def test_legacy_ap_rows_compiled_bit_identical(seed, m):
    """The compiled legacy AP rows equal the Python path (``np.sum`` of the same terms) bit for
    bit: rows of every TP density (the number of summed terms across numpy's pairwise block
    sizes 8 and 128), ``n_gt`` from the TP count up (float32 recalls that repeat), and rows with
    ``n_gt <= 0`` (the dense path)."""
    rng = np.random.default_rng(seed)
    r = 40
    dens = rng.choice([0.0, 0.01, 0.1, 0.5, 0.9, 1.0], size=r)
    tp = rng.random((r, m)) < dens[:, None]
    k = tp.sum(axis=1)
    n_gt = k + rng.choice([0, 0, 1, 3, 50, 10 ** 7], size=r)
    n_gt[:2] = np.where(k[:2] == 0, 0, n_gt[:2])             # n_gt == 0 rows where allowed
    want = ap_mod._voc_legacy_rows_each(tp, n_gt)
    got = ap_mod._voc_legacy_rows_compiled(_kc, tp, n_gt)
    np.testing.assert_array_equal(_bits(got), _bits(want))
    dense = ap_mod._voc_legacy_rows_dense(tp[n_gt > 0], n_gt[n_gt > 0])
    np.testing.assert_array_equal(_bits(got[n_gt > 0]), _bits(dense))


def test_legacy_ap_rows_compiled_long_rows():
    """Rows of 20,000 true positives (the pairwise sum's recursion far below the top)."""
    rng = np.random.default_rng(5)
    tp = rng.random((6, 30000)) < np.array([0.7, 0.6, 0.9, 0.67, 0.8, 0.75])[:, None]
    n_gt = tp.sum(axis=1) + np.array([0, 1, 7, 100, 3, 12345])
    want = ap_mod._voc_legacy_rows_each(tp, n_gt)
    got = ap_mod._voc_legacy_rows_compiled(_kc, tp, n_gt)
    np.testing.assert_array_equal(_bits(got), _bits(want))
    assert np.all((got > 0) & (got <= 1))


def test_average_precision_voc_legacy_uses_the_kernel_and_agrees():
    """The public function gives the same numbers with either path (the kernel is what runs
    when built)."""
    rng = np.random.default_rng(9)
    scores = rng.integers(0, 20, 500) / 20.0
    tp = rng.random((300, 500)) < rng.random((300, 1))
    n_gt = tp.sum(axis=1) + rng.integers(0, 30, 300)
    saved = ap_mod._KERNEL
    try:
        ap_mod._KERNEL = False
        ref = ap_mod.average_precision_voc(scores, tp, n_gt, legacy=True)
        ap_mod._KERNEL = _kc
        got = ap_mod.average_precision_voc(scores, tp, n_gt, legacy=True)
    finally:
        ap_mod._KERNEL = saved
    np.testing.assert_array_equal(_bits(got), _bits(ref))


def test_kernel_bad_input_is_refused_without_writing():
    out = np.zeros((2, 1), dtype=np.uint8)
    with pytest.raises(ValueError):      # a pair id out of range
        _kc.greedy(np.array([5], dtype=np.int64), np.array([0, 1, 1], dtype=np.int64),
                   np.ones(2, dtype=np.uint8), np.zeros(1, dtype=np.int64), 1, 3,
                   np.zeros((1, 1), dtype=np.uint8), None, None, 0, 0, out, False, None, None)
    with pytest.raises(ValueError):      # wrong output size
        _kc.legacy_ap_rows(np.ones((1, 3), dtype=np.uint8), 3, np.array([3], dtype=np.int64),
                           np.zeros(2))
    assert not out.any()


def test_environment_switches(monkeypatch):
    """``POSEBENCH_KERNEL=numpy`` turns off every compiled kernel, ``POSEBENCH_IOU_KERNEL=numpy``
    the IoU's only."""
    monkeypatch.delenv("POSEBENCH_KERNEL", raising=False)
    monkeypatch.delenv("POSEBENCH_IOU_KERNEL", raising=False)
    assert kernels.load("_kernels_c") is _kc
    monkeypatch.setenv("POSEBENCH_IOU_KERNEL", "numpy")
    assert kernels.load("_kernels_c") is _kc and kernels.load("_iou_c") is None
    monkeypatch.delenv("POSEBENCH_IOU_KERNEL")
    monkeypatch.setenv("POSEBENCH_KERNEL", "numpy")
    assert kernels.load("_kernels_c") is None and kernels.load("_iou_c") is None
    saved = matching._KERNEL, ap_mod._KERNEL
    try:
        matching._KERNEL = ap_mod._KERNEL = None        # read again at the next call
        assert matching._kernel() is None and ap_mod._kernel() is None
    finally:
        matching._KERNEL, ap_mod._KERNEL = saved


@pytest.mark.parametrize("protocol", ["nocs", "nocs-fixed", "exact"])
def test_reports_identical_with_either_path(protocol):
    """A REAL275-like input (120 images): the whole report is the same with the compiled
    matcher and AP rows and with the numpy paths."""
    from posebench.scoring import dumps, evaluate, to_json
    from posebench.testing.workloads import real275_like_results
    from test_scoring_reference import results_to_evalset

    results, frames = real275_like_results(3, 120)
    es = results_to_evalset(results, frame_ids=frames)
    saved = matching._KERNEL, ap_mod._KERNEL
    try:
        matching._KERNEL = ap_mod._KERNEL = False
        ref = dumps(to_json(evaluate(es, protocol)))
        matching._KERNEL = ap_mod._KERNEL = _kc
        got = dumps(to_json(evaluate(es, protocol)))
    finally:
        matching._KERNEL, ap_mod._KERNEL = saved
    assert got == ref


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10 ** 6), st.sampled_from([1, 2, 7, 8, 9, 128, 129, 300, 2000]),
       st.sampled_from(["group", "stable", "stable-reversed"]))
def test_voc_rows_compiled_bit_identical(seed, m, ties):
    """The all-point AP (``exact``) by the kernel equals the numpy path bit for bit: scores
    with many ties (curve points of tied groups), every TP density, ``n_gt`` 0 (NaN) and
    above the TP count, numbers of points across the pairwise block sizes."""
    rng = np.random.default_rng(seed)
    r = 30
    scores = rng.integers(0, int(rng.integers(1, 60)), m) / 7.0
    tp = rng.random((r, m)) < rng.choice([0.0, 0.05, 0.5, 1.0], size=r)[:, None]
    n_gt = tp.sum(axis=1) + rng.choice([0, 1, 4, 1000], size=r)
    tp[0], n_gt[0] = False, 0
    saved = ap_mod._KERNEL
    try:
        ap_mod._KERNEL = False
        want = ap_mod.average_precision_voc(scores, tp, n_gt, ties=ties)
        ap_mod._KERNEL = _kc
        got = ap_mod.average_precision_voc(scores, tp, n_gt, ties=ties)
    finally:
        ap_mod._KERNEL = saved
    assert np.isnan(got[0]) and np.isnan(want[0])
    np.testing.assert_array_equal(_bits(got), _bits(want))
