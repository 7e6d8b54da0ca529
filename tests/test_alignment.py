"""Tests for metrics.alignment: Umeyama similarity alignment and seeded RANSAC.

Oracles: exact recovery of constructed transforms; Horn's quaternion method (slow, readable,
no SVD) and a direct scipy least-squares optimisation as independent solvers of the same
problem; a twin of the legacy NOCS rotation convention; the inlier definition recomputed
from scratch.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation as SciRot

from metrics.alignment import (
    RansacResult,
    _minimal_similarity,
    _umeyama_core,
    ransac_umeyama,
    ransac_umeyama_batch,
    umeyama,
)

from posebench.testing.workloads import alignment_instance as make_instance
from strategies import quat_to_matrix, rotations  # tests/strategies.py

#: Per-test settings (no global profile: other test files keep theirs).
common = settings(deadline=None, max_examples=50)


# ---- slow readable references ---------------------------------------------------------------


def horn_similarity(src, dst, with_scale=True):
    """Horn (1987): the rotation maximising sum_i y_i . R x_i is the quaternion eigenvector of
    the largest eigenvalue of a symmetric 4x4 matrix built from the cross-covariance; then the
    least-squares scale of dst ~ s R src (Umeyama's, asymmetric) and the translation."""
    mx, my = src.mean(axis=0), dst.mean(axis=0)
    X, Y = src - mx, dst - my
    S = X.T @ Y  # S[a, b] = sum_i x_ia y_ib
    (sxx, sxy, sxz), (syx, syy, syz), (szx, szy, szz) = S
    N = np.array([
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ])
    vals, vecs = np.linalg.eigh(N)
    R = quat_to_matrix(vecs[:, np.argmax(vals)])
    s = float(np.sum(Y * (X @ R.T)) / np.sum(X * X)) if with_scale else 1.0
    return s, R, my - s * R @ mx


def scipy_similarity(src, dst, starts):
    """Direct numerical least squares over (rotation vector, log scale, translation)."""
    def resid(p):
        R = SciRot.from_rotvec(p[:3]).as_matrix()
        return (dst - (math.exp(p[3]) * src @ R.T + p[4:])).ravel()

    best = None
    for p0 in starts:
        r = least_squares(resid, p0, xtol=1e-15, ftol=1e-15, gtol=1e-15)
        if best is None or r.cost < best.cost:
            best = r
    return 2.0 * best.cost  # sum of squared residuals


def sse(src, dst, s, R, t):
    return float(np.sum((dst - (s * src @ R.T + t)) ** 2))


def nocs_style_rotation(src, dst):
    """The rotation as the legacy NOCS ``estimateSimilarityUmeyama`` returns it: the SVD solution
    for dst ~ s R src + t, *transposed* (it is meant for row vectors: src @ (s R^T)). Written
    from that description, not copied."""
    X = src - src.mean(axis=0)
    Y = dst - dst.mean(axis=0)
    U, _, Vh = np.linalg.svd(Y.T @ X / len(src))
    if np.linalg.det(U) * np.linalg.det(Vh) < 0:
        U[:, -1] = -U[:, -1]
    return (U @ Vh).T


def naive_svd_rotation(src, dst):
    """Umeyama without the det correction (the bug it guards against)."""
    X = src - src.mean(axis=0)
    Y = dst - dst.mean(axis=0)
    U, _, Vh = np.linalg.svd(Y.T @ X)
    return U @ Vh


translations = st.tuples(*[st.floats(-100, 100, allow_nan=False)] * 3).map(np.array)
log_scales = st.floats(-4, 4, allow_nan=False)
seeds = st.integers(0, 2**32 - 1)


def well_spread(src):
    sv = np.linalg.svd(src - src.mean(axis=0), compute_uv=False)
    return sv[-1] > 1e-2 * sv[0] if len(src) > 3 else sv[1] > 1e-2 * sv[0]


# ---- umeyama --------------------------------------------------------------------------------


@common
@given(rotations, log_scales, translations, st.integers(3, 40), seeds)
def test_umeyama_recovers_a_similarity_exactly(R, logs, t, n, seed):
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(n, 3)) * rng.uniform(0.1, 10.0)
    assume(well_spread(src))
    s = math.exp(logs)
    dst = s * src @ R.T + t
    s2, R2, t2 = umeyama(src, dst)
    assert abs(s2 / s - 1) < 1e-9
    assert np.abs(R2 - R).max() < 1e-9
    scale = 1.0 + np.abs(t).max() + s * np.abs(src).max()
    assert np.abs(t2 - t).max() < 1e-9 * scale
    assert abs(np.linalg.det(R2) - 1) < 1e-12


@common
@given(rotations, translations, seeds)
def test_umeyama_rigid_mode(R, t, seed):
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(12, 3))
    s_true = rng.uniform(0.5, 2.0)
    dst = s_true * src @ R.T + t
    s2, R2, t2 = umeyama(src, dst, with_scale=False)
    assert s2 == 1.0
    assert np.abs(R2 - R).max() < 1e-9  # the rotation does not depend on the scale
    assert np.allclose(t2, dst.mean(0) - R2 @ src.mean(0), atol=1e-9)
    _, Rh, th = horn_similarity(src, dst, with_scale=False)
    assert np.allclose(R2, Rh, atol=1e-9) and np.allclose(t2, th, atol=1e-8)


@common
@given(rotations, log_scales, translations, seeds, st.floats(1e-4, 0.3))
def test_umeyama_matches_horn_quaternion_oracle_with_noise(R, logs, t, seed, noise):
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(30, 3))
    s = math.exp(logs)
    dst = s * src @ R.T + t + rng.normal(scale=noise * s, size=src.shape)
    s2, R2, t2 = umeyama(src, dst)
    sh, Rh, th = horn_similarity(src, dst)
    assert abs(s2 / sh - 1) < 1e-8
    assert np.abs(R2 - Rh).max() < 1e-7
    assert np.abs(t2 - th).max() < 1e-7 * (1 + np.abs(t).max() + s)


@pytest.mark.parametrize("seed", range(4))
def test_umeyama_is_the_least_squares_minimum_scipy_oracle(seed):
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(25, 3))
    R = SciRot.random(random_state=seed).as_matrix()
    dst = 1.7 * src @ R.T + [0.3, -1.0, 2.0] + rng.normal(scale=0.2, size=src.shape)
    s2, R2, t2 = umeyama(src, dst)
    ours = sse(src, dst, s2, R2, t2)
    starts = [np.zeros(7)] + [np.r_[SciRot.random(random_state=100 + k).as_rotvec(), 0, 0, 0, 0]
                              for k in range(3)]
    assert ours <= scipy_similarity(src, dst, starts) * (1 + 1e-9) + 1e-12
    # And a local check: perturbing the solution never lowers the cost.
    for k in range(20):
        dR = SciRot.from_rotvec(rng.normal(scale=1e-3, size=3)).as_matrix()
        assert sse(src, dst, s2 * (1 + rng.normal(scale=1e-3)), dR @ R2,
                   t2 + rng.normal(scale=1e-3, size=3)) >= ours


def test_umeyama_noise_tolerance():
    rng = np.random.default_rng(7)
    src = rng.uniform(-0.5, 0.5, size=(500, 3))
    R = SciRot.from_rotvec([0.4, -1.1, 0.7]).as_matrix()
    s, t = 0.25, np.array([0.1, 0.0, 0.8])
    dst = s * src @ R.T + t + rng.normal(scale=0.0025, size=src.shape)
    s2, R2, t2 = umeyama(src, dst)
    ang = math.degrees(SciRot.from_matrix(R2.T @ R).magnitude())
    assert ang < 0.5 and abs(s2 / s - 1) < 0.01 and np.linalg.norm(t2 - t) < 1e-3


def test_reflection_case_still_returns_the_best_proper_rotation():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(40, 3)) * [3.0, 2.0, 0.5]
    mirror = np.diag([1.0, 1.0, -1.0])
    dst = src @ mirror.T + rng.normal(scale=0.01, size=src.shape)
    # The uncorrected SVD solution is the reflection.
    assert np.linalg.det(naive_svd_rotation(src, dst)) < 0
    s, R, t = umeyama(src, dst)
    assert abs(np.linalg.det(R) - 1) < 1e-12 and np.allclose(R.T @ R, np.eye(3), atol=1e-12)
    sh, Rh, th = horn_similarity(src, dst)
    assert np.allclose(R, Rh, atol=1e-8) and abs(s - sh) < 1e-9
    # Optimal among proper rotations: the best of many random starts is not better.
    starts = [np.r_[SciRot.random(random_state=k).as_rotvec(), 0, 0, 0, 0] for k in range(6)]
    assert sse(src, dst, s, R, t) <= scipy_similarity(src, dst, starts) * (1 + 1e-9) + 1e-12


@common
@given(rotations, log_scales, translations, seeds)
def test_planar_source_is_recovered_exactly(R, logs, t, seed):
    rng = np.random.default_rng(seed)
    src = np.c_[rng.normal(size=(10, 2)), np.zeros(10)]  # rank-2: the third direction is free
    assume(well_spread(src[:, :2]))
    s = math.exp(logs)
    dst = s * src @ R.T + t
    s2, R2, t2 = umeyama(src, dst)
    assert np.abs(R2 - R).max() < 1e-9 and abs(s2 / s - 1) < 1e-9


def test_catches_the_transposed_rotation_bug_of_the_nocs_aligner():
    R0 = SciRot.from_rotvec(np.deg2rad(60) * np.array([1, 2, 3]) / math.sqrt(14)).as_matrix()
    assert np.abs(R0 - R0.T).max() > 0.5  # non-symmetric: R0 and R0^T differ a lot
    rng = np.random.default_rng(11)
    src = rng.uniform(-0.5, 0.5, size=(200, 3))
    s0, t0 = 0.3, np.array([0.05, -0.1, 0.9])
    dst = s0 * src @ R0.T + t0
    s, R, t = umeyama(src, dst)
    assert np.abs(R - R0).max() < 1e-12
    # Used as dst = s R src + t, our R reproduces dst; its transpose does not.
    assert np.abs(s * src @ R.T + t - dst).max() < 1e-12
    t_bad = dst.mean(0) - s * R.T @ src.mean(0)
    assert np.abs(s * src @ R + t_bad - dst).max() > 0.05
    # The legacy convention returns exactly that transpose: it must be transposed to be used.
    R_nocs = nocs_style_rotation(src, dst)
    assert np.abs(R_nocs.T - R).max() < 1e-12
    assert np.abs(R_nocs - R0).max() > 0.5


def test_umeyama_batched_and_broadcast_match_a_loop():
    rng = np.random.default_rng(5)
    src = rng.normal(size=(15, 3))
    Rs = SciRot.random(6, random_state=5).as_matrix().reshape(2, 3, 3, 3)
    ts = rng.normal(size=(2, 3, 3))
    dst = 0.7 * np.einsum("abij,nj->abni", Rs, src) + ts[:, :, None, :]
    dst = dst + rng.normal(scale=0.01, size=dst.shape)
    s, R, t = umeyama(src, dst)  # src (15, 3) broadcasts against dst (2, 3, 15, 3)
    assert s.shape == (2, 3) and R.shape == (2, 3, 3, 3) and t.shape == (2, 3, 3)
    for a in range(2):
        for b in range(3):
            s1, R1, t1 = umeyama(src, dst[a, b])
            assert abs(s[a, b] - s1) < 1e-12 and np.allclose(R[a, b], R1, atol=1e-12)
            assert np.allclose(t[a, b], t1, atol=1e-12)


@pytest.mark.parametrize("src,dst,match", [
    (np.zeros((5, 3)), np.zeros((4, 3)), "points"),
    (np.zeros((5, 2)), np.zeros((5, 2)), "shape"),
    (np.ones(3), np.ones(3), r"\(\.\.\., N, 3\)"),
    (np.random.default_rng(0).normal(size=(2, 3)), np.random.default_rng(1).normal(size=(2, 3)),
     "at least 3"),
    (np.array([[0, 0, 0], [1, 1, 1], [np.nan, 0, 0]]), np.eye(3), "NaN"),
    (np.outer(np.arange(6), [1.0, 2.0, 3.0]), np.random.default_rng(2).normal(size=(6, 3)),
     "src points are collinear"),
    (np.ones((6, 3)), np.random.default_rng(3).normal(size=(6, 3)), "src points coincide"),
    (np.random.default_rng(4).normal(size=(6, 3)), np.ones((6, 3)), "dst points coincide"),
    (np.random.default_rng(5).normal(size=(6, 3)), np.outer(np.arange(6), [0.0, 1.0, 1.0]),
     "dst points are collinear"),
])
def test_umeyama_rejects_bad_input(src, dst, match):
    with pytest.raises(ValueError, match=match):
        umeyama(src, dst)


def test_umeyama_names_the_degenerate_instance_of_a_batch():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(3, 8, 3))
    src[1] = np.outer(np.arange(8), [1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"instance \(1,\).*collinear"):
        umeyama(src, src + 1.0)


# ---- the minimal (3-point) solver -----------------------------------------------------------


def test_minimal_solver_equals_svd_umeyama_on_random_and_mirrored_triplets():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(2000, 3, 3))
    Y = rng.normal(size=(2000, 3, 3))  # arbitrary, many mirrored relative to X
    Y[:500] = 0.4 * X[:500] @ SciRot.random(500, random_state=1).as_matrix().transpose(0, 2, 1)
    s, R, t, ok = _minimal_similarity(X, Y, True, None)
    s2, R2, t2, ok2 = _umeyama_core(X, Y)
    assert ok.all() and ok2.all()
    assert np.abs(s - s2).max() < 1e-9 * np.abs(s2).max()
    assert np.abs(R - R2).max() < 1e-9 and np.abs(t - t2).max() < 1e-9
    assert np.allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_minimal_solver_flags_degenerate_triplets():
    X = np.array([[[0, 0, 0], [1, 0, 0], [2, 0, 0]],          # collinear src
                  [[0, 0, 0], [0, 0, 0], [1, 1, 0]],          # coincident src points
                  [[0, 0, 0], [1, 0, 0], [0, 1, 0]]], float)  # fine
    Y = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]],
                  [[0, 0, 0], [1, 0, 0], [0, 1, 0]],
                  [[1, 1, 1], [1, 1, 1], [1, 1, 1]]], float)  # coincident dst
    _, R, t, ok = _minimal_similarity(X, Y, True, None)
    assert not ok.any() and np.isfinite(R).all() and np.isfinite(t).all()


# ---- RANSAC ---------------------------------------------------------------------------------


def rot_err_deg(R1, R2):
    return math.degrees(SciRot.from_matrix(R1.T @ R2).magnitude())


def inliers_from_scratch(res, src, dst, k=0.1, extent=None):
    """The documented inlier definition: residual / s < k * extent (bbox diagonal of src)."""
    L = np.linalg.norm(src.max(0) - src.min(0)) if extent is None else extent
    r = np.linalg.norm(dst - (res.scale * src @ res.rotation.T + res.translation), axis=1)
    return r / res.scale < k * L, r / res.scale - k * L


@pytest.mark.parametrize("seed", range(6))
def test_ransac_recovers_the_transform_with_40pct_outliers_and_noise(seed):
    src, dst, (s, R, t), true_inl = make_instance(seed)
    res = ransac_umeyama(src, dst, seed=seed)
    assert res.success, res.message
    assert rot_err_deg(res.rotation, R) < 0.5
    assert np.linalg.norm(res.translation - t) < 2e-3
    assert abs(res.scale / s - 1) < 0.01
    tp = np.count_nonzero(res.inliers & true_inl)
    assert tp / np.count_nonzero(res.inliers) > 0.98  # precision
    assert tp / np.count_nonzero(true_inl) > 0.99  # recall
    assert 0.002 < res.rmse < 0.01  # ~ sqrt(3) x 2.5 mm, plus the few outliers kept
    # The mask is exactly the documented definition for the returned model.
    mask, margin = inliers_from_scratch(res, src, dst)
    assert np.array_equal(mask, res.inliers) or np.abs(margin[mask != res.inliers]).max() < 1e-9
    # Refinement converged: the model is the least-squares fit of its own inliers.
    s2, R2, t2 = umeyama(src[res.inliers], dst[res.inliers])
    assert abs(s2 - res.scale) < 1e-9 and np.allclose(R2, res.rotation, atol=1e-9)
    assert np.allclose(t2, res.translation, atol=1e-9)


def test_ransac_is_deterministic_for_a_seed():
    src, dst, _, _ = make_instance(42)
    a = ransac_umeyama(src, dst, seed=123)
    b = ransac_umeyama(src, dst, seed=123)
    for f in ("scale", "success", "n_iterations", "rmse", "message"):
        assert getattr(a, f) == getattr(b, f)
    for f in ("rotation", "translation", "inliers"):
        assert np.array_equal(getattr(a, f), getattr(b, f))
    c = ransac_umeyama(src, dst, seed=np.random.default_rng(123))
    assert np.array_equal(a.rotation, c.rotation) and a.n_iterations == c.n_iterations


@settings(common, max_examples=25)
@given(rotations, st.floats(-3, 3), translations, seeds, st.floats(0.0, 0.6))
def test_ransac_is_exact_without_noise(R, logs, t, seed, outlier_ratio):
    rng = np.random.default_rng(seed)
    n = 300
    src = rng.uniform(-1, 1, size=(n, 3))
    s = math.exp(logs)
    dst = s * src @ R.T + t
    out = rng.random(n) < outlier_ratio
    # Outliers displaced by 0.5-1.5 source extents (the threshold is 0.1 of it), in dst units.
    L = np.linalg.norm(src.max(0) - src.min(0))
    u = rng.normal(size=(out.sum(), 3))
    u *= rng.uniform(0.5, 1.5, size=(out.sum(), 1)) / np.linalg.norm(u, axis=1, keepdims=True)
    dst[out] += s * L * u
    res = ransac_umeyama(src, dst, seed=seed)
    assert res.success, res.message
    assert abs(res.scale / s - 1) < 1e-9 and np.abs(res.rotation - R).max() < 1e-9
    assert np.abs(res.translation - t).max() < 1e-9 * (1 + np.abs(t).max() + s)
    mask, _ = inliers_from_scratch(res, src, dst)
    assert np.array_equal(mask, res.inliers)
    assert np.array_equal(res.inliers, ~out)  # exactly the clean correspondences


def test_relative_threshold_makes_the_result_unit_free():
    src, dst, _, _ = make_instance(8)
    a = ransac_umeyama(src, dst, seed=1)
    b = ransac_umeyama(7.0 * src, 1000.0 * dst, seed=1)  # other NOCS scaling; millimetres
    assert np.array_equal(a.inliers, b.inliers) and a.n_iterations == b.n_iterations
    assert abs(b.scale / (a.scale * 1000.0 / 7.0) - 1) < 1e-9
    assert np.allclose(a.rotation, b.rotation, atol=1e-9)
    assert np.allclose(1000.0 * a.translation, b.translation, atol=1e-6)
    assert abs(b.rmse / (1000.0 * a.rmse) - 1) < 1e-9


def test_explicit_extent_is_a_rescaled_threshold():
    src, dst, _, _ = make_instance(9)
    L = np.linalg.norm(src.max(0) - src.min(0))
    a = ransac_umeyama(src, dst, seed=2, extent=1.0, inlier_threshold=0.08)
    b = ransac_umeyama(src, dst, seed=2, inlier_threshold=0.08 / L)
    assert np.array_equal(a.inliers, b.inliers) and abs(a.scale - b.scale) < 1e-12
    mask, _ = inliers_from_scratch(a, src, dst, k=0.08, extent=1.0)
    assert np.array_equal(mask, a.inliers)


def test_rigid_ransac():
    src, dst, (s, R, t), true_inl = make_instance(10, s=1.0)
    res = ransac_umeyama(src, dst, seed=0, with_scale=False)
    assert res.success and res.scale == 1.0
    assert rot_err_deg(res.rotation, R) < 0.5 and np.linalg.norm(res.translation - t) < 2e-3


def test_adaptive_stopping():
    clean_src, clean_dst, _, _ = make_instance(11, outlier_ratio=0.0)
    assert ransac_umeyama(clean_src, clean_dst, seed=0).n_iterations == 32  # one round
    assert ransac_umeyama(clean_src, clean_dst, seed=0, batch_size=5).n_iterations == 5
    src, dst, (s, R, t), true_inl = make_instance(12, outlier_ratio=0.75)
    res = ransac_umeyama(src, dst, seed=0, batch_size=8)
    assert res.success and rot_err_deg(res.rotation, R) < 1.0
    w = np.count_nonzero(true_inl) / len(src)
    expected = math.log(0.01) / math.log(1 - w ** 3)  # ~ 280 draws at 25% inliers
    assert 0.3 * expected < res.n_iterations < 3 * expected + 8
    capped = ransac_umeyama(src, dst, seed=0, batch_size=8, max_iterations=20)
    assert capped.n_iterations == 20


@pytest.mark.parametrize("n", [0, 1, 2, 3])
def test_ransac_fails_cleanly_on_too_few_points(n):
    rng = np.random.default_rng(n)
    res = ransac_umeyama(rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), seed=0)
    assert not res.success and "too few" in res.message
    assert_clean_failure(res, n)


def test_three_points_succeed_when_allowed():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(3, 3))
    R = SciRot.random(random_state=0).as_matrix()
    res = ransac_umeyama(src, 2 * src @ R.T + 1, seed=0, min_inliers=3)
    assert res.success and np.abs(res.rotation - R).max() < 1e-9


def assert_clean_failure(res, n):
    assert res.scale == 1.0 and np.array_equal(res.rotation, np.eye(3))
    assert np.array_equal(res.translation, np.zeros(3))
    assert res.inliers.shape == (n,) and res.inliers.dtype == bool and not res.inliers.any()
    assert res.rmse == math.inf and res.message
    for v in (res.scale, res.rotation, res.translation):
        assert not np.isnan(v).any()


def test_ransac_fails_cleanly_on_pure_noise():
    rng = np.random.default_rng(5)
    src = rng.uniform(-0.5, 0.5, size=(500, 3))
    dst = rng.uniform(-0.5, 0.5, size=(500, 3))
    res = ransac_umeyama(src, dst, seed=0, max_iterations=300)
    assert not res.success and "no consensus" in res.message
    assert res.n_iterations == 300
    assert_clean_failure(res, 500)


def test_ransac_fails_cleanly_on_degenerate_input():
    line = np.outer(np.linspace(0, 1, 50), [1.0, 2.0, 3.0])
    rng = np.random.default_rng(0)
    res = ransac_umeyama(line, rng.normal(size=(50, 3)), seed=0, max_iterations=64)
    assert not res.success and "non-degenerate" in res.message
    assert_clean_failure(res, 50)
    res = ransac_umeyama(rng.normal(size=(50, 3)), np.ones((50, 3)), seed=0)
    assert not res.success and "dst points coincide" in res.message
    assert_clean_failure(res, 50)


def test_ransac_result_is_frozen_and_read_only():
    src, dst, _, _ = make_instance(3, n=200)
    res = ransac_umeyama(src, dst, seed=0)
    assert isinstance(res, RansacResult)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.scale = 2.0
    with pytest.raises(ValueError):
        res.inliers[0] = not res.inliers[0]
    M = res.matrix
    assert np.allclose(M[:3, :3], res.scale * res.rotation) and np.allclose(M[:3, 3],
                                                                            res.translation)
    assert res.n_inliers == np.count_nonzero(res.inliers)


@pytest.mark.parametrize("kwargs,match", [
    (dict(inlier_threshold=0.0), "inlier_threshold"),
    (dict(inlier_threshold=float("nan")), "inlier_threshold"),
    (dict(confidence=1.0), "confidence"),
    (dict(confidence="high"), "confidence"),
    (dict(max_iterations=0), "max_iterations"),
    (dict(batch_size=2.5), "batch_size"),
    (dict(refine_iterations=-1), "refine_iterations"),
    (dict(min_inlier_ratio=1.5), "min_inlier_ratio"),
    (dict(min_inliers=2), "min_inliers"),
    (dict(extent=-1.0), "extent"),
    (dict(seed=None), "seed"),
    (dict(seed=-3), "seed"),
    (dict(seed="abc"), "seed"),
])
def test_ransac_rejects_bad_parameters(kwargs, match):
    src, dst, _, _ = make_instance(0, n=50)
    kw = dict(seed=0)
    kw.update(kwargs)
    with pytest.raises(ValueError, match=match):
        ransac_umeyama(src, dst, **kw)


def test_ransac_rejects_bad_arrays():
    a = np.zeros((10, 3))
    with pytest.raises(ValueError, match="points"):
        ransac_umeyama(a, np.zeros((9, 3)), seed=0)
    with pytest.raises(ValueError, match="shape"):
        ransac_umeyama(np.zeros((10, 2)), np.zeros((10, 2)), seed=0)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        ransac_umeyama(np.zeros((2, 10, 3)), np.zeros((2, 10, 3)), seed=0)
    b = a.copy()
    b[3, 1] = np.inf
    with pytest.raises(ValueError, match="NaN or inf"):
        ransac_umeyama(a, b, seed=0)


# ---- batched entry point --------------------------------------------------------------------


def test_batch_equals_per_instance_calls():
    rng = np.random.default_rng(0)
    insts = [make_instance(20 + i, n=n) for i, n in enumerate([1024, 50, 300, 2000, 700, 1024])]
    S = [x[0] for x in insts]
    D = [x[1] for x in insts]
    # Edge cases in the same batch: too few points, pure noise, coincident dst.
    S += [rng.normal(size=(2, 3)), rng.uniform(size=(400, 3)), rng.normal(size=(30, 3))]
    D += [rng.normal(size=(2, 3)), rng.uniform(size=(400, 3)), np.ones((30, 3))]
    seeds = list(range(100, 100 + len(S)))
    batch = ransac_umeyama_batch(S, D, seed=seeds, max_iterations=200)
    assert len(batch) == len(S)
    for src, dst, sd, b in zip(S, D, seeds, batch):
        a = ransac_umeyama(src, dst, seed=sd, max_iterations=200)
        assert a.success == b.success and a.n_iterations == b.n_iterations
        assert a.message == b.message and np.array_equal(a.inliers, b.inliers)
        assert abs(a.scale - b.scale) <= 1e-10 * a.scale
        assert np.allclose(a.rotation, b.rotation, atol=1e-10)
        assert np.allclose(a.translation, b.translation, atol=1e-10)
    assert [r.success for r in batch] == [True] * 6 + [False] * 3


def test_batch_with_an_int_seed_spans_several_groups_and_is_reproducible():
    insts = [make_instance(60 + i, n=1024) for i in range(40)]  # > one group of 32 x 1024
    S = [x[0] for x in insts]
    D = [x[1] for x in insts]
    a = ransac_umeyama_batch(S, D, seed=9)
    b = ransac_umeyama_batch(S, D, seed=9)
    children = np.random.SeedSequence(9).spawn(len(S))
    for i, (x, y) in enumerate(zip(a, b)):
        assert x.success and np.array_equal(x.rotation, y.rotation)
        assert rot_err_deg(x.rotation, insts[i][2][1]) < 0.5
    single = ransac_umeyama(S[35], D[35], seed=children[35])
    assert np.array_equal(single.inliers, a[35].inliers)
    assert np.allclose(single.rotation, a[35].rotation, atol=1e-10)


def test_batch_validation():
    src, dst, _, _ = make_instance(0, n=50)
    with pytest.raises(ValueError, match="src arrays"):
        ransac_umeyama_batch([src, src], [dst], seed=0)
    with pytest.raises(ValueError, match="2 seeds"):
        ransac_umeyama_batch([src, src, src], [dst, dst, dst], seed=[1, 2])
    with pytest.raises(ValueError, match=r"src\[1\]"):
        ransac_umeyama_batch([src, src[:, :2]], [dst, dst[:, :2]], seed=0)
    assert ransac_umeyama_batch([], [], seed=0) == []


def test_batch_accepts_a_generator_and_a_seed_sequence():
    insts = [make_instance(70 + i, n=300) for i in range(3)]
    S = [x[0] for x in insts]
    D = [x[1] for x in insts]
    a = ransac_umeyama_batch(S, D, seed=np.random.default_rng(4))
    b = ransac_umeyama_batch(S, D, seed=np.random.default_rng(4))
    c = ransac_umeyama_batch(S, D, seed=np.random.SeedSequence(4))
    d = ransac_umeyama_batch(S, D, seed=4)
    for x, y, z, w, inst in zip(a, b, c, d, insts):
        assert x.success and np.array_equal(x.rotation, y.rotation)
        assert np.array_equal(z.rotation, w.rotation)
        assert rot_err_deg(x.rotation, inst[2][1]) < 0.5
