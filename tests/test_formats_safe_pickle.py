"""The restricted unpickler: real numpy pickles load, malicious ones are refused and never run."""
from __future__ import annotations

import collections
import io
import os
import pickle
import struct
import sys
import types

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from posebench.errors import PosebenchError
from posebench.formats.safe_pickle import PickleReadError, UnsafePickleError, safe_load, safe_loads


def _sample():
    return {
        "gt_class_ids": np.array([1, 6, 3], dtype=np.int32),
        "gt_RTs": np.tile(np.eye(4, dtype=np.float32), (3, 1, 1)),
        "f64": np.linspace(0, 1, 7),
        "fortran": np.asfortranarray(np.arange(6.0).reshape(2, 3)),
        "bool": np.array([True, False]),
        "u8": np.arange(5, dtype=np.uint8),
        "strs": np.array(["ab", "c"]),
        "rec": np.zeros(2, dtype=[("x", "<f4"), ("y", ">i2")]),
        "empty": np.zeros((0, 4, 4)),
        "scalar_f32": np.float32(1.5),
        "scalar_i64": np.int64(-3),
        "scalar_bool": np.bool_(True),
        "np_str": np.str_("hi"),
        "dtype": np.dtype("<f8"),
        "dtype_struct": np.dtype([("a", "u1"), ("b", "<f8", (2,))]),
        "py": [1, 2.5, "s", None, True, (1, 2), {"k": b"bytes"}],
        "set": {1, 2}, "frozenset": frozenset({"a"}),
        "bytearray": bytearray(b"qq"), "ordered": collections.OrderedDict(a=1, b=2),
        "big": 2 ** 100,
    }


def _assert_same(a, b):
    assert type(a) is type(b), (type(a), type(b))
    if isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape
        assert a.flags.f_contiguous == b.flags.f_contiguous
        if a.dtype == object:
            assert list(a) == list(b)
        else:
            np.testing.assert_array_equal(a, b)
    elif isinstance(a, dict):
        assert list(a) == list(b)
        for k in a:
            _assert_same(a[k], b[k])
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _assert_same(x, y)
    else:
        assert a == b


class _Numpy1Pickler(pickle._Pickler):
    """Writes numpy globals with the numpy 1.x module spelling (``numpy.core.*``)."""

    def save(self, obj, save_persistent_id=True):
        # keep temporaries (protocol-5 PickleBuffers) alive: the pure-python pickler memoizes by
        # id(), and a freed temporary's id reused by the next object would alias the two
        self.__dict__.setdefault("_keep", []).append(obj)
        return super().save(obj, save_persistent_id)

    def save_bytearray(self, obj):
        # an empty writable protocol-5 buffer reaches here as the b"" singleton, which the
        # pure-python pickler would memoize as a bytearray (aliasing every later b"")
        return super().save_bytearray(bytearray(obj) if type(obj) is bytes else obj)

    def save_global(self, obj, name=None):
        name = name or getattr(obj, "__qualname__", None) or obj.__name__
        mod = pickle.whichmodule(obj, name)
        if mod.startswith("numpy._core"):
            mod = "numpy.core" + mod[len("numpy._core"):]
            if self.proto >= 4:
                self.save(mod)
                self.save(name)
                self.write(pickle.STACK_GLOBAL)
            else:
                self.write(pickle.GLOBAL + f"{mod}\n{name}\n".encode())
            self.memoize(obj)
            return
        super().save_global(obj, name)

    dispatch = dict(pickle._Pickler.dispatch)
    dispatch[types.FunctionType] = save_global  # python functions bypass self.save_global


def _dumps_numpy1(obj, protocol):
    buf = io.BytesIO()
    _Numpy1Pickler(buf, protocol=protocol).dump(obj)
    return buf.getvalue()


@pytest.mark.parametrize("protocol", range(0, pickle.HIGHEST_PROTOCOL + 1))
def test_numpy2_pickles_roundtrip_all_protocols(protocol):
    obj = _sample()
    data = pickle.dumps(obj, protocol=protocol)
    _assert_same(obj, safe_loads(data))


@pytest.mark.parametrize("protocol", range(0, pickle.HIGHEST_PROTOCOL + 1))
def test_numpy1_module_spelling_loads(protocol):
    obj = _sample()
    data = _dumps_numpy1(obj, protocol)
    assert b"numpy.core.multiarray" in data and b"numpy._core" not in data
    _assert_same(obj, safe_loads(data))


def test_python2_era_pickle_with_latin1_buffers():
    # Hand-assembled exactly as python 2 + numpy 1.x wrote a results dict (protocol 2): py2 str
    # (SHORT_BINSTRING) keys and array buffers, numpy.core globals.
    data = struct.pack("<2d", 1.5, -2.0)
    dtype_f8 = (b"cnumpy\ndtype\nU\x02f8K\x00K\x01\x87R"
                b"(K\x03U\x01<NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tb")
    arr = (b"cnumpy.core.multiarray\n_reconstruct\ncnumpy\nndarray\nK\x00\x85U\x01b\x87R"
           b"(K\x01K\x02\x85" + dtype_f8 + b"\x89U\x10" + data + b"tb")
    scal = b"cnumpy.core.multiarray\nscalar\n" + dtype_f8 + b"U\x08" + struct.pack("<d", 0.25) + b"\x86R"
    pkl = b"\x80\x02}(U\x0bpred_scores" + arr + b"U\x05score" + scal + b"U\x04nameU\x03cupu."
    out = safe_loads(pkl)
    assert set(out) == {"pred_scores", "score", "name"}
    np.testing.assert_array_equal(out["pred_scores"], [1.5, -2.0])
    assert out["pred_scores"].dtype == np.float64
    assert out["score"] == 0.25 and isinstance(out["score"], np.float64)
    assert out["name"] == "cup"
    # Plain pickle with the default ASCII decoding cannot read such a file: the latin1 matters.
    bad = pkl.replace(b"U\x10" + data, b"U\x10" + b"\xff" * 16)
    with pytest.raises(UnicodeDecodeError):
        pickle.loads(bad)
    assert safe_loads(bad)["pred_scores"].shape == (2,)


class _Evil:
    def __init__(self, func, *args):
        self.func, self.args = func, args

    def __reduce__(self):
        return self.func, self.args


def _payloads(marker):
    import subprocess
    cmd = f"touch {marker}"
    code = f"open({str(marker)!r}, 'w').write('pwned')"
    return {
        "os.system": pickle.dumps(_Evil(os.system, cmd), protocol=2),
        "eval": pickle.dumps(_Evil(eval, code), protocol=4),
        "exec": pickle.dumps(_Evil(exec, code), protocol=0),
        "subprocess": pickle.dumps(_Evil(subprocess.call, ["touch", str(marker)]), protocol=3),
        # forbidden global nested deep inside an otherwise legitimate results dict
        "nested": pickle.dumps({"gt_RTs": np.eye(4)[None], "x": [{"y": _Evil(eval, code)}]},
                               protocol=5),
    }


@pytest.mark.parametrize("kind", ["os.system", "eval", "exec", "subprocess", "nested"])
def test_malicious_pickles_are_refused_and_nothing_runs(tmp_path, kind):
    marker = tmp_path / f"marker_{kind.replace('.', '_')}"
    data = _payloads(marker)[kind]
    path = tmp_path / "results_evil.pkl"
    path.write_bytes(data)
    with pytest.raises(UnsafePickleError) as ei:
        safe_load(path)
    msg = str(ei.value)
    assert "\n" not in msg and str(path) in msg and "nothing in the file was run" in msg
    assert isinstance(ei.value, PosebenchError) and ei.value.file == str(path)
    assert not marker.exists()
    # The payload is real: plain pickle does run it (this is what the unpickler prevents).
    pickle.loads(data)
    assert marker.exists()


@pytest.mark.parametrize("module,name", [
    ("builtins", "getattr"), ("builtins", "__import__"), ("posix", "system"),
    ("numpy", "load"), ("numpy.testing._private.utils", "runstring"),
    ("numpy", "ndarray.__reduce__"), ("numpy._core.multiarray", "_reconstruct.__globals__"),
    ("copyreg", "_reconstructor"), ("collections", "namedtuple"), ("__main__", "Anything"),
])
def test_other_globals_are_refused_before_lookup(module, name):
    data = b"\x80\x02c" + module.encode() + b"\n" + name.encode() + b"\n)R."
    with pytest.raises(UnsafePickleError, match=f"'{module}.{name}'"):
        safe_loads(data, source="x.pkl")


def test_persistent_ids_are_refused():
    data = b"\x80\x02U\x03abcQ."  # BINPERSID
    with pytest.raises(UnsafePickleError, match="persistent id"):
        safe_loads(data)


def test_codecs_encode_only_latin1():
    ok = b"\x80\x02c_codecs\nencode\nX\x02\x00\x00\x00abX\x06\x00\x00\x00latin1\x86R."
    assert safe_loads(ok) == b"ab"
    bad = ok.replace(b"X\x06\x00\x00\x00latin1", b"X\x0a\x00\x00\x00zlib_codec")
    with pytest.raises(UnsafePickleError, match="_codecs.encode"):
        safe_loads(bad, source="f.pkl")


@pytest.mark.parametrize("protocol", [2, 4, 5])
def test_every_truncation_gives_a_clear_error(tmp_path, protocol):
    data = pickle.dumps(_sample(), protocol=protocol)
    cuts = sorted(set(np.linspace(1, len(data) - 1, 60).astype(int).tolist()))
    for cut in cuts:
        with pytest.raises(PickleReadError) as ei:
            safe_loads(data[:cut], source="results_x.pkl")
        msg = str(ei.value)
        assert msg.startswith("results_x.pkl: ") and "\n" not in msg
        assert "truncated" in msg or "corrupt" in msg, msg
    # most cuts are recognised as truncation specifically
    n_trunc = 0
    for cut in cuts:
        try:
            safe_loads(data[:cut])
        except PickleReadError as err:
            n_trunc += "truncated" in str(err)
    assert n_trunc >= 0.8 * len(cuts)


def test_not_a_pickle_and_empty_and_missing(tmp_path):
    p = tmp_path / "results_a.pkl"
    p.write_text("image_id,category\nx,y\n")
    with pytest.raises(PickleReadError, match="not a pickle"):
        safe_load(p)
    p.write_bytes(b"")
    with pytest.raises(PickleReadError, match="empty file"):
        safe_load(p)
    with pytest.raises(PickleReadError, match="cannot read"):
        safe_load(tmp_path / "missing.pkl")


def test_file_objects_are_accepted():
    buf = io.BytesIO(pickle.dumps({"a": np.arange(3)}))
    np.testing.assert_array_equal(safe_load(buf)["a"], np.arange(3))


_scalars = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(allow_nan=False),
                     st.text(max_size=5), st.binary(max_size=5))
_arrays = st.builds(lambda n, dt, seed: np.random.default_rng(seed).normal(size=n).astype(dt),
                    st.integers(0, 5), st.sampled_from(["f4", "f8", "i4", "u1"]),
                    st.integers(0, 1000))
_values = st.recursive(st.one_of(_scalars, _arrays),
                       lambda ch: st.one_of(st.lists(ch, max_size=3),
                                            st.dictionaries(st.text(max_size=3), ch, max_size=3),
                                            st.tuples(ch, ch)), max_leaves=12)


@settings(max_examples=60, deadline=None)
@given(_values, st.integers(0, pickle.HIGHEST_PROTOCOL))
def test_property_allowed_content_roundtrips(value, protocol):
    _assert_same(value, safe_loads(pickle.dumps(value, protocol=protocol)))
    _assert_same(value, safe_loads(_dumps_numpy1(value, protocol)))


def test_module_does_no_work_at_import():
    import subprocess
    code = ("import sys, posebench.formats.safe_pickle as sp; "
            "assert sp._ALLOWED is None; assert 'numpy' not in sys.modules, 'numpy imported'; "
            "sp.safe_loads(__import__('pickle').dumps({1}, protocol=2)); assert sp._ALLOWED")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr


def _leaves():
    ld = np.longdouble
    return st.one_of(
        st.none(), st.booleans(), st.text(max_size=3), st.binary(max_size=3),
        st.floats(allow_nan=False), st.integers(-2 ** 1030, 2 ** 1030),
        st.sampled_from([np.float64(1.5), np.int16(-3), np.float32(2.0), ld(1) * ld(2) ** 1030
                         if np.finfo(ld).max > 1e308 else ld(3)]),
        st.builds(lambda n, k: (np.arange(n) % 3).astype(k), st.integers(0, 4),
                  st.sampled_from(["f8", "f4", "i4", "u1", "?", ld])),
        st.just(np.array([1.0, 2.0], dtype=ld) * (ld(2) ** 1030 if np.finfo(ld).max > 1e308
                                                  else ld(1))),
        st.frozensets(st.integers(-3, 3), max_size=2),
    )


_nested = st.recursive(
    _leaves(),
    lambda kids: st.one_of(
        st.lists(kids, max_size=3), st.tuples(kids, kids),
        st.dictionaries(st.one_of(st.text(max_size=2), st.integers(-2 ** 1030, 2 ** 1030),
                                  st.booleans()), kids, max_size=3),
        st.builds(lambda d: collections.OrderedDict(d),
                  st.dictionaries(st.text(max_size=2), kids, max_size=2)),
        st.sets(st.integers(-2, 2), max_size=2)),
    max_leaves=12)


def _load_both(data, monkeypatch):
    """``(result or error text)`` of safe_loads with the fast walk, and with the slow walk only."""
    from posebench.formats import safe_pickle

    out = []
    for fast in (True, False):
        with monkeypatch.context() as m:
            if not fast:
                def slow(*a):
                    raise safe_pickle._Slow
                m.setattr(safe_pickle, "_clean_fast", slow)
            try:
                out.append(("ok", safe_loads(data, source="x.pkl")))
            except PickleReadError as err:
                out.append(("err", str(err)))
    return out


def _same(a, b):
    if type(a) is not type(b):
        return False
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, (dict, collections.OrderedDict)):
        return list(a) == list(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b or (a != a and b != b)


@settings(max_examples=300, deadline=None)
@given(obj=_nested, protocol=st.sampled_from([2, 4, 5]))
def test_fast_check_walk_equals_the_slow_one(obj, protocol):
    """What a pickle built is checked by a fast walk that hands anything unusual (sets, ordered
    dicts, long doubles, ints beyond 2^1023, deep nesting) to the key-path walk: the same
    objects, types and errors (with their key paths) as the key-path walk alone."""
    monkeypatch = pytest.MonkeyPatch()
    try:
        (k1, v1), (k2, v2) = _load_both(pickle.dumps(obj, protocol=protocol), monkeypatch)
    finally:
        monkeypatch.undo()
    assert k1 == k2
    assert (v1 == v2) if k1 == "err" else _same(v1, v2)
    if k1 == "ok":
        arrays = []
        stack = [v1]
        while stack:
            x = stack.pop()
            if isinstance(x, dict):
                stack += list(x.values())
            elif isinstance(x, (list, tuple)):
                stack += list(x)
            elif isinstance(x, np.ndarray):
                arrays.append(x)
        assert all(type(a) is np.ndarray for a in arrays)   # no guarded subclass leaks out


def test_deep_nesting_is_refused_with_its_path_by_both_walks(monkeypatch):
    from posebench.formats.safe_pickle import MAX_DEPTH

    obj = x = {}
    for _ in range(MAX_DEPTH + 3):
        x["k"] = {}
        x = x["k"]
    (k1, v1), (k2, v2) = _load_both(pickle.dumps(obj), monkeypatch)
    assert k1 == k2 == "err" and v1 == v2
    assert v1 == (f"x.pkl, field 'k.k.k': refusing containers nested more than {MAX_DEPTH} "
                  "levels deep")
    big = {"a": [1, (2, 2 ** 1100)]}
    (k1, v1), (k2, v2) = _load_both(pickle.dumps(big), monkeypatch)
    assert k1 == k2 == "err" and v1 == v2
    assert v1 == "x.pkl, field 'a[1][1]': refusing an integer that overflows a 64-bit float"


# ---- refusals name the key path; object arrays of plain numbers are read as float64 ----------

_ONLY = ("only boolean, integer, float and string arrays (and object arrays of plain int and "
         "float numbers) are allowed")
_OBJ = "an object array may hold only plain int and float numbers (read as float64)"


def _obj(items, shape=None):
    """An object array holding exactly ``items`` (no conversion by numpy)."""
    a = np.empty(len(items), dtype=object)
    a[:] = list(items) if items else []
    return a.reshape(shape if shape is not None else (len(items),))


_eye_with_str = _obj([1.0, 0, 0, 0] * 4, (1, 4, 4))
_eye_with_str[0, 2, 3] = "1.0"

REFUSED = {
    "complex pred_scores": (
        {"pred_scores": np.array([0.9 + 1j, 0.5])},
        f"field 'pred_scores': refusing a numpy array of dtype '<c16' (complex): {_ONLY}"),
    "object array with a string under pred_RTs": (
        {"pred_RTs": _eye_with_str},
        f"field 'pred_RTs[0][2][3]': refusing a numpy object array holding a string: {_OBJ}"),
    "list of dicts": (
        [{"pred_scores": np.ones(2)}, {"pred_RTs": _obj([1.0, 2, None, 4])}],
        f"field '[1].pred_RTs[2]': refusing a numpy object array holding None: {_OBJ}"),
    "bool in an object array": (
        {"pred_scores": _obj([0.5, True])},
        f"field 'pred_scores[1]': refusing a numpy object array holding a bool (True): {_OBJ}"),
    "numpy scalar in an object array": (
        {"pred_scores": _obj([0.5, np.float32(0.25)])},
        f"field 'pred_scores[1]': refusing a numpy object array holding a numpy float32 "
        f"scalar: {_OBJ}"),
    "nested array in an object array": (
        {"pred_RTs": _obj([np.eye(4), np.eye(4)])},
        f"field 'pred_RTs[0]': refusing a numpy object array holding a numpy array: {_OBJ}"),
    "dict in an object array": (
        {"gt_scales": _obj([{"x": 1}])},
        f"field 'gt_scales[0]': refusing a numpy object array holding a dict: {_OBJ}"),
    "complex in an object array": (
        {"pred_scores": _obj([0.5, 1j])},
        f"field 'pred_scores[1]': refusing a numpy object array holding a complex number: {_OBJ}"),
    "huge int in an object array": (
        {"pred_scores": _obj([0.5, 2 ** 1100])},
        f"field 'pred_scores[1]': refusing a numpy object array holding an integer that "
        f"overflows a 64-bit float: {_OBJ}"),
    "python complex in a list": (
        {"pred_scores": [0.5, 0.25 + 1j]},
        "field 'pred_scores[1]': refusing a complex number: poses, sizes and scores are real"),
    "numpy complex scalar": (
        {"meta": {"score": np.complex64(1)}},
        f"field 'meta.score': refusing a numpy scalar of dtype '<c8' (complex): {_ONLY}"),
    "record with an object field": (
        {"pred_RTs": np.zeros(2, dtype=[("x", "<f8"), ("y", "O")])},
        f"field 'pred_RTs': refusing a numpy array of dtype '|O' (object): {_ONLY}"),
    "datetime array": (
        {"gt_class_ids": np.array(["2020-01-01"], dtype="M8[D]")},
        f"field 'gt_class_ids': refusing a numpy array of dtype '<M8[D]' (datetime): {_ONLY}"),
    "non-string key": (
        {3: {b"k": np.array([1j])}},
        f"field '[3][b'k']': refusing a numpy array of dtype '<c16' (complex): {_ONLY}"),
    "top level": (
        np.array([1j]),
        f"field '(top level)': refusing a numpy array of dtype '<c16' (complex): {_ONLY}"),
}


@pytest.mark.parametrize("protocol", [0, 2, 3, 4, 5])
@pytest.mark.parametrize("case", sorted(REFUSED))
def test_refusals_name_the_key_path(case, protocol):
    obj, expected = REFUSED[case]
    for data in (pickle.dumps(obj, protocol=protocol), _dumps_numpy1(obj, protocol)):
        with pytest.raises(PickleReadError) as ei:
            safe_loads(data, source="results_x.pkl")
        assert str(ei.value) == "results_x.pkl, " + expected


def test_an_object_array_given_raw_bytes_is_refused_without_reaching_numpy():
    # numpy writes the items of an object array as a list; raw bytes for an object dtype would
    # be pointers: refused, naming the key
    data = pickle.dumps({"pred_RTs": np.zeros((1, 4, 4))}, protocol=2)
    assert data.count(b"X\x02\x00\x00\x00f8") == 1
    forged = data.replace(b"X\x02\x00\x00\x00f8", b"X\x02\x00\x00\x00O8")
    with pytest.raises(PickleReadError) as ei:
        safe_loads(forged, source="r.pkl")
    assert str(ei.value) == ("r.pkl, field 'pred_RTs': refusing a numpy array of dtype '<O' "
                             f"(object): {_ONLY}")


@pytest.mark.parametrize("protocol", [2, 3, 4, 5])
@pytest.mark.parametrize("order", ["C", "F"])
def test_object_arrays_of_plain_numbers_read_as_float64(protocol, order):
    ref = np.array([[1, 2.5, -3], [2 ** 70, 0.0, -0.0], [float("nan"), float("inf"), 7]],
                   dtype=np.float64)
    items = [[1, 2.5, -3], [2 ** 70, 0.0, -0.0], [float("nan"), float("inf"), 7]]
    obj = np.empty((3, 3), dtype=object)
    for i in range(3):
        for j in range(3):
            obj[i, j] = items[i][j]
    obj = np.asfortranarray(obj) if order == "F" else obj
    out = safe_loads(pickle.dumps({"pred_RTs": obj, "x": [obj[0]]}, protocol=protocol))
    a = out["pred_RTs"]
    assert type(a) is np.ndarray and a.dtype == np.float64 and a.shape == (3, 3)
    assert a.flags.f_contiguous == (order == "F")
    assert a.tobytes(order="A") == (np.asfortranarray(ref) if order == "F" else ref).tobytes(order="A")
    np.testing.assert_array_equal(out["x"][0], ref[0])
    for extra in (_obj([]), _obj([5]).reshape(()), _obj([3, 4.5])):
        got = safe_loads(pickle.dumps(extra, protocol=protocol))
        assert got.dtype == np.float64 and got.shape == extra.shape
        np.testing.assert_array_equal(got, extra.astype(np.float64))


_numbers = st.one_of(st.floats(), st.integers(-2 ** 1023, 2 ** 1023))
_not_numbers = st.one_of(
    st.none(), st.booleans(), st.text(max_size=3), st.binary(max_size=3),
    st.integers(2 ** 1023 + 1, 2 ** 1100), st.integers(-2 ** 1100, -2 ** 1023 - 1),
    st.complex_numbers(allow_nan=False), st.lists(st.integers(0, 3), max_size=2),
    st.tuples(st.floats(allow_nan=False)), st.dictionaries(st.text(max_size=2), st.integers(), max_size=1),
    st.sampled_from([np.float64(1.0), np.int64(2), np.bool_(True), np.float32(0.5),
                     np.array([1.0]), np.zeros((2, 2)), np.str_("x")]),
    st.frozensets(st.integers(0, 3), max_size=2))


@settings(max_examples=150, deadline=None)
@given(items=st.lists(st.one_of(_numbers, _not_numbers), min_size=1, max_size=8),
       rows=st.sampled_from([1, 2]), protocol=st.sampled_from([2, 3, 4, 5]))
def test_property_object_arrays_hold_only_plain_numbers(items, rows, protocol):
    """Anything but a plain float or int (bool, None, strings, containers, numpy objects,
    complex, ints beyond 2^1023) in an object array refuses it, naming the first such item;
    an array of plain numbers loads as float64 with the same values."""
    items = items[: len(items) - len(items) % rows] or items[:1]
    rows = rows if len(items) % rows == 0 else 1
    shape = (rows, len(items) // rows)
    arr = _obj(items, shape)
    data = pickle.dumps({"res": [{"pred_RTs": arr}]}, protocol=protocol)
    bad = [i for i, x in enumerate(items)
           if not (type(x) is float or (type(x) is int and abs(x) <= 2 ** 1023))]
    if bad:
        with pytest.raises(PickleReadError) as ei:
            safe_loads(data, source="x.pkl")
        r, c = divmod(bad[0], shape[1])
        assert ei.value.field == f"res[0].pred_RTs[{r}][{c}]"
        assert "refusing a numpy object array holding" in str(ei.value)
    else:
        got = safe_loads(data, source="x.pkl")["res"][0]["pred_RTs"]
        assert got.dtype == np.float64 and got.shape == shape
        np.testing.assert_array_equal(got, np.array([float(x) for x in items]).reshape(shape))
