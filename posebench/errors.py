"""User-facing errors: one line naming the file, the row and the field, and exit code 2.

:class:`Collector` is how every reader either raises the first problem or collects them all
(``posebench validate``). :func:`make_folder` and :func:`list_folder` turn the ``OSError`` of an
uncreatable output folder or an unlistable input folder into such an error too (writing files:
:func:`posebench.fileio.write_file`). This module imports nothing of posebench: every other
module may import it.
"""
from __future__ import annotations


class PosebenchError(Exception):
    """An error caused by the user's input or arguments (never by a bug in posebench).

    The CLI prints ``str(err)`` as a single line prefixed with ``posebench: error:`` and exits
    with :attr:`exit_code`; no traceback is shown.

    Args:
        message: what is wrong, and where useful how to fix it.
        file: the offending file, if any.
        row: 1-based data row (header excluded) or record index, if any.
        field: the column / key, if any.
    """

    exit_code = 2

    def __init__(self, message: str, *, file=None, row=None, field=None):
        self.message = message
        self.file = None if file is None else str(file)
        self.row = row
        self.field = field
        super().__init__(self.format())

    def __reduce__(self):
        # picklable with every field: worker processes send their errors back
        return (_rebuild_error, (type(self), self.message, self.file, self.row, self.field))

    def format(self) -> str:
        where = []
        if self.file is not None:
            where.append(self.file)
        if self.row is not None:
            where.append(f"row {self.row}")
        if self.field is not None:
            where.append(f"field '{self.field}'")
        prefix = ", ".join(where)
        msg = " ".join(str(self.message).split())  # always one line
        text = f"{prefix}: {msg}" if prefix else msg
        return _printable(text, MAX_MESSAGE_CHARS)


def _rebuild_error(cls, message, file, row, field):
    return cls(message, file=file, row=row, field=field)


def key_path(parts) -> str:
    """The ``field`` of a value inside a JSON document or a pickled object, from its keys and
    indices: ``metrics.mean.iou50``, ``entries[2].name``, ``[0].pred_RTs``; a key that is not an
    identifier is quoted (``"a b"``), a dict key that is neither a string nor an int is shown as
    Python writes it (``[b'k']``). The top level is ``(top level)``."""
    import json
    import re

    out = ""
    for p in parts:
        if isinstance(p, int) and not isinstance(p, bool):
            out += f"[{p}]"
        elif isinstance(p, str):
            key = p if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", p) else json.dumps(p)[:40]
            out += ("." if out else "") + key
        else:
            out += f"[{repr(p)[:40]}]"
    return out or "(top level)"


#: Longest error message printed (characters); longer ones end in "...".
MAX_MESSAGE_CHARS = 600
#: Longest excerpt of a file's content an error message may quote.
MAX_EXCERPT_CHARS = 40


def _printable(text: str, limit: int) -> str:
    """``text`` on one line with control and format characters (terminal escapes, carriage
    returns, bidi overrides) replaced by ``?``, cut to ``limit`` characters."""
    import unicodedata

    if not text.isprintable():
        text = "".join(c if c.isprintable() and unicodedata.category(c) != "Cf" else "?"
                       for c in text)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def excerpt(text, limit: int = MAX_EXCERPT_CHARS) -> str:
    """A short, sanitised excerpt of file content for an error message: printable ASCII only
    (anything else becomes ``?``), whitespace runs collapsed, at most ``limit`` characters."""
    s = " ".join(str(text).split())
    s = "".join(c if " " <= c <= "~" else "?" for c in s[: limit + 1])
    return s if len(s) <= limit else s[: limit - 3] + "..."


class Collector:
    """Raise the first problem, or collect all of them when a list is given.

    Args:
        problems: ``None`` (:meth:`add` raises), or a list that :meth:`add` appends to.
    """

    def __init__(self, problems: list | None):
        self.problems = problems

    def add(self, err: PosebenchError) -> None:
        if self.problems is None:
            raise err
        self.problems.append(err)


def make_folder(path):
    """Create the folder ``path`` (and its parents) and return it as a ``Path``; a place that
    cannot hold it (a file in the way, no permission, a read-only or missing mount) raises
    :class:`PosebenchError` naming ``path``."""
    from pathlib import Path

    p = Path(path)
    if p.exists() and not p.is_dir():
        raise PosebenchError("exists and is not a folder", file=p)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise PosebenchError(f"cannot create the folder ({err.strerror or err})", file=p) from None
    return p


def list_folder(path) -> list:
    """The entries (``Path`` objects) of the folder ``path``; a folder that cannot be listed (no
    permission, an I/O error) raises :class:`PosebenchError` naming it."""
    from pathlib import Path

    p = Path(path)
    try:
        return list(p.iterdir())
    except OSError as err:
        raise PosebenchError(f"cannot list the folder ({err.strerror or err})", file=p) from None
