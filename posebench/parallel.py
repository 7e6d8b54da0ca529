"""Process parallelism for the embarrassingly parallel stages of scoring, with results that do
not depend on the number of jobs.

**The job count is asked for, never assumed.** It is a scoped setting: :func:`get_jobs` is 1
(everything in this process, no worker process) unless a caller asked for more, either through
``posebench.scoring.evaluate(..., jobs=N)`` or, for other library work such as loading many
results pickles, with ``with using_jobs(N): ...``. ``posebench score --jobs N`` does both (its
default, 0, is all the cores this process may use); a library call never forks on its own.
The setting is a :mod:`contextvars` variable: a ``using_jobs`` block affects only the thread
(or asyncio task) that entered it, and is undone when the block is left.

Work is split into the same chunks whatever the job count and the results are put back in
chunk order, so any job count gives bit-identical numbers. Workers are forked (they inherit the
data and the work function, nothing is pickled but the chunk ids and the results); where
``fork`` is not available everything runs in this process.
"""
from __future__ import annotations

import contextlib
import contextvars
import os

#: From this many rows on, work handed to :class:`Background` (the predictions fingerprint, the
#: sanity checks) pays for a worker process; below it a process costs more than it saves, and
#: callers pass ``inline=rows < BACKGROUND_MIN_ROWS``.
BACKGROUND_MIN_ROWS = 2000

_JOBS: contextvars.ContextVar = contextvars.ContextVar("posebench_jobs", default=1)
_FN = None


def available_cores() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def resolve_jobs(n: int | None) -> int:
    """The job count ``n`` stands for: ``None`` or ``0`` is all available cores, a positive
    integer itself; anything else raises ``ValueError``."""
    if n is None or (isinstance(n, int) and not isinstance(n, bool) and n == 0):
        return available_cores()
    if not isinstance(n, int) or isinstance(n, bool) or n < 0:
        raise ValueError(f"jobs: expected a positive integer, got {n!r}")
    return n


@contextlib.contextmanager
def using_jobs(n: int | None):
    """``with using_jobs(n):`` the code inside may use ``n`` worker processes
    (:func:`resolve_jobs`); the previous setting is restored on leaving the block."""
    token = _JOBS.set(resolve_jobs(n))
    try:
        yield _JOBS.get()
    finally:
        _JOBS.reset(token)


def set_jobs(n: int | None) -> int:
    """Set the job count of the current context (``None`` or ``0``: all available cores) until
    it is set again; returns the value set. Prefer :func:`using_jobs` (scoped) or
    ``evaluate(..., jobs=N)``."""
    n = resolve_jobs(n)
    _JOBS.set(n)
    return n


def get_jobs() -> int:
    """The job count in force here (1 unless a caller asked for more)."""
    return _JOBS.get()


def _init_worker(fn):
    global _FN
    _FN = fn


def _call(item):
    return _FN(item)


def map_ordered(fn, items: list) -> list:
    """``[fn(x) for x in items]``, over ``get_jobs()`` forked worker processes when that is more
    than one and there is more than one item; the order of ``items`` is kept."""
    jobs = min(get_jobs(), len(items))
    if jobs <= 1:
        return [fn(x) for x in items]
    import multiprocessing as mp

    try:
        ctx = mp.get_context("fork")
    except ValueError:
        return [fn(x) for x in items]
    # the workers receive ``fn`` when they are forked (nothing pickled, nothing global set here)
    with ctx.Pool(jobs, initializer=_init_worker, initargs=(fn,)) as pool:
        return pool.map(_call, items, chunksize=1)


class Background:
    """``fn(*args)`` computed beside this process's own work: in a forked worker process when
    the job count is more than one (:func:`result` collects it), else right away in this
    process. ``fn`` must be pure (its value is all that comes back) and its value picklable;
    an exception it raises is raised again by :func:`result`. ``inline=True`` computes it in
    this process whatever the job count (work too small to pay for a process: see
    :data:`BACKGROUND_MIN_ROWS`)."""

    def __init__(self, fn, *args, inline: bool = False):
        self._proc = self._conn = None
        self._value = self._error = None
        if get_jobs() > 1 and not inline:
            import multiprocessing as mp

            try:
                ctx = mp.get_context("fork")
            except ValueError:
                ctx = None
            if ctx is not None:
                recv, send = ctx.Pipe(duplex=False)
                self._proc = ctx.Process(target=_background_main, args=(fn, args, send),
                                         daemon=True)
                self._proc.start()
                send.close()
                self._conn = recv
                return
        try:
            self._value = fn(*args)
        except Exception as err:  # noqa: BLE001 - raised again by result()
            self._error = err

    def result(self):
        if self._proc is not None:
            try:
                ok, value = self._conn.recv()
            except EOFError:
                ok, value = False, RuntimeError("a background worker process died")
            self._conn.close()
            self._proc.join()
            self._proc = None
            if ok:
                self._value = value
            else:
                self._error = value
        if self._error is not None:
            raise self._error
        return self._value


def _background_main(fn, args, conn):
    try:
        out = (True, fn(*args))
    except Exception as err:  # noqa: BLE001 - sent back to the parent
        out = (False, err)
    conn.send(out)
    conn.close()
