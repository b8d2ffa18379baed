"""Per-slot graphs of designs in a basis fixed at a reference position: the tangent basis
(steering vectors and their derivatives in kappa, `tangent_trajectory_functions`) and the
steering span (`fixed_basis_trajectory_functions`), through the closed-form cross kernels, so
M is a scalar input. Built once per (N, node shape).
"""

from __future__ import annotations

import functools
import math

import casadi as ca

from nlp_isac.model.nodes import PAPER_SHAPE, NodeShape
from nlp_isac.symbolic.params import Params, parameter_symbol
from nlp_isac.symbolic.slot import SLOT_OUTPUTS, slot_outputs, steering_d2
from nlp_isac.symbolic.subspace import SUBSPACE_INPUTS, cdirichlet, cmul


def _reference_geometry(rho: ca.SX, shape: NodeShape
                        ) -> tuple[ca.SX, ca.SX, ca.SX, Params, list[ca.SX], list[ca.SX]]:
    """The symbols p, M, s of a per-slot function whose basis is fixed at a reference
    position, with the named parameters, ``d_o^2`` and ``kappa_o = D / d_o`` of every steering
    node at rho."""
    p = parameter_symbol(shape)
    M = ca.SX.sym("M")
    s = ca.SX.sym("s", shape.n_samples)
    P = Params(p, shape)
    d2 = steering_d2(rho, P, shape, s)
    return p, M, s, P, d2, [P["altitude_m"] / ca.sqrt(v) for v in d2]


@functools.cache
def _kernel_with_derivative() -> ca.Function:
    """``(delta, M) -> (Re D, Im D, Re D', Im D')``: the Dirichlet kernel D(delta) =
    sum_{m<M} exp(j m delta) (`cdirichlet`) and its derivative D'(delta) = sum_m j m
    exp(j m delta), by symbolic differentiation of the closed form (no 0/0)."""
    delta, M = ca.SX.sym("delta"), ca.SX.sym("M")
    re, im = cdirichlet(delta, M)
    return ca.Function("dirichlet_d", [delta, M],
                       [re, im, ca.jacobian(re, delta), ca.jacobian(im, delta)])


def _tangent_expressions(shape: NodeShape) -> tuple[list[ca.SX], dict[str, ca.SX]]:
    """Symbols and per-slot outputs of the fixed tangent basis (`tangent_trajectory_functions`)."""
    K, U = shape.n_steering, shape.users
    r = 2 * K
    rho = ca.SX.sym("rho", 2)
    c_re, c_im = ca.SX.sym("c_re", r, U), ca.SX.sym("c_im", r, U)     # column u: user u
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
    W_re, W_im = cmul(X_re, X_im, T_re, T_im)          # row o: Phi_o^H Q, Q = G T
    a_re, a_im = cmul(W_re, W_im, c_re, c_im)          # Phi_o^H b_u (row o, column u)
    F_re, F_im = cmul(W_re[:, :K], W_im[:, :K], L_re, L_im)   # rows: Phi_o^H Q_K L
    power = ca.sumsqr(c_re) + ca.sumsqr(c_im) + ca.sumsqr(L_re) + ca.sumsqr(L_im)  # Q^H Q = I
    nodes = [(d2[o], tuple(a_re[o, u] ** 2 + a_im[o, u] ** 2 for u in range(U)),
              ca.sumsqr(F_re[o, :]) + ca.sumsqr(F_im[o, :])) for o in range(K)]
    inputs = [rho, c_re, c_im, L_re, L_im, T_re, T_im, p, M] + \
        ([s] if shape.n_samples else []) + [kappa_ref]
    return inputs, slot_outputs(P, shape, nodes, power)


def tangent_trajectory_functions(N: int, shape: NodeShape = PAPER_SHAPE) -> ca.Function:
    """Per-slot outputs (`SLOT_OUTPUTS`, each (rows, N)) of designs in a fixed tangent basis.

    The design is ``b = Q c``, ``A_s = (Q_K L)(Q_K L)^H`` (Q_K: the first K columns of Q, the
    steering directions) with ``Q = G(rho_ref) T`` orthonormal
    (`nlp_isac.model.subspace.tangent_map`): G the K steering vectors at the reference position
    and their derivatives in kappa (2K generators, K = `NodeShape.n_steering`), fixed in C^M
    while rho moves. Every form ``Phi_o(rho)^H Q`` comes from the closed-form cross kernels
    D and D' (`nlp_isac.model.subspace`), so the graph does not depend on M (a scalar input), and
    the power is ``||c||^2 + ||L||_F^2``. Inputs rho (2, N), c_re, c_im (2K, U N) (U =
    `NodeShape.users` beams, user u of slot n in column ``U n + u``), L_re, L_im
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
        cr, ci = zip(*(cdirichlet(math.pi * (kappa_ref[j] - kappa[o]), M) for j in range(r)),
                     strict=True)
        w_re, w_im = ca.horzcat(*cr), ca.horzcat(*ci)                  # (1, K)
        a_re, a_im = cmul(w_re, w_im, beta_re, beta_im)               # Phi_o^H b
        s_re, _ = cmul(*cmul(w_re, w_im, Sig_re, Sig_im), w_re.T, -w_im.T)  # w Sigma w^H
        nodes.append((d2[o], (a_re**2 + a_im**2,), s_re))
    power = ca.SX(0.0)   # not used: the beams are fixed in the trajectory step
    inputs = [rho, beta_re, beta_im, Sig_re, Sig_im, kappa_ref, p, M] + \
        ([s] if shape.n_samples else [])
    return inputs, slot_outputs(P, shape, nodes, power)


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
