"""Options and argument rules shared by several commands: one definition each.

Imports only ``argparse``-level things at module level (``posebench --help`` stays instant);
what a check needs is imported when it runs.
"""
from __future__ import annotations


def data_root_for(dataset: str, data_root, preds, fmt: str = "auto") -> tuple[str | None, str | None]:
    """``(root, note)`` of ``--data-root`` for a command reading ``preds`` (``score``,
    ``validate``): :func:`posebench.datasets.roots.resolve_data_root` (the flag, else the
    dataset's environment variable, with a note), except that the variable is not used for
    results pickles (``nocs-pkl``, given or detected), which carry their own GT; a root taken
    from the variable is checked (:func:`posebench.datasets.roots.check_env_root`)."""
    from posebench.datasets import resolve_format
    from posebench.datasets.roots import check_env_root, resolve_data_root
    from posebench.errors import PosebenchError

    root, note = resolve_data_root(dataset, data_root)
    if note is None:
        return root, note
    try:
        if resolve_format(dataset, preds, fmt, root) == "nocs-pkl":
            return None, None
    except PosebenchError:
        pass   # the loader reports it
    check_env_root(dataset, root)
    return root, note
