"""The trust-region SCA trajectory step for K users: the (P5.l) subproblem of
`nlp_isac.steps.trajectory_sca` with the K-user objective (sum or min), from hand gradients.

With the beams fixed every rate is a ratio of quadratic forms in the steering vector of one
node: with ``eta(X, o) = a_o^H X a_o + (sigma^2 / beta_0) d_o^2`` (the paper's eta,
``eq:eta_of_c``, for any covariance X), ``log2(1 + h^H X h) = log2 eta(X, o) - log2((sigma^2 /
beta_0) d^2)``, so with E = sum_j b_j b_j^H + A_s

* user k: R_k = log2 eta(E, u_k) - log2 eta(E - B_k, u_k);
* eavesdropper j on stream k: log2 eta(E, e_j) - log2 eta(E - B_k, e_j), or, cancelling the
  other streams, log2 eta(B_k + A_s, e_j) - log2 eta(A_s, e_j).

``grad eta(X, o) = (2 sigma^2 / beta_0 + s) (rho - s_o)`` with s the paper's iota sum
(``eq:first-derivative_of_eta``), the same for the floors (23a) and caps (23b) of E; for
K = 1 these are `nlp_isac.steps.trajectory_sca.paper_gradients`. The subproblem
(`UsersTrustRegionProblem`) maximizes ``sum_k L_k`` with ``L_k = g_k . z - sum t_k`` and the
epigraph ``t_k[n] >= ecur_kj[n] + ge_kj[n] . z[n]`` of every eavesdropper j on stream k (``ecur
<= 0`` at the linearization point, so z = 0, t = 0 is feasible), under the speed,
trust-region, floor and cap constraints of (P5.l); for ``objective = "min"`` it maximizes s
with ``s <= c_k + L_k`` for every user (c_k user k's average secrecy rate now: an epigraph of
the least). Error disks are refused for K > 1 (`check_users_trajectory`), as for one user.

Each floor and cap row carries a curvature bound c[n] >= 0 (``lin - c ||z[n]||^2 >= rhs``
for a floor, ``lin + c ||z[n]||^2 <= rhs`` for a cap; zero when a step's problem is set up):
the K-user SDR step leaves the eavesdropper's cap met with equality at most slots, where the
linearized cap lets any step break the true one by its curvature, so the paper's rule
(halve the radius) shrank the trust region to millimetres and the step crept to its solve
limit. `UsersTrustRegionProblem.learn` raises the bound of every row a rejected candidate
broke to twice the curvature it showed, and the trust-region loop re-solves at the same
radius.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import cvxpy as cp
import numpy as np

from nlp_isac.core.constants import FEAS_MARGIN
from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.features import DISKS_WITH_USERS_FIX
from nlp_isac.core.result import beams
from nlp_isac.core.scenario import Scenario
from nlp_isac.model import nodes, secrecy

__all__ = ["UsersTrustRegionProblem", "check_users_trajectory", "users_problem", "users_terms"]


def check_users_trajectory(sc: Scenario) -> None:
    """Refuse what the K-user trajectory step does not take, naming the field."""
    if sc.n_users < 2:
        return
    if sc.uncertain:
        raise ScenarioError("eavesdropper_error_m", "error disks with several users are not "
                            "taken by the K-user trajectory step",
                            DISKS_WITH_USERS_FIX)


def _form(X: np.ndarray, d: np.ndarray, D: float) -> tuple[np.ndarray, np.ndarray]:
    """(a^H X a, s) of the steering a(d) (``a_m = exp(j pi m D / d)``) for X (N, M, M) at
    distances d (N,); the gradient of a^H X a in rho is ``s (rho - s_o)``."""
    M = X.shape[-1]
    i, j = np.triu_indices(M, k=1)
    mag, theta = np.abs(X[:, i, j]), np.angle(X[:, i, j])
    k = (j - i)[None, :]
    arg = theta + np.pi * k * D / d[:, None]
    q = np.real(np.trace(X, axis1=1, axis2=2)) + 2.0 * np.sum(mag * np.cos(arg), axis=1)
    s = np.sum(2.0 * np.pi * mag * np.sin(arg) * k * D / d[:, None] ** 3, axis=1)
    return q, s


def _log_ratio(sc: Scenario, rho: np.ndarray, node: np.ndarray, top: np.ndarray,
               bottom: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """log2 eta(top) - log2 eta(bottom) at ``node`` and its gradient in rho: (N,), (N, 2)."""
    D, nr = sc.altitude_m, sc.noise_w / sc.beta0
    rel = rho - np.asarray(node, dtype=float)
    d = nodes.distance_m(rho, node, D)
    q1, s1 = _form(top, d, D)
    q0, s0 = _form(bottom, d, D)
    e1, e0 = q1 + nr * d ** 2, q0 + nr * d ** 2
    value = secrecy.LOG2E * (np.log(e1) - np.log(e0))
    grad = (secrecy.LOG2E * ((2.0 * nr + s1) / e1 - (2.0 * nr + s0) / e0))[:, None] * rel
    return value, grad


def _pattern(sc: Scenario, rho: np.ndarray, node: np.ndarray, E: np.ndarray, gamma: float
             ) -> tuple[np.ndarray, np.ndarray]:
    """zeta / (Gamma d^2) of the whole covariance E at ``node`` and its gradient: (N,), (N, 2)."""
    D = sc.altitude_m
    rel = rho - np.asarray(node, dtype=float)
    d = nodes.distance_m(rho, node, D)
    q, s = _form(E, d, D)
    grad = (s[:, None] * rel * d[:, None] ** 2 - 2.0 * q[:, None] * rel) / d[:, None] ** 4
    return q / d ** 2 / gamma, grad / gamma


def users_terms(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray
                ) -> dict[str, np.ndarray]:
    """The K-user step's values and hand gradients at (rho, b (N, K, M), A_s).

    Returns
    -------
    dict of arrays
        ``rate_u`` (K, N), ``rate_e`` (K, J, N) bps/Hz with gradients ``grad_rate_u``
        (K, N, 2), ``grad_rate_e`` (K, J, N, 2) per metre; ``target`` (T, N), ``cap`` (J, N)
        the scaled beampatterns zeta / (Gamma d^2) with ``grad_target``, ``grad_cap``.
    """
    rho = np.asarray(rho, dtype=float)
    b3 = beams(np.asarray(b, complex), sc.n_users)
    B = np.einsum("nki,nkj->knij", b3, b3.conj())                       # (K, N, M, M)
    E = np.sum(B, axis=0) + A
    K = b3.shape[1]
    out: dict[str, list] = {k: [] for k in ("rate_u", "grad_rate_u", "rate_e", "grad_rate_e")}
    for k in range(K):
        v, g = _log_ratio(sc, rho, sc.users[k], E, E - B[k])
        out["rate_u"].append(v)
        out["grad_rate_u"].append(g)
        top, bottom = ((B[k] + A, A) if sc.eavesdropper_cancels_streams else (E, E - B[k]))
        pairs = [_log_ratio(sc, rho, e, top, bottom) for e in sc.eavesdroppers]
        out["rate_e"].append([p[0] for p in pairs])
        out["grad_rate_e"].append([p[1] for p in pairs])
    return {**{k: np.asarray(v, dtype=float) for k, v in out.items()},
            **_patterns(sc, rho, E)}


def _patterns(sc: Scenario, rho: np.ndarray, E: np.ndarray) -> dict[str, np.ndarray]:
    """``target`` (T, N) and ``cap`` (J, N), the scaled beampatterns zeta / (Gamma d^2) of
    the whole covariance E (N, M, M), with their gradients ``grad_target``, ``grad_cap``."""
    out: dict[str, list] = {k: [] for k in ("target", "grad_target", "cap", "grad_cap")}
    for nodes_m, gammas, key in ((sc.targets, sc.gamma_t_all, "target"),
                                 (sc.eavesdroppers, sc.gamma_e_all, "cap")):
        for node, gamma in zip(nodes_m, gammas, strict=True):
            v, g = _pattern(sc, rho, node, E, float(gamma))
            out[key].append(v)
            out[f"grad_{key}"].append(g)
    return {k: np.asarray(v, dtype=float) for k, v in out.items()}


class UsersTrustRegionProblem:
    """(P5.l) with the K-user sum (``minimum``: the least) objective as a cvxpy SOCP (module
    docstring), built once per shape; the attributes the trust-region loop of
    `nlp_isac.steps.trajectory_sca.optimize_trajectory_sca` reads (``z``, ``radius``,
    ``problem``, `predicted`) are those of `nlp_isac.steps.trajectory_sca.TrustRegionProblem`."""

    def __init__(self, slots: int, caps: bool, users: int, targets: int,
                 eavesdroppers: int, minimum: bool = False) -> None:
        n = slots - 2
        self.z = cp.Variable((n, 2))
        self.dprev = cp.Parameter((slots - 1, 2))
        self.vrhs = cp.Parameter(slots - 1, nonneg=True)
        self.radius = cp.Parameter(nonneg=True)
        zpad = cp.vstack([np.zeros((1, 2)), self.z, np.zeros((1, 2))])
        steps = self.dprev + zpad[1:] - zpad[:-1]
        cons = [cp.norm(steps, 2, axis=1) <= self.vrhs,
                cp.norm(self.z, 2, axis=1) <= self.radius]
        squares = cp.sum(cp.square(self.z), axis=1)       # ||z[n]||^2, (n,)

        def rows(count: int, sense: str) -> list[tuple[cp.Parameter, ...]]:
            out = []
            for _ in range(count):
                p = (cp.Parameter(n), cp.Parameter((n, 2)), cp.Parameter(n),
                     cp.Parameter(n, nonneg=True, value=np.zeros(n)))
                lin = p[0] + cp.sum(cp.multiply(p[1], self.z), axis=1)
                bend = cp.multiply(p[3], squares)          # the row's curvature bound
                cons.append(lin - bend >= p[2] if sense == ">=" else lin + bend <= p[2])
                out.append(p)
            return out

        self.floors = rows(targets, ">=")
        self.caps = rows(eavesdroppers, "<=") if caps else []
        self.g = [cp.Parameter((n, 2)) for _ in range(users)]
        self.t = cp.Variable((users, n))
        self.ecur = [[cp.Parameter(n, nonpos=True) for _ in range(eavesdroppers)]
                     for _ in range(users)]
        self.ge = [[cp.Parameter((n, 2)) for _ in range(eavesdroppers)] for _ in range(users)]
        lin = []
        for k in range(users):
            for j in range(eavesdroppers):
                cons.append(self.ecur[k][j] + cp.sum(cp.multiply(self.ge[k][j], self.z),
                                                     axis=1) <= self.t[k])
            lin.append(cp.sum(cp.multiply(self.g[k], self.z)) - cp.sum(self.t[k]))
        self.average = cp.Parameter(users)  # the users' average secrecy rates now ("min")
        self.least = cp.Parameter()         # their least
        if minimum:
            s = cp.Variable()
            cons += [s <= self.average[k] + lin[k] for k in range(users)]
            self.gain = s - self.least
        else:
            self.gain = functools.reduce(lambda x, y: x + y, lin)
        self.problem = cp.Problem(cp.Maximize(self.gain), cons)
        if not self.problem.is_dpp():  # pragma: no cover - guarded by a test
            raise RuntimeError("K-user trajectory subproblem is not DPP")

    def predicted(self) -> float:
        """The linearized gain of the solved step (bps/Hz)."""
        return float(self.gain.value)

    def bound_rows(self) -> list[tuple[cp.Parameter, cp.Parameter, cp.Parameter, float]]:
        """The linearized floors then caps as (value, gradient, bound, sign), as
        `nlp_isac.steps.trajectory_sca.TrustRegionProblem.bound_rows` (without the rows'
        curvature bounds, `learn`)."""
        return ([(*r[:3], 1.0) for r in self.floors]
                + [(*r[:3], -1.0) for r in self.caps])

    def load(self, sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray) -> None:
        """Set the parameters at the linearization point ``rho`` (scaled to O(1), as the
        one-user `nlp_isac.steps.trajectory_sca._load`)."""
        V, N = sc.v_step_m, sc.slots
        terms = users_terms(sc, rho, b, A)
        average = secrecy.user_secrecy_rates(sc, rho, b, A).mean(axis=1)
        self.average.value, self.least.value = average, float(np.min(average))
        inner = slice(1, N - 1)
        cur = np.linalg.norm(np.diff(rho, axis=0), axis=1) / V
        self.dprev.value = np.diff(rho, axis=0) / V
        self.vrhs.value = np.maximum(1.0 - FEAS_MARGIN, cur)
        for k, g in enumerate(self.g):
            g.value = terms["grad_rate_u"][k, inner] * V / N
            r_e = terms["rate_e"][k][:, inner]
            worst = r_e.max(axis=0)
            for j in range(len(self.ecur[k])):
                self.ecur[k][j].value = np.minimum((r_e[j] - worst) / N, 0.0)
                self.ge[k][j].value = terms["grad_rate_e"][k, j, inner] * V / N
        for (t0, tg, rhs, _), v, g in zip(self.floors, terms["target"], terms["grad_target"],
                                          strict=True):
            t0.value, tg.value = v[inner], g[inner] * V
            rhs.value = np.minimum(1.0 + FEAS_MARGIN, v[inner])
        for (e0, eg, rhs, _), v, g in zip(self.caps, terms["cap"], terms["grad_cap"],
                                          strict=False):
            e0.value, eg.value = v[inner], g[inner] * V
            rhs.value = np.maximum(1.0 - FEAS_MARGIN, v[inner])
        self._at = (sc, np.array(rho, dtype=float), np.sum(
            np.einsum("nki,nkj->nkij", b, b.conj()), axis=1) + A)

    def reset(self) -> None:
        """Forget the curvature bounds (new beams: new beampatterns)."""
        for row in (*self.floors, *self.caps):
            row[3].value = np.zeros(row[3].shape)

    def learn(self, candidate: np.ndarray) -> bool:
        """After a candidate ``candidate`` (N, 2) the true constraints rejected: raise the
        curvature bound of every floor and cap row to twice what the candidate showed,
        ``c[n] >= 2 (model[n] - true[n]) / ||z[n]||^2`` (the model's error at z, on the
        unsafe side), so the next solve backs off the rows whose linearization it
        overstepped. True when a row the candidate broke got a larger bound (a re-solve at
        the same radius then differs)."""
        sc, rho, E = self._at
        V, inner = sc.v_step_m, slice(1, sc.slots - 1)
        z = (np.asarray(candidate, dtype=float) - rho)[inner] / V
        squares = np.sum(z ** 2, axis=1)
        true = _patterns(sc, candidate, E)
        raised = False
        for rows, values, sign in ((self.floors, true["target"], 1.0),
                                   (self.caps, true["cap"], -1.0)):
            for (v0, g, rhs, curv), v in zip(rows, values, strict=False):
                model = v0.value + np.sum(g.value * z, axis=1)
                error = sign * (model - v[inner])       # > 0: the model was optimistic
                need = np.where(squares > 0.0, 2.0 * error / np.maximum(squares, 1e-300), 0.0)
                broken = sign * (v[inner] - rhs.value) < 0.0
                grow = (need > curv.value) & broken
                if np.any(grow):
                    curv.value = np.where(grow, need, curv.value)
                    raised = True
        return raised


@functools.lru_cache(maxsize=16)
def _problem(slots: int, caps: bool, users: int, targets: int, eavesdroppers: int,
             minimum: bool) -> UsersTrustRegionProblem:
    return UsersTrustRegionProblem(slots, caps, users, targets, eavesdroppers, minimum)


def users_problem(sc: Scenario, b: np.ndarray, A: np.ndarray, caps: bool
                  ) -> tuple[UsersTrustRegionProblem, Callable[[np.ndarray], None]]:
    """The cached subproblem of ``sc``'s shape and its loader at the fixed beams (b, A_s)."""
    check_users_trajectory(sc)
    prob = _problem(sc.slots, bool(caps), sc.n_users, sc.n_targets, sc.n_eavesdroppers,
                    sc.objective == "min")
    b3 = beams(np.asarray(b, complex), sc.n_users)
    A = np.asarray(A, complex)
    prob.reset()
    return prob, lambda rho: prob.load(sc, rho, b3, A)
