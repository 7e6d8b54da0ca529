"""``posebench synth --layout redwood75``: procedural bottle, bowl and mug frames in the REDWOOD75
layout (:mod:`posebench.datasets.redwood75`)::

    OUT/redwood/<cat>/rgbd/<seq>/rgb/<frame>.jpg      RGB, 640 x 480
    OUT/redwood/<cat>/rgbd/<seq>/depth/<frame>.png    uint16 millimetres, 0 = no depth
    OUT/redwood75/annotations.json                    the poses, in the Redwood object frame
    OUT/redwood75/<seq>.obj                           each sequence's mesh, Redwood frame, metres
    OUT/redwood75/synth.json                          how it was generated (posebench synth)

Score predictions with ``posebench score PREDS --dataset redwood75 --data-root OUT/redwood``.

The ``camera`` preset's labelled split is generated (bottle, bowl, mug; one video = one
sequence ``synth-<cat>-<obj>-<seq>``, one frame = one annotated sample, file stem
``<frame:07d>``) and rewritten: the meshes and poses from the NOCS frame into the Redwood one
(:data:`posebench.datasets.redwood75.TO_NOCS` is its own inverse: ``v_redwood = TO_NOCS @ v``,
``R_redwood = R @ TO_NOCS``, ``scale = size / 2``), the images from the preset's intrinsics to
REDWOOD75's fixed camera (``fx = fy = 525``, ``cx = 319.5``, ``cy = 239.5``) by resampling along
the same rays (depth ``z`` is unchanged: same centre, same axes; nearest neighbour for depth,
bilinear for RGB). The preset's field of view is narrower, so a border (about 32 pixels left
and right, 24 top and bottom) has no depth and black RGB. No mask is written (the layout has
none; readers render the GT mesh, as the toolbox does).
"""
from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import numpy as np

from posebench.errors import PosebenchError, make_folder
from posebench.tools.synth.encode import png_bytes
from posebench.fileio import write_file

__all__ = ["CATEGORIES", "resample_to", "write_redwood75_layout", "generate_redwood75_layout"]

CATEGORIES = ("bottle", "bowl", "mug")


def resample_to(image: np.ndarray, K_src, K_dst, size_dst, *, nearest: bool) -> np.ndarray:
    """``image`` (taken with ``K_src``) as seen with ``K_dst`` from the same camera pose:
    pixel ``(u, v)`` of the result samples the source along the same ray; ``size_dst`` is
    ``(width, height)``; outside the source: 0."""
    import cv2

    W, H = int(size_dst[0]), int(size_dst[1])
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    K_src, K_dst = np.asarray(K_src, np.float64), np.asarray(K_dst, np.float64)
    x = (u - K_dst[0, 2]) / K_dst[0, 0]
    y = (v - K_dst[1, 2]) / K_dst[1, 1]
    map_x = (K_src[0, 0] * x + K_src[0, 1] * y + K_src[0, 2]).astype(np.float32)
    map_y = (K_src[1, 1] * y + K_src[1, 2]).astype(np.float32)
    return cv2.remap(image, map_x, map_y,
                     interpolation=cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def write_redwood75_layout(src, out) -> dict:
    """Rewrite a labelled Wild6D-layout train root ``src`` (``posebench synth --preset camera
    --split train``) into the REDWOOD75 layout under ``out``. Returns counts."""
    import cv2
    from scipy.spatial.transform import Rotation

    from posebench.datasets import redwood75 as rw
    from posebench.formats.safe_pickle import safe_load
    from posebench.tools.synth import layout

    src, out = Path(src), Path(out)
    red, ann_dir = out / "redwood", make_folder(out / rw.ANNOTATION_FOLDER)
    annotations: dict = {}
    n_frames = 0
    for cat in CATEGORIES:
        videos = layout.train_videos(src, cat)
        for (obj, seq), frames in videos.items():
            sid = f"synth-{cat}-{obj}-{seq}"
            v, f = layout.read_obj(layout.mesh_path(src, cat, obj))
            mesh_lines = ["# posebench synth mesh in the Redwood object frame (y down), metres"]
            mesh_lines += [f"v {a:.9f} {b:.9f} {c:.9f}" for a, b, c in (v @ rw.TO_NOCS.T)]
            mesh_lines += [f"f {a} {b} {c}" for a, b, c in (f + 1)]
            write_file(ann_dir / f"{sid}.obj", "\n".join(mesh_lines) + "\n")
            ann = safe_load(layout.annotation_path(src, cat, obj, seq))["annotations"]
            K = layout.read_metadata(layout.metadata_path(src, cat, obj, seq))["K"]
            seq_dir = red / cat / "rgbd" / sid
            pose_anns = []
            size = None
            for fr in frames:
                stem = f"{fr:07d}"
                rgb = cv2.imread(str(layout.frame_path(src, cat, obj, seq, fr, "rgb")),
                                 cv2.IMREAD_COLOR)
                depth = np.rint(layout.read_depth_png(layout.frame_path(src, cat, obj, seq, fr,
                                                                        "depth")) * 1000.0
                                ).astype(np.uint16)
                size_dst = (rw.WIDTH, rw.HEIGHT)
                ok, jpg = cv2.imencode(".jpg", resample_to(rgb, K, rw.K, size_dst, nearest=False),
                                       [cv2.IMWRITE_JPEG_QUALITY, 95])
                if not ok:
                    raise PosebenchError("JPEG encoding failed")
                write_file(seq_dir / "rgb" / f"{stem}.jpg", jpg.tobytes())
                write_file(seq_dir / "depth" / f"{stem}.png",
                           png_bytes(resample_to(depth, K, rw.K, size_dst, nearest=True)))
                a = ann[fr]
                size = np.asarray(a["size"], np.float64)
                R_red = np.asarray(a["rotation"], np.float64) @ rw.TO_NOCS
                pose_anns.append({"position": np.asarray(a["translation"], np.float64).tolist(),
                                  "orientation": Rotation.from_matrix(R_red).as_quat().tolist(),
                                  "rgb_file": f"{stem}.jpg", "depth_file": f"{stem}.png"})
                n_frames += 1
            annotations[sid] = {"category": cat, "mesh": f"{sid}.obj",
                                "scale": (np.abs(rw.TO_NOCS @ size) / 2.0).tolist(),
                                "pose_anns": pose_anns}
    if not annotations:
        raise PosebenchError("no labelled bottle, bowl or mug videos to convert", file=src)
    write_file(ann_dir / rw.ANNOTATIONS, json.dumps(annotations, indent=1) + "\n")
    return {"frames": n_frames, "sequences": len(annotations), "root": str(red),
            "annotations": str(ann_dir / rw.ANNOTATIONS)}


def generate_redwood75_layout(out, videos=None, frames=None, seed: int = 0, categories=None, *,
                              progress: bool = True) -> dict:
    """Generate the ``camera`` preset's labelled bottle / bowl / mug videos and write them in the
    REDWOOD75 layout under ``out`` (see the module docstring). Returns counts."""
    from posebench.tools.synth.generate import generate

    cats = tuple(CATEGORIES if categories is None else categories)
    bad = [c for c in cats if c not in CATEGORIES]
    if bad:
        from posebench.text import unknown

        raise PosebenchError(unknown("category", bad[0], list(CATEGORIES)), field="categories")
    out = Path(out)
    for sub in ("redwood", "redwood75"):
        if (out / sub).exists():
            raise PosebenchError(f"already holds {sub}/ (remove it first)", file=out)
    make_folder(out)
    tmp = Path(tempfile.mkdtemp(prefix=".synth-", dir=out))
    try:
        generate(tmp, "camera", "train", videos, frames, seed, list(cats), progress=progress)
        rep = write_redwood75_layout(tmp, out)
        info = json.loads((tmp / "synth.json").read_text(encoding="utf-8"))
        info["layout"] = "redwood75"
        write_file(out / "redwood75" / "synth.json",
                   json.dumps(info, indent=2, sort_keys=True) + "\n")
        return rep
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
