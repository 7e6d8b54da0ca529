"""The score file's own writers against their definitions: ``posebench.scoring.report.dumps``
is ``json.dumps(report, indent=1, allow_nan=False)`` character for character, and the records'
runs of thresholds (``posebench.scoring.records._rle``) are those of a plain loop."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from posebench.scoring.records import _rle
from posebench.scoring.report import dumps

_json = st.recursive(
    st.none() | st.booleans() | st.integers(-10 ** 20, 10 ** 20)
    | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=6),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=4), inner,
                                                                 max_size=5),
    max_leaves=30)


@settings(max_examples=200, deadline=None)
@given(_json)
def test_dumps_is_json_dumps_with_indent_1(value):
    assert dumps(value) == json.dumps(value, indent=1, allow_nan=False)


def test_dumps_of_a_report_and_of_rows_of_floats():
    from posebench.scoring import evaluate, to_json
    from posebench.testing.workloads import real275_like_results
    from test_scoring_reference import results_to_evalset

    results, frames = real275_like_results(1, 30)
    report = to_json(evaluate(results_to_evalset(results, frame_ids=frames), "nocs"))
    assert dumps(report) == json.dumps(report, indent=1, allow_nan=False)
    rows = {"a": [[1.5, -0.0, 5e-324, 1e300], [None, 2.0]], "b": (0.1, 0.2), "é": [True, 3]}
    assert dumps(rows) == json.dumps(rows, indent=1, allow_nan=False)


@pytest.mark.parametrize("bad", [{"a": math.nan}, [1.0, math.inf], [-math.inf], {1: 2.0},
                                 {"a": object()}, {"a": np.int64(3)}])
def test_dumps_leaves_the_rest_to_json(bad):
    """What the writer does not write itself gives json.dumps's text or error."""
    try:
        want = json.dumps(bad, indent=1, allow_nan=False)
    except (TypeError, ValueError) as exc:
        with pytest.raises(type(exc)):
            dumps(bad)
    else:
        assert dumps(bad) == want


def _rle_loop(tp):
    T, M = tp.shape
    out = []
    for p in range(M):
        runs, t = [], 0
        while t < T:
            if tp[t, p]:
                s = t
                while t < T and tp[t, p]:
                    t += 1
                runs.append(f"{s}:{t}")
            else:
                t += 1
        out.append(",".join(runs) if runs else "-")
    return " ".join(out)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 10 ** 6), st.integers(0, 25), st.integers(0, 30))
def test_rle_equals_a_plain_loop(seed, T, M):
    rng = np.random.default_rng(seed)
    tp = rng.random((T, M)) < rng.random()
    assert _rle(tp) == _rle_loop(tp)
