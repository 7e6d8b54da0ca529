"""Speed of reading submissions: the standard CSV format and NOCS-style results pickles.

Workload: a REAL275-sized submission, 10,000 prediction rows
(``posebench.testing.workloads.random_box_table``, as in the tests) in one
CSV written by ``write_predictions`` (full ``repr`` precision, ~3 MB), plus a 50,000-row file;
and 2754 per-image results pickles (3 GT, 4 predictions each, float32 sR GT as NOCS writes).

Figures printed (best of a few repeats, all measured in this run):
  * ``read_csv`` (the vectorised reader, with all its checks: rotations, sizes, NaN, units,
    categories, image-id canonicalisation);
  * the baseline: a straightforward per-row reader doing the same checks one row at a time
    (``csv.DictReader``, ``float()`` per cell, ``metrics._checks.check_rotation`` per row), as a
    first implementation would;
  * ``write_predictions``;
  * ``read_results`` on the 2754 pickles (structure per file, value checks in one vectorised
    pass) against the baseline of the same reader checking each file on its own
    (``parse_result`` per dict, after the same safe unpickling).
Target: 10,000 rows read well under 1 s.

Run (from the repository root): ``.venv/bin/python -m benchmarks.bench_predictions_io
[--rows 10000] [--repeats 3]``.
"""
from __future__ import annotations

import argparse
import csv
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np

from metrics._checks import check_rotation, check_size, check_translation
from posebench.datasets.ids import canonical_image_id
from posebench.formats.predictions import read_csv, write_predictions
from posebench.records import NOCS_CATEGORIES, BoxTable
from posebench.testing.workloads import random_box_table


def make_table(n: int, seed: int = 0) -> BoxTable:
    return random_box_table(n, seed, ids="real275")


def baseline_read(path, image_id, categories):
    """Per-row reader with the same checks, one row at a time."""
    rows = []
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            iid = image_id(row["image_id"])
            cat = row["category"].strip().lower()
            if cat not in categories:
                raise ValueError(cat)
            score = float(row["score"])
            if not np.isfinite(score):
                raise ValueError("score")
            R = check_rotation(np.array([float(v) for v in row["R"].split()]).reshape(3, 3))
            t = check_translation(np.array([float(v) for v in row["t"].split()]))
            s = check_size(np.array([float(v) for v in row["size"].split()]))
            if np.linalg.norm(t) > 20 or (s > 5).any():
                raise ValueError("units")
            rows.append((iid, cat, score, R, t, s))
    return rows


def write_pickles(folder: Path, n_images: int = 2754, seed: int = 0) -> None:
    import pickle

    rng = np.random.default_rng(seed)
    for i in range(n_images):
        g = make_table(3, seed=seed + 2 * i)
        p = make_table(4, seed=seed + 2 * i + 1)
        s = np.linalg.norm(g.size, axis=1)
        RT = np.tile(np.eye(4), (3, 1, 1))
        RT[:, :3, :3] = s[:, None, None] * g.R
        RT[:, :3, 3] = g.t
        res = {"gt_class_ids": rng.integers(1, 7, 3).astype(np.int32),
               "gt_bboxes": np.zeros((3, 4), np.int32), "gt_RTs": RT.astype(np.float32),
               "gt_scales": (g.size / s[:, None]).astype(np.float32),
               "gt_handle_visibility": np.ones(3, np.int64),
               "pred_class_ids": rng.integers(1, 7, 4).astype(np.int32),
               "pred_bboxes": np.zeros((4, 4), np.int32), "pred_scores": p.score.astype(np.float32),
               "pred_RTs": p.RT, "pred_scales": p.scale}
        with open(folder / f"results_test_scene_{1 + i % 6}_{i:04d}.pkl", "wb") as fh:
            pickle.dump(res, fh, protocol=4)


def baseline_read_pickles(folder: Path):
    from posebench.formats.nocs_pkl import find_result_files, parse_result
    from posebench.formats.safe_pickle import safe_load

    files, _ = find_result_files(folder)
    out = []
    for f in files:
        iid = f.stem  # the id rule is not what is being measured
        out.append(parse_result(safe_load(f), dataset="real275", image_id=iid, source=str(f)))
    return out


def best_of(fn, repeats):
    best = float("inf")
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rows", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    image_id = partial(canonical_image_id, "real275")
    cats = set(NOCS_CATEGORIES)
    with tempfile.TemporaryDirectory() as d:
        for n in (args.rows, 5 * args.rows):
            tab = make_table(n)
            path = Path(d) / f"p{n}.csv"
            t_write, _ = best_of(lambda: write_predictions(path, tab), args.repeats)
            t_fast, (got, _) = best_of(lambda: read_csv(path, image_id=image_id, categories=cats),
                                       args.repeats)
            assert len(got) == n and np.array_equal(got.R, tab.R)
            reps = max(1, args.repeats - 1) if n > args.rows else args.repeats
            t_base, rows = best_of(lambda: baseline_read(path, image_id, cats), reps)
            assert len(rows) == n
            mb = path.stat().st_size / 1e6
            print(f"{n:>7} rows ({mb:.1f} MB): read_csv {t_fast * 1e3:7.1f} ms "
                  f"({n / t_fast:,.0f} rows/s) | per-row baseline {t_base * 1e3:7.1f} ms | "
                  f"ratio {t_base / t_fast:5.1f}x | write_predictions {t_write * 1e3:7.1f} ms")
            if n == args.rows:
                verdict = "OK" if t_fast < 1.0 else "TOO SLOW"
                print(f"target: {n} rows read well under 1 s -> {t_fast:.3f} s [{verdict}]")
        from posebench.formats.nocs_pkl import read_results

        folder = Path(d) / "pkl"
        folder.mkdir()
        write_pickles(folder)
        t_pk, res = best_of(lambda: read_results(folder, dataset="real275"), args.repeats)
        t_pb, base = best_of(lambda: baseline_read_pickles(folder), max(1, args.repeats - 1))
        assert len(res.frames) == len(base) == 2754
        print(f"   2754 results pickles ({len(res.gt)} GT, {len(res.pred)} predictions): "
              f"read_results {t_pk * 1e3:7.1f} ms | per-file-check baseline {t_pb * 1e3:7.1f} ms | "
              f"ratio {t_pb / t_pk:5.1f}x")


if __name__ == "__main__":
    main()
