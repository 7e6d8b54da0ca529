"""PointNet encoder of the category prior (paper: Sec. 3.1 "Feature extraction", purple box;
supplementary: "a three-layer PointNet ... of which dimension is 1024").

Shapes: ``(B, M, 3)`` prior vertices -> ``(B, M, C)`` per-vertex features ``f_cate``; the global
prior feature used by the Pose Network is their max over the vertices (:func:`max_pool`).
"""
from __future__ import annotations

import torch
from torch import nn

__all__ = ["PointNetEncoder", "max_pool"]


class PointNetEncoder(nn.Module):
    """Shared per-point MLP (1x1 convolutions with batch norm and ReLU).

    Args:
        channels: output widths of the layers (paper: 64, 128, 1024).
        in_channels: input coordinates per point (3).

    Shapes: ``(B, M, in_channels) -> (B, M, channels[-1])``.
    """

    def __init__(self, channels=(64, 128, 1024), in_channels: int = 3):
        super().__init__()
        layers, c = [], int(in_channels)
        for c_out in channels:
            layers += [nn.Conv1d(c, c_out, 1), nn.BatchNorm1d(c_out), nn.ReLU(inplace=True)]
            c = c_out
        self.mlp = nn.Sequential(*layers)
        self.out_channels = int(channels[-1])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.mlp(x.transpose(1, 2)).transpose(1, 2)


def max_pool(feat: torch.Tensor) -> torch.Tensor:
    """``(B, M, C) -> (B, C)``: max over the points."""
    return feat.max(dim=1).values
