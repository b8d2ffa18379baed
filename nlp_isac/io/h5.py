"""HDF5 plumbing shared by the package's file formats: atomic writes, validated opening,
reading helpers and the common messages.

* `atomic_h5` builds a file in memory and `write_bytes_atomic` stages it as
  ``.<name>.<pid>.<token>.tmp`` next to the target, then renames it onto the target
  (``os.replace``): a crash or an exception never leaves a half-written target, and a failed
  write raises `OutputWriteError` with the target untouched. `remove_stale_temps` deletes the
  staged files of killed writers.
* `open_h5` opens a file of this package read-only and checks its root ``format`` and
  ``format_version``; it refuses soft and external links, virtual datasets and external
  storage. Every problem with an input file (missing, not HDF5, truncated, foreign,
  unexpected layout) raises `ResultsFileError` naming the file and the problem; `guard` turns
  the low-level errors of a reader into one.
* `axis` and `variable` write netCDF-readable dimension scales and datasets (``units``,
  ``long_name``, attached axes); `attr_str`, `check_group` and `version` read them back.
* The node table of both formats: `node_names`, `check_roles`, `PAPER_ROLES`.

The formats themselves: `nlp_isac.io.results_file` and `nlp_isac.study.sweep_file`
(layouts in docs/formats.md); why writes are staged: docs/design/files.md.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import re
import secrets
import stat
from collections.abc import Callable, Container, Iterator, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from nlp_isac.core.errors import OutputWriteError, ResultsFileError, echo
from nlp_isac.core.scenario import Scenario
from nlp_isac.io import files, provenance

__all__ = [
    "PAPER_ROLES",
    "STR",
    "atomic_h5",
    "attr_str",
    "axis",
    "check_group",
    "check_roles",
    "dataset",
    "file_format",
    "file_provenance",
    "format_version",
    "guard",
    "node_names",
    "open_error",
    "open_h5",
    "read_dataset",
    "regular_file_problem",
    "remove_stale_temps",
    "scenario_diff",
    "utc_now",
    "variable",
    "write_bytes_atomic",
]

#: Roles of the paper's three ground nodes (the node rows of version-1/2 files).
PAPER_ROLES = ("user", "target", "eavesdropper")
#: The dtype of every string dataset (UTF-8, variable length).
STR = h5py.string_dtype(encoding="utf-8")


# --------------------------------------------------------------------------- atomic writes
def _temp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")


def _fsync(path: Path) -> None:
    """Best-effort flush of a file (and its folder entry) to disk."""
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_h5(path: str | os.PathLike[str], **h5_kwargs: Any) -> Iterator[h5py.File]:
    """Write an HDF5 file atomically.

    Yields an `h5py.File` open for writing on an in-memory buffer. When the ``with`` block
    ends normally the file is closed and its bytes are written with plain file I/O to a
    temporary file next to ``path``, flushed to disk and renamed onto ``path`` with
    `os.replace` (atomic on POSIX and Windows). If the block raises, nothing is written.
    HDF5 itself never touches the disk, so a full disk is an ordinary ``OSError`` of that
    write (the HDF5 library can crash on one), reported as `OutputWriteError`: the temporary
    file is removed and ``path`` keeps its old content. A symbolic link ``path`` stays a link:
    the file it points to is replaced.

    Parameters
    ----------
    path : path-like
        Target file. Its folder must exist.
    **h5_kwargs
        Passed to `h5py.File` (e.g. ``libver``, ``track_order``).

    Yields
    ------
    h5py.File

    Raises
    ------
    ResultsFileError
        If the folder is missing or ``path`` is a directory (checked before the block runs).
    OutputWriteError
        If the temporary file cannot be written or renamed onto ``path`` (disk full, no
        permission, I/O error).

    Examples
    --------
    >>> with atomic_h5("out.h5") as f:  # doctest: +SKIP
    ...     f.attrs["format"] = "nlp_isac-sweep"
    """
    target = Path(path)
    if target.is_symlink():
        target = target.resolve()
    if not target.parent.is_dir():
        raise ResultsFileError(
            f"cannot write {target}: folder {target.parent} does not exist")
    if target.is_dir():
        raise ResultsFileError(f"cannot write {target}: it is a directory")
    # HDF5's in-memory "core" driver (not a Python file object: HDF5 would call back into
    # Python for every write, where a Ctrl-C could interrupt it half-way)
    handle = h5py.File(f"nlp_isac-{os.getpid()}-{secrets.token_hex(8)}.h5", "w",
                       driver="core", backing_store=False, **h5_kwargs)
    try:
        yield handle
        handle.flush()
        image = handle.id.get_file_image()
    finally:
        handle.close()
    write_bytes_atomic(target, image)


def write_bytes_atomic(target: Path, data: bytes | memoryview) -> None:
    """Write ``data`` to ``target`` through a temporary file and `os.replace`.

    Raises
    ------
    OutputWriteError
        On any OS error. On any exception (an interrupt too) the temporary file is removed
        and ``target`` is untouched.
    """
    tmp = _temp_path(target)
    done = False
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        try:
            view = memoryview(data)
            while view:
                view = view[_os_write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, target)
        done = True
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise OutputWriteError(f"cannot write {target}: {reason} (errno {exc.errno}); "
                               "nothing was changed there") from None
    finally:  # also on Ctrl-C (KeyboardInterrupt): no staged file is left behind
        if not done:
            with contextlib.suppress(OSError):
                tmp.unlink()
    _fsync(target.parent)


def _os_write(fd: int, data: memoryview) -> int:
    """`os.write` (a seam for fault-injection tests)."""
    return os.write(fd, data)


def file_format(path: str | os.PathLike[str]) -> str | None:
    """The root ``format`` attribute of an existing HDF5 file of this package, else None
    (not HDF5, unreadable, or HDF5 without a ``format`` attribute); a `ResultsFileError`
    when another program holds the file's HDF5 lock (`open_error`)."""
    p = Path(path)
    try:
        if regular_file_problem(p) is not None or not h5py.is_hdf5(p):
            return None
        with h5py.File(p, "r") as f:
            value = f.attrs.get("format", None)
    except BlockingIOError as exc:  # another writer holds it: not "foreign", maybe good
        raise open_error(p, exc) from exc
    except (OSError, RuntimeError, ValueError):
        return None
    return None if value is None else attr_str(value)


def file_provenance(path: str | os.PathLike[str]
                    ) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
    """(last write's, first write's) provenance records (`nlp_isac.io.provenance`) of any HDF5
    file this package or its scripts wrote; None for what the file does not record (files
    written before provenance was kept).

    Raises
    ------
    ResultsFileError
        If the file is missing or not a readable HDF5 file.
    """
    p = Path(path)
    try:
        with h5py.File(p, "r") as f:
            attrs = dict(f.attrs)
    except (OSError, RuntimeError, ValueError) as exc:
        raise ResultsFileError(f"{p}: cannot be read as HDF5 ({exc})") from exc
    return provenance.from_attrs(attrs), provenance.created_from_attrs(attrs)


def remove_stale_temps(target: Path) -> None:
    """Delete temporary files of `atomic_h5` left by killed writers of ``target``."""
    pattern = re.compile(rf"^\.{re.escape(target.name)}\.(\d+)\.[0-9a-f]+\.tmp$")
    for entry in target.parent.iterdir():
        m = pattern.match(entry.name)
        if not m:
            continue
        pid = int(m.group(1))
        if pid == os.getpid() or files.pid_alive(pid):
            continue
        with contextlib.suppress(OSError):
            entry.unlink()


# --------------------------------------------------------------------------- validated open
def regular_file_problem(path: str | os.PathLike[str]) -> str | None:
    """Why ``path`` cannot be read as an input file ("no such file", "is a directory", "is
    a FIFO ..."), or None for a regular file. Checked with `os.stat` before any open: a
    FIFO, socket or device would block a reader or never end."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return "no such file"
    except OSError as exc:
        return f"cannot be read: {exc.strerror or exc}"
    if stat.S_ISDIR(mode):
        return "is a directory, not a file"
    if not stat.S_ISREG(mode):
        kind = ("a FIFO" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode)
                else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "special")
        return f"is {kind}, not a regular file; give a file"
    return None


def open_h5(path: str | os.PathLike[str], expect_format: str, *,
            supported_versions: Container[int] | None = None) -> h5py.File:
    """Open an HDF5 file of this package read-only and check its ``format`` attributes.

    Parameters
    ----------
    path : path-like
    expect_format : str
        Required value of the root ``format`` attribute, e.g. ``"nlp_isac-results"`` or
        ``"nlp_isac-sweep"``.
    supported_versions : container of int or None
        Accepted values of the root ``format_version`` attribute; None accepts any integer.

    Returns
    -------
    h5py.File
        Open read-only; the caller closes it (use it as a context manager).

    Raises
    ------
    ResultsFileError
        If the file is missing, not HDF5, corrupt/truncated, or lacks the expected
        ``format``/``format_version``.
    """
    p = Path(path)
    problem = regular_file_problem(p)
    if problem is not None:
        raise ResultsFileError(f"{p}: {problem}")
    try:
        is_hdf5 = h5py.is_hdf5(p)
    except OSError as exc:
        raise ResultsFileError(f"{p}: cannot be read: {exc}") from exc
    if not is_hdf5:
        raise ResultsFileError(
            f"{p}: not an HDF5 file (no HDF5 signature; expected an {expect_format!r} file)")
    try:
        handle = h5py.File(p, "r")
    except OSError as exc:
        raise open_error(p, exc) from exc
    try:
        _check_format(p, handle, expect_format, supported_versions)
        _refuse_links(p, handle)
    except BaseException:
        handle.close()
        raise
    return handle


def open_error(p: Path, exc: OSError) -> ResultsFileError:
    """The error of an HDF5 file that would not open: held by another writer (HDF5's file
    lock, a `BlockingIOError`: the file may be good, so no advice to delete it) or corrupt."""
    if isinstance(exc, BlockingIOError) or "unable to lock file" in str(exc):
        return ResultsFileError(f"{p}: is open in another program that is writing it (its "
                                "HDF5 file lock is held); wait for that program to close it "
                                "and try again")
    return ResultsFileError(f"{p}: corrupt or truncated HDF5 file ({exc})")


def _refuse_links(p: Path, group: h5py.Group) -> None:
    """Raise `ResultsFileError` for any link or dataset that reads outside the file.

    The files of this package hold only hard links to groups and datasets with their data
    inside the file; an external or soft link, a virtual dataset or external raw storage
    would make a reader open (or point to) other files.
    """
    try:
        names = list(group.keys())
    except (OSError, RuntimeError, KeyError) as exc:
        raise ResultsFileError(f"{p}: corrupt HDF5 file (cannot list {group.name}: {exc})"
                               ) from exc
    for name in names:
        where = f"{group.name.rstrip('/')}/{name}"
        link = group.get(name, getlink=True)
        if isinstance(link, h5py.ExternalLink):
            raise ResultsFileError(f"{p}: {where} is an external link to "
                                   f"{link.filename}:{link.path}; refusing to follow it")
        if isinstance(link, h5py.SoftLink):
            raise ResultsFileError(f"{p}: {where} is a soft link; refusing to follow it")
        try:
            obj = group[name]
        except (OSError, RuntimeError, KeyError) as exc:
            raise ResultsFileError(f"{p}: corrupt HDF5 file ({where}: {exc})") from exc
        if isinstance(obj, h5py.Group):
            _refuse_links(p, obj)
        elif isinstance(obj, h5py.Dataset) and (obj.is_virtual or obj.external):
            raise ResultsFileError(f"{p}: dataset {where} keeps its data in other files; "
                                   "refusing to read it")


def _check_format(p: Path, handle: h5py.File, expect_format: str,
                  supported_versions: Container[int] | None) -> None:
    try:
        attrs = dict(handle.attrs)
    except (OSError, RuntimeError, KeyError, TypeError, ValueError) as exc:
        raise ResultsFileError(f"{p}: corrupt HDF5 file (cannot read root attributes: {exc})"
                               ) from exc
    if "format" not in attrs:
        raise ResultsFileError(
            f"{p}: not an {expect_format!r} file (HDF5 file without a 'format' attribute; "
            f"root contains {sorted(handle.keys())[:8]})")
    fmt = attr_str(attrs["format"])
    if fmt != expect_format:
        raise ResultsFileError(f"{p}: is an {fmt!r} file, expected {expect_format!r}")
    if "format_version" not in attrs:
        raise ResultsFileError(f"{p}: {fmt!r} file without a 'format_version' attribute")
    version = attrs["format_version"]
    if isinstance(version, bool | np.bool_) or not isinstance(version, int | np.integer):
        raise ResultsFileError(f"{p}: 'format_version' is {version!r}, expected an integer")
    if supported_versions is not None and int(version) not in supported_versions:
        raise ResultsFileError(
            f"{p}: {fmt!r} format version {int(version)} is not supported by this nlp_isac "
            "(upgrade nlp_isac to read it)")


def guard(p: Path, fn: Callable[[], Any]) -> Any:
    """Turn low-level h5py/numpy errors while reading into ResultsFileError."""
    try:
        return fn()
    except ResultsFileError:
        raise
    except (OSError, RuntimeError, KeyError, TypeError, ValueError) as exc:
        raise ResultsFileError(f"{p}: corrupt or unreadable content ({exc})") from exc


def check_group(p: Path, parent: h5py.Group, name: str) -> None:
    where = f"{parent.name.rstrip('/')}/{name}"
    if name not in parent:
        raise ResultsFileError(f"{p}: unexpected layout, group {where} is missing")
    if not isinstance(parent[name], h5py.Group):
        raise ResultsFileError(f"{p}: unexpected layout, {where} is not a group")


def dataset(p: Path, group: h5py.Group, name: str) -> h5py.Dataset:
    """The dataset ``name`` of ``group`` (not read yet: the caller checks its shape first);
    ResultsFileError when it is missing or not a dataset."""
    if name not in group or not isinstance(group[name], h5py.Dataset):
        raise ResultsFileError(f"{p}: unexpected layout, dataset "
                               f"{group.name.rstrip('/')}/{name} is missing")
    return group[name]


#: Most elements any dataset of unknown length may declare (a history, a list of antenna
#: numbers): reading it allocates no more than this, whatever the file declares.
MAX_UNSIZED_ELEMENTS = 1 << 20


def read_dataset(p: Path, group: h5py.Group, name: str, *,
                 shape: tuple[int, ...] | None = None, ndim: int | None = None,
                 max_elements: int = MAX_UNSIZED_ELEMENTS) -> np.ndarray:
    """Read the dataset ``name`` of ``group`` after checking the shape it declares: exactly
    ``shape`` when given (derived from the file's own scenario), else ``ndim`` dimensions and
    at most ``max_elements`` elements. Nothing is allocated for a declared shape that fails:
    a file declaring a (10^11,) history is a `ResultsFileError` naming the dataset."""
    ds = dataset(p, group, name)
    where = f"{group.name.rstrip('/')}/{name}"
    if shape is not None and ds.shape != tuple(shape):
        raise ResultsFileError(f"{p}: {where} has shape {ds.shape}, expected {tuple(shape)} "
                               "for the file's own dimensions")
    if ndim is not None and ds.ndim != ndim:
        raise ResultsFileError(f"{p}: {where} has {ds.ndim} dimensions, expected {ndim}")
    if shape is None and (ds.size or 0) > max_elements:
        raise ResultsFileError(f"{p}: {where} declares {ds.size} elements (shape {ds.shape}), "
                               f"more than the {max_elements} this reader accepts; the file "
                               "is corrupt or not written by this toolkit")
    return ds[()]


def format_version(f: h5py.File) -> int:
    """The file's ``format_version`` (checked when it was opened)."""
    return int(f.attrs.get("format_version", 1))


def attr_str(value: Any) -> str:
    """An HDF5 attribute or dataset element (bytes, 0-d array, str) as a str."""
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if isinstance(value, np.ndarray) and value.shape == ():
        return attr_str(value[()])
    return str(value)


# --------------------------------------------------------------------------- writing
def axis(group: h5py.Group, name: str, values: np.ndarray, units: str, long_name: str
         ) -> h5py.Dataset:
    """Create the 1-D dimension scale ``name`` (coordinate values, units, long name); an
    object array is stored as UTF-8 strings."""
    if values.dtype == object:
        ds = group.create_dataset(name, data=values, dtype=STR)
    else:
        ds = group.create_dataset(name, data=values)
    ds.make_scale(name)
    ds.attrs["units"] = units
    ds.attrs["long_name"] = long_name
    return ds


def variable(group: h5py.Group, name: str, data: np.ndarray, dims: tuple[str, ...],
             units: str, long_name: str, scales: Mapping[str, h5py.Dataset],
             dtype: Any = None) -> h5py.Dataset:
    """Create a dataset with units and long name, its axes attached as dimension scales."""
    ds = group.create_dataset(name, data=data, dtype=dtype)
    for i, dim in enumerate(dims):
        ds.dims[i].attach_scale(scales[dim])
        ds.dims[i].label = dim
    ds.attrs["units"] = units
    ds.attrs["long_name"] = long_name
    return ds


def utc_now() -> str:
    """The time now, as the ``created_utc``/``modified_utc`` attributes store it."""
    return datetime.now(UTC).isoformat(timespec="seconds")


# ------------------------------------------------------------ the node table, messages
def node_names(roles: Sequence[str]) -> list[str]:
    """Names of the node rows: the role for a role held once (the paper's ``user``,
    ``target``, ``eavesdropper``), numbered from 1 for a role held several times
    (``target1``, ``target2``)."""
    count = {r: list(roles).count(r) for r in roles}
    seen: dict[str, int] = {}
    out = []
    for r in roles:
        seen[r] = seen.get(r, 0) + 1
        out.append(r if count[r] == 1 else f"{r}{seen[r]}")
    return out


def check_roles(where: str, roles: Sequence[str]) -> tuple[int, int]:
    """(T, J) of node roles laid out as `Scenario.roles` (K >= 1 users, T >= 1 targets,
    J >= 1 eavesdroppers; K is ``roles.count("user")``); ResultsFileError naming ``where``
    otherwise."""
    roles = list(roles)
    K = roles.count("user")
    T = roles.count("target")
    J = roles.count("eavesdropper")
    if roles != ["user"] * K + ["target"] * T + ["eavesdropper"] * J or min(K, T, J) < 1:
        raise ResultsFileError(f"{where} holds roles {[echo(r, 20) for r in roles[:8]]}, "
                               "expected users, then targets, then eavesdroppers")
    return T, J


def scenario_diff(a: Scenario, b: Scenario, labels: tuple[str, str] = ("file has", "given")
                  ) -> str:
    """The fields in which two scenarios differ, for a message ("no field differs")."""
    parts = []
    for f in dataclasses.fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if va != vb:
            parts.append(f"{f.name}: {labels[0]} {va!r}, {labels[1]} {vb!r}")
    return "; ".join(parts) or "no field differs"
