"""Shapes: the predicted shape files named by the ``shape`` column of a submission, and the
ground-truth shapes of the datasets (``docs/format.md``, section *Shapes*).

Predicted shapes
    A prediction row may name a file relative to its CSV's folder: ``.npy`` (an ``(N, 3)``
    float array, ``np.load`` without pickles), ``.ply`` (point cloud or mesh, via trimesh) or
    ``.obj`` (``v`` / ``f`` lines). Points are in the **object frame of the predicted pose**
    (``x_cam = R @ x_obj + t``), **metres**. A mesh is turned into points by seeded area-weighted
    sampling (:func:`metrics.shape.sample_surface`). Checked: the path stays inside the folder
    (also through symlinks), the file exists, has a known suffix, at most
    :data:`MAX_SHAPE_BYTES` bytes and :data:`MAX_SHAPE_POINTS` points, finite values, and no
    coordinate beyond 5 m ("looks like millimetres").

Ground-truth shapes (:class:`GTShapes`)
    ``synth``: ``<test_set>/obj_models/<cat>/<obj>.obj`` (canonical frame, metres; the object is
    the video's: ``<cat>/<obj>`` of the image id). ``real275``: the NOCS ``obj_models/real_test/
    <model>.obj`` next to the Shape-Prior ``data/`` folders (metres, with ``<model>.txt`` holding
    the box extents), the model of each GT object from its label's ``model_list``.
    ``camera25``: ``obj_models/val/<synset>/<model>/model.obj`` (ShapeNet, already NOCS-normalised;
    z flipped into the NOCS frame as Shape-Prior does). ``wild6d``: the release has no GT
    shapes. Each model gives NOCS-normalised points (divided by its box diagonal; Shape-Prior's
    re-centring of mugs applied for real275 / camera25, from ``obj_models/mug_meta.pkl`` when
    present) and metric points in the GT pose's object frame.

No torch; trimesh is imported only to read ``.ply``.
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from posebench.errors import PosebenchError

__all__ = [
    "MAX_SHAPE_BYTES", "MAX_SHAPE_POINTS", "SHAPE_SUFFIXES", "DEFAULT_SAMPLES",
    "check_shape_cell", "read_shape_points", "prediction_shape_paths", "read_obj_triangles",
    "GTShapes", "NOCS_SYNSETS", "shape_seed",
]

#: Largest shape file accepted (bytes).
MAX_SHAPE_BYTES = 64 * 2 ** 20
#: Largest number of points (or mesh vertices / faces) accepted in one shape file.
MAX_SHAPE_POINTS = 1_000_000
#: Accepted shape file suffixes.
SHAPE_SUFFIXES = (".npy", ".ply", ".obj")
#: Points sampled from a mesh (predicted meshes and GT models) unless told otherwise.
DEFAULT_SAMPLES = 10_000
#: A coordinate beyond this many metres is refused as "looks like millimetres".
MAX_COORD_M = 5.0

#: ShapeNet synset folder of each NOCS category (CAMERA25 ``obj_models/val/<synset>/``).
NOCS_SYNSETS = {"bottle": "02876657", "bowl": "02880940", "camera": "02942699",
                "can": "02946921", "laptop": "03642806", "mug": "03797390"}


def shape_seed(key: str, seed: int = 0) -> int:
    """A sampling seed that depends only on ``key`` (a file or model name) and ``seed``, so a
    shape is sampled the same way whatever else is scored with it."""
    return (zlib.crc32(str(key).encode("utf-8")) + 1_000_003 * int(seed)) & 0xFFFFFFFF


# ----------------------------------------------------------------------------------------------
# predicted shapes


def check_shape_cell(cell: str, folder) -> str:
    """Validate one ``shape`` cell of a CSV in ``folder``.

    Returns ``""`` for an empty cell (no shape) or the resolved absolute path of the file.
    Raises ``ValueError`` (one line) for an absolute path, a path leaving ``folder`` (also
    through a symlink), a missing file, a folder, an unknown suffix or a file larger than
    :data:`MAX_SHAPE_BYTES`. The content is checked by :func:`read_shape_points`.
    """
    s = cell.strip()
    if not s:
        return ""
    rel = Path(s)
    if rel.is_absolute() or s.startswith(("/", "\\")) or (len(s) > 1 and s[1] == ":"):
        raise ValueError(f"'{s}' is an absolute path; name the file relative to the folder of "
                         "the predictions CSV")
    if rel.suffix.lower() not in SHAPE_SUFFIXES:
        raise ValueError(f"'{s}': unknown shape file type (expected "
                         f"{', '.join(SHAPE_SUFFIXES)})")
    root = Path(folder).resolve()
    target = (root / rel).resolve()
    try:
        target.relative_to(root)
    except ValueError:
        raise ValueError(f"'{s}' points outside the submission folder (through '..' or a "
                         "symlink); shape files must lie inside it") from None
    if not target.exists():
        raise ValueError(f"'{s}': no such file (relative to {root.name}/)")
    if not target.is_file():
        raise ValueError(f"'{s}' is not a file")
    size = target.stat().st_size
    if size > MAX_SHAPE_BYTES:
        raise ValueError(f"'{s}' has {size} bytes, more than the {MAX_SHAPE_BYTES} accepted")
    return str(target)


def _where(source: str):
    """``(file, row)`` of a ``"file:row"`` provenance string (``(source, None)`` otherwise)."""
    f, _, r = str(source).rpartition(":")
    return (f, int(r)) if f and r.isdigit() else (str(source) or None, None)


def read_shape_points(path, *, source: str = "", n_samples: int = DEFAULT_SAMPLES,
                      seed: int = 0) -> np.ndarray:
    """The points of a predicted shape file, ``(N, 3)`` float64 metres, object frame.

    Args:
        path: the file (as returned by :func:`check_shape_cell`).
        source: ``"file:row"`` of the prediction, for error messages.
        n_samples: points sampled from a mesh (a point cloud is used as it is).
        seed: sampling seed (combined with the file name, :func:`shape_seed`).

    Raises:
        PosebenchError: naming the CSV, the row and field ``shape``: unreadable file, not
            ``(N, 3)`` floats, no points, too many points, NaN/inf, millimetre-looking values.
    """
    from metrics.shape import sample_surface

    p = Path(path)
    file, row = _where(source)
    name = p.name

    def fail(msg):
        return PosebenchError(f"{name}: {msg}", file=file or p, row=row, field="shape")

    import io

    from posebench.fileio import read_input

    try:  # regular files only, never blocking, at most MAX_SHAPE_BYTES (a FIFO, a device ...)
        raw = read_input(p, max_bytes=MAX_SHAPE_BYTES, what="shape file")
    except PosebenchError as err:
        raise fail(err.message) from None
    suffix = p.suffix.lower()
    tri = None
    if suffix == ".npy":
        try:
            arr = np.load(io.BytesIO(raw), allow_pickle=False)
        except (OSError, ValueError, EOFError) as exc:
            raise fail(f"not a readable .npy array without pickles ({_one_line(exc)})") from None
        if not isinstance(arr, np.ndarray) or arr.dtype.kind != "f":
            raise fail(f"expected an (N, 3) float array, got dtype {getattr(arr, 'dtype', '?')}")
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise fail(f"expected an (N, 3) float array, got shape {tuple(arr.shape)}")
        pts = arr.astype(np.float64)
    elif suffix == ".obj":
        try:
            verts, tri_idx = read_obj_triangles(p, text=raw.decode("utf-8", errors="replace"))
        except ValueError as exc:
            raise fail(str(exc)) from None
        pts = verts
        if len(tri_idx):
            tri = (verts, tri_idx)
    elif suffix == ".ply":
        pts, tri = _read_ply(io.BytesIO(raw), fail)
    else:
        raise fail(f"unknown shape file type (expected {', '.join(SHAPE_SUFFIXES)})")
    if pts.shape[0] == 0:
        raise fail("holds no points")
    if pts.shape[0] > MAX_SHAPE_POINTS or (tri is not None and len(tri[1]) > MAX_SHAPE_POINTS):
        raise fail(f"more than {MAX_SHAPE_POINTS} points or faces")
    if not np.all(np.isfinite(pts)):
        raise fail("contains NaN or inf")
    big = float(np.max(np.abs(pts)))
    if big > MAX_COORD_M:
        raise fail(f"a coordinate is {big:g} m from the object origin; shapes are in metres "
                   "(looks like millimetres: divide by 1000)")
    if tri is not None:
        verts, faces = tri
        triangles = verts[faces]
        try:
            return sample_surface(triangles, n_samples, seed=shape_seed(name, seed))
        except ValueError:
            pass  # a mesh of zero area: use its vertices
    return pts


def prediction_shape_paths(pred) -> np.ndarray:
    """The shape file of every prediction row: ``(N,)`` object array of resolved paths, ``""``
    where the row names none.

    Args:
        pred: a :class:`posebench.records.BoxTable` read from CSV files (its ``source`` is
            ``"file:row"``, the 1-based data row as :func:`posebench.formats.predictions.read_csv`
            counts it). Rows from other sources (results pickles) have no shape.

    The ``shape`` column of each CSV is read again here (the reader checked it already), so the
    common tables stay as they are.
    """
    import csv
    import io

    n = len(pred)
    out = np.full(n, "", dtype=object)
    cols: dict[str, list | None] = {}
    for i in range(n):
        file, row = _where(pred.source[i])
        if file is None or row is None:
            continue
        if file not in cols:
            cols[file] = None
            try:
                text = Path(file).read_bytes().decode("utf-8-sig")
            except (OSError, UnicodeDecodeError):
                continue
            reader = csv.reader(io.StringIO(text, newline=""))
            header = None
            for header in reader:
                if header and any(h.strip() for h in header):
                    break
            names = [h.strip().lower() for h in (header or [])]
            if "shape" in names:
                j = names.index("shape")
                recs = [rec for rec in reader if rec and not (len(rec) == 1 and not rec[0].strip())]
                cols[file] = [rec[j] if j < len(rec) else "" for rec in recs]
        cells = cols[file]
        if cells is None or not 1 <= row <= len(cells):
            continue
        try:
            out[i] = check_shape_cell(cells[row - 1], Path(file).parent)
        except ValueError as exc:
            raise PosebenchError(str(exc), file=file, row=row, field="shape") from None
    return out


def _read_ply(fh, fail):
    try:
        import trimesh
    except ImportError:  # pragma: no cover - trimesh is a dependency
        raise fail("reading .ply needs trimesh") from None
    try:
        geom = trimesh.load(fh, file_type="ply", process=False)
    except Exception as exc:  # noqa: BLE001 - any parser failure is bad input
        raise fail(f"not a readable PLY file ({_one_line(exc)})") from None
    if isinstance(geom, trimesh.Scene):
        geoms = list(geom.geometry.values())
        if not geoms:
            raise fail("holds no points")
        geom = geoms[0] if len(geoms) == 1 else trimesh.util.concatenate(geoms)
    verts = np.asarray(getattr(geom, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = getattr(geom, "faces", None)
    if verts.ndim != 2 or (verts.size and verts.shape[1] != 3):
        raise fail(f"expected 3D vertices, got shape {tuple(verts.shape)}")
    verts = verts.reshape(-1, 3)
    if faces is not None and len(faces):
        faces = np.asarray(faces, dtype=np.int64)
        if faces.ndim != 2 or faces.shape[1] != 3 or faces.min() < 0 or faces.max() >= len(verts):
            raise fail("faces are not triangles indexing the vertices")
        return verts, (verts, faces)
    return verts, None


def _one_line(exc) -> str:
    return " ".join(str(exc).split())[:160]


def read_obj_triangles(path, *, text: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (V, 3) float64, triangles (F, 3) int64, 0-based)`` of a Wavefront OBJ.

    Reads ``v x y z`` and ``f`` lines (``a``, ``a/b``, ``a//c``, ``a/b/c`` tokens, negative
    indices relative to the vertices read so far, polygons fan-triangulated); everything else
    (normals, texture coordinates, materials, groups) is ignored. ``ValueError`` (one line,
    with the line number) for a malformed ``v`` or ``f`` line or an index out of range.
    ``text``: the file's content, already read (``path`` is then only a name).
    """
    verts: list = []
    faces: list = []
    if text is None:
        try:
            text = Path(path).read_text(encoding="utf-8", errors="replace")
        except OSError as exc:
            raise ValueError(f"cannot read ({exc.strerror or exc})") from None
    for lineno, line in enumerate(text.splitlines(), 1):
        if line.startswith("v "):
            parts = line.split()
            try:
                verts.append([float(x) for x in parts[1:4]])
            except ValueError:
                raise ValueError(f"line {lineno}: malformed vertex") from None
            if len(verts[-1]) != 3:
                raise ValueError(f"line {lineno}: a vertex needs 3 coordinates")
        elif line.startswith("f "):
            idx = []
            for tok in line.split()[1:]:
                try:
                    k = int(tok.split("/")[0])
                except ValueError:
                    raise ValueError(f"line {lineno}: malformed face") from None
                k = k - 1 if k > 0 else len(verts) + k
                if k < 0 or k >= len(verts):
                    raise ValueError(f"line {lineno}: face index out of range")
                idx.append(k)
            if len(idx) < 3:
                raise ValueError(f"line {lineno}: a face needs at least 3 vertices")
            faces.extend([idx[0], idx[j], idx[j + 1]] for j in range(1, len(idx) - 1))
        if len(verts) > MAX_SHAPE_POINTS or len(faces) > MAX_SHAPE_POINTS:
            raise ValueError(f"more than {MAX_SHAPE_POINTS} vertices or faces")
    return (np.asarray(verts, dtype=np.float64).reshape(-1, 3),
            np.asarray(faces, dtype=np.int64).reshape(-1, 3))


# ----------------------------------------------------------------------------------------------
# ground-truth shapes


@dataclass(frozen=True)
class ShapeSource:
    """Where and how a dataset keeps its ground-truth meshes (given by
    :meth:`posebench.datasets.base.Dataset.gt_shapes`).

    Attributes:
        obj_models: the folder of the meshes.
        mesh_path: ``(obj_models, category, model key) -> Path`` of one mesh.
        model_from_image_id: the model key is ``<category>/<object>`` of the frame id (synth);
            else it is the Shape-Prior label's ``model_list`` entry of the GT row.
        metric_meshes: the meshes are in metres and the GT box is the mesh's own box.
        flip_z: the meshes' z axis is flipped into the NOCS frame (ShapeNet, as Shape-Prior).
        normalised: the meshes are stored NOCS-normalised (unit box diagonal).
        box_dims_txt: a ``<mesh>.txt`` beside a mesh may hold its 3 box extents (REAL275).
        recentre_mugs: mugs are re-centred on the body axis (Shape-Prior's frame).
        axes: a ``(3, 3)`` matrix taking the meshes' coordinates into the GT poses' object
            frame (``v @ axes.T``), or ``None`` (already in it).
    """

    obj_models: Path
    mesh_path: Callable
    model_from_image_id: bool = False
    metric_meshes: bool = False
    flip_z: bool = False
    normalised: bool = False
    box_dims_txt: bool = False
    recentre_mugs: bool = False
    axes: object = None


def nocs_obj_models(data_root, obj_models=None) -> Path:
    """The NOCS ``obj_models/`` folder: ``obj_models`` if given, else the first of
    ``data_root/obj_models`` and its sibling that exists (the former when neither does)."""
    if obj_models is not None:
        return Path(obj_models)
    root = Path(data_root)
    cands = [root / "obj_models", root.parent / "obj_models"]
    return next((c for c in cands if c.is_dir()), cands[0])


#: Why a dataset's shapes cannot be read without a data root.
NEEDS_DATA_ROOT = ("ground-truth shapes need --data-root (results pickles carry no model names)")


class GTShapes:
    """Ground-truth shapes of one dataset, cached per model.

    Args:
        dataset: ``synth``, ``real275``, ``camera25`` (``wild6d`` has none: :attr:`available`
            is false and :attr:`reason` says so).
        data_root: the ``--data-root`` the GT boxes were read from (synth: the ``test_set/``
            folder; real275 / camera25: the Shape-Prior ``data/`` folder or its ``Real/`` /
            ``CAMERA/``).
        n_samples: points sampled per GT model (area-weighted, seeded by the model name).
        seed: sampling seed.
        obj_models: the NOCS ``obj_models/`` folder (default: ``data/obj_models``, found from
            ``data_root``).

    Attributes:
        available: whether GT shapes can be read at all; ``reason`` says why not.
        notes: remarks (e.g. mugs re-centred without ``mug_meta.pkl``).
    """

    def __init__(self, dataset: str, data_root, *, n_samples: int = DEFAULT_SAMPLES,
                 seed: int = 0, obj_models=None):
        self.dataset = str(dataset)
        self.data_root = None if data_root is None else Path(data_root)
        self.n_samples = int(n_samples)
        self.seed = int(seed)
        self.notes: list[str] = []
        self._cache: dict = {}
        self._meshes: dict = {}   # (cat, key) -> NOCS-normalised vertices, faces (for mesh())
        self._labels: dict = {}
        self._mug_meta = None
        self.available, self.reason = True, ""
        from posebench.datasets.registry import get_dataset

        try:
            src, reason = get_dataset(self.dataset).gt_shapes(self.data_root, obj_models)
        except PosebenchError:
            src, reason = None, f"no ground-truth shapes known for dataset '{self.dataset}'"
        self.source: ShapeSource | None = src
        self.obj_models = None if src is None else src.obj_models
        if src is None:
            self.available, self.reason = False, reason
        if self.available and not self.obj_models.is_dir():
            self.available = False
            self.reason = f"no obj_models/ folder with the ground-truth meshes ({self.obj_models})"

    # -- per GT row ---------------------------------------------------------------------------

    def model_of(self, gt, i: int) -> str:
        """The model key of GT row ``i`` of ``gt`` (a :class:`posebench.records.BoxTable`)."""
        if self.source.model_from_image_id:
            parts = str(gt.image_id[i]).split("/")
            return f"{parts[0]}/{parts[1]}"
        label_path, _, local = str(gt.source[i]).rpartition(":")
        label = self._label(label_path)
        models = label.get("model_list") if isinstance(label, dict) else None
        try:
            name = models[int(local)]
        except (TypeError, IndexError, ValueError, KeyError):
            raise PosebenchError("no model_list entry for this object: GT shapes need the "
                                 "Shape-Prior labels' model_list", file=label_path,
                                 row=int(local) + 1 if local.isdigit() else None,
                                 field="model_list") from None
        if isinstance(name, bytes):
            name = name.decode("utf-8", "replace")
        return str(name)

    def points(self, gt, i: int) -> tuple[np.ndarray, np.ndarray]:
        """``(nocs (M, 3), metric (M, 3))`` GT points of GT row ``i``: NOCS-normalised (unit
        box diagonal) and metres, both in the object frame of the GT pose."""
        key = self.model_of(gt, i)
        cat = str(gt.category[i])
        nocs, diag = self._model(cat, key)
        return nocs, nocs * self._scale(gt, i, nocs, diag)

    def mesh(self, gt, i: int) -> tuple[np.ndarray, np.ndarray]:
        """``(vertices (V, 3), faces (F, 3))`` of GT row ``i``'s mesh, metres, in the object
        frame of the GT pose: placed exactly as :meth:`points` places its points (the same axes,
        normalisation, mug re-centring and scale), so ``R @ v + t`` is the posed GT mesh."""
        key = self.model_of(gt, i)
        cat = str(gt.category[i])
        nocs, diag = self._model(cat, key)
        verts, faces = self._meshes[(cat, key)]
        return verts * self._scale(gt, i, nocs, diag), faces

    def _scale(self, gt, i: int, nocs: np.ndarray, diag: float) -> float:
        """The factor from NOCS-normalised to metric coordinates of GT row ``i``."""
        if self.source.metric_meshes:
            return diag  # metric meshes: the GT box is the mesh's own box
        M = np.asarray(gt.RT[i][:3, :3], dtype=np.float64)
        scale = float(np.cbrt(np.linalg.det(M)))
        if abs(scale - 1.0) <= 1e-9:  # a pure rotation: metric scale from the box
            scale = float(np.linalg.norm(gt.size[i])) / max(
                float(np.linalg.norm(2 * np.abs(nocs).max(axis=0))), 1e-12)
        return scale

    # -- models ---------------------------------------------------------------------------------

    def _model(self, cat: str, key: str):
        ck = (cat, key)
        if ck not in self._cache:
            self._cache[ck] = self._load_model(cat, key)
        return self._cache[ck]

    def _load_model(self, cat: str, key: str):
        from metrics.shape import sample_surface

        src = self.source
        path = src.mesh_path(self.obj_models, cat, key)
        if not path.is_file():
            raise PosebenchError(f"ground-truth mesh of '{key}' missing", file=path)
        try:
            verts, faces = read_obj_triangles(path)
        except ValueError as exc:
            raise PosebenchError(str(exc), file=path) from None
        if len(faces) == 0:
            raise PosebenchError("the ground-truth mesh has no faces", file=path)
        if src.flip_z:
            verts = verts * np.array([1.0, 1.0, -1.0])  # into the NOCS frame, as Shape-Prior
        if src.axes is not None:
            verts = verts @ np.asarray(src.axes, dtype=np.float64).T
        ext = verts.max(axis=0) - verts.min(axis=0)
        if src.box_dims_txt:
            txt = path.with_suffix(".txt")
            if txt.is_file():
                try:
                    dims = np.array(txt.read_text(encoding="utf-8").split(), dtype=np.float64)
                except (OSError, ValueError):
                    raise PosebenchError("expected the 3 box extents of the model",
                                         file=txt) from None
                if dims.shape != (3,) or not np.all(np.isfinite(dims)) or np.any(dims <= 0):
                    raise PosebenchError("expected the 3 box extents of the model", file=txt)
                ext = dims
        diag = float(np.linalg.norm(ext))
        if not diag > 0:
            raise PosebenchError("the ground-truth mesh is a single point", file=path)
        try:
            pts = sample_surface(verts[faces], self.n_samples,
                                 seed=shape_seed(f"{cat}/{key}", self.seed))
        except ValueError as exc:
            raise PosebenchError(str(exc), file=path) from None
        if src.normalised:
            nocs, vn = pts, verts  # stored NOCS-normalised (ShapeNet)
            diag = 1.0
        else:
            nocs, vn = pts / diag, verts / diag
        if cat == "mug" and src.recentre_mugs:
            shift, scale = self._mug_shift(key, nocs)
            nocs, vn = scale * (nocs + shift), scale * (vn + shift)
        self._meshes[(cat, key)] = (vn, faces)
        return nocs, diag

    def _mug_shift(self, key: str, nocs: np.ndarray) -> tuple[np.ndarray, float]:
        """Shape-Prior re-centres mugs on the body axis (and re-normalises): ``x' = scale (x +
        shift)``; its GT poses are for that frame. ``mug_meta.pkl`` holds its ``[shift,
        scale]``; else it is recomputed from the points ``nocs``."""
        if self._mug_meta is None:
            self._mug_meta = {}
            mp = self.obj_models / "mug_meta.pkl"
            if mp.is_file():
                from posebench.formats.safe_pickle import safe_load

                meta = safe_load(mp)
                self._mug_meta = meta if isinstance(meta, dict) else {}
        entry = self._mug_meta.get(key)
        if entry is not None:
            shift = np.asarray(entry[0], dtype=np.float64).reshape(3)
            scale = float(entry[1])
        else:
            shift = np.array([(nocs[:, 2].min() - nocs[:, 2].max()) / 2 - nocs[:, 0].min(),
                              0.0, 0.0])
            moved = nocs + shift
            scale = 1.0 / float(np.linalg.norm(2 * np.abs(moved).max(axis=0)))
            note = ("mugs re-centred on the body axis from the sampled points (no "
                    "obj_models/mug_meta.pkl); Shape-Prior's own shift may differ slightly")
            if note not in self.notes:
                self.notes.append(note)
        return shift, scale

    def _label(self, label_path: str):
        if label_path not in self._labels:
            from posebench.formats.safe_pickle import safe_load

            self._labels[label_path] = safe_load(label_path)
        return self._labels[label_path]

