"""Umeyama similarity alignment and RANSAC. (Placeholder: being written.)"""


class RansacResult:
    pass


def umeyama(src, dst, with_scale=True):
    raise NotImplementedError


def ransac_umeyama(src, dst, *, seed, **kwargs):
    raise NotImplementedError
