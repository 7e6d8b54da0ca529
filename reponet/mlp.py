"""Point-wise MLPs shared by the Pose and Shape Networks (1x1 convolutions over points)."""
from __future__ import annotations

import torch
from torch import nn

__all__ = ["PointMLP"]


class PointMLP(nn.Module):
    """Shared MLP over points: hidden layers with ReLU, a linear last layer.

    Args:
        c_in: input channels.
        hidden: hidden widths (paper: 512, 256).
        c_out: output channels (3 for NOCS / offsets).
        out_scale: the last layer's initial weights are multiplied by this (e.g. 0.01 so a
            deformation starts near zero without cutting the gradient path).
        out_bias: initial bias of the last layer (a float or a sequence of ``c_out`` floats).

    Shapes: ``(B, N, c_in) -> (B, N, c_out)``.
    """

    def __init__(self, c_in: int, hidden=(512, 256), c_out: int = 3, out_scale: float = 1.0, out_bias=0.0):
        super().__init__()
        layers, c = [], int(c_in)
        for h in hidden:
            layers += [nn.Conv1d(c, h, 1), nn.ReLU(inplace=True)]
            c = h
        self.hidden = nn.Sequential(*layers)
        self.out = nn.Conv1d(c, c_out, 1)
        with torch.no_grad():
            self.out.weight.mul_(out_scale)
            self.out.bias.copy_(torch.as_tensor(out_bias, dtype=self.out.bias.dtype).expand(c_out))
        self.c_in = int(c_in)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.hidden(x.transpose(1, 2))).transpose(1, 2)
