"""Pairing: which predictions and GTs meet, and in which order (no geometry, no AP).

Predictions and GTs are grouped by (category, evaluation frame); every (prediction, GT) of the
same group is a candidate *pair*. The tables are re-ordered once, so that

- a category's predictions are one contiguous block, frame by frame in ``EvalSet.frames`` order,
  and within a frame in the protocol's matching order (:meth:`Protocol.pred_sort_keys`);
- a category's GTs likewise, within a frame in the protocol's GT order.

This order is also the order in which the NOCS-lineage code concatenates a class's predictions
before its AP, which the legacy protocols rely on.

Wild6D-layout datasets (:attr:`posebench.datasets.base.Dataset.video_ids`): a frame with an id of
the form ``<cat>/<obj>/<seq>/<frame>`` is an evaluation frame of category ``<cat>`` only. Only the
video's own object is annotated (other objects in view are not), and the official Wild6D script
evaluates one category at a time over that category's test list; so a row of another category on
such a frame is not scored but counted (``pred_ignored_other_category_video`` /
``gt_ignored_other_category_video``).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from posebench.errors import PosebenchError
from posebench.records import BoxTable, EvalSet


@dataclass
class Layout:
    """The sorted predictions and GTs of one evaluation, and their candidate pairs.

    Attributes (``M`` predictions, ``N`` GTs, ``K`` pairs, ``C`` categories, all kept rows):
        categories: the dataset's categories (the columns of every result).
        frames: the evaluation frame ids.
        pred, gt: the kept rows, sorted as described in the module docstring.
        pred_cat, gt_cat: ``(M,)``, ``(N,)`` category index into ``categories``.
        pred_frame, gt_frame: ``(M,)``, ``(N,)`` frame index into ``frames``.
        pred_group, gt_group: ``(M,)``, ``(N,)`` group id ``cat * len(frames) + frame``
            (non-decreasing).
        pred_rank, gt_rank: ``(M,)``, ``(N,)`` position within the group (0-based).
        gt_symmetry: ``(N,)`` object array, the symmetry label of each GT (its own
            ``BoxTable.symmetry``, else :func:`posebench.categories.default_symmetry`).
        pair_pred, pair_gt: ``(K,)`` indices into ``pred`` / ``gt`` of every candidate pair,
            ordered by prediction.
        pred_slices, gt_slices: per category, the ``slice`` of its rows in ``pred`` / ``gt``.
        counts: rows dropped here (category not in ``categories``, frame not an evaluation frame).
    """

    categories: tuple[str, ...]
    frames: list[str]
    pred: BoxTable
    gt: BoxTable
    pred_cat: np.ndarray
    gt_cat: np.ndarray
    pred_frame: np.ndarray
    gt_frame: np.ndarray
    pred_group: np.ndarray
    gt_group: np.ndarray
    pred_rank: np.ndarray
    gt_rank: np.ndarray
    gt_symmetry: np.ndarray
    pair_pred: np.ndarray
    pair_gt: np.ndarray
    pred_slices: list[slice]
    gt_slices: list[slice]
    counts: dict = field(default_factory=dict)

    @property
    def gt_symmetric(self) -> np.ndarray:
        """``(N,)`` bool: the GT's label is ``"y"`` (continuous about y, the NOCS rule)."""
        return np.asarray(self.gt_symmetry == "y", dtype=bool).reshape(-1)

    @property
    def n_pred(self) -> int:
        return len(self.pred)

    @property
    def n_gt(self) -> int:
        return len(self.gt)

    @property
    def n_pairs(self) -> int:
        return int(self.pair_pred.shape[0])


def _index(values: np.ndarray, mapping: dict) -> np.ndarray:
    n = len(values)
    return np.fromiter(map(mapping.get, values.tolist(), itertools.repeat(-1, n)),
                       dtype=np.int64, count=n)


def _video_category(frame_id) -> str | None:
    parts = str(frame_id).split("/")
    return parts[0] if len(parts) == 4 and all(parts) else None


def _ranks(group: np.ndarray) -> np.ndarray:
    """Position of each row within its run of equal (sorted) ``group`` values."""
    n = len(group)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    start = np.ones(n, dtype=bool)
    start[1:] = group[1:] != group[:-1]
    first = np.maximum.accumulate(np.where(start, np.arange(n), 0))
    return np.arange(n) - first


def _slices(cat: np.ndarray, n_cat: int) -> list[slice]:
    bounds = np.searchsorted(cat, np.arange(n_cat + 1), side="left")
    return [slice(int(bounds[i]), int(bounds[i + 1])) for i in range(n_cat)]


def gt_symmetry(gt: BoxTable) -> np.ndarray:
    """``(N,)`` object array: each GT's symmetry label, its own (``gt.symmetry``) where set, else
    :func:`posebench.categories.default_symmetry` of its category and handle visibility.
    Raises ``PosebenchError`` for a row without a label whose category has no default."""
    from posebench import categories as cats_mod

    n = len(gt)
    out = np.empty(n, dtype=object)
    own = np.asarray(gt.symmetry, dtype=object).reshape(n)
    unset = np.fromiter((v is None for v in own.tolist()), dtype=bool, count=n)
    out[~unset] = own[~unset]
    if unset.any():
        try:
            out[unset] = cats_mod.default_symmetry(gt.category[unset], gt.handle_visible[unset])
        except ValueError as exc:
            raise PosebenchError(f"{exc}: no default symmetry; label its ground truth "
                                 f"(BoxTable.symmetry)", field="category") from None
    return out


def build_layout(evalset: EvalSet, protocol) -> Layout:
    """Sort and pair the rows of ``evalset`` for ``protocol`` (see :class:`Layout`)."""
    categories = tuple(evalset.categories)
    frames = list(evalset.frames)
    cat_index = {c: i for i, c in enumerate(categories)}
    frame_index = {f: i for i, f in enumerate(frames)}
    if len(frame_index) != len(frames):
        raise PosebenchError("duplicate frame ids in the evaluation set")
    n_frames = max(len(frames), 1)
    counts: dict = {}

    frame_cat = None
    from posebench.datasets.registry import has_video_ids

    if has_video_ids(evalset.dataset):
        # Only frame ids of the form <cat>/<obj>/<seq>/<frame> carry a category.
        frame_cat = np.array([_video_category(f) for f in frames] + [None], dtype=object)

    def prepare(table: BoxTable, kind: str, sort_keys_fn):
        c = _index(table.category, cat_index)
        f = _index(table.image_id, frame_index)
        bad_cat = c < 0
        bad_frame = (f < 0) & ~bad_cat
        counts[f"{kind}_ignored_category"] = int(bad_cat.sum())
        counts[f"{kind}_ignored_not_eval_frame"] = int(bad_frame.sum())
        keep = ~(bad_cat | bad_frame)
        if frame_cat is not None:
            fc = frame_cat[f]
            other = keep & (fc != None) & (fc != table.category)  # noqa: E711
            counts[f"{kind}_ignored_other_category_video"] = int(other.sum())
            keep &= ~other
        if not keep.all():
            table, c, f = table.take(keep), c[keep], f[keep]
        order = np.lexsort(tuple(sort_keys_fn(table)) + (f, c))
        table, c, f = table.take(order), c[order], f[order]
        group = c * n_frames + f
        return table, c, f, group, _ranks(group)

    pred, pc, pf, pg, pr = prepare(protocol.prepare_predictions(evalset.pred), "pred",
                                   protocol.pred_sort_keys)
    gt, gc, gf, gg, gr = prepare(evalset.gt, "gt", protocol.gt_sort_keys)

    gt_sym = gt_symmetry(gt)

    # Candidate pairs: every GT of the prediction's group.
    lo = np.searchsorted(gg, pg, side="left")
    hi = np.searchsorted(gg, pg, side="right")
    n = (hi - lo).astype(np.int64)
    k = int(n.sum())
    pair_pred = np.repeat(np.arange(len(pred), dtype=np.int64), n)
    offs = np.arange(k, dtype=np.int64) - np.repeat(np.cumsum(n) - n, n)
    pair_gt = np.repeat(lo.astype(np.int64), n) + offs

    return Layout(
        categories=categories, frames=frames, pred=pred, gt=gt,
        pred_cat=pc, gt_cat=gc, pred_frame=pf, gt_frame=gf,
        pred_group=pg, gt_group=gg, pred_rank=pr, gt_rank=gr,
        gt_symmetry=gt_sym,
        pair_pred=pair_pred, pair_gt=pair_gt,
        pred_slices=_slices(pc, len(categories)), gt_slices=_slices(gc, len(categories)),
        counts=counts,
    )
