"""An upper bound of (P1): cell bounds of F* and a DP over cells (branch and bound).

`cell_bounds` bounds F* over square cells of UAV positions: one eavesdropper kept at one
chosen point of its disk (`ChosenEavesdropper`), the floors dropped, and every design in the
cell carried to a reference pair of steering vectors by a phase-aligned transport that costs
at most ``kappa P_max`` of power (`aligned_transport`, over the cell's rigorous cosine range
`cosine_range`); the bound is the certified t-search of that relaxed problem
(`nlp_isac.methods.globalopt.position.certified_optimum`). `cell_dp` links cells of
consecutive slots at most V_max apart and returns the best linked sequence of bounds, an
upper bound of N times (P1); `branch_and_bound` splits the cells on near-optimal sequences
and ends with the pixel DP (`nlp_isac.methods.globalopt.pixels`). The proofs:
``docs/design/proofs.md``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence

import numpy as np
from scipy.spatial import cKDTree

from nlp_isac.core.result import VERIFY_RTOL
from nlp_isac.core.scenario import Scenario
from nlp_isac.methods.globalopt.pixels import pass_seconds, pixel_bound, pixel_costs
from nlp_isac.methods.globalopt.position import PositionData, certified_optimum
from nlp_isac.model import kernels

#: `ipm.solve_batch` tail fraction of the cell bounds (only their dual points matter).
IPM_TAIL = 5e-3
#: Under a wall-clock cap (`Work.deadline`), the share of the time that the last step, the
#: pixel DP (`pixels.pixel_bound`), may take: it runs on the finest pixels that fit.
PIXEL_SHARE = 0.15

__all__ = ["CellBoundFn", "CellSet", "ChosenEavesdropper", "Work", "aligned_transport",
           "branch_and_bound", "cell_bounds", "cell_dp", "chosen_eavesdropper", "cosine_range",
           "difference_range", "dirichlet_abs", "f_star_bounds", "relaxed_data", "summed_bounds"]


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


def _cosine_gradient_box(sc: Scenario, centre: np.ndarray, half: np.ndarray,
                         node: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Componentwise interval of ``grad c(rho) = -D (rho - o) / d_o(rho)^3`` over squares,
    ``c = D / d_o`` the ULA's direction cosine of the ground point o: (lo (C, 2), hi (C, 2)).

    Over the square each component ``x - o_x`` lies in ``[x_c - h - o_x, x_c + h - o_x]`` and
    ``d_o`` in its exact range (`_distance_range`); a quotient ``X / d^3`` with ``d > 0`` is
    at least the smaller of ``X_lo / d_min^3`` and ``X_lo / d_max^3`` and at most the larger of
    ``X_hi / d_min^3`` and ``X_hi / d_max^3`` (the box of both, which contains their joint
    range)."""
    D = sc.altitude_m
    node = np.asarray(node, float)
    d_lo, d_hi = _distance_range(sc, centre, half, node)
    x_lo = centre - half[:, None] - node
    x_hi = centre + half[:, None] - node
    a3, b3 = (d_lo**3)[:, None], (d_hi**3)[:, None]
    q_lo = np.minimum(x_lo / a3, x_lo / b3)
    q_hi = np.maximum(x_hi / a3, x_hi / b3)
    return -D * q_hi, -D * q_lo


def difference_range(sc: Scenario, centre: np.ndarray, half: np.ndarray, node: np.ndarray,
                     ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigorous range of the direction-cosine difference ``delta(rho) = D/d_node - D/d_ref``
    over squares, (C,) each: the intersection of two enclosures.

    * *Decoupled*: ``[D/d_node,max - D/d_ref,min, D/d_node,min - D/d_ref,max]`` from the exact
      distance ranges (each term at its own extreme, which the other need not share).
    * *Centred* (mean value theorem): delta is smooth, so for rho in the square of centre
      r_c and half side h, ``delta(rho) - delta(r_c) = grad delta(xi) . (rho - r_c)`` at a
      point xi of the segment (in the square), hence ``|delta(rho) - delta(r_c)| <= h (G_x +
      G_y)`` with ``G_i`` the largest ``|d delta / d x_i|`` over the square, bounded by the
      componentwise intervals of the two gradients (`_cosine_gradient_box`). Where the two
      gradients point the same way (a UAV on one side of both nodes) they cancel, and this
      is several times narrower than the decoupled range.

    Both contain the range, so their intersection does; the round-off of either is covered
    by a pad of 1e-12 times the terms' size on both sides.
    """
    D = sc.altitude_m
    node, ref = np.asarray(node, float), np.asarray(ref, float)
    dn_min, dn_max = _distance_range(sc, centre, half, node)
    dr_min, dr_max = _distance_range(sc, centre, half, ref)
    lo = D / dn_max - D / dr_min
    hi = D / dn_min - D / dr_max
    gn_lo, gn_hi = _cosine_gradient_box(sc, centre, half, node)
    gr_lo, gr_hi = _cosine_gradient_box(sc, centre, half, ref)
    g = np.maximum(np.abs(gn_lo - gr_hi), np.abs(gn_hi - gr_lo))          # (C, 2)
    zero = np.zeros(len(half))
    dn_c, _ = _distance_range(sc, centre, zero, node)
    dr_c, _ = _distance_range(sc, centre, zero, ref)
    mid = D / dn_c - D / dr_c
    reach = half * (g[:, 0] + g[:, 1])
    pad = 1e-12 * (D / dn_c + D / dr_c + reach)
    return np.maximum(lo, mid - reach) - pad, np.minimum(hi, mid + reach) + pad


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
    (maxima and minima over the cell, exact). With radius 0 this is the estimated position,
    the difference is ``D/d_e - D/d_u`` itself, and its interval is `difference_range`'s
    (the same decoupled one intersected with a centred one).

    Attributes
    ----------
    diff_lo, diff_hi : (C,) float
        Interval of ``c_e - c_u`` over the cell.
    d_max : (C,) float
        Upper bound of ``d_e(rho)`` over the cell, metres.
    gamma_e : float
        The eavesdropper's cap constant Gamma_e.
    """

    diff_lo: np.ndarray
    diff_hi: np.ndarray
    d_max: np.ndarray
    gamma_e: float

    def take(self, idx: np.ndarray) -> ChosenEavesdropper:
        return ChosenEavesdropper(self.diff_lo[idx], self.diff_hi[idx], self.d_max[idx],
                                  self.gamma_e)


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
    if r == 0.0:  # c_e - c_u itself: its centred enclosure too (`difference_range`)
        diff_lo, diff_hi = difference_range(sc, centre, half, e_hat, user)
    d_max = np.minimum(dmax_hi, np.maximum(dist(hu_max), dmin_hi))
    return ChosenEavesdropper(diff_lo, diff_hi, d_max, float(sc.gamma_e_all[j]))


def dirichlet_abs(delta: np.ndarray, M: int) -> np.ndarray:
    """``|D(delta)| = |sum_m exp(j pi m delta)|`` (m = 0 .. M-1), the modulus of the inner
    product of two steering vectors whose direction cosines differ by delta, |delta| < 1
    (`nlp_isac.model.kernels.dirichlet_magnitude`); same shape as delta."""
    return np.abs(kernels.dirichlet_magnitude(np.pi * np.asarray(delta, float), M))


def cosine_range(M: int, d_lo: np.ndarray, d_hi: np.ndarray, *, samples: int = 33,
                 max_samples: int = 2049) -> tuple[np.ndarray, np.ndarray]:
    """Rigorous range ``[c_lo, c_hi]`` of ``c = |D(delta)| / M`` over ``delta in [d_lo,
    d_hi]``, (C,) each: the cosine of the angle between the user's and the eavesdropper's
    steering vectors over a cell.

    ``|D|`` is Lipschitz with constant ``L = pi M (M - 1) / 2`` (``|D'| <= pi sum_m m``), so
    between samples of spacing ``2 s`` it is within ``L s`` of the nearest sample. The
    number of samples grows with ``L (d_hi - d_lo)`` (at least ``samples``, at most
    ``max_samples``) so that the remainder stays near ``1e-4``; the remainder is added
    whatever the count.
    """
    d_lo = np.asarray(d_lo, float)
    d_hi = np.asarray(d_hi, float)
    L = math.pi * M * (M - 1) / 2.0
    width = np.maximum(d_hi - d_lo, 0.0)
    want = np.ceil(L * float(np.max(width, initial=0.0)) / (2e-4 * M)) + 1
    n = int(min(max(samples, want), max_samples))
    f = np.linspace(0.0, 1.0, n)
    absd = dirichlet_abs(d_lo[:, None] + f[None, :] * width[:, None], M) / M     # (C, n)
    rem = L * 0.5 * width / (n - 1) / M
    return (np.clip(absd.min(axis=1) - rem, 0.0, 1.0),
            np.clip(absd.max(axis=1) + rem, 0.0, 1.0))


def aligned_transport(c_lo: np.ndarray, c_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reference cosine ``c0`` and power factor ``kappa`` of the transport of a cell whose
    steering-vector cosine lies in ``[c_lo, c_hi]``, (C,) each (``docs/design/proofs.md``).

    ``kappa(c0) = max((1 + c_hi) / (1 + c0), (1 - c_lo) / (1 - c0))``: the first term
    decreases and the second increases in c0, so the smallest kappa is where they are equal,
    ``c0 = (c_lo + c_hi) / (2 + c_hi - c_lo)`` (inside ``[c_lo, c_hi]``; 1 when both are).
    """
    c_lo = np.asarray(c_lo, float)
    c_hi = np.asarray(c_hi, float)
    c0 = np.clip((c_lo + c_hi) / (2.0 + c_hi - c_lo), c_lo, c_hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        second = np.where(c0 < 1.0, (1.0 - c_lo) / (1.0 - c0), 1.0)
    return c0, np.maximum(np.maximum((1.0 + c_hi) / (1.0 + c0), second), 1.0)


def relaxed_data(sc: Scenario, du_min: np.ndarray, ch: ChosenEavesdropper, c0: np.ndarray,
                 kappa: np.ndarray, *, sensing_security: bool) -> PositionData:
    """`PositionData` of the relaxed per-cell problem of one chosen eavesdropper (module
    docstring: the phase-aligned {Phi_u, Phi_e} transport, target floors dropped).

    In the orthonormal basis of the reference pair, ``Phi_u = sqrt(M) (1, 0)`` and ``Phi_e =
    sqrt(M) (c0, sqrt(1 - c0^2))``; the user's gain at ``du_min``, the eavesdropper's gain and
    cap at ``ch.d_max``, the power ``kappa`` (units of P_max).
    """
    M, P = sc.antennas, sc.p_max_w
    g = math.sqrt(sc.beta0 / sc.noise_w)
    C = len(c0)
    sM = math.sqrt(M)
    phi_u = np.zeros((C, 2))                    # real: the batched SDPs run in real arithmetic
    phi_u[:, 0] = sM
    phi_e = np.stack([sM * c0, sM * np.sqrt(np.maximum(1.0 - c0**2, 0.0))], axis=1)
    sp_ = math.sqrt(P)
    u = sp_ * (g / du_min)[:, None] * phi_u
    e = sp_ * (g / ch.d_max)[:, None] * phi_e
    pe = (phi_e * np.sqrt(P / (ch.gamma_e * ch.d_max**2))[:, None]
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


def cell_bounds(sc: Scenario, centre: np.ndarray, half: np.ndarray, *, sensing_security: bool,
                rel_tol: float, max_rounds: int = 8) -> tuple[np.ndarray, int]:
    """Sound upper bounds of F* over square cells, (C,) bps/Hz; and the SDPs solved.

    The smallest of: `crude_bound`; per eavesdropper j, the phase-aligned {Phi_u, Phi_e}
    transport (``docs/design/proofs.md``) with eavesdropper j alone at its `ChosenEavesdropper`
    point. Each is a bound of the worst-case F*: the worst over every eavesdropper and disk
    is at least eavesdropper j's rate at one point of its disk (``R_u - max_j R_e,j <=
    R_u - R_e,j``), keeping only j's cap at that point and dropping the floors removes
    constraints, and a maximum over fewer constraints is no smaller. So the minimum over j of
    the bounds is one too.
    """
    best = crude_bound(sc, centre, half)
    du_min, _ = _distance_range(sc, centre, half, sc.user_m)
    sdps = 0
    for j in range(sc.n_eavesdroppers):
        ch = chosen_eavesdropper(sc, centre, half, j)
        # the {u, t, e} transport would keep a floor, but three steering vectors have no
        # common eigenbasis (no closed-form kappa, and G0 is nearly singular wherever the
        # target's vector is close to the span of the other two): only {u, e} is used
        c_lo, c_hi = cosine_range(sc.antennas, ch.diff_lo, ch.diff_hi)
        c0, kappa = aligned_transport(c_lo, c_hi)
        data = relaxed_data(sc, du_min, ch, c0, kappa, sensing_security=sensing_security)
        feasible = np.ones(len(centre), bool)                       # no floor: always
        # relaxed by the verifier's tolerance: no design the verifier accepts exceeds it
        opt = certified_optimum(data, rel_tol=rel_tol, abs_tol=rel_tol, margin=-VERIFY_RTOL,
                                feasible=feasible, max_rounds=max_rounds, initial_points=4,
                                tail=IPM_TAIL)
        sdps += opt.sdps
        up = opt.upper
        best = np.minimum(best, np.where(np.isfinite(up) | (up < 0), up, best))
    return np.maximum(best, 0.0), sdps


# --------------------------------------------------------------------------- the cell DP
def _step_links(ca: np.ndarray, ha: np.ndarray, cb: np.ndarray, hb: np.ndarray, V: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (i, j) of squares ``(ca[i], ha[i])``, ``(cb[j], hb[j])`` at most V apart."""
    if len(ca) == 0 or len(cb) == 0:
        return np.zeros(0, int), np.zeros(0, int)
    reach = V + math.sqrt(2.0) * (float(np.max(ha)) + float(np.max(hb)))
    sdm = cKDTree(ca).sparse_distance_matrix(cKDTree(cb), reach, output_type="ndarray")
    i, j = sdm["i"].astype(int), sdm["j"].astype(int)
    gap = np.maximum(np.abs(ca[i] - cb[j]) - (ha[i] + hb[j])[:, None], 0.0)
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
    masks = (ds[None] <= n * V + tol) & (de[None] <= (N - 1 - n) * V + tol)
    masks[0] = masks[N - 1] = False
    return masks


def _segment_max(vals: np.ndarray, groups: np.ndarray, size: int) -> np.ndarray:
    """``out[g] = max vals[groups == g]`` (``-inf`` for empty groups), (size,)."""
    out = np.full(size, -np.inf)
    if len(vals):
        order = np.argsort(groups, kind="stable")
        g = groups[order]
        starts = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
        out[g[starts]] = np.maximum.reduceat(vals[order], starts)
    return out


def cell_dp(sc: Scenario, cells: CellSet, alive: np.ndarray | None = None
            ) -> tuple[float, np.ndarray, list[int]]:
    """Best linked sequence of cell bounds over the interior slots.

    Parameters
    ----------
    alive : (N, C) bool, optional
        Cells that may hold the UAV at each slot (default `_slot_masks`). A cell left out of
        a slot must be one through which no sequence can matter at that slot (the branch and
        bound passes the slots where it could still beat the incumbent): only the links
        between consecutive slots' alive cells are formed, so the work follows the tube of
        near-optimal sequences, slot by slot, instead of every cell at every slot.

    Returns
    -------
    total : float
        Its sum (bps/Hz, over the N-2 interior slots); ``-inf`` when none exists.
    through : (N, C) float
        For each slot and cell, the best sum of a sequence through that cell at that slot
        (``-inf`` where it is not alive, and at the fixed slots 0 and N-1).
    path : list of int
        The cells of the best sequence, slot 2 .. N-1.
    """
    N, V = sc.slots, sc.v_step_m
    C = len(cells.half)
    if N <= 2:
        return 0.0, np.full((N, C), -np.inf), []
    masks = _slot_masks(sc, cells)
    if alive is not None:
        masks &= np.asarray(alive, bool)
    U = cells.upper
    live = [np.flatnonzero(masks[n] & np.isfinite(U)) for n in range(N)]
    links: list[tuple[np.ndarray, np.ndarray]] = [(np.zeros(0, int), np.zeros(0, int))] * N
    fwd = np.full((N, C), -np.inf)               # links[n]: (cell at n - 1, cell at n)
    fwd[1, live[1]] = U[live[1]]
    for n in range(2, N - 1):
        a, b = live[n - 1], live[n]
        a = a[np.isfinite(fwd[n - 1, a])]
        ia, ib = _step_links(cells.centre[a], cells.half[a], cells.centre[b], cells.half[b], V)
        src, dst = a[ia], b[ib]
        links[n] = (src, dst)
        fwd[n, b] = (_segment_max(fwd[n - 1, src], dst, C) + U)[b]
    bwd = np.full((N, C), -np.inf)
    last = live[N - 2]
    bwd[N - 2, last] = U[last]
    for n in range(N - 3, 0, -1):
        src, dst = links[n + 1]
        bwd[n, live[n]] = (_segment_max(bwd[n + 1, dst], src, C) + U)[live[n]]
    final = fwd[N - 2]
    k = int(np.argmax(final))
    total = float(final[k])
    through = np.full((N, C), -np.inf)
    through[1:N - 1] = np.where(np.isfinite(U), fwd[1:N - 1] + bwd[1:N - 1]
                                - np.where(np.isfinite(U), U, 0.0), -np.inf)
    if not np.isfinite(total):
        return total, through, []
    # back-track: the best predecessor of the path's cell among its own links
    path = [k]
    for n in range(N - 2, 1, -1):
        src, dst = links[n]
        cand = src[dst == k]
        k = int(cand[np.argmax(fwd[n - 1, cand])])
        path.append(k)
    path.reverse()
    return total, through, path


def split(cells: CellSet, which: np.ndarray) -> tuple[CellSet, np.ndarray, np.ndarray]:
    """Split the cells ``which`` in four, each child keeping its parent's bound; returns the
    new set, the children's indices (children come last) and, for every new cell, the index
    of the cell it comes from (itself, or its parent), so that per-cell data follows."""
    keep = np.ones(len(cells.half), bool)
    keep[which] = False
    origin = np.concatenate([np.flatnonzero(keep), np.repeat(which, 4)])
    q = cells.half[which] / 2.0
    offs = np.array([[-1, -1], [-1, 1], [1, -1], [1, 1]], float)
    child_c = (cells.centre[which][:, None, :] + offs[None] * q[:, None, None]).reshape(-1, 2)
    new = CellSet(np.concatenate([cells.centre[keep], child_c]),
                  np.concatenate([cells.half[keep], np.repeat(q, 4)]), cells.upper[origin])
    idx = np.arange(int(keep.sum()), len(new.half))
    return new, idx, origin


def _pixel_level(sc: Scenario, cells: CellSet, masks: np.ndarray, cell_m: float,
                 max_elements: float) -> tuple[float | None, float]:
    """The finest pixel side ``cell_m / 2^j`` (j = 1 .. 12) whose pixel DP over the cells
    alive in ``masks`` (N, C) processes at most ``max_elements`` elements
    (`pixels.pixel_costs`: a count, the same on every machine), and that count; ``(None, 0)``
    if none fits. (Pixels coarser than some cells still bound (P1), if less tightly there:
    the caller keeps the smaller of the two bounds.)"""
    sides = cell_m / 2.0 ** np.arange(1, 13)
    need = pixel_costs(sc, cells.centre, cells.half, masks, sides)
    fits = np.flatnonzero(np.cumprod(need <= max_elements))
    if len(fits) == 0:
        return None, 0.0
    return float(sides[fits[-1]]), float(need[fits[-1]])


#: A cell-bound function: (scenario, centres (C, 2), half sides (C,)) -> (bounds (C,), SDPs).
CellBoundFn = Callable[[Scenario, np.ndarray, np.ndarray], tuple[np.ndarray, int]]


def f_star_bounds(sensing_security: bool, rel_tol: float) -> CellBoundFn:
    """`cell_bounds` of F* (with or without the caps) as a `CellBoundFn`."""
    def fn(sc: Scenario, centre: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, int]:
        return cell_bounds(sc, centre, half, sensing_security=sensing_security,
                           rel_tol=rel_tol)
    return fn


def summed_bounds(bound_fn: CellBoundFn, scenarios: Sequence[Scenario]) -> CellBoundFn:
    """The sum over ``scenarios`` of ``bound_fn``'s cell bounds, as a `CellBoundFn` (each term
    reads its own scenario; the one the cell DP passes only shares their geometry): the
    K-user bound of the sum objective (`nlp_isac.methods.globalopt.users`)."""
    def fn(sc: Scenario, centre: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, int]:
        total, sdps = np.zeros(len(centre)), 0
        for s in scenarios:
            up, k = bound_fn(s, centre, half)
            total, sdps = total + up, sdps + k
        return total, sdps
    return fn


def _initial_cells(sc: Scenario, h: float, bound_fn: CellBoundFn) -> tuple[CellSet, int]:
    """The cells of side h anchored at rho_I that are reachable at some interior slot
    (within the ellipse of the distance sum), with their bounds; and the SDPs solved."""
    N = sc.slots
    start, end = np.asarray(sc.start_m), np.asarray(sc.end_m)
    centre0 = 0.5 * (start + end)
    a = 0.5 * sc.max_path_m + h
    xs = start[0] + h * np.arange(-np.ceil((start[0] - centre0[0] + a) / h),
                                  np.ceil((centre0[0] + a - start[0]) / h) + 1)
    ys = start[1] + h * np.arange(-np.ceil((start[1] - centre0[1] + a) / h),
                                  np.ceil((centre0[1] + a - start[1]) / h) + 1)
    gx, gy = np.meshgrid(xs, ys)
    centre = np.stack([gx.ravel(), gy.ravel()], axis=1)
    half = np.full(len(centre), h / 2.0)
    probe = CellSet(centre, half, np.zeros(len(centre)))
    keep = _slot_masks(sc, probe)[1:N - 1].any(axis=0)
    centre, half = centre[keep], half[keep]
    upper, sdps = bound_fn(sc, centre, half)
    return CellSet(centre, half, upper), sdps


def _cells_to_split(cells: CellSet, through_n: np.ndarray, alive: np.ndarray,
                    path: np.ndarray | list[int], cut: float, n_split: int) -> np.ndarray:
    """The cells (indices into the alive ones) to split: the best sequence's own cells
    (only splitting them can lower the bound) and, largest first (their bounds are the
    loosest), then by value, up to ``n_split`` of those that can carry a sequence above
    ``cut`` (the midpoint between the best one and the incumbent)."""
    through = np.max(through_n[:, alive], axis=0)
    path = (np.cumsum(alive) - 1)[np.asarray(path, int)[alive[path]]]
    cand = np.flatnonzero(through >= cut)
    if len(cand) == 0:
        cand = np.array([int(np.argmax(through))])
    order = cand[np.lexsort((-through[cand], -cells.half[cand]))]
    return np.unique(np.concatenate([path, order[:n_split]]))


def _live(cells: CellSet, slots: np.ndarray) -> tuple[CellSet, np.ndarray, np.ndarray]:
    """The cells that still matter at some slot, with their live slots, and the mask.

    ``slots`` (N, C): where a sequence through the cell can still beat the incumbent; a cell
    stops mattering at a slot for good (splitting only lowers bounds and removes links), and a
    cell that matters at no slot is dropped."""
    alive = slots.any(axis=0)
    live = CellSet(cells.centre[alive], cells.half[alive], cells.upper[alive])
    return live, slots[:, alive], alive


def _split_and_bound(sc: Scenario, cells: CellSet, slots: np.ndarray, which: np.ndarray,
                     bound_fn: CellBoundFn) -> tuple[CellSet, np.ndarray, int, int]:
    """Split the cells ``which`` in four; each child keeps its parent's live slots and the
    smaller of its own and its parent's bound: (cells, slots, SDPs, new cells)."""
    cells, idx, origin = split(cells, which)
    slots = slots[:, origin]
    up, k = bound_fn(sc, cells.centre[idx], cells.half[idx])
    cells.upper[idx] = np.minimum(up, cells.upper[idx])
    return cells, slots, k, len(idx)


def _pixel_pass(sc: Scenario, cells: CellSet, masks: np.ndarray, h: float, *,
                origin: np.ndarray, max_elements: float, deadline: float
                ) -> tuple[float | None, float | None, float]:
    """The cell bounds on the finest pixels that ``max_elements`` afford: the pixel DP's
    total, the pixel side and the elements processed, or (None, None, 0) when it did not run
    (no level fits, or a time cap ``deadline`` passed first)."""
    p, need = _pixel_level(sc, cells, masks, h, max_elements)
    px = None if p is None else pixel_bound(
        sc, cells.centre, cells.half, cells.upper, masks, origin=origin,
        pixel_m=p, deadline=deadline)
    return (None, None, 0.0) if px is None else (px, p, need)


@dataclasses.dataclass(frozen=True)
class Work:
    """The work the branch and bound may do: machine-independent counts, and an optional
    wall-clock cap on top.

    Attributes
    ----------
    cells : int
        Cell bounds the refinement may compute (after the initial cells; a round that starts
        within the budget is finished, so the count may exceed it by one round).
    pixel_elements : float
        Elements the pixel DP's running-maximum passes may process (`pixels.pixel_costs`).
    deadline : float
        `time.perf_counter` time after which no round starts and the pixel DP gives up
        (default: none, so the bound is the same on every machine and under any load).
    """

    cells: int
    pixel_elements: float
    deadline: float = math.inf


def _time_capped_pixels(sc: Scenario, cells: CellSet, masks: np.ndarray, h: float,
                        work: Work, seconds: float) -> tuple[float, float]:
    """With a wall-clock cap: the pixel elements that ``seconds`` afford on this machine
    (never more than ``work.pixel_elements``) and the seconds that level is predicted to
    take (`pixels.pass_seconds`)."""
    elements = min(work.pixel_elements, seconds / pass_seconds())
    return elements, _pixel_level(sc, cells, masks, h, elements)[1] * pass_seconds()


def _capped_splits(sc: Scenario, cells: CellSet, slots: np.ndarray, h: float, work: Work,
                   t_start: float, evaluated: int, n_split: int) -> tuple[int, float]:
    """Under a wall-clock cap: the splits the time left affords at the cost per cell so far
    (at most ``n_split``; 0: stop now) and the seconds kept for the pixel DP (what a share of
    the time affords: the tube shrinks as cells die, and with it their price)."""
    reserve = _time_capped_pixels(sc, cells, _slot_masks(sc, cells) & slots, h, work,
                                  PIXEL_SHARE * (work.deadline - t_start))[1]
    now = time.perf_counter()
    if now >= work.deadline - reserve:
        return 0, reserve
    per_cell = (now - t_start) / max(evaluated, 1)
    return int(min(n_split, max(1, (work.deadline - reserve - now) / (4.0 * per_cell)))), reserve


def branch_and_bound(sc: Scenario, *, bound_fn: CellBoundFn, incumbent: float,
                     end_bounds: float, cell_m: float, gap_tol: float, work: Work,
                     max_split: int = 400,
                     progress: Callable[[float, int], None] | None = None) -> dict:
    """Upper bound of (P1) by the cell DP with refinement until ``gap <= gap_tol * value`` or
    the work budget ``work`` is spent, then the pixel DP over the last cells.

    Parameters
    ----------
    bound_fn : CellBoundFn
        Bounds of the scheme's per-position value over cells (`f_star_bounds`, or
        `mrtcells.mrt_cell_bounds`).
    incumbent : float
        Average secrecy rate of the best verified design (bps/Hz).
    end_bounds : float
        Sum of the upper bounds of F* at rho_I and rho_F (the fixed slots), bps/Hz.
    cell_m : float
        Side of the initial cells, metres.
    work : Work
        The budget (without its optional cap, counts only: the same bound on any machine).

    Returns
    -------
    dict: ``bound`` (bps/Hz), ``complete`` (gap reached), ``stop`` (``"gap"``, ``"cells"``
    or ``"time"``), ``cells``, ``cells_evaluated``, ``cells_refined``, ``sdps``, ``rounds``,
    ``history`` (per round, the pixel DP's last), ``history_cells`` (cells evaluated at each
    entry of ``history``), ``pixel_m`` (None: it did not run), ``pixel_elements``,
    ``cell_bound`` (the last cell DP's), ``initial_cells_s``, ``min_cell_m``.
    """
    N, start, h, t_start = sc.slots, np.asarray(sc.start_m), float(cell_m), time.perf_counter()
    cells, sdps = _initial_cells(sc, h, bound_fn)
    t_first, evaluated = time.perf_counter() - t_start, len(cells.half)
    history: list[float] = []
    hist_cells: list[int] = []                  # cells evaluated at each entry of history
    rounds, bound, stop = 0, math.inf, "cells"
    # where each cell may matter (N, C); the seconds kept for the pixel DP under a time cap
    slots, reserve = _slot_masks(sc, cells), 0.0
    while True:
        total, through_n, path = cell_dp(sc, cells, slots)
        bound = max(incumbent, (total + end_bounds) / N) if np.isfinite(total) else incumbent
        history, hist_cells = [*history, bound], [*hist_cells, evaluated]
        if progress is not None:
            progress(bound, len(cells.half))
        if bound - incumbent <= gap_tol * max(incumbent, 1e-9):
            stop = "gap"
            break
        cells, slots, alive = _live(cells, through_n + end_bounds
                                    > incumbent * N * (1.0 + 1e-12))
        if len(cells.half) == 0:
            bound, stop = incumbent, "gap"
            history, hist_cells = [*history, bound], [*hist_cells, evaluated]
            break
        if (refined := evaluated - hist_cells[0]) >= work.cells:
            break
        # a round spends at most half of the cells left (4 per split): on the paper
        # scenario the later, smaller rounds on the narrower tube bound tighter
        n_split = int(min(max_split, max(1, (work.cells - refined) // 8)))
        if math.isfinite(work.deadline):
            n_split, reserve = _capped_splits(sc, cells, slots, h, work, t_start, evaluated,
                                              n_split)
            if n_split == 0:
                stop = "time"
                break
        which = _cells_to_split(cells, through_n, alive, path, total - 0.5 * (
            total + end_bounds - incumbent * N), n_split)
        cells, slots, k, n_new = _split_and_bound(sc, cells, slots, which, bound_fn)
        sdps, evaluated, rounds = sdps + k, evaluated + n_new, rounds + 1
    out = {"cells": int(len(cells.half)), "cell_bound": float(bound),
           "initial_cells_s": t_first, "cells_evaluated": int(evaluated),
           "cells_refined": int(evaluated - hist_cells[0]), "sdps": int(sdps),
           "rounds": int(rounds), "pixel_m": None, "pixel_elements": 0.0,
           "min_cell_m": float(2.0 * np.min(cells.half)) if len(cells.half) else 0.0}
    if stop != "gap" and len(cells.half):
        bound, stop = _last_pixels(sc, cells, slots, h, start, work, reserve, bound, stop,
                                   incumbent, end_bounds, gap_tol, history, hist_cells, out)
        if progress is not None and bound < out["cell_bound"]:
            progress(bound, len(cells.half))
    out.update({"bound": float(bound), "complete": stop == "gap", "stop": stop,
                "history": [float(v) for v in history], "history_cells": hist_cells})
    return out


def _last_pixels(sc: Scenario, cells: CellSet, slots: np.ndarray, h: float,
                 start: np.ndarray, work: Work, reserve: float, bound: float, stop: str,
                 incumbent: float, end_bounds: float, gap_tol: float, history: list[float],
                 hist_cells: list[int], out: dict) -> tuple[float, str]:
    """The pixel DP over the last cells (`_pixel_pass`): the bound (the smaller of the cell
    DP's and the pixel DP's) and why the refinement stopped (``"gap"`` if the pixels close
    it); ``history`` and ``out`` (pixel side and elements) are updated in place."""
    masks = _slot_masks(sc, cells) & slots
    elements, deadline = work.pixel_elements, math.inf
    if math.isfinite(work.deadline):
        left = max(work.deadline - time.perf_counter(), reserve)
        elements, seconds = _time_capped_pixels(sc, cells, masks, h, work, left)
        deadline = time.perf_counter() + 2.0 * seconds + 0.1
    px, pixel_m, need = _pixel_pass(sc, cells, masks, h, origin=start - h / 2.0,
                                    max_elements=elements, deadline=deadline)
    out.update({"pixel_m": pixel_m, "pixel_elements": float(need)})
    if px is None:
        return bound, stop
    px_bound = max(incumbent, (px + end_bounds) / sc.slots) if np.isfinite(px) else incumbent
    if px_bound < bound:
        bound = px_bound
        history.append(bound)
        hist_cells.append(hist_cells[-1])
        if bound - incumbent <= gap_tol * max(incumbent, 1e-9):
            stop = "gap"
    return bound, stop
