"""metrics: pure geometry and scoring math for category-level pose evaluation.

numpy/scipy only, float64, no file I/O, importable without torch.

Convention (for the whole package):
    Pose ``x_cam = R @ x_obj + t`` (column vectors), OpenCV camera (x right, y down, z forward),
    metres. A box is ``(R, t, size)`` with ``size`` the full extents along the object's x, y, z
    axes, centred at ``t``. Batched functions take leading dimensions: ``R (..., 3, 3)``,
    ``t (..., 3)``, ``size (..., 3)``, and broadcast them. Legacy (NOCS-lineage) functions take
    the legacy 4x4 matrices ``RT (..., 4, 4)`` whose 3x3 block may be ``s * R``.
"""
# Submodules are imported on first use (PEP 562): ``import metrics`` costs nothing, and the
# scoring path does not pay for scipy.spatial (metrics.shape) or the alignment code. Every
# public name maps to its submodule; ``from metrics import iou_3d`` works as before.
_LAZY = {
    "iou_3d": "iou", "iou_3d_symmetric": "iou", "iou_3d_symmetry": "iou",
    "intersection_volume_3d": "iou",
    "legacy_iou_axis0": "legacy", "legacy_iou_axis1": "legacy", "legacy_pose_error": "legacy",
    "argsort_numpy1": "legacy_sort", "argsort_numpy1_desc": "legacy_sort",
    "rotation_error_deg": "rotation", "rotmat_geodesic_distance": "rotation",
    "Symmetry": "symmetry",
    "translation_error_cm": "rotation",
    "RansacResult": "alignment", "ransac_umeyama": "alignment",
    "ransac_umeyama_batch": "alignment", "umeyama": "alignment",
    "accuracy": "ap", "average_precision_coco": "ap", "average_precision_voc": "ap",
    "accuracy_completeness": "shape", "chamfer_distance": "shape", "chamfer_l2_mean": "shape",
    "chamfer_nocs_x1e3": "shape", "fscore": "shape", "nearest_distances": "shape",
    "nocs_normalize": "shape", "pose_shape_correct": "shape", "sample_surface": "shape",
}


def __getattr__(name):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'metrics' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f"metrics.{mod}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "iou_3d",
    "iou_3d_symmetric",
    "iou_3d_symmetry",
    "intersection_volume_3d",
    "legacy_iou_axis0",
    "legacy_iou_axis1",
    "legacy_pose_error",
    "argsort_numpy1",
    "argsort_numpy1_desc",
    "rotation_error_deg",
    "Symmetry",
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
