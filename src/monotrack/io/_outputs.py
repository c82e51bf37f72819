"""Writing outputs without damage: a lock per output folder, every file through a temporary
name, and one error for every filesystem failure.

- :func:`output_dir` / :func:`output_file` check an output path *before* any long computation
  (a regular file where a folder is expected, a folder under a regular file, a read-only or
  missing place, a directory where a file is expected) by creating and removing a probe file
  there: the one test that answers for permissions, read-only mounts and pseudo file systems.
- :class:`FolderLock` holds ``OUT/.monotrack.lock`` for as long as a command writes to ``OUT``:
  a second command on the same folder is refused with the first one's process id, and a lock
  left by a killed run is recognised (the operating system drops a killed process's lock) and
  taken over.
- :func:`atomic_write`, :func:`atomic_path`, :func:`write_text`, :func:`save_npy` write to a
  temporary file beside
  the target, flush it to disk, then rename it over the target (atomic on POSIX and Windows):
  a reader sees the old file or the new one, never a truncated one, also when the disk fills up
  or the process is killed.
- :func:`filesystem_error` turns an :class:`OSError` into an :class:`~monotrack.InputError`
  naming the path and the problem (the CLI prints it as one line, exit status 2).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import socket
import tempfile
from pathlib import Path

import numpy as np

from monotrack.errors import InputError

__all__ = ["FolderLock", "atomic_path", "atomic_write", "filesystem_error", "output_dir", "output_file",
           "save_npy", "write_text"]

#: The lock file of an output folder.
LOCK_NAME = ".monotrack.lock"
#: The names :func:`atomic_write` and :func:`atomic_path` give their temporaries
#: (``.NAME.XXXXXXXX.tmp``, or ``.NAME.XXXXXXXX.tmp.EXT`` keeping the target's extension).
_TEMPORARY = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp(\.[A-Za-z0-9]+)?$")


def filesystem_error(exc: OSError, path: str | Path | None = None,
                     flag: str | None = None) -> InputError:
    """An :class:`~monotrack.InputError` for a failed filesystem operation.

    Parameters
    ----------
    exc : OSError
    path : str or Path, optional
        The path the user gave (default: the one the error names).
    flag : str, optional
        The command-line flag that gave it (``--out``).
    """
    where = path if path is not None else getattr(exc, "filename", None)
    reason = exc.strerror or str(exc)
    if exc.errno == errno.ENOSPC:
        reason = "no space left on the device; nothing was replaced"
    elif exc.errno == errno.EDQUOT:
        reason = "disk quota exceeded; nothing was replaced"
    return InputError(f"cannot write here ({reason})", where, flag)


def _probe(folder: Path, path: Path, flag: str | None) -> None:
    """Create and remove a file in ``folder`` (raises InputError naming ``path``)."""
    try:
        fd, name = tempfile.mkstemp(prefix=".monotrack-probe-", dir=folder)
    except OSError as exc:
        raise filesystem_error(exc, path, flag) from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(name)


def _first_existing(path: Path) -> Path:
    p = path
    while not p.exists() and not p.is_symlink() and p != p.parent:
        p = p.parent
    return p


def output_dir(path: str | Path, flag: str | None = "--out", create: bool = True) -> Path:
    """Check (and by default create) an output folder before the work starts.

    Parameters
    ----------
    path : str or Path
    flag : str, optional
        The flag that gave the path, for the message.
    create : bool
        Create the folder (with its parents). Without, only check that it could be.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        The path is a regular file, lies under one, or cannot be written.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError("exists and is not a folder", path, flag)
    base = _first_existing(path)
    if not base.is_dir():
        raise InputError(f"{base} is a file, not a folder", path, flag)
    if create:
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise filesystem_error(exc, path, flag) from None
        _probe(path, path, flag)
    else:
        _probe(base, path, flag)
    return path


def output_file(path: str | Path, flag: str | None = "--out", create_parent: bool = True) -> Path:
    """Check an output file's path before the work starts (the file itself is not created).

    Raises
    ------
    InputError
        The path is a folder, its folder is a file or cannot be written.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError("is a folder; expected a file name", path, flag)
    parent = path.parent if str(path.parent) else Path(".")
    base = _first_existing(parent)
    if not base.is_dir():
        raise InputError(f"{base} is a file, not a folder", path, flag)
    if create_parent and not parent.exists():
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise filesystem_error(exc, path, flag) from None
    _probe(parent if parent.exists() else base, path, flag)
    return path


@contextlib.contextmanager
def atomic_write(path: str | Path, mode: str = "w", flag: str | None = None, **open_kw):
    """Open a temporary file beside ``path``; on success flush it and rename it onto ``path``.

    On any failure the temporary file is removed and ``path`` is left as it was; an
    :class:`OSError` becomes an :class:`~monotrack.InputError` naming ``path``.

    Parameters
    ----------
    path : str or Path
    mode : {"w", "wb"}
    flag : str, optional
        The flag that named the path, for the message.
    **open_kw
        Passed to :func:`open` (``newline``, ``encoding``).
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_write writes whole files (mode 'w' or 'wb'), not {mode!r}")
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise filesystem_error(exc, path, flag) from None
    ok = False
    try:
        with os.fdopen(fd, mode, **open_kw) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
        ok = True
    except OSError as exc:
        raise filesystem_error(exc, path, flag) from None
    finally:
        if not ok:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


@contextlib.contextmanager
def atomic_path(path: str | Path, flag: str | None = None):
    """Yield a temporary path beside ``path`` (with its extension) for writers that take a file
    name (ezc3d, pyarrow, an encoder re-reading its output); on success rename it onto ``path``.

    The temporary is created empty: a writer that leaves it empty has failed (an
    :class:`~monotrack.InputError` naming ``path``); on any failure it is removed and ``path``
    is left as it was, an :class:`OSError` becoming an InputError naming ``path``.
    """
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{path.suffix}",
                                   dir=path.parent)
    except OSError as exc:
        raise filesystem_error(exc, path, flag) from None
    os.close(fd)
    ok = False
    try:
        yield Path(tmp)
        if os.stat(tmp).st_size == 0:
            raise InputError("writing failed (no content was produced)", path, flag)
        with open(tmp, "rb") as fh:  # on the disk before it replaces anything
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
        ok = True
    except OSError as exc:
        raise filesystem_error(exc, path, flag) from None
    finally:
        if not ok:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def write_text(path: str | Path, text: str, flag: str | None = None) -> Path:
    """Write a text file atomically (see :func:`atomic_write`); returns the path."""
    with atomic_write(path, "w", flag, encoding="utf-8", newline="") as fh:
        fh.write(text)
    return Path(path)


def save_npy(path: str | Path, array, flag: str | None = None) -> Path:
    """``numpy.save`` atomically (see :func:`atomic_write`); returns the path."""
    with atomic_write(path, "wb", flag) as fh:
        np.save(fh, np.asarray(array), allow_pickle=False)
    return Path(path)


class FolderLock:
    """Exclusive use of an output folder by one command at a time.

    ``OUT/.monotrack.lock`` is locked with the operating system's advisory lock
    (``fcntl.flock``; ``msvcrt.locking`` on Windows), which is released when the process ends,
    killed or not: a lock file nobody holds is stale and is taken over. The file records the
    holder (host, process id, command) for the refusal's message. On a network file system
    without working locks, two runs on one folder are not detected: use one folder per run.

    Parameters
    ----------
    folder : str or Path
        The output folder (created).
    command : str
        What is writing there (for the message a second command gets).
    flag : str, optional
        The flag that named the folder.

    Examples
    --------
    >>> with FolderLock(out, "track"):  # doctest: +SKIP
    ...     write_everything(out)
    """

    def __init__(self, folder: str | Path, command: str, flag: str | None = "--out"):
        self.folder = Path(folder)
        self.command = command
        self.flag = flag
        self._fh = None
        self.took_over: dict | None = None

    @property
    def path(self) -> Path:
        return self.folder / LOCK_NAME

    def acquire(self) -> FolderLock:
        output_dir(self.folder, self.flag)
        for _ in range(20):
            try:
                fh = open(self.path, "a+")
            except OSError as exc:
                raise filesystem_error(exc, self.folder, self.flag) from None
            if not _try_lock(fh):
                fh.seek(0)
                holder = _holder(fh.read())
                fh.close()
                raise InputError(f"in use by another monotrack "
                                 f"{holder.get('command', 'command')} (process "
                                 f"{holder.get('pid', '?')} on {holder.get('host', '?')}); wait "
                                 "for it to finish or use another folder", self.folder, self.flag)
            if _same_file(fh, self.path):
                break
            _unlock(fh)  # the holder removed this file as we opened it: lock the new one
            fh.close()
        else:  # pragma: no cover - twenty races in a row
            raise InputError("could not lock the folder", self.folder, self.flag)
        fh.seek(0)
        previous = _holder(fh.read())
        if previous:
            self.took_over = previous  # a killed run's lock: nobody held it
        for p in self.folder.glob(".*.tmp"):  # a killed writer's temporaries (we hold the lock)
            if _TEMPORARY.match(p.name):
                with contextlib.suppress(OSError):
                    p.unlink()
        fh.seek(0)
        fh.truncate()
        fh.write(json.dumps({"command": self.command, "pid": os.getpid(),
                             "host": socket.gethostname()}) + "\n")
        fh.flush()
        self._fh = fh
        return self

    def release(self) -> None:
        if self._fh is None:
            return
        with contextlib.suppress(OSError):
            self._fh.seek(0)
            self._fh.truncate()
            self._fh.flush()
        with contextlib.suppress(OSError):
            self.path.unlink()
        _unlock(self._fh)
        self._fh.close()
        self._fh = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _same_file(fh, path: Path) -> bool:
    try:
        return os.path.samestat(os.fstat(fh.fileno()), os.stat(path))
    except OSError:
        return False


def _holder(text: str) -> dict:
    try:
        d = json.loads(text)
    except ValueError:
        return {}
    return d if isinstance(d, dict) else {}


try:  # POSIX
    import fcntl

    def _try_lock(fh) -> bool:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False
        except OSError as exc:  # no locks on this file system: run unlocked, but say so
            if exc.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS):
                return True
            raise
        return True

    def _unlock(fh) -> None:
        with contextlib.suppress(OSError):
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)

except ImportError:  # pragma: no cover - Windows
    import msvcrt

    def _try_lock(fh) -> bool:
        try:
            fh.seek(0)
            msvcrt.locking(fh.fileno(), msvcrt.LK_NBLCK, 1)
        except OSError:
            return False
        return True

    def _unlock(fh) -> None:
        with contextlib.suppress(OSError):
            fh.seek(0)
            msvcrt.locking(fh.fileno(), msvcrt.LK_UNLCK, 1)
