"""The per-slot Hessian of the joint NLP's Lagrangian (`nlp_isac.methods.joint.hessian`) against
CasADi's own Hessian of the whole graph, for every parameterization and graph option."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from nlp_isac import symbolic
from nlp_isac.backends import ipopt
from nlp_isac.core.scenario import Scenario, paper_scenario
from nlp_isac.methods.joint import build, hessian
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
def test_per_slot_hessian_matches_casadis_whole_graph_hessian(case: str) -> None:
    graph, sc = _graph(case)
    ours = graph.derivatives.get("hess_lag")
    assert ours is not None, "the per-slot Hessian applies to every graph of the toolkit"
    reference = ipopt.nlpsol("reference", graph.nlp, ipopt.cache_key(None)
                             ).get_function("nlp_hess_l")
    assert ours.sparsity_out(0) == reference.sparsity_out(0)   # the same rows for IPOPT
    for seed in range(3):
        args = _point(graph, sc, seed)
        got = np.asarray(ca.DM(ours(*args)).full())
        want = np.asarray(ca.DM(reference(*args)).full())
        # the same terms summed in another order: the trajectory's entries (z, z) are sums
        # of second derivatives in rho of every row, scaled by V_max^2, that cancel to about
        # 1e-6 of their terms (seen: 5e-10 of such an entry, 1e-11 of the matrix's largest);
        # a wrong term would be off by its own size
        scale = np.abs(want).max()
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-10 * scale)


def test_a_lagrangian_nonlinear_in_the_slot_outputs_is_left_to_casadi() -> None:
    """The structure the per-slot Hessian needs (outer part linear in the outputs) is checked,
    not assumed: with a product of two outputs it declines."""
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 1)
    rho = ca.reshape(x, 1, 2)
    a = ca.SX.sym("a", 1, 1)
    slot = ca.Function("slot", [a], [a**2, ca.sin(a)])
    outs = [ca.SX.sym("o0", 1, 2), ca.SX.sym("o1", 1, 2)]
    lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", 0)
    linear = lam_f * (ca.sum2(outs[0]) + ca.sum2(outs[1]))
    assert hessian.slot_separable_hessian(x, p, slot, 2, [rho], outs, linear, lam_f,
                                          lam_g) is not None
    product = lam_f * ca.sum2(outs[0] * outs[1])
    assert hessian.slot_separable_hessian(x, p, slot, 2, [rho], outs, product, lam_f,
                                          lam_g) is None
    # an argument not affine in x
    assert hessian.slot_separable_hessian(x, p, slot, 2, [rho**2], outs, linear, lam_f,
                                          lam_g) is None
