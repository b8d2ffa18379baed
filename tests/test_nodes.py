"""The node-indexed model (issue 9): several targets and eavesdroppers, error disks, the
flight-energy budget, and their input checks."""

from __future__ import annotations

import math

import designs
import numpy as np
import pytest

from nlp_isac.core import schemes
from nlp_isac.core.constants import SDR_DISK_SAMPLES
from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.result import beams
from nlp_isac.core.scenario import Scenario, paper_scenario, random_positions, random_scenario
from nlp_isac.methods import api
from nlp_isac.model import energy, kernels, nodes, secrecy, uncertainty
from nlp_isac.model.verify import verify


def random_design(rng: np.random.Generator, N: int, M: int, power: float = 1.0
                  ) -> tuple[np.ndarray, np.ndarray]:
    b = rng.normal(size=(N, M)) + 1j * rng.normal(size=(N, M))
    b *= math.sqrt(0.6 * power) / np.linalg.norm(b, axis=1, keepdims=True)
    G = rng.normal(size=(N, M, M)) + 1j * rng.normal(size=(N, M, M))
    A = G @ np.conj(np.swapaxes(G, 1, 2))
    A *= 0.4 * power / np.trace(A, axis1=1, axis2=2).real[:, None, None]
    return b, A


# --------------------------------------------------------------------------- reduction
def test_one_element_lists_are_the_paper_scenario() -> None:
    sc = Scenario(target_m=[[250.0, 480.0]], eavesdropper_m=[[350.0, 500.0]], gamma_t=[1e-6],
                  gamma_e=[1e-6], eavesdropper_error_m=[0.0])
    assert sc == paper_scenario()
    assert sc.features == frozenset() and sc.to_toml() == paper_scenario().to_toml()


def test_a_second_eavesdropper_on_top_of_the_first_changes_nothing() -> None:
    sc = paper_scenario()
    two = sc.replace(eavesdropper_m=(sc.eavesdropper_m, sc.eavesdropper_m))
    rng = np.random.default_rng(0)
    rho = secrecy.straight_trajectory(sc)
    b, A = random_design(rng, sc.slots, sc.antennas)
    np.testing.assert_array_equal(secrecy.secrecy_rate(two, rho, b, A),
                                  secrecy.secrecy_rate(sc, rho, b, A))
    m1, m2 = secrecy.margins(sc, rho, b, A), secrecy.margins(two, rho, b, A)
    np.testing.assert_array_equal(m2.eavesdropper, np.vstack([m1.eavesdropper] * 2))
    assert verify(two, rho, b, A).worst == verify(sc, rho, b, A).worst


def test_nodes_rows_follow_the_roles() -> None:
    sc = Scenario(target_m=[[250.0, 480.0], [240.0, 470.0]],
                  eavesdropper_m=[[350.0, 500.0], [330.0, 590.0], [210.0, 410.0]])
    rho = secrecy.straight_trajectory(sc)
    nd = nodes.nodes(sc, rho)
    assert sc.roles == ("user", "target", "target", "eavesdropper", "eavesdropper",
                        "eavesdropper")
    assert (nd.user, nd.targets, nd.eavesdroppers) == (0, slice(1, 3), slice(3, 6))
    assert list(nd.rows.owner) == [0, 1, 2]
    assert nd.d.shape == (6, sc.slots) and nd.h.shape == (6, sc.slots, sc.antennas)
    np.testing.assert_allclose(nd.d[nd.eavesdroppers][1],
                               nodes.distance_m(rho, (330.0, 590.0), sc.altitude_m))
    with pytest.raises(ValueError, match="nodes.nodes"):
        designs.links(sc, rho)


def test_worst_eavesdropper_is_the_max_over_eavesdroppers_and_targets_all_count() -> None:
    rng = np.random.default_rng(1)
    sc = Scenario(target_m=[[250.0, 480.0], [260.0, 560.0]], gamma_t=[1e-6, 3e-6],
                  eavesdropper_m=[[350.0, 500.0], [310.0, 420.0]], slots=6)
    rho = secrecy.straight_trajectory(sc)
    b, A = random_design(rng, sc.slots, sc.antennas)
    per = secrecy.eavesdropper_rates(sc, rho, b, A)
    singles = [sc.replace(eavesdropper_m=e, gamma_e=1e-6) for e in sc.eavesdropper_m]
    for j, one in enumerate(singles):
        np.testing.assert_array_equal(per[j], secrecy.rates(one, rho, b, A)[1])
    rate, which = secrecy.worst_eavesdropper(sc, rho, b, A)
    np.testing.assert_array_equal(rate, per.max(axis=0))
    np.testing.assert_array_equal(which, per.argmax(axis=0))
    r_u, _ = secrecy.rates(sc, rho, b, A)
    np.testing.assert_array_equal(secrecy.secrecy_rate(sc, rho, b, A),
                                  np.maximum(r_u - per.max(axis=0), 0.0))
    mg = secrecy.margins(sc, rho, b, A)
    nd = nodes.nodes(sc, rho)
    zeta = secrecy.beampattern(nd.phi[2], b, A)
    np.testing.assert_allclose(mg.target[1], zeta / (3e-6 * nd.d[2] ** 2) - 1.0, rtol=1e-14)


def test_the_verifier_numbers_slots_and_nodes_from_1_in_its_messages() -> None:
    """A message numbers slots and nodes alike, from 1 (as `--slot`, the files' node axes
    and the CSV columns): without power every floor fails, at every slot of every target."""
    sc = Scenario(target_m=[[250.0, 480.0], [260.0, 560.0]], slots=3)
    M = sc.antennas
    v = verify(sc, secrecy.straight_trajectory(sc), np.zeros((3, M), complex),
               np.zeros((3, M, M), complex))
    target = [r for r in v.reasons if r.startswith("target constraint")]
    assert len(target) == 1 and target[0].endswith("at slots [1, 2, 3] (targets [1, 2])")


# --------------------------------------------------------------------------- error disks
def test_hand_computed_interval_of_a_disk_containing_the_ground_point() -> None:
    """UAV over (0, 0) at D = 100 m; estimate at (3, 4) (delta = 5 m), radius 10 m: the disk
    contains the ground point, so d_min = D = 100 m, d_max = sqrt(15^2 + 100^2) m. A second
    disk of radius 2 m does not: d_min = sqrt(3^2 + 100^2), d_max = sqrt(7^2 + 100^2)."""
    sc = Scenario(start_m=(0.0, 0.0), end_m=(0.0, 0.0), user_m=(-50.0, 0.0),
                  target_m=(0.0, 50.0), eavesdropper_m=[[3.0, 4.0], [3.0, 4.0]],
                  eavesdropper_error_m=[10.0, 2.0], altitude_m=100.0, slots=2)
    rho = np.zeros((2, 2))
    d_min, d_max = uncertainty.distance_interval(sc, rho)
    np.testing.assert_allclose(d_min[:, 0], [100.0, math.sqrt(9.0 + 1e4)], rtol=1e-15)
    np.testing.assert_allclose(d_max[:, 0], [math.sqrt(225.0 + 1e4), math.sqrt(49.0 + 1e4)],
                               rtol=1e-15)


def test_one_row_generator_serves_the_nodes_the_sdr_and_the_global_method() -> None:
    """`nodes.eavesdropper_rows`: a disk's rows are uniform in u = D/d over the exact
    interval with both ends (hand values for a disk containing the ground point), an exact
    eavesdropper's row is its distance; `nodes.nodes`, the SDR's rows and the global
    method's `position_data` are built from these very rows."""
    from nlp_isac.methods.globalopt import position
    from nlp_isac.steps import sdr as beamforming

    sc = Scenario(start_m=(0.0, 0.0), end_m=(0.0, 0.0), user_m=(-50.0, 0.0),
                  target_m=(0.0, 50.0), eavesdropper_m=[[3.0, 4.0], [30.0, 40.0]],
                  eavesdropper_error_m=[10.0, 0.0], altitude_m=100.0, slots=2)
    rho = np.zeros((2, 2))
    rows = nodes.eavesdropper_rows(sc, rho, 3, extra=2)
    u = 100.0 / np.array([math.sqrt(225.0 + 1e4), 100.0])   # d_max, d_min = D
    d3 = 100.0 / np.array([u[0], 0.5 * (u[0] + u[1]), u[1]])
    np.testing.assert_allclose(rows.d[:3, 0], d3, rtol=1e-15)
    np.testing.assert_allclose(rows.d[3:5, 0], d3[0], rtol=1e-15)   # exchange rows
    assert rows.d[5, 0] == math.sqrt(2500.0 + 1e4)                  # the exact one
    assert list(rows.owner) == [0] * 5 + [1] and list(rows.fixed) == [True] * 3 + [False] * 2 \
        + [True]
    assert not np.any(rows.active[3:5]) and np.all(rows.active[[0, 1, 2, 5]])
    nd = nodes.nodes(sc, rho, 3, 2)
    np.testing.assert_array_equal(nd.d[nd.eavesdroppers], rows.d)
    np.testing.assert_array_equal(nd.phi_e, kernels.steering(rows.d, 100.0, sc.antennas))
    np.testing.assert_allclose(nd.cap_w, sc.gamma_e_all[rows.owner][:, None] * rows.d ** 2)
    sdr = nodes.nodes(sc, rho, SDR_DISK_SAMPLES, beamforming.EXCHANGE_ROWS)
    np.testing.assert_array_equal(
        sdr.rows.d, nodes.eavesdropper_rows(sc, rho, SDR_DISK_SAMPLES,
                                            beamforming.EXCHANGE_ROWS).d)
    # the global method: |e_r|^2 = P_max |h_r|^2 = P_max M g^2 / d_r^2 at every row
    data = position.position_data(sc, rho, caps=True, disk_samples=3)
    e2 = np.sum(np.abs(data.e) ** 2, axis=2)                          # (K, R)
    d_back = np.sqrt(sc.p_max_w * sc.antennas * sc.beta0 / sc.noise_w / e2)
    np.testing.assert_allclose(d_back.T, nodes.eavesdropper_rows(sc, rho, 3).d, rtol=1e-12)
    # the default rows are the estimates (what secrecy.rates evaluates for r = 0)
    est = nodes.nodes(sc, rho)
    np.testing.assert_array_equal(est.d[est.eavesdroppers], np.stack(
        [nodes.distance_m(rho, e, 100.0) for e in sc.eavesdroppers]))


def random_disk_case(seed: int) -> tuple[Scenario, np.ndarray, np.ndarray, np.ndarray]:
    """A random 4-slot design near a random disk (2 to 8 antennas, radius 1 to 40 m)."""
    rng = np.random.default_rng(seed)
    M = int(rng.integers(2, 9))
    r = float(rng.uniform(1.0, 40.0))
    sc = Scenario(slots=4, antennas=M, eavesdropper_error_m=r,
                  eavesdropper_m=(float(rng.uniform(280, 380)), float(rng.uniform(420, 580))))
    rho = secrecy.straight_trajectory(sc) + rng.normal(scale=20.0, size=(4, 2))
    b, A = random_design(rng, 4, M)
    return sc, rho, b, A


@pytest.mark.parametrize("seed", range(6))
def test_between_sample_bounds_hold_against_dense_sampling(seed: int) -> None:
    """The rigorous bounds contain the worst case of 200001 distances per disk, and the
    reported worst case is within the bound's slack of it."""
    sc, rho, b, A = random_disk_case(seed)
    wc = uncertainty.worst_case(sc, rho, b, A)
    margin, rate = uncertainty.dense_check(sc, rho, b, A, samples=200001)
    assert np.all(wc.cap_bound <= margin + 1e-12)
    assert np.all(wc.cap_margin >= wc.cap_bound)
    assert np.all(wc.rate_bound >= rate - 1e-12)
    np.testing.assert_allclose(wc.rate_e, rate, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(wc.cap_margin, margin, rtol=1e-7, atol=1e-9)
    assert np.all(wc.rate_bound - wc.rate_e <= 1e-6 * (1.0 + wc.rate_e))


@pytest.mark.parametrize("seed", [1, 4, 5])
def test_the_rate_bound_settles_near_its_maximum(monkeypatch: pytest.MonkeyPatch,
                                                 seed: int) -> None:
    """The SINR's bound between samples is second order (``num - lam den`` by its chord), so
    the pieces next to the worst distance settle within `BOUND_RTOL` after a few splits: one
    worst case evaluates under 10^4 gains in these designs, where the first-order bound
    (slack h |sinr'|) kept 2.8 times more pieces a level and evaluated 264791 to 945517 (0.2 s
    a call, 19 s of a straight flight with two disks)."""
    sc, rho, b, A = random_disk_case(seed)
    points = [0]
    gains = uncertainty._gain_rows

    def counted(t: np.ndarray, u: np.ndarray) -> np.ndarray:
        points[0] += len(u)
        return gains(t, u)

    monkeypatch.setattr(uncertainty, "_gain_rows", counted)
    wc = uncertainty._worst_case(sc, np.ascontiguousarray(rho), beams(b), A)
    assert points[0] < 10_000
    assert np.all(wc.rate_bound - wc.rate_e <= 2e-9 * (1.0 + wc.rate_e))


def test_first_pass_bounds_hold_where_the_beam_peaks_between_samples(monkeypatch) -> None:
    """Without refinement (`MAX_LEVELS` = 0) the bounds of the first samples alone must hold:
    a beam steered between two samples, an isotropic A_s that makes the SINR's denominator
    flat (low noise), so only the numerator's curvature term covers the peak."""
    monkeypatch.setattr(uncertainty, "MAX_LEVELS", 0)
    sc = Scenario(slots=4, antennas=8, eavesdropper_error_m=20.0, noise_dbm=-130.0)
    rho = secrecy.straight_trajectory(sc)
    d_min, d_max = uncertainty.distance_interval(sc, rho)
    D, M = sc.altitude_m, sc.antennas
    u_lo, u_hi = D / d_max[0], D / d_min[0]
    u_peak = u_lo + 0.5 * (u_hi - u_lo) / (uncertainty.MIN_SAMPLES - 1)
    b = kernels.steering(D / u_peak, D, M) * math.sqrt(0.5 * sc.p_max_w / M)
    A = np.broadcast_to(0.5 * sc.p_max_w / M * np.eye(M), (4, M, M)).astype(complex)
    wc = uncertainty.worst_case(sc, rho, b, A)
    margin, rate = uncertainty.dense_check(sc, rho, b, A, samples=200001)
    assert np.all(wc.rate_bound >= rate - 1e-12)
    assert np.all(wc.cap_bound <= margin + 1e-12)


def test_the_worst_position_can_be_inside_the_disk() -> None:
    """A null steered at the estimate: the worst case over the disk is above the estimate's
    rate, and secrecy.rates reports it."""
    sc = Scenario(slots=2, start_m=(300.0, 500.0), end_m=(300.0, 505.0),
                  eavesdropper_error_m=15.0)
    exact = sc.replace(eavesdropper_error_m=0.0)
    rho = np.array([[300.0, 500.0], [300.0, 505.0]])
    nd = nodes.nodes(exact, rho)
    # b along phi_u projected off phi_e: zero rate at the estimate
    P = np.eye(sc.antennas)[None] - np.einsum("ni,nj->nij", nd.phi[2], nd.phi[2].conj()) / \
        sc.antennas
    b = np.einsum("nij,nj->ni", P, nd.phi[0])
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    A = np.zeros((2, sc.antennas, sc.antennas), complex)
    assert np.all(secrecy.rates(exact, rho, b, A)[1] < 1e-20)
    r_e = secrecy.rates(sc, rho, b, A)[1]
    _, dense = uncertainty.dense_check(sc, rho, b, A)
    assert np.all(r_e > 1e-3)
    np.testing.assert_allclose(r_e, dense.max(axis=0), rtol=1e-6)


def test_a_disk_that_contains_the_user_is_refused_clearly() -> None:
    sc = Scenario(eavesdropper_error_m=110.0)  # the user is 102 m from the estimate
    with pytest.raises(ScenarioError, match="0 in every slot") as info:
        api.check_inputs(sc, ["proposed"], "ao")
    assert info.value.field == "eavesdropper_error_m"


# --------------------------------------------------------------------------- energy
def test_propulsion_power_by_hand() -> None:
    sc = paper_scenario()
    assert energy.propulsion_power_w(sc, 0.0) == pytest.approx(79.86 + 88.63, rel=1e-15)
    # V = 10 m/s: 79.86 (1 + 300/14400) + 88.63 sqrt(sqrt(1 + 1e4/(4 * 4.03^4))
    #             - 100/(2 * 4.03^2)) + 0.5 * 0.6 * 1.225 * 0.05 * 0.503 * 1000
    v0 = 4.03
    hand = (79.86 * (1.0 + 300.0 / 14400.0)
            + 88.63 * math.sqrt(math.sqrt(1.0 + 1e4 / (4.0 * v0 ** 4)) - 100.0 / (2.0 * v0 ** 2))
            + 0.5 * 0.6 * 1.225 * 0.05 * 0.503 * 1000.0)
    assert energy.propulsion_power_w(sc, 10.0) == pytest.approx(hand, rel=1e-12)
    assert hand == pytest.approx(126.0337, abs=1e-4)


def test_flight_energy_and_the_least_energy() -> None:
    sc = paper_scenario()
    hover = np.repeat(np.array([[300.0, 500.0]]), sc.slots, axis=0)
    assert energy.flight_energy_j(sc, hover) == pytest.approx(
        (sc.slots - 1) * sc.slot_s * (79.86 + 88.63), rel=1e-14)
    straight = secrecy.straight_trajectory(sc)
    v = 200.0 / ((sc.slots - 1) * sc.slot_s)   # above the least-power speed (~10.2 m/s)
    need = (sc.slots - 1) * sc.slot_s * float(energy.propulsion_power_w(sc, v))
    assert energy.min_flight_energy_j(sc) == pytest.approx(need, rel=1e-12)
    assert energy.flight_energy_j(sc, straight) == pytest.approx(need, rel=1e-12)
    # no flyable path does better: random paths from start to end
    rng = np.random.default_rng(3)
    for _ in range(20):
        rho = straight + np.vstack([[0, 0], rng.normal(scale=3.0, size=(sc.slots - 2, 2)),
                                    [0, 0]])
        assert energy.flight_energy_j(sc, rho) >= need * (1 - 1e-12)


def test_a_budget_below_the_least_energy_is_refused() -> None:
    need = energy.min_flight_energy_j(paper_scenario())
    Scenario(energy_budget_j=need * 1.0001)
    with pytest.raises(ScenarioError, match="least energy") as info:
        Scenario(energy_budget_j=need * 0.999)
    assert info.value.field == "energy_budget_j"


def test_verify_checks_the_budget() -> None:
    sc = paper_scenario()
    rho = secrecy.straight_trajectory(sc)
    rng = np.random.default_rng(4)
    b, A = random_design(rng, sc.slots, sc.antennas, power=0.5)
    e = energy.flight_energy_j(sc, rho)
    ok = verify(sc.replace(energy_budget_j=e * (1 + 1e-9)), rho, b, A)
    assert ok.worst["energy"] == pytest.approx(1e-9, abs=1e-12)
    zig = rho.copy()
    zig[1:-1:2, 0] += 4.0
    bad = verify(sc.replace(energy_budget_j=e * (1 + 1e-9)), zig, b, A)
    assert not bad.ok and any("energy" in r for r in bad.reasons)


# --------------------------------------------------------------------------- input
@pytest.mark.parametrize(("changes", "field", "text"), [
    ({"eavesdropper_m": [[1.0, 2.0], [3.0, 4.0]], "gamma_e": [1e-6, 1e-6, 1e-6]}, "gamma_e",
     "lists 3 values but eavesdropper_m has 2"),
    ({"target_m": [[1.0, 2.0], [3.0, 4.0]], "gamma_t": [1e-6, 1e-6, 1e-6]}, "gamma_t",
     "target_m has 2"),
    ({"eavesdropper_error_m": [1.0, 2.0]}, "eavesdropper_error_m",
     "eavesdropper_m has 1 point"),
    ({"eavesdropper_error_m": -1.0}, "eavesdropper_error_m", ">= 0"),
    ({"target_m": []}, "target_m", "empty"),
    ({"eavesdropper_m": [[1.0, 2.0], [3.0]]}, "eavesdropper_m[1]", "point"),
    ({"gamma_t": [1e-6, -1.0], "target_m": [[1.0, 2.0], [3.0, 4.0]]}, "gamma_t", "positive"),
    ({"energy_budget_j": 10.0}, "energy_budget_j", "least energy"),
])
def test_bad_node_input_names_the_field(changes: dict, field: str, text: str) -> None:
    with pytest.raises(ScenarioError, match=text) as info:
        Scenario(**changes)
    assert info.value.field == field


def test_multi_node_toml_round_trip() -> None:
    sc = Scenario(target_m=[[250.0, 480.0], [1.0 / 3.0, 0.1 + 0.2]], gamma_t=[1e-6, 2e-6],
                  eavesdropper_m=[[350.0, 500.0], [360.0, 410.0]], eavesdropper_error_m=[5.0, 0.0],
                  energy_budget_j=5000.0, rotor_solidity=0.06)
    assert Scenario.from_toml_text(sc.to_toml()) == sc
    assert sc.features == {"multiple_nodes", "uncertainty", "energy_budget"}


def test_a_method_without_a_feature_refuses_before_any_solve() -> None:
    entry = api.methods()["ao"]
    sc = Scenario(energy_budget_j=5000.0)
    assert "energy_budget" not in entry.features_for(schemes.SCHEMES["proposed"])
    with pytest.raises(ScenarioError, match="does not support") as info:
        api.solve(sc, "proposed", "ao")
    assert info.value.field == "energy_budget_j"
    with pytest.raises(ScenarioError, match="does not support"):  # also from inside a method
        api.solve(sc, "proposed", "ao", check=False)


def test_straight_flight_over_the_budget_is_refused() -> None:
    sc = paper_scenario()
    need = energy.flight_energy_j(sc, secrecy.straight_trajectory(sc))
    tight = sc.replace(energy_budget_j=energy.min_flight_energy_j(sc) * 1.0001)
    assert need <= tight.energy_budget_j      # the straight flight is the least-energy one
    zig = sc.replace(end_m=(300.0, 500.0), energy_budget_j=None)
    low = zig.replace(energy_budget_j=energy.min_flight_energy_j(zig) * 1.0001)
    # ending 100 m away in 11.5 s: the straight line flies below the least-power speed
    assert energy.flight_energy_j(low, secrecy.straight_trajectory(low)) > low.energy_budget_j
    with pytest.raises(ScenarioError, match="straight flight needs") as info:
        api.check_inputs(low, ["straight_flight"], "ao_ipopt")
    assert info.value.field == "energy_budget_j"


def test_random_positions_keep_the_one_node_placement() -> None:
    one = random_positions(7, 3)
    more = random_positions(7, 3, targets=2, eavesdroppers=3)
    assert one.shape == (3, 3, 2) and more.shape == (3, 6, 2)
    np.testing.assert_array_equal(more[:, [0, 1, 3]], one)
    sc = random_scenario(7, 1, targets=2, eavesdroppers=3)
    assert sc.n_targets == 2 and sc.n_eavesdroppers == 3
    np.testing.assert_array_equal(sc.nodes_m, more[1])


def test_duplicates_are_dropped_exactly() -> None:
    sc = Scenario(target_m=[[250.0, 480.0], [250.0, 480.0], [1.0, 2.0]],
                  gamma_t=[1e-6, 1e-6, 2e-6],
                  eavesdropper_m=[[350.0, 500.0], [350.0, 500.0], [350.0, 500.0]],
                  eavesdropper_error_m=[0.0, 0.0, 3.0])
    core = sc.without_duplicates()
    assert core.target_m == ((250.0, 480.0), (1.0, 2.0)) and core.gamma_t == (1e-6, 2e-6)
    assert core.eavesdropper_m == ((350.0, 500.0), (350.0, 500.0))
    assert core.eavesdropper_error_m == (0.0, 3.0)
    assert paper_scenario().without_duplicates() is paper_scenario() or \
        paper_scenario().without_duplicates() == paper_scenario()


def test_a_repeated_eavesdropper_gives_the_paper_result_bit_for_bit() -> None:
    sc = Scenario(slots=8)
    two = sc.replace(eavesdropper_m=(sc.eavesdropper_m, sc.eavesdropper_m))
    opts = {"ao": {"max_outer": 2}}
    a = api.solve(sc, "proposed", "ao", options=opts)
    b = api.solve(two, "proposed", "ao", options=opts)
    assert a.verified and b.verified
    assert b.objective == a.objective
    np.testing.assert_array_equal(b.trajectory_m, a.trajectory_m)
    np.testing.assert_array_equal(b.b, a.b)


@pytest.mark.parametrize("end", [(300.0, 600.0), (300.0, 430.0)])
def test_starts_are_pulled_within_the_budget(end: tuple[float, float]) -> None:
    """The least-energy trajectory meets a budget 0.1 % above the least energy (straight
    when the end is far, a V*-speed detour when it is near), and a blend towards it fits
    a DP-like wandering start into the budget while keeping it flyable."""
    sc = paper_scenario().replace(end_m=end)
    need = energy.min_flight_energy_j(sc)
    tight = sc.replace(energy_budget_j=need * 1.001)
    low = energy.min_energy_trajectory(tight)
    assert energy.flight_energy_j(tight, low) == pytest.approx(need, rel=1e-9)  # exact least
    assert verify(tight, low, np.zeros((sc.slots, sc.antennas)),
                  np.zeros((sc.slots, sc.antennas, sc.antennas))).worst["speed"] >= -1e-12
    wander = secrecy.straight_trajectory(sc) + np.vstack(
        [[0, 0], 40.0 * np.sin(np.linspace(0, 3, sc.slots - 2))[:, None] * [1, 0], [0, 0]])
    fit = energy.within_budget(tight, wander)
    assert energy.flight_energy_j(tight, fit) <= tight.energy_budget_j
    mg = secrecy.margins(tight, fit, np.zeros((sc.slots, sc.antennas)),
                       np.zeros((sc.slots, sc.antennas, sc.antennas)))
    assert mg.speed.min() >= -1e-12 and mg.endpoints == 0.0
    assert energy.within_budget(sc, wander) is wander or np.array_equal(
        energy.within_budget(sc, wander), wander)


def test_knife_edge_where_a_target_distance_is_in_a_disk_interval() -> None:
    """UAV on the bisector of target and estimate (equal distances): the disk holds a point at
    the target's distance, so with Gamma_e = Gamma_t the floor and the cap meet; not with a
    looser cap, not without a disk, not far off the bisector."""
    sc = Scenario(target_m=(250.0, 500.0), eavesdropper_m=(350.0, 500.0),
                  eavesdropper_error_m=5.0)
    pts = np.array([[300.0, 520.0], [300.0, 480.0], [230.0, 500.0]])
    np.testing.assert_array_equal(uncertainty.knife_edge(sc, pts), [True, True, False])
    assert not uncertainty.knife_edge(sc.replace(gamma_e=2e-6), pts).any()
    assert not uncertainty.knife_edge(sc.replace(eavesdropper_error_m=0.0), pts).any()


@pytest.mark.slow
def test_a_10_m_disk_on_the_paper_scenario_is_solved() -> None:
    """Every flight crosses the band where the target's distance lies in the 10 m disk's
    interval; the start hops over it (without the knife-edge exclusion both starts fail)."""
    sc = paper_scenario().replace(eavesdropper_error_m=10.0)
    r = api.solve(sc, "proposed", "joint_nlp")
    assert r.verified and r.objective > 1.5
    margin, _ = uncertainty.dense_check(sc, r.trajectory_m, r.b, r.A_s)
    assert margin.min() >= -1e-6


def test_a_disk_whose_band_no_flight_avoids_is_refused() -> None:
    """Paper scenario, 20 m disk: the start and end points lie on the knife-edge band (the
    target's slant distance from the start, 221.1 m, lies in the disk's interval [220.1,
    239.5] m there; from the end 238.5 m), so every flight puts slots 1 and N on it."""
    sc = paper_scenario().replace(eavesdropper_error_m=20.0)
    with pytest.raises(ScenarioError, match=r"slots 1, 24 \(start_m and end_m, where every "
                       r"flight is\) lie on the knife-edge band") as info:
        api.check_inputs(sc, ["proposed"], "joint_nlp")
    assert "eavesdropper_error_m" in info.value.fix and "gamma_e" in info.value.fix
    assert "gamma_e/gamma_t = 1," in str(info.value)
    # a scenario that fails for another reason keeps its own message
    low = sc.replace(eavesdropper_error_m=5.0, gamma_t=1e-3)
    with pytest.raises(ScenarioError) as other:
        api.check_inputs(low, ["proposed"], "joint_nlp")
    assert "knife-edge band of" not in str(other.value)
