"""Slow, readable reference implementations the synth tests compare against, and their own tests.

- :func:`reference_render`: a z-buffer rasteriser with one Python iteration per triangle (no
  culling, no chunking), the obvious way.
- :func:`ray_cast`: first hit of pixel rays by brute-force Moeller-Trumbore against every
  triangle (an algorithm independent of rasterisation).
- :func:`point_mesh_distance`: exact distance from points to a triangle mesh by brute force
  (distance to the plane when the projection falls inside, else to the three edges).
"""
from __future__ import annotations

import numpy as np
import pytest


def reference_render(meshes, poses, K, width, height):
    """``(depth (H, W), instance (H, W))`` by looping over every triangle of every mesh."""
    depth = np.full((height, width), np.inf)
    inst = np.full((height, width), -1)
    for i, (mesh, (R, t)) in enumerate(zip(meshes, poses)):
        V = np.asarray(mesh.vertices) @ np.asarray(R).T + np.asarray(t)
        for face in np.asarray(mesh.faces):
            P = V[face]
            if np.any(P[:, 2] <= 1e-3):
                continue
            u = K[0, 0] * P[:, 0] / P[:, 2] + K[0, 2]
            v = K[1, 1] * P[:, 1] / P[:, 2] + K[1, 2]
            j0, j1 = max(int(np.ceil(u.min())), 0), min(int(np.floor(u.max())), width - 1)
            i0, i1 = max(int(np.ceil(v.min())), 0), min(int(np.floor(v.max())), height - 1)
            if j1 < j0 or i1 < i0:
                continue
            area = (u[1] - u[0]) * (v[2] - v[0]) - (v[1] - v[0]) * (u[2] - u[0])
            if area == 0:
                continue
            jj, ii = np.meshgrid(np.arange(j0, j1 + 1), np.arange(i0, i1 + 1))
            b0 = ((u[1] - jj) * (v[2] - ii) - (v[1] - ii) * (u[2] - jj)) / area
            b1 = ((u[2] - jj) * (v[0] - ii) - (v[2] - ii) * (u[0] - jj)) / area
            b2 = 1.0 - b0 - b1
            inside = (b0 >= -1e-10) & (b1 >= -1e-10) & (b2 >= -1e-10)
            z = 1.0 / (b0 / P[0, 2] + b1 / P[1, 2] + b2 / P[2, 2])
            sub_d = depth[i0:i1 + 1, j0:j1 + 1]
            sub_i = inst[i0:i1 + 1, j0:j1 + 1]
            closer = inside & (z < sub_d)
            sub_d[closer] = z[closer]
            sub_i[closer] = i
    depth[~np.isfinite(depth)] = 0.0
    return depth, inst


def ray_cast(meshes, poses, K, pixels):
    """``(depth (N,), instance (N,))`` of the first surface hit by the rays of ``pixels (N, 2)``
    given as ``(row, column)``; depth 0 and instance -1 where nothing is hit."""
    tris, ids = [], []
    for i, (mesh, (R, t)) in enumerate(zip(meshes, poses)):
        V = np.asarray(mesh.vertices) @ np.asarray(R).T + np.asarray(t)
        tris.append(V[np.asarray(mesh.faces)])
        ids.append(np.full(len(mesh.faces), i))
    T = np.concatenate(tris)
    ids = np.concatenate(ids)
    Kinv = np.linalg.inv(K)
    out_d, out_i = [], []
    a, e1, e2 = T[:, 0], T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
    for (r, c) in pixels:
        d = Kinv @ np.array([c, r, 1.0])          # z component 1: ray parameter = depth
        p = np.cross(d[None, :], e2)
        det = np.einsum("ij,ij->i", e1, p)
        ok = np.abs(det) > 1e-18
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = -a                                     # ray origin is the camera centre (0, 0, 0)
        uu = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, e1)
        vv = (q @ d) * inv
        tt = np.einsum("ij,ij->i", e2, q) * inv
        hit = ok & (uu >= -1e-9) & (vv >= -1e-9) & (uu + vv <= 1 + 1e-9) & (tt > 1e-3)
        if hit.any():
            k = np.flatnonzero(hit)[np.argmin(tt[hit])]
            out_d.append(tt[k])
            out_i.append(ids[k])
        else:
            out_d.append(0.0)
            out_i.append(-1)
    return np.asarray(out_d), np.asarray(out_i)


def _point_segment(p, a, b):
    ab = b - a
    t = np.clip(np.einsum("...j,...j->...", p - a, ab) / np.maximum(
        np.einsum("...j,...j->...", ab, ab), 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def point_mesh_distance(points, vertices, faces):
    """``(N,)`` exact Euclidean distance of each point to the closest triangle (brute force)."""
    P = np.asarray(points, dtype=np.float64)[:, None, :]          # (N, 1, 3)
    T = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]  # (F, 3, 3)
    a, b, c = T[None, :, 0], T[None, :, 1], T[None, :, 2]
    n = np.cross(b - a, c - a)
    n = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)
    dist_plane = np.einsum("nfj,nfj->nf", P - a, np.broadcast_to(n, (P.shape[0],) + n.shape[1:]))
    proj = P - dist_plane[..., None] * n
    # inside: the projection is on the inner side of all three edges
    s0 = np.einsum("nfj,nfj->nf", np.cross(b - a, proj - a), np.broadcast_to(n, proj.shape))
    s1 = np.einsum("nfj,nfj->nf", np.cross(c - b, proj - b), np.broadcast_to(n, proj.shape))
    s2 = np.einsum("nfj,nfj->nf", np.cross(a - c, proj - c), np.broadcast_to(n, proj.shape))
    inside = (s0 >= 0) & (s1 >= 0) & (s2 >= 0)
    edges = np.minimum(np.minimum(_point_segment(P, a, b), _point_segment(P, b, c)),
                       _point_segment(P, c, a))
    d = np.where(inside, np.abs(dist_plane), edges)
    return d.min(axis=1)


# ----------------------------------------------------------------------------------------------
# The references themselves, against closed forms
# ----------------------------------------------------------------------------------------------

def _unit_box():
    import trimesh

    return trimesh.creation.box(extents=(1.0, 1.0, 1.0))


def test_point_mesh_distance_closed_form_on_a_cube():
    box = _unit_box()
    pts = np.array([[0.0, 0.0, 2.0],     # above a face: 1.5
                    [1.5, 1.5, 0.0],     # beside an edge: sqrt(2)
                    [1.5, 1.5, 1.5],     # beyond a corner: sqrt(3)
                    [0.0, 0.0, 0.0],     # centre: 0.5 to every face
                    [0.5, 0.1, -0.2]])   # on a face
    want = np.array([1.5, np.sqrt(2.0), np.sqrt(3.0), 0.5, 0.0])
    np.testing.assert_allclose(point_mesh_distance(pts, box.vertices, box.faces), want, atol=1e-12)


def test_ray_cast_and_reference_render_see_a_cube_face_at_its_depth():
    box = _unit_box()
    K = np.array([[50.0, 0, 20.0], [0, 50.0, 15.0], [0, 0, 1]])
    poses = [(np.eye(3), np.array([0.0, 0.0, 5.0]))]     # front face at z = 4.5
    d, inst = reference_render([box], poses, K, 40, 30)
    # the face covers |u - 20| <= 50 * 0.5 / 4.5 = 5.56 px
    assert inst[15, 20] == 0 and inst[15, 25] == 0 and inst[15, 26] == -1
    np.testing.assert_allclose(d[inst == 0], 4.5, rtol=1e-12)
    rd, ri = ray_cast([box], poses, K, [(15, 20), (15, 30), (10, 17)])
    np.testing.assert_allclose(rd, [4.5, 0.0, 4.5], rtol=1e-12)
    assert list(ri) == [0, -1, 0]


@pytest.mark.parametrize("z", [0.7, 2.0])
def test_reference_render_matches_ray_cast_on_a_tilted_box(z):
    from scipy.spatial.transform import Rotation

    box = _unit_box()
    box.apply_scale(0.2)
    R = Rotation.from_euler("xyz", [30, 40, 10], degrees=True).as_matrix()
    K = np.array([[60.0, 0, 24.0], [0, 60.0, 18.0], [0, 0, 1]])
    d, inst = reference_render([box], [(R, [0.01, -0.02, z])], K, 48, 36)
    pix = [(r, c) for r in range(0, 36, 3) for c in range(0, 48, 3)]
    rd, ri = ray_cast([box], [(R, [0.01, -0.02, z])], K, pix)
    got_d = np.array([d[r, c] for r, c in pix])
    got_i = np.array([inst[r, c] for r, c in pix])
    both = (ri == 0) & (got_i == 0)
    assert both.sum() > 5 and (ri != got_i).sum() <= 2      # silhouette pixels may differ
    np.testing.assert_allclose(got_d[both], rd[both], rtol=1e-9)
