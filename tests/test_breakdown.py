"""The failure breakdown (``posebench.scoring.breakdown``, ``posebench score --breakdown``).

Planted failures land in their classes and bins; on random inputs the counts sum to the totals
and equal a slow per-object reference written here (one pair at a time, plain Python loops).
"""
from __future__ import annotations

import json
import math
import pickle
import subprocess
import sys

import numpy as np
import pytest

from posebench.cli import main
from posebench.errors import PosebenchError
from posebench.protocols import get_protocol
from posebench.records import BoxTable, EvalSet
from posebench.scoring import evaluate, to_json
from posebench.scoring.breakdown import (CLASSES, DISTANCE_EDGES, GT_CLASSES, IN_PLANE_EDGES,
                                         PRED_CLASSES, breakdown_of, format_breakdown_table)

from test_scoring_reference import make_results


def _rot(axis, deg):
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


UPRIGHT = np.diag([1.0, -1.0, -1.0])   # object up (y) along image up (camera -y)
SIZE = {"laptop": [0.3, 0.2, 0.3], "mug": [0.12, 0.1, 0.09], "camera": [0.12, 0.1, 0.1]}


def _table(rows, gt: bool):
    ids = [r["frame"] for r in rows]
    cats = [r["cat"] for r in rows]
    R = np.stack([r.get("R", UPRIGHT) for r in rows])
    t = np.array([r["t"] for r in rows], dtype=np.float64)
    size = np.array([r["size"] if "size" in r else SIZE[r["cat"]] for r in rows], dtype=float)
    score = None if gt else np.array([r["score"] for r in rows], dtype=np.float64)
    hv = np.array([r.get("handle", True) for r in rows]) if gt else None
    return BoxTable.from_poses(ids, cats, R, t, size, score=score, handle_visible=hv)


def _planted():
    """One frame per planted failure: ``(evalset, {frame: expected class of its GT / first
    prediction})``."""
    gts, preds, want = [], [], {}

    def case(name, cat, t, gt_R=UPRIGHT, pred=None, handle=True):
        f = f"scene_1/{len(want):04d}"
        want[f] = name
        gts.append({"frame": f, "cat": cat, "t": t, "R": gt_R, "handle": handle})
        if pred is not None:
            preds.append({"frame": f, "cat": cat, "score": 0.9, **pred})
        return f

    t0 = np.array([0.0, 0.0, 0.7])
    case("correct", "laptop", t0, pred={"t": t0 + [0.01, 0, 0]})
    case("size", "laptop", t0, pred={"t": t0, "size": [0.15, 0.1, 0.15]})
    case("rotation", "laptop", t0, pred={"t": t0, "R": UPRIGHT @ _rot("y", 40)})
    case("flip", "mug", t0, pred={"t": t0, "R": UPRIGHT @ _rot("y", 180)})
    # the same half-turn of a mug without its handle in view: symmetric, so correct
    case("correct", "mug", t0, pred={"t": t0, "R": UPRIGHT @ _rot("y", 180)}, handle=False)
    t1 = np.array([0.1, 0.0, 1.2])
    case("depth", "laptop", t1, pred={"t": t1 * (1 + 0.2 / np.linalg.norm(t1))})
    case("image_plane", "laptop", t1, pred={"t": t1 + [0.0, 0.1, 0.0]})
    case("rotation_translation", "laptop", t1,
         pred={"t": t1 + [0.0, 0.1, 0.0], "R": UPRIGHT @ _rot("x", 45)})
    case("missed", "camera", np.array([0.0, 0.0, 2.5]))
    # a duplicate: two predictions on one GT, the lower score one is the duplicate
    f = case("correct", "camera", t0, pred={"t": t0})
    preds.append({"frame": f, "cat": "camera", "score": 0.5, "t": t0 + [0.02, 0, 0]})
    # a false positive: no GT of its category in its frame; another far from any GT
    preds.append({"frame": "scene_1/0000", "cat": "mug", "score": 0.4, "t": [0.3, 0.0, 0.5]})
    preds.append({"frame": "scene_1/0001", "cat": "laptop", "score": 0.3, "t": [0.0, 0.0, 3.5]})
    # in-plane rotation: a correct laptop turned 70 degrees about the optical axis
    R70 = _rot("z", 70) @ UPRIGHT
    case("correct", "laptop", t1, gt_R=R70, pred={"t": t1, "R": R70})
    frames = list(want)
    ev = EvalSet(dataset="real275", categories=("camera", "laptop", "mug"), frames=frames,
                 gt=_table(gts, True), pred=_table(preds, False))
    return ev, want


def test_planted_failures_land_in_their_classes():
    ev, want = _planted()
    b = breakdown_of(ev, "exact")
    names = b["category_names"]
    rows = b["rows"]
    cls = [CLASSES[int(c)] for c in rows["class"].split()]
    frame = [b["frames"][int(f)] for f in rows["frame"].split()]
    cat = [names[int(c)] for c in rows["category"].split()]
    score = [float(s) for s in rows["score"].split()]
    got = {}
    for c, f, k, s in zip(cls, frame, cat, score):
        got.setdefault((f, k), []).append((-s if not math.isnan(s) else 0.0, c))
    for f, name in want.items():
        gt_cat = [k for (ff, k) in got if ff == f and any(
            c in GT_CLASSES for _, c in got[(ff, k)])]
        assert len(gt_cat) == 1, (f, got)
        first = sorted(got[(f, gt_cat[0])])[0][1]
        assert first == name, (f, name, got[(f, gt_cat[0])])
    # the duplicate, the two false positives
    assert sorted(got[("scene_1/0009", "camera")]) == [(-0.9, "correct"), (-0.5, "duplicate")]
    assert got[("scene_1/0000", "mug")] == [(-0.4, "false_positive")]
    assert ("false_positive" in [c for _, c in got[("scene_1/0001", "laptop")]])
    tot = b["categories"]["total"]
    assert tot["correct"] == 4 and tot["duplicate"] == 1 and tot["false_positive"] == 2
    assert tot["missed"] == 1 and tot["flip"] == 1 and tot["gt"] == len(want)
    assert tot["pred"] == len(ev.pred)
    # bins: the missed camera at 2.5 m, the false positive at 3.5 m; the turned laptop at 70 deg
    dist = b["by"]["distance"]
    assert dist["counts"]["missed"][dist["bins"].index("2-3m")] == 1
    assert dist["counts"]["false_positive"][dist["bins"].index(">=3m")] == 1
    ip = b["by"]["in_plane"]
    assert ip["counts"]["correct"][ip["bins"].index("60-90deg")] == 1
    assert ip["counts"]["correct"][ip["bins"].index("0-15deg")] == 3
    # the depth / image-plane split of the translation error
    dc = [float(x) for x in rows["depth_cm"].split()]
    pc = [float(x) for x in rows["plane_cm"].split()]
    i = cls.index("depth")
    assert dc[i] == pytest.approx(20.0) and pc[i] == pytest.approx(0.0, abs=1e-9)
    i = cls.index("image_plane")
    assert pc[i] > dc[i] and math.hypot(dc[i], pc[i]) == pytest.approx(10.0)
    assert b["by"]["visible_fraction"]["available"] is False
    text = format_breakdown_table(b)
    assert "flip" in text and "not available" in text


def test_a_correct_pair_is_preferred_to_a_higher_iou():
    """One prediction, two near GTs: ``b`` overlaps it more (same centre, turned 15 degrees),
    ``a`` is correct (4.5 cm off): the prediction takes ``a``, ``b`` is missed."""
    t = np.array([0.0, 0.0, 0.8])
    gts = [{"frame": "scene_1/0000", "cat": "laptop", "t": t + [0.045, 0, 0]},
           {"frame": "scene_1/0000", "cat": "laptop", "t": t, "R": UPRIGHT @ _rot("y", 15)}]
    preds = [{"frame": "scene_1/0000", "cat": "laptop", "t": t, "score": 0.9}]
    ev = EvalSet(dataset="real275", categories=("laptop",), frames=["scene_1/0000"],
                 gt=_table(gts, True), pred=_table(preds, False))
    proto = get_protocol("exact")
    v = proto.pair_values(ev.pred, ev.gt, np.array([0, 0]), np.array([0, 1]),
                          np.array(["none", "none"], dtype=object))
    assert v.iou[1] > v.iou[0] >= 0.5 and v.deg[1] > 10 and v.cm[0] <= 5   # the set-up
    b = breakdown_of(ev, proto)
    tot = b["categories"]["total"]
    assert (tot["correct"], tot["missed"], tot["rotation"]) == (1, 1, 0)


# ----- the slow reference -------------------------------------------------------------------
def _reference(ev: EvalSet, proto_name: str):
    """Per category and per bin the class counts, one object at a time (literal rules of
    docs/breakdown.md); scores are distinct, so the matching order is by score."""
    proto = get_protocol(proto_name)
    from posebench.scoring.pairs import gt_symmetry

    ev = proto.prepare_evalset(ev)
    gt, pred = ev.gt, ev.pred
    sym = gt_symmetry(gt)
    counts = {c: {k: 0 for k in CLASSES} for c in ev.categories}
    dist_bins = {k: [0] * (len(DISTANCE_EDGES) - 1) for k in CLASSES}
    ip_bins = {k: [0] * (len(IN_PLANE_EDGES) - 1) for k in CLASSES}

    def put(k, c, t, R):
        counts[c][k] += 1
        d = math.sqrt(sum(x * x for x in t))
        for j in range(len(DISTANCE_EDGES) - 1):
            if DISTANCE_EDGES[j] <= d < DISTANCE_EDGES[j + 1]:
                dist_bins[k][j] += 1
        a = abs(math.degrees(math.atan2(R[0][1], -R[1][1])))
        for j in range(len(IN_PLANE_EDGES) - 1):
            lo, hi = IN_PLANE_EDGES[j], IN_PLANE_EDGES[j + 1]
            if lo <= a < hi or (a == hi == IN_PLANE_EDGES[-1]):
                ip_bins[k][j] += 1

    for f in ev.frames:
        for c in ev.categories:
            gi = [i for i in range(len(gt)) if gt.image_id[i] == f and gt.category[i] == c]
            pi = [i for i in range(len(pred)) if pred.image_id[i] == f and pred.category[i] == c]
            pi.sort(key=lambda i: -pred.score[i])
            taken = set()
            for p in pi:
                cands, dup = [], False
                for g in gi:
                    v = proto.pair_values(pred, gt, np.array([p]), np.array([g]),
                                          sym[[g]])
                    iou, deg, cm = float(v.iou[0]), float(v.deg[0]), float(v.cm[0])
                    dist = float(np.linalg.norm(pred.t[p] - gt.t[g]))
                    if not (iou > 0 or dist < float(np.linalg.norm(gt.size[g]))):
                        continue
                    if g in taken:
                        dup = True
                        continue
                    ok = iou >= 0.5 and deg <= 10 and cm <= 5
                    cands.append(((not ok, -iou, cm), g, iou, deg, cm))
                if not cands:
                    put("duplicate" if dup else "false_positive", c, pred.t[p], pred.R[p])
                    continue
                _, g, iou, deg, cm = min(cands)
                taken.add(g)
                rot_ok, tr_ok = deg <= 10, cm <= 5
                if rot_ok and tr_ok:
                    k = "correct" if iou >= 0.5 else "size"
                elif tr_ok:
                    k = "flip" if deg >= 150 else "rotation"
                elif rot_ok:
                    d = pred.t[p] - gt.t[g]
                    ray = gt.t[g] / np.linalg.norm(gt.t[g])
                    along = float(d @ ray)
                    across = float(np.linalg.norm(d - along * ray))
                    k = "depth" if abs(along) >= across else "image_plane"
                else:
                    k = "rotation_translation"
                put(k, c, gt.t[g], gt.R[g])
            for g in gi:
                if g not in taken:
                    put("missed", c, gt.t[g], gt.R[g])
    return counts, dist_bins, ip_bins


def _random_evalset(seed: int, n_frames: int = 12):
    rng = np.random.default_rng(seed)
    cats = ("bottle", "bowl", "camera", "laptop", "mug")
    frames = [f"scene_{1 + i // 6}/{i % 6:04d}" for i in range(n_frames)]
    gts, preds = [], []
    for f in frames:
        for _ in range(rng.integers(0, 4)):
            c = cats[rng.integers(len(cats))]
            t = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(0.3, 2.5)])
            q = rng.normal(size=4)
            q /= np.linalg.norm(q)
            w, x, y, z = q
            R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                          [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                          [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
            size = rng.uniform(0.08, 0.3, 3)
            gts.append({"frame": f, "cat": c, "t": t, "R": R, "size": size,
                        "handle": bool(rng.integers(2))})
            for _ in range(rng.integers(0, 3)):
                kind = rng.integers(5)
                dt = rng.normal(scale=[0.01, 0.03, 0.08, 0.02, 0.3][kind], size=3)
                ang = [2, 8, 30, 178, 90, rng.uniform(120, 180)][rng.integers(6)]
                Rp = R @ _rot("xyz"[rng.integers(3)], ang + rng.normal(scale=2.0))
                preds.append({"frame": f, "cat": c, "t": t + dt, "R": Rp,
                              "size": size * rng.uniform(0.6, 1.4, 3),
                              "score": float(rng.uniform())})
        for _ in range(rng.integers(0, 2)):   # background false positives
            preds.append({"frame": f, "cat": cats[rng.integers(len(cats))],
                          "t": [rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0.2, 4)],
                          "size": [0.1, 0.1, 0.1], "score": float(rng.uniform())})
    return EvalSet(dataset="real275", categories=cats, frames=frames, gt=_table(gts, True),
                   pred=_table(preds, False))


@pytest.mark.parametrize("seed,protocol", [(1, "exact"), (2, "exact"), (3, "nocs-fixed")])
def test_counts_equal_slow_reference_and_sum_to_totals(seed, protocol):
    ev = _random_evalset(seed)
    b = breakdown_of(ev, protocol)
    counts, dist_bins, ip_bins = _reference(ev, protocol)
    seen = set()
    for c in ev.categories:
        got = b["categories"][c]
        assert {k: got[k] for k in CLASSES} == counts[c], c
        assert got["gt"] == sum(got[k] for k in GT_CLASSES)
        assert got["pred"] == sum(got[k] for k in PRED_CLASSES)
        seen |= {k for k in CLASSES if got[k]}
    assert len(seen) >= 6, seen            # the random input exercises most classes
    assert b["by"]["distance"]["counts"] == dist_bins
    assert b["by"]["in_plane"]["counts"] == ip_bins
    # the totals are the evaluation's own GT and prediction counts
    rep = to_json(evaluate(ev, protocol))
    assert b["categories"]["total"]["gt"] == rep["counts"]["gt"]["total"]
    assert b["categories"]["total"]["pred"] == rep["counts"]["pred"]["total"]
    for var in ("distance", "in_plane"):
        per_bin = b["by"][var]["counts"]
        for k in CLASSES:
            assert sum(per_bin[k]) + b["by"][var]["unknown"][k] == \
                b["categories"]["total"][k]


def test_visible_fractions_are_binned_and_checked():
    ev, want = _planted()
    vis = np.linspace(0.05, 1.0, len(ev.gt))
    b = breakdown_of(ev, "exact", visible=vis)
    v = b["by"]["visible_fraction"]
    assert v["available"] is True
    gt_total = sum(v["counts"][k][j] for k in GT_CLASSES for j in range(len(v["bins"])))
    assert gt_total == len(ev.gt)
    assert len(ev.gt) == 11   # the missed camera is GT row 8: 0.05 + 8 * 0.095 = 0.81
    assert v["counts"]["missed"][v["bins"].index("0.75-0.9")] == 1
    # predictions without a GT have no visible fraction
    assert v["unknown"]["false_positive"] == 2 and v["unknown"]["duplicate"] == 1
    with pytest.raises(PosebenchError, match="visible fraction"):
        breakdown_of(ev, "exact", visible=np.full(len(ev.gt), 1.5))
    with pytest.raises(PosebenchError, match="visible fractions for"):
        breakdown_of(ev, "exact", visible=np.ones(3))


def test_a_dataset_gives_its_visible_fractions(monkeypatch, tmp_path):
    """A dataset object with ``visible_fractions(data_root, gt)`` fills the block."""
    from posebench.datasets.registry import find_dataset

    ev, _ = _planted()
    calls = []

    def visible_fractions(data_root, gt):
        calls.append((data_root, len(gt)))
        return np.full(len(gt), 0.3)

    monkeypatch.setattr(find_dataset(ev.dataset), "visible_fractions", visible_fractions,
                        raising=False)
    assert breakdown_of(ev, "exact")["by"]["visible_fraction"]["available"] is False
    v = breakdown_of(ev, "exact", data_root=tmp_path)["by"]["visible_fraction"]
    assert calls == [(tmp_path, len(ev.gt))]
    j = v["bins"].index("0.25-0.5")
    assert sum(v["counts"][k][j] for k in GT_CLASSES) == len(ev.gt)


# ----- the command ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    d = tmp_path_factory.mktemp("real275")
    outs = tmp_path_factory.mktemp("scores")
    for i, r in enumerate(make_results(808, n_images=10, max_objects=4)):
        with open(d / f"results_test_scene_{1 + i // 5}_{i % 5:04d}.pkl", "wb") as fh:
            pickle.dump(r, fh, protocol=2)
    out = outs / "score.json"
    assert main(["score", str(d), "--dataset", "real275", "--format", "nocs-pkl", "--jobs",
                 "1", "--quiet", "--breakdown", "--out", str(out)]) == 0
    plain = outs / "plain.json"
    assert main(["score", str(d), "--dataset", "real275", "--format", "nocs-pkl", "--jobs",
                 "1", "--quiet", "--out", str(plain)]) == 0
    return d, out, plain


def test_score_breakdown_block_matches_the_report(scored, capsys):
    d, out, plain = scored
    rep = json.loads(out.read_text())
    ref = json.loads(plain.read_text())
    assert "breakdown" not in ref
    assert {k: v for k, v in rep.items() if k != "breakdown"} == ref  # nothing else changes
    b = rep["breakdown"]
    assert b["categories"]["total"]["gt"] == rep["counts"]["gt"]["total"]
    assert b["categories"]["total"]["pred"] == rep["counts"]["pred"]["total"]
    # the rows' predictions are the records' (same index, same score)
    pi = [int(x) for x in b["rows"]["pred"].split()]
    bs = b["rows"]["score"].split()
    rs = rep["records"]["pred"]["score"].split()
    assert sorted(p for p in pi if p >= 0) == list(range(len(rs)))
    assert all(bs[j] == rs[p] for j, p in enumerate(pi) if p >= 0)
    capsys.readouterr()
    assert main(["score", str(d), "--dataset", "real275", "--format", "nocs-pkl", "--jobs",
                 "1", "--breakdown"]) == 0
    text = capsys.readouterr().out
    assert "Failure breakdown" in text and "in_plane" in text


def test_score_breakdown_reuses_the_runs_pair_values(scored, monkeypatch):
    """``score --breakdown`` computes the pair values once (the evaluation keeps them) and its
    block equals a breakdown computed on its own."""
    import posebench.scoring.engine as engine
    from posebench.scorer import score_predictions

    d, out, _ = scored
    calls = []
    real = engine.find_pairs

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(engine, "find_pairs", counting)
    proto = json.loads(out.read_text())["protocol"]
    res = score_predictions(d, dataset="real275", fmt="nocs-pkl", protocol=proto, jobs=1,
                            breakdown=True)
    assert len(calls) == 1
    want = json.loads(out.read_text())["breakdown"]
    assert json.loads(json.dumps(res.report["breakdown"])) == want
    alone = breakdown_of(res.evalset, res.protocol)
    assert json.loads(json.dumps(alone)) == want
    assert len(calls) == 2          # the separate call computed its own


def test_plot_breakdown(scored, tmp_path, capsys):
    d, out, plain = scored
    figs = tmp_path / "figs"
    assert main(["plot", str(out), "--breakdown", "--out", str(figs), "--formats", "png"]) == 0
    names = sorted(p.name for p in figs.iterdir())
    assert names == ["breakdown-category.png", "breakdown-distance.png",
                     "breakdown-in-plane.png"]
    code = main(["plot", str(plain), "--breakdown", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code != 0 and "no breakdown block" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    code = main(["plot", str(out), "--breakdown", "--ci", "--out", str(tmp_path / "y")])
    err = capsys.readouterr().err
    assert code != 0 and "without --ci" in err and not (tmp_path / "y").exists()


def test_breakdown_modules_import_no_pandas_nor_matplotlib():
    code = ("import sys, posebench.scoring.breakdown, posebench.dataframes, posebench.scorer; "
            "bad = [m for m in ('pandas', 'matplotlib') if m in sys.modules]; "
            "assert not bad, bad")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
