"""The paired reproduction (``python -m reponet.paired``): its statistics on constructed score
files, its plan (cache keys), and (slow) the whole pipeline on the ``test`` budget."""
from __future__ import annotations

import copy
import json
import subprocess
import sys

import numpy as np
import pytest

from reponet import paired as pr
from test_statistics import _gt, _noisy, _report


@pytest.fixture(scope="module")
def gt():
    return _gt(n_videos=5, n_frames=6, seed=3)


def test_identical_arms_differ_by_exactly_zero(gt):
    reps = [_report(gt, _noisy(gt, s)) for s in (1, 2, 3)]
    d = pr.paired_difference(reps, copy.deepcopy(reps), n_resamples=100)
    for cat, cells in d.items():
        for k, c in cells.items():
            assert c["difference"] == 0.0 and c["ci95"] == [0.0, 0.0], (cat, k)
            assert c["p_b_not_better"] == 1.0
            assert all(x == 0 for x in c["per_seed"])
    assert "no difference at all" in pr.verdict(d["mean"]["t6"], "syn", "semi")


def test_a_strictly_better_arm_in_every_seed(gt):
    a = [_report(gt, _noisy(gt, s, deg=14, cm=6)) for s in (1, 2, 3)]
    b = [_report(gt, _noisy(gt, s, deg=2, cm=0.8)) for s in (1, 2, 3)]
    d = pr.paired_difference(a, b, n_resamples=200)
    cell = d["mean"]["t6"]
    assert cell["ci95"][0] > 0 and cell["p_b_not_better"] == 0.0
    assert all(x > 0 for x in cell["per_seed"])
    # t6 is the mean of the four metrics' differences (full-data values)
    four = [d["mean"][k]["difference"] for k in pr.TABLE6]
    assert cell["difference"] == pytest.approx(np.mean(four))
    assert pr.verdict(cell, "syn", "semi").startswith("semi beats syn")
    assert pr.verdict(pr.paired_difference(b, a, n_resamples=200)["mean"]["t6"], "syn", "semi") \
        .startswith("syn beats semi")


def test_one_seed_resample_equals_the_seed_mean_of_video_resamples(gt):
    """With identical seeds the seed level of the bootstrap changes nothing: the interval is the
    one-seed interval of statistics.compare."""
    from posebench.statistics import compare

    a, b = _report(gt, _noisy(gt, 5)), _report(gt, _noisy(gt, 6))
    one = pr.paired_difference([a], [b], ("iou50", "5deg2cm"), n_resamples=300, seed=0)
    ref = compare(a, b, metrics=("iou50", "5deg2cm"), n_resamples=300, seed=0)
    for k in ("iou50", "5deg2cm"):
        assert one["mean"][k]["ci95"] == pytest.approx(ref["metrics"]["mean"][k]["ci95"], abs=1e-9)
    two = pr.paired_difference([a, a], [b, b], ("iou50",), n_resamples=300, seed=0)
    assert two["mean"]["iou50"]["ci95"] == pytest.approx(one["mean"]["iou50"]["ci95"], abs=1e-9)


def test_paired_difference_refuses_other_ground_truth(gt):
    other = _gt(n_videos=5, n_frames=6, seed=4)
    with pytest.raises(Exception, match="ground truth"):
        pr.paired_difference([_report(gt, _noisy(gt, 1))], [_report(other, _noisy(other, 1))])
    with pytest.raises(pr.PairedError, match="same number"):
        pr.paired_difference([_report(gt, _noisy(gt, 1))], [])


def test_answer_needs_semi_to_beat_syn_and_bn_adapt():
    def cell(lo, hi):
        return {"difference": (lo + hi) / 2, "ci95": [lo, hi]}

    yes = {"semi - syn": cell(1, 3), "semi - bn-adapt": cell(0.5, 2)}
    assert pr._answer(yes).startswith("yes")
    part = {"semi - syn": cell(1, 3), "semi - bn-adapt": cell(-1, 2)}
    assert pr._answer(part).startswith("only partly")
    assert pr._answer({"semi - syn": cell(-3, -1)}).startswith("no: syn")
    assert pr._answer({"semi - syn": cell(-1, 1)}).startswith("not shown")


def test_plan_keys_follow_the_configuration(tmp_path):
    b = pr.load_budget("test")
    p1, p2 = pr.plan(b, tmp_path), pr.plan(b, tmp_path)
    assert {t.key for t in p1["arms"].values()} == {t.key for t in p2["arms"].values()}
    names = [t.name for st in ("data", "pretrain", "arms", "predict", "score") for t in p1[st].values()]
    assert len(names) == len(set(names))
    b2 = copy.deepcopy(b)
    b2["finetune"]["lr"] = 1e-4                       # a fine-tuning change: arms re-run, data kept
    p3 = pr.plan(b2, tmp_path)
    assert {t.key for t in p3["data"].values()} == {t.key for t in p1["data"].values()}
    assert {t.key for t in p3["pretrain"].values()} == {t.key for t in p1["pretrain"].values()}
    assert not ({t.key for t in p3["arms"].values()} & {t.key for t in p1["arms"].values()})
    # every arm of a (category, seed) starts from the same pre-trained checkpoint
    for (arm, c, s), t in p1["arms"].items():
        assert str(p1["pretrain"][c].path("checkpoint")) in " ".join(map(str, t.argv))
    semi = p1["arms"][("semi", "mug", 0)].argv
    syn = p1["arms"][("syn", "mug", 0)].argv
    for flag in ("--steps-per-epoch", "--epochs", "--batch-size", "--lr", "--seed"):
        assert semi[semi.index(flag) + 1] == syn[syn.index(flag) + 1], flag
    with pytest.raises(pr.PairedError, match="unknown budget"):
        pr.load_budget("nope")


@pytest.mark.slow
@pytest.mark.torch
def test_pipeline_end_to_end_and_resume(tmp_path):
    pytest.importorskip("torch")
    out, work = tmp_path / "out", tmp_path / "work"
    cmd = [sys.executable, "-m", "reponet.paired", "--budget", "test", "--out", str(out), "--work", str(work)]
    # a zero time limit starts nothing and says how to continue
    proc = subprocess.run(cmd + ["--max-minutes", "0"], capture_output=True, text=True)
    assert proc.returncode == 3 and "run the same command again" in proc.stderr
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    b = s["budget"]
    assert set(s["rows"]) >= {"pre", "syn", "semi", "bn-adapt", "nocs-oracle", "pre-camera-test"}
    for arm in ("syn", "semi", "bn-adapt"):
        assert set(s["rows"][arm]["runs"]) == {str(x) for x in b["seeds"]}
    assert "semi - syn" in s["primary"]["comparisons"] and s["answer"]
    gts = {r[p]["gt_sha256"] for row, v in s["rows"].items() if row != "pre-camera-test"
           for r in v["runs"].values() for p in r}
    assert len(gts) == 1                                # every row on the same test GT
    report = (out / "report.md").read_text()
    assert "## Answer" in report and s["answer"] in report
    assert (out / "predictions" / "semi-seed0" / "predictions.csv").is_file()
    assert (out / "gt" / "test" / "synth.json").is_file()
    # a second call does nothing new (every task cached) and gives the same summary
    before = (out / "summary.json").read_text()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0 and "paired: start" not in proc.stdout
    assert json.loads((out / "summary.json").read_text())["rows"] == json.loads(before)["rows"]


# ----- the committed paired reproduction ----------------------------------------------------------

from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "results" / "reproduction-paired"
HAVE = (COMMITTED / "summary.json").is_file()


@pytest.mark.skipif(not HAVE, reason="no committed paired reproduction")
def test_committed_predictions_rescore_to_the_committed_numbers(capsys):
    """A few rows of the committed reproduction, re-scored from the committed prediction CSVs on
    the committed GT: every headline number and both fingerprints as in summary.json."""
    n, bad = pr.check(COMMITTED, only=["semi-seed0", "syn-seed0", "bn-adapt-seed0", "pre-seed0", "pca-box"],
                      log=print)
    out = capsys.readouterr().out
    assert bad == 0 and n >= 10, out


@pytest.mark.skipif(not HAVE, reason="no committed paired reproduction")
def test_check_finds_a_changed_number(tmp_path):
    import shutil

    out = tmp_path / "out"
    shutil.copytree(COMMITTED / "gt", out / "gt")
    shutil.copytree(COMMITTED / "predictions" / "syn-seed0", out / "predictions" / "syn-seed0")
    s = json.loads((COMMITTED / "summary.json").read_text())
    s["rows"] = {"syn": {"runs": {"0": s["rows"]["syn"]["runs"]["0"]}}}
    (out / "summary.json").write_text(json.dumps(s))
    assert pr.check(out, log=lambda m: None) == (len(s["rows"]["syn"]["runs"]["0"]), 0)
    rec = s["rows"]["syn"]["runs"]["0"]["nocs-fixed"]
    rec["metrics"]["mean"]["iou50"] = (rec["metrics"]["mean"]["iou50"] or 0) + 0.25
    (out / "summary.json").write_text(json.dumps(s))
    assert pr.check(out, log=lambda m: None)[1] == 1
    rec["metrics"]["mean"]["iou50"] -= 0.25
    rec["gt_sha256"] = "sha256:" + "0" * 64
    (out / "summary.json").write_text(json.dumps(s))
    assert pr.check(out, log=lambda m: None)[1] == 1
