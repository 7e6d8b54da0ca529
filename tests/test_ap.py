"""Tests of metrics.ap: VOC all-point AP (exact and legacy), COCO 101-point AP, accuracy.

Oracles: hand-computed cases; exact rational arithmetic (fractions.Fraction) for the exact and
COCO definitions; a literal per-row re-implementation of the legacy NOCS/SPD procedure as the
spec states it (float32 recall), which the legacy mode must match bit for bit.
"""
from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import metrics.ap as ap_mod
from metrics import accuracy, average_precision_coco, average_precision_voc


# ----------------------------------------------------------------------------------------------
# references
# ----------------------------------------------------------------------------------------------

def slow_legacy_ap(scores, is_tp, n_gt):
    """The spec, one line at a time, with the pinned tie rule argsort(kind='stable')[::-1]."""
    rank = np.argsort(np.asarray(scores, dtype=np.float64), kind="stable")[::-1]
    hit = np.asarray(is_tp, dtype=bool)[rank]
    with np.errstate(divide="ignore", invalid="ignore"):
        precision = np.cumsum(hit) / (np.arange(len(hit)) + 1)
        recall = np.cumsum(hit).astype(np.float32) / int(n_gt)
        precision = np.concatenate([[0], precision, [0]])
        recall = np.concatenate([[0], recall, [1]])
        for i in range(len(precision) - 2, -1, -1):          # monotone envelope, backwards
            precision[i] = max(precision[i], precision[i + 1])
        changed = np.where(recall[:-1] != recall[1:])[0] + 1
        return np.sum((recall[changed] - recall[changed - 1]) * precision[changed])


def curve_points_fraction(scores, is_tp, ties):
    """Exact (TP, rank) at each curve point, for the given tie rule."""
    scores = list(map(float, scores))
    tp = list(map(bool, is_tp))
    m = len(scores)
    if ties == "stable":
        order = sorted(range(m), key=lambda i: (-scores[i], i))
    else:  # "stable-reversed" and "group": descending score, later-listed first among ties
        order = sorted(range(m), key=lambda i: (-scores[i], -i))
    pts, k, hits = [], 0, 0
    for pos, i in enumerate(order):
        k += 1
        hits += tp[i]
        last_of_group = pos == m - 1 or scores[order[pos + 1]] != scores[i]
        if ties != "group" or last_of_group:
            pts.append((hits, k))
    return pts


def exact_voc_fraction(scores, is_tp, n_gt, ties="group"):
    pts = curve_points_fraction(scores, is_tp, ties)
    prec = [Fraction(h, k) for h, k in pts]
    total, prev = Fraction(0), 0
    for g, (h, _) in enumerate(pts):
        total += (h - prev) * max(prec[g:])
        prev = h
    return total / n_gt


def coco_fraction(scores, is_tp, n_gt, ties="group"):
    pts = curve_points_fraction(scores, is_tp, ties)
    prec = [Fraction(h, k) for h, k in pts]
    total = Fraction(0)
    for k in range(101):
        r = Fraction(k, 100)
        first = next((g for g, (h, _) in enumerate(pts) if Fraction(h, n_gt) >= r), None)
        total += max(prec[first:]) if first is not None else 0
    return total / 101


def random_case(seed, m, n_levels, p_tp=0.5, extra_gt=3):
    """Scores with ties (n_levels distinct values), a TP pattern, and a consistent n_gt."""
    rng = np.random.default_rng(seed)
    levels = rng.uniform(0, 1, size=max(n_levels, 1))
    scores = levels[rng.integers(0, len(levels), size=m)]
    tp = rng.uniform(size=m) < p_tp
    n_gt = int(tp.sum()) + int(rng.integers(0, extra_gt + 1))
    return scores, tp, n_gt


CASES = st.tuples(st.integers(0, 2**32 - 1), st.integers(0, 40), st.integers(1, 8))


# ----------------------------------------------------------------------------------------------
# hand-computed
# ----------------------------------------------------------------------------------------------

def test_voc_hand_case_tp_fp_tp_three_gt():
    # points (recall, precision): (1/3, 1), (1/3, 1/2), (2/3, 2/3); envelope at the two recall
    # steps: 1 and 2/3 -> AP = 1/3 * 1 + 1/3 * 2/3 = 5/9.
    s = [0.9, 0.8, 0.7]
    assert average_precision_voc(s, [1, 0, 1], 3) == pytest.approx(5 / 9, abs=1e-15)
    # the same pattern with 2 GT: 1/2 * 1 + 1/2 * 2/3 = 5/6
    assert average_precision_voc(s, [1, 0, 1], 2) == pytest.approx(5 / 6, abs=1e-15)
    assert average_precision_voc(s, [0, 0, 0], 2) == 0.0
    assert average_precision_voc(s, [1, 1, 1], 3) == 1.0


def test_legacy_float32_recall_effect_by_hand():
    # recall is float32(k) / float32(3): 1/3 -> 0.3333333432674408, 2/3 -> 0.6666666865348816.
    r1 = float(np.float32(1) / np.float32(3))
    r2 = float(np.float32(2) / np.float32(3))
    assert r1 != 1 / 3
    # steps: 0 -> r1 (envelope 1), r1 -> r2 (envelope 2/3), r2 -> 1 (precision pad 0)
    expected = 0.0 + (r1 - 0.0) * 1.0
    expected += (r2 - r1) * (2 / 3)
    expected += (1.0 - r2) * 0.0
    got = average_precision_voc([0.9, 0.8, 0.7], [1, 0, 1], 3, legacy=True)
    assert got == expected
    assert abs(got - 5 / 9) > 1e-8          # 0.55555557 vs 0.55555556
    assert got == pytest.approx(5 / 9, abs=1e-7)


def test_coco_hand_case():
    # TP, FP, TP with 2 GT: points (1/2, 1), (1/2, 1/2), (1, 2/3); envelope 1, 2/3, 2/3.
    # r = 0.00..0.50 (51 thresholds) first reached at point 1 -> 1; r = 0.51..1.00 (50) -> 2/3.
    got = average_precision_coco([0.9, 0.8, 0.7], [1, 0, 1], 2)
    assert got == pytest.approx((51 + 50 * 2 / 3) / 101, abs=1e-15)
    # an FP first: r = 0 takes the best precision (envelope at the first point) = 1/2
    assert average_precision_coco([0.9, 0.8], [0, 1], 1) == pytest.approx(0.5, abs=1e-15)


def test_coco_threshold_reached_exactly():
    # 29 TPs out of 100 GT then nothing: recall 29/100 reaches r = 0.29 exactly (pycocotools'
    # float searchsorted would not, 0.29 being 0.29000000000000004 in its linspace).
    tp = np.ones(29, bool)
    got = average_precision_coco(np.linspace(1, 0.5, 29), tp, 100)
    assert got == pytest.approx(30 / 101, abs=1e-15)


def test_accuracy_by_hand():
    assert accuracy([1, 0, 1]) == pytest.approx(2 / 3)
    assert accuracy([1, 0, 1], 4) == pytest.approx(0.5)
    # SPD: np.sum(pred_matches > -1) / len(pred_matches)
    pred_matches = np.array([3.0, -1.0, 0.0, -1.0, -1.0])
    assert accuracy(pred_matches > -1) == np.sum(pred_matches > -1) / len(pred_matches)
    np.testing.assert_allclose(accuracy(np.array([[1, 1, 0], [0, 0, 0]], bool)), [2 / 3, 0])
    assert np.isnan(accuracy(np.zeros(0, bool)))


# ----------------------------------------------------------------------------------------------
# tie policies
# ----------------------------------------------------------------------------------------------

def test_tie_rules_on_two_tied_predictions():
    s = [0.5, 0.5]
    # legacy default 'stable-reversed': the later-listed prediction ranks first
    assert average_precision_voc(s, [1, 0], 1, legacy=True) == 0.5
    assert average_precision_voc(s, [0, 1], 1, legacy=True) == 1.0
    # 'stable': the earlier-listed first
    assert average_precision_voc(s, [1, 0], 1, legacy=True, ties="stable") == 1.0
    assert average_precision_voc(s, [0, 1], 1, legacy=True, ties="stable") == 0.5
    # 'group': one point after both (1 TP at rank 2): 1/2 either way
    assert average_precision_voc(s, [1, 0], 1) == 0.5
    assert average_precision_voc(s, [0, 1], 1) == 0.5
    assert average_precision_coco(s, [1, 0], 1) == average_precision_coco(s, [0, 1], 1) == 0.5


def test_wild6d_all_scores_equal():
    # Wild6D's script sets every score to 1.0: the legacy AP follows the listing order.
    tp = np.array([1, 1, 0, 0, 1, 0, 0, 0], bool)
    s = np.ones(8)
    legacy_fwd = average_precision_voc(s, tp, 4, legacy=True)
    legacy_rev = average_precision_voc(s, tp[::-1], 4, legacy=True)
    assert legacy_fwd != legacy_rev
    assert legacy_fwd == slow_legacy_ap(s, tp, 4)
    # group: a single point (3 TP at rank 8): AP = 3/4 * 3/8
    assert average_precision_voc(s, tp, 4) == pytest.approx(3 / 4 * 3 / 8, abs=1e-15)
    assert average_precision_voc(s, tp[::-1], 4) == average_precision_voc(s, tp, 4)


@settings(max_examples=60, deadline=None)
@given(case=CASES, perm_seed=st.integers(0, 2**32 - 1))
def test_exact_ap_does_not_depend_on_listing_order(case, perm_seed):
    scores, tp, n_gt = random_case(*case)
    perm = np.random.default_rng(perm_seed).permutation(len(scores))
    for f in (average_precision_voc, average_precision_coco):
        a = f(scores, tp, n_gt)
        b = f(scores[perm], tp[perm], n_gt)
        assert a == b or (np.isnan(a) and np.isnan(b))


@settings(max_examples=60, deadline=None)
@given(case=CASES)
def test_legacy_follows_stable_reversed_rule(case):
    scores, tp, n_gt = random_case(*case)
    got = average_precision_voc(scores, tp, n_gt, legacy=True)
    ref = slow_legacy_ap(scores, tp, n_gt)
    assert got == ref or (np.isnan(got) and np.isnan(ref))
    # 'stable' is the same rule applied to the reversed listing
    s2 = average_precision_voc(scores[::-1], tp[::-1], n_gt, legacy=True, ties="stable")
    assert s2 == got or (np.isnan(s2) and np.isnan(got))


# ----------------------------------------------------------------------------------------------
# references and properties
# ----------------------------------------------------------------------------------------------

@settings(max_examples=80, deadline=None)
@given(case=CASES, ties=st.sampled_from(["group", "stable", "stable-reversed"]))
def test_exact_voc_and_coco_equal_rational_oracles(case, ties):
    scores, tp, n_gt = random_case(*case)
    voc = average_precision_voc(scores, tp, n_gt, ties=ties)
    coco = average_precision_coco(scores, tp, n_gt, ties=ties)
    if n_gt == 0:
        assert np.isnan(voc) and np.isnan(coco)
        return
    assert voc == pytest.approx(float(exact_voc_fraction(scores, tp, n_gt, ties)), abs=1e-13)
    assert coco == pytest.approx(float(coco_fraction(scores, tp, n_gt, ties)), abs=1e-13)
    assert 0.0 <= voc <= 1.0 and 0.0 <= coco <= 1.0


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(1, 60))
def test_legacy_and_exact_agree_to_float32_noise_without_ties(seed, m):
    scores, tp, n_gt = random_case(seed, m, 10**6, extra_gt=5)   # distinct scores (a.s.)
    if n_gt == 0:
        return
    a = average_precision_voc(scores, tp, n_gt, legacy=True)
    b = average_precision_voc(scores, tp, n_gt, ties="stable")
    assert a == pytest.approx(b, abs=2e-7)


def test_batched_rows_equal_single_rows():
    rng = np.random.default_rng(5)
    m = 37
    scores = np.round(rng.uniform(size=m), 1)           # plenty of ties
    tp = rng.uniform(size=(4, 6, m)) < rng.uniform(0.1, 0.9, size=(4, 6, 1))
    n_gt = tp.sum(axis=-1) + rng.integers(0, 3, size=(4, 6))
    n_gt[0, 0] = 0
    tp[0, 0] = False
    for kwargs in ({}, {"legacy": True}, {"ties": "stable"}):
        batched = average_precision_voc(scores, tp, n_gt, **kwargs)
        assert batched.shape == (4, 6)
        for i in range(4):
            for j in range(6):
                single = average_precision_voc(scores, tp[i, j], int(n_gt[i, j]), **kwargs)
                assert single == batched[i, j] or (np.isnan(single) and np.isnan(batched[i, j]))
                if kwargs.get("legacy"):
                    ref = slow_legacy_ap(scores, tp[i, j], n_gt[i, j])
                    assert ref == single or (np.isnan(ref) and np.isnan(single))
    coco = average_precision_coco(scores, tp, n_gt)
    for i in range(4):
        for j in range(6):
            single = average_precision_coco(scores, tp[i, j], int(n_gt[i, j]))
            assert single == coco[i, j] or (np.isnan(single) and np.isnan(coco[i, j]))
    # a scalar n_gt broadcasts over the rows
    np.testing.assert_array_equal(
        average_precision_voc(scores, tp[1], 40),
        [average_precision_voc(scores, row, 40) for row in tp[1]])
    np.testing.assert_array_equal(accuracy(tp), tp.sum(-1) / m)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10 ** 6), st.integers(1, 80), st.integers(1, 50))
def test_legacy_rows_computed_once_per_distinct_row_equal_every_row(seed, rows, m):
    """The legacy AP computes each distinct (row, n_gt) once: the same values, bit for bit, as
    row by row, with many repeated rows (as across pose thresholds) and with none."""
    rng = np.random.default_rng(seed)
    base = rng.uniform(size=(int(rng.integers(1, 6)), m)) < 0.4
    tp = base[rng.integers(0, len(base), rows)] if seed % 2 else rng.uniform(size=(rows, m)) < 0.4
    n_gt = tp.sum(axis=1) + rng.integers(0, 2, rows)
    got = ap_mod._voc_legacy_rows(tp, n_gt)
    want = ap_mod._voc_legacy_rows_each(tp, n_gt)
    assert got.dtype == want.dtype and got.shape == (rows,)
    np.testing.assert_array_equal(got, want)
    for i in range(0, rows, max(1, rows // 5)):
        ref = slow_legacy_ap(np.arange(m, 0, -1.0), tp[i], n_gt[i])
        assert ref == got[i] or (np.isnan(ref) and np.isnan(got[i]))


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 10 ** 6), st.integers(1, 30), st.integers(1, 70), st.sampled_from(
    ["gt", "more_gt", "fewer_gt", "zero"]))
def test_legacy_rows_from_true_positives_equal_the_point_by_point_arithmetic(seed, rows, m,
                                                                               ngt):
    """The legacy AP from each row's true positives only equals, bit for bit (also -0.0 and
    NaN), the arithmetic over every point, including n_gt below the TP count and n_gt 0."""
    rng = np.random.default_rng(seed)
    tp = rng.uniform(size=(rows, m)) < rng.uniform(0, 1)
    tp[0] = False
    if rows > 1:
        tp[1] = True
    n_gt = {"gt": tp.sum(1), "more_gt": tp.sum(1) + rng.integers(1, 5, rows),
            "fewer_gt": np.maximum(tp.sum(1) - rng.integers(1, 3, rows), 0),
            "zero": np.zeros(rows, dtype=np.int64)}[ngt]
    with np.errstate(all="ignore"):
        got = ap_mod._voc_legacy_rows_each(tp, n_gt)
        want = ap_mod._voc_legacy_rows_dense(tp, n_gt)
    assert got.tobytes() == want.tobytes()
    for i in range(0, rows, max(1, rows // 4)):
        if n_gt[i] > 0:
            assert slow_legacy_ap(np.arange(m, 0, -1.0), tp[i], n_gt[i]) == got[i]


def test_chunking_does_not_change_results(monkeypatch):
    rng = np.random.default_rng(9)
    m = 50
    scores = np.round(rng.uniform(size=m), 2)
    tp = rng.uniform(size=(23, m)) < 0.4
    n_gt = 30
    full = [average_precision_voc(scores, tp, n_gt, legacy=lg) for lg in (False, True)]
    full.append(average_precision_coco(scores, tp, n_gt))
    monkeypatch.setattr(ap_mod, "_CHUNK_ELEMENTS", 3 * m)    # 3 rows per chunk
    chunked = [average_precision_voc(scores, tp, n_gt, legacy=lg) for lg in (False, True)]
    chunked.append(average_precision_coco(scores, tp, n_gt))
    for a, b in zip(full, chunked):
        np.testing.assert_array_equal(a, b)


# ----------------------------------------------------------------------------------------------
# edge cases and validation
# ----------------------------------------------------------------------------------------------

def test_edge_cases():
    # no GT: undefined -> NaN (exact, COCO); legacy: NaN with predictions, 0.0 without
    assert np.isnan(average_precision_voc([0.3, 0.2], [0, 0], 0))
    assert np.isnan(average_precision_coco([0.3], [0], 0))
    assert np.isnan(average_precision_voc([0.3, 0.2], [0, 0], 0, legacy=True))
    assert np.isnan(slow_legacy_ap([0.3, 0.2], [0, 0], 0))
    assert average_precision_voc([], [], 0, legacy=True) == 0.0 == slow_legacy_ap([], [], 0)
    assert np.isnan(average_precision_voc([], [], 0))
    # no predictions, GT present: 0
    for legacy in (False, True):
        assert average_precision_voc([], [], 5, legacy=legacy) == 0.0
    assert average_precision_coco([], [], 5) == 0.0
    np.testing.assert_array_equal(average_precision_voc([], np.zeros((3, 0), bool), 2), [0, 0, 0])
    # a single row returns a Python float
    assert isinstance(average_precision_voc([0.5], [1], 1), float)
    assert isinstance(average_precision_voc([0.5], [1], 1, legacy=True), float)
    assert isinstance(average_precision_coco([0.5], [1], 1), float)
    assert isinstance(accuracy([1, 0]), float)


def test_validation():
    with pytest.raises(ValueError, match="scores"):
        average_precision_voc([[0.1, 0.2]], [1, 0], 1)
    with pytest.raises(ValueError, match="NaN"):
        average_precision_voc([0.1, np.nan], [1, 0], 1)
    with pytest.raises(ValueError, match="does not match"):
        average_precision_voc([0.1, 0.2], [1, 0, 1], 2)
    with pytest.raises(ValueError, match="is_tp"):
        average_precision_voc([0.1, 0.2], [1, 2], 3)
    with pytest.raises(ValueError, match="n_gt"):
        average_precision_voc([0.1, 0.2], [1, 0], -1)
    with pytest.raises(ValueError, match="n_gt"):
        average_precision_voc([0.1, 0.2], [1, 0], 2.5)
    with pytest.raises(ValueError, match="n_gt"):
        average_precision_coco([0.1, 0.2], np.zeros((3, 2), bool), [1, 2])
    with pytest.raises(ValueError, match="true positives"):
        average_precision_voc([0.1, 0.2], [1, 1], 1)
    with pytest.raises(ValueError, match="ties"):
        average_precision_voc([0.1], [1], 1, ties="random")
    with pytest.raises(ValueError, match="group"):
        average_precision_voc([0.1], [1], 1, legacy=True, ties="group")
    with pytest.raises(ValueError, match="more true positives"):
        accuracy([1, 1, 1], 2)
    with pytest.raises(ValueError, match="n"):
        accuracy([1, 0], -3)
    # integral floats are accepted counts
    assert average_precision_voc([0.1], [1], 1.0) == 1.0
