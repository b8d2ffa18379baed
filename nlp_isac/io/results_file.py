"""The results file (format ``"nlp_isac-results"``, version 4): a scenario and its designs.

`write_results` stores a `Scenario` and `Result`s under ``/solutions/<scheme>/<method>``,
atomically (`nlp_isac.io.h5.atomic_h5`), replacing the file or merging into it (``mode="a"``:
same scenario required, designs of the same ``(scheme, method)`` replaced). `read_results`
gives them back bit-exact, `read_scenario` only the scenario.

Invariants
    A design holds ``A_s`` (N, M, M) or, factored (`nlp_isac.core.covariance`, above
    `nlp_isac.core.constants.LARGE_M` antennas), ``A_s_factor`` V (N, M, R) with its own
    ``sensing_rank`` axis, never both; a factor is read back as one and re-verified from V.
    ``scenario_toml`` (root attribute) is the authoritative scenario; the ``/scenario``
    group mirrors it for tools that do not parse TOML and the reader checks that both agree.
    The node table (``/role``, ``/positions_m``, ``/eavesdropper_error_m``) and the per-slot
    report of each design (`nlp_isac.model.report.slot_report`: rates, worst eavesdropper,
    margins, energy) are written for tools that read the file without this package; on
    reading only their layout is checked. `reverify` recomputes everything from the arrays:
    no stored number or flag is trusted.
Compatibility
    Version 4 has the ``user`` axis (b (slot, user, antenna), per-user report datasets);
    versions 3 (b (slot, antenna): one user), 2 (the paper's three nodes only: no node
    table, no per-slot report) and 1 (also no axes, units or long names; ``verified`` a
    boolean) are still read, their b as K = 1; appending to one upgrades it to version 4.
netCDF
    Every dataset has ``units`` and ``long_name`` and its axes attached as dimension scales,
    and every attribute is a scalar or 1-D array (no booleans), so
    ``xarray.open_datatree(path, engine="h5netcdf")`` reads the file.

The full layout: docs/formats.md. Every problem with an input file raises
`nlp_isac.core.errors.ResultsFileError` naming the file and the problem.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import logging
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Literal

import h5py
import numpy as np

from nlp_isac import __version__
from nlp_isac.core.constants import LARGE_M
from nlp_isac.core.covariance import CovarianceFactor, all_finite
from nlp_isac.core.errors import ResultsFileError, ScenarioError, echo
from nlp_isac.core.history import COLUMNS, INT_COLUMNS, STR_COLUMNS, SolverHistory
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.io import h5, lock, provenance
from nlp_isac.model.report import slot_report
from nlp_isac.model.verify import verify

__all__ = ["FORMAT", "FORMAT_VERSION", "read_results", "read_scenario", "reverify",
           "write_results"]

#: Value of the root ``format`` attribute of a results file.
FORMAT = "nlp_isac-results"
#: Value of the root ``format_version`` attribute written by this module (2: dimension
#: scales, units and long names, netCDF-readable attributes; 3: the node table and the
#: per-slot, per-node report of each design for several targets and eavesdroppers, error
#: disks and energy budgets; 4: the ``user`` axis, b (N, K, M) and per-user reports).
FORMAT_VERSION = 4
#: Results format versions `read_results` reads.
READABLE_VERSIONS = (1, 2, 3, 4)

#: Datasets of a solution group: dtype, dimensions (HDF5 dimension scales), units, long name.
_VARIABLES: dict[str, tuple[type, tuple[str, ...], str, str]] = {
    "trajectory_m": (np.float64, ("slot", "xy"), "m", "UAV horizontal position rho[n]"),
    "b": (np.complex128, ("slot", "user", "antenna"), "W^0.5",
          "information beam b_k[n] of user k (|b_k[n]|^2 is its power in W)"),
    "A_s": (np.complex128, ("slot", "antenna", "antenna_col"), "W",
            "sensing covariance A_s[n] (row: antenna, column: antenna_col)"),
    "secrecy_rate_bps_hz": (np.float64, ("slot",), "bit/s/Hz",
                            "secrecy rate of slot n summed over the users, "
                            "sum_k [R_k - R_e,k]^+"),
    "objective_history": (np.float64, ("iteration",), "bit/s/Hz",
                          "average secrecy rate after each outer iteration (0: the start)"),
}
_DATASETS: dict[str, type] = {name: v[0] for name, v in _VARIABLES.items()}
#: The dataset that replaces ``A_s`` for a factored design (`CovarianceFactor`, above
#: `LARGE_M` antennas): V (N, M, R) with A_s[n] = V[n] V[n]^H, along the solution's own
#: ``sensing_rank`` axis (1..R).
_FACTOR: tuple[str, type, tuple[str, ...], str, str] = (
    "A_s_factor", np.complex128, ("slot", "antenna", "sensing_rank"), "W^0.5",
    "factor V[n] of the sensing covariance A_s[n] = V[n] V[n]^H (column: sensing_rank)")
#: Axes (dimension scales) of a results file: units and long name; ``iteration`` lives in
#: each solution group (its length differs per solution), the others at the root.
_AXES: dict[str, tuple[str, str]] = {
    "slot": ("1", "time slot n (1-based)"),
    "antenna": ("1", "antenna m of the ULA (1-based)"),
    "user": ("1", "user k (1-based)"),
    "antenna_col": ("1", "antenna m' of the ULA (1-based), column index of A_s"),
    "xy": ("1", "horizontal coordinate"),
    "iteration": ("1", "outer iteration (0: the start)"),
    "sensing_rank": ("1", "column r of the sensing covariance's factor (1-based)"),
}
_REQUIRED_ATTRS = ("avg_secrecy_rate_bps_hz", "status", "verified", "solve_time_s",
                   "iterations", "solver")
_OWN_ROOT_ATTRS = ("format", "format_version", "nlp_isac_version", "created_utc",
                   "modified_utc", "scenario_toml", *provenance.ATTRS)
_OWN_ROOT_MEMBERS = ("scenario", "solutions", "slot", "antenna", "antenna_col", "xy", "node",
                     "user", "target", "eavesdropper", "leg", "role", "positions_m",
                     "eavesdropper_error_m")
#: Per-slot report of each design (`nlp_isac.model.report.slot_report`): attribute of the
#: report, dtype, dimensions, units, long name. Written from the design's arrays; on reading
#: only their layout is checked: every number shown is recomputed from the arrays. A
#: dimension ``user`` is the report's first (row) axis, stored last.
_REPORT: dict[str, tuple[str, type, tuple[str, ...], str, str]] = {
    "rate_user_bps_hz": ("rate_per_user_bps_hz", np.float64, ("slot", "user"), "bit/s/Hz",
                         "rate R_k[n] of user k"),
    "rate_eavesdropper_bps_hz": (
        "rate_eavesdropper_per_user_bps_hz", np.float64, ("slot", "user"), "bit/s/Hz",
        "rate R_e,k[n] of the worst eavesdropper on user k's stream (worst position of its "
        "error disk)"),
    "worst_eavesdropper": ("worst_eavesdropper_per_user", np.int64, ("slot", "user"), "1",
                           "number (1-based, on the eavesdropper axis) of the worst "
                           "eavesdropper on user k's stream in slot n"),
    "rate_eavesdroppers_bps_hz": (
        "rate_eavesdroppers_per_user_bps_hz", np.float64, ("eavesdropper", "slot", "user"),
        "bit/s/Hz", "rate of each eavesdropper on user k's stream at the worst position of "
        "its error disk"),
    "secrecy_rate_user_bps_hz": ("secrecy_rate_per_user_bps_hz", np.float64, ("slot", "user"),
                                 "bit/s/Hz", "secrecy rate [R_k - R_e,k]^+ of user k"),
    "target_margin": ("target_margins", np.float64, ("target", "slot"), "1",
                      "scaled margin zeta_t / (Gamma_t d_t^2) - 1 of each target's floor "
                      "(13c), >= 0 when met"),
    "eavesdropper_margin": ("eavesdropper_margins", np.float64, ("eavesdropper", "slot"), "1",
                            "scaled margin 1 - zeta_e / (Gamma_e d_e^2) of each "
                            "eavesdropper's cap (13d), least over its error disk (a rigorous "
                            "lower bound), >= 0 when met"),
}
#: The report of version 3 (one user, no ``user`` axis): dataset -> dimensions.
_REPORT_V3: dict[str, tuple[str, ...]] = {
    "rate_user_bps_hz": ("slot",), "rate_eavesdropper_bps_hz": ("slot",),
    "worst_eavesdropper": ("slot",), "rate_eavesdroppers_bps_hz": ("eavesdropper", "slot"),
    "target_margin": ("target", "slot"), "eavesdropper_margin": ("eavesdropper", "slot")}
#: With an energy budget: propulsion energy per flight leg (slot n to n+1).
_ENERGY = ("energy_j", np.float64, ("leg",), "J",
           "propulsion energy of the flight from slot n to n+1 (rotary-wing model)")

Key = tuple[str, str]
#: Longest wait (s) for another writer's lock on a results file (a write takes seconds).
LOCK_WAIT_S = 120.0
log = logging.getLogger("nlp_isac")
#: Most entries of a stored ``objective_history`` (one per outer iteration; the methods'
#: iteration limits are far below): a longer declared history is refused before reading.
MAX_HISTORY = 100_000


def _axis(group: h5py.Group, name: str, values: np.ndarray) -> h5py.Dataset:
    """The axis ``name`` with the units and long name of `_AXES` (else "1" and its name)."""
    return h5.axis(group, name, values, *_AXES.get(name, ("1", name)))


def write_results(path: str | os.PathLike[str], scenario: Scenario,
                  results: Iterable[Result] | Mapping[Any, Result], *,
                  mode: Literal["w", "a"] = "w", keep_verified: bool = True) -> Path:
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
        The read, merge and write hold the file's lock (`nlp_isac.io.lock.file_lock`,
        waiting up to `LOCK_WAIT_S` for another writer), so concurrent appends lose nothing.
    keep_verified : bool
        With ``"a"``: a new design that failed does not replace a stored one that passes the
        verifier again now; the stored one is kept and a notice is logged.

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
    with lock.file_lock(target, wait_s=LOCK_WAIT_S, what="writer of this results file"):
        merge = mode == "a" and target.exists()
        if merge and keep_verified:
            new = _keep_verified(target, scenario, new)
        _write_locked(target, scenario, new, merge)
    return target


def _keep_verified(p: Path, scenario: Scenario, new: dict[Key, Result]) -> dict[Key, Result]:
    """``new`` without the failed designs whose stored counterpart in ``p`` verifies now."""
    failed = [k for k, r in new.items() if not r.verified]
    if not failed:
        return new
    stored_sc, stored = read_results(p)
    if stored_sc != scenario:
        return new  # the merge refuses it, naming the fields
    again = reverify(stored_sc, {k: stored[k] for k in failed if k in stored})
    out = dict(new)
    for key, r in again.items():
        if r.verified:
            del out[key]
            log.warning("nlp-isac: notice: kept the verified %s/%s stored in %s (%.4f bps/Hz);"
                        " the new one failed (%s); --force replaces it", key[0], key[1], p,
                        r.objective, echo(new[key].message, 120))
    return out


def _write_locked(target: Path, scenario: Scenario, new: dict[Key, Result],
                  merge: bool) -> None:
    """The write of `write_results` (its lock held)."""
    now = h5.utc_now()
    with h5.atomic_h5(target) as dst:
        _write_header(dst, scenario, created=now, modified=now)
        _write_nodes(dst, scenario)
        sols = dst.require_group("solutions")
        if merge:
            with h5.open_h5(target, FORMAT, supported_versions=READABLE_VERSIONS) as src:
                dst.attrs["created_utc"] = h5.guard(target, lambda: _merge_from(
                    target, src, dst, scenario, set(new), now))
                # the first write's provenance (unknown for a file written before it was kept)
                provenance.to_attrs(dst.attrs, created=provenance.created_from_attrs(src.attrs))
        for result in new.values():
            _write_solution(sols, result, scenario)


def _merge_from(p: Path, src: h5py.File, dst: h5py.File, scenario: Scenario,
                replace: set[Key], now: str) -> str:
    """Check the existing file's scenario, copy its kept content; return its creation time."""
    existing = _read_scenario_from(p, src)
    if existing != scenario:
        raise ResultsFileError(f"{p}: cannot append, the scenario differs from the file's "
                               f"({h5.scenario_diff(existing, scenario)})")
    _copy_existing(p, src, dst, replace=replace, scenario=scenario)
    return h5.attr_str(src.attrs.get("created_utc", now))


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
    _axis(dst, "user", np.arange(1, sc.n_users + 1, dtype=np.int64))
    _axis(dst, "antenna_col", np.arange(1, sc.antennas + 1, dtype=np.int64))
    _axis(dst, "xy", np.array(["x", "y"], dtype=object))
    grp = dst.create_group("scenario")
    for name, value in sc.to_dict().items():  # the fields a paper-shaped scenario leaves
        if isinstance(value, bool | str):       # at their defaults are not written
            grp.attrs[name] = np.int8(value) if isinstance(value, bool) else value
        elif isinstance(value, list):
            # flat: netCDF reads only 1-D attributes (K points are (2K,))
            grp.attrs[name] = np.asarray(value, dtype=np.float64).ravel()
        elif isinstance(value, int):
            grp.attrs[name] = np.int64(value)
        else:
            grp.attrs[name] = np.float64(value)



def _write_nodes(dst: h5py.File, sc: Scenario) -> None:
    """The node table (version 3): axes ``node``, ``target``, ``eavesdropper`` (and ``leg``
    with an energy budget); ``role`` and ``positions_m`` per node, the error radii."""
    _axis(dst, "node", np.asarray(h5.node_names(sc.roles), dtype=object))
    _axis(dst, "target", np.arange(1, sc.n_targets + 1, dtype=np.int64))
    _axis(dst, "eavesdropper", np.arange(1, sc.n_eavesdroppers + 1, dtype=np.int64))
    if sc.energy_budget_j is not None:
        _axis(dst, "leg", np.arange(1, sc.slots, dtype=np.int64))
    scales = {name: dst[name] for name in ("node", "eavesdropper", "xy")}
    h5.variable(dst, "role", np.asarray(sc.roles, dtype=object), ("node",), "1",
              "role of the ground node: user, target or eavesdropper", scales, dtype=h5.STR)
    h5.variable(dst, "positions_m", np.asarray(sc.nodes_m, dtype=np.float64), ("node", "xy"),
              "m", "horizontal position of the ground node (eavesdroppers: estimated)",
              scales)
    h5.variable(dst, "eavesdropper_error_m", np.asarray(sc.error_m, dtype=np.float64),
              ("eavesdropper",), "m", "radius of the eavesdropper's error disk (0: known "
              "exactly)", scales)


def _check_nodes(p: Path, f: h5py.File, sc: Scenario) -> None:
    """Version 3: the node table agrees with the stored scenario."""
    for name in ("role", "positions_m", "eavesdropper_error_m"):
        h5.dataset(p, f, name)
    roles = [h5.attr_str(r) for r in h5.read_dataset(p, f, "role", ndim=1)]
    h5.check_roles(f"{p}: /role", roles)
    if tuple(roles) != sc.roles:
        raise ResultsFileError(f"{p}: /role disagrees with the stored scenario (file has "
                               f"{len(roles)} nodes, the scenario {len(sc.roles)})")
    pos = h5.read_dataset(p, f, "positions_m", shape=sc.nodes_m.shape)
    if not np.array_equal(pos, sc.nodes_m):
        raise ResultsFileError(f"{p}: /positions_m disagrees with the stored scenario's "
                               "node positions")
    err = h5.read_dataset(p, f, "eavesdropper_error_m", shape=sc.error_m.shape)
    if not np.array_equal(err, sc.error_m):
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
    h5.check_group(p, src, "solutions")
    sols = dst.require_group("solutions")
    for scheme, sgroup in src["solutions"].items():
        h5.check_group(p, src["solutions"], scheme)
        for method in sgroup:
            if (scheme, method) in replace:
                continue
            # read back and rewrite (not h5py's copy): the dimension scales of a solution
            # refer to objects of its own file, and a version-1 solution gets them now
            # and re-verified: a design stored as verified that fails now is kept as failed
            h5.check_group(p, sgroup, method)
            kept = _read_solution(p, sgroup[method], scheme, method, scenario)
            checked = reverify(scenario, {(scheme, method): kept})[(scheme, method)]
            _write_solution(sols, kept if checked.verified == kept.verified else checked,
                            scenario)


def _design_shapes(sc: Scenario, version: int = FORMAT_VERSION) -> dict[str, tuple[int, ...]]:
    """Shapes of the design datasets of one solution of scenario ``sc`` (b without the user
    axis before version 4)."""
    N, M, K = sc.slots, sc.antennas, sc.n_users
    return {"trajectory_m": (N, 2), "b": (N, K, M) if version >= 4 else (N, M),
            "A_s": (N, M, M), "secrecy_rate_bps_hz": (N,)}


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
                                            "eavesdropper", "leg", "user") if name in root}
    scales["iteration"] = _axis(g, "iteration", np.arange(hist.shape[0], dtype=np.int64))
    factored = isinstance(r.A_s, CovarianceFactor) and sc.antennas > LARGE_M
    for name, (dtype, dims, units, long_name) in _VARIABLES.items():
        if name == "A_s" and factored:   # the factor alone: one source of truth
            fname, fdtype, fdims, funits, flong = _FACTOR
            V = _as_array(r, fname, fdtype, r.A_s.V)
            scales["sensing_rank"] = _axis(g, "sensing_rank",
                                           np.arange(1, V.shape[2] + 1, dtype=np.int64))
            h5.variable(g, fname, V, fdims, funits, flong, scales)
            continue
        h5.variable(g, name, _as_array(r, name, dtype), dims, units, long_name, scales)
    for name, (dtype, dims, units, long_name, data) in _report_arrays(sc, r).items():
        h5.variable(g, name, data.astype(dtype), dims, units, long_name, scales)
    try:
        status = Status(r.status)
    except ValueError:
        raise ValueError(f"{r.scheme}/{r.method}: unknown status {r.status!r}; use one of "
                         f"{[s.value for s in Status]}") from None
    g.attrs["avg_secrecy_rate_bps_hz"] = np.float64(r.objective)
    g.attrs["status"] = status.value
    g.attrs["verified"] = np.int8(bool(r.verified))  # 0/1: netCDF has no boolean
    g.attrs["solve_time_s"] = np.float64(r.solve_time_s)
    g.attrs["iterations"] = np.int64(r.iterations)
    g.attrs["solver"] = str(r.stats.get("solver", ""))
    g.attrs["message"] = str(r.message)
    g.attrs["stats_json"] = json.dumps(_jsonable(dict(r.stats)))
    g.attrs["history_json"] = json.dumps(_jsonable(list(r.history)))
    _write_solver_history(g, r.solver_history)
    if "upper_bound_bps_hz" in r.stats:  # a method that reports a bound (``global``)
        for name in ("upper_bound_bps_hz", "gap_bps_hz", "gap_tol"):
            g.attrs[name] = np.float64(r.stats.get(name, np.nan))
        g.attrs["bound_certified"] = np.int8(bool(r.stats.get("bound_certified", False)))


def _report_shapes(sc: Scenario, version: int = FORMAT_VERSION
                   ) -> dict[str, tuple[type, tuple[str, ...], tuple[int, ...]]]:
    """Datasets of the per-slot report of a design of ``sc`` in a file of ``version``
    (>= 3): dtype, dimensions, shape."""
    size = {"slot": sc.slots, "target": sc.n_targets, "eavesdropper": sc.n_eavesdroppers,
            "leg": sc.slots - 1, "user": sc.n_users}
    spec = {name: (v[1], v[2]) for name, v in _REPORT.items()}
    if version < 4:
        spec = {name: (_REPORT[name][1], dims) for name, dims in _REPORT_V3.items()}
    if sc.energy_budget_j is not None:
        spec[_ENERGY[0]] = (_ENERGY[1], _ENERGY[2])
    return {name: (dtype, dims, tuple(size[d] for d in dims))
            for name, (dtype, dims) in spec.items()}


def _report_arrays(sc: Scenario, r: Result
                   ) -> dict[str, tuple[type, tuple[str, ...], str, str, np.ndarray]]:
    """The per-slot report of design ``r`` (`nlp_isac.model.report.slot_report`) as datasets;
    NaN (and worst eavesdropper 0) for a design whose arrays are not finite."""
    arrays = (np.asarray(r.trajectory_m), np.asarray(r.b),
              r.A_s if isinstance(r.A_s, CovarianceFactor) else np.asarray(r.A_s))
    rep = None
    if all(all_finite(a) for a in arrays):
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
            if "user" in dims:
                data = np.moveaxis(data, 0, -1)
            if name == "worst_eavesdropper":
                data = data + 1  # the number on the eavesdropper axis
        out[name] = (dtype, dims, units, long_name, data)
    return out


def _as_array(r: Result, name: str, dtype: type, value: Any = None) -> np.ndarray:
    """``r.<name>`` (or ``value``, stored as ``name``) as a contiguous array of ``dtype``."""
    arr = np.asarray(getattr(r, name) if value is None else value)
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


# --------------------------------------------------------------------------- read
def read_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Read the scenario of a results file.

    Raises
    ------
    ResultsFileError
        If the file is missing, not a valid results file, or its scenario is invalid.
    """
    p = Path(path)
    with h5.open_h5(p, FORMAT, supported_versions=READABLE_VERSIONS) as f:
        return h5.guard(p, lambda: _read_scenario_from(p, f))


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
    with h5.open_h5(p, FORMAT, supported_versions=READABLE_VERSIONS) as f:
        return h5.guard(p, lambda: _read_all(p, f))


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
                   caps=True if spec is None else spec.sensing_security)
        verified, status, message = r.verified and v.ok, r.status, r.message
        if not v.ok:
            status = Status.FAILED
            if r.verified:
                message = "stored as verified, but fails the verifier on reading: " \
                    + "; ".join(v.reasons)
        out[key] = dataclasses.replace(r, verified=verified, status=status, message=message,
                                       objective=v.objective,
                                       secrecy_rate_bps_hz=v.secrecy_rate_bps_hz)
    return out


def _read_all(p: Path, f: h5py.File) -> tuple[Scenario, dict[Key, Result]]:
    sc = _read_scenario_from(p, f)
    if h5.format_version(f) >= 3:
        _check_nodes(p, f, sc)
    h5.check_group(p, f, "solutions")
    out: dict[Key, Result] = {}
    sols = f["solutions"]
    for scheme in sols:
        h5.check_group(p, sols, scheme)
        for method in sols[scheme]:
            h5.check_group(p, sols[scheme], method)
            out[(scheme, method)] = _read_solution(p, sols[scheme][method], scheme, method,
                                                   sc)
    return sc, out


def _read_scenario_from(p: Path, f: h5py.File) -> Scenario:
    if "scenario_toml" not in f.attrs:
        raise ResultsFileError(f"{p}: unexpected layout, root attribute 'scenario_toml' is "
                               "missing")
    try:
        sc = Scenario.from_toml_text(h5.attr_str(f.attrs["scenario_toml"]),
                                     source=f"{p}:scenario_toml")
    except ScenarioError as exc:
        raise ResultsFileError(f"{p}: stored scenario is invalid: {exc}") from exc
    h5.check_group(p, f, "scenario")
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
        diff = h5.scenario_diff(sc, mirror, ("scenario_toml has", "/scenario has"))
        raise ResultsFileError(f"{p}: /scenario group disagrees with scenario_toml ({diff})")
    return sc


def _read_factor(p: Path, g: h5py.Group, sc: Scenario) -> np.ndarray:
    """The stored factor V (N, M, R) of a design's A_s, R <= M, checked before it is read."""
    name, dtype = _FACTOR[0], _FACTOR[1]
    ds = h5.dataset(p, g, name)
    N, M = sc.slots, sc.antennas
    if ds.dtype != np.dtype(dtype) or ds.ndim != 3 or ds.shape[:2] != (N, M) \
            or ds.shape[2] > M:
        raise ResultsFileError(f"{p}: {g.name}/{name} has shape {ds.shape} and dtype "
                               f"{ds.dtype}, expected (N, M, R) = ({N}, {M}, R <= {M}) "
                               f"{np.dtype(dtype)} for the stored scenario")
    return ds[()]


def _read_solution(p: Path, g: h5py.Group, scheme: str, method: str, sc: Scenario) -> Result:
    where = g.name
    arrays: dict[str, np.ndarray] = {}
    N, M = sc.slots, sc.antennas
    version = h5.format_version(g.file)
    shapes = _design_shapes(sc, version)
    for name, dtype in _DATASETS.items():
        if name == "A_s" and _FACTOR[0] in g:
            if name in g:
                raise ResultsFileError(f"{p}: unexpected layout, {where} holds both {name} "
                                       f"and {_FACTOR[0]}")
            arrays[name] = CovarianceFactor(_read_factor(p, g, sc))
            continue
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
        if want is None and ok and ds.size > MAX_HISTORY:  # bounded before it is read
            raise ResultsFileError(f"{p}: {where}/{name} declares {ds.size} entries, more "
                                   f"than the {MAX_HISTORY} any method records")
        if not ok:
            raise ResultsFileError(f"{p}: {where}/{name} has shape {ds.shape}, expected "
                                   f"{want or '(I,)'} for the stored scenario (N = {N}, "
                                   f"K = {sc.n_users}, M = {M})")
        arrays[name] = ds[()]
    if version >= 3:
        for name, (dtype, _, shape) in _report_shapes(sc, version).items():
            h5.dataset(p, g, name)
            if g[name].dtype != np.dtype(dtype) or g[name].shape != shape:
                raise ResultsFileError(f"{p}: {where}/{name} has shape {g[name].shape} and "
                                       f"dtype {g[name].dtype}, expected {shape} "
                                       f"{np.dtype(dtype)} for the stored scenario")
    missing = [a for a in _REQUIRED_ATTRS if a not in g.attrs]
    if missing:
        raise ResultsFileError(f"{p}: unexpected layout, {where} lacks attributes {missing}")
    raw_status = h5.attr_str(g.attrs["status"])
    try:
        status = Status(raw_status)
    except ValueError:
        raise ResultsFileError(f"{p}: {where} has unknown status {raw_status!r}") from None
    stats = _json_attr(p, g, "stats_json", default=None)
    if stats is None:
        stats = {"solve_time_s": float(g.attrs["solve_time_s"]),
                 "iterations": int(g.attrs["iterations"]),
                 "solver": h5.attr_str(g.attrs["solver"])}
    history = _json_attr(p, g, "history_json", default=[])
    if not isinstance(stats, dict) or not isinstance(history, list):
        raise ResultsFileError(f"{p}: {where} stats_json must hold an object and "
                               "history_json a list")
    _check_stats(p, where, stats)
    solver_history = _read_solver_history(p, g)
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
        message=h5.attr_str(g.attrs.get("message", "")),
        history=history,
        objective=float(g.attrs["avg_secrecy_rate_bps_hz"]),
        secrecy_rate_bps_hz=arrays["secrecy_rate_bps_hz"],
        solver_history=solver_history,
    )


#: Units and long names of the solver history's columns (`nlp_isac.core.history`).
_HISTORY_COLUMNS = {
    "call": ("1", "0-based number of the solver call within the solve"),
    "solver": ("1", "solver: ipopt, clarabel or scs"),
    "name": ("1", "what the call solved (the NLP's name; conic: a conic subproblem)"),
    "iteration": ("1", "IPOPT iteration (0: the start); conic: the solve's iteration count"),
    "objective": ("1", "the solver's own objective of the problem as built (not the rate)"),
    "inf_pr": ("1", "IPOPT primal infeasibility"), "inf_du": ("1", "IPOPT dual infeasibility"),
    "mu": ("1", "IPOPT barrier parameter"), "alpha_pr": ("1", "IPOPT primal step size"),
    "alpha_du": ("1", "IPOPT dual step size"), "status": ("1", "outcome of the call")}


def _write_solver_history(g: h5py.Group, hist: SolverHistory) -> None:
    """The optional group ``solver_history``: one dataset per column along ``history_row``."""
    if not len(hist):
        return
    sub = g.create_group("solver_history")
    row = _axis(sub, "history_row", np.arange(len(hist), dtype=np.int64))
    for name, values in hist.columns().items():
        units, long_name = _HISTORY_COLUMNS[name]
        h5.variable(sub, name, values, ("history_row",), units, long_name,
                    {"history_row": row}, dtype=h5.STR if name in STR_COLUMNS else None)


def _read_solver_history(p: Path, g: h5py.Group) -> SolverHistory:
    """The ``solver_history`` group, every column checked (dtype, one length, bounded);
    an empty history when the group is absent (files before it, or a solve without
    solver calls)."""
    if "solver_history" not in g:
        return SolverHistory.empty()
    h5.check_group(p, g, "solver_history")
    sub = g["solver_history"]
    cols: dict[str, np.ndarray] = {}
    for name in COLUMNS:
        data = h5.read_dataset(p, sub, name, ndim=1)
        where = f"{sub.name}/{name}"
        if name in STR_COLUMNS:
            if data.dtype.kind not in "OSU":
                raise ResultsFileError(f"{p}: {where} holds {data.dtype}, expected text")
            data = np.array([h5.attr_str(v) for v in data], dtype=object)
        elif name in INT_COLUMNS:
            if data.dtype.kind not in "iu":
                raise ResultsFileError(f"{p}: {where} holds {data.dtype}, expected integers")
            data = data.astype(np.int64)
        elif data.dtype != np.float64:
            raise ResultsFileError(f"{p}: {where} holds {data.dtype}, expected float64")
        cols[name] = data
    try:
        return SolverHistory(**cols)
    except ValueError as exc:
        raise ResultsFileError(f"{p}: {sub.name}: {exc}") from None


#: Entries of ``stats_json`` that tables and exports read as numbers (an integer for
#: ``iterations``); anything else in them is refused on reading.
_NUMERIC_STATS = {"solve_time_s": float, "iterations": int, "upper_bound_bps_hz": float,
                  "gap_bps_hz": float, "gap_tol": float}


def _check_stats(p: Path, where: str, stats: Mapping[str, Any]) -> None:
    """The numeric entries of a design's ``stats_json`` are numbers (not text, booleans or
    lists), so that every table and export can format them."""
    for key, kind in _NUMERIC_STATS.items():
        if key not in stats or stats[key] is None:
            continue
        v = stats[key]
        ok = (isinstance(v, int) if kind is int else isinstance(v, int | float)) \
            and not isinstance(v, bool)
        if not ok:
            raise ResultsFileError(f"{p}: {where} stats_json entry {key!r} is "
                                   f"{echo(v, 40)}, expected "
                                   f"{'an integer' if kind is int else 'a number'}")


def _json_attr(p: Path, g: h5py.Group, name: str, *, default: Any) -> Any:
    if name not in g.attrs:
        return default
    try:
        return json.loads(h5.attr_str(g.attrs[name]))
    except json.JSONDecodeError as exc:
        raise ResultsFileError(f"{p}: {g.name} attribute {name} is not valid JSON ({exc})"
                               ) from exc


def _from_mirror(value: Any, like: Any) -> Any:
    """A ``/scenario`` attribute as a value for `Scenario.from_dict`, shaped like ``like``
    (the field as parsed from the authoritative ``scenario_toml``): a list of K points,
    stored flat (2K,), becomes K pairs again."""
    v = _py_value(value)
    if isinstance(like, bool) and isinstance(v, int):   # stored as int8 0/1
        return bool(v)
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


