"""``posebench synth --layout real275 --split test``: a generated test split as REAL275's test set
after Shape-Prior's preprocessing (read by :mod:`posebench.datasets.shape_prior`)::

    OUT/Real/test_list.txt                         test/scene_1/0000 ...
    OUT/Real/test/scene_<n>/<frame:04d>_color.png  RGB
    OUT/Real/test/scene_<n>/<frame:04d>_depth.png  uint16 millimetres, 0 = no depth
    OUT/Real/test/scene_<n>/<frame:04d>_mask.png   instance ids: 1 on the object's visible
                                                   pixels, 255 elsewhere (3 channels)
    OUT/Real/test/scene_<n>/<frame:04d>_meta.txt   "1 <class id> <model>"
    OUT/Real/test/scene_<n>/<frame:04d>_label.pkl  the test label (below)
    OUT/Real/intrinsics.json                       the renders' K (posebench extension)
    OUT/Real/synth.json                            how it was generated
    OUT/obj_models/real_test/<model>.obj, .txt     the instance mesh (metres) and its extents
    OUT/obj_models/mug_meta.pkl                    {model: [[0, 0, 0], 1.0]} for the mugs

One video = one scene (``scene_<n>``, from 1), one frame = one image holding one annotated
object (instance id 1) with model ``<cat>-<obj>``. The label is what Shape-Prior's
``annotate_test_data`` writes: ``class_ids`` (NOCS 1..6), ``instance_ids``, ``model_list``,
``bboxes`` (``y1 x1 y2 x2``), ``poses`` float32 ``[s R | t]`` with ``s`` the GT box diagonal,
``size`` the box extents over ``s`` (NOCS-normalised), ``scales``, ``rotations``,
``translations``, ``handle_visibility``. The synth object frame is already centred on the tight
box (NOCS - 0.5, the mug's handle included), so the mugs' re-centring (``mug_meta.pkl``) is the
identity. The masks are the exact visible masks whatever the preset (REAL275's masks are
annotations, not a segmenter's): the split is generated with ``clean_masks``.
"""
from __future__ import annotations

import json
import pickle
import shutil
import tempfile
from pathlib import Path

import numpy as np

from posebench.errors import PosebenchError, make_folder
from posebench.tools.synth.encode import png_bytes
from posebench.fileio import write_file

__all__ = ["write_real275_test_layout", "generate_real275_test_layout"]


def write_real275_test_layout(src, out) -> dict:
    """Rewrite a generated test split ``src`` (a synth ``test_set/``) into REAL275's
    preprocessed test layout under ``out`` (module docstring). Returns counts."""
    import cv2

    from posebench.datasets.frames import evaluation_frames, read_depth, read_mask, read_metadata
    from posebench.datasets.registry import get_dataset
    from posebench.records import NOCS_CATEGORIES
    from posebench.shapes import read_obj_triangles

    src, out = Path(src), Path(out)
    base = make_folder(out / "Real")
    models_dir = out / "obj_models" / "real_test"
    refs, _ = evaluation_frames(src, "synth")
    gt = get_dataset("synth").load_gt(src).gt
    row_of = {iid: i for i, iid in enumerate(gt.image_id.tolist())}
    videos: dict = {}
    for ref in refs:
        videos.setdefault(ref.video, []).append(ref)
    lines, mugs, K_used = [], {}, None
    for v, (video, frames) in enumerate(videos.items()):
        cat = frames[0].category
        cid = NOCS_CATEGORIES.index(cat) + 1
        model = f"{cat}-{video.parent.name}"
        mesh_src = src / "obj_models" / cat / f"{video.parent.name}.obj"
        if not (models_dir / f"{model}.obj").is_file():
            verts, _ = read_obj_triangles(mesh_src)
            ext = verts.max(axis=0) - verts.min(axis=0)
            write_file(models_dir / f"{model}.obj", mesh_src.read_bytes())
            write_file(models_dir / f"{model}.txt", " ".join(repr(float(x)) for x in ext) + "\n")
            if cat == "mug":
                mugs[model] = [[0.0, 0.0, 0.0], 1.0]
        K = np.asarray(read_metadata(video / "metadata")["K"], dtype=np.float64)
        K_used = K if K_used is None else K_used
        if not np.allclose(K, K_used):
            raise PosebenchError("REAL275's layout has one camera; this data has several",
                                 file=video / "metadata")
        for fi, ref in enumerate(frames):
            i = row_of.get(ref.image_id)
            if i is None:
                continue
            rel = f"test/scene_{v + 1}/{fi:04d}"
            stem = base / rel
            rgb = cv2.imread(str(ref.path("rgb")), cv2.IMREAD_COLOR)
            if rgb is None:
                raise PosebenchError("cannot read the generated image", file=ref.path("rgb"))
            depth = np.rint(read_depth(ref.path("depth")) * 1000.0).astype(np.uint16)
            mask = read_mask(ref.path("mask"))
            ids = np.where(mask, 1, 255).astype(np.uint8)
            write_file(f"{stem}_color.png", png_bytes(rgb))
            write_file(f"{stem}_depth.png", png_bytes(depth))
            write_file(f"{stem}_mask.png", png_bytes(np.repeat(ids[..., None], 3, axis=2)))
            write_file(f"{stem}_meta.txt", f"1 {cid} {model}\n")
            ys, xs = np.nonzero(mask)
            bbox = ([int(ys.min()), int(xs.min()), int(ys.max()) + 1, int(xs.max()) + 1]
                    if ys.size else [0, 0, 0, 0])
            size = np.asarray(gt.size[i], dtype=np.float64)
            s = float(np.linalg.norm(size))
            pose = np.eye(4)
            pose[:3, :3], pose[:3, 3] = s * gt.R[i], gt.t[i]
            hv = bool(gt.handle_visible[i])
            label = {"class_ids": np.array([cid]), "instance_ids": [1], "model_list": [model],
                     "bboxes": np.array([bbox], np.int32),
                     "poses": pose[None].astype(np.float32),
                     "size": (size / s)[None].astype(np.float32),
                     "scales": np.array([s], np.float32),
                     "rotations": np.asarray(gt.R[i], np.float32)[None],
                     "translations": np.asarray(gt.t[i], np.float32)[None],
                     "handle_visibility": np.array([int(hv)])}
            write_file(f"{stem}_label.pkl", pickle.dumps(label, protocol=4))
            lines.append(rel)
    if not lines:
        raise PosebenchError("no labelled test frame to convert", file=src)
    write_file(base / "test_list.txt", "\n".join(lines) + "\n")
    write_file(out / "obj_models" / "mug_meta.pkl", pickle.dumps(mugs, protocol=4))
    write_file(base / "intrinsics.json", json.dumps({"K": np.asarray(K_used).tolist()}) + "\n")
    return {"frames": len(lines), "scenes": len(videos), "base": str(base), "root": str(out)}


def generate_real275_test_layout(out, preset: str = "camera", videos=None, frames=None,
                                 seed: int = 0, categories=None, *,
                                 progress: bool = True) -> dict:
    """Generate ``preset``'s test split and write it as REAL275's preprocessed test set under
    ``out`` (module docstring)."""
    from posebench.tools.synth.generate import generate

    out = Path(out)
    if (out / "Real" / "test_list.txt").exists():
        raise PosebenchError("already holds Real/test_list.txt (remove it first)", file=out)
    make_folder(out)
    tmp = Path(tempfile.mkdtemp(prefix=".synth-", dir=out))
    try:
        rep = generate(tmp, preset, "test", videos, frames, seed, categories, progress=progress,
                       clean_masks=True)
        counts = write_real275_test_layout(rep.root, out)
        info = json.loads((tmp / "synth.json").read_text(encoding="utf-8"))
        info["layout"] = "real275"
        write_file(Path(counts["base"]) / "synth.json",
                   json.dumps(info, indent=2, sort_keys=True) + "\n")
        return counts
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
