"""The headline metric keys: the one definition (no numpy, so table code can import it).

``HEADLINE[key]`` is ``("iou", threshold)`` or ``("pose", degrees, cm)``; the order is the column
order of every report, table, published CSV and leaderboard. :mod:`posebench.protocols.base`,
:mod:`posebench.scoring.report`, :mod:`posebench.published` and :mod:`posebench.tables` read
these names from here.
"""
from __future__ import annotations

#: The eight headline columns: key -> ("iou", iou) or ("pose", deg, cm).
HEADLINE: dict[str, tuple] = {
    "iou25": ("iou", 0.25),
    "iou50": ("iou", 0.50),
    "iou75": ("iou", 0.75),
    "5deg2cm": ("pose", 5.0, 2.0),
    "5deg5cm": ("pose", 5.0, 5.0),
    "10deg2cm": ("pose", 10.0, 2.0),
    "10deg5cm": ("pose", 10.0, 5.0),
    "10deg10cm": ("pose", 10.0, 10.0),
}
#: The headline keys in column order.
HEADLINE_KEYS: tuple[str, ...] = tuple(HEADLINE)
#: The pose keys among them.
POSE_KEYS: tuple[str, ...] = tuple(k for k, v in HEADLINE.items() if v[0] == "pose")
