"""Solver study: SDR step Clarabel vs SCS, trajectory step SCA vs IPOPT, AO vs joint NLP.

Over ``--runs`` random scenarios (the paper's Monte Carlo setting: user, target and
eavesdropper uniform in [200, 400] x [400, 600] m, every other parameter the paper's; drawn
from ``--seed``; scenarios whose thresholds no design can meet are redrawn), for the proposed
scheme:

1. the beamforming step (P3) (SDR + SCA, `nlp_isac.steps.sdr.optimize_beamforming`) on the
   AO's dynamic-programming initial trajectory with Clarabel and with SCS: verified
   objective, feasibility, wall and conic-solver time, SCA iterations;
2. the trajectory step (P4) at those (Clarabel) beams, from the same trajectory: the paper's
   trust-region SCA (`nlp_isac.steps.trajectory_sca.optimize_trajectory_sca`) and the exact
   IPOPT step (`nlp_isac.steps.trajectory_ipopt.optimize_trajectory_ipopt`): objective,
   time, iterations;
3. the full methods ``ao``, ``ao_ipopt``, ``joint_nlp`` and ``joint_nlp_from_ao`` (from that
   ``ao`` result): verified objective, solve time (without solver building), iterations.

Every process warms up (builds the cvxpy problems and CasADi solvers of the shape) before it
times anything. Writes an HDF5 file (``--out``, one dataset per quantity, the scenarios as
TOML, the versions and git commit as root attributes: `nlp_isac.io.provenance`) and a PNG plot
next to it, and prints a markdown summary.

Usage::

    python scripts/compare_solvers.py --runs 20 --out data/compare_solvers.h5 --jobs 2
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from nlp_isac.core import scenario as scenario_mod
from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.options import BeamformingOptions, TrajectoryScaOptions
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES

METHODS = ("ao", "ao_ipopt", "joint_nlp", "joint_nlp_from_ao")
SDP_SOLVERS = ("clarabel", "scs")
TRAJ_STEPS = ("sca", "ipopt")


# --------------------------------------------------------------------------- scenarios
def random_scenario(seed: int, k: int, *, antennas: int = 4, slots: int = 24,
                    schemes: tuple[str, ...] = ("proposed",)) -> tuple[Scenario, int]:
    """Scenario ``k`` of ``seed``: run ``k`` of `nlp_isac.core.scenario.random_scenario` (the
    sweep's run k), redrawn (``redraw=1, 2, ...``) until the thresholds of every scheme in
    ``schemes`` can be met. Returns (scenario, attempts)."""
    from nlp_isac.methods.api import check_inputs

    base = Scenario(antennas=antennas, slots=slots)
    for attempt in range(1000):
        sc = scenario_mod.random_scenario(seed, k, base, redraw=attempt)
        try:
            check_inputs(sc, list(schemes), "ao")
        except ScenarioError:
            continue
        return sc, attempt + 1
    raise RuntimeError(f"no feasible scenario drawn for seed {seed}, k {k}")


_WARM: set[tuple[int, int]] = set()


def warm_up(antennas: int, slots: int) -> None:
    """Build every cvxpy problem and CasADi solver of the shape once in this process."""
    if (antennas, slots) in _WARM:
        return
    from nlp_isac.methods.api import solve
    from nlp_isac.planning import initial
    from nlp_isac.steps import sdr as beamforming
    from nlp_isac.steps import trajectory_ipopt as trajectory_nlp
    from nlp_isac.steps import trajectory_sca as trajectory

    sc = Scenario(antennas=antennas, slots=slots)
    rho = initial.initial_candidates(sc, spec=SCHEMES["proposed"])["dp"]
    for solver in SDP_SOLVERS:
        bf = beamforming.optimize_beamforming(sc, rho, spec=SCHEMES["proposed"],
                                              options=BeamformingOptions(solver=solver,
                                                                         max_iterations=1))
    trajectory.optimize_trajectory_sca(sc, rho, bf.b, bf.A_s, spec=SCHEMES["proposed"],
                                       options=TrajectoryScaOptions(max_iterations=1))
    trajectory_nlp.optimize_trajectory_ipopt(sc, rho, bf.b, bf.A_s, spec=SCHEMES["proposed"])
    solve(sc, "proposed", "joint_nlp_from_ao", warm_start=None,
          options={"ao": {"max_outer": 1}})
    _WARM.add((antennas, slots))


# --------------------------------------------------------------------------- one scenario
def study_one(seed: int, k: int, antennas: int, slots: int) -> dict[str, Any]:
    """All measurements on scenario ``k`` (a flat dict of floats / strings)."""
    from nlp_isac.methods.api import solve
    from nlp_isac.model.verify import verify
    from nlp_isac.planning import initial
    from nlp_isac.steps import sdr as beamforming
    from nlp_isac.steps import trajectory_ipopt as trajectory_nlp
    from nlp_isac.steps import trajectory_sca as trajectory

    warm_up(antennas, slots)
    sc, attempts = random_scenario(seed, k, antennas=antennas, slots=slots)
    out: dict[str, Any] = {"scenario_toml": sc.to_toml(), "attempts": attempts}
    rho0 = initial.initial_candidates(sc, spec=SCHEMES["proposed"])["dp"]
    beams = None
    for solver in SDP_SOLVERS:
        t = time.perf_counter()
        bf = beamforming.optimize_beamforming(sc, rho0, spec=SCHEMES["proposed"],
                                              options=BeamformingOptions(solver=solver))
        wall = time.perf_counter() - t
        ok = verify(sc, rho0, bf.b, bf.A_s, caps=True).ok
        out.update({f"sdr/{solver}/objective": bf.objective if ok else np.nan,
                    f"sdr/{solver}/verified": float(ok), f"sdr/{solver}/time_s": wall,
                    f"sdr/{solver}/solver_time_s": bf.solver_time_s,
                    f"sdr/{solver}/iterations": float(bf.iterations),
                    f"sdr/{solver}/status": str(bf.status)})
        if solver == "clarabel":
            beams = bf
    assert beams is not None
    steps = {"sca": trajectory.optimize_trajectory_sca,
             "ipopt": trajectory_nlp.optimize_trajectory_ipopt}
    f_start = beams.objective
    for name, step in steps.items():
        t = time.perf_counter()
        tr = step(sc, rho0, beams.b, beams.A_s, spec=SCHEMES["proposed"])
        wall = time.perf_counter() - t
        out.update({f"traj/{name}/objective": tr.objective, f"traj/{name}/gain":
                    tr.objective - f_start, f"traj/{name}/time_s": wall,
                    f"traj/{name}/iterations": float(tr.iterations),
                    f"traj/{name}/status": str(tr.status)})
    ao = None
    for method in METHODS:
        r = solve(sc, "proposed", method, warm_start=ao if method == "joint_nlp_from_ao"
                  else None)
        if method == "ao":
            ao = r
        out.update({f"method/{method}/objective": r.objective if r.verified else np.nan,
                    f"method/{method}/verified": float(r.verified),
                    f"method/{method}/time_s": r.solve_time_s,
                    f"method/{method}/iterations": float(r.iterations),
                    f"method/{method}/status": str(r.status)})
    return out


# --------------------------------------------------------------------------- output
def write_h5(path: Path, rows: list[dict[str, Any]], meta: dict[str, Any]) -> None:
    import h5py

    from nlp_isac.io import provenance
    from nlp_isac.io.h5 import atomic_h5

    keys = sorted({k for r in rows for k in r})
    with atomic_h5(path) as f:
        f.attrs["format"] = "nlp_isac-study-compare_solvers"
        f.attrs["meta_json"] = json.dumps(meta)
        provenance.to_attrs(f.attrs)
        for key in keys:
            values = [r.get(key) for r in rows]
            if all(isinstance(v, int | float | np.floating) for v in values):
                f.create_dataset(key, data=np.asarray(values, dtype=np.float64))
            else:
                f.create_dataset(key, data=np.asarray([str(v) for v in values], dtype=object),
                                 dtype=h5py.string_dtype())


def read_h5(path: Path) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Rows and metadata of a file written by `write_h5`."""
    import h5py

    rows: list[dict[str, Any]] = []
    with h5py.File(path, "r") as f:
        meta = json.loads(f.attrs["meta_json"])
        data: dict[str, np.ndarray] = {}
        f.visititems(lambda name, obj: data.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) else None)
    n = len(next(iter(data.values())))
    for i in range(n):
        rows.append({k: (v[i].decode() if isinstance(v[i], bytes) else v[i])
                     for k, v in data.items()})
    return rows, meta


def col(rows: list[dict[str, Any]], key: str) -> np.ndarray:
    return np.asarray([float(r[key]) for r in rows])


def plot(path: Path, rows: list[dict[str, Any]], meta: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 3, figsize=(15, 8.5))
    n = len(rows)
    # SDR: objective difference, time
    d = col(rows, "sdr/scs/objective") - col(rows, "sdr/clarabel/objective")
    ax[0, 0].plot(np.arange(n), d, "o", color="tab:orange")
    bad = np.flatnonzero(col(rows, "sdr/scs/verified") < 1)
    ax[0, 0].plot(bad, np.zeros(len(bad)), "rx", ms=10, label="SCS not verified")
    ax[0, 0].axhline(0, color="k", lw=0.8)
    ax[0, 0].set(title="SDR step (P3): SCS - Clarabel objective", xlabel="scenario",
                 ylabel="difference [bps/Hz]")
    if len(bad):
        ax[0, 0].legend()
    ax[1, 0].boxplot([col(rows, f"sdr/{s}/time_s") for s in SDP_SOLVERS] +
                     [col(rows, f"sdr/{s}/solver_time_s") for s in SDP_SOLVERS],
                     tick_labels=["Clarabel\nwall", "SCS\nwall", "Clarabel\nconic", "SCS\nconic"])
    ax[1, 0].set(title="SDR step time", ylabel="time [s]", yscale="log")
    # trajectory step
    x, y = col(rows, "traj/sca/gain"), col(rows, "traj/ipopt/gain")
    lo, hi = min(x.min(), y.min()), max(x.max(), y.max())
    ax[0, 1].plot([lo, hi], [lo, hi], "k--", lw=0.8)
    ax[0, 1].plot(x, y, "o")
    ax[0, 1].set(title="trajectory step (P4), fixed beams: gain over start",
                 xlabel="trust-region SCA [bps/Hz]", ylabel="IPOPT [bps/Hz]")
    ax[1, 1].boxplot([col(rows, f"traj/{s}/time_s") for s in TRAJ_STEPS],
                     tick_labels=["SCA (cvxpy)", "IPOPT"])
    ax[1, 1].set(title="trajectory step time", ylabel="time [s]", yscale="log")
    # methods
    ao = col(rows, "method/ao/objective")
    order = np.argsort(ao)
    for m, mk in zip(METHODS[1:], "s^v", strict=True):
        ax[0, 2].plot(np.arange(n), (col(rows, f"method/{m}/objective") - ao)[order], mk,
                      label=m, alpha=0.8)
    ax[0, 2].axhline(0, color="k", lw=0.8)
    ax[0, 2].set(title="proposed scheme: verified rate minus ao's",
                 xlabel="scenario (sorted by ao's rate)", ylabel="gain over ao [bps/Hz]")
    ax[0, 2].legend(fontsize=8)
    ax[1, 2].boxplot([col(rows, f"method/{m}/time_s") for m in METHODS],
                     tick_labels=[m.replace("_", "\n", 1) for m in METHODS])
    ax[1, 2].set(title="solve time (without building)", ylabel="time [s]", yscale="log")
    fig.suptitle(f"Solver comparison over {n} random scenarios (M = {meta['antennas']}, "
                 f"N = {meta['slots']}, seed {meta['seed']})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summary(rows: list[dict[str, Any]]) -> str:
    def stat(key: str) -> str:
        v = col(rows, key)
        return f"{np.nanmean(v):.4f} / {np.nanmedian(v):.4f}"

    lines = ["| quantity | mean / median |", "| --- | --- |"]
    for s in SDP_SOLVERS:
        lines += [f"| SDR {s} objective [bps/Hz] | {stat(f'sdr/{s}/objective')} |",
                  f"| SDR {s} wall time [s] | {stat(f'sdr/{s}/time_s')} |",
                  f"| SDR {s} conic solver time [s] | {stat(f'sdr/{s}/solver_time_s')} |",
                  f"| SDR {s} verified (fraction) | {stat(f'sdr/{s}/verified')} |"]
    d = col(rows, "sdr/scs/objective") - col(rows, "sdr/clarabel/objective")
    lines.append(f"| SDR SCS - Clarabel objective | {np.nanmean(d):+.2e} (max |.| "
                 f"{np.nanmax(np.abs(d)):.2e}) |")
    for s in TRAJ_STEPS:
        lines += [f"| trajectory {s} gain [bps/Hz] | {stat(f'traj/{s}/gain')} |",
                  f"| trajectory {s} time [s] | {stat(f'traj/{s}/time_s')} |",
                  f"| trajectory {s} iterations | {stat(f'traj/{s}/iterations')} |"]
    better = np.mean(col(rows, "traj/ipopt/objective") >= col(rows, "traj/sca/objective") - 1e-9)
    lines.append(f"| trajectory IPOPT >= SCA (fraction) | {better:.2f} |")
    for m in METHODS:
        lines += [f"| {m} objective [bps/Hz] | {stat(f'method/{m}/objective')} |",
                  f"| {m} solve time [s] | {stat(f'method/{m}/time_s')} |",
                  f"| {m} verified (fraction) | {stat(f'method/{m}/verified')} |"]
    ao = col(rows, "method/ao/objective")
    for m in METHODS[1:]:
        g = col(rows, f"method/{m}/objective") - ao
        lines.append(f"| {m} - ao [bps/Hz] | mean {np.nanmean(g):+.4f}, min {np.nanmin(g):+.4f}, "
                     f"max {np.nanmax(g):+.4f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--antennas", type=int, default=4)
    p.add_argument("--slots", type=int, default=24)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", type=Path, default=Path("data/compare_solvers.h5"))
    p.add_argument("--plot-only", action="store_true",
                   help="re-plot and summarize an existing --out file, solve nothing")
    args = p.parse_args(argv)
    if args.plot_only:
        done, meta = read_h5(args.out)
        plot(args.out.with_suffix(".png"), done, meta)
        print(summary(done))
        return 0
    from nlp_isac.study.executors import deferred_interrupts, local_process_pool

    args.out.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rows: list[dict[str, Any] | None] = [None] * args.runs
    # a Ctrl-C lands between two waits, not inside one (`executors.deferred_interrupts`)
    with local_process_pool(args.jobs) as pool, deferred_interrupts() as interrupts:
        futs = {pool.submit(study_one, args.seed, k, args.antennas, args.slots): k
                for k in range(args.runs)}
        for i, fut in enumerate(interrupts.as_completed(futs)):
            k = futs[fut]
            rows[k] = fut.result()
            r = rows[k]
            print(f"[{i + 1}/{args.runs}] scenario {k}: ao {r['method/ao/objective']:.4f}, "
                  f"joint_nlp {r['method/joint_nlp/objective']:.4f}, from_ao "
                  f"{r['method/joint_nlp_from_ao/objective']:.4f} "
                  f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    done = [r for r in rows if r is not None]
    meta = {"runs": args.runs, "seed": args.seed, "antennas": args.antennas,
            "slots": args.slots, "scheme": "proposed", "wall_time_s": time.perf_counter() - t0}
    write_h5(args.out, done, meta)
    png = args.out.with_suffix(".png")
    plot(png, done, meta)
    print(summary(done))
    print(f"\nwrote {args.out} and {png} ({meta['wall_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
