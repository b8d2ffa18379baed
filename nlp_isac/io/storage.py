"""HDF5 storage of designs: atomic writes, validated reads.

File layout (format ``"nlp_isac-results"``, version 3; T targets, J eavesdroppers,
K = 1 + T + J ground nodes)::

    /                         attrs: format, format_version, nlp_isac_version, created_utc,
                                     modified_utc, scenario_toml, and the provenance
                                     (`nlp_isac.io.provenance`): versions_json, version_<lib>,
                                     git_commit, git_dirty, created_provenance_json
    /slot, /antenna, /antenna_col, /xy      axes (HDF5 dimension scales): slot 1..N,
                                            antenna 1..M (twice: rows and columns of A_s),
                                            xy = "x", "y"
    /node, /target, /eavesdropper           axes: node names (`node_names`: "user",
                                            "target", "eavesdropper", numbered "target1",
                                            ... when a role has several), target 1..T,
                                            eavesdropper 1..J
    /leg                      axis 1..N-1 (flight from slot n to n+1), with an energy budget
    /role                     (K,)      str        (node)     user, target or eavesdropper
    /positions_m              (K, 2)    float64    (node, xy) m, rows as Scenario.nodes_m
    /eavesdropper_error_m     (J,)      float64    (eavesdropper) m, error-disk radii
    /scenario                 attrs: the Scenario fields of `Scenario.to_dict` (points
                                     (2,), lists of points flattened to (2K,), lists (K,))
    /solutions/<scheme>/<method>/
        iteration             (I,)      int64      axis: 0..I-1 (0: the start)
        trajectory_m          (N, 2)    float64    (slot, xy)                  m
        b                     (N, M)    complex128 (slot, antenna)             W^0.5
        A_s                   (N, M, M) complex128 (slot, antenna, antenna_col) W
        secrecy_rate_bps_hz   (N,)      float64    (slot)                      bit/s/Hz
        objective_history     (I,)      float64    (iteration)                 bit/s/Hz
        rate_user_bps_hz      (N,)      float64    (slot)                      bit/s/Hz
        rate_eavesdropper_bps_hz (N,)   float64    (slot)   the worst eavesdropper's rate
        worst_eavesdropper    (N,)      int64      (slot)   which one (1..J)
        rate_eavesdroppers_bps_hz (J, N) float64   (eavesdropper, slot)        bit/s/Hz
        target_margin         (T, N)    float64    (target, slot)   scaled floor margin
        eavesdropper_margin   (J, N)    float64    (eavesdropper, slot)  cap margin, least
                                                                         over the disk
        energy_j              (N-1,)    float64    (leg)   J, only with an energy budget
                              attrs: avg_secrecy_rate_bps_hz, status, verified (int8 0/1),
                                     solve_time_s, iterations, solver, message, stats_json,
                                     history_json

The per-slot report (``rate_user_bps_hz`` ... ``energy_j``, `nlp_isac.model.report.slot_report`)
is computed from the design's arrays when the file is written, for tools that read the file
without this package; eavesdropper rates and margins are worst cases over the error disks.
The reader checks its layout, and `reverify` recomputes everything from the arrays: no
stored number is trusted.

Every dataset has ``units`` and ``long_name`` attributes and its axes attached as dimension
scales, and every attribute is a scalar or 1-D array (no booleans), so netCDF tools read the
file: ``xarray.open_datatree(path, engine="h5netcdf")`` or ``engine="netcdf4",
auto_complex=True`` (complex arrays are HDF5 compounds ``(r, i)``, which h5netcdf reads as
complex and netCDF4 with ``auto_complex``). Versions 2 (the paper's three nodes only: no
node table, no per-slot report) and 1 (also no axes, units or long names; ``verified`` a
boolean) are still read.

The provenance attributes (`nlp_isac.io.provenance`: the versions of Python, numpy, scipy, cvxpy,
clarabel, scs, casadi, IPOPT, h5py and nlp_isac, and the git commit) are the last write's;
``created_provenance_json`` is the first write's, carried over when ``--append`` or a resumed
sweep rewrites the file. Files without them (written before) read as before; `file_provenance`
reads them.

``scenario_toml`` is the authoritative copy of the scenario; the ``/scenario`` group mirrors
it for tools that do not parse TOML, and the reader checks that both agree.

Every write goes to a temporary file ``.<name>.<pid>.<token>.tmp`` in the target's folder that
is renamed onto the target (``os.replace``) only once it is complete and closed, so a crash or
an exception never leaves a half-written target (see `atomic_h5`, which other file formats of
the package, e.g. the Monte Carlo sweep's ``"nlp_isac-sweep"``, reuse).

Every problem with an input file (missing, not HDF5, truncated, foreign, unexpected layout)
raises `nlp_isac.core.errors.ResultsFileError` naming the file and the problem.

Sweep files
-----------
The Monte Carlo sweep (`nlp_isac.study.sweep.run_sweep`) stores its settings (`SweepConfig`)
and outcomes (`SweepData`, filled one `InstanceResult` at a time) with `write_sweep` /
`read_sweep`. This data model lives here, below the sweep driver, because the file format
reads and writes it (the io layer is below the study layer).

Only the driver writes the file. The driver keeps the whole sweep in memory (a few hundred
kilobytes at paper scale) and, after **every** finished instance, rewrites the file
atomically (`nlp_isac.io.storage.atomic_h5`: temporary file, fsync, `os.replace`). We chose the
atomic rewrite over appending slices in ``"a"`` mode because HDF5 has no journal: a process
killed while h5py updates a file in place can leave its metadata inconsistent and the whole
file unreadable, whereas a rename is all-or-nothing. So a kill between instances loses
nothing finished, a kill during a write leaves the previous complete file, and at most the
instances in flight are lost. The rewrite costs milliseconds per instance against seconds to
minutes of solving. A lock file ``.<name>.lock`` (`filelock`) stops two drivers from
writing the same file.

Running the same sweep again with an existing ``out`` skips the finished runs (status other
than ``not_run`` or ``error``) if the file holds the same settings (seed, antennas, runs,
schemes, method, options, base scenario, region and positions); with other settings it is an
error naming the differences.

File layout (format ``"nlp_isac-sweep"``, version 3; axes are dimension scales, every
dataset has ``units`` and ``long_name``; K = 1 + T + J nodes per run)::

    /                          attrs: format, format_version, nlp_isac_version (of the
                                      first write), created_utc, modified_utc, and the
                                      provenance as in a results file
    /sweep                     attrs: seed, method, runs, nlp_isac_version, options_json,
                                      base_scenario_toml, region_m (4,) = x_min, x_max,
                                      y_min, y_max
    /sweep/scheme              (S,)       str       axis
    /sweep/antennas            (K,)       int64     axis
    /sweep/run                 (R,)       int64     axis 0..R-1
    /sweep/node                (K,)       str       axis: node names (`node_names`)
    /sweep/xy                  (2,)       str       axis: x, y
    /sweep/role                (node,)    str       user, target or eavesdropper
    /sweep/positions_m         (run, node, xy)         float64  m, rows as Scenario.nodes_m
    /sweep/avg_secrecy_rate_bps_hz (scheme, antennas, run) float64 NaN when not run /
                                                                not verified
    /sweep/status              (scheme, antennas, run) str "not_run", "infeasible_input",
                                                       "error", or a `Status` value
    /sweep/solve_time_s        (scheme, antennas, run) float64  s, NaN when not run
    /sweep/iterations          (scheme, antennas, run) int64    -1 when not run
    /sweep/message             (scheme, antennas, run) str      why a run failed, or how
                                                                it stopped short of
                                                                converging
    /sweep/instance_time_s     (antennas, run)         float64  s, wall time of the whole
                                                                instance, NaN when not run

Versions 2 (no ``role``: the paper's user, target and eavesdropper) and 1 (also ``schemes``
instead of the ``scheme`` axis, no axes, ``region_m`` (2, 2)) are still read.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import json
import math
import os
import re
import secrets
from collections.abc import Container, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

import filelock
import h5py
import numpy as np

from nlp_isac import __version__
from nlp_isac.core import schemes as core_schemes
from nlp_isac.core.errors import OutputWriteError, ResultsFileError, ScenarioError, echo
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import (
    MAX_NODES_PER_ROLE,
    PAPER_REGION_M,
    Region,
    Scenario,
    place_nodes,
    random_positions,
)
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.io import provenance
from nlp_isac.methods import registry as schemes_mod
from nlp_isac.model.report import slot_report
from nlp_isac.model.verify import verify
from nlp_isac.planning.initial import check_size

__all__ = [
    "ERROR",
    "FORMAT",
    "FORMAT_VERSION",
    "INFEASIBLE_INPUT",
    "NOT_RUN",
    "SWEEP_FORMAT",
    "SWEEP_FORMAT_VERSION",
    "InstanceResult",
    "SweepConfig",
    "SweepData",
    "atomic_h5",
    "file_provenance",
    "open_results_file",
    "read_results",
    "read_scenario",
    "read_sweep",
    "sweep_lock",
    "write_results",
    "write_sweep",
]

#: Value of the root ``format`` attribute of a results file.
FORMAT = "nlp_isac-results"
#: Value of the root ``format_version`` attribute written by this module (2: dimension
#: scales, units and long names, netCDF-readable attributes; 3: the node table and the
#: per-slot, per-node report of each design for several targets and eavesdroppers, error
#: disks and energy budgets).
FORMAT_VERSION = 3
#: Results format versions `read_results` reads.
READABLE_VERSIONS = (1, 2, 3)

#: Root ``format`` attribute of a sweep file.
SWEEP_FORMAT = "nlp_isac-sweep"
#: Root ``format_version`` attribute of the sweep files written by this module (2: as
#: `FORMAT_VERSION` 2; ``schemes`` became the ``scheme`` axis, ``region_m`` a flat (4,);
#: 3: one ``node`` row per ground node with its ``role``, for several targets and
#: eavesdroppers).
SWEEP_FORMAT_VERSION = 3
#: Sweep format versions `read_sweep` reads.
SWEEP_READABLE_VERSIONS = (1, 2, 3)
#: Status of a sweep run that has not been solved yet.
NOT_RUN = "not_run"
#: Status of a sweep run whose thresholds no design can meet (rejected before solving).
INFEASIBLE_INPUT = "infeasible_input"
#: Status of a sweep run whose worker raised (retried on resume).
ERROR = "error"
#: Statuses that a resumed sweep runs again.
PENDING_STATUSES = frozenset({NOT_RUN, ERROR})
#: Most Monte Carlo runs of one sweep (its file holds S x K x runs entries).
MAX_RUNS = 100_000
#: Largest seed (stored as a 64-bit HDF5 attribute).
MAX_SEED = 2**63 - 1
#: Typical time of one sweep instance (four schemes, M = 4..18, one worker; docs/studies).
SECONDS_PER_INSTANCE = 5.0
#: The paper's antenna numbers M = 4, 6, ..., 18.
PAPER_ANTENNAS: tuple[int, ...] = tuple(range(4, 19, 2))

#: Roles of the paper's three ground nodes (the node rows of version-1/2 files).
PAPER_ROLES = ("user", "target", "eavesdropper")
_STR = h5py.string_dtype(encoding="utf-8")

#: Datasets of a solution group: dtype, dimensions (HDF5 dimension scales), units, long name.
_VARIABLES: dict[str, tuple[type, tuple[str, ...], str, str]] = {
    "trajectory_m": (np.float64, ("slot", "xy"), "m", "UAV horizontal position rho[n]"),
    "b": (np.complex128, ("slot", "antenna"), "W^0.5",
          "information beam b[n] (|b[n]|^2 is its power in W)"),
    "A_s": (np.complex128, ("slot", "antenna", "antenna_col"), "W",
            "sensing covariance A_s[n] (row: antenna, column: antenna_col)"),
    "secrecy_rate_bps_hz": (np.float64, ("slot",), "bit/s/Hz",
                            "secrecy rate of slot n, [R_u - R_e]^+"),
    "objective_history": (np.float64, ("iteration",), "bit/s/Hz",
                          "average secrecy rate after each outer iteration (0: the start)"),
}
_DATASETS: dict[str, type] = {name: v[0] for name, v in _VARIABLES.items()}
#: Axes (dimension scales) of a results file: units and long name; ``iteration`` lives in
#: each solution group (its length differs per solution), the others at the root.
_AXES: dict[str, tuple[str, str]] = {
    "slot": ("1", "time slot n (1-based)"),
    "antenna": ("1", "antenna m of the ULA (1-based)"),
    "antenna_col": ("1", "antenna m' of the ULA (1-based), column index of A_s"),
    "xy": ("1", "horizontal coordinate"),
    "iteration": ("1", "outer iteration (0: the start)"),
}
_REQUIRED_ATTRS = ("avg_secrecy_rate_bps_hz", "status", "verified", "solve_time_s",
                   "iterations", "solver")
_OWN_ROOT_ATTRS = ("format", "format_version", "nlp_isac_version", "created_utc",
                   "modified_utc", "scenario_toml", *provenance.ATTRS)
_OWN_ROOT_MEMBERS = ("scenario", "solutions", "slot", "antenna", "antenna_col", "xy", "node",
                     "target", "eavesdropper", "leg", "role", "positions_m",
                     "eavesdropper_error_m")
#: Per-slot report of each design (version 3; `nlp_isac.model.report.slot_report`): attribute of
#: the report, dtype, dimensions, units, long name. Written from the design's arrays; on
#: reading only their layout is checked: every number shown is recomputed from the arrays.
_REPORT: dict[str, tuple[str, type, tuple[str, ...], str, str]] = {
    "rate_user_bps_hz": ("rate_user_bps_hz", np.float64, ("slot",), "bit/s/Hz",
                         "user rate R_u[n]"),
    "rate_eavesdropper_bps_hz": (
        "rate_eavesdropper_bps_hz", np.float64, ("slot",), "bit/s/Hz",
        "rate R_e[n] of the worst eavesdropper (worst position of its error disk)"),
    "worst_eavesdropper": ("worst_eavesdropper", np.int64, ("slot",), "1",
                           "number (1-based, on the eavesdropper axis) of the worst "
                           "eavesdropper in slot n"),
    "rate_eavesdroppers_bps_hz": (
        "rate_eavesdroppers_bps_hz", np.float64, ("eavesdropper", "slot"), "bit/s/Hz",
        "rate of each eavesdropper at the worst position of its error disk"),
    "target_margin": ("target_margins", np.float64, ("target", "slot"), "1",
                      "scaled margin zeta_t / (Gamma_t d_t^2) - 1 of each target's floor "
                      "(13c), >= 0 when met"),
    "eavesdropper_margin": ("eavesdropper_margins", np.float64, ("eavesdropper", "slot"), "1",
                            "scaled margin 1 - zeta_e / (Gamma_e d_e^2) of each "
                            "eavesdropper's cap (13d), least over its error disk (a rigorous "
                            "lower bound), >= 0 when met"),
}
#: With an energy budget: propulsion energy per flight leg (slot n to n+1).
_ENERGY = ("energy_j", np.float64, ("leg",), "J",
           "propulsion energy of the flight from slot n to n+1 (rotary-wing model)")

Key = tuple[str, str]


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
        On any OS error (the temporary file is removed, ``target`` is untouched).
    """
    tmp = _temp_path(target)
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
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        reason = exc.strerror or str(exc)
        raise OutputWriteError(f"cannot write {target}: {reason} (errno {exc.errno}); "
                               "nothing was changed there") from None
    _fsync(target.parent)


def _os_write(fd: int, data: memoryview) -> int:
    """`os.write` (a seam for fault-injection tests)."""
    return os.write(fd, data)


def file_format(path: str | os.PathLike[str]) -> str | None:
    """The root ``format`` attribute of an existing HDF5 file of this package, else None
    (not HDF5, unreadable, or HDF5 without a ``format`` attribute)."""
    p = Path(path)
    try:
        if not p.is_file() or not h5py.is_hdf5(p):
            return None
        with h5py.File(p, "r") as f:
            value = f.attrs.get("format", None)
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


# --------------------------------------------------------------------------- validated open
def open_results_file(path: str | os.PathLike[str], expect_format: str, *,
                      supported_versions: Container[int] | None = READABLE_VERSIONS
                      ) -> h5py.File:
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
    if not p.exists():
        raise ResultsFileError(f"{p}: no such file")
    if p.is_dir():
        raise ResultsFileError(f"{p}: is a directory, not an HDF5 file")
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
        raise ResultsFileError(f"{p}: corrupt or truncated HDF5 file ({exc})") from exc
    try:
        _check_format(p, handle, expect_format, supported_versions)
        _refuse_links(p, handle)
    except BaseException:
        handle.close()
        raise
    return handle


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


# --------------------------------------------------------------------------- write
def write_results(path: str | os.PathLike[str], scenario: Scenario,
                  results: Iterable[Result] | Mapping[Any, Result], *,
                  mode: Literal["w", "a"] = "w") -> Path:
    """Store a scenario and its designs in an HDF5 results file, atomically.

    Parameters
    ----------
    path : path-like
        Target file; its folder must exist.
    scenario : Scenario
    results : iterable of Result, or mapping whose values are Results
        Each is stored under ``/solutions/<scheme>/<method>``. Mapping keys are ignored except
        that a ``(scheme, method)`` tuple key must agree with its Result.
    mode : {"w", "a"}
        ``"w"`` replaces the file. ``"a"`` merges into an existing file: its solutions are
        kept except those with the same ``(scheme, method)``, which are replaced; the
        scenario must equal the file's. With ``"a"`` and no existing file, acts as ``"w"``.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    ResultsFileError
        In ``"a"`` mode if the existing file is not a valid results file or its scenario
        differs (the message names the differing fields); if the file cannot be written.
    ValueError
        For a bad ``mode``, a non-Scenario ``scenario``, a non-Result entry, duplicate or
        invalid scheme/method names, an unknown status or arrays of the wrong kind.
    """
    if mode not in ("w", "a"):
        raise ValueError(f"mode must be 'w' or 'a', got {mode!r}")
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a Scenario, got {type(scenario).__name__}")
    target = Path(path)
    new = _collect(results)
    merge = mode == "a" and target.exists()
    now = _utc_now()
    with atomic_h5(target) as dst:
        _write_header(dst, scenario, created=now, modified=now)
        _write_nodes(dst, scenario)
        sols = dst.require_group("solutions")
        if merge:
            with open_results_file(target, FORMAT, supported_versions=READABLE_VERSIONS
                                   ) as src:
                dst.attrs["created_utc"] = _guard(target, lambda: _merge_from(
                    target, src, dst, scenario, set(new), now))
                # the first write's provenance (unknown for a file written before it was kept)
                provenance.to_attrs(dst.attrs, created=provenance.created_from_attrs(src.attrs))
        for result in new.values():
            _write_solution(sols, result, scenario)
    return target


def _merge_from(p: Path, src: h5py.File, dst: h5py.File, scenario: Scenario,
                replace: set[Key], now: str) -> str:
    """Check the existing file's scenario, copy its kept content; return its creation time."""
    existing = _read_scenario_from(p, src)
    if existing != scenario:
        raise ResultsFileError(f"{p}: cannot append, the scenario differs from the file's "
                               f"({scenario_diff(existing, scenario)})")
    _copy_existing(p, src, dst, replace=replace, scenario=scenario)
    return attr_str(src.attrs.get("created_utc", now))


def _collect(results: Iterable[Result] | Mapping[Any, Result]) -> dict[Key, Result]:
    if isinstance(results, Result):
        raise ValueError("results must be an iterable or mapping of Result, not a single "
                         "Result (wrap it in a list)")
    items: Iterable[tuple[Any, Any]]
    if isinstance(results, Mapping):
        items = results.items()
    else:
        items = ((None, r) for r in results)
    out: dict[Key, Result] = {}
    for key, r in items:
        if not isinstance(r, Result):
            raise ValueError(f"results must contain Result objects, got {type(r).__name__}")
        k = (_check_name("scheme", r.scheme), _check_name("method", r.method))
        if isinstance(key, tuple) and tuple(key) != k:
            raise ValueError(f"mapping key {key!r} does not match the Result's "
                             f"(scheme, method) = {k!r}")
        if k in out:
            raise ValueError(f"two results for scheme {k[0]!r}, method {k[1]!r}")
        out[k] = r
    return out


def _check_name(kind: str, name: Any) -> str:
    if not isinstance(name, str) or not name or "/" in name or name in (".", ".."):
        raise ValueError(f"{kind} must be a non-empty string without '/', got {name!r}")
    return name


def _write_header(dst: h5py.File, sc: Scenario, *, created: str, modified: str) -> None:
    dst.attrs["format"] = FORMAT
    dst.attrs["format_version"] = np.int64(FORMAT_VERSION)
    dst.attrs["nlp_isac_version"] = __version__
    dst.attrs["created_utc"] = created
    dst.attrs["modified_utc"] = modified
    dst.attrs["scenario_toml"] = sc.to_toml()
    provenance.to_attrs(dst.attrs)
    _axis(dst, "slot", np.arange(1, sc.slots + 1, dtype=np.int64))
    _axis(dst, "antenna", np.arange(1, sc.antennas + 1, dtype=np.int64))
    _axis(dst, "antenna_col", np.arange(1, sc.antennas + 1, dtype=np.int64))
    _axis(dst, "xy", np.array(["x", "y"], dtype=object))
    grp = dst.create_group("scenario")
    for name, value in sc.to_dict().items():  # the fields a paper-shaped scenario leaves
        if isinstance(value, list):             # at their defaults are not written
            # flat: netCDF reads only 1-D attributes (K points are (2K,))
            grp.attrs[name] = np.asarray(value, dtype=np.float64).ravel()
        elif isinstance(value, int):
            grp.attrs[name] = np.int64(value)
        else:
            grp.attrs[name] = np.float64(value)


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
    """(T, J) of node roles laid out as `Scenario.roles` (user, T >= 1 targets, J >= 1
    eavesdroppers); ResultsFileError naming ``where`` otherwise."""
    roles = list(roles)
    T = roles.count("target")
    J = roles.count("eavesdropper")
    if roles != ["user"] + ["target"] * T + ["eavesdropper"] * J or T < 1 or J < 1:
        raise ResultsFileError(f"{where} holds roles {[echo(r, 20) for r in roles[:8]]}, "
                               "expected user, then targets, then eavesdroppers")
    return T, J


def _write_nodes(dst: h5py.File, sc: Scenario) -> None:
    """The node table (version 3): axes ``node``, ``target``, ``eavesdropper`` (and ``leg``
    with an energy budget); ``role`` and ``positions_m`` per node, the error radii."""
    _axis(dst, "node", np.asarray(node_names(sc.roles), dtype=object))
    _axis(dst, "target", np.arange(1, sc.n_targets + 1, dtype=np.int64))
    _axis(dst, "eavesdropper", np.arange(1, sc.n_eavesdroppers + 1, dtype=np.int64))
    if sc.energy_budget_j is not None:
        _axis(dst, "leg", np.arange(1, sc.slots, dtype=np.int64))
    scales = {name: dst[name] for name in ("node", "eavesdropper", "xy")}
    _variable(dst, "role", np.asarray(sc.roles, dtype=object), ("node",), "1",
              "role of the ground node: user, target or eavesdropper", scales, dtype=_STR)
    _variable(dst, "positions_m", np.asarray(sc.nodes_m, dtype=np.float64), ("node", "xy"),
              "m", "horizontal position of the ground node (eavesdroppers: estimated)",
              scales)
    _variable(dst, "eavesdropper_error_m", np.asarray(sc.error_m, dtype=np.float64),
              ("eavesdropper",), "m", "radius of the eavesdropper's error disk (0: known "
              "exactly)", scales)


def _check_nodes(p: Path, f: h5py.File, sc: Scenario) -> None:
    """Version 3: the node table agrees with the stored scenario."""
    for name in ("role", "positions_m", "eavesdropper_error_m"):
        if name not in f or not isinstance(f[name], h5py.Dataset):
            raise ResultsFileError(f"{p}: unexpected layout, dataset /{name} is missing")
    roles = [attr_str(r) for r in f["role"][()]]
    check_roles(f"{p}: /role", roles)
    if tuple(roles) != sc.roles:
        raise ResultsFileError(f"{p}: /role disagrees with the stored scenario (file has "
                               f"{len(roles)} nodes, the scenario {len(sc.roles)})")
    pos = f["positions_m"][()]
    if pos.shape != sc.nodes_m.shape or not np.array_equal(pos, sc.nodes_m):
        raise ResultsFileError(f"{p}: /positions_m disagrees with the stored scenario's "
                               "node positions")
    err = f["eavesdropper_error_m"][()]
    if err.shape != sc.error_m.shape or not np.array_equal(err, sc.error_m):
        raise ResultsFileError(f"{p}: /eavesdropper_error_m disagrees with the stored "
                               "scenario")


def _copy_existing(p: Path, src: h5py.File, dst: h5py.File, *, replace: set[Key],
                   scenario: Scenario) -> None:
    """Copy the solutions (and any foreign extras) of ``src`` except the replaced ones."""
    for name, value in src.attrs.items():
        if name not in _OWN_ROOT_ATTRS and not provenance.is_own_attr(name):
            dst.attrs[name] = value
    for name in src:
        if name not in _OWN_ROOT_MEMBERS:
            src.copy(src[name], dst, name=name)
    if "solutions" not in src:
        return
    _check_group(p, src, "solutions")
    sols = dst.require_group("solutions")
    for scheme, sgroup in src["solutions"].items():
        _check_group(p, src["solutions"], scheme)
        for method in sgroup:
            if (scheme, method) in replace:
                continue
            # read back and rewrite (not h5py's copy): the dimension scales of a solution
            # refer to objects of its own file, and a version-1 solution gets them now
            _check_group(p, sgroup, method)
            _write_solution(sols, _read_solution(p, sgroup[method], scheme, method, scenario),
                            scenario)


def _axis(group: h5py.Group, name: str, values: np.ndarray, units: str = "1",
          long_name: str | None = None) -> h5py.Dataset:
    """Create the 1-D dimension scale ``name`` (coordinate values, units, long name)."""
    if values.dtype == object:
        ds = group.create_dataset(name, data=values, dtype=_STR)
    else:
        ds = group.create_dataset(name, data=values)
    ds.make_scale(name)
    ds.attrs["units"] = units if name not in _AXES else _AXES[name][0]
    ds.attrs["long_name"] = long_name or _AXES.get(name, ("", name))[1]
    return ds


def _variable(group: h5py.Group, name: str, data: np.ndarray, dims: tuple[str, ...],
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


def _design_shapes(sc: Scenario) -> dict[str, tuple[int, ...]]:
    """Shapes of the design datasets of one solution of scenario ``sc``."""
    N, M = sc.slots, sc.antennas
    return {"trajectory_m": (N, 2), "b": (N, M), "A_s": (N, M, M),
            "secrecy_rate_bps_hz": (N,)}


def _write_solution(sols: h5py.Group, r: Result, sc: Scenario) -> None:
    for name, want in _design_shapes(sc).items():
        got = np.shape(getattr(r, name))
        if got != want and not (name == "secrecy_rate_bps_hz" and got == (0,)):
            raise ValueError(f"{r.scheme}/{r.method}: {name} has shape {got}, expected {want} "
                             "for the scenario")
    grp = sols.require_group(r.scheme)
    if r.method in grp:
        del grp[r.method]
    g = grp.create_group(r.method)
    root = sols.file
    hist = _as_array(r, "objective_history", np.float64)
    scales = {name: root[name] for name in ("slot", "antenna", "antenna_col", "xy", "target",
                                            "eavesdropper", "leg") if name in root}
    scales["iteration"] = _axis(g, "iteration", np.arange(hist.shape[0], dtype=np.int64))
    for name, (dtype, dims, units, long_name) in _VARIABLES.items():
        _variable(g, name, _as_array(r, name, dtype), dims, units, long_name, scales)
    for name, (dtype, dims, units, long_name, data) in _report_arrays(sc, r).items():
        _variable(g, name, data.astype(dtype), dims, units, long_name, scales)
    try:
        status = Status(r.status)
    except ValueError:
        raise ValueError(f"{r.scheme}/{r.method}: unknown status {r.status!r}; use one of "
                         f"{[s.value for s in Status]}") from None
    g.attrs["avg_secrecy_rate_bps_hz"] = np.float64(r.avg_secrecy_rate_bps_hz)
    g.attrs["status"] = status.value
    g.attrs["verified"] = np.int8(bool(r.verified))  # 0/1: netCDF has no boolean
    g.attrs["solve_time_s"] = np.float64(r.solve_time_s)
    g.attrs["iterations"] = np.int64(r.iterations)
    g.attrs["solver"] = str(r.stats.get("solver", ""))
    g.attrs["message"] = str(r.message)
    g.attrs["stats_json"] = json.dumps(_jsonable(dict(r.stats)))
    g.attrs["history_json"] = json.dumps(_jsonable(list(r.history)))
    if "upper_bound_bps_hz" in r.stats:  # a method that reports a bound (``global``)
        for name in ("upper_bound_bps_hz", "gap_bps_hz", "gap_tol"):
            g.attrs[name] = np.float64(r.stats.get(name, np.nan))
        g.attrs["bound_certified"] = np.int8(bool(r.stats.get("bound_certified", False)))


def _report_shapes(sc: Scenario) -> dict[str, tuple[type, tuple[str, ...], tuple[int, ...]]]:
    """Datasets of the per-slot report of a design of ``sc``: dtype, dimensions, shape."""
    size = {"slot": sc.slots, "target": sc.n_targets, "eavesdropper": sc.n_eavesdroppers,
            "leg": sc.slots - 1}
    spec = {name: (v[1], v[2]) for name, v in _REPORT.items()}
    if sc.energy_budget_j is not None:
        spec[_ENERGY[0]] = (_ENERGY[1], _ENERGY[2])
    return {name: (dtype, dims, tuple(size[d] for d in dims))
            for name, (dtype, dims) in spec.items()}


def _report_arrays(sc: Scenario, r: Result
                   ) -> dict[str, tuple[type, tuple[str, ...], str, str, np.ndarray]]:
    """The per-slot report of design ``r`` (`nlp_isac.model.report.slot_report`) as datasets;
    NaN (and worst eavesdropper 0) for a design whose arrays are not finite."""
    arrays = (np.asarray(r.trajectory_m), np.asarray(r.b), np.asarray(r.A_s))
    rep = None
    if all(np.all(np.isfinite(a)) for a in arrays):
        with np.errstate(invalid="ignore", divide="ignore"):  # a failed design: NaN rates
            rep = slot_report(sc, *arrays)
    spec = {name: (v[0], v[1], v[2], v[3], v[4]) for name, v in _REPORT.items()}
    if sc.energy_budget_j is not None:
        spec[_ENERGY[0]] = ("energy_j", *_ENERGY[1:])
    out = {}
    shapes = _report_shapes(sc)
    for name, (attr, dtype, dims, units, long_name) in spec.items():
        if rep is None:
            data = np.full(shapes[name][2], 0 if dtype is np.int64 else np.nan)
        else:
            data = np.asarray(getattr(rep, attr))
            if name == "worst_eavesdropper":
                data = data + 1  # the number on the eavesdropper axis
        out[name] = (dtype, dims, units, long_name, data)
    return out


def _as_array(r: Result, name: str, dtype: type) -> np.ndarray:
    arr = np.asarray(getattr(r, name))
    if arr.dtype == object or not np.can_cast(arr.dtype, dtype, casting="same_kind"):
        raise ValueError(f"{r.scheme}/{r.method}: {name} has dtype {arr.dtype}, cannot be "
                         f"stored as {np.dtype(dtype)}")
    return np.ascontiguousarray(arr, dtype=dtype)


def _jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays, enums, paths, tuples and complex numbers for JSON."""
    if isinstance(obj, enum.Enum):
        return _jsonable(obj.value)
    if isinstance(obj, bool | int | float | str) or obj is None:
        return obj
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, complex):
        return {"real": obj.real, "imag": obj.imag}
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | set | frozenset):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return str(obj)


def _utc_now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


# --------------------------------------------------------------------------- read
def read_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Read the scenario of a results file.

    Raises
    ------
    ResultsFileError
        If the file is missing, not a valid results file, or its scenario is invalid.
    """
    p = Path(path)
    with open_results_file(p, FORMAT, supported_versions=READABLE_VERSIONS) as f:
        return _guard(p, lambda: _read_scenario_from(p, f))


def read_results(path: str | os.PathLike[str]) -> tuple[Scenario, dict[Key, Result]]:
    """Read a results file back.

    Returns
    -------
    scenario : Scenario
    results : dict
        ``{(scheme, method): Result}``; each Result has the stored arrays (bit-exact),
        status, verified flag, objective, message, stats and history.

    Raises
    ------
    ResultsFileError
        If the file is missing, not HDF5, corrupt, foreign, or has an unexpected layout.
    """
    p = Path(path)
    with open_results_file(p, FORMAT, supported_versions=READABLE_VERSIONS) as f:
        return _guard(p, lambda: _read_all(p, f))


def reverify(sc: Scenario, results: Mapping[Key, Result]) -> dict[Key, Result]:
    """Run the verifier again on designs read from a file.

    The stored flags and numbers are not trusted: the objective and per-slot rates are
    recomputed from the arrays, and a design that fails the verifier is reported as
    ``failed`` (not verified) whatever its stored flag says; a stored failure stays one.
    """
    out: dict[Key, Result] = {}
    for key, r in results.items():
        spec = SCHEMES.get(r.scheme)
        v = verify(sc, r.trajectory_m, r.b, r.A_s,
                   sensing_security=True if spec is None else spec.sensing_security)
        verified, status, message = r.verified and v.ok, r.status, r.message
        if not v.ok:
            status = Status.FAILED
            if r.verified:
                message = "stored as verified, but fails the verifier on reading: " \
                    + "; ".join(v.reasons)
        out[key] = dataclasses.replace(r, verified=verified, status=status, message=message,
                                       avg_secrecy_rate_bps_hz=v.avg_secrecy_rate_bps_hz,
                                       secrecy_rate_bps_hz=v.secrecy_rate_bps_hz)
    return out


def _guard(p: Path, fn: Any) -> Any:
    """Turn low-level h5py/numpy errors while reading into ResultsFileError."""
    try:
        return fn()
    except ResultsFileError:
        raise
    except (OSError, RuntimeError, KeyError, TypeError, ValueError) as exc:
        raise ResultsFileError(f"{p}: corrupt or unreadable content ({exc})") from exc


def _read_all(p: Path, f: h5py.File) -> tuple[Scenario, dict[Key, Result]]:
    sc = _read_scenario_from(p, f)
    if _version(f) >= 3:
        _check_nodes(p, f, sc)
    _check_group(p, f, "solutions")
    out: dict[Key, Result] = {}
    sols = f["solutions"]
    for scheme in sols:
        _check_group(p, sols, scheme)
        for method in sols[scheme]:
            _check_group(p, sols[scheme], method)
            out[(scheme, method)] = _read_solution(p, sols[scheme][method], scheme, method,
                                                   sc)
    return sc, out


def _check_group(p: Path, parent: h5py.Group, name: str) -> None:
    where = f"{parent.name.rstrip('/')}/{name}"
    if name not in parent:
        raise ResultsFileError(f"{p}: unexpected layout, group {where} is missing")
    if not isinstance(parent[name], h5py.Group):
        raise ResultsFileError(f"{p}: unexpected layout, {where} is not a group")


def _read_scenario_from(p: Path, f: h5py.File) -> Scenario:
    if "scenario_toml" not in f.attrs:
        raise ResultsFileError(f"{p}: unexpected layout, root attribute 'scenario_toml' is "
                               "missing")
    try:
        sc = Scenario.from_toml_text(attr_str(f.attrs["scenario_toml"]),
                                     source=f"{p}:scenario_toml")
    except ScenarioError as exc:
        raise ResultsFileError(f"{p}: stored scenario is invalid: {exc}") from exc
    _check_group(p, f, "scenario")
    attrs = f["scenario"].attrs
    missing = [k for k in sc.to_dict() if k not in attrs]
    if missing:
        raise ResultsFileError(f"{p}: unexpected layout, /scenario lacks attributes {missing}")
    try:
        mirror = Scenario.from_dict({k: _from_mirror(attrs[k], getattr(sc, k))
                                     for k in Scenario.field_names() if k in attrs},
                                    source=f"{p}:/scenario")
    except ScenarioError as exc:
        raise ResultsFileError(f"{p}: /scenario group is invalid: {exc}") from exc
    if mirror != sc:
        diff = scenario_diff(sc, mirror, ("scenario_toml has", "/scenario has"))
        raise ResultsFileError(f"{p}: /scenario group disagrees with scenario_toml ({diff})")
    return sc


def _read_solution(p: Path, g: h5py.Group, scheme: str, method: str, sc: Scenario) -> Result:
    where = g.name
    arrays: dict[str, np.ndarray] = {}
    N, M = sc.slots, sc.antennas
    shapes = _design_shapes(sc)
    for name, dtype in _DATASETS.items():
        if name not in g:
            raise ResultsFileError(f"{p}: unexpected layout, dataset {where}/{name} is missing")
        ds = g[name]
        if not isinstance(ds, h5py.Dataset):
            raise ResultsFileError(f"{p}: unexpected layout, {where}/{name} is not a dataset")
        if ds.dtype != np.dtype(dtype):
            raise ResultsFileError(f"{p}: {where}/{name} has dtype {ds.dtype}, expected "
                                   f"{np.dtype(dtype)}")
        want = shapes.get(name)
        ok = ds.ndim == 1 if want is None else ds.shape == want
        if name == "secrecy_rate_bps_hz":
            ok = ds.shape in ((N,), (0,))  # (0,): never verified
        if not ok:
            raise ResultsFileError(f"{p}: {where}/{name} has shape {ds.shape}, expected "
                                   f"{want or '(K,)'} for the stored scenario (N = {N}, "
                                   f"M = {M})")
        arrays[name] = ds[()]
    if _version(g.file) >= 3:
        for name, (dtype, _, shape) in _report_shapes(sc).items():
            if name not in g or not isinstance(g[name], h5py.Dataset):
                raise ResultsFileError(f"{p}: unexpected layout, dataset {where}/{name} is "
                                       "missing")
            if g[name].dtype != np.dtype(dtype) or g[name].shape != shape:
                raise ResultsFileError(f"{p}: {where}/{name} has shape {g[name].shape} and "
                                       f"dtype {g[name].dtype}, expected {shape} "
                                       f"{np.dtype(dtype)} for the stored scenario")
    missing = [a for a in _REQUIRED_ATTRS if a not in g.attrs]
    if missing:
        raise ResultsFileError(f"{p}: unexpected layout, {where} lacks attributes {missing}")
    raw_status = attr_str(g.attrs["status"])
    try:
        status = Status(raw_status)
    except ValueError:
        raise ResultsFileError(f"{p}: {where} has unknown status {raw_status!r}") from None
    stats = _json_attr(p, g, "stats_json", default=None)
    if stats is None:
        stats = {"solve_time_s": float(g.attrs["solve_time_s"]),
                 "iterations": int(g.attrs["iterations"]),
                 "solver": attr_str(g.attrs["solver"])}
    history = _json_attr(p, g, "history_json", default=[])
    if not isinstance(stats, dict) or not isinstance(history, list):
        raise ResultsFileError(f"{p}: {where} stats_json must hold an object and "
                               "history_json a list")
    return Result(
        scheme=scheme,
        method=method,
        status=status,
        trajectory_m=arrays["trajectory_m"],
        b=arrays["b"],
        A_s=arrays["A_s"],
        objective_history=arrays["objective_history"],
        stats=stats,
        verified=bool(g.attrs["verified"]),  # v1: HDF5 boolean, v2: int8 0/1
        message=attr_str(g.attrs.get("message", "")),
        history=history,
        avg_secrecy_rate_bps_hz=float(g.attrs["avg_secrecy_rate_bps_hz"]),
        secrecy_rate_bps_hz=arrays["secrecy_rate_bps_hz"],
    )


def _json_attr(p: Path, g: h5py.Group, name: str, *, default: Any) -> Any:
    if name not in g.attrs:
        return default
    try:
        return json.loads(attr_str(g.attrs[name]))
    except json.JSONDecodeError as exc:
        raise ResultsFileError(f"{p}: {g.name} attribute {name} is not valid JSON ({exc})"
                               ) from exc


# --------------------------------------------------------------------------- helpers
def _version(f: h5py.File) -> int:
    """The file's ``format_version`` (checked when it was opened)."""
    return int(f.attrs.get("format_version", 1))


def attr_str(value: Any) -> str:
    """An HDF5 attribute or dataset element (bytes, 0-d array, str) as a str."""
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if isinstance(value, np.ndarray) and value.shape == ():
        return attr_str(value[()])
    return str(value)


def _from_mirror(value: Any, like: Any) -> Any:
    """A ``/scenario`` attribute as a value for `Scenario.from_dict`, shaped like ``like``
    (the field as parsed from the authoritative ``scenario_toml``): a list of K points,
    stored flat (2K,), becomes K pairs again."""
    v = _py_value(value)
    if (isinstance(like, tuple) and like and isinstance(like[0], tuple)
            and isinstance(v, list) and len(v) == 2 * len(like)):
        return [v[i:i + 2] for i in range(0, len(v), 2)]
    return v


def _py_value(value: Any) -> Any:
    """HDF5 attribute -> plain Python value for `Scenario.from_dict`."""
    if isinstance(value, np.ndarray):
        return [_py_value(v) for v in value.tolist()] if value.ndim else _py_value(value[()])
    if isinstance(value, np.generic):
        return value.item()
    return value


def scenario_diff(a: Scenario, b: Scenario, labels: tuple[str, str] = ("file has", "given")
                   ) -> str:
    parts = []
    for f in dataclasses.fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if va != vb:
            parts.append(f"{f.name}: {labels[0]} {va!r}, {labels[1]} {vb!r}")
    return "; ".join(parts) or "no field differs"


# =========================================================================== sweep files
def _all_schemes() -> tuple[str, ...]:
    return tuple(SCHEMES)


@dataclass(frozen=True)
class SweepConfig:
    """What a sweep computes; two sweeps with equal configs produce the same file.

    Parameters
    ----------
    antennas : sequence of int
        Antenna numbers M (each >= 1, no repeats), e.g. `PAPER_ANTENNAS`.
    runs : int
        Monte Carlo runs R (node placements), >= 1.
    seed : int
        Seed (>= 0) of the node positions; run ``r`` uses its own stream, so the first runs of
        a longer sweep are those of a shorter one.
    schemes : sequence of str
        Scheme names of `nlp_isac.core.schemes.SCHEMES`.
    method : str
        A registered method (`nlp_isac.methods.api.methods`).
    base : Scenario
        Everything but the antennas and node positions (start/end, altitude, power, ...).
    options : mapping
        Nested solver options passed to every solve (JSON-serializable).
    region_m : ((float, float), (float, float))
        ``((x_min, x_max), (y_min, y_max))`` in metres; nodes are uniform in it.
    targets, eavesdroppers : int, optional
        Targets T and eavesdroppers J drawn per run (``--targets``, ``--eavesdroppers``);
        default those of ``base`` (the paper's one each). Per-node values of ``base``
        (``gamma_t``, ``gamma_e``, ``eavesdropper_error_m``) must be one value or one per
        node.
    """

    antennas: tuple[int, ...] = PAPER_ANTENNAS
    runs: int = 100
    seed: int = 0
    schemes: tuple[str, ...] = field(default_factory=_all_schemes)
    method: str = "ao"
    base: Scenario = field(default_factory=Scenario)
    options: Mapping[str, Any] = field(default_factory=dict)
    region_m: Region = PAPER_REGION_M
    targets: int | None = None
    eavesdroppers: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.base, Scenario):
            raise ScenarioError("--scenario", f"must be a Scenario, got {type(self.base)}")
        object.__setattr__(self, "targets", _as_int(
            "--targets", self.base.n_targets if self.targets is None else self.targets))
        object.__setattr__(self, "eavesdroppers", _as_int(
            "--eavesdroppers",
            self.base.n_eavesdroppers if self.eavesdroppers is None else self.eavesdroppers))
        object.__setattr__(self, "antennas", tuple(_int_list("--antennas", self.antennas)))
        object.__setattr__(self, "schemes", tuple(self.schemes))
        object.__setattr__(self, "runs", _as_int("--runs", self.runs))
        object.__setattr__(self, "seed", _as_int("--seed", self.seed))
        object.__setattr__(self, "method", str(self.method))
        object.__setattr__(self, "options", _canonical_options(self.options))
        object.__setattr__(self, "region_m", _as_region(self.region_m))

    def validate(self) -> None:
        """Check names and ranges (no solver runs).

        Raises
        ------
        ScenarioError
            Naming the option (``--antennas``, ``--runs``, ``--seed``, ``--schemes``,
            ``--method``) and the fix.
        """
        # deferred: the whole method table registers every method (cvxpy, casadi), which
        # reading or writing a file does not need
        from nlp_isac.methods import api

        if not self.antennas:
            raise ScenarioError("--antennas", "is empty", "give e.g. 4,6,8")
        for m in self.antennas:
            if m < 1:
                raise ScenarioError("--antennas", f"contains {m}", "use at least 1 antenna")
        dup = sorted({m for m in self.antennas if self.antennas.count(m) > 1})
        if dup:
            raise ScenarioError("--antennas", f"repeats {dup}", "give each M once")
        if self.runs < 1:
            raise ScenarioError("--runs", f"is {echo(self.runs)}", "use at least 1 run")
        if self.runs > MAX_RUNS:
            hours = self.runs * len(self.antennas) * SECONDS_PER_INSTANCE / 3600.0
            raise ScenarioError("--runs", f"is {echo(self.runs)}: {len(self.antennas)} x "
                                f"{self.runs} instances would take about {hours:.3g} h on one "
                                f"worker (~{SECONDS_PER_INSTANCE:g} s each)",
                                f"use at most {MAX_RUNS} runs")
        if not 0 <= self.seed <= MAX_SEED:
            raise ScenarioError("--seed", f"is {echo(self.seed)}",
                                f"use an integer from 0 to 2**63 - 1 = {MAX_SEED}")
        for option, count in (("--targets", self.targets),
                              ("--eavesdroppers", self.eavesdroppers)):
            if not 1 <= count <= MAX_NODES_PER_ROLE:
                raise ScenarioError(option, f"is {echo(count)}",
                                    f"use 1 to {MAX_NODES_PER_ROLE} nodes per run")
        for name, option, count in (("gamma_t", "--targets", self.targets),
                                    ("gamma_e", "--eavesdroppers", self.eavesdroppers),
                                    ("eavesdropper_error_m", "--eavesdroppers",
                                     self.eavesdroppers)):
            given = getattr(self.base, name)
            n = len(given) if isinstance(given, tuple) else 1
            if n not in (1, count):
                raise ScenarioError(option, f"is {count}, but the base scenario gives {n} "
                                    f"values of {name}",
                                    f"give one {name} (used for every node) or {count}")
        for m in self.antennas:
            check_size(self.base.replace(antennas=m))
        if not self.schemes:
            raise ScenarioError("--schemes", "is empty",
                                "choose from " + ", ".join(core_schemes.SCHEMES))
        for name in self.schemes:
            core_schemes.scheme_spec(name)
        dup_s = sorted({s for s in self.schemes if self.schemes.count(s) > 1})
        if dup_s:
            raise ScenarioError("--schemes", f"repeats {dup_s}", "give each scheme once")
        table = api.methods()
        if self.method not in table:
            raise ScenarioError("--method", f"unknown method {echo(self.method)}",
                                "choose from " + ", ".join(table))
        schemes_mod.validate_options(self.method, self.options)
        for name in self.schemes:
            if name not in table[self.method].schemes:
                raise ScenarioError("--method", f"method {self.method!r} does not apply to "
                                    f"{name!r}", "applies to "
                                    + ", ".join(table[self.method].schemes))
        # every run has the same features (node counts, the base's disks and budget)
        first = self.scenario(0, 0, self.positions(runs=1))
        for name in self.schemes:
            schemes_mod.check_features(first, self.method, name)

    @property
    def options_json(self) -> str:
        """The options as canonical JSON (sorted keys)."""
        return json.dumps(self.options, sort_keys=True)

    @property
    def shape(self) -> tuple[int, int, int]:
        """(S, K, R): schemes, antenna numbers, runs."""
        return (len(self.schemes), len(self.antennas), self.runs)

    @property
    def roles(self) -> tuple[str, ...]:
        """Role of each node row (as `Scenario.roles`): user, targets, eavesdroppers."""
        return ("user",) + ("target",) * self.targets + ("eavesdropper",) * self.eavesdroppers

    def positions(self, runs: int | None = None) -> np.ndarray:
        """Node positions of every run (or of the first ``runs``), (R, 1 + T + J, 2) metres,
        rows as `roles` (the paper's (R, 3, 2) for one target and one eavesdropper)."""
        return random_positions(self.seed, self.runs if runs is None else runs,
                                self.region_m, targets=self.targets,
                                eavesdroppers=self.eavesdroppers)

    def scenario(self, k: int, r: int, positions: np.ndarray | None = None) -> Scenario:
        """The scenario of instance (antenna index ``k``, run ``r``)."""
        pos = self.positions() if positions is None else positions
        return place_nodes(self.base.replace(antennas=self.antennas[k]), pos[r],
                           targets=self.targets)



@dataclass(frozen=True)
class InstanceResult:
    """What a worker returns for one instance; arrays are per scheme, in task order.

    Attributes
    ----------
    k, r : int
        Antenna index and run index.
    rate_bps_hz : (S,) float
        Verified average secrecy rate, NaN when not verified or infeasible.
    status : tuple of str
    solve_time_s : (S,) float
    iterations : (S,) int
    message : tuple of str
    wall_time_s : float
        Wall time of the whole instance on the worker, seconds.
    """

    k: int
    r: int
    rate_bps_hz: np.ndarray
    status: tuple[str, ...]
    solve_time_s: np.ndarray
    iterations: np.ndarray
    message: tuple[str, ...]
    wall_time_s: float


@dataclass
class SweepData:
    """A sweep in memory: its config, positions and per-run outcomes.

    Attributes
    ----------
    config : SweepConfig
    positions_m : (R, 1 + T + J, 2) float
    rate_bps_hz, solve_time_s : (S, K, R) float
    status, message : (S, K, R) object (str)
    iterations : (S, K, R) int64
    instance_time_s : (K, R) float
    created_utc, modified_utc, nlp_isac_version : str
    created_provenance, last_provenance : dict or None
        The provenance records (`nlp_isac.io.provenance`) of the file's first and last write
        (None: unknown, a file written before they were kept); `write_sweep` keeps the
        first and sets the last.
    """

    config: SweepConfig
    positions_m: np.ndarray
    rate_bps_hz: np.ndarray
    status: np.ndarray
    solve_time_s: np.ndarray
    iterations: np.ndarray
    message: np.ndarray
    instance_time_s: np.ndarray
    created_utc: str = ""
    modified_utc: str = ""
    nlp_isac_version: str = ""
    created_provenance: dict[str, Any] | None = None
    last_provenance: dict[str, Any] | None = None

    @classmethod
    def empty(cls, config: SweepConfig) -> SweepData:
        """A sweep with nothing run yet."""
        shape = config.shape
        now = _utc_now()
        return cls(config, config.positions(), np.full(shape, np.nan),
                   np.full(shape, NOT_RUN, dtype=object), np.full(shape, np.nan),
                   np.full(shape, -1, dtype=np.int64), np.full(shape, "", dtype=object),
                   np.full(shape[1:], np.nan), now, now, __version__,
                   created_provenance=provenance.provenance())

    @property
    def antennas(self) -> np.ndarray:
        """(K,) antenna numbers."""
        return np.asarray(self.config.antennas)

    @property
    def schemes(self) -> tuple[str, ...]:
        return self.config.schemes

    def finished(self) -> np.ndarray:
        """(K, R) bool: instances that need no more work."""
        return ~np.any(np.isin(self.status, list(PENDING_STATUSES)), axis=0)

    def pending(self) -> list[tuple[int, int]]:
        """(k, r) of the instances still to run, run-major (all M of run 0 first)."""
        fin = self.finished()
        K, R = fin.shape
        return [(k, r) for r in range(R) for k in range(K) if not fin[k, r]]

    def record(self, res: InstanceResult) -> None:
        """Store one instance's outcome."""
        k, r = res.k, res.r
        self.rate_bps_hz[:, k, r] = res.rate_bps_hz
        self.status[:, k, r] = np.asarray(res.status, dtype=object)
        self.solve_time_s[:, k, r] = res.solve_time_s
        self.iterations[:, k, r] = res.iterations
        self.message[:, k, r] = np.asarray(res.message, dtype=object)
        self.instance_time_s[k, r] = res.wall_time_s

    def record_error(self, k: int, r: int, message: str) -> None:
        """Mark instance (k, r) as failed in the worker (it is retried on resume)."""
        self.rate_bps_hz[:, k, r] = np.nan
        self.status[:, k, r] = ERROR
        self.solve_time_s[:, k, r] = np.nan
        self.iterations[:, k, r] = -1
        self.message[:, k, r] = message
        self.instance_time_s[k, r] = np.nan

    def counts(self) -> dict[str, int]:
        """Number of (scheme, M, run) entries per status."""
        values, n = np.unique(self.status.astype(str), return_counts=True)
        return {str(v): int(c) for v, c in zip(values, n, strict=True)}



def write_sweep(path: str | os.PathLike[str], data: SweepData) -> Path:
    """Write a sweep file atomically (see the module docstring for the layout).

    Raises
    ------
    ResultsFileError
        If the file cannot be written.
    """
    target = Path(path)
    cfg = data.config
    data.modified_utc = _utc_now()
    written = provenance.provenance()
    with atomic_h5(target) as f:
        f.attrs["format"] = SWEEP_FORMAT
        f.attrs["format_version"] = np.int64(SWEEP_FORMAT_VERSION)
        f.attrs["nlp_isac_version"] = data.nlp_isac_version
        f.attrs["created_utc"] = data.created_utc
        f.attrs["modified_utc"] = data.modified_utc
        # the last write's provenance; the first write's is carried over (a resumed sweep)
        provenance.to_attrs(f.attrs, created=data.created_provenance)
        g = f.create_group("sweep")
        g.attrs["seed"] = np.int64(cfg.seed)
        g.attrs["method"] = cfg.method
        g.attrs["runs"] = np.int64(cfg.runs)
        g.attrs["nlp_isac_version"] = data.nlp_isac_version
        g.attrs["options_json"] = cfg.options_json
        g.attrs["base_scenario_toml"] = cfg.base.to_toml()
        # flat (4,): netCDF reads only 1-D attributes
        g.attrs["region_m"] = np.asarray(cfg.region_m, dtype=np.float64).ravel()
        sc = {"scheme": _axis(g, "scheme", np.asarray(cfg.schemes, dtype=object),
                              long_name="scheme"),
              "antennas": _axis(g, "antennas", np.asarray(cfg.antennas, dtype=np.int64),
                                long_name="number M of antennas"),
              "run": _axis(g, "run", np.arange(cfg.runs, dtype=np.int64),
                           long_name="Monte Carlo run (node placement)"),
              "node": _axis(g, "node", np.asarray(node_names(cfg.roles), dtype=object),
                            long_name="ground node"),
              "xy": _axis(g, "xy", np.array(["x", "y"], dtype=object),
                          long_name="horizontal coordinate")}
        per_run = ("scheme", "antennas", "run")
        _variable(g, "role", np.asarray(cfg.roles, dtype=object), ("node",), "1",
                  "role of the ground node: user, target or eavesdropper", sc, dtype=_STR)
        _variable(g, "positions_m", np.asarray(data.positions_m, dtype=np.float64),
                  ("run", "node", "xy"), "m", "horizontal position of a ground node "
                  "(eavesdroppers: estimated)", sc)
        _variable(g, "avg_secrecy_rate_bps_hz", np.asarray(data.rate_bps_hz, dtype=np.float64),
                  per_run, "bit/s/Hz", "verified average secrecy rate (NaN: not run or not "
                  "verified)", sc)
        _variable(g, "status", data.status.astype(object), per_run, "1",
                  "status: not_run, infeasible_input, error or the solver's", sc, dtype=_STR)
        _variable(g, "solve_time_s", np.asarray(data.solve_time_s, dtype=np.float64), per_run,
                  "s", "solve time of the scheme (NaN: not run)", sc)
        _variable(g, "iterations", np.asarray(data.iterations, dtype=np.int64), per_run, "1",
                  "outer iterations (-1: not run)", sc)
        _variable(g, "message", data.message.astype(object), per_run, "1",
                  "why a run failed or was infeasible, or how it stopped short of "
                  "converging", sc, dtype=_STR)
        _variable(g, "instance_time_s", np.asarray(data.instance_time_s, dtype=np.float64),
                  ("antennas", "run"), "s", "wall time of the whole instance on its worker "
                  "(NaN: not run)", sc)
    data.last_provenance = written
    return target


def read_sweep(path: str | os.PathLike[str]) -> SweepData:
    """Read a sweep file, checking its format and layout.

    Raises
    ------
    ResultsFileError
        If the file is missing, not HDF5, corrupt, of another format (e.g. a results file) or
        has an unexpected layout; the message names the file and the problem.
    """
    p = Path(path)
    with open_results_file(p, SWEEP_FORMAT,
                           supported_versions=SWEEP_READABLE_VERSIONS) as f:
        try:
            return _read_sweep_from(p, f)
        except ResultsFileError:
            raise
        except (OSError, RuntimeError, KeyError, TypeError, ValueError) as exc:
            raise ResultsFileError(f"{p}: corrupt or unreadable sweep file ({exc})") from exc


def _read_sweep_from(p: Path, f: h5py.File) -> SweepData:
    if "sweep" not in f or not isinstance(f["sweep"], h5py.Group):
        raise ResultsFileError(f"{p}: unexpected layout, group /sweep is missing")
    g = f["sweep"]
    for name in ("seed", "method", "runs", "options_json", "base_scenario_toml", "region_m"):
        if name not in g.attrs:
            raise ResultsFileError(f"{p}: unexpected layout, /sweep lacks attribute {name!r}")

    def ds(name: str, ndim: int) -> np.ndarray:
        if name not in g or not isinstance(g[name], h5py.Dataset):
            raise ResultsFileError(f"{p}: unexpected layout, dataset /sweep/{name} is missing")
        arr = g[name][()]
        if np.ndim(arr) != ndim:
            raise ResultsFileError(f"{p}: /sweep/{name} has {np.ndim(arr)} dimensions, "
                                   f"expected {ndim}")
        return arr

    antennas = ds("antennas", 1)
    schemes = tuple(attr_str(s) for s in ds("scheme" if "scheme" in g else "schemes", 1))
    roles = [attr_str(r) for r in ds("role", 1)] if _version(f) >= 3 else list(PAPER_ROLES)
    T, J = check_roles(f"{p}: /sweep/role", roles)
    try:
        base = Scenario.from_toml_text(attr_str(g.attrs["base_scenario_toml"]),
                                       source=f"{p}:/sweep/base_scenario_toml")
        options = json.loads(attr_str(g.attrs["options_json"]))
        cfg = SweepConfig(antennas=tuple(int(m) for m in antennas), runs=int(g.attrs["runs"]),
                          seed=int(g.attrs["seed"]), schemes=schemes,
                          method=attr_str(g.attrs["method"]), base=base, options=options,
                          region_m=np.asarray(g.attrs["region_m"], dtype=float)
                          .reshape(2, 2).tolist(), targets=T, eavesdroppers=J)
    except (ScenarioError, json.JSONDecodeError) as exc:
        raise ResultsFileError(f"{p}: invalid sweep settings ({exc})") from exc
    S, K, R = cfg.shape
    data = SweepData(
        config=cfg,
        positions_m=ds("positions_m", 3).astype(float),
        rate_bps_hz=ds("avg_secrecy_rate_bps_hz", 3).astype(float),
        status=np.vectorize(attr_str, otypes=[object])(ds("status", 3)),
        solve_time_s=ds("solve_time_s", 3).astype(float),
        iterations=ds("iterations", 3).astype(np.int64),
        message=np.vectorize(attr_str, otypes=[object])(ds("message", 3)),
        instance_time_s=ds("instance_time_s", 2).astype(float),
        created_utc=attr_str(f.attrs.get("created_utc", "")),
        modified_utc=attr_str(f.attrs.get("modified_utc", "")),
        nlp_isac_version=attr_str(g.attrs.get("nlp_isac_version",
                                             f.attrs.get("nlp_isac_version", ""))),
        created_provenance=provenance.created_from_attrs(f.attrs),
        last_provenance=provenance.from_attrs(f.attrs),
    )
    expect = {"positions_m": (R, 1 + T + J, 2), "avg_secrecy_rate_bps_hz": (S, K, R),
              "status": (S, K, R), "solve_time_s": (S, K, R), "iterations": (S, K, R),
              "message": (S, K, R), "instance_time_s": (K, R)}
    got = {"positions_m": data.positions_m, "avg_secrecy_rate_bps_hz": data.rate_bps_hz,
           "status": data.status, "solve_time_s": data.solve_time_s,
           "iterations": data.iterations, "message": data.message,
           "instance_time_s": data.instance_time_s}
    for name, shape in expect.items():
        if got[name].shape != shape:
            raise ResultsFileError(f"{p}: /sweep/{name} has shape {got[name].shape}, expected "
                                   f"{shape} (schemes x antennas x runs)")
    _check_sweep_values(p, data)
    return data


#: Every status a sweep run can have.
SWEEP_STATUSES = frozenset({NOT_RUN, INFEASIBLE_INPUT, ERROR} | {str(s) for s in Status})


def _check_sweep_values(p: Path, data: SweepData) -> None:
    """Statuses from the vocabulary; a rate only where a solve finished (>= 0), NaN else."""
    bad = sorted({str(s) for s in data.status.ravel()} - SWEEP_STATUSES)
    if bad:
        raise ResultsFileError(f"{p}: /sweep/status holds unknown values "
                               f"{[echo(b, 30) for b in bad[:3]]}")
    rate = data.rate_bps_hz
    finite = np.isfinite(rate)
    no_solve = np.isin(data.status, [NOT_RUN, INFEASIBLE_INPUT, ERROR, str(Status.FAILED)])
    if np.any(finite & no_solve):
        raise ResultsFileError(f"{p}: /sweep/avg_secrecy_rate_bps_hz has values for runs that "
                               "were not solved or did not verify")
    if np.any(np.isinf(rate)) or np.any(rate[finite] < 0.0):
        raise ResultsFileError(f"{p}: /sweep/avg_secrecy_rate_bps_hz holds negative or "
                               "infinite rates")


def check_same_sweep(p: Path, have: SweepData, want: SweepConfig, positions: np.ndarray
                     ) -> None:
    """Raise when an existing sweep file holds other settings than those asked for."""
    a = have.config
    diffs = []
    for name in ("seed", "antennas", "runs", "schemes", "method", "region_m", "targets",
                 "eavesdroppers"):
        va, vb = getattr(a, name), getattr(want, name)
        if va != vb:
            diffs.append(f"{name}: file has {_show(va)}, asked {_show(vb)}")
    if a.options_json != want.options_json:
        diffs.append(f"options: file has {a.options_json}, asked {want.options_json}")
    if a.base != want.base:
        diffs.append("base scenario: " + scenario_diff(a.base, want.base,
                                                                ("file has", "asked")))
    if not diffs and not np.array_equal(have.positions_m, positions):
        diffs.append("node positions differ (drawn by another numpy version?)")
    if diffs:
        raise ResultsFileError(
            f"{p} holds a different sweep ({'; '.join(diffs)}); use another --out or delete "
            "the file to start over")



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


def remove_stale_temps(target: Path) -> None:
    """Delete temporary files of `atomic_h5` left by killed writers of ``target``."""
    pattern = re.compile(rf"^\.{re.escape(target.name)}\.(\d+)\.[0-9a-f]+\.tmp$")
    for entry in target.parent.iterdir():
        m = pattern.match(entry.name)
        if not m:
            continue
        pid = int(m.group(1))
        if pid == os.getpid() or _alive(pid):
            continue
        with contextlib.suppress(OSError):
            entry.unlink()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True



def _int_list(option: str, values: Sequence[Any]) -> list[int]:
    return [_as_int(option, v) for v in values]


def _as_int(option: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise ScenarioError(option, f"must be an integer, got {value!r}")
    return int(value)


def _as_region(region: Any) -> tuple[tuple[float, float], tuple[float, float]]:
    try:
        (x0, x1), (y0, y1) = region
        out = ((float(x0), float(x1)), (float(y0), float(y1)))
    except (TypeError, ValueError):
        raise ScenarioError("region_m", f"must be ((x_min, x_max), (y_min, y_max)), got "
                            f"{region!r}") from None
    if not all(math.isfinite(v) for pair in out for v in pair) or not (
            out[0][0] < out[0][1] and out[1][0] < out[1][1]):
        raise ScenarioError("region_m", f"is {out}", "use finite bounds with min < max")
    return out


def _canonical_options(options: Mapping[str, Any] | None) -> dict[str, Any]:
    try:
        return json.loads(json.dumps(dict(options or {}), sort_keys=True))
    except (TypeError, ValueError) as exc:
        raise ScenarioError("--options", f"must be JSON-serializable: {exc}") from exc


def _show(value: Any) -> str:
    if isinstance(value, tuple):
        return ",".join(str(v) for v in value) if value and not isinstance(
            value[0], tuple) else str(value)
    return repr(value)
