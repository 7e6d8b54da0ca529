"""Wording of user-facing messages: a count with its noun in the right number (:func:`plural`),
and the message for a name that is not in a registry, listing the known names and suggesting the
closest one (:func:`unknown`, :func:`closest`).

Machine-readable output (JSON keys, CSV columns) never goes through here.
"""
from __future__ import annotations

__all__ = ["plural", "closest", "unknown"]


def plural(n, one: str, many: str | None = None) -> str:
    """``n`` and the noun in the number it takes: ``plural(1, "entry", "entries")`` is
    ``"1 entry"``, ``plural(2, "entry", "entries")`` ``"2 entries"``, ``plural(0, "board")``
    ``"0 boards"`` (``many`` defaults to ``one + "s"``)."""
    many = one + "s" if many is None else many
    return f"{n} {one if n == 1 else many}"


#: How similar a name must be to a known one to be suggested (``difflib`` ratio).
CUTOFF = 0.6


def closest(name, known, aliases: dict | None = None) -> str | None:
    """The known name closest to ``name`` (case-insensitive, :func:`difflib.get_close_matches`
    with :data:`CUTOFF`), as the registry spells it; ``None`` when none is close. ``aliases``
    (``{"cup": "mug"}``) maps other names to the known one they stand for."""
    import difflib

    alias = (aliases or {}).get(str(name).strip().lower())
    if alias is not None and alias in [str(k) for k in known]:
        return alias
    spelled = {}
    for k in known:
        spelled.setdefault(str(k).strip().lower(), str(k))
    match = difflib.get_close_matches(str(name).strip().lower(), list(spelled), n=1,
                                      cutoff=CUTOFF)
    return spelled[match[0]] if match else None


def unknown(kind: str, names, known, *, kinds: str | None = None,
            aliases: dict | None = None) -> str:
    """The message for names not in a registry: ``unknown baseline 'pca-bx'; did you mean
    'pca-box'? (known: nocs-oracle, pca-box, prior-icp)``.

    Args:
        kind: what a name is (``"baseline"``, ``"real275 category"``).
        names: the unknown name, or a list of them (``kinds``, default ``kind + "s"``, then
            names them when there are several: ``unknown categories 'mgu', 'bottel'; did you
            mean 'mug' (for 'mgu'), 'bottle' (for 'bottel')? (known: ...)``).
        known: the registry's names, in the order to list them.
        aliases: names that are no misspelling but stand for a known one (:func:`closest`).
    """
    names = [names] if isinstance(names, str) else [str(n) for n in names]
    known = [str(k) for k in known]
    shown = ", ".join(f"'{n}'" for n in names)
    head = (f"unknown {kind} {shown}" if len(names) == 1 else
            f"unknown {kinds or kind + 's'} {shown}")
    hints = [(n, closest(n, known, aliases)) for n in names]
    hints = [(n, c) for n, c in hints if c is not None]
    if len(names) == 1 and hints:
        head += f"; did you mean '{hints[0][1]}'?"
    elif hints:
        head += "; did you mean " + ", ".join(f"'{c}' (for '{n}')" for n, c in hints) + "?"
    return f"{head} (known: {', '.join(known)})"
