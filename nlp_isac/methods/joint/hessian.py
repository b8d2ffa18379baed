"""The Hessian of the joint NLP's Lagrangian, built per slot so that its build does not grow
with N.

Inputs: the NLP's decision and parameter symbols ``x``, ``p`` (CasADi SX); the per-slot
function of the model at one slot ``slot`` and the arguments ``args`` with which its map over N
slots gives the slot outputs (each input either shared by every slot, or (rows, c N) with slot
n in columns ``c n : c (n+1)``); and the Lagrangian's outer part ``outer``: ``lam_f f + lam_g^T
g`` written over symbols ``outputs`` (output k of the map, (rows_k, N)) in place of the slot
outputs. Output: ``hess_lag``, the ``casadi.nlpsol`` option (``(x, p, lam_f, lam_g) ->
triu(H)``, H (n_x, n_x)), or None where the structure below does not hold (nlpsol then builds
its own from the whole graph).

With ``outer`` linear in the slot outputs (weights W_k = d outer / d O_k free of x and of the
outputs) and every argument affine in x (``d_n = J_n x + ...``, J_n free of x),
``H = sum_n J_n^T H_n J_n + d^2 outer / dx^2``, with ``H_n`` the Hessian of ``sum_k W_k[:, n] .
slot_k(d_n, q_n)`` in slot n's x-dependent arguments: one SX Hessian of one slot, mapped over
the N slots (``casadi.Function.map``) and assembled in MX. CasADi's own Hessian of the whole
N-slot graph costs a symbolic sweep per colour over all N slots (5 s at N = 192); this one the
sweeps of one slot. The values agree with CasADi's to rounding (tests/test_joint_hessian.py).
"""

from __future__ import annotations

import casadi as ca

__all__ = ["slot_separable_hessian"]


def _columns(sp_N: ca.Sparsity, sp_1: ca.Sparsity, N: int) -> int | None:
    """Columns per slot of an input of the map (None: shared; -1: neither)."""
    if sp_N.size1() != sp_1.size1():
        return -1
    if sp_N.size2() == sp_1.size2() and N > 1:
        return None
    return sp_1.size2() if sp_N.size2() == N * sp_1.size2() else -1


def slot_separable_hessian(x: ca.SX, p: ca.SX, slot: ca.Function, N: int, args: list[ca.SX],
                           outputs: list[ca.SX], outer: ca.SX, lam_f: ca.SX, lam_g: ca.SX
                           ) -> ca.Function | None:
    """``hess_lag`` of the NLP (module docstring), or None where its structure does not hold.

    ``slot``: the model at one slot (inputs and outputs of one slot's shapes); ``args``: the
    arguments of its map over ``N`` slots; ``outputs``: SX symbols (rows_k, N) of the map's
    outputs, over which ``outer`` (an SX scalar of x, p, ``outputs``, ``lam_f``, ``lam_g``) is
    written.
    """
    if slot.n_in() != len(args) or slot.n_out() != len(outputs):
        return None
    every_output = ca.vertcat(*[ca.vec(o) for o in outputs])
    cols = [_columns(a.sparsity(), slot.sparsity_in(i), N) for i, a in enumerate(args)]
    if any(c == -1 for c in cols):
        return None
    moving = [i for i, a in enumerate(args) if ca.depends_on(a, x)]
    if not moving or any(cols[i] is None for i in moving):
        return None
    # weights of the slot outputs in the Lagrangian: constant in x and in the outputs
    weights = [ca.reshape(ca.gradient(outer, ca.vec(o)), o.shape[0], o.shape[1])
               for o in outputs]
    W = ca.vertcat(*[ca.vec(w) for w in weights])
    if ca.depends_on(W, ca.vertcat(x, every_output)):
        return None
    outer_hess = ca.hessian(outer, x)[0]
    if ca.depends_on(outer_hess, every_output):
        return None
    # slot n's x-dependent arguments, slot-major, and their (constant) Jacobian in x
    d_all = ca.vertcat(*[ca.vertcat(*[ca.vec(args[i][:, cols[i] * n:cols[i] * (n + 1)])
                                      for i in moving]) for n in range(N)])
    J = ca.jacobian(d_all, x)
    if ca.depends_on(J, x):
        return None
    # only the entries that x moves in some slot (e.g. not the upper triangle of a factor)
    per_slot = int(d_all.shape[0]) // N
    used = sorted({r % per_slot for r in J.sparsity().row()})
    J = J[[n * per_slot + r for n in range(N) for r in used], :]
    # one slot's Hessian of its weighted outputs in those entries, mapped over the slots
    syms = [ca.SX.sym(f"a{i}", slot.sparsity_in(i)) for i in range(slot.n_in())]
    wsyms = [ca.SX.sym(f"w{k}", slot.sparsity_out(k)) for k in range(slot.n_out())]
    outs = slot.call(syms)
    lag = sum(ca.dot(ca.vec(w), ca.vec(o)) for w, o in zip(wsyms, outs, strict=True))
    d = ca.vertcat(*[ca.vec(syms[i]) for i in moving])[used]
    nd = len(used)
    h = ca.Function("slot_hess", syms + wsyms, [ca.hessian(lag, d)[0]])
    shared = [i for i, c in enumerate(cols) if c is None]
    h_map = h.map("slot_hess_map", "serial", N, shared, [])
    # the assembly in MX: H = J^T blockdiag(H_1 .. H_N) J + d^2 outer / dx^2
    X, P = ca.MX.sym("x", x.sparsity()), ca.MX.sym("p", p.sparsity())
    lf, lg = ca.MX.sym("lam_f", lam_f.sparsity()), ca.MX.sym("lam_g", lam_g.sparsity())
    args_mx = ca.Function("slot_args", [x, p], args).call([X, P])
    w_mx = ca.Function("slot_weights", [p, lam_f, lam_g], weights).call([P, lf, lg])
    blocks = h_map.call(args_mx + w_mx)[0]                          # (nd, nd N)
    Hb = ca.diagcat(*ca.horzsplit(blocks, nd))
    J_mx = ca.Function("slot_jac", [p], [J]).call([P])[0]
    Ho = ca.Function("outer_hess", [x, p, lam_f, lam_g], [outer_hess]).call([X, P, lf, lg])[0]
    H = ca.mtimes(ca.mtimes(J_mx.T, Hb), J_mx) + Ho
    return ca.Function("nlp_hess_l", [X, P, lf, lg], [ca.triu(H)],
                       ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
