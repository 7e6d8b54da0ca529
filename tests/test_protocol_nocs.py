"""Golden tests of the legacy protocols ``nocs`` and ``nocs-fixed``.

Expected values come from ``legacy_compute_map`` in ``test_scoring_reference.py``: a slow literal
re-implementation of the NOCS / Shape-Prior ``compute_mAP`` that follows the spec line by line
(loops per image, per class, per threshold), sharing no code with posebench or ``metrics``.
Requirement: the same APs (and SPD's Acc) to 1e-6 in percent, for every class and the mean, on
every threshold of the SPD grids.
"""
from __future__ import annotations

import numpy as np
import pytest

from posebench.protocols import get_protocol
from posebench.scoring import evaluate, score

from test_scoring_reference import legacy_compute_map, make_results, results_to_evalset

AXIS = {"nocs": 0, "nocs-fixed": 1}
TOL = 1e-6  # percent


def _compare(scores, ref):
    got = {
        "iou_aps": scores.iou["ap"], "iou_acc": scores.iou["acc"],
        "pose_aps": scores.pose["ap"], "pose_acc": scores.pose["acc"],
    }
    for key, val in got.items():
        want = ref[key]
        mean = scores.mean({"x": val})["x"]
        np.testing.assert_allclose(100 * val, 100 * want[:-1], atol=TOL, rtol=0, err_msg=key)
        np.testing.assert_allclose(100 * mean, 100 * want[-1], atol=TOL, rtol=0,
                                   err_msg=key + " mean")


@pytest.fixture(scope="module")
def fixtures():
    return {
        "distinct": make_results(101, n_images=14, max_objects=5),
        "ties": make_results(202, n_images=12, ties=True, max_objects=5),
    }


@pytest.mark.parametrize("name", ["nocs", "nocs-fixed"])
@pytest.mark.parametrize("kind", ["distinct", "ties"])
def test_golden_against_literal_reference(fixtures, name, kind):
    res = fixtures[kind]
    ref = legacy_compute_map(res, axis=AXIS[name])
    scores = evaluate(results_to_evalset(res), name)
    # The fixture is not trivial: some APs strictly between 0 and 1, and the pose gating bites.
    assert 0 < np.nanmean(scores.iou["ap"][:, 50]) < 1
    assert (scores.n["pose_gt"] < scores.n["gt"]).any()
    _compare(scores, ref)


def test_golden_wild6d_style_five_categories_all_scores_one():
    # The official Wild6D script: five categories (no can), every score 1.0, handle visible.
    res = make_results(303, n_images=8, max_objects=3)
    for r in res:
        keep = r["pred_class_ids"] != 4
        for k in ("pred_class_ids", "pred_RTs", "pred_scales", "pred_scores"):
            r[k] = r[k][keep]
        keep = r["gt_class_ids"] != 4
        for k in ("gt_class_ids", "gt_RTs", "gt_scales", "gt_handle_visibility"):
            r[k] = r[k][keep]
        r["pred_scores"] = np.ones_like(r["pred_scores"])
        r["gt_handle_visibility"] = np.ones_like(r["gt_handle_visibility"])
    ref = legacy_compute_map(res, axis=1, classes=(1, 2, 3, 5, 6), ious=[0.25, 0.5, 0.75, 0.1],
                             degrees=[5, 10, 360], cms=[2, 5, 10, 100])
    es = results_to_evalset(res, dataset="wild6d",
                            categories=("bottle", "bowl", "camera", "laptop", "mug"))
    rep = score(es, "nocs-fixed")
    names = ("bottle", "bowl", "camera", "laptop", "mug")
    for k, c in enumerate(names + ("mean",)):
        m = rep["metrics"][c]
        for key, want in (("iou25", ref["iou_aps"][k, 0]), ("iou50", ref["iou_aps"][k, 1]),
                          ("iou75", ref["iou_aps"][k, 2]), ("5deg2cm", ref["pose_aps"][k, 0, 0]),
                          ("5deg5cm", ref["pose_aps"][k, 0, 1]),
                          ("10deg2cm", ref["pose_aps"][k, 1, 0]),
                          ("10deg5cm", ref["pose_aps"][k, 1, 1]),
                          ("10deg10cm", ref["pose_aps"][k, 1, 2])):
            if np.isnan(want):
                assert m[key] is None
            else:
                assert m[key] == pytest.approx(100 * want, abs=TOL), (c, key)


def test_axis0_and_axis1_differ_on_the_same_input():
    res = make_results(404, n_images=6, max_objects=3)
    es = results_to_evalset(res)
    a = evaluate(es, "nocs").iou["ap"]
    b = evaluate(es, "nocs-fixed").iou["ap"]
    assert not np.allclose(np.nan_to_num(a), np.nan_to_num(b))


def test_legacy_uses_the_legacy_columns():
    # The legacy protocols read RT/scale (the floats as given), not R/t/size: corrupting the
    # metric columns must not change a legacy number (but changes the exact one).
    res = make_results(505, n_images=6, max_objects=3)
    es = results_to_evalset(res)
    base = score(es, "nocs")["metrics"]
    es.pred.t = es.pred.t + 0.5
    assert score(es, "nocs")["metrics"] == base


def test_nocs_convention_and_metric_convention_give_the_same_numbers():
    # The same boxes written as sR with NOCS-normalised scales or as [R|t] with metric sizes.
    res = make_results(606, n_images=8, max_objects=3)
    es = results_to_evalset(res)
    metric = results_to_evalset(res)
    for tab in (metric.gt, metric.pred):
        tab.RT = tab.RT.copy()
        tab.RT[:, :3, :3] = tab.R
        tab.scale = tab.size.copy()
    for name in ("nocs", "nocs-fixed"):
        a, b = evaluate(es, name), evaluate(metric, name)
        np.testing.assert_allclose(a.iou["ap"], b.iou["ap"], atol=1e-6)
        np.testing.assert_allclose(a.pose["ap"], b.pose["ap"], atol=1e-6)


def test_protocol_metadata():
    for name in ("nocs", "nocs-fixed"):
        p = get_protocol(name)
        assert p.gate_pose and not p.report_gated
        assert p.name == name and p.version
        assert len(p.iou_thresholds) == 101 and p.iou_thresholds[10] == 0.1
        assert list(p.degree_thresholds[-2:]) == [60, 360]
        assert list(p.cm_thresholds[-2:]) == [10, 100]
