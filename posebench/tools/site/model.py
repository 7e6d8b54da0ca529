"""What the site shows, as plain data: pages, columns, rows, values (no HTML here).

Built from boards (:func:`posebench.leaderboard.load_board`), score files
(:func:`posebench.tables.load_scores`) and published tables
(:func:`posebench.published.load_published`); rendered by :mod:`posebench.tools.site.render`.
"""
from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass, field

from posebench.errors import PosebenchError
from posebench.published import POSE_METRICS

#: Column headings of the known metric keys (others are shown as they are spelled).
METRIC_LABELS: dict[str, str] = {
    "iou25": "IoU25", "iou50": "IoU50", "iou75": "IoU75", "5deg2cm": "5°2cm", "5deg5cm": "5°5cm",
    "10deg2cm": "10°2cm", "10deg5cm": "10°5cm", "10deg10cm": "10°10cm",
}
#: Long descriptions of the headline metrics (column tooltips).
METRIC_HELP: dict[str, str] = {
    "iou25": "AP (%) at 3D IoU >= 0.25", "iou50": "AP (%) at 3D IoU >= 0.50",
    "iou75": "AP (%) at 3D IoU >= 0.75",
    "5deg2cm": "AP (%) with rotation error < 5 degrees and translation error < 2 cm",
    "5deg5cm": "AP (%) with rotation error < 5 degrees and translation error < 5 cm",
    "10deg2cm": "AP (%) with rotation error < 10 degrees and translation error < 2 cm",
    "10deg5cm": "AP (%) with rotation error < 10 degrees and translation error < 5 cm",
    "10deg10cm": "AP (%) with rotation error < 10 degrees and translation error < 10 cm",
}
#: Headings of the score files' per-category ``summaries`` (others shown as spelled).
SUMMARY_LABELS: dict[str, tuple[str, str]] = {
    "matched": ("Pairs", "pairs matched at the gate"),
    "mean_iou": ("Mean IoU (%)", "mean 3D IoU of the matched pairs"),
    "mean_deg": ("Mean rot. (°)", "mean rotation error of the matched pairs, degrees"),
    "median_deg": ("Median rot. (°)", "median rotation error of the matched pairs, degrees"),
    "mean_cm": ("Mean transl. (cm)", "mean translation error of the matched pairs, cm"),
    "median_cm": ("Median transl. (cm)", "median translation error of the matched pairs, cm"),
    "auc_iou": ("AUC IoU (%)", "area under the accuracy curve against the IoU threshold"),
    "auc_deg": ("AUC rot. (%)", "area under the accuracy curve against the rotation threshold"),
    "auc_cm": ("AUC transl. (%)", "area under the accuracy curve against the translation "
                                  "threshold"),
}
DATASET_LABELS: dict[str, str] = {"wild6d": "Wild6D", "real275": "REAL275",
                                  "camera25": "CAMERA25", "synth": "synth"}
#: The column a table is sorted by when it is first shown (first one present), descending.
DEFAULT_SORT: tuple[str, ...] = ("5deg5cm", "iou50", "10deg5cm") + POSE_METRICS
#: Published tables shown by ``--published`` without names: the method comparisons (the
#: ablation tables compare variants of one method and are not leaderboards).
DEFAULT_PUBLISHED: tuple[str, ...] = ("reponet-real275", "reponet-wild6d")
#: Where a score file or a board entry may carry confidence intervals (first match wins).
CI_KEYS: tuple[str, ...] = ("ci", "ci95", "metrics_ci", "metrics_ci95", "confidence_intervals",
                            "intervals")
#: Where a score file or a board entry may carry its time summary.
TIME_KEYS: tuple[str, ...] = ("time", "timing", "times")
#: Meta fields shown on a method page, in order: key -> label. ``code`` is a link.
META_FIELDS: tuple[tuple[str, str], ...] = (
    ("method", "Method"), ("venue", "Venue"), ("paper", "Paper"), ("code", "Code"),
    ("training_data", "Training data"), ("notes", "Notes"),
)
_CODE_KEYS = ("code", "code_url", "url", "repository", "repo")


def dataset_label(name: str) -> str:
    return DATASET_LABELS.get(name, name)


def metric_label(key: str) -> str:
    return METRIC_LABELS.get(key, key)


def slug(*parts: str) -> str:
    """A file-name-safe, unique, stable name for ``parts``: their lower-case letters and digits
    (at most 48 characters) and 8 hex digits of a hash of the exact strings (so that two names
    differing only in punctuation or case never share a file)."""
    text = "-".join(parts)
    base = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:48].strip("-") or "x"
    digest = hashlib.sha256(json.dumps(list(parts)).encode("utf-8")).hexdigest()[:8]
    return f"{base}-{digest}"


def page_name(dataset: str, protocol: str) -> str:
    """The file of a table page: ``<dataset>-<protocol>.html`` when both are plain lower-case
    names without dashes in the dataset (``wild6d-nocs-fixed.html``), else a :func:`slug`."""
    if re.fullmatch(r"[a-z0-9][a-z0-9_.]*", dataset) and \
            re.fullmatch(r"[a-z0-9][a-z0-9_.-]*", protocol):
        return f"{dataset}-{protocol}.html"
    return slug(dataset, protocol) + ".html"


# --------------------------------------------------------------------------------------------
# The model


@dataclass
class Value:
    """One shown number: ``value`` (float, ``None`` = missing), ``text`` as shown (without
    qualifier), ``qualifier`` (``"<="``... for a published bound), ``ci`` ``(lo, hi)`` or
    ``None``, ``best`` (best of its column)."""

    value: float | None
    text: str
    qualifier: str = ""
    ci: tuple | None = None
    best: bool = False


@dataclass(frozen=True)
class Column:
    """A table column: a metric key (``time`` for the time column), its heading, tooltip,
    unit and direction."""

    key: str
    label: str
    help: str
    unit: str = "%"
    higher_is_better: bool = True
    ranked: bool = True  # the best value is marked (headline AP metrics and time only)


@dataclass
class Entry:
    """A table row and its method page.

    ``source`` is ``"scored"`` (a board entry) or ``"paper"`` (a published row). ``scores`` is
    ``{category: {metric: percent}}`` (scored) or ``{}``; ``curves`` what
    :func:`posebench.plots.read_curves` returns for the matched score file (``{}`` without
    one); ``facts`` a list of ``(label, text)`` shown on the method page; ``href`` the method
    page relative to the site root.
    """

    method: str
    source: str
    source_text: str
    protocol: str
    protocol_version: str | None
    protocol_basis: str
    categories: tuple
    values: dict
    href: str
    meta: dict = field(default_factory=dict)
    scores: dict = field(default_factory=dict)
    ci: dict = field(default_factory=dict)      # {category: {metric: (lo, hi)}}
    ci_info: str = ""
    time: dict = field(default_factory=dict)    # {"median": s, "total": s, ...}
    curves: dict = field(default_factory=dict)
    facts: list = field(default_factory=list)
    notes: list = field(default_factory=list)   # short notes shown under the row's name
    messages: list = field(default_factory=list)  # build notes: printed, and on the method page
    score_file: str | None = None
    score_notes: list = field(default_factory=list)  # the score file's own notes
    summaries: dict = field(default_factory=dict)  # {category: {key: number}} of the score file
    index: int = 0
    #: [(thumbnail path from the site root, caption, full-size image path or "")]
    thumbnails: list = field(default_factory=list)
    #: the score file's failure breakdown (:func:`posebench.tools.site.failures.read_breakdown`)
    breakdown: dict = field(default_factory=dict)
    breakdown_note: str = ""   # why a score file's breakdown block is not shown


@dataclass
class Page:
    """One dataset and protocol: its table."""

    dataset: str
    protocol: str
    href: str
    columns: list
    entries: list
    versions: list            # protocol versions of the scored rows
    board: str | None         # the board file, or None for published numbers only
    sort_key: str
    description: str = ""
    notes: list = field(default_factory=list)
    published_sources: list = field(default_factory=list)

    @property
    def title(self) -> str:
        return f"{dataset_label(self.dataset)} · {self.protocol}"

    @property
    def protocol_text(self) -> str:
        """``exact v1`` (scored rows), or the name alone for published-only pages."""
        if not self.versions:
            return self.protocol + " (as published)"
        return self.protocol + " " + ", ".join(f"v{v}" for v in self.versions)

    @property
    def leader(self):
        """The first entry with a value in the sort column (rows are in that order)."""
        return next((e for e in self.entries if e.values.get(self.sort_key) is not None and
                     e.values[self.sort_key].value is not None), None)


@dataclass
class Site:
    pages: list
    counts: dict
    messages: list


# --------------------------------------------------------------------------------------------
# Reading extras from score files and board entries (tolerant of where they sit)


def _pair(v):
    """``(lo, hi)`` from ``[lo, hi]``, ``{"lo", "hi"}``/``{"low", "high"}``/``{"lower",
    "upper"}`` or ``{"ci95": [lo, hi]}``; else ``None``."""
    if isinstance(v, dict):
        for a, b in (("lo", "hi"), ("low", "high"), ("lower", "upper")):
            if a in v and b in v:
                v = [v[a], v[b]]
                break
        else:
            for k in ("ci95", "ci", "interval"):
                if k in v:
                    return _pair(v[k])
            return None
    if isinstance(v, (list, tuple)) and len(v) == 2 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
            for x in v):
        lo, hi = float(v[0]), float(v[1])
        return (lo, hi) if lo <= hi else None
    return None


def read_ci(obj: dict) -> tuple[dict, str]:
    """Confidence intervals carried by a score file or a board entry:
    ``({category: {metric: (lo, hi)}}, description)``; ``({}, "")`` when there are none.

    Looks for the first of :data:`CI_KEYS`, either ``{category: {metric: interval}}`` or
    ``{"metrics": {...}, "level": 0.95, "resamples": N, "unit": "video", "units": n,
    "stratified": bool, "seed": s}`` (what ``posebench score --ci`` writes); an interval is
    ``[lo, hi]`` or an object with ``lo``/``hi`` (see :func:`_pair`)."""
    if not isinstance(obj, dict):
        return {}, ""
    for key in CI_KEYS:
        block = obj.get(key)
        if isinstance(block, dict) and block:
            break
    else:
        return {}, ""
    info = block
    body = block.get("metrics", block) if isinstance(block.get("metrics"), dict) else block
    out = {}
    for cat, vals in body.items():
        if not isinstance(vals, dict):
            continue
        got = {m: p for m, p in ((m, _pair(v)) for m, v in vals.items()) if p is not None}
        if got:
            out[str(cat)] = got
    if not out:
        return {}, ""
    level = next((info[k] for k in ("level", "confidence")
                  if isinstance(info.get(k), (int, float))), 0.95)
    level = level * 100 if level <= 1 else level
    parts = [f"{level:g} % confidence intervals"]
    n = next((info[k] for k in ("resamples", "n_resamples", "bootstrap") if
              isinstance(info.get(k), int) and not isinstance(info.get(k), bool)), None)
    if n:
        parts.append(f"{n} bootstrap resamples")
    unit = next((info[k] for k in ("unit", "resample", "resampling", "over") if
                 isinstance(info.get(k), str)), None)
    units = info.get("units")
    if unit and isinstance(units, int) and not isinstance(units, bool):
        parts.append(f"resampling {units} {unit}{'' if units == 1 else 's'}" +
                     (" within each category" if info.get("stratified") is True else ""))
    elif unit:
        parts.append(f"resampling {unit}")
    if isinstance(info.get("seed"), int) and not isinstance(info.get("seed"), bool):
        parts.append(f"seed {info['seed']}")
    return out, ", ".join(parts)


def read_time(obj: dict) -> dict:
    """The time summary of a score file or board entry: ``{"median": s, "total": s, ...}``
    (seconds per image / in all), from the first of :data:`TIME_KEYS` that is an object with a
    median; ``{}`` when absent."""
    if not isinstance(obj, dict):
        return {}
    for key in TIME_KEYS:
        t = obj.get(key)
        if not isinstance(t, dict):
            continue
        out = {}
        for name, cands in (("median", ("median", "median_s", "median_seconds",
                                        "median_per_image", "median_per_frame")),
                            ("total", ("total", "total_s", "total_seconds")),
                            ("mean", ("mean", "mean_s", "mean_seconds")),
                            ("frames", ("frames", "images", "count", "n"))):
            v = next((t[c] for c in cands if isinstance(t.get(c), (int, float)) and
                      not isinstance(t.get(c), bool) and math.isfinite(t[c])), None)
            if v is not None:
                out[name] = float(v)
        if "median" in out:
            return out
    return {}


def read_meta(*objs) -> dict:
    """Meta fields (method, venue, paper, code, training data, notes) from the first object that
    has each; strings only (other JSON is shown as compact JSON text); ``code`` from any of
    ``code``, ``code_url``, ``url``, ``repository``."""
    out: dict = {}
    for obj in objs:
        if not isinstance(obj, dict):
            continue
        for key, _ in META_FIELDS:
            names = _CODE_KEYS if key == "code" else (key,)
            for n in names:
                v = obj.get(n)
                if key in out or v is None or v == "" or v == [] or v == {}:
                    continue
                out[key] = v if isinstance(v, str) else json.dumps(v, ensure_ascii=False)
    return out


def safe_url(url: str) -> str | None:
    """``url`` when it is an absolute ``http(s)`` URL without spaces or control characters,
    else ``None`` (a ``javascript:`` or ``data:`` link from a score file is never a link)."""
    if not isinstance(url, str):
        return None
    u = url.strip()
    if re.match(r"^https?://[^\s\x00-\x1f\x7f<>\"'`]+$", u, flags=re.IGNORECASE):
        return u
    return None


def format_number(v: float | None, decimals: int = 1) -> str:
    """``v`` with ``decimals`` decimals, never ``-0.0``; ``""`` for ``None``."""
    if v is None:
        return ""
    text = f"{v:.{decimals}f}"
    return text.lstrip("-") if float(text) == 0.0 else text


def format_seconds(s: float | None) -> str:
    """Seconds as shown in the time column: three significant digits (``0.0123``, ``1.23``,
    ``123``)."""
    if s is None:
        return ""
    if s == 0:
        return "0"
    digits = max(0, 2 - int(math.floor(math.log10(abs(s)))))
    return f"{s:.{digits}f}"


def check_page_key(dataset: str, protocol: str, seen: dict, where: str) -> None:
    key = (dataset, protocol)
    if key in seen:
        raise PosebenchError(f"two boards for dataset {dataset!r} and protocol {protocol!r} "
                             f"({seen[key]} and {where}); keep one", file=where)
    seen[key] = where
