"""An upper bound of (P1): cell bounds of F* and a DP over cells (branch and bound).

Several targets and eavesdroppers, error disks (why one eavesdropper suffices)
------------------------------------------------------------------------------
Every cell bound below keeps *one* eavesdropper j at *one* chosen point of its disk per UAV
position (`ChosenEavesdropper`) and drops every target floor. That is a relaxation of the
worst-case (P2): the worst over all eavesdroppers and all disk points is at least that one
eavesdropper's rate at that point (``R_u - max_j R_e,j <= R_u - R_e,j(e(rho))``), the cap
(13d) must hold at every disk point (so at the chosen one), and dropping constraints can only
raise the maximum. Each eavesdropper gives a bound; the smallest is kept (`cell_bounds`).

Cell bound (transport; proof)
-----------------------------
Let a cell be the square ``C`` with centre ``rho0`` and half side ``s``. For rho in C write
``Phi(rho) = [Phi_u, Phi_e]`` (M x 2; ``Phi_e`` at the chosen distance) and
``G = Phi^H Phi``; ``Phi0`` the pair at the centre, ``G0 = Phi0^H Phi0`` (invertible). The
map ``T^H = Phi G0^{-1} Phi0^H`` satisfies ``T^H Phi0 = Phi``, so any design X at rho is
carried to ``X0 = T X T^H`` at rho0 with *the same* quadratic forms
``Phi_o(rho0)^H X0 Phi_o(rho0) = Phi_o(rho)^H X Phi_o(rho)`` and power
``tr X0 <= ||T||^2 tr X``, ``||T||^2 = lambda_max(G0^{-1} G)``. The scalars of (P2) move
monotonically with the distances: the user's gain ``g^2/d_u^2`` raises the objective, the
eavesdropper's lowers it (``(1 + g a)/(1 + g e)`` with ``a <= e`` decreases in g), the cap
``Gamma_e d_e^2`` relaxes at the largest distance. Hence

    sup_{rho in C} F*(rho) <= F*_relaxed(rho0)

where the relaxed problem has the centre's pair of steering vectors, power ``kappa P_max``
with ``kappa >= sup_C lambda_max(G0^{-1} G)``, the user gain at ``d_u,min``, the
eavesdropper gain and cap at the largest chosen distance (`ChosenEavesdropper.d_max`), and no
floor. It is solved by the same certified t-search (`position.certified_optimum`, upper side)
with the constraints relaxed by the verifier's tolerance.

``kappa``: G's off-diagonal entry is a Dirichlet kernel ``D(c_e - c_u) = sum_m exp(j pi m
(c_e - c_u))`` of the difference of the direction cosines ``c_o = D/d_o``, Lipschitz with
constant ``pi M (M-1) / 2``; over C the difference lies in an interval computable exactly
(`ChosenEavesdropper`), sampled with a remainder between samples (`_kappa`).

Near a point where the two steering vectors coincide, G0 is (nearly) singular and kappa
large. Two further sound bounds are used (the smallest of all is kept):

* the band bound (`band_bound`): the user's and the eavesdropper's forms differ by at most
  ``||Phi_u - Phi_e||`` times the power, which needs no inverse;
* ``log2(1 + g^2 M P_max / d_u,min^2)``: the user's rate with all power on it (SINR_e >= 0).

The DP over cells
-----------------
Slot n's cells must lie within ``(n-1) V_max`` of rho_I and ``(N-n) V_max`` of rho_F; cells
of consecutive slots are linked when the distance between the squares is at most V_max. Every
flyable trajectory visits one cell per slot along links, so the best linked sequence of cell
bounds (plus the exact bounds at rho_I and rho_F) bounds N times (P1). A cell through which no
linked sequence beats the incumbent design can be dropped (every trajectory through it is worth
at most the incumbent); the cells on near-optimal sequences are split in four
(branch and bound), each child keeping the smaller of its own and its parent's bound.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree

from nlp_isac import model, subspace
from nlp_isac.globalopt.position import PositionData, certified_optimum, max_target_ratio
from nlp_isac.result import VERIFY_RTOL
from nlp_isac.scenario import Scenario

__all__ = ["CellSet", "ChosenEavesdropper", "cell_bounds", "cell_dp", "chosen_eavesdropper",
           "eavesdropper_kappa", "relaxed_data", "transport_kappa"]

#: Largest kappa for which the transport bound is used (beyond it the fallbacks are tighter).
KAPPA_MAX = 4.0


@dataclasses.dataclass
class CellSet:
    """Square cells with their bounds.

    Attributes
    ----------
    centre : (C, 2) float
    half : (C,) float
        Half side, metres.
    upper : (C,) float
        Upper bound of F* over the cell, bps/Hz (``-inf``: no feasible design in the cell).
    """

    centre: np.ndarray
    half: np.ndarray
    upper: np.ndarray


def _horizontal_range(centre: np.ndarray, half: np.ndarray, node: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Exact min and max horizontal distance from squares to a ground point, (C,) each."""
    dx = np.abs(centre[:, 0] - node[0])
    dy = np.abs(centre[:, 1] - node[1])
    h_min = np.hypot(np.maximum(dx - half, 0.0), np.maximum(dy - half, 0.0))
    h_max = np.hypot(dx + half, dy + half)
    return h_min, h_max


def _distance_range(sc: Scenario, centre: np.ndarray, half: np.ndarray, node: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Exact min and max UAV-node distance over squares, (C,) each, metres."""
    h_min, h_max = _horizontal_range(centre, half, np.asarray(node, float))
    D2 = sc.altitude_m**2
    return np.sqrt(h_min**2 + D2), np.sqrt(h_max**2 + D2)


@dataclasses.dataclass(frozen=True)
class ChosenEavesdropper:
    """One eavesdropper position per UAV position of each cell, and what it implies.

    The worst case over eavesdropper j's disk is at least the rate at any one point of the
    disk, and the cap (13d) must hold at every point, so a bound of F* computed with the
    eavesdropper at *any* chosen point ``e(rho)`` of its disk (the estimate, or a point that
    depends on rho) is a bound of the worst-case F*. The choice here: the distance
    ``d_e(rho) = clamp(d_u(rho), d_min(rho), d_max(rho))``, the disk distance nearest to the
    user's (every distance of ``[d_min, d_max]`` is that of some point of the disk: the disk
    is connected). In ``c = D/d`` (the ULA's direction cosine) the difference
    ``c_e - c_u = clamp(0, c_lo - c_u, c_hi - c_u)`` (``c_lo = D/d_max``, ``c_hi = D/d_min``)
    is nondecreasing in both clamp limits, so over a cell it lies in
    ``[clamp(0, min c_lo - max c_u, min c_hi - max c_u), clamp(0, max c_lo - min c_u,
    max c_hi - min c_u)]``, and ``d_e(rho) <= min(max d_max, max(max d_u, max d_min))``
    (maxima and minima over the cell, exact). With radius 0 this is the estimated position.

    Attributes
    ----------
    diff_lo, diff_hi : (C,) float
        Interval of ``c_e - c_u`` over the cell.
    diff0 : (C,) float
        ``c_e - c_u`` at the cell's centre (the transport's reference).
    d_max : (C,) float
        Upper bound of ``d_e(rho)`` over the cell, metres.
    gamma_e : float
        The eavesdropper's cap constant Gamma_e.
    """

    diff_lo: np.ndarray
    diff_hi: np.ndarray
    diff0: np.ndarray
    d_max: np.ndarray
    gamma_e: float

    def take(self, idx: np.ndarray) -> ChosenEavesdropper:
        return ChosenEavesdropper(self.diff_lo[idx], self.diff_hi[idx], self.diff0[idx],
                                  self.d_max[idx], self.gamma_e)


def chosen_eavesdropper(sc: Scenario, centre: np.ndarray, half: np.ndarray, j: int
                        ) -> ChosenEavesdropper:
    """`ChosenEavesdropper` of eavesdropper j over square cells (docstring there)."""
    D = sc.altitude_m
    e_hat = np.asarray(sc.eavesdroppers[j], float)
    r = float(sc.error_m[j])
    user = np.asarray(sc.user_m, float)
    D2 = D**2

    def dist(h: np.ndarray) -> np.ndarray:
        return np.sqrt(h**2 + D2)

    hu_min, hu_max = _horizontal_range(centre, half, user)
    he_min, he_max = _horizontal_range(centre, half, e_hat)
    cu_min, cu_max = D / dist(hu_max), D / dist(hu_min)
    dmax_lo, dmax_hi = dist(he_min + r), dist(he_max + r)            # range of d_max(rho)
    dmin_lo = dist(np.maximum(he_min - r, 0.0))                     # range of d_min(rho)
    dmin_hi = dist(np.maximum(he_max - r, 0.0))
    clo_min, clo_max = D / dmax_hi, D / dmax_lo                     # range of c_lo(rho)
    chi_min, chi_max = D / dmin_hi, D / dmin_lo                     # range of c_hi(rho)

    def clamp0(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(0.0, lo), hi)

    diff_lo = clamp0(clo_min - cu_max, chi_min - cu_max)
    diff_hi = clamp0(clo_max - cu_min, chi_max - cu_min)
    # at the centre itself
    hu0 = np.hypot(*(centre - user).T)
    he0 = np.hypot(*(centre - e_hat).T)
    cu0 = D / dist(hu0)
    diff0 = clamp0(D / dist(he0 + r) - cu0, D / dist(np.maximum(he0 - r, 0.0)) - cu0)
    d_max = np.minimum(dmax_hi, np.maximum(dist(hu_max), dmin_hi))
    return ChosenEavesdropper(diff_lo, diff_hi, diff0, d_max,
                              float(sc.gamma_e_all[j]))


def _kappa(M: int, c0: list[np.ndarray], d_lo: list[np.ndarray], d_hi: list[np.ndarray],
           samples: int) -> np.ndarray:
    """Upper bound of ``sup lambda_max(G0^{-1} G)`` over steering vectors whose direction
    cosines differ from the first one's by ``delta_o in [d_lo[o], d_hi[o]]`` (o = 1 .. k-1),
    G0 the Gram matrix of the reference cosines ``c0``; (C,), inf where G0 is singular.

    G depends only on the differences ``c_o - c_0`` (Dirichlet kernels). They are sampled on
    a grid of ``samples`` points per axis (``samples**(k-1)`` points); between samples
    ``||G - G_s||_F <= pi M (M-1)/2 * sqrt(2 sum_{i<j} (s_i + s_j)^2)`` with ``s_o`` half the
    grid step of difference o (0 for the reference node), and ``lambda_max(G0^{-1} G) <=
    lambda_max(G0^{-1} G_s) + ||G - G_s||_F / lambda_min(G0)``.
    """
    k = len(c0)
    C = len(c0[0])
    m = np.arange(M)

    def gram(c: list[np.ndarray]) -> np.ndarray:
        ph = np.stack([np.exp(1j * np.pi * np.multiply.outer(ci, m)) for ci in c], axis=-1)
        return np.einsum("...mi,...mj->...ij", ph.conj(), ph)

    G0 = gram(c0)
    lam0 = np.linalg.eigvalsh(G0)[:, 0]
    ok = lam0 > 1e-9 * M
    W = np.linalg.inv(np.where(ok[:, None, None], G0, np.eye(k)))
    n = max(2, int(samples))
    axes = [np.linspace(0.0, 1.0, n)] * (k - 1)
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, k - 1)
    best = np.zeros(C)
    for g in grid:
        c = [np.zeros(C)] + [d_lo[o] + g[o] * (d_hi[o] - d_lo[o]) for o in range(k - 1)]
        lam = np.max(np.real(np.linalg.eigvals(W @ gram(c))), axis=1)
        best = np.maximum(best, lam)
    step = [np.zeros(C)] + [0.5 * (d_hi[o] - d_lo[o]) / (n - 1) for o in range(k - 1)]
    L = math.pi * M * (M - 1) / 2.0
    s2 = np.zeros(C)
    for i in range(k):
        for j in range(i + 1, k):
            s2 += 2.0 * (L * (step[i] + step[j])) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.maximum(best, 1.0) + np.sqrt(s2) / lam0
    return np.where(ok, kappa, np.inf)


def transport_kappa(sc: Scenario, centre: np.ndarray, half: np.ndarray, nodes: list,
                    samples: int = 17) -> np.ndarray:
    """Upper bound of ``sup_cell lambda_max(G0^{-1} G)`` for the steering vectors of ``nodes``
    (ground points, two or three; G0 at the cell centre), (C,); inf where G0 is singular.

    Over a cell each ``c_o = D / d_o`` lies in ``[D/d_o,max, D/d_o,min]`` (exact distance
    ranges), so each difference ``c_o - c_0`` in ``[lo_o - hi_0, hi_o - lo_0]``; `_kappa`
    bounds the supremum over those intervals.
    """
    D = sc.altitude_m
    c0, lo, hi = [], [], []
    for node in nodes:
        d0 = model.distance_m(centre, node, D)
        dmin, dmax = _distance_range(sc, centre, half, node)
        c0.append(D / d0)
        lo.append(D / dmax)
        hi.append(D / dmin)
    k = len(nodes)
    return _kappa(sc.antennas, c0, [lo[o] - hi[0] for o in range(1, k)],
                  [hi[o] - lo[0] for o in range(1, k)], samples)


def eavesdropper_kappa(sc: Scenario, centre: np.ndarray, half: np.ndarray,
                       ch: ChosenEavesdropper, samples: int = 17) -> np.ndarray:
    """`_kappa` of the pair {Phi_u, Phi_e(d_e(rho))} of a `ChosenEavesdropper`, reference the
    cell centre's pair; (C,)."""
    cu0 = sc.altitude_m / model.distance_m(centre, sc.user_m, sc.altitude_m)
    return _kappa(sc.antennas, [cu0, cu0 + ch.diff0], [ch.diff_lo], [ch.diff_hi], samples)


def relaxed_data(sc: Scenario, centre: np.ndarray, half: np.ndarray, ch: ChosenEavesdropper,
                 *, sensing_security: bool, kappa: np.ndarray) -> PositionData:
    """`PositionData` of the relaxed per-cell problem of one chosen eavesdropper (module
    docstring: the {Phi_u, Phi_e} transport, target floors dropped), basis at the centres.
    """
    M, P, D = sc.antennas, sc.p_max_w, sc.altitude_m
    g = math.sqrt(sc.beta0 / sc.noise_w)
    cu0 = D / model.distance_m(centre, sc.user_m, D)
    m = np.arange(M)
    phi_u = np.exp(1j * np.pi * np.multiply.outer(cu0, m))
    phi_e = np.exp(1j * np.pi * np.multiply.outer(cu0 + ch.diff0, m))
    Q = subspace.orthonormal_basis(np.stack([phi_u, phi_e], axis=2))
    du_min, _ = _distance_range(sc, centre, half, sc.user_m)

    def red(v: np.ndarray) -> np.ndarray:
        return np.einsum("kmr,km->kr", Q.conj(), v)

    sp_ = math.sqrt(P)
    u = sp_ * (g / du_min)[:, None] * red(phi_u)
    e = sp_ * (g / ch.d_max)[:, None] * red(phi_e)
    pe = (red(phi_e) * np.sqrt(P / (ch.gamma_e * ch.d_max**2))[:, None]
          if sensing_security else None)
    return PositionData(u, e[:, None], None, None if pe is None else pe[:, None],
                        np.asarray(kappa, float), None)


def crude_bound(sc: Scenario, centre: np.ndarray, half: np.ndarray) -> np.ndarray:
    """``log2(1 + g^2 M P / d_u,min^2)``: the user's rate with all power on it, (C,).

    Sound for any number of targets and eavesdroppers: ``SINR_e >= 0`` and the floors and
    caps only remove designs.
    """
    du_min, _ = _distance_range(sc, centre, half, sc.user_m)
    return np.log2(1.0 + sc.beta0 / sc.noise_w * sc.antennas * sc.p_max_w / du_min**2)


def band_bound(sc: Scenario, centre: np.ndarray, half: np.ndarray, ch: ChosenEavesdropper, *,
               sensing_security: bool, samples: int = 33, grid: int = 48) -> np.ndarray:
    """Bound of F* over cells where the user's and the chosen eavesdropper's steering vectors
    are close, (C,) bps/Hz. It needs no invertible Gram matrix, so it holds on the
    equidistance line.

    Proof. Keep one eavesdropper at its chosen point (`ChosenEavesdropper`: a relaxation) and
    drop the target floors (another). Let ``Delta >= ||Phi_u - Phi_e||`` over the cell and
    ``s = sqrt(P_max) Delta``. For a PSD X with ``lambda_max(X) <= P_max`` (both E = B + A_s
    and A_s), ``|Phi_u^H X Phi_u - Phi_e^H X Phi_e| <= ||X^(1/2)(Phi_u - Phi_e)||
    (||X^(1/2) Phi_u|| + ||X^(1/2) Phi_e||)``, so with ``mu = Phi_u^H E Phi_u``,
    ``nu = Phi_u^H A_s Phi_u`` the eavesdropper's forms obey ``Phi_e^H A_s Phi_e <=
    (sqrt(nu) + s)^2`` and ``Phi_e^H E Phi_e >= ((sqrt(mu) - s)^+)^2``. The ratio of (P2) is
    then at most ``R(mu, nu) = (1 + g_u mu)(1 + g_e (sqrt(nu) + s)^2) / ((1 + g_u nu)(1 + g_e
    ((sqrt(mu) - s)^+)^2))`` over ``0 <= nu <= mu <= mu_max`` (``mu_max = M P_max``, and
    ``(sqrt(cap) + s)^2`` with sensing security, the cap at the largest chosen distance),
    ``g_u`` the largest user gain and ``g_e`` the smallest eavesdropper gain over the cell
    (both monotone, module docstring). On a grid of ``[0, mu_max]``, every factor of R is
    monotone in mu or nu, so each grid box is bounded by the numerator at its upper corner
    over the denominator at its lower corner.

    ``Delta^2 = 2M - 2 Re D(c_e - c_u)`` (Dirichlet kernel) is maximized over the interval of
    ``c_e - c_u`` by sampling, plus ``2 L s'`` between samples (``|D'| <= L = pi M(M-1)/2``,
    s' half the step).
    """
    M, P = sc.antennas, sc.p_max_w
    g2 = sc.beta0 / sc.noise_w
    du_min, _ = _distance_range(sc, centre, half, sc.user_m)
    lo, hi = ch.diff_lo, ch.diff_hi
    m = np.arange(M)
    n = max(2, int(samples))
    worst = np.zeros(len(centre))
    for f in np.linspace(0.0, 1.0, n):
        delta = lo + f * (hi - lo)
        Dk = np.sum(np.exp(1j * np.pi * np.multiply.outer(delta, m)), axis=-1)
        worst = np.maximum(worst, 2.0 * M - 2.0 * np.real(Dk))
    L = math.pi * M * (M - 1) / 2.0
    d2 = worst + 2.0 * L * 0.5 * (hi - lo) / (n - 1)
    s = math.sqrt(P) * np.sqrt(np.maximum(d2, 0.0))                   # (C,)
    gu = g2 / du_min**2
    ge = g2 / ch.d_max**2
    mu_max = np.full(len(centre), M * P)
    if sensing_security:
        mu_max = np.minimum(mu_max, (math.sqrt(ch.gamma_e) * ch.d_max + s) ** 2)
    q = np.linspace(0.0, 1.0, int(grid) + 1)[None, :] * mu_max[:, None]   # (C, G+1)
    lo_q, hi_q = q[:, :-1], q[:, 1:]
    # mu box j (axis 1), nu box i (axis 2); boxes with nu_lo > mu_hi are empty (nu <= mu)
    num = (1.0 + gu[:, None, None] * hi_q[:, :, None]) * (
        1.0 + ge[:, None, None] * (np.sqrt(hi_q[:, None, :]) + s[:, None, None]) ** 2)
    den = (1.0 + gu[:, None, None] * lo_q[:, None, :]) * (
        1.0 + ge[:, None, None] * np.maximum(np.sqrt(lo_q[:, :, None]) - s[:, None, None],
                                             0.0) ** 2)
    ratio = np.where(lo_q[:, None, :] <= hi_q[:, :, None], num / den, 0.0)
    return np.log2(np.maximum(ratio.max(axis=(1, 2)), 1.0))


def cell_bounds(sc: Scenario, centre: np.ndarray, half: np.ndarray, *, sensing_security: bool,
                rel_tol: float, max_rounds: int = 8) -> tuple[np.ndarray, int]:
    """Sound upper bounds of F* over square cells, (C,) bps/Hz; and the SDPs solved.

    The smallest of: `crude_bound`; per eavesdropper j, `band_bound` and the {Phi_u, Phi_e}
    transport (module docstring) with eavesdropper j alone at its `ChosenEavesdropper`
    point. Each is a bound of the worst-case F*: the worst over every eavesdropper and disk
    is at least eavesdropper j's rate at one point of its disk (``R_u - max_j R_e,j <=
    R_u - R_e,j``), keeping only j's cap at that point and dropping the floors removes
    constraints, and a maximum over fewer constraints is no smaller. So the minimum over j of
    the bounds is one too.
    """
    best = crude_bound(sc, centre, half)
    sdps = 0
    for j in range(sc.n_eavesdroppers):
        ch = chosen_eavesdropper(sc, centre, half, j)
        best = np.minimum(best, band_bound(sc, centre, half, ch,
                                           sensing_security=sensing_security))
        # the {u, t, e} transport would keep a floor but its G0 is nearly singular wherever
        # the target's steering vector is close to the span of the other two (kappa in the
        # hundreds even for 1 m cells in the paper scenario): only {u, e} is used
        kappa = eavesdropper_kappa(sc, centre, half, ch)
        use = np.flatnonzero(kappa <= KAPPA_MAX)
        if len(use) == 0:
            continue
        data = relaxed_data(sc, centre[use], half[use], ch.take(use),
                            sensing_security=sensing_security, kappa=kappa[use])
        feasible = max_target_ratio(data) >= 1.0 - VERIFY_RTOL      # no floor: always
        # relaxed by the verifier's tolerance: no design the verifier accepts exceeds it
        opt = certified_optimum(data, rel_tol=rel_tol, abs_tol=rel_tol, margin=-VERIFY_RTOL,
                                feasible=feasible, max_rounds=max_rounds, initial_points=4)
        sdps += opt.sdps
        up = np.where(feasible, opt.upper, best[use])
        best[use] = np.minimum(best[use], np.where(np.isfinite(up) | (up < 0), up, best[use]))
    return np.maximum(best, 0.0), sdps


# --------------------------------------------------------------------------- the cell DP
def _links(cells: CellSet, V: float) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (i, j) of cells whose squares are at most V apart (both orders, and i == j)."""
    tree = cKDTree(cells.centre)
    reach = V + 2.0 * math.sqrt(2.0) * float(np.max(cells.half))
    pairs = tree.query_pairs(reach, output_type="ndarray")
    i = np.concatenate([pairs[:, 0], pairs[:, 1], np.arange(len(cells.half))])
    j = np.concatenate([pairs[:, 1], pairs[:, 0], np.arange(len(cells.half))])
    d = np.abs(cells.centre[i] - cells.centre[j])
    gap = np.maximum(d - (cells.half[i] + cells.half[j])[:, None], 0.0)
    ok = np.hypot(gap[:, 0], gap[:, 1]) <= V * (1.0 + 1e-12)
    return i[ok], j[ok]


def _slot_masks(sc: Scenario, cells: CellSet) -> np.ndarray:
    """(N, C) bool: cell may hold the UAV at slot n (0-based; slots 0 and N-1 are fixed)."""
    N, V = sc.slots, sc.v_step_m
    start, end = np.asarray(sc.start_m), np.asarray(sc.end_m)

    def mind(p: np.ndarray) -> np.ndarray:
        d = np.maximum(np.abs(cells.centre - p) - cells.half[:, None], 0.0)
        return np.hypot(d[:, 0], d[:, 1])

    ds, de = mind(start), mind(end)
    n = np.arange(N)[:, None]
    tol = 1e-9 * V
    return (ds[None] <= n * V + tol) & (de[None] <= (N - 1 - n) * V + tol)


def cell_dp(sc: Scenario, cells: CellSet) -> tuple[float, np.ndarray, list[int]]:
    """Best linked sequence of cell bounds over the interior slots.

    Returns
    -------
    total : float
        Its sum (bps/Hz, over the N-2 interior slots); ``-inf`` when none exists.
    through : (C,) float
        For each cell, the best sum of a sequence that uses it at some slot.
    path : list of int
        The cells of the best sequence, slot 2 .. N-1.
    """
    N = sc.slots
    C = len(cells.half)
    if N <= 2:
        return 0.0, np.zeros(C), []
    i, j = _links(cells, sc.v_step_m)
    masks = _slot_masks(sc, cells)
    U = cells.upper

    def step(prev: np.ndarray, src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        vals = prev[src]
        best = np.full(C, -np.inf)
        arg = np.full(C, -1)
        np.maximum.at(best, dst, vals)
        hit = vals >= best[dst]
        arg[dst[hit]] = src[hit]
        return best, arg

    fwd = np.full((N, C), -np.inf)
    back_arg = np.full((N, C), -1)
    fwd[1] = np.where(masks[1], U, -np.inf)
    for n in range(2, N - 1):
        best, arg = step(fwd[n - 1], i, j)
        fwd[n] = np.where(masks[n], best + U, -np.inf)
        back_arg[n] = arg
    bwd = np.full((N, C), -np.inf)
    bwd[N - 2] = np.where(masks[N - 2], U, -np.inf)
    for n in range(N - 3, 0, -1):
        best, _ = step(bwd[n + 1], j, i)
        bwd[n] = np.where(masks[n], best + U, -np.inf)
    final = fwd[N - 2]
    k = int(np.argmax(final))
    total = float(final[k])
    path = [k]
    for n in range(N - 2, 1, -1):
        k = int(back_arg[n, k])
        path.append(k)
    path.reverse()
    through = np.max(fwd[1:N - 1] + bwd[1:N - 1] - U[None], axis=0)
    return total, through, path


def split(cells: CellSet, which: np.ndarray) -> tuple[CellSet, np.ndarray, np.ndarray]:
    """Split the cells ``which`` in four; returns the new set, the children's indices and
    their parents' bounds (children come last)."""
    keep = np.ones(len(cells.half), bool)
    keep[which] = False
    q = cells.half[which] / 2.0
    offs = np.array([[-1, -1], [-1, 1], [1, -1], [1, 1]], float)
    child_c = (cells.centre[which][:, None, :] + offs[None] * q[:, None, None]).reshape(-1, 2)
    child_h = np.repeat(q, 4)
    parent_u = np.repeat(cells.upper[which], 4)
    new = CellSet(np.concatenate([cells.centre[keep], child_c]),
                  np.concatenate([cells.half[keep], child_h]),
                  np.concatenate([cells.upper[keep], parent_u]))
    idx = np.arange(int(keep.sum()), len(new.half))
    return new, idx, parent_u


def branch_and_bound(sc: Scenario, *, sensing_security: bool, incumbent: float,
                     end_bounds: float, cell_m: float, rel_tol: float, gap_tol: float,
                     deadline: float, max_split: int = 150,
                     progress: Callable[[float, int], None] | None = None) -> dict:
    """Upper bound of (P1) by the cell DP with refinement until ``gap <= gap_tol * value`` or
    the deadline (`time.perf_counter` seconds).

    Parameters
    ----------
    incumbent : float
        Average secrecy rate of the best verified design (bps/Hz).
    end_bounds : float
        Sum of the upper bounds of F* at rho_I and rho_F (the fixed slots), bps/Hz.
    cell_m : float
        Side of the initial cells, metres.

    Returns
    -------
    dict with ``bound`` (bps/Hz), ``complete`` (gap reached), ``cells``, ``cells_evaluated``,
    ``sdps``, ``rounds``, ``history`` (bound per round).
    """
    N = sc.slots
    start, end = np.asarray(sc.start_m), np.asarray(sc.end_m)
    h = float(cell_m)
    centre0 = 0.5 * (start + end)
    a = 0.5 * sc.max_path_m + h
    xs = start[0] + h * np.arange(-np.ceil((start[0] - centre0[0] + a) / h),
                                  np.ceil((centre0[0] + a - start[0]) / h) + 1)
    ys = start[1] + h * np.arange(-np.ceil((start[1] - centre0[1] + a) / h),
                                  np.ceil((centre0[1] + a - start[1]) / h) + 1)
    gx, gy = np.meshgrid(xs, ys)
    centre = np.stack([gx.ravel(), gy.ravel()], axis=1)
    half = np.full(len(centre), h / 2.0)
    # keep cells reachable at some interior slot: within the ellipse (distance sum)
    probe = CellSet(centre, half, np.zeros(len(centre)))
    masks = _slot_masks(sc, probe)
    keep = masks[1:N - 1].any(axis=0)
    centre, half = centre[keep], half[keep]
    t_start = time.perf_counter()
    upper, sdps = cell_bounds(sc, centre, half, sensing_security=sensing_security,
                              rel_tol=rel_tol)
    cells = CellSet(centre, half, upper)
    t_first = time.perf_counter() - t_start
    evaluated = len(half)
    history: list[float] = []
    rounds = 0
    bound = math.inf
    complete = False
    while True:
        total, through, path = cell_dp(sc, cells)
        bound = max(incumbent, (total + end_bounds) / N) if np.isfinite(total) else incumbent
        history.append(bound)
        if progress is not None:
            progress(bound, len(cells.half))
        if bound - incumbent <= gap_tol * max(incumbent, 1e-9):
            complete = True
            break
        if time.perf_counter() >= deadline:
            break
        # drop cells that cannot carry a sequence better than the incumbent
        alive = through + end_bounds > incumbent * N * (1.0 + 1e-12)
        cells = CellSet(cells.centre[alive], cells.half[alive], cells.upper[alive])
        through = through[alive]
        if len(cells.half) == 0:
            bound, complete = incumbent, True
            history.append(bound)
            break
        # split the cells of the best sequences (largest through-value first)
        order = np.argsort(-through)
        # as many splits as the remaining time allows, at the measured cost per cell
        left_s = deadline - time.perf_counter()
        per_cell = (time.perf_counter() - t_start) / max(evaluated, 1)
        n_split = int(min(max_split, len(order), max(1, left_s / (4.0 * per_cell))))
        cut = total - 0.5 * (total + end_bounds - incumbent * N)
        which = order[:n_split][through[order[:n_split]] >= cut]
        if len(which) == 0:
            which = order[:1]
        cells, idx, parent = split(cells, which)
        up, k = cell_bounds(sc, cells.centre[idx], cells.half[idx],
                            sensing_security=sensing_security, rel_tol=rel_tol)
        sdps += k
        evaluated += len(idx)
        cells.upper[idx] = np.minimum(up, parent)
        rounds += 1
    return {"bound": float(bound), "complete": bool(complete), "cells": int(len(cells.half)),
            "initial_cells_s": t_first,
            "cells_evaluated": int(evaluated), "sdps": int(sdps), "rounds": int(rounds),
            "history": [float(v) for v in history],
            "min_cell_m": float(2.0 * np.min(cells.half)) if len(cells.half) else 0.0}
