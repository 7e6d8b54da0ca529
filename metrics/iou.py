"""Exact intersection-over-union of oriented 3D boxes.

Convention (as everywhere in posebench, ``docs/conventions.md``): a box is ``(R, t, size)``,
the set ``{R @ p + t : |p_i| <= size_i / 2}``; ``R`` is a proper rotation (object to camera),
``t`` the box centre and ``size`` the *full* extents along the object's x, y, z axes, in metres.
All functions take leading dimensions, ``R (..., 3, 3)``, ``t (..., 3)``, ``size (..., 3)``, that
broadcast against each other, and compute in float64 whatever the input dtype.

Algorithm (design note; more in ``docs/metrics.md``, "Exact 3D IoU"):

* Everything is computed in the frame of box 1, where box 1 is the axis-aligned box
  ``[-a, a]`` (``a = size1 / 2``) and box 2 has rotation ``R = R1^T R2`` and centre
  ``c = R1^T (t2 - t1)``, with all lengths divided by the pair's largest extent: relative,
  unit-sized coordinates keep full precision for 1 cm boxes 40 m or 1 km from the origin.
* The intersection ``P`` is a convex polyhedron bounded by (some of) the 12 face planes. Its
  volume follows from the divergence theorem applied twice (faces, then edges of each face)::

      V = 1/6 * sum over edges e of P of  len(e) * (h_f h_fe + h_g h_ge)

  where ``f, g`` are the two planes meeting at ``e``, ``h_f`` is the distance of a reference
  point ``o`` from plane ``f`` and ``h_fe`` the in-plane distance of ``o`` from the edge's line.
  The weight depends only on the two planes (``= [2 h_f h_g - cos(th) (h_f^2 + h_g^2)] / sin(th)``
  with ``th`` the angle between their normals), so the whole computation is: for each of the 60
  candidate lines (12 edges of box 1, 12 edges of box 2, 36 intersections of a face plane of box 1
  with one of box 2), clip the line against the slabs of the boxes (an interval intersection) and
  add ``len * weight``. Fixed-size, branch-free, vectorised over pairs. ``o`` is the centre of
  the overlap of the two boxes' axis-aligned hulls (in box 1's frame), close to ``P``.
* Degenerate configurations are made exact first. Plane pairs within ``_SNAP_SIN`` (1e-12 rad)
  of parallel are made exactly parallel (the relative rotation is snapped); of two exactly
  parallel same-orientation planes only the inner one carries a face (box 1's when they
  coincide within the tolerance), decided once per plane pair for every line and face; boxes
  whose overlap along one of the 6 face axes is below the tolerance (touching faces, edges,
  vertices) have intersection 0. The tolerance is ``_REL_TOL`` (1e-12) times the pair's
  coordinate scale.
* Pairs where a line runs within a hair of a third plane at a grazing angle (three planes
  through one line: inscribed boxes, edges lying in faces) or where two planes are within
  ``_GRAZE`` (1e-4 rad) of parallel make the line formula all-or-nothing or ill-conditioned;
  they are detected (cheaply: a near-zero entry of ``R``; then exactly, on those pairs only) and
  recomputed, all in one batch, with a second, robust algorithm: Sutherland-Hodgman clipping of
  the 12 faces (each face of one box clipped by the six half-spaces of the other),
  ``V = 1/3 sum_f h_f area_f``. There two nearly coplanar faces that cross share one dividing
  line (computed once): its position is ill-conditioned, but the volume then does not depend
  on it.
* The batch is processed in chunks of ``_CHUNK`` pairs with reused scratch buffers; disjoint
  pairs (separated along a face axis) are dropped early.
"""
from __future__ import annotations

import contextlib
import functools
import math

import numpy as np
from numpy.typing import ArrayLike

from metrics._checks import (
    ROTATION_TOL,
    as_float_array,
    check_rotation,
    check_size,
    check_translation,
)

__all__ = ["iou_3d", "iou_3d_symmetric", "iou_3d_symmetry", "intersection_volume_3d"]

#: Pairs processed at once (bounds the memory: about 60 MB of temporaries per chunk).
_CHUNK = 4096
#: Plane pairs closer than this to parallel (sine of the angle) are made exactly parallel.
_SNAP_SIN = 1e-12
#: Lines meeting a plane at a grazing angle below this (sine) are checked for degeneracy, and
#: plane pairs closer than this to parallel go to face clipping.
_GRAZE = 1e-4
#: Coincidence / touching tolerance, relative to the pair's coordinate scale.
_REL_TOL = 1e-12
#: Slopes below this count as zero; a zero slope is replaced by it, which turns a parallel
#: constraint into a huge (pass) or an empty interval.
_TINY = 1e-150
#: Half width of a constraint that always passes (exactly parallel planes, resolved by masks).
_HUGE = 1e300
#: Rotations whose orthonormality error exceeds this are projected onto SO(3) before use.
_ORTHO_CLEAN = 1e-13

#: The compiled kernel (``metrics._iou_c``, built by setup.py when a C compiler is there): None
#: before the first call, then the module or False. ``POSEBENCH_IOU_KERNEL=numpy`` or
#: ``POSEBENCH_KERNEL=numpy`` (read at the first call) keeps the numpy path.
_KERNEL = None

_NX = np.array([1, 2, 0])  # k -> k + 1 (mod 3)
_PV = np.array([2, 0, 1])  # k -> k + 2 (mod 3)
_SIGN_PROD = np.array([[1.0, -1.0], [-1.0, 1.0]])  # s * sigma for s, sigma in (+1, -1)


# ----------------------------------------------------------------------------------------------
# input handling
# ----------------------------------------------------------------------------------------------

def _rotations(R, name: str) -> np.ndarray:
    """Validate rotations ``(..., 3, 3)`` (via :mod:`metrics._checks`) and project them onto SO(3).

    The check is the one of :func:`metrics._checks.check_rotation` (same tolerance), computed here
    in a vectorised layout; on failure ``check_rotation`` itself raises the error message.
    Matrices that pass but are orthonormal only to worse than ``_ORTHO_CLEAN`` (e.g. float32
    input) are replaced by their nearest rotation (polar factor, Newton-Schulz iterations).
    """
    R = as_float_array(R, name, (3, 3))
    flat = R.reshape(-1, 9)
    if flat.shape[0] == 0:
        return R
    m = np.ascontiguousarray(flat.T)  # (9, N): m[3*i + k] = R[i, k]
    row = (m[0:3], m[3:6], m[6:9])  # row[i][k] = R[i, k], (3, N) blocks
    orth = np.zeros(flat.shape[0])
    for k in range(3):  # (R^T R)[k, l], as check_rotation
        for l in range(k, 3):
            g = row[0][k] * row[0][l] + row[1][k] * row[1][l] + row[2][k] * row[2][l]
            np.maximum(orth, np.abs(g - (1.0 if k == l else 0.0)), out=orth)
    det = (m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6])
           + m[2] * (m[3] * m[7] - m[4] * m[6]))
    bad = (orth > ROTATION_TOL) | (np.abs(det - 1.0) > ROTATION_TOL)
    if bad.any():
        check_rotation(R, name)  # raises the canonical message
    dirty = orth > _ORTHO_CLEAN
    if dirty.any():
        X = flat[dirty].reshape(-1, 3, 3)
        eye3 = 3.0 * np.eye(3)
        for _ in range(4):
            X = 0.5 * (X @ (eye3 - np.swapaxes(X, -1, -2) @ X))
        flat = flat.copy()
        flat[dirty] = X.reshape(-1, 9)
        R = flat.reshape(R.shape)
    return R


def _prepare(fname, R1, t1, size1, R2, t2, size2):
    """Validate, broadcast and flatten: ``lead_shape`` and ``R (N, 3, 3)``, ``t, size (N, 3)``."""
    fast = _prepare_fast(R1, t1, size1, R2, t2, size2)
    if fast is not None:
        return fast
    R1 = _rotations(R1, "R1")
    R2 = _rotations(R2, "R2")
    t1 = check_translation(t1, "t1")
    t2 = check_translation(t2, "t2")
    size1 = check_size(size1, "size1")
    size2 = check_size(size2, "size2")
    try:
        lead = np.broadcast_shapes(R1.shape[:-2], t1.shape[:-1], size1.shape[:-1],
                                   R2.shape[:-2], t2.shape[:-1], size2.shape[:-1])
    except ValueError:
        raise ValueError(
            f"{fname}: leading dimensions do not broadcast: R1 {R1.shape}, t1 {t1.shape}, "
            f"size1 {size1.shape}, R2 {R2.shape}, t2 {t2.shape}, size2 {size2.shape}"
        ) from None
    n = int(np.prod(lead, dtype=np.int64))

    def flat(x, trailing):
        return np.broadcast_to(x, lead + trailing).reshape((n,) + trailing)

    return (lead, flat(R1, (3, 3)), flat(t1, (3,)), flat(size1, (3,)),
            flat(R2, (3, 3)), flat(t2, (3,)), flat(size2, (3,)))


def _prepare_fast(R1, t1, size1, R2, t2, size2):
    """:func:`_prepare` for the common case in few operations, or None (then the full path runs,
    which also words the errors): float-convertible arrays with one leading shape, all finite
    (one sum per array: NaN and inf propagate; an overflow only sends finite input to the full
    path), positive extents, rotations as checked by :func:`_rotations` (a single rotation in
    scalar arithmetic; one that is not orthonormal to ``_ORTHO_CLEAN`` takes the full path)."""
    try:
        R1, t1, s1, R2, t2, s2 = (np.asarray(x, dtype=np.float64)
                                  for x in (R1, t1, size1, R2, t2, size2))
    except (TypeError, ValueError):
        return None
    lead = t1.shape[:-1]
    lr = lead + (3, 3)
    lv = lead + (3,)
    if R1.shape != lr or R2.shape != lr or t1.shape != lv or t2.shape != lv or \
            s1.shape != lv or s2.shape != lv:
        return None
    with np.errstate(over="ignore", invalid="ignore"):
        total = float(R1.sum() + R2.sum() + t1.sum() + t2.sum() + s1.sum() + s2.sum())
    if not math.isfinite(total) or not (s1.min(initial=1.0) > 0 and s2.min(initial=1.0) > 0):
        return None
    if not lead:
        if not (_clean_rotation(R1) and _clean_rotation(R2)):
            return None
        return (lead, R1.reshape(1, 3, 3), t1.reshape(1, 3), s1.reshape(1, 3),
                R2.reshape(1, 3, 3), t2.reshape(1, 3), s2.reshape(1, 3))
    R1 = _rotations(R1, "R1")
    R2 = _rotations(R2, "R2")
    n = math.prod(lead)
    return (lead, R1.reshape(n, 3, 3), t1.reshape(n, 3), s1.reshape(n, 3),
            R2.reshape(n, 3, 3), t2.reshape(n, 3), s2.reshape(n, 3))


def _single_values(R1, t1, size1, R2, t2, size2):
    """One unbatched pair that :func:`_prepare_fast` accepts as it is (finite, positive
    extents, rotations orthonormal to ``_ORTHO_CLEAN``), as the 30 floats of ``R1`` (row-major),
    ``t1, size1, R2, t2, size2``, checked in scalar arithmetic; None otherwise."""
    try:
        arrs = [np.asarray(x, dtype=np.float64) for x in (R1, t1, size1, R2, t2, size2)]
    except (TypeError, ValueError):
        return None
    if arrs[0].shape != (3, 3) or arrs[3].shape != (3, 3) or any(
            arrs[i].shape != (3,) for i in (1, 2, 4, 5)):
        return None
    v = arrs[0].ravel().tolist()
    for x in arrs[1:]:
        v += x.ravel().tolist()
    if not math.isfinite(sum(map(abs, v))) or min(v[12:15]) <= 0 or min(v[27:30]) <= 0:
        return None
    if not (_clean_rotation(arrs[0]) and _clean_rotation(arrs[3])):
        return None
    return v


def _clean_rotation(R) -> bool:
    """A single ``(3, 3)`` float64 matrix: orthonormal to ``_ORTHO_CLEAN``, ``det`` near
    1 (in scalar arithmetic)."""
    a, b, c, d, e, f, g, h, k = R.ravel().tolist()
    err = max(abs(a * a + d * d + g * g - 1.0), abs(b * b + e * e + h * h - 1.0),
              abs(c * c + f * f + k * k - 1.0), abs(a * b + d * e + g * h),
              abs(a * c + d * f + g * k), abs(b * c + e * f + h * k))
    det = a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g)
    return err <= _ORTHO_CLEAN and abs(det - 1.0) <= 1e-6


# ----------------------------------------------------------------------------------------------
# geometry kernels (SoA: pairs on the last axis; all inputs already validated)
# ----------------------------------------------------------------------------------------------

def _snap(R: np.ndarray):
    """Make box-1/box-2 face-normal pairs within ``_SNAP_SIN`` of parallel exactly parallel.

    ``R (3, 3, n)`` relative rotations. An entry ``R[k, m]`` whose column has sine
    ``< _SNAP_SIN`` with respect to axis ``k`` becomes exactly ``+-1`` and the rest of its row and
    column exactly 0. No re-orthonormalisation is needed: the remaining 2x2 block of an
    orthonormal matrix is then orthonormal to ``O(_SNAP_SIN^2)``, below the rounding of ``R``.

    Returns:
        ``(R, parallel)``: the snapped rotations and the ``(3, 3, n)`` bool mask of exactly
        parallel axis pairs (entry ``+-1`` with exact zeros in its row and column).
    """
    snap = _near_parallel(R)
    if not snap.any():
        return R, snap                      # no exact parallels either (they would be near)
    for _ in range(2):  # a second pass catches an axis that becomes parallel after the first
        zero = (snap.any(axis=1)[:, None] | snap.any(axis=0)[None]) & ~snap
        R = np.where(zero, 0.0, np.where(snap, np.sign(R), R))
        snap = _near_parallel(R)
    sq = R * R
    return R, (sq[_NX] + sq[_PV] == 0) & (sq > 0.25)


def _max3(x):
    """Elementwise maximum of the 3 rows of ``x (3, ...)`` (faster than a reduction)."""
    return np.maximum(np.maximum(x[0], x[1]), x[2])


def _min3(x):
    return np.minimum(np.minimum(x[0], x[1]), x[2])


def _near_parallel(X):
    """``(3, 3, n)`` bool: box-1 axis k and box-2 axis m within ``_SNAP_SIN`` of parallel."""
    sq = X * X
    return (sq[_NX] + sq[_PV] < _SNAP_SIN ** 2) & (sq > 0.25)


class _Workspace:
    """Reusable scratch buffers for one call: the kernels write their large temporaries into
    these (``out=``), so that every chunk reuses the same memory instead of allocating fresh
    arrays (which glibc may hand back to the OS and page-fault in again, chunk after chunk)."""

    def __init__(self):
        self._bufs = {}

    def __call__(self, name, shape):
        size = math.prod(shape)
        buf = self._bufs.get(name)
        if buf is None or buf.size < size:
            buf = self._bufs[name] = np.empty(size)
        return buf[:size].reshape(shape)

    def __enter__(self):        # a fresh workspace is also a (throw-away) ``_workspace()``
        return self

    def __exit__(self, *exc):
        return False


#: Idle workspaces of this process, ready for the next call (normally at most one).
_IDLE: list = []


@contextlib.contextmanager
def _workspace():
    """Scratch buffers for one call of the kernels, kept between calls: fresh buffers of a few
    MB are page-faulted in again on every call, which cost more than the kernels on a
    2000-pair batch (at most ~60 MB, for a full chunk).

    Safe under threads and fork, because a workspace belongs to one call at a time:

    - **threads**: a call takes an idle workspace out of :data:`_IDLE` with ``list.pop`` (one
      atomic operation: two calls never get the same one), or makes a new one when none is
      idle, and gives it back when it is done (kept only when no other is idle, so concurrent
      calls do not pile up buffers). Calls running at the same time therefore always write
      into different buffers.
    - **fork**: the child is a copy of the parent's memory with one thread. A workspace that
      a parent thread was using at that moment is not in the child's ``_IDLE`` (it was taken
      out) and no thread of the child holds it; the idle ones are the child's own copies
      (private memory). The child's calls take and return them like any call.

    Nothing else keeps state between calls: a workspace holds no results, only buffers that
    every kernel overwrites before reading (``tests/test_iou.py`` checks concurrent threads and
    a forked child against serial results).
    """
    try:
        ws = _IDLE.pop()
    except IndexError:
        ws = _Workspace()
    try:
        yield ws
    finally:
        if not _IDLE:
            _IDLE.append(ws)


def _scratch(ws, name, shape):
    return np.empty(shape) if ws is None else ws(name, shape)


def _edge_lines(M, own, oth, off, H, keep, oth_parallel, tol, ws=None):
    """``1/6 sum len * weight`` over the 12 edges of one box, computed in that box's frame.

    Args:
        M: ``(3, 3, n)``; the other box's coordinate m of an own-frame point x is
            ``sum_k M[k, m] x_k + off[m]`` (``M = R`` for box 1, ``R^T`` for box 2).
        own, oth: ``(3, n)`` half extents of this box and of the other one.
        off: ``(3, n)`` this box's centre in the other box's frame.
        H: ``(2, 3, n)`` heights of the reference point below this box's planes, ``H[s, k]`` for
            the plane ``sign_s * x_k = own_k`` (``s = 0`` is +, ``s = 1`` is -).
        keep: ``(2, 3, n)`` float mask of this box's planes that carry their face (or None).
        oth_parallel: ``(3, n)`` bool, the other box's axis m is exactly parallel to one of
            ours: a zero slope then means the slab is parallel to one of the edge's own planes,
            which ``keep`` resolves; the constraint is skipped.
        tol: ``(n,)`` tolerance of the other (pass/fail) parallel constraints. ws: optional
            :class:`_Workspace`.

    The edge along own axis j lies on the planes ``x_k = +-own_k``, ``x_l = +-own_l``
    (``k = j+1, l = j+2``); its parameter is ``t = x_j`` in ``[-own_j, own_j]``; the other
    box's coordinate m along it is ``y0_m + t M[j, m]``. Two perpendicular planes: the weight is
    ``2 h_k h_l``. Returns ``(n,)``.
    """
    n = own.shape[-1]
    y0 = _edge_starts(M, own, off, ws)            # (3j, 2sk, 2sl, 3m, n)
    par = np.abs(M) < _TINY                       # slope of other coordinate m along axis j
    if par.any():
        inv = 1.0 / np.where(par, _TINY, M)
        hw = np.abs(inv) * np.where(par, (oth + tol)[None], oth[None])
        hw[par & oth_parallel[None]] = _HUGE
    else:
        inv = 1.0 / M
        hw = np.abs(inv) * oth[None]
    np.multiply(y0, (-inv)[:, None, None], out=y0)  # interval centres
    hw = hw[:, None, None]
    tmp = _scratch(ws, "e_tmp", y0.shape)
    lo = _scratch(ws, "e_lo", (3, 2, 2, n))
    hi = _scratch(ws, "e_hi", (3, 2, 2, n))
    np.subtract(y0, hw, out=tmp)
    np.maximum.reduce(tmp, axis=3, out=lo)
    np.add(y0, hw, out=tmp)
    np.minimum.reduce(tmp, axis=3, out=hi)
    ext = own[:, None, None]
    np.minimum(hi, ext, out=hi)
    np.maximum(lo, -ext, out=lo)
    hi -= lo
    np.maximum(hi, 0.0, out=hi)                   # (3j, 2sk, 2sl, n) lengths
    HK = H[:, _NX].transpose(1, 0, 2)             # (3j, 2, n)
    HL = H[:, _PV].transpose(1, 0, 2)
    if keep is not None:
        HK = HK * keep[:, _NX].transpose(1, 0, 2)
        HL = HL * keep[:, _PV].transpose(1, 0, 2)
    return np.einsum("jabn,jan,jbn->n", hi, HK, HL) / 3.0


def _edge_starts(M, own, off, ws=None):
    """``y0[j, sk, sl, m]``: other-frame coordinate m of the edge point at ``t = 0``."""
    PA = M * own[:, None, :]                      # PA[k, m] = M[k, m] own_k
    PK = PA[_NX]
    PL = PA[_PV]
    n = own.shape[-1]
    y0 = _scratch(ws, "e_y0", (3, 2, 2, 3, n))
    t = off + PK
    np.add(t, PL, out=y0[:, 0, 0])
    np.subtract(t, PL, out=y0[:, 0, 1])
    t = off - PK
    np.add(t, PL, out=y0[:, 1, 0])
    np.subtract(t, PL, out=y0[:, 1, 1])
    return y0


def _cross_setup(R, a, b, cp, ws=None):
    """Geometry of the 36 lines ``plane(box 1) & plane(box 2)`` (see :func:`_cross_lines`).

    Returns a dict of arrays: ``par (3k, 3m, n)`` (parallel planes, no line), ``sin2``,
    ``isin``, ``f2 = sin / (1 + |cos|)``, ``g0 (3, 3, 2s, n)`` and, for the 4 clipping
    coordinates stacked on a leading axis, ``S`` (slopes), ``bound`` (half extents), ``Ag``, and
    for the last two ``A0``, ``A1``: the coordinate at ``t = 0`` is ``A0 + s A1 + gamma Ag``.
    """
    n = R.shape[-1]
    T = _scratch(ws, "c_T", (4, 3, 3, n))         # R[k+2, m], R[k+1, m], R[k, m+2], R[k, m+1]
    np.take(R, _PV, axis=0, out=T[0])
    np.take(R, _NX, axis=0, out=T[1])
    np.take(R, _PV, axis=1, out=T[2])
    np.take(R, _NX, axis=1, out=T[3])
    Rb, Ra = T[0], T[1]                           # beta, alpha
    sin2 = Ra * Ra
    sin2 += Rb * Rb
    par = sin2 == 0
    sin2e = np.where(par, 1.0, sin2) if par.any() else sin2
    i2 = 1.0 / sin2e
    isin = np.sqrt(i2)
    PA = R * a[:, None, :]                        # R[k, m] a_k
    g0 = _scratch(ws, "c_g0", (3, 3, 2, n))       # gamma = g0[s] + sigma b_m
    np.subtract(-cp[None], PA, out=g0[:, :, 0])
    np.add(-cp[None], PA, out=g0[:, :, 1])
    S = _scratch(ws, "c_S", (4, 3, 3, n))
    np.multiply(T, isin, out=S)
    np.negative(S[0], out=S[0])
    np.negative(S[3], out=S[3])
    bound = _scratch(ws, "c_bound", (4, 3, 3, n))
    bound[0] = a[_NX][:, None]
    bound[1] = a[_PV][:, None]
    bound[2] = b[_NX][None]
    bound[3] = b[_PV][None]
    Ag = _scratch(ws, "c_Ag", (4, 3, 3, n))
    np.multiply(T[1::-1], i2, out=Ag[:2])         # alpha / sin2, beta / sin2
    RR = R * i2
    RR *= -1.0
    np.multiply(T[:1:-1], RR, out=Ag[2:])         # -R[k, m+1] R[k, m] / sin2, -R[k, m+2] ...
    A0 = _scratch(ws, "c_A0", (2, 3, 3, n))
    A0[0] = cp[_NX][None]
    A0[1] = cp[_PV][None]
    A1 = _scratch(ws, "c_A1", (2, 3, 3, n))
    np.take(PA, _NX, axis=1, out=A1[0])
    np.take(PA, _PV, axis=1, out=A1[1])
    f2 = np.abs(R)
    f2 += 1.0
    np.divide(sin2e * isin, f2, out=f2)
    return dict(par=par, sin2=sin2, isin=isin, f2=f2, g0=g0,
                S=S, bound=bound, Ag=Ag, A0=A0, A1=A1)


def _cross_lines(R, a, b, cp, H1, H2, keep1, keep2, snap, tol, ws=None):
    """``1/6 sum len * weight`` over the 36 lines ``plane(box 1) & plane(box 2)``.

    In box 1's frame: the line on box-1 plane ``s x_k = a_k`` and box-2 plane
    ``sigma r_m . (x - c) = b_m`` (``r_m = R[:, m]``), parametrised by arc length ``t`` along
    ``d = e_k x r_m / sin`` from the foot point of box 1's centre in the plane ``x_k = s a_k``.
    It is clipped by box 1's coordinates ``k+1, k+2`` and box 2's coordinates ``m+1, m+2``: each
    is ``A + t S`` with ``|A + t S| <= bound``, i.e. ``t`` in ``center -+ hw`` with
    ``center = -A / S``, ``hw = bound / |S|``. ``A`` is affine in the line's in-plane offset
    ``gamma = sigma b_m - cp_m - s R[k, m] a_k`` (and in ``s``), so ``center = E[s] + sigma F``.
    Weight ``[2 hf hg - cos (hf^2 + hg^2)] / sin`` with ``cos = s sigma R[k, m]``, evaluated as
    ``rho (f2 (hf^2 + hg^2) - (hf - rho hg)^2 / sin)``, ``rho = sign(cos)`` (stable for small and
    large angles). Line arrays are ``(3k, 3m, 2s, 2sigma, n)``. A zero slope from a clipping
    slab exactly parallel to one of the line's planes is skipped (``keep1``, ``keep2`` resolve
    those plane pairs); other zero slopes are pass/fail tests with tolerance ``tol``.
    Returns ``(contribution (n,), setup)``, the latter the dict of :func:`_cross_setup`.
    """
    n = R.shape[-1]
    g = _cross_setup(R, a, b, cp, ws)
    S, bound, g0 = g["S"], g["bound"], g["g0"]
    inv = _scratch(ws, "c_inv", S.shape)
    hw = _scratch(ws, "c_hw", S.shape)
    p = np.abs(S) < _TINY                         # (numerically) parallel to the line
    if p.any():
        np.divide(1.0, np.where(p, _TINY, S), out=inv)
        np.multiply(np.abs(inv), np.where(p, bound + tol, bound), out=hw)
        hw[p & _cross_resolved(snap)] = _HUGE
    else:
        np.divide(1.0, S, out=inv)
        np.abs(inv, out=hw)
        hw *= bound
    q = _scratch(ws, "c_q", S.shape)
    np.multiply(g["Ag"], inv, out=q)
    np.negative(q, out=q)                         # d center / d gamma, (4, 3, 3, n)
    E = _scratch(ws, "c_E", (4, 3, 3, 2, n))
    np.multiply(g0[None], q[:, :, :, None], out=E)
    C = g["A0"] * inv[2:]
    D = g["A1"] * inv[2:]
    E[2:, :, :, 0] -= C + D
    E[2:, :, :, 1] -= C - D
    Fpm = _scratch(ws, "c_F", (4, 3, 3, 1, 2, n))
    np.multiply(b[None, None], q, out=Fpm[:, :, :, 0, 0])   # sigma b_m q
    np.negative(Fpm[:, :, :, 0, 0], out=Fpm[:, :, :, 0, 1])
    hw = hw[:, :, :, None]
    lo = _scratch(ws, "c_lo", (3, 3, 2, 2, n))
    hi = _scratch(ws, "c_hi", (3, 3, 2, 2, n))
    tmp = _scratch(ws, "c_tmp", (3, 3, 2, 2, n))
    E -= hw
    np.add(E[0][:, :, :, None], Fpm[0], out=lo)
    for c in range(1, 4):
        np.add(E[c][:, :, :, None], Fpm[c], out=tmp)
        np.maximum(lo, tmp, out=lo)
    hw *= 2.0
    E += hw
    np.add(E[0][:, :, :, None], Fpm[0], out=hi)
    for c in range(1, 4):
        np.add(E[c][:, :, :, None], Fpm[c], out=tmp)
        np.minimum(hi, tmp, out=hi)
    hi -= lo
    np.maximum(hi, 0.0, out=hi)                   # lengths
    if not keep1.all():
        hi *= keep1.transpose(1, 0, 2)[:, None, :, None]

    keep = np.where(g["par"], 0.0, 1.0)
    sgn = np.where(R < 0, -keep, keep)            # sign(R[k, m]), 0 for parallel pairs
    hfT = H1.transpose(1, 0, 2)                   # (3k, 2s, n)
    hgT = H2.transpose(1, 0, 2)                   # (3m, 2sig, n)
    G = sgn[:, :, None] * (hgT * _SIGN_PROD[0][None, :, None])[None]   # sigma sgn hg
    d = lo                                        # reuse: hf - rho hg, rho = s sigma sgn
    np.subtract(hfT[:, None, 0, None], G, out=d[:, :, 0])
    np.add(hfT[:, None, 1, None], G, out=d[:, :, 1])
    np.multiply(d, d, out=d)
    d *= (g["isin"] * sgn)[:, :, None, None]
    w = tmp
    np.add((hfT * hfT)[:, None, :, None], (hgT * hgT)[None, :, None, :], out=w)
    w *= (g["f2"] * sgn)[:, :, None, None]
    w -= d                                        # = w / (s sigma)
    Z = _SIGN_PROD[None, :, :, None] * keep2.transpose(1, 0, 2)[:, None]  # (3m, 2s, 2sig, n)
    return np.einsum("kmabn,kmabn,mabn->n", hi, w, Z) / 6.0, g


def _cross_resolved(snap):
    """``(4, 3k, 3m, n)``: clipping slab ``c`` of cross line ``(k, m)`` exactly parallel to one
    of the line's planes (box-1 slabs ``k+1``, ``k+2`` against box-2 plane m; box-2 slabs
    ``m+1``, ``m+2`` against box-1 plane k)."""
    return np.stack((snap[_NX], snap[_PV], snap[:, _NX], snap[:, _PV]))


def _degenerate(R, c, a, b, cp, snap, tol, lscale, g):
    """Pairs with a line running within a hair of a third plane at a grazing angle.

    Such lines make the edge formula all-or-nothing (three planes through one line, a plane
    nearly containing an edge); those pairs are recomputed by face clipping. Exactly parallel
    (snapped) plane pairs are handled exactly and do not count. Near-parallel plane pairs that
    were not snapped (``_SNAP_SIN <= sin < _GRAZE``) always count. ``g`` is the
    :func:`_cross_setup` of these pairs. Only the grazing (line, slab) combinations are
    evaluated: the line's coordinate in the slab's frame at ``t = 0`` must be within
    ``4 lscale |slope| + tol`` of the slab's boundary. Returns ``(n,)`` bool.
    """
    flag = np.zeros(a.shape[-1], dtype=bool)
    # edges of box 1 (along j) against box-2 slab m, edges of box 2 against box-1 slab k:
    # coordinate m at t = 0 is off_m +- M[j+1, m] own_{j+1} +- M[j+2, m] own_{j+2}
    for M, own, oth, off, oth_snapped in ((R, a, b, cp, snap.any(axis=0)),
                                          (R.transpose(1, 0, 2), b, a, c, snap.any(axis=1))):
        j, m, p = np.nonzero((np.abs(M) < _GRAZE) & ~((M == 0) & oth_snapped[None]))
        if j.size:
            pk = M[_NX[j], m, p] * own[_NX[j], p]
            pl = M[_PV[j], m, p] * own[_PV[j], p]
            y0 = off[m, p][:, None, None] + _SIGN_PROD[0][None, :, None] * pk[:, None, None] \
                + _SIGN_PROD[0][None, None, :] * pl[:, None, None]
            lim = 4.0 * lscale[p] * np.abs(M[j, m, p]) + tol[p]
            hit = (np.abs(np.abs(y0) - oth[m, p][:, None, None]) <= lim[:, None, None])
            flag[p[hit.any(axis=(1, 2))]] = True
    ok = ~g["par"]
    flag |= (ok & (g["sin2"] < _GRAZE * _GRAZE)).any(axis=(0, 1))
    # cross lines: coordinate at t = 0 is gamma Ag (+ A0 + s A1 for box-2 slabs),
    # gamma = g0[s] + sigma b_m
    ci, k, m, p = np.nonzero((np.abs(g["S"]) < _GRAZE) & ok[None] & ~_cross_resolved(snap))
    if ci.size:
        gam = (g["g0"][k, m, :, p][:, :, None]
               + _SIGN_PROD[0][None, None, :] * b[m, p][:, None, None])
        A = gam * g["Ag"][ci, k, m, p][:, None, None]                    # (K, 2s, 2sigma)
        two = ci >= 2
        if two.any():
            i2 = ci[two] - 2
            A[two] += (g["A0"][i2, k[two], m[two], p[two]][:, None]
                       + _SIGN_PROD[0][None, :] * g["A1"][i2, k[two], m[two], p[two]][:, None]
                       )[:, :, None]
        lim = 4.0 * lscale[p] * np.abs(g["S"][ci, k, m, p]) + tol[p]
        hit = np.abs(np.abs(A) - g["bound"][ci, k, m, p][:, None, None]) <= lim[:, None, None]
        flag[p[hit.any(axis=(1, 2))]] = True
    return flag


def _clip_faces(R, c, a, b, cp, H1, H2, keep1, keep2):
    """Robust volume by Sutherland-Hodgman clipping of the 12 faces. Same arguments as
    :func:`_volume_chunk`'s internals; returns ``V (n,)``.

    Each face of a box is a rectangle in that box's frame, clipped by the six half-planes that
    the other box's slabs cut on its plane; ``V = 1/3 sum_f h_f area_f``. A slab exactly
    parallel to the face (after snapping) is not clipped against: ``keep1``, ``keep2`` drop the
    outer one of two parallel same-orientation faces (box 2's when they coincide), and the
    separating-axis test has already ensured the overlap along that axis.

    Two same-orientation faces ``f`` (box 1) and ``g`` (box 2) that are nearly parallel
    (``_SNAP_SIN <= sin < _GRAZE``) split their common region along their crossing line, whose
    position is ill-conditioned (it moves by ~rounding / angle). Clipping each face by the other
    plane independently would place that line twice, differently. So the line is computed once,
    in ``f``'s frame, and ``g`` is clipped by its complement: the two faces then share it
    exactly, and the volume no longer depends on where it lies.

    All 12 faces of all pairs are clipped together: polygons ``(12 n, W)``, six clipping steps
    (the other box's planes ``(m, sigma)``), coefficients ``(box, k, s, m, sigma, n)``.
    """
    n = a.shape[-1]
    RT = np.ascontiguousarray(R.transpose(1, 0, 2))
    sgn = np.array([1.0, -1.0])
    S = sgn[None, :, None, None, None]                  # face sign s
    G = sgn[None, None, None, :, None]                  # plane sign sigma
    c0s, cus, cvs = [], [], []
    for M, own, oth, off in ((R, a, b, cp), (RT, b, a, c)):
        term = (M * own[:, None])[:, None, :, None]     # M[k, m] own_k, (3k, 1, 3m, 1, n)
        c0 = G * (S * term + off[None, None, :, None]) - oth[None, None, :, None]
        cu = np.broadcast_to(G * M[_NX][:, None, :, None], c0.shape)
        cv = np.broadcast_to(G * M[_PV][:, None, :, None], c0.shape)
        c0 = np.where((cu == 0) & (cv == 0), -_HUGE, c0)
        c0s.append(c0)
        cus.append(cu)
        cvs.append(cv)
    # box-2 face (k, s) against box-1 plane (m, sigma): the shared dividing line
    sin2 = R[_NX] ** 2 + R[_PV] ** 2                    # (3 box-1 axis, 3 box-2 axis, n)
    near = (sin2 < _GRAZE * _GRAZE) & (sin2 > 0)
    if near.any():
        kk = np.arange(3)[:, None, None, None]
        mm = np.arange(3)[None, None, :, None]
        m1, m2 = (mm + 1) % 3, (mm + 2) % 3
        k1, k2 = (kk + 1) % 3, (kk + 2) % 3
        Rmk = R[mm, kk]                                 # (3k, 1, 3m, 1, n)
        share = near[mm, kk] & (G * S * Rmk > 0)
        if share.any():
            d0 = S * (Rmk * G * a[mm] + cp[kk]) - b[kk]
            du = S * R[m1, kk]
            dv = S * R[m2, kk]
            e0 = d0 + du * (R[m1, kk] * S * b[kk] + c[m1]) + dv * (R[m2, kk] * S * b[kk] + c[m2])
            e1 = du * R[m1, k1] + dv * R[m2, k1]
            e2 = du * R[m1, k2] + dv * R[m2, k2]
            c0s[1] = np.where(share, -e0, c0s[1])
            cus[1] = np.where(share, -e1, cus[1])
            cvs[1] = np.where(share, -e2, cvs[1])
    shape = (12, 6, n)
    c0 = np.stack(c0s).reshape(shape)
    cu = np.stack(cus).reshape(shape)
    cv = np.stack(cvs).reshape(shape)
    # the rectangles, (box, k, s) faces x 4 vertices in the face's (k+1, k+2) coordinates
    half = np.stack((a, b))                             # (2, 3, n)
    hu = np.broadcast_to(half[:, _NX][:, :, None], (2, 3, 2, n)).reshape(12 * n)
    hv = np.broadcast_to(half[:, _PV][:, :, None], (2, 3, 2, n)).reshape(12 * n)
    U = hu[:, None] * np.array([1.0, -1.0, -1.0, 1.0])
    V = hv[:, None] * np.array([1.0, 1.0, -1.0, -1.0])
    count = np.full(12 * n, 4)
    for st in range(6):
        U, V, count = _sh_step(U, V, count, c0[:, st].reshape(-1), cu[:, st].reshape(-1),
                               cv[:, st].reshape(-1))
    area = _shoelace(U, V, count).reshape(2, 3, 2, n)   # (box, k, s, n)
    vol = (H1.transpose(1, 0, 2) * keep1.transpose(1, 0, 2) * area[0]).sum(axis=(0, 1))
    vol += (H2.transpose(1, 0, 2) * keep2.transpose(1, 0, 2) * area[1]).sum(axis=(0, 1))
    return vol / 3.0


def _sh_step(U, V, count, c0, cu, cv):
    """Clip convex polygons ``(U, V) (n, W)`` (first ``count`` vertices valid) by
    ``c0 + cu u + cv v <= 0``. Returns the clipped polygons, compacted."""
    n, W = U.shape
    ar = np.arange(W)
    valid = ar[None] < count[:, None]
    d = c0[:, None] + cu[:, None] * U + cv[:, None] * V
    nxt = ar[None] + 1
    nxt = np.where(nxt >= count[:, None], 0, nxt)
    rows = np.arange(n)[:, None]                  # (gathers along axis 1, as take_along_axis)
    dn = d[rows, nxt]
    Un = U[rows, nxt]
    Vn = V[rows, nxt]
    inside = d <= 0
    emit_v = valid & inside
    emit_x = valid & (inside != (dn <= 0))
    den = np.where(emit_x, d - dn, 1.0)
    tt = np.where(emit_x, d / den, 0.0)
    XU = U + tt * (Un - U)
    XV = V + tt * (Vn - V)
    flags = np.stack((emit_v, emit_x), axis=2).reshape(n, 2 * W)
    cu_ = np.stack((U, XU), axis=2).reshape(n, 2 * W)
    cv_ = np.stack((V, XV), axis=2).reshape(n, 2 * W)
    new_count = flags.sum(axis=1)
    W2 = max(int(new_count.max(initial=0)), 1)
    order = np.argsort(~flags, axis=1, kind="stable")[:, :W2]
    return cu_[rows, order], cv_[rows, order], new_count


def _shoelace(U, V, count):
    """Unsigned area of polygons ``(n, W)`` with ``count`` valid vertices."""
    W = U.shape[1]
    ar = np.arange(W)
    valid = ar[None] < count[:, None]
    nxt = ar[None] + 1
    nxt = np.where(nxt >= count[:, None], 0, nxt)
    rows = np.arange(U.shape[0])[:, None]
    Un = U[rows, nxt]
    Vn = V[rows, nxt]
    cross = np.where(valid, U * Vn - Un * V, 0.0)
    return 0.5 * np.abs(cross.sum(axis=1))


def _volume_chunk(R, c, a, b, method="auto", ws=None):
    """Intersection volume of box 1 = ``[-a, a]`` and box 2 = ``(R, c, b)`` in box 1's frame.

    Args:
        R: ``(3, 3, n)`` relative rotation ``R1^T R2`` (orthonormal; snapped here).
        c: ``(3, n)`` box-2 centre in box 1's frame. a, b: ``(3, n)`` half extents.
        method: ``"auto"`` (edge formula; degenerate pairs are reported for face clipping),
            ``"edges"`` (edge formula only), ``"clip"`` (face clipping only).

    Returns:
        ``(vol, redo)``: ``(n,)`` volumes clamped to ``[0, min(vol1, vol2)]``, and the indices of
        the pairs to recompute with ``method="clip"`` (``"auto"`` only; batched by the caller,
        the face clipping having a large fixed cost per call).
    """
    n = a.shape[-1]
    out = np.zeros(n)
    none = np.zeros(0, dtype=np.intp)
    if n == 0:
        return out, none
    R, snap = _snap(R)
    absR = np.abs(R)
    cp = -(R[0] * c[0] + R[1] * c[1] + R[2] * c[2])           # box-1 centre in box 2's frame
    e2 = absR[:, 0] * b[0] + absR[:, 1] * b[1] + absR[:, 2] * b[2]   # box-2 hull, frame 1
    e1 = absR[0] * a[0][None] + absR[1] * a[1][None] + absR[2] * a[2][None]  # box-1 hull, frame 2
    lo1 = np.maximum(-a, c - e2)
    hi1 = np.minimum(a, c + e2)
    lo2 = np.maximum(-b, cp - e1)
    hi2 = np.minimum(b, cp + e1)
    scale = _max3(a) + _max3(b) + _max3(np.abs(c))
    tol = _REL_TOL * scale
    live = (_min3(hi1 - lo1) > tol) & (_min3(hi2 - lo2) > tol)
    all_live = bool(live.all())
    if not all_live:
        idx = np.flatnonzero(live)
        if idx.size == 0:
            return out, none
        if idx.size < 0.75 * n:
            out[idx], redo = _volume_chunk(R[:, :, idx], c[:, idx], a[:, idx], b[:, idx],
                                           method, ws)
            return out, idx[redo]

    o = 0.5 * (lo1 + hi1)                                       # reference point, inside-ish P
    op = R[0] * o[0] + R[1] * o[1] + R[2] * o[2] + cp           # the same point in frame 2
    H1 = np.stack((a - o, a + o))                               # (2s, 3k, n)
    H2 = np.stack((b - op, b + op))                             # (2sigma, 3m, n)

    # exactly parallel same-orientation planes: only the inner one carries a face (box 1's when
    # they coincide within tol); one comparison per plane pair decides, for every line and face
    keep1 = np.ones((2, 3, n))
    keep2 = np.ones((2, 3, n))
    if snap.any():
        for si, s in ((0, 1.0), (1, -1.0)):
            pos = s * R > 0                                     # partner sigma = +1 ?
            h2 = np.where(pos, H2[0][None], H2[1][None])        # H2[sigma, m], (3k, 3m, n)
            delta = H1[si][:, None] - h2                        # > 0: box-1 plane is outer
            drop1 = snap & (delta > tol[None, None])
            drop2 = snap & ~drop1
            keep1[si][drop1.any(axis=1)] = 0.0
            keep2[0][(drop2 & pos).any(axis=0)] = 0.0
            keep2[1][(drop2 & ~pos).any(axis=0)] = 0.0
    lscale = 2.0 * scale
    redo = none

    if method == "clip":
        vol = _clip_faces(R, c, a, b, cp, H1, H2, keep1, keep2)
    else:
        RT = np.ascontiguousarray(R.transpose(1, 0, 2))
        vol = _edge_lines(R, a, b, cp, H1, keep1, snap.any(axis=0), tol, ws)
        vol += _edge_lines(RT, b, a, c, H2, keep2, snap.any(axis=1), tol, ws)
        v3, g = _cross_lines(R, a, b, cp, H1, H2, keep1, keep2, snap, tol, ws)
        vol += v3
        if method == "auto":
            # grazing constraints need a closer look (entries of R near 0, except exact zeros
            # in a snapped row and column, which are exact parallels)
            both = snap.any(axis=1)[:, None] & snap.any(axis=0)[None]
            sus = ((absR < _GRAZE) & ~both).any(axis=(0, 1))
            if sus.any():
                s = np.flatnonzero(sus)
                redo = s[_degenerate(R[:, :, s], c[:, s], a[:, s], b[:, s], cp[:, s],
                                     snap[:, :, s], tol[s], lscale[s],
                                     {key: v[..., s] for key, v in g.items()})]
    vmax = np.minimum(a[0] * a[1] * a[2], b[0] * b[1] * b[2]) * 8.0
    vol = np.clip(vol, 0.0, vmax)
    if not all_live:
        vol[~live] = 0.0
    return vol, redo


def _kernel():
    """The compiled kernel module, or None (not built, or ``POSEBENCH_IOU_KERNEL=numpy`` or
    ``POSEBENCH_KERNEL=numpy``: :mod:`metrics.kernels`)."""
    global _KERNEL
    if _KERNEL is None:
        from metrics import kernels

        _KERNEL = kernels.load("_iou_c") or False
    return _KERNEL or None


def _compiled_flat(K, R1, t1, size1, R2, t2, size2):
    """The compiled kernel on validated pairs (layout of :func:`_volume_flat`), the pairs it
    leaves (not in general position) by the numpy path. Returns ``(vol, L, iou)``: normalised
    volumes, largest extents, IoUs, ``(N,)`` each."""
    N = t1.shape[0]
    R1, t1, size1, R2, t2, size2 = (np.ascontiguousarray(x, dtype=np.float64)
                                    for x in (R1, t1, size1, R2, t2, size2))
    vol, L, iou = np.empty(N), np.empty(N), np.empty(N)
    ok = np.empty(N, dtype=np.uint8)
    if K.pairs(N, R1, t1, size1, R2, t2, size2, vol, L, iou, ok):
        r = np.flatnonzero(ok == 0)
        s1, s2 = size1[r], size2[r]
        vol[r] = _volume_flat(R1[r], t1[r], s1, R2[r], t2[r], s2, "numpy", True)
        L[r] = np.maximum(_max3(s1.T), _max3(s2.T))
        iou[r] = _iou_from_volume(vol[r], s1, s2)
    return vol, L, iou


def _volume_flat(R1, t1, size1, R2, t2, size2, method="auto", normalized=False):
    """Intersection volumes ``(N,)`` of validated pairs ``R (N, 3, 3)``, ``t, size (N, 3)``.

    Chunk by chunk: the inputs are brought into the pairs-last layout of the kernels, box 2 is
    expressed in box 1's frame (``R = R1^T R2``, ``c = R1^T (t2 - t1)``) and all lengths are
    divided by the pair's largest extent ``L`` (the kernels then see unit-sized boxes whatever
    the units). Returns the volumes, or with ``normalized`` the volumes divided by ``L^3``.
    ``method="auto"`` uses the compiled kernel when there is one (:func:`_kernel`);
    ``"numpy"`` is ``"auto"`` without it.
    """
    if method == "auto":
        K = _kernel()
        if K is not None:
            vol, L, _ = _compiled_flat(K, R1, t1, size1, R2, t2, size2)
            return vol if normalized else vol * L ** 3
    elif method == "numpy":
        method = "auto"
    with _workspace() as ws:
        return _volume_flat_ws(R1, t1, size1, R2, t2, size2, method, normalized, ws)


def _volume_flat_ws(R1, t1, size1, R2, t2, size2, method, normalized, ws):
    """:func:`_volume_flat` with the scratch buffers ``ws`` of the call."""
    N = t1.shape[0]
    out = np.empty(N)
    redo = []
    for lo in range(0, N, _CHUNK):
        hi = min(lo + _CHUNK, N)
        R, c, a, b, L = _relative(R1[lo:hi], t1[lo:hi], size1[lo:hi], R2[lo:hi], t2[lo:hi],
                                  size2[lo:hi])
        vol, r = _volume_chunk(R, c, a, b, method, ws)
        out[lo:hi] = vol if normalized else vol * L ** 3
        redo.append(lo + r)
    redo = np.concatenate(redo) if redo else np.zeros(0, dtype=np.intp)
    if redo.size:   # degenerate pairs: face clipping, all in one batch
        out[redo] = _volume_flat_ws(R1[redo], t1[redo], size1[redo], R2[redo], t2[redo],
                                    size2[redo], "clip", normalized, ws)
    return out


def _relative(R1, t1, size1, R2, t2, size2):
    """Box 2 in box 1's frame, pairs last, lengths divided by the pair's largest extent ``L``:
    ``R (3, 3, n) = R1^T R2``, ``c (3, n)``, half extents ``a, b (3, n)`` and ``L (n,)``."""
    A = np.ascontiguousarray(R1.transpose(1, 2, 0))     # A[i, k] = R1[i, k], (3, 3, n)
    B = np.ascontiguousarray(R2.transpose(1, 2, 0))
    R = A[0][:, None] * B[0][None] + A[1][:, None] * B[1][None] + A[2][:, None] * B[2][None]
    s1 = np.ascontiguousarray(size1.T)
    s2 = np.ascontiguousarray(size2.T)
    L = np.maximum(_max3(s1), _max3(s2))
    inv = 1.0 / L
    d = (t2 - t1).T * inv
    c = A[0] * d[0] + A[1] * d[1] + A[2] * d[2]
    return R, c, (0.5 * inv) * s1, (0.5 * inv) * s2, L


def _volume_rel(R, c, a, b):
    """Normalised intersection volumes ``(n,)`` of box ``[-a, a]`` and box ``(R, c, b)``, all
    pairs-last (``R (3, 3, n)``, ``c, a, b (3, n)``, unit-sized): the kernel of
    :func:`_volume_flat` without the change of frame, degenerate pairs by face clipping."""
    n = a.shape[-1]
    out = np.empty(n)
    K = _kernel()
    if K is not None:
        R, c, a, b = (np.ascontiguousarray(x, dtype=np.float64) for x in (R, c, a, b))
        ok = np.empty(n, dtype=np.uint8)
        if K.rel(n, R, c, a, b, out, ok):
            r = np.flatnonzero(ok == 0)
            out[r] = _volume_rel_numpy(R[:, :, r], c[:, r], a[:, r], b[:, r])
        return out
    return _volume_rel_numpy(R, c, a, b)


def _volume_rel_numpy(R, c, a, b):
    """:func:`_volume_rel` by the numpy kernels."""
    n = a.shape[-1]
    out = np.empty(n)
    redo = []
    with _workspace() as ws:
        for lo in range(0, n, _CHUNK):
            sl = slice(lo, min(lo + _CHUNK, n))
            out[sl], r = _volume_chunk(R[:, :, sl], c[:, sl], a[:, sl], b[:, sl], "auto", ws)
            redo.append(lo + r)
    redo = np.concatenate(redo)
    if redo.size:
        out[redo] = _volume_chunk(R[:, :, redo], c[:, redo], a[:, redo], b[:, redo], "clip")[0]
    return out


def _iou_flat(R1, t1, s1, R2, t2, s2, method="auto"):
    """IoU ``(N,)`` of validated pairs (layout of :func:`_volume_flat`)."""
    if method == "auto":
        K = _kernel()
        if K is not None:
            return _compiled_flat(K, R1, t1, s1, R2, t2, s2)[2]
    vol = _volume_flat(R1, t1, s1, R2, t2, s2, method, normalized=True)
    return _iou_from_volume(vol, s1, s2)


def _iou_from_volume(vol, s1, s2):
    """IoU from normalised volumes ``vol (N,)`` and the extents ``s1, s2 (N, 3)``."""
    s1, s2 = np.ascontiguousarray(s1.T), np.ascontiguousarray(s2.T)
    inv = 1.0 / np.maximum(_max3(s1), _max3(s2))
    v1 = (s1[0] * inv) * (s1[1] * inv) * (s1[2] * inv)
    v2 = (s2[0] * inv) * (s2[1] * inv) * (s2[2] * inv)
    return np.clip(vol / (v1 + v2 - vol), 0.0, 1.0)


def _finish(x, lead):
    x = x.reshape(lead)
    return x[()] if x.ndim == 0 else x


# ----------------------------------------------------------------------------------------------
# public API
# ----------------------------------------------------------------------------------------------

def intersection_volume_3d(R1: ArrayLike, t1: ArrayLike, size1: ArrayLike, R2: ArrayLike,
                           t2: ArrayLike, size2: ArrayLike) -> np.ndarray | float:
    """Exact volume (m^3) of the intersection of two oriented boxes.

    Args:
        R1, R2: ``(..., 3, 3)`` rotations (object to camera; proper rotations within
            ``metrics._checks.ROTATION_TOL``, projected onto SO(3) before use).
        t1, t2: ``(..., 3)`` box centres, metres.
        size1, size2: ``(..., 3)`` full extents along the box's own x, y, z axes, metres, ``> 0``.
        All leading dimensions broadcast against each other; any float dtype is accepted.

    Returns:
        float64 array of the broadcast leading shape ``(...)``; a numpy float64 scalar when all
        inputs are unbatched.

    Convention: box ``i`` is ``{R_i @ p + t_i : |p_k| <= size_i[k] / 2}``.

    Raises:
        ValueError: non-finite values, wrong trailing shapes, leading dimensions that do not
            broadcast, non-rotation matrices, non-positive extents.
    """
    lead, R1, t1, s1, R2, t2, s2 = _prepare("intersection_volume_3d", R1, t1, size1, R2, t2, size2)
    return _finish(_volume_flat(R1, t1, s1, R2, t2, s2), lead)


def iou_3d(R1: ArrayLike, t1: ArrayLike, size1: ArrayLike, R2: ArrayLike, t2: ArrayLike,
           size2: ArrayLike) -> np.ndarray | float:
    """Exact intersection-over-union of two oriented boxes: ``V / (V1 + V2 - V)``.

    ``V`` is the volume of the intersection polyhedron (see :func:`intersection_volume_3d`),
    ``V1 = prod(size1)``, ``V2 = prod(size2)``. Symmetric in the two boxes.

    Args:
        R1, R2: ``(..., 3, 3)`` rotations; t1, t2: ``(..., 3)`` centres (m); size1, size2:
            ``(..., 3)`` full extents (m, ``> 0``). Leading dimensions broadcast, e.g.
            ``R1[:, None], ..., R2[None], ...`` gives an ``(M, N)`` matrix.

    Returns:
        float64 IoU in ``[0, 1]`` of the broadcast leading shape ``(...)`` (a numpy float64
        scalar for unbatched input). Touching boxes (shared face, edge or vertex) give 0.

    Convention: box ``i`` is ``{R_i @ p + t_i : |p_k| <= size_i[k] / 2}`` (``docs/conventions.md``).

    Precision: about 1e-13 absolute in general position, in exactly degenerate configurations
    (coincident, touching, nested faces; edges lying in faces) and for nearly coplanar faces
    (checked against exact rational arithmetic; ``docs/metrics.md``, "Precision").

    Raises:
        ValueError: non-finite values, wrong shapes, non-rotations, non-positive extents.

    Example (two 20 cm cubes 1 m in front of the camera, shifted by half a side):
        >>> import numpy as np
        >>> from metrics import iou_3d
        >>> R, size = np.eye(3), np.array([0.2, 0.2, 0.2])
        >>> round(float(iou_3d(R, [0.0, 0.0, 1.0], size, R, [0.1, 0.0, 1.0], size)), 12)  # 1/3
        0.333333333333
        >>> t_pred = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.5]])    # two predictions
        >>> t_gt = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.0, 0.0, 3.0]])  # three GTs
        >>> iou_3d(R, t_pred[:, None], size, R, t_gt[None], size).round(6)  # (2, 3) matrix
        array([[1.      , 0.333333, 0.      ],
               [0.      , 0.      , 0.      ]])
    """
    K = _kernel()
    if K is not None:      # one unbatched pair: checked and computed in one call when it can
        v = K.pair(R1, t1, size1, R2, t2, size2)
        if v is NotImplemented:
            v = None
            if not (isinstance(t1, np.ndarray) and t1.ndim != 1):    # batched arrays: no
                x = _single_values(R1, t1, size1, R2, t2, size2)
                v = None if x is None else K.one(*x)
        if v is not None:
            return np.float64(v)
    lead, R1, t1, s1, R2, t2, s2 = _prepare("iou_3d", R1, t1, size1, R2, t2, size2)
    return _finish(_iou_flat(R1, t1, s1, R2, t2, s2), lead)


_AXES = {"x": 0, "y": 1, "z": 2}


def _axis_rotation(axis: int, theta: np.ndarray) -> np.ndarray:
    """Right-handed rotations about coordinate axis ``axis`` by ``theta (...)``: ``(..., 3, 3)``."""
    c, s = np.cos(theta), np.sin(theta)
    i, j = (axis + 1) % 3, (axis + 2) % 3
    M = np.zeros(np.shape(theta) + (3, 3))
    M[..., axis, axis] = 1.0
    M[..., i, i] = c
    M[..., i, j] = -s
    M[..., j, i] = s
    M[..., j, j] = c
    return M


def iou_3d_symmetric(R1: ArrayLike, t1: ArrayLike, size1: ArrayLike, R2: ArrayLike,
                     t2: ArrayLike, size2: ArrayLike, axis: str = "y", return_angle: bool = False,
                     tol: float = 1e-9) -> np.ndarray | float | tuple:
    """Maximum exact IoU over rotations of box 1 about its own axis ``axis``, certified to ``tol``.

    ``max over theta of iou_3d(R1 @ Rot_axis(theta), t1, size1, R2, t2, size2)``: the score of
    a prediction (box 1) of an object that is rotationally symmetric about its ``axis`` (NOCS
    bottles, bowls, cans: ``"y"``). A box is invariant under a half turn about its own axis, so
    ``theta`` ranges over ``[0, pi)`` (``[0, pi/2)`` when the two other extents of box 1 are
    equal). The maximum is found by branch and bound over angle intervals, not by sampling: every
    interval ``[u, v]`` gets an upper bound on the IoU inside it from the values at its ends and
    two bounds derived from the box geometry (``docs/metrics.md``, "Certified symmetric IoU"):
    a Lipschitz bound on ``dIoU/dtheta`` (the swept-surface bound: only box 1's side faces
    move, at most at the speed of their farthest point) and a bound on how fast that derivative
    can fall (from the speed of the lines where box 2's planes cut box 1's side faces; infinite
    where a side face can turn parallel to a face of box 2, where the IoU may have a kink).
    Intervals whose bound is within ``tol`` of the best value found are dropped, the others are
    halved, until none is left. The returned value is an IoU actually reached (at the returned
    angle) and the true maximum exceeds it by at most ``tol`` (plus the rounding of ``iou_3d``,
    ~1e-13). It is never below ``iou_3d`` at ``theta = 0`` (evaluated first).

    Args:
        R1, t1, size1, R2, t2, size2: as :func:`iou_3d` (leading dimensions broadcast).
        axis: ``"x"``, ``"y"`` or ``"z"``, box 1's own symmetry axis.
        return_angle: also return the maximising ``theta`` (radians, in the range above).
        tol: absolute tolerance on the maximum IoU, ``> 0`` (default 1e-9; values below ~1e-12
            are below the rounding of ``iou_3d`` itself and may not be certifiable).

    Returns:
        IoU ``(...)`` float64, or ``(iou, theta)`` if ``return_angle``.

    Convention: rotation ``Rot_axis(theta)`` is right-handed about box 1's own axis, applied on
    the right: ``R1 @ Rot_axis(theta)`` (the legacy ``RT @ Ry`` of the NOCS code).

    Example (a can-like box, 10 x 30 x 20 cm, predicted turned by 40 degrees about its y axis):
        >>> import numpy as np
        >>> from metrics import iou_3d, iou_3d_symmetric
        >>> c, s = np.cos(np.radians(40)), np.sin(np.radians(40))
        >>> Ry40 = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        >>> t, size = np.array([0.0, 0.0, 1.0]), np.array([0.1, 0.3, 0.2])
        >>> round(float(iou_3d(Ry40, t, size, np.eye(3), t, size)), 6)
        0.552187
        >>> iou, theta = iou_3d_symmetric(Ry40, t, size, np.eye(3), t, size, return_angle=True)
        >>> round(float(iou), 6), round(float(np.degrees(theta)), 1)  # -40 mod 180
        (1.0, 140.0)
    """
    if axis not in _AXES:
        raise ValueError(f"axis: expected 'x', 'y' or 'z', got {axis!r}")
    tol = float(tol)
    if not tol > 0 or not np.isfinite(tol):
        raise ValueError(f"tol: expected a positive finite tolerance, got {tol!r}")
    ax = _AXES[axis]
    lead, R1, t1, s1, R2, t2, s2 = _prepare("iou_3d_symmetric", R1, t1, size1, R2, t2, size2)
    N = t1.shape[0]
    best = np.zeros(N)
    theta = np.zeros(N)
    for lo in range(0, N, _SYM_BLOCK):
        sl = slice(lo, min(lo + _SYM_BLOCK, N))
        best[sl], theta[sl] = _symmetric_bb(ax, R1[sl], t1[sl], s1[sl], R2[sl], t2[sl], s2[sl],
                                            tol)
    if return_angle:
        return _finish(best, lead), _finish(theta, lead)
    return _finish(best, lead)


def iou_3d_symmetry(R1: ArrayLike, t1: ArrayLike, size1: ArrayLike, R2: ArrayLike,
                    t2: ArrayLike, size2: ArrayLike, symmetry="none",
                    tol: float = 1e-9) -> np.ndarray | float:
    """Maximum exact IoU over box 1 turned by the rotations of a symmetry label.

    ``max over g in G of iou_3d(R1 @ g, t1, size1, R2, t2, size2)`` with ``G`` the group of
    ``symmetry`` (a label of :mod:`metrics.symmetry`, or a :class:`metrics.symmetry.Symmetry`):
    the IoU of a prediction (box 1) of an object whose ground truth has that symmetry.

    - ``"none"``: :func:`iou_3d` (the very same numbers).
    - continuous (``"a"``, ``"a+flip"``): :func:`iou_3d_symmetric` about axis ``a``, certified
      to ``tol`` (the very same numbers as ``iou_3d_symmetric(..., axis=a)``). The flip adds
      nothing: a box is unchanged by a half turn about one of its own axes.
    - discrete: the maximum of :func:`iou_3d` over the rotation set. A rotation that is a signed
      permutation (quarter and half turns about x, y, z: every named discrete label) turns box
      1 into the box with the same ``R1`` and permuted extents, which is what is computed (no
      rounding from a matrix product); rotations giving the same box are evaluated once.
    - ``"any"``: ValueError (no certified maximum over every rotation is implemented).

    Args:
        R1, t1, size1, R2, t2, size2: as :func:`iou_3d` (leading dimensions broadcast).
        symmetry: the label (default ``"none"``).
        tol: the certification tolerance of the continuous search (:func:`iou_3d_symmetric`).

    Returns:
        IoU ``(...)`` float64 in ``[0, 1]``.

    Raises:
        ValueError: as :func:`iou_3d`, an unknown label, or ``"any"``.

    Example (a 10 x 30 x 10 cm square tube, predicted a quarter turn about y from the GT):
        >>> import numpy as np
        >>> from metrics import iou_3d, iou_3d_symmetry
        >>> Ry90 = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
        >>> t, size = np.array([0.0, 0.0, 1.0]), np.array([0.1, 0.3, 0.1])
        >>> R = np.eye(3)
        >>> float(iou_3d_symmetry(Ry90, t, size, R, t, size, "y:4"))
        1.0
        >>> size2 = np.array([0.1, 0.3, 0.2])  # a box: only half turns are symmetries
        >>> round(float(iou_3d(Ry90, t, size2, R, t, size2)), 6)
        0.333333
        >>> round(float(iou_3d_symmetry(Ry90, t, size2, R, t, size2, "y:4")), 6)
        1.0
        >>> round(float(iou_3d_symmetry(Ry90, t, size2, R, t, size2, "y:2")), 6)
        0.333333
    """
    from metrics.symmetry import parse

    sym = parse(symmetry)
    if sym.kind == "none":
        return iou_3d(R1, t1, size1, R2, t2, size2)
    if sym.kind == "continuous":
        return iou_3d_symmetric(R1, t1, size1, R2, t2, size2, axis=sym.axis_name, tol=tol)
    if sym.kind == "any":
        raise ValueError("symmetry 'any': the maximum IoU over every rotation has no certified "
                         "computation in posebench (label the object with an axis instead)")
    lead, R1, t1, s1, R2, t2, s2 = _prepare("iou_3d_symmetry", R1, t1, size1, R2, t2, size2)
    best = None
    for perm, D in _box_classes(sym):
        if perm is not None:
            v = _iou_flat(R1, t1, s1[:, list(perm)], R2, t2, s2)
        else:
            v = _iou_flat(_rotations(R1 @ D, "R1"), t1, s1, R2, t2, s2)
        best = v if best is None else np.maximum(best, v)
    return _finish(best, lead)


@functools.lru_cache(maxsize=256)
def _box_classes(sym) -> tuple:
    """The rotations of a finite symmetry that give different boxes: ``(perm, None)`` for a
    signed permutation matrix (box ``R1 @ D`` = box ``R1`` with extents ``size1[perm]``),
    ``(None, D)`` for another rotation (one per class ``D @ diag(+-1, +-1, +-1)``, which all
    give the same box); identity first."""
    out, perms, general = [], set(), []
    for D in sym.rotation_set:
        nz = D != 0
        if nz.sum(axis=1).tolist() == [1, 1, 1] and bool(np.all(np.abs(D[nz]) == 1.0)):
            perm = tuple(int(j) for j in np.argmax(nz, axis=1))
            if perm not in perms:
                perms.add(perm)
                out.append((perm, None))
        elif not any(np.abs((G.T @ D) - np.diag(np.diag(G.T @ D))).max() < 1e-12
                     for G in general):
            general.append(np.array(D))
            out.append((None, np.array(D)))
    return tuple(out)


#: Pairs per block of :func:`iou_3d_symmetric` (bounds the memory of the interval lists).
_SYM_BLOCK = 2048
_SYM_GRID = 12      # initial uniform samples of the period
_SYM_LEVELS = 60     # bisection levels at most (2^-60 of a grid step: far below float64 angles)


class _SymPairs:
    """Per-pair geometry of the symmetric search, in box 1's frame at ``theta = 0`` (box 1 the
    axis-aligned ``[-a, a]``, box 2 ``(R, c, b)``, unit-sized as in :func:`_relative`), with
    ``ax`` the symmetry axis and ``i, j`` the two others (``i = ax + 1``, ``j = ax + 2``).

    Turning box 1 about its axis moves only its four side faces; only their parts within box 2's
    extent along the axis, the height ``hy`` (independent of theta), can meet box 2."""

    def __init__(self, ax, R1, t1, s1, R2, t2, s2):
        self.ax, self.i, self.j = ax, (ax + 1) % 3, (ax + 2) % 3
        self.R, self.c, self.a, self.b, _ = _relative(R1, t1, s1, R2, t2, s2)
        inv = 1.0 / np.maximum(_max3(s1.T), _max3(s2.T))
        # volumes as in _iou_flat (so that theta = 0 gives iou_3d's number)
        self.v1 = (s1[:, 0] * inv) * (s1[:, 1] * inv) * (s1[:, 2] * inv)
        self.v2 = (s2[:, 0] * inv) * (s2[:, 1] * inv) * (s2[:, 2] * inv)
        S = self.v1 + self.v2
        self.gmax = S / np.maximum(self.v1, self.v2) ** 2      # max of dIoU/dV, V in [0, Vmin]
        a, i, j = self.a, self.i, self.j
        self.rho = np.hypot(a[i], a[j])                        # box 1's corners from the axis
        ext = (np.abs(self.R[ax]) * self.b).sum(axis=0)         # box 2's half extent on the axis
        ylo = np.maximum(-a[ax], self.c[ax] - ext)
        yhi = np.minimum(a[ax], self.c[ax] + ext)
        scale = _max3(self.a) + _max3(self.b) + _max3(np.abs(self.c))
        self.apart = yhi - ylo <= _REL_TOL * scale             # apart for every theta
        self.hy = np.maximum(yhi - ylo, 0.0)
        self.yc = 0.5 * (ylo + yhi)
        # side faces, by the axis of their normal (i, j): half width along the turning tangent
        # (at), distance from the axis (aF), int |z| dA over the face, longest chord
        self.aF = np.stack((a[i], a[j]))
        self.at = np.stack((a[j], a[i]))
        self.flux = self.hy * self.at ** 2
        self.chord = np.hypot(2.0 * self.at, self.hy)
        # box 2's normals r_m (columns of R): r_m . c, r_m x c, (e_ax x r_m) . c, and box 2's
        # half extent along e_ax x r_m, b_{m+1} |C_{m+2}| + b_{m+2} |C_{m+1}| (C = r . e_ax)
        R, c = self.R, self.c
        self.rc = (R * c[:, None]).sum(axis=0)                 # (3m, n)
        self.rxc = np.cross(R, c[:, None], axis=0)              # (3, 3m, n)
        C = np.abs(R[ax])
        self.rB_e = self.b[_NX] * C[_PV] + self.b[_PV] * C[_NX]
        # everything bounds() reads per pair, one row per quantity: one gather per call
        parts = (self.R.reshape(9, -1), self.c, self.b, self.aF, self.at, self.hy[None],
                 self.yc[None], self.rho[None], self.rxc.reshape(9, -1), self.chord, self.rc,
                 self.rB_e, self.flux)
        self._rows = np.concatenate(parts, axis=0)
        ends = np.cumsum([0] + [x.shape[0] for x in parts])
        self._at = [slice(lo, hi) for lo, hi in zip(ends[:-1], ends[1:])]

    def iou(self, p, th):
        """IoU of pair(s) ``p (K,)`` with box 1 turned by ``th (K,)``: box 2 turned by ``-th``
        in box 1's frame."""
        ax, i, j = self.ax, self.i, self.j
        co, si = np.cos(th), np.sin(th)
        R = self.R[:, :, p]
        c = self.c[:, p]
        Rt = np.empty_like(R)
        ct = np.empty_like(c)
        Rt[ax], ct[ax] = R[ax], c[ax]
        Rt[i] = co * R[i] + si * R[j]
        Rt[j] = co * R[j] - si * R[i]
        ct[i] = co * c[i] + si * c[j]
        ct[j] = co * c[j] - si * c[i]
        vol = _volume_rel(Rt, ct, self.a[:, p], self.b[:, p])
        return np.clip(vol / (self.v1[p] + self.v2[p] - vol), 0.0, 1.0)

    def bounds(self, p, mid, h):
        """``(L, K)`` for the intervals ``mid +- h`` of pairs ``p``, in volume units:
        ``|dV/dtheta| <= L`` and ``|d2V/dtheta2| <= K`` (``K = inf`` where not bounded) on the
        whole interval (``docs/metrics.md``, "Certified symmetric IoU").

        Per side face ``F`` (clipped to the height ``hy``; normal ``n``, turning tangent
        ``t = e_ax x n``): if a separating axis (10 candidates: ``n``, box 2's normals ``r_m``,
        ``e_ax x r_m``, ``t x r_m``) keeps ``F`` and box 2 farther apart than ``F``'s points can
        travel on the interval (``rho h``), or if no plane of box 2 can cut ``F`` (it then lies
        inside box 2, and its flux ``int z dA`` is 0), ``F`` adds nothing. Otherwise it adds
        ``hy at^2`` to ``L`` and, for each plane of box 2 that may cut it, the bound on
        ``int |z| |v| dl`` over the cut segment to ``K``. In the frame ``(n, t, e_ax)`` box 2's
        normal ``r_m`` has components ``(D_m, B_m, C_m)``; every projection is one of them.
        """
        ax, i, j = self.ax, self.i, self.j
        co, si = np.cos(mid), np.sin(mid)
        G = np.take(self._rows, p, axis=1)
        kernel = _kernel()
        if kernel is not None and G.shape[0] == 41:     # the same arithmetic, compiled
            n = p.shape[0]
            L, K = np.empty(n), np.empty(n)
            h = np.ascontiguousarray(np.broadcast_to(np.asarray(h, dtype=np.float64), (n,)))
            kernel.bounds(ax, n, G, np.ascontiguousarray(co), np.ascontiguousarray(si), h, L, K)
            return L, K
        (R, c, b, aF, at, hy, yc, rho, w, chord, rc, rB_e, flux) = (G[s] for s in self._at)
        K_ = p.shape[0]
        R = R.reshape(3, 3, K_)                             # R[k, m]: component k of r_m
        w = w.reshape(3, 3, K_)                             # r_m x c, (3, 3m, K)
        hy, yc = hy[0], yc[0]
        slack = rho[0] * h                                  # travel of box 1's points
        # faces along Rot e_i (t = Rot e_j) and along Rot e_j (t = -Rot e_i): (2, 3m, K)
        d0 = co * R[i] + si * R[j]
        d1 = co * R[j] - si * R[i]
        D = np.stack((d0, d1))
        B = np.stack((d1, -d0))
        Cs = R[ax]                                          # signed, (3m, K)
        C = np.abs(Cs)
        tw = np.stack((co * w[j] - si * w[i], -(co * w[i] + si * w[j])))   # t . (r_m x c)
        nc = np.stack((co * c[i] + si * c[j], co * c[j] - si * c[i]))       # n . c, (2, K)
        aD, aB = np.abs(D), np.abs(B)
        bb = b                                              # (3m, K)
        rB_n = (b[None] * aD).sum(axis=1)                   # (2, K)
        rB_t = b[_NX] * aB[:, _PV] + b[_PV] * aB[:, _NX]    # (2, 3m, K)
        exc = w[ax]
        n_e = np.sqrt(np.maximum(1.0 - C * C, 0.0))
        n_t = np.sqrt(np.maximum(1.0 - B * B, 0.0))
        sin_max = n_e
        Dmax = np.minimum(aD + h, sin_max)                  # rates of change <= 1
        Bmax = np.minimum(aB + h, sin_max)
        Bmin = np.maximum(aB - h, 0.0)
        nmin = np.sqrt(np.maximum(1.0 - Dmax * Dmax, C * C))  # |grad of the cut| in the face
        with np.errstate(divide="ignore", invalid="ignore"):
            # int over the cut segment of |z| |v| dl, |v| <= (aF |B| + |z| |D|) / |grad|
            t1 = (aF * at)[:, None] * np.minimum(np.minimum(chord, hy)[:, None],
                                                 at[:, None] * Bmax / C)
            t2 = Dmax * np.minimum(np.minimum((at * at * chord)[:, None] / nmin,
                                              (at ** 3)[:, None] / (1.5 * C)),
                                   (hy * at * at)[:, None] / Bmin)
        seg = t1 + t2                                       # (2, 3m, K)
        rF_r = at[:, None] * aB + 0.5 * hy * C              # the clipped face on r_m
        L = np.zeros(p.shape[0])
        K = np.zeros(p.shape[0])
        with np.errstate(divide="ignore", invalid="ignore"):
            for sgn in (1.0, -1.0):                         # the faces +-n
                sa = sgn * aF                               # (2, K)
                far = np.abs(sa - nc) - rB_n > slack        # axis n
                q = sa[:, None] * D + yc * Cs - rc          # face centre on r_m, minus r_m . c
                far |= (np.abs(q) - rF_r - bb > slack).any(axis=1)
                g = (np.abs(-sa[:, None] * B - exc) - at[:, None] * aD - rB_e) / n_e
                far |= (np.where(n_e > 1e-9, g, -np.inf) > slack).any(axis=1)
                g = (np.abs(sa[:, None] * Cs - yc * D - tw) - 0.5 * hy * aD - rB_t) / n_t
                far |= (np.where(n_t > 1e-9, g, -np.inf) > slack).any(axis=1)
                # box 2's planes m that may cut the face on the interval
                r = rF_r + slack
                cut = ((q + r >= bb) & (q - r <= bb)).astype(float) + ((q - r <= -bb) &
                                                                        (q + r >= -bb))
                meets = ~far & (cut > 0).any(axis=1)        # else outside, or inside box 2
                L += np.where(meets, flux, 0.0).sum(axis=0)
                K += np.where(meets, (np.where(cut > 0, seg, 0.0) * cut).sum(axis=1),
                              0.0).sum(axis=0)
        return L, K


def _interval_bound(fu, fv, w, L, K):
    """Upper bound of ``f`` on ``[u, u + w]`` given its end values, ``|f'| <= L`` and
    ``f'' >= -K``: the smaller of the Piyavskii-Shubert cone bound and the maximum of the
    linear interpolation plus ``K (x - u)(v - x) / 2``."""
    ub1 = 0.5 * (fu + fv + L * w)
    s = (fv - fu) / w
    fin = np.isfinite(K)
    Kf = np.where(fin, K, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.clip(0.5 * w + s / Kf, 0.0, w)           # K = 0: the larger end (x = 0 or w)
    ub2 = np.where(fin, fu + s * x + 0.5 * Kf * x * (w - x), np.inf)
    return np.minimum(ub1, ub2)


def _symmetric_bb(ax, R1, t1, s1, R2, t2, s2, tol):
    """Branch and bound over ``theta`` for validated pairs ``R (N, 3, 3)``, ``t, s (N, 3)``.
    Returns ``(best (N,), theta (N,))``."""
    N = t1.shape[0]
    if N == 0:
        return np.zeros(0), np.zeros(0)
    P = _SymPairs(ax, R1, t1, s1, R2, t2, s2)
    i, j = P.i, P.j
    square = np.isclose(s1[:, i], s1[:, j], rtol=1e-12, atol=0.0)
    period = np.where(square, 0.5 * np.pi, np.pi)
    # starting points: theta = 0, a uniform grid and, for each axis of box 2 within _GRAZE of
    # perpendicular to the symmetry axis, the angles aligning box 1's axis i (or j) with it:
    # turned there, faces of the two boxes are (nearly) parallel and the IoU may peak at a kink
    # (a box turned exactly about the shared axis reaches 1 exactly there). Other alignments
    # are not special points (and evaluating them takes the slow degenerate-line checks).
    cand = np.arctan2(P.R[j], P.R[i]).T                                  # (N, 3m)
    cand = np.where(np.abs(P.R[ax]).T < _GRAZE, cand, np.nan)
    pts = np.concatenate(((np.arange(_SYM_GRID) / _SYM_GRID)[None] * period[:, None],
                          cand % period[:, None], (cand + 0.5 * np.pi) % period[:, None]),
                         axis=1)
    pts = np.sort(pts, axis=1)                               # pts[:, 0] = 0, NaNs (unused) last
    n0 = pts.shape[1]
    ok = np.isfinite(pts)
    fp = np.full((N, n0), -np.inf)
    fp[ok] = P.iou(np.repeat(np.arange(N), n0)[ok.reshape(-1)], pts[ok])
    k = fp.argmax(axis=1)
    best = fp[np.arange(N), k]
    best_th = pts[np.arange(N), k]
    # intervals between consecutive points (the last one wraps around the period)
    nxt = np.arange(1, n0 + 1)[None]
    wrap = nxt >= ok.sum(axis=1)[:, None]
    nxt = np.minimum(nxt, n0 - 1)
    v = np.where(wrap, pts[:, :1] + period[:, None], np.take_along_axis(pts, nxt, axis=1))
    fv = np.where(wrap, fp[:, :1], np.take_along_axis(fp, nxt, axis=1)).reshape(-1)
    u, v, fu = pts.reshape(-1), v.reshape(-1), fp.reshape(-1)
    pid = np.repeat(np.arange(N), n0)
    with np.errstate(invalid="ignore"):
        w = v - u
        keep = ok.reshape(-1) & (w > 0) & ~P.apart[pid]
    pid, u, w, fu, fv = pid[keep], u[keep], w[keep], fu[keep], fv[keep]
    LV = KV = None       # bounds inherited from the parent interval (valid on its halves)
    for _ in range(_SYM_LEVELS):
        if pid.size == 0:
            break
        if LV is not None:
            # first the parent's bounds (no new work); fresh ones only where they do not prune
            live = _sym_live(P, pid, fu, fv, w, LV, KV, best, tol)
            pid, u, w, fu, fv = pid[live], u[live], w[live], fu[live], fv[live]
            if pid.size == 0:
                break
        h = 0.5 * w
        LV, KV = P.bounds(pid, u + h, h)
        live = _sym_live(P, pid, fu, fv, w, LV, KV, best, tol)
        if not live.any():
            break
        pid, u, h, fu, fv = pid[live], u[live], h[live], fu[live], fv[live]
        LV, KV = LV[live], KV[live]
        mid = u + h
        fm = P.iou(pid, mid)
        np.maximum.at(best, pid, fm)
        won = fm == best[pid]
        best_th[pid[won]] = mid[won]
        pid = np.concatenate((pid, pid))
        u = np.concatenate((u, mid))
        w = np.concatenate((h, h))
        fu, fv = np.concatenate((fu, fm)), np.concatenate((fm, fv))
        LV, KV = np.concatenate((LV, LV)), np.concatenate((KV, KV))
    return best, best_th % period


def _sym_live(P, pid, fu, fv, w, LV, KV, best, tol):
    """Intervals whose upper bound (from ``|dV/dtheta| <= LV``, ``|d2V/dtheta2| <= KV``) may
    still exceed the pair's best value by more than ``tol``."""
    # dIoU/dV = S / (S - V)^2 <= gmax; then again with V bounded by the first bound
    g = P.gmax[pid]
    ub = np.minimum(0.5 * (fu + fv + g * LV * w), 1.0)
    S = P.v1[pid] + P.v2[pid]
    g = np.minimum(g, S / (S - ub * S / (1.0 + ub)) ** 2)
    return _interval_bound(fu, fv, w, g * LV, g * KV) > best[pid] + tol
