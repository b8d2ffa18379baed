"""Floors of the global method (issue 7) on the paper scenario, M = 4 and M = 8.

Runs ``nlp-isac run --method global --json`` in a fresh process (wall time includes imports)
for all four schemes, checks the values against the best known ones, and reports the
certified gap. Writes ``data/bench_global.json``.

    python scripts/bench_global.py            # M = 4 and M = 8
    python scripts/bench_global.py --store data/paper_results.h5   # M = 4 results kept there
    python scripts/bench_global.py --nodes    # instead, issue 9's case: two targets, two
                                              # eavesdroppers (one with a 5 m error disk)

The ``--nodes`` case has no floor of its own: it reports the value, the certified bound and
the wall time (``nlp-isac run --method global``, schemes proposed and straight_flight) beside
``joint_nlp`` on the same scenario, and writes ``data/bench_global_nodes.json``.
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
        method: str = "global", schemes: str | None = None) -> dict:
    """``nlp-isac run --method global`` at M = antennas (the paper's scenario otherwise, or
    ``toml_text``); with ``store`` the results are appended to that results file instead of
    a temporary one."""
    toml = workdir / f"m{antennas}_{method}.toml"
    toml.write_text(f"antennas = {antennas}\n{toml_text}", encoding="utf-8")
    out = store if store is not None else workdir / f"m{antennas}_{method}.h5"
    extra = ["--append"] if store is not None and store.exists() else []
    if schemes:
        extra += ["--schemes", schemes]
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


def main() -> int:
    if "--nodes" in sys.argv:
        with tempfile.TemporaryDirectory() as tmp:
            rows = nodes_case(Path(tmp))
        Path("data").mkdir(exist_ok=True)
        Path("data/bench_global_nodes.json").write_text(json.dumps(rows, indent=1) + "\n",
                                                        encoding="utf-8")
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
    Path("data").mkdir(exist_ok=True)
    Path("data/bench_global.json").write_text(json.dumps(rows, indent=1) + "\n",
                                              encoding="utf-8")
    print("floors met" if ok else "some floors missed")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
