"""The file lock of every writer that rewrites a file (a sweep, a results file's append).

`file_lock(target)` holds an exclusive lock on ``.<name>.lock`` next to the file ``target``
resolves to, so a symbolic link and its target share one lock, and two writers of one file
cannot interleave a read-modify-write. On POSIX the lock is an `fcntl.flock` and its file is
removed on release (no ``.lock`` files are left behind); elsewhere `filelock`. A lock held
longer than ``wait_s`` raises `nlp_isac.core.errors.ResultsFileError`. `sweep_lock` (a sweep
holds its file for the whole run) does not wait; a results file's writer waits for the
other's write to end (`nlp_isac.io.results_file.write_results`).
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import filelock

from nlp_isac.core.errors import ResultsFileError

__all__ = ["file_lock", "sweep_lock"]

#: Seconds between two tries of a held lock.
POLL_S = 0.05


def sweep_lock(target: Path) -> contextlib.AbstractContextManager[None]:
    """`file_lock` of a sweep file: refused at once when another sweep holds it."""
    return file_lock(target, what="sweep")


@contextlib.contextmanager
def file_lock(target: Path, *, wait_s: float = 0.0, what: str = "sweep"
              ) -> Iterator[None]:
    """Exclusive lock on ``.<name>.lock`` next to the file ``target`` resolves to.

    Tried every `POLL_S` seconds for up to ``wait_s`` (0: once); ``what`` names the other
    writer in the message.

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
    busy = ResultsFileError(f"{target} is being written by another {what} (lock "
                            f"{lock_path} is held); wait for it or use another --out")
    deadline = time.monotonic() + wait_s
    try:
        import fcntl  # POSIX only (filelock elsewhere)
    except ImportError:  # pragma: no cover - not POSIX
        lock = filelock.FileLock(lock_path, timeout=wait_s)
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
        if not _flock(fcntl, fd, deadline):
            os.close(fd)
            raise busy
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



def _flock(fcntl: Any, fd: int, deadline: float) -> bool:
    """Take the exclusive flock of ``fd``, trying until ``deadline``; False when held."""
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except OSError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(POLL_S)
