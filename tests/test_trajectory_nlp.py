"""The exact IPOPT trajectory step (P4) with fixed beams."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from designs import arc_trajectory, capped, simple_beams

from nlp_isac.backends import ipopt
from nlp_isac.core.options import TrajectoryIpoptOptions
from nlp_isac.core.result import Status
from nlp_isac.core.scenario import Scenario, paper_scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.model import secrecy
from nlp_isac.model.verify import verify
from nlp_isac.steps import trajectory_ipopt


# --------------------------------------------------------------------------- fixtures
@functools.cache
def paper_start() -> tuple[Scenario, np.ndarray, np.ndarray, np.ndarray]:
    """Paper scenario, a feasible arc start and feasible beams (margins >= 0.05)."""
    sc = paper_scenario()
    rho0 = arc_trajectory(sc, 50.0)
    b, A = simple_beams(sc, rho0)
    return sc, rho0, b, A


def strictly_feasible(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray, *,
                      caps: bool) -> bool:
    mg = secrecy.margins(sc, rho, b, A)
    worst = [mg.target.min(), mg.speed.min(), mg.endpoints, mg.power.min()]
    if caps:
        worst.append(mg.eavesdropper.min())
    return min(worst) >= 0.0


def test_fixture_start_is_feasible() -> None:
    sc, rho0, b, A = paper_start()
    v = verify(sc, rho0, b, A, caps=True)
    assert v.ok, v.reasons
    assert min(v.worst["target"], v.worst["eavesdropper"], v.worst["speed"]) > 0.05
    assert v.objective > 0.1


# --------------------------------------------------------------------------- the step
@pytest.mark.parametrize("caps", [True, False])
def test_improves_feasible_start_on_paper_scenario(caps: bool) -> None:
    sc, rho0, b, A = paper_start()
    f0 = secrecy.average_secrecy_rate(sc, rho0, b, A)
    r = trajectory_ipopt.optimize_trajectory_ipopt(sc, rho0, b, A, spec=capped(caps))
    assert r.status == Status.CONVERGED
    assert r.trajectory_m.shape == (sc.slots, 2)
    assert r.objective >= f0
    assert r.objective > f0 + 0.02          # IPOPT really moves on this start (0.18 -> 0.26)
    assert r.objective == pytest.approx(secrecy.average_secrecy_rate(sc, r.trajectory_m, b, A),
                                        rel=1e-12)
    assert r.history == [pytest.approx(f0), pytest.approx(r.objective)]
    assert r.iterations > 0 and r.time_s > 0.0
    v = verify(sc, r.trajectory_m, b, A, caps=caps)
    assert v.ok, v.reasons
    assert strictly_feasible(sc, r.trajectory_m, b, A, caps=caps)
    np.testing.assert_array_equal(r.trajectory_m[0], sc.start_m)
    np.testing.assert_array_equal(r.trajectory_m[-1], sc.end_m)


def test_iteration_limit_returns_feasible_point_no_worse() -> None:
    sc, rho0, b, A = paper_start()
    f0 = secrecy.average_secrecy_rate(sc, rho0, b, A)
    r = trajectory_ipopt.optimize_trajectory_ipopt(sc, rho0, b, A, spec=SCHEMES["proposed"],
                                     options=TrajectoryIpoptOptions(max_iter=1))
    assert r.status == Status.ITERATION_LIMIT
    assert r.iterations == 1
    assert r.objective >= f0
    assert r.history[0] == pytest.approx(f0) and r.history[-1] == r.objective
    assert verify(sc, r.trajectory_m, b, A, caps=True).ok


def test_solver_is_built_once_and_serves_other_scenarios() -> None:
    sc, rho0, b, A = paper_start()
    trajectory_ipopt.optimize_trajectory_ipopt(sc, rho0, b, A, spec=SCHEMES["proposed"])
    misses = trajectory_ipopt._build_solver.cache_info().misses
    ts = trajectory_ipopt.trajectory_solver(sc.antennas, sc.slots, caps=True,
                              ipopt_options={"max_iter": TrajectoryIpoptOptions().max_iter,
                                             "tol": TrajectoryIpoptOptions().tol})
    r1 = trajectory_ipopt.optimize_trajectory_ipopt(sc, rho0, b, A, spec=SCHEMES["proposed"])
    # another scenario of the same shape (moved user, more power): same solver, no rebuild
    sc2 = sc.replace(user_m=(240.0, 540.0), p_max_w=1.2)
    b2, A2 = simple_beams(sc2, rho0)
    r2 = trajectory_ipopt.optimize_trajectory_ipopt(sc2, rho0, b2, A2, spec=SCHEMES["proposed"])
    assert trajectory_ipopt._build_solver.cache_info().misses == misses
    assert trajectory_ipopt.trajectory_solver(sc.antennas, sc.slots, caps=True,
                                ipopt_options={"max_iter": TrajectoryIpoptOptions().max_iter,
                                               "tol": TrajectoryIpoptOptions().tol}) is ts
    assert r1.status == r2.status == Status.CONVERGED
    assert r2.objective >= secrecy.average_secrecy_rate(sc2, rho0, b2, A2)
    assert verify(sc2, r2.trajectory_m, b2, A2, caps=True).ok
    # a different shape or constraint set is a different solver
    assert trajectory_ipopt.trajectory_solver(sc.antennas, sc.slots, caps=False) is not ts


def test_accept_callable_decides() -> None:
    sc, rho0, b, A = paper_start()
    calls: list[np.ndarray] = []

    def reject_all_but_start(rho: np.ndarray) -> tuple[float, bool]:
        calls.append(np.array(rho))
        is_start = np.array_equal(rho, rho0)
        return (1.0 if is_start else 2.0), is_start

    r = trajectory_ipopt.optimize_trajectory_ipopt(sc, rho0, b, A, spec=SCHEMES["proposed"],
                                     accept=reject_all_but_start)
    assert len(calls) == 2
    np.testing.assert_array_equal(r.trajectory_m, rho0)
    assert r.objective == 1.0 and r.history == [1.0]
    assert r.status == Status.CONVERGED       # IPOPT's status is reported all the same


def test_infeasible_start_is_repaired() -> None:
    """rho0 violating the speed limit: IPOPT's feasible point is returned."""
    sc, rho0, b, A = paper_start()
    bad = rho0.copy()
    bad[5] += np.array([15.0, 0.0])
    assert secrecy.margins(sc, bad, b, A).speed.min() < 0.0
    r = trajectory_ipopt.optimize_trajectory_ipopt(sc, bad, b, A, spec=SCHEMES["proposed"])
    assert r.status == Status.CONVERGED
    assert verify(sc, r.trajectory_m, b, A, caps=True).ok


def test_invalid_numbers_keep_rho0() -> None:
    sc, rho0, b, A = paper_start()
    b_nan = b.copy()
    b_nan[3, 0] = np.nan
    r = trajectory_ipopt.optimize_trajectory_ipopt(sc, rho0, b_nan, A, spec=SCHEMES["proposed"])
    assert r.status == Status.SOLVER_ERROR
    np.testing.assert_array_equal(r.trajectory_m, rho0)


def test_two_slots_have_nothing_to_optimize() -> None:
    sc = Scenario(slots=2, duration_s=20.0)
    rho0 = secrecy.straight_trajectory(sc)
    b, A = simple_beams(sc, rho0)
    r = trajectory_ipopt.optimize_trajectory_ipopt(sc, rho0, b, A, spec=SCHEMES["proposed"])
    assert r.status == Status.CONVERGED and r.iterations == 0
    np.testing.assert_array_equal(r.trajectory_m, rho0)


def test_status_mapping() -> None:
    expected = {
        "Solve_Succeeded": Status.CONVERGED,
        "Solved_To_Acceptable_Level": Status.ACCEPTABLE,
        "Maximum_Iterations_Exceeded": Status.ITERATION_LIMIT,
        "Maximum_CpuTime_Exceeded": Status.ITERATION_LIMIT,
        "Infeasible_Problem_Detected": Status.INFEASIBLE,
        "Restoration_Failed": Status.SOLVER_ERROR,
        "Invalid_Number_Detected": Status.SOLVER_ERROR,
        "Error_In_Step_Computation": Status.SOLVER_ERROR,
        "Search_Direction_Becomes_Too_Small": Status.SOLVER_ERROR,
    }
    for ipopt_status, status in expected.items():
        assert ipopt.map_status(ipopt_status) == status


def test_shape_errors() -> None:
    sc, rho0, b, A = paper_start()
    with pytest.raises(ValueError):
        trajectory_ipopt.optimize_trajectory_ipopt(sc, rho0[:-1], b, A, spec=SCHEMES["proposed"])


# --------------------------------------------------------------------------- subspace form
@functools.cache
def beamformed(M: int) -> tuple[Scenario, np.ndarray, np.ndarray, np.ndarray]:
    """An 8-slot scenario, an arc and the beamforming step's (b, A_s) there (in the span)."""
    from nlp_isac.steps.sdr import optimize_beamforming

    sc = Scenario(slots=8, antennas=M)
    rho0 = arc_trajectory(sc, 30.0)
    bf = optimize_beamforming(sc, rho0, spec=SCHEMES["proposed"])
    return sc, rho0, bf.b, bf.A_s


@pytest.mark.parametrize("M", [6, 24])
def test_subspace_form_gives_the_full_step(M: int) -> None:
    """Beams in the steering span of rho0: the M-independent NLP returns the full one's point."""
    sc, rho0, b, A = beamformed(M)
    assert trajectory_ipopt.span_coefficients(sc, rho0, b, A, 1e-9) is not None
    out = {p: trajectory_ipopt.optimize_trajectory_ipopt(sc, rho0, b, A, spec=SCHEMES["proposed"],
                                           options=TrajectoryIpoptOptions(parameterization=p))
           for p in ("subspace", "full")}
    assert out["subspace"].iterations == out["full"].iterations > 0
    np.testing.assert_allclose(out["subspace"].trajectory_m, out["full"].trajectory_m,
                               atol=1e-6)
    assert out["subspace"].objective == pytest.approx(out["full"].objective, abs=1e-9)
    ts = trajectory_ipopt.trajectory_solver(M, 8, caps=True, ipopt_options={
        "max_iter": 300, "tol": 1e-8}, parameterization="subspace")
    assert ts is trajectory_ipopt.trajectory_solver(64, 8, caps=True, ipopt_options={
        "max_iter": 300, "tol": 1e-8}, parameterization="subspace")


def test_beams_outside_the_span_use_the_full_form() -> None:
    sc, rho0, b, A = beamformed(6)
    rng = np.random.default_rng(2)
    b2 = b + 1e-3 * (rng.normal(size=b.shape) + 1j * rng.normal(size=b.shape))
    assert trajectory_ipopt.span_coefficients(sc, rho0, b2, A, 1e-9) is None
    auto = trajectory_ipopt.optimize_trajectory_ipopt(sc, rho0, b2, A, spec=SCHEMES["proposed"])
    full = trajectory_ipopt.optimize_trajectory_ipopt(sc, rho0, b2, A, spec=SCHEMES["proposed"],
                                        options=TrajectoryIpoptOptions(parameterization="full"))
    np.testing.assert_array_equal(auto.trajectory_m, full.trajectory_m)
    with pytest.raises(ValueError, match="parameterization"):
        trajectory_ipopt.optimize_trajectory_ipopt(sc, rho0, b, A, spec=SCHEMES["proposed"],
                                     options=TrajectoryIpoptOptions(parameterization="fancy"))
