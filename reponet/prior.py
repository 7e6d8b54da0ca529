"""Category mean-shape priors in the frame RePoNet works in.

The priors themselves come from :func:`posebench.synth.priors.category_prior` (1024 vertices, NOCS
canonical frame, metric size). RePoNet deforms the prior in the *NOCS-normalised* object frame
(centred on the tight box, unit box diagonal, so that ``NOCS = x + 0.5``); the predicted scale
``S`` then restores metres. :func:`normalise_prior` does the conversion.
"""
from __future__ import annotations

import numpy as np

__all__ = ["normalise_prior", "load_prior"]


def normalise_prior(vertices) -> np.ndarray:
    """``(M, 3)`` vertices -> centred on their tight box and divided by its diagonal (float64)."""
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 4:
        raise ValueError(f"prior vertices must have shape (M >= 4, 3), got {v.shape}")
    lo, hi = v.min(axis=0), v.max(axis=0)
    diag = float(np.linalg.norm(hi - lo))
    if not np.isfinite(diag) or diag <= 0:
        raise ValueError("prior vertices are degenerate (zero or non-finite extent)")
    return (v - (lo + hi) / 2.0) / diag


def load_prior(category: str) -> tuple[np.ndarray, np.ndarray]:
    """The prior of ``category`` as ``(vertices (1024, 3) float64 NOCS-normalised, faces (F, 3) int64)``."""
    from posebench.synth.priors import category_prior

    mesh = category_prior(category)
    return normalise_prior(mesh.vertices), np.asarray(mesh.faces, dtype=np.int64)
