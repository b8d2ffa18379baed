"""Floors of the global method (issue 7) on the paper scenario, M = 4 and M = 8.

Runs ``nlp-isac run --method global --json`` in a fresh process (wall time includes imports)
for all four schemes, checks the values against the best known ones, and reports the
certified gap. Writes ``data/bench_global.json``.

    python scripts/bench_global.py            # M = 4 and M = 8
    python scripts/bench_global.py --store data/paper_results.h5   # M = 4 results kept there
    python scripts/bench_global.py --nodes    # instead, issue 9's case: two targets, two
                                              # eavesdroppers (one with a 5 m error disk)
    python scripts/bench_global.py --time-limit 60   # M = 4, proposed and
                                              # no_sensing_security with a longer bound
    python scripts/bench_global.py --speed    # M = 4, proposed: the global value with a
                                              # 2 % and a 4 % faster UAV (why the cell DP's
                                              # link slack matters), data/bench_global_speed.json
    python scripts/bench_global.py --work 3000 1e9   # the bound alone against work (cells,
                                              # pixel elements): data/bench_global_work.json
                                              # and docs/studies/global_bound_work.png
    python scripts/bench_global.py --figure   # the figure again from that file
    farm-bench -n 1 -- nlp-isac run --method global --out d.h5   # then, with its medians:
    python scripts/bench_global.py --record d.h5 WALL CPU   # data/bench_global_default.json
    python scripts/bench_global.py --determinism   # the default run twice, the second with
                                              # one more CPU-bound job per core: the same values
                                              # and bounds? data/bench_global_determinism.json
    python scripts/bench_global.py --readme   # the docs' block from the JSON files
                                              # (scripts/docs_blocks.py --write global-paper)

The ``--nodes`` case has no floor of its own: it reports the value, the certified bound and
the wall time (``nlp-isac run --method global``, schemes proposed and straight_flight) beside
``joint_nlp`` on the same scenario, and writes ``data/bench_global_nodes.json``.

Each JSON file is ``{"rows": [...], "provenance": {...}}``: the rows and the versions and git
commit of the run (`nlp_isac.io.provenance`); files written before provenance was kept are the
bare list of rows, which ``--readme`` still reads.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: Best values known for the paper scenario (multi-start joint search), bps/Hz.
BEST_KNOWN = {"proposed": 3.301, "no_sensing_security": 3.303, "straight_flight": 0.861}
#: Wall-time floors, seconds.
TIME_FLOOR_S = {4: 120.0, 8: 240.0}


#: Issue 9's multi-node case: the paper's scenario with a second target and a second
#: eavesdropper, the first eavesdropper known up to a 5 m disk.
NODES_TOML = """target_m = [[250.0, 480.0], [330.0, 420.0]]
gamma_t = [1e-6, 5e-7]
eavesdropper_m = [[350.0, 440.0], [260.0, 400.0]]
eavesdropper_error_m = [5.0, 0.0]
"""


def run(antennas: int, workdir: Path, store: Path | None = None, *, toml_text: str = "",
        method: str = "global", schemes: str | None = None,
        time_limit_s: float | None = None) -> dict:
    """``nlp-isac run --method global`` at M = antennas (the paper's scenario otherwise, or
    ``toml_text``); with ``store`` the results are appended to that results file instead of
    a temporary one."""
    toml = workdir / f"m{antennas}_{method}.toml"
    toml.write_text(f"antennas = {antennas}\n{toml_text}", encoding="utf-8")
    out = store if store is not None else workdir / f"m{antennas}_{method}.h5"
    extra = ["--append"] if store is not None and store.exists() else []
    if schemes:
        extra += ["--schemes", schemes]
    if time_limit_s is not None:
        extra += ["--options", json.dumps({"global": {"time_limit_s": time_limit_s}})]
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "nlp_isac", "run", "--method", method,
                           "--scenario", str(toml), "--out", str(out), "--json", "--quiet",
                           *extra], capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 1):
        raise SystemExit(proc.stderr)
    doc = json.loads(proc.stdout)
    return {"antennas": antennas, "wall_time_s": wall, "exit_code": proc.returncode,
            "results": doc["results"]}


def nodes_case(workdir: Path) -> list[dict]:
    """The ``--nodes`` case: global and joint_nlp, proposed and straight flight, M = 4."""
    rows = []
    for method in ("global", "joint_nlp"):
        rec = run(4, workdir, toml_text=NODES_TOML, method=method,
                  schemes="proposed,straight_flight")
        rec["method"] = method
        rows.append(rec)
        print(f"nodes, {method}: wall {rec['wall_time_s']:.1f} s")
        for r in rec["results"]:
            ub = r.get("upper_bound_bps_hz")
            print(f"  {r['scheme']:<20} {r['avg_secrecy_rate_bps_hz']:.4f} bps/Hz"
                  + (f"  bound {ub:.4f}" if ub is not None else "")
                  + f"  {r['status']}  verified={r['verified']}")
    return rows


def readme_block(rows: list[dict], longer: list[dict]) -> str:
    """The docs' table of the global method on the paper scenario, from the JSON (block
    ``global-paper`` of `docs_blocks`)."""
    out = ["| M = 4 (paper) | value [bps/Hz] | certified bound | gap | status |",
           "| --- | ---: | ---: | ---: | --- |"]
    by_m = {r["antennas"]: r for r in rows}
    prop = {r["scheme"]: r["avg_secrecy_rate_bps_hz"] for r in by_m[4]["results"]}["proposed"]
    for r in by_m[4]["results"]:
        v, ub = r["avg_secrecy_rate_bps_hz"], r.get("upper_bound_bps_hz")
        # a run before the MRT scheme's own bound reported the bound of (P1) (above the
        # proposed value, which an MRT bound of the paper scenario never reaches)
        if r["scheme"] == "mrt" and (r.get("bound_source") or ub >= prop):
            out.append(f"| mrt | {v:.4f} | {ub:.4f} (the bound of (P1)) | – | {r['status']} |")
            continue
        pct = 100 * (ub - v) / v
        out.append(f"| {r['scheme']} | {v:.4f} | {ub:.4f} | {pct:.{2 if pct < 1 else 1}f} % "
                   f"| {r['status']} |")
    text = "\n".join(out) + "\n\n"
    m8 = {r["scheme"]: r for r in by_m[8]["results"]}
    p8 = m8["proposed"]
    text += (f"Wall time {by_m[4]['wall_time_s']:.1f} s for the four schemes at M = 4 "
             f"(required: at most {TIME_FLOOR_S[4]:.0f} s) and {by_m[8]['wall_time_s']:.1f} s at "
             f"M = 8 (required: at most {TIME_FLOOR_S[8]:.0f} s; proposed "
             f"{p8['avg_secrecy_rate_bps_hz']:.4f} against a bound of "
             f"{p8['upper_bound_bps_hz']:.4f}, "
             f"{100 * (p8['upper_bound_bps_hz'] / p8['avg_secrecy_rate_bps_hz'] - 1):.1f} %), "
             + ("with the default work budget of the bound (cells and pixel elements, no "
                "wall-clock limit)." if by_m[4].get("time_limit_s") is None else
                f"with a wall-clock budget of {by_m[4]['time_limit_s']:g} s of bound per "
                "scheme."))
    for rec in longer:
        parts = [f"{r['scheme']} {r['upper_bound_bps_hz']:.4f} "
                 f"({100 * (r['upper_bound_bps_hz'] / r['avg_secrecy_rate_bps_hz'] - 1):.1f} %)"
                 for r in rec["results"] if r.get("upper_bound_bps_hz") is not None]
        text += (f" With `time_limit_s = {rec['time_limit_s']:g}` the M = 4 bounds reach "
                 + ", ".join(parts) + f" ({rec['wall_time_s']:.0f} s wall).")
    return text + "\n"


#: Speed factors of ``--speed``.
SPEED_FACTORS = (1.0, 1.02, 1.04)


def speed_case() -> list[dict]:
    """The global value of the proposed scheme (no bound) with v_max scaled by each of
    `SPEED_FACTORS`: how much a trajectory allowed to fly faster gains, which is what the cell
    DP's links (squares at most V_max apart, so paths of cells of side s fly up to
    V_max + sqrt(2) s per slot) give away."""
    import dataclasses

    from nlp_isac.core.scenario import Scenario
    from nlp_isac.methods.api import solve

    base = Scenario()
    rows = []
    for f in SPEED_FACTORS:
        sc = dataclasses.replace(base, v_max_m_s=base.v_max_m_s * f)
        res = solve(sc, "proposed", "global", options={"global": {"bound": False}})
        rows.append({"speed_factor": f, "v_step_m": sc.v_step_m, "verified": res.verified,
                     "avg_secrecy_rate_bps_hz": float(res.objective)})
        print(f"  v_max x {f:g}: {res.objective:.4f} bps/Hz (verified={res.verified})")
    return rows


def speed_sentence(rows: list[dict]) -> str:
    base = rows[0]["avg_secrecy_rate_bps_hz"]
    parts = [f"{100 * (r['speed_factor'] - 1):.0f} % faster: {r['avg_secrecy_rate_bps_hz']:.4f}"
             f" (+{100 * (r['avg_secrecy_rate_bps_hz'] / base - 1):.1f} %)" for r in rows[1:]]
    return (" The global value of the proposed scheme with a faster UAV (`--speed`): "
            + ", ".join(parts) + f", against {base:.4f}.")


#: Values of the paper scenario's designs that ``--work`` bounds (`BEST_KNOWN`, as the
#: default run finds them), bps/Hz.
WORK_INCUMBENT = {"proposed": 3.3010487487620193, "no_sensing_security": 3.3033057675899298}


def work_case(cells: int, pixel_elements: float) -> list[dict]:
    """The bound alone (`globalopt.method._bound`, the default run's) of the paper scenario
    beside the default run's values, for proposed and no_sensing_security, with a budget of
    ``cells`` cell bounds and ``pixel_elements``: per round the bound and the cells evaluated
    (the gap closing against work), and the work done. Seconds are CPU seconds of this
    process (`time.process_time`), a stand-in for a quiet machine's wall time."""
    from nlp_isac.core.scenario import Scenario
    from nlp_isac.core.schemes import SCHEMES
    from nlp_isac.methods.globalopt import method as gm

    sc, rows = Scenario(), []
    for scheme, value in WORK_INCUMBENT.items():
        opts = gm.GlobalOptions(bound_cells=cells, pixel_elements=pixel_elements)
        t0 = time.process_time()
        bd = gm._bound(sc, SCHEMES[scheme], value, opts)
        cpu = time.process_time() - t0
        stats = gm._bound_stats(bd)
        rows.append({"scheme": scheme, "value_bps_hz": value, "cpu_s": cpu,
                     "upper_bound_bps_hz": stats["upper_bound_bps_hz"],
                     "history": stats["bound_history"],
                     "history_cells": stats["bound_history_cells"],
                     "work": stats["bound_work"]})
        gap = 100 * (stats["upper_bound_bps_hz"] / value - 1)
        print(f"  {scheme:<20} bound {stats['upper_bound_bps_hz']:.4f}  gap {gap:.2f} %  "
              f"CPU {cpu:.1f} s  {stats['bound_work']}")
    return rows


#: The ``--work`` data file the docs' figure and block read.
WORK_FILE = Path("data/bench_global_work.json")
#: The figure of the bound against work.
WORK_FIGURE = Path("docs/studies/global_bound_work.png")


def work_figure(rows: list[dict], out: Path) -> None:
    """The gap (bound over value, minus 1) against the cells evaluated, round by round, one
    line per scheme; the last point of each line is the pixel DP's (same cells)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.0, 3.2), dpi=150)
    for k, (r, mark) in enumerate(zip(rows, ("o", "s"), strict=False)):
        gap = [100 * (b / r["value_bps_hz"] - 1) for b in r["history"]]
        cells = r["history_cells"]
        pixels = r["work"]["pixel_m"] is not None and len(gap) > 1 and cells[-1] == cells[-2]
        last = len(gap) - 1 if pixels else len(gap)
        line, = ax.plot(cells[:last], gap[:last], marker=mark, ms=4,
                        label=f"{r['scheme']}, cell DP per round")
        if pixels:
            ax.plot(cells[-2:], gap[-2:], color=line.get_color(), ls=":")
            ax.plot(cells[-1:], gap[-1:], marker="*", ms=9, ls="none",
                    color=line.get_color(),
                    label=f"{r['scheme']}, pixel DP ({r['work']['pixel_m']:.2f} m)"
                    if k == 0 else f"{r['scheme']}, pixel DP")
    ax.axhline(1.0, color="0.5", lw=0.8, ls="--", label="1 %")
    ax.set_xlabel("cell bounds computed (initial cells and refinement)")
    ax.set_ylabel("certified gap (%)")
    ax.set_ylim(0.0, 1.45 * max(100 * (r["history"][0] / r["value_bps_hz"] - 1) for r in rows))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)


def work_block(rows: list[dict]) -> str:
    """The docs' sentence of the ``--work`` run (block ``global-work`` of `docs_blocks`)."""
    w = rows[0]["work"]
    parts = []
    for r in rows:
        first, last = r["history"][0], r["upper_bound_bps_hz"]
        parts.append(f"{r['scheme']} from {100 * (first / r['value_bps_hz'] - 1):.1f} % "
                     f"(initial cells) to {100 * (last / r['value_bps_hz'] - 1):.2f} % "
                     f"({r['work']['rounds']} rounds, {r['work']['cells_evaluated']} cell "
                     f"bounds, pixels of {r['work']['pixel_m']:.2f} m, {r['cpu_s']:.0f} CPU s)")
    return (f"With a budget of {w['cell_budget']} refined cells and {w['pixel_budget']:.1e} "
            "pixel elements per scheme, the gap closes " + "; ".join(parts) + ".\n")


#: The default run of the paper scenario (``--record``).
DEFAULT_FILE = Path("data/bench_global_default.json")
#: Gap floors of the default run, relative.
GAP_FLOOR = {"proposed": 0.01, "no_sensing_security": 0.02}


def record_default(h5: Path, wall_s: float, cpu_s: float) -> list[dict]:
    """Rows of a default ``nlp-isac run --method global`` of the paper scenario, read from its
    results file ``h5`` (the value, the bound and the bound's work per scheme), with the
    whole process's wall and CPU seconds as ``farm-bench`` measured them (median)."""
    from nlp_isac.io.results_file import read_results

    _, results = read_results(h5)
    rows = []
    order = ("proposed", "no_sensing_security", "straight_flight", "mrt")
    for (scheme, _method), r in sorted(results.items(), key=lambda kv: order.index(kv[0][0])):
        st = r.stats
        rows.append({"scheme": scheme, "value_bps_hz": float(r.objective),
                     "upper_bound_bps_hz": st.get("upper_bound_bps_hz"),
                     "status": str(r.status), "verified": bool(r.verified),
                     "bound_work": st.get("bound_work"), "bound_source": st.get("bound_source")})
    return [{"wall_time_s": wall_s, "cpu_time_s": cpu_s, "results": rows}]


def default_block(rec: dict) -> str:
    """The docs' table of the default run (block ``global-default`` of `docs_blocks`)."""
    out = ["| scheme | value [bps/Hz] | certified bound | gap | floor | work of the bound |",
           "| --- | ---: | ---: | ---: | ---: | --- |"]
    for r in rec["results"]:
        v, ub, w = r["value_bps_hz"], r["upper_bound_bps_hz"], r["bound_work"]
        if r["scheme"] == "mrt" and r.get("bound_source"):   # a run before its own bound
            out.append(f"| mrt | {v:.4f} | {ub:.4f} (the bound of (P1)) | – | – | – |")
            continue
        gap = (ub - v) / v
        floor = GAP_FLOOR.get(r["scheme"])
        work = ("per slot" if w is None else f"{w['rounds']} rounds, {w['cells_evaluated']} "
                f"cells, {w['sdps']} SDPs, pixels {w['pixel_m']:.2f} m"
                + (" (closed-form cells)" if r["scheme"] == "mrt" else ""))
        out.append(f"| {r['scheme']} | {v:.4f} | {ub:.4f} | {100 * gap:.2f} % | "
                   + ("–" if floor is None else f"{100 * floor:.0f} % "
                      + ("(met)" if gap <= floor else "(not met)"))
                   + f" | {work} |")
    return ("\n".join(out) + f"\n\nThe whole `nlp-isac run --method global` took "
            f"{rec['cpu_time_s']:.0f} CPU seconds and {rec['wall_time_s']:.0f} s of wall time "
            + ("on a quiet machine (wall within 10 % of CPU)"
               if rec["wall_time_s"] <= 1.1 * rec["cpu_time_s"] else
               "on a machine shared with other jobs, where the CPU time is the closer measure "
               "of a quiet machine's wall time")
            + f" (floor: {TIME_FLOOR_S[4]:.0f} s, quiet: "
            + ("met" if min(rec["wall_time_s"], rec["cpu_time_s"]) <= TIME_FLOOR_S[4]
               else "not met") + ").\n")


#: The determinism check (``--determinism``).
DETERMINISM_FILE = Path("data/bench_global_determinism.json")
#: Relative difference of the values and bounds that the determinism floor admits.
DETERMINISM_RTOL = 1e-12


def determinism_case(workdir: Path) -> list[dict]:
    """The default ``run --method global`` of the paper scenario twice: on the machine as it
    is, then with one more CPU-bound process per core (busy loops, killed after the run). A row
    per run, with the load average before it and every scheme's value and bound at full
    precision."""
    import os

    rows = []
    for i, load in enumerate(("as the machine was", "with one more CPU-bound job per core")):
        folder = workdir / f"run{i}"       # its own results file
        folder.mkdir()
        hogs = [] if load == "as the machine was" else [
            subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(os.cpu_count() or 1)]
        try:
            before = os.getloadavg()[0]
            rec = run(4, folder)
        finally:
            for h in hogs:
                h.kill()
                h.wait()
        rows.append({"load": load, "hogs": len(hogs), "loadavg_1min_before": before,
                     "wall_time_s": rec["wall_time_s"],
                     "results": [{k: r.get(k) for k in ("scheme", "avg_secrecy_rate_bps_hz",
                                                          "upper_bound_bps_hz", "status",
                                                          "verified")}
                                 for r in rec["results"]]})
        print(f"{load}: wall {rec['wall_time_s']:.1f} s")
    return rows


def determinism_differences(rows: list[dict]) -> dict[str, float]:
    """Per scheme, the largest relative difference of the value and the bound between the
    runs of `determinism_case` (0.0: bit-identical)."""
    out: dict[str, float] = {}
    by_run = [{r["scheme"]: r for r in row["results"]} for row in rows]
    for scheme in by_run[0]:
        worst = 0.0
        for key in ("avg_secrecy_rate_bps_hz", "upper_bound_bps_hz"):
            vals = [run[scheme][key] for run in by_run]
            if any(v is None for v in vals):
                if not all(v is None for v in vals):
                    worst = float("inf")
                continue
            worst = max(worst, max(abs(v - vals[0]) / max(abs(vals[0]), 1e-300) for v in vals))
        out[scheme] = worst
    return out


def determinism_block(rows: list[dict]) -> str:
    """The docs' sentence of the determinism check (block ``global-determinism``)."""
    diff = determinism_differences(rows)
    worst = max(diff.values())
    walls = "; ".join(f"{r['wall_time_s']:.0f} s {r['load']} (1-minute load "
                      f"{r['loadavg_1min_before']:.1f} before it)" for r in rows)
    same = ("bit-identical" if worst == 0.0 else
            f"the same to {worst:.1e} (relative)" if worst <= DETERMINISM_RTOL else
            f"different by up to {worst:.1e} (relative)")
    verdict = "met" if worst <= DETERMINISM_RTOL else "not met"
    return (f"The default run of the paper scenario, twice (wall {walls}), gave values and "
            f"bounds of all {len(diff)} schemes that are {same} (floor: "
            f"{DETERMINISM_RTOL:.0e}, {verdict}).\n")


def write_rows(path: Path, rows: list[dict]) -> None:
    """Write ``rows`` with this run's provenance (a list cannot hold a ``"provenance"``
    key, so the file is ``{"rows": rows, "provenance": ...}``)."""
    from nlp_isac.io import provenance

    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(provenance.stamp({"rows": rows}), indent=1) + "\n",
                    encoding="utf-8")


def read_rows(path: Path) -> list[dict]:
    """The rows of a file of `write_rows`, or of an older one (the bare list)."""
    doc = json.loads(path.read_text(encoding="utf-8"))
    return doc["rows"] if isinstance(doc, dict) else doc


def main() -> int:
    if "--readme" in sys.argv:
        import docs_blocks

        for page in docs_blocks.write({"global-paper"}):
            print(f"wrote {page}")
        return 0
    if "--work" in sys.argv:
        i = sys.argv.index("--work")
        cells, elements = int(sys.argv[i + 1]), float(sys.argv[i + 2])
        rows = work_case(cells, elements)
        write_rows(WORK_FILE, rows)
        work_figure(rows, WORK_FIGURE)
        return 0
    if "--record" in sys.argv:
        i = sys.argv.index("--record")
        write_rows(DEFAULT_FILE, record_default(Path(sys.argv[i + 1]), float(sys.argv[i + 2]),
                                                float(sys.argv[i + 3])))
        return 0
    if "--figure" in sys.argv:
        work_figure(read_rows(WORK_FILE), WORK_FIGURE)
        return 0
    if "--determinism" in sys.argv:
        with tempfile.TemporaryDirectory() as tmp:
            rows = determinism_case(Path(tmp))
        write_rows(DETERMINISM_FILE, rows)
        print(determinism_block(rows), end="")
        return 0 if max(determinism_differences(rows).values()) <= DETERMINISM_RTOL else 1
    if "--speed" in sys.argv:
        write_rows(Path("data/bench_global_speed.json"), speed_case())
        return 0
    if "--time-limit" in sys.argv:
        limit = float(sys.argv[sys.argv.index("--time-limit") + 1])
        with tempfile.TemporaryDirectory() as tmp:
            rec = run(4, Path(tmp), schemes="proposed,no_sensing_security", time_limit_s=limit)
        rec["time_limit_s"] = limit
        for r in rec["results"]:
            print(f"  {r['scheme']:<20} {r['avg_secrecy_rate_bps_hz']:.4f}  bound "
                  f"{r.get('upper_bound_bps_hz')}")
        write_rows(Path("data/bench_global_longer.json"), [rec])
        return 0
    if "--nodes" in sys.argv:
        with tempfile.TemporaryDirectory() as tmp:
            rows = nodes_case(Path(tmp))
        write_rows(Path("data/bench_global_nodes.json"), rows)
        return 0
    store = Path(sys.argv[sys.argv.index("--store") + 1]) if "--store" in sys.argv else None
    rows = []
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        for M in (4, 8):
            rec = run(M, Path(tmp), store if M == 4 else None)
            rows.append(rec)
            print(f"M = {M}: wall {rec['wall_time_s']:.1f} s (floor {TIME_FLOOR_S[M]:.0f} s)")
            ok &= rec["wall_time_s"] <= TIME_FLOOR_S[M]
            for r in rec["results"]:
                ub = r.get("upper_bound_bps_hz")
                v = r["avg_secrecy_rate_bps_hz"]
                gap = (ub - v) / v if ub is not None and v else float("nan")
                line = (f"  {r['scheme']:<20} {v:.4f} bps/Hz  bound {ub:.4f}  gap {100 * gap:.2f} %"
                        f"  {r['status']}  verified={r['verified']}")
                if M == 4 and r["scheme"] in BEST_KNOWN:
                    meets = v >= BEST_KNOWN[r["scheme"]] - 5e-5
                    ok &= meets
                    verdict = "ok" if meets else "BELOW"
                    line += f"  (best known {BEST_KNOWN[r['scheme']]}: {verdict})"
                print(line)
    write_rows(Path("data/bench_global.json"), rows)
    print("floors met" if ok else "some floors missed")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
