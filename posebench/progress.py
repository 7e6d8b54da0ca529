"""Progress on stderr: a tqdm bar on a terminal, one plain line every few seconds in a log.

:func:`progress_bar` returns a tqdm bar when stderr is a terminal, else a :class:`LogProgress`
with the part of tqdm's interface posebench uses (iteration, ``update``, ``set_postfix``,
``set_postfix_str``, ``close``): it writes ``<desc>: <n>/<total> frames (<pct>%), <rate>/s,
<postfix>`` at most once every :data:`LOG_INTERVAL` seconds (``$POSEBENCH_PROGRESS_SECONDS``
overrides it), never a carriage return, so CI logs and redirected output stay readable.
``enabled=False`` (``--quiet``) shows nothing at all.
"""
from __future__ import annotations

import os
import sys
import time

#: Seconds between two progress lines when stderr is not a terminal.
LOG_INTERVAL = 10.0
ENV_INTERVAL = "POSEBENCH_PROGRESS_SECONDS"


def _interval() -> float:
    try:
        v = float(os.environ.get(ENV_INTERVAL, ""))
    except ValueError:
        return LOG_INTERVAL
    return v if v >= 0 else LOG_INTERVAL


class LogProgress:
    """A tqdm stand-in for logs (see the module docstring)."""

    def __init__(self, iterable=None, total=None, desc: str = "", unit: str = "it",
                 file=None, enabled: bool = True, interval: float | None = None):
        self.iterable = iterable
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)
        self.total, self.desc, self.unit = total, desc, unit
        self.file = file if file is not None else sys.stderr
        self.enabled = enabled
        self.interval = _interval() if interval is None else interval
        self.n = 0
        self.postfix = ""
        self._t0 = self._last = time.monotonic()

    def __iter__(self):
        for x in self.iterable:
            yield x
            self.update(1)

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.monotonic()
        if self.enabled and now - self._last >= self.interval:
            self._last = now
            self._emit(now)

    def _emit(self, now: float) -> None:
        of = f"/{self.total}" if self.total else ""
        pct = f" ({100.0 * self.n / self.total:.0f}%)" if self.total else ""
        dt = now - self._t0
        rate = f", {self.n / dt:.1f} {self.unit}/s" if dt > 0 else ""
        post = f", {self.postfix}" if self.postfix else ""
        print(f"{self.desc}: {self.n}{of} {self.unit}s{pct}{rate}{post}", file=self.file,
              flush=True)

    def set_postfix(self, ordered_dict=None, refresh=True, **kwargs) -> None:
        items = dict(ordered_dict or {}, **kwargs)
        self.postfix = ", ".join(f"{k}={v}" for k, v in items.items())

    def set_postfix_str(self, s: str = "", refresh=True) -> None:
        self.postfix = s

    def set_description(self, desc: str = "", refresh=True) -> None:
        self.desc = desc

    def refresh(self) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def progress_bar(iterable=None, *, total=None, desc: str = "", unit: str = "it",
                 enabled: bool = True, file=None, **tqdm_kwargs):
    """A tqdm bar on a terminal (``enabled`` and stderr a TTY), else :class:`LogProgress`
    (silent when not ``enabled``)."""
    stream = file if file is not None else sys.stderr
    if enabled and getattr(stream, "isatty", lambda: False)():
        from tqdm import tqdm

        return tqdm(iterable, total=total, desc=desc, unit=unit, file=stream, leave=False,
                    dynamic_ncols=True, **tqdm_kwargs)
    return LogProgress(iterable, total=total, desc=desc, unit=unit, file=stream,
                       enabled=enabled)
