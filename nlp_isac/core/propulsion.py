"""The rotary-wing propulsion power P(V) and the least flight energy of a scenario.

The power model of Y. Zeng, J. Xu and R. Zhang, "Energy Minimization for Wireless
Communication With Rotary-Wing UAV", IEEE TWC 2019, eq. (12):

    P(V) = P0 (1 + 3 V^2 / U_tip^2)
           + P_i (sqrt(1 + V^4 / (4 v0^4)) - V^2 / (2 v0^2))^(1/2)
           + 1/2 d0 rho_air s A V^3,

with V the horizontal speed (m/s). Its constants are `Scenario` fields
(`nlp_isac.core.scenario.ENERGY_FIELDS`). It lives in the core layer because a `Scenario`
checks its own ``energy_budget_j`` against the least flight energy (`check_budget`) when it is
built; the flight energy of a trajectory is `nlp_isac.model.energy`, which uses this formula.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from nlp_isac.core.errors import ScenarioError

if TYPE_CHECKING:  # annotations only: the scenario imports this module
    from nlp_isac.core.scenario import Scenario

__all__ = ["check_budget", "min_flight_energy_j", "min_power_speed_m_s", "parasite_coefficient",
           "power_of_speed2", "propulsion_power_w"]


def parasite_coefficient(sc: Scenario) -> float:
    """The parasite-power coefficient ``d0 rho_air s A / 2``, W s^3 / m^3."""
    return 0.5 * math.prod(getattr(sc, name) for name in (
        "fuselage_drag_ratio", "air_density_kg_m3", "rotor_solidity", "rotor_disc_area_m2"))


def power_of_speed2(w, blade_w, induced_w, tip_m_s, v0_m_s, parasite, ops=np,
                    smoothing: float = 0.0):
    """P(V) from ``w = V^2`` ((m/s)^2) and the model's constants, for numpy arrays or CasADi
    expressions (``ops``: anything with ``sqrt``).

    ``smoothing`` > 0 replaces V^3 by the smooth upper bound ``(w + eps)^(3/2) - eps^(3/2)``,
    ``eps = smoothing v0^2`` (the NLPs' `nlp_isac.symbolic` ``ENERGY_SMOOTHING``: finite
    derivatives at hover); with 0 the term is ``w sqrt(w) = V^3`` exactly.
    """
    a = w / (2.0 * v0_m_s**2)
    # sqrt(1 + a^2) - a, written as 1 / (sqrt(1 + a^2) + a): no cancellation at high speed
    induced = ops.sqrt(1.0 / (ops.sqrt(1.0 + a**2) + a))
    eps = smoothing * v0_m_s**2
    cube = (w + eps) * ops.sqrt(w + eps) - eps * ops.sqrt(eps)     # >= w^(3/2) = V^3
    return (blade_w * (1.0 + 3.0 * w / tip_m_s**2) + induced_w * induced + parasite * cube)


def propulsion_power_w(sc: Scenario, speed_m_s: np.ndarray | float) -> np.ndarray:
    """Propulsion power P(V), watts, of the same shape as ``speed_m_s`` (m/s, >= 0)."""
    v = np.asarray(speed_m_s, dtype=float)
    return power_of_speed2(v * v, sc.blade_profile_power_w, sc.induced_power_w,
                           sc.rotor_tip_speed_m_s, sc.mean_rotor_induced_velocity_m_s,
                           parasite_coefficient(sc))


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
