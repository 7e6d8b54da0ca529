"""Tests for metrics.rotation: geodesic distance, symmetry-aware rotation error, translation error.

Oracles: axis-angle constructions (known angles), scipy's rotation magnitude, the naive
``arccos((trace - 1) / 2)`` twin of the legacy code (to show where it breaks), brute-force
minima over explicit symmetry sets and a dense scan over continuous symmetries.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial.transform import Rotation as SciRot

from metrics.rotation import rotation_error_deg, rotmat_geodesic_distance, translation_error_cm

from strategies import quat_to_matrix, rotations  # tests/strategies.py

#: Per-test settings (no global profile: other test files keep theirs).
common = settings(deadline=None, max_examples=60)

# ---- helpers (slow, readable, independent of the implementation) ----------------------------


def axis_angle(axis, angle):
    """Rodrigues: rotation by ``angle`` about unit ``axis``."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * (K @ K)


def Rx(a):
    return axis_angle([1, 0, 0], a)


def Ry(a):
    return axis_angle([0, 1, 0], a)


def Rz(a):
    return axis_angle([0, 0, 1], a)


def naive_geodesic(R1, R2):
    """The legacy formula, unclipped (original NOCS): arccos((trace(R1^T R2) - 1) / 2)."""
    with np.errstate(invalid="ignore"):
        return float(np.arccos((np.trace(R1.T @ R2) - 1.0) / 2.0))


def scipy_angle(R1, R2):
    """Independent oracle: scipy's magnitude of the relative rotation (radians)."""
    return float(SciRot.from_matrix(R1.T @ R2).magnitude())


unit_axes = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3).filter(
    lambda a: np.linalg.norm(a) > 0.2)
angles = st.floats(0.0, math.pi, allow_nan=False)


# ---- geodesic distance ----------------------------------------------------------------------


@common
@given(rotations)
def test_identical_inputs_give_exactly_zero(R):
    assert rotmat_geodesic_distance(R, R) == 0.0
    for sym in ("none", "x", "y", "z", np.array([Ry(math.pi)]), Rx(math.pi / 2)):
        assert rotation_error_deg(R, R, symmetry=sym) == 0.0


@common
@given(rotations, unit_axes, angles)
def test_known_angle_from_axis_angle(R, axis, theta):
    Q = axis_angle(axis, theta)
    assert abs(rotmat_geodesic_distance(R, R @ Q) - theta) < 1e-12
    assert abs(rotmat_geodesic_distance(R, Q @ R) - theta) < 1e-12
    assert abs(rotation_error_deg(R @ Q, R) - math.degrees(theta)) < 1e-10


@common
@given(rotations, rotations)
def test_exactly_symmetric_in_its_arguments(R1, R2):
    assert rotmat_geodesic_distance(R1, R2) == rotmat_geodesic_distance(R2, R1)


@common
@given(rotations, rotations, rotations)
def test_invariant_under_common_left_and_right_rotation(R1, R2, Q):
    d = rotmat_geodesic_distance(R1, R2)
    assert abs(rotmat_geodesic_distance(Q @ R1, Q @ R2) - d) < 1e-12
    assert abs(rotmat_geodesic_distance(R1 @ Q, R2 @ Q) - d) < 1e-12


@common
@given(rotations, rotations)
def test_agrees_with_scipy_and_the_textbook_formula_where_well_conditioned(R1, R2):
    d = rotmat_geodesic_distance(R1, R2)
    assert abs(d - scipy_angle(R1, R2)) < 1e-7
    if 1e-3 < d < math.pi - 1e-3:
        assert abs(d - naive_geodesic(R1, R2)) < 1e-9


@pytest.mark.parametrize("theta", [1e-12, 1e-10, 1e-9, 1e-8, 1e-6])
def test_accurate_near_zero_where_arccos_is_not(theta):
    R = quat_to_matrix([0.3, -0.5, 0.2, 0.7])
    Q = axis_angle([1, 2, 3], theta)
    ours = rotmat_geodesic_distance(R, R @ Q)
    assert abs(ours - theta) <= 1e-15 + 1e-6 * theta
    if theta <= 1e-9:
        # The arccos of a trace cannot resolve angles below ~1e-8 rad: it returns 0, ~1.5e-8
        # or NaN (a cosine rounded above 1).
        assert not abs(naive_geodesic(R, R @ Q) - theta) <= 0.5 * theta


@pytest.mark.parametrize("delta", [1e-3, 1e-6, 1e-9, 1e-11])
def test_accurate_near_180_degrees(delta):
    R = quat_to_matrix([0.3, -0.5, 0.2, 0.7])
    theta = math.pi - delta
    Q = axis_angle([1, -2, 0.5], theta)
    ours = rotmat_geodesic_distance(R, R @ Q)
    assert abs(ours - theta) < 1e-12
    if delta <= 1e-9:
        assert not abs(naive_geodesic(R, R @ Q) - theta) < 1e-12


def test_no_nan_for_a_half_turn_that_is_a_rotation_within_tolerance():
    # A half-turn scaled by (1 + 3e-5) passes the rotation check (tolerance 1e-4), but its
    # cosine (trace - 1) / 2 is below -1: the unclipped legacy formula returns NaN.
    R = Rz(math.pi) * (1 + 3e-5)
    assert math.isnan(naive_geodesic(np.eye(3), R))
    d = rotmat_geodesic_distance(np.eye(3), R)
    assert np.isfinite(d) and abs(d - math.pi) < 1e-9
    assert abs(rotation_error_deg(R, np.eye(3)) - 180.0) < 1e-6


def test_batched_and_broadcast_match_a_loop():
    rng = np.random.default_rng(0)
    A = SciRot.random(4, random_state=1).as_matrix().reshape(4, 1, 3, 3)
    B = SciRot.random(5, random_state=2).as_matrix()
    d = rotmat_geodesic_distance(A, B)
    assert d.shape == (4, 5)
    e = rotation_error_deg(A, B, symmetry="y")
    assert e.shape == (4, 5)
    for i in range(4):
        for j in range(5):
            assert abs(d[i, j] - scipy_angle(A[i, 0], B[j])) < 1e-7
            y1, y2 = A[i, 0][:, 1], B[j][:, 1]
            assert abs(e[i, j] - math.degrees(math.acos(np.clip(y1 @ y2, -1, 1)))) < 1e-6
    del rng


# ---- continuous symmetry ("x", "y", "z") ----------------------------------------------------


@common
@given(rotations, rotations, st.floats(-math.pi, math.pi, allow_nan=False),
       st.floats(-math.pi, math.pi, allow_nan=False))
def test_y_symmetric_error_ignores_rotations_about_the_own_y_axis(Rp, Rg, a, b):
    e = rotation_error_deg(Rp, Rg, symmetry="y")
    assert abs(rotation_error_deg(Rp @ Ry(a), Rg, symmetry="y") - e) < 1e-9
    assert abs(rotation_error_deg(Rp, Rg @ Ry(b), symmetry="y") - e) < 1e-9
    # It never exceeds the full geodesic error.
    assert e <= rotation_error_deg(Rp, Rg) + 1e-9


@common
@given(rotations, angles)
def test_axis_symmetric_error_known_tilts(R, theta):
    deg = math.degrees(theta)
    assert abs(rotation_error_deg(R @ Rx(theta), R, symmetry="y") - deg) < 1e-9
    assert abs(rotation_error_deg(R @ Rz(theta), R, symmetry="x") - deg) < 1e-9
    assert abs(rotation_error_deg(R @ Ry(theta), R, symmetry="z") - deg) < 1e-9
    # Rotating about the symmetry axis itself is free.
    assert rotation_error_deg(R @ Ry(theta), R, symmetry="y") < 1e-9


def test_y_symmetry_does_not_forgive_an_upside_down_prediction():
    R = quat_to_matrix([0.9, 0.1, -0.3, 0.2])
    assert abs(rotation_error_deg(R @ Rx(math.pi), R, symmetry="y") - 180.0) < 1e-9
    assert abs(rotation_error_deg(R @ Rz(math.pi), R, symmetry="Y") - 180.0) < 1e-9


@settings(common, max_examples=25)
@given(rotations, rotations)
def test_y_symmetric_error_is_the_minimum_over_a_dense_scan_of_equivalent_poses(Rp, Rg):
    e = float(rotation_error_deg(Rp, Rg, symmetry="y"))
    K = 3600
    phis = 2 * math.pi * np.arange(K) / K
    Ys = SciRot.from_rotvec(np.outer(phis, [0.0, 1.0, 0.0])).as_matrix()
    scan = math.degrees(SciRot.from_matrix(Rp.T @ Rg @ Ys).magnitude().min())
    # min over the circle = the y-axis angle; a grid of step h overshoots by at most h / 2.
    assert e - 1e-6 <= scan <= e + 180.0 / K + 1e-6


# ---- discrete symmetry sets -----------------------------------------------------------------


def brute_force_min(Rp, Rg, S):
    return min(math.degrees(scipy_angle(Rp, Rg @ s)) for s in [np.eye(3), *S])


@common
@given(rotations, rotations)
def test_two_fold_symmetry_set_gives_the_minimum(Rp, Rg):
    S = np.array([np.eye(3), Ry(math.pi)])
    e = rotation_error_deg(Rp, Rg, symmetry=S)
    assert abs(e - brute_force_min(Rp, Rg, S)) < 1e-6
    assert e <= rotation_error_deg(Rp, Rg) + 1e-12
    # The identity is implied: {Ry(pi)} alone means the same set.
    assert rotation_error_deg(Rp, Rg, symmetry=S[1:]) == e
    assert rotation_error_deg(Rp, Rg, symmetry=S[1]) == e
    # The set is a group, so composing the prediction with a symmetry changes nothing.
    assert abs(rotation_error_deg(Rp @ Ry(math.pi), Rg, symmetry=S) - e) < 1e-9


@common
@given(rotations)
def test_symmetric_prediction_has_zero_error(Rg):
    S = np.array([Ry(math.pi)])
    assert rotation_error_deg(Rg @ Ry(math.pi), Rg, symmetry=S) < 1e-9
    assert abs(rotation_error_deg(Rg @ Ry(math.pi), Rg) - 180.0) < 1e-9


@common
@given(rotations, rotations)
def test_box_symmetry_group_brute_force(Rp, Rg):
    S = np.array([Rx(math.pi), Ry(math.pi), Rz(math.pi)])  # with I: the Klein four-group
    e = rotation_error_deg(Rp, Rg, symmetry=S)
    assert abs(e - brute_force_min(Rp, Rg, S)) < 1e-6
    for s in S:
        assert abs(rotation_error_deg(Rp @ s, Rg, symmetry=S) - e) < 1e-9


def test_dense_discrete_set_approaches_the_continuous_symmetry():
    Rp = quat_to_matrix([0.5, 0.4, -0.3, 0.1])
    Rg = quat_to_matrix([0.2, -0.1, 0.9, 0.3])
    K = 360
    S = np.array([Ry(2 * math.pi * k / K) for k in range(1, K)])
    cont = rotation_error_deg(Rp, Rg, symmetry="y")
    disc = rotation_error_deg(Rp, Rg, symmetry=S)
    assert cont - 1e-9 <= disc <= cont + 180.0 / K


def test_symmetry_set_batched_and_per_item():
    Rp = SciRot.random(6, random_state=3).as_matrix()
    Rg = SciRot.random(6, random_state=4).as_matrix()
    S = np.array([Ry(math.pi)])
    e = rotation_error_deg(Rp, Rg, symmetry=S)
    assert e.shape == (6,)
    for i in range(6):
        assert abs(e[i] - brute_force_min(Rp[i], Rg[i], S)) < 1e-6
    # Per-item sets (6, K, 3, 3) broadcast with the inputs.
    Sper = np.stack([np.array([Ry(math.pi)]) if i % 2 else np.array([Rx(math.pi)])
                     for i in range(6)])
    e2 = rotation_error_deg(Rp, Rg, symmetry=Sper)
    for i in range(6):
        assert abs(e2[i] - brute_force_min(Rp[i], Rg[i], Sper[i])) < 1e-6


# ---- validation -----------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [
    2 * np.eye(3),                       # scaled
    np.diag([1.0, 1.0, -1.0]),           # reflection
    np.eye(3) + 1e-2,                    # not orthonormal
    np.full((3, 3), np.nan),             # non-finite
])
def test_non_rotations_raise(bad):
    with pytest.raises(ValueError):
        rotmat_geodesic_distance(bad, np.eye(3))
    with pytest.raises(ValueError):
        rotation_error_deg(np.eye(3), bad)
    with pytest.raises(ValueError):
        rotation_error_deg(np.eye(3), np.eye(3), symmetry=np.array([bad]))


def test_bad_shapes_and_symmetry_values_raise():
    with pytest.raises(ValueError, match="shape"):
        rotmat_geodesic_distance(np.eye(2), np.eye(2))
    with pytest.raises(ValueError, match="unknown"):
        rotation_error_deg(np.eye(3), np.eye(3), symmetry="w")
    with pytest.raises(ValueError, match="empty"):
        rotation_error_deg(np.eye(3), np.eye(3), symmetry=np.zeros((0, 3, 3)))
    with pytest.raises(ValueError, match="broadcast"):
        rotation_error_deg(np.tile(np.eye(3), (4, 1, 1)), np.eye(3),
                           symmetry=np.tile(np.eye(3), (3, 2, 1, 1)))
    assert rotation_error_deg(np.eye(3), Ry(0.5), symmetry=None) == rotation_error_deg(
        np.eye(3), Ry(0.5))


# ---- translation error ----------------------------------------------------------------------


def test_translation_error_known_values_in_cm():
    assert translation_error_cm([0, 0, 1], [0.03, 0.04, 1]) == pytest.approx(5.0, abs=1e-12)
    e = translation_error_cm(np.zeros((4, 1, 3)), np.eye(3))
    assert e.shape == (4, 3) and np.allclose(e, 100.0)


@common
@given(st.tuples(*[st.floats(-10, 10, allow_nan=False)] * 3),
       st.tuples(*[st.floats(-10, 10, allow_nan=False)] * 3),
       st.tuples(*[st.floats(-10, 10, allow_nan=False)] * 3))
def test_translation_error_symmetric_and_shift_invariant(a, b, c):
    a, b, c = map(np.array, (a, b, c))
    e = translation_error_cm(a, b)
    assert e == translation_error_cm(b, a)
    assert abs(translation_error_cm(a + c, b + c) - e) < 1e-9
    assert abs(e - 100.0 * math.dist(a, b)) < 1e-9


def test_translation_error_validation():
    with pytest.raises(ValueError):
        translation_error_cm([0, 0], [0, 0])
    with pytest.raises(ValueError):
        translation_error_cm([0, 0, np.inf], [0, 0, 0])
