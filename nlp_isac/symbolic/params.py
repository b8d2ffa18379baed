"""The flat scenario parameter vector ``p`` of every CasADi function: its layout
(`parameter_names` for T targets, J eavesdroppers), the packing of a `Scenario`
(`scenario_parameters`) and named SX views into it (`Params`).

Because the scenario is a *parameter*, one built `casadi.Function` serves every scenario of the
same shape (M, N, node shape).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from nlp_isac.core import propulsion
from nlp_isac.core.scenario import Scenario
from nlp_isac.model.nodes import PAPER_SHAPE, NodeShape

#: Entries of the parameter vector that do not depend on the node counts, in order.
FIXED_NAMES: tuple[str, ...] = (
    "altitude_m",
    "gain",          # sqrt(beta0 / sigma^2), 1/sqrt(W) * m  (noise-normalized amplitude at 1 m)
    "p_max_w",       # W        (13e)
    "v_step_m",      # m        (2)
    "start_x_m", "start_y_m",
    "end_x_m", "end_y_m",
    "slot_s",                     # t_s, s
    "blade_profile_power_w",      # P0, W
    "induced_power_w",            # P_i, W
    "rotor_tip_speed_m_s",        # U_tip, m/s
    "mean_rotor_induced_velocity_m_s",   # v0, m/s
    "parasite_coefficient",       # d0 rho_air s A / 2, W s^3 / m^3
    "energy_budget_j",            # J (1 without a budget: then unused)
    "user_x_m", "user_y_m",
)
INDEX = {name: i for i, name in enumerate(FIXED_NAMES)}
N_FIXED = len(FIXED_NAMES)


def parameter_names(targets: int = 1, eavesdroppers: int = 1, users: int = 1
                    ) -> tuple[str, ...]:
    """Names of the entries of the flat scenario parameter vector for T targets, J
    eavesdroppers, K users, in order: `FIXED_NAMES` (``user_x_m, user_y_m``: the first
    user), then ``target{k}_x_m, target{k}_y_m`` (T), ``eavesdropper{j}_x_m, ...`` (J),
    ``gamma_t{k}`` (T), ``gamma_e{j}`` (J), ``error{j}_m`` (J), ``user{k}_x_m, user{k}_y_m``
    (the other K - 1 users, k = 1 .. K - 1)."""
    T, J = int(targets), int(eavesdroppers)
    return (FIXED_NAMES
            + tuple(f"target{k}_{c}_m" for k in range(T) for c in "xy")
            + tuple(f"eavesdropper{j}_{c}_m" for j in range(J) for c in "xy")
            + tuple(f"gamma_t{k}" for k in range(T)) + tuple(f"gamma_e{j}" for j in range(J))
            + tuple(f"error{j}_m" for j in range(J))
            + tuple(f"user{k}_{c}_m" for k in range(1, int(users)) for c in "xy"))


#: Names of the parameter vector of the paper's node set (one target, one eavesdropper).
PARAMETER_NAMES: tuple[str, ...] = parameter_names(1, 1)
#: Length of the paper's parameter vector.
N_PARAMETERS = len(PARAMETER_NAMES)


def scenario_parameters(sc: Scenario) -> np.ndarray:
    """Pack the scenario into the flat parameter vector of the CasADi functions.

    Parameters
    ----------
    sc : Scenario

    Returns
    -------
    (len(parameter_names(T, J)),) float
        In the order of `parameter_names`: D (m), ``sqrt(beta0 / sigma^2)``, P_max (W),
        V_max (m), rho_I, rho_F (m), t_s (s), the propulsion constants P0, P_i (W), U_tip,
        v0 (m/s), ``d0 rho_air s A / 2``, the energy budget (J; 1 without one), the first
        user, the targets, the eavesdroppers' estimates (m), Gamma_t (T), Gamma_e (J)
        (W/m^2), the error radii (J, m), the other users (m).
    """
    budget = sc.energy_budget_j
    energy = [getattr(sc, name) for name in (
        "blade_profile_power_w", "induced_power_w", "rotor_tip_speed_m_s",
        "mean_rotor_induced_velocity_m_s")]
    drag = propulsion.parasite_coefficient(sc)
    return np.array([
        sc.altitude_m,
        math.sqrt(sc.beta0 / sc.noise_w),
        sc.p_max_w, sc.v_step_m,
        *sc.start_m, *sc.end_m,
        sc.slot_s, *energy, drag, 1.0 if budget is None else float(budget),
        *sc.users[0],
        *sc.targets.ravel(), *sc.eavesdroppers.ravel(),
        *sc.gamma_t_all, *sc.gamma_e_all, *sc.error_m, *sc.users[1:].ravel(),
    ], dtype=float)


class Params:
    """Named views into the SX parameter vector p of a node shape."""

    def __init__(self, p: ca.SX, shape: NodeShape) -> None:
        self.p, self.T, self.J = p, shape.targets, shape.eavesdroppers

    def user(self, k: int) -> ca.SX:
        """User k's position (2,), metres (k = 0: ``user_x_m, user_y_m``)."""
        if k == 0:
            return self.point("user")
        i = N_FIXED + 3 * self.T + 4 * self.J + 2 * (k - 1)
        return self.p[i:i + 2]

    def __getitem__(self, name: str) -> ca.SX:
        return self.p[INDEX[name]]

    def point(self, name: str) -> ca.SX:
        i = INDEX[f"{name}_x_m"]
        return self.p[i:i + 2]

    def target(self, k: int) -> ca.SX:
        i = N_FIXED + 2 * k
        return self.p[i:i + 2]

    def eavesdropper(self, j: int) -> ca.SX:
        i = N_FIXED + 2 * self.T + 2 * j
        return self.p[i:i + 2]

    def gamma_t(self, k: int) -> ca.SX:
        return self.p[N_FIXED + 2 * self.T + 2 * self.J + k]

    def gamma_e(self, j: int) -> ca.SX:
        return self.p[N_FIXED + 3 * self.T + 2 * self.J + j]

    def error(self, j: int) -> ca.SX:
        return self.p[N_FIXED + 3 * self.T + 3 * self.J + j]


def n_parameters(shape: NodeShape = PAPER_SHAPE) -> int:
    """Length of the parameter vector of a node shape."""
    return N_FIXED + 3 * shape.targets + 4 * shape.eavesdroppers + 2 * (shape.users - 1)


def parameter_symbol(shape: NodeShape) -> ca.SX:
    return ca.SX.sym("p", n_parameters(shape))
