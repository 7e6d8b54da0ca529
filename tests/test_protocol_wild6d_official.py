"""Protocol wild6d-official against the official Wild6D code's own numbers.

``tests/data/wild6d_official_golden.json`` holds what the release's ``evaluate_wild6d.py`` /
``lib/utils.py`` computed under NumPy 1.23.5 for the fixture of ``tests/_wild6d_official_fixture.py``
(short annotation lists, a missing annotation file, ``cup`` names, zero-padded names, results-file
name collisions between and within videos, a shuffled test list); the file's ``how`` entry says
how. posebench must give the same numbers to 1e-6 (in percent) on every threshold compared.
"""
from __future__ import annotations

import csv
import json
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from posebench.datasets import load_eval_set
from posebench.errors import PosebenchError
from posebench.protocols import get_protocol
from posebench.scoring import evaluate, score

import _wild6d_official_fixture as fixture  # tests/ is on sys.path under pytest

GOLDEN = json.loads((Path(__file__).resolve().parent / "data" /
                     "wild6d_official_golden.json").read_text())
CATS = fixture.CATEGORIES
POSE_HEAD = {"5deg2cm": (5, 4), "5deg5cm": (5, 10), "10deg2cm": (10, 4), "10deg5cm": (10, 10),
             "10deg10cm": (10, 20)}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("w6d_official")
    root = fixture.write_test_set(d / "test_set")
    for variant in ("one", "extras"):
        fixture.write_predictions_csv(d / variant / "predictions.csv", variant)
    return d, root


def _evaluate(data, variant, protocol="wild6d-official"):
    d, root = data
    return evaluate(load_eval_set("wild6d", d / variant, data_root=root), protocol,
                    per_video=False)


@pytest.mark.parametrize("variant", ["one", "extras"])
def test_equals_the_release_code_under_numpy1(data, variant):
    ev = _evaluate(data, variant)
    ref = GOLDEN[variant]["release_numpy1"]
    assert tuple(ev.categories) == CATS
    tol = 1e-8  # fractions: 1e-6 in percent
    for c, cat in enumerate(CATS):
        r = ref[cat]
        np.testing.assert_allclose(ev.iou["ap"][c], r["iou_ap"], rtol=0, atol=tol, err_msg=cat)
        np.testing.assert_allclose(ev.iou["acc"][c], r["iou_acc"], rtol=0, atol=tol, err_msg=cat)
        np.testing.assert_allclose(ev.pose["ap"][c][:, -1], r["pose_ap_degree_at_100cm"],
                                   rtol=0, atol=tol, err_msg=cat)
        np.testing.assert_allclose(ev.pose["ap"][c][-1, :], r["pose_ap_cm_at_360deg"],
                                   rtol=0, atol=tol, err_msg=cat)
        for k, (i, j) in POSE_HEAD.items():
            assert ev.pose["ap"][c][i, j] == pytest.approx(r["pose_ap_headline"][k], abs=tol)
            assert ev.pose["acc"][c][i, j] == pytest.approx(r["pose_acc_headline"][k], abs=tol)
    # the five-category mean, as the paper averages the five runs
    rep = score(load_eval_set("wild6d", data[0] / variant, data_root=data[1]),
                "wild6d-official", per_video=False)
    for k, (i, j) in POSE_HEAD.items():
        want = np.mean([ref[c]["pose_ap_headline"][k] for c in CATS]) * 100
        assert rep["metrics"]["mean"][k] == pytest.approx(want, abs=1e-6)
    for k, i in (("iou25", 25), ("iou50", 50), ("iou75", 75)):
        want = np.mean([ref[c]["iou_ap"][i] for c in CATS]) * 100
        assert rep["metrics"]["mean"][k] == pytest.approx(want, abs=1e-6)


def test_nocs_fixed_differs_on_this_fixture(data):
    """The fixture is sensitive: nocs-fixed (stable ties, canonical frame names, no overwrites)
    gives other numbers, so the equality above is not an accident."""
    ev = _evaluate(data, "one", "nocs-fixed")
    ref = GOLDEN["one"]["release_numpy1"]
    diff = max(np.abs(ev.iou["ap"][c] - ref[cat]["iou_ap"]).max() for c, cat in enumerate(CATS))
    assert diff > 0.01


def test_counts_and_notes(data):
    ev = _evaluate(data, "one")
    inp = ev.counts["input"]
    # laptop: 12 names copied from another video; mug/0011/1: frame 21 named like frame 20
    assert inp["official_frames_overwritten"] == 13
    assert inp["official_frames_without_prediction"] == 0
    assert inp["official_frames_with_several_predictions"] == 0
    assert ev.counts["pred"]["total"] == sum(GOLDEN["results_files"].values()) == 557
    assert ev.counts["pred_ignored_not_eval_frame"] == 13
    assert any("scores are ignored" in n for n in ev.notes)
    ex = _evaluate(data, "extras").counts["input"]
    assert ex["official_frames_without_prediction"] > 0
    assert ex["official_frames_with_several_predictions"] > 0


def test_scores_are_ignored_and_row_order_between_frames_is_free(data, tmp_path):
    d, root = data
    rows = list(csv.reader(open(d / "one" / "predictions.csv")))
    head, body = rows[0], rows[1:]
    rng = random.Random(5)
    for r in body:
        r[head.index("score")] = repr(rng.random())
    rng.shuffle(body)  # one prediction per frame: the file order must not matter
    out = tmp_path / "p" / "predictions.csv"
    out.parent.mkdir()
    with open(out, "w", newline="") as fh:
        csv.writer(fh).writerows([head] + body)
    a = _evaluate(data, "one")
    b = evaluate(load_eval_set("wild6d", out.parent, data_root=root), "wild6d-official",
                 per_video=False)
    np.testing.assert_array_equal(a.iou["ap"], b.iou["ap"])
    np.testing.assert_array_equal(a.pose["ap"], b.pose["ap"])


def test_within_frame_order_is_numpy1_beyond_16_predictions():
    from posebench.records import BoxTable

    proto = get_protocol("wild6d-official")
    n = 17
    R = np.tile(np.eye(3), (n + 2, 1, 1))
    t = np.tile([0.0, 0.0, 1.0], (n + 2, 1))
    s = np.tile([0.1, 0.1, 0.1], (n + 2, 1))
    ids = ["bottle/a/1/0"] * n + ["bottle/a/1/1"] * 2
    pred = proto.prepare_predictions(BoxTable.from_poses(ids, ["bottle"] * (n + 2), R, t, s,
                                                          score=np.linspace(0, 1, n + 2)))
    keys = proto.pred_sort_keys(pred)
    order = np.lexsort(keys + (np.array([0] * n + [1, 1]),))
    # NumPy 1.23.5: np.argsort(np.ones(17))[::-1] == [16, 7, 1, 2, ..., 6, 8, 15, 9, ..., 14, 0]
    assert order[:n].tolist() == [16, 7, 1, 2, 3, 4, 5, 6, 8, 15, 9, 10, 11, 12, 13, 14, 0]
    assert order[n:].tolist() == [18, 17]  # two: stable, later row first


def test_refuses_other_datasets():
    from posebench.records import BoxTable, EvalSet

    empty = BoxTable.from_poses([], [], np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
    es = EvalSet(dataset="real275", categories=("bottle",), frames=[], gt=empty, pred=empty)
    with pytest.raises(PosebenchError, match="Wild6D-layout"):
        evaluate(es, "wild6d-official")


def test_cli(data, tmp_path):
    d, root = data
    out = tmp_path / "s.json"
    r = subprocess.run([sys.executable, "-m", "posebench", "score", str(d / "one"), "--dataset",
                        "wild6d", "--data-root", str(root), "--protocol", "wild6d-official",
                        "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "scores are ignored" in r.stderr
    assert "wild6d-official" in r.stdout
    rep = json.loads(out.read_text())
    assert rep["protocol"] == "wild6d-official"
    ref = GOLDEN["one"]["release_numpy1"]
    for c in CATS:
        assert rep["metrics"][c]["10deg5cm"] == pytest.approx(
            ref[c]["pose_ap_headline"]["10deg5cm"] * 100, abs=1e-6)
