"""NOCS-lineage per-image results pickles (NOCS, Shape-Prior/SPD and forks, Wild6D).

Reading rules (``docs/format.md``, ``/work/shared/specs/legacy-protocols.md``):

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
  order inside each file, is the order of frames and boxes.

Every file goes through :mod:`posebench.formats.safe_pickle`.
"""
from __future__ import annotations

import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import numpy as np

from posebench.datasets.ids import (
    canonical_category,
    image_id_from_image_path,
    image_id_from_result_name,
    legacy_result_name,
)
from posebench.errors import PosebenchError
from posebench.formats.checks import box_problems, metric_from_legacy
from posebench.formats.safe_pickle import safe_load
from posebench.records import NOCS_CATEGORIES, BoxTable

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


class _Collector:
    def __init__(self, problems):
        self.problems = problems

    def add(self, err):
        if self.problems is None:
            raise err
        self.problems.append(err)


def find_result_files(path) -> tuple[list[Path], list[str]]:
    """``(files, skipped)``: the ``results_*.pkl`` under ``path`` (recursive, sorted by relative
    path) and the other files found there (relative paths; ``meta.json`` is not listed).
    A single file is returned as it is, whatever its name."""
    p = Path(path)
    if p.is_file():
        return [p], []
    if not p.is_dir():
        raise PosebenchError("no such file or folder", file=p)
    files, skipped = [], []
    for f in sorted((q for q in p.rglob("*") if q.is_file()),
                    key=lambda q: q.relative_to(p).as_posix()):
        rel = f.relative_to(p).as_posix()
        if f.name.startswith("results_") and f.suffix.lower() == ".pkl":
            files.append(f)
        elif rel != "meta.json":
            skipped.append(rel)
    return files, skipped


def read_results(path, *, dataset: str, categories: Iterable[str] | None = None,
                 problems: list | None = None) -> NocsResults:
    """Read a folder of per-image results pickles (or one pickle).

    Args:
        path: folder (searched recursively for ``results_*.pkl``) or a single pickle file.
        dataset: ``real275``, ``camera25``, ``wild6d`` or ``synth`` (id scheme and class rules).
        categories: categories kept (default: the six NOCS classes); boxes of other classes are
            ignored and counted (``*_ignored_category``).
        problems: ``None`` to raise the first problem, or a list collecting every problem
            (offending boxes are then dropped and counted).

    Returns:
        :class:`NocsResults`.
    """
    col = _Collector(problems)
    files, skipped = find_result_files(path)
    counts = {"files_read": 0, "files_skipped": len(skipped), "frames": 0, "gt_objects": 0,
              "predictions": 0, "gt_ignored_background": 0, "pred_ignored_background": 0,
              "gt_ignored_category": 0, "pred_ignored_category": 0, "pred_identity_pose": 0,
              "image_id_from_stem": 0, "gt_objects_invalid": 0, "pred_rows_invalid": 0}
    notes: list[str] = []
    if skipped:
        shown = ", ".join(skipped[:5]) + (f" and {len(skipped) - 5} more" if len(skipped) > 5 else "")
        notes.append(f"{path}: not read (not results_*.pkl): {shown}")
    cats = tuple(categories) if categories is not None else NOCS_CATEGORIES
    frames: list[str] = []
    seen: dict[str, str] = {}
    gts, preds = [], []
    for f in files:
        src = str(f)
        try:
            obj = safe_load(f)
        except PosebenchError as err:
            col.add(err)
            continue
        counts["files_read"] += 1
        if isinstance(obj, dict):
            entries, is_list = [obj], False
        elif isinstance(obj, (list, tuple)):
            entries, is_list = list(obj), True
        else:
            col.add(PosebenchError(f"expected a dict of NOCS results (or a list of such dicts), "
                                   f"got {type(obj).__name__}", file=src))
            continue
        for k, d in enumerate(entries):
            prefix = f"[{k}]." if is_list else ""
            if not isinstance(d, dict):
                col.add(PosebenchError(f"expected a dict of NOCS results, got {type(d).__name__}",
                                       file=src, field=f"[{k}]"))
                continue
            iid, how = _image_id(dataset, f, d, k, is_list)
            if how == "stem":
                counts["image_id_from_stem"] += 1
            if iid in seen:
                col.add(PosebenchError(f"image '{iid}' appears twice (also in {seen[iid]})",
                                       file=src, field=prefix.rstrip(".") or None))
                continue
            parsed = parse_result(d, dataset=dataset, image_id=iid, source=src, categories=cats,
                                  counts=counts, problems=problems, field_prefix=prefix)
            if parsed is None:
                continue
            seen[iid] = src
            frames.append(iid)
            gts.append(parsed[0])
            preds.append(parsed[1])
    gt = BoxTable.concat(gts)
    pred = BoxTable.concat(preds)
    counts["frames"] = len(frames)
    counts["gt_objects"] = len(gt)
    counts["predictions"] = len(pred)
    if counts["image_id_from_stem"]:
        notes.append(f"{counts['image_id_from_stem']} result file(s) are not named like the "
                     f"{dataset} legacy files ({legacy_result_name(dataset, _example(dataset))}); "
                     "their image_id is the file name without 'results_'")
    return NocsResults(frames=frames, gt=gt, pred=pred, files=[str(f) for f in files],
                       skipped=skipped, counts=counts, notes=notes)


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


def parse_result(d: dict, *, dataset: str, image_id: str, source: str,
                 categories: Iterable[str] = NOCS_CATEGORIES, counts: dict | None = None,
                 problems: list | None = None, field_prefix: str = ""):
    """Turn one results dict into ``(gt, pred)`` :class:`BoxTable` s for frame ``image_id``.

    Returns ``None`` if the dict is unusable (a problem was reported / collected).
    """
    col = _Collector(problems)
    counts = counts if counts is not None else {}
    cats = tuple(categories)
    missing = [k for k in REQUIRED_KEYS if k not in d]
    if missing:
        for k in missing:
            col.add(PosebenchError("missing key in the results dict (keys present: "
                                   f"{', '.join(sorted(map(str, d)))})", file=source,
                                   field=field_prefix + k))
        return None
    folder_cat = None
    if dataset == "wild6d":
        folder_cat = canonical_category(image_id.split("/")[0]) if "/" in image_id else None
        if folder_cat not in NOCS_CATEGORIES:
            col.add(PosebenchError(
                f"cannot take the category from the file name (image_id '{image_id}'); Wild6D "
                "results files are named results_<cat>_<obj>_<seq>_<frame>.pkl", file=source))
            return None
    out = []
    for side in ("gt", "pred"):
        RT = _array(d, f"{side}_RTs", source, field_prefix + f"{side}_RTs", col, kind="RT")
        sc = _array(d, f"{side}_scales", source, field_prefix + f"{side}_scales", col, kind="scale")
        ids = _array(d, f"{side}_class_ids", source, field_prefix + f"{side}_class_ids", col,
                     kind="per")
        if RT is False or sc is False or ids is False:
            return None
        if RT is None:
            RT = np.zeros((0, 4, 4))
        if sc is None:
            sc = np.zeros((0, 3))
        n = RT.shape[0]
        if ids is None:
            ids = np.zeros(0)
        if sc.shape[0] != n:
            col.add(PosebenchError(f"has {sc.shape[0]} entries but {side}_RTs has {n}",
                                   file=source, field=field_prefix + f"{side}_scales"))
            return None
        if n == 0 and ids.ndim == 1 and ids.size:
            col.add(PosebenchError(f"{ids.size} class ids but no {side}_RTs", file=source,
                                   field=field_prefix + f"{side}_RTs"))
            return None
        ids = _broadcast(ids, n, source, field_prefix + f"{side}_class_ids", col)
        if ids is None:
            return None
        if side == "gt":
            hv = _array(d, "gt_handle_visibility", source, field_prefix + "gt_handle_visibility",
                        col, kind="per")
            if hv is False:
                return None
            hv = np.ones(n) if hv is None else _broadcast(hv, n, source,
                                                          field_prefix + "gt_handle_visibility", col)
            if hv is None:
                return None
            score = np.ones(n)
        else:
            sco = _array(d, "pred_scores", source, field_prefix + "pred_scores", col, kind="per")
            if sco is False or sco is None:
                if sco is None:
                    col.add(PosebenchError("is None", file=source, field=field_prefix + "pred_scores"))
                return None
            score = _broadcast(sco, n, source, field_prefix + "pred_scores", col)
            if score is None:
                return None
            hv = np.ones(n)

        ignored = np.zeros(n, dtype=bool)
        invalid = np.zeros(n, dtype=bool)
        kfld = field_prefix + f"{side}_class_ids"
        nonint = ~np.isfinite(ids) | (ids != np.round(ids))
        for i in np.flatnonzero(nonint):
            col.add(PosebenchError(f"class id must be an integer, got {ids[i]}", file=source,
                                   row=int(i) + 1, field=kfld))
        invalid |= nonint
        ids_i = np.where(nonint, -1, np.round(np.where(np.isfinite(ids), ids, -1))).astype(np.int64)
        if folder_cat is not None:
            names = np.full(n, folder_cat, dtype=object)
            if side == "gt":
                hv = np.ones(n)
        else:
            bg = ~invalid & (ids_i == 0)
            counts[f"{side}_ignored_background"] = (counts.get(f"{side}_ignored_background", 0)
                                                    + int(bg.sum()))
            ignored |= bg
            out_of_range = ~invalid & ~ignored & ((ids_i < 0) | (ids_i > len(NOCS_CATEGORIES)))
            for i in np.flatnonzero(out_of_range):
                col.add(PosebenchError(f"class id {ids_i[i]} is not a NOCS class (1..6 = "
                                       f"{', '.join(NOCS_CATEGORIES)}; 0 = background)",
                                       file=source, row=int(i) + 1, field=kfld))
            invalid |= out_of_range
            names = np.array([NOCS_CATEGORIES[j - 1] if 1 <= j <= 6 else "" for j in ids_i],
                             dtype=object)
        other = ~invalid & ~ignored & ~np.isin(names, np.array(cats, dtype=object))
        counts[f"{side}_ignored_category"] = (counts.get(f"{side}_ignored_category", 0)
                                              + int(other.sum()))
        ignored |= other

        # Pose and value checks, reported for every box that is not ignored.
        R, t, size, pose_probs = metric_from_legacy(RT, sc)
        rt_fld = field_prefix + f"{side}_RTs"
        nm = {"R": rt_fld, "t": rt_fld, "size": field_prefix + f"{side}_scales",
              "score": field_prefix + "pred_scores"}
        bad_pose = {i for i, _, _ in pose_probs}
        probs = [(i, rt_fld, m) for i, _, m in pose_probs]
        probs += [pr for pr in box_problems(R, t, size, score=score if side == "pred" else None,
                                            names=nm)
                  if not (pr[0] in bad_pose and pr[1] == rt_fld)]
        if side == "gt":
            for i in np.flatnonzero(~np.isfinite(hv)):
                probs.append((int(i), field_prefix + "gt_handle_visibility", "must be 0 or 1"))
        for i, fld, msg in sorted(probs, key=lambda pr: pr[0]):
            if not ignored[i]:
                col.add(PosebenchError(msg, file=source, row=int(i) + 1, field=fld))
                invalid[i] = True
        keep = ~ignored & ~invalid
        if side == "pred":
            ident = keep & np.all(RT == np.eye(4), axis=(1, 2))
            counts["pred_identity_pose"] = counts.get("pred_identity_pose", 0) + int(ident.sum())
        invalid_key = "gt_objects_invalid" if side == "gt" else "pred_rows_invalid"
        counts[invalid_key] = counts.get(invalid_key, 0) + int(invalid.sum())
        idx = np.flatnonzero(keep)
        out.append(BoxTable.from_poses(
            [image_id] * len(idx), names[idx], R[idx], t[idx], size[idx], score=score[idx],
            handle_visible=(hv[idx] != 0), RT=RT[idx], scale=sc[idx],
            source=[f"{source}:{field_prefix}{side}[{int(i)}]" for i in idx],
        ))
    return out[0], out[1]


def write_results(folder, dataset: str, frames: Iterable[str], gt: BoxTable, pred: BoxTable,
                  *, protocol: int = 4) -> list[Path]:
    """Write one legacy results pickle per frame (the inverse of :func:`read_results`).

    Each ``<folder>/results_<...>.pkl`` (named by
    :func:`posebench.datasets.ids.legacy_result_name`) holds the dict the legacy evaluators read:
    ``gt_class_ids`` / ``pred_class_ids`` (int32, NOCS ids 1..6), ``gt_bboxes`` / ``pred_bboxes``
    (zeros, 2D boxes are not known here), ``gt_RTs`` / ``pred_RTs`` and ``gt_scales`` /
    ``pred_scales`` (the tables' legacy ``RT`` / ``scale`` columns), ``gt_handle_visibility``
    (int32) and ``pred_scores`` (float64, unchanged). Frames without boxes get empty arrays.

    Returns:
        The paths written, in ``frames`` order.
    """
    out_dir = Path(folder)
    out_dir.mkdir(parents=True, exist_ok=True)
    gi = _group(gt)
    pi = _group(pred)
    paths = []
    for fr in frames:
        g = gt.take(gi.get(fr, np.zeros(0, dtype=np.int64)))
        p = pred.take(pi.get(fr, np.zeros(0, dtype=np.int64)))
        res = {
            "gt_class_ids": _class_ids(g.category),
            "gt_bboxes": np.zeros((len(g), 4), dtype=np.int32),
            "gt_RTs": g.RT.copy(),
            "gt_scales": g.scale.copy(),
            "gt_handle_visibility": g.handle_visible.astype(np.int32),
            "pred_class_ids": _class_ids(p.category),
            "pred_bboxes": np.zeros((len(p), 4), dtype=np.int32),
            "pred_scores": p.score.copy(),
            "pred_RTs": p.RT.copy(),
            "pred_scales": p.scale.copy(),
        }
        path = out_dir / legacy_result_name(dataset, fr)
        with open(path, "wb") as fh:
            pickle.dump(res, fh, protocol=protocol)
        paths.append(path)
    return paths


def _group(table: BoxTable) -> dict:
    groups: dict = {}
    for i, fr in enumerate(table.image_id):
        groups.setdefault(fr, []).append(i)
    return {k: np.asarray(v, dtype=np.int64) for k, v in groups.items()}


def _class_ids(categories) -> np.ndarray:
    try:
        return np.array([NOCS_CATEGORIES.index(c) + 1 for c in categories], dtype=np.int32)
    except ValueError as exc:
        raise PosebenchError(f"write_results: {exc}") from None
