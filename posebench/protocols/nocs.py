"""Protocol ``nocs``: bit-compatible with the NOCS / Shape-Prior (SPD) evaluation.

The ``axis=0`` legacy "IoU" (max/min over the x, y, z of each corner: not a volume), 20-step
symmetric maximisation, float32 IoU matrix, strict IoU threshold, IoU-0.1 gating for pose,
greedy matching, VOC AP with float32 recall, the SPD threshold grids. This is what most
published REAL275 / CAMERA25 numbers used. See :mod:`posebench.protocols._legacy` and
``docs/protocols.md``.
"""
from posebench.protocols.base import GATED
from posebench.protocols._legacy import LEGACY_THRESHOLD_RULE, LEGACY_TIE_RULE, LegacyProtocol

PROTOCOL = LegacyProtocol(
    name="nocs",
    version="1.0",
    description="NOCS / Shape-Prior evaluation, bit-compatible (axis-0 legacy IoU, IoU-0.1 "
                "pose gating, float32 recall VOC AP)",
    gating=GATED,
    threshold_rule=LEGACY_THRESHOLD_RULE,
    tie_rule=LEGACY_TIE_RULE,
    axis=0,
)
