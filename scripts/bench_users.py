"""Floors of issue 26: several legitimate users, every method, the bound.

Parts (``--part``, default all):

``reduction``  K = 1 given as a one-point list is the paper's problem: every method and scheme
               gives the same objective and arrays as the point form (to 1e-12), and the
               stored paper results (``data/paper_results.h5``) re-verify to their values.
``random``     K = 2, 3, 4 on ``--runs`` random placements (the sweep's generator) at M = 4
               and 8: every design verifies; ``joint_nlp_from_ao`` >= ``ao``; ``global``
               (sum) >= every other method and its bound >= every value (where the methods
               accept K users; a refusal is recorded with its message).
``monotone``   proposed by ``joint_nlp``, users added one at a time (K = 1 to 4) on
               ``--runs`` random placements (N = 16, M = 4): the K design padded with a zero
               beam for the new user is feasible with the K design's sum secrecy, so the
               K + 1 solve is warm-started from it (the new beam set to a tiny multiple of
               the new user's steering vector, as a zero beam is a stationary point of the
               NLP in that beam), and its sum secrecy must not fall (to `VALUE_TOL`); the
               solve from the method's own start beside it, the chain going on from the
               better of the two. Written to
               ``data/bench_users_monotone.json`` (the docs block ``users-monotone``).
``time``       whole processes: ``nlp-isac run`` at K = 4, M = 8 against K = 1 (the paper's
               placement), interleaved ``--repeats`` times in one run.
``dense``      every stored design of ``random`` on a disk scenario checked at 4000 points
               per disk, every user and eavesdropper, against its stored per-user rates.

Writes ``data/bench_users.json`` (``monotone``: ``data/bench_users_monotone.json``), with
provenance; ``--quick`` runs a reduced set. Exit 1 when the ``monotone`` floor is not met.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from nlp_isac.core.errors import ScenarioError  # noqa: E402
from nlp_isac.core.result import Result  # noqa: E402
from nlp_isac.core.scenario import Scenario, paper_scenario, random_scenario  # noqa: E402
from nlp_isac.core.schemes import SCHEMES  # noqa: E402
from nlp_isac.io import provenance, results_file  # noqa: E402
from nlp_isac.methods.api import solve  # noqa: E402
from nlp_isac.model import nodes, secrecy, uncertainty  # noqa: E402
from nlp_isac.model.verify import verify  # noqa: E402

OUT = REPO / "data" / "bench_users.json"
MONOTONE_OUT = REPO / "data" / "bench_users_monotone.json"
METHODS = ("ao", "joint_nlp_from_ao", "global")
#: Values compared across methods agree to this (solver tolerances are ~1e-8 relative).
VALUE_TOL = 1e-6


def _solve(sc: Scenario, scheme: str, method: str, **kw: Any) -> Result | str:
    """A verified result, or the one-line reason the method refused or failed."""
    try:
        r = solve(sc, scheme, method, **kw)
    except ScenarioError as exc:
        return f"refused: {exc}"
    return r if r.verified else f"{r.status}: {r.message.splitlines()[0] if r.message else ''}"


def _arrays_equal(a: Result, b: Result) -> float:
    return max(float(np.max(np.abs(a.trajectory_m - b.trajectory_m))),
               float(np.max(np.abs(a.b - b.b))), float(np.max(np.abs(a.A_s - b.A_s))),
               abs(a.objective - b.objective))


def part_reduction(quick: bool) -> dict[str, Any]:
    sc = Scenario(slots=8) if quick else paper_scenario()
    listed = sc.replace(user_m=[sc.user_m])
    rows = []
    for method in ("ao",) if quick else ("ao", "ao_ipopt", "joint_nlp", "joint_nlp_from_ao"):
        for scheme in ("proposed", "no_sensing_security", "straight_flight", "mrt"):
            a, b = _solve(sc, scheme, method), _solve(listed, scheme, method)
            ok = isinstance(a, Result) and isinstance(b, Result)
            rows.append({"method": method, "scheme": scheme,
                         "max_difference": _arrays_equal(a, b) if ok else None,
                         "note": "" if ok else f"{a if isinstance(a, str) else b}"})
    stored = []
    path = REPO / "data" / "paper_results.h5"
    if path.exists():
        scenario, results = results_file.read_results(path)
        for (scheme, method), r in results.items():
            v = verify(scenario, r.trajectory_m, r.b, r.A_s,
                       caps=SCHEMES[scheme].sensing_security)
            stored.append({"scheme": scheme, "method": method, "verified": bool(v.ok),
                           "difference": abs(v.objective - r.objective)})
    return {"rows": rows, "stored": stored,
            "floor_met": all(r["max_difference"] is not None and r["max_difference"] <= 1e-12
                             for r in rows if "does not apply" not in r["note"])
            and all(s["verified"] and s["difference"] <= 1e-12 for s in stored)}


def _instance(K: int, M: int, run: int, quick: bool) -> Scenario:
    base = Scenario(antennas=M, slots=8 if quick else 24)
    return random_scenario(26, run, base, users=K)


def part_random(runs: int, quick: bool) -> dict[str, Any]:
    rows = []
    for K in (2, 3, 4):
        for M in (4, 8):
            for run in range(runs):
                sc = _instance(K, M, run, quick)
                got = {m: _solve(sc, "proposed", m) for m in METHODS}
                vals = {m: r.objective for m, r in got.items() if isinstance(r, Result)}
                bound = (got["global"].stats.get("upper_bound_bps_hz")
                         if isinstance(got["global"], Result) else None)
                rows.append({
                    "K": K, "M": M, "run": run, "values": vals,
                    "refused": {m: r for m, r in got.items() if isinstance(r, str)},
                    "bound": bound,
                    "joint_ge_ao": (vals["joint_nlp_from_ao"] >= vals["ao"] - VALUE_TOL
                                    if {"ao", "joint_nlp_from_ao"} <= vals.keys() else None),
                    "global_ge_all": (all(vals["global"] >= v - VALUE_TOL for v in vals.values())
                                      if "global" in vals else None),
                    "bound_ge_all": (all(bound >= v - VALUE_TOL for v in vals.values())
                                     if bound is not None else None)})
                print(json.dumps(rows[-1]), file=sys.stderr)
    return {"rows": rows}


#: The new user's beam in a warm start, as a fraction of sqrt(P_max): 1e-10 of the power
#: budget, so the start stays feasible to the verifier's relative 1e-6 and its objective
#: within about 1e-8 of the zero beam's, while the NLP's gradient in that beam is not zero.
NEW_BEAM_SCALE = 1e-5
#: The placements (``--runs``) and sizes of ``monotone``.
MONOTONE_SLOTS, MONOTONE_ANTENNAS, MONOTONE_USERS = 16, 4, 4


def padded(r: Result, sc: Scenario, scale: float = 0.0) -> tuple[Result, float]:
    """``r``'s design with one more beam, ``scale sqrt(P_max)`` times the new user's unit
    steering vector at each slot (``scale = 0``: a zero beam, feasible with ``r``'s objective:
    the covariance is the same and the new user's secrecy rate is 0); ``sc`` has the one more
    user last. Returns the result (``verified`` by the verifier) and its verified objective
    (nan when it does not verify)."""
    N, K, M = r.b.shape
    phi = nodes.nodes(sc, r.trajectory_m).phi[K]                          # (N, M)
    new = scale * np.sqrt(sc.p_max_w) * phi / np.linalg.norm(phi, axis=1, keepdims=True)
    b = np.concatenate([r.b, new[:, None, :]], axis=1)
    v = verify(sc, r.trajectory_m, b, r.A_s, caps=SCHEMES[r.scheme].sensing_security)
    out = Result(r.scheme, r.method, r.status, r.trajectory_m.copy(), b, r.A_s.copy(),
                 r.objective_history, verified=bool(v.ok))
    return out, (v.objective if v.ok else float("nan"))


def monotone_instance(run: int, quick: bool) -> Scenario:
    """Placement ``run`` of ``monotone``: the sweep's generator with `MONOTONE_USERS` users."""
    base = Scenario(antennas=MONOTONE_ANTENNAS, slots=8 if quick else MONOTONE_SLOTS)
    return random_scenario(26, run, base, users=MONOTONE_USERS)


def part_monotone(runs: int, quick: bool) -> dict[str, Any]:
    """Per placement and K: the solve warm-started from the padded K design (``warm``) and the
    solve from the method's own start (``own``); the chain goes on from the better of the two
    (``objective``), so each warm start pads the best design found at K."""
    method = "joint_nlp"
    rows = []
    for run in range(runs):
        full = monotone_instance(run, quick)
        users = [tuple(map(float, p)) for p in np.atleast_2d(np.asarray(full.user_m, float))]
        prev: Result | None = None
        steps: list[dict[str, Any]] = []
        for K in range(1, MONOTONE_USERS + 1):
            sc = full.replace(user_m=users[0] if K == 1 else users[:K])
            step: dict[str, Any] = {"K": K}
            t = time.perf_counter()
            own = _solve(sc, "proposed", method)
            got = {"own": own}
            if prev is not None:
                zero, f_zero = padded(prev, sc)
                start, f_start = padded(prev, sc, NEW_BEAM_SCALE)
                step.update(zero_start_verified=zero.verified,
                            zero_start_difference=abs(f_zero - prev.objective),
                            start_verified=start.verified, start_objective=f_start)
                got["warm"] = warm = _solve(sc, "proposed", method, warm_start=start)
                step["warm_start"] = warm.stats.get("warm_start") \
                    if isinstance(warm, Result) else None
            step["time_s"] = time.perf_counter() - t
            for name, r in got.items():
                step[name] = r.objective if isinstance(r, Result) else r
            solved = [r for r in got.values() if isinstance(r, Result)]
            if not solved:
                steps.append(step)
                break
            prev = max(solved, key=lambda r: r.objective)
            rates = secrecy.user_secrecy_rates(sc, prev.trajectory_m, prev.b, prev.A_s)
            step.update(objective=prev.objective,
                        user_rates=[float(x) for x in rates.mean(axis=1)])
            steps.append(step)
            print(json.dumps({"run": run, **step}), file=sys.stderr)
        ok = len(steps) == MONOTONE_USERS and all(
            isinstance(s.get("warm"), float) and s["warm"] >= a["objective"] - VALUE_TOL
            and s["zero_start_verified"] and s["zero_start_difference"] <= 1e-12
            and s["start_verified"] and s["warm_start"] == f"proposed/{method}"
            for a, s in zip(steps, steps[1:], strict=False))
        rows.append({"run": run, "users_m": users, "steps": steps, "nondecreasing": ok})
    return {"method": method, "slots": 8 if quick else MONOTONE_SLOTS,
            "antennas": MONOTONE_ANTENNAS, "new_beam_scale": NEW_BEAM_SCALE,
            "tolerance": VALUE_TOL, "rows": rows,
            "floor_met": bool(rows) and all(r["nondecreasing"] for r in rows)}


def _whole_run(sc: Scenario, tmp: Path, tag: str) -> float:
    path = tmp / f"{tag}.toml"
    path.write_text(sc.to_toml())
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "nlp_isac", "run", "--scenario", str(path),
                    "--out", str(tmp / f"{tag}.h5"), "--force"], check=True,
                   capture_output=True)
    return time.perf_counter() - t


def part_time(repeats: int) -> dict[str, Any]:
    one = Scenario(antennas=8)
    four = _instance(4, 8, 0, False)
    ratios = []
    with tempfile.TemporaryDirectory() as d:
        for i in range(repeats):
            t1 = _whole_run(one, Path(d), f"k1_{i}")
            t4 = _whole_run(four, Path(d), f"k4_{i}")
            ratios.append(t4 / t1)
    return {"ratios": ratios, "median": float(np.median(ratios)),
            "floor_met": float(np.median(ratios)) <= 3.0}


def part_dense(runs: int, quick: bool) -> dict[str, Any]:
    rows = []
    for K in (2, 3):
        sc = _instance(K, 4, 0, quick).replace(eavesdropper_error_m=3.0)
        for m in ("joint_nlp_from_ao", "ao"):
            r = _solve(sc, "proposed", m)
            if not isinstance(r, Result):
                rows.append({"K": K, "method": m, "note": r})
                continue
            margin, rate = uncertainty.dense_check(sc, r.trajectory_m, r.b, r.A_s, samples=4000)
            stored = secrecy.eavesdropper_rates(sc, r.trajectory_m, r.b, r.A_s)
            rows.append({"K": K, "method": m, "min_cap_margin": float(np.min(margin)),
                         "rate_excess": float(np.max(rate - stored))})
    return {"rows": rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", action="append",
                    choices=("reduction", "random", "monotone", "time", "dense"))
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    parts = args.part or ["reduction", "random", "monotone", "time", "dense"]
    old = json.loads(OUT.read_text()) if OUT.exists() else {}
    doc = dict(old)
    runs = 2 if args.quick else args.runs
    todo = {"reduction": lambda: part_reduction(args.quick),
            "random": lambda: part_random(runs, args.quick),
            "monotone": lambda: part_monotone(runs, args.quick),
            "time": lambda: part_time(args.repeats), "dense": lambda: part_dense(runs, args.quick)}
    code = 0
    for p in parts:
        if p == "monotone":   # a data file of its own
            before = json.loads(MONOTONE_OUT.read_text()) if MONOTONE_OUT.exists() else None
            mono = todo[p]() | {"quick": args.quick}
            MONOTONE_OUT.write_text(json.dumps(provenance.stamp(mono, before), indent=1,
                                               default=str) + "\n")
            print(f"monotone: floor {'met' if mono['floor_met'] else 'NOT met'}",
                  file=sys.stderr)
            code = 0 if mono["floor_met"] else 1
            continue
        doc[p] = todo[p]() | {"quick": args.quick}
        print(f"{p}: done", file=sys.stderr)
    if set(parts) - {"monotone"}:
        OUT.write_text(json.dumps(provenance.stamp(doc, old or None), indent=1, default=str)
                       + "\n")
    return code


if __name__ == "__main__":
    raise SystemExit(main())
