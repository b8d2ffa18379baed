"""Upper bounds of the MRT scheme's per-position value over square cells, in closed form.

The MRT design at a position (`nlp_isac.steps.closed_forms.mrt_design`) is the beam
``sqrt(q) u``, ``u = Phi_u / sqrt(M)``, at the largest power ``q <= P_max`` under every cap,
with ``A_s = 0`` wherever that beam meets every target floor (a *repair* adds a sensing
covariance elsewhere). `mrt_cell_bounds` bounds its worst-case secrecy rate over each cell
from the cell's rigorous distance and cosine ranges (`cells._distance_range`,
`cells.chosen_eavesdropper`, `cells.cosine_range`), with no SDP: per eavesdropper j at its
chosen point, ``R_u - R_e,j`` is monotone in every scalar. Cells where the repair cannot be
ruled out get the bound of every design whose beam is along ``Phi_u`` (any ``A_s``, the
caps and the power kept). Inputs: a scenario, cell centres (C, 2) and half sides (C,),
metres. Output: bounds (C,) bps/Hz, >= 0, each at least the MRT value of every design a
method can report at any point of its cell (the verifier's tolerance included). The proofs:
``docs/design/proofs.md``.
"""

from __future__ import annotations

import numpy as np

from nlp_isac.core.result import VERIFY_RTOL
from nlp_isac.core.scenario import Scenario
from nlp_isac.methods.globalopt import cells
from nlp_isac.model import secrecy
from nlp_isac.steps import closed_forms
from nlp_isac.steps.closed_forms import CAP_MARGIN

__all__ = ["END_SLACK", "REPAIR_PIECES", "mrt_cell_bounds", "mrt_end_bounds", "no_repair"]

#: Pieces of the power interval in the bound of a cell where the repair may run.
REPAIR_PIECES = 32
#: Absolute slack (bps/Hz) of the MRT value at a fixed end (round-off between batches).
END_SLACK = 1e-9
#: Relative slack of the designs' constraints that the bounds allow (the verifier's).
_TOL = VERIFY_RTOL


def _diff_range(sc: Scenario, centre: np.ndarray, half: np.ndarray, node: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Range of ``D/d_node - D/d_u`` (the direction-cosine difference of a node and the
    user) over the cells, (C,) each (`cells.difference_range`)."""
    return cells.difference_range(sc, centre, half, node, np.asarray(sc.user_m, float))


def no_repair(sc: Scenario, centre: np.ndarray, half: np.ndarray) -> np.ndarray:
    """(C,) bool: at every point of the cell the MRT beam alone meets every target floor,
    so `mrt_design` returns ``A_s = 0`` there (False where that is not proven).

    Proven only without error disks: the MRT power is ``q = P min(1, min_j Gamma_j d_j^2
    (1 - m) / (P M c_j^2))`` (m = `CAP_MARGIN`, c_j the user-eavesdropper cosine), at least
    its value at the largest c_j and the smallest d_j; a target's gain ``q M c_t^2`` is at
    least that with the smallest c_t, and its floor ``Gamma_t d_t^2 (1 + m)`` at most that
    at the largest d_t.
    """
    M, P = sc.antennas, sc.p_max_w
    C = len(half)
    if sc.uncertain or M < 2:
        return np.zeros(C, bool)
    q = np.full(C, P)
    for j in range(sc.n_eavesdroppers):
        e = np.asarray(sc.eavesdroppers[j], float)
        de_min, _ = cells._distance_range(sc, centre, half, e)
        _, c_hi = cells.cosine_range(M, *_diff_range(sc, centre, half, e))
        with np.errstate(divide="ignore"):
            pc = sc.gamma_e_all[j] * de_min**2 * (1.0 - CAP_MARGIN) / (M * c_hi**2)
        q = np.minimum(q, pc)
    ok = np.ones(C, bool)
    for i in range(sc.n_targets):
        t = np.asarray(sc.targets[i], float)
        _, dt_max = cells._distance_range(sc, centre, half, t)
        ct_lo, _ = cells.cosine_range(M, *_diff_range(sc, centre, half, t))
        need = sc.gamma_t_all[i] * dt_max**2 * (1.0 + CAP_MARGIN)
        ok &= q * M * ct_lo**2 >= need * (1.0 + 1e-9)
    return ok


def mrt_cell_bounds(sc: Scenario, centre: np.ndarray, half: np.ndarray
                    ) -> tuple[np.ndarray, int]:
    """Upper bounds of the MRT scheme's secrecy rate over square cells, (C,) bps/Hz, and the
    SDPs solved (0: closed form; the signature of `cells.cell_bounds`).

    Per eavesdropper j at its chosen point (`cells.chosen_eavesdropper`) with
    ``alpha = a M / d_u^2``, ``beta = a M c^2 / d_e^2`` (a = beta0 / sigma^2), the beam's
    power q is at most ``q_max = min(P, Gamma_j d_e^2 / (M c^2))`` (1 + tol) and:

    * without repair (`no_repair`), ``log2((1 + alpha q) / (1 + beta q))`` increases in q
      where it is positive, so it is at most its value at ``q_max``, where
      ``beta q_max = min(beta P, a Gamma_j)``: bounded by ``alpha`` at ``d_u,min``, ``q_max``
      and ``beta`` at ``c_lo``, ``d_e,max``;
    * otherwise `_repair_bound`.

    The least over j is kept, floored at 0 (the scheme's ``[.]^+``).
    """
    centre = np.atleast_2d(np.asarray(centre, float))
    half = np.asarray(half, float)
    M, P, G = sc.antennas, sc.p_max_w * (1.0 + _TOL), sc.beta0 / sc.noise_w
    du_min, _ = cells._distance_range(sc, centre, half, sc.user_m)
    alpha = G * M / du_min**2
    plain = no_repair(sc, centre, half)
    best = np.full(len(half), np.inf)
    for j in range(sc.n_eavesdroppers):
        ch = cells.chosen_eavesdropper(sc, centre, half, j)
        c_lo, _ = cells.cosine_range(M, ch.diff_lo, ch.diff_hi)
        gam = ch.gamma_e * (1.0 + _TOL)
        with np.errstate(divide="ignore"):
            q_max = np.minimum(P, gam * ch.d_max**2 / (M * c_lo**2))
        beta = G * M * c_lo**2 / ch.d_max**2
        tight = np.log2(1.0 + alpha * q_max) - np.log2(1.0 + np.minimum(beta * P, G * gam))
        de_min = _chosen_min_distance(sc, centre, half, j)
        loose = _repair_bound(alpha, beta, q_max, G * gam, G * M / de_min**2, P)
        best = np.minimum(best, np.where(plain, tight, np.maximum(tight, loose)))
    if sc.n_eavesdroppers == 0:
        best = np.log2(1.0 + alpha * P)
    return np.maximum(best, 0.0), 0


def _chosen_min_distance(sc: Scenario, centre: np.ndarray, half: np.ndarray, j: int
                         ) -> np.ndarray:
    """Lower bound of the chosen eavesdropper's distance over the cells, (C,) metres: the
    chosen distance ``clamp(d_u, d_min, d_max)`` is at least ``d_min``, the disk's nearest
    distance, at least that of the nearest horizontal offset ``h_e,min - r``."""
    h_min, _ = cells._horizontal_range(centre, half, np.asarray(sc.eavesdroppers[j], float))
    return np.sqrt(np.maximum(h_min - float(sc.error_m[j]), 0.0) ** 2 + sc.altitude_m**2)


def _repair_bound(alpha: np.ndarray, beta: np.ndarray, q_max: np.ndarray, cap: float,
                  gamma: np.ndarray, P: float, pieces: int = REPAIR_PIECES) -> np.ndarray:
    """Bound of ``log2(1 + alpha q / (1 + i_u)) - log2(1 + beta q / (1 + i_e))`` over every
    beam power ``q in [0, q_max]``, ``i_u >= 0`` and eavesdropper interference
    ``0 <= i_e <= I(q) = min(cap - beta q, gamma (P - q))`` (the cap ``beta q + i_e <= a
    Gamma`` and the power ``i_e <= a M tr(A_s) / d_e^2``), (C,) bps/Hz.

    ``i_u = 0`` and ``i_e = I(q)`` are the worst cases; ``beta q / (1 + I(q))`` is
    nondecreasing in q (I is nonincreasing), so on a piece ``[q_a, q_b]`` the value is at
    most ``log2(1 + alpha q_b) - log2(1 + beta q_a / (1 + I(q_a)))``.
    """
    q_max = np.where(np.isfinite(q_max), q_max, P)
    cap = np.broadcast_to(np.asarray(cap, float), q_max.shape)
    f = np.linspace(0.0, 1.0, pieces + 1)
    q = q_max[:, None] * f[None, :]                                       # (C, pieces + 1)
    inter = np.maximum(np.minimum(cap[:, None] - beta[:, None] * q,
                                  gamma[:, None] * (P - q)), 0.0)
    eve = np.log2(1.0 + beta[:, None] * q / (1.0 + inter))
    user = np.log2(1.0 + alpha[:, None] * q)
    return np.max(user[:, 1:] - eve[:, :-1], axis=1)


def mrt_end_bounds(sc: Scenario, points: np.ndarray) -> np.ndarray:
    """Bounds of the MRT value at fixed positions (rho_I, rho_F), (K,) bps/Hz.

    At a fixed position every MRT design is the one of `mrt_design` there (the design is a
    function of the position), so its rate, plus `END_SLACK` for round-off between batches,
    bounds it; where that design is infeasible, `mrt_cell_bounds` of a point.
    """
    pts = np.atleast_2d(np.asarray(points, float))
    b, A, ok = closed_forms.mrt_design(sc, pts)
    rate = secrecy.secrecy_rate(sc, pts, b, A) + END_SLACK
    return np.where(ok, rate, mrt_cell_bounds(sc, pts, np.zeros(len(pts)))[0])
