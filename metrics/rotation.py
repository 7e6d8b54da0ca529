"""Rotation and translation errors. (Placeholder: being written.)"""


def rotmat_geodesic_distance(R1, R2):
    raise NotImplementedError


def rotation_error_deg(R_pred, R_gt, symmetry="none"):
    raise NotImplementedError


def translation_error_cm(t_pred, t_gt):
    raise NotImplementedError
