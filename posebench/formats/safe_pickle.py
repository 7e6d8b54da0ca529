"""A restricted unpickler for legacy (NOCS-lineage, Wild6D) ``.pkl`` files.

Plain :func:`pickle.load` runs whatever callable a pickle names (``os.system``, ``eval``, any
importable class), so an untrusted results file could run code on the evaluation machine. This
module loads pickles with an allow-list: a pickle may only build

- plain containers and scalars, which the pickle protocol encodes natively (``dict``, ``list``,
  ``tuple``, ``str``, ``bytes``, ``int``, ``float``, ``bool``, ``None``), plus the few builtins that
  older protocols build by calling them: ``set``, ``frozenset``, ``complex``, ``bytearray``,
  ``bytes`` (both
  the ``builtins`` and the python-2 ``__builtin__`` spelling) and ``collections.OrderedDict``;
- ``_codecs.encode(text, "latin1")``, which python 3 uses for ``bytes`` under protocols 0-2
  (only that codec is accepted);
- numpy arrays, dtypes and scalars exactly as numpy pickles them: ``numpy.ndarray``,
  ``numpy.dtype``, ``<core>.multiarray._reconstruct``, ``<core>.multiarray.scalar`` and
  ``<core>.numeric._frombuffer`` (protocol 5), where ``<core>`` is ``numpy.core`` (numpy 1.x) or
  ``numpy._core`` (numpy 2.x). Both spellings load under the installed numpy.

Any other global (``os.system``, ``builtins.eval``, ``subprocess.Popen``, arbitrary classes,
dotted attribute chains) and persistent ids are refused *before* anything is called: the unpickler
looks globals up itself and raises on the first one that is not allowed, so nothing in a refused
pickle runs (such a refusal names the file only: the load stops there, before the object holding
it exists). Truncated or corrupt files give a clear error.

What the allowed names build is checked too. Arrays and numpy scalars of a dtype other than
boolean, integer, float or string (complex, datetime, object, records holding those) and Python
``complex`` numbers are refused without any data reaching numpy, but not at once: the value is
kept in place as a refusal marker, and the check of the loaded object (:func:`_clean`) raises it
with its key path as the error's field (``pred_scores``, ``[0].pred_RTs``), the way
:mod:`posebench.jsonio` names a refused JSON number. The one object array accepted is one whose
items are all plain Python ``float`` or ``int`` numbers (what ``np.array(mixed_numbers,
dtype=object)`` in some legacy scripts writes; numpy pickles its items as a list): it is read as a
float64 array of the same shape and order. Any other item (``bool``, ``None``, a string, a
container, an array, a numpy scalar, a complex number) refuses the array, naming the item's
position (``pred_RTs[0][2][3]``).

Every pickle is read with ``encoding="latin1"``: python-2 ``str`` objects (how python-2 pickles
store numpy array buffers, as in the original NOCS results) then decode byte for byte, which numpy
requires; python-3 pickles are unaffected by the setting.

Errors are :class:`UnsafePickleError` / :class:`PickleReadError`, both
:class:`posebench.errors.PosebenchError` naming the file.
"""
from __future__ import annotations

import io
import os
import pickle
import threading

from posebench.errors import PosebenchError, key_path

__all__ = ["PickleReadError", "UnsafePickleError", "safe_load", "safe_loads", "ALLOWED_GLOBALS"]


class PickleReadError(PosebenchError):
    """The file is not a readable pickle (truncated, corrupt, or not a pickle at all)."""


class UnsafePickleError(PickleReadError):
    """The pickle asks for a global outside the allow-list; nothing in it was run."""


def _safe_codecs_encode(obj, encoding="utf-8", errors="strict"):
    """``_codecs.encode`` restricted to what pickle itself writes: ``(str, 'latin1')``."""
    if encoding == "latin1" and type(obj) is str:  # what pickle writes (the common case)
        return obj.encode("latin1", errors)
    if not isinstance(obj, str) or str(encoding).lower().replace("-", "").replace("_", "") not in (
        "latin1", "iso88591"
    ):
        raise UnsafePickleError(
            f"refusing _codecs.encode with a {type(obj).__name__} and codec {encoding!r} "
            "(only the latin1 text-to-bytes encoding that pickle itself writes is allowed)"
        )
    return obj.encode("latin1", errors)


#: dtype kinds an array or numpy scalar in a pickle may have: booleans, integers, floats, byte
#: and unicode strings, and records of those. Complex, datetime / timedelta and object dtypes
#: (also inside records) are refused before any data is set (object arrays built from a pickle
#: can crash numpy); the one exception is an object array of plain numbers
#: (:func:`_plain_numbers`), which is read as float64 and never given to numpy as objects.
ALLOWED_KINDS = "biufSUV"


class _Refusal(PickleReadError):
    """A dtype (or value) the unpickler refuses; turned into a :class:`_Refused` marker (or a
    refused array) where it is met, so that the check after loading names its key path."""


class _Refused:
    """A refused value kept where the pickle put it (as the JSON reader keeps a refused number):
    a complex number, an array or scalar of a refused dtype, an object array holding something
    other than plain numbers. Nothing of it reaches numpy; :func:`_clean` raises its ``message``
    naming the key path (plus ``index``, the position inside an object array). ``what`` says
    what it is when it turns up inside an object array."""

    __slots__ = ("message", "what", "index")

    def __init__(self, message, what, index=()):
        self.message, self.what, self.index = message, what, tuple(index)

    def __setstate__(self, state):  # a BUILD on a refused value: never written by pickle
        raise PickleReadError("corrupt pickle (a state for a refused value)")


#: dtypes (and dtype descriptions) already accepted, by value (a results file holds ~10 arrays
#: of 3-4 dtypes; checking each costs more than the array). Bounded: a hostile pickle with many
#: distinct dtypes just takes the full check each time.
_DTYPE_OK: dict = {}
_DTYPE_OK_MAX = 256


def _check_dtype(dt, where="array"):
    try:
        return _DTYPE_OK[dt]
    except (KeyError, TypeError):  # not seen, or an unhashable description
        pass
    key = dt
    dt = _check_dtype_full(dt, where)
    try:
        if len(_DTYPE_OK) < _DTYPE_OK_MAX:
            _DTYPE_OK[key] = dt
    except TypeError:
        pass
    return dt


def _check_dtype_full(dt, where="array"):
    import numpy as np

    try:
        dt = np.dtype(dt)
    except Exception:  # noqa: BLE001 - any malformed dtype description
        raise PickleReadError(
            f"corrupt pickle (not a valid numpy dtype: {type(dt).__name__})"
        ) from None
    bad = [d for d in _leaf_dtypes(dt) if d.kind not in ALLOWED_KINDS]
    if bad or dt.hasobject:
        dt = bad[0] if bad else dt
        names = {"c": "complex", "M": "datetime", "m": "timedelta", "O": "object",
                 "V": "structured/void"}
        raise _Refusal(
            f"refusing a numpy {where} of dtype {dt.str!r} ({names.get(dt.kind, dt.kind)}): only "
            "boolean, integer, float and string arrays (and object arrays of plain int and float "
            "numbers) are allowed")
    if dt.itemsize < 1:
        raise _Refusal(f"refusing a numpy {where} of zero-sized dtype {dt.str!r}")
    return dt


def _refused(err: _Refusal, what: str) -> _Refused:
    return _Refused(err.message, what)


def _describe(x) -> str:
    """What ``x`` is, for the refusal of an object array holding it."""
    import numpy as np

    if x is None:
        return "None"
    if type(x) is bool:
        return f"a bool ({x})"
    if type(x) is int:
        return "an integer that overflows a 64-bit float"
    if type(x) is _Refused:
        return x.what
    if isinstance(x, np.ndarray):
        return "a numpy array"
    if isinstance(x, np.generic):
        return f"a numpy {x.dtype.name} scalar"
    return {str: "a string", bytes: "bytes", bytearray: "a bytearray", dict: "a dict",
            list: "a list", tuple: "a tuple", set: "a set",
            frozenset: "a frozenset"}.get(type(x), f"a {type(x).__name__}")


def _plain_numbers(items: list, shape: tuple):
    """The items of an object array (``items``, in C order, as numpy pickles them) as a float64
    array of ``shape``, if every item is a plain Python ``float`` or ``int`` (of magnitude at most
    :data:`MAX_INT`); else a :class:`_Refused` naming the first other item and its position.
    Refused as well: ``bool`` (a flag is no pose, size or score, and a flag among numbers is
    more likely a bug than a value), numpy scalars, strings, ``None``, containers, arrays."""
    import math

    import numpy as np

    if len(items) != math.prod(shape):
        raise PickleReadError(f"corrupt pickle (object array of shape {str(shape)[:60]} does not "
                              f"match the {len(items)} items it carries)")
    for i, x in enumerate(items):
        t = type(x)
        if t is float or (t is int and -MAX_INT <= x <= MAX_INT):
            continue
        index = tuple(int(k) for k in np.unravel_index(i, shape)) if shape else ()
        return _Refused(f"refusing a numpy object array holding {_describe(x)}: an object array "
                        "may hold only plain int and float numbers (read as float64)",
                        "a numpy object array", index)
    return np.array([float(x) for x in items], dtype=np.float64).reshape(shape)


def _leaf_dtypes(dt, depth=0):
    if depth > 8:
        raise PickleReadError("corrupt pickle (a numpy dtype nested too deeply)")
    if dt.subdtype is not None:
        return _leaf_dtypes(dt.subdtype[0], depth + 1)
    if dt.fields:
        return [x for f in dt.fields.values() for x in _leaf_dtypes(f[0], depth + 1)]
    return [dt]


class _Budget:
    """Bytes a pickle may make numpy allocate beyond the data it carries: at most its own size
    (legitimate pickles carry their array data, so they never need any)."""

    def __init__(self, nbytes):
        self.left = int(nbytes)

    def take(self, n, what):
        n = int(n)
        if n > self.left:
            raise PickleReadError(
                f"refusing to load: the pickle asks numpy for {what} of {n} bytes, more than the "
                "bytes it carries (a memory bomb or a corrupt file)")
        self.left -= n


def _numpy_globals(budget: _Budget) -> dict:
    """``{(module, name): object}`` for numpy's own pickle support, both module spellings; every
    callable is wrapped so that what it builds is bounded by ``budget`` and by the data the
    pickle carries, and arrays are built as :class:`_Guarded` (checked ``__setstate__``)."""
    import math

    import numpy as np

    try:  # numpy >= 2 (and 1.26, which ships the new spelling as well)
        from numpy._core import multiarray as _ma
        from numpy._core import numeric as _num
    except ImportError:  # pragma: no cover - numpy < 1.26
        from numpy.core import multiarray as _ma  # type: ignore[no-redef]
        from numpy.core import numeric as _num  # type: ignore[no-redef]
    guarded = _guarded_class()
    nd_guard = _NdarrayGuard(budget, guarded)

    def reconstruct(cls, shape, typecode):
        if cls is not nd_guard and cls is not np.ndarray:
            raise UnsafePickleError(f"refusing to load: _reconstruct of {type(cls).__name__} "
                                    "(only numpy.ndarray is allowed); nothing in the file was run")
        if shape.__class__ is not tuple or shape != (0,):  # numpy always writes (0,)
            shape = _shape(shape)
            budget.take(math.prod(shape), "an array")
        return _ma._reconstruct(guarded, shape, typecode)

    def scalar(dtype, obj=None):
        try:
            dt = _check_dtype(dtype, "scalar")
        except _Refusal as err:
            return _refused(err, "a refused numpy scalar")
        if isinstance(obj, str):  # a python-2 str, decoded byte for byte
            obj = obj.encode("latin1")
        if not isinstance(obj, (bytes, bytearray)) or len(obj) != dt.itemsize:
            raise PickleReadError("corrupt pickle (a numpy scalar without its bytes)")
        return _ma.scalar(dt, obj)

    out = {("numpy", "ndarray"): nd_guard, ("numpy", "dtype"): np.dtype}
    frombuffer = getattr(_num, "_frombuffer", None)

    def from_buffer(buf, dtype, shape, order):
        try:
            dt = _check_dtype(dtype)
        except _Refusal as err:
            return _refused(err, "a refused numpy array")
        a = frombuffer(buf, dt, _shape(shape), order)
        return a.view(guarded)

    for core in ("numpy.core", "numpy._core"):
        out[(f"{core}.multiarray", "_reconstruct")] = reconstruct
        out[(f"{core}.multiarray", "scalar")] = scalar
        if frombuffer is not None:
            out[(f"{core}.numeric", "_frombuffer")] = from_buffer
    return out


def _shape(shape):
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    if not all(isinstance(d, int) and d >= 0 for d in shape) or len(shape) > 32:
        raise PickleReadError(f"corrupt pickle (bad array shape {str(shape)[:60]})")
    return shape


class _NdarrayGuard:
    """``numpy.ndarray`` as a pickle global: as the class argument of ``_reconstruct``, or
    called directly (never written by numpy) with the bytes it may touch bounded by the load's
    ``budget``. One instance per load (defined once: a class per load cost more than small
    files take to unpickle)."""

    def __init__(self, budget, guarded):
        self.budget, self.guarded = budget, guarded

    def __call__(self, shape, dtype=float, buffer=None, offset=0, strides=None, order=None):
        import math

        import numpy as np

        shape = _shape(shape)
        try:
            dt = _check_dtype(dtype)
        except _Refusal as err:
            return _refused(err, "a refused numpy array")
        n = math.prod(shape) * dt.itemsize
        self.budget.take(n, "an array")  # logical size, whatever the strides (no broadcast views)
        return np.ndarray.__new__(self.guarded, shape, dt, buffer, offset, strides, order)


def _data_bytes(shape: tuple, dt) -> int:
    """The bytes an array of ``shape`` (a tuple) and dtype ``dt`` holds; -1 if a dimension is
    not a non-negative int."""
    n = dt.itemsize
    for d in shape:
        if not isinstance(d, int) or d < 0:
            return -1
        n *= d
    return n


_GUARDED = None
_REFUSED_ARRAY = None


def _refused_array_class():
    """The class a guarded array takes when its BUILD is refused (it then holds no data, only the
    refusal, which :func:`_clean` raises naming the key path)."""
    _guarded_class()
    return _REFUSED_ARRAY


def _guarded_class():
    """An ``ndarray`` subclass whose ``__setstate__`` (the pickle BUILD of an array) checks the
    dtype and that the data carried matches the shape before numpy sees it. A refused dtype
    leaves the array empty and turns it into a refused array (kept in place: the check after
    loading names its key path); an object array of plain numbers becomes float64."""
    global _GUARDED, _REFUSED_ARRAY
    if _GUARDED is None:
        import numpy as np

        nd_setstate = np.ndarray.__setstate__

        class _RefusedArray(np.ndarray):
            def __setstate__(self, state):  # a second BUILD: never written by numpy
                raise PickleReadError("corrupt pickle (a state for a refused array)")

        class _Guarded(np.ndarray):
            def __setstate__(self, state):
                # what numpy writes, with a dtype already accepted: the same checks, fewer steps
                if state.__class__ is tuple and len(state) == 5:
                    shape, dt, raw = state[1], state[2], state[4]
                    if raw.__class__ is bytes and shape.__class__ is tuple:
                        try:
                            dt = _DTYPE_OK[dt]
                        except (KeyError, TypeError):
                            dt = None
                        if dt is not None and _data_bytes(shape, dt) == len(raw):
                            return nd_setstate(self, (state[0], shape, dt, state[3], raw))
                return self._setstate_checked(state)

            def _setstate_checked(self, state):
                if not isinstance(state, tuple) or len(state) not in (4, 5):
                    raise PickleReadError("corrupt pickle (bad array state)")
                shape, dt, raw = state[-4], state[-3], state[-1]
                try:
                    dt = _check_dtype(dt)
                except _Refusal as err:
                    if type(raw) is list and _is_plain_object(dt):
                        return self._set_numbers(state, _shape(shape), raw)
                    return self._refuse(_refused(err, "a refused numpy array"))
                if isinstance(raw, str):
                    raw = raw.encode("latin1")
                if not isinstance(raw, (bytes, bytearray)):
                    raise PickleReadError("corrupt pickle (array data is not a byte string)")
                shape = (shape,) if isinstance(shape, int) else tuple(shape)
                if _data_bytes(shape, dt) != len(raw):
                    raise PickleReadError(
                        f"corrupt pickle (array of shape {str(shape)[:60]} and dtype {dt.str} "
                        f"does not match the {len(raw)} data bytes it carries)")
                return nd_setstate(self, state[:-3] + (dt, state[-2], raw))

            def _set_numbers(self, state, shape, items):
                values = _plain_numbers(items, shape)
                if type(values) is _Refused:
                    return self._refuse(values)
                order = "F" if state[-2] else "C"  # the flag of the array, not of the items
                return nd_setstate(self, state[:-4] + (shape, values.dtype, bool(state[-2]),
                                                       values.tobytes(order=order)))

            def _refuse(self, refused):
                self.__class__ = _RefusedArray
                self.refused = refused

        _GUARDED, _REFUSED_ARRAY = _Guarded, _RefusedArray
    return _GUARDED


def _is_plain_object(dt) -> bool:
    """Whether the dtype description ``dt`` is the plain object dtype (not a record)."""
    import numpy as np

    try:
        dt = np.dtype(dt)
    except Exception:  # noqa: BLE001 - any malformed description
        return False
    return dt.kind == "O" and dt.fields is None and dt.subdtype is None


def _refuse_complex(*args):
    return _Refused("refusing a complex number: poses, sizes and scores are real",
                    "a complex number")


def _builtin_globals() -> dict:
    import collections

    out = {}
    for mod in ("builtins", "__builtin__"):
        for name, obj in (("set", set), ("frozenset", frozenset), ("complex", _refuse_complex),
                          ("bytearray", bytearray), ("bytes", bytes)):
            out[(mod, name)] = obj
    out[("collections", "OrderedDict")] = collections.OrderedDict
    out[("_codecs", "encode")] = _safe_codecs_encode
    return out


def allowed_globals(budget: "_Budget | None" = None) -> dict:
    """The allow-list as ``{(module, name): object}`` (built per load: the numpy callables share
    that load's allocation ``budget``)."""
    global _ALLOWED
    _ALLOWED = {**_builtin_globals(), **_numpy_globals(budget or _Budget(0))}
    return _ALLOWED


_ALLOWED: dict | None = None  # the last allow-list built (nothing is built at import)
#: Per thread, an idle ``(budget, allow-list)`` for the next load: building the allow-list
#: (closures over the load's budget) cost ~15 % of unpickling a small results file, so a load
#: takes the idle one and resets its budget, or builds one when none is idle (a load running in
#: the same thread keeps its own); it gives it back when done.
_IDLE = threading.local()


def _take_allowed(nbytes) -> tuple:
    """``(budget, allow-list)`` for one load, its budget set to ``nbytes``."""
    kept = getattr(_IDLE, "kept", None)
    if kept is None:
        budget = _Budget(nbytes)
        return budget, allowed_globals(budget)
    _IDLE.kept = None
    kept[0].left = int(nbytes)
    return kept

#: Human-readable allow-list, for documentation and error messages.
ALLOWED_GLOBALS: tuple[str, ...] = (
    "builtins/__builtin__: set, frozenset, complex, bytearray, bytes",
    "collections.OrderedDict",
    "_codecs.encode (latin1 only)",
    "numpy.ndarray, numpy.dtype",
    "numpy.core|numpy._core .multiarray._reconstruct, .multiarray.scalar, .numeric._frombuffer",
)


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(self, file, source, nbytes=0):
        super().__init__(file, encoding="latin1", errors="strict", fix_imports=False)
        self._source = source
        self._lease = _take_allowed(nbytes)
        self._allowed = self._lease[1]

    def give_back(self) -> None:
        """The load is over: its allow-list becomes the thread's idle one."""
        _IDLE.kept, self._lease = self._lease, None

    def find_class(self, module, name):  # called for every global, before anything is built
        obj = self._allowed.get((module, name))
        if obj is None:
            raise UnsafePickleError(
                f"refusing to load: the pickle asks for '{module}.{name}', which is not allowed "
                "(only plain containers, numbers, strings, bytes and numpy arrays, dtypes and "
                "scalars are); nothing in the file was run",
                file=self._source,
            )
        return obj

    def persistent_load(self, pid):
        raise UnsafePickleError(
            "refusing to load: the pickle uses a persistent id (external object reference); "
            "nothing in the file was run", file=self._source)


def safe_loads(data: bytes, *, source=None):
    """Unpickle ``data`` (``bytes``) with the allow-list; ``source`` names it in errors."""
    return _load(io.BytesIO(bytes(data)), source, len(data))


def safe_load(path, *, source=None):
    """Unpickle the file at ``path`` with the allow-list.

    Args:
        path: a path (``str`` / ``os.PathLike``) or a binary file object.
        source: name used in error messages (default: the path).

    Returns:
        The unpickled object (only allowed types inside).

    Raises:
        UnsafePickleError: a forbidden global or persistent id (nothing was run).
        PickleReadError: missing, empty, truncated, corrupt, or not a pickle.
    """
    if hasattr(path, "read"):
        data = path.read()
        return _load(
            io.BytesIO(data),
            source if source is not None else getattr(path, "name", None),
            len(data),
        )
    from posebench.fileio import MAX_PICKLE_BYTES, read_input

    src = source if source is not None else os.fspath(path)
    try:
        data = read_input(path, max_bytes=MAX_PICKLE_BYTES, what="pickle")
    except PosebenchError as exc:
        raise PickleReadError(exc.message, file=src) from None
    return _load(io.BytesIO(data), src, len(data))


def _raise_if_text(fh, source):
    """A failed load of something that reads as plain text (a CSV, a log) is 'not a pickle'."""
    head = fh.getvalue()[:4096]
    if head[:1] == b"\x80" or b"\x00" in head:
        return
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        return
    from posebench.errors import excerpt

    first = excerpt(text.splitlines()[0]) if text.strip() else ""
    hint = "; a CSV must be named *.csv" if "," in first else ""
    raise PickleReadError(f"not a pickle file: it holds text ('{first}'){hint}", file=source)


def _load(fh, source, nbytes):
    if nbytes == 0:
        raise PickleReadError("empty file, not a pickle", file=source)
    import numpy as np

    # through a buffered reader: the C unpickler then reads ahead in large chunks (with a bare
    # BytesIO it calls read() for every opcode: twice the time of the load itself); ``fh``
    # stays open and readable (_raise_if_text) while ``reader`` lives, to the end of this call
    reader = io.BufferedReader(fh, buffer_size=1 << 17)
    unpickler = _RestrictedUnpickler(reader, source, nbytes)
    try:
        with np.errstate(all="raise"):
            obj = unpickler.load()
        unpickler.give_back()      # after a failed load a fresh allow-list is built next time
    except PickleReadError as exc:
        if exc.file is None:
            raise type(exc)(exc.message, file=source) from None
        raise
    except EOFError:
        raise PickleReadError(
            "truncated pickle (the data ends before the STOP opcode); "
            "re-create or re-download the file",
            file=source,
        ) from None
    except pickle.UnpicklingError as exc:
        msg = str(exc)
        if "truncated" in msg:
            raise PickleReadError(
                "truncated pickle (the data ends before the STOP opcode); "
                "re-create or re-download the file",
                file=source,
            ) from None
        _raise_if_text(fh, source)
        if "invalid load key" in msg:
            raise PickleReadError(f"not a pickle file ({msg})", file=source) from None
        raise PickleReadError(f"corrupt pickle ({msg})", file=source) from None
    except RecursionError:
        raise PickleReadError("corrupt pickle (nested too deeply)", file=source) from None
    except MemoryError:
        raise PickleReadError(
            "corrupt pickle (asks for more memory than available)", file=source
        ) from None
    except Exception as exc:  # TypeError, ValueError, ... raised by allowed constructors
        _raise_if_text(fh, source)
        raise PickleReadError(
            f"corrupt pickle ({type(exc).__name__}: {exc})", file=source
        ) from None
    # Like pickle.load (and so the legacy evaluators), bytes after the STOP opcode are ignored.
    return _clean(obj, source)


#: Largest magnitude of a Python int in a pickle: beyond it converting it to a float overflows.
MAX_INT = 2 ** 1023
#: Deepest nesting of containers in a pickle.
MAX_DEPTH = 100


class _Slow(Exception):
    """Raised by the fast walk of :func:`_clean` on anything it does not handle itself."""


_PLAIN = (str, float, bool, type(None), bytes)


def _clean_fast(obj, guarded, nd):
    """:func:`_clean` for the usual content (dicts, lists, tuples, str/int/float/bool/None/bytes,
    float64-or-narrower arrays and scalars, nothing out of range), keeping no key path; raises
    :class:`_Slow` on anything else, which :func:`_clean` then walks again the slow way (arrays
    already turned into plain views stay valid input for it)."""
    import numpy as np

    generic = np.generic
    seen = set()
    plain = _PLAIN

    def walk(v, depth):
        if depth > MAX_DEPTH:
            raise _Slow
        t = type(v)
        if t is guarded:
            if v.dtype.kind == "f" and v.dtype.itemsize > 8:
                raise _Slow
            return v.view(nd)
        if t is dict:
            if id(v) not in seen:
                seen.add(id(v))
                new = None
                leaf_ok = depth < MAX_DEPTH  # a value one level down is within the depth
                for k, x in v.items():
                    tk = type(k)
                    if tk is not str and (tk is not int or not -MAX_INT <= k <= MAX_INT) \
                            and tk not in plain:
                        raise _Slow
                    tx = type(x)
                    if leaf_ok and tx in plain:  # what walk(x) returns for these, inline
                        continue
                    if leaf_ok and tx is guarded and (x.dtype.kind != "f"
                                                      or x.dtype.itemsize <= 8):
                        nx = x.view(nd)
                    else:
                        nx = walk(x, depth + 1)
                    if nx is not x:
                        new = new or []
                        new.append((k, nx))
                if new:
                    for k, nx in new:
                        v[k] = nx
            return v
        if t in plain:
            return v
        if t is list:
            if id(v) not in seen:
                seen.add(id(v))
                for i, x in enumerate(v):
                    nx = walk(x, depth + 1)
                    if nx is not x:
                        v[i] = nx
            return v
        if t is int:
            if -MAX_INT <= v <= MAX_INT:
                return v
            raise _Slow
        if t is tuple:
            items = [walk(x, depth + 1) for x in v]
            return v if all(a is b for a, b in zip(items, v)) else tuple(items)
        if isinstance(v, generic) and not (v.dtype.kind == "f" and v.dtype.itemsize > 8):
            return v
        if t is nd:
            if v.dtype.kind == "f" and v.dtype.itemsize > 8:
                raise _Slow
            return v
        raise _Slow

    return walk(obj, 0)


def _clean(obj, source):
    """Check and normalise what a pickle built, without recursion: guarded arrays become plain
    ``ndarray`` views; ints beyond :data:`MAX_INT`, floats in long double that overflow float64
    and the values refused while unpickling (:class:`_Refused`, refused arrays) are refused (no
    warning is printed), the error naming the key path as its field
    (:func:`posebench.errors.key_path`: ``pred_RTs``, ``[0].pred_scores``, ``pred_RTs[3]``
    inside an object array). The usual content takes a fast walk (:func:`_clean_fast`);
    anything else, and every refusal, the walk below."""
    import numpy as np

    try:
        return _clean_fast(obj, _guarded_class(), np.ndarray)
    except (_Slow, RecursionError):
        pass

    refused_array = _refused_array_class()

    def refuse(msg, where):
        raise PickleReadError(msg, file=source, field=key_path(where))

    def fix(v, where):
        if type(v) is _Refused:
            refuse(v.message, where + v.index)
        if type(v) is refused_array:
            refuse(v.refused.message, where + v.refused.index)
        if isinstance(v, np.ndarray):
            if type(v) is not np.ndarray:
                v = v.view(np.ndarray)
            if v.dtype.kind == "f" and v.dtype.itemsize > 8:
                with np.errstate(all="ignore"):
                    bad = np.isfinite(v) & ~np.isfinite(v.astype(np.float64))
                if bad.any():
                    refuse("refusing a long double value that overflows a 64-bit float", where)
            return v
        if isinstance(v, np.floating) and v.dtype.itemsize > 8:
            with np.errstate(all="ignore"):
                if np.isfinite(v) and not np.isfinite(np.float64(v)):
                    refuse("refusing a long double value that overflows a 64-bit float", where)
        if isinstance(v, int) and not isinstance(v, bool) and not -MAX_INT <= v <= MAX_INT:
            refuse("refusing an integer that overflows a 64-bit float", where)
        return v

    seen = set()

    def walk(v, where):
        if len(where) > MAX_DEPTH:
            refuse(f"refusing containers nested more than {MAX_DEPTH} levels deep", where[:3])
        if isinstance(v, dict):
            if id(v) not in seen:
                seen.add(id(v))
                for k in list(v):
                    fix(k, where)
                    nv = walk(v[k], where + (k,))
                    if nv is not v[k]:
                        v[k] = nv
            return v
        if isinstance(v, list):
            if id(v) not in seen:
                seen.add(id(v))
                for i, x in enumerate(v):
                    nx = walk(x, where + (i,))
                    if nx is not x:
                        v[i] = nx
            return v
        if isinstance(v, tuple):
            items = [walk(x, where + (i,)) for i, x in enumerate(v)]
            return v if all(a is b for a, b in zip(items, v)) else tuple(items)
        if isinstance(v, (set, frozenset)):
            for x in v:
                fix(x, where)
            return v
        return fix(v, where)

    return walk(obj, ())
