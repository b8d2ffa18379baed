"""The numpy system model (Section II) against values computed by hand."""

from __future__ import annotations

import math

import designs
import numpy as np
import pytest

from nlp_isac.core.scenario import Scenario
from nlp_isac.model import kernels, nodes, secrecy
from nlp_isac.model.verify import verify

# An eavesdropper at horizontal distance sqrt(120000) m from the nadir point, D = 200 m:
# d_e = sqrt(120000 + 40000) = 400 m, so cos(theta_e) = D / d_e = 1/2.
E_OFFSET = math.sqrt(120000.0)


def hand_scenario(**changes) -> Scenario:
    """Two slots hovering at the origin, user and target right below, M = 2.

    beta0 = -60 dB = 1e-6 and sigma^2 = -90 dBm = 1e-12 W, so sqrt(beta0 / sigma^2) = 1000.
    """
    base = dict(start_m=(0.0, 0.0), end_m=(0.0, 0.0), slots=2, user_m=(0.0, 0.0),
                target_m=(0.0, 0.0), eavesdropper_m=(E_OFFSET, 0.0), altitude_m=200.0,
                antennas=2, p_max_w=1.0, beta0_db=-60.0, noise_dbm=-90.0, gamma_t=1e-6,
                gamma_e=1e-6, duration_s=12.0)
    base.update(changes)
    return Scenario(**base)


def hand_design(sc: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """rho (2, 2) at the origin, b = [0.2, 0] sqrt(W), A_s = 0.01 I W, in both slots."""
    rho = np.zeros((2, 2))
    b = np.tile(np.array([0.2, 0.0], complex), (2, 1))
    A = np.tile(0.01 * np.eye(2, dtype=complex), (2, 1, 1))
    return rho, b, A


# --------------------------------------------------------------------------- geometry
def test_scenario_unit_conversions() -> None:
    sc = hand_scenario()
    assert sc.beta0 == pytest.approx(1e-6, rel=1e-12)
    assert sc.noise_w == pytest.approx(1e-12, rel=1e-12)
    assert sc.slot_s == 6.0 and sc.v_step_m == 150.0 and sc.max_path_m == 150.0


def test_distance_by_hand() -> None:
    # offsets (30, 40) m and D = 120 m: sqrt(900 + 1600 + 14400) = sqrt(16900) = 130 m
    assert nodes.distance_m(np.array([130.0, 240.0]), (100.0, 200.0), 120.0) == 130.0
    # vectorized over slots; right above the node the distance is the altitude
    d = nodes.distance_m(np.array([[130.0, 240.0], [100.0, 200.0], [70.0, 160.0]]),
                         np.array([100.0, 200.0]), 120.0)
    np.testing.assert_allclose(d, [130.0, 120.0, 130.0], rtol=1e-15)


@pytest.mark.parametrize("M", [1, 2, 3, 4, 7])
def test_nadir_steering_vector_alternates(M: int) -> None:
    """UAV right above the node: d = D, Phi[m] = exp(j pi m) = (-1)^m."""
    sc = hand_scenario(antennas=M)
    lk = designs.links(sc, np.zeros((2, 2)))
    np.testing.assert_allclose(lk.d_u, [200.0, 200.0], rtol=1e-15)
    expected = np.array([(-1.0) ** m for m in range(M)], complex)
    np.testing.assert_allclose(lk.phi_u, np.tile(expected, (2, 1)), atol=1e-15)
    np.testing.assert_allclose(lk.phi_t, lk.phi_u, atol=0)
    # eavesdropper at d = 2 D: Phi[m] = exp(j pi m / 2) = 1, j, -1, -j, ...
    np.testing.assert_allclose(lk.d_e, [400.0, 400.0], rtol=1e-15)
    expected_e = np.array([1j**m for m in range(M)])
    np.testing.assert_allclose(lk.phi_e[0], expected_e, atol=1e-15)


def test_steering_vector_general_angle() -> None:
    # D / d = 1/3: phases 0, pi/3, 2 pi/3, pi
    phi = kernels.steering(np.array([300.0]), 100.0, 4)
    expected = np.exp(1j * np.pi * np.arange(4) / 3.0)
    np.testing.assert_allclose(phi[0], expected, atol=1e-15)
    assert np.allclose(np.abs(phi), 1.0)


def test_channel_gain_by_hand() -> None:
    sc = hand_scenario()
    # sqrt(1e-6 / 1e-12) / 130 = 1000 / 130
    assert nodes.channel_gain(sc, 130.0) == pytest.approx(1000.0 / 130.0, rel=1e-12)
    sc2 = hand_scenario(beta0_db=-50.0)          # beta0 = 1e-5: sqrt(1e7) / 130
    assert nodes.channel_gain(sc2, 130.0) == pytest.approx(math.sqrt(1e7) / 130.0, rel=1e-12)
    lk = designs.links(sc, np.zeros((2, 2)))
    # the noise-normalized channels: h = (1000 / d) Phi
    np.testing.assert_allclose(lk.h_u, 5.0 * lk.phi_u, rtol=1e-12)
    np.testing.assert_allclose(lk.h_e, 2.5 * lk.phi_e, rtol=1e-12)


# --------------------------------------------------------------------------- signals
def test_sinr_rates_by_hand_m2() -> None:
    """M = 2, b = [0.2, 0], A_s = 0.01 I, user at nadir (d_u = 200), eavesdropper d_e = 400.

    User: h_u = (1000/200) [1, -1] = [5, -5].
        h_u^H b = 5 * 0.2 = 1            -> |h_u^H b|^2 = 1
        h_u^H A h_u = 0.01 * (25 + 25)   =  0.5
        gamma_u = 1 / (0.5 + 1) = 2/3,   R_u = log2(5/3)
    Eavesdropper: h_e = (1000/400) [1, j] = [2.5, 2.5 j].
        h_e^H b = 2.5 * 0.2 = 0.5        -> 0.25
        h_e^H A h_e = 0.01 * (6.25 + 6.25) = 0.125
        gamma_e = 0.25 / 1.125 = 2/9,    R_e = log2(11/9)
    Secrecy: log2(5/3) - log2(11/9) = log2(15/11).
    """
    sc = hand_scenario()
    rho, b, A = hand_design(sc)
    lk = designs.links(sc, rho)
    np.testing.assert_allclose(secrecy.sinr(lk.h_u, b, A), [2 / 3, 2 / 3], rtol=1e-12)
    np.testing.assert_allclose(secrecy.sinr(lk.h_e, b, A), [2 / 9, 2 / 9], rtol=1e-12)
    r_u, r_e = secrecy.rates(sc, rho, b, A)
    np.testing.assert_allclose(r_u, math.log2(5 / 3), rtol=1e-12)
    np.testing.assert_allclose(r_e, math.log2(11 / 9), rtol=1e-12)
    np.testing.assert_allclose(secrecy.secrecy_rate(sc, rho, b, A), math.log2(15 / 11), rtol=1e-12)
    assert secrecy.average_secrecy_rate(sc, rho, b, A) == pytest.approx(math.log2(15 / 11),
                                                                       rel=1e-12)


def test_secrecy_rate_is_clipped_at_zero() -> None:
    # swap the roles: the eavesdropper at nadir, the user 400 m away
    sc = hand_scenario(user_m=(E_OFFSET, 0.0), eavesdropper_m=(0.0, 0.0))
    rho, b, A = hand_design(sc)
    r_u, r_e = secrecy.rates(sc, rho, b, A)
    np.testing.assert_allclose(r_u - r_e, math.log2(11 / 15), rtol=1e-12)   # negative
    np.testing.assert_array_equal(secrecy.secrecy_rate(sc, rho, b, A), [0.0, 0.0])


def test_sinr_matches_unnormalized_paper_form() -> None:
    """gamma = |g^H b|^2 / (g^H A g + sigma^2) with g = sqrt(beta0)/d Phi (the paper's form)."""
    rng = np.random.default_rng(3)
    sc = Scenario(antennas=3, beta0_db=-58.0, noise_dbm=-93.0)
    rho = np.stack([rng.uniform(200, 400, 24), rng.uniform(400, 600, 24)], axis=1)
    b = rng.normal(size=(24, 3)) + 1j * rng.normal(size=(24, 3))
    V = rng.normal(size=(24, 3, 3)) + 1j * rng.normal(size=(24, 3, 3))
    A = 0.1 * V @ np.conj(np.swapaxes(V, 1, 2))
    lk = designs.links(sc, rho)
    for d, phi, h in ((lk.d_u, lk.phi_u, lk.h_u), (lk.d_e, lk.phi_e, lk.h_e)):
        g = (np.sqrt(sc.beta0) / d)[:, None] * phi
        num = np.abs(np.sum(g.conj() * b, axis=1)) ** 2
        den = np.real(np.einsum("ni,nij,nj->n", g.conj(), A, g)) + sc.noise_w
        np.testing.assert_allclose(secrecy.sinr(h, b, A), num / den, rtol=1e-10)


def test_beampattern_and_power_by_hand() -> None:
    """zeta_t = |Phi_t^H b|^2 + Phi_t^H A Phi_t = 0.2^2 + 0.01 * 2 = 0.06 W; the same at the
    eavesdropper (Phi_e = [1, j]: |0.2|^2 + 0.01 * 2); power ||b||^2 + tr A = 0.04 + 0.02."""
    sc = hand_scenario()
    rho, b, A = hand_design(sc)
    lk = designs.links(sc, rho)
    np.testing.assert_allclose(secrecy.beampattern(lk.phi_t, b, A), [0.06, 0.06], rtol=1e-12)
    np.testing.assert_allclose(secrecy.beampattern(lk.phi_e, b, A), [0.06, 0.06], rtol=1e-12)
    np.testing.assert_allclose(secrecy.power_w(b, A), [0.06, 0.06], rtol=1e-12)
    # b = [0.2, 0.2]: at nadir (Phi = [1, -1]) the two antennas cancel: 0 + 0.02
    b2 = np.tile(np.array([0.2, 0.2], complex), (2, 1))
    np.testing.assert_allclose(secrecy.beampattern(lk.phi_t, b2, A), [0.02, 0.02], atol=1e-15)
    # ... and at d_e = 2D (Phi = [1, j]): |0.2 - 0.2 j|^2 + 0.02 = 0.08 + 0.02
    np.testing.assert_allclose(secrecy.beampattern(lk.phi_e, b2, A), [0.1, 0.1], rtol=1e-12)
    E = kernels.covariance(b2, A)
    np.testing.assert_allclose(E[0], [[0.05, 0.04], [0.04, 0.05]], rtol=1e-12)


def test_beampattern_map_at_the_nodes() -> None:
    sc = hand_scenario()
    _, b, A = hand_design(sc)
    xs = np.array([0.0, E_OFFSET])
    ys = np.array([0.0, 10.0])
    gain = secrecy.beampattern_map(sc, np.zeros(2), b[0], A[0], xs, ys)
    assert gain.shape == (2, 2)
    assert gain[0, 0] == pytest.approx(0.06, rel=1e-12)   # the target at nadir
    assert gain[0, 1] == pytest.approx(0.06, rel=1e-12)   # the eavesdropper
    lk = designs.links(sc.replace(target_m=(0.0, 10.0)), np.zeros((2, 2)))
    assert gain[1, 0] == pytest.approx(secrecy.beampattern(lk.phi_t, b, A)[0], rel=1e-12)


def test_straight_trajectory() -> None:
    sc = Scenario(slots=5)      # (300, 400) -> (300, 600), V_max = 25 * 12/5 = 60 m
    rho = secrecy.straight_trajectory(sc)
    expected = [[300.0, 400.0], [300.0, 450.0], [300.0, 500.0], [300.0, 550.0], [300.0, 600.0]]
    np.testing.assert_allclose(rho, expected, rtol=1e-15)
    b = np.zeros((5, 4), complex)
    A = np.zeros((5, 4, 4), complex)
    mg = secrecy.margins(sc, rho, b, A)
    np.testing.assert_allclose(mg.speed, np.full(4, 1.0 - 50.0 / 60.0), rtol=1e-12)
    assert mg.endpoints == 0.0
    diag = secrecy.straight_trajectory(Scenario(start_m=(0.0, 0.0), end_m=(30.0, 40.0), slots=3))
    np.testing.assert_allclose(diag, [[0.0, 0.0], [15.0, 20.0], [30.0, 40.0]], rtol=1e-15)


# --------------------------------------------------------------------------- margins
def test_margins_feasible_are_positive_by_hand() -> None:
    """target 0.06 / (1e-6 * 200^2) - 1 = 0.5; eavesdropper 1 - 0.06 / (1e-6 * 400^2) = 0.625;
    power 1 - 0.06 / 1 = 0.94; speed 1 - 0 / 150 = 1; end points exact: 0."""
    sc = hand_scenario()
    rho, b, A = hand_design(sc)
    mg = secrecy.margins(sc, rho, b, A)
    np.testing.assert_allclose(mg.target[0], [0.5, 0.5], rtol=1e-12)
    np.testing.assert_allclose(mg.eavesdropper[0], [0.625, 0.625], rtol=1e-12)
    np.testing.assert_allclose(mg.power, [0.94, 0.94], rtol=1e-12)
    np.testing.assert_allclose(mg.speed, [1.0], rtol=1e-12)
    assert mg.endpoints == 0.0
    assert verify(sc, rho, b, A).ok


def test_margins_violations_are_negative_by_hand() -> None:
    """Halved design: target 0.03 / 0.04 - 1 = -0.25; Gamma_e = 0.3e-6: cap 0.048 W,
    1 - 0.06 / 0.048 = -0.25; P_max = 0.05: 1 - 0.06 / 0.05 = -0.2; slot 2 moved 300 m
    (V_max = 150): speed 1 - 2 = -1, end point -300 / 150 = -2."""
    sc = hand_scenario()
    rho, b, A = hand_design(sc)
    mg = secrecy.margins(sc, rho, b / math.sqrt(2.0), A / 2.0)
    np.testing.assert_allclose(mg.target[0], [-0.25, -0.25], rtol=1e-12)
    sc_e = hand_scenario(gamma_e=0.3e-6)
    np.testing.assert_allclose(secrecy.margins(sc_e, rho, b, A).eavesdropper[0], [-0.25, -0.25],
                               rtol=1e-12)
    sc_p = hand_scenario(p_max_w=0.05)
    np.testing.assert_allclose(secrecy.margins(sc_p, rho, b, A).power, [-0.2, -0.2], rtol=1e-12)
    moved = rho.copy()
    moved[1] = (0.0, 300.0)
    mg = secrecy.margins(sc, moved, b, A)
    np.testing.assert_allclose(mg.speed, [-1.0], rtol=1e-12)
    assert mg.endpoints == pytest.approx(-2.0, rel=1e-12)
    v = verify(sc, moved, b, A)
    assert not v.ok
    assert any(r.startswith("speed") for r in v.reasons)
    assert any(r.startswith("endpoints") for r in v.reasons)
    # the eavesdropper cap is ignored without sensing security
    assert not verify(sc_e, rho, b, A).ok
    assert verify(sc_e, rho, b, A, caps=False).ok


def test_single_antenna_model() -> None:
    """M = 1: Phi = [1]; gamma_u = 25 * 0.04 / (25 * 0.01 + 1) = 1 / 1.25 = 0.8."""
    sc = hand_scenario(antennas=1)
    rho = np.zeros((2, 2))
    b = np.full((2, 1), 0.2, complex)
    A = np.full((2, 1, 1), 0.01, complex)
    lk = designs.links(sc, rho)
    np.testing.assert_allclose(secrecy.sinr(lk.h_u, b, A), [0.8, 0.8], rtol=1e-12)
    # eavesdropper: 6.25 * 0.04 / (6.25 * 0.01 + 1) = 0.25 / 1.0625
    np.testing.assert_allclose(secrecy.sinr(lk.h_e, b, A), [0.25 / 1.0625] * 2, rtol=1e-12)
    np.testing.assert_allclose(secrecy.beampattern(lk.phi_t, b, A), [0.05, 0.05], rtol=1e-12)
