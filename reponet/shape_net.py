"""Shape Network: the implicit deformation function (paper: Sec. 3.1 "Shape Network", Eq. 2, and
the supplementary "Architecture Details").

``Phi_deform([f_cate^i, maxpool(f_rgbd), m^i]) = m_delta^i`` for every prior vertex ``m^i``: an MLP
with widths (512, 256, 3) over the prior vertex feature, the max-pooled point feature and the
vertex position (the *implicit* input; ``implicit=False`` drops it). The deformed shape is
``M_deform = M + M_delta`` in the prior's frame (NOCS-normalised object frame).

The last layer's initial weights are scaled down (``init_scale``) so that training starts from
(almost) the undeformed prior while every parameter still receives gradients.

Shapes: ``f_cate (B, M, C_prior)``, ``g_rgbd (B, C_rgbd)``, ``verts (B, M, 3)`` -> ``(B, M, 3)``.
"""
from __future__ import annotations

import torch
from torch import nn

from reponet.mlp import PointMLP

__all__ = ["ImplicitDeformation"]


class ImplicitDeformation(nn.Module):
    """The implicit deformation function ``Phi_deform`` (Eq. 2); returns the offsets ``M_delta``."""

    def __init__(self, prior_channels: int, rgbd_channels: int, hidden=(512, 256), implicit: bool = True,
                 init_scale: float = 0.01):
        super().__init__()
        self.implicit = bool(implicit)
        c_in = prior_channels + rgbd_channels + (3 if implicit else 0)
        self.mlp = PointMLP(c_in, hidden, 3, out_scale=init_scale)

    def forward(self, f_cate: torch.Tensor, g_rgbd: torch.Tensor, verts: torch.Tensor) -> torch.Tensor:
        B, M, _ = f_cate.shape
        parts = [f_cate, g_rgbd.unsqueeze(1).expand(B, M, g_rgbd.shape[-1])]
        if self.implicit:
            parts.append(verts)
        return self.mlp(torch.cat(parts, dim=-1))
