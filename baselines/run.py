"""The shared driver of the runnable baselines: frames in, a standard predictions folder out.

:func:`run_baseline` (CLI: ``posebench baseline NAME --dataset D --data-root DIR --out PREDS``):

- **Frames**: the dataset's evaluation frames (:func:`baselines.observation.evaluation_frames`:
  listed in a test list and annotated, exactly the frames ``posebench score`` evaluates),
  optionally restricted to some categories; ``limit`` keeps the first N (a quick look).
- **Per frame**: read depth, mask and intrinsics, run the method, time it (``time`` column:
  seconds spent by the method on the image, file reading excluded), keep one prediction with
  its score. A frame that cannot be processed (too few points, missing or unreadable files, no
  consensus, degenerate geometry) is a **failure**: no prediction (the GT counts as a miss), recorded with its reason
  in ``meta.json`` (``baseline.failures``) and counted in the summary; it never stops the run.
- **Seeding**: frame ``f`` uses ``np.random.default_rng(SeedSequence([seed, crc32(f)]))``, so a
  frame's result depends only on the seed and the frame (not on which other frames run, or in
  which order): the same seed gives the same predictions.
- **Output**: ``<out>/predictions.csv`` (standard format, :mod:`posebench.formats.predictions`)
  and ``<out>/meta.json`` (``method``, ``dataset``, ``split``, ``notes`` and a ``baseline``
  record: name, seed, options, frames, predictions, failures with reasons, timing, version).
- **Progress**: a tqdm bar on stderr (frames, failures so far).

Methods (:data:`BASELINES`): ``pca-box`` (:mod:`baselines.pca_box`), ``prior-icp``
(:mod:`baselines.prior_icp`), ``nocs-oracle`` (:mod:`baselines.nocs_oracle`, synthetic data).
"""
from __future__ import annotations

import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from posebench.errors import PosebenchError, make_folder

__all__ = ["BASELINES", "RunReport", "run_baseline", "frame_rng", "make_method"]

#: name -> one-line description.
BASELINES: dict[str, str] = {
    "pca-box": "masked depth -> outliers out -> supporting plane + category-aware PCA box",
    "prior-icp": "category mean-shape prior fitted by scaled ICP from pca-box (yaw starts)",
    "nocs-oracle": "GT NOCS map (+ noise) -> RANSAC Umeyama (synthetic data only)",
}


@dataclass
class RunReport:
    """What :func:`run_baseline` did.

    Attributes: method, dataset, out (the CSV written), frames (run), predictions, failures
    (list of ``{"image_id", "reason", "detail", "n_points"}``), seconds (wall time),
    method_seconds (sum of the per-image times), options, notes.
    """

    method: str
    dataset: str
    out: str
    frames: int
    predictions: int
    failures: list = field(default_factory=list)
    seconds: float = 0.0
    method_seconds: float = 0.0
    options: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)

    def failure_counts(self) -> dict:
        out: dict = {}
        for f in self.failures:
            out[f["reason"]] = out.get(f["reason"], 0) + 1
        return out

    def summary(self) -> str:
        per = self.method_seconds / max(self.predictions + len(self.failures), 1)
        fc = self.failure_counts()
        fails = (", ".join(f"{k}: {v}" for k, v in sorted(fc.items())) if fc else "none")
        return (f"{self.method}: {self.predictions} predictions on {self.frames} frames of "
                f"{self.dataset} in {self.seconds:.1f} s ({per * 1000:.0f} ms per image in the "
                f"method); {len(self.failures)} failure(s) ({fails}); wrote {self.out}")


def frame_rng(seed: int, image_id: str) -> np.random.Generator:
    """The generator of one frame: ``SeedSequence([seed, crc32(image_id)])``."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), zlib.crc32(image_id.encode())]))


def make_method(name: str, options: dict | None = None):
    """``(callable(obs, rng) -> BoxEstimate, resolved options dict)`` for a baseline name.

    Options (all optional): ``pca-box``: any :class:`baselines.pca_box.PCABoxParams` field;
    ``prior-icp``: any :class:`baselines.prior_icp.ICPParams` field (e.g. ``yaw_starts``);
    ``nocs-oracle``: any :class:`baselines.nocs_oracle.OracleParams` field (``noise``,
    ``outliers``, ...). Unknown names or options raise :class:`PosebenchError`.
    """
    import dataclasses

    opts = {k: v for k, v in (options or {}).items() if v is not None}
    key = str(name).strip().lower()
    if key == "pca-box":
        from baselines.pca_box import PCABoxParams, pca_box

        cls, fn = PCABoxParams, pca_box
    elif key == "prior-icp":
        from baselines.prior_icp import ICPParams, prior_icp

        cls, fn = ICPParams, prior_icp
    elif key == "nocs-oracle":
        from baselines.nocs_oracle import OracleParams, nocs_oracle

        cls, fn = OracleParams, nocs_oracle
    else:
        raise PosebenchError(f"unknown baseline '{name}' (known: {', '.join(BASELINES)})",
                             field="name")
    names = {f.name for f in dataclasses.fields(cls)}
    bad = sorted(set(opts) - names)
    if bad:
        raise PosebenchError(f"option(s) {', '.join(bad)} do not apply to {key} (it takes: "
                             f"{', '.join(sorted(names))})", field="options")
    params = cls(**opts)
    if key == "nocs-oracle":
        if not (params.noise >= 0 and np.isfinite(params.noise)):
            raise PosebenchError(f"must be >= 0, got {params.noise}", field="noise")
        if not 0 <= params.outliers <= 1:
            raise PosebenchError(f"must be in [0, 1], got {params.outliers}", field="outliers")
    if key == "prior-icp" and params.yaw_starts < 1:
        raise PosebenchError(f"must be >= 1, got {params.yaw_starts}", field="yaw-starts")
    return (lambda obs, rng: fn(obs, rng, params)), dataclasses.asdict(params)


def run_baseline(name: str, dataset: str, data_root, out, *, seed: int = 0,
                 categories=None, options: dict | None = None, limit: int | None = None,
                 progress: bool = True, overwrite: bool = False) -> RunReport:
    """Run one baseline on a Wild6D-layout test set and write a standard predictions folder.

    Args:
        name: ``pca-box``, ``prior-icp`` or ``nocs-oracle``.
        dataset: ``wild6d`` or ``synth``.
        data_root: the ``test_set/`` folder.
        out: the predictions folder to write (``predictions.csv`` + ``meta.json``).
        seed: the seed (an int >= 0), see the module docstring.
        categories: restrict to these categories (default: all of the dataset's).
        options: method options (:func:`make_method`).
        limit: run at most this many frames (the first ones in frame order).
        progress: show a progress bar.
        overwrite: replace an existing ``predictions.csv`` in ``out``.

    Returns:
        :class:`RunReport`.

    Raises:
        PosebenchError: bad arguments, not a test set, an output that is in the way,
            ``nocs-oracle`` on data without NOCS maps.
    """
    from tqdm import tqdm

    from baselines.observation import (FrameFailure, MetaCache, evaluation_frames,
                                       load_observation)
    from posebench import __version__
    from posebench.datasets import get_dataset
    from posebench.formats.predictions import check_output_folder, write_predictions
    from posebench.records import BoxTable

    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise PosebenchError(f"must be a whole number >= 0, got {seed!r}", field="seed")
    method, resolved = make_method(name, options)
    key = str(name).strip().lower()
    info = get_dataset(dataset)
    out = Path(out)
    csv_path = check_output_folder(out, overwrite=overwrite)
    frames, finfo = evaluation_frames(data_root, info.name, categories)
    if limit is not None:
        if limit < 1:
            raise PosebenchError(f"must be >= 1, got {limit}", field="limit")
        frames = frames[:limit]
    if key == "nocs-oracle" and frames and not frames[0].path("nocs").is_file():
        raise PosebenchError(
            f"no GT NOCS map {frames[0].path('nocs')}: nocs-oracle needs the NOCS maps of a "
            "posebench synth test set (synthetic data only)", file=data_root)
    make_folder(out)  # an output that cannot be written fails now, not after the run
    t_start = time.perf_counter()
    rows = {k: [] for k in ("image_id", "category", "R", "t", "size", "score", "time")}
    failures: list = []
    notes: set = set()
    cache = MetaCache()
    bar = tqdm(frames, desc=key, unit="frame", disable=not progress, leave=False,
               dynamic_ncols=True)
    method_seconds = 0.0
    for ref in bar:
        rng = frame_rng(int(seed), ref.image_id)
        try:
            obs = load_observation(ref, meta_cache=cache)
            notes.update(obs.notes)
            t0 = time.perf_counter()
            try:
                est = method(obs, rng)
            finally:
                dt = time.perf_counter() - t0
                method_seconds += dt
        except FrameFailure as fail:
            failures.append({"image_id": ref.image_id, "reason": fail.reason,
                             "detail": fail.detail, "n_points": fail.n_points})
            bar.set_postfix(failures=len(failures), refresh=False)
            continue
        except (ValueError, np.linalg.LinAlgError) as exc:  # degenerate geometry, not a crash
            failures.append({"image_id": ref.image_id, "reason": "numerical_error",
                             "detail": " ".join(str(exc).split())[:200], "n_points": None})
            bar.set_postfix(failures=len(failures), refresh=False)
            continue
        rows["image_id"].append(ref.image_id)
        rows["category"].append(ref.category)
        rows["R"].append(est.R)
        rows["t"].append(est.t)
        rows["size"].append(est.size)
        rows["score"].append(est.score)
        rows["time"].append(dt)
    bar.close()
    n = len(rows["image_id"])
    table = BoxTable.from_poses(
        rows["image_id"], rows["category"],
        np.array(rows["R"]).reshape(n, 3, 3), np.array(rows["t"]).reshape(n, 3),
        np.array(rows["size"]).reshape(n, 3), score=np.array(rows["score"]),
        time=np.array(rows["time"]))
    seconds = time.perf_counter() - t_start
    fail_counts: dict = {}
    for f in failures:
        fail_counts[f["reason"]] = fail_counts.get(f["reason"], 0) + 1
    meta = {
        "method": key,
        "dataset": info.name,
        "split": info.split,
        "notes": (f"posebench baseline {key} (seed {int(seed)}): {n} predictions on "
                  f"{len(frames)} evaluation frames, {len(failures)} failure(s) (no prediction)"),
        "baseline": {
            "name": key, "description": BASELINES[key], "seed": int(seed),
            "options": resolved, "categories": list(finfo["categories"]),
            "data_root": str(data_root), "frames": len(frames), "predictions": n,
            "failures": failures, "failure_counts": fail_counts,
            "seconds": round(seconds, 3), "method_seconds": round(method_seconds, 3),
            "posebench_version": __version__,
        },
    }
    write_predictions(out, table, meta=meta)
    return RunReport(method=key, dataset=info.name, out=str(csv_path), frames=len(frames),
                     predictions=n, failures=failures, seconds=seconds,
                     method_seconds=method_seconds, options=resolved,
                     notes=sorted(notes) + list(finfo.get("notes", [])))
