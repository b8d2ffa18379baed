"""An upper bound of (P1): cell bounds of F* and a DP over cells (branch and bound).

Cell bound (transport; proof)
-----------------------------
Let a cell be the square ``C`` with centre ``rho0`` and half side ``s``. For rho in C write
``Phi(rho) = [Phi_u, Phi_t, Phi_e]`` (M x 3) and ``G = Phi^H Phi``; ``Phi0 = Phi(rho0)``,
``G0 = G(rho0)`` (invertible). The map ``T^H = Phi G0^{-1} Phi0^H`` satisfies
``T^H Phi0 = Phi``, so any design X at rho is carried to ``X0 = T X T^H`` at rho0 with
*the same* quadratic forms ``Phi_o(rho0)^H X0 Phi_o(rho0) = Phi_o(rho)^H X Phi_o(rho)`` and
power ``tr X0 <= ||T||^2 tr X``, ``||T||^2 = lambda_max(G0^{-1} G)``. The scalars of (P2) move
monotonically with the distances: the user's gain ``g^2/d_u^2`` raises the objective, the
eavesdropper's lowers it (``(1 + g a)/(1 + g e)`` with ``a <= e`` decreases in g), the floor
``Gamma_t d_t^2`` and the cap ``Gamma_e d_e^2`` relax at ``d_t,min`` and ``d_e,max``. Hence

    sup_{rho in C} F*(rho) <= F*_relaxed(rho0)

where the relaxed problem has the centre's steering vectors, power ``kappa P_max`` with
``kappa >= sup_C lambda_max(G0^{-1} G)``, the user gain at ``d_u,min``, the eavesdropper gain at
``d_e,max``, floor at ``d_t,min`` and cap at ``d_e,max`` (distances over the square, exact).
It is solved by the same certified t-search (`position.certified_optimum`, upper side) with
no constraint tightening.

``kappa``: every entry of G is a Dirichlet kernel ``D(c_j - c_i) = sum_m exp(j pi m
(c_j - c_i))`` of the differences of ``c_o = D/d_o``, Lipschitz with constant
``pi M (M-1) / 2``; over C each ``c_o`` lies in ``[D/d_o,max, D/d_o,min]``. So
``||G - G0||_F <= pi M (M-1)/2 * sqrt(2 sum_{i<j} (dc_i + dc_j)^2)`` with dc_o the largest
deviation of c_o from its centre value, and ``lambda_max(G0^{-1} G) <= 1 + ||G - G0||_F /
lambda_min(G0)``.

Near a point where two steering vectors coincide, G0 is (nearly) singular and kappa large.
Two further sound bounds are used there (the smallest of the three is kept):

* transport of ``{Phi_u, Phi_e}`` only, with the target floor (13c) dropped (a relaxation);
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

from nlp_isac import model
from nlp_isac.globalopt.position import PositionData, certified_optimum, max_target_ratio
from nlp_isac.result import VERIFY_RTOL
from nlp_isac.scenario import Scenario

__all__ = ["CellSet", "cell_bounds", "cell_dp", "relaxed_data", "transport_kappa"]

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


def _distance_range(sc: Scenario, centre: np.ndarray, half: np.ndarray, node: tuple[float, float]
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Exact min and max UAV-node distance over squares, (C,) each, metres."""
    dx = np.abs(centre[:, 0] - node[0])
    dy = np.abs(centre[:, 1] - node[1])
    D2 = sc.altitude_m**2
    d_min = np.sqrt(np.maximum(dx - half, 0.0) ** 2 + np.maximum(dy - half, 0.0) ** 2 + D2)
    d_max = np.sqrt((dx + half) ** 2 + (dy + half) ** 2 + D2)
    return d_min, d_max


def transport_kappa(sc: Scenario, centre: np.ndarray, half: np.ndarray, nodes: list,
                    samples: int = 17) -> np.ndarray:
    """Upper bound of ``sup_cell lambda_max(G0^{-1} G)`` for the steering vectors of ``nodes``
    (two or three), (C,); inf where G0 is singular.

    G depends on the cell position only through the differences ``c_j - c_0`` of
    ``c_o = D / d_o`` (Dirichlet kernels), each confined to an interval computable from the
    exact distance ranges. The differences are sampled on a grid of ``samples`` points per axis
    (``samples**(k-1)`` points); between samples ``||G - G_s||_F <= pi M (M-1)/2 *
    sqrt(2 sum_{i<j} (s_i + s_j)^2)`` with ``s_o`` half the grid step of difference o (0 for
    the reference node), and ``lambda_max(G0^{-1} G) <= lambda_max(G0^{-1} G_s) +
    ||G - G_s||_F / lambda_min(G0)``.
    """
    D, M = sc.altitude_m, sc.antennas
    k = len(nodes)
    c0, lo, hi = [], [], []
    for node in nodes:
        d0 = model.distance_m(centre, node, D)
        dmin, dmax = _distance_range(sc, centre, half, node)
        c0.append(D / d0)
        lo.append(D / dmax)
        hi.append(D / dmin)
    m = np.arange(M)

    def gram(c: list[np.ndarray]) -> np.ndarray:
        ph = np.stack([np.exp(1j * np.pi * np.multiply.outer(ci, m)) for ci in c], axis=-1)
        return np.einsum("...mi,...mj->...ij", ph.conj(), ph)

    G0 = gram(c0)
    lam0 = np.linalg.eigvalsh(G0)[:, 0]
    ok = lam0 > 1e-9 * M
    W = np.linalg.inv(np.where(ok[:, None, None], G0, np.eye(k)))
    # differences relative to node 0: delta_o = c_o - c_0 in [lo_o - hi_0, hi_o - lo_0]
    d_lo = [lo[o] - hi[0] for o in range(1, k)]
    d_hi = [hi[o] - lo[0] for o in range(1, k)]
    n = max(2, int(samples))
    axes = [np.linspace(0.0, 1.0, n)] * (k - 1)
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, k - 1)
    best = np.zeros(len(centre))
    for g in grid:
        c = [np.zeros(len(centre))] + [d_lo[o] + g[o] * (d_hi[o] - d_lo[o])
                                        for o in range(k - 1)]
        lam = np.max(np.real(np.linalg.eigvals(W @ gram(c))), axis=1)
        best = np.maximum(best, lam)
    step = [np.zeros(len(centre))] + [0.5 * (d_hi[o] - d_lo[o]) / (n - 1) for o in range(k - 1)]
    L = math.pi * M * (M - 1) / 2.0
    s2 = np.zeros(len(centre))
    for i in range(k):
        for j in range(i + 1, k):
            s2 += 2.0 * (L * (step[i] + step[j])) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.maximum(best, 1.0) + np.sqrt(s2) / lam0
    return np.where(ok, kappa, np.inf)


def relaxed_data(sc: Scenario, centre: np.ndarray, half: np.ndarray, *, sensing_security: bool,
                 floor: bool, kappa: np.ndarray) -> PositionData:
    """`PositionData` of the relaxed per-cell problem (module docstring), basis at the centres.

    ``floor=False`` drops the target floor (13c) (the ``{Phi_u, Phi_e}`` transport).
    """
    M, P = sc.antennas, sc.p_max_w
    g = math.sqrt(sc.beta0 / sc.noise_w)
    lk = model.links(sc, centre)
    stacked = np.stack([lk.phi_u, lk.phi_t, lk.phi_e], axis=2)
    if M <= 3:
        Q = np.broadcast_to(np.eye(M, dtype=complex), (len(centre), M, M))
    else:
        Q, _ = np.linalg.qr(stacked)
    du_min, _ = _distance_range(sc, centre, half, sc.user_m)
    dt_min, _ = _distance_range(sc, centre, half, sc.target_m)
    _, de_max = _distance_range(sc, centre, half, sc.eavesdropper_m)

    def red(v: np.ndarray) -> np.ndarray:
        return np.einsum("kmr,km->kr", Q.conj(), v)

    sp_ = math.sqrt(P)
    u = sp_ * (g / du_min)[:, None] * red(lk.phi_u)
    e = sp_ * (g / de_max)[:, None] * red(lk.phi_e)
    pt = red(lk.phi_t) * np.sqrt(P / (sc.gamma_t * dt_min**2))[:, None] if floor else None
    pe = (red(lk.phi_e) * np.sqrt(P / (sc.gamma_e * de_max**2))[:, None]
          if sensing_security else None)
    return PositionData(u, e, pt, pe, np.asarray(kappa, float), None)


def crude_bound(sc: Scenario, centre: np.ndarray, half: np.ndarray) -> np.ndarray:
    """``log2(1 + g^2 M P / d_u,min^2)``: the user's rate with all power on it, (C,)."""
    du_min, _ = _distance_range(sc, centre, half, sc.user_m)
    return np.log2(1.0 + sc.beta0 / sc.noise_w * sc.antennas * sc.p_max_w / du_min**2)


def band_bound(sc: Scenario, centre: np.ndarray, half: np.ndarray, *, sensing_security: bool,
               samples: int = 33, grid: int = 48) -> np.ndarray:
    """Bound of F* over cells where the user's and eavesdropper's steering vectors are close,
    (C,) bps/Hz. It needs no invertible Gram matrix, so it holds on the equidistance line.

    Proof. Let ``Delta >= ||Phi_u - Phi_e||`` over the cell and ``s = sqrt(P_max) Delta``. For
    a PSD X with ``lambda_max(X) <= P_max`` (both E = B + A_s and A_s),
    ``|Phi_u^H X Phi_u - Phi_e^H X Phi_e| <= ||X^(1/2)(Phi_u - Phi_e)|| (||X^(1/2) Phi_u|| +
    ||X^(1/2) Phi_e||)``, so with ``mu = Phi_u^H E Phi_u``, ``nu = Phi_u^H A_s Phi_u`` the
    eavesdropper's forms obey ``Phi_e^H A_s Phi_e <= (sqrt(nu) + s)^2`` and
    ``Phi_e^H E Phi_e >= ((sqrt(mu) - s)^+)^2``. The ratio of (P2) is then at most
    ``R(mu, nu) = (1 + g_u mu)(1 + g_e (sqrt(nu) + s)^2) / ((1 + g_u nu)(1 + g_e ((sqrt(mu)
    - s)^+)^2))`` over ``0 <= nu <= mu <= mu_max`` (``mu_max = M P_max``, and
    ``(sqrt(cap) + s)^2`` with sensing security), ``g_u`` the largest user gain and ``g_e``
    the smallest eavesdropper gain over the cell (both monotone, module docstring). On a grid
    of ``[0, mu_max]``, every factor of R is monotone in mu or nu, so each grid box is bounded
    by the numerator at its upper corner over the denominator at its lower corner.

    ``Delta^2 = 2M - 2 Re D(c_e - c_u)`` (Dirichlet kernel) is maximized over the interval of
    ``c_e - c_u`` by sampling, plus ``2 L s'`` between samples (``|D'| <= L = pi M(M-1)/2``,
    s' half the step).
    """
    D, M, P = sc.altitude_m, sc.antennas, sc.p_max_w
    g2 = sc.beta0 / sc.noise_w
    du_min, du_max = _distance_range(sc, centre, half, sc.user_m)
    de_min, de_max = _distance_range(sc, centre, half, sc.eavesdropper_m)
    lo = D / de_max - D / du_min
    hi = D / de_min - D / du_max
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
    ge = g2 / de_max**2
    mu_max = np.full(len(centre), M * P)
    if sensing_security:
        mu_max = np.minimum(mu_max, (math.sqrt(sc.gamma_e) * de_max + s) ** 2)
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

    ``-inf`` marks a cell in which no design meets the thresholds (the relaxed problem is
    infeasible).
    """
    C = len(centre)
    best = np.minimum(crude_bound(sc, centre, half),
                      band_bound(sc, centre, half, sensing_security=sensing_security))
    sdps = 0
    # the {u, t, e} transport keeps the floor but its G0 is nearly singular wherever the
    # target's steering vector is close to the span of the other two (kappa in the hundreds
    # even for 1 m cells in the paper scenario); it is used only for cells the {u, e}
    # transport leaves loose
    k2 = transport_kappa(sc, centre, half, [sc.user_m, sc.eavesdropper_m])
    infeasible = np.zeros(C, bool)
    for floor, kappa in ((False, k2),):
        use = np.flatnonzero(kappa <= KAPPA_MAX)
        if len(use) == 0:
            continue
        data = relaxed_data(sc, centre[use], half[use], sensing_security=sensing_security,
                            floor=floor, kappa=kappa[use])
        feasible = max_target_ratio(data) >= 1.0 - VERIFY_RTOL
        if floor:
            infeasible[use[~feasible]] = True
        # relaxed by the verifier's tolerance: no design the verifier accepts exceeds it
        opt = certified_optimum(data, rel_tol=rel_tol, abs_tol=rel_tol, margin=-VERIFY_RTOL,
                                feasible=feasible, max_rounds=max_rounds, initial_points=4)
        sdps += opt.sdps
        up = np.where(feasible, opt.upper, best[use])
        best[use] = np.minimum(best[use], np.where(np.isfinite(up) | (up < 0), up, best[use]))
    best = np.where(infeasible, -np.inf, np.maximum(best, 0.0))
    return best, sdps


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
