"""What a dataset ground-truth loader returns, and helpers shared by the loaders (the
raise-or-collect :class:`posebench.errors.Collector` is shared by every reader)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from posebench.errors import PosebenchError
from posebench.records import BoxTable


@dataclass
class GroundTruth:
    """Ground truth of one dataset split, as read from its on-disk layout.

    Attributes:
        dataset: dataset name.
        categories: the categories the mean is taken over, in the dataset's order.
        frames: the evaluation frame ids in evaluation order (frames with empty GT included).
        gt: the GT boxes, grouped by frame in ``frames`` order.
        known_frames: ids of frames that the dataset lists but that are *not* evaluation frames
            (e.g. past the end of a Wild6D annotation list); predictions on them are ignored and
            counted as ``pred_ignored_not_eval_frame`` rather than ``pred_ignored_unknown_frame``.
        counts: bookkeeping (see ``docs/format.md``).
        notes: human-readable remarks.
        info: extra description of the source (e.g. the ``synth.json`` content).
    """

    dataset: str
    categories: tuple
    frames: list
    gt: BoxTable
    known_frames: set = field(default_factory=set)
    counts: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    info: dict = field(default_factory=dict)


def as_vector(value, shape, *, file, fld, col) -> np.ndarray | None:
    """``value`` as a float64 array of ``shape``; reports and returns ``None`` otherwise."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        col.add(PosebenchError(f"expected numbers of shape {shape}, got {type(value).__name__}",
                               file=file, field=fld))
        return None
    if a.shape != shape:
        if a.squeeze().shape == shape:  # e.g. (1, 3) or (3, 1) for a 3-vector
            return a.squeeze()
        col.add(PosebenchError(f"expected shape {shape}, got {a.shape}", file=file, field=fld))
        return None
    return a


def group_order(image_ids, frames) -> np.ndarray:
    """Stable permutation that groups rows by frame in the order of ``frames``."""
    pos = {f: i for i, f in enumerate(frames)}
    key = np.fromiter((pos.get(x, len(pos)) for x in image_ids), dtype=np.int64,
                      count=len(image_ids))
    return np.argsort(key, kind="stable")
