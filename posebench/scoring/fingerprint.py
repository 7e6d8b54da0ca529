"""Content hashes of what a score file was computed from, for leaderboards and ``compare`` (no I/O).

Each fingerprint depends only on *what* was scored, never on how it was stored or read: rows
are serialised one per line, the lines sorted, and hashed with SHA-256. Splitting rows over
files, reordering rows, reading with another job count or block size, or converting between
formats that keep the floats does not change a fingerprint; changing any value does (one ulp
is enough). The definitions (also in ``docs/format.md``, "Fingerprints"):

- :func:`predictions_fingerprint` (``predictions_sha256``): per prediction ``image id <TAB>
  category <TAB>`` and score, R (row-major), t, size as Python ``repr`` floats separated by
  spaces.
- :func:`gt_fingerprint` (``records.gt_sha256``, version :data:`FINGERPRINT_VERSION`): the
  header line ``posebench-gt-fingerprint/2``, then per GT object ``frame id <TAB> category
  <TAB> h <TAB> numbers`` with ``h`` = ``1`` / ``0`` the handle-visibility flag (the symmetry
  input of the protocols: a mug without a visible handle is scored as symmetric) and
  ``numbers`` the 34 values R (9, row-major), t (3, metres), size (3, metres), the legacy
  ``RT`` (16, row-major) and ``scale`` (3) that the legacy protocols read, each as the 16
  lower-case hex digits of its IEEE-754 binary64 bit pattern, big-endian, concatenated
  without separators (so ``-0.0`` and ``0.0`` differ, every bit counts). A GT object whose own
  symmetry label (``BoxTable.symmetry``) differs from its category's default
  (:func:`posebench.categories.default_symmetry`) adds ``<TAB> label`` (canonical spelling) to
  its line; objects at their default add nothing, so tables without labels hash as before.
- :func:`frames_fingerprint` (``records.frames_sha256``, same version): the header line
  ``posebench-frames-fingerprint/2``, then the distinct evaluation frame ids (frames without
  GT included), sorted.

Lines are sorted by code point (the byte order of their UTF-8 encoding), each hashed with a
trailing newline. Version 1 (posebench before these definitions) hashed the GT table in the
order and column layout the reader produced; :data:`FINGERPRINT_VERSION` is written into every
score file's ``records`` so that files of different versions are never compared as equal.
"""
from __future__ import annotations

import hashlib

import numpy as np

__all__ = ["FINGERPRINT_VERSION", "GT_HEADER", "FRAMES_HEADER", "predictions_fingerprint",
           "gt_fingerprint", "gt_values", "frames_fingerprint"]

#: Version of :func:`gt_fingerprint` and :func:`frames_fingerprint` (``records`` of a score file).
FINGERPRINT_VERSION = 2
GT_HEADER = "posebench-gt-fingerprint/2"
FRAMES_HEADER = "posebench-frames-fingerprint/2"


def predictions_fingerprint(pred) -> str:
    """SHA-256 hex digest of a :class:`~posebench.records.BoxTable` of predictions.

    Args:
        pred: the predictions (``image_id``, ``category``, ``score``, ``R (N, 3, 3)``,
            ``t (N, 3)``, ``size (N, 3)`` are hashed; provenance and timing are not).

    Returns:
        ``"sha256:<64 hex digits>"``.
    """
    n = len(pred)
    nums = np.concatenate([pred.score.reshape(n, 1), pred.R.reshape(n, 9), pred.t.reshape(n, 3),
                           pred.size.reshape(n, 3)], axis=1) if n else np.zeros((0, 16))
    ids, cats = pred.image_id.tolist(), pred.category.tolist()

    def lines_of(rows: list) -> list:
        return list(map("{}\t{}\t{}".format, [ids[i] for i in rows], [cats[i] for i in rows],
                        (" ".join(map(repr, r)) for r in nums[rows].tolist())))

    return _digest_sorted(None, ids, cats, lines_of)


#: Rows serialised, and lines hashed, at a time.
_CHUNK = 1 << 14


def _digest_sorted(header: str | None, ids: list, cats: list, lines_of) -> str:
    """``_digest(header, sorted(lines_of(range(n))))`` for lines that begin ``ids[i] <TAB>
    cats[i] <TAB>``, without holding every line at once.

    Rows are ordered by that prefix, and the lines made and hashed a chunk of whole prefix
    groups at a time, each chunk sorted: the same order, since with no tab inside an id or a
    category no prefix is a proper prefix of another (each has exactly two tabs, the last one
    its last character), so lines with different prefixes compare as their prefixes do.
    Otherwise (a tab in an id, or not strings): every line, sorted."""
    n = len(ids)
    try:
        plain = "\t" not in "".join(ids) and "\t" not in "".join(cats)
    except TypeError:
        plain = False
    if not plain:
        return _digest(header, sorted(lines_of(list(range(n)))))
    prefixes = list(map("{}\t{}\t".format, ids, cats))
    order = sorted(range(n), key=prefixes.__getitem__)
    h = hashlib.sha256()
    if header is not None:
        h.update(header.encode("utf-8") + b"\n")
    lo = 0
    while lo < n:
        hi = min(n, lo + _CHUNK)
        while hi < n and prefixes[order[hi]] == prefixes[order[hi - 1]]:  # whole groups
            hi += 1
        lines = lines_of(order[lo:hi])
        lines.sort()
        h.update(("\n".join(lines) + "\n").encode("utf-8"))
        lo = hi
    return "sha256:" + h.hexdigest()


def gt_fingerprint(gt) -> str:
    """Canonical SHA-256 of a ground-truth :class:`~posebench.records.BoxTable` (module docstring).

    Args:
        gt: the GT boxes: ``image_id (N,)``, ``category (N,)``, ``handle_visible (N,)``,
            ``R (N, 3, 3)``, ``t (N, 3)``, ``size (N, 3)``, ``RT (N, 4, 4)``, ``scale (N, 3)``
            and the symmetry labels that differ from the defaults are hashed; ``score``,
            ``source`` and ``time`` are not.

    Returns:
        ``"sha256:<64 hex digits>"``; the same for any row order or memory layout of ``gt``.
    """
    n = len(gt)
    flags = np.asarray(gt.handle_visible, dtype=bool).reshape(n).tolist()
    ids, cats = gt.image_id.tolist(), gt.category.tolist()
    extra = _label_suffixes(gt, n)

    def lines_of(rows: list) -> list:
        nums = gt_values(gt, rows)
        width = nums.shape[1] * 16
        hexes = np.ascontiguousarray(nums, dtype=">f8").tobytes().hex()
        return [f"{ids[i]}\t{cats[i]}\t{'1' if flags[i] else '0'}\t"
                f"{hexes[k * width:(k + 1) * width]}{extra[i]}" for k, i in enumerate(rows)]

    return _digest_sorted(GT_HEADER, ids, cats, lines_of)


def _label_suffixes(gt, n: int) -> list:
    """Per GT row ``""``, or ``"\t<label>"`` where its own symmetry label differs from the
    default of its category and handle visibility (a category without a default: any label)."""
    own = getattr(gt, "symmetry", None)
    out = [""] * n
    if own is None:
        return out
    own = np.asarray(own, dtype=object).reshape(n).tolist()
    rows = [i for i, v in enumerate(own) if v is not None]
    if not rows:
        return out
    from metrics.symmetry import canonical

    from posebench.categories import default_symmetry

    cats = gt.category.tolist()
    vis = np.asarray(gt.handle_visible, dtype=bool).reshape(n).tolist()
    for i in rows:
        text = canonical(own[i])
        try:
            default = str(default_symmetry(cats[i], vis[i]))
        except ValueError:
            default = None
        if text != default:
            out[i] = "\t" + text
    return out


def gt_values(gt, rows=None) -> np.ndarray:
    """``(N, 34)`` float64: per GT row the numbers :func:`gt_fingerprint` hashes, in its order:
    R (9, row-major), t (3), size (3), RT (16, row-major), scale (3). ``rows`` (optional): only
    those rows, in that order."""
    n = len(gt)
    if not n:
        return np.zeros((0, 34))
    parts = [np.asarray(a, dtype=np.float64).reshape(n, k)
             for a, k in ((gt.R, 9), (gt.t, 3), (gt.size, 3), (gt.RT, 16), (gt.scale, 3))]
    if rows is not None:
        parts = [a[rows] for a in parts]
    return np.concatenate(parts, axis=1)


def frames_fingerprint(frames) -> str:
    """Canonical SHA-256 of the evaluation frame ids (a sequence of str; order and repeats do not
    matter). Returns ``"sha256:<64 hex digits>"``."""
    return _digest(FRAMES_HEADER, sorted({str(f) for f in frames}))


def _digest(header: str | None, lines: list) -> str:
    h = hashlib.sha256()
    if header is not None:
        h.update(header.encode("utf-8") + b"\n")
    for lo in range(0, len(lines), _CHUNK):  # the bytes of one update, in pieces
        h.update(("\n".join(lines[lo:lo + _CHUNK]) + "\n").encode("utf-8"))
    return "sha256:" + h.hexdigest()
