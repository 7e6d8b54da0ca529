"""A vectorised numpy z-buffer rasteriser for triangle meshes (CPU, float64, no torch).

Every triangle is expanded into the (triangle, pixel) pairs of its screen bounding box, all pairs
are tested at once with pre-normalised edge functions, and the nearest surface per pixel is kept
with ``np.minimum.at``. Depth is interpolated as ``1/z`` (exact for planar triangles under a
pinhole projection), so the depth of a pixel is the exact depth at which the pixel-centre ray
meets the triangle's plane, to float64 rounding; object coordinates use the matching
perspective-correct barycentrics. Pairs are processed in chunks (``max_pairs``) so memory stays
bounded whatever the mesh or the distance.

Convention:
    Pose ``x_cam = R @ x_obj + t`` (column vectors), OpenCV camera (x right, y down, z forward),
    metres. ``u = K[0,0] x/z + K[0,1] y/z + K[0,2]``, ``v = K[1,1] y/z + K[1,2]``; integer
    ``(u, v)`` are pixel **centres**: pixel ``[i, j]`` (row ``i``, column ``j``) is sampled at
    ``u = j, v = i``, so ``backproject`` maps it to ``depth[i, j] * K^-1 @ (j, i, 1)``.
    A pixel is covered by a triangle when its centre lies inside or on an edge (a tolerance of
    ``1e-10`` in barycentric units, so no cracks between neighbours). ``depth`` is the z
    coordinate (not the ray length). Triangles with a vertex at ``z <= near`` are dropped (not
    clipped). With ``cull_backfaces`` (right for closed, outward-wound meshes) triangles whose
    normal ``(v1 - v0) x (v2 - v0)`` points away from the camera are dropped. Ties in depth go to
    the later mesh / later face (deterministic).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RenderResult", "render", "silhouette", "backproject", "project"]

_EDGE_TOL = 1e-10


@dataclass
class RenderResult:
    """What :func:`render` returns, for an image of ``H`` rows and ``W`` columns.

    Attributes:
        depth: ``(H, W)`` float64 z of the nearest surface in metres; 0 where no surface.
        instance: ``(H, W)`` int32 index into ``meshes`` of the visible surface; -1 where none.
        face: ``(H, W)`` int64 face index within that mesh; -1 where none.
        bary: ``(H, W, 3)`` float64 perspective-correct barycentric weights of the face's three
            vertices (they sum to 1; interpolate any vertex attribute with them); 0 where none.
        points_obj: ``(H, W, 3)`` float64 the surface point in its mesh's object frame
            (``bary``-weighted vertices), metres; 0 where none.
    """

    depth: np.ndarray
    instance: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    points_obj: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        """``(H, W)`` bool, True where any surface was rendered."""
        return self.instance >= 0


def _mesh_arrays(mesh):
    if hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
        v, f = mesh.vertices, mesh.faces
    else:
        v, f = mesh
    v = np.asarray(v, dtype=np.float64)
    f = np.asarray(f, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"a mesh needs vertices (V, 3) and faces (F, 3), got {v.shape}, {f.shape}")
    return v, f


def _pose_arrays(poses, n):
    if not isinstance(poses, np.ndarray):
        poses = list(poses)
        if poses and isinstance(poses[0], (tuple, list)) and len(poses[0]) == 2:
            R = np.asarray([p[0] for p in poses], dtype=np.float64).reshape(-1, 3, 3)
            t = np.asarray([p[1] for p in poses], dtype=np.float64).reshape(-1, 3)
            if R.shape[0] != n or t.shape[0] != n:
                raise ValueError(f"got {n} meshes but {len(poses)} poses")
            return R, t
    P = np.asarray(poses, dtype=np.float64)
    if P.size == 0 and n == 0:
        return np.zeros((0, 3, 3)), np.zeros((0, 3))
    if P.shape[-2:] != (4, 4):
        raise ValueError(f"poses must be (N, 4, 4) matrices or (R, t) pairs, got shape {P.shape}")
    P = P.reshape(-1, 4, 4)
    if P.shape[0] != n:
        raise ValueError(f"got {n} meshes but {P.shape[0]} poses")
    return P[:, :3, :3], P[:, :3, 3]


def _scene_args(meshes, poses, K, image_size):
    """The checked arguments of :func:`render` and :func:`silhouette`: ``(W, H, K float64
    (3, 3), the meshes as a list, R (n, 3, 3), t (n, 3))``."""
    W, H = (int(image_size[0]), int(image_size[1]))
    if W <= 0 or H <= 0:
        raise ValueError(f"image_size must be positive (width, height), got {image_size}")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"K must be (3, 3), got {K.shape}")
    meshes = list(meshes)
    R, t = _pose_arrays(poses, len(meshes))
    return W, H, K, meshes, R, t


def render(meshes, poses, K, image_size, *, cull_backfaces: bool = True, near: float = 1e-3,
           max_pairs: int = 1_500_000) -> RenderResult:
    """Rasterise ``meshes`` posed by ``poses`` into depth, instance, face and object coordinates.

    Args:
        meshes: sequence of N meshes, each a ``trimesh.Trimesh`` or a ``(vertices (V, 3),
            faces (F, 3))`` pair, in their object frames (metres).
        poses: object-to-camera poses, either an ``(N, 4, 4)`` array of ``[R | t]`` matrices or
            a sequence of N ``(R (3, 3), t (3,))`` pairs.
        K: ``(3, 3)`` pixel intrinsics (see the module Convention).
        image_size: ``(width, height)`` in pixels.
        cull_backfaces: drop back-facing triangles (only valid for closed, outward-wound meshes).
        near: triangles with any vertex at ``z <= near`` (metres) are dropped.
        max_pairs: upper bound of (triangle, pixel) pairs held in memory at once.

    Returns:
        :class:`RenderResult` with ``H = height`` rows and ``W = width`` columns.
    """
    W, H, K, meshes, R, t = _scene_args(meshes, poses, K, image_size)

    tris_cam, tris_obj, inst, fidx = [], [], [], []
    for i, mesh in enumerate(meshes):
        v, f = _mesh_arrays(mesh)
        vc = v @ R[i].T + t[i]
        tris_cam.append(vc[f])
        tris_obj.append(v[f])
        inst.append(np.full(len(f), i, dtype=np.int32))
        fidx.append(np.arange(len(f), dtype=np.int64))
    depth = np.zeros((H, W))
    out = RenderResult(depth=depth, instance=np.full((H, W), -1, np.int32),
                       face=np.full((H, W), -1, np.int64), bary=np.zeros((H, W, 3)),
                       points_obj=np.zeros((H, W, 3)))
    if not meshes:
        return out
    tc = np.concatenate(tris_cam)
    to = np.concatenate(tris_obj)
    inst = np.concatenate(inst)
    fidx = np.concatenate(fidx)

    z = tc[..., 2]
    keep = (z > near).all(axis=1)
    if cull_backfaces:
        nrm = np.cross(tc[:, 1] - tc[:, 0], tc[:, 2] - tc[:, 0])
        keep &= np.einsum("ij,ij->i", nrm, tc[:, 0]) < 0
    sel = np.flatnonzero(keep)
    tc, z = tc[sel], z[sel]

    sel2, umin, vmin, bw, counts, coef, iz = _screen(tc, z, K, W, H)
    sel = sel[sel2]

    zbuf = np.full(H * W, np.inf)
    owner = np.full(H * W, -1, dtype=np.int64)     # index into the kept triangles
    b01 = np.empty((H * W, 2))                    # read only where a triangle won
    # chunk the triangles so that at most ~max_pairs pairs exist at once
    csum = np.cumsum(counts)
    start = 0
    n_tri = len(counts)
    while start < n_tri:
        base = csum[start - 1] if start else 0
        stop = int(np.searchsorted(csum, base + max_pairs, side="right"))
        stop = max(stop, start + 1)
        _raster_chunk(start, stop, counts, csum, base, bw, umin, vmin, coef, iz, W,
                      zbuf, owner, b01)
        start = stop

    hit = owner >= 0
    pix = np.flatnonzero(hit)
    tri = owner[pix]
    b = np.empty((len(pix), 3))
    b[:, :2] = b01[pix]
    b[:, 2] = 1.0 - b[:, 0] - b[:, 1]
    d = zbuf[pix]
    lam = b * iz[tri] * d[:, None]                  # perspective-correct barycentrics
    lam /= lam.sum(axis=1, keepdims=True)
    g = sel[tri]
    depth.ravel()[pix] = d
    out.instance.ravel()[pix] = inst[g]
    out.face.ravel()[pix] = fidx[g]
    out.bary.reshape(-1, 3)[pix] = lam
    out.points_obj.reshape(-1, 3)[pix] = np.einsum("nk,nkc->nc", lam, to[g])
    return out


def _screen(tc, z, K, W, H):
    """Screen setup of camera-frame triangles ``tc`` (T, 3, 3) with depths ``z`` (T, 3): the
    triangles that cover some pixel centre's box (``sel2``, indices into ``tc``), their pixel
    boxes (``umin``, ``vmin``, widths ``bw``, pixel counts), the pre-normalised edge functions
    ``b_k(p) = A_k u + B_k v + C_k`` (``coef``, (T', 6)) and ``1/z`` of their vertices."""
    x, y = tc[..., 0] / z, tc[..., 1] / z
    u = K[0, 0] * x + K[0, 1] * y + K[0, 2]
    v = K[1, 1] * y + K[1, 2]
    u0, u1, u2 = u[:, 0], u[:, 1], u[:, 2]
    v0, v1, v2 = v[:, 0], v[:, 1], v[:, 2]
    area = (u1 - u0) * (v2 - v0) - (v1 - v0) * (u2 - u0)
    umin = np.maximum(np.ceil(u.min(axis=1)), 0)
    umax = np.minimum(np.floor(u.max(axis=1)), W - 1)
    vmin = np.maximum(np.ceil(v.min(axis=1)), 0)
    vmax = np.minimum(np.floor(v.max(axis=1)), H - 1)
    ok = (area != 0) & (umax >= umin) & (vmax >= vmin)
    ok &= np.isfinite(umin) & np.isfinite(vmin) & np.isfinite(umax) & np.isfinite(vmax)
    sel2 = np.flatnonzero(ok)
    u0, u1, u2, v0, v1, v2, area = (a[sel2] for a in (u0, u1, u2, v0, v1, v2, area))
    umin, umax, vmin, vmax = (a[sel2].astype(np.int64) for a in (umin, umax, vmin, vmax))
    iz = 1.0 / z[sel2]
    coef = np.stack([
        (v1 - v2) / area, (u2 - u1) / area, (u1 * v2 - v1 * u2) / area,
        (v2 - v0) / area, (u0 - u2) / area, (u2 * v0 - v2 * u0) / area,
    ], axis=1)
    bw = umax - umin + 1
    counts = bw * (vmax - vmin + 1)
    return sel2, umin, vmin, bw, counts, coef, iz


def silhouette(meshes, poses, K, image_size, *, cull_backfaces: bool = False,
               near: float = 1e-3, max_pairs: int = 1_500_000) -> np.ndarray:
    """``(H, W)`` bool: the pixels a triangle of the posed ``meshes`` covers; the same pixels as
    ``render(...).mask`` with the same ``cull_backfaces`` (the same coverage rule, tolerance and
    culling, module Convention) without depth or attributes, so several times cheaper.
    Arguments as :func:`render`'s. For a closed, outward-wound mesh the front faces cover what
    all faces cover (the first surface a ray meets faces the camera), up to pixel centres on an
    edge seen exactly edge-on: ``cull_backfaces`` then halves the work."""
    W, H, K, meshes, R, t = _scene_args(meshes, poses, K, image_size)
    hit = np.zeros(H * W, dtype=bool)
    if not meshes:
        return hit.reshape(H, W)
    tris = []
    for i, mesh in enumerate(meshes):
        v, f = _mesh_arrays(mesh)
        tris.append((v @ R[i].T + t[i])[f])
    tc = np.concatenate(tris)
    z = tc[..., 2]
    keep = (z > near).all(axis=1)
    if cull_backfaces:
        nrm = np.cross(tc[:, 1] - tc[:, 0], tc[:, 2] - tc[:, 0])
        keep &= np.einsum("ij,ij->i", nrm, tc[:, 0]) < 0
    keep = np.flatnonzero(keep)
    _, umin, vmin, bw, counts, coef, _ = _screen(tc[keep], z[keep], K, W, H)
    csum = np.cumsum(counts)
    start, n_tri = 0, len(counts)
    while start < n_tri:
        base = csum[start - 1] if start else 0
        stop = max(int(np.searchsorted(csum, base + max_pairs, side="right")), start + 1)
        c = counts[start:stop]
        tid = np.repeat(np.arange(start, stop), c)
        offs = np.arange(int(csum[stop - 1] - base)) - np.repeat(csum[start:stop] - c - base, c)
        w_t = bw[tid]
        py = offs // w_t
        px = offs - py * w_t
        px += umin[tid]
        py += vmin[tid]
        fx, fy = px.astype(np.float64), py.astype(np.float64)
        b0 = coef[tid, 0] * fx + coef[tid, 1] * fy + coef[tid, 2]
        b1 = coef[tid, 3] * fx + coef[tid, 4] * fy + coef[tid, 5]
        inside = (b0 >= -_EDGE_TOL) & (b1 >= -_EDGE_TOL) & (b0 + b1 <= 1.0 + _EDGE_TOL)
        hit[py[inside] * W + px[inside]] = True
        start = stop
    return hit.reshape(H, W)


def _raster_chunk(start, stop, counts, csum, base, bw, umin, vmin, coef, iz, W, zbuf, owner, b01):
    """Test the (triangle, pixel) pairs of triangles ``start:stop`` and fold them into the
    z-buffer. Ties in depth go to the larger triangle index (later chunks hold larger ones)."""
    c = counts[start:stop]
    n = int(csum[stop - 1] - base)
    tid = np.repeat(np.arange(start, stop), c)
    offs = np.arange(n) - np.repeat(csum[start:stop] - c - base, c)
    w_t = bw[tid]
    py = offs // w_t
    px = offs - py * w_t
    px += umin[tid]
    py += vmin[tid]
    cf = coef[tid]
    fx, fy = px.astype(np.float64), py.astype(np.float64)
    b0 = cf[:, 0] * fx + cf[:, 1] * fy + cf[:, 2]
    b1 = cf[:, 3] * fx + cf[:, 4] * fy + cf[:, 5]
    inside = (b0 >= -_EDGE_TOL) & (b1 >= -_EDGE_TOL) & (b0 + b1 <= 1.0 + _EDGE_TOL)
    tid, b0, b1 = tid[inside], b0[inside], b1[inside]
    pix = py[inside] * W + px[inside]
    izt = iz[tid]
    d = 1.0 / (b0 * izt[:, 0] + b1 * izt[:, 1] + (1.0 - b0 - b1) * izt[:, 2])
    np.minimum.at(zbuf, pix, d)
    win = d == zbuf[pix]
    # the owner of a pixel whose depth this chunk reached or tied: the largest such triangle
    # (every earlier owner has a smaller index, and a strictly nearer one wins no pair here)
    np.maximum.at(owner, pix[win], tid[win])
    win &= tid == owner[pix]
    pw = pix[win]
    b01[pw, 0] = b0[win]
    b01[pw, 1] = b1[win]


def backproject(depth, K) -> np.ndarray:
    """Camera-frame points ``(H, W, 3)`` of a depth map ``(H, W)`` (metres; 0 stays at 0).

    Pixel ``[i, j]`` maps to ``depth[i, j] * K^-1 @ (j, i, 1)`` (module Convention).
    """
    depth = np.asarray(depth, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    H, W = depth.shape
    Ki = np.linalg.inv(K)
    jj, ii = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    out = np.empty((H, W, 3))
    for c in range(3):     # elementwise: a (H*W, 3) @ (3, 3) matmul is slow through BLAS
        out[..., c] = (Ki[c, 0] * jj + Ki[c, 1] * ii + Ki[c, 2]) * depth
    return out


def project(points, K) -> np.ndarray:
    """Pixel coordinates ``(..., 2)`` (u, v) of camera-frame points ``(..., 3)``."""
    p = np.asarray(points, dtype=np.float64) @ np.asarray(K, dtype=np.float64).T
    return p[..., :2] / p[..., 2:3]
