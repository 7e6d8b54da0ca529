"""The failure breakdown on a method page: a score file's ``breakdown`` block
(``posebench score --breakdown``, :mod:`posebench.scoring.breakdown`) read into plain data
(:func:`read_breakdown`) and rendered as a per-category table of counts and stacked bars
against distance, in-plane rotation and visible fraction (inline SVG,
:func:`posebench.tools.site.svg.bars`).
"""
from __future__ import annotations

import html

#: The classes, in the order of :data:`posebench.scoring.breakdown.CLASSES`, with their column
#: headings, legend names and tooltips.
CLASS_TEXT: dict[str, tuple[str, str, str]] = {   # class -> (heading, legend, tooltip)
    "correct": ("OK", "OK", "matched: IoU >= 0.5, rotation <= 10 degrees, translation <= 5 cm"),
    "size": ("Size", "wrong size", "wrong size: pose within 10 degrees and 5 cm, IoU < 0.5"),
    "rotation": ("Rot.", "wrong rotation", "wrong rotation: error in (10, 150) degrees, "
                                           "translation <= 5 cm"),
    "flip": ("Flip", "flip (half-turn)", "a half-turn: rotation error >= 150 degrees, "
                                         "translation <= 5 cm"),
    "depth": ("Depth", "wrong depth", "wrong translation (> 5 cm), mostly along the viewing "
                                      "ray; rotation <= 10 degrees"),
    "image_plane": ("Plane", "wrong image-plane position", "wrong translation (> 5 cm), mostly "
                    "across the viewing ray; rotation <= 10 degrees"),
    "rotation_translation": ("Rot.+tr.", "rotation and translation",
                             "rotation > 10 degrees and translation > 5 cm"),
    "missed": ("Missed", "missed GT", "a GT no prediction was associated with"),
    "duplicate": ("Dup.", "duplicate", "a prediction whose near GT was taken by a better-ranked "
                                       "one"),
    "false_positive": ("FP", "false positive", "a prediction with no GT of its category near "
                                               "it"),
}
#: The figures: block key of ``by`` -> (title, x-axis label).
FIGURES: dict[str, tuple[str, str]] = {
    "distance": ("Against distance", "distance from the camera"),
    "in_plane": ("Against in-plane rotation", "|in-plane rotation|"),
    "visible_fraction": ("Against visible fraction", "visible fraction of the GT"),
}
#: The line of a page without a breakdown (``{why}``: why there is none).
HINT = ("No failure breakdown ({why}): score with `posebench score --breakdown` "
        "(docs/breakdown.md) to get one.")


def _count(v, where: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise ValueError(f"{where}: not a count ({v!r})")
    return v


def read_breakdown(raw: dict) -> tuple[dict, str]:
    """``(block, note)``: the parts of a score file's ``breakdown`` block a page shows
    (``{"protocol", "thresholds", "categories": {name: {class: n, "gt", "pred"}}, "by": {var:
    {"available": True, "bins", "counts", "unknown", "what"} or {"available": False,
    "reason"}}}``), ``({}, "")`` without a block, ``({}, note)`` for a block that does not read
    (the note names the field)."""
    from posebench.scoring.breakdown import CLASSES

    block = raw.get("breakdown") if isinstance(raw, dict) else None
    if block is None:
        return {}, ""
    try:
        if not isinstance(block, dict) or not isinstance(block.get("categories"), dict):
            raise ValueError("no categories")
        cats = {}
        for name, c in block["categories"].items():
            if not isinstance(c, dict):
                raise ValueError(f"categories.{name}: not an object")
            row = {k: _count(c.get(k, 0), f"categories.{name}.{k}") for k in CLASSES}
            for k in ("gt", "pred"):
                row[k] = _count(c[k], f"categories.{name}.{k}")
            cats[str(name)] = row
        by = {}
        for key, b in (block.get("by") or {}).items():
            if key not in FIGURES or not isinstance(b, dict):
                continue
            if not b.get("available"):
                by[key] = {"available": False, "reason": str(b.get("reason", ""))}
                continue
            bins = [str(x) for x in b["bins"]]
            counts = {}
            for k in CLASSES:
                vals = b["counts"].get(k, [0] * len(bins))
                if not isinstance(vals, list) or len(vals) != len(bins):
                    raise ValueError(f"by.{key}.counts.{k}: not {len(bins)} counts")
                counts[k] = [_count(v, f"by.{key}.counts.{k}") for v in vals]
            unknown = {k: _count((b.get("unknown") or {}).get(k, 0), f"by.{key}.unknown.{k}")
                       for k in CLASSES}
            by[key] = {"available": True, "bins": bins, "counts": counts, "unknown": unknown,
                       "what": str(b.get("what", ""))}
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        return {}, f"its breakdown block does not read ({exc}): not shown"
    th = block.get("thresholds") if isinstance(block.get("thresholds"), dict) else {}
    return {"protocol": str(block.get("protocol", "")), "categories": cats, "by": by,
            "thresholds": {k: v for k, v in th.items() if isinstance(v, (int, float))}}, ""


def n_figures(block: dict) -> int:
    """How many figures the page draws for ``block`` (one per available variable)."""
    return sum(1 for k in FIGURES if (block.get("by") or {}).get(k, {}).get("available"))


def _esc(s) -> str:
    return html.escape(str(s), quote=True)


def render(block: dict, why: str = "its score file has none") -> str:
    """The method page's "Failure breakdown" section; without a block, :data:`HINT` in one
    line saying ``why``."""
    from posebench.plots import BREAKDOWN_COLORS
    from posebench.scoring.breakdown import CLASSES
    from posebench.tools.site import svg

    if not block:
        return (f'<h2>Failure breakdown</h2>\n<p class="legend-text breakdown-hint">'
                f'{_esc(HINT.format(why=why))}</p>')
    cols = ["gt", "pred", *CLASSES]
    labels = {"gt": ("GT", "GT objects = OK + Size + Rot. + Flip + Depth + Plane + Rot.+tr. "
                           "+ Missed"),
              "pred": ("Pred.", "predictions = OK + Size + Rot. + Flip + Depth + Plane + "
                                "Rot.+tr. + Dup. + FP"),
              **{k: (v[0], v[2]) for k, v in CLASS_TEXT.items()}}
    head = ['<th scope="col" data-key="category" data-type="text" data-first="ascending" '
            'data-label="Category"><button type="button" title="sort by category">Category'
            '</button></th>']
    for k in cols:
        lab, tip = labels[k]
        head.append(f'<th scope="col" class="num" data-key="{k}" data-type="number" '
                    f'data-first="descending" data-label="{_esc(lab)}"><button type="button" '
                    f'title="{_esc(tip)}">{_esc(lab)}</button></th>')
    names = [c for c in block["categories"] if c != "total"]
    names += ["total"] if "total" in block["categories"] else []
    rows = []
    for i, name in enumerate(names):
        c = block["categories"][name]
        cells = "".join(f'<td class="num" data-sort="{c[k]}">{c[k]}</td>' for k in cols)
        rows.append(f'<tr data-index="{i}" data-category="{_esc(name)}"><th scope="row" '
                    f'data-sort="{_esc(name)}">{_esc(name)}</th>{cells}</tr>')
    t = block.get("thresholds", {})
    def g(key, default):
        return _esc(f"{t.get(key, default):g}")

    limits = (f"OK: IoU &ge; {g('iou', 0.5)}, rotation &le; {g('degree', 10)}&deg;, translation "
              f"&le; {g('cm', 5)} cm; flip: rotation &ge; {g('flip_degree', 150)}&deg;")
    figs, missing = [], []
    for i, (key, (title, xlabel)) in enumerate(FIGURES.items()):
        b = block["by"].get(key)
        if b is None:
            continue
        if not b["available"]:
            missing.append(f"{title}: not available ({b['reason']})")
            continue
        bins, counts = list(b["bins"]), {k: list(v) for k, v in b["counts"].items()}
        if any(b["unknown"].values()):
            bins.append("unknown")
            for k in CLASSES:
                counts[k].append(b["unknown"][k])
        figs.append(f'<figure class="breakdown-figure" data-variable="{_esc(key)}">'
                    f'<figcaption>{_esc(title)}</figcaption>'
                    f'{svg.bars(bins, counts, CLASSES, BREAKDOWN_COLORS, f"bd{i}", title, xlabel)}'
                    f'</figure>')
    legend = "".join(
        f'<li><svg viewBox="0 0 10 10" aria-hidden="true"><rect width="10" height="10" '
        f'fill="{BREAKDOWN_COLORS[k]}" stroke="currentColor" stroke-width="0.5"/></svg>'
        f'{_esc(CLASS_TEXT[k][1])}</li>' for k in CLASSES)
    figures = (f'<div class="charts breakdown-figures">{"".join(figs)}</div>'
               f'<ul class="legend">{legend}</ul>'
               if figs else "")
    notes = "".join(f'<p class="legend-text">{_esc(m)}</p>' for m in missing)
    return f"""<h2>Failure breakdown</h2>
<p class="legend-text">Why each GT was missed and each prediction failed
(<code>posebench score --breakdown</code>, protocol {_esc(block.get('protocol', ''))}'s pair
values, one association for all criteria: OK is not the headline TP count). {limits}. Each GT
and each prediction is in one class, so GT and Pred. are the sums of their classes (a
matched pair counts on both sides). Column headers: hover for the class's rule; click to
sort.</p>
<div class="table-wrap"><table class="sortable breakdown" id="breakdown">
<caption>Counts per category and in total, as the score file has them.</caption>
<thead><tr>{''.join(head)}</tr></thead>
<tbody>
{chr(10).join(rows)}
</tbody></table></div>
<p class="status" id="breakdown-status" role="status" aria-live="polite"></p>
{figures}{notes}"""
