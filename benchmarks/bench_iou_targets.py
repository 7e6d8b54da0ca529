"""Speed targets of the exact 3D IoU, each measured against the previous implementation in the
same run (``benchmarks/_iou_baseline.py``, a frozen copy of ``metrics/iou.py`` before the
performance work).

Run (from the repository root): ``.venv/bin/python -m benchmarks.bench_iou_targets
[--sym-pairs 2000] [--repeat 5]``

Targets (printed with the measured value, the baseline's and their ratio):

* ``iou_3d`` on a single pair: <= 0.2 ms per call (median of many calls).
* ``iou_3d`` on a 2000-pair batch (realistic pairs): >= 150,000 pairs/s.
* near-parallel pairs (box 2 = box 1 turned by ~0.005 deg, the face-clipping path): a single
  near-parallel pair no slower than 5x a generic single pair; also the cost of 2 such pairs
  inside a 2000-pair batch.
* ``iou_3d_symmetric`` (axis y, certified to the default tol 1e-9) on realistic pairs:
  >= 5,000 pairs/s; the baseline is the previous sampled search (which is not certified).

Workload: ``posebench.testing.workloads.realistic_box_pairs`` (5-40 cm boxes, ~3 deg / ~2 cm /
15 % apart). Every figure is the best (or median) of ``--repeat`` runs: the machine is shared.
Exits 1 if a target is missed.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from benchmarks import _iou_baseline as baseline
from metrics import iou as current
from posebench.testing.workloads import realistic_box_pairs


def _per_call(fn, calls, repeat):
    """Median over ``repeat`` blocks of the mean time of ``calls`` calls (seconds)."""
    fn()
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        out.append((time.perf_counter() - t0) / calls)
    return float(np.median(out))


def _best(fn, repeat):
    fn()
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def near_parallel_pairs(n, seed=1):
    """Box 2 = box 1 turned by ~0.005 deg about a random axis, shifted by ~1 cm."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    R2 = Rotation.random(n, random_state=seed).as_matrix()
    R1 = R2 @ Rotation.from_rotvec(rng.normal(0, np.radians(0.005), (n, 3))).as_matrix()
    t2 = rng.uniform(-0.4, 0.4, (n, 3)) + [0, 0, 1.5]
    t1 = t2 + rng.normal(0, 0.01, (n, 3))
    s2 = rng.uniform(0.05, 0.4, (n, 3))
    s1 = s2 * rng.uniform(0.9, 1.1, (n, 3))
    return R1, t1, s1, R2, t2, s2


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sym-pairs", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    rep = args.repeat
    pairs = realistic_box_pairs(2000, seed=0)
    near = near_parallel_pairs(2000)
    one = [x[0] for x in pairs]
    one_near = [x[0] for x in near]
    mixed = [x.copy() for x in pairs]
    for k, i in enumerate((700, 1400)):              # 2 near-parallel pairs in the batch
        for a, b in zip(mixed, near):
            a[i] = b[k]
    rows, ok = [], True

    def row(name, new, old, target, unit, higher_is_better):
        nonlocal ok
        met = new >= target if higher_is_better else new <= target
        ok &= met
        ratio = new / old if higher_is_better else old / new
        rows.append(f"{name:44s} {new:12,.4g} {unit:8s} (target {'>=' if higher_is_better else '<='}"
                    f" {target:g}: {'OK' if met else 'MISSED'}); baseline {old:12,.4g}; "
                    f"{ratio:6.1f}x better")

    for mod in (current, baseline):                  # warm-up
        mod.iou_3d(*pairs)
    s_new = _per_call(lambda: current.iou_3d(*one), 300, rep) * 1e3
    s_old = _per_call(lambda: baseline.iou_3d(*one), 300, rep) * 1e3
    row("iou_3d, single pair", s_new, s_old, 0.2, "ms", False)
    b_new = 2000 / _best(lambda: current.iou_3d(*pairs), rep)
    b_old = 2000 / _best(lambda: baseline.iou_3d(*pairs), rep)
    row("iou_3d, 2000-pair batch", b_new, b_old, 150_000, "pairs/s", True)
    n_new = _per_call(lambda: current.iou_3d(*one_near), 50, rep) * 1e3
    n_old = _per_call(lambda: baseline.iou_3d(*one_near), 20, rep) * 1e3
    row("iou_3d, near-parallel single / generic single", n_new / s_new, n_old / s_old, 5.0,
        "x", False)
    m_new = _best(lambda: current.iou_3d(*mixed), rep) * 1e3
    m_old = _best(lambda: baseline.iou_3d(*mixed), rep) * 1e3
    extra_new = m_new - 2000 / b_new * 1e3
    extra_old = m_old - 2000 / b_old * 1e3
    nb_new = 2000 / _best(lambda: current.iou_3d(*near), rep)
    nb_old = 2000 / _best(lambda: baseline.iou_3d(*near), rep)

    ns = args.sym_pairs
    sp = [x[:ns] for x in realistic_box_pairs(ns, seed=1)]
    current.iou_3d_symmetric(*(x[:20] for x in sp))
    y_new = ns / _best(lambda: current.iou_3d_symmetric(*sp), max(1, rep // 2))
    y_old = ns / _best(lambda: baseline.iou_3d_symmetric(*sp), 1)
    row("iou_3d_symmetric (certified, tol 1e-9)", y_new, y_old, 5000, "pairs/s", True)
    v_new = current.iou_3d_symmetric(*sp)
    v_old = baseline.iou_3d_symmetric(*sp)

    print("workload: realistic pairs (5-40 cm boxes, ~3 deg / ~2 cm / 15 % apart); "
          "baseline = the previous metrics/iou.py, same run")
    for r in rows:
        print(r)
    print(f"{'2 near-parallel pairs in the 2000-pair batch':44s} {extra_new:12.3f} ms extra "
          f"(baseline {extra_old:.3f} ms extra; the batch {m_new:.2f} ms vs {m_old:.2f} ms)")
    print(f"{'iou_3d, 2000 near-parallel pairs':44s} {nb_new:12,.0f} pairs/s (baseline "
          f"{nb_old:,.0f}; {nb_new / nb_old:.1f}x)")
    print(f"agreement: iou_3d max |new - baseline| = "
          f"{np.abs(current.iou_3d(*pairs) - baseline.iou_3d(*pairs)).max():.1e}; symmetric: "
          f"new - baseline in [{(v_new - v_old).min():.1e}, {(v_new - v_old).max():.1e}] "
          f"(the baseline may fall short of the maximum; the new one is within 1e-9 of it)")
    print("PASS" if ok else "FAIL: a target was missed")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
