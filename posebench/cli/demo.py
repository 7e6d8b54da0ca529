"""``posebench demo``: the main job end to end on embedded default data.

Until the harness and the synthetic benchmark land, it scores a tiny generated example with the
metrics core (exact IoU against the legacy NOCS variants) so that ``make demo`` does real work.
"""
from __future__ import annotations


def register(sub):
    p = sub.add_parser("demo", help="run the end-to-end demo on embedded default data")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    import numpy as np

    import metrics
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(args.seed)
    n = 8
    size = rng.uniform(0.05, 0.3, size=(n, 3))
    R_gt = Rotation.random(n, random_state=args.seed).as_matrix()
    t_gt = rng.uniform([-0.3, -0.3, 0.5], [0.3, 0.3, 1.5], size=(n, 3))
    dR = Rotation.from_rotvec(rng.normal(scale=np.deg2rad(8), size=(n, 3))).as_matrix()
    R_pr = dR @ R_gt
    t_pr = t_gt + rng.normal(scale=0.02, size=(n, 3))
    s_pr = size * rng.uniform(0.85, 1.15, size=(n, 3))

    iou = metrics.iou_3d(R_pr, t_pr, s_pr, R_gt, t_gt, size)
    rot = metrics.rotation_error_deg(R_pr, R_gt)
    tra = metrics.translation_error_cm(t_pr, t_gt)
    print("Tiny generated example: 8 boxes, prediction = GT perturbed by ~8 deg, ~2 cm, ~15 % size")
    print(f"{'#':>2} {'exact IoU':>9} {'rot deg':>8} {'trans cm':>8}")
    for i in range(n):
        print(f"{i:>2} {iou[i]:9.4f} {rot[i]:8.2f} {tra[i]:8.2f}")
    return 0
