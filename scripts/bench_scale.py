"""Scale study of the joint NLP (issue 8): time, IPOPT iterations, peak RSS and objective of
one warm-started solve, for the three decision spaces (``subspace``, ``tangent`` and
``full``).

Cases (paper geometry, scheme ``proposed``, start: the ``ao`` design of the same scenario):

* ``M``: M in {4, 8, 16, 32, 64} at N = 24 (T = 12 s);
* ``N_ts``: N in {24, 48, 96, 192} at M = 4 with t_s = 0.5 s (T = N / 2: longer missions);
* ``N_T``: N in {24, 48, 96, 192} at M = 4 with T = 12 s (finer slots).

Each (case, parameterization) runs in its own child process (``spawn``) so its peak resident
set size (VmHWM of ``/proc/self/status``, see `peak_rss_mb`) is its own: the child builds the
solver (timed separately), then solves ``--repeats`` times from the same start; the reported
time is the median solve (`nlp_isac.methods.joint.solve_joint_nlp`: packing, IPOPT, verification,
basis updates), wall and process CPU time (the machine is shared: the CPU time is the less
load-dependent one; the 1-minute load average is recorded with each case). A child that
exceeds ``--cap`` seconds (build + solves) is killed and recorded as ``timed_out``; once the
full NLP times out at some M, larger M are recorded as ``not_run``.

``--quality`` runs the quality checks instead:

* M in {2, 4, 6}: subspace and tangent vs full from the same ``ao`` starts on
  ``--instances`` random scenarios (nodes uniform in the paper region): the objectives agree
  to 1e-6 where both end at the same point, and the subspace (tangent) mean is not lower;
* M in {8, 16}: ``joint_nlp_from_ao >= ao`` on every one of ``--instances-large`` random
  scenarios.

Outputs (atomic): ``data/bench_scale.json`` (+ ``.png``: time against M and against N, log
axes, and ``.md``: the table of the docs' block ``scale-table``); with ``--quality``:
``data/bench_scale_quality.json``. Then ``python scripts/docs_blocks.py --write``.
Each JSON report holds the versions and git commit of the run that wrote it under
``"provenance"`` (`nlp_isac.io.provenance`); a merged report's rows each keep their own run's as
``"measured_provenance"``, and a report re-rendered by ``--from-json`` keeps the measuring
run's as ``"created_provenance"``.

Usage::

    python scripts/bench_scale.py [--cap 200] [--repeats 3]
    python scripts/bench_scale.py --cases N_T:192 --out part.json   # a study in parts,
    python scripts/bench_scale.py --cases M:4,...,N_T:96 --out rest.json   # then
    python scripts/bench_scale.py --merge part.json rest.json           # data/bench_scale.*
    python scripts/bench_scale.py --quality [--instances 20] [--instances-large 6]

``--starts DIR`` keeps the ``ao`` starts (``<case>_<value>.npz``) so that a rerun reads them
back (checked against the scenario and re-verified) instead of solving ``ao`` again.

``--options JSON`` passes joint-NLP options to every subspace solve (and to the
``joint_nlp_from_ao`` solves of the quality study); ``--only`` picks the parameterizations.
The tangent basis is re-based up to `TANGENT_OPTIONS` times (``basis_updates``).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

#: Options of every tangent solve: re-based while the trajectory moves, up to 10 times.
TANGENT_OPTIONS: dict[str, Any] = {"basis_updates": 10}
#: The decision spaces studied, in table order.
SPACES = ("subspace", "tangent", "full")

FLOORS = {"solve_n24_s": 1.0, "ratio_m64_m4": 3.0, "solve_n192_m4_s": 10.0, "rss_mb": 2048.0}


def scenario_of(case: str, value: int) -> Any:
    from nlp_isac.core.scenario import Scenario

    if case == "M":
        return Scenario(antennas=value, slots=24)
    if case == "N_ts":
        return Scenario(antennas=4, slots=value, duration_s=0.5 * value)
    return Scenario(antennas=4, slots=value, duration_s=12.0)


CASES: list[tuple[str, int]] = ([("M", m) for m in (4, 8, 16, 32, 64)]
                                + [("N_ts", n) for n in (24, 48, 96, 192)]
                                + [("N_T", n) for n in (24, 48, 96, 192)])


def _stamped(report: dict[str, Any], previous: dict[str, Any] | None = None) -> str:
    """``report`` as JSON with this run's provenance (``previous``: the report it rewrites)."""
    from nlp_isac.io import provenance

    return json.dumps(provenance.stamp(report, previous), indent=1, default=str) + "\n"


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


# --------------------------------------------------------------------------- the child
def peak_rss_mb() -> float:
    """Peak resident set size of this process's own address space (VmHWM), MiB.

    Not ``getrusage(RUSAGE_SELF).ru_maxrss``: on Linux that survives fork + exec, so a child
    would report its parent's peak."""
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmHWM in /proc/self/status")


def _child(conn: Any, case: str, value: int, parameterization: str, start: dict[str, Any],
           repeats: int, extra: dict[str, Any]) -> None:
    from nlp_isac.core.options import JointOptions
    from nlp_isac.core.schemes import SCHEMES
    from nlp_isac.methods import joint as jn

    sc = scenario_of(case, value)
    rss0 = peak_rss_mb()
    rho, b, A = (np.asarray(start[k]) for k in ("rho", "b", "A"))
    opts = JointOptions(parameterization=parameterization, **extra)
    t0 = time.perf_counter()
    runs = []
    for _ in range(repeats):
        c0 = time.process_time()
        out = jn.solve_joint_nlp(sc, rho, b, A, spec=SCHEMES["proposed"], options=opts)
        cpu = time.process_time() - c0
        runs.append({"time_s": out.time_s - out.build_time_s, "build_time_s": out.build_time_s,
                     "cpu_s": cpu if out.build_time_s == 0.0 else float("nan"),
                     "iterations": out.iterations, "objective": out.objective,
                     "verified": out.verified, "return_status": out.return_status,
                     "solves": out.solves, "from_ipopt": out.from_ipopt,
                     "basis_rank_min": int(out.basis_rank.min(initial=3))})
    conn.send({"runs": runs, "rss_mb": peak_rss_mb(),
               "rss_after_import_mb": rss0, "wall_s": time.perf_counter() - t0})
    conn.close()


def run_child(case: str, value: int, parameterization: str, start: dict[str, Any],
              repeats: int, cap: float, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    ctx = mp.get_context("spawn")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(send, case, value, parameterization, start, repeats,
                                            dict(extra or {})))
    t0 = time.perf_counter()
    proc.start()
    send.close()
    got = recv.poll(cap)
    if not got:
        proc.kill()           # our own child, by its handle
        proc.join()
        return {"status": "timed_out", "cap_s": cap, "wall_s": time.perf_counter() - t0}
    try:
        msg = recv.recv()
    except EOFError:
        proc.join()
        return {"status": "crashed", "exitcode": proc.exitcode}
    proc.join()
    runs = msg["runs"]
    best = runs[-1]
    cpu = [r["cpu_s"] for r in runs if np.isfinite(r["cpu_s"])]
    return {"status": "ok", "time_s": statistics.median(r["time_s"] for r in runs),
            "cpu_s": statistics.median(cpu) if cpu else float("nan"),
            "load_avg_1min": os.getloadavg()[0],
            "time_max_s": max(r["time_s"] for r in runs),
            "build_time_s": runs[0]["build_time_s"], "iterations": best["iterations"],
            "objective": best["objective"], "verified": all(r["verified"] for r in runs),
            "return_status": best["return_status"], "solves": best["solves"],
            "basis_rank_min": best["basis_rank_min"], "rss_mb": msg["rss_mb"],
            "rss_after_import_mb": msg["rss_after_import_mb"],
            "wall_s": time.perf_counter() - t0}


# --------------------------------------------------------------------------- the study
def ao_start(sc: Any, starts: Path | None = None, name: str = ""
             ) -> tuple[dict[str, Any], float, float, str]:
    """The ``ao`` design of ``sc`` (verified): (start, objective, seconds, source).

    With ``starts`` (a directory), ``<name>.npz`` there is the cached start of this scenario:
    read back, checked against the scenario (its TOML) and re-verified, else computed and
    written (atomically); ``source`` says which, and the seconds are those of the run that
    computed it.
    """
    from nlp_isac.methods.api import solve
    from nlp_isac.model.verify import verify

    path = None if starts is None else starts / f"{name}.npz"
    if path is not None and path.exists():
        with np.load(path) as z:
            missing = {"rho", "b", "A", "time_s", "scenario_toml", "created_utc"} - set(z.files)
            if missing:
                raise SystemExit(f"--starts: {path} is not a start of this script (no "
                                 f"{', '.join(sorted(missing))}; move it away or pick another "
                                 "directory)")
            if str(z["scenario_toml"]) != sc.to_toml():
                raise SystemExit(f"--starts: {path} is the start of another scenario (move it "
                                 "away or pick another directory)")
            start = {"rho": z["rho"], "b": z["b"], "A": z["A"]}
            v = verify(sc, start["rho"], start["b"], start["A"])
            if not v.ok:
                raise SystemExit(f"--starts: {path} does not verify ({'; '.join(v.reasons)})")
            return start, v.objective, float(z["time_s"]), \
                f"cached {path.name} ({z['created_utc']})"
    t0 = time.perf_counter()
    r = solve(sc, "proposed", "ao")
    if not r.verified:
        raise RuntimeError(f"the ao start does not verify ({r.message})")
    seconds = time.perf_counter() - t0
    if path is not None:
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, rho=r.trajectory_m, b=r.b, A=r.A_s, time_s=seconds,
                 scenario_toml=sc.to_toml(),
                 created_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
        os.replace(tmp, path)
    return {"rho": r.trajectory_m, "b": r.b, "A": r.A_s}, r.objective, seconds, "computed"


def scale_study(args: argparse.Namespace) -> dict[str, Any]:
    rows: list[dict[str, Any]] = []
    full_dead: set[str] = set()
    wanted = CASES if not args.cases else [
        (c, int(v)) for c, v in (item.split(":") for item in args.cases.split(","))]
    for case, value in wanted:
        sc = scenario_of(case, value)
        start, ao_obj, ao_time, source = ao_start(sc, args.starts, f"{case}_{value}")
        row: dict[str, Any] = {"case": case, "M": sc.antennas, "N": sc.slots,
                               "T_s": sc.duration_s, "t_s": sc.slot_s, "ao_objective": ao_obj,
                               "ao_time_s": ao_time, "ao_start": source}
        for par in SPACES:
            if par not in args.only.split(","):
                row[par] = {"status": "not_run", "reason": "not asked for (--only)"}
            elif par == "full" and case in full_dead:
                row[par] = {"status": "not_run", "reason": "full timed out at a smaller size"}
            else:
                extra = TANGENT_OPTIONS if par == "tangent" else json.loads(args.options)
                row[par] = run_child(case, value, par, start, args.repeats, args.cap, extra)
                if row[par]["status"] == "timed_out" and par == "full":
                    full_dead.add(case)
            r = row[par]
            if r["status"] == "not_run":
                continue
            print(f"{case:5s} M={sc.antennas:3d} N={sc.slots:4d} {par:9s} {r['status']:9s} "
                  + (f"{r['time_s']:.3f} s (cpu {r['cpu_s']:.3f} s, load "
                     f"{r['load_avg_1min']:.1f}) {r['iterations']:4d} it {r['rss_mb']:.0f} MB "
                     f"obj {r['objective']:.6f} (ao {ao_obj:.6f}) {r['return_status']}"
                     if r["status"] == "ok" else ""), flush=True)
        rows.append(row)
        # every finished case is kept: the report so far, rewritten atomically (a killed run
        # is re-rendered with --from-json)
        _atomic_write(args.out, _stamped(_report(rows, args) | {"partial": True}))
    return _report(rows, args)


def case_key(row: dict[str, Any]) -> tuple[str, int]:
    """A row's entry of `CASES`: ``("M", M)`` or ``(case, N)``."""
    return row["case"], row["M"] if row["case"] == "M" else row["N"]


def merged_rows(reports: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows of ``reports``, one per case (a later report's replaces an earlier one's), in
    `CASES` order, each tagged with its report's time (``measured_utc``) and provenance
    (``measured_provenance``; None for a report written before provenance was kept)."""
    rows = {case_key(r): {"measured_utc": rep.get("created_utc"),
                          "measured_provenance": rep.get("provenance"), **r}
            for rep in reports for r in rep["rows"]}
    order = {c: i for i, c in enumerate(CASES)}
    return sorted(rows.values(), key=lambda r: order.get(case_key(r), len(order)))


def _report(rows: list[dict[str, Any]], args: argparse.Namespace) -> dict[str, Any]:
    return {"rows": rows, "floors": floors(rows), "floors_default": floors(rows, default=True),
            "floors_tangent": floors(rows, "tangent"),
            "repeats": args.repeats, "cap_s": args.cap, "joint_options": json.loads(args.options),
            "cpu_count": os.cpu_count(), "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ",
                                                                      time.gmtime()),
            "note": "shared 2-core machine, other jobs running: times are under load"}


def floors(rows: list[dict[str, Any]], par: str = "subspace", default: bool = False
           ) -> dict[str, Any]:
    """The issue's floors for the column ``par``, or (``default``) for the default
    ``parameterization="auto"`` (`nlp_isac.methods.joint.resolve_parameterization`: the subspace
    for the paper's three steering nodes at every M >= 4)."""
    from nlp_isac.methods.joint import resolve_parameterization

    missing = {"status": "not_run"}

    def pick(r: dict[str, Any]) -> dict[str, Any]:
        if default:
            return r.get(resolve_parameterization("auto", r["M"]), missing)
        return r.get(par, missing)

    sub = {case_key(r): pick(r) for r in rows}
    n24 = {m: sub.get(("M", m), missing) for m in (4, 8, 16, 32, 64)}
    ok = [v for v in n24.values() if v["status"] == "ok"]
    worst = max((v["time_s"] for v in ok), default=float("nan"))
    ratio = (n24[64]["time_s"] / n24[4]["time_s"]
             if n24[64]["status"] == "ok" and n24[4]["status"] == "ok" else float("nan"))
    n192 = [sub.get((c, 192), missing) for c in ("N_ts", "N_T")]
    t192 = max((v["time_s"] for v in n192 if v["status"] == "ok"), default=float("nan"))
    worst_cpu = max((v["cpu_s"] for v in ok), default=float("nan"))
    ratio_cpu = (n24[64]["cpu_s"] / n24[4]["cpu_s"]
                 if n24[64]["status"] == "ok" and n24[4]["status"] == "ok" else float("nan"))
    t192_cpu = max((v["cpu_s"] for v in n192 if v["status"] == "ok"), default=float("nan"))
    # of this column's solves (the tangent form's 2.2 GB at N = 192 is not the subspace's)
    rss = max((v["rss_mb"] for v in sub.values() if v["status"] == "ok"), default=float("nan"))
    return {
        "solve_n24_worst_s": worst, "solve_n24_ok": bool(worst <= FLOORS["solve_n24_s"]),
        "ratio_m64_m4": ratio, "ratio_ok": bool(ratio <= FLOORS["ratio_m64_m4"]),
        "solve_n192_m4_worst_s": t192, "n192_ok": bool(t192 <= FLOORS["solve_n192_m4_s"]),
        "solve_n24_worst_cpu_s": worst_cpu, "ratio_m64_m4_cpu": ratio_cpu,
        "solve_n192_m4_worst_cpu_s": t192_cpu,
        "peak_rss_mb": rss, "rss_ok": bool(rss <= FLOORS["rss_mb"]),
        "all_verified": all(v["verified"] for v in sub.values() if v["status"] == "ok"),
    }


def _cell(r: dict[str, Any]) -> str:
    if r["status"] == "ok":
        return (f"{r['time_s']:.2f} s ({r['cpu_s']:.2f} s CPU) / {r['iterations']} it / "
                f"{r['rss_mb']:.0f} MB")
    if r["status"] == "timed_out":
        return f"timed out (> {r['cap_s']:.0f} s)"
    return r["status"].replace("_", " ")


def _obj(r: dict[str, Any]) -> str:
    return f"{r['objective']:.4f}" if r["status"] == "ok" else "-"


def markdown(report: dict[str, Any]) -> str:
    spaces = [p for p in SPACES if any(p in r for r in report["rows"])]
    lines = ["| case | M | N | t_s (s) | ao | " + " | ".join(
                 f"{p}: wall (CPU) / iterations / peak RSS | {p} objective" for p in spaces)
             + " |", "|---|---|---|---|---|" + "---|---|" * len(spaces)]
    for r in report["rows"]:
        cells = " | ".join(f"{_cell(r[p])} | {_obj(r[p])}" for p in spaces)
        lines.append(f"| {r['case']} | {r['M']} | {r['N']} | {r['t_s']:.4g} | "
                     f"{r['ao_objective']:.4f} | {cells} |")
    return "\n".join(lines) + "\n"


def plot(report: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    styles = {"subspace": ("o-", "C0"), "tangent": ("^-", "C2"), "full": ("s--", "C3")}
    for ax, cases, key, label in ((axes[0], ("M",), "M", "antennas M (N = 24)"),
                                  (axes[1], ("N_ts", "N_T"), "N", "slots N (M = 4)")):
        for case in cases:
            rows = [r for r in report["rows"] if r["case"] == case]
            for par, (style, color) in styles.items():
                have = [r for r in rows if par in r]
                pts = [(r[key], r[par]["cpu_s"]) for r in have if r[par]["status"] == "ok"]
                if not pts:
                    continue
                x, y = zip(*pts, strict=True)
                tag = {"M": "", "N_ts": ", t_s = 0.5 s", "N_T": ", T = 12 s"}[case]
                ls = style if case != "N_T" else style.replace("-", ":").replace("::", ":")
                ax.plot(x, y, ls, color=color, alpha=1.0 if case != "N_T" else 0.6,
                        label=f"{par}{tag}")
                for r in have:
                    if r[par].get("return_status") == "Maximum_Iterations_Exceeded":
                        ax.annotate(f"{r[par]['iterations']} it (limit)",
                                    (r[key], r[par]["cpu_s"]), fontsize=7, color=color,
                                    textcoords="offset points", xytext=(-30, 6))
                    if r[par]["status"] == "timed_out":
                        ax.plot([r[key]], [r[par]["cap_s"]], "x", color=color, ms=9)
                        ax.annotate(f"timed out (wall > {r[par]['cap_s']:.0f} s)",
                                    (r[key], r[par]["cap_s"]), fontsize=7,
                                    textcoords="offset points", xytext=(4, -10), color=color)
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ticks = sorted({r[key] for r in report["rows"] if r["case"] in cases})
        ax.set_xticks(ticks, [str(t) for t in ticks])
        ax.set_xlabel(label)
        ax.set_ylabel("CPU time of one warm-started solve (s)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].axhline(FLOORS["solve_n24_s"], color="gray", lw=0.8, ls="-.")
    axes[1].axhline(FLOORS["solve_n192_m4_s"], color="gray", lw=0.8, ls="-.")
    fig.suptitle("Joint NLP, one solve from the ao design (process CPU time, median of repeats; "
                 "x: killed at the cap)", fontsize=10)
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)


# --------------------------------------------------------------------------- quality
def quality_study(args: argparse.Namespace) -> dict[str, Any]:
    from compare_solvers import random_scenario

    from nlp_isac.core.options import JointOptions
    from nlp_isac.core.schemes import SCHEMES
    from nlp_isac.methods import joint as jn
    from nlp_isac.methods import nlp  # noqa: F401  (registers the joint methods)
    from nlp_isac.methods.api import solve

    extra = json.loads(args.options)   # for the subspace form only
    same: list[dict[str, Any]] = []
    for M in (2, 4, 6):
        for k in range(args.instances):
            sc, _ = random_scenario(8, k, antennas=M, slots=args.slots)
            ao = solve(sc, "proposed", "ao")
            space_opts = {"subspace": extra, "tangent": TANGENT_OPTIONS, "full": {}}
            outs = {p: jn.solve_joint_nlp(sc, ao.trajectory_m, ao.b, ao.A_s,
                                          spec=SCHEMES["proposed"],
                                          options=JointOptions(parameterization=p,
                                                               **space_opts[p]))
                    for p in SPACES}
            f = outs["full"]
            row = {"M": M, "k": k, "ao": ao.objective}
            for p, o in outs.items():
                row.update({p: o.objective, f"{p}_verified": o.verified,
                            f"{p}_status": o.return_status, f"{p}_iterations": o.iterations})
                if p != "full":
                    row[f"{p}_same_point"] = bool(np.max(np.abs(
                        o.trajectory_m - f.trajectory_m)) < 1e-3 * sc.v_step_m)
            row["same_point"] = row["subspace_same_point"]
            same.append(row)
            print(f"M={M} k={k:2d} ao {ao.objective:.6f} sub {row['subspace']:.8f} tangent "
                  f"{row['tangent']:.8f} full {f.objective:.8f} same_point "
                  f"{row['subspace_same_point']}/{row['tangent_same_point']}", flush=True)
    summary: dict[str, Any] = {}
    for M in (2, 4, 6):
        rows = [r for r in same if r["M"] == M]
        summary[str(M)] = {"instances": len(rows), "mean_full": float(np.mean(
            [r["full"] for r in rows]))}
        for p in ("subspace", "tangent"):
            both = [r for r in rows if r[f"{p}_same_point"] and r[f"{p}_verified"]
                    and r["full_verified"]]
            tag = "" if p == "subspace" else "_tangent"
            summary[str(M)].update({
                f"same_point{tag}": len(both),
                f"max_abs_diff_same_point{tag}": max((abs(r[p] - r["full"]) for r in both),
                                                     default=0.0),
                f"mean_{p}": float(np.mean([r[p] for r in rows])),
                f"all_verified{tag}": all(r[f"{p}_verified"] and r["full_verified"]
                                          for r in rows)})
        print(M, summary[str(M)], flush=True)
    large: list[dict[str, Any]] = []
    for M in (8, 16):
        for k in range(args.instances_large):
            sc, _ = random_scenario(9, k, antennas=M, slots=24)
            ao = solve(sc, "proposed", "ao")
            j = solve(sc, "proposed", "joint_nlp_from_ao", warm_start=ao,
                      options={"joint": extra} if extra else None)
            large.append({"M": M, "k": k, "ao": ao.objective, "joint_nlp_from_ao": j.objective,
                          "verified": j.verified, "parameterization":
                          j.stats.get("parameterization"),
                          "nlp_time_s": j.stats.get("nlp_time_s"),
                          "ok": bool(j.verified and j.objective >= ao.objective)})
            t = solve(sc, "proposed", "joint_nlp_from_ao", warm_start=ao, options={
                "joint": {"parameterization": "tangent", **TANGENT_OPTIONS}})
            large[-1].update({"tangent": t.objective, "tangent_verified": t.verified,
                              "tangent_nlp_time_s": t.stats.get("nlp_time_s"),
                              "tangent_ok": bool(t.verified and t.objective >= ao.objective)})
            print(large[-1], flush=True)
    return {"same_starts": same, "summary": summary, "large": large,
            "large_all_ok": all(r["ok"] for r in large),
            "large_all_ok_tangent": all(r["tangent_ok"] for r in large), "slots": args.slots,
            "subspace_options": extra,
            "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cap", type=float, default=200.0,
                    help="seconds per child (build + repeats) before it is killed")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "data" / "bench_scale.json")
    ap.add_argument("--quality", action="store_true", help="run the quality checks instead")
    ap.add_argument("--from-json", action="store_true",
                    help="re-render --out's table, figure and floors without solving")
    ap.add_argument("--cases", default="", help="subset, e.g. 'M:4,M:64,N_T:192' (default: all)")
    ap.add_argument("--merge", nargs="+", type=Path, default=None, metavar="JSON",
                    help="solve nothing: write --out (+ .md, .png) from the rows of these "
                         "reports, a later one's row replacing an earlier one's for the same "
                         "case (a study run in parts, e.g. N_T:192, whose ao start takes 20 "
                         "min, on its own)")
    ap.add_argument("--starts", type=Path, default=None, metavar="DIR",
                    help="cache of the ao starts: <case>_<value>.npz in DIR is read back "
                         "(checked and re-verified) or written (N_T:192's takes 20 min)")
    ap.add_argument("--options", default="{}",
                    help='joint-NLP options of every solve, JSON, e.g. \'{"fixed_rtol": 0.05, '
                         '"basis_updates": 10}\'')
    ap.add_argument("--only", default=",".join(SPACES),
                    help=f"parameterizations to run (default: {','.join(SPACES)})")
    ap.add_argument("--instances", type=int, default=20)
    ap.add_argument("--instances-large", type=int, default=6)
    ap.add_argument("--slots", type=int, default=24, help="N of the M in {2, 4, 6} checks")
    args = ap.parse_args()
    if not args.out.parent.is_dir():
        print(f"--out: directory {args.out.parent} does not exist (create it or pick another)",
              file=sys.stderr)
        return 2
    if args.starts is not None and not args.starts.is_dir():
        print(f"--starts: {args.starts} is not a directory (create it or pick another)",
              file=sys.stderr)
        return 2
    if args.quality:
        out = args.out.with_name(args.out.stem + "_quality.json")
        report = quality_study(args)
        _atomic_write(out, _stamped(report))
        print(f"wrote {out}")
        return 0
    previous = None
    if args.merge:
        parts = [json.loads(p.read_text(encoding="utf-8")) for p in args.merge]
        unfinished = [str(p) for p, r in zip(args.merge, parts, strict=True) if r.get("partial")]
        if unfinished:
            raise SystemExit(f"--merge: {', '.join(unfinished)}: the partial report of an "
                             "unfinished run")
        settings = {k: sorted({json.dumps(r.get(k)) for r in parts})
                    for k in ("repeats", "cap_s", "joint_options")}
        bad = [k for k, v in settings.items() if len(v) > 1]
        if bad:
            raise SystemExit(f"--merge: the reports differ in {', '.join(bad)}")
        report = _report(merged_rows(parts), args) | {
            k: json.loads(v[0]) for k, v in settings.items()} | {
            "merged_from": [str(p) for p in args.merge]}
    elif args.from_json:      # re-render the table, figure and floors of an earlier run
        report = json.loads(args.out.read_text(encoding="utf-8"))
        previous = report
        report["floors"] = floors(report["rows"])
        report["floors_default"] = floors(report["rows"], default=True)
        report["floors_tangent"] = floors(report["rows"], "tangent")
    else:
        report = scale_study(args)
    _atomic_write(args.out, _stamped(report, previous))
    _atomic_write(args.out.with_suffix(".md"), markdown(report))
    plot(report, args.out.with_suffix(".png"))
    print(markdown(report))
    print("floors (subspace):", json.dumps(report["floors"], indent=1))
    if "floors_tangent" in report:
        print("floors (tangent):", json.dumps(report["floors_tangent"], indent=1))
    print("floors (default, auto):", json.dumps(report["floors_default"], indent=1))
    print(f"wrote {args.out} (+ .md, .png)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
