"""Warm-start study of the joint NLP: IPOPT iterations and time from different starts.

Over ``--runs`` random scenarios (as in ``compare_solvers.py``: nodes uniform in the paper's
region, seed ``--seed``), for each scheme of ``--schemes`` (default proposed), the joint NLP
of (P1) (`nlp_isac.methods.joint`) is solved from

``cold``       straight flight, MRT beam, small isotropic A_s, IPOPT's default initialization
               (method ``joint_nlp_cold``);
``sdr``        the SDR+SCA beamforming on the AO's initial trajectory (method ``joint_nlp``);
``ao``         the ``ao`` result (method ``joint_nlp_from_ao``) with the warm IPOPT settings
               (small ``mu_init``, bound and slack pushes);
``ao_plain``   the ``ao`` result with IPOPT's default initialization (``warm = False``) - the
               effect of the warm settings alone;
``resolve`` / ``resolve_mult``
               a repeated solve: the ``ao`` start's solution re-solved for the scenario with the
               user moved by (1, 1) m, without / with IPOPT's multipliers of the first solve
               (``warm_start_init_point``) - what passing multipliers between solves buys.

Recorded per start: IPOPT iterations, IPOPT wall time (without building), the verified
objective and IPOPT's return status. Writes HDF5 (``--out``) and a PNG next to it, and prints
a markdown summary.

Usage::

    python scripts/warm_start_study.py --runs 20 --out data/warm_start_study.h5 --jobs 2
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare_solvers import random_scenario, read_h5, warm_up, write_h5  # noqa: E402

STARTS = ("cold", "sdr", "ao", "ao_plain", "resolve", "resolve_mult")


def study_one(seed: int, k: int, antennas: int, slots: int, schemes: tuple[str, ...]
              ) -> dict[str, Any]:
    from nlp_isac.core.result import Result
    from nlp_isac.core.schemes import SCHEMES
    from nlp_isac.methods import joint as joint_nlp
    from nlp_isac.methods.api import solve

    warm_up(antennas, slots)
    sc, attempts = random_scenario(seed, k, antennas=antennas, slots=slots, schemes=schemes)
    out: dict[str, Any] = {"scenario_toml": sc.to_toml(), "attempts": attempts}
    aos: dict[str, Result] = {}  # a relaxation's AO starts from the AO of what it relaxes
    for scheme in schemes:
        spec = SCHEMES[scheme]
        ao = aos[scheme] = solve(sc, scheme, "ao", warm_start=aos.get(spec.relaxes or ""))
        out[f"{scheme}/ao_method/objective"] = ao.objective
        out[f"{scheme}/ao_method/time_s"] = ao.solve_time_s
        runs = {"cold": solve(sc, scheme, "joint_nlp_cold"),
                "sdr": solve(sc, scheme, "joint_nlp"),
                "ao": solve(sc, scheme, "joint_nlp_from_ao", warm_start=ao),
                "ao_plain": solve(sc, scheme, "joint_nlp_from_ao", warm_start=ao,
                                  options={"joint": {"warm": False}})}
        for name, r in runs.items():
            run = r.stats["nlp_runs"][-1] if r.stats.get("nlp_runs") else {}
            out.update({f"{scheme}/{name}/iterations": float(r.stats.get("ipopt_iterations", 0)),
                        f"{scheme}/{name}/ipopt_time_s": float(run.get("ipopt_time_s", np.nan)),
                        f"{scheme}/{name}/objective": r.objective if r.verified else np.nan,
                        f"{scheme}/{name}/nlp_objective": float(run.get("ipopt_objective",
                                                                        np.nan)),
                        f"{scheme}/{name}/return_status": str(r.stats.get("return_status"))})
        # a repeated solve: the user moves by (1, 1) m
        first = runs["ao"]
        sc2 = sc.replace(user_m=(sc.user_m[0] + 1.0, sc.user_m[1] + 1.0))
        lam = np.asarray(first.stats["lam_g"])
        for name, lam0 in (("resolve", None), ("resolve_mult", lam)):
            o = joint_nlp.solve_joint_nlp(sc2, first.trajectory_m, first.b, first.A_s,
                                          spec=spec, lam_g0=lam0)
            out.update({f"{scheme}/{name}/iterations": float(o.iterations),
                        f"{scheme}/{name}/ipopt_time_s": o.ipopt_time_s,
                        f"{scheme}/{name}/objective": o.objective if o.verified else np.nan,
                        f"{scheme}/{name}/nlp_objective": o.ipopt_objective,
                        f"{scheme}/{name}/return_status": o.return_status})
    return out


def col(rows: list[dict[str, Any]], key: str) -> np.ndarray:
    return np.asarray([float(r[key]) for r in rows])


def plot(path: Path, rows: list[dict[str, Any]], meta: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    schemes = meta["schemes"]
    fig, ax = plt.subplots(len(schemes), 3, figsize=(15, 4.6 * len(schemes)), squeeze=False)
    rng = np.random.default_rng(0)
    for i, scheme in enumerate(schemes):
        for j, (what, label) in enumerate((("iterations", "IPOPT iterations"),
                                           ("ipopt_time_s", "IPOPT time [s]"))):
            data = [col(rows, f"{scheme}/{s}/{what}") for s in STARTS]
            ax[i, j].boxplot(data, tick_labels=[s.replace("_", "\n") for s in STARTS])
            for x, d in enumerate(data, start=1):
                ax[i, j].plot(x + rng.uniform(-0.12, 0.12, len(d)), d, ".", alpha=0.5,
                              color="tab:blue")
            ax[i, j].set(title=f"{scheme}: {label}", ylabel=label, yscale="log")
        ref = col(rows, f"{scheme}/ao/objective")
        for s, mk in zip(("cold", "sdr", "ao_plain"), "x^s", strict=True):
            ax[i, 2].plot(np.arange(len(rows)), col(rows, f"{scheme}/{s}/objective") - ref, mk,
                          label=s, alpha=0.8)
        ax[i, 2].axhline(0, color="k", lw=0.8)
        ax[i, 2].set(title=f"{scheme}: verified rate minus the 'ao' start's",
                     xlabel="scenario", ylabel="difference [bps/Hz]")
        ax[i, 2].legend(fontsize=8)
    fig.suptitle(f"Joint NLP warm starts over {len(rows)} random scenarios "
                 f"(M = {meta['antennas']}, N = {meta['slots']}, seed {meta['seed']})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summary(rows: list[dict[str, Any]], schemes: list[str]) -> str:
    lines = ["| scheme | start | iterations mean / median / max | IPOPT time [s] mean / "
             "median / max | rate mean [bps/Hz] | Solve_Succeeded |",
             "| --- | --- | --- | --- | --- | --- |"]
    for scheme in schemes:
        for s in STARTS:
            it = col(rows, f"{scheme}/{s}/iterations")
            t = col(rows, f"{scheme}/{s}/ipopt_time_s")
            f = col(rows, f"{scheme}/{s}/objective")
            ok = np.mean([r[f"{scheme}/{s}/return_status"] == "Solve_Succeeded" for r in rows])
            lines.append(f"| {scheme} | {s} | {it.mean():.1f} / {np.median(it):.0f} / "
                         f"{it.max():.0f} | {t.mean():.3f} / {np.median(t):.3f} / {t.max():.3f} "
                         f"| {np.nanmean(f):.4f} | {ok:.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--antennas", type=int, default=4)
    p.add_argument("--slots", type=int, default=24)
    p.add_argument("--schemes", default="proposed",
                   help="comma-separated joint-NLP schemes (default proposed)")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", type=Path, default=Path("data/warm_start_study.h5"))
    p.add_argument("--plot-only", action="store_true",
                   help="re-plot and summarize an existing --out file, solve nothing")
    args = p.parse_args(argv)
    if args.plot_only:
        done, meta = read_h5(args.out)
        plot(args.out.with_suffix(".png"), done, meta)
        print(summary(done, meta["schemes"]))
        return 0
    from nlp_isac.core.schemes import solve_order
    from nlp_isac.study.executors import deferred_interrupts, local_process_pool

    schemes = tuple(s.strip() for s in args.schemes.split(",") if s.strip())
    schemes = tuple(solve_order(schemes))  # a relaxation after the scheme it relaxes
    args.out.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rows: list[dict[str, Any] | None] = [None] * args.runs
    # a Ctrl-C lands between two waits, not inside one (`executors.deferred_interrupts`)
    with local_process_pool(args.jobs) as pool, deferred_interrupts() as interrupts:
        futs = {pool.submit(study_one, args.seed, k, args.antennas, args.slots, schemes): k
                for k in range(args.runs)}
        for i, fut in enumerate(interrupts.as_completed(futs)):
            k = futs[fut]
            rows[k] = r = fut.result()
            s0 = schemes[0]
            print(f"[{i + 1}/{args.runs}] scenario {k}: iterations cold/sdr/ao "
                  f"{r[f'{s0}/cold/iterations']:.0f}/{r[f'{s0}/sdr/iterations']:.0f}/"
                  f"{r[f'{s0}/ao/iterations']:.0f} ({time.perf_counter() - t0:.0f} s)",
                  file=sys.stderr, flush=True)
    done = [r for r in rows if r is not None]
    meta = {"runs": args.runs, "seed": args.seed, "antennas": args.antennas,
            "slots": args.slots, "schemes": list(schemes), "starts": list(STARTS),
            "wall_time_s": time.perf_counter() - t0}
    write_h5(args.out, done, meta)
    png = args.out.with_suffix(".png")
    plot(png, done, meta)
    print(summary(done, list(schemes)))
    print(f"\nwrote {args.out} and {png} ({meta['wall_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
