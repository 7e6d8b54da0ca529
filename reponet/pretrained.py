"""The shipped pretrained RePoNet models (package data, ``reponet/weights/``).

Layout: ``reponet/weights/<category>/checkpoint.pt`` (weights only, in the format of
:func:`reponet.train.load_checkpoint`; no optimiser state) and ``model.onnx`` (its export,
:func:`reponet.export.export_onnx`), and ``MANIFEST.json``::

    {"format": "reponet-pretrained/1",
     "models": {"<category>": {"checkpoint": "<category>/checkpoint.pt", "checkpoint_sha256": ...,
                               "onnx": "<category>/model.onnx", "onnx_sha256": ...,
                               "bytes": ..., "mode": "syn", "preset": "tiny", "epochs": ...,
                               "steps": ..., "training": {...}}},
     "recipe": {...}}

``training`` is what :func:`package` was given: the exact commands (data generation with its
seeds, ``reponet train``), the data counts, the final loss terms, the health-check record.
Every file is hash-pinned: :func:`shipped_models` refuses (one-line :class:`PosebenchError`) a
file whose SHA-256 is not the manifest's, so a corrupted or replaced package never predicts.

The ONNX files alone are enough for inference (``onnx`` and ``onnxruntime``, no torch):
``posebench baseline reponet --dataset synth --data-root DIR --out PREDS``
(:mod:`reponet.method`) or ``reponet predict --checkpoint pretrained ...``. Nothing here imports
torch at module level.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from posebench.errors import PosebenchError

__all__ = ["PRETRAINED_DIR", "MANIFEST_NAME", "MANIFEST_FORMAT", "read_manifest", "shipped_models",
           "package", "sha256_file"]

PRETRAINED_DIR = Path(__file__).resolve().parent / "weights"
MANIFEST_NAME = "MANIFEST.json"
MANIFEST_FORMAT = "reponet-pretrained/1"


def sha256_file(path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def read_manifest(root=None) -> dict:
    """The manifest of a pretrained folder (default: the shipped one).

    Raises:
        PosebenchError: missing or not a manifest.
    """
    root = Path(root) if root is not None else PRETRAINED_DIR
    f = root / MANIFEST_NAME
    if not f.is_file():
        raise PosebenchError("no pretrained RePoNet models here (no MANIFEST.json)", file=root)
    from posebench.jsonio import read_json

    m = read_json(f, what="pretrained manifest")
    if not isinstance(m, dict) or m.get("format") != MANIFEST_FORMAT or not isinstance(m.get("models"), dict):
        raise PosebenchError(f"not a pretrained-models manifest (expected format {MANIFEST_FORMAT})",
                             file=f)
    return m


def shipped_models(engine: str = "onnx", root=None, categories=None) -> dict:
    """``{category: reponet.predict.ModelSpec}`` of the shipped models, every file checked
    against its manifest hash.

    Args:
        engine: ``onnx`` (the ``.onnx`` files only: no torch needed) or ``torch`` (the
            checkpoints).
        root: another pretrained folder (default :data:`PRETRAINED_DIR`).
        categories: only these (each must be shipped).

    Raises:
        PosebenchError: no manifest, a requested category not shipped, a missing file or one
            whose SHA-256 differs from the manifest's.
    """
    from reponet.predict import ModelSpec

    root = Path(root) if root is not None else PRETRAINED_DIR
    man = read_manifest(root)
    have = list(man["models"])
    want = list(categories) if categories else have
    missing = [c for c in want if c not in man["models"]]
    if missing:
        raise PosebenchError(f"no pretrained RePoNet model for {', '.join(missing)} (shipped: "
                             f"{', '.join(have) or 'none'})", field="categories")
    out = {}
    for c in want:
        rec = man["models"][c]
        key = "onnx" if engine == "onnx" else "checkpoint"
        p = root / rec[key]
        if not p.is_file():
            raise PosebenchError(f"the pretrained {c} model's {key} file is missing", file=p)
        got = sha256_file(p)
        if got != rec[f"{key}_sha256"]:
            raise PosebenchError(f"SHA-256 {got[:12]}... is not the manifest's "
                                 f"{rec[key + '_sha256'][:12]}...: the file was changed or damaged",
                                 file=p)
        meta = {"category": c, "mode": rec.get("mode"), "epoch": rec.get("epochs"),
                "config": rec["config"], "checkpoint_sha256": rec["checkpoint_sha256"]}
        out[c] = (ModelSpec(category=c, onnx=p, meta=meta) if engine == "onnx"
                  else ModelSpec(category=c, checkpoint=p, meta=meta))
    return out


def package(run_dir, category: str, training: dict, root=None) -> dict:
    """Put a trained run into a pretrained folder: its weights without the optimiser state as
    ``<category>/checkpoint.pt``, its ONNX export as ``<category>/model.onnx`` (checked against
    torch), and the manifest entry (hashes, sizes, config, ``training``). Returns the entry.

    Needs torch and onnx (the packaging side only).
    """
    import onnx

    from posebench.fileio import write_atomic
    from reponet.export import export_onnx
    from reponet.train import load_checkpoint, save_checkpoint

    root = Path(root) if root is not None else PRETRAINED_DIR
    ck = load_checkpoint(run_dir)
    if ck.category != category:
        raise PosebenchError(f"the run is a {ck.category} model, not {category}", file=run_dir)
    dst = root / category
    dst.mkdir(parents=True, exist_ok=True)
    state = dict(ck.state)
    state["optimizer"] = None
    state["scheduler"] = None
    rows = state.get("rows") or []
    state["rows"] = []              # the trajectory lives in the manifest's training record
    state["options"] = {k: v for k, v in state.get("options", {}).items() if k != "identity"}
    ckpt = save_checkpoint(dst / "checkpoint.pt", state)
    # the export records the checkpoint it came from: as a path inside the package
    export_onnx(ckpt, dst / "model.onnx")
    m = onnx.load(str(dst / "model.onnx"))
    for p in m.metadata_props:
        if p.key == "reponet":
            meta = json.loads(p.value)
            meta["checkpoint"] = f"{category}/checkpoint.pt"
            p.value = json.dumps(meta)
    tmp = dst / "model.onnx.tmp"
    onnx.save(m, str(tmp))
    os.replace(tmp, dst / "model.onnx")
    entry = {
        "checkpoint": f"{category}/checkpoint.pt", "checkpoint_sha256": sha256_file(ckpt),
        "onnx": f"{category}/model.onnx", "onnx_sha256": sha256_file(dst / "model.onnx"),
        "bytes": ckpt.stat().st_size + (dst / "model.onnx").stat().st_size,
        "mode": ck.mode, "preset": ck.config.name, "epochs": ck.epoch,
        "steps": int(ck.state.get("step", len(rows))), "config": ck.config.to_dict(),
        "training": training,
    }
    try:
        man = read_manifest(root)
    except PosebenchError:
        man = {"format": MANIFEST_FORMAT, "models": {}}
    man["models"][category] = entry
    man["models"] = dict(sorted(man["models"].items()))
    write_atomic(root / MANIFEST_NAME, json.dumps(man, indent=1) + "\n")
    return entry
