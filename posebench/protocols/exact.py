"""Protocol ``exact`` (the default): posebench's own, geometrically exact evaluation.

- Symmetry: each GT's symmetry label (:mod:`metrics.symmetry`; ``BoxTable.symmetry``, default
  :func:`posebench.categories.default_symmetry`: ``"y"`` for bottle, bowl, can and a mug whose
  handle is not visible, ``"none"`` otherwise). Every label but ``"any"`` is scored; ``"any"``
  (every rotation) is refused, as no certified maximum IoU over all rotations exists here.
- IoU: the exact volume IoU of the oriented boxes (``metrics.iou_3d``), maximised over the
  prediction turned by the GT's symmetries (``metrics.iou_3d_symmetry``): for a continuous
  label about axis ``a`` the certified maximum over rotations of the prediction about its own
  ``a`` axis (``metrics.iou_3d_symmetric``; ``"y"`` as before), for a discrete label the maximum
  over its rotation set. Computed from the metric ``R, t, size`` columns, in float64. Pairs
  whose circumscribed spheres do not overlap have IoU 0 and are not evaluated further.
- Rotation error: ``metrics.rotation_error_deg`` with the label (stable, exact at 0; ``"y"``:
  the angle between the y axes; ``"y+flip"``: that or its supplement, whichever is smaller; a
  discrete label: the minimum over its set); translation error ``metrics.translation_error_cm``.
- Threshold rule: a pair may match at IoU threshold ``t`` iff ``IoU >= t`` and ``IoU > 0``
  (boxes that do not overlap never match); at pose threshold ``(d, c)`` iff ``deg <= d`` and
  ``cm <= c``.
- No gating: every GT is in the denominator and every prediction is ranked for the pose numbers.
  The gated variant (pose matching over the predictions and GTs matched at IoU 0.1 only, as the
  NOCS lineage does) is reported under separate keys.
- Tie policy: the greedy matching processes the predictions of an image and category by
  descending score, equal scores ordered by box content (``t``, then ``size``, then ``R``,
  lexicographically); a prediction tries GTs by descending IoU (ascending ``deg + cm`` for pose),
  equal values ordered by GT content. Equal-content boxes are interchangeable, so no result
  depends on row or file order. The AP groups equal scores (``metrics.average_precision_voc``
  with ``legacy=False``): precision/recall points only at group boundaries.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from posebench.protocols.base import (UNGATED_REPORT_GATED, Protocol, against,
                                      chunked_pair_values, content_keys)
from posebench.records import BoxTable

_CHUNK = 2048


@dataclass(frozen=True)
class ExactProtocol(Protocol):
    """The ``exact`` protocol (see the module docstring)."""

    def pair_values(self, pred: BoxTable, gt: BoxTable, pi, gi, symmetry, progress=None):
        import metrics
        from metrics.symmetry import parse

        from posebench.errors import PosebenchError

        labels = np.asarray(symmetry, dtype=object).reshape(-1)
        parsed = {}
        for lab in set(labels.tolist()):
            try:
                parsed[lab] = parse(lab)
            except ValueError as exc:
                raise PosebenchError(str(exc), field="symmetry") from None
            if parsed[lab].kind == "any":
                n = int((labels == lab).sum())
                raise PosebenchError(
                    f"protocol exact: {n} pair{'s' if n != 1 else ''} of a ground truth labelled "
                    f"'any' (every rotation is a symmetry): its maximum IoU over all rotations "
                    f"is not computed; label the object with an axis (e.g. 'y+flip')",
                    field="symmetry")

        def compute(sl):
            p, g, lab = pi[sl], gi[sl], labels[sl]
            R1, t1, s1 = pred.R[p], pred.t[p], pred.size[p]
            R2, t2, s2 = gt.R[g], gt.t[g], gt.size[g]
            # Circumscribed spheres disjoint (or touching) -> no overlap -> IoU 0.
            dist = np.linalg.norm(t1 - t2, axis=-1)
            reach = 0.5 * (np.linalg.norm(s1, axis=-1) + np.linalg.norm(s2, axis=-1))
            near = dist < reach
            v = np.zeros(len(p))
            d = np.zeros(len(p))
            # one batch per label (labels in a fixed order: "none" and "y" are the plain and
            # the y-symmetric batches of before)
            for key in sorted(set(lab.tolist()), key=lambda k: str(parsed[k].text())):
                sym = parsed[key]
                sel = lab == key
                mask = near & sel
                if mask.any():
                    v[mask] = metrics.iou_3d_symmetry(R1[mask], t1[mask], s1[mask],
                                                      R2[mask], t2[mask], s2[mask], sym)
                d[sel] = metrics.rotation_error_deg(R1[sel], R2[sel], symmetry=sym)
            return v, d, metrics.translation_error_cm(t1, t2)

        return chunked_pair_values(len(pi), _CHUNK, compute, progress)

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
        return (np.asarray(gt_rank), np.asarray(deg) + np.asarray(cm))

    def pred_sort_keys(self, pred):
        return content_keys(pred) + (-pred.score,)

    def gt_sort_keys(self, gt):
        return content_keys(gt)

    def average_precision(self, scores, is_tp, n_gt):
        import metrics

        return np.asarray(metrics.average_precision_voc(scores, is_tp, n_gt, legacy=False),
                          dtype=np.float64)


PROTOCOL = ExactProtocol(
    name="exact",
    version="1.0",
    description="exact oriented-box IoU with continuous symmetry, stable rotation error, "
                "every GT counted (no gating), order-independent ties",
    gating=UNGATED_REPORT_GATED,
    threshold_rule="IoU: match iff IoU >= t and IoU > 0; pose: match iff deg <= d and cm <= c; "
                   "no gating (gated variant reported separately)",
    tie_rule="matching: descending score, equal scores by box content (t, size, R); candidate "
             "GTs by descending IoU / ascending deg+cm, equal values by GT content; AP: equal "
             "scores form one group (points only at group boundaries)",
)
