"""REAL275 / CAMERA25 ground truth from the Shape-Prior (object-deformnet) preprocessed labels.

Specified from the public ``mentian/object-deformnet`` sources (``preprocess/pose_data.py``,
``annotate_test_data``; ``evaluate.py``). After preprocessing, its ``data/`` folder holds::

    data/Real/test_list.txt                  valid test images, one per line: test/scene_1/0000
    data/Real/test/scene_<n>/<frame>_label.pkl
    data/CAMERA/val_list.txt                 val/00000/0000
    data/CAMERA/val/<scene:05d>/<frame>_label.pkl

Each ``*_label.pkl`` is a dict with ``class_ids (N,)`` 1..6, ``bboxes (N, 4)``,
``instance_ids``, ``model_list``, ``size (N, 3)`` (the NOCS-normalised extents of the instance
model), ``scales (N,)``, ``rotations (N, 3, 3)``, ``translations (N, 3)``, ``poses (N, 4, 4)``
(float32 ``[s*R | t]``) and ``handle_visibility (N,)``. Shape-Prior's ``evaluate.py`` scores
with ``gt_RTs = poses`` and ``gt_scales = size``; so does posebench (``RT = poses``,
``scale = size``, metric box by ``R = M / cbrt(det M)``, ``size = scale * cbrt(det M)``). Note
that these GT differ slightly from NOCS-style GT (sizes from 1024 sampled model points, mugs
re-centred on the body axis), see
``docs/protocols.md`` (section *Legacy protocols: specification*).

``--data-root`` may be the ``data/`` folder or its ``Real/`` (``CAMERA/``) sub-folder.

Evaluation frames: the lines of ``test_list.txt`` (``val_list.txt``), which Shape-Prior's own
``detect()`` loops over (it writes a results file for every listed image, with or without
detections). A listed image without a label file is not an evaluation frame (counted as
``frames_no_annotation_file``). Without a list file, every ``*_label.pkl`` under ``test/``
(``val/``) is an evaluation frame (counted as ``test_list_missing = 1`` and noted). A label with
no objects gives an evaluation frame with empty GT. Class id 0 is ignored and counted.

image_id: ``scene_1/0000`` (real275), ``00000/0000`` (camera25), see
:mod:`posebench.datasets.ids`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from posebench.datasets.common import GroundTruth, group_order
from posebench.datasets.ids import canonical_image_id, frame_sort_key
from posebench.errors import Collector, PosebenchError
from posebench.formats.checks import box_problems, metric_from_legacy
from posebench.formats.safe_pickle import safe_load
from posebench.records import NOCS_CATEGORIES, BoxTable

#: dataset -> (sub-folder of data/, list file, image folder)
LAYOUT = {"real275": ("Real", "test_list.txt", "test"),
          "camera25": ("CAMERA", "val_list.txt", "val")}


def find_base(data_root, dataset: str) -> Path:
    """The ``Real/`` or ``CAMERA/`` folder for ``dataset`` under ``data_root``."""
    sub, lst, img = LAYOUT[dataset]
    root = Path(data_root)
    if not root.is_dir():
        raise PosebenchError("--data-root is not a folder", file=root)
    for base in (root / sub, root):
        if (base / lst).is_file() or (base / img).is_dir():
            return base
    raise PosebenchError(
        f"no {sub}/{lst} (or {sub}/{img}/) here: for {dataset} with CSV predictions, --data-root "
        "must be the Shape-Prior (object-deformnet) data/ folder after its preprocessing, or use "
        "--format nocs-pkl with per-image results pickles", file=root)


def load_shape_prior(data_root, dataset: str, *, problems: list | None = None) -> GroundTruth:
    """Read the Shape-Prior label pickles of ``dataset`` (``real275`` or ``camera25``)."""
    if dataset not in LAYOUT:
        raise PosebenchError(f"no Shape-Prior layout for dataset '{dataset}'")
    col = Collector(problems)
    sub, lst, img = LAYOUT[dataset]
    base = find_base(data_root, dataset)
    counts = {"frames_listed": 0, "test_list_missing": 0, "test_list_duplicates": 0,
              "frames_no_annotation_file": 0, "frames": 0, "frames_empty_gt": 0,
              "gt_objects": 0, "gt_ignored_background": 0, "gt_objects_invalid": 0}
    notes: list[str] = []

    entries: list[tuple[str, Path, object]] = []  # (image_id, label path, provenance)
    seen: set[str] = set()
    list_path = base / lst
    if list_path.is_file():
        try:
            text = list_path.read_text(encoding="utf-8-sig")
        except (OSError, UnicodeDecodeError) as exc:
            raise PosebenchError(f"cannot read the test list ({exc})", file=list_path) from None
        for lineno, line in enumerate(text.splitlines(), 1):
            s = line.strip()
            if not s:
                continue
            try:
                iid = canonical_image_id(dataset, s)
            except ValueError as exc:
                col.add(PosebenchError(str(exc), file=list_path, row=lineno, field="path"))
                continue
            if iid in seen:
                counts["test_list_duplicates"] += 1
                continue
            seen.add(iid)
            entries.append((iid, base / (s + "_label.pkl"), (list_path, lineno)))
    else:
        counts["test_list_missing"] = 1
        for lp in sorted((base / img).glob("*/*_label.pkl")):
            rel = f"{lp.parent.name}/{lp.name[:-len('_label.pkl')]}"
            try:
                iid = canonical_image_id(dataset, rel)
            except ValueError:
                continue
            if iid not in seen:
                seen.add(iid)
                entries.append((iid, lp, None))
        notes.append(f"{base}: no {lst}; every {img}/*/*_label.pkl ({len(entries)}) is an "
                     "evaluation frame")
    counts["frames_listed"] = len(entries)

    frames: list[str] = []
    known: set[str] = set()
    labels = []  # (image_id, label path, ids, poses, size, hv)
    for iid, lp, _prov in entries:
        if not lp.is_file():
            counts["frames_no_annotation_file"] += 1
            known.add(iid)
            continue
        try:
            label = safe_load(lp)
        except PosebenchError as err:
            col.add(err)
            known.add(iid)
            continue
        arrays = _extract_label(label, lp, col)
        if arrays is None:
            known.add(iid)
            continue
        frames.append(iid)
        labels.append((iid, lp) + arrays)
    gt = _finish(labels, counts, col)
    if counts["frames_no_annotation_file"]:
        notes.append(f"{counts['frames_no_annotation_file']} listed image(s) have no _label.pkl: "
                     "they are not evaluation frames")
    frames.sort(key=lambda f: frame_sort_key(dataset, f))
    gt = gt.take(group_order(gt.image_id, frames))
    counts["frames"] = len(frames)
    counts["gt_objects"] = len(gt)
    return GroundTruth(dataset=dataset, categories=NOCS_CATEGORIES, frames=frames, gt=gt,
                       known_frames=known, counts=counts, notes=notes)


def _extract_label(label, lp, col):
    """Structural checks of one label dict: ``(ids, poses, size, hv)`` or ``None``."""
    src = str(lp)
    if not isinstance(label, dict):
        col.add(PosebenchError(f"expected a dict, got {type(label).__name__}", file=src))
        return None
    for key in ("class_ids", "poses", "size"):
        if key not in label:
            col.add(PosebenchError(
                f"missing key (keys present: {', '.join(sorted(map(str, label)))}); only the "
                "test/val labels written by Shape-Prior's annotate_test_data carry poses and size",
                file=src, field=key))
            return None
    try:
        ids = np.atleast_1d(np.asarray(label["class_ids"], dtype=np.float64)).reshape(-1)
        poses = np.asarray(label["poses"], dtype=np.float64)
        size = np.asarray(label["size"], dtype=np.float64)
        hv = (
            np.ones(ids.shape[0])
            if label.get("handle_visibility") is None
            else np.atleast_1d(np.asarray(label["handle_visibility"], dtype=np.float64)).reshape(-1)
        )
    except (TypeError, ValueError) as exc:
        col.add(PosebenchError(f"non-numeric label arrays ({exc})", file=src))
        return None
    n = ids.shape[0]
    if poses.size == 0 and n == 0:
        poses = np.zeros((0, 4, 4))
        size = np.zeros((0, 3))
    if poses.shape == (4, 4):
        poses = poses[None]
    if size.shape == (3,):
        size = size[None]
    for key, a, shape in (("poses", poses, (n, 4, 4)), ("size", size, (n, 3)),
                          ("handle_visibility", hv, (n,))):
        if a.shape != shape:
            col.add(PosebenchError(f"expected shape {shape} for {n} class ids, got {a.shape}",
                                   file=src, field=key))
            return None
    return ids, poses, size, hv


def _finish(labels, counts, col) -> BoxTable:
    """Class ids, metric boxes and value checks of all labels at once (one vectorised pass)."""
    lens = np.array([len(x[2]) for x in labels], dtype=np.int64)
    n = int(lens.sum())
    if n == 0:
        counts["frames_empty_gt"] += len(labels)
        return BoxTable.empty()
    counts["frames_empty_gt"] += int((lens == 0).sum())
    ent = np.repeat(np.arange(len(labels)), lens)
    local = np.arange(n) - np.repeat(np.cumsum(lens) - lens, lens)
    ids = np.concatenate([x[2] for x in labels])
    poses = np.concatenate([x[3] for x in labels])
    size = np.concatenate([x[4] for x in labels])
    hv = np.concatenate([x[5] for x in labels])
    ids_i = np.where(np.isfinite(ids), np.round(np.nan_to_num(ids)), -1).astype(np.int64)
    bg = ids_i == 0
    counts["gt_ignored_background"] += int(bg.sum())
    bad = np.zeros(n, dtype=bool)
    probs = [(int(i), "class_ids", f"class id {ids[i]} is not a NOCS class (1..6 = "
              f"{', '.join(NOCS_CATEGORIES)})")
             for i in np.flatnonzero(~bg & ((ids_i < 1) | (ids_i > 6) | (ids != np.round(ids))))]
    R, t, msize, pose_probs = metric_from_legacy(poses, size)
    probs += pose_probs + box_problems(R, t, msize, names={"R": "poses", "t": "poses"})
    for i, fld, msg in sorted(probs, key=lambda p: p[0]):
        if bg[i]:
            continue
        col.add(PosebenchError(msg, file=labels[ent[i]][1], row=int(local[i]) + 1,
                               field="poses" if fld in ("RT", "poses") else fld))
        bad[i] = True
    counts["gt_objects_invalid"] += int(bad.sum())
    keep = np.flatnonzero(~bg & ~bad)
    lut = np.array([""] + list(NOCS_CATEGORIES), dtype=object)
    return BoxTable.from_poses(
        [labels[ent[i]][0] for i in keep], lut[np.clip(ids_i[keep], 0, 6)], R[keep], t[keep],
        msize[keep], handle_visible=hv[keep] != 0, RT=poses[keep], scale=size[keep],
        source=[f"{labels[ent[i]][1]}:{int(local[i])}" for i in keep])


# ----- the datasets --------------------------------------------------------------------------
from posebench.datasets.base import SceneDataset  # noqa: E402  (after the reader it uses)


class ShapePriorDataset(SceneDataset):
    """A NOCS split read from the Shape-Prior ``data/`` folder (:mod:`posebench.datasets.base`)."""

    def load_gt(self, data_root, problems=None) -> GroundTruth:
        return load_shape_prior(data_root, self.name, problems=problems)

    def rgb_reader(self, data_root):
        """``<base>/<subset>/<scene>/<frame>_color.png`` with the split's fixed intrinsics (or
        ``<base>/intrinsics.json``; :func:`posebench.datasets.nocs_train.nocs_intrinsics`)."""
        from posebench.datasets.nocs_train import nocs_intrinsics
        from posebench.datasets.rgb import read_rgb   # imports no dataset module

        base = find_base(data_root, self.name)
        K = nocs_intrinsics(base, self.name)

        def read(image_id: str):
            scene, frame = self.canonical_image_id(image_id).split("/")
            return read_rgb(base / self.subset / scene / f"{frame}_color.png"), K.copy()

        return read

    def visible_fractions(self, data_root, gt):
        """The visible fractions (:mod:`posebench.visibility`): the instance's pixels of
        ``<frame>_mask.png`` (:func:`posebench.datasets.nocs_train.read_instance_mask`, the id
        from the label's ``instance_ids``, the ids of the mask) against the GT mesh of
        :meth:`gt_shapes` rendered at the GT pose with the split's intrinsics."""
        from posebench.datasets.nocs_train import nocs_intrinsics, read_instance_mask
        from posebench.datasets.observation import FrameFailure
        from posebench.formats.safe_pickle import safe_load
        from posebench.shapes import GTShapes
        from posebench.visibility import Visibility, frame_fractions

        shapes = GTShapes(self.name, data_root)
        if not shapes.available:
            return Visibility(None, f"no visible fractions for {self.name}: {shapes.reason}")
        src = np.asarray(gt.source, dtype=object)
        if not all(str(x).rpartition(":")[0].endswith("_label.pkl") for x in src.tolist()):
            return Visibility(None, f"no visible fractions for {self.name}: they need the GT "
                              "of the Shape-Prior labels (CSV predictions with --data-root), "
                              "not the GT carried by results pickles")
        K = nocs_intrinsics(find_base(data_root, self.name), self.name)

        def reader(image_id, rows):
            label_path = str(src[rows[0]]).rpartition(":")[0]
            stem = label_path[:-len("_label.pkl")] if label_path.endswith("_label.pkl") else ""
            mask_path = Path(f"{stem}_mask.png")
            if not mask_path.is_file():   # (the reader would say so too, with a cv2 warning)
                raise FrameFailure("missing_mask", f"cannot read {mask_path}")
            ids = read_instance_mask(mask_path)
            try:
                inst = list(safe_load(label_path).get("instance_ids"))
            except (PosebenchError, AttributeError, TypeError):
                inst = []
            out = []
            for i in rows:
                path, _, local = str(src[i]).rpartition(":")
                k = int(local) if local.isdigit() and path == label_path else -1
                out.append(ids == int(inst[k]) if 0 <= k < len(inst) else "no_instance")
            return out, K

        return frame_fractions(gt, reader, lambda i: shapes.mesh(gt, i), what=self.name)


class Real275(ShapePriorDataset):
    def gt_shapes(self, data_root, obj_models=None):
        """``obj_models/real_test/<model>.obj`` (metres; ``<model>.txt`` may hold its box)."""
        from posebench.shapes import NEEDS_DATA_ROOT, ShapeSource, nocs_obj_models

        if data_root is None:
            return None, NEEDS_DATA_ROOT
        return ShapeSource(nocs_obj_models(data_root, obj_models),
                           lambda folder, category, key: folder / "real_test" / f"{key}.obj",
                           box_dims_txt=True, recentre_mugs=True), ""


class Camera25(ShapePriorDataset):
    def gt_shapes(self, data_root, obj_models=None):
        """``obj_models/val/<synset>/<model>/model.obj`` (ShapeNet: NOCS-normalised, z into
        the NOCS frame as Shape-Prior does)."""
        from posebench.shapes import NEEDS_DATA_ROOT, NOCS_SYNSETS, ShapeSource, nocs_obj_models

        if data_root is None:
            return None, NEEDS_DATA_ROOT
        return ShapeSource(nocs_obj_models(data_root, obj_models),
                           lambda folder, category, key:
                           folder / "val" / NOCS_SYNSETS[category] / key / "model.obj",
                           flip_z=True, normalised=True, recentre_mugs=True), ""


REAL275 = Real275(    "real275", NOCS_CATEGORIES, split="test",
    data_root="the Shape-Prior data/ folder (Real/test_list.txt, Real/test/scene_*/*_label.pkl)",
    image_id="scene_<n>/<frame>, e.g. scene_1/0000",
    description="NOCS REAL275 test split: 6 categories; GT in the results pickles or "
                "Shape-Prior labels",
    env_var="POSEBENCH_REAL275", folder="Real", subset="test", list_name="test_list.txt",
    scene_prefix="scene_", result_lead=r"(?:real_)?(?:test_)?")
CAMERA25 = Camera25(
    "camera25", NOCS_CATEGORIES, split="val",
    data_root="the Shape-Prior data/ folder (CAMERA/val_list.txt, CAMERA/val/*/*_label.pkl)",
    image_id="<scene>/<frame>, e.g. 00000/0000",
    description="NOCS CAMERA25 validation split: 6 categories; GT in the results pickles or "
                "labels",
    env_var="POSEBENCH_CAMERA25", folder="CAMERA", subset="val", list_name="val_list.txt",
    scene_digits=5, result_lead=r"(?:val_)?")
