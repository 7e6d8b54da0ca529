"""A content hash of the scored predictions, for leaderboards (no I/O).

The fingerprint depends only on *what* was predicted, not on how it was stored: rows are
serialised one per line (image id, category, score, R, t, size, with ``repr`` floats, so every bit
counts), sorted, and hashed with SHA-256. Splitting the rows over several files, reordering rows
or columns, or converting between formats that keep the floats does not change it; changing any
value does.
"""
from __future__ import annotations

import hashlib

import numpy as np


def predictions_fingerprint(pred) -> str:
    """SHA-256 hex digest of a :class:`~posebench.records.BoxTable` of predictions.

    Args:
        pred: the predictions (``image_id``, ``category``, ``score``, ``R (N, 3, 3)``,
            ``t (N, 3)``, ``size (N, 3)`` are hashed; provenance and timing are not).

    Returns:
        ``"sha256:<64 hex digits>"``.
    """
    n = len(pred)
    nums = np.concatenate([pred.score.reshape(n, 1), pred.R.reshape(n, 9), pred.t.reshape(n, 3),
                           pred.size.reshape(n, 3)], axis=1) if n else np.zeros((0, 16))
    lines = sorted(
        f"{pred.image_id[i]}\t{pred.category[i]}\t" + " ".join(map(repr, nums[i].tolist()))
        for i in range(n)
    )
    h = hashlib.sha256()
    for line in lines:
        h.update(line.encode("utf-8"))
        h.update(b"\n")
    return "sha256:" + h.hexdigest()
