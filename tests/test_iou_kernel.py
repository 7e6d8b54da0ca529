"""The optional compiled kernel of the exact box IoU (``metrics._iou_c``) against the numpy path.

Each test computes the same input twice, with the numpy path (the reference; the default when
the kernel is not built) and with the compiled kernel, selected explicitly
(``metrics.iou._KERNEL``), and requires agreement to 1e-12. Skipped when the kernel is not built
(``python setup.py build_ext --inplace``, or any ``pip install`` of the package with a C
compiler).
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from metrics import intersection_volume_3d, iou_3d, iou_3d_symmetric, iou_3d_symmetry
from metrics import iou as iou_mod
from posebench.testing.workloads import realistic_box_pairs

from test_iou import PROP, SPECIAL_ROTATIONS, boxes, grid, random_pairs, rot

_iou_c = pytest.importorskip(
    "metrics._iou_c", reason="the compiled IoU kernel is not built "
    "(python setup.py build_ext --inplace)")

pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")

TOL = 1e-12


def both(fn, *args, **kw):
    """``fn(*args, **kw)`` with the numpy path, then with the compiled kernel."""
    saved = iou_mod._KERNEL
    try:
        iou_mod._KERNEL = False
        ref = fn(*args, **kw)
        iou_mod._KERNEL = _iou_c
        new = fn(*args, **kw)
    finally:
        iou_mod._KERNEL = saved
    if isinstance(ref, tuple):
        return ref, new
    return np.asarray(ref), np.asarray(new)


def assert_agree(fn, *args, scale=1.0, **kw):
    ref, new = both(fn, *args, **kw)
    assert ref.shape == new.shape
    np.testing.assert_allclose(new, ref, rtol=0, atol=TOL * scale)
    return ref, new


def left_by_kernel(R1, t1, s1, R2, t2, s2):
    """Number of pairs the kernel leaves to the numpy path."""
    lead, *flat = iou_mod._prepare("test", R1, t1, s1, R2, t2, s2)
    flat = [np.ascontiguousarray(x, dtype=np.float64) for x in flat]
    n = flat[1].shape[0]
    out = [np.empty(n) for _ in range(3)] + [np.empty(n, dtype=np.uint8)]
    return _iou_c.pairs(n, *flat, *out), out[3]


def degenerate_box():
    return st.tuples(st.sampled_from(SPECIAL_ROTATIONS), st.tuples(grid, grid, grid).map(np.array),
                     st.tuples(*[st.sampled_from([0.25, 0.5, 1.0])] * 3).map(np.array))


@PROP
@given(boxes, boxes)
def test_hypothesis_boxes_agree(b1, b2):
    assert_agree(iou_3d, *b1, *b2)
    assert_agree(intersection_volume_3d, *b1, *b2, scale=min(np.prod(b1[2]), np.prod(b2[2])))


@PROP
@given(degenerate_box(), degenerate_box())
def test_hypothesis_degenerate_boxes_agree(b1, b2):
    # coincident, touching and nested faces, exact and near-exact parallels: the kernel leaves
    # the special cases to the numpy path, and decides the others (touching: 0) as it does
    assert_agree(iou_3d, *b1, *b2)
    assert_agree(intersection_volume_3d, *b1, *b2, scale=min(np.prod(b1[2]), np.prod(b2[2])))


@pytest.mark.parametrize("kind", ["realistic", "random", "far"])
def test_batches_agree_and_the_kernel_computes_general_pairs(kind):
    if kind == "realistic":
        P = realistic_box_pairs(3000, seed=4)
    elif kind == "random":
        P = random_pairs(3000, seed=5)
    else:                                     # 1 cm boxes 40 m away: unit-sized arithmetic
        R1, t1, s1, R2, t2, s2 = random_pairs(3000, seed=6, spread=0.004, size_lo=0.005,
                                              size_hi=0.015)
        P = (R1, t1 + 40.0, s1, R2, t2 + 40.0, s2)
    ref, new = assert_agree(iou_3d, *P)
    assert (ref > 0.05).sum() > 300           # not a suite of empty intersections
    assert_agree(intersection_volume_3d, *P, scale=float(np.prod(P[2], axis=-1).max()))
    left, ok = left_by_kernel(*P)
    assert left == (ok == 0).sum() and left < 30     # nearly every pair by the kernel


def test_nearly_parallel_pairs_are_clipped_by_the_kernel_and_agree():
    # box 2 = box 1 turned by ~0.005 degrees, ~1 cm apart: every pair by face clipping
    rng = np.random.default_rng(3)
    n = 2000
    R2 = Rotation.random(n, random_state=3).as_matrix()
    R1 = R2 @ Rotation.from_rotvec(rng.normal(0, np.radians(0.005), (n, 3))).as_matrix()
    t2 = rng.uniform(-0.4, 0.4, (n, 3)) + [0, 0, 1.5]
    t1 = t2 + rng.normal(0, 0.01, (n, 3))
    s2 = rng.uniform(0.05, 0.4, (n, 3))
    s1 = s2 * rng.uniform(0.9, 1.1, (n, 3))
    P = (R1, t1, s1, R2, t2, s2)
    lead, *flat = iou_mod._prepare("test", *P)
    R, c, a, b, _ = iou_mod._relative(*flat)
    redo = iou_mod._volume_chunk(R, c, a, b, "auto")[1]
    assert redo.size > 0.7 * n                # the numpy path clips most of them
    ref, new = assert_agree(iou_3d, *P)
    assert ref.mean() > 0.5
    assert_agree(intersection_volume_3d, *P, scale=float(np.prod(s1, axis=-1).max()))
    assert left_by_kernel(*P)[0] == 0


def test_special_pairs_are_left_to_the_numpy_path_and_agree():
    R = rot("zyx", [30, 20, 10])
    # nearly parallel faces (face clipping, compiled)
    near = R @ Rotation.from_rotvec([1e-5, 2e-5, -1.5e-5]).as_matrix()
    snap = R @ rot("y", 1e-13)                # snapped to exactly parallel
    t, s = np.array([0.0, 0.0, 1.0]), np.array([0.2, 0.3, 0.1])
    R1 = np.stack([R, R, R, R])
    R2 = np.stack([rot("z", 37) @ R, near, snap, R])
    t2 = np.stack([t + 0.03, t + 0.01, t + 0.02, t + R @ [0.0, 0.0, 0.1]])  # last: touching faces
    left, ok = left_by_kernel(R1, np.broadcast_to(t, (4, 3)), np.broadcast_to(s, (4, 3)),
                              R2, t2, np.broadcast_to(s, (4, 3)))
    assert ok.tolist() == [1, 1, 0, 1] and left == 1
    ref, new = assert_agree(iou_3d, R1, t, s, R2, t2, s)
    assert ref[3] == 0.0 and new[3] == 0.0 and ref[0] > 0.3
    # snapped: the two boxes have the same axes; the shift in box 1's frame is R^T (0.02, 0.02, 0.02)
    same_axes = iou_3d(np.eye(3), t, s, np.eye(3), t + R.T @ [0.02, 0.02, 0.02], s)
    assert new[2] == pytest.approx(same_axes, abs=1e-12)


def test_single_pair_broadcast_and_scalar_results_agree():
    R1, t1, s1, R2, t2, s2 = realistic_box_pairs(5, seed=2)
    ref, new = assert_agree(iou_3d, R1[0], t1[0], s1[0], R2[0], t2[0], s2[0])
    assert ref.shape == () and isinstance(iou_3d(R1[0], t1[0], s1[0], R2[0], t2[0], s2[0]),
                                          np.float64)
    ref, new = assert_agree(iou_3d, R1[:, None], t1[:, None], s1[:, None], R2[None], t2[None],
                            s2[None])
    assert ref.shape == (5, 5)
    assert_agree(iou_3d, R1.astype(np.float32), t1, s1, R2, t2, s2)   # projected rotations
    # one pair: the kernel's own input check (float64 arrays), the scalar check (lists, other
    # dtypes), the batch entry point: one number
    x = [v[1] for v in (R1, t1, s1, R2, t2, s2)]
    one = _iou_c.pair(*x)
    assert isinstance(one, float) and one > 0.1
    assert _iou_c.pair(*[v.tolist() for v in x]) is NotImplemented
    assert _iou_c.pair(x[0].astype(np.float32), *x[1:]) is NotImplemented
    assert _iou_c.pair(x[0][None], *x[1:]) is NotImplemented
    assert _iou_c.one(*iou_mod._single_values(*x)) == one
    assert iou_3d(*[v.tolist() for v in x]) == one == iou_3d(*x)
    assert iou_3d(*x[:3], *(v.astype(np.float32) for v in x[3:])) == pytest.approx(one, abs=1e-6)
    assert iou_3d(x[0][None], *x[1:]).shape == (1,)
    bad = [v.copy() for v in x]
    bad[5][1] = -1.0                          # the general path words the error
    with pytest.raises(ValueError, match="size2"):
        iou_3d(*bad)
    assert_agree(iou_3d, R1[:0], t1[:0], s1[:0], R2[:0], t2[:0], s2[:0])


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_symmetric_search_agrees(axis):
    P = realistic_box_pairs(150, seed=8)
    ref, new = assert_agree(iou_3d_symmetric, *P, axis=axis)
    assert (ref >= iou_3d(*P) - 1e-12).all()
    assert_agree(iou_3d_symmetry, *P, symmetry="y:4")


@pytest.mark.parametrize("ax", [0, 1, 2])
def test_symmetric_search_bounds_are_the_numpy_ones_bit_for_bit(ax):
    # the bounds decide which intervals the search drops: the compiled ones must be the same
    # numbers (NaN where the numpy ones are NaN), or the two searches would part ways
    for P in (realistic_box_pairs(300, seed=11), random_pairs(300, seed=12)):
        lead, *flat = iou_mod._prepare("test", *P)
        S = iou_mod._SymPairs(ax, *flat)
        rng = np.random.default_rng(ax)
        pid = rng.integers(0, 300, 4000)
        mid = rng.uniform(0, np.pi, 4000)
        h = rng.uniform(1e-7, 0.3, 4000)
        (L0, K0), (L1, K1) = both(S.bounds, pid, mid, h)
        np.testing.assert_array_equal(L1, L0)
        np.testing.assert_array_equal(K1, K0)
        assert (L0 > 0).mean() > 0.2 and np.isfinite(K0).mean() > 0.2


def test_exact_protocol_numbers_agree():
    # the protocol path end to end (pair IoUs, matching, APs) on the loop-reference workload
    # of tests/test_protocol_exact.py
    from posebench.scoring import evaluate
    from test_scoring_reference import make_results, results_to_evalset

    es = results_to_evalset(make_results(707, n_images=8, max_objects=4))

    def numbers(es):
        s = evaluate(es, "exact")
        return np.concatenate([s.iou["ap"].ravel(), s.pose_gated["ap"].ravel()])

    ref, new = both(numbers, es)
    np.testing.assert_allclose(new, ref, rtol=0, atol=TOL, equal_nan=True)
    assert np.isfinite(ref).sum() > 100


def test_environment_variable_keeps_the_numpy_path(monkeypatch):
    monkeypatch.delenv("POSEBENCH_KERNEL", raising=False)   # the switch of every kernel
    monkeypatch.setattr(iou_mod, "_KERNEL", None)
    monkeypatch.setenv("POSEBENCH_IOU_KERNEL", "numpy")
    assert iou_mod._kernel() is None
    monkeypatch.setattr(iou_mod, "_KERNEL", None)
    monkeypatch.delenv("POSEBENCH_IOU_KERNEL")
    assert iou_mod._kernel() is _iou_c


def test_bad_buffers_are_refused():
    with pytest.raises(ValueError, match="R1"):
        _iou_c.pairs(2, np.zeros(9), *[np.zeros(6)] * 2, np.zeros(18), *[np.zeros(6)] * 2,
                     *[np.zeros(2)] * 3, np.zeros(2, dtype=np.uint8))
    with pytest.raises(ValueError, match="read-only"):          # a read-only output
        out = np.zeros(1)
        out.flags.writeable = False
        _iou_c.rel(1, np.zeros(9), np.zeros(3), np.ones(3), np.ones(3), out,
                   np.zeros(1, dtype=np.uint8))
