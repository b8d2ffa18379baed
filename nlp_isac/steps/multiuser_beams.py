"""SCA on the K-user beams themselves at one slot, jointly with the sensing covariance.

Variables b_k / sqrt(P_max) (complex, K x M) and A_s / P_max (real embedding, PSD); the
problem is built once per shape with Parameters (DPP, `beam_problem`). At the point
(b^l, A^l) every nonconvex term is replaced by a bound that is tight there:

* user k: ``|g|^2 / I >= 2 Re(conj(g^l) g) / I^l - |g^l|^2 I / (I^l)^2`` (g = h_k^H b_k, I
  its interference plus noise, convex), so ``log(1 + that)`` is a concave minorizer of the
  rate;
* eavesdropper row r, stream k: ``log S <= log S^l - 1 + S / S^l`` (S its signal plus
  interference plus noise, convex) and ``-log I <= -log L`` with L the tangent of the convex
  I (affine, L <= I), so ``t_k >= S / S^l - log L + const`` bounds the rate from above;
* floors: ``|phi^H b_k|^2`` by its tangent (a restriction: every solution meets them);
  caps and power are convex as they stand.

Every subproblem's solution is therefore feasible, and the surrogate objective (sum or least of
the bounds) does not decrease. Inputs: `nlp_isac.steps.multiuser.SlotInputs`, a starting
design; output: the best verified `MultiuserDesign`.
"""

from __future__ import annotations

import functools

import cvxpy as cp
import numpy as np

from nlp_isac.backends import conic
from nlp_isac.steps import sdr
from nlp_isac.steps.multiuser import (
    MultiuserDesign,
    MultiuserOptions,
    SlotInputs,
    design,
    scale_design,
)
from nlp_isac.steps.rank_one import project_psd

__all__ = ["BeamProblem", "beam_problem", "refine_beams"]


class BeamProblem:
    """The SCA subproblem on (b / sqrt(P), A_s / P) at one slot, built once per shape."""

    def __init__(self, users: int, antennas: int, targets: int, rows: int, caps: bool,
                 cancels: bool, objective: str) -> None:
        K, M, T, R = users, antennas, targets, rows
        n2 = 2 * M
        nu = n2 * (n2 + 1) // 2
        self.shape = (K, M, T, R, caps, cancels, objective)
        self._T = sdr._unvec_matrix(M)
        diag = np.flatnonzero(sdr._triu(M)[0] == sdr._triu(M)[1])
        self.bv, self.xa = cp.Variable((K, M), complex=True), cp.Variable(nu)
        t = cp.Variable(K)
        cpx = functools.partial(cp.Parameter, complex=True)
        self.wu, self.hc = cpx((K, M)), cpx((K, M))
        self.cuc, self.kc = cp.Parameter((K, nu)), cp.Parameter(K)
        self.wt, self.ft0, self.ct = cpx((T * K, M)), cp.Parameter(T), cp.Parameter((T, nu))
        self.qs = cpx((R, M)) if caps and R else None
        self.cq = cp.Parameter((R, nu)) if caps and R else None
        self.margin = cp.Parameter(nonneg=True, value=0.0)
        lin_u = cp.real(cp.sum(cp.multiply(self.wu, self.bv), axis=1))
        leak = cp.sum(cp.square(cp.abs(cp.multiply(1.0 - np.eye(K), self.hc @ self.bv.T))),
                      axis=1)
        ru = cp.log(1.0 + lin_u - leak - self.cuc @ self.xa - self.kc) - t
        sel_t = np.kron(np.ones((T, 1)), np.eye(K))
        floors = np.kron(np.eye(T), np.ones((1, K))) @ cp.real(
            cp.sum(cp.multiply(self.wt, sel_t @ self.bv), axis=1))
        cons = [cp.reshape(self._T @ self.xa, (n2, n2), order="C") >> 0,
                cp.sum(cp.square(cp.abs(self.bv))) + 0.5 * cp.sum(self.xa[diag])
                <= 1.0 - self.margin,
                floors + self.ft0 + self.ct @ self.xa >= 1.0 + self.margin]
        if self.qs is not None:
            cons.append(cp.sum(cp.square(cp.abs(self.qs @ self.bv.T)), axis=1)
                        + self.cq @ self.xa <= 1.0 - self.margin)
        cons += self._eavesdroppers(t) if R else [t == 0.0]
        if objective == "sum":
            self.problem = cp.Problem(cp.Maximize(cp.sum(ru)), cons)
        else:
            tau = cp.Variable()
            self.problem = cp.Problem(cp.Maximize(tau), [*cons, ru >= tau])
        if not self.problem.is_dpp():  # pragma: no cover - guarded by a test
            raise RuntimeError("K-user beam subproblem is not DPP")

    def _eavesdroppers(self, t: cp.Variable) -> list[cp.Constraint]:
        """``log L_i >= S_i / S_i^l + ke_i - t_k`` for row i = r K + k (row r, stream k)."""
        K, M, _, R, _, cancels, _ = self.shape
        nu = self.xa.shape[0]
        sel = np.kron(np.ones((R, 1)), np.eye(K))                       # (R K, K)
        xa_rows = np.ones((R * K, 1)) @ cp.reshape(self.xa, (1, nu), order="C")
        self.hs = cp.Parameter((R * K, M), complex=True)
        self.ces, self.ce = cp.Parameter((R * K, nu)), cp.Parameter((R * K, nu))
        self.ke, self.le0 = cp.Parameter(R * K), cp.Parameter(R * K)
        mask = sel if cancels else np.ones((R * K, K))
        s = (cp.sum(cp.square(cp.abs(cp.multiply(mask, self.hs @ self.bv.T))), axis=1)
             + cp.sum(cp.multiply(self.ces, xa_rows), axis=1))
        low = self.le0 + cp.sum(cp.multiply(self.ce, xa_rows), axis=1)
        if not cancels:
            self.we = cp.Parameter((R * K, M), complex=True)
            others = np.kron(np.eye(R), np.ones((K, K)) - np.eye(K))
            low = low + others @ cp.real(cp.sum(cp.multiply(self.we, sel @ self.bv), axis=1))
        return [cp.log(low) >= s + self.ke - sel @ t]

    def linearize(self, inp: SlotInputs, b: np.ndarray, A: np.ndarray) -> None:
        """Load the functionals of ``inp`` and the bounds at (b (K, M), A_s (M, M))."""
        P, (K, M, T, R) = inp.p_max_w, inp.shape
        rp = np.sqrt(P)
        g = inp.h_u.conj() @ b.T                                        # (K, K): h_k^H b_j
        cu = sdr._coeffs(P * _outer(inp.h_u))
        au = np.real(np.einsum("km,mn,kn->k", inp.h_u.conj(), A, inp.h_u))
        own = np.diag(g)
        inter = np.sum(np.abs(g) ** 2, axis=1) - np.abs(own) ** 2 + au + 1.0
        c = np.abs(own) ** 2 / inter**2
        self.wu.value = 2.0 * rp * (own.conj() / inter)[:, None] * inp.h_u.conj()
        self.hc.value = rp * np.sqrt(c)[:, None] * inp.h_u.conj()
        self.cuc.value, self.kc.value = c[:, None] * cu, c
        f = (inp.phi_t.conj() @ b.T) / np.sqrt(inp.floor_w)[:, None]    # (T, K)
        scaled_t = rp * inp.phi_t.conj() / np.sqrt(inp.floor_w)[:, None]
        self.wt.value = (2.0 * f.conj()[:, :, None] * scaled_t[:, None, :]).reshape(T * K, M)
        self.ft0.value = -np.sum(np.abs(f) ** 2, axis=1)
        self.ct.value = sdr._coeffs(P * _outer(inp.phi_t) / inp.floor_w[:, None, None])
        if self.qs is not None:
            self.qs.value = rp * inp.phi_e.conj() / np.sqrt(inp.cap_w)[:, None]
            self.cq.value = sdr._coeffs(P * _outer(inp.phi_e) / inp.cap_w[:, None, None])
        if R:
            self._linearize_rows(inp, b, A)

    def _linearize_rows(self, inp: SlotInputs, b: np.ndarray, A: np.ndarray) -> None:
        P, (K, M, _, R) = inp.p_max_w, inp.shape
        ge = inp.h_e.conj() @ b.T                                       # (R, K): h_r^H b_j
        ae = np.real(np.einsum("rm,mn,rn->r", inp.h_e.conj(), A, inp.h_e))
        q = np.abs(ge) ** 2
        signal = (q if inp.cancels_streams else np.sum(q, axis=1, keepdims=True)) + ae[:, None]
        s = np.broadcast_to(signal + 1.0, q.shape).reshape(-1)          # S^l (R K,)
        ce = np.repeat(sdr._coeffs(P * _outer(inp.h_e)), K, axis=0)
        self.hs.value = np.repeat(np.sqrt(P) * inp.h_e.conj(), K, axis=0) / np.sqrt(s)[:, None]
        self.ces.value, self.ce.value = ce / s[:, None], ce
        self.ke.value = np.log(s) - 1.0 + 1.0 / s
        if inp.cancels_streams:
            self.le0.value = np.ones(R * K)
            return
        others = np.sum(q, axis=1, keepdims=True) - q                   # (R, K)
        self.le0.value = (1.0 - others).reshape(-1)
        self.we.value = (2.0 * np.sqrt(P) * ge.conj()[:, :, None]
                         * inp.h_e.conj()[:, None, :]).reshape(R * K, M)

    def solve(self, solver: str) -> tuple[np.ndarray, np.ndarray] | None:
        """The loaded subproblem down `nlp_isac.backends.conic.attempts`: (b (K, M),
        A_s (M, M)) in sqrt(W) and W, or None; P_max is the last linearized slot's."""
        defaults = conic.SOLVER_DEFAULTS[solver]

        def run(name: str, options: dict, tightening: float) -> tuple:
            self.margin.value = tightening
            out = conic.solve(self.problem, name, options)
            return out.status, self._solution() if out.solved else None

        return conic.first_solved(
            conic.attempts(solver, conic.users_sdp_options(solver), defaults["margin"]), run)[2]

    def _solution(self) -> tuple[np.ndarray, np.ndarray]:
        M = self.shape[1]
        Y = (self.xa.value @ self._T.T).reshape(1, 2 * M, 2 * M)
        return self.bv.value, project_psd(sdr.from_embedding(Y, M))[0]


def _outer(v: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...j->...ij", v, v.conj())


@functools.lru_cache(maxsize=32)
def beam_problem(users: int, antennas: int, targets: int, rows: int, caps: bool,
                 cancels: bool, objective: str) -> BeamProblem:
    """The cached `BeamProblem` of one shape (K, M, T, R, caps, cancels, objective)."""
    return BeamProblem(users, antennas, targets, rows, caps, cancels, objective)


def refine_beams(inp: SlotInputs, b: np.ndarray, A: np.ndarray,
                 options: MultiuserOptions | None = None) -> MultiuserDesign:
    """SCA on the beams from (b (K, M), A_s (M, M)): the best verified design met (the start
    included), with ``stats['refine_history']`` (objective after each step, bps/Hz)."""
    opts = options if options is not None else MultiuserOptions()
    prob = beam_problem(*inp.shape, inp.caps, inp.cancels_streams, inp.objective)
    best = current = design(inp, b, A)
    history: list[float] = []
    P = inp.p_max_w
    for _ in range(int(opts.max_iterations)):
        prob.linearize(inp, current.b, current.A_s)
        sol = prob.solve(opts.solver)
        if sol is None:
            break
        step = design(inp, *scale_design(inp, sol[0] * np.sqrt(P), sol[1] * P))
        history.append(step.value)
        if not step.feasible:
            break
        done = abs(step.value - current.value) <= float(opts.tolerance) * max(1.0,
                                                                             abs(step.value))
        current = step
        if step.value > best.value:
            best = step
        if done:
            break
    best.stats = {"refine_history": history, "refine_iterations": len(history),
                  "refined_value": best.value}
    return best
