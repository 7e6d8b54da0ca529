"""REAL275 / CAMERA25 GT from Shape-Prior label pickles, written with its exact keys and dtypes."""
from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from posebench.datasets import load_eval_set
from posebench.datasets.shape_prior import load_shape_prior
from posebench.errors import PosebenchError
from posebench.formats.nocs_pkl import write_results
from posebench.formats.predictions import write_predictions
from posebench.records import NOCS_CATEGORIES, BoxTable


def make_label(rng, class_ids, seed):
    """A ``*_label.pkl`` dict exactly as object-deformnet's annotate_test_data writes it."""
    n = len(class_ids)
    R = Rotation.random(n, random_state=seed).as_matrix() if n else np.zeros((0, 3, 3))
    t = rng.uniform([-0.3, -0.3, 0.5], [0.3, 0.3, 1.2], (n, 3))
    size = rng.uniform(0.3, 0.9, (n, 3))       # NOCS-normalised model extents
    s = rng.uniform(0.1, 0.35, n)               # scale factor to metres
    poses = np.tile(np.eye(4, dtype=np.float32), (n, 1, 1))
    poses[:, :3, :3] = s[:, None, None] * R
    poses[:, :3, 3] = t
    return {
        "class_ids": np.array(class_ids), "bboxes": np.zeros((n, 4), np.int32),
        "instance_ids": list(range(1, n + 1)), "model_list": [f"model_{i}" for i in range(n)],
        "size": size, "scales": s.astype(np.float32), "rotations": R.astype(np.float32),
        "translations": t.astype(np.float32), "poses": poses.astype(np.float32),
        "handle_visibility": rng.integers(0, 2, n),
    }


def write_real_layout(data: Path, frames: dict, *, sub="Real", subset="test", listed=None):
    """``frames``: {"scene_1/0000": label dict or None (listed, no label file)}."""
    base = data / sub
    lines = []
    for fid, label in frames.items():
        scene, idx = fid.split("/")
        lines.append(f"{subset}/{scene}/{idx}")
        if label is None:
            continue
        d = base / subset / scene
        d.mkdir(parents=True, exist_ok=True)
        with open(d / f"{idx}_label.pkl", "wb") as fh:
            pickle.dump(label, fh, protocol=4)
    base.mkdir(parents=True, exist_ok=True)
    lst = "test_list.txt" if sub == "Real" else "val_list.txt"
    (base / lst).write_text("\n".join(listed if listed is not None else lines) + "\n")


def standard_real(data: Path, seed=0):
    rng = np.random.default_rng(seed)
    frames = {
        "scene_1/0000": make_label(rng, [1, 6, 2], seed),
        "scene_1/0001": make_label(rng, [6], seed + 1),
        "scene_2/0000": None,                       # listed, no label file
        "scene_10/0003": make_label(rng, [0, 5], seed + 2),  # a background id
        "scene_2/0004": make_label(rng, [], seed + 3),       # no objects
    }
    write_real_layout(data, frames)
    return frames


def test_real275_labels(tmp_path):
    frames = standard_real(tmp_path / "data")
    for root in (tmp_path / "data", tmp_path / "data" / "Real"):
        g = load_shape_prior(root, "real275")
        assert g.frames == ["scene_10/0003", "scene_1/0000", "scene_1/0001", "scene_2/0004"]
        assert g.known_frames == {"scene_2/0000"}
        assert g.counts["frames_no_annotation_file"] == 1 and g.counts["gt_ignored_background"] == 1
        assert g.counts["frames_empty_gt"] == 1 and g.counts["gt_objects"] == 5
        assert list(g.gt.image_id) == ["scene_10/0003", "scene_1/0000", "scene_1/0000",
                                       "scene_1/0000", "scene_1/0001"]
    lab = frames["scene_1/0000"]
    rows = np.flatnonzero(g.gt.image_id == "scene_1/0000")
    assert list(g.gt.category[rows]) == ["bottle", "mug", "bowl"]
    assert np.array_equal(g.gt.RT[rows], lab["poses"].astype(np.float64))
    assert np.array_equal(g.gt.scale[rows], lab["size"])
    np.testing.assert_allclose(g.gt.R[rows], lab["rotations"], atol=1e-6)
    np.testing.assert_allclose(g.gt.size[rows], lab["size"] * lab["scales"][:, None], rtol=1e-6)
    assert g.gt.handle_visible[rows].tolist() == [bool(v) for v in lab["handle_visibility"]]


def test_camera25_layout_and_missing_list(tmp_path):
    rng = np.random.default_rng(1)
    frames = {"00000/0000": make_label(rng, [3], 1), "00012/0007": make_label(rng, [4, 4], 2)}
    data = tmp_path / "data"
    base = data / "CAMERA"
    for fid, lab in frames.items():
        scene, idx = fid.split("/")
        (base / "val" / scene).mkdir(parents=True)
        with open(base / "val" / scene / f"{idx}_label.pkl", "wb") as fh:
            pickle.dump(lab, fh)
    g = load_shape_prior(data, "camera25")  # no val_list.txt: every label is a frame
    assert g.frames == ["00000/0000", "00012/0007"] and g.counts["test_list_missing"] == 1
    assert any("val_list.txt" in n for n in g.notes)
    (base / "val_list.txt").write_text("val/00012/0007\n")
    g = load_shape_prior(data, "camera25")
    assert g.frames == ["00012/0007"] and list(g.gt.category) == ["can", "can"]


def test_wrong_root_and_bad_labels(tmp_path):
    with pytest.raises(PosebenchError, match="Shape-Prior"):
        load_shape_prior(tmp_path, "real275")
    rng = np.random.default_rng(2)
    lab = make_label(rng, [1, 7], 3)
    write_real_layout(tmp_path / "data", {"scene_1/0000": lab})
    with pytest.raises(PosebenchError) as ei:
        load_shape_prior(tmp_path / "data", "real275")
    assert (ei.value.row, ei.value.field) == (2, "class_ids") and "not a NOCS class" in str(ei.value)
    lab = make_label(rng, [1], 3)
    del lab["poses"]
    write_real_layout(tmp_path / "data", {"scene_1/0000": lab})
    with pytest.raises(PosebenchError, match="annotate_test_data") as ei:
        load_shape_prior(tmp_path / "data", "real275")
    assert ei.value.field == "poses"
    lab = make_label(rng, [1], 3)
    lab["poses"][0, :3, 3] = [100.0, 20.0, 800.0]  # millimetres
    write_real_layout(tmp_path / "data", {"scene_1/0000": lab})
    with pytest.raises(PosebenchError, match="millimetres"):
        load_shape_prior(tmp_path / "data", "real275")
    write_real_layout(tmp_path / "data", {"scene_1/0000": make_label(rng, [1], 3)},
                      listed=["test/scene_1/0000", "test/room/12"])
    with pytest.raises(PosebenchError) as ei:
        load_shape_prior(tmp_path / "data", "real275")
    assert ei.value.row == 2 and "scene_1/0000" in str(ei.value)


def test_csv_with_labels_equals_results_pickles_with_the_same_gt(tmp_path):
    """Two routes to the same evaluation: CSV + Shape-Prior labels, and results pickles."""
    standard_real(tmp_path / "data")
    g = load_shape_prior(tmp_path / "data", "real275")
    rng = np.random.default_rng(7)
    n = 7
    pred_ids = rng.choice(g.frames, n)
    pred = BoxTable.from_poses(pred_ids, rng.choice(NOCS_CATEGORIES, n),
                               Rotation.random(n, random_state=3).as_matrix(),
                               rng.uniform(-0.2, 0.8, (n, 3)), rng.uniform(0.05, 0.3, (n, 3)),
                               score=rng.uniform(0, 1, n))
    write_predictions(tmp_path / "csv", pred, meta={"dataset": "real275"})
    a = load_eval_set("real275", tmp_path / "csv", data_root=tmp_path / "data")
    write_results(tmp_path / "pkl", "real275", a.frames, a.gt, a.pred)
    b = load_eval_set("real275", tmp_path / "pkl", fmt="auto")
    assert a.frames == b.frames and a.categories == b.categories
    for side in ("gt", "pred"):
        ta, tb = getattr(a, side), getattr(b, side)
        assert list(ta.image_id) == list(tb.image_id) and list(ta.category) == list(tb.category)
        for k in ("RT", "scale", "R", "t", "size", "score", "handle_visible"):
            assert np.array_equal(getattr(ta, k), getattr(tb, k)), (side, k)
    assert a.counts["predictions"] == b.counts["predictions"] == n
