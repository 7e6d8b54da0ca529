"""Which JSON files are score files, and a fact read off a score file (no numpy, no torch).

posebench writes many JSON files besides score files (``posebench score --out``): compare
results, leaderboard boards, predictions' ``meta.json``, ``synth.json``, RePoNet training
records. :func:`not_a_score_file` names such a file by what it is, from its distinctive keys, so
that a command given one says so instead of failing on a field deep inside it, and a command
that scans a folder (:func:`scan_folder`) skips it with a note (:func:`skipped_note`) instead of
aborting or dropping it silently.

:func:`empty_predictions` tells from a score file's ``counts`` that it was computed from no
prediction at all (an empty or mistyped predictions folder scores 0 without an error).
"""
from __future__ import annotations

from pathlib import Path

__all__ = ["SCORE_KEYS", "not_a_score_file", "kind_of", "scan_folder", "skipped_note",
           "empty_predictions"]

#: Top-level keys every score file has.
SCORE_KEYS = ("protocol", "dataset", "metrics")
#: Most file names :func:`skipped_note` lists (the count is always complete).
MAX_LISTED = 8


def _format(data: dict, prefix: str) -> bool:
    return any(isinstance(data.get(k), str) and data[k].startswith(prefix)
               for k in ("schema", "format"))


def _is_keyframes(data: dict) -> bool:
    return bool(data) and all(isinstance(k, str) and k.isdigit() and isinstance(v, dict)
                              and {"R", "t", "size"} <= set(v) for k, v in data.items())


#: The keys of a predictions ``meta.json`` (``posebench.formats.predictions.META_KEYS``; not
#: imported: that module needs numpy).
META_KEYS = ("method", "dataset", "split", "notes")


def _is_predictions_meta(data: dict) -> bool:
    if any(k in data for k in SCORE_KEYS if k != "dataset"):
        return False
    if any(isinstance(data.get(k), dict) for k in ("baseline", "reponet", "converted_from")):
        return True
    return bool(data) and set(data) <= set(META_KEYS) and ("method" in data or "dataset" in data)


#: (test of the parsed JSON object, what it is, what writes it), tried in order. Each test
#: looks at keys that score files never have at their top level.
KINDS = (
    (lambda d: "method_a" in d and "method_b" in d and "resamples" in d,
     "a compare result", "posebench compare --out"),
    (lambda d: _format(d, "posebench-leaderboard/"),
     "a leaderboard board", "posebench leaderboard add"),
    (lambda d: _format(d, "posebench-paper-layouts/"),
     "the published tables' paper layouts", "layouts.json of the published tables"),
    (lambda d: _format(d, "reponet-losses/"),
     "a RePoNet losses.json", "reponet train"),
    (lambda d: _format(d, "reponet-run/"),
     "a RePoNet run.json", "reponet train"),
    (lambda d: _format(d, "reponet-paired/"),
     "a paired-experiment summary.json", "python -m reponet.paired"),
    (lambda d: _format(d, "reponet-pretrained/"),
     "a pretrained-models MANIFEST.json", "reponet's shipped models"),
    (lambda d: {"budget", "runs", "differences"} <= set(d),
     "a reproduction summary.json", "python -m reponet.reproduce"),
    (lambda d: {"key", "argv", "seconds"} <= set(d) and "metrics" not in d,
     "a paired-experiment task record (done.json)", "python -m reponet.paired"),
    (lambda d: "generator" in d and "splits" in d,
     "a synth.json", "posebench synth"),
    (lambda d: {"methods", "protocols", "seconds"} <= set(d),
     "a demo.json", "posebench demo"),
    (lambda d: "K" in d and set(d) <= {"K", "w", "h", "fps"},
     "camera intrinsics", "intrinsics.json or a video's metadata"),
    (_is_keyframes, "a keyframes file", "posebench annotate --keyframes"),
    (_is_predictions_meta, "a predictions meta.json", "written next to the predictions CSV"),
)


def kind_of(data) -> tuple[str, str] | None:
    """``(what it is, what writes it)`` for a parsed JSON value that is one of posebench's
    other JSON kinds (:data:`KINDS`), else ``None`` (a score file, or unknown JSON)."""
    if not isinstance(data, dict):
        return None
    for test, what, source in KINDS:
        if test(data):
            return what, source
    return None


def not_a_score_file(data, *, short: bool = False) -> str | None:
    """Why the parsed JSON ``data`` is not a score file, or ``None``.

    ``short=False`` (an error about a file given by name): e.g. ``"a compare result (posebench
    compare --out), not a score file"``, or ``"not a posebench score file (no 'protocol',
    'dataset', 'metrics'; ...)"`` when it has none of a score file's top-level keys; one with
    some of them is left to :func:`posebench.tables.load_scores`, whose checks name the missing
    or bad field. ``short=True`` (a note listing the files a folder scan skipped): ``"a compare
    result"``, ``"no 'metrics'"`` (any missing key).
    """
    kind = kind_of(data)
    if kind is not None:
        return kind[0] if short else f"{kind[0]} ({kind[1]}), not a score file"
    if not isinstance(data, dict):
        what = f"a JSON {'list' if isinstance(data, list) else type(data).__name__}"
        return what if short else (f"not a posebench score file ({what}; a score file is a "
                                   "JSON object with 'protocol', 'dataset', 'metrics')")
    missing = [k for k in SCORE_KEYS if k not in data]
    keys = ", ".join(f"'{k}'" for k in missing)
    if short:
        return f"no {keys}" if missing else None
    if len(missing) < len(SCORE_KEYS):
        return None
    return (f"not a posebench score file (no {keys}; a score file is the JSON written by "
            "`posebench score --out`)")


def scan_folder(folder, *, recursive: bool = False, exclude=()) -> tuple[list[Path], list]:
    """The score files in ``folder``: ``(score_files, skipped)``.

    ``*.json`` directly in ``folder`` (``recursive``: also below it; hidden files and folders
    are skipped), sorted by path; files in ``exclude`` (resolved paths) and files reached twice
    (links) are left out. A file that is not a score file (:func:`not_a_score_file`; also one
    that is not valid JSON) goes to ``skipped`` as ``(path relative to folder, short reason)``.
    A file that has the score-file keys is returned even when its content is bad: loading it
    then fails naming it. A FIFO or device named ``*.json`` is an error, never a hang.
    """
    from posebench.errors import PosebenchError, list_folder
    from posebench.fileio import check_regular
    from posebench.jsonio import read_json

    folder = Path(folder)
    list_folder(folder)  # an unreadable folder is an error, not an empty one
    exclude = {Path(p).resolve() for p in exclude}
    found, skipped, seen = [], [], set()
    for path in sorted(folder.rglob("*.json") if recursive else folder.glob("*.json")):
        rel = path.relative_to(folder)
        if any(part.startswith(".") for part in rel.parts) or path.is_dir():
            continue
        real = path.resolve()
        if real in exclude or real in seen:
            continue
        seen.add(real)
        check_regular(path)
        try:
            data = read_json(path)
        except PosebenchError:
            skipped.append((rel.as_posix(), "not valid JSON"))
            continue
        why = not_a_score_file(data, short=True)
        if why is None:
            found.append(path)
        else:
            skipped.append((rel.as_posix(), why))
    return found, skipped


def skipped_note(skipped) -> str:
    """One line naming the skipped files of :func:`scan_folder` and why: ``"skipped 2 files that
    are not score files: cmp.json (a compare result), x.json (no 'protocol', 'metrics')"``; at
    most :data:`MAX_LISTED` are named, the count is complete. ``""`` when nothing was skipped."""
    if not skipped:
        return ""
    n = len(skipped)
    listed = ", ".join(f"{name} ({why})" for name, why in skipped[:MAX_LISTED])
    more = f" and {n - MAX_LISTED} more" if n > MAX_LISTED else ""
    return (f"skipped {n} file{'s' if n > 1 else ''} that {'are' if n > 1 else 'is'} not "
            f"{'score files' if n > 1 else 'a score file'}: {listed}{more}")


def empty_predictions(score) -> str | None:
    """Why a score file was computed from no prediction at all, or ``None``.

    ``score`` is a parsed score file (a dict, or a :class:`posebench.tables.ScoreFile`, whose
    ``raw`` is used). It was made from zero predictions when ``counts.pred.total`` (the
    predictions scored) is 0; ``counts.input`` then says whether none was read
    (``pred_rows_read``, ``files_read``) or all were ignored. ``None`` also when ``counts`` does
    not tell (a file of another writer).
    """
    data = getattr(score, "raw", score)
    counts = data.get("counts") if isinstance(data, dict) else None
    pred = counts.get("pred") if isinstance(counts, dict) else None
    total = pred.get("total") if isinstance(pred, dict) else None
    if isinstance(total, bool) or not isinstance(total, int) or total != 0:
        return None
    inp = counts.get("input") if isinstance(counts.get("input"), dict) else {}
    frames = counts.get("frames")
    tail = f" for its {frames} evaluation frames" if isinstance(frames, int) and frames else ""
    read = inp.get("pred_rows_read")
    if not isinstance(read, int) or isinstance(read, bool):  # results pickles: boxes dropped
        read = sum(v for k, v in inp.items() if isinstance(v, int) and not isinstance(v, bool)
                   and k.startswith(("pred_ignored_", "pred_excluded_", "pred_rows_invalid")))
    if read > 0:
        return (f"scored no prediction{tail}: all {read} predictions read were ignored (not on "
                "an evaluation frame, or of a category not scored)")
    if inp.get("files_read") == 0:
        return f"scored no prediction{tail}: no prediction file was read (an empty folder?)"
    return f"scored no prediction{tail}: the predictions were empty"
