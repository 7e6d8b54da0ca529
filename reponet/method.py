"""RePoNet's shipped models as a runnable method: ``posebench baseline reponet``.

    posebench baseline reponet --dataset synth --data-root DIR/test_set --out PREDS

Registered in the ``posebench.methods`` entry-point group like the baselines. Per frame it runs
exactly :func:`reponet.predict.predict`'s estimator (crop, network, RANSAC Umeyama from the
predicted NOCS, size from the deformed prior) with the pretrained models of
:mod:`reponet.pretrained` (hash-checked). Engine (option ``engine``): ``auto`` (default: ONNX
Runtime when ``onnxruntime`` and ``onnx`` are installed, else torch), ``onnx`` or ``torch``;
CPU only, one thread unless ``threads`` says otherwise. Options as ``reponet predict``:
``size_from`` (``release``), ``score`` (``one``), ``few_points`` (``identity``),
``inlier_threshold`` (0.1), and ``models`` (another pretrained folder with a manifest).

Frames of a category without a shipped model are refused before the run (one line naming the
shipped categories: pass ``--categories``).
"""
from __future__ import annotations

import importlib.util

from posebench.errors import PosebenchError
from posebench.runner import Method

__all__ = ["REPONET", "resolve_engine"]

_DEFAULTS = {"engine": "auto", "threads": 1, "size_from": "release", "score": "one",
             "few_points": "identity", "inlier_threshold": 0.1, "models": None}


def _has(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def resolve_engine(engine: str) -> str:
    """``auto`` -> ``onnx`` when ``onnxruntime`` and ``onnx`` import, else ``torch``; checks
    that the chosen engine's packages are installed."""
    have_ort = _has("onnxruntime") and _has("onnx")
    have_torch = _has("torch")
    if engine == "auto":
        if have_ort:
            return "onnx"
        if have_torch:
            return "torch"
        raise PosebenchError("RePoNet needs onnxruntime and onnx (pip install onnx onnxruntime) "
                             "or torch", field="engine")
    if engine == "onnx" and not have_ort:
        raise PosebenchError("engine onnx needs onnxruntime and onnx (pip install onnx onnxruntime)",
                             field="engine")
    if engine == "torch" and not have_torch:
        raise PosebenchError("engine torch needs torch", field="engine")
    if engine not in ("onnx", "torch"):
        raise PosebenchError(f"must be auto, onnx or torch, got {engine!r}", field="engine")
    return engine


class _Built:
    """The estimator of one run (models loaded once)."""

    def __init__(self, opts: dict):
        from reponet.data import CropSpec
        from reponet.predict import (FEW_POINTS, SCORES, SIZE_RULES, _Estimator, make_runner)
        from reponet.pretrained import shipped_models
        from reponet.train import config_from_dict

        for key, allowed in (("size_from", SIZE_RULES), ("score", SCORES), ("few_points", FEW_POINTS)):
            if opts[key] not in allowed:
                raise PosebenchError(f"must be one of {', '.join(allowed)}, got {opts[key]!r}",
                                     field=key.replace("_", "-"))
        self.engine = resolve_engine(str(opts["engine"]))
        self.specs = shipped_models(self.engine, opts["models"])
        runners = {c: make_runner(s, self.engine, int(opts["threads"])) for c, s in self.specs.items()}
        crops = {c: CropSpec.from_config(config_from_dict(s.meta["config"])) for c, s in self.specs.items()}
        self.estimator = _Estimator(runners, crops, float(opts["inlier_threshold"]), opts["size_from"],
                                    opts["score"], opts["few_points"])


def _build(options: dict):
    bad = sorted(set(options) - set(_DEFAULTS))
    if bad:
        raise PosebenchError(f"option(s) {', '.join(bad)} do not apply to reponet (it takes: "
                             f"{', '.join(sorted(_DEFAULTS))})", field="options")
    opts = {**_DEFAULTS, **options}
    built = _Built(opts)
    resolved = dict(opts, engine=built.engine,
                    models={c: {"checkpoint_sha256": s.meta["checkpoint_sha256"], "mode": s.meta["mode"],
                                "preset": s.meta["config"].get("name")} for c, s in built.specs.items()})
    est = built.estimator
    est.categories = tuple(built.specs)
    return est, resolved


def _read(ref, cache):
    from reponet.predict import _Estimator

    return _Estimator.read(ref, cache)


REPONET = Method("reponet", "RePoNet (tiny, trained on synth camera data) shipped with posebench: "
                 "predicted NOCS -> RANSAC Umeyama, ONNX Runtime or torch", _build, order=3,
                 read=_read)
