"""Positions of threshold values on a protocol's grids: the one definition used by the stages
(the gate of the matching, the headline columns of the records, the report and the per-video
numbers)."""
from __future__ import annotations

import numpy as np

from posebench.protocols.headline import HEADLINE

__all__ = ["thr_index", "headline_indices"]


def thr_index(grid: np.ndarray, value: float) -> int:
    """The index of ``value`` on the threshold ``grid`` (equal within 1e-12); ``ValueError`` when
    the grid does not hold it."""
    hits = np.nonzero(np.isclose(grid, value, rtol=0, atol=1e-12))[0]
    if len(hits) == 0:
        raise ValueError(f"threshold {value} is not on the protocol's grid")
    return int(hits[0])


def headline_indices(proto) -> dict:
    """``{key: ("iou", i) | ("pose", d * Cm + c)}`` for every headline key
    (:data:`posebench.protocols.headline.HEADLINE`): where its threshold is on ``proto``'s IoU
    grid, or on its flattened (degree, cm) grid (row-major, as the pose matches are stored)."""
    D, Cm = proto.degree_thresholds, proto.cm_thresholds
    out = {}
    for key, spec in HEADLINE.items():
        if spec[0] == "iou":
            out[key] = ("iou", thr_index(proto.iou_thresholds, spec[1]))
        else:
            out[key] = ("pose", thr_index(D, spec[1]) * len(Cm) + thr_index(Cm, spec[2]))
    return out
