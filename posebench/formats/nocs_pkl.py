"""NOCS-lineage per-image results pickles (NOCS, Shape-Prior/SPD and forks, Wild6D).

Reading rules (``docs/format.md``; ``docs/protocols.md``, section *Legacy protocols:
specification*):

- A file holds one dict per image, or a list of such dicts. Keys used: ``gt_class_ids``,
  ``gt_RTs``, ``gt_scales``, ``gt_handle_visibility`` (optional, default all 1, as the legacy
  scripts do), ``pred_class_ids``, ``pred_RTs``, ``pred_scales``, ``pred_scores``; the 2D boxes
  and anything else are ignored. Scalars where arrays are expected (``pred_scores = 1.0``,
  ``gt_handle_visibility = 1``, ``gt_class_ids = 3``) are broadcast to the number of boxes,
  which is given by the ``*_RTs`` arrays (a single ``(4, 4)`` matrix is one box; ``None`` or an
  empty array is no box).
- Both pose conventions, also mixed in one file: ``RT[:3, :3] = s*R`` with NOCS-normalised
  scales, or a pure ``[R|t]`` with metric scales. ``BoxTable.R/t/size`` get the metric box
  (``R = M / cbrt(det M)``, ``size = scale * cbrt(det M)``); ``BoxTable.RT/scale`` keep the
  matrices and scales exactly as stored (float32 values are converted to float64 exactly).
  Identity matrices (failed alignments) are kept as they are and counted.
- Class ids ``1..6`` are ``bottle, bowl, camera, can, laptop, mug``. Id ``0`` (background) is
  ignored and counted, as the legacy per-class loops never look at it; any other id is an error.
  For ``wild6d`` the class ids are unreliable: the category is taken from the file name (the
  official script evaluates one category folder at a time and overwrites the ids) and every GT
  handle counts as visible (as the official script sets it).
- ``image_id`` comes from the file name (``posebench.datasets.ids.image_id_from_result_name``:
  ``results_test_scene_1_0000.pkl`` -> ``scene_1/0000``, ``results_val_00000_0000.pkl`` ->
  ``00000/0000``, ``results_bottle_0001_1_12.pkl`` -> ``bottle/0001/1/12``); a file name outside
  the dataset's legacy naming gives ``<stem without results_>``. For a file holding a list, the
  id of entry ``i`` comes from its ``image_path`` (NOCS stores it) if present, else it is
  ``<file id>#<i>`` (``i`` from 0).
- A folder is searched recursively for ``results_*.pkl`` (the legacy scripts' glob); other files
  are skipped and counted. Files are read in sorted relative-path order; that order, then the
  order inside each file, is the order of frames and boxes. An empty folder is an empty
  submission; a folder of other files only (no ``results_*.pkl``) is an error.

Every file goes through :mod:`posebench.formats.safe_pickle`. Writing (the inverse, and files the
legacy scripts load) is :mod:`posebench.formats.nocs_pkl_write`; :func:`write_results` is
re-exported here.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Iterable

import numpy as np

from posebench.datasets.ids import (
    image_id_from_image_path,
    image_id_from_result_name,
    legacy_result_name,
)
from posebench.errors import PosebenchError, list_folder
from posebench.formats.checks import box_problems, metric_from_legacy
from posebench.formats.safe_pickle import safe_load
from posebench.records import NOCS_CATEGORIES, BoxTable

if TYPE_CHECKING:   # imported when first asked for (module __getattr__)
    from posebench.formats.nocs_pkl_write import write_results


def __getattr__(name):
    """``write_results``: the writer (:mod:`posebench.formats.nocs_pkl_write`), re-exported and
    imported when first asked for (reading does not need it)."""
    if name == "write_results":
        from posebench.formats.nocs_pkl_write import write_results

        return write_results
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["NocsResults", "find_result_files", "read_results", "parse_result", "write_results",
           "REQUIRED_KEYS"]

#: Keys every results dict must have (``gt_handle_visibility`` is optional).
REQUIRED_KEYS: tuple[str, ...] = ("gt_class_ids", "gt_RTs", "gt_scales", "pred_class_ids",
                                  "pred_RTs", "pred_scales", "pred_scores")


@dataclass
class NocsResults:
    """What :func:`read_results` found: frames (one per image), GT and predictions.

    ``gt`` / ``pred`` rows are grouped by frame in the order of ``frames``; ``counts`` holds
    ``files_read``, ``files_skipped``, ``frames``, ``gt_objects``, ``predictions``,
    ``gt_ignored_background``, ``pred_ignored_background``, ``pred_identity_pose``,
    ``image_id_from_stem`` and, with ``problems``, ``gt_objects_invalid`` /
    ``pred_rows_invalid``.
    """

    frames: list
    gt: BoxTable
    pred: BoxTable
    files: list = field(default_factory=list)
    skipped: list = field(default_factory=list)
    counts: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)


def find_result_files(path) -> tuple[list[Path], list[str]]:
    """``(files, skipped)``: the ``results_*.pkl`` under ``path`` (recursive, sorted by relative
    path) and the other files found there (relative paths; ``meta.json`` is not listed).
    A single file is returned as it is, whatever its name."""
    p = Path(path)
    if p.is_file():
        return [p], []
    if not p.is_dir():
        raise PosebenchError("no such file or folder", file=p)
    from posebench.fileio import check_inside

    list_folder(p)  # an unreadable folder is an error, not an empty submission
    files, skipped = [], []
    links: set = set()
    for rel in sorted(_walk_files(p, links=links)):
        name = rel.rpartition("/")[2]
        if name.startswith("results_") and name.lower().endswith(".pkl"):
            if rel in links:  # a link out of the submission is refused (folders reached
                check_inside(p / rel, p)  # through links are never entered)
            files.append(p / rel)
        elif rel != "meta.json":
            skipped.append(rel)
    return files, skipped


def _walk_files(root: Path, prefix: str = "", links: set | None = None):
    """Relative posix paths of every non-folder entry under ``root`` (files, symbolic links,
    also dangling or to folders, which are not entered, FIFOs and other special files, which
    the reader then refuses by name rather than skipping them silently), with one ``scandir``
    per folder instead of a ``stat`` per path (20x faster on 2754 REAL275 pickles). An
    unreadable subfolder is an error, not an empty part of the submission. ``links`` (a set)
    receives the entries that are symbolic links: every other entry lies inside ``root``."""
    try:
        with os.scandir(root) as it:
            entries = list(it)
    except OSError as err:
        raise PosebenchError(f"cannot list the folder ({err.strerror or err}); a submission "
                             "folder that cannot be read is an error", file=root) from None
    for e in entries:
        if e.is_dir(follow_symlinks=False):
            yield from _walk_files(Path(e.path), f"{prefix}{e.name}/", links)
        else:
            if links is not None and e.is_symlink():
                links.add(prefix + e.name)
            yield prefix + e.name


def read_results(path, *, dataset: str, categories: Iterable[str] | None = None,
                 problems: list | None = None) -> NocsResults:
    """Read a folder of per-image results pickles (or one pickle).

    Args:
        path: folder (searched recursively for ``results_*.pkl``) or a single pickle file.
        dataset: ``real275``, ``camera25``, ``wild6d`` or ``synth`` (id scheme and class rules).
        categories: categories kept (default: the six NOCS classes); boxes of other classes are
            ignored and counted (``*_ignored_category``).
        problems: ``None`` to raise the first problem (in file order), or a list collecting
            every problem (offending boxes are then dropped and counted).

    Returns:
        :class:`NocsResults`.

    Files are unpickled and their structure checked in blocks of :data:`READ_CHUNK` files
    (over forked workers, :mod:`posebench.parallel`, from :data:`PARALLEL_MIN_FILES` files on;
    the same result for any job count); duplicates are then decided in file order and the pose
    and value checks and the metric conversion run once, vectorised, over all boxes of all
    files (2754 REAL275 files: ~0.6 s in one process, ~0.4 s on two cores).
    """
    files, skipped = find_result_files(path)
    if skipped and not files:
        # an empty folder is an empty submission; a folder of other files is the wrong folder
        shown = ", ".join(skipped[:4]) + (f" and {len(skipped) - 4} more" if len(skipped) > 4
                                          else "")
        raise PosebenchError(f"holds no results_*.pkl files (found: {shown}); give the folder "
                             "of per-image results pickles (searched recursively) or one pickle",
                             file=path)
    counts = {"files_read": 0, "files_skipped": len(skipped), "frames": 0, "gt_objects": 0,
              "predictions": 0, "gt_ignored_background": 0, "pred_ignored_background": 0,
              "gt_ignored_category": 0, "pred_ignored_category": 0, "pred_identity_pose": 0,
              "image_id_from_stem": 0, "gt_objects_invalid": 0, "pred_rows_invalid": 0}
    notes: list[str] = []
    if skipped:
        shown = ", ".join(skipped[:5]) + (
            f" and {len(skipped) - 5} more" if len(skipped) > 5 else ""
        )
        notes.append(f"{path}: not read (not results_*.pkl): {shown}")
    cats = tuple(categories) if categories is not None else NOCS_CATEGORIES
    found = _Found()
    seen: dict[str, str] = {}
    entries: list[_Entry] = []
    blocks, kept = [], []
    for block in _read_blocks(files, dataset):
        blocks.append(block)
        keep = np.zeros(len(block.entries), dtype=bool)
        for ev in block.events:
            if ev[0] == "error":
                found.add(ev[1], ev[2])
                continue
            if ev[0] == "read":
                counts["files_read"] += 1
                continue
            _, key, iid, how, errs, e_idx, dup_field = ev
            if how == "stem":
                counts["image_id_from_stem"] += 1
            if iid in seen:  # a later file with an image already read: nothing else of it counts
                found.add(key, PosebenchError(f"image '{iid}' appears twice (also in "
                                              f"{seen[iid]})", file=str(files[key[0]]),
                                              field=dup_field))
                continue
            for err in errs:
                found.add(key, err)
            if e_idx < 0:
                continue
            seen[iid] = str(files[key[0]])
            entries.append(block.entries[e_idx])
            keep[e_idx] = True
        kept.append(keep)
    gt, pred = _finish(entries, cats, counts, found, _Packed.join(blocks, kept))
    found.report(problems)
    frames = [e.image_id for e in entries]
    counts["frames"] = len(frames)
    counts["gt_objects"] = len(gt)
    counts["predictions"] = len(pred)
    if counts["image_id_from_stem"]:
        notes.append(f"{counts['image_id_from_stem']} result file(s) are not named like the "
                     f"{dataset} legacy files ({legacy_result_name(dataset, _example(dataset))}); "
                     "their image_id is the file name without 'results_'")
    return NocsResults(frames=frames, gt=gt, pred=pred, files=[str(f) for f in files],
                       skipped=skipped, counts=counts, notes=notes)


#: Files per work item of the reader (fixed: the same blocks for any job count).
READ_CHUNK = 128
#: From this many files on, blocks are read in forked workers when there are several jobs
#: (below it, starting the workers costs more than they save).
PARALLEL_MIN_FILES = 512


class _Block:
    """What reading a run of files gave, in file order: ``events`` (plain tuples, see
    :func:`_read_block`), the entries read (``sides`` moved into ``packed``) and their arrays
    concatenated (:class:`_Packed`): a few large arrays cross the process boundary instead of
    ten small ones per file."""

    def __init__(self, events, entries, packed):
        self.events, self.entries, self.packed = events, entries, packed


class _Packed:
    """Per side (``gt``, ``pred``): the entries' arrays ``RT, scale, ids, hv, score``
    concatenated, and ``lens`` (rows per entry)."""

    KEYS = ("RT", "scale", "ids", "hv", "score")
    EMPTY = {"RT": (4, 4), "scale": (3,), "ids": (), "hv": (), "score": ()}

    def __init__(self, sides):
        self.sides = sides

    @classmethod
    def of(cls, entries):
        sides = {}
        for side in ("gt", "pred"):
            parts = [e.sides[side] for e in entries]
            d = {k: (np.concatenate([p[k] for p in parts]) if parts
                     else np.zeros((0,) + cls.EMPTY[k])) for k in cls.KEYS}
            d["lens"] = np.array([p["RT"].shape[0] for p in parts], dtype=np.int64)
            sides[side] = d
        return cls(sides)

    @classmethod
    def join(cls, blocks, kept):
        """The rows of the kept entries of every block, in block order."""
        sides = {}
        for side in ("gt", "pred"):
            got = {k: [] for k in cls.KEYS + ("lens",)}
            for b, keep in zip(blocks, kept):
                d = b.packed.sides[side]
                rows = np.repeat(keep, d["lens"])
                for k in cls.KEYS:
                    got[k].append(d[k] if rows.all() else d[k][rows])
                got["lens"].append(d["lens"][keep])
            sides[side] = {k: (np.concatenate(v) if v else
                               np.zeros((0,) + cls.EMPTY.get(k, ()),
                                        dtype=np.int64 if k == "lens" else float))
                           for k, v in got.items()}
        return cls(sides)


def _read_block(files, lo, hi, dataset) -> _Block:
    """Unpickle (allow-list) and check files ``lo:hi``. Events, in order: ``("error", key, err)``
    (an unreadable file or a top level that is not a dict), ``("read",)`` (a file read) and
    ``("entry", key, image_id, how, errors, entry index or -1, field of a duplicate)`` per results
    dict. Whether an image id repeats an earlier one is decided by the caller, over all blocks
    in order (the entry's own problems count only when it does not)."""
    events, entries = [], []
    for fi in range(lo, hi):
        f = files[fi]
        src = str(f)
        try:
            obj = safe_load(f)
        except PosebenchError as err:
            events.append(("error", (fi, -1), err))
            continue
        events.append(("read",))
        if isinstance(obj, dict):
            dicts, is_list = [obj], False
        elif isinstance(obj, (list, tuple)):
            dicts, is_list = list(obj), True
        else:
            events.append(("error", (fi, -1), PosebenchError(
                f"expected a dict of NOCS results (or a list of such dicts), got "
                f"{type(obj).__name__}", file=src)))
            continue
        for k, d in enumerate(dicts):
            prefix = f"[{k}]." if is_list else ""
            if not isinstance(d, dict):
                events.append(("error", (fi, k), PosebenchError(
                    f"expected a dict of NOCS results, got {type(d).__name__}", file=src,
                    field=f"[{k}]")))
                continue
            iid, how = _image_id(dataset, f, d, k, is_list)
            own = _Found()
            entry = _extract(d, dataset=dataset, image_id=iid, source=src, prefix=prefix,
                             key=(fi, k), found=own)
            e_idx = -1
            if entry is not None:
                e_idx = len(entries)
                entries.append(entry)
            events.append(("entry", (fi, k), iid, how, [err for _, _, err in own.items], e_idx,
                           prefix.rstrip(".") or None))
    packed = _Packed.of(entries)
    for e in entries:
        e.sides = None
    return _Block(events, entries, packed)


def _read_blocks(files, dataset) -> list:
    """:func:`_read_block` over runs of :data:`READ_CHUNK` files, in forked workers
    (:func:`posebench.parallel.map_ordered`) from :data:`PARALLEL_MIN_FILES` files on; the
    blocks, hence everything read from them, are the same for any job count."""
    from posebench.parallel import map_ordered

    bounds = [(lo, min(lo + READ_CHUNK, len(files))) for lo in range(0, len(files), READ_CHUNK)]
    if len(files) < PARALLEL_MIN_FILES:
        return [_read_block(files, lo, hi, dataset) for lo, hi in bounds]
    return map_ordered(lambda b: _read_block(files, b[0], b[1], dataset), bounds)


def parse_result(d: dict, *, dataset: str, image_id: str, source: str,
                 categories: Iterable[str] = NOCS_CATEGORIES, counts: dict | None = None,
                 problems: list | None = None, field_prefix: str = ""):
    """Turn one results dict into ``(gt, pred)`` :class:`BoxTable` s for frame ``image_id``.

    Same rules as :func:`read_results`. Returns ``None`` if the dict is unusable (with
    ``problems``: the problem was collected).
    """
    counts = counts if counts is not None else {}
    found = _Found()
    entry = _extract(d, dataset=dataset, image_id=image_id, source=source, prefix=field_prefix,
                     key=(0, 0), found=found)
    out = _finish([entry] if entry is not None else [], tuple(categories), counts, found)
    found.report(problems)
    return None if entry is None else out


class _Found:
    """Problems keyed for file order: ``(file index, entry, side, row)``; report sorted."""

    def __init__(self):
        self.items: list = []

    def add(self, key, err):
        self.items.append((tuple(key), len(self.items), err))

    def report(self, problems):
        ordered = [err for _, _, err in sorted(self.items, key=lambda x: (x[0], x[1]))]
        if problems is None:
            if ordered:
                raise ordered[0]
            return
        problems.extend(ordered)


@dataclass
class _Entry:
    image_id: str
    source: str
    prefix: str
    key: tuple
    folder_cat: str | None
    sides: dict  # "gt" / "pred" -> {"RT", "scale", "ids", "hv", "score"}


def _extract(d: dict, *, dataset, image_id, source, prefix, key, found) -> _Entry | None:
    """Structural checks of one results dict; the arrays of both sides, or ``None``."""
    missing = [k for k in REQUIRED_KEYS if k not in d]
    if missing:
        for k in missing:
            found.add(key, PosebenchError(
                f"missing key in the results dict (keys present: {', '.join(sorted(map(str, d)))})",
                file=source, field=prefix + k))
        return None
    folder_cat = None
    from posebench.datasets.registry import get_dataset

    if get_dataset(dataset).category_from_file_name:
        folder_cat = get_dataset(dataset).category_of_image_id(image_id)
        if folder_cat not in NOCS_CATEGORIES:
            found.add(key, PosebenchError(
                f"cannot take the category from the file name (image_id '{image_id}'); Wild6D "
                "results files are named results_<cat>_<obj>_<seq>_<frame>.pkl", file=source))
            return None
    col = _KeyedCollector(found, key)
    sides = {}
    for side in ("gt", "pred"):
        RT = _array(d, f"{side}_RTs", source, prefix + f"{side}_RTs", col, kind="RT")
        sc = _array(d, f"{side}_scales", source, prefix + f"{side}_scales", col, kind="scale")
        ids = _array(d, f"{side}_class_ids", source, prefix + f"{side}_class_ids", col, kind="per")
        if RT is False or sc is False or ids is False:
            return None
        RT = np.zeros((0, 4, 4)) if RT is None else RT
        sc = np.zeros((0, 3)) if sc is None else sc
        ids = np.zeros(0) if ids is None else ids
        n = RT.shape[0]
        if sc.shape[0] != n:
            col.add(PosebenchError(f"has {sc.shape[0]} entries but {side}_RTs has {n}",
                                   file=source, field=prefix + f"{side}_scales"))
            return None
        if n == 0 and ids.ndim == 1 and ids.size:
            col.add(PosebenchError(f"{ids.size} class ids but no {side}_RTs", file=source,
                                   field=prefix + f"{side}_RTs"))
            return None
        ids = _broadcast(ids, n, source, prefix + f"{side}_class_ids", col)
        if ids is None:
            return None
        if side == "gt":
            hv = _array(d, "gt_handle_visibility", source, prefix + "gt_handle_visibility", col,
                        kind="per")
            if hv is False:
                return None
            hv = np.ones(n) if hv is None else _broadcast(hv, n, source,
                                                          prefix + "gt_handle_visibility", col)
            if hv is None:
                return None
            score = np.ones(n)
        else:
            sco = _array(d, "pred_scores", source, prefix + "pred_scores", col, kind="per")
            if sco is None:
                col.add(PosebenchError("is None", file=source, field=prefix + "pred_scores"))
                return None
            if sco is False:
                return None
            score = _broadcast(sco, n, source, prefix + "pred_scores", col)
            if score is None:
                return None
            hv = np.ones(n)
        sides[side] = {"RT": RT, "scale": sc, "ids": ids, "hv": hv, "score": score}
    return _Entry(image_id, source, prefix, key, folder_cat, sides)


class _KeyedCollector:
    def __init__(self, found, key):
        self.found, self.key = found, key

    def add(self, err):
        self.found.add(self.key, err)


def _finish(entries: list, cats: tuple, counts: dict, found, packed=None) -> tuple:
    """Class ids, metric boxes and value checks for all boxes at once; ``(gt, pred)``.
    ``packed``: the entries' arrays (:class:`_Packed`; default: from ``entries``)."""
    packed = _Packed.of(entries) if packed is None else packed
    out = []
    for s_i, side in enumerate(("gt", "pred")):
        d = packed.sides[side]
        lens = d["lens"]
        n = int(lens.sum())
        ent = np.repeat(np.arange(len(entries)), lens)
        local = np.arange(n) - np.repeat(np.cumsum(lens) - lens, lens)
        RT, sc, ids, hv, score = (d[k] for k in _Packed.KEYS)
        folder = np.array([e.folder_cat for e in entries], dtype=object)[ent] if n else \
            np.zeros(0, dtype=object)

        def add(i, fld, msg):
            e = entries[ent[i]]
            found.add(e.key + (s_i, int(local[i])),
                      PosebenchError(msg, file=e.source, row=int(local[i]) + 1,
                                     field=e.prefix + fld))

        ignored = np.zeros(n, dtype=bool)
        invalid = np.zeros(n, dtype=bool)
        use_folder = np.array([f is not None for f in folder], dtype=bool)
        nonint = ~use_folder & (~np.isfinite(ids) | (ids != np.round(ids)))
        for i in np.flatnonzero(nonint):
            add(i, f"{side}_class_ids", f"class id must be an integer, got {ids[i]}")
        invalid |= nonint
        ids_i = np.where(np.isfinite(ids) & ~nonint, np.round(np.nan_to_num(ids)), -1).astype(
            np.int64
        )
        bg = ~use_folder & ~invalid & (ids_i == 0)
        counts[f"{side}_ignored_background"] = (counts.get(f"{side}_ignored_background", 0)
                                                + int(bg.sum()))
        ignored |= bg
        oor = ~use_folder & ~invalid & ~ignored & ((ids_i < 0) | (ids_i > len(NOCS_CATEGORIES)))
        for i in np.flatnonzero(oor):
            add(i, f"{side}_class_ids", f"class id {ids_i[i]} is not a NOCS class (1..6 = "
                f"{', '.join(NOCS_CATEGORIES)}; 0 = background)")
        invalid |= oor
        lut = np.array([""] + list(NOCS_CATEGORIES), dtype=object)
        names = np.where(use_folder, folder, lut[np.clip(ids_i, 0, len(NOCS_CATEGORIES))])
        if side == "gt":
            hv = np.where(use_folder, 1.0, hv)  # Wild6D: every handle visible (official script)
        other = ~invalid & ~ignored & ~np.isin(names, np.array(cats, dtype=object))
        counts[f"{side}_ignored_category"] = (counts.get(f"{side}_ignored_category", 0)
                                              + int(other.sum()))
        ignored |= other

        R, t, size, pose_probs = metric_from_legacy(RT, sc)
        rt_fld = f"{side}_RTs"
        nm = {"R": rt_fld, "t": rt_fld, "size": f"{side}_scales", "score": "pred_scores"}
        probs = [(i, rt_fld, m) for i, _, m in pose_probs]
        probs += box_problems(R, t, size, score=score if side == "pred" else None, names=nm)
        if side == "gt":
            probs += [(int(i), "gt_handle_visibility", f"must be 0 or 1, got {hv[i]:.6g}")
                      for i in np.flatnonzero(~((hv == 0) | (hv == 1)))]
        for i, fld, msg in probs:
            if not ignored[i]:
                add(i, fld, msg)
                invalid[i] = True
        keep = ~ignored & ~invalid
        if side == "pred":
            ident = keep & np.all(RT == np.eye(4), axis=(1, 2))
            counts["pred_identity_pose"] = counts.get("pred_identity_pose", 0) + int(ident.sum())
        invalid_key = "gt_objects_invalid" if side == "gt" else "pred_rows_invalid"
        counts[invalid_key] = counts.get(invalid_key, 0) + int(invalid.sum())
        idx = np.flatnonzero(keep)
        image_ids = [entries[ent[i]].image_id for i in idx]
        sources = [f"{entries[ent[i]].source}:{entries[ent[i]].prefix}{side}[{int(local[i])}]"
                   for i in idx]
        out.append(BoxTable.from_poses(image_ids, names[idx], R[idx], t[idx], size[idx],
                                       score=score[idx], handle_visible=(hv[idx] != 0),
                                       RT=RT[idx], scale=sc[idx], source=sources))
    return out[0], out[1]


def _example(dataset):
    return {"real275": "scene_1/0000", "camera25": "00000/0000"}.get(dataset, "bottle/0001/1/12")


def _image_id(dataset, f: Path, d: dict, k: int, is_list: bool) -> tuple[str, str]:
    stem = f.name[:-4] if f.name.lower().endswith(".pkl") else f.name
    from_name = image_id_from_result_name(dataset, stem)
    if not is_list:
        if from_name:
            return from_name, "name"
        ip = d.get("image_path")
        if isinstance(ip, str) and image_id_from_image_path(dataset, ip):
            return image_id_from_image_path(dataset, ip), "image_path"
        return (stem[len("results_"):] if stem.startswith("results_") else stem), "stem"
    ip = d.get("image_path")
    if isinstance(ip, str) and image_id_from_image_path(dataset, ip):
        return image_id_from_image_path(dataset, ip), "image_path"
    base = from_name or (stem[len("results_"):] if stem.startswith("results_") else stem)
    return f"{base}#{k}", ("name" if from_name else "stem")


def _array(d, key, src, fld, col, *, kind):
    """Fetch ``d[key]`` as an array of the expected kind; ``False`` on a reported problem."""
    v = d.get(key)
    if v is None:
        return None
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        col.add(PosebenchError(f"expected numbers, got {type(v).__name__}", file=src, field=fld))
        return False
    if kind == "RT":
        if a.size == 0:
            return np.zeros((0, 4, 4))
        if a.shape == (4, 4):
            return a[None]
        if a.ndim == 3 and a.shape[1:] == (4, 4):
            return a
        col.add(PosebenchError(f"expected shape (N, 4, 4), got {a.shape}", file=src, field=fld))
        return False
    if kind == "scale":
        if a.size == 0:
            return np.zeros((0, 3))
        if a.shape == (3,):
            return a[None]
        if a.ndim == 2 and a.shape[1] == 3:
            return a
        col.add(PosebenchError(f"expected shape (N, 3), got {a.shape}", file=src, field=fld))
        return False
    # per-box scalars: () or (N,)
    if a.ndim == 0 or a.ndim == 1:
        return a
    if a.ndim == 2 and 1 in a.shape:
        return a.reshape(-1)
    col.add(PosebenchError(f"expected a scalar or shape (N,), got {a.shape}", file=src, field=fld))
    return False


def _broadcast(a, n, src, fld, col):
    if a.ndim == 0:
        return np.full(n, float(a))
    if a.shape[0] != n:
        col.add(PosebenchError(f"has {a.shape[0]} entries but there are {n} boxes", file=src,
                               field=fld))
        return None
    return a
