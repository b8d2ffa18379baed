"""Benchmark of the paper's AO: the paper scenario and random scenarios, with regression floors.

Runs all four schemes (``proposed``, ``no_sensing_security``, ``straight_flight``, ``mrt``) by
the ``ao`` method on

* the paper scenario (in this process: the first solve includes building the cvxpy problems),
* ``--random`` random scenarios drawn from ``--seed``: user, target and eavesdropper uniform in
  [200, 400] x [400, 600] m, every other parameter the paper's. A scheme whose thresholds no
  design can meet is recorded as infeasible (``solve_schemes(infeasible="record")``),

and times the equivalent of ``nlp-isac run`` (all four schemes of the paper scenario in a
fresh ``python -c`` process, imports and cvxpy compilation included).

Reports per scheme: verified objective, gap to the best-known paper-scenario values
(proposed 3.301, no_sensing_security 3.303, straight_flight 0.861 bps/Hz), solve time and its
split into the beamforming and trajectory steps (``Result.stats``), outer iterations and the
initial-trajectory candidates. Writes JSON (``--output``, default ``data/bench_ao.json``, with
the versions and git commit under ``"provenance"``),
prints a markdown report on stdout (progress on stderr), and exits 1 when a check fails:

* paper: proposed >= 3.10, straight_flight >= 0.85, no_sensing_security >= proposed (each
  relaxation), proposed > straight_flight and > mrt (each baseline), every result verified;
* random: every solved result verified, no_sensing_security >= proposed (guaranteed by the
  warm start).

Usage::

    python scripts/bench.py                  # paper + 10 random scenarios, seed 0
    python scripts/bench.py --random 3 --seed 7 --skip-cli
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from nlp_isac import __version__
from nlp_isac.core.result import Result
from nlp_isac.core.scenario import Scenario, paper_scenario, random_scenario
from nlp_isac.core.schemes import SCHEMES, baselines_of, own_schemes
from nlp_isac.io import provenance
from nlp_isac.methods.api import solve_schemes

REPO = Path(__file__).resolve().parents[1]
SCHEME_NAMES = tuple(SCHEMES)
#: Best known average secrecy rates on the paper scenario, bps/Hz.
BEST_KNOWN = {"proposed": 3.301, "no_sensing_security": 3.303, "straight_flight": 0.861}
#: Floors of the AO's values on the paper scenario, bps/Hz.
FLOORS = {"proposed": 3.10, "straight_flight": 0.85}
#: (relaxation, the scheme it relaxes): the relaxation never reports less.
RELAXES = tuple((s.name, s.relaxes) for s in SCHEMES.values() if s.relaxes is not None)
#: Slack of the guaranteed "relaxation >= proposed" comparison (verifier round-off).
GUARANTEE_TOL = 1e-9

CLI_CODE = """\
import json, time
t0 = time.perf_counter()
from nlp_isac.core.scenario import paper_scenario
from nlp_isac.methods.api import solve_schemes
from nlp_isac.core.schemes import SCHEMES
out = solve_schemes(paper_scenario(), list(SCHEMES))
print(json.dumps({"objectives": {k: r.objective for k, r in out.items()},
                  "verified": {k: r.verified for k, r in out.items()},
                  "inner_time_s": time.perf_counter() - t0}))
"""


# --------------------------------------------------------------------------- running
def random_scenarios(n: int, seed: int) -> list[Scenario]:
    """Runs 0..n-1 of ``seed`` (`nlp_isac.core.scenario.random_scenario`, as in the sweep)."""
    return [random_scenario(seed, k) for k in range(n)]


def scheme_record(r: Result) -> dict[str, Any]:
    stats = r.stats
    cands = stats.get("initial_candidates")
    rec: dict[str, Any] = {
        "objective": float(r.objective) if np.isfinite(r.objective) else None,
        "verified": bool(r.verified),
        "status": str(r.status),
        "message": r.message,
        "solve_time_s": float(stats.get("solve_time_s", float("nan"))),
        "beamforming_time_s": float(stats.get("beamforming_time_s", 0.0)),
        "trajectory_time_s": float(stats.get("trajectory_time_s", 0.0)),
        "outer_iterations": int(stats.get("iterations", 0)),
        "beamforming_iterations": int(stats.get("beamforming_iterations", 0)),
        "trajectory_iterations": int(stats.get("trajectory_iterations", 0)),
        "initial_trajectory": stats.get("initial_trajectory"),
        "initial_candidates": ({k: float(v) for k, v in cands.items()} if cands else None),
        "objective_history": [float(v) for v in r.objective_history],
    }
    if r.scheme in BEST_KNOWN:
        rec["best_known"] = BEST_KNOWN[r.scheme]
    return rec


def run_scenario(sc: Scenario, label: str) -> dict[str, Any]:
    t0 = time.perf_counter()
    results = solve_schemes(sc, SCHEME_NAMES, "ao", infeasible="record")
    total = time.perf_counter() - t0
    recs = {name: scheme_record(r) for name, r in results.items()}
    for name, r in results.items():
        obj = "-" if recs[name]["objective"] is None else f"{r.objective:.4f}"
        print(f"  [{label}] {name:<20} {obj:>8} bps/Hz  {r.solve_time_s:6.2f} s  "
              f"{r.status}{'' if r.verified else '  (not verified)'}",
              file=sys.stderr, flush=True)
    return {"scenario": sc.to_dict(), "schemes": recs, "total_time_s": total}


def time_fresh_process() -> dict[str, Any]:
    """Wall time of all four paper schemes in a new interpreter (imports + cvxpy compile)."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", CLI_CODE], capture_output=True, text=True,
                          cwd=REPO, check=False)
    wall = time.perf_counter() - t0
    rec: dict[str, Any] = {"wall_time_s": wall, "returncode": proc.returncode}
    if proc.returncode == 0:
        rec.update(json.loads(proc.stdout.strip().splitlines()[-1]))
    else:
        rec["stderr"] = proc.stderr[-2000:]
    return rec


# --------------------------------------------------------------------------- checks
def check(name: str, ok: bool, detail: str) -> dict[str, Any]:
    return {"name": name, "ok": bool(ok), "detail": detail}


def paper_checks(paper: dict[str, Any]) -> list[dict[str, Any]]:
    s = paper["schemes"]
    obj = {k: (v["objective"] if v["objective"] is not None else float("nan"))
           for k, v in s.items()}
    unverified = [k for k, v in s.items() if not v["verified"]]
    out = [check(f"paper: {k} >= {floor:.2f}", obj[k] >= floor, f"{obj[k]:.4f}")
           for k, floor in FLOORS.items()]
    out += [check(f"paper: {q} >= {p}", obj[q] >= obj[p], f"{obj[q]:.4f} vs {obj[p]:.4f}")
            for q, p in RELAXES]
    out += [check(f"paper: {p} > {b}", obj[p] > obj[b], f"{obj[p]:.4f} vs {obj[b]:.4f}")
            for p in own_schemes() for b in baselines_of(p)]
    out.append(check("paper: every result verified", not unverified,
                     "all verified" if not unverified else "not verified: "
                     + ", ".join(unverified)))
    return out


def random_checks(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    bad_verify: list[str] = []
    bad_order: dict[str, list[str]] = {q: [] for q, _ in RELAXES}
    for k, run in enumerate(runs):
        s = run["schemes"]
        for name, rec in s.items():
            if rec["status"] != "infeasible" and not rec["verified"]:
                bad_verify.append(f"#{k}/{name}")
        for q, name in RELAXES:
            p, r = s[name], s[q]
            if p["verified"] and r["verified"] and (
                    r["objective"] < p["objective"] - GUARANTEE_TOL):
                bad_order[q].append(f"#{k} ({r['objective']:.4f} < {p['objective']:.4f})")
    return [check("random: every solved result verified", not bad_verify,
                  "all verified" if not bad_verify else ", ".join(bad_verify))] + [
        check(f"random: {q} >= {name}", not bad_order[q],
              "holds" if not bad_order[q] else ", ".join(bad_order[q]))
        for q, name in RELAXES]


# --------------------------------------------------------------------------- report
def fmt(x: float | None, spec: str = ".4f") -> str:
    return "-" if x is None or not np.isfinite(x) else format(x, spec)


def summarize_random(runs: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for name in SCHEME_NAMES:
        recs = [run["schemes"][name] for run in runs]
        ok = [r for r in recs if r["verified"]]
        obj = [r["objective"] for r in ok]
        out[name] = {
            "n": len(recs),
            "n_verified": len(ok),
            "n_infeasible": sum(r["status"] == "infeasible" for r in recs),
            "mean_objective": statistics.fmean(obj) if obj else None,
            "median_objective": statistics.median(obj) if obj else None,
            "min_objective": min(obj) if obj else None,
            "max_objective": max(obj) if obj else None,
            "mean_solve_time_s": statistics.fmean(r["solve_time_s"] for r in ok) if ok else None,
            "mean_beamforming_time_s": (statistics.fmean(r["beamforming_time_s"] for r in ok)
                                        if ok else None),
            "mean_trajectory_time_s": (statistics.fmean(r["trajectory_time_s"] for r in ok)
                                       if ok else None),
            "mean_outer_iterations": (statistics.fmean(r["outer_iterations"] for r in ok)
                                      if ok else None),
        }
    return out


def markdown(report: dict[str, Any]) -> str:
    lines = [f"# AO benchmark (nlp_isac {report['version']}, {report['created']})", ""]
    paper = report["paper"]
    lines += ["## Paper scenario", "",
              "| scheme | objective [bps/Hz] | best known | gap | verified | status | time [s] "
              "| beamforming [s] | trajectory [s] | outer it. | initial (candidates) |",
              "|---|---:|---:|---:|---|---|---:|---:|---:|---:|---|"]
    for name, r in paper["schemes"].items():
        best = r.get("best_known")
        gap = None if best is None or r["objective"] is None else r["objective"] - best
        cands = r["initial_candidates"]
        init = str(r["initial_trajectory"])
        if cands:
            init += " (" + ", ".join(f"{k} {v:.3f}" for k, v in cands.items()) + ")"
        lines.append(
            f"| {name} | {fmt(r['objective'])} | {fmt(best, '.3f')} | {fmt(gap, '+.4f')} "
            f"| {'yes' if r['verified'] else 'NO'} | {r['status']} | {r['solve_time_s']:.2f} "
            f"| {r['beamforming_time_s']:.2f} | {r['trajectory_time_s']:.2f} "
            f"| {r['outer_iterations']} | {init} |")
    lines += ["", f"In-process total (first solve includes the cvxpy compile): "
              f"{paper['total_time_s']:.2f} s", ""]
    runs = report["random"]
    if runs:
        lines += [f"## Random scenarios ({len(runs)}, seed {report['seed']}; nodes uniform in "
                  "[200,400] x [400,600] m)", "",
                  "| # | user | target | eavesdropper | " + " | ".join(SCHEME_NAMES)
                  + " | time [s] |",
                  "|---:|---|---|---|" + "---:|" * len(SCHEME_NAMES) + "---:|"]
        for k, run in enumerate(runs):
            sc = run["scenario"]
            pts = " | ".join(f"({p[0]:.0f}, {p[1]:.0f})"
                             for p in (sc["user_m"], sc["target_m"], sc["eavesdropper_m"]))
            cells = []
            for name in SCHEME_NAMES:
                r = run["schemes"][name]
                if r["status"] == "infeasible":
                    cells.append("infeasible")
                else:
                    cells.append(fmt(r["objective"]) + ("" if r["verified"] else " (NOT verified)"))
            lines.append(f"| {k} | {pts} | " + " | ".join(cells)
                         + f" | {run['total_time_s']:.2f} |")
        lines += ["", "| scheme | verified / n | infeasible | mean | median | min | max "
                  "| time [s] | beamforming [s] | trajectory [s] | outer it. |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for name, s in report["random_summary"].items():
            lines.append(
                f"| {name} | {s['n_verified']}/{s['n']} | {s['n_infeasible']} "
                f"| {fmt(s['mean_objective'])} | {fmt(s['median_objective'])} "
                f"| {fmt(s['min_objective'])} | {fmt(s['max_objective'])} "
                f"| {fmt(s['mean_solve_time_s'], '.2f')} "
                f"| {fmt(s['mean_beamforming_time_s'], '.2f')} "
                f"| {fmt(s['mean_trajectory_time_s'], '.2f')} "
                f"| {fmt(s['mean_outer_iterations'], '.1f')} |")
        lines.append("")
    cli = report.get("fresh_process")
    if cli is not None:
        lines += ["## Fresh process (equivalent of `nlp-isac run`: four schemes, imports and "
                  "cvxpy compile included)", ""]
        if cli["returncode"] == 0:
            lines.append(f"Wall time {cli['wall_time_s']:.2f} s (inside the process "
                         f"{cli['inner_time_s']:.2f} s); objectives "
                         + ", ".join(f"{k} {v:.4f}" for k, v in cli["objectives"].items()))
        else:
            lines.append(f"FAILED with exit code {cli['returncode']}:\n\n```\n{cli['stderr']}\n```")
        lines.append("")
    lines += ["## Checks", ""]
    for c in report["checks"]:
        lines.append(f"- [{'x' if c['ok'] else ' '}] {c['name']}: {c['detail']}"
                     + ("" if c["ok"] else "  **FAILED**"))
    lines += ["", "All checks passed." if report["ok"] else "SOME CHECKS FAILED."]
    return "\n".join(lines)


# --------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--random", type=int, default=10, metavar="N",
                    help="number of random scenarios (default: %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random scenarios")
    ap.add_argument("--output", type=Path, default=REPO / "data" / "bench_ao.json",
                    help="JSON output (default: data/bench_ao.json)")
    ap.add_argument("--skip-cli", action="store_true",
                    help="do not time the fresh-process run")
    args = ap.parse_args(argv)
    if args.random < 0:
        ap.error("--random must be >= 0")

    t0 = time.perf_counter()
    print("paper scenario ...", file=sys.stderr, flush=True)
    paper = run_scenario(paper_scenario(), "paper")
    for name, rec in paper["schemes"].items():
        if name in BEST_KNOWN and rec["objective"] is not None:
            rec["gap_to_best_known"] = rec["objective"] - BEST_KNOWN[name]
    runs = []
    for k, sc in enumerate(random_scenarios(args.random, args.seed)):
        print(f"random scenario {k} ...", file=sys.stderr, flush=True)
        runs.append(run_scenario(sc, f"#{k}"))
    fresh = None
    if not args.skip_cli:
        print("fresh process ...", file=sys.stderr, flush=True)
        fresh = time_fresh_process()
    checks = paper_checks(paper) + random_checks(runs)
    if fresh is not None:
        checks.append(check("fresh process run succeeded", fresh["returncode"] == 0,
                            f"exit code {fresh['returncode']}"))
    report = {
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "version": __version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "method": "ao",
        "seed": args.seed,
        "n_random": args.random,
        "best_known": BEST_KNOWN,
        "floors": FLOORS,
        "paper": paper,
        "random": runs,
        "random_summary": summarize_random(runs),
        "fresh_process": fresh,
        "checks": checks,
        "ok": all(c["ok"] for c in checks),
        "bench_time_s": time.perf_counter() - t0,
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.output.with_suffix(args.output.suffix + ".tmp")
    tmp.write_text(json.dumps(provenance.stamp(report), indent=2, allow_nan=False,
                              default=str) + "\n",
                   encoding="utf-8")
    tmp.replace(args.output)
    print(markdown(report))
    print(f"\n(wrote {args.output}; bench took {report['bench_time_s']:.1f} s)")
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
