"""Protocol ``wild6d-official``: the numbers the official Wild6D evaluation prints, bit for bit.

The official code (``evaluate_wild6d.py`` and ``lib/utils.py`` of the Wild6D release) is the
NOCS-lineage evaluation with the axis-1 IoU, run one category at a time. Everything
``nocs-fixed`` computes is unchanged (IoU, errors, float32 IoU matrix, strict thresholds, IoU-0.1
pose gating, float32-recall VOC AP, the threshold grids). What differs, as that code does it:

- **Scores are ignored**: every prediction's score is 1.0 (the script writes ``pred_scores =
  1.0``); the report notes it.
- **Frame order and overwrites**: the script writes one results file per frame, named
  ``results_<annotation name with '/' -> '_'>.pkl`` from the frame's annotation entry (so names
  that say ``cup`` sort as ``cup``, zero-padded frame numbers as written), walking the category's
  test list in line order, so a later frame whose file name equals an earlier one's replaces it;
  then it reads the files in sorted name order. posebench reads the same names from the
  ``--data-root`` (test lists and annotation files) and orders and drops the frames alike; rows on
  a replaced frame are not scored (``counts.pred_ignored_not_eval_frame``,
  ``counts.input.official_frames_overwritten``).
- **Tie order**: ``np.argsort(scores)[::-1]`` with NumPy 1.x's introsort
  (:func:`metrics.argsort_numpy1_desc`), emulated exactly so the numbers do not depend on the
  installed NumPy or the CPU: for a category's AP over all its predictions, and within a frame.

Decisions for what the script never produces (it writes exactly one prediction per annotated
frame): a frame **without prediction** is a miss (its GT counts in the IoU numbers; with no match
at IoU 0.1 it is not in the pose numbers), as the release's ``compute_mAP`` scores a results entry
without predictions; **several predictions on a frame** are all scored (each at score 1.0,
matched in the NumPy-1 order, i.e. the later row first for up to 16, the others false positives
unless they match), as ``compute_mAP`` scores a results entry holding several predictions. Both
are counted (``counts.input.official_frames_without_prediction``,
``official_frames_with_several_predictions``). See ``docs/protocols.md``.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from posebench.protocols._legacy import LEGACY_THRESHOLD_RULE, LegacyProtocol
from posebench.protocols.base import GATED
from posebench.records import BoxTable

SCORES_IGNORED_NOTE = ("wild6d-official: the submission's scores are ignored (every prediction "
                       "scores 1.0, as in the official Wild6D evaluation)")


def _groups(image_id: np.ndarray, category: np.ndarray) -> np.ndarray:
    """``(M,)`` int group id of each row's (image, category)."""
    keys = np.array([f"{c}\x00{i}" for i, c in zip(image_id.tolist(), category.tolist())],
                    dtype=object)
    _, inv = np.unique(keys, return_inverse=True)
    return inv.reshape(-1)


@dataclass(frozen=True)
class Wild6DOfficialProtocol(LegacyProtocol):
    """``nocs-fixed`` read as the official Wild6D script runs it (see the module docstring)."""

    axis: int = 1

    # ----- inputs --------------------------------------------------------------------------
    def prepare_predictions(self, pred: BoxTable) -> BoxTable:
        if len(pred) == 0:
            return pred
        return replace(pred, score=np.ones(len(pred), dtype=np.float64))

    def prepare_evalset(self, evalset):
        from posebench.errors import PosebenchError

        from posebench.datasets.registry import DATASETS, has_video_ids

        if not has_video_ids(evalset.dataset):
            layout = [n for n in DATASETS if has_video_ids(n)]
            raise PosebenchError(f"protocol wild6d-official scores Wild6D-layout datasets "
                                 f"({', '.join(layout)}), not {evalset.dataset!r}")
        info = dict(getattr(evalset, "info", None) or {})
        notes = list(info.get("notes", []))
        root = info.get("data_root")
        frames = list(evalset.frames)
        if info.get("format") != "nocs-pkl":
            # (NOCS-style results pickles already carry the script's names, in sorted order)
            from posebench.datasets.ids import frame_sort_key

            names, listed = ({}, []) if root is None else official_result_names(
                root, evalset.categories, frames)
            in_list = set(listed)
            owner: dict[tuple, str] = {}
            for f in [f for f in frames if f not in in_list] + listed:
                name = names.get(f) or frame_sort_key(evalset.dataset, f)
                owner[(str(f).split("/")[0], name)] = f  # a later file replaces an earlier one
            frames = [f for (_, name), f in sorted(owner.items(), key=lambda kv: kv[0][1])]
        overwritten = len(evalset.frames) - len(frames)

        pred_groups = {}
        for iid, cat in zip(evalset.pred.image_id.tolist(), evalset.pred.category.tolist()):
            if str(iid).split("/")[0] == cat:
                pred_groups[iid] = pred_groups.get(iid, 0) + 1
        kept_set = set(frames)
        gt_frames = set(evalset.gt.image_id.tolist())
        no_pred = sum(1 for f in frames if f in gt_frames and f not in pred_groups)
        several = sum(1 for f, k in pred_groups.items() if k > 1 and f in kept_set)

        counts = dict(evalset.counts)
        counts["official_frames_overwritten"] = overwritten
        counts["official_frames_without_prediction"] = no_pred
        counts["official_frames_with_several_predictions"] = several
        notes.append(SCORES_IGNORED_NOTE)
        if overwritten:
            notes.append(f"wild6d-official: {overwritten} frame(s) share their results-file name "
                         "with a frame later in the test list, which replaces them (as the "
                         "official script's files do): not scored")
        if no_pred:
            notes.append(f"wild6d-official: {no_pred} annotated frame(s) have no prediction: "
                         "each is a miss")
        if several:
            notes.append(f"wild6d-official: {several} frame(s) have several predictions of their "
                         "category: all are scored (score 1.0 each), at most one can match")
        info["notes"] = notes
        return replace(evalset, frames=frames, counts=counts, info=info)

    # ----- orders --------------------------------------------------------------------------
    def pred_sort_keys(self, pred):
        # np.argsort(scores)[::-1] per (image, category) group, NumPy 1.x order: for groups of up
        # to 16 rows the insertion sort is stable (later row first among equal scores).
        from metrics.legacy_sort import SMALL_QUICKSORT, argsort_numpy1_desc

        n = len(pred)
        key = -np.arange(n, dtype=np.float64)
        if n > SMALL_QUICKSORT + 1:
            g = _groups(pred.image_id, pred.category)
            sizes = np.bincount(g)
            for gid in np.flatnonzero(sizes > SMALL_QUICKSORT + 1).tolist():
                rows = np.flatnonzero(g == gid)
                perm = argsort_numpy1_desc(pred.score[rows])
                key[rows[perm]] = np.arange(len(rows), dtype=np.float64)
        return (key, -pred.score)

    # ----- AP ------------------------------------------------------------------------------
    def average_precision(self, scores, is_tp, n_gt):
        import metrics

        scores = np.asarray(scores, dtype=np.float64)
        perm = metrics.argsort_numpy1_desc(scores)
        tp = np.asarray(is_tp)[..., perm]
        # scores[perm] is non-increasing, so the stable order keeps the NumPy-1 ranking as it is.
        return np.asarray(metrics.average_precision_voc(scores[perm], tp, n_gt, legacy=True,
                                                        ties="stable"), dtype=np.float64)


def official_result_names(root, categories, frames) -> tuple[dict, list]:
    """The official script's results-file name of each evaluation frame, and the frames in the
    order the script writes them.

    Args:
        root: the Wild6D ``test_set/`` folder. categories: the categories evaluated.
        frames: the evaluation frame ids (``<cat>/<obj>/<seq>/<frame>``).

    Returns:
        ``(names, listed)``: ``{frame id: "results_<name>.pkl"}`` from each frame's annotation
        ``name`` (frames whose entry has no string ``name`` are left out and get the canonical
        name), and the frame ids in test-list line order, category by category (a frame listed
        twice at its last line).
    """
    from pathlib import Path

    from posebench.datasets.wild6d import annotation_path, listed_frames
    from posebench.formats.safe_pickle import safe_load

    root = Path(root)
    want = set(frames)
    listed: dict[str, None] = {}  # insertion-ordered: the last listing of a frame counts
    names: dict[str, str] = {}
    cache: dict = {}
    for cat in categories:
        for _line, obj, seq, fr in listed_frames(root, cat):
            iid = f"{cat}/{obj}/{seq}/{fr}"
            if iid not in want:
                continue
            listed.pop(iid, None)
            listed[iid] = None
            key = (cat, obj, seq)
            if key not in cache:
                try:
                    content = safe_load(annotation_path(root, cat, obj, seq))
                    cache[key] = content.get("annotations") if isinstance(content, dict) else None
                except Exception:  # the loader reports unreadable files
                    cache[key] = None
            anns = cache[key]
            entry = anns[fr] if isinstance(anns, (list, tuple)) and fr < len(anns) else None
            if isinstance(entry, (list, tuple)) and entry and isinstance(entry[0], dict):
                entry = entry[0]
            name = entry.get("name") if isinstance(entry, dict) else None
            if isinstance(name, str) and name:
                names[iid] = "results_{}.pkl".format(name.replace("/", "_"))
    return names, list(listed)


PROTOCOL = Wild6DOfficialProtocol(
    name="wild6d-official",
    version="1.0",
    description="the official Wild6D evaluation (evaluate_wild6d.py) reproduced: nocs-fixed "
                "quantities, every score 1.0, its results-file order and overwrites, NumPy 1.x "
                "argsort tie order",
    gating=GATED,
    threshold_rule=LEGACY_THRESHOLD_RULE,
    tie_rule="every score is 1.0; np.argsort(scores)[::-1] as NumPy 1.x's introsort returns it "
             "(metrics.argsort_numpy1_desc), per frame and per category over the frames in "
             "sorted results-file-name order; equal IoU -> later GT first; equal deg+cm -> "
             "earlier GT first",
    axis=1,
)
