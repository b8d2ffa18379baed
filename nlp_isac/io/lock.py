"""The file lock of a writer that rewrites a file many times (the Monte Carlo sweep).

`sweep_lock(target)` holds an exclusive lock on ``.<name>.lock`` next to the file ``target``
resolves to, so a symbolic link and its target share one lock, and two writers of one file
cannot interleave. On POSIX the lock is an `fcntl.flock` and its file is removed on release
(no ``.lock`` files are left behind); elsewhere `filelock`. A lock that is held raises
`nlp_isac.core.errors.ResultsFileError` at once (no waiting).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

import filelock

from nlp_isac.core.errors import ResultsFileError

__all__ = ["sweep_lock"]


@contextlib.contextmanager
def sweep_lock(target: Path) -> Iterator[None]:
    """Exclusive lock on ``.<name>.lock`` next to the file ``target`` resolves to.

    The path is resolved first, so a symbolic link and its target share one lock. On POSIX
    the lock is an `fcntl.flock` on that file, which is removed again on release (no
    ``.lock`` files are left behind): the holder unlinks it before unlocking, and a process
    that locked a file that is no longer the one at that path retries. Elsewhere `filelock`.

    Raises
    ------
    ResultsFileError
        If another process holds the lock or the lock file cannot be created.
    """
    real = target.resolve()
    lock_path = real.with_name(f".{real.name}.lock")
    busy = ResultsFileError(f"{target} is being written by another sweep (lock "
                            f"{lock_path} is held); wait for it or use another --out")
    try:
        import fcntl  # POSIX only (filelock elsewhere)
    except ImportError:  # pragma: no cover - not POSIX
        lock = filelock.FileLock(lock_path, timeout=0)
        try:
            lock.acquire()
        except filelock.Timeout:
            raise busy from None
        except OSError as exc:
            raise ResultsFileError(f"cannot write {target}: cannot create {lock_path.name}: "
                                   f"{exc.strerror}") from exc
        try:
            yield
        finally:
            lock.release()
        return
    for _ in range(100):
        try:
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise ResultsFileError(f"cannot write {target}: cannot create {lock_path.name}: "
                                   f"{exc.strerror}") from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise busy from None
        try:
            same = os.fstat(fd).st_ino == os.stat(lock_path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # we locked a file its holder had just removed: take the new one
    else:  # pragma: no cover - 100 lost races in a row
        raise busy
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            lock_path.unlink()
        os.close(fd)

