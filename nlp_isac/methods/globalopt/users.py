"""Method ``global`` for K >= 1 users: the registered function, and the K >= 2 design and bound.

`solve_global` runs `nlp_isac.methods.globalopt.method.solve_one_user` for one user (the same
code path) and, for K >= 2 users, schemes with optimized beams (objective ``"sum"`` or
``"min"``, either eavesdropper model), `solve_users`:

Bound. User k's secrecy rate in a K-user design equals its rate in the one-user design
(b_k, A_s + sum_{j != k} b_j b_j^H) of the scenario with user k alone (`single_users`) when the
eavesdroppers hear the other streams as noise, and is at most that when they cancel them;
floors, caps and power read the whole covariance, the same in both (docs/design/proofs.md).
So R_k[n] <= F*_k(rho[n]): for ``"sum"`` the cell DP (`method.run_bound`) over the sum of the
users' cell bounds (`cells.summed_bounds`); for ``"min"`` the least over k of user k's own
cell-DP bound (the work budget split evenly); ``straight_flight``: the users' per-slot (P2)
bounds on the line.
Value. The per-slot K-user SDR (`nlp_isac.methods.joint.users.users_sdr`, the scenario's
per-slot objective) at every point of the raster (``grid_spacing_m``, interpolated onto
``raster_spacing_m``), the DP over that map (for ``"min"`` it maximizes the mean of the least
user's rate, a lower bound of the objective), the K-user designs of the path; then the joint
NLP from that design, from its own start, ``joint_nlp_from_ao`` where the AO takes the
scenario, and from a verified ``warm_start``; for ``"sum"`` the best design's slots are
re-solved by the K-user SDR step (a slot kept where it is better). The best verified design.

Inputs: a `Scenario`, a `SchemeSpec`, the method's options; output: a `Result` with b
(N, K, M) sqrt(W), A_s (N, M, M) W, its stats those of `method` plus ``users`` and (for
``"min"`` and ``straight_flight``) ``bound_per_user_bps_hz``, each user's bound of its average.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from nlp_isac.core import options as opt
from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.options import GlobalOptions, given
from nlp_isac.core.result import Result
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SchemeSpec
from nlp_isac.methods.globalopt import cells, dp, method
from nlp_isac.methods.joint.users import users_sdr
from nlp_isac.methods.nlp import users_start_options
from nlp_isac.methods.registry import Progress
from nlp_isac.model import secrecy
from nlp_isac.model.verify import verify
from nlp_isac.steps import multiuser_step
from nlp_isac.steps.protocol import TRAJECTORY_STEPS, check_ao_users

__all__ = ["USERS_RELAXATION", "single_users", "slot_values", "solve_global", "solve_users",
           "users_bound"]

#: What the K-user bound adds to the one-user relaxation (``bound_relaxation["users"]``).
USERS_RELAXATION = {
    "sum": "per-user single-user optima, power not shared: user k's rate with the other "
           "users' beams counted in the sensing covariance is a single-user design of user k "
           "(docs/design/proofs.md); each cell's bound is the sum of the users' cell bounds, "
           "the ends the sum of the users' (P2) bounds",
    "min": "per-user single-user optima, power not shared: the least over the users of each "
           "user's single-user cell-DP bound of its own average (the work budget split "
           "evenly among the users)",
}


def solve_global(sc: Scenario, spec: SchemeSpec, options: dict[str, Any],
                 warm_start: Result | None, progress: Progress | None) -> Result:
    """Method ``global`` for one scheme (signature of
    `nlp_isac.methods.registry.register_method`): `method.solve_one_user` for K = 1,
    `solve_users` for K >= 2."""
    if sc.n_users == 1:
        return method.solve_one_user(sc, spec, options, warm_start, progress)
    return solve_users(sc, spec, options, warm_start, progress)


def single_users(sc: Scenario) -> list[Scenario]:
    """The one-user scenarios of ``sc``: user k alone (a point), every other field kept."""
    return [sc.replace(user_m=(float(u[0]), float(u[1]))) for u in sc.users]


def slot_values(sc: Scenario, points: np.ndarray, *, caps: bool,
                options: multiuser_step.MultiuserOptions
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The K-user per-slot SDR design at each of ``points`` (P, 2) m, each a slot: (value
    (P,) bps/Hz, b (P, K, M), A_s (P, M, M)). The value is the per-slot objective (sum, or
    least, of the users' secrecy rates), ``-inf`` where the design fails the rigorous slot
    check (`method._slot_ok`)."""
    b, A, _ = users_sdr(sc, points, caps=caps, options=options)
    r = secrecy.user_secrecy_rates(sc, points, b, A)                      # (K, P)
    v = np.sum(r, axis=0) if sc.objective == "sum" else np.min(r, axis=0)
    return np.where(method._slot_ok(sc, points, b, A, caps), v, -np.inf), b, A


def _map_path(sc: Scenario, caps: bool, opts: GlobalOptions,
              mopts: multiuser_step.MultiuserOptions, stats: dict) -> np.ndarray:
    """The DP path (N, 2) over the K-user value map (module docstring). Feasibility reads no
    user (b = 0 meets every user-free constraint), so the mask and the path check are the
    one-user scenario's (`method._feasible_mask`, `method._checked_path`)."""
    g, h, _ = opts.spacings(sc)
    coarse, fine = dp.raster(sc, g), dp.raster(sc, h)
    pts = coarse.points
    reach = method._reachable(sc, pts)
    vals = np.full(len(pts), -np.inf)
    vals[reach] = slot_values(sc, pts[reach], caps=caps, options=mopts)[0]
    one = single_users(sc)[0]
    feas = method._feasible_mask(one, fine, caps)
    fmap = np.where(feas, method._interpolate(coarse, vals, fine), -np.inf)
    rho, checked = method._checked_path(one, caps, fine, fmap.ravel())
    stats.update({"map_positions": int(reach.sum()) + checked, "grid_spacing_m": g,
                  "raster_spacing_m": h})
    return rho


def _ao_takes(sc: Scenario, spec: SchemeSpec) -> bool:
    """Whether the AO (and so ``joint_nlp_from_ao``) takes the scenario: not the ``"min"``
    objective with optimized beams (`check_ao_users`)."""
    try:
        check_ao_users(sc, spec, TRAJECTORY_STEPS["trust_region_sca"])
    except ScenarioError:
        return False
    return True


def solve_users(sc: Scenario, spec: SchemeSpec, options: dict[str, Any],
                warm_start: Result | None, progress: Progress | None) -> Result:
    """Method ``global`` for one scheme of a K >= 2 user scenario (module docstring)."""
    opts = opt.parse_section(GlobalOptions, options.get("global") or {}, "global")
    t0 = time.perf_counter()
    ss = spec.sensing_security
    stats: dict[str, Any] = {"solver": "global/k-user-sdr-map+dp+cell-bound",
                             "gap_tol": opts.gap_tol, "users": sc.n_users}

    def report(**event: Any) -> None:
        if progress:
            progress({"scheme": spec.name, "method": "global", **event})

    bf = users_start_options(given(options, "beamforming"))
    mopts = multiuser_step.multiuser_options(bf)
    report(event="map", message="K-user value map and DP path")
    rho = (secrecy.straight_trajectory(sc) if spec.fixed_trajectory
           else _map_path(sc, ss, opts, mopts, stats))
    v, b, A = slot_values(sc, rho, caps=ss, options=mopts)
    stats["map_time_s"] = time.perf_counter() - t0
    dp_value = secrecy.average_secrecy_rate(sc, rho, b, A)
    stats["dp_value_bps_hz"] = dp_value
    ok = bool(np.all(np.isfinite(v)))
    best = (dp_value if ok else -np.inf, dp_value, rho, b, A)
    if opts.polish:
        best = _polished(sc, spec, options, warm_start, best, bf, stats)
    stats["polish_time_s"] = time.perf_counter() - t0 - stats["map_time_s"]
    _, value, rho, b, A = best
    if opts.bound:
        report(event="bound", message=f"K-user bound (value {value:.4f})")
        t_b = time.perf_counter()
        stats.update(users_bound(sc, spec, value, opts, report))
        stats["bound_time_s"] = time.perf_counter() - t_b
    return method._finish(sc, spec, rho, b, A, stats, t0, value, opts)


def _polished(sc: Scenario, spec: SchemeSpec, options: dict[str, Any],
              warm_start: Result | None, best: tuple, bf: Any, stats: dict) -> tuple:
    """The best verified design (score, value, rho, b, A) among ``best`` (the DP design) and
    the polish runs (module docstring)."""
    ss = spec.sensing_security
    _, _, rho, b, A = best
    starts: list[tuple[str, Result | None]] = []
    if np.isfinite(best[0]):
        starts.append(("joint_nlp", method._design_result(sc, spec.name, rho, b, A, stats)))
    if not spec.fixed_trajectory:
        starts.append(("joint_nlp", None))
        if _ao_takes(sc, spec):
            starts.append(("joint_nlp_from_ao", None))
    if warm_start is not None and verify(sc, warm_start.trajectory_m, warm_start.b,
                                         warm_start.A_s, caps=ss).ok:
        starts.append(("joint_nlp", warm_start))
    for pol in method._polish(sc, spec, starts, options):
        if pol.verified and pol.objective > best[0]:
            best = (pol.objective, pol.objective, pol.trajectory_m, pol.b, pol.A_s)
    if sc.objective == "sum" and np.isfinite(best[0]):
        _, _, rho, b, A = best
        step = multiuser_step.users_sdr(sc, rho, spec=spec, init=(b, A), options=bf)
        if verify(sc, rho, step.b, step.A_s, caps=ss).ok:
            v = secrecy.average_secrecy_rate(sc, rho, step.b, step.A_s)
            if v > best[0]:
                best = (v, v, rho, step.b, step.A_s)
    return best


def users_bound(sc: Scenario, spec: SchemeSpec, value: float, opts: GlobalOptions,
                report: Any = None) -> dict:
    """The K-user upper bound's stats (module docstring) beside the verified ``value``."""
    ss, tol = spec.sensing_security, opts.gap_tol / 2
    singles = single_users(sc)
    if spec.fixed_trajectory:
        rho = secrecy.straight_trajectory(sc)
        ups = np.array([np.maximum(method.per_slot_optimum(
            s, rho, sensing_security=ss, rel_tol=tol, bound=True)[3], 0.0) for s in singles])
        per_user = np.mean(ups, axis=1)
        bound = float(np.sum(per_user) if sc.objective == "sum" else np.min(per_user))
        return {"upper_bound_bps_hz": max(bound, value), "bound_certified": True,
                "bound_complete": True, "bound_per_user_bps_hz": per_user.tolist(),
                "bound_relaxation": {"users": USERS_RELAXATION[sc.objective],
                                     "slots": "(P2) per user and slot, relaxed by the "
                                              "verifier's tolerance"}}
    work = method._work(opts)
    ends = np.array([sc.start_m, sc.end_m])
    fn = cells.f_star_bounds(ss, method.CELL_TOL)
    end_up, end_k = [], []
    for s in singles:
        _, _, _, up, k = method.per_slot_optimum(s, ends, sensing_security=ss, rel_tol=tol,
                                                 bound=True)
        end_up.append(float(np.sum(up)))
        end_k.append(int(k))
    relax = {"users": USERS_RELAXATION[sc.objective], **method.RELAXATION}
    if sc.objective == "sum":
        bd = method.run_bound(singles[0], cells.summed_bounds(fn, singles), float(sum(end_up)),
                              sum(end_k), value, opts, work, relax, report)
        return method._bound_stats(bd)
    K = len(singles)
    share = dataclasses.replace(work, cells=work.cells // K,
                                pixel_elements=work.pixel_elements / K)
    bds = [method.run_bound(s, fn, e, k, value, opts, share, relax, report)
           for s, e, k in zip(singles, end_up, end_k, strict=True)]
    per_user = [bd["upper_bound_bps_hz"] for bd in bds]
    out = method._bound_stats(bds[int(np.argmin(per_user))])
    out.update({"cells_evaluated": sum(bd["cells_evaluated"] for bd in bds),
                "bound_sdps": sum(bd["sdps"] for bd in bds),
                "bound_per_user_bps_hz": per_user})
    return out
