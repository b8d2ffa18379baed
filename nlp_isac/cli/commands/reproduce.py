"""``nlp-isac reproduce``: the paper's scenario, every figure and the Monte Carlo sweep.

Writes into ``--out DIR``::

    paper.h5                 the schemes (default all four) on the paper's scenario
    sweep.h5                 the sweep (sweep_quick.h5 with --quick)
    figures/*.png, *.pdf     every figure
    csv/                     CSV export of both files
    report.md                the checks of the paper's claims, the measured timings and
                             the versions and git commit (`nlp_isac.io.provenance`)

Every step is resumable: an existing ``paper.h5`` with the same scenario, method and every
scheme verified is reused, and the sweep resumes where it stopped. With ``--quick`` the sweep
is M = 4, 6 with 5 runs (a few minutes, for CI). Exit status 1 when a design fails
verification or a check fails.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from nlp_isac.cli.commands import common
from nlp_isac.cli.commands import export as export_cmd
from nlp_isac.cli.commands import figures as figures_cmd
from nlp_isac.cli.commands import sweep as sweep_cmd
from nlp_isac.core import covariance
from nlp_isac.core.errors import ResultsFileError
from nlp_isac.core.result import Result
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES, own_schemes
from nlp_isac.io import files, h5, provenance, results_file
from nlp_isac.methods.api import solve_schemes
from nlp_isac.model import secrecy
from nlp_isac.model.report import slot_report
from nlp_isac.study.analysis import Check, floor_checks, summarize, timing_table
from nlp_isac.study.data import ERROR, PAPER_ANTENNAS, SweepData

#: Sweep of --quick: antenna numbers and runs.
QUICK_ANTENNAS = (4, 6)
QUICK_RUNS = 5


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``nlp-isac reproduce``."""
    common.add_out(p, required=True,
                   help="output folder (created; an earlier run in it is resumed)")
    p.add_argument("--quick", action="store_true",
                   help=f"small sweep (M = {', '.join(map(str, QUICK_ANTENNAS))}, "
                   f"{QUICK_RUNS} runs) that finishes in a few minutes")
    p.add_argument("--seed", type=int, default=1, help="seed of the sweep (default 1)")
    p.add_argument("--runs", type=int, default=None,
                   help=f"Monte Carlo runs (default 100, {QUICK_RUNS} with --quick)")
    p.add_argument("--antennas", default=None, metavar="LIST",
                   help="antenna numbers of the sweep (default 4,6,...,18; 4,6 with --quick)")
    p.add_argument("--slot", type=int, default=10, help="slot of the beampattern figure")
    common.add_force_outputs(p)
    sweep_cmd.add_execution_arguments(p)


# --------------------------------------------------------------------------- paper scenario
def paper_results(path: Path, sc: Scenario, names: tuple[str, ...], method: str,
                  options: dict[str, Any], log: Any) -> dict[tuple[str, str], Result]:
    """Solve (or reuse from ``path``) the schemes ``names`` on ``sc``; return the results."""
    if path.exists():
        try:
            stored_sc, read = results_file.read_results(path)
        except ResultsFileError as exc:
            if "lock is held" in str(exc):  # a writer has it open: the file may be good
                raise
            raise ResultsFileError(f"{exc}; delete it or use another --out") from None
        stored = results_file.reverify(stored_sc, read)  # no stored flag or number trusted
        keys = [(s, method) for s in names]
        tampered = [k for k in keys if k in read and read[k].verified and not stored[k].verified]
        for k in tampered:
            log(f"reproduce: {k[0]}/{k[1]} in {path} fails the verifier on reading "
                f"({stored[k].message[:200]}); solving it again")
        if stored_sc == sc and all(k in stored and stored[k].verified for k in keys):
            log(f"reproduce: reusing {path} (all schemes verified again on reading)")
            return stored
    log(f"reproduce: solving the paper scenario, {len(names)} schemes, method {method}")
    t0 = time.perf_counter()
    res = solve_schemes(sc, list(names), method, options=options)
    log(f"reproduce: solved in {time.perf_counter() - t0:.1f} s: " + ", ".join(
        f"{s} {r.objective:.3f} ({r.status})" for s, r in res.items()))
    results_file.write_results(path, sc, res, mode="a" if path.exists() else "w")
    stored_sc, stored = results_file.read_results(path)
    return results_file.reverify(stored_sc, stored)


def paper_checks(sc: Scenario, results: dict[tuple[str, str], Result], method: str,
                 slot: int) -> list[Check]:
    """The qualitative claims of the paper's figures on its scenario."""
    from nlp_isac.report import plots  # deferred: matplotlib, which --help does not load

    checks = []
    res = {s: results[(s, method)] for s in SCHEMES if (s, method) in results}
    unverified = [s for s, r in res.items() if not r.verified]
    checks.append(Check("every design verified", not unverified,
                              ", ".join(f"{s} {r.objective:.3f} bps/Hz ({r.status})"
                                        for s, r in res.items())))
    straight = secrecy.straight_trajectory(sc)
    names = h5.node_names(sc.roles)
    roles = np.asarray(sc.roles)
    for name in (s for s in plots.DESIGN_SCHEMES if s in res):
        rho = np.asarray(res[name].trajectory_m)
        # (K, N) horizontal distances to every node, of the design and of the straight line
        d = np.linalg.norm(rho[None] - sc.nodes_m[:, None], axis=-1)
        d0 = np.linalg.norm(straight[None] - sc.nodes_m[:, None], axis=-1)
        dev = float(np.max(np.abs(np.linalg.norm(rho - straight, axis=1))))
        near = roles != "eavesdropper"
        toward = bool(np.all(d[near].min(axis=1) < d0[near].min(axis=1)))
        away = bool(np.all(d[~near].mean(axis=1) > d0[~near].mean(axis=1)))
        closest = ", ".join(f"{names[k]} {d[k].min():.1f} m (straight {d0[k].min():.1f})"
                            for k in np.flatnonzero(near))
        mean = ", ".join(f"{names[k]} {d[k].mean():.1f} m (straight {d0[k].mean():.1f})"
                         for k in np.flatnonzero(~near))
        if sc.roles == h5.PAPER_ROLES:
            title = f"{name}: arc toward user and target, away from the eavesdropper"
        else:
            title = f"{name}: arc toward user and targets, away from the eavesdroppers"
        checks.append(Check(
            title, toward and away and dev > sc.v_step_m,
            f"largest deviation from the straight line {dev:.1f} m; closest approach to "
            f"{closest}; mean distance to {mean}"))
    for own in (s for s in own_schemes() if s in res):  # proposed
        r = res[own]
        sens = covariance.sensing_power_w(r.A_s)
        N = sc.slots
        mid = sens[N // 4: N - N // 4]
        checks.append(Check(
            f"{own}: sensing power near zero in the middle slots",
            float(mid.max()) <= 0.05 * sc.p_max_w,
            f"max tr(A_s) over slots {N // 4 + 1}..{N - N // 4} is {mid.max():.3g} W; slot 2 "
            f"{sens[1]:.3g} W, slot {N} {sens[-1]:.3g} W (paper: ~0.15, ~0, ~0.2 W)"))
        n = plots.check_slot(sc, slot)
        rho = np.asarray(r.trajectory_m)
        ext = plots.ground_extent(sc, [rho])
        xs, ys = np.linspace(ext[0], ext[1], 121), np.linspace(ext[2], ext[3], 121)
        gmap = secrecy.beampattern_map(sc, rho[n], np.asarray(r.b)[n],
                                     covariance.dense_slots(r.A_s, n), xs, ys)
        rep = slot_report(sc, rho[n:n + 1], np.asarray(r.b)[n:n + 1],
                          covariance.dense_slots(r.A_s, slice(n, n + 1)))
        j = int(np.argmax(rep.beampattern_eavesdroppers_w[:, 0]))  # the most illuminated
        z_e = float(rep.beampattern_eavesdroppers_w[j, 0])
        g_u = float(rep.sinr_user[0])
        g_e = float(rep.sinr_eavesdroppers[j, 0])
        one = sc.n_eavesdroppers == 1
        who = "eavesdropper" if one else f"eavesdropper {j + 1} (the most illuminated)"
        checks.append(Check(
            f"{own}: {'eavesdropper' if one else 'every eavesdropper'} in the low-gain "
            f"region at slot {slot}",
            z_e <= 0.1 * float(gmap.max()),
            f"gain at {who} {z_e:.3g} W = {z_e / gmap.max():.1%} of the map's maximum "
            f"{gmap.max():.3g} W; SINR user {g_u:.3g}, {who} {g_e:.3g} (paper: ~17.5, "
            "~0.027)"))
    return checks


# --------------------------------------------------------------------------- report
def write_report(path: Path, checks: list[Check], data: SweepData,
                 timing: dict[str, Any], wall: dict[str, float]) -> None:
    """Write ``report.md``: checks, sweep means, timings and the versions."""
    lines = ["# nlp-isac reproduce report", ""]
    lines += ["## Checks", "", "| check | result | numbers |", "| --- | --- | --- |"]
    lines += [f"| {c.name} | {'pass' if c.ok else 'FAIL'} | {c.detail} |" for c in checks]
    summ = summarize(data)
    cfg = data.config
    lines += ["", f"## Sweep: average secrecy rate (bps/Hz), mean ± 95 % CI half-width "
              f"[runs], seed {cfg.seed}, method {cfg.method}", "",
              "| scheme | " + " | ".join(f"M={m}" for m in cfg.antennas) + " |",
              "| --- |" + " --- |" * len(cfg.antennas)]
    for s, name in enumerate(cfg.schemes):
        cells = [f"{summ['mean'][s, k]:.3f} ± {summ['half_width'][s, k]:.3f} "
                 f"[{int(summ['n'][s, k])}]" for k in range(len(cfg.antennas))]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "## Timing", "", "Wall time of one instance (all schemes) on one worker:", "",
              "| M | instances | median (s) | mean (s) | max (s) |",
              "| --- | --- | --- | --- | --- |"]
    for i, m in enumerate(timing["antennas"]):
        lines.append(f"| {m} | {timing['n'][i]} | {timing['median_s'][i]:.1f} | "
                     f"{timing['mean_s'][i]:.1f} | {timing['max_s'][i]:.1f} |")
    full = timing_table(data, runs=100)
    paper_k = [m for m in PAPER_ANTENNAS if m not in cfg.antennas]
    lines += ["", f"Projected serial time of this sweep: {timing['projected_serial_s'] / 60:.1f}"
              f" min; of {full['projected_runs']} runs at these M: "
              f"{full['projected_serial_s'] / 3600:.2f} h on one worker"
              + (f" (M = {', '.join(map(str, paper_k))} not measured here)" if paper_k
                 else "") + ".", ""]
    lines += [f"- {k}: {v:.1f} s" for k, v in wall.items()]
    lines += ["", "## Versions", "", "```text", provenance.describe(), "```"]
    try:
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    except OSError as exc:
        raise ResultsFileError(f"cannot write {path}: {exc.strerror}") from exc


# --------------------------------------------------------------------------- entry point
def run(args: argparse.Namespace) -> int:
    """Entry point of ``nlp-isac reproduce``."""
    from nlp_isac.report import plots  # deferred: matplotlib, which --help does not load

    out: Path = args.out

    log = common.log.info

    if args.antennas is None:
        antennas = QUICK_ANTENNAS if args.quick else PAPER_ANTENNAS
    else:
        antennas = common.parse_int_list(args.antennas)
    runs = args.runs if args.runs is not None else (QUICK_RUNS if args.quick else 100)
    cfg = sweep_cmd.config_from_args(args, antennas=antennas, runs=runs)
    plots.check_slot(cfg.base, args.slot)
    figures_cmd.make_output_dir(out)
    _check_folders(out, args.force)  # before any solve: a user's file there stops the run
    wall: dict[str, float] = {}

    t0 = time.perf_counter()
    results = paper_results(out / "paper.h5", cfg.base, cfg.schemes, cfg.method,
                            dict(cfg.options), log)
    wall["paper scenario"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    sweep_path = out / ("sweep_quick.h5" if args.quick else "sweep.h5")
    log(f"reproduce: sweep M = {','.join(map(str, cfg.antennas))}, {cfg.runs} runs -> "
        f"{sweep_path}")
    try:
        data = sweep_cmd.execute(cfg, sweep_path, args)
    except sweep_cmd.SweepAborted as exc:
        common.log.error("nlp-isac: error: %s", exc)
        return 1
    wall["sweep"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    with common.staged_output(out / "figures", force=args.force) as stage:
        written = plots.write_figures(stage, scenario=cfg.base, results=results,
                                      sweep=data, method=cfg.method, slot=args.slot)
    with common.staged_output(out / "csv", force=args.force) as stage:
        written += export_cmd.export_results(stage, export_cmd.entries(
            [(out / "paper.h5", cfg.base, results)]))
        written += export_cmd.export_sweep(stage, data)
    wall["figures and CSV"] = time.perf_counter() - t0
    log(f"reproduce: wrote {len(written)} figure and CSV files under {out}")

    checks = paper_checks(cfg.base, results, cfg.method, args.slot) + floor_checks(data)
    timing = timing_table(data)
    with common.staged_output(out, force=args.force) as stage:
        write_report(stage / "report.md", checks, data, timing, wall)
    sweep_cmd.report(data)
    for c in checks:
        print(f"[{'pass' if c.ok else 'FAIL'}] {c.name}: {c.detail}")
    print(f"wrote {out / 'report.md'}")
    failed = [c for c in checks if not c.ok]
    counts = data.counts()
    if counts.get("failed", 0) or counts.get(ERROR, 0):
        failed.append(Check("sweep runs", False, str(counts)))
    return 1 if failed else 0


def _check_folders(out: Path, force: bool) -> None:
    """Refuse (before any solve) a ``report.md`` or a file in ``figures/`` or ``csv/`` under
    ``out`` that nlp-isac did not write (`nlp_isac.io.files.check_targets`), unless
    ``force``: the run would replace it at its end."""
    files.check_targets(out, ["report.md"], force=force)
    for sub in ("figures", "csv"):
        folder = out / sub
        if folder.is_dir():
            names = [e.name for e in folder.iterdir() if not e.name.startswith(".")]
            files.check_targets(folder, names, force=force)
