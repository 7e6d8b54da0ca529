"""Speed of Umeyama + RANSAC (metrics.alignment) against a plain per-hypothesis loop baseline.

Workload (NOCS-to-depth alignment as in category-level pose estimation): per instance 1024
correspondences; src = NOCS coordinates of points on an object's surface (unit-diagonal frame,
centred), dst = their camera-frame positions (object diagonal 0.15-0.35 m, 0.5-1.0 m from the
camera) plus 2.5 mm Gaussian noise; 40% outliers (half mispredicted NOCS coordinates, half
background depth points): ``posebench.testing.workloads.alignment_instance``, as in the tests.

Figures printed (instances per second, best of a few interleaved repeats, all measured in
this run):
  * ``ransac_umeyama`` called once per instance;
  * the baseline: a straightforward RANSAC loop, one sample, one Umeyama fit (SVD), one scoring
    per iteration, with the *same* rules (3-point samples, threshold relative to the source
    extent, MSAC cost, adaptive stopping at 99% confidence, refits until the inliers are
    stable), so that both reach the same accuracy (printed too);
  * for reference, the NOCS aligner's configuration of that loop (100 iterations of 5-point
    samples, no adaptive stopping, one refit);
  * ``ransac_umeyama_batch`` on all instances at once.

Run (from the repository root): ``.venv/bin/python -m benchmarks.bench_alignment [--instances 100]
[--repeats 3]``.
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

from metrics import rotation_error_deg
from metrics.alignment import ransac_umeyama, ransac_umeyama_batch
from posebench.testing.workloads import alignment_instance


# ---- baseline: one sample, one fit, one scoring per iteration -------------------------------

def plain_umeyama(src, dst):
    mx, my = src.mean(0), dst.mean(0)
    xc, yc = src - mx, dst - my
    U, D, Vt = np.linalg.svd(yc.T @ xc / len(src))
    d = 1.0 if np.linalg.det(U) * np.linalg.det(Vt) >= 0 else -1.0
    S = np.array([1.0, 1.0, d])
    R = U @ np.diag(S) @ Vt
    var = (xc ** 2).sum() / len(src)
    if D[1] <= 1e-10 * math.sqrt(var * (yc ** 2).sum() / len(src)):
        return None
    s = (D * S).sum() / var
    return s, R, my - s * R @ mx


def baseline_ransac(src, dst, seed, k=0.1, confidence=0.99, max_iterations=1000,
                    sample_size=3, adaptive=True, refits=10):
    rng = np.random.default_rng(seed)
    n = len(src)
    thr = k * np.linalg.norm(src.max(0) - src.min(0))
    best_cost, best, best_count = np.inf, None, 0
    it = 0
    while it < max_iterations:
        it += 1
        idx = rng.choice(n, sample_size, replace=False)
        model = plain_umeyama(src[idx], dst[idx])
        if model is not None:
            s, R, t = model
            r = np.linalg.norm(dst - (s * src @ R.T + t), axis=1) / s
            cost = np.minimum(r * r, thr * thr).sum()
            if cost < best_cost:
                best_cost, best, best_count = cost, model, int((r < thr).sum())
        if adaptive and best_count:
            w = best_count / n
            if it >= math.log(1 - confidence) / math.log(max(1 - w ** sample_size, 1e-300)):
                break
    if best is None:
        return None
    inl = None
    for _ in range(refits):
        s, R, t = best
        new = np.linalg.norm(dst - (s * src @ R.T + t), axis=1) / s < thr
        if inl is not None and np.array_equal(new, inl):
            break
        inl = new
        model = plain_umeyama(src[inl], dst[inl]) if inl.sum() >= 3 else None
        if model is None:
            break
        best = model
    return best


# ---- measurement ----------------------------------------------------------------------------

def interleaved_best_times(fns, repeats):
    """Best-of-``repeats`` wall time of each function, the functions taking turns in every
    repeat so that a shared, loaded machine penalises them alike. Returns (times, outputs)."""
    times = [math.inf] * len(fns)
    outs = [None] * len(fns)
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            outs[i] = fn()
            times[i] = min(times[i], time.perf_counter() - t0)
    return times, outs


def accuracy(models, truths):
    rot, tr = [], []
    for m, (s, R, t) in zip(models, truths):
        if m is None:
            rot.append(np.inf)
            tr.append(np.inf)
            continue
        rot.append(float(rotation_error_deg(m[1], R)))
        tr.append(float(np.linalg.norm(m[2] - t) * 1000))
    return (f"rotation error mean {np.mean(rot):.3f} deg, "
            f"translation error mean {np.mean(tr):.2f} mm")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instances", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    data = [alignment_instance(2024 + i) for i in range(args.instances)]
    S = [d[0] for d in data]
    D = [d[1] for d in data]
    truths = [d[2] for d in data]
    m = args.instances
    print(f"bench_alignment: {m} instances x 1024 correspondences, 40% outliers, 2.5 mm noise")

    ransac_umeyama(S[0], D[0], seed=0)  # warm-up
    (t_ours, t_base, t_nocs, t_batch), (res, base, nocs, bres) = interleaved_best_times([
        lambda: [ransac_umeyama(s, d, seed=i) for i, (s, d) in enumerate(zip(S, D))],
        lambda: [baseline_ransac(s, d, seed=i) for i, (s, d) in enumerate(zip(S, D))],
        lambda: [baseline_ransac(s, d, seed=i, sample_size=5, adaptive=False,
                                 max_iterations=100, refits=1)
                 for i, (s, d) in enumerate(zip(S, D))],
        lambda: ransac_umeyama_batch(S, D, seed=0),
    ], args.repeats)

    ours = [(r.scale, r.rotation, r.translation) if r.success else None for r in res]
    batch = [(r.scale, r.rotation, r.translation) if r.success else None for r in bres]
    iters = np.mean([r.n_iterations for r in res])
    print(f"  ransac_umeyama (per instance):        {m / t_ours:9.0f} instances/s   "
          f"[{accuracy(ours, truths)}; {iters:.0f} hypotheses/instance]")
    print(f"  baseline loop RANSAC (same rules):    {m / t_base:9.0f} instances/s   "
          f"[{accuracy(base, truths)}]")
    print(f"  NOCS-configured loop (100 x 5-point): {m / t_nocs:9.0f} instances/s   "
          f"[{accuracy(nocs, truths)}]")
    print(f"  ransac_umeyama_batch ({m} instances): {m / t_batch:9.0f} instances/s   "
          f"[{accuracy(batch, truths)}]")
    print(f"  ratio ransac_umeyama / baseline:        {t_base / t_ours:6.1f}x")
    print(f"  ratio ransac_umeyama_batch / baseline:  {t_base / t_batch:6.1f}x")
    print(f"  ratio ransac_umeyama_batch / NOCS-configured loop: {t_nocs / t_batch:6.1f}x")


if __name__ == "__main__":
    main()
