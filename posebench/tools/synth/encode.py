"""Image encoding shared by the layout writers of ``posebench synth --layout``."""
from __future__ import annotations

import numpy as np

from posebench.errors import PosebenchError

__all__ = ["png_bytes"]


def png_bytes(img: np.ndarray) -> bytes:
    """The PNG file of ``img`` (``(H, W)`` or ``(H, W, 3)`` BGR, uint8 or uint16), lossless."""
    import cv2

    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise PosebenchError("PNG encoding failed")
    return buf.tobytes()
