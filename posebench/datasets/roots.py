"""Dataset roots: the environment-variable fallback of ``--data-root``, the "did you mean" hint
for a root given one level too high or too low, and which datasets share a layout.

=============  ========================  ==============================================
dataset        environment variable      the folder it names
=============  ========================  ==============================================
``wild6d``     ``POSEBENCH_WILD6D``      the Wild6D ``test_set/`` folder
``synth``      ``POSEBENCH_SYNTH``       a ``posebench synth`` ``test_set/`` folder
``real275``    ``POSEBENCH_REAL275``     the Shape-Prior ``data/`` folder
``camera25``   ``POSEBENCH_CAMERA25``    the Shape-Prior ``data/`` folder
=============  ========================  ==============================================

``--data-root`` wins over the variable; an empty variable counts as unset. A root taken from the
variable that is not a folder, or lacks the layout where a folder near it has it, is an error
naming the variable (:func:`check_env_root`): ``nowhere: $POSEBENCH_SYNTH (the --data-root of
synth) is not a folder``. Nothing here touches the file system at import time.
"""
from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from posebench.errors import PosebenchError

class _EnvVars(Mapping):
    """dataset -> the environment variable ``--data-root`` falls back to (each dataset's
    :attr:`~posebench.datasets.base.Dataset.env_var`)."""

    def __getitem__(self, name):
        from posebench.datasets.registry import DATASETS

        var = DATASETS[name].env_var
        if not var:
            raise KeyError(name)
        return var

    def __iter__(self):
        from posebench.datasets.registry import loadable

        return iter([d.name for d in loadable() if d.env_var])

    def __len__(self) -> int:
        return len(list(iter(self)))


#: dataset -> the environment variable ``--data-root`` falls back to.
ENV_VARS: Mapping = _EnvVars()


def env_help() -> str:
    """One line for ``--help``: the variables ``--data-root`` falls back to."""
    return "if not given: the folder in $" + ", $".join(f"{v} ({k})" for k, v in ENV_VARS.items())


def compatible_groups() -> list[tuple[str, ...]]:
    """The groups of datasets whose predictions may be scored as each other's (each dataset's
    :attr:`~posebench.datasets.base.Dataset.compatible`), for messages."""
    from posebench.datasets.registry import loadable

    groups: list = []
    for d in loadable():
        group = tuple(sorted({d.name, *d.compatible}))
        if len(group) > 1 and group not in groups:
            groups.append(group)
    return groups


def compatible(a: str, b: str) -> bool:
    """True when predictions for dataset ``a`` may be scored as dataset ``b``."""
    from posebench.datasets.registry import DATASETS

    a, b = str(a).strip().lower(), str(b).strip().lower()
    if a == b:
        return True
    return (b in DATASETS and a in DATASETS[b].compatible) or (
        a in DATASETS and b in DATASETS[a].compatible)


def resolve_data_root(dataset: str, data_root) -> tuple[str | None, str | None]:
    """``(root, note)``: ``data_root`` if given, else the dataset's environment variable
    (:data:`ENV_VARS`) with a note saying so, else ``(None, None)``."""
    if data_root is not None:
        return str(data_root), None
    try:
        var = ENV_VARS.get(str(dataset).strip().lower())
    except PosebenchError:   # an unknown dataset: the caller reports it
        var = None
    value = os.environ.get(var, "") if var else ""
    if not value:
        return None, None
    return value, f"--data-root not given: using ${var} = {value}"


def env_source(dataset: str) -> str:
    """How an error names a root taken from ``dataset``'s variable:
    ``$POSEBENCH_SYNTH (the --data-root of synth)``."""
    key = str(dataset).strip().lower()
    return f"${ENV_VARS[key]} (the --data-root of {key})"


def check_env_root(dataset: str, root) -> None:
    """For ``root`` taken from ``dataset``'s environment variable: raise a
    :class:`PosebenchError` naming the variable when it is not a folder, or when it lacks the
    dataset's layout and a folder near it has it (:func:`check_root`); otherwise do nothing."""
    if not Path(root).is_dir():
        raise PosebenchError(f"{env_source(dataset)} is not a folder", file=root)
    check_root(str(dataset).strip().lower(), root, from_env=True)


def has_layout(dataset: str, folder: Path) -> bool:
    """Whether ``folder`` holds ``dataset``'s expected root layout (its lists only; no
    annotation is read: :meth:`~posebench.datasets.base.Dataset.has_layout`)."""
    from posebench.datasets.registry import get_dataset

    try:
        return Path(folder).is_dir() and get_dataset(dataset).has_layout(Path(folder))
    except OSError:
        return False


def _subdirs(folder: Path) -> list[Path]:
    try:
        return sorted(d for d in folder.iterdir() if d.is_dir() and not d.name.startswith("."))
    except OSError:
        return []


def suggest_root(dataset: str, root) -> Path | None:
    """A folder one or two levels below (``test_set/`` first) or above ``root`` that holds
    ``dataset``'s layout, or ``None``."""
    root = Path(root)
    cands: list[Path] = []
    if root.is_dir():
        first = [root / "test_set", root / "data"]
        cands += [d for d in first if d.is_dir()]
        level1 = _subdirs(root)[:200]
        cands += level1
        for d in level1[:50]:
            cands += _subdirs(d)[:50]
    cands += [root.parent, root.parent.parent]
    seen = set()
    for c in cands:
        key = str(c.resolve()) if c.exists() else str(c)
        if key in seen or c == root:
            continue
        seen.add(key)
        if has_layout(dataset, c):
            return c
    return None


def check_root(dataset: str, root, *, from_env: bool = False) -> None:
    """Raise a :class:`PosebenchError` with a "did you mean" hint when ``root`` lacks
    ``dataset``'s layout and a folder near it has it; otherwise do nothing (the loaders report
    the other problems). ``from_env``: ``root`` came from the dataset's variable, which the
    message then names (and the hint is a new value for it)."""
    r = Path(root)
    if has_layout(dataset, r):
        return
    cand = suggest_root(dataset, r)
    if cand is None:
        return
    from posebench.datasets.registry import get_dataset

    want = get_dataset(dataset).root_marker()
    if from_env:
        raise PosebenchError(f"no {want} in this folder, {env_source(dataset)}: not a {dataset} "
                             f"root; did you mean {ENV_VARS[dataset]}={cand}?", file=r)
    raise PosebenchError(f"no {want} in this folder: not a {dataset} root; did you mean "
                         f"--data-root {cand}?", file=r)
