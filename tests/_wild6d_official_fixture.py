"""A small Wild6D ``test_set/`` with the release's quirks, and predictions on it.

Used by ``tests/test_protocol_wild6d_official.py``; the golden numbers in
``tests/data/wild6d_official_golden.json`` were produced by running the official Wild6D
evaluation code on exactly these files (see that file's ``how`` entry). Everything is built
from ``random.Random`` and plain float arithmetic, so every Python / NumPy version writes the
same numbers (the pickles differ only in how NumPy names its modules).

Quirks, per category (frames listed in ``test_list_<cat>.txt``; ``N`` annotations):

- bottle/0001/1 (N=70, frames 0..77 listed: 8 past the end of a short list),
  bottle/0001/2 (N=45), bottle/0002/1 (frames listed, **no annotation file**);
- bowl/0003/1 (N=60), bowl/0004/2 (N=40, frames 0..44 listed);
- camera/0005/1 (N=55), camera/0006/1 (N=50, names with a zero-padded frame number, so their
  results files sort as ``..._0007`` and not ``..._7``);
- laptop/0007/1 (N=60), laptop/0008/3 (N=50, its first 12 annotation names are copies of
  ``laptop/0007/1/<k>``: **results-file name collisions**; the laptop test list is shuffled, so
  which frame's file survives is decided by list order);
- mug/0009/1 (N=55, names say ``cup``), mug/0010/2 (N=45, names say ``mug``), mug/0011/1 (N=40,
  ``cup``; frame 21's name repeats frame 20's: a collision inside a video).

Predictions (``variant``): ``"one"``: one per listed annotated frame (what the official script
produces); ``"extras"``: the same with some frames left without prediction and a second
prediction on some others. Every prediction is the GT box perturbed by a seeded amount (a tenth
of them far off); scores are random (``wild6d-official`` must ignore them).
"""
from __future__ import annotations

import csv
import json
import math
import pickle
import random
from pathlib import Path

LIST_PREFIX = "data/UCSD_POSE_RGBD/test_set"
CATEGORIES = ("bottle", "bowl", "camera", "laptop", "mug")
CLASS_ID = {"bottle": 1, "bowl": 2, "camera": 3, "laptop": 5, "mug": 6}
SIZES = {"bottle": (0.08, 0.22, 0.08), "bowl": (0.16, 0.07, 0.16), "camera": (0.12, 0.09, 0.10),
         "laptop": (0.32, 0.22, 0.25), "mug": (0.12, 0.10, 0.09)}

# (cat, obj, seq): (number of annotations or None for no file, frames listed, name style)
VIDEOS = {
    ("bottle", "0001", "1"): (70, 78, "plain"),
    ("bottle", "0001", "2"): (45, 45, "plain"),
    ("bottle", "0002", "1"): (None, 20, "plain"),
    ("bowl", "0003", "1"): (60, 60, "plain"),
    ("bowl", "0004", "2"): (40, 45, "plain"),
    ("camera", "0005", "1"): (55, 55, "plain"),
    ("camera", "0006", "1"): (50, 50, "padded"),
    ("laptop", "0007", "1"): (60, 60, "plain"),
    ("laptop", "0008", "3"): (50, 50, "copy12:laptop/0007/1"),
    ("mug", "0009", "1"): (55, 55, "cup"),
    ("mug", "0010", "2"): (45, 45, "plain"),
    ("mug", "0011", "1"): (40, 40, "cup-dup21"),
}


def _quat_matrix(q):
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]


def _matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def _random_rotation(rng):
    return _quat_matrix([rng.gauss(0, 1) for _ in range(4)])


def _small_rotation(rng, max_deg):
    ang = math.radians(rng.uniform(0, max_deg))
    ax = [rng.gauss(0, 1) for _ in range(3)]
    n = math.sqrt(sum(a * a for a in ax))
    s = math.sin(ang / 2) / n
    return _quat_matrix([math.cos(ang / 2), ax[0] * s, ax[1] * s, ax[2] * s])


def _name(style, cat, obj, seq, frame):
    if style == "padded":
        return f"{cat}/{obj}/{seq}/{frame:04d}"
    if style.startswith("cup"):
        if style == "cup-dup21" and frame == 21:
            frame = 20
        return f"cup/{obj}/{seq}/{frame}"
    if style.startswith("copy12:") and frame < 12:
        return f"{style[len('copy12:'):]}/{frame}"
    return f"{cat}/{obj}/{seq}/{frame}"


def annotations():
    """``{(cat, obj, seq): [entry dicts with plain lists] or None}`` (seeded)."""
    out = {}
    for (cat, obj, seq), (n_ann, _, style) in VIDEOS.items():
        rng = random.Random(f"gt:{cat}:{obj}:{seq}")
        if n_ann is None:
            out[(cat, obj, seq)] = None
            continue
        base = [s * rng.uniform(0.8, 1.25) for s in SIZES[cat]]
        R0 = _random_rotation(rng)
        t0 = [rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.4, 0.9)]
        entries = []
        for f in range(n_ann):
            R = _matmul(_small_rotation(rng, 3.0 * f / max(n_ann, 1) + 1), R0)
            t = [t0[0] + 0.002 * f, t0[1] - 0.001 * f, t0[2] + rng.uniform(-0.01, 0.01)]
            entries.append({"name": _name(style, cat, obj, seq, f), "class_id": CLASS_ID[cat],
                            "rotation": R, "translation": t, "size": list(base)})
        out[(cat, obj, seq)] = entries
    return out


def test_list_lines():
    """``{cat: [line, ...]}`` in file order (the laptop list shuffled)."""
    lists = {c: [] for c in CATEGORIES}
    for (cat, obj, seq), (_, n_list, _) in VIDEOS.items():
        for f in range(n_list):
            lists[cat].append(f"{LIST_PREFIX}/{cat}/{obj}/{seq}/rgbd/{f}.jpg")
    random.Random("laptop-list").shuffle(lists["laptop"])
    return lists


def _perturb(rng, e):
    far = rng.random() < 0.1
    q = rng.random()
    R = _matmul(_small_rotation(rng, 120.0 if far else 2.0 + 20.0 * q), e["rotation"])
    dt = 0.3 if far else 0.004 + 0.04 * q
    t = [x + rng.uniform(-dt, dt) for x in e["translation"]]
    size = [s * rng.uniform(0.85, 1.2) for s in e["size"]]
    return R, t, size


def predictions(variant="one"):
    """Prediction rows ``(image_id, category, score, R (3x3 lists), t, size)``, in file order."""
    anns = annotations()
    rows = []
    for (cat, obj, seq), (n_ann, n_list, _) in VIDEOS.items():
        rng = random.Random(f"pred:{cat}:{obj}:{seq}")
        extra = random.Random(f"extras:{cat}:{obj}:{seq}")
        entries = anns[(cat, obj, seq)]
        for f in range(n_list):
            if entries is None or f >= len(entries):
                # the official script writes nothing for these frames; a submission may predict
                # them anyway (they are ignored and counted)
                e = {"rotation": _random_rotation(rng), "translation": [0.0, 0.0, 0.6],
                     "size": list(SIZES[cat])}
            else:
                e = entries[f]
            R, t, size = _perturb(rng, e)
            score = rng.random()
            iid = f"{cat}/{obj}/{seq}/{f}"
            if variant == "extras":
                u = extra.random()
                if u < 0.08:
                    continue  # no prediction on this frame
                rows.append((iid, cat, score, R, t, size))
                if u > 0.9:
                    R2, t2, s2 = _perturb(extra, e)
                    rows.append((iid, cat, extra.random(), R2, t2, s2))
                continue
            rows.append((iid, cat, score, R, t, size))
    return rows


def write_test_set(root):
    """Write ``root`` (the ``test_set/`` folder): test lists, annotation pickles, metadata."""
    import numpy as np

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    for (cat, obj, seq), entries in annotations().items():
        vdir = root / cat / obj / seq
        vdir.mkdir(parents=True, exist_ok=True)
        (vdir / "metadata").write_text(json.dumps(
            {"K": [591.0, 0, 0, 0, 590.0, 0, 240.0, 320.0, 1.0], "w": 480, "h": 640, "fps": 30}))
        if entries is None:
            continue
        d = root / "pkl_annotations" / cat
        d.mkdir(parents=True, exist_ok=True)
        arr = [{"name": e["name"], "class_id": e["class_id"],
                "rotation": np.array(e["rotation"], dtype=np.float64),
                "translation": np.array(e["translation"], dtype=np.float64),
                "size": np.array(e["size"], dtype=np.float64)} for e in entries]
        with open(d / f"{cat}-{obj}-{seq}.pkl", "wb") as fh:
            pickle.dump({"annotations": arr}, fh, protocol=2)
    for cat, lines in test_list_lines().items():
        (root / f"test_list_{cat}.txt").write_text("".join(ln + "\n" for ln in lines))
    return root


def write_predictions_csv(path, variant="one"):
    """Write the predictions as a posebench CSV (floats with ``repr``: read back bit-exactly)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["image_id", "category", "score", "R", "t", "size"])
        for iid, cat, score, R, t, size in predictions(variant):
            w.writerow([iid, cat, repr(score), " ".join(repr(x) for r in R for x in r),
                        " ".join(repr(x) for x in t), " ".join(repr(x) for x in size)])
    return path
