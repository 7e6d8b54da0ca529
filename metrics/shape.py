"""Shape reconstruction metrics: Chamfer distances, accuracy / completeness / F-score, joint
pose-and-shape correctness, and area-weighted surface sampling of triangle meshes.

Everything works on point sets: ``P`` the prediction ``(..., N, 3)``, ``G`` the ground truth
``(..., M, 3)``, float64 (float32 input accepted), leading dimensions broadcast (a batch of
equally sized sets; sets of different sizes are separate calls). Nearest neighbours come from
``scipy.spatial.cKDTree`` (exact nearest neighbours, Euclidean distance); nothing is sampled or
approximated. Empty sets and NaN/inf are ``ValueError``.

Convention:
    ``d_P(p) = min_g |p - g|`` is the distance of a predicted point to the ground truth,
    ``d_G(g) = min_p |g - p|`` the distance of a GT point to the prediction (Euclidean, in the
    units of the input). Both sets must be in the same frame: the object frame (``x_obj`` of
    ``x_cam = R @ x_obj + t``) for shape-only metrics, the camera frame for "posed" metrics.
    ``accuracy`` looks from the prediction (precision), ``completeness`` from the ground truth
    (recall).

Chamfer variants (which papers use which is in ``docs/metrics.md``):

=============================  =================================================================
:func:`chamfer_nocs_x1e3`      Shape-Prior lineage (Table 8 of the RePoNet paper): both sets
                               NOCS-normalised (:func:`nocs_normalize`), **squared** distances,
                               ``mean_P d_P^2 + mean_G d_G^2`` (sum of the two means), x 1e3
:func:`chamfer_distance`       the general form: ``squared`` or not, the two directional means
                               summed (``reduction="sum"``) or averaged (``"mean"``), any units
:func:`chamfer_l2_mean`        cpas-toolbox ``symmetric_chamfer``: unsquared distances, the
                               mean of the two directional means (input units, e.g. metres)
=============================  =================================================================
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "nearest_distances", "chamfer_distance", "chamfer_from_distances", "chamfer_nocs_x1e3",
    "chamfer_l2_mean", "nocs_normalize", "accuracy_completeness", "fscore",
    "fscore_from_distances", "pose_shape_correct", "sample_surface", "triangle_areas",
]

#: F-score is 0 when accuracy or completeness is below this (cpas-toolbox's rule).
FSCORE_EPS = 1e-7


# ----------------------------------------------------------------------------------------------
# validation


def _points(x, name: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: cannot convert to a float array ({exc})") from None
    if a.ndim < 2 or a.shape[-1] != 3:
        raise ValueError(f"{name}: expected shape (..., N, 3), got {tuple(a.shape)}")
    if a.shape[-2] == 0:
        raise ValueError(f"{name}: empty point set")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: contains NaN or inf")
    return a


def _thresholds(thresholds) -> tuple[np.ndarray, bool]:
    t = np.asarray(thresholds, dtype=np.float64)
    scalar = t.ndim == 0
    t = t.reshape(-1)
    if not np.all(np.isfinite(t)) or np.any(t < 0):
        raise ValueError(f"thresholds: must be finite and >= 0, got {t.tolist()}")
    return t, scalar


def _pair(P, G):
    P = _points(P, "P")
    G = _points(G, "G")
    try:
        lead = np.broadcast_shapes(P.shape[:-2], G.shape[:-2])
    except ValueError:
        raise ValueError(f"P {tuple(P.shape)} and G {tuple(G.shape)}: leading dimensions do not "
                         "broadcast") from None
    return P, G, lead


# ----------------------------------------------------------------------------------------------
# nearest-neighbour distances


def nearest_distances(P, G) -> tuple[np.ndarray, np.ndarray]:
    """Distances of every point to the nearest point of the other set.

    Args:
        P: ``(..., N, 3)`` predicted points.
        G: ``(..., M, 3)`` ground-truth points (leading dimensions broadcast with ``P``'s).

    Returns:
        ``(d_P, d_G)``: ``d_P (..., N)`` distance of each predicted point to ``G``, ``d_G
        (..., M)`` distance of each GT point to ``P`` (Euclidean, input units, float64).
    """
    P, G, lead = _pair(P, G)
    n, m = P.shape[-2], G.shape[-2]
    Pb = np.broadcast_to(P, lead + (n, 3)).reshape(-1, n, 3)
    Gb = np.broadcast_to(G, lead + (m, 3)).reshape(-1, m, 3)
    dP = np.empty((Pb.shape[0], n))
    dG = np.empty((Gb.shape[0], m))
    for b in range(Pb.shape[0]):
        dP[b] = cKDTree(Gb[b]).query(Pb[b], k=1)[0]
        dG[b] = cKDTree(Pb[b]).query(Gb[b], k=1)[0]
    return dP.reshape(lead + (n,)), dG.reshape(lead + (m,))


# ----------------------------------------------------------------------------------------------
# Chamfer distances


def chamfer_from_distances(d_P, d_G, *, squared: bool = True, reduction: str = "sum"):
    """Chamfer distance from the two directional distance arrays of :func:`nearest_distances`.

    ``squared``: average ``d^2`` (else ``d``) in each direction; ``reduction``: ``"sum"`` adds
    the two directional means, ``"mean"`` averages them. Returns ``(...)`` float64.
    """
    if reduction not in ("sum", "mean"):
        raise ValueError(f"reduction must be 'sum' or 'mean', got {reduction!r}")
    d_P = np.asarray(d_P, dtype=np.float64)
    d_G = np.asarray(d_G, dtype=np.float64)
    if squared:
        a, b = np.mean(d_P * d_P, axis=-1), np.mean(d_G * d_G, axis=-1)
    else:
        a, b = np.mean(d_P, axis=-1), np.mean(d_G, axis=-1)
    return a + b if reduction == "sum" else 0.5 * (a + b)


def chamfer_distance(P, G, *, squared: bool = True, reduction: str = "sum"):
    """Chamfer distance between point sets (any units, any frame, both sets in the same one).

    Args:
        P: ``(..., N, 3)`` prediction; G: ``(..., M, 3)`` ground truth (broadcast).
        squared: ``True``: ``mean_P d_P^2`` and ``mean_G d_G^2`` (units squared); ``False``:
            ``mean_P d_P`` and ``mean_G d_G`` (units).
        reduction: ``"sum"`` (the two directional means added) or ``"mean"`` (averaged).

    Returns:
        ``(...)`` float64; 0 for identical sets; symmetric in ``P`` and ``G``.

    Convention:
        Directional means are over each set's own points (a set with more points does not
        weigh more). ``squared=True, reduction="sum"`` is the Shape-Prior lineage's
        ``ChamferLoss``; ``squared=False, reduction="mean"`` is cpas-toolbox's
        ``symmetric_chamfer``.
    """
    d_P, d_G = nearest_distances(P, G)
    return chamfer_from_distances(d_P, d_G, squared=squared, reduction=reduction)


def nocs_normalize(points, extents=None) -> np.ndarray:
    """Scale points to the NOCS frame: divide by the diagonal of the object's box.

    Args:
        points: ``(..., N, 3)`` in the object frame (box centred at the origin), any units.
        extents: ``(..., 3)`` full box extents in the same units, e.g. the GT model's tight box
            (Shape-Prior divides REAL275 models by the norm of the box dimensions stored next to
            the mesh). ``None``: the points' own centred box, ``2 * max |p_i|`` per axis (how
            Shape-Prior sizes its predicted shapes).

    Returns:
        ``(..., N, 3)`` float64, the points divided by ``|extents|`` (no re-centring: the
        object-frame origin is the box centre by convention).
    """
    p = _points(points, "points")
    if extents is None:
        ext = 2.0 * np.max(np.abs(p), axis=-2)
    else:
        ext = np.asarray(extents, dtype=np.float64)
        if ext.shape[-1:] != (3,) or not np.all(np.isfinite(ext)) or np.any(ext < 0):
            raise ValueError(f"extents: expected finite (..., 3) >= 0, got {ext.tolist()}")
    diag = np.linalg.norm(ext, axis=-1)
    if np.any(diag <= 0):
        raise ValueError("points: the box diagonal is 0 (all points at the origin)")
    return p / diag[..., None, None]


def chamfer_nocs_x1e3(P_nocs, G_nocs):
    """The Shape-Prior lineage's reconstruction Chamfer distance, x 1e3 (RePoNet Table 8).

    Args:
        P_nocs: ``(..., N, 3)`` predicted shape in the NOCS frame (unit box diagonal; see
            :func:`nocs_normalize`).
        G_nocs: ``(..., M, 3)`` ground-truth model points in the NOCS frame.

    Returns:
        ``(...)``: ``1e3 * (mean_P d_P^2 + mean_G d_G^2)``, squared NOCS units.

    Convention:
        What Shape-Prior (object-deformnet) minimises as its reconstruction loss and reports
        as CD: its CUDA ``nn_distance`` returns squared distances; ``ChamferLoss`` takes the mean
        over each set and adds the two (``backward_weight = 1``). The sets are the predicted
        shape and the GT model points (1024 points, farthest-point sampled from the mesh and
        divided by its box diagonal). The normalisation is the caller's.
    """
    return 1e3 * chamfer_distance(P_nocs, G_nocs, squared=True, reduction="sum")


def chamfer_l2_mean(P, G):
    """cpas-toolbox's ``symmetric_chamfer``: ``(mean_P d_P + mean_G d_G) / 2``, input units.

    ``P (..., N, 3)``, ``G (..., M, 3)``; returns ``(...)``. Unsquared Euclidean distances; the
    "Chamfer-L1" of Occupancy Networks is this quantity (despite its name).
    """
    return chamfer_distance(P, G, squared=False, reduction="mean")


# ----------------------------------------------------------------------------------------------
# accuracy / completeness / F-score


def _fraction_below(d: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``mean(d < t_k)`` for every threshold: ``(..., K)`` from ``d (..., N)``, ``t (K,)``."""
    n = d.shape[-1]
    flat = np.sort(d.reshape(-1, n), axis=-1)
    out = np.empty((flat.shape[0], t.size))
    for b in range(flat.shape[0]):
        out[b] = np.searchsorted(flat[b], t, side="left") / n
    return out.reshape(d.shape[:-1] + (t.size,))


def fscore_from_distances(d_P, d_G, thresholds):
    """``(accuracy, completeness, fscore)`` at each threshold from :func:`nearest_distances`.

    Args:
        d_P: ``(..., N)``; d_G: ``(..., M)``; thresholds: scalar or ``(K,)``, >= 0, input units.

    Returns:
        Three arrays ``(..., K)`` (``(...)`` for a scalar threshold), fractions in [0, 1]:
        accuracy ``mean_P [d_P < tau]``, completeness ``mean_G [d_G < tau]``, F-score their
        harmonic mean ``2 a c / (a + c)``, 0 when either is below 1e-7.

    Convention:
        cpas-toolbox's ``accuracy_thresh`` / ``completeness_thresh`` / ``reconstruction_fscore``
        (after Tatarchenko et al. 2019): a point counts when its distance is **strictly** below
        the threshold (a distance equal to it does not count).
    """
    t, scalar = _thresholds(thresholds)
    acc = _fraction_below(np.asarray(d_P, dtype=np.float64), t)
    comp = _fraction_below(np.asarray(d_G, dtype=np.float64), t)
    ok = (acc >= FSCORE_EPS) & (comp >= FSCORE_EPS)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where(ok, 2.0 * acc * comp / np.where(ok, acc + comp, 1.0), 0.0)
    if scalar:
        return acc[..., 0], comp[..., 0], f[..., 0]
    return acc, comp, f


def accuracy_completeness(P, G, thresholds):
    """Thresholded accuracy and completeness (cpas-toolbox's definitions).

    ``P (..., N, 3)``, ``G (..., M, 3)`` (same frame and units), ``thresholds`` scalar or
    ``(K,)`` in those units. Returns ``(accuracy, completeness)``, each ``(..., K)`` (``(...)``
    for a scalar threshold): the fraction of predicted points closer than ``tau`` to ``G`` and
    the fraction of GT points closer than ``tau`` to ``P`` (strictly closer).
    """
    d_P, d_G = nearest_distances(P, G)
    acc, comp, _ = fscore_from_distances(d_P, d_G, thresholds)
    return acc, comp


def fscore(P, G, thresholds):
    """Reconstruction F-score at each threshold (cpas-toolbox ``reconstruction_fscore``).

    ``P (..., N, 3)``, ``G (..., M, 3)``, ``thresholds`` scalar or ``(K,)`` (input units; the
    cpas-toolbox default is 0.01 m on metric shapes). Returns ``(..., K)`` (``(...)`` for a
    scalar threshold) in [0, 1]: ``2 a c / (a + c)`` of :func:`accuracy_completeness`, 0 when
    either is below 1e-7. Symmetric in ``P`` and ``G``; non-decreasing in the threshold.
    """
    d_P, d_G = nearest_distances(P, G)
    return fscore_from_distances(d_P, d_G, thresholds)[2]


# ----------------------------------------------------------------------------------------------
# joint pose and shape


def pose_shape_correct(rot_err_deg, trans_err_cm, fscore_value, deg_threshold, cm_threshold,
                       f_threshold):
    """Joint pose-and-shape correctness (cpas-toolbox ``correct_thresh``).

    Args:
        rot_err_deg: ``(...)`` rotation errors in degrees (``metrics.rotation_error_deg``, with
            the category's symmetry).
        trans_err_cm: ``(...)`` translation errors in cm.
        fscore_value: ``(...)`` F-scores in [0, 1] (cpas-toolbox: at 1 cm on the posed shapes).
        deg_threshold, cm_threshold, f_threshold: thresholds (scalars or arrays broadcasting
            with the errors; ``None`` = no condition on that quantity).

    Returns:
        ``(...)`` bool: ``deg <= n and cm <= m and F >= f``.

    Convention:
        As cpas-toolbox: a prediction fails when an error is **above** its threshold or the
        F-score **below** its threshold, so values equal to a threshold pass. A NaN error or
        F-score fails (it is not below any threshold). Its defaults are ``10 deg, 2 cm, F >=
        0.6`` and ``5 deg, 1 cm, F >= 0.8``.
    """
    r = np.asarray(rot_err_deg, dtype=np.float64)
    c = np.asarray(trans_err_cm, dtype=np.float64)
    f = np.asarray(fscore_value, dtype=np.float64)
    ok = np.ones(np.broadcast_shapes(r.shape, c.shape, f.shape), dtype=bool)
    if deg_threshold is not None:
        ok = ok & (r <= np.asarray(deg_threshold, dtype=np.float64))
    if cm_threshold is not None:
        ok = ok & (c <= np.asarray(cm_threshold, dtype=np.float64))
    if f_threshold is not None:
        ok = ok & (f >= np.asarray(f_threshold, dtype=np.float64))
    return ok


# ----------------------------------------------------------------------------------------------
# surface sampling


def triangle_areas(triangles) -> np.ndarray:
    """Areas ``(..., F)`` of triangles ``(..., F, 3, 3)`` (vertex ``j`` of face ``i`` is
    ``triangles[..., i, j, :]``)."""
    tri = np.asarray(triangles, dtype=np.float64)
    if tri.ndim < 3 or tri.shape[-2:] != (3, 3):
        raise ValueError(f"triangles: expected shape (..., F, 3, 3), got {tuple(tri.shape)}")
    cr = np.cross(tri[..., 1, :] - tri[..., 0, :], tri[..., 2, :] - tri[..., 0, :])
    return 0.5 * np.linalg.norm(cr, axis=-1)


def sample_surface(triangles, n: int, *, seed, return_index: bool = False):
    """Area-weighted uniform random points on a triangle mesh's surface.

    Args:
        triangles: ``(F, 3, 3)`` float triangles (``vertices[faces]`` of an indexed mesh).
        n: number of points (>= 1).
        seed: an int, a ``np.random.SeedSequence`` or a ``np.random.Generator``: the same seed
            gives the same points.
        return_index: also return the face of each point.

    Returns:
        ``(n, 3)`` float64 points (and ``(n,)`` int64 face indices with ``return_index``).

    Convention:
        A face is chosen with probability proportional to its area (degenerate faces are never
        chosen), then a point uniformly inside it: ``(1 - sqrt(r1)) a + sqrt(r1) (1 - r2) b +
        sqrt(r1) r2 c`` with ``r1, r2`` uniform in [0, 1) (the same barycentric rule as
        Shape-Prior's ``uniform_sample``). So the points are uniform over the surface area.
        ``ValueError`` for NaN/inf, an empty mesh or a mesh of zero area.
    """
    tri = np.asarray(triangles, dtype=np.float64)
    if tri.ndim != 3 or tri.shape[1:] != (3, 3):
        raise ValueError(f"triangles: expected shape (F, 3, 3), got {tuple(tri.shape)}")
    if tri.shape[0] == 0:
        raise ValueError("triangles: empty mesh")
    if not np.all(np.isfinite(tri)):
        raise ValueError("triangles: contains NaN or inf")
    n = int(n)
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    area = triangle_areas(tri)
    cum = np.cumsum(area)
    total = cum[-1]
    if not total > 0:
        raise ValueError("triangles: the mesh has zero surface area")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    u = rng.random(n) * total
    face = np.searchsorted(cum, u, side="right")
    face = np.minimum(face, tri.shape[0] - 1)
    # never a zero-area face (possible only by rounding at a cumulative-sum plateau)
    zero = area[face] <= 0
    if zero.any():
        nz = np.flatnonzero(area > 0)
        face[zero] = nz[np.searchsorted(nz, face[zero]) % nz.size]
    r = rng.random((2, n))
    s1 = np.sqrt(r[0])
    w = np.stack([1.0 - s1, s1 * (1.0 - r[1]), s1 * r[1]], axis=-1)
    pts = np.einsum("nk,nkd->nd", w, tri[face])
    return (pts, face.astype(np.int64)) if return_index else pts
