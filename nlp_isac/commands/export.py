"""``nlp-isac export``: results and sweep files as CSV, for plotting elsewhere.

Files written into ``--out DIR`` (NaN is written as an empty field):

From a results file
    ``designs.csv``                 one row per (scheme, method): status, objective, time
    ``design_<scheme>_<method>.csv`` one row per slot: position, powers, SINRs, rates,
                                    beampattern gains and their thresholds
    ``convergence.csv``             objective after each outer iteration
    ``scenario.toml``               the scenario
From a sweep file
    ``sweep_runs.csv``              one row per (scheme, M, run): method, seed, positions,
                                    rate, status, time, iterations, message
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

from nlp_isac import model, storage
from nlp_isac.analysis import summarize
from nlp_isac.commands import common
from nlp_isac.commands.figures import load_inputs
from nlp_isac.errors import OutputWriteError
from nlp_isac.result import Result
from nlp_isac.scenario import Scenario

HELP = "export results and sweep files to CSV"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``nlp-isac export``."""
    p.add_argument("--results", required=True, nargs="+", type=Path, metavar="FILE",
                   help="results file(s) and/or a sweep file (HDF5)")
    common.add_out(p, required=True, help="folder for the CSV files (created; required)",
                   aliases=("--csv",))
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


def design_rows(sc: Scenario, r: Result) -> tuple[list[str], list[list[Any]]]:
    """Per-slot table of one design."""
    rho, b, A = np.asarray(r.trajectory_m), np.asarray(r.b), np.asarray(r.A_s)
    lk = model.links(sc, rho)
    info = np.sum(np.abs(b) ** 2, axis=-1)
    sens = np.real(np.trace(A, axis1=-2, axis2=-1))
    g_u, g_e = model.sinr(lk.h_u, b, A), model.sinr(lk.h_e, b, A)
    r_u, r_e = np.log2(1 + g_u), np.log2(1 + g_e)
    z_t, z_e = model.beampattern(lk.phi_t, b, A), model.beampattern(lk.phi_e, b, A)
    header = ["slot", "x_m", "y_m", "info_power_w", "sensing_power_w", "total_power_w",
              "sinr_user", "sinr_eavesdropper", "rate_user_bps_hz",
              "rate_eavesdropper_bps_hz", "secrecy_rate_bps_hz", "beampattern_target_w",
              "target_floor_w", "beampattern_eavesdropper_w", "eavesdropper_cap_w"]
    floor, cap = model.target_threshold_w(sc, lk.d_t), model.eavesdropper_threshold_w(sc,
                                                                                       lk.d_e)
    rows = [[n + 1, rho[n, 0], rho[n, 1], info[n], sens[n], info[n] + sens[n], g_u[n], g_e[n],
             r_u[n], r_e[n], max(r_u[n] - r_e[n], 0.0), z_t[n], floor[n], z_e[n], cap[n]]
            for n in range(sc.slots)]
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


def export_sweep(out: Path, data: storage.SweepData) -> list[Path]:
    """Write the CSV files of a sweep; return their paths."""
    cfg = data.config
    pos = data.positions_m

    def run_rows() -> Iterable[list[Any]]:
        for s, name in enumerate(cfg.schemes):
            for k, m in enumerate(cfg.antennas):
                for r in range(cfg.runs):
                    yield [cfg.method, cfg.seed, name, m, r, *pos[r].ravel().tolist(),
                           data.rate_bps_hz[s, k, r], data.status[s, k, r],
                           data.solve_time_s[s, k, r], data.iterations[s, k, r],
                           data.message[s, k, r]]

    # method and seed on every row: a CSV can be traced back to its sweep
    header = ["method", "seed", "scheme", "antennas", "run", "user_x_m", "user_y_m",
              "target_x_m", "target_y_m", "eavesdropper_x_m", "eavesdropper_y_m",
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
    with common.staged_output(out) as stage:   # nothing partial on failure
        if inputs.scenario is not None:
            written += export_results(stage, inputs.scenario, inputs.results)
        if inputs.sweep is not None:
            written += export_sweep(stage, inputs.sweep)
    for path in written:
        print(out / path.name)
    return 1 if inputs.failed_on_reading else 0
