"""Where the scored ground truth came from: the ``data`` block of a score file.

A score file names the *protocol* and the *dataset* (layout, image ids, category list) it was
scored under; ``--dataset wild6d`` accepts ``posebench synth`` data because the two share a
layout. The ``data`` block says what the GT actually was, so that no table, board or site page
presents numbers on generated data as numbers on the real benchmark::

    "data": {"source": "synth", "scored_as": "wild6d", "synthetic": true,
             "synth": {"preset": "wild", "split": "test", "seed": 0, "videos_per_category": 1,
                       "frames_per_video": 3, "categories": [...], "format_version": ...,
                       "generator": "posebench 0.x", "command": "posebench synth OUT ..."}}

``source`` is ``"synth"`` when the data root (or its parent, for ``OUT/test_set``) holds a
``synth.json`` written by ``posebench synth``; otherwise the dataset's name (``"wild6d"``,
``"real275"``, ...): what the folder's layout claims, which posebench cannot verify further.
For results pickles, which carry their own GT, ``source`` is the dataset name and
``gt_from`` is ``"pickles"``. Score files written before this block existed are read as
``source`` = their ``dataset`` (:func:`source_of`).
"""
from __future__ import annotations

import json
import shlex
from pathlib import Path

#: The ``name`` field ``posebench synth`` writes into ``synth.json``.
SYNTH_NAME = "posebench synth"


def find_synth_json(data_root) -> Path | None:
    """``synth.json`` of the ``posebench synth`` output that ``data_root`` lies in (the root
    itself for a train split, its parent for ``OUT/test_set``), or ``None``."""
    if data_root is None:
        return None
    root = Path(data_root)
    for folder in (root, root.parent):
        cand = folder / "synth.json"
        try:
            if cand.is_file():
                return cand
        except OSError:
            return None
    return None


def _read(path: Path) -> dict | None:
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return info if isinstance(info, dict) and info.get("name") == SYNTH_NAME else None


def _split_of(info: dict, root: Path, sj: Path) -> tuple[str | None, dict]:
    """The split of ``info`` that ``root`` is (``test_set`` -> test, the folder itself -> a
    train split), as ``(name, record)``."""
    splits = info.get("splits") if isinstance(info.get("splits"), dict) else {}
    here = "." if root.resolve() == sj.parent.resolve() else root.name
    for name, rec in splits.items():
        if isinstance(rec, dict) and rec.get("root", ".") == here:
            return str(name), rec
    return None, {}


def synth_command(preset: str, split: str | None, rec: dict, layout: str | None = None) -> str:
    """The ``posebench synth`` command line that writes this split (``OUT`` for the folder)."""
    args = ["posebench", "synth", "OUT"]
    if preset and preset != "wild":
        args += ["--preset", str(preset)]
    if split and split != "test":
        args += ["--split", str(split)]
    if layout and layout != "wild6d":
        args += ["--layout", str(layout)]
    args += ["--seed", str(rec.get("seed", 0))]
    if "videos_per_category" in rec:
        args += ["--videos", str(rec["videos_per_category"])]
    if "frames_per_video" in rec:
        args += ["--frames", str(rec["frames_per_video"])]
    cats = rec.get("categories")
    if isinstance(cats, list) and cats:
        args += ["--categories", *map(str, cats)]
    if rec.get("keyframes_every") is not None:
        args += ["--keyframes-every", str(rec["keyframes_every"])]
    if rec.get("clean_masks"):
        args += ["--clean-masks"]
    if rec.get("labelled") is False and layout not in (None, "wild6d"):
        args += ["--no-labels"]
    return shlex.join(args)


def data_provenance(dataset: str, data_root, gt_from: str = "data root") -> dict:
    """The ``data`` block for GT read from ``data_root`` under ``dataset`` (see the module
    docstring). Reads at most one small ``synth.json``; never fails (an unreadable
    ``synth.json`` counts as no ``synth.json``)."""
    out: dict = {"source": str(dataset), "scored_as": str(dataset), "synthetic": False}
    if gt_from != "data root":
        out["gt_from"] = gt_from
    sj = find_synth_json(data_root) if gt_from == "data root" else None
    info = _read(sj) if sj is not None else None
    if info is None:
        if str(dataset) == "synth":      # synth named explicitly, its synth.json gone
            out["synthetic"] = True
        return out
    split, rec = _split_of(info, Path(data_root), sj)
    synth = {"preset": info.get("preset"), "split": split,
             "format_version": info.get("format_version"), "generator": info.get("generator")}
    for key in ("seed", "videos_per_category", "frames_per_video", "categories", "frames",
                "clean_masks", "keyframes_every"):
        if key in rec:
            synth[key] = rec[key]
    synth["command"] = synth_command(info.get("preset"), split, rec, info.get("layout"))
    out.update(source="synth", synthetic=True, synth=synth)
    return out


def source_of(score: dict) -> str:
    """The data source of a score-file dict: ``data.source``, else (older files) its
    ``dataset``."""
    data = score.get("data")
    if isinstance(data, dict) and isinstance(data.get("source"), str):
        return data["source"]
    return str(score.get("dataset"))


def is_synthetic(score: dict) -> bool:
    """Whether a score-file dict was scored on generated data."""
    data = score.get("data")
    if isinstance(data, dict) and isinstance(data.get("synthetic"), bool):
        return data["synthetic"]
    return source_of(score) == "synth"
