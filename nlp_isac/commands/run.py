"""``nlp-isac run``: solve the schemes of one scenario and store the designs in HDF5."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from nlp_isac.commands import common
from nlp_isac.result import Result
from nlp_isac.schemes import SCHEMES

HELP = "solve the paper's scheme and baselines on one scenario, write an HDF5 file"


def add_arguments(p: argparse.ArgumentParser) -> None:
    common.add_scenario(p)
    common.add_out(p, default=Path("results.h5"),
                   help="output HDF5 file (default: results.h5)")
    common.add_schemes(p, ",".join(SCHEMES), "comma-separated schemes (default: %(default)s)")
    common.add_method(p)
    p.add_argument("--sdp-solver", choices=("clarabel", "scs"), default=None,
                   help="conic solver of the SDR beamforming step (default: clarabel)")
    common.add_options(p)
    common.add_overwrite(p)
    common.add_json(p)
    common.add_verbosity(p)


def format_table(results: dict[str, Result], baseline: dict[str, Result] | None = None) -> str:
    """Plain-text table: scheme, method, rate, verified, iterations, time, status."""
    head = f"{'scheme':<22}{'method':<20}{'rate [bps/Hz]':>14}{'iter':>6}{'time [s]':>10}" \
           f"  {'verified':<9}status"
    if baseline is not None:
        head += "  gain vs ao"
    lines = [head, "-" * len(head)]
    for r in results.values():
        row = (f"{r.scheme:<22}{r.method:<20}{r.objective:>14.4f}{r.iterations:>6d}"
               f"{r.solve_time_s:>10.2f}  {('yes' if r.verified else 'NO'):<9}{r.status}")
        if baseline is not None:
            ref = baseline.get(r.scheme)
            if ref is not None and ref.verified and r.verified:
                row += f"  {r.objective - ref.objective:+.4f}"
        lines.append(row)
        if not r.verified:
            lines.append(f"    reason: {r.message}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from nlp_isac import storage
    from nlp_isac.schemes import check_inputs, solve_schemes

    sc = common.load_scenario(args.scenario)
    schemes = common.parse_list(args.schemes, "--schemes")
    options = common.method_options(args)
    check_inputs(sc, schemes, args.method, options)  # bad input: exit 2 before any solve
    common.check_out(args.out, inputs=[args.scenario], fmt=storage.FORMAT, force=args.force,
                     append=args.append, scenario=sc)
    t0 = time.perf_counter()
    results = solve_schemes(sc, schemes, args.method, options=options,
                            progress=common.progress_printer(args))
    wall = time.perf_counter() - t0
    storage.write_results(args.out, sc, list(results.values()),
                          mode="a" if args.append else "w")
    if args.json:
        common.print_json({"command": "run", "out": str(args.out), "wall_time_s": wall,
                           "all_verified": all(r.verified for r in results.values()),
                           "results": common.results_json(results.values())})
    else:
        print(format_table(results))
        print(f"wall time {wall:.1f} s; wrote {args.out}")
    return 0 if all(r.verified for r in results.values()) else 1
