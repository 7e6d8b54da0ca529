"""The optional compiled kernels (``metrics._iou_c``: the exact box IoU; ``metrics._kernels_c``:
the greedy matching and the legacy AP rows of the scoring path; ``docs/performance.md``).

Everything else is in pyproject.toml. The extensions are optional: without a C compiler the
install goes on without them and the numpy paths (the reference) are used. Build them in a
checkout with ``python setup.py build_ext --inplace``.
"""
from setuptools import Extension, setup

# no contraction of a * b + c into one rounding: the kernels round as numpy does
_FLAGS = ["-O3", "-ffp-contract=off", "-fno-fast-math"]

setup(ext_modules=[
    Extension("metrics._iou_c", ["metrics/_iou_c.c"], optional=True, extra_compile_args=_FLAGS),
    Extension("metrics._kernels_c", ["metrics/_kernels_c.c"], optional=True,
              extra_compile_args=_FLAGS),
])
