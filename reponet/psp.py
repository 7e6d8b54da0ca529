"""PSPNet head: pyramid pooling over bins (1, 2, 3, 6), then upsampling to full resolution.

Paper: "Feature extraction" (Sec. 3.1): the RGB feature ``f_x`` comes from a PSPNet (Zhao et al.,
CVPR 2017). As in the DenseFusion / SPD lineage the head outputs a per-pixel feature map at the
crop's full resolution (32 channels in the released model), from which the feature of each sampled
point is gathered at its pixel (:func:`gather_pixels`).

Shapes: ``PSPNet: (B, 3, S, S) -> (B, C, S, S)``.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from reponet.backbone import ResNetEncoder

__all__ = ["PyramidPooling", "Upsample2x", "PSPNet", "gather_pixels"]


class PyramidPooling(nn.Module):
    """Pyramid pooling module: average-pool to each ``bin x bin`` grid, reduce to
    ``c_in / len(bins)`` channels (1x1 conv with bias, ReLU), upsample bilinearly back, concatenate
    with the input and fuse with a 3x3 conv (BN, ReLU). ``(B, c_in, h, w) -> (B, c_out, h, w)``.

    The pooled branches have no batch norm (as in the DenseFusion-lineage PSPNet): the 1x1 bin
    holds a single value per channel and image, so batch norm there would fail for a batch of one.
    """

    def __init__(self, c_in: int, c_out: int, bins=(1, 2, 3, 6)):
        super().__init__()
        self.bins = tuple(int(b) for b in bins)
        c_red = max(1, c_in // len(self.bins))
        self.stages = nn.ModuleList(
            nn.Sequential(nn.AdaptiveAvgPool2d(b), nn.Conv2d(c_in, c_red, 1), nn.ReLU(inplace=True))
            for b in self.bins
        )
        self.fuse = nn.Sequential(
            nn.Conv2d(c_in + c_red * len(self.bins), c_out, 3, padding=1, bias=False),
            nn.BatchNorm2d(c_out),
            nn.ReLU(inplace=True),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        pyramid = [x] + [F.interpolate(s(x), size=(h, w), mode="bilinear", align_corners=False)
                         for s in self.stages]
        return self.fuse(torch.cat(pyramid, dim=1))


class Upsample2x(nn.Module):
    """Bilinear x2 upsampling, 3x3 conv, BN, PReLU. ``(B, c_in, h, w) -> (B, c_out, 2h, 2w)``."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.conv = nn.Sequential(nn.Conv2d(c_in, c_out, 3, padding=1, bias=False),
                                  nn.BatchNorm2d(c_out), nn.PReLU())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        return self.conv(F.interpolate(x, size=(2 * h, 2 * w), mode="bilinear", align_corners=False))


class PSPNet(nn.Module):
    """ResNet encoder + pyramid pooling + upsampling to the input resolution + 1x1 projection.

    Args:
        out_channels: channels of the per-pixel feature (32 in the released model).
        widths, blocks, output_stride: the :class:`ResNetEncoder`.
        bins: pyramid bins.
        psp_channels: channels after the pyramid pooling.
        up_channels: channels of the ``log2(output_stride)`` x2 upsampling stages.
        dropout: ``(p_psp, p_up)`` 2-D dropout after the pooling and after the upsampling.

    Shapes: ``(B, 3, S, S)`` RGB in ``[0, 1]`` -> ``(B, out_channels, S, S)``.
    """

    def __init__(self, out_channels=32, widths=(64, 128, 256, 512), blocks=(2, 2, 2, 2),
                 output_stride=8, bins=(1, 2, 3, 6), psp_channels=1024, up_channels=(256, 64, 64),
                 dropout=(0.3, 0.15)):
        super().__init__()
        n_up = {8: 3, 16: 4, 32: 5}[output_stride]
        if len(up_channels) != n_up:
            raise ValueError(f"output_stride {output_stride} needs {n_up} up_channels, got {up_channels}")
        self.encoder = ResNetEncoder(widths, blocks, output_stride)
        self.psp = PyramidPooling(self.encoder.out_channels, psp_channels, bins)
        self.drop1 = nn.Dropout2d(dropout[0]) if dropout[0] > 0 else nn.Identity()
        ups, c = [], psp_channels
        for c_out in up_channels:
            ups.append(Upsample2x(c, c_out))
            c = c_out
        self.up = nn.Sequential(*ups)
        self.drop2 = nn.Dropout2d(dropout[1]) if dropout[1] > 0 else nn.Identity()
        self.final = nn.Conv2d(c, out_channels, 1)
        self.out_channels = int(out_channels)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        x = self.drop1(self.psp(self.encoder(rgb)))
        x = self.drop2(self.up(x))
        return self.final(x)


def gather_pixels(feat: torch.Tensor, choose: torch.Tensor) -> torch.Tensor:
    """Per-point features at their pixels.

    Args:
        feat: ``(B, C, H, W)`` feature map.
        choose: ``(B, N)`` long flat pixel indices ``row * W + col`` into the ``H x W`` crop.

    Returns:
        ``(B, N, C)``.
    """
    B, C, H, W = feat.shape
    if choose.shape[0] != B or choose.dim() != 2:
        raise ValueError(f"choose must have shape ({B}, N), got {tuple(choose.shape)}")
    idx = choose.long().unsqueeze(1).expand(B, C, choose.shape[1])
    return feat.reshape(B, C, H * W).gather(2, idx).transpose(1, 2)
