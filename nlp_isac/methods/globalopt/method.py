"""Method ``global``: the best design of (P1) over a secrecy map, and an upper bound beside it.

For a fixed trajectory (P1) splits into N per-slot problems (P2), each a function of the UAV
position only, so (P1) = max over flyable trajectories of (1/N) sum_n F*(rho[n]) with one map
F* (`nlp_isac.methods.globalopt.position`). Per scheme:

``straight_flight``
    The certified F* at every slot of the straight line: value and bound per slot.
``proposed``, ``no_sensing_security``
    1. F* on a raster (``grid_spacing_m``) interpolated to a fine one (``raster_spacing_m``),
       recomputed in a band around the DP path (`nlp_isac.methods.globalopt.dp`), DP rerun;
    2. the path, with the certified per-slot designs, is polished by the joint NLP
       (``joint_nlp``, warm-started from it; also from a verified ``warm_start``);
    3. the beamforming of the polished trajectory is re-solved per slot to its certified
       optimum (a slot keeps the better of the NLP's and the certified design).
    The upper bound: the cell DP of `nlp_isac.methods.globalopt.cells`, refined until the
    gap is within ``gap_tol`` or the work budget (``bound_cells``, ``pixel_elements``).
``mrt``
    The MRT design has a closed form at each position (`nlp_isac.steps.closed_forms.mrt_design`):
    the DP runs over its value map on the fine raster. Its bound: the same cell DP over
    closed-form cell bounds of that value (`nlp_isac.methods.globalopt.mrtcells`).

With several nodes or error disks F* keeps every floor, cap and rate (disks at sampled
distances: a relaxation, its designs made to hold on the whole disk by an exchange,
`per_slot_optimum`); the energy budget is not supported (no ``energy_budget`` feature).
This module serves one user (`solve_one_user`); several: `nlp_isac.methods.globalopt.users`.

``Result.stats`` adds the bound, the gap, ``bound_certified``, ``bound_work`` (work done,
budget, why it stopped) and ``bound_relaxation``; the proofs: ``docs/design/proofs.md``.
``converged`` when the gap is within ``gap_tol`` (relative), else ``iteration_limit``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
from scipy.interpolate import RegularGridInterpolator

from nlp_isac.core import options as opt
from nlp_isac.core.constants import FEAS_MARGIN
from nlp_isac.core.options import DEFAULT_BOUND_CELLS, DEFAULT_PIXEL_ELEMENTS, GlobalOptions
from nlp_isac.core.result import VERIFY_RTOL, Result, Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SchemeSpec
from nlp_isac.methods.globalopt import cells, dp, mrtcells
from nlp_isac.methods.globalopt.position import (
    PositionData,
    PositionOptimum,
    certified_optimum,
    max_target_ratio,
    position_data,
    position_designs,
)
from nlp_isac.methods.registry import Progress, methods, run_method
from nlp_isac.methods.toolkit import POLISH_OPTIONS  # (the toolkit registers the polish methods)
from nlp_isac.model import nodes, secrecy, uncertainty
from nlp_isac.model.verify import verify
from nlp_isac.steps import closed_forms

__all__ = ["OWN_FEATURES", "GlobalOptions", "global_features", "per_slot_optimum",
           "solve_one_user", "value_map"]

#: Option sections of the AO that refines the MRT raster path.
AO_POLISH_OPTIONS: dict[str, type] = {k: POLISH_OPTIONS[k]
                                      for k in ("ao", "beamforming", "trajectory")}
#: Tolerance of the t-search in a cell bound: the relaxation itself is looser than this.
CELL_TOL = 1e-3
#: The bound's initial cells have side V_max / this. With the 15 s default limit (paper
#: scenario: M = 4 proposed and no_sensing_security, M = 8 proposed) a third of a slot's
#: step gave lower bounds than V_max itself and than a quarter of it: the first rounds
#: refine cells that a finer start never needs, and a still finer start spends the time
#: on cells far from the best paths.
INITIAL_CELL_STEPS = 3.0
#: Exchange rounds of `_disk_exchange` (worst distances added as rows) per slot.
EXCHANGE_ROUNDS = 4
#: Constraint tightening of the slots whose floor can be met only at equality (a cap meets it
#: at one distance: a target equidistant from an eavesdropper, or inside a disk's distance
#: band, with Gamma_t = Gamma_e): negative, within the verifier's tolerance
#: (`per_slot_optimum`; `_slot_ok` accepts -1e-7).
EDGE_MARGIN = -5e-8
#: The slack that such a slot's designs need (`certified_optimum`'s ``slack``): EDGE_MARGIN
#: and half of it again for the interior-point method's error, larger in a problem without a
#: strictly feasible point (measured: 6e-8 beyond the relaxed floor), still within the -1e-7
#: of `_slot_ok`. The default, half the margin, rejects every design of such a slot: its
#: optimum has the floor and the cap at the relaxed edge, EDGE_MARGIN.
EDGE_SLACK = 1.5 * EDGE_MARGIN
#: t-search rounds of such a slot's relaxed problem: only its designs are used, and its dual
#: bounds stay loose where a floor and a cap are one functional (an exactly known
#: eavesdropper equidistant with the target), so further rounds only chase the upper value
#: (on the paper scenario's bisector 25 rounds, 29 s for 3 points, gave the designs of 4,
#: 3.7 s).
EDGE_ROUNDS = 4
#: DP reruns of `_checked_path` when the raster's feasibility mask is only necessary.
PATH_CHECKS = 8


# --------------------------------------------------------------------------- building blocks
def value_map(sc: Scenario, points: np.ndarray, *, sensing_security: bool,
              rel_tol: float = 5e-3, max_rounds: int = 5, chunk: int = 2048
              ) -> tuple[np.ndarray, np.ndarray, int]:
    """F* (lower value of the t-search, bps/Hz) at ``points`` (K, 2); ``-inf`` where (P2) is
    infeasible. Returns (value (K,), upper (K,), SDPs solved)."""
    value = np.full(len(points), -np.inf)
    upper = np.full(len(points), -np.inf)
    sdps = 0
    for s in range(0, len(points), chunk):
        part = points[s:s + chunk]
        data = position_data(sc, part, caps=sensing_security)
        opt = certified_optimum(data, rel_tol=rel_tol, abs_tol=rel_tol, max_rounds=max_rounds,
                                initial_points=4)
        value[s:s + chunk] = np.where(np.isfinite(opt.lower), opt.lower, -np.inf)
        upper[s:s + chunk] = opt.upper
        sdps += opt.sdps
    return value, upper, sdps


def per_slot_optimum(sc: Scenario, rho: np.ndarray, *, sensing_security: bool,
                     rel_tol: float, bound: bool = False
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Certified optimum of (P2) at every slot of ``rho``: (b (N, M), A_s (N, M, M),
    lower (N,), upper (N,), SDPs).

    The designs solve (P2) with its constraints tightened by `FEAS_MARGIN` (so that they pass
    the verifier). With error disks the t-search runs on sampled distances (a relaxation,
    `nlp_isac.methods.globalopt.position`), so its designs are checked over the whole interval
    (`nlp_isac.model.uncertainty.worst_case` through `secrecy.margins` and
    `secrecy.secrecy_rate`) and the exchange `_disk_exchange` adds each slot's worst
    distances as rows until they pass;
    ``lower`` is then the design's worst-case rate (``-inf`` where no design passed). With
    ``bound=True`` ``upper`` bounds (P2) with its constraints *relaxed* by the verifier's
    tolerance instead (one more t-search), so that no design the verifier accepts exceeds
    it; otherwise ``upper`` is the tightened (sampled) problem's.
    """
    data = position_data(sc, rho, caps=sensing_security)
    opt = certified_optimum(data, rel_tol=rel_tol, abs_tol=rel_tol * 0.1, max_rounds=25)
    b, A = position_designs(data, opt, sc.p_max_w)
    lower, upper, sdps = opt.lower, opt.upper, opt.sdps
    edge_ok = _edge_feasible(data)
    if sc.uncertain:
        b, A, lower, data, k = _disk_exchange(sc, rho, sensing_security, data, opt, b, A,
                                              rel_tol)
        sdps += k
    # a floor that can be met only at equality (a cap meets it at one distance: a target
    # equidistant from an exactly known eavesdropper, or inside a disk's distance interval,
    # with Gamma_t = Gamma_e) leaves no room for the solver's tightening, whether the
    # tightened problem is infeasible (no design at all) or only its exchange fails: those
    # slots are solved again with the constraints relaxed within the verifier's tolerance
    stuck = np.flatnonzero(~np.isfinite(lower) & edge_ok)
    if len(stuck):
        b2, A2, lo2, k2 = _edge_designs(sc, rho[stuck], sensing_security, rel_tol)
        sdps += k2
        got = np.isfinite(lo2)
        b, A, lower = b.copy(), A.copy(), lower.copy()
        b[stuck[got]], A[stuck[got]], lower[stuck[got]] = b2[got], A2[got], lo2[got]
    if bound:
        relaxed = certified_optimum(data, rel_tol=rel_tol, abs_tol=rel_tol * 0.1,
                                    max_rounds=25, margin=-VERIFY_RTOL,
                                    feasible=opt.feasible | (max_target_ratio(data) >= 1.0))
        upper, sdps = np.maximum(relaxed.upper, lower), sdps + relaxed.sdps
    return b, A, lower, upper, sdps


def _edge_feasible(data: PositionData) -> np.ndarray:
    """Per position, whether (P2) relaxed by `EDGE_MARGIN` may be feasible, (K,) bool.

    Relaxed, the floors read ``pt^H E pt >= 1 + EDGE_MARGIN`` and the caps and the power
    scale by ``1 - EDGE_MARGIN``; the largest floor value is homogeneous in those, so it is
    ``(1 - EDGE_MARGIN) max_target_ratio`` (`max_target_ratio`: exact for one target and one
    cap row, otherwise an upper bound, so this is necessary).
    """
    return max_target_ratio(data) >= (1.0 + EDGE_MARGIN) / (1.0 - EDGE_MARGIN)


def _target_rows(sc: Scenario, rho: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Eavesdropper rows at every target's distance, clamped to every disk's distance
    interval: (d (N, T J'), j (N, T J')) for the J' eavesdroppers with a disk, None without.

    Where a target's distance lies in a disk's interval its cap meets the floor there: the
    row makes the first design meet both at that distance instead of leaving the exchange to
    find it (every row is a distance of the disk, so the problem stays a relaxation).
    """
    disks = np.flatnonzero(sc.error_m > 0.0)
    if len(disks) == 0:
        return None
    d_min, d_max = uncertainty.distance_interval(sc, rho)                  # (J, N)
    nd = nodes.nodes(sc, rho)
    d_t = nd.d[nd.targets]                                                 # (T, N)
    d = np.clip(d_t[:, None, :], d_min[disks][None], d_max[disks][None])   # (T, J', N)
    j = np.broadcast_to(disks[None, :, None], d.shape)
    return d.reshape(-1, len(rho)).T, j.reshape(-1, len(rho)).T


def _meeting_caps(sc: Scenario, rho: np.ndarray) -> np.ndarray:
    """(N, T, J) bool: target i's distance lies strictly inside disk j's distance interval
    and ``Gamma_t,i >= Gamma_e,j``, so that a design meets target i's floor and disk j's cap
    only with the cap met with equality at that distance, inside the interval: there the
    scaled cap is stationary (`position_data`'s ``stationary`` rows)."""
    d_min, d_max = uncertainty.distance_interval(sc, rho)                  # (J, N)
    nd = nodes.nodes(sc, rho)
    d_t = nd.d[nd.targets]                                                 # (T, N)
    inside = (d_t[:, None] > d_min[None]) & (d_t[:, None] < d_max[None])   # (T, J, N)
    meet = sc.gamma_t_all[:, None] >= sc.gamma_e_all[None, :]              # (T, J)
    disk = sc.error_m > 0.0
    return np.moveaxis(inside & (meet & disk[None])[..., None], -1, 0)


def _edge_designs(sc: Scenario, rho: np.ndarray, sensing_security: bool, rel_tol: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Designs of slots whose floor can be met only at equality: (P2) relaxed by
    `EDGE_MARGIN`, its designs accepted within `EDGE_SLACK`, kept where `_slot_ok` passes
    them. Returns b, A, lower (the design's rate, ``-inf`` where none passed)
    and the SDPs solved.

    With error disks the problem has a row at every target's distance in every disk
    (`_target_rows`) and, where a target's floor meets a disk's cap inside its interval
    (`_meeting_caps`), the equality row that the cap is stationary there; the exchange
    (`_disk_exchange`) then makes the design hold on the whole disk. Without that row the
    exchange's worst distances close in on the target's only by half per round (the cap's
    excess falling 4x a round: 2e-5 to 3.5e-7 in 3 rounds measured) and the nearly parallel
    rows stall the interior-point method after a few rounds; with it the first design
    holds on the disk (cap margin -6.6e-8 measured, disks of 0.5 to 20 m). Slots are solved
    in groups of the same meeting pairs (one shape of SDP per group).
    """
    N = len(rho)
    b = np.zeros((N, sc.antennas), complex)
    A = np.zeros((N, sc.antennas, sc.antennas), complex)
    lower = np.full(N, -np.inf)
    sdps = 0
    meet = _meeting_caps(sc, rho) if sensing_security else np.zeros((N, 0, 0), bool)
    base = _target_rows(sc, rho)
    nd = nodes.nodes(sc, rho)
    d_t = nd.d[nd.targets].T                                                # (N, T)
    keys = meet.reshape(N, -1)
    for key in np.unique(keys, axis=0) if keys.size else [keys[0]]:
        idx = np.flatnonzero(np.all(keys == key, axis=1))
        # one row per target (the row does not depend on the disk: two would be one twice)
        ti = np.flatnonzero(np.any(key.reshape(meet.shape[1:]), axis=1))
        stat = d_t[idx][:, ti] if len(ti) else None           # (slots, S) distances
        rows = None if base is None else (base[0][idx], base[1][idx])
        data = position_data(sc, rho[idx], caps=sensing_security,
                             extra_rows=rows, stationary=stat)
        opt = certified_optimum(data, rel_tol=rel_tol, abs_tol=rel_tol * 0.1,
                                max_rounds=EDGE_ROUNDS, margin=EDGE_MARGIN, slack=EDGE_SLACK,
                                feasible=_edge_feasible(data))
        bk, Ak = position_designs(data, opt, sc.p_max_w)
        lo, k = opt.lower, opt.sdps
        if sc.uncertain:
            bk, Ak, lo, _, k2 = _disk_exchange(
                sc, rho[idx], sensing_security, data, opt, bk, Ak, rel_tol,
                margin=EDGE_MARGIN, slack=EDGE_SLACK, rows=rows, stationary=stat)
            k += k2
        ok = _slot_ok(sc, rho[idx], bk, Ak, sensing_security)
        b[idx], A[idx], lower[idx] = bk, Ak, np.where(ok, lo, -np.inf)
        sdps += k
    return b, A, lower, sdps


def _disk_exchange(sc: Scenario, rho: np.ndarray, sensing_security: bool, data: PositionData,
                   opt: PositionOptimum, b: np.ndarray, A: np.ndarray, rel_tol: float,
                   margin: float = FEAS_MARGIN, slack: float | None = None,
                   rows: tuple[np.ndarray, np.ndarray] | None = None,
                   stationary: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, PositionData, int]:
    """Make the sampled t-search's designs hold on the whole of every disk (exchange).

    A round checks every slot's design rigorously (`_slot_ok`: `secrecy.margins`, whose cap
    margin is the rigorous lower bound over the disk, and `secrecy.secrecy_rate`, the worst
    case) and, for every slot whose design fails or whose worst-case rate falls more than the
    tolerance below its sampled value, adds the distances of its worst cap and worst rate of
    every disk (`uncertainty.worst_case`) as eavesdropper rows and solves it again. Each slot
    keeps the best design that passed. After `EXCHANGE_ROUNDS` a design still over a cap by a
    sliver is scaled down into it (`_scale_into_disk_caps`) when its floors allow.

    Returns
    -------
    b, A, lower (worst-case rate, -inf where none passed), the data with every added row (a
    relaxation still: every row is a distance of the disk), SDPs solved.
    """
    N = len(rho)
    best_b, best_A = np.zeros_like(b), np.zeros_like(A)
    best = np.full(N, -np.inf)
    sampled = opt.lower.copy()
    extra_d = np.zeros((N, 0)) if rows is None else np.asarray(rows[0], float)
    extra_j = np.zeros((N, 0), int) if rows is None else np.asarray(rows[1], int)

    def stat(sel: np.ndarray | slice) -> np.ndarray | None:
        return None if stationary is None else stationary[sel]

    uncertain = np.flatnonzero(sc.error_m > 0.0)
    sdps = 0
    for rnd in range(EXCHANGE_ROUNDS + 1):
        if rnd == EXCHANGE_ROUNDS:
            b, A = _scale_into_disk_caps(sc, rho, b, A, sensing_security, margin)
        ok = _slot_ok(sc, rho, b, A, sensing_security)
        val = np.where(ok, secrecy.secrecy_rate(sc, rho, b, A), -np.inf)
        take = val > best
        best[take], best_b[take], best_A[take] = val[take], b[take], A[take]
        tol = np.maximum(rel_tol * np.maximum(sampled, 0.0), rel_tol * 0.1)
        with np.errstate(invalid="ignore"):  # -inf - -inf where nothing passed yet
            short = sampled - best > tol
        todo = np.flatnonzero(np.isfinite(sampled) & (~ok | short))
        if len(todo) == 0 or rnd == EXCHANGE_ROUNDS:
            break
        wc = uncertainty.worst_case(sc, rho, b, A)
        cols = [wc.d_rate[uncertain]] + ([wc.d_cap[uncertain]] if sensing_security else [])
        extra_d = np.concatenate([extra_d, *(c.T for c in cols)], axis=1)
        extra_j = np.concatenate([extra_j] + [np.broadcast_to(uncertain, (N, len(uncertain)))
                                              for _ in cols], axis=1)
        sub = position_data(sc, rho[todo], caps=sensing_security,
                            extra_rows=(extra_d[todo], extra_j[todo]), stationary=stat(todo))
        o = certified_optimum(sub, rel_tol=rel_tol, abs_tol=rel_tol * 0.1, max_rounds=25,
                              margin=margin, slack=slack)
        sdps += o.sdps
        b2, A2 = position_designs(sub, o, sc.p_max_w)
        b, A = b.copy(), A.copy()
        b[todo], A[todo] = b2, A2
        sampled[todo] = np.minimum(sampled[todo], o.lower)
    data = position_data(sc, rho, caps=sensing_security,
                         extra_rows=(extra_d, extra_j), stationary=stat(slice(None)))
    return best_b, best_A, best, data, sdps


def _scale_into_disk_caps(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray,
                          sensing_security: bool, margin: float = FEAS_MARGIN
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Scale each slot's design by ``s <= 1`` so that its rigorous cap margin over every disk
    is non-negative, where the floors keep a margin for it.

    The cap margin is ``1 - zeta(d) / (Gamma d^2)`` and zeta is linear in the design, so if
    ``c`` bounds the margin from below on the disk, the scaled design's margin is at least
    ``1 - s (1 - c)``, non-negative for ``s = 1 / (1 - c)``. The floors' margins become
    ``s (1 + m_t) - 1``; a slot whose floor would fail is left as it is.
    """
    if not sensing_security:
        return b, A
    mg = secrecy.margins(sc, rho, b, A)
    c = np.min(mg.eavesdropper, axis=0)
    with np.errstate(divide="ignore"):
        s = np.where(c < margin, (1.0 - margin) / (1.0 - c), 1.0)
    floor_ok = np.all(s[None] * (1.0 + mg.target) - 1.0 >= margin, axis=0)
    s = np.where(floor_ok, s, 1.0)
    return b * np.sqrt(s)[:, None], A * s[:, None, None]


def _interpolate(coarse: dp.Raster, values: np.ndarray, fine: dp.Raster) -> np.ndarray:
    """Bilinear interpolation of a coarse map onto a fine raster (infeasible points as 0)."""
    grid = np.where(np.isfinite(values), values, 0.0).reshape(coarse.shape)
    f = RegularGridInterpolator((coarse.ys, coarse.xs), grid, bounds_error=False, fill_value=0.0)
    gx, gy = np.meshgrid(fine.xs, fine.ys)
    return f(np.stack([gy.ravel(), gx.ravel()], axis=1)).reshape(fine.shape)


def _reachable(sc: Scenario, pts: np.ndarray) -> np.ndarray:
    ds = np.hypot(*(pts - np.asarray(sc.start_m)).T)
    de = np.hypot(*(pts - np.asarray(sc.end_m)).T)
    return ds + de <= sc.max_path_m + 1e-9


def _feasible_mask(sc: Scenario, grid: dp.Raster, sensing_security: bool) -> np.ndarray:
    """Per-point feasibility of (P2) on a raster (closed form, `max_target_ratio`), (Y, X)
    bool: exact for one target and one exactly known eavesdropper, otherwise a necessary
    condition (its points are checked along the DP path: `_map_path`)."""
    pts = grid.points
    ok = np.zeros(len(pts), bool)
    reach = _reachable(sc, pts)
    idx = np.flatnonzero(reach)
    for s in range(0, len(idx), 20000):
        sub = idx[s:s + 20000]
        data = position_data(sc, pts[sub], caps=sensing_security)
        ok[sub] = max_target_ratio(data) >= 1.0 + 1e-6
    return ok.reshape(grid.shape)


def _map_path(sc: Scenario, sensing_security: bool, opts: GlobalOptions, stats: dict
              ) -> np.ndarray:
    """Step 1 of the module docstring: the DP path over the F* map (N, 2)."""
    g, h, band = opts.spacings(sc)
    coarse = dp.raster(sc, g)
    fine = dp.raster(sc, h)
    pts = coarse.points
    vals = np.full(len(pts), -np.inf)
    reach = _reachable(sc, pts)
    v, _, k = value_map(sc, pts[reach], sensing_security=sensing_security)
    vals[reach] = v
    feas = _feasible_mask(sc, fine, sensing_security)
    fmap = np.where(feas, _interpolate(coarse, vals, fine), -np.inf)
    rho, _ = dp.dp_path(sc, fine, fmap)
    positions = int(reach.sum())
    # band: the map again at the finer spacing within V_max / 2 of the path
    fine_pts = fine.points
    tree_pts = rho[1:-1]
    mid = dp.raster(sc, band)
    mpts = mid.points
    dmin = np.min(np.hypot(mpts[:, None, 0] - tree_pts[None, :, 0],
                           mpts[:, None, 1] - tree_pts[None, :, 1]), axis=1)
    sel = (dmin <= 0.5 * sc.v_step_m) & _reachable(sc, mpts)
    mv = np.full(len(mpts), np.nan)
    v2, _, k2 = value_map(sc, mpts[sel], sensing_security=sensing_security)
    mv[sel] = v2
    # replace the interpolated values near the path by the band map's
    band_vals = _interpolate(mid, np.where(sel, mv, 0.0), fine).ravel()
    fdmin = np.min(np.hypot(fine_pts[:, None, 0] - tree_pts[None, :, 0],
                            fine_pts[:, None, 1] - tree_pts[None, :, 1]), axis=1)
    near = fdmin <= 0.5 * sc.v_step_m - band
    fmap = fmap.ravel()
    fmap[near & np.isfinite(fmap)] = band_vals[near & np.isfinite(fmap)]
    rho, checked = _checked_path(sc, sensing_security, fine, fmap)
    stats.update({"map_positions": positions + int(sel.sum()) + checked, "map_sdps": k + k2,
                  "grid_spacing_m": g, "raster_spacing_m": h, "band_spacing_m": band})
    return rho


def _checked_path(sc: Scenario, sensing_security: bool, fine: dp.Raster, fmap: np.ndarray
                  ) -> tuple[np.ndarray, int]:
    """The DP path over ``fmap`` (flat, on ``fine``), with its points checked where the
    raster's feasibility mask is only a necessary condition (`_feasible_mask`).

    A path point at which the t-search finds no design marks the raster points within
    V_max/4 of it that have none either as infeasible, and the DP runs again (at most
    `PATH_CHECKS` times). Returns the path and the positions checked.
    """
    exact_mask = sc.n_targets == 1 and sc.n_eavesdroppers == 1 and not sc.uncertain
    fmap = fmap.reshape(fine.shape).copy()
    pts = fine.points
    done = np.zeros(len(pts), bool)
    checked = 0
    for _ in range(PATH_CHECKS):
        rho, _ = dp.dp_path(sc, fine, fmap)
        if exact_mask:
            break
        v, _, _ = value_map(sc, rho[1:-1], sensing_security=sensing_security)
        checked += len(v)
        bad = rho[1:-1][~np.isfinite(v)]
        if len(bad) == 0:
            break
        dist = np.min(np.hypot(pts[:, None, 0] - bad[None, :, 0],
                               pts[:, None, 1] - bad[None, :, 1]), axis=1)
        near = np.flatnonzero((dist <= 0.25 * sc.v_step_m) & ~done
                              & np.isfinite(fmap.ravel()))
        vn, _, _ = value_map(sc, pts[near], sensing_security=sensing_security)
        checked += len(near)
        done[near] = True
        flat = fmap.ravel()
        flat[near[~np.isfinite(vn)]] = -np.inf
        fmap = flat.reshape(fine.shape)
    return rho, checked


def _design_result(sc: Scenario, scheme: str, rho: np.ndarray, b: np.ndarray, A: np.ndarray,
                   stats: dict) -> Result:
    return Result(scheme, "global", Status.CONVERGED, np.array(rho, float), b, A, np.zeros(0),
                  dict(stats))


def _better_per_slot(sc: Scenario, rho: np.ndarray, first: tuple[np.ndarray, np.ndarray],
                     second: tuple[np.ndarray, np.ndarray], sensing_security: bool
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Per slot, the design of higher secrecy rate among two feasible ones."""
    r1 = secrecy.secrecy_rate(sc, rho, *first)
    r2 = secrecy.secrecy_rate(sc, rho, *second)
    ok2 = _slot_ok(sc, rho, *second, sensing_security)
    ok1 = _slot_ok(sc, rho, *first, sensing_security)
    take2 = ok2 & ((r2 > r1) | ~ok1)
    b = np.where(take2[:, None], second[0], first[0])
    A = np.where(take2[:, None, None], second[1], first[1])
    return b, A


def _slot_ok(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray,
             sensing_security: bool) -> np.ndarray:
    """Per slot, whether the design meets every floor, the power and (with sensing security)
    every cap over the whole of every disk (`secrecy.margins`: rigorous), (N,) bool."""
    mg = secrecy.margins(sc, rho, b, A)
    ok = np.all(mg.target >= -1e-7, axis=0) & (mg.power >= -1e-7)
    if sensing_security:
        ok &= np.all(mg.eavesdropper >= -1e-7, axis=0)
    lam = np.linalg.eigvalsh(0.5 * (A + np.conj(np.swapaxes(A, 1, 2))))[:, 0]
    return ok & (lam >= -1e-9 * sc.p_max_w)


def _work(opts: GlobalOptions) -> cells.Work:
    """The bound's work budget from the options (`cells.Work`): counts, and the optional
    wall-clock cap read from the clock only when one is given."""
    cap = (math.inf if opts.time_limit_s is None
           else time.perf_counter() + float(opts.time_limit_s))
    return cells.Work(
        DEFAULT_BOUND_CELLS if opts.bound_cells is None else int(opts.bound_cells),
        DEFAULT_PIXEL_ELEMENTS if opts.pixel_elements is None else float(opts.pixel_elements),
        cap)


def _bound(sc: Scenario, spec: SchemeSpec, value: float, opts: GlobalOptions,
           report: Any = None) -> dict:
    """The cell DP's bound (`cells.branch_and_bound`) of scheme ``spec`` beside a verified
    value (stats dict): a function of the scenario, the scheme and the options only.

    The cells bound F* (`cells.f_star_bounds`, with the caps if the scheme keeps them) or,
    for ``mrt``, the MRT design's value (`mrtcells.mrt_cell_bounds`, closed form); the
    initial cells have side V_max/3 (`INITIAL_CELL_STEPS`); the refinement runs until the
    gap is within ``gap_tol`` or the work budget (`_work`) is spent.
    """
    work = _work(opts)
    ends = np.array([sc.start_m, sc.end_m])
    if spec.beam == "mrt":
        bound_fn: cells.CellBoundFn = mrtcells.mrt_cell_bounds
        up_ends, k_ends = mrtcells.mrt_end_bounds(sc, ends), 0
    else:
        bound_fn = cells.f_star_bounds(spec.sensing_security, CELL_TOL)
        _, _, _, up_ends, k_ends = per_slot_optimum(
            sc, ends, sensing_security=spec.sensing_security, rel_tol=opts.gap_tol / 2,
            bound=True)
    return run_bound(sc, bound_fn, float(np.sum(up_ends)), int(k_ends), value, opts, work,
                     MRT_RELAXATION if spec.beam == "mrt" else RELAXATION, report)


def run_bound(sc: Scenario, bound_fn: cells.CellBoundFn, end_bounds: float, end_sdps: int,
              value: float, opts: GlobalOptions, work: cells.Work, relaxation: dict,
              report: Any = None) -> dict:
    """`cells.branch_and_bound` of ``bound_fn`` (ends ``end_bounds``, bps/Hz summed) beside
    the verified ``value``, its work and ``relaxation`` stored with it (`_bound_stats`)."""
    out = cells.branch_and_bound(sc, bound_fn=bound_fn, incumbent=value,
                                 end_bounds=end_bounds,
                                 cell_m=opts.cell_m or sc.v_step_m / INITIAL_CELL_STEPS,
                                 gap_tol=opts.gap_tol, work=work,
                                 progress=None if report is None else (
                                     lambda ub, n: report(event="bound", message=(
                                         f"value {value:.4f}, bound {ub:.4f} bps/Hz "
                                         f"({n} cells)"))))
    out["upper_bound_bps_hz"] = max(out.pop("bound"), float(value))
    out["work"] = {"cell_budget": work.cells, "pixel_budget": work.pixel_elements,
                   "time_limit_s": opts.time_limit_s, "end_sdps": int(end_sdps)}
    out["relaxation"] = dict(relaxation)
    return out


# --------------------------------------------------------------------------- the method
def solve_one_user(sc: Scenario, spec: SchemeSpec, options: dict[str, Any],
                   warm_start: Result | None, progress: Progress | None) -> Result:
    """Method ``global`` for one scheme of a one-user scenario (signature of
    `nlp_isac.methods.registry.register_method`; the registered function,
    `nlp_isac.methods.globalopt.users.solve_global`, calls it for K = 1)."""
    opts = opt.parse_section(GlobalOptions, options.get("global") or {}, "global")
    t0 = time.perf_counter()
    stats: dict[str, Any] = {"solver": "global/t-search-ipm+dp+cell-bound", "gap_tol":
                             opts.gap_tol}

    def report(**event: Any) -> None:
        if progress:
            progress({"scheme": spec.name, "method": "global", **event})

    if spec.fixed_trajectory:
        return _straight_flight(sc, spec, opts, options, stats, t0)
    if spec.beam == "mrt":
        return _mrt_on_map(sc, spec, opts, options, stats, t0, report)
    return _map_scheme(sc, spec, opts, options, warm_start, stats, t0, report)


def _straight_flight(sc: Scenario, spec: SchemeSpec, opts: GlobalOptions,
                     options: dict[str, Any], stats: dict[str, Any], t0: float) -> Result:
    """``straight_flight``: the certified F* at every slot of the straight line."""
    ss = spec.sensing_security
    rho = secrecy.straight_trajectory(sc)
    b, A, lo, up, k = per_slot_optimum(sc, rho, sensing_security=ss,
                                       rel_tol=opts.gap_tol / 2, bound=opts.bound)
    if opts.polish:
        # the NLP may gain the last digits the bracket tolerance leaves; where a slot has
        # no certified design (a target in a disk's band leaves a sliver only the
        # verifier's tolerance admits), the AO's own design of that slot is a candidate
        starts: list[tuple[str, Result | None]] = [
            ("joint_nlp", _design_result(sc, spec.name, rho, b, A, stats))]
        if not np.all(_slot_ok(sc, rho, b, A, ss)):
            starts.append(("ao", None))
        for pol in _polish(sc, spec, starts, options):
            if np.allclose(pol.trajectory_m, rho):  # per slot: each slot checked alone
                b, A = _better_per_slot(sc, rho, (b, A), (pol.beam, pol.A_s), ss)
    value = secrecy.average_secrecy_rate(sc, rho, b, A)
    stats.update({"positions_evaluated": sc.slots, "sdps": k, "cells_evaluated": 0})
    if opts.bound:
        bound = float(np.mean(np.maximum(up, 0.0)))
        stats.update({"upper_bound_bps_hz": max(bound, value), "bound_certified": True,
                      "bound_complete": True})
    return _finish(sc, spec, rho, b, A, stats, t0, value, opts)


def _mrt_on_map(sc: Scenario, spec: SchemeSpec, opts: GlobalOptions, options: dict[str, Any],
                stats: dict[str, Any], t0: float, report: Callable[..., None]) -> Result:
    """``mrt``: the DP over the MRT design's value map on the fine raster, polished by the
    AO; its own bound (`_bound`: closed-form cell bounds of the MRT value)."""
    g, h, _ = opts.spacings(sc)
    fine = dp.raster(sc, h)
    pts = fine.points
    vals = np.full(len(pts), -np.inf)
    reach = np.flatnonzero(_reachable(sc, pts))
    for s in range(0, len(reach), 20000):
        sub = reach[s:s + 20000]
        bb, AA, ok = closed_forms.mrt_design(sc, pts[sub])
        r = secrecy.secrecy_rate(sc, pts[sub], bb, AA)
        vals[sub] = np.where(ok, r, -np.inf)
    rho, _ = dp.dp_path(sc, fine, vals.reshape(fine.shape))
    b, A, _ = closed_forms.mrt_design(sc, rho)
    value = secrecy.average_secrecy_rate(sc, rho, b, A)
    stats.update({"positions_evaluated": int(len(reach)), "raster_spacing_m": h,
                  "dp_value_bps_hz": value})
    if opts.polish:  # the raster path, refined by the AO's trajectory step (beam follows)
        for st in (_design_result(sc, spec.name, rho, b, A, stats), None):
            if not _honours(sc, "ao", spec):
                break
            pol = run_method(sc, spec.name, "ao", warm_start=st,
                             options=opt.restrict(AO_POLISH_OPTIONS, options))
            if pol.verified and pol.objective > value:
                value, rho, b, A = pol.objective, pol.trajectory_m, pol.beam, pol.A_s
    if opts.bound:  # the MRT scheme's own bound: the cell DP over its closed-form value
        bd = _bound(sc, spec, value, opts, report)
        stats.update(_bound_stats(bd))
    return _finish(sc, spec, rho, b, A, stats, t0, value, opts)


def _map_scheme(sc: Scenario, spec: SchemeSpec, opts: GlobalOptions, options: dict[str, Any],
                warm_start: Result | None, stats: dict[str, Any], t0: float,
                report: Callable[..., None]) -> Result:
    """``proposed``, ``no_sensing_security``: the DP path over the F* map, polished by the
    joint NLP (and the AO's starts), then the cell bound."""
    ss = spec.sensing_security
    report(event="map", message="F* map and DP path")
    rho = _map_path(sc, ss, opts, stats)
    stats["map_time_s"] = time.perf_counter() - t0
    b, A, _, _, k = per_slot_optimum(sc, rho, sensing_security=ss, rel_tol=opts.gap_tol / 2)
    stats["sdps"] = stats.get("map_sdps", 0) + k
    dp_value = secrecy.average_secrecy_rate(sc, rho, b, A)
    stats["dp_value_bps_hz"] = dp_value
    report(event="outer", iteration=1, objective=dp_value, time_s=time.perf_counter() - t0)
    # a design with a slot that fails the rigorous check competes only when nothing else does
    # (score, value, rho, b, A): a DP design with a slot that fails the rigorous check scores
    # -inf, so any verified polish replaces it (it is kept, and fails, only when none exists)
    ok = bool(np.all(_slot_ok(sc, rho, b, A, ss)))
    best = (dp_value if ok else -np.inf, dp_value, rho, b, A)
    if opts.polish:
        # the DP path; the joint NLP's and the AO's own starts (so that global is never below
        # joint_nlp or joint_nlp_from_ao); a verified warm start (the proposed design for its
        # relaxation)
        starts: list[tuple[str, Result | None]] = [
            ("joint_nlp", _design_result(sc, spec.name, rho, b, A, stats)),
            ("joint_nlp", None), ("joint_nlp_from_ao", None)]
        if warm_start is not None and verify(sc, warm_start.trajectory_m, warm_start.b,
                                             warm_start.A_s, caps=ss).ok:
            starts.append(("joint_nlp", warm_start))
        for pol in _polish(sc, spec, starts, options):
            if not pol.verified:
                continue
            b2, A2, _, _, k2 = per_slot_optimum(sc, pol.trajectory_m, sensing_security=ss,
                                                rel_tol=opts.gap_tol / 2)
            stats["sdps"] += k2
            bb, AA = _better_per_slot(sc, pol.trajectory_m, (pol.beam, pol.A_s), (b2, A2), ss)
            v = secrecy.average_secrecy_rate(sc, pol.trajectory_m, bb, AA)
            if v > best[0]:
                best = (v, v, pol.trajectory_m, bb, AA)
        report(event="outer", iteration=2, objective=best[1], time_s=time.perf_counter() - t0)
    stats["polish_time_s"] = time.perf_counter() - t0 - stats["map_time_s"]
    _, value, rho, b, A = best
    if opts.bound:
        report(event="bound", message=f"cell bound (value {value:.4f})")
        t_b = time.perf_counter()
        bd = _bound(sc, spec, value, opts, report)
        stats.update(_bound_stats(bd))
        stats["bound_time_s"] = time.perf_counter() - t_b
        report(event="bound", message=f"bound {bd['upper_bound_bps_hz']:.4f}")
    return _finish(sc, spec, rho, b, A, stats, t0, value, opts)


def _polish(sc: Scenario, spec: SchemeSpec, starts: list[tuple[str, Result | None]],
            options: dict[str, Any]) -> Iterator[Result]:
    """The polish runs of ``starts`` ((method, warm start) pairs), in order: each by a method
    that honours the scenario (`_honours`; the others are skipped), with the polish options."""
    for how, st in starts:
        if _honours(sc, how, spec):
            yield run_method(sc, spec.name, how, warm_start=st,
                             options=opt.restrict(POLISH_OPTIONS, options))


def _honours(sc: Scenario, method: str, spec: SchemeSpec) -> bool:
    """Whether ``method`` honours every feature of ``sc`` for scheme ``spec`` (a polish by a
    method that does not is skipped, never run on a silently simplified problem)."""
    return sc.features <= methods()[method].features_for(spec)


#: What `solve_one_user` honours itself: several targets and eavesdroppers and error disks
#: (`nlp_isac.methods.globalopt.position`), not the energy budget.
OWN_FEATURES = frozenset({"multiple_nodes", "uncertainty"})
#: Several users, for the optimized beams only (`nlp_isac.methods.globalopt.users`: the
#: bound's argument holds for a scheme whose one-user problem constrains A_s only through
#: the whole covariance; MRT's fixes A_s by its beam, so it is refused there).
USERS_FEATURE = frozenset({"multiple_users", "max_min_fairness"})


def global_features(spec: SchemeSpec) -> frozenset[str]:
    """The features method ``global`` honours for scheme ``spec`` (`register_method`).

    MRT designs come from `nlp_isac.steps.closed_forms.mrt_design` and are refined by the ``ao``
    method, so that scheme honours only what both do. A fixed (straight) trajectory also
    honours an energy budget: its energy is checked against the budget before any solve
    (`nlp_isac.methods.api.check_inputs`), and no step of the method moves it. Several
    users: the optimized beams only (`USERS_FEATURE`).
    """
    if spec.beam == "mrt":
        return OWN_FEATURES & methods()["ao"].features_for(spec)
    if spec.fixed_trajectory:
        return OWN_FEATURES | {"energy_budget"} | USERS_FEATURE
    return OWN_FEATURES | USERS_FEATURE


#: The parts of the bound's relaxation, as stored with every bound (``bound_relaxation``;
#: the proofs: ``docs/design/proofs.md``).
RELAXATION = {
    "cell": "per cell, the least of the user's rate at full power and, per eavesdropper, the "
            "phase-aligned {Phi_u, Phi_e} transport with the eavesdropper at one chosen point "
            "of its disk; target floors dropped; t-search dual bounds, constraints relaxed by "
            "the verifier's tolerance",
    "links": "cells of consecutive slots linked when their squares are at most V_max apart",
    "ends": "(P2) at rho_I and rho_F, relaxed by the verifier's tolerance",
    "pixels": "the last cells painted on square pixels, a DP over pixels at most V_max apart",
}

#: The parts of the MRT scheme's bound (``bound_relaxation`` of ``mrt``).
MRT_RELAXATION = {
    "cell": "per cell, the MRT design's secrecy rate bounded in closed form from the cell's "
            "distance and cosine ranges, per eavesdropper at one chosen point of its disk; "
            "where the floor repair may run, every sensing covariance under the caps and the "
            "power (mrtcells.mrt_cell_bounds)",
    "links": RELAXATION["links"],
    "ends": "the MRT design's own rate at rho_I and rho_F (a function of the position)",
    "pixels": RELAXATION["pixels"],
}


def _bound_stats(bd: dict) -> dict:
    """The bound's stats: value, work done and budget, and the relaxation it came from."""
    work = {"rounds": bd["rounds"], "cells_evaluated": bd["cells_evaluated"],
            "cells_refined": bd["cells_refined"], "sdps": bd["sdps"],
            "pixel_m": bd["pixel_m"], "pixel_elements": bd["pixel_elements"],
            "stop": bd["stop"], **bd["work"]}
    return {"upper_bound_bps_hz": bd["upper_bound_bps_hz"], "bound_certified": True,
            "bound_complete": bd["complete"], "cells_evaluated": bd["cells_evaluated"],
            "bound_sdps": bd["sdps"], "bound_rounds": bd["rounds"],
            "bound_history": bd["history"], "bound_history_cells": bd["history_cells"],
            "min_cell_m": bd["min_cell_m"], "bound_pixel_m": bd["pixel_m"],
            "bound_work": work, "bound_relaxation": bd["relaxation"],
            "initial_cells_time_s": bd["initial_cells_s"]}


def _finish(sc: Scenario, spec: SchemeSpec, rho: np.ndarray, b: np.ndarray, A: np.ndarray,
            stats: dict, t0: float, value: float, opts: GlobalOptions) -> Result:
    stats["solve_time_s"] = time.perf_counter() - t0
    stats.setdefault("iterations", 1)
    if "upper_bound_bps_hz" in stats:
        stats["gap_bps_hz"] = float(stats["upper_bound_bps_hz"] - value)
        closed = stats["gap_bps_hz"] <= opts.gap_tol * max(value, 1e-9)
        status = Status.CONVERGED if closed else Status.ITERATION_LIMIT
    else:
        stats.update({"upper_bound_bps_hz": math.inf, "gap_bps_hz": math.inf,
                      "bound_certified": False})
        status = Status.CONVERGED
    msg = (f"value {value:.4f}, bound {stats['upper_bound_bps_hz']:.4f} bps/Hz "
           f"({'certified' if stats.get('bound_certified') else 'not certified'})")
    return Result(spec.name, "global", status, np.array(rho, float), b, A,
                  np.array([value]), stats, message=msg)
