"""The paper's trajectory gradients (varrho, tau) and the trust-region SCA step (P5.l)."""

from __future__ import annotations

import designs
import numpy as np
import pytest
from designs import capped

from nlp_isac.core.options import TrajectoryScaOptions
from nlp_isac.core.result import Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.model import kernels, nodes, secrecy
from nlp_isac.model.verify import verify
from nlp_isac.steps import trajectory_sca
from nlp_isac.steps.sdr import optimize_beamforming

ANTENNAS = (1, 2, 4, 6)
FD_STEP_M = 1e-2


# --------------------------------------------------------------------------- helpers
def random_scenario(rng: np.random.Generator, M: int, N: int = 12) -> Scenario:
    """Nodes uniform in [200,400] x [400,600] m, random altitude and radio parameters."""
    def node() -> tuple[float, float]:
        return (float(rng.uniform(200, 400)), float(rng.uniform(400, 600)))

    return Scenario(user_m=node(), target_m=node(), eavesdropper_m=node(),
                    altitude_m=float(rng.uniform(80.0, 300.0)), antennas=M, slots=N,
                    p_max_w=float(rng.uniform(0.5, 2.0)),
                    beta0_db=float(rng.uniform(-65.0, -55.0)),
                    noise_dbm=float(rng.uniform(-95.0, -85.0)),
                    gamma_t=float(rng.uniform(0.5e-6, 2e-6)),
                    gamma_e=float(rng.uniform(0.5e-6, 2e-6)))


def random_design(rng: np.random.Generator, sc: Scenario
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """rho anywhere in [150,450] x [350,650] m (not a trajectory: the gradients are per slot),
    random complex b and a full-rank random A_s."""
    N, M = sc.slots, sc.antennas
    rho = np.stack([rng.uniform(150, 450, N), rng.uniform(350, 650, N)], axis=1)
    b = 0.4 * (rng.normal(size=(N, M)) + 1j * rng.normal(size=(N, M)))
    V = 0.3 * (rng.normal(size=(N, M, M)) + 1j * rng.normal(size=(N, M, M)))
    return rho, b, V @ np.conj(np.swapaxes(V, 1, 2))


def central_difference(f, rho: np.ndarray, h: float = FD_STEP_M) -> np.ndarray:
    """Per-slot gradient (N, 2) of a per-slot function f(rho) -> (N,) (slot n depends on
    rho[n] only, so all slots are perturbed at once)."""
    grad = np.empty_like(rho)
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        grad[:, k] = (f(rho + e) - f(rho - e)) / (2.0 * h)
    return grad


def assert_gradient_close(g: np.ndarray, fd: np.ndarray) -> None:
    scale = max(float(np.max(np.abs(fd))), 1e-300)
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6 * scale)


# --------------------------------------------------------------------------- paper gradients
@pytest.mark.parametrize("M", ANTENNAS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_objective_gradient_matches_finite_differences(M: int, seed: int) -> None:
    """varrho_u - varrho_e (eq:de_second_term_of_equation2) = d(R_u - R_e)/d rho[n]."""
    rng = np.random.default_rng(1000 * M + seed)
    sc = random_scenario(rng, M)
    rho, b, A = random_design(rng, sc)

    def diff(r: np.ndarray) -> np.ndarray:
        r_u, r_e = secrecy.rates(sc, r, b, A)
        return r_u - r_e

    terms = trajectory_sca.paper_gradients(sc, rho, b, A)
    fd = central_difference(diff, rho)
    assert np.max(np.abs(fd)) > 1e-6           # a real, non-trivial gradient
    assert_gradient_close(terms.objective_grad, fd)


@pytest.mark.parametrize("M", ANTENNAS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_beampattern_constraint_gradients_match_finite_differences(M: int, seed: int) -> None:
    """Xi_o / d_o^2 and its gradient from tau (eq:first-derivative_of_first_part_of_eta),
    the left sides of (23a), (23b), against secrecy.beampattern / d^2."""
    rng = np.random.default_rng(7000 + 100 * M + seed)
    sc = random_scenario(rng, M)
    rho, b, A = random_design(rng, sc)
    terms = trajectory_sca.paper_gradients(sc, rho, b, A)
    for name, node in (("target", sc.target_m), ("eavesdropper", sc.eavesdropper_m)):

        def ratio(r: np.ndarray, node=node) -> np.ndarray:
            d = nodes.distance_m(r, node, sc.altitude_m)
            phi = kernels.steering(d, sc.altitude_m, sc.antennas)
            return secrecy.beampattern(phi, b, A) / d**2

        np.testing.assert_allclose(getattr(terms, name), ratio(rho), rtol=1e-11)
        assert_gradient_close(getattr(terms, f"{name}_grad"), central_difference(ratio, rho))


@pytest.mark.parametrize("M", ANTENNAS)
def test_eta_xi_are_model_quantities(M: int) -> None:
    """eta_o = Phi_o^H E Phi_o + sigma^2 d_o^2 / beta0, xi_o = Phi_o^H A_s Phi_o + same
    (eq:eta_of_c, eq:mu_of_c), and R_u - R_e = log2 eta_u + log2 xi_e - log2 xi_u - log2 eta_e
    (eq:objective_function_expansion_equation2)."""
    rng = np.random.default_rng(42 + M)
    sc = random_scenario(rng, M)
    rho, b, A = random_design(rng, sc)
    lk = designs.links(sc, rho)
    E = kernels.covariance(b, A)
    nr = sc.noise_w / sc.beta0
    terms = trajectory_sca.paper_gradients(sc, rho, b, A)
    for o, d, phi in (("u", lk.d_u, lk.phi_u), ("e", lk.d_e, lk.phi_e)):
        np.testing.assert_allclose(getattr(terms, f"eta_{o}"),
                                   kernels.quad(phi, E) + nr * d**2, rtol=1e-11)
        np.testing.assert_allclose(getattr(terms, f"xi_{o}"),
                                   kernels.quad(phi, A) + nr * d**2, rtol=1e-11)
    r_u, r_e = secrecy.rates(sc, rho, b, A)
    split = (np.log2(terms.eta_u) + np.log2(terms.xi_e) - np.log2(terms.xi_u)
             - np.log2(terms.eta_e))
    np.testing.assert_allclose(split, r_u - r_e, rtol=1e-9, atol=1e-12)


def test_gradient_of_nadir_single_antenna_by_hand() -> None:
    """M = 1: eta = E + c d^2, xi = A + c d^2 (c = sigma^2/beta0), so
    d/drho log2(eta/xi) = log2(e) (2c/eta - 2c/xi) (rho - s): zero right above the node."""
    sc = Scenario(antennas=1, slots=2, start_m=(250.0, 520.0), end_m=(250.0, 520.0))
    rho = np.array([[250.0, 520.0], [260.0, 520.0]])    # slot 1 at the user's nadir
    b = np.full((2, 1), 0.3, complex)
    A = np.full((2, 1, 1), 0.1, complex)
    terms = trajectory_sca.paper_gradients(sc, rho, b, A)
    c = sc.noise_w / sc.beta0
    d2 = 10.0**2 + 200.0**2
    eta, xi = 0.09 + 0.1 + c * d2, 0.1 + c * d2
    expected_u = secrecy.LOG2E * (2 * c / eta - 2 * c / xi) * np.array([10.0, 0.0])
    lk = designs.links(sc, rho)
    d_e2 = lk.d_e[1] ** 2
    eta_e, xi_e = 0.19 + c * d_e2, 0.1 + c * d_e2
    rel_e = rho[1] - np.asarray(sc.eavesdropper_m)
    expected_e = secrecy.LOG2E * (2 * c / eta_e - 2 * c / xi_e) * rel_e
    np.testing.assert_allclose(terms.objective_grad[1], expected_u - expected_e, rtol=1e-10)


# --------------------------------------------------------------------------- (P5.l)
@pytest.mark.parametrize("caps", [True, False])
def test_trust_region_problem_is_dpp(caps: bool) -> None:
    prob = trajectory_sca.trust_region_problem(8, caps)
    assert prob.problem.is_dpp()
    assert prob is trajectory_sca.trust_region_problem(8, caps)       # cached per shape


def assert_step_result(sc: Scenario, rho0: np.ndarray, b: np.ndarray, A: np.ndarray,
                       r: trajectory_sca.TrajectoryResult, caps: bool) -> None:
    f0 = secrecy.average_secrecy_rate(sc, rho0, b, A)
    assert r.objective >= f0                                     # never worse
    assert r.objective == pytest.approx(secrecy.average_secrecy_rate(sc, r.trajectory_m, b, A),
                                        rel=1e-12)
    assert r.history[0] == pytest.approx(f0, rel=1e-12) and r.history[-1] == r.objective
    assert np.all(np.diff(r.history) > 0.0)                      # accepted steps improve
    # end points (1) exactly, speed (2) to 1e-6 relative
    np.testing.assert_array_equal(r.trajectory_m[0], sc.start_m)
    np.testing.assert_array_equal(r.trajectory_m[-1], sc.end_m)
    mg = secrecy.margins(sc, r.trajectory_m, b, A)
    assert mg.endpoints == 0.0
    assert mg.speed.min() >= -1e-6
    # (23a), (23b) hold to the step's own test (1e-9 relative)
    assert mg.target.min() >= -1e-9
    if caps:
        assert mg.eavesdropper.min() >= -1e-9
    assert verify(sc, r.trajectory_m, b, A, caps=caps).ok


@pytest.mark.parametrize("caps", [True, False])
def test_step_from_simple_beams(small_scenario: Scenario, arc_trajectory, simple_beams,
                                caps: bool) -> None:
    sc = small_scenario
    rho0 = arc_trajectory(sc, 50.0)
    b, A = simple_beams(sc, rho0)
    assert verify(sc, rho0, b, A).ok
    r = trajectory_sca.optimize_trajectory_sca(sc, rho0, b, A, spec=capped(caps))
    assert r.status in (Status.CONVERGED, Status.ITERATION_LIMIT)
    assert r.iterations > 0 and r.time_s > 0.0
    assert_step_result(sc, rho0, b, A, r, caps)
    assert r.objective > secrecy.average_secrecy_rate(sc, rho0, b, A)   # it does move


@pytest.mark.parametrize("caps", [True, False])
def test_step_with_optimized_beams_keeps_active_constraints(
        small_scenario: Scenario, arc_trajectory, caps: bool) -> None:
    """Beams from the beamforming step sit on their constraints (the eavesdropper cap is
    tight): the step must still improve without breaking them."""
    sc = small_scenario
    rho0 = arc_trajectory(sc, 50.0)
    bf = optimize_beamforming(sc, rho0, spec=capped(caps))
    assert bf.feasible
    r = trajectory_sca.optimize_trajectory_sca(sc, rho0, bf.b, bf.A_s, spec=capped(caps))
    assert_step_result(sc, rho0, bf.b, bf.A_s, r, caps)
    assert r.objective > bf.objective + 0.05          # 2.436 -> 2.621 on this start


def test_iteration_limit(small_scenario: Scenario, arc_trajectory, simple_beams) -> None:
    sc = small_scenario
    rho0 = arc_trajectory(sc, 50.0)
    b, A = simple_beams(sc, rho0)
    r = trajectory_sca.optimize_trajectory_sca(sc, rho0, b, A,
                                               options=TrajectoryScaOptions(max_iterations=1))
    assert r.status == Status.ITERATION_LIMIT
    assert r.iterations == 1
    assert_step_result(sc, rho0, b, A, r, True)


def test_rejecting_acceptor_keeps_the_start(small_scenario: Scenario, arc_trajectory,
                                            simple_beams) -> None:
    sc = small_scenario
    rho0 = arc_trajectory(sc, 50.0)
    b, A = simple_beams(sc, rho0)
    seen: list[np.ndarray] = []

    def accept(rho: np.ndarray) -> tuple[float, bool]:
        seen.append(np.array(rho))
        return (1.0, True) if np.array_equal(rho, rho0) else (2.0, False)

    r = trajectory_sca.optimize_trajectory_sca(sc, rho0, b, A, accept=accept)
    np.testing.assert_array_equal(r.trajectory_m, rho0)
    assert r.objective == 1.0 and r.history == [1.0]
    assert r.status == Status.CONVERGED        # the radius shrinks below its minimum
    assert len(seen) >= 2


def test_two_slots_have_nothing_to_move(simple_beams) -> None:
    sc = Scenario(slots=2, duration_s=20.0)
    rho0 = secrecy.straight_trajectory(sc)
    b, A = simple_beams(sc, rho0)
    r = trajectory_sca.optimize_trajectory_sca(sc, rho0, b, A)
    assert r.status == Status.CONVERGED and r.iterations == 0
    np.testing.assert_array_equal(r.trajectory_m, rho0)


# --------------------------------------------------------------------------- CasADi gradients
@pytest.mark.parametrize("M", ANTENNAS)
def test_casadi_gradients_match_the_paper_formulas(M: int) -> None:
    """The TR-SCA's CasADi AD gradients against the paper's hand formulas (the oracle of the
    one-target, one-eavesdropper case): varrho_u - varrho_e, and tau of (23a), (23b)."""
    rng = np.random.default_rng(700 + M)
    for _ in range(3):
        sc = random_scenario(rng, M)
        rho, b, A = random_design(rng, sc)
        paper = trajectory_sca.paper_gradients(sc, rho, b, A)
        ad = trajectory_sca.casadi_terms(sc, rho, b, A)
        scale = np.max(np.abs(paper.objective_grad))
        np.testing.assert_allclose(ad["secrecy_grad"][0], paper.objective_grad, rtol=1e-8,
                                   atol=1e-10 * scale)
        np.testing.assert_allclose(ad["grad_rate_u"] - ad["grad_rate_e"][0],
                                   paper.objective_grad, rtol=1e-8, atol=1e-10 * scale)
        # (23a) scaled: d/drho (zeta_t / (Gamma_t d_t^2)) = target_grad / Gamma_t
        for ours, theirs, sign in ((ad["grad_target"][0], paper.target_grad / sc.gamma_t, 1.0),
                                   (ad["grad_eavesdropper"][0],
                                    paper.eavesdropper_grad / sc.gamma_e, -1.0)):
            s = np.max(np.abs(theirs))
            np.testing.assert_allclose(sign * ours, theirs, rtol=1e-8, atol=1e-10 * s)
        np.testing.assert_allclose(ad["target"][0] + 1.0, paper.target / sc.gamma_t, rtol=1e-10)
        np.testing.assert_allclose(1.0 - ad["eavesdropper"][0],
                                   paper.eavesdropper / sc.gamma_e, rtol=1e-10)


def test_casadi_gradient_step_matches_the_paper_step(small_scenario: Scenario, arc_trajectory,
                                                     simple_beams) -> None:
    """One target, one eavesdropper: the step with CasADi gradients and the step with the
    paper's formulas end at the same point (up to round-off amplified by the SOCPs)."""
    sc = small_scenario
    rho0 = arc_trajectory(sc, 40.0)
    b, A = simple_beams(sc, rho0)
    runs = {src: trajectory_sca.optimize_trajectory_sca(sc, rho0, b, A, spec=SCHEMES["proposed"],
                                            options=TrajectoryScaOptions(gradients=src))
            for src in ("casadi", "paper")}
    assert runs["casadi"].objective > runs["casadi"].history[0]
    assert runs["casadi"].objective == pytest.approx(runs["paper"].objective, rel=1e-6)
    with pytest.raises(ValueError, match="gradients"):
        trajectory_sca.optimize_trajectory_sca(sc, rho0, b, A,
                                               options=TrajectoryScaOptions(gradients="hand"))


# --------------------------------------------------------------------------- curved floors
@pytest.fixture(scope="module")
def straight_paper_design() -> tuple[Scenario, np.ndarray, np.ndarray, np.ndarray]:
    """The paper's straight flight with its beamforming step's beams, whose target floors
    (13c) are tight (~1 s)."""
    sc = Scenario()
    rho = secrecy.straight_trajectory(sc)
    bf = optimize_beamforming(sc, rho, spec=SCHEMES["straight_flight"])
    assert bf.feasible
    return sc, rho, bf.b, bf.A_s


def test_second_order_correction_steps_back_inside_a_curved_floor(
        straight_paper_design) -> None:
    """At radius V/20 the tangent step leaves the curved floor (23a) by 1e-4 (the radius
    would have to shrink about 30-fold to stay within FEAS_MARGIN); `correct_bounds` moves
    each violated bound by its row's linearization error, and the re-solved step at the
    same radius meets the floor and still gains (0.861 -> 0.892 bps/Hz)."""
    from nlp_isac.backends import conic

    sc, rho, b, A = straight_paper_design
    V, f0 = sc.v_step_m, secrecy.average_secrecy_rate(sc, rho, b, A)
    prob, load = trajectory_sca._subproblem(sc, b, A, True, "auto")
    load(rho)
    prob.radius.value = 0.05

    def step() -> np.ndarray:
        assert conic.solve(prob.problem, "clarabel", {"warm_start": False}).solved
        cand = rho.copy()
        cand[1:-1] += V * prob.z.value
        return cand

    first = step()
    before = [row[2].value.copy() for row in prob.bound_rows()]
    assert secrecy.margins(sc, first, b, A).target.min() < -1e-5
    assert trajectory_sca.correct_bounds(prob, sc, first, b, A, caps=True)
    # the floor's bound moved up by the linearization error where the floor was missed
    value, grad, bound, _ = prob.bound_rows()[0]
    truth = secrecy.margins(sc, first, b, A).target[0, 1:-1] + 1.0
    error = value.value + np.sum(grad.value * prob.z.value, axis=1) - truth
    missed = truth < before[0]
    assert np.any(missed)
    np.testing.assert_allclose(bound.value[missed], before[0][missed] + error[missed],
                               rtol=0, atol=1e-15)
    np.testing.assert_array_equal(bound.value[~missed], before[0][~missed])
    second = step()
    mg = secrecy.margins(sc, second, b, A)
    assert mg.target.min() >= 0.0 and mg.eavesdropper[:, 1:-1].min() >= 0.0
    assert secrecy.average_secrecy_rate(sc, second, b, A) > f0 + 0.02


def test_step_along_a_curved_floor_does_not_crawl(straight_paper_design) -> None:
    """From the straight flight's beams, whose floors are tight, the step moved the paper's
    flight only from 0.8611 to 0.8630 bps/Hz (every tangent step left the floor, the radius
    fell below its minimum after 24 solves); with the corrections it reaches 1.285."""
    sc, rho, b, A = straight_paper_design
    r = trajectory_sca.optimize_trajectory_sca(sc, rho, b, A)
    assert_step_result(sc, rho, b, A, r, True)
    assert r.objective > secrecy.average_secrecy_rate(sc, rho, b, A) + 0.3


def _paper_sums(X: np.ndarray, d: np.ndarray, D: float, nr: float) -> tuple:
    """The paper's eta and iota sums over i < j, written out (the reference)."""
    M = X.shape[-1]
    i, j = np.triu_indices(M, k=1)
    k = (j - i)[None, :]
    arg = np.angle(X[:, i, j]) + np.pi * k * D / d[:, None]
    mag = np.abs(X[:, i, j])
    eta = np.real(np.trace(X, axis1=1, axis2=2)) + 2 * np.sum(mag * np.cos(arg), axis=1) \
        + nr * d**2
    s = np.sum(2 * np.pi * mag * np.sin(arg) * k * D / d[:, None] ** 3, axis=1)
    return eta, s


@pytest.mark.parametrize("M", [8, 65, 128])
def test_the_paper_sums_are_quadratic_forms_in_the_steering_vector(M: int) -> None:
    """eta = a^H X a + (sigma^2/beta0) d^2 and its i < j sine sum is (1/d) d(a^H X a)/dd:
    the quadratic form that replaces the entry-by-entry sums above LARGE_M antennas agrees
    with them to rounding (relative 1e-12: sums of M^2 terms against two matrix-vector
    products), and at and below LARGE_M the paper's sums are what runs, bit for bit."""
    from nlp_isac.core.constants import LARGE_M
    from nlp_isac.steps import trajectory_sca as T

    rng = np.random.default_rng(M)
    V = rng.normal(size=(6, M, 3)) + 1j * rng.normal(size=(6, M, 3))
    X = V @ np.conj(np.swapaxes(V, 1, 2)) / M
    d = rng.uniform(200.0, 450.0, 6)
    ref_eta, ref_s = _paper_sums(X, d, 200.0, 1e-3)
    eta, s = T._eta_terms_quadratic(X, d, 200.0, 1e-3)
    np.testing.assert_allclose(eta, ref_eta, rtol=1e-12)
    np.testing.assert_allclose(s, ref_s, rtol=0, atol=1e-12 * np.max(np.abs(ref_s)))
    got = T._eta_terms(X, d, 200.0, 1e-3)
    want = (eta, s) if M > LARGE_M else (ref_eta, ref_s)
    assert all(np.array_equal(g, w) for g, w in zip(got, want, strict=True))
