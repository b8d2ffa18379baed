"""The per-slot derivatives of the joint NLP (`nlp_isac.methods.joint.derivatives`: the gradient of
f, the Jacobian of g, the Hessian of the Lagrangian) against CasADi's own of the whole graph,
for every parameterization and graph option."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from nlp_isac import symbolic
from nlp_isac.backends import ipopt
from nlp_isac.core.scenario import Scenario, paper_scenario
from nlp_isac.methods.joint import build, derivatives
from nlp_isac.model import nodes

PAPER = paper_scenario()
DISKS = dataclasses.replace(PAPER, target_m=((250.0, 480.0), (320.0, 455.0)),
                            gamma_t=(1e-6, 0.8e-6), eavesdropper_m=((350.0, 500.0),
                                                                   (215.0, 585.0)),
                            gamma_e=(1e-6, 1e-6), eavesdropper_error_m=(0.0, 5.0))
USERS = dataclasses.replace(PAPER, user_m=((250.0, 520.0), (330.0, 560.0)),
                            eavesdropper_cancels_streams=True)
ENERGY = dataclasses.replace(PAPER, energy_budget_j=3000.0)
# scenario, (M, N, caps, fixed trajectory, parameterization, energy, bands, hybrid, fair)
CASES = {
    "full": (PAPER, (4, 4, True, False, "full", False, (), False, False)),
    "subspace": (PAPER, (0, 4, True, False, "subspace", False, (), False, False)),
    "no caps": (PAPER, (0, 4, False, False, "subspace", False, (), False, False)),
    "fixed": (PAPER, (0, 3, True, True, "subspace", False, (), False, False)),
    "tangent": (PAPER, (0, 4, True, False, "tangent", False, (), False, False)),
    "hybrid": (PAPER, (0, 4, True, False, "subspace", False, (), True, False)),
    "energy": (ENERGY, (0, 5, True, False, "subspace", True, (), False, False)),
    "bands, disks": (DISKS, (0, 4, True, False, "subspace", False, ((0, 0), (1, 1)), False,
                             False)),
    "full, disks": (DISKS, (3, 4, True, False, "full", False, (), False, False)),
    "users": (USERS, (0, 4, True, False, "subspace", False, (), False, False)),
    "users, min": (USERS, (0, 4, True, False, "subspace", False, (), False, True)),
}


def _graph(case: str) -> tuple[build._Graph, Scenario]:
    sc, (M, N, caps, fixed, param, energy, bands, hybrid, fair) = CASES[case]
    shape = nodes.node_shape(sc, 3)
    return build._graph(M, N, caps, fixed, param, shape, energy, bands, hybrid, fair), sc


def _point(graph: build._Graph, sc: Scenario, seed: int) -> list:
    """(x, p, lam_f, lam_g): the scenario's parameters, the straight line as reference, a
    random design of O(1) coordinates, coordinate maps of rank 3 near the identity, random
    multipliers."""
    rng = np.random.default_rng(seed)
    blocks = graph.layout.p
    N = graph.layout.N
    values = {"scenario": symbolic.scenario_parameters(sc), "sqrt_p_max": 1.0,
              "rho_ref": np.linspace(sc.start_m, sc.end_m, N), "antennas": 4.0}
    for name in blocks:
        if name not in values:
            shape = blocks.shape(name)
            values[name] = 0.2 * rng.uniform(-1.0, 1.0, shape)
            if name in ("T_re", "T_im", "Tf_re", "Tf_im"):
                # a map of rank 3 (the other directions dropped, as
                # `nlp_isac.model.subspace.coordinate_map` drops the ones that nearly
                # coincide: disk samples a few metres apart), near the identity
                T = np.zeros(shape)
                T[:, :3, :3] = values[name][:, :3, :3] + (name == "T_re") * np.eye(3)
                values[name] = T
    nx, n_g = int(graph.nlp["x"].shape[0]), int(graph.nlp["g"].shape[0])
    values = {k: v for k, v in values.items() if k in blocks}
    return [0.3 * rng.standard_normal(nx), blocks.pack(values), 0.7, rng.standard_normal(n_g)]


@pytest.mark.parametrize("case", list(CASES))
def test_per_slot_derivatives_match_casadis_whole_graph_ones(case: str) -> None:
    graph, sc = _graph(case)
    assert set(graph.derivatives) == {"grad_f", "jac_g", "hess_lag"}, \
        "the per-slot derivatives apply to every graph of the toolkit"
    solver = ipopt.nlpsol("reference", graph.nlp, ipopt.cache_key(None))
    for key, name in (("grad_f", "nlp_grad_f"), ("jac_g", "nlp_jac_g"),
                      ("hess_lag", "nlp_hess_l")):
        ours, reference = graph.derivatives[key], solver.get_function(name)
        # the same structure for IPOPT
        assert [ours.sparsity_out(i) for i in range(ours.n_out())] == \
            [reference.sparsity_out(i) for i in range(reference.n_out())], key
        for seed in range(3):
            args = _point(graph, sc, seed)[:ours.n_in()]
            for got, want in zip(ours.call(args), reference.call(args), strict=True):
                got, want = np.asarray(ca.DM(got).full()), np.asarray(ca.DM(want).full())
                # the same terms summed in another order: the trajectory's entries (z, z)
                # of the Hessian are sums of second derivatives in rho of every row, scaled
                # by V_max^2, that cancel to about 1e-6 of their terms (seen: 5e-10 of such
                # an entry, 1e-11 of the matrix's largest); a wrong term would be off by its
                # own size
                scale = max(np.abs(want).max(), 1.0)
                np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-10 * scale,
                                           err_msg=key)


def test_a_problem_nonlinear_in_the_slot_outputs_is_left_to_casadi() -> None:
    """The structure the per-slot derivatives need (f and g linear in the slot outputs, the
    slot arguments affine in x) is checked, not assumed."""
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 1)
    rho = ca.reshape(x, 1, 2)
    a = ca.SX.sym("a", 1, 1)
    slot = ca.Function("slot", [a], [a**2, ca.sin(a)])
    outs = [ca.SX.sym("o0", 1, 2), ca.SX.sym("o1", 1, 2)]

    def built(f_o: ca.SX, arg: ca.SX) -> dict:
        return derivatives.slot_derivatives(x, p, slot, 2, [arg], outs, f_o, ca.SX(0, 1))

    linear = ca.sum2(outs[0]) + p * ca.sum2(outs[1]) + ca.sumsqr(x)
    found = built(linear, rho)
    assert set(found) == {"grad_f", "jac_g", "hess_lag"}
    # the per-slot Hessian at x = (0.3, -0.2): 2 + sin''(x_n) p + 2 on the diagonal
    H = np.asarray(ca.DM(found["hess_lag"]([0.3, -0.2], [1.5], 1.0, ca.DM(0, 1))).full())
    np.testing.assert_allclose(H, np.diag(4.0 - 1.5 * np.sin([0.3, -0.2])), rtol=1e-14)
    assert built(ca.sum2(outs[0] * outs[1]), rho) == {}     # a product of outputs
    assert built(ca.sum2(outs[0]) * x[0], rho) == {}        # a weight that moves with x
    assert built(linear, rho**2) == {}                      # an argument not affine in x
