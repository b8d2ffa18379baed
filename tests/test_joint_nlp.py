"""The direct joint NLP of (P1) (`nlp_isac.methods.joint`): model agreement, statuses, caching."""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np
import pytest

from nlp_isac import symbolic
from nlp_isac.core.options import JOINT_PARAMETERIZATIONS, JointOptions
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.methods import joint as jn
from nlp_isac.methods.api import solve_schemes
from nlp_isac.model import secrecy, subspace
from nlp_isac.model.verify import verify

SLOTS = 8


@functools.cache
def small() -> tuple[Scenario, dict[str, Result]]:
    """The paper scenario with 8 slots and its AO designs (verified, feasible starts)."""
    sc = Scenario(slots=SLOTS)
    return sc, solve_schemes(sc, ["proposed", "no_sensing_security", "straight_flight"], "ao")


def random_point(rng: np.random.Generator, sc: Scenario
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    N, M = sc.slots, sc.antennas
    rho = secrecy.straight_trajectory(sc) + rng.normal(scale=10.0, size=(N, 2))
    b = 0.3 * (rng.normal(size=(N, M)) + 1j * rng.normal(size=(N, M)))
    V = 0.2 * (rng.normal(size=(N, M, M)) + 1j * rng.normal(size=(N, M, M)))
    return rho, b, V @ np.conj(np.swapaxes(V, 1, 2))


def solver_for(sc: Scenario, scheme: str, parameterization: str = "full") -> jn.JointSolver:
    spec = SCHEMES[scheme]
    return jn.joint_solver(sc.antennas, sc.slots, caps=spec.sensing_security,
                           fixed_trajectory=spec.fixed_trajectory,
                           parameterization=parameterization)


def parameters_for(sc: Scenario, rho: np.ndarray, parameterization: str) -> np.ndarray:
    """The NLP parameter vector of the proposed scheme's solver at reference trajectory rho."""
    js = solver_for(sc, "proposed", parameterization)
    basis = subspace.tangent_map if parameterization == "tangent" else subspace.trajectory_map
    return js.parameters(sc, rho, basis(sc, rho)[0])


# --------------------------------------------------------------------------- the model
def test_triangular_factor_reproduces_psd_matrices_also_singular() -> None:
    rng = np.random.default_rng(1)
    M = 4
    for rank in (0, 1, 2, 4):
        V = rng.normal(size=(3, M, rank)) + 1j * rng.normal(size=(3, M, rank))
        A = V @ np.conj(np.swapaxes(V, 1, 2))
        L = jn.triangular_factor(A)
        np.testing.assert_allclose(L @ np.conj(np.swapaxes(L, 1, 2)), A, atol=1e-12)
        np.testing.assert_array_equal(np.triu(L, 1), 0.0)
        d = np.diagonal(L, axis1=1, axis2=2)
        assert np.all(np.abs(d.imag) < 1e-14) and np.all(d.real >= -1e-14)


@pytest.mark.parametrize("scheme", ["proposed", "no_sensing_security", "straight_flight"])
def test_nlp_agrees_with_numpy_model(scheme: str) -> None:
    """f and g of the NLP equal the numpy objective and margins; pack/unpack round-trips."""
    sc = Scenario(slots=6, user_m=(240.0, 530.0), p_max_w=1.3)
    spec = SCHEMES[scheme]
    js = solver_for(sc, scheme)
    rng = np.random.default_rng(7)
    rho, b, A = random_point(rng, sc)
    if spec.fixed_trajectory:
        rho = secrecy.straight_trajectory(sc)
    rho[0], rho[-1] = sc.start_m, sc.end_m
    rho_ref = rho + rng.normal(scale=5.0, size=rho.shape) * (not spec.fixed_trajectory)
    x = js.pack(sc, rho, b, jn.triangular_factor(A), rho_ref)
    rho2, b2, A2 = js.unpack(sc, x, rho_ref)
    np.testing.assert_allclose(rho2, rho, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b2, b, atol=1e-12)
    np.testing.assert_allclose(A2, A, atol=1e-12)
    f, g = (np.asarray(v, dtype=float).ravel() for v in js.evaluate(x, js.parameters(sc,
                                                                                      rho_ref)))
    r_u, r_e = secrecy.rates(sc, rho, b, A)
    assert f[0] == pytest.approx(-np.mean(r_u - r_e), rel=1e-10)
    mg = secrecy.margins(sc, rho, b, A)
    rows = js.layout.g
    np.testing.assert_allclose(g[rows["target"]], mg.target[0], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(g[rows["power"]], mg.power, rtol=1e-10, atol=1e-12)
    assert ("eavesdropper" in rows) == spec.sensing_security
    if spec.sensing_security:
        np.testing.assert_allclose(g[rows["eavesdropper"]], mg.eavesdropper[0], rtol=1e-10,
                                   atol=1e-12)
    assert ("speed" in rows) == (not spec.fixed_trajectory)
    if not spec.fixed_trajectory:
        np.testing.assert_allclose(g[rows["speed"]], 1.0 - (1.0 - mg.speed) ** 2, rtol=1e-10,
                                   atol=1e-12)
    assert js.layout.g.size == len(g)
    assert rows == jn.constraint_rows(sc.slots, caps=spec.sensing_security,
                                      fixed_trajectory=spec.fixed_trajectory)


def test_derivatives_finite_at_degenerate_points() -> None:
    """No sqrt/norm_2 at zero: zero steps, zero beams and zero A_s give finite derivatives."""
    sc = Scenario(slots=6)
    js = solver_for(sc, "proposed")
    x = ca.SX.sym("x", js.layout.x.size)
    p = ca.SX.sym("p", js.evaluate.size1_in(1))
    f, g = js.evaluate(x, p)
    lam = ca.SX.sym("lam", js.layout.g.size)
    lag = f + ca.dot(lam, g)
    derivs = ca.Function("d", [x, p, lam], [ca.gradient(f, x), ca.jacobian(g, x),
                                            ca.hessian(lag, x)[0]])
    rho = secrecy.straight_trajectory(sc)
    rho[2] = rho[3] = rho[1]                      # two zero-length steps
    x0 = np.zeros(js.layout.x.size)                # b = 0, L = 0 ...
    x0[js.layout.x["z"]] = 0.0                     # ... and rho = rho_ref exactly
    for out in derivs(x0, js.parameters(sc, rho), np.ones(js.layout.g.size)):
        assert np.all(np.isfinite(np.asarray(out.full())))


# --------------------------------------------------------------------------- solving
@pytest.mark.parametrize("scheme", ["proposed", "no_sensing_security", "straight_flight"])
def test_from_ao_design_verified_and_no_worse(scheme: str) -> None:
    sc, ao = small()
    spec = SCHEMES[scheme]
    r = ao[scheme]
    out = jn.solve_joint_nlp(sc, r.trajectory_m, r.b, r.A_s, spec=spec)
    assert out.status is Status.CONVERGED and out.return_status == "Solve_Succeeded"
    assert out.verified and out.start_verified
    assert out.objective >= r.objective - 1e-12
    assert out.start_objective == pytest.approx(r.objective, rel=1e-12)
    v = verify(sc, out.trajectory_m, out.b, out.A_s, caps=spec.sensing_security)
    assert v.ok, v.reasons
    assert out.objective == v.objective
    assert out.iterations > 0 and out.ipopt_time_s > 0.0
    assert out.lam_g.shape == (len(out.lam_g),) and np.all(np.isfinite(out.lam_g))
    np.testing.assert_array_equal(out.trajectory_m[0], sc.start_m)
    np.testing.assert_array_equal(out.trajectory_m[-1], sc.end_m)
    if spec.fixed_trajectory:
        np.testing.assert_array_equal(out.trajectory_m, r.trajectory_m)
    # IPOPT's smooth objective (no [.]^+) never exceeds the verifier's
    assert out.nlp_objective <= out.ipopt_objective + 1e-9


def test_multipliers_speed_up_a_repeated_solve() -> None:
    sc, ao = small()
    r = ao["proposed"]
    first = jn.solve_joint_nlp(sc, r.trajectory_m, r.b, r.A_s, spec=SCHEMES["proposed"])
    cold = jn.solve_joint_nlp(sc, first.trajectory_m, first.b, first.A_s, spec=SCHEMES["proposed"])
    warm = jn.solve_joint_nlp(sc, first.trajectory_m, first.b, first.A_s, spec=SCHEMES["proposed"],
                              lam_g0=first.lam_g)
    assert warm.status is Status.CONVERGED and warm.verified
    assert warm.objective == pytest.approx(first.objective, abs=1e-6)
    assert warm.iterations < cold.iterations


def test_iteration_limit_keeps_the_verified_start() -> None:
    sc, ao = small()
    r = ao["proposed"]
    out = jn.solve_joint_nlp(sc, r.trajectory_m, r.b, r.A_s, spec=SCHEMES["proposed"],
                             options=JointOptions(max_iter=1))
    assert out.status is Status.ITERATION_LIMIT
    assert out.return_status == "Maximum_Iterations_Exceeded" and out.iterations == 1
    assert out.verified and out.objective >= r.objective
    if not out.from_ipopt:
        np.testing.assert_array_equal(out.b, r.beam)


def test_stall_stop_fires_only_in_the_last_barrier_stage() -> None:
    """With ``stall_rtol`` = 1 every iteration counts as stalled, so IPOPT stops ("acceptable")
    at the first iteration (``stall_iterations`` = 1) of its last barrier stage: fewer
    iterations than the converged solve, and the same value to 1e-6 (an early barrier stage
    would be further off). ``stall_iterations`` = 0 is IPOPT's own test: it converges."""
    sc, ao = small()
    r = ao["proposed"]

    def solve(**options: float) -> jn.JointNlpResult:
        return jn.solve_joint_nlp(sc, r.trajectory_m, r.b, r.A_s, spec=SCHEMES["proposed"],
                                  options=JointOptions(parameterization="subspace", **options))

    ref = solve(stall_iterations=0)
    stop = solve(stall_rtol=1.0, stall_iterations=1)
    assert ref.status is Status.CONVERGED and ref.return_status == "Solve_Succeeded"
    assert stop.status is Status.ACCEPTABLE
    assert stop.return_status == "Solved_To_Acceptable_Level" and stop.verified
    assert stop.iterations < ref.iterations
    assert stop.objective == pytest.approx(ref.objective, abs=1e-6)


@pytest.mark.parametrize("parameterization", JOINT_PARAMETERIZATIONS)
def test_infeasible_problem_maps_to_a_status_and_keeps_the_start(parameterization: str) -> None:
    """A target floor 1000x too high (posed through the parameter vector): no solution."""
    sc, ao = small()
    r = ao["proposed"]
    p = parameters_for(sc, r.trajectory_m, parameterization)
    p[symbolic.PARAMETER_NAMES.index("gamma_t0")] *= 1e3
    out = jn.solve_joint_nlp(sc, r.trajectory_m, r.b, r.A_s, spec=SCHEMES["proposed"],
                             parameters=p, options=JointOptions(parameterization=parameterization))
    assert out.parameterization == parameterization
    assert out.status in (Status.INFEASIBLE, Status.SOLVER_ERROR)
    assert out.return_status in ("Infeasible_Problem_Detected", "Restoration_Failed")
    assert out.verified and not out.from_ipopt
    assert out.objective == pytest.approx(r.objective, rel=1e-12)
    np.testing.assert_array_equal(out.trajectory_m, r.trajectory_m)


@pytest.mark.parametrize("parameterization", JOINT_PARAMETERIZATIONS)
def test_nan_in_evaluation_is_a_solver_error(parameterization: str) -> None:
    sc, ao = small()
    r = ao["proposed"]
    p = parameters_for(sc, r.trajectory_m, parameterization)
    p[symbolic.PARAMETER_NAMES.index("gain")] = np.nan
    out = jn.solve_joint_nlp(sc, r.trajectory_m, r.b, r.A_s, spec=SCHEMES["proposed"],
                             parameters=p, options=JointOptions(parameterization=parameterization))
    assert out.status is Status.SOLVER_ERROR
    assert out.return_status == "Invalid_Number_Detected"
    assert out.verified and not out.from_ipopt
    np.testing.assert_array_equal(out.A_s, r.A_s)


def test_non_finite_start_is_not_run() -> None:
    sc, ao = small()
    r = ao["proposed"]
    b = r.beam.copy()
    b[2, 1] = np.nan
    out = jn.solve_joint_nlp(sc, r.trajectory_m, b, r.A_s, spec=SCHEMES["proposed"])
    assert out.status is Status.SOLVER_ERROR and out.iterations == 0
    assert not out.verified


def test_solver_built_once_per_shape_and_serves_other_scenarios() -> None:
    sc, ao = small()
    r = ao["proposed"]
    jn.solve_joint_nlp(sc, r.trajectory_m, r.b, r.A_s, spec=SCHEMES["proposed"])
    misses = jn.build._build.cache_info().misses
    sc2 = sc.replace(user_m=(245.0, 515.0), eavesdropper_m=(355.0, 505.0), p_max_w=1.1)
    out = jn.solve_joint_nlp(sc2, r.trajectory_m, r.b, r.A_s, spec=SCHEMES["proposed"])
    assert jn.build._build.cache_info().misses == misses
    assert out.build_time_s == 0.0
    assert out.verified
    assert verify(sc2, out.trajectory_m, out.b, out.A_s, caps=True).ok
    first = solver_for(sc, "proposed")
    assert first.build_time_s > 0.0
    assert solver_for(sc2, "proposed") is first
    assert solver_for(sc, "no_sensing_security") is not first


def test_solvers_of_one_shape_share_the_derivatives_and_solve_the_same() -> None:
    """Other IPOPT options (an exchange round's warm start with multipliers) make another
    solver of the same shape: it reuses the graph's gradient, Jacobian and Hessian
    functions instead of generating them again (a second build costs a fraction of the
    first), and solves bit for bit like a solver built from scratch."""
    sc, ao = small()
    r = ao["proposed"]
    N, M = sc.slots, sc.antennas
    shape = dict(caps=True, parameterization="full")
    jn.build._build.cache_clear()
    jn.build._graph.cache_clear()
    first = jn.joint_solver(M, N, ipopt_options={"max_iter": 61}, **shape)
    again = jn.joint_solver(M, N, ipopt_options={"max_iter": 62}, **shape)
    assert again.solver is not first.solver
    assert again.build_time_s < 0.5 * first.build_time_s
    jn.build._build.cache_clear()
    jn.build._graph.cache_clear()
    fresh = jn.joint_solver(M, N, ipopt_options={"max_iter": 62}, **shape)
    assert fresh.build_time_s > again.build_time_s
    x0 = fresh.pack(sc, r.trajectory_m, r.beam, jn.triangular_factor(r.A_s), r.trajectory_m)
    p = fresh.parameters(sc, r.trajectory_m)
    kw = {"x0": x0, "p": p, "lbg": 1e-7, "ubg": np.inf}
    a, b = again.solver(**kw), fresh.solver(**kw)
    assert again.solver.stats()["iter_count"] == fresh.solver.stats()["iter_count"] > 0
    assert np.array_equal(np.asarray(a["x"]), np.asarray(b["x"]))


def test_cold_start_converges_to_a_verified_design() -> None:
    sc = Scenario(slots=6)
    rho, b, A = jn.cold_start(sc, spec=SCHEMES["no_sensing_security"])
    np.testing.assert_array_equal(rho, secrecy.straight_trajectory(sc))
    out = jn.solve_joint_nlp(sc, rho, b, A, spec=SCHEMES["no_sensing_security"],
                             options=JointOptions(warm=False))
    assert out.status is Status.CONVERGED and out.verified and out.from_ipopt
    assert out.objective > 0.5


def test_shape_errors() -> None:
    sc, ao = small()
    r = ao["proposed"]
    with pytest.raises(ValueError):
        jn.solve_joint_nlp(sc, r.trajectory_m[:-1], r.b, r.A_s, spec=SCHEMES["proposed"])
    with pytest.raises(ValueError):
        jn.joint_solver(4, 2, caps=True)
