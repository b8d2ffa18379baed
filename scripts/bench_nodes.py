"""Floors of issue 9: several eavesdroppers and targets, error disks, energy budgets.

Parts (``--part``, default all):

``table``      which method honours which feature, per scheme (from the registry), and the
               energy model's numbers on the paper scenario: the block ``features`` of
               the docs (`docs_blocks`).
``reduction``  one-element lists give the paper scenario itself; a second eavesdropper on
               top of the first changes no result of any method (to 1e-9).
``monotone``   proposed, ``joint_nlp_from_ao``: the secrecy rate does not rise as
               ``eavesdropper_error_m`` grows through 0, 5, 10, 20 m (each run warm-started
               from the previous one), nor as the energy budget tightens from above the
               unconstrained design's energy to the least flight energy + 1 %.
``verify``     every stored design meets every disk's cap and every target's floor at 4000
               distances per disk.
``time``       2 eavesdroppers (error 5 m) and 2 targets with ``joint_nlp``: at most 3x the
               paper scenario's time. ``--repeats`` pairs, interleaved in one run (paper,
               then multi, then paper, ...), so that load affects both alike: each solve in
               a fresh process (``cold``: imports warmed, solver builds and problem
               compilations included), and in this process (``warm``: every solve after the
               first of its scenario, solvers of the shape cached); median and range of the
               ratios; then two random placements (warm).

Writes ``data/bench_nodes.json`` and ``data/bench_nodes.md``, then the docs' blocks
``features`` and ``node-floors`` from the JSON (``--part readme``: only those); ``--quick``
runs a reduced set (fewer methods, radii and budgets) for CI. A run of some parts keeps the
others' numbers in the JSON file, so it records the versions and git commit
(`nlp_isac.io.provenance`) of the last run
(``"provenance"``), of the first (``"created_provenance"``) and of the run that measured each
part (``"part_provenance"``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from nlp_isac.core.errors import ScenarioError  # noqa: E402
from nlp_isac.core.features import FEATURES  # noqa: E402
from nlp_isac.core.result import Result  # noqa: E402
from nlp_isac.core.scenario import Scenario, paper_scenario  # noqa: E402
from nlp_isac.core.schemes import SCHEMES  # noqa: E402
from nlp_isac.io import provenance  # noqa: E402
from nlp_isac.methods.api import methods, solve, solve_schemes  # noqa: E402
from nlp_isac.model import (  # noqa: E402
    energy,
    nodes,  # noqa: E402
    uncertainty,
)

VERIFY_RTOL = 1e-6


def feature_table() -> str:
    """Markdown: per method, the schemes and features it honours."""
    table = methods()
    lines = ["| method | " + " | ".join(f"`{f}`" for f in FEATURES) + " |",
             "| --- |" + " :---: |" * len(FEATURES)]
    for name, entry in table.items():
        cells = []
        for feature in FEATURES:
            ok = [s for s in entry.schemes if feature in entry.features_for(SCHEMES[s])]
            if len(ok) == len(entry.schemes):
                cells.append("yes")
            elif ok:
                cells.append(", ".join(ok))
            else:
                cells.append("–")
        lines.append(f"| `{name}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_table(out: dict[str, Any]) -> None:
    """The energy model's numbers on the paper scenario into ``out`` (block ``features``)."""
    sc = paper_scenario()
    out["energy"] = {
        "hover_power_w": float(energy.propulsion_power_w(sc, 0.0)),
        "min_power_speed_m_s": energy.min_power_speed_m_s(sc),
        "min_flight_energy_j": energy.min_flight_energy_j(sc),
    }
    print(feature_table())
    print(json.dumps(out["energy"], indent=1))


def dense_ok(sc: Scenario, r: Result, caps: bool) -> dict[str, float]:
    """Worst cap margin and target margin at 4000 distances per disk (exact points for
    radius 0) and whether both hold to the verifier's tolerance."""
    from nlp_isac.model import secrecy as model

    margin, _ = uncertainty.dense_check(sc, r.trajectory_m, r.b, r.A_s, samples=4000)
    mg = model.margins(sc, r.trajectory_m, r.b, r.A_s)
    cap = float(margin.min()) if caps else float("inf")
    return {"cap_margin": cap, "target_margin": float(mg.target.min()),
            "ok": bool(cap >= -VERIFY_RTOL and mg.target.min() >= -VERIFY_RTOL)}


def supported(sc: Scenario, method: str, scheme: str) -> bool:
    entry = methods()[method]
    return scheme in entry.schemes and sc.without_duplicates().features <= \
        entry.features_for(SCHEMES[scheme])


def reduction(out: dict[str, Any], quick: bool, skip: tuple[str, ...] = ()) -> None:
    base = Scenario(slots=8) if quick else paper_scenario()
    one = base.replace(target_m=[list(base.target_m)], eavesdropper_m=[list(base.eavesdropper_m)],
                       gamma_t=[base.gamma_t], gamma_e=[base.gamma_e], eavesdropper_error_m=[0.0])
    two = base.replace(eavesdropper_m=(base.eavesdropper_m, base.eavesdropper_m))
    rows = []
    names = ["ao", "joint_nlp"] if quick else [m for m in methods() if m not in skip]
    for method in names:
        for scheme in methods()[method].schemes:
            if not supported(two, method, scheme):
                rows.append({"method": method, "scheme": scheme, "supported": False})
                continue
            t0 = time.perf_counter()
            a = solve(base, scheme, method)
            b = solve(two, scheme, method)
            rows.append({"method": method, "scheme": scheme, "supported": True,
                         "time_s": time.perf_counter() - t0,
                         "paper": a.objective, "two_on_top": b.objective,
                         "difference": abs(a.objective - b.objective),
                         "ok": bool(a.verified and b.verified
                                    and abs(a.objective - b.objective) <= 1e-9)})
            print(rows[-1], flush=True)
    out["reduction"] = {"one_element_lists_equal_paper": one == base, "runs": rows,
                        "skipped": list(skip)}


def band_avoidable(sc: Scenario, spacing_m: float = 0.5) -> bool:
    """Whether some flyable path from start_m to end_m keeps every slot off the knife-edge
    band (`uncertainty.knife_edge`): the reachable set of each slot, dilated by V_max on a
    grid of ``spacing_m`` and cut by the band, contains end_m at slot N."""
    from scipy import ndimage

    h = spacing_m
    lo = np.minimum(sc.start_m, sc.end_m) - 0.5 * sc.max_path_m
    hi = np.maximum(sc.start_m, sc.end_m) + 0.5 * sc.max_path_m
    xs, ys = np.arange(lo[0], hi[0] + h, h), np.arange(lo[1], hi[1] + h, h)
    X, Y = np.meshgrid(xs, ys)
    free = ~uncertainty.knife_edge(sc, np.stack([X.ravel(), Y.ravel()], 1)).reshape(X.shape)
    R = sc.v_step_m / h
    k = int(R) + 1
    yy, xx = np.mgrid[-k:k + 1, -k:k + 1]
    disk = xx ** 2 + yy ** 2 <= R * R

    def at(p: tuple[float, float]) -> tuple[int, int]:
        return int(round((p[1] - ys[0]) / h)), int(round((p[0] - xs[0]) / h))

    reach = np.zeros_like(free)
    reach[at(sc.start_m)] = True
    for _ in range(sc.slots - 1):
        reach = ndimage.binary_dilation(reach, structure=disk) & free
    return bool(reach[at(sc.end_m)])


def monotone(out: dict[str, Any], quick: bool) -> None:
    base = paper_scenario()
    method = "joint_nlp_from_ao"
    radii = [0.0, 5.0] if quick else [0.0, 5.0, 10.0, 20.0]
    res: dict[str, Any] = {"radius": [], "budget": []}
    prev: Result | None = None
    for r in radii:
        sc = base.replace(eavesdropper_error_m=r)
        t0 = time.perf_counter()
        try:
            cur = solve(sc, "proposed", method, warm_start=prev)
        except ScenarioError as exc:  # refused before any solve (exit 2 on the CLI)
            row = {"radius_m": r, "refused": str(exc), "verified": False,
                   "band_avoidable": band_avoidable(sc)}
            res["radius"].append(row)
            print(row, flush=True)
            continue
        row = {"radius_m": r, "rate": cur.objective, "verified": cur.verified,
               "time_s": time.perf_counter() - t0, "band_avoidable": band_avoidable(sc),
               **dense_ok(sc, cur, True)}
        if prev is not None:
            row["rise"] = cur.objective - prev.objective
        res["radius"].append(row)
        print(row, flush=True)
        prev = cur if cur.verified else prev
    free = solve(base, "proposed", method)
    e_free = energy.flight_energy_j(base, free.trajectory_m)
    e_min = energy.min_flight_energy_j(base)
    levels = np.linspace(1.0, 0.0, 3 if quick else 5)
    budgets = [e_min * 1.01 + lv * (e_free * 1.05 - e_min * 1.01) for lv in levels]
    prev = free
    for budget in budgets:
        sc = base.replace(energy_budget_j=float(budget))
        t0 = time.perf_counter()
        cur = solve(sc, "proposed", method, warm_start=prev)
        row = {"budget_j": float(budget), "rate": cur.objective, "verified": cur.verified,
               "energy_j": energy.flight_energy_j(sc, cur.trajectory_m),
               "time_s": time.perf_counter() - t0, "rise": cur.objective - prev.objective}
        res["budget"].append(row)
        print(row, flush=True)
        prev = cur if cur.verified else prev
    res["unconstrained_energy_j"] = e_free
    res["least_energy_j"] = e_min
    res["ok"] = all(r.get("rise", 0.0) <= 1e-7 for r in res["radius"] + res["budget"]) and \
        all(r["verified"] or "refused" in r for r in res["radius"] + res["budget"])
    out["monotone"] = res


def multi_scenario(base: Scenario) -> Scenario:
    return base.replace(target_m=(base.target_m, (240.0, 560.0)),
                        eavesdropper_m=(base.eavesdropper_m, (330.0, 430.0)),
                        eavesdropper_error_m=5.0)


#: Random multi-node scenarios of the time floor (`scenario.random_scenario` seed, runs).
RANDOM_SEED, RANDOM_RUNS = 7, (0, 4)


def timed(sc: Scenario) -> tuple[float, Result]:
    """Wall time of ``joint_nlp`` (proposed) on ``sc`` in this process, and its result."""
    t0 = time.perf_counter()
    r = solve_schemes(sc, ["proposed"], "joint_nlp")["proposed"]
    return time.perf_counter() - t0, r


def scenario_named(name: str) -> Scenario:
    """The time floor's scenarios: ``paper`` or ``multi`` (`multi_scenario`)."""
    base = paper_scenario()
    return base if name == "paper" else multi_scenario(base)


def time_one(name: str) -> dict[str, Any]:
    """One timed solve of scenario ``name`` in this (fresh) process, after the imports and a
    tiny solve of another shape have warmed the libraries (not the solvers of this shape)."""
    warm = Scenario(slots=4, duration_s=4.0, end_m=(300.0, 420.0))
    solve_schemes(warm, ["proposed"], "ao")     # imports, cvxpy and CasADi loaded
    t, r = timed(scenario_named(name))
    return {"time_s": t, "rate": r.objective, "verified": r.verified,
            "build_s": float(r.stats.get("build_time_s", 0.0))}


def hessian_instructions(sc: Scenario) -> int:
    """Instructions of the built joint NLP's Hessian of the Lagrangian (proposed, the
    default options) of ``sc``'s shape, as scalar (SX) operations: the per-slot form
    (`nlp_isac.methods.joint.derivatives`, a map assembled in MX) expanded over its slots;
    it must have been solved in this process."""
    from nlp_isac import symbolic
    from nlp_isac.core.options import JointOptions
    from nlp_isac.methods.joint import build

    defaults = JointOptions()
    shape = nodes.node_shape(sc, int(defaults.disk_samples))
    bands = tuple(symbolic.band_pairs(sc, shape))
    par = build.resolve_parameterization(str(defaults.parameterization), sc.antennas,
                                         shape.n_steering)
    graph = build._graph(build.graph_antennas(sc.antennas, par), sc.slots, True, False,
                         par, shape, False, bands, False)
    hess = graph.derivatives["hess_lag"]
    return int((hess.expand() if hess.is_a("MXFunction") else hess).n_instructions())


def _spread(values: list[float]) -> dict[str, float]:
    return {"median": float(np.median(values)), "min": float(np.min(values)),
            "max": float(np.max(values))}


def time_floor(out: dict[str, Any], repeats: int) -> None:
    """The time floor (see the module docstring), into ``out["time"]``."""
    import os
    import subprocess

    from nlp_isac.core.scenario import random_scenario

    load = [os.getloadavg()[0]]
    cold: dict[str, list[dict[str, Any]]] = {"paper": [], "multi": []}
    for _ in range(repeats):
        for name in ("paper", "multi"):
            proc = subprocess.run([sys.executable, __file__, "--time-one", name],
                                  capture_output=True, text=True, check=True, cwd=REPO)
            cold[name].append(json.loads(proc.stdout.strip().splitlines()[-1]))
            print(name, "cold", cold[name][-1], flush=True)
        load.append(os.getloadavg()[0])
    warm: dict[str, list[dict[str, Any]]] = {"paper": [], "multi": []}
    for i in range(repeats + 1):   # the first pair builds the solvers: not counted
        for name in ("paper", "multi"):
            t, r = timed(scenario_named(name))
            row = {"time_s": t, "rate": r.objective, "verified": r.verified}
            if i:
                warm[name].append(row)
            print(name, "warm" if i else "first", row, flush=True)
    load.append(os.getloadavg()[0])
    res: dict[str, Any] = {"repeats": repeats, "load_average_1min": _spread(load),
                           "hessian_instructions": {n: hessian_instructions(scenario_named(n))
                                                    for n in ("paper", "multi")}}
    for kind, runs in (("cold", cold), ("warm", warm)):
        tp = [r["time_s"] for r in runs["paper"]]
        tm = [r["time_s"] for r in runs["multi"]]
        res[kind] = {"paper_s": _spread(tp), "multi_s": _spread(tm),
                     "ratio": _spread([m / p for m, p in zip(tm, tp, strict=True)]),
                     "rates": sorted({round(r["rate"], 9) for r in runs["multi"]}),
                     "paper_rates": sorted({round(r["rate"], 9) for r in runs["paper"]}),
                     "verified": all(r["verified"] for r in runs["paper"] + runs["multi"])}
        if kind == "cold":
            res[kind]["build_s"] = {n: _spread([r["build_s"] for r in runs[n]])
                                    for n in runs}
    res["ok"] = bool(res["cold"]["ratio"]["median"] <= 3.0 and res["warm"]["ratio"]["median"]
                     <= 3.0 and res["cold"]["verified"] and res["warm"]["verified"])
    t_paper = res["warm"]["paper_s"]["median"]
    rand = []
    for run in RANDOM_RUNS:     # robustness: other placements (solvers of the shape cached)
        sc = random_scenario(RANDOM_SEED, run, targets=2, eavesdroppers=2).replace(
            eavesdropper_error_m=5.0)
        t_r, r = timed(sc)
        rand.append({"seed": RANDOM_SEED, "run": run, "time_s": t_r, "ratio": t_r / t_paper,
                     "rate": r.objective, "verified": r.verified})
        print(rand[-1], flush=True)
    res["random"] = rand
    out["time"] = res
    print(json.dumps({k: v for k, v in res.items() if k != "random"}, indent=1), flush=True)


def verify_designs(out: dict[str, Any], quick: bool, skip: tuple[str, ...] = ()) -> None:
    multi = multi_scenario(paper_scenario())
    rows = []
    names = ["joint_nlp"] if quick else [m for m in methods() if m not in skip]
    for method in names:
        for scheme in methods()[method].schemes:
            if not supported(multi, method, scheme):
                continue
            try:
                r = solve(multi, scheme, method)
            except ScenarioError as exc:
                rows.append({"method": method, "scheme": scheme, "refused": str(exc)})
                continue
            row = {"method": method, "scheme": scheme, "rate": r.objective,
                   "verified": r.verified,
                   **dense_ok(multi, r, SCHEMES[scheme].sensing_security)}
            rows.append(row)
            print(row, flush=True)
    out["verify"] = {"runs": rows, "ok": all(r.get("ok", True) for r in rows if r.get("verified")),
                     "skipped": list(skip)}


def markdown(out: dict[str, Any]) -> str:
    lines = ["# Issue 9 floors (scripts/bench_nodes.py)", ""]
    if "energy" in out:
        e = out["energy"]
        lines += [f"Energy model on the paper scenario: P(0) = {e['hover_power_w']:.2f} W, "
                  f"least-power speed {e['min_power_speed_m_s']:.2f} m/s, least flight energy "
                  f"{e['min_flight_energy_j']:.1f} J.", ""]
    if "reduction" in out:
        lines += ["## Reduction", "", "| method | scheme | paper | two on top | |Δ| |",
                  "| --- | --- | ---: | ---: | ---: |"]
        for r in out["reduction"]["runs"]:
            if r["supported"]:
                lines.append(f"| {r['method']} | {r['scheme']} | {r['paper']:.10f} | "
                             f"{r['two_on_top']:.10f} | {r['difference']:.1e} |")
            else:
                lines.append(f"| {r['method']} | {r['scheme']} | refused | | |")
        lines.append("")
    if "monotone" in out:
        m = out["monotone"]
        lines += ["## Monotonicity (proposed, joint_nlp_from_ao)", "",
                  "| radius [m] | rate [bps/Hz] | verified | worst cap margin (4000/disk) |",
                  "| ---: | ---: | --- | ---: |"]
        for r in m["radius"]:
            if "refused" in r:
                lines.append(f"| {r['radius_m']:g} | refused: {r['refused'][:90]} | | |")
                continue
            lines.append(f"| {r['radius_m']:g} | {r['rate']:.6f} | {r['verified']} | "
                         f"{r['cap_margin']:.2e} |")
        lines += ["", f"Unconstrained design's energy {m['unconstrained_energy_j']:.1f} J; "
                  f"least flight energy {m['least_energy_j']:.1f} J.", "",
                  "| budget [J] | rate [bps/Hz] | energy [J] | verified |",
                  "| ---: | ---: | ---: | --- |"]
        for r in m["budget"]:
            lines.append(f"| {r['budget_j']:.1f} | {r['rate']:.6f} | {r['energy_j']:.1f} | "
                         f"{r['verified']} |")
        lines.append("")
    if "time" in out and "cold" in out["time"]:
        t = out["time"]
        lo, hi = t["load_average_1min"]["min"], t["load_average_1min"]["max"]
        lines += ["## Time (joint_nlp, proposed)", "",
                  f"{t['repeats']} pairs, interleaved (paper, multi, paper, ...); 1-minute "
                  f"load average {lo:.1f} to {hi:.1f} on 2 cores.", "",
                  "| | paper [s] | 2 + 2 nodes, 5 m [s] | ratio |",
                  "| --- | ---: | ---: | ---: |"]
        for kind, what in (("cold", "fresh process, builds included"),
                           ("warm", "solvers cached")):
            c = t[kind]
            cells = [f"{c[k]['median']:.2f} ({c[k]['min']:.2f} to {c[k]['max']:.2f})"
                     for k in ("paper_s", "multi_s", "ratio")]
            lines.append(f"| {kind} ({what}) | " + " | ".join(cells) + " |")
        lines.append("")
        lines.append("Median (least to largest). Rates of the multi-node solves: "
                     + ", ".join(f"{v:.6f}" for v in t["cold"]["rates"] + t["warm"]["rates"])
                     + f"; all verified: {t['cold']['verified'] and t['warm']['verified']}.")
        for r in t.get("random", []):
            lines.append(f"- random_scenario({r['seed']}, {r['run']}), 2 + 2 nodes, 5 m: "
                         f"{r['time_s']:.2f} s (solvers cached; ratio to the paper's warm "
                         f"median) {r['ratio']:.2f}, rate {r['rate']:.4f}, verified "
                         f"{r['verified']}")
        lines.append("")
    if "verify" in out:
        lines += ["## Dense verification (2 eavesdroppers, 5 m, 2 targets)", ""]
        if out["verify"].get("skipped"):
            lines += [f"Not run here: {', '.join(out['verify']['skipped'])} (`--skip`).", ""]
        lines += [
                  "| method | scheme | rate | verified | cap margin | target margin |",
                  "| --- | --- | ---: | --- | ---: | ---: |"]
        for r in out["verify"]["runs"]:
            if "rate" in r:
                lines.append(f"| {r['method']} | {r['scheme']} | {r['rate']:.6f} | "
                             f"{r['verified']} | {r['cap_margin']:.2e} | "
                             f"{r['target_margin']:.2e} |")
        lines.append("")
    return "\n".join(lines)


def readme_floors(out: dict[str, Any]) -> str:
    """The docs' summary of the study (block ``node-floors``), from the measurements."""
    lines = []
    if "reduction" in out:
        runs = [r for r in out["reduction"]["runs"] if r["supported"]]
        worst = max((r["difference"] for r in runs), default=float("nan"))
        methods_run = sorted({r["method"] for r in runs})
        skipped = out["reduction"].get("skipped") or []
        lines.append(f"- **Reduction.** One-element lists give the paper scenario itself; a "
                     f"second eavesdropper on top of the first changes no result of "
                     f"{len(runs)} method/scheme pairs of {', '.join(methods_run)} (largest "
                     f"difference {worst:.1e}"
                     + (f"; not run: {', '.join(skipped)}" if skipped else "") + ").")
    if "monotone" in out:
        m = out["monotone"]
        rad = ", ".join(f"{r['radius_m']:g} m: " + (f"{r['rate']:.4f}" if r["verified"]
                                                     else "refused before solving"
                                                     if "refused" in r else "failed")
                        + ("" if r.get("band_avoidable", True) else
                           " (no flyable path avoids the knife-edge band)")
                        for r in m["radius"])
        bud = ", ".join(f"{r['budget_j']:.0f} J: {r['rate']:.4f}" for r in m["budget"])
        lines.append(f"- **Monotonicity** (proposed, `joint_nlp_from_ao`, each run warm-"
                     f"started from the previous one). Error radius: {rad}. Energy budget "
                     f"(unconstrained design {m['unconstrained_energy_j']:.0f} J, least "
                     f"{m['least_energy_j']:.0f} J): {bud}.")
    if "verify" in out:
        v = [r for r in out["verify"]["runs"] if "rate" in r]   # designs (not refusals)
        ok = [r for r in v if r.get("verified")]
        worst = min((min(r["cap_margin"], r["target_margin"]) for r in ok), default=float("nan"))
        skipped = out["verify"].get("skipped") or []
        not_run = f" (not run: {', '.join(skipped)})" if skipped else ""
        lines.append(f"- **Verification.** {len(ok)} of {len(v)} designs on the 2-eavesdropper "
                     f"(5 m), 2-target scenario verified{not_run}; at 4000 distances per disk "
                     f"their least cap or floor margin is {worst:.1e}.")
    if "time" in out and "cold" in out["time"]:
        t = out["time"]
        c, w = t["cold"], t["warm"]
        rand = t.get("random", [])
        more = (f"; on random placements (`random_scenario({rand[0]['seed']}, run)`, 2 + 2 "
                f"nodes, 5 m, solvers cached) " + ", ".join(f"{r['ratio']:.1f}x" for r in rand)
                ) if rand else ""
        lines.append(
            f"- **Time** (`joint_nlp`, proposed; {t['repeats']} pairs interleaved in one run, "
            f"1-minute load average {t['load_average_1min']['min']:.1f} to "
            f"{t['load_average_1min']['max']:.1f} on 2 cores; median, range in brackets). "
            f"Each solve in a fresh process, solver builds included: "
            f"{c['multi_s']['median']:.1f} s against {c['paper_s']['median']:.1f} s, "
            f"{c['ratio']['median']:.2f}x ({c['ratio']['min']:.2f} to {c['ratio']['max']:.2f}). "
            f"Solvers cached: {w['multi_s']['median']:.2f} s against "
            f"{w['paper_s']['median']:.2f} s, {w['ratio']['median']:.2f}x "
            f"({w['ratio']['min']:.2f} to {w['ratio']['max']:.2f}). Required at most 3x: "
            f"{'met' if t['ok'] else 'not met'}{more}. The joint NLP's Hessian of the "
            f"Lagrangian: {t['hessian_instructions']['paper']:,} instructions on the paper "
            f"scenario, {t['hessian_instructions']['multi']:,} on this one.")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=["all", "table", "reduction", "monotone", "verify",
                                       "time", "readme"], default="all")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeats", type=int, default=5, help="pairs of the time floor")
    ap.add_argument("--time-one", choices=["paper", "multi"],
                    help=argparse.SUPPRESS)   # one cold solve (a child of the time part)
    ap.add_argument("--skip", action="append", default=[], metavar="METHOD",
                    help="leave METHOD out of the reduction and verify parts (recorded)")
    ap.add_argument("--out", default=str(REPO / "data" / "bench_nodes"))
    args = ap.parse_args()
    if args.time_one:
        print(json.dumps(time_one(args.time_one)))
        return 0
    path = Path(args.out + ".json")
    previous = json.loads(path.read_text()) if path.exists() else None
    out: dict[str, Any] = dict(previous or {})
    t0 = time.perf_counter()
    if args.part in ("all", "table"):
        write_table(out)
    if args.part in ("all", "reduction"):
        reduction(out, args.quick, tuple(args.skip))
    if args.part in ("all", "monotone"):
        monotone(out, args.quick)
    if args.part in ("all", "verify"):
        verify_designs(out, args.quick, tuple(args.skip))
    if args.part in ("all", "time"):
        time_floor(out, 2 if args.quick else args.repeats)
    if args.part != "readme":
        out["quick"] = args.quick
        out["wall_s"] = time.perf_counter() - t0
        measured = out.setdefault("part_provenance", {})
        for part in ("table", "reduction", "monotone", "verify", "time"):
            if args.part in ("all", part):
                measured[part] = provenance.provenance()
        path.write_text(json.dumps(provenance.stamp(out, previous), indent=1, default=float)
                        + "\n")
        Path(args.out + ".md").write_text(markdown(out) + "\n")
    if path.resolve() == (REPO / "data" / "bench_nodes.json") and not args.quick:
        import docs_blocks

        for page in docs_blocks.write({"features", "node-floors"}):
            print(f"wrote {page}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
