"""Curves of score files as figures (``posebench plot``), the NOCS paper's figure style.

For each curve family (AP against the 3D IoU threshold, the rotation-error threshold and the
translation-error threshold) one figure with a panel per category and one for the mean, several
methods overlaid in the same colour across panels; plus ``overview``: the three mean curves side by
side. Every figure is written as PNG and PDF, drawn with matplotlib's Agg canvas (no pyplot, no
global backend switch, no display).

Curves are read from the score file's ``curves`` object (values in percent)::

    "curves": {
      "iou":            {"thresholds": [0, 1, ..., 100], "<category>": [...], ..., "mean": [...]},
      "rotation_deg":   {"thresholds": [0, 1, ..., 60],  ...},
      "translation_cm": {"thresholds": [0, 0.5, ..., 10], ...}
    }

``thresholds`` is the x axis; every other key is a category (or ``mean``) holding one value per
threshold (``null`` leaves a gap). Families with other names are plotted too, with their key as
the axis label. Confidence intervals: see :data:`CI_NOTE`.
"""
from __future__ import annotations

import math
from pathlib import Path

from posebench.errors import PosebenchError
from posebench.tables import Scores

#: Known families: key -> (x-axis label, title).
FAMILIES: dict[str, tuple[str, str]] = {
    "iou": ("3D IoU threshold", "AP vs 3D IoU"),
    "rotation_deg": ("rotation error threshold (degrees)", "AP vs rotation error"),
    "translation_cm": ("translation error threshold (cm)", "AP vs translation error"),
}

CI_NOTE = ("no confidence intervals: bootstrapping over images or videos needs the per-image "
           "matching records (scores and true-positive flags per prediction, GT counts per "
           "image), which score files do not carry")

# Colour-blind-safe cycle (Okabe-Ito), fixed so that a method keeps its colour in every panel.
COLORS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000",
          "#F0E442")
LINESTYLES = ("-", "--", "-.", ":")


def read_curves(scores: Scores) -> dict:
    """The validated ``curves`` of a score file: ``{family: {"thresholds": [...],
    <category>: [...]}}`` with floats (``nan`` for ``null``). ``{}`` when it has none.

    Raises :class:`PosebenchError` naming the field for a malformed curve.
    """
    raw = scores.raw.get("curves")
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise PosebenchError("expected an object of curve families", file=scores.path,
                             field="curves")
    out = {}
    for fam, body in raw.items():
        where = f"curves.{fam}"
        if not isinstance(body, dict) or "thresholds" not in body:
            raise PosebenchError("expected {'thresholds': [...], <category>: [...]}",
                                 file=scores.path, field=where)
        xs = _numbers(body["thresholds"], scores.path, f"{where}.thresholds", allow_null=False)
        if not xs:
            raise PosebenchError("no thresholds", file=scores.path, field=f"{where}.thresholds")
        if any(b < a for a, b in zip(xs, xs[1:])):
            raise PosebenchError("thresholds must be in increasing order", file=scores.path,
                                 field=f"{where}.thresholds")
        fam_out = {"thresholds": xs}
        for cat, ys in body.items():
            if cat == "thresholds":
                continue
            vals = _numbers(ys, scores.path, f"{where}.{cat}", allow_null=True)
            if len(vals) != len(xs):
                raise PosebenchError(f"{len(vals)} values for {len(xs)} thresholds",
                                     file=scores.path, field=f"{where}.{cat}")
            fam_out[str(cat)] = vals
        out[str(fam)] = fam_out
    return out


def _numbers(seq, path, field, allow_null):
    if not isinstance(seq, list):
        raise PosebenchError("expected a list of numbers", file=path, field=field)
    out = []
    for v in seq:
        if v is None and allow_null:
            out.append(math.nan)
        elif isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise PosebenchError(f"{v!r} is not a finite number", file=path, field=field)
        else:
            out.append(float(v))
    return out


def _panels(curves_by_method: list[dict], family: str) -> list[str]:
    """Panel order for a family: mean first, then categories in first-seen order."""
    cats = []
    for c in curves_by_method:
        for k in c.get(family, {}):
            if k not in ("thresholds", "mean") and k not in cats:
                cats.append(k)
    has_mean = any("mean" in c.get(family, {}) for c in curves_by_method)
    return (["mean"] if has_mean else []) + cats


def plot_scores(scores: list[Scores], out_dir: str | Path, *, formats=("png", "pdf"),
                allow_mixed_protocols: bool = False, dpi: int = 120) -> list[Path]:
    """Write the figures for ``scores`` into ``out_dir``; returns the files written.

    Files: ``<family>.<fmt>`` for every curve family present (panels: mean, then each
    category) and ``overview.<fmt>`` (the mean of each family side by side).

    Raises :class:`PosebenchError` when no score file has curves, for different datasets, for
    different protocols unless ``allow_mixed_protocols`` (the legend then names each method's
    protocol), or for duplicate method names.
    """
    if not scores:
        raise PosebenchError("no score files")
    for f in formats:
        if f not in ("png", "pdf", "svg"):
            raise PosebenchError(f"unknown image format {f!r}; use png, pdf or svg")
    datasets = {s.dataset for s in scores}
    if len(datasets) > 1:
        raise PosebenchError("cannot plot numbers of different datasets together: " +
                             ", ".join(f"{s.method}: {s.dataset}" for s in scores))
    protos = {(s.protocol, s.protocol_version) for s in scores}
    mixed = len(protos) > 1
    if mixed and not allow_mixed_protocols:
        raise PosebenchError("refusing to overlay curves of different protocols (" +
                             "; ".join(f"{s.method}: {s.protocol_id}" for s in scores) +
                             "); pass --allow-mixed-protocols")
    names = [s.method for s in scores]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise PosebenchError(f"method {sorted(dup)[0]!r} appears twice; name the files with "
                             "--name")
    curves = [read_curves(s) for s in scores]
    families = []
    for c in curves:
        families += [f for f in c if f not in families]
    families.sort(key=lambda f: (list(FAMILIES).index(f) if f in FAMILIES else len(FAMILIES), f))
    if not families:
        raise PosebenchError("no curves in any score file ('curves' is missing or empty); "
                             "posebench score writes them", file=scores[0].path, field="curves")

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise PosebenchError(f"cannot create folder: {err.strerror or err}", file=out_dir) \
            from None
    labels = [f"{s.method} [{s.protocol_id}]" if mixed else s.method for s in scores]
    s0 = scores[0]
    subtitle = f"{s0.dataset}, protocol {s0.protocol_id}" if not mixed else \
        f"{s0.dataset}, mixed protocols"
    written: list[Path] = []

    def style(i):
        return dict(color=COLORS[i % len(COLORS)], linestyle=LINESTYLES[(i // len(COLORS)) %
                                                                        len(LINESTYLES)],
                    linewidth=1.6)

    def draw(ax, family, panel):
        drawn = False
        for i, c in enumerate(curves):
            body = c.get(family)
            if body is None or panel not in body:
                continue
            ax.plot(body["thresholds"], body[panel], label=labels[i], **style(i))
            drawn = True
        xlabel = FAMILIES.get(family, (family, family))[0]
        ax.set_xlabel(xlabel, fontsize=8)
        ax.set_ylabel("AP (%)", fontsize=8)
        ax.set_ylim(-2, 102)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=7)
        ax.set_title(panel, fontsize=9)
        if not drawn:
            ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes,
                    color="0.5")

    def save(fig, stem):
        FigureCanvasAgg(fig)
        handles, labs = [], []
        for ax in fig.axes:
            for h, lab in zip(*ax.get_legend_handles_labels()):
                if lab not in labs:
                    handles.append(h)
                    labs.append(lab)
        if handles:
            fig.legend(handles, labs, loc="lower center", ncol=min(4, len(handles)),
                       fontsize=8, frameon=False)
        for fmt in formats:
            path = out_dir / f"{stem}.{fmt}"
            meta = {"pdf": {"CreationDate": None}, "svg": {"Date": None}}.get(fmt, {})
            try:
                fig.savefig(path, format=fmt, dpi=dpi, metadata=meta)
            except OSError as err:
                raise PosebenchError(f"cannot write: {err.strerror or err}", file=path) \
                    from None
            written.append(path)

    legend_h = 0.5 + 0.22 * math.ceil(len(scores) / 4)
    for family in families:
        panels = _panels(curves, family)
        ncols = min(4, len(panels))
        nrows = math.ceil(len(panels) / ncols)
        fig = Figure(figsize=(3.0 * ncols, 2.6 * nrows + legend_h))
        title = FAMILIES.get(family, (family, family))[1]
        fig.suptitle(f"{title} ({subtitle})", fontsize=10)
        for k, panel in enumerate(panels):
            draw(fig.add_subplot(nrows, ncols, k + 1), family, panel)
        fig.tight_layout(rect=(0, legend_h / (2.6 * nrows + legend_h), 1, 0.95))
        save(fig, family)

    mean_fams = [f for f in families if "mean" in _panels(curves, f)]
    if mean_fams:
        fig = Figure(figsize=(3.4 * len(mean_fams), 3.0 + legend_h))
        fig.suptitle(f"mean AP ({subtitle})", fontsize=10)
        for k, family in enumerate(mean_fams):
            ax = fig.add_subplot(1, len(mean_fams), k + 1)
            draw(ax, family, "mean")
            ax.set_title(FAMILIES.get(family, (family, family))[1], fontsize=9)
        fig.tight_layout(rect=(0, legend_h / (3.0 + legend_h), 1, 0.93))
        save(fig, "overview")
    return written
