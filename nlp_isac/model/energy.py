"""Propulsion power and flight energy of a rotary-wing UAV.

The power model of Y. Zeng, J. Xu and R. Zhang, "Energy Minimization for Wireless
Communication With Rotary-Wing UAV", IEEE TWC 2019, eq. (12):

    P(V) = P0 (1 + 3 V^2 / U_tip^2)
           + P_i (sqrt(1 + V^4 / (4 v0^4)) - V^2 / (2 v0^2))^(1/2)
           + 1/2 d0 rho_air s A V^3,

with V the horizontal speed (m/s), and the flight energy of a trajectory

    E = sum_{n=1}^{N-1} t_s P(||rho[n+1] - rho[n]|| / t_s)   (joules),

the speed being constant within each of the N - 1 moves. Its constants are `Scenario` fields
(`nlp_isac.core.scenario.ENERGY_FIELDS`); the budget is ``Scenario.energy_budget_j``.
"""

from __future__ import annotations

import math

import numpy as np

from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.scenario import Scenario


def propulsion_power_w(sc: Scenario, speed_m_s: np.ndarray | float) -> np.ndarray:
    """Propulsion power P(V), watts, of the same shape as ``speed_m_s`` (m/s, >= 0)."""
    v = np.asarray(speed_m_s, dtype=float)
    w = v * v
    v0 = sc.mean_rotor_induced_velocity_m_s
    a = w / (2.0 * v0 * v0)
    # sqrt(1 + a^2) - a, written as 1 / (sqrt(1 + a^2) + a): no cancellation at high speed
    induced = np.sqrt(1.0 / (np.sqrt(1.0 + a * a) + a))
    parasite = 0.5 * sc.fuselage_drag_ratio * sc.air_density_kg_m3 * sc.rotor_solidity * \
        sc.rotor_disc_area_m2 * w * v
    return (sc.blade_profile_power_w * (1.0 + 3.0 * w / sc.rotor_tip_speed_m_s ** 2)
            + sc.induced_power_w * induced + parasite)


def slot_speeds_m_s(sc: Scenario, rho: np.ndarray) -> np.ndarray:
    """Speed of each move ``||rho[n+1] - rho[n]|| / t_s``, (N - 1,) float, m/s."""
    rho = np.asarray(rho, dtype=float)
    return np.linalg.norm(np.diff(rho, axis=0), axis=-1) / sc.slot_s


def energy_per_slot_j(sc: Scenario, rho: np.ndarray) -> np.ndarray:
    """Propulsion energy of each move, t_s P(V_n), (N - 1,) float, joules."""
    return sc.slot_s * propulsion_power_w(sc, slot_speeds_m_s(sc, rho))


def flight_energy_j(sc: Scenario, rho: np.ndarray) -> float:
    """Flight energy E of trajectory ``rho`` (N, 2), joules."""
    return float(np.sum(energy_per_slot_j(sc, rho)))


def _speed_grid(sc: Scenario, points: int = 20001) -> np.ndarray:
    return np.linspace(0.0, sc.v_max_m_s, points)


def min_power_speed_m_s(sc: Scenario) -> float:
    """The speed in [0, v_max] of least power (the maximum-endurance speed), m/s."""
    v = _speed_grid(sc)
    k = int(np.argmin(propulsion_power_w(sc, v)))
    lo, hi = v[max(k - 1, 0)], v[min(k + 1, len(v) - 1)]
    for _ in range(80):  # golden section on the bracketing grid cell (P is unimodal there)
        m1 = hi - 0.6180339887498949 * (hi - lo)
        m2 = lo + 0.6180339887498949 * (hi - lo)
        if propulsion_power_w(sc, m1) <= propulsion_power_w(sc, m2):
            hi = m2
        else:
            lo = m1
    return float(0.5 * (lo + hi))


def min_flight_energy_j(sc: Scenario) -> float:
    """The least flight energy of any flyable trajectory from rho_I to rho_F, joules.

    Every move needs displacement; the moves' lengths must add up to at least
    L = ||rho_F - rho_I|| (zig-zags waste length, never save it), each at most V_max. A
    move slower than the least-power speed V* can be sped up to V* at less power and more
    length, so an optimum has every V_n >= V*; on [V*, v_max] P is convex (checked here on
    a grid; otherwise the convex envelope gives a lower bound), so equal speeds are optimal:

        E_min = (N - 1) t_s P(max(V*, L / ((N - 1) t_s))).
    """
    n_moves = sc.slots - 1
    length = math.dist(sc.start_m, sc.end_m)
    v_star = min_power_speed_m_s(sc)
    v_bar = max(v_star, min(length / (n_moves * sc.slot_s), sc.v_max_m_s))
    grid = np.linspace(v_star, sc.v_max_m_s, 2001)
    p = propulsion_power_w(sc, grid)
    if len(grid) > 2 and np.min(p[:-2] - 2.0 * p[1:-1] + p[2:]) < -1e-9 * np.max(p):
        # not convex there: the lower convex envelope at v_bar bounds the average power
        hull = _lower_hull(grid, p)
        return float(n_moves * sc.slot_s * np.interp(v_bar, grid[hull], p[hull]))
    return float(n_moves * sc.slot_s * propulsion_power_w(sc, v_bar))


def _lower_hull(x: np.ndarray, y: np.ndarray) -> list[int]:
    hull: list[int] = []
    for i in range(len(x)):
        while len(hull) >= 2:
            a, b = hull[-2], hull[-1]
            if (y[b] - y[a]) * (x[i] - x[a]) >= (y[i] - y[a]) * (x[b] - x[a]):
                hull.pop()
            else:
                break
        hull.append(i)
    return hull


def check_budget(sc: Scenario) -> None:
    """Raise `ScenarioError` naming ``energy_budget_j`` when no flyable trajectory fits it."""
    if sc.energy_budget_j is None:
        return
    need = min_flight_energy_j(sc)
    if sc.energy_budget_j < need:
        raise ScenarioError("energy_budget_j",
                            f"is {sc.energy_budget_j:.6g} J, below the least energy "
                            f"{need:.6g} J of any flight from start_m to end_m",
                            f"raise it to at least {need:.6g} J, or move end_m closer")


def min_energy_trajectory(sc: Scenario) -> np.ndarray:
    """A flyable trajectory of the least flight energy, (N, 2) metres.

    The straight line at uniform speed when that speed is at least the least-power speed
    V*; otherwise (the end is too close) every move is V* t_s long: the first k moves turn
    by +alpha from the direction to the end, the last k by -alpha, and with an odd number of
    moves the middle one goes straight, cos(alpha) = (L - odd V* t_s) / (2 k V* t_s), so the
    moves add up to the end point exactly.
    """
    n_moves = sc.slots - 1
    start, end = np.asarray(sc.start_m, float), np.asarray(sc.end_m, float)
    length = float(np.linalg.norm(end - start))
    v_star = min_power_speed_m_s(sc)
    s = np.linspace(0.0, 1.0, sc.slots)[:, None]
    step = v_star * sc.slot_s
    if length >= n_moves * step or n_moves < 2:
        return (1.0 - s) * start + s * end
    k, odd = divmod(n_moves, 2)
    direction = (end - start) / length if length > 0 else np.array([1.0, 0.0])
    cos_a = float(np.clip((length - odd * step) / (2 * k * step), -1.0, 1.0))
    sin_a = float(np.sqrt(1.0 - cos_a * cos_a))
    normal = np.array([-direction[1], direction[0]])
    up = step * (cos_a * direction + sin_a * normal)
    down = step * (cos_a * direction - sin_a * normal)
    moves = [up] * k + [step * direction] * odd + [down] * k
    out = start + np.vstack([np.zeros(2), np.cumsum(moves, axis=0)])
    out[-1] = end  # exact by construction; removes the rounding of the sum
    return out


def within_budget(sc: Scenario, rho: np.ndarray, iterations: int = 40) -> np.ndarray:
    """``rho`` if it meets the energy budget, else the blend (1 - lam) rho + lam rho_min with
    `min_energy_trajectory` of least lam that meets it (bisection).

    A blend of two flyable trajectories is flyable (same end points; the speed limit is a
    norm bound, convex), and the energy is continuous in lam, so this gives a starting
    trajectory within the budget that stays as close as it can to ``rho``.
    """
    rho = np.asarray(rho, dtype=float)
    budget = sc.energy_budget_j
    if budget is None or flight_energy_j(sc, rho) <= budget:
        return rho
    low = min_energy_trajectory(sc)
    lo, hi = 0.0, 1.0                          # hi: within the budget
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if flight_energy_j(sc, (1.0 - mid) * rho + mid * low) <= budget:
            hi = mid
        else:
            lo = mid
    return (1.0 - hi) * rho + hi * low
