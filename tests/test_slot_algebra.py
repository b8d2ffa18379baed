"""The one slot algebra (`nlp_isac.model.secrecy.slot_algebra`) evaluated over numpy and over
CasADi gives the same numbers, and a hand-computed tiny case."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from nlp_isac.core import propulsion
from nlp_isac.core.scenario import paper_scenario
from nlp_isac.model import kernels, secrecy
from nlp_isac.symbolic.ops import CASADI

FIELDS = ("signal_u", "interference_u", "noise_u", "signal_e", "interference_e", "noise_e",
          "beam_t", "sens_t", "floor_t", "beam_e", "sens_e", "cap_e", "power", "p_max")
OUTPUTS = ("rate_u", "rate_e", "secrecy_diff", "zeta_t", "zeta_e", "target_margin",
           "eavesdropper_margin", "power_margin")


def test_a_hand_computed_slot() -> None:
    g = secrecy.SlotGains(
        signal_u=np.array([3.0]), interference_u=np.array([1.0]), noise_u=1.0,
        signal_e=np.array([1.0]), interference_e=np.array([0.0]), noise_e=1.0,
        beam_t=np.array([2.0]), sens_t=np.array([2.0]), floor_t=np.array([2.0]),
        beam_e=np.array([1.0]), sens_e=np.array([1.0]), cap_e=np.array([4.0]),
        power=1.0, p_max=4.0)
    v = secrecy.slot_algebra(g)
    assert v.rate_u[0] == pytest.approx(math.log2(2.5), rel=1e-15)     # SINR 3 / 2
    assert v.rate_e[0] == pytest.approx(1.0, rel=1e-15)                # SINR 1
    assert v.secrecy_diff[0] == pytest.approx(math.log2(1.25), rel=1e-14)
    assert v.zeta_t[0] == 4.0 and v.target_margin[0] == 1.0
    assert v.zeta_e[0] == 2.0 and v.eavesdropper_margin[0] == 0.5
    assert v.power_margin == 0.75


@pytest.mark.parametrize("seed", range(5))
def test_numpy_and_casadi_evaluate_the_same_algebra(seed: int) -> None:
    rng = np.random.default_rng(seed)
    rows = {"u": 1, "e": int(rng.integers(1, 4)), "t": int(rng.integers(1, 3))}
    size = {f: rows[f.split("_")[1]] if "_" in f and f != "p_max" else 1 for f in FIELDS}
    values = {f: rng.uniform(0.1, 5.0, size[f]) for f in FIELDS}
    num = secrecy.slot_algebra(secrecy.SlotGains(**values))
    syms = {f: ca.SX.sym(f, size[f]) for f in FIELDS}
    sym = secrecy.slot_algebra(secrecy.SlotGains(**syms), CASADI)
    f = ca.Function("slot", [syms[k] for k in FIELDS], [getattr(sym, k) for k in OUTPUTS])
    got = f(*[values[k] for k in FIELDS])
    for k, v in zip(OUTPUTS, got, strict=True):
        np.testing.assert_allclose(np.asarray(v).ravel(), np.ravel(getattr(num, k)),
                                   rtol=1e-14, atol=1e-15, err_msg=k)


def test_the_dirichlet_kernel_is_one_algebra() -> None:
    rng = np.random.default_rng(3)
    delta = rng.uniform(-3.0, 3.0, 50)
    delta[:3] = [0.0, 1e-9, -1e-3]
    for M in (1, 2, 7, 64):
        explicit = np.exp(1j * np.multiply.outer(delta, np.arange(M))).sum(axis=1)
        np.testing.assert_allclose(kernels.dirichlet_kernel(delta, M), explicit,
                                   rtol=1e-12, atol=1e-12 * M)
        x = ca.SX.sym("x")
        re, im = kernels.dirichlet_parts(x, M, CASADI)
        f = ca.Function("d", [x], [re, im])
        got = np.array([complex(*(float(v) for v in f(d))) for d in delta])
        np.testing.assert_allclose(got, kernels.dirichlet_kernel(delta, M), rtol=1e-15,
                                   atol=1e-15 * M)


def test_the_propulsion_power_is_one_formula() -> None:
    sc = paper_scenario()
    v = np.linspace(0.0, sc.v_max_m_s, 41)
    consts = (sc.blade_profile_power_w, sc.induced_power_w, sc.rotor_tip_speed_m_s,
              sc.mean_rotor_induced_velocity_m_s, propulsion.parasite_coefficient(sc))
    w = ca.SX.sym("w")
    f = ca.Function("p", [w], [propulsion.power_of_speed2(w, *consts, CASADI)])
    got = np.array([float(f(x)) for x in v * v])
    np.testing.assert_allclose(got, propulsion.propulsion_power_w(sc, v), rtol=1e-15)
    smooth = np.array([float(ca.Function("q", [w], [propulsion.power_of_speed2(
        w, *consts, CASADI, 1e-8)])(x)) for x in v * v])
    assert np.all(smooth >= got) and np.max(smooth - got) < 1e-6


def test_the_numpy_model_and_the_graphs_agree_on_a_design() -> None:
    """`secrecy.evaluate` (channels, noise 1) and the CasADi trajectory map (steering vectors,
    noise d^2 / g^2) evaluate the same algebra: equal to round-off on a random design."""
    from nlp_isac import symbolic
    from nlp_isac.model import nodes

    sc = paper_scenario()
    rng = np.random.default_rng(7)
    N, M = sc.slots, sc.antennas
    rho = secrecy.straight_trajectory(sc) + rng.normal(0.0, 20.0, (N, 2))
    b = 0.1 * (rng.normal(size=(N, M)) + 1j * rng.normal(size=(N, M)))
    X = 0.1 * (rng.normal(size=(N, M, M)) + 1j * rng.normal(size=(N, M, M)))
    A = X @ np.conj(np.swapaxes(X, -1, -2))
    nd = nodes.nodes(sc, rho)
    assert nd.users == slice(0, 1) and nd.user == 0 and nd.targets == slice(1, 2)
    ref = secrecy.evaluate(sc, rho, b, A, nd)
    tf = symbolic.trajectory_functions(M, N, "covariance")
    out = tf.all(*symbolic.trajectory_inputs(rho, b, A), symbolic.scenario_parameters(sc))
    got = dict(zip(symbolic.SLOT_OUTPUTS, (np.asarray(v) for v in out), strict=True))
    for k in ("rate_u", "rate_e", "secrecy_diff", "target_margin", "eavesdropper_margin",
              "power_margin"):
        np.testing.assert_allclose(got[k], np.atleast_2d(getattr(ref, k)), rtol=1e-9,
                                   atol=1e-12, err_msg=k)


def test_the_global_methods_position_values_are_the_slot_algebra() -> None:
    """The global method's per-position value and margins (reduced, scaled channels) come
    from `secrecy.slot_algebra`: they equal the numpy model's rates and margins of the design
    lifted to M antennas (1e-9: the reduction and the scaling reorder the float operations)
    and the closed form log2((1 + SINR_u) / max (1 + SINR_e)) of the reduced data."""
    from nlp_isac.methods.globalopt import position

    sc = paper_scenario()
    rng = np.random.default_rng(3)
    pts = np.array([[-20.0, 10.0], [0.0, 40.0], [15.0, -30.0]])
    data = position.position_data(sc, pts, caps=True)
    K, r = data.size, data.rank
    b = rng.normal(size=(K, r)) + 1j * rng.normal(size=(K, r))
    b *= 0.3 / np.linalg.norm(b, axis=1, keepdims=True)
    G = rng.normal(size=(K, r, r)) + 1j * rng.normal(size=(K, r, r))
    A = np.einsum("kij,klj->kil", G, G.conj())
    A *= 0.5 / np.real(np.trace(A, axis1=1, axis2=2))[:, None, None]
    B = np.einsum("ki,kj->kij", b, b.conj())
    values = position.slot_values(data, B, A)
    value = np.min(values.secrecy_diff, axis=1)
    # the closed form of the reduced data
    def q(v, X):
        return np.real(np.einsum("k...i,kij,k...j->k...", v.conj(), X, v))

    ratio = (1 + q(data.u, B + A)) / (1 + q(data.u, A)) * np.min(
        (1 + q(data.e, A)) / (1 + q(data.e, B + A)), axis=1)
    np.testing.assert_allclose(value, np.log2(ratio), rtol=0, atol=1e-12)
    # the numpy model of the lifted design, one position as one slot each
    P, Q = sc.p_max_w, data.basis
    b_full = math.sqrt(P) * np.einsum("kmr,kr->km", Q, b)
    A_full = P * np.einsum("kmr,krs,kns->kmn", Q, A, Q.conj())
    nd = secrecy.nodes(sc, pts)
    full = secrecy.users_algebra(secrecy.user_gains(sc, nd, b_full, A_full))
    np.testing.assert_allclose(value, full.rate_u[0] - np.max(full.rate_e[0], axis=0),
                               rtol=0, atol=1e-9)
    np.testing.assert_allclose(values.target_margin.T, full.target_margin, rtol=0, atol=1e-9)
    np.testing.assert_allclose(values.eavesdropper_margin.T, full.eavesdropper_margin,
                               rtol=0, atol=1e-9)
    np.testing.assert_allclose(values.power_margin, full.power_margin, rtol=0, atol=1e-12)
