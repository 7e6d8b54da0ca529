"""Tests of metrics.legacy: the NOCS-lineage "IoU" (axis 0 / axis 1) and pose errors.

Oracles:
* hand-computed values (closed forms written out in the comments);
* ``slow_*``: a literal, per-box re-implementation of the legacy procedure as the spec
  (``docs/protocols.md``, section *Legacy protocols: specification*) states it, with the same
  numpy calls on single
  boxes, so the vectorised code must agree to ~1e-12 (in practice bit for bit);
* ``loop_*``: pure-Python loops over corners and coordinates (no numpy in the arithmetic), an
  independent check of the semantics to ~1e-9.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from metrics import legacy_iou_axis0, legacy_iou_axis1, legacy_pose_error
from metrics.legacy import legacy_corners, legacy_y_rotations

# The legacy corner order (NOCS / SPD get_3d_bbox): signs of (x, y, z) of the 8 corners.
LEGACY_ORDER = [(+1, +1, +1), (+1, +1, -1), (-1, +1, +1), (-1, +1, -1),
                (+1, -1, +1), (+1, -1, -1), (-1, -1, +1), (-1, -1, -1)]
IOU = {0: legacy_iou_axis0, 1: legacy_iou_axis1}


# ----------------------------------------------------------------------------------------------
# slow references
# ----------------------------------------------------------------------------------------------

def slow_corners(size):
    """(3, 8): one column per corner, in the legacy order."""
    cols = []
    for sx, sy, sz in LEGACY_ORDER:
        cols.append([sx * size[0] / 2, sy * size[1] / 2, sz * size[2] / 2])
    return np.array(cols, dtype=np.float64).T


def slow_transform(RT, pts):
    homog = np.vstack([pts, np.ones((1, pts.shape[1]))])
    out = RT @ homog
    return out[:3, :] / out[3, :]


def slow_one_iou(RT1, size1, RT2, size2, axis):
    b1 = slow_transform(RT1, slow_corners(size1))
    b2 = slow_transform(RT2, slow_corners(size2))
    hi1, lo1 = np.amax(b1, axis=axis), np.amin(b1, axis=axis)
    hi2, lo2 = np.amax(b2, axis=axis), np.amin(b2, axis=axis)
    lo = np.maximum(lo1, lo2)
    hi = np.minimum(hi1, hi2)
    if np.amin(hi - lo) < 0:
        inter = 0
    else:
        inter = np.prod(hi - lo)
    union = np.prod(hi1 - lo1) + np.prod(hi2 - lo2) - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return inter / union


def slow_iou(RT1, size1, RT2, size2, symmetric, axis):
    RT1, RT2 = np.asarray(RT1, float), np.asarray(RT2, float)
    size1, size2 = np.asarray(size1, float), np.asarray(size2, float)
    if not symmetric:
        return slow_one_iou(RT1, size1, RT2, size2, axis)
    best = 0
    for i in range(20):
        theta = 2 * math.pi * i / 20.0
        c, s = np.cos(theta), np.sin(theta)
        Ry = np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]])
        best = max(best, slow_one_iou(RT1 @ Ry, size1, RT2, size2, axis))
    return best


def loop_iou(RT1, size1, RT2, size2, symmetric, axis):
    """Pure-Python floats: transform corners one by one, reduce by hand."""
    def corners(RT, size):
        pts = []
        for sx, sy, sz in LEGACY_ORDER:
            p = (sx * size[0] / 2, sy * size[1] / 2, sz * size[2] / 2, 1.0)
            q = [sum(float(RT[r][k]) * p[k] for k in range(4)) for r in range(4)]
            pts.append([q[r] / q[3] for r in range(3)])
        return pts  # 8 corners x 3 coordinates

    def extents(pts):
        if axis == 0:   # per corner: over its x, y, z
            return [max(c) for c in pts], [min(c) for c in pts]
        return ([max(c[k] for c in pts) for k in range(3)],
                [min(c[k] for c in pts) for k in range(3)])

    def one(RTa):
        hi1, lo1 = extents(corners(RTa, size1))
        hi2, lo2 = extents(corners(RT2, size2))
        d = [min(a, b) - max(c, e) for a, b, c, e in zip(hi1, hi2, lo1, lo2)]
        inter = 0.0 if min(d) < 0 else math.prod(d)
        union = (math.prod(a - b for a, b in zip(hi1, lo1))
                 + math.prod(a - b for a, b in zip(hi2, lo2)) - inter)
        return inter / union

    RT1 = np.asarray(RT1, float)
    if not symmetric:
        return one(RT1)
    best = 0.0
    for i in range(20):
        th = 2 * math.pi * i / 20
        Ry = [[math.cos(th), 0, math.sin(th), 0], [0, 1, 0, 0],
              [-math.sin(th), 0, math.cos(th), 0], [0, 0, 0, 1]]
        RTr = [[sum(RT1[r][k] * Ry[k][c] for k in range(4)) for c in range(4)] for r in range(4)]
        best = max(best, one(RTr))
    return best


def slow_pose_error(RT1, RT2, symmetric, clip):
    RT1, RT2 = np.asarray(RT1, float), np.asarray(RT2, float)
    assert np.array_equal(RT1[3], [0, 0, 0, 1]) and np.array_equal(RT2[3], [0, 0, 0, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        R1 = RT1[:3, :3] / np.cbrt(np.linalg.det(RT1[:3, :3]))
        R2 = RT2[:3, :3] / np.cbrt(np.linalg.det(RT2[:3, :3]))
        if symmetric:
            up = np.array([0, 1, 0])
            a, b = R1 @ up, R2 @ up
            cos = a.dot(b) / (np.linalg.norm(a) * np.linalg.norm(b))
        else:
            cos = (np.trace(R1 @ R2.transpose()) - 1) / 2
        if clip:
            deg = np.arccos(np.clip(cos, -1.0, 1.0)) * 180 / np.pi
        else:
            deg = np.arccos(cos)
            deg *= 180 / np.pi
    cm = np.linalg.norm(RT1[:3, 3] - RT2[:3, 3]) * 100
    return deg, cm


# ----------------------------------------------------------------------------------------------
# helpers / strategies
# ----------------------------------------------------------------------------------------------

def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def make_rt(R, t, s=1.0):
    M = np.eye(4)
    M[:3, :3] = s * np.asarray(R, float)
    M[:3, 3] = t
    return M


def random_rotations(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], axis=-2)


def random_pairs(seed, n, nocs_scaled, spread):
    """n (prediction, GT) pairs of object-sized boxes around 0.3-1.5 m in front of the camera.

    nocs_scaled: 3x3 block = s*R with NOCS-normalised scales (|size| ~ 1), else [R|t] + metres.
    spread: how far the prediction is from the GT (0 = near-identical, 1 = unrelated).
    """
    rng = np.random.default_rng(seed)
    size_m = rng.uniform(0.04, 0.4, size=(n, 3))
    t_gt = np.column_stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n),
                            rng.uniform(0.3, 1.5, n)])
    R_gt = random_rotations(rng, n)
    small = random_rotations(rng, n)
    # the prediction: the GT perturbed by a rotation (blend towards a random one) and a shift
    R_pr = np.where(rng.uniform(size=(n, 1, 1)) < spread, small, R_gt)
    t_pr = t_gt + rng.normal(scale=0.02 + 0.2 * spread, size=(n, 3))
    size_p = size_m * rng.uniform(0.8, 1.25, size=(n, 3))

    def pack(R, t, size):
        if nocs_scaled:
            s = np.linalg.norm(size, axis=1)
            RT = np.tile(np.eye(4), (n, 1, 1))
            RT[:, :3, :3] = s[:, None, None] * R
            RT[:, :3, 3] = t
            return RT, size / s[:, None]
        RT = np.tile(np.eye(4), (n, 1, 1))
        RT[:, :3, :3] = R
        RT[:, :3, 3] = t
        return RT, size

    RT1, s1 = pack(R_pr, t_pr, size_p)
    RT2, s2 = pack(R_gt, t_gt, size_m)
    sym = rng.uniform(size=n) < 0.5
    return RT1, s1, RT2, s2, sym


def aabb_iou(lo1, hi1, lo2, hi2):
    inter = np.prod(np.clip(np.minimum(hi1, hi2) - np.maximum(lo1, lo2), 0, None))
    return inter / (np.prod(hi1 - lo1) + np.prod(hi2 - lo2) - inter)


# ----------------------------------------------------------------------------------------------
# legacy IoU: hand-computed values
# ----------------------------------------------------------------------------------------------

def test_corner_order_is_legacy():
    c = legacy_corners([2.0, 4.0, 6.0])
    assert c.shape == (3, 8)
    expected = np.array([[sx * 1.0, sy * 2.0, sz * 3.0] for sx, sy, sz in LEGACY_ORDER]).T
    np.testing.assert_array_equal(c, expected)


def test_axis0_shifted_unit_cubes_in_front_of_camera_by_hand():
    # Unit cubes centred at (0, 0, 2) and (0.5, 0, 2), identity rotation.
    # Box 1 corners (legacy order): (+-.5, +-.5, 2 +- .5); per corner max/min over (x, y, z):
    #   max1 = [2.5, 1.5, 2.5, 1.5, 2.5, 1.5, 2.5, 1.5], min1 = [.5, .5, -.5, -.5, -.5, -.5, -.5, -.5]
    #   -> max1 - min1 = [2, 1, 3, 2, 3, 2, 3, 2], product 432.
    # Box 2 (x + .5): max2 = max1, min2 = [.5, .5, 0, 0, -.5, -.5, -.5, -.5]
    #   -> max2 - min2 = [2, 1, 2.5, 1.5, 3, 2, 3, 2], product 270.
    # Overlap: min(max) - max(min) = box 2's entries -> 270. IoU = 270 / (432 + 270 - 270) = 5/8.
    # The true volume IoU (and the axis-1 value, both boxes being axis-aligned) is .5/1.5 = 1/3.
    RT1 = make_rt(np.eye(3), [0, 0, 2])
    RT2 = make_rt(np.eye(3), [0.5, 0, 2])
    one = [1.0, 1.0, 1.0]
    assert legacy_iou_axis0(RT1, one, RT2, one) == pytest.approx(5 / 8, abs=1e-15)
    assert legacy_iou_axis1(RT1, one, RT2, one) == pytest.approx(1 / 3, abs=1e-15)
    # index 1 / index 2 swapped: same value without symmetry
    assert legacy_iou_axis0(RT2, one, RT1, one) == pytest.approx(5 / 8, abs=1e-15)


def test_axis0_shifted_unit_cubes_at_origin_by_hand():
    # Cubes centred at the origin and at (0.5, 0, 0). Corner 0 of box 1 is (.5, .5, .5): its
    # max == min, so the intersection product has a zero factor: the axis-0 "IoU" is 0 although
    # the boxes overlap by a third. Box 1 with itself: intersection = union = 0 -> 0/0 = NaN.
    RT1 = np.eye(4)
    RT2 = make_rt(np.eye(3), [0.5, 0, 0])
    one = [1.0, 1.0, 1.0]
    assert legacy_iou_axis0(RT1, one, RT2, one) == 0.0
    assert legacy_iou_axis1(RT1, one, RT2, one) == pytest.approx(1 / 3, abs=1e-15)
    assert np.isnan(legacy_iou_axis0(RT1, one, RT1, one))
    # the legacy symmetric max starts at 0 and skips NaN candidates
    assert legacy_iou_axis0(RT1, one, RT1, one, symmetric=True) == 0.0


def test_axis1_is_iou_of_camera_frame_aabbs():
    # Box 1 rotated (about y, then x) at t1; its camera-frame AABB has half extents |R| @ size/2.
    R1 = rot_x(0.3) @ rot_y(math.radians(35))
    size1 = np.array([0.2, 0.1, 0.3])
    t1 = np.array([0.02, -0.01, 0.8])
    size2 = np.array([0.25, 0.12, 0.28])
    t2 = np.array([0.05, 0.0, 0.82])
    h1 = np.abs(R1) @ (size1 / 2)
    expected = aabb_iou(t1 - h1, t1 + h1, t2 - size2 / 2, t2 + size2 / 2)
    got = legacy_iou_axis1(make_rt(R1, t1), size1, make_rt(np.eye(3), t2), size2)
    assert 0.2 < expected < 0.9
    assert got == pytest.approx(expected, rel=1e-12)


def test_axis1_square_prism_rotated_45_degrees():
    # A (1, 1, 0.5) prism rotated 45 deg about z has a (sqrt2, sqrt2, 0.5) AABB: axis-1 IoU with
    # that axis-aligned box is 1 (the exact IoU would be 1/sqrt2).
    RT1 = make_rt(rot_z(math.pi / 4), [0, 0, 1])
    RT2 = make_rt(np.eye(3), [0, 0, 1])
    got = legacy_iou_axis1(RT1, [1, 1, 0.5], RT2, [math.sqrt(2), math.sqrt(2), 0.5])
    assert got == pytest.approx(1.0, abs=1e-14)


def test_symmetric_recovers_a_rotation_about_y_by_a_multiple_of_18_degrees():
    # The prediction is the GT turned by 3 steps (54 deg) about its own y axis: without symmetry
    # the score drops, with it one of the 20 candidates undoes the turn.
    Rgt = rot_x(0.2) @ rot_z(0.1)
    t = [0.05, 0.02, 0.7]
    size = [0.1, 0.2, 0.15]
    RT2 = make_rt(Rgt, t)
    RT1 = make_rt(Rgt @ rot_y(-3 * 2 * math.pi / 20), t)
    for axis, f in IOU.items():
        plain = f(RT1, size, RT2, size)
        sym = f(RT1, size, RT2, size, symmetric=True)
        assert plain < 0.9
        assert sym == pytest.approx(f(RT2, size, RT2, size), rel=1e-12)


def test_y_rotations_built_like_the_legacy_code():
    Ry = legacy_y_rotations()
    assert Ry.shape == (20, 4, 4) and not Ry.flags.writeable
    np.testing.assert_array_equal(Ry[0], np.eye(4))
    for i in (1, 7, 19):
        th = 2 * math.pi * i / 20.0
        np.testing.assert_array_equal(
            Ry[i], [[np.cos(th), 0, np.sin(th), 0], [0, 1, 0, 0],
                    [-np.sin(th), 0, np.cos(th), 0], [0, 0, 0, 1]])


# ----------------------------------------------------------------------------------------------
# legacy IoU: properties and references
# ----------------------------------------------------------------------------------------------

SEEDS = st.integers(0, 2**32 - 1)


@settings(max_examples=40, deadline=None)
@given(seed=SEEDS, nocs=st.booleans(), spread=st.sampled_from([0.0, 0.3, 1.0]))
def test_vectorised_equals_literal_legacy(seed, nocs, spread):
    RT1, s1, RT2, s2, sym = random_pairs(seed, 12, nocs, spread)
    for axis, f in IOU.items():
        got = f(RT1, s1, RT2, s2, symmetric=sym)
        ref = np.array([slow_iou(RT1[i], s1[i], RT2[i], s2[i], sym[i], axis) for i in range(12)])
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=0)


def test_bit_identical_to_literal_legacy():
    # The vectorised code issues the same numpy/BLAS operations per box as the literal reference,
    # so on one machine the floats are identical, not merely close. This pins details that 1e-12
    # cannot see, e.g. SPD's `arccos(..) * 180 / pi` versus NOCS's `theta *= 180 / pi`.
    for nocs in (False, True):
        RT1, s1, RT2, s2, sym = random_pairs(2024 + nocs, 150, nocs, 0.3)
        for axis, f in IOU.items():
            got = f(RT1, s1, RT2, s2, symmetric=sym)
            ref = [slow_iou(RT1[i], s1[i], RT2[i], s2[i], sym[i], axis) for i in range(150)]
            np.testing.assert_array_equal(got, ref)
        for clip in (True, False):
            deg, cm = legacy_pose_error(RT1, RT2, symmetric=sym, clip=clip)
            ref = np.array([slow_pose_error(RT1[i], RT2[i], sym[i], clip) for i in range(150)])
            np.testing.assert_array_equal(deg, ref[:, 0])
            np.testing.assert_array_equal(cm, ref[:, 1])


@settings(max_examples=15, deadline=None)
@given(seed=SEEDS, nocs=st.booleans())
def test_vectorised_equals_pure_python_loops(seed, nocs):
    RT1, s1, RT2, s2, sym = random_pairs(seed, 4, nocs, 0.3)
    for axis, f in IOU.items():
        got = f(RT1, s1, RT2, s2, symmetric=sym)
        ref = [loop_iou(RT1[i], s1[i], RT2[i], s2[i], sym[i], axis) for i in range(4)]
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(seed=SEEDS, nocs=st.booleans(), spread=st.sampled_from([0.0, 0.3, 1.0]))
def test_symmetric_is_max_over_the_20_explicit_rotations(seed, nocs, spread):
    RT1, s1, RT2, s2, _ = random_pairs(seed, 8, nocs, spread)
    for f in IOU.values():
        plain = f(RT1, s1, RT2, s2)
        sym = f(RT1, s1, RT2, s2, symmetric=True)
        assert np.all(sym >= plain)
        cands = []
        for i in range(20):
            th = 2 * math.pi * i / 20
            cands.append(f(RT1 @ make_rt(rot_y(th), [0, 0, 0]), s1, RT2, s2))
        np.testing.assert_allclose(sym, np.maximum(np.max(cands, axis=0), 0.0), rtol=1e-12)
        assert np.all((sym >= 0) & (sym <= 1))


@settings(max_examples=30, deadline=None)
@given(seed=SEEDS, spread=st.sampled_from([0.0, 0.3, 1.0]))
def test_nocs_scaled_equals_metric_input(seed, spread):
    # The same boxes given as [sR | t] with NOCS-normalised scales and as [R | t] with metres.
    RTm, sm1, RTg, sm2, sym = random_pairs(seed, 10, False, spread)
    n1 = np.linalg.norm(sm1, axis=1)
    n2 = np.linalg.norm(sm2, axis=1)
    RTs1, RTs2 = RTm.copy(), RTg.copy()
    RTs1[:, :3, :3] *= n1[:, None, None]
    RTs2[:, :3, :3] *= n2[:, None, None]
    for f in IOU.values():
        a = f(RTm, sm1, RTg, sm2, symmetric=sym)
        b = f(RTs1, sm1 / n1[:, None], RTs2, sm2 / n2[:, None], symmetric=sym)
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)


def test_axis1_not_above_one_and_axis0_may_differ_from_axis1():
    RT1, s1, RT2, s2, sym = random_pairs(7, 200, True, 0.3)
    a0 = legacy_iou_axis0(RT1, s1, RT2, s2, symmetric=sym)
    a1 = legacy_iou_axis1(RT1, s1, RT2, s2, symmetric=sym)
    assert np.all((a1 >= 0) & (a1 <= 1 + 1e-12))
    assert np.all((a0 >= 0) & (a0 <= 1 + 1e-12))
    assert np.max(np.abs(a0 - a1)) > 0.05   # genuinely different quantities


def test_pairwise_broadcast_matches_loops():
    RT1, s1, _, _, _ = random_pairs(3, 5, True, 0.3)
    _, _, RT2, s2, _ = random_pairs(4, 4, True, 0.3)
    rng = np.random.default_rng(0)
    sym = rng.uniform(size=(5, 4)) < 0.5
    for axis, f in IOU.items():
        got = f(RT1[:, None], s1[:, None], RT2[None], s2[None], symmetric=sym)
        assert got.shape == (5, 4)
        for i in range(5):
            for j in range(4):
                assert got[i, j] == pytest.approx(
                    slow_iou(RT1[i], s1[i], RT2[j], s2[j], sym[i, j], axis), rel=1e-12, abs=0)
    # a scalar pair gives a scalar
    assert np.ndim(legacy_iou_axis0(RT1[0], s1[0], RT2[0], s2[0], symmetric=True)) == 0


def test_failed_alignment_identity_is_ordinary_input():
    # NOCS stores an identity matrix for a failed alignment: a box at the camera origin.
    RT2 = make_rt(np.eye(3), [0.0, 0.0, 0.8])
    size = [0.1, 0.1, 0.1]
    for axis, f in IOU.items():
        got = f(np.eye(4), [1.0, 1.0, 1.0], RT2, size, symmetric=True)
        assert got == slow_iou(np.eye(4), [1.0, 1.0, 1.0], RT2, size, True, axis)
        assert 0.0 <= got < 1e-3 or np.isnan(got)


def test_iou_input_validation():
    RT = np.eye(4)
    s = [0.1, 0.1, 0.1]
    with pytest.raises(ValueError, match="RT1"):
        legacy_iou_axis0(np.eye(3), s, RT, s)
    with pytest.raises(ValueError, match="size2"):
        legacy_iou_axis0(RT, s, RT, [0.1, 0.1])
    with pytest.raises(ValueError, match="NaN"):
        legacy_iou_axis1(RT, [np.nan, 1, 1], RT, s)
    bad = RT.copy()
    bad[0, 3] = np.inf
    with pytest.raises(ValueError, match="RT2"):
        legacy_iou_axis1(RT, s, bad, s)
    with pytest.raises(ValueError, match="size1"):
        legacy_iou_axis0(RT, [0.1, -0.1, 0.1], RT, s)
    with pytest.raises(ValueError, match="symmetric"):
        legacy_iou_axis0(RT, s, RT, s, symmetric=0.5)
    with pytest.raises(ValueError, match="broadcast"):
        legacy_iou_axis0(np.tile(RT, (3, 1, 1)), s, np.tile(RT, (2, 1, 1)), s)


# ----------------------------------------------------------------------------------------------
# legacy pose error
# ----------------------------------------------------------------------------------------------

def test_pose_error_by_hand():
    RT1 = make_rt(rot_z(math.radians(30)), [0.03, 0.04, 1.0])
    RT2 = make_rt(np.eye(3), [0.0, 0.0, 1.0])
    for clip in (True, False):
        deg, cm = legacy_pose_error(RT1, RT2, clip=clip)
        assert deg == pytest.approx(30.0, abs=1e-12)
        assert cm == pytest.approx(5.0, abs=1e-12)
        # about z the y axis moves by the same 30 degrees
        deg_s, _ = legacy_pose_error(RT1, RT2, symmetric=True, clip=clip)
        assert deg_s == pytest.approx(30.0, abs=1e-12)


def test_pose_error_symmetric_forgives_y_rotation_but_not_flip():
    Rgt = rot_x(0.4) @ rot_z(-0.2)
    RT2 = make_rt(Rgt, [0, 0, 1])
    turned = make_rt(Rgt @ rot_y(1.234), [0, 0, 1])
    assert legacy_pose_error(turned, RT2, symmetric=True)[0] == pytest.approx(0.0, abs=1e-5)
    assert legacy_pose_error(turned, RT2)[0] == pytest.approx(math.degrees(1.234), abs=1e-9)
    flipped = make_rt(Rgt @ rot_x(math.pi), [0, 0, 1])    # upside down
    assert legacy_pose_error(flipped, RT2, symmetric=True)[0] == pytest.approx(180.0, abs=1e-5)


def test_pose_error_scale_is_removed_by_cbrt_det():
    R = rot_x(0.3) @ rot_y(0.7)
    a = legacy_pose_error(make_rt(R, [0, 0, 1], s=0.237), make_rt(rot_y(0.2), [0, 0.01, 1], s=3.1))
    b = legacy_pose_error(make_rt(R, [0, 0, 1]), make_rt(rot_y(0.2), [0, 0.01, 1]))
    np.testing.assert_allclose(a, b, rtol=1e-12)


def test_unclipped_nocs_gives_nan_for_a_perfect_pose_clipped_does_not():
    rng = np.random.default_rng(11)
    R = random_rotations(rng, 400)
    RT = np.tile(np.eye(4), (400, 1, 1))
    RT[:, :3, :3] = R
    deg_nocs, _ = legacy_pose_error(RT, RT, clip=False)
    deg_spd, _ = legacy_pose_error(RT, RT, clip=True)
    nan = np.isnan(deg_nocs)
    # rounding pushes (trace - 1) / 2 above 1 for a good fraction of exact matches
    assert 0 < nan.sum() < 400
    assert not np.any(np.isnan(deg_spd))
    assert np.all(deg_spd[nan] == 0.0)
    assert np.all(deg_spd < 1e-4)
    for i in np.flatnonzero(nan)[:5]:
        assert np.isnan(slow_pose_error(RT[i], RT[i], False, False)[0])
    # NaN "passes" a threshold only if the comparison is written as in NOCS (skip if deg > d):
    d = deg_nocs[nan][0]
    assert not (d > 5.0) and not (d <= 5.0)


def test_pose_error_failed_alignment_identity():
    RT2 = make_rt(rot_y(0.5) @ rot_x(0.1), [0.1, -0.05, 0.9], s=0.3)
    for sym in (False, True):
        for clip in (False, True):
            deg, cm = legacy_pose_error(np.eye(4), RT2, symmetric=sym, clip=clip)
            ref = slow_pose_error(np.eye(4), RT2, sym, clip)
            assert (deg, cm) == ref
            assert cm == pytest.approx(100 * np.linalg.norm([0.1, -0.05, 0.9]), rel=1e-15)


def test_pose_error_singular_block_gives_nan_like_legacy():
    RT1 = np.eye(4)
    RT1[:3, :3] = 0.0
    deg, cm = legacy_pose_error(RT1, make_rt(np.eye(3), [0, 0, 1]))
    assert np.isnan(deg) and cm == pytest.approx(100.0)


@settings(max_examples=40, deadline=None)
@given(seed=SEEDS, nocs=st.booleans(), spread=st.sampled_from([0.0, 0.3, 1.0]))
def test_pose_error_equals_literal_legacy(seed, nocs, spread):
    RT1, _, RT2, _, sym = random_pairs(seed, 10, nocs, spread)
    for clip in (True, False):
        deg, cm = legacy_pose_error(RT1, RT2, symmetric=sym, clip=clip)
        ref = np.array([slow_pose_error(RT1[i], RT2[i], sym[i], clip) for i in range(10)])
        # near 0 degrees arccos amplifies one ulp of the cosine to ~1e-6 deg, so agreement to
        # 1e-12 means the same floats all the way through
        np.testing.assert_allclose(deg, ref[:, 0], rtol=1e-12, atol=1e-12, equal_nan=True)
        np.testing.assert_allclose(cm, ref[:, 1], rtol=1e-12, atol=0)


@settings(max_examples=30, deadline=None)
@given(seed=SEEDS)
def test_pose_error_against_independent_angle(seed):
    # Geodesic angle as atan2(sin, cos) with sin from the skew part of R1 R2^T, and the y-axis
    # angle as atan2(|a x b|, a.b): the legacy values agree wherever arccos is well conditioned.
    RT1, _, RT2, _, _ = random_pairs(seed, 10, True, 1.0)
    deg, cm = legacy_pose_error(RT1, RT2)
    deg_y, _ = legacy_pose_error(RT1, RT2, symmetric=True)
    for i in range(10):
        R1 = RT1[i, :3, :3] / np.cbrt(np.linalg.det(RT1[i, :3, :3]))
        R2 = RT2[i, :3, :3] / np.cbrt(np.linalg.det(RT2[i, :3, :3]))
        D = R1 @ R2.T
        sin = np.linalg.norm([D[2, 1] - D[1, 2], D[0, 2] - D[2, 0], D[1, 0] - D[0, 1]]) / 2
        angle = math.degrees(math.atan2(sin, (np.trace(D) - 1) / 2))
        if 1 < angle < 179:
            assert deg[i] == pytest.approx(angle, abs=1e-7)
        a, b = R1[:, 1], R2[:, 1]
        ang_y = math.degrees(math.atan2(np.linalg.norm(np.cross(a, b)), a @ b))
        if 1 < ang_y < 179:
            assert deg_y[i] == pytest.approx(ang_y, abs=1e-7)
        assert cm[i] == pytest.approx(100 * math.dist(RT1[i, :3, 3], RT2[i, :3, 3]), rel=1e-12)


def test_pose_error_broadcast_and_shapes():
    RT1, _, _, _, _ = random_pairs(5, 3, True, 1.0)
    _, _, RT2, _, _ = random_pairs(6, 4, True, 1.0)
    sym = np.array([True, False, True, False])
    deg, cm = legacy_pose_error(RT1[:, None], RT2[None], symmetric=sym)
    assert deg.shape == cm.shape == (3, 4)
    for i in range(3):
        for j in range(4):
            r = slow_pose_error(RT1[i], RT2[j], sym[j], True)
            assert deg[i, j] == pytest.approx(r[0], rel=1e-12, abs=1e-12)
            assert cm[i, j] == pytest.approx(r[1], rel=1e-12)
    d0, c0 = legacy_pose_error(RT1[0], RT2[0])
    assert np.ndim(d0) == 0 and np.ndim(c0) == 0


def test_pose_error_validation():
    RT = np.eye(4)
    bad = np.eye(4)
    bad[3, 2] = 1e-9
    with pytest.raises(ValueError, match=r"RT2: last row"):
        legacy_pose_error(RT, bad)
    stack = np.tile(RT, (3, 1, 1))
    stack[2, 3, 3] = 2.0
    with pytest.raises(ValueError, match=r"RT1: last row.*index \(2,\)"):
        legacy_pose_error(stack, RT)
    with pytest.raises(ValueError, match="RT1"):
        legacy_pose_error(np.eye(3), RT)
    nan = np.eye(4)
    nan[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        legacy_pose_error(RT, nan)
    with pytest.raises(ValueError, match="symmetric"):
        legacy_pose_error(RT, RT, symmetric="yes")
    with pytest.raises(ValueError, match="broadcast"):
        legacy_pose_error(np.tile(RT, (3, 1, 1)), np.tile(RT, (2, 1, 1)))
