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
    for r in by_m[4]["results"]:
        v, ub = r["avg_secrecy_rate_bps_hz"], r.get("upper_bound_bps_hz")
        if r["scheme"] == "mrt":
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
             f"with the default `time_limit_s` of the bound (15 s per scheme).")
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
