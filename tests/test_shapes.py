"""posebench.shapes: the ``shape`` column of prediction CSVs, shape files, and GT shapes of the
synth, REAL275 and CAMERA25 layouts."""
from __future__ import annotations

import os
import pickle
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from posebench.datasets import load_eval_set
from posebench.datasets.ids import canonical_image_id
from posebench.datasets.shape_prior import load_shape_prior
from posebench.errors import PosebenchError
from posebench.formats.predictions import read_predictions, write_predictions
from posebench.records import BoxTable
from posebench.shapes import (
    GTShapes,
    check_shape_cell,
    prediction_shape_paths,
    read_obj_triangles,
    read_shape_points,
)
from tests.test_datasets_shape_prior import make_label, write_real_layout

WILD = partial(canonical_image_id, "wild6d")
HEAD = "image_id,category,score,R,t,size"
ROW = "bottle/0001/1/{f},bottle,0.9,1 0 0 0 1 0 0 0 1,0 0 0.5,0.1 0.2 0.1"


def box_obj(ext, path, quads=False):
    """An OBJ of a box with full extents ``ext`` centred at the origin (triangles or quads)."""
    x, y, z = np.asarray(ext, dtype=float) / 2
    v = [(sx * x, sy * y, sz * z) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    quad_faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4),
                  (1, 5, 7, 3)]
    lines = ["# box", "mtllib box.mtl", "o box"] + [f"v {a:.9f} {b:.9f} {c:.9f}" for a, b, c in v]
    lines += ["vn 0 0 1", "vt 0 0"]
    for q in quad_faces:
        if quads:
            lines.append("f " + " ".join(f"{k + 1}/1/1" for k in q))
        else:
            lines += [f"f {q[0] + 1} {q[1] + 1} {q[2] + 1}", f"f {q[0] + 1} {q[2] + 1} {q[3] + 1}"]
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text("\n".join(lines) + "\n")
    return np.array(v)


def write_csv(folder: Path, rows: list[str], header=HEAD + ",shape") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    p = folder / "preds.csv"
    p.write_text(header + "\n" + "\n".join(rows) + "\n")
    return p


# ---------------------------------------------------------------------------------------------
# the shape column


def test_shape_column_read_and_resolved(tmp_path):
    sub = tmp_path / "preds"
    (sub / "shapes").mkdir(parents=True)
    np.save(sub / "shapes" / "a.npy", np.zeros((5, 3)))
    p = write_csv(sub, [ROW.format(f=0) + ",shapes/a.npy", ROW.format(f=1) + ","])
    pf = read_predictions(sub, dataset="wild6d", image_id=WILD)
    assert len(pf.boxes) == 2
    assert not any("ignored columns" in n for n in pf.notes)
    paths = prediction_shape_paths(pf.boxes)
    assert paths.tolist() == [str((sub / "shapes" / "a.npy").resolve()), ""]
    # a single CSV path: relative to its folder too
    assert prediction_shape_paths(read_predictions(p, image_id=WILD).boxes)[0] == paths[0]


def test_without_shape_column_nothing_changes(tmp_path):
    sub = tmp_path / "preds"
    write_csv(sub, [ROW.format(f=0)], header=HEAD)
    pf = read_predictions(sub, dataset="wild6d", image_id=WILD)
    assert prediction_shape_paths(pf.boxes).tolist() == [""]


@pytest.mark.parametrize("cell, msg", [
    ("/etc/passwd.npy", "absolute path"),
    ("../outside.npy", "outside the submission folder"),
    ("shapes/missing.npy", "no such file"),
    ("shapes/a.txt", "unknown shape file type"),
    ("shapes.npy", "not a file"),
    ("link.npy", "outside the submission folder"),
])
def test_bad_shape_cells(tmp_path, cell, msg):
    sub = tmp_path / "preds"
    (sub / "shapes").mkdir(parents=True)
    (sub / "shapes.npy").mkdir()
    (sub / "shapes" / "a.txt").write_text("x")
    np.save(tmp_path / "outside.npy", np.zeros((2, 3)))
    os.symlink(tmp_path / "outside.npy", sub / "link.npy")
    write_csv(sub, [ROW.format(f=0) + ",", ROW.format(f=1) + "," + cell])
    with pytest.raises(PosebenchError) as ei:
        read_predictions(sub, image_id=WILD)
    text = str(ei.value)
    assert "preds.csv, row 2, field 'shape'" in text and msg in text and "\n" not in text
    problems: list = []
    pf = read_predictions(sub, image_id=WILD, problems=problems)
    assert len(problems) == 1 and len(pf.boxes) == 1 and pf.counts["pred_rows_invalid"] == 1


def test_symlink_inside_is_fine(tmp_path):
    sub = tmp_path / "preds"
    (sub / "shapes").mkdir(parents=True)
    np.save(sub / "shapes" / "a.npy", np.ones((3, 3)) * 0.01)
    os.symlink(sub / "shapes" / "a.npy", sub / "alias.npy")
    assert check_shape_cell("alias.npy", sub) == str((sub / "shapes" / "a.npy").resolve())


def test_write_predictions_with_shapes_round_trip(tmp_path):
    out = tmp_path / "out"
    (out / "s").mkdir(parents=True)
    np.save(out / "s" / "0.npy", np.zeros((4, 3)))
    boxes = {"image_id": ["bottle/0001/1/0", "bottle/0001/1/1"], "category": ["bottle"] * 2,
             "score": [0.5, 0.6], "R": np.tile(np.eye(3), (2, 1, 1)),
             "t": [[0, 0, 0.5]] * 2, "size": [[0.1, 0.2, 0.1]] * 2, "shape": ["s/0.npy", ""]}
    csv_path = write_predictions(out, boxes)
    assert csv_path.read_text().splitlines()[0] == HEAD + ",shape"
    pf = read_predictions(out, image_id=WILD)
    assert prediction_shape_paths(pf.boxes).tolist() == [str((out / "s" / "0.npy").resolve()), ""]
    boxes["shape"] = ["s/none.npy", ""]
    with pytest.raises(PosebenchError, match=r"row 1, field 'shape'.*no such file"):
        write_predictions(tmp_path / "out2", boxes)
    # without shapes the file is exactly what it was
    boxes.pop("shape")
    p2 = write_predictions(tmp_path / "out3", boxes)
    assert p2.read_text().splitlines()[0] == HEAD


# ---------------------------------------------------------------------------------------------
# shape files


def test_read_shape_points_npy(tmp_path):
    pts = np.random.default_rng(0).normal(size=(50, 3)) * 0.05
    np.save(tmp_path / "a.npy", pts)
    assert np.array_equal(read_shape_points(tmp_path / "a.npy"), pts)
    np.save(tmp_path / "f32.npy", pts.astype(np.float32))
    assert read_shape_points(tmp_path / "f32.npy").dtype == np.float64


@pytest.mark.parametrize("arr, msg", [
    (np.zeros((5, 2)), "shape"),
    (np.zeros((0, 3)), "no points"),
    (np.zeros((5, 3), dtype=np.int64), "float array"),
    (np.array([[0, 0, np.nan]]), "NaN"),
    (np.array([[0, 0, 120.0]]), "millimetres"),
    (np.array([{"a": 1}], dtype=object), "pickles"),
])
def test_bad_npy(tmp_path, arr, msg):
    np.save(tmp_path / "b.npy", arr, allow_pickle=True)
    with pytest.raises(PosebenchError) as ei:
        read_shape_points(tmp_path / "b.npy", source="preds/a.csv:7")
    assert msg in str(ei.value)
    assert str(ei.value).startswith("preds/a.csv, row 7, field 'shape': b.npy:")


def test_garbage_files(tmp_path):
    (tmp_path / "g.npy").write_bytes(b"not numpy")
    (tmp_path / "g.ply").write_bytes(b"\x00\x01garbage")
    for name in ("g.npy", "g.ply"):
        with pytest.raises(PosebenchError, match="not a readable"):
            read_shape_points(tmp_path / name, source="x.csv:1")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
@pytest.mark.parametrize("suffix", [".npy", ".obj", ".ply"])
def test_shape_file_that_is_a_fifo_or_too_big_is_refused_without_blocking(tmp_path, suffix, monkeypatch):
    """Shape files are read through posebench.fileio: a FIFO named ``x.npy`` (which a plain
    open would block on) and a file over the size limit give one-line errors naming the row."""
    import posebench.shapes as shapes

    os.mkfifo(tmp_path / f"fifo{suffix}")
    with pytest.raises(PosebenchError) as ei:
        read_shape_points(tmp_path / f"fifo{suffix}", source="preds/a.csv:3")
    msg = str(ei.value)
    assert msg.startswith("preds/a.csv, row 3, field 'shape': fifo") and "not a regular file" in msg
    assert "\n" not in msg
    np.save(tmp_path / "big.npy", np.zeros((100, 3)))
    (tmp_path / f"big{suffix}").write_bytes((tmp_path / "big.npy").read_bytes())
    monkeypatch.setattr(shapes, "MAX_SHAPE_BYTES", 1000)
    with pytest.raises(PosebenchError, match=r"row 3, field 'shape': big.*at most 1000 bytes"):
        read_shape_points(tmp_path / f"big{suffix}", source="preds/a.csv:3")


def test_mesh_shapes_are_sampled_and_seeded(tmp_path):
    box_obj([0.1, 0.2, 0.3], tmp_path / "m.obj", quads=True)
    a = read_shape_points(tmp_path / "m.obj", n_samples=2000)
    assert a.shape == (2000, 3)
    assert np.array_equal(a, read_shape_points(tmp_path / "m.obj", n_samples=2000))
    # every sample on the box surface
    half = np.array([0.05, 0.1, 0.15])
    assert np.all(np.abs(a) <= half + 1e-12)
    assert np.all(np.min(half - np.abs(a), axis=1) < 1e-12)
    import trimesh

    mesh = trimesh.creation.box(extents=[0.1, 0.2, 0.3])
    mesh.export(tmp_path / "m.ply")
    b = read_shape_points(tmp_path / "m.ply", n_samples=1000)
    assert b.shape == (1000, 3) and np.all(np.abs(b) <= half + 1e-7)  # float32 PLY
    cloud = trimesh.PointCloud(np.random.default_rng(1).uniform(-0.05, 0.05, (30, 3)))
    cloud.export(tmp_path / "c.ply")
    c = read_shape_points(tmp_path / "c.ply")
    assert np.allclose(c, cloud.vertices)


def test_read_obj_triangles(tmp_path):
    (tmp_path / "q.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\nf -4 -3 -2\n")
    v, f = read_obj_triangles(tmp_path / "q.obj")
    assert v.shape == (4, 3) and f.tolist() == [[0, 1, 2], [0, 2, 3], [0, 1, 2]]
    (tmp_path / "bad.obj").write_text("v 0 0 0\nf 1 2 3\n")
    with pytest.raises(ValueError, match="line 2: face index out of range"):
        read_obj_triangles(tmp_path / "bad.obj")
    (tmp_path / "bad2.obj").write_text("v 0 0 x\n")
    with pytest.raises(ValueError, match="line 1: malformed vertex"):
        read_obj_triangles(tmp_path / "bad2.obj")


# ---------------------------------------------------------------------------------------------
# GT shapes


def gt_table(ids, cats, source=None, RT=None, size=None):
    n = len(ids)
    return BoxTable.from_poses(ids, cats, np.tile(np.eye(3), (n, 1, 1)), np.zeros((n, 3)),
                               size if size is not None else np.full((n, 3), 0.1), RT=RT,
                               source=source)


def test_gt_synth(tmp_path):
    root = tmp_path / "test_set"
    ext = np.array([0.08, 0.12, 0.06])
    box_obj(ext, root / "obj_models" / "mug" / "0002.obj")
    gts = GTShapes("synth", root, n_samples=3000)
    assert gts.available
    gt = gt_table(["mug/0002/1/0", "mug/0002/3/7"], ["mug", "mug"])
    nocs, metric = gts.points(gt, 0)
    assert nocs.shape == metric.shape == (3000, 3)
    assert np.allclose(metric, nocs * np.linalg.norm(ext), rtol=1e-15)
    assert np.all(np.abs(metric) <= ext / 2 + 1e-12)
    assert np.linalg.norm(2 * np.abs(nocs).max(axis=0)) == pytest.approx(1.0, abs=2e-3)
    n2, _ = gts.points(gt, 1)  # same model: cached, the same samples
    assert n2 is nocs
    with pytest.raises(PosebenchError, match="missing"):
        gts.points(gt_table(["mug/0009/1/0"], ["mug"]), 0)


def test_gt_wild6d_and_pickles_have_none(tmp_path):
    w = GTShapes("wild6d", tmp_path)
    assert not w.available and "Wild6D releases no ground-truth shapes" in w.reason
    p = GTShapes("real275", None)
    assert not p.available and "--data-root" in p.reason
    assert not GTShapes("synth", tmp_path).available  # no obj_models/


def _real_data(tmp_path, with_meta):
    data = tmp_path / "data"
    rng = np.random.default_rng(0)
    lab = make_label(rng, [1, 6], 0)
    lab["model_list"] = ["bottle_red_stanford_norm", "mug_brown_starbucks_norm"]
    write_real_layout(data, {"scene_1/0000": lab})
    models = data / "obj_models" / "real_test"
    exts = {"bottle_red_stanford_norm": np.array([0.07, 0.2, 0.07]),
            "mug_brown_starbucks_norm": np.array([0.12, 0.09, 0.085])}
    for name, e in exts.items():
        box_obj(e, models / f"{name}.obj")
        (models / f"{name}.txt").write_text(" ".join(f"{x:.6f}" for x in e) + "\n")
    if with_meta:
        with open(data / "obj_models" / "mug_meta.pkl", "wb") as fh:
            pickle.dump({"mug_brown_starbucks_norm": [np.array([0.05, 0.0, 0.0]), 0.9]}, fh)
    return data, lab, exts


@pytest.mark.parametrize("with_meta", [True, False])
def test_gt_real275(tmp_path, with_meta):
    data, lab, exts = _real_data(tmp_path, with_meta)
    g = load_shape_prior(data, "real275")
    gts = GTShapes("real275", data / "Real", n_samples=2000)
    assert gts.available and gts.obj_models == data / "obj_models"
    order = [gts.model_of(g.gt, i) for i in range(len(g.gt))]
    assert sorted(order) == sorted(lab["model_list"])
    for i, name in enumerate(order):
        nocs, metric = gts.points(g.gt, i)
        e = exts[name]
        s = float(np.cbrt(np.linalg.det(g.gt.RT[i][:3, :3])))
        assert np.allclose(metric, nocs * s, rtol=1e-12)
        if name.startswith("bottle"):
            assert np.all(np.abs(nocs) <= e / 2 / np.linalg.norm(e) + 1e-12)
        else:
            assert bool(gts.notes) != with_meta
            if with_meta:  # Shape-Prior's re-centring: scale * (points + shift)
                raw = nocs / 0.9 - np.array([0.05, 0, 0])
                assert np.all(np.abs(raw) <= e / 2 / np.linalg.norm(e) + 1e-12)


def test_gt_camera25(tmp_path):
    data = tmp_path / "data"
    rng = np.random.default_rng(1)
    lab = make_label(rng, [3], 1)
    lab["model_list"] = ["abc123"]
    write_real_layout(data, {"00000/0000": lab}, sub="CAMERA", subset="val")
    # an asymmetric unit-diagonal model: z must be flipped into the NOCS frame
    (data / "obj_models" / "val" / "02942699" / "abc123").mkdir(parents=True)
    (data / "obj_models" / "val" / "02942699" / "abc123" / "model.obj").write_text(
        "v 0 0 0.1\nv 0.2 0 0.1\nv 0 0.2 0.3\nf 1 2 3\n")
    g = load_shape_prior(data, "camera25")
    gts = GTShapes("camera25", data, n_samples=500)
    nocs, metric = gts.points(g.gt, 0)
    assert np.all(nocs[:, 2] <= -0.1 + 1e-12) and np.all(nocs[:, 2] >= -0.3 - 1e-12)
    s = float(np.cbrt(np.linalg.det(g.gt.RT[0][:3, :3])))
    assert np.allclose(metric, nocs * s)


def test_gt_model_list_missing(tmp_path):
    data = tmp_path / "data"
    lab = make_label(np.random.default_rng(2), [1], 2)
    del lab["model_list"]
    write_real_layout(data, {"scene_1/0000": lab})
    (data / "obj_models" / "real_test").mkdir(parents=True)
    g = load_shape_prior(data, "real275")
    with pytest.raises(PosebenchError, match="model_list"):
        GTShapes("real275", data).points(g.gt, 0)


def test_eval_set_keeps_shape_sources(tmp_path):
    # predictions read through load_eval_set still point at their CSV rows
    data, lab, _ = _real_data(tmp_path, True)
    sub = tmp_path / "preds"
    (sub / "s").mkdir(parents=True)
    np.save(sub / "s" / "a.npy", np.zeros((3, 3)))
    rows = ["scene_1/0000,bottle,0.9,1 0 0 0 1 0 0 0 1,0 0 0.5,0.1 0.2 0.1,s/a.npy",
            "scene_1/0000,mug,0.8,1 0 0 0 1 0 0 0 1,0 0 0.5,0.1 0.2 0.1,"]
    write_csv(sub, rows)
    es = load_eval_set("real275", sub, data_root=data)
    paths = prediction_shape_paths(es.pred)
    assert sorted(paths.tolist()) == ["", str((sub / "s" / "a.npy").resolve())]
