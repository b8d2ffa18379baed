"""The system model of the paper (Section II) as CasADi SX graphs, built once per shape.

Every complex quantity is split into real and imaginary parts. Per slot the inputs are

* ``rho`` (2,) - horizontal UAV position, metres;
* ``b_re``, ``b_im`` (M,) - information beam b[n], sqrt(W);
* the sensing covariance A_s[n], W, in one of two parametrizations (``sensing=``):

  - ``"factor"`` (default): ``V_re``, ``V_im`` (M, M) with ``A_s = V V^H``, PSD by
    construction, for NLPs that optimize the sensing covariance;
  - ``"covariance"``: ``A_re``, ``A_im`` (M, M), the matrix A_s itself (Hermitian PSD supplied
    by the caller), for NLPs with fixed beams (the trajectory step (P4));
* ``p`` (`N_PARAMETERS`,) - the scenario as a flat parameter vector (`scenario_parameters`).

Because the scenario is a *parameter*, one built `casadi.Function` serves every scenario of the
same shape (M, N); the builders are cached with `functools.cache` keyed by
``(M, sensing)`` and ``(M, N, sensing)``, so calling them again returns the very same objects.

Numerics
--------
* Channels are noise-normalized as in `nlp_isac.model`: with ``g = sqrt(beta0 / sigma^2)``
  and ``q_o = d_o^2 / g^2`` (the paper's ``sigma^2 d_o^2 / beta0``, watts), the SINR is
  ``gamma_o = |Phi_o^H b|^2 / (Phi_o^H A_s Phi_o + q_o)`` and ``R_o = log1p(gamma_o) / ln 2``.
* The only square root is ``d_o = sqrt(||rho - s_o||^2 + D^2)``, safe because ``D > 0``;
  magnitudes are formed as sums of squares, never with ``norm_2``/``fabs``. The speed limit (2)
  is imposed squared, ``1 - ||rho[n+1] - rho[n]||^2 / V_max^2 >= 0``.
* Constraints are divided by their thresholds (O(1) margins, feasible when >= 0).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from nlp_isac import subspace
from nlp_isac.scenario import Scenario

__all__ = [
    "N_PARAMETERS",
    "PARAMETER_NAMES",
    "SENSING_PARAMETRIZATIONS",
    "FIXED_BASIS_INPUTS",
    "NODES",
    "SLOT_OUTPUTS",
    "SUBSPACE_INPUTS",
    "SlotFunctions",
    "TrajectoryFunctions",
    "covariance_factor",
    "fixed_basis_trajectory_functions",
    "scenario_parameters",
    "slot_functions",
    "slot_inputs",
    "subspace_slot_functions",
    "subspace_trajectory_functions",
    "trajectory_functions",
    "trajectory_inputs",
]

#: Names of the entries of the flat scenario parameter vector, in order.
PARAMETER_NAMES: tuple[str, ...] = (
    "user_x_m", "user_y_m",
    "target_x_m", "target_y_m",
    "eavesdropper_x_m", "eavesdropper_y_m",
    "altitude_m",
    "gain",          # sqrt(beta0 / sigma^2), 1/sqrt(W) * m  (noise-normalized amplitude at 1 m)
    "gamma_t",       # W / m^2  (13c)
    "gamma_e",       # W / m^2  (13d)
    "p_max_w",       # W        (13e)
    "v_step_m",      # m        (2)
    "start_x_m", "start_y_m",
    "end_x_m", "end_y_m",
)
#: Length of the parameter vector.
N_PARAMETERS = len(PARAMETER_NAMES)
_IDX = {name: i for i, name in enumerate(PARAMETER_NAMES)}

#: The two parametrizations of the sensing covariance.
SENSING_PARAMETRIZATIONS = ("factor", "covariance")

#: Outputs of the combined per-slot function ``SlotFunctions.all``, in order.
SLOT_OUTPUTS: tuple[str, ...] = (
    "secrecy_diff", "rate_u", "rate_e", "target_margin", "eavesdropper_margin", "power_margin",
)

_LN2 = math.log(2.0)
#: The three nodes whose steering vectors span the design subspace, in order.
NODES = ("user", "target", "eavesdropper")


# --------------------------------------------------------------------------- parameters
def scenario_parameters(sc: Scenario) -> np.ndarray:
    """Pack the scenario into the flat parameter vector of the CasADi functions.

    Parameters
    ----------
    sc : Scenario

    Returns
    -------
    (N_PARAMETERS,) float
        In the order of `PARAMETER_NAMES`: s_u, s_t, s_e (m), D (m),
        ``sqrt(beta0 / sigma^2)``, Gamma_t, Gamma_e (W/m^2), P_max (W), V_max (m),
        rho_I, rho_F (m).
    """
    return np.array([
        *sc.user_m, *sc.target_m, *sc.eavesdropper_m,
        sc.altitude_m,
        math.sqrt(sc.beta0 / sc.noise_w),
        sc.gamma_t, sc.gamma_e, sc.p_max_w, sc.v_step_m,
        *sc.start_m, *sc.end_m,
    ], dtype=float)


def _node(p: ca.SX, name: str) -> ca.SX:
    i = _IDX[f"{name}_x_m"]
    return p[i:i + 2]


# --------------------------------------------------------------------------- expressions
def _sensing_form(c: ca.SX, s: ca.SX, S_re: ca.SX, S_im: ca.SX, sensing: str) -> ca.SX:
    """Phi^H A_s Phi for Phi = c + j s, watts (real by construction)."""
    if sensing == "factor":
        # (V^H Phi)_k = sum_m conj(V_mk) Phi_m ; |.|^2 summed over k
        re = S_re.T @ c + S_im.T @ s
        im = S_re.T @ s - S_im.T @ c
        return ca.sumsqr(re) + ca.sumsqr(im)
    # Re[(c - j s)^T (A_re + j A_im)(c + j s)], valid for any (even non-Hermitian) A like
    # np.real(v^H A v) in nlp_isac.model.quad
    return (c.T @ S_re @ c + s.T @ S_re @ s - c.T @ S_im @ s + s.T @ S_im @ c)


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

    @property
    def inputs(self) -> list[ca.SX]:
        return [self.rho, self.b_re, self.b_im, self.S_re, self.S_im, self.p]


def _input_names(sensing: str) -> list[str]:
    m = "V" if sensing == "factor" else "A"
    return ["rho", "b_re", "b_im", f"{m}_re", f"{m}_im", "p"]


def _slot_expressions(M: int, sensing: str) -> tuple[_SlotSymbols, dict[str, ca.SX]]:
    """Symbols and SX expressions of every per-slot quantity."""
    names = _input_names(sensing)
    sym = _SlotSymbols(
        rho=ca.SX.sym(names[0], 2),
        b_re=ca.SX.sym(names[1], M),
        b_im=ca.SX.sym(names[2], M),
        S_re=ca.SX.sym(names[3], M, M),
        S_im=ca.SX.sym(names[4], M, M),
        p=ca.SX.sym(names[5], N_PARAMETERS),
    )
    p = sym.p
    D = p[_IDX["altitude_m"]]
    m = ca.DM(np.arange(M, dtype=float))

    def node(name: str) -> tuple[ca.SX, ca.SX, ca.SX]:
        """d_o^2 (m^2), |Phi_o^H b|^2 and Phi_o^H A_s Phi_o (W) of one node."""
        d2 = ca.sumsqr(sym.rho - _node(p, name)) + D**2        # d_o^2 > 0, metres^2
        d = ca.sqrt(d2)                                         # safe: d2 >= D^2 > 0
        phase = (math.pi * D / d) * m                           # pi m cos(theta_o)
        c, s = ca.cos(phase), ca.sin(phase)
        br, bi = sym.b_re, sym.b_im
        beam = (c.T @ br + s.T @ bi) ** 2 + (c.T @ bi - s.T @ br) ** 2   # |Phi^H b|^2, W
        sens = _sensing_form(c, s, sym.S_re, sym.S_im, sensing)          # Phi^H A_s Phi, W
        return d2, beam, sens

    nodes = [node(name) for name in NODES]
    power = ca.sumsqr(sym.b_re) + ca.sumsqr(sym.b_im) + _sensing_power(sym.S_re, sym.S_im,
                                                                       sensing)
    return sym, _slot_outputs(p, nodes, power)


def _slot_outputs(p: ca.SX, nodes: list[tuple[ca.SX, ca.SX, ca.SX]], power: ca.SX
                  ) -> dict[str, ca.SX]:
    """The `SLOT_OUTPUTS` of one slot from ``(d_o^2, |Phi_o^H b|^2, Phi_o^H A_s Phi_o)`` of the
    user, target and eavesdropper (m^2, W, W) and the transmit power ``||b||^2 + tr A_s`` (W)."""
    (d2_u, beam_u, sens_u), (d2_t, beam_t, sens_t), (d2_e, beam_e, sens_e) = nodes
    # gamma_o = (g^2/d^2)|Phi^H b|^2 / ((g^2/d^2) Phi^H A Phi + 1) = beam / (sens + d^2/g^2)
    g2 = p[_IDX["gain"]] ** 2
    gamma_u = beam_u / (sens_u + d2_u / g2)
    gamma_e = beam_e / (sens_e + d2_e / g2)
    log_u = ca.log1p(gamma_u)
    log_e = ca.log1p(gamma_e)
    return {
        "secrecy_diff": (log_u - log_e) / _LN2,
        "rate_u": log_u / _LN2,
        "rate_e": log_e / _LN2,
        "target_margin": (beam_t + sens_t) / (p[_IDX["gamma_t"]] * d2_t) - 1.0,
        "eavesdropper_margin": 1.0 - (beam_e + sens_e) / (p[_IDX["gamma_e"]] * d2_e),
        "power_margin": 1.0 - power / p[_IDX["p_max_w"]],
    }


# --------------------------------------------------------------------------- per slot
@dataclass(frozen=True)
class SlotFunctions:
    """CasADi functions of one slot, all with inputs ``(rho, b_re, b_im, S_re, S_im, p)``.

    ``S_re, S_im`` are ``V_re, V_im`` (``A_s = V V^H``) for ``sensing="factor"`` and
    ``A_re, A_im`` for ``sensing="covariance"``; shapes rho (2,1), b (M,1), S (M,M),
    p (N_PARAMETERS,1). Every output is a scalar except ``secrecy_gradient`` (2,1).

    Attributes
    ----------
    secrecy_diff : casadi.Function
        R_u - R_e, bps/Hz (eqs. (achievable rates); the [.]^+ of
        `eq:secrecy_rate_from_UAV_to_user` is *not* applied, so it may be negative).
    rate_u, rate_e : casadi.Function
        R_u = log2(1 + gamma_u), R_e = log2(1 + gamma_e), bps/Hz.
    target_margin : casadi.Function
        zeta_t / (Gamma_t d_t^2) - 1, feasible when >= 0 ((13c) / (23a)).
    eavesdropper_margin : casadi.Function
        1 - zeta_e / (Gamma_e d_e^2), feasible when >= 0 ((13d) / (23b)).
    power_margin : casadi.Function
        1 - (||b||^2 + tr A_s) / P_max, feasible when >= 0 (13e).
    secrecy_gradient : casadi.Function
        d(R_u - R_e)/d rho, (2,1), bps/Hz per metre (``casadi.jacobian``); equals the paper's
        varrho_u - varrho_e (`eq:de_second_term_of_equation2`).
    all : casadi.Function
        All scalar outputs at once, in the order of `SLOT_OUTPUTS`.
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
    all: ca.Function


def _check_sensing(sensing: str) -> None:
    if sensing not in SENSING_PARAMETRIZATIONS:
        raise ValueError(f"sensing must be one of {SENSING_PARAMETRIZATIONS}, got {sensing!r}")


def slot_functions(M: int, sensing: str = "factor") -> SlotFunctions:
    """The per-slot CasADi functions for M antennas (built once, then cached).

    Parameters
    ----------
    M : int
        Number of antennas.
    sensing : {"factor", "covariance"}
        Parametrization of A_s (see the module docstring).

    Returns
    -------
    SlotFunctions
        The same object for the same ``(M, sensing)``.
    """
    _check_sensing(sensing)
    return _slot_functions(int(M), sensing)


@functools.cache
def _slot_functions(M: int, sensing: str) -> SlotFunctions:
    sym, expr = _slot_expressions(M, sensing)
    names = _input_names(sensing)
    tag = f"_{sensing}_M{M}"

    def fn(name: str, out: ca.SX) -> ca.Function:
        return ca.Function(name + tag, sym.inputs, [out], names, [name])

    grad = ca.jacobian(expr["secrecy_diff"], sym.rho).T
    return SlotFunctions(
        M=M,
        sensing=sensing,
        **{k: fn(k, v) for k, v in expr.items()},
        secrecy_gradient=fn("secrecy_gradient", grad),
        all=ca.Function("slot" + tag, sym.inputs, [expr[k] for k in SLOT_OUTPUTS], names,
                        list(SLOT_OUTPUTS)),
    )


# --------------------------------------------------------------------------- trajectories
@dataclass(frozen=True)
class TrajectoryFunctions:
    """Whole-trajectory maps over N slots (``casadi.Function.map``, scenario input shared).

    Inputs of the mapped functions: rho (2, N), b_re, b_im (M, N), S_re, S_im (M, M N) with
    slot n's matrix in columns ``n M : (n+1) M`` (see `trajectory_inputs`), p (N_PARAMETERS,).
    Each scalar per-slot quantity becomes a (1, N) row; ``secrecy_gradient`` becomes (2, N).

    Attributes
    ----------
    secrecy_diff, rate_u, rate_e, target_margin, eavesdropper_margin, power_margin,
    secrecy_gradient, all : casadi.Function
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


def trajectory_functions(M: int, N: int, sensing: str = "factor") -> TrajectoryFunctions:
    """Whole-trajectory CasADi functions for shape (M, N) (built once, then cached).

    Parameters
    ----------
    M : int
        Number of antennas.
    N : int
        Number of slots (>= 2).
    sensing : {"factor", "covariance"}

    Returns
    -------
    TrajectoryFunctions
        The same object for the same ``(M, N, sensing)``.
    """
    _check_sensing(sensing)
    if int(N) < 2:
        raise ValueError(f"N must be at least 2, got {N}")
    return _trajectory_functions(int(M), int(N), sensing)


@functools.cache
def _trajectory_functions(M: int, N: int, sensing: str) -> TrajectoryFunctions:
    slot = _slot_functions(M, sensing)
    p_index = 5  # the scenario parameter is shared by all slots

    def mapped(f: ca.Function) -> ca.Function:
        return f.map(f"{f.name()}_N{N}", "serial", N, [p_index], [])

    rho = ca.SX.sym("rho", 2, N)
    p = ca.SX.sym("p", N_PARAMETERS)
    step = rho[:, 1:] - rho[:, :-1]
    v2 = p[_IDX["v_step_m"]] ** 2
    speed = 1.0 - ca.sum1(step**2) / v2
    start = p[_IDX["start_x_m"]:_IDX["start_x_m"] + 2]
    end = p[_IDX["end_x_m"]:_IDX["end_x_m"] + 2]
    ends = ca.vertcat(rho[:, 0] - start, rho[:, N - 1] - end) / p[_IDX["v_step_m"]]
    tag = f"_N{N}"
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
        speed_margin=ca.Function("speed_margin" + tag, [rho, p], [speed], ["rho", "p"],
                                 ["speed_margin"]),
        endpoint_residual=ca.Function("endpoint_residual" + tag, [rho, p], [ends],
                                      ["rho", "p"], ["endpoint_residual"]),
    )


# --------------------------------------------------------------------------- subspace
def _csinc(y: ca.SX) -> ca.SX:
    """sin(y) / y with its Taylor series near 0 (`nlp_isac.subspace.sinc`); no 0/0."""
    y2 = y * y
    small = y2 < subspace.SINC_TAYLOR_RADIUS**2
    series = 0
    for coef in reversed(subspace.SINC_TAYLOR):
        series = series * y2 + coef
    safe = ca.if_else(small, 1.0, y)
    return ca.if_else(small, series, ca.sin(safe) / safe)


def _cdirichlet(delta: ca.SX, M: ca.SX) -> tuple[ca.SX, ca.SX]:
    """sum_{m<M} exp(j m delta) = exp(j (M-1) delta/2) M sinc(M delta/2) / sinc(delta/2),
    as (real, imaginary) parts (`nlp_isac.subspace.dirichlet_kernel`), |delta| < pi."""
    mag = M * _csinc(0.5 * M * delta) / _csinc(0.5 * delta)
    arg = 0.5 * (M - 1) * delta
    return mag * ca.cos(arg), mag * ca.sin(arg)


def _cmul(ar: ca.SX, ai: ca.SX, br: ca.SX, bi: ca.SX) -> tuple[ca.SX, ca.SX]:
    """(ar + j ai) @ (br + j bi) as (real, imaginary) parts."""
    return ar @ br - ai @ bi, ar @ bi + ai @ br


def _cherm(ar: ca.SX, ai: ca.SX, br: ca.SX, bi: ca.SX) -> tuple[ca.SX, ca.SX]:
    """(ar + j ai)^H @ (br + j bi) as (real, imaginary) parts."""
    return ar.T @ br + ai.T @ bi, ar.T @ bi - ai.T @ br


def _subspace_expressions() -> tuple[list[ca.SX], dict[str, ca.SX]]:
    """Symbols and per-slot outputs of the subspace parametrization (`subspace_slot_functions`)."""
    r = len(NODES)
    rho = ca.SX.sym("rho", 2)
    c_re, c_im = ca.SX.sym("c_re", r), ca.SX.sym("c_im", r)
    L_re, L_im = ca.SX.sym("L_re", r, r), ca.SX.sym("L_im", r, r)
    T_re, T_im = ca.SX.sym("T_re", r, r), ca.SX.sym("T_im", r, r)
    p = ca.SX.sym("p", N_PARAMETERS)
    M = ca.SX.sym("M")
    D = p[_IDX["altitude_m"]]
    d2 = [ca.sumsqr(rho - _node(p, name)) + D**2 for name in NODES]   # m^2, >= D^2 > 0
    kappa = [D / ca.sqrt(v) for v in d2]                               # cos(theta_o)
    # Gram matrix G_ij = Phi_i^H Phi_j, Dirichlet kernel of delta = pi (kappa_j - kappa_i)
    G_re, G_im = ca.SX.zeros(r, r), ca.SX.zeros(r, r)
    for i in range(r):
        G_re[i, i] = M
        for j in range(i + 1, r):
            G_re[i, j], G_im[i, j] = _cdirichlet(math.pi * (kappa[j] - kappa[i]), M)
            G_re[j, i], G_im[j, i] = G_re[i, j], -G_im[i, j]
    W_re, W_im = _cmul(G_re, G_im, T_re, T_im)          # Phi^H B, B = Phi T (row o: Phi_o^H B)
    a_re, a_im = _cmul(W_re, W_im, c_re, c_im)          # Phi_o^H b
    F_re, F_im = _cmul(W_re, W_im, L_re, L_im)          # rows: Phi_o^H B L
    H_re, H_im = _cherm(T_re, T_im, W_re, W_im)         # B^H B
    Hc_re, Hc_im = _cmul(H_re, H_im, c_re, c_im)
    HL_re, HL_im = _cmul(H_re, H_im, L_re, L_im)
    power = (ca.dot(c_re, Hc_re) + ca.dot(c_im, Hc_im)          # ||b||^2 = c^H H c
             + ca.sum1(ca.sum2(L_re * HL_re + L_im * HL_im)))  # tr A_s = tr(L^H H L)
    nodes = [(d2[o], a_re[o] ** 2 + a_im[o] ** 2, ca.sumsqr(F_re[o, :]) + ca.sumsqr(F_im[o, :]))
             for o in range(r)]
    return [rho, c_re, c_im, L_re, L_im, T_re, T_im, p, M], _slot_outputs(p, nodes, power)


#: Input names of the subspace functions, in order.
SUBSPACE_INPUTS = ("rho", "c_re", "c_im", "L_re", "L_im", "T_re", "T_im", "p", "M")


def subspace_slot_functions() -> ca.Function:
    """Per-slot outputs of the subspace parametrization, independent of M (built once).

    Inputs ``(rho (2,), c_re, c_im (3,), L_re, L_im (3, 3), T_re, T_im (3, 3), p, M)``: the
    design is ``b = B c``, ``A_s = (B L)(B L)^H`` with ``B = Phi(rho) T``, ``Phi = [Phi_u
    Phi_t Phi_e]`` (M x 3), T a fixed coordinate map (`nlp_isac.subspace.coordinate_map`).
    Every quadratic form is evaluated through the closed-form Gram matrix ``Phi^H Phi``
    (Dirichlet kernel, `nlp_isac.subspace`), so M (antennas) is a scalar *input*. Outputs: the
    `SLOT_OUTPUTS`, in order.
    """
    return _subspace_slot_function()


@functools.cache
def _subspace_slot_function() -> ca.Function:
    inputs, expr = _subspace_expressions()
    return ca.Function("slot_subspace", inputs, [expr[k] for k in SLOT_OUTPUTS],
                       list(SUBSPACE_INPUTS), list(SLOT_OUTPUTS))


def subspace_trajectory_functions(N: int) -> ca.Function:
    """`subspace_slot_functions` mapped over N slots (p and M shared; built once per N).

    Inputs rho (2, N), c_re, c_im (3, N), L_re, L_im, T_re, T_im (3, 3 N) with slot n in
    columns ``3 n : 3 (n+1)``, p, M; each output a (1, N) row.
    """
    if int(N) < 1:
        raise ValueError(f"N must be at least 1, got {N}")
    return _subspace_trajectory_function(int(N))


@functools.cache
def _subspace_trajectory_function(N: int) -> ca.Function:
    f = _subspace_slot_function()
    return f.map(f"slot_subspace_N{N}", "serial", N, [7, 8], [])


def _fixed_basis_expressions() -> tuple[list[ca.SX], dict[str, ca.SX]]:
    """Per-slot outputs for a design fixed in the span of the steering vectors at a reference
    position (`fixed_basis_slot_functions`)."""
    r = len(NODES)
    rho = ca.SX.sym("rho", 2)
    beta_re, beta_im = ca.SX.sym("beta_re", r), ca.SX.sym("beta_im", r)
    Sig_re, Sig_im = ca.SX.sym("Sigma_re", r, r), ca.SX.sym("Sigma_im", r, r)
    kappa_ref = ca.SX.sym("kappa_ref", r)
    p = ca.SX.sym("p", N_PARAMETERS)
    M = ca.SX.sym("M")
    D = p[_IDX["altitude_m"]]
    d2 = [ca.sumsqr(rho - _node(p, name)) + D**2 for name in NODES]   # m^2, >= D^2 > 0
    kappa = [D / ca.sqrt(v) for v in d2]
    nodes = []
    for o in range(r):
        # row o of C = Phi(rho)^H Phi(rho_ref): Dirichlet kernel of pi (kappa_ref_j - kappa_o)
        cr, ci = zip(*(_cdirichlet(math.pi * (kappa_ref[j] - kappa[o]), M) for j in range(r)),
                     strict=True)
        w_re, w_im = ca.horzcat(*cr), ca.horzcat(*ci)                  # (1, 3)
        a_re, a_im = _cmul(w_re, w_im, beta_re, beta_im)               # Phi_o^H b
        s_re, _ = _cmul(*_cmul(w_re, w_im, Sig_re, Sig_im), w_re.T, -w_im.T)  # w Sigma w^H
        nodes.append((d2[o], a_re**2 + a_im**2, s_re))
    power = ca.SX(0.0)   # not used: the beams are fixed in the trajectory step
    inputs = [rho, beta_re, beta_im, Sig_re, Sig_im, kappa_ref, p, M]
    return inputs, _slot_outputs(p, nodes, power)


#: Input names of the fixed-basis functions, in order.
FIXED_BASIS_INPUTS = ("rho", "beta_re", "beta_im", "Sigma_re", "Sigma_im", "kappa_ref", "p",
                      "M")


def fixed_basis_trajectory_functions(N: int) -> ca.Function:
    """Per-slot outputs (`SLOT_OUTPUTS`, each (1, N)) of fixed beams that lie in the steering
    span at reference positions: ``b = Phi(rho_ref) beta``, ``A_s = Phi(rho_ref) Sigma
    Phi(rho_ref)^H``, evaluated at the decision trajectory rho through the closed-form
    cross-Gram matrix ``Phi(rho)^H Phi(rho_ref)`` (Dirichlet kernel), so the graph does not
    depend on M (a scalar input). ``power_margin`` is 1 (unused).

    Inputs rho (2, N), beta_re, beta_im (3, N), Sigma_re, Sigma_im (3, 3 N) (slot n in columns
    ``3 n : 3 (n+1)``), kappa_ref (3, N), p, M. Built once per N.
    """
    if int(N) < 1:
        raise ValueError(f"N must be at least 1, got {N}")
    return _fixed_basis_trajectory_function(int(N))


@functools.cache
def _fixed_basis_trajectory_function(N: int) -> ca.Function:
    inputs, expr = _fixed_basis_expressions()
    f = ca.Function("slot_fixed_basis", inputs, [expr[k] for k in SLOT_OUTPUTS],
                    list(FIXED_BASIS_INPUTS), list(SLOT_OUTPUTS))
    return f.map(f"slot_fixed_basis_N{N}", "serial", N, [6, 7], [])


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
