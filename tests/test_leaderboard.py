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


# ---------------------------------------------------------------------------------------------
# The data split: recorded on the board, checked before any number

SYNTH_CMD = ("posebench synth OUT --seed 0 --videos 1 --frames 3 --categories bottle bowl camera "
             "laptop mug")
DEMO_CMD = ("posebench synth OUT --seed 0 --videos 2 --frames 4 --categories bottle bowl camera "
            "laptop mug")


def _data(command=SYNTH_CMD, frames=15, frames_sha="b" * 64, gt_sha="a" * 64, synthetic=True):
    """A score file's ``data`` block (as ``posebench score`` writes it)."""
    d = {"source": "synth" if synthetic else "wild6d", "scored_as": "wild6d",
         "synthetic": synthetic, "fingerprint_version": 2, "gt_sha256": "sha256:" + gt_sha,
         "frames_sha256": "sha256:" + frames_sha}
    if synthetic:
        d["synth"] = {"preset": "wild", "split": "test", "format_version": 1,
                      "generator": "posebench 0.1.0", "seed": 0, "frames": frames,
                      "command": command}
    return d


def on_split(tmp_path, src, name, edit=None, **data):
    """A copy of score file ``src`` scored on the split of ``_data(**data)`` (its ``data`` block
    and ``records`` fingerprints), then ``edit``."""
    def fn(d):
        d["data"] = _data(**data)
        d["records"] = {k: d["data"][k] for k in ("fingerprint_version", "gt_sha256",
                                                  "frames_sha256")}
        if edit:
            edit(d)
    return edited(tmp_path, src, name, fn)


@pytest.fixture
def split_board(tmp_path, capsys):
    """A board of A and B recorded on the synth split SYNTH_CMD."""
    path = tmp_path / "split-board.json"
    a, b = on_split(tmp_path, A, "sa.json"), on_split(tmp_path, B, "sb.json")
    code, out, _ = lb(capsys, "add", str(a), str(b), "--board", str(path))
    assert code == 0
    assert f"  split of {path}: synth data `{SYNTH_CMD}` (15 frames)" in out.splitlines()
    return path, a, b


def test_board_records_the_split(split_board):
    path, _, _ = split_board
    raw = json.loads(path.read_text())
    assert list(raw)[:4] == ["schema", "dataset", "protocol", "split"]
    assert raw["schema"] == "posebench-leaderboard/2"
    assert raw["split"] == {
        "source": "synth", "synthetic": True, "fingerprint_version": 2,
        "frames_sha256": "sha256:" + "b" * 64, "gt_sha256": "sha256:" + "a" * 64,
        "synth": {"command": SYNTH_CMD, "preset": "wild", "split": "test", "seed": 0,
                  "frames": 15, "format_version": 1, "generator": "posebench 0.1.0"}}


def test_another_split_is_one_line_per_board_not_a_regression(split_board, tmp_path, capsys):
    path, _, _ = split_board
    # the demo's split: other numbers everywhere, which would be dozens of FAIL lines
    def worse(d):
        for vals in d["metrics"].values():
            for k in vals:
                vals[k] = 1.0
    files = [on_split(tmp_path, src, f"demo-{i}.json", worse, command=DEMO_CMD, frames=40,
                      frames_sha="c" * 64, gt_sha="d" * 64) for i, src in enumerate((A, B))]
    code, out, _ = lb(capsys, "check", *map(str, files), "--board", str(path))
    assert code == 3
    assert [ln for ln in out.splitlines() if ln.startswith(("FAIL", "SPLIT", "leaderboard"))] == [
        f"SPLIT     {path}: another data split: the board was recorded on synth data "
        f"`{SYNTH_CMD}` (15 frames), {files[0]} and 1 more score file on synth data `{DEMO_CMD}` "
        "(40 frames); not compared (if that is the board's new split: `posebench leaderboard add "
        "--replace-split`)",
        "leaderboard check failed: 1 board on another data split (not compared)"]
    # --quiet: the same line
    code, quiet, _ = lb(capsys, "check", *map(str, files), "--board", str(path), "--quiet")
    assert code == 3 and quiet.splitlines()[0].startswith(f"SPLIT     {path}: another data split")
    # through the CLI process, exit code 3
    res = subprocess.run([sys.executable, "-m", "posebench", "leaderboard", "check",
                          *map(str, files), "--board", str(path), "--quiet"],
                         capture_output=True, text=True)
    assert res.returncode == 3 and res.stdout == quiet and res.stderr == ""


def test_same_command_other_frames_names_the_fingerprints(split_board, tmp_path, capsys):
    path, _, _ = split_board
    files = [on_split(tmp_path, src, f"f{i}.json", frames_sha="e" * 64)
             for i, src in enumerate((A, B))]
    code, out, _ = lb(capsys, "check", *map(str, files), "--board", str(path), "--quiet")
    assert code == 3
    split_line, summary = out.splitlines()
    assert "synth format 1, fingerprints v2: frames sha256:bbbbbbbbbbbb, GT sha256:aaaaaaaaaaaa" \
        in split_line
    assert "frames sha256:eeeeeeeeeeee" in split_line


def test_gt_differing_in_the_last_bits_is_a_note_and_compared(split_board, tmp_path, capsys):
    """The same synth command and frames, another GT fingerprint: synth output differs in the
    last bits across CPUs; compared normally (so a real drop still fails)."""
    path, _, _ = split_board
    a = on_split(tmp_path, A, "ga.json", gt_sha="a" * 63 + "0")
    b = on_split(tmp_path, B, "gb.json", gt_sha="a" * 63 + "0")
    code, out, _ = lb(capsys, "check", str(a), str(b), "--board", str(path))
    assert code == 0
    assert f"note      {path}: the GT fingerprint of {a} and 1 more score file differs from " \
        "the board's in the last bits (same synth command, same frames; synth floats differ " \
        "across CPUs): compared normally" in out.splitlines()
    assert "ok        Baseline-A" in out and "leaderboard check passed" in out

    def drop(d):
        d["metrics"]["mean"]["5deg2cm"] -= 0.5
    worse = on_split(tmp_path, B, "gw.json", drop, gt_sha="a" * 63 + "0")
    code, out, _ = lb(capsys, "check", str(a), str(worse), "--board", str(path))
    assert code == 1 and "FAIL      RePoNet-repro: mean/5deg2cm dropped" in out
    # another GT of real data (or of another synth command) is another split
    other = on_split(tmp_path, A, "gc.json", gt_sha="a" * 63 + "0", command=DEMO_CMD)
    code, out, _ = lb(capsys, "check", str(other), str(b), "--board", str(path))
    assert code == 3 and "SPLIT" in out and "FAIL" not in out


def test_synthetic_against_real_is_one_line(tmp_path, capsys):
    board = tmp_path / "real.json"
    real = [on_split(tmp_path, src, f"r{i}.json", synthetic=False)
            for i, src in enumerate((A, B))]
    assert lb(capsys, "add", *map(str, real), "--board", str(board))[0] == 0
    synth = [on_split(tmp_path, src, f"s{i}.json") for i, src in enumerate((A, B))]
    code, out, _ = lb(capsys, "check", *map(str, synth), "--board", str(board), "--quiet")
    assert code == 3
    assert out.splitlines() == [
        f"SPLIT     {board}: another data split: the board was recorded on wild6d data "
        "(fingerprints v2: frames sha256:bbbbbbbbbbbb, GT sha256:aaaaaaaaaaaa), "
        f"{synth[0]} and 1 more score file on synth data `{SYNTH_CMD}` (15 frames); synthetic "
        "and real data are never compared; not compared (if that is the board's new split: "
        "`posebench leaderboard add --replace-split`)",
        "leaderboard check failed: 1 board on another data split (not compared)"]
    # and the reverse
    sboard = tmp_path / "synth.json"
    assert lb(capsys, "add", *map(str, synth), "--board", str(sboard))[0] == 0
    code, out, _ = lb(capsys, "check", *map(str, real), "--board", str(sboard), "--quiet")
    assert code == 3 and out.count("SPLIT") == 1 and "never compared" in out


def test_split_and_regression_together_exit_1(split_board, tmp_path, capsys):
    """Two boards: one on another split, one with a regression: both reported, exit 1."""
    path, a, b = split_board
    fixed = on_split(tmp_path, FIXED, "fixed.json")
    fixed_board = tmp_path / "fixed-board.json"
    assert lb(capsys, "add", str(fixed), "--board", str(fixed_board))[0] == 0
    boards_dir = tmp_path / "boards"
    boards_dir.mkdir()
    os.replace(path, boards_dir / "wild6d-exact.json")
    os.replace(fixed_board, boards_dir / "wild6d-nocs-fixed.json")

    def drop(d):
        d["metrics"]["mean"]["iou50"] -= 1
    other = [on_split(tmp_path, src, f"o{i}.json", command=DEMO_CMD, frames_sha="c" * 64)
             for i, src in enumerate((A, B))]
    worse = on_split(tmp_path, FIXED, "fw.json", drop)
    code, out, _ = lb(capsys, "check", *map(str, other), str(worse), "--boards-dir",
                      str(boards_dir), "--quiet")
    assert code == 1
    assert out.splitlines()[-1] == ("leaderboard check failed: 1 problem; 1 board on another "
                                    "data split (not compared)")


def test_score_file_without_a_split_is_compared_with_a_note(split_board, capsys):
    path, _, _ = split_board
    code, out, _ = lb(capsys, "check", str(A), str(B), "--board", str(path))
    assert code == 0
    assert f"note      {path}: {A} and 1 more score file record no data split (scored before " \
        "posebench recorded it); compared without the split check" in out.splitlines()


def test_add_refuses_another_split_unless_replace_split(split_board, tmp_path, capsys):
    path, a, b = split_board
    before = path.read_bytes()
    other = on_split(tmp_path, A, "oa.json", command=DEMO_CMD, frames=40, frames_sha="c" * 64)
    code, out, err = lb(capsys, "add", str(other), "--board", str(path))
    assert code == 2 and out == ""
    assert err == (f"posebench: error: {other}, field 'data': was scored on synth data "
                   f"`{DEMO_CMD}` (40 frames); the board's split is synth data `{SYNTH_CMD}` (15 "
                   "frames): one board holds one split (use another --board, or --replace-split "
                   "to make this the board's split and remove the entries not given)\n")
    # the same command with other frames: the fingerprints named
    frames = on_split(tmp_path, A, "fa.json", frames_sha="c" * 64)
    code, _, err = lb(capsys, "add", str(frames), "--board", str(path))
    assert code == 2 and "(15 frames; synth format 1, fingerprints v2: frames " \
        "sha256:cccccccccccc, GT sha256:aaaaaaaaaaaa); the board's split is" in err
    # a score file that records no split cannot join a board that records one
    code, _, err = lb(capsys, "add", str(A), "--board", str(path))
    assert code == 2 and "records no data split" in err and err.count("\n") == 1
    assert path.read_bytes() == before
    # a GT differing in the last bits joins; the board keeps its record
    bits = on_split(tmp_path, A, "ba.json", gt_sha="a" * 63 + "1")
    code, out, _ = lb(capsys, "add", str(bits), "--board", str(path))
    assert code == 0 and "last bits" in out
    assert load_board(path)["split"]["gt_sha256"] == "sha256:" + "a" * 64
    # --replace-split onto the same split removes nothing
    code, out, _ = lb(capsys, "add", str(a), "--board", str(path), "--replace-split")
    assert code == 0 and "removed" not in out and len(load_board(path)["entries"]) == 2
    # --replace-split: the new split, the entries not given removed (and said so)
    code, out, _ = lb(capsys, "add", str(other), "--board", str(path), "--replace-split")
    assert code == 0
    assert f"removed 'RePoNet-repro' from {path} (recorded on the board's previous split)" in out
    board = load_board(path)
    assert [e["method"] for e in board["entries"]] == ["Baseline-A"]
    assert board["split"]["synth"]["command"] == DEMO_CMD


def test_add_refuses_score_files_of_two_splits_for_one_new_board(tmp_path, capsys):
    a = on_split(tmp_path, A, "a.json")
    b = on_split(tmp_path, B, "b.json", command=DEMO_CMD, frames_sha="c" * 64)
    code, _, err = lb(capsys, "add", str(a), str(b), "--board", str(tmp_path / "n.json"))
    assert code == 2 and err.startswith(f"posebench: error: {b}, field 'data': was scored on")
    assert not (tmp_path / "n.json").exists()


def _as_v1(path):
    raw = json.loads(path.read_text())
    raw["schema"] = "posebench-leaderboard/1"
    del raw["split"]
    path.write_text(json.dumps(raw, indent=2))


def test_schema_1_board_is_read_and_upgraded_by_add(split_board, tmp_path, capsys):
    path, a, b = split_board
    _as_v1(path)
    code, out, _ = lb(capsys, "check", str(a), str(b), "--board", str(path))
    assert code == 0 and "leaderboard check passed" in out
    assert f"note      {path}: the board does not record its split (schema " \
        "posebench-leaderboard/1); compared as before (`posebench leaderboard add` of every " \
        "entry's score file records it)" in out.splitlines()
    # compared as before: a drop still fails, another split is not known
    other = on_split(tmp_path, A, "oa.json", lambda d: d["metrics"]["mean"].update(iou50=0.0),
                     command=DEMO_CMD)
    code, out, _ = lb(capsys, "check", str(other), str(b), "--board", str(path), "--quiet")
    assert code == 1 and "FAIL      Baseline-A: mean/iou50 dropped" in out
    # add of one entry: schema /2, split still unknown (the other entry was recorded without)
    code, out, _ = lb(capsys, "add", str(a), "--board", str(path))
    assert code == 0 and "the board records no split: its entries RePoNet-repro" in out
    raw = json.loads(path.read_text())
    assert raw["schema"] == "posebench-leaderboard/2" and raw["split"] is None
    # add of every entry: the split is recorded
    code, out, _ = lb(capsys, "add", str(a), str(b), "--board", str(path))
    assert code == 0 and f"  split of {path}: synth data `{SYNTH_CMD}` (15 frames)" in out
    assert load_board(path)["split"]["synth"]["command"] == SYNTH_CMD


@pytest.mark.parametrize("split,field", [
    ('"x"', "split"), ('{"synthetic": true}', "split.source"),
    ('{"source": "synth", "synthetic": "yes"}', "split.synthetic"),
    ('{"source": "synth", "synthetic": true, "fingerprint_version": "2"}',
     "split.fingerprint_version"),
    ('{"source": "synth", "synthetic": true, "synth": {"seed": 0}}', "split.synth"),
    (None, "split"),
])
def test_malformed_split(tmp_path, capsys, split, field):
    p = tmp_path / "b.json"
    text = '{"schema": "posebench-leaderboard/2", "dataset": "wild6d", "protocol": "exact", '
    if split is not None:
        text += f'"split": {split}, '
    p.write_text(text + '"tracked_metrics": ["iou50"], "entries": []}')
    with pytest.raises(PosebenchError) as err:
        load_board(p)
    assert err.value.field == field
    code, _, errtext = lb(capsys, "check", str(A), "--board", str(p))
    assert code == 2 and errtext.count("\n") == 1 and f"field '{field}'" in errtext


# ---------------------------------------------------------------------------------------------
# check --method, and score files made from no predictions

def test_method_checks_only_that_method(split_board, tmp_path, capsys):
    path, a, b = split_board

    def drop(d):
        d["metrics"]["mean"]["iou50"] -= 3
    worse_b = on_split(tmp_path, B, "wb.json", drop)
    # one method of a two-method board, the other's score file absent: passes
    code, out, _ = lb(capsys, "check", str(a), "--board", str(path), "--method", "Baseline-A")
    assert code == 0 and "leaderboard check passed" in out
    assert f"{path} (wild6d, exact): 2 entries (1 checked: --method), tolerance 0.1" in out
    assert "RePoNet-repro" not in out
    # given, but not asked for: not compared, and counted
    code, out, _ = lb(capsys, "check", str(a), str(worse_b), "--board", str(path), "--method",
                      "Baseline-A")
    assert code == 0 and "FAIL" not in out
    assert out.splitlines()[0] == "note: 1 score file of other methods not checked " \
                                  "(--method Baseline-A)"
    # repeatable; the asked method without a score file is missing
    code, out, _ = lb(capsys, "check", str(a), str(worse_b), "--board", str(path), "--method",
                      "Baseline-A", "--method", "RePoNet-repro", "--quiet")
    assert code == 1 and out.splitlines()[0].startswith("FAIL      RePoNet-repro: mean/iou50 "
                                                        "dropped")
    code, out, _ = lb(capsys, "check", str(a), "--board", str(path), "--method", "RePoNet-repro",
                      "--quiet")
    assert code == 1 and out.splitlines() == [
        "FAIL      RePoNet-repro: on the board but in none of the score files given",
        "leaderboard check failed: 1 problem"]


def test_unknown_method_is_one_line_with_a_suggestion(split_board, capsys):
    path, a, b = split_board
    code, out, err = lb(capsys, "check", str(a), str(b), "--board", str(path), "--method",
                        "reponet-repro")
    assert code == 2 and out == ""
    assert err == (f"posebench: error: --method 'reponet-repro' is not on the board {path} (its "
                   "methods: Baseline-A, RePoNet-repro) nor in the score files; did you mean "
                   "'RePoNet-repro'?\n")
    code, _, err = lb(capsys, "check", str(a), "--board", str(path), "--method", "zzz")
    assert code == 2 and err.endswith("nor in the score files\n")


def _no_predictions(d):
    d["counts"] = {"frames": 100, "gt": {"total": 100}, "pred": {"total": 0},
                   "input": {"files_read": 0, "pred_rows_read": 0, "predictions": 0}}
    for vals in d["metrics"].values():
        for k in vals:
            vals[k] = 0.0


def test_score_file_of_no_predictions_fails_with_one_line(split_board, tmp_path, capsys):
    path, a, b = split_board
    empty = on_split(tmp_path, B, "empty.json", _no_predictions)
    code, out, _ = lb(capsys, "check", str(a), str(empty), "--board", str(path), "--quiet")
    assert code == 1
    assert out.splitlines() == [
        f"FAIL      RePoNet-repro: {empty} scored no prediction for its 100 evaluation frames: "
        "no prediction file was read (an empty folder?); nothing compared",
        "leaderboard check failed: 1 problem"]
    # predictions read but none scored (all ignored) say so
    def ignored(d):
        _no_predictions(d)
        d["counts"]["input"].update(files_read=1, pred_rows_read=12,
                                    pred_ignored_unknown_frame=12)
    code, out, _ = lb(capsys, "check", str(a), str(on_split(tmp_path, B, "ig.json", ignored)),
                      "--board", str(path), "--quiet")
    assert code == 1 and ("scored no prediction for its 100 evaluation frames: all 12 "
                          "predictions read were ignored (not on an evaluation frame, or of a "
                          "category not scored); nothing compared") in out
    # and add refuses to record it
    code, _, err = lb(capsys, "add", str(empty), "--board", str(path))
    assert code == 2 and err == (f"posebench: error: {empty}, field 'counts': scored no "
                                 "prediction for its 100 evaluation frames: no prediction file "
                                 "was read (an empty folder?); not recorded\n")


# ---------------------------------------------------------------------------------------------
# --name, repeated (leaderboard and table)

def test_name_is_repeated_one_per_score_file(tmp_path, capsys):
    board = tmp_path / "n.json"
    code, out, _ = lb(capsys, "add", str(A), str(B), "--name", "one", "--name", "two",
                      "--board", str(board))
    assert code == 0 and [e["method"] for e in load_board(board)["entries"]] == ["one", "two"]
    code, out, _ = lb(capsys, "check", str(A), str(B), "--name", "one", "--name", "two",
                      "--board", str(board))
    assert code == 0 and "ok        one" in out and "ok        two" in out
    assert main(["table", str(A), str(B), "--name", "one", "--name", "two"]) == 0
    out = capsys.readouterr().out
    assert "| one |" in out and "| two |" in out


@pytest.mark.parametrize("cmd", [["leaderboard", "add"], ["leaderboard", "check"], ["table"]])
def test_name_with_several_values_says_to_repeat_it(tmp_path, cmd):
    def run(*args):
        return subprocess.run([sys.executable, "-m", "posebench", *cmd, str(A), str(B), *args,
                               "--board" if cmd[0] == "leaderboard" else "--format",
                               str(tmp_path / "b.json") if cmd[0] == "leaderboard" else "csv"],
                              capture_output=True, text=True)
    res = run("--name", "one", "two")
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr == ("posebench: error: unrecognized arguments: two (--name takes one name: "
                          "give one --name per score file, repeated, in file order: --name one "
                          "--name two); see `posebench --help`\n")
    res = run("--name=one", "two")
    assert res.returncode == 2 and "(--name takes one name: give one --name per score file, " \
        "repeated, in file order: --name one --name two)" in res.stderr
    res = subprocess.run([sys.executable, "-m", "posebench", *cmd, str(A), "--name", "one",
                          str(B)], capture_output=True, text=True)
    assert res.returncode == 2
    assert res.stderr == (f"posebench: error: unrecognized arguments: {B} (--name takes one name: "
                          "give the score files first, then one --name per score file, repeated, "
                          "in file order); see `posebench --help`\n")
    res = run("--name", "one,two")
    assert res.returncode == 2
    assert res.stderr == ("posebench: error: 1 --name value for 2 score files; give one --name "
                          "per score file, repeated, in file order (--name one --name two, not "
                          "--name one,two)\n")
    res = run("--name", "one", "--name", "two", "--name", "three")
    assert res.returncode == 2
    assert res.stderr == ("posebench: error: 3 --name values for 2 score files; give one --name "
                          "per score file, repeated, in file order (--name A --name B)\n")


def test_every_leaderboard_option_has_help():
    from posebench.cli import build_parser

    parser = build_parser()
    lb_parser = parser._subparsers._group_actions[0].choices["leaderboard"]
    actions = lb_parser._subparsers._group_actions[0].choices
    assert set(actions) == {"add", "check", "show"}
    for name, sub in actions.items():
        for action in sub._actions:
            if action.dest != "help":
                assert action.help, f"leaderboard {name} {action.option_strings or action.dest}"
