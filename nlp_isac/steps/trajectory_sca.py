"""Trajectory step (P4)/(P5.l): the paper's trust-region SCA, for any number of nodes.

With the beams fixed, the objective of (P4) is linearized in rho and each (P5.l) is an SOCP
in cvxpy (built once per shape, DPP), with the trust region (24)
``||rho[n] - rho^(l)[n]|| <= psi``. The gradients come from CasADi's automatic
differentiation of `nlp_isac.symbolic` (`casadi_terms`): the user's rate, every
eavesdropper's rate (the worst one enters through an epigraph of its linearized pieces, see
`TrustRegionProblem`), every target's floor (23a) and every eavesdropper's cap (23b). The
paper's own expressions - the expansion ``R_s = log2 eta_u + log2 xi_e - log2 xi_u - log2
eta_e`` (``eq:objective_function_expansion_equation2``) with varrho
(``eq:de_second_term_of_equation2``), iota (``eq:first-derivative_of_eta``), varsigma
(``eq:first-derivative_of_xi``) and tau (``eq:first-derivative_of_first_part_of_eta``) - are
`paper_gradients`, the test oracle for one target and one eavesdropper; option
``gradients="auto"`` still uses them for the paper's node set, whose AO results then stay
bit for bit (the AO amplifies round-off differences of the gradients). Error disks and energy
budgets are not taken by this step (`nlp_isac.steps.protocol` refuses them; the IPOPT step
takes them). For K > 1 users the subproblem is the K-user one of
`nlp_isac.steps.multiuser_trajectory` (the sum objective, hand gradients), the same loop.

Trust-region rule (the paper only says that a small enough psi converges): a step is
accepted only when the true objective improves and the true constraints hold; the radius
doubles after a step that achieves at least 3/4 of the predicted gain, halves after one that
achieves less than 1/4, and halves on every rejected step. A step that would gain but leaves a
floor (23a) or a cap (23b) first gets up to `MAX_CORRECTIONS` second-order corrections at the
same radius (`correct_bounds`: each missed bound moves by its row's linearization error), so
the step follows a curved floor instead of shrinking the radius until the curvature is below
the solver margin (where every outer iteration of the AO moved the flight by centimetres); a
K-user subproblem that then learns a curvature bound from the rejected candidate
(`TrustRegionProblem.learn`) also re-solves at the same radius. The step stops when psi or the
accepted improvement becomes small.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import cvxpy as cp
import numpy as np

from nlp_isac import symbolic
from nlp_isac.backends import conic
from nlp_isac.core.constants import FEAS_MARGIN, LARGE_M
from nlp_isac.core.options import TrajectoryScaOptions
from nlp_isac.core.result import Status, beams, single_beam
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES, SchemeSpec
from nlp_isac.model import kernels, nodes, secrecy
from nlp_isac.steps import multiuser_trajectory

#: Sources of the step's gradients (option ``gradients``): CasADi's automatic differentiation
#: of `nlp_isac.symbolic`, the paper's hand formulas (`paper_gradients`; one target and
#: one eavesdropper only), or ``"auto"``: the paper's formulas for the paper's node set (so its
#: results stay bit for bit what they were; the AO amplifies round-off differences of the
#: gradients to ~1e-4 bps/Hz over its outer iterations), CasADi otherwise.
GRADIENT_SOURCES = ("auto", "casadi", "paper")

Accept = Callable[[np.ndarray], tuple[float, bool]]

#: Most second-order corrections of the linearized bounds at one trust radius
#: (`correct_bounds`) before the radius halves.
MAX_CORRECTIONS = 3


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

    Above `LARGE_M` antennas as the quadratic forms these sums are (`_eta_terms_quadratic`):
    the paper's sums take a magnitude, an angle and a cosine of every entry of X.
    """
    M = X.shape[-1]
    if M > LARGE_M:
        return _eta_terms_quadratic(X, d, D, noise_ratio)
    i, j = np.triu_indices(M, k=1)
    mag = np.abs(X[:, i, j])
    theta = np.angle(X[:, i, j])
    k = (j - i)[None, :]
    arg = theta + np.pi * k * D / d[:, None]
    eta = (np.real(np.trace(X, axis1=1, axis2=2)) + 2.0 * np.sum(mag * np.cos(arg), axis=1)
           + noise_ratio * d**2)
    s = np.sum(2.0 * np.pi * mag * np.sin(arg) * k * D / d[:, None] ** 3, axis=1)
    return eta, s


def _eta_terms_quadratic(X: np.ndarray, d: np.ndarray, D: float, noise_ratio: float
                         ) -> tuple[np.ndarray, np.ndarray]:
    """`_eta_terms` of a Hermitian X (N, M, M) as quadratic forms in the steering vector
    ``a[m] = exp(j pi m D / d)``: ``eta = a^H X a + (sigma^2/beta0) d^2`` and
    ``s = (1/d) d(a^H X a)/dd = (2/d) Re(a'^H X a)`` with ``a' = -j pi (D / d^2) m a``
    (the paper's sums over i < j are the off-diagonal halves of these forms)."""
    M = X.shape[-1]
    a = kernels.steering(d, D, M)                                         # (N, M)
    da = (-1j * np.pi * D / d**2)[:, None] * np.arange(M)[None, :] * a
    Xa = np.einsum("nij,nj->ni", X, a)
    eta = np.real(np.einsum("ni,ni->n", a.conj(), Xa)) + noise_ratio * d**2
    s = 2.0 * np.real(np.einsum("ni,ni->n", da.conj(), Xa)) / d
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
    E = kernels.covariance(b, A)
    out: dict[str, Any] = {}
    grads = {}
    for o, node in (("u", sc.user_m), ("e", sc.eavesdroppers[0])):
        rel = rho - np.asarray(node)
        d = nodes.distance_m(rho, node, D)
        eta, s_eta = _eta_terms(E, d, D, nr)
        xi, s_xi = _eta_terms(A, d, D, nr)
        iota = 2.0 * nr + s_eta
        vsig = 2.0 * nr + s_xi
        grads[o] = (secrecy.LOG2E * (iota / eta - vsig / xi))[:, None] * rel
        out[f"eta_{o}"], out[f"xi_{o}"] = eta, xi
    for node, name in ((sc.targets[0], "target"), (sc.eavesdroppers[0], "eavesdropper")):
        rel = rho - np.asarray(node)
        d = nodes.distance_m(rho, node, D)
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
    (speed (2)), the linearized (23a)/(23b) values and gradients (one set per target and per
    eavesdropper), and the radius psi/V_max.

    With several eavesdroppers the objective's worst eavesdropper rate is linearized piece by
    piece: ``maximize sum(g z) - sum(t)`` with ``t[n] >= ecur_j[n] + ge_j[n] . z[n]`` for every
    eavesdropper j (``ecur_j = R_e,j - max_j R_e,j <= 0`` at the linearization point, so
    ``z = 0, t = 0`` is feasible); ``g`` is then the user's rate gradient alone. With one
    eavesdropper ``g`` is the gradient of R_u - R_e and there is no ``t`` (the paper's
    (P5.l)).
    """

    def __init__(self, slots: int, caps: bool, targets: int = 1,
                 eavesdroppers: int = 1) -> None:
        K = slots - 2
        self.targets, self.eavesdroppers = int(targets), int(eavesdroppers)
        self.z = cp.Variable((K, 2))
        self.g = cp.Parameter((K, 2))
        self.dprev = cp.Parameter((slots - 1, 2))
        self.vrhs = cp.Parameter(slots - 1, nonneg=True)
        self.radius = cp.Parameter(nonneg=True)
        zpad = cp.vstack([np.zeros((1, 2)), self.z, np.zeros((1, 2))])
        steps = self.dprev + zpad[1:] - zpad[:-1]
        cons = [cp.norm(steps, 2, axis=1) <= self.vrhs,
                cp.norm(self.z, 2, axis=1) <= self.radius]
        self.t0s, self.tgs, self.trhss = [], [], []
        for _ in range(self.targets):
            t0, tg, trhs = cp.Parameter(K), cp.Parameter((K, 2)), cp.Parameter(K)
            cons.append(t0 + cp.sum(cp.multiply(tg, self.z), axis=1) >= trhs)
            self.t0s.append(t0)
            self.tgs.append(tg)
            self.trhss.append(trhs)
        self.e0s, self.egs, self.erhss = [], [], []
        if caps:
            for _ in range(self.eavesdroppers):
                e0, eg, erhs = cp.Parameter(K), cp.Parameter((K, 2)), cp.Parameter(K)
                cons.append(e0 + cp.sum(cp.multiply(eg, self.z), axis=1) <= erhs)
                self.e0s.append(e0)
                self.egs.append(eg)
                self.erhss.append(erhs)
        gain = cp.sum(cp.multiply(self.g, self.z))
        self.t = None
        self.ecurs, self.rgs = [], []
        if self.eavesdroppers > 1:
            self.t = cp.Variable(K)
            for _ in range(self.eavesdroppers):
                ecur, rg = cp.Parameter(K, nonpos=True), cp.Parameter((K, 2))
                cons.append(ecur + cp.sum(cp.multiply(rg, self.z), axis=1) <= self.t)
                self.ecurs.append(ecur)
                self.rgs.append(rg)
            gain = gain - cp.sum(self.t)
        self.gain = gain
        self.problem = cp.Problem(cp.Maximize(gain), cons)
        # the paper's single-node names
        self.t0, self.tg, self.trhs = self.t0s[0], self.tgs[0], self.trhss[0]
        self.e0 = self.e0s[0] if self.e0s else None
        self.eg = self.egs[0] if self.egs else None
        self.erhs = self.erhss[0] if self.erhss else None
        if not self.problem.is_dpp():  # pragma: no cover - guarded by a test
            raise RuntimeError("trajectory subproblem is not DPP")

    def predicted(self) -> float:
        """The linearized gain of the solved step (bps/Hz)."""
        return float(self.gain.value)

    def learn(self, candidate: np.ndarray) -> bool:
        """The paper's rule for a candidate the true constraints rejected: nothing to learn,
        the radius halves (the K-user problem backs off the broken rows instead,
        `nlp_isac.steps.multiuser_trajectory.UsersTrustRegionProblem.learn`)."""
        return False

    def bound_rows(self) -> list[tuple[cp.Parameter, cp.Parameter, cp.Parameter, float]]:
        """The linearized floors then caps as (value, gradient, bound, sign): ``sign (value +
        gradient . z) >= sign bound``, per slot."""
        return ([(*r, 1.0) for r in zip(self.t0s, self.tgs, self.trhss, strict=True)]
                + [(*r, -1.0) for r in zip(self.e0s, self.egs, self.erhss, strict=True)])


@functools.lru_cache(maxsize=16)
def trust_region_problem(slots: int, caps: bool, targets: int = 1,
                         eavesdroppers: int = 1) -> TrustRegionProblem:
    """The cached `TrustRegionProblem` of one shape."""
    return TrustRegionProblem(slots, caps, targets, eavesdroppers)


def fixed_beam_acceptor(sc: Scenario, b: np.ndarray, A: np.ndarray, *, caps: bool,
                        tol: float) -> Accept:
    """True objective (with [.]^+) and feasibility of (P4) at a candidate trajectory, beams
    fixed: end points (1), speed (2), every target's (23a), the energy budget (``Margins.energy``
    is +inf without one) and, with sensing security, every eavesdropper's (23b) over its
    whole error disk (the rigorous margins of `nlp_isac.model.secrecy.margins`); the objective
    is the worst case."""

    def accept(rho: np.ndarray) -> tuple[float, bool]:
        mg = secrecy.margins(sc, rho, b, A)
        worst = [mg.target.min(), mg.speed.min(), mg.endpoints, mg.energy]
        if caps:
            worst.append(mg.eavesdropper.min())
        ok = bool(np.all(np.isfinite(rho)) and min(worst) >= -tol)
        return secrecy.average_secrecy_rate(sc, rho, b, A), ok

    return accept


def optimize_trajectory_sca(sc: Scenario, rho0: np.ndarray, b: np.ndarray, A: np.ndarray, *,
                            spec: SchemeSpec = SCHEMES["proposed"],
                            options: TrajectoryScaOptions | None = None,
                            accept: Accept | None = None) -> TrajectoryResult:
    """Solve (P4) by the paper's trust-region SCA (P5.l), beams fixed.

    Parameters
    ----------
    rho0 : (N, 2) float
        Feasible starting trajectory, metres.
    b, A : (N, M), (N, M, M) complex
        Fixed beams (their linearization drives the steps).
    spec : SchemeSpec
        The scheme (``spec.sensing_security``: keep (23b)).
    options : TrajectoryScaOptions, optional
        The step's options (default: `TrajectoryScaOptions()`).
    accept : callable, optional
        ``accept(rho) -> (objective, feasible)``; default: the true (P4) objective and
        constraints, beams fixed (the MRT baseline passes one whose beam follows rho).

    Returns
    -------
    TrajectoryResult
        Never worse than ``rho0`` (rejected steps leave it unchanged).
    """
    opts = options if options is not None else TrajectoryScaOptions()
    t_start = time.perf_counter()
    N, V = sc.slots, sc.v_step_m
    rho = np.array(rho0, dtype=float)
    b = single_beam(b) if sc.n_users == 1 else beams(b, sc.n_users)  # a Result's (N, 1, M)
    if accept is None:
        accept = fixed_beam_acceptor(sc, b, A, caps=spec.sensing_security,
                                     tol=float(opts.feasibility_tol))
    f, _ = accept(rho)
    history = [f]
    if N <= 2:
        return TrajectoryResult(rho, f, 0, Status.CONVERGED, history,
                                time.perf_counter() - t_start)
    prob, load = _subproblem(sc, b, A, spec.sensing_security, str(opts.gradients))
    psi = float(opts.initial_radius_m or V)
    psi_max, psi_min = float(opts.max_radius_m or 4.0 * V), float(opts.min_radius_m)
    small = iterations = 0
    status, message = Status.ITERATION_LIMIT, ""
    solver = str(opts.solver).lower()
    corrections = _Loaded(prob, load)
    for _ in range(int(opts.max_iterations)):
        corrections.at(rho)
        prob.radius.value = psi / V
        iterations += 1
        out = conic.solve(prob.problem, solver, {"warm_start": False})  # deterministic
        predicted = prob.predicted() if out.solved else 0.0
        step = out.solved and predicted > 1e-12 * max(1.0, abs(f))
        if not step and corrections.count == 0:
            status, message = ((Status.CONVERGED, "no predicted improvement") if out.solved
                               else (Status.SOLVER_ERROR, f"trajectory SOCP {out.cvxpy_status}"))
            break
        if step:   # (a corrected subproblem without a step is a rejected step)
            cand = rho + V * np.pad(prob.z.value, ((1, 1), (0, 0)))   # ends fixed
            fc, ok = accept(cand)
            if ok and fc > f:
                ratio, gain = (fc - f) / predicted, fc - f
                rho, f = cand, fc
                history.append(f)
                psi = _resized(psi, ratio, psi_max)
                small = small + 1 if gain < float(opts.tolerance) * max(1.0, abs(f)) else 0
                if small >= 3:
                    status, message = Status.CONVERGED, "improvement below tolerance"
                    break
                continue
            if not ok and ((fc > f and corrections.apply(sc, cand, b, A,
                                                          caps=spec.sensing_security))
                           or prob.learn(cand)):
                continue   # the same radius: bounds moved (K users: curvature bounds)
        corrections.undo()
        psi *= 0.5
        if psi < psi_min:
            status, message = Status.CONVERGED, "trust region below its minimum radius"
            break
    return TrajectoryResult(rho, f, iterations, status, history, time.perf_counter() - t_start,
                            message)


def _subproblem(sc: Scenario, b: np.ndarray, A: np.ndarray, caps: bool, gradients: str
                ) -> tuple[Any, Callable[[np.ndarray], None]]:
    """The cached (P5.l) of ``sc``'s shape and its loader at the fixed beams: one user's
    (`TrustRegionProblem`, `_load` from option ``gradients``), or for K > 1 the K-user one
    (`nlp_isac.steps.multiuser_trajectory`, hand gradients: ``gradients`` "auto" or "paper")."""
    if sc.n_users > 1:
        if gradients == "casadi":
            raise ValueError("options['gradients'] = 'casadi' serves one user (the CasADi "
                             "graphs); use 'auto' for several users")
        return multiuser_trajectory.users_problem(sc, b, A, caps)
    n_t, n_e = sc.n_targets, sc.n_eavesdroppers
    prob = trust_region_problem(sc.slots, caps, n_t, n_e)
    source = gradient_source(gradients, n_t, n_e)
    return prob, lambda rho: _load(prob, sc, rho, b, A, caps, source)


def _resized(psi: float, ratio: float, psi_max: float) -> float:
    """The trust radius after an accepted step that achieved ``ratio`` of its predicted
    gain: doubled (up to ``psi_max``) above 3/4, halved below 1/4."""
    if ratio > 0.75:
        return min(2.0 * psi, psi_max)
    if ratio < 0.25:
        return psi * 0.5
    return psi


class _Loaded:
    """The (P5.l) subproblem as loaded: its linearization point and the second-order
    corrections (`correct_bounds`) at the current trust radius (how many, and the bounds
    before the first)."""

    def __init__(self, prob: Any, load: Callable[[np.ndarray], None]) -> None:
        self.prob, self.load, self.count, self.saved = prob, load, 0, []
        self.rho: np.ndarray | None = None

    def at(self, rho: np.ndarray) -> None:
        """Linearize at ``rho`` unless already there (no correction then)."""
        if self.rho is None or not np.array_equal(self.rho, rho):
            self.load(rho)
            self.rho, self.count = rho.copy(), 0

    def apply(self, sc: Scenario, cand: np.ndarray, b: np.ndarray, A: np.ndarray, *,
              caps: bool) -> bool:
        """Correct the bounds after the rejected ``cand`` (at most `MAX_CORRECTIONS` times);
        whether a bound moved."""
        if self.count >= MAX_CORRECTIONS:
            return False
        before = [row[2].value for row in self.prob.bound_rows()]
        if not correct_bounds(self.prob, sc, cand, b, A, caps=caps):
            return False
        self.saved = before if self.count == 0 else self.saved
        self.count += 1
        return True

    def undo(self) -> None:
        """Restore the bounds as loaded (before the radius changes)."""
        if self.count:
            for row, value in zip(self.prob.bound_rows(), self.saved, strict=True):
                row[2].value = value
            self.count = 0


def correct_bounds(prob: Any, sc: Scenario, cand: np.ndarray, b: np.ndarray, A: np.ndarray,
                   *, caps: bool) -> bool:
    """Second-order correction of the linearized floors (23a) and caps (23b) after the
    candidate ``cand`` (the step ``prob.z`` of the solved subproblem) failed the true
    constraints: where a row's true value (beams fixed, `nlp_isac.model.secrecy.margins`) misses
    its bound, the bound moves by the row's linearization error at the step, so that the next
    solve at the same radius steps back inside by the curvature just seen (a floor bends away
    from its tangent: without it the radius shrinks until the curvature is below
    `FEAS_MARGIN`, and the step crawls along the floor). Returns whether a bound moved."""
    mg = secrecy.margins(sc, cand, b, A)
    inner = slice(1, sc.slots - 1)
    true = list(mg.target[:, inner] + 1.0)
    if caps:
        true += list(1.0 - mg.eavesdropper[:, inner])
    z = prob.z.value
    moved = False
    for (value, grad, bound, sign), t in zip(prob.bound_rows(), true, strict=True):
        err = sign * (value.value + np.sum(grad.value * z, axis=1) - t)   # > 0: optimistic
        fix = (err > 0.0) & (sign * (t - bound.value) < 0.0)
        if np.any(fix):
            bound.value = bound.value + sign * np.where(fix, err, 0.0)
            moved = True
    return moved


def gradient_source(source: str, targets: int, eavesdroppers: int) -> str:
    """The gradients the step uses (``"casadi"`` or ``"paper"``) for option ``gradients``
    (one of `GRADIENT_SOURCES`) and the scenario's node counts."""
    if source not in GRADIENT_SOURCES:
        raise ValueError(f"options['gradients'] must be one of {GRADIENT_SOURCES}, "
                         f"got {source!r}")
    if source == "auto":
        source = "paper" if targets == 1 and eavesdroppers == 1 else "casadi"
    if source == "paper" and (targets > 1 or eavesdroppers > 1):
        raise ValueError("options['gradients'] = 'paper' needs one target and one "
                         "eavesdropper (the paper's formulas); use 'casadi'")
    return source


@functools.lru_cache(maxsize=16)
def _sca_function(M: int, N: int, shape: nodes.NodeShape) -> ca.Function:
    """``(rho, b_re, b_im, A_re, A_im, p) -> (values, gradients)`` of the trust-region step:
    R_u (1, N), R_e (J, N), the target margins (T, N), the eavesdropper margins (J, N) and
    their transposed Jacobians in rho (2, k N each), from CasADi's automatic differentiation
    of `nlp_isac.symbolic` (``sensing="covariance"``)."""
    tf = symbolic.trajectory_functions(M, N, "covariance", shape)
    rho = ca.SX.sym("rho", 2, N)
    b_re, b_im = ca.SX.sym("b_re", M, N), ca.SX.sym("b_im", M, N)
    A_re, A_im = ca.SX.sym("A_re", M, M * N), ca.SX.sym("A_im", M, M * N)
    p = ca.SX.sym("p", symbolic.n_parameters(shape))
    args = [rho, b_re, b_im, A_re, A_im, p]
    out = dict(zip(symbolic.SLOT_OUTPUTS, tf.all(*args), strict=True))
    grads = tf.gradients(*args)
    values = [out["rate_u"], out["rate_e"], out["target_margin"], out["eavesdropper_margin"],
              out["secrecy_diff"]]
    return ca.Function(f"sca_M{M}_N{N}{shape.tag}", args,
                       [*values, *grads, tf.secrecy_gradient(*args)])


def casadi_terms(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray
                 ) -> dict[str, np.ndarray]:
    """The trust-region step's values and gradients at (rho, b, A_s) by CasADi AD.

    Returns
    -------
    dict of arrays
        ``rate_u`` (N,), ``rate_e`` (J, N) bps/Hz; ``target`` (T, N), ``eavesdropper``
        (J, N) the scaled margins of (23a), (23b); ``grad_rate_u`` (N, 2), ``grad_rate_e``
        (J, N, 2), ``grad_target`` (T, N, 2), ``grad_eavesdropper`` (J, N, 2) per metre;
        ``secrecy_grad`` (J, N, 2) the gradient of R_u - R_e,j (for one eavesdropper the
        paper's varrho_u - varrho_e, `paper_gradients`). Eavesdroppers at their estimated
        positions (the trust-region step does not take error disks).
    """
    rho = np.asarray(rho, dtype=float)
    N, M = rho.shape[0], np.asarray(b).shape[1]
    shape = nodes.node_shape(sc, 0)
    f = _sca_function(M, N, shape)
    res = [np.asarray(v, dtype=float) for v in
           f(*symbolic.trajectory_inputs(rho, b, A), symbolic.scenario_parameters(sc))]
    r_u, r_e, tm, em, _, g_u, g_e, g_t, g_em, g_s = res

    def per_row(g: np.ndarray, k: int) -> np.ndarray:   # (2, k N) slot-major -> (k, N, 2)
        return g.reshape(2, N, k).transpose(2, 1, 0)

    J, T = r_e.shape[0], tm.shape[0]
    return {"rate_u": r_u.ravel(), "rate_e": r_e, "target": tm, "eavesdropper": em,
            "grad_rate_u": g_u.T, "grad_rate_e": per_row(g_e, J),
            "grad_target": per_row(g_t, T), "grad_eavesdropper": per_row(g_em, J),
            "secrecy_grad": per_row(g_s, J)}


def _load(prob: TrustRegionProblem, sc: Scenario, rho: np.ndarray, b: np.ndarray,
          A: np.ndarray, caps: bool, source: str = "casadi") -> None:
    """Set the (P5.l) parameters at the linearization point rho (scaled to O(1)), from the
    CasADi gradients (`casadi_terms`) or the paper's (`paper_gradients`, ``source="paper"``:
    one target, one eavesdropper)."""
    if source == "paper":
        _load_paper(prob, sc, rho, b, A, caps)
        return
    V, N = sc.v_step_m, sc.slots
    terms = casadi_terms(sc, rho, b, A)
    inner = slice(1, N - 1)
    cur = np.linalg.norm(np.diff(rho, axis=0), axis=1) / V
    prob.dprev.value = np.diff(rho, axis=0) / V
    prob.vrhs.value = np.maximum(1.0 - FEAS_MARGIN, cur)
    if prob.eavesdroppers == 1:
        prob.g.value = terms["secrecy_grad"][0, inner] * V / N
    else:
        prob.g.value = terms["grad_rate_u"][inner] * V / N
        r_e = terms["rate_e"][:, inner]
        worst = r_e.max(axis=0)
        for j in range(prob.eavesdroppers):
            prob.ecurs[j].value = np.minimum((r_e[j] - worst) / N, 0.0)
            prob.rgs[j].value = terms["grad_rate_e"][j, inner] * V / N
    for k in range(prob.targets):
        # (23a) scaled: zeta_t / (Gamma_t d_t^2) = margin + 1
        t0 = terms["target"][k, inner] + 1.0
        prob.t0s[k].value = t0
        prob.tgs[k].value = terms["grad_target"][k, inner] * V
        prob.trhss[k].value = np.minimum(1.0 + FEAS_MARGIN, t0)
    if caps:
        for j in range(prob.eavesdroppers):
            # (23b) scaled: zeta_e / (Gamma_e d_e^2) = 1 - margin
            e0 = 1.0 - terms["eavesdropper"][j, inner]
            prob.e0s[j].value = e0
            prob.egs[j].value = -terms["grad_eavesdropper"][j, inner] * V
            prob.erhss[j].value = np.maximum(1.0 - FEAS_MARGIN, e0)


def _load_paper(prob: TrustRegionProblem, sc: Scenario, rho: np.ndarray, b: np.ndarray,
                A: np.ndarray, caps: bool) -> None:
    """`_load` from the paper's hand gradients (`paper_gradients`), one target and one
    eavesdropper."""
    V, N = sc.v_step_m, sc.slots
    terms = paper_gradients(sc, rho, b, A)
    inner = slice(1, N - 1)
    prob.g.value = terms.objective_grad[inner] * V / N
    cur = np.linalg.norm(np.diff(rho, axis=0), axis=1) / V
    prob.dprev.value = np.diff(rho, axis=0) / V
    prob.vrhs.value = np.maximum(1.0 - FEAS_MARGIN, cur)
    t0 = terms.target[inner] / sc.gamma_t_all[0]
    prob.t0.value = t0
    prob.tg.value = terms.target_grad[inner] * V / sc.gamma_t_all[0]
    prob.trhs.value = np.minimum(1.0 + FEAS_MARGIN, t0)
    if caps:
        e0 = terms.eavesdropper[inner] / sc.gamma_e_all[0]
        prob.e0.value = e0
        prob.eg.value = terms.eavesdropper_grad[inner] * V / sc.gamma_e_all[0]
        prob.erhs.value = np.maximum(1.0 - FEAS_MARGIN, e0)
