"""Output folders and staged files: nothing the toolkit writes replaces a file that is not its
own, and nothing is left half-written.

* `staged_path(target)` yields a temporary path next to ``target``; when the block ends
  normally the file is flushed to disk and renamed onto ``target`` (``os.replace``), on any
  exception (a Ctrl-C too) it is removed. Figures are written this way.
* An output folder keeps a manifest, ``.nlp_isac-outputs.json``: the name and SHA-256 of
  every file the toolkit wrote there. `check_targets` refuses a target that is one of the
  command's inputs (always) or that exists and is not the toolkit's (its content is not the
  one the manifest records), unless ``force``; `record_outputs` updates the manifest.
* `remove_stale_staging` deletes the staging folders ``.nlp_isac-staging-<pid>`` and the
  staged files of killed writers (a pid no longer running).

Why and what is checked: docs/trust.md.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import secrets
import shutil
from collections.abc import Iterable, Iterator
from pathlib import Path

from nlp_isac.core.errors import OutputWriteError, ResultsFileError

__all__ = ["MANIFEST", "STAGING_PREFIX", "check_targets", "is_ours", "pid_alive", "record_outputs",
           "remove_stale_staging", "staged_path"]

#: The manifest of an output folder: ``{"files": {name: sha256}}``.
MANIFEST = ".nlp_isac-outputs.json"
#: Prefix of the staging folder of a writer (its pid follows).
STAGING_PREFIX = ".nlp_isac-staging-"


@contextlib.contextmanager
def staged_path(target: Path) -> Iterator[Path]:
    """A temporary path next to ``target``, renamed onto it when the block ends normally.

    Raises
    ------
    OutputWriteError
        If flushing or renaming fails (the temporary file is removed, ``target`` untouched).
    """
    tmp = target.with_name(f".{target.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    done = False
    try:
        yield tmp
        try:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(tmp, target)
        except OSError as exc:
            raise OutputWriteError(f"cannot write {target}: {exc.strerror or exc}; nothing "
                                   "was changed there") from None
        done = True
    finally:  # any exception, a KeyboardInterrupt too: no partial file is left
        if not done:
            with contextlib.suppress(OSError):
                tmp.unlink()


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _manifest(folder: Path) -> dict[str, str]:
    """The manifest's ``{name: sha256}`` ({} when missing or unreadable: nothing is ours)."""
    try:
        data = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
        files = data["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    return {str(k): str(v) for k, v in files.items()} if isinstance(files, dict) else {}


def is_ours(target: Path) -> bool:
    """Whether ``target`` is a regular file the toolkit wrote, unchanged since (its SHA-256
    is the one its folder's manifest records)."""
    if target.is_symlink() or not target.is_file():
        return False
    want = _manifest(target.parent).get(target.name)
    try:
        return want is not None and _digest(target) == want
    except OSError:
        return False


def check_targets(folder: Path, names: Iterable[str], *, inputs: Iterable[Path] = (),
                  force: bool = False) -> None:
    """Refuse to write ``folder/name`` over a file that is not the toolkit's.

    An input of the command is never an output (even with ``force``); a directory is never
    replaced; any other existing file must be one the toolkit wrote (`is_ours`) unless
    ``force``.

    Raises
    ------
    ResultsFileError
        Naming the file and the fix (exit 2); nothing has been written then.
    """
    ins = [Path(i) for i in inputs]
    for name in names:
        target = folder / name
        if not (target.exists() or target.is_symlink()):
            continue
        for inp in ins:
            with contextlib.suppress(OSError):
                if inp.exists() and os.path.samefile(target, inp):
                    raise ResultsFileError(f"{target}: is an input of this command "
                                           f"({inp}); refusing to overwrite it (choose "
                                           "another --out)")
        if target.is_dir() and not target.is_symlink():
            raise ResultsFileError(f"{target}: is a directory; refusing to replace it "
                                   "(choose another --out)")
        if not force and not is_ours(target):
            raise ResultsFileError(f"{target}: exists and was not written by nlp-isac (or "
                                   "was changed since); refusing to overwrite it (pass "
                                   "--force to replace it, or choose another --out)")


def record_outputs(folder: Path, names: Iterable[str]) -> None:
    """Add ``names`` (files now in ``folder``) with their SHA-256 to the folder's manifest
    (written atomically; best effort: a folder without a manifest only makes later runs
    ask for ``--force``)."""
    files = _manifest(folder)
    for name in names:
        with contextlib.suppress(OSError):
            files[name] = _digest(folder / name)
    text = json.dumps({"format": "nlp_isac-outputs", "files": dict(sorted(files.items()))},
                      indent=1)
    with contextlib.suppress(OSError, OutputWriteError), staged_path(folder / MANIFEST) as tmp:
        tmp.write_text(text + "\n", encoding="utf-8")


def remove_stale_staging(folder: Path) -> None:
    """Delete the staging folders (``.nlp_isac-staging-<pid>``) of writers no longer
    running, and their staged temporary files."""
    pattern = re.compile(rf"^{re.escape(STAGING_PREFIX)}(\d+)$")
    temp = re.compile(r"^\..+\.(\d+)\.[0-9a-f]{8}\.tmp$")  # a `staged_path` file
    with contextlib.suppress(OSError):
        for entry in folder.iterdir():
            m = pattern.match(entry.name) or temp.match(entry.name)
            if not m or int(m.group(1)) == os.getpid() or pid_alive(int(m.group(1))) \
                    or entry.is_symlink():
                continue
            if entry.is_dir() and m.re is pattern:
                shutil.rmtree(entry, ignore_errors=True)
            elif entry.is_file() and m.re is temp:
                with contextlib.suppress(OSError):
                    entry.unlink()


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` is running (a staged file's writer)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True
