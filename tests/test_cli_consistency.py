"""Consistency of the command line, through the real CLI: case-insensitive --dataset and
--protocol, `table --columns` errors listing the valid keys, `reponet --version`, the
predictions' `time` column in score files and tables, the size of a REAL275-size score file."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest


def _run(*args, cwd=None):
    env = dict(os.environ, POSEBENCH_PROGRESS_SECONDS="1000")
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True,
                          cwd=cwd, env=env)


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    """A tiny synth split, nocs-oracle predictions (with their `time` column), two score
    files: lower-case and upper-case --dataset/--protocol."""
    d = tmp_path_factory.mktemp("consistency")
    r = _run("posebench", "synth", str(d / "data"), "--videos", "1", "--frames", "2",
             "--categories", "mug", "bowl", "--quiet")
    assert r.returncode == 0, r.stderr
    root = str(d / "data" / "test_set")
    r = _run("posebench", "baseline", "nocs-oracle", "--dataset", "synth", "--data-root", root,
             "--out", str(d / "preds"), "--quiet")
    assert r.returncode == 0, r.stderr
    outs = []
    for ds, proto, name in (("synth", "nocs-fixed", "lower.json"),
                            ("SYNTH", "NOCS-Fixed", "upper.json")):
        r = _run("posebench", "score", str(d / "preds"), "--dataset", ds, "--data-root", root,
                 "--protocol", proto, "--out", str(d / name), "--quiet", "--jobs", "1")
        assert r.returncode == 0, r.stderr
        outs.append(d / name)
    return d, outs


def test_dataset_and_protocol_are_case_insensitive_alike(scored):
    _, (lower, upper) = scored
    a, b = json.loads(lower.read_text()), json.loads(upper.read_text())
    assert b["dataset"] == "synth" and b["protocol"] == "nocs-fixed"
    assert a["metrics"] == b["metrics"]
    r = _run("posebench", "score", "nowhere", "--dataset", "synth", "--protocol", "EXACTLY")
    assert r.returncode == 2 and "unknown protocol 'exactly'" in r.stderr.lower()


def test_time_column_median_and_total_in_the_score_file_and_the_table(scored):
    d, (lower, _) = scored
    timing = json.loads(lower.read_text())["timing"]
    # the oracle writes the seconds spent on each image on its row: recompute from the CSV
    import csv

    with open(d / "preds" / "predictions.csv", newline="") as fh:
        times = sorted(float(row["time"]) for row in csv.DictReader(fh))
    assert timing["images_timed"] == len(times) == 4 and timing["images_untimed"] == 0
    assert timing["total_s"] == pytest.approx(sum(times))
    assert timing["median_s"] == pytest.approx((times[1] + times[2]) / 2)
    r = _run("posebench", "table", str(lower), "--columns", "iou50,time,time_total",
             "--format", "csv")
    assert r.returncode == 0, r.stderr
    row = r.stdout.splitlines()[1].split(",")
    assert float(row[-2]) == pytest.approx(1000 * timing["median_s"], abs=0.06)
    assert float(row[-1]) == pytest.approx(timing["total_s"], abs=0.06)


def test_table_columns_error_lists_the_valid_keys(scored):
    _, (lower, _) = scored
    r = _run("posebench", "table", str(lower), "--columns", "iou50,5deg2xm")
    assert r.returncode == 2 and len(r.stderr.splitlines()) == 1
    assert r.stderr.startswith("posebench: error: field 'columns': unknown column '5deg2xm'; "
                               "did you mean '5deg2cm'? (known: iou25, iou50,")
    assert "time" in r.stderr and "median_deg" in r.stderr


def test_reponet_version():
    from posebench import __version__

    r = _run("reponet.cli", "--version")
    assert r.returncode == 0 and r.stdout.strip() == f"reponet {__version__} (posebench " \
                                                     f"{__version__})"


def test_real275_size_score_file_stays_under_5_mb():
    """The benchmarks' REAL275-size workload (2754 images, ~10,000 predictions), scored under
    nocs-fixed with the per-prediction records, written as `posebench score --out` writes it."""
    from benchmarks.bench_score import make_real275_like
    from posebench.scoring import dumps, evaluate, to_json

    es, _ = make_real275_like(0)
    text = dumps(to_json(evaluate(es, "nocs-fixed", per_video=True), meta={"method": "x"}))
    assert "records" in text
    assert len(text.encode()) < 5_000_000
