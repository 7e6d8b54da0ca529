"""The scoring engine: pairing, vectorised greedy matching, aggregation, report (all protocols).

Golden tests against the literal references are in ``test_protocol_nocs.py`` and
``test_protocol_exact.py``; this file checks properties and hand-computed cases.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from posebench.protocols import PROTOCOLS, get_protocol
from posebench.records import BoxTable, EvalSet
from posebench.scoring import dumps, evaluate, format_table, score
from posebench.scoring.matching import greedy_match
from posebench.scoring.pairs import build_layout

from test_scoring_reference import make_results, random_rotation, results_to_evalset

# wild6d-official scores Wild6D-layout data only and ignores scores on purpose (its own tests:
# tests/test_protocol_wild6d_official.py), housecat6d-official scores HouseCat6D data only
# (tests/test_housecat6d.py), omni6dpose-official needs GT instance ids and scores every 3rd
# frame (tests/test_omni6dpose_official.py), redwood75-cpas one GT object per frame
# (tests/test_redwood75.py); the generic properties here are for the others.
ALL = tuple(p for p in PROTOCOLS if p not in ("wild6d-official", "housecat6d-official",
                                              "omni6dpose-official", "redwood75-cpas"))
HEAD = ("iou25", "iou50", "iou75", "5deg2cm", "5deg5cm", "10deg2cm", "10deg5cm", "10deg10cm")


def _gt_as_pred(es: EvalSet, seed=0) -> EvalSet:
    rng = np.random.default_rng(seed)
    pred = es.gt.take(np.arange(len(es.gt)))
    pred.score = rng.permutation(len(pred)) / max(len(pred), 1) + 0.01
    pred.handle_visible = np.ones(len(pred), dtype=bool)
    return EvalSet(es.dataset, es.categories, list(es.frames), es.gt, pred, dict(es.counts))


def _shuffled(es: EvalSet, seed) -> EvalSet:
    rng = np.random.default_rng(seed)
    return EvalSet(es.dataset, es.categories, [es.frames[i] for i in rng.permutation(len(es.frames))],
                   es.gt.take(rng.permutation(len(es.gt))),
                   es.pred.take(rng.permutation(len(es.pred))), dict(es.counts))


def _numbers(rep: dict) -> str:
    keep = {k: rep[k] for k in ("metrics", "accuracy", "recall", "metrics_gated",
                                "accuracy_gated", "curves", "per_video") if k in rep}
    c = dict(rep["counts"])
    keep["counts"] = c
    return json.dumps(keep, sort_keys=True)


@pytest.fixture(scope="module")
def scene():
    # A small scene set with every situation: misses, duplicates, false positives, empty frames.
    return results_to_evalset(make_results(11, n_images=10, max_objects=4))


# ---------------------------------------------------------------------------------------------
# GT submitted as predictions
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("protocol", ALL)
def test_gt_as_predictions_scores_100(scene, protocol):
    rep = score(_gt_as_pred(scene), protocol)
    present = [c for c in scene.categories if rep["counts"]["gt"][c] > 0]
    assert len(present) >= 4
    for c in present:
        for k in HEAD:
            assert rep["metrics"][c][k] == pytest.approx(100.0, abs=1e-9), (c, k)
            assert rep["accuracy"][c][k] == pytest.approx(100.0, abs=1e-9), (c, k)
    if len(present) == len(scene.categories):
        for k in HEAD:
            assert rep["metrics"]["mean"][k] == pytest.approx(100.0, abs=1e-9)


@pytest.mark.parametrize("protocol", ALL)
def test_gt_as_predictions_scores_100_every_category(protocol):
    # Every category present, so the mean is defined and must be 100 too.
    rng = np.random.default_rng(5)
    cats = ("bottle", "bowl", "camera", "can", "laptop", "mug")
    n = 18
    R = np.stack([random_rotation(rng) for _ in range(n)])
    t = rng.uniform([-0.3, -0.3, 0.6], [0.3, 0.3, 1.4], size=(n, 3))
    size = rng.uniform(0.05, 0.3, size=(n, 3))
    frames = [f"f{i // 3}" for i in range(n)]
    gt = BoxTable.from_poses(frames, [cats[i % 6] for i in range(n)], R, t, size,
                             handle_visible=rng.random(n) < 0.5)
    es = EvalSet("synth", cats, sorted(set(frames)) + ["empty"], gt, BoxTable.empty())
    rep = score(_gt_as_pred(es), protocol)
    for c in list(cats) + ["mean"]:
        for k in HEAD:
            assert rep["metrics"][c][k] == pytest.approx(100.0, abs=1e-9), (c, k)
        # Every point of the curves too, up to IoU 0.99 (the legacy rule is strict: IoU 1 does
        # not pass t = 1) and from 1 degree / 0.5 cm (legacy errors of equal matrices are
        # rounding noise, not exactly 0).
        assert np.allclose(rep["curves"]["ap"]["iou"][c][:100], 100.0)
        assert np.allclose(np.array(rep["curves"]["ap"]["pose"][c])[1:, 1:], 100.0)


# ---------------------------------------------------------------------------------------------
# Order independence
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("protocol", ALL)
def test_shuffling_rows_and_frames_changes_nothing(scene, protocol):
    base = _numbers(score(scene, protocol))
    for seed in (1, 2):
        assert _numbers(score(_shuffled(scene, seed), protocol)) == base


def test_exact_is_order_independent_with_tied_scores():
    es = results_to_evalset(make_results(12, n_images=10, ties=True, max_objects=4))
    es.pred.score[:] = 1.0  # Wild6D style: every score equal
    base = _numbers(score(es, "exact"))
    for seed in (3, 4, 5):
        assert _numbers(score(_shuffled(es, seed), "exact")) == base


def test_legacy_with_tied_scores_follows_its_row_order_rule():
    # Two predictions with equal scores, one good and one 2 m off, on one GT. The legacy
    # rule reads every argsort(x)[::-1] as a stable sort reversed: the per-image matching takes
    # the later row first, and the class-wide AP sort reverses the tie again.
    from test_scoring_reference import evalset_to_results, legacy_compute_map

    R = np.eye(3)
    gt = BoxTable.from_poses(["a"], ["laptop"], R[None], [[0, 0, 1.0]], [[0.3, 0.02, 0.2]])
    good = ([0, 0, 1.0], [0.3, 0.02, 0.2])
    bad = ([0.5, 0, 3.0], [0.3, 0.02, 0.2])

    def es(rows):
        p = BoxTable.from_poses(["a", "a"], ["laptop"] * 2, np.stack([R, R]),
                                [r[0] for r in rows], [r[1] for r in rows], score=[0.5, 0.5])
        return EvalSet("synth", ("laptop",), ["a"], gt, p)

    # rows (bad, good): matching order good, bad -> AP order bad (FP), good (TP) -> 50.
    # rows (good, bad): matching order bad, good -> AP order good (TP), bad (FP) -> 100.
    for rows, want in (([bad, good], 50.0), ([good, bad], 100.0)):
        for name, axis in (("nocs", 0), ("nocs-fixed", 1)):
            got = score(es(rows), name)["metrics"]["laptop"]["iou50"]
            assert got == pytest.approx(want)
            ref = legacy_compute_map(evalset_to_results(es(rows)), axis=axis, classes=(5,))
            assert got == pytest.approx(100 * ref["iou_aps"][0, 50])
    # The exact protocol groups the tie: one point (recall 1, precision 1/2) either way.
    for rows in ([bad, good], [good, bad]):
        assert score(es(rows), "exact")["metrics"]["laptop"]["iou50"] == pytest.approx(50.0)


# ---------------------------------------------------------------------------------------------
# Hand-computed cases
# ---------------------------------------------------------------------------------------------
def _laptops(with_fp: bool):
    """Four laptop GTs on frames a, b; three found exactly (scores .9 .8 .6), one missed;
    optionally a false positive (score .7) on frame c, which has no GT."""
    R = np.eye(3)
    pos = [[-0.2, 0, 1.0], [0.2, 0, 1.0], [-0.2, 0, 1.2], [0.2, 0, 1.2]]
    size = [[0.3, 0.02, 0.2]] * 4
    gt = BoxTable.from_poses(["a", "a", "b", "b"], ["laptop"] * 4, np.stack([R] * 4), pos, size)
    frames, cats, ts, sc = ["a", "a", "b"], ["laptop"] * 3, pos[:3], [0.9, 0.8, 0.6]
    if with_fp:
        frames, cats, ts, sc = frames + ["c"], cats + ["laptop"], ts + [[0, 0, 1.0]], sc + [0.7]
    pred = BoxTable.from_poses(frames, cats, np.stack([R] * len(frames)), ts,
                               [[0.3, 0.02, 0.2]] * len(frames), score=sc)
    return EvalSet("synth", ("laptop",), ["a", "b", "c"], gt, pred)


@pytest.mark.parametrize("protocol", ALL)
def test_missed_object_lowers_recall(protocol):
    rep = score(_laptops(with_fp=False), protocol)
    m = rep["metrics"]["laptop"]
    # 3 of 4 GTs found at precision 1: AP = recall = 3/4.
    assert m["iou50"] == pytest.approx(75.0)
    assert rep["recall"]["laptop"]["iou50"] == pytest.approx(75.0)
    assert rep["accuracy"]["laptop"]["iou50"] == pytest.approx(100.0)
    if protocol == "exact":
        assert m["5deg2cm"] == pytest.approx(75.0)
    else:
        # Legacy gating: the missed GT is not matched at IoU 0.1, so it leaves the pose numbers.
        assert m["5deg2cm"] == pytest.approx(100.0)
        assert rep["counts"]["pose_gt"]["laptop"] == 3


@pytest.mark.parametrize("protocol", ALL)
def test_false_positive_on_frame_without_gt_counts(protocol):
    rep = score(_laptops(with_fp=True), protocol)
    m = rep["metrics"]["laptop"]
    # Ranked TP TP FP TP, 4 GTs: recall .25 .5 .5 .75, envelope precision 1 1 .75 .75.
    want = 100 * (0.25 * 1 + 0.25 * 1 + 0.25 * 0.75)
    assert m["iou50"] == pytest.approx(want)
    assert rep["accuracy"]["laptop"]["iou50"] == pytest.approx(75.0)
    assert rep["counts"]["frames_without_gt"] == 1
    if protocol == "exact":
        assert m["5deg2cm"] == pytest.approx(want)
        # The gated variant drops the unmatched FP and the missed GT, like the legacy numbers.
        assert rep["metrics_gated"]["laptop"]["5deg2cm"] == pytest.approx(100.0)
    else:
        assert m["5deg2cm"] == pytest.approx(100.0)


@pytest.mark.parametrize("protocol", ALL)
def test_empty_predictions_score_zero(scene, protocol):
    es = EvalSet(scene.dataset, scene.categories, scene.frames, scene.gt, BoxTable.empty())
    rep = score(es, protocol)
    json.loads(dumps(rep))  # strict JSON (no NaN)
    for c in scene.categories:
        if rep["counts"]["gt"][c]:
            assert all(rep["metrics"][c][k] == 0.0 for k in HEAD)
            assert all(rep["accuracy"][c][k] is None for k in HEAD)  # 0 / 0 predictions
    assert rep["counts"]["pred"]["total"] == 0
    assert "posebench" in format_table(rep)


@pytest.mark.parametrize("protocol", ALL)
def test_no_frames_at_all(protocol):
    es = EvalSet("synth", ("mug",), [], BoxTable.empty(), BoxTable.empty())
    rep = score(es, protocol)
    json.loads(dumps(rep))
    assert rep["counts"]["frames"] == 0


def test_category_without_gt_is_null_and_mean_is_null():
    # A prediction of a category that has no GT anywhere: AP undefined (legacy gives NaN too).
    R = np.eye(3)[None]
    gt = BoxTable.from_poses(["a"], ["laptop"], R, [[0, 0, 1.0]], [[0.3, 0.02, 0.2]])
    pred = BoxTable.from_poses(["a"], ["mug"], R, [[0, 0, 1.0]], [[0.1, 0.1, 0.1]])
    for protocol in ALL:
        rep = score(EvalSet("synth", ("laptop", "mug"), ["a"], gt, pred), protocol)
        assert rep["metrics"]["mug"]["iou25"] is None
        assert rep["metrics"]["mean"]["iou25"] is None
        assert rep["metrics"]["laptop"]["iou25"] == 0.0
        json.loads(dumps(rep))


def test_rows_outside_categories_or_frames_are_counted_not_scored(scene):
    extra = BoxTable.from_poses(["nowhere", scene.frames[0]], ["laptop", "sofa"],
                                np.stack([np.eye(3)] * 2), [[0, 0, 1.0]] * 2, [[0.1] * 3] * 2,
                                score=[0.99, 0.98])
    es = EvalSet(scene.dataset, scene.categories, scene.frames, scene.gt,
                 BoxTable.concat([scene.pred, extra]))
    rep = score(es, "exact")
    assert rep["counts"]["pred_ignored_not_eval_frame"] == 1
    assert rep["counts"]["pred_ignored_category"] == 1
    assert rep["metrics"] == score(scene, "exact")["metrics"]


# ---------------------------------------------------------------------------------------------
# Per-video breakdown equals scoring the video alone
# ---------------------------------------------------------------------------------------------
def _wild6d_like(seed=3):
    res = make_results(seed, n_images=12, max_objects=2)
    vids = ["bottle/0001/1", "bottle/0002/1", "mug/0003/2"]
    frames = [f"{vids[i % 3]}/{i}" for i in range(12)]
    es = results_to_evalset(res, dataset="wild6d", frame_ids=frames,
                            categories=("bottle", "bowl", "camera", "laptop", "mug"))
    # One category per video, as in Wild6D.
    for tab in (es.gt, es.pred):
        tab.category = np.array([f.split("/")[0] for f in tab.image_id], dtype=object)
    return es


@pytest.mark.parametrize("protocol", ALL)
def test_per_video_equals_video_alone(protocol):
    es = _wild6d_like()
    rep = score(es, protocol)
    assert set(rep["per_video"]) == {"bottle/0001/1", "bottle/0002/1", "mug/0003/2"}
    for v, entry in rep["per_video"].items():
        keep_f = [f for f in es.frames if f.startswith(v + "/")]
        cat = v.split("/")[0]
        sub = EvalSet(es.dataset, (cat,), keep_f,
                      es.gt.take(np.isin(es.gt.image_id, keep_f)),
                      es.pred.take(np.isin(es.pred.image_id, keep_f)))
        alone = score(sub, protocol)
        assert entry["metrics"] == alone["metrics"][cat]
        assert entry["gt"] == alone["counts"]["gt"][cat]
        assert entry["frames"] == len(keep_f)


def test_no_per_video_for_other_ids(scene):
    assert "per_video" not in score(scene, "exact")


# ---------------------------------------------------------------------------------------------
# The vectorised greedy matching against a plain loop
# ---------------------------------------------------------------------------------------------
def _naive_match(lay, keys, cond_matrix):
    """Per threshold, per group, per prediction in order: first unmatched candidate (in
    lexsort order of ``keys`` among the prediction's pairs) whose condition holds."""
    T = cond_matrix.shape[0]
    tp = np.zeros((T, lay.n_pred), dtype=bool)
    for t in range(T):
        used = set()
        for p in range(lay.n_pred):  # preds are sorted by (group, rank)
            pairs = np.nonzero(lay.pair_pred == p)[0]
            pairs = pairs[np.lexsort(tuple(k[pairs] for k in keys))]
            for k in pairs:
                g = int(lay.pair_gt[k])
                if g in used or not cond_matrix[t, k]:
                    continue
                used.add(g)
                tp[t, p] = True
                break
    return tp


def _random_layout(rng, n_frames, max_gt, max_pred, tied_scores=False):
    """The pairing (``exact``) of random GT and predictions of two categories on ``n_frames``
    frames: up to ``max_gt`` / ``max_pred`` rows per frame; with ``tied_scores`` the scores take
    three values only (ties on purpose)."""
    rows = {"gt": [], "pred": []}
    for f in range(n_frames):
        for kind, mx in (("gt", max_gt), ("pred", max_pred)):
            for _ in range(int(rng.integers(0, mx + 1))):
                rows[kind].append((f"f{f}", str(rng.choice(["mug", "can"]))))

    def table(rs):
        n = len(rs)
        score = rng.integers(0, 3, n) / 2.0 if tied_scores else rng.random(n)
        return BoxTable.from_poses([r[0] for r in rs], [r[1] for r in rs],
                                   np.tile(np.eye(3), (n, 1, 1)), rng.normal(size=(n, 3)),
                                   rng.uniform(0.1, 1, size=(n, 3)), score=score)

    es = EvalSet("synth", ("can", "mug"), [f"f{f}" for f in range(n_frames)],
                 table(rows["gt"]), table(rows["pred"]))
    return build_layout(es, get_protocol("exact"))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10 ** 6), st.integers(1, 5), st.integers(0, 6), st.integers(0, 7),
       st.sampled_from([1, 2, 4096]))
def test_greedy_match_equals_naive_loop(seed, n_frames, max_gt, max_pred, chunk):
    from posebench.scoring import matching

    rng = np.random.default_rng(seed)
    lay = _random_layout(rng, n_frames, max_gt, max_pred)
    K, T = lay.n_pairs, 7
    vals = rng.integers(0, 4, size=K).astype(float)  # many ties on purpose
    keys = (lay.gt_rank[lay.pair_gt], -vals)
    cond_matrix = rng.random((T, K)) < 0.6
    old, matching._GROUP_CHUNK = matching._GROUP_CHUNK, chunk  # also across chunk borders
    try:
        tp, hit = greedy_match(lay, keys, lambda pk: cond_matrix[:, pk], T)
    finally:
        matching._GROUP_CHUNK = old
    want = _naive_match(lay, keys, cond_matrix)
    np.testing.assert_array_equal(tp, want)
    assert (hit.sum(axis=1) == tp.sum(axis=1)).all()  # one GT per TP


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10 ** 6), st.integers(1, 6), st.integers(0, 6), st.integers(0, 8),
       st.sampled_from([1, 3, 4096]), st.sampled_from([62, 4, 0]), st.booleans())
def test_greedy_match_grid_equals_the_product_condition(seed, n_frames, max_gt, max_pred, chunk,
                                                        max_bits, monotone):
    """The grid matcher (distinct columns per group, spread over the grid) equals the direct
    matcher on the row-major product condition, and the naive loop: monotone thresholds (as in
    every protocol) and arbitrary ones, across chunk borders, with the direct path forced
    (``max_bits`` 0 or 4) for some groups or all."""
    from posebench.scoring import matching

    rng = np.random.default_rng(seed)
    lay = _random_layout(rng, n_frames, max_gt, max_pred)
    K = lay.n_pairs
    n_a, n_b = int(rng.integers(1, 9)), int(rng.integers(1, 7))
    if monotone:  # value <= threshold, thresholds ascending: nested columns
        va, vb = rng.integers(0, n_a + 1, K), rng.integers(0, n_b + 1, K)
        fa = np.arange(n_a)[:, None] >= va[None]
        fb = np.arange(n_b)[:, None] >= vb[None]
    else:
        fa, fb = rng.random((n_a, K)) < 0.5, rng.random((n_b, K)) < 0.5
    vals = rng.integers(0, 3, size=K).astype(float)
    keys = (lay.gt_rank[lay.pair_gt], -vals)
    cond_matrix = (fa[:, None] & fb[None]).reshape(n_a * n_b, K)
    old = matching._GROUP_CHUNK, matching._MAX_SIGNATURE_BITS
    matching._GROUP_CHUNK, matching._MAX_SIGNATURE_BITS = chunk, max_bits
    try:
        got = matching.greedy_match_grid(lay, keys, lambda pk: (fa[:, pk], fb[:, pk]), n_a, n_b)
        packed = matching.greedy_match_grid(lay, keys, lambda pk: (fa[:, pk], fb[:, pk]), n_a,
                                            n_b, packed=True)
        want, _ = greedy_match(lay, keys, lambda pk: cond_matrix[:, pk], n_a * n_b)
    finally:
        matching._GROUP_CHUNK, matching._MAX_SIGNATURE_BITS = old
    assert got.shape == (n_a * n_b, lay.n_pred) and got.dtype == bool
    np.testing.assert_array_equal(got, want)
    assert packed.shape == got.shape and packed.bits.nbytes == lay.n_pred * ((n_a * n_b + 7) // 8)
    np.testing.assert_array_equal(np.asarray(packed), want)
    if K <= 40:
        np.testing.assert_array_equal(got, _naive_match(lay, keys, cond_matrix))


def test_distinct_columns_numbers_and_represents_every_column():
    from posebench.scoring.matching import _distinct_columns

    rng = np.random.default_rng(3)
    f = rng.random((9, 5, 2, 3)) < 0.4
    f[:, 4] = False                                   # a group with a single column
    u, rep, U = _distinct_columns(f)
    for b in range(5):
        cols = [f[i, b].tobytes() for i in range(9)]
        distinct = sorted(set(cols), key=cols.index)
        assert u[:, b].max() + 1 == len(distinct) <= U
        for i in range(9):  # same number <=> same column; the representative has that column
            assert cols[int(rep[u[i, b], b])] == cols[i]
            assert all((u[i, b] == u[j, b]) == (cols[i] == cols[j]) for j in range(9))
    assert U == max(len(set(f[i, b].tobytes() for i in range(9))) for b in range(5))


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------
def test_report_keys_and_table(scene):
    rep = score(scene, "exact", meta={"method": "MyNet", "notes": "x"})
    for k in ("posebench_version", "protocol", "protocol_version", "dataset", "metrics",
              "counts", "accuracy", "curves", "metrics_gated", "meta"):
        assert k in rep
    assert rep["protocol"] == "exact" and rep["method"] == "MyNet"
    assert list(rep["metrics"]) == list(scene.categories) + ["mean"]
    assert list(rep["metrics"]["mean"]) == list(HEAD)
    cur = rep["curves"]
    assert len(cur["thresholds"]["iou"]) == 101 and len(cur["thresholds"]["degree"]) == 62
    assert len(cur["thresholds"]["cm"]) == 22
    assert len(cur["ap"]["iou"]["mean"]) == 101
    assert np.shape(cur["ap"]["pose"]["bottle"]) == (62, 22)
    # The headline numbers are points of the curves.
    assert rep["metrics"]["bottle"]["iou50"] == cur["ap"]["iou"]["bottle"][50]
    assert rep["metrics"]["bottle"]["5deg5cm"] == cur["ap"]["pose"]["bottle"][5][10]
    assert cur["ap"]["degree"]["bottle"][10] == cur["ap"]["pose"]["bottle"][10][-1]
    assert cur["ap"]["cm"]["bottle"][4] == cur["ap"]["pose"]["bottle"][-1][4]
    # The mean is the unweighted mean over the dataset's categories.
    vals = [rep["metrics"][c]["iou25"] for c in scene.categories]
    assert rep["metrics"]["mean"]["iou25"] == pytest.approx(np.mean(vals))
    text = format_table(rep)
    assert "protocol exact" in text and "MyNet" in text
    assert text.count("\n") >= len(scene.categories) + 4
    for c in scene.categories:
        assert any(line.startswith(c) for line in text.splitlines())


def test_protocol_is_stamped_everywhere(scene):
    for name in ALL:
        rep = score(scene, name)
        assert rep["protocol"] == name
        assert rep["protocol_version"] == get_protocol(name).version
        assert f"protocol {name} " in format_table(rep)


def test_values_are_percent_and_unrounded(scene):
    rep = score(scene, "nocs")
    s = evaluate(scene, "nocs")
    c = list(scene.categories).index("bottle")
    assert rep["metrics"]["bottle"]["iou50"] == 100 * s.iou["ap"][c, 50]


def test_no_progress_output_when_not_a_tty(scene, capsys):
    evaluate(scene, "exact", progress=True)
    out, err = capsys.readouterr()
    assert out == "" and err == ""


@pytest.mark.parametrize("protocol", ALL)
def test_wild6d_frames_belong_to_their_video_category(protocol):
    # Only the video's object is annotated in Wild6D (and the official script evaluates one
    # category at a time): a laptop predicted on a bottle video is not a laptop false positive.
    es = _wild6d_like()
    base = score(es, protocol)
    f = next(x for x in es.frames if x.startswith("bottle/"))
    extra = BoxTable.from_poses([f], ["laptop"], np.eye(3)[None], [[0, 0, 1.0]],
                                [[0.3, 0.02, 0.2]], score=[0.999])
    laptop_gt = BoxTable.from_poses(["mug/0003/2/2"], ["laptop"], np.eye(3)[None],
                                    [[0, 0, 1.0]], [[0.3, 0.02, 0.2]])
    es2 = EvalSet("wild6d", es.categories, es.frames, es.gt,
                  BoxTable.concat([es.pred, extra]))
    rep = score(es2, protocol)
    assert rep["counts"]["pred_ignored_other_category_video"] == 1
    assert rep["metrics"] == base["metrics"]
    # GT of another category on a video (not in the Wild6D format) is set aside the same way.
    es3 = EvalSet("wild6d", es.categories, es.frames, BoxTable.concat([es.gt, laptop_gt]), es.pred)
    assert score(es3, protocol)["counts"]["gt_ignored_other_category_video"] == 1
    # Elsewhere (REAL275-style scenes, fully annotated) it is a false positive like any other.
    es4 = EvalSet("real275", es.categories, es.frames, es.gt, BoxTable.concat([es.pred, extra]))
    assert score(es4, protocol)["counts"]["pred"]["laptop"] == base["counts"]["pred"]["laptop"] + 1


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10 ** 6), st.integers(1, 70), st.integers(0, 30))
def test_packed_rows_index_like_the_bool_matrix(seed, T, M):
    """PackedRows by threshold (int, negative int, list, array, slices with steps), by
    predictions (columns: slice, mask, ids) and whole: the bool matrix's values and shapes."""
    from posebench.scoring.matching import PackedRows

    rng = np.random.default_rng(seed)
    full = rng.random((T, M)) < 0.4
    pr = PackedRows(np.packbits(full.T, axis=1), T)
    assert pr.shape == (T, M) and len(pr) == T
    picks = [0, T - 1, -1, [T - 1, 0, T // 2], np.array([1 % T, 0]), slice(None),
             slice(T // 3, None, 3), slice(-min(T, 5), None), slice(None, None, -2)]
    for key in picks:
        np.testing.assert_array_equal(pr[key], full[key])
        assert pr[key].dtype == bool and pr[key].shape == full[key].shape
    for sel in (slice(None), slice(M // 2, None), rng.random(M) < 0.5,
                rng.integers(0, max(M, 1), 4) if M else np.zeros(0, dtype=int)):
        np.testing.assert_array_equal(pr.columns(sel), full[:, sel])
    np.testing.assert_array_equal(np.asarray(pr), full)
    with pytest.raises(TypeError):
        pr[0, 1]
