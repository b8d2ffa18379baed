"""The sweep file (format ``"nlp_isac-sweep"``, version 3): a `SweepData` on disk.

`write_sweep` stores a sweep's settings (`SweepConfig`: seed, method, runs, options, base
scenario, region) and its outcomes per (scheme, M, run) atomically
(`nlp_isac.io.h5.atomic_h5`); `read_sweep` reads them back and checks the layout, the shapes
and the values (statuses from the vocabulary, a rate only where a solve verified).
`check_same_sweep` refuses to resume a file that holds other settings, naming the
differences.

Only the sweep driver (`nlp_isac.study.sweep.run_sweep`) writes the file: it rewrites the
whole file after every finished instance, under `nlp_isac.io.lock.sweep_lock`, so a kill
loses at most the instances in flight (why a rewrite and not an append:
docs/design/files.md). Versions 2 (no ``role``: the paper's user, target and eavesdropper)
and 1 (also ``schemes`` instead of the ``scheme`` axis, no axes, ``region_m`` (2, 2)) are
still read. The full layout: docs/formats.md.

This module sits with the data model in the study layer, because the format reads and
writes it; the HDF5 plumbing it uses is `nlp_isac.io.h5`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from nlp_isac.core.errors import ResultsFileError, ScenarioError, echo
from nlp_isac.core.result import Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.io import h5, provenance
from nlp_isac.study.data import (
    ERROR,
    INFEASIBLE_INPUT,
    NOT_RUN,
    SWEEP_STATUSES,
    SweepConfig,
    SweepData,
)

__all__ = ["SWEEP_FORMAT", "SWEEP_FORMAT_VERSION", "check_same_sweep", "read_sweep",
           "write_sweep"]

#: Root ``format`` attribute of a sweep file.
SWEEP_FORMAT = "nlp_isac-sweep"
#: Root ``format_version`` attribute of the sweep files written by this module (2: as
#: `FORMAT_VERSION` 2; ``schemes`` became the ``scheme`` axis, ``region_m`` a flat (4,);
#: 3: one ``node`` row per ground node with its ``role``, for several targets and
#: eavesdroppers).
SWEEP_FORMAT_VERSION = 3
#: Sweep format versions `read_sweep` reads.
SWEEP_READABLE_VERSIONS = (1, 2, 3)


def write_sweep(path: str | os.PathLike[str], data: SweepData) -> Path:
    """Write a sweep file atomically (see the module docstring for the layout).

    Raises
    ------
    ResultsFileError
        If the file cannot be written.
    """
    target = Path(path)
    cfg = data.config
    data.modified_utc = h5.utc_now()
    written = provenance.provenance()
    with h5.atomic_h5(target) as f:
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
        names = np.asarray(h5.node_names(cfg.roles), dtype=object)
        sc = {"scheme": h5.axis(g, "scheme", np.asarray(cfg.schemes, dtype=object), "1",
                                "scheme"),
              "antennas": h5.axis(g, "antennas", np.asarray(cfg.antennas, dtype=np.int64),
                                  "1", "number M of antennas"),
              "run": h5.axis(g, "run", np.arange(cfg.runs, dtype=np.int64), "1",
                             "Monte Carlo run (node placement)"),
              "node": h5.axis(g, "node", names, "1", "ground node"),
              "xy": h5.axis(g, "xy", np.array(["x", "y"], dtype=object), "1",
                            "horizontal coordinate")}
        per_run = ("scheme", "antennas", "run")
        h5.variable(g, "role", np.asarray(cfg.roles, dtype=object), ("node",), "1",
                  "role of the ground node: user, target or eavesdropper", sc, dtype=h5.STR)
        h5.variable(g, "positions_m", np.asarray(data.positions_m, dtype=np.float64),
                  ("run", "node", "xy"), "m", "horizontal position of a ground node "
                  "(eavesdroppers: estimated)", sc)
        h5.variable(g, "avg_secrecy_rate_bps_hz", np.asarray(data.rate_bps_hz, dtype=np.float64),
                  per_run, "bit/s/Hz", "verified average secrecy rate (NaN: not run or not "
                  "verified)", sc)
        h5.variable(g, "status", data.status.astype(object), per_run, "1",
                  "status: not_run, infeasible_input, error or the solver's", sc, dtype=h5.STR)
        h5.variable(g, "solve_time_s", np.asarray(data.solve_time_s, dtype=np.float64), per_run,
                  "s", "solve time of the scheme (NaN: not run)", sc)
        h5.variable(g, "iterations", np.asarray(data.iterations, dtype=np.int64), per_run, "1",
                  "outer iterations (-1: not run)", sc)
        h5.variable(g, "message", data.message.astype(object), per_run, "1",
                  "why a run failed or was infeasible, or how it stopped short of "
                  "converging", sc, dtype=h5.STR)
        h5.variable(g, "instance_time_s", np.asarray(data.instance_time_s, dtype=np.float64),
                  ("antennas", "run"), "s", "wall time of the whole instance on its worker "
                  "(NaN: not run)", sc)
        h5.variable(g, "row_sha256", data.row_digests(), ("antennas", "run"), "1",
                  "sha256 of the instance's inputs and values (checked on reading)", sc,
                  dtype=h5.STR)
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
    with h5.open_h5(p, SWEEP_FORMAT, supported_versions=SWEEP_READABLE_VERSIONS) as f:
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

    def ds(name: str, ndim: int, shape: tuple[int, ...] | None = None) -> np.ndarray:
        # the declared shape is checked before anything is read (bounded allocation)
        return h5.read_dataset(p, g, name, ndim=ndim, shape=shape)

    antennas = ds("antennas", 1)
    schemes = tuple(h5.attr_str(s) for s in ds("scheme" if "scheme" in g else "schemes", 1))
    roles = ([h5.attr_str(r) for r in ds("role", 1)] if h5.format_version(f) >= 3
             else list(h5.PAPER_ROLES))
    T, J = h5.check_roles(f"{p}: /sweep/role", roles)
    try:
        base = Scenario.from_toml_text(h5.attr_str(g.attrs["base_scenario_toml"]),
                                       source=f"{p}:/sweep/base_scenario_toml")
        options = json.loads(h5.attr_str(g.attrs["options_json"]))
        cfg = SweepConfig(antennas=tuple(int(m) for m in antennas), runs=int(g.attrs["runs"]),
                          seed=int(g.attrs["seed"]), schemes=schemes,
                          method=h5.attr_str(g.attrs["method"]), base=base, options=options,
                          region_m=np.asarray(g.attrs["region_m"], dtype=float)
                          .reshape(2, 2).tolist(), targets=T, eavesdroppers=J)
    except (ScenarioError, json.JSONDecodeError) as exc:
        raise ResultsFileError(f"{p}: invalid sweep settings ({exc})") from exc
    S, K, R = cfg.shape
    cube = (S, K, R)
    data = SweepData(
        config=cfg,
        positions_m=ds("positions_m", 3, (R, 1 + T + J, 2)).astype(float),
        rate_bps_hz=ds("avg_secrecy_rate_bps_hz", 3, cube).astype(float),
        status=np.vectorize(h5.attr_str, otypes=[object])(ds("status", 3, cube)),
        solve_time_s=ds("solve_time_s", 3, cube).astype(float),
        iterations=ds("iterations", 3, cube).astype(np.int64),
        message=np.vectorize(h5.attr_str, otypes=[object])(ds("message", 3, cube)),
        instance_time_s=ds("instance_time_s", 2, (K, R)).astype(float),
        created_utc=h5.attr_str(f.attrs.get("created_utc", "")),
        modified_utc=h5.attr_str(f.attrs.get("modified_utc", "")),
        nlp_isac_version=h5.attr_str(g.attrs.get("nlp_isac_version",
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
    if "row_sha256" in g:  # written since the digests were added (older files: values only)
        _check_digests(p, data, ds("row_sha256", 2))
    return data



def _check_digests(p: Path, data: SweepData, stored: np.ndarray) -> None:
    """Every row's `SweepData.row_digest` equals the stored one (else the row was edited)."""
    K, R = data.instance_time_s.shape
    if stored.shape != (K, R):
        raise ResultsFileError(f"{p}: /sweep/row_sha256 has shape {stored.shape}, expected "
                               f"{(K, R)} (antennas x runs)")
    for k in range(K):
        for r in range(R):
            if h5.attr_str(stored[k, r]) != data.row_digest(k, r):
                raise ResultsFileError(
                    f"{p}: the row M = {data.config.antennas[k]}, run {r} does not match its "
                    "digest (/sweep/row_sha256): a value or an input of it was edited; rerun "
                    "that instance or the sweep")


def _check_config(p: Path, data: SweepData) -> None:
    """Schemes of `SCHEMES` once each, antennas >= 1 once each, positions finite and in the
    sweep's region."""
    cfg = data.config
    for scheme in cfg.schemes:
        if scheme not in SCHEMES:
            raise ResultsFileError(f"{p}: /sweep/scheme holds unknown scheme {echo(scheme, 30)}")
    if len(set(cfg.schemes)) != len(cfg.schemes):
        raise ResultsFileError(f"{p}: /sweep/scheme repeats a scheme")
    if len(set(cfg.antennas)) != len(cfg.antennas) or min(cfg.antennas, default=1) < 1:
        raise ResultsFileError(f"{p}: /sweep/antennas repeats an M or holds one below 1")
    pos = data.positions_m
    (x0, x1), (y0, y1) = cfg.region_m
    if not np.all(np.isfinite(pos)):
        raise ResultsFileError(f"{p}: /sweep/positions_m holds non-finite positions")
    if (np.any(pos[..., 0] < x0) or np.any(pos[..., 0] > x1) or np.any(pos[..., 1] < y0)
            or np.any(pos[..., 1] > y1)):
        raise ResultsFileError(f"{p}: /sweep/positions_m holds positions outside the region "
                               f"{cfg.region_m} m")


def _check_times(p: Path, data: SweepData, solved: np.ndarray) -> None:
    """Times NaN (not run) or finite and >= 0, finite where a design verified; iterations
    >= -1."""
    for name, t in (("solve_time_s", data.solve_time_s),
                    ("instance_time_s", data.instance_time_s)):
        if np.any(np.isinf(t)) or np.any(t[np.isfinite(t)] < 0.0):
            raise ResultsFileError(f"{p}: /sweep/{name} holds negative or infinite times")
    if np.any(solved & ~np.isfinite(data.solve_time_s)):
        raise ResultsFileError(f"{p}: /sweep/solve_time_s is NaN for a verified run")
    if np.any(data.iterations < -1):
        raise ResultsFileError(f"{p}: /sweep/iterations holds values below -1")


def _check_sweep_values(p: Path, data: SweepData) -> None:
    """Statuses from the vocabulary; a rate (finite, >= 0) exactly where a solve verified
    (any solver status but ``failed``), NaN else; times and the config (`_check_config`,
    `_check_times`)."""
    _check_config(p, data)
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
    if np.any(~finite & ~no_solve):
        raise ResultsFileError(f"{p}: /sweep/avg_secrecy_rate_bps_hz is NaN for a run whose "
                               "status says it verified")
    _check_times(p, data, ~no_solve)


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
        diffs.append("base scenario: " + h5.scenario_diff(a.base, want.base,
                                                                ("file has", "asked")))
    if not diffs and not np.array_equal(have.positions_m, positions):
        diffs.append("node positions differ (drawn by another numpy version?)")
    if diffs:
        raise ResultsFileError(
            f"{p} holds a different sweep ({'; '.join(diffs)}); use another --out or delete "
            "the file to start over")



def _show(value: Any) -> str:
    if isinstance(value, tuple):
        return ",".join(str(v) for v in value) if value and not isinstance(
            value[0], tuple) else str(value)
    return repr(value)
