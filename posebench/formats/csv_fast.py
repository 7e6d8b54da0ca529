"""The fast path of :func:`posebench.formats.predictions.read_csv` for large, well-formed files.

A predictions CSV whose every cell is well formed is read by pandas' C parser: each space of the
file becomes a comma, so that the ``R`` / ``t`` / ``size`` cells become 9 / 3 / 3 numeric
columns of their own and every number is parsed in C straight into a float64 column (pandas'
converter rounds correctly: the same double as ``float()`` of the token, tested). Anything
the fast path does not admit, or any problem at all, returns ``None`` and the careful reader
reads the file from the start, so every result and every error message is the careful
reader's:

- admitted: ASCII text without quotes, NUL or control characters other than ``\\n`` and
  ``\\r\\n`` line ends; a first line that is the header, exactly the six required columns (any
  order, any case, no spaces, no other column); every row with every field (pandas refuses a
  row with too many fields, an empty or non-numeric number cell makes the column fail);
- parsed in blocks of whole lines (:data:`BLOCK_BYTES`), so that the parser's copy of the
  text and its work space stay bounded;
- checked as the careful reader checks them: ids and categories (the same parse functions,
  once per distinct string), the box values (:func:`posebench.formats.checks.box_problems`);
  one problem and the careful reader takes over.

Only files of :data:`FAST_MIN_BYTES` or more take it (the pandas import, ~0.3 s, would cost
more than it saves on small files).
"""
from __future__ import annotations

import numpy as np

#: Files smaller than this are read by the careful reader only.
FAST_MIN_BYTES = 4 << 20

_VECTOR_LEN = {"r": 9, "t": 3, "size": 3}
_STRINGS = ("image_id", "category")
#: Bytes the fast path does not admit anywhere in the file (besides non-ASCII ones): NUL and
#: control characters other than ``\n`` and ``\r`` (which only ``\r\n`` may hold), quotes.
_REFUSED = tuple(bytes([c]) for c in (*range(0, 10), 11, 12, *range(14, 32), 127)) + (b'"',)


def _admitted(raw: bytes) -> bool:
    """No byte the fast path refuses (one ``memchr``-speed scan per byte value)."""
    if not raw.isascii() or any(c in raw for c in _REFUSED):
        return False
    return raw.count(b"\r") == raw.count(b"\r\n")


class _Handover(Exception):
    """A problem: the careful reader takes the file."""


def fast_columns(raw: bytes, parse_id, parse_category):
    """``(ids, categories, score (n,), R (n, 3, 3), t (n, 3), size (n, 3))`` of a well-formed
    predictions CSV (module docstring), or ``None`` when the careful reader must read it.

    ``parse_id`` / ``parse_category``: the careful reader's cell parsers (``ValueError`` on a
    bad cell)."""
    if len(raw) < FAST_MIN_BYTES or not _admitted(raw):
        return None
    nl = raw.find(b"\n")
    if nl < 0:
        return None
    header = raw[:nl].rstrip(b"\r").decode("ascii")
    names = header.split(",")
    if " " in header or sorted(n.lower() for n in names) != sorted(
            ("image_id", "category", "score", "r", "t", "size")):
        return None
    cols, dtypes = [], {}
    for name in (n.lower() for n in names):
        if name in _VECTOR_LEN:
            parts = [f"{name}{j}" for j in range(_VECTOR_LEN[name])]
        else:
            parts = [name]
        cols += parts
        dtypes.update({p: (object if name in _STRINGS else np.float64) for p in parts})
    caches: tuple = ({}, {})
    blocks = []
    try:
        for lo, hi in _blocks(raw, nl + 1):
            chunk = raw[lo:hi]
            if not chunk.strip(b"\r\n"):  # blank lines only: skipped, as the careful reader does
                continue
            blocks.append(_block(_read(chunk.replace(b" ", b","), cols, dtypes), parse_id,
                                 parse_category, caches))
            del chunk
    except (ValueError, TypeError, OverflowError, MemoryError, _Handover):
        return None
    if not blocks:
        return None
    ids = [x for b in blocks for x in b[0]]
    cats = [x for b in blocks for x in b[1]]
    score, R, t, size = (np.concatenate([b[k] for b in blocks]) for k in range(2, 6))
    del blocks
    from posebench.formats.checks import box_problems

    if box_problems(R, t, size, score=score):
        return None
    return ids, cats, score, R, t, size


#: Bytes of the file parsed at a time (whole lines): the parser's copy and its work space are
#: bounded by this, not by the file.
BLOCK_BYTES = 32 << 20


def _blocks(raw: bytes, start: int):
    """``(lo, hi)`` ranges of whole lines of ``raw[start:]``, about :data:`BLOCK_BYTES` each."""
    lo = start
    while lo < len(raw):
        hi = lo + BLOCK_BYTES
        if hi >= len(raw):
            hi = len(raw)
        else:
            j = raw.find(b"\n", hi)
            hi = len(raw) if j < 0 else j + 1
        yield lo, hi
        lo = hi


def _block(frame, parse_id, parse_category, caches) -> tuple:
    """``(ids, categories, score (n,), R (n, 3, 3), t (n, 3), size (n, 3))`` of one parsed
    block; a bad id or category hands over."""
    n = len(frame)
    ids = _strings(frame["image_id"], parse_id, caches[0])
    cats = _strings(frame["category"], parse_category, caches[1])
    score = np.ascontiguousarray(frame["score"].to_numpy(dtype=np.float64))
    R, t, size = (np.ascontiguousarray(frame[[f"{name}{j}" for j in range(k)]].to_numpy(
        dtype=np.float64)) for name, k in _VECTOR_LEN.items())
    return ids, cats, score, R.reshape(n, 3, 3), t, size


def _read(data: bytes, cols: list, dtypes: dict):
    import io
    import warnings

    import pandas as pd

    kw = {}
    if tuple(int(x) for x in pd.__version__.split(".")[:2]) < (3, 1):
        kw["float_precision"] = "round_trip"  # later versions have one (correctly rounded) mode
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a dtype warning, a bad line: the careful reader
        try:
            return pd.read_csv(io.BytesIO(data), engine="c", header=None,
                               names=cols, dtype=dtypes, na_filter=False, index_col=False,
                               skip_blank_lines=True, quoting=3, **kw)
        except Warning as exc:
            raise _Handover(str(exc)) from None
        except Exception as exc:  # pandas' ParserError (a row with too many fields), ...
            raise _Handover(str(exc)) from None


def _strings(column, parse, cache: dict) -> list:
    """``parse`` of every cell, once per distinct string (``cache``: those already parsed);
    any problem hands over."""
    values = column.tolist()
    if any(not isinstance(v, str) for v in values):
        raise _Handover("not a string cell")
    for s in set(values).difference(cache):
        try:
            cache[s] = parse(s)
        except ValueError:
            raise _Handover("bad cell") from None
    return list(map(cache.__getitem__, values))
