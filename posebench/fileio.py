"""Reading untrusted input files safely and writing outputs atomically.

Reading (:func:`read_input`): every file posebench reads from a submission (and the score files,
boards and dataset annotations it reads) goes through one gate that

- refuses anything but a regular file *before* opening it (``os.stat``: a FIFO, socket, device
  or folder is an error, never a hang), then opens with ``O_NONBLOCK`` and checks again with
  ``os.fstat`` on the open descriptor (so a file swapped for a FIFO in between cannot block);
- names a dangling symbolic link as such;
- refuses files larger than a per-format limit (``docs/format.md``, *Limits*), checked on the
  descriptor and again while reading.

:func:`check_inside` refuses a file found in a submission folder whose real path leaves that
folder (a symbolic link to ``../outside/secret.txt``).

Writing (:func:`write_file` / :func:`write_atomic`, :func:`atomic_folder`): the data goes to a
temporary file in the destination folder, is fsynced and renamed over the destination
(``os.replace``); a multi-file output is built in a temporary folder renamed at the end. On any
failure (a full disk, a kill) nothing new remains but possibly a hidden ``.NAME.*.tmp`` (removed
on a handled failure) and the previous output is intact. :func:`check_overwrite` is the one
overwrite rule: an existing output is refused unless ``--force``.
"""
from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from pathlib import Path

from posebench.errors import PosebenchError

__all__ = ["read_input", "check_inside", "check_regular", "write_file", "write_atomic",
           "atomic_folder", "fsync_folder", "staged_output", "check_overwrite", "MAX_CSV_BYTES",
           "MAX_JSON_BYTES", "MAX_PICKLE_BYTES", "MAX_TEXT_BYTES"]

MiB = 1 << 20
#: Largest predictions CSV read (bytes).
MAX_CSV_BYTES = 1024 * MiB
#: Largest JSON file read (``meta.json``, score files, boards, ``synth.json``).
MAX_JSON_BYTES = 256 * MiB
#: Largest pickle read (a results pickle or an annotation / label pickle).
MAX_PICKLE_BYTES = 512 * MiB
#: Largest plain-text list read (test lists).
MAX_TEXT_BYTES = 64 * MiB

_KINDS = ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISDIR, "a folder"))


def _kind(mode: int) -> str:
    for test, name in _KINDS:
        if test(mode):
            return name
    return "not a regular file"


def check_regular(path) -> os.stat_result:
    """``os.stat`` of ``path`` if it is a regular file (following links); else a
    :class:`PosebenchError` naming what it is (missing, dangling link, FIFO, socket, device,
    folder, unreadable)."""
    p = os.fspath(path)
    try:
        st = os.stat(p)
    except FileNotFoundError as err:
        if os.path.islink(p):
            raise PosebenchError("cannot read file: a dangling symbolic link (its target does "
                                 "not exist)", file=p) from None
        raise PosebenchError(f"cannot read file ({err.strerror or err})", file=p) from None
    except OSError as err:
        raise PosebenchError(f"cannot read file ({err.strerror or err})", file=p) from None
    if not stat.S_ISREG(st.st_mode):
        raise PosebenchError(f"is {_kind(st.st_mode)}, not a regular file; refusing to read it",
                             file=p)
    return st


def read_input(path, *, max_bytes: int, what: str = "file") -> bytes:
    """The bytes of the regular file ``path`` (at most ``max_bytes``), never blocking.

    Raises:
        PosebenchError: not a regular file, a dangling link, unreadable, or larger than
            ``max_bytes`` (``what`` names the kind of file in the message).
    """
    p = os.fspath(path)
    check_regular(p)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(p, flags)
    except OSError as err:
        raise PosebenchError(f"cannot read file ({err.strerror or err})", file=p) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):  # swapped between stat and open
            raise PosebenchError(f"is {_kind(st.st_mode)}, not a regular file; refusing to read "
                                 "it", file=p)
        if st.st_size > max_bytes:
            raise PosebenchError(f"is {st.st_size} bytes; a {what} may hold at most {max_bytes} "
                                 "bytes (docs/format.md, Limits)", file=p)
        chunks, total = [], 0
        while True:
            b = os.read(fd, min(max_bytes + 1 - total, 16 * MiB) or 1)
            if not b:
                break
            chunks.append(b)
            total += len(b)
            if total > max_bytes:
                raise PosebenchError(f"holds more than {max_bytes} bytes, the limit for a {what} "
                                     "(docs/format.md, Limits)", file=p)
        return b"".join(chunks)
    except OSError as err:
        raise PosebenchError(f"cannot read file ({err.strerror or err})", file=p) from None
    finally:
        os.close(fd)


def check_inside(path, root) -> None:
    """Refuse ``path`` (found inside the submission folder ``root``) when its real path, after
    following symbolic links, is outside ``root``'s real path."""
    try:
        real = os.path.realpath(path)
        base = os.path.realpath(root)
    except (OSError, ValueError) as err:  # pragma: no cover - a loop of links, a bad name
        raise PosebenchError(f"cannot resolve the path ({err})", file=path) from None
    if os.path.commonpath([real, base]) != base:
        raise PosebenchError("is a symbolic link to a file outside the submission folder; "
                             "refusing to read it (copy the file into the folder)", file=path)


def check_overwrite(path, force: bool) -> None:
    """The one overwrite rule: an existing output ``path`` is refused unless ``force``."""
    if not force and os.path.lexists(path):
        raise PosebenchError("exists; pass --force to overwrite it", file=path)


_UMASK: int | None = None


def _umask() -> int:
    global _UMASK
    if _UMASK is None:
        _UMASK = os.umask(0o022)
        os.umask(_UMASK)
    return _UMASK


def fsync_folder(folder) -> None:
    """fsync a folder (so a rename into it is durable); a no-op where folders cannot be opened."""
    try:
        dfd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without folder descriptors
        return
    try:
        os.fsync(dfd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(dfd)


def write_file(path, data, *, force: bool = True) -> Path:
    """Write ``data`` (``str``, as UTF-8 with ``\\n`` newlines, or ``bytes``) to ``path``,
    creating its folder; returns the ``Path``. The write is atomic (:func:`write_atomic`: a
    temporary file in the same folder, fsynced and renamed), so a kill or a full disk leaves the
    previous content intact. ``force=False`` refuses an existing ``path`` (the overwrite rule).
    An ``OSError`` (a folder in the way, no permission, disk full) raises
    :class:`~posebench.errors.PosebenchError` naming ``path``."""
    return write_atomic(path, data, force=force)


def write_atomic(path, data, *, force: bool = True) -> Path:
    """Write ``data`` (``str`` as UTF-8 with ``\\n`` newlines, or ``bytes``) to ``path``
    atomically: a temporary file in the same folder, fsynced, then ``os.replace``. On failure the
    temporary file is removed and what ``path`` held before is intact.

    Args:
        force: ``False`` refuses an existing ``path`` (:func:`check_overwrite`).

    Raises:
        PosebenchError: ``path`` is a folder, exists without ``force``, or cannot be written
            (no permission, disk full: the ``OSError`` reason is named).
    """
    from posebench.errors import make_folder

    p = Path(path)
    if p.is_dir():
        raise PosebenchError("cannot write: is a folder; expected a file path", file=p)
    check_overwrite(p, force)
    try:
        folder = make_folder(p.parent if str(p.parent) else ".")
    except PosebenchError as err:
        if not err.message.startswith("cannot"):  # a file in the way: its own message
            raise
        raise PosebenchError(f"cannot write: {err.message}", file=err.file) from None
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=folder)
    except OSError as err:
        raise PosebenchError(f"cannot write ({err.strerror or err})", file=p) from None
    try:
        try:
            view = memoryview(raw)
            while view:
                n = os.write(fd, view[: 8 * MiB])
                view = view[n:]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, p)
    except OSError as err:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise PosebenchError(f"cannot write ({err.strerror or err}); nothing was written",
                             file=p) from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    fsync_folder(folder)
    return p


@contextlib.contextmanager
def atomic_folder(path, *, force: bool = False):
    """Build a multi-file output in a temporary folder beside ``path`` and rename it to ``path``
    at the end; yields the temporary folder (a ``Path``). On an exception the temporary folder is
    removed and ``path`` is untouched. An existing ``path`` is refused unless ``force``; with
    ``force`` it is replaced only once the new folder is complete."""
    import shutil

    from posebench.errors import make_folder

    final = Path(path)
    if final.exists() and not final.is_dir():
        raise PosebenchError("exists and is not a folder", file=final)
    if final.exists() and any(final.iterdir()):
        check_overwrite(final, force)
    try:
        parent = make_folder(final.parent if str(final.parent) else ".")
    except PosebenchError as err:
        raise PosebenchError(f"cannot write the folder: {err.message}", file=final) from None
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".tmp", dir=parent))
    except OSError as err:
        raise PosebenchError(f"cannot create the folder ({err.strerror or err})",
                             file=final) from None
    os.chmod(tmp, 0o777 & ~_umask())
    try:
        yield tmp
        old = None
        if final.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".old", dir=parent))
            os.rmdir(old)
            os.replace(final, old)
        try:
            os.replace(tmp, final)
        except OSError:
            if old is not None:
                os.replace(old, final)
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        fsync_folder(parent)
    except OSError as err:
        shutil.rmtree(tmp, ignore_errors=True)
        raise PosebenchError(f"cannot write ({err.strerror or err}); nothing was written",
                             file=final) from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextlib.contextmanager
def staged_output(out_dir, *, force: bool = False):
    """Write several files into the (possibly existing, possibly shared) folder ``out_dir`` all
    or nothing: yields a hidden staging folder inside ``out_dir``; when the block ends, every
    file in it is checked against :func:`check_overwrite` (before anything moves), fsynced and
    renamed into ``out_dir`` (subfolders included). On an exception, or a refused overwrite, the
    staging folder is removed, ``out_dir`` holds nothing new (a folder this call created is
    removed too) and existing files are untouched. Other files in ``out_dir`` are never
    touched."""
    import shutil

    from posebench.errors import make_folder

    out = Path(out_dir)
    created = not out.exists()
    try:
        out = make_folder(out)
        stage = Path(tempfile.mkdtemp(prefix=".posebench-staging-", dir=out))
    except (OSError, PosebenchError) as err:
        msg = err.message if isinstance(err, PosebenchError) else (err.strerror or str(err))
        raise PosebenchError(f"cannot create folder: {msg}", file=out_dir) from None

    def cleanup():
        shutil.rmtree(stage, ignore_errors=True)
        if created:
            with contextlib.suppress(OSError):
                os.rmdir(out)

    try:
        yield stage
        rels = sorted(p.relative_to(stage) for p in stage.rglob("*") if not p.is_dir())
        for rel in rels:
            check_overwrite(out / rel, force)
        for rel in rels:
            fd = os.open(stage / rel, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        for rel in rels:
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            os.replace(stage / rel, out / rel)
        shutil.rmtree(stage, ignore_errors=True)
        fsync_folder(out)
    except OSError as err:
        cleanup()
        raise PosebenchError(f"cannot write ({err.strerror or err}); nothing was written",
                             file=out_dir) from None
    except BaseException:
        cleanup()
        raise
