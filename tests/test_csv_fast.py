"""The CSV fast path (``posebench.formats.csv_fast``): the careful reader's results on the files
it takes, and the careful reader's very errors on every file it hands over.

The size threshold is lowered to 0 here so that small files take the fast path; "careful" is the
same read with the threshold out of reach.
"""
from __future__ import annotations

import struct
from functools import partial

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import posebench.formats.csv_fast as csv_fast
from posebench.datasets.ids import canonical_image_id
from posebench.errors import PosebenchError
from posebench.formats.predictions import read_csv
from posebench.testing.workloads import random_box_table

WILD = partial(canonical_image_id, "wild6d")
CATS = ("bottle", "bowl", "camera", "laptop", "mug")
EYE = "1 0 0 0 1 0 0 0 1"
HEADER = "image_id,category,score,R,t,size"


def _read(path, fast: bool, monkeypatch, block: int = 32 << 20, **kw):
    """``read_csv`` with the fast path allowed (``fast``, in blocks of ``block`` bytes) or out
    of reach; also returns whether the fast path produced the result."""
    monkeypatch.setattr(csv_fast, "FAST_MIN_BYTES", 0 if fast else 1 << 62)
    monkeypatch.setattr(csv_fast, "BLOCK_BYTES", block)
    used = []
    real = csv_fast.fast_columns

    def spy(*a):
        got = real(*a)
        used.append(got is not None)
        return got

    monkeypatch.setattr(csv_fast, "fast_columns", spy)
    try:
        return read_csv(path, **kw), bool(used and used[0])
    finally:
        monkeypatch.setattr(csv_fast, "fast_columns", real)


def _same_tables(a, b):
    for k in a.__dataclass_fields__:
        x, y = getattr(a, k), getattr(b, k)
        if x is None or y is None:
            assert x is None and y is None, k
            continue
        assert x.dtype == y.dtype and x.shape == y.shape, k
        if x.dtype.kind == "f":  # bit for bit (NaN and -0.0 included)
            assert np.array_equal(x.view(np.int64), y.view(np.int64)), k
        else:
            assert (x == y).all(), k


def _wild_table(n, seed):
    tab = random_box_table(n, seed=seed)
    rng = np.random.default_rng(seed)
    ids = [f"{CATS[i % 5]}/{1 + int(rng.integers(0, 9)):04d}/1/{int(rng.integers(0, 500))}"
           for i in range(n)]
    return tab, ids, [CATS[i % 5] for i in range(n)]


def _text(tab, ids, cats, fmt=repr, order=("image_id", "category", "score", "R", "t", "size"),
          eol="\n", header=None):
    lines = [header if header is not None else ",".join(order)]
    for i in range(len(ids)):
        cell = {"image_id": ids[i], "category": cats[i], "score": fmt(float(tab.score[i])),
                "R": " ".join(map(fmt, tab.R[i].ravel().tolist())),
                "t": " ".join(map(fmt, tab.t[i].tolist())),
                "size": " ".join(map(fmt, tab.size[i].tolist()))}
        lines.append(",".join(cell[c.lower()] if c.lower() in cell else cell[c] for c in order))
    return eol.join(lines) + eol


@settings(max_examples=20, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])  # _read sets both ways
@given(st.integers(1, 60), st.integers(0, 10_000), st.permutations(range(6)), st.booleans(),
       st.sampled_from(["repr", "short", "exp"]), st.sampled_from([1, 200, 1000, 32 << 20]))
def test_fast_path_reads_what_the_careful_reader_reads(tmp_path_factory, monkeypatch, n, seed,
                                                       perm, crlf, style, block):
    """Any well-formed file (column order, header case, CRLF, number spellings, blank lines,
    read in one block or many) takes the fast path and gives the careful reader's table bit
    for bit."""
    tab, ids, cats = _wild_table(n, seed)
    cols = ["image_id", "category", "score", "R", "t", "size"]
    order = [cols[i] for i in perm]
    fmt = {"repr": repr, "short": lambda x: f"{x:.6g}", "exp": lambda x: f"{x:.17e}"}[style]
    header = ",".join(c.upper() if k % 2 else c for k, c in enumerate(order))
    p = tmp_path_factory.mktemp("fast") / "p.csv"
    eol = "\r\n" if crlf else "\n"
    lines = _text(tab, ids, cats, fmt, order, eol, header).split(eol)
    if n > 3:  # blank lines (skipped and not counted), a run of them too
        lines[2:2] = [""]
        lines[n // 2:n // 2] = [""] * 40
    p.write_bytes(eol.join(lines).encode())
    (fast, info_f), used = _read(p, True, monkeypatch, block, categories=CATS, image_id=WILD)
    (slow, info_s), _ = _read(p, False, monkeypatch, categories=CATS, image_id=WILD)
    assert used, "a well-formed file takes the fast path"
    assert info_f == info_s and len(fast) == n
    _same_tables(fast, slow)


def test_fast_path_floats_are_those_of_float(tmp_path, monkeypatch):
    """Every number the fast path parses is ``float()`` of its text, bit for bit: random bit
    patterns written with repr, long digit strings, subnormals, halfway-looking cases."""
    rng = np.random.default_rng(3)
    toks = [repr(x) for x in struct.unpack("4000d", rng.bytes(8 * 4000)) if np.isfinite(x)]
    toks = [t for t in toks if 0 < abs(float(t)) < 1e300 and abs(float(t)) > 1e-300]
    digits = ["".join(rng.choice(list("0123456789"), int(rng.integers(1, 40)))) for _ in range(3000)]
    toks += [f"{d[:len(d) // 2]}.{d[len(d) // 2:]}e{int(rng.integers(-300, 290))}" for d in digits]
    toks += ["0.00000000000001953", "2.2250738585072011e-308", "9007199254740993", "0.1", ".5",
             "5.", "+1", "1E5", "4.9406564584124654e-300"]
    toks = [t for t in toks if np.isfinite(float(t)) and float(t) != 0.0]
    near = [abs(float(t)) < 5 for t in toks]  # a translation within the plausible range
    lines = [HEADER]
    for k, tok in enumerate(toks):  # each token as the score and (near ones) a translation
        lines.append(f"mug/0001/1/{k},mug,{tok},{EYE},{tok if near[k] else '0'} 0 1,0.1 0.1 0.1")
    p = tmp_path / "p.csv"
    p.write_text("\n".join(lines) + "\n")
    (tab, _), used = _read(p, True, monkeypatch, categories=CATS, image_id=WILD)
    assert used
    want = np.array([float(t) for t in toks])
    assert np.array_equal(tab.score.view(np.int64), want.view(np.int64))
    want_t = np.where(near, want, 0.0)
    assert sum(near) > 1000 and np.array_equal(tab.t[:, 0].view(np.int64), want_t.view(np.int64))


GOOD = f"mug/0001/1/0,mug,0.5,{EYE},0 0 1,0.1 0.2 0.1"

#: (name, text of the file): files the fast path must hand over to the careful reader.
HANDED_OVER = [
    ("empty cell", f"{HEADER}\n{GOOD}\nmug/0001/1/1,mug,,{EYE},0 0 1,0.1 0.2 0.1\n"),
    ("extra field", f"{HEADER}\n{GOOD}\n{GOOD},x\n"),
    ("missing field", f"{HEADER}\n{GOOD}\nmug/0001/1/1,mug,0.5,{EYE},0 0 1\n"),
    ("short vector", f"{HEADER}\n{GOOD}\nmug/0001/1/1,mug,0.5,1 0 0 0 1 0 0 0,0 0 1,0.1 0.2 0.1\n"),
    ("long vector", f"{HEADER}\n{GOOD}\nmug/0001/1/1,mug,0.5,{EYE},0 0 1 2,0.1 0.2 0.1\n"),
    ("two spaces", f"{HEADER}\n{GOOD}\nmug/0001/1/1,mug,0.5,{EYE},0  0 1,0.1 0.2 0.1\n"),
    ("not a number", f"{HEADER}\n{GOOD}\nmug/0001/1/1,mug,abc,{EYE},0 0 1,0.1 0.2 0.1\n"),
    ("underscore", f"{HEADER}\n{GOOD}\nmug/0001/1/1,mug,1_0,{EYE},0 0 1,0.1 0.2 0.1\n"),
    ("nan", f"{HEADER}\n{GOOD}\nmug/0001/1/1,mug,nan,{EYE},0 0 1,0.1 0.2 0.1\n"),
    ("inf", f"{HEADER}\n{GOOD}\nmug/0001/1/1,mug,0.5,{EYE},0 0 inf,0.1 0.2 0.1\n"),
    ("overflow", f"{HEADER}\n{GOOD}\nmug/0001/1/1,mug,1e400,{EYE},0 0 1,0.1 0.2 0.1\n"),
    ("bad rotation", f"{HEADER}\n{GOOD}\nmug/0001/1/1,mug,0.5,2 0 0 0 1 0 0 0 1,0 0 1,0.1 0.2 0.1\n"),
    ("negative size", f"{HEADER}\n{GOOD}\nmug/0001/1/1,mug,0.5,{EYE},0 0 1,0.1 -0.2 0.1\n"),
    ("unknown category", f"{HEADER}\n{GOOD}\nmug/0001/1/1,can,0.5,{EYE},0 0 1,0.1 0.2 0.1\n"),
    ("empty category", f"{HEADER}\n{GOOD}\nmug/0001/1/1,,0.5,{EYE},0 0 1,0.1 0.2 0.1\n"),
    ("bad image id", f"{HEADER}\n{GOOD}\nmug-0001,mug,0.5,{EYE},0 0 1,0.1 0.2 0.1\n"),
    ("empty image id", f"{HEADER}\n{GOOD}\n,mug,0.5,{EYE},0 0 1,0.1 0.2 0.1\n"),
    ("tab", f"{HEADER}\n{GOOD}\nmug/0001/1/1,mug,\t0.5,{EYE},0 0 1,0.1 0.2 0.1\n"),
    ("quotes", f'{HEADER}\n{GOOD}\n"mug/0001/1/1",mug,0.5,"{EYE}",0 0 1,0.1 0.2 0.1\n'),
    ("non-ascii", f"{HEADER}\n{GOOD}\nmug/0001/1/1,mug,0.5,{EYE},0 0 1,0.1 0.2 0.\u0661\n"),
    ("blank-looking line", f"{HEADER}\n{GOOD}\n   \n{GOOD.replace('/0,', '/2,')}\n"),
    ("lone CR", f"{HEADER}\r{GOOD}\r"),
    ("leading blank line", f"\n{HEADER}\n{GOOD}\n"),
    ("spaced header", f"image_id, category,score,R,t,size\n{GOOD}\n"),
    ("extra column", f"{HEADER},note\n{GOOD},x\n"),
    ("time column", f"{HEADER},time\n{GOOD},0.1\n"),
    ("duplicate column", f"{HEADER},score\n{GOOD},0.5\n"),
    ("missing column", f"image_id,category,score,R,t\nmug/0001/1/0,mug,0.5,{EYE},0 0 1\n"),
    ("header only", f"{HEADER}\n"),
]


@pytest.mark.parametrize("name,text", HANDED_OVER, ids=[h[0] for h in HANDED_OVER])
def test_any_problem_hands_the_file_to_the_careful_reader(tmp_path, monkeypatch, name, text):
    """The fast path declines; the error (or the table) is the careful reader's, raised or
    collected."""
    p = tmp_path / "p.csv"
    p.write_bytes(text.encode("utf-8"))
    for problems, block in ((None, 32 << 20), ([], 32 << 20), (None, 100)):
        got = {}
        for fast in (True, False):
            kw = dict(categories=CATS, image_id=WILD)
            if problems is not None:
                kw["problems"] = []
            try:
                (tab, info), used = _read(p, fast, monkeypatch, block, **kw)
                got[fast] = ("ok", [str(e) for e in kw.get("problems", [])], info, tab)
            except PosebenchError as err:
                got[fast] = ("error", str(err), None, None)
                used = False
            assert not (fast and used), f"{name}: the fast path took a file with a problem"
        assert got[True][:3] == got[False][:3], name
        if got[True][3] is not None:
            _same_tables(got[True][3], got[False][3])


def test_the_good_rows_of_the_hand_over_cases_take_the_fast_path(tmp_path, monkeypatch):
    """The cases above fail because of their one bad line: the same file without it is taken
    (the test of the hand-over can fail)."""
    p = tmp_path / "p.csv"
    p.write_text(f"{HEADER}\n{GOOD}\n{GOOD.replace('/0,', '/1,')}\n")
    (tab, info), used = _read(p, True, monkeypatch, categories=CATS, image_id=WILD)
    assert used and len(tab) == 2 and info == {"rows": 2, "notes": []}
    assert tab.source.tolist() == [f"{p}:1", f"{p}:2"]


def test_small_files_do_not_import_pandas(tmp_path):
    """Below the size threshold the careful reader alone reads (no pandas import)."""
    import subprocess
    import sys

    p = tmp_path / "p.csv"
    p.write_text(f"{HEADER}\n{GOOD}\n")
    code = ("import sys; from posebench.formats.predictions import read_csv; "
            f"read_csv({str(p)!r}); assert 'pandas' not in sys.modules")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
