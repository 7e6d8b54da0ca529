"""``posebench synth --layout housecat6d``: the procedural test split in the HouseCat6D layout.

A preset's test split is generated as usual (Wild6D layout, in a temporary folder), then
rewritten into the files of the HouseCat6D test scenes, the layout
:mod:`posebench.datasets.housecat6d` reads (``docs/housecat6d.md``)::

    OUT/test_scene<K>/rgb/<frame:06d>.png           colour (PNG, BGR in the file as cv2 writes)
    OUT/test_scene<K>/depth/<frame:06d>.png         uint16 millimetres, 0 = no depth
    OUT/test_scene<K>/instance/<frame:06d>.png      3 channels, the instance id (1) where the
                                                    object's mask is, 0 elsewhere
    OUT/test_scene<K>/labels/<frame:06d>_label.pkl  instance_ids, class_ids, bboxes, rotations,
                                                    translations, gt_scales (metres, full extents)
    OUT/test_scene<K>/intrinsics.txt                the scene's 3 x 3 K
    OUT/test_scene<K>/meta.txt                      "1 <class id> <category>-<object>"
    OUT/synth.json                                  how it was generated (layout housecat6d)

One video is one scene (``test_scene1``, ``test_scene2``, ... in category order; each video has
its own camera, and a HouseCat6D scene has one ``intrinsics.txt``); one frame holds one
annotated instance. The reference evaluation reads ``test_scene1`` .. ``test_scene5`` only, so
the default is one video per category (four scenes); ``housecat6d-official`` leaves the frames
of later scenes out and counts them (``official_frames_other_scene``).

Categories: the synth objects are the NOCS shapes; they are written as the HouseCat6D class
of the same kind: bottle -> bottle, can -> can, mug -> cup, camera -> box (a boxy object).
Those four are the default; bowl and laptop have no HouseCat6D counterpart and are refused.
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

__all__ = ["HOUSECAT_OF", "write_housecat6d_layout", "generate_housecat6d_layout"]

#: synth (NOCS) category -> the HouseCat6D class it is written as.
HOUSECAT_OF = {"bottle": "bottle", "can": "can", "mug": "cup", "camera": "box"}


def write_housecat6d_layout(src, out) -> dict:
    """Rewrite a generated test split ``src`` (a synth ``test_set/``) into the HouseCat6D layout
    under ``out``. Returns counts ``{"frames", "scenes", "videos"}``."""
    import cv2

    from posebench.datasets.frames import evaluation_frames, read_depth, read_mask, read_metadata
    from posebench.datasets.housecat6d import HOUSECAT6D_CATEGORIES

    src, out = Path(src), Path(out)
    refs, _ = evaluation_frames(src, "synth")
    from posebench.datasets.registry import get_dataset

    gt = get_dataset("synth").load_gt(src).gt
    row_of = {iid: i for i, iid in enumerate(gt.image_id.tolist())}
    videos: dict = {}
    for ref in refs:
        videos.setdefault(ref.video, []).append(ref)
    scene_K: dict = {}
    next_frame: dict = {}
    n = 0
    for v, (video, frames) in enumerate(videos.items()):
        cat = frames[0].category
        if cat not in HOUSECAT_OF:
            raise PosebenchError(f"synth category {cat} has no HouseCat6D counterpart (written: "
                                 f"{', '.join(HOUSECAT_OF)})", field="categories")
        hc = HOUSECAT_OF[cat]
        cid = HOUSECAT6D_CATEGORIES.index(hc) + 1
        scene = f"test_scene{v + 1}"
        sd = out / scene
        K = np.asarray(read_metadata(video / "metadata")["K"], dtype=np.float64)
        if scene not in scene_K:
            scene_K[scene] = K
            write_file(sd / "intrinsics.txt", "\n".join(" ".join(repr(float(x)) for x in r)
                                                          for r in K) + "\n")
        model = f"{hc}-{video.parent.name}"
        for ref in frames:
            i = row_of.get(ref.image_id)
            if i is None:
                continue
            fr = next_frame.get(scene, 0)
            next_frame[scene] = fr + 1
            stem = f"{fr:06d}"
            rgb = cv2.imread(str(ref.path("rgb")), cv2.IMREAD_COLOR)
            if rgb is None:
                raise PosebenchError("cannot read the generated image", file=ref.path("rgb"))
            depth = np.rint(read_depth(ref.path("depth")) * 1000.0).astype(np.uint16)
            mask = read_mask(ref.path("mask"))
            inst = np.repeat(np.where(mask, 1, 0).astype(np.uint8)[..., None], 3, axis=2)
            write_file(sd / "rgb" / f"{stem}.png", png_bytes(rgb))
            write_file(sd / "depth" / f"{stem}.png", png_bytes(depth))
            write_file(sd / "instance" / f"{stem}.png", png_bytes(inst))
            ys, xs = np.nonzero(mask)
            bbox = ([int(ys.min()), int(xs.min()), int(ys.max()) + 1, int(xs.max()) + 1]
                    if ys.size else [0, 0, 0, 0])
            label = {"instance_ids": np.array([1]), "class_ids": np.array([cid]),
                     "model_list": [model], "bboxes": np.array([bbox]),
                     "rotations": gt.R[i][None].copy(), "translations": gt.t[i][None].copy(),
                     "gt_scales": gt.size[i][None].copy()}
            write_file(sd / "labels" / f"{stem}_label.pkl", pickle.dumps(label, protocol=4))
            n += 1
        meta = sd / "meta.txt"
        write_file(meta, (meta.read_text() if meta.is_file() else "") + f"1 {cid} {model}\n")
    if not n:
        raise PosebenchError("no labelled test frame to convert", file=src)
    return {"frames": n, "scenes": len(scene_K), "videos": len(videos)}


def generate_housecat6d_layout(out, videos=None, frames=None, seed: int = 0, categories=None, *,
                               preset: str = "camera", image_size=None,
                               progress: bool = True) -> dict:
    """Generate ``preset``'s test split (``videos`` per category, default 1) and write it in the
    HouseCat6D layout under ``out``."""
    from posebench.tools.synth.generate import generate

    out = Path(out)
    videos = 1 if videos is None else videos
    cats = list(categories) if categories else list(HOUSECAT_OF)
    other = [c for c in cats if c not in HOUSECAT_OF]
    if other:
        raise PosebenchError(f"--layout housecat6d writes the categories {', '.join(HOUSECAT_OF)} "
                             f"(as {', '.join(HOUSECAT_OF.values())}); not {', '.join(other)}",
                             field="categories")
    if out.is_dir() and any(out.glob("test_scene*")):
        raise PosebenchError("already holds test_scene*/ folders (remove them first)", file=out)
    make_folder(out)
    tmp = Path(tempfile.mkdtemp(prefix=".synth-", dir=out))
    try:
        rep = generate(tmp, preset, "test", videos, frames, seed, cats, image_size=image_size,
                       progress=progress)
        counts = write_housecat6d_layout(rep.root, out)
        info = json.loads((tmp / "synth.json").read_text(encoding="utf-8"))
        info["layout"] = "housecat6d"
        info["housecat6d_classes"] = {c: HOUSECAT_OF[c] for c in cats}
        write_file(out / "synth.json", json.dumps(info, indent=2, sort_keys=True) + "\n")
        return {**counts, "base": str(out)}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
