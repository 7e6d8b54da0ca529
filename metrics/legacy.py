"""Legacy NOCS-lineage box "IoU" and pose errors. (Placeholder: being written.)"""


def legacy_iou_axis0(RT1, size1, RT2, size2, symmetric=False):
    raise NotImplementedError


def legacy_iou_axis1(RT1, size1, RT2, size2, symmetric=False):
    raise NotImplementedError


def legacy_pose_error(RT1, RT2, symmetric=False, clip=True):
    raise NotImplementedError
