"""Input validation shared by every public function of :mod:`metrics`.

All checks raise :class:`ValueError` with a message that names the argument and says what is
wrong, so that callers (the harness, the CLI) can turn them into one-line user errors.
"""
from __future__ import annotations

import numpy as np

#: Tolerance on ``||R^T R - I||_max`` and ``|det R - 1|`` for a matrix to count as a rotation.
ROTATION_TOL = 1e-4


def as_float_array(x, name: str, trailing: tuple[int, ...]) -> np.ndarray:
    """Convert ``x`` to a float64 array whose last dims are ``trailing``; reject non-finite values.

    Args:
        x: array-like.
        name: argument name used in error messages.
        trailing: required trailing shape, e.g. ``(3, 3)`` or ``(3,)``.

    Returns:
        ``np.ndarray`` of dtype float64 with shape ``(..., *trailing)``.
    """
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: cannot convert to a float array ({exc})") from None
    k = len(trailing)
    if a.ndim < k or tuple(a.shape[a.ndim - k:]) != tuple(trailing):
        want = "(..., " + ", ".join(map(str, trailing)) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {tuple(a.shape)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: contains NaN or inf")
    return a


def check_rotation(R, name: str = "R", tol: float = ROTATION_TOL) -> np.ndarray:
    """Return ``R`` as float64 ``(..., 3, 3)`` after checking it is a proper rotation.

    A proper rotation is orthonormal (``R^T R = I``) with ``det R = +1``, both within ``tol``.
    Raises ``ValueError`` naming the first offending matrix otherwise.
    """
    R = as_float_array(R, name, (3, 3))
    if R.size == 0:
        return R
    RtR = np.einsum("...ji,...jk->...ik", R, R)
    orth_err = np.abs(RtR - np.eye(3)).max(axis=(-2, -1))
    det = np.linalg.det(R)
    bad = (orth_err > tol) | (np.abs(det - 1.0) > tol)
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(bad)[0]) if bad.ndim else ()
        where = f" at index {idx}" if idx else ""
        d = float(det[idx]) if bad.ndim else float(det)
        o = float(orth_err[idx]) if bad.ndim else float(orth_err)
        raise ValueError(
            f"{name}: not a rotation matrix{where} (det={d:.6g}, max|R^T R - I|={o:.3g}; "
            f"tolerance {tol:g})"
        )
    return R


def check_size(size, name: str = "size") -> np.ndarray:
    """Return box extents as float64 ``(..., 3)`` after checking they are finite and > 0."""
    s = as_float_array(size, name, (3,))
    if np.any(s <= 0):
        idx = tuple(int(i) for i in np.argwhere(s <= 0)[0])
        raise ValueError(f"{name}: box extents must be positive, got {s[idx[:-1]].tolist()}")
    return s


def check_translation(t, name: str = "t") -> np.ndarray:
    """Return a translation as float64 ``(..., 3)`` after checking it is finite."""
    return as_float_array(t, name, (3,))
