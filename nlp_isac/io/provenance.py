"""Provenance of every output: the versions of the libraries and the git commit of the code.

Every HDF5 file this package or its scripts write records the provenance of the process that
wrote it as root attributes, every JSON document as a top-level ``"provenance"`` key, and
``nlp-isac --version`` prints it (`describe`). One record (`provenance`, computed once per
process)::

    {"versions": {"python": "3.11.7", "numpy": "2.4.6", "scipy": ..., "cvxpy": ...,
                  "clarabel": ..., "scs": ..., "casadi": ..., "ipopt": "3.14.19",
                  "h5py": ..., "nlp_isac": "0.1.0"},
     "git_commit": "<40 hex digits>" or null,
     "git_dirty": true, false or null}

Versions are read without importing the libraries; IPOPT's is asked of the library casadi
loads (``"unknown"`` when it cannot tell); the git state is None outside the package's own
checkout. Never raises. A file rewritten by later processes keeps the first write's record
besides the last's. How each part is found, and why first and last: docs/design/files.md.

HDF5 root attributes (`to_attrs`; scalars only, no booleans, so netCDF reads them)::

    versions_json             str   JSON object of the versions (the last write)
    version_<name>            str   one per library: version_python, ..., version_nlp_isac
    git_commit                str   40 hex digits, "" when there is none
    git_dirty                 int8  1 dirty, 0 clean, -1 unknown (no commit)
    created_provenance_json   str   JSON of the first write's record

The ``version_`` prefix is reserved (a rewrite replaces those attributes). Readers
(`from_attrs`, `created_from_attrs`) return None for a file without them.
"""

from __future__ import annotations

import copy
import ctypes
import functools
import importlib.util
import json
import os
import platform
import subprocess
from collections.abc import Mapping, MutableMapping
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

__all__ = [
    "ATTRS",
    "NAMES",
    "NOT_INSTALLED",
    "UNKNOWN",
    "created_from_attrs",
    "describe",
    "from_attrs",
    "git_state",
    "ipopt_version",
    "is_own_attr",
    "provenance",
    "stamp",
    "to_attrs",
    "versions",
]

#: The entries of ``versions``, in this order; each but ``python`` and ``ipopt`` is the name
#: of a distribution.
NAMES = ("python", "numpy", "scipy", "cvxpy", "clarabel", "scs", "casadi", "ipopt", "h5py",
         "nlp_isac")
#: Version of a distribution that is not installed.
NOT_INSTALLED = "not installed"
#: IPOPT's version when the library cannot tell it.
UNKNOWN = "unknown"
#: Seconds each git command may take.
GIT_TIMEOUT_S = 5.0
#: Prefix of the per-library root attributes.
VERSION_PREFIX = "version_"
#: Root attributes written by `to_attrs`.
ATTRS = ("versions_json", *(VERSION_PREFIX + n for n in NAMES), "git_commit", "git_dirty",
         "created_provenance_json")


# --------------------------------------------------------------------------- versions
def distribution_version(name: str) -> str:
    """``importlib.metadata.version(name)``, or `NOT_INSTALLED`."""
    try:
        return version(name)
    except PackageNotFoundError:
        return NOT_INSTALLED


def _ipopt_libraries(folder: Path) -> list[Path]:
    """IPOPT's shared library in casadi's folder (Linux ``libipopt.so.3``, macOS
    ``libipopt.3.dylib``, Windows ``libipopt-3.dll``); not sIPOPT's, not casadi's plugin."""
    found = []
    for path in sorted(folder.glob("*ipopt*")):
        name = path.name.lower()
        if not name.startswith(("libipopt", "ipopt")) or name.endswith((".la", ".pc", ".a",
                                                                        ".lib")):
            continue
        if ".so" in name or name.endswith((".dylib", ".dll")):
            found.append(path)
    # the shortest name first: the soname link (libipopt.so.3) rather than the real file
    return sorted(found, key=lambda p: (len(p.name), p.name))


def _casadi_folder() -> Path | None:
    """casadi's package folder, found without importing casadi."""
    try:
        spec = importlib.util.find_spec("casadi")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations)))


@functools.cache
def ipopt_version() -> str:
    """The version of the IPOPT library casadi's ``ipopt`` plugin loads, as that library
    reports it (``GetIpoptVersion``), or `UNKNOWN`; see the module docstring."""
    folder = _casadi_folder()
    if folder is None:
        return UNKNOWN
    for path in _ipopt_libraries(folder):
        try:
            lib = ctypes.CDLL(str(path))
            get = lib.GetIpoptVersion
        except (OSError, AttributeError):  # does not load, or IPOPT < 3.14
            continue
        get.restype = None
        get.argtypes = [ctypes.POINTER(ctypes.c_int)] * 3
        major, minor, release = ctypes.c_int(-1), ctypes.c_int(-1), ctypes.c_int(-1)
        get(ctypes.byref(major), ctypes.byref(minor), ctypes.byref(release))
        if min(major.value, minor.value, release.value) < 0:
            continue
        return f"{major.value}.{minor.value}.{release.value}"
    return UNKNOWN


@functools.cache
def _versions() -> dict[str, str]:
    out = {}
    for name in NAMES:
        if name == "python":
            out[name] = platform.python_version()
        elif name == "ipopt":
            out[name] = ipopt_version()
        else:
            out[name] = distribution_version(name)
    return out


def versions() -> dict[str, str]:
    """``{name: version}`` for every entry of `NAMES` (computed once per process)."""
    return dict(_versions())


# --------------------------------------------------------------------------- git
def package_folder() -> Path:
    """The folder of the ``nlp_isac`` package (wherever this module lives inside it)."""
    import nlp_isac

    return Path(nlp_isac.__file__).resolve().parent


def _git(folder: Path, *args: str) -> str | None:
    """Output of ``git args`` run in ``folder``; None on any failure or timeout."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("GIT_")}
    env["GIT_OPTIONAL_LOCKS"] = "0"
    env["LC_ALL"] = "C"
    try:
        proc = subprocess.run(["git", *args], cwd=folder, env=env, capture_output=True,
                              text=True, timeout=GIT_TIMEOUT_S, check=False,
                              stdin=subprocess.DEVNULL)
    except (OSError, subprocess.SubprocessError, ValueError):
        return None
    return proc.stdout if proc.returncode == 0 else None


def _git_state(folder: Path) -> tuple[str | None, bool | None]:
    if not folder.is_dir():
        return None, None
    head = _git(folder, "rev-parse", "--verify", "HEAD")
    commit = head.strip() if head else ""
    if len(commit) < 40 or any(c not in "0123456789abcdef" for c in commit):
        return None, None
    # the folder must be the repository's own code, not an untracked copy inside a checkout
    if _git(folder, "ls-files", "--error-unmatch", "--", ".") is None:
        return None, None
    status = _git(folder, "status", "--porcelain", "--untracked-files=no")
    return commit, None if status is None else bool(status.strip())


@functools.cache
def _own_git_state() -> tuple[str | None, bool | None]:
    return _git_state(package_folder())


def git_state(folder: str | os.PathLike[str] | None = None) -> tuple[str | None, bool | None]:
    """(commit, dirty) of the checkout holding ``folder`` (default: this package's folder,
    computed once per process); (None, None) when it is not in a git checkout."""
    if folder is None:
        return _own_git_state()
    return _git_state(Path(folder))


# --------------------------------------------------------------------------- records
def provenance() -> dict[str, Any]:
    """The record of this process: versions, git commit and whether the tree was dirty
    (a new dict on each call; the values are computed once per process)."""
    commit, dirty = git_state()
    return {"versions": versions(), "git_commit": commit, "git_dirty": dirty}


def stamp(document: Mapping[str, Any], previous: Mapping[str, Any] | None = None
          ) -> dict[str, Any]:
    """``document`` with this process's record under ``"provenance"`` (JSON outputs).

    ``previous``: the document this one rewrites (read from the same file). Its first
    record (its ``"created_provenance"``, else its ``"provenance"``) is kept as
    ``"created_provenance"``; a previous document without either leaves it out (unknown).
    """
    out = {k: v for k, v in document.items() if k not in ("provenance", "created_provenance")}
    out["provenance"] = provenance()
    if previous is not None:
        first = previous.get("created_provenance") or previous.get("provenance")
        if isinstance(first, Mapping):
            out["created_provenance"] = copy.deepcopy(dict(first))
    return out


_NEW: Any = object()


def to_attrs(attrs: MutableMapping[str, Any], *, created: Mapping[str, Any] | None = _NEW
             ) -> None:
    """Write this process's record as HDF5 root attributes (module docstring).

    ``created``: the first write's record, from the file being rewritten
    (`created_from_attrs`); None when that file has none (the attribute is then left out);
    by default this write's (a new file).
    """
    import numpy as np

    rec = provenance()
    attrs["versions_json"] = json.dumps(rec["versions"])
    for name, value in rec["versions"].items():
        attrs[VERSION_PREFIX + name] = value
    attrs["git_commit"] = rec["git_commit"] or ""
    dirty = rec["git_dirty"]
    attrs["git_dirty"] = np.int8(-1 if dirty is None else int(dirty))
    first = rec if created is _NEW else created
    if first is not None:
        attrs["created_provenance_json"] = json.dumps(dict(first))
    elif "created_provenance_json" in attrs:
        del attrs["created_provenance_json"]


def is_own_attr(name: str) -> bool:
    """Whether a root attribute is one `to_attrs` writes (or a later version would: any
    ``version_<name>``), so a rewrite replaces it rather than copying it over."""
    return name in ATTRS or name.startswith(VERSION_PREFIX)


def _text(value: Any) -> str:
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if hasattr(value, "shape") and getattr(value, "shape", None) == ():
        return _text(value[()])
    return str(value)


def _json(value: Any) -> dict[str, Any] | None:
    try:
        out = json.loads(_text(value))
    except (TypeError, ValueError):
        return None
    return out if isinstance(out, dict) else None


def from_attrs(attrs: Mapping[str, Any]) -> dict[str, Any] | None:
    """The last write's record from HDF5 root attributes; None for a file without one."""
    if "versions_json" not in attrs:
        return None
    vers = _json(attrs["versions_json"])
    if vers is None:
        return None
    commit = _text(attrs.get("git_commit", "")) or None
    try:
        dirty_code = int(attrs.get("git_dirty", -1))
    except (TypeError, ValueError):
        dirty_code = -1
    dirty = None if dirty_code < 0 or commit is None else bool(dirty_code)
    return {"versions": {str(k): str(v) for k, v in vers.items()}, "git_commit": commit,
            "git_dirty": dirty}


def created_from_attrs(attrs: Mapping[str, Any]) -> dict[str, Any] | None:
    """The first write's record from HDF5 root attributes; None when unknown."""
    if "created_provenance_json" not in attrs:
        return None
    return _json(attrs["created_provenance_json"])


# --------------------------------------------------------------------------- display
def describe() -> str:
    """The table ``nlp-isac --version`` prints below its first line."""
    rec = provenance()
    width = max(len(n) for n in NAMES)
    lines = [f"{name:<{width}}  {value}" for name, value in rec["versions"].items()]
    commit, dirty = rec["git_commit"], rec["git_dirty"]
    if commit is None:
        git = "none (not a git checkout)"
    else:
        git = commit + {True: " (dirty: tracked files modified)", False: " (clean)",
                        None: ""}[dirty]
    lines.append(f"{'git':<{width}}  {git}")
    return "\n".join(lines)
