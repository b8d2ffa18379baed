"""Solving the joint NLP of (P1): one IPOPT solve from a checked start, the re-solves with a
fresh basis, the disk-sample exchanges, and the best verified point over all of them.

Input: a scenario, a start (rho0, b0, A0) and the method's `JointOptions` and raw IPOPT
options. Output: a `JointNlpResult`, the best verified point among the start and IPOPT's
points (never worse than a verified start), with IPOPT's status, iterations, times and
multipliers. Every point is judged by the numpy verifier (`nlp_isac.model.verify.verify`),
not by the NLP.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from nlp_isac import symbolic
from nlp_isac.backends.ipopt import SolveStats, raw_options, solve_stats
from nlp_isac.core.constants import LARGE_M
from nlp_isac.core.covariance import CovarianceFactor, all_finite, same_covariance
from nlp_isac.core.options import IpoptOptions, JointOptions
from nlp_isac.core.result import VERIFY_RTOL, Status, design_arrays, single_beam
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SchemeSpec
from nlp_isac.methods.joint import build
from nlp_isac.methods.joint.build import JointSolver, resolve_parameterization
from nlp_isac.methods.joint.layout import constraint_rows
from nlp_isac.methods.joint.polish import barrier_residue_removed
from nlp_isac.methods.joint.result import JointNlpResult, merged
from nlp_isac.methods.joint.warm import Start, ipopt_options, start_point
from nlp_isac.model import nodes, subspace
from nlp_isac.model.verify import verify

__all__ = ["solve_joint_nlp"]

#: A re-solve with a fresh basis (`solve_joint_nlp`) needs the trajectory to have moved by more
#: than this fraction of V_max in some slot.
REBASE_MOVE = 1e-4


def _judge(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray, caps: bool
           ) -> tuple[float, bool]:
    if not (np.all(np.isfinite(rho)) and np.all(np.isfinite(b)) and all_finite(A)):
        return float("nan"), False
    v = verify(sc, rho, b, A, caps=caps, rtol=VERIFY_RTOL)
    return (v.objective if v.ok else float("nan")), v.ok


def solve_joint_nlp(sc: Scenario, rho0: np.ndarray, b0: np.ndarray, A0: np.ndarray, *,
                    spec: SchemeSpec, options: JointOptions | None = None,
                    ipopt: IpoptOptions | None = None,
                    lam_g0: np.ndarray | None = None,
                    parameters: np.ndarray | None = None,
                    start_verdict: tuple[float, bool] | None = None) -> JointNlpResult:
    """Solve (P1) jointly over (rho, b, A_s) with IPOPT from the start (rho0, b0, A0).

    Parameters
    ----------
    sc : Scenario
    rho0 : (N, 2) float
        Starting trajectory, metres; it is the NLP's ``rho_ref`` (``z = 0``). With
        ``fixed_trajectory`` it is the trajectory (kept as is).
    b0 : (N, M) complex
        Starting information beams, sqrt(W); (N, K, M) for K >= 2 users (the objective
        "sum", or "min" through an epigraph variable, `nlp_isac.methods.joint.build`).
    A0 : (N, M, M) complex
        Starting sensing covariances (Hermitian PSD), W. IPOPT starts from the triangular factor
        of ``A0 + sensing_floor P_max I`` (`nlp_isac.methods.joint.warm.start_point`); the
        unperturbed start is what is verified and kept.
    spec : SchemeSpec
        The scheme: ``sensing_security`` (keep the eavesdropper caps (13d)) and
        ``fixed_trajectory`` (optimize b and A_s only: straight flight).
    options : JointOptions, optional
        The method's ``options["joint"]`` (default: `JointOptions()`; ``extra_starts`` is not
        read here). The IPOPT options they give are part of the solver cache key.
    ipopt : IpoptOptions, optional
        The method's raw IPOPT options (``options["ipopt"]``), over the toolkit's.
    lam_g0 : (n_g,) float, optional
        Constraint multipliers of an earlier solve of the same structure (CasADi sign
        convention, e.g. `JointNlpResult.lam_g`); ignored when the length does not match or
        ``options.multipliers`` is False.
    parameters : (n_p,) float, optional
        Override of the NLP parameter vector (see `JointSolver.parameters`), e.g. to pose a
        modified problem in tests; the returned point is still verified against ``sc`` (no
        sample exchange).
    start_verdict : (float, bool), optional
        The verifier's (objective, ok) of the start on ``sc`` with this scheme's caps (the
        objective NaN unless ok), when the caller has just computed it: not recomputed.

    Returns
    -------
    JointNlpResult
        The best verified point among the start and IPOPT's points, with IPOPT's status.
    """
    t_start = time.perf_counter()
    opts = options if options is not None else JointOptions()
    caps, fixed_trajectory = spec.sensing_security, spec.fixed_trajectory
    rho0, b0, A0 = design_arrays(sc, rho0, b0, A0)
    if sc.n_users == 1:
        b0 = single_beam(b0)  # the joint NLP of one user: its (N, M) form
    f0, ok0 = _judge(sc, rho0, b0, A0, caps) if start_verdict is None else start_verdict
    shape = nodes.node_shape(sc, int(opts.disk_samples))
    parameterization = resolve_parameterization(str(opts.parameterization), sc.antennas,
                                                shape.n_steering)
    energy = sc.energy_budget_j is not None and not fixed_trajectory
    samples = symbolic.initial_samples(shape, sc.slots, int(opts.exchange_slots))
    ctx = _Context(sc, opts, raw_options(ipopt), parameterization, caps,
                   fixed_trajectory, shape, energy, sc.n_users > 1 and sc.objective == "min")
    out = ctx.solve(rho0, b0, A0, f0, ok0, lam_g0, parameters, t_start, samples)
    out, total = _rebased(ctx, out, rho0, parameters, samples)
    best, total, samples, exchanges = _exchanged(ctx, out, total, samples, parameters)
    if best is not out or total is not out:
        best = dataclasses.replace(
            best, iterations=total.iterations, ipopt_time_s=total.ipopt_time_s,
            build_time_s=total.build_time_s, start_objective=f0, start_verified=ok0,
            solves=total.solves, message=total.message,
            from_ipopt=not (np.array_equal(best.trajectory_m, rho0)
                            and np.array_equal(best.b, b0) and same_covariance(best.A_s, A0)))
    return dataclasses.replace(best, time_s=time.perf_counter() - t_start, exchanges=exchanges,
                               samples=samples if shape.n_samples else None)

def _rebased(ctx: _Context, out: JointNlpResult, rho0: np.ndarray,
             parameters: np.ndarray | None, samples: np.ndarray
             ) -> tuple[JointNlpResult, JointNlpResult]:
    """Re-solves with a fresh basis (at most ``basis_updates``): (the kept result, the
    running totals).

    A slot whose basis was reduced (nearly coinciding steering vectors at rho_ref) gets the
    full basis again once the UAV has moved away; directions held fixed are re-based at the
    point just found once the UAV has moved; the tangent basis, fixed at rho_ref, is re-based
    while the trajectory moves (unless it spans all of C^M). At a fixed point of these
    re-solves the basis spans the steering vectors at the trajectory itself, so the point is
    a KKT point of (P1).
    """
    sc, opts, shape, parameterization = ctx.sc, ctx.opts, ctx.shape, ctx.parameterization
    total = out
    full_rank = min(shape.n_steering, sc.antennas)
    rho_base = rho0
    updates = int(opts.basis_updates) if parameterization in ("subspace", "tangent") else 0
    rebuilt = False
    for _ in range(updates):
        if not rebuilt and parameters is None and _on_coincidence(
                sc, out, parameterization, opts, shape, samples):
            # IPOPT's point is not verified because the UAV moved onto a coincidence of two
            # steering vectors, where the moving basis degenerates (its Cholesky pivot is
            # floored, so neither B^H B = I nor the power ||c||^2 holds there): re-solve once
            # from that point with the basis built there, reduced at the coincidence
            rebuilt = True
            assert out.ipopt_point is not None
            rho_i, b_i, A_i = out.ipopt_point
            rho_base = rho_i
            nxt = ctx.solve(rho_i, b_i, A_i, float("nan"), False, out.lam_g, None,
                            time.perf_counter(), samples)
            total = merged(total, nxt, f"basis rebuilt on a coincidence: {nxt.message}")
            if nxt.verified and (not out.verified or nxt.objective >= out.objective):
                out = nxt
            continue
        if not (out.verified and out.from_ipopt and parameters is None):
            break
        moved = np.max(np.abs(out.trajectory_m - rho_base)) > REBASE_MOVE * sc.v_step_m
        if parameterization == "tangent":
            if not moved or out.basis_rank.min(initial=sc.antennas) >= sc.antennas:
                break
        elif not (moved and (out.basis_rank.min(initial=full_rank) < full_rank
                             or out.fixed_directions > 0)):
            break
        elif not out.fixed_directions:
            _, rank_new = subspace.trajectory_map(sc, out.trajectory_m,
                                                  float(opts.basis_rtol), shape, samples)
            if not np.any(rank_new > out.basis_rank):
                break
        rho_base = out.trajectory_m
        nxt = ctx.solve(out.trajectory_m, out.b, out.A_s, out.objective, True, out.lam_g,
                        None, time.perf_counter(), samples)
        total = merged(total, nxt, f"basis updated: {nxt.message}")
        out = nxt if nxt.verified else out
    return out, total


def _exchanged(ctx: _Context, out: JointNlpResult, total: JointNlpResult,
               samples: np.ndarray, parameters: np.ndarray | None
               ) -> tuple[JointNlpResult, JointNlpResult, np.ndarray, int]:
    """Error disks: exchange samples for the worst distances of IPOPT's point and re-solve
    warm (at most ``max_exchanges``), until the rigorous worst case holds and the sampled
    worst rate is within ``rate_tol``. Returns (the best verified result, the running totals,
    the last samples, the exchanges)."""
    sc, opts, shape = ctx.sc, ctx.opts, ctx.shape
    best = out
    turn = np.zeros((shape.eavesdroppers, sc.slots), dtype=int)
    delta = np.zeros((shape.eavesdroppers, sc.slots))
    exchanges = 0
    last = out
    for _ in range(int(opts.max_exchanges) if shape.n_samples and parameters is None else 0):
        if last.ipopt_point is None:
            break
        rho_i, b_i, A_i = last.ipopt_point
        samples, changed, info = symbolic.exchange_samples(
            sc, rho_i, b_i, A_i, samples, shape, caps=ctx.caps,
            sampled_rate_e=last.sampled_rate_e, exchange_slots=int(opts.exchange_slots),
            rate_tol=float(opts.rate_tol), turn=turn)
        if not changed:
            break
        exchanges += 1
        delta += 2.0 * info["shortfall"]    # room for what the samples missed, per slot
        lam = last.lam_g
        if best.verified and not last.ipopt_verified:
            # go on from the best verified point (IPOPT then starts feasible: no row asks
            # more than that point achieves), with the worst distances of IPOPT's point added
            rho_i, b_i, A_i = best.trajectory_m, best.b, best.A_s
            lam = best.lam_g if best.lam_g.shape == last.lam_g.shape else None
        f_i, ok_i = _judge(sc, rho_i, b_i, A_i, ctx.caps)
        last = ctx.solve(rho_i, b_i, A_i, f_i, ok_i, lam, None, time.perf_counter(), samples,
                         delta)
        total = merged(total, last, f"exchange {exchanges} ({changed} samples, cap bound "
                       f"{info['cap_bound_min']:.2e}, rate gap {info['rate_gap_max']:.2e}): "
                       f"{last.message}")
        if last.verified and (not best.verified or last.objective > best.objective):
            best = last
    return best, total, samples, exchanges


def _on_coincidence(sc: Scenario, out: JointNlpResult, parameterization: str,
                    opts: JointOptions, shape: nodes.NodeShape, samples: np.ndarray | None
                    ) -> bool:
    """Whether ``out`` holds an unverified IPOPT point of the moving subspace basis that sits
    where the basis built at that point is reduced (two steering vectors nearly coincide at
    some slot) although the solve's own basis was not reduced there."""
    if parameterization != "subspace" or out.ipopt_point is None or out.ipopt_verified:
        return False
    _, rank = subspace.trajectory_map(sc, out.ipopt_point[0], float(opts.basis_rtol),
                                      shape, samples)
    return bool(np.any(rank < out.basis_rank))


def _worst_rates(js: JointSolver, x: np.ndarray, pv: np.ndarray) -> np.ndarray:
    """The epigraph block ``w`` at x: the worst sampled eavesdropper rate per slot (and per
    stream for several users, in the block's (N, U) order), bps/Hz."""
    rates = np.asarray(js.eavesdropper_rates(x, pv), dtype=float)        # (U E, N)
    U = js.layout.users
    if U == 1:
        return np.max(rates, axis=0)
    return np.max(rates.reshape(U, -1, rates.shape[1]), axis=1).T.ravel()


# --------------------------------------------------------------------------- one solve
@dataclasses.dataclass(frozen=True)
class _Context:
    """What every IPOPT solve of one `solve_joint_nlp` call shares."""

    sc: Scenario
    opts: JointOptions
    raw_ipopt: Mapping[str, Any]
    parameterization: str
    caps: bool
    fixed_trajectory: bool
    shape: nodes.NodeShape
    energy: bool
    fair: bool = False

    def solve(self, rho0: np.ndarray, b0: np.ndarray, A0: np.ndarray, f0: float, ok0: bool,
              lam_g0: np.ndarray | None, parameters: np.ndarray | None, t_start: float,
              samples: np.ndarray, disk_delta: np.ndarray | None = None) -> JointNlpResult:
        """One IPOPT solve from a checked start (rho0, b0, A0) with verdict (f0, ok0)."""
        sc, opts = self.sc, self.opts
        N = sc.slots
        bands = tuple(symbolic.band_pairs(sc, self.shape)) \
            if self.caps and not self.fixed_trajectory else ()
        rows = constraint_rows(N, caps=self.caps,
                               fixed_trajectory=self.fixed_trajectory, shape=self.shape,
                               energy=self.energy, bands=len(bands), fair=self.fair)
        use_lam = (lam_g0 is not None and bool(opts.multipliers)
                   and np.asarray(lam_g0).shape == (rows.size,))
        options = ipopt_options(opts, self.raw_ipopt, warm=bool(opts.warm),
                                multipliers=use_lam)
        misses = build._build.cache_info().misses
        t_build = time.perf_counter()
        js = build.joint_solver(sc.antennas, N, caps=self.caps,
                                fixed_trajectory=self.fixed_trajectory, ipopt_options=options,
                                parameterization=self.parameterization, shape=self.shape,
                                energy=self.energy, bands=bands,
                                hybrid=float(opts.fixed_rtol) > 0.0, fair=self.fair)
        build_time = (time.perf_counter() - t_build
                      if build._build.cache_info().misses > misses else 0.0)
        rank = np.full(N, js.layout.M, dtype=int)

        def fallback(status: Status, return_status: str, iters: int, t_ipopt: float,
                     message: str, rank: np.ndarray = rank) -> JointNlpResult:
            return JointNlpResult(rho0, b0, A0, f0, ok0, False, status, return_status, iters,
                                  time.perf_counter() - t_start, t_ipopt, build_time, f0, ok0,
                                  float("nan"), False, float("nan"),
                                  np.zeros(js.layout.g.size), js.layout.g, message,
                                  self.parameterization, rank)

        if not (np.all(np.isfinite(rho0)) and np.all(np.isfinite(b0)) and all_finite(A0)):
            return fallback(Status.SOLVER_ERROR, "not_run", 0, 0.0,
                            "non-finite start; IPOPT not run")
        st = start_point(js, sc, rho0, b0, A0, opts, self.shape, samples)
        pv = js.parameters(sc, rho0, st.T, samples, st.frozen) if parameters is None else \
            np.asarray(parameters, float)
        if js.layout.epigraph:   # w starts at the worst sampled eavesdropper rate
            for x in (st.x0, st.x_start):
                x[js.layout.x["w"]] = _worst_rates(js, x, pv)
        if js.layout.fair:       # t starts at the least user's average, within the margin
            for x in (st.x0, st.x_start):
                x[js.layout.x["t"]] = 0.0
                g = np.asarray(js.evaluate(x, pv)[1], dtype=float).ravel()
                x[js.layout.x["t"]] = np.min(g[js.layout.g["fair"]]) - float(opts.margin)
        kwargs: dict[str, Any] = {"x0": st.x0, "p": pv,
                                  "lbg": self._lower_bounds(js, st, pv, ok0, parameters,
                                                            disk_delta),
                                  "ubg": np.inf, "lbx": st.lbx, "ubx": st.ubx}
        if use_lam:
            kwargs["lam_g0"] = np.asarray(lam_g0, dtype=float)
            kwargs["lam_x0"] = np.zeros(js.layout.x.size)
        t_ipopt = time.perf_counter()
        try:
            sol = js.solver(**kwargs)
            stats = solve_stats(js.solver)
        except RuntimeError as exc:  # evaluation errors escaping error_on_fail=False
            return fallback(Status.SOLVER_ERROR, "exception", 0, time.perf_counter() - t_ipopt,
                            f"IPOPT failed: {exc}", st.rank)
        t_ipopt = time.perf_counter() - t_ipopt
        return self._outcome(js, st, sol, stats, pv, rho0, b0, A0, f0, ok0, samples,
                             t_start, t_ipopt, build_time)

    def _lower_bounds(self, js: JointSolver, st: Start, pv: np.ndarray, ok0: bool,
                      parameters: np.ndarray | None, disk_delta: np.ndarray | None
                      ) -> np.ndarray:
        """lbg: every row at least ``margin``; the sampled caps of an error disk with room for
        the beampattern between samples; a verified start's rows relaxed to what it meets."""
        shape, N = self.shape, self.sc.slots
        margin = float(self.opts.margin)
        lbg = np.full(js.layout.g.size, margin)
        if self.caps and shape.n_samples:   # room for the beampattern
            lbg[js.layout.g["eavesdropper"]] = symbolic.disk_lower_bounds(
                shape, N, margin, float(self.opts.disk_margin) + (
                    0.0 if disk_delta is None else np.asarray(disk_delta)))
        if ok0 and shape.n_samples and parameters is None:
            # a verified start may sit at a knife edge (a floor and a disk's cap met with
            # equality within the verifier's tolerance): a row the start meets by less than
            # the margin asks only what the start achieves, so IPOPT keeps the start's
            # verified margins. The rows are evaluated at the verified start itself, not at
            # x0: the sensing floor added to x0 costs power (and cap room), and a row relaxed
            # to x0's value would let IPOPT's point violate what the verifier checks (power by
            # about M * sensing_floor)
            g0 = np.asarray(js.evaluate(st.x_start, pv)[1], dtype=float).ravel()
            lbg = np.where(np.isfinite(g0) & (g0 < margin), np.minimum(lbg, g0), lbg)
        return lbg

    def _outcome(self, js: JointSolver, st: Start, sol: Mapping[str, Any],
                 stats: SolveStats, pv: np.ndarray, rho0: np.ndarray, b0: np.ndarray,
                 A0: np.ndarray, f0: float, ok0: bool, samples: np.ndarray, t_start: float,
                 t_ipopt: float, build_time: float) -> JointNlpResult:
        """IPOPT's point unpacked, polished and judged; the better of it and the start."""
        sc, caps = self.sc, self.caps
        x = np.asarray(sol["x"], dtype=float).ravel()
        lam_g = np.asarray(sol["lam_g"], dtype=float).ravel()
        nlp_f = -float(np.asarray(sol["f"]).ravel()[0])
        ipopt_point = None
        sampled = None
        if np.all(np.isfinite(x)):
            rho, b, V = js.unpack_factor(sc, x, rho0, st.T, samples, st.frozen)
            if (self.parameterization in ("subspace", "tangent") and np.all(np.isfinite(V))
                    and np.all(np.isfinite(b))):
                # the sensing power the l_ii >= 0 barrier left open goes back to the beam
                b, A = barrier_residue_removed(sc, rho, b, V, caps=caps)
            elif sc.antennas > LARGE_M:   # the factor is the design (`core.covariance`)
                A = CovarianceFactor(V)
            else:
                A = subspace.factor_covariance(V)
            fc, okc = _judge(sc, rho, b, A, caps)
            if np.all(np.isfinite(rho)) and np.all(np.isfinite(b)) and all_finite(A):
                ipopt_point = (rho, b, A)
                sampled = np.asarray(js.eavesdropper_rates(x, pv), dtype=float)
        else:
            rho, b, A, fc, okc = rho0, b0, A0, float("nan"), False
        if okc and (not ok0 or fc >= f0):
            point, verdict, from_ipopt = (rho, b, A, fc, True), "IPOPT point kept", True
        elif ok0:
            point, from_ipopt = (rho0, b0, A0, f0, True), False
            verdict = "IPOPT point not verified, kept the start" if not okc else \
                "IPOPT point not better, kept the start"
        elif np.all(np.isfinite(x)):
            point, verdict, from_ipopt = (rho, b, A, fc, False), "neither point verified", True
        else:
            point, verdict, from_ipopt = ((rho0, b0, A0, f0, False), "neither point verified",
                                          False)
        message = (f"IPOPT {stats.return_status} after {stats.iterations} iterations; "
                   f"{verdict}")
        return JointNlpResult(point[0], point[1], point[2], point[3], point[4], from_ipopt,
                              stats.status, stats.return_status, stats.iterations,
                              time.perf_counter() - t_start, t_ipopt, build_time, f0, ok0, fc,
                              okc, nlp_f, lam_g, js.layout.g, message, self.parameterization,
                              st.rank, ipopt_point=ipopt_point, sampled_rate_e=sampled,
                              fixed_directions=0 if st.frozen is None else int(st.frozen.sum()))
