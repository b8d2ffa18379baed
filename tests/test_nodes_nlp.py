"""The CasADi side with several targets and eavesdroppers, error disks and an energy budget:
the graphs against the numpy model at random points, the disk samples against the exact
distance interval, the smooth energy bound, and the NLPs (joint and trajectory step) on
multi-node scenarios, checked by the verifier and by dense sampling of every disk."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from slot_graphs import slot_functions

from nlp_isac import symbolic
from nlp_isac.core.constants import NLP_DISK_SAMPLES
from nlp_isac.core.options import BeamformingOptions, JointOptions
from nlp_isac.core.result import Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.methods import api
from nlp_isac.methods import joint as jn
from nlp_isac.model import energy, kernels, nodes, subspace, uncertainty
from nlp_isac.model import secrecy as model
from nlp_isac.model.verify import verify
from nlp_isac.steps.trajectory_ipopt import optimize_trajectory_ipopt

RTOL = 1e-10


def node(rng: np.random.Generator) -> tuple[float, float]:
    return (float(rng.uniform(200, 400)), float(rng.uniform(400, 600)))


def random_nodes(rng: np.random.Generator, M: int, T: int, J: int, N: int = 6,
                 error_m: float = 0.0) -> Scenario:
    """T targets and J eavesdroppers uniform in [200,400] x [400,600] m, random radio."""
    return Scenario(
        user_m=node(rng), target_m=tuple(node(rng) for _ in range(T)),
        eavesdropper_m=tuple(node(rng) for _ in range(J)),
        eavesdropper_error_m=tuple(float(error_m * rng.uniform(0.5, 1.5)) for _ in range(J)),
        altitude_m=float(rng.uniform(100.0, 300.0)), antennas=M, slots=N,
        p_max_w=float(rng.uniform(0.5, 2.0)),
        gamma_t=tuple(float(rng.uniform(0.5e-6, 2e-6)) for _ in range(T)),
        gamma_e=tuple(float(rng.uniform(0.5e-6, 2e-6)) for _ in range(J)))


def random_point(rng: np.random.Generator, M: int, N: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rho = np.stack([rng.uniform(200, 400, N), rng.uniform(400, 600, N)], axis=-1)
    b = 0.4 * (rng.normal(size=(N, M)) + 1j * rng.normal(size=(N, M)))
    V = 0.15 * (rng.normal(size=(N, M, M)) + 1j * rng.normal(size=(N, M, M)))
    return rho, b, V, V @ np.conj(np.swapaxes(V, -1, -2))


def rates_at(sc: Scenario, d: np.ndarray, b: np.ndarray, A: np.ndarray) -> np.ndarray:
    """log2(1 + SINR) of a receiver at distances d (N, S) with beams b (N, M), A (N, M, M)."""
    phi = kernels.steering(d, sc.altitude_m, sc.antennas)            # (N, S, M)
    h = nodes.channel_gain(sc, d)[..., None] * phi
    beam = np.abs(np.einsum("nsm,nm->ns", h.conj(), b)) ** 2
    sens = np.real(np.einsum("nsi,nij,nsj->ns", h.conj(), A, h))
    return np.log2(1.0 + beam / (sens + 1.0))


# --------------------------------------------------------------------------- the graphs
@pytest.mark.parametrize("sensing", symbolic.SENSING_PARAMETRIZATIONS)
@pytest.mark.parametrize(("M", "T", "J"), [(1, 2, 2), (4, 2, 3), (6, 3, 1)])
def test_multi_node_graph_matches_numpy(M: int, T: int, J: int, sensing: str) -> None:
    """Every target floor, every eavesdropper's cap and rate of the mapped CasADi functions
    equal the numpy model's (`model.margins`, `model.eavesdropper_rates`) at random points."""
    rng = np.random.default_rng(10 * M + T + J)
    N = 5
    for _ in range(3):
        sc = random_nodes(rng, M, T, J, N)
        shape = nodes.node_shape(sc)
        assert shape == nodes.NodeShape(T, (0,) * J)
        rho, b, V, A = random_point(rng, M, N)
        tf = symbolic.trajectory_functions(M, N, sensing, shape)
        out = dict(zip(symbolic.SLOT_OUTPUTS, (np.asarray(v) for v in tf.all(
            *symbolic.trajectory_inputs(rho, b, V if sensing == "factor" else A),
            symbolic.scenario_parameters(sc))), strict=True))
        mg = model.margins(sc, rho, b, A)
        r_u, _ = model.rates(sc, rho, b, A)
        r_e = model.eavesdropper_rates(sc, rho, b, A)
        np.testing.assert_allclose(out["target_margin"], mg.target, rtol=RTOL, atol=RTOL)
        np.testing.assert_allclose(out["eavesdropper_margin"], mg.eavesdropper, rtol=RTOL,
                                   atol=RTOL)
        np.testing.assert_allclose(out["power_margin"].ravel(), mg.power, rtol=RTOL, atol=RTOL)
        np.testing.assert_allclose(out["rate_u"].ravel(), r_u, rtol=RTOL, atol=RTOL)
        np.testing.assert_allclose(out["rate_e"], r_e, rtol=RTOL, atol=RTOL)
        np.testing.assert_allclose(out["secrecy_diff"], r_u[None] - r_e, rtol=RTOL,
                                   atol=RTOL)


def test_disk_rows_match_numpy_at_the_sample_distances() -> None:
    """Eavesdropper rows of an uncertain eavesdropper: rate and cap at the NLP's sample
    distances (`nodes.sample_distances`) in CasADi and in numpy; exact rows unchanged."""
    rng = np.random.default_rng(5)
    M, N, S = 4, 6, 4
    sc = random_nodes(rng, M, 2, 2, N).replace(eavesdropper_error_m=(8.0, 0.0))
    shape = nodes.node_shape(sc, S)
    assert shape == nodes.NodeShape(2, (S, 0)) and shape.n_rows == S + 1
    rho, b, V, A = random_point(rng, M, N)
    s = rng.uniform(-1.0, 1.0, (2, N, S))
    tf = symbolic.trajectory_functions(M, N, "factor", shape)
    out = dict(zip(symbolic.SLOT_OUTPUTS, (np.asarray(v) for v in tf.all(
        *symbolic.trajectory_inputs(rho, b, V), symbolic.scenario_parameters(sc),
        subspace.flat_samples(shape, s, N))), strict=True))
    d = nodes.sample_distances(sc, rho, s)[0]                     # (N, S)
    np.testing.assert_allclose(out["rate_e"][:S].T, rates_at(sc, d, b, A), rtol=RTOL)
    phi = kernels.steering(d, sc.altitude_m, M)
    zeta = (np.abs(np.einsum("nsm,nm->ns", phi.conj(), b)) ** 2
            + np.real(np.einsum("nsi,nij,nsj->ns", phi.conj(), A, phi)))
    cap = 1.0 - zeta / (sc.gamma_e[0] * d**2)
    np.testing.assert_allclose(out["eavesdropper_margin"][:S].T, cap, rtol=RTOL, atol=RTOL)
    exact = model.eavesdropper_rates(sc.replace(eavesdropper_error_m=0.0), rho, b, A)[1]
    np.testing.assert_allclose(out["rate_e"][S], exact, rtol=RTOL)


def test_disk_samples_cover_the_exact_interval_and_invert() -> None:
    """s in [-1, 1] covers [d_min, d_max] of `uncertainty.distance_interval` (also for a disk
    that contains the UAV's ground point), smoothly, and `samples_for_distance` inverts it."""
    sc = Scenario(eavesdropper_m=((350.0, 500.0), (300.0, 450.0)),
                  eavesdropper_error_m=(10.0, 30.0), gamma_e=1e-6)
    rho = np.array([[300.0, 400.0], [310.0, 455.0], [300.0, 450.0], [349.0, 500.5]])
    d_min, d_max = uncertainty.distance_interval(sc, rho)
    s = np.broadcast_to(np.linspace(-1.0, 1.0, 20001), (2, 4, 20001))
    d = nodes.sample_distances(sc, rho, s)
    eps = nodes.DISK_SMOOTHING * sc.altitude_m
    assert np.all(d.min(axis=2) <= d_min + 1e-3)          # covers the interval's lower end
    assert np.all(d.max(axis=2) >= d_max - 1e-9)          # and its upper end
    assert np.all(d.min(axis=2) >= d_min - eps) and np.all(d.max(axis=2) <= d_max + eps)
    target = d_min + 0.37 * (d_max - d_min)
    back = nodes.sample_distances(sc, rho, nodes.samples_for_distance(sc, rho, target)[..., None])
    np.testing.assert_allclose(back[..., 0], target, rtol=1e-12)
    # smooth above the estimate: finite derivatives of every sample distance
    shape = nodes.NodeShape(1, (3, 3))
    x = ca.SX.sym("rho", 2)
    assert symbolic.subspace_slot_functions(shape).n_in() == 10
    p = symbolic.scenario_parameters(sc)
    f = slot_functions(2, "covariance", shape)
    out = f.eavesdropper_margin(x, np.ones(2), np.zeros(2), np.eye(2), np.zeros((2, 2)), p,
                                np.array([-1.0, 0.0, 1.0] * 2))
    jac = ca.Function("j", [x], [ca.jacobian(out, x)])
    assert np.all(np.isfinite(np.asarray(jac(np.array([350.0, 500.0])))))


def test_smooth_energy_bounds_the_exact_energy_tightly() -> None:
    """The NLPs' energy (smooth V^3 bound) is >= `energy.energy_per_slot_j` and within 1e-6
    of it, at hover too, with finite derivatives at a zero step."""
    rng = np.random.default_rng(3)
    sc = Scenario(slots=8, energy_budget_j=1e5)
    rho = model.straight_trajectory(sc) + rng.normal(scale=3.0, size=(8, 2))
    rho[3] = rho[2]                                          # one hover move
    ef = symbolic.energy_functions(8)
    ours = np.asarray(ef.energy_per_slot(rho.T, symbolic.scenario_parameters(sc))).ravel()
    exact = energy.energy_per_slot_j(sc, rho)
    assert np.all(ours >= exact) and np.all(ours - exact <= 1e-9 * exact)
    margin = float(ef.energy_margin(rho.T, symbolic.scenario_parameters(sc)))
    assert margin == pytest.approx(1.0 - energy.flight_energy_j(sc, rho) / 1e5, abs=1e-9)
    x = ca.SX.sym("x", 2, 8)
    hess = ca.Function("h", [x], [ca.hessian(ef.energy_margin(x, symbolic.scenario_parameters(sc)),
                                             x)[0]])
    assert np.all(np.isfinite(np.asarray(hess(rho.T))))


# --------------------------------------------------------------------------- the NLPs
def two_and_two(error_m: float = 0.0, budget: float | None = None, slots: int = 10
                ) -> Scenario:
    """2 targets, 2 eavesdroppers around the paper's geometry."""
    return Scenario(slots=slots, target_m=((250.0, 480.0), (230.0, 560.0)),
                    eavesdropper_m=((350.0, 500.0), (360.0, 560.0)), gamma_t=(1e-6, 5e-7),
                    gamma_e=(1e-6, 2e-6), eavesdropper_error_m=error_m, energy_budget_j=budget)


def dense_ok(sc: Scenario, r: jn.JointNlpResult) -> bool:
    """Every disk's cap at 4000 distances (the issue's verification floor)."""
    margin, _ = uncertainty.dense_check(sc, r.trajectory_m, r.b, r.A_s)
    return bool(np.min(margin) >= -1e-6)


def test_joint_nlp_two_targets_two_eavesdroppers() -> None:
    """From the cold start: a verified design meeting both floors and both caps; the
    subspace form (5 steering vectors, rank <= M = 4) started there keeps its value."""
    sc = two_and_two()
    rho, b, A = jn.cold_start(sc, spec=SCHEMES["proposed"])
    out = jn.solve_joint_nlp(sc, rho, b, A, spec=SCHEMES["proposed"],
                             options=JointOptions(parameterization="full", warm=False))
    assert out.verified and out.from_ipopt, out.message
    mg = model.margins(sc, out.trajectory_m, out.b, out.A_s)
    assert mg.target.shape == (2, sc.slots) and mg.eavesdropper.shape == (2, sc.slots)
    assert mg.target.min() >= -1e-6 and mg.eavesdropper.min() >= -1e-6
    assert out.constraint_rows["worst"].stop - out.constraint_rows["worst"].start == 2 * sc.slots
    sub = jn.solve_joint_nlp(sc, out.trajectory_m, out.b, out.A_s, spec=SCHEMES["proposed"],
                             options=JointOptions(parameterization="subspace"))
    assert sub.verified and sub.parameterization == "subspace"
    assert sub.objective == pytest.approx(out.objective, abs=1e-6)
    assert np.all(sub.basis_rank <= sc.antennas)


def test_error_disks_exchange_until_the_dense_check_passes() -> None:
    """2 eavesdroppers with 5 m and 10 m disks: the exchange loop ends at a verified design
    whose caps hold at 4000 distances per disk; its worst-case value is below the exact
    eavesdroppers' optimum from the same start."""
    sc = two_and_two(error_m=(5.0, 10.0))
    exact = two_and_two()
    rho, b, A = jn.cold_start(sc, spec=SCHEMES["proposed"])
    ref = jn.solve_joint_nlp(exact, rho, b, A, spec=SCHEMES["proposed"],
                             options=JointOptions(warm=False))
    out = jn.solve_joint_nlp(sc, ref.trajectory_m, ref.b, ref.A_s, spec=SCHEMES["proposed"])
    assert out.verified, out.message
    assert dense_ok(sc, out)
    assert out.samples is not None and out.samples.shape == (2, sc.slots, NLP_DISK_SAMPLES)
    assert out.objective <= ref.objective + 1e-9
    wc = uncertainty.worst_case(sc, out.trajectory_m, out.b, out.A_s)
    assert np.all(np.asarray(wc.cap_bound) >= -1e-6)


def test_energy_budget_is_met_and_binds() -> None:
    """A budget between the least flight energy and the unconstrained design's energy: the
    joint NLP meets it (exact energy model) and loses secrecy to it."""
    sc = two_and_two()
    rho, b, A = jn.cold_start(sc, spec=SCHEMES["proposed"])
    free = jn.solve_joint_nlp(sc, rho, b, A, spec=SCHEMES["proposed"],
                              options=JointOptions(warm=False))
    e_free = energy.flight_energy_j(sc, free.trajectory_m)
    e_min = energy.min_flight_energy_j(sc)
    assert e_free > e_min * 1.01
    budget = e_min + 0.3 * (e_free - e_min)
    tight = sc.replace(energy_budget_j=budget)
    out = jn.solve_joint_nlp(tight, free.trajectory_m, free.b, free.A_s, spec=SCHEMES["proposed"])
    assert out.verified, out.message
    assert energy.flight_energy_j(tight, out.trajectory_m) <= budget
    assert out.objective < free.objective
    assert out.constraint_rows["energy"].stop - out.constraint_rows["energy"].start == 1


def test_trajectory_step_with_nodes_disks_and_budget() -> None:
    """The IPOPT trajectory step (ao_ipopt) with 2 targets, 2 eavesdroppers, disks and a
    budget, beams fixed at a robust design: the returned trajectory meets every constraint
    (rigorous disks, exact energy) and is no worse than the start."""
    sc0 = two_and_two(error_m=(4.0, 6.0))
    rho, b, A = jn.cold_start(sc0, spec=SCHEMES["proposed"])
    des = jn.solve_joint_nlp(sc0, rho, b, A, spec=SCHEMES["proposed"],
                             options=JointOptions(warm=False))
    assert des.verified
    sc = sc0.replace(energy_budget_j=1.01 * energy.flight_energy_j(sc0, des.trajectory_m))
    out = optimize_trajectory_ipopt(sc, des.trajectory_m, des.b, des.A_s,
                                    spec=SCHEMES["proposed"])
    v = verify(sc, out.trajectory_m, des.b, des.A_s, caps=True)
    assert v.ok, v.reasons
    assert out.objective == pytest.approx(v.objective, rel=1e-12)
    assert out.objective >= out.history[0]
    assert energy.flight_energy_j(sc, out.trajectory_m) <= sc.energy_budget_j


def test_second_eavesdropper_on_top_of_the_first_changes_nothing() -> None:
    """A twin eavesdropper (same position and threshold) adds only duplicate rows: from the
    same verified start the joint NLP reaches the same value."""
    sc = Scenario(slots=8)
    twin = sc.replace(eavesdropper_m=(sc.eavesdropper_m, sc.eavesdropper_m), gamma_e=1e-6)
    r = api.solve(sc, "proposed", "ao")
    one = jn.solve_joint_nlp(sc, r.trajectory_m, r.b, r.A_s, spec=SCHEMES["proposed"])
    two = jn.solve_joint_nlp(twin, r.trajectory_m, r.b, r.A_s, spec=SCHEMES["proposed"])
    assert one.verified and two.verified and two.from_ipopt
    assert two.objective == pytest.approx(one.objective, abs=1e-7)


def test_trust_region_step_with_two_targets_and_two_eavesdroppers() -> None:
    """The TR-SCA (CasADi gradients, epigraph of the worst eavesdropper) from a feasible
    trajectory with fixed beams: feasible steps only, never worse, and it moves."""
    from nlp_isac.steps.trajectory_sca import optimize_trajectory_sca

    sc = two_and_two()
    rho, b, A = jn.cold_start(sc, spec=SCHEMES["proposed"])
    # beams for the straight line: the joint NLP with the trajectory fixed
    des = jn.solve_joint_nlp(sc, rho, b, A, spec=SCHEMES["straight_flight"],
                             options=JointOptions(warm=False))
    assert des.verified
    out = optimize_trajectory_sca(sc, rho, des.b, des.A_s, spec=SCHEMES["proposed"])
    assert verify(sc, out.trajectory_m, des.b, des.A_s).ok
    assert out.objective > out.history[0] + 1e-3
    assert out.objective == pytest.approx(
        model.average_secrecy_rate(sc, out.trajectory_m, des.b, des.A_s), rel=1e-12)


def test_disk_lower_bounds_raise_only_the_disk_rows_of_their_slot() -> None:
    """The exchange's extra room goes to the disk-sample rows of eavesdropper j in slot n
    (rows slot by slot, E per slot), never to an exact eavesdropper's row."""
    shape = nodes.NodeShape(1, (0, 3))
    delta = np.array([[9.0, 9.0, 9.0], [0.0, 0.5, 0.0]])     # (J, N): eavesdropper 0 exact
    lb = symbolic.disk_lower_bounds(shape, 3, 1e-7, delta).reshape(3, 4)
    np.testing.assert_allclose(lb[:, 0], 1e-7)                 # the exact row, every slot
    np.testing.assert_allclose(lb[1, 1:], 0.5 + 1e-7)
    np.testing.assert_allclose(lb[[0, 2], 1:], 1e-7)
    inner = symbolic.disk_lower_bounds(shape, 3, 0.0, delta, slice(1, 2))
    np.testing.assert_allclose(inner, [0.0, 0.5, 0.5, 0.5])


@pytest.mark.parametrize("M", [3, 16])
def test_subspace_graph_with_disks_matches_the_full_graph(M: int) -> None:
    """The subspace form over every steering node of a shape with disks (user, 2 targets, an
    exact eavesdropper, 4 disk samples: K = 8 columns, rank <= min(K, M)) gives the full
    graph's outputs for the reconstructed M-dimensional design."""
    rng = np.random.default_rng(M)
    N = 5
    sc = random_nodes(rng, M, 2, 2, N).replace(eavesdropper_error_m=(0.0, 6.0))
    shape = nodes.node_shape(sc, 4)
    K = shape.n_steering
    assert K == 8
    rho = np.stack([rng.uniform(200, 400, N), rng.uniform(400, 600, N)], axis=-1)
    s = rng.uniform(-1.0, 1.0, (2, N, 4))
    T, rank = subspace.trajectory_map(sc, rho, shape=shape, samples=s)
    assert np.all(rank <= min(K, M)) and np.all(rank >= 3)   # close samples: near-collinear
    c = rng.normal(size=(N, K)) + 1j * rng.normal(size=(N, K))
    L = np.tril(rng.normal(size=(N, K, K)) + 1j * rng.normal(size=(N, K, K))) * 0.3
    Phi = subspace.steering_matrix(sc, rho, shape, s)
    b, A = subspace.from_coordinates(Phi @ T, c, L)
    flat = subspace.flat_samples(shape, s, N)
    ins = symbolic.trajectory_inputs(rho, c, L)
    _, _, _, T_re, T_im = symbolic.trajectory_inputs(rho, c, T)
    sub_out = symbolic.subspace_trajectory_functions(N, shape)(*ins, T_re, T_im,
                                                         symbolic.scenario_parameters(sc), M, flat)
    V = symbolic.covariance_factor(A)
    full_out = symbolic.trajectory_functions(M, N, "factor", shape).all(
        *symbolic.trajectory_inputs(rho, b, V), symbolic.scenario_parameters(sc), flat)
    for name, x, y in zip(symbolic.SLOT_OUTPUTS, sub_out, full_out, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        np.testing.assert_allclose(x, y, rtol=1e-8, atol=1e-9 * (1 + np.abs(y).max()),
                                   err_msg=name)


def test_band_rows_keep_a_target_out_of_a_disk_interval() -> None:
    """Band rows (Gamma_t >= Gamma_e): negative exactly where the target's distance lies in
    the eavesdropper's disk interval (on either side chosen), and conservative: a positive
    row implies d_t outside [d_min, d_max]."""
    sc = Scenario(slots=6, eavesdropper_error_m=8.0)
    shape = nodes.node_shape(sc)
    pairs = tuple(symbolic.band_pairs(sc, shape))
    assert pairs == ((0, 0),)
    assert symbolic.band_pairs(sc.replace(gamma_t=0.5e-6), shape) == []
    rng = np.random.default_rng(4)
    rho = np.stack([rng.uniform(200, 400, 400), rng.uniform(400, 600, 400)], axis=-1)
    d_min, d_max = uncertainty.distance_interval(sc, rho)
    d_t = nodes.distance_m(rho, sc.targets[0], sc.altitude_m)
    inside = (d_t >= d_min[0]) & (d_t <= d_max[0])
    assert inside.any() and (~inside).any()
    f = symbolic.band_functions(400, shape, pairs).margins
    p = symbolic.scenario_parameters(sc)
    one, zero = np.ones((1, 400)), np.zeros((1, 400))
    far = np.asarray(f(rho.T, p, one, zero)).ravel()
    near = np.asarray(f(rho.T, p, zero, one)).ravel()
    assert np.all(far[inside] < 0) and np.all(near[inside] < 0)
    assert np.all(d_t[far > 0] >= d_max[0][far > 0])
    assert np.all(d_t[near > 0] <= d_min[0][near > 0])
    above, below = symbolic.band_sides(sc, rho, shape)
    assert np.all(above + below == 1.0)


def test_methods_on_two_eavesdroppers_with_disks() -> None:
    """Through `schemes.solve`: joint_nlp_cold meets every disk's cap at 4000 distances;
    joint_nlp_from_ao warm-starts from ao_ipopt when ao's trust-region step lacks a feature
    (error disks) and is never below it."""
    sc = two_and_two(error_m=4.0, slots=8)
    cold = api.solve(sc, "proposed", "joint_nlp_cold")
    assert cold.verified, cold.message
    margin, _ = uncertainty.dense_check(sc, cold.trajectory_m, cold.b, cold.A_s)
    assert margin.min() >= -1e-6
    assert "disk_exchanges" in cold.stats
    warm = api.solve(sc, "proposed", "joint_nlp_from_ao")
    assert warm.stats["ao_method"] == "ao_ipopt"
    assert warm.verified and warm.objective >= warm.stats["ao_objective"] - 1e-9


def test_rows_met_by_less_than_the_margin_keep_the_verified_start_not_its_floored_copy() -> None:
    """A verified start at full power (a row met by less than the margin, as at knife
    edges): IPOPT may ask only what the start itself achieves. Before, the rows were read at
    IPOPT's x0, which carries the sensing floor (A_s + 1e-6 P_max I, M = 4 times that in
    power), so IPOPT's point overspent the power by ~4e-6 and every exchange stalled on it."""
    sc = two_and_two(error_m=4.0, slots=8)
    rho, b, A = jn.cold_start(sc, spec=SCHEMES["proposed"])
    des = jn.solve_joint_nlp(sc, rho, b, A, spec=SCHEMES["proposed"],
                             options=JointOptions(warm=False))
    assert des.verified, des.message
    k = 1.0 / (1.0 - model.margins(sc, des.trajectory_m, des.b, des.A_s).power)  # (N,)
    b_full, A_full = des.b * np.sqrt(k)[:, None], des.A_s * k[:, None, None]
    assert verify(sc, des.trajectory_m, b_full, A_full).ok
    out = jn.solve_joint_nlp(sc, des.trajectory_m, b_full, A_full, spec=SCHEMES["proposed"])
    assert out.ipopt_point is not None
    v = verify(sc, *out.ipopt_point)
    assert v.worst["power"] >= -1e-7, v.reasons
    assert v.ok, v.reasons
    assert out.exchanges <= 2, out.message


def test_joint_nlp_starts_from_the_first_sdr_iterate_with_several_eavesdropper_rows() -> None:
    """With several eavesdropper rows (per-slot SDPs, exchange rounds on the disks) the SDR
    start of joint_nlp stops after one SCA iteration unless the caller sets max_iterations;
    the paper's shape keeps the full SDR+SCA start (its slots solved one by one, ``per_slot``:
    the same subproblems without cvxpy's compilation)."""
    from nlp_isac.methods.nlp import start_beamforming_options

    paper = Scenario(slots=8)
    assert start_beamforming_options(paper, {}) == BeamformingOptions(per_slot=True)
    assert start_beamforming_options(paper.replace(eavesdropper_error_m=3.0), None) == (
        BeamformingOptions(max_iterations=1, per_slot=True))
    sc = two_and_two(error_m=4.0, slots=8)
    given = {"max_iterations": 4, "solver": "clarabel"}
    assert start_beamforming_options(sc, given) == BeamformingOptions(**given, per_slot=True)
    r = api.solve(sc, "proposed", "joint_nlp")
    assert r.verified, r.message
    assert r.stats["beamforming_iterations"] == 1
    assert r.objective >= r.stats["start_objective"] - 1e-12


@pytest.mark.slow
def test_budget_on_two_targets_and_two_eavesdroppers_with_disks() -> None:
    """docs/python.md's multi-node scenario at 2500 J (its starts used to be pulled onto the
    knife-edge band and fail): joint_nlp and ao_ipopt start from the energy-weighted DP
    path and return verified designs within the budget (about 40 s)."""
    sc = Scenario(target_m=((250.0, 480.0), (240.0, 560.0)),
                  eavesdropper_m=((350.0, 500.0), (330.0, 430.0)), eavesdropper_error_m=5.0,
                  energy_budget_j=2500.0)
    for method in ("joint_nlp", "ao_ipopt"):
        r = api.solve(sc, "proposed", method)
        assert r.verified and r.objective > 0.0, r.message
        assert r.stats["initial_trajectory"] == "dp (energy-weighted)"
        assert energy.flight_energy_j(sc, r.trajectory_m) <= 2500.0
        margin, _ = uncertainty.dense_check(sc, r.trajectory_m, r.b, r.A_s)
        assert margin.min() >= -1e-6


def test_trajectory_step_from_a_knife_edge_start_converges() -> None:
    """ao_ipopt's trajectory step from a verified start with a knife-edge slot (the paper's
    straight flight with a 5 m disk crosses the band at slot 6: the floor and the disk's cap
    met at equality: the floor below the NLP's margin 1e-7, the cap within 1e-6 of 0). Like
    the joint NLP, the step asks there only what the start achieves, so IPOPT starts
    feasible and converges; before, it ran into its iteration limit (300)."""
    from nlp_isac.steps import sdr

    sc = Scenario(slots=12, eavesdropper_error_m=5.0)
    rho = model.straight_trajectory(sc)
    assert np.flatnonzero(uncertainty.knife_edge(sc, rho)).tolist() == [5]
    bf = sdr.optimize_beamforming(sc, rho, spec=SCHEMES["proposed"],
                                          options=BeamformingOptions(max_iterations=1))
    assert bf.feasible
    mg = model.margins(sc, rho, bf.b, bf.A_s)
    assert mg.target[0, 5] < 1e-7                 # below the margin (-4.2e-7)
    assert mg.eavesdropper[0, 5] < 1e-6           # and the cap at it (4.2e-7)
    out = optimize_trajectory_ipopt(sc, rho, bf.b, bf.A_s, spec=SCHEMES["proposed"])
    assert out.status is Status.CONVERGED and out.iterations < 100, out.message
    assert verify(sc, out.trajectory_m, bf.b, bf.A_s).ok
    assert out.objective > out.history[0] + 0.05
