"""Tests that kill the one-line mutations of `scripts/mutation_check.py`: each one fails when
the guarded line is removed or disabled (verifier checks, the conic-solver fallback, the AO
time limit, the trust-region growth, the sweep's warm start of no_sensing_security)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from designs import arc_trajectory, links, simple_beams

from nlp_isac.core.options import BeamformingOptions, TrajectoryScaOptions
from nlp_isac.core.result import Status
from nlp_isac.core.scenario import Scenario, paper_scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.methods import api
from nlp_isac.model import nodes, secrecy
from nlp_isac.model.verify import verify
from nlp_isac.steps import sdr, trajectory_sca
from nlp_isac.study import sweep


# --------------------------------------------------------------------------- the verifier
@pytest.fixture(scope="module")
def feasible_design() -> tuple[Scenario, np.ndarray, np.ndarray, np.ndarray]:
    sc = paper_scenario()
    rho = arc_trajectory(sc, 50.0)
    b, A = simple_beams(sc, rho)
    assert verify(sc, rho, b, A).ok
    return sc, rho, b, A


def test_verifier_rejects_a_non_hermitian_sensing_covariance(feasible_design) -> None:
    """A skew-Hermitian part changes no beampattern, power or rate (they use the Hermitian
    part), and the Hermitian part stays PSD: only the Hermitian check can see it."""
    sc, rho, b, A = feasible_design
    S = np.zeros((sc.antennas, sc.antennas), complex)
    S[0, 1], S[1, 0] = 1e-3, -1e-3                          # S^H = -S
    bad = A.copy()
    bad[5] += S
    v = verify(sc, rho, b, bad)
    assert not v.ok
    assert any("not Hermitian" in r for r in v.reasons), v.reasons
    assert not any("not PSD" in r for r in v.reasons)
    assert v.objective == pytest.approx(verify(sc, rho, b, A).objective, rel=1e-12)


def test_verifier_rejects_an_indefinite_sensing_covariance(feasible_design) -> None:
    """Subtract eps v v^H with v orthogonal to Phi_t, Phi_e and to A_s's range: the target and
    eavesdropper beampatterns are unchanged and the power drops, so only the PSD check fails."""
    sc, rho, b, A = feasible_design
    n = 7
    lk = links(sc, rho)
    w, V = np.linalg.eigh(A[n])
    basis = np.column_stack([lk.phi_t[n], lk.phi_e[n], V[:, -1]])
    Q, _ = np.linalg.qr(np.column_stack([basis, np.eye(sc.antennas)]))
    v = Q[:, 3]                                             # orthogonal to the three
    assert abs(v.conj() @ lk.phi_t[n]) < 1e-9 and abs(v.conj() @ lk.phi_e[n]) < 1e-9
    bad = A.copy()
    bad[n] -= 1e-3 * np.outer(v, v.conj())
    mg_good, mg_bad = secrecy.margins(sc, rho, b, A), secrecy.margins(sc, rho, b, bad)
    np.testing.assert_allclose(mg_bad.target, mg_good.target, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(mg_bad.eavesdropper, mg_good.eavesdropper, rtol=1e-9,
                               atol=1e-12)
    res = verify(sc, rho, b, bad)
    assert not res.ok
    assert any("not PSD" in r for r in res.reasons), res.reasons
    assert res.worst["psd"] == pytest.approx(-1e-3 / sc.p_max_w, rel=1e-6)


# --------------------------------------------------------------------------- conic fallback
def test_failed_conic_subproblem_is_retried_with_the_other_solver(monkeypatch) -> None:
    """Clarabel "fails" on every subproblem: the SCS retry must still give a verified point."""
    sc = Scenario(slots=6)
    rho = secrecy.straight_trajectory(sc)
    real = sdr.SdrProblem.solve

    def clarabel_fails(self, solver, solver_options):
        if solver == "clarabel":
            return Status.SOLVER_ERROR, None, None, 0.0
        return real(self, solver, solver_options)

    monkeypatch.setattr(sdr.SdrProblem, "solve", clarabel_fails)
    res = sdr.optimize_beamforming(sc, rho, spec=SCHEMES["proposed"],
                                           options=BeamformingOptions(max_iterations=2))
    assert res.feasible, res.message
    # every slot on its own, by SCS: 6 slots at each of the 2 SCA iterations
    assert "2 6-slot subproblem(s) failed and were solved slot by slot" in res.message
    assert "12 slot subproblem(s) retried on their own (12 with the other conic solver)" \
        in res.message
    assert verify(sc, rho, res.b, res.A_s).ok
    # and without the fallback the same step fails
    res = sdr.optimize_beamforming(sc, rho, spec=SCHEMES["proposed"],
                                           options=BeamformingOptions(max_iterations=2,
                                                                      fallback=False))
    assert not res.feasible


@pytest.mark.parametrize("fails", ["as asked", "every Clarabel setting"])
def test_a_slot_clarabel_fails_on_is_retried_on_its_own(monkeypatch, fails: str) -> None:
    """Clarabel "fails" on every problem holding slot 3 (as asked, or also with more
    regularization): only that slot is retried on its own (regularized Clarabel, then SCS on
    that slot), the 6-slot problem is never handed to SCS, and the design verifies."""
    sc = Scenario(slots=6)
    rho = secrecy.straight_trajectory(sc)
    geo = nodes.nodes(sc, rho)
    probe = sdr.SdrProblem(sc.slots, 3, True)
    probe.set_geometry(sc, geo, sdr.subspace_basis(geo))
    marker = probe.cu.value[3].copy()        # slot 3's user channel, at every SCA iteration
    real = sdr.SdrProblem.solve
    calls = []

    def fails_at_slot_3(self, solver, solver_options):
        holds = bool(np.any(np.all(self.cu.value == marker, axis=1)))
        regularized = "static_regularization_constant" in solver_options
        calls.append((self.shape[0], holds, solver, regularized))
        if solver == "clarabel" and holds and (fails != "as asked" or not regularized):
            return Status.SOLVER_ERROR, None, None, 0.0
        return real(self, solver, solver_options)

    monkeypatch.setattr(sdr.SdrProblem, "solve", fails_at_slot_3)
    res = sdr.optimize_beamforming(sc, rho, spec=SCHEMES["proposed"],
                                           options=BeamformingOptions(max_iterations=2))
    assert res.feasible, res.message
    assert verify(sc, rho, res.b, res.A_s).ok
    assert not [c for c in calls if c[0] == 6 and c[2] == "scs"]
    # slot by slot once; at the second SCA iteration slot 3 is known: it is solved on its
    # own while a healthy slot stands in for it in the 6-slot problem, which then succeeds
    assert [c[:2] for c in calls if c[0] == 6] == [(6, True), (6, False)]
    retries = [c for c in calls if c[0] == 1 and (c[2] == "scs" or c[3])]
    assert retries and all(c[1] for c in retries)           # slot 3 only
    other = [c for c in retries if c[2] == "scs"]
    assert len(other) == (2 if fails != "as asked" else 0)
    how = "with the other conic solver" if other else "with Clarabel regularized more"
    assert "1 6-slot subproblem(s) failed and were solved slot by slot" in res.message
    assert f"2 slot subproblem(s) retried on their own (2 {how})" in res.message


# --------------------------------------------------------------------------- AO time limit
def test_ao_stops_at_its_time_limit() -> None:
    sc = Scenario(slots=6)
    res = api.solve(sc, "proposed", options={"ao": {"time_limit_s": 1e-9}})
    assert res.status is Status.ITERATION_LIMIT
    assert "time limit" in res.message
    assert res.iterations == 1                        # one outer iteration, then stop
    assert res.verified


# --------------------------------------------------------------------------- trust region
def test_trust_region_grows_after_good_steps() -> None:
    """From a radius of V/100, ten steps travel further than ten fixed radii allow."""
    sc = paper_scenario()
    rho0 = arc_trajectory(sc, 50.0)                # feasible with these beams
    b, A = simple_beams(sc, rho0)
    V = sc.v_step_m
    r0 = 0.01 * V
    res = trajectory_sca.optimize_trajectory_sca(
        sc, rho0, b, A, spec=SCHEMES["proposed"],
        options=TrajectoryScaOptions(initial_radius_m=r0, max_iterations=10, tolerance=0.0))
    moved = float(np.max(np.linalg.norm(res.trajectory_m - rho0, axis=1)))
    assert res.objective > res.history[0]
    assert moved > 3.0 * res.iterations * r0, (moved, res.iterations)


# --------------------------------------------------------------------------- sweep warm start
def test_sweep_warm_starts_no_sensing_security_from_proposed(monkeypatch, tmp_path) -> None:
    calls: list[tuple[str, str | None]] = []
    real = api.solve

    def spy(sc, scheme, method="ao", **kw):
        ws = kw.get("warm_start")
        calls.append((scheme, None if ws is None else ws.scheme))
        return real(sc, scheme, method, **kw)

    monkeypatch.setattr(api, "solve", spy)
    cfg = sweep.SweepConfig(antennas=(2,), runs=1, seed=3, base=Scenario(slots=6),
                            schemes=("no_sensing_security", "proposed"),
                            options={"ao": {"max_outer": 1}})
    data = sweep.run_sweep(cfg, tmp_path / "w.h5")
    assert data.finished().all()
    assert ("proposed", None) in calls
    assert ("no_sensing_security", "proposed") in calls, calls


# --------------------------------------------------------------------------- no self-skips
def test_no_test_module_skips_itself() -> None:
    """A broken import or a renamed function must fail the suite, never skip a test (slow
    studies are deselected by the ``slow`` marker instead)."""
    here = Path(__file__).resolve().parent
    banned = ("importorskip", "pytest.skip(", "pytest.mark.skip", "skipif")
    for path in sorted(here.glob("*.py")):
        if path.name == Path(__file__).name:
            continue
        text = path.read_text(encoding="utf-8")
        for word in banned:
            assert word not in text, f"{path.name} uses {word}"
