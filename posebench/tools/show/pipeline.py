"""``posebench show``: draw the GT and the matched predictions of chosen frames (module
:mod:`posebench.tools.show`)."""
from __future__ import annotations

import io
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from posebench.errors import PosebenchError

__all__ = ["BY", "ShowReport", "FrameObjects", "frame_objects", "select_frames", "show",
           "render_frame", "contact_sheet", "safe_name", "worst_thumbnails",
           "worst_frame_pictures"]

#: ``--worst N --by KEY`` keys, in help order.
BY = ("rotation", "translation", "iou", "missed", "false-positive")

#: Thumbnail width of a contact sheet and the largest width of a GIF frame, pixels.
THUMB_WIDTH = 320
GIF_WIDTH = 480
#: JPEG quality of the full-size frames behind the site's thumbnails, and the thumbnails' zlib
#: level.
FULL_JPEG_QUALITY = 88
THUMB_PNG_LEVEL = 3


@dataclass
class FrameObjects:
    """One frame's objects, from :func:`posebench.scoring.matched.matched_objects`: the GT rows,
    the prediction rows and for each GT the matched prediction (-1: missed)."""

    frame: str
    gt: list = field(default_factory=list)       # layout GT indices
    pred: list = field(default_factory=list)     # layout prediction indices
    reason: str = ""                             # why it was selected (--worst)


@dataclass
class ShowReport:
    """What :func:`show` wrote."""

    out: Path
    frames: list = field(default_factory=list)       # drawn frame ids
    pngs: list = field(default_factory=list)         # relative file names
    sheets: list = field(default_factory=list)
    gif: str | None = None
    missing_images: list = field(default_factory=list)   # (frame, message)
    counts: dict = field(default_factory=dict)
    seconds: float = 0.0

    def summary(self) -> str:
        from posebench.text import plural

        c = self.counts
        line = (f"{plural(len(self.pngs), 'frame picture')} in {self.out} "
                f"({c.get('matched', 0)} matched, {c.get('missed', 0)} missed GT, "
                f"{plural(c.get('false_positive', 0), 'false positive')} drawn)")
        if c.get("outside"):
            line += (f"; {c['outside']} of the boxes wholly outside the image or behind the "
                     "camera (nothing to draw)")
        if self.sheets:
            line += f"; {plural(len(self.sheets), 'contact sheet')}"
        if self.gif:
            line += f"; animation {self.gif}"
        if self.missing_images:
            f, msg = self.missing_images[0]
            line += (f"; {len(self.missing_images)} selected frame(s) without a readable image "
                     f"skipped (first: {msg})")
        return line


def safe_name(frame_id: str) -> str:
    """A file-name stem for a frame id (``/`` and other separators become ``_``)."""
    return "".join(ch if ch.isalnum() or ch in "-." else "_" for ch in str(frame_id))


def frame_objects(m) -> dict:
    """``{frame id: FrameObjects}`` of every evaluation frame of a
    :class:`~posebench.scoring.matched.Matched`."""
    lay = m.layout
    out = {f: FrameObjects(f) for f in lay.frames}
    for g, fi in enumerate(lay.gt_frame.tolist()):
        out[lay.frames[fi]].gt.append(g)
    for p, fi in enumerate(lay.pred_frame.tolist()):
        out[lay.frames[fi]].pred.append(p)
    return out


def _check_records(records: dict, m) -> None:
    """The score file's ``records`` rows are the pipeline's rows (same frames, same order)."""
    lay = m.layout
    pf = records["pred"]["frame"]
    got = np.array([int(x) for x in pf.split()], dtype=np.int64) if pf else np.zeros(0, int)
    if len(got) != lay.n_pred or not np.array_equal(got, lay.pred_frame):
        raise AssertionError("records and matching disagree on the prediction rows")


def select_frames(m, records: dict, dataset, *, frames=None, video=None, sample=None, seed=0,
                  worst=None, by="rotation") -> list:
    """The chosen :class:`FrameObjects`, in drawing order (one selection mode)."""
    lay = m.layout
    objs = frame_objects(m)
    modes = [x for x in ("frames", "video", "sample", "worst")
             if {"frames": frames, "video": video, "sample": sample, "worst": worst}[x]
             is not None]
    if len(modes) != 1:
        raise PosebenchError("choose the frames with exactly one of --frames, --video, "
                             f"--sample N, --worst N (got {', '.join(modes) or 'none'})")
    if frames is not None:
        out = []
        for f in frames:
            try:
                fid = dataset.canonical_image_id(f)
            except ValueError as exc:
                raise PosebenchError(f"--frames: {exc}", field="frames") from None
            if fid not in objs:
                raise PosebenchError(f"--frames: {fid} is not an evaluation frame of this "
                                     f"{dataset.name} set ({len(objs)} frames)", field="frames")
            out.append(objs[fid])
        return out
    if video is not None:
        v = str(video).strip().strip("/")
        out = [objs[f] for f in lay.frames if dataset.unit_of(f)[0] == v]
        if not out:
            units = sorted({dataset.unit_of(f)[0] for f in lay.frames})
            raise PosebenchError(f"--video: no evaluation frame of {v} (videos: "
                                 f"{', '.join(units[:5])}{', ...' if len(units) > 5 else ''})",
                                 field="video")
        return out
    if sample is not None:
        if sample < 1:
            raise PosebenchError(f"--sample must be a positive number, got {sample}")
        rng = np.random.default_rng(seed)
        k = min(int(sample), len(lay.frames))
        idx = np.sort(rng.choice(len(lay.frames), size=k, replace=False))
        return [objs[lay.frames[i]] for i in idx.tolist()]
    if worst < 1:
        raise PosebenchError(f"--worst must be a positive number, got {worst}")
    if by not in BY:
        raise PosebenchError(f"--by must be one of {', '.join(BY)}, got {by!r}")
    return _worst(m, records, objs, int(worst), by)


def _worst(m, records, objs, n, by) -> list:
    lay = m.layout
    pf, gf = lay.pred_frame, lay.gt_frame
    if by in ("rotation", "translation", "iou"):
        vals = {"rotation": m.deg, "translation": m.cm, "iou": -m.iou}[by]
        hit = np.flatnonzero(m.pred_gt >= 0)
        hit = hit[~np.isnan(vals[hit])]
        order = hit[np.argsort(-vals[hit], kind="stable")]
        unit = {"rotation": "deg", "translation": "cm", "iou": ""}[by]
        rows = [(int(pf[p]), f"{abs(float(vals[p])):.3g}{(' ' + unit) if unit else ''}")
                for p in order.tolist()]
    elif by == "missed":
        miss = np.flatnonzero(m.gt_pred < 0)
        cnt = np.bincount(gf[miss], minlength=len(lay.frames))
        order = np.argsort(-cnt, kind="stable")
        rows = [(int(f), f"{int(cnt[f])} missed") for f in order.tolist() if cnt[f] > 0]
    else:
        fp = np.flatnonzero(m.pred_gt < 0)
        score = np.asarray(lay.pred.score, dtype=np.float64)
        order = fp[np.argsort(-score[fp], kind="stable")]
        rows = [(int(pf[p]), f"FP score {float(score[p]):.3g}") for p in order.tolist()]
    out, seen = [], set()
    for fi, why in rows:
        if fi in seen:
            continue
        seen.add(fi)
        fo = objs[lay.frames[fi]]
        fo.reason = f"worst by {by} #{len(out) + 1}: {why}"
        out.append(fo)
        if len(out) == n:
            break
    if not out:
        what = {"missed": "missed GT", "false-positive": "false positive"}.get(by, "matched pair")
        raise PosebenchError(f"--worst --by {by}: nothing to rank (no {what} at the IoU gate "
                             f"{m.gate_iou:g})")
    return out


def _fmt(x, spec):
    return "nan" if x is None or not np.isfinite(x) else format(float(x), spec)


def boxes_of(m, fo: FrameObjects) -> tuple[list, dict]:
    """The :class:`~posebench.tools.show.draw.Box` es of one frame and its counts."""
    from posebench.tools.show.draw import FP_COLOUR, GT_COLOUR, MISSED_COLOUR, PRED_COLOUR, Box
    from posebench.tools.show.geometry import symmetric_equivalent

    lay = m.layout
    gt, pr = lay.gt, lay.pred
    boxes, counts = [], {"matched": 0, "missed": 0, "false_positive": 0}
    for g in fo.gt:
        cat = str(gt.category[g])
        p = int(m.gt_pred[g])
        if p < 0:
            counts["missed"] += 1
            boxes.append(Box(gt.R[g], gt.t[g], gt.size[g], MISSED_COLOUR, dashed=True,
                             label=[cat, "MISSED"]))
            continue
        counts["matched"] += 1
        sym = lay.gt_symmetry[g]
        label = [cat, f"{_fmt(m.deg[p], '.1f')} deg {_fmt(m.cm[p], '.1f')} cm "
                      f"IoU {_fmt(m.iou[p], '.2f')}"]
        if sym not in (None, "none"):
            label.append(f"symmetry {sym}")
        boxes.append(Box(gt.R[g], gt.t[g], gt.size[g], GT_COLOUR, label=label))
        R = symmetric_equivalent(pr.R[p], gt.R[g], sym)
        boxes.append(Box(R, pr.t[p], pr.size[p], PRED_COLOUR))
    for p in fo.pred:
        if m.pred_gt[p] >= 0:
            continue
        counts["false_positive"] += 1
        boxes.append(Box(pr.R[p], pr.t[p], pr.size[p], FP_COLOUR, dashed=True,
                         label=[str(pr.category[p]), f"FP score {float(pr.score[p]):.2f}"]))
    return boxes, counts


def render_frame(rgb, K, m, fo: FrameObjects, protocol_name: str, method: str = ""):
    """The Pillow image of one frame and its counts."""
    from posebench.tools.show.draw import draw_frame

    from posebench.tools.show.geometry import box_segments

    boxes, counts = boxes_of(m, fo)
    H, W = rgb.shape[:2]
    counts["outside"] = sum(1 for b in boxes if not box_segments(b.R, b.t, b.size, K, W, H))
    header = [fo.frame + (f"  ({method})" if method else ""),
              f"protocol {protocol_name}, matched at IoU {m.gate_iou:g}"]
    if not fo.gt:
        header.append("no GT in this frame")
    if fo.reason:
        header.append(fo.reason)
    header.append("GT cyan, prediction magenta, missed GT yellow, false positive red")
    return draw_frame(rgb, K, boxes, header), counts


def _png(img, level: int = 6) -> bytes:
    buf = io.BytesIO()
    img.save(buf, format="PNG", compress_level=level)
    return buf.getvalue()


def _resized(img, width: int):
    from PIL import Image

    if img.width <= width:
        return img
    h = max(1, round(img.height * width / img.width))
    return img.resize((width, h), Image.Resampling.LANCZOS)


def contact_sheet(images: list, titles: list, columns: int = 4, width: int = THUMB_WIDTH):
    """One image of thumbnails (``width`` wide each), ``columns`` per row, titled."""
    from PIL import Image, ImageDraw

    from posebench.tools.show.draw import font

    thumbs = [_resized(im, width) for im in images]
    th = max(t.height for t in thumbs)
    cols = max(1, min(columns, len(thumbs)))
    rows = (len(thumbs) + cols - 1) // cols
    pad = 18
    sheet = Image.new("RGB", (cols * width, rows * (th + pad)), (24, 24, 24))
    d = ImageDraw.Draw(sheet)
    f = font(11)
    for k, (t, title) in enumerate(zip(thumbs, titles)):
        x, y = (k % cols) * width, (k // cols) * (th + pad)
        sheet.paste(t, (x, y + pad))
        d.text((x + 3, y + 3), str(title)[:48], fill=(230, 230, 230), font=f)
    return sheet


def show(preds, dataset: str, data_root, out, *, protocol="exact", fmt: str = "auto",
         frames=None, video=None, sample=None, seed: int = 0, worst=None, by: str = "rotation",
         sheet: bool = False, force: bool = False, jobs: int = 1) -> ShowReport:
    """Score ``preds`` and draw the chosen frames into the folder ``out`` (module docstring of
    :mod:`posebench.tools.show`).

    Raises:
        PosebenchError: bad input (one line), a dataset or data root without RGB images.
    """
    from posebench.datasets import get_dataset
    from posebench.datasets.rgb import rgb_reader
    from posebench.fileio import staged_output
    from posebench.protocols import get_protocol
    from posebench.scorer import score_predictions
    from posebench.scoring.matched import matched_objects

    t0 = time.perf_counter()
    ds = get_dataset(dataset)
    proto = get_protocol(protocol) if isinstance(protocol, str) else protocol
    if data_root is None:
        raise PosebenchError(f"show needs --data-root: the {ds.name} frames' RGB images are "
                             "read from it")
    reader = rgb_reader(ds, data_root)
    if reader is None:
        raise PosebenchError(f"dataset {ds.name}: posebench reads no RGB images of it, nothing "
                             "to draw", field="dataset")
    scored = score_predictions(preds, ds.name, proto, data_root=data_root, fmt=fmt,
                               per_video=False, jobs=jobs)
    m = matched_objects(scored.evalset, proto)
    records = scored.report["records"]
    _check_records(records, m)
    chosen = select_frames(m, records, ds, frames=frames, video=video, sample=sample,
                           seed=seed, worst=worst, by=by)
    method = str((scored.report.get("meta") or {}).get("method", "") or "")
    rep = ShowReport(out=Path(out), counts={"matched": 0, "missed": 0, "false_positive": 0,
                                            "outside": 0})
    drawn = []   # (FrameObjects, image)
    numbered = worst is not None
    with staged_output(out, force=force) as stage:
        for k, fo in enumerate(chosen):
            try:
                rgb, K = reader(fo.frame)
            except PosebenchError as err:
                rep.missing_images.append((fo.frame, err.format()))
                continue
            img, counts = render_frame(rgb, K, m, fo, proto.name, method)
            for key, v in counts.items():
                rep.counts[key] += v
            name = (f"{k + 1:03d}_" if numbered else "") + safe_name(fo.frame) + ".png"
            (stage / name).write_bytes(_png(img))
            rep.pngs.append(name)
            rep.frames.append(fo.frame)
            drawn.append((fo, img))
        if not drawn:
            f, msg = rep.missing_images[0]
            raise PosebenchError(f"no RGB image for any of the {len(chosen)} chosen frame(s) "
                                 f"(first: {msg})")
        if sheet:
            lay = m.layout
            cats = list(lay.categories)
            for cat in cats:
                sel = [(fo, im) for fo, im in drawn
                       if any(str(lay.gt.category[g]) == cat for g in fo.gt)
                       or any(str(lay.pred.category[p]) == cat for p in fo.pred)]
                if not sel:
                    continue
                titles = [fo.reason or fo.frame for fo, _ in sel]
                name = f"sheet_{safe_name(cat)}.png"
                (stage / name).write_bytes(_png(contact_sheet([im for _, im in sel], titles)))
                rep.sheets.append(name)
        if video is not None:
            from PIL import Image

            gif = [_resized(im, GIF_WIDTH).convert("P", palette=Image.Palette.ADAPTIVE,
                                                   colors=256) for _, im in drawn]
            name = f"video_{safe_name(str(video).strip().strip('/'))}.gif"
            buf = io.BytesIO()
            gif[0].save(buf, format="GIF", save_all=True, append_images=gif[1:], duration=100,
                        loop=0)
            (stage / name).write_bytes(buf.getvalue())
            rep.gif = name
    rep.seconds = time.perf_counter() - t0
    return rep


def worst_thumbnails(preds, dataset: str, data_root, protocol="exact", *, per_category: int = 1,
                     width: int = THUMB_WIDTH, fmt: str = "auto", full: bool = False) -> list:
    """``[(caption, PNG bytes)]``: per category the frames of its ``per_category`` largest
    rotation errors among the matched pairs (then its missed GT, when it has no matched pair),
    drawn as :func:`show` draws them and shrunk to ``width`` pixels (for the site's method
    pages). Frames without a readable image are left out; no RGB reader: ``[]``. With ``full``:
    ``[(caption, PNG bytes, full-size JPEG bytes)]`` (:func:`worst_frame_pictures`)."""
    from posebench.datasets import get_dataset
    from posebench.datasets.rgb import rgb_reader
    from posebench.scorer import score_predictions

    ds = get_dataset(dataset)
    if rgb_reader(ds, data_root) is None:
        return []
    scored = score_predictions(preds, ds.name, protocol, data_root=data_root, fmt=fmt,
                               per_video=False)
    return worst_frame_pictures(scored.evalset, protocol, data_root, per_category=per_category,
                                width=width, full=full)


def worst_frame_pictures(evalset, protocol, data_root, *, per_category: int = 1,
                         width: int = THUMB_WIDTH, full: bool = False,
                         quality: int = FULL_JPEG_QUALITY) -> list:
    """What :func:`worst_thumbnails` returns, from an evaluation set already loaded (e.g. the
    one the caller scored; :func:`posebench.datasets.load_eval_set`): per category the frames of
    its ``per_category`` largest rotation errors of a matched pair (else of its missed GT),
    ``[(caption, thumbnail PNG)]``, or with ``full`` ``[(caption, thumbnail PNG, full-size
    JPEG)]`` (the whole frame as drawn, JPEG ``quality``: a tenth of the PNG's bytes and
    encoding time). Frames without a readable image are left out; no RGB reader: ``[]``."""
    from posebench.datasets import get_dataset
    from posebench.datasets.rgb import rgb_reader
    from posebench.protocols import get_protocol
    from posebench.scoring.matched import matched_objects

    if per_category < 1:
        raise PosebenchError(f"thumbnails per category must be a positive number, got "
                             f"{per_category}")
    ds = get_dataset(evalset.dataset)
    proto = get_protocol(protocol) if isinstance(protocol, str) else protocol
    reader = rgb_reader(ds, data_root)
    if reader is None:
        return []
    m = matched_objects(evalset, proto)
    lay = m.layout
    objs = frame_objects(m)
    out = []
    for c, cat in enumerate(lay.categories):
        hit = np.flatnonzero((m.pred_gt >= 0) & (lay.pred_cat == c) & ~np.isnan(m.deg))
        rows = [(int(lay.pred_frame[p]), f"{cat}: {float(m.deg[p]):.1f} deg, "
                 f"{float(m.cm[p]):.1f} cm") for p in hit[np.argsort(-m.deg[hit],
                                                                      kind="stable")]]
        if not rows:
            miss = np.flatnonzero((m.gt_pred < 0) & (lay.gt_cat == c))
            rows = [(int(lay.gt_frame[g]), f"{cat}: missed") for g in miss]
        seen, n_cat = set(), 0
        for fi, caption in rows:
            if fi in seen:
                continue
            seen.add(fi)
            fo = objs[lay.frames[fi]]
            try:
                rgb, K = reader(fo.frame)
            except PosebenchError:
                continue
            img, _ = render_frame(rgb, K, m, fo, proto.name)
            # zlib level 3: a third of level 6's time for 2-8 % more bytes on these frames
            pic = (f"{caption} ({fo.frame})", _png(_thumb(img, width), THUMB_PNG_LEVEL))
            out.append(pic + (_jpeg(img, quality),) if full else pic)
            n_cat += 1
            if n_cat == per_category:
                break
    return out


def _thumb(img, width: int):
    """``img`` shrunk to ``width``: by a box filter when the factor is a whole number (the
    demo's 480-pixel frames to 240: a tenth of the Lanczos filter's time, the same picture),
    else as :func:`_resized`."""
    if img.width > width and img.width % width == 0 and img.height % (img.width // width) == 0:
        return img.reduce(img.width // width)
    return _resized(img, width)


def _jpeg(img, quality: int) -> bytes:
    buf = io.BytesIO()
    img.convert("RGB").save(buf, format="JPEG", quality=int(quality))
    return buf.getvalue()
