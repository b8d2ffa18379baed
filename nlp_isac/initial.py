"""Initial trajectories and the threshold feasibility checks that run before any solver.

The paper leaves the AO's initial trajectory open. Straight flight is a poor local optimum
when it passes near the eavesdropper, so the AO starts from the best of several candidates:

* ``straight``: the uniform-speed straight line;
* ``dp``: a dynamic-programming path over a grid of the reachable region that maximizes the
  sum over slots of a cheap per-position *proxy* secrecy rate, under the exact speed and
  end-point constraints (1), (2). The proxy is the secrecy rate of the best single beam at
  that position with no sensing covariance: the principal generalized eigenvector of
  ``(I/P + H_u, I/P + H_e)`` (the rank-one secrecy beam), scaled down to meet the
  eavesdropper cap (13d); positions where that beam misses the target floor (13c) count as
  zero, positions where no covariance at all meets (13c) with (13d) are excluded.

The same grid tells, before any solve, whether the thresholds can be met at all: a slot whose
reachable positions all fail the closed-form test in `max_target_gain_w` is reported with the
threshold to change.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from nlp_isac import model
from nlp_isac.errors import ScenarioError, distinct
from nlp_isac.scenario import Scenario

#: Grid points per V_max in the DP initializer.
GRID_PER_STEP = 3
#: Largest number of grid points along a side of the DP grid (long paths get a coarser grid).
MAX_GRID_SIDE = 240


#: Largest estimated peak memory (bytes) and time (seconds) of one solve that `check_size`
#: lets through.
MEMORY_LIMIT_B = 8e9
TIME_LIMIT_S = 24 * 3600.0


# --------------------------------------------------------------------------- size estimate
def size_estimate(sc: Scenario) -> tuple[float, float, str]:
    """Rough peak memory and time of one AO solve of one scheme, and the dominant field.

    A fit to ``nlp-isac run --schemes proposed`` on the 2-core development machine
    (2026-12-15; N = 24..192 at M = 4, M = 4..128 at N = 24; within 25 %):

    * memory ``0.25 GB + 130 kB N^2`` (the compiled cvxpy problems grow as N^2)
      ``+ 110 B K M^2`` (the DP proxy's per-position M x M matrices over the K grid points)
      ``+ 2 B N K`` (the DP's back pointers);
    * time ``6.5 ns K M^3`` (the proxy's eigenproblems) ``+ 15 x 0.45 s (N / 24)^1.6``
      (typical outer iterations times the time of one).

    Returns
    -------
    memory_b, time_s : float
    field : {"slots", "antennas"}
        The field whose term dominates the memory.
    """
    N, M = float(sc.slots), float(sc.antennas)
    K = float(np.prod(_grid_counts(sc)))
    cvx = 1.3e5 * N**2
    proxy = 110.0 * K * M**2
    memory = 2.5e8 + cvx + proxy + 2.0 * N * K
    seconds = 6.5e-9 * K * M**3 + 15 * 0.45 * (N / 24.0) ** 1.6
    return memory, seconds, "slots" if cvx + 2.0 * N * K >= proxy else "antennas"


def check_size(sc: Scenario) -> None:
    """Refuse a scenario whose estimated memory or time (`size_estimate`) is over the limits
    `MEMORY_LIMIT_B`, `TIME_LIMIT_S`, with the estimate in the message."""
    memory, seconds, field = size_estimate(sc)
    if memory <= MEMORY_LIMIT_B and seconds <= TIME_LIMIT_S:
        return
    raise ScenarioError(
        field, f"is {getattr(sc, field)} (with slots = {sc.slots}, antennas = {sc.antennas}): "
        f"one solve would need about {memory / 1e9:.3g} GB of memory and "
        f"{seconds / 3600:.3g} h, over the limits {MEMORY_LIMIT_B / 1e9:g} GB and "
        f"{TIME_LIMIT_S / 3600:g} h",
        "use fewer slots or antennas")


# --------------------------------------------------------------------------- closed forms
def max_target_gain_w(sc: Scenario, lk: model.Links, *, sensing_security: bool) -> np.ndarray:
    """Largest target beampattern gain reachable at each position, watts, (N,).

    ``max Phi_t^H E Phi_t`` over ``E >= 0`` with ``tr E <= P_max`` and, with sensing security,
    ``Phi_e^H E Phi_e <= Gamma_e d_e^2``. With two constraints a rank-one E is optimal; writing
    ``w = x u_e + y u_perp`` (``u_e = Phi_e / sqrt(M)``) gives the closed form
    ``(|alpha| x + |beta| y)^2`` with ``alpha = u_e^H Phi_t``, ``|beta|^2 = M - |alpha|^2``.
    """
    M, P = sc.antennas, sc.p_max_w
    if not sensing_security:
        return np.full(lk.d_t.shape, M * P)
    cap = model.eavesdropper_threshold_w(sc, lk.d_e)
    alpha = np.abs(np.einsum("ni,ni->n", lk.phi_e.conj(), lk.phi_t)) / np.sqrt(M)
    beta = np.sqrt(np.maximum(M - alpha**2, 0.0))
    x_free = np.sqrt(P) * alpha / np.sqrt(M)
    x_cap = np.sqrt(cap / M)
    x = np.minimum(x_free, x_cap)
    y = np.sqrt(np.maximum(P - x**2, 0.0))
    return np.where(x_free <= x_cap, M * P, (alpha * x + beta * y) ** 2)


def secrecy_beam(sc: Scenario, lk: model.Links, *, sensing_security: bool) -> np.ndarray:
    """Best single beam without sensing covariance, scaled to the caps, (N, M) complex.

    The principal generalized eigenvector of ``(I/P + h_u h_u^H, I/P + h_e h_e^H)`` at full
    power maximizes ``(1 + |h_u^H b|^2) / (1 + |h_e^H b|^2)``; it is scaled down, when needed,
    to meet the eavesdropper cap (13d) (the ratio grows with the power when positive).
    """
    M, P = sc.antennas, sc.p_max_w
    eye = np.eye(M)[None]
    Qu = eye / P + np.einsum("ni,nj->nij", lk.h_u, lk.h_u.conj())
    Qe = eye / P + np.einsum("ni,nj->nij", lk.h_e, lk.h_e.conj())
    L = np.linalg.cholesky(Qe)
    Li = np.linalg.inv(L)
    C = Li @ Qu @ np.conj(np.swapaxes(Li, 1, 2))
    _, V = np.linalg.eigh(C)
    v = np.einsum("nji,nj->ni", Li.conj(), V[:, :, -1])  # L^{-H} y
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    b = np.sqrt(P) * v
    if sensing_security:
        b *= cap_scale(sc, lk, b)[:, None]
    return b


def cap_scale(sc: Scenario, lk: model.Links, b: np.ndarray) -> np.ndarray:
    """Amplitude factor <= 1 bringing beam b under the eavesdropper cap (13d), (N,)."""
    gain = model.beam_gain(lk.phi_e, b)
    cap = model.eavesdropper_threshold_w(sc, lk.d_e) * (1.0 - 1e-7)
    return np.sqrt(np.minimum(1.0, cap / np.maximum(gain, 1e-300)))


def mrt_beam(sc: Scenario, lk: model.Links) -> np.ndarray:
    """MRT baseline beam ``sqrt(min(P_max, P_c)) g_u / ||g_u||``, (N, M) complex.

    ``P_c`` is the largest power meeting the eavesdropper cap (13d) (with a 1e-7 relative
    margin so that the verifier's 1e-6 test holds).
    """
    u = lk.h_u / np.linalg.norm(lk.h_u, axis=1, keepdims=True)
    b = np.sqrt(sc.p_max_w) * u
    return b * cap_scale(sc, lk, b)[:, None]


def mrt_design(sc: Scenario, lk: model.Links) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The MRT baseline design at each position: (b (N, M), A_s (N, M, M), feasible (N,)).

    ``A_s = 0`` wherever the MRT beam of `mrt_beam` meets the target floor (13c). Where it
    cannot (in the paper scenario: the fixed end point rho_F), A_s = 0 would make the baseline
    infeasible, so the smallest sensing covariance ``p_s w w^H`` that restores (13c) is added,
    with ``w`` the part of Phi_t orthogonal to Phi_e (no leakage to the eavesdropper, so (13d)
    still holds); the MRT power is lowered only if the budget (13e) requires it. ``feasible``
    is False where even that fails (e.g. M = 1).
    """
    P = sc.p_max_w
    margin = 1.0 + 1e-7
    b = mrt_beam(sc, lk)
    N, M = b.shape
    A = np.zeros((N, M, M), complex)
    need = model.target_threshold_w(sc, lk.d_t) * margin
    a_gain = model.beam_gain(lk.phi_t, b)
    feasible = a_gain >= need
    if M < 2 or np.all(feasible):
        return b, A, feasible
    ue = lk.phi_e / np.sqrt(M)
    w = lk.phi_t - np.einsum("ni,ni->n", ue.conj(), lk.phi_t)[:, None] * ue
    wn = np.linalg.norm(w, axis=1)
    ok_w = wn > 1e-9 * np.sqrt(M)
    w = w / np.where(ok_w, wn, 1.0)[:, None]
    c = np.abs(np.einsum("ni,ni->n", lk.phi_t.conj(), w)) ** 2      # gain of w at the target
    q = np.sum(np.abs(b) ** 2, axis=1)                             # MRT power
    a = a_gain / np.maximum(q, 1e-300)                             # gain per watt of MRT
    p_s = np.maximum(need - q * a, 0.0) / np.maximum(c, 1e-300)
    over = q + p_s > P * (1.0 - 1e-7)
    # lower the MRT power: q (1 - a/c) <= P - need/c  (needs c > a)
    with np.errstate(divide="ignore", invalid="ignore"):
        q_max = (P * (1.0 - 1e-7) - need / c) / (1.0 - a / c)
    q_new = np.where(over, np.clip(q_max, 0.0, q), q)
    p_new = np.maximum(need - q_new * a, 0.0) / np.maximum(c, 1e-300)
    fixable = ~feasible & ok_w & np.isfinite(q_new) & (~over | ((c > a) & (q_max >= 0.0)))
    fixable &= q_new + p_new <= P * (1.0 - 1e-7) * (1.0 + 1e-12)
    scale = np.sqrt(np.where(fixable, q_new / np.maximum(q, 1e-300), 1.0))
    b = b * scale[:, None]
    A = np.where(fixable[:, None, None],
                 p_new[:, None, None] * np.einsum("ni,nj->nij", w, w.conj()), 0.0)
    return b, A, feasible | fixable


# --------------------------------------------------------------------------- the proxy
def proxy_value(sc: Scenario, points: np.ndarray, *, sensing_security: bool, beam: str
                ) -> tuple[np.ndarray, np.ndarray]:
    """Per-position proxy secrecy rate and feasibility, each (K,).

    Parameters
    ----------
    points : (K, 2) float
        Candidate UAV positions, metres.
    beam : {"optimized", "mrt"}
        Proxy beam: the secrecy beam of `secrecy_beam`, or the MRT beam (whose value is the
        scheme's true per-slot rate).

    Returns
    -------
    value : (K,) float, bps/Hz
    feasible : (K,) bool
        Whether some design meets the thresholds at that position (for ``"mrt"``: whether the
        MRT beam meets the target floor).
    """
    lk = model.links(sc, points)
    need = model.target_threshold_w(sc, lk.d_t) * (1.0 + 1e-6)
    if beam == "mrt":
        b, A, feasible = mrt_design(sc, lk)
        return np.where(feasible, model.secrecy_rate(sc, points, b, A), 0.0), feasible
    b = secrecy_beam(sc, lk, sensing_security=sensing_security)
    meets = model.beam_gain(lk.phi_t, b) >= need
    feasible = max_target_gain_w(sc, lk, sensing_security=sensing_security) >= need
    zero = np.zeros((len(points), sc.antennas, sc.antennas), complex)
    r = model.secrecy_rate(sc, points, b, zero)
    return np.where(meets, r, 0.0), feasible


# --------------------------------------------------------------------------- the DP path
def _grid_layout(sc: Scenario) -> tuple[float, int, int, int, int]:
    """Spacing h and the grid points left/right/below/above rho_I (see `_grid`)."""
    # V_max / GRID_PER_STEP, coarsened (down to V_max) for long paths so that the grid keeps
    # about MAX_GRID_SIDE points a side
    h = min(sc.v_step_m, max(sc.v_step_m / GRID_PER_STEP, sc.max_path_m / MAX_GRID_SIDE))
    start, end = np.asarray(sc.start_m), np.asarray(sc.end_m)
    centre = 0.5 * (start + end)
    radius = 0.5 * sc.max_path_m + h
    nx_lo = int(np.ceil((start[0] - (centre[0] - radius)) / h))
    nx_hi = int(np.ceil(((centre[0] + radius) - start[0]) / h))
    ny_lo = int(np.ceil((start[1] - (centre[1] - radius)) / h))
    ny_hi = int(np.ceil(((centre[1] + radius) - start[1]) / h))
    return h, nx_lo, nx_hi, ny_lo, ny_hi


def _grid_counts(sc: Scenario) -> tuple[int, int]:
    """Points of the DP grid along x and y (without building it)."""
    _, nx_lo, nx_hi, ny_lo, ny_hi = _grid_layout(sc)
    return nx_lo + nx_hi + 1, ny_lo + ny_hi + 1


def _grid(sc: Scenario) -> tuple[np.ndarray, np.ndarray, float]:
    """Grid anchored at rho_I covering the reachable ellipse; returns (xs, ys, spacing)."""
    h, nx_lo, nx_hi, ny_lo, ny_hi = _grid_layout(sc)
    start = np.asarray(sc.start_m)
    xs = start[0] + h * np.arange(-nx_lo, nx_hi + 1)
    ys = start[1] + h * np.arange(-ny_lo, ny_hi + 1)
    return xs, ys, h


def _shift(a: np.ndarray, dy: int, dx: int, fill: float) -> np.ndarray:
    """out[y, x] = a[y - dy, x - dx] (fill outside)."""
    out = np.full_like(a, fill)
    ny, nx = a.shape
    ys_dst = slice(max(dy, 0), ny + min(dy, 0))
    xs_dst = slice(max(dx, 0), nx + min(dx, 0))
    ys_src = slice(max(-dy, 0), ny + min(-dy, 0))
    xs_src = slice(max(-dx, 0), nx + min(-dx, 0))
    out[ys_dst, xs_dst] = a[ys_src, xs_src]
    return out


def dp_trajectory(sc: Scenario, value: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                  *, what: str = "gamma_t") -> np.ndarray:
    """Trajectory maximizing sum_n value(rho[n]) over a grid under (1) and (2).

    Parameters
    ----------
    value : callable
        ``value(points (K, 2)) -> (value (K,), feasible (K,))``.
    what : str
        Threshold names for the error message.

    Returns
    -------
    (N, 2) float, metres

    Raises
    ------
    ScenarioError
        When no grid path meets the thresholds at every slot.
    """
    N, V = sc.slots, sc.v_step_m
    start, end = np.asarray(sc.start_m), np.asarray(sc.end_m)
    xs, ys, h = _grid(sc)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    val, feas = value(pts)
    val = val.reshape(gx.shape)
    feas = feas.reshape(gx.shape)
    d_start = np.hypot(gx - start[0], gy - start[1])
    d_end = np.hypot(gx - end[0], gy - end[1])
    tol = 1e-9 * V
    r = int(np.floor(V / h + 1e-9))
    offsets = [(dy, dx) for dy in range(-r, r + 1) for dx in range(-r, r + 1)
               if np.hypot(dx, dy) * h <= V + tol]
    neg = -np.inf
    # slot 1 (index 1) reachable from rho_I directly
    score = np.where((d_start <= V + tol) & (d_end <= (N - 2) * V + tol) & feas, val, neg)
    back: list[np.ndarray] = []
    for n in range(2, N - 1):
        allowed = (d_start <= n * V + tol) & (d_end <= (N - 1 - n) * V + tol) & feas
        best = np.full(score.shape, neg)
        arg = np.zeros(score.shape, dtype=np.int16)
        for k, (dy, dx) in enumerate(offsets):
            cand = _shift(score, dy, dx, neg)
            better = cand > best
            best = np.where(better, cand, best)
            arg = np.where(better, k, arg)
        score = np.where(allowed & np.isfinite(best), best + val, neg)
        back.append(arg)
        if not np.any(np.isfinite(score)):
            raise ScenarioError(
                what, f"no reachable position at slot {n + 1} meets the beampattern thresholds",
                "lower gamma_t, raise gamma_e or p_max_w, or move the nodes")
    final = np.where(d_end <= V + tol, score, neg)
    if not np.any(np.isfinite(final)):
        raise ScenarioError(what, "no flyable path meets the beampattern thresholds at every "
                            "slot", "lower gamma_t, raise gamma_e or p_max_w")
    iy, ix = np.unravel_index(int(np.argmax(final)), final.shape)
    path = [(iy, ix)]
    for arg in reversed(back):
        dy, dx = offsets[int(arg[iy, ix])]
        iy, ix = iy - dy, ix - dx
        path.append((iy, ix))
    path.reverse()
    rho = np.empty((N, 2))
    rho[0], rho[-1] = start, end
    for n, (iy, ix) in enumerate(path, start=1):
        rho[n] = (xs[ix], ys[iy])
    return rho


# --------------------------------------------------------------------------- checks
def threshold_names(sensing_security: bool) -> str:
    return "gamma_t/gamma_e" if sensing_security else "gamma_t"


def slot_feasibility(sc: Scenario, rho: np.ndarray, *, sensing_security: bool,
                     beam: str = "optimized") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-slot test that some design meets the thresholds at the positions ``rho``.

    Returns
    -------
    ok : (N,) bool
    gain : (N,) float
        Best target gain (for ``beam="mrt"``: the MRT design's), watts.
    need : (N,) float
        Target floor with the 1e-6 margin, watts.
    """
    lk = model.links(sc, rho)
    need = model.target_threshold_w(sc, lk.d_t) * (1.0 + 1e-6)
    if beam == "mrt":
        b, A, ok = mrt_design(sc, lk)
        return ok, model.beampattern(lk.phi_t, b, A), need
    gain = max_target_gain_w(sc, lk, sensing_security=sensing_security)
    return gain >= need, gain, need


def check_fixed_trajectory(sc: Scenario, rho: np.ndarray, *, sensing_security: bool,
                           beam: str = "optimized") -> None:
    """Raise `ScenarioError` when some slot of a fixed trajectory admits no feasible beam."""
    ok, gain, need = slot_feasibility(sc, rho, sensing_security=sensing_security, beam=beam)
    bad = np.flatnonzero(~ok)
    if len(bad):
        n = int(bad[0])
        g, f = distinct(float(gain[n]), float(need[n]))
        raise ScenarioError(
            threshold_names(sensing_security),
            f"at slot {n + 1} (UAV at ({rho[n, 0]:.2f}, {rho[n, 1]:.2f}) m) the best target gain "
            f"{g} W is below the floor gamma_t*d_t^2 = {f} W"
            + (" under the eavesdropper cap" if sensing_security else ""),
            "lower gamma_t, raise gamma_e or p_max_w")


@functools.lru_cache(maxsize=16)
def _dp_path(sc: Scenario, sensing_security: bool, beam: str) -> np.ndarray:
    """End points checked exactly, then the DP path (read-only; cached so that the input
    check and the AO's initial candidates compute it once)."""
    ends = np.array([sc.start_m, sc.end_m])
    check_fixed_trajectory(sc, ends, sensing_security=sensing_security, beam=beam)
    rho = dp_trajectory(sc, lambda p: proxy_value(sc, p, sensing_security=sensing_security,
                                                  beam=beam),
                        what=threshold_names(sensing_security))
    rho.setflags(write=False)
    return rho


def check_thresholds(sc: Scenario, *, sensing_security: bool, beam: str = "optimized",
                     fixed_trajectory: bool = False) -> None:
    """Reject thresholds that no design can meet, before any solver runs.

    End points are checked exactly; intermediate slots over the DP grid of the reachable
    region (a path through feasible positions must exist).
    """
    if fixed_trajectory:
        check_fixed_trajectory(sc, model.straight_trajectory(sc),
                               sensing_security=sensing_security, beam=beam)
    else:
        _dp_path(sc, sensing_security, beam)


def initial_candidates(sc: Scenario, *, sensing_security: bool, beam: str = "optimized"
                       ) -> dict[str, np.ndarray]:
    """Candidate initial trajectories of the AO, by name (see the module docstring).

    Raises
    ------
    ScenarioError
        When the thresholds cannot be met (see `check_thresholds`).
    """
    out = {"dp": _dp_path(sc, sensing_security, beam).copy()}
    straight = model.straight_trajectory(sc)
    if np.all(slot_feasibility(sc, straight, sensing_security=sensing_security, beam=beam)[0]):
        out["straight"] = straight
    return out
