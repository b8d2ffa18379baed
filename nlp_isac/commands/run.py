"""``nlp-isac run``: solve the schemes of one scenario and store the designs in HDF5."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from nlp_isac.errors import ScenarioError
from nlp_isac.result import Result
from nlp_isac.scenario import Scenario
from nlp_isac.schemes import SCHEMES

HELP = "solve the paper's scheme and baselines on one scenario, write an HDF5 file"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", type=Path, default=None,
                   help="scenario TOML (default: the paper's scenario)")
    p.add_argument("--out", type=Path, default=Path("results.h5"),
                   help="output HDF5 file (default: results.h5)")
    p.add_argument("--schemes", default=",".join(SCHEMES),
                   help="comma-separated schemes (default: %(default)s)")
    p.add_argument("--method", default="ao", help="solution method (default: ao)")
    p.add_argument("--sdp-solver", choices=("clarabel", "scs"), default="clarabel",
                   help="conic solver of the SDR beamforming step (default: clarabel)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def load_scenario(path: Path | None) -> Scenario:
    """The scenario of ``--scenario`` (the paper's when None)."""
    return Scenario() if path is None else Scenario.from_toml(path)


def parse_list(text: str, option: str) -> list[str]:
    """Split a comma-separated option value (a `ScenarioError` naming it when empty)."""
    items = [s.strip() for s in text.split(",") if s.strip()]
    if not items:
        raise ScenarioError(option, "is empty", "give a comma-separated list")
    return items


def progress_printer(quiet: bool) -> Any:
    """A progress callback printing one line per outer iteration to stderr."""
    if quiet:
        return None

    def show(ev: dict[str, Any]) -> None:
        if ev["event"] == "start":
            msg = f"start from {ev.get('initial')}, {ev['objective']:.4f} bps/Hz"
        elif ev["event"] == "outer":
            msg = f"iteration {ev['iteration']:3d}: {ev['objective']:.4f} bps/Hz" \
                  f"  ({ev['time_s']:.1f} s)"
        else:
            msg = str(ev.get("message", ev["event"]))
        print(f"  [{ev['scheme']}/{ev['method']}] {msg}", file=sys.stderr, flush=True)

    return show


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

    sc = load_scenario(args.scenario)
    schemes = parse_list(args.schemes, "--schemes")
    check_inputs(sc, schemes, args.method)  # bad input: exit 2 before any solve
    options = {"beamforming": {"solver": args.sdp_solver},
               "trajectory": {"solver": "clarabel"}}
    t0 = time.perf_counter()
    results = solve_schemes(sc, schemes, args.method, options=options,
                            progress=progress_printer(args.quiet))
    wall = time.perf_counter() - t0
    storage.write_results(args.out, sc, list(results.values()))
    print(format_table(results))
    print(f"wall time {wall:.1f} s; wrote {args.out}")
    return 0 if all(r.verified for r in results.values()) else 1
