"""``posebench score`` end to end, as a user runs it (a separate process: imports, finding and
unpickling the files, scoring, the JSON report), on a REAL275-sized input.

Run (from the repository root): ``.venv/bin/python -m benchmarks.bench_score_cli [--repeat 3]
[--subset 40] [--skip-exact] [--keep DIR]``

Input (``posebench.testing.workloads.real275_like_results``, seeded): 2754 NOCS-style
``results_test_scene_<k>_<iiii>.pkl`` files (about 8,000 GT objects, 10,000 predictions),
written to a temporary folder. Timed: ``python -m posebench score DIR --dataset real275
--format nocs-pkl --protocol P --quiet --out report.json`` for ``nocs``, ``nocs-fixed`` and
``exact``; wall time (best of ``--repeat``) and the process's peak resident memory.

Targets: ``nocs`` and ``nocs-fixed`` <= 1.0 s and >= 150x the literal re-implementation of the
SPD / NOCS evaluator (``tests/test_scoring_reference.py``: ``legacy_compute_map``, per image,
timed in this run on ``--subset`` images and extrapolated linearly), ``exact`` <= 2.0 s, peak
memory <= 1 GB. The ``nocs`` report's APs are checked against the reference on the subset.
Exits 1 if a target is missed.
"""
from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from posebench.datasets.ids import legacy_result_name
from posebench.testing.workloads import real275_like_results

TARGET_S = {"nocs": 1.0, "nocs-fixed": 1.0, "exact": 2.0}
TARGET_RATIO = 150.0
TARGET_MEM_MB = 1024.0


def write_input(folder: Path):
    """The 2754 per-image pickles; returns the results dicts and frame ids."""
    results, frames = real275_like_results()
    for d, f in zip(results, frames):
        (folder / legacy_result_name("real275", f)).write_bytes(pickle.dumps(d))
    return results, frames


def run_cli(folder: Path, protocol: str, out: Path):
    """``(seconds, peak RSS MiB)`` of one ``posebench score`` process."""
    cmd = [sys.executable, "-m", "posebench", "score", str(folder), "--dataset", "real275",
           "--format", "nocs-pkl", "--protocol", protocol, "--quiet", "--out", str(out),
           "--force"]
    return timed_process(cmd, f"posebench score ({protocol})")


def timed_process(cmd: list, what: str) -> tuple[float, float]:
    """Run ``cmd``; ``(wall seconds, peak RSS MiB)`` of that process (``wait4``); a failure
    exits with its stderr."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    secs = time.perf_counter() - t0
    err = proc.stderr.read().decode()
    proc.stderr.close()
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{what} failed: {err.strip()[-2000:]}")
    return secs, usage.ru_maxrss / 1024.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per protocol (best kept)")
    ap.add_argument("--subset", type=int, default=40, help="images for the literal reference")
    ap.add_argument("--skip-exact", action="store_true")
    ap.add_argument("--keep", metavar="DIR", default=None,
                    help="write the input and the reports here (kept) instead of a temp folder")
    args = ap.parse_args(argv)
    from tests.test_scoring_reference import legacy_compute_map

    with tempfile.TemporaryDirectory() as tmp:
        base = Path(args.keep) if args.keep else Path(tmp)
        folder = base / "real275_results"
        folder.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        results, frames = write_input(folder)
        n_gt = sum(len(r["gt_class_ids"]) for r in results)
        n_pred = sum(len(r["pred_class_ids"]) for r in results)
        print(f"input: {len(results)} pickles, {n_gt} GT objects, {n_pred} predictions "
              f"(written in {time.perf_counter() - t0:.1f} s)")
        protocols = ["nocs", "nocs-fixed"] + ([] if args.skip_exact else ["exact"])
        figures, ok = {}, True
        for name in protocols:
            runs = [run_cli(folder, name, base / f"report_{name}.json")
                    for _ in range(args.repeat)]
            secs = min(r[0] for r in runs)
            mem = max(r[1] for r in runs)
            figures[name] = secs
            met = secs <= TARGET_S[name] and mem <= TARGET_MEM_MB
            ok &= met
            print(f"posebench score --protocol {name:10s}: {secs:6.2f} s (target <= "
                  f"{TARGET_S[name]:g} s), peak memory {mem:6.0f} MiB (target <= "
                  f"{TARGET_MEM_MB:.0f}): {'OK' if met else 'MISSED'}")
        # the literal reference on a subset, extrapolated (its cost is per image)
        sub = results[:args.subset]
        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            ref = legacy_compute_map(sub, axis=0)
            best = min(best, time.perf_counter() - t0)
        ext = best * len(results) / len(sub)
        for name in ("nocs", "nocs-fixed"):
            ratio = ext / figures[name]
            ok &= ratio >= TARGET_RATIO
            print(f"ratio {name:10s}: {ratio:6.0f}x the literal reference ({best:.2f} s for "
                  f"{len(sub)} images -> {ext:.0f} s for {len(results)}; target >= "
                  f"{TARGET_RATIO:g}x)")
        # the fast numbers on the subset equal the reference's
        sub_dir = base / "subset"
        sub_dir.mkdir(exist_ok=True)
        for d, f in zip(sub, frames):
            (sub_dir / legacy_result_name("real275", f)).write_bytes(pickle.dumps(d))
        run_cli(sub_dir, "nocs", base / "report_subset.json")
        rep = json.loads((base / "report_subset.json").read_text())
        cats = rep["categories"]
        got = np.array([[rep["metrics"][c][k] if rep["metrics"][c][k] is not None else np.nan
                         for k in ("iou25", "iou50", "iou75")] for c in cats])
        want = 100 * ref["iou_aps"][:-1][:, [25, 50, 75]]
        diff = float(np.nanmax(np.abs(got - want)))
        ok &= diff <= 1e-9
        print(f"nocs report on {len(sub)} images vs the literal reference: max |dAP| = "
              f"{diff:.1e} % (IoU 25/50/75, per category; target <= 1e-9)")
    print("PASS" if ok else "FAIL: a target was missed")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
