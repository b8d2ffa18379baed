"""The joint NLP with K users (issue 26, item 3): the CasADi K-user graphs against the numpy
model at random points (every decision space, both objectives, both eavesdropper models),
K = 2 and 3 designs that verify and never fall below their K-user SDR start, the "min"
objective through its epigraph, the per-user cold start and polish, the exact IPOPT
trajectory step with K fixed beams, and the refusal of error disks with several users before
any solve."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from nlp_isac import symbolic
from nlp_isac.core.options import BeamformingOptions, JointOptions
from nlp_isac.core.result import Result
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.io import results_file
from nlp_isac.methods import api, nlp
from nlp_isac.methods import joint as jn
from nlp_isac.methods.joint import users as joint_users
from nlp_isac.methods.joint.warm import start_point
from nlp_isac.model import nodes, secrecy, subspace, uncertainty
from nlp_isac.model.verify import verify
from nlp_isac.steps import multiuser_step, trajectory_ipopt

U2 = ((240.0, 530.0), (330.0, 430.0))
U3 = (*U2, (150.0, 450.0))
#: Two eavesdroppers (the worst per stream by the epigraph w).
E2 = ((400.0, 300.0), (200.0, 200.0))
#: Relative agreement of the NLP's rows with the numpy model: the same algebra in a different
#: order of floating-point operations (Dirichlet kernels for the subspace forms).
RTOL = 1e-9


def scenario(users: tuple, **changes: object) -> Scenario:
    return Scenario(slots=6, user_m=users, antennas=4).replace(**changes)


# --------------------------------------------------------------------------- the graphs
def random_x(js: jn.JointSolver, sc: Scenario, rho_ref: np.ndarray, T: np.ndarray | None,
             rng: np.random.Generator) -> np.ndarray:
    """A random decision vector, the coordinates a start holds fixed (beyond a slot's basis
    rank; one phase per beam) at 0, as IPOPT sees them."""
    N, K, M = sc.slots, sc.n_users, sc.antennas
    b0 = rng.normal(size=(N, K, M)) + 1j * rng.normal(size=(N, K, M))
    st = start_point(js, sc, rho_ref, b0, np.zeros((N, M, M), complex), JointOptions(),
                     nodes.node_shape(sc), None)
    if T is not None:
        np.testing.assert_allclose(st.T, T)
    x = rng.normal(scale=0.3, size=js.layout.x.size)
    x[js.layout.x["z"]] *= 0.3
    x[st.lbx == st.ubx] = 0.0
    return x


@pytest.mark.parametrize(("users", "parameterization", "objective", "cancels", "eaves"), [
    (U2, "full", "sum", False, None),
    (U2, "subspace", "min", True, None),
    (U2, "tangent", "sum", False, None),
    (U3, "full", "min", False, E2),
    (U3, "subspace", "sum", True, E2),
])
def test_the_nlp_is_the_numpy_k_user_model_at_random_points(users: tuple, parameterization: str,
                                                            objective: str, cancels: bool,
                                                            eaves: tuple | None) -> None:
    """f and every row of g equal the numpy model (`secrecy.evaluate`, `secrecy.margins`) of
    the unpacked design: rates per user, per stream and eavesdropper, the worst-eavesdropper
    and min epigraphs, floors, caps and power of the whole covariance."""
    sc = scenario(users, antennas=6, objective=objective, eavesdropper_cancels_streams=cancels)
    if eaves is not None:
        sc = sc.replace(eavesdropper_m=eaves)
    K, N = sc.n_users, sc.slots
    shape = nodes.node_shape(sc)
    assert shape.users == K and shape.cancels == cancels and shape.n_steering == K + 1 + len(
        sc.eavesdroppers)
    js = jn.joint_solver(sc.antennas, N, caps=True, parameterization=parameterization,
                         shape=shape, fair=objective == "min")
    rng = np.random.default_rng(5)
    rho_ref = secrecy.straight_trajectory(sc) + rng.normal(scale=5.0, size=(N, 2))
    rho_ref[0], rho_ref[-1] = sc.start_m, sc.end_m
    T = {"subspace": subspace.trajectory_map, "tangent": subspace.tangent_map}.get(
        parameterization)
    T = None if T is None else T(sc, rho_ref, shape=shape)[0]
    x = random_x(js, sc, rho_ref, T, rng)
    pv = js.parameters(sc, rho_ref, T)
    f, g = (np.asarray(v, float).ravel() for v in js.evaluate(x, pv))
    rho, b, A = js.unpack(sc, x, rho_ref, T)
    assert b.shape == (N, K, sc.antennas)
    v, mg, rows = secrecy.evaluate(sc, rho, b, A), secrecy.margins(sc, rho, b, A), js.layout.g
    if js.layout.epigraph:        # w (N, K): g holds w_k - R_e,k per stream and eavesdropper
        w = x[js.layout.x["w"]].reshape(N, K).T
        np.testing.assert_allclose(
            g[rows["worst"]], np.transpose(w[:, None] - v.rate_e, (2, 0, 1)).ravel(),
            rtol=RTOL, atol=RTOL)
        per_user = np.mean(v.rate_u - w, axis=1)
    else:
        per_user = np.mean(v.secrecy_diff[:, 0], axis=1)
    if objective == "min":        # f = -t; the rows (1/N) sum_n (R_k - R_e,k) - t
        t = float(x[js.layout.x["t"]][0])
        assert f[0] == -t
        np.testing.assert_allclose(g[rows["fair"]], per_user - t, rtol=RTOL, atol=RTOL)
    else:
        assert "fair" not in rows
        assert f[0] == pytest.approx(-np.sum(per_user), rel=RTOL, abs=RTOL)
    for name, want in (("target", mg.target), ("eavesdropper", mg.eavesdropper)):
        np.testing.assert_allclose(g[rows[name]], want.T.ravel(), rtol=RTOL, atol=RTOL)
    np.testing.assert_allclose(g[rows["power"]], mg.power, rtol=RTOL, atol=RTOL)
    np.testing.assert_allclose(g[rows["speed"]], 1.0 - (1.0 - mg.speed) ** 2, rtol=RTOL,
                               atol=RTOL)


@pytest.mark.parametrize("cancels", [False, True])
def test_the_slot_graph_is_the_numpy_k_user_algebra(cancels: bool) -> None:
    """The mapped per-slot graph (beams (M, K N)) against `secrecy.evaluate` at a random
    design: every user's rate, every stream's eavesdropper rates and differences (row k E +
    r), margins of the whole covariance, to 1e-9."""
    sc = scenario(U3, eavesdropper_m=E2, eavesdropper_cancels_streams=cancels)
    K, N, M = sc.n_users, sc.slots, sc.antennas
    shape = nodes.node_shape(sc)
    rng = np.random.default_rng(9)
    rho = secrecy.straight_trajectory(sc) + rng.normal(scale=20.0, size=(N, 2))
    b = 0.4 * (rng.normal(size=(N, K, M)) + 1j * rng.normal(size=(N, K, M)))
    V = 0.3 * (rng.normal(size=(N, M, M)) + 1j * rng.normal(size=(N, M, M)))
    tf = symbolic.trajectory_functions(M, N, "factor", shape)
    out = dict(zip(symbolic.SLOT_OUTPUTS, (np.asarray(o, float) for o in tf.all(
        *symbolic.trajectory_inputs(rho, b, V), symbolic.scenario_parameters(sc))),
        strict=True))
    v = secrecy.evaluate(sc, rho, b, V @ np.conj(np.swapaxes(V, 1, 2)))
    E = len(sc.eavesdroppers)
    np.testing.assert_allclose(out["rate_u"], v.rate_u, rtol=RTOL)
    np.testing.assert_allclose(out["rate_e"], v.rate_e.reshape(K * E, N), rtol=RTOL)
    np.testing.assert_allclose(out["secrecy_diff"], v.secrecy_diff.reshape(K * E, N),
                               rtol=RTOL, atol=RTOL)
    np.testing.assert_allclose(out["target_margin"], v.target_margin, rtol=RTOL, atol=RTOL)
    np.testing.assert_allclose(out["eavesdropper_margin"], v.eavesdropper_margin, rtol=RTOL,
                               atol=RTOL)
    np.testing.assert_allclose(out["power_margin"].ravel(), v.power_margin, rtol=RTOL,
                               atol=RTOL)
    # the cautious eavesdropper sees less interference: its rates are at least as high
    other = secrecy.evaluate(sc.replace(eavesdropper_cancels_streams=not cancels), rho, b,
                             V @ np.conj(np.swapaxes(V, 1, 2)))
    hi, lo = (v, other) if cancels else (other, v)
    assert np.all(hi.rate_e >= lo.rate_e) and np.any(hi.rate_e > lo.rate_e + 1e-3)


# --------------------------------------------------------------------------- the solves
@functools.cache
def solved(users: tuple, scheme: str = "proposed", method: str = "joint_nlp",
           **changes: object) -> tuple[Scenario, Result]:
    sc = scenario(users, **changes)
    return sc, api.solve(sc, scheme, method)


@pytest.mark.parametrize(("users", "scheme"), [(U2, "proposed"), (U3, "proposed"),
                                               (U2, "no_sensing_security"),
                                               (U2, "straight_flight")])
def test_k_user_designs_verify_and_beat_their_sdr_start(users: tuple, scheme: str) -> None:
    sc, r = solved(users, scheme)
    K = sc.n_users
    spec = SCHEMES[scheme]
    assert r.b.shape == (sc.slots, K, sc.antennas)
    v = verify(sc, r.trajectory_m, r.b, r.A_s, caps=spec.sensing_security)
    assert r.verified and v.ok, v.reasons
    assert r.objective == v.objective
    # the start: the K-user SDR recovery on the AO's candidates, recomputed here
    found, stats = joint_users.users_start(sc, spec, nlp.users_start_options(None))
    assert found is not None and stats["initial_trajectory"] == r.stats["initial_trajectory"]
    assert r.stats["start_verified"]
    assert r.stats["start_objective"] == pytest.approx(found[4]["objective"], rel=1e-12)
    start = verify(sc, found[1], found[2], found[3], caps=spec.sensing_security)
    assert start.ok and start.objective == pytest.approx(
        r.stats["start_objective"], rel=1e-12)
    assert r.objective >= r.stats["start_objective"]          # never below the start
    if spec.fixed_trajectory:   # the per-slot SDR start is close to the optimum already
        np.testing.assert_array_equal(r.trajectory_m, secrecy.straight_trajectory(sc))
    else:                       # moving the trajectory with the beams gains
        assert r.stats["from_ipopt"] and r.objective > r.stats["start_objective"] + 1e-3


def test_adding_a_user_with_a_zero_beam_never_lowers_the_sum() -> None:
    """The K = 1 design with a zero beam for a second user is feasible for K = 2 (the same
    covariance) and worth the same (the new user's rate is 0); joint_nlp warm-started from it
    keeps at least that value (issue 26: sum secrecy nondecreasing in K)."""
    one = scenario(U2[0])
    r1 = api.solve(one, "proposed", "joint_nlp")
    sc = scenario(U2)
    N, _, M = r1.b.shape
    b = np.concatenate([r1.b, np.zeros((N, 1, M), complex)], axis=1)
    warm = Result("proposed", "joint_nlp", r1.status, r1.trajectory_m, b, r1.A_s,
                  r1.objective_history, dict(r1.stats))
    v = verify(sc, warm.trajectory_m, warm.b, warm.A_s)
    assert v.ok and v.objective == pytest.approx(r1.objective, rel=1e-12)
    r2 = api.solve(sc, "proposed", "joint_nlp", warm_start=warm)
    assert r2.stats["initial_trajectory"].startswith("warm start")
    assert r2.verified and r2.objective >= r1.objective
    assert r2.objective > r1.objective + 1e-3       # the second user's beam gains


def test_the_beam_floor_seeds_only_unserved_users() -> None:
    sc = scenario(U3)
    rho = secrecy.straight_trajectory(sc)
    rng = np.random.default_rng(1)
    b = 0.1 * (rng.normal(size=(sc.slots, 3, 4)) + 0j)
    b[:, 2] = 0.0                      # user 3 unserved
    b[2, 1] = 0.0                      # user 2 off in one slot only
    floor = 1e-6 * sc.p_max_w
    got = jn.warm.beam_floor(sc, rho, b, floor)
    np.testing.assert_array_equal(got[:, :2], b[:, :2])
    np.testing.assert_allclose(np.sum(np.abs(got[:, 2]) ** 2, axis=1), floor, rtol=1e-12)
    h = nodes.nodes(sc, rho).h_users[2]
    np.testing.assert_allclose(np.abs(np.sum(h.conj() * got[:, 2], axis=1)),
                               np.linalg.norm(h, axis=1) * np.sqrt(floor), rtol=1e-12)
    one = b[:, 0]
    assert jn.warm.beam_floor(scenario(U2[0]), rho, one, floor) is one


def test_the_k_user_start_options() -> None:
    """The K-user start runs `USERS_START_ITERATIONS` SCA iterations per slot unless the
    caller gives ``max_iterations``; the rest of the section is the caller's."""
    assert nlp.users_start_options(None).max_iterations == nlp.USERS_START_ITERATIONS == 3
    bf = nlp.users_start_options({"max_iterations": 7, "solver": "scs"})
    assert (bf.max_iterations, bf.solver) == (7, "scs")
    assert nlp.users_start_options({"tolerance": 1e-3}) == BeamformingOptions(
        max_iterations=3, tolerance=1e-3)


def test_the_cautious_eavesdropper_model_verifies_and_costs_rate() -> None:
    sc, r = solved(U2, eavesdropper_cancels_streams=True)
    assert r.verified and verify(sc, r.trajectory_m, r.b, r.A_s).ok
    # an eavesdropper that removes the other streams can only learn more
    _, plain = solved(U2)
    sc_plain = scenario(U2)
    assert secrecy.average_secrecy_rate(sc_plain, r.trajectory_m, r.b, r.A_s) >= r.objective


def test_the_min_objective_maximizes_the_least_user() -> None:
    sc, r = solved(U2, objective="min")
    assert r.verified and verify(sc, r.trajectory_m, r.b, r.A_s).ok
    per_user = np.mean(secrecy.user_secrecy_rates(sc, r.trajectory_m, r.b, r.A_s), axis=1)
    assert r.objective == pytest.approx(np.min(per_user), rel=1e-12)
    # the epigraph t <= (1/N) sum_n (R_k - R_e,k) <= the true average of [.]^+ of every user
    assert r.stats["nlp_objective"] <= r.objective + 1e-9
    assert r.stats["nlp_objective"] == pytest.approx(r.objective, abs=1e-6)
    assert r.objective > r.stats["start_objective"] + 1e-3
    # the sum design leaves its least user less than the min design gives it (this instance)
    sc_sum, r_sum = solved(U2)
    least_of_sum = np.min(np.mean(secrecy.user_secrecy_rates(
        sc_sum, r_sum.trajectory_m, r_sum.b, r_sum.A_s), axis=1))
    assert r.objective > least_of_sum + 0.1
    # and with the sum objective the NLP has no epigraph t
    shape = nodes.node_shape(sc)
    assert jn.joint_solver(4, 6, caps=True, shape=shape, fair=True).layout.fair
    assert not jn.joint_solver(4, 6, caps=True, shape=shape).layout.fair


def test_the_cold_start_and_its_solve_for_k_users() -> None:
    sc = scenario(U2)
    rho, b, A = jn.cold_start(sc, spec=SCHEMES["proposed"])
    assert b.shape == (sc.slots, 2, sc.antennas)
    power = np.sum(np.abs(b) ** 2, axis=2)                           # equal split, then
    np.testing.assert_allclose(power[:, 0], power[:, 1], rtol=1e-12)  # one scale per slot
    # the beams alone within the caps (the isotropic A_s may exceed them, as for K = 1)
    assert np.all(secrecy.margins(sc, rho, b, 0.0 * A).eavesdropper >= 0.0)
    h = nodes.nodes(sc, rho).h_users                                  # per-user MRT
    for k in range(2):
        cos = np.abs(np.sum(h[k].conj() * b[:, k], axis=1)) / (
            np.linalg.norm(h[k], axis=1) * np.linalg.norm(b[:, k], axis=1))
        np.testing.assert_allclose(cos, 1.0, rtol=1e-12)
    _, r = solved(U2, method="joint_nlp_cold")
    assert r.verified and verify(sc, r.trajectory_m, r.b, r.A_s).ok


def test_subnormal_coordinates_give_a_finite_start() -> None:
    """A beam of a user left without rate can come out of the SDR with coordinates of
    ~1e-310 (subnormal), where numpy's ``z / |z|`` is inf: the phase reference and the
    triangular factor treat such entries as 0 instead of starting IPOPT from NaN."""
    c = np.array([[[1e-310 + 2e-310j, 5e-311, 0.0], [0.3 + 0.1j, 0.2, 0.1j]]])
    rotated, where = jn.factors.phase_fixed(c)
    assert np.all(np.isfinite(rotated)) and where.sum() == 2
    np.testing.assert_allclose(np.abs(rotated), np.abs(c), rtol=1e-15)
    assert abs(rotated[0, 1, 0].imag) < 1e-15 and rotated[0, 1, 0].real > 0.0
    A = np.diag([1e-310, 1.0, 0.0]).astype(complex)[None]
    assert np.all(np.isfinite(jn.triangular_factor(A)))


def test_the_polish_keeps_every_users_rate() -> None:
    """`barrier_residue_removed` with K beams: a slot takes a candidate only when no user's
    secrecy rate and no margin drops."""
    sc = scenario(U2)
    rng = np.random.default_rng(2)
    N, M = sc.slots, sc.antennas
    rho = secrecy.straight_trajectory(sc)
    b = 0.3 * (rng.normal(size=(N, 2, M)) + 1j * rng.normal(size=(N, 2, M)))
    V = 1e-3 * (rng.normal(size=(N, M, M)) + 1j * rng.normal(size=(N, M, M)))
    b2, A2 = jn.barrier_residue_removed(sc, rho, b, V, caps=False)
    A = V @ np.conj(np.swapaxes(V, 1, 2))
    before = secrecy.user_secrecy_rates(sc, rho, b, A)
    after = secrecy.user_secrecy_rates(sc, rho, b2, A2)
    assert np.all(after >= before)
    assert np.any(np.sum(after, axis=0) > np.sum(before, axis=0))      # something was freed
    np.testing.assert_allclose(secrecy.power_w(b2, A2), secrecy.power_w(b, A), rtol=1e-12)


def test_the_exchange_adds_each_streams_worst_distance() -> None:
    """The disk samples are shared by the streams; where only stream 2's sampled worst rate
    falls short of its refined one, stream 2's worst distance is what enters the samples."""
    sc = scenario(U2, eavesdropper_error_m=15.0)
    shape = nodes.node_shape(sc, 9)
    rng = np.random.default_rng(4)
    N, M = sc.slots, sc.antennas
    rho = secrecy.straight_trajectory(sc) + rng.normal(0.0, 10.0, (N, 2))
    b = 0.1 * (rng.normal(size=(N, 2, M)) + 1j * rng.normal(size=(N, 2, M)))
    X = 0.1 * (rng.normal(size=(N, M, M)) + 1j * rng.normal(size=(N, M, M)))
    A = X @ np.conj(np.swapaxes(X, -1, -2))
    wc = uncertainty.worst_case(sc, rho, b, A)
    assert not np.allclose(wc.d_rate[0], wc.d_rate[1])           # the streams differ
    samples = symbolic.initial_samples(shape, N, 3)
    E = shape.n_rows
    sampled = np.zeros((2 * E, N))
    sampled[:E] = wc.rate_e[0, 0]          # stream 1 sampled at its worst: no gap
    new, changed, info = symbolic.exchange_samples(
        sc, rho, b, A, samples, shape, caps=False, sampled_rate_e=sampled, exchange_slots=3,
        rate_tol=1e-9, turn=np.zeros((1, N), dtype=int))
    assert changed == N and info["rate_gap_max"] == pytest.approx(np.max(wc.rate_e[1, 0]))
    want = nodes.samples_for_distance(sc, rho, np.asarray(wc.d_rate[1]))[0]     # stream 2's
    np.testing.assert_array_equal(new[0, :, -3], want)
    np.testing.assert_array_equal(new[0, :, :-3], samples[0, :, :-3])


def _dense_against_file(sc: Scenario, path, scheme: str, method: str = "joint_nlp") -> None:
    """A stored design of ``path`` checked at 4000 distances per disk: its per-user,
    per-eavesdropper rates (the worst position of each disk for each stream) agree with the
    dense maximum to 1e-6 (and bound it), and every cap holds there."""
    import h5py

    _, results = results_file.read_results(path)
    r = results[(scheme, method)]
    assert r.verified, r.message
    with h5py.File(path) as f:
        stored = np.asarray(f[f"solutions/{scheme}/{method}/rate_eavesdroppers_bps_hz"])
    stored = np.moveaxis(stored, -1, 0)                                # (K, J, N)
    margin, dense = uncertainty.dense_check(sc, r.trajectory_m, r.b, r.A_s, samples=4000)
    assert stored.shape == dense.shape == (sc.n_users, sc.n_eavesdroppers, sc.slots)
    # the stored worst case bounds the samples, up to the rounding of log2(1 + SINR) taken
    # in two orders of operations (the disk's closed form against the sampled points): the
    # paper-sized values here (0.1 to 0.6 bps/Hz) differ by up to 2.3e-12 (5 m and 10 m disks)
    assert np.all(stored >= dense - 1e-10)
    np.testing.assert_allclose(stored, dense, rtol=0, atol=1e-6)
    if SCHEMES[scheme].sensing_security:
        assert margin.min() >= -1e-6                 # every cap, 4000 points per disk


def _run_file(tmp_path, sc: Scenario, schemes: str, method: str = "joint_nlp",
              *options: str):
    from nlp_isac.cli import app

    toml, out = tmp_path / "s.toml", tmp_path / "r.h5"
    toml.write_text(sc.to_toml(), encoding="utf-8")
    assert app.main(["run", "--scenario", str(toml), "--method", method, "--schemes",
                     schemes, "--out", str(out), "--quiet", *options]) == 0
    return out


def test_error_disks_with_k_users_by_the_joint_nlp(tmp_path) -> None:
    """K = 2 with an error disk: ``run --method joint_nlp`` writes a verified design whose
    stored per-user eavesdropper rates a dense check confirms."""
    sc = scenario(U2, eavesdropper_error_m=5.0)
    _dense_against_file(sc, _run_file(tmp_path, sc, "proposed"), "proposed")


@pytest.mark.slow
def test_error_disks_with_k_users_every_user_every_eavesdropper(tmp_path) -> None:
    """Two eavesdroppers with disks of 5 and 10 m, with and without sensing security: the
    dense check for every user and every eavesdropper."""
    sc = scenario(U2, eavesdropper_m=E2, gamma_e=(1e-6, 1e-6), eavesdropper_error_m=(5.0, 10.0))
    out = _run_file(tmp_path, sc, "proposed,no_sensing_security")
    for scheme in ("proposed", "no_sensing_security"):
        _dense_against_file(sc, out, scheme)


def test_into_disk_caps_scales_exactly_the_violated_slots() -> None:
    """A slot over a cap somewhere on a disk is scaled by 1 / (1 - m), m its least rigorous
    scaled cap margin: its least margin becomes 0 (the beampattern is linear in the
    covariance); the other slots are left bit for bit."""
    sc = scenario(U2, eavesdropper_error_m=15.0)
    rng = np.random.default_rng(6)
    N, M = sc.slots, sc.antennas
    rho = secrecy.straight_trajectory(sc)
    b = rng.normal(size=(N, 2, M)) + 1j * rng.normal(size=(N, 2, M))
    b *= np.linspace(0.005, 0.5, N)[:, None, None]          # small slots meet the caps
    A = np.zeros((N, M, M), complex)
    low = np.min(uncertainty.worst_case(sc, rho, b, A).cap_bound, axis=0)
    over = low < 0.0
    assert over.any() and not over.all()
    b2, A2 = multiuser_step.into_disk_caps(sc, rho, b, A)
    np.testing.assert_array_equal(b2[~over], b[~over])
    np.testing.assert_allclose(b2[over], b[over] / np.sqrt(1.0 - low[over])[:, None, None],
                               rtol=1e-15)
    after = np.min(uncertainty.worst_case(sc, rho, b2, A2).cap_bound, axis=0)
    np.testing.assert_allclose(after[over], 0.0, atol=1e-9)
    assert np.all(after >= -1e-9)


def test_the_ao_sdr_step_takes_error_disks_on_the_straight_flight() -> None:
    """``ao`` on the straight flight (no trajectory step) with K = 2 and a disk: the K-user
    SDR step's design verifies, and a dense check at 4000 points per disk confirms each
    stream's worst-case rate and the caps."""
    sc = scenario(U2, eavesdropper_error_m=5.0, gamma_e=1.5e-6)   # off the knife edge
    r = api.solve(sc, "straight_flight", "ao")
    assert r.verified, r.message
    margin, dense = uncertainty.dense_check(sc, r.trajectory_m, r.b, r.A_s, samples=4000)
    stored = secrecy.eavesdropper_rates(sc, r.trajectory_m, r.b, r.A_s)
    assert np.all(stored >= dense - 1e-12)
    np.testing.assert_allclose(stored, dense, rtol=0, atol=1e-6)
    assert margin.min() >= -1e-6


@pytest.mark.slow
def test_error_disks_with_k_users_by_ao_ipopt(tmp_path) -> None:
    """The AO with the IPOPT trajectory step takes them too: its K-user SDR step at 9 rows
    per disk scaled into the caps over each disk, its trajectory step with the samples
    exchanged per stream; the dense check of the stored rates."""
    sc = scenario(U2, eavesdropper_error_m=5.0)
    out = _run_file(tmp_path, sc, "proposed", "ao_ipopt", "--options",
                    '{"ao": {"max_outer": 2}}')
    _dense_against_file(sc, out, "proposed", "ao_ipopt")
    _, results = results_file.read_results(out)
    assert "exact-trajectory" in results[("proposed", "ao_ipopt")].stats["solver"]


# --------------------------------------------------------------------------- the (P4) step
@pytest.mark.parametrize("objective", ["sum", pytest.param("min", marks=pytest.mark.slow)])
def test_the_ipopt_trajectory_step_takes_k_users(objective: str) -> None:
    """The exact (P4) step with K fixed beams: its rows against the numpy model at a random
    trajectory (per-stream epigraph, the min rows), and from the K-user SDR start a verified
    trajectory no worse than the start."""
    sc = scenario(U3, eavesdropper_m=E2, objective=objective)
    spec = SCHEMES["proposed"]
    found, _ = joint_users.users_start(sc, spec, BeamformingOptions())
    assert found is not None
    _, rho0, b, A, st = found
    shape = nodes.node_shape(sc)
    ts = trajectory_ipopt.trajectory_solver(sc.antennas, sc.slots, caps=True, shape=shape,
                                            fair=objective == "min")
    rng = np.random.default_rng(4)
    rho = rho0 + np.vstack([np.zeros(2), rng.normal(scale=5.0, size=(sc.slots - 2, 2)),
                            np.zeros(2)])
    x = np.concatenate([rho[1:-1].ravel(), rng.uniform(0.0, 2.0, ts.layout.x.size - 8)])
    g = np.asarray(ts.evaluate(x, ts.pack_parameters(sc, b, A)), dtype=float).ravel()
    v, rows = secrecy.evaluate(sc, rho, b, A), ts.layout.g
    w = x[ts.layout.x["w"]].reshape(sc.slots, 3).T                         # (K, N)
    np.testing.assert_allclose(g[rows["worst"]], np.transpose(
        w[:, None] - v.rate_e, (2, 0, 1)).ravel(), rtol=RTOL, atol=RTOL)
    np.testing.assert_allclose(g[rows["target"]], v.target_margin[:, 1:-1].T.ravel(),
                               rtol=RTOL, atol=RTOL)
    assert ("fair" in rows) == (objective == "min")
    if objective == "min":
        t = float(x[ts.layout.x["t"]][0])
        np.testing.assert_allclose(g[rows["fair"]], np.mean(v.rate_u - w, axis=1) - t,
                                   rtol=RTOL, atol=RTOL)
    r = trajectory_ipopt.optimize_trajectory_ipopt(sc, rho0, b, A, spec=spec)
    check = verify(sc, r.trajectory_m, b, A)
    assert check.ok and r.objective == check.objective
    assert r.objective >= st["objective"]
