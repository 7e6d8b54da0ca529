"""ResNet-18-style image encoder, written here (no torchvision, no downloaded weights).

Paper: "Feature extraction" (Sec. 3.1) and the supplementary "Training Details": the RGB feature
comes from a PSPNet on a ResNet backbone. As in PSPNet (and the DenseFusion / SPD code lineage that
RePoNet builds on), the last two stages trade stride for dilation so that the output stride is 8
(configurable: 8, 16 or 32).

Convention: input ``(B, 3, H, W)`` float RGB in ``[0, 1]``; it is normalised inside with the usual
ImageNet mean / std (fixed buffers), so callers never normalise.
"""
from __future__ import annotations

import torch
from torch import nn

__all__ = ["BasicBlock", "ResNetEncoder", "torchvision_key", "load_torchvision_resnet"]

_MEAN = (0.485, 0.456, 0.406)
_STD = (0.229, 0.224, 0.225)


class BasicBlock(nn.Module):
    """The ResNet basic block: two 3x3 convolutions with batch norm and an identity shortcut
    (a strided 1x1 projection when the shape changes). ``(B, C_in, H, W) -> (B, C_out, H/s, W/s)``."""

    def __init__(self, c_in: int, c_out: int, stride: int = 1, dilation: int = 1, first_dilation: int | None = None):
        super().__init__()
        d1 = dilation if first_dilation is None else first_dilation
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride=stride, padding=d1, dilation=d1, bias=False)
        self.bn1 = nn.BatchNorm2d(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, padding=dilation, dilation=dilation, bias=False)
        self.bn2 = nn.BatchNorm2d(c_out)
        self.relu = nn.ReLU(inplace=True)
        self.down = None
        if stride != 1 or c_in != c_out:
            self.down = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride=stride, bias=False), nn.BatchNorm2d(c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        idt = x if self.down is None else self.down(x)
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return self.relu(y + idt)


class ResNetEncoder(nn.Module):
    """ResNet-18-style encoder with output stride 8, 16 or 32.

    Args:
        widths: channels of the four stages (ResNet-18: 64, 128, 256, 512).
        blocks: basic blocks per stage (ResNet-18: 2, 2, 2, 2).
        output_stride: 32 is the classification ResNet; 16 dilates stage 4 (x2); 8 dilates
            stage 3 (x2) and stage 4 (x4), as PSPNet.

    Shapes: ``(B, 3, H, W) -> (B, widths[-1], H / output_stride, W / output_stride)`` (H, W
    multiples of ``output_stride``).
    """

    def __init__(self, widths=(64, 128, 256, 512), blocks=(2, 2, 2, 2), output_stride: int = 8):
        super().__init__()
        if output_stride not in (8, 16, 32):
            raise ValueError(f"output_stride must be 8, 16 or 32, got {output_stride}")
        self.out_channels = int(widths[-1])
        self.output_stride = int(output_stride)
        self.register_buffer("mean", torch.tensor(_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_STD).view(1, 3, 1, 1), persistent=False)
        w0 = widths[0]
        self.stem = nn.Sequential(
            nn.Conv2d(3, w0, 7, stride=2, padding=3, bias=False),
            nn.BatchNorm2d(w0),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(3, stride=2, padding=1),
        )
        # (stride, dilation) per stage
        plan = {32: [(1, 1), (2, 1), (2, 1), (2, 1)],
                16: [(1, 1), (2, 1), (2, 1), (1, 2)],
                8: [(1, 1), (2, 1), (1, 2), (1, 4)]}[output_stride]
        stages = []
        c_in, prev_dil = w0, 1
        for (stride, dil), c_out, n in zip(plan, widths, blocks):
            layers = [BasicBlock(c_in, c_out, stride=stride, dilation=dil, first_dilation=prev_dil)]
            layers += [BasicBlock(c_out, c_out, dilation=dil) for _ in range(int(n) - 1)]
            stages.append(nn.Sequential(*layers))
            c_in, prev_dil = c_out, dil
        self.layer1, self.layer2, self.layer3, self.layer4 = stages
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        x = (rgb - self.mean) / self.std
        x = self.stem(x)
        x = self.layer1(x)
        x = self.layer2(x)
        x = self.layer3(x)
        return self.layer4(x)


def torchvision_key(key: str) -> str | None:
    """Our :class:`ResNetEncoder` parameter name for a torchvision ``resnet18/34`` state-dict key
    (``conv1`` -> ``stem.0``, ``bn1`` -> ``stem.1``, ``layerK.i.downsample`` -> ``layerK.i.down``,
    block names equal), or ``None`` for the classifier (``fc.*``)."""
    if key.startswith("fc."):
        return None
    if key.startswith("conv1."):
        return "stem.0." + key[len("conv1."):]
    if key.startswith("bn1."):
        return "stem.1." + key[len("bn1."):]
    return key.replace(".downsample.", ".down.")


def load_torchvision_resnet(encoder: ResNetEncoder, path) -> dict:
    """Load a local torchvision-layout ResNet (basic blocks: ``resnet18`` / ``resnet34``) state
    dict into ``encoder`` (its widths and blocks must match; ImageNet weights give 64..512 and
    (2, 2, 2, 2) or (3, 4, 6, 3)). Read with ``torch.load(weights_only=True)``; a checkpoint dict
    holding the weights under ``state_dict`` / ``model`` is accepted. Every encoder tensor must be
    present with its shape; ``fc.*`` is ignored. Returns ``{"loaded": n, "ignored": [keys]}``.

    Raises:
        ValueError: a missing tensor, a shape mismatch or an unknown key (naming it).
    """
    sd = torch.load(str(path), map_location="cpu", weights_only=True)
    if isinstance(sd, dict):
        for k in ("state_dict", "model"):
            if k in sd and isinstance(sd[k], dict):
                sd = sd[k]
                break
    if not isinstance(sd, dict):
        raise ValueError("not a state dict")
    own = encoder.state_dict()
    mapped, ignored = {}, []
    for k, v in sd.items():
        k = k[len("module."):] if k.startswith("module.") else k
        ours = torchvision_key(k)
        if ours is None:
            ignored.append(k)
            continue
        if ours not in own:
            raise ValueError(f"unknown key {k!r} (no {ours!r} in this encoder: widths or blocks differ?)")
        if tuple(v.shape) != tuple(own[ours].shape):
            raise ValueError(f"{k!r}: shape {tuple(v.shape)} in the file, {tuple(own[ours].shape)} here")
        mapped[ours] = v
    missing = [k for k in own if k not in mapped]
    if missing:
        raise ValueError(f"missing {missing[0]!r} (and {len(missing) - 1} more)" if len(missing) > 1
                         else f"missing {missing[0]!r}")
    encoder.load_state_dict(mapped, strict=True)
    return {"loaded": len(mapped), "ignored": ignored}
