"""Check a committed reproduction: regenerate its test splits, re-score its prediction CSVs.

    python -m reponet.reproduce_check [OUT] [--work DIR] [--only NAME ...]

``OUT`` (default ``results/reproduction``) is the output of ``python -m reponet.reproduce``.
From its ``summary.json`` this regenerates the evaluation splits (``wild_test``, ``wild_val``,
``camera_test``: ``posebench synth`` with the recorded preset, split, videos, frames, seed and
categories) in ``--work`` (default ``build/reproduction-check``), re-scores every score file the
summary lists (``posebench score OUT/predictions/NAME`` under the file's protocol, on the split
it was made on) and compares the new report with the committed one: every field except the
timings, with the regenerated data root written back to the recorded one in notes and warnings.
Where the score files were not committed (the smoke budget) the summary's headline metrics are
compared instead. Prints one line per score file and a count; exits 1 when anything differs,
2 on bad input. Needs no torch (scoring only).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import sys
import tempfile
import time
from pathlib import Path

from posebench.errors import PosebenchError

__all__ = ["score_files_of", "check", "main"]

#: fields of a score report that legitimately change from run to run
VOLATILE = ("timing",)


def score_files_of(summary: dict) -> list[dict]:
    """Every score file a summary lists, once: ``{"name", "protocol", "split", "file",
    "metrics"}`` with ``name`` the prediction folder and ``metrics`` the summary's headline
    numbers per category (``{}`` where it records none)."""
    items: dict[str, dict] = {}

    def add(name, protocol, split, file, category=None, metrics=None):
        x = items.setdefault(file, {"name": name, "protocol": protocol, "split": split, "file": file,
                                    "metrics": {}})
        if category is not None and metrics is not None:
            x["metrics"][category] = metrics

    for r in summary["runs"]:
        for p, f in (r.get("score_files") or {}).items():
            if r["kind"] == "search":
                add(Path(f).name[:-len(f".{p}.json")], p, "wild_val", f)
            else:
                add(r["group"], p, "wild_test", f, r["category"], (r.get("metrics") or {}).get(p))
    for name, b in summary.get("baselines", {}).items():
        for p, f in b["score_files"].items():
            add(name, p, "wild_test", f)
    gap = summary.get("domain_gap") or {}
    for seed, g in (gap.get("per_seed") or {}).items():
        if g.get("camera_score_file"):
            add(f"syn-seed{seed}.camera-test", gap["protocol"], "camera_test", g["camera_score_file"])
    return list(items.values())


def _regenerate(summary: dict, work: Path, splits: set, log) -> dict:
    from posebench.cli import main as posebench
    from reponet.reproduce import synth_argv

    roots = {}
    cats = summary["budget"]["categories"]
    for key in sorted(splits):
        d = summary["data"][key]
        root = work / Path(d["root"]).name
        if not (root / "synth.json").exists():
            argv = synth_argv(root, d, cats)[1:]
            log(f"reproduce-check: posebench {' '.join(argv)}")
            if posebench(argv) != 0:
                raise PosebenchError(f"posebench synth failed for the {key} split")
        roots[key] = (root / "test_set", str(Path(d["root"]) / "test_set"))
    return roots


def _strip(report: dict, new_root: str, old_root: str) -> dict:
    rep = {k: v for k, v in report.items() if k not in VOLATILE}
    for k in ("notes", "warnings"):
        if k in rep:
            rep[k] = json.loads(json.dumps(rep[k]).replace(new_root, old_root))
    return rep


#: Relative tolerance of :func:`_first_difference` with ``rtol`` for floats: the ``exact``
#: protocol's symmetric IoU is a maximum certified to 1e-9, so a different (faster) search may
#: move a value such as a mean IoU in its tenth digit; any real change is far larger.
RTOL = 1e-9


def _first_difference(a, b, path="", rtol=0.0) -> str | None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b), key=str):
            if k not in a or k not in b:
                return f"{path}/{k}: only in the {'committed' if k in a else 'new'} report"
            d = _first_difference(a[k], b[k], f"{path}/{k}", rtol)
            if d:
                return d
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{path}: {len(a)} vs {len(b)} items"
        for i, (x, y) in enumerate(zip(a, b)):
            d = _first_difference(x, y, f"{path}/{i}", rtol)
            if d:
                return d
        return None
    if rtol and type(a) is float and type(b) is float and math.isclose(a, b, rel_tol=rtol,
                                                                       abs_tol=rtol):
        return None
    if a != b and not (a != a and b != b):  # NaN written as null either way
        return f"{path}: committed {a!r}, new {b!r}"
    return None


def check(out: Path, work: Path, only: list[str] | None = None, log=print) -> tuple[int, int]:
    """Re-score ``out``'s prediction CSVs; returns ``(checked, differing)``. A file is the
    same (identical), close (identical but for floats within :data:`RTOL`, relative) or
    differs."""
    from posebench.cli import main as posebench

    sfile = out / "summary.json"
    if not sfile.is_file():
        raise PosebenchError(f"no summary.json in {out} (the output of python -m reponet.reproduce)")
    summary = json.loads(sfile.read_text())
    items = [x for x in score_files_of(summary) if not only or x["name"] in only]
    if not items:
        raise PosebenchError(f"{sfile}: no score files to check" + (f" named {', '.join(only)}" if only else ""))
    roots = _regenerate(summary, work, {x["split"] for x in items}, log)
    checked = differing = 0
    with tempfile.TemporaryDirectory() as tmp:
        for x in items:
            preds = out / "predictions" / x["name"]
            new_root, old_root = roots[x["split"]]
            f = Path(tmp) / f"{x['name']}.{x['protocol']}.json"
            argv = ["score", str(preds), "--dataset", "synth", "--data-root", str(new_root),
                    "--protocol", x["protocol"], "--out", str(f), "--quiet", "--force", "--jobs", "1"]
            err = io.StringIO()
            with contextlib.redirect_stderr(err):  # the scorer's warnings were seen at the run
                code = posebench(argv)
            if code != 0:
                raise PosebenchError(f"posebench score failed on {preds}: {err.getvalue().strip()}",
                                     file=str(preds))
            new = json.loads(f.read_text())
            committed = out / x["file"]
            if committed.is_file():
                what = "score file"
                pair = (_strip(json.loads(committed.read_text()), str(new_root), old_root),
                        _strip(new, str(new_root), old_root))
            elif x["metrics"]:
                what = "headline metrics (score file not committed)"
                got = {c: {k: new["metrics"][c].get(k) for k in m} for c, m in x["metrics"].items()}
                pair = (x["metrics"], got)
            else:
                log(f"  skip  {x['file']}: neither the score file nor its metrics are committed")
                continue
            exact = _first_difference(*pair)
            diff = exact and _first_difference(*pair, rtol=RTOL)
            checked += 1
            differing += bool(diff)
            state = "same" if exact is None else ("close" if not diff else "DIFF")
            log(f"  {state:5s} {x['file']}: {what}"
                + (f"; first difference {diff}" if diff else
                   f"; floats within {RTOL:g} (first: {exact})" if exact else ""))
    return checked, differing


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m reponet.reproduce_check",
                                description="Re-score a committed reproduction and compare (docs/reponet.md).")
    p.add_argument("out", nargs="?", default="results/reproduction", help="the reproduction's output folder")
    p.add_argument("--work", default="build/reproduction-check", help="where the splits are regenerated")
    p.add_argument("--only", nargs="+", default=None, metavar="NAME",
                   help="only these prediction folders (e.g. semi-seed1 pca-box)")
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    try:
        n, bad = check(Path(a.out), Path(a.work), a.only)
    except PosebenchError as exc:
        print(f"reproduce-check: error: {exc}", file=sys.stderr)
        return 2
    print(f"reproduce-check: {n - bad} of {n} score files reproduced from the committed "
          f"prediction CSVs (exactly, or floats within {RTOL:g} relative; {time.perf_counter() - t0:.0f} s)"
          + (f"; {bad} DIFFER" if bad else ""))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
