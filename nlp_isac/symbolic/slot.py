"""The per-slot CasADi graph of the model: the steering nodes' distances and gains, fed to the
one slot algebra (`nlp_isac.model.secrecy.slot_algebra` over `nlp_isac.symbolic.ops.CASADI`).

Per slot the inputs are ``rho`` (2,) metres; ``b_re``, ``b_im`` (M, K) sqrt(W), column k
user k's beam (K = `NodeShape.users`); the sensing covariance as ``V_re, V_im`` (M, M) with
``A_s = V V^H`` (``sensing="factor"``) or ``A_re, A_im`` (``"covariance"``); ``p``
(`nlp_isac.symbolic.params`); and for shapes with error disks ``s`` (`NodeShape.n_samples`,),
the disk samples in [-1, 1]. The steering nodes are the K users,
the T targets and the eavesdropper rows: one per known eavesdropper, one per disk sample of an
uncertain one, at ``d^2 = (delta + r s)^2 + D^2 - eps^2`` with ``delta = sqrt(h^2 + eps^2)``,
``eps = DISK_SMOOTHING D`` (docs/design/symbolic.md).

Numerics: square roots only of arguments >= eps^2 > 0, magnitudes as sums of squares, every
constraint divided by its threshold (O(1) margins, feasible when >= 0). `build_slot_functions`
is cached per (M, sensing, shape).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from nlp_isac.model import secrecy
from nlp_isac.model.nodes import DISK_SMOOTHING, PAPER_SHAPE, NodeShape
from nlp_isac.symbolic.ops import CASADI
from nlp_isac.symbolic.params import Params, parameter_symbol

#: The two parametrizations of the sensing covariance.
SENSING_PARAMETRIZATIONS = ("factor", "covariance")

#: Outputs of the combined per-slot function ``SlotFunctions.all``, in order: ``rate_u``
#: (K rows, one per user), ``power_margin`` (1 row), ``target_margin`` (T rows),
#: ``secrecy_diff``, ``rate_e`` (K E rows, stream-major: row k E + r for stream k and
#: eavesdropper row r, E = `NodeShape.n_rows`), ``eavesdropper_margin`` (E rows).
SLOT_OUTPUTS: tuple[str, ...] = (
    "secrecy_diff", "rate_u", "rate_e", "target_margin", "eavesdropper_margin", "power_margin",
)


def steering_d2(rho: ca.SX, P: Params, shape: NodeShape, s: ca.SX) -> list[ca.SX]:
    """d_o^2 (m^2) of every steering node in order: users, targets, eavesdropper rows."""
    D = P["altitude_m"]
    d2 = [ca.sumsqr(rho - P.user(k)) + D**2 for k in range(shape.users)]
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
    K = shape.users
    sym = _SlotSymbols(
        rho=ca.SX.sym(names[0], 2),
        b_re=ca.SX.sym(names[1], M, K),
        b_im=ca.SX.sym(names[2], M, K),
        S_re=ca.SX.sym(names[3], M, M),
        S_im=ca.SX.sym(names[4], M, M),
        p=parameter_symbol(shape),
        s=ca.SX.sym("s", shape.n_samples),
    )
    P = Params(sym.p, shape)
    D = P["altitude_m"]
    m = ca.DM(np.arange(M, dtype=float))

    streams = [(sym.b_re[:, k], sym.b_im[:, k]) for k in range(K)]
    # diagonal sums of b_k b_k^H and A_s (`_diagonal_sums`), shared by every disk-sample row
    t_b = [_diagonal_sums(br, bi) for br, bi in streams] if shape.n_samples else None
    t_s = _diagonal_sums(sym.S_re, sym.S_im) if shape.n_samples and sensing == "factor" \
        else None

    def node(d2: ca.SX, sample: bool) -> tuple[ca.SX, tuple[ca.SX, ...], ca.SX]:
        """d_o^2 (m^2), |Phi_o^H b_k|^2 of every beam and Phi_o^H A_s Phi_o (W) of one
        steering node."""
        d = ca.sqrt(d2)                                         # safe: d2 >= D^2 - eps^2 > 0
        phase = (math.pi * D / d) * m                           # pi m cos(theta_o)
        c, s = ca.cos(phase), ca.sin(phase)
        if sample and t_b is not None:   # the trigonometric polynomial in u = D / d
            beams = tuple(_trig_gain(t, c, s) for t in t_b)
            sens = _trig_gain(t_s, c, s) if t_s is not None else \
                _sensing_form(c, s, sym.S_re, sym.S_im, sensing)
            return d2, beams, sens
        beams = tuple((c.T @ br + s.T @ bi) ** 2 + (c.T @ bi - s.T @ br) ** 2   # |Phi^H b|^2
                      for br, bi in streams)
        sens = _sensing_form(c, s, sym.S_re, sym.S_im, sensing)          # Phi^H A_s Phi, W
        return d2, beams, sens

    d2s = steering_d2(sym.rho, P, shape, sym.s)
    nodes = [node(d2, True) for d2 in d2s]
    power = ca.sumsqr(sym.b_re) + ca.sumsqr(sym.b_im) + _sensing_power(sym.S_re, sym.S_im,
                                                                       sensing)
    return sym, slot_outputs(P, shape, nodes, power)


def slot_outputs(P: Params, shape: NodeShape,
                 nodes: list[tuple[ca.SX, tuple[ca.SX, ...], ca.SX]], power: ca.SX
                 ) -> dict[str, ca.SX]:
    """The `SLOT_OUTPUTS` of one slot from ``(d_o^2, (|Phi_o^H b_k|^2 for k < K),
    Phi_o^H A_s Phi_o)`` of every steering node (m^2, W, W; users, targets, eavesdropper
    rows) and the transmit power ``sum_k ||b_k||^2 + tr A_s`` (W), by
    `nlp_isac.model.secrecy.users_algebra` (for K = 1 the single-stream `slot_algebra`,
    operation for operation): the SINR of steering vectors has the noise ``d^2 / g^2``
    (g^2 = beta0 / sigma^2)."""
    T, U = shape.targets, shape.users
    users, targets, rows = nodes[:U], nodes[U:U + T], nodes[U + T:]

    def col(items: list[tuple[ca.SX, tuple[ca.SX, ...], ca.SX]], i: int) -> ca.SX:
        return ca.vertcat(*[x[i] for x in items])

    def beam(items: list[tuple[ca.SX, tuple[ca.SX, ...], ca.SX]]) -> tuple[ca.SX, ...]:
        return tuple(ca.vertcat(*[x[1][k] for x in items]) for k in range(U))

    g2 = P["gain"] ** 2
    gamma_t = ca.vertcat(*[P.gamma_t(k) for k in range(T)])
    gamma_e = ca.vertcat(*[P.gamma_e(int(j)) for j in shape.row_owner])
    gains = secrecy.UserGains(
        signal_u=beam(users), interference_u=col(users, 2), noise_u=col(users, 0) / g2,
        signal_e=beam(rows), interference_e=col(rows, 2), noise_e=col(rows, 0) / g2,
        beam_t=beam(targets), sens_t=col(targets, 2), floor_t=gamma_t * col(targets, 0),
        beam_e=beam(rows), sens_e=col(rows, 2), cap_e=gamma_e * col(rows, 0),
        power=power, p_max=P["p_max_w"], cancels=shape.cancels)
    v = secrecy.users_algebra(gains, CASADI)
    return {k: getattr(v, k) for k in SLOT_OUTPUTS}


# --------------------------------------------------------------------------- per slot
@dataclass(frozen=True)
class SlotFunctions:
    """CasADi functions of one slot, all with inputs ``(rho, b_re, b_im, S_re, S_im, p)``
    (and ``s``, the disk samples, for a shape with disks).

    ``S_re, S_im`` are ``V_re, V_im`` (``A_s = V V^H``) for ``sensing="factor"`` and
    ``A_re, A_im`` for ``sensing="covariance"``; shapes rho (2,1), b (M,K), S (M,M),
    p (`parameter_names` (T, J),1), s (`NodeShape.n_samples`, 1). With E =
    `NodeShape.n_rows` eavesdropper rows:

    Attributes
    ----------
    secrecy_diff : casadi.Function
        (K E, 1): R_k - R_e,k per stream k and eavesdropper row (row k E + r), bps/Hz (eqs.
        (achievable rates); the [.]^+ of
        `eq:secrecy_rate_from_UAV_to_user` is *not* applied, so it may be negative).
    rate_u, rate_e : casadi.Function
        R_k = log2(1 + gamma_k) (K, 1) and R_e,k = log2(1 + gamma_e,k) (K E, 1), bps/Hz.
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


def check_sensing(sensing: str) -> None:
    if sensing not in SENSING_PARAMETRIZATIONS:
        raise ValueError(f"sensing must be one of {SENSING_PARAMETRIZATIONS}, got {sensing!r}")


@functools.cache
def build_slot_functions(M: int, sensing: str, shape: NodeShape) -> SlotFunctions:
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
