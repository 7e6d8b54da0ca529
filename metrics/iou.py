"""Exact IoU of oriented 3D boxes. (Placeholder: being written.)"""


def iou_3d(R1, t1, size1, R2, t2, size2):
    raise NotImplementedError


def iou_3d_symmetric(R1, t1, size1, R2, t2, size2, axis="y"):
    raise NotImplementedError


def intersection_volume_3d(R1, t1, size1, R2, t2, size2):
    raise NotImplementedError
