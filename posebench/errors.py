"""User-facing errors: one line naming the file, the row and the field, and exit code 2.

:class:`Collector` is how every reader either raises the first problem or collects them all
(``posebench validate``).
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
        return f"{prefix}: {msg}" if prefix else msg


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
