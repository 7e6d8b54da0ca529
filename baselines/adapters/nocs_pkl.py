"""NOCS-lineage per-image results pickles <-> the standard CSV prediction format.

Two directions (CLI: ``posebench convert``, ``docs/baselines.md``):

**Pickles to CSV** (:func:`pickles_to_csv`). A folder of ``results_*.pkl`` as written by NOCS,
Shape-Prior (SPD) and its forks (SGPA, DualPoseNet, ...), or the Wild6D / RePoNet script, is read
with :func:`posebench.formats.nocs_pkl.read_results` (restricted unpickler, both pose
conventions, scalars broadcast, Wild6D categories from the file name) and its *predictions* are
written with :func:`posebench.formats.predictions.write_predictions`: class ids become category
names, scores are kept exactly (float32 -> float64 is exact), the metric box is ``R = M /
cbrt(det M)``, ``size = scale * cbrt(det M)``, ``t = RT[:3, 3]``. The GT stored in the pickles is
ignored (it is counted): the standard format carries predictions only, the GT comes from the
dataset when the CSV is scored. Identity matrices (the legacy scripts' "alignment failed"
marker) are kept by default, because the legacy evaluators count them as predictions; they are
counted, and ``drop_identity=True`` removes them.

**CSV + GT to pickles** (:func:`csv_to_pickles`). The predictions are matched to the dataset's
evaluation frames by :func:`posebench.datasets.load_eval_set` (what is ignored is counted) and one
pickle per evaluation frame is written, named as the legacy scripts name them
(:func:`posebench.datasets.ids.legacy_result_name`), with the GT of the dataset (``gt_RTs`` /
``gt_scales`` exactly as the dataset stores them). Two flavours:

``nocs`` (default for ``real275`` / ``camera25``): the dict NOCS' ``detect_eval.py`` and
Shape-Prior's ``evaluate.py`` write and their ``compute_mAP`` reads::

    gt_class_ids (N,) int32 1..6     gt_bboxes (N, 4) int32 [y1, x1, y2, x2]
    gt_RTs (N, 4, 4) float64         gt_scales (N, 3) float64     gt_handle_visibility (N,) int32
    pred_class_ids (M,) int32        pred_bboxes (M, 4) int32     pred_scores (M,) float32
    pred_RTs (M, 4, 4) float64       pred_scales (M, 3) float64

``wild6d`` (default for ``wild6d`` / ``synth``): what the official Wild6D ``evaluate_wild6d.py``
(``detect()``) writes and its ``evaluate()`` expects: exactly one GT object and one prediction
per frame, with scalars where the script has them::

    gt_class_ids int        gt_bboxes (4,) int64          gt_RTs (1, 4, 4) float64
    gt_scales (1, 3) float64                              gt_handle_visibility int (1)
    pred_class_ids int      pred_bboxes (1, 4) int64      pred_scores float
    pred_RTs (1, 4, 4) float64                            pred_scales (1, 3) float64

In the ``wild6d`` flavour a frame with several predictions keeps its highest-scoring one (the
others are counted as ``pred_dropped_extra``); a frame without a prediction gets the script's
failure placeholder (identity matrix, unit scales) with a score below every real score
(``pred_placeholders``), so that the AP is unchanged (an extra lowest-ranked false positive
does not move the precision envelope) while TP / #predictions ("Acc") is not. A frame whose GT
does not hold exactly one object cannot be written in this flavour (use ``nocs``).

Prediction matrices follow ``convention``: ``srt`` (default; what NOCS, SPD and the Wild6D script
write: ``RT[:3, :3] = s R`` with ``s = ||size||`` and ``scales = size / s``, NOCS-normalised) or
``rt`` (``[R | t]`` with metric ``scales = size``, as GPV-Pose / HS-Pose write). Both describe
the same box. The 2D boxes are not known from a CSV: they are the image-clipped bounds of the
projected 3D box (intrinsics from the video's ``metadata`` for ``wild6d`` / ``synth``, the
published fixed intrinsics for ``real275`` / ``camera25``), never all zeros (the legacy
``trim_zeros`` would drop all-zero rows together with their scores).

The pickles are written with protocol 2 and numpy globals spelled ``numpy.core.multiarray`` (not
numpy 2's ``numpy._core``), so that Python 3 with numpy 1.x, the environment of those scripts,
loads them; numpy 2 loads them too.

Convention: ``docs/conventions.md``; legacy matrices as in ``/work/shared/specs/legacy-protocols.md``.
"""
from __future__ import annotations

import io
import pickle
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from posebench.errors import PosebenchError
from posebench.records import NOCS_CATEGORIES, BoxTable

__all__ = ["FLAVOURS", "CONVENTIONS", "INTRINSICS", "ConvertReport", "pickles_to_csv",
           "csv_to_pickles", "legacy_matrices", "project_boxes_2d", "results_dict",
           "dumps_legacy", "default_flavour"]

#: Dict layouts of :func:`csv_to_pickles`.
FLAVOURS: tuple[str, ...] = ("nocs", "wild6d")
#: Matrix conventions of the written predictions.
CONVENTIONS: tuple[str, ...] = ("srt", "rt")
#: Fixed pinhole intrinsics ``(fx, fy, cx, cy, width, height)`` of the NOCS datasets (the values
#: in NOCS' and Shape-Prior's evaluation code).
INTRINSICS: dict[str, tuple] = {
    "real275": (591.0125, 590.16775, 322.525, 244.11084, 640, 480),
    "camera25": (577.5, 577.5, 319.5, 239.5, 640, 480),
}
#: Pickle protocol of the written files (readable by Python 2.3+ and every Python 3).
PICKLE_PROTOCOL = 2


@dataclass
class ConvertReport:
    """What a conversion did.

    Attributes:
        direction: ``"nocs-pkl->csv"`` or ``"csv->nocs-pkl"``.
        source: the input path. out: the output path (CSV file or pickle folder).
        files: the files written.
        counts: bookkeeping (keys depend on the direction, see the functions).
        notes: human-readable remarks (what was ignored, dropped, replaced).
    """

    direction: str
    source: str
    out: str
    files: list = field(default_factory=list)
    counts: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)

    def summary(self) -> str:
        c = self.counts
        if self.direction == "nocs-pkl->csv":
            return (f"converted {c.get('predictions_written', 0)} predictions from "
                    f"{c.get('files_read', 0)} results pickle(s) ({c.get('frames', 0)} images) "
                    f"to {self.out}; {c.get('gt_objects_ignored', 0)} GT objects in the pickles "
                    "ignored")
        return (f"wrote {len(self.files)} results pickle(s) ({c.get('flavour')} flavour, "
                f"{c.get('convention')} matrices) with {c.get('predictions_written', 0)} "
                f"predictions and {c.get('gt_objects', 0)} GT objects to {self.out}")


def default_flavour(dataset: str) -> str:
    """``wild6d`` for ``wild6d`` / ``synth`` (the Wild6D script's layout), else ``nocs``."""
    return "wild6d" if dataset in ("wild6d", "synth") else "nocs"


# ----------------------------------------------------------------------------------------------
# pickles -> CSV


def pickles_to_csv(src, out, dataset: str, *, drop_identity: bool = False,
                   method: str | None = None, overwrite: bool = False) -> ConvertReport:
    """Convert NOCS-style results pickles to a standard predictions CSV (+ ``meta.json``).

    Args:
        src: a folder (searched recursively for ``results_*.pkl``) or one pickle.
        out: a predictions folder (``<out>/predictions.csv`` + ``meta.json``) or a ``.csv`` path.
        dataset: ``real275``, ``camera25``, ``wild6d`` or ``synth`` (image-id scheme and class
            rules of :func:`posebench.formats.nocs_pkl.read_results`).
        drop_identity: drop identity-matrix predictions (failed alignments) instead of keeping
            them as the legacy evaluators do.
        method: ``meta.json`` ``method`` (default: the name of ``src``).
        overwrite: replace an existing ``out`` CSV.

    Returns:
        :class:`ConvertReport` with counts ``files_read``, ``files_skipped``, ``frames``,
        ``predictions_read``, ``predictions_written``, ``pred_identity_pose``,
        ``pred_identity_dropped``, ``pred_ignored_background``, ``gt_objects_ignored``.

    Raises:
        PosebenchError: unreadable or malformed pickles (first problem, naming file and key),
            unknown dataset, an existing output without ``overwrite``.
    """
    from posebench.datasets import get_dataset
    from posebench.formats.nocs_pkl import read_results
    from posebench.formats.predictions import write_predictions

    info = get_dataset(dataset)
    src_p = Path(src)
    csv_path, folder = _csv_target(out)
    if csv_path.exists() and not overwrite:
        raise PosebenchError("exists; pass --force to replace it", file=csv_path)
    res = read_results(src_p, dataset=info.name, categories=NOCS_CATEGORIES)
    pred = res.pred
    ident = np.all(pred.RT == np.eye(4), axis=(1, 2))
    notes = list(res.notes)
    if drop_identity and ident.any():
        pred = pred.take(np.flatnonzero(~ident))
        notes.append(f"{int(ident.sum())} identity-matrix prediction(s) (failed alignments) dropped")
    elif ident.any():
        notes.append(f"{int(ident.sum())} identity-matrix prediction(s) (failed alignments) kept, "
                     "as the legacy evaluators count them (use --drop-identity to drop them)")
    if len(res.gt):
        notes.append(f"{len(res.gt)} GT object(s) stored in the pickles ignored: the GT comes "
                     "from the dataset when the CSV is scored")
    meta = {
        "method": method or (src_p.stem if src_p.is_file() else src_p.name) or "converted",
        "dataset": info.name,
        "split": info.split,
        "notes": f"converted by posebench convert from {res.counts.get('files_read', 0)} "
                 f"NOCS-style results pickle(s) in {src_p}",
        "converted_from": {"format": "nocs-pkl", "source": str(src_p),
                           "frames": int(res.counts.get("frames", 0))},
    }
    written = write_predictions(folder if folder is not None else csv_path, pred, meta=meta)
    counts = {
        "files_read": int(res.counts.get("files_read", 0)),
        "files_skipped": int(res.counts.get("files_skipped", 0)),
        "frames": int(res.counts.get("frames", 0)),
        "predictions_read": int(len(res.pred)),
        "predictions_written": int(len(pred)),
        "pred_identity_pose": int(ident.sum()),
        "pred_identity_dropped": int(ident.sum()) if drop_identity else 0,
        "pred_ignored_background": int(res.counts.get("pred_ignored_background", 0)),
        "gt_objects_ignored": int(len(res.gt)),
    }
    return ConvertReport("nocs-pkl->csv", str(src_p), str(written), [str(written)], counts, notes)


def _csv_target(out) -> tuple[Path, Path | None]:
    """``(csv path, folder or None)``: a ``.csv`` path is written as is; a folder gets
    ``predictions.csv``."""
    p = Path(out)
    if p.suffix.lower() == ".csv":
        return p, None
    if p.exists() and not p.is_dir():
        raise PosebenchError("exists and is not a folder", file=p)
    return p / "predictions.csv", p


# ----------------------------------------------------------------------------------------------
# CSV + GT -> pickles


def csv_to_pickles(preds, out, dataset: str, data_root, *, flavour: str = "auto",
                   convention: str = "srt", overwrite: bool = False) -> ConvertReport:
    """Write legacy per-image results pickles from standard predictions plus the dataset's GT.

    Args:
        preds: a predictions folder or CSV file (standard format).
        out: the output folder (created); one ``results_*.pkl`` per evaluation frame.
        dataset: ``wild6d``, ``synth``, ``real275`` or ``camera25``.
        data_root: the dataset folder the GT is read from (as for ``posebench score``).
        flavour: ``auto`` (:func:`default_flavour`), ``nocs`` or ``wild6d`` (module docstring).
        convention: ``srt`` or ``rt`` for the prediction matrices (module docstring).
        overwrite: allow an ``out`` folder that already holds ``results_*.pkl`` files (files of
            the same name are replaced, others are left alone).

    Returns:
        :class:`ConvertReport` with counts ``frames``, ``gt_objects``, ``predictions_read``,
        ``predictions_written``, ``pred_ignored_not_eval_frame``, ``pred_ignored_unknown_frame``,
        ``pred_ignored_category``, ``pred_dropped_extra``, ``pred_placeholders``, ``flavour``,
        ``convention``.

    Raises:
        PosebenchError: bad predictions or GT (as ``posebench score``), unknown flavour or
            convention, a frame the ``wild6d`` flavour cannot hold, an existing output.
    """
    from posebench.datasets import load_eval_set

    fl = default_flavour(dataset) if flavour == "auto" else str(flavour).lower()
    if fl not in FLAVOURS:
        raise PosebenchError(f"unknown flavour '{flavour}' (known: auto, {', '.join(FLAVOURS)})",
                             field="flavour")
    conv = str(convention).lower()
    if conv not in CONVENTIONS:
        raise PosebenchError(f"unknown convention '{convention}' (known: {', '.join(CONVENTIONS)})",
                             field="convention")
    out_dir = Path(out)
    if out_dir.exists() and not out_dir.is_dir():
        raise PosebenchError("exists and is not a folder", file=out_dir)
    if out_dir.is_dir() and any(out_dir.glob("results_*.pkl")) and not overwrite:
        raise PosebenchError("already holds results_*.pkl files; choose an empty folder or pass "
                             "--force", file=out_dir)
    es = load_eval_set(dataset, preds, data_root=data_root, fmt="csv")
    name = es.dataset
    gt_groups = _groups(es.gt.image_id)
    pred_groups = _groups(es.pred.image_id)
    notes = list(es.info.get("notes", []))
    counts = {"frames": len(es.frames), "gt_objects": len(es.gt),
              "predictions_read": int(es.counts.get("pred_rows_read", len(es.pred))),
              "predictions_written": 0, "pred_dropped_extra": 0, "pred_placeholders": 0,
              "flavour": fl, "convention": conv}
    for k in ("pred_ignored_not_eval_frame", "pred_ignored_unknown_frame", "pred_ignored_category"):
        counts[k] = int(es.counts.get(k, 0))

    if fl == "wild6d":
        bad = [f for f in es.frames if len(gt_groups.get(f, ())) != 1]
        if bad:
            raise PosebenchError(
                f"{len(bad)} evaluation frame(s) (e.g. {bad[0]}) do not hold exactly one GT "
                "object: the Wild6D script's results dict holds one object per frame; use "
                "--flavour nocs", field="flavour")
        placeholder_score = (float(np.min(es.pred.score)) - 1.0) if len(es.pred) else 0.0
        placeholder_score = min(placeholder_score, 0.0)

    cams = _Cameras(name, data_root)
    out_dir.mkdir(parents=True, exist_ok=True)
    from posebench.datasets.ids import legacy_result_name

    files = []
    for fr in es.frames:
        g = es.gt.take(gt_groups.get(fr, _EMPTY))
        p = es.pred.take(pred_groups.get(fr, _EMPTY))
        K, w, h = cams.get(fr)
        if fl == "wild6d":
            if len(p) > 1:
                best = int(np.argsort(-p.score, kind="stable")[0])
                counts["pred_dropped_extra"] += len(p) - 1
                p = p.take(np.array([best]))
            placeholder = len(p) == 0
            if placeholder:
                counts["pred_placeholders"] += 1
            d = results_dict(g, p, flavour="wild6d", convention=conv, K=K, width=w, height=h,
                             placeholder_score=placeholder_score if placeholder else None)
            counts["predictions_written"] += 0 if placeholder else 1
        else:
            d = results_dict(g, p, flavour="nocs", convention=conv, K=K, width=w, height=h)
            counts["predictions_written"] += len(p)
        path = out_dir / legacy_result_name(name, fr)
        path.write_bytes(dumps_legacy(d))
        files.append(str(path))
    if counts["pred_dropped_extra"]:
        notes.append(f"{counts['pred_dropped_extra']} prediction(s) dropped: the wild6d flavour "
                     "keeps the highest-scoring prediction of each frame (use --flavour nocs to "
                     "keep all)")
    if counts["pred_placeholders"]:
        notes.append(f"{counts['pred_placeholders']} frame(s) without prediction got the Wild6D "
                     "script's failure placeholder (identity matrix) with a score below every "
                     "real score: AP unchanged, Acc (TP / predictions) lower")
    if cams.fallback:
        notes.append(f"{cams.fallback} frame(s) without readable intrinsics: their 2D boxes are "
                     "the whole image")
    return ConvertReport("csv->nocs-pkl", str(preds), str(out_dir), files, counts, notes)


_EMPTY = np.zeros(0, dtype=np.int64)


def _groups(ids) -> dict:
    groups: dict = {}
    for i, x in enumerate(ids):
        groups.setdefault(x, []).append(i)
    return {k: np.asarray(v, dtype=np.int64) for k, v in groups.items()}


class _Cameras:
    """Intrinsics ``(K (3, 3), width, height)`` per frame, cached per video."""

    def __init__(self, dataset: str, data_root):
        self.dataset = dataset
        self.root = Path(data_root)
        self.cache: dict = {}
        self.fallback = 0

    def get(self, image_id: str):
        if self.dataset in INTRINSICS:
            fx, fy, cx, cy, w, h = INTRINSICS[self.dataset]
            return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), w, h
        video = image_id.rsplit("/", 1)[0]
        if video not in self.cache:
            from baselines.observation import read_metadata

            try:
                meta = read_metadata(self.root / video / "metadata")
                self.cache[video] = (meta["K"], meta.get("w"), meta.get("h"))
            except PosebenchError:
                self.cache[video] = (None, None, None)
        K, w, h = self.cache[video]
        if K is None:
            self.fallback += 1
        return K, w, h


def legacy_matrices(R, t, size, convention: str = "srt"):
    """Legacy ``(RT (N, 4, 4), scales (N, 3))`` of metric boxes.

    ``srt``: ``RT[:3, :3] = s R``, ``scales = size / s`` with ``s = ||size||`` (NOCS-normalised
    extents, diagonal 1). ``rt``: ``RT = [R | t]``, ``scales = size``. Both give the same box
    under :func:`posebench.formats.checks.metric_from_legacy` (up to rounding).

    Args: R ``(N, 3, 3)``, t ``(N, 3)``, size ``(N, 3)`` metres.
    """
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    n = R.shape[0]
    t = np.asarray(t, dtype=np.float64).reshape(n, 3)
    size = np.asarray(size, dtype=np.float64).reshape(n, 3)
    RT = np.tile(np.eye(4), (n, 1, 1))
    RT[:, :3, 3] = t
    if convention == "srt":
        s = np.linalg.norm(size, axis=1)
        RT[:, :3, :3] = s[:, None, None] * R
        return RT, size / s[:, None]
    if convention == "rt":
        RT[:, :3, :3] = R
        return RT, size.copy()
    raise ValueError(f"unknown convention {convention!r} (known: {', '.join(CONVENTIONS)})")


def project_boxes_2d(R, t, size, K, width, height) -> np.ndarray:
    """``(N, 4)`` int64 legacy 2D boxes ``[y1, x1, y2, x2]`` of projected 3D boxes.

    The bounds of the 8 projected corners, clipped to the image; at least one pixel wide and
    high, never all zeros. Without ``K`` (or with a corner behind the camera) the box is the
    whole image.

    Args: R ``(N, 3, 3)``, t ``(N, 3)``, size ``(N, 3)``; ``K (3, 3)`` or None; image size.
    """
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    n = R.shape[0]
    w = int(width) if width else 640
    h = int(height) if height else 480
    out = np.tile(np.array([0, 0, h - 1, w - 1], dtype=np.int64), (n, 1))
    if K is None or n == 0:
        return out
    t = np.asarray(t, dtype=np.float64).reshape(n, 3)
    size = np.asarray(size, dtype=np.float64).reshape(n, 3)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)],
                     dtype=np.float64) / 2.0
    corners = np.einsum("nij,nkj->nki", R, signs[None] * size[:, None, :]) + t[:, None, :]
    z = corners[..., 2]
    ok = (z > 1e-6).all(axis=1)
    zc = np.where(z > 1e-6, z, 1.0)
    u = K[0, 0] * corners[..., 0] / zc + K[0, 2]
    v = K[1, 1] * corners[..., 1] / zc + K[1, 2]
    x1 = np.clip(np.floor(u.min(axis=1)), 0, w - 2)
    y1 = np.clip(np.floor(v.min(axis=1)), 0, h - 2)
    x2 = np.clip(np.ceil(u.max(axis=1)), x1 + 1, w - 1)
    y2 = np.clip(np.ceil(v.max(axis=1)), y1 + 1, h - 1)
    box = np.stack([y1, x1, y2, x2], axis=1).astype(np.int64)
    out[ok] = box[ok]
    return out


def _class_ids(categories) -> np.ndarray:
    try:
        return np.array([NOCS_CATEGORIES.index(c) + 1 for c in categories], dtype=np.int32)
    except ValueError as exc:
        raise PosebenchError(f"not a NOCS category: {exc}") from None


def results_dict(gt: BoxTable, pred: BoxTable, *, flavour: str = "nocs",
                 convention: str = "srt", K=None, width=None, height=None,
                 placeholder_score: float | None = None) -> dict:
    """The legacy results dict of one frame (module docstring: keys, shapes, dtypes).

    Args:
        gt: the frame's GT (its ``RT`` / ``scale`` are written exactly as stored).
        pred: the frame's predictions (written in ``convention``).
        flavour: ``nocs`` or ``wild6d`` (``wild6d``: ``len(gt) == 1`` and ``len(pred) <= 1``;
            with no prediction, ``placeholder_score`` must be given and the Wild6D script's
            failure placeholder is written).
        K, width, height: intrinsics and image size for the 2D boxes (None: whole image).
    """
    gt_box = project_boxes_2d(gt.R, gt.t, gt.size, K, width, height)
    pRT, pscale = legacy_matrices(pred.R, pred.t, pred.size, convention)
    pred_box = project_boxes_2d(pred.R, pred.t, pred.size, K, width, height)
    if flavour == "nocs":
        return {
            "gt_class_ids": _class_ids(gt.category),
            "gt_bboxes": gt_box.astype(np.int32),
            "gt_RTs": np.array(gt.RT, dtype=np.float64),
            "gt_scales": np.array(gt.scale, dtype=np.float64),
            "gt_handle_visibility": gt.handle_visible.astype(np.int32),
            "pred_class_ids": _class_ids(pred.category),
            "pred_bboxes": pred_box.astype(np.int32),
            "pred_scores": pred.score.astype(np.float32),
            "pred_RTs": pRT,
            "pred_scales": pscale,
        }
    if flavour != "wild6d":
        raise ValueError(f"unknown flavour {flavour!r}")
    if len(gt) != 1 or len(pred) > 1:
        raise ValueError(f"the wild6d flavour holds one GT and at most one prediction, got "
                         f"{len(gt)} and {len(pred)}")
    cid = int(_class_ids(gt.category)[0])
    if len(pred) == 0:
        if placeholder_score is None:
            raise ValueError("no prediction: give placeholder_score")
        pRT, pscale = np.eye(4)[None], np.ones((1, 3))
        pred_box = gt_box
        score = float(placeholder_score)
    else:
        score = float(pred.score[0])
    return {
        "gt_class_ids": cid,
        "gt_bboxes": gt_box[0].astype(np.int64),
        "gt_RTs": np.array(gt.RT, dtype=np.float64).reshape(1, 4, 4),
        "gt_scales": np.array(gt.scale, dtype=np.float64).reshape(1, 3),
        "gt_handle_visibility": int(bool(gt.handle_visible[0])),
        "pred_class_ids": cid,
        "pred_bboxes": pred_box.reshape(1, 4).astype(np.int64),
        "pred_scores": score,
        "pred_RTs": pRT.reshape(1, 4, 4),
        "pred_scales": pscale.reshape(1, 3),
    }


# ----------------------------------------------------------------------------------------------
# legacy-compatible pickling


class _LegacyPickler(pickle._Pickler):  # the pure-Python pickler: save_global can be overridden
    """Protocol-2 pickler that spells numpy 2's ``numpy._core`` globals ``numpy.core``."""

    def save_global(self, obj, name=None):
        module = getattr(obj, "__module__", None) or ""
        if module == "numpy._core" or module.startswith("numpy._core."):
            qual = name or getattr(obj, "__qualname__", None) or obj.__name__
            legacy = "numpy.core" + module[len("numpy._core"):]
            self.write(pickle.GLOBAL + legacy.encode("ascii") + b"\n" + qual.encode("ascii") + b"\n")
            self.memoize(obj)
            return
        super().save_global(obj, name)


def dumps_legacy(obj) -> bytes:
    """Pickle ``obj`` (plain containers, numbers, numpy arrays and scalars) with protocol 2 and
    numpy globals under ``numpy.core`` (loadable by numpy 1.x and 2.x)."""
    buf = io.BytesIO()
    _LegacyPickler(buf, protocol=PICKLE_PROTOCOL).dump(obj)
    return buf.getvalue()
