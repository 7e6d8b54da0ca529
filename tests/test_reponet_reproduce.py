"""The reproduction pipeline (``python -m reponet.reproduce``): budgets, the report's verdicts,
and (slow) the whole pipeline end to end on the ``test`` budget."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from reponet import reproduce as rp


def test_budgets_are_consistent():
    for name in rp.BUDGETS:
        b = rp.load_budget(name)
        assert len(b["seeds"]) >= 2
        assert set(b["ablations"]) <= set(rp.ABLATIONS)
    for name in ("full", "smoke"):
        b = rp.load_budget(name)
        assert len(b["seeds"]) >= 3 and "bowl" in b["categories"] and len(b["categories"]) >= 2
    full = rp.load_budget("full")
    assert rp.estimate_seconds(full, 2) <= 2.5 * 3600
    assert rp.estimate_seconds(rp.load_budget("smoke"), 2) < rp.estimate_seconds(full, 2)


def test_budget_errors(tmp_path):
    with pytest.raises(rp.ReproduceError, match="unknown budget"):
        rp.load_budget("nope")
    b = dict(rp.BUDGETS["test"], steps_per_epoch=100)
    f = tmp_path / "b.json"
    f.write_text(json.dumps(b))
    with pytest.raises(rp.ReproduceError, match="exceeds"):
        rp.load_budget(str(f))
    f.write_text(json.dumps(dict(rp.BUDGETS["test"], ablations=["bogus"])))
    with pytest.raises(rp.ReproduceError, match="unknown ablation"):
        rp.load_budget(str(f))


@pytest.mark.parametrize("ci, word", [([0.5, 3.0], "semi beats syn"), ([-3.0, -0.1], "syn beats semi"),
                                      ([-1.0, 2.0], "no significant difference"), ([0.0, 0.0], "no difference at all")])
def test_verdict_follows_the_numbers(ci, word):
    cell = {"difference": (ci[0] + ci[1]) / 2, "ci95": ci, "p_b_not_better": 0.3}
    text = rp.verdict(cell, "iou50")
    assert word in text and f"{cell['difference']:+.2f}" in text
    assert "undefined" in rp.verdict({"difference": None, "ci95": None, "p_b_not_better": None}, "iou50")


@pytest.mark.slow
@pytest.mark.torch
def test_pipeline_end_to_end(tmp_path):
    pytest.importorskip("torch")
    out, work = tmp_path / "out", tmp_path / "work"
    proc = subprocess.run([sys.executable, "-m", "reponet.reproduce", "--budget", "test", "--out", str(out),
                           "--work", str(work), "--jobs", "2"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "estimated" in proc.stdout
    s = json.loads((out / "summary.json").read_text())
    b = s["budget"]
    assert {"budget", "runs", "search", "differences", "baselines", "domain_gap", "published_table6"} <= set(s)

    # every run: mode, category, seed, steps, wall time, score files, headline metrics
    main = [r for r in s["runs"] if r["kind"] == "main"]
    assert sorted((r["mode"], r["category"], r["seed"]) for r in main) == sorted(
        (m, c, k) for m in ("syn", "semi") for c in b["categories"] for k in b["seeds"])
    steps = {r["steps"] for r in s["runs"]}
    assert steps == {b["epochs"] * b["steps_per_epoch"]}       # the same budget for every run
    for r in main + [r for r in s["runs"] if r["kind"] == "ablation"]:
        assert r["wall_seconds"] > 0 and set(r["score_files"]) == set(b["protocols"])
        for p, f in r["score_files"].items():
            assert (out / f).is_file()
            assert set(r["metrics"][p]) >= set(rp.TABLE6_KEYS)
        assert (out / r["predictions"]).is_file()
    assert {r["ablation"] for r in s["runs"] if r["kind"] == "ablation"} == set(b["ablations"])
    assert s["search"]["chosen_lr"] in b["lr_candidates"] and s["search"]["split"] == "wild_val"

    # re-scoring a committed-style prediction CSV reproduces the recorded numbers exactly
    from posebench.cli import main as posebench

    r = next(r for r in main if r["mode"] == "semi" and r["seed"] == b["seeds"][-1])
    rescored = tmp_path / "rescored.json"
    test_set = Path(s["data"]["wild_test"]["root"]) / "test_set"
    assert posebench(["score", str(out / r["predictions"]), "--dataset", "synth", "--data-root", str(test_set),
                      "--protocol", "exact", "--out", str(rescored), "--quiet"]) == 0
    new = json.loads(rescored.read_text())["metrics"]
    old = json.loads((out / r["score_files"]["exact"]).read_text())["metrics"]
    assert new == old
    assert {k: new[r["category"]][k] for k in r["metrics"]["exact"]} == r["metrics"]["exact"]

    # the seed-mean bootstrap with one seed per side equals posebench compare on the same draws
    seed = str(b["seeds"][0])
    cmp_file = s["differences"]["exact"]["per_seed"][seed]["file"]
    cmp = json.loads((out / cmp_file).read_text())["metrics"]
    a = json.loads((out / f"scores/syn-seed{seed}.exact.json").read_text())
    bb = json.loads((out / f"scores/semi-seed{seed}.exact.json").read_text())
    one = rp.seed_mean_difference([a], [bb], n_resamples=b["resamples"], seed=0)
    for cat in cmp:
        for k in rp.TABLE6_KEYS:
            assert one[cat][k]["ci95"] == pytest.approx(cmp[cat][k]["ci95"], abs=1e-9)
            assert one[cat][k]["difference"] == pytest.approx(cmp[cat][k]["difference"], abs=1e-9)

    # ... also on a pair with non-zero APs (pca-box against semi); two copies per side = one
    base = json.loads((out / s["baselines"]["pca-box"]["score_files"]["exact"]).read_text())
    keys = ("iou25", "iou50", "10deg10cm")
    ref = __import__("posebench.statistics", fromlist=["compare"]).compare(base, bb, metrics=keys, n_resamples=50)
    one = rp.seed_mean_difference([base], [bb], keys=keys, n_resamples=50, seed=0)
    two = rp.seed_mean_difference([base, base], [bb, bb], keys=keys, n_resamples=50, seed=0)
    for cat in ref["metrics"]:
        for k in keys:
            assert one[cat][k]["ci95"] == pytest.approx(ref["metrics"][cat][k]["ci95"], abs=1e-9)
            assert two[cat][k]["ci95"] == pytest.approx(one[cat][k]["ci95"], abs=1e-9)
    assert any(ref["metrics"]["mean"][k]["a"] for k in keys), "pca-box scores nothing: the check is vacuous"

    # the report states the semi - syn difference with its interval, from summary.json
    report = (out / "report.md").read_text()
    cell = s["differences"][b["primary_protocol"]]["seed_mean"]["mean"][b["primary_metric"]]
    m = re.search(r"Answer on the primary metric \(iou50, exact\): (yes|no, syn is better|not shown|undefined)", report)
    assert m, report[:3000]
    if cell["ci95"] is not None:
        assert f"semi - syn = {cell['difference']:+.2f} points, 95 % interval [{cell['ci95'][0]:+.1f}, " \
               f"{cell['ci95'][1]:+.1f}]" in report
    assert "| RePoNet-semi | 70.3 | 29.5 | 34.4 | 42.5 |" in report  # Table 6, from the package data
    assert "| semi - syn, here |" in report
    assert (out / "semi-vs-syn.png").stat().st_size > 1000
    cmds = (out / "commands.txt").read_text()
    assert "reponet train" in cmds and "posebench compare" in cmds and "posebench baseline pca-box" in cmds


# ----- checking a committed reproduction ------------------------------------------------------

COMMITTED = [d for d in ("results/reproduction", "results/reproduction-smoke")
             if (Path(__file__).resolve().parents[1] / d / "summary.json").is_file()]


def test_score_files_of_lists_every_score_file_once():
    from reponet.reproduce_check import score_files_of

    root = Path(__file__).resolve().parents[1]
    for d in COMMITTED:
        s = json.loads((root / d / "summary.json").read_text())
        items = score_files_of(s)
        files = [x["file"] for x in items]
        assert len(files) == len(set(files))
        b = s["budget"]
        for m in ("syn", "semi"):
            for seed in b["seeds"]:
                for p in b["protocols"]:
                    assert f"scores/{m}-seed{seed}.{p}.json" in files
        assert {x["split"] for x in items} == {"wild_test", "wild_val", "camera_test"}
        for x in items:
            assert (root / d / "predictions" / x["name"] / "predictions.csv").is_file(), x


@pytest.mark.slow
@pytest.mark.parametrize("which", COMMITTED)
def test_committed_predictions_rescore_to_the_committed_numbers(which, tmp_path, capsys):
    """The committed prediction CSVs, scored again on test splits regenerated from the recorded
    seeds, give the committed score files (or, where those are not committed, the summary's
    headline numbers) exactly: a few runs of each committed reproduction."""
    from reponet.reproduce_check import check

    root = Path(__file__).resolve().parents[1]
    s = json.loads((root / which / "summary.json").read_text())
    only = [f"semi-seed{s['budget']['seeds'][-1]}", "pca-box", f"syn-seed{s['budget']['seeds'][0]}.camera-test"]
    n, bad = check(root / which, tmp_path / "work", only=only, log=lambda m: print(m))
    out = capsys.readouterr().out
    assert bad == 0, out
    # committed score files: every one of `only`; else (smoke) the summary's headline numbers of
    # the RePoNet run (the baseline and camera-test files have none to compare with)
    has_scores = (root / which / "scores").is_dir()
    assert n >= len(s["budget"]["protocols"]) + (2 if has_scores else 0), out


def test_check_finds_a_changed_number(tmp_path):
    """A committed number that the predictions do not give is reported (the check can fail)."""
    import shutil

    from reponet.reproduce_check import main as check_main

    root = Path(__file__).resolve().parents[1]
    if not COMMITTED:
        pytest.skip("no committed reproduction")
    src = root / COMMITTED[-1]
    out = tmp_path / "out"
    s = json.loads((src / "summary.json").read_text())
    (out / "predictions").mkdir(parents=True)
    shutil.copytree(src / "predictions" / "pca-box", out / "predictions" / "pca-box")
    s["runs"] = []
    s["domain_gap"] = {}
    s["baselines"] = {"pca-box": {"score_files": {"exact": "scores/pca-box.exact.json"}}}
    from posebench.cli import main as posebench

    (out / "scores").mkdir()
    d = s["data"]["wild_test"]
    data = tmp_path / "work" / Path(d["root"]).name
    assert posebench(rp.synth_argv(data, d, s["budget"]["categories"])[1:]) == 0
    f = out / "scores" / "pca-box.exact.json"
    assert posebench(["score", str(out / "predictions" / "pca-box"), "--dataset", "synth", "--data-root",
                      str(data / "test_set"), "--protocol", "exact", "--out", str(f), "--quiet"]) == 0
    (out / "summary.json").write_text(json.dumps(s))
    assert check_main([str(out), "--work", str(tmp_path / "work")]) == 0
    rep = json.loads(f.read_text())
    cat = s["budget"]["categories"][0]
    rep["metrics"][cat]["iou50"] = (rep["metrics"][cat]["iou50"] or 0) + 0.5
    f.write_text(json.dumps(rep))
    assert check_main([str(out), "--work", str(tmp_path / "work")]) == 1
    assert check_main([str(tmp_path / "nowhere")]) == 2


def test_difference_tolerates_only_float_noise_within_rtol():
    """Floats within 1e-9 (relative) are 'close'; a larger change, another type, a missing key
    or a changed string is a difference, with the tolerance or without."""
    from reponet.reproduce_check import RTOL, _first_difference

    a = {"m": {"iou": 69.86682102814443, "n": 3, "name": "x"}, "l": [1.0, None]}
    near = {"m": {"iou": 69.86682102817328, "n": 3, "name": "x"}, "l": [1.0, None]}
    assert _first_difference(a, near) and _first_difference(a, near, rtol=RTOL) is None
    for bad in ({"m": {"iou": 69.8669, "n": 3, "name": "x"}, "l": [1.0, None]},
                {"m": {"iou": 69.86682102814443, "n": 4, "name": "x"}, "l": [1.0, None]},
                {"m": {"iou": 69.86682102814443, "n": 3, "name": "y"}, "l": [1.0, None]},
                {"m": {"iou": 69.86682102814443, "n": 3}, "l": [1.0, None]},
                {"m": {"iou": 69.86682102814443, "n": 3, "name": "x"}, "l": [1.0, 0.0]}):
        assert _first_difference(a, bad, rtol=RTOL), bad


def test_committed_gt_is_what_the_committed_score_files_were_scored_on():
    """Every committed score file's GT and frames fingerprints are those of the committed GT of
    its split (``OUT/gt``): the files can be re-scored on any machine, whatever its CPU does to
    the generator's last bits."""
    from posebench.datasets.synth import load_synth
    from posebench.scoring.fingerprint import FINGERPRINT_VERSION, frames_fingerprint, gt_fingerprint
    from reponet.reproduce_check import committed_gt, score_files_of

    root = Path(__file__).resolve().parents[1]
    checked = 0
    for d in COMMITTED:
        s = json.loads((root / d / "summary.json").read_text())
        fps = {}
        for key in ("wild_test", "wild_val", "camera_test"):
            g = load_synth(committed_gt(root / d, s, key) / "test_set")
            fps[key] = (gt_fingerprint(g.gt), frames_fingerprint(g.frames))
        for x in score_files_of(s):
            f = root / d / x["file"]
            if not f.is_file():
                continue
            rec = json.loads(f.read_text())["records"]
            assert rec["fingerprint_version"] == FINGERPRINT_VERSION, f
            assert (rec["gt_sha256"], rec["frames_sha256"]) == fps[x["split"]], f
            checked += 1
    assert checked >= 43 or not COMMITTED


def test_rewrite_fingerprints_touches_nothing_else(tmp_path):
    """``--rewrite-fingerprints`` replaces a committed file's fingerprint fields when they are
    its only difference, and refuses (exit 1, file unchanged) when anything else differs."""
    import shutil

    from reponet.reproduce_check import main as check_main

    root = Path(__file__).resolve().parents[1]
    if "results/reproduction" not in COMMITTED:
        pytest.skip("no committed reproduction")
    src = root / "results/reproduction"
    out = tmp_path / "out"
    s = json.loads((src / "summary.json").read_text())
    s["runs"], s["domain_gap"] = [], {}
    s["baselines"] = {"pca-box": {"score_files": {"nocs-fixed": "scores/pca-box.nocs-fixed.json"}}}
    shutil.copytree(src / "predictions" / "pca-box", out / "predictions" / "pca-box")
    shutil.copytree(src / "gt", out / "gt")
    (out / "scores").mkdir()
    (out / "summary.json").write_text(json.dumps(s))
    f = out / "scores" / "pca-box.nocs-fixed.json"
    good = (src / "scores" / "pca-box.nocs-fixed.json").read_text()
    rep = json.loads(good)
    rep["records"]["gt_sha256"] = "sha256:" + "1" * 64            # an old-style fingerprint
    del rep["records"]["fingerprint_version"]
    f.write_text(json.dumps(rep, indent=1) + "\n")
    assert check_main([str(out)]) == 1
    assert check_main([str(out), "--rewrite-fingerprints"]) == 0
    assert json.loads(f.read_text()) == json.loads(good)
    assert check_main([str(out)]) == 0
    rep = json.loads(good)
    rep["records"]["gt_sha256"] = "sha256:" + "1" * 64
    rep["metrics"]["mug"]["iou75"] += 0.25                       # and a metric moved
    f.write_text(json.dumps(rep, indent=1) + "\n")
    before = f.read_text()
    assert check_main([str(out), "--rewrite-fingerprints"]) == 1
    assert f.read_text() == before


def test_regenerated_gt_is_compared_value_by_value(tmp_path):
    """A regenerated split equal to the committed GT is 'same'; one whose values moved by an ulp
    (another CPU's kernels) is within tolerance; a moved value beyond 1e-9 or another object
    count is a difference."""
    import pickle
    import shutil

    import numpy as np

    from reponet.reproduce_check import compare_regenerated

    root = Path(__file__).resolve().parents[1]
    if not COMMITTED:
        pytest.skip("no committed reproduction")
    src = root / COMMITTED[-1] / "gt" / "wild-val"
    a, b = tmp_path / "a", tmp_path / "b"
    shutil.copytree(src, a)
    shutil.copytree(src, b)
    msg, ok = compare_regenerated(a / "test_set", b / "test_set")
    assert ok and msg.startswith("same GT")
    pk = sorted((b / "test_set" / "pkl_annotations").rglob("*.pkl"))[0]

    def edit(fn):
        d = pickle.loads(pk.read_bytes())
        fn(d["annotations"])
        pk.write_bytes(pickle.dumps(d, protocol=2))

    edit(lambda an: an[0].__setitem__("translation", np.nextafter(an[0]["translation"], 9.0)))
    msg, ok = compare_regenerated(a / "test_set", b / "test_set")
    assert ok and "6 of" in msg and "last bits" in msg, msg      # t and the RT column
    edit(lambda an: an[0].__setitem__("translation", an[0]["translation"] + 1e-6))
    msg, ok = compare_regenerated(a / "test_set", b / "test_set")
    assert not ok and "BEYOND" in msg, msg
