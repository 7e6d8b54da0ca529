"""Throughput of the exact 3D box IoU against a straightforward per-pair scipy implementation.

Run (from the repository root): ``.venv/bin/python -m benchmarks.bench_iou [--pairs 200000]
[--baseline-pairs 600]``

Workload (``posebench.testing.workloads.realistic_box_pairs``): realistic prediction/ground-truth
pairs: object-sized boxes (extents 5-40 cm), a
random ground-truth pose 0.5-3 m in front of the camera, the prediction a few degrees
(3 deg rms per axis) and a few centimetres (2 cm rms per axis) off, extents within +-15 %.

Baselines, measured in the same run (best of three blocks, as ``iou_3d`` is the best of
``--repeats`` runs):

* ``scipy``: the straightforward per-pair implementation: the 12 half-spaces,
  an interior point from ``scipy.optimize.linprog`` (the Chebyshev centre, scipy's documented
  recipe; 0 when there is none), ``scipy.spatial.HalfspaceIntersection``,
  ``ConvexHull(...).volume`` (about 700 pairs/s on this machine). The pass/fail
  ratio (>= 100x) is taken against it.
* ``scipy, midpoint shortcut``: the same, but with the midpoint of the two centres as interior
  point whenever it is strictly inside both boxes (nearly always for these pairs), ``linprog``
  otherwise: skips the linear program, several times faster. Reported as a second, stricter
  ratio.

Prints pairs/s of each, both ratios, the agreement (max |IoU difference|) on the baseline
pairs, the throughput of ``iou_3d_symmetric``, and the peak memory of traced numpy allocations
for the whole batch. Exits 1 if ``iou_3d`` is under 100x the ``scipy`` baseline.
"""
from __future__ import annotations

import argparse
import sys
import time
import tracemalloc

import numpy as np

from metrics import iou_3d, iou_3d_symmetric
from posebench.testing.workloads import realistic_box_pairs


def _halfspaces(R, t, size):
    h = size / 2
    return np.hstack([np.concatenate([R.T, -R.T]),
                      -np.concatenate([R.T @ t + h, -(R.T @ t) + h])[:, None]])


def _chebyshev_centre(H):
    from scipy.optimize import linprog

    norm = np.linalg.norm(H[:, :3], axis=1)
    res = linprog(np.r_[0.0, 0.0, 0.0, -1.0], A_ub=np.hstack([H[:, :3], norm[:, None]]),
                  b_ub=-H[:, 3], bounds=[(None, None)] * 3 + [(0, None)], method="highs")
    if res.status != 0 or res.x[3] <= 1e-12:
        return None
    return res.x[:3]


def scipy_iou_pair(R1, t1, s1, R2, t2, s2, interior="midpoint"):
    """One pair, the straightforward way (see the module docstring)."""
    from scipy.spatial import ConvexHull, HalfspaceIntersection

    H = np.vstack([_halfspaces(R1, t1, s1), _halfspaces(R2, t2, s2)])
    p = None
    if interior == "midpoint":
        m = 0.5 * (t1 + t2)
        if np.all(H[:, :3] @ m + H[:, 3] < 0):
            p = m
    if p is None:
        p = _chebyshev_centre(H)
        if p is None:
            return 0.0
    v = ConvexHull(HalfspaceIntersection(H, p).intersections).volume
    return v / (np.prod(s1) + np.prod(s2) - v)


def time_baseline(pairs, n, interior, blocks=3):
    """Pairs/s of the per-pair scipy implementation on the first ``n`` pairs: the best of
    ``blocks`` consecutive blocks (the same best-of rule as for ``iou_3d``; the machine is
    shared)."""
    R1, t1, s1, R2, t2, s2 = (x[:n] for x in pairs)
    out = np.empty(n)
    edges = np.linspace(0, n, blocks + 1).astype(int)
    best = 0.0
    for lo, hi in zip(edges[:-1], edges[1:]):
        t0 = time.perf_counter()
        for i in range(lo, hi):
            out[i] = scipy_iou_pair(R1[i], t1[i], s1[i], R2[i], t2[i], s2[i], interior)
        best = max(best, (hi - lo) / (time.perf_counter() - t0))
    return best, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=200_000)
    ap.add_argument("--baseline-pairs", type=int, default=600,
                    help="pairs timed for the linprog baseline (3x as many for the shortcut)")
    ap.add_argument("--symmetric-pairs", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)

    pairs = realistic_box_pairs(args.pairs)
    iou_3d(*(x[:1000] for x in pairs))  # warm-up
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        ours = iou_3d(*pairs)
        times.append(time.perf_counter() - t0)
    ours_rate = args.pairs / min(times)

    lp_n = args.baseline_pairs
    lp_rate, lp = time_baseline(pairs, lp_n, "linprog")
    mid_n = 3 * args.baseline_pairs
    mid_rate, mid = time_baseline(pairs, mid_n, "midpoint")
    agree = max(np.abs(mid - ours[:mid_n]).max(), np.abs(lp - ours[:lp_n]).max())

    ns = min(args.symmetric_pairs, args.pairs)
    t0 = time.perf_counter()
    iou_3d_symmetric(*(x[:ns] for x in pairs), axis="y")
    sym_rate = ns / (time.perf_counter() - t0)

    tracemalloc.start()
    iou_3d(*pairs)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()

    ratio = ours_rate / lp_rate
    print(f"workload: {args.pairs} realistic pairs (5-40 cm boxes, ~3 deg / ~2 cm apart), "
          f"mean IoU {ours.mean():.4f}")
    print(f"iou_3d                      : {ours_rate:12,.0f} pairs/s  (best of {args.repeats}: "
          f"{min(times):.3f} s for {args.pairs} pairs)")
    print(f"scipy baseline              : {lp_rate:12,.0f} pairs/s  "
          f"(best of 3 blocks, {lp_n} pairs)")
    print(f"scipy, midpoint shortcut    : {mid_rate:12,.0f} pairs/s  "
          f"(best of 3 blocks, {mid_n} pairs)")
    print(f"ratio vs scipy baseline     : {ratio:12,.1f} x   (required: >= 100)")
    print(f"ratio vs midpoint shortcut  : {ours_rate / mid_rate:12,.1f} x")
    print(f"agreement with the baselines: max |dIoU| = {agree:.2e}")
    print(f"iou_3d_symmetric (axis y)   : {sym_rate:12,.0f} pairs/s  ({ns} pairs)")
    print(f"peak traced memory, {args.pairs} pairs: {peak / 2**20:.0f} MiB")
    if ratio < 100:
        print("FAIL: iou_3d is under 100x the scipy baseline")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
