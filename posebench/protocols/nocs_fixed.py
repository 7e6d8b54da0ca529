"""Protocol ``nocs-fixed``: the NOCS evaluation with the ``axis=1`` IoU fix.

Identical to ``nocs`` except the legacy "IoU" is the IoU of the camera-frame axis-aligned boxes
of the transformed corners (SSC-6D, CATRE, the Wild6D evaluation script). See
:mod:`posebench.protocols._legacy` and ``docs/protocols.md``.
"""
from posebench.protocols.base import GATED
from posebench.protocols._legacy import LEGACY_THRESHOLD_RULE, LEGACY_TIE_RULE, LegacyProtocol

PROTOCOL = LegacyProtocol(
    name="nocs-fixed",
    version="1.0",
    description="NOCS evaluation with the axis-1 IoU fix (SSC-6D, CATRE, Wild6D), "
                "bit-compatible",
    gating=GATED,
    threshold_rule=LEGACY_THRESHOLD_RULE,
    tie_rule=LEGACY_TIE_RULE,
    axis=1,
)
