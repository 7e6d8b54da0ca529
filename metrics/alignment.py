"""Least-squares similarity alignment (Umeyama) and seeded RANSAC around it.

Convention: column vectors, ``dst ~ s * R @ src + t``; point sets are arrays whose last two
dimensions are ``(N, 3)`` (one point per row), so in array form ``dst ~ s * src @ R.T + t``.
``R`` is a proper rotation (``det R = +1``), ``s > 0`` a uniform scale, ``t`` a translation in
``dst`` units. In NOCS-to-depth alignment ``src`` holds NOCS coordinates (unit-diagonal object
frame) and ``dst`` the back-projected camera-frame points in metres; then ``R, t`` is the
object-to-camera pose and ``s`` the object's metric diagonal.

The legacy NOCS aligner (``aligning.py`` of NOCS_CVPR2019) returns ``R_nocs = R.T`` instead,
the matrix for row vectors (``dst = s * src @ R_nocs + t``), and its callers transpose it back;
:func:`umeyama` returns the column-vector rotation directly.

No file I/O, no torch, float64 throughout.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike

from metrics._checks import as_float_array

#: A cross-covariance whose second singular value is below this fraction of
#: ``rms_spread(src) * rms_spread(dst)`` has rank < 2: the rotation is not determined.
_RANK_TOL = 1e-10
#: Minimal samples whose triangle (in extent-normalised coordinates) has twice-area below this,
#: or whose angle at the first vertex has a sine below ``_SIN_TOL``, are skipped as degenerate.
_AREA_TOL = 1e-10
_SIN_TOL = 1e-6
#: Hypotheses whose normalised scale falls outside this range are skipped as absurd.
_SCALE_RANGE = (1e-8, 1e8)
#: Work-array budget: instances x padded points scored at once (bounds memory to a few MB).
_POINT_BUDGET = 1 << 15
#: Feature value given to padding rows so that no hypothesis counts them as inliers.
_PAD = 1e30


# --------------------------------------------------------------------------------------------
# Umeyama
# --------------------------------------------------------------------------------------------

def _det3(M):
    """Determinants of ``(..., 3, 3)`` matrices (closed form; cheaper than LAPACK for small M)."""
    return (M[..., 0, 0] * (M[..., 1, 1] * M[..., 2, 2] - M[..., 1, 2] * M[..., 2, 1])
            - M[..., 0, 1] * (M[..., 1, 0] * M[..., 2, 2] - M[..., 1, 2] * M[..., 2, 0])
            + M[..., 0, 2] * (M[..., 1, 0] * M[..., 2, 1] - M[..., 1, 1] * M[..., 2, 0]))


def _solve_from_moments(mx, my, Sigma, var_x, var_y, enough, with_scale, fixed_scale=None):
    """Umeyama's closed form from centred second moments (all batched over ``...``).

    Args:
        mx, my: ``(..., 3)`` means of src and dst.
        Sigma: ``(..., 3, 3)`` cross-covariance ``E[(y - my)(x - mx)^T]``.
        var_x, var_y: ``(...)`` total variances ``E|x - mx|^2``, ``E|y - my|^2``.
        enough: ``(...)`` bool, at least 3 points.
        with_scale: estimate the scale; otherwise use ``fixed_scale`` (default 1).

    Returns:
        ``s, R, t, ok`` (``ok`` False where the rotation is not determined: rank(Sigma) < 2).
    """
    U, D, Vh = np.linalg.svd(Sigma)
    d = np.where(_det3(U) * _det3(Vh) < 0.0, -1.0, 1.0)  # U, Vh orthogonal: det = +-1
    U[..., :, 2] *= d[..., None]  # U @ diag(1, 1, d): the reflection-safe correction
    R = np.matmul(U, Vh)
    with np.errstate(invalid="ignore"):
        ok = enough & (var_x > 0) & (D[..., 1] > _RANK_TOL * np.sqrt(var_x * var_y))
    if with_scale:
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (D[..., 0] + D[..., 1] + d * D[..., 2]) / var_x
        s = np.where(ok, s, 1.0)
    else:
        s = np.ones(np.shape(var_x)) if fixed_scale is None else np.broadcast_to(
            np.asarray(fixed_scale, dtype=np.float64), np.shape(var_x)).copy()
    t = my - s[..., None] * np.einsum("...ij,...j->...i", R, mx)
    return s, R, t, ok


def _umeyama_core(X, Y, with_scale=True):
    """Unchecked Umeyama on ``X, Y (..., N, 3)`` (explicitly centred, for accuracy).

    Returns ``s (...)``, ``R (..., 3, 3)``, ``t (..., 3)``, ``ok (...)`` bool.
    """
    n = X.shape[-2]
    mx = X.mean(axis=-2)
    my = Y.mean(axis=-2)
    Xc = X - mx[..., None, :]
    Yc = Y - my[..., None, :]
    Sigma = np.matmul(np.swapaxes(Yc, -1, -2), Xc) / n
    var_x = np.sum(Xc * Xc, axis=(-2, -1)) / n
    var_y = np.sum(Yc * Yc, axis=(-2, -1)) / n
    return _solve_from_moments(mx, my, Sigma, var_x, var_y, np.full(np.shape(var_x), n >= 3),
                               with_scale)


def _degeneracy_reason(X: np.ndarray, Y: np.ndarray) -> str:
    """Human-readable cause for a rank-deficient cross-covariance of ``X, Y (N, 3)``."""
    for name, P in (("src", X), ("dst", Y)):
        Pc = P - P.mean(axis=0)
        sv = np.linalg.svd(Pc, compute_uv=False)
        if sv[0] <= 1e-12 * max(1.0, float(np.abs(P).max())):
            return f"{name} points coincide"
        if sv[1] <= 1e-7 * sv[0]:
            return f"{name} points are collinear"
    return "the cross-covariance of src and dst has rank < 2 (no rotation information)"


def umeyama(src: ArrayLike, dst: ArrayLike,
            with_scale: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares similarity transform ``dst ~ s R src + t`` (Umeyama 1991).

    Minimises ``sum_i ||dst_i - (s R src_i + t)||^2`` over ``s > 0``, proper rotations ``R``
    and ``t``. Reflection-safe: when the best orthogonal matrix would be a reflection
    (``det(U V^T) = -1``), the last singular direction is flipped, giving the best proper
    rotation (as in Umeyama's paper). Planar point sets (rank-2 cross-covariance) are fine.

    Args:
        src: ``(..., N, 3)`` source points, one per row.
        dst: ``(..., N, 3)`` corresponding destination points; leading dimensions broadcast
            with ``src``; ``N`` must match.
        with_scale: estimate ``s``; if False, ``s = 1`` (rigid least squares).

    Returns:
        ``(s, R, t)``: ``s (...)`` float64, ``R (..., 3, 3)``, ``t (..., 3)``, with
        ``dst ~ s * R @ src + t`` for column vectors (``s * src @ R.T + t`` row-wise).

    Raises:
        ValueError: mismatched or wrong shapes, ``N < 3``, NaN/inf, or degenerate input
            (coincident or collinear ``src`` or ``dst``: the rotation is not determined).

    Convention: column vectors (see module docstring). The legacy NOCS
    ``estimateSimilarityUmeyama`` returns ``R.T`` instead.

    Example:
        >>> import numpy as np
        >>> from metrics import umeyama
        >>> rng = np.random.default_rng(0)
        >>> src = rng.normal(size=(50, 3))
        >>> c, s = np.cos(0.3), np.sin(0.3)
        >>> R_true = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        >>> dst = 2.0 * src @ R_true.T + np.array([0.1, 0.2, 1.0])  # dst = 2 R src + t, row-wise
        >>> scale, R, t = umeyama(src, dst)
        >>> round(float(scale), 9), bool(np.allclose(R, R_true)), t.round(9)
        (2.0, True, array([0.1, 0.2, 1. ]))
    """
    src = as_float_array(src, "src", (3,))
    dst = as_float_array(dst, "dst", (3,))
    if src.ndim < 2 or dst.ndim < 2:
        raise ValueError(
            f"umeyama: src and dst must have shape (..., N, 3), got {src.shape} and {dst.shape}")
    if src.shape[-2] != dst.shape[-2]:
        raise ValueError(
            f"umeyama: src has {src.shape[-2]} points but dst has {dst.shape[-2]} "
            f"(shapes {src.shape} and {dst.shape})")
    n = src.shape[-2]
    if n < 3:
        raise ValueError(f"umeyama: need at least 3 correspondences, got {n}")
    try:
        lead = np.broadcast_shapes(src.shape[:-2], dst.shape[:-2])
    except ValueError:
        raise ValueError(
            f"umeyama: leading dimensions of src {src.shape} and dst {dst.shape} do not broadcast"
        ) from None
    src = np.broadcast_to(src, lead + (n, 3))
    dst = np.broadcast_to(dst, lead + (n, 3))
    s, R, t, ok = _umeyama_core(src, dst, with_scale)
    if not np.all(ok):
        idx = tuple(int(i) for i in np.argwhere(~np.asarray(ok))[0]) if np.ndim(ok) else ()
        where = f" (instance {idx})" if idx else ""
        reason = _degeneracy_reason(src[idx], dst[idx])
        raise ValueError(f"umeyama: degenerate input{where}: {reason}; the rotation is not "
                         f"determined")
    return s, R, t


# --------------------------------------------------------------------------------------------
# Minimal (3-point) solver, vectorised over hypotheses
# --------------------------------------------------------------------------------------------

def _cross(a, b):
    """Row-wise cross product of ``(..., 3)`` arrays (cheaper than ``np.cross`` on small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _plane_frame(P):
    """Orthonormal frames ``(M, 3, 3)`` (columns e1, e2, n) of triangles ``P (M, 3, 3)``.

    Returns the frames, twice the triangle areas and the sines of the angle at vertex 0.
    """
    u = P[:, 1] - P[:, 0]
    v = P[:, 2] - P[:, 0]
    n = _cross(u, v)
    area2 = np.sqrt(np.einsum("mi,mi->m", n, n))
    lu = np.sqrt(np.einsum("mi,mi->m", u, u))
    lv = np.sqrt(np.einsum("mi,mi->m", v, v))
    with np.errstate(divide="ignore", invalid="ignore"):
        sin = area2 / (lu * lv)
        e1 = u / lu[:, None]
        e3 = n / area2[:, None]
    e2 = _cross(e3, e1)
    return np.stack([e1, e2, e3], axis=-1), area2, sin


def _minimal_similarity(X, Y, with_scale, fixed_scale):
    """Exact least-squares similarity for triplets ``X, Y (M, 3, 3)`` (3 points each).

    Three points are coplanar, so the optimal proper rotation maps the source plane onto the
    destination plane: either normal onto normal followed by an in-plane 2D Procrustes angle,
    or normal onto minus normal (a half-turn about an in-plane axis) followed by the same; the
    better of the two families is the Umeyama solution (det-corrected), computed in closed form
    with array operations only (no per-matrix LAPACK calls).

    Returns ``s (M,)``, ``R (M, 3, 3)``, ``t (M, 3)``, ``ok (M,)`` (False for degenerate or
    absurd samples).
    """
    mx = X.mean(axis=1)
    my = Y.mean(axis=1)
    Xc = X - mx[:, None, :]
    Yc = Y - my[:, None, :]
    Fs, area_s, sin_s = _plane_frame(X)
    Fd, area_d, sin_d = _plane_frame(Y)
    ok = (area_s > _AREA_TOL) & (sin_s > _SIN_TOL) & (area_d > _AREA_TOL) & (sin_d > _SIN_TOL)
    Fs = np.where(ok[:, None, None], Fs, np.eye(3))
    Fd = np.where(ok[:, None, None], Fd, np.eye(3))
    p = np.matmul(Xc, Fs)  # in-plane coordinates, (M, 3 points, 3); last coordinate ~ 0
    q = np.matmul(Yc, Fd)
    pq00 = np.sum(p[..., 0] * q[..., 0], axis=1)
    pq11 = np.sum(p[..., 1] * q[..., 1], axis=1)
    pq01 = np.sum(p[..., 0] * q[..., 1], axis=1)
    pq10 = np.sum(p[..., 1] * q[..., 0], axis=1)
    c1, s1 = pq00 + pq11, pq01 - pq10  # direct family
    c2, s2 = pq00 - pq11, pq01 + pq10  # flipped family (p_y -> -p_y, normal -> -normal)
    d1 = np.hypot(c1, s1)
    d2 = np.hypot(c2, s2)
    flip = d2 > d1
    phi = np.where(flip, np.arctan2(s2, c2), np.arctan2(s1, c1))
    cphi, sphi = np.cos(phi), np.sin(phi)
    g = np.where(flip, -1.0, 1.0)
    # Rz(phi) @ diag(1, g, g)
    Rz = np.zeros((X.shape[0], 3, 3))
    Rz[:, 0, 0] = cphi
    Rz[:, 0, 1] = -sphi * g
    Rz[:, 1, 0] = sphi
    Rz[:, 1, 1] = cphi * g
    Rz[:, 2, 2] = g
    R = np.matmul(np.matmul(Fd, Rz), np.swapaxes(Fs, -1, -2))
    if with_scale:
        var = np.sum(Xc * Xc, axis=(1, 2))
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.maximum(d1, d2) / var
        ok &= np.isfinite(s) & (s > _SCALE_RANGE[0]) & (s < _SCALE_RANGE[1])
        s = np.where(ok, s, 1.0)
    else:
        s = np.asarray(fixed_scale, dtype=np.float64) * np.ones(X.shape[0])
    t = my - s[:, None] * np.einsum("mij,mj->mi", R, mx)
    return s, R, t, ok


# --------------------------------------------------------------------------------------------
# RANSAC
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class RansacResult:
    """Outcome of :func:`ransac_umeyama` for one instance.

    Attributes:
        scale: ``s`` (float, > 0; 1.0 on failure).
        rotation: ``(3, 3)`` proper rotation ``R`` (identity on failure).
        translation: ``(3,)`` ``t`` in dst units (zeros on failure).
        inliers: ``(N,)`` bool, the correspondences within the inlier threshold of the returned
            transform (all False on failure).
        success: whether a consensus was found (see :func:`ransac_umeyama`).
        n_iterations: number of minimal-sample hypotheses drawn.
        rmse: root-mean-square dst-side residual ``||dst - (s R src + t)||`` over the inliers,
            in dst units (``inf`` on failure).
        message: short human-readable summary or failure reason.

    Convention: ``dst ~ scale * rotation @ src + translation`` (column vectors). The arrays are
    read-only.
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    inliers: np.ndarray
    success: bool
    n_iterations: int
    rmse: float
    message: str

    @property
    def n_inliers(self) -> int:
        """Number of inliers."""
        return int(np.count_nonzero(self.inliers))

    @property
    def matrix(self) -> np.ndarray:
        """``(4, 4)`` homogeneous matrix ``[[s R, t], [0, 1]]`` (the legacy ``RT`` form)."""
        M = np.eye(4)
        M[:3, :3] = self.scale * self.rotation
        M[:3, 3] = self.translation
        return M


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


def _failure(n: int, n_iterations: int, message: str) -> RansacResult:
    return RansacResult(
        scale=1.0, rotation=_frozen(np.eye(3)), translation=_frozen(np.zeros(3)),
        inliers=_frozen(np.zeros(n, dtype=bool)), success=False,
        n_iterations=int(n_iterations), rmse=math.inf, message=message,
    )


@dataclass(frozen=True)
class _Params:
    inlier_threshold: float
    max_iterations: int
    confidence: float
    batch_size: int
    refine_iterations: int
    min_inlier_ratio: float
    min_inliers: int
    with_scale: bool
    extent: float | None


def _check_params(inlier_threshold, max_iterations, confidence, batch_size, refine_iterations,
                  min_inlier_ratio, min_inliers, with_scale, extent) -> _Params:
    def finite_pos(x, name):
        try:
            v = float(x)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: expected a number, got {x!r}") from None
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name}: must be finite and > 0, got {x!r}")
        return v

    def integer(x, name, lo):
        if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or int(x) < lo:
            raise ValueError(f"{name}: must be an integer >= {lo}, got {x!r}")
        return int(x)

    def number(x, name):
        try:
            return float(x)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: expected a number, got {x!r}") from None

    k = finite_pos(inlier_threshold, "inlier_threshold")
    conf = number(confidence, "confidence")
    if not (0.0 < conf < 1.0):
        raise ValueError(f"confidence: must be in (0, 1), got {confidence!r}")
    ratio = number(min_inlier_ratio, "min_inlier_ratio")
    if not (0.0 <= ratio <= 1.0):
        raise ValueError(f"min_inlier_ratio: must be in [0, 1], got {min_inlier_ratio!r}")
    ext = None if extent is None else finite_pos(extent, "extent")
    return _Params(
        inlier_threshold=k,
        max_iterations=integer(max_iterations, "max_iterations", 1),
        confidence=conf,
        batch_size=integer(batch_size, "batch_size", 1),
        refine_iterations=integer(refine_iterations, "refine_iterations", 0),
        min_inlier_ratio=ratio,
        min_inliers=integer(min_inliers, "min_inliers", 3),
        with_scale=bool(with_scale),
        extent=ext,
    )


def _check_pair(src, dst, where: str):
    src = as_float_array(src, f"src{where}", (3,))
    dst = as_float_array(dst, f"dst{where}", (3,))
    if src.ndim != 2 or dst.ndim != 2:
        raise ValueError(f"src{where}, dst{where}: expected shape (N, 3) each, got "
                         f"{src.shape} and {dst.shape}")
    if src.shape[0] != dst.shape[0]:
        raise ValueError(f"src{where} has {src.shape[0]} points but dst{where} has "
                         f"{dst.shape[0]}")
    return src, dst


def _distinct_triplets(raw: np.ndarray) -> np.ndarray:
    """Map raw draws ``raw[..., :] in [0, n) x [0, n-1) x [0, n-2)`` to distinct index triplets.

    Uniform over ordered triplets of distinct indices: the second draw skips the first index,
    the third skips both.
    """
    i, j, k = raw[..., 0], raw[..., 1], raw[..., 2]
    j = j + (j >= i)
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    k = k + (k >= lo)
    k = k + (k >= hi)
    return np.stack([i, j, k], axis=-1)


def _coefficients(s, R, t, per_source_unit: bool):
    """``(..., 18)`` coefficients ``c`` with ``F @ c = ||s R x + t - y||^2`` (divided by ``s^2``
    when ``per_source_unit``) for the point features ``F`` of :func:`_features`."""
    s = s[..., None]
    c = np.concatenate([
        s * s,
        np.ones_like(s),
        np.sum(t * t, axis=-1, keepdims=True),
        -2.0 * t,
        2.0 * s * np.einsum("...ji,...j->...i", R, t),
        -2.0 * s * R.reshape(R.shape[:-2] + (9,)),
    ], axis=-1)
    if per_source_unit:
        c = c / (s * s)
    return c


def _features(Xt, Yt, valid):
    """``(B, 18, N)`` per-point features ``[|x|^2, |y|^2, 1, y, x, vec(y x^T)]`` (rows).

    ``Xt, Yt`` are ``(B, 3, N)`` (coordinates first). Padding points (``~valid``) get
    ``|y|^2 = _PAD`` and zeros elsewhere, so their residual is ``_PAD`` (scaled) for every
    hypothesis: never an inlier, a constant in every cost.
    """
    B, _, N = Xt.shape
    F = np.empty((B, 18, N))
    F[:, 0] = np.einsum("bin,bin->bn", Xt, Xt)
    F[:, 1] = np.einsum("bin,bin->bn", Yt, Yt)
    F[:, 2] = 1.0
    F[:, 3:6] = Yt
    F[:, 6:9] = Xt
    F[:, 9:18] = (Yt[:, :, None, :] * Xt[:, None, :, :]).reshape(B, 9, N)
    if not valid.all():
        F *= valid[:, None, :]
        F[:, 1][~valid] = _PAD
    return F


def _score(F, C, thr2, block):
    """MSAC costs and inlier counts of hypotheses ``C (b, h, 18)`` on features ``F (b, 18, N)``.

    ``thr2`` is the squared threshold, scalar or ``(b, h)``. Returns ``cost (b, h)`` (sum of
    ``min(r^2, thr2)``) and ``count (b, h)`` (number of ``r^2 < thr2``); points are processed in
    blocks of ``block`` to bound memory.
    """
    b, _, n = F.shape
    h = C.shape[1]
    thr2 = np.broadcast_to(np.asarray(thr2, dtype=np.float64), (b, h))[:, :, None]
    if block >= n:
        Q = np.matmul(C, F)  # (b, h, N) squared residuals
        count = np.count_nonzero(Q < thr2, axis=-1)
        np.minimum(Q, thr2, out=Q)
        return Q.sum(axis=-1), count
    cost = np.zeros((b, h))
    count = np.zeros((b, h), dtype=np.int64)
    for start in range(0, n, block):
        Q = np.matmul(C, F[:, :, start:start + block])
        count += np.count_nonzero(Q < thr2, axis=-1)
        np.minimum(Q, thr2, out=Q)
        cost += Q.sum(axis=-1)
    return cost, count


def _required_iterations(w: np.ndarray, confidence: float) -> np.ndarray:
    """Hypotheses needed to draw one all-inlier triplet with ``confidence`` at inlier ratio w."""
    p = np.clip(w, 0.0, 1.0) ** 3
    with np.errstate(divide="ignore", invalid="ignore"):
        need = np.log1p(-confidence) / np.log1p(-p)
    need = np.where(p <= 0.0, np.inf, need)
    return np.where(p >= 1.0, 1.0, need)


def _moments_solve(F, w, with_scale, fixed_scale):
    """Weighted Umeyama for masks ``w (A, N)`` from the features ``F (A, 18, N)``.

    One product ``F @ w`` gives every weighted sum Umeyama needs (count, sums of x, y,
    ``|x|^2``, ``|y|^2`` and ``y x^T``); the data are centred and extent-normalised, so forming
    centred moments from raw ones loses no significant accuracy.
    """
    m = np.matmul(F, w[:, :, None])[..., 0]  # (A, 18); padding has weight 0
    W = m[:, 2]
    Wd = np.where(W > 0, W, 1.0)
    mx = m[:, 6:9] / Wd[:, None]
    my = m[:, 3:6] / Wd[:, None]
    Sigma = m[:, 9:18].reshape(-1, 3, 3) / Wd[:, None, None] - my[:, :, None] * mx[:, None, :]
    var_x = m[:, 0] / Wd - np.sum(mx * mx, axis=1)
    var_y = m[:, 1] / Wd - np.sum(my * my, axis=1)
    return _solve_from_moments(mx, my, Sigma, var_x, var_y, W >= 3, with_scale, fixed_scale)


def _ransac_group(srcs, dsts, rngs, P: _Params) -> list:
    """RANSAC for a group of validated instances, in lockstep rounds (see ransac_umeyama).

    Instances are padded to the group's largest size; every array carries a leading instance
    axis ``A``; per-instance Python work is limited to copying the input, drawing random
    numbers (one call per instance and round, so each instance's stream is its own) and
    building the result objects.
    """
    B = len(srcs)
    ns = np.array([len(x) for x in srcs], dtype=np.int64)
    need_pts = max(3, P.min_inliers)
    results: list = [None] * B
    for b in np.flatnonzero(ns < need_pts):
        results[b] = _failure(int(ns[b]), 0, f"too few correspondences: {ns[b]} "
                              f"(need at least {need_pts})")
    todo = np.flatnonzero(ns >= need_pts)
    if len(todo) == 0:
        return results

    A = len(todo)
    n_a = ns[todo]
    nmax = int(n_a.max())
    # Coordinates-first layout (A, 3, N): reductions over points run along contiguous memory.
    Xp = np.zeros((A, 3, nmax))
    Yp = np.zeros((A, 3, nmax))
    for a, b in enumerate(todo):
        Xp[a, :, :n_a[a]] = srcs[b].T
        Yp[a, :, :n_a[a]] = dsts[b].T
    valid = np.arange(nmax)[None, :] < n_a[:, None]
    v3 = valid[:, None, :]
    cs = Xp.sum(axis=2) / n_a[:, None]
    cd = Yp.sum(axis=2) / n_a[:, None]

    def bbox_diag(Pp):
        hi = np.where(v3, Pp, -np.inf).max(axis=2)
        lo = np.where(v3, Pp, np.inf).min(axis=2)
        return np.sqrt(np.sum((hi - lo) ** 2, axis=1))

    Ls = np.full(A, P.extent) if P.extent is not None else bbox_diag(Xp)
    Ld = bbox_diag(Yp)
    bad = ~(Ls > 0) | ~(Ld > 0)
    if bad.any():
        for a in np.flatnonzero(bad):
            which = "src" if not Ls[a] > 0 else "dst"
            results[todo[a]] = _failure(int(n_a[a]), 0,
                                        f"degenerate input: all {which} points coincide")
        keep = ~bad
        todo, n_a, Xp, Yp, valid = todo[keep], n_a[keep], Xp[keep], Yp[keep], valid[keep]
        cs, cd, Ls, Ld = cs[keep], cd[keep], Ls[keep], Ld[keep]
        A = len(todo)
        if A == 0:
            return results
        v3 = valid[:, None, :]
    # Centred, extent-normalised coordinates: dst' = s' R src' + t' with s' = s Ls / Ld; the
    # inlier test "residual / s < k * Ls" becomes r'^2 < k^2 s'^2.
    Xn = (Xp - cs[:, :, None]) / Ls[:, None, None] * v3
    Yn = (Yp - cd[:, :, None]) / Ld[:, None, None] * v3
    F = _features(Xn, Yn, valid)
    fixed = Ls / Ld  # s' when with_scale is False
    k2 = P.inlier_threshold ** 2
    block = max(1, _POINT_BUDGET // A)
    highs = np.stack([n_a, n_a - 1, n_a - 2], axis=1)
    group_rngs = [rngs[b] for b in todo]

    best_cost = np.full(A, np.inf)
    best_count = np.zeros(A, dtype=np.int64)
    best_s = np.ones(A)
    best_R = np.tile(np.eye(3), (A, 1, 1))
    best_t = np.zeros((A, 3))
    active = np.ones(A, dtype=bool)
    drawn = np.zeros(A, dtype=np.int64)
    n_drawn = 0  # common to every still-active instance: they advance in lockstep
    while active.any():
        act = np.flatnonzero(active)
        na = len(act)
        h = min(P.batch_size, P.max_iterations - n_drawn)
        raw = np.stack([group_rngs[a].integers(0, highs[a], size=(h, 3)) for a in act])
        idx = _distinct_triplets(raw)  # (na, h, 3)
        rows = act[:, None, None]
        X3 = Xn[rows, :, idx].reshape(-1, 3, 3)  # (na * h, 3 points, xyz)
        Y3 = Yn[rows, :, idx].reshape(-1, 3, 3)
        s, R, t, ok = _minimal_similarity(X3, Y3, P.with_scale, np.repeat(fixed[act], h))
        C = _coefficients(s, R, t, per_source_unit=True).reshape(na, h, 18)
        cost, count = _score(F if na == A else F[act], C, k2, block)
        ok = ok.reshape(na, h)
        cost[~ok] = np.inf
        count[~ok] = 0
        j = np.argmin(cost, axis=1)
        r = np.arange(na)
        cj = cost[r, j]
        better = cj < best_cost[act]
        upd = act[better]
        jj = r[better] * h + j[better]
        best_cost[upd] = cj[better]
        best_count[upd] = count[r, j][better]
        best_s[upd], best_R[upd], best_t[upd] = s[jj], R[jj], t[jj]
        n_drawn += h
        drawn[act] = n_drawn
        need = _required_iterations(best_count[act] / n_a[act], P.confidence)
        done = (n_drawn >= need) | (n_drawn >= P.max_iterations)
        active[act[done]] = False

    # Local optimisation: refit on the inliers until the inlier set is a fixed point (the
    # model is then the least-squares fit of exactly the inliers it reports). At a fixed
    # threshold a refit cannot increase the truncated quadratic cost sum_i min(r_i^2, T^2)
    # (majorise-minimise); the check below only guards against rounding and degeneracy.
    have = np.isfinite(best_cost)
    cur_s, cur_R, cur_t = best_s, best_R, best_t
    refining = have.copy()
    Q = np.matmul(_coefficients(cur_s, cur_R, cur_t, per_source_unit=False)[:, None, :], F)[:, 0]
    for _ in range(P.refine_iterations):
        if not refining.any():
            break
        thr2 = (k2 * cur_s ** 2)[:, None]  # the current model's dst-side threshold
        mask = (Q < thr2) & valid
        cost_cur = np.minimum(Q, thr2).sum(axis=1)
        s2, R2, t2, ok2 = _moments_solve(F, mask.astype(np.float64), P.with_scale, fixed)
        if P.with_scale:
            ok2 &= (s2 > _SCALE_RANGE[0]) & (s2 < _SCALE_RANGE[1])
        Q2 = np.matmul(_coefficients(s2, R2, t2, per_source_unit=False)[:, None, :], F)[:, 0]
        cost_new = np.minimum(Q2, thr2).sum(axis=1)
        accept = refining & ok2 & (cost_new <= cost_cur * (1 + 1e-12))
        mask2 = (Q2 < (k2 * s2 ** 2)[:, None]) & valid  # the new model's own inliers
        cur_s = np.where(accept, s2, cur_s)
        cur_R = np.where(accept[:, None, None], R2, cur_R)
        cur_t = np.where(accept[:, None], t2, cur_t)
        Q = np.where(accept[:, None], Q2, Q)
        refining = accept & np.any(mask2 != mask, axis=1)

    inl = (Q < (k2 * cur_s ** 2)[:, None]) & valid  # residual / s < k * Ls
    n_in = np.count_nonzero(inl, axis=1)
    # Back to input units, dst = s R src + t, and the dst-side rmse over the inliers, computed
    # directly (not from the expanded quadratic form) so that it is accurate for exact data.
    s_out = cur_s * Ld / Ls if P.with_scale else np.ones(A)
    t_out = cd + Ld[:, None] * cur_t - s_out[:, None] * np.einsum("aij,aj->ai", cur_R, cs)
    res = Yn - (cur_s[:, None, None] * np.matmul(cur_R, Xn) + cur_t[:, :, None])
    r2 = np.sum(res * res, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        rmse = Ld * np.sqrt(np.where(inl, r2, 0.0).sum(axis=1) / n_in)

    for a, b in enumerate(todo):
        n = int(n_a[a])
        if not have[a]:
            results[b] = _failure(n, int(drawn[a]), (
                f"no non-degenerate minimal sample in {drawn[a]} draws "
                f"(src or dst points collinear or coincident?)"))
            continue
        need_in = max(P.min_inliers, math.ceil(P.min_inlier_ratio * n))
        if n_in[a] < need_in:
            results[b] = _failure(n, int(drawn[a]), (
                f"no consensus: best model has {n_in[a]} inliers of {n} "
                f"({100.0 * n_in[a] / n:.1f}%), need {need_in} (min_inlier_ratio="
                f"{P.min_inlier_ratio:g}, min_inliers={P.min_inliers})"))
            continue
        results[b] = RansacResult(
            scale=float(s_out[a]), rotation=_frozen(cur_R[a]), translation=_frozen(t_out[a]),
            inliers=_frozen(inl[a, :n]), success=True, n_iterations=int(drawn[a]),
            rmse=float(rmse[a]),
            message=f"ok: {n_in[a]}/{n} inliers after {drawn[a]} hypotheses",
        )
    return results


_DOC_PARAMS = """
        inlier_threshold: inlier threshold *relative to the source extent*: correspondence i
            is an inlier of ``(s, R, t)`` when ``||dst_i - (s R src_i + t)|| / s <
            inlier_threshold * extent``, i.e. its residual mapped back to source units is below
            that fraction of the source extent. In dst units the threshold is
            ``inlier_threshold * s * extent``: it follows the object's size in the destination,
            so the criterion does not depend on units, object size or camera distance. For
            NOCS-to-depth alignment (src = NOCS coordinates, extent ~ 1 = the object's
            diagonal) the default 0.1 means "within 10% of the object's diagonal"; a 2.5 mm
            depth noise on a 25 cm object is 0.01 of it.
        max_iterations: cap on the number of minimal-sample hypotheses.
        confidence: adaptive stopping: stop once ``n >= log(1 - confidence) / log(1 - w^3)``
            hypotheses were drawn, ``w`` being the inlier ratio of the best model so far.
        batch_size: hypotheses drawn and scored together (vectorised) per round.
        refine_iterations: maximum number of least-squares refits on the inliers (0 = none).
            Refits stop when the inlier set is a fixed point; the returned model is then the
            least-squares fit of exactly the inliers it reports (in practice 1-3 refits).
        min_inlier_ratio, min_inliers: success requires at least
            ``max(min_inliers, ceil(min_inlier_ratio * N))`` inliers.
        with_scale: estimate the scale (similarity); False fixes ``s = 1`` (rigid).
        extent: the source extent in src units; default: the diagonal of the axis-aligned
            bounding box of all src points (for NOCS input, 1.0 = the NOCS diagonal is a
            good explicit choice, stable for partial views).
"""


def ransac_umeyama(src: ArrayLike, dst: ArrayLike, *,
                   seed: int | np.random.SeedSequence | np.random.Generator,
                   inlier_threshold: float = 0.1, max_iterations: int = 1000,
                   confidence: float = 0.99, batch_size: int = 32, refine_iterations: int = 10,
                   min_inlier_ratio: float = 0.1, min_inliers: int = 4, with_scale: bool = True,
                   extent: float | None = None) -> RansacResult:
    """Robust similarity ``dst ~ s R src + t`` by seeded RANSAC on minimal (3-point) samples.

    Hypotheses are exact least-squares similarities of random triplets of distinct
    correspondences (closed-form planar Umeyama, vectorised), drawn and scored ``batch_size`` at
    a time; each is scored by the MSAC cost ``sum_i min(e_i^2, T^2)`` with ``e_i`` the residual
    in source units (scale-fair across hypotheses); the best is refined by least-squares
    refits on its inliers until the inlier set is a fixed point, and the returned inlier mask
    is that of the final model. Degenerate samples (collinear or coincident points) are
    skipped. Details and the reasoning behind the threshold: ``docs/metrics.md``.

    Args:
        src: ``(N, 3)`` source points.
        dst: ``(N, 3)`` destination points, row i corresponding to ``src[i]``.
        seed: int, ``np.random.SeedSequence`` or ``np.random.Generator`` (which is advanced);
            the same int or SeedSequence gives the same result.
{params}

    Returns:
        :class:`RansacResult`. On failure (``success=False``: fewer than
        ``max(3, min_inliers)`` points, coincident points, no non-degenerate sample, or too few
        inliers) the transform is the identity (``s = 1``, ``R = I``, ``t = 0``), the mask is all
        False, ``rmse = inf`` and ``message`` says why; nothing is NaN.

    Raises:
        ValueError: wrong shapes, mismatched N, non-finite values, invalid parameters.

    Convention: column vectors, ``dst ~ s * R @ src + t`` (module docstring).

    Example (100 correspondences, 30 of them gross outliers):
        >>> import numpy as np
        >>> from metrics import ransac_umeyama
        >>> rng = np.random.default_rng(1)
        >>> src = rng.uniform(-0.5, 0.5, size=(100, 3))
        >>> dst = 0.25 * src + np.array([0.0, 0.1, 0.8])   # s = 0.25, R = I
        >>> dst[:30] = rng.uniform(0.0, 1.0, size=(30, 3))  # outliers
        >>> res = ransac_umeyama(src, dst, seed=0)
        >>> res.success, round(res.scale, 6), res.n_inliers >= 70, bool(res.inliers[30:].all())
        (True, 0.25, True, True)
        >>> bool(np.allclose(res.rotation, np.eye(3)))
        True
    """
    P = _check_params(inlier_threshold, max_iterations, confidence, batch_size,
                      refine_iterations, min_inlier_ratio, min_inliers, with_scale, extent)
    src, dst = _check_pair(src, dst, "")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(
        _check_seed(seed))
    return _ransac_group([src], [dst], [rng], P)[0]


def _check_seed(seed):
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or int(seed) < 0:
        raise ValueError(f"seed: expected a non-negative int, a SeedSequence or a Generator, "
                         f"got {seed!r}")
    return int(seed)


def ransac_umeyama_batch(src_list: Sequence[ArrayLike], dst_list: Sequence[ArrayLike], *,
                         seed: int | np.random.SeedSequence | np.random.Generator | Sequence,
                         inlier_threshold: float = 0.1, max_iterations: int = 1000,
                         confidence: float = 0.99, batch_size: int = 32,
                         refine_iterations: int = 10, min_inlier_ratio: float = 0.1,
                         min_inliers: int = 4, with_scale: bool = True,
                         extent: float | None = None) -> list[RansacResult]:
    """:func:`ransac_umeyama` for many instances of different sizes, vectorised across them.

    Instances are sorted by size and processed in groups (padded to the group's largest N,
    bounded work arrays); within a group every round draws, solves and scores ``batch_size``
    hypotheses for every still-running instance with single array operations, and refits are
    batched too. Each instance has its own random stream and its own stopping rule, so its
    result does not depend on the other instances: ``ransac_umeyama_batch(S, D,
    seed=[g0, g1, ...])[i]`` equals ``ransac_umeyama(S[i], D[i], seed=g_i)`` up to
    floating-point rounding.

    Args:
        src_list: sequence of ``(N_i, 3)`` source arrays.
        dst_list: sequence of ``(N_i, 3)`` destination arrays (same length as ``src_list``).
        seed: an int or SeedSequence (instance i uses child i of
            ``np.random.SeedSequence(seed).spawn(M)``), a ``Generator`` (advanced: M child
            seeds are drawn from it), or a sequence of ``M`` per-instance seeds (ints,
            SeedSequences or Generators) as accepted by :func:`ransac_umeyama`.
{params}

    Returns:
        ``list`` of ``M`` :class:`RansacResult`, in input order.

    Raises:
        ValueError: as :func:`ransac_umeyama` (naming the offending instance), or mismatched
            list lengths.
    """
    P = _check_params(inlier_threshold, max_iterations, confidence, batch_size,
                      refine_iterations, min_inlier_ratio, min_inliers, with_scale, extent)
    src_list, dst_list = list(src_list), list(dst_list)
    m = len(src_list)
    if len(dst_list) != m:
        raise ValueError(f"ransac_umeyama_batch: {m} src arrays but {len(dst_list)} dst arrays")
    pairs = [_check_pair(s, d, f"[{i}]") for i, (s, d) in enumerate(zip(src_list, dst_list))]
    if isinstance(seed, np.random.Generator):
        rngs = [np.random.default_rng(int(c)) for c in seed.integers(0, 2**63, size=m)]
    elif isinstance(seed, (int, np.integer, np.random.SeedSequence)) and not isinstance(
            seed, bool):
        ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(
            _check_seed(seed))
        rngs = [np.random.default_rng(c) for c in ss.spawn(m)]
    else:
        try:
            seeds = list(seed)
        except TypeError:
            raise ValueError(f"seed: expected an int, a Generator or a sequence of {m} seeds, "
                             f"got {seed!r}") from None
        if len(seeds) != m:
            raise ValueError(f"seed: got {len(seeds)} seeds for {m} instances")
        rngs = [g if isinstance(g, np.random.Generator) else np.random.default_rng(
            _check_seed(g)) for g in seeds]
    results: list = [None] * m
    order = np.argsort([len(p[0]) for p in pairs], kind="stable")
    group: list = []
    for i in order:
        n = len(pairs[i][0])
        if group and (len(group) + 1) * max(n, 1) > _POINT_BUDGET:
            _run_group(group, pairs, rngs, P, results)
            group = []
        group.append(int(i))
    if group:
        _run_group(group, pairs, rngs, P, results)
    return results


ransac_umeyama.__doc__ = ransac_umeyama.__doc__.replace("{params}", _DOC_PARAMS.strip("\n"))
ransac_umeyama_batch.__doc__ = ransac_umeyama_batch.__doc__.replace(
    "{params}", _DOC_PARAMS.strip("\n"))


def _run_group(group, pairs, rngs, P, results):
    out = _ransac_group([pairs[i][0] for i in group], [pairs[i][1] for i in group],
                        [rngs[i] for i in group], P)
    for i, r in zip(group, out):
        results[i] = r
