"""The score report: JSON-ready dict and the printed table (no computation beyond formatting).

Values are percent, unrounded; undefined values (NaN) become ``null``. Keys are documented in
``docs/protocols.md`` ("Output").
"""
from __future__ import annotations

import json
import math

import numpy as np

from posebench.protocols.headline import HEADLINE_KEYS, POSE_KEYS
from posebench.scoring.aggregate import mean_over_categories
from posebench.scoring.thresholds import headline_indices

__all__ = ["to_json", "dumps", "format_table", "HEADLINE_KEYS", "POSE_KEYS", "TABLE_TITLES"]
#: The printed table's column titles, one per headline key (``iou25`` -> ``IoU25``).
TABLE_TITLES = tuple(key.replace("iou", "IoU") for key in HEADLINE_KEYS)


def _pct(x) -> float | None:
    x = float(x)
    return None if math.isnan(x) else 100.0 * x


def _pct_list(a) -> list:
    """Nested lists of :func:`_pct` (``100.0 * x``, ``None`` for NaN) of the array ``a``."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 0:
        return _pct(a)
    out = a * 100.0                                 # the same product as _pct's, elementwise
    nan = np.isnan(a)
    if nan.any():
        out = out.astype(object)
        out[nan] = None
    return out.tolist()


def _headline(heads: dict, iou_row, pose_mat, keys=HEADLINE_KEYS) -> dict:
    """The headline values (percent) of one row: ``iou_row (Ti,)``, ``pose_mat (D, Cm)``, at
    the positions ``heads`` (:func:`~posebench.scoring.thresholds.headline_indices`)."""
    pose_flat = np.asarray(pose_mat).reshape(-1)        # (D * Cm,), the indices' row-major order
    out = {}
    for key in keys:
        kind, i = heads[key]
        out[key] = _pct(iou_row[i] if kind == "iou" else pose_flat[i])
    return out


def _table(scores, kind: str, pose: dict, keys=HEADLINE_KEYS) -> dict:
    heads = headline_indices(scores.protocol)
    iou = scores.iou[kind]
    out = {}
    for c, cat in enumerate(scores.categories):
        out[cat] = _headline(heads, iou[c], pose[kind][c], keys)
    mi, mp = mean_over_categories(iou), mean_over_categories(pose[kind])
    out["mean"] = _headline(heads, mi, mp, keys)
    return out


def _curves(scores, pose: dict, with_iou: bool = True) -> dict:
    out = {}
    cats = list(scores.categories)
    for kind in ("ap", "acc"):
        block = {}
        p = pose[kind]
        pm = mean_over_categories(p)
        if with_iou:
            i = scores.iou[kind]
            im = mean_over_categories(i)
            block["iou"] = {
                **{c: _pct_list(i[k]) for k, c in enumerate(cats)},
                "mean": _pct_list(im),
            }
        block["degree"] = {**{c: _pct_list(p[k][:, -1]) for k, c in enumerate(cats)},
                           "mean": _pct_list(pm[:, -1])}
        block["cm"] = {**{c: _pct_list(p[k][-1, :]) for k, c in enumerate(cats)},
                       "mean": _pct_list(pm[-1, :])}
        block["pose"] = {**{c: _pct_list(p[k]) for k, c in enumerate(cats)}, "mean": _pct_list(pm)}
        out[kind] = block
    return out


def _data(scores) -> dict:
    """The ``data`` block (:mod:`posebench.provenance`), with the GT fingerprints of the
    records when there are records."""
    data = dict(getattr(scores, "data", None) or {})
    if not data:
        from posebench.provenance import data_provenance

        data = data_provenance(scores.dataset, None)
    rec = getattr(scores, "records", None)
    if isinstance(rec, dict) and "gt_sha256" in rec:
        data.update({k: rec[k] for k in ("fingerprint_version", "gt_sha256", "frames_sha256")})
    return data


def to_json(scores, *, meta: dict | None = None) -> dict:
    """The report of :class:`~posebench.scoring.engine.Evaluation` as a JSON-ready dict."""
    from posebench import __version__

    proto = scores.protocol
    meta = dict(meta or {})
    rep = {
        "posebench_version": __version__,
        "protocol": proto.name,
        "protocol_version": proto.version,
        "dataset": scores.dataset,
        "data": _data(scores),
        "method": meta.get("method"),
        "predictions_sha256": scores.predictions_sha256,
        "metrics": _table(scores, "ap", scores.pose),
        "accuracy": _table(scores, "acc", scores.pose),
        "recall": _table(scores, "recall", scores.pose),
        "counts": scores.counts,
        "notes": list(scores.notes),
        "categories": list(scores.categories),
        "protocol_info": proto.info(),
        "meta": meta,
    }
    if scores.pose_gated is not None:
        rep["metrics_gated"] = _table(scores, "ap", scores.pose_gated, POSE_KEYS)
        rep["accuracy_gated"] = _table(scores, "acc", scores.pose_gated, POSE_KEYS)
    rep["curves"] = {
        "thresholds": {
            "iou": [float(x) for x in proto.iou_thresholds],
            "degree": [float(x) for x in proto.degree_thresholds],
            "cm": [float(x) for x in proto.cm_thresholds],
        },
        **_curves(scores, scores.pose),
    }
    if scores.pose_gated is not None:
        g = _curves(scores, scores.pose_gated, with_iou=False)
        rep["curves"]["ap_gated"] = g["ap"]
        rep["curves"]["acc_gated"] = g["acc"]
    if getattr(scores, "summaries", None) is not None:
        rep["summaries"] = scores.summaries
    if getattr(scores, "records", None) is not None:
        rep["records"] = scores.records
    if scores.per_video is not None:
        rep["per_video"] = {
            v: {**{k: e[k] for k in ("category", "frames", "gt", "pred")},
                "metrics": {k: _pct(x) for k, x in e["ap"].items()},
                "accuracy": {k: _pct(x) for k, x in e["acc"].items()}}
            for v, e in scores.per_video.items()
        }
    return rep


def dumps(report: dict) -> str:
    """Serialise a report (strict JSON: no NaN): ``json.dumps(report, indent=1,
    allow_nan=False)``, the same text, written by :func:`_encode` (the standard encoder takes a
    pure-Python path with ``indent``; a report is ~1 MB of it). Anything :func:`_encode` does not
    write itself (a non-string key, a NaN, a type other than the JSON ones) goes to
    ``json.dumps``, which words the error or writes it."""
    out: list = []
    try:
        _encode(report, "", out)
    except _Other:
        return json.dumps(report, indent=1, allow_nan=False)
    return "".join(out)


class _Other(Exception):
    """A value :func:`_encode` leaves to ``json.dumps``."""


_STR = json.encoder.encode_basestring_ascii


def _encode(o, ind: str, out: list) -> None:
    """Append the ``json.dumps(o, indent=1)`` text of ``o`` at indentation ``ind`` to ``out``."""
    t = type(o)
    if t is str:
        out.append(_STR(o))
    elif o is None:
        out.append("null")
    elif o is True:
        out.append("true")
    elif o is False:
        out.append("false")
    elif t is int:
        out.append(int.__repr__(o))
    elif t is float:
        if not math.isfinite(o):
            raise _Other
        out.append(float.__repr__(o))
    elif t is dict:
        if not o:
            out.append("{}")
            return
        inner = ind + " "
        sep = ",\n" + inner
        out.append("{\n" + inner)
        first = True
        for k, v in o.items():
            if type(k) is not str:
                raise _Other
            if not first:
                out.append(sep)
            first = False
            out.append(_STR(k))
            out.append(": ")
            _encode(v, inner, out)
        out.append("\n" + ind + "}")
    elif t is list or t is tuple:
        if not o:
            out.append("[]")
            return
        inner = ind + " "
        sep = ",\n" + inner
        if set(map(type, o)) == {float}:             # a row of numbers: one join
            text = sep.join(map(float.__repr__, o))
            if "n" in text:                          # nan or inf
                raise _Other
            out.append("[\n" + inner + text + "\n" + ind + "]")
            return
        out.append("[\n" + inner)
        for i, v in enumerate(o):
            if i:
                out.append(sep)
            _encode(v, inner, out)
        out.append("\n" + ind + "]")
    else:
        raise _Other


def format_table(report: dict) -> str:
    """The printed table: one row per category plus the mean, the eight headline columns,
    the protocol named in the title."""
    title = (f"posebench {report['posebench_version']} | protocol {report['protocol']} "
             f"v{report['protocol_version']} | dataset {report['dataset']}")
    if report.get("method"):
        title += f" | method {report['method']}"
    rows = [k for k in report["metrics"] if k != "mean"] + ["mean"]
    w0 = max([8] + [len(r) for r in rows])
    head = f"{'category':<{w0}} " + " ".join(f"{t:>9}" for t in TABLE_TITLES)
    lines = [title, f"AP (%) under protocol '{report['protocol']}'", head, "-" * len(head)]
    for r in rows:
        vals = report["metrics"][r]
        cells = " ".join(f"{'-' if vals[k] is None else format(vals[k], '.1f'):>9}"
                         for k in HEADLINE_KEYS)
        if r == "mean":
            lines.append("-" * len(head))
        lines.append(f"{r:<{w0}} {cells}")
    c = report["counts"]
    from posebench.text import plural

    lines.append(f"{plural(c['frames'], 'frame')} ({c['frames_without_gt']} without GT), "
                 f"{plural(c['gt']['total'], 'GT object')}, "
                 f"{plural(c['pred']['total'], 'prediction')}")
    if isinstance(report.get("ci"), dict):
        lines += _ci_lines(report["ci"], rows, w0, len(head))
    return "\n".join(lines)


def _ci_lines(ci: dict, rows: list, w0: int, width: int) -> list:
    """The table of the ``ci`` block (``posebench score --ci``): ``lo-hi`` per cell."""
    strat = ", stratified by category" if ci.get("stratified") else ""
    out = [f"{100 * ci['level']:g}% bootstrap intervals of the AP ({ci['resamples']} resamples "
           f"of {ci['units']} {ci['unit']}s{strat}, seed {ci['seed']})", "-" * width]
    for r in rows:
        vals = ci["metrics"].get(r, {})
        cells = []
        for k in HEADLINE_KEYS:
            v = vals.get(k)
            cells.append(f"{'-' if v is None else f'{v[0]:.1f}-{v[1]:.1f}':>9}")
        out.append(f"{r:<{w0}} " + " ".join(cells))
    return out
