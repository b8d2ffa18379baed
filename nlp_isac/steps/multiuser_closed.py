"""K-user baselines at one slot: per-user MRT and zero forcing.

* `mrt_design`: ``b_k = sqrt(P_max / K) h_k / ||h_k||`` (the power split equally), all scaled
  by one factor into the caps; where the floors are missed, the sensing repair of
  `nlp_isac.steps.closed_forms.mrt_design` (sensing beams out of the eavesdroppers' span,
  then out of the saturated caps' span, then the direction of most target gain per share of
  the caps; its closed form for one target, its linear program for several) on the users'
  composite beampattern. For K = 1 it is `closed_forms.mrt_design` with the caps at the rows.
* `zf_design`: ``b_k`` along the projection of h_k on the orthogonal complement of the other
  users' channels, and of the eavesdropper rows' span where it fits (K + rank <= M); powers
  by water-filling over the users' gains |h_k^H u_k|^2 (noise 1, budget P_max); then the
  beams are scaled by the largest common factor s <= 1 for which some A_s meets the floors,
  caps and power (an SDP), and A_s is the one leaking least into the users (a second SDP).

Inputs: `nlp_isac.steps.multiuser.SlotInputs`; outputs: `MultiuserDesign`. K > M with zero
forcing raises ValueError naming ``user_m``.
"""

from __future__ import annotations

import functools

import cvxpy as cp
import numpy as np

from nlp_isac.backends import conic
from nlp_isac.steps import closed_forms, sdr
from nlp_isac.steps.closed_forms import CAP_MARGIN, SPAN_RTOL
from nlp_isac.steps.multiuser import MultiuserDesign, SlotInputs, design, scale_design
from nlp_isac.steps.rank_one import project_psd

__all__ = ["SensingProblem", "mrt_design", "sensing_problem", "water_filling",
           "zf_directions", "zf_design"]


def _outer(v: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...j->...ij", v, v.conj())


def _cap_shares(inp: SlotInputs, v: np.ndarray) -> np.ndarray:
    """Per eavesdropper j, the largest share of its caps at its rows that the beams v
    (K, M) use together, (J,) (zero without caps)."""
    J = int(np.max(inp.owner)) + 1 if len(inp.owner) else 0
    if not inp.caps or not J:
        return np.zeros(J)
    ratio = np.sum(np.abs(inp.phi_e.conj() @ v.T) ** 2, axis=1) / inp.cap_w
    return np.array([np.max(ratio[inp.owner == j]) for j in range(J)])


def mrt_design(inp: SlotInputs) -> MultiuserDesign:
    """Per-user MRT with the power split equally and the sensing repair (module docstring)."""
    K, M, T, _ = inp.shape
    u = inp.h_u / np.linalg.norm(inp.h_u, axis=1, keepdims=True)
    b = np.sqrt(inp.p_max_w / K) * u
    if inp.caps and len(inp.cap_w):
        gain = np.sum(np.abs(inp.phi_e.conj() @ b.T) ** 2, axis=1)
        b = b * np.sqrt(min(1.0, float(np.min(inp.cap_w * (1.0 - CAP_MARGIN)
                                               / np.maximum(gain, 1e-300)))))
    A = np.zeros((M, M), complex)
    need = inp.floor_w * (1.0 + CAP_MARGIN)
    a_gain = np.sum(np.abs(inp.phi_t.conj() @ b.T) ** 2, axis=1)        # (T,)
    if M < 2 or np.all(a_gain >= need):
        return design(inp, b, A)
    q = float(np.sum(np.abs(b) ** 2))
    alpha = _cap_shares(inp, b) / q                                     # per watt (J,)
    saturated = alpha * q >= (1.0 - CAP_MARGIN) * (1.0 - 1e-6)
    for avoid in (np.ones_like(saturated), saturated, None):
        w = _sensing_directions(inp, avoid)
        if w is None:
            continue
        c = np.abs(inp.phi_t.conj() @ w.T) ** 2                         # (T, T)
        lam = np.stack([_cap_shares(inp, w[t][None]) for t in range(T)], axis=1)
        sol = _repair(q, a_gain / q, c, need, alpha, lam, inp.p_max_w * (1.0 - CAP_MARGIN))
        if sol is not None:
            b = b * np.sqrt(sol[0] / q)
            return design(inp, b, np.einsum("l,li,lj->ij", sol[1], w, w.conj()))
    out = design(inp, b, A)
    out.feasible = False
    return out


def _sensing_directions(inp: SlotInputs, avoid: np.ndarray | None) -> np.ndarray | None:
    """Unit sensing directions per target (T, M): the part of its steering vector orthogonal
    to the rows of the eavesdroppers ``avoid`` (J,) bool, or (None) the most target gain per
    share of the caps; None when one vanishes."""
    M = inp.shape[1]
    if avoid is None:
        G = np.einsum("r,ri,rj->ij", 1.0 / inp.cap_w, inp.phi_e, inp.phi_e.conj())
        G = G + np.eye(M) / inp.p_max_w
        w = np.linalg.solve(G, inp.phi_t.T).T
    else:
        w = inp.phi_t.copy()
        rows = avoid[inp.owner] if len(inp.owner) else np.zeros(0, bool)
        if np.any(rows):
            U, s, _ = np.linalg.svd(inp.phi_e[rows].T, full_matrices=False)
            U = U[:, s > SPAN_RTOL * s[0]]
            w = w - (w @ U.conj()) @ U.T
    norm = np.linalg.norm(w, axis=1)
    if np.any(norm <= 1e-9 * np.sqrt(M)):
        return None
    return w / norm[:, None]


def _repair(q: float, a: np.ndarray, c: np.ndarray, need: np.ndarray, alpha: np.ndarray,
            lam: np.ndarray, budget: float) -> tuple[float, np.ndarray] | None:
    """(MRT power q', sensing powers p (T,)) of `closed_forms.mrt_design`'s repair at one
    slot (its closed form for one target, its linear program for several), or None."""
    if len(need) > 1:
        return closed_forms._repair_lp(q, a, c, need, alpha, lam, budget)
    qn, p, ok = closed_forms._repair_one_target(
        np.array([q]), a, c[0], need, alpha[:, None], lam[:, 0][:, None], budget)
    return (float(qn[0]), p) if ok[0] else None


def zf_directions(inp: SlotInputs) -> tuple[np.ndarray, bool]:
    """Unit zero-forcing directions u (K, M) and whether they also null the eavesdropper
    rows (when K + rank of the rows' channels <= M).

    Raises ValueError naming ``user_m`` when K > M, or when a user's channel lies in the
    span of the others' (e.g. two users at the same distance from the UAV).
    """
    K, M = inp.shape[:2]
    if K > M:
        raise ValueError(f"user_m: zf needs at most as many users as antennas, got K = {K} "
                         f"users for M = {M}")
    rank_e = 0
    if len(inp.h_e):
        s = np.linalg.svd(inp.h_e, compute_uv=False)
        rank_e = int(np.sum(s > SPAN_RTOL * s[0]))
    nulls_e = rank_e > 0 and K + rank_e <= M
    u = np.zeros((K, M), complex)
    for k in range(K):
        rows = [inp.h_u[j] for j in range(K) if j != k] + (list(inp.h_e) if nulls_e else [])
        v = inp.h_u[k].copy()
        if rows:
            U, s, _ = np.linalg.svd(np.array(rows).T, full_matrices=False)
            U = U[:, s > SPAN_RTOL * s[0]]
            v = v - U @ (U.conj().T @ v)
        norm = np.linalg.norm(v)
        if norm <= 1e-9 * np.linalg.norm(inp.h_u[k]):
            raise ValueError(f"user_m: user {k + 1}'s channel lies in the span of the other "
                             "users' (zero forcing has no direction for it)")
        u[k] = v / norm
    return u, nulls_e


def water_filling(gains: np.ndarray, budget: float) -> np.ndarray:
    """Powers p_k = (mu - 1/g_k)^+ with sum p_k = budget (noise 1), (K,) W."""
    g = np.asarray(gains, dtype=float)
    order = np.argsort(-g)
    inv = 1.0 / np.maximum(g[order], 1e-300)
    p = np.zeros_like(g)
    for n in range(len(g), 0, -1):  # the n strongest users share the budget
        mu = (budget + np.sum(inv[:n])) / n
        if mu - inv[n - 1] > 0.0:
            p[order[:n]] = mu - inv[:n]
            break
    return p


class SensingProblem:
    """The sensing covariance for beams fixed up to a common scale s in [0, 1], one slot:
    stage ``"scale"`` maximizes s, stage ``"leak"`` (s fixed) minimizes
    ``sum_k h_k^H A_s h_k``; floors, caps and power in O(1) form, variable A_s / P_max."""

    def __init__(self, users: int, antennas: int, targets: int, rows: int) -> None:
        K, M, T, R = users, antennas, targets, rows
        n2 = 2 * M
        nu = n2 * (n2 + 1) // 2
        self.shape = (K, M, T, R)
        self._T = sdr._unvec_matrix(M)
        diag = np.flatnonzero(sdr._triu(M)[0] == sdr._triu(M)[1])
        self.xa, self.s = cp.Variable(nu), cp.Variable()
        self.ct, self.bt = cp.Parameter((T, nu)), cp.Parameter(T, nonneg=True)
        self.cq, self.be = cp.Parameter((R, nu)), cp.Parameter(R, nonneg=True)
        self.pb, self.cu = cp.Parameter(nonneg=True), cp.Parameter(nu)
        self.s_fixed = cp.Parameter(nonneg=True)
        self.margin = cp.Parameter(nonneg=True, value=0.0)
        cons = [cp.reshape(self._T @ self.xa, (n2, n2), order="C") >> 0,
                self.s >= 0.0, self.s <= 1.0,
                self.pb * self.s + 0.5 * cp.sum(self.xa[diag]) <= 1.0 - self.margin,
                cp.multiply(self.bt, self.s) + self.ct @ self.xa >= 1.0 + self.margin]
        if R:
            cons.append(cp.multiply(self.be, self.s) + self.cq @ self.xa
                        <= 1.0 - self.margin)
        self.stages = {"scale": cp.Problem(cp.Maximize(self.s), cons),
                       "leak": cp.Problem(cp.Minimize(self.cu @ self.xa),
                                          [*cons, self.s == self.s_fixed])}

    def solve(self, stage: str, solver: str) -> bool:
        """Solve ``stage`` down `nlp_isac.backends.conic.attempts`; whether it solved."""
        defaults = conic.SOLVER_DEFAULTS[solver]

        def run(name: str, options: dict, tightening: float) -> tuple:
            self.margin.value = tightening
            out = conic.solve(self.stages[stage], name, options)
            return out.status, True if out.solved else None

        return conic.first_solved(
            conic.attempts(solver, defaults["solver_options"], defaults["margin"]), run)[2] \
            is not None


@functools.lru_cache(maxsize=32)
def sensing_problem(users: int, antennas: int, targets: int, rows: int) -> SensingProblem:
    """The cached `SensingProblem` of one shape (R = 0: no caps)."""
    return SensingProblem(users, antennas, targets, rows)


def zf_design(inp: SlotInputs, solver: str = "clarabel") -> MultiuserDesign:
    """Zero forcing with water-filled powers and the sensing covariance of the fixed beams
    (module docstring); ``stats``: whether the eavesdroppers were nulled, the scale s."""
    K, M, T, R = inp.shape
    u, nulls_e = zf_directions(inp)
    g = np.abs(np.einsum("km,km->k", inp.h_u.conj(), u)) ** 2
    b = np.sqrt(water_filling(g, inp.p_max_w))[:, None] * u
    P, R_caps = inp.p_max_w, R if inp.caps else 0
    prob = sensing_problem(K, M, T, R_caps)
    prob.ct.value = sdr._coeffs(P * _outer(inp.phi_t) / inp.floor_w[:, None, None])
    prob.bt.value = np.sum(np.abs(inp.phi_t.conj() @ b.T) ** 2, axis=1) / inp.floor_w
    if R_caps:
        prob.cq.value = sdr._coeffs(P * _outer(inp.phi_e) / inp.cap_w[:, None, None])
        prob.be.value = np.sum(np.abs(inp.phi_e.conj() @ b.T) ** 2, axis=1) / inp.cap_w
    prob.pb.value = float(np.sum(np.abs(b) ** 2)) / P
    prob.cu.value = np.sum(sdr._coeffs(P * _outer(inp.h_u)), axis=0)
    if not prob.solve("scale", solver):
        out = design(inp, b, np.zeros((M, M), complex), nulls_eavesdroppers=nulls_e)
        out.feasible = False
        return out
    s = float(np.clip(prob.s.value, 0.0, 1.0))
    xa = prob.xa.value.copy()
    prob.s_fixed.value = s * (1.0 - 1e-7)
    if prob.solve("leak", solver):  # else the scale stage's A_s, at its s
        s, xa = s * (1.0 - 1e-7), prob.xa.value
    Y = (xa @ prob._T.T).reshape(1, 2 * M, 2 * M)
    A = project_psd(sdr.from_embedding(Y, M))[0] * P
    b, A = scale_design(inp, b * np.sqrt(s), A)
    return design(inp, b, A, nulls_eavesdroppers=nulls_e, scale=s)
