"""Whole-command times: the command line as a user types it, each run a fresh interpreter.

Every case runs ``python -m nlp_isac ARGS`` as a child process (its own interpreter: imports,
input checks, solver builds, the solve and the output file all count) and records its wall
time, its CPU time (user + system of the child), its exit code and, for a refused input
(exit 2), the one-line message. Cases (paper scenario unless said):

* ``help``: ``nlp-isac --help`` (median of ``--repeats`` runs);
* ``M``: ``run --method joint_nlp --schemes proposed`` at M = 4, 16, 64, 256, 1024 (N = 24);
* ``N``: the same at N = 24, 96, 192, 384 (M = 4) with T = N / 2 s (slot length 0.5 s);
* ``method``: ``run --method METHOD`` with the schemes each method applies to, for ``ao``,
  ``ao_ipopt``, ``joint_nlp``, ``joint_nlp_from_ao`` and ``global``;
* ``random``: ``run`` (``ao``, all four schemes) on 30 random placements (the sweep's
  generator, `nlp_isac.core.scenario.random_scenario`, seed 1): median, p95 and max.

* ``cold``: ``M:4`` and ``M:1024`` again, each with an empty cache of compiled CasADi
  functions (`nlp_isac.backends.compiled`): a user's first run of a shape.

Every other case runs with a cache folder of the benchmark's own, warmed before the first
case by one untimed ``run --method joint_nlp`` (the joint NLP's schemes) and its background
builds (the report's ``"compiled_cache"`` says how many libraries it held): the runs after a
user's first.

A case over ``--cap`` seconds is killed and recorded as ``timed_out``; the JSON is rewritten
after every case (``"complete": false`` until the last), with the 1-minute load average
beside each case (the machine may be shared). ``--quick`` runs a
subset (help, ``ao``, M = 4 and 16, N = 24 and 96, 5 placements); ``--only N:192,...`` runs
only the cases of those ids and puts them in place of their rows of the existing JSON (the
other cases keep their numbers; a re-run case records its run's ``"provenance"``). Writes
(atomically) ``data/bench_e2e.json`` (with the last run's ``"provenance"`` and the first's
``"created_provenance"``, `nlp_isac.io.provenance`) and the docs' block ``e2e-table``
renders it (`markdown`); then ``python scripts/docs_blocks.py --write e2e-table``.

Usage::

    python scripts/bench_e2e.py [--quick] [--cap 600] [--only ID,...] [--out data/bench_e2e.json]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

METHODS = ("ao", "ao_ipopt", "joint_nlp", "joint_nlp_from_ao", "global")
ANTENNAS = (4, 16, 64, 256, 1024)
SLOTS = (24, 96, 192, 384)
PLACEMENTS = 30
#: The floors of the whole command (seconds or ratios; see `floors`).
HELP_FLOOR_S = 0.5


def _case(case_id: str, group: str, argv: list[str], scenario: dict[str, Any] | None
          ) -> dict[str, Any]:
    return {"id": case_id, "group": group, "argv": argv, "scenario": scenario}


def cases(quick: bool) -> list[dict[str, Any]]:
    """The cases to run, in order (module docstring)."""
    from nlp_isac.core.scenario import random_scenario
    from nlp_isac.methods import toolkit  # noqa: F401  (the method table, no solver)
    from nlp_isac.methods.registry import methods

    table = methods()
    out = [_case("help", "help", ["--help"], None)]
    joint = ["run", "--method", "joint_nlp", "--schemes", "proposed"]
    for M in ANTENNAS[:2] if quick else ANTENNAS:
        out.append(_case(f"M:{M}", "M", joint, {"antennas": M}))
    for N in SLOTS[:2] if quick else SLOTS:
        out.append(_case(f"N:{N}", "N", joint, {"slots": N, "duration_s": N / 2.0}))
    for m in METHODS[:1] if quick else METHODS:
        out.append(_case(f"method:{m}", "method",
                         ["run", "--method", m, "--schemes", ",".join(table[m].schemes)], None))
    for k in range(5 if quick else PLACEMENTS):
        sc = random_scenario(1, k)
        out.append(_case(f"random:{k}", "random", ["run", "--method", "ao"],
                         {"toml": sc.to_toml()}))
    for M in (4,) if quick else (4, 1024):
        out.append({**_case(f"cold:M:{M}", "cold", joint, {"antennas": M}), "cold": True})
    return out


#: The untimed run that warms the benchmark's cache of compiled functions.
WARM_UP = ["run", "--method", "joint_nlp", "--schemes",
           "proposed,no_sensing_security,straight_flight"]


def warm_cache(folder: Path, cap_s: float) -> dict[str, Any]:
    """Run `WARM_UP` with the cache ``folder``, then wait (at most ``cap_s``) until every
    library it started to build is in place or failed; what the folder then holds."""
    run_case(_case("warm-up", "warm-up", WARM_UP, None), cap_s, cache=folder)
    deadline = time.monotonic() + cap_s
    while True:
        pending = [c for c in folder.glob("*.c") if not c.with_suffix(".so").exists()
                   and not c.with_suffix(".failed").exists()]
        if not pending or time.monotonic() > deadline:
            break
        time.sleep(1.0)
    return {"libraries": len(list(folder.glob("*.so"))),
            "failed": len(list(folder.glob("*.failed"))), "pending": len(pending)}


def _scenario_file(folder: Path, spec: dict[str, Any] | None) -> Path | None:
    """The TOML of a case's scenario (None: the paper's)."""
    if spec is None:
        return None
    if "toml" in spec:
        text = spec["toml"]
    else:
        import dataclasses

        from nlp_isac.core.scenario import paper_scenario

        text = dataclasses.replace(paper_scenario(), **spec).to_toml()
    path = folder / "scenario.toml"
    path.write_text(text, encoding="utf-8")
    return path


def run_case(case: dict[str, Any], cap_s: float, cache: Path | None = None
             ) -> dict[str, Any]:
    """One whole process of the case: wall and CPU seconds, exit code, refusal message.
    ``cache``: the folder of compiled functions (a ``"cold"`` case gets an empty one)."""
    with tempfile.TemporaryDirectory(prefix="bench_e2e_") as tmp:
        folder = Path(tmp)
        if case.get("cold") or cache is None:
            cache = folder / "compiled"
        argv = list(case["argv"])
        toml = _scenario_file(folder, case["scenario"])
        if argv[0] == "run":
            argv += ["--out", str(folder / "r.h5"), "--quiet", "--json"]
            if toml is not None:
                argv += ["--scenario", str(toml)]
        env = {**os.environ, "PYTHONPATH": str(ROOT), "NLP_ISAC_CACHE_DIR": str(cache)}
        env.pop("NLP_ISAC_COMPILE", None)
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        try:
            p = subprocess.run([sys.executable, "-m", "nlp_isac", *argv], cwd=folder,
                               capture_output=True, text=True, timeout=cap_s, env=env)
        except subprocess.TimeoutExpired:
            return {**_public(case), "wall_s": None, "cpu_s": None, "exit": None,
                    "status": "timed_out", "message": f"killed after {cap_s:g} s"}
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    row = {**_public(case), "wall_s": wall, "cpu_s": cpu, "exit": p.returncode}
    row["status"] = {0: "verified" if argv[0] == "run" else "ok", 1: "failed",
                     2: "refused"}.get(p.returncode, "error")
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    row["message"] = lines[-1] if p.returncode != 0 and lines else ""
    if p.returncode in (0, 1) and argv[0] == "run":
        try:
            doc = json.loads(p.stdout)
            row["results"] = [{k: r[k] for k in ("scheme", "avg_secrecy_rate_bps_hz",
                                                  "verified", "solve_time_s")}
                              for r in doc["results"]]
        except (ValueError, KeyError):
            row["results"] = None
    return row


def _public(case: dict[str, Any]) -> dict[str, Any]:
    spec = case["scenario"]
    shown = None if spec is None else ({"random_placement": True} if "toml" in spec else spec)
    return {"id": case["id"], "group": case["group"], "argv": case["argv"], "scenario": shown}


def _quantile(xs: list[float], q: float) -> float:
    """The ``q`` quantile (linear interpolation between order statistics)."""
    s = sorted(xs)
    pos = q * (len(s) - 1)
    lo = int(pos)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The random placements' median, p95 and max wall time, and their ratios."""
    walls = [r["wall_s"] for r in rows if r["group"] == "random" and r["wall_s"] is not None]
    if not walls:
        return {}
    med = statistics.median(walls)
    return {"runs": len(walls), "median_s": med, "p95_s": _quantile(walls, 0.95),
            "max_s": max(walls), "p95_over_median": _quantile(walls, 0.95) / med,
            "max_over_median": max(walls) / med,
            "verified": sum(r["status"] == "verified" for r in rows if r["group"] == "random")}


def floors(report: dict[str, Any]) -> list[dict[str, Any]]:
    """Each floor of the whole command, its measured value and whether it is met (None:
    not measured, e.g. a refused or timed-out case)."""
    by = {r["id"]: r for r in report["cases"]}

    def wall(case_id: str) -> float | None:
        r = by.get(case_id)
        return r["wall_s"] if r is not None and r["status"] == "verified" else None

    def ratio(a: str, b: str) -> float | None:
        x, y = wall(a), wall(b)
        return x / y if x is not None and y is not None else None

    help_s = by["help"]["wall_s"] if "help" in by else None
    rnd = report.get("random", {})
    items = [("nlp-isac --help ≤ 0.5 s", help_s, HELP_FLOOR_S, "s"),
             ("joint_nlp M = 64 / M = 4 ≤ 1.5", ratio("M:64", "M:4"), 1.5, "×"),
             ("joint_nlp M = 1024 / M = 4 ≤ 3", ratio("M:1024", "M:4"), 3.0, "×"),
             ("joint_nlp N = 192 ≤ 10 s", wall("N:192"), 10.0, "s"),
             ("joint_nlp N = 384 ≤ 25 s", wall("N:384"), 25.0, "s"),
             ("ao random placements p95 / median ≤ 2.5", rnd.get("p95_over_median"), 2.5, "×"),
             ("ao random placements max / median ≤ 4", rnd.get("max_over_median"), 4.0, "×")]
    return [{"floor": name, "measured": v, "limit": lim, "unit": unit,
             "met": None if v is None else bool(v <= lim)} for name, v, lim, unit in items]


def _cell(v: float | None, unit: str = "s") -> str:
    if v is None:
        return "–"
    return f"{v:.3g} s" if unit == "s" else f"{v:.2f}×"


def _command(r: dict[str, Any]) -> str:
    text = "nlp-isac " + " ".join(r["argv"])
    spec = r["scenario"]
    if spec and not spec.get("random_placement"):
        text += " (" + ", ".join(f"{k} = {v:g}" for k, v in spec.items()) + ")"
    return f"`{text}`" + (", first run (empty cache)" if r["group"] == "cold" else "")


def markdown(report: dict[str, Any]) -> str:
    """The docs' block ``e2e-table``: every case but the placements (with the machine's
    1-minute load average when it ended), their summary, the floors."""
    lines = ["| command | wall | CPU | load | outcome |", "| --- | ---: | ---: | ---: | --- |"]
    for r in report["cases"]:
        if r["group"] == "random":
            continue
        outcome = r["status"]
        if r["status"] in ("refused", "failed", "timed_out", "error") and r["message"]:
            outcome += ": " + r["message"].replace("|", "\\|")
        load = r.get("load_average_1m")
        lines.append(f"| {_command(r)} | {_cell(r['wall_s'])} | {_cell(r['cpu_s'])} "
                     f"| {'–' if load is None else format(load, '.1f')} | {outcome} |")
    cache = report.get("compiled_cache")
    if cache:
        lines += ["", f"The cases other than the first runs shared a cache of "
                  f"{cache['libraries']} compiled CasADi functions, built by one untimed run "
                  "before them; a first run builds them in the background while it solves."]
    rnd = report.get("random", {})
    if rnd:
        lines += ["", f"`nlp-isac run --method ao` on {rnd['runs']} random placements "
                  f"(seed 1; {rnd['verified']} with every scheme verified): median "
                  f"{rnd['median_s']:.3g} s, p95 {rnd['p95_s']:.3g} s "
                  f"({rnd['p95_over_median']:.2f}× the median), max {rnd['max_s']:.3g} s "
                  f"({rnd['max_over_median']:.2f}×)."]
    lines += ["", "| floor | measured | met |", "| --- | ---: | --- |"]
    for f in report["floors"]:
        met = "–" if f["met"] is None else ("yes" if f["met"] else "no")
        lines.append(f"| {f['floor']} | {_cell(f['measured'], f['unit'])} | {met} |")
    return "\n".join(lines) + "\n"


def write_json(path: Path, report: dict[str, Any], previous: dict[str, Any] | None = None
               ) -> None:
    """``report`` with this run's provenance (``previous``: the file it rewrites, whose first
    record it keeps), written atomically."""
    from nlp_isac.io import provenance

    text = json.dumps(provenance.stamp(report, previous), indent=1) + "\n"
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a subset (module docstring)")
    ap.add_argument("--cap", type=float, default=600.0, help="seconds per case (default 600)")
    ap.add_argument("--repeats", type=int, default=5, help="runs of --help (default 5)")
    ap.add_argument("--only", default="",
                    help="comma-separated case ids (e.g. N:192): run only these and keep the "
                         "other cases of --out")
    ap.add_argument("--out", type=Path, default=ROOT / "data" / "bench_e2e.json")
    args = ap.parse_args(argv)
    todo = cases(args.quick)
    previous, rows = None, []
    if args.only:
        only = args.only.split(",")
        unknown = sorted(set(only) - {c["id"] for c in todo})
        if unknown:
            ap.error(f"--only: unknown case ids {unknown}")
        todo = [c for c in todo if c["id"] in only]
        if args.out.is_file():
            previous = json.loads(args.out.read_text(encoding="utf-8"))
            rows = list(previous["cases"])
            args.quick = previous.get("quick", args.quick)
    cache = Path(tempfile.mkdtemp(prefix="bench_e2e_cache_"))
    compiled_cache = warm_cache(cache, args.cap)
    print(f"compiled cache: {compiled_cache}", flush=True)
    for case in todo:
        if case["id"] == "help":
            runs = [run_case(case, args.cap, cache)
                    for _ in range(args.repeats + 1)][1:]  # 1 warm-up
            row = dict(runs[len(runs) // 2])
            row["wall_s"] = statistics.median(r["wall_s"] for r in runs)
            row["cpu_s"] = statistics.median(r["cpu_s"] for r in runs)
            row["repeats"] = len(runs)
        else:
            row = run_case(case, args.cap, cache)
        row["load_average_1m"] = os.getloadavg()[0]  # the machine is shared: say how busy
        _put(rows, row, previous is not None)
        print(f"{row['id']:<20} {_cell(row['wall_s']):>10}  {row['status']}"
              f"{'  ' + row['message'] if row['message'] else ''}", flush=True)
        # a killed run keeps these
        write_json(args.out, report_of(rows, args, compiled_cache, complete=False), previous)
    shutil.rmtree(cache, ignore_errors=True)
    complete = previous.get("complete", True) if previous is not None else True
    report = report_of(rows, args, compiled_cache, complete=complete)
    write_json(args.out, report, previous)
    print(markdown(report))
    return 0


def _put(rows: list[dict[str, Any]], row: dict[str, Any], merge: bool) -> None:
    """Append ``row``; when merging into an earlier run, in place of that run's row of the
    same case (appended if it has none), with this run's provenance."""
    if not merge:
        rows.append(row)
        return
    from nlp_isac.io import provenance

    row["provenance"] = provenance.provenance()
    at = [i for i, r in enumerate(rows) if r["id"] == row["id"]]
    if at:
        rows[at[0]] = row
    else:
        rows.append(row)


def report_of(rows: list[dict[str, Any]], args: argparse.Namespace,
              compiled_cache: dict[str, Any], *, complete: bool) -> dict[str, Any]:
    """The JSON report of the cases run so far."""
    report: dict[str, Any] = {"quick": args.quick, "cap_s": args.cap, "complete": complete,
                              "cpus": os.cpu_count(), "compiled_cache": compiled_cache,
                              "cases": rows}
    report["random"] = summary(rows)
    report["floors"] = floors(report)
    return report


if __name__ == "__main__":
    sys.exit(main())
