"""``posebench synth --layout camera25|real275``: the procedural training data in the NOCS layout.

The ``camera`` preset's train split (fully labelled) is generated as usual, then rewritten into the
files CAMERA25 / REAL275 training data come in (the readers are
:mod:`posebench.datasets.nocs_train`'s; ``docs/synth.md``)::

    OUT/CAMERA/train_list.txt              train/00000/0000 ... (camera25; Real/ for real275)
    OUT/CAMERA/train/<scene>/<frame>_color.png, _depth.png, _mask.png, _coord.png, _meta.txt
    OUT/CAMERA/train/<scene>/<frame>_label.pkl   (Shape-Prior form; not with shape_prior=False)
    OUT/CAMERA/synth.json                  how it was generated (marks posebench synth data)
    OUT/obj_models/camera_train.pkl        {model: (1024, 3) points, NOCS-centred} (real_train.pkl)
    OUT/Real/intrinsics.json               the renders' K when it is not the dataset's (posebench
                                           extension; always for real275)

One video = one scene (CAMERA25: ``<n:05d>``; REAL275: ``scene_<n>``, from 1), one frame = one
image (``<f:04d>``), holding one annotated instance (id 1; everything else 255 in the mask).
Encodings: ``_coord.png`` 8-bit with file R, G, B = ``x, y, 1 - z`` (the NOCS files' flipped z);
``_depth.png`` for camera25 the 3-channel CAMERA encoding (``G * 256 + R`` of the file, i.e. cv2
channels 1 and 2; 32001 where there is no depth), for real275 uint16 millimetres; ``_meta.txt``
``1 <class> <synset> <model>`` (camera25) or ``1 <class> <model>`` (real275) with model
``<cat>-<obj>``. The model points are 1024 points sampled on the instance mesh divided by its
box diagonal (the synth object frame is already centred on the tight box, so this is NOCS - 0.5).
Mugs keep the synth frame (tight box, handle included): no ``mug_meta.pkl`` is written.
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

__all__ = ["NOCS_LAYOUTS", "SYNSETS", "write_nocs_layout", "generate_nocs_layout"]

NOCS_LAYOUTS = {"camera25": "CAMERA", "real275": "Real"}
#: ShapeNet synsets of the six NOCS categories (CAMERA25's _meta.txt third field).
SYNSETS = {"bottle": "02876657", "bowl": "02880940", "camera": "02942699", "can": "02946921",
           "laptop": "03642806", "mug": "03797390"}


def encode_camera_depth(depth_mm: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` uint8 CAMERA encoding of uint16 millimetres (0 -> 32001), cv2 channel order:
    channel 1 = high byte, channel 2 = low byte, channel 0 = 0."""
    d = np.asarray(depth_mm, dtype=np.uint32).copy()
    d[d == 0] = 32001
    out = np.zeros(d.shape + (3,), np.uint8)
    out[..., 1] = d // 256
    out[..., 2] = d % 256
    return out


def write_nocs_layout(src, out, kind: str, *, shape_prior: bool = True, n_model_points: int = 1024,
                      seed: int = 0) -> dict:
    """Rewrite a labelled Wild6D-layout train root ``src`` (``posebench synth --preset camera
    --split train``) into the NOCS layout under ``out``. Returns counts."""
    import cv2
    import trimesh

    from posebench.formats.safe_pickle import safe_load
    from posebench.records import NOCS_CATEGORIES
    from posebench.tools.synth import layout

    if kind not in NOCS_LAYOUTS:
        from posebench.text import unknown

        raise PosebenchError(unknown("layout", str(kind), ["wild6d", *NOCS_LAYOUTS]),
                             field="layout")
    src, out = Path(src), Path(out)
    base = make_folder(out / NOCS_LAYOUTS[kind])
    models: dict = {}
    lines: list[str] = []
    scene = 0
    K_used = None
    for cat in NOCS_CATEGORIES:
        videos = layout.train_videos(src, cat)
        for (obj, seq), frames in videos.items():
            scene += 1
            sdir = f"train/{scene - 1:05d}" if kind == "camera25" else f"train/scene_{scene}"
            model = f"{cat}-{obj}"
            if model not in models:
                v, f = layout.read_obj(layout.mesh_path(src, cat, obj))
                mesh = trimesh.Trimesh(v, f, process=False)
                pts, _ = trimesh.sample.sample_surface(mesh, n_model_points, seed=seed)
                lo, hi = v.min(0), v.max(0)
                models[model] = (
                    (np.asarray(pts) - (lo + hi) / 2) / np.linalg.norm(hi - lo)
                ).astype(np.float32)
            ann = safe_load(layout.annotation_path(src, cat, obj, seq))["annotations"]
            K = layout.read_metadata(layout.metadata_path(src, cat, obj, seq))["K"]
            K_used = K if K_used is None else K_used
            if not np.allclose(K, K_used):
                raise PosebenchError(
                    "the NOCS layout has one camera per dataset; this data has several",
                    file=layout.metadata_path(src, cat, obj, seq),
                )
            for fi, fr in enumerate(frames):
                rel = f"{sdir}/{fi:04d}"
                stem = base / rel
                rgb = cv2.imread(
                    str(layout.frame_path(src, cat, obj, seq, fr, "rgb")), cv2.IMREAD_COLOR
                )
                depth = np.rint(
                    layout.read_depth_png(layout.frame_path(src, cat, obj, seq, fr, "depth"))
                    * 1000.0
                ).astype(np.uint16)
                mask = layout.read_mask_png(layout.frame_path(src, cat, obj, seq, fr, "mask"))
                nocs = layout.read_nocs_png(layout.frame_path(src, cat, obj, seq, fr, "nocs"))
                write_file(f"{stem}_color.png", png_bytes(rgb))
                write_file(
                    f"{stem}_depth.png",
                    png_bytes(encode_camera_depth(depth) if kind == "camera25" else depth),
                )
                ids = np.where(mask, 1, 255).astype(np.uint8)
                write_file(f"{stem}_mask.png", png_bytes(np.repeat(ids[..., None], 3, axis=2)))
                coord = np.zeros(nocs.shape, np.uint8)
                q = np.clip(np.rint(nocs * 255.0), 0, 255)
                coord[..., 2] = q[..., 0]                  # file R = x
                coord[..., 1] = q[..., 1]                  # file G = y
                coord[..., 0] = np.where(mask, 255 - q[..., 2], 0)   # file B = 1 - z
                coord[~mask] = 0
                write_file(f"{stem}_coord.png", png_bytes(coord))
                cid = NOCS_CATEGORIES.index(cat) + 1
                meta = (
                    f"1 {cid} {SYNSETS[cat]} {model}\n"
                    if kind == "camera25"
                    else f"1 {cid} {model}\n"
                )
                write_file(f"{stem}_meta.txt", meta)
                if shape_prior:
                    a = ann[fr]
                    size = np.asarray(a["size"], np.float64)
                    ys, xs = np.nonzero(mask)
                    bbox = (
                        [int(ys.min()), int(xs.min()), int(ys.max()) + 1, int(xs.max()) + 1]
                        if ys.size
                        else [0, 0, 0, 0]
                    )
                    label = {"class_ids": [cid], "instance_ids": [1], "model_list": [model],
                             "bboxes": np.array([bbox], np.int32),
                             "scales": np.array([np.linalg.norm(size)], np.float32),
                             "rotations": np.asarray(a["rotation"], np.float32)[None],
                             "translations": np.asarray(a["translation"], np.float32)[None]}
                    write_file(f"{stem}_label.pkl", pickle.dumps(label, protocol=4))
                lines.append(rel)
    if not lines:
        raise PosebenchError("no labelled train split to convert", file=src)
    write_file(base / "train_list.txt", "\n".join(lines) + "\n")
    name = "camera_train.pkl" if kind == "camera25" else "real_train.pkl"
    write_file(out / "obj_models" / name, pickle.dumps(models, protocol=4))
    from posebench.datasets.nocs_train import CAMERA_K, REAL_K

    if not np.allclose(K_used, CAMERA_K if kind == "camera25" else REAL_K):
        write_file(base / "intrinsics.json", json.dumps({"K": np.asarray(K_used).tolist()}) + "\n")
    return {"frames": len(lines), "scenes": scene, "models": len(models), "base": str(base)}


def generate_nocs_layout(
    out,
    kind: str,
    videos=None,
    frames=None,
    seed: int = 0,
    categories=None,
    *,
    image_size=None,
    progress: bool = True,
    shape_prior: bool = True,
) -> dict:
    """Generate the ``camera`` preset's train split and write it in the NOCS layout under
    ``out``."""
    from posebench.tools.synth.generate import generate

    if kind not in NOCS_LAYOUTS:
        from posebench.text import unknown

        raise PosebenchError(unknown("layout", str(kind), ["wild6d", *NOCS_LAYOUTS]),
                             field="layout")
    out = Path(out)
    if (out / NOCS_LAYOUTS[kind]).exists():
        raise PosebenchError(f"already holds {NOCS_LAYOUTS[kind]}/ (remove it first)", file=out)
    make_folder(out)
    tmp = Path(tempfile.mkdtemp(prefix=".synth-", dir=out))
    try:
        generate(tmp, "camera", "train", videos, frames, seed, categories, image_size=image_size,
                 progress=progress)
        rep = write_nocs_layout(tmp, out, kind, shape_prior=shape_prior, seed=seed)
        info = json.loads((tmp / "synth.json").read_text(encoding="utf-8"))
        info["layout"] = kind
        info["shape_prior_labels"] = bool(shape_prior)
        write_file(
            Path(rep["base"]) / "synth.json", json.dumps(info, indent=2, sort_keys=True) + "\n"
        )
        return rep
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
