"""Exact trajectory step (P4) as a nonlinear program solved by IPOPT, beams fixed.

With b[n] and A_s[n] fixed, (P4) is solved directly, without the paper's linearizations
(P5.l):

* variables: the interior positions rho[2..N-1] (the end points (1) ``rho[1] = rho_I``,
  ``rho[N] = rho_F`` are parameters, so (1) holds exactly);
* objective: maximize ``(1/N) sum_n (R_u[n] - R_e[n])`` - the true objective of (P4) *without*
  the ``[.]^+`` of `eq:secrecy_rate_from_UAV_to_user`, dropped for smoothness; with several
  eavesdropper rows (J eavesdroppers, disk samples) R_e[n] is the epigraph variable w[n] >=
  every row's rate, as in `nlp_isac.methods.joint`. The returned point is judged by the true
  worst-case objective with ``[.]^+`` (`nlp_isac.model.secrecy.average_secrecy_rate`);
* constraints (interior slots; the end slots are constants), all scaled to O(1) and tightened
  by ``margin`` (default 1e-7) so that IPOPT's point passes the verifier strictly:

  - (23a) every target's floor ``zeta_t / (Gamma_t d_t^2) - 1 >= margin``;
  - (23b) every eavesdropper row's cap ``1 - zeta_e / (Gamma_e d_e^2) >= margin`` (only with
    ``sensing_security``);
  - (2) speed, squared: ``1 - ||rho[n+1] - rho[n]||^2 / V_max^2 >= margin``, n = 1..N-1;
  - the energy budget (smooth conservative bound, when the scenario sets one).

Error disks are sampled and the samples exchanged for the worst distances of IPOPT's point
until the judge (rigorous over every disk) accepts, as in `nlp_isac.methods.joint`; as there, a
verified start's rows met by less than the margin (knife edges: a floor and a disk's cap at
equality) ask only what the start achieves, and an exchange round whose IPOPT point fails
the judge goes on from the best verified point.

The model is `nlp_isac.symbolic` (``sensing="covariance"``: A_s is a parameter); the
scenario and the beams are NLP *parameters*, so one ``casadi.nlpsol`` serves every scenario
and beam of a shape. Solvers are cached per ``(M, N, sensing_security, IPOPT options,
parameterization, node shape, energy)``.

The step never returns a worse point than ``rho0``: IPOPT's point is returned only when it is
feasible (true margins >= -``feasibility_tol``) and its true objective is higher (or ``rho0``
itself is infeasible); otherwise ``rho0`` is returned, with the mapped IPOPT status.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable, Mapping
from typing import Any

import casadi as ca
import numpy as np

from nlp_isac import symbolic as cm
from nlp_isac.core.options import TrajectoryIpoptOptions
from nlp_isac.core.result import Status, design_arrays
from nlp_isac.core.scenario import Scenario
from nlp_isac.model import subspace
from nlp_isac.steps.trajectory_sca import TrajectoryResult, fixed_beam_acceptor

__all__ = [
    "DEFAULT_OPTIONS",
    "IPOPT_STATUS",
    "TrajectorySolver",
    "map_ipopt_status",
    "optimize_trajectory_ipopt",
    "span_coefficients",
    "trajectory_solver",
]

Accept = Callable[[np.ndarray], tuple[float, bool]]

#: Options of `optimize_trajectory_ipopt` (`nlp_isac.core.options.TrajectoryIpoptOptions`, plus
#: ``ipopt``: raw IPOPT options, the method's ``options["ipopt"]``); other keys are ignored.
DEFAULT_OPTIONS: dict[str, Any] = {**TrajectoryIpoptOptions().to_dict(), "ipopt": {}}

#: IPOPT options fixed by this module (overridable through ``options["ipopt"]``).
_BASE_IPOPT: dict[str, Any] = {
    "print_level": 0,
    "sb": "yes",
    "linear_solver": "mumps",
    "constr_viol_tol": 1e-9,
    "acceptable_constr_viol_tol": 1e-8,
}

#: IPOPT ``return_status`` -> `Status` (anything else is ``SOLVER_ERROR``).
IPOPT_STATUS: dict[str, Status] = {
    "Solve_Succeeded": Status.CONVERGED,
    "Solved_To_Acceptable_Level": Status.ACCEPTABLE,
    "Maximum_Iterations_Exceeded": Status.ITERATION_LIMIT,
    "Maximum_CpuTime_Exceeded": Status.ITERATION_LIMIT,
    "Maximum_WallTime_Exceeded": Status.ITERATION_LIMIT,
    "Infeasible_Problem_Detected": Status.INFEASIBLE,
}


def map_ipopt_status(return_status: str) -> Status:
    """Map IPOPT's ``return_status`` string to a `Status`.

    ``Solve_Succeeded`` -> CONVERGED, ``Solved_To_Acceptable_Level`` -> ACCEPTABLE, iteration /
    CPU / wall-time limits -> ITERATION_LIMIT, ``Infeasible_Problem_Detected`` -> INFEASIBLE,
    everything else (``Restoration_Failed``, ``Invalid_Number_Detected``,
    ``Error_In_Step_Computation``, ...) -> SOLVER_ERROR.
    """
    return IPOPT_STATUS.get(str(return_status), Status.SOLVER_ERROR)


# --------------------------------------------------------------------------- the NLP
@dataclasses.dataclass(frozen=True)
class TrajectorySolver:
    """A built (P4) solver of one shape.

    Attributes
    ----------
    solver : casadi.Function
        ``casadi.nlpsol`` (IPOPT). Decision vector ``x = vec(rho[2..N-1]^T)`` (2 (N-2),
        column-major, i.e. x0, y0, x1, y1, ...), metres, then with more than one eavesdropper
        row the epigraph ``w`` (N,) of the worst eavesdropper rate per slot (bps/Hz);
        parameter vector as packed by `pack_parameters`.
    M, N : int
    sensing_security : bool
    n_constraints : int
        Rows of g: T (N-2) target [+ E (N-2) eavesdropper] + (N-1) speed [+ 1 energy]
        [+ E N epigraph rows ``w[n] - R_e[n, row] >= 0``].
    build_time_s : float
        Wall time spent building the graph and the solver.
    parameterization : str
    shape : casadi_model.NodeShape
    energy : bool
    eavesdropper_rates : casadi.Function
        ``(x, p) -> (E, N)``: the sampled eavesdropper rates, bps/Hz.
    evaluate : casadi.Function
        ``(x, p) -> g``: the constraint rows.
    """

    solver: ca.Function
    M: int
    N: int
    sensing_security: bool
    n_constraints: int
    build_time_s: float
    parameterization: str = "full"
    shape: cm.NodeShape = cm.PAPER_SHAPE
    energy: bool = False
    eavesdropper_rates: ca.Function | None = None
    evaluate: ca.Function | None = None

    @property
    def epigraph(self) -> bool:
        return self.shape.n_rows > 1

    def pack_parameters(self, sc: Scenario, b: np.ndarray, A: np.ndarray,
                        rho_ref: np.ndarray | None = None,
                        samples: np.ndarray | None = None) -> np.ndarray:
        """NLP parameter vector: scenario (`casadi_model.scenario_parameters`), then
        vec(b_re), vec(b_im) (M x N), vec(A_re), vec(A_im) (M x M N), column-major.

        Subspace solver: b and A_s are given by their coefficients ``beta`` (N, K) and
        ``Sigma`` (N, K, K) in the steering vectors at ``rho_ref`` (``b = Phi(rho_ref) beta``,
        see `span_coefficients`), then ``kappa(rho_ref)`` and M. A node shape with disks
        appends the samples (J, N, S) (`nlp_isac.model.subspace.flat_samples`).
        """
        _, b_re, b_im, A_re, A_im = cm.trajectory_inputs(np.zeros((self.N, 2)), b, A)
        parts = [cm.scenario_parameters(sc)] + [X.ravel(order="F")
                                                for X in (b_re, b_im, A_re, A_im)]
        if self.parameterization == "subspace":
            if rho_ref is None:
                raise ValueError("the subspace trajectory solver needs rho_ref")
            parts += [subspace.steering_cosines(sc, rho_ref, self.shape).ravel(),
                      [float(sc.antennas)]]
        parts.append(subspace.flat_samples(self.shape, samples, self.N).ravel(order="F"))
        return np.concatenate(parts)


def span_coefficients(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray,
                      rtol: float, shape: cm.NodeShape = cm.PAPER_SHAPE
                      ) -> tuple[np.ndarray, np.ndarray] | None:
    """Coefficients (beta (N, K), Sigma (N, K, K)) with ``b = Phi(rho) beta`` and
    ``A_s = Phi(rho) Sigma Phi(rho)^H`` to relative residual ``rtol`` per slot, or None when
    (b, A_s) is not in the steering span at rho (`nlp_isac.model.subspace`; Phi: the steering nodes
    of an exact node ``shape``)."""
    T, _ = subspace.trajectory_map(sc, rho, shape=shape)
    B = subspace.steering_matrix(sc, rho, shape) @ T
    c, S = subspace.to_coordinates(B, b, A)
    b2, A2 = B @ c[..., None], B @ S @ np.conj(np.swapaxes(B, 1, 2))
    res_b = np.linalg.norm(b - b2[..., 0], axis=1)
    res_A = np.linalg.norm(A - A2, axis=(1, 2))
    scale = np.linalg.norm(b, axis=1) + np.linalg.norm(A, axis=(1, 2)) + 1e-300
    if np.any(res_b + res_A > rtol * scale):
        return None
    Th = np.conj(np.swapaxes(T, 1, 2))
    return np.einsum("nij,nj->ni", T, c), T @ S @ Th


def trajectory_solver(M: int, N: int, *, sensing_security: bool,
                      ipopt_options: Mapping[str, Any] | None = None,
                      parameterization: str = "full", shape: cm.NodeShape = cm.PAPER_SHAPE,
                      energy: bool = False) -> TrajectorySolver:
    """The (P4) IPOPT solver for shape (M, N), built once per options and then cached.

    Parameters
    ----------
    M, N : int
        Antennas and slots (N >= 3: with N = 2 there is nothing to optimize).
    sensing_security : bool
        Include (23b).
    ipopt_options : mapping, optional
        IPOPT options (without the ``ipopt.`` prefix), merged over the module's defaults
        (print_level 0, MUMPS, ...). Part of the cache key.
    parameterization : {"full", "subspace"}
        ``"full"``: b, A_s as M-dimensional parameters (graph O(M^2 N)). ``"subspace"``: b,
        A_s by their coefficients in the steering vectors at the start trajectory
        (`casadi_model.fixed_basis_trajectory_functions`; graph independent of M, which is
        not part of the cache key; only for node shapes without disks).
    shape : casadi_model.NodeShape
        Targets and eavesdropper rows (`casadi_model.node_shape`).
    energy : bool
        Include the energy budget.

    Returns
    -------
    TrajectorySolver
        The same object for the same ``(M, N, sensing_security, ipopt_options,
        parameterization, shape, energy)``.
    """
    if int(N) < 3:
        raise ValueError(f"the trajectory NLP needs N >= 3 slots, got {N}")
    if parameterization not in ("full", "subspace"):
        raise ValueError(f"parameterization must be 'full' or 'subspace', got "
                         f"{parameterization!r}")
    opts = {**_BASE_IPOPT, **dict(ipopt_options or {})}
    key = tuple(sorted(opts.items()))
    if parameterization == "subspace" and shape.n_samples:
        raise ValueError("the subspace trajectory solver needs a node shape without disks")
    M = int(M) if parameterization == "full" else shape.n_steering
    return _build_solver(M, int(N), bool(sensing_security), key, parameterization, shape,
                         bool(energy))


@functools.cache
def _build_solver(M: int, N: int, sensing_security: bool,
                  ipopt_items: tuple[tuple[str, Any], ...], parameterization: str = "full",
                  shape: cm.NodeShape = cm.PAPER_SHAPE, energy: bool = False
                  ) -> TrajectorySolver:
    t0 = time.perf_counter()
    ix = {name: i for i, name in enumerate(cm.PARAMETER_NAMES)}
    E = shape.n_rows
    X = ca.SX.sym("rho_interior", 2, N - 2)
    w = ca.SX.sym("w", 1, N if E > 1 else 0)               # epigraph of the worst R_e
    p = ca.SX.sym("p", cm.n_parameters(shape))
    b_re, b_im = ca.SX.sym("b_re", M, N), ca.SX.sym("b_im", M, N)
    A_re, A_im = ca.SX.sym("A_re", M, M * N), ca.SX.sym("A_im", M, M * N)
    samples = ca.SX.sym("samples", shape.n_samples, N)
    sample_args = [samples] if shape.n_samples else []
    start = p[ix["start_x_m"]:ix["start_x_m"] + 2]
    end = p[ix["end_x_m"]:ix["end_x_m"] + 2]
    rho = ca.horzcat(start, X, end)
    extra = []
    if parameterization == "subspace":   # b, A_s: coefficients beta, Sigma (M = K here)
        kappa_ref, antennas = ca.SX.sym("kappa_ref", M, N), ca.SX.sym("M")
        outs = cm.fixed_basis_trajectory_functions(N, shape)(rho, b_re, b_im, A_re, A_im,
                                                             kappa_ref, p, antennas,
                                                             *sample_args)
        extra = [ca.vec(kappa_ref), antennas]
    else:
        outs = cm.trajectory_functions(M, N, "covariance", shape).all(rho, b_re, b_im, A_re,
                                                                      A_im, p, *sample_args)
    out = dict(zip(cm.SLOT_OUTPUTS, outs, strict=True))
    if E > 1:
        objective = -(ca.sum2(out["rate_u"]) - ca.sum2(w)) / N   # -(1/N) sum (R_u - max R_e)
    else:
        objective = -ca.sum2(out["secrecy_diff"]) / N      # minimize -(1/N) sum (R_u - R_e)
    inner = slice(1, N - 1)
    g = [ca.vec(out["target_margin"][:, inner])]           # (23a), interior slots
    if sensing_security:
        g.append(ca.vec(out["eavesdropper_margin"][:, inner]))   # (23b)
    g.append(cm.trajectory_functions(1, N, "factor", shape).speed_margin(rho, p).T)  # (2)
    if energy:
        g.append(cm.energy_functions(N, shape).energy_margin(rho, p))
    if E > 1:
        g.append(ca.vec(ca.repmat(w, E, 1) - out["rate_e"]))    # w[n] >= R_e[n, row]
    g = ca.vertcat(*g)
    params = ca.vertcat(p, ca.vec(b_re), ca.vec(b_im), ca.vec(A_re), ca.vec(A_im), *extra,
                        ca.vec(samples))
    xv = ca.vertcat(ca.vec(X), ca.vec(w))
    nlp = {"x": xv, "p": params, "f": objective, "g": g}
    shape_tag = "sub" if parameterization == "subspace" else f"M{M}"
    tag = (f"traj_ipopt_{shape_tag}_N{N}_{'ss' if sensing_security else 'nss'}{shape.tag}"
           f"{'_energy' if energy else ''}")
    solver = ca.nlpsol(tag, "ipopt", nlp, {
        "ipopt": dict(ipopt_items),
        "print_time": False,
        "error_on_fail": False,
    })
    rates = ca.Function(tag + "_rate_e", [xv, params], [out["rate_e"]], ["x", "p"], ["rate_e"])
    evaluate = ca.Function(tag + "_g", [xv, params], [g], ["x", "p"], ["g"])
    return TrajectorySolver(solver, M, N, sensing_security, int(g.shape[0]),
                            time.perf_counter() - t0, parameterization, shape, energy, rates,
                            evaluate)


# --------------------------------------------------------------------------- the step
def _result(rho: np.ndarray, objective: float, iterations: int, status: Status,
            history: list[float], time_s: float, message: str) -> TrajectoryResult:
    names = {f.name for f in dataclasses.fields(TrajectoryResult)}
    extra = {"message": message} if "message" in names else {}
    return TrajectoryResult(trajectory_m=rho, objective=float(objective),
                            iterations=int(iterations), status=status, history=history,
                            time_s=float(time_s), **extra)


def optimize_trajectory_ipopt(sc: Scenario, rho0: np.ndarray, b: np.ndarray, A: np.ndarray, *,
                              sensing_security: bool, options: dict[str, Any] | None = None,
                              accept: Accept | None = None) -> TrajectoryResult:
    """Solve the trajectory step (P4) exactly with IPOPT, beams (b, A_s) fixed.

    Parameters
    ----------
    sc : Scenario
    rho0 : (N, 2) float
        Starting trajectory, metres (IPOPT's initial point; the fallback result).
    b : (N, M) complex
        Fixed information beams, sqrt(W).
    A : (N, M, M) complex
        Fixed sensing covariances A_s (Hermitian PSD), W.
    sensing_security : bool
        Keep the eavesdropper cap (23b).
    options : dict, optional
        Keys of `DEFAULT_OPTIONS` (``max_iter``, ``tol``, ``max_cpu_time``, ``margin``,
        ``feasibility_tol``, ``ipopt``, ``parameterization``, ``span_rtol``); unknown keys are
        ignored. The IPOPT options are part of the solver cache key, so changing them builds
        (and caches) another solver. ``parameterization``: ``"subspace"`` evaluates the fixed
        beams through their coefficients in the steering vectors at rho0 (closed-form Gram
        matrix, graph independent of M) when they lie in that span to ``span_rtol`` - as the
        beamforming step's designs do - else the full form; ``"auto"`` (default) does so for
        M > `nlp_isac.model.subspace.AUTO_FULL_MAX_ANTENNAS`; ``"full"`` never.
    accept : callable, optional
        ``accept(rho) -> (objective, feasible)`` judging ``rho0`` and IPOPT's point instead of
        the fixed-beam evaluation (true objective with [.]^+ and the true margins of (1), (2),
        (23a), (23b) to relative ``feasibility_tol``).

    Returns
    -------
    TrajectoryResult
        ``trajectory_m`` is IPOPT's point when it is feasible and better than ``rho0`` (or
        ``rho0`` is infeasible), else ``rho0``; ``status`` is IPOPT's status mapped by
        `map_ipopt_status` in both cases (non-finite inputs: SOLVER_ERROR without running IPOPT);
        ``iterations`` are IPOPT's; ``history`` is ``[objective(rho0)]``, followed by the
        objective of IPOPT's point when it is accepted; ``message`` says which.
    """
    t_start = time.perf_counter()
    opts = {**DEFAULT_OPTIONS, **(options or {})}
    N, M = sc.slots, sc.antennas
    rho0, b, A = design_arrays(sc, rho0, b, A)
    if not (np.all(np.isfinite(rho0)) and np.all(np.isfinite(b)) and np.all(np.isfinite(A))):
        return _result(rho0, float("nan"), 0, Status.SOLVER_ERROR, [],
                       time.perf_counter() - t_start, "non-finite rho0, b or A_s; IPOPT not run")
    judge = accept or fixed_beam_acceptor(sc, b, A, sensing_security=sensing_security,
                                          tol=float(opts["feasibility_tol"]))
    f0, ok0 = judge(rho0)
    history = [float(f0)]
    if N < 3:
        return _result(rho0, f0, 0, Status.CONVERGED, history,
                       time.perf_counter() - t_start, "no interior slots to optimize")

    ipopt = {"max_iter": int(opts["max_iter"]), "tol": float(opts["tol"]),
             **dict(opts["ipopt"] or {})}
    if opts["max_cpu_time"] is not None:
        ipopt["max_cpu_time"] = float(opts["max_cpu_time"])
    par = str(opts["parameterization"])
    if par not in ("auto", "subspace", "full"):
        raise ValueError(f"options['parameterization'] must be 'auto', 'subspace' or 'full', "
                         f"got {par!r}")
    shape = cm.node_shape(sc, int(opts["disk_samples"]))
    energy = sc.energy_budget_j is not None
    n_ex = int(opts["exchange_slots"])
    samples = cm.initial_samples(shape, N, n_ex)
    coef = None
    if shape.n_samples == 0 and (par == "subspace"
                                 or (par == "auto" and M > subspace.AUTO_FULL_MAX_ANTENNAS)):
        coef = span_coefficients(sc, rho0, b, A, float(opts["span_rtol"]), shape)
    if coef is not None:
        ts = trajectory_solver(M, N, sensing_security=sensing_security, ipopt_options=ipopt,
                               parameterization="subspace", shape=shape, energy=energy)

        def pack(smp: np.ndarray) -> np.ndarray:
            return ts.pack_parameters(sc, coef[0], coef[1], rho0, smp)
    else:   # full, or (b, A_s) not in the steering span of rho0
        ts = trajectory_solver(M, N, sensing_security=sensing_security, ipopt_options=ipopt,
                               shape=shape, energy=energy)

        def pack(smp: np.ndarray) -> np.ndarray:
            return ts.pack_parameters(sc, b, A, samples=smp)
    margin = float(opts["margin"])
    cap_rows = slice(shape.targets * (N - 2), (shape.targets + shape.n_rows) * (N - 2))
    delta = np.zeros((shape.eavesdroppers, N))

    def lower_bounds() -> np.ndarray:
        lbg = np.full(ts.n_constraints, margin)
        if sensing_security and shape.n_samples:   # room for the beampattern between samples
            lbg[cap_rows] = cm.disk_lower_bounds(shape, N, margin,
                                                 float(opts["disk_margin"]) + delta,
                                                 slice(1, N - 1))
        return lbg

    def start_point(r: np.ndarray, smp: np.ndarray) -> np.ndarray:
        """x of trajectory r (w at the worst sampled eavesdropper rate of r)."""
        x = r[1:-1].ravel()
        if ts.epigraph:
            x = np.concatenate([x, np.zeros(N)])
            x[2 * (N - 2):] = np.max(np.asarray(ts.eavesdropper_rates(x, pack(smp))), axis=0)
        return x

    x0 = start_point(rho0, samples)
    rho, f, ok = rho0, f0, ok0
    x0_ok = ok0          # whether x0 is a verified point (rho0, or the best so far)
    iterations, exchanges, status, return_status = 0, 0, Status.SOLVER_ERROR, "not_run"
    verdicts: list[str] = []
    turn = np.zeros((shape.eavesdroppers, N), dtype=int)
    for _ in range(1 + (int(opts["max_exchanges"]) if shape.n_samples else 0)):
        pv = pack(samples)
        lbg = lower_bounds()
        if x0_ok and shape.n_samples:
            # knife edges (as in `nlp_isac.methods.joint`): a verified start may meet a floor
            # and a disk's cap with equality within the verifier's tolerance; a row it meets
            # by less than the margin asks only what it achieves, so IPOPT starts feasible
            g0 = np.asarray(ts.evaluate(x0, pv), dtype=float).ravel()
            lbg = np.where(np.isfinite(g0) & (g0 < margin), np.minimum(lbg, g0), lbg)
        try:
            sol = ts.solver(x0=x0, p=pv, lbg=lbg, ubg=np.inf)
            stats = ts.solver.stats()
            return_status = str(stats.get("return_status", "unknown"))
            iterations += int(stats.get("iter_count", 0))
            x = np.asarray(sol["x"], dtype=float).ravel()
        except RuntimeError as exc:  # evaluation errors that escape error_on_fail=False
            return _result(rho, f, iterations, Status.SOLVER_ERROR, history,
                           time.perf_counter() - t_start, f"IPOPT failed: {exc}")
        status = map_ipopt_status(return_status)
        cand = np.vstack([np.asarray(sc.start_m), x[:2 * (N - 2)].reshape(N - 2, 2),
                          np.asarray(sc.end_m)])
        finite = bool(np.all(np.isfinite(x)))
        fc, okc = judge(cand) if finite else (float("nan"), False)
        if okc and (fc > f or not ok):
            rho, f, ok = cand, fc, True
            verdicts.append("IPOPT point accepted")
            history.append(float(f))
        else:
            verdicts.append("IPOPT point infeasible, kept the best point" if not okc
                            else "IPOPT point not better, kept the best point")
        if not (shape.n_samples and finite):
            break
        # error disks: exchange samples for the worst distances of IPOPT's point, re-solve
        samples, changed, info = cm.exchange_samples(
            sc, cand, b, A, samples, shape, sensing_security=sensing_security,
            sampled_rate_e=np.asarray(ts.eavesdropper_rates(x, pv), dtype=float),
            exchange_slots=n_ex, rate_tol=float(opts["rate_tol"]), turn=turn)
        if not changed:
            break
        exchanges += 1
        delta += 2.0 * info["shortfall"]    # room for what the samples missed, per slot
        if okc or not ok:
            x0, x0_ok = x, okc
        else:   # go on from the best verified point, with the worst distances of IPOPT's
            x0, x0_ok = start_point(rho, samples), True
    verdict = verdicts[-1] if len(verdicts) == 1 else \
        f"{exchanges} disk-sample exchanges; " + "; ".join(verdicts)
    if rho is rho0:
        verdict = verdict.replace("kept the best point", "kept rho0")
    message = f"IPOPT {return_status} after {iterations} iterations; {verdict}"
    return _result(rho, f, iterations, status, history, time.perf_counter() - t_start,
                   message)
