"""Continuation against cold starts: one sweep along a varied field solved twice, once with
``--continuation`` (each point starts from the verified design of the point before it) and
once cold, on the same runs.

Writes a JSON (provenance-stamped) with, per point, the mean rate of both, the smallest
paired difference (continuation - cold), the summed solve times and outer iterations;
prints a table.

Usage::

    python scripts/sweep_continuation.py --runs 5 --out data/sweep_continuation.json
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from nlp_isac.core.scenario import Scenario
from nlp_isac.io import provenance
from nlp_isac.study import sweep
from nlp_isac.study.data import SweepConfig


def measure(runs: int, method: str, field: str, values: tuple[float, ...],
            folder: Path) -> dict:
    """Both sweeps of ``field`` = ``values`` (M = 4, the paper's scenario, proposed)."""
    out: dict = {"field": field, "values": list(values), "method": method, "runs": runs}
    data = {}
    for name, cont in (("cold", None), ("continuation", field)):
        cfg = SweepConfig(antennas=(4,), runs=runs, seed=1, base=Scenario(),
                          schemes=("proposed",), methods=(method,),
                          vary=((field, values),), continuation=cont)
        data[name] = sweep.run_sweep(cfg, folder / f"{name}.h5")
    cold, cont = data["cold"], data["continuation"]
    x, y = cold.rates[0, 0], cont.rates[0, 0]  # (P, R)
    out["points"] = [{"value": v, "cold_mean": float(np.nanmean(x[p])),
                      "continuation_mean": float(np.nanmean(y[p])),
                      "least_difference": float(np.nanmin(y[p] - x[p])),
                      "cold_solve_s": float(np.nansum(cold.solve_times[0, 0, p])),
                      "continuation_solve_s": float(np.nansum(cont.solve_times[0, 0, p]))}
                     for p, v in enumerate(values)]
    out["cold_solve_s"] = float(np.nansum(cold.solve_times))
    out["continuation_solve_s"] = float(np.nansum(cont.solve_times))
    out["time_ratio"] = out["continuation_solve_s"] / out["cold_solve_s"]
    # outer iterations: a measure of the work that a busy machine does not distort
    out["cold_iterations"] = int(cold.iteration_counts.sum())
    out["continuation_iterations"] = int(cont.iteration_counts.sum())
    out["below_cold"] = int(np.sum(y < x - 1e-9))
    out["pairs"] = int(np.sum(np.isfinite(x) & np.isfinite(y)))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--method", default="ao")
    ap.add_argument("--field", default="p_max_w")
    ap.add_argument("--values", default="0.25,0.5,1,2")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    values = tuple(float(v) for v in args.values.split(","))
    with tempfile.TemporaryDirectory() as tmp:
        res = measure(args.runs, args.method, args.field, values, Path(tmp))
    print(f"{args.field:>10} {'cold':>8} {'cont.':>8} {'least diff':>11} {'cold s':>8} "
          f"{'cont. s':>8}")
    for pt in res["points"]:
        print(f"{pt['value']:>10g} {pt['cold_mean']:>8.4f} {pt['continuation_mean']:>8.4f} "
              f"{pt['least_difference']:>+11.2e} {pt['cold_solve_s']:>8.1f} "
              f"{pt['continuation_solve_s']:>8.1f}")
    print(f"time ratio (continuation / cold) {res['time_ratio']:.3f}, iterations "
          f"{res['continuation_iterations']} / {res['cold_iterations']}; "
          f"{res['below_cold']} of {res['pairs']} paired runs below the cold start")
    if args.out:
        args.out.write_text(json.dumps(provenance.stamp(res), indent=1) + "\n",
                            encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
