"""Trajectory step (P4)/(P5.l): the paper's trust-region SCA with its gradient expressions.

With the beams fixed, the objective of (P4) is rewritten as
``R_s = log2 eta_u + log2 xi_e - log2 xi_u - log2 eta_e``
(``eq:objective_function_expansion_equation2``) and linearized in rho with the gradients
varrho (``eq:de_second_term_of_equation2``), iota (``eq:first-derivative_of_eta``), varsigma
(``eq:first-derivative_of_xi``); the beampattern constraints (23a), (23b) are linearized with
tau (``eq:first-derivative_of_first_part_of_eta``). Each (P5.l) is an SOCP in cvxpy (built
once per shape, DPP), with the trust region (24) ``||rho[n] - rho^(l)[n]|| <= psi``.

Trust-region rule (the paper only says that a small enough psi converges): a step is
accepted only when the true objective improves and the true constraints hold; the radius
doubles after a step that achieves at least 3/4 of the predicted gain, halves after one that
achieves less than 1/4, and halves on every rejected step. The step stops when psi or the
accepted improvement becomes small.
"""

from __future__ import annotations

import functools
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np

from nlp_isac import model
from nlp_isac.beamforming import FEAS_MARGIN
from nlp_isac.options import TrajectoryScaOptions
from nlp_isac.result import Status
from nlp_isac.scenario import Scenario

#: Defaults of the step's options (from `nlp_isac.options.TrajectoryScaOptions`).
DEFAULT_OPTIONS: dict[str, Any] = TrajectoryScaOptions().to_dict()

Accept = Callable[[np.ndarray], tuple[float, bool]]


@dataclass
class TrajectoryResult:
    """Outcome of one trajectory step.

    Attributes
    ----------
    trajectory_m : (N, 2) float
    objective : float
        True average secrecy rate at the returned trajectory (fixed beams, or as judged by
        the ``accept`` callable), bps/Hz.
    iterations : int
    status : Status
    history : list of float
        Objective after every accepted step (starting with the initial one).
    time_s : float
    """

    trajectory_m: np.ndarray
    objective: float
    iterations: int
    status: Status
    history: list[float] = field(default_factory=list)
    time_s: float = 0.0
    message: str = ""


# --------------------------------------------------------------------------- paper gradients
@dataclass(frozen=True)
class PaperTerms:
    """The paper's trajectory-step quantities at (rho, E, A_s), per slot.

    eta_*, xi_* : (N,) float, watts  (``eq:eta_of_c``, ``eq:mu_of_c``)
    objective_grad : (N, 2) float, bps/Hz per metre: varrho_u - varrho_e, the gradient of
        R_u - R_e.
    target, eavesdropper : (N,) float: Xi_t / d_t^2 and Xi_e / d_e^2 (the left sides of
        (23a), (23b) divided by d^2), watts per square metre.
    target_grad, eavesdropper_grad : (N, 2): their gradients from tau.
    """

    eta_u: np.ndarray
    xi_u: np.ndarray
    eta_e: np.ndarray
    xi_e: np.ndarray
    objective_grad: np.ndarray
    target: np.ndarray
    eavesdropper: np.ndarray
    target_grad: np.ndarray
    eavesdropper_grad: np.ndarray


def _eta_terms(X: np.ndarray, d: np.ndarray, D: float, noise_ratio: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """(eta, sum term of iota) for matrix X (N, M, M) at distances d (N,).

    eta = sum_p X_pp + 2 sum_{i<j} |X_ij| cos(theta_ij + pi (j-i) D / d) + (sigma^2/beta0) d^2
    s   = sum_{i<j} 2 pi |X_ij| sin(theta_ij + pi (j-i) D / d) (j-i) D / d^3
    """
    M = X.shape[-1]
    i, j = np.triu_indices(M, k=1)
    mag = np.abs(X[:, i, j])
    theta = np.angle(X[:, i, j])
    k = (j - i)[None, :]
    arg = theta + np.pi * k * D / d[:, None]
    eta = (np.real(np.trace(X, axis1=1, axis2=2)) + 2.0 * np.sum(mag * np.cos(arg), axis=1)
           + noise_ratio * d**2)
    s = np.sum(2.0 * np.pi * mag * np.sin(arg) * k * D / d[:, None] ** 3, axis=1)
    return eta, s


def paper_gradients(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray) -> PaperTerms:
    """Evaluate the paper's trajectory-step expressions at ``rho`` with beams (b, A_s) fixed.

    Implements eta/xi (``eq:eta_of_c``, ``eq:mu_of_c``), iota/varsigma
    (``eq:first-derivative_of_eta``, ``eq:first-derivative_of_xi``), varrho
    (``eq:de_second_term_of_equation2``) and tau (``eq:first-derivative_of_first_part_of_eta``).

    Parameters
    ----------
    rho : (N, 2) float, metres
    b : (N, M) complex
    A : (N, M, M) complex
    """
    rho = np.asarray(rho, dtype=float)
    D = sc.altitude_m
    nr = sc.noise_w / sc.beta0
    E = model.covariance(b, A)
    out: dict[str, Any] = {}
    grads = {}
    for o, node in (("u", sc.user_m), ("e", sc.eavesdropper_m)):
        rel = rho - np.asarray(node)
        d = model.distance_m(rho, node, D)
        eta, s_eta = _eta_terms(E, d, D, nr)
        xi, s_xi = _eta_terms(A, d, D, nr)
        iota = 2.0 * nr + s_eta
        vsig = 2.0 * nr + s_xi
        grads[o] = (model.LOG2E * (iota / eta - vsig / xi))[:, None] * rel
        out[f"eta_{o}"], out[f"xi_{o}"] = eta, xi
    for node, name in ((sc.target_m, "target"), (sc.eavesdropper_m, "eavesdropper")):
        rel = rho - np.asarray(node)
        d = model.distance_m(rho, node, D)
        eta, s_eta = _eta_terms(E, d, D, nr)
        Xi = eta - nr * d**2
        tau = s_eta[:, None] * rel
        out[name] = Xi / d**2
        out[f"{name}_grad"] = (tau * d[:, None] ** 2 - 2.0 * Xi[:, None] * rel) / d[:, None] ** 4
    return PaperTerms(objective_grad=grads["u"] - grads["e"], **out)


# --------------------------------------------------------------------------- (P5.l)
class TrustRegionProblem:
    """(P5.l) as a cvxpy SOCP over the interior displacements, built once per shape.

    Variable ``z[n] = (rho[n] - rho^(l)[n]) / V_max`` for the interior slots n = 2..N-1 (the end
    points (1) are fixed). Parameters: the objective gradient ``g`` (bps/Hz per V_max), the
    previous displacements ``dprev = diff(rho^(l)) / V_max`` with right-hand sides ``vrhs``
    (speed (2)), the linearized (23a)/(23b) values and gradients, and the radius psi/V_max.
    """

    def __init__(self, slots: int, sensing_security: bool) -> None:
        K = slots - 2
        self.z = cp.Variable((K, 2))
        self.g = cp.Parameter((K, 2))
        self.dprev = cp.Parameter((slots - 1, 2))
        self.vrhs = cp.Parameter(slots - 1, nonneg=True)
        self.t0 = cp.Parameter(K)
        self.tg = cp.Parameter((K, 2))
        self.trhs = cp.Parameter(K)
        self.radius = cp.Parameter(nonneg=True)
        zpad = cp.vstack([np.zeros((1, 2)), self.z, np.zeros((1, 2))])
        steps = self.dprev + zpad[1:] - zpad[:-1]
        cons = [cp.norm(steps, 2, axis=1) <= self.vrhs,
                cp.norm(self.z, 2, axis=1) <= self.radius,
                self.t0 + cp.sum(cp.multiply(self.tg, self.z), axis=1) >= self.trhs]
        self.e0 = self.eg = self.erhs = None
        if sensing_security:
            self.e0 = cp.Parameter(K)
            self.eg = cp.Parameter((K, 2))
            self.erhs = cp.Parameter(K)
            cons.append(self.e0 + cp.sum(cp.multiply(self.eg, self.z), axis=1) <= self.erhs)
        self.problem = cp.Problem(cp.Maximize(cp.sum(cp.multiply(self.g, self.z))), cons)
        if not self.problem.is_dpp():  # pragma: no cover - guarded by a test
            raise RuntimeError("trajectory subproblem is not DPP")


@functools.lru_cache(maxsize=16)
def trust_region_problem(slots: int, sensing_security: bool) -> TrustRegionProblem:
    """The cached `TrustRegionProblem` of one shape."""
    return TrustRegionProblem(slots, sensing_security)


def fixed_beam_acceptor(sc: Scenario, b: np.ndarray, A: np.ndarray, *, sensing_security: bool,
                        tol: float) -> Accept:
    """True objective (with [.]^+) and feasibility of (P4) at a candidate trajectory, beams
    fixed: end points (1), speed (2), (23a), with sensing security (23b), and the energy
    budget when the scenario sets one (``Margins.energy`` is +inf without)."""

    def accept(rho: np.ndarray) -> tuple[float, bool]:
        mg = model.margins(sc, rho, b, A)
        worst = [mg.target.min(), mg.speed.min(), mg.endpoints, mg.energy]
        if sensing_security:
            worst.append(mg.eavesdropper.min())
        ok = bool(np.all(np.isfinite(rho)) and min(worst) >= -tol)
        return model.average_secrecy_rate(sc, rho, b, A), ok

    return accept


def optimize_trajectory_sca(sc: Scenario, rho0: np.ndarray, b: np.ndarray, A: np.ndarray, *,
                            sensing_security: bool = True, options: dict[str, Any] | None = None,
                            accept: Accept | None = None) -> TrajectoryResult:
    """Solve (P4) by the paper's trust-region SCA (P5.l), beams fixed.

    Parameters
    ----------
    rho0 : (N, 2) float
        Feasible starting trajectory, metres.
    b, A : (N, M), (N, M, M) complex
        Fixed beams (their linearization drives the steps).
    sensing_security : bool
        Keep (23b).
    options : dict, optional
        See `DEFAULT_OPTIONS`.
    accept : callable, optional
        ``accept(rho) -> (objective, feasible)`` judging a candidate; default: the true (P4)
        objective and constraints with the beams fixed. The MRT baseline passes one whose
        beam follows the trajectory.

    Returns
    -------
    TrajectoryResult
        Never worse than ``rho0`` (rejected steps leave it unchanged).
    """
    opts = {**DEFAULT_OPTIONS, **(options or {})}
    t_start = time.perf_counter()
    N, V = sc.slots, sc.v_step_m
    rho = np.array(rho0, dtype=float)
    if accept is None:
        accept = fixed_beam_acceptor(sc, b, A, sensing_security=sensing_security,
                                     tol=float(opts["feasibility_tol"]))
    f, _ = accept(rho)
    history = [f]
    if N <= 2:
        return TrajectoryResult(rho, f, 0, Status.CONVERGED, history,
                                time.perf_counter() - t_start)
    prob = trust_region_problem(N, sensing_security)
    psi = float(opts["initial_radius_m"] or V)
    psi_max = float(opts["max_radius_m"] or 4.0 * V)
    psi_min = float(opts["min_radius_m"])
    small = 0
    status = Status.ITERATION_LIMIT
    message = ""
    iterations = 0
    solver = {"clarabel": "CLARABEL", "scs": "SCS"}[str(opts["solver"]).lower()]
    linearized_at: np.ndarray | None = None
    for _ in range(int(opts["max_iterations"])):
        if linearized_at is None or not np.array_equal(linearized_at, rho):
            _load(prob, sc, rho, b, A, sensing_security)
            linearized_at = rho.copy()
        prob.radius.value = psi / V
        iterations += 1
        try:
            with warnings.catch_warnings():  # inaccuracy is reported through the status
                warnings.simplefilter("ignore", UserWarning)
                prob.problem.solve(solver=solver, warm_start=False)  # deterministic
        except cp.error.SolverError:
            status, message = Status.SOLVER_ERROR, "trajectory SOCP solver error"
            break
        if prob.problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            status, message = Status.SOLVER_ERROR, f"trajectory SOCP {prob.problem.status}"
            break
        z = prob.z.value
        predicted = float(np.sum(prob.g.value * z))
        if predicted <= 1e-12 * max(1.0, abs(f)):
            status, message = Status.CONVERGED, "no predicted improvement"
            break
        cand = rho.copy()
        cand[1:-1] += V * z
        fc, ok = accept(cand)
        if ok and fc > f:
            ratio = (fc - f) / predicted
            gain = fc - f
            rho, f = cand, fc
            history.append(f)
            if ratio > 0.75:
                psi = min(2.0 * psi, psi_max)
            elif ratio < 0.25:
                psi *= 0.5
            small = small + 1 if gain < float(opts["tolerance"]) * max(1.0, abs(f)) else 0
            if small >= 3:
                status, message = Status.CONVERGED, "improvement below tolerance"
                break
        else:
            psi *= 0.5
        if psi < psi_min:
            status, message = Status.CONVERGED, "trust region below its minimum radius"
            break
    return TrajectoryResult(rho, f, iterations, status, history, time.perf_counter() - t_start,
                            message)


def _load(prob: TrustRegionProblem, sc: Scenario, rho: np.ndarray, b: np.ndarray,
          A: np.ndarray, sensing_security: bool) -> None:
    """Set the (P5.l) parameters at the linearization point rho (scaled to O(1))."""
    V, N = sc.v_step_m, sc.slots
    terms = paper_gradients(sc, rho, b, A)
    inner = slice(1, N - 1)
    prob.g.value = terms.objective_grad[inner] * V / N
    cur = np.linalg.norm(np.diff(rho, axis=0), axis=1) / V
    prob.dprev.value = np.diff(rho, axis=0) / V
    prob.vrhs.value = np.maximum(1.0 - FEAS_MARGIN, cur)
    t0 = terms.target[inner] / sc.gamma_t
    prob.t0.value = t0
    prob.tg.value = terms.target_grad[inner] * V / sc.gamma_t
    prob.trhs.value = np.minimum(1.0 + FEAS_MARGIN, t0)
    if sensing_security:
        e0 = terms.eavesdropper[inner] / sc.gamma_e
        prob.e0.value = e0
        prob.eg.value = terms.eavesdropper_grad[inner] * V / sc.gamma_e
        prob.erhs.value = np.maximum(1.0 - FEAS_MARGIN, e0)
