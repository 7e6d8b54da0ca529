"""Charts as inline SVG (no matplotlib): the curves (one chart per curve family, a line per
category and a thicker one for the mean, AP (%) against the threshold) and stacked bars (the
failure breakdown). Text is XML-escaped."""
from __future__ import annotations

import math
from html import escape

#: Okabe-Ito colours (colour-blind safe); the mean is drawn in the text colour.
COLORS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442",
          "#882255")
#: (x-axis label, title) per family.
FAMILY_TEXT = {
    "iou": ("3D IoU threshold", "AP against 3D IoU"),
    "degree": ("rotation error threshold (°)", "AP against rotation error"),
    "cm": ("translation error threshold (cm)", "AP against translation error"),
}

W, H = 360, 240
L, R, T, B = 44, 12, 12, 40  # margins


def _nice_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    if hi <= lo:
        return [lo]
    raw = (hi - lo) / n
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    first = math.ceil(lo / step - 1e-9) * step
    out, x = [], first
    while x <= hi + 1e-9 * step:
        out.append(round(x, 10))
        x += step
    return out


def _fmt(x: float) -> str:
    return f"{x:.2f}".rstrip("0").rstrip(".") if x != int(x) else str(int(x))


def series_colors(names) -> dict:
    """``{name: colour}``: the mean in ``currentColor``, categories in :data:`COLORS` order."""
    out, i = {}, 0
    for n in names:
        if n == "mean":
            out[n] = "currentColor"
        else:
            out[n] = COLORS[i % len(COLORS)]
            i += 1
    return out


def chart(family: str, curves: dict, chart_id: str) -> str:
    """One ``<svg>`` for ``curves`` = ``{"thresholds": [...], <series>: [...]}`` (percent,
    ``nan`` = gap). ``chart_id`` makes the ids of the title unique in the page."""
    xs = curves["thresholds"]
    names = [k for k in curves if k != "thresholds"]
    names = (["mean"] if "mean" in names else []) + [n for n in names if n != "mean"]
    colors = series_colors(names)
    x0, x1 = min(xs), max(xs)
    if x1 == x0:
        x1 = x0 + 1
    pw, ph = W - L - R, H - T - B

    def px(x):
        return L + (x - x0) / (x1 - x0) * pw

    def py(y):
        return T + (1 - y / 100.0) * ph

    xlabel, title = FAMILY_TEXT.get(family, (family, family))
    parts = [f'<svg class="chart" viewBox="0 0 {W} {H}" role="img" '
             f'aria-labelledby="{chart_id}-t" data-family="{escape(family)}">',
             f'<title id="{chart_id}-t">{escape(title)}</title>']
    # grid and axes
    for y in (0, 25, 50, 75, 100):
        parts.append(f'<line class="grid" x1="{L}" x2="{L + pw}" y1="{py(y):.1f}" '
                     f'y2="{py(y):.1f}"/>')
        parts.append(f'<text class="tick" x="{L - 6}" y="{py(y) + 4:.1f}" '
                     f'text-anchor="end">{y}</text>')
    for x in _nice_ticks(x0, x1):
        parts.append(f'<line class="axis" x1="{px(x):.1f}" x2="{px(x):.1f}" y1="{T + ph}" '
                     f'y2="{T + ph + 4}"/>')
        parts.append(f'<text class="tick" x="{px(x):.1f}" y="{T + ph + 16}" '
                     f'text-anchor="middle">{escape(_fmt(x))}</text>')
    parts.append(f'<line class="axis" x1="{L}" x2="{L + pw}" y1="{T + ph}" y2="{T + ph}"/>')
    parts.append(f'<line class="axis" x1="{L}" x2="{L}" y1="{T}" y2="{T + ph}"/>')
    parts.append(f'<text class="label" x="{L + pw / 2:.1f}" y="{H - 6}" '
                 f'text-anchor="middle">{escape(xlabel)}</text>')
    parts.append(f'<text class="label" transform="translate(12 {T + ph / 2:.1f}) rotate(-90)" '
                 f'text-anchor="middle">AP (%)</text>')
    # lines: the mean last so it is on top
    for n in [n for n in names if n != "mean"] + [n for n in names if n == "mean"]:
        ys = curves[n]
        runs, cur = [], []
        for x, y in zip(xs, ys):
            if y is None or (isinstance(y, float) and math.isnan(y)):
                if cur:
                    runs.append(cur)
                cur = []
            else:
                cur.append(f"{px(x):.1f},{py(max(0.0, min(100.0, y))):.1f}")
        if cur:
            runs.append(cur)
        cls = "series mean" if n == "mean" else "series"
        for run in runs:
            if len(run) == 1:
                cx, cy = run[0].split(",")
                parts.append(f'<circle class="{cls}" cx="{cx}" cy="{cy}" r="2" '
                             f'fill="{colors[n]}" data-series="{escape(n)}"/>')
            else:
                parts.append(f'<polyline class="{cls}" fill="none" stroke="{colors[n]}" '
                             f'points="{" ".join(run)}" data-series="{escape(n)}"/>')
    parts.append("</svg>")
    return "".join(parts)


BW, BH = 360, 250
BL, BR, BT, BB = 44, 10, 12, 62  # margins of the bar charts (room for slanted bin labels)


def bars(labels, counts: dict, order, colors: dict, chart_id: str, title: str,
         xlabel: str) -> str:
    """One ``<svg>`` of stacked bars: a bar per label, its segments ``counts[name][i]`` in
    ``order`` coloured by ``colors``; each segment's ``<title>`` gives its name and count."""
    n = len(labels)
    totals = [sum(counts[k][i] for k in order) for i in range(n)]
    top = max(totals + [1])
    ticks = [t for t in _nice_ticks(0, top, 4) if t == int(t)] or [0]
    ymax = max(top, ticks[-1])
    pw, ph = BW - BL - BR, BH - BT - BB
    step = pw / max(n, 1)
    bw = step * 0.7

    def py(y):
        return BT + (1 - y / ymax) * ph

    parts = [f'<svg class="chart bars" viewBox="0 0 {BW} {BH}" role="img" '
             f'aria-labelledby="{chart_id}-t" data-bars="{n}">',
             f'<title id="{chart_id}-t">{escape(title)}: GTs and predictions by class</title>']
    for y in ticks:
        parts.append(f'<line class="grid" x1="{BL}" x2="{BL + pw}" y1="{py(y):.1f}" '
                     f'y2="{py(y):.1f}"/>')
        parts.append(f'<text class="tick" x="{BL - 6}" y="{py(y) + 4:.1f}" '
                     f'text-anchor="end">{int(y)}</text>')
    for i, lab in enumerate(labels):
        x = BL + i * step + (step - bw) / 2
        y0 = 0
        parts.append(f'<g class="bar" data-label="{escape(str(lab))}" data-total="{totals[i]}">')
        for k in order:
            v = counts[k][i]
            if v <= 0:
                continue
            parts.append(f'<rect x="{x:.1f}" y="{py(y0 + v):.1f}" width="{bw:.1f}" '
                         f'height="{py(y0) - py(y0 + v):.1f}" fill="{colors[k]}" '
                         f'data-class="{escape(k)}" data-n="{v}"><title>{escape(str(lab))}: '
                         f'{escape(k.replace("_", " "))} {v}</title></rect>')
            y0 += v
        parts.append("</g>")
        cx = BL + (i + 0.5) * step
        parts.append(f'<text class="tick" x="{cx:.1f}" y="{BT + ph + 12}" text-anchor="end" '
                     f'transform="rotate(-35 {cx:.1f} {BT + ph + 12})">{escape(str(lab))}</text>')
    parts.append(f'<line class="axis" x1="{BL}" x2="{BL + pw}" y1="{BT + ph}" y2="{BT + ph}"/>')
    parts.append(f'<line class="axis" x1="{BL}" x2="{BL}" y1="{BT}" y2="{BT + ph}"/>')
    parts.append(f'<text class="label" x="{BL + pw / 2:.1f}" y="{BH - 4}" '
                 f'text-anchor="middle">{escape(xlabel)}</text>')
    parts.append(f'<text class="label" transform="translate(12 {BT + ph / 2:.1f}) rotate(-90)" '
                 f'text-anchor="middle">GTs and predictions</text>')
    parts.append("</svg>")
    return "".join(parts)
