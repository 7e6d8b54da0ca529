"""Datasets: their categories and defaults, and turning files on disk into an :class:`EvalSet`.

:func:`load_eval_set` is the entry point of ``posebench score`` / ``posebench validate``:

- ``wild6d`` / ``synth``: GT from the ``test_set/`` layout under ``data_root``
  (:mod:`posebench.datasets.wild6d`, :mod:`posebench.datasets.synth`), predictions from the
  standard CSV format (:mod:`posebench.formats.predictions`) — or, with ``fmt="nocs-pkl"``, from
  Wild6D-style per-image results pickles that carry their own GT.
- ``real275`` / ``camera25``: per-image results pickles carrying their own GT
  (``fmt="nocs-pkl"``, :mod:`posebench.formats.nocs_pkl`; every image in the folder is an
  evaluation frame), or CSV predictions with GT from the Shape-Prior label pickles under
  ``data_root`` (:mod:`posebench.datasets.shape_prior`).

Nothing is dropped silently: predictions on frames that are not evaluation frames, listed frames
without annotation, skipped files etc. are counted in ``EvalSet.counts`` and described in
``EvalSet.info["notes"]`` (the keys are listed in ``docs/format.md``).

Imports stay light: the loaders are imported when used.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from posebench.datasets.base import Dataset
from posebench.datasets.ids import canonical_image_id
from posebench.datasets.registry import DATASETS, get_dataset
from posebench.errors import PosebenchError, list_folder
from posebench.records import NOCS_CATEGORIES, EvalSet  # noqa: F401 - re-exported

__all__ = ["Dataset", "DatasetInfo", "DATASETS", "FORMATS", "get_dataset", "resolve_format",
           "load_eval_set", "check_submission", "canonical_image_id"]

#: Accepted values of ``fmt`` / ``--format``.
FORMATS: tuple[str, ...] = ("auto", "csv", "nocs-pkl", "housecat6d-pkl")


#: A dataset known to posebench (:class:`posebench.datasets.base.Dataset`; the old name).
DatasetInfo = Dataset


def resolve_format(dataset: str, preds, fmt: str = "auto", data_root=None) -> str:
    """``"csv"`` or ``"nocs-pkl"`` for ``preds``.

    ``auto``: a ``.csv`` file or a folder with ``*.csv`` -> ``csv``; a ``.pkl`` file or a folder
    with ``results_*.pkl`` (searched recursively) -> ``nocs-pkl``; both in one folder is an error
    (pass ``--format``); an empty folder -> ``csv`` when GT comes from ``data_root``
    (``wild6d``, ``synth``, or any dataset with ``data_root`` given), else ``nocs-pkl``.
    """
    info = get_dataset(dataset)
    f = str(fmt).strip().lower()
    if f not in FORMATS:
        from posebench.text import unknown

        raise PosebenchError(unknown("format", str(fmt), FORMATS))
    p = Path(preds)
    if not p.exists():
        raise PosebenchError("no such file or folder", file=p)
    if f != "auto":
        return f
    if p.is_file():
        suffix = p.suffix.lower()
        if suffix == ".csv":
            return "csv"
        if suffix == ".pkl":
            return "nocs-pkl"
        raise PosebenchError("neither a CSV file (.csv) nor a pickle (.pkl) nor a folder of them",
                             file=p)
    has_csv = any(q.is_file() and q.suffix.lower() == ".csv" for q in list_folder(p))
    has_pkl = any(q.is_file() for q in p.rglob("results_*.pkl"))
    if has_csv and has_pkl:
        raise PosebenchError("holds both *.csv files and results_*.pkl pickles: pass --format csv "
                             "or --format nocs-pkl", file=p)
    if has_csv:
        return "csv"
    if has_pkl:
        return "nocs-pkl"
    if any(q.is_file() for q in p.glob("test_scene*/*.pkl")):
        return "housecat6d-pkl"   # the HouseCat6D reference pipeline's results folder
    other_pkl = [q.name for q in p.rglob("*.pkl")]
    if other_pkl:
        raise PosebenchError(
            f"holds .pkl files ({', '.join(other_pkl[:3])}) but none named results_*.pkl, the "
            "name the NOCS-lineage scripts give per-image results; rename them or pass one file",
            file=p)
    if info.gt_from_root() or data_root is not None:
        return "csv"
    return info.default_format


_SCOPE = object()   # load_eval_set's jobs default: the enclosing parallel.using_jobs scope


def load_eval_set(dataset: str, preds, *, data_root=None, fmt: str = "auto",
                  problems: list | None = None, categories=None,
                  force_dataset: bool = False, jobs=_SCOPE) -> EvalSet:
    """Load ground truth and predictions of one submission.

    Args:
        dataset: ``wild6d``, ``synth``, ``real275`` or ``camera25`` (unknown -> PosebenchError).
        preds: a predictions folder or file (CSV or NOCS-style results pickles).
        data_root: the dataset folder GT is read from (required for CSV predictions; ignored,
            with a note, for ``nocs-pkl``, whose pickles carry their own GT).
        fmt: ``auto``, ``csv`` or ``nocs-pkl`` (see :func:`resolve_format`).
        problems: ``None`` (default) raises the first bad-input problem as a
            :class:`PosebenchError`; a list collects every problem instead (the offending rows are
            dropped and counted) — used by ``posebench validate``. Fatal problems (unknown
            dataset, missing folders, missing ``data_root``) always raise.
        categories: score only these categories (a subset of the dataset's; the mean is taken
            over them; GT and predictions of the others are left out and counted as
            ``gt_excluded_category`` / ``pred_excluded_category``). ``None``: all of them.
        force_dataset: accept a ``meta.json`` naming another dataset (noted). Without it only a
            compatible dataset (:data:`posebench.datasets.roots.COMPATIBLE`: ``synth`` and
            ``wild6d`` share the layout) is accepted, with a note.
        jobs: worker processes for reading many results pickles or annotation files (``1``:
            none; ``0`` / ``None``: all cores). Not given: the enclosing
            :func:`posebench.parallel.using_jobs` scope decides (single-process outside one).
            The result never depends on it.

    Returns:
        :class:`posebench.records.EvalSet`: ``frames`` in legacy order (sorted legacy results-file
        names for CSV input; file order for pickles), ``gt`` / ``pred`` grouped by frame in that
        order (within a frame: GT in annotation order, predictions in input order), ``counts``,
        ``meta`` (``meta.json``), ``info``.

    Example (one NOCS-style results pickle: one bottle, predicted exactly):
        >>> import pickle, tempfile
        >>> from pathlib import Path
        >>> import numpy as np
        >>> from posebench.datasets import load_eval_set
        >>> RT = np.eye(4)
        >>> RT[:3, 3] = [0.0, 0.0, 1.0]
        >>> box = {"RTs": RT[None], "scales": np.array([[0.1, 0.2, 0.1]])}
        >>> result = {"gt_class_ids": np.array([1]), "gt_RTs": box["RTs"],
        ...           "gt_scales": box["scales"], "gt_handle_visibility": np.array([1]),
        ...           "pred_class_ids": np.array([1]), "pred_RTs": box["RTs"],
        ...           "pred_scales": box["scales"], "pred_scores": np.array([0.9], np.float32)}
        >>> tmp = tempfile.TemporaryDirectory()
        >>> with open(Path(tmp.name) / "results_real_test_scene_1_0000.pkl", "wb") as fh:
        ...     pickle.dump(result, fh)
        >>> evalset = load_eval_set("real275", tmp.name)
        >>> evalset.frames, len(evalset.gt), len(evalset.pred), list(evalset.gt.category)
        (['scene_1/0000'], 1, 1, ['bottle'])
        >>> tmp.cleanup()
    """
    if jobs is _SCOPE:
        return _load(dataset, preds, data_root=data_root, fmt=fmt, problems=problems,
                     require_gt=True, categories=categories, force_dataset=force_dataset)
    from posebench import parallel

    with parallel.using_jobs(jobs):
        return _load(dataset, preds, data_root=data_root, fmt=fmt, problems=problems,
                     require_gt=True, categories=categories, force_dataset=force_dataset)


def check_submission(dataset: str, preds, *, data_root=None, fmt: str = "auto",
                     categories=None, force_dataset: bool = False):
    """Validate a submission without scoring: ``(problems, evalset)``.

    Every problem found is returned (a list of :class:`PosebenchError`, in file / row order).
    Without ``data_root``, CSV predictions are checked on their own (format, numbers,
    categories, image-id scheme) and ``evalset`` has no GT; ``evalset.info["notes"]`` says so.
    """
    problems: list = []
    es = _load(dataset, preds, data_root=data_root, fmt=fmt, problems=problems, require_gt=False,
               categories=categories, force_dataset=force_dataset)
    return problems, es


def _load_gt(info: DatasetInfo, data_root, problems):
    from posebench.datasets.roots import check_root

    check_root(info.name, data_root)
    gtset = info.load_gt(data_root, problems)
    gtset.gt = info.with_symmetry(gtset.gt)
    return gtset


def _load(dataset, preds, *, data_root, fmt, problems, require_gt, categories=None,
          force_dataset=False) -> EvalSet:
    info = get_dataset(dataset)
    name = info.name
    subset = _category_subset(info, categories)
    f = resolve_format(name, preds, fmt, data_root)
    p = Path(preds)
    notes: list[str] = []
    load_info = {"format": f, "preds": str(p),
                 "data_root": None if data_root is None else str(data_root),
                 "files": [], "skipped": [], "notes": notes, "force_dataset": bool(force_dataset)}
    counts: dict = {}
    read = _load_csv if f == "csv" else _load_nocs_pkl
    frames, gt, pred, meta, categories = read(info, p, data_root, problems, require_gt,
                                              counts, notes, load_info)
    if subset is not None:
        categories, gt, pred = _restrict(subset, categories, gt, pred, counts, notes)

    if isinstance(meta.get("split"), str) and meta["split"].strip().lower() != info.split:
        notes.append(f"meta.json says split '{meta['split']}'; posebench evaluates the "
                     f"{info.split} split of {name}")
    counts["frames"] = len(frames)
    counts["gt_objects"] = len(gt)
    counts["predictions"] = len(pred)
    if problems is not None:
        counts["problems"] = len(problems)
    from posebench.provenance import data_provenance

    load_info["data"] = data_provenance(name, data_root,
                                        "data root" if f == "csv" else "pickles")
    return EvalSet(dataset=name, categories=tuple(categories), frames=list(frames), gt=gt,
                   pred=pred, counts=counts, meta=meta, info=load_info)


def _load_nocs_pkl(info: DatasetInfo, p: Path, data_root, problems, require_gt, counts: dict,
                   notes: list, load_info: dict):
    """Results pickles (GT and predictions together): ``(frames, gt, pred, meta,
    categories)``; fills ``counts``, ``notes`` and ``load_info``."""
    from posebench.formats.nocs_pkl import read_results

    name = info.name
    meta = {}
    if p.is_dir() and (p / "meta.json").is_file():
        from posebench.formats.predictions import read_meta

        meta = read_meta(p / "meta.json", problems=problems)
        _check_meta_dataset(meta, name, p / "meta.json", problems, notes, load_info)
    if data_root is not None:
        notes.append(f"--data-root is not used with --format {load_info['format']}: the "
                     "results pickles carry their own ground truth")
    if (load_info["format"] == "housecat6d-pkl") != (info.pickle_flavour == "housecat6d"):
        raise PosebenchError(f"--format {load_info['format']} does not hold {name} results: "
                             "HouseCat6D results pickles (class ids 1..10) are read with --format "
                             "housecat6d-pkl and --dataset housecat6d only", file=p)
    if load_info["format"] == "housecat6d-pkl":
        from posebench.formats.housecat6d_pkl import read_results
    res = read_results(p, dataset=name, categories=info.categories, problems=problems)
    counts.update(res.counts)
    counts["pred_ignored_not_eval_frame"] = 0
    counts["pred_ignored_unknown_frame"] = 0
    notes.extend(res.notes)
    load_info["files"], load_info["skipped"] = res.files, res.skipped
    categories = info.evaluated_categories(set(res.gt.category))
    return res.frames, res.gt, res.pred, meta, categories


def _load_csv(info: DatasetInfo, p: Path, data_root, problems, require_gt, counts: dict,
              notes: list, load_info: dict):
    """CSV predictions and the dataset's own GT (when ``data_root`` is given):
    ``(frames, gt, pred, meta, categories)``; fills ``counts``, ``notes`` and ``load_info``."""
    from posebench.formats.predictions import read_predictions

    name = info.name
    gtset = None
    if data_root is None:
        if require_gt:
            raise PosebenchError(
                f"--data-root is required for {name} with CSV predictions: it must be "
                f"{info.data_root}" + (" (or pass --format nocs-pkl with per-image results "
                                       "pickles)" if info.default_format == "nocs-pkl" else ""))
        notes.append("no --data-root: ground truth not read; predictions were checked on "
                     "their own (image ids are not matched to evaluation frames)")
    else:
        gtset = _load_gt(info, data_root, problems)
        counts.update(gtset.counts)
        notes.extend(gtset.notes)
        load_info.update({k: v for k, v in gtset.info.items()})
    if p.is_dir() and (p / "meta.json").is_file():   # checked first: the first problem shown
        _check_meta_dataset(_peek_json(p / "meta.json"), name, p / "meta.json", problems, notes,
                            load_info)
    pf = read_predictions(p, categories=info.accepted_categories(gtset),
                          image_id=get_dataset(name).canonical_image_id,
                          problems=problems)
    counts.update(pf.counts)
    notes.extend(pf.notes)
    load_info["files"], load_info["skipped"] = pf.files, pf.skipped
    if gtset is None:
        counts.update({"frames": 0, "gt_objects": 0})
        return [], _empty_gt(), pf.boxes, pf.meta, info.categories
    categories = tuple(gtset.categories)
    pred = _evaluated_predictions(pf.boxes, gtset, categories, name, counts, notes)
    return gtset.frames, gtset.gt, pred, pf.meta, categories


def _evaluated_predictions(boxes, gtset, categories: tuple, name: str, counts: dict,
                           notes: list):
    """The predictions on evaluation frames and of evaluated categories, in frame order; the
    others are counted and noted (never silently dropped)."""
    from posebench.datasets.common import group_order

    frames = gtset.frames
    fset = set(frames)
    ids = boxes.image_id
    in_eval = np.fromiter((x in fset for x in ids), dtype=bool, count=len(ids))
    in_known = np.fromiter((x in gtset.known_frames for x in ids), dtype=bool,
                           count=len(ids)) & ~in_eval
    unknown = ~in_eval & ~in_known
    cat_ok = np.isin(boxes.category, np.array(categories, dtype=object))
    counts["pred_ignored_not_eval_frame"] = int(in_known.sum())
    counts["pred_ignored_unknown_frame"] = int(unknown.sum())
    counts["pred_ignored_category"] = int((in_eval & ~cat_ok).sum())
    if unknown.any():
        ex = sorted(set(ids[unknown]))
        notes.append(f"{int(unknown.sum())} prediction(s) on {len(ex)} image id(s) that "
                     f"the {name} ground truth does not list, ignored: "
                     + ", ".join(ex[:3]) + (" ..." if len(ex) > 3 else ""))
    if in_known.any():
        notes.append(f"{int(in_known.sum())} prediction(s) on listed frames that are not "
                     "evaluation frames (no annotation), ignored")
    if (in_eval & ~cat_ok).any():
        notes.append(f"{int((in_eval & ~cat_ok).sum())} prediction(s) of categories not "
                     f"evaluated on this dataset ({', '.join(categories)}), ignored")
    pred = boxes.take(np.flatnonzero(in_eval & cat_ok))
    return pred.take(group_order(pred.image_id, frames))


def _check_meta_dataset(meta: dict, name: str, src, problems, notes: list, load_info: dict):
    """``meta.json``'s ``dataset`` against ``--dataset``: equal or compatible (noted) passes;
    another dataset is refused unless ``--force-dataset`` (noted)."""
    from posebench.datasets.roots import compatible
    from posebench.errors import Collector

    said = meta.get("dataset")
    if not isinstance(said, str) or said.strip().lower() == name:
        return
    if compatible(said, name):
        notes.append(f"meta.json says dataset '{said}'; scored as {name}, which has the same "
                     "layout and image ids")
        return
    if load_info.get("force_dataset"):
        notes.append(f"meta.json says dataset '{said}'; scored as {name} because of "
                     "--force-dataset")
        return
    Collector(problems).add(PosebenchError(
        f"meta.json says the predictions are for dataset '{said}' but --dataset is '{name}'; "
        "refusing to score them against the wrong ground truth (pass --force-dataset to score "
        "them anyway)", file=str(src), field="dataset"))


def _peek_json(path) -> dict:
    """The JSON object in ``path``, or ``{}`` when unreadable (the reader reports that)."""
    from posebench.jsonio import read_json

    try:  # bounded: a FIFO, deep nesting or NaN here is left to the reader to report
        v = read_json(path)
    except PosebenchError:
        return {}
    return v if isinstance(v, dict) else {}


def _category_subset(info: DatasetInfo, categories):
    """``None`` or the requested categories, canonical, checked against the dataset's."""
    if categories is None:
        return None
    from posebench.datasets.ids import canonical_category

    wanted = []
    for c in categories:
        for part in str(c).split(","):
            raw = part.strip().lower()
            if raw:   # a dataset's own name first (HouseCat6D has a 'cup'; NOCS reads it as mug)
                wanted.append(raw if raw in info.categories else canonical_category(part))
    # a dataset whose classes come from its data (no fixed list) is checked against the GT later
    unknown = [c for c in wanted if c not in info.categories] if info.categories else []
    if unknown:
        from posebench.text import unknown as unknown_message

        raise PosebenchError(unknown_message(f"{info.name} category", unknown, info.categories,
                                             kinds=f"{info.name} categories"),
                             field="categories")
    if not wanted:
        raise PosebenchError("no category given", field="categories")
    return tuple(dict.fromkeys(wanted))


def _restrict(subset: tuple, categories: tuple, gt, pred, counts: dict, notes: list):
    """Keep the GT and predictions of ``subset`` only (in the dataset's category order)."""
    missing = [c for c in subset if c not in categories]
    if missing:
        raise PosebenchError(f"--categories {', '.join(missing)}: not evaluated in this data "
                             f"(evaluated: {', '.join(categories)})", field="categories")
    keep = tuple(c for c in categories if c in subset)
    arr = np.array(keep, dtype=object)
    g = np.isin(gt.category, arr)
    q = np.isin(pred.category, arr)
    counts["gt_excluded_category"] = int((~g).sum())
    counts["pred_excluded_category"] = int((~q).sum())
    notes.append(f"scored on a subset of the categories: {', '.join(keep)} (the mean is over "
                 f"these); left out: {int((~g).sum())} GT objects, {int((~q).sum())} predictions "
                 "of other categories")
    return keep, gt.take(np.flatnonzero(g)), pred.take(np.flatnonzero(q))


def _empty_gt():
    from posebench.records import BoxTable
    return BoxTable.empty()
