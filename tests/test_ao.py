"""Alternating optimization and the four schemes: small-scenario behaviour, failure handling,
and regression floors on the paper scenario."""

from __future__ import annotations

from typing import Any

import designs
import numpy as np
import pytest

import nlp_isac.methods.ao
import nlp_isac.steps.protocol
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES, SchemeSpec, default_schemes
from nlp_isac.methods.api import solve
from nlp_isac.model import secrecy
from nlp_isac.model.verify import verify
from nlp_isac.steps.sdr import BeamformingResult, optimize_beamforming

#: Regression floors on the paper scenario (best known: proposed 3.301, no_sensing_security
#: 3.303, straight_flight 0.861 bps/Hz); a drop below means the method got worse.
FLOOR_PROPOSED = 3.10
FLOOR_STRAIGHT = 0.85


def assert_monotone_history(r: Result) -> None:
    h = np.asarray(r.objective_history)
    assert h.size >= 1 and np.all(np.isfinite(h))
    assert np.all(np.diff(h) >= 0.0), h
    assert h[-1] == pytest.approx(r.objective, rel=1e-9, abs=1e-12)


# --------------------------------------------------------------------------- small scenario
def test_small_all_schemes_verify(small_results: dict[str, Result],
                                  small_scenario: Scenario) -> None:
    sc = small_scenario
    assert list(small_results) == list(default_schemes())
    for name, r in small_results.items():
        assert r.scheme == name and r.method == "ao"
        assert r.verified, (name, r.message)
        assert r.status in (Status.CONVERGED, Status.ITERATION_LIMIT, Status.ACCEPTABLE)
        assert np.isfinite(r.objective) and r.objective > 0.0
        v = verify(sc, r.trajectory_m, r.b, r.A_s,
                   caps=SCHEMES[name].sensing_security)
        assert v.ok and v.objective == pytest.approx(r.objective, rel=1e-12)
        assert_monotone_history(r)
        for key in ("solve_time_s", "iterations", "solver", "beamforming_time_s",
                    "trajectory_time_s"):
            assert key in r.stats, (name, key)
        assert r.stats["solve_time_s"] >= r.stats["beamforming_time_s"] >= 0.0


def test_small_scheme_ordering(small_results: dict[str, Result]) -> None:
    p = small_results["proposed"].objective
    # guaranteed: the relaxation starts from the verified proposed design (warm start)
    assert small_results["no_sensing_security"].objective >= p
    assert small_results["no_sensing_security"].stats["initial_trajectory"].startswith(
        "warm start")
    # expected (not guaranteed) on this scenario, by wide margins
    assert p >= small_results["straight_flight"].objective + 0.5
    assert p > small_results["mrt"].objective + 1.0


def test_small_scheme_specifics(small_results: dict[str, Result],
                                small_scenario: Scenario) -> None:
    sc = small_scenario
    sf = small_results["straight_flight"]
    np.testing.assert_allclose(sf.trajectory_m, secrecy.straight_trajectory(sc), rtol=0, atol=0)
    assert sf.stats["trajectory_time_s"] == 0.0 and len(sf.objective_history) == 1
    # the trajectory schemes really move, and keep rho_I, rho_F exactly
    for name in ("proposed", "no_sensing_security", "mrt"):
        rho = small_results[name].trajectory_m
        assert np.max(np.abs(rho - secrecy.straight_trajectory(sc))) > 1.0, name
        np.testing.assert_array_equal(rho[0], sc.start_m)
        np.testing.assert_array_equal(rho[-1], sc.end_m)
    prop = small_results["proposed"]
    assert set(prop.stats["initial_candidates"]) >= {"dp"}
    assert prop.stats["initial_trajectory"] in prop.stats["initial_candidates"]
    assert prop.objective_history[0] == pytest.approx(
        max(prop.stats["initial_candidates"].values()), rel=1e-12)
    # MRT: the information beam points along g_u in every slot
    mrt = small_results["mrt"]
    h_u = designs.links(sc, mrt.trajectory_m).h_u
    align = np.abs(np.einsum("ni,ni->n", h_u.conj(), mrt.beam))
    np.testing.assert_allclose(align, np.linalg.norm(h_u, axis=1)
                               * np.linalg.norm(mrt.beam, axis=1), rtol=1e-9)


def test_progress_events(small_scenario: Scenario) -> None:
    events: list[dict[str, Any]] = []
    r = solve(small_scenario, "mrt", progress=events.append)
    assert r.verified
    assert events[0]["event"] == "start"
    outer = [e for e in events if e["event"] == "outer"]
    assert len(outer) == r.stats["iterations"]
    assert [e["objective"] for e in outer] == pytest.approx(list(r.objective_history[1:]))


# --------------------------------------------------------------------------- failures mid-run
class FailingBeamforming:
    """optimize_beamforming that fails at its ``fail_at``-th call from the AO loop (the calls
    with an ``init``; the initial-candidate calls have none)."""

    def __init__(self, mode: str, fail_at: int = 2) -> None:
        self.mode, self.fail_at = mode, fail_at
        self.loop_calls = 0
        self.good: list[BeamformingResult] = []

    def __call__(self, sc: Scenario, rho: np.ndarray, *, spec: SchemeSpec,
                 init: Any = None, options: Any = None) -> BeamformingResult:
        if init is not None:
            self.loop_calls += 1
            if self.loop_calls == self.fail_at:
                return self.fail(sc)
        r = optimize_beamforming(sc, rho, spec=spec, init=init, options=options)
        if init is not None:
            self.good.append(r)
        return r

    def fail(self, sc: Scenario) -> BeamformingResult:
        N, M = sc.slots, sc.antennas
        if self.mode == "raise":
            raise RuntimeError("injected solver crash")
        if self.mode == "nan":
            return BeamformingResult(np.full((N, M), np.nan, complex),
                                     np.full((N, M, M), np.nan, complex), float("nan"), False,
                                     Status.SOLVER_ERROR, 1, [float("nan")],
                                     message="injected NaN")
        # what optimize_beamforming itself returns when the first SDP fails (no feasible init)
        return BeamformingResult(np.zeros((N, M), complex), np.zeros((N, M, M), complex), 0.0,
                                 False, Status.SOLVER_ERROR, 1, [],
                                 message="SDP subproblem solver_error")


def run_with_failure(monkeypatch: pytest.MonkeyPatch, sc: Scenario, mode: str
                     ) -> tuple[Result, FailingBeamforming]:
    fake = FailingBeamforming(mode)
    monkeypatch.setattr(nlp_isac.steps.protocol, "optimize_beamforming", fake)
    r = solve(sc, "proposed", options={"ao": {"max_outer": 4}})
    assert fake.loop_calls >= 2, "the failure was not reached"
    return r, fake


def assert_last_verified_point(sc: Scenario, r: Result, fake: FailingBeamforming) -> None:
    """The result is the design after the last successful outer iteration, verified."""
    assert r.verified, r.message
    assert np.isfinite(r.objective) and np.all(np.isfinite(r.objective_history))
    last = fake.good[-1]
    assert last.feasible
    np.testing.assert_array_equal(r.beam, last.b)
    np.testing.assert_array_equal(r.A_s, last.A_s)
    assert r.objective == pytest.approx(last.objective, rel=1e-12)
    assert_monotone_history(r)


@pytest.mark.parametrize("mode", ["solver_error", "nan"])
def test_beamforming_failure_keeps_last_verified_point(monkeypatch: pytest.MonkeyPatch,
                                                       small_scenario: Scenario,
                                                       mode: str) -> None:
    r, fake = run_with_failure(monkeypatch, small_scenario, mode)
    assert isinstance(r.status, Status)
    if mode == "solver_error":
        # the AO stops at the failure: the last success is the final design
        assert fake.loop_calls == 2
        assert_last_verified_point(small_scenario, r, fake)
    else:
        assert r.verified and np.isfinite(r.objective)
        assert_monotone_history(r)
    assert any(h["beamforming_status"] == str(Status.SOLVER_ERROR) for h in r.history)


def test_beamforming_failure_is_reported_in_status(monkeypatch: pytest.MonkeyPatch,
                                                   small_scenario: Scenario) -> None:
    r, _ = run_with_failure(monkeypatch, small_scenario, "solver_error")
    assert r.verified
    assert r.status == Status.SOLVER_ERROR
    assert "solver" in r.message.lower()


def test_beamforming_crash_gives_a_status_not_a_traceback(monkeypatch: pytest.MonkeyPatch,
                                                          small_scenario: Scenario) -> None:
    r, _ = run_with_failure(monkeypatch, small_scenario, "raise")
    assert r.status in (Status.SOLVER_ERROR, Status.FAILED)
    assert "injected solver crash" in r.message
    assert np.isfinite(r.objective)


def test_beamforming_crash_keeps_last_verified_point(monkeypatch: pytest.MonkeyPatch,
                                                     small_scenario: Scenario) -> None:
    r, fake = run_with_failure(monkeypatch, small_scenario, "raise")
    assert_last_verified_point(small_scenario, r, fake)


# --------------------------------------------------------------------------- paper floors
def test_paper_every_result_verified(paper_results: dict[str, Result]) -> None:
    for name, r in paper_results.items():
        assert r.verified, (name, r.message)
        assert_monotone_history(r)


def test_paper_floors(paper_results: dict[str, Result]) -> None:
    obj = {k: r.objective for k, r in paper_results.items()}
    assert obj["proposed"] >= FLOOR_PROPOSED, obj
    assert obj["straight_flight"] >= FLOOR_STRAIGHT, obj
    assert obj["no_sensing_security"] >= obj["proposed"], obj
    assert obj["proposed"] > obj["mrt"], obj
    assert obj["proposed"] > obj["straight_flight"], obj


def test_paper_ao_is_not_below_its_stored_designs(paper_results: dict[str, Result]) -> None:
    """The AO on the paper's scenario reaches at least the stored designs of
    ``data/paper_results.h5`` (made by an earlier version) in every scheme: with the
    trust-region step's corrections (`nlp_isac.steps.trajectory_sca.correct_bounds`) the
    outer gains decay geometrically, and two small ones in a row stopped proposed at 3.28470
    against the stored 3.28533; three in a row (``AOOptions.patience``) reach 3.28538."""
    from pathlib import Path

    from nlp_isac.io import results_file

    _, stored = results_file.read_results(Path(__file__).resolve().parents[1] / "data"
                                          / "paper_results.h5")
    for name, r in paper_results.items():
        assert r.objective >= stored[(name, "ao")].objective - 1e-9, name


def test_paper_straight_flight_is_straight(paper_results: dict[str, Result]) -> None:
    sc = Scenario()
    np.testing.assert_array_equal(paper_results["straight_flight"].trajectory_m,
                                  secrecy.straight_trajectory(sc))
