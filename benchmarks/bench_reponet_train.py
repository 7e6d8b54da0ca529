"""Training throughput of ``reponet train``: the mechanics before the rotation fix (the first
reproduction's ``LEGACY_TRAIN_ARGS``: quaternion head, 6 + 2 split batches) against the current
defaults (6D head from the data's mean rotation, 8 labelled + 2 unlabelled rows, health checks),
syn and semi, in one run on the same generated data; and the current defaults on two processes
(``torchrun --nproc_per_node 2``, the same global batch).

    .venv/bin/python -m benchmarks.bench_reponet_train [--steps 40] [--category bowl]

Figures: the median seconds of an optimiser step (forward, render, losses, backward, update:
``metrics.csv``'s ``seconds``, data loading excluded) over steps 2..N, samples per second from it,
the wall time of the whole process (start, data scan, loading included), and ratios (> 1 for
s/step: the new one is slower per step; per labelled sample the ``split`` batches hold 6 labelled
rows, the new ones 8).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _run(argv, env=None):
    t0 = time.perf_counter()
    r = subprocess.run(argv, capture_output=True, text=True, env=env)
    if r.returncode != 0:
        sys.stderr.write(r.stdout[-2000:] + r.stderr[-2000:])
        raise SystemExit(f"failed: {' '.join(argv)}")
    return time.perf_counter() - t0


def main(argv=None) -> int:
    from reponet.reproduce import LEGACY_TRAIN_ARGS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--category", default="bowl")
    a = ap.parse_args(argv)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    with tempfile.TemporaryDirectory(prefix="bench-train-") as tmp:
        tmp = Path(tmp)
        pb = [sys.executable, "-m", "posebench", "synth"]
        _run(pb + [str(tmp / "cam"), "--preset", "camera", "--split", "train", "--videos", "12",
                   "--frames", "6", "--seed", "0", "--categories", a.category, "--quiet"])
        _run(pb + [str(tmp / "wild"), "--preset", "wild", "--split", "train", "--videos", "8",
                   "--frames", "6", "--seed", "1", "--categories", a.category, "--quiet"])
        base = ["-m", "reponet.cli", "train", "--config", "tiny", "--labelled", str(tmp / "cam"),
                "--category", a.category, "--epochs", "1", "--steps-per-epoch", str(a.steps),
                "--batch-size", "8", "--lr", "1e-3", "--seed", "0", "--quiet", "--health-rot-max", "0"]
        rows = []
        for label, mode, extra, procs in (
                ("syn, before", "syn", list(LEGACY_TRAIN_ARGS), 1),
                ("syn, now", "syn", [], 1),
                ("semi, before", "semi", list(LEGACY_TRAIN_ARGS), 1),
                ("semi, now", "semi", [], 1),
                ("semi, now, 2 processes", "semi", [], 2)):
            out = tmp / label.replace(" ", "").replace(",", "-")
            args = base + ["--mode", mode, "--out", str(out), "--threads", "1", *extra]
            if mode == "semi":
                args += ["--unlabelled", str(tmp / "wild")]
            cmd = ([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node",
                    str(procs), *args] if procs > 1 else [sys.executable, *args])
            wall = _run(cmd, env)
            import csv
            import statistics

            with open(out / "metrics.csv") as f:
                steps = list(csv.DictReader(f))
            per_step = statistics.median(float(r["seconds"]) for r in steps[1:])
            samples = statistics.mean(int(r["samples"]) for r in steps[1:])
            rows.append((label, per_step, samples / per_step, wall))
    print(f"reponet train throughput, {a.category}, batch 8, {a.steps} steps, one thread per process")
    print(f"{'run':26s} {'s/step':>8s} {'samples/s':>10s} {'process s':>10s}")
    for label, s, sps, wall in rows:
        print(f"{label:26s} {s:8.3f} {sps:10.1f} {wall:10.1f}")
    d = {r[0]: r for r in rows}
    print(f"ratio syn now / before (s/step): {d['syn, now'][1] / d['syn, before'][1]:.2f}")
    print(f"ratio semi now / before (s/step): {d['semi, now'][1] / d['semi, before'][1]:.2f}")
    print(f"ratio semi 2 processes / 1 (samples/s): {d['semi, now, 2 processes'][2] / d['semi, now'][2]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
