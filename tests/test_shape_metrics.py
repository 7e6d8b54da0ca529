"""metrics.shape: Chamfer variants, accuracy / completeness / F-score, joint correctness and
surface sampling, against brute-force references, closed forms, properties and Monte Carlo."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import KDTree

from metrics import shape as S
from tests.strategies import rotations


# ---------------------------------------------------------------------------------------------
# slow readable references (independent of metrics.shape)


def ref_nearest(a, b):
    """Distance of each point of ``a`` to the nearest point of ``b``: full distance matrix."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    out = np.empty(len(a))
    for i, p in enumerate(a):
        out[i] = math.sqrt(min(float(np.sum((p - q) ** 2)) for q in b))
    return out


def ref_chamfer(P, G, squared=True, reduction="sum"):
    dp, dg = ref_nearest(P, G), ref_nearest(G, P)
    if squared:
        dp, dg = dp ** 2, dg ** 2
    s = dp.mean() + dg.mean()
    return s if reduction == "sum" else s / 2


def ref_fscore(P, G, tau):
    dp, dg = ref_nearest(P, G), ref_nearest(G, P)
    acc = sum(1 for d in dp if d < tau) / len(dp)
    comp = sum(1 for d in dg if d < tau) / len(dg)
    f = 0.0 if (acc < 1e-7 or comp < 1e-7) else 2 / (1 / acc + 1 / comp)
    return acc, comp, f


def kdtree_chamfer_fscore(P, G, taus):
    """The same quantities with scipy's KDTree class (not cKDTree), one query per direction."""
    dp = KDTree(G).query(P)[0]
    dg = KDTree(P).query(G)[0]
    cd = np.mean(dp ** 2) + np.mean(dg ** 2)
    fs = []
    for tau in taus:
        a, c = np.mean(dp < tau), np.mean(dg < tau)
        fs.append(0.0 if min(a, c) < 1e-7 else 2 * a * c / (a + c))
    return cd, np.array(fs)


def cloud(rng, n, scale=0.1):
    return rng.normal(size=(n, 3)) * scale


# ---------------------------------------------------------------------------------------------
# oracles


@pytest.mark.parametrize("seed", range(5))
def test_chamfer_and_fscore_equal_brute_force_and_kdtree(seed):
    rng = np.random.default_rng(seed)
    P = cloud(rng, int(rng.integers(1, 80)))
    G = cloud(rng, int(rng.integers(1, 80))) + rng.normal(size=3) * 0.02
    for sq in (True, False):
        for red in ("sum", "mean"):
            assert S.chamfer_distance(P, G, squared=sq, reduction=red) == pytest.approx(
                ref_chamfer(P, G, sq, red), rel=1e-12, abs=1e-12)
    taus = np.array([0.0, 0.005, 0.01, 0.03, 0.1, 1.0])
    acc, comp, f = S.fscore_from_distances(*S.nearest_distances(P, G), taus)
    for k, tau in enumerate(taus):
        ra, rc, rf = ref_fscore(P, G, tau)
        assert abs(acc[k] - ra) < 1e-12 and abs(comp[k] - rc) < 1e-12
        assert abs(f[k] - rf) < 1e-12
    cd, fs = kdtree_chamfer_fscore(P, G, taus)
    assert abs(S.chamfer_distance(P, G) - cd) < 1e-9
    assert np.max(np.abs(S.fscore(P, G, taus) - fs)) < 1e-9
    assert abs(S.chamfer_nocs_x1e3(P, G) - 1e3 * cd) < 1e-9
    assert abs(S.chamfer_l2_mean(P, G) - ref_chamfer(P, G, False, "mean")) < 1e-12


def test_batched_equals_loop():
    rng = np.random.default_rng(3)
    P = cloud(rng, 4 * 2 * 17).reshape(4, 2, 17, 3)
    G = cloud(rng, 2 * 23).reshape(2, 23, 3)  # broadcasts against P's (4, 2)
    cd = S.chamfer_distance(P, G)
    f = S.fscore(P, G, [0.01, 0.05])
    assert cd.shape == (4, 2) and f.shape == (4, 2, 2)
    for i in range(4):
        for j in range(2):
            assert cd[i, j] == S.chamfer_distance(P[i, j], G[j])
            assert np.array_equal(f[i, j], S.fscore(P[i, j], G[j], [0.01, 0.05]))
    dP, dG = S.nearest_distances(P, G)
    assert dP.shape == (4, 2, 17) and dG.shape == (4, 2, 23)


def test_scalar_threshold_shapes():
    rng = np.random.default_rng(0)
    P, G = cloud(rng, 10), cloud(rng, 12)
    assert np.ndim(S.fscore(P, G, 0.05)) == 0
    a, c = S.accuracy_completeness(P, G, 0.05)
    assert np.ndim(a) == 0 and np.ndim(c) == 0
    assert S.fscore(P, G, [0.05]).shape == (1,)


# ---------------------------------------------------------------------------------------------
# closed forms


@given(st.lists(st.floats(-1, 1), min_size=3, max_size=3),
       st.lists(st.floats(-1, 1), min_size=3, max_size=3))
def test_two_points(p, g):
    p, g = np.array([p]), np.array([g])
    d = float(np.linalg.norm(p - g))
    assert S.chamfer_distance(p, g) == pytest.approx(2 * d * d, rel=1e-12, abs=1e-15)
    assert S.chamfer_l2_mean(p, g) == pytest.approx(d, rel=1e-12, abs=1e-15)
    assert S.chamfer_distance(p, g, squared=False) == pytest.approx(2 * d, rel=1e-12, abs=1e-15)
    if d > 0:
        assert S.fscore(p, g, d) == 0.0  # strictly closer only
        assert S.fscore(p, g, d * (1 + 1e-9)) == 1.0


@given(st.one_of(st.just(0.0), st.floats(1e-6, 0.45)), rotations)
def test_shifted_grid(r, R):
    grid = np.stack(np.meshgrid(*[np.arange(4.0)] * 3, indexing="ij"), -1).reshape(-1, 3)
    v = R @ np.array([r, 0.0, 0.0])  # |v| < half the spacing: each point's neighbour is its copy
    G = grid + v
    assert S.chamfer_distance(grid, G) == pytest.approx(2 * r * r, rel=1e-9, abs=1e-12)
    assert S.chamfer_l2_mean(grid, G) == pytest.approx(r, rel=1e-9, abs=1e-12)
    f = S.fscore(grid, G, [r * 0.999, r * 1.001 + 1e-12])
    assert f[1] == 1.0
    if r > 0:
        assert f[0] == 0.0


def test_partial_set_closed_form():
    # G = P plus far extra points: accuracy 1, completeness = |P| / |G|
    rng = np.random.default_rng(1)
    P = cloud(rng, 30)
    G = np.concatenate([P, P[:10] + 100.0])
    a, c = S.accuracy_completeness(P, G, 0.5)
    assert a == 1.0 and c == pytest.approx(30 / 40)
    assert S.fscore(P, G, 0.5) == pytest.approx(2 * 1 * 0.75 / 1.75)


# ---------------------------------------------------------------------------------------------
# properties

sets = st.integers(0, 2 ** 32 - 1).map(np.random.default_rng)


@settings(max_examples=60, deadline=None)
@given(sets, st.integers(1, 40), st.integers(1, 40), rotations,
       st.lists(st.floats(-5, 5), min_size=3, max_size=3), st.floats(0.1, 10))
def test_properties(rng, n, m, R, t, s):
    P, G = cloud(rng, n), cloud(rng, m) + 0.03
    t = np.array(t)
    taus = np.array([0.0, 0.01, 0.02, 0.05, 0.1, 0.3])
    for sq in (True, False):
        for red in ("sum", "mean"):
            a = S.chamfer_distance(P, G, squared=sq, reduction=red)
            # symmetric
            assert a == pytest.approx(S.chamfer_distance(G, P, squared=sq, reduction=red),
                                      rel=1e-12)
            # rigid motions of both sets and permutations do not change it
            b = S.chamfer_distance(P @ R.T + t, G @ R.T + t, squared=sq, reduction=red)
            assert b == pytest.approx(a, rel=1e-9, abs=1e-12)
            c = S.chamfer_distance(P[rng.permutation(n)], G[rng.permutation(m)], squared=sq,
                                   reduction=red)
            assert c == pytest.approx(a, rel=1e-12)
            # scaling: s^2 (squared) or s
            d = S.chamfer_distance(s * P, s * G, squared=sq, reduction=red)
            assert d == pytest.approx(a * (s * s if sq else s), rel=1e-9)
            assert a >= 0
    acc, comp, f = S.fscore_from_distances(*S.nearest_distances(P, G), taus)
    acc2, comp2, f2 = S.fscore_from_distances(*S.nearest_distances(G, P), taus)
    assert np.array_equal(acc, comp2) and np.array_equal(comp, acc2) and np.array_equal(f, f2)
    for x in (acc, comp, f):
        assert np.all((x >= 0) & (x <= 1))
        assert np.all(np.diff(x) >= 0)  # non-decreasing in the threshold
    pos = (acc > 0) & (comp > 0)
    assert np.all(f[pos] <= np.maximum(acc, comp)[pos] + 1e-15)
    assert np.all(f[pos] >= np.minimum(acc, comp)[pos] - 1e-15)
    assert f[0] == 0.0  # nothing is strictly closer than 0
    # F-score at s * tau of scaled sets equals F-score at tau (away from ties at the boundary)
    fs = S.fscore(s * P, s * G, s * taus[1:])
    dP, dG = S.nearest_distances(P, G)
    d_all = np.concatenate([dP, dG])
    clear = np.array([np.min(np.abs(d_all - tau)) > 1e-9 * max(tau, 1) for tau in taus[1:]])
    assert np.array_equal(fs[clear], f[1:][clear])


@settings(max_examples=30, deadline=None)
@given(sets, st.integers(1, 50))
def test_identical_sets(rng, n):
    P = cloud(rng, n)
    assert S.chamfer_distance(P, P) == 0.0
    assert S.chamfer_distance(P, P, squared=False, reduction="mean") == 0.0
    assert np.array_equal(S.fscore(P, P, [1e-12, 0.01]), [1.0, 1.0])
    # duplicates do not change a zero distance
    assert S.chamfer_distance(P, np.concatenate([P, P[::-1]])) == 0.0


# ---------------------------------------------------------------------------------------------
# NOCS normalisation


def test_nocs_normalize():
    rng = np.random.default_rng(2)
    P = rng.uniform(-1, 1, size=(100, 3)) * [0.05, 0.1, 0.02]
    Q = S.nocs_normalize(P)
    assert np.linalg.norm(2 * np.abs(Q).max(axis=0)) == pytest.approx(1.0, rel=1e-14)
    ext = np.array([0.1, 0.2, 0.04])
    assert np.allclose(S.nocs_normalize(P, ext), P / np.linalg.norm(ext), rtol=1e-15)
    # batched, and the Table-8 CD of two normalised copies at different scales is 0
    B = S.nocs_normalize(np.stack([P, 3 * P]))
    assert S.chamfer_nocs_x1e3(B[0], B[1]) == pytest.approx(0.0, abs=1e-24)
    with pytest.raises(ValueError, match="diagonal"):
        S.nocs_normalize(np.zeros((3, 3)))


# ---------------------------------------------------------------------------------------------
# joint correctness


def test_pose_shape_correct():
    deg = np.array([5.0, 5.0 + 1e-9, 4.0, 4.0, np.nan, 4.0])
    cm = np.array([1.0, 1.0, 1.0 + 1e-9, 0.5, 0.5, 0.5])
    f = np.array([0.8, 0.9, 0.9, 0.8 - 1e-12, 0.9, np.nan])
    got = S.pose_shape_correct(deg, cm, f, 5, 1, 0.8)
    assert got.tolist() == [True, False, False, False, False, False]
    # thresholds broadcast (a grid of thresholds against the pairs)
    grid = S.pose_shape_correct(deg[None], cm[None], f[None], np.array([[5.0], [10.0]]), 2, 0.6)
    assert grid.shape == (2, 6)
    assert grid[1].tolist() == [True, True, True, True, False, False]
    assert S.pose_shape_correct(90.0, 0.0, 1.0, None, 1, None)


# ---------------------------------------------------------------------------------------------
# surface sampling


def _bary(p, tri):
    a, b, c = tri
    T = np.stack([b - a, c - a], axis=1)
    uv = np.linalg.lstsq(T, p - a, rcond=None)[0]
    return uv, np.linalg.norm(T @ uv - (p - a))


def test_sampling_on_surface_and_seeded():
    rng = np.random.default_rng(0)
    tri = rng.normal(size=(7, 3, 3))
    pts, face = S.sample_surface(tri, 500, seed=11, return_index=True)
    assert pts.shape == (500, 3) and face.dtype == np.int64
    for p, k in zip(pts[:100], face[:100]):
        uv, res = _bary(p, tri[k])
        assert res < 1e-9 and uv.min() >= -1e-9 and uv.sum() <= 1 + 1e-9
    assert np.array_equal(S.sample_surface(tri, 500, seed=11), pts)
    assert not np.array_equal(S.sample_surface(tri, 500, seed=12), pts)
    g = np.random.default_rng(5)
    assert np.array_equal(S.sample_surface(tri, 10, seed=np.random.default_rng(5)),
                          S.sample_surface(tri, 10, seed=g))


def test_sampling_area_weighted_monte_carlo():
    # three triangles of areas 1, 3, 0 (degenerate): frequencies 1/4, 3/4, never
    t1 = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0]], dtype=float)           # area 1
    t2 = np.array([[5, 0, 0], [5, 3, 0], [5, 0, 2]], dtype=float)           # area 3
    t0 = np.array([[9, 9, 9], [9, 9, 9], [10, 10, 10]], dtype=float)        # area 0
    tri = np.stack([t1, t0, t2])
    n = 40000
    _, face = S.sample_surface(tri, n, seed=0, return_index=True)
    assert not np.any(face == 1)
    frac = np.mean(face == 0)
    sigma = math.sqrt(0.25 * 0.75 / n)
    assert abs(frac - 0.25) < 5 * sigma


def test_sampling_uniform_inside_a_triangle():
    # the 4 midpoint sub-triangles have equal areas: chi-square with 3 dof, and the mean is the
    # centroid
    a, b, c = np.array([0.0, 0, 0]), np.array([2.0, 0, 0]), np.array([0.3, 1.7, 0])
    n = 40000
    pts = S.sample_surface(np.stack([a, b, c])[None], n, seed=3)
    T = np.stack([b - a, c - a], axis=1)[:2]
    uv = np.linalg.solve(T, (pts - a)[:, :2].T).T
    u, v = uv[:, 0], uv[:, 1]
    region = np.where(u >= 0.5, 0, np.where(v >= 0.5, 1, np.where(u + v <= 0.5, 2, 3)))
    counts = np.bincount(region, minlength=4)
    chi2 = float(np.sum((counts - n / 4) ** 2 / (n / 4)))
    assert chi2 < 16.27  # p = 0.001 for 3 degrees of freedom
    centroid = (a + b + c) / 3
    assert np.all(np.abs(pts.mean(axis=0) - centroid) < 5 * pts.std(axis=0) / math.sqrt(n) + 1e-12)


def test_sampling_errors():
    with pytest.raises(ValueError, match="zero surface area"):
        S.sample_surface(np.zeros((2, 3, 3)), 5, seed=0)
    with pytest.raises(ValueError, match="empty"):
        S.sample_surface(np.zeros((0, 3, 3)), 5, seed=0)
    with pytest.raises(ValueError, match="shape"):
        S.sample_surface(np.zeros((2, 3)), 5, seed=0)
    bad = np.ones((1, 3, 3))
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        S.sample_surface(bad, 5, seed=0)


def test_input_errors():
    with pytest.raises(ValueError, match="empty"):
        S.chamfer_distance(np.zeros((0, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"\(\.\.\., N, 3\)"):
        S.chamfer_distance(np.zeros((3, 2)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="NaN"):
        S.fscore(np.full((2, 3), np.inf), np.zeros((2, 3)), 0.1)
    with pytest.raises(ValueError, match="broadcast"):
        S.chamfer_distance(np.zeros((2, 4, 3)), np.zeros((3, 4, 3)))
    with pytest.raises(ValueError, match="thresholds"):
        S.fscore(np.zeros((2, 3)), np.zeros((2, 3)), -1)
    with pytest.raises(ValueError, match="reduction"):
        S.chamfer_distance(np.zeros((2, 3)), np.zeros((2, 3)), reduction="max")
