"""Process parallelism for the embarrassingly parallel stages of scoring, with results that do
not depend on the number of jobs.

The job count is a process-wide setting (:func:`set_jobs`; ``posebench score --jobs``, default:
the cores this process may use); the library default is 1 (no worker processes). Work is split
into the same chunks whatever the job count and the results are put back in chunk order, so any
``--jobs`` gives bit-identical numbers. Workers are forked (they inherit the data and the work
function, nothing is pickled but the chunk ids and the results); where ``fork`` is not
available everything runs in this process.
"""
from __future__ import annotations

import os

_JOBS = 1
_FN = None


def available_cores() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def set_jobs(n: int | None) -> int:
    """Set the job count (``None`` or ``0``: all available cores); returns the value set."""
    global _JOBS
    if n is None or n == 0:
        n = available_cores()
    if not isinstance(n, int) or n < 0:
        raise ValueError(f"jobs: expected a positive integer, got {n!r}")
    _JOBS = n
    return n


def get_jobs() -> int:
    return _JOBS


def _call(item):
    return _FN(item)


def map_ordered(fn, items: list) -> list:
    """``[fn(x) for x in items]``, over ``get_jobs()`` forked worker processes when that is more
    than one and there is more than one item; the order of ``items`` is kept."""
    global _FN
    jobs = min(_JOBS, len(items))
    if jobs <= 1:
        return [fn(x) for x in items]
    import multiprocessing as mp

    try:
        ctx = mp.get_context("fork")
    except ValueError:
        return [fn(x) for x in items]
    _FN = fn
    try:
        with ctx.Pool(jobs) as pool:
            return pool.map(_call, items, chunksize=1)
    finally:
        _FN = None


class Background:
    """``fn(*args)`` computed beside this process's own work: in a forked worker process when
    the job count is more than one (:func:`result` collects it), else right away in this
    process. ``fn`` must be pure (its value is all that comes back) and its value picklable;
    an exception it raises is raised again by :func:`result`. ``inline=True`` computes it in
    this process whatever the job count (work too small to pay for a process)."""

    def __init__(self, fn, *args, inline: bool = False):
        self._proc = self._conn = None
        self._value = self._error = None
        if _JOBS > 1 and not inline:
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
