"""Speed of reponet.render.soft_silhouette (forward + backward) against a naive dense version.

Workload: a batch of 32 meshes of about 1024 vertices (2044 triangles) rendered at 64x64,
float32, sigma = 1e-4, then a backward pass of a random weighting of the silhouettes. Goal: under
1 s. The baseline, measured in the same run, is the textbook dense implementation: every
triangle against every pixel with plain autograd ops (one mesh at a time, or its graph would not
fit in memory), the same SoftRas function without the truncation. Both results are compared.

    .venv/bin/python -m benchmarks.bench_soft_silhouette [--threads 1] [--repeats 5] [--naive-meshes 32]

``--threads`` sets torch's intra-op threads (default 1: on this shared 2-core machine a second
thread mostly waits for a descheduled core; try 2 on an idle machine).
"""
from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
import torch
import torch.nn.functional as F

from reponet.render import soft_silhouette
from reponet.toydata import sphere_mesh


def make_batch(B: int, seed: int = 0):
    """B random ellipsoids (1024 vertices each), randomly rotated, filling 40-80 % of the width."""
    rng = np.random.default_rng(seed)
    v, f = sphere_mesh(1024)
    verts = []
    for _ in range(B):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        semi = rng.uniform(0.1, 0.2, 3)
        verts.append((v * semi) @ R.T + np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0.7]))
    K = np.array([[110.0, 0, 31.5], [0, 110.0, 31.5], [0, 0, 1]])
    return (torch.tensor(np.stack(verts), dtype=torch.float32), torch.tensor(f),
            torch.tensor(K, dtype=torch.float32))


def naive_soft_silhouette(verts, faces, K, H, W, sigma):
    """Dense SoftRas silhouette of ONE mesh ``(V, 3)``: all (triangle, pixel) pairs at once."""
    uvw = verts @ K.T
    x = (2 * uvw[:, 0] / uvw[:, 2] + 1) / W - 1
    y = (2 * uvw[:, 1] / uvw[:, 2] + 1) / H - 1
    tri = torch.stack([x, y], -1)[faces]                                   # (F, 3, 2)
    ys, xs = torch.meshgrid((2 * torch.arange(H, dtype=verts.dtype) + 1) / H - 1,
                            (2 * torch.arange(W, dtype=verts.dtype) + 1) / W - 1, indexing="ij")
    p = torch.stack([xs.reshape(-1), ys.reshape(-1)], -1)                 # (HW, 2)
    d2, sgn = None, []
    for k in range(3):
        a, b = tri[:, k], tri[:, (k + 1) % 3]
        e = (b - a)[:, None, :]                                            # (F, 1, 2)
        w = p[None] - a[:, None, :]                                        # (F, HW, 2)
        t = ((w * e).sum(-1) / (e * e).sum(-1)).clamp(0, 1)
        dk = ((w - t[..., None] * e) ** 2).sum(-1)
        d2 = dk if d2 is None else torch.minimum(d2, dk)
        sgn.append(e[..., 0] * w[..., 1] - e[..., 1] * w[..., 0])
    s = torch.stack(sgn)
    inside = (s > 0).all(0) | (s < 0).all(0)
    z = torch.where(inside, d2, -d2) / sigma
    return -torch.expm1(F.logsigmoid(-z).sum(0)).view(H, W)              # 1 - prod(1 - sigmoid(z))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--sigma", type=float, default=1e-4)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--naive-meshes", type=int, default=None,
                    help="time the naive version on this many meshes and scale to the batch (default: all)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    B, H = args.batch, args.size
    verts, faces, K = make_batch(B)
    g = torch.randn(B, H, H, generator=torch.Generator().manual_seed(1))
    print(f"soft_silhouette: {B} meshes x {verts.shape[1]} vertices ({faces.shape[0]} triangles), "
          f"{H}x{H}, float32, sigma={args.sigma:g}, torch threads={torch.get_num_threads()}")

    def fast():
        v = verts.clone().requires_grad_()
        A = soft_silhouette(v, faces, K, (H, H), sigma=args.sigma)
        (A * g).sum().backward()
        return A.detach(), v.grad

    fast()                                                                 # warm-up
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        A_fast, g_fast = fast()
        times.append(time.perf_counter() - t0)
    t_fast = statistics.median(times)

    n_naive = B if args.naive_meshes is None else max(1, min(B, args.naive_meshes))
    A_naive = torch.zeros(n_naive, H, H)
    g_naive = torch.zeros(n_naive, verts.shape[1], 3)
    t0 = time.perf_counter()
    for b in range(n_naive):
        v = verts[b].clone().requires_grad_()
        A = naive_soft_silhouette(v, faces, K, H, H, args.sigma)
        (A * g[b]).sum().backward()
        A_naive[b], g_naive[b] = A.detach(), v.grad
    t_naive = (time.perf_counter() - t0) * B / n_naive

    err = float((A_fast[:n_naive] - A_naive).abs().max())
    gref = g_naive.abs().max()
    gerr = float((g_fast[:n_naive] - g_naive).abs().max() / gref)
    cover = float((A_fast > 0.5).float().mean())
    print(f"  coverage > 0.5 on {100 * cover:.0f} % of the pixels")
    print(f"  culled + recomputing (reponet.render): {t_fast:.3f} s forward+backward "
          f"(median of {args.repeats}; min {min(times):.3f} s)  goal < 1 s: {'met' if t_fast < 1 else 'NOT met'}")
    scaled = "" if n_naive == B else f" (measured on {n_naive} meshes, scaled x{B / n_naive:.1f})"
    print(f"  naive dense autograd:                  {t_naive:.3f} s forward+backward{scaled}")
    print(f"  speed-up: x{t_naive / t_fast:.1f}")
    print(f"  agreement: max |A - A_naive| = {err:.2e}, max |grad - grad_naive| / max |grad_naive| = {gerr:.2e}")
    ok = err < 1e-4 and gerr < 1e-3 and math.isfinite(t_fast)
    if not ok:
        print("  MISMATCH between the two implementations")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
