"""ONNX export of RePoNet's inference network: ``reponet export --checkpoint RUN --out model.onnx``.

Paper, Sec. 3.1 "Inference for 6D pose": only the Pose Network's NOCS output is needed at test
time; the pose then comes from Umeyama between the predicted NOCS and the observed points
(:mod:`reponet.predict`). Our predictions also take the box *proportions* from the Shape
Network's deformed prior (the issue: "the size from the deformed prior"), so the exported graph,
:class:`InferenceNet`, computes exactly those two outputs of :meth:`reponet.model.RePoNet.forward`
and nothing else (no pose heads, no renderer):

========= ================= ===========================================================
input     ``rgb``           ``(B, 3, S, S)`` float32 RGB crop in [0, 1]
input     ``points``        ``(B, N, 3)`` float32 observed points, camera frame, metres
input     ``choose``        ``(B, N)`` int64 row-major crop pixel indices of the points
output    ``nocs``          ``(B, N, 3)`` float32 predicted NOCS coordinates (Eq. 1)
output    ``shape``         ``(B, M, 3)`` float32 deformed prior ``M + M_delta`` (Eq. 2),
                            NOCS-normalised object frame
========= ================= ===========================================================

``S`` and ``N`` are fixed by the preset (``tiny``: 48, 256; ``paper``: 192, 1024); the batch ``B``
is dynamic. The category prior is a constant of the graph (one model per category). The file's
``metadata_props`` hold ``reponet`` = JSON ``{"format", "category", "mode", "epoch", "config",
"checkpoint_sha256", "inputs", "outputs"}`` (:func:`onnx_metadata`), so a ``.onnx`` file alone is
enough for ``reponet predict``.

Export uses torch's TorchScript-based exporter (``dynamo=False``, opset 17): the dynamo exporter
needs ``onnxscript``, which this project does not depend on. After writing, the file is run in
ONNX Runtime on probe crops (:func:`probe_inputs`, batch 1 and 3) and compared with torch; the
export fails if any output differs by more than ``tolerance`` (1e-4).
"""
from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from posebench.errors import PosebenchError

__all__ = ["InferenceNet", "INPUT_NAMES", "OUTPUT_NAMES", "ONNX_FORMAT", "ExportReport",
           "export_onnx", "onnx_metadata", "probe_inputs", "inference_net"]

INPUT_NAMES = ("rgb", "points", "choose")
OUTPUT_NAMES = ("nocs", "shape")
ONNX_FORMAT = "reponet-onnx/1"
OPSET = 17


def _torch_module():
    import torch
    from torch import nn

    from reponet.pointnet import max_pool
    from reponet.pose_net import reference_scale
    from reponet.psp import gather_pixels

    class _InferenceNet(nn.Module):
        """RePoNet's test-time outputs: ``(rgb, points, choose) -> (nocs, shape)``.

        The same computation as :meth:`reponet.model.RePoNet.forward` for its ``nocs`` and
        ``shape`` outputs (the tests check equality), with the category prior held as a buffer.
        Shapes: see the module docstring.
        """

        def __init__(self, model, prior):
            super().__init__()
            self.model = model
            self.register_buffer("prior", torch.as_tensor(prior, dtype=torch.float32).reshape(-1, 3))

        def forward(self, rgb, points, choose):
            m = self.model
            B = points.shape[0]
            M = self.prior.shape[0]
            centred = points - points.mean(dim=1, keepdim=True)
            s_ref = reference_scale(points)
            f_x = gather_pixels(m.psp(rgb), choose)
            f_rgbd = m.gcn(centred, f_x)
            f_cate = m.prior_encoder(self.prior.unsqueeze(0))
            g_prior = max_pool(f_cate).expand(B, -1)
            nocs = m.nocs_head(f_rgbd, g_prior, centred / s_ref[:, None, None])
            prior_b = self.prior.unsqueeze(0).expand(B, M, 3)
            deltas = m.deform_head(f_cate.expand(B, M, f_cate.shape[-1]), max_pool(f_rgbd), prior_b)
            return nocs, prior_b + deltas

    return _InferenceNet


def InferenceNet(model, prior):
    """The inference wrapper (an ``nn.Module``, eval mode) of a ``RePoNet`` and its prior ``(M, 3)``."""
    return _torch_module()(model, prior).eval()


def inference_net(checkpoint, device: str = "cpu"):
    """:class:`InferenceNet` of a loaded :class:`reponet.train.Checkpoint`, in eval mode."""
    return InferenceNet(checkpoint.model(device), checkpoint.prior_vertices).to(device).eval()


def probe_inputs(config, batch: int = 2, seed: int = 0) -> dict:
    """Realistic inputs for a config: ``rgb``, ``points``, ``choose`` (numpy, float32 / int64) of
    exact ray-cast ellipsoid crops (:func:`reponet.toydata.ellipsoid_crops`)."""
    from reponet.toydata import ellipsoid_crops

    d = ellipsoid_crops(batch, image_size=config.image_size, n_points=config.n_points,
                        render_size=8, n_model_points=16, seed=seed)
    return {"rgb": d["rgb"].astype(np.float32), "points": d["points"].astype(np.float32),
            "choose": d["choose"].astype(np.int64)}


@dataclass
class ExportReport:
    """What :func:`export_onnx` did: path, checkpoint, category, max_abs_diff (ONNX Runtime vs
    torch on the probe batches, per output), seconds, bytes."""

    path: Path
    checkpoint: str
    category: str
    max_abs_diff: dict
    seconds: float
    bytes: int

    def summary(self) -> str:
        diffs = ", ".join(f"{k} {v:.1e}" for k, v in self.max_abs_diff.items())
        return (f"reponet export: {self.category} model -> {self.path} ({self.bytes / 1e6:.1f} MB, "
                f"{self.seconds:.1f} s); ONNX Runtime vs torch max |diff|: {diffs}")


def onnx_metadata(path) -> dict:
    """The ``reponet`` metadata of an exported file (see the module docstring).

    Raises:
        PosebenchError: not readable, or not a RePoNet export.
    """
    import onnx

    p = Path(path)
    try:
        m = onnx.load(str(p), load_external_data=False)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is one clear message
        raise PosebenchError(f"cannot read the ONNX file ({type(exc).__name__})", file=p) from None
    props = {x.key: x.value for x in m.metadata_props}
    try:
        meta = json.loads(props["reponet"])
    except (KeyError, json.JSONDecodeError):
        raise PosebenchError("not a RePoNet ONNX export (no 'reponet' metadata)", file=p) from None
    if meta.get("format") != ONNX_FORMAT:
        raise PosebenchError(f"unsupported RePoNet ONNX format {meta.get('format')!r}", file=p)
    return meta


def _ort_session(path, threads: int = 1):
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = int(threads)
    so.inter_op_num_threads = 1
    so.log_severity_level = 3
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def export_onnx(checkpoint, out, *, tolerance: float = 1e-4, threads: int = 1,
                overwrite: bool = True) -> ExportReport:
    """Export a checkpoint's :class:`InferenceNet` to ONNX and check it against torch.

    Args:
        checkpoint: a run folder, a ``checkpoint.pt``, or a loaded :class:`reponet.train.Checkpoint`.
        out: the ``.onnx`` file to write.
        tolerance: maximum allowed absolute difference between ONNX Runtime and torch.
        threads: torch / ONNX Runtime threads for the check.
        overwrite: replace an existing file.

    Raises:
        PosebenchError: bad checkpoint or output path.
        RuntimeError: the exported graph does not reproduce torch within ``tolerance``.
    """
    import time

    import onnx
    import torch

    from reponet.train import Checkpoint, load_checkpoint

    t0 = time.perf_counter()
    ck = checkpoint if isinstance(checkpoint, Checkpoint) else load_checkpoint(checkpoint)
    out = Path(out)
    if out.suffix.lower() != ".onnx":
        raise PosebenchError("the output must be a .onnx file", file=out)
    if out.exists() and (out.is_dir() or not overwrite):
        raise PosebenchError("exists" + (" and is a folder" if out.is_dir() else ""), file=out)
    out.parent.mkdir(parents=True, exist_ok=True)
    n_threads = torch.get_num_threads()
    torch.set_num_threads(int(threads))
    try:
        net = inference_net(ck)
        cfg = ck.config
        probe = probe_inputs(cfg, 2)
        args = tuple(torch.from_numpy(probe[k]) for k in INPUT_NAMES)
        dyn = {k: {0: "batch"} for k in INPUT_NAMES + OUTPUT_NAMES}
        tmp = out.with_name(out.name + ".tmp")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with torch.no_grad():
                torch.onnx.export(net, args, str(tmp), dynamo=False, input_names=list(INPUT_NAMES),
                                  output_names=list(OUTPUT_NAMES), dynamic_axes=dyn,
                                  opset_version=OPSET, do_constant_folding=True)
        model = onnx.load(str(tmp))
        meta = {
            "format": ONNX_FORMAT, "category": ck.category, "mode": ck.mode, "epoch": ck.epoch,
            "config": cfg.to_dict(), "checkpoint_sha256": ck.sha256,
            "checkpoint": str(ck.path), "opset": OPSET,
            "inputs": {"rgb": ["batch", 3, cfg.image_size, cfg.image_size],
                       "points": ["batch", cfg.n_points, 3], "choose": ["batch", cfg.n_points]},
            "outputs": {"nocs": ["batch", cfg.n_points, 3],
                        "shape": ["batch", int(len(ck.prior_vertices)), 3]},
        }
        entry = model.metadata_props.add()
        entry.key, entry.value = "reponet", json.dumps(meta)
        model.producer_name = "posebench reponet"
        onnx.checker.check_model(model)
        onnx.save(model, str(tmp))
        # parity: ONNX Runtime vs torch at two batch sizes (the batch axis is dynamic)
        sess = _ort_session(tmp, threads)
        diffs = {k: 0.0 for k in OUTPUT_NAMES}
        for b, seed in ((1, 1), (3, 2)):
            x = probe_inputs(cfg, b, seed)
            got = sess.run(list(OUTPUT_NAMES), {k: x[k] for k in INPUT_NAMES})
            with torch.no_grad():
                ref = net(*(torch.from_numpy(x[k]) for k in INPUT_NAMES))
            for k, g, r in zip(OUTPUT_NAMES, got, ref):
                if g.shape != tuple(r.shape):
                    raise RuntimeError(f"ONNX output {k} has shape {g.shape}, torch {tuple(r.shape)}")
                diffs[k] = max(diffs[k], float(np.abs(g - r.numpy()).max()))
        worst = max(diffs.values())
        if not worst <= tolerance:
            tmp.unlink(missing_ok=True)
            raise RuntimeError(f"the ONNX export differs from torch by {worst:.2e} > {tolerance:.0e} "
                               f"({diffs}); not written")
        tmp.replace(out)
    finally:
        torch.set_num_threads(n_threads)
    return ExportReport(path=out, checkpoint=str(ck.path), category=ck.category, max_abs_diff=diffs,
                        seconds=time.perf_counter() - t0, bytes=out.stat().st_size)
