"""Cost of the failure breakdown's visible fractions (``posebench/visibility.py``) on a synth
split with exact masks, extrapolated to REAL275's test set.

Input: a ``posebench synth --layout real275 --split test --preset camera`` split (REAL275's
preprocessed test layout: one annotated object per frame, its exact ``_mask.png``, the
generated mesh of about 4,000 faces in ``obj_models/real_test/``), or with ``--dataset synth``
the same in the Wild6D layout; given with ``--data-root`` or generated here (``--videos`` per
category x ``--frames``).
Timed, best of ``--repeat``, in one run:

- the dataset's ``visible_fractions(data_root, gt)`` (mask reads, mesh reads, one silhouette
  render per GT object) with 1 and with 2 jobs (``posebench.parallel``);
- the silhouette renders alone on the same windows (A/B/C, interleaved):
  ``render(..., cull_backfaces=False).mask``, :func:`posebench.raster.silhouette` (all faces)
  and ``silhouette(..., cull_backfaces=True)`` for the closed, outward-wound meshes (what
  ``visible_fractions`` does); the ratios and the pixels that differ are reported.

Then per GT object, and for REAL275's 7,863 GT objects in 2,754 frames at that rate.
Usage (from the repository root): ``.venv/bin/python -m benchmarks.bench_visible
[--dataset real275|synth] [--data-root D] [--videos 10] [--frames 5] [--repeat 3]``.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

REAL275_GT = 7863
REAL275_FRAMES = 2754
#: instance meshes of REAL275's test scenes (obj_models/real_test/)
REAL275_MODELS = 18


def _best(fn, repeat):
    best = float("inf")
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", default="real275", choices=("real275", "synth"),
                    help="the layout: real275 (posebench synth --layout real275 --split test) "
                         "or synth (the Wild6D layout)")
    ap.add_argument("--data-root", default=None)
    ap.add_argument("--videos", type=int, default=10)
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)

    from posebench.datasets import get_dataset
    from posebench.parallel import using_jobs
    from posebench.raster import render, silhouette
    from posebench.shapes import GTShapes

    if args.data_root is None:
        out = Path(tempfile.mkdtemp(prefix="bench-visible-")) / "synth"
        if args.dataset == "real275":
            from posebench.tools.synth.real275_test_layout import generate_real275_test_layout

            generate_real275_test_layout(out, "camera", args.videos, args.frames, 2,
                                         progress=False)
            root = out
        else:
            from posebench.tools.synth.generate import generate

            generate(out, "camera", "test", videos=args.videos, frames=args.frames, seed=2,
                     progress=False)
            root = out / "test_set"
    else:
        root = Path(args.data_root)
    ds = get_dataset(args.dataset)
    gt = ds.load_gt(root).gt
    n = len(gt)
    print(f"input: {n} GT objects in {len(set(gt.image_id.tolist()))} frames ({root})")
    ds.visible_fractions(root, gt)      # warm the imports
    res = {}
    for jobs in (1, 2):
        with using_jobs(jobs):
            res[jobs], vis = _best(lambda: ds.visible_fractions(root, gt), args.repeat)
        print(f"visible_fractions, {jobs} job(s): {res[jobs]:.2f} s, "
              f"{1000 * res[jobs] / n:.1f} ms per GT object; {vis.counts}")

    # A/B of the renders alone, on the windows visible_fraction renders
    shapes = GTShapes(args.dataset, root)
    if args.dataset == "real275":
        from posebench.datasets.nocs_train import nocs_intrinsics
        from posebench.datasets.shape_prior import find_base

        K_all = nocs_intrinsics(find_base(root, "real275"), "real275")

        def K_of(image_id):
            return K_all
    else:
        from posebench.datasets.observation import MetaCache

        refs = {r.image_id: r for r in ds.frame_refs(root)[0]}
        cache = MetaCache()

        def K_of(image_id):
            return cache.K(refs[image_id].video)
    t = time.perf_counter()
    models = {shapes.model_of(gt, i): shapes.mesh(gt, i) for i in range(n)}
    t_models = time.perf_counter() - t
    print(f"mesh files: {len(models)} read and placed in {t_models:.2f} s, "
          f"{t_models / len(models):.3f} s per model")
    jobs_ = []
    for i in range(n):
        v, f = shapes.mesh(gt, i)
        K = K_of(str(gt.image_id[i]))
        vc = v @ gt.R[i].T + gt.t[i]
        u = K[0, 0] * vc[:, 0] / vc[:, 2] + K[0, 2]
        w = K[1, 1] * vc[:, 1] / vc[:, 2] + K[1, 2]
        c0, r0 = int(np.floor(u.min())), int(np.floor(w.min()))
        size = (int(np.ceil(u.max())) - c0 + 1, int(np.ceil(w.max())) - r0 + 1)
        Kw = K.copy()
        Kw[0, 2] -= c0
        Kw[1, 2] -= r0
        jobs_.append(((v, f), (gt.R[i], gt.t[i]), Kw, size))
    from posebench.visibility import is_closed_outward

    closed = [is_closed_outward(*m) for m, _, _, _ in jobs_]
    t_old = t_new = t_cull = float("inf")
    for _ in range(args.repeat):   # interleaved
        t = time.perf_counter()
        a = [render([m], [p], Kw, s, cull_backfaces=False).mask for m, p, Kw, s in jobs_]
        t_old = min(t_old, time.perf_counter() - t)
        t = time.perf_counter()
        b = [silhouette([m], [p], Kw, s) for m, p, Kw, s in jobs_]
        t_new = min(t_new, time.perf_counter() - t)
        t = time.perf_counter()
        c = [silhouette([m], [p], Kw, s, cull_backfaces=cl)
             for (m, p, Kw, s), cl in zip(jobs_, closed)]
        t_cull = min(t_cull, time.perf_counter() - t)
    same = all(np.array_equal(x, y) for x, y in zip(a, b))
    diff = sum(int((x != y).sum()) for x, y in zip(a, c))
    print(f"renders alone: render().mask {t_old:.2f} s, raster.silhouette {t_new:.2f} s "
          f"(ratio {t_old / t_new:.2f}x, identical masks: {same}), front faces of the "
          f"{sum(closed)}/{len(closed)} closed meshes {t_cull:.2f} s (ratio {t_old / t_cull:.2f}x, "
          f"{diff} pixels differ of {sum(int(x.sum()) for x in a)})")
    best = min(res.values())
    per_gt = max(best - t_models, 0.0) / n
    est = per_gt * REAL275_GT + t_models / len(models) * REAL275_MODELS
    print(f"per GT object (mask read, placement, render): {1000 * per_gt:.1f} ms; REAL275 test "
          f"set at this rate ({REAL275_GT} GT objects, {REAL275_FRAMES} frames, "
          f"{REAL275_MODELS} models): about {est:.0f} s in one process")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
