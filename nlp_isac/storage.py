"""HDF5 storage of designs: atomic writes, validated reads.

File layout (format ``"nlp_isac-results"``, version 1)::

    /                         attrs: format, format_version, nlp_isac_version, created_utc,
                                     modified_utc, scenario_toml
    /scenario                 attrs: every Scenario field (points as (2,) float64)
    /solutions/<scheme>/<method>/
        trajectory_m          (N, 2)    float64
        b                     (N, M)    complex128
        A_s                   (N, M, M) complex128
        secrecy_rate_bps_hz   (N,)      float64
        objective_history     (K,)      float64
                              attrs: avg_secrecy_rate_bps_hz, status, verified, solve_time_s,
                                     iterations, solver, message, stats_json, history_json

``scenario_toml`` is the authoritative copy of the scenario; the ``/scenario`` group mirrors
it for tools that do not parse TOML, and the reader checks that both agree.

Every write goes to a temporary file ``.<name>.<pid>.<token>.tmp`` in the target's folder that
is renamed onto the target (``os.replace``) only once it is complete and closed, so a crash or
an exception never leaves a half-written target (see `atomic_h5`, which other file formats of
the package, e.g. the Monte Carlo sweep's ``"nlp_isac-sweep"``, reuse).

Every problem with an input file (missing, not HDF5, truncated, foreign, unexpected layout)
raises `nlp_isac.errors.ResultsFileError` naming the file and the problem.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import json
import os
import secrets
from collections.abc import Container, Iterable, Iterator, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

import h5py
import numpy as np

from nlp_isac.errors import ResultsFileError, ScenarioError
from nlp_isac.result import Result, Status
from nlp_isac.scenario import Scenario

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "atomic_h5",
    "open_results_file",
    "read_results",
    "read_scenario",
    "write_results",
]

#: Value of the root ``format`` attribute of a results file.
FORMAT = "nlp_isac-results"
#: Value of the root ``format_version`` attribute written by this module.
FORMAT_VERSION = 1

_DATASETS: dict[str, type] = {
    "trajectory_m": np.float64,
    "b": np.complex128,
    "A_s": np.complex128,
    "secrecy_rate_bps_hz": np.float64,
    "objective_history": np.float64,
}
_REQUIRED_ATTRS = ("avg_secrecy_rate_bps_hz", "status", "verified", "solve_time_s",
                   "iterations", "solver")
_OWN_ROOT_ATTRS = ("format", "format_version", "nlp_isac_version", "created_utc",
                   "modified_utc", "scenario_toml")
_OWN_ROOT_MEMBERS = ("scenario", "solutions")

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

    Yields an `h5py.File` open for writing on a temporary file next to ``path``. When the
    ``with`` block ends normally the file is closed, flushed to disk and renamed onto ``path``
    with `os.replace` (atomic on POSIX and Windows); if the block raises, the temporary file
    is deleted, ``path`` is left untouched and the exception propagates.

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
        If the temporary file cannot be created or renamed onto ``path`` (missing folder,
        no permission, ``path`` is a directory, ...).

    Examples
    --------
    >>> with atomic_h5("out.h5") as f:  # doctest: +SKIP
    ...     f.attrs["format"] = "nlp_isac-sweep"
    """
    target = Path(path)
    if not target.parent.is_dir():
        raise ResultsFileError(
            f"cannot write {target}: folder {target.parent} does not exist")
    if target.is_dir():
        raise ResultsFileError(f"cannot write {target}: it is a directory")
    tmp = _temp_path(target)
    try:
        handle = h5py.File(tmp, "w", **h5_kwargs)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise ResultsFileError(f"cannot write {target}: cannot create {tmp.name}: {exc}"
                               ) from exc
    try:
        try:
            yield handle
        finally:
            handle.close()
        _fsync(tmp)
        try:
            os.replace(tmp, target)
        except OSError as exc:
            raise ResultsFileError(f"cannot write {target}: rename from {tmp.name} failed: "
                                   f"{exc}") from exc
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    _fsync(target.parent)


# --------------------------------------------------------------------------- validated open
def open_results_file(path: str | os.PathLike[str], expect_format: str, *,
                      supported_versions: Container[int] | None = (FORMAT_VERSION,)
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
    except BaseException:
        handle.close()
        raise
    return handle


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
        created = now
        if merge:
            with open_results_file(target, FORMAT) as src:
                created = _guard(target, lambda: _merge_from(target, src, dst, scenario,
                                                              set(new), now))
        _write_header(dst, scenario, created=created, modified=now)
        sols = dst.require_group("solutions")
        for result in new.values():
            _write_solution(sols, result)
    return target


def _merge_from(p: Path, src: h5py.File, dst: h5py.File, scenario: Scenario,
                replace: set[Key], now: str) -> str:
    """Check the existing file's scenario, copy its kept content; return its creation time."""
    existing = _read_scenario_from(p, src)
    if existing != scenario:
        raise ResultsFileError(f"{p}: cannot append, the scenario differs from the file's "
                               f"({scenario_diff(existing, scenario)})")
    _copy_existing(p, src, dst, replace=replace)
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
    from nlp_isac import __version__

    dst.attrs["format"] = FORMAT
    dst.attrs["format_version"] = np.int64(FORMAT_VERSION)
    dst.attrs["nlp_isac_version"] = __version__
    dst.attrs["created_utc"] = created
    dst.attrs["modified_utc"] = modified
    dst.attrs["scenario_toml"] = sc.to_toml()
    grp = dst.create_group("scenario")
    for f in dataclasses.fields(sc):
        value = getattr(sc, f.name)
        if isinstance(value, tuple):
            grp.attrs[f.name] = np.asarray(value, dtype=np.float64)
        elif isinstance(value, int):
            grp.attrs[f.name] = np.int64(value)
        else:
            grp.attrs[f.name] = np.float64(value)


def _copy_existing(p: Path, src: h5py.File, dst: h5py.File, *, replace: set[Key]) -> None:
    """Copy the solutions (and any foreign extras) of ``src`` except the replaced ones."""
    for name, value in src.attrs.items():
        if name not in _OWN_ROOT_ATTRS:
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
            src.copy(sgroup[method], sols.require_group(scheme), name=method)


def _write_solution(sols: h5py.Group, r: Result) -> None:
    grp = sols.require_group(r.scheme)
    if r.method in grp:
        del grp[r.method]
    g = grp.create_group(r.method)
    for name, dtype in _DATASETS.items():
        g.create_dataset(name, data=_as_array(r, name, dtype))
    try:
        status = Status(r.status)
    except ValueError:
        raise ValueError(f"{r.scheme}/{r.method}: unknown status {r.status!r}; use one of "
                         f"{[s.value for s in Status]}") from None
    g.attrs["avg_secrecy_rate_bps_hz"] = np.float64(r.avg_secrecy_rate_bps_hz)
    g.attrs["status"] = status.value
    g.attrs["verified"] = np.bool_(bool(r.verified))
    g.attrs["solve_time_s"] = np.float64(r.solve_time_s)
    g.attrs["iterations"] = np.int64(r.iterations)
    g.attrs["solver"] = str(r.stats.get("solver", ""))
    g.attrs["message"] = str(r.message)
    g.attrs["stats_json"] = json.dumps(_jsonable(dict(r.stats)))
    g.attrs["history_json"] = json.dumps(_jsonable(list(r.history)))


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
    with open_results_file(p, FORMAT) as f:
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
    with open_results_file(p, FORMAT) as f:
        return _guard(p, lambda: _read_all(p, f))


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
    _check_group(p, f, "solutions")
    out: dict[Key, Result] = {}
    sols = f["solutions"]
    for scheme in sols:
        _check_group(p, sols, scheme)
        for method in sols[scheme]:
            _check_group(p, sols[scheme], method)
            out[(scheme, method)] = _read_solution(p, sols[scheme][method], scheme, method)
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
    missing = [k for k in Scenario.field_names() if k not in attrs]
    if missing:
        raise ResultsFileError(f"{p}: unexpected layout, /scenario lacks attributes {missing}")
    try:
        mirror = Scenario.from_dict({k: _py_value(attrs[k]) for k in Scenario.field_names()},
                                    source=f"{p}:/scenario")
    except ScenarioError as exc:
        raise ResultsFileError(f"{p}: /scenario group is invalid: {exc}") from exc
    if mirror != sc:
        diff = scenario_diff(sc, mirror, ("scenario_toml has", "/scenario has"))
        raise ResultsFileError(f"{p}: /scenario group disagrees with scenario_toml ({diff})")
    return sc


def _read_solution(p: Path, g: h5py.Group, scheme: str, method: str) -> Result:
    where = g.name
    arrays: dict[str, np.ndarray] = {}
    for name, dtype in _DATASETS.items():
        if name not in g:
            raise ResultsFileError(f"{p}: unexpected layout, dataset {where}/{name} is missing")
        ds = g[name]
        if not isinstance(ds, h5py.Dataset):
            raise ResultsFileError(f"{p}: unexpected layout, {where}/{name} is not a dataset")
        if ds.dtype != np.dtype(dtype):
            raise ResultsFileError(f"{p}: {where}/{name} has dtype {ds.dtype}, expected "
                                   f"{np.dtype(dtype)}")
        arrays[name] = ds[()]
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
        verified=bool(g.attrs["verified"]),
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
def attr_str(value: Any) -> str:
    """An HDF5 attribute or dataset element (bytes, 0-d array, str) as a str."""
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if isinstance(value, np.ndarray) and value.shape == ():
        return attr_str(value[()])
    return str(value)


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
