"""Ground truth of a posebench ``synth`` benchmark: the Wild6D layout plus a ``synth.json``.

``posebench synth`` (``posebench/synth/``) writes the test split in exactly the Wild6D
``test_set/`` layout (``posebench.datasets.wild6d``) and a ``synth.json`` describing how it was
generated. ``--data-root`` is that ``test_set/`` folder; ``synth.json`` is looked up in it and in
its parent folder (the generator's output root). Its absence is an error (it is what makes a
folder a ``synth`` dataset; a genuine Wild6D folder is ``--dataset wild6d``).

Differences from ``wild6d``:

- categories: ``synth.json``'s ``categories`` list if it has one, else every NOCS category with
  a ``test_list_<cat>.txt``, in NOCS order;
- mug handle visibility is taken from an annotation's ``handle_visibility`` key when present
  (else visible);
- ``EvalSet.info["synth"]`` carries the ``synth.json`` content.
"""
from __future__ import annotations

from pathlib import Path

from posebench.datasets.common import GroundTruth
from posebench.datasets.wild6d import load_wild6d
from posebench.errors import PosebenchError
from posebench.records import NOCS_CATEGORIES


def find_synth_json(data_root) -> Path | None:
    """``synth.json`` in ``data_root`` or its parent, or ``None``."""
    root = Path(data_root)
    for cand in (root / "synth.json", root.parent / "synth.json"):
        if cand.is_file():
            return cand
    return None


def load_synth(data_root, *, problems: list | None = None) -> GroundTruth:
    """Read the GT of a ``synth`` test split (see the module docstring)."""
    root = Path(data_root)
    if not root.is_dir():
        raise PosebenchError("--data-root is not a folder (expected the synth test_set/ folder)",
                             file=root)
    sj = find_synth_json(root)
    if sj is None:
        raise PosebenchError(
            "no synth.json in this folder or its parent: not a posebench synth dataset "
            "(for a real Wild6D test_set/ use --dataset wild6d)", file=root)
    from posebench.jsonio import read_json

    info = read_json(sj, what="synth.json", lead="cannot read synth.json: ")
    if not isinstance(info, dict):
        raise PosebenchError(f"must hold a JSON object, got {type(info).__name__}", file=sj)
    cats = info.get("categories")
    if cats is not None:
        if not isinstance(cats, list) or not all(isinstance(c, str) for c in cats):
            raise PosebenchError("must be a list of category names", file=sj, field="categories")
        unknown = [c for c in cats if c not in NOCS_CATEGORIES]
        if unknown:
            from posebench.text import unknown as unknown_message

            raise PosebenchError(unknown_message("category", unknown, NOCS_CATEGORIES,
                                                 kinds="categories"), file=sj, field="categories")
        categories = tuple(c for c in NOCS_CATEGORIES if c in cats)
    else:
        categories = tuple(c for c in NOCS_CATEGORIES if (root / f"test_list_{c}.txt").is_file())
        if not categories:
            raise PosebenchError("no test_list_<cat>.txt in this folder", file=root)
    gt = load_wild6d(root, categories=categories, dataset="synth", problems=problems,
                     handle_from_annotation=True)
    gt.info["synth"] = info
    gt.info["synth_json"] = str(sj)
    return gt
