"""Pose Network: the implicit NOCS function and the pose heads.

Paper: Sec. 3.1 "Pose Network", Eq. (1) (implicit NOCS function), Eq. (3) (translation from the
image-plane centre and the depth) and the supplementary "Architecture Details":

* ``Phi_nocs([f_rgbd^i, maxpool(f_cate), p^i]) = p_nocs^i``: an MLP with widths (512, 256, 3) over
  the point feature, the max-pooled prior feature and the point position (the *implicit* input;
  the ablation switch ``implicit=False`` drops it).
* Three parallel heads over ``f_pose = [f_rgbd, p_nocs]`` (the ablation switch
  ``nocs_to_pose=False`` drops ``p_nocs``) with widths (512, 256, 4), (512, 256, 3), (512, 256, 1):
  a quaternion, the translation as an image-plane centre offset and a depth, and the scale.

Head parameterisation (this implementation; the paper gives only the output sizes): the first two
layers are per-point (1x1 convolutions), the per-point features are max-pooled, and the last layer
maps the pooled feature to the outputs. With ``c`` and ``(w, h)`` the centre and size of the
detection box, ``z_ref`` the mean depth of the observed points and ``s_ref`` their spread
(:func:`reference_scale`):

* rotation: a quaternion ``(w, x, y, z)`` (scalar first), normalised;
* centre: ``o = c + (d_x w, d_y h)`` (``(d_x, d_y)`` is the box-normalised offset, Eq. (3)'s
  approximation ``o ~ c`` is the zero offset), depth ``t_z = z_ref + s_ref d_z``, and
  ``T = t_z K^-1 [o_x, o_y, 1]^T`` (Eq. 3);
* scale: ``S = s_ref exp(d_s)``, the NOCS scale (diagonal of the tight box), so that
  ``x_obj = S (p_nocs - 0.5)``.

Convention: quaternions scalar-first ``(w, x, y, z)``; ``K`` pinhole pixel intrinsics (upper
triangular, ``K[2, 2] = 1``); boxes ``[x1, y1, x2, y2]`` in pixels of the original image.
"""
from __future__ import annotations

import math

import torch
from torch import nn

from reponet.mlp import PointMLP

__all__ = [
    "ImplicitNOCS",
    "PoseHead",
    "PoseHeads",
    "quaternion_to_matrix",
    "matrix_to_quaternion",
    "reference_depth",
    "reference_scale",
    "box_center_size",
    "backproject_center",
    "project_center",
    "assemble_pose",
]


class ImplicitNOCS(nn.Module):
    """The implicit NOCS function ``Phi_nocs`` (Eq. 1).

    Shapes: ``f_rgbd (B, N, C_rgbd)``, ``g_prior (B, C_prior)``, ``xyz (B, N, 3)`` (normalised
    point coordinates; ignored unless ``implicit``) -> ``(B, N, 3)`` NOCS coordinates.
    """

    def __init__(self, rgbd_channels: int, prior_channels: int, hidden=(512, 256), implicit: bool = True):
        super().__init__()
        self.implicit = bool(implicit)
        c_in = rgbd_channels + prior_channels + (3 if implicit else 0)
        self.mlp = PointMLP(c_in, hidden, 3, out_bias=0.5)

    def forward(self, f_rgbd: torch.Tensor, g_prior: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
        B, N, _ = f_rgbd.shape
        parts = [f_rgbd, g_prior.unsqueeze(1).expand(B, N, g_prior.shape[-1])]
        if self.implicit:
            parts.append(xyz)
        return self.mlp(torch.cat(parts, dim=-1))


class PoseHead(nn.Module):
    """Two per-point layers, max over points, one linear layer: ``(B, N, c_in) -> (B, c_out)``."""

    def __init__(self, c_in: int, hidden=(512, 256), c_out: int = 4, out_scale: float = 1.0, out_bias=0.0):
        super().__init__()
        layers, c = [], int(c_in)
        for h in hidden:
            layers += [nn.Conv1d(c, h, 1), nn.ReLU(inplace=True)]
            c = h
        self.point = nn.Sequential(*layers)
        self.out = nn.Linear(c, c_out)
        with torch.no_grad():
            self.out.weight.mul_(out_scale)
            self.out.bias.copy_(torch.as_tensor(out_bias, dtype=self.out.bias.dtype).expand(c_out))

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        return self.out(self.point(f.transpose(1, 2)).max(dim=2).values)


class PoseHeads(nn.Module):
    """The three parallel pose heads over ``f_pose``.

    Returns a dict: ``quat (B, 4)`` unit quaternion, ``center_offset (B, 2)`` box-normalised
    offset ``(d_x, d_y)``, ``depth_offset (B,)`` ``d_z``, ``log_scale (B,)`` ``d_s``.
    """

    def __init__(self, c_in: int, hidden=(512, 256)):
        super().__init__()
        self.rot = PoseHead(c_in, hidden, 4, out_scale=0.1, out_bias=(1.0, 0.0, 0.0, 0.0))
        self.trans = PoseHead(c_in, hidden, 3, out_scale=0.1)
        self.scale = PoseHead(c_in, hidden, 1, out_scale=0.1)

    def forward(self, f_pose: torch.Tensor) -> dict:
        q = self.rot(f_pose)
        q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-8)
        t = self.trans(f_pose)
        return {
            "quat": q,
            "center_offset": t[:, :2],
            "depth_offset": t[:, 2],
            "log_scale": self.scale(f_pose)[:, 0],
        }


def quaternion_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Rotation matrices ``(..., 3, 3)`` of quaternions ``(..., 4)`` (``w, x, y, z``; normalised here)."""
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], dim=-1).view(q.shape[:-1] + (3, 3))


def matrix_to_quaternion(R: torch.Tensor) -> torch.Tensor:
    """Unit quaternions ``(..., 4)`` (``w, x, y, z``, ``w >= 0``) of rotation matrices ``(..., 3, 3)``
    (Shepperd's method: the largest of the four squared components is taken from the diagonal)."""
    m = R
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cand = torch.stack([
        torch.stack([1 + tr, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
        torch.stack([m[..., 2, 1] - m[..., 1, 2], 1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2], m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
        torch.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0], 1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2], m[..., 1, 2] + m[..., 2, 1]], -1),
        torch.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2]], -1),
    ], dim=-2)                                                     # (..., 4 candidates, 4)
    diag = torch.stack([1 + tr, 1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
                        1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
                        1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2]], -1)
    best = diag.argmax(dim=-1)
    q = cand.gather(-2, best[..., None, None].expand(best.shape + (1, 4)))[..., 0, :]
    q = q / q.norm(dim=-1, keepdim=True)
    return q * torch.where(q[..., :1] < 0, -1.0, 1.0).to(q.dtype)


def reference_depth(points: torch.Tensor) -> torch.Tensor:
    """``z_ref (B,)``: mean depth of the observed points ``(B, N, 3)`` (camera frame)."""
    return points[..., 2].mean(dim=-1)


def reference_scale(points: torch.Tensor) -> torch.Tensor:
    """``s_ref (B,)``: ``2 sqrt(3)`` times the RMS distance of the points ``(B, N, 3)`` to their mean
    (the box diagonal of a full sphere; the heads learn the correction). Clamped to >= 1e-6."""
    c = points - points.mean(dim=1, keepdim=True)
    return (2.0 * math.sqrt(3.0) * c.square().sum(-1).mean(-1).sqrt()).clamp_min(1e-6)


def box_center_size(box: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``box (..., 4)`` ``[x1, y1, x2, y2]`` -> centre ``(..., 2)`` and size ``(..., 2)`` ``(w, h)``."""
    x1, y1, x2, y2 = box.unbind(-1)
    return torch.stack([(x1 + x2) / 2, (y1 + y2) / 2], -1), torch.stack([x2 - x1, y2 - y1], -1)


def _K_parts(K: torch.Tensor, B: int, like: torch.Tensor):
    K = torch.as_tensor(K, dtype=like.dtype, device=like.device)
    if K.shape == (3, 3):
        K = K.expand(B, 3, 3)
    return K[:, 0, 0], K[:, 0, 1], K[:, 0, 2], K[:, 1, 1], K[:, 1, 2]


def backproject_center(o: torch.Tensor, t_z: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Eq. (3): ``T = t_z K^-1 [o_x, o_y, 1]^T``. ``o (B, 2)`` pixels, ``t_z (B,)``, ``K (B, 3, 3)``
    or ``(3, 3)`` (pinhole: upper triangular, ``K[2, 2] = 1``) -> ``(B, 3)``."""
    fx, s, cx, fy, cy = _K_parts(K, o.shape[0], o)
    y = (o[:, 1] - cy) / fy
    x = (o[:, 0] - cx - s * y) / fx
    return t_z[:, None] * torch.stack([x, y, torch.ones_like(x)], -1)


def project_center(T: torch.Tensor, K: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Inverse of :func:`backproject_center`: ``T (B, 3)`` -> ``o (B, 2)`` pixels and ``t_z (B,)``."""
    fx, s, cx, fy, cy = _K_parts(K, T.shape[0], T)
    x, y, z = T.unbind(-1)
    return torch.stack([(fx * x + s * y) / z + cx, fy * y / z + cy], -1), z


def assemble_pose(heads: dict, box: torch.Tensor, K: torch.Tensor, z_ref: torch.Tensor, s_ref: torch.Tensor) -> dict:
    """Turn the heads' raw outputs into ``R (B, 3, 3)``, ``center (B, 2)`` (pixels), ``t_z (B,)``,
    ``T (B, 3)`` and ``scale (B,)`` (see the module docstring for the parameterisation)."""
    c, wh = box_center_size(box.to(heads["center_offset"].dtype))
    o = c + heads["center_offset"] * wh
    t_z = z_ref + s_ref * heads["depth_offset"]
    return {
        "R": quaternion_to_matrix(heads["quat"]),
        "center": o,
        "t_z": t_z,
        "T": backproject_center(o, t_z, K),
        "scale": s_ref * torch.exp(heads["log_scale"]),
    }
