"""Slow, readable references for the exact 3D box IoU (used by ``tests/test_iou.py``).

Three independent oracles, none sharing code or method with ``metrics/iou.py``:

* :func:`scipy_volume`: the straightforward per-pair scipy construction, the 12 half-spaces of
  the two boxes, an interior point from a linear program (Chebyshev centre), then
  ``HalfspaceIntersection`` and ``ConvexHull(...).volume``.
* :func:`exact_volume`: exact rational arithmetic (``fractions.Fraction``) on boxes with rational
  rotations (from rational quaternions): every triple of planes is solved exactly, the feasible
  vertices are kept, and the volume is summed face by face (exact 2D convex hulls). Exact even
  for touching, coplanar and near-degenerate configurations.
* :func:`monte_carlo_volume`: uniform samples in box 1, the fraction inside box 2.

Convention: a box is ``{R @ p + t : |p_i| <= size_i / 2}`` (``docs/conventions.md``).
"""
from __future__ import annotations

from fractions import Fraction
from itertools import combinations

import numpy as np


# ----------------------------------------------------------------------------------------------
# scipy half-space intersection
# ----------------------------------------------------------------------------------------------

def box_halfspaces(R, t, size):
    """The 6 half-spaces ``A x <= b`` of a box, in scipy's stacked ``[A, -b]`` form (6, 4)."""
    R = np.asarray(R, float)
    t = np.asarray(t, float)
    h = np.asarray(size, float) / 2
    normals = np.concatenate([R.T, -R.T])             # rows: +-r_i (r_i = column i of R)
    offsets = np.concatenate([R.T @ t + h, -(R.T @ t) + h])
    return np.hstack([normals, -offsets[:, None]])


def scipy_volume(R1, t1, size1, R2, t2, size2):
    """Intersection volume of one pair via ``scipy.spatial.HalfspaceIntersection``."""
    from scipy.optimize import linprog
    from scipy.spatial import ConvexHull, HalfspaceIntersection

    H = np.vstack([box_halfspaces(R1, t1, size1), box_halfspaces(R2, t2, size2)])
    # Chebyshev centre: maximise the radius r of a ball inside all half-spaces
    norm = np.linalg.norm(H[:, :3], axis=1)
    res = linprog(np.r_[0.0, 0.0, 0.0, -1.0], A_ub=np.hstack([H[:, :3], norm[:, None]]),
                  b_ub=-H[:, 3], bounds=[(None, None)] * 3 + [(0, None)], method="highs")
    if res.status != 0 or res.x[3] <= 1e-10 * np.max(np.abs(H[:, 3])):
        return 0.0
    pts = HalfspaceIntersection(H, res.x[:3]).intersections
    return float(ConvexHull(pts).volume)


def scipy_iou(R1, t1, size1, R2, t2, size2):
    v = scipy_volume(R1, t1, size1, R2, t2, size2)
    return v / (np.prod(size1) + np.prod(size2) - v)


# ----------------------------------------------------------------------------------------------
# exact rational arithmetic
# ----------------------------------------------------------------------------------------------

def rational_rotation(w, x, y, z):
    """The rotation of the (unnormalised) quaternion ``(w, x, y, z)``: an exactly orthonormal
    3x3 matrix of Fractions (list of rows)."""
    w, x, y, z = (Fraction(v) for v in (w, x, y, z))
    n = w * w + x * x + y * y + z * z
    return [
        [(w * w + x * x - y * y - z * z) / n, 2 * (x * y - w * z) / n, 2 * (x * z + w * y) / n],
        [2 * (x * y + w * z) / n, (w * w - x * x + y * y - z * z) / n, 2 * (y * z - w * x) / n],
        [2 * (x * z - w * y) / n, 2 * (y * z + w * x) / n, (w * w - x * x - y * y + z * z) / n],
    ]


def matmul_exact(A, B):
    return [[sum(A[i][k] * B[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def _exact_halfspaces(R, t, size):
    """Half-spaces ``(n, h)`` meaning ``n . x <= h`` (n unit, exact)."""
    out = []
    for i in range(3):
        r = [R[0][i], R[1][i], R[2][i]]
        rt = sum(r[k] * t[k] for k in range(3))
        half = Fraction(size[i]) / 2
        out.append((tuple(r), rt + half))
        out.append((tuple(-v for v in r), -rt + half))
    return out


def _solve3(rows, rhs):
    """Exact solution of a 3x3 system by Cramer's rule, or None if singular."""
    def det(m):
        return (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
                - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))
    d = det(rows)
    if d == 0:
        return None
    sol = []
    for c in range(3):
        m = [list(r) for r in rows]
        for i in range(3):
            m[i][c] = rhs[i]
        sol.append(det(m) / d)
    return tuple(sol)


def _hull_area_2d(points):
    """Exact area of the convex hull of 2D points (Andrew's monotone chain)."""
    pts = sorted(set(points))
    if len(pts) < 3:
        return Fraction(0)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    hull = lower[:-1] + upper[:-1]
    nxt = hull[1:] + hull[:1]
    area2 = sum(p[0] * q[1] - q[0] * p[1] for p, q in zip(hull, nxt))
    return abs(Fraction(area2)) / 2


def exact_volume(R1, t1, size1, R2, t2, size2) -> Fraction:
    """Exact intersection volume of two boxes given with rational entries.

    ``R`` as 3x3 nested lists of Fractions (e.g. from :func:`rational_rotation`), ``t`` and
    ``size`` as 3 rationals. Brute force: all 220 plane triples are solved exactly.
    """
    t1 = [Fraction(v) for v in t1]
    t2 = [Fraction(v) for v in t2]
    hs = _exact_halfspaces(R1, t1, size1) + _exact_halfspaces(R2, t2, size2)
    hs = list(dict.fromkeys(hs))  # identical planes (coincident, same side) count once
    verts = set()
    for a, b, c in combinations(range(len(hs)), 3):
        v = _solve3([hs[a][0], hs[b][0], hs[c][0]], [hs[a][1], hs[b][1], hs[c][1]])
        if v is None:
            continue
        if all(sum(n[k] * v[k] for k in range(3)) <= h for n, h in hs):
            verts.add(v)
    if len(verts) < 4:
        return Fraction(0)
    vol = Fraction(0)
    for n, h in hs:
        on = [v for v in verts if sum(n[k] * v[k] for k in range(3)) == h]
        if len(on) < 3:
            continue
        k = max(range(3), key=lambda i: abs(n[i]))   # drop the dominant coordinate
        keep = [i for i in range(3) if i != k]
        area2d = _hull_area_2d([(v[keep[0]], v[keep[1]]) for v in on])
        vol += h * area2d / abs(n[k])
    return vol / 3


def to_float_box(R, t, size):
    """Float64 arrays of a rational box."""
    return (np.array([[float(v) for v in row] for row in R]), np.array([float(v) for v in t]),
            np.array([float(v) for v in size]))


# ----------------------------------------------------------------------------------------------
# Monte Carlo
# ----------------------------------------------------------------------------------------------

def monte_carlo_volume(R1, t1, size1, R2, t2, size2, n, seed):
    """``(estimate, standard error)`` of the intersection volume from ``n`` uniform samples of
    box 1 tested against box 2."""
    rng = np.random.default_rng(seed)
    R1, t1, size1 = (np.asarray(x, float) for x in (R1, t1, size1))
    R2, t2, size2 = (np.asarray(x, float) for x in (R2, t2, size2))
    p = (rng.random((n, 3)) - 0.5) * size1                # box-1 frame
    x = p @ R1.T + t1                                     # world
    q = (x - t2) @ R2                                     # box-2 frame
    inside = np.all(np.abs(q) <= size2 / 2, axis=1)
    frac = inside.mean()
    v1 = float(np.prod(size1))
    return v1 * frac, v1 * np.sqrt(max(frac * (1 - frac), 1.0 / n) / n)
