"""Flight energy of a rotary-wing UAV along a trajectory.

With P(V) the propulsion power at horizontal speed V (`nlp_isac.core.propulsion`: the model of
Y. Zeng, J. Xu and R. Zhang, IEEE TWC 2019, eq. (12)), the flight energy of a trajectory is

    E = sum_{n=1}^{N-1} t_s P(||rho[n+1] - rho[n]|| / t_s)   (joules),

the speed being constant within each of the N - 1 moves. Its constants are `Scenario` fields
(`nlp_isac.core.scenario.ENERGY_FIELDS`); the budget is ``Scenario.energy_budget_j``. P(V),
the least-power speed, the least flight energy and the budget check are written once, in the
core layer (a `Scenario` checks its budget when it is built), and are part of this module's
interface.
"""

from __future__ import annotations

import numpy as np

from nlp_isac.core.propulsion import (
    check_budget,
    min_flight_energy_j,
    min_power_speed_m_s,
    propulsion_power_w,
)
from nlp_isac.core.scenario import Scenario

__all__ = ["check_budget", "energy_per_slot_j", "flight_energy_j", "min_energy_trajectory",
           "min_flight_energy_j", "min_power_speed_m_s", "propulsion_power_w",
           "slot_speeds_m_s", "within_budget"]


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
