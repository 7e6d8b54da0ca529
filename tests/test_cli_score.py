"""``posebench score`` end to end: files on disk -> loader -> protocol -> table and JSON."""
from __future__ import annotations

import json
import pickle
import subprocess
import sys

import numpy as np
import pytest

from posebench.cli import main
from posebench.records import BoxTable

from test_scoring_reference import (SYNSET, legacy_compute_map, make_results, random_rotation,
                                    small_rotation)

HEAD = ("iou25", "iou50", "iou75", "5deg2cm", "5deg5cm", "10deg2cm", "10deg5cm", "10deg10cm")
WILD = ("bottle", "bowl", "camera", "laptop", "mug")


def _run(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


# ---------------------------------------------------------------------------------------------
# NOCS-style results pickles (real275): the whole chain against the literal reference
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def real275_pkls(tmp_path_factory):
    d = tmp_path_factory.mktemp("real275")
    res = make_results(808, n_images=10, max_objects=4)
    for i, r in enumerate(res):
        with open(d / f"results_test_scene_{1 + i // 5}_{i % 5:04d}.pkl", "wb") as fh:
            pickle.dump(r, fh, protocol=2)
    return d, res


@pytest.mark.parametrize("protocol,axis", [("nocs", 0), ("nocs-fixed", 1)])
def test_nocs_pkl_end_to_end_matches_reference(real275_pkls, tmp_path, capsys, protocol, axis):
    d, res = real275_pkls
    out = tmp_path / "s.json"
    code, stdout, err = _run([ "score", str(d), "--dataset", "real275", "--format", "nocs-pkl",
                               "--protocol", protocol, "--out", str(out)], capsys)
    assert code == 0, err
    rep = json.loads(out.read_text())
    assert rep["protocol"] == protocol and rep["dataset"] == "real275"
    ref = legacy_compute_map(res, axis=axis)
    cats = list(SYNSET[1:])
    for k, c in enumerate(cats + ["mean"]):
        for key, want in (("iou25", ref["iou_aps"][k, 25]), ("iou50", ref["iou_aps"][k, 50]),
                          ("iou75", ref["iou_aps"][k, 75]),
                          ("5deg2cm", ref["pose_aps"][k, 5, 4]),
                          ("5deg5cm", ref["pose_aps"][k, 5, 10]),
                          ("10deg2cm", ref["pose_aps"][k, 10, 4]),
                          ("10deg5cm", ref["pose_aps"][k, 10, 10]),
                          ("10deg10cm", ref["pose_aps"][k, 10, 20])):
            if np.isnan(want):
                assert rep["metrics"][c][key] is None
            else:
                assert rep["metrics"][c][key] == pytest.approx(100 * want, abs=1e-6), (c, key)
        np.testing.assert_allclose(
            np.array(rep["curves"]["ap"]["iou"][c], dtype=float), 100 * ref["iou_aps"][k],
            atol=1e-6)
    # The table names the protocol and lists every category and the mean.
    assert f"protocol {protocol} " in stdout
    for c in cats + ["mean"]:
        assert any(line.startswith(c) for line in stdout.splitlines())


# ---------------------------------------------------------------------------------------------
# CSV predictions against a Wild6D-layout test_set
# ---------------------------------------------------------------------------------------------
def _write_wild6d(root, rng, n_videos=2, n_frames=6):
    """A tiny Wild6D ``test_set/``: annotation pickles and test lists in the released spelling.
    Returns the GT as ``{image_id: (category, R, t, size)}``."""
    gt = {}
    (root / "pkl_annotations").mkdir(parents=True)
    for cat in WILD:
        lines = []
        for v in range(n_videos):
            obj, seq = f"{v + 1:04d}", "1"
            anns = []
            for f in range(n_frames):
                R = random_rotation(rng)
                t = rng.uniform([-0.1, -0.1, 0.4], [0.1, 0.1, 0.8])
                size = rng.uniform(0.06, 0.3, size=3)
                name = f"{cat}/{obj}/{seq}/{f}"
                anns.append({"name": name, "class_id": 0, "rotation": R, "translation": t,
                             "size": size})
                gt[name] = (cat, R, t, size)
                lines.append(f"data/UCSD_POSE_RGBD/test_set/{cat}/{obj}/{seq}/rgbd/{f}.jpg")
            (root / "pkl_annotations" / cat).mkdir(exist_ok=True)
            with open(root / "pkl_annotations" / cat / f"{cat}-{obj}-{seq}.pkl", "wb") as fh:
                pickle.dump({"annotations": anns}, fh, protocol=2)
        (root / f"test_list_{cat}.txt").write_text("\n".join(lines) + "\n")
    return gt


def _predictions(gt, rng):
    rows = []
    for name, (cat, R, t, size) in gt.items():
        if rng.random() < 0.15:
            continue  # missed
        Rp = small_rotation(rng, rng.choice([2, 6, 15])) @ R
        tp = t + rng.normal(size=3) * rng.choice([0.004, 0.015, 0.05])
        rows.append((name, cat, Rp, tp, size * rng.uniform(0.85, 1.15, size=3)))
    names = list(gt)
    for _ in range(6):  # false positives
        name = names[int(rng.integers(len(names)))]
        cat = gt[name][0]
        rows.append((name, cat, random_rotation(rng), rng.uniform([-0.1, -0.1, 0.4], [0.1, 0.1, 0.8]),
                     rng.uniform(0.06, 0.3, size=3)))
    n = len(rows)
    return BoxTable.from_poses([r[0] for r in rows], [r[1] for r in rows],
                               np.stack([r[2] for r in rows]), np.stack([r[3] for r in rows]),
                               np.stack([r[4] for r in rows]), score=rng.permutation(n) / n + 0.01)


@pytest.fixture(scope="module")
def wild6d(tmp_path_factory):
    from posebench.formats.predictions import write_predictions

    rng = np.random.default_rng(909)
    base = tmp_path_factory.mktemp("wild6d")
    root = base / "test_set"
    gt = _write_wild6d(root, rng)
    pred = _predictions(gt, rng)
    one = base / "one"
    write_predictions(one, pred, meta={"method": "TinyNet", "dataset": "wild6d"})
    # The same rows shuffled and split over three files.
    split = base / "split"
    perm = rng.permutation(len(pred))
    for k, part in enumerate(np.array_split(perm, 3)):
        write_predictions(split, pred.take(part), filename=f"part{k}.csv")
    empty = base / "empty"
    write_predictions(empty, BoxTable.empty())
    return {"root": root, "one": one, "split": split, "empty": empty, "n_frames": len(gt)}


@pytest.mark.parametrize("protocol", ["exact", "nocs", "nocs-fixed"])
def test_wild6d_csv_shuffled_and_split_files_give_identical_numbers(wild6d, tmp_path, capsys,
                                                                    protocol):
    reps = []
    for key in ("one", "split"):
        out = tmp_path / f"{key}.json"
        code, stdout, err = _run(["score", str(wild6d[key]), "--dataset", "wild6d", "--data-root",
                                  str(wild6d["root"]), "--protocol", protocol, "--out", str(out)],
                                 capsys)
        assert code == 0, err
        reps.append(json.loads(out.read_text()))
    a, b = reps
    for k in ("metrics", "accuracy", "curves", "per_video"):
        assert a[k] == b[k], k
    assert a["method"] == "TinyNet" and a["meta"]["method"] == "TinyNet"
    assert list(a["metrics"]) == list(WILD) + ["mean"]
    assert a["counts"]["frames"] == wild6d["n_frames"]
    assert len(a["per_video"]) == 2 * len(WILD)
    # Not trivial numbers.
    assert 0 < a["metrics"]["mean"]["iou25"] < 100
    assert a["protocol_version"]


def test_default_protocol_is_exact(wild6d, capsys):
    code, stdout, err = _run(["score", str(wild6d["one"]), "--dataset", "wild6d", "--data-root",
                              str(wild6d["root"]), "--quiet"], capsys)
    assert code == 0, err
    rep = json.loads(stdout)  # --quiet without --out: the JSON on stdout
    assert rep["protocol"] == "exact"
    assert "metrics_gated" in rep


def test_empty_predictions_folder_scores_zero(wild6d, tmp_path, capsys):
    out = tmp_path / "e.json"
    code, stdout, err = _run(["score", str(wild6d["empty"]), "--dataset", "wild6d",
                              "--data-root", str(wild6d["root"]), "--out", str(out)], capsys)
    assert code == 0, err
    rep = json.loads(out.read_text())
    for c in list(WILD) + ["mean"]:
        assert all(rep["metrics"][c][k] == 0.0 for k in HEAD)
    assert rep["counts"]["pred"]["total"] == 0


@pytest.mark.parametrize("argv,needle", [
    (["--protocol", "nocs2"], "unknown protocol 'nocs2'"),
    (["--dataset", "kitti"], "kitti"),
])
def test_bad_arguments_are_one_line_errors(wild6d, capsys, argv, needle):
    base = ["score", str(wild6d["one"]), "--dataset", "wild6d", "--data-root", str(wild6d["root"])]
    for i in range(0, len(argv), 2):
        j = base.index(argv[i]) if argv[i] in base else None
        if j is None:
            base += argv[i:i + 2]
        else:
            base[j + 1] = argv[i + 1]
    code, out, err = _run(base, capsys)
    assert code == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("posebench: error:") and needle in lines[0]
    assert "Traceback" not in err


def test_subprocess_unknown_protocol_and_no_progress_when_piped(wild6d, tmp_path):
    exe = [sys.executable, "-m", "posebench", "score", str(wild6d["one"]), "--dataset", "wild6d",
           "--data-root", str(wild6d["root"])]
    r = subprocess.run(exe + ["--protocol", "bogus"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and "unknown protocol" in r.stderr
    r = subprocess.run(exe + ["--protocol", "nocs"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "protocol nocs " in r.stdout
    assert "scoring" not in r.stderr  # no tqdm bar when stderr is not a terminal
