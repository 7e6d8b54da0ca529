"""metrics: pure geometry and scoring math for category-level pose evaluation.

numpy/scipy only, float64, no file I/O, importable without torch.

Convention (for the whole package):
    Pose ``x_cam = R @ x_obj + t`` (column vectors), OpenCV camera (x right, y down, z forward),
    metres. A box is ``(R, t, size)`` with ``size`` the full extents along the object's x, y, z
    axes, centred at ``t``. Batched functions take leading dimensions: ``R (..., 3, 3)``,
    ``t (..., 3)``, ``size (..., 3)``, and broadcast them. Legacy (NOCS-lineage) functions take
    the legacy 4x4 matrices ``RT (..., 4, 4)`` whose 3x3 block may be ``s * R``.
"""
from metrics.iou import iou_3d, iou_3d_symmetric, intersection_volume_3d
from metrics.legacy import (
    legacy_iou_axis0,
    legacy_iou_axis1,
    legacy_pose_error,
)
from metrics.legacy_sort import argsort_numpy1, argsort_numpy1_desc
from metrics.rotation import (
    rotation_error_deg,
    rotmat_geodesic_distance,
    translation_error_cm,
)
from metrics.alignment import RansacResult, ransac_umeyama, ransac_umeyama_batch, umeyama
from metrics.ap import accuracy, average_precision_coco, average_precision_voc
from metrics.shape import (
    accuracy_completeness,
    chamfer_distance,
    chamfer_l2_mean,
    chamfer_nocs_x1e3,
    fscore,
    nearest_distances,
    nocs_normalize,
    pose_shape_correct,
    sample_surface,
)

__all__ = [
    "iou_3d",
    "iou_3d_symmetric",
    "intersection_volume_3d",
    "legacy_iou_axis0",
    "legacy_iou_axis1",
    "legacy_pose_error",
    "argsort_numpy1",
    "argsort_numpy1_desc",
    "rotation_error_deg",
    "rotmat_geodesic_distance",
    "translation_error_cm",
    "umeyama",
    "ransac_umeyama",
    "ransac_umeyama_batch",
    "RansacResult",
    "average_precision_voc",
    "average_precision_coco",
    "accuracy",
    "nearest_distances",
    "chamfer_distance",
    "chamfer_nocs_x1e3",
    "chamfer_l2_mean",
    "nocs_normalize",
    "accuracy_completeness",
    "fscore",
    "pose_shape_correct",
    "sample_surface",
]
