"""Adding a protocol is a small subclass: the base class, the gating data and the hooks.

A tiny protocol written from scratch is scored by the engine and checked against numbers worked
out by hand; a scores-ignoring variant of ``nocs-fixed`` (the shape of a future
``wild6d-official``) equals ``nocs-fixed`` on the same predictions with their scores set to 1.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from posebench.protocols import get_protocol
from posebench.protocols._legacy import LegacyProtocol
from posebench.protocols.base import (GATED, UNGATED_REPORT_GATED, Gating, PairValues, Protocol,
                                      against)
from posebench.records import BoxTable, EvalSet
from posebench.scoring import evaluate, score

from test_scoring_reference import make_results, results_to_evalset


@dataclass(frozen=True)
class CentreProtocol(Protocol):
    """Toy protocol: "IoU" = max(0, 1 - centre distance / 10 cm), rotation error 0,
    translation error in cm; IoU match iff value >= t; AP = fraction of GTs matched (recall)."""

    def pair_values(self, pred, gt, pi, gi, symmetric, progress=None):
        cm = 100.0 * np.linalg.norm(pred.t[pi] - gt.t[gi], axis=-1)
        return PairValues(iou=np.maximum(0.0, 1.0 - cm / 10.0), deg=np.zeros(len(pi)), cm=cm)

    def iou_cond(self, iou, thresholds):
        thr, v = against(thresholds, iou)
        return (v >= thr) & (v > 0)

    def pose_factors(self, deg, cm, degrees, cms):
        d, dv = against(degrees, deg)
        c, cv = against(cms, cm)
        return dv <= d, cv <= c

    def iou_pref(self, iou, gt_rank):
        return (np.asarray(gt_rank), -np.asarray(iou))

    def pose_pref(self, deg, cm, gt_rank):
        return (np.asarray(gt_rank), np.asarray(cm))

    def pred_sort_keys(self, pred):
        return (-pred.score,)

    def gt_sort_keys(self, gt):
        return (np.arange(len(gt)),)

    def average_precision(self, scores, is_tp, n_gt):
        is_tp = np.asarray(is_tp, dtype=bool)
        return is_tp.sum(axis=-1) / n_gt if n_gt else np.full(is_tp.shape[:-1], np.nan)


def _toy_evalset() -> EvalSet:
    # One frame, one category; GTs at x = 0 and x = 0.5 m; predictions 1 cm, 4 cm and 30 cm
    # from the first GT, scores 0.9, 0.8, 0.7.
    eye = np.repeat(np.eye(3)[None], 3, axis=0)
    gt = BoxTable.from_poses(["f0", "f0"], ["can", "can"], eye[:2],
                             np.array([[0.0, 0, 1], [0.5, 0, 1]]), np.full((2, 3), 0.1))
    pred = BoxTable.from_poses(["f0"] * 3, ["can"] * 3, eye,
                               np.array([[0.01, 0, 1], [0.04, 0, 1], [0.3, 0, 1]]),
                               np.full((3, 3), 0.1), score=np.array([0.9, 0.8, 0.7]))
    return EvalSet("toy", ("can",), ["f0"], gt, pred)


@pytest.mark.parametrize("gating", [UNGATED_REPORT_GATED, GATED, Gating(iou=0.7, headline=True)])
def test_custom_protocol_scores_by_hand(gating):
    proto = CentreProtocol(name="centre", version="0", description="toy", gating=gating)
    ev = evaluate(_toy_evalset(), proto)
    I = list(proto.iou_thresholds)
    ap = ev.iou["ap"][0]
    # Values 0.9 (1 cm) and 0.6 (4 cm) against GT 0; the 30 cm one reaches no GT (value 0).
    # Greedy by score: at t <= 0.6 the 0.9-score prediction takes GT 0, the 0.8 one finds GT 0
    # taken -> 1 of 2 GTs matched; t in (0.6, 0.9]: still 1; t > 0.9: none.
    assert ap[I.index(0.5)] == pytest.approx(0.5)
    assert ap[I.index(0.9)] == pytest.approx(0.5)
    assert ap[I.index(0.91)] == pytest.approx(0.0)
    assert ev.n["gt"][0] == 2 and ev.n["pred"][0] == 3
    D, C = list(proto.degree_thresholds), list(proto.cm_thresholds)
    pose_ap = ev.pose["ap"][0]
    if not gating.headline:
        # Ungated: at 2 cm one GT matched (the 1 cm prediction) of 2.
        assert pose_ap[D.index(5), C.index(2)] == pytest.approx(0.5)
        assert ev.n["pose_gt"][0] == 2 and ev.n["pose_pred"][0] == 3
        assert ev.pose_gated is not None
        # Gated at IoU 0.1: only GT 0 and the first prediction remain -> 1 of 1.
        assert ev.pose_gated["ap"][0][D.index(5), C.index(2)] == pytest.approx(1.0)
        assert ev.n["pose_gated_gt"][0] == 1 and ev.n["pose_gated_pred"][0] == 1
    else:
        assert ev.pose_gated is None
        assert ev.n["pose_gt"][0] == 1 and ev.n["pose_pred"][0] == 1
        assert pose_ap[D.index(5), C.index(2)] == pytest.approx(1.0)
        assert pose_ap[D.index(0), C.index(0.5)] == pytest.approx(0.0)
    rep = score(_toy_evalset(), proto)
    assert rep["protocol"] == "centre"
    assert rep["protocol_info"]["pose_gating"] == (
        f"IoU match at {gating.iou:g}" if gating.headline else "none")
    assert ("metrics_gated" in rep) == (not gating.headline)


def test_gate_off_the_grid_is_refused():
    proto = CentreProtocol(name="c", version="0", description="toy",
                           gating=Gating(iou=0.123, headline=True))
    with pytest.raises(ValueError, match="grid"):
        evaluate(_toy_evalset(), proto)


def test_base_is_abstract():
    with pytest.raises(TypeError):
        Protocol(name="x", version="0", description="", gating=GATED)  # type: ignore[abstract]

    @dataclass(frozen=True)
    class Incomplete(Protocol):
        def pair_values(self, pred, gt, pi, gi, symmetric, progress=None):
            raise AssertionError

    with pytest.raises(TypeError):
        Incomplete(name="x", version="0", description="", gating=GATED)


def test_gating_views_and_variants():
    assert UNGATED_REPORT_GATED.variants() == {"pose": False, "pose_gated": True}
    assert GATED.variants() == {"pose": True}
    assert Gating(headline=True, report_gated=True).variants() == {"pose": True}
    ex, nf = get_protocol("exact"), get_protocol("nocs-fixed")
    assert (ex.gate_pose, ex.report_gated, ex.gate_iou) == (False, True, 0.1)
    assert (nf.gate_pose, nf.report_gated, nf.gate_iou) == (True, False, 0.1)


@dataclass(frozen=True)
class ScoresIgnored(LegacyProtocol):
    """``nocs-fixed`` with every submitted score read as 1.0 (one small override)."""

    def prepare_predictions(self, pred: BoxTable) -> BoxTable:
        out = pred.take(np.arange(len(pred)))
        out.score = np.ones(len(pred))
        return out


def test_scores_ignoring_subclass_equals_nocs_fixed_on_unit_scores():
    es = results_to_evalset(make_results(4, n_images=8, max_objects=4))
    base = get_protocol("nocs-fixed")
    proto = ScoresIgnored(name="nocs-fixed-unit", version="0", description="test",
                          gating=base.gating, threshold_rule=base.threshold_rule,
                          tie_rule=base.tie_rule, axis=1)
    unit_pred = es.pred.take(np.arange(len(es.pred)))
    unit_pred.score = np.ones(len(unit_pred))
    unit = EvalSet(es.dataset, es.categories, list(es.frames), es.gt, unit_pred, dict(es.counts))
    a, b = evaluate(es, proto), evaluate(unit, base)
    for k in ("ap", "acc", "recall"):
        np.testing.assert_array_equal(a.iou[k], b.iou[k])
        np.testing.assert_array_equal(a.pose[k], b.pose[k])
    # The original scores matter under nocs-fixed itself (else the test proves nothing).
    c = evaluate(es, base)
    assert not np.array_equal(np.nan_to_num(c.iou["ap"]), np.nan_to_num(b.iou["ap"]))
    # The fingerprint stays that of the submitted predictions.
    assert a.predictions_sha256 == c.predictions_sha256 != b.predictions_sha256
