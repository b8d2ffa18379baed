"""``nlp-isac export``: results and sweep files as CSV, for plotting elsewhere.

Files written into ``--out DIR`` (NaN is written as an empty field):

From a results file
    ``designs.csv``                 one row per (scheme, method): status, objective, time
    ``design_<scheme>_<method>.csv`` one row per slot: position, powers, SINRs, rates,
                                    beampattern gains and their thresholds
    ``convergence.csv``             objective after each outer iteration
    ``scenario.toml``               the scenario
From a sweep file
    ``sweep_runs.csv``              one row per (scheme, M, run): method, seed, positions of
                                    every node (``user_x_m``, ..., numbered ``target2_x_m``
                                    with several), rate, status, time, iterations, message
    ``sweep_summary.csv``           one row per (scheme, M): method, seed, n, mean, 95 %
                                    interval, std (empty interval and std for n < 2)
"""

from __future__ import annotations

import argparse
import csv
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from nlp_isac.cli.commands import common
from nlp_isac.cli.commands.figures import load_inputs
from nlp_isac.core.errors import OutputWriteError
from nlp_isac.core.result import Result
from nlp_isac.core.scenario import Scenario
from nlp_isac.io import h5
from nlp_isac.model.report import slot_report
from nlp_isac.study.analysis import summarize
from nlp_isac.study.data import SweepData


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``nlp-isac export``."""
    p.add_argument("--results", required=True, nargs="+", type=Path, metavar="FILE",
                   help="results file(s) and/or a sweep file (HDF5)")
    common.add_out(p, required=True, help="folder for the CSV files (created; required)",
                   aliases=("--csv",))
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
    rate and ``worst_eavesdropper`` its number; a scenario with any feature beyond the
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


def export_results(out: Path, sc: Scenario, results: dict[tuple[str, str], Result]
                   ) -> list[Path]:
    """Write the CSV files of a results file; return their paths."""
    written = []
    keys = sorted(results)
    written.append(write_csv(
        out / "designs.csv",
        ["scheme", "method", "status", "verified", "avg_secrecy_rate_bps_hz", "solve_time_s",
         "iterations", "message"],
        ([s, m, str(results[(s, m)].status), results[(s, m)].verified,
          results[(s, m)].objective, results[(s, m)].solve_time_s,
          results[(s, m)].iterations, results[(s, m)].message] for s, m in keys)))
    for s, m in keys:
        header, rows = design_rows(sc, results[(s, m)])
        written.append(write_csv(out / f"design_{s}_{m}.csv", header, rows))
    written.append(write_csv(
        out / "convergence.csv", ["scheme", "method", "iteration", "avg_secrecy_rate_bps_hz"],
        ([s, m, i, float(v)] for s, m in keys
         for i, v in enumerate(np.asarray(results[(s, m)].objective_history)))))
    path = out / "scenario.toml"
    try:
        path.write_text(sc.to_toml(), encoding="utf-8")
    except OSError as exc:
        raise OutputWriteError(f"cannot write {path}: {exc.strerror}") from exc
    written.append(path)
    return written


def export_sweep(out: Path, data: SweepData) -> list[Path]:
    """Write the CSV files of a sweep; return their paths."""
    cfg = data.config
    pos = data.positions_m
    names = h5.node_names(cfg.roles)

    def run_rows() -> Iterable[list[Any]]:
        for s, name in enumerate(cfg.schemes):
            for k, m in enumerate(cfg.antennas):
                for r in range(cfg.runs):
                    yield [cfg.method, cfg.seed, name, m, r, *pos[r].ravel().tolist(),
                           data.rate_bps_hz[s, k, r], data.status[s, k, r],
                           data.solve_time_s[s, k, r], data.iterations[s, k, r],
                           data.message[s, k, r]]

    # method and seed on every row: a CSV can be traced back to its sweep
    header = ["method", "seed", "scheme", "antennas", "run",
              *(f"{name}_{xy}_m" for name in names for xy in "xy"),
              "avg_secrecy_rate_bps_hz", "status", "solve_time_s", "iterations", "message"]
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
    inputs = load_inputs(list(args.results))
    written: list[Path] = []
    with common.staged_output(out, inputs=args.results, force=args.force) as stage:
        if inputs.scenario is not None:
            written += export_results(stage, inputs.scenario, inputs.results)
        if inputs.sweep is not None:
            written += export_sweep(stage, inputs.sweep)
    for path in written:
        print(out / path.name)
    return 1 if inputs.failed_on_reading else 0
