"""The standard CSV prediction format: reading and writing (``docs/format.md``).

A predictions folder holds one or more ``*.csv`` files and an optional ``meta.json``. Each CSV has
a header and the columns (names case-insensitive, order free, other columns ignored):

========== =====================================================================================
image_id   the dataset's frame id (``posebench.datasets.ids``), e.g. ``bottle/0001/1/12``
category   a category name of the dataset, e.g. ``mug``
score      confidence, a finite float (higher is more confident)
R          9 floats separated by spaces, row-major, object-to-camera rotation
t          3 floats separated by spaces, metres, camera frame (the box centre)
size       3 floats separated by spaces, metres, full box extents along the object axes
time       optional: seconds spent on the image (empty cell = not given)
shape      optional: the predicted shape's file, relative to the CSV's folder (empty = none;
           ``posebench.shapes``)
instance_id optional: the GT object (instance / mask id in its frame) the row estimates, an
           integer >= 0 (empty = not given); read by per-GT-object protocols
           (``omni6dpose-official``), ignored by the others
========== =====================================================================================

Reading parses whole columns with numpy and falls back to a per-row pass only to locate the exact
offending row when a vectorised parse fails, so 10,000 rows take a few tens of milliseconds.

Errors are :class:`posebench.errors.PosebenchError` naming the file, the 1-based data row (the
header is not counted; blank lines are skipped and not counted; the physical line is given in the
message) and the column. With ``problems=[]`` the readers collect every problem instead of raising
the first one and drop the offending rows.

Convention: ``docs/conventions.md`` (``x_cam = R @ x_obj + t``, metres, full extents).
"""
from __future__ import annotations

import csv
import io
import itertools
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from functools import partial
from typing import Callable, Iterable, Mapping

import numpy as np

from posebench.errors import Collector, PosebenchError, excerpt, list_folder
from posebench.fileio import write_file
from posebench.formats.checks import box_problems
from posebench.records import NOCS_CATEGORIES, BoxTable

#: Required columns, in the order the writer emits them.
REQUIRED_COLUMNS: tuple[str, ...] = ("image_id", "category", "score", "R", "t", "size")
#: Optional columns understood by the reader.
OPTIONAL_COLUMNS: tuple[str, ...] = ("time", "shape", "instance_id")
#: Keys of ``meta.json`` that posebench interprets (others are kept as they are).
META_KEYS: tuple[str, ...] = ("method", "dataset", "split", "notes")

_VECTOR_LEN = {"R": 9, "t": 3, "size": 3}
_FIELD_ORDER = {c: i for i, c in enumerate(REQUIRED_COLUMNS + OPTIONAL_COLUMNS)}


@dataclass
class PredictionFiles:
    """What :func:`read_predictions` found.

    Attributes:
        boxes: all valid prediction rows, files in sorted name order, rows in file order.
        meta: the content of ``meta.json`` (empty if there is none).
        files: the CSV files read, in order.
        skipped: folder entries that were not read (neither ``*.csv`` nor ``meta.json``).
        counts: ``files_read``, ``files_skipped``, ``pred_rows_read``, ``pred_rows_invalid``.
        notes: human-readable remarks (ignored columns, skipped files, ...).
    """

    boxes: BoxTable
    meta: dict = field(default_factory=dict)
    files: list = field(default_factory=list)
    skipped: list = field(default_factory=list)
    counts: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)


# ----------------------------------------------------------------------------------------------
# reading


def read_predictions(path, *, dataset: str | None = None, categories: Iterable[str] | None = None,
                     image_id: Callable[[str], str] | None = None,
                     problems: list | None = None) -> PredictionFiles:
    """Read a predictions folder (every ``*.csv`` in it, plus ``meta.json``) or one CSV file.

    Args:
        path: a folder or a ``.csv`` file. Folders are not searched recursively.
        dataset: the ``--dataset`` name; a ``meta.json`` naming another dataset is refused.
        categories: the accepted category names (default: the six NOCS classes).
        image_id: canonicaliser for image ids (raises ``ValueError`` on a malformed id), e.g.
            ``functools.partial(posebench.datasets.ids.canonical_image_id, "wild6d")``.
        problems: ``None`` to raise the first problem, or a list that collects every problem
            (offending rows are then dropped and counted).

    Returns:
        :class:`PredictionFiles`. An empty folder (or one holding only ``meta.json``) is an
        empty submission: no boxes, it scores 0.

    Raises:
        PosebenchError: a missing path, a folder holding other files but no ``*.csv`` (the
            wrong folder), unreadable or malformed files (the first problem without
            ``problems``).
    """
    p = Path(path)
    counts = {"files_read": 0, "files_skipped": 0, "pred_rows_read": 0, "pred_rows_invalid": 0}
    notes: list[str] = []
    meta: dict = {}
    skipped: list[str] = []
    if not p.exists():
        raise PosebenchError("no such file or folder", file=p)
    if p.is_dir():
        from posebench.fileio import check_inside

        entries = sorted(list_folder(p), key=lambda e: e.name)
        # every *.csv entry that is not a folder is read: a FIFO, a dangling link or an
        # unreadable file named *.csv is an error, never silently skipped
        files = [e for e in entries if e.suffix.lower() == ".csv" and not e.is_dir()]
        meta_path = p / "meta.json"
        for f in files + ([meta_path] if os.path.lexists(meta_path) else []):
            check_inside(f, p)
        if os.path.lexists(meta_path):
            meta = read_meta(meta_path, dataset=dataset, problems=problems)
        skipped = [e.name + ("/" if e.is_dir() else "") for e in entries
                   if e not in files and e.name != "meta.json"]
        if skipped and not files:
            # an empty folder is an empty submission (it scores 0); a folder of other things
            # is the wrong folder (the data root, images, a parent of prediction folders)
            shown = ", ".join(skipped[:4]) + (f" and {len(skipped) - 4} more"
                                              if len(skipped) > 4 else "")
            raise PosebenchError(
                f"holds no *.csv prediction files (found: {shown}); give the folder that holds "
                "the predictions CSV (folders are not searched recursively) or the CSV file",
                file=p)
        if skipped:
            notes.append(f"{p}: not read (neither *.csv nor meta.json): {', '.join(skipped)}")
    elif p.suffix.lower() == ".csv":
        files = [p]
    else:
        raise PosebenchError(
            "neither a CSV file (.csv) nor a folder of CSV files; for NOCS-style results pickles "
            "use --format nocs-pkl", file=p)
    tables = []
    for f in files:
        table, info = read_csv(f, categories=categories, image_id=image_id, problems=problems)
        tables.append(table)
        counts["pred_rows_read"] += info["rows"]
        counts["pred_rows_invalid"] += info["rows"] - len(table)
        notes.extend(info["notes"])
    counts["files_read"] = len(files)
    counts["files_skipped"] = len(skipped)
    return PredictionFiles(boxes=BoxTable.concat(tables), meta=meta, files=[str(f) for f in files],
                           skipped=skipped, counts=counts, notes=notes)


def read_meta(path, *, dataset: str | None = None, problems: list | None = None) -> dict:
    """Read ``meta.json``: a JSON object with optional ``method``, ``dataset``, ``split``,
    ``notes``.

    ``method``, ``dataset`` and ``split`` must be strings; ``notes`` may be any JSON value; other
    keys are kept. If ``dataset`` is given and ``meta.json`` names a different dataset
    (case-insensitive), that is an error.
    """
    from posebench.jsonio import read_json

    col = Collector(problems)
    src = str(path)
    try:
        meta = read_json(path, what="meta.json")
    except PosebenchError as err:
        col.add(PosebenchError(err.message, file=src, field=err.field))
        return {}
    if not isinstance(meta, dict):
        col.add(PosebenchError(f"must hold a JSON object, got {type(meta).__name__}", file=src))
        return {}
    ok = True
    for key in ("method", "dataset", "split"):
        if key in meta and not isinstance(meta[key], str):
            col.add(PosebenchError(f"must be a string, got {json.dumps(meta[key])[:60]}",
                                   file=src, field=key))
            ok = False
    if ok and dataset is not None and "dataset" in meta:
        if meta["dataset"].strip().lower() != str(dataset).strip().lower():
            col.add(PosebenchError(
                f"meta.json says the predictions are for dataset '{meta['dataset']}' but "
                f"--dataset is '{dataset}'; refusing to score them against the wrong ground truth",
                file=src, field="dataset"))
    return meta


def _decode_text(raw: bytes, src: str) -> str:
    if raw.startswith(b"\x80") or b"\x00" in raw[:4096]:
        hint = (" (it looks like a pickle: use --format nocs-pkl and name it *.pkl)"
                if raw.startswith(b"\x80") else "")
        raise PosebenchError(f"not a CSV text file: binary content{hint}", file=src)
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise PosebenchError(f"not a CSV text file: not UTF-8 ({exc.reason} at byte {exc.start})",
                             file=src) from None


def read_csv(path, *, categories: Iterable[str] | None = None,
             image_id: Callable[[str], str] | None = None,
             problems: list | None = None) -> tuple[BoxTable, dict]:
    """Read one predictions CSV.

    Args: as :func:`read_predictions`.

    Returns:
        ``(boxes, info)``: the valid rows as a :class:`BoxTable` (``source`` = ``"file:row"``,
        ``RT = [R|t]``, ``scale = size``, ``time`` NaN where not given) and
        ``info = {"rows": <data rows read>, "notes": [...]}``.
    """
    src = str(path)
    col = Collector(problems)
    info = {"rows": 0, "notes": []}
    from posebench.fileio import MAX_CSV_BYTES, read_input

    try:
        raw = read_input(path, max_bytes=MAX_CSV_BYTES, what="predictions CSV")
    except PosebenchError as err:
        col.add(err)
        return BoxTable.empty(), info
    fast = _read_fast(raw, src, categories, image_id)
    if fast is not None:
        return fast
    try:
        text = _decode_text(raw, src)
    except PosebenchError as err:
        col.add(err)
        return BoxTable.empty(), info
    del raw  # the decoded text is all that is needed (a second copy of a large file otherwise)
    if not text.strip():
        col.add(PosebenchError("empty file: a predictions CSV needs at least the header line "
                               "(image_id,category,score,R,t,size)", file=src))
        return BoxTable.empty(), info

    reader = csv.reader(_csv_lines(text))
    try:
        header = None
        for header in reader:
            if header and any(h.strip() for h in header):
                break
        records = [rec for rec in reader if rec and not (len(rec) == 1 and not rec[0].strip())]
    except csv.Error as exc:
        col.add(PosebenchError(f"malformed CSV near line {reader.line_num}: {exc}", file=src))
        return BoxTable.empty(), info
    del text, reader  # the cells are parsed; the line numbers of bad rows are found again below

    names = [h.strip().lower() for h in header]
    want = {c.lower(): c for c in REQUIRED_COLUMNS + OPTIONAL_COLUMNS}
    index: dict[str, int] = {}
    header_ok = True
    for j, name in enumerate(names):
        if name in want:
            c = want[name]
            if c in index:
                col.add(PosebenchError(f"duplicate column '{excerpt(header[j])}' in the header",
                                       file=src, field=c))
                header_ok = False
            index[c] = j
    missing = [c for c in REQUIRED_COLUMNS if c not in index]
    for c in missing:
        hint = ""
        if len(header) == 1 and (";" in header[0] or "\t" in header[0]):
            hint = "; the header has a single column: separate columns with commas"
        col.add(PosebenchError(
            f"missing column '{c}' (header has: '{excerpt(','.join(header))}'){hint}",
            file=src, field=c))
        header_ok = False
    ignored = [excerpt(header[j]) or f"(unnamed column {j + 1})" for j, nm in enumerate(names)
               if nm not in want]
    if ignored:
        info["notes"].append(f"{src}: ignored columns: {', '.join(ignored)}")
    info["rows"] = len(records)
    if not header_ok:
        return BoxTable.empty(), info

    n = len(records)
    found: dict[int, list] = {}  # row index -> [(field, message)]

    def bad(i, fld, msg):
        found.setdefault(i, []).append((fld, msg))

    width = len(header)
    rows_ok = np.ones(n, dtype=bool)
    for i, rec in enumerate(records):
        if len(rec) != width:
            bad(i, None, f"has {len(rec)} fields, the header has {width}")
            rows_ok[i] = False
    good = np.flatnonzero(rows_ok)
    recs = [records[i] for i in good]

    def column(c):
        j = index[c]
        return [r[j] for r in recs]

    parse_id, parse_category = _cell_parsers(categories, image_id)
    ids = _parse_strings(column("image_id"), parse_id, "image_id", good, bad)
    cat_vals = _parse_strings(column("category"), parse_category, "category", good, bad)

    ok_f: dict = {}
    score, ok_f["score"] = _parse_scalars(column("score"), "score", good, bad)
    vec = {}
    for c, k in _VECTOR_LEN.items():
        vec[c], ok_f[c] = _parse_vectors(column(c), k, c, good, bad)
    if "time" in index:
        tcol = column("time")
        empty = np.array([not s.strip() for s in tcol], dtype=bool)
        tvals, ok_t = _parse_scalars(["nan" if e else s for s, e in zip(tcol, empty)], "time",
                                     good, bad)
        for k in np.flatnonzero(ok_t & ~empty & ~(np.isfinite(tvals) & (tvals >= 0))):
            bad(
                int(good[k]),
                "time",
                f"must be a finite number of seconds >= 0, got {tcol[k].strip()}",
            )
        tvals = np.where(empty, np.nan, tvals)
    else:
        tvals = np.full(len(good), np.nan)
    inst = np.full(len(good), -1, dtype=np.int64)
    if "instance_id" in index:
        for k, cell in enumerate(column("instance_id")):
            c = cell.strip()
            if not c:
                continue
            if not (c.isascii() and c.isdigit()) or len(c) > 18:
                bad(int(good[k]), "instance_id", f"must be an integer >= 0 (or empty), got "
                    f"{_short(c)!r}")
                continue
            inst[k] = int(c)
    if "shape" in index:  # the files are read when shapes are scored (posebench.shapes)
        from posebench.shapes import check_shape_cell

        _parse_strings(column("shape"), partial(check_shape_cell, folder=Path(path).parent),
                       "shape", good, bad)

    # Value checks on every field that parsed (unparsed fields get a harmless placeholder and
    # their placeholder problems are dropped).
    R = vec["R"].reshape(-1, 3, 3)
    Rc = np.where(ok_f["R"][:, None, None], R, np.eye(3))
    tc = np.where(ok_f["t"][:, None], vec["t"], 0.0)
    sc = np.where(ok_f["size"][:, None], vec["size"], 1.0)
    scc = np.where(ok_f["score"], score, 0.0)
    for i, fld, msg in box_problems(Rc, tc, sc, score=scc):
        if ok_f[fld][i]:
            bad(int(good[i]), fld, msg)

    # Report in row order; raise the first or collect all.
    lines = _line_numbers(_decode_text(read_input(path, max_bytes=MAX_CSV_BYTES,
                                                  what="predictions CSV"), src)) if found else []
    for i in sorted(found):
        for fld, msg in sorted(found[i], key=lambda fm: _FIELD_ORDER.get(fm[0], -1)):
            col.add(PosebenchError(f"{msg} (line {lines[i]})", file=src, row=i + 1, field=fld))

    keep_mask = (np.array([int(g) not in found for g in good], dtype=bool) if found
                 else np.ones(len(good), dtype=bool))
    keep = np.flatnonzero(keep_mask)
    rows = good[keep]
    table = BoxTable.from_poses(
        [ids[k] for k in keep], [cat_vals[k] for k in keep], R[keep], vec["t"][keep],
        vec["size"][keep], score=score[keep], time=tvals[keep],
        source=[f"{src}:{int(r) + 1}" for r in rows], instance_id=inst[keep],
    )
    return table, info


def _cell_parsers(categories, image_id):
    """The parsers of the ``image_id`` and ``category`` cells (``ValueError`` on a bad cell)."""
    cats = set(categories) if categories is not None else set(NOCS_CATEGORIES)

    def parse_id(s):
        st = s.strip()
        if not st:
            raise ValueError("empty image_id")
        return st if image_id is None else image_id(st)

    def parse_category(s):
        c = s.strip().lower()
        if not c:
            raise ValueError("empty category")
        if c not in cats:
            from posebench.datasets.ids import CATEGORY_ALIASES   # cup: the NOCS name is mug
            from posebench.text import unknown

            raise ValueError(unknown("category", s.strip(), sorted(cats),
                                     aliases=CATEGORY_ALIASES))
        return c

    return parse_id, parse_category


def _read_fast(raw: bytes, src: str, categories, image_id):
    """``read_csv``'s result for a large well-formed file (:mod:`posebench.formats.csv_fast`),
    or ``None``: the careful reader then reads the file."""
    from posebench.formats.csv_fast import FAST_MIN_BYTES, fast_columns

    if len(raw) < FAST_MIN_BYTES:
        return None
    got = fast_columns(raw, *_cell_parsers(categories, image_id))
    if got is None:
        return None
    ids, cats, score, R, t, size = got
    n = len(ids)
    table = BoxTable.from_poses(ids, cats, R, t, size, score=score, time=np.full(n, np.nan),
                                source=[f"{src}:{r}" for r in range(1, n + 1)],
                                instance_id=np.full(n, -1, dtype=np.int64))
    return table, {"rows": n, "notes": []}


#: Line breaks of ``str.splitlines`` that ``csv`` (reading ``newline=""``) does not break on.
_OTHER_BREAKS = ("\x0b", "\x0c", "\x1c", "\x1d", "\x1e", "\x85", "\u2028", "\u2029")


def _csv_lines(text: str):
    """``text`` as the lines ``csv.reader`` reads from ``io.StringIO(text, newline="")``.

    ``str.splitlines(keepends=True)`` gives the same lines (``\n``, ``\r\n``, ``\r``) at a
    quarter of the memory (a ``StringIO`` holds 4 bytes per character) when the text has none of
    the other characters ``splitlines`` breaks on; otherwise the ``StringIO`` itself."""
    if any(c in text for c in _OTHER_BREAKS):  # substring search: far faster than a regex
        return io.StringIO(text, newline="")
    return text.splitlines(keepends=True)


def _line_numbers(text: str) -> list[int]:
    """Physical line of each data row (re-parses; only needed for error messages)."""
    reader = csv.reader(io.StringIO(text, newline=""))
    for header in reader:
        if header and any(h.strip() for h in header):
            break
    return [reader.line_num for rec in reader
            if rec and not (len(rec) == 1 and not rec[0].strip())]


def _parse_strings(strings, parse, fld, good, bad) -> list:
    """``parse(s)`` of every cell, computed once per distinct string (ids and categories repeat
    a lot); a ``ValueError`` is reported with ``bad(row, fld, message)`` and gives ``""``."""
    cache: dict[str, object] = {}
    for s in set(strings):  # each distinct string once; rows then map through the dict in C
        try:
            cache[s] = parse(s)
        except ValueError as exc:
            cache[s] = exc
    if not any(isinstance(v, ValueError) for v in cache.values()):
        return list(map(cache.__getitem__, strings))
    out = []
    for k, s in enumerate(strings):  # a problem somewhere: report it row by row
        v = cache[s]
        if isinstance(v, ValueError):
            bad(int(good[k]), fld, str(v))
            out.append("")
        else:
            out.append(v)
    return out


def _parse_scalars(strings: list, fld: str, good, bad):
    """Parse a column of numbers; returns ``(values (n,), ok mask (n,))``."""
    n = len(strings)
    if _plain(strings):
        try:  # python's float() over a list is several times faster than numpy's string casting
            vals = np.fromiter(map(float, strings), dtype=np.float64, count=n)
            return vals, np.ones(n, dtype=bool)
        except ValueError:
            pass
    vals = np.zeros(n)
    ok = np.ones(n, dtype=bool)
    for k, s in enumerate(strings):
        try:
            vals[k] = _number(s)
        except ValueError:
            ok[k] = False
            st = s.strip()
            bad(
                int(good[k]),
                fld,
                f"not a number: '{_short(st)}' (plain ASCII decimal numbers only)"
                if st
                else "empty cell, expected a number",
            )
    return vals, ok


#: What :func:`_fast_vectors` admits: decimal digits, signs, points, exponents, nan / inf /
#: infinity letters and single spaces (anything else takes the general path).
_FAST_CHARS = b"0123456789+-.eEnNaAiIfFtTyY "


def _fast_vectors(strings: list, k: int):
    """``(n, k)`` values of a column whose every cell is exactly ``k`` numbers separated by
    single spaces, parsed in one C pass (``numpy.fromstring``); ``None`` when the column is not
    that simple (the general path then parses it and words the errors). Same values as
    ``float()`` of each token (both round correctly; tested)."""
    import warnings

    n = len(strings)
    joined = " ".join(strings)
    if (
        not joined
        or not joined.isascii()
        or "  " in joined
        or joined[0] == " "
        or joined[-1] == " "
    ):
        return None
    if joined.encode("ascii").translate(None, _FAST_CHARS):  # a character outside the set
        return None
    if any(s.count(" ") != k - 1 for s in strings):
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            vals = np.fromstring(joined, dtype=np.float64, sep=" ")
    except (ValueError, DeprecationWarning):
        return None
    return vals.reshape(n, k) if vals.size == n * k else None


def _parse_vectors(strings: list, k: int, fld: str, good, bad):
    """Parse a column of ``k`` space-separated numbers; returns ``(values (n, k), ok (n,))``."""
    fast = _fast_vectors(strings, k) if strings else None
    if fast is not None:
        return fast, np.ones(len(strings), dtype=bool)
    return _parse_vectors_general(strings, k, fld, good, bad)


def _parse_vectors_general(strings: list, k: int, fld: str, good, bad):
    """:func:`_parse_vectors` for any column: token by token, every problem worded."""
    n = len(strings)
    toks = [s.split() for s in strings]
    lens = np.fromiter((len(t) for t in toks), dtype=np.int64, count=n)
    ok = lens == k
    for j in np.flatnonzero(~ok):
        s = strings[j].strip()
        if not s:
            msg = f"empty cell, expected {k} numbers separated by spaces"
        else:
            hint = " (separate the numbers with spaces)" if ("," in s or ";" in s) else ""
            msg = f"expected {k} numbers separated by spaces, got {lens[j]}: '{_short(s)}'{hint}"
        bad(int(good[j]), fld, msg)
    vals = np.zeros((n, k))
    idx = np.flatnonzero(ok)
    flat = itertools.chain.from_iterable(toks) if len(idx) == n else (
        x for j in idx for x in toks[j])
    try:
        if not _plain(strings):
            raise ValueError("not plain ASCII")
        vals[idx] = np.fromiter(map(float, flat), dtype=np.float64, count=len(idx) * k).reshape(
            -1, k
        )
        return vals, ok
    except ValueError:
        pass
    for j in idx:
        try:
            vals[j] = [_number(x) for x in toks[j]]
        except ValueError:
            ok[j] = False
            badtok = next(x for x in toks[j] if not _is_float(x))
            bad(
                int(good[j]),
                fld,
                f"not a number: '{_short(badtok)}' in '{_short(strings[j].strip())}'",
            )
    return vals, ok


#: A plain ASCII decimal number (what ``float()`` accepts minus Python's extensions: ``_``
#: digit separators and non-ASCII digits or spaces); ``nan`` / ``inf`` parse and are then refused
#: by the finiteness checks with their own message.
_NUMBER_RE = re.compile(r"[ \t]*[+-]?(?:(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
                        r"|nan|inf|infinity)[ \t]*", re.IGNORECASE | re.ASCII)


def _plain(strings) -> bool:
    """True when no string can use Python's number extensions (all ASCII, no ``_``), so that
    ``float()`` accepts exactly :data:`_NUMBER_RE`'s language (plus ASCII whitespace)."""
    joined = "".join(strings)
    return joined.isascii() and "_" not in joined


def _number(s: str) -> float:
    if not _NUMBER_RE.fullmatch(s):
        raise ValueError(f"not a number: {s!r}")
    return float(s)


def _is_float(s: str) -> bool:
    return _NUMBER_RE.fullmatch(s) is not None


def _short(s: str, n: int = 40) -> str:
    return excerpt(s, n)


# ----------------------------------------------------------------------------------------------
# writing


def write_predictions(path, boxes, *, meta: Mapping | None = None,
                      filename: str = "predictions.csv") -> Path:
    """Write predictions in the standard CSV format (and ``meta.json`` if ``meta`` is given).

    Args:
        path: a folder (created if needed; the CSV is ``<path>/<filename>``) or a ``.csv`` path
            (``meta.json`` then goes next to it).
        boxes: a :class:`BoxTable`, or a mapping with ``image_id (N,)``, ``category (N,)``,
            ``score (N,)``, ``R (N, 3, 3)``, ``t (N, 3)``, ``size (N, 3)`` and optionally
            ``time (N,)`` (NaN = not given) and ``instance_id (N,)`` (``-1`` = not given).
        meta: optional ``meta.json`` content (``method``, ``dataset``, ``split``, ``notes``, ...).

    Returns:
        The path of the CSV written. Floats are written with ``repr`` (shortest round-trip form),
        so reading the file back gives bit-identical float64 values. The ``time`` column is
        written only if some row has a time, the ``instance_id`` column only if some row has
        one.

    Raises:
        PosebenchError: a row that the reader would refuse (non-rotation, non-positive size, NaN,
            millimetre-looking values, empty ids); nothing is written then.
    """
    p = Path(path)
    if p.suffix.lower() == ".csv":
        csv_path, folder = p, p.parent
    else:
        folder, csv_path = p, p / filename
    if isinstance(boxes, BoxTable):
        image_id, category, score = boxes.image_id, boxes.category, boxes.score
        R, t, size, time = boxes.R, boxes.t, boxes.size, boxes.time
        shape = None
        inst = boxes.instance_id
    else:
        m = dict(boxes)
        try:
            image_id, category, score = m["image_id"], m["category"], m["score"]
            R, t, size = m["R"], m["t"], m["size"]
        except KeyError as exc:
            raise PosebenchError(f"write_predictions: missing key {exc.args[0]!r}") from None
        time = m.get("time")
        shape = m.get("shape")
        inst = m.get("instance_id")
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    n = R.shape[0]
    try:
        t = np.asarray(t, dtype=np.float64).reshape(n, 3)
        size = np.asarray(size, dtype=np.float64).reshape(n, 3)
        score = np.asarray(score, dtype=np.float64).reshape(n)
        time = (np.full(n, np.nan) if time is None
                else np.asarray(time, dtype=np.float64).reshape(n))
        image_id = [str(x) for x in np.asarray(image_id, dtype=object).reshape(n)]
        category = [str(x) for x in np.asarray(category, dtype=object).reshape(n)]
        inst = (np.full(n, -1, dtype=np.int64) if inst is None
                else np.asarray(inst, dtype=np.int64).reshape(n))
    except ValueError as exc:
        raise PosebenchError(f"write_predictions: inconsistent array shapes ({exc})") from None
    dest = str(csv_path)
    for i in range(n):
        for fld, v in (("image_id", image_id[i]), ("category", category[i])):
            if not v.strip() or "\n" in v or "\r" in v:
                raise PosebenchError(f"must be a non-empty single-line string, got {v!r}",
                                     file=dest, row=i + 1, field=fld)
    probs = box_problems(R, t, size, score=score)
    if probs:
        i, fld, msg = probs[0]
        raise PosebenchError(msg, file=dest, row=i + 1, field=fld)
    bad_time = ~np.isnan(time) & ~(np.isfinite(time) & (time >= 0))
    if bad_time.any():
        i = int(np.flatnonzero(bad_time)[0])
        raise PosebenchError(f"must be a finite number of seconds >= 0, got {time[i]}",
                             file=dest, row=i + 1, field="time")
    with_time = bool((~np.isnan(time)).any())
    with_inst = bool((inst >= 0).any())
    shape = [] if shape is None else [str(x) for x in np.asarray(shape, dtype=object).reshape(n)]
    with_shape = any(x.strip() for x in shape)
    if with_shape:
        from posebench.shapes import check_shape_cell

        for i, v in enumerate(shape):
            try:
                if "\n" in v or "\r" in v:
                    raise ValueError(f"must be a single-line path, got {v!r}")
                check_shape_cell(v, folder)
            except ValueError as exc:
                raise PosebenchError(f"{exc} (write the shape files first)", file=dest,
                                     row=i + 1, field="shape") from None

    def vec(a):
        return " ".join(repr(float(x)) for x in a)

    Rf = R.reshape(n, 9).tolist()
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(list(REQUIRED_COLUMNS) + (["time"] if with_time else [])
               + (["shape"] if with_shape else []) + (["instance_id"] if with_inst else []))
    for i in range(n):
        row = [image_id[i], category[i], repr(float(score[i])), vec(Rf[i]), vec(t[i].tolist()),
               vec(size[i].tolist())]
        if with_time:
            row.append("" if math.isnan(time[i]) else repr(float(time[i])))
        if with_shape:
            row.append(shape[i].strip())
        if with_inst:
            row.append(str(int(inst[i])) if inst[i] >= 0 else "")
        w.writerow(row)
    write_file(csv_path, buf.getvalue())
    if meta is not None:
        write_meta(folder / "meta.json", meta)
    return csv_path


def check_output_folder(out, *, overwrite: bool = False) -> Path:
    """Check that ``out`` can take a method's predictions folder; returns its CSV path
    (``<out>/predictions.csv``). For drivers that write predictions after a long run
    (``posebench baseline``), so that the run does not end in a refusal.

    Raises:
        PosebenchError: ``out`` is a ``.csv`` path or a file; it holds other ``*.csv`` files
            (they would be scored together with these predictions); it already holds
            ``predictions.csv`` and ``overwrite`` is false.
    """
    out = Path(out)
    if out.suffix.lower() == ".csv":
        raise PosebenchError("--out must be a predictions folder (predictions.csv and meta.json "
                             "are written into it)", file=out)
    if out.exists() and not out.is_dir():
        raise PosebenchError("exists and is not a folder", file=out)
    csv_path = out / "predictions.csv"
    if out.is_dir():
        others = sorted(p.name for p in out.glob("*.csv") if p.name != "predictions.csv")
        if others:
            raise PosebenchError(f"holds other CSV files ({', '.join(others[:3])}) that would be "
                                 "scored together with these predictions; choose another folder",
                                 file=out)
        if csv_path.exists() and not overwrite:
            raise PosebenchError("already holds predictions.csv; pass --force to replace it",
                                 file=out)
    return csv_path


def write_meta(path, meta: Mapping) -> Path:
    """Write ``meta.json`` (UTF-8, indented)."""
    return write_file(path, json.dumps(dict(meta), indent=2, sort_keys=False) + "\n")


__all__ = [
    "REQUIRED_COLUMNS", "OPTIONAL_COLUMNS", "META_KEYS", "PredictionFiles", "read_predictions",
    "read_csv", "read_meta", "write_predictions", "write_meta", "check_output_folder",
]
