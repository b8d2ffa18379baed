"""Measure the speed-up of a local process pool on the same Monte Carlo sweep.

Runs one sweep (default: the paper's M = 4, 6, ..., 18 with 20 runs, all four schemes, AO)
from scratch once per worker count (default 1 and 2 local worker processes, one BLAS thread
each), checks that every run gives the same numbers, and writes the wall times, the speed-up
and the time per instance per M to a JSON file (with the versions and git commit under
``"provenance"``) and a markdown table.

Usage::

    /work/venv/bin/python scripts/sweep_speedup.py                  # ~30 min on 2 cores
    /work/venv/bin/python scripts/sweep_speedup.py --antennas 4 --runs 20 --out /tmp/s.json

The wall time includes starting the pool and each worker's first solve (imports and cvxpy
compilation, ~10-20 s per worker), as a user sees it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from nlp_isac import __version__
from nlp_isac.cli.commands.common import SweepProgress, parse_int_list, setup_logging
from nlp_isac.io import provenance
from nlp_isac.study import executors, sweep
from nlp_isac.study.analysis import timing_table
from nlp_isac.study.data import SweepConfig, SweepData


def measure(cfg: SweepConfig, workers: int, folder: Path
            ) -> tuple[float, SweepData]:
    """Wall time (s) of the whole sweep on ``workers`` local processes, and its data."""
    out = folder / f"speedup_w{workers}.h5"
    if out.exists():
        out.unlink()
    t0 = time.perf_counter()
    with executors.local_process_pool(workers) as ex:
        data = sweep.run_sweep(cfg, out, executor=ex, progress=SweepProgress(bar=False))
    return time.perf_counter() - t0, data


def render_markdown(result: dict) -> str:
    """The markdown table of a result of `main` (also from its JSON file)."""
    sw, diff = result["sweep"], result["differences"]
    walls = {int(w): t for w, t in result["wall_time_s"].items()}
    first = walls[min(walls)]
    same = result["same_numbers"]
    note = ("" if same else f" (largest relative difference of a run {diff['max_relative']:.2g},"
            f" {diff['fraction_above_1e-6']:.0%} of the runs differ by more than 1e-6)")
    lines = [f"# Sweep speed-up ({result['created_utc']}, {result['machine']['cpus']} CPUs)",
             "", f"Sweep: M = {','.join(map(str, sw['antennas']))}, {sw['runs']} runs, "
             f"{sw['instances']} instances, schemes {', '.join(sw['schemes'])}, method "
             f"{sw['method']}, seed {sw['seed']}; identical numbers for every worker count: "
             f"{same}{note}.", "",
             "| workers | wall time (s) | speed-up | 1-min load before / after |",
             "| --- | --- | --- | --- |"]
    for w in sorted(walls):
        la = result["load_average_1min_before_after"][str(w)]
        lines.append(f"| {w} | {walls[w]:.1f} | {first / walls[w]:.2f}x | "
                     f"{la[0]:.2f} / {la[1]:.2f} |")
    t = result["time_per_instance_s"]
    lines += ["", "Time per instance (all four schemes, one worker process, wall time on "
              "the worker):", "", "| M | instances | median (s) | mean (s) | max (s) |",
              "| --- | --- | --- | --- | --- |"]
    for i, m in enumerate(t["antennas"]):
        lines.append(f"| {m} | {t['n'][i]} | {t['median_s'][i]:.1f} | {t['mean_s'][i]:.1f} | "
                     f"{t['max_s'][i]:.1f} |")
    proj = result["projected_paper_sweep_serial_s"]
    most = max(walls)
    speedup = first / walls[most]
    lines += ["", f"Projected {result['projected_paper_sweep_runs']}-run sweep at these M: "
              f"{proj / 3600:.2f} h on one worker, {proj / speedup / 3600:.2f} h on {most} "
              f"workers at the measured {speedup:.2f}x."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--antennas", default="4,6,...,18")
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--method", default="ao")
    p.add_argument("--workers", default="1,2", help="worker counts to compare")
    p.add_argument("--out", type=Path, default=Path("data/sweep_speedup.json"),
                   help="JSON output; a .md table is written next to it")
    p.add_argument("--keep", type=Path, default=None,
                   help="folder for the sweep files (default: a temporary folder)")
    p.add_argument("--render", type=Path, default=None, metavar="JSON",
                   help="only rewrite the markdown table of an earlier JSON result")
    args = p.parse_args(argv)
    setup_logging(args)
    if args.render is not None:
        result = json.loads(args.render.read_text(encoding="utf-8"))
        text = render_markdown(result)
        args.render.with_suffix(".md").write_text(text, encoding="utf-8")
        print(text, end="")
        return 0
    cfg = SweepConfig(antennas=parse_int_list(args.antennas), runs=args.runs,
                              seed=args.seed, method=args.method)
    cfg.validate()
    counts = [int(w) for w in args.workers.split(",")]
    tmp = None
    if args.keep is None:
        tmp = tempfile.TemporaryDirectory()
        folder = Path(tmp.name)
    else:
        folder = args.keep
        folder.mkdir(parents=True, exist_ok=True)
    walls: dict[int, float] = {}
    datas: dict[int, SweepData] = {}
    loads: dict[int, list[float]] = {}
    for w in counts:
        print(f"speedup: {w} worker(s) ...", file=sys.stderr, flush=True)
        l0 = os.getloadavg()[0]
        walls[w], datas[w] = measure(cfg, w, folder)
        loads[w] = [l0, os.getloadavg()[0]]
        print(f"speedup: {w} worker(s): {walls[w]:.1f} s", file=sys.stderr, flush=True)
    ref = datas[counts[0]]
    same = all(np.allclose(d.rate_bps_hz, ref.rate_bps_hz, rtol=1e-6, atol=1e-9,
                           equal_nan=True) and np.array_equal(d.status, ref.status)
               for d in datas.values())
    rel = np.zeros_like(ref.rate_bps_hz)
    for d in datas.values():
        diff = np.abs(d.rate_bps_hz - ref.rate_bps_hz) / np.maximum(1.0, np.abs(
            ref.rate_bps_hz))
        rel = np.fmax(rel, diff)
    finite = np.isfinite(rel)
    differences = {
        "max_relative": float(rel[finite].max()) if finite.any() else 0.0,
        "fraction_above_1e-6": float(np.mean(rel[finite] > 1e-6)) if finite.any() else 0.0,
        "mean_rate_change_per_scheme_bps_hz": {
            s: float(np.nanmean(datas[counts[-1]].rate_bps_hz[i] - ref.rate_bps_hz[i]))
            for i, s in enumerate(ref.schemes)},
    }
    base = walls[counts[0]]
    timing = timing_table(ref, runs=100)
    result = {
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "nlp_isac_version": __version__,
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                    "python": platform.python_version()},
        "sweep": {"antennas": list(cfg.antennas), "runs": cfg.runs, "seed": cfg.seed,
                  "schemes": list(cfg.schemes), "method": cfg.method,
                  "instances": len(cfg.antennas) * cfg.runs},
        "wall_time_s": {str(w): walls[w] for w in counts},
        "speedup_vs_first": {str(w): base / walls[w] for w in counts},
        "load_average_1min_before_after": {str(w): loads[w] for w in counts},
        "same_numbers": bool(same),
        "differences": differences,
        "time_per_instance_s": {k: timing[k] for k in ("antennas", "n", "median_s", "mean_s",
                                                        "max_s")},
        "projected_paper_sweep_serial_s": timing["projected_serial_s"],
        "projected_paper_sweep_runs": 100,
        "status_counts": ref.counts(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(provenance.stamp(result), indent=2) + "\n",
                        encoding="utf-8")
    text = render_markdown(result)
    args.out.with_suffix(".md").write_text(text, encoding="utf-8")
    print(text, end="")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
