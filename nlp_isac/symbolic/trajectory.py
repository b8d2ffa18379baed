"""Whole-trajectory CasADi maps of the per-slot graph over N slots (scenario parameter shared),
and the speed (2) and endpoint (1) constraints; built once per (M, N, sensing, node shape).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca

from nlp_isac.model.nodes import PAPER_SHAPE, NodeShape
from nlp_isac.symbolic.params import INDEX, parameter_symbol
from nlp_isac.symbolic.slot import build_slot_functions, check_sensing


@dataclass(frozen=True)
class TrajectoryFunctions:
    """Whole-trajectory maps over N slots (``casadi.Function.map``, scenario input shared).

    Inputs of the mapped functions: rho (2, N), b_re, b_im (M, K N) (K = `NodeShape.users`
    beams per slot, user k of slot n in column ``n K + k``), S_re, S_im (M, M N) with
    slot n's matrix in columns ``n M : (n+1) M`` (see `trajectory_inputs`), p, and for a shape
    with disks s (n_samples, N). Each per-slot quantity of k rows becomes a (k, N) matrix;
    ``secrecy_gradient`` becomes (2, E N), ``gradients`` (2, k N) each.

    Attributes
    ----------
    secrecy_diff, rate_u, rate_e, target_margin, eavesdropper_margin, power_margin,
    secrecy_gradient, gradients, all : casadi.Function
        The maps of the `SlotFunctions` of the same name.
    speed_margin : casadi.Function
        ``(rho (2, N), p) -> (1, N-1)``: 1 - ||rho[n+1] - rho[n]||^2 / V_max^2, feasible when
        >= 0 (2), squared so no square root is taken at zero.
    endpoint_residual : casadi.Function
        ``(rho (2, N), p) -> (4, 1)``: [(rho[1] - rho_I); (rho[N] - rho_F)] / V_max, zero when
        (1) holds.
    """

    M: int
    N: int
    sensing: str
    secrecy_diff: ca.Function
    rate_u: ca.Function
    rate_e: ca.Function
    target_margin: ca.Function
    eavesdropper_margin: ca.Function
    power_margin: ca.Function
    secrecy_gradient: ca.Function
    all: ca.Function
    speed_margin: ca.Function
    endpoint_residual: ca.Function
    gradients: ca.Function | None = None
    shape: NodeShape = PAPER_SHAPE


def trajectory_functions(M: int, N: int, sensing: str = "factor",
                         shape: NodeShape = PAPER_SHAPE) -> TrajectoryFunctions:
    """Whole-trajectory CasADi functions for shape (M, N, node shape) (built once, then cached).

    Parameters
    ----------
    M : int
        Number of antennas.
    N : int
        Number of slots (>= 2).
    sensing : {"factor", "covariance"}
    shape : NodeShape

    Returns
    -------
    TrajectoryFunctions
        The same object for the same ``(M, N, sensing, shape)``.
    """
    check_sensing(sensing)
    if int(N) < 2:
        raise ValueError(f"N must be at least 2, got {N}")
    return _trajectory_functions(int(M), int(N), sensing, shape)


@functools.cache
def _motion_functions(N: int, shape: NodeShape) -> tuple[ca.Function, ca.Function]:
    """speed_margin, endpoint_residual of N positions (p of the node shape)."""
    rho = ca.SX.sym("rho", 2, N)
    p = parameter_symbol(shape)
    step = rho[:, 1:] - rho[:, :-1]
    v2 = p[INDEX["v_step_m"]] ** 2
    speed = 1.0 - ca.sum1(step**2) / v2
    start = p[INDEX["start_x_m"]:INDEX["start_x_m"] + 2]
    end = p[INDEX["end_x_m"]:INDEX["end_x_m"] + 2]
    ends = ca.vertcat(rho[:, 0] - start, rho[:, N - 1] - end) / p[INDEX["v_step_m"]]
    tag = f"_N{N}{shape.tag}"
    return (ca.Function("speed_margin" + tag, [rho, p], [speed], ["rho", "p"],
                        ["speed_margin"]),
            ca.Function("endpoint_residual" + tag, [rho, p], [ends], ["rho", "p"],
                        ["endpoint_residual"]))


@functools.cache
def _trajectory_functions(M: int, N: int, sensing: str, shape: NodeShape
                          ) -> TrajectoryFunctions:
    slot = build_slot_functions(M, sensing, shape)
    p_index = 5  # the scenario parameter is shared by all slots

    def mapped(f: ca.Function) -> ca.Function:
        return f.map(f"{f.name()}_N{N}", "serial", N, [p_index], [])

    speed, ends = _motion_functions(N, shape)
    return TrajectoryFunctions(
        M=M,
        N=N,
        sensing=sensing,
        secrecy_diff=mapped(slot.secrecy_diff),
        rate_u=mapped(slot.rate_u),
        rate_e=mapped(slot.rate_e),
        target_margin=mapped(slot.target_margin),
        eavesdropper_margin=mapped(slot.eavesdropper_margin),
        power_margin=mapped(slot.power_margin),
        secrecy_gradient=mapped(slot.secrecy_gradient),
        all=mapped(slot.all),
        speed_margin=speed,
        endpoint_residual=ends,
        gradients=mapped(slot.gradients),
        shape=shape,
    )
