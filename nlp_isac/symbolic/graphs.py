"""The system model of the paper (Section II) as CasADi SX graphs, node-indexed, built once per
shape.

Every complex quantity is split into real and imaginary parts. Per slot the inputs are

* ``rho`` (2,) - horizontal UAV position, metres;
* ``b_re``, ``b_im`` (M,) - information beam b[n], sqrt(W);
* the sensing covariance A_s[n], W, in one of two parametrizations (``sensing=``):

  - ``"factor"`` (default): ``V_re``, ``V_im`` (M, M) with ``A_s = V V^H``, PSD by
    construction, for NLPs that optimize the sensing covariance;
  - ``"covariance"``: ``A_re``, ``A_im`` (M, M), the matrix A_s itself (Hermitian PSD supplied
    by the caller), for NLPs with fixed beams (the trajectory step (P4));
* ``p`` - the scenario as a flat parameter vector (`scenario_parameters`, layout
  `parameter_names` (T, J));
* ``s`` (`NodeShape.n_samples`,) - only for shapes with error disks: the disk samples
  s in [-1, 1] of every uncertain eavesdropper (see "Nodes" below).

Nodes
-----
The ground nodes are the user, T >= 1 targets and J >= 1 eavesdroppers (`NodeShape`). Every
formula is written once per *steering node* - a distance d_o and its steering vector
``Phi_o[m] = exp(j pi m D / d_o)``: the user, each target, and one row per eavesdropper whose
position is known (error radius 0) or `NodeShape.samples` rows per uncertain eavesdropper,
one per disk sample s_k:

    d_jk^2 = ||rho - e_j||^2 + 2 r_j s_k delta_j + r_j^2 s_k^2 + D^2,
    delta_j = sqrt(||rho - e_j||^2 + eps^2),  eps = DISK_SMOOTHING * D,

i.e. ``(delta_j + r_j s_k)^2 + D^2 - eps^2``: with eps = 0 these are the distances
``sqrt((delta + r s)^2 + D^2)`` of the points on the line through e_j and rho, which cover the
disk's distance interval [d_min, d_max] as s runs over [-1, 1]; eps > 0 keeps the graph smooth
where the UAV is above the estimate (no sqrt at 0) and only widens the covered interval
(`sample_distances` is the numpy twin). The samples are NLP *parameters*; the NLPs exchange
them for the worst distances found by `nlp_isac.model.uncertainty.worst_case` until the rigorous
check passes.

Because the scenario is a *parameter*, one built `casadi.Function` serves every scenario of the
same shape (M, N, node shape); the builders are cached with `functools.cache`, so calling them
again returns the very same objects.

Numerics
--------
* Channels are noise-normalized as in `nlp_isac.model.nodes`: with ``g = sqrt(beta0 / sigma^2)``
  and ``q_o = d_o^2 / g^2`` (the paper's ``sigma^2 d_o^2 / beta0``, watts), the SINR is
  ``gamma_o = |Phi_o^H b|^2 / (Phi_o^H A_s Phi_o + q_o)`` and ``R_o = log1p(gamma_o) / ln 2``.
* The square roots are ``d_o = sqrt(d_o^2)`` with ``d_o^2 >= D^2 - eps^2 > 0`` and delta_j
  above (argument >= eps^2 > 0); magnitudes are formed as sums of squares, never with
  ``norm_2``/``fabs``. The speed limit (2) is imposed squared,
  ``1 - ||rho[n+1] - rho[n]||^2 / V_max^2 >= 0``.
* The propulsion power (`energy_functions`) uses ``w = V^2`` and the smooth conservative bound
  ``(w + eps_w)^(3/2) - eps_w^(3/2) >= w^(3/2)`` for the ``V^3`` term (not twice
  differentiable at hover).
* Constraints are divided by their thresholds (O(1) margins, feasible when >= 0).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from nlp_isac.core import propulsion
from nlp_isac.core.scenario import Scenario
from nlp_isac.model import kernels, secrecy, subspace, uncertainty
from nlp_isac.model.nodes import distance_m
from nlp_isac.model.subspace import (
    DISK_SAMPLES,
    DISK_SMOOTHING,
    PAPER_SHAPE,
    NodeShape,
    node_shape,
    sample_distances,
    samples_for_distance,
)
from nlp_isac.symbolic.ops import CASADI

__all__ = [
    "BandFunctions",
    "band_functions",
    "band_pairs",
    "band_sides",
    "disk_lower_bounds",
    "exchange_samples",
    "initial_samples",
    "DISK_SAMPLES",
    "samples_for_distance",
    "DISK_SMOOTHING",
    "ENERGY_SMOOTHING",
    "EnergyFunctions",
    "FIXED_BASIS_INPUTS",
    "N_PARAMETERS",
    "NodeShape",
    "PAPER_SHAPE",
    "PARAMETER_NAMES",
    "SENSING_PARAMETRIZATIONS",
    "SLOT_OUTPUTS",
    "SUBSPACE_INPUTS",
    "SlotFunctions",
    "TrajectoryFunctions",
    "covariance_factor",
    "energy_functions",
    "fixed_basis_trajectory_functions",
    "n_parameters",
    "node_shape",
    "parameter_names",
    "sample_distances",
    "scenario_parameters",
    "slot_functions",
    "slot_inputs",
    "subspace_slot_functions",
    "subspace_trajectory_functions",
    "hybrid_subspace_trajectory_functions",
    "tangent_trajectory_functions",
    "trajectory_functions",
    "trajectory_inputs",
]

#: Smoothing of the V^3 term of the propulsion power, as a fraction of v0^2
#: (``eps_w = ENERGY_SMOOTHING * v0^2``, (m/s)^2); the power is overestimated by at most
#: ``1.5 c eps_w V`` watts (c = d0 rho_air s A / 2), about 1e-10 W with the defaults; eps_w
#: only keeps the derivatives of w^(3/2) finite at hover.
ENERGY_SMOOTHING = 1e-8
#: Entries of the parameter vector that do not depend on the node counts, in order.
_FIXED_NAMES: tuple[str, ...] = (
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
_IDX = {name: i for i, name in enumerate(_FIXED_NAMES)}
_N_FIXED = len(_FIXED_NAMES)


def parameter_names(targets: int = 1, eavesdroppers: int = 1) -> tuple[str, ...]:
    """Names of the entries of the flat scenario parameter vector for T targets, J
    eavesdroppers, in order: `_FIXED_NAMES`, then ``target{k}_x_m, target{k}_y_m`` (T),
    ``eavesdropper{j}_x_m, ...`` (J), ``gamma_t{k}`` (T), ``gamma_e{j}`` (J),
    ``error{j}_m`` (J)."""
    T, J = int(targets), int(eavesdroppers)
    return (_FIXED_NAMES
            + tuple(f"target{k}_{c}_m" for k in range(T) for c in "xy")
            + tuple(f"eavesdropper{j}_{c}_m" for j in range(J) for c in "xy")
            + tuple(f"gamma_t{k}" for k in range(T)) + tuple(f"gamma_e{j}" for j in range(J))
            + tuple(f"error{j}_m" for j in range(J)))


#: Names of the parameter vector of the paper's node set (one target, one eavesdropper).
PARAMETER_NAMES: tuple[str, ...] = parameter_names(1, 1)
#: Length of the paper's parameter vector.
N_PARAMETERS = len(PARAMETER_NAMES)

#: The two parametrizations of the sensing covariance.
SENSING_PARAMETRIZATIONS = ("factor", "covariance")

#: Outputs of the combined per-slot function ``SlotFunctions.all``, in order: ``rate_u``,
#: ``power_margin`` (1 row each), ``target_margin`` (T rows), ``secrecy_diff``, ``rate_e``,
#: ``eavesdropper_margin`` (one row per eavesdropper row, `NodeShape.n_rows`).
SLOT_OUTPUTS: tuple[str, ...] = (
    "secrecy_diff", "rate_u", "rate_e", "target_margin", "eavesdropper_margin", "power_margin",
)


# --------------------------------------------------------------------------- parameters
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
        v0 (m/s), ``d0 rho_air s A / 2``, the energy budget (J; 1 without one), s_u, the
        targets, the eavesdroppers' estimates (m), Gamma_t (T), Gamma_e (J) (W/m^2), the
        error radii (J, m).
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
        *sc.user_m,
        *sc.targets.ravel(), *sc.eavesdroppers.ravel(),
        *sc.gamma_t_all, *sc.gamma_e_all, *sc.error_m,
    ], dtype=float)


class _Params:
    """Named views into the SX parameter vector p of a node shape."""

    def __init__(self, p: ca.SX, shape: NodeShape) -> None:
        self.p, self.T, self.J = p, shape.targets, shape.eavesdroppers

    def __getitem__(self, name: str) -> ca.SX:
        return self.p[_IDX[name]]

    def point(self, name: str) -> ca.SX:
        i = _IDX[f"{name}_x_m"]
        return self.p[i:i + 2]

    def target(self, k: int) -> ca.SX:
        i = _N_FIXED + 2 * k
        return self.p[i:i + 2]

    def eavesdropper(self, j: int) -> ca.SX:
        i = _N_FIXED + 2 * self.T + 2 * j
        return self.p[i:i + 2]

    def gamma_t(self, k: int) -> ca.SX:
        return self.p[_N_FIXED + 2 * self.T + 2 * self.J + k]

    def gamma_e(self, j: int) -> ca.SX:
        return self.p[_N_FIXED + 3 * self.T + 2 * self.J + j]

    def error(self, j: int) -> ca.SX:
        return self.p[_N_FIXED + 3 * self.T + 3 * self.J + j]


def n_parameters(shape: NodeShape = PAPER_SHAPE) -> int:
    """Length of the parameter vector of a node shape."""
    return _N_FIXED + 3 * shape.targets + 4 * shape.eavesdroppers


def _psym(shape: NodeShape) -> ca.SX:
    return ca.SX.sym("p", n_parameters(shape))


# --------------------------------------------------------------------------- expressions
def _steering_d2(rho: ca.SX, P: _Params, shape: NodeShape, s: ca.SX) -> list[ca.SX]:
    """d_o^2 (m^2) of every steering node in order: user, targets, eavesdropper rows."""
    D = P["altitude_m"]
    d2 = [ca.sumsqr(rho - P.point("user")) + D**2]
    d2 += [ca.sumsqr(rho - P.target(k)) + D**2 for k in range(shape.targets)]
    i = 0
    eps2 = (DISK_SMOOTHING * D) ** 2
    for j, S in enumerate(shape.samples):
        if S == 0:
            d2.append(ca.sumsqr(rho - P.eavesdropper(j)) + D**2)
            continue
        h2 = ca.sumsqr(rho - P.eavesdropper(j))
        delta = ca.sqrt(h2 + eps2)                 # safe: argument >= eps^2 > 0
        r = P.error(j)
        for _ in range(S):
            rs = r * s[i]
            d2.append(h2 + 2.0 * rs * delta + rs**2 + D**2)
            i += 1
    return d2


def _sensing_form(c: ca.SX, s: ca.SX, S_re: ca.SX, S_im: ca.SX, sensing: str) -> ca.SX:
    """Phi^H A_s Phi for Phi = c + j s, watts (real by construction)."""
    if sensing == "factor":
        # (V^H Phi)_k = sum_m conj(V_mk) Phi_m ; |.|^2 summed over k
        re = S_re.T @ c + S_im.T @ s
        im = S_re.T @ s - S_im.T @ c
        return ca.sumsqr(re) + ca.sumsqr(im)
    # Re[(c - j s)^T (A_re + j A_im)(c + j s)], valid for any (even non-Hermitian) A like
    # np.real(v^H A v) in nlp_isac.model.kernels.quad
    return (c.T @ S_re @ c + s.T @ S_re @ s - c.T @ S_im @ s + s.T @ S_im @ c)


def _diagonal_sums(X_re: ca.SX, X_im: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Real and imaginary parts of t_k = sum_m (X X^H)[m, m + k], k = 0 .. M - 1, (M,) each,
    of the columns X (M, C) (`nlp_isac.model.uncertainty.diagonal_sums` of X X^H)."""
    M = int(X_re.shape[0])
    re, im = [], []
    for k in range(M):
        a_re, a_im = X_re[:M - k, :], X_im[:M - k, :]     # X[m], m = 0 .. M - k - 1
        c_re, c_im = X_re[k:, :], X_im[k:, :]             # X[m + k]
        # sum over m and columns of X[m] conj(X[m + k])
        re.append(ca.sum1(ca.sum2(a_re * c_re + a_im * c_im)))
        im.append(ca.sum1(ca.sum2(a_im * c_re - a_re * c_im)))
    return ca.vertcat(*re), ca.vertcat(*im)


def _trig_gain(t: tuple[ca.SX, ca.SX], c: ca.SX, s: ca.SX) -> ca.SX:
    """Phi^H X Phi = t_0 + 2 Re sum_{k>0} t_k exp(j pi k u) for Phi = c + j s
    (`nlp_isac.model.uncertainty.gain_in_u`): O(M) per node once the sums t are formed."""
    t_re, t_im = t
    return t_re[0] + 2.0 * (ca.dot(t_re[1:], c[1:]) - ca.dot(t_im[1:], s[1:]))


def _sensing_power(S_re: ca.SX, S_im: ca.SX, sensing: str) -> ca.SX:
    """tr(A_s), watts."""
    if sensing == "factor":
        return ca.sumsqr(S_re) + ca.sumsqr(S_im)
    return ca.trace(S_re)


@dataclass(frozen=True)
class _SlotSymbols:
    rho: ca.SX
    b_re: ca.SX
    b_im: ca.SX
    S_re: ca.SX
    S_im: ca.SX
    p: ca.SX
    s: ca.SX

    def inputs(self, shape: NodeShape) -> list[ca.SX]:
        out = [self.rho, self.b_re, self.b_im, self.S_re, self.S_im, self.p]
        return out + [self.s] if shape.n_samples else out


def _input_names(sensing: str, shape: NodeShape = PAPER_SHAPE) -> list[str]:
    m = "V" if sensing == "factor" else "A"
    return ["rho", "b_re", "b_im", f"{m}_re", f"{m}_im", "p"] + (["s"] if shape.n_samples
                                                                  else [])


def _slot_expressions(M: int, sensing: str, shape: NodeShape
                      ) -> tuple[_SlotSymbols, dict[str, ca.SX]]:
    """Symbols and SX expressions of every per-slot quantity."""
    names = _input_names(sensing, shape)
    sym = _SlotSymbols(
        rho=ca.SX.sym(names[0], 2),
        b_re=ca.SX.sym(names[1], M),
        b_im=ca.SX.sym(names[2], M),
        S_re=ca.SX.sym(names[3], M, M),
        S_im=ca.SX.sym(names[4], M, M),
        p=_psym(shape),
        s=ca.SX.sym("s", shape.n_samples),
    )
    P = _Params(sym.p, shape)
    D = P["altitude_m"]
    m = ca.DM(np.arange(M, dtype=float))

    br, bi = sym.b_re, sym.b_im
    # diagonal sums of b b^H and A_s (`_diagonal_sums`), shared by every disk-sample row
    t_b = _diagonal_sums(br, bi) if shape.n_samples else None
    t_s = _diagonal_sums(sym.S_re, sym.S_im) if shape.n_samples and sensing == "factor" \
        else None

    def node(d2: ca.SX, sample: bool) -> tuple[ca.SX, ca.SX, ca.SX]:
        """d_o^2 (m^2), |Phi_o^H b|^2 and Phi_o^H A_s Phi_o (W) of one steering node."""
        d = ca.sqrt(d2)                                         # safe: d2 >= D^2 - eps^2 > 0
        phase = (math.pi * D / d) * m                           # pi m cos(theta_o)
        c, s = ca.cos(phase), ca.sin(phase)
        if sample and t_b is not None:   # the trigonometric polynomial in u = D / d
            beam = _trig_gain(t_b, c, s)
            sens = _trig_gain(t_s, c, s) if t_s is not None else \
                _sensing_form(c, s, sym.S_re, sym.S_im, sensing)
            return d2, beam, sens
        beam = (c.T @ br + s.T @ bi) ** 2 + (c.T @ bi - s.T @ br) ** 2   # |Phi^H b|^2, W
        sens = _sensing_form(c, s, sym.S_re, sym.S_im, sensing)          # Phi^H A_s Phi, W
        return d2, beam, sens

    d2s = _steering_d2(sym.rho, P, shape, sym.s)
    nodes = [node(d2, True) for d2 in d2s]
    power = ca.sumsqr(sym.b_re) + ca.sumsqr(sym.b_im) + _sensing_power(sym.S_re, sym.S_im,
                                                                       sensing)
    return sym, _slot_outputs(P, shape, nodes, power)


def _slot_outputs(P: _Params, shape: NodeShape, nodes: list[tuple[ca.SX, ca.SX, ca.SX]],
                  power: ca.SX) -> dict[str, ca.SX]:
    """The `SLOT_OUTPUTS` of one slot from ``(d_o^2, |Phi_o^H b|^2, Phi_o^H A_s Phi_o)`` of
    every steering node (m^2, W, W; user, targets, eavesdropper rows) and the transmit power
    ``||b||^2 + tr A_s`` (W), by `nlp_isac.model.secrecy.slot_algebra`: the SINR of steering
    vectors has the noise ``d^2 / g^2`` (g^2 = beta0 / sigma^2)."""
    T = shape.targets
    users, targets, rows = nodes[:1], nodes[1:1 + T], nodes[1 + T:]

    def col(items: list[tuple[ca.SX, ca.SX, ca.SX]], i: int) -> ca.SX:
        return ca.vertcat(*[x[i] for x in items])

    g2 = P["gain"] ** 2
    gamma_t = ca.vertcat(*[P.gamma_t(k) for k in range(T)])
    gamma_e = ca.vertcat(*[P.gamma_e(int(j)) for j in shape.row_owner])
    gains = secrecy.SlotGains(
        signal_u=col(users, 1), interference_u=col(users, 2), noise_u=col(users, 0) / g2,
        signal_e=col(rows, 1), interference_e=col(rows, 2), noise_e=col(rows, 0) / g2,
        beam_t=col(targets, 1), sens_t=col(targets, 2), floor_t=gamma_t * col(targets, 0),
        beam_e=col(rows, 1), sens_e=col(rows, 2), cap_e=gamma_e * col(rows, 0),
        power=power, p_max=P["p_max_w"])
    v = secrecy.slot_algebra(gains, CASADI)
    return {k: getattr(v, k) for k in SLOT_OUTPUTS}


# --------------------------------------------------------------------------- per slot
@dataclass(frozen=True)
class SlotFunctions:
    """CasADi functions of one slot, all with inputs ``(rho, b_re, b_im, S_re, S_im, p)``
    (and ``s``, the disk samples, for a shape with disks).

    ``S_re, S_im`` are ``V_re, V_im`` (``A_s = V V^H``) for ``sensing="factor"`` and
    ``A_re, A_im`` for ``sensing="covariance"``; shapes rho (2,1), b (M,1), S (M,M),
    p (`parameter_names` (T, J),1), s (`NodeShape.n_samples`, 1). With E =
    `NodeShape.n_rows` eavesdropper rows:

    Attributes
    ----------
    secrecy_diff : casadi.Function
        (E, 1): R_u - R_e per eavesdropper row, bps/Hz (eqs. (achievable rates); the [.]^+ of
        `eq:secrecy_rate_from_UAV_to_user` is *not* applied, so it may be negative).
    rate_u, rate_e : casadi.Function
        R_u = log2(1 + gamma_u) (1, 1) and R_e = log2(1 + gamma_e) (E, 1), bps/Hz.
    target_margin : casadi.Function
        (T, 1): zeta_t / (Gamma_t d_t^2) - 1, feasible when >= 0 ((13c) / (23a)).
    eavesdropper_margin : casadi.Function
        (E, 1): 1 - zeta_e / (Gamma_e d_e^2), feasible when >= 0 ((13d) / (23b)).
    power_margin : casadi.Function
        1 - (||b||^2 + tr A_s) / P_max, feasible when >= 0 (13e).
    secrecy_gradient : casadi.Function
        d(R_u - R_e)/d rho, (2, E), bps/Hz per metre (``casadi.jacobian``); for one
        eavesdropper it equals the paper's varrho_u - varrho_e
        (`eq:de_second_term_of_equation2`).
    gradients : casadi.Function
        Transposed Jacobians in rho of ``rate_u`` (2, 1), ``rate_e`` (2, E),
        ``target_margin`` (2, T), ``eavesdropper_margin`` (2, E) (per metre), for the
        trust-region SCA.
    all : casadi.Function
        All outputs at once, in the order of `SLOT_OUTPUTS`.
    """

    M: int
    sensing: str
    secrecy_diff: ca.Function
    rate_u: ca.Function
    rate_e: ca.Function
    target_margin: ca.Function
    eavesdropper_margin: ca.Function
    power_margin: ca.Function
    secrecy_gradient: ca.Function
    gradients: ca.Function
    all: ca.Function
    shape: NodeShape = PAPER_SHAPE


#: Outputs of `SlotFunctions.gradients`, in order.
GRADIENT_OUTPUTS = ("rate_u", "rate_e", "target_margin", "eavesdropper_margin")


def _check_sensing(sensing: str) -> None:
    if sensing not in SENSING_PARAMETRIZATIONS:
        raise ValueError(f"sensing must be one of {SENSING_PARAMETRIZATIONS}, got {sensing!r}")


def slot_functions(M: int, sensing: str = "factor", shape: NodeShape = PAPER_SHAPE
                   ) -> SlotFunctions:
    """The per-slot CasADi functions for M antennas (built once, then cached).

    Parameters
    ----------
    M : int
        Number of antennas.
    sensing : {"factor", "covariance"}
        Parametrization of A_s (see the module docstring).
    shape : NodeShape
        Node structure (default: the paper's one target, one exact eavesdropper).

    Returns
    -------
    SlotFunctions
        The same object for the same ``(M, sensing, shape)``.
    """
    _check_sensing(sensing)
    return _slot_functions(int(M), sensing, shape)


@functools.cache
def _slot_functions(M: int, sensing: str, shape: NodeShape) -> SlotFunctions:
    sym, expr = _slot_expressions(M, sensing, shape)
    names = _input_names(sensing, shape)
    inputs = sym.inputs(shape)
    tag = f"_{sensing}_M{M}{shape.tag}"

    def fn(name: str, out: ca.SX) -> ca.Function:
        return ca.Function(name + tag, inputs, [out], names, [name])

    grad = ca.jacobian(expr["secrecy_diff"], sym.rho).T
    grads = [ca.jacobian(expr[k], sym.rho).T for k in GRADIENT_OUTPUTS]
    return SlotFunctions(
        M=M,
        sensing=sensing,
        **{k: fn(k, v) for k, v in expr.items()},
        secrecy_gradient=fn("secrecy_gradient", grad),
        gradients=ca.Function("gradients" + tag, inputs, grads, names,
                              [f"d_{k}" for k in GRADIENT_OUTPUTS]),
        all=ca.Function("slot" + tag, inputs, [expr[k] for k in SLOT_OUTPUTS], names,
                        list(SLOT_OUTPUTS)),
        shape=shape,
    )


# --------------------------------------------------------------------------- trajectories
@dataclass(frozen=True)
class TrajectoryFunctions:
    """Whole-trajectory maps over N slots (``casadi.Function.map``, scenario input shared).

    Inputs of the mapped functions: rho (2, N), b_re, b_im (M, N), S_re, S_im (M, M N) with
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
    _check_sensing(sensing)
    if int(N) < 2:
        raise ValueError(f"N must be at least 2, got {N}")
    return _trajectory_functions(int(M), int(N), sensing, shape)


@functools.cache
def _motion_functions(N: int, shape: NodeShape) -> tuple[ca.Function, ca.Function]:
    """speed_margin, endpoint_residual of N positions (p of the node shape)."""
    rho = ca.SX.sym("rho", 2, N)
    p = _psym(shape)
    step = rho[:, 1:] - rho[:, :-1]
    v2 = p[_IDX["v_step_m"]] ** 2
    speed = 1.0 - ca.sum1(step**2) / v2
    start = p[_IDX["start_x_m"]:_IDX["start_x_m"] + 2]
    end = p[_IDX["end_x_m"]:_IDX["end_x_m"] + 2]
    ends = ca.vertcat(rho[:, 0] - start, rho[:, N - 1] - end) / p[_IDX["v_step_m"]]
    tag = f"_N{N}{shape.tag}"
    return (ca.Function("speed_margin" + tag, [rho, p], [speed], ["rho", "p"],
                        ["speed_margin"]),
            ca.Function("endpoint_residual" + tag, [rho, p], [ends], ["rho", "p"],
                        ["endpoint_residual"]))


@functools.cache
def _trajectory_functions(M: int, N: int, sensing: str, shape: NodeShape
                          ) -> TrajectoryFunctions:
    slot = _slot_functions(M, sensing, shape)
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


# --------------------------------------------------------------------------- energy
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
    ts = p[_IDX["slot_s"]]
    step = rho[:, 1:] - rho[:, :-1]
    w = ca.sum1(step**2) / ts**2                          # V^2, (m/s)^2
    return ts * propulsion.power_of_speed2(
        w, p[_IDX["blade_profile_power_w"]], p[_IDX["induced_power_w"]],
        p[_IDX["rotor_tip_speed_m_s"]], p[_IDX["mean_rotor_induced_velocity_m_s"]],
        p[_IDX["parasite_coefficient"]], CASADI, ENERGY_SMOOTHING)


@functools.cache
def _energy_functions(N: int, shape: NodeShape) -> EnergyFunctions:
    rho = ca.SX.sym("rho", 2, N)
    p = _psym(shape)
    e = _energy_expressions(rho, p)
    margin = 1.0 - ca.sum2(e) / p[_IDX["energy_budget_j"]]
    tag = f"_N{N}{shape.tag}"
    return EnergyFunctions(
        N,
        ca.Function("energy_per_slot" + tag, [rho, p], [e], ["rho", "p"], ["energy_per_slot"]),
        ca.Function("energy_margin" + tag, [rho, p], [margin], ["rho", "p"],
                    ["energy_margin"]))


# --------------------------------------------------------------------------- bands
def band_pairs(sc: Scenario, shape: NodeShape) -> list[tuple[int, int]]:
    """Target-eavesdropper pairs (k, j) whose band is infeasible: eavesdropper j has a disk
    (``shape.samples[j] > 0``) and Gamma_t,k >= Gamma_e,j.

    Where target k's distance lies inside eavesdropper j's disk interval [d_min, d_max], the
    floor (13c) asks zeta(d_t) >= Gamma_t d_t^2 and the cap (13d) zeta(d_t) <= Gamma_e d_t^2
    at the same distance: no design meets both with a margin. The disk samples cannot see this
    (the NLPs impose the cap at fixed samples only), so the NLPs keep each slot on one side of
    every such band (`band_functions`).
    """
    return [(k, j) for k in range(shape.targets) for j, S in enumerate(shape.samples)
            if S > 0 and sc.gamma_t_all[k] >= sc.gamma_e_all[j]]


def band_sides(sc: Scenario, rho: np.ndarray, shape: NodeShape
               ) -> tuple[np.ndarray, np.ndarray]:
    """The side of every band to keep per slot, chosen at trajectory ``rho`` (N, 2).

    Returns
    -------
    above, below : (P, N) float (0 or 1), P = len(band_pairs)
        ``above``: keep d_t >= d_max (the farther side, also where the disk contains the UAV's
        ground point); ``below``: keep d_t <= d_min. Exactly one is 1 per row: the side of the
        nearer end of the interval at ``rho``.
    """
    pairs = band_pairs(sc, shape)
    rho = np.asarray(rho, dtype=float)
    d_min, d_max = uncertainty.distance_interval(sc, rho)
    delta = uncertainty.horizontal_offset_m(sc, rho)
    above = np.zeros((len(pairs), rho.shape[0]))
    for i, (k, j) in enumerate(pairs):
        d_t = distance_m(rho, sc.targets[k], sc.altitude_m)
        up = (d_t - d_min[j] >= d_max[j] - d_t) | (delta[j] <= sc.error_m[j])
        above[i] = up
    return above, 1.0 - above


@dataclass(frozen=True)
class BandFunctions:
    """``margins(rho (2, N), p, above (P, N), below (P, N)) -> (P, N)``, feasible when >= 0:
    ``above``: ``(h_t^2 - (delta_e + r)^2) / D^2`` (d_t >= d_max), ``below``:
    ``(delta_l - r - h_te) / D`` (d_t <= d_min), with the smooth bounds ``delta_e =
    sqrt(h_e^2 + eps^2) >= delta >= delta_l = h_e^2 / sqrt(h_e^2 + eps^2)`` and ``h_te =
    sqrt(h_t^2 + eps^2) >= h_t`` (conservative, no sqrt at 0); rows of `band_pairs`."""

    N: int
    pairs: tuple[tuple[int, int], ...]
    margins: ca.Function


def band_functions(N: int, shape: NodeShape, pairs: tuple[tuple[int, int], ...]
                   ) -> BandFunctions:
    """The band rows of ``pairs`` (`band_pairs`; built once per N, shape and pairs)."""
    return _band_functions(int(N), shape, tuple(pairs))


@functools.cache
def _band_functions(N: int, shape: NodeShape, pairs: tuple[tuple[int, int], ...]
                    ) -> BandFunctions:
    rho = ca.SX.sym("rho", 2, N)
    p = _psym(shape)
    P = _Params(p, shape)
    above = ca.SX.sym("above", len(pairs), N)
    below = ca.SX.sym("below", len(pairs), N)
    D = P["altitude_m"]
    eps2 = (DISK_SMOOTHING * D) ** 2
    rows = []
    for i, (k, j) in enumerate(pairs):
        h_t2 = ca.sum1((rho - ca.repmat(P.target(k), 1, N)) ** 2)
        h_e2 = ca.sum1((rho - ca.repmat(P.eavesdropper(j), 1, N)) ** 2)
        r = P.error(j)
        far = (h_t2 - (ca.sqrt(h_e2 + eps2) + r) ** 2) / D**2
        near = (h_e2 / ca.sqrt(h_e2 + eps2) - r - ca.sqrt(h_t2 + eps2)) / D
        rows.append(above[i, :] * far + below[i, :] * near)
    out = ca.vertcat(*rows) if rows else ca.SX(0, N)
    f = ca.Function(f"bands_N{N}{shape.tag}_P{len(pairs)}", [rho, p, above, below], [out],
                    ["rho", "p", "above", "below"], ["margins"])
    return BandFunctions(N, pairs, f)


# --------------------------------------------------------------------------- subspace
def _cdirichlet(delta: ca.SX, M: ca.SX) -> tuple[ca.SX, ca.SX]:
    """sum_{m<M} exp(j m delta) as (real, imaginary) parts, |delta| < pi
    (`nlp_isac.model.kernels.dirichlet_parts` over CasADi ops)."""
    return kernels.dirichlet_parts(delta, M, CASADI)


def _cmul(ar: ca.SX, ai: ca.SX, br: ca.SX, bi: ca.SX) -> tuple[ca.SX, ca.SX]:
    """(ar + j ai) @ (br + j bi) as (real, imaginary) parts."""
    return ar @ br - ai @ bi, ar @ bi + ai @ br


def _cherm(ar: ca.SX, ai: ca.SX, br: ca.SX, bi: ca.SX) -> tuple[ca.SX, ca.SX]:
    """(ar + j ai)^H @ (br + j bi) as (real, imaginary) parts."""
    return ar.T @ br + ai.T @ bi, ar.T @ bi - ai.T @ br


def _right_divide_cholesky(W_re: ca.SX, W_im: ca.SX, H_re: ca.SX, H_im: ca.SX,
                           unused: list[ca.SX]) -> tuple[ca.SX, ca.SX]:
    """``W R^{-1}`` with ``H + diag(unused) = R^H R`` (Cholesky, R upper triangular), as
    (real, imaginary) parts; H (r, r) Hermitian positive definite on the used coordinates.

    Column i of the result is ``(W[:, i] - sum_{k<i} X[:, k] R[k, i]) / R[i, i]`` (forward
    substitution), the pivots ``R[j, j]^2`` floored at
    `nlp_isac.model.subspace.CHOLESKY_PIVOT_FLOOR` (no sqrt at 0).
    """
    r = int(H_re.shape[0])
    Rr = [[ca.SX(0.0)] * r for _ in range(r)]
    Ri = [[ca.SX(0.0)] * r for _ in range(r)]
    for j in range(r):
        piv = H_re[j, j] + unused[j]
        for k in range(j):
            piv = piv - Rr[k][j] ** 2 - Ri[k][j] ** 2
        Rr[j][j] = ca.sqrt(ca.fmax(piv, subspace.CHOLESKY_PIVOT_FLOOR))
        for i in range(j + 1, r):
            xr, xi = H_re[j, i], H_im[j, i]
            for k in range(j):                       # - conj(R[k, j]) R[k, i]
                xr = xr - (Rr[k][j] * Rr[k][i] + Ri[k][j] * Ri[k][i])
                xi = xi - (Rr[k][j] * Ri[k][i] - Ri[k][j] * Rr[k][i])
            Rr[j][i], Ri[j][i] = xr / Rr[j][j], xi / Rr[j][j]
    Xr: list[ca.SX] = []
    Xi: list[ca.SX] = []
    for i in range(r):
        xr, xi = W_re[:, i], W_im[:, i]
        for k in range(i):
            xr = xr - (Xr[k] * Rr[k][i] - Xi[k] * Ri[k][i])
            xi = xi - (Xr[k] * Ri[k][i] + Xi[k] * Rr[k][i])
        Xr.append(xr / Rr[i][i])
        Xi.append(xi / Rr[i][i])
    return ca.horzcat(*Xr), ca.horzcat(*Xi)


def _subspace_expressions(shape: NodeShape, hybrid: bool = False
                          ) -> tuple[list[ca.SX], dict[str, ca.SX]]:
    """Symbols and per-slot outputs of the subspace parametrization (`subspace_slot_functions`;
    ``hybrid``: `hybrid_subspace_trajectory_functions`)."""
    r = shape.n_steering
    rho = ca.SX.sym("rho", 2)
    c_re, c_im = ca.SX.sym("c_re", r), ca.SX.sym("c_im", r)
    L_re, L_im = ca.SX.sym("L_re", r, r), ca.SX.sym("L_im", r, r)
    T_re, T_im = ca.SX.sym("T_re", r, r), ca.SX.sym("T_im", r, r)
    p = _psym(shape)
    M = ca.SX.sym("M")
    s = ca.SX.sym("s", shape.n_samples)
    P = _Params(p, shape)
    D = P["altitude_m"]
    d2 = _steering_d2(rho, P, shape, s)                                # m^2, > 0
    kappa = [D / ca.sqrt(v) for v in d2]                               # cos(theta_o)
    # Gram matrix G_ij = Phi_i^H Phi_j, Dirichlet kernel of delta = pi (kappa_j - kappa_i)
    G_re, G_im = ca.SX.zeros(r, r), ca.SX.zeros(r, r)
    for i in range(r):
        G_re[i, i] = M
        for j in range(i + 1, r):
            G_re[i, j], G_im[i, j] = _cdirichlet(math.pi * (kappa[j] - kappa[i]), M)
            G_re[j, i], G_im[j, i] = G_re[i, j], -G_im[i, j]
    W_re, W_im = _cmul(G_re, G_im, T_re, T_im)          # Phi^H B, B = Phi T (row o: Phi_o^H B)
    H_re, H_im = _cherm(T_re, T_im, W_re, W_im)         # B^H B
    inputs = [rho, c_re, c_im, L_re, L_im, T_re, T_im, p, M] + ([s] if shape.n_samples else [])
    if hybrid:
        # B = Phi(rho) T + Phi(rho_ref) T_f: the columns of T_f are fixed vectors in C^M
        # (coordinate directions that nearly vanish at rho_ref), C = Phi(rho)^H Phi(rho_ref)
        Tf_re, Tf_im = ca.SX.sym("Tf_re", r, r), ca.SX.sym("Tf_im", r, r)
        kappa_ref = ca.SX.sym("kappa_ref", r)
        C_re, C_im = ca.SX.zeros(r, r), ca.SX.zeros(r, r)
        R_re, R_im = ca.SX.zeros(r, r), ca.SX.zeros(r, r)          # Gram at rho_ref
        for i in range(r):
            R_re[i, i] = M
            for j in range(r):
                C_re[i, j], C_im[i, j] = _cdirichlet(math.pi * (kappa_ref[j] - kappa[i]), M)
                if j > i:
                    R_re[i, j], R_im[i, j] = _cdirichlet(
                        math.pi * (kappa_ref[j] - kappa_ref[i]), M)
                    R_re[j, i], R_im[j, i] = R_re[i, j], -R_im[i, j]
        Wf_re, Wf_im = _cmul(C_re, C_im, Tf_re, Tf_im)   # Phi(rho)^H Phi(rho_ref) T_f
        Rf_re, Rf_im = _cmul(R_re, R_im, Tf_re, Tf_im)
        X_re, X_im = _cherm(T_re, T_im, Wf_re, Wf_im)    # T^H Phi^H Phi_ref T_f
        Y_re, Y_im = _cherm(Tf_re, Tf_im, Rf_re, Rf_im)  # T_f^H G_ref T_f
        H_re = H_re + X_re + X_re.T + Y_re
        H_im = H_im + X_im - X_im.T + Y_im
        W_re, W_im = W_re + Wf_re, W_im + Wf_im
        inputs += [Tf_re, Tf_im, kappa_ref]
    # orthonormal at rho itself (`nlp_isac.model.subspace.orthonormalized`): B R^{-1} with
    # B^H B = R^H R; zero columns of the map (dropped directions) get R = 1 and stay zero
    norm2 = [ca.sumsqr(T_re[:, k]) + ca.sumsqr(T_im[:, k]) for k in range(r)]
    if hybrid:
        norm2 = [v + ca.sumsqr(Tf_re[:, k]) + ca.sumsqr(Tf_im[:, k]) for k, v in enumerate(norm2)]
    unused = [ca.if_else(v == 0.0, 1.0, 0.0) for v in norm2]
    W_re, W_im = _right_divide_cholesky(W_re, W_im, H_re, H_im, unused)
    a_re, a_im = _cmul(W_re, W_im, c_re, c_im)          # Phi_o^H b
    F_re, F_im = _cmul(W_re, W_im, L_re, L_im)          # rows: Phi_o^H B L
    used = ca.vertcat(*[1.0 - v for v in unused])       # B^H B = diag(used)
    power = (ca.dot(used, c_re ** 2 + c_im ** 2)        # ||b||^2 = ||c||^2 on the used
             + ca.dot(used, ca.sum2(L_re ** 2 + L_im ** 2)))   # tr A_s = ||L||_F^2 (used rows)
    nodes = [(d2[o], a_re[o] ** 2 + a_im[o] ** 2, ca.sumsqr(F_re[o, :]) + ca.sumsqr(F_im[o, :]))
             for o in range(r)]
    return inputs, _slot_outputs(P, shape, nodes, power)


#: Input names of the subspace functions, in order (then ``s`` for a shape with disks).
SUBSPACE_INPUTS = ("rho", "c_re", "c_im", "L_re", "L_im", "T_re", "T_im", "p", "M")


def subspace_slot_functions(shape: NodeShape = PAPER_SHAPE) -> ca.Function:
    """Per-slot outputs of the subspace parametrization, independent of M (built once per
    node shape).

    With K = `NodeShape.n_steering` steering nodes, inputs ``(rho (2,), c_re, c_im (K,),
    L_re, L_im (K, K), T_re, T_im (K, K), p, M[, s])``: the design is ``b = B c``,
    ``A_s = (B L)(B L)^H`` with ``B = Phi(rho) T R^{-1}``, ``Phi = [Phi_u Phi_t... Phi_e...]``
    (M x K, every steering node of the shape, disk samples included), T a fixed coordinate
    map (`nlp_isac.model.subspace.coordinate_map`; its columns beyond the rank, at most M, are
    zero) and R the Cholesky factor of ``T^H Phi^H Phi T`` at rho, so that B is orthonormal
    at every rho (`nlp_isac.model.subspace.orthonormalized`) and the power is ``||c||^2 +
    ||L||_F^2`` on the used coordinates. Every quadratic form is evaluated through the
    closed-form Gram matrix ``Phi^H Phi``
    (Dirichlet kernel, `nlp_isac.model.subspace`), so M (antennas) is a scalar *input*. Outputs:
    the `SLOT_OUTPUTS`, in order.
    """
    return _subspace_slot_function(shape)


@functools.cache
def _subspace_slot_function(shape: NodeShape) -> ca.Function:
    inputs, expr = _subspace_expressions(shape)
    names = list(SUBSPACE_INPUTS) + (["s"] if shape.n_samples else [])
    return ca.Function("slot_subspace" + shape.tag, inputs, [expr[k] for k in SLOT_OUTPUTS],
                       names, list(SLOT_OUTPUTS))


def subspace_trajectory_functions(N: int, shape: NodeShape = PAPER_SHAPE) -> ca.Function:
    """`subspace_slot_functions` mapped over N slots (p and M shared; built once per N and
    node shape).

    Inputs rho (2, N), c_re, c_im (K, N), L_re, L_im, T_re, T_im (K, K N) with slot n in
    columns ``K n : K (n+1)``, p, M[, s (n_samples, N)]; each output a (rows, N) matrix.
    """
    if int(N) < 1:
        raise ValueError(f"N must be at least 1, got {N}")
    return _subspace_trajectory_function(int(N), shape)


@functools.cache
def _subspace_trajectory_function(N: int, shape: NodeShape) -> ca.Function:
    f = _subspace_slot_function(shape)
    return f.map(f"slot_subspace_N{N}{shape.tag}", "serial", N, [7, 8], [])


def hybrid_subspace_trajectory_functions(N: int, shape: NodeShape = PAPER_SHAPE
                                         ) -> ca.Function:
    """`subspace_trajectory_functions` with part of the basis held fixed in C^M.

    The design is ``b = B c``, ``A_s = (B L)(B L)^H`` with ``B = (Phi(rho) T + Phi(rho_ref)
    T_f) R^{-1}`` (R: orthonormal at rho, as in `subspace_slot_functions`): the columns of T
    move with the UAV, those of T_f (directions that nearly vanish at
    the reference, where steering vectors nearly coincide) are fixed vectors, so the basis
    stays regular when the UAV passes a coincidence (`nlp_isac.methods.joint`). The forms use the
    closed-form Gram matrix and cross-Gram matrix ``Phi(rho)^H Phi(rho_ref)``; the graph does
    not depend on M. Inputs as `subspace_trajectory_functions` (rho, c_re, c_im, L_re, L_im,
    T_re, T_im, p, M[, s]), then Tf_re, Tf_im (K, K N) and kappa_ref (K, N) (`D / d_o` at
    rho_ref).
    """
    if int(N) < 1:
        raise ValueError(f"N must be at least 1, got {N}")
    return _hybrid_trajectory_function(int(N), shape)


@functools.cache
def _hybrid_trajectory_function(N: int, shape: NodeShape) -> ca.Function:
    inputs, expr = _subspace_expressions(shape, hybrid=True)
    names = list(SUBSPACE_INPUTS) + (["s"] if shape.n_samples else []) + \
        ["Tf_re", "Tf_im", "kappa_ref"]
    f = ca.Function("slot_hybrid" + shape.tag, inputs, [expr[k] for k in SLOT_OUTPUTS],
                    names, list(SLOT_OUTPUTS))
    return f.map(f"slot_hybrid_N{N}{shape.tag}", "serial", N, [7, 8], [])


def _reference_geometry(rho: ca.SX, shape: NodeShape
                        ) -> tuple[ca.SX, ca.SX, ca.SX, _Params, list[ca.SX], list[ca.SX]]:
    """The symbols p, M, s of a per-slot function whose basis is fixed at a reference
    position, with the named parameters, ``d_o^2`` and ``kappa_o = D / d_o`` of every steering
    node at rho."""
    p = _psym(shape)
    M = ca.SX.sym("M")
    s = ca.SX.sym("s", shape.n_samples)
    P = _Params(p, shape)
    d2 = _steering_d2(rho, P, shape, s)
    return p, M, s, P, d2, [P["altitude_m"] / ca.sqrt(v) for v in d2]


@functools.cache
def _kernel_with_derivative() -> ca.Function:
    """``(delta, M) -> (Re D, Im D, Re D', Im D')``: the Dirichlet kernel D(delta) =
    sum_{m<M} exp(j m delta) (`_cdirichlet`) and its derivative D'(delta) = sum_m j m
    exp(j m delta), by symbolic differentiation of the closed form (no 0/0)."""
    delta, M = ca.SX.sym("delta"), ca.SX.sym("M")
    re, im = _cdirichlet(delta, M)
    return ca.Function("dirichlet_d", [delta, M],
                       [re, im, ca.jacobian(re, delta), ca.jacobian(im, delta)])


def _tangent_expressions(shape: NodeShape) -> tuple[list[ca.SX], dict[str, ca.SX]]:
    """Symbols and per-slot outputs of the fixed tangent basis (`tangent_trajectory_functions`)."""
    K = shape.n_steering
    r = 2 * K
    rho = ca.SX.sym("rho", 2)
    c_re, c_im = ca.SX.sym("c_re", r), ca.SX.sym("c_im", r)
    L_re, L_im = ca.SX.sym("L_re", K, K), ca.SX.sym("L_im", K, K)
    T_re, T_im = ca.SX.sym("T_re", r, r), ca.SX.sym("T_im", r, r)
    kappa_ref = ca.SX.sym("kappa_ref", K)
    p, M, s, P, d2, kappa = _reference_geometry(rho, shape)
    kern = _kernel_with_derivative()
    # X[o, k] = Phi_o(rho)^H g_k with the generators g = [Phi_k(rho_ref), dPhi_k/dkappa]
    X_re, X_im = ca.SX.zeros(K, r), ca.SX.zeros(K, r)
    for o in range(K):
        for k in range(K):
            dr, di, ddr, ddi = kern(math.pi * (kappa_ref[k] - kappa[o]), M)
            X_re[o, k], X_im[o, k] = dr, di
            X_re[o, K + k], X_im[o, K + k] = math.pi * ddr, math.pi * ddi
    W_re, W_im = _cmul(X_re, X_im, T_re, T_im)          # row o: Phi_o^H Q, Q = G T
    a_re, a_im = _cmul(W_re, W_im, c_re, c_im)          # Phi_o^H b
    F_re, F_im = _cmul(W_re[:, :K], W_im[:, :K], L_re, L_im)   # rows: Phi_o^H Q_K L
    power = ca.sumsqr(c_re) + ca.sumsqr(c_im) + ca.sumsqr(L_re) + ca.sumsqr(L_im)  # Q^H Q = I
    nodes = [(d2[o], a_re[o] ** 2 + a_im[o] ** 2, ca.sumsqr(F_re[o, :]) + ca.sumsqr(F_im[o, :]))
             for o in range(K)]
    inputs = [rho, c_re, c_im, L_re, L_im, T_re, T_im, p, M] + \
        ([s] if shape.n_samples else []) + [kappa_ref]
    return inputs, _slot_outputs(P, shape, nodes, power)


def tangent_trajectory_functions(N: int, shape: NodeShape = PAPER_SHAPE) -> ca.Function:
    """Per-slot outputs (`SLOT_OUTPUTS`, each (rows, N)) of designs in a fixed tangent basis.

    The design is ``b = Q c``, ``A_s = (Q_K L)(Q_K L)^H`` (Q_K: the first K columns of Q, the
    steering directions) with ``Q = G(rho_ref) T`` orthonormal
    (`nlp_isac.model.subspace.tangent_map`): G the K steering vectors at the reference position
    and their derivatives in kappa (2K generators, K = `NodeShape.n_steering`), fixed in C^M
    while rho moves. Every form ``Phi_o(rho)^H Q`` comes from the closed-form cross kernels
    D and D' (`nlp_isac.model.subspace`), so the graph does not depend on M (a scalar input), and
    the power is ``||c||^2 + ||L||_F^2``. Inputs rho (2, N), c_re, c_im (2K, N), L_re, L_im
    (K, K N), T_re, T_im (2K, 2K N) (slot n in columns ``2K n : 2K (n+1)``), p, M[, s
    (n_samples, N)],
    kappa_ref (K, N). Built once per N and node shape.
    """
    if int(N) < 1:
        raise ValueError(f"N must be at least 1, got {N}")
    return _tangent_trajectory_function(int(N), shape)


@functools.cache
def _tangent_trajectory_function(N: int, shape: NodeShape) -> ca.Function:
    inputs, expr = _tangent_expressions(shape)
    names = list(SUBSPACE_INPUTS) + (["s"] if shape.n_samples else []) + ["kappa_ref"]
    f = ca.Function("slot_tangent" + shape.tag, inputs, [expr[k] for k in SLOT_OUTPUTS],
                    names, list(SLOT_OUTPUTS))
    return f.map(f"slot_tangent_N{N}{shape.tag}", "serial", N, [7, 8], [])


def _fixed_basis_expressions(shape: NodeShape) -> tuple[list[ca.SX], dict[str, ca.SX]]:
    """Per-slot outputs for a design fixed in the span of the steering vectors at a reference
    position (`fixed_basis_trajectory_functions`)."""
    r = shape.n_steering
    rho = ca.SX.sym("rho", 2)
    beta_re, beta_im = ca.SX.sym("beta_re", r), ca.SX.sym("beta_im", r)
    Sig_re, Sig_im = ca.SX.sym("Sigma_re", r, r), ca.SX.sym("Sigma_im", r, r)
    kappa_ref = ca.SX.sym("kappa_ref", r)
    p, M, s, P, d2, kappa = _reference_geometry(rho, shape)
    nodes = []
    for o in range(r):
        # row o of C = Phi(rho)^H Phi(rho_ref): Dirichlet kernel of pi (kappa_ref_j - kappa_o)
        cr, ci = zip(*(_cdirichlet(math.pi * (kappa_ref[j] - kappa[o]), M) for j in range(r)),
                     strict=True)
        w_re, w_im = ca.horzcat(*cr), ca.horzcat(*ci)                  # (1, K)
        a_re, a_im = _cmul(w_re, w_im, beta_re, beta_im)               # Phi_o^H b
        s_re, _ = _cmul(*_cmul(w_re, w_im, Sig_re, Sig_im), w_re.T, -w_im.T)  # w Sigma w^H
        nodes.append((d2[o], a_re**2 + a_im**2, s_re))
    power = ca.SX(0.0)   # not used: the beams are fixed in the trajectory step
    inputs = [rho, beta_re, beta_im, Sig_re, Sig_im, kappa_ref, p, M] + \
        ([s] if shape.n_samples else [])
    return inputs, _slot_outputs(P, shape, nodes, power)


#: Input names of the fixed-basis functions, in order (then ``s`` for a shape with disks).
FIXED_BASIS_INPUTS = ("rho", "beta_re", "beta_im", "Sigma_re", "Sigma_im", "kappa_ref", "p",
                      "M")


def fixed_basis_trajectory_functions(N: int, shape: NodeShape = PAPER_SHAPE) -> ca.Function:
    """Per-slot outputs (`SLOT_OUTPUTS`, each (rows, N)) of fixed beams that lie in the
    steering span at reference positions: ``b = Phi(rho_ref) beta``, ``A_s = Phi(rho_ref)
    Sigma Phi(rho_ref)^H`` (Phi: the K = `NodeShape.n_steering` steering nodes), evaluated at
    the decision trajectory rho through the closed-form cross-Gram matrix ``Phi(rho)^H
    Phi(rho_ref)`` (Dirichlet kernel), so the graph does not depend on M (a scalar input).
    ``power_margin`` is 1 (unused).

    Inputs rho (2, N), beta_re, beta_im (K, N), Sigma_re, Sigma_im (K, K N) (slot n in columns
    ``K n : K (n+1)``), kappa_ref (K, N), p, M[, s (n_samples, N)]. Built once per N and
    node shape.
    """
    if int(N) < 1:
        raise ValueError(f"N must be at least 1, got {N}")
    return _fixed_basis_trajectory_function(int(N), shape)


@functools.cache
def _fixed_basis_trajectory_function(N: int, shape: NodeShape) -> ca.Function:
    inputs, expr = _fixed_basis_expressions(shape)
    names = list(FIXED_BASIS_INPUTS) + (["s"] if shape.n_samples else [])
    f = ca.Function("slot_fixed_basis" + shape.tag, inputs, [expr[k] for k in SLOT_OUTPUTS],
                    names, list(SLOT_OUTPUTS))
    return f.map(f"slot_fixed_basis_N{N}{shape.tag}", "serial", N, [6, 7], [])


# --------------------------------------------------------------------------- disk samples
def initial_samples(shape: NodeShape, N: int, exchange_slots: int) -> np.ndarray:
    """The starting disk samples (J, N, S), S = max(shape.samples) (0 columns: no disk).

    The first ``S - exchange_slots`` samples of a disk are spread evenly over [-1, 1] (the
    interval's ends included) and stay fixed; the last ``exchange_slots`` start between them
    and are exchanged for the worst distances found (`exchange_samples`).
    """
    S = max(shape.samples)
    out = np.zeros((shape.eavesdroppers, N, S))
    if S == 0:
        return out
    even = np.linspace(-1.0, 1.0, S)
    n_fixed = max(S - int(exchange_slots), min(S, 2))
    base = np.linspace(-1.0, 1.0, n_fixed)
    extra = [v for v in even if np.min(np.abs(base - v)) > 1e-9][:S - n_fixed]
    extra += [0.5 * (base[0] + base[-1])] * (S - n_fixed - len(extra))
    out[:] = np.concatenate([base, extra])
    return out


def exchange_samples(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray,
                     samples: np.ndarray, shape: NodeShape, *, sensing_security: bool,
                     sampled_rate_e: np.ndarray | None, exchange_slots: int, rate_tol: float,
                     turn: np.ndarray) -> tuple[np.ndarray, int, dict[str, float]]:
    """Replace exchange samples by the worst distances of a design (one exchange step).

    Parameters
    ----------
    rho, b, A : the design (N, 2), (N, M), (N, M, M)
    samples : (J, N, S) float
        The current disk samples (`initial_samples`).
    sampled_rate_e : (E, N) float or None
        The NLP's eavesdropper rates at the samples (`JointSolver.eavesdropper_rates`).
    exchange_slots : int
        The last ``exchange_slots`` samples of a disk may be replaced.
    rate_tol : float
        A slot's sample set is refined for the rate when the refined worst rate
        (`nlp_isac.model.uncertainty.worst_case`) exceeds the sampled one by more than this, bps/Hz.
    turn : (J, N) int
        Round-robin counters of the exchange slots (updated in place).

    Returns
    -------
    samples : (J, N, S) float
        The new samples (a copy).
    changed : int
        Number of samples replaced (0: nothing to exchange).
    info : dict
        ``cap_bound_min`` (the rigorous lower bound of the scaled cap margin over every disk),
        ``rate_gap_max`` (bps/Hz), ``shortfall`` (J, N): how far the rigorous cap bound falls
        below 0 per disk and slot (0 where it holds), for raising that slot's sampled margin.
    """
    out = np.array(samples, dtype=float)
    wc = uncertainty.worst_case(sc, rho, b, A)
    S = out.shape[2]
    n_ex = min(int(exchange_slots), S)
    s_cap = samples_for_distance(sc, rho, np.asarray(wc.d_cap))
    s_rate = samples_for_distance(sc, rho, np.asarray(wc.d_rate))
    owner = shape.row_owner
    changed = 0
    info: dict[str, Any] = {"cap_bound_min": float("inf"), "rate_gap_max": 0.0,
                            "shortfall": np.zeros(out.shape[:2])}
    for j, S_j in enumerate(shape.samples):
        if S_j == 0:
            continue
        wants = []
        cap = np.asarray(wc.cap_bound)[j]
        info["cap_bound_min"] = min(info["cap_bound_min"], float(cap.min()))
        if sensing_security:
            wants.append((cap < 0.0, s_cap[j]))
            info["shortfall"][j] = np.maximum(-cap, 0.0)
            changed += int(np.sum(cap < 0.0))
        if sampled_rate_e is not None:
            gap = np.asarray(wc.rate_e)[j] - np.max(sampled_rate_e[owner == j], axis=0)
            info["rate_gap_max"] = max(info["rate_gap_max"], float(gap.max()))
            wants.append((gap > rate_tol, s_rate[j]))
        for need, s_new in wants:
            for n in np.flatnonzero(need):
                if n_ex == 0 or np.min(np.abs(out[j, n] - s_new[n])) <= 1e-9:
                    continue              # already a sample: the NLP imposes it
                k = S - n_ex + int(turn[j, n] % n_ex)
                turn[j, n] += 1
                out[j, n, k] = s_new[n]
                changed += 1
    return out, changed, info


def disk_lower_bounds(shape: NodeShape, N: int, margin: float, delta: np.ndarray,
                      slots: slice | None = None) -> np.ndarray:
    """Lower bounds of the eavesdropper cap rows (E per slot, slot by slot): ``margin``, plus
    ``delta[j, n]`` on the disk-sample rows of eavesdropper j in slot n (the exchange raises
    it where the rigorous bound fell short between samples).

    Parameters
    ----------
    delta : (J, N) float, or a scalar
    slots : slice, optional
        The slots the rows cover (default all N).
    """
    delta = np.broadcast_to(np.asarray(delta, dtype=float),
                            (shape.eavesdroppers, N))[:, slots or slice(None)]   # (J, n)
    per_row = delta[shape.row_owner] * shape.disk_rows[:, None]            # (E, n)
    return (margin + per_row).T.ravel()


# --------------------------------------------------------------------------- numpy packing
def covariance_factor(A: np.ndarray) -> np.ndarray:
    """A factor V with V V^H = A for Hermitian PSD A (negative eigenvalues clipped to 0).

    Parameters
    ----------
    A : (..., M, M) complex
        Sensing covariance(s), watts.

    Returns
    -------
    (..., M, M) complex
        ``V = U diag(sqrt(max(lambda, 0)))`` from the eigendecomposition of the Hermitian part.
    """
    A = np.asarray(A, dtype=complex)
    H = 0.5 * (A + np.conj(np.swapaxes(A, -1, -2)))
    lam, U = np.linalg.eigh(H)
    return U * np.sqrt(np.maximum(lam, 0.0))[..., None, :]


def slot_inputs(rho: np.ndarray, b: np.ndarray, S: np.ndarray) -> list[np.ndarray]:
    """Real arguments ``[rho, b_re, b_im, S_re, S_im]`` of a `SlotFunctions` function.

    Parameters
    ----------
    rho : (2,) float
    b : (M,) complex
    S : (M, M) complex
        V (``sensing="factor"``) or A_s (``sensing="covariance"``).
    """
    b = np.asarray(b, dtype=complex)
    S = np.asarray(S, dtype=complex)
    return [np.asarray(rho, dtype=float), b.real.copy(), b.imag.copy(), S.real.copy(),
            S.imag.copy()]


def trajectory_inputs(rho: np.ndarray, b: np.ndarray, S: np.ndarray) -> list[np.ndarray]:
    """Real arguments ``[rho, b_re, b_im, S_re, S_im]`` of a `TrajectoryFunctions` map.

    Parameters
    ----------
    rho : (N, 2) float
        Trajectory in the model's layout; returned transposed, (2, N).
    b : (N, M) complex
        Returned as (M, N) real and imaginary parts.
    S : (N, M, M) complex
        V[n] or A_s[n]; returned as (M, M N) with slot n in columns ``n M : (n+1) M``.
    """
    rho = np.asarray(rho, dtype=float)
    b = np.asarray(b, dtype=complex)
    S = np.asarray(S, dtype=complex)
    N, M = b.shape

    def blocks(X: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(X.transpose(1, 0, 2).reshape(M, N * M))

    return [rho.T.copy(), b.real.T.copy(), b.imag.T.copy(), blocks(S.real), blocks(S.imag)]
