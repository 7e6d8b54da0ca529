"""The ``exact`` protocol: golden test against the loop reference, rules, symmetry, and the
worked example of ``docs/protocols.md`` (legacy IoU 0.98 where the exact IoU is 0.72)."""
from __future__ import annotations

import math

import numpy as np
import pytest

import metrics
from posebench import categories
from posebench.protocols import get_protocol
from posebench.records import BoxTable, EvalSet
from posebench.scoring import evaluate, score

from test_scoring_reference import exact_compute_map, make_results, results_to_evalset


def _sym(cat, handle):
    return bool(categories.is_symmetric([cat], [handle])[0])


def _compare(got, ref):
    np.testing.assert_allclose(100 * got, 100 * ref[:-1], atol=1e-9, rtol=0)
    with np.errstate(invalid="ignore"):
        np.testing.assert_allclose(100 * np.mean(got, axis=0), 100 * ref[-1], atol=1e-9, rtol=0)


@pytest.mark.parametrize("ties", [False, True])
def test_golden_against_loop_reference(ties):
    es = results_to_evalset(make_results(707 + ties, n_images=8, ties=ties, max_objects=4))
    s = evaluate(es, "exact")
    ref = exact_compute_map(es.frames, es.gt, es.pred, es.categories, _sym)
    _compare(s.iou["ap"], ref["iou_aps"])
    _compare(s.pose["ap"], ref["pose_aps"])
    refg = exact_compute_map(es.frames, es.gt, es.pred, es.categories, _sym, gated=True)
    _compare(s.pose_gated["ap"], refg["pose_aps"])
    assert 0 < np.nanmean(s.iou["ap"][:, 50]) < 1


def test_threshold_rule():
    p = get_protocol("exact")
    iou = np.array([0.0, 0.25, 0.2500001, 0.7])
    # IoU >= t and IoU > 0.
    np.testing.assert_array_equal(p.iou_cond(iou, [0.0, 0.25]),
                                  [[False, True, True, True], [False, True, True, True]])
    # deg <= d and cm <= c, threshold pairs in row-major (degree, cm) order.
    c = p.pose_cond(np.array([5.0, 5.0, 6.0]), np.array([2.0, 2.5, 1.0]), [5, 10], [2, 5])
    np.testing.assert_array_equal(c, [[1, 0, 0], [1, 1, 0], [1, 0, 1], [1, 1, 1]])
    legacy = get_protocol("nocs")
    # The legacy rule is strict for the IoU (0.25 does not pass 0.25) but not for pose.
    np.testing.assert_array_equal(legacy.iou_cond(iou, [0.25]), [[False, False, True, True]])
    np.testing.assert_array_equal(legacy.pose_cond(np.array([5.0]), np.array([2.0]), [5], [2]),
                                  [[True]])
    # A NaN error passes a legacy pose threshold (as in the original), never an exact one.
    assert legacy.pose_cond(np.array([np.nan]), np.array([1.0]), [5], [2])[0, 0]
    assert not p.pose_cond(np.array([np.nan]), np.array([1.0]), [5], [2])[0, 0]


def _one(cat, R_pred, size_pred, t_pred=(0, 0, 1.0), handle=True, size_gt=(0.1, 0.25, 0.06)):
    gt = BoxTable.from_poses(["a"], [cat], np.eye(3)[None], [[0, 0, 1.0]], [size_gt],
                             handle_visible=[handle])
    pred = BoxTable.from_poses(["a"], [cat], np.asarray(R_pred)[None], [t_pred], [size_pred])
    return EvalSet("synth", (cat,), ["a"], gt, pred)


def _Ry(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


@pytest.mark.parametrize("cat,handle,symmetric", [
    ("bottle", True, True), ("bowl", True, True), ("can", True, True),
    ("mug", False, True), ("mug", True, False), ("camera", True, False), ("laptop", True, False),
])
def test_symmetry_about_y_is_forgiven_only_for_symmetric_gt(cat, handle, symmetric):
    size = (0.1, 0.25, 0.06)
    es = _one(cat, _Ry(40), size, handle=handle)
    s = evaluate(es, "exact")
    ap_iou75, ap_0deg = s.iou["ap"][0, 75], s.pose["ap"][0, 0, 1]
    if symmetric:
        assert ap_iou75 == 1.0 and ap_0deg == 1.0  # the same box up to a turn about y
    else:
        assert ap_iou75 == 0.0 and ap_0deg == 0.0
        assert s.pose["ap"][0, 39, 1] == 0.0 and s.pose["ap"][0, 41, 1] == 1.0  # 40 degrees


def test_symmetric_error_does_not_forgive_up_down_flip():
    Rx180 = np.diag([1.0, -1.0, -1.0])
    s = evaluate(_one("bottle", Rx180, (0.1, 0.25, 0.06)), "exact")
    assert s.pose["ap"][0, 60, -1] == 0.0  # 180 degrees between the y axes
    assert s.pose["ap"][0, -1, -1] == 1.0  # at 360 degrees


def test_exact_counts_every_gt_and_reports_gated_variant():
    # One GT well found, one GT with a prediction in the right place but 10 cm too small in
    # every direction (exact IoU < 0.1): the gated variant drops that pair from the pose numbers.
    R = np.eye(3)[None].repeat(2, 0)
    gt = BoxTable.from_poses(["a", "a"], ["laptop"] * 2, R, [[-0.3, 0, 1], [0.3, 0, 1]],
                             [[0.3, 0.2, 0.3]] * 2)
    pred = BoxTable.from_poses(["a", "a"], ["laptop"] * 2, R, [[-0.3, 0, 1], [0.3, 0, 1]],
                               [[0.3, 0.2, 0.3], [0.05, 0.05, 0.05]], score=[0.9, 0.8])
    rep = score(EvalSet("synth", ("laptop",), ["a"], gt, pred), "exact")
    assert rep["metrics"]["laptop"]["5deg2cm"] == pytest.approx(100.0)  # both poses exact
    assert rep["metrics"]["laptop"]["iou25"] == pytest.approx(50.0)
    assert rep["metrics_gated"]["laptop"]["5deg2cm"] == pytest.approx(100.0)
    assert rep["counts"]["pose_gated_gt"]["laptop"] == 1
    assert rep["counts"]["pose_gt"]["laptop"] == 2


# ---------------------------------------------------------------------------------------------
# The worked example of docs/protocols.md
# ---------------------------------------------------------------------------------------------
#: Two 20 x 30 x 20 cm boxes (a camera: no symmetry), 1 m in front of the camera, turned by
#: +17 and -17 degrees about the vertical (y) axis, the second shifted 2.5 mm along x.
EXAMPLE = dict(size=np.array([0.20, 0.30, 0.20]), half_angle_deg=17.0, shift=0.0025)


def _example_boxes():
    e = EXAMPLE
    R1, R2 = _Ry(e["half_angle_deg"]), _Ry(-e["half_angle_deg"])
    t1, t2 = np.array([0, 0, 1.0]), np.array([e["shift"], 0, 1.0])
    return (R1, t1, e["size"]), (R2, t2, e["size"])


def _rt(R, t):
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, t
    return M


def _clip(poly, a, b):
    """Sutherland-Hodgman: keep the part of polygon ``poly`` left of the directed line a->b."""
    def side(p):
        return (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
    out = []
    for i in range(len(poly)):
        p, q = poly[i], poly[(i + 1) % len(poly)]
        sp, sq = side(p), side(q)
        if sp >= 0:
            out.append(p)
        if sp * sq < 0:
            w = sp / (sp - sq)
            out.append((p[0] + w * (q[0] - p[0]), p[1] + w * (q[1] - p[1])))
    return out


def _area(poly):
    return 0.5 * abs(sum(poly[i][0] * poly[(i + 1) % len(poly)][1]
                         - poly[(i + 1) % len(poly)][0] * poly[i][1] for i in range(len(poly))))


def _square_xz(R, t, side):
    # The box's footprint in the camera x-z plane (the boxes are prisms along y), CCW.
    h = side / 2
    pts = [(-h, -h), (h, -h), (h, h), (-h, h)]
    out = [(R[0, 0] * x + R[0, 2] * z + t[0], R[2, 0] * x + R[2, 2] * z + t[2]) for x, z in pts]
    if _area(out) and sum(out[i][0] * out[(i + 1) % 4][1] - out[(i + 1) % 4][0] * out[i][1]
                          for i in range(4)) < 0:
        out = out[::-1]
    return out


def test_worked_example_legacy_098_exact_072():
    (R1, t1, s1), (R2, t2, s2) = _example_boxes()
    legacy = float(metrics.legacy_iou_axis1(_rt(R1, t1), s1, _rt(R2, t2), s2))
    exact = float(metrics.iou_3d(R1[None], t1[None], s1[None], R2[None], t2[None], s2[None])[0])
    # The two numbers the docs state.
    assert round(legacy, 2) == 0.98
    assert round(exact, 2) == 0.72
    assert legacy == pytest.approx(0.980177, abs=1e-6)
    assert exact == pytest.approx(0.719843, abs=1e-6)
    # Independent oracles. Legacy axis 1: IoU of the camera-frame axis-aligned boxes, whose
    # x-z extents are w = 0.2 (cos 17 + sin 17), shifted by d along x.
    a = math.radians(EXAMPLE["half_angle_deg"])
    w, d = 0.2 * (math.cos(a) + math.sin(a)), EXAMPLE["shift"]
    assert legacy == pytest.approx((w - d) / (w + d), abs=1e-12)
    # Exact: both are prisms of height 0.3 along y; intersect the two squares in the x-z plane.
    sq1, sq2 = _square_xz(R1, t1, 0.2), _square_xz(R2, t2, 0.2)
    inter = sq1
    for i in range(4):
        inter = _clip(inter, sq2[i], sq2[(i + 1) % 4])
    v = _area(inter) * 0.3
    assert exact == pytest.approx(v / (2 * 0.2 * 0.3 * 0.2 - v), abs=1e-9)
    # And the axis-0 legacy "IoU" says something else again (it is not a volume).
    ax0 = float(metrics.legacy_iou_axis0(_rt(R1, t1), s1, _rt(R2, t2), s2))
    assert ax0 == pytest.approx(0.547582, abs=1e-6)


def test_worked_example_through_the_protocols():
    (R1, t1, s1), (R2, t2, s2) = _example_boxes()
    gt = BoxTable.from_poses(["a"], ["camera"], R2[None], t2[None], s2[None])
    pred = BoxTable.from_poses(["a"], ["camera"], R1[None], t1[None], s1[None])
    es = EvalSet("synth", ("camera",), ["a"], gt, pred)
    # At IoU 0.75 the legacy-fixed protocol counts a hit, the exact one does not.
    assert score(es, "nocs-fixed")["metrics"]["camera"]["iou75"] == 100.0
    assert score(es, "exact")["metrics"]["camera"]["iou75"] == 0.0
    assert score(es, "exact")["curves"]["ap"]["iou"]["camera"][71] == 100.0
    assert score(es, "exact")["curves"]["ap"]["iou"]["camera"][72] == 0.0
