"""Hypothesis strategies (and their slow readable helpers) shared by the geometry tests.

``rotations``: uniformly-ish spread 3x3 rotation matrices, drawn as quaternions with components in
[-1, 1] (norm > 0.2, so the normalisation is well conditioned) mapped by :func:`quat_to_matrix`
(written out, independent of scipy and of the code under test).
"""
from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

__all__ = ["quat_to_matrix", "quats", "rotations"]


def quat_to_matrix(q) -> np.ndarray:
    """``(3, 3)`` rotation matrix of a (not necessarily unit) quaternion ``(w, x, y, z)``."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


#: quaternions ``(w, x, y, z)`` with components in [-1, 1] and norm > 0.2
quats = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 4).filter(
    lambda q: np.linalg.norm(q) > 0.2)
#: ``(3, 3)`` rotation matrices
rotations = quats.map(quat_to_matrix)
