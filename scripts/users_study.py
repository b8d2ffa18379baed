"""Secrecy rate against the number K of users: K = 1..6, sum and min objective, every scheme
that serves K users, each by method ao where it can, else the first method the skip rule
names.

Placement family (fixed, deterministic): the paper scenario at ``--slots`` slots; user 1 is
the paper's user, users 2..6 are added one at a time on points of the paper's node region
drawn from ``numpy.random.default_rng(SeedSequence(--seed))`` in turn, a point the
scenario's own checks refuse (closer than `nlp_isac.core.scenario.MIN_USER_SEPARATION_M` to
a user or an eavesdropper) skipped for the next draw. Scenario K holds the first K points
(K = 1: the paper's point form).

Per (objective, K, scheme): every scheme of `nlp_isac.core.schemes.SCHEMES`, solved by
`METHOD` (``ao``) when the one skip rule (`nlp_isac.methods.api.skip`) lets it, else by the
first method that rule names as able (for the min objective with K >= 2 and the SDR-based
schemes, which ``ao`` does not serve: ``joint_nlp``, the joint NLP from its K-user per-slot
SDR start). A scheme whose inputs fail `nlp_isac.methods.api.check_inputs` (zero forcing
needs K <= M) is refused. The schemes of one method are solved together by
`nlp_isac.methods.api.solve_schemes` (so ``no_sensing_security`` starts from ``proposed``).
A point is its method, its verified objective (bps/Hz: the sum or the least of the users'
average secrecy rates) and each user's average secrecy rate; a refused, skipped or
unverified point stores ``value`` null and the reason (the figure leaves it out, never
draws 0).

Writes ``--out`` (JSON with provenance) and the figure
(`nlp_isac.report.users.plot_secrecy_vs_users`) to ``--figure``::

    nice python scripts/users_study.py                      # data/users_study.json + PNG
    python scripts/users_study.py --plot-only               # the figure from the JSON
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
from nlp_isac.core.scenario import PAPER_REGION_M, Scenario, paper_scenario  # noqa: E402
from nlp_isac.core.schemes import SCHEMES  # noqa: E402
from nlp_isac.io import provenance  # noqa: E402
from nlp_isac.methods import api  # noqa: E402
from nlp_isac.model import secrecy  # noqa: E402

OUT = REPO / "data" / "users_study.json"
FIGURE = REPO / "data" / "figures" / "secrecy_vs_users.png"
METHOD = "ao"
OBJECTIVES = ("sum", "min")


def user_points(base: Scenario, count: int, seed: int) -> list[tuple[float, float]]:
    """The paper's user, then ``count - 1`` points drawn in the paper's region, each kept only
    when the scenario with it passes the Scenario's own user checks."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    (x0, x1), (y0, y1) = PAPER_REGION_M
    points = [tuple(float(v) for v in base.user_m)]
    while len(points) < count:
        u = rng.random(2)
        p = (float(x0 + (x1 - x0) * u[0]), float(y0 + (y1 - y0) * u[1]))
        try:
            base.replace(user_m=tuple(points) + (p,))
        except ScenarioError:
            continue
        points.append(p)
    return points


def scenario(base: Scenario, points: list[tuple[float, float]], k: int,
             objective: str) -> Scenario:
    """Scenario K of the family (the paper's point form for K = 1)."""
    users: Any = points[0] if k == 1 else tuple(points[:k])
    return base.replace(user_m=users, objective=objective)


def point_method(sc: Scenario, scheme: str) -> tuple[str | None, str | None]:
    """The method of one point and, when no method solves it, why: `METHOD` when the skip
    rule lets it, else the first method the rule names as able."""
    sk = api.skip(sc, scheme, METHOD)
    if sk is None:
        return METHOD, None
    return (sk.able[0], None) if sk.able else (None, sk.detail)


def study_point(sc: Scenario) -> list[dict[str, Any]]:
    """Every scheme's row at one scenario (solved, or why not)."""
    rows: list[dict[str, Any]] = []
    solvable: dict[str, list[str]] = {}
    for name in SCHEMES:
        method, reason = point_method(sc, name)
        if method is not None:
            try:
                api.check_inputs(sc, [name], method)
            except ScenarioError as exc:
                reason = f"refused: {exc}"
        if reason is None:
            solvable.setdefault(str(method), []).append(name)
        else:
            rows.append({"scheme": name, "method": method, "value": None,
                         "user_values": None, "status": "refused", "message": reason,
                         "solve_time_s": None})
    t0 = time.perf_counter()
    for method, names in solvable.items():
        for name, r in api.solve_schemes(sc, names, method, infeasible="record").items():
            ok = bool(r.verified)
            per_user = (secrecy.user_secrecy_rates(sc, r.trajectory_m, r.b, r.A_s)
                        .mean(axis=1) if ok else None)
            rows.append({"scheme": name, "method": method,
                         "value": float(r.objective) if ok else None,
                         "user_values": None if per_user is None
                         else [float(v) for v in per_user],
                         # a scenario the method refuses inside its solve: not a solver's
                         "status": "refused" if r.stats.get("infeasible_input")
                         else str(r.status),
                         "message": "" if ok else str(r.message),
                         "solve_time_s": float(r.solve_time_s),
                         "iterations": int(r.iterations)})
    order = list(SCHEMES)
    rows.sort(key=lambda row: order.index(row["scheme"]))
    print(f"  K={sc.n_users} {sc.objective}: " + ", ".join(
        f"{row['scheme']} ({row['method']}) {row['value']:.4f}" if row["value"] is not None
        else f"{row['scheme']} -" for row in rows) + f" ({time.perf_counter() - t0:.0f} s)",
        flush=True)
    return rows


def run(slots: int, users: int, seed: int) -> dict[str, Any]:
    base = paper_scenario().replace(slots=slots)
    points = user_points(base, users, seed)
    rows = []
    for objective in OBJECTIVES:
        for k in range(1, users + 1):
            sc = scenario(base, points, k, objective)
            for row in study_point(sc):
                rows.append({"objective": objective, "users": k, **row})
    return {"preferred_method": METHOD, "seed": seed, "slots": slots, "antennas": base.antennas,
            "user_points_m": [list(p) for p in points], "base_scenario": base.to_dict(),
            "rows": rows}


def plot(data: dict[str, Any], figure: Path) -> Path:
    from nlp_isac.report.plots import save_figure
    from nlp_isac.report.users import plot_secrecy_vs_users

    fig, _ = plot_secrecy_vs_users(data["rows"])
    return save_figure(fig, figure.parent, figure.stem, formats=("png",))[0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--slots", type=int, default=16, help="slots N (default 16)")
    ap.add_argument("--users", type=int, default=6, help="largest K (default 6)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the added users (default 1)")
    ap.add_argument("--out", type=Path, default=OUT, help="JSON file (default %(default)s)")
    ap.add_argument("--figure", type=Path, default=FIGURE, help="PNG (default %(default)s)")
    ap.add_argument("--plot-only", action="store_true", help="draw the figure from --out")
    args = ap.parse_args(argv)
    if args.plot_only:
        data = json.loads(args.out.read_text(encoding="utf-8"))
    else:
        data = run(args.slots, args.users, args.seed)
        old = (json.loads(args.out.read_text(encoding="utf-8")) if args.out.exists()
               else None)
        args.out.write_text(json.dumps(provenance.stamp(data, old), indent=1) + "\n",
                            encoding="utf-8")
        print(f"wrote {args.out}")
    print(f"wrote {plot(data, args.figure)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
