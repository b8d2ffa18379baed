"""``nlp-isac export``: results and sweep files as CSV (and netCDF), for plotting elsewhere.

Files written into ``--out DIR`` (NaN is written as an empty field):

From results files (any number, of one scenario or several)
    ``designs.csv``                 one row per design: source file, scenario tag, scheme,
                                    method, status, objective, time, its per-slot file
    ``design_<scheme>_<method>.csv`` one row per slot: position, powers, SINRs, rates,
                                    beampattern gains and their thresholds (``_<i>``
                                    appended when several files hold that scheme/method)
    ``convergence.csv``             objective after each outer iteration, per design
    ``solver_history.csv``          every solver call's iterations, per design
                                    (`nlp_isac.core.history`)
    ``scenario.toml``               the scenario (several: ``scenario_<tag>.toml`` each)
    ``designs.nc``                  with ``--netcdf``: every design with its beams
From a sweep file
    ``sweep_runs.csv``              one row per (scheme, M, run): method, seed, positions of
                                    every node (``user_x_m``, ..., numbered ``target2_x_m``
                                    with several), rate, status, time, iterations, message
    ``sweep_summary.csv``           one row per (scheme, M): method, seed, n, mean, 95 %
                                    interval, std (empty interval and std for n < 2)
A design two files hold twice is told on stderr; both rows stay, told apart by ``source``.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nlp_isac.cli.commands import common
from nlp_isac.cli.commands.figures import load_inputs
from nlp_isac.core import covariance
from nlp_isac.core.errors import OutputWriteError
from nlp_isac.core.history import COLUMNS
from nlp_isac.core.result import Result
from nlp_isac.core.scenario import Scenario
from nlp_isac.io import h5, provenance
from nlp_isac.model.report import slot_report
from nlp_isac.study.analysis import summarize
from nlp_isac.study.data import SweepData


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``nlp-isac export``."""
    p.add_argument("--results", required=True, nargs="+", type=Path, metavar="FILE",
                   help="results file(s) and/or a sweep file (HDF5)")
    common.add_out(p, required=True, help="folder for the CSV files (created; required)",
                   aliases=("--csv",))
    p.add_argument("--netcdf", action="store_true",
                   help="also write designs.nc: every design with its beams (xarray, netCDF)")
    common.add_force_outputs(p)
    common.add_verbosity(p)


def _cell(v: Any) -> Any:
    if isinstance(v, float | np.floating):
        return "" if not math.isfinite(float(v)) else repr(float(v))
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_ | bool):
        return int(bool(v))
    return v


def write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
    """Write one CSV file (RFC 4180, LF line ends)."""
    try:
        with path.open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(header)
            for row in rows:
                w.writerow([_cell(v) for v in row])
    except OSError as exc:
        raise OutputWriteError(f"cannot write {path}: {exc.strerror}") from exc
    return path


def _numbered(template: str, count: int) -> list[str]:
    """Column names of a per-node quantity: the paper's name for one node, numbered from 1
    (as the HDF5 ``target``/``eavesdropper`` axes) for several."""
    return [template.format("")] if count == 1 else [template.format(i)
                                                     for i in range(1, count + 1)]


def design_rows(sc: Scenario, r: Result) -> tuple[list[str], list[list[Any]]]:
    """Per-slot table of one design (`nlp_isac.model.report.slot_report`).

    The paper's scenario gives the paper's 15 columns. With several targets or
    eavesdroppers the per-node columns are numbered (``beampattern_target2_w``,
    ``sinr_eavesdropper2``, ...), ``rate_eavesdropper_bps_hz`` is the worst eavesdropper's
    rate and ``worst_eavesdropper`` its number (1-based, as in the column names; 0-based
    in Python, `nlp_isac.model.report.SlotReport`); a scenario with any feature beyond the
    paper's also gets every target's and eavesdropper's scaled margin (the eavesdropper's
    the least over its error disk), and one with an energy budget ``energy_j``: the
    propulsion energy of the flight from slot n to n+1 (empty in the last slot).
    """
    rho = np.asarray(r.trajectory_m)
    rep = slot_report(sc, rho, r.b, r.A_s)
    T, J = sc.n_targets, sc.n_eavesdroppers
    extra = bool(sc.features)
    header = ["slot", "x_m", "y_m", "info_power_w", "sensing_power_w", "total_power_w",
              "sinr_user", *_numbered("sinr_eavesdropper{}", J), "rate_user_bps_hz"]
    header += _numbered("rate_eavesdropper{}_bps_hz", J) if J == 1 else [
        *_numbered("rate_eavesdropper{}_bps_hz", J), "rate_eavesdropper_bps_hz"]
    if extra:
        header.append("worst_eavesdropper")
    header.append("secrecy_rate_bps_hz")
    for t in range(T):
        header += [_numbered("beampattern_target{}_w", T)[t], _numbered("target{}_floor_w", T)[t]]
    for j in range(J):
        header += [_numbered("beampattern_eavesdropper{}_w", J)[j],
                   _numbered("eavesdropper{}_cap_w", J)[j]]
    if extra:
        header += _numbered("target{}_margin", T) + _numbered("eavesdropper{}_margin", J)
    budget = sc.energy_budget_j is not None
    if budget:
        header.append("energy_j")
    rows = []
    for n in range(sc.slots):
        row: list[Any] = [n + 1, rho[n, 0], rho[n, 1], rep.info_power_w[n],
                          rep.sensing_power_w[n], rep.total_power_w[n], rep.sinr_user[n],
                          *rep.sinr_eavesdroppers[:, n], rep.rate_user_bps_hz[n],
                          *rep.rate_eavesdroppers_bps_hz[:, n]]
        if J > 1:
            row.append(rep.rate_eavesdropper_bps_hz[n])
        if extra:
            row.append(int(rep.worst_eavesdropper[n]) + 1)
        row.append(rep.secrecy_rate_bps_hz[n])
        for t in range(T):
            row += [rep.beampattern_targets_w[t, n], rep.target_floors_w[t, n]]
        for j in range(J):
            row += [rep.beampattern_eavesdroppers_w[j, n], rep.eavesdropper_caps_w[j, n]]
        if extra:
            row += [*rep.target_margins[:, n], *rep.eavesdropper_margins[:, n]]
        if budget:
            row.append(rep.energy_j[n] if n < sc.slots - 1 else float("nan"))
        rows.append(row)
    return header, rows


@dataclass(frozen=True)
class Entry:
    """One design of one results file, as exported: where it came from and its CSV file."""

    source: Path
    scenario: Scenario
    #: the scenario's tag: the first 8 hex digits of the sha256 of its TOML (`scenario_tag`)
    tag: str
    scheme: str
    method: str
    result: Result
    #: name of its per-slot CSV file
    file: str


def scenario_tag(sc: Scenario) -> str:
    """A short name of a scenario that depends on its content only (8 hex digits)."""
    return hashlib.sha256(sc.to_toml().encode("utf-8")).hexdigest()[:8]


def entries(files: Sequence[tuple[Path, Scenario, dict[tuple[str, str], Result]]]
            ) -> list[Entry]:
    """The designs of the results files, in file and then (scheme, method) order.

    A (scheme, method) held by one file only keeps the file name ``design_<scheme>_<method>
    .csv``; one held by several gets the 1-based position of its file on the command line
    appended (``design_proposed_ao_2.csv``).
    """
    count: dict[tuple[str, str], int] = {}
    for _, _, res in files:
        for key in res:
            count[key] = count.get(key, 0) + 1
    out = []
    for i, (path, sc, res) in enumerate(files, start=1):
        tag = scenario_tag(sc)
        for s, m in sorted(res):
            suffix = f"_{i}" if count[(s, m)] > 1 else ""
            out.append(Entry(path, sc, tag, s, m, res[(s, m)], f"design_{s}_{m}{suffix}.csv"))
    return out


def same_design(a: Result, b: Result) -> bool:
    """Bit for bit the same trajectory, beams and sensing covariance."""
    return covariance.same_covariance(a.A_s, b.A_s) and all(
        np.array_equal(np.asarray(x), np.asarray(y))
        for x, y in ((a.trajectory_m, b.trajectory_m), (a.b, b.b)))


def tell_duplicates(items: Sequence[Entry]) -> None:
    """Say on stderr which designs two files hold twice, and which (scenario, scheme,
    method) two files hold with different designs: every row stays, tagged by its source."""
    first: dict[tuple[str, str, str], Entry] = {}
    for e in items:
        key = (e.tag, e.scheme, e.method)
        if key not in first:
            first[key] = e
            continue
        seen = first[key]
        what = ("the same design as" if same_design(seen.result, e.result)
                else "a different design from the one")
        common.log.warning("nlp-isac: note: %s/%s in %s is %s in %s (both rows kept, told "
                           "apart by the source column)", e.scheme, e.method, e.source, what,
                           seen.source)


def export_results(out: Path, items: Sequence[Entry]) -> list[Path]:
    """Write the CSV files of results files' designs; return their paths.

    Every row of ``designs.csv`` and ``convergence.csv`` names its source file and its
    scenario's tag; with one scenario it is written to ``scenario.toml``, with several to
    ``scenario_<tag>.toml`` each.
    """
    written = [write_csv(
        out / "designs.csv",
        ["source", "scenario", "scheme", "method", "status", "verified",
         "avg_secrecy_rate_bps_hz", "solve_time_s", "iterations", "message", "design_file"],
        ([str(e.source), e.tag, e.scheme, e.method, str(e.result.status), e.result.verified,
          e.result.objective, e.result.solve_time_s, e.result.iterations, e.result.message,
          e.file] for e in items))]
    for e in items:
        header, rows = design_rows(e.scenario, e.result)
        written.append(write_csv(out / e.file, header, rows))
    written.append(write_csv(
        out / "convergence.csv",
        ["source", "scenario", "scheme", "method", "iteration", "avg_secrecy_rate_bps_hz"],
        ([str(e.source), e.tag, e.scheme, e.method, i, float(v)] for e in items
         for i, v in enumerate(np.asarray(e.result.objective_history)))))
    written.append(write_csv(
        out / "solver_history.csv", ["source", "scenario", "scheme", "method", *COLUMNS],
        ([str(e.source), e.tag, e.scheme, e.method, *row] for e in items
         for row in zip(*e.result.solver_history.columns().values(), strict=True))))
    scenarios = {e.tag: e.scenario for e in items}
    for tag, sc in scenarios.items():
        path = out / ("scenario.toml" if len(scenarios) == 1 else f"scenario_{tag}.toml")
        try:
            path.write_text(sc.to_toml(), encoding="utf-8")
        except OSError as exc:
            raise OutputWriteError(f"cannot write {path}: {exc.strerror}") from exc
        written.append(path)
    return written


def export_netcdf(out: Path, items: Sequence[Entry]) -> Path:
    """Write ``designs.nc``: every design along a ``design`` dimension, with its trajectory,
    beams and sensing covariance (a factored design's factor ``A_s_factor`` along
    ``sensing_rank``; real and imaginary parts apart: netCDF has no complex type) padded
    with NaN to the largest N, K and M, and per design its source, scenario tag, scheme,
    method, status, verification and objective."""
    import xarray as xr  # deferred: xarray takes a second to import

    sets = []
    for i, e in enumerate(items):
        ds = e.result.to_xarray()   # the solver history goes to solver_history.csv
        ds = ds.drop_vars([v for v in ds.data_vars if str(v).startswith("solver_")])
        ds = ds.drop_dims([d for d in ("history_row",) if d in ds.dims])
        for name in (v for v in ("b", "A_s", "A_s_factor") if v in ds):   # factored: V
            units = ds[name].attrs.get("units", "")
            ds[f"{name}_real"] = ds[name].real.assign_attrs(units=units)
            ds[f"{name}_imag"] = ds[name].imag.assign_attrs(units=units)
            ds = ds.drop_vars(name)
        ds = ds.assign_coords({d: np.arange(ds.sizes[d]) for d in
                               ("antenna", "antenna_col", "sensing_rank", "iteration")
                               if d in ds.dims})
        ds.attrs = {}
        per = {"source": str(e.source), "scenario": e.tag, "scheme": e.scheme,
               "method": e.method, "status": str(e.result.status),
               "verified": np.int8(e.result.verified),
               "objective_bps_hz": float(e.result.objective)}
        sets.append(ds.expand_dims(design=[i]).assign_coords(
            {k: ("design", [v]) for k, v in per.items()}))
    combined = xr.concat(sets, dim="design", join="outer", fill_value=np.nan,
                         coords="different", compat="equals")
    combined["objective_bps_hz"].attrs["units"] = "bps/Hz"
    combined.attrs["title"] = "nlp_isac designs exported by nlp-isac export"
    provenance.to_attrs(combined.attrs)   # versions and commit, as in the results files
    path = out / "designs.nc"
    try:
        combined.to_netcdf(path, engine="h5netcdf")
    except OSError as exc:
        raise OutputWriteError(f"cannot write {path}: {exc}") from exc
    return path


def export_sweep(out: Path, data: SweepData) -> list[Path]:
    """Write the CSV files of a sweep; return their paths."""
    cfg = data.config
    pos = data.positions_m
    names = h5.node_names(cfg.roles)

    users = data.user_rates[0] if cfg.users > 1 else None   # (S, K, R, users)

    def run_rows() -> Iterable[list[Any]]:
        for s, name in enumerate(cfg.schemes):
            for k, m in enumerate(cfg.antennas):
                for r in range(cfg.runs):
                    yield [cfg.method, cfg.seed, name, m, r, *pos[r].ravel().tolist(),
                           data.rate_bps_hz[s, k, r], data.status[s, k, r],
                           data.solve_time_s[s, k, r], data.iterations[s, k, r],
                           data.message[s, k, r],
                           *([] if users is None else users[s, k, r].tolist())]

    # method and seed on every row: a CSV can be traced back to its sweep; with several
    # users, each user's rate last
    header = ["method", "seed", "scheme", "antennas", "run",
              *(f"{name}_{xy}_m" for name in names for xy in "xy"),
              "avg_secrecy_rate_bps_hz", "status", "solve_time_s", "iterations", "message",
              *(f"user{u + 1}_secrecy_rate_bps_hz" for u in range(cfg.users)
                if users is not None)]
    written = [write_csv(out / "sweep_runs.csv", header, run_rows())]
    summ = summarize(data)
    rows = []
    for s, name in enumerate(cfg.schemes):
        for k, m in enumerate(cfg.antennas):
            mean, half = summ["mean"][s, k], summ["half_width"][s, k]
            rows.append([cfg.method, cfg.seed, name, m, int(summ["n"][s, k]), mean,
                         mean - half, mean + half, summ["std"][s, k]])
    written.append(write_csv(out / "sweep_summary.csv",
                             ["method", "seed", "scheme", "antennas", "n", "mean_bps_hz",
                              "ci95_low_bps_hz", "ci95_high_bps_hz", "std_bps_hz"], rows))
    return written


def run(args: argparse.Namespace) -> int:
    """Entry point of ``nlp-isac export``."""
    out = common.require_out(args, "give the folder for the CSV files")
    inputs = load_inputs(list(args.results), one_scenario=False)
    items = entries(inputs.files)
    tell_duplicates(items)
    written: list[Path] = []
    with common.staged_output(out, inputs=args.results, force=args.force) as stage:
        if items:
            written += export_results(stage, items)
            if args.netcdf:
                written.append(export_netcdf(stage, items))
        if inputs.sweep is not None:
            written += export_sweep(stage, inputs.sweep)
    for path in written:
        print(out / path.name)
    return 1 if inputs.failed_on_reading else 0
