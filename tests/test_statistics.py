"""posebench.statistics: records in score files, bootstrap intervals, paired comparison.

Known answers: a resample scored from scratch by the engine (units duplicated as often as
drawn) equals the vectorised resample; identical files compare to 0 with interval [0, 0]; a
strictly better method has an interval above 0 and P(B <= A) = 0; two methods that differ only
by noise of the same distribution get intervals that cover 0 about as often as a 95 % interval
should; summaries of constructed predictions equal their closed forms.
"""
from __future__ import annotations

import copy
import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from posebench import statistics as st
from posebench.records import BoxTable, EvalSet
from posebench.scoring import dumps, evaluate, score

CATS = ("bottle", "bowl", "camera", "laptop", "mug")
SIZE = {"bottle": (0.08, 0.2, 0.08), "bowl": (0.16, 0.07, 0.16), "camera": (0.12, 0.09, 0.1),
        "laptop": (0.3, 0.2, 0.25), "mug": (0.12, 0.1, 0.09)}


def _gt(n_videos=4, n_frames=10, seed=0):
    rng = np.random.default_rng(seed)
    ids, cats, R, t, s = [], [], [], [], []
    for cat in CATS:
        for v in range(n_videos):
            R0 = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
            t0 = rng.uniform([-0.1, -0.1, 0.5], [0.1, 0.1, 0.9])
            for f in range(n_frames):
                ids.append(f"{cat}/{v:04d}/1/{f}")
                cats.append(cat)
                R.append(R0)
                t.append(t0 + [0.003 * f, 0, 0])
                s.append(SIZE[cat])
    return BoxTable.from_poses(ids, cats, np.array(R), np.array(t), np.array(s))


def _noisy(gt, seed, deg=8.0, cm=3.0, video_effect=True, score_noise=True):
    """Predictions: the GT turned by up to ``deg``, shifted by up to ``cm``; each video gets a
    random difficulty (so that videos differ, as real ones do)."""
    rng = np.random.default_rng(seed)
    n = len(gt)
    vid = np.array(["/".join(i.split("/")[:3]) for i in gt.image_id])
    uv, inv = np.unique(vid, return_inverse=True)
    hard = rng.uniform(0.3, 1.7, len(uv))[inv] if video_effect else np.ones(n)
    ang = np.radians(rng.uniform(0, deg, n) * hard)
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    dR = Rotation.from_rotvec(axis * ang[:, None]).as_matrix()
    R = dR @ gt.R
    d = rng.normal(size=(n, 3))
    d *= (rng.uniform(0, cm, n) * hard / 100 / np.linalg.norm(d, axis=1))[:, None]
    size = gt.size * rng.uniform(0.85, 1.15, (n, 3))
    sc = rng.uniform(0, 1, n) if score_noise else np.ones(n)
    return BoxTable.from_poses(gt.image_id, gt.category, R, gt.t + d, size, score=sc)


def _set(gt, pred, dataset="wild6d"):
    frames = sorted(set(gt.image_id.tolist()))
    return EvalSet(dataset, CATS, frames, gt, pred)


@pytest.fixture(scope="module")
def gt():
    return _gt()


def _report(gt, pred, protocol="exact"):
    return json.loads(dumps(score(_set(gt, pred), protocol, per_video=False)))


# ----- records ------------------------------------------------------------------------------
@pytest.mark.parametrize("protocol", ["exact", "nocs-fixed"])
def test_records_reproduce_the_report(gt, protocol):
    rep = _report(gt, _noisy(gt, 1), protocol)
    rec = st.Records(rep)
    assert rec.unit_kind == "video" and len(rec.units) == 5 * 4 and rec.unit_category is not None
    one = st.resampled_ap(rec, np.ones((1, len(rec.units))))
    tol = 1e-9 if protocol == "exact" else 1e-5  # the legacy AP's float32 recall
    for c, cat in enumerate(CATS):
        for k in st.HEADLINE_KEYS:
            assert one[k][0, c] * 100 == pytest.approx(rep["metrics"][cat][k], abs=tol)
            # the outcome bits are the true positives: their share is the accuracy
            pred = rec.p_cat == c
            if st.HEADLINE[k][0] == "pose" and rep["records"]["pose_gated"]:
                pred &= rec.rank_pose >= 0
            acc = ((rec.outcome[pred] >> st.OUTCOME_BITS[k]) & 1).mean() * 100
            assert acc == pytest.approx(rep["accuracy"][cat][k], abs=1e-9)
    assert rep["records"]["gt"]["count"].split() == ["1"] * len(gt)


def _duplicated(gt, pred, weights, units):
    """The EvalSet in which unit ``u`` appears ``weights[u]`` times (copies renamed)."""
    keep_g, keep_p = [], []
    for table, out in ((gt, keep_g), (pred, keep_p)):
        vid = ["/".join(i.split("/")[:3]) for i in table.image_id]
        for u, w in zip(units, weights):
            rows = [i for i, v in enumerate(vid) if v == u]
            for j in range(int(w)):
                out.append((rows, j))

    def build(table, spec):
        parts, ids = [], []
        for rows, j in spec:
            parts.extend(rows)
            for r in rows:
                cat, obj, seq, fr = table.image_id[r].split("/")
                ids.append(f"{cat}/{obj}/{seq}c{j}/{fr}")
        t = table.take(np.array(parts, dtype=np.int64))
        t.image_id = np.array(ids, dtype=object)
        return t

    g, p = build(gt, keep_g), build(pred, keep_p)
    return EvalSet("wild6d", CATS, sorted(set(g.image_id.tolist())), g, p)


@pytest.mark.parametrize("protocol", ["exact", "nocs-fixed"])
def test_a_resample_equals_scoring_the_duplicated_dataset(gt, protocol):
    pred = _noisy(gt, 2)
    rep = _report(gt, pred, protocol)
    rec = st.Records(rep)
    W = st.bootstrap_weights(rec, 3, seed=7)
    aps = st.resampled_ap(rec, W)
    tol = 1e-9 if protocol == "exact" else 1e-5
    for b in range(3):
        ev = evaluate(_duplicated(gt, pred, W[b], rec.units), protocol, per_video=False)
        want = score(_duplicated(gt, pred, W[b], rec.units), protocol, per_video=False)
        for c, cat in enumerate(CATS):
            for k in st.HEADLINE_KEYS:
                assert aps[k][b, c] * 100 == pytest.approx(want["metrics"][cat][k], abs=tol)
        assert ev.counts["gt"]["total"] == int(W[b].sum()) * 10


def test_weights_are_seeded_and_stratified(gt):
    rec = st.Records(_report(gt, _noisy(gt, 1)))
    a = st.bootstrap_weights(rec, 50, seed=3)
    assert np.array_equal(a, st.bootstrap_weights(rec, 50, seed=3))
    assert not np.array_equal(a, st.bootstrap_weights(rec, 50, seed=4))
    strata = rec.unit_category
    for c in range(len(CATS)):
        assert (a[:, strata == c].sum(axis=1) == 4).all()  # 4 videos drawn per category


def test_scene_units_are_not_stratified():
    # REAL275-style: every scene holds several categories
    rng = np.random.default_rng(0)
    ids, cats, R, t, s = [], [], [], [], []
    for sc in range(1, 5):
        for f in range(6):
            for k, cat in enumerate(("bottle", "laptop")):
                ids.append(f"scene_{sc}/{f:04d}")
                cats.append(cat)
                R.append(np.eye(3))
                t.append([0.3 * k, 0, 0.8 + 0.01 * f])
                s.append(SIZE[cat])
    g = BoxTable.from_poses(ids, cats, np.array(R), np.array(t), np.array(s))
    p = BoxTable.from_poses(ids, cats, np.array(R), g.t + rng.normal(0, 0.01, g.t.shape),
                            g.size, score=rng.uniform(size=len(g)))
    es = EvalSet("real275", ("bottle", "laptop"), sorted(set(ids)), g, p)
    rep = json.loads(dumps(score(es, "nocs")))
    assert rep["records"]["unit"] == "scene" and rep["records"]["units"] == [
        "scene_1", "scene_2", "scene_3", "scene_4"]
    ci = st.bootstrap_ci(rep, n_resamples=200, seed=1)
    assert ci["stratified"] is False and ci["unit"] == "scene" and ci["units"] == 4


# ----- confidence intervals -----------------------------------------------------------------
def test_ci_block(gt):
    rep = _report(gt, _noisy(gt, 1))
    ci = st.bootstrap_ci(rep, n_resamples=300, seed=0)
    assert ci["resamples"] == 300 and ci["seed"] == 0 and ci["level"] == 0.95
    assert ci == st.bootstrap_ci(rep, n_resamples=300, seed=0)
    inside = total = 0
    for cat in list(CATS) + ["mean"]:
        for k in st.HEADLINE_KEYS:
            lo, hi = ci["metrics"][cat][k]
            assert lo <= hi
            total += 1
            inside += lo - 1e-9 <= rep["metrics"][cat][k] <= hi + 1e-9
    assert inside >= 0.9 * total


def test_perfect_predictions_have_a_zero_width_interval(gt):
    rep = _report(gt, BoxTable.from_poses(gt.image_id, gt.category, gt.R, gt.t, gt.size))
    ci = st.bootstrap_ci(rep, n_resamples=100)
    for k in st.HEADLINE_KEYS:
        assert ci["metrics"]["mean"][k] == pytest.approx([100.0, 100.0])


# ----- paired comparison --------------------------------------------------------------------
def test_compare_with_itself_is_zero(gt):
    rep = _report(gt, _noisy(gt, 1))
    res = st.compare(rep, copy.deepcopy(rep), n_resamples=200, seed=5)
    for cat in list(CATS) + ["mean"]:
        for k in st.HEADLINE_KEYS:
            v = res["metrics"][cat][k]
            assert v["difference"] == 0 and v["ci95"] == [0.0, 0.0]
            assert v["p_b_not_better"] == 1.0
            assert v["a"] == v["b"] == rep["metrics"][cat][k]


def test_a_strictly_better_method(gt):
    a = _report(gt, _noisy(gt, 1, deg=14, cm=6))
    b = _report(gt, _noisy(gt, 1, deg=2, cm=0.8))  # same draws, a quarter of the error
    res = st.compare(a, b, n_resamples=300, seed=0)
    for k in ("iou75", "5deg2cm", "5deg5cm", "10deg2cm", "10deg5cm"):
        v = res["metrics"]["mean"][k]
        assert v["difference"] > 5
        assert v["ci95"][0] > 0 and v["p_b_not_better"] == 0.0


def test_pure_noise_covers_zero():
    """Twelve pairs of methods with noise of the same distribution: the 95 % interval of the
    mean 5deg2cm difference covers 0 in most of them, and P(B <= A) is not stuck at 0 or 1."""
    g = _gt(n_videos=6, n_frames=8, seed=11)
    covered, ps = 0, []
    for i in range(12):
        a = _report(g, _noisy(g, 100 + 2 * i, video_effect=False))
        b = _report(g, _noisy(g, 101 + 2 * i, video_effect=False))
        v = st.compare(a, b, metrics=("5deg2cm",), n_resamples=300, seed=i)["metrics"]["mean"]
        v = v["5deg2cm"]
        assert v["difference"] != 0
        covered += v["ci95"][0] <= 0 <= v["ci95"][1]
        ps.append(v["p_b_not_better"])
    assert covered >= 9
    assert 0.1 < np.mean(ps) < 0.9


def test_compare_refuses_different_settings(gt):
    a = _report(gt, _noisy(gt, 1))
    b = copy.deepcopy(a)
    b["protocol"] = "nocs"
    with pytest.raises(st.StatisticsError, match="protocol"):
        st.compare(a, b)
    b = copy.deepcopy(a)
    b["dataset"] = "synth"
    with pytest.raises(st.StatisticsError, match="dataset"):
        st.compare(a, b)
    other = _gt(seed=99)  # other GT boxes on the same frames
    with pytest.raises(st.StatisticsError, match=r"ground truth \(GT boxes differ; A: \d+ frames"):
        st.compare(a, _report(other, _noisy(other, 1)))
    with pytest.raises(st.StatisticsError, match="unknown metric"):
        st.compare(a, a, metrics=("iou51",))
    no = copy.deepcopy(a)
    del no["records"]
    with pytest.raises(st.StatisticsError, match="records"):
        st.compare(a, no)


def test_compare_refuses_files_of_another_fingerprint_version(gt):
    """A file written before the canonical fingerprints (no ``fingerprint_version``: version 1)
    is not compared with a version-2 file, even when its hashes happen to be copied over; the
    message names both versions and which file to re-score."""
    a = _report(gt, _noisy(gt, 1))
    assert a["records"]["fingerprint_version"] == 2
    old = copy.deepcopy(a)
    del old["records"]["fingerprint_version"]
    with pytest.raises(st.StatisticsError, match=r"different versions \(A: 1, B: 2\).*score A's"):
        st.compare(old, a)
    with pytest.raises(st.StatisticsError, match=r"\(A: 2, B: 1\).*score B's"):
        st.compare(a, old)
    st.compare(old, copy.deepcopy(old), n_resamples=10)   # two old files: their own hashes decide
    frames = copy.deepcopy(a)
    frames["records"]["frames_sha256"] = "sha256:" + "0" * 64
    with pytest.raises(st.StatisticsError, match=r"\(evaluation frames differ;"):
        st.compare(a, frames)


# ----- summaries ----------------------------------------------------------------------------
def test_summaries_closed_form(gt):
    # every prediction 2.75 cm to the side (x), same size, identity rotations: the exact IoU of
    # two such boxes is (w - d) / (w + d) with w the x extent; the translation error is 2.75 cm
    d = 0.0275
    g = BoxTable.from_poses(gt.image_id, gt.category, np.tile(np.eye(3), (len(gt), 1, 1)), gt.t,
                            gt.size)
    p = BoxTable.from_poses(g.image_id, g.category, g.R, g.t + [d, 0, 0], g.size)
    rep = json.loads(dumps(score(_set(g, p), "exact", per_video=False)))
    for cat in CATS:
        s = rep["summaries"][cat]
        w = SIZE[cat][0]
        assert s["matched"] == 40
        assert s["mean_iou"] == pytest.approx(100 * (w - d) / (w + d), abs=1e-9)
        assert s["mean_cm"] == pytest.approx(2.75) and s["median_cm"] == pytest.approx(2.75)
        assert s["mean_deg"] == pytest.approx(0.0, abs=1e-9)
        # accuracy vs cm on the grid 0, 0.5, .., 10: 0 up to 2.5, 1 from 3.0 on; trapezoids:
        # 0.25 + 7 over a range of 10
        assert s["auc_cm"] == pytest.approx(100 * 7.25 / 10)
        assert s["auc_deg"] == pytest.approx(100.0)
    perfect = json.loads(dumps(score(_set(g, g), "exact", per_video=False)))
    # (at the IoU-1.0 threshold a float IoU of identical boxes may fall short of 1: half a step)
    assert perfect["summaries"]["mean"]["auc_iou"] == pytest.approx(100.0, abs=0.5)
    assert perfect["summaries"]["mean"]["mean_iou"] == pytest.approx(100.0)


def test_report_size_stays_small(gt):
    rep = score(_set(gt, _noisy(gt, 1)), "nocs", per_video=False)
    per_pred = len(json.dumps(rep["records"])) / len(gt)
    # bytes per prediction, curve runs included (REAL275-sized input: 0.58 MB of records for
    # 9887 predictions; the whole score file 1.1-1.6 MB, well under 5 MB)
    assert per_pred < 80


# ----- CLI ----------------------------------------------------------------------------------
def test_cli_compare(gt, tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(dumps(_report(gt, _noisy(gt, 1, deg=14, cm=6))))
    b.write_text(dumps(_report(gt, _noisy(gt, 1, deg=2, cm=0.8))))
    out = tmp_path / "c.json"
    r = subprocess.run([sys.executable, "-m", "posebench", "compare", str(a), str(b),
                        "--metrics", "iou50,10deg5cm", "--resamples", "200", "--seed", "3",
                        "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "paired bootstrap" in r.stdout and "200 resamples" in r.stdout
    res = json.loads(out.read_text())
    assert set(res["metrics"]) == set(CATS) | {"mean"}
    v = res["metrics"]["mean"]["10deg5cm"]
    assert set(v) == {"a", "b", "difference", "ci95", "p_b_not_better", "degenerate"}
    assert res["resamples"] == 200 and res["seed"] == 3
    bad = tmp_path / "bad.json"
    d = json.loads(b.read_text())
    d["protocol"] = "nocs"
    bad.write_text(json.dumps(d))
    r = subprocess.run([sys.executable, "-m", "posebench", "compare", str(a), str(bad)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    assert r.stderr.startswith("posebench: error:") and len(r.stderr.strip().splitlines()) == 1
    r = subprocess.run([sys.executable, "-m", "posebench", "compare", str(a), str(b),
                        "--resamples", "0"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "resamples" in r.stderr


def test_cli_score_ci_and_table_ci(tmp_path):
    """score --ci on the Wild6D fixture; table --ci and the summary columns from score files."""
    import _wild6d_official_fixture as fx  # tests/ is on sys.path under pytest

    from posebench.cli import main

    root = fx.write_test_set(tmp_path / "test_set")
    fx.write_predictions_csv(tmp_path / "a" / "p.csv", "one")
    fx.write_predictions_csv(tmp_path / "b" / "p.csv", "extras")
    r = subprocess.run([sys.executable, "-m", "posebench", "score", str(tmp_path / "a"),
                        "--dataset", "wild6d", "--data-root", str(root), "--ci", "--resamples",
                        "150", "--seed", "2", "--out", str(tmp_path / "a.json")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "bootstrap intervals of the AP (150 resamples of 11 videos, stratified" in r.stdout
    a = json.loads((tmp_path / "a.json").read_text())
    assert a["ci"]["resamples"] == 150 and a["ci"]["seed"] == 2 and a["ci"]["unit"] == "video"
    assert a["ci"] == st.bootstrap_ci(a, n_resamples=150, seed=2)
    assert main(["score", str(tmp_path / "b"), "--dataset", "wild6d", "--data-root", str(root),
                 "--quiet", "--out", str(tmp_path / "b.json")]) == 0
    out = tmp_path / "t.md"
    assert main(["table", str(tmp_path / "a.json"), str(tmp_path / "b.json"), "--name", "one",
                 "--name", "extras", "--ci", "--resamples", "100", "--columns",
                 "iou50,median_deg,mean_iou", "--out", str(out)]) == 0
    text = out.read_text()
    b = json.loads((tmp_path / "b.json").read_text())
    ci_b = st.bootstrap_ci(b, n_resamples=100, seed=0)["metrics"]["mean"]["iou50"]
    assert f"{b['metrics']['mean']['iou50']:.1f} [{ci_b[0]:.1f}, {ci_b[1]:.1f}]" in text
    med = {n: r["summaries"]["mean"]["median_deg"] for n, r in (("one", a), ("extras", b))}
    best = min(med, key=med.get)  # errors: lower is better
    line = next(ln for ln in text.splitlines() if ln.startswith(f"| {best} "))
    assert f"**{med[best]:.1f}**" in line


@pytest.mark.parametrize("protocol", ["exact", "nocs"])
def test_curve_records_reproduce_the_curves(gt, protocol):
    rep = _report(gt, _noisy(gt, 3), protocol)
    rec = st.Records(rep)
    one = st.curve_bands(rep, weights=np.ones((1, len(rec.units)), dtype=np.int64))
    tol = 1e-9 if protocol == "exact" else 1e-5
    for fam in ("iou", "degree", "cm"):
        for cat in list(CATS) + ["mean"]:
            lo, hi = one[fam][cat]
            want = rep["curves"]["ap"][fam][cat]
            assert lo == pytest.approx(want, abs=tol) and hi == pytest.approx(want, abs=tol)
    b = st.curve_bands(rep, n_resamples=50, seed=1)
    lo, hi = b["iou"]["mean"]
    assert all(x <= y + 1e-12 for x, y in zip(lo, hi))


def test_rle_round_trip():
    rng = np.random.default_rng(0)
    tp = rng.uniform(size=(37, 200)) < 0.4
    tp[:, :5] = False
    tp[:, 5:10] = True
    from posebench.scoring.records import _rle

    assert np.array_equal(st._unrle(_rle(tp), 37, 200), tp)
    assert _rle(np.zeros((3, 0), dtype=bool)) == ""


def test_cli_plot_bands(gt, tmp_path):
    from PIL import Image

    from posebench.cli import main

    a = tmp_path / "a.json"
    a.write_text(dumps(_report(gt, _noisy(gt, 1))))
    out = tmp_path / "figs"
    assert main(["plot", str(a), "--ci", "--resamples", "40", "--out", str(out),
                 "--formats", "png"]) == 0
    img = np.asarray(Image.open(out / "ap-overview-mean.png").convert("RGB")).astype(int)
    # the band: the first colour (#0072B2) at alpha 0.2 over white is about (204, 227, 240)
    band = (np.abs(img - [204, 227, 240]).sum(axis=2) < 12).sum()
    assert main(["plot", str(a), "--out", str(tmp_path / "plain"), "--formats", "png"]) == 0
    img = np.asarray(Image.open(tmp_path / "plain" / "ap-overview-mean.png").convert("RGB")).astype(int)
    plain = (np.abs(img - [204, 227, 240]).sum(axis=2) < 12).sum()  # line antialiasing only
    assert band > 4 * plain + 300, (band, plain)


def test_floating_point_noise_is_a_tie_not_a_win():
    """A difference of 2e-14 points (the same AP summed in another order) is 0, P(B <= A) is 1
    (a tie counts as not better), and a bootstrap whose resamples all agree says so."""
    noise = np.full(200, 2e-16)                      # fractions: 2e-14 points
    cell = st.paired_cell(62.22222222222222, 62.22222222222224, noise)
    assert cell["difference"] == 0.0 and cell["ci95"] == [0.0, 0.0]
    assert cell["p_b_not_better"] == 1.0 and cell["degenerate"] is True
    real = st.paired_cell(60.0, 61.0, np.linspace(-0.01, 0.03, 200))
    assert real["difference"] == pytest.approx(1.0) and real["degenerate"] is False
    assert real["p_b_not_better"] == pytest.approx(np.mean(np.linspace(-0.01, 0.03, 200) <= 0))
    constant = st.paired_cell(60.0, 65.0, np.full(50, 0.05))        # one unit per stratum
    assert constant["degenerate"] is True and constant["p_b_not_better"] == 0.0


def test_degenerate_comparison_is_printed_as_such(gt):
    rep = _report(gt, _noisy(gt, 1))
    other = copy.deepcopy(rep)
    other["metrics"]["mean"]["iou75"] += 2e-14
    res = st.compare(rep, other, metrics=("iou75",), n_resamples=50)
    cell = res["metrics"]["mean"]["iou75"]
    assert cell["difference"] == 0.0 and cell["p_b_not_better"] == 1.0 and cell["degenerate"]
    text = st.format_compare(res)
    assert "no spread" in text and "a tie counts as not better" in text
    assert "+0.00 [+0.00, +0.00]" not in text
