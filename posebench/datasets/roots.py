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
from pathlib import Path

from posebench.errors import PosebenchError

#: dataset -> the environment variable ``--data-root`` falls back to.
ENV_VARS: dict[str, str] = {"wild6d": "POSEBENCH_WILD6D", "synth": "POSEBENCH_SYNTH",
                            "real275": "POSEBENCH_REAL275", "camera25": "POSEBENCH_CAMERA25"}

#: Datasets whose predictions may be scored against each other's ground truth without
#: ``--force-dataset``: ``posebench synth``'s wild preset writes exactly the Wild6D layout and
#: image ids.
COMPATIBLE: tuple[frozenset, ...] = (frozenset({"wild6d", "synth"}),)

#: One line for ``--help``.
ENV_HELP = ("if not given: the folder in $" + ", $".join(f"{v} ({k})" for k, v in ENV_VARS.items()))


def compatible(a: str, b: str) -> bool:
    """True when predictions for dataset ``a`` may be scored as dataset ``b``."""
    a, b = str(a).strip().lower(), str(b).strip().lower()
    return a == b or any(a in g and b in g for g in COMPATIBLE)


def resolve_data_root(dataset: str, data_root) -> tuple[str | None, str | None]:
    """``(root, note)``: ``data_root`` if given, else the dataset's environment variable
    (:data:`ENV_VARS`) with a note saying so, else ``(None, None)``."""
    if data_root is not None:
        return str(data_root), None
    var = ENV_VARS.get(str(dataset).strip().lower())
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
    """Whether ``folder`` holds ``dataset``'s expected root layout (test lists only; no
    annotation is read)."""
    try:
        if not folder.is_dir():
            return False
        if dataset in ("wild6d", "synth"):
            return any(folder.glob("test_list_*.txt"))
        from posebench.datasets.shape_prior import LAYOUT

        sub, lst, img = LAYOUT[dataset]   # what find_base accepts: data/ or data/Real/
        return any((base / lst).is_file() or (base / img).is_dir()
                   for base in (folder / sub, folder))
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
    want = ("test_list_<cat>.txt" if dataset in ("wild6d", "synth")
            else "Real/test_list.txt" if dataset == "real275" else "CAMERA/val_list.txt")
    if from_env:
        raise PosebenchError(f"no {want} in this folder, {env_source(dataset)}: not a {dataset} "
                             f"root; did you mean {ENV_VARS[dataset]}={cand}?", file=r)
    raise PosebenchError(f"no {want} in this folder: not a {dataset} root; did you mean "
                         f"--data-root {cand}?", file=r)
