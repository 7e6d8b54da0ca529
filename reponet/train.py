"""RePoNet training: ``reponet train`` (paper: Sec. 3.2, Eqs. 8-9; supplementary "Training Details").

One model per category (the paper: "RePoNet is a category-specific model"). Modes:

* ``semi`` (RePoNet-semi, Eq. 9): every batch mixes labelled crops (``--labelled``, e.g.
  ``posebench synth --preset camera``) and unlabelled crops (``--unlabelled``, e.g. ``posebench
  synth --preset wild --split train`` or the real Wild6D training videos) 3:1 (``ratio``): by
  default (``--semi-batch release``, the authors' release) the full labelled batch of ``syn``
  plus ``batch // ratio`` unlabelled rows (8 + 2), with ``split`` the batch cut 3:1 (6 + 2); the
  pose, NOCS and reconstruction terms apply to the labelled samples (averaged over them:
  ``--loss-norm labelled``; ``batch`` averages over the whole batch), the silhouette loss (and
  the deformation regulariser) to all.
* ``sup`` (RePoNet-sup, Eq. 8): every loss on every sample. With ``--unlabelled`` the second set
  is read *with* its labels (a labelled real set, e.g. REAL275-like data in the same layout) and
  mixed 3:1 as in ``semi``; without it, the labelled set alone.
* ``syn`` (RePoNet-syn, Eq. 8): the labelled (synthetic) set alone; ``--unlabelled`` is not read.

Rotation head: a 6D output (``--rotation-repr 6d``, :func:`reponet.pose_net.rotation_6d_to_matrix`)
whose bias starts at the labelled data's mean rotation (``--rotation-init data``,
:func:`data_rotation_init`), stored in the model (``pose_heads.rotation_init``).

Warm-up: the first ``warmup_epochs`` (1) epochs leave out the silhouette term
(``--warmup-terms silhouette``; ``silhouette+pose`` also the pose terms, as the release's
``deform_epoch``); every term is still logged, with ``objective`` the loss at full weights.

Batch norm (``--batchnorm``): ``shared`` one set of statistics over the mixed batch; ``domain``
the labelled and second-set rows in two forward passes with separate running statistics (the
second set's kept in the checkpoint, ``bn_domains``; :meth:`Checkpoint.model`'s
``bn_domain="unlabelled"`` or ``reponet bn-adapt --domain unlabelled`` uses them); ``frozen``
batch-norm layers in eval mode. ``--init-from`` starts from a checkpoint's weights (fresh
optimiser); :func:`reestimate_batchnorm` / ``reponet bn-adapt`` re-estimate only the statistics.

Health check: at ``--health-step`` (default ``min(200, total steps)``, none in runs under 50
steps) the rotation loss (mean of the last 25 steps) must be below ``--health-rot-max`` (0.15)
and the loss (``objective``) must have fallen (:func:`health_check`), else the run stops with a
:class:`PosebenchError` naming the run folder, step, value and threshold.

Optimisation: Adam, learning rate ``lr`` (1e-4) multiplied by ``lr_gamma`` (0.5) every
``lr_step`` (10) epochs. An epoch is one pass over the labelled set (sharded across processes);
the second set is drawn alongside it, one sample per ``ratio`` labelled ones, cycling through
reshuffled passes. The batch size is global (split evenly across processes); defaults: 32 for
``paper`` (the paper's), 16 for ``tiny``.

Determinism: the model is initialised from ``torch.manual_seed(seed)``; sample ``i`` of set ``s``
in epoch ``e`` draws its points from ``SeedSequence([seed, e, s, i])``; the order comes from
``DistributedSampler(seed=seed)`` with ``set_epoch``; torch's generator (dropout) is re-seeded at
every epoch from ``(seed, epoch, rank)``. So the same seed gives the same weights (same thread
count and hardware), and ``--resume`` (which restores weights, optimiser and scheduler from the
last epoch's checkpoint) gives the same weights as an uninterrupted run.

Scale-out: under ``torchrun --nproc_per_node N`` (``WORLD_SIZE > 1`` in the environment) the
model is wrapped in ``DistributedDataParallel`` (backend ``nccl`` on GPUs, ``gloo`` on CPU), every
process trains on its shard (``DistributedSampler``) with ``batch_size / N`` samples per step, the
gradients are averaged, batch-norm running statistics are averaged at every epoch end, and rank 0
writes the files. At the end the ranks compare a hash of their weights (``run.json``:
``ddp.weights_identical``).

Files in the run folder (written by rank 0):

* ``checkpoint.pt``: the last completed epoch (model, optimiser, scheduler, config, category,
  mode, prior mesh, options, metrics rows), replaced atomically every epoch; ``--keep-epochs``
  also keeps ``epochs/epoch_NNN.pt`` (weights only). Read with ``torch.load(weights_only=True)``
  (:func:`load_checkpoint`), never with plain pickle.
* ``metrics.csv``: one row per step (epoch, step, lr, samples, labelled, seconds and every loss
  term); ``loss.png``: the losses per step with epoch means; ``run.json``: options, data counts
  (frames used and skipped by reason), timing, DDP record, health record; ``losses.json``
  (:func:`losses_record`): every term per step and its epoch means, and the health check.
"""
from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from posebench.errors import PosebenchError

__all__ = ["MODES", "DEFAULT_BATCH", "TrainOptions", "TrainResult", "epoch_batches", "train",
           "load_checkpoint", "Checkpoint", "config_from_dict", "METRIC_COLUMNS", "plot_losses",
           "checkpoint_state", "save_checkpoint", "health_check", "losses_record",
           "reestimate_batchnorm", "batchnorm_modules", "bn_adapt", "data_rotation_init",
           "SEMI_BATCHES", "BATCHNORM_MODES", "ROTATION_INITS", "HEALTH_WINDOW", "HEALTH_MIN_STEPS"]

MODES = ("semi", "sup", "syn")
#: Default global batch size per preset (the paper: 32).
DEFAULT_BATCH = {"paper": 32, "tiny": 16}
#: Columns of ``metrics.csv``.
METRIC_COLUMNS = ("epoch", "step", "lr", "samples", "labelled", "seconds", "total", "pose", "rot",
                  "center", "z", "scale", "nocs", "recon", "mask", "reg", "objective")
_LOSS_KEYS = METRIC_COLUMNS[6:]
_LABELLED_TERMS = ("pose", "rot", "center", "z", "scale", "nocs", "recon")
CHECKPOINT_FORMAT = "reponet-checkpoint/1"
#: ``--semi-batch``: ``release`` (a full labelled batch plus ``batch // ratio`` second-set rows)
#: or ``split`` (the batch split ``ratio : 1`` between the sets).
SEMI_BATCHES = ("release", "split")
#: ``--batchnorm``: one set of statistics over the mixed batch, one per domain, or frozen.
BATCHNORM_MODES = ("shared", "domain", "frozen")
#: ``--rotation-init``: the rotation head's start (the labelled data's mean rotation, or identity).
ROTATION_INITS = ("data", "identity")
#: Steps of the health check's running means.
HEALTH_WINDOW = 25
#: Runs shorter than this have no health check unless ``--health-step`` asks for one.
HEALTH_MIN_STEPS = 2 * HEALTH_WINDOW


@dataclass
class TrainOptions:
    """Everything ``reponet train`` takes (see the module docstring and ``reponet train -h``)."""

    category: str
    out: str
    labelled: tuple = ()
    unlabelled: str | None = None
    config: str = "tiny"
    mode: str = "semi"
    epochs: int = 20
    seed: int = 0
    resume: bool = False
    batch_size: int | None = None
    ratio: int = 3
    lr: float = 1e-4
    lr_step: int = 10
    lr_gamma: float = 0.5
    steps_per_epoch: int | None = None
    min_points: int = 50
    cache_frames: int = 20000
    prior: str | None = None
    workers: int = 0
    threads: int | None = None
    device: str = "auto"
    keep_epochs: bool = False
    force: bool = False
    progress: bool = True
    labelled_format: str = "auto"
    unlabelled_format: str = "auto"
    fraction: float = 1.0
    fraction_sample: str = "first"
    jitter: bool = True
    canonical_symmetry: bool = True
    camera_box_scale: float = 1.5
    warmup_epochs: int = 1
    warmup_terms: str = "silhouette"
    quat_weight: float = 0.0
    nocs_chamfer: bool = True
    nocs_path: str = "release"
    backbone_weights: str | None = None
    prior_frame: str = "box"
    silhouette_weight: float | None = None
    implicit: bool = True
    nocs_to_pose: bool = True
    rotation_repr: str = "6d"
    rotation_init: str = "data"
    semi_batch: str = "release"
    loss_norm: str = "labelled"
    batchnorm: str = "shared"
    init_from: str | None = None
    health_step: int | None = None
    health_rot_max: float = 0.15

    #: options that must be equal to continue a run (``--resume``); the rest may change.
    IDENTITY = ("category", "labelled", "unlabelled", "config", "mode", "seed", "batch_size",
                "ratio", "lr", "lr_step", "lr_gamma", "steps_per_epoch", "min_points", "prior",
                "labelled_format", "unlabelled_format", "fraction", "fraction_sample", "jitter",
                "canonical_symmetry", "camera_box_scale", "warmup_epochs", "warmup_terms",
                "quat_weight", "nocs_chamfer", "nocs_path", "backbone_weights", "prior_frame",
                "silhouette_weight", "implicit", "nocs_to_pose", "rotation_repr", "rotation_init",
                "semi_batch", "loss_norm", "batchnorm", "init_from")
    #: the values of the identity options added later that reproduce runs written before them
    #: (a checkpoint without the key was trained so).
    LEGACY_IDENTITY = {"silhouette_weight": None, "implicit": True, "nocs_to_pose": True,
                       "warmup_terms": "silhouette+pose", "rotation_repr": "quat",
                       "rotation_init": "identity", "semi_batch": "split", "loss_norm": "batch",
                       "batchnorm": "shared", "init_from": None}

    def identity(self) -> dict:
        d = {k: getattr(self, k) for k in self.IDENTITY}
        d["labelled"] = [str(Path(p).resolve()) for p in self.labelled]
        d["unlabelled"] = None if self.unlabelled is None else str(Path(self.unlabelled).resolve())
        d["prior"] = (None if self.prior is None else self.prior if self.prior in ("release", "procedural")
                      else str(Path(self.prior).resolve()))
        d["backbone_weights"] = (None if self.backbone_weights is None
                                 else str(Path(self.backbone_weights).resolve()))
        d["init_from"] = None if self.init_from is None else str(Path(self.init_from).resolve())
        return d

    def config_overrides(self) -> dict:
        """The :class:`reponet.config.RePoNetConfig` fields these options set."""
        from reponet.config import PRESETS

        base = PRESETS[self.config].loss
        loss = replace(base, quat=float(self.quat_weight), nocs_chamfer=bool(self.nocs_chamfer))
        if self.silhouette_weight is not None:  # the ablation "without the silhouette loss" is 0
            loss = replace(loss, mask=float(self.silhouette_weight))
        ov = {"loss": loss}
        if self.rotation_repr != "6d":
            ov["rotation_repr"] = self.rotation_repr
        if not self.implicit:
            ov["implicit"] = False
        if not self.nocs_to_pose:
            ov["nocs_to_pose"] = False
        if self.nocs_path == "raw":
            ov.update(nocs_detach=False, nocs_embed=())
        return ov


@dataclass
class TrainResult:
    """What :func:`train` did (per process).

    Attributes:
        model: the trained ``RePoNet`` (unwrapped, on its device, train mode).
        out: the run folder; epochs: epochs completed in total; steps: optimiser steps in total;
        seconds: wall time of this call; rows: the metrics rows (every epoch, all processes
        averaged); seen: ``(set, index)`` of every sample this process trained on in this call;
        counts: data counts; ddp: ``{"world_size", "rank", "backend", "weights_identical"}``;
        resumed_from: the epoch a resumed run started from (0 = fresh); notes: what the run
        noted (also in ``run.json``); health: the health-check record (also in ``losses.json``).
    """

    model: object
    out: Path
    epochs: int
    steps: int
    seconds: float
    rows: list
    seen: list
    counts: dict
    ddp: dict
    resumed_from: int = 0
    notes: list = field(default_factory=list)
    health: dict = field(default_factory=dict)

    def summary(self) -> str:
        last = self.rows[-1] if self.rows else {}
        loss = f", last loss {last['total']:.4f}" if last else ""
        return (f"reponet train: {self.epochs} epoch(s), {self.steps} step(s) in {self.seconds:.1f} s"
                f"{loss}; wrote {self.out}")


# ------------------------------------------------------------------------------------ batches

def _shard(n: int, world: int, rank: int, seed: int, epoch: int) -> list[int]:
    from torch.utils.data.distributed import DistributedSampler

    s = DistributedSampler(range(n), num_replicas=world, rank=rank, shuffle=True, seed=seed,
                           drop_last=False)
    s.set_epoch(epoch)
    return list(s)


def epoch_batches(n_a: int, n_b: int, *, batch_size: int, ratio: int, world_size: int, rank: int,
                  seed: int, epoch: int, steps_limit: int | None = None,
                  semi_batch: str = "release") -> list[list[tuple]]:
    """The batches of one epoch for one process: lists of ``(set, index)`` keys.

    Set 0 (``n_a`` samples, the labelled set) is sharded by ``DistributedSampler`` (shuffled with
    ``seed`` and ``epoch``; every process gets ``ceil(n_a / world_size)`` indices) and cut into
    steps. With ``b = batch_size / world_size`` and a second set (``n_b > 0``):

    * ``semi_batch="release"`` (default, the authors' release): each step holds ``b`` set-0
      samples (the labelled batch of a run without the second set) followed by
      ``max(1, b // ratio)`` set-1 samples (3:1 for ``ratio = 3``, e.g. 8 + 2);
    * ``semi_batch="split"`` (before the release's composition): ``b`` samples in all,
      ``b_a = round(b ratio / (ratio + 1))`` of set 0 and ``b - b_a`` of set 1 (e.g. 6 + 2).

    The set-1 samples come after the set-0 ones, taken from consecutive shuffled shards
    (sub-epochs ``epoch * 1000 + j``). The last step may be short (set 1 shrinks in proportion,
    keeping at least one). Without a second set every step holds ``b`` set-0 samples. Every
    process gets the same number of steps of the same sizes. ``steps_limit`` keeps the first
    steps only.
    """
    if semi_batch not in SEMI_BATCHES:
        raise PosebenchError(f"must be one of {', '.join(SEMI_BATCHES)}, got {semi_batch!r}",
                             field="semi-batch")
    if batch_size % world_size:
        raise PosebenchError(f"the batch size {batch_size} must be a multiple of the number of "
                             f"processes {world_size}", field="batch-size")
    b = batch_size // world_size
    if n_b > 0 and semi_batch == "split":
        b_a = int(round(b * ratio / (ratio + 1)))
        b_a = min(max(b_a, 1), b - 1)
        if b < 2:
            raise PosebenchError(f"a mixed batch needs at least 2 samples per process, got {b}",
                                 field="batch-size")
    else:
        b_a = b
    if b_a < 1:
        raise PosebenchError(f"batch size {batch_size} is too small", field="batch-size")
    idx_a = _shard(n_a, world_size, rank, seed, epoch)
    steps = [idx_a[i:i + b_a] for i in range(0, len(idx_a), b_a)]
    if steps_limit is not None:
        steps = steps[:int(steps_limit)]
    if n_b <= 0:
        return [[(0, i) for i in s] for s in steps]
    sizes = []
    for s in steps:
        if semi_batch == "release":
            sizes.append(max(1, len(s) // ratio))
        else:
            sizes.append(b - b_a if len(s) == b_a else max(1, int(round(len(s) / ratio))))
    need = sum(sizes)
    pool: list[int] = []
    j = 0
    while len(pool) < need:
        pool += _shard(n_b, world_size, rank, seed + 1, epoch * 1000 + j)
        j += 1
    out, k = [], 0
    for s, m in zip(steps, sizes):
        out.append([(0, i) for i in s] + [(1, i) for i in pool[k:k + m]])
        k += m
    return out


class _Samples:
    """Map-style source for the ``DataLoader``: key ``(set, index, epoch)`` -> sample dict."""

    def __init__(self, sets, seed: int):
        self.sets = sets
        self.seed = int(seed)

    def __len__(self) -> int:
        return sum(len(s) for s in self.sets)

    def __getitem__(self, key):
        s, i, epoch = key
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, int(epoch), int(s), int(i)]))
        return self.sets[s].sample(int(i), rng)


# ------------------------------------------------------------------------------------ processes

@dataclass
class _Dist:
    world_size: int = 1
    rank: int = 0
    local_rank: int = 0
    backend: str | None = None
    device: str = "cpu"

    @property
    def active(self) -> bool:
        return self.world_size > 1

    @property
    def main(self) -> bool:
        return self.rank == 0


def _setup_processes(device_opt: str) -> _Dist:
    import torch

    if device_opt not in ("auto", "cpu", "cuda"):
        raise PosebenchError(f"must be auto, cpu or cuda, got {device_opt!r}", field="device")
    if device_opt == "cuda" and not torch.cuda.is_available():
        raise PosebenchError("no CUDA device available", field="device")
    use_cuda = device_opt == "cuda" or (device_opt == "auto" and torch.cuda.is_available())
    world = int(os.environ.get("WORLD_SIZE", "1") or 1)
    if world <= 1:
        return _Dist(device="cuda" if use_cuda else "cpu")
    import torch.distributed as dist

    rank = int(os.environ["RANK"])
    local = int(os.environ.get("LOCAL_RANK", rank))
    backend = "nccl" if use_cuda else "gloo"
    device = "cpu"
    if use_cuda:
        torch.cuda.set_device(local)
        device = f"cuda:{local}"
    if not dist.is_initialized():
        dist.init_process_group(backend=backend)
    return _Dist(world_size=world, rank=rank, local_rank=local, backend=backend, device=device)


def _weights_hash(module) -> str:
    h = hashlib.sha256()
    for k, v in sorted(module.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def _average_buffers(module, world: int) -> None:
    import torch
    import torch.distributed as dist

    for b in module.buffers():
        if torch.is_floating_point(b):
            dist.all_reduce(b.data, op=dist.ReduceOp.SUM)
            b.data /= world


def _reduce_parts(parts: dict, n: int, n_lab: int, dist_info: _Dist) -> tuple[dict, int, int]:
    """Batch means of the loss terms over all processes (labelled terms weighted by the labelled
    counts, the others by the batch sizes)."""
    vals = {k: float(parts[k]) for k in _LOSS_KEYS}
    if not dist_info.active:
        return vals, n, n_lab
    import torch
    import torch.distributed as dist

    w = [0.0 if (k in _LABELLED_TERMS and (n_lab == 0 or not math.isfinite(vals[k])))
         else float(n_lab if k in _LABELLED_TERMS else n) for k in _LOSS_KEYS]
    v = [vals[k] * wi if wi else 0.0 for k, wi in zip(_LOSS_KEYS, w)]
    # on the process' device: nccl reduces CUDA tensors only
    t = torch.tensor(v + w + [float(n), float(n_lab)], dtype=torch.float64, device=dist_info.device)
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    t = t.cpu()
    L = len(_LOSS_KEYS)
    out = {k: (float(t[i] / t[L + i]) if float(t[L + i]) > 0 else float("nan"))
           for i, k in enumerate(_LOSS_KEYS)}
    return out, int(t[2 * L]), int(t[2 * L + 1])


# ------------------------------------------------------------------------------------ checkpoints

@dataclass
class Checkpoint:
    """A loaded ``checkpoint.pt``.

    Attributes: path, sha256 (of the file), category, mode, epoch (completed), config (a
    :class:`reponet.config.RePoNetConfig`), prior_vertices ``(M, 3)`` float64 (NOCS-normalised),
    prior_faces ``(F, 3)`` int64, state (the raw dict), options (dict).
    """

    path: Path
    sha256: str
    category: str
    mode: str
    epoch: int
    config: object
    prior_vertices: np.ndarray
    prior_faces: np.ndarray
    state: dict
    options: dict

    def model(self, device: str = "cpu", bn_domain: str = "labelled"):
        """A ``RePoNet`` with these weights, in eval mode. ``bn_domain="unlabelled"`` (a run
        trained with ``--batchnorm domain``) puts the second domain's batch-norm running
        statistics in place of the labelled domain's (:meth:`bn_domains`)."""
        from reponet.model import RePoNet

        m = RePoNet(self.config)
        m.load_state_dict(self.state["model"])
        if bn_domain != "labelled":
            doms = self.bn_domains()
            if bn_domain not in doms:
                raise PosebenchError(f"no batch-norm statistics for the {bn_domain!r} domain in this "
                                     f"checkpoint (it has: labelled{''.join(', ' + d for d in doms)}; "
                                     "train with --batchnorm domain)", file=self.path, field="bn-domain")
            _load_bn_stats(m, doms[bn_domain])
        return m.to(device).eval()

    def bn_domains(self) -> dict:
        """The extra batch-norm statistics of a ``--batchnorm domain`` run: ``{"unlabelled":
        {module name: {"running_mean", "running_var", "num_batches_tracked"}}}`` (else empty)."""
        return dict(self.state.get("bn_domains") or {})


def config_from_dict(d: dict):
    """A :class:`reponet.config.RePoNetConfig` from its ``to_dict()`` (lists become tuples)."""
    from reponet.config import LossWeights, RePoNetConfig

    kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in dict(d).items() if k != "loss"}
    if "nocs_detach" not in kw:  # written before the release's NOCS path: raw, not detached
        kw.update(nocs_detach=False, nocs_embed=())
    if "rotation_repr" not in kw:  # written before the 6D rotation head: a quaternion head
        kw["rotation_repr"] = "quat"
    kw["loss"] = LossWeights(**dict(d.get("loss", {})))
    return RePoNetConfig(**kw)


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def resolve_checkpoint_path(path) -> Path:
    """``RUN`` (a run folder) -> ``RUN/checkpoint.pt``; a ``.pt`` file as is."""
    p = Path(path)
    if p.is_dir():
        c = p / "checkpoint.pt"
        if not c.is_file():
            raise PosebenchError("not a run folder (no checkpoint.pt)", file=p)
        return c
    if not p.is_file():
        raise PosebenchError("no such checkpoint", file=p)
    return p


def load_checkpoint(path) -> Checkpoint:
    """Load a checkpoint (a run folder or a ``.pt`` file) with ``torch.load(weights_only=True)``.

    Raises:
        PosebenchError: missing, unreadable, or not a RePoNet checkpoint.
    """
    import torch

    p = resolve_checkpoint_path(path)
    try:
        state = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is one clear message
        raise PosebenchError(f"cannot read the checkpoint ({type(exc).__name__}: "
                             f"{str(exc).splitlines()[0][:160] if str(exc) else ''})", file=p) from None
    return _checkpoint_of(p, state)


def _checkpoint_of(p: Path, state) -> Checkpoint:
    """The :class:`Checkpoint` of a dict ``torch.load`` read from ``p`` (checked)."""
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise PosebenchError(f"not a RePoNet checkpoint (expected format {CHECKPOINT_FORMAT})", file=p)
    try:
        cfg = config_from_dict(state["config"])
    except (TypeError, ValueError, KeyError) as exc:
        raise PosebenchError(f"bad config in the checkpoint ({exc})", file=p, field="config") from None
    return Checkpoint(path=p, sha256=_sha256_file(p), category=str(state["category"]),
                      mode=str(state["mode"]), epoch=int(state["epoch"]), config=cfg,
                      prior_vertices=state["prior_vertices"].numpy().astype(np.float64),
                      prior_faces=state["prior_faces"].numpy().astype(np.int64),
                      state=state, options=dict(state.get("options", {})))


def checkpoint_state(model, category: str, mode: str, prior_vertices, prior_faces, *, epoch: int = 0,
                     step: int = 0, optimizer=None, scheduler=None, rows=None, options=None) -> dict:
    """The content of a ``checkpoint.pt`` (what :func:`load_checkpoint` reads).

    Args:
        model: a ``RePoNet``; category, mode: its category and training mode;
        prior_vertices: ``(M, 3)`` NOCS-normalised prior; prior_faces: ``(F, 3)``;
        epoch, step: epochs and steps completed; optimizer, scheduler: their states are kept
        when given; rows: the metrics rows; options: the training options record.
    """
    import torch

    return {
        "format": CHECKPOINT_FORMAT, "epoch": int(epoch), "step": int(step), "category": str(category),
        "mode": str(mode), "config": model.config.to_dict(), "model": model.state_dict(),
        "optimizer": None if optimizer is None else optimizer.state_dict(),
        "scheduler": None if scheduler is None else scheduler.state_dict(),
        "prior_vertices": torch.tensor(np.asarray(prior_vertices, dtype=np.float64)),
        "prior_faces": torch.tensor(np.asarray(prior_faces, dtype=np.int64)),
        "options": dict(options or {}), "rows": list(rows or []),
    }


def save_checkpoint(path, state: dict) -> Path:
    """Write a :func:`checkpoint_state` dict atomically; returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    _atomic_save(state, p)
    return p


def _atomic_save(obj, path: Path) -> None:
    import torch

    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _write_metrics(path: Path, rows: list) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(METRIC_COLUMNS), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) else v)
                    for k, v in ((k, r.get(k, float("nan"))) for k in METRIC_COLUMNS)})
    _write_text(path, buf.getvalue())


def plot_losses(rows: list, path, title: str = "") -> None:
    """``loss.png``: the total loss per step (and its epoch means), and every term on a log scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([r["step"] for r in rows], dtype=float)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    tot = np.array([r["total"] for r in rows], dtype=float)
    a1.plot(steps, tot, lw=0.8, color="0.6", label="per step")
    ep = np.array([r["epoch"] for r in rows])
    for e in np.unique(ep):
        sel = ep == e
        a1.plot(steps[sel].mean(), tot[sel].mean(), "o", color="C0", ms=4)
    a1.plot([], [], "o", color="C0", label="epoch mean")
    a1.set_ylabel("total loss")
    a1.legend(loc="upper right")
    a1.set_title(title)
    for k in ("rot", "center", "z", "scale", "nocs", "recon", "mask", "reg"):
        v = np.array([r[k] for r in rows], dtype=float)
        if np.isfinite(v).any() and np.nanmax(v) > 0:
            a2.plot(steps, v, lw=0.8, label=k)
    a2.set_yscale("log")
    a2.set_xlabel("step")
    a2.set_ylabel("loss term")
    a2.legend(loc="upper right", ncol=4, fontsize=8)
    fig.tight_layout()
    p = Path(path)
    tmp = p.with_name(p.stem + ".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    os.replace(tmp, p)


# ------------------------------------------------------------------------------------ training

def _check_options(o: TrainOptions) -> None:
    from posebench.records import NOCS_CATEGORIES
    from reponet.config import PRESETS

    if o.category not in NOCS_CATEGORIES:
        raise PosebenchError(f"unknown category {o.category!r} (known: {', '.join(NOCS_CATEGORIES)})",
                             field="category")
    if o.config not in PRESETS:
        raise PosebenchError(f"unknown preset {o.config!r} (known: {', '.join(PRESETS)})", field="config")
    if o.mode not in MODES:
        raise PosebenchError(f"unknown mode {o.mode!r} (known: {', '.join(MODES)})", field="mode")
    if not o.labelled:
        raise PosebenchError("needs at least one labelled root", field="labelled")
    if o.mode == "semi" and not o.unlabelled:
        raise PosebenchError("--mode semi needs --unlabelled DIR (or use --mode syn)", field="unlabelled")
    for name, ok in (("epochs", o.epochs >= 1), ("ratio", o.ratio >= 1), ("lr", o.lr > 0 and math.isfinite(o.lr)),
                     ("lr-step", o.lr_step >= 1), ("lr-gamma", 0 < o.lr_gamma <= 1),
                     ("min-points", o.min_points >= 1), ("workers", o.workers >= 0),
                     ("seed", not isinstance(o.seed, bool) and int(o.seed) >= 0)):
        if not ok:
            raise PosebenchError(f"invalid value {getattr(o, name.replace('-', '_'))!r}", field=name)
    if o.prior_frame not in ("box", "release"):
        raise PosebenchError(f"must be box or release, got {o.prior_frame!r}", field="prior-frame")
    if o.nocs_path not in ("release", "raw"):
        raise PosebenchError(f"must be release or raw, got {o.nocs_path!r}", field="nocs-path")
    for name in ("labelled_format", "unlabelled_format"):
        from reponet.data import LAYOUTS

        if getattr(o, name) not in ("auto", *LAYOUTS):
            raise PosebenchError(f"must be auto, {', '.join(LAYOUTS)}, got {getattr(o, name)!r}",
                                 field=name.replace("_", "-"))
    if not 0 < o.fraction <= 1:
        raise PosebenchError(f"must be in (0, 1], got {o.fraction!r}", field="fraction")
    if o.fraction_sample not in ("first", "uniform"):
        raise PosebenchError(f"must be first or uniform, got {o.fraction_sample!r}", field="fraction-sample")
    if o.warmup_epochs < 0 or o.quat_weight < 0 or not o.camera_box_scale >= 1:
        raise PosebenchError("--warmup-epochs and --quat-weight must be >= 0, --camera-box-scale >= 1",
                             field="warmup-epochs")
    from reponet.losses import NORMALISATIONS, WARMUP_MODES
    from reponet.pose_net import ROTATION_REPRS

    for name, allowed in (("warmup_terms", WARMUP_MODES), ("rotation_repr", ROTATION_REPRS),
                          ("rotation_init", ROTATION_INITS), ("semi_batch", SEMI_BATCHES),
                          ("loss_norm", NORMALISATIONS), ("batchnorm", BATCHNORM_MODES)):
        if getattr(o, name) not in allowed:
            raise PosebenchError(f"must be one of {', '.join(allowed)}, got {getattr(o, name)!r}",
                                 field=name.replace("_", "-"))
    if o.init_from is not None:
        resolve_checkpoint_path(o.init_from)
    if o.health_step is not None and (isinstance(o.health_step, bool) or int(o.health_step) < 2):
        raise PosebenchError(f"must be >= 2, got {o.health_step!r}", field="health-step")
    if not (o.health_rot_max >= 0 and math.isfinite(o.health_rot_max)):
        raise PosebenchError(f"must be a finite number >= 0 (0 disables), got {o.health_rot_max!r}",
                             field="health-rot-max")
    if o.backbone_weights is not None and not Path(o.backbone_weights).is_file():
        raise PosebenchError("no such file", file=o.backbone_weights, field="backbone-weights")
    if o.batch_size is not None and o.batch_size < 1:
        raise PosebenchError(f"must be >= 1, got {o.batch_size}", field="batch-size")
    if o.steps_per_epoch is not None and o.steps_per_epoch < 1:
        raise PosebenchError(f"must be >= 1, got {o.steps_per_epoch}", field="steps-per-epoch")
    if o.threads is not None and o.threads < 1:
        raise PosebenchError(f"must be >= 1, got {o.threads}", field="threads")


def prior_source(o: TrainOptions) -> str:
    """``release``, ``procedural`` or a mesh path: ``--prior`` if given, else ``procedural`` when
    the first labelled root is ``posebench synth`` output (a ``synth.json`` in it or its parent),
    else ``release`` (the authors' meshes, for real data)."""
    if o.prior is not None:
        return str(o.prior)
    r = Path(o.labelled[0])
    marks = (r / "synth.json", r.parent / "synth.json", r / "CAMERA" / "synth.json", r / "Real" / "synth.json")
    return "procedural" if any(m.is_file() for m in marks) else "release"


def _load_prior(o: TrainOptions):
    from reponet.prior import PRIOR_SOURCES, load_prior, normalise_prior, read_obj_mesh

    src = prior_source(o)
    if src in PRIOR_SOURCES:
        try:
            return load_prior(o.category, src, o.prior_frame if src == "release" else "box")
        except ValueError as exc:
            raise PosebenchError(str(exc), field="prior") from None
    try:
        v, f = read_obj_mesh(src)
        return (normalise_prior(v) if o.prior_frame == "box" else v), f
    except (ValueError, OSError) as exc:
        raise PosebenchError(f"cannot use this prior mesh ({exc})", file=o.prior) from None


_RUN_FILES = ("checkpoint.pt", "metrics.csv", "loss.png", "run.json", "losses.json")


def _prepare_out(o: TrainOptions, main: bool) -> tuple[Path, bool]:
    """The run folder and whether a checkpoint is to be resumed."""
    out = Path(o.out)
    if out.exists() and not out.is_dir():
        raise PosebenchError("exists and is not a folder", file=out)
    has = (out / "checkpoint.pt").is_file()
    if has and not o.resume and not o.force:
        raise PosebenchError("already holds a run (checkpoint.pt); pass --resume to continue it or "
                             "--force to start over", file=out)
    if has and o.force and not o.resume and main:
        for name in _RUN_FILES:
            (out / name).unlink(missing_ok=True)
        has = False
    if main:
        out.mkdir(parents=True, exist_ok=True)
    return out, has and o.resume


def train(o: TrainOptions) -> TrainResult:
    """Train one category's model (see the module docstring). Returns a :class:`TrainResult`.

    Raises:
        PosebenchError: bad options or data, a run folder in the way, a resume whose options
            differ from the checkpoint's, a failed health check (:func:`health_check`).
    """
    import torch
    from tqdm import tqdm

    from reponet.config import get_config
    from reponet.data import CropSpec, collate
    from reponet.losses import CHAMFER_NOCS_CATEGORIES, reponet_loss, symmetric_flags
    from reponet.model import RePoNet

    t_start = time.perf_counter()
    o.labelled = tuple(str(p) for p in ([o.labelled] if isinstance(o.labelled, (str, Path)) else o.labelled))
    _check_options(o)
    if o.batch_size is None:
        o.batch_size = DEFAULT_BATCH.get(o.config, 32)
    notes: list[str] = []
    if o.mode == "syn" and o.unlabelled:
        notes.append("--mode syn: --unlabelled is not read")
    D = _setup_processes(o.device)
    try:
        threads = o.threads or max(1, torch.get_num_threads() // D.world_size)
        torch.set_num_threads(int(threads))
        out, resuming = _prepare_out(o, D.main)
        if D.active:
            import torch.distributed as dist

            dist.barrier()

        cfg = get_config(o.config, **o.config_overrides())
        show = o.progress and D.main
        sets, counts, skipped = _training_sets(o, CropSpec.from_config(cfg, min_points=o.min_points),
                                               show)
        for s in sets:
            notes += s.notes

        prior_v, prior_f = _load_prior(o)
        device = torch.device(D.device)
        prior = torch.tensor(prior_v, dtype=torch.float32, device=device)
        faces = torch.tensor(prior_f, dtype=torch.int64, device=device)
        torch.manual_seed(int(o.seed))
        core = RePoNet(cfg).to(device)
        init_bn = None
        if o.init_from is not None and not resuming:
            init_bn = _init_from(o, core, notes)
        elif o.rotation_init == "data" and not resuming:
            R0 = data_rotation_init(sets, o.category)
            core.pose_heads.set_rotation_init(torch.as_tensor(R0, dtype=torch.float32))
            ang = math.degrees(math.acos(max(-1.0, min(1.0, (float(np.trace(R0)) - 1) / 2))))
            notes.append(f"rotation head starts at the labelled data's mean rotation ({ang:.1f} deg "
                         "from the identity)")
        if o.backbone_weights is not None and not resuming and o.init_from is None:
            from reponet.backbone import load_torchvision_resnet

            try:
                rep = load_torchvision_resnet(core.psp.encoder, o.backbone_weights)
            except (ValueError, RuntimeError, OSError) as exc:
                raise PosebenchError(f"cannot load these backbone weights ({exc})",
                                     file=o.backbone_weights, field="backbone-weights") from None
            notes.append(f"backbone: {rep['loaded']} tensors loaded from {o.backbone_weights}"
                         + (f" ({len(rep['ignored'])} classifier tensors ignored)" if rep["ignored"] else ""))
        elif o.backbone_weights is not None and o.init_from is not None and not resuming:
            notes.append("--backbone-weights ignored: --init-from gives every weight")
        domains = None
        if o.batchnorm == "domain":
            if len(sets) < 2:
                notes.append(f"--batchnorm domain: --mode {o.mode} reads one set only, so one set of "
                             "batch-norm statistics (as shared)")
            else:
                domains = _DomainStats(core, init_bn)
        opt = torch.optim.Adam(core.parameters(), lr=o.lr)
        sched = torch.optim.lr_scheduler.StepLR(opt, step_size=o.lr_step, gamma=o.lr_gamma)
        start_epoch, step, rows = 0, 0, []
        if resuming:
            start_epoch, step, rows = _resume(o, out / "checkpoint.pt", core, opt, sched, notes, domains)
        elif o.resume:
            notes.append("--resume: no checkpoint yet, started from scratch")
        model = _distributed(core, D, device)
        samples = _Samples(sets, o.seed)
        sym_cat = bool(symmetric_flags([o.category])[0])
        cham_cat = o.category in CHAMFER_NOCS_CATEGORIES
        info = _run_info(o, cfg, threads, D, counts, skipped, notes)
        seen: list = []
        n_b = len(sets[1]) if len(sets) > 1 else 0

        def plan(epoch):
            return epoch_batches(len(sets[0]), n_b, batch_size=o.batch_size, ratio=o.ratio,
                                 world_size=D.world_size, rank=D.rank, seed=o.seed, epoch=epoch,
                                 steps_limit=o.steps_per_epoch, semi_batch=o.semi_batch)

        total_steps = len(plan(0)) * o.epochs
        health_at = _health_step(o, total_steps)
        health = ({"status": "off", "reason": f"the run has {total_steps} steps (< {HEALTH_MIN_STEPS}; "
                   "--health-step N asks for a check)"} if health_at is None
                  else {"status": "pending", "step": health_at})
        if health_at is not None and step >= health_at:
            health = health_check(rows, health_at, o.health_rot_max, rise_max=_rise_max(o))
        if start_epoch >= o.epochs:
            notes.append(f"nothing to do: the run already has {start_epoch} epoch(s) (--epochs {o.epochs})")
        for epoch in range(start_epoch, o.epochs):
            torch.manual_seed(int(np.random.SeedSequence([o.seed, epoch, D.rank, 7]).generate_state(1)[0]))
            batches = plan(epoch)
            keyed = [[(s, i, epoch) for s, i in b] for b in batches]
            loader = torch.utils.data.DataLoader(samples, batch_sampler=keyed, collate_fn=collate,
                                                 num_workers=o.workers)
            lr = float(opt.param_groups[0]["lr"])
            bar = tqdm(total=len(keyed), desc=f"{o.category} {o.mode} epoch {epoch + 1}/{o.epochs}",
                       unit="step", disable=not show, leave=False, dynamic_ncols=True)
            model.train()
            if o.batchnorm == "frozen":
                for m in batchnorm_modules(core):
                    m.eval()
            warm = o.warmup_terms if epoch < o.warmup_epochs else False
            for keys, batch in zip(batches, loader):
                t0 = time.perf_counter()
                lab = batch["labelled"].to(device)
                tb = {k: (v.to(device) if torch.is_tensor(v) else v) for k, v in batch.items()}
                n_first = sum(1 for s, _ in keys if s == 0)
                if domains is not None and 0 < n_first < len(keys):
                    out_ = _forward_domains(core, model, domains, tb, prior, n_first)
                else:
                    out_ = model(tb["rgb"], tb["points"], tb["choose"], prior, tb["K"], tb["box"])
                sil = core.render(out_, faces, tb["K"], tb["box"])
                sym = torch.full((len(keys),), sym_cat, dtype=torch.bool, device=device)
                cham = torch.full((len(keys),), cham_cat, dtype=torch.bool, device=device)
                loss, parts = reponet_loss(out_, tb, sil, tb["mask"], lab, sym, cfg.loss, chamfer_nocs=cham,
                                           warmup=warm, normalise=o.loss_norm)
                if not torch.isfinite(loss):
                    raise RuntimeError(f"non-finite loss at epoch {epoch + 1}, step {step + 1} "
                                       f"(samples {batch['image_id']}): {parts}")
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                step += 1
                seen += [(s, i) for s, i in keys]
                vals, n_all, n_lab = _reduce_parts(parts, len(keys), int(lab.sum()), D)
                row = {"epoch": epoch + 1, "step": step, "lr": lr, "samples": n_all, "labelled": n_lab,
                       "seconds": time.perf_counter() - t0}
                row.update(vals)
                rows.append(row)
                bar.update(1)
                bar.set_postfix(loss=f"{vals['total']:.4f}", refresh=False)
                if step == health_at:
                    health = health_check(rows, step, o.health_rot_max, rise_max=_rise_max(o))
                    if not health["passed"]:
                        bar.close()
                        if D.main:
                            _write_losses(out, rows, health, o)
                            _write_metrics(out / "metrics.csv", rows)
                        raise PosebenchError(f"health check failed at step {step}: "
                                             f"{'; '.join(health['failures'])} (per-step losses in "
                                             "losses.json; --health-rot-max 0 turns the rotation check off)",
                                             file=out)
            bar.close()
            sched.step()
            if D.active:
                _average_buffers(core, D.world_size)
                if domains is not None:
                    domains.swap(core)
                    _average_buffers(core, D.world_size)
                    domains.swap(core)
            if D.main:
                _save_epoch(o, out, core, opt, sched, prior_v, prior_f, D, epoch + 1, step, rows, domains)
                _write_losses(out, rows, health, o)
                info.update({"epochs_done": epoch + 1, "steps": step, "health": health,
                             "seconds_this_call": time.perf_counter() - t_start})
                _write_text(out / "run.json", json.dumps(info, indent=2, default=str) + "\n")
            if D.active:
                import torch.distributed as dist

                dist.barrier()
        ddp = _check_replicas(core, D, out, info)
        return TrainResult(model=core, out=out, epochs=max(start_epoch, o.epochs), steps=step,
                           seconds=time.perf_counter() - t_start, rows=rows, seen=seen,
                           counts=counts, ddp=ddp, resumed_from=start_epoch, notes=notes, health=health)
    finally:
        if D.active:
            import torch.distributed as dist

            if dist.is_initialized():
                dist.destroy_process_group()


# ------------------------------------------------------------------------------ rotation start

def data_rotation_init(sets, category: str) -> np.ndarray:
    """The rotation head's data start ``(3, 3)``: :func:`reponet.pose_net.mean_rotation` of the
    ground-truth rotations of every labelled set (as the losses see them: canonicalised for the
    y-symmetric categories when the sets canonicalise), y-symmetric mean for
    :data:`reponet.losses.SYMMETRIC_CATEGORIES`."""
    from reponet.losses import SYMMETRIC_CATEGORIES
    from reponet.pose_net import mean_rotation

    Rs = [s.rotation(i) for s in sets if s.labelled for i in range(len(s))]
    return mean_rotation(np.stack(Rs), y_symmetric=category in SYMMETRIC_CATEGORIES)


def _init_from(o: TrainOptions, core, notes: list):
    """``--init-from``: the weights (and batch-norm statistics) of a checkpoint, a kept epoch's
    weights file or a ``bn-adapt`` output; returns the checkpoint's second-domain statistics (or
    None). The optimiser, scheduler and step count start afresh."""
    import torch

    p = resolve_checkpoint_path(o.init_from)
    try:
        raw = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001
        raise PosebenchError(f"cannot read the checkpoint ({type(exc).__name__})", file=p,
                             field="init-from") from None
    fmt = raw.get("format") if isinstance(raw, dict) else None
    doms = None
    if fmt == CHECKPOINT_FORMAT:
        ck = _checkpoint_of(p, raw)                 # the file read once
        sd, what = ck.state["model"], f"{ck.category} {ck.mode} epoch {ck.epoch}"
        doms = ck.bn_domains().get("unlabelled")
        if ck.category != o.category:
            notes.append(f"--init-from: the checkpoint is a {ck.category} model, this run trains {o.category}")
        if ck.config.rotation_repr != core.config.rotation_repr:
            raise PosebenchError(f"the checkpoint's rotation head is {ck.config.rotation_repr!r}, this run's "
                                 f"{core.config.rotation_repr!r} (pass --rotation-repr "
                                 f"{ck.config.rotation_repr})", file=p, field="init-from")
    elif fmt == CHECKPOINT_FORMAT + "+weights":
        sd, what = raw["model"], f"kept weights of epoch {raw.get('epoch')}"
    else:
        raise PosebenchError(f"not a RePoNet checkpoint (expected format {CHECKPOINT_FORMAT})", file=p,
                             field="init-from")
    try:
        core.load_state_dict(sd)
    except RuntimeError as exc:
        first = " ".join(str(exc).split())[:200]
        raise PosebenchError(f"its network does not match this run's config ({first})", file=p,
                             field="init-from") from None
    notes.append(f"--init-from: weights of {p} ({what}); fresh optimiser and schedule")
    return doms


# ------------------------------------------------------------------------------ batch norm

def batchnorm_modules(model) -> list:
    """The batch-norm layers of ``model`` (``torch.nn.modules.batchnorm._BatchNorm``)."""
    from torch.nn.modules.batchnorm import _BatchNorm

    return [m for m in model.modules() if isinstance(m, _BatchNorm)]


_BN_BUFFERS = ("running_mean", "running_var", "num_batches_tracked")


def _tracked_batchnorm(model) -> dict:
    """``{module name: layer}`` of the batch-norm layers of ``model`` that keep running
    statistics."""
    from torch.nn.modules.batchnorm import _BatchNorm

    return {n: m for n, m in model.named_modules() if isinstance(m, _BatchNorm) and m.track_running_stats}


def _bn_stats(model) -> dict:
    """``{module name: {buffer: tensor copy}}`` of every batch-norm layer with running stats."""
    return {n: {b: getattr(m, b).detach().clone() for b in _BN_BUFFERS}
            for n, m in _tracked_batchnorm(model).items()}


def _load_bn_stats(model, stats: dict) -> None:
    mods = _tracked_batchnorm(model)
    if set(mods) != set(stats):
        raise PosebenchError("the batch-norm statistics do not match the network's layers")
    for n, m in mods.items():
        for b in _BN_BUFFERS:
            getattr(m, b).copy_(stats[n][b])


class _DomainStats:
    """The second domain's batch-norm running statistics (``--batchnorm domain``): kept here and
    swapped with the model's buffers around the second domain's forward pass (the tensors are
    exchanged, not copied: a batch-norm layer's backward may need the running-statistics
    tensors of its forward unchanged). The model's own buffers hold the labelled (first)
    domain's. Under DDP only the first domain's buffers are broadcast at each step; both
    domains' are averaged over the ranks at every epoch end."""

    def __init__(self, core, init=None):
        self.stats = _bn_stats(core) if init is None else {n: {b: t.clone() for b, t in d.items()}
                                                            for n, d in init.items()}
        dev = next(core.parameters()).device
        for d in self.stats.values():
            for b in d:
                d[b] = d[b].to(dev)

    def swap(self, core) -> None:
        for n, m in _tracked_batchnorm(core).items():
            mine = self.stats[n]
            for b in _BN_BUFFERS:
                cur = m._buffers[b]
                m._buffers[b] = mine[b]
                mine[b] = cur

    def state(self) -> dict:
        return {"unlabelled": {n: {b: t.detach().cpu().clone() for b, t in d.items()}
                               for n, d in self.stats.items()}}

    def load(self, state: dict) -> None:
        u = (state or {}).get("unlabelled")
        if u is None:
            raise PosebenchError("the checkpoint has no second-domain batch-norm statistics "
                                 "(its run did not use --batchnorm domain)", field="batchnorm")
        for n, d in u.items():
            for b, t in d.items():
                self.stats[n][b] = t.to(self.stats[n][b].device).clone()


def _forward_domains(core, model, domains: _DomainStats, tb: dict, prior, n_first: int) -> dict:
    """``--batchnorm domain``: the first ``n_first`` rows (set 0) and the rest (set 1) in two
    forward passes, each batch-norm layer normalising each with its own batch statistics and
    updating that domain's running statistics; the outputs concatenated in batch order. The
    first pass runs the bare model, the second the (possibly DDP-wrapped) one, so DDP prepares
    its gradient reduction once per step."""
    import torch

    def part(sl):
        return [tb[k][sl] for k in ("rgb", "points", "choose")] + [prior] + [tb[k][sl] for k in ("K", "box")]

    a = core(*part(slice(0, n_first)))
    domains.swap(core)
    try:
        b = model(*part(slice(n_first, None)))
    finally:
        domains.swap(core)
    return {k: torch.cat([a[k], b[k]], dim=0) for k in a}


def reestimate_batchnorm(model, batches, prior) -> int:
    """Re-estimate the batch-norm running statistics of ``model`` on ``batches`` without training.

    Every batch-norm layer is reset and put in train mode with ``momentum=None`` (a cumulative
    average: each batch's statistics count equally), the rest of the network in eval mode
    (no dropout); forward passes under ``torch.no_grad()``; no weight changes. Afterwards the
    momenta and train/eval modes are restored.

    Args:
        model: a ``RePoNet``.
        batches: an iterable of :func:`reponet.data.collate` dicts (``rgb``, ``points``,
            ``choose``, ``K``, ``box``; labels not needed).
        prior: ``(M, 3)`` prior vertices (a tensor on the model's device).

    Returns:
        The number of samples seen.
    """
    import torch

    bns = batchnorm_modules(model)
    saved = [(m.momentum, m.training) for m in bns]
    was = model.training
    n = 0
    try:
        model.eval()
        for m in bns:
            m.reset_running_stats()
            m.momentum = None
            m.train()
        dev = next(model.parameters()).device
        with torch.no_grad():
            for b in batches:
                t = {k: b[k].to(dev) for k in ("rgb", "points", "choose", "K", "box")}
                model(t["rgb"], t["points"], t["choose"], prior, t["K"], t["box"])
                n += int(t["rgb"].shape[0])
    finally:
        for m, (mom, tr) in zip(bns, saved):
            m.momentum = mom
        model.train(was)
        for m, (mom, tr) in zip(bns, saved):
            m.train(tr)
    if n == 0:
        raise PosebenchError("no batch to re-estimate the batch-norm statistics on")
    return n


@dataclass
class BNAdaptReport:
    """What :func:`bn_adapt` did: the checkpoint written, its source, and what the statistics
    came from (``samples`` frames of ``data``, or the stored ``domain``)."""

    out: Path
    source: Path
    data: str | None
    domain: str | None
    samples: int
    notes: list

    def summary(self) -> str:
        how = (f"re-estimated on {self.samples} crops of {self.data}" if self.data
               else f"the {self.domain} domain's statistics")
        return f"reponet bn-adapt: batch-norm statistics of {self.source}: {how}; wrote {self.out}"


def bn_adapt(checkpoint, out, *, data=None, domain: str | None = None, data_format: str = "auto",
             batch_size: int = 16, max_frames: int | None = None, seed: int = 0,
             min_points: int = 50, camera_box_scale: float = 1.5, threads: int = 1,
             overwrite: bool = False, progress: bool = False) -> BNAdaptReport:
    """A copy of ``checkpoint`` whose batch-norm running statistics come from ``data`` (a data
    folder read as unlabelled crops of the checkpoint's category, :func:`reestimate_batchnorm`)
    or from a stored ``domain`` (``"unlabelled"``: the second domain of a ``--batchnorm domain``
    run). The weights are unchanged; ``options["bn_adapt"]`` records what was done. The result
    loads with :func:`load_checkpoint` (``predict``, ``export``, ``--init-from``)."""
    import torch

    from reponet.data import CropSpec, TrainingSet, collate

    if (data is None) == (domain is None):
        raise PosebenchError("give exactly one of --data DIR and --domain unlabelled", field="data")
    outp = Path(out)
    if outp.exists() and not overwrite:
        raise PosebenchError("exists (pass --force to replace it)", file=outp)
    if batch_size < 1:
        raise PosebenchError(f"must be >= 1, got {batch_size}", field="batch-size")
    torch.set_num_threads(int(threads))
    ck = load_checkpoint(checkpoint)
    notes: list = []
    n = 0
    if domain is not None:
        model = ck.model(bn_domain=domain)
    else:
        model = ck.model()
        spec = CropSpec.from_config(ck.config, min_points=min_points)
        ds = TrainingSet(data, ck.category, spec, labelled=False, seed=seed, progress=progress,
                         layout=data_format, camera_box_scale=camera_box_scale,
                         desc=f"scan {ck.category}")
        notes += ds.notes
        idx = list(range(len(ds)))[: (None if max_frames is None else int(max_frames))]

        def batches():
            for i in range(0, len(idx), batch_size):
                yield collate([ds.sample(j, np.random.default_rng(np.random.SeedSequence([seed, j])))
                               for j in idx[i:i + batch_size]])

        prior = torch.tensor(ck.prior_vertices, dtype=torch.float32)
        n = reestimate_batchnorm(model, batches(), prior)
    state = dict(ck.state)
    state["model"] = model.state_dict()
    opts = dict(state.get("options") or {})
    opts["bn_adapt"] = {"source": str(ck.path), "source_sha256": ck.sha256,
                        "data": None if data is None else str(Path(data).resolve()),
                        "domain": domain, "samples": n}
    state["options"] = opts
    save_checkpoint(outp, state)
    return BNAdaptReport(out=outp, source=ck.path, data=None if data is None else str(data), domain=domain,
                         samples=n, notes=notes)


# ------------------------------------------------------------------------------ health checks

def _health_step(o: TrainOptions, total_steps: int) -> int | None:
    """The step of the health check: ``--health-step`` if given (None if the run never gets
    there), else ``min(200, total)`` for runs of at least :data:`HEALTH_MIN_STEPS` steps."""
    if o.health_step is not None:
        return int(o.health_step) if int(o.health_step) <= total_steps else None
    return min(200, total_steps) if total_steps >= HEALTH_MIN_STEPS else None


def health_check(rows: list, step: int, rot_max: float, window: int = HEALTH_WINDOW,
                 rise_max: float = 0.0) -> dict:
    """The training health check at ``step`` over the metrics rows up to it.

    With ``w = min(window, step // 2)`` (two windows that do not overlap):

    * **rotation**: the mean rotation loss ``rot`` over the last ``w`` steps must be below
      ``rot_max`` (skipped when ``rot_max`` is 0). ``rot`` is measured on the labelled rows at
      every step, whether or not a warm-up leaves the pose term out of the total;
    * **falling loss**: the mean ``objective`` (the loss with every weight on, so a warm-up's end
      does not count as a rise) over the last ``w`` steps must be below its mean over the first
      ``w`` steps, times ``1 + rise_max`` (``rise_max`` 0: it must fall; a fine-tune from a
      converged model, whose loss starts near its floor, may stay level: ``train`` uses 0.1
      with ``--init-from``).

    Returns ``{"status": "passed" | "failed", "passed", "step", "window", "rot_mean_last",
    "rot_max", "objective_mean_first", "objective_mean_last", "failures": [one sentence each]}``.
    """
    rs = [r for r in rows if int(r["step"]) <= step]
    w = max(1, min(int(window), step // 2))

    def mean(key, part):
        v = np.array([float(r.get(key, float("nan"))) for r in part], dtype=float)
        v = v[np.isfinite(v)]
        return float(v.mean()) if v.size else float("nan")

    rot = mean("rot", rs[-w:])
    first, last = mean("objective", rs[:w]), mean("objective", rs[-w:])
    failures = []
    if rot_max > 0 and not rot < rot_max:
        failures.append(f"the rotation loss (mean of the last {w} steps) is {rot:.4f}, not below "
                        f"--health-rot-max {rot_max:g}")
    if rise_max > 0 and not last <= first * (1.0 + rise_max):
        failures.append(f"the loss rose by more than {100 * rise_max:g} % (mean of the last {w} steps "
                        f"{last:.4f}, of the first {w} steps {first:.4f})")
    elif rise_max <= 0 and not last < first:
        failures.append(f"the loss did not fall (mean of the last {w} steps {last:.4f}, of the first "
                        f"{w} steps {first:.4f})")
    return {"status": "failed" if failures else "passed", "passed": not failures, "step": int(step),
            "window": w, "rot_mean_last": _finite_or_none(rot), "rot_max": float(rot_max),
            "objective_mean_first": _finite_or_none(first), "objective_mean_last": _finite_or_none(last),
            "rise_max": float(rise_max), "failures": failures}


#: ``--init-from`` runs: the loss may end this much above its start and pass the health check.
FINETUNE_RISE_MAX = 0.1


def _rise_max(o) -> float:
    """The health check's allowed rise of the loss: 0 (it must fall) from scratch,
    :data:`FINETUNE_RISE_MAX` for a fine-tune (``--init-from``)."""
    return FINETUNE_RISE_MAX if getattr(o, "init_from", None) else 0.0


def _finite_or_none(v):
    v = float(v)
    return v if math.isfinite(v) else None


def losses_record(rows: list, health: dict | None = None) -> dict:
    """The content of ``losses.json``: every loss term's trajectory (``steps``: per-step lists
    ``step``, ``epoch``, ``lr`` and one per term; ``epochs``: per-epoch means of every term) and
    the health-check record. Non-finite values (a term without labelled rows) are ``null``."""
    terms = [k for k in _LOSS_KEYS]
    steps = {"step": [int(r["step"]) for r in rows], "epoch": [int(r["epoch"]) for r in rows],
             "lr": [float(r["lr"]) for r in rows]}
    for k in terms:
        steps[k] = [_finite_or_none(r.get(k, float("nan"))) for r in rows]
    epochs = []
    for e in sorted({int(r["epoch"]) for r in rows}):
        sel = [r for r in rows if int(r["epoch"]) == e]
        means = {}
        for k in terms:
            v = np.array([float(r.get(k, float("nan"))) for r in sel], dtype=float)
            v = v[np.isfinite(v)]
            means[k] = float(v.mean()) if v.size else None
        epochs.append({"epoch": e, "steps": len(sel), "mean": means})
    return {"format": "reponet-losses/1", "terms": terms, "epochs": epochs, "steps": steps,
            "health": dict(health or {})}


def _write_losses(out: Path, rows: list, health: dict, o: TrainOptions) -> None:
    rec = losses_record(rows, health)
    rec["health_options"] = {"health_step": o.health_step, "health_rot_max": o.health_rot_max,
                             "window": HEALTH_WINDOW}
    _write_text(out / "losses.json", json.dumps(rec, indent=1, allow_nan=False) + "\n")


def _training_sets(o: TrainOptions, spec, show: bool):
    """``(sets, counts, skipped)``: the labelled set, and the second set of ``semi`` (unlabelled)
    and ``sup`` (real labelled) runs, with their frame counts and skipped frames."""
    from reponet.data import TrainingSet

    from reponet.data import ColorJitter

    common = {"seed": o.seed, "progress": show, "cache": int(o.cache_frames),
              "camera_box_scale": o.camera_box_scale, "jitter": ColorJitter() if o.jitter else None,
              "canonical_symmetry": o.canonical_symmetry}
    sets = [TrainingSet(o.labelled, o.category, spec, labelled=True, layout=o.labelled_format,
                        desc=f"scan labelled {o.category}", **common)]
    second = o.unlabelled if o.mode in ("semi", "sup") else None
    if second:
        sets.append(TrainingSet(second, o.category, spec, labelled=(o.mode == "sup"),
                                layout=o.unlabelled_format, fraction=o.fraction,
                                fraction_sample=o.fraction_sample,
                                desc=f"scan second set {o.category}", **common))
    counts = {"labelled": dict(sets[0].counts)}
    skipped = {"labelled": sets[0].skipped}
    if second:
        key = "unlabelled" if o.mode == "semi" else "real_labelled"
        counts[key] = dict(sets[1].counts)
        skipped[key] = sets[1].skipped
    return sets, counts, skipped


def _resume(o: TrainOptions, path: Path, core, opt, sched, notes: list, domains=None):
    """Load a run's checkpoint into the model, optimiser and scheduler (and the second domain's
    batch-norm statistics); ``(epoch, step, rows)``. Refuses a resume whose identity options
    differ from the checkpoint's."""
    ck = load_checkpoint(path)
    mine, theirs = o.identity(), ck.options.get("identity", {})
    # options added after a checkpoint was written count as the values that reproduce it
    theirs = {**TrainOptions.LEGACY_IDENTITY, **theirs}
    diff = [k for k in mine if _norm(mine[k]) != _norm(theirs.get(k))]
    if diff:
        k = diff[0]
        raise PosebenchError(f"--resume with a different {k} than the run's "
                             f"({theirs.get(k)!r} in the checkpoint, {mine[k]!r} now)",
                             file=ck.path, field=k)
    core.load_state_dict(ck.state["model"])
    if domains is not None:
        domains.load(ck.bn_domains())
    opt.load_state_dict(ck.state["optimizer"])
    sched.load_state_dict(ck.state["scheduler"])
    start_epoch, step = ck.epoch, int(ck.state["step"])
    notes.append(f"resumed from epoch {start_epoch} ({ck.path})")
    return start_epoch, step, [dict(r) for r in ck.state["rows"]]


def _distributed(core, D, device):
    """The model the steps run: ``core`` itself, or wrapped in DDP when several processes train."""
    if not D.active:
        return core
    import warnings

    from torch.nn.parallel import DistributedDataParallel as DDP

    # mkldnn's 1x1-conv gradients come in another memory layout than DDP's buckets: a
    # copy per step, harmless (and the message would repeat on every rank)
    warnings.filterwarnings("ignore", message="Grad strides do not match bucket view strides")

    return DDP(core, device_ids=[D.local_rank] if device.type == "cuda" else None)


def _run_info(o: TrainOptions, cfg, threads: int, D, counts: dict, skipped: dict, notes: list) -> dict:
    """The ``run.json`` record (``notes`` is shared: later notes show up in it)."""
    import torch

    from posebench import __version__

    return {
        "format": "reponet-run/1", "category": o.category, "mode": o.mode, "config_name": o.config,
        "config": cfg.to_dict(), "options": {k: v for k, v in asdict(o).items()},
        "identity": o.identity(), "batch_size": o.batch_size,
        "per_process_batch": o.batch_size // D.world_size, "threads": int(threads),
        "device": D.device, "counts": counts, "skipped": skipped, "notes": notes,
        "prior": prior_source(o), "prior_frame": o.prior_frame,
        "ddp": {"world_size": D.world_size, "backend": D.backend}, "versions": {
            "posebench": __version__, "torch": torch.__version__},
    }


def _save_epoch(o: TrainOptions, out: Path, core, opt, sched, prior_v, prior_f, D, epochs_done: int,
                step: int, rows: list, domains=None) -> None:
    """After an epoch (main process): the checkpoint, the kept epoch weights, metrics and plot."""
    state = checkpoint_state(core, o.category, o.mode, prior_v, prior_f, epoch=epochs_done,
                             step=step, optimizer=opt, scheduler=sched, rows=rows,
                             options={"identity": o.identity(), "batch_size": o.batch_size,
                                      "world_size": D.world_size})
    if domains is not None:
        state["bn_domains"] = domains.state()
    _atomic_save(state, out / "checkpoint.pt")
    if o.keep_epochs:
        (out / "epochs").mkdir(exist_ok=True)
        _atomic_save({"format": CHECKPOINT_FORMAT + "+weights", "epoch": epochs_done,
                      "model": core.state_dict()}, out / "epochs" / f"epoch_{epochs_done:03d}.pt")
    _write_metrics(out / "metrics.csv", rows)
    plot_losses(rows, out / "loss.png", f"RePoNet {o.config} {o.category} ({o.mode})")


def _check_replicas(core, D, out: Path, info: dict) -> dict:
    """The run's DDP record; with several processes, whether their weights ended identical
    (recorded in ``run.json`` too)."""
    ddp = {"world_size": D.world_size, "rank": D.rank, "backend": D.backend}
    if D.active:
        import torch.distributed as dist

        hashes = [None] * D.world_size
        dist.all_gather_object(hashes, _weights_hash(core))
        ddp["weights_identical"] = len(set(hashes)) == 1
        if D.main and (out / "run.json").is_file():
            info["ddp"].update(ddp)
            _write_text(out / "run.json", json.dumps(info, indent=2, default=str) + "\n")
    return ddp


def _norm(v):
    """Compare option values across torch.save / JSON round trips (tuples become lists)."""
    return [_norm(x) for x in v] if isinstance(v, (list, tuple)) else v


def options_fields() -> tuple[str, ...]:
    """Names of :class:`TrainOptions` fields (for the CLI)."""
    return tuple(f.name for f in fields(TrainOptions))
