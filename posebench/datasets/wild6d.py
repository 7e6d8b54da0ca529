"""Wild6D test-set ground truth from the released ``test_set/`` layout (annotations only).

Layout read (``--data-root`` = the ``test_set/`` folder; images are never opened)::

    test_set/
      test_list_<cat>.txt                      one frame per line, in its old spelling
                                               data/UCSD_POSE_RGBD/test_set/<cat>/<obj>/<seq>/rgbd/<frame>.jpg
      pkl_annotations/<cat>/<cat>-<obj>-<seq>.pkl   {'annotations': [entry for frame 0, 1, ...]}

Each annotation entry is a dict with ``rotation (3, 3)``, ``translation (3,)`` metres, ``size
(3,)`` metres (full extents), ``name`` (``<cat>/<obj>/<seq>/<frame>``; some mug files say
``cup``) and ``class_id`` (unreliable, ignored: the category comes from the folder).

Evaluation frames (the rule, exactly):
    a frame is an evaluation frame iff it is listed in ``test_list_<cat>.txt`` (``<cat>`` one of
    the evaluated categories), its video has an annotation file, and its frame number is
    ``< len(annotations)``. This is the set of frames for which the official
    ``evaluate_wild6d.py`` writes a results file, except that the official script also skips a
    listed frame whose ``-mask.png`` is missing, which posebench cannot know without looking at
    the images (it does not); such a frame stays an evaluation frame here.

    Listed frames of a video without annotation file, and listed frames past the end of the
    annotation list, are *not* evaluation frames; they are counted
    (``frames_no_annotation_file``, ``frames_past_annotation_end``) and predictions on them are
    ignored and counted. An entry that is ``None`` or ``{}`` gives an evaluation frame with empty
    GT (``frames_empty_gt``; every prediction there is a false positive). An entry may also be a
    list of object dicts (several objects in one frame). An entry that is a dict with a true
    ``rejected`` key (written by ``posebench annotate`` for a frame whose propagated pose was
    rejected: the object is there but its pose is unknown) makes the frame *not* an evaluation
    frame (``frames_rejected_annotation``; predictions on it are ignored and counted).

GT boxes: ``RT = [rotation | translation]`` and ``scale = size`` exactly as stored (what the
official script puts into ``gt_RTs`` / ``gt_scales``), metric ``R = rotation / cbrt(det)``,
``size = size * cbrt(det)`` (identical to the stored values for a proper rotation). Every GT handle
counts as visible (the official script sets ``gt_handle_visibility = 1``: mug is never symmetric),
unless ``handle_from_annotation`` is set and the entry has ``handle_visibility``.

image_id: ``<cat>/<obj>/<seq>/<frame>`` with ``<obj>``, ``<seq>`` the folder names from the test
list and ``<frame>`` the frame number without leading zeros, e.g. ``bottle/0001/1/12``.
Frame order: sorted legacy results-file names (``results_bottle_0001_1_12.pkl``), the order of
the official evaluation's ``sorted(glob(...))``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterable

import numpy as np

from posebench.datasets.common import GroundTruth, as_vector, group_order
from posebench import categories as _categories
from posebench.datasets.ids import canonical_category
from posebench.datasets.registry import get_dataset
from posebench.errors import Collector, PosebenchError
from posebench.formats.checks import box_problems, metric_from_legacy
from posebench.formats.safe_pickle import safe_load
from posebench.records import BoxTable
# the test lists and the per-video metadata are read by the frame readers too (no dataset
# module there): re-exported
from posebench.datasets.observation import (  # noqa: F401
    listed_frames, parse_test_list_line, read_metadata)

#: The five Wild6D categories, in the order of the official tables (defined in
#: :mod:`posebench.categories`).
WILD6D_CATEGORIES = _categories.WILD6D_CATEGORIES


def annotation_path(root, category: str, obj: str, seq: str) -> Path:
    """``<root>/pkl_annotations/<cat>/<cat>-<obj>-<seq>.pkl``."""
    return Path(root) / "pkl_annotations" / category / f"{category}-{obj}-{seq}.pkl"


def load_wild6d(data_root, *, categories: Iterable[str] = WILD6D_CATEGORIES,
                dataset: str = "wild6d", problems: list | None = None,
                handle_from_annotation: bool = False) -> GroundTruth:
    """Read the GT of a Wild6D-layout ``test_set/`` folder.

    Args:
        data_root: the ``test_set/`` folder.
        categories: the categories to read (one ``test_list_<cat>.txt`` each). A missing list is
            counted (``test_lists_missing``) and noted; if none exists that is an error.
        dataset: name stamped on the result (``wild6d`` or ``synth``).
        problems: ``None`` to raise the first problem, or a list collecting every problem.
        handle_from_annotation: take mug handle visibility from an entry's
            ``handle_visibility`` key when present (``synth``); Wild6D: always visible.

    Returns:
        :class:`posebench.datasets.common.GroundTruth`.
    """
    col = Collector(problems)
    root = Path(data_root)
    if not root.is_dir():
        raise PosebenchError("--data-root is not a folder (expected the Wild6D test_set/ folder "
                             "holding test_list_<cat>.txt and pkl_annotations/)", file=root)
    cats = tuple(categories)
    counts = {"test_lists_read": 0, "test_lists_missing": 0, "frames_listed": 0,
              "test_list_duplicates": 0, "annotation_files_missing": 0,
              "frames_no_annotation_file": 0, "frames_past_annotation_end": 0, "frames": 0,
              "frames_empty_gt": 0, "gt_objects": 0, "annotation_name_mismatch": 0,
              "annotated_frames_not_listed": 0, "gt_objects_invalid": 0,
              "frames_rejected_annotation": 0}
    notes: list[str] = []
    # 1. test lists -> listed frames, grouped by video; 2. annotation files, one per video;
    # 3. the boxes, checked.
    videos, listed = _read_test_lists(root, cats, col, counts, notes)
    frames, known, rows = _read_annotations(root, videos, col, counts, notes,
                                            handle_from_annotation)
    gt = _gt_table(rows, col, counts)

    frames.sort(key=get_dataset(dataset).legacy_result_name)  # ids.frame_sort_key
    gt = gt.take(group_order(gt.image_id, frames))
    counts["frames"] = len(frames)
    counts["gt_objects"] = len(gt)
    if listed and not frames:
        col.add(PosebenchError(
            f"none of the {len(listed)} listed frames has an annotation (is pkl_annotations/ "
            "there?)", file=root))
    return GroundTruth(dataset=dataset, categories=cats, frames=frames, gt=gt,
                       known_frames=known, counts=counts, notes=notes)


def _read_test_lists(root: Path, cats: tuple, col, counts: dict, notes: list):
    """The listed frames: ``({(cat, obj, seq): [frame numbers]}, {frame ids})``; counts lists
    read / missing, duplicates and listed frames."""
    videos: dict[tuple, list] = {}  # (cat, obj, seq) -> [frame numbers]
    listed: set[str] = set()
    missing_lists = []
    for cat in cats:
        lp = root / f"test_list_{cat}.txt"
        if not lp.is_file():
            missing_lists.append(lp.name)
            continue
        counts["test_lists_read"] += 1
        try:
            text = lp.read_text(encoding="utf-8-sig")
        except (OSError, UnicodeDecodeError) as exc:
            col.add(PosebenchError(f"cannot read the test list ({exc})", file=lp))
            continue
        plain = _plain_list_line(cat)
        for lineno, line in enumerate(text.splitlines(), start=1):
            m = plain(line)
            if m is not None:  # the released spelling: what parse_test_list_line gives
                obj, seq, frame = m.group(1), m.group(2), int(m.group(3))
            else:
                if not line.strip():
                    continue
                try:
                    obj, seq, frame = parse_test_list_line(line, cat)
                except ValueError as exc:
                    col.add(PosebenchError(str(exc), file=lp, row=lineno, field="path"))
                    continue
            iid = f"{cat}/{obj}/{seq}/{frame}"
            if iid in listed:
                counts["test_list_duplicates"] += 1
                continue
            listed.add(iid)
            videos.setdefault((cat, obj, seq), []).append(frame)
    counts["test_lists_missing"] = len(missing_lists)
    if missing_lists:
        notes.append(f"{root}: no {', '.join(missing_lists)}: those categories have no GT")
    if counts["test_lists_read"] == 0:
        raise PosebenchError(
            f"no test list (test_list_<cat>.txt for {', '.join(cats)}) in this folder: "
            "--data-root must be the Wild6D test_set/ folder", file=root)
    counts["frames_listed"] = len(listed)
    return videos, listed


def _plain_list_line(cat: str):
    """``match(line)`` of the plain spelling of a ``cat`` test-list line (no surrounding space,
    no backslash, the category's own name, a lower-case extension; groups: object, sequence,
    frame); ``None`` for any other line, which :func:`parse_test_list_line` then reads."""
    import re

    return re.compile(rf"(?:[^\\]*/)?{re.escape(cat)}/([^/\\\s]+)/([^/\\\s]+)/"
                      r"(?:rgbd|images)/([0-9]+)\.(?:jpg|jpeg|png)").fullmatch


def _read_annotations(root: Path, videos: dict, col, counts: dict, notes: list,
                      handle_from_annotation: bool):
    """Read every listed video's annotation file: ``(frames, known, rows)`` with the evaluation
    frames, every frame id met (evaluation frames or not), and the raw GT rows (``iid, cat, hv,
    src, file, prefix``: lists; ``M, t, size``: lists of ``(k, 3, 3)`` / ``(k, 3)`` arrays).

    The files are unpickled and checked in blocks of :data:`READ_CHUNK` videos
    (:func:`_read_block`; over forked workers from :data:`PARALLEL_MIN_FILES` files on, each
    sending back its rows as a few arrays), and what each video gave is taken in video order:
    the same problems, counts and notes, in the same order, for any job count."""
    frames: list[str] = []
    known: set[str] = set()
    rows = {"iid": [], "cat": [], "M": [], "t": [], "size": [], "hv": [], "src": [],
            "file": [], "prefix": []}
    missing_files = []
    order = sorted(videos.items())
    paths = [annotation_path(root, cat, obj, seq) for (cat, obj, seq), _ in order]
    present = [ap.is_file() for ap in paths]
    todo = [(ap, key, frame_list) for (key, frame_list), ap, ok in zip(order, paths, present)
            if ok]
    done = iter(v for block in _read_blocks(todo, handle_from_annotation) for v in block)
    for ((cat, obj, seq), frame_list), ap, ok in zip(order, paths, present):
        if not ok:
            missing_files.append(str(ap.relative_to(root)))
            counts["annotation_files_missing"] += 1
            counts["frames_no_annotation_file"] += len(frame_list)
            known.update(f"{cat}/{obj}/{seq}/{fr}" for fr in frame_list)
            continue
        v = next(done)
        for err in v.errors:
            col.add(err)
        for k, n in v.counts.items():
            if k == "annotation_name_mismatch" and n and counts[k] == 0:
                notes.append(v.mismatch_note)
            counts[k] += n
        known.update(v.known)
        frames.extend(v.frames)
        n = len(v.iid)
        rows["iid"] += v.iid
        rows["cat"] += [cat] * n
        rows["hv"] += v.hv
        rows["src"] += v.src
        rows["file"] += [ap] * n
        rows["prefix"] += v.prefix
        for key in ("M", "t", "size"):
            rows[key].append(getattr(v, key))
    if counts["frames_past_annotation_end"]:
        notes.append(f"{counts['frames_past_annotation_end']} listed frame(s) lie past the end of "
                     "their video's annotation list: they are not evaluation frames")
    if counts["frames_rejected_annotation"]:
        notes.append(f"{counts['frames_rejected_annotation']} listed frame(s) have a rejected "
                     "annotation (no pose; posebench annotate): they are not evaluation frames")
    if missing_files:
        shown = ", ".join(missing_files[:3]) + (f" and {len(missing_files) - 3} more"
                                                if len(missing_files) > 3 else "")
        notes.append(f"{len(missing_files)} listed video(s) have no annotation file ({shown}): "
                     "their frames are not evaluation frames")
    return frames, known, rows


#: Videos per work item of the annotation reader (fixed: the same blocks for any job count).
READ_CHUNK = 16
#: From this many annotation files on, blocks are read in forked workers when there are
#: several jobs.
PARALLEL_MIN_FILES = 64


class _Video:
    """What one video's annotation file gave: its problems (in order), count increments, the
    first name-mismatch note, the frames met and evaluated, and its GT rows."""

    __slots__ = ("errors", "counts", "mismatch_note", "known", "frames", "iid", "hv", "src",
                 "prefix", "M", "t", "size")


def _read_blocks(todo: list, handle_from_annotation: bool) -> list:
    """:func:`_read_block` over runs of :data:`READ_CHUNK` videos, in forked workers
    (:func:`posebench.parallel.map_ordered`) from :data:`PARALLEL_MIN_FILES` files on."""
    from posebench.parallel import map_ordered

    bounds = [(lo, min(lo + READ_CHUNK, len(todo))) for lo in range(0, len(todo), READ_CHUNK)]
    if len(todo) < PARALLEL_MIN_FILES:
        return [_read_block(todo[lo:hi], handle_from_annotation) for lo, hi in bounds]
    return map_ordered(lambda b: _read_block(todo[b[0]:b[1]], handle_from_annotation), bounds)


def _read_block(todo: list, handle_from_annotation: bool) -> list:
    """Unpickle (allow-list) and check the annotation files of ``todo`` (``(path, (cat, obj,
    seq), listed frames)``): one :class:`_Video` each."""
    out = []
    for ap, key, frame_list in todo:
        try:
            loaded = (safe_load(ap), None)
        except PosebenchError as err:
            loaded = (None, err)
        out.append(_read_video(ap, key, frame_list, loaded, handle_from_annotation))
    return out


def _read_video(ap: Path, key: tuple, frame_list: list, loaded,
                handle_from_annotation: bool) -> _Video:
    cat, obj, seq = key
    v = _Video()
    v.errors, v.mismatch_note = [], None
    col = Collector(v.errors)
    counts = v.counts = dict.fromkeys(("annotated_frames_not_listed",
                                       "frames_past_annotation_end", "frames_rejected_annotation",
                                       "frames_empty_gt", "gt_objects_invalid",
                                       "annotation_name_mismatch"), 0)
    ids = [f"{cat}/{obj}/{seq}/{fr}" for fr in frame_list]
    known, frames = v.known, v.frames = [], []
    r_iid, r_hv, r_src, r_prefix = v.iid, v.hv, v.src, v.prefix = [], [], [], []
    r_M, r_t, r_size = [], [], []
    anns = _annotation_list(ap, col, loaded)
    if anns is None:
        known.extend(ids)
        frame_list = ()
    else:
        counts["annotated_frames_not_listed"] += max(0, len(anns) - sum(
            1 for fr in frame_list if fr < len(anns)))
    ap_s = str(ap)
    n_anns = len(anns) if anns is not None else 0
    f8 = np.dtype(np.float64)
    for fr, iid in zip(frame_list, ids):
        # the usual entry (one object, its own name, float64 arrays of the right shapes): what
        # the general steps below give for it, without them
        e = anns[fr] if fr < n_anns else None
        if type(e) is dict and e and not e.get("rejected") and not handle_from_annotation \
                and e.get("name") == iid:
            M, t, size = e.get("rotation"), e.get("translation"), e.get("size")
            if type(M) is np.ndarray and type(t) is np.ndarray and type(size) is np.ndarray \
                    and M.dtype == f8 and t.dtype == f8 and size.dtype == f8 \
                    and M.shape == (3, 3) and t.shape == (3,) and size.shape == (3,):
                frames.append(iid)
                prefix = f"annotations[{fr}]"
                r_hv.append(True)
                r_iid.append(iid)
                r_M.append(M)
                r_t.append(t)
                r_size.append(size)
                r_src.append(f"{ap_s}:{prefix}")
                r_prefix.append(prefix)
                continue
        if fr >= len(anns):
            counts["frames_past_annotation_end"] += 1
            known.append(iid)
            continue
        if isinstance(anns[fr], dict) and anns[fr].get("rejected"):
            counts["frames_rejected_annotation"] += 1
            known.append(iid)
            continue
        objs = _objects(anns[fr], ap, fr, col)
        if objs is None:
            known.append(iid)
            continue
        frames.append(iid)
        if not objs:
            counts["frames_empty_gt"] += 1
        for j, o in enumerate(objs):
            prefix = f"annotations[{fr}]" + (
                f"[{j}]" if isinstance(anns[fr], (list, tuple)) else ""
            )
            vals = _read_object(o, ap, prefix, col)
            if vals is None:
                counts["gt_objects_invalid"] += 1
                continue
            M, t, size = vals
            name = o.get("name")
            if name != iid and _name_mismatch(name, cat, obj, seq, fr):
                if counts["annotation_name_mismatch"] == 0:
                    v.mismatch_note = (f"{ap}: {prefix}.name is {o.get('name')!r}, expected "
                                       f"{iid} (names are informational; the folder path is used)")
                counts["annotation_name_mismatch"] += 1
            r_hv.append(_handle_visible(o, ap, prefix, col) if handle_from_annotation else True)
            r_iid.append(iid)
            r_M.append(M)
            r_t.append(t)
            r_size.append(size)
            r_src.append(f"{ap_s}:{prefix}")
            r_prefix.append(prefix)
    n = len(r_iid)
    v.M = np.stack(r_M) if n else np.zeros((0, 3, 3))
    v.t = np.stack(r_t) if n else np.zeros((0, 3))
    v.size = np.stack(r_size) if n else np.zeros((0, 3))
    return v


def _annotation_list(ap: Path, col, loaded):
    """The ``annotations`` list of one video's annotation file, or ``None`` after a problem.
    ``loaded``: the file's ``(content, error)`` (unpickled with the allow-list)."""
    content, err = loaded
    if err is not None:
        col.add(err)
        return None
    anns = content.get("annotations") if isinstance(content, dict) else None
    if not isinstance(anns, (list, tuple)):
        what = ("a dict without 'annotations'" if isinstance(content, dict)
                else type(content).__name__)
        col.add(PosebenchError(f"expected {{'annotations': [...]}} indexed by frame, got {what}",
                               file=ap, field="annotations"))
        return None
    return anns


def _handle_visible(o: dict, ap: Path, prefix: str, col) -> bool:
    """An entry's ``handle_visibility`` (or ``handle_visible``) as a bool; True when absent
    (and, after reporting the problem, when unreadable)."""
    for key in ("handle_visibility", "handle_visible"):
        if key in o:
            try:
                v = float(np.asarray(o[key]).reshape(-1)[0])
                if v in (0.0, 1.0):
                    return v != 0
            except (TypeError, ValueError, IndexError, OverflowError):
                pass
            col.add(PosebenchError("must be 0 or 1", file=ap, field=f"{prefix}.{key}"))
            break
    return True


def _gt_table(rows: dict, col, counts: dict) -> BoxTable:
    """The checked boxes of the raw rows (a box with a problem is reported and dropped)."""
    n = len(rows["iid"])
    RT = np.tile(np.eye(4), (n, 1, 1))
    if n:
        RT[:, :3, :3] = np.concatenate(rows["M"])
        RT[:, :3, 3] = np.concatenate(rows["t"])
    scale = np.concatenate(rows["size"]) if n else np.zeros((0, 3))
    R, t, size, pose_probs = metric_from_legacy(RT, scale)
    fieldname = {"RT": "rotation", "R": "rotation", "t": "translation", "size": "size"}
    bad = np.zeros(n, dtype=bool)
    # (rows in pose_probs have R = identity, so box_problems does not report R for them again)
    for i, fld, msg in sorted(pose_probs + box_problems(R, t, size), key=lambda p: p[0]):
        col.add(PosebenchError(msg, file=rows["file"][i],
                               field=f"{rows['prefix'][i]}.{fieldname[fld]}"))
        bad[i] = True
    counts["gt_objects_invalid"] += int(bad.sum())
    keep = np.flatnonzero(~bad)
    return BoxTable.from_poses(
        [rows["iid"][i] for i in keep], [rows["cat"][i] for i in keep], R[keep], t[keep],
        size[keep], handle_visible=np.asarray(rows["hv"], dtype=bool)[keep] if n else None,
        RT=RT[keep], scale=scale[keep], source=[rows["src"][i] for i in keep])


def _objects(entry, file, frame, col):
    """The object dicts of one annotation entry (``[]`` = empty GT); ``None`` after a problem."""
    if entry is None:
        return []
    if isinstance(entry, dict):
        return [entry] if entry else []
    if isinstance(entry, (list, tuple)) and all(isinstance(o, dict) for o in entry):
        return [o for o in entry if o]
    col.add(PosebenchError(f"expected a dict (or a list of dicts), got {type(entry).__name__}",
                           file=file, field=f"annotations[{frame}]"))
    return None


def _read_object(o: dict, file, prefix, col):
    vals = []
    ok = True
    for key, shape in (("rotation", (3, 3)), ("translation", (3,)), ("size", (3,))):
        if key not in o:
            col.add(PosebenchError(f"missing key (keys present: {', '.join(sorted(map(str, o)))})",
                                   file=file, field=f"{prefix}.{key}"))
            ok = False
            continue
        a = as_vector(o[key], shape, file=file, fld=f"{prefix}.{key}", col=col)
        ok = ok and a is not None
        vals.append(a)
    return tuple(vals) if ok else None


def _name_mismatch(name, cat, obj, seq, frame) -> bool:
    if not isinstance(name, str):
        return False
    parts = name.strip().replace("\\", "/").split("/")
    if len(parts) != 4:
        return True
    c, o, s, f = parts
    if not (f.isascii() and f.isdigit()):  # plain ASCII digits only (no "0_9", no "٣")
        return True
    same_frame = int(f) == frame
    same_obj = o == obj or (o.isascii() and o.isdigit() and obj.isascii() and obj.isdigit()
                                and int(o) == int(obj))
    return not (canonical_category(c) == cat and same_obj and s == seq and same_frame)


# ----- the dataset ---------------------------------------------------------------------------
from posebench.datasets.base import VideoDataset  # noqa: E402  (after the reader it uses)


class Wild6D(VideoDataset):
    """The Wild6D test set (:mod:`posebench.datasets.base`)."""

    def load_gt(self, data_root, problems=None) -> GroundTruth:
        return load_wild6d(data_root, categories=self.categories, problems=problems)

    def frame_gt(self, data_root) -> GroundTruth:
        return load_wild6d(data_root, categories=self.categories)

    def gt_shapes(self, data_root, obj_models=None):
        return None, ("Wild6D releases no ground-truth shapes (no instance meshes in its test "
                      "set): shape metrics are not computed")

    def visible_fractions(self, data_root, gt):
        """None: one segmenter mask of the visible object per frame and no instance meshes."""
        from posebench.visibility import Visibility

        return Visibility(None, "no visible fractions for wild6d: its frames have one segmenter "
                          "mask of the visible object and it releases no meshes of the test "
                          "objects (the full silhouette needs them)")


DATASET = Wild6D(
    "wild6d", tuple(WILD6D_CATEGORIES), split="test", default_format="csv",
    data_root="the Wild6D test_set/ folder (test_list_<cat>.txt, pkl_annotations/)",
    description="Wild6D test set (Fu & Wang, NeurIPS 2022): 5 categories, GT from the released "
                "layout",
    env_var="POSEBENCH_WILD6D", compatible=("synth",), category_from_file_name=True)
