"""The joint NLP's derivatives (gradient of f, Jacobian of g, Hessian of the Lagrangian), built
per slot so that their build does not grow with N.

Inputs: the NLP's decision and parameter symbols ``x``, ``p`` (CasADi SX); the
model at one slot ``slot`` and the arguments ``args`` with which its map over N slots gives the
slot outputs (each input either shared by every slot, or (rows, c N) with slot n in columns
``c n : c (n+1)``); f and g written over symbols ``outputs`` (output k of the map, (rows_k, N))
in place of the slot outputs. Output: the ``casadi.nlpsol`` options ``grad_f`` (``(x, p) -> (f,
grad f)``, dense), ``jac_g`` (``(x, p) -> (g, dg/dx)``) and ``hess_lag`` (``(x, p, lam_f, lam_g)
-> triu(H)``, H (n_x, n_x) of ``lam_f f + lam_g^T g``), or ``{}`` where the structure below does
not hold (nlpsol then makes its own from the whole graph).

Structure (checked): (f, g) = G O + (terms of x alone), with O the slot outputs and G free of x
and O, and every argument affine in x (slot n's x-dependent entries ``d_n = J_n x + ...``, J_n
free of x). Then ``d(f, g)/dx = G blockdiag(dO_n/dd_n) J + d(f, g)/dx|_O`` and
``H = J^T blockdiag(H_n) J + d^2 (lam . (f, g))/dx^2|_O``, with ``H_n`` the Hessian of ``w_n .
O_n(d_n)`` (``w = G^T lam``, slot n's part): one SX Jacobian and one SX Hessian of one slot,
mapped over the N slots (``casadi.Function.map``) and assembled in MX. CasADi's own Hessian
of the whole N-slot graph costs a symbolic sweep per colour over all N slots (5.3 s of a 5.5 s
build at N = 192); these the sweeps of one slot (1.0 s in all at N = 192). The values agree with
CasADi's to rounding (tests/test_joint_derivatives.py).
"""

from __future__ import annotations

import casadi as ca

from nlp_isac.backends.compiled import compiled

__all__ = ["slot_derivatives"]


def _columns(sp_N: ca.Sparsity, sp_1: ca.Sparsity, N: int) -> int | None:
    """Columns per slot of an input of the map (None: shared; -1: neither)."""
    if sp_N.size1() != sp_1.size1():
        return -1
    if sp_N.size2() == sp_1.size2() and N > 1:
        return None
    return sp_1.size2() if sp_N.size2() == N * sp_1.size2() else -1


def slot_derivatives(x: ca.SX, p: ca.SX, slot: ca.Function, N: int, args: list[ca.SX],
                     outputs: list[ca.SX], f_outer: ca.SX, g_outer: ca.SX
                     ) -> dict[str, ca.Function]:
    """``grad_f``, ``jac_g`` and ``hess_lag`` of the NLP (module docstring) as the options of
    ``casadi.nlpsol``, or ``{}`` where their structure does not hold. The values of f and g
    that ``grad_f`` and ``jac_g`` give beside the derivatives are ``G O + ...`` (equal to the
    NLP's to rounding; IPOPT takes its values from the NLP itself).

    ``slot``: the model at one slot (inputs and outputs of one slot's shapes); ``args``: the
    arguments of its map over ``N`` slots; ``outputs``: SX symbols (rows_k, N) of the map's
    outputs, over which ``f_outer`` and ``g_outer`` (SX of x, p and ``outputs``) write the
    NLP's objective and rows.
    """
    if slot.n_in() != len(args) or slot.n_out() != len(outputs):
        return {}
    cols = [_columns(a.sparsity(), slot.sparsity_in(i), N) for i, a in enumerate(args)]
    if any(c == -1 for c in cols):
        return {}
    moving = [i for i, a in enumerate(args) if ca.depends_on(a, x)]
    if not moving or any(cols[i] is None for i in moving):
        return {}
    # the slot outputs, slot-major; f and g linear in them with coefficients free of x
    every_output = ca.vertcat(*[ca.vertcat(*[ca.vec(o[:, n]) for o in outputs])
                                for n in range(N)])
    n_o = int(every_output.shape[0]) // N
    fg = ca.vertcat(f_outer, g_outer)
    G = ca.jacobian(fg, every_output)                     # (1 + n_g, n_o N)
    D = ca.jacobian(fg, x)                                # the direct part, free of outputs
    if ca.depends_on(G, ca.vertcat(x, every_output)) or ca.depends_on(D, every_output):
        return {}
    # slot n's x-dependent arguments, slot-major, and their (constant) Jacobian in x
    d_all = ca.vertcat(*[ca.vertcat(*[ca.vec(args[i][:, cols[i] * n:cols[i] * (n + 1)])
                                      for i in moving]) for n in range(N)])
    J = ca.jacobian(d_all, x)
    if ca.depends_on(J, x):
        return {}
    # only the entries that x moves in some slot (e.g. not the upper triangle of a factor)
    per_slot = int(d_all.shape[0]) // N
    used = sorted({r % per_slot for r in J.sparsity().row()})
    J = J[[n * per_slot + r for n in range(N) for r in used], :]
    nd = len(used)
    # one slot's Jacobian of its outputs and Hessian of their weighted sum in those entries,
    # mapped over the slots (compiled where the cache has them: `nlp_isac.backends.compiled`)
    syms = [ca.SX.sym(f"a{i}", slot.sparsity_in(i)) for i in range(slot.n_in())]
    o = ca.vertcat(*[ca.vec(v) for v in slot.call(syms)])
    d = ca.vertcat(*[ca.vec(syms[i]) for i in moving])[used]
    w = ca.SX.sym("w", n_o)
    shared = [i for i, c in enumerate(cols) if c is None]
    jac_map = compiled(ca.Function("slot_jac", syms, [o, ca.jacobian(o, d)])).map(
        "slot_jac_map", "serial", N, shared, [])
    hess = ca.Function("slot_hess", [*syms, w], [ca.hessian(ca.dot(w, o), d)[0]])
    hess_map = compiled(hess).map("slot_hess_map", "serial", N, shared, [])
    lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", g_outer.shape[0])
    lam = ca.vertcat(lam_f, lam_g)
    outer_hess = ca.jacobian(ca.mtimes(D.T, lam), x)     # d^2 (lam . fg) / dx^2 at fixed outputs
    # the assembly in MX
    X, P = ca.MX.sym("x", x.sparsity()), ca.MX.sym("p", p.sparsity())
    lf, lg = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g_outer.shape[0])
    args_mx = ca.Function("slot_args", [x, p], args).call([X, P])
    G_mx, J_mx = ca.Function("slot_linear", [p], [G, J]).call([P])
    D_mx = ca.Function("direct_jac", [x, p], [D]).call([X, P])[0]
    # (f, g) = G O + their terms of x alone (the outputs at zero); O and its Jacobian per slot
    fg_0 = ca.substitute(fg, every_output, ca.DM.zeros(every_output.shape))
    fg_0_mx = ca.Function("direct_fg", [x, p], [fg_0]).call([X, P])[0]
    O_mx, jacobians = jac_map.call(args_mx)
    fg_mx = ca.mtimes(G_mx, ca.vec(O_mx)) + fg_0_mx   # O (n_o, N): slot-major, as G's columns
    B = ca.diagcat(*ca.horzsplit(jacobians, nd))                      # (n_o N, nd N)
    full = ca.mtimes(G_mx, ca.mtimes(B, J_mx)) + D_mx                 # d(f, g)/dx
    weights = ca.reshape(ca.mtimes(G_mx.T, ca.vertcat(lf, lg)), n_o, N)
    Hb = ca.diagcat(*ca.horzsplit(hess_map.call([*args_mx, weights])[0], nd))
    Ho = ca.Function("outer_hess", [x, p, lam_f, lam_g], [outer_hess]).call([X, P, lf, lg])[0]
    H = ca.mtimes(ca.mtimes(J_mx.T, Hb), J_mx) + Ho
    return {
        "grad_f": ca.Function("nlp_grad_f", [X, P], [fg_mx[0], ca.densify(full[0, :].T)],
                              ["x", "p"], ["f", "grad_f_x"]),
        "jac_g": ca.Function("nlp_jac_g", [X, P], [fg_mx[1:], full[1:, :]], ["x", "p"],
                             ["g", "jac_g_x"]),
        "hess_lag": ca.Function("nlp_hess_l", [X, P, lf, lg], [ca.triu(H)],
                                ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
    }
