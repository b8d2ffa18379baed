"""Worked example: the solution methods across the array size M, against the global bound.

For each M, solve the proposed scheme by the AO, the AO with an IPOPT trajectory step, the
joint NLP from the AO, and `global` (a certified per-position optimum, a DP over the value
map and an upper bound on every design's value). Every value is then a fraction of the
bound: how far each method is, at most, from the best design. A bound is used only where
the global method certifies it.

    python docs/examples/solver_comparison.py            # 12 slots, M = 4, 8, 16
    python docs/examples/solver_comparison.py --quick    # 5 slots, M = 4 (a test runs it)
    python docs/examples/solver_comparison.py --out comparison.json
"""

from __future__ import annotations

import argparse
import json

import nlp_isac
from nlp_isac.io.provenance import provenance

METHODS = ("ao", "ao_ipopt", "joint_nlp_from_ao", "global")


def compare(sc: nlp_isac.Scenario, antennas: list[int], bound_cells: int) -> list[dict]:
    rows = []
    for M in antennas:
        point = sc.replace(antennas=M)
        out = {m: nlp_isac.solve(point, "proposed", m,
                                 options={"global": {"bound_cells": bound_cells}}
                                 if m == "global" else None) for m in METHODS}
        g = out["global"].stats
        bound = g["upper_bound_bps_hz"] if g.get("bound_certified") else float("nan")
        for m, r in out.items():
            rows.append({"antennas": M, "method": m, "verified": r.verified,
                         "value_bps_hz": r.objective, "time_s": r.solve_time_s,
                         "bound_bps_hz": bound, "of_bound": r.objective / bound})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="5 slots, M = 4, a small bound budget")
    ap.add_argument("--out", default=None, help="write the rows and provenance as JSON")
    args = ap.parse_args()
    sc = nlp_isac.Scenario(slots=5 if args.quick else 12)
    rows = compare(sc, [4] if args.quick else [4, 8, 16], 100 if args.quick else 2000)
    print(f"{'M':>3} {'method':<18} {'value':>8} {'of bound':>9} {'time [s]':>9}")
    for r in rows:
        print(f"{r['antennas']:>3} {r['method']:<18} {r['value_bps_hz']:>8.4f} "
              f"{r['of_bound']:>9.4f} {r['time_s']:>9.2f}")
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            json.dump({"scenario": sc.to_dict(), "rows": rows, "provenance": provenance()},
                      fh, indent=1)


if __name__ == "__main__":
    main()
