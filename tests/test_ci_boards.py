"""The repository's own leaderboards (results/leaderboards/) and the CI check against them.

The full regeneration (synth -> baselines -> score -> ``leaderboard check --any-change``) is
``make check-boards``, which ``make test`` runs; these tests check the committed boards, the
check's failure messages through the real CLI, the default board folder from any working
directory, and the determinism of the regeneration on a cut-down split.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from posebench.leaderboard import load_board
from posebench.testing import boards

ROOT = Path(__file__).resolve().parents[1]
BOARDS = ROOT / "results" / "leaderboards"


def _cli(*args, cwd=ROOT, env=None):
    e = {k: v for k, v in os.environ.items() if k != "POSEBENCH_BOARDS_DIR"}
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "posebench", *args], cwd=cwd,
                          capture_output=True, text=True, env=e)


def _score_file_from_board(tmp_path, board, method, bump=None):
    """A score file carrying exactly the board entry's numbers (``bump``: (category, metric,
    delta) moved)."""
    entry = next(e for e in board["entries"] if e["method"] == method)
    metrics = json.loads(json.dumps(entry["scores"]))
    if bump:
        cat, key, delta = bump
        metrics[cat][key] += delta
    path = tmp_path / f"{method}-{board['protocol']}.json"
    path.write_text(json.dumps({
        "dataset": board["dataset"], "protocol": board["protocol"],
        "protocol_version": entry["protocol_version"],
        "posebench_version": entry["posebench_version"],
        "meta": {"method": method}, "metrics": metrics}))
    return path


@pytest.mark.parametrize("protocol", boards.PROTOCOLS)
def test_committed_boards_hold_every_baseline(protocol):
    board = load_board(BOARDS / f"{boards.DATASET}-{protocol}.json")
    assert board["dataset"] == "synth" and board["protocol"] == protocol
    assert [e["method"] for e in board["entries"]] == [m[0] for m in boards.METHODS]
    for e in board["entries"]:
        assert e["date"] == boards.RECORD_DATE
        assert e["hash_of"] == "predictions"          # the score files carry a predictions hash
        assert set(e["scores"]) == {"bottle", "bowl", "camera", "laptop", "mug", "mean"}
        for key in board["tracked_metrics"]:
            assert 0.0 <= e["scores"]["mean"][key] <= 100.0
    oracle = board["entries"][[m[0] for m in boards.METHODS].index("nocs-oracle")]
    assert oracle["scores"]["mean"]["5deg2cm"] == 100.0   # the oracle on clean NOCS is exact


def test_check_passes_on_the_recorded_numbers_and_fails_naming_method_and_metric(tmp_path):
    board = load_board(BOARDS / "synth-exact.json")
    names = [m[0] for m in boards.METHODS]
    files = [_score_file_from_board(tmp_path, board, m) for m in names]
    args = [str(f) for f in files] + ["--any-change"]
    ok = _cli("leaderboard", "check", *args)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "leaderboard check passed" in ok.stdout

    # a drop of one frame's worth in prior-icp's mug 5deg5cm
    files[1] = _score_file_from_board(tmp_path, board, "prior-icp", ("mug", "5deg5cm", -6.7))
    bad = _cli("leaderboard", "check", *[str(f) for f in files], "--any-change")
    assert bad.returncode == 1
    assert "FAIL      prior-icp: mug/5deg5cm dropped" in bad.stdout
    # a rise fails with --any-change (a silent change), and is only reported without it
    files[1] = _score_file_from_board(tmp_path, board, "prior-icp", ("mean", "iou75", +0.5))
    up = _cli("leaderboard", "check", *[str(f) for f in files], "--any-change")
    assert up.returncode == 1 and "FAIL      prior-icp: mean/iou75 rose" in up.stdout
    assert _cli("leaderboard", "check", *[str(f) for f in files]).returncode == 0
    # a rise within the tolerance passes
    files[1] = _score_file_from_board(tmp_path, board, "prior-icp", ("mean", "iou75", +0.05))
    assert _cli("leaderboard", "check", *[str(f) for f in files], "--any-change").returncode == 0


def test_boards_found_the_same_from_any_working_directory(tmp_path):
    at_root = _cli("leaderboard", "show", "--dataset", "synth", "--protocol", "exact")
    below = _cli("leaderboard", "show", "--dataset", "synth", "--protocol", "exact",
                 cwd=ROOT / "tests")
    assert at_root.returncode == 0 and below.returncode == 0, below.stderr
    assert "| prior-icp |" in at_root.stdout
    assert at_root.stdout == below.stdout
    # show without arguments prints every board of the folder
    every = _cli("leaderboard", "show", cwd=ROOT / "docs")
    assert every.returncode == 0
    assert "synth-exact.json" in every.stdout and "synth-nocs-fixed.json" in every.stdout
    # outside a checkout: --boards-dir (or $POSEBENCH_BOARDS_DIR), the same for show and check
    outside = _cli("leaderboard", "show", "--boards-dir", str(BOARDS), cwd=tmp_path)
    assert outside.returncode == 0 and outside.stdout == every.stdout
    env = _cli("leaderboard", "show", cwd=tmp_path, env={"POSEBENCH_BOARDS_DIR": str(BOARDS)})
    assert env.stdout == every.stdout
    board = load_board(BOARDS / "synth-exact.json")
    files = [str(_score_file_from_board(tmp_path, board, m[0])) for m in boards.METHODS]
    chk = _cli("leaderboard", "check", *files, "--boards-dir", str(BOARDS), cwd=tmp_path)
    assert chk.returncode == 0, chk.stdout + chk.stderr
    none = _cli("leaderboard", "show", cwd=tmp_path)
    assert none.returncode == 2 and none.stderr.startswith("posebench: error: ")
    assert len(none.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_regeneration_is_deterministic(tmp_path, monkeypatch):
    """Twice the regeneration on a cut-down split (one category, two frames, the two fast
    baselines): identical metrics and predictions hashes."""
    monkeypatch.setattr(boards, "SPLIT", {"seed": 0, "videos": 1, "frames": 2})
    monkeypatch.setattr(boards, "METHODS", (("pca-box", "pca-box", ()),
                                            ("nocs-oracle-noisy", "nocs-oracle",
                                             ("--noise", "0.02", "--outliers", "0.2"))))
    monkeypatch.setattr(boards, "EXTRA_SYNTH_ARGS", ("--categories", "mug"))
    runs = [boards.regenerate(tmp_path / f"run{i}") for i in (1, 2)]
    assert [n for n, _ in runs[0]] == [n for n, _ in runs[1]]
    for (_, a), (_, b) in zip(*runs):
        da, db = json.loads(a.read_text()), json.loads(b.read_text())
        assert da["metrics"] == db["metrics"]
        assert da["predictions_sha256"] == db["predictions_sha256"]
        assert da["metrics"]["mean"]["iou25"] is not None


@pytest.mark.parametrize("protocol", boards.PROTOCOLS)
def test_subset_boards_hold_their_methods_on_their_categories_only(protocol):
    """The boards of methods that cover some categories (the shipped RePoNet: bowl, mug): every
    row scored on a split of exactly those categories, so that the means are comparable."""
    for sub, synth_args, methods in boards.SUBSET_BOARDS:
        cats = set(synth_args[synth_args.index("--categories") + 1:])
        board = load_board(BOARDS / sub / f"{boards.DATASET}-{protocol}.json")
        assert [e["method"] for e in board["entries"]] == [m[0] for m in methods]
        for e in board["entries"]:
            assert set(e["scores"]) == cats | {"mean"}, (sub, e["method"])
            assert e["date"] == boards.RECORD_DATE and e["hash_of"] == "predictions"
        oracle = next(e for e in board["entries"] if e["method"] == "nocs-oracle")
        assert oracle["scores"]["mean"]["iou50"] == 100.0
