"""Symmetry labels: which rotations of an object's own frame leave the object unchanged.

A *label* names a group ``G`` of rotations of the object frame (NOCS / Wild6D frame: y up). An
object with symmetry ``G`` looks the same in pose ``R`` and in every pose ``R @ g``, ``g`` in
``G``, so a prediction is scored against the best of them: the rotation error is
``min_g geodesic(R_pred @ g, R_gt)`` and the IoU ``max_g iou(R_pred @ g, GT box)``
(:func:`metrics.rotation_error_deg`, :func:`metrics.iou_3d_symmetry`). This module only turns
labels into geometry (a continuous axis, a finite set of rotations); it does no I/O.

The labels (canonical spelling; ``a`` is one of ``x``, ``y``, ``z``; ``n >= 2``):

=================  =============================================================  ============
label              group (rotations of the object frame)                          order
=================  =============================================================  ============
``none``           the identity only                                              1
``a``              every rotation about axis ``a`` (a cone, a bowl)               continuous
``a+flip``         every rotation about ``a`` and a half turn about an axis       continuous
                   perpendicular to ``a``: upside down is the same (a can)
``a:n``            the ``n`` rotations by ``2 pi k / n`` about ``a``              n
``a:n+flip``       those and the half turns about ``n`` axes perpendicular to     2n
                   ``a``, one of them the *flip axis* (dihedral group)
``box``            the half turns about x, y and z (``a:2+flip`` for every a)     4
``cube``           the 24 rotations of a cube                                     24
``any``            every rotation (a sphere)                                      continuous
=================  =============================================================  ============

The flip axis of ``a+flip`` / ``a:n+flip`` is ``x`` for ``a`` = ``y`` or ``z`` and ``y`` for
``a`` = ``x`` (for ``a+flip``, and for even ``n``, every perpendicular axis gives the same
group). ``a:2+flip`` is spelled ``box``. The NOCS categories use ``none`` and ``y``
(``posebench.categories``).

Other spellings accepted by :func:`parse` (and mapped to the canonical one): the 19 names of
Omni6DPose's ``cutoop.rotation.STANDARD_SYMMETRY`` (:data:`CUTOOP_NAMES`; beware that
cutoop's ``y-flip`` is a half turn *about* y, i.e. ``y:2``, not an up/down flip). From cutoop's
``SymLabel(any, x, y, z)`` fields use :func:`from_cutoop`; from BOP's ``models_info.json``
entries (``symmetries_discrete``, ``symmetries_continuous``) :func:`from_bop` (and back,
:func:`to_bop`). A finite group BOP describes that has no name here is kept as a
:class:`Symmetry` with ``name == ""`` (its rotations listed); see ``docs/metrics.md``,
"Symmetry labels".

Example:
    >>> from metrics.symmetry import parse, canonical
    >>> canonical("y-cylinder"), canonical("Y"), canonical("z:2+flip")
    ('y+flip', 'y', 'box')
    >>> s = parse("y:4+flip")
    >>> s.kind, s.order, len(s.rotations)
    ('discrete', 8, 8)
    >>> parse("y+flip").kind, parse("y+flip").axis, parse("y+flip").flip
    ('continuous', 1, True)
"""
from __future__ import annotations

import functools
import itertools
import math
import re
from dataclasses import dataclass
from typing import Mapping

import numpy as np

__all__ = ["Symmetry", "parse", "canonical", "LABEL_KINDS", "CUTOOP_NAMES", "from_cutoop",
           "from_bop", "to_bop", "FLIP_AXIS", "MAX_FOLD"]

_AXES = ("x", "y", "z")
#: The flip axis (index) of ``a+flip`` / ``a:n+flip`` for each axis ``a`` (index).
FLIP_AXIS = {0: 1, 1: 0, 2: 0}
#: The largest ``n`` of ``a:n`` (one IoU evaluation per element).
MAX_FOLD = 360
#: The kinds of :attr:`Symmetry.kind`.
LABEL_KINDS = ("none", "continuous", "discrete", "any")

_LABEL_RE = re.compile(r"^([xyz])(?::(\d+))?(\+flip)?$")

#: cutoop's ``STANDARD_SYMMETRY`` names -> posebench labels. cutoop: ``{a}-cone`` any rotation
#: about ``a``; ``{a}-cylinder`` that and half turns about the other axes; ``{a}-flip`` a half
#: turn about ``a``; ``{a}-square-pyramid`` quarter turns about ``a``; ``{a}-square-tube`` those
#: and half turns about the other axes; ``box`` half turns about x, y, z; ``cube``; ``any``;
#: ``none``.
CUTOOP_NAMES: dict[str, str] = {
    "any": "any", "cube": "cube", "box": "box", "none": "none",
    **{f"{a}-flip": f"{a}:2" for a in _AXES},
    **{f"{a}-square-tube": f"{a}:4+flip" for a in _AXES},
    **{f"{a}-square-pyramid": f"{a}:4" for a in _AXES},
    **{f"{a}-cylinder": f"{a}+flip" for a in _AXES},
    **{f"{a}-cone": a for a in _AXES},
}


def _snap(M: np.ndarray) -> np.ndarray:
    """Entries within 1e-15 of 0 or +-1 made exact (so quarter and half turns are exact signed
    permutation matrices)."""
    M = np.array(M, dtype=np.float64)
    for v in (0.0, 1.0, -1.0):
        M[np.abs(M - v) < 1e-15] = v
    return M


def axis_rotation(axis: int, theta: float) -> np.ndarray:
    """The right-handed rotation by ``theta`` (radians) about coordinate axis ``axis`` (0, 1, 2),
    ``(3, 3)``; entries within 1e-15 of 0 / +-1 exact."""
    c, s = math.cos(theta), math.sin(theta)
    i, j = (axis + 1) % 3, (axis + 2) % 3
    M = np.eye(3)
    M[i, i], M[i, j], M[j, i], M[j, j] = c, -s, s, c
    return _snap(M)


def _half_turn(axis: int) -> np.ndarray:
    return axis_rotation(axis, math.pi)


def _cube_group() -> np.ndarray:
    """The 24 signed permutation matrices of determinant +1, identity first."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            M = np.zeros((3, 3))
            for i, p in enumerate(perm):
                M[i, p] = signs[i]
            if np.linalg.det(M) > 0:
                out.append(M)
    out.sort(key=lambda M: (not np.array_equal(M, np.eye(3)),))
    return np.stack(out)


def _as_tuple(S: np.ndarray) -> tuple:
    return tuple(tuple(float(v) for v in M.reshape(9)) for M in S)


@dataclass(frozen=True)
class Symmetry:
    """A parsed symmetry label: a continuous part (rotations about one coordinate axis) and a
    finite part.

    The group is ``{Rot_axis(theta) @ D : theta, D in rotations}`` for a continuous label
    (``rotations`` is the identity, and the flip for ``a+flip``), ``rotations`` for a discrete
    one, every rotation for ``any``.

    Attributes:
        name: the canonical label (``""`` for a finite group without a name, e.g. from BOP).
        kind: ``"none"``, ``"continuous"``, ``"discrete"`` or ``"any"``.
        axis: the continuous axis (0, 1, 2 for x, y, z) or None.
        flip: continuous only: the group also reverses the axis (a half turn about a
            perpendicular axis).
        rotations: the finite part, a tuple of row-major 9-tuples, identity first.
    """

    name: str
    kind: str
    axis: int | None
    flip: bool
    rotations: tuple

    @functools.cached_property
    def rotation_set(self) -> np.ndarray:
        """The finite part as a ``(K, 3, 3)`` float64 array (identity first; read-only)."""
        S = np.array(self.rotations, dtype=np.float64).reshape(-1, 3, 3)
        S.setflags(write=False)
        return S

    @property
    def order(self) -> float:
        """The number of rotations in the group (``inf`` for continuous and ``any``)."""
        return len(self.rotations) if self.kind in ("none", "discrete") else math.inf

    @property
    def axis_name(self) -> str | None:
        return None if self.axis is None else _AXES[self.axis]

    def __str__(self) -> str:
        return self.name or f"rotations({len(self.rotations)})"

    def text(self) -> str:
        """A deterministic one-line spelling: the name, or for an unnamed finite group
        ``rotations:`` and the row-major entries (Python ``repr`` floats)."""
        if self.name:
            return self.name
        return "rotations:" + " ".join(repr(v) for M in self.rotations for v in M)

    def contains(self, R, tol: float = 1e-9) -> bool:
        """Whether the rotation ``R (3, 3)`` is in the group (entries within ``tol``)."""
        R = np.asarray(R, dtype=np.float64).reshape(3, 3)
        if self.kind == "any":
            return True
        if self.kind == "continuous":
            e = np.zeros(3)
            e[self.axis] = 1.0
            v = R @ e
            return bool(np.abs(v - e).max() <= tol or (self.flip and np.abs(v + e).max() <= tol))
        return bool((np.abs(self.rotation_set - R).reshape(-1, 9).max(axis=1) <= tol).any())

    def sample(self, n: int = 360) -> np.ndarray:
        """``(M, 3, 3)`` rotations of the group: all of a finite one; for a continuous one the
        rotations by ``2 pi k / n`` about the axis composed with each element of the finite
        part (a dense sample, for brute-force checks). ``any``: ValueError."""
        if self.kind == "any":
            raise ValueError("symmetry 'any': the group of every rotation has no finite sample")
        if self.kind != "continuous":
            return np.array(self.rotation_set)
        n = int(n)
        if n < 1:
            raise ValueError(f"n: expected a positive number of samples, got {n}")
        C = np.stack([axis_rotation(self.axis, 2.0 * math.pi * k / n) for k in range(n)])
        return np.matmul(C[:, None], self.rotation_set[None]).reshape(-1, 3, 3)


def _named(name: str, kind: str, axis, flip: bool, S: np.ndarray) -> Symmetry:
    return Symmetry(name=name, kind=kind, axis=axis, flip=flip, rotations=_as_tuple(S))


def _cyclic(axis: int, n: int) -> np.ndarray:
    return np.stack([axis_rotation(axis, 2.0 * math.pi * k / n) for k in range(n)])


@functools.lru_cache(maxsize=512)
def _parse_str(key: str) -> Symmetry:
    eye = np.eye(3)[None]
    if key in CUTOOP_NAMES:
        key = CUTOOP_NAMES[key]
    if key == "none":
        return _named("none", "none", None, False, eye)
    if key == "any":
        return _named("any", "any", None, False, eye)
    if key == "box":
        return _named("box", "discrete", None, False,
                      np.concatenate([eye, np.stack([_half_turn(k) for k in range(3)])]))
    if key == "cube":
        return _named("cube", "discrete", None, False, _cube_group())
    m = _LABEL_RE.match(key)
    if m is None:
        raise ValueError(
            f"unknown symmetry label {key!r} (labels: none, any, box, cube, x|y|z, "
            f"x|y|z+flip, x|y|z:N, x|y|z:N+flip, or a cutoop name such as 'y-cylinder')")
    a = _AXES.index(m.group(1))
    flip = m.group(3) is not None
    F = _half_turn(FLIP_AXIS[a])
    if m.group(2) is None:
        S = np.stack([np.eye(3), F]) if flip else eye
        return _named(m.group(1) + ("+flip" if flip else ""), "continuous", a, flip, S)
    n = int(m.group(2))
    if not 2 <= n <= MAX_FOLD:
        raise ValueError(f"symmetry label {key!r}: the fold n must be 2..{MAX_FOLD}, got {n}")
    if flip and n == 2:
        return _parse_str("box")
    C = _cyclic(a, n)
    S = np.concatenate([C, _snap(C @ F)]) if flip else C
    return _named(f"{m.group(1)}:{n}" + ("+flip" if flip else ""), "discrete", None, False, S)


def parse(label) -> Symmetry:
    """The :class:`Symmetry` of a label (module docstring): a canonical or cutoop name (case and
    surrounding spaces ignored), or a :class:`Symmetry` (returned as is).

    Raises:
        ValueError: an unknown label (one line, listing the forms).
    """
    if isinstance(label, Symmetry):
        return label
    if not isinstance(label, str):
        raise ValueError(f"symmetry label: expected a string, got {type(label).__name__} "
                         f"{label!r}")
    return _parse_str(label.strip().lower())


def canonical(label) -> str:
    """The canonical spelling of ``label`` (``Symmetry.text()`` for an unnamed group)."""
    return parse(label).text()


# ----------------------------------------------------------------------------------------------
# cutoop (Omni6DPose)
# ----------------------------------------------------------------------------------------------

_CUTOOP_VALUES = ("none", "any", "half", "quarter")


def from_cutoop(any_or_label, x: str | None = None, y: str | None = None,
                z: str | None = None) -> str:
    """The label of a cutoop ``SymLabel(any, x, y, z)`` (each axis ``none``, ``any``, ``half``
    or ``quarter``), given as the four fields or as an object with those attributes.

    The classification is cutoop's (``SymLabel.__str__``): ``any`` if ``any`` is set, two axes
    are ``any``, or one is ``any`` and one ``quarter``; one ``any`` axis: ``a+flip`` if another
    axis is ``half`` (cutoop ``a-cylinder``), else ``a`` (``a-cone``); two or three ``quarter``:
    ``cube``; one ``quarter``: ``a:4+flip`` if another is ``half`` (``a-square-tube``), else
    ``a:4`` (``a-square-pyramid``); two or three ``half``: ``box``; one: ``a:2`` (cutoop
    ``a-flip``); else ``none``.

    Example:
        >>> from metrics.symmetry import from_cutoop
        >>> from_cutoop(False, "half", "any", "half"), from_cutoop(False, "none", "any", "none")
        ('y+flip', 'y')
    """
    if x is None and y is None and z is None and hasattr(any_or_label, "x"):
        full, vals = any_or_label.any, (any_or_label.x, any_or_label.y, any_or_label.z)
    else:
        full, vals = any_or_label, (x, y, z)
    vals = tuple(str(v).strip().lower() if v is not None else "none" for v in vals)
    for a, v in zip(_AXES, vals):
        if v not in _CUTOOP_VALUES:
            raise ValueError(f"cutoop SymLabel: {a} must be one of {', '.join(_CUTOOP_VALUES)}, "
                             f"got {v!r}")
    n_any, n_quarter, n_half = (sum(v == k for v in vals) for k in ("any", "quarter", "half"))
    only = {k: [a for a, v in zip(_AXES, vals) if v == k] for k in ("any", "quarter", "half")}
    if bool(full) or n_any > 1 or (n_any and n_quarter):
        return "any"
    if n_any == 1:
        return only["any"][0] + ("+flip" if n_half else "")
    if n_quarter > 1:
        return "cube"
    if n_quarter == 1:
        return only["quarter"][0] + (":4+flip" if n_half else ":4")
    if n_half > 1:
        return "box"
    if n_half == 1:
        return only["half"][0] + ":2"
    return "none"


# ----------------------------------------------------------------------------------------------
# BOP (bop_toolkit models_info.json)
# ----------------------------------------------------------------------------------------------

def _bop_rotation(entry, what: str, tol: float, max_translation) -> np.ndarray:
    try:
        M = np.asarray(entry, dtype=np.float64).reshape(4, 4)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected 16 numbers (a row-major 4x4 matrix)") from None
    if not np.isfinite(M).all():
        raise ValueError(f"{what}: non-finite value")
    R, t = M[:3, :3], M[:3, 3]
    if np.abs(R.T @ R - np.eye(3)).max() > tol or abs(np.linalg.det(R) - 1.0) > tol:
        raise ValueError(f"{what}: the 3x3 block is not a proper rotation (within {tol:g})")
    if max_translation is not None and float(np.linalg.norm(t)) > max_translation:
        raise ValueError(f"{what}: translation {np.linalg.norm(t):.6g} exceeds max_translation "
                         f"{max_translation:g}: not a rotation about the box centre")
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt  # the nearest rotation


def _close(A: np.ndarray, B: np.ndarray, tol: float) -> bool:
    return bool(np.abs(A - B).max() <= tol)


def _closure(gens: list, tol: float, limit: int = 2 * MAX_FOLD) -> list:
    G = [np.eye(3)]
    for g in gens:
        if not any(_close(g, h, tol) for h in G):
            G.append(g)
    grew = True
    while grew:
        grew = False
        for a in list(G):
            for b in list(G):
                c = a @ b
                if not any(_close(c, h, tol) for h in G):
                    G.append(c)
                    grew = True
                    if len(G) > limit:
                        raise ValueError(f"symmetries_discrete: the rotations generate more "
                                         f"than {limit} elements (not a finite group within "
                                         f"tol {tol:g})")
    return G


def _same_group(G: list, S: np.ndarray, tol: float) -> bool:
    return len(G) == len(S) and all(any(_close(s, g, tol) for g in G) for s in S)


def from_bop(info: Mapping, *, tol: float = 1e-2, max_translation: float | None = None):
    """The label of a BOP object's symmetries (one ``models_info.json`` entry).

    BOP (bop_toolkit ``misc.get_symmetry_transformations``): ``symmetries_discrete`` is a list of
    row-major 4x4 matrices (16 numbers) ``x -> R x + t`` of the model frame, the identity
    implied; ``symmetries_continuous`` a list of ``{"axis": [3], "offset": [3]}``, rotations
    about the line through ``offset`` along ``axis``; the set of symmetries is every continuous
    rotation composed with every discrete one. The model origin is the centre of its 3D box
    (BOP's convention), which a symmetry maps to itself, so posebench keeps the rotations and
    drops ``t`` and ``offset`` (``max_translation``, in the file's units, mm, refuses larger
    ones).

    Returns the canonical label (a ``str``) when the group has a name: a continuous axis must lie
    along x, y or z (within ``tol``) and every discrete rotation must map it to itself
    (``a``) or reverse it (``a+flip``); two or more different continuous axes give ``any``
    (the smallest group containing them; BOP itself samples each circle separately). A
    finite group (the closure of the discrete rotations) equal within ``tol`` to a named one
    gives that name, otherwise a :class:`Symmetry` with ``name == ""`` listing its rotations.

    Raises:
        ValueError: a malformed entry, a matrix that is not a rotation, a continuous axis off
            the coordinate axes, a discrete rotation that does not keep the continuous axis.

    Example:
        >>> from metrics.symmetry import from_bop
        >>> flip = [-1, 0, 0, 0, 0, 1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1]   # half turn about y
        >>> from_bop({"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}],
        ...           "symmetries_discrete": [flip]})
        'z+flip'
        >>> from_bop({"symmetries_discrete": [flip]}), from_bop({})
        ('y:2', 'none')
    """
    tol = float(tol)
    if not (tol > 0 and math.isfinite(tol)):
        raise ValueError(f"tol: expected a positive finite tolerance, got {tol!r}")
    disc = [_bop_rotation(e, f"symmetries_discrete[{i}]", tol, max_translation)
            for i, e in enumerate(info.get("symmetries_discrete") or [])]
    axes = []
    for i, c in enumerate(info.get("symmetries_continuous") or []):
        what = f"symmetries_continuous[{i}]"
        try:
            u = np.asarray(c["axis"], dtype=np.float64).reshape(3)
            off = np.asarray(c.get("offset", (0.0, 0.0, 0.0)), dtype=np.float64).reshape(3)
        except (TypeError, ValueError, KeyError, AttributeError):
            raise ValueError(f"{what}: expected {{'axis': [3 numbers], 'offset': [3 numbers]}}"
                             ) from None
        norm = float(np.linalg.norm(u))
        if not (norm > 0 and math.isfinite(norm)) or not np.isfinite(off).all():
            raise ValueError(f"{what}: the axis must be a finite non-zero vector")
        if max_translation is not None and float(np.linalg.norm(off)) > max_translation:
            raise ValueError(f"{what}: offset {np.linalg.norm(off):.6g} exceeds max_translation "
                             f"{max_translation:g}: not an axis through the box centre")
        axes.append((what, u / norm))
    if axes:
        what, u = axes[0]
        if any(abs(abs(float(u @ v)) - 1.0) > tol for _, v in axes[1:]):
            return "any"
        k = int(np.argmax(np.abs(u)))
        if abs(abs(u[k]) - 1.0) > tol:
            raise ValueError(f"{what}: axis {u.round(6).tolist()} is not along x, y or z of the "
                             f"object frame (posebench's continuous labels use a coordinate "
                             f"axis)")
        e = np.zeros(3)
        e[k] = 1.0
        flip = False
        for i, D in enumerate(disc):
            v = D @ e
            if _close(v, -e, tol):
                flip = True
            elif not _close(v, e, tol):
                raise ValueError(f"symmetries_discrete[{i}] moves the continuous axis "
                                 f"{_AXES[k]} (it must keep or reverse it)")
        return _AXES[k] + ("+flip" if flip else "")
    G = _closure(disc, tol)
    n = len(G)
    cands = ["none"] if n == 1 else []
    if n == 4:
        cands.append("box")
    if n == 24:
        cands.append("cube")
    if 2 <= n <= MAX_FOLD:
        cands += [f"{a}:{n}" for a in _AXES]
    if n % 2 == 0 and 3 <= n // 2 <= MAX_FOLD:
        cands += [f"{a}:{n // 2}+flip" for a in _AXES]
    for name in cands:
        if _same_group(G, parse(name).rotation_set, tol):
            return name
    return Symmetry(name="", kind="discrete", axis=None, flip=False, rotations=_as_tuple(
        np.stack(G)))


def to_bop(label) -> dict:
    """BOP's description of a label: ``symmetries_discrete`` (row-major 4x4 matrices as 16
    floats, zero translation, the identity left out) and ``symmetries_continuous``
    (``{"axis", "offset"}``, offset 0), each key only when non-empty. :func:`from_bop` maps it
    back to the label. ``any`` has no BOP description (ValueError)."""
    s = parse(label)
    if s.kind == "any":
        raise ValueError("symmetry 'any': BOP's description has no group of every rotation")
    out: dict = {}
    if s.kind == "continuous":
        axis = [0.0, 0.0, 0.0]
        axis[s.axis] = 1.0
        out["symmetries_continuous"] = [{"axis": axis, "offset": [0.0, 0.0, 0.0]}]
    disc = []
    for R in s.rotation_set[1:]:
        M = np.eye(4)
        M[:3, :3] = R
        disc.append([float(v) for v in M.reshape(16)])
    if disc:
        out["symmetries_discrete"] = disc
    return out
