"""``--name NAME``, one per score file, repeated (``table``, ``plot``, ``leaderboard add|check``):
the count check, and the hint when several names follow one ``--name``."""
from __future__ import annotations

PER_FILE = "one --name per score file, repeated, in file order"
HINT = f"give {PER_FILE}"


def _example(names) -> str:
    return " ".join(f"--name {n}" for n in names)


def check_names(paths, names) -> None:
    """Raise :class:`posebench.errors.PosebenchError` unless ``names`` (the ``--name`` values)
    is empty or matches ``paths`` one to one; the message says to repeat ``--name`` (and, for a
    value with commas, that ``--name a,b`` is one name)."""
    from posebench.errors import PosebenchError

    paths, names = list(paths), list(names or [])
    if not names or len(names) == len(paths):
        return
    n, m = len(names), len(paths)
    comma = next((x for x in names if "," in x), None)
    example = _example([p for p in comma.split(",") if p] if comma else ["A", "B"])
    tail = f" ({example}, not --name {comma})" if comma else f" ({example})"
    raise PosebenchError(f"{n} --name value{'s' if n != 1 else ''} for {m} score "
                         f"file{'s' if m != 1 else ''}; {HINT}{tail}")


def extras_message(argv, extras, namespace) -> str:
    """argparse's ``unrecognized arguments: ...``, with the hint to repeat ``--name`` when the
    first of them follows a ``--name VALUE`` (``--name a b``) of a command whose ``--name`` is
    one per score file (a list)."""
    msg = f"unrecognized arguments: {' '.join(extras)}"
    if not extras or not isinstance(getattr(namespace, "name", None), list):
        return msg
    argv = list(argv)
    for j, tok in enumerate(argv):
        if tok != extras[0] or j < 1:
            continue
        if argv[j - 1].startswith("--name="):
            value = argv[j - 1][len("--name="):]
        elif j >= 2 and argv[j - 2] == "--name":
            value = argv[j - 1]
        else:
            continue
        if _is_score_file(tok):  # `a.json --name a b.json`: a score file after --name
            return f"{msg} (--name takes one name: give the score files first, then {PER_FILE})"
        names = [value]
        for t in argv[j:]:
            if t.startswith("-"):
                break
            names.append(t)
        return f"{msg} (--name takes one name: {HINT}: {_example(names)})"
    return msg


def _is_score_file(token: str) -> bool:
    import os

    return token.endswith(".json") or os.path.isfile(token)
