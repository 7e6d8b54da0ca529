"""Boards for the site tests, made the way a user makes them: small score files (derived from
tests/data/tables/scores, numbers invented) recorded with ``posebench leaderboard add``."""
from __future__ import annotations

import copy
import json
from pathlib import Path

from posebench.cli import main

SCORES = Path(__file__).resolve().parent / "data" / "tables" / "scores"
HOSTILE = '<script>window.__xss=1</script><img src=x onerror="window.__xss=2">"\'&'

#: Mean values of the ``sorting`` methods, chosen so that text order differs from numeric order
#: (9.5 < 10.25 < 100.0 but "10.25" < "100.0" < "9.5") and with a missing value.
SORT_IOU75 = {"alpha": 9.5, "bravo": 10.25, "charlie": 100.0, "delta": None, "echo": 2.0}


def _write(path: Path, data: dict) -> Path:
    path.write_text(json.dumps(data, indent=1), encoding="utf-8")
    return path


def make_breakdown(seed: int = 0) -> dict:
    """A ``breakdown`` block as ``posebench score --breakdown`` writes it (its counting code,
    :mod:`posebench.scoring.breakdown`), from seeded random classes of 90 rows over three
    categories (every class present, so that a wrong column shows); no visible fractions."""
    import numpy as np

    from posebench.scoring import breakdown as bd

    rng = np.random.default_rng(seed)
    cls = np.concatenate([np.arange(len(bd.CLASSES)), rng.integers(0, len(bd.CLASSES), 80)])
    cat = rng.integers(0, 3, len(cls))
    dist = rng.uniform(0.2, 3.5, len(cls))
    dist[:3] = np.nan   # rows of no bin: the figure's "unknown" bar
    inplane = rng.uniform(0, 180, len(cls))
    names = ["bottle", "mug", "laptop"]
    cats = {n: bd._counts(cls[cat == i]) for i, n in enumerate(names)}
    cats["total"] = bd._counts(cls)
    return {"version": bd.BREAKDOWN_VERSION, "protocol": "exact",
            "thresholds": {"iou": bd.IOU, "degree": bd.DEGREE, "cm": bd.CM,
                           "flip_degree": bd.FLIP_DEGREE},
            "classes": {"gt": list(bd.GT_CLASSES), "pred": list(bd.PRED_CLASSES),
                        "codes": list(bd.CLASSES)},
            "categories": cats,
            "by": {"distance": bd._binned(cls, dist, bd.DISTANCE_EDGES, "m", "distance"),
                   "in_plane": bd._binned(cls, inplane, bd.IN_PLANE_EDGES, "deg", "in-plane"),
                   "visible_fraction": {"available": False, "reason": bd.NO_VISIBILITY}},
            "category_names": names, "frames": [], "rows": {}}


#: The method whose score file carries a breakdown block, and the one whose block is broken.
WITH_BREAKDOWN, BROKEN_BREAKDOWN = "alpha", "charlie"


def make_scores(folder: Path) -> dict:
    """Write the score files; returns ``{name: path}``."""
    folder.mkdir(parents=True, exist_ok=True)
    base = json.loads((SCORES / "wild6d-exact-reponet.json").read_text(encoding="utf-8"))
    out = {}
    for i, (name, v) in enumerate(SORT_IOU75.items()):
        d = copy.deepcopy(base)
        d["meta"] = {"method": name, "venue": "Test 2026", "code": "https://example.org/" + name,
                     "notes": f"note of {name}"}
        d["method"] = name
        d["metrics"]["mean"]["iou75"] = v
        d["metrics"]["mean"]["iou50"] = 50.0 + i  # distinct
        if name == "bravo":
            d["metrics"]["mean"]["5deg5cm"] = 23.04  # shown 23.0, exact value kept in data-sort
            d["ci"] = {"metrics": {"mean": {"5deg5cm": [20.5, 25.75]},
                                   "bottle": {"5deg5cm": [28.0, 34.0]}},
                       "level": 0.95, "resamples": 1000, "seed": 0,
                       "method": "percentile bootstrap", "unit": "video", "units": 10,
                       "stratified": True}
            d["time"] = {"median": 0.0421, "total": 4.3, "frames": 100}
            d["summaries"] = {"bottle": {"matched": 20, "median_deg": 3.25},
                              "mean": {"matched": 100, "median_deg": 4.5}}
        if name == "charlie":
            d["time"] = {"median": 1.5, "total": 150.0, "frames": 100}
        if name == WITH_BREAKDOWN:
            d["breakdown"] = make_breakdown()
        if name == BROKEN_BREAKDOWN:
            d["breakdown"] = {"categories": {"mug": {"gt": "eight", "pred": 8}}, "by": {}}
        out[name] = _write(folder / f"{name}.json", d)
    hostile = copy.deepcopy(base)
    hostile["meta"] = {"method": HOSTILE, "venue": "<b>venue</b>", "code": "javascript:alert(1)",
                       "notes": "</dd><script>window.__xss=3</script>"}
    hostile["method"] = HOSTILE
    out["hostile"] = _write(folder / "hostile.json", hostile)
    out["fixed"] = SCORES / "wild6d-nocs-fixed-reponet.json"
    return out


def make_boards(root: Path) -> tuple[Path, dict]:
    """``root/boards`` with ``wild6d-exact.json`` (the five sorting methods and the hostile one;
    their score files next to the board under ``scores/``) and ``wild6d-nocs-fixed.json``."""
    boards = root / "boards"
    files = make_scores(boards / "scores")
    exact = [files[n] for n in (*SORT_IOU75, "hostile")]
    for group in (exact, [files["fixed"]]):
        code = main(["leaderboard", "add", *map(str, group), "--boards-dir", str(boards),
                     "--date", "2026-01-02"])
        assert code == 0
    return boards, files
