"""K-user SDR + SCA at one slot and the rank-one recovery of its covariances.

Variables B_k / P_max (k = 1..K) and A_s / P_max, PSD: real embeddings (2M x 2M, as in
`nlp_isac.steps.sdr`), or for a slot whose vectors are real (`real_slot`) real symmetric
M x M matrices; the problem is built once per shape with Parameters (DPP,
`covariance_problem`), and Clarabel solves its conic program (`CovarianceProblem.conic_data`)
directly, SCS the cvxpy problem. Each SCA subproblem maximizes, in nats, per user
``log(1 + h_k^H E h_k) - tangent[log(1 + I_k)] - t_k`` (E the whole covariance, I_k the
interference) with the epigraph ``t_k >= tangent[log(1 + S_rk)] - log(1 + I_rk)`` over every
eavesdropper row r: the sum over k, or its least (``objective = "min"``), under the floors,
caps and power, all O(1). For K = 1 it is the subproblem of `nlp_isac.steps.sdr`. Each step
of the SCA is stretched (`extrapolated`) while that stays feasible and gains.

Recovery (`lemma_one`, the K-user Lemma 1): ``b_k = B_k h_k / sqrt(h_k^H B_k h_k)`` and every
residual ``B_k - b_k b_k^H`` (PSD, with ``(B_k - b_k b_k^H) h_k = 0``) moved into A_s. The
whole covariance is unchanged, so are the floors, caps and power; user k keeps its signal,
and the interference it sees from stream j is ``h_k^H B_j h_k`` before and after, so every
user's SINR equals its relaxed value; each stream's signal at an eavesdropper can only drop
while its signal plus interference is unchanged (or, cancelling, its interference grows), so
every eavesdropper's SINR can only drop. Hence the recovered design is worth at least the
relaxed value. `randomized` draws seeded Gaussian candidates ``B_k^{1/2} xi_k`` (own signal
matched, scaled into power and caps with A_s fixed, floors checked) when some B_k is not
rank one or the Lemma-1 design fails; `sdr_design` keeps the best verified candidate and
refines it by the SCA on the beams (`nlp_isac.steps.multiuser_beams.refine_beams`).

Inputs: `nlp_isac.steps.multiuser.SlotInputs`; outputs: `MultiuserDesign` (b (K, M) sqrt(W),
A_s (M, M) W, value bps/Hz).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator

import cvxpy as cp
import numpy as np

from nlp_isac.backends import conic
from nlp_isac.core.result import Status
from nlp_isac.steps import multiuser, sdr
from nlp_isac.steps.multiuser import (
    MultiuserDesign,
    MultiuserOptions,
    SlotInputs,
    design,
    evaluated,
    feasible,
    objective_value,
    scale_design,
    user_secrecy,
)
from nlp_isac.steps.multiuser_beams import refine_beams
from nlp_isac.steps.rank_one import project_psd

__all__ = ["CovarianceProblem", "covariance_problem", "extrapolated", "left_estimate",
           "lemma_one", "randomized", "rank_ratios", "real_coeffs", "real_slot", "sdr_design",
           "sdr_sca"]



def _outer(v: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...j->...ij", v, v.conj())


class CovarianceProblem:
    """The K-user SCA subproblem at one slot over (B_k / P, A_s / P), built once per shape.

    ``real``: a slot whose vectors are all real (`real_slot`), over real symmetric B_k, A_s
    (M x M, not their 2M x 2M embeddings): every functional ``v^T X v`` of a complex PSD X
    is that of Re X, PSD with the same trace, so nothing is lost."""

    def __init__(self, users: int, antennas: int, targets: int, rows: int, caps: bool,
                 cancels: bool, objective: str, real: bool = False) -> None:
        K, M, T, R = users, antennas, targets, rows
        n2 = M if real else 2 * M
        nu = n2 * (n2 + 1) // 2
        self.shape = (K, M, T, R, caps, cancels, objective)
        self.real = real
        self._p = 1.0  # P_max of the loaded slot, W
        self._T = sdr.symmetric_unvec(n2) if real else sdr._unvec_matrix(M)
        iu, ju = np.triu_indices(n2)
        diag = np.flatnonzero(iu == ju)
        self.xb, self.xa, t = cp.Variable((K, nu)), cp.Variable(nu), cp.Variable(K)
        self.cu, self.gu, self.ku = cp.Parameter((K, nu)), cp.Parameter((K, nu)), cp.Parameter(K)
        self.ct = cp.Parameter((T, nu))
        self.cq = cp.Parameter((R, nu)) if caps and R else None
        self.margin = cp.Parameter(nonneg=True, value=0.0)
        total = cp.sum(self.xb, axis=0) + self.xa
        ru = (cp.log(self.cu @ total + 1.0) - self.gu @ total
              + cp.sum(cp.multiply(self.gu, self.xb), axis=1) + self.ku - t)

        def psd(x: cp.Expression) -> cp.Constraint:
            return cp.reshape(self._T @ x, (n2, n2), order="C") >> 0

        cons = [psd(self.xb[k]) for k in range(K)] + [psd(self.xa),
                (1.0 if real else 0.5) * cp.sum(total[diag]) <= 1.0 - self.margin,
                self.ct @ total >= 1.0 + self.margin]
        if self.cq is not None:
            cons.append(self.cq @ total <= 1.0 - self.margin)
        cons += self._eavesdroppers(t, total) if R else [t == 0.0]
        if objective == "sum":
            self.problem = cp.Problem(cp.Maximize(cp.sum(ru)), cons)
        else:
            tau = cp.Variable()
            self.problem = cp.Problem(cp.Maximize(tau), [*cons, ru >= tau])
        if not self.problem.is_dpp():  # pragma: no cover - guarded by a test
            raise RuntimeError("K-user covariance subproblem is not DPP")

    def _eavesdroppers(self, t: cp.Variable, total: cp.Expression) -> list[cp.Constraint]:
        """``log(1 + I_rk) >= ke_rk + ge_rk . S_rk - t_k``, row r K + k for row r, stream k."""
        K, _, _, R, _, cancels, _ = self.shape
        nu = self.xa.shape[0]
        sel = np.kron(np.ones((R, 1)), np.eye(K))                       # (R K, K)
        ones = np.ones((R * K, 1))
        self.ce, self.ge = cp.Parameter((R * K, nu)), cp.Parameter((R * K, nu))
        self.ke = cp.Parameter(R * K)
        xa_rows, own = ones @ cp.reshape(self.xa, (1, nu), order="C"), sel @ self.xb
        if cancels:
            inner, signal = xa_rows, own + xa_rows
        else:
            every = ones @ cp.reshape(total, (1, nu), order="C")
            inner, signal = every - own, every
        return [cp.log(cp.sum(cp.multiply(self.ce, inner), axis=1) + 1.0)
                >= self.ke + cp.sum(cp.multiply(self.ge, signal), axis=1) - sel @ t]

    def load(self, inp: SlotInputs) -> None:
        """The channel, floor and cap functionals of ``inp`` (noise-normalized, / P_max)."""
        P, K, R = inp.p_max_w, inp.shape[0], inp.shape[3]
        if (K, *inp.shape[1:], inp.caps, inp.cancels_streams, inp.objective) != self.shape:
            raise ValueError(f"slot of shape {inp.shape} into a {self.shape} problem")
        if real_slot(inp) != self.real:
            raise ValueError(f"a {'real' if real_slot(inp) else 'complex'} slot into a "
                             f"{'real' if self.real else 'complex'} problem")
        coeffs = real_coeffs if self.real else sdr._coeffs
        self._p = P
        conic.set_value(self.cu, coeffs(P * _outer(inp.h_u)))
        conic.set_value(self.ct, coeffs(P * _outer(inp.phi_t) / inp.floor_w[:, None, None]))
        if self.cq is not None:
            conic.set_value(self.cq, coeffs(P * _outer(inp.phi_e) / inp.cap_w[:, None, None]))
        if R:
            conic.set_value(self.ce, np.repeat(coeffs(P * _outer(inp.h_e)), K, axis=0))

    def linearize(self, inp: SlotInputs, B: np.ndarray, A: np.ndarray) -> None:
        """The tangents at the point (B (K, M, M), A_s (M, M)), watts."""
        qu = np.real(np.einsum("km,jmn,kn->kj", inp.h_u.conj(), B, inp.h_u))
        au = np.real(np.einsum("km,mn,kn->k", inp.h_u.conj(), A, inp.h_u))
        inter = np.sum(qu, axis=1) - np.diag(qu) + au
        conic.set_value(self.gu, self.cu.value / (1.0 + inter)[:, None])
        conic.set_value(self.ku, inter / (1.0 + inter) - np.log1p(inter))
        if not inp.shape[3]:
            return
        qe = np.real(np.einsum("rm,kmn,rn->rk", inp.h_e.conj(), B, inp.h_e))
        ae = np.real(np.einsum("rm,mn,rn->r", inp.h_e.conj(), A, inp.h_e))
        s = (qe if inp.cancels_streams else np.sum(qe, axis=1, keepdims=True)) + ae[:, None]
        s = np.broadcast_to(s, qe.shape).reshape(-1)                    # row r K + k
        conic.set_value(self.ge, self.ce.value / (1.0 + s)[:, None])
        conic.set_value(self.ke, np.log1p(s) - s / (1.0 + s))

    def conic_data(self, margin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                  list[tuple[str, int]]]:
        """The loaded subproblem at tightening ``margin`` as one conic program (q (1, n),
        A (1, m, n), b (1, m), cones) of `nlp_isac.backends.conic.clarabel_batch`, the same
        program as `problem`.

        x: the K + 1 triangles (B_k, then A_s) in Clarabel's order
        (`nlp_isac.steps.sdr.svec_order`), t (K,)
        when there are eavesdropper rows, the users' log epigraphs tau_u (K,), and tau for
        the ``"min"`` objective. Rows: the power, floors, caps (and for ``"min"`` the users'
        ``ru_k >= tau``), non-negative; one exponential cone per user and per eavesdropper
        row and stream; the K + 1 PSD blocks.
        """
        K, M, _, R, _, _, objective = self.shape
        n2 = M if self.real else 2 * M
        order, scale = sdr.svec_order(n2)
        nu = len(order)
        nt = K if R else 0
        i_t, i_u = (K + 1) * nu, (K + 1) * nu + nt
        n = i_u + K + (objective == "min")
        on_diag = np.zeros(nu)
        on_diag[np.flatnonzero(scale == 1.0)] = 1.0 if self.real else 0.5

        def cl(c: np.ndarray) -> np.ndarray:      # coefficients of the svec triangle
            return np.asarray(c, dtype=float)[..., order] / scale

        rows: list[np.ndarray] = []
        rhs: list[float] = []

        def row(blocks: dict[int, np.ndarray] | None = None, total: np.ndarray | None = None,
                aux: dict[int, float] | None = None, b: float = 0.0) -> None:
            a = np.zeros(n)
            if total is not None:
                a[:(K + 1) * nu] = np.tile(total, K + 1)
            for k, c in (blocks or {}).items():
                a[k * nu:(k + 1) * nu] += c
            for i, v in (aux or {}).items():
                a[i] += v
            rows.append(a)
            rhs.append(float(b))

        cu, gu, ku = cl(self.cu.value), cl(self.gu.value), np.asarray(self.ku.value, float)
        row(total=on_diag, b=1.0 - margin)                               # power
        for ct in cl(self.ct.value):                                     # floors
            row(total=-ct, b=-(1.0 + margin))
        for cq in (cl(self.cq.value) if self.cq is not None else ()):    # caps
            row(total=cq, b=1.0 - margin)
        # ru_k = tau_u_k - gu_k . total + gu_k . B_k + ku_k - t_k
        q = np.zeros(n)
        for k in range(K):
            ru = np.zeros(n)
            ru[:(K + 1) * nu] = np.tile(-gu[k], K + 1)
            ru[k * nu:(k + 1) * nu] += gu[k]
            ru[i_u + k] = 1.0
            if R:
                ru[i_t + k] = -1.0
            if objective == "sum":
                q -= ru
            else:                                                        # tau - ru_k <= ku_k
                rows.append(-ru)
                rows[-1][n - 1] = 1.0
                rhs.append(float(ku[k]))
        if objective == "min":
            q[n - 1] = -1.0
        n_lin = len(rows)
        for k in range(K):             # (tau_u_k, 1, 1 + cu_k . total) in K_exp
            row(aux={i_u + k: -1.0}), row(b=1.0), row(total=-cu[k], b=1.0)
        if R:
            self._eavesdropper_rows(row, cl, i_t)
        n_exp = (len(rows) - n_lin) // 3
        psd = np.zeros(((K + 1) * nu, n))
        psd[np.arange((K + 1) * nu), np.arange((K + 1) * nu)] = -1.0
        A = np.vstack([np.stack(rows), psd])
        b = np.concatenate([rhs, np.zeros((K + 1) * nu)])
        cones = [("nonneg", n_lin)] + [("exp", 1)] * n_exp + [("psd", n2)] * (K + 1)
        return q[None], A[None], b[None], cones

    def _eavesdropper_rows(self, row: Callable[..., None],
                           cl: Callable[[np.ndarray], np.ndarray], i_t: int) -> None:
        """`conic_data`'s exponential cones ``(ke_i + ge_i . S_i - t_k, 1, 1 + ce_i . I_i)``,
        row i = r K + k (t_k at column ``i_t + k``)."""
        K, cancels = self.shape[0], self.shape[5]
        ce, ge = cl(self.ce.value), cl(self.ge.value)
        ke = np.asarray(self.ke.value, float)
        for i in range(len(ke)):
            k = i % K
            if cancels:            # S = B_k + A_s, I = A_s
                row(blocks={k: -ge[i], K: -ge[i]}, aux={i_t + k: 1.0}, b=ke[i])
                row(b=1.0), row(blocks={K: -ce[i]}, b=1.0)
            else:                  # S = total, I = total - B_k
                row(total=-ge[i], aux={i_t + k: 1.0}, b=ke[i])
                row(b=1.0), row(total=-ce[i], blocks={k: ce[i]}, b=1.0)

    def solve(self, solver: str) -> tuple[np.ndarray | None, np.ndarray | None, str]:
        """Down `nlp_isac.backends.conic.attempts`: (B (K, M, M), A_s (M, M)) in watts of
        the loaded subproblem, or None, and what solved it (or the last status). Clarabel
        solves the program of `conic_data` itself (no compilation); SCS the cvxpy
        `problem`."""
        defaults = conic.SOLVER_DEFAULTS[solver]
        K = self.shape[0]

        def run(name: str, options: dict, tightening: float) -> tuple:
            if name == "clarabel":
                statuses, x, _ = conic.clarabel_batch(*self.conic_data(tightening), options)
                if statuses[0] not in (Status.CONVERGED, Status.ACCEPTABLE):
                    return statuses[0], None
                order, scale = sdr.svec_order(M if self.real else 2 * M)
                nu = len(order)
                tri = np.empty((K + 1, nu))
                tri[:, order] = x[0, :(K + 1) * nu].reshape(K + 1, nu) / scale
                return statuses[0], self._solution(tri[:K], tri[K])
            self.margin.value = tightening
            out = conic.solve(self.problem, name, options)
            return out.status, (self._solution(self.xb.value, self.xa.value) if out.solved
                                else None)

        M = self.shape[1]
        how, failed, sol = conic.first_solved(
            conic.attempts(solver, conic.users_sdp_options(solver), defaults["margin"]), run)
        if sol is None:
            return None, None, str(getattr(failed, "value", failed))
        return sol[0], sol[1], str(how)

    def _solution(self, xb: np.ndarray, xa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(B (K, M, M), A_s (M, M)) W of the triangles xb (K, nu), xa (nu,) (row-major)."""
        K, M = self.shape[:2]
        n2 = M if self.real else 2 * M
        iu, ju = np.triu_indices(n2)
        Y = np.zeros((K + 1, n2, n2))
        Y[:, iu, ju] = Y[:, ju, iu] = np.vstack([xb, xa[None]])     # symmetric, unpacked
        X = Y.astype(complex) if self.real else sdr.from_embedding(Y, M)
        X = project_psd(X) * self._p
        return X[:K], X[K]


@functools.lru_cache(maxsize=32)
def covariance_problem(users: int, antennas: int, targets: int, rows: int, caps: bool,
                       cancels: bool, objective: str, real: bool = False) -> CovarianceProblem:
    """The cached `CovarianceProblem` of one shape (K, M, T, R, caps, cancels, objective,
    real)."""
    return CovarianceProblem(users, antennas, targets, rows, caps, cancels, objective, real)


def real_slot(inp: SlotInputs) -> bool:
    """Whether every vector of the slot (channels, steering vectors) is real (a real dtype):
    `CovarianceProblem` then solves over real symmetric covariances."""
    return all(np.isrealobj(v) for v in (inp.h_u, inp.h_e, inp.phi_t, inp.phi_e))


def real_coeffs(H: np.ndarray) -> np.ndarray:
    """Row i: c with ``c @ x = tr(H_i X)`` for real symmetric H (..., n, n) and X, x the
    row-major upper triangle of X (an off-diagonal entry stands for two)."""
    iu, ju = np.triu_indices(H.shape[-1])
    return np.real(H[..., iu, ju]) * np.where(iu == ju, 1.0, 2.0)


def _relaxed(inp: SlotInputs, B: np.ndarray, A: np.ndarray) -> float:
    """The objective of the relaxed design (B_k as covariances), bps/Hz."""
    return objective_value(inp, user_secrecy(inp, B, A))


def sdr_sca(inp: SlotInputs, options: MultiuserOptions | None = None,
            init: tuple[np.ndarray, np.ndarray] | None = None
            ) -> tuple[np.ndarray | None, np.ndarray | None, dict]:
    """SCA over the relaxation at one slot: (B (K, M, M) W, A_s (M, M) W, stats), the best
    relaxed iterate (None when no subproblem was solved).

    ``init`` (B, A_s) starts it when it meets the floors, caps and power; otherwise the first
    subproblem is linearized at zero (its solution is feasible: the constraints are exact).
    Stops when the relaxed objective changes less than ``tolerance`` (relative) in a step,
    the first step's change counted from ``init``'s value, and what is left to gain, as the
    last two steps extrapolate it (`left_estimate`), is below it too: the relaxation's SCA
    creeps where the objective is flat but rising (a step of 4e-4 bps/Hz, then 5e-4, ...
    for twenty steps at a slot of the K = 4, M = 8 case of scripts/bench_users.py), and a
    step below the tolerance there is not the end of the climb.
    """
    opts = options if options is not None else MultiuserOptions()
    K, M = inp.shape[:2]
    prob = covariance_problem(*inp.shape, inp.caps, inp.cancels_streams, inp.objective,
                              real_slot(inp))
    prob.load(inp)
    B, A = np.zeros((K, M, M), complex), np.zeros((M, M), complex)
    f_prev = -np.inf
    if init is not None and feasible(inp, *init):
        B, A = np.asarray(init[0], complex), np.asarray(init[1], complex)
        f_prev = _relaxed(inp, B, A)   # a first step that changes it less stops the SCA
    best: tuple[float, np.ndarray, np.ndarray] | None = None
    history: list[float] = []
    how = "not run"
    margin = float(conic.SOLVER_DEFAULTS[opts.solver]["margin"])
    stretched = 0
    last = np.inf          # the previous step's change (none yet)
    for _ in range(int(opts.max_iterations)):
        prob.linearize(inp, B, A)
        Bn, An, how = prob.solve(opts.solver)
        if Bn is None:
            break
        f, B, A, factor = extrapolated(inp, (B, A), (Bn, An), opts.extrapolate, margin)
        stretched += factor > 1.0
        history.append(f)
        if best is None or f > best[0]:
            best = (f, B, A)
        tol = float(opts.tolerance) * max(1.0, abs(f))
        step = abs(f - f_prev)
        if step <= tol and left_estimate(step, last) <= tol:
            break
        last, f_prev = step, f
    stats = {"relaxed_history": history, "sdr_iterations": len(history), "sdr_solve": how,
             "extrapolated_steps": stretched}
    if best is None:
        return None, None, stats
    return best[1], best[2], {**stats, "relaxed_value": best[0]}


def left_estimate(step: float, previous: float) -> float:
    """What a linearly converging sequence has left to gain after a step of ``step``
    following one of ``previous``: ``step q / (1 - q)`` with ``q = step / previous`` (the
    geometric tail), infinite when the steps do not shrink, 0 when there is no previous
    step (``previous`` infinite: the first step, or one from ``init``)."""
    if not np.isfinite(previous):
        return 0.0
    q = step / max(previous, 1e-300)
    return np.inf if q >= 1.0 else step * q / (1.0 - q)


def extrapolated(inp: SlotInputs, point: tuple[np.ndarray, np.ndarray],
                 solved: tuple[np.ndarray, np.ndarray], limit: float, margin: float
                 ) -> tuple[float, np.ndarray, np.ndarray, float]:
    """The SCA step from ``point`` to the subproblem's solution ``solved`` (each (B (K, M, M),
    A_s (M, M)), W), stretched: (relaxed value, B, A_s, factor) of the best of the solution
    and the points ``point + a (solved - point)``, a = 2, 4, ... <= ``limit``, each made PSD
    (`project_psd`) and scaled by one factor into ``1 - margin`` of the power; a stretched
    point counts only when it meets the floors, caps and power exactly (relative tolerance
    0) and is worth more than the one before it, and the first that is not ends the search.

    The surrogate's optimum moves little per step where the objective is flat but rising
    (at the K = 4, M = 8 case of scripts/bench_users.py, sensing power moved into A_s by
    about 3e-4 W a step, still rising at the 30-step limit); stretching takes many such
    steps in one. The value never falls below the solution's, every point is feasible, and
    the next linearization is at the returned point, so the SCA stays monotone. ``limit``
    <= 1: the solution itself."""
    B0, A0 = point
    B1, A1 = solved
    best = (_relaxed(inp, B1, A1), B1, A1, 1.0)
    a = 2.0
    while a <= limit:
        Bt = project_psd(B0 + a * (B1 - B0))
        At = project_psd((A0 + a * (A1 - A0))[None])[0]
        power = float(np.real(np.trace(Bt, axis1=1, axis2=2)).sum() + np.real(np.trace(At)))
        s = min(1.0, inp.p_max_w * (1.0 - margin) / max(power, 1e-300))
        Bt, At = Bt * s, At * s
        secrecy, ok = evaluated(inp, Bt, At, rtol=0.0)
        if not ok:
            break
        f = objective_value(inp, secrecy)
        if not f > best[0]:
            break
        best = (f, Bt, At, a)
        a *= 2.0
    return best


def rank_ratios(B: np.ndarray, zero_w: float = 1e-300) -> np.ndarray:
    """Per user, the second largest eigenvalue of B_k over its largest, (K,); 0 for a B_k
    whose largest eigenvalue is at most ``zero_w`` watts (numerically zero: the user is not
    served, and the zero beam recovers it)."""
    w = np.linalg.eigvalsh(0.5 * (B + np.conj(np.swapaxes(B, 1, 2))))
    top = w[:, -1]
    second = w[:, -2] if B.shape[1] > 1 else np.zeros(len(B))
    return np.where(top > zero_w, np.maximum(second, 0.0) / np.maximum(top, 1e-300), 0.0)


def lemma_one(inp: SlotInputs, B: np.ndarray, A: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """The K-user Lemma 1 (module docstring): b (K, M) and A_s (M, M) with
    ``sum_k b_k b_k^H + A_s = sum_k B_k + A``; for K = 1 `nlp_isac.steps.rank_one`."""
    K, M = inp.shape[:2]
    b = np.zeros((K, M), complex)
    for k in range(K):
        h = inp.h_u[k]
        Bh = B[k] @ h
        g = float(np.real(h.conj() @ Bh))
        scale = max(float(np.real(np.trace(B[k]))), 0.0) * float(np.real(h.conj() @ h))
        if g > 1e-14 * max(scale, 1e-300):
            b[k] = Bh / np.sqrt(g)
    A_bar = A + np.sum(B, axis=0) - np.einsum("ki,kj->ij", b, b.conj())
    return b, project_psd(A_bar[None])[0]


def _scale_into(inp: SlotInputs, b: np.ndarray, A: np.ndarray) -> float:
    """The largest s <= 1 with (sqrt(s) b, A_s) inside the power and the caps (0 if none)."""
    used = float(np.sum(np.abs(b) ** 2))
    room = inp.p_max_w * (1.0 - multiuser.SCALE_MARGIN) - float(np.real(np.trace(A)))
    s = min(1.0, room / max(used, 1e-300))
    if inp.caps and inp.shape[3]:
        beam = np.sum(np.abs(inp.phi_e.conj() @ b.T) ** 2, axis=1)
        sens = np.real(np.einsum("rm,mn,rn->r", inp.phi_e.conj(), A, inp.phi_e))
        s = min(s, float(np.min((inp.cap_w * (1.0 - multiuser.SCALE_MARGIN) - sens)
                                / np.maximum(beam, 1e-300))))
    return max(s, 0.0)


def randomized(inp: SlotInputs, B: np.ndarray, A: np.ndarray, candidates: int, seed: int
               ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Seeded Gaussian candidates (b (K, M), A_s (M, M)): ``b_k = B_k^{1/2} xi_k``, xi_k
    standard complex normal, scaled so that ``|h_k^H b_k|^2 = h_k^H B_k h_k``, then by one
    factor into the power and the caps with A_s kept (the floors are the caller's check)."""
    rng = np.random.default_rng(seed)
    K, M = inp.shape[:2]
    w, V = np.linalg.eigh(0.5 * (B + np.conj(np.swapaxes(B, 1, 2))))
    roots = V * np.sqrt(np.maximum(w, 0.0))[:, None, :]                 # (K, M, M)
    want = np.real(np.einsum("km,kmn,kn->k", inp.h_u.conj(), B, inp.h_u))
    for _ in range(int(candidates)):
        xi = (rng.standard_normal((K, M)) + 1j * rng.standard_normal((K, M))) / np.sqrt(2.0)
        b = np.einsum("kmn,kn->km", roots, xi)
        got = np.abs(np.einsum("km,km->k", inp.h_u.conj(), b)) ** 2
        b *= np.sqrt(np.where(got > 1e-300, want / np.maximum(got, 1e-300), 1.0))[:, None]
        yield b * np.sqrt(_scale_into(inp, b, A)), A


def sdr_design(inp: SlotInputs, options: MultiuserOptions | None = None,
               init: tuple[np.ndarray, np.ndarray] | None = None) -> MultiuserDesign:
    """K-user SDR + SCA (`sdr_sca`), rank-one recovery and the SCA on the beams at one slot.

    Candidates: `lemma_one` first, then, unless every B_k is rank one and the Lemma-1
    design verifies, ``options.candidates`` of `randomized` (seeded by ``options.seed``); the
    best verified one (highest objective, the first on a tie) is
    refined by `nlp_isac.steps.multiuser_beams.refine_beams` when ``options.refine``.
    ``rank_one`` reports whether every B_k was rank one (``options.rank_tol``), a B_k whose
    largest eigenvalue is below ``rank_tol`` P_max counting as zero (that user unserved).
    """
    opts = options if options is not None else MultiuserOptions()
    B, A, stats = sdr_sca(inp, opts, init)
    K, M = inp.shape[:2]
    if B is None:
        out = design(inp, np.zeros((K, M), complex), np.zeros((M, M), complex), **stats)
        out.feasible = False
        return out
    ratios = rank_ratios(B, opts.rank_tol * inp.p_max_w)  # an unserved user's B_k ~ 0
    first = design(inp, *scale_design(inp, *lemma_one(inp, B, A)))
    # every B_k rank one: each Gaussian candidate is the Lemma-1 beam up to a phase per user
    # (the same design but for how the round-off is scaled out, measured <= 1.3e-6 bps/Hz
    # better), so none is drawn unless the Lemma-1 design fails its check
    draws = 0 if first.feasible and np.all(ratios <= opts.rank_tol) else opts.candidates
    found = [first, *(design(inp, b, As) for b, As in randomized(inp, B, A, draws, opts.seed))]
    ok = [i for i, d in enumerate(found) if d.feasible]
    if not ok:
        out = found[0]
        out.stats = {**stats, "rank_ratios": ratios}
        return out
    kept = max(ok, key=lambda i: (found[i].value, -i))
    best = found[kept]
    stats = {**stats, "rank_ratios": ratios, "kept_candidate": kept,
             "lemma_one_value": found[0].value, "recovered_value": best.value}
    if opts.refine:
        refined = refine_beams(inp, best.b, best.A_s, opts)
        stats.update(refined.stats)
        if refined.feasible and refined.value > best.value:
            best = refined
    best.rank_one = bool(np.all(ratios <= opts.rank_tol))
    best.stats = stats
    return best
