"""The propulsion energy along a trajectory as CasADi functions, from the one power formula
(`nlp_isac.core.propulsion.power_of_speed2`) with the V^3 term smoothed at hover
(``ENERGY_SMOOTHING``: ``(w + eps_w)^(3/2) - eps_w^(3/2) >= w^(3/2)``, w = V^2); built once per
(N, node shape).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca

from nlp_isac.core import propulsion
from nlp_isac.model.nodes import PAPER_SHAPE, NodeShape
from nlp_isac.symbolic.ops import CASADI
from nlp_isac.symbolic.params import INDEX, parameter_symbol

#: Smoothing of the V^3 term of the propulsion power, as a fraction of v0^2
#: (``eps_w = ENERGY_SMOOTHING * v0^2``, (m/s)^2); the power is overestimated by at most
#: ``1.5 c eps_w V`` watts (c = d0 rho_air s A / 2), about 1e-10 W with the defaults; eps_w
#: only keeps the derivatives of w^(3/2) finite at hover.
ENERGY_SMOOTHING = 1e-8


@dataclass(frozen=True)
class EnergyFunctions:
    """Propulsion energy along a trajectory of N positions (`nlp_isac.model.energy`, smooth bound).

    Attributes
    ----------
    energy_per_slot : casadi.Function
        ``(rho (2, N), p) -> (1, N-1)``: t_s P~(V_n), joules, with P~ >= P the propulsion
        power whose V^3 term is replaced by ``(w + eps_w)^(3/2) - eps_w^(3/2)``, w = V^2.
    energy_margin : casadi.Function
        ``(rho, p) -> (1, 1)``: 1 - sum_n t_s P~(V_n) / budget, feasible when >= 0.
    """

    N: int
    energy_per_slot: ca.Function
    energy_margin: ca.Function


def energy_functions(N: int, shape: NodeShape = PAPER_SHAPE) -> EnergyFunctions:
    """The energy functions for N positions and the parameter vector of ``shape`` (built once,
    then cached)."""
    if int(N) < 2:
        raise ValueError(f"N must be at least 2, got {N}")
    return _energy_functions(int(N), shape)


def _energy_expressions(rho: ca.SX, p: ca.SX) -> ca.SX:
    """Per-move energies (1, N-1), joules, of the smooth conservative power model
    (`nlp_isac.core.propulsion.power_of_speed2` with ``ENERGY_SMOOTHING``)."""
    ts = p[INDEX["slot_s"]]
    step = rho[:, 1:] - rho[:, :-1]
    w = ca.sum1(step**2) / ts**2                          # V^2, (m/s)^2
    return ts * propulsion.power_of_speed2(
        w, p[INDEX["blade_profile_power_w"]], p[INDEX["induced_power_w"]],
        p[INDEX["rotor_tip_speed_m_s"]], p[INDEX["mean_rotor_induced_velocity_m_s"]],
        p[INDEX["parasite_coefficient"]], CASADI, ENERGY_SMOOTHING)


@functools.cache
def _energy_functions(N: int, shape: NodeShape) -> EnergyFunctions:
    rho = ca.SX.sym("rho", 2, N)
    p = parameter_symbol(shape)
    e = _energy_expressions(rho, p)
    margin = 1.0 - ca.sum2(e) / p[INDEX["energy_budget_j"]]
    tag = f"_N{N}{shape.tag}"
    return EnergyFunctions(
        N,
        ca.Function("energy_per_slot" + tag, [rho, p], [e], ["rho", "p"], ["energy_per_slot"]),
        ca.Function("energy_margin" + tag, [rho, p], [margin], ["rho", "p"],
                    ["energy_margin"]))
