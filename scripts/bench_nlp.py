"""Benchmark of the CasADi/IPOPT methods against the floors of issue 3.

Floors checked (a failing floor makes the exit status 1):

1. ``nlp-isac compare`` on the paper scenario (default methods, all schemes, default
   ``--workers``) takes <= 60 s wall, process start included (run as a subprocess, first, so
   nothing else of this benchmark competes for the cores);
2. on the paper scenario, from that run: ``joint_nlp_from_ao >= ao`` for every scheme, and
   ``joint_nlp`` and ``joint_nlp_from_ao`` reach proposed >= 3.29 and
   no_sensing_security >= 3.29 bps/Hz; every result verified;
3. on ``--random`` random scenarios (nodes uniform in [200, 400] x [400, 600] m):
   ``joint_nlp_from_ao >= ao`` for proposed, no_sensing_security and straight_flight;
4. one warm-started joint NLP solve (from the paper's ``ao`` design, M = 4, N = 24) takes
   <= 1.5 s - the worst of ``--repeats`` solves of `nlp_isac.methods.joint.solve_joint_nlp`
   (packing, IPOPT and verification); building the CasADi solver is timed separately
   (once per shape).

Prints a markdown table and writes ``--json`` (default ``data/bench_nlp.json``; the versions
and git commit under ``"provenance"``).

Usage::

    python scripts/bench_nlp.py [--random 6] [--jobs 2]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare_solvers import random_scenario  # noqa: E402

TOL = 1e-9


def joint_schemes() -> tuple[str, ...]:
    """The schemes the joint NLP applies to, as its registration's predicate chose them."""
    from nlp_isac.methods.api import methods  # deferred: loads cvxpy and CasADi

    return methods()["joint_nlp_from_ao"].schemes


def compare_paper(workdir: Path, jobs: int | None) -> tuple[float, int,
                                                             dict[tuple[str, str], Any], str]:
    """Run ``nlp-isac compare`` (its default ``--workers`` when None) on the paper scenario;
    return (wall s, exit code, results, output)."""
    from nlp_isac.io import results_file

    out = workdir / "compare_paper.h5"
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "nlp_isac", "compare", "--out", str(out),
                           "--quiet", *([] if jobs is None else ["--workers", str(jobs)])],
                          capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    results = results_file.read_results(out)[1] if out.exists() else {}
    return wall, proc.returncode, results, proc.stdout + proc.stderr


def random_case(seed: int, k: int) -> dict[str, Any]:
    """``ao`` and ``joint_nlp_from_ao`` (reusing that AO) on random scenario k."""
    from nlp_isac.cli.commands.compare import compare

    schemes = joint_schemes()
    sc, _ = random_scenario(seed, k, schemes=schemes)
    planned = {"ao": list(schemes), "joint_nlp_from_ao": list(schemes)}
    res, _ = compare(sc, planned, {}, workers=1)
    return {"scenario_toml": sc.to_toml(),
            **{f"{m}/{s}": {"objective": r.objective, "verified": r.verified,
                            "status": str(r.status), "solve_time_s": r.solve_time_s}
               for m, rs in res.items() for s, r in rs.items()}}


def solve_timing(ao: Any, repeats: int) -> dict[str, Any]:
    """Build time and warm-started solve times at the paper scenario (M = 4, N = 24)."""
    from nlp_isac.core.scenario import paper_scenario
    from nlp_isac.core.schemes import SCHEMES
    from nlp_isac.methods import joint as joint_nlp

    sc = paper_scenario()
    out: dict[str, Any] = {}
    for scheme in ("proposed", "no_sensing_security"):
        r = ao[(scheme, "ao")]
        first = joint_nlp.solve_joint_nlp(sc, r.trajectory_m, r.b, r.A_s, spec=SCHEMES[scheme])
        times, ipopt, iters = [], [], []
        for _ in range(repeats):
            o = joint_nlp.solve_joint_nlp(sc, r.trajectory_m, r.b, r.A_s, spec=SCHEMES[scheme])
            assert o.build_time_s == 0.0
            times.append(o.time_s)
            ipopt.append(o.ipopt_time_s)
            iters.append(o.iterations)
        out[scheme] = {"build_time_s": first.build_time_s,
                       "first_solve_time_s": first.time_s - first.build_time_s,
                       "solve_time_s": times, "ipopt_time_s": ipopt, "iterations": iters,
                       "return_status": o.return_status, "objective": o.objective,
                       "verified": o.verified}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--random", type=int, default=6, help="random scenarios (default 6)")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--repeats", type=int, default=5, help="timed joint solves (default 5)")
    p.add_argument("--jobs", type=int, default=2,
                   help="worker processes for the random scenarios (default 2)")
    p.add_argument("--compare-jobs", type=int, default=None,
                   help="--workers of the timed `nlp-isac compare` (default: its default, 1)")
    p.add_argument("--json", type=Path, default=Path("data/bench_nlp.json"))
    args = p.parse_args(argv)
    from nlp_isac.study.executors import deferred_interrupts, local_process_pool

    floors: list[tuple[str, str, str, bool]] = []   # (floor, measured, required, ok)
    report: dict[str, Any] = {"seed": args.seed, "random": args.random}
    with tempfile.TemporaryDirectory() as tmp:
        # 1. compare wall time (alone on the machine)
        wall, code, paper, text = compare_paper(Path(tmp), args.compare_jobs)
    report["compare"] = {"wall_s": wall, "exit_code": code, "jobs": args.compare_jobs or 1,
                         "results": {f"{s}/{m}": {"objective": r.objective,
                                                  "verified": r.verified,
                                                  "status": str(r.status),
                                                  "solve_time_s": r.solve_time_s,
                                                  "iterations": r.iterations}
                                     for (s, m), r in paper.items()}}
    print(text, file=sys.stderr)
    floors.append(("`nlp-isac compare` wall, paper scenario", f"{wall:.1f} s "
                   f"(exit {code})", "<= 60 s, exit 0", wall <= 60.0 and code == 0))
    # 2. paper-scenario values
    for s in joint_schemes():
        a, j = paper.get((s, "ao")), paper.get((s, "joint_nlp_from_ao"))
        ok = bool(a and j and a.verified and j.verified and j.objective >= a.objective - TOL)
        floors.append((f"paper {s}: joint_nlp_from_ao >= ao",
                       f"{j.objective:.4f} vs {a.objective:.4f}" if a and j else "missing",
                       ">=", ok))
    for m in ("joint_nlp", "joint_nlp_from_ao"):
        for s in ("proposed", "no_sensing_security"):
            r = paper.get((s, m))
            ok = bool(r and r.verified and r.objective >= 3.29)
            floors.append((f"paper {s} {m}", f"{r.objective:.4f}" if r else "missing",
                           ">= 3.29 bps/Hz", ok))
    unverified = [f"{s}/{m}" for (s, m), r in paper.items() if not r.verified]
    floors.append(("paper: every compare result verified", ", ".join(unverified) or "all",
                   "all", not unverified and bool(paper)))
    # 4. timing of one warm-started solve (this process; the solver is built here first)
    timing = solve_timing(paper, args.repeats)
    report["timing"] = timing
    for s, t in timing.items():
        worst = max(t["solve_time_s"])
        floors.append((f"one warm-started joint solve, {s} (M=4, N=24)",
                       f"max {worst:.3f} s, median {np.median(t['solve_time_s']):.3f} s, "
                       f"{t['iterations'][0]} it; build {t['build_time_s']:.2f} s separately",
                       "<= 1.5 s", worst <= 1.5 and t["verified"]))
    # 3. random scenarios
    t0 = time.perf_counter()
    cases: list[dict[str, Any]] = []
    # a Ctrl-C lands between two waits, not inside one (`executors.deferred_interrupts`)
    with local_process_pool(args.jobs) as pool, deferred_interrupts() as interrupts:
        futs = [pool.submit(random_case, args.seed, k) for k in range(args.random)]
        for fut in interrupts.as_completed(futs):
            cases.append(fut.result())
    report["random_cases"] = cases
    report["random_wall_s"] = time.perf_counter() - t0
    for s in joint_schemes():
        gains = [c[f"joint_nlp_from_ao/{s}"]["objective"] - c[f"ao/{s}"]["objective"]
                 for c in cases]
        ok = all(c[f"joint_nlp_from_ao/{s}"]["verified"] and c[f"ao/{s}"]["verified"]
                 for c in cases) and min(gains, default=0.0) >= -TOL
        floors.append((f"{len(cases)} random scenarios, {s}: joint_nlp_from_ao >= ao",
                       f"gain min {min(gains):+.4f}, mean {np.mean(gains):+.4f}, max "
                       f"{max(gains):+.4f}", ">= 0 on every scenario", ok))
    report["floors"] = [{"floor": f, "measured": m, "required": r, "ok": ok}
                        for f, m, r, ok in floors]
    args.json.parent.mkdir(parents=True, exist_ok=True)
    from nlp_isac.io import provenance

    args.json.write_text(json.dumps(provenance.stamp(report), indent=1, default=str) + "\n",
                         encoding="utf-8")
    print("| floor | measured | required | ok |\n| --- | --- | --- | --- |")
    for f, m, r, ok in floors:
        print(f"| {f} | {m} | {r} | {'yes' if ok else '**NO**'} |")
    print(f"\nwrote {args.json}")
    return 0 if all(ok for *_, ok in floors) else 1


if __name__ == "__main__":
    sys.exit(main())
