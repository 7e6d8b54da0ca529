"""Visible fractions for the failure breakdown (``posebench/visibility.py``, the datasets'
``visible_fractions`` hooks, ``docs/breakdown.md``): the definition on hand-made masks, the
REAL275 reader on a Shape-Prior layout written here, and ``posebench score --breakdown`` end
to end on a synth split with exact masks."""
from __future__ import annotations

import pickle

import numpy as np
import pytest

from posebench.raster import render, silhouette
from posebench.visibility import Visibility, visible_fraction

K = np.array([[500.0, 0.0, 159.5], [0.0, 500.0, 119.5], [0.0, 0.0, 1.0]])
W, H = 320, 240


def _box(ext):
    """A closed box mesh of full extents ``ext`` centred on the origin."""
    import trimesh

    m = trimesh.creation.box(extents=ext)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def _sphere(r=0.05):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=3, radius=r)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def _rot(ax, ay):
    cx, sx, cy, sy = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay)
    return (np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
            @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]]))


R0 = _rot(0.4, 0.7)
T0 = np.array([0.01, -0.02, 0.6])


def test_silhouette_is_the_render_mask():
    v, f = _box([0.08, 0.12, 0.05])
    a = render([(v, f)], [(R0, T0)], K, (W, H), cull_backfaces=False).mask
    b = silhouette([(v, f)], [(R0, T0)], K, (W, H))
    assert a.sum() > 500 and np.array_equal(a, b)


def test_closed_meshes_are_found_and_their_front_faces_cover_the_silhouette():
    from posebench.visibility import is_closed_outward

    v, f = _sphere(0.05)
    assert is_closed_outward(v, f)
    assert not is_closed_outward(v, f[:, ::-1])          # wound inwards
    assert not is_closed_outward(v, f[1:])               # a hole
    t = np.array([0.02, 0.01, 0.4])
    full = silhouette([(v, f)], [(R0, t)], K, (W, H))
    front = silhouette([(v, f)], [(R0, t)], K, (W, H), cull_backfaces=True)
    assert full.sum() > 1000 and np.array_equal(full, front)
    # the culling is real: one triangle facing the camera is drawn, turned away it is not
    tri = (np.array([[0.0, 0.0, 0.0], [0.0, 0.05, 0.0], [0.05, 0.0, 0.0]]), np.array([[0, 1, 2]]))
    flipped = (tri[0], tri[1][:, ::-1])
    pose = [(np.eye(3), t)]
    assert silhouette([tri], pose, K, (W, H), cull_backfaces=True).sum() > 100
    assert not silhouette([flipped], pose, K, (W, H), cull_backfaces=True).any()
    assert silhouette([flipped], pose, K, (W, H)).sum() > 100


def test_an_unoccluded_object_in_its_own_mask_gives_one():
    v, f = _box([0.08, 0.12, 0.05])
    mask = render([(v, f)], [(R0, T0)], K, (W, H), cull_backfaces=False).mask
    frac = visible_fraction(mask, v, f, R0, T0, K)
    n = int(mask.sum())
    assert abs(frac - 1.0) <= 4 * np.sqrt(n) / n          # a pixel-boundary tolerance
    # the mask of another pose is not the object's
    assert visible_fraction(np.roll(mask, 15, axis=1), v, f, R0, T0, K) < 0.9


def test_a_known_occluder_gives_its_share():
    v, f = _box([0.08, 0.12, 0.05])
    sil = render([(v, f)], [(R0, T0)], K, (W, H), cull_backfaces=False).mask
    ids = np.full((H, W), 255, dtype=np.int32)
    ids[sil] = 1
    rows, cols = np.nonzero(sil)
    left = cols < np.median(cols)                       # the left half of its pixels
    ids[rows[left], cols[left]] = 2                     # another instance in front
    share = 1.0 - left.sum() / sil.sum()
    assert 0.3 < share < 0.7
    assert visible_fraction(ids == 1, v, f, R0, T0, K) == pytest.approx(share, abs=1e-2)
    assert visible_fraction(ids == 2, v, f, R0, T0, K) == pytest.approx(1 - share, abs=1e-2)


def test_an_object_half_outside_the_image():
    v, f = _sphere(0.05)
    z = 0.6
    # centre on the last pixel column: about half of the silhouette is beyond the border
    t = np.array([(W - 1 - K[0, 2]) * z / K[0, 0], 0.0, z])
    wide = render([(v, f)], [(np.eye(3), t)], K, (2 * W, H), cull_backfaces=False).mask
    expect = wide[:, :W].sum() / wide.sum()
    mask = wide[:, :W]                                  # all its pixels in the image visible
    frac = visible_fraction(mask, v, f, np.eye(3), t, K)
    assert 0.4 < expect < 0.6
    assert frac == pytest.approx(expect, abs=1e-2)
    # entirely outside: nothing visible
    t_out = t + np.array([0.3, 0.0, 0.0])
    assert visible_fraction(np.zeros((H, W), bool), v, f, np.eye(3), t_out, K) == 0.0
    with pytest.raises(ValueError, match="behind_camera"):
        visible_fraction(mask, v, f, np.eye(3), np.array([0.0, 0.0, 0.01]), K)


# ----- REAL275 (Shape-Prior test layout) -------------------------------------------------------

def _write_real275(root, *, occlude=0.0, drop_mask=False):
    """A Shape-Prior ``data/`` folder with one test frame of two bottles, masks from renders."""
    import cv2

    base = root / "Real"
    scene = base / "test" / "scene_1"
    scene.mkdir(parents=True)
    models = root / "obj_models" / "real_test"
    models.mkdir(parents=True)
    ext = np.array([0.06, 0.16, 0.07])
    v, f = _box(ext)
    lines = [f"v {a} {b} {c}" for a, b, c in v] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    (models / "bottle_a.obj").write_text("\n".join(lines) + "\n")
    diag = float(np.linalg.norm(ext))
    poses, ts = [], [np.array([-0.08, 0.0, 0.7]), np.array([0.08, 0.02, 0.8])]
    ids = np.full((480, 640), 255, dtype=np.uint8)
    Kr = np.array([[591.0125, 0.0, 322.525], [0.0, 590.16775, 244.11084], [0, 0, 1]])
    shares = []
    for k, t in enumerate(ts):
        R = _rot(0.3 * (k + 1), 0.5)
        P = np.eye(4)
        P[:3, :3], P[:3, 3] = diag * R, t   # NOCS model (unit diagonal) scaled by diag
        poses.append(P)
        sil = render([(v, f)], [(R, t)], Kr, (640, 480), cull_backfaces=False).mask
        ids[sil] = k + 1
        if occlude and k == 0:
            rows, cols = np.nonzero(sil)
            cut = cols < np.quantile(cols, occlude)
            ids[rows[cut], cols[cut]] = 7          # an unannotated occluder
            shares.append(1.0 - cut.sum() / sil.sum())
        else:
            shares.append(1.0)
    label = {"class_ids": np.array([1, 1]), "instance_ids": [1, 2],
             "model_list": ["bottle_a", "bottle_a"], "poses": np.stack(poses).astype(np.float32),
             "size": np.tile(ext / diag, (2, 1)).astype(np.float32),
             "handle_visibility": np.ones(2)}
    (scene / "0000_label.pkl").write_bytes(pickle.dumps(label, protocol=4))
    if not drop_mask:
        cv2.imwrite(str(scene / "0000_mask.png"), ids)
    (base / "test_list.txt").write_text("test/scene_1/0000\n")
    return root, shares


def test_real275_fractions_from_its_masks_and_meshes(tmp_path):
    from posebench.datasets import get_dataset

    root, shares = _write_real275(tmp_path, occlude=0.4)
    ds = get_dataset("real275")
    gt = ds.load_gt(root).gt
    vis = ds.visible_fractions(root, gt)
    assert isinstance(vis, Visibility) and vis.values is not None
    assert vis.counts["renders"] == 2 and vis.counts["frames"] == 1
    # float32 poses: a pixel-boundary tolerance on top of the share
    np.testing.assert_allclose(vis.values, shares, atol=1e-2)
    assert vis.values[0] < 0.7


def test_a_missing_mask_is_nan_and_counted(tmp_path):
    from posebench.datasets import get_dataset
    from posebench.scoring.breakdown import breakdown_of, format_breakdown_table
    from posebench.records import EvalSet

    root, _ = _write_real275(tmp_path, drop_mask=True)
    ds = get_dataset("real275")
    g = ds.load_gt(root)
    vis = ds.visible_fractions(root, g.gt)
    assert np.isnan(vis.values).all()
    assert vis.counts["missing_mask"] == 2 and vis.counts["renders"] == 0
    assert len(vis.notes) == 1 and "0000_mask.png" in vis.notes[0] and "\n" not in vis.notes[0]
    ev = EvalSet(dataset="real275", categories=g.categories, gt=g.gt, pred=g.gt,
                 frames=g.frames)
    b = breakdown_of(ev, "exact", data_root=root)
    v = b["by"]["visible_fraction"]
    assert v["available"] and v["computed"]["no_fraction"] == {"missing_mask": 2}
    assert sum(v["unknown"][c] for c in ("correct", "missed")) == 2
    text = format_breakdown_table(b)
    assert "missing_mask 2" in text and "0000_mask.png" in text


def test_datasets_without_masks_or_meshes_say_why(tmp_path):
    from posebench.datasets import get_dataset
    from posebench.records import BoxTable

    for name, word in (("wild6d", "segmenter"), ("housecat6d", "meshes"),
                       ("omni6dpose", "meshes")):
        vis = get_dataset(name).visible_fractions(tmp_path, BoxTable.empty())
        assert vis.values is None and word in vis.reason and "\n" not in vis.reason, name


# ----- end to end ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def camera_split(tmp_path_factory):
    from posebench.tools.synth.generate import generate

    out = tmp_path_factory.mktemp("vis") / "synth"
    generate(out, "camera", "test", videos=1, frames=3, seed=3, categories=["bottle", "mug"],
             progress=False)
    return out / "test_set"


def test_score_breakdown_bins_every_gt_once(camera_split, tmp_path):
    from posebench.datasets import get_dataset
    from posebench.formats.predictions import write_predictions
    from posebench.records import BoxTable
    from posebench.scorer import score_predictions
    from posebench.scoring.breakdown import GT_CLASSES, format_breakdown_table

    g = get_dataset("synth").load_gt(camera_split).gt
    rng = np.random.default_rng(0)
    t = g.t + rng.normal(0, 0.03, g.t.shape)            # some correct, some not
    write_predictions(tmp_path / "preds", BoxTable.from_poses(
        g.image_id, g.category, g.R, t, g.size, score=np.linspace(0.9, 0.5, len(g))),
        meta={"method": "noisy-gt", "dataset": "synth"})
    rep = score_predictions(tmp_path / "preds", "synth", data_root=camera_split,
                            breakdown=True).report
    v = rep["breakdown"]["by"]["visible_fraction"]
    assert v["available"], v
    n_gt = rep["breakdown"]["categories"]["total"]["gt"]
    assert n_gt == len(g) == 6
    binned = sum(sum(v["counts"][c]) for c in GT_CLASSES)
    unknown = sum(v["unknown"][c] for c in GT_CLASSES)
    assert binned + unknown == n_gt and unknown == 0
    assert v["computed"]["renders"] == n_gt and v["computed"]["no_fraction"] == {}
    vis = np.array(rep["breakdown"]["rows"]["visible"].split(), dtype=float)
    assert np.all((vis[~np.isnan(vis)] >= 0) & (vis[~np.isnan(vis)] <= 1))
    assert "visible fractions: 6 GT objects rendered in 6 frames" in format_breakdown_table(
        rep["breakdown"])


def test_a_segmenter_masked_synth_split_has_none(camera_split, tmp_path):
    import json
    import shutil

    from posebench.datasets import get_dataset

    root = tmp_path / "synth"
    shutil.copytree(camera_split.parent, root)
    sj = root / "synth.json"
    info = json.loads(sj.read_text())
    info["preset"] = "wild"
    sj.write_text(json.dumps(info))
    vis = get_dataset("synth").visible_fractions(root / "test_set",
                                                 get_dataset("synth").load_gt(root / "test_set").gt)
    assert vis.values is None and "segmenter" in vis.reason


def test_redwood75_fractions_match_its_reader_and_the_mesh(tmp_path):
    """The REDWOOD75 hook (GT mesh placed through the dataset's axes) against its frame
    reader's mask over the sequence mesh rendered in its own frame on a 3x enlarged image."""
    from posebench.datasets import get_dataset
    from posebench.shapes import read_obj_triangles
    from posebench.tools.synth.redwood75_layout import generate_redwood75_layout

    generate_redwood75_layout(tmp_path / "d", 1, 2, 0, ["bottle", "mug"], progress=False)
    red = tmp_path / "d" / "redwood"
    ds = get_dataset("redwood75")
    gt = ds.load_gt(red).gt
    vis = ds.visible_fractions(red, gt)
    assert vis.values is not None and vis.counts["renders"] == len(gt) == 4
    refs = {r.image_id: r for r in ds.frame_refs(red)[0]}
    for i in range(len(gt)):
        ref = refs[str(gt.image_id[i])]
        obs = ds.read_observation(ref)
        v, f = read_obj_triangles(ref.mesh)
        Kb = obs.K.copy()
        Kb[0, 2] += 640
        Kb[1, 2] += 480
        big = render([(v, f)], [(np.asarray(ref.R), np.asarray(ref.t))], Kb, (3 * 640, 3 * 480),
                     cull_backfaces=False).mask
        assert not (big[0].any() or big[-1].any() or big[:, 0].any() or big[:, -1].any())
        expect = (obs.mask & big[480:960, 640:1280]).sum() / big.sum()
        assert vis.values[i] == pytest.approx(expect, abs=2e-3)


def test_a_mask_far_outside_its_silhouette_is_flagged():
    """A misplaced mesh (or a wrong mask) clips to a plausible fraction; it is counted."""
    from posebench.records import BoxTable
    from posebench.visibility import frame_fractions

    v, f = _box([0.08, 0.12, 0.05])
    gt = BoxTable.from_poses(["a", "b"], ["bottle", "bottle"], np.stack([R0, R0]),
                             np.stack([T0, T0]), np.tile([0.08, 0.12, 0.05], (2, 1)))
    mask = render([(v, f)], [(R0, T0)], K, (W, H), cull_backfaces=False).mask
    masks = {"a": mask, "b": np.roll(mask, 40, axis=1)}
    vis = frame_fractions(gt, lambda image_id, rows: ([masks[image_id]], K), lambda i: (v, f))
    assert vis.counts["renders"] == 2 and vis.counts["mask_outside_silhouette"] == 1
    assert vis.values[0] == pytest.approx(1.0, abs=1e-2) and vis.values[1] < 0.8
    assert "b: GT row 1" in vis.notes[0]
    assert vis.block()["computed"]["mask_outside_silhouette"] == 1


def test_score_breakdown_cli_on_a_synth_real275_test_layout(tmp_path):
    """``posebench synth --layout real275 --split test`` then ``posebench score --breakdown``
    (subprocess): every GT binned once by its visible fraction, the mesh placed where the exact
    masks are."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    from posebench.datasets import get_dataset
    from posebench.formats.predictions import write_predictions
    from posebench.records import BoxTable
    from posebench.scoring.breakdown import GT_CLASSES

    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))

    def cli(*args):
        r = subprocess.run([sys.executable, "-m", "posebench", *map(str, args)], env=env,
                           capture_output=True, text=True, timeout=600, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        return r.stdout

    cli("synth", tmp_path / "d", "--layout", "real275", "--split", "test", "--preset", "camera",
        "--videos", "1", "--frames", "2", "--categories", "bowl", "mug", "--quiet")
    root = tmp_path / "d"
    g = get_dataset("real275").load_gt(root).gt
    assert len(g) == 4 and set(g.category.tolist()) == {"bowl", "mug"}
    rng = np.random.default_rng(1)
    write_predictions(tmp_path / "preds", BoxTable.from_poses(
        g.image_id, g.category, g.R, g.t + rng.normal(0, 0.02, g.t.shape), g.size,
        score=np.linspace(0.9, 0.6, len(g))), meta={"method": "noisy-gt", "dataset": "real275"})
    out = cli("score", tmp_path / "preds", "--dataset", "real275", "--data-root", root,
              "--breakdown", "--jobs", "1", "--out", tmp_path / "s.json")
    assert "visible fractions: 4 GT objects rendered in 4 frames" in out
    v = json.loads((tmp_path / "s.json").read_text())["breakdown"]["by"]["visible_fraction"]
    assert v["available"] and v["computed"]["mask_outside_silhouette"] == 0
    assert v["computed"]["no_fraction"] == {}
    assert sum(sum(v["counts"][c]) for c in GT_CLASSES) == 4
    assert sum(v["unknown"][c] for c in GT_CLASSES) == 0


def test_camera25_meshes_are_placed_as_the_shape_metrics_place_them(tmp_path):
    """CAMERA25: a ShapeNet-style mesh (NOCS-normalised, stored with z flipped) off-centre
    along z, so that a mesh not flipped back would miss its mask."""
    import cv2

    from posebench.datasets import get_dataset
    from posebench.shapes import NOCS_SYNSETS

    v, f = _box([0.3, 0.8, 0.4])
    v = v + np.array([0.0, 0.0, 0.25])          # NOCS frame, off-centre along z
    v = v / np.linalg.norm(v.max(0) - v.min(0))  # stored NOCS-normalised
    mdir = tmp_path / "obj_models" / "val" / NOCS_SYNSETS["can"] / "m1"
    mdir.mkdir(parents=True)
    stored = v * np.array([1.0, 1.0, -1.0])
    (mdir / "model.obj").write_text(
        "\n".join([f"v {a} {b} {c}" for a, b, c in stored]
                  + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]) + "\n")
    scene = tmp_path / "CAMERA" / "val" / "00000"
    scene.mkdir(parents=True)
    s, R, t = 0.2, _rot(0.2, 1.1), np.array([0.0, 0.01, 0.6])
    Kc = np.array([[577.5, 0.0, 319.5], [0.0, 577.5, 239.5], [0.0, 0.0, 1.0]])
    sil = render([(v * s, f)], [(R, t)], Kc, (640, 480), cull_backfaces=False).mask
    cv2.imwrite(str(scene / "0000_mask.png"), np.where(sil, 3, 255).astype(np.uint8))
    P = np.eye(4)
    P[:3, :3], P[:3, 3] = s * R, t
    label = {"class_ids": np.array([4]), "instance_ids": [3], "model_list": ["m1"],
             "poses": P[None].astype(np.float32), "size": np.array([[0.3, 0.8, 0.4]]) / 0.95,
             "handle_visibility": np.ones(1)}
    (scene / "0000_label.pkl").write_bytes(pickle.dumps(label, protocol=4))
    (tmp_path / "CAMERA" / "val_list.txt").write_text("val/00000/0000\n")
    ds = get_dataset("camera25")
    gt = ds.load_gt(tmp_path).gt
    vis = ds.visible_fractions(tmp_path, gt)
    assert vis.counts == {"frames": 1, "renders": 1}, vis.notes
    assert vis.values[0] == pytest.approx(1.0, abs=1e-2)
