"""How far every method is from the best design: value / global value and value / bound.

Random scenarios (nodes uniform in [200,400]x[400,600] m, `nlp_isac.core.scenario.random_scenario`,
the sweep's generator) at M = 4 and M = 8; every method on every scheme it applies to. For
each instance it stores the verified value of every (scheme, method), and the global method's
upper bound. Writes

* ``data/optimality_gap.h5``: datasets ``value_bps_hz`` (antennas, run, scheme, method) and
  ``bound_bps_hz`` (antennas, run, scheme), NaN where not run or not verified;
* ``data/optimality_gap.png``: histograms of value / global and value / bound per method;
* ``data/optimality_gap.md``: the summary table (the docs: blocks ``gap-m4``, ``gap-m8``).

The study is resumable: instances already in the HDF5 file are kept (same seed and sizes), and
the file is rewritten atomically after every instance. Its root attributes hold the versions
and git commit (`nlp_isac.io.provenance`) of the last write and, in ``created_provenance_json``,
of the first (a resumed study may run on newer versions).

    python scripts/optimality_gap.py --runs 20 --antennas 4,8 --seed 1
    python scripts/optimality_gap.py --runs 10 --antennas 4 --targets 2 --eavesdroppers 2 \
        --error-m 5 --out data/optimality_gap_nodes.h5     # several nodes and error disks

Methods that do not honour a scenario's features (``ao`` with error disks) are recorded as
not run (NaN) for it.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import h5py
import numpy as np

from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.scenario import Scenario, random_scenario
from nlp_isac.io import provenance
from nlp_isac.methods.api import methods, solve_schemes
from nlp_isac.methods.registry import check_features

SCHEMES = ("proposed", "no_sensing_security", "straight_flight", "mrt")
METHODS = ("ao", "ao_ipopt", "joint_nlp", "joint_nlp_from_ao", "global")


def _honours(sc: Scenario, method: str, scheme: str) -> bool:
    """Whether ``method`` honours every feature of ``sc`` for ``scheme``."""
    try:
        check_features(sc, method, scheme)
    except ScenarioError:
        return False
    return True


def solve_instance(sc: Scenario, global_time_s: float) -> tuple[np.ndarray, np.ndarray,
                                                                 dict[str, float]]:
    """(value (scheme, method), bound (scheme,), seconds per method) of one scenario."""
    table = methods()
    value = np.full((len(SCHEMES), len(METHODS)), np.nan)
    bound = np.full(len(SCHEMES), np.nan)
    times: dict[str, float] = {}
    for j, method in enumerate(METHODS):
        schemes = [s for s in SCHEMES if s in table[method].schemes and _honours(sc, method, s)]
        if not schemes:
            continue
        opts = {"global": {"time_limit_s": global_time_s}} if method == "global" else None
        t0 = time.perf_counter()
        res = solve_schemes(sc, schemes, method, options=opts, infeasible="record")
        times[method] = time.perf_counter() - t0
        for i, s in enumerate(SCHEMES):
            r = res.get(s)
            if r is not None and r.verified:
                value[i, j] = r.objective
                if method == "global" and r.stats.get("bound_certified"):
                    bound[i] = float(r.stats["upper_bound_bps_hz"])
    return value, bound, times


#: The study's attributes besides its sizes, with the values files written before they
#: existed hold (one target, one exactly known eavesdropper).
NODE_ATTRS = {"targets": 1, "eavesdroppers": 1, "eavesdropper_error_m": 0.0}


def _write(path: Path, seed: int, antennas: list[int], runs: int, nodes: dict[str, float],
           value: np.ndarray, bound: np.ndarray, done: np.ndarray, seconds: np.ndarray,
           created: dict | None) -> None:
    """Rewrite the study; ``created``: the provenance of its first write (None: unknown)."""
    tmp = path.with_name(path.name + ".tmp")
    with h5py.File(tmp, "w") as f:
        f.attrs["format"] = "nlp_isac-optimality-gap"
        f.attrs["seed"] = seed
        provenance.to_attrs(f.attrs, created=created)
        for name, v in nodes.items():
            f.attrs[name] = v
        for name, data in (("antennas", np.array(antennas)), ("run", np.arange(runs)),
                           ("scheme", np.array(SCHEMES, dtype="S")),
                           ("method", np.array(METHODS, dtype="S"))):
            ds = f.create_dataset(name, data=data)
            ds.make_scale(name)
        dims = {"value_bps_hz": ("antennas", "run", "scheme", "method"),
                "bound_bps_hz": ("antennas", "run", "scheme"),
                "done": ("antennas", "run"), "seconds": ("antennas", "run", "method")}
        arrays = {"value_bps_hz": value, "bound_bps_hz": bound, "done": done.astype(np.int8),
                  "seconds": seconds}
        for name, arr in arrays.items():
            ds = f.create_dataset(name, data=arr)
            ds.attrs["units"] = {"value_bps_hz": "bit/s/Hz", "bound_bps_hz": "bit/s/Hz",
                                 "seconds": "s"}.get(name, "1")
            for k, d in enumerate(dims[name]):
                ds.dims[k].attach_scale(f[d])
    os.replace(tmp, path)


def _read(path: Path, seed: int, antennas: list[int], runs: int, nodes: dict[str, float]
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    if not path.exists():
        return None
    with h5py.File(path, "r") as f:
        same_nodes = all(float(f.attrs.get(k, d)) == float(nodes[k])
                         for k, d in NODE_ATTRS.items())
        if (f.attrs.get("format") != "nlp_isac-optimality-gap" or int(f.attrs["seed"]) != seed
                or list(f["antennas"][()]) != antennas or len(f["run"]) != runs
                or not same_nodes):
            sys.exit(f"{path} holds another study; choose another --out")
        return (f["value_bps_hz"][()], f["bound_bps_hz"][()], f["done"][()].astype(bool),
                f["seconds"][()])


def summarize(value: np.ndarray, bound: np.ndarray, done: np.ndarray, antennas: list[int]
              ) -> str:
    """Markdown table: per M, scheme and method, mean and min of value/global, value/bound."""
    g = METHODS.index("global")
    lines = ["| M | scheme | method | n | mean value/global | min value/global | "
             "mean value/bound |", "| ---: | --- | --- | ---: | ---: | ---: | ---: |"]
    for a, M in enumerate(antennas):
        for i, s in enumerate(SCHEMES):
            for j, m in enumerate(METHODS):
                v = value[a, done[a], i, j]
                ref = value[a, done[a], i, g]
                bd = bound[a, done[a], i]
                ok = np.isfinite(v) & np.isfinite(ref) & (ref > 0)
                if not ok.any():
                    continue
                r = v[ok] / ref[ok]
                okb = np.isfinite(v) & np.isfinite(bd) & (bd > 0)
                rb = f"{np.mean(v[okb] / bd[okb]):.3f}" if okb.any() else "–"
                lines.append(f"| {M} | {s} | {m} | {ok.sum()} | {np.mean(r):.4f} | "
                             f"{np.min(r):.4f} | {rb} |")
    return "\n".join(lines) + "\n"


def _shortfall(v: np.ndarray, methods: tuple[str, ...]) -> tuple[float, float]:
    """Mean and largest shortfall (%) of ``methods`` from `global`, proposed and
    no_sensing_security, over the instances of v (runs, scheme, method)."""
    rows = [SCHEMES.index("proposed"), SCHEMES.index("no_sensing_security")]
    ref = v[:, rows, METHODS.index("global")]
    r = np.concatenate([(1.0 - v[:, rows, METHODS.index(m)] / ref).ravel() for m in methods])
    r = r[np.isfinite(r)]
    if r.size == 0:                      # not run (a feature the method lacks)
        return math.nan, math.nan
    return 100 * float(np.mean(r)), 100 * float(np.max(r))


def facts(value: np.ndarray, bound: np.ndarray, done: np.ndarray, seconds: np.ndarray,
          antennas: list[int]) -> str:
    """The floors of the study in words, per M: the least margin of the bound over every
    value, the largest excess of any method over `global`, the mean and worst shortfall of
    `ao` and of the joint NLPs from the global value (proposed and no_sensing_security), the
    mean seconds of `global` per instance (all schemes)."""
    g = METHODS.index("global")
    out = []
    for a, M in enumerate(antennas):
        v = value[a, done[a]]                                 # (runs, scheme, method)
        bd = bound[a, done[a]]
        ref = v[:, :, g]
        margin = np.nanmin(bd[:, :, None] - v) if np.isfinite(bd).any() else np.nan
        excess = np.nanmax(v - ref[:, :, None])
        ao_mean, ao_max = _shortfall(v, ("ao",))
        nlp_mean, nlp_max = _shortfall(v, ("joint_nlp", "joint_nlp_from_ao"))
        t = float(np.nanmean(seconds[a, done[a], g]))
        out.append(f"- M = {M}, {int(done[a].sum())} instances: the bound is above every "
                   f"method's value by at least {margin:.2g} bps/Hz; no method exceeds "
                   f"`global` by more than {max(excess, 0.0):.2g} bps/Hz; `ao` is "
                   f"{ao_mean:.1f} % below the global value on average (at most "
                   f"{ao_max:.1f} %), the joint NLPs {nlp_mean:.2f} % (at most "
                   f"{nlp_max:.1f} %); `global` took {t:.0f} s per instance (four schemes).")
    return "\n".join(out) + "\n"


def plot(value: np.ndarray, bound: np.ndarray, done: np.ndarray, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = METHODS.index("global")
    fig, axes = plt.subplots(1, 2, figsize=(7.16, 2.8), constrained_layout=True)
    for j, m in enumerate(METHODS):
        v = value[:, :, :, j][done]
        ref = value[:, :, :, g][done]
        bd = bound[done]
        ok = np.isfinite(v) & np.isfinite(ref) & (ref > 0)
        okb = np.isfinite(v) & np.isfinite(bd) & (bd > 0)
        bins = np.linspace(0.0, 1.0, 41)
        axes[0].hist(np.clip(v[ok] / ref[ok], 0, 1), bins=bins, histtype="step", label=m)
        axes[1].hist(np.clip(v[okb] / bd[okb], 0, 1), bins=bins, histtype="step", label=m)
    axes[0].set_xlabel("value / global value")
    axes[1].set_xlabel("value / upper bound")
    for ax in axes:
        ax.set_ylabel("instances (scheme x scenario)")
        ax.set_yscale("log")
    axes[0].legend(fontsize=7, loc="upper left")
    fig.savefig(out, dpi=150)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--antennas", default="4,8")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--global-time", type=float, default=5.0,
                   help="time limit of the global method's bound per scheme, s")
    p.add_argument("--out", type=Path, default=Path("data/optimality_gap.h5"))
    p.add_argument("--workers", type=int, default=1, help="local worker processes")
    p.add_argument("--report", action="store_true",
                   help="solve nothing: rewrite the .md and .png of the study in --out")
    p.add_argument("--targets", type=int, default=1, help="targets per scenario (T)")
    p.add_argument("--eavesdroppers", type=int, default=1,
                   help="eavesdroppers per scenario (J)")
    p.add_argument("--error-m", type=float, default=0.0,
                   help="radius of every eavesdropper's error disk, m")
    args = p.parse_args(argv)
    if args.targets < 1 or args.eavesdroppers < 1 or not args.error_m >= 0.0:
        p.error("--targets and --eavesdroppers must be at least 1, --error-m at least 0")
    nodes = {"targets": args.targets, "eavesdroppers": args.eavesdroppers,
             "eavesdropper_error_m": args.error_m}
    antennas = [int(a) for a in args.antennas.split(",")]
    runs = int(args.runs)
    shape = (len(antennas), runs)
    got = _read(args.out, args.seed, antennas, runs, nodes)
    if got is None:
        created = provenance.provenance()
    else:  # resumed: the first write's provenance (unknown for a file from before it was kept)
        with h5py.File(args.out, "r") as f:
            created = provenance.created_from_attrs(f.attrs)
    if got is None:
        value = np.full((*shape, len(SCHEMES), len(METHODS)), np.nan)
        bound = np.full((*shape, len(SCHEMES)), np.nan)
        done = np.zeros(shape, bool)
        seconds = np.full((*shape, len(METHODS)), np.nan)
    else:
        value, bound, done, seconds = got
    # interleaved over M, so that a partial study covers every M
    todo = [(a, run) for run in range(runs) for a in range(len(antennas)) if not done[a, run]]
    if args.report:
        if got is None:
            p.error(f"--report: {args.out} does not exist")
        todo = []
    g = METHODS.index("global")

    def store(a: int, run: int, got: tuple) -> None:
        v, b, t = got
        value[a, run], bound[a, run], done[a, run] = v, b, True
        seconds[a, run] = [t.get(m, math.nan) for m in METHODS]
        _write(args.out, args.seed, antennas, runs, nodes, value, bound, done, seconds,
               created)
        worst = np.nanmax(value[a, run] - value[a, run, :, g][:, None])
        print(f"M={antennas[a]} run {run}: {sum(t.values()):.0f} s; global "
              f"{np.round(value[a, run, :, g], 4).tolist()}, bound "
              f"{np.round(bound[a, run], 3).tolist()}; max(other - global) {worst:+.2e}",
              flush=True)

    def scenario(a: int, run: int) -> Scenario:
        sc = random_scenario(args.seed, run, targets=args.targets,
                             eavesdroppers=args.eavesdroppers).replace(antennas=antennas[a])
        return sc.replace(eavesdropper_error_m=args.error_m) if args.error_m else sc

    if args.workers <= 1:
        for a, run in todo:
            store(a, run, solve_instance(scenario(a, run), args.global_time))
    else:
        from nlp_isac.study.executors import deferred_interrupts, local_process_pool

        # a Ctrl-C lands between two waits, not inside one (`deferred_interrupts`)
        with local_process_pool(args.workers) as pool, deferred_interrupts() as interrupts:
            futs = {pool.submit(solve_instance, scenario(a, run), args.global_time): (a, run)
                    for a, run in todo}
            for fut in interrupts.as_completed(futs):
                store(*futs[fut], fut.result())
    table = summarize(value, bound, done, antennas) + "\n" + facts(value, bound, done,
                                                                   seconds, antennas)
    args.out.with_suffix(".md").write_text(table, encoding="utf-8")
    plot(value, bound, done, args.out.with_suffix(".png"))
    print(table)
    return 0 if math.isfinite(float(np.nansum(value))) else 1


if __name__ == "__main__":
    sys.exit(main())
