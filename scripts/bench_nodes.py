"""Floors of issue 9: several eavesdroppers and targets, error disks, energy budgets.

Parts (``--part``, default all):

``table``      which method honours which feature, per scheme (from the registry), written
               into README.md between the ``features`` markers, and the energy model's
               numbers on the paper scenario.
``reduction``  one-element lists give the paper scenario itself; a second eavesdropper on
               top of the first changes no result of any method (to 1e-9).
``monotone``   proposed, ``joint_nlp_from_ao``: the secrecy rate does not rise as
               ``eavesdropper_error_m`` grows through 0, 5, 10, 20 m (each run warm-started
               from the previous one), nor as the energy budget tightens from above the
               unconstrained design's energy to the least flight energy + 1 %.
``verify``     every stored design meets every disk's cap and every target's floor at 4000
               distances per disk.
``time``       2 eavesdroppers (error 5 m) and 2 targets with ``joint_nlp``: at most 3x the
               paper scenario's time (measured in the ``verify`` part, both in one run, and
               on two random placements).

Writes ``data/bench_nodes.json`` and ``data/bench_nodes.md``; ``--quick`` runs a reduced set
(fewer methods, radii and budgets) for CI.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from nlp_isac import energy, uncertainty  # noqa: E402
from nlp_isac.errors import ScenarioError  # noqa: E402
from nlp_isac.result import Result  # noqa: E402
from nlp_isac.scenario import Scenario, paper_scenario  # noqa: E402
from nlp_isac.schemes import FEATURES, SCHEMES, methods, solve, solve_schemes  # noqa: E402

VERIFY_RTOL = 1e-6
BEGIN, END = "<!-- features:begin (scripts/bench_nodes.py) -->", "<!-- features:end -->"
FLOORS_BEGIN, FLOORS_END = ("<!-- node-floors:begin (scripts/bench_nodes.py) -->",
                            "<!-- node-floors:end -->")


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
    sc = paper_scenario()
    out["energy"] = {
        "hover_power_w": float(energy.propulsion_power_w(sc, 0.0)),
        "min_power_speed_m_s": energy.min_power_speed_m_s(sc),
        "min_flight_energy_j": energy.min_flight_energy_j(sc),
    }
    readme = REPO / "README.md"
    text = readme.read_text(encoding="utf-8")
    e = out["energy"]
    block = (f"{BEGIN}\n{feature_table()}\n\nThe energy model on the paper's scenario: "
             f"P(0) = {e['hover_power_w']:.2f} W, least power at "
             f"{e['min_power_speed_m_s']:.1f} m/s, least flight energy "
             f"{e['min_flight_energy_j']:.1f} J (the straight flight's).\n{END}")
    if BEGIN in text:
        text = re.sub(re.escape(BEGIN) + ".*?" + re.escape(END), lambda _: block, text,
                      flags=re.S)
    else:
        raise SystemExit(f"README.md lacks the marker {BEGIN!r}")
    readme.write_text(text, encoding="utf-8")
    print(feature_table())
    print(json.dumps(out["energy"], indent=1))


def dense_ok(sc: Scenario, r: Result, sensing_security: bool) -> dict[str, float]:
    """Worst cap margin and target margin at 4000 distances per disk (exact points for
    radius 0) and whether both hold to the verifier's tolerance."""
    from nlp_isac import model

    margin, _ = uncertainty.dense_check(sc, r.trajectory_m, r.b, r.A_s, samples=4000)
    mg = model.margins(sc, r.trajectory_m, r.b, r.A_s)
    cap = float(margin.min()) if sensing_security else float("inf")
    return {"cap_margin": cap, "target_margin": float(mg.target.min()),
            "ok": bool(cap >= -VERIFY_RTOL and mg.target.min() >= -VERIFY_RTOL)}


def supported(sc: Scenario, method: str, scheme: str) -> bool:
    entry = methods()[method]
    return scheme in entry.schemes and sc.without_duplicates().features <= \
        entry.features_for(SCHEMES[scheme])


def reduction(out: dict[str, Any], quick: bool) -> None:
    base = Scenario(slots=8) if quick else paper_scenario()
    one = base.replace(target_m=[list(base.target_m)], eavesdropper_m=[list(base.eavesdropper_m)],
                       gamma_t=[base.gamma_t], gamma_e=[base.gamma_e], eavesdropper_error_m=[0.0])
    two = base.replace(eavesdropper_m=(base.eavesdropper_m, base.eavesdropper_m))
    rows = []
    names = ["ao", "joint_nlp"] if quick else [m for m in methods() if m != "global"]
    for method in names:
        for scheme in methods()[method].schemes:
            if not supported(two, method, scheme):
                rows.append({"method": method, "scheme": scheme, "supported": False})
                continue
            a = solve(base, scheme, method)
            b = solve(two, scheme, method)
            rows.append({"method": method, "scheme": scheme, "supported": True,
                         "paper": a.objective, "two_on_top": b.objective,
                         "difference": abs(a.objective - b.objective),
                         "ok": bool(a.verified and b.verified
                                    and abs(a.objective - b.objective) <= 1e-9)})
            print(rows[-1], flush=True)
    out["reduction"] = {"one_element_lists_equal_paper": one == base, "runs": rows}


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


def verify_and_time(out: dict[str, Any], quick: bool, skip: tuple[str, ...] = ()) -> None:
    import os

    from nlp_isac.scenario import random_scenario

    base = paper_scenario()
    multi = multi_scenario(base)
    load = os.getloadavg()[0]
    t_ref, ref = timed(base)       # each first in this process: builds included on both
    t_multi, res = timed(multi)
    out["time"] = {"paper_s": t_ref, "multi_s": t_multi, "ratio": t_multi / t_ref,
                   "paper_rate": ref.objective, "multi_rate": res.objective,
                   "multi_verified": res.verified, "ok": t_multi <= 3.0 * t_ref,
                   "paper_build_s": ref.stats.get("build_time_s", 0.0),
                   "multi_build_s": res.stats.get("build_time_s", 0.0),
                   "load_average_1min": load}
    print(out["time"], flush=True)
    rand = []
    for run in RANDOM_RUNS:     # robustness: other placements (solvers of the shape cached)
        sc = random_scenario(RANDOM_SEED, run, targets=2, eavesdroppers=2).replace(
            eavesdropper_error_m=5.0)
        t_r, r = timed(sc)
        # its solvers are built: against the paper's time without its build
        t_paper = t_ref - float(ref.stats.get("build_time_s", 0.0))
        rand.append({"seed": RANDOM_SEED, "run": run, "time_s": t_r, "ratio": t_r / t_paper,
                     "rate": r.objective, "verified": r.verified})
        print(rand[-1], flush=True)
    out["time"]["random"] = rand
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
    if "time" in out:
        t = out["time"]
        lines += ["## Time (joint_nlp, proposed)", "",
                  f"Paper scenario {t['paper_s']:.2f} s; 2 eavesdroppers (5 m) + 2 targets "
                  f"{t['multi_s']:.2f} s: ratio {t['ratio']:.2f} (floor 3)."]
        if "paper_build_s" in t:
            lines.append(f"Both include building their solvers ({t['paper_build_s']:.2f} s and "
                         f"{t['multi_build_s']:.2f} s); 1-minute load average "
                         f"{t['load_average_1min']:.1f} on 2 cores.")
        for r in t.get("random", []):
            lines.append(f"- random_scenario({r['seed']}, {r['run']}), 2 + 2 nodes, 5 m: "
                         f"{r['time_s']:.2f} s (solvers cached; ratio to the paper's time "
                         f"without its build) {r['ratio']:.2f}, rate "
                         f"{r['rate']:.4f}, verified {r['verified']}")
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


def replace_block(begin: str, end: str, body: str) -> None:
    readme = REPO / "README.md"
    text = readme.read_text(encoding="utf-8")
    if begin not in text or end not in text:
        raise SystemExit(f"README.md lacks the markers {begin!r} ... {end!r}")
    block = f"{begin}\n{body}\n{end}"
    text = re.sub(re.escape(begin) + ".*?" + re.escape(end), lambda _: block, text, flags=re.S)
    readme.write_text(text, encoding="utf-8")


def readme_floors(out: dict[str, Any]) -> str:
    """The README's summary of the floors, from the stored measurements."""
    lines = []
    if "reduction" in out:
        runs = [r for r in out["reduction"]["runs"] if r["supported"]]
        worst = max((r["difference"] for r in runs), default=float("nan"))
        lines.append(f"- **Reduction.** One-element lists give the paper scenario itself; a "
                     f"second eavesdropper on top of the first changes no result of "
                     f"{len(runs)} method/scheme pairs (largest difference {worst:.1e}).")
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
    if "time" in out:
        t = out["time"]
        rand = t.get("random", [])
        more = (f"; on random placements (`random_scenario({rand[0]['seed']}, run)`, 2 + 2 "
                f"nodes, 5 m, solvers already built, against the paper without its build) "
                + ", ".join(
                    f"{r['ratio']:.1f}x" for r in rand)) if rand else ""
        load = (f", 1-minute load average {t['load_average_1min']:.1f} on 2 cores"
                if "load_average_1min" in t else "")
        lines.append(f"- **Time** (`joint_nlp`, proposed, one process, each including its "
                     f"solver build{load}): {t['multi_s']:.1f} s against "
                     f"{t['paper_s']:.1f} s on the paper scenario, {t['ratio']:.1f}x "
                     f"(floor 3x: {'met' if t['ok'] else 'not met'}){more}.")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=["all", "table", "reduction", "monotone", "verify",
                                       "readme"], default="all")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--skip", action="append", default=[], metavar="METHOD",
                    help="leave METHOD out of the verify part (recorded in the output)")
    ap.add_argument("--out", default=str(REPO / "data" / "bench_nodes"))
    args = ap.parse_args()
    path = Path(args.out + ".json")
    out: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {}
    t0 = time.perf_counter()
    if args.part in ("all", "table"):
        write_table(out)
    if args.part in ("all", "reduction"):
        reduction(out, args.quick)
    if args.part in ("all", "monotone"):
        monotone(out, args.quick)
    if args.part in ("all", "verify"):
        verify_and_time(out, args.quick, tuple(args.skip))
    if args.part in ("all", "readme"):
        replace_block(FLOORS_BEGIN, FLOORS_END, readme_floors(out))
    out["quick"] = args.quick
    out["wall_s"] = time.perf_counter() - t0
    path.write_text(json.dumps(out, indent=1, default=float) + "\n")
    Path(args.out + ".md").write_text(markdown(out) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
