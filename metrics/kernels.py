"""Which optional compiled kernels are used (``docs/performance.md``, "Compiled kernels").

``metrics._iou_c`` (the exact box IoU) and ``metrics._kernels_c`` (the greedy matching and the
legacy AP rows of the scoring path) are built by ``setup.py`` when a C compiler is there; the
numpy / Python code they replace is the reference, and is used when a kernel is not built or
the environment asks for it: ``POSEBENCH_KERNEL=numpy`` keeps every numpy path,
``POSEBENCH_IOU_KERNEL=numpy`` only the IoU's. The variables are read when a kernel is first
asked for (each user caches its answer in its own ``_KERNEL``).
"""
from __future__ import annotations

import importlib
import os

#: kernel module -> the environment variables whose value ``numpy`` turns it off
_SWITCHES = {"_iou_c": ("POSEBENCH_KERNEL", "POSEBENCH_IOU_KERNEL"),
             "_kernels_c": ("POSEBENCH_KERNEL",)}


def numpy_forced(name: str) -> bool:
    """Whether the environment keeps the numpy path instead of kernel ``name``."""
    return any(os.environ.get(var, "").strip().lower() == "numpy" for var in _SWITCHES[name])


def load(name: str):
    """The compiled module ``metrics.<name>``, or ``None`` (not built, or turned off)."""
    if numpy_forced(name):
        return None
    try:
        return importlib.import_module(f"metrics.{name}")
    except ImportError:
        return None
