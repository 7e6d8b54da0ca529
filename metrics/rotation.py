"""Rotation and translation errors between predicted and ground-truth poses.

Convention: poses are ``x_cam = R @ x_obj + t`` (column vectors); ``R`` is object-to-camera.
Every function is batched over leading dimensions, which broadcast: ``R (..., 3, 3)``,
``t (..., 3)``; results have shape ``(...)``. Geometry is float64.

Numerics: angles are computed as ``atan2(sin, cos)`` from an antisymmetric part (a cross
product) and a symmetric part (a dot product / trace), never as ``arccos`` of a trace. This is
exact at 0 (identical inputs give exactly ``0.0``), accurate to ~1e-16 rad near 0 and near 180
degrees, and cannot produce NaN for matrices that are rotations only within the tolerance of
:mod:`metrics._checks` (where the legacy ``arccos((tr - 1) / 2)`` gives NaN or loses half of the
significant digits; see ``docs/metrics.md``).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from metrics._checks import check_rotation, check_translation
from metrics.symmetry import Symmetry, parse

_AXES = {"x": 0, "y": 1, "z": 2}


def _geodesic_rad(R1: np.ndarray, R2: np.ndarray) -> np.ndarray:
    """Unchecked geodesic angle (radians) between validated ``R1, R2 (..., 3, 3)``.

    With ``M = R1^T R2`` (the relative rotation, angle ``theta``):
    ``trace(M) - 1 = 2 cos(theta)`` and the axis vector ``v = (M32 - M23, M13 - M31, M21 - M12)``
    has norm ``2 sin(theta)``. ``v`` equals ``sum_k R2[k, :] x R1[k, :]`` (row-wise cross
    products), so every term is exactly zero when ``R1 == R2``, and the result is exactly
    symmetric in its arguments (swapping them negates ``v`` and leaves the trace unchanged).
    """
    cos2 = np.sum(R1 * R2, axis=(-2, -1)) - 1.0
    v = np.cross(R2, R1, axis=-1).sum(axis=-2)
    sin2 = np.sqrt(np.sum(v * v, axis=-1))
    return np.arctan2(sin2, cos2)


def _vector_angle_rad(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (radians, in [0, pi]) between vectors ``a, b (..., 3)``: atan2(|a x b|, a . b)."""
    c = np.cross(a, b, axis=-1)
    return np.arctan2(np.sqrt(np.sum(c * c, axis=-1)), np.sum(a * b, axis=-1))


def rotmat_geodesic_distance(R1: ArrayLike, R2: ArrayLike) -> np.ndarray:
    """Geodesic distance on SO(3): the angle of the relative rotation ``R1^T R2``, in radians.

    Args:
        R1: ``(..., 3, 3)`` rotation matrices.
        R2: ``(..., 3, 3)`` rotation matrices; leading dimensions broadcast with ``R1``.

    Returns:
        ``(...)`` float64 angles in ``[0, pi]``. Exactly 0 for identical inputs, exactly
        symmetric in its arguments, invariant under ``R -> Q R`` and ``R -> R Q`` applied to both.

    Raises:
        ValueError: non-finite input, wrong shape, or a matrix that is not a proper rotation
            (``metrics._checks.ROTATION_TOL``).

    Convention: ``angle = atan2(|v|, trace(R1^T R2) - 1)`` with ``v`` the axis vector of
    ``R1^T R2`` (see module docstring); no arccos, no clipping, no NaN.
    """
    R1 = check_rotation(R1, "R1")
    R2 = check_rotation(R2, "R2")
    return _geodesic_rad(R1, R2)


def _parse_symmetry(symmetry):
    """Return ``("none", None)``, ``("axis", k)``, ``("axis_flip", k)``, ``("any", None)`` or
    ``("set", S (..., K, 3, 3))``."""
    if symmetry is None:
        return "none", None
    if isinstance(symmetry, str) and symmetry.strip().lower() in ("none", *_AXES):
        key = symmetry.strip().lower()
        return ("none", None) if key == "none" else ("axis", _AXES[key])
    if isinstance(symmetry, (str, Symmetry)):
        try:
            sym = parse(symmetry)
        except ValueError as exc:
            raise ValueError(
                f"symmetry: {exc}; or an array of symmetry rotations of shape (K, 3, 3)"
            ) from None
        if sym.kind == "none":
            return "none", None
        if sym.kind == "any":
            return "any", None
        if sym.kind == "continuous":
            return ("axis_flip" if sym.flip else "axis"), sym.axis
        return "set", np.asarray(sym.rotation_set)
    S = check_rotation(symmetry, "symmetry")
    if S.ndim == 2:
        S = S[None]
    if S.shape[-3] == 0:
        raise ValueError("symmetry: the set of symmetry rotations is empty (shape (0, 3, 3))")
    # The identity is always a symmetry of any object; make the set contain it.
    eye = np.broadcast_to(np.eye(3), S.shape[:-3] + (1, 3, 3))
    return "set", np.concatenate([eye, S], axis=-3)


def rotation_error_deg(R_pred: ArrayLike, R_gt: ArrayLike,
                       symmetry: str | None | ArrayLike = "none") -> np.ndarray:
    """Rotation error between predicted and ground-truth object-to-camera rotations, in degrees.

    Args:
        R_pred: ``(..., 3, 3)`` predicted rotations.
        R_gt: ``(..., 3, 3)`` ground-truth rotations; leading dimensions broadcast with ``R_pred``.
        symmetry: what the object's symmetry forgives.

            * ``"none"`` (or ``None``): the geodesic angle of ``R_pred^T R_gt``.
            * ``"x"``, ``"y"``, ``"z"``: continuous rotational symmetry about that axis of the
              object's own frame (NOCS semantics for bottle, bowl, can: ``"y"``). The error is
              the angle between the axes ``R_pred @ e`` and ``R_gt @ e``; an up/down flip is
              *not* forgiven (it gives 180).
            * an array ``S`` of shape ``(K, 3, 3)`` (or ``(3, 3)``, or ``(..., K, 3, 3)``
              broadcasting with the inputs' leading dimensions): a discrete set of symmetry
              rotations, BOP style: the object is invariant under ``x -> S_k x`` in its own
              frame, so every ``R_gt @ S_k`` is an equally correct ground truth, and the error is
              ``min_k geodesic(R_pred, R_gt @ S_k)``. The identity is always included (it is a
              symmetry of every object), whether or not ``S`` contains it.
            * any other symmetry label of :mod:`metrics.symmetry` (a string such as
              ``"y+flip"``, ``"y:4"``, ``"box"``, or a :class:`metrics.symmetry.Symmetry`):
              ``min_g geodesic(R_pred, R_gt @ g)`` over the label's group. Closed forms:
              ``"a+flip"`` gives ``min(e, 180 - e)`` with ``e`` the error of ``"a"`` (an
              upside-down prediction is forgiven); a discrete label is its rotation set (as
              the array form); ``"any"`` gives 0.

    Returns:
        ``(...)`` float64 errors in degrees, in ``[0, 180]``; exactly 0 for identical inputs.

    Raises:
        ValueError: non-finite input, wrong shapes, non-rotation matrices (in ``R_pred``,
            ``R_gt`` or ``symmetry``), or an unknown symmetry label.

    Convention: ``x_cam = R @ x_obj + t``; the symmetry axis is a column of ``R``. Angles are
    ``atan2(sin, cos)`` forms (module docstring), never ``arccos``.

    Example:
        >>> import numpy as np
        >>> from metrics import rotation_error_deg
        >>> def rot(axis, deg):  # rotation about a coordinate axis
        ...     c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
        ...     i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
        ...     R = np.eye(3)
        ...     R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
        ...     return R
        >>> round(float(rotation_error_deg(rot("z", 10), np.eye(3))), 9)
        10.0
        >>> float(rotation_error_deg(np.eye(3), np.eye(3)))  # exactly 0 for equal inputs
        0.0
        >>> # a bottle turned about its own y axis has no rotation error; turned upside down, 180
        >>> round(float(rotation_error_deg(rot("y", 90), np.eye(3), symmetry="y")), 9)
        0.0
        >>> round(float(rotation_error_deg(rot("x", 180), np.eye(3), symmetry="y")), 9)
        180.0
        >>> # a can is also symmetric under an up/down flip: label "y+flip"
        >>> round(float(rotation_error_deg(rot("x", 180), np.eye(3), symmetry="y+flip")), 9)
        0.0
        >>> rotation_error_deg(np.stack([rot("x", 5), rot("x", 20)]), np.eye(3)).round(6)
        array([ 5., 20.])
    """
    R_pred = check_rotation(R_pred, "R_pred")
    R_gt = check_rotation(R_gt, "R_gt")
    kind, arg = _parse_symmetry(symmetry)
    if kind == "none":
        ang = _geodesic_rad(R_pred, R_gt)
    elif kind == "axis":
        ang = _vector_angle_rad(R_pred[..., :, arg], R_gt[..., :, arg])
    elif kind == "axis_flip":
        # min over the axis and its reverse: atan2(|a x b|, |a . b|), in [0, pi/2]
        a, b = R_pred[..., :, arg], R_gt[..., :, arg]
        c = np.cross(a, b, axis=-1)
        ang = np.arctan2(np.sqrt(np.sum(c * c, axis=-1)), np.abs(np.sum(a * b, axis=-1)))
    elif kind == "any":
        ang = np.zeros(np.broadcast_shapes(R_pred.shape[:-2], R_gt.shape[:-2]))
    else:
        try:
            np.broadcast_shapes(R_pred.shape[:-2], R_gt.shape[:-2], arg.shape[:-3])
        except ValueError:
            raise ValueError(
                f"symmetry: leading shape {arg.shape[:-3]} (set of {arg.shape[-3]} rotations) "
                f"does not broadcast with R_pred {R_pred.shape[:-2]} and R_gt {R_gt.shape[:-2]}"
            ) from None
        gt_equiv = np.matmul(R_gt[..., None, :, :], arg)  # (..., K, 3, 3)
        ang = _geodesic_rad(R_pred[..., None, :, :], gt_equiv).min(axis=-1)
    return np.degrees(ang)


def translation_error_cm(t_pred: ArrayLike, t_gt: ArrayLike) -> np.ndarray:
    """Euclidean distance between predicted and ground-truth translations, in centimetres.

    Args:
        t_pred: ``(..., 3)`` translations in metres.
        t_gt: ``(..., 3)`` translations in metres; leading dimensions broadcast with ``t_pred``.

    Returns:
        ``(...)`` float64 ``||t_pred - t_gt|| * 100``.

    Raises:
        ValueError: non-finite input or a last dimension other than 3.
    """
    t_pred = check_translation(t_pred, "t_pred")
    t_gt = check_translation(t_gt, "t_gt")
    d = t_pred - t_gt
    return np.sqrt(np.sum(d * d, axis=-1)) * 100.0
