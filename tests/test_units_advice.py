"""A box in centimetres is diagnosed as centimetres, one in millimetres as millimetres, and an
ambiguous one names both (never "divide by 1000" for centimetres)."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from posebench.formats.checks import (PLAUSIBLE_DISTANCE_M, PLAUSIBLE_EXTENT_M, box_problems,
                                      unit_advice)

CM = "this looks like centimetres; posebench expects metres (divide by 100)"
MM = "this looks like millimetres; posebench expects metres (divide by 1000)"
BOTH = ("this looks like centimetres (divide by 100) or millimetres (divide by 1000); posebench "
        "expects metres")


@pytest.mark.parametrize("size, t, want_size, want_t", [
    ([8.15, 19.05, 8.15], [0.0, 0.0, 0.6], CM, None),           # a bottle in cm (the reported case)
    ([81.5, 190.5, 81.5], [0.0, 0.0, 0.6], BOTH, None),          # 1.9 m or 19 cm: cannot tell
    ([81.5, 190.5, 81.5], [0.0, 0.0, 2000.0], MM, MM),           # 2 m away, not 20: millimetres
    ([8.15, 19.05, 8.15], [0.0, 0.0, 60.0], CM, CM),             # a row entirely in cm
    ([0.08, 0.19, 0.08], [0.0, 0.0, 60.0], None, CM),            # 60 m or 6 cm away: 0.6 m
    ([0.08, 0.19, 0.08], [0.0, 0.0, 1500.0], None, MM),
])
def test_the_unit_is_inferred_from_the_row(size, t, want_size, want_t):
    probs = {f: m for _, f, m in box_problems(np.eye(3)[None], np.array([t]), np.array([size]))}
    assert (probs.get("size") is None) == (want_size is None), probs
    assert (probs.get("t") is None) == (want_t is None), probs
    if want_size:
        assert probs["size"].endswith(want_size), probs["size"]
    if want_t:
        assert probs["t"].endswith(want_t), probs["t"]


def test_unit_advice_closed_form():
    assert unit_advice((19.05, PLAUSIBLE_EXTENT_M)) == CM
    assert unit_advice((1500.0, PLAUSIBLE_EXTENT_M)) == MM
    assert unit_advice((60.0, PLAUSIBLE_EXTENT_M)) == BOTH
    assert unit_advice((1e9, PLAUSIBLE_DISTANCE_M)) == BOTH        # neither fits: both named
    assert unit_advice((60.0, PLAUSIBLE_EXTENT_M), (80.0, PLAUSIBLE_DISTANCE_M)) == CM


def test_the_cli_line_for_centimetres(tmp_path):
    eye = "1 0 0 0 1 0 0 0 1"
    (tmp_path / "p").mkdir()
    (tmp_path / "p" / "predictions.csv").write_text(
        "image_id,category,score,R,t,size\n" f"bottle/0001/1/0,bottle,1,{eye},0 0 0.6,8.15 19.05 8.15\n")
    r = subprocess.run([sys.executable, "-m", "posebench", "validate", str(tmp_path / "p"),
                        "--dataset", "wild6d"], capture_output=True, text=True)
    assert r.returncode != 0
    assert ("row 1, field 'size': box extents [8.15 19.05 8.15] exceed 5 m: " + CM) in r.stdout + r.stderr
