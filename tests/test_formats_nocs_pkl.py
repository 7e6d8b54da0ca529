"""NOCS-lineage per-image results pickles: both pose conventions, scalars, ids, bad input."""
from __future__ import annotations

import pickle

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from posebench.errors import PosebenchError
from posebench.formats.nocs_pkl import find_result_files, read_results, write_results
from posebench.formats.safe_pickle import PickleReadError, UnsafePickleError
from posebench.records import NOCS_CATEGORIES, BoxTable

from test_formats_safe_pickle import _dumps_numpy1, _Evil


def make_boxes(rng, n, seed):
    """Ground-truth metric boxes: rotations, translations (m), full extents (m)."""
    R = Rotation.random(n, random_state=seed).as_matrix() if n else np.zeros((0, 3, 3))
    t = rng.uniform([-0.3, -0.3, 0.4], [0.3, 0.3, 1.5], (n, 3))
    size = rng.uniform(0.05, 0.4, (n, 3))
    return R, t, size


def legacy_matrices(R, t, size, convention, dtype=np.float32):
    """Encode metric boxes as a legacy writer does.

    ``sR``: ``RT[:3,:3] = s*R`` with ``s = ||size||`` and NOCS-normalised ``scale = size / s``
    (NOCS, SPD); ``Rt``: pure ``[R|t]`` with metric ``scale = size`` (GPV-Pose, HS-Pose, Wild6D).
    """
    n = R.shape[0]
    RT = np.tile(np.eye(4), (n, 1, 1))
    if convention == "sR":
        s = np.linalg.norm(size, axis=1)
        RT[:, :3, :3] = s[:, None, None] * R
        scale = size / s[:, None]
    else:
        RT[:, :3, :3] = R
        scale = size.copy()
    RT[:, :3, 3] = t
    return RT.astype(dtype), scale.astype(dtype)


def make_result(seed=0, n_gt=3, n_pred=4, gt_conv="sR", pred_conv="sR", classes=None):
    """A results dict as NOCS / Shape-Prior write it, plus the metric boxes it encodes."""
    rng = np.random.default_rng(seed)
    gR, gt_, gs = make_boxes(rng, n_gt, seed)
    pR, pt, ps = make_boxes(rng, n_pred, seed + 1000)
    gRT, gsc = legacy_matrices(gR, gt_, gs, gt_conv)
    pRT, psc = legacy_matrices(pR, pt, ps, pred_conv)
    gcls = np.array(classes if classes is not None else rng.integers(1, 7, n_gt), dtype=np.int32)
    res = {
        "image_id": 7, "image_path": "data/real/test/scene_1/0000",
        "gt_class_ids": gcls, "gt_bboxes": np.zeros((n_gt, 4), np.int32),
        "gt_RTs": gRT, "gt_scales": gsc,
        "gt_handle_visibility": rng.integers(0, 2, n_gt),
        "pred_class_ids": rng.integers(1, 7, n_pred).astype(np.int32),
        "pred_bboxes": np.zeros((n_pred, 4), np.int32),
        "pred_scores": rng.uniform(0, 1, n_pred).astype(np.float32),
        "pred_RTs": pRT.astype(np.float64), "pred_scales": psc.astype(np.float64),
    }
    return res, (gR, gt_, gs), (pR, pt, ps)


def dump(path, obj, protocol=4):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        pickle.dump(obj, fh, protocol=protocol)
    return path


def _close(a, b, tol=2e-6):
    assert np.allclose(a, b, rtol=tol, atol=tol), np.abs(a - b).max()


@pytest.mark.parametrize("gt_conv,pred_conv", [("sR", "sR"), ("Rt", "Rt"), ("sR", "Rt")])
def test_both_conventions_give_the_metric_box_and_keep_the_legacy_floats(tmp_path, gt_conv,
                                                                          pred_conv):
    res, (gR, gt_, gs), (pR, pt, ps) = make_result(1, gt_conv=gt_conv, pred_conv=pred_conv)
    dump(tmp_path / "results_test_scene_1_0000.pkl", res)
    out = read_results(tmp_path, dataset="real275")
    assert out.frames == ["scene_1/0000"]
    g, p = out.gt, out.pred
    # metric boxes: the generator's values up to float32 storage
    _close(g.R, gR), _close(g.t, gt_), _close(g.size, gs)
    _close(p.R, pR), _close(p.t, pt), _close(p.size, ps)
    # legacy columns exactly as stored (float32 -> float64 is exact)
    assert np.array_equal(g.RT, res["gt_RTs"].astype(np.float64))
    assert np.array_equal(g.scale, res["gt_scales"].astype(np.float64))
    assert np.array_equal(p.RT, res["pred_RTs"]) and np.array_equal(p.scale, res["pred_scales"])
    assert np.array_equal(p.score, res["pred_scores"].astype(np.float64))
    assert list(g.category) == [NOCS_CATEGORIES[c - 1] for c in res["gt_class_ids"]]
    assert list(g.handle_visible) == [bool(v) for v in res["gt_handle_visibility"]]
    assert set(g.image_id) == {"scene_1/0000"} and g.source[0].endswith(":gt[0]")


def test_metric_box_rule_against_a_closed_form():
    # RT = [s*R | t] with s = 2 and scale (0.5, 0.25, 1): metric size = 2 * scale, R recovered.
    from posebench.formats.checks import metric_from_legacy
    R0 = Rotation.from_euler("zyx", [30, -20, 5], degrees=True).as_matrix()
    RT = np.eye(4)
    RT[:3, :3] = 2.0 * R0
    RT[:3, 3] = [0.1, -0.2, 0.9]
    R, t, size, probs = metric_from_legacy(RT[None], np.array([[0.5, 0.25, 1.0]]))
    assert probs == []
    np.testing.assert_allclose(R[0], R0, atol=1e-15)
    np.testing.assert_allclose(size[0], [1.0, 0.5, 2.0], rtol=1e-15)
    assert t[0].tolist() == [0.1, -0.2, 0.9]


def test_wild6d_style_scalars_and_folder_category(tmp_path):
    # As evaluate_wild6d.py writes a frame: ints and floats where arrays are expected,
    # an unreliable class_id, and the frame name with 'cup'.
    rng = np.random.default_rng(0)
    R, t, s = make_boxes(rng, 2, 5)
    gRT, gsc = legacy_matrices(R[:1], t[:1], s[:1], "Rt", np.float64)
    pRT, psc = legacy_matrices(R[1:], t[1:], s[1:], "sR", np.float64)
    res = {"gt_class_ids": 1, "gt_bboxes": np.array([1, 2, 3, 4]), "gt_RTs": gRT, "gt_scales": gsc,
           "gt_handle_visibility": 1, "pred_class_ids": 1, "pred_bboxes": np.array([[1, 2, 3, 4]]),
           "pred_scores": 1.0, "pred_RTs": pRT, "pred_scales": psc}
    res["gt_handle_visibility"] = 0  # the official script overwrites it with 1 anyway
    dump(tmp_path / "results_cup_0003_2_12.pkl", res, protocol=2)
    out = read_results(tmp_path, dataset="wild6d")
    assert out.frames == ["mug/0003/2/12"]
    assert list(out.gt.category) == ["mug"] and list(out.pred.category) == ["mug"]
    assert out.gt.handle_visible.tolist() == [True]
    assert out.pred.score.tolist() == [1.0]
    _close(out.pred.size, s[1:], 1e-12)


def test_single_matrix_per_side_and_empty_predictions(tmp_path):
    res, (gR, gt_, gs), _ = make_result(2, n_gt=1, n_pred=0)
    res["gt_RTs"] = res["gt_RTs"][0]           # (4, 4)
    res["gt_scales"] = res["gt_scales"][0]     # (3,)
    res["gt_class_ids"] = int(res["gt_class_ids"][0])
    res["pred_RTs"] = None                     # NOCS writes None / empty when nothing detected
    res["pred_scales"] = np.zeros((0, 3))
    res["pred_class_ids"] = np.zeros(0, np.int32)
    res["pred_scores"] = np.zeros(0, np.float32)
    del res["gt_handle_visibility"]            # optional: defaults to visible
    dump(tmp_path / "results_val_00012_0003.pkl", res)
    out = read_results(tmp_path, dataset="camera25")
    assert out.frames == ["00012/0003"] and len(out.gt) == 1 and len(out.pred) == 0
    assert out.gt.handle_visible.tolist() == [True]


def test_image_path_of_a_list_entry_colliding_with_a_file_name_is_a_duplicate(tmp_path):
    a, _, _ = make_result(3)  # image_path data/real/test/scene_1/0000
    dump(tmp_path / "results_all.pkl", [a])
    dump(tmp_path / "results_test_scene_1_0000.pkl", make_result(6)[0])
    with pytest.raises(PosebenchError, match="image 'scene_1/0000' appears twice"):
        read_results(tmp_path, dataset="real275")


def test_list_file_ids(tmp_path):
    a, _, _ = make_result(3)
    b, _, _ = make_result(4)
    b["image_path"] = "data/real/test/scene_5/0042"
    c, _, _ = make_result(5)
    del c["image_path"]
    dump(tmp_path / "results_all.pkl", [a, b, c])
    e, _, _ = make_result(7)
    del e["image_path"]
    dump(tmp_path / "results_other.pkl", e)
    out = read_results(tmp_path, dataset="real275")
    assert out.frames == ["scene_1/0000", "scene_5/0042", "all#2", "other"]
    assert out.counts["image_id_from_stem"] == 2
    assert any("not named like" in n for n in out.notes)


def test_identity_for_failed_alignment_is_kept_and_counted(tmp_path):
    res, _, _ = make_result(8, n_pred=3)
    res["pred_RTs"][1] = np.eye(4)
    dump(tmp_path / "results_test_scene_2_0001.pkl", res)
    out = read_results(tmp_path, dataset="real275")
    assert len(out.pred) == 3 and out.counts["pred_identity_pose"] == 1
    assert np.array_equal(out.pred.RT[1], np.eye(4)) and np.array_equal(out.pred.R[1], np.eye(3))


def test_class_ids_background_and_out_of_range(tmp_path):
    res, _, _ = make_result(9, n_gt=3, classes=[0, 2, 6])
    res["pred_class_ids"][:] = [0, 0, 1, 4]
    dump(tmp_path / "results_test_scene_1_0000.pkl", res)
    out = read_results(tmp_path, dataset="real275")
    assert list(out.gt.category) == ["bowl", "mug"] and out.counts["gt_ignored_background"] == 1
    assert list(out.pred.category) == ["bottle", "can"] and out.counts["pred_ignored_background"] == 2
    res["pred_class_ids"][2] = 7
    dump(tmp_path / "results_test_scene_1_0000.pkl", res)
    with pytest.raises(PosebenchError) as ei:
        read_results(tmp_path, dataset="real275")
    assert (ei.value.row, ei.value.field) == (3, "pred_class_ids") and "7" in str(ei.value)


def test_categories_outside_the_dataset_are_ignored_and_counted(tmp_path):
    res, _, _ = make_result(10, n_gt=2, classes=[4, 5])  # can, laptop
    dump(tmp_path / "results_test_scene_1_0000.pkl", res)
    out = read_results(tmp_path, dataset="real275", categories=("laptop",))
    assert list(out.gt.category) == ["laptop"] and out.counts["gt_ignored_category"] == 1


@pytest.mark.parametrize("mutate,row,field,needle", [
    (lambda r: r.pop("pred_scores"), None, "pred_scores", "missing key"),
    (lambda r: r.update(gt_RTs=np.zeros((3, 3, 3))), None, "gt_RTs", "(N, 4, 4)"),
    (lambda r: r.update(pred_scores=np.ones(2)), None, "pred_scores", "has 2 entries"),
    (lambda r: r.update(gt_scales=np.ones((2, 3))), None, "gt_scales", "has 2 entries"),
    (lambda r: r["pred_RTs"].__setitem__((1, 0, 0), np.nan), 2, "pred_RTs", "NaN"),
    (lambda r: r["pred_scores"].__setitem__(0, np.inf), 1, "pred_scores", "finite"),
    (lambda r: r["gt_RTs"].__setitem__((2, slice(0, 3), 0), 0), 3, "gt_RTs", "not a pose"),
    (lambda r: r["gt_RTs"].__setitem__((0, 3, 0), 1), 1, "gt_RTs", "bottom row"),
    (lambda r: r["pred_RTs"][0, :3, 0].__imul__(1.1), 1, "pred_RTs", "not a rotation"),
    (lambda r: r["pred_scales"].__setitem__((3, 1), -0.1), 4, "pred_scales", "must be positive"),
    (lambda r: r["gt_RTs"].__setitem__((1, 2, 3), 650.0), 2, "gt_RTs", "millimetres"),
    (lambda r: r.update(pred_class_ids=np.array([1.5, 1, 1, 1])), 1, "pred_class_ids", "integer"),
    (lambda r: r.update(gt_RTs="abc"), None, "gt_RTs", "expected numbers"),
])
def test_bad_results_give_one_line_errors(tmp_path, mutate, row, field, needle):
    res, _, _ = make_result(11, n_gt=3, n_pred=4)
    res["gt_RTs"] = res["gt_RTs"].astype(np.float64)
    mutate(res)
    path = dump(tmp_path / "results_test_scene_3_0007.pkl", res)
    with pytest.raises(PosebenchError) as ei:
        read_results(tmp_path, dataset="real275")
    err = ei.value
    assert err.file == str(path) and err.row == row and err.field == field, str(err)
    assert needle in str(err) and "\n" not in str(err)


def test_file_level_problems(tmp_path):
    p = tmp_path / "results_test_scene_1_0000.pkl"
    p.write_text("this is not a pickle, it is text\n")
    with pytest.raises(PickleReadError, match="not a pickle"):
        read_results(tmp_path, dataset="real275")
    data = pickle.dumps(make_result(1)[0], protocol=4)
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(PickleReadError, match="truncated"):
        read_results(tmp_path, dataset="real275")
    marker = tmp_path / "pwned"
    res = make_result(1)[0]
    res["pred_scores"] = _Evil(eval, f"open({str(marker)!r}, 'w')")
    dump(p, res)
    with pytest.raises(UnsafePickleError, match="builtins.eval"):
        read_results(tmp_path, dataset="real275")
    assert not marker.exists()
    dump(p, np.eye(4))
    with pytest.raises(PosebenchError, match="expected a dict of NOCS results"):
        read_results(tmp_path, dataset="real275")


def test_numpy1_spelled_results_file(tmp_path):
    res, (gR, _, _), _ = make_result(12)
    (tmp_path / "results_test_scene_4_0001.pkl").write_bytes(_dumps_numpy1(res, 2))
    out = read_results(tmp_path, dataset="real275")
    _close(out.gt.R, gR)


def test_folder_search_sorting_and_skips(tmp_path):
    for i in (3, 1, 2):
        dump(tmp_path / "sub" / f"results_test_scene_1_000{i}.pkl", make_result(i)[0])
    dump(tmp_path / "results_test_scene_10_0000.pkl", make_result(5)[0])
    dump(tmp_path / "mAP_Acc.pkl", {"iou_aps": np.zeros(3)})
    (tmp_path / "eval_logs.txt").write_text("log")
    (tmp_path / "vis").mkdir()
    (tmp_path / "vis" / "x.png").write_bytes(b"\x89PNG")
    files, skipped = find_result_files(tmp_path)
    rel = [f.relative_to(tmp_path).as_posix() for f in files]
    assert rel == ["results_test_scene_10_0000.pkl", "sub/results_test_scene_1_0001.pkl",
                   "sub/results_test_scene_1_0002.pkl", "sub/results_test_scene_1_0003.pkl"]
    assert skipped == ["eval_logs.txt", "mAP_Acc.pkl", "vis/x.png"]
    out = read_results(tmp_path, dataset="real275")
    assert out.frames == ["scene_10/0000", "scene_1/0001", "scene_1/0002", "scene_1/0003"]
    assert out.counts["files_read"] == 4 and out.counts["files_skipped"] == 3
    # duplicate image in two places
    dump(tmp_path / "copy" / "results_test_scene_1_0001.pkl", make_result(1)[0])
    with pytest.raises(PosebenchError, match="appears twice"):
        read_results(tmp_path, dataset="real275")


def test_collect_mode_lists_problems_of_every_file(tmp_path):
    good, _, _ = make_result(13)
    bad1, _, _ = make_result(14)
    bad1["pred_RTs"][0, 0, 0] = np.nan
    bad2, _, _ = make_result(15)
    bad2["gt_scales"][1, 0] = 0.0
    dump(tmp_path / "results_test_scene_1_0000.pkl", good)
    dump(tmp_path / "results_test_scene_1_0001.pkl", bad1)
    dump(tmp_path / "results_test_scene_1_0002.pkl", bad2)
    (tmp_path / "results_test_scene_1_0003.pkl").write_bytes(b"\x80\x04garbage")
    probs = []
    out = read_results(tmp_path, dataset="real275", problems=probs)
    assert [(e.file.rsplit("_", 1)[1], e.row, e.field) for e in probs] == [
        ("0001.pkl", 1, "pred_RTs"), ("0002.pkl", 2, "gt_scales"), ("0003.pkl", None, None)]
    assert out.counts["pred_rows_invalid"] == 1 and out.counts["gt_objects_invalid"] == 1
    assert len(out.frames) == 3


def test_writer_roundtrip(tmp_path):
    res, _, _ = make_result(16, gt_conv="sR", pred_conv="Rt")
    dump(tmp_path / "in" / "results_test_scene_2_0005.pkl", res)
    first = read_results(tmp_path / "in", dataset="real275")
    frames = first.frames + ["scene_2/0006"]  # a frame with no boxes at all
    paths = write_results(tmp_path / "out", "real275", frames, first.gt, first.pred)
    assert [p.name for p in paths] == ["results_test_scene_2_0005.pkl",
                                       "results_test_scene_2_0006.pkl"]
    again = read_results(tmp_path / "out", dataset="real275")
    assert again.frames == frames
    for k in ("RT", "scale", "score", "R", "t", "size", "handle_visible"):
        assert np.array_equal(getattr(again.gt, k), getattr(first.gt, k)), k
        assert np.array_equal(getattr(again.pred, k), getattr(first.pred, k)), k
    assert list(again.gt.category) == list(first.gt.category)


def test_writer_then_reader_for_wild6d_names(tmp_path):
    gt = BoxTable.from_poses(["bottle/0001/1/12"], ["bottle"], np.eye(3)[None], [[0, 0, 0.5]],
                             [[0.1, 0.2, 0.1]])
    paths = write_results(tmp_path, "wild6d", ["bottle/0001/1/12"], gt, gt)
    assert paths[0].name == "results_bottle_0001_1_12.pkl"
    out = read_results(tmp_path, dataset="wild6d")
    assert out.frames == ["bottle/0001/1/12"] and len(out.pred) == 1


# --- properties of the metric-box rule and of the box checks ---------------------------------

from hypothesis import given, settings, strategies as st  # noqa: E402

from metrics._checks import ROTATION_TOL, check_rotation  # noqa: E402
from posebench.formats.checks import box_problems, metric_from_legacy  # noqa: E402


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.floats(0.01, 10.0), st.integers(1, 6))
def test_property_both_conventions_decode_to_the_same_metric_box(seed, s, n):
    rng = np.random.default_rng(seed)
    R0, t0, size0 = make_boxes(rng, n, seed % 1000)
    # the sR encoding with an arbitrary positive s (not only the diagonal)
    RT = np.tile(np.eye(4), (n, 1, 1))
    RT[:, :3, :3] = s * R0
    RT[:, :3, 3] = t0
    R1, t1, size1, p1 = metric_from_legacy(RT, size0 / s)
    RT2, sc2 = legacy_matrices(R0, t0, size0, "Rt", np.float64)
    R2, t2, size2, p2 = metric_from_legacy(RT2, sc2)
    assert p1 == [] and p2 == []
    np.testing.assert_allclose(R1, R0, atol=1e-12)
    np.testing.assert_allclose(size1, size0, rtol=1e-12)
    assert np.array_equal(t1, t0)
    # the pure-rotation convention keeps the stored floats bit for bit
    assert np.array_equal(R2, R0) and np.array_equal(size2, size0)
    # the decoded box maps the box corners like the legacy matrix does
    corners = np.array([[x, y, z] for x in (-.5, .5) for y in (-.5, .5) for z in (-.5, .5)])
    legacy = np.einsum("nij,nkj->nki", RT[:, :3, :3], corners[None] * (size0 / s)[:, None]) + t0[:, None]
    metric = np.einsum("nij,nkj->nki", R1, corners[None] * size1[:, None]) + t1[:, None]
    np.testing.assert_allclose(metric, legacy, atol=1e-12)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.floats(0.0, 4 * ROTATION_TOL))
def test_property_rotation_flag_agrees_with_metrics_check_rotation(seed, eps):
    rng = np.random.default_rng(seed)
    R = Rotation.random(random_state=seed % 100000).as_matrix() + eps * rng.normal(size=(3, 3))
    try:
        check_rotation(R)
        oracle_ok = True
    except ValueError:
        oracle_ok = False
    flagged = [p for p in box_problems(R[None], [[0, 0, 1]], [[0.1, 0.1, 0.1]]) if p[1] == "R"]
    assert (not flagged) == oracle_ok


def test_links_are_checked_at_any_depth_and_plain_files_need_no_resolving(tmp_path, monkeypatch):
    """Only symbolic links are resolved (a folder reached through a link is never entered, so
    every other entry lies inside): a link out of the submission in a subfolder is refused, a
    link inside is read, and plain files never call ``realpath``."""
    import os

    from posebench import fileio
    from posebench.formats.nocs_pkl import find_result_files

    sub = tmp_path / "pk" / "scene_1"
    sub.mkdir(parents=True)
    (sub / "results_test_scene_1_0000.pkl").write_bytes(b"x")
    os.symlink("results_test_scene_1_0000.pkl", sub / "results_test_scene_1_0001.pkl")
    calls = []
    real = fileio.check_inside
    monkeypatch.setattr(fileio, "check_inside", lambda p, r: calls.append(str(p)) or real(p, r))
    files, _ = find_result_files(tmp_path / "pk")
    assert [f.name for f in files] == ["results_test_scene_1_0000.pkl", "results_test_scene_1_0001.pkl"]
    assert calls == [str(sub / "results_test_scene_1_0001.pkl")]
    (tmp_path / "elsewhere.pkl").write_bytes(b"x")
    os.symlink(tmp_path / "elsewhere.pkl", sub / "results_test_scene_1_0002.pkl")
    with pytest.raises(PosebenchError, match="outside the submission folder"):
        find_result_files(tmp_path / "pk")
