"""``nlp-isac run``: solve the schemes of one scenario and store the designs in HDF5."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from nlp_isac.cli.commands import common
from nlp_isac.core.result import Result
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import default_schemes
from nlp_isac.io import results_file
from nlp_isac.methods import api


def add_arguments(p: argparse.ArgumentParser) -> None:
    common.add_scenario(p)
    common.add_out(p, default=Path("results.h5"),
                   help="output HDF5 file (default: results.h5)")
    common.add_schemes(p, ",".join(default_schemes()),
                       "comma-separated schemes (default: %(default)s)")
    common.add_method(p, None, "ao, or ao_ipopt where ao does not honour the scenario's "
                      "disks or energy budget")
    p.add_argument("--sdp-solver", choices=("clarabel", "scs"), default=None,
                   help="conic solver of the SDR beamforming step (default: clarabel)")
    common.add_options(p)
    common.add_warm_start(p)
    common.add_overwrite(p)
    common.add_json(p)
    common.add_verbosity(p)


def format_table(results: dict[Any, Result], baseline: dict[str, Result] | None = None,
                 scenario: Scenario | None = None, *, times: bool = True) -> str:
    """Plain-text table: scheme, method, rate, verified, iterations, time, status.

    With a ``baseline`` (the ``ao`` results) a column "gain vs ao"; when a ``global`` result
    of a scheme is present, its rows show "of global" (value / global value) and "of bound"
    (value / the global method's upper bound, ``*`` when that bound is not certified). With
    a ``scenario`` beyond the paper's (several nodes, error disks, an energy budget) a first
    line says what the rates are worst cases over, and with a budget a column "energy [kJ]"
    holds each design's propulsion energy. ``times=False`` leaves out the column "time [s]"
    (the README's copy of the table: times vary from run to run). With a ``scenario`` of
    K > 1 users a line under each row holds every user's average secrecy rate
    (`user_rates_line`).
    """
    ref = common.global_reference(results.values())
    budget = scenario is not None and scenario.energy_budget_j is not None
    clock = f"{'time [s]':>10}" if times else ""
    head = f"{'scheme':<22}{'method':<20}{'rate [bps/Hz]':>14}{'iter':>6}{clock}" \
           f"  {'verified':<9}{'status':<16}"
    if budget:
        head += "  energy [kJ]"
    if baseline is not None:
        head += "  gain vs ao"
    if ref:
        head += "  of global  of bound"
    note = common.scenario_note(scenario) if scenario is not None else ""
    lines = ([note] if note else []) + [head, "-" * len(head)]
    for r in results.values():
        row = (f"{r.scheme:<22}{r.method:<20}{r.objective:>14.4f}{r.iterations:>6d}"
               + (f"{r.solve_time_s:>10.2f}" if times else "")
               + f"  {('yes' if r.verified else 'NO'):<9}{str(r.status):<16}")
        if budget:
            row += f"  {common.flight_energy_j(scenario, r) / 1e3:>11.3f}"
        if baseline is not None:
            b = baseline.get(r.scheme)
            row += (f"  {r.objective - b.objective:>+10.4f}" if b is not None and b.verified
                    and r.verified else f"  {'':>10}")
        if ref:
            frac = common.fractions(r, ref.get(r.scheme))
            if frac is not None:
                of_g, of_b, certified = frac
                row += f"  {of_g:>9.4f}  {of_b:>7.4f}{'' if certified else '*'}"
        lines.append(row.rstrip())
        if scenario is not None and scenario.n_users > 1:
            lines.append(user_rates_line(scenario, r))
        if not r.verified:
            lines.append(f"    reason: {r.message}")
    return "\n".join(lines)


def user_rates_line(sc: Scenario, r: Result) -> str:
    """``    users: 1 x.xxxx  2 x.xxxx ...``: each user's average secrecy rate (1/N) sum_n
    R_k[n] of the design ``r`` (recomputed by the model), bps/Hz."""
    rates = common.user_rates(sc, r)
    return "    users: " + "  ".join(f"{k + 1} {v:.4f}" for k, v in enumerate(rates))


def run(args: argparse.Namespace) -> int:
    sc = common.load_scenario(args.scenario)
    schemes = common.parse_list(args.schemes, "--schemes")
    options = common.method_options(args)
    passed_over = None
    if args.method is None:   # not named: the first default method that solves the schemes
        args.method, passed_over = api.default_method(sc, schemes)
    api.validate_options(args.method, options)   # names and options first: no solver loaded
    # a scheme the method cannot solve: skipped with a line, or exit 2 when asked for by name
    explicit = args.schemes != ",".join(default_schemes())
    planned, skipped = api.select(sc, schemes, [args.method], explicit=explicit)
    planned, refused = api.without_refused(sc, planned, explicit=explicit)
    skipped += refused   # a default scheme no design meets: a line, the others solved
    schemes = planned[args.method]
    api.check_inputs(sc, schemes, args.method, options)  # bad input: exit 2 before any solve
    common.check_out(args.out, inputs=[args.scenario] + ([] if args.append else
                                                         [args.warm_start]),
                     fmt=results_file.FORMAT, force=args.force, append=args.append,
                     scenario=sc)
    warm = common.warm_starts(args.warm_start, sc, args.method)
    if passed_over is not None:  # once every input is checked: no note before an error
        common.log.warning("nlp-isac: note: method %s (not ao: %s)", args.method, passed_over)
    common.tell_skips(skipped)
    t0 = time.perf_counter()
    with common.solver_output_to_stderr():  # solver logs never reach the table or JSON
        results = api.solve_schemes(sc, schemes, args.method, options=options,
                                    progress=common.progress_printer(args),
                                    warm_starts=warm)
    wall = time.perf_counter() - t0
    results_file.write_results(args.out, sc, list(results.values()),
                               mode="a" if args.append else "w", keep_verified=not args.force)
    if args.json:
        common.print_json({"command": "run", "out": str(args.out), "wall_time_s": wall,
                           "all_verified": all(r.verified for r in results.values()),
                           "results": common.results_json(results.values(), scenario=sc)})
    else:
        print(format_table(results, scenario=sc))
        print(f"wall time {wall:.1f} s; wrote {args.out}")
    return 0 if all(r.verified for r in results.values()) else 1
