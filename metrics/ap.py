"""Average precision and accuracy. (Placeholder: being written.)"""


def average_precision_voc(scores, is_tp, n_gt, **kwargs):
    raise NotImplementedError


def average_precision_coco(scores, is_tp, n_gt, **kwargs):
    raise NotImplementedError


def accuracy(is_tp, n, **kwargs):
    raise NotImplementedError
