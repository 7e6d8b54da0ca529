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
pickle runs. Truncated or corrupt files give a clear error.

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

from posebench.errors import PosebenchError

__all__ = ["PickleReadError", "UnsafePickleError", "safe_load", "safe_loads", "ALLOWED_GLOBALS"]


class PickleReadError(PosebenchError):
    """The file is not a readable pickle (truncated, corrupt, or not a pickle at all)."""


class UnsafePickleError(PickleReadError):
    """The pickle asks for a global outside the allow-list; nothing in it was run."""


def _safe_codecs_encode(obj, encoding="utf-8", errors="strict"):
    """``_codecs.encode`` restricted to what pickle itself writes: ``(str, 'latin1')``."""
    if not isinstance(obj, str) or str(encoding).lower().replace("-", "").replace("_", "") not in (
        "latin1", "iso88591"
    ):
        raise UnsafePickleError(
            f"refusing _codecs.encode with a {type(obj).__name__} and codec {encoding!r} "
            "(only the latin1 text-to-bytes encoding that pickle itself writes is allowed)"
        )
    return obj.encode("latin1", errors)


def _numpy_globals() -> dict:
    """``{(module, name): object}`` for numpy's own pickle support, both module spellings."""
    import numpy as np

    try:  # numpy >= 2 (and 1.26, which ships the new spelling as well)
        from numpy._core import multiarray as _ma
        from numpy._core import numeric as _num
    except ImportError:  # pragma: no cover - numpy < 1.26
        from numpy.core import multiarray as _ma  # type: ignore[no-redef]
        from numpy.core import numeric as _num  # type: ignore[no-redef]
    out = {("numpy", "ndarray"): np.ndarray, ("numpy", "dtype"): np.dtype}
    for core in ("numpy.core", "numpy._core"):
        out[(f"{core}.multiarray", "_reconstruct")] = _ma._reconstruct
        out[(f"{core}.multiarray", "scalar")] = _ma.scalar
        frombuffer = getattr(_num, "_frombuffer", None)
        if frombuffer is not None:
            out[(f"{core}.numeric", "_frombuffer")] = frombuffer
    return out


def _builtin_globals() -> dict:
    import collections

    out = {}
    for mod in ("builtins", "__builtin__"):
        for name, obj in (("set", set), ("frozenset", frozenset), ("complex", complex),
                          ("bytearray", bytearray), ("bytes", bytes)):
            out[(mod, name)] = obj
    out[("collections", "OrderedDict")] = collections.OrderedDict
    out[("_codecs", "encode")] = _safe_codecs_encode
    return out


def allowed_globals() -> dict:
    """The allow-list as ``{(module, name): object}`` (built on first use, not at import)."""
    global _ALLOWED
    if _ALLOWED is None:
        _ALLOWED = {**_builtin_globals(), **_numpy_globals()}
    return _ALLOWED


_ALLOWED: dict | None = None

#: Human-readable allow-list, for documentation and error messages.
ALLOWED_GLOBALS: tuple[str, ...] = (
    "builtins/__builtin__: set, frozenset, complex, bytearray, bytes",
    "collections.OrderedDict",
    "_codecs.encode (latin1 only)",
    "numpy.ndarray, numpy.dtype",
    "numpy.core|numpy._core .multiarray._reconstruct, .multiarray.scalar, .numeric._frombuffer",
)


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(self, file, source):
        super().__init__(file, encoding="latin1", errors="strict", fix_imports=False)
        self._source = source

    def find_class(self, module, name):  # called for every global, before anything is built
        obj = allowed_globals().get((module, name))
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
        return _load(io.BytesIO(data), source if source is not None else getattr(path, "name", None),
                     len(data))
    src = source if source is not None else os.fspath(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise PickleReadError(f"cannot read file ({exc.strerror or exc})", file=src) from None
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
    first = " ".join(text.splitlines()[0].split())[:40] if text.strip() else ""
    hint = "; a CSV must be named *.csv" if "," in first else ""
    raise PickleReadError(f"not a pickle file: it holds text ('{first}'){hint}", file=source)


def _load(fh, source, nbytes):
    if nbytes == 0:
        raise PickleReadError("empty file, not a pickle", file=source)
    unpickler = _RestrictedUnpickler(fh, source)
    try:
        obj = unpickler.load()
    except PickleReadError as exc:
        if exc.file is None:
            raise type(exc)(exc.message, file=source) from None
        raise
    except EOFError:
        raise PickleReadError("truncated pickle (the data ends before the STOP opcode); "
                              "re-create or re-download the file", file=source) from None
    except pickle.UnpicklingError as exc:
        msg = str(exc)
        if "truncated" in msg:
            raise PickleReadError("truncated pickle (the data ends before the STOP opcode); "
                                  "re-create or re-download the file", file=source) from None
        _raise_if_text(fh, source)
        if "invalid load key" in msg:
            raise PickleReadError(f"not a pickle file ({msg})", file=source) from None
        raise PickleReadError(f"corrupt pickle ({msg})", file=source) from None
    except RecursionError:
        raise PickleReadError("corrupt pickle (nested too deeply)", file=source) from None
    except MemoryError:
        raise PickleReadError("corrupt pickle (asks for more memory than available)",
                              file=source) from None
    except Exception as exc:  # TypeError, ValueError, ... raised by allowed constructors
        _raise_if_text(fh, source)
        raise PickleReadError(f"corrupt pickle ({type(exc).__name__}: {exc})", file=source) from None
    # Like pickle.load (and so the legacy evaluators), bytes after the STOP opcode are ignored.
    return obj
