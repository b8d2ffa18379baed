"""The certified optimum of the per-position beamforming problem (P2), F*(rho).

For a fixed UAV position rho, (P1) restricted to one slot is the beamforming problem (P2)

    F*(rho) = max  log2( (1 + SINR_u) / max_j max_{d in I_j} (1 + SINR_e,j(d)) )
              over  B = b b^H, A_s >= 0
              s.t. (13c) Phi_t,i^H (B + A_s) Phi_t,i >= Gamma_t,i d_t,i^2   (every target i),
                   (13d) Phi(d)^H (B + A_s) Phi(d) <= Gamma_e,j d^2   (every eavesdropper j,
                         every d in I_j; with sensing security),
                   (13e) tr(B + A_s) <= P_max,

with ``SINR_o = h_o^H B h_o / (h_o^H A_s h_o + 1)`` (noise-normalized channels). For the
vertical ULA an eavesdropper's terms depend on its position only through its distance d, so
its error disk enters through the distance interval ``I_j = [d_min, d_max]``
(`nlp_isac.model.uncertainty`); an exactly known eavesdropper has ``I_j = {d_hat}``. The value is
never negative: the secrecy rate's ``[.]^+`` is met by ``B = 0`` whenever (P2) is feasible.

`PositionData` holds finitely many eavesdropper rows (the estimated distance of a known
eavesdropper, sampled distances of a disk): a relaxation, so every upper value bounds F*.
`certified_optimum` brackets F* by a t-search over SDPs ``f(t)`` (Charnes-Cooper, B relaxed
to PSD and made rank one by Lemma 1, `nlp_isac.steps.rank_one`), solved in the steering
subspace by the batched interior-point method of `nlp_isac.methods.globalopt.ipm`, whose upper
values are rigorous dual bounds. The proofs: ``docs/design/proofs.md``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from nlp_isac.core.constants import FEAS_MARGIN, GLOBAL_DISK_SAMPLES
from nlp_isac.core.scenario import Scenario
from nlp_isac.methods.globalopt import ipm
from nlp_isac.model import kernels, nodes, secrecy, subspace
from nlp_isac.steps.rank_one import project_psd, rank_one_recovery

__all__ = [
    "SDP_SLACK",
    "PositionData",
    "PositionOptimum",
    "certified_optimum",
    "max_target_ratio",
    "position_data",
    "position_designs",
    "solve_f",
]

#: Below this many unfinished positions a t-search round evaluates 4 points per interval (15
#: below a quarter of it): a round of a small batch costs the same for 1 or 15 points.
SMALL_BATCH = 256
#: Relative slack added to the upper value of every SDP (the conic solver's accuracy).
SDP_SLACK = 1e-10


# --------------------------------------------------------------------------- data
@dataclasses.dataclass(frozen=True)
class PositionData:
    """Reduced, scaled data of (P2) at K positions (every constraint O(1)).

    One *eavesdropper row* per (eavesdropper, distance) pair: the estimated distance of an
    exactly known eavesdropper, or sampled distances of an error disk (a relaxation, module
    docstring). R rows in all; T targets.

    Attributes
    ----------
    u : (K, r) complex, or float
        ``sqrt(P_max) Q^H h_u`` (noise-normalized channel), so that ``SINR`` terms are
        ``u^H X u`` with X in units of P_max. Real data (the cell relaxations of
        `nlp_isac.methods.globalopt.cells`, a phase-aligned pair) gives real SDPs (`f_problem`).
    e : (K, R, r) complex
        ``sqrt(P_max) Q^H h_e`` of every eavesdropper row.
    pt : (K, T, r) complex or None
        ``sqrt(P_max / (Gamma_t d_t^2)) Q^H Phi_t`` per target: (13c) reads
        ``pt^H E pt >= 1``; None in a relaxation without the target floors.
    pe : (K, R, r) complex or None
        ``sqrt(P_max / (Gamma_e d_e^2)) Q^H Phi_e`` per eavesdropper row: (13d) reads
        ``pe^H E pe <= 1``; None without sensing security.
    power : (K,) float
        Power budget in units of P_max (1 for (P2) itself; larger in a cell relaxation).
    basis : (K, M, r) complex or None
        The basis Q, to lift designs back to M antennas (None for relaxations).
    stationary : (K, S, r, r) complex or None
        Equality rows ``<H_s, E> = 0``: a cap stationary at a distance (`position_data`'s
        ``stationary``); None without.
    """

    u: np.ndarray
    e: np.ndarray
    pt: np.ndarray | None
    pe: np.ndarray | None
    power: np.ndarray
    basis: np.ndarray | None = None
    stationary: np.ndarray | None = None

    @property
    def size(self) -> int:
        return int(self.u.shape[0])

    @property
    def rank(self) -> int:
        return int(self.u.shape[1])

    @property
    def rows(self) -> int:
        """Eavesdropper rows R."""
        return int(self.e.shape[1])

    def take(self, idx: np.ndarray) -> PositionData:
        """The data of the positions ``idx``."""
        return PositionData(self.u[idx], self.e[idx], None if self.pt is None else self.pt[idx],
                            None if self.pe is None else self.pe[idx], self.power[idx],
                            None if self.basis is None else self.basis[idx],
                            None if self.stationary is None else self.stationary[idx])

    def t_max(self) -> np.ndarray:
        """Largest reachable ``1 + SINR_e`` of any eavesdropper row per position, (K,)."""
        e2 = np.sum(np.abs(self.e) ** 2, axis=2)
        if self.pe is None:
            return 1.0 + np.max(e2, axis=1) * self.power
        # e and pe of a row are parallel: e^H E e = (|e|^2 / |pe|^2) pe^H E pe <= |e|^2/|pe|^2
        pe2 = np.sum(np.abs(self.pe) ** 2, axis=2)
        return 1.0 + np.max(np.minimum(e2 * self.power[:, None], e2 / pe2), axis=1)


def position_data(sc: Scenario, points: np.ndarray, *, caps: bool,
                  disk_samples: int = GLOBAL_DISK_SAMPLES,
                  extra_rows: tuple[np.ndarray, np.ndarray] | None = None,
                  stationary: np.ndarray | None = None) -> PositionData:
    """`PositionData` of (P2) at the UAV positions ``points`` (K, 2), metres.

    The eavesdropper rows are `nlp_isac.model.nodes.eavesdropper_rows`; ``extra_rows = (d (K, X),
    j (K, X))`` adds X rows per position at the given distances of the given eavesdroppers
    (the exchange step of `nlp_isac.methods.globalopt.method.per_slot_optimum`). The basis spans the
    user's, every target's and every row's steering vector (all of C^M when there are M or
    more).

    ``stationary`` (K, S) distances d adds S equality rows: a scaled cap
    ``c(u) = Phi(u)^H E Phi(u) / (Gamma_e D^2 / u^2)`` (u = D / d; Gamma_e only scales the
    row) has zero derivative at d. Where a floor meets a disk's cap at a distance inside its
    interval (a target's distance with Gamma_t >= Gamma_e: c >= 1 there) every design that
    meets both has ``c <= 1`` around an interior point where ``c = 1``, so ``c' = 0`` there:
    the rows only state that, for the designs in the basis' span (exactly:
    ``<Q^H H Q, X> = <H, Q X Q^H>``). They restrict the relaxed problems that admit designs
    within a tolerance, so the t-search's upper values then bound the restricted problem
    only: `nlp_isac.methods.globalopt.method._edge_designs` uses only its designs, which no longer
    need sampled rows ever closer to that distance.
    """
    points = np.atleast_2d(np.asarray(points, dtype=float))
    K, D, M = len(points), sc.altitude_m, sc.antennas
    nd = nodes.nodes(sc, points, disk_samples)
    d_rows = nd.rows.d.T                                               # (K, R)
    owner = np.broadcast_to(nd.rows.owner, d_rows.shape)
    if extra_rows is not None:
        d_rows = np.concatenate([d_rows, np.asarray(extra_rows[0], float)], axis=1)
        owner = np.concatenate([owner, np.asarray(extra_rows[1], int)], axis=1)
    phi_u = nd.phi[nd.user]                                            # (K, M)
    phi_t = np.swapaxes(nd.phi[nd.targets], 0, 1)                      # (K, T, M)
    phi_e = kernels.steering(d_rows, D, M)                               # (K, R, M)
    vectors = np.concatenate([phi_u[:, None], phi_t, phi_e], axis=1)   # (K, 1 + T + R, M)
    if vectors.shape[1] >= M:
        Q = np.broadcast_to(np.eye(M, dtype=complex), (K, M, M)).copy()
    else:  # span(vectors) is contained in span(Q), always (one place for the basis)
        Q = subspace.orthonormal_basis(np.swapaxes(vectors, 1, 2))

    def red(v: np.ndarray) -> np.ndarray:
        return np.einsum("kmr,k...m->k...r", Q.conj(), v)

    P = sc.p_max_w
    sp_ = math.sqrt(P)
    gamma_t = sc.gamma_t_all
    gamma_e = sc.gamma_e_all[owner]                                    # (K, R)
    d_t = nd.d[nd.targets].T                                           # (K, T)
    pt = red(phi_t) * np.sqrt(P / (gamma_t[None] * d_t**2))[..., None]
    pe = (red(phi_e) * np.sqrt(P / (gamma_e * d_rows**2))[..., None]
          if caps else None)
    u = sp_ * red(nd.h[nd.user])
    e = sp_ * red(nodes.channel_gain(sc, d_rows)[..., None] * phi_e)
    flat = None
    if stationary is not None:
        d_s = np.asarray(stationary, float)                             # (K, S)
        uu = D / d_s
        phi = kernels.steering(d_s, D, M)                                 # (K, S, M)
        dphi = 1j * np.pi * np.arange(M) * phi                          # d Phi / du
        # d/du [u^2 Phi^H E Phi] = <2 u Phi Phi^H + u^2 (Phi' Phi^H + Phi Phi'^H), E>; the
        # constant P / (Gamma D^2) and the row's scale do not matter for "= 0": unit norm
        H = (2.0 * uu[..., None, None] * _outer(phi)
             + uu[..., None, None] ** 2 * (np.einsum("ksi,ksj->ksij", dphi, phi.conj())
                                           + np.einsum("ksi,ksj->ksij", phi, dphi.conj())))
        flat = np.einsum("kma,ksmn,knb->ksab", Q.conj(), H, Q)
        flat = 0.5 * (flat + np.conj(np.swapaxes(flat, -1, -2)))
        flat = flat / np.linalg.norm(flat, axis=(2, 3), keepdims=True)
    return PositionData(u, e, pt, pe, np.ones(K), Q, flat)


def max_target_ratio(data: PositionData) -> np.ndarray:
    """Upper bound of the largest ``min_i pt_i^H E pt_i`` over ``E >= 0``, ``tr E <= power``
    and every cap ``pe_k^H E pe_k <= 1``; (K,). Exact for one target and one cap row.

    The thresholds can be met at a position only if this is at least 1 (and, with one target
    and one row, if and only if). Per pair (target i, cap row k) the largest
    ``pt_i^H E pt_i`` under that one cap and the power is in closed form (below); keeping one
    target and one cap is a relaxation, so the smallest pair value bounds the whole problem.
    With two constraints a rank-one ``E = w w^H`` is optimal; writing
    ``w = x e_1 + y e_perp`` with ``e_1 = pe/|pe|`` and ``c = |e_1^H pt| / |pt|`` gives
    ``|pt|^2 (c x + sqrt(1 - c^2) y)^2``, maximized at ``(x, y) = sqrt(power) (c,
    sqrt(1 - c^2))`` unless the cap forces ``x = 1/|pe|``.
    """
    if data.pt is None:
        return np.full(data.size, np.inf)
    pt2 = np.sum(np.abs(data.pt) ** 2, axis=2)                          # (K, T)
    if data.pe is None:
        return np.min(pt2, axis=1) * data.power
    power = data.power[:, None, None]
    pt2 = pt2[:, :, None]                                                # (K, T, 1)
    pe_n = np.sqrt(np.sum(np.abs(data.pe) ** 2, axis=2))[:, None, :]     # (K, 1, R)
    c = np.abs(np.einsum("kRr,kTr->kTR", data.pe.conj(), data.pt)) / (pe_n * np.sqrt(pt2))
    c = np.clip(c, 0.0, 1.0)
    s = np.sqrt(1.0 - c**2)
    x_free = np.sqrt(power) * c
    x = np.minimum(x_free, 1.0 / pe_n)
    y = np.sqrt(np.maximum(power - x**2, 0.0))
    pair = np.where(x_free * pe_n <= 1.0, pt2 * power, pt2 * (c * x + s * y) ** 2)
    return np.min(pair, axis=(1, 2))


# --------------------------------------------------------------------------- the batched SDP
@dataclasses.dataclass(frozen=True)
class FValues:
    """Outcome of `solve_f` for K (position, t) pairs.

    Attributes
    ----------
    ok : (K,) bool
        Whether the interior-point method converged (the upper value is valid either way).
    f : (K,) float
        Estimate of ``f(t)``: the primal value ``1 + SINR_u`` of the interior-point
        method's point, capped at ``f_upper``. Not a certified lower value: that point meets
        the equality rows only to the method's residual tolerance (``10 tol (1 + |b|)`` =
        2e-8, or 1e-7 (1 + |b|) = 2e-7 for rows that converge after 30 iterations), and its
        value can exceed ``f(t)`` by, to first order, ``y^T Rp`` (measured: 2.2e-7, 1.6e-8
        relative, above the rigorous ``f_upper``). Capped, it exceeds ``f(t)`` by at most
        ``f_upper - f(t)``, the dual point's suboptimality, within the method's gap and
        residual tolerances at convergence (measured 1e-10 to 1.4e-9 relative against SCS
        at eps 1e-10). `certified_optimum` uses it only in its stopping test where no design
        is usable; its lower values are those of designs that meet the constraints.
    f_upper : (K,) float
        Rigorous upper bound of ``f(t)`` from the dual point (`ipm.dual_bound`).
    B, A : (K, r, r) complex
        The SDP's ``B~ / xi`` and ``A~ / xi`` (units of P_max), PSD.
    """

    ok: np.ndarray
    f: np.ndarray
    f_upper: np.ndarray
    B: np.ndarray
    A: np.ndarray
    extension: DualExtension


@dataclasses.dataclass(frozen=True)
class DualExtension:
    """What the dual point of ``f(b)`` proves about ``f(t)`` for ``t < b`` (`extend_left`).

    Attributes
    ----------
    bound : (K,) float
        The rigorous upper bound of ``f(b)`` (`FValues.f_upper`).
    slope : (K, R) float
        ``max(-y_e, 0)``: the eavesdropper rows' multipliers.
    Z_A : (K, r, r) complex
        The dual slack of the ``A~`` block, recomputed from y, shifted to be PSD (the shift
        is already paid for in ``bound``).
    z_xi : (K,) float
        The dual slack of ``xi``, floored at 0 (likewise).
    """

    bound: np.ndarray
    slope: np.ndarray
    Z_A: np.ndarray
    z_xi: np.ndarray

    def take(self, idx: np.ndarray) -> DualExtension:
        return DualExtension(self.bound[idx], self.slope[idx], self.Z_A[idx], self.z_xi[idx])


def extend_left(ext: DualExtension, data: PositionData, t: np.ndarray, b: np.ndarray
                ) -> np.ndarray:
    """Upper bound of ``f(t)`` for ``t <= b`` from the dual point of ``f(b)``, (K,).

    Proof. The dual of ``f(t)`` (in the form of `f_problem`) depends on t only through the
    eavesdropper rows k, whose ``A~`` block is ``(1 - t) e_k e_k^H`` and whose ``xi``
    coefficient is ``1 - t``. Going from b to ``t < b`` adds ``sum_k s_k (e_k e_k^H (+) 1)``
    to the dual slacks of the ``A~`` block and of ``xi``, with ``s_k = -y_k (b - t) >= 0``
    (``y_k <= 0`` is the dual feasibility of the row's slack). That room lets the
    normalization multiplier ``y_0`` rise by any ``delta`` with ``Z_A + S - delta u u^H >= 0``
    and ``z_xi + sum_k s_k - delta >= 0``, ``S = sum_k s_k e_k e_k^H`` (the normalization row
    has ``u u^H`` in the ``A~`` block and 1 at ``xi``, nothing elsewhere), i.e.
    ``delta = min(z_xi + sum_k s_k, 1 / u^H (Z_A + S)^{-1} u)``; the dual objective ``y_0``
    rises by delta, so ``f(t) <= bound - delta``. A ridge ``eps I`` keeps the inverse finite;
    it costs ``eps tr A~ <= eps kappa``, added back. With ``y_k > 0`` (round-off) that row
    adds nothing: ``f(t) <= f(b)`` holds anyway (the feasible sets are nested).
    """
    s = ext.slope * np.maximum(b - t, 0.0)[:, None]                     # (K, R)
    r = data.rank
    eps = 1e-12 * (1.0 + np.real(np.trace(ext.Z_A, axis1=1, axis2=2)))
    Mx = (ext.Z_A + np.einsum("kR,kRij->kij", s, _outer(data.e))
          + eps[:, None, None] * np.eye(r)[None])
    sol = np.linalg.solve(Mx, data.u[:, :, None])[:, :, 0]
    uMu = np.real(np.einsum("ki,ki->k", data.u.conj(), sol))
    with np.errstate(divide="ignore"):
        cone = np.where(uMu > 0.0, 1.0 / uMu, np.inf)
    delta = np.minimum(ext.z_xi + np.sum(s, axis=1), cone)
    delta = np.where(np.isfinite(delta) & (delta > 0.0), delta, 0.0)
    return ext.bound - delta + eps * data.power


def _outer(v: np.ndarray) -> np.ndarray:
    """``v v^H`` over the last axis: (..., r) -> (..., r, r)."""
    return np.einsum("...i,...j->...ij", v, v.conj())


def f_problem(data: PositionData, t: np.ndarray, margin: float = FEAS_MARGIN
              ) -> tuple[ipm.BatchSdp, list[np.ndarray], np.ndarray]:
    """The Charnes-Cooper SDP of ``f(t)`` (``docs/design/proofs.md``) in the form of `ipm.BatchSdp`.

    Blocks ``B~``, ``A~`` (r x r); scalars ``[xi, s_1 .. s_{m-1}]`` (slacks of the
    inequalities). Rows: normalization, one ``1 + SINR_e <= t`` per eavesdropper row, (13e),
    (13c) per target (unless ``pt`` is None) and, with sensing security, (13d) per
    eavesdropper row; each scaled by its threshold; last the ``stationary`` equality rows
    (no slack). Also returns the bounds of the traces and
    scalars over the feasible set that make `ipm.dual_bound` rigorous:
    ``tr B~, tr A~ <= kappa xi <= kappa`` (``xi <= 1`` by the normalization), the slacks by
    the same argument.

    Returns
    -------
    prob, trace_max, x_max
    """
    K, r, R = data.size, data.rank, data.rows
    t = np.asarray(t, dtype=float)
    kappa = data.power
    U, E = _outer(data.u), _outer(data.e)                               # (K,r,r), (K,R,r,r)
    dtype = np.result_type(data.u, data.e, np.float64)         # real data: a real SDP
    eye = np.broadcast_to(np.eye(r, dtype=dtype), (K, 1, r, r))
    zero = np.zeros((K, 1, r, r), dtype)
    e2 = np.sum(np.abs(data.e) ** 2, axis=2)                            # (K, R)
    ones = np.ones((K, 1))
    rows_B = [zero, E, eye]
    rows_A = [U[:, None], (1.0 - t)[:, None, None, None] * E, eye]
    xi_coef = [ones, np.repeat((1.0 - t)[:, None], R, axis=1),
               -(kappa * (1.0 - margin))[:, None]]
    slack_sign = [np.ones(R), np.ones(1)]
    slack_max = [(t - 1.0)[:, None] * (e2 * kappa[:, None] + 1.0), kappa[:, None]]
    if data.pt is not None:
        T = _outer(data.pt)
        n_t = T.shape[1]
        rows_B.append(T)
        rows_A.append(T)
        xi_coef.append(-(1.0 + margin) * np.ones((K, n_t)))
        slack_sign.append(-np.ones(n_t))
        slack_max.append(np.sum(np.abs(data.pt) ** 2, 2) * kappa[:, None])
    if data.pe is not None:
        Pe = _outer(data.pe)
        rows_B.append(Pe)
        rows_A.append(Pe)
        xi_coef.append(-(1.0 - margin) * np.ones((K, R)))
        slack_sign.append(np.ones(R))
        slack_max.append(np.ones((K, R)))
    n_ineq = sum(len(sg) for sg in slack_sign)
    if data.stationary is not None:   # equality rows, last: no slack, no xi term
        S = data.stationary.shape[1]
        rows_B.append(data.stationary.astype(dtype, copy=False))
        rows_A.append(data.stationary.astype(dtype, copy=False))
        xi_coef.append(np.zeros((K, S)))
    A_B, A_A = np.concatenate(rows_B, axis=1), np.concatenate(rows_A, axis=1)
    m = A_B.shape[1]
    a = np.zeros((K, m, 1 + n_ineq))
    a[:, :, 0] = np.concatenate(xi_coef, axis=1)
    for i, sign in enumerate(np.concatenate(slack_sign), start=1):
        a[:, i, i] = sign
    b = np.zeros((K, m))
    b[:, 0] = 1.0
    prob = ipm.BatchSdp([A_B, A_A], [-U, zero[:, 0]], a, np.zeros((K, 1 + n_ineq)), b)
    x_max = np.concatenate([ones, *slack_max], axis=1)
    return prob, [kappa, kappa], x_max


def solve_f(data: PositionData, t: np.ndarray, *, margin: float = FEAS_MARGIN,
            tail: float = 0.0) -> FValues:
    """Solve the SDP ``f(t_k)`` at every position k of ``data``, all in one batch.

    Parameters
    ----------
    data : PositionData
        K positions (feasible ones: see `max_target_ratio`).
    t : (K,) float
        Bound on ``1 + SINR_e`` per position, >= 1.
    margin : float
        Relative tightening of (13c)-(13e), so that designs pass the verifier.
    tail : float
        `ipm.solve_batch`'s tail fraction (0: every row runs to convergence).
    """
    prob, trace_max, x_max = f_problem(data, t, margin)
    res = ipm.solve_batch(prob, tail=tail)
    xi = res.x[:, 0]
    f = 1.0 + np.real(np.einsum("ki,kij,kj->k", data.u.conj(), res.X[0], data.u))
    f_up = (1.0 - ipm.dual_bound(prob, res.y, trace_max, x_max)) * (1.0 + SDP_SLACK)
    good = (xi > 0) & np.isfinite(f) & np.isfinite(f_up)
    f_up = np.where(np.isfinite(f_up), f_up, np.inf)
    # the point is primal feasible only to the residual tolerance: never above the bound
    f = np.minimum(f, f_up)
    scale = np.where(good, xi, 1.0)[:, None, None]
    B = project_psd(res.X[0] / scale)
    A = project_psd(res.X[1] / scale)
    ext = dual_extension(prob, res.y, f_up, data.rows)
    return FValues(res.converged & good, f, f_up, B, A, ext)


def dual_extension(prob: ipm.BatchSdp, y: np.ndarray, f_upper: np.ndarray, rows: int
                   ) -> DualExtension:
    """`DualExtension` of the dual point y (any y: non-finite entries count as 0) of the SDP
    `f_problem`, whose rigorous bound ``f_upper`` (`ipm.dual_bound`) already pays for the
    shift that makes the ``A~`` block's slack PSD and for the negative part of ``xi``'s."""
    y = np.where(np.isfinite(y), y, 0.0)
    r = prob.C[1].shape[-1]
    Z_A = _herm(prob.C[1] - np.einsum("ki,kiab->kab", y, prob.A[1]))
    lam = np.linalg.eigvalsh(Z_A)[:, 0]
    Z_A = Z_A - np.minimum(lam, 0.0)[:, None, None] * np.eye(r)[None]
    z_xi = prob.c[:, 0] - np.einsum("ki,ki->k", prob.a[:, :, 0], y)
    return DualExtension(f_upper, np.maximum(-y[:, 1:1 + rows], 0.0), Z_A,
                         np.maximum(z_xi, 0.0))


def _herm(X: np.ndarray) -> np.ndarray:
    return 0.5 * (X + np.conj(np.swapaxes(X, -1, -2)))


# --------------------------------------------------------------------------- the t-search
@dataclasses.dataclass(frozen=True)
class PositionOptimum:
    """Certified bracket of F* at K positions.

    Attributes
    ----------
    lower : (K,) float
        Secrecy rate (bps/Hz) of the best design found (``-inf`` where (P2) is infeasible,
        NaN where the solver failed everywhere).
    upper : (K,) float
        Upper bound of F* (bps/Hz); ``-inf`` where infeasible.
    feasible : (K,) bool
    B, A : (K, r, r) complex
        The best design in the reduced space, units of P_max: rank-one ``B = b b^H`` after
        Lemma 1, ``A`` the sensing covariance.
    sdps : int
        SDPs solved.
    rounds : int
    """

    lower: np.ndarray
    upper: np.ndarray
    feasible: np.ndarray
    B: np.ndarray
    A: np.ndarray
    sdps: int
    rounds: int

    @property
    def gap(self) -> np.ndarray:
        return self.upper - self.lower


def _q(v: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``Re v^H X v`` per position: v (K, r) or (K, R, r), X (K, r, r) -> (K,) or (K, R)."""
    return np.real(np.einsum("k...i,kij,k...j->k...", v.conj(), X, v))


def slot_values(data: PositionData, B: np.ndarray, A: np.ndarray) -> secrecy.SlotValues:
    """`nlp_isac.model.secrecy.slot_algebra` of reduced designs B = b b^H and A_s (K, r, r),
    units of P_max, at the K positions of ``data``: positions first, then rows. The reduced
    channels are noise-normalized (noise 1) and the target and cap rows scaled (floors and
    caps 1); the user's row is (K, 1), so ``secrecy_diff`` is (K, R)."""
    none = np.zeros((data.size, 0, data.rank))
    pt = data.pt if data.pt is not None else none
    pe = data.pe if data.pe is not None else none
    gains = secrecy.SlotGains(
        signal_u=_q(data.u, B)[:, None], interference_u=_q(data.u, A)[:, None], noise_u=1.0,
        signal_e=_q(data.e, B), interference_e=_q(data.e, A), noise_e=1.0,
        beam_t=_q(pt, B), sens_t=_q(pt, A), floor_t=1.0,
        beam_e=_q(pe, B), sens_e=_q(pe, A), cap_e=1.0,
        power=np.real(np.trace(B + A, axis1=1, axis2=2)), p_max=data.power)
    return secrecy.slot_algebra(gains)


def _secrecy_value(values: secrecy.SlotValues) -> np.ndarray:
    """The worst eavesdropper row's ``R_u - R_e`` (bps/Hz; [.]^+ not applied), (K,)."""
    return np.min(values.secrecy_diff, axis=1)


def _meets_constraints(values: secrecy.SlotValues, slack: float) -> np.ndarray:
    """Whether the margins of `slot_values` meet (13c)-(13e) (every target, every cap row)
    with relative ``slack`` to spare (`certified_optimum`: by default half the solver's
    tightening, so that the verifier's 1e-6 holds after lifting), (K,)."""
    ok = values.power_margin >= slack
    ok &= np.all(values.target_margin >= slack, axis=1)
    ok &= np.all(values.eavesdropper_margin >= slack, axis=1)
    return ok & np.isfinite(_secrecy_value(values))


def _rank_one(data: PositionData, B: np.ndarray, A: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Lemma 1 in the reduced space (`nlp_isac.steps.rank_one.rank_one_recovery`):
    (b b^H, A + B - b b^H)."""
    b, A_bar = rank_one_recovery(B, A, data.u)
    return np.einsum("ki,kj->kij", b, b.conj()), A_bar


def interval_upper(ext: DualExtension, data: PositionData, a: np.ndarray, b: np.ndarray,
                   pieces: int = 8) -> np.ndarray:
    """Upper bound (bps/Hz) of ``log2(f(t) / t)`` over ``t in [a, b]`` from the dual point of
    ``f(b)``, (K,).

    Proof. `extend_left` is ``F - delta(t)`` with F constant and ``delta(t) = min(z + sum_k
    s_k(t), 1 / u^H M(t)^{-1} u)``, where ``s_k(t)`` and ``M(t)`` are affine in t. The map
    ``M -> 1 / u^H M^{-1} u = min_{u^H w = 1} w^H M w`` is a minimum of linear functions, so
    concave, and so is delta (a minimum of concave functions of t). On a piece
    ``[t_j, t_j+1]`` delta is at least its chord, hence ``F - delta(t) <= p + q t`` with
    equality at both ends, and ``(p + q t) / t = p / t + q`` is monotone: its largest value
    on the piece is at an end. So the bound is the largest ``extend_left(t_j) / t_j`` over
    the cut points ``t_j = a (b/a)^(j/pieces)``, j = 0 .. pieces (more pieces only guard
    against round-off in the concavity).
    """
    best = np.full(len(a), -np.inf)
    ratio = np.log(np.maximum(b / a, 1.0))
    for j in range(pieces + 1):
        t_j = a * np.exp(ratio * j / pieces)
        best = np.maximum(best, extend_left(ext, data, t_j, b) / t_j)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(best > 0.0, np.log2(best), np.inf)


def _occurrence(rows: np.ndarray) -> np.ndarray:
    """For each entry of ``rows``, how many equal entries precede it, (P,) int."""
    order = np.argsort(rows, kind="stable")
    srt = rows[order]
    first = np.r_[0, np.flatnonzero(np.diff(srt)) + 1]
    start = np.repeat(first, np.diff(np.r_[first, len(srt)]))
    occ = np.empty(len(rows), int)
    occ[order] = np.arange(len(rows)) - start
    return occ


@dataclasses.dataclass
class _Points:
    """The t-search's points of k positions (growable columns): point j of position i has
    ``t[i, j]``, its left neighbour ``left[i, j]``, the bound ``iv[i, j]`` over
    ``(left, t]`` and the dual extension of ``f(t)`` (`DualExtension` fields)."""

    t: np.ndarray
    left: np.ndarray
    iv: np.ndarray
    bound: np.ndarray
    slope: np.ndarray
    Z: np.ndarray
    z: np.ndarray
    count: np.ndarray

    @classmethod
    def empty(cls, k: int, cap: int, rows: int, r: int) -> _Points:
        return cls(np.full((k, cap), np.nan), np.full((k, cap), np.nan),
                   np.full((k, cap), -np.inf), np.full((k, cap), np.nan),
                   np.zeros((k, cap, rows)), np.zeros((k, cap, r, r), complex),
                   np.zeros((k, cap)), np.ones(k, int))

    def allocate(self, rows: np.ndarray, n_new: int) -> np.ndarray:
        """Columns (P, n_new) for ``n_new`` new points of each entry of ``rows`` (entries may
        repeat), growing the storage when needed."""
        base = self.count[rows] + _occurrence(rows) * n_new
        np.add.at(self.count, rows, n_new)
        need = int(self.count.max())
        cap = self.t.shape[1]
        if need > cap:
            grow = max(need, 2 * cap) - cap
            for name in ("t", "left", "iv", "bound", "slope", "Z", "z"):
                arr = getattr(self, name)
                fill = -np.inf if name == "iv" else np.nan if name in ("t", "left",
                                                                       "bound") else 0.0
                pad = np.full((arr.shape[0], grow, *arr.shape[2:]), fill, dtype=arr.dtype)
                setattr(self, name, np.concatenate([arr, pad], axis=1))
        return base[:, None] + np.arange(n_new)[None, :]

    def extension(self, rows: np.ndarray, j: np.ndarray) -> DualExtension:
        return DualExtension(self.bound[rows, j], self.slope[rows, j], self.Z[rows, j],
                             self.z[rows, j])


def certified_optimum(data: PositionData, *, rel_tol: float = 5e-4, abs_tol: float = 1e-4,
                      initial_points: int = 5, max_rounds: int = 30, margin: float = FEAS_MARGIN,
                      feasible: np.ndarray | None = None, tail: float = 0.0,
                      slack: float | None = None) -> PositionOptimum:
    """Bracket F* at every position to ``upper - lower <= max(rel_tol * lower, abs_tol)``.

    The t-search (``docs/design/proofs.md``): points ``1 = t_0 < t_1 < ...`` on ``[1, t_max]``
    (``f(1)`` is never needed), each interval ``[t_i, t_i+1]`` bounded by `interval_upper`
    from the dual point of ``f(t_i+1)``; each round splits (geometrically) the open intervals
    (bound above the best lower value plus the tolerance) of every unfinished position, the
    largest first: up to 15 per position in small batches, 4 in medium and 1 in large ones
    (with several eavesdropper rows `interval_upper` may hold little more than monotonicity,
    so many intervals near the optimum need splitting). Where no design is usable (a
    relaxed problem, ``margin < 0``, solved for its upper value) the converged SDPs' own
    values ``log2(f(t) / t)`` stand in for the lower value in the stopping test.

    Parameters
    ----------
    data : PositionData
    rel_tol, abs_tol : float
        Per-position tolerance of the bracket (bps/Hz).
    initial_points : int
        Points of the first, log-spaced t grid on ``[1, t_max]`` (at least 2, t = 1 included).
    max_rounds : int
        Refinement rounds.
    feasible : (K,) bool, optional
        Positions known to admit a design; default: ``max_target_ratio >= 1 + 10 margin``.
        The others get ``lower = upper = -inf``.
    tail : float
        `solve_f`'s tail fraction: where only the upper value is wanted (a cell bound), the
        slowest rows of a batch may stop early with their (still rigorous) dual points.
    slack : float, optional
        Relative slack in (13c)-(13e) that a design needs to be usable (a lower value);
        default ``margin / 2``: half the tightening to spare for the solver's error. A
        negative value accepts designs that miss a constraint by at most ``-slack``: a
        problem relaxed by a negative ``margin`` whose floor and cap can only meet at
        equality has its optimum there (`nlp_isac.methods.globalopt.method.EDGE_MARGIN`).
    """
    if slack is None:
        slack = 0.5 * margin
    K, r = data.size, data.rank
    if feasible is None:
        feasible = max_target_ratio(data) >= 1.0 + 10.0 * margin
    feasible = np.asarray(feasible, bool)
    lower = np.full(K, -np.inf)
    upper = np.full(K, -np.inf)
    bestB = np.zeros((K, r, r), complex)
    bestA = np.zeros((K, r, r), complex)
    idx = np.flatnonzero(feasible)
    sdps = rounds = 0
    if len(idx):
        # ---- start: a log-spaced grid of t on [1, t_max]
        sub = data.take(idx)
        k = len(idx)
        n0 = max(2, int(initial_points))
        grid = np.exp(np.linspace(0.0, 1.0, n0)[None, :] * np.log(sub.t_max())[:, None])
        search = _TSearch(sub, k, n0, r, margin=margin, tail=tail, slack=slack)
        search.evaluate(np.arange(k), [grid[:, jj] for jj in range(1, n0)],
                        [grid[:, jj - 1] for jj in range(1, n0)])
        # ---- refine the open intervals until every bracket is within its tolerance
        pts, lo = search.pts, search.lo
        while True:
            ref = np.maximum(lo, search.lo_sdp)
            tol = np.maximum(rel_tol * np.maximum(ref, 0.0), abs_tol)
            up = np.maximum(np.max(pts.iv, axis=1), lo)
            todo = np.flatnonzero(up - ref > tol)
            if len(todo) == 0 or rounds >= max_rounds:
                break
            search.refine(todo, ref, tol)
            rounds += 1
        # ---- stats
        lower[idx], upper[idx] = lo, np.maximum(np.max(pts.iv, axis=1), lo)
        bestB[idx], bestA[idx] = search.Bk, search.Ak
        sdps = search.sdps
    return PositionOptimum(lower, upper, feasible, bestB, bestA, sdps, rounds)


class _TSearch:
    """The t-search's state at the positions of ``sub``: the points of t solved with their
    interval bounds (`_Points`), the best usable lower value and its design per position,
    and the converged SDPs' own values (the reference of the stopping test where no design
    is usable: a relaxed problem, margin < 0, computed for its upper value only)."""

    def __init__(self, sub: PositionData, k: int, n0: int, r: int, *, margin: float,
                 tail: float, slack: float) -> None:
        self.sub, self.margin, self.tail, self.slack = sub, margin, tail, slack
        self.pts = _Points.empty(k, n0 + 32, sub.rows, r)
        self.pts.t[:, 0] = 1.0
        self.lo = np.full(k, -np.inf)
        self.lo_sdp = np.full(k, -np.inf)
        self.Bk = np.zeros((k, r, r), complex)
        self.Ak = np.zeros((k, r, r), complex)
        self.sdps = 0

    def evaluate(self, rows: np.ndarray, tvs: list[np.ndarray], lefts: list[np.ndarray]
                 ) -> None:
        """Solve f at each ``tvs[i]`` for ``rows`` (one batch; rows may repeat), with left
        neighbours ``lefts[i]``, and store the points."""
        sub, pts, lo, lo_sdp = self.sub, self.pts, self.lo, self.lo_sdp
        part = sub.take(rows)
        n_sub = len(tvs)
        res = solve_f(sub.take(np.tile(rows, n_sub)), np.concatenate(tvs), margin=self.margin,
                      tail=self.tail)
        self.sdps += len(rows) * n_sub
        K_ = len(rows)
        cols = pts.allocate(rows, n_sub)
        for i, (tv, a) in enumerate(zip(tvs, lefts, strict=True)):
            sl = slice(i * K_, (i + 1) * K_)
            j = cols[:, i]
            pts.t[rows, j], pts.left[rows, j] = tv, a
            e = res.extension.take(np.arange(sl.start, sl.stop))
            pts.bound[rows, j], pts.slope[rows, j] = e.bound, e.slope
            pts.Z[rows, j], pts.z[rows, j] = e.Z_A, e.z_xi
            pts.iv[rows, j] = interval_upper(e, part, a, tv)
            Bb, Ab = _rank_one(part, res.B[sl], res.A[sl])
            values = slot_values(part, Bb, Ab)
            with np.errstate(invalid="ignore"):
                usable = _meets_constraints(values, self.slack)
            val = np.where(usable, _secrecy_value(values), -np.inf)
            # several entries of one row: the best of them (np.maximum.at), then its design
            old = lo.copy()
            np.maximum.at(lo, rows, val)
            win = (val >= lo[rows]) & (val > old[rows])
            self.Bk[rows[win]], self.Ak[rows[win]] = Bb[win], Ab[win]
            with np.errstate(divide="ignore", invalid="ignore"):
                est = np.where(res.ok[sl], np.log2(res.f[sl] / tv), -np.inf)
            np.maximum.at(lo_sdp, rows, np.where(np.isfinite(est), est, -np.inf))

    def refine(self, todo: np.ndarray, ref: np.ndarray, tol: np.ndarray) -> None:
        """One round: split (geometrically) the open intervals of the positions ``todo``,
        the largest first (a round of a small batch costs about the same for 1 or 60 points
        per position)."""
        pts = self.pts
        small = len(todo) <= SMALL_BATCH // 4
        pieces = 16 if small else 5 if len(todo) <= SMALL_BATCH else 2
        width = 15 if small else 4 if len(todo) <= SMALL_BATCH else 1
        order = np.argsort(-pts.iv[todo], axis=1)[:, :width]          # (P, width)
        rr = np.repeat(todo, order.shape[1])
        jb = order.ravel()
        largest = np.tile(np.arange(order.shape[1]) == 0, len(todo))
        open_ = largest | (pts.iv[rr, jb] > ref[rr] + tol[rr])
        rr, jb = rr[open_], jb[open_]
        a, b = pts.left[rr, jb], pts.t[rr, jb]
        cuts = [a * (b / a) ** (i / pieces) for i in range(pieces + 1)]
        self.evaluate(rr, cuts[1:-1], cuts[:-2])
        # the old interval (a, b] becomes (last cut, b]: same dual point, shorter
        pts.left[rr, jb] = cuts[-2]
        pts.iv[rr, jb] = interval_upper(pts.extension(rr, jb), self.sub.take(rr), cuts[-2], b)


def position_designs(data: PositionData, opt: PositionOptimum, p_max_w: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Lift the best designs of `certified_optimum` to M antennas: b (K, M), A_s (K, M, M).

    Infeasible positions get zeros.
    """
    if data.basis is None:
        raise ValueError("relaxed position data carries no basis: no design to lift")
    Q = data.basis
    # B = b b^H exactly (Lemma 1 applied in certified_optimum): its principal eigenvector
    w, V = np.linalg.eigh(opt.B)
    b_red = V[:, :, -1] * np.sqrt(np.maximum(w[:, -1], 0.0))[:, None]
    b = math.sqrt(p_max_w) * np.einsum("kmr,kr->km", Q, b_red)
    A = p_max_w * np.einsum("kmr,krs,kns->kmn", Q, opt.A, Q.conj())
    A = 0.5 * (A + np.conj(np.swapaxes(A, 1, 2)))
    bad = ~opt.feasible | ~np.isfinite(opt.lower)
    b[bad] = 0.0
    A[bad] = 0.0
    return b, A
