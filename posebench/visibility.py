"""The visible fraction of a GT object: its visible (instance) mask against its full, unoccluded
silhouette, the GT mesh rendered at the GT pose (``docs/breakdown.md``, "Visible fraction").

Definition, per GT object::

    fraction = |mask & S & image| / |S|,   clipped to [0, 1]

with ``S`` the silhouette of the GT mesh posed at the GT pose (``x_cam = R @ x_obj + t``) and
projected with the frame's intrinsics, rasterised by :func:`posebench.raster.silhouette` (the
pixels of ``render(..., cull_backfaces=False).mask``: pixel centres, both faces; a closed,
outward-wound mesh by its front faces, which cover the same pixels) on an image *enlarged to
hold the whole projection* (the frame's image extended to the bounding box of the projected
vertices), ``image`` the frame's own pixels and ``mask`` the dataset's visible mask of the
instance. So occlusion (mask pixels missing inside the silhouette) and truncation by the image
border (silhouette pixels outside the image) both count as not visible; mask pixels outside the
silhouette (annotation noise) do not count.

A GT object gets NaN, counted by reason in :attr:`Visibility.counts` (never silently), when its
frame's mask file is missing or unreadable (``missing_mask``; another frame-file failure counts
under its own reason, e.g. ``missing_depth``), its mesh is missing (``missing_mesh``), the label
has no instance id for it (``no_instance``), a mesh vertex is at or behind the camera's near
plane (``behind_camera``), its silhouette is empty (``no_silhouette``) or its projection's box
larger than :data:`MAX_WINDOW` times the image (``too_close``), or a one-mask-per-frame layout
has several GT objects in its frame (``ambiguous_mask``). A GT object with a fraction but over
:data:`OUTSIDE` of its mask outside its silhouette is counted as ``mask_outside_silhouette``
(a misplaced mesh would show there).

Cost: one read of each frame's mask and one render per GT object, in a window of the size of
its projection (not the whole enlarged image); frames are spread over
:func:`posebench.parallel.map_ordered` workers when the caller asked for jobs. No torch.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Visibility", "MAX_WINDOW", "silhouette_window", "visible_fraction",
           "frame_fractions", "is_closed_outward", "REASONS"]

#: A projection whose bounding box holds more than this many times the image's pixels is not
#: rendered (``too_close``).
MAX_WINDOW = 16
#: Why a GT object has no fraction (the keys of :attr:`Visibility.counts`).
REASONS = ("missing_mask", "missing_mesh", "no_instance", "behind_camera", "no_silhouette",
           "too_close", "ambiguous_mask")
#: A GT object with more than this share of its mask outside its silhouette is counted as
#: ``mask_outside_silhouette`` (its fraction is still given: the mask may be sloppy).
OUTSIDE = 0.25
_NEAR = 1e-3
#: Frames per work item of the parallel map (same chunks whatever the job count).
_CHUNK = 32
_MAX_NOTES = 3


@dataclass
class Visibility:
    """What a dataset's ``visible_fractions(data_root, gt)`` returns.

    Attributes:
        values: ``(N,)`` fractions of the rows of ``gt`` (NaN where unknown), or ``None`` when
            the dataset cannot give any (``reason`` says why).
        reason: one line, why there are none.
        counts: ``{reason: number of GT objects}`` without a fraction (:data:`REASONS`), and
            ``frames``, ``renders`` (GT objects rendered), ``mask_outside_silhouette`` (GT
            objects with a fraction and over :data:`OUTSIDE` of their mask outside their
            silhouette: a misplaced mesh or a wrong mask would show here).
        notes: the first few files or rows behind those counts.
        seconds: wall time of the computation.
    """

    values: np.ndarray | None
    reason: str = ""
    counts: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    seconds: float = 0.0

    def block(self) -> dict:
        """What the breakdown's ``visible_fraction`` block adds: ``{"computed": {"frames",
        "renders", "mask_outside_silhouette", "seconds", "no_fraction": {reason: n},
        "notes"}}``."""
        c = dict(self.counts)
        return {"computed": {"frames": int(c.pop("frames", 0)),
                             "renders": int(c.pop("renders", 0)),
                             "mask_outside_silhouette": int(c.pop("mask_outside_silhouette", 0)),
                             "seconds": round(float(self.seconds), 3),
                             "no_fraction": {k: int(v) for k, v in c.items()},
                             "notes": list(self.notes)}}


def is_closed_outward(verts, faces) -> bool:
    """Whether the mesh is closed and consistently wound outwards: every directed edge once and
    its reverse once, and a positive signed volume (then its front faces cover its whole
    silhouette, :func:`posebench.raster.silhouette`)."""
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return False
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    n = int(f.max()) + 1
    fwd = np.unique(e[:, 0] * n + e[:, 1])
    if len(fwd) != len(e):           # a directed edge twice: not consistently wound
        return False
    rev = e[:, 1] * n + e[:, 0]
    if not np.isin(rev, fwd).all():  # an edge without its reverse: open
        return False
    v = np.asarray(verts, dtype=np.float64)[f]
    return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum()) > 0


def silhouette_window(verts, faces, R, t, K, image_size, *, closed: bool = False):
    """The full silhouette of a posed mesh: ``(S, r0, c0)`` with ``S`` the ``(h, w)`` bool
    silhouette on the window whose pixel ``[0, 0]`` is the image's pixel ``[r0, c0]`` (negative
    or beyond the image where the projection leaves it). ``closed``: the mesh is closed and
    outward-wound (:func:`is_closed_outward`), so only its front faces are rasterised. Raises
    ``ValueError`` with a reason of :data:`REASONS` (``behind_camera``, ``too_close``,
    ``no_silhouette``)."""
    from posebench.raster import silhouette

    v = np.asarray(verts, dtype=np.float64)
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64).reshape(3)
    K = np.asarray(K, dtype=np.float64)
    vc = v @ R.T + t
    if len(vc) == 0:
        raise ValueError("no_silhouette")
    if not (vc[:, 2] > _NEAR).all():
        raise ValueError("behind_camera")
    x, y = vc[:, 0] / vc[:, 2], vc[:, 1] / vc[:, 2]
    u = K[0, 0] * x + K[0, 1] * y + K[0, 2]
    w_ = K[1, 1] * y + K[1, 2]
    c0, c1 = int(np.floor(u.min())), int(np.ceil(u.max()))
    r0, r1 = int(np.floor(w_.min())), int(np.ceil(w_.max()))
    W, H = int(image_size[0]), int(image_size[1])
    w, h = c1 - c0 + 1, r1 - r0 + 1
    if w * h > MAX_WINDOW * W * H:
        raise ValueError("too_close")
    Kw = K.copy()
    Kw[0, 2] -= c0
    Kw[1, 2] -= r0
    S = silhouette([(v, np.asarray(faces))], [(R, t)], Kw, (w, h), cull_backfaces=closed)
    if not S.any():
        raise ValueError("no_silhouette")
    return S, r0, c0


def visible_fraction(mask, verts, faces, R, t, K, *, closed: bool = False) -> float:
    """The visible fraction (module docstring) of the mesh ``(verts, faces)`` (object frame,
    metres) posed by ``R, t`` against the ``(H, W)`` bool visible ``mask`` of its frame with
    intrinsics ``K`` (``closed``: as :func:`silhouette_window`'s). Raises ``ValueError`` with a
    reason of :data:`REASONS`."""
    seen, total = _counts(mask, verts, faces, R, t, K, closed)
    return min(seen / total, 1.0)


def _counts(mask, verts, faces, R, t, K, closed=False) -> tuple[int, int]:
    """``(|mask & S & image|, |S|)`` (module docstring)."""
    mask = np.asarray(mask, dtype=bool)
    H, W = mask.shape
    S, r0, c0 = silhouette_window(verts, faces, R, t, K, (W, H), closed=closed)
    h, w = S.shape
    a0, a1 = max(r0, 0), min(r0 + h, H)
    b0, b1 = max(c0, 0), min(c0 + w, W)
    seen = 0
    if a1 > a0 and b1 > b0:
        seen = int((S[a0 - r0:a1 - r0, b0 - c0:b1 - c0] & mask[a0:a1, b0:b1]).sum())
    return seen, int(S.sum())


def frame_fractions(gt, frame_reader, mesh_of, *, what: str = "") -> Visibility:
    """The visible fractions of every row of ``gt`` (a :class:`~posebench.records.BoxTable`).

    Args:
        frame_reader: ``(image_id, rows) -> (masks, K)``: per row of ``rows`` (indices into
            ``gt``, the frame's GT objects) its ``(H, W)`` bool visible mask (or a reason of
            :data:`REASONS` as a string: that row gets NaN), and the frame's intrinsics. It
            raises :class:`posebench.datasets.observation.FrameFailure` (its ``detail`` names
            the file) when the frame's files cannot be read: the frame's rows get NaN, counted
            under its ``reason`` (``missing_mask``, ``missing_depth``, ...).
        mesh_of: ``row -> (verts (V, 3), faces (F, 3))`` in the GT pose's object frame, metres;
            a :class:`~posebench.errors.PosebenchError` is counted as ``missing_mesh``.
        what: a name for the notes.

    Frames are processed in chunks over :func:`posebench.parallel.map_ordered`.
    """
    from posebench.datasets.observation import FrameFailure
    from posebench.errors import PosebenchError
    from posebench.parallel import get_jobs, map_ordered

    t0 = time.perf_counter()
    n = len(gt)
    ids = np.asarray(gt.image_id, dtype=object)
    frames: dict = {}
    for i, f in enumerate(ids.tolist()):
        frames.setdefault(str(f), []).append(i)
    items = list(frames.items())
    chunks = [items[k:k + _CHUNK] for k in range(0, len(items), _CHUNK)]

    closed: dict = {}   # id(faces) -> (faces, closed?): the meshes are cached by the caller

    def is_closed(v, f):
        k = id(f)
        if k not in closed or closed[k][0] is not f:
            closed[k] = (f, is_closed_outward(v, f))
        return closed[k][1]

    def work(chunk):
        out = []   # (row, value, reason, note)
        for image_id, rows in chunk:
            try:
                masks, K = frame_reader(image_id, rows)
            except FrameFailure as err:
                note = err.detail or str(err)
                out.extend((i, np.nan, err.reason or "missing_mask", note) for i in rows)
                continue
            for i, m in zip(rows, masks):
                if isinstance(m, str):
                    out.append((i, np.nan, m, f"{image_id}: GT row {i}"))
                    continue
                try:
                    v, f = mesh_of(i)
                except PosebenchError as err:
                    out.append((i, np.nan, "missing_mesh", err.format()))
                    continue
                try:
                    seen, total = _counts(m, v, f, gt.R[i], gt.t[i], K, is_closed(v, f))
                except ValueError as err:
                    out.append((i, np.nan, str(err), f"{image_id}: GT row {i}"))
                    continue
                n_mask = int(np.count_nonzero(m))
                off = n_mask - seen > OUTSIDE * n_mask   # a misplaced mesh or a wrong mask?
                out.append((i, min(seen / total, 1.0), "", f"{image_id}: GT row {i}" if off
                            else ""))
        return out

    if get_jobs() > 1 and len(chunks) > 1:
        # read every mesh here once, so that the forked workers share them
        for i in range(n):
            try:
                v, f = mesh_of(i)
                is_closed(v, f)
            except PosebenchError:
                pass   # counted by the worker that meets the row
    values = np.full(n, np.nan)
    counts = {"frames": len(items), "renders": 0}
    notes: list[str] = []
    suspect, suspect_notes = 0, []
    for part in map_ordered(work, chunks):
        for i, val, reason, note in part:
            if reason:
                counts[reason] = counts.get(reason, 0) + 1
                note = f"{what + ': ' if what else ''}{reason}: {note}"
                if note not in notes and len(notes) < _MAX_NOTES:
                    notes.append(note)
            else:
                values[i] = val
                counts["renders"] += 1
                if note:
                    suspect += 1
                    if len(suspect_notes) < _MAX_NOTES:
                        suspect_notes.append(note)
    if suspect:
        counts["mask_outside_silhouette"] = suspect
        notes.append(f"{what + ': ' if what else ''}{suspect} GT object(s) with over "
                     f"{OUTSIDE:.0%} of their mask outside the rendered silhouette (a misplaced "
                     f"mesh or a wrong mask?), e.g. {'; '.join(suspect_notes)}")
    return Visibility(values, counts=counts, notes=notes, seconds=time.perf_counter() - t0)
