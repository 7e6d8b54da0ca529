"""Differentiable soft silhouette renderer (SoftRas-style), pure torch, memory-bounded.

The paper (Sec. 3.1, "Differentiable rendering") feeds the deformed prior and the predicted pose
through SoftRas (Liu et al., ICCV 2019) and compares the rendered mask with the observed one.
This module implements the silhouette part of SoftRas:

* each triangle ``f`` covers pixel ``p`` with probability
  ``D_f(p) = sigmoid(delta_f(p) * d_f(p)^2 / sigma)``, where ``d_f(p)`` is the Euclidean distance
  from the pixel centre to the triangle's boundary (its nearest edge) and ``delta_f(p) = +1`` when
  the pixel centre lies inside the projected triangle, ``-1`` otherwise;
* the coverages are aggregated over triangles as ``A(p) = 1 - prod_f (1 - D_f(p))``;
* distances are measured in normalised device coordinates (NDC) in which the image spans
  ``[-1, 1]`` along each axis, so ``sigma = 1e-4`` gives a soft edge of about
  ``sqrt(1e-4) * 32 = 0.32`` px at 64x64.

Like SoftRas, the sigmoid's far tail is truncated: a triangle contributes nothing to a pixel that
lies *outside* it farther than ``r = sqrt(sigma * log(1/eps - 1))`` (i.e. where ``D < eps``).
This truncation is part of the function's definition (not an approximation of the
implementation): it is what makes culling exact. Each triangle only visits the pixels of its
screen bounding box grown by ``r`` (culling faces per pixel), the (triangle, pixel) pairs are
processed in chunks of at most ``max_pairs``, and a custom autograd function recomputes the pairs
in the backward pass with analytic derivatives instead of storing an autograd graph. Peak memory
is therefore ``O(max_pairs + B*H*W + B*V)`` whatever the mesh, and time is proportional to the
number of pairs, not to ``F * H * W``.

Convention:
    ``verts`` are in the OpenCV camera frame (x right, y down, z forward), metres, pose already
    applied. ``K`` holds *pixel* intrinsics of the image being rendered: ``u = fx x/z + cx``,
    ``v = fy y/z + cy`` with integer ``(u, v)`` at pixel centres (pixel ``(i, j)`` = row ``i``,
    column ``j`` has its centre at ``u = j, v = i``). NDC: ``x_ndc = (2u + 1)/W - 1``,
    ``y_ndc = (2v + 1)/H - 1`` (y points down, like image rows), so the image's outer pixel edges
    are at +-1. Output pixel ``[b, i, j]`` is row ``i``, column ``j``. Triangles with a vertex at
    ``z <= z_near`` are dropped. Winding does not matter (a silhouette has no back faces).
"""
from __future__ import annotations

import math

import torch

__all__ = [
    "soft_silhouette",
    "project_to_ndc",
    "crop_intrinsics",
    "culling_radius",
]


def culling_radius(sigma: float, eps: float) -> float:
    """NDC distance beyond which an outside triangle's coverage ``D`` falls below ``eps``.

    ``sigmoid(-r^2 / sigma) = eps``  <=>  ``r = sqrt(sigma * log(1/eps - 1))``.
    """
    if not (sigma > 0):
        raise ValueError(f"sigma must be > 0, got {sigma}")
    if not (0 < eps < 0.5):
        raise ValueError(f"eps must be in (0, 0.5), got {eps}")
    return math.sqrt(sigma * math.log(1.0 / eps - 1.0))


def _check_K(K: torch.Tensor, B: int, like: torch.Tensor) -> torch.Tensor:
    K = torch.as_tensor(K, dtype=like.dtype, device=like.device)
    if K.shape == (3, 3):
        K = K.expand(B, 3, 3)
    if K.shape != (B, 3, 3):
        raise ValueError(f"K must have shape (3, 3) or ({B}, 3, 3), got {tuple(K.shape)}")
    return K


def _check_size(image_size) -> tuple[int, int]:
    try:
        H, W = (int(s) for s in image_size)
    except Exception as exc:  # noqa: BLE001 - turn any malformed size into one clear message
        raise ValueError(f"image_size must be (H, W), got {image_size!r}") from exc
    if H <= 0 or W <= 0:
        raise ValueError(f"image_size must be positive, got {(H, W)}")
    return H, W


def project_to_ndc(verts: torch.Tensor, K: torch.Tensor, image_size) -> tuple[torch.Tensor, torch.Tensor]:
    """Project camera-frame points to NDC.

    Args:
        verts: ``(B, V, 3)`` camera-frame points.
        K: ``(3, 3)`` or ``(B, 3, 3)`` pixel intrinsics.
        image_size: ``(H, W)``.

    Returns:
        ``ndc (B, V, 2)`` as ``(x_ndc, y_ndc)`` (see the module convention) and the depth
        ``z (B, V)``. Differentiable. Points at ``z <= 0`` get meaningless NDC values; callers
        drop them.
    """
    H, W = _check_size(image_size)
    if verts.dim() != 3 or verts.shape[-1] != 3:
        raise ValueError(f"verts must have shape (B, V, 3), got {tuple(verts.shape)}")
    K = _check_K(K, verts.shape[0], verts)
    uvw = torch.einsum("bij,bvj->bvi", K, verts)
    z = verts[..., 2]
    w = uvw[..., 2]
    # Guard the division only; faces touching z <= z_near are dropped by the caller.
    w_safe = torch.where(w.abs() > 1e-12, w, torch.full_like(w, 1e-12))
    u = uvw[..., 0] / w_safe
    v = uvw[..., 1] / w_safe
    x_ndc = (2.0 * u + 1.0) / W - 1.0
    y_ndc = (2.0 * v + 1.0) / H - 1.0
    return torch.stack([x_ndc, y_ndc], dim=-1), z


def crop_intrinsics(K: torch.Tensor, box: torch.Tensor, out_size) -> torch.Tensor:
    """Intrinsics of a crop ``box`` of an image, resized to ``out_size``.

    Args:
        K: ``(..., 3, 3)`` pixel intrinsics of the full image.
        box: ``(..., 4)`` crop ``[x1, y1, x2, y2]`` in continuous pixel coordinates of the full
            image (pixel centres at integers, so the full image is ``[-0.5, W-0.5]``); the crop
            spans ``[x1, x2] x [y1, y2]`` and is resized to ``out_size = (h, w)``.

    Returns:
        ``(..., 3, 3)`` intrinsics of the resized crop (same convention: pixel centres at
        integers). A point projecting to ``(u, v)`` in the image projects to
        ``(u', v') = ((u - x1) * w / (x2 - x1) - 0.5, (v - y1) * h / (y2 - y1) - 0.5)``.
    """
    h, w = _check_size(out_size)
    K = torch.as_tensor(K)
    box = torch.as_tensor(box, dtype=K.dtype, device=K.device)
    x1, y1, x2, y2 = box.unbind(-1)
    sx = w / (x2 - x1)
    sy = h / (y2 - y1)
    zero = torch.zeros_like(sx)
    one = torch.ones_like(sx)
    A = torch.stack([
        torch.stack([sx, zero, -x1 * sx - 0.5], -1),
        torch.stack([zero, sy, -y1 * sy - 0.5], -1),
        torch.stack([zero, zero, one], -1),
    ], -2)
    return A @ K


# ----------------------------------------------------------------------------------------------
# The pair machinery: (triangle, pixel) pairs inside each triangle's grown bounding box.


def _face_pixel_ranges(tri: torch.Tensor, H: int, W: int, r: float):
    """Integer pixel ranges ``[j0, j1] x [i0, i1]`` of pixel centres within ``r`` (NDC) of each
    triangle's bounding box. ``tri (G, 3, 2)`` NDC. Returns ``j0, i0, nj, ni`` (``(G,)`` long)."""
    with torch.no_grad():
        lo = tri.amin(dim=1) - r
        hi = tri.amax(dim=1) + r
        # pixel centre x_j = (2j+1)/W - 1  <=>  j = ((x + 1) W - 1) / 2
        j0 = torch.ceil(((lo[:, 0] + 1.0) * W - 1.0) / 2.0).clamp(0, W)
        j1 = torch.floor(((hi[:, 0] + 1.0) * W - 1.0) / 2.0).clamp(-1, W - 1)
        i0 = torch.ceil(((lo[:, 1] + 1.0) * H - 1.0) / 2.0).clamp(0, H)
        i1 = torch.floor(((hi[:, 1] + 1.0) * H - 1.0) / 2.0).clamp(-1, H - 1)
        j0 = torch.nan_to_num(j0, nan=float(W)).long()
        i0 = torch.nan_to_num(i0, nan=float(H)).long()
        j1 = torch.nan_to_num(j1, nan=-1.0).long()
        i1 = torch.nan_to_num(i1, nan=-1.0).long()
        nj = (j1 - j0 + 1).clamp_min(0)
        ni = (i1 - i0 + 1).clamp_min(0)
    return j0, i0, nj, ni


def _chunks(counts: torch.Tensor, max_pairs: int):
    """Split faces (in order) into consecutive groups of at most ~max_pairs pairs (a single face
    larger than max_pairs forms its own group). Yields ``(start, stop)`` face slices."""
    G = counts.shape[0]
    if G == 0:
        return
    cum = torch.cumsum(counts, 0)
    total = int(cum[-1])
    if total <= max_pairs:
        yield 0, G
        return
    start = 0
    base = 0
    while start < G:
        # last face whose cumulative end stays within base + max_pairs (at least one face)
        stop = int(torch.searchsorted(cum, base + max_pairs, right=True))
        stop = max(stop, start + 1)
        yield start, stop
        base = int(cum[stop - 1])
        start = stop


def _pairs(pix_base, H, W, start, stop, j0, i0, nj, ni, dtype):
    """Enumerate the (face, pixel) pairs of faces ``start:stop``, grouped by face.

    Returns ``lf`` (P,) local face index in ``[0, stop-start)``, ``pix`` (P,) flat pixel index
    into ``(B*H*W)``, and the pixel centres ``px, py`` (P,) in NDC.
    """
    nj_c = nj[start:stop]
    cnt = nj_c * ni[start:stop]
    P = int(cnt.sum())
    dev = nj.device
    lf = torch.repeat_interleave(torch.arange(stop - start, device=dev), cnt, output_size=P)
    first = torch.cumsum(cnt, 0) - cnt
    local = torch.arange(P, device=dev) - first.index_select(0, lf)
    w = nj_c.index_select(0, lf)
    di = torch.div(local, w, rounding_mode="floor")
    dj = local - di * w
    jj = j0[start:stop].index_select(0, lf) + dj
    ii = i0[start:stop].index_select(0, lf) + di
    pix = pix_base[start:stop].index_select(0, lf) + ii * W + jj
    px = jj.to(dtype).mul_(2.0 / W).add_(1.0 / W - 1.0)
    py = ii.to(dtype).mul_(2.0 / H).add_(1.0 / H - 1.0)
    return lf, pix, px, py


def _edge_data(tri: torch.Tensor):
    """Per-face edge data, each ``(3, G)`` contiguous (row k = edge from vertex k to k+1):
    start point ``ax, ay``, edge vector ``ex, ey`` and ``1 / |e|^2``."""
    a = tri.permute(1, 2, 0)                       # (3, 2, G)
    b = a.roll(-1, dims=0)
    e = b - a
    ax, ay = a[:, 0].contiguous(), a[:, 1].contiguous()
    ex, ey = e[:, 0].contiguous(), e[:, 1].contiguous()
    inv = 1.0 / (ex * ex + ey * ey).clamp_min(torch.finfo(tri.dtype).tiny)
    return ax, ay, ex, ey, inv


def _pair_geometry(edges, lf, px, py, with_edges: bool = False):
    """Signed squared distance quantities for each (face, pixel) pair.

    ``edges`` from :func:`_edge_data` for the chunk's faces, ``lf (P,)`` local face index,
    ``px, py (P,)`` pixel centres (NDC). Returns ``d2 (P,)``, the squared distance to the nearest
    edge, and ``inside (P,)`` (bool, centre strictly inside the triangle, either winding). With
    ``with_edges`` also a list over the 3 edges of ``(t, dx, dy, d2_k)``: the clamped projection
    parameter on edge k and ``p - q`` with ``q = a + t (b - a)`` the nearest point of that edge.
    1-D tensors throughout (faster than broadcasting ``(P, 3)`` against ``(P, 1)`` on CPU).
    """
    ax, ay, ex, ey, inv = edges
    d2 = pos = neg = None
    per_edge = []
    for k in range(3):
        exk = ex[k].index_select(0, lf)
        eyk = ey[k].index_select(0, lf)
        wx = px - ax[k].index_select(0, lf)
        wy = py - ay[k].index_select(0, lf)
        t = (wx * exk).addcmul_(wy, eyk).mul_(inv[k].index_select(0, lf)).clamp_(0.0, 1.0)
        dx = wx.addcmul(t, exk, value=-1.0)
        dy = wy.addcmul(t, eyk, value=-1.0)
        d2k = (dx * dx).addcmul_(dy, dy)
        cross = (exk * wy).addcmul_(eyk, wx, value=-1.0)
        if k == 0:
            d2, pos, neg = d2k, cross > 0, cross < 0
        else:
            d2 = torch.minimum(d2, d2k)
            pos &= cross > 0
            neg &= cross < 0
        if with_edges:
            per_edge.append((t, dx, dy, d2k))
    return d2, pos | neg, per_edge


def _prepare(v2d, faces, face_ok, H, W, r):
    """Flatten the valid faces of the batch. Returns the per-valid-face data used by both passes."""
    B, V, _ = v2d.shape
    F = faces.shape[0]
    ok = face_ok.reshape(-1)
    gidx = torch.nonzero(ok, as_tuple=False)[:, 0]          # valid (b, f) flat ids
    b_of = torch.div(gidx, F, rounding_mode="floor")
    f_of = gidx - b_of * F
    vid = faces[f_of] + (b_of * V)[:, None]                    # (G, 3) global vertex ids
    tri = v2d.reshape(B * V, 2)[vid]                           # (G, 3, 2)
    j0, i0, nj, ni = _face_pixel_ranges(tri, H, W, r)
    keep = (nj * ni) > 0
    if not bool(keep.all()):
        vid, tri, b_of = vid[keep], tri[keep], b_of[keep]
        j0, i0, nj, ni = j0[keep], i0[keep], nj[keep], ni[keep]
    pix_base = b_of * (H * W)
    return vid, tri, pix_base, j0, i0, nj, ni


class _SoftSilhouette(torch.autograd.Function):
    """``A = 1 - prod(1 - D)`` over culled pairs; recomputes the pairs in backward."""

    @staticmethod
    def forward(ctx, v2d, faces, face_ok, H, W, sigma, r, max_pairs):
        B = v2d.shape[0]
        dtype = v2d.dtype
        vid, tri, pix_base, j0, i0, nj, ni = _prepare(v2d.detach(), faces, face_ok, H, W, r)
        r2 = r * r
        logq = torch.zeros(B * H * W, dtype=dtype, device=v2d.device)  # sum_f log(1 - D_f)
        for s, e in _chunks(nj * ni, max_pairs):
            lf, pix, px, py = _pairs(pix_base, H, W, s, e, j0, i0, nj, ni, dtype)
            d2, inside, _ = _pair_geometry(_edge_data(tri[s:e]), lf, px, py)
            drop = (~inside) & (d2 >= r2)
            # log(1 - sigmoid(z)) = -softplus(z), z = +-d2 / sigma
            z = torch.where(inside, d2, -d2).mul_(1.0 / sigma)
            contrib = torch.nn.functional.softplus(z).neg_().masked_fill_(drop, 0.0)
            logq.index_add_(0, pix, contrib)
        A = -torch.expm1(logq)
        ctx.save_for_backward(v2d, faces, face_ok, A)
        ctx.params = (H, W, sigma, r, max_pairs)
        return A.view(B, H, W)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gA):
        v2d, faces, face_ok, A = ctx.saved_tensors
        H, W, sigma, r, max_pairs = ctx.params
        if not ctx.needs_input_grad[0]:
            return (None,) * 8
        B, V, _ = v2d.shape
        dtype = v2d.dtype
        grad_x = torch.zeros(B * V, dtype=dtype, device=v2d.device)
        grad_y = torch.zeros_like(grad_x)
        vid, tri, pix_base, j0, i0, nj, ni = _prepare(v2d, faces, face_ok, H, W, r)
        # A = 1 - exp(logq)  =>  dA/dlogq = A - 1
        g_logq = gA.reshape(-1).to(dtype) * (A - 1.0)
        r2 = r * r
        for s, e in _chunks(nj * ni, max_pairs):
            lf, pix, px, py = _pairs(pix_base, H, W, s, e, j0, i0, nj, ni, dtype)
            d2, inside, per_edge = _pair_geometry(_edge_data(tri[s:e]), lf, px, py, True)
            drop = (~inside) & (d2 >= r2)
            sgn = inside.to(dtype).mul_(2.0).sub_(1.0)
            # contrib = -softplus(sgn d2 / sigma):  dcontrib/dd2 = -sigmoid(z) sgn / sigma
            g_d2 = torch.sigmoid(sgn * d2 * (1.0 / sigma)).mul_(sgn).mul_(-1.0 / sigma)
            g_d2.mul_(g_logq.index_select(0, pix)).masked_fill_(drop, 0.0)
            # Only the nearest edge carries the gradient (first one on ties). On edge k,
            # d2 = |p - q|^2 with q = a + t (b - a):  dd2/da = -2 (p - q)(1 - t),
            # dd2/db = -2 (p - q) t  (t is optimal or clamped, so dt terms vanish).
            gv = [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]   # per-pair grads of the 3 vertices
            taken = None
            for k, (t, dx, dy, d2k) in enumerate(per_edge):
                sel = d2k == d2
                if taken is None:
                    taken = sel
                else:
                    sel = sel & ~taken
                    taken = taken | sel
                g = g_d2 * sel.to(dtype) * -2.0
                gx, gy = g * dx, g * dy
                gtx, gty = gx * t, gy * t
                k1 = (k + 1) % 3
                gv[k][0] = gv[k][0] + (gx - gtx)
                gv[k][1] = gv[k][1] + (gy - gty)
                gv[k1][0] = gv[k1][0] + gtx
                gv[k1][1] = gv[k1][1] + gty
            vids = vid[s:e]
            for j in range(3):
                idx = vids[:, j].contiguous().index_select(0, lf)
                grad_x.index_add_(0, idx, gv[j][0])
                grad_y.index_add_(0, idx, gv[j][1])
        return (torch.stack([grad_x, grad_y], dim=-1).view(B, V, 2),) + (None,) * 7


def soft_silhouette(
    verts: torch.Tensor,
    faces: torch.Tensor,
    K: torch.Tensor,
    image_size,
    sigma: float = 1e-4,
    *,
    eps: float = 1e-8,
    z_near: float = 1e-4,
    max_pairs: int = 1 << 22,
) -> torch.Tensor:
    """Render the soft silhouettes of a batch of meshes sharing one triangle list.

    Args:
        verts: ``(B, V, 3)`` vertices in the camera frame (pose already applied), float32 or
            float64; gradients flow to them.
        faces: ``(F, 3)`` long vertex indices (shared by the batch).
        K: ``(3, 3)`` or ``(B, 3, 3)`` pixel intrinsics of the image to render.
        image_size: ``(H, W)``.
        sigma: softness, in squared NDC units (``1e-4`` is about a 0.3 px edge at 64x64).
        eps: truncation: an outside triangle contributes nothing where its ``D < eps``.
        z_near: triangles with a vertex at ``z <= z_near`` are dropped.
        max_pairs: bound on the (triangle, pixel) pairs processed at once (memory bound).

    Returns:
        ``(B, H, W)`` coverage probability in ``[0, 1]``, same dtype as ``verts``; differentiable
        (first order) with respect to ``verts``.

    Convention: see the module docstring (OpenCV camera, pixel centres at integers, NDC spanning
    ``[-1, 1]`` along each image axis).
    """
    if not torch.is_tensor(verts) or verts.dim() != 3 or verts.shape[-1] != 3:
        shape = tuple(verts.shape) if torch.is_tensor(verts) else type(verts).__name__
        raise ValueError(f"verts must be a (B, V, 3) tensor, got {shape}")
    if not verts.is_floating_point():
        raise ValueError(f"verts must be floating point, got {verts.dtype}")
    faces = torch.as_tensor(faces, device=verts.device)
    if faces.dim() != 2 or faces.shape[-1] != 3:
        raise ValueError(f"faces must have shape (F, 3), got {tuple(faces.shape)}")
    if faces.dtype not in (torch.int64, torch.int32):
        raise ValueError(f"faces must be an integer (long) tensor, got {faces.dtype}")
    faces = faces.long()
    V = verts.shape[1]
    if faces.numel() and (int(faces.min()) < 0 or int(faces.max()) >= V):
        raise ValueError(f"faces index vertices outside [0, {V})")
    H, W = _check_size(image_size)
    if int(max_pairs) < 1:
        raise ValueError(f"max_pairs must be >= 1, got {max_pairs}")
    r = culling_radius(float(sigma), float(eps))
    v2d, z = project_to_ndc(verts, K, (H, W))
    with torch.no_grad():
        face_ok = (z[:, faces] > z_near).all(dim=-1)                          # (B, F)
        face_ok &= torch.isfinite(v2d[:, faces]).all(dim=-1).all(dim=-1)
    return _SoftSilhouette.apply(v2d, faces, face_ok, H, W, float(sigma), r, int(max_pairs))
