"""REDWOOD75: 75 annotated Redwood sequences (bottle, bowl, mug), the cpas-toolbox benchmark.

The layout (cpas-toolbox 1.0.0, ``AnnotatedRedwoodDataset``)::

    <root>/<category>/rgbd/<sequence>/rgb/<file>.jpg      RGB, 640 x 480
    <root>/<category>/rgbd/<sequence>/depth/<file>.png    uint16 millimetres, 0 = no depth
    <ann>/annotations.json                                 every annotated sequence (below)
    <ann>/<mesh>                                           a sequence's GT mesh (Redwood frame)

``--data-root`` (or ``$POSEBENCH_REDWOOD75``) is ``<root>``, the folder holding ``bottle/``,
``bowl/`` and ``mug/``. ``<ann>`` is ``<root>`` itself when it holds ``annotations.json``, else
the sibling folder ``redwood75/`` (the toolbox's default pair ``datasets/redwood/`` and
``datasets/redwood75/``). There is one ``annotations.json`` for all sequences (not one per
sequence)::

    {"<sequence>": {"category": "mug", "mesh": "<file>.obj", "scale": [hx, hy, hz],
                    "pose_anns": [{"position": [x, y, z], "orientation": [qx, qy, qz, qw],
                                   "rgb_file": "<file>.jpg", "depth_file": "<file>.png"}, ...]},
     ...}

``position`` is metres and ``orientation`` a scalar-last quaternion, together the pose
object -> OpenCV camera of the sequence's mesh in its own (Redwood) frame; ``scale`` is the
half extents of the box along those axes. The camera is fixed: 640 x 480, ``fx = fy = 525``,
``cx = 319.5``, ``cy = 239.5`` (the toolbox hard-codes it). No masks are in the layout: the
toolbox renders the posed GT mesh and removes pixels whose measured depth is more than 1 cm in
front of it (:meth:`RedwoodFrameRef.observe` does the same with posebench's rasteriser).

One sample is one ``pose_anns`` entry: frame id ``<category>/<sequence>/<rgb file stem>``, one
GT object. The GT loader reads ``annotations.json`` only.

**Object frame.** The toolbox's REDWOOD75 config remaps the object axes to the ShapeNet
convention (``remap_y_axis: -y``, ``remap_x_axis: z``): new = :data:`TO_SHAPENET` @ Redwood,
i.e. x_new = z, y_new = -y, z_new = x; the orientation becomes ``R @ TO_SHAPENET.T``, the
extents ``|TO_SHAPENET @ (2 scale)|``, the position is unchanged. Its REAL275 config maps the
NOCS frame into the same ShapeNet frame (``remap_y_axis: y``, ``remap_x_axis: -z``:
:data:`NOCS_TO_SHAPENET`). posebench's object frame is the NOCS one (y up,
``docs/conventions.md``), so the GT here is remapped by
:data:`TO_NOCS` = ``NOCS_TO_SHAPENET.T @ TO_SHAPENET`` = ``diag(-1, -1, 1)`` (a half turn about
z): ``R_nocs = R_redwood @ TO_NOCS.T``, ``size = |TO_NOCS @ (2 scale)|`` (= ``2 scale``). A pose
in the toolbox's ShapeNet frame is ``R_nocs @ NOCS_TO_SHAPENET.T`` (:func:`nocs_to_shapenet`).
The loader computes ``R_nocs`` by the toolbox's own float steps (:func:`annotation_rotation`),
so that the ``redwood75-cpas`` protocol sees the toolbox's GT rotation exactly.

Symmetry (the toolbox's evaluator): bottle and bowl are continuous about y (``"y"``), a mug has
none (handle visible or not).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from posebench.datasets.base import Dataset
from posebench.datasets.common import GroundTruth
from posebench.errors import Collector, PosebenchError

__all__ = ["CATEGORIES", "K", "WIDTH", "HEIGHT", "TO_SHAPENET", "NOCS_TO_SHAPENET", "TO_NOCS",
           "redwood_to_nocs", "nocs_to_shapenet", "annotations_path", "read_annotations",
           "RedwoodFrameRef", "DATASET"]

CATEGORIES = ("bottle", "bowl", "mug")
WIDTH, HEIGHT = 640, 480
#: The fixed intrinsics (``fx = fy = 525``, ``cx = 319.5``, ``cy = 239.5``).
K = np.array([[525.0, 0.0, 319.5], [0.0, 525.0, 239.5], [0.0, 0.0, 1.0]])
#: ShapeNet object coordinates from Redwood ones (REDWOOD75 config: y -> -y, x -> z).
TO_SHAPENET = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
#: ShapeNet object coordinates from NOCS ones (REAL275 config: y -> y, x -> -z).
NOCS_TO_SHAPENET = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
#: NOCS object coordinates from Redwood ones: ``NOCS_TO_SHAPENET.T @ TO_SHAPENET``.
TO_NOCS = np.diag([-1.0, -1.0, 1.0])

ANNOTATIONS = "annotations.json"
#: the toolbox's name of the annotation folder beside the Redwood root
ANNOTATION_FOLDER = "redwood75"
#: measured depth this far (metres) in front of the rendered GT removes a pixel from the mask
OCCLUSION_MARGIN = 0.01

_ID = re.compile(r"^(bottle|bowl|mug)/([^/\s]+)/([^/\s]+)$")


def redwood_to_nocs(R, half_extents) -> tuple[np.ndarray, np.ndarray]:
    """``(R_nocs (3, 3), size (3,))`` from a Redwood-frame rotation (object -> camera) and the
    annotation's half extents ``scale`` (see the module docstring)."""
    R = np.asarray(R, dtype=np.float64)
    size = np.abs(TO_NOCS @ (2.0 * np.asarray(half_extents, dtype=np.float64)))
    return R @ TO_NOCS.T, size


def nocs_to_shapenet(R, size) -> tuple[np.ndarray, np.ndarray]:
    """``(R_shapenet, size_shapenet)``: a NOCS-frame pose in the toolbox's ShapeNet frame."""
    R = np.asarray(R, dtype=np.float64)
    return R @ NOCS_TO_SHAPENET.T, np.abs(NOCS_TO_SHAPENET @ np.asarray(size, dtype=np.float64))


def quat_to_matrix(q) -> np.ndarray:
    """``(3, 3)`` rotation of a scalar-last quaternion ``(x, y, z, w)`` (normalised first)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(np.asarray(q, dtype=np.float64)).as_matrix()


def _quat_multiply(a, b) -> np.ndarray:
    """Hamilton product of scalar-last quaternions, term by term in this order."""
    ax, ay, az, aw = (float(v) for v in a)
    bx, by, bz, bw = (float(v) for v in b)
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


def annotation_rotation(q) -> np.ndarray:
    """The NOCS-frame GT rotation of an annotation quaternion, by the toolbox's own steps: the
    quaternion as float32 (its tensor), composed with the quaternion of ``TO_SHAPENET.T``
    (``q_new->cam = q_redwood->cam * q_new->redwood``, in float64), its matrix, then
    ``@ NOCS_TO_SHAPENET`` (a signed permutation: exact). Equal to
    ``quat_to_matrix(q) @ TO_NOCS.T`` up to rounding, and to the toolbox's ShapeNet-frame
    rotation column for column (so its y axis is the toolbox's, bit for bit)."""
    from scipy.spatial.transform import Rotation

    q32 = np.asarray(q, dtype=np.float32).astype(np.float64)
    n2o = Rotation.from_matrix(TO_SHAPENET.T).as_quat()
    R_sn = Rotation.from_quat(_quat_multiply(q32, n2o)).as_matrix()
    return R_sn @ NOCS_TO_SHAPENET


def annotations_path(root) -> Path | None:
    """``annotations.json`` of the Redwood root ``root``: in it, else in the sibling
    ``redwood75/`` folder; ``None`` when neither has one."""
    root = Path(root)
    for folder in (root, root.parent / ANNOTATION_FOLDER):
        p = folder / ANNOTATIONS
        if p.is_file():
            return p
    return None


def _vector(value, n, *, file, fld, col):
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        col.add(PosebenchError(f"expected {n} numbers", file=file, field=fld))
        return None
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        col.add(PosebenchError(f"expected {n} finite numbers, got {np.shape(a)}", file=file,
                               field=fld))
        return None
    return a


def read_annotations(root, problems: list | None = None) -> tuple[Path, list[dict]]:
    """The samples of ``annotations.json`` (see the module docstring), in file order.

    Returns:
        ``(path, samples)``; each sample ``{"image_id", "category", "sequence", "mesh",
        "half_extents", "position", "orientation", "rgb_file", "depth_file"}``.

    Raises:
        PosebenchError: no or unreadable ``annotations.json``; a bad entry (naming the sequence
            and field; collected instead when ``problems`` is a list, the entry left out).
    """
    from posebench.jsonio import read_json

    root = Path(root)
    path = annotations_path(root)
    if path is None:
        raise PosebenchError(f"no {ANNOTATIONS} in this folder or in ../{ANNOTATION_FOLDER}/ "
                             "(the REDWOOD75 annotations)", file=root)
    data = read_json(path, what=ANNOTATIONS, lead=f"cannot read {ANNOTATIONS}: ")
    if not isinstance(data, dict):
        raise PosebenchError(f"must hold a JSON object (sequence -> annotation), got "
                             f"{type(data).__name__}", file=path)
    col = Collector(problems)
    out: list[dict] = []
    seen: set = set()
    for seq, entry in data.items():
        if not isinstance(entry, dict):
            col.add(PosebenchError("must be an object", file=path, field=seq))
            continue
        cat = entry.get("category")
        if cat not in CATEGORIES:
            col.add(PosebenchError(f"category {cat!r} is not one of {', '.join(CATEGORIES)}",
                                   file=path, field=f"{seq}.category"))
            continue
        mesh = entry.get("mesh")
        if not isinstance(mesh, str) or not mesh:
            col.add(PosebenchError("must be the mesh's file name", file=path, field=f"{seq}.mesh"))
            continue
        half = _vector(entry.get("scale"), 3, file=path, fld=f"{seq}.scale", col=col)
        if half is None:
            continue
        if np.any(half <= 0):
            col.add(PosebenchError("half extents must be positive", file=path,
                                   field=f"{seq}.scale"))
            continue
        anns = entry.get("pose_anns")
        if not isinstance(anns, list):
            col.add(PosebenchError("must be a list of pose annotations", file=path,
                                   field=f"{seq}.pose_anns"))
            continue
        for i, a in enumerate(anns):
            where = f"{seq}.pose_anns[{i}]"
            if not isinstance(a, dict):
                col.add(PosebenchError("must be an object", file=path, field=where))
                continue
            pos = _vector(a.get("position"), 3, file=path, fld=f"{where}.position", col=col)
            q = _vector(a.get("orientation"), 4, file=path, fld=f"{where}.orientation", col=col)
            if pos is None or q is None:
                continue
            if np.linalg.norm(q) < 1e-6:
                col.add(PosebenchError("quaternion of norm 0", file=path,
                                       field=f"{where}.orientation"))
                continue
            files = [a.get("rgb_file"), a.get("depth_file")]
            if not all(isinstance(f, str) and f and "/" not in f for f in files):
                col.add(PosebenchError("rgb_file and depth_file must be file names", file=path,
                                       field=where))
                continue
            iid = f"{cat}/{seq}/{Path(files[0]).stem}"
            if not _ID.match(iid):
                col.add(PosebenchError(f"frame id {iid!r} is not <category>/<sequence>/<frame>",
                                       file=path, field=where))
                continue
            if iid in seen:
                col.add(PosebenchError(f"frame {iid} is annotated twice", file=path, field=where))
                continue
            seen.add(iid)
            out.append({"image_id": iid, "category": cat, "sequence": seq, "mesh": mesh,
                        "half_extents": half, "position": pos, "orientation": q,
                        "rgb_file": files[0], "depth_file": files[1]})
    return path, out


def load_redwood75(data_root, *, problems: list | None = None,
                   dataset: str = "redwood75") -> GroundTruth:
    """The GT of REDWOOD75 under ``data_root`` (``annotations.json`` only), in the NOCS frame."""
    from posebench.records import BoxTable

    root = Path(data_root)
    if not root.is_dir():
        raise PosebenchError("--data-root is not a folder (expected the Redwood folder holding "
                             "bottle/, bowl/, mug/)", file=root)
    path, samples = read_annotations(root, problems)
    n = len(samples)
    R = np.zeros((n, 3, 3))
    size = np.zeros((n, 3))
    for i, s in enumerate(samples):
        size[i] = redwood_to_nocs(np.eye(3), s["half_extents"])[1]
        R[i] = annotation_rotation(s["orientation"])
    t = np.array([s["position"] for s in samples], dtype=np.float64).reshape(n, 3)
    ids = [s["image_id"] for s in samples]
    gt = BoxTable.from_poses(ids, [s["category"] for s in samples], R, t, size)
    order = np.argsort(np.asarray(ids, dtype=object), kind="stable") if n else np.zeros(0, int)
    frames = sorted(ids)
    counts = {"sequences": len({s["sequence"] for s in samples}), "samples": n}
    for c in CATEGORIES:
        counts[f"samples_{c}"] = sum(1 for s in samples if s["category"] == c)
    return GroundTruth(dataset=dataset, categories=CATEGORIES, frames=frames,
                       gt=gt.take(order), counts=counts,
                       info={"annotations": path.name,
                             "meshes": sorted({s["mesh"] for s in samples})})


@dataclass(frozen=True)
class RedwoodFrameRef:
    """Where one REDWOOD75 sample's files are (the Wild6D-layout ``FrameRef`` counterpart).

    Attributes:
        image_id: ``<category>/<sequence>/<frame>``. category: its category.
        video: the sequence folder ``<root>/<category>/rgbd/<sequence>``.
        stem: the frame's file stem. rgb_file, depth_file: the annotated file names.
        mesh: the GT mesh file. R, t: the GT pose of the mesh in its Redwood frame.
    """

    image_id: str
    category: str
    video: Path
    stem: str
    rgb_file: str
    depth_file: str
    mesh: Path
    R: tuple
    t: tuple

    def path(self, kind: str = "rgb") -> Path:
        """``rgb/<rgb_file>`` or ``depth/<depth_file>`` of the sequence; any other kind (``mask``,
        ``nocs``: the layout has none) ``<kind>/<stem>.png``, which no REDWOOD75 folder holds,
        so a reader reports it missing."""
        if kind == "rgb":
            return self.video / "rgb" / self.rgb_file
        if kind == "depth":
            return self.video / "depth" / self.depth_file
        return self.video / kind / f"{self.stem}.png"

    def gt_mask(self, depth: np.ndarray) -> np.ndarray:
        """The toolbox's GT mask: the posed GT mesh rendered (both faces), minus the pixels whose
        measured depth is more than :data:`OCCLUSION_MARGIN` in front of it."""
        from posebench.datasets.observation import FrameFailure
        from posebench.shapes import read_obj_triangles
        from posebench.raster import render

        try:
            v, f = read_obj_triangles(self.mesh)
        except (OSError, ValueError, PosebenchError) as exc:
            raise FrameFailure("missing_mesh", f"{self.mesh}: {exc}") from None
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = np.asarray(self.R), np.asarray(self.t)
        res = render([(v, f)], [pose], K, (WIDTH, HEIGHT), cull_backfaces=False)
        gt_depth = res.depth
        mask = gt_depth != 0
        mask &= ~((depth != 0) & (depth < gt_depth - OCCLUSION_MARGIN))
        return mask

    def observe(self, cache=None):
        """The :class:`posebench.datasets.frames.Observation` of this sample (depth in metres,
        the GT mask, the fixed intrinsics); ``cache`` is not needed."""
        from posebench.datasets.observation import FrameFailure, Observation, read_depth

        depth = read_depth(self.path("depth"))
        if depth.shape != (HEIGHT, WIDTH):
            raise FrameFailure("bad_depth", f"{self.path('depth')}: {depth.shape[1]}x"
                               f"{depth.shape[0]}, expected {WIDTH}x{HEIGHT}")
        return Observation(ref=self, depth=depth, mask=self.gt_mask(depth), K=K.copy())


class Redwood75(Dataset):
    """REDWOOD75 (:mod:`posebench.datasets.redwood75`)."""

    def canonical_image_id(self, image_id: str) -> str:
        return self.match_image_id(_ID, image_id).group(0)

    def legacy_result_name(self, image_id: str) -> str:
        return f"results_{image_id.replace('/', '_')}.pkl"

    def category_of_image_id(self, image_id: str) -> str | None:
        m = _ID.match(str(image_id))
        return m.group(1) if m else None

    def unit_of(self, frame_id: str) -> tuple[str, str]:
        m = _ID.match(str(frame_id))
        if m:
            return f"{m.group(1)}/{m.group(2)}", "sequence"
        return str(frame_id), "frame"

    def root_marker(self) -> str:
        return f"{ANNOTATIONS} (here or in ../{ANNOTATION_FOLDER}/) beside bottle/ bowl/ mug/"

    def has_layout(self, folder: Path) -> bool:
        try:
            folder = Path(folder)
            return (folder.is_dir() and annotations_path(folder) is not None
                    and any((folder / c / "rgbd").is_dir() for c in CATEGORIES))
        except OSError:
            return False

    def load_gt(self, data_root, problems=None) -> GroundTruth:
        return load_redwood75(data_root, problems=problems, dataset=self.name)

    def frame_gt(self, data_root) -> GroundTruth:
        return load_redwood75(data_root, dataset=self.name)

    def gt_shapes(self, data_root, obj_models=None):
        """The sequences' meshes in the annotation folder (metres, Redwood frame, turned into
        the NOCS frame by :data:`TO_NOCS`); the model of a frame is its ``<category>/<sequence>``.
        ``obj_models``: another annotation folder."""
        from posebench.shapes import NEEDS_DATA_ROOT, ShapeSource

        if data_root is None:
            return None, NEEDS_DATA_ROOT
        path = annotations_path(data_root) if obj_models is None else (
            Path(obj_models) / ANNOTATIONS)
        if path is None or not path.is_file():
            return None, f"no {ANNOTATIONS} (with the mesh names) for {data_root}"
        _, samples = read_annotations(path.parent if obj_models is not None else data_root)
        meshes = {f"{s['category']}/{s['sequence']}": s["mesh"] for s in samples}

        def mesh_path(folder, category, key):
            return Path(folder) / meshes.get(key, f"{key.replace('/', '_')}.obj")

        return ShapeSource(path.parent, mesh_path, model_from_image_id=True,
                           metric_meshes=True, axes=TO_NOCS.copy()), ""

    def visible_fractions(self, data_root, gt):
        """The visible fractions (:mod:`posebench.visibility`): the frame reader's GT mask
        (:meth:`RedwoodFrameRef.observe`: the posed mesh minus the pixels the measured depth
        shows more than :data:`OCCLUSION_MARGIN` in front of it) against the mesh's full
        silhouette; truncation by the image border counts as not visible."""
        from posebench.shapes import GTShapes
        from posebench.visibility import Visibility, frame_fractions

        shapes = GTShapes(self.name, data_root)
        if not shapes.available:
            return Visibility(None, f"no visible fractions for {self.name}: {shapes.reason}")
        refs = {r.image_id: r for r in self.frame_refs(data_root)[0]}

        def reader(image_id, rows):
            from posebench.datasets.observation import FrameFailure

            ref = refs.get(image_id)
            if ref is None:
                raise FrameFailure("missing_mask", f"{image_id} is not a sample here")
            obs = self.read_observation(ref)
            return ([obs.mask] if len(rows) == 1 else ["ambiguous_mask"] * len(rows)), obs.K

        return frame_fractions(gt, reader, lambda i: shapes.mesh(gt, i), what=self.name)

    def rgb_reader(self, data_root):
        """Each sample's ``rgb/<rgb_file>`` with the fixed intrinsics :data:`K` (no depth read,
        no mask rendered)."""
        from posebench.datasets.rgb import read_rgb   # imports no dataset module

        refs = {r.image_id: r for r in self.frame_refs(data_root)[0]}

        def read(image_id: str):
            ref = refs.get(self.canonical_image_id(image_id))
            if ref is None:
                raise PosebenchError(f"frame {image_id} is not a {self.name} sample here",
                                     file=data_root)
            return read_rgb(ref.path("rgb")), K.copy()

        return read

    def frame_refs(self, data_root, categories=None) -> tuple[list, dict]:
        """The samples as :class:`RedwoodFrameRef` s, in frame order, and
        ``{"categories", "counts", "notes"}`` (what
        :func:`posebench.datasets.frames.evaluation_frames` returns)."""
        root = Path(data_root)
        gt = self.frame_gt(root)
        cats = self.select_categories(gt.categories, categories)
        path, samples = read_annotations(root)
        by_id = {s["image_id"]: s for s in samples}
        refs = []
        for iid in gt.frames:
            s = by_id[iid]
            if s["category"] not in cats:
                continue
            refs.append(RedwoodFrameRef(
                image_id=iid, category=s["category"],
                video=root / s["category"] / "rgbd" / s["sequence"],
                stem=Path(s["rgb_file"]).stem, rgb_file=s["rgb_file"],
                depth_file=s["depth_file"], mesh=path.parent / s["mesh"],
                R=tuple(map(tuple, quat_to_matrix(s["orientation"]).tolist())),
                t=tuple(s["position"].tolist())))
        return refs, {"categories": cats, "counts": dict(gt.counts), "notes": list(gt.notes)}


DATASET = Redwood75(
    "redwood75", CATEGORIES, split="test", default_format="csv",
    data_root="the Redwood folder holding bottle/ bowl/ mug/ (<cat>/rgbd/<seq>/rgb|depth/) with "
              "annotations.json in it or in ../redwood75/",
    image_id="<category>/<sequence>/<frame>, e.g. mug/05001/0000001-000000000000",
    description="REDWOOD75 (cpas-toolbox): 75 annotated Redwood sequences, bottle, bowl, mug; "
                "one GT-masked object per sample",
    env_var="POSEBENCH_REDWOOD75", has_frames=True,
    symmetries=(("bottle", "y"), ("bowl", "y"), ("mug", "none")))
