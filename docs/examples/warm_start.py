"""Worked example: a warm-start study along the power budget.

Solve the proposed scheme by the AO at each power budget P_max, once from the default
start (cold) and once from the verified design of the previous budget (warm), and compare
values, outer iterations and times. The AO never returns less than a verified start, and
a design that met the constraints at a lower budget still meets them at a higher one, so
along increasing P_max the warm start is feasible and the warm value is at least the
previous point's.

    python docs/examples/warm_start.py                  # the paper's scenario, 5 budgets
    python docs/examples/warm_start.py --quick          # 8 slots, 3 budgets (a test runs it)
    python docs/examples/warm_start.py --out study.json # also write the numbers as JSON
"""

from __future__ import annotations

import argparse
import json
import time

import nlp_isac
from nlp_isac.io.provenance import provenance


def study(sc: nlp_isac.Scenario, budgets: list[float]) -> list[dict]:
    rows, previous = [], None
    for p_max in budgets:
        point = sc.replace(p_max_w=p_max)
        t0 = time.perf_counter()
        cold = nlp_isac.solve(point, "proposed", "ao")
        t_cold = time.perf_counter() - t0
        t0 = time.perf_counter()
        warm = nlp_isac.solve(point, "proposed", "ao", warm_start=previous) \
            if previous is not None else cold
        t_warm = time.perf_counter() - t0 if previous is not None else t_cold
        assert cold.verified and warm.verified, (cold.message, warm.message)
        rows.append({"p_max_w": p_max, "cold_bps_hz": cold.objective,
                     "warm_bps_hz": warm.objective, "cold_iterations": cold.iterations,
                     "warm_iterations": warm.iterations, "cold_s": t_cold, "warm_s": t_warm})
        previous = warm
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="8 slots, 3 budgets")
    ap.add_argument("--out", default=None, help="write the rows and provenance as JSON")
    args = ap.parse_args()
    sc = nlp_isac.Scenario(slots=8) if args.quick else nlp_isac.paper_scenario()
    budgets = [0.5, 1.0, 2.0] if args.quick else [0.25, 0.5, 1.0, 2.0, 4.0]
    rows = study(sc, budgets)
    print(f"{'P_max [W]':>10} {'cold':>8} {'warm':>8} {'iter cold':>10} {'iter warm':>10}")
    for r in rows:
        print(f"{r['p_max_w']:>10g} {r['cold_bps_hz']:>8.4f} {r['warm_bps_hz']:>8.4f} "
              f"{r['cold_iterations']:>10d} {r['warm_iterations']:>10d}")
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            json.dump({"scenario": sc.to_dict(), "rows": rows, "provenance": provenance()},
                      fh, indent=1)


if __name__ == "__main__":
    main()
