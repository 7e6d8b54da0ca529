"""Leaderboards guarded in CI: ``results/leaderboards/<dataset>-<protocol>.json``.

A board holds one entry per method: the method, its scores (the score file's whole ``metrics``
object, percent, unrounded), the protocol version, the posebench version, the date and a hash of
the predictions. ``posebench leaderboard add`` records or replaces an entry;
``posebench leaderboard check`` compares fresh score files against the board and fails, naming
method and metric, when a tracked metric dropped by more than the tolerance, a tracked value
vanished, or an entry has no score file any more. Writes are atomic (:func:`atomic_write_text`).

Board file (``schema`` ``posebench-leaderboard/1``)::

    {"schema": "posebench-leaderboard/1", "dataset": "wild6d", "protocol": "exact",
     "tracked_metrics": ["iou25", ..., "10deg10cm"],
     "entries": [{"method", "scores": {<category>: {<metric>: percent}}, "protocol_version",
                  "posebench_version", "date", "predictions_hash", "hash_of"}, ...]}

``hash_of`` says what ``predictions_hash`` is a hash of: ``"predictions"`` when the score file
carries a hash of its prediction files, else ``"score-metrics"`` (SHA-256 of the score file's
``metrics`` object in canonical JSON), which changes whenever any number changes.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import secrets
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from posebench.errors import PosebenchError
from posebench.fileio import fsync_folder
from posebench.paths import BOARDS_SUBDIR, boards_dir
from posebench.published import POSE_METRICS
from posebench.tables import ScoreFile

SCHEMA = "posebench-leaderboard/1"
#: Default folder of boards relative to a checkout's root (or, outside one, to the working
#: directory); :func:`posebench.paths.boards_dir` resolves it (flag, ``$POSEBENCH_BOARDS_DIR``).
BOARDS_DIR = BOARDS_SUBDIR
#: Differences below this are float noise, never a regression (percentage points).
EPS = 1e-9

#: Where a score file may carry a hash of its predictions (first match wins), as
#: (path of keys, what to record). Kept in one place so the harness and the board agree.
PREDICTION_HASH_KEYS: tuple[tuple[str, ...], ...] = (
    ("predictions_sha256",),
    ("predictions_hash",),
    ("meta", "predictions_sha256"),
    ("meta", "predictions_hash"),
    ("inputs", "predictions_sha256"),
)


# --------------------------------------------------------------------------------------------
# Atomic writes


def atomic_write_text(path: str | Path, text: str) -> None:
    """Replace ``path`` with ``text`` so that readers see the old file or the new one, never a
    part: write a temporary file in the same folder, flush and fsync it, ``os.replace`` it over
    ``path``, then fsync the folder. On any error the temporary file is removed and ``path`` is
    untouched; if the process is killed mid-write, ``path`` is untouched and a hidden
    ``.<name>.*.tmp`` file may remain. The new file keeps the old file's permissions (else the
    umask's)."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        try:
            os.chmod(tmp, os.stat(path).st_mode & 0o7777)
        except FileNotFoundError:
            pass
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    fsync_folder(folder)


@contextlib.contextmanager
def board_lock(path: str | Path):
    """Hold an exclusive ``fcntl.flock`` on ``.<board>.lock`` beside the board ``path`` for a
    read-modify-write, so that concurrent ``leaderboard add`` processes never lose an entry
    (each waits for the previous one and then reads the board it wrote). The lock file stays
    (removing it would race with a waiting process). Without ``fcntl`` (Windows) nothing is
    locked."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(folder / f".{path.name}.lock", os.O_RDWR | os.O_CREAT | os.O_NONBLOCK, 0o666)
    except OSError as err:
        raise PosebenchError(f"cannot write: cannot create the lock file beside the board "
                             f"({err.strerror or err})", file=path) from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def locked_boards(groups: dict):
    """``(path, value)`` for each item of ``groups`` (``{board path: ...}``), each yielded while
    :func:`board_lock` holds that board's lock: the loop body over one item is its
    read-modify-write. The lock is released when the loop moves on or stops (or the process
    ends)."""
    for path, value in groups.items():
        with board_lock(path):
            yield path, value


# --------------------------------------------------------------------------------------------
# Boards


def default_board_path(dataset: str, protocol: str, directory: str | Path | None = None) -> Path:
    """``<directory>/<dataset>-<protocol>.json`` (directory default
    :func:`posebench.paths.boards_dir`: ``$POSEBENCH_BOARDS_DIR``, else the checkout's
    ``results/leaderboards``, else ``results/leaderboards`` under the working directory)."""
    return boards_dir(directory) / f"{dataset}-{protocol}.json"


def new_board(dataset: str, protocol: str, tracked=POSE_METRICS) -> dict:
    """An empty board for ``dataset`` and ``protocol`` tracking ``tracked`` metric keys."""
    return {"schema": SCHEMA, "dataset": dataset, "protocol": protocol,
            "tracked_metrics": list(tracked), "entries": []}


def load_board(path: str | Path) -> dict:
    """Read and validate a board. Raises :class:`PosebenchError` naming file and field."""
    from posebench.jsonio import read_json

    path = Path(path)
    if not os.path.lexists(path):
        raise PosebenchError("no leaderboard here; create it with `posebench leaderboard add "
                             "SCORES.json`", file=path)
    data = read_json(path, what="leaderboard", lead="not a leaderboard: ")
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        raise PosebenchError(f"not a leaderboard (expected schema {SCHEMA!r})", file=path,
                             field="schema")
    for key in ("dataset", "protocol"):
        if not isinstance(data.get(key), str) or not data[key]:
            raise PosebenchError("missing or not a string", file=path, field=key)
    tracked = data.get("tracked_metrics")
    if not isinstance(tracked, list) or not tracked or \
            not all(isinstance(m, str) for m in tracked):
        raise PosebenchError("expected a non-empty list of metric keys", file=path,
                             field="tracked_metrics")
    entries = data.get("entries")
    if not isinstance(entries, list):
        raise PosebenchError("expected a list", file=path, field="entries")
    seen = set()
    for i, e in enumerate(entries, start=1):
        if not isinstance(e, dict) or not isinstance(e.get("method"), str) or not e["method"]:
            raise PosebenchError("entry without a method name", file=path, row=i, field="method")
        if e["method"] in seen:
            raise PosebenchError(f"method {e['method']!r} appears twice", file=path, row=i,
                                 field="method")
        seen.add(e["method"])
        sc = e.get("scores")
        if not isinstance(sc, dict) or not all(isinstance(v, dict) for v in sc.values()):
            raise PosebenchError("expected {category: {metric: value}}", file=path, row=i,
                                 field="scores")
        for cat, vals in sc.items():
            for k, v in vals.items():
                if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                                      or not math.isfinite(v)):
                    raise PosebenchError(f"{v!r} is not a finite number", file=path, row=i,
                                         field=f"scores.{cat}.{k}")
    return data


def save_board(board: dict, path: str | Path) -> None:
    """Write ``board`` to ``path`` atomically (pretty-printed JSON, one trailing newline)."""
    atomic_write_text(path, json.dumps(board, indent=2, ensure_ascii=False) + "\n")


def predictions_hash(scores: ScoreFile) -> tuple[str, str]:
    """``(hash, hash_of)`` for a score file: the predictions hash it carries
    (:data:`PREDICTION_HASH_KEYS`), else ``sha256:`` of its ``metrics`` in canonical JSON with
    ``hash_of = "score-metrics"``."""
    for keys in PREDICTION_HASH_KEYS:
        node = scores.raw
        for k in keys:
            node = node.get(k) if isinstance(node, dict) else None
        if isinstance(node, str) and node:
            return node, "predictions"
    canon = json.dumps(scores.raw.get("metrics"), sort_keys=True, separators=(",", ":"),
                       ensure_ascii=True, allow_nan=False)
    return "sha256:" + hashlib.sha256(canon.encode("ascii")).hexdigest(), "score-metrics"


def make_entry(scores: ScoreFile, date: str | None = None) -> dict:
    """A board entry for a score file (``date``: ISO 8601, e.g. ``2024-01-02`` or
    ``2024-01-02T10:00:00+00:00``; default now, UTC). PosebenchError for another ``date``."""
    if date is not None:
        try:
            datetime.fromisoformat(str(date).replace("Z", "+00:00"))
        except ValueError:
            raise PosebenchError(f"not an ISO 8601 date, got {date!r} (e.g. 2024-01-02 or "
                                 "2024-01-02T10:00:00+00:00)", field="date") from None
    h, of = predictions_hash(scores)
    from posebench.tables import TIME_COLUMNS

    # run times vary from run to run: not part of a board (they would change on every add)
    metrics = {cat: {k: v for k, v in vals.items() if k not in TIME_COLUMNS}
               for cat, vals in scores.metrics.items()}
    return {
        "method": scores.method,
        "scores": metrics,
        "protocol_version": scores.protocol_version,
        "posebench_version": scores.posebench_version,
        "date": date or datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "predictions_hash": h,
        "hash_of": of,
    }


def check_compatible(board: dict, scores: ScoreFile, board_path) -> None:
    """Refuse (PosebenchError) a score file of another dataset or protocol than the board."""
    for key in ("dataset", "protocol"):
        if getattr(scores, key) != board[key]:
            raise PosebenchError(f"score file has {key} {getattr(scores, key)!r}, the board "
                                 f"{board_path} is for {board[key]!r}", file=scores.path,
                                 field=key)


def add_entry(board: dict, entry: dict) -> dict | None:
    """Insert ``entry`` into ``board`` (in place), replacing the entry of the same method.
    Returns the replaced entry, or ``None``."""
    for i, e in enumerate(board["entries"]):
        if e["method"] == entry["method"]:
            board["entries"][i] = entry
            return e
    board["entries"].append(entry)
    return None


@dataclass(frozen=True)
class Finding:
    """One result of :func:`check`.

    ``kind`` is ``"regression"``, ``"missing-metric"``, ``"missing-entry"``,
    ``"protocol-version"`` (failures), or ``"improved"``, ``"new"``, ``"hash-changed"``, ``"ok"``
    (information). ``metric`` is ``"<category>/<key>"`` where it applies.
    """

    kind: str
    method: str
    metric: str = ""
    old: float | None = None
    new: float | None = None
    message: str = ""

    @property
    def failed(self) -> bool:
        return self.kind in FAILURES


FAILURES = frozenset({"regression", "missing-metric", "missing-entry", "protocol-version"})


def check(board: dict, scores: list[ScoreFile], tolerance: float = 0.1) -> list[Finding]:
    """Compare fresh ``scores`` with ``board``.

    For every board entry, the score file of the same method must exist, and every tracked
    metric (``tracked_metrics``) of every category on the entry must be present and not lower
    than recorded by more than ``tolerance`` percentage points (a drop of exactly the tolerance
    passes). A differing protocol version fails too (re-record deliberately). Score files of
    methods not on the board are reported as ``new``.

    Returns the findings in board order, then the new methods; use ``f.failed``.
    """
    if not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance) and tolerance >= 0):
        raise PosebenchError(f"--tolerance must be a finite number >= 0, not {tolerance!r}")
    by_method: dict[str, ScoreFile] = {}
    for s in scores:
        if s.method in by_method:
            raise PosebenchError(f"method {s.method!r} given twice ({by_method[s.method].path} "
                                 f"and {s.path})", file=s.path)
        by_method[s.method] = s
    tracked = board["tracked_metrics"]
    out: list[Finding] = []
    for e in board["entries"]:
        m = e["method"]
        s = by_method.get(m)
        if s is None:
            out.append(Finding("missing-entry", m, message="on the board but in none of the "
                               "score files given"))
            continue
        if s.protocol_version != e.get("protocol_version"):
            out.append(Finding("protocol-version", m, message=f"board recorded protocol "
                               f"{board['protocol']} version {e.get('protocol_version')}, the "
                               f"score file has version {s.protocol_version}; re-record with "
                               f"`posebench leaderboard add`"))
            continue
        n_ok, first = 0, len(out)
        for cat, vals in e["scores"].items():
            for key in tracked:
                if key not in vals or vals[key] is None:
                    continue
                old = float(vals[key])
                new = s.metrics.get(cat, {}).get(key)
                name = f"{cat}/{key}"
                if new is None:
                    out.append(Finding("missing-metric", m, name, old, None,
                                       f"{name} was {old:.2f}, the score file has none"))
                elif old - new > tolerance + EPS:
                    out.append(Finding("regression", m, name, old, new,
                                       f"{name} dropped {old:.2f} -> {new:.2f} "
                                       f"({new - old:+.2f}, tolerance {tolerance:g})"))
                elif new - old > tolerance + EPS:
                    out.append(Finding("improved", m, name, old, new,
                                       f"{name} rose {old:.2f} -> {new:.2f} ({new - old:+.2f}); "
                                       "`posebench leaderboard add` records it"))
                else:
                    n_ok += 1
        h, of = predictions_hash(s)
        if of == e.get("hash_of") and h != e.get("predictions_hash"):
            out.append(Finding("hash-changed", m, message=f"{of} hash changed "
                               f"({e.get('predictions_hash')} -> {h})"))
        if not any(f.failed for f in out[first:]):
            out.append(Finding("ok", m, message=f"{n_ok} tracked values within {tolerance:g}"))
    on_board = {e["method"] for e in board["entries"]}
    for s in scores:
        if s.method not in on_board:
            out.append(Finding("new", s.method, message="not on the board; `posebench "
                               "leaderboard add` starts tracking it"))
    return out
