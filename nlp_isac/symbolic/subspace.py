"""The per-slot graph in the steering subspace (`nlp_isac.model.subspace`): designs as
coordinates in ``B = Phi(rho) T R^{-1}`` (orthonormal at rho), every form through the
closed-form Gram matrix (the Dirichlet kernel of `nlp_isac.model.kernels` over CasADi ops), so
M is a scalar input and the graph does not grow with it; the hybrid form holds part of the
basis fixed in C^M. Built once per (N, node shape); outputs the `SLOT_OUTPUTS`.
"""

from __future__ import annotations

import functools
import math

import casadi as ca

from nlp_isac.model import kernels, subspace
from nlp_isac.model.nodes import PAPER_SHAPE, NodeShape
from nlp_isac.symbolic.ops import CASADI
from nlp_isac.symbolic.params import Params, parameter_symbol
from nlp_isac.symbolic.slot import SLOT_OUTPUTS, slot_outputs, steering_d2


def cdirichlet(delta: ca.SX, M: ca.SX) -> tuple[ca.SX, ca.SX]:
    """sum_{m<M} exp(j m delta) as (real, imaginary) parts, |delta| < pi
    (`nlp_isac.model.kernels.dirichlet_parts` over CasADi ops)."""
    return kernels.dirichlet_parts(delta, M, CASADI)


def cmul(ar: ca.SX, ai: ca.SX, br: ca.SX, bi: ca.SX) -> tuple[ca.SX, ca.SX]:
    """(ar + j ai) @ (br + j bi) as (real, imaginary) parts."""
    return ar @ br - ai @ bi, ar @ bi + ai @ br


def cherm(ar: ca.SX, ai: ca.SX, br: ca.SX, bi: ca.SX) -> tuple[ca.SX, ca.SX]:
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
    r, K = shape.n_steering, shape.users
    rho = ca.SX.sym("rho", 2)
    c_re, c_im = ca.SX.sym("c_re", r, K), ca.SX.sym("c_im", r, K)     # column k: user k
    L_re, L_im = ca.SX.sym("L_re", r, r), ca.SX.sym("L_im", r, r)
    T_re, T_im = ca.SX.sym("T_re", r, r), ca.SX.sym("T_im", r, r)
    p = parameter_symbol(shape)
    M = ca.SX.sym("M")
    s = ca.SX.sym("s", shape.n_samples)
    P = Params(p, shape)
    D = P["altitude_m"]
    d2 = steering_d2(rho, P, shape, s)                                # m^2, > 0
    kappa = [D / ca.sqrt(v) for v in d2]                               # cos(theta_o)
    # Gram matrix G_ij = Phi_i^H Phi_j, Dirichlet kernel of delta = pi (kappa_j - kappa_i)
    G_re, G_im = ca.SX.zeros(r, r), ca.SX.zeros(r, r)
    for i in range(r):
        G_re[i, i] = M
        for j in range(i + 1, r):
            G_re[i, j], G_im[i, j] = cdirichlet(math.pi * (kappa[j] - kappa[i]), M)
            G_re[j, i], G_im[j, i] = G_re[i, j], -G_im[i, j]
    W_re, W_im = cmul(G_re, G_im, T_re, T_im)          # Phi^H B, B = Phi T (row o: Phi_o^H B)
    H_re, H_im = cherm(T_re, T_im, W_re, W_im)         # B^H B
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
                C_re[i, j], C_im[i, j] = cdirichlet(math.pi * (kappa_ref[j] - kappa[i]), M)
                if j > i:
                    R_re[i, j], R_im[i, j] = cdirichlet(
                        math.pi * (kappa_ref[j] - kappa_ref[i]), M)
                    R_re[j, i], R_im[j, i] = R_re[i, j], -R_im[i, j]
        Wf_re, Wf_im = cmul(C_re, C_im, Tf_re, Tf_im)   # Phi(rho)^H Phi(rho_ref) T_f
        Rf_re, Rf_im = cmul(R_re, R_im, Tf_re, Tf_im)
        X_re, X_im = cherm(T_re, T_im, Wf_re, Wf_im)    # T^H Phi^H Phi_ref T_f
        Y_re, Y_im = cherm(Tf_re, Tf_im, Rf_re, Rf_im)  # T_f^H G_ref T_f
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
    a_re, a_im = cmul(W_re, W_im, c_re, c_im)          # Phi_o^H b_k (row o, column k)
    F_re, F_im = cmul(W_re, W_im, L_re, L_im)          # rows: Phi_o^H B L
    used = ca.vertcat(*[1.0 - v for v in unused])       # B^H B = diag(used)
    c2 = c_re ** 2 + c_im ** 2 if K == 1 else ca.sum2(c_re ** 2 + c_im ** 2)
    power = (ca.dot(used, c2)                           # sum_k ||b_k||^2 = ||c_k||^2 (used)
             + ca.dot(used, ca.sum2(L_re ** 2 + L_im ** 2)))   # tr A_s = ||L||_F^2 (used rows)
    nodes = [(d2[o], tuple(a_re[o, k] ** 2 + a_im[o, k] ** 2 for k in range(K)),
              ca.sumsqr(F_re[o, :]) + ca.sumsqr(F_im[o, :])) for o in range(r)]
    return inputs, slot_outputs(P, shape, nodes, power)


#: Input names of the subspace functions, in order (then ``s`` for a shape with disks).
SUBSPACE_INPUTS = ("rho", "c_re", "c_im", "L_re", "L_im", "T_re", "T_im", "p", "M")


def subspace_slot_functions(shape: NodeShape = PAPER_SHAPE) -> ca.Function:
    """Per-slot outputs of the subspace parametrization, independent of M (built once per
    node shape).

    With K = `NodeShape.n_steering` steering nodes and U = `NodeShape.users` users, inputs
    ``(rho (2,), c_re, c_im (K, U), L_re, L_im (K, K), T_re, T_im (K, K), p, M[, s])``:
    the design is ``b_u = B c_u`` (column u of c),
    ``A_s = (B L)(B L)^H`` with ``B = Phi(rho) T R^{-1}``, ``Phi = [Phi_u Phi_t... Phi_e...]``
    (M x K, every steering node of the shape, disk samples included), T a fixed coordinate
    map (`nlp_isac.model.subspace.coordinate_map`; its columns beyond the rank, at most M, are
    zero) and R the Cholesky factor of ``T^H Phi^H Phi T`` at rho, so that B is orthonormal
    at every rho (`nlp_isac.model.subspace.orthonormalized`) and the power is ``||c||^2 +
    ||L||_F^2`` on the used coordinates (``sum_u ||c_u||^2`` for U users). Every quadratic
    form is evaluated through the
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

    Inputs rho (2, N), c_re, c_im (K, U N) (user u of slot n in column ``U n + u``), L_re,
    L_im, T_re, T_im (K, K N) with slot n in columns ``K n : K (n+1)``, p, M[, s
    (n_samples, N)]; each output a (rows, N) matrix.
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
