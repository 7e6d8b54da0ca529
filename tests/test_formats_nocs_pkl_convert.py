"""posebench convert: NOCS-style results pickles <-> standard CSV (posebench.formats.nocs_pkl_convert).

Fixtures are written here in the exact on-disk formats (a Wild6D test_set/ with annotation
pickles, a Shape-Prior data/ folder with label pickles, results pickles as NOCS / Shape-Prior /
the Wild6D script write them), with literal helpers that follow the legacy writers line by line.
"""
from __future__ import annotations

import pickle

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from posebench.formats.nocs_pkl_convert import csv_to_pickles, pickles_to_csv
from posebench.cli import main
from posebench.datasets import load_eval_set
from posebench.errors import PosebenchError
from posebench.formats.predictions import read_predictions, write_predictions
from posebench.formats.safe_pickle import safe_load
from posebench.records import NOCS_CATEGORIES, BoxTable
from posebench.scoring import score

from test_formats_nocs_pkl_write import (  # what the old scripts read
    NOCS_SPEC,
    load_like_numpy1,
    pickle_globals,
)

WILD = ("bottle", "bowl", "camera", "laptop", "mug")


# ----------------------------------------------------------------------------------------------
# fixtures in the legacy formats


def _boxes(rng, n, seed):
    R = Rotation.random(n, random_state=seed).as_matrix() if n else np.zeros((0, 3, 3))
    t = rng.uniform([-0.2, -0.2, 0.5], [0.2, 0.2, 1.2], (n, 3))
    size = rng.uniform(0.06, 0.3, (n, 3))
    return R, t, size


def _perturb(rng, R, t, size, deg=4.0, cm=1.5, rel=0.08):
    dR = Rotation.from_rotvec(rng.normal(scale=np.deg2rad(deg), size=(len(R), 3))).as_matrix()
    return (dR @ R, t + rng.normal(scale=cm / 100, size=t.shape),
            size * (1 + rng.uniform(-rel, rel, size.shape)))


def _encode(R, t, size, conv):
    """Literal legacy encoding: sRT = (s R | t) with s = ||size||, scales = size / s."""
    n = len(R)
    RT = np.zeros((n, 4, 4))
    scales = np.zeros((n, 3))
    for i in range(n):
        RT[i] = np.eye(4)
        if conv == "sRT":
            s = np.linalg.norm(size[i])
            RT[i, :3, :3] = s * R[i]
            scales[i] = size[i] / s
        else:
            RT[i, :3, :3] = R[i]
            scales[i] = size[i]
        RT[i, :3, 3] = t[i]
    return RT, scales


def write_wild6d_layout(root, videos):
    """A Wild6D test_set/ (lists + per-video annotation pickles): ``videos`` maps
    ``(cat, obj, seq)`` to a list of GT boxes ``(R, t, size)`` (one per frame)."""
    lists = {}
    for (cat, obj, seq), frames in videos.items():
        anns = []
        for f, (R, t, size) in enumerate(frames):
            anns.append({"name": f"{cat}/{obj}/{seq}/{f}", "class_id": 1, "rotation": R,
                         "translation": t, "size": size})
        p = root / "pkl_annotations" / cat / f"{cat}-{obj}-{seq}.pkl"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(pickle.dumps({"annotations": anns}, protocol=2))
        lists.setdefault(cat, []).extend(
            f"data/UCSD_POSE_RGBD/test_set/{cat}/{obj}/{seq}/rgbd/{f}.jpg" for f in range(len(frames)))
        vdir = root / cat / obj / seq
        vdir.mkdir(parents=True, exist_ok=True)
        K = np.array([[600.0, 0, 240], [0, 600.0, 320], [0, 0, 1]])
        (vdir / "metadata").write_text(
            '{"K": [%s], "w": 480, "h": 640, "fps": 30}' % ", ".join(repr(float(x)) for x in K.T.ravel()))
    for cat, lines in lists.items():
        (root / f"test_list_{cat}.txt").write_text("\n".join(lines) + "\n")
    return root


def wild6d_fixture(root, seed=0, frames=3):
    rng = np.random.default_rng(seed)
    videos = {}
    for ci, cat in enumerate(WILD):
        for seq in ("1", "2"):
            R, t, size = _boxes(rng, frames, seed * 100 + ci * 10 + int(seq))
            videos[(cat, "0001", seq)] = list(zip(R, t, size))
    write_wild6d_layout(root, videos)
    return videos


def official_wild6d_result(cat, gt, pred, score):
    """The dict the official Wild6D script's detect() writes (pred in sRT, NOCS-normalised)."""
    R, t, size = gt
    pR, pt, ps = pred
    gt_RTs = np.eye(4)
    gt_RTs[:3, :3] = R
    gt_RTs[:3, 3] = t
    s = np.linalg.norm(ps)
    f_sRT = np.zeros((1, 4, 4), dtype=float)
    f_sRT[0] = np.eye(4)
    f_sRT[0, :3, :3] = s * pR
    f_sRT[0, :3, 3] = pt
    f_size = np.zeros((1, 3), dtype=float)
    f_size[0] = ps / s
    cid = 99  # unreliable in the real data: the category comes from the file name
    return {"gt_class_ids": cid, "gt_bboxes": np.array([10, 20, 30, 40]),
            "gt_RTs": gt_RTs[np.newaxis, ...], "gt_scales": size[np.newaxis, ...],
            "gt_handle_visibility": 1, "pred_class_ids": cid,
            "pred_bboxes": np.array([[10, 20, 30, 40]]), "pred_scores": score,
            "pred_RTs": f_sRT, "pred_scales": f_size}


def wild6d_results_folder(folder, videos, seed=1, skip_every=None):
    """Official-script results pickles for ``videos`` (perturbed GT, distinct scores)."""
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    k = 0
    for (cat, obj, seq), frames in videos.items():
        for f, (R, t, size) in enumerate(frames):
            k += 1
            if skip_every and k % skip_every == 0:
                continue  # e.g. no mask file: the script writes no results file
            pR, pt, ps = _perturb(rng, R[None], t[None], size[None])
            d = official_wild6d_result(cat, (R, t, size), (pR[0], pt[0], ps[0]),
                                       float(rng.uniform(0.1, 1.0)))
            name = f"{cat}/{obj}/{seq}/{f}".replace("/", "_")
            (folder / f"results_{name}.pkl").write_bytes(pickle.dumps(d, protocol=2))
    return folder


def shape_prior_fixture(root, seed=0, scenes=(1, 2), frames=3):
    """A Shape-Prior data/ folder (Real/test_list.txt, *_label.pkl) and the NOCS/SPD-style
    results pickles of a method on it (GT copied from the labels as SPD's evaluate.py does;
    predictions in mixed conventions, float32 scores, one background detection)."""
    rng = np.random.default_rng(seed)
    lines = []
    res_dir = root / "results"
    res_dir.mkdir(parents=True)
    for sc in scenes:
        for fr in range(frames):
            n = int(rng.integers(1, 4))
            cls = rng.integers(1, 7, n)
            R, t, size = _boxes(rng, n, seed + 37 * sc + fr)
            poses, nsize = _encode(R, t, size, "sRT")
            label = {"class_ids": [int(c) for c in cls], "bboxes": np.zeros((n, 4), np.int32),
                     "poses": poses.astype(np.float32), "size": nsize,
                     "handle_visibility": rng.integers(0, 2, n), "scales": np.ones(n),
                     "rotations": R.astype(np.float32), "translations": t.astype(np.float32),
                     "instance_ids": list(range(1, n + 1)), "model_list": ["m"] * n}
            p = root / "Real" / "test" / f"scene_{sc}" / f"{fr:04d}_label.pkl"
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(pickle.dumps(label, protocol=2))
            lines.append(f"test/scene_{sc}/{fr:04d}")
            # predictions: perturbed GT, then a false positive and a background detection
            pR, pt, ps = _perturb(rng, R, t, size)
            fR, ft, fs = _boxes(rng, 2, seed + 999 + fr)
            pR, pt, ps = np.concatenate([pR, fR]), np.concatenate([pt, ft]), np.concatenate([ps, fs])
            pcls = np.concatenate([cls, rng.integers(1, 7, 1), [0]]).astype(np.int32)
            m = len(pcls)
            half = m // 2
            RT1, sc1 = _encode(pR[:half], pt[:half], ps[:half], "sRT")
            RT2, sc2 = _encode(pR[half:], pt[half:], ps[half:], "RT")
            res = {"gt_class_ids": label["class_ids"], "gt_bboxes": label["bboxes"],
                   "gt_RTs": label["poses"], "gt_scales": label["size"],
                   "gt_handle_visibility": label["handle_visibility"],
                   "pred_class_ids": pcls, "pred_bboxes": np.ones((m, 4), np.int32),
                   "pred_scores": rng.uniform(0.05, 1.0, m).astype(np.float32),
                   "pred_RTs": np.concatenate([RT1, RT2]), "pred_scales": np.concatenate([sc1, sc2])}
            (res_dir / f"results_test_scene_{sc}_{fr:04d}.pkl").write_bytes(
                pickle.dumps(res, protocol=4))
    (root / "Real" / "test_list.txt").write_text("\n".join(lines) + "\n")
    return root / "Real", res_dir


def _metrics(es, protocol):
    rep = score(es, protocol, per_video=False)
    return rep["metrics"], rep.get("accuracy")


def _same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        for m in a[k]:
            assert abs(a[k][m] - b[k][m]) <= 1e-9, (k, m, a[k][m], b[k][m])


# ----------------------------------------------------------------------------------------------
# pickles -> CSV


@pytest.mark.parametrize("protocol", ["nocs", "nocs-fixed", "exact"])
def test_round_trip_wild6d_pickles_csv_score(tmp_path, protocol):
    root = tmp_path / "test_set"
    videos = wild6d_fixture(root)
    res = wild6d_results_folder(tmp_path / "res", videos)
    direct = load_eval_set("wild6d", res, fmt="nocs-pkl")
    rep = pickles_to_csv(res, tmp_path / "preds", "wild6d")
    assert rep.counts["files_read"] == rep.counts["frames"] == len(direct.frames) == 30
    assert rep.counts["predictions_written"] == len(direct.pred)
    assert rep.counts["gt_objects_ignored"] == len(direct.gt)
    via_csv = load_eval_set("wild6d", tmp_path / "preds", data_root=root)
    assert via_csv.frames == direct.frames
    _same(_metrics(direct, protocol)[0], _metrics(via_csv, protocol)[0])


def test_frames_without_results_file_are_misses_once_converted(tmp_path):
    # the official script writes no file for a frame without mask: scored from the pickles the
    # frame does not exist, scored as CSV against the dataset it is a miss (documented)
    root = tmp_path / "test_set"
    videos = wild6d_fixture(root)
    res = wild6d_results_folder(tmp_path / "res", videos, skip_every=5)
    direct = load_eval_set("wild6d", res, fmt="nocs-pkl")
    pickles_to_csv(res, tmp_path / "preds", "wild6d")
    via_csv = load_eval_set("wild6d", tmp_path / "preds", data_root=root)
    assert len(direct.frames) == 24 and len(via_csv.frames) == 30
    assert len(via_csv.pred) == len(direct.pred) == 24
    assert len(via_csv.gt) == 30


@pytest.mark.parametrize("protocol", ["nocs", "exact"])
def test_round_trip_real275_pickles_csv_score(tmp_path, protocol):
    data, res = shape_prior_fixture(tmp_path)
    direct = load_eval_set("real275", res, fmt="nocs-pkl")
    rep = pickles_to_csv(res, tmp_path / "preds" / "method.csv", "real275")
    assert rep.counts["pred_ignored_background"] == 6  # one per image
    via_csv = load_eval_set("real275", tmp_path / "preds", data_root=data)
    assert via_csv.frames == direct.frames
    _same(_metrics(direct, protocol)[0], _metrics(via_csv, protocol)[0])


def test_pickles_to_csv_values_names_scores(tmp_path):
    data, res = shape_prior_fixture(tmp_path, scenes=(3,), frames=2)
    pickles_to_csv(res, tmp_path / "out", "real275", method="my-method")
    pf = read_predictions(tmp_path / "out")
    assert pf.meta["method"] == "my-method" and pf.meta["dataset"] == "real275"
    rows = []
    for f in sorted(res.glob("results_*.pkl")):
        d = pickle.loads(f.read_bytes())  # our own fixture
        for i, c in enumerate(d["pred_class_ids"]):
            if c == 0:
                continue
            M = d["pred_RTs"][i, :3, :3]
            s = np.linalg.det(M) ** (1 / 3)  # slow literal reference
            rows.append((NOCS_CATEGORIES[c - 1], float(d["pred_scores"][i]), M / s,
                         d["pred_RTs"][i, :3, 3], d["pred_scales"][i] * s))
    got = pf.boxes
    assert len(got) == len(rows)
    for j, (cat, sc, R, t, size) in enumerate(rows):
        assert got.category[j] == cat
        assert got.score[j] == sc  # float32 -> float64 exactly
        np.testing.assert_allclose(got.R[j], R, atol=1e-12)
        np.testing.assert_allclose(got.t[j], t, atol=1e-15)
        np.testing.assert_allclose(got.size[j], size, rtol=1e-12)
    assert set(got.image_id) == {"scene_3/0000", "scene_3/0001"}


def test_identity_predictions_kept_or_dropped(tmp_path):
    root = tmp_path / "test_set"
    videos = wild6d_fixture(root, frames=2)
    res = wild6d_results_folder(tmp_path / "res", videos)
    f = sorted(res.glob("*.pkl"))[0]
    d = pickle.loads(f.read_bytes())
    d["pred_RTs"] = np.eye(4)[None]
    d["pred_scales"] = np.ones((1, 3))
    f.write_bytes(pickle.dumps(d, protocol=2))
    kept = pickles_to_csv(res, tmp_path / "a", "wild6d")
    dropped = pickles_to_csv(res, tmp_path / "b", "wild6d", drop_identity=True)
    assert kept.counts["pred_identity_pose"] == 1
    assert kept.counts["predictions_written"] == dropped.counts["predictions_written"] + 1
    assert any("identity" in n for n in kept.notes)
    with pytest.raises(PosebenchError, match="exists"):
        pickles_to_csv(res, tmp_path / "a", "wild6d")


# ----------------------------------------------------------------------------------------------
# CSV + GT -> pickles


def _csv_preds(es, rng, drop=(), extra=0):
    """Perturbed GT as predictions (distinct float32-exact scores), minus frames ``drop``, plus
    ``extra`` false positives on the first frame kept."""
    g = es.gt
    keep = np.array([f not in drop for f in g.image_id])
    R, t, s = _perturb(rng, g.R[keep], g.t[keep], g.size[keep])
    n = int(keep.sum())
    scores = np.float32(rng.permutation(np.arange(1, n + extra + 1)) / (n + extra + 1))
    ids, cats = list(g.image_id[keep]), list(g.category[keep])
    if extra:
        fR, ft, fs = _boxes(rng, extra, 77)
        R, t, s = np.concatenate([R, fR]), np.concatenate([t, ft]), np.concatenate([s, fs])
        ids += [ids[0]] * extra
        cats += [cats[0]] * extra
    return BoxTable.from_poses(ids, cats, R, t, s, score=scores.astype(np.float64))


def _wild6d_csv_submission(tmp_path, seed):
    """A Wild6D fixture in ``tmp_path/test_set``, its eval set and perturbed-GT predictions
    written to ``tmp_path/preds``: ``(root, evalset, predictions)``."""
    root = tmp_path / "test_set"
    wild6d_fixture(root)
    (tmp_path / "empty").mkdir()
    es = load_eval_set("wild6d", tmp_path / "empty", data_root=root)
    preds = _csv_preds(es, np.random.default_rng(seed))
    write_predictions(tmp_path / "preds", preds)
    return root, es, preds


@pytest.mark.parametrize("flavour,convention", [("nocs", "srt"), ("nocs", "rt"),
                                                ("wild6d", "srt"), ("wild6d", "rt")])
def test_csv_to_pickles_scores_like_the_csv(tmp_path, flavour, convention):
    root, es, preds = _wild6d_csv_submission(tmp_path, seed=3)
    rep = csv_to_pickles(tmp_path / "preds", tmp_path / "pk", "wild6d", root, flavour=flavour,
                         convention=convention)
    assert len(rep.files) == len(es.frames)
    assert rep.counts["predictions_written"] == len(preds)
    csv_es = load_eval_set("wild6d", tmp_path / "preds", data_root=root)
    pk_es = load_eval_set("wild6d", tmp_path / "pk", fmt="nocs-pkl")
    assert pk_es.frames == csv_es.frames
    for protocol in ("nocs", "nocs-fixed", "exact"):
        _same(_metrics(csv_es, protocol)[0], _metrics(pk_es, protocol)[0])


def test_csv_columns_the_pickles_cannot_hold_are_counted_not_dropped_silently(tmp_path):
    """A CSV's ``time`` and ``shape`` cells have no place in the legacy pickles: the report counts
    the non-empty ones and says so (nothing is lost without a word)."""
    root, es, preds = _wild6d_csv_submission(tmp_path, seed=4)
    rep = csv_to_pickles(tmp_path / "preds", tmp_path / "pk0", "wild6d", root)
    assert not any(k.endswith("_cells_not_carried") for k in rep.counts)
    assert not any("not carried" in n for n in rep.notes)

    csv_path = tmp_path / "preds" / "predictions.csv"
    lines = csv_path.read_text().splitlines()
    np.save(tmp_path / "preds" / "m.npy", np.random.default_rng(0).normal(size=(20, 3)))
    out = [lines[0] + ",time,shape"]
    for i, ln in enumerate(lines[1:]):
        out.append(ln + ("," + ("0.05" if i % 2 else "") + "," + ("m.npy" if i % 3 == 0 else "")))
    csv_path.write_text("\n".join(out) + "\n")
    rep = csv_to_pickles(tmp_path / "preds", tmp_path / "pk", "wild6d", root)
    n = len(lines) - 1
    assert rep.counts["time_cells_not_carried"] == n // 2
    assert rep.counts["shape_cells_not_carried"] == (n + 2) // 3
    assert any(f"{(n + 2) // 3} non-empty 'shape' cell(s) not carried" in x for x in rep.notes)
    assert any(f"{n // 2} non-empty 'time' cell(s) not carried" in x for x in rep.notes)


def test_wild6d_flavour_keeps_the_best_prediction_and_fills_placeholders(tmp_path):
    root = tmp_path / "test_set"
    wild6d_fixture(root)
    (tmp_path / "empty").mkdir()
    es = load_eval_set("wild6d", tmp_path / "empty", data_root=root)
    drop = set(es.frames[:3])
    preds = _csv_preds(es, np.random.default_rng(5), drop=drop, extra=2)
    write_predictions(tmp_path / "preds", preds)
    rep = csv_to_pickles(tmp_path / "preds", tmp_path / "pk", "wild6d", root)
    assert rep.counts["pred_placeholders"] == 3
    assert rep.counts["pred_dropped_extra"] == 2
    assert len(rep.files) == len(es.frames)
    # the placeholders are the lowest-ranked false positives: AP unchanged, Acc lower
    ref_preds = _csv_preds(es, np.random.default_rng(5), drop=drop, extra=2)
    ids = ref_preds.image_id
    best = []
    for f in dict.fromkeys(ids):
        idx = np.flatnonzero(ids == f)
        best.append(idx[np.argmax(ref_preds.score[idx])])
    write_predictions(tmp_path / "best", ref_preds.take(np.array(sorted(best))))
    csv_es = load_eval_set("wild6d", tmp_path / "best", data_root=root)
    pk_es = load_eval_set("wild6d", tmp_path / "pk", fmt="nocs-pkl")
    assert pk_es.counts["pred_identity_pose"] == 3
    for protocol in ("nocs-fixed", "exact"):
        m_csv, acc_csv = _metrics(csv_es, protocol)
        m_pk, acc_pk = _metrics(pk_es, protocol)
        _same(m_csv, m_pk)
    placeholder = [pickle.loads((tmp_path / "pk" / f"results_{f.replace('/', '_')}.pkl")
                                .read_bytes()) for f in sorted(drop)]
    for d in placeholder:
        np.testing.assert_array_equal(d["pred_RTs"], np.eye(4)[None])
        assert d["pred_scores"] < preds.score.min()


def test_wild6d_flavour_refuses_frames_with_several_objects(tmp_path):
    root = tmp_path / "test_set"
    wild6d_fixture(root, frames=1)
    p = root / "pkl_annotations" / "bottle" / "bottle-0001-1.pkl"
    d = pickle.loads(p.read_bytes())
    d["annotations"][0] = [d["annotations"][0], d["annotations"][0]]
    p.write_bytes(pickle.dumps(d, protocol=2))
    (tmp_path / "preds").mkdir()
    write_predictions(tmp_path / "preds", BoxTable.empty())
    with pytest.raises(PosebenchError, match="exactly one GT"):
        csv_to_pickles(tmp_path / "preds", tmp_path / "pk", "wild6d", root)
    rep = csv_to_pickles(tmp_path / "preds", tmp_path / "pk", "wild6d", root, flavour="nocs")
    d = safe_load(tmp_path / "pk" / "results_bottle_0001_1_0.pkl")
    assert d["gt_class_ids"].shape == (2,) and rep.counts["predictions_written"] == 0


def test_real275_pickles_from_csv_use_the_label_gt_exactly(tmp_path):
    data, res = shape_prior_fixture(tmp_path)
    pickles_to_csv(res, tmp_path / "preds", "real275")
    rep = csv_to_pickles(tmp_path / "preds", tmp_path / "pk", "real275", data)
    assert rep.counts["flavour"] == "nocs"
    for f in sorted(res.glob("results_*.pkl")):
        orig = pickle.loads(f.read_bytes())
        new = safe_load(tmp_path / "pk" / f.name)  # same legacy file name
        np.testing.assert_array_equal(new["gt_RTs"], orig["gt_RTs"].astype(np.float64))
        np.testing.assert_array_equal(new["gt_scales"], orig["gt_scales"])
        np.testing.assert_array_equal(new["gt_class_ids"], orig["gt_class_ids"])
        np.testing.assert_array_equal(new["gt_handle_visibility"], orig["gt_handle_visibility"])
        keep = orig["pred_class_ids"] != 0
        np.testing.assert_array_equal(new["pred_scores"], orig["pred_scores"][keep])
        np.testing.assert_array_equal(new["pred_class_ids"], orig["pred_class_ids"][keep])
    for protocol in ("nocs", "exact"):
        _same(_metrics(load_eval_set("real275", res, fmt="nocs-pkl"), protocol)[0],
              _metrics(load_eval_set("real275", tmp_path / "pk", fmt="nocs-pkl"), protocol)[0])


# ----------------------------------------------------------------------------------------------
# what the old scripts read: keys, dtypes, shapes, numpy 1.x-loadable globals


def test_nocs_flavour_keys_dtypes_and_legacy_loading(tmp_path):
    root = tmp_path / "test_set"
    wild6d_fixture(root, frames=2)
    (tmp_path / "e").mkdir()
    es = load_eval_set("wild6d", tmp_path / "e", data_root=root)
    write_predictions(tmp_path / "preds", _csv_preds(es, np.random.default_rng(0), extra=1))
    csv_to_pickles(tmp_path / "preds", tmp_path / "pk", "wild6d", root, flavour="nocs")
    for f in sorted((tmp_path / "pk").glob("*.pkl")):
        raw = f.read_bytes()
        assert raw[:2] == b"\x80\x02"
        g = pickle_globals(raw)
        assert not any("_core" in x for x in g), g
        assert "numpy.core.multiarray._reconstruct" in g
        d = safe_load(f)
        assert set(load_like_numpy1(raw)) == set(d) == set(NOCS_SPEC)
        n, m = d["gt_class_ids"].shape[0], d["pred_class_ids"].shape[0]
        for k, (kind, size, shape) in NOCS_SPEC.items():
            a = d[k]
            assert a.dtype.kind == kind and a.dtype.itemsize == size, (k, a.dtype)
            assert a.shape == ((n if k.startswith("gt") else m),) + shape, (k, a.shape)
        # what SPD's evaluate() asserts, and what trim_zeros must not remove
        assert len(d["gt_handle_visibility"]) == len(d["gt_class_ids"])
        assert not np.any(np.all(d["pred_bboxes"] == 0, axis=1))
        assert not np.any(np.all(d["gt_bboxes"] == 0, axis=1))


def test_wild6d_flavour_matches_the_official_writer(tmp_path):
    root = tmp_path / "test_set"
    wild6d_fixture(root, frames=2)
    (tmp_path / "e").mkdir()
    es = load_eval_set("wild6d", tmp_path / "e", data_root=root)
    write_predictions(tmp_path / "preds", _csv_preds(es, np.random.default_rng(0)))
    csv_to_pickles(tmp_path / "preds", tmp_path / "pk", "wild6d", root)
    d = safe_load(tmp_path / "pk" / "results_mug_0001_2_1.pkl")
    ref = official_wild6d_result("mug", (np.eye(3), np.zeros(3), np.ones(3)),
                                 (np.eye(3), np.zeros(3), np.ones(3)), 1.0)
    assert set(d) == set(ref)
    for k, v in ref.items():
        assert type(d[k]) is type(v) or (isinstance(v, np.ndarray) and isinstance(d[k], np.ndarray)), k
        if isinstance(v, np.ndarray):
            assert d[k].shape == v.shape and d[k].dtype.kind == v.dtype.kind, k
    assert d["gt_class_ids"] == NOCS_CATEGORIES.index("mug") + 1
    # the official evaluate() preprocessing, literally, yields consistent arrays
    class_idx = NOCS_CATEGORIES.index("mug") + 1
    d["gt_class_ids"] = np.array([class_idx], dtype=np.int32)
    d["gt_bboxes"] = d["gt_bboxes"][np.newaxis, ...]
    d["gt_handle_visibility"] = np.ones_like(d["gt_class_ids"])
    d["pred_class_ids"] = np.array([class_idx], dtype=np.int32)
    d["pred_scores"] = np.array([d["pred_scores"]])
    for k in ("gt_bboxes", "gt_RTs", "gt_scales", "gt_handle_visibility"):
        assert len(d[k]) == len(d["gt_class_ids"]) == 1, k
    for k in ("pred_bboxes", "pred_RTs", "pred_scales", "pred_scores"):
        assert len(d[k]) == len(d["pred_class_ids"]) == 1, k


# ----------------------------------------------------------------------------------------------
# CLI


def test_cli_convert_both_directions_and_errors(tmp_path, capsys):
    root = tmp_path / "test_set"
    videos = wild6d_fixture(root, frames=2)
    res = wild6d_results_folder(tmp_path / "res", videos)
    assert main(["convert", str(res), "--dataset", "wild6d", "--out", str(tmp_path / "p")]) == 0
    out = capsys.readouterr().out
    assert "converted 20 predictions" in out and "GT objects in the pickles ignored" in out
    assert main(["convert", str(tmp_path / "p"), "--dataset", "wild6d", "--out",
                 str(tmp_path / "k"), "--data-root", str(root), "--flavour", "nocs"]) == 0
    assert len(list((tmp_path / "k").glob("results_*.pkl"))) == 20
    assert main(["convert", str(tmp_path / "p"), "--dataset", "wild6d", "--out",
                 str(tmp_path / "k2")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--data-root is required" in err[0]
    assert main(["convert", str(tmp_path / "p"), "--dataset", "wild6d", "--to", "csv",
                 "--out", str(tmp_path / "x")]) == 2
    assert "already csv" in capsys.readouterr().err
    assert main(["convert", str(tmp_path / "p"), "--dataset", "wild6d", "--out",
                 str(tmp_path / "k"), "--data-root", str(root)]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["convert", str(res), "--dataset", "nope", "--out", str(tmp_path / "y")]) == 2
