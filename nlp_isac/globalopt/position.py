"""The certified optimum of the per-position beamforming problem (P2), F*(rho).

For a fixed UAV position rho, (P1) restricted to one slot is the beamforming problem (P2)

    F*(rho) = max  log2( (1 + SINR_u) / (1 + SINR_e) )  over  B = b b^H, A_s >= 0
              s.t. (13c) Phi_t^H (B + A_s) Phi_t >= Gamma_t d_t^2,
                   (13d) Phi_e^H (B + A_s) Phi_e <= Gamma_e d_e^2   (with sensing security),
                   (13e) tr(B + A_s) <= P_max,

with ``SINR_o = h_o^H B h_o / (h_o^H A_s h_o + 1)`` (noise-normalized channels). The value is
never negative: the secrecy rate's ``[.]^+`` is met by ``B = 0`` whenever (P2) is feasible.

The t-search (proof)
--------------------
For ``t >= 1`` let ``f(t) = max (1 + SINR_u)`` subject to ``1 + SINR_e <= t`` and (13c)-(13e),
with B relaxed to ``B >= 0``. Then ``F* = max_t log2(f(t) / t)``:

* for every design with ``1 + SINR_e = t'``, its ratio is at most ``f(t') / t'``;
* the maximizer of ``f(t)`` has ``1 + SINR_e <= t``, so its ratio is at least ``f(t) / t``.

The relaxation ``B >= 0`` is tight: the rank-one construction of Lemma 1
(`nlp_isac.beamforming.rank_one_recovery`: ``b = B h_u / sqrt(h_u^H B h_u)``,
``A' = A_s + B - b b^H``) keeps ``h_u^H b b^H h_u = h_u^H B h_u``, ``h_u^H A' h_u = h_u^H A_s h_u``
and ``B + A_s`` (so (13c)-(13e)), and by Cauchy-Schwarz ``|h_e^H b|^2 <= h_e^H B h_e``, which
can only lower ``1 + SINR_e``. With the Charnes-Cooper change of variables
``xi = 1 / (h_u^H A_s h_u + 1)``, ``B~ = xi B``, ``A~ = xi A_s``, ``f(t)`` is the SDP

    max  h_u^H B~ h_u + 1
    s.t. h_u^H A~ h_u + xi = 1,
         h_e^H (B~ + A~) h_e + xi <= t (h_e^H A~ h_e + xi),
         Phi_t^H (B~ + A~) Phi_t >= xi Gamma_t d_t^2,   Phi_e^H (B~ + A~) Phi_e <= xi Gamma_e d_e^2,
         tr(B~ + A~) <= xi P_max,   B~, A~ >= 0,  xi >= 0.

``f`` is nondecreasing in t, so on any grid ``1 = t_0 < ... < t_K = t_max`` the values
``max_i log2(f(t_i) / t_i)`` (attained by a design) and ``max_i log2(f(t_{i+1}) / t_i)``
bracket F*. The eavesdropper cap bounds ``SINR_e`` (``t_max = 1 + g_e^2 Gamma_e`` with sensing
security, ``1 + g_e^2 M P_max`` without, ``g_e^2 = beta0 / (sigma^2 d_e^2)``), beyond which
``f`` is constant and ``f(t) / t`` decreases. The search refines, per position, the interval
of the largest upper value until it is within the tolerance of the best lower value.

Subspace (exact)
----------------
Every term is a functional ``tr(H X)`` with H built from Phi_u, Phi_t, Phi_e, plus the trace;
compressing X onto their span keeps every functional and does not raise the trace, so each SDP
is solved over ``Q^H X Q`` with Q an orthonormal basis (M x r, r = min(M, 3)) of a space that
contains the three steering vectors (`nlp_isac.beamforming.subspace_basis`).

The SDPs of all positions (and t values) of one round are solved together by the batched
interior-point method of `nlp_isac.globalopt.ipm`. The upper value of an SDP is the rigorous
dual bound `ipm.dual_bound` of its dual point (valid whether or not the method converged),
inflated by `SDP_SLACK` for floating-point round-off.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from nlp_isac import model
from nlp_isac.beamforming import FEAS_MARGIN, project_psd, subspace_basis
from nlp_isac.globalopt import ipm
from nlp_isac.scenario import Scenario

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

    Attributes
    ----------
    u, e : (K, r) complex
        ``sqrt(P_max) Q^H h_u`` and ``sqrt(P_max) Q^H h_e`` (noise-normalized channels), so that
        ``SINR`` terms are ``u^H X u`` with X in units of P_max.
    pt : (K, r) complex or None
        ``sqrt(P_max / (Gamma_t d_t^2)) Q^H Phi_t``: (13c) reads ``pt^H E pt >= 1``; None in
        a relaxation without the target floor.
    pe : (K, r) complex or None
        ``sqrt(P_max / (Gamma_e d_e^2)) Q^H Phi_e``: (13d) reads ``pe^H E pe <= 1``; None
        without sensing security.
    power : (K,) float
        Power budget in units of P_max (1 for (P2) itself; larger in a cell relaxation).
    basis : (K, M, r) complex or None
        The basis Q, to lift designs back to M antennas (None for relaxations).
    """

    u: np.ndarray
    e: np.ndarray
    pt: np.ndarray | None
    pe: np.ndarray | None
    power: np.ndarray
    basis: np.ndarray | None = None

    @property
    def size(self) -> int:
        return int(self.u.shape[0])

    @property
    def rank(self) -> int:
        return int(self.u.shape[1])

    def take(self, idx: np.ndarray) -> PositionData:
        """The data of the positions ``idx``."""
        return PositionData(self.u[idx], self.e[idx], None if self.pt is None else self.pt[idx],
                            None if self.pe is None else self.pe[idx], self.power[idx],
                            None if self.basis is None else self.basis[idx])

    def t_max(self) -> np.ndarray:
        """Largest reachable ``1 + SINR_e`` per position, (K,)."""
        e2 = np.sum(np.abs(self.e) ** 2, axis=1)
        if self.pe is None:
            return 1.0 + e2 * self.power
        # e and pe are parallel: e^H E e = (|e|^2 / |pe|^2) pe^H E pe <= |e|^2 / |pe|^2
        pe2 = np.sum(np.abs(self.pe) ** 2, axis=1)
        return 1.0 + np.minimum(e2 * self.power, e2 / pe2)


def position_data(sc: Scenario, points: np.ndarray, *, sensing_security: bool) -> PositionData:
    """`PositionData` of (P2) at the UAV positions ``points`` (K, 2), metres."""
    points = np.atleast_2d(np.asarray(points, dtype=float))
    lk = model.links(sc, points)
    Q = subspace_basis(lk)
    if Q is None:
        Q = np.broadcast_to(np.eye(sc.antennas, dtype=complex),
                            (len(points), sc.antennas, sc.antennas)).copy()

    def red(v: np.ndarray) -> np.ndarray:
        return np.einsum("kmr,km->kr", Q.conj(), v)

    P = sc.p_max_w
    sp_ = math.sqrt(P)
    pt = red(lk.phi_t) * np.sqrt(P / model.target_threshold_w(sc, lk.d_t))[:, None]
    pe = (red(lk.phi_e) * np.sqrt(P / model.eavesdropper_threshold_w(sc, lk.d_e))[:, None]
          if sensing_security else None)
    return PositionData(sp_ * red(lk.h_u), sp_ * red(lk.h_e), pt, pe,
                        np.ones(len(points)), Q)


def max_target_ratio(data: PositionData) -> np.ndarray:
    """Largest ``pt^H E pt`` over ``E >= 0``, ``tr E <= power``, ``pe^H E pe <= 1``; (K,).

    The thresholds can be met at a position iff this is at least 1. With two constraints a
    rank-one ``E = w w^H`` is optimal; writing ``w = x e_1 + y e_perp`` with ``e_1 = pe/|pe|``
    and ``c = |e_1^H pt| / |pt|`` gives ``|pt|^2 (c x + sqrt(1 - c^2) y)^2``, maximized at
    ``(x, y) = sqrt(power) (c, sqrt(1 - c^2))`` unless the cap forces ``x = 1/|pe|``.
    """
    if data.pt is None:
        return np.full(data.size, np.inf)
    pt2 = np.sum(np.abs(data.pt) ** 2, axis=1)
    if data.pe is None:
        return pt2 * data.power
    pe_n = np.sqrt(np.sum(np.abs(data.pe) ** 2, axis=1))
    c = np.abs(np.einsum("kr,kr->k", data.pe.conj(), data.pt)) / (pe_n * np.sqrt(pt2))
    c = np.clip(c, 0.0, 1.0)
    s = np.sqrt(1.0 - c**2)
    x_free = np.sqrt(data.power) * c
    x = np.minimum(x_free, 1.0 / pe_n)
    y = np.sqrt(np.maximum(data.power - x**2, 0.0))
    return np.where(x_free * pe_n <= 1.0, pt2 * data.power, pt2 * (c * x + s * y) ** 2)


# --------------------------------------------------------------------------- the batched SDP
@dataclasses.dataclass(frozen=True)
class FValues:
    """Outcome of `solve_f` for K (position, t) pairs.

    Attributes
    ----------
    ok : (K,) bool
        Whether the interior-point method converged (the upper value is valid either way).
    f : (K,) float
        Primal value ``1 + SINR_u`` of the SDP's point.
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
    slope : (K,) float
        ``max(-y_e, 0)``: the eavesdropper row's multiplier.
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
    eavesdropper row, whose ``A~`` block is ``(1 - t) e e^H`` and whose ``xi`` coefficient is
    ``1 - t``. Going from b to ``t < b`` adds ``s (e e^H (+) 1)`` to the dual slacks of the
    ``A~`` block and of ``xi``, with ``s = -y_e (b - t) >= 0`` (``y_e <= 0`` is the dual
    feasibility of the row's slack). That room lets the normalization multiplier ``y_0`` rise
    by any ``delta`` with ``Z_A + s e e^H - delta u u^H >= 0`` and ``z_xi + s - delta >= 0``
    (the normalization row has ``u u^H`` in the ``A~`` block and 1 at ``xi``, nothing
    elsewhere), i.e. ``delta = min(z_xi + s, 1 / u^H (Z_A + s e e^H)^{-1} u)``; the dual
    objective ``y_0`` rises by delta, so ``f(t) <= bound - delta``. A ridge ``eps I`` keeps
    the inverse finite; it costs ``eps tr A~ <= eps kappa``, added back. With ``y_e > 0``
    (round-off) delta is 0: ``f(t) <= f(b)`` holds anyway (the feasible sets are nested).
    """
    s = ext.slope * np.maximum(b - t, 0.0)
    r = data.rank
    eps = 1e-12 * (1.0 + np.real(np.trace(ext.Z_A, axis1=1, axis2=2)))
    Mx = (ext.Z_A + s[:, None, None] * _outer(data.e)
          + eps[:, None, None] * np.eye(r)[None])
    sol = np.linalg.solve(Mx, data.u[:, :, None])[:, :, 0]
    uMu = np.real(np.einsum("ki,ki->k", data.u.conj(), sol))
    with np.errstate(divide="ignore"):
        cone = np.where(uMu > 0.0, 1.0 / uMu, np.inf)
    delta = np.minimum(ext.z_xi + s, cone)
    delta = np.where(np.isfinite(delta) & (delta > 0.0), delta, 0.0)
    return ext.bound - delta + eps * data.power


def _outer(v: np.ndarray) -> np.ndarray:
    return np.einsum("ki,kj->kij", v, v.conj())


def f_problem(data: PositionData, t: np.ndarray, margin: float = FEAS_MARGIN
              ) -> tuple[ipm.BatchSdp, list[np.ndarray], np.ndarray]:
    """The Charnes-Cooper SDP of ``f(t)`` (module docstring) in the form of `ipm.BatchSdp`.

    Blocks ``B~``, ``A~`` (r x r); scalars ``[xi, s_1 .. s_{m-1}]`` (slacks of the
    inequalities). Rows: normalization, eavesdropper ``1 + SINR_e <= t``, (13e), (13c) (unless
    ``pt`` is None) and, with sensing security, (13d); each scaled by its threshold. Also
    returns the bounds of the traces and scalars over the feasible set that make
    `ipm.dual_bound` rigorous:
    ``tr B~, tr A~ <= kappa xi <= kappa`` (``xi <= 1`` by the normalization), the slacks by
    the same argument.

    Returns
    -------
    prob, trace_max, x_max
    """
    K, r = data.size, data.rank
    t = np.asarray(t, dtype=float)
    kappa = data.power
    U, E = _outer(data.u), _outer(data.e)
    eye = np.broadcast_to(np.eye(r, dtype=complex), (K, r, r))
    zero = np.zeros((K, r, r), complex)
    e2 = np.sum(np.abs(data.e) ** 2, axis=1)
    rows_B = [zero, E, eye]
    rows_A = [U, (1.0 - t)[:, None, None] * E, eye]
    xi_coef = [np.ones(K), 1.0 - t, -kappa * (1.0 - margin)]
    slack_sign = [1.0, 1.0]
    slack_max = [(t - 1.0) * (e2 * kappa + 1.0), kappa]
    if data.pt is not None:
        T = _outer(data.pt)
        rows_B.append(T)
        rows_A.append(T)
        xi_coef.append(-(1.0 + margin) * np.ones(K))
        slack_sign.append(-1.0)
        slack_max.append(np.sum(np.abs(data.pt) ** 2, 1) * kappa)
    if data.pe is not None:
        Pe = _outer(data.pe)
        rows_B.append(Pe)
        rows_A.append(Pe)
        xi_coef.append(-(1.0 - margin) * np.ones(K))
        slack_sign.append(1.0)
        slack_max.append(np.ones(K))
    m = len(rows_B)
    a = np.zeros((K, m, m))
    a[:, :, 0] = np.stack(xi_coef, axis=1)
    for i, sign in enumerate(slack_sign, start=1):
        a[:, i, i] = sign
    b = np.zeros((K, m))
    b[:, 0] = 1.0
    prob = ipm.BatchSdp([np.stack(rows_B, axis=1), np.stack(rows_A, axis=1)],
                        [-U, zero], a, np.zeros((K, m)), b)
    x_max = np.stack([np.ones(K), *slack_max], axis=1)
    return prob, [kappa, kappa], x_max


def solve_f(data: PositionData, t: np.ndarray, *, margin: float = FEAS_MARGIN) -> FValues:
    """Solve the SDP ``f(t_k)`` at every position k of ``data``, all in one batch.

    Parameters
    ----------
    data : PositionData
        K positions (feasible ones: see `max_target_ratio`).
    t : (K,) float
        Bound on ``1 + SINR_e`` per position, >= 1.
    margin : float
        Relative tightening of (13c)-(13e), so that designs pass the verifier.
    """
    prob, trace_max, x_max = f_problem(data, t, margin)
    res = ipm.solve_batch(prob)
    xi = res.x[:, 0]
    f = 1.0 + np.real(np.einsum("ki,kij,kj->k", data.u.conj(), res.X[0], data.u))
    f_up = (1.0 - ipm.dual_bound(prob, res.y, trace_max, x_max)) * (1.0 + SDP_SLACK)
    good = (xi > 0) & np.isfinite(f) & np.isfinite(f_up)
    f_up = np.where(np.isfinite(f_up), f_up, np.inf)
    scale = np.where(good, xi, 1.0)[:, None, None]
    B = project_psd(res.X[0] / scale)
    A = project_psd(res.X[1] / scale)
    y = np.where(np.isfinite(res.y), res.y, 0.0)
    Z_A = _herm(prob.C[1] - np.einsum("ki,kiab->kab", y, prob.A[1]))
    lam = np.linalg.eigvalsh(Z_A)[:, 0]
    Z_A = Z_A - np.minimum(lam, 0.0)[:, None, None] * np.eye(data.rank)[None]
    z_xi = prob.c[:, 0] - np.einsum("ki,ki->k", prob.a[:, :, 0], y)
    ext = DualExtension(f_up, np.maximum(-y[:, 1], 0.0), Z_A, np.maximum(z_xi, 0.0))
    return FValues(res.converged & good, f, f_up, B, A, ext)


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


def _ratio(data: PositionData, B: np.ndarray, A: np.ndarray) -> np.ndarray:
    """``(1 + SINR_u) / (1 + SINR_e)`` of reduced designs (units of P_max), (K,)."""
    E = B + A

    def q(v: np.ndarray, X: np.ndarray) -> np.ndarray:
        return np.real(np.einsum("ki,kij,kj->k", v.conj(), X, v))

    return (1.0 + q(data.u, E)) / (1.0 + q(data.u, A)) * (1.0 + q(data.e, A)) / (
        1.0 + q(data.e, E))


def _meets_constraints(data: PositionData, E: np.ndarray, margin: float) -> np.ndarray:
    """Whether the transmit covariances E (units of P_max) meet (13c)-(13e) with half the
    solver's tightening to spare (so that the verifier's 1e-6 holds after lifting), (K,)."""

    def q(v: np.ndarray) -> np.ndarray:
        return np.real(np.einsum("ki,kij,kj->k", v.conj(), E, v))

    slack = 0.5 * margin
    ok = np.real(np.trace(E, axis1=1, axis2=2)) <= data.power * (1.0 - slack)
    if data.pt is not None:
        ok &= q(data.pt) >= 1.0 + slack
    if data.pe is not None:
        ok &= q(data.pe) <= 1.0 - slack
    return ok & np.all(np.isfinite(E), axis=(1, 2))


def _rank_one(data: PositionData, B: np.ndarray, A: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Lemma 1 in the reduced space: (b b^H, A + B - b b^H)."""
    Bu = np.einsum("kij,kj->ki", B, data.u)
    uBu = np.real(np.einsum("ki,ki->k", data.u.conj(), Bu))
    ok = uBu > 1e-14 * np.maximum(np.real(np.trace(B, axis1=1, axis2=2)), 1e-300) * np.sum(
        np.abs(data.u) ** 2, axis=1)
    b = np.where(ok[:, None], Bu / np.sqrt(np.where(ok, uBu, 1.0))[:, None], 0.0)
    Bb = np.einsum("ki,kj->kij", b, b.conj())
    return Bb, project_psd(A + B - Bb)


def interval_upper(ext: DualExtension, data: PositionData, a: np.ndarray, b: np.ndarray,
                   pieces: int = 8) -> np.ndarray:
    """Upper bound (bps/Hz) of ``log2(f(t) / t)`` over ``t in [a, b]`` from the dual point of
    ``f(b)``, (K,).

    The interval is cut at ``t_j = a (b/a)^(j/pieces)``. `extend_left` increases with t (its
    room ``s`` shrinks), so on piece j ``f(t) <= extend_left(t_j+1)``, and ``1/t <= 1/t_j``.
    """
    K = len(a)
    best = np.full(K, -np.inf)
    ratio = np.log(np.maximum(b / a, 1.0))
    for j in range(pieces):
        lo_t = a * np.exp(ratio * j / pieces)
        hi_t = a * np.exp(ratio * (j + 1) / pieces)
        fu = extend_left(ext, data, hi_t, b)
        best = np.maximum(best, fu / lo_t)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(best > 0.0, np.log2(best), np.inf)


def certified_optimum(data: PositionData, *, rel_tol: float = 5e-4, abs_tol: float = 1e-4,
                      initial_points: int = 5, max_rounds: int = 30, margin: float = FEAS_MARGIN,
                      feasible: np.ndarray | None = None) -> PositionOptimum:
    """Bracket F* at every position to ``upper - lower <= max(rel_tol * lower, abs_tol)``.

    The t-search of the module docstring: points ``1 = t_0 < t_1 < ...`` on ``[1, t_max]``
    (``f(1)`` is never needed), each interval ``[t_i, t_i+1]`` bounded by `interval_upper`
    from the dual point of ``f(t_i+1)``; each round bisects (geometrically) every unfinished
    position's interval of largest bound.

    Parameters
    ----------
    data : PositionData
    rel_tol, abs_tol : float
        Per-position tolerance of the bracket (bps/Hz).
    initial_points : int
        Points of the first, log-spaced t grid on ``[1, t_max]`` (at least 2, t = 1 included).
    max_rounds : int
        Refinement rounds (each solves one SDP per unfinished position).
    feasible : (K,) bool, optional
        Positions known to admit a design; default: ``max_target_ratio >= 1 + 10 margin``.
        The others get ``lower = upper = -inf``.
    """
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
        sub = data.take(idx)
        k = len(idx)
        n0 = max(2, int(initial_points))
        cap = n0 + 15 * int(max_rounds) + 15
        grid = np.exp(np.linspace(0.0, 1.0, n0)[None, :] * np.log(sub.t_max())[:, None])
        ts = np.full((k, cap), np.nan)        # point j's t
        left = np.full((k, cap), np.nan)      # t of its left neighbour
        iv = np.full((k, cap), -np.inf)       # upper bound over (left, t]
        ext_bound = np.full((k, cap), np.nan)
        ext_slope = np.zeros((k, cap))
        ext_Z = np.zeros((k, cap, r, r), complex)
        ext_z = np.zeros((k, cap))
        lo = np.full(k, -np.inf)
        Bk = np.zeros((k, r, r), complex)
        Ak = np.zeros((k, r, r), complex)
        count = np.ones(k, int)
        ts[:, 0] = 1.0
        rows_all = np.arange(k)

        def ext_of(rows: np.ndarray, j: np.ndarray) -> DualExtension:
            return DualExtension(ext_bound[rows, j], ext_slope[rows, j], ext_Z[rows, j],
                                 ext_z[rows, j])

        def evaluate(rows: np.ndarray, tvs: list[np.ndarray], lefts: list[np.ndarray]) -> None:
            """Solve f at each ``tvs[i]`` for ``rows`` (one batch), with left neighbours
            ``lefts[i]``, and store the points."""
            nonlocal sdps
            part = sub.take(rows)
            n_sub = len(tvs)
            stacked = sub.take(np.tile(rows, n_sub))
            res = solve_f(stacked, np.concatenate(tvs), margin=margin)
            sdps += len(rows) * n_sub
            K_ = len(rows)
            for i, (tv, a) in enumerate(zip(tvs, lefts, strict=True)):
                sl = slice(i * K_, (i + 1) * K_)
                j = count[rows].copy()
                count[rows] += 1
                ts[rows, j], left[rows, j] = tv, a
                e = res.extension.take(np.arange(sl.start, sl.stop))
                ext_bound[rows, j], ext_slope[rows, j] = e.bound, e.slope
                ext_Z[rows, j], ext_z[rows, j] = e.Z_A, e.z_xi
                iv[rows, j] = interval_upper(e, part, a, tv)
                Bb, Ab = _rank_one(part, res.B[sl], res.A[sl])
                usable = _meets_constraints(part, Bb + Ab, margin)
                val = np.where(usable, np.log2(np.maximum(_ratio(part, Bb, Ab), 1e-300)),
                               -np.inf)
                better = val > lo[rows]
                sel = rows[better]
                lo[sel] = val[better]
                Bk[sel], Ak[sel] = Bb[better], Ab[better]

        evaluate(rows_all, [grid[:, jj] for jj in range(1, n0)],
                 [grid[:, jj - 1] for jj in range(1, n0)])
        while True:
            best_j = np.argmax(iv, axis=1)
            up = np.maximum(iv[rows_all, best_j], lo)
            tol = np.maximum(rel_tol * np.maximum(lo, 0.0), abs_tol)
            # few unfinished rows: a round costs the same for 1 or 4 points (overhead-bound)
            todo = np.flatnonzero((up - lo > tol) & (count + 15 <= cap))
            if len(todo) == 0 or rounds >= max_rounds:
                break
            pieces = 16 if len(todo) <= SMALL_BATCH // 4 else 5 if len(todo) <= SMALL_BATCH \
                else 2
            jb = best_j[todo]
            a, b = left[todo, jb], ts[todo, jb]
            cuts = [a * (b / a) ** (i / pieces) for i in range(pieces + 1)]
            evaluate(todo, cuts[1:-1], cuts[:-2])
            # the old interval (a, b] becomes (last cut, b]: same dual point, shorter
            left[todo, jb] = cuts[-2]
            iv[todo, jb] = interval_upper(ext_of(todo, jb), sub.take(todo), cuts[-2], b)
            rounds += 1
        lower[idx], upper[idx] = lo, up
        bestB[idx], bestA[idx] = Bk, Ak
    return PositionOptimum(lower, upper, feasible, bestB, bestA, sdps, rounds)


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
