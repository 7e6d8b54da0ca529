"""The registered datasets: the built-in ones and those of installed packages.

:data:`BUILTIN` maps a name to ``"module:attribute"``, the :class:`~posebench.datasets.base.Dataset`
instance (imported when the dataset is first used). Another package adds a dataset with an
entry point in the group :data:`ENTRY_POINT_GROUP` naming its instance::

    [project.entry-points."posebench.datasets"]
    redwood75 = "mypackage.redwood:DATASET"

A built-in name always wins over an entry point of the same name. :data:`DATASETS` is the
read-only mapping ``name -> Dataset`` over both (``list(DATASETS)`` imports no dataset module).
"""
from __future__ import annotations

import importlib
from collections.abc import Mapping

from posebench.errors import PosebenchError

#: name -> "module:attribute" of the built-in datasets, in listing order. Add a line here when
#: adding a dataset module.
BUILTIN: dict[str, str] = {
    "wild6d": "posebench.datasets.wild6d:DATASET",
    "synth": "posebench.datasets.synth:DATASET",
    "real275": "posebench.datasets.shape_prior:REAL275",
    "camera25": "posebench.datasets.shape_prior:CAMERA25",
    "housecat6d": "posebench.datasets.housecat6d:DATASET",
    "omni6dpose": "posebench.datasets.omni6dpose:DATASET",
    "redwood75": "posebench.datasets.redwood75:DATASET",
}
ENTRY_POINT_GROUP = "posebench.datasets"

_loaded: dict = {}
#: names that are no dataset, per list of registered names (a miss is not looked up again)
_misses: dict = {}


_plugin_cache: dict = {}


def _plugins() -> dict:
    """``{name: entry point}`` of the installed packages' datasets (first one of a name wins);
    read once per ``sys.path``."""
    import sys

    key = tuple(sys.path)
    if key not in _plugin_cache:
        _plugin_cache.clear()
        _plugin_cache[key] = _read_plugins()
    return _plugin_cache[key]


def _read_plugins() -> dict:
    from importlib.metadata import entry_points

    out: dict = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        name = ep.name.strip().lower()
        if name not in BUILTIN:
            out.setdefault(name, ep)
    return out


def dataset_names() -> list[str]:
    """Every registered dataset's name: the built-in ones, then the plugins' sorted."""
    return list(BUILTIN) + sorted(_plugins())


def _load(name: str):
    from posebench.datasets.base import Dataset

    if name in BUILTIN:
        module, _, attr = BUILTIN[name].partition(":")
        obj = getattr(importlib.import_module(module), attr)
        where = BUILTIN[name]
    else:
        ep = _plugins()[name]
        where = ep.value
        try:
            obj = ep.load()
        except Exception as exc:  # noqa: BLE001 - a broken plugin is one line, naming it
            raise PosebenchError(f"dataset '{name}' ({where}) cannot be loaded: "
                                 f"{type(exc).__name__}: {exc}") from None
    if not isinstance(obj, Dataset) or obj.name != name:
        raise PosebenchError(f"dataset '{name}' ({where}) is not a posebench Dataset named "
                             f"'{name}'")
    return obj


def find_dataset(name: str):
    """The :class:`~posebench.datasets.base.Dataset` called ``name`` (case-insensitive, or one
    of its aliases), or ``None`` when no dataset has that name (a miss is remembered)."""
    key = str(name).strip().lower()
    if key in _loaded:
        return _loaded[key]
    if key in BUILTIN:    # a built-in name wins over any plugin: no need to read the plugins
        _loaded[key] = _load(key)
        return _loaded[key]
    names = dataset_names()
    misses = _misses.setdefault(tuple(names), set())
    if key in misses:
        return None
    if key not in names:
        for other in names:   # an alias (reads the dataset objects: only on a miss)
            try:
                aliases = _loaded[other].aliases if other in _loaded else _load(other).aliases
            except PosebenchError:    # a broken plugin: reported when it is named
                continue
            if key in aliases:
                _loaded[key] = get_dataset(other)
                return _loaded[key]
        misses.add(key)
        return None
    _loaded[key] = _load(key)
    return _loaded[key]


def get_dataset(name: str):
    """The :class:`~posebench.datasets.base.Dataset` called ``name`` (:func:`find_dataset`);
    unknown names raise :class:`PosebenchError` listing the known ones (closest suggested)."""
    ds = find_dataset(name)
    if ds is None:
        from posebench.text import unknown

        raise PosebenchError(unknown("dataset", str(name), dataset_names()))
    return ds


def loadable() -> list:
    """The registered datasets that load, in listing order (a broken plugin is left out here
    and reported when it is named)."""
    out = []
    for name in dataset_names():
        try:
            out.append(get_dataset(name))
        except PosebenchError:
            continue
    return out


def has_video_ids(name: str) -> bool:
    """Whether ``name`` is a registered dataset whose frame ids name their video and its
    category (:attr:`~posebench.datasets.base.Dataset.video_ids`); ``False`` for an unknown
    name (an evaluation set built by hand)."""
    try:
        ds = find_dataset(name)
    except PosebenchError:     # a broken plugin of that name
        return False
    return ds is not None and bool(ds.video_ids)


class _Datasets(Mapping):
    """``name -> Dataset`` over the registry, read when a dataset is asked for."""

    def __getitem__(self, name):
        key = str(name).strip().lower()
        if key not in BUILTIN and key not in dataset_names():
            raise KeyError(name)
        return get_dataset(key)

    def __iter__(self):
        return iter(dataset_names())

    def __len__(self) -> int:
        return len(dataset_names())

    def __repr__(self) -> str:
        return f"DATASETS({', '.join(self)})"


DATASETS: Mapping = _Datasets()
