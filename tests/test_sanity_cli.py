"""Convention mistakes through the real CLI on a `posebench synth` split: GT written as
predictions, then corrupted the way users get it wrong. `validate` warns with the numbers
(`--strict`: exit 1), `score` warns on stderr and carries the warnings in its report; the
uncorrupted submission raises nothing. Also: synth data scored as `--dataset wild6d`."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from posebench.cli import main

pytestmark = pytest.mark.slow

CATS = ["bottle", "laptop", "mug"]


@pytest.fixture(scope="module")
def split(tmp_path_factory):
    """A synth wild test split (1 video x 2 frames of 3 categories) and its GT as a CSV."""
    base = tmp_path_factory.mktemp("synth")
    assert main(["synth", str(base / "s"), "--videos", "1", "--frames", "2", "--categories",
                 *CATS, "--quiet"]) == 0
    root = base / "s" / "test_set"
    empty = base / "empty"
    empty.mkdir()
    from posebench.datasets import load_eval_set
    from posebench.formats.predictions import write_predictions
    from posebench.records import BoxTable

    g = load_eval_set("synth", empty, data_root=root).gt
    preds = base / "gt-preds"
    write_predictions(preds, BoxTable.from_poses(g.image_id, g.category, g.R, g.t, g.size,
                                                 score=np.ones(len(g))),
                      meta={"dataset": "synth", "method": "gt"})
    return root, preds


def _corrupt(src, dst, fn, drop=None):
    """Copy the predictions folder ``src`` to ``dst`` with each row's R, t, size rewritten by
    ``fn(R (3, 3), t (3,), size (3,)) -> (R, t, size)``, rows of category ``drop`` removed."""
    dst.mkdir()
    (dst / "meta.json").write_text((src / "meta.json").read_text())
    with open(src / "predictions.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    with open(dst / "predictions.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            if r["category"] == drop:
                continue
            R = np.array(r["R"].split(), float).reshape(3, 3)
            t = np.array(r["t"].split(), float)
            s = np.array(r["size"].split(), float)
            R, t, s = fn(R, t, s)
            r.update(R=" ".join(f"{x:.9g}" for x in R.ravel()),
                     t=" ".join(f"{x:.9g}" for x in t), size=" ".join(f"{x:.9g}" for x in s))
            w.writerow(r)
    return dst


F = np.diag([1.0, -1.0, -1.0])
MISTAKES = {
    "half-extents": (lambda R, t, s: (R, t, s / 2), None, "look like half-extents"),
    "diagonal-normalised": (lambda R, t, s: (R, t, s / np.linalg.norm(s)), None,
                            "look normalised by the object diagonal"),
    "transposed": (lambda R, t, s: (R.T, t, s), None, "fit far better transposed"),
    "missing-category": (lambda R, t, s: (R, t, s), "mug", "no prediction for category mug"),
    "opengl-camera": (lambda R, t, s: (F @ R, F @ t, s), None, "mirrored camera frame"),
}


def _validate(capsys, preds, root, *extra):
    rc = main(["validate", str(preds), "--dataset", "synth", "--data-root", str(root), *extra])
    out, err = capsys.readouterr()
    return rc, out, err


def test_clean_submission_has_no_warning(split, capsys):
    root, preds = split
    rc, out, err = _validate(capsys, preds, root, "--strict")
    assert rc == 0 and "warning" not in out and out.startswith("OK: no problems")


@pytest.mark.parametrize("name", list(MISTAKES))
def test_validate_warns_and_strict_fails(split, tmp_path, capsys, name):
    root, preds = split
    fn, drop, needle = MISTAKES[name]
    bad = _corrupt(preds, tmp_path / name, fn, drop)
    rc, out, err = _validate(capsys, bad, root)
    warnings = [line for line in out.splitlines() if line.startswith("warning: ")]
    assert rc == 0 and len(warnings) == 1 and needle in warnings[0], out
    assert any(ch.isdigit() for ch in warnings[0])          # the numbers are given
    assert out.splitlines()[-1].startswith("OK: no problems") and "1 suspected" in out
    rc, out, err = _validate(capsys, bad, root, "--strict")
    assert rc == 1 and out.splitlines()[-1].startswith("FAILED (--strict)")


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_score_prints_the_warnings_and_keeps_them_in_the_report(split, tmp_path, capsys, jobs,
                                                                monkeypatch):
    """Also with the sanity checks and the fingerprint in a worker beside the scoring."""
    from posebench import parallel

    monkeypatch.setattr(parallel, "BACKGROUND_MIN_ROWS", 0)
    root, preds = split
    bad = _corrupt(preds, tmp_path / "half", MISTAKES["half-extents"][0])
    out_json = tmp_path / "s.json"
    rc = main(["score", str(bad), "--dataset", "synth", "--data-root", str(root), "--out",
               str(out_json), "--quiet", "--jobs", jobs])
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.startswith("posebench: warning: ")]
    assert rc == 0 and len(lines) == 1 and "half-extents" in lines[0]
    rep = json.loads(out_json.read_text())
    assert [w["code"] for w in rep["warnings"]] == ["size-half"]
    assert rep["warnings"][0]["numbers"]["median_size_ratio"] == pytest.approx(0.5, abs=1e-6)


def test_synth_data_scores_as_wild6d_and_other_datasets_need_force(split, tmp_path, capsys):
    root, preds = split
    # (the split has 3 of the 5 Wild6D categories: a category without GT makes the mean null,
    # so the mean is taken over the three)
    rc = main(["score", str(preds), "--dataset", "wild6d", "--data-root", str(root), "--quiet",
               "--jobs", "1", "--categories", *CATS])
    out, err = capsys.readouterr()
    assert rc == 0, err
    rep = json.loads(out)
    assert rep["dataset"] == "wild6d" and rep["metrics"]["mean"]["iou25"] == 100.0
    assert any("scored as wild6d" in n for n in rep["notes"])
    other = tmp_path / "other"
    other.mkdir()
    (other / "predictions.csv").write_text((preds / "predictions.csv").read_text())
    (other / "meta.json").write_text(json.dumps({"dataset": "real275"}))
    rc = main(["score", str(other), "--dataset", "wild6d", "--data-root", str(root), "--quiet"])
    out, err = capsys.readouterr()
    assert rc == 2 and "--force-dataset" in err and len(err.strip().splitlines()) == 1
    rc = main(["score", str(other), "--dataset", "wild6d", "--data-root", str(root), "--quiet",
               "--force-dataset", "--jobs", "1"])
    out, err = capsys.readouterr()
    assert rc == 0 and any("--force-dataset" in n for n in json.loads(out)["notes"])


def test_score_categories_subset(split, tmp_path, capsys):
    root, preds = split
    only_mug = _corrupt(preds, tmp_path / "mug", lambda R, t, s: (R, t, s), drop="bottle")
    base = ["score", str(only_mug), "--dataset", "synth", "--data-root", str(root), "--quiet",
            "--jobs", "1"]
    rc = main(base)
    out, err = capsys.readouterr()
    full = json.loads(out)
    assert "no prediction for category bottle" in err
    rc = main(base + ["--categories", "mug,laptop"])
    out, err = capsys.readouterr()
    sub = json.loads(out)
    assert rc == 0 and "warning" not in err
    assert any("subset of the categories: laptop, mug" in n for n in sub["notes"])
    assert sub["categories"] == ["laptop", "mug"] and sub["metrics"]["mean"]["iou25"] == 100.0
    assert full["metrics"]["mean"]["iou25"] == pytest.approx(200 / 3)
    rc = main(base + ["--categories", "teapot"])
    out, err = capsys.readouterr()
    assert rc == 2 and "unknown synth category 'teapot' (known: bottle, " in err
