"""Leaderboards: add/check through the CLI, the regression rule, and atomic writes.

The check must fail (exit 1, naming method and metric) on a regression beyond the tolerance and
when an entry disappears, and pass otherwise; an interrupted write (an exception, or the process
killed mid-write) must leave the old board intact.
"""
from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
from datetime import datetime
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from posebench.cli import main
from posebench.errors import PosebenchError
from posebench.leaderboard import (atomic_write_text, check, default_board_path, load_board,
                                   make_entry, new_board, predictions_hash, save_board)
from posebench.tables import ScoreFile, load_scores

SCORES = Path(__file__).resolve().parent / "data" / "tables" / "scores"
A = SCORES / "wild6d-exact-baseline-a.json"
B = SCORES / "wild6d-exact-reponet.json"
FIXED = SCORES / "wild6d-nocs-fixed-reponet.json"
REPO = Path(__file__).resolve().parents[1]


def lb(capsys, *argv):
    code = main(["leaderboard", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def edited(tmp_path, src, name, fn):
    d = json.loads(Path(src).read_text())
    fn(d)
    p = tmp_path / name
    p.write_text(json.dumps(d))
    return p


@pytest.fixture
def board(tmp_path, capsys):
    path = tmp_path / "board.json"
    code, out, _ = lb(capsys, "add", str(A), str(B), "--board", str(path))
    assert code == 0 and "added 'Baseline-A'" in out and "added 'RePoNet-repro'" in out
    return path


def test_check_passes_on_the_same_scores(board, capsys):
    code, out, _ = lb(capsys, "check", str(A), str(B), "--board", str(board))
    assert code == 0 and "passed" in out and "FAIL" not in out


def test_regression_fails_naming_method_and_metric(board, tmp_path, capsys):
    def drop(d):
        d["metrics"]["mean"]["5deg2cm"] -= 0.5
    worse = edited(tmp_path, B, "worse.json", drop)
    code, out, _ = lb(capsys, "check", str(A), str(worse), "--board", str(board))
    assert code == 1
    fails = [ln for ln in out.splitlines() if ln.startswith("FAIL")]
    assert len(fails) == 1
    assert "RePoNet-repro" in fails[0] and "mean/5deg2cm" in fails[0] and "-0.50" in fails[0]
    # a looser tolerance lets it through
    code, _, _ = lb(capsys, "check", str(A), str(worse), "--board", str(board),
                    "--tolerance", "0.6")
    assert code == 0


def test_per_category_regression_and_vanished_value(board, tmp_path, capsys):
    def edit(d):
        d["metrics"]["camera"]["iou50"] -= 3.0
        d["metrics"]["bowl"]["10deg5cm"] = None
    p = edited(tmp_path, A, "a2.json", edit)
    code, out, _ = lb(capsys, "check", str(p), str(B), "--board", str(board), "--quiet")
    assert code == 1
    assert "Baseline-A: camera/iou50 dropped" in out
    assert "Baseline-A: bowl/10deg5cm was" in out and "has none" in out
    assert "RePoNet-repro" not in out  # --quiet prints only problems


def test_missing_entry_fails(board, capsys):
    code, out, _ = lb(capsys, "check", str(A), "--board", str(board))
    assert code == 1
    assert any(ln.startswith("FAIL") and "RePoNet-repro" in ln and "none of the score files"
               in ln for ln in out.splitlines())


def test_improvement_and_new_method_pass(board, tmp_path, capsys):
    def better(d):
        d["metrics"]["mean"]["iou50"] += 5
    def renamed(d):
        d["meta"]["method"] = "Newcomer"
    code, out, _ = lb(capsys, "check", str(edited(tmp_path, A, "a.json", better)), str(B),
                      str(edited(tmp_path, A, "n.json", renamed)), "--board", str(board))
    assert code == 0
    assert "improved" in out and "mean/iou50 rose" in out
    assert "new       Newcomer" in out


def test_protocol_version_change_fails(board, tmp_path, capsys):
    def bump(d):
        d["protocol_version"] = "2"
    code, out, _ = lb(capsys, "check", str(edited(tmp_path, A, "a.json", bump)), str(B),
                      "--board", str(board))
    assert code == 1 and "Baseline-A" in out and "version 2" in out


def test_board_of_another_protocol_is_bad_input(board, capsys):
    code, out, err = lb(capsys, "check", str(FIXED), "--board", str(board))
    assert code == 2 and "nocs-fixed" in err and err.count("\n") == 1


def test_add_replaces_and_reports_changes(board, tmp_path, capsys):
    def better(d):
        d["metrics"]["mean"]["iou50"] += 1.25
    code, out, _ = lb(capsys, "add", str(edited(tmp_path, A, "a.json", better)), "--board",
                      str(board), "--date", "2024-01-02")
    assert code == 0 and "replaced 'Baseline-A'" in out and "mean/iou50 rose" in out
    data = load_board(board)
    assert [e["method"] for e in data["entries"]] == ["Baseline-A", "RePoNet-repro"]
    a = data["entries"][0]
    assert a["date"] == "2024-01-02"
    assert a["scores"]["mean"]["iou50"] == pytest.approx(
        json.loads(A.read_text())["metrics"]["mean"]["iou50"] + 1.25)


def test_entry_fields(board):
    data = load_board(board)
    assert data["dataset"] == "wild6d" and data["protocol"] == "exact"
    e = data["entries"][1]
    src = json.loads(B.read_text())
    assert e["method"] == "RePoNet-repro"
    assert e["scores"] == src["metrics"]  # unrounded, every category, nulls kept
    assert e["posebench_version"] == "0.1.0" and e["protocol_version"] == "1"
    assert datetime.fromisoformat(e["date"]).tzinfo is not None
    assert e["hash_of"] == "score-metrics"
    canon = json.dumps(src["metrics"], sort_keys=True, separators=(",", ":"))
    assert e["predictions_hash"] == "sha256:" + hashlib.sha256(canon.encode()).hexdigest()


def test_prediction_hash_is_used_when_the_score_file_has_one(tmp_path):
    def add_hash(d):
        d["predictions_sha256"] = "sha256:" + "ab" * 32
    s = load_scores(edited(tmp_path, A, "h.json", add_hash))
    assert predictions_hash(s) == ("sha256:" + "ab" * 32, "predictions")
    # the metrics hash ignores key order and formatting but not values
    s1 = load_scores(A)
    s2 = load_scores(edited(tmp_path, A, "r.json", lambda d: d["metrics"].update(
        {"mean": dict(reversed(list(d["metrics"]["mean"].items())))})))
    s3 = load_scores(edited(tmp_path, A, "v.json", lambda d: d["metrics"]["mug"].update(
        {"iou25": d["metrics"]["mug"]["iou25"] + 1e-9})))
    assert predictions_hash(s1) == predictions_hash(s2) != predictions_hash(s3)


def test_default_board_is_per_dataset_and_protocol(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, _, _ = lb(capsys, "add", str(A), str(FIXED))
    assert code == 0
    assert sorted(p.name for p in (tmp_path / "results" / "leaderboards").iterdir()
                  if not p.name.startswith(".")) == \
        ["wild6d-exact.json", "wild6d-nocs-fixed.json"]
    assert default_board_path("wild6d", "exact") == Path("results/leaderboards/wild6d-exact.json")
    code, out, _ = lb(capsys, "check", str(A), str(FIXED))
    assert code == 0 and out.count("passed") == 1
    code, _, err = lb(capsys, "check", str(B))  # RePoNet-repro exact: no board entry, but
    assert code == 1  # Baseline-A is on that board and has no score file


def test_check_without_a_board(tmp_path, capsys):
    code, _, err = lb(capsys, "check", str(A), "--board", str(tmp_path / "none.json"))
    assert code == 2 and "leaderboard add" in err


@pytest.mark.parametrize("content,field", [
    ("{", None), ('{"schema": "other"}', "schema"),
    ('{"schema": "posebench-leaderboard/1", "dataset": "wild6d", "protocol": "exact", '
     '"tracked_metrics": ["iou50"], "entries": [{"method": "x", "scores": {"mean": '
     '{"iou50": "high"}}}]}', "scores.mean.iou50"),
    ('{"schema": "posebench-leaderboard/1", "dataset": "wild6d", "protocol": "exact", '
     '"tracked_metrics": [], "entries": []}', "tracked_metrics"),
])
def test_malformed_board(tmp_path, capsys, content, field):
    p = tmp_path / "b.json"
    p.write_text(content)
    with pytest.raises(PosebenchError) as err:
        load_board(p)
    assert err.value.field == field
    code, _, errtext = lb(capsys, "check", str(A), "--board", str(p))
    assert code == 2 and errtext.count("\n") == 1


def test_show(board, capsys):
    code, out, _ = lb(capsys, "show", "--board", str(board))
    assert code == 0 and "| Baseline-A |" in out and "| RePoNet-repro |" in out


# ---------------------------------------------------------------------------------------------
# The rule, as a property: fail iff old - new > tolerance (beyond float noise)

def _scores(value, method="m", version="1"):
    return ScoreFile(path=Path(f"{method}.json"), method=method, dataset="d", protocol="exact",
                  protocol_version=version, posebench_version="0.1.0",
                  metrics={"mean": {"iou50": value}}, raw={"metrics": {"mean": {"iou50": value}}})


@settings(max_examples=200, deadline=None)
@given(st.floats(0, 100), st.floats(0, 100), st.floats(0, 5))
def test_regression_rule(old, new, tol):
    board = new_board("d", "exact", ["iou50"])
    board["entries"].append(make_entry(_scores(old), date="2024-01-01"))
    findings = check(board, [_scores(new)], tol)
    failed = [f for f in findings if f.failed]
    if old - new > tol + 1e-9:
        assert [(f.kind, f.metric) for f in failed] == [("regression", "mean/iou50")]
    elif old - new <= tol:
        assert failed == []


def test_drop_of_exactly_the_tolerance_passes():
    board = new_board("d", "exact", ["iou50"])
    board["entries"].append(make_entry(_scores(40.0), date="2024-01-01"))
    assert not any(f.failed for f in check(board, [_scores(39.9)], 0.1))
    assert any(f.failed for f in check(board, [_scores(39.89)], 0.1))
    with pytest.raises(PosebenchError, match="tolerance"):
        check(board, [_scores(40.0)], -1)
    with pytest.raises(PosebenchError, match="given twice"):
        check(board, [_scores(40.0), _scores(41.0)], 0.1)


# ---------------------------------------------------------------------------------------------
# Atomic writes

def _leftovers(folder: Path):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_failed_replace_leaves_old_file(tmp_path, monkeypatch):
    path = tmp_path / "board.json"
    path.write_text("OLD CONTENT\n")

    def boom(src, dst):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        atomic_write_text(path, "NEW CONTENT\n" * 1000)
    assert path.read_text() == "OLD CONTENT\n"
    assert _leftovers(tmp_path) == []


def test_interrupt_during_write_leaves_old_file(tmp_path, monkeypatch):
    path = tmp_path / "board.json"
    save_board(new_board("wild6d", "exact"), path)
    before = path.read_bytes()

    def interrupted(fd):
        raise KeyboardInterrupt
    monkeypatch.setattr(os, "fsync", interrupted)
    board = new_board("wild6d", "exact")
    board["entries"].append(make_entry(load_scores(A)))
    with pytest.raises(KeyboardInterrupt):
        save_board(board, path)
    assert path.read_bytes() == before
    assert _leftovers(tmp_path) == []


def test_killed_process_leaves_old_file(tmp_path):
    """A child process is SIGKILLed while half of the new board is on disk (blocked in fsync):
    the board still holds the old, complete JSON."""
    path = tmp_path / "board.json"
    old = new_board("wild6d", "exact")
    old["entries"].append(make_entry(load_scores(A), date="2024-01-01"))
    save_board(old, path)
    before = path.read_bytes()
    child = textwrap.dedent(f"""
        import os, time
        from posebench import leaderboard as L
        from posebench.tables import load_scores
        def stuck(fd):
            os.write(1, b"writing\\n")
            time.sleep(60)
        os.fsync = stuck
        board = L.load_board({str(path)!r})
        board["entries"].append(L.make_entry(load_scores({str(B)!r})))
        L.save_board(board, {str(path)!r})
    """)
    proc = subprocess.Popen([sys.executable, "-c", child], stdout=subprocess.PIPE)
    try:
        assert proc.stdout.readline() == b"writing\n"
        tmp = _leftovers(tmp_path)
        assert len(tmp) == 1 and (tmp_path / tmp[0]).stat().st_size > 0  # new data on disk
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert path.read_bytes() == before
    assert [e["method"] for e in load_board(path)["entries"]] == ["Baseline-A"]
    # and the next write succeeds
    board = load_board(path)
    board["entries"].append(make_entry(load_scores(B)))
    save_board(board, path)
    assert len(load_board(path)["entries"]) == 2


def test_write_keeps_permissions(tmp_path):
    path = tmp_path / "board.json"
    path.write_text("x")
    os.chmod(path, 0o640)
    atomic_write_text(path, "y")
    assert path.read_text() == "y" and (path.stat().st_mode & 0o777) == 0o640
