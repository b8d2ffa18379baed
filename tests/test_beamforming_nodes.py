"""The beamforming step and the closed forms with several targets, several eavesdroppers and
eavesdropper error disks (issue 9): Lemma 1 per eavesdropper, the epigraph subproblem against
numpy, the step's results against the rigorous and the dense checks, MRT's P_c."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
import references

from nlp_isac.core.constants import CLOSED_FORM_DISK_SAMPLES, SDR_DISK_SAMPLES
from nlp_isac.core.scenario import Scenario, paper_scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.model import kernels, nodes, secrecy, uncertainty
from nlp_isac.model.verify import verify
from nlp_isac.planning import initial
from nlp_isac.steps import closed_forms, sdr
from nlp_isac.steps.rank_one import rank_one_recovery

LOG2E = secrecy.LOG2E
E2 = (350.0, 520.0)          # a second eavesdropper
T2 = (280.0, 560.0)          # a second target


def outer(v: np.ndarray) -> np.ndarray:
    return np.einsum("ni,nj->nij", v, v.conj())


def hquad(h: np.ndarray, X: np.ndarray) -> np.ndarray:
    return np.real(np.einsum("ni,nij,nj->n", h.conj(), X, h))


def two_eavesdroppers(**kw) -> Scenario:
    base = Scenario(slots=8)
    return base.replace(eavesdropper_m=(base.eavesdropper_m, E2), **kw)


# --------------------------------------------------------------------------- Lemma 1
@pytest.mark.parametrize("seed", range(6))
def test_lemma1_never_raises_any_eavesdropper_rate(seed: int, random_psd) -> None:
    """b = B h_u / sqrt(h_u^H B h_u), A_bar = B + A - b b^H: for EVERY channel g,
    g^H A_bar g >= g^H A g and g^H (b b^H + A_bar) g = g^H (B + A) g, so each eavesdropper's
    rate (and so the worst over several, and over a disk) can only drop; the epigraph rows
    t >= kappa_r + Lambda_r.(B + A) - log(1 + He_r.A) stay satisfied with the same t."""
    rng = np.random.default_rng(seed)
    N, M, J = 3, 4, 5
    B = random_psd(rng, (N,), M, scale=2.0)
    A = random_psd(rng, (N,), M, scale=0.5)
    h_u = 3.0 * (rng.normal(size=(N, M)) + 1j * rng.normal(size=(N, M)))
    g = 2.0 * (rng.normal(size=(J, N, M)) + 1j * rng.normal(size=(J, N, M)))
    b, A_bar = rank_one_recovery(B, A, h_u)
    for gj in g:
        before = np.log2(1.0 + hquad(gj, B) / (hquad(gj, A) + 1.0))
        after = np.log2(1.0 + secrecy.sinr(gj, b, A_bar))
        assert np.all(after <= before + 1e-12)
        assert np.all(after < before - 1e-6)          # full-rank B: strictly, each one
        # the linearized row at any point (qe_l): its value can only drop as well
        qe_l = rng.uniform(1.0, 5.0, N)
        def row(X: np.ndarray, Y: np.ndarray, g: np.ndarray = gj,
                q: np.ndarray = qe_l) -> np.ndarray:
            return np.log(q) - 1.0 + (1.0 + hquad(g, X + Y)) / q - np.log(1.0 + hquad(g, Y))

        assert np.all(row(outer(b), A_bar) <= row(B, A) + 1e-12)
    np.testing.assert_allclose(np.log2(1.0 + secrecy.sinr(h_u, b, A_bar)),
                               np.log2(1.0 + hquad(h_u, B) / (hquad(h_u, A) + 1.0)),
                               rtol=1e-10)


# --------------------------------------------------------------------------- subproblem
def test_epigraph_subproblem_matches_numpy(simple_beams) -> None:
    """Several eavesdropper rows: the cvxpy objective and the epigraph rows at assigned
    values against the hand formulas; each row bounds that eavesdropper's true rate and is
    tight at the linearization point."""
    sc = two_eavesdroppers(target_m=(Scenario().target_m, T2))
    M, P = sc.antennas, sc.p_max_w
    rho = secrecy.straight_trajectory(sc) + np.array([40.0, 0.0]) * np.sin(
        np.linspace(0, np.pi, sc.slots))[:, None]
    geo = nodes.nodes(sc, rho, CLOSED_FORM_DISK_SAMPLES)
    T, R = geo.phi_t.shape[0], geo.h_e.shape[0]
    assert (T, R) == (2, 2)
    prob = sdr.sdr_problem(1, M, True, T, R)
    assert prob.problem.is_dpp()
    rng = np.random.default_rng(1)
    n = 3
    g1 = geo.slots(slice(n, n + 1))
    b = 0.3 * (rng.normal(size=(1, M)) + 1j * rng.normal(size=(1, M)))
    A = 0.05 * outer(rng.normal(size=(1, M)) + 1j * rng.normal(size=(1, M)))
    for lin_b, lin_A, tight in ((0.5 * b, 2.0 * A, False), (b, A, True)):
        prob.set_geometry(sc, g1, None)
        prob.set_point(outer(lin_b) / P, lin_A / P)
        iu, ju = np.triu_indices(2 * M)
        prob.xb.value = sdr.real_embedding(outer(b) / P)[:, iu, ju]
        prob.xa.value = sdr.real_embedding(A / P)[:, iu, ju]
        rates = [np.log(1.0 + secrecy.sinr(h, b, A))[0] for h in g1.h_e]   # nats
        qe_l = [1.0 + kernels.beam_gain(h, lin_b)[0] + kernels.quad(h, lin_A)[0] for h in g1.h_e]
        rows = [np.log(q) - 1.0 + (1.0 + kernels.beam_gain(h, b)[0] + kernels.quad(h, A)[0]) / q
                - np.log(1.0 + kernels.quad(h, A)[0]) for h, q in zip(g1.h_e, qe_l, strict=True)]
        prob.t.value = np.array([max(rows)])
        epi = [c for c in prob.problem.constraints if isinstance(c, cp.constraints.ExpCone)
               or "log" in str(c)]
        assert len(epi) >= R
        for r in range(R):
            assert rows[r] >= rates[r] - 1e-12
            if tight:
                assert rows[r] == pytest.approx(rates[r], rel=1e-10)
        qu_l = 1.0 + kernels.quad(g1.h_u, lin_A)[0]
        obj = (np.log(1.0 + kernels.beam_gain(g1.h_u, b)[0] + kernels.quad(g1.h_u, A)[0])
               - kernels.quad(g1.h_u, A)[0] / qu_l - max(rows))
        assert prob.problem.objective.value == pytest.approx(obj, rel=1e-10)


def test_paper_shape_is_one_joint_problem_and_more_rows_are_per_slot() -> None:
    sc = Scenario(slots=8)
    geo = nodes.nodes(sc, secrecy.straight_trajectory(sc), CLOSED_FORM_DISK_SAMPLES)
    assert geo.phi_t.shape[0] == 1 and geo.h_e.shape[0] == 1
    g2 = nodes.nodes(two_eavesdroppers(), secrecy.straight_trajectory(sc), CLOSED_FORM_DISK_SAMPLES)
    assert g2.h_e.shape[0] == 2 and list(g2.rows.owner) == [0, 1]
    disk = nodes.nodes(sc.replace(eavesdropper_error_m=5.0), secrecy.straight_trajectory(sc),
                            SDR_DISK_SAMPLES, sdr.EXCHANGE_ROWS)
    R = SDR_DISK_SAMPLES + sdr.EXCHANGE_ROWS
    assert disk.h_e.shape[0] == R
    assert np.all(disk.rows.active[:SDR_DISK_SAMPLES]) and not np.any(
        disk.rows.active[SDR_DISK_SAMPLES:])
    # the sampled rows span the exact distance interval, both ends included
    d_min, d_max = uncertainty.distance_interval(sc.replace(eavesdropper_error_m=5.0),
                                                 secrecy.straight_trajectory(sc))
    np.testing.assert_allclose(disk.rows.d[0], d_max[0], rtol=1e-12)
    np.testing.assert_allclose(disk.rows.d[SDR_DISK_SAMPLES - 1], d_min[0], rtol=1e-12)


# --------------------------------------------------------------------------- the step
def assert_verified(sc: Scenario, rho: np.ndarray, r: sdr.BeamformingResult) -> None:
    assert r.feasible, r.message
    v = verify(sc, rho, r.b, r.A_s)
    assert v.ok, v.reasons
    assert r.objective == pytest.approx(secrecy.average_secrecy_rate(sc, rho, r.b, r.A_s),
                                        rel=1e-12)
    assert r.objective == pytest.approx(v.objective, rel=1e-12)


def test_two_targets_two_eavesdroppers(arc_trajectory) -> None:
    sc = two_eavesdroppers(target_m=(Scenario().target_m, T2))
    rho = arc_trajectory(sc, 50.0)
    r = sdr.optimize_beamforming(sc, rho)
    assert_verified(sc, rho, r)
    assert r.status == sdr.Status.CONVERGED
    assert np.all(np.diff(r.history) >= -1e-7), r.history
    mg = secrecy.margins(sc, rho, r.b, r.A_s)
    assert mg.target.shape == (2, sc.slots) and mg.eavesdropper.shape == (2, sc.slots)
    # the second eavesdropper matters: the one-eavesdropper design leaks more to it
    one = sdr.optimize_beamforming(Scenario(slots=8, target_m=(Scenario().target_m, T2)), rho)
    r_e2 = np.log2(1.0 + secrecy.sinr(nodes.nodes(sc, rho).h[-1], one.b, one.A_s))
    r_e2_new = np.log2(1.0 + secrecy.sinr(nodes.nodes(sc, rho).h[-1], r.b, r.A_s))
    assert np.mean(r_e2_new) < np.mean(r_e2) - 1e-3
    assert r.objective <= one.objective + 1e-6       # one more constraint on the same path


def test_second_eavesdropper_on_the_first_changes_nothing(arc_trajectory) -> None:
    sc1 = Scenario(slots=8)
    sc2 = sc1.replace(eavesdropper_m=(sc1.eavesdropper_m, sc1.eavesdropper_m))
    rho = arc_trajectory(sc1, 50.0)
    r1 = sdr.optimize_beamforming(sc1, rho)
    r2 = sdr.optimize_beamforming(sc2, rho)
    assert_verified(sc2, rho, r2)
    # different formulations (joint vs per-slot epigraph): the same optimum to solver accuracy
    assert r2.objective == pytest.approx(r1.objective, abs=2e-5)


@pytest.mark.parametrize("radius", [2.0, 5.0])
def test_error_disk_meets_every_cap_and_reports_the_worst_case(arc_trajectory,
                                                               radius: float) -> None:
    """A disk: the design passes the rigorous check and 4000 distances per disk; the
    objective is the true worst case and at most the known-position design's value."""
    sc0 = Scenario(slots=8)
    sc = sc0.replace(eavesdropper_error_m=radius)
    rho = arc_trajectory(sc, 50.0)
    r = sdr.optimize_beamforming(sc, rho)
    assert_verified(sc, rho, r)
    margin, rate = uncertainty.dense_check(sc, rho, r.b, r.A_s)
    assert margin.min() >= -1e-6
    wc = uncertainty.worst_case(sc, rho, r.b, r.A_s)
    assert np.all(wc.cap_bound >= -1e-6)
    # the reported worst rate is at least every densely sampled rate
    r_u = np.log2(1.0 + secrecy.sinr(nodes.nodes(sc, rho).h[0], r.b, r.A_s))
    dense = np.mean(np.maximum(r_u - rate[0], 0.0))
    assert r.objective <= dense + 1e-9
    assert r.objective == pytest.approx(dense, abs=1e-6)
    known = sdr.optimize_beamforming(sc0, rho)
    assert r.objective <= known.objective + 1e-6
    # the same design judged at the estimated position only is better: the disk costs
    assert secrecy.average_secrecy_rate(sc0, rho, r.b, r.A_s) >= r.objective


def test_exchange_adds_the_worst_distance_and_skips_known_ones() -> None:
    sc = Scenario(slots=8, antennas=16, eavesdropper_error_m=20.0)
    rho = secrecy.straight_trajectory(sc)
    geo = nodes.nodes(sc, rho, SDR_DISK_SAMPLES, sdr.EXCHANGE_ROWS)
    N, M = sc.slots, sc.antennas
    # a beam on the steering vector a quarter into the interval (in u): its worst cap
    # ratio lies between the sampled rows (both ends and the middle)
    D = sc.altitude_m
    d_min, d_max = uncertainty.distance_interval(sc, rho)
    u = D / d_max[0] + 0.25 * (D / d_min[0] - D / d_max[0])
    b = kernels.steering(D / u, D, M) * np.sqrt(sc.p_max_w / M)
    A = np.zeros((N, M, M), complex)
    filled = np.zeros((1, N), int)
    rows, filled, changed = sdr.exchange(sc, geo, b, A, filled, caps=True)
    wc = uncertainty.worst_case(sc, rho, b, A)
    assert rows is not None and np.all(changed)         # a strong beam: caps violated
    for n in range(N):
        new = rows.d[rows.active[:, n] & ~rows.fixed, n]
        assert np.min(np.abs(new - wc.d_cap[0, n])) <= 1e-9 * wc.d_cap[0, n]
    # once the worst distances are rows, the same design adds nothing new at them
    again, _, _ = sdr.exchange(sc, geo.with_rows(sc, rows), b, A, filled,
                              caps=True)
    if again is not None:
        assert np.sum(again.active) > np.sum(rows.active)


# --------------------------------------------------------------------------- MRT and checks
def test_mrt_power_is_the_largest_meeting_every_cap() -> None:
    sc = two_eavesdroppers()
    rho = secrecy.straight_trajectory(sc)
    b = closed_forms.mrt_beam(sc, rho)
    nd = nodes.nodes(sc, rho)
    ratio = lambda v: np.stack([kernels.beam_gain(nd.phi[k], v) for k in (2, 3)]) / (  # noqa
        nodes.eavesdropper_threshold_w(sc, nd.d[2:]))
    assert np.all(ratio(b) <= 1.0)
    capped = np.sum(np.abs(b) ** 2, axis=1) < sc.p_max_w * (1 - 1e-9)
    assert np.any(capped)
    # where the power is capped, one eavesdropper's cap binds (to the 1e-7 margin)
    np.testing.assert_allclose(np.max(ratio(b), axis=0)[capped], 1.0 - 1e-7, rtol=1e-9)


def test_mrt_power_over_a_disk_is_the_largest(arc_trajectory) -> None:
    sc = Scenario(slots=8, eavesdropper_error_m=10.0)
    rho = arc_trajectory(sc, 30.0)
    b = closed_forms.mrt_beam(sc, rho)
    zero = np.zeros((sc.slots, sc.antennas, sc.antennas), complex)
    margin, _ = uncertainty.dense_check(sc, rho, b, zero)
    assert margin.min() >= 0.0
    capped = np.sum(np.abs(b) ** 2, axis=1) < sc.p_max_w * (1 - 1e-9)
    assert np.any(capped)
    # 1e-5 more power breaks the cap somewhere on the disk: P_c is the largest
    more, _ = uncertainty.dense_check(sc, rho, b * np.sqrt(1 + 1e-5), zero)
    assert np.all(more[0][capped] < 0.0)
    # ... and the disk's P_c is below the known position's
    b0 = closed_forms.mrt_beam(Scenario(slots=8), rho)
    assert np.all(np.sum(np.abs(b) ** 2, 1) <= np.sum(np.abs(b0) ** 2, 1) * (1 + 1e-12))


def test_repair_lp_equals_the_one_target_closed_form() -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        q = rng.uniform(0.1, 1.0, 1)
        a = rng.uniform(0.5, 3.0, 1)
        c = rng.uniform(1.0, 4.0, 1)
        need = q * a * rng.uniform(1.01, 3.0, 1)
        alpha = 1.0 / q[None, :] * rng.uniform(0.2, 1.0, (2, 1))
        lam = rng.uniform(0.0, 0.2, (2, 1))
        q1, p1, ok1 = closed_forms._repair_one_target(q, a, c, need, alpha, lam, 1.0)
        sol = closed_forms._repair_lp(float(q[0]), a, c[:, None], need, alpha[:, 0],
                                      lam[:, :1], 1.0)
        assert bool(ok1[0]) is (sol is not None)
        if sol is not None:
            assert sol[0] == pytest.approx(q1[0], rel=1e-6)
            assert sol[1][0] == pytest.approx(p1[0], rel=1e-6, abs=1e-9)


def test_mrt_design_with_two_targets_meets_both_floors() -> None:
    sc = two_eavesdroppers(target_m=(Scenario().target_m, T2))
    pts = np.array([sc.start_m, sc.end_m])
    b, A, ok = closed_forms.mrt_design(sc, pts)
    assert ok.all()
    mg = secrecy.margins(sc, pts, b, A)
    assert mg.target.min() >= 0.0 and mg.eavesdropper.min() >= 0.0 and mg.power.min() >= 0.0
    assert np.any(np.real(np.trace(A, axis1=1, axis2=2)) > 0)   # a repair happened


def test_target_gain_bound_is_an_upper_bound_of_the_multi_cap_sdp() -> None:
    sc = two_eavesdroppers(target_m=(Scenario().target_m, T2))
    rng = np.random.default_rng(2)
    pts = np.column_stack([rng.uniform(200, 400, 4), rng.uniform(400, 600, 4)])
    geo = nodes.nodes(sc, pts, CLOSED_FORM_DISK_SAMPLES)
    bound = closed_forms.max_target_gain_w(sc, geo, caps=True)
    M, P = sc.antennas, sc.p_max_w
    for n in range(len(pts)):
        for k in range(2):
            X = cp.Variable((M, M), hermitian=True)                  # E = P X
            cons = [X >> 0, cp.real(cp.trace(X)) <= 1.0]
            cons += [cp.real(geo.phi_e[r, n].conj() @ X @ geo.phi_e[r, n])
                     * (P / geo.cap_w[r, n]) <= 1.0 for r in range(geo.phi_e.shape[0])]
            pt = geo.phi_t[k, n]
            val = P * references.solve(cp.Problem(cp.Maximize(cp.real(pt.conj() @ X @ pt)),
                                                  cons))
            # the bound is a relaxation's optimum: above the SDP up to the SDP's accuracy
            assert val <= bound[k, n] * (1 + references.RTOL)


def test_threshold_message_names_the_target() -> None:
    from nlp_isac.core.errors import ScenarioError

    sc = Scenario(target_m=(Scenario().target_m, T2), gamma_t=(1e-6, 1e-3))
    with pytest.raises(ScenarioError) as info:
        initial.check_thresholds(sc, spec=SCHEMES["no_sensing_security"])
    assert "of target 2" in str(info.value) and "slot 1" in str(info.value)


def test_dp_start_with_a_disk_keeps_target_slack() -> None:
    """The proxy's closed form is only necessary with a disk; the DP start re-runs until the
    most robust design of every inner slot keeps DISK_DP_MARGIN of target slack (on the
    paper scenario with a 5 m disk the first path crosses a slot where the floor barely
    holds over the disk: robust slack ~2e-6)."""
    sc = paper_scenario().replace(eavesdropper_error_m=5.0)
    rho = initial.initial_candidates(sc, spec=SCHEMES["proposed"])["dp"]
    slack = initial.robust_floor_margin(sc, rho)
    assert np.all(slack[1:-1] >= initial.DISK_DP_MARGIN), slack
    assert np.all(np.linalg.norm(np.diff(rho, axis=0), axis=1) <= sc.v_step_m * (1 + 1e-9))


@pytest.mark.slow
def test_beamforming_on_the_dp_start_with_a_disk() -> None:
    """Paper scenario, 5 m disk, its DP start: verified, 4000-distance check, below the
    known-position value (measured 2.7585 against 3.1043)."""
    sc = paper_scenario().replace(eavesdropper_error_m=5.0)
    rho = initial.initial_candidates(sc, spec=SCHEMES["proposed"])["dp"]
    r = sdr.optimize_beamforming(sc, rho)
    assert_verified(sc, rho, r)
    margin, _ = uncertainty.dense_check(sc, rho, r.b, r.A_s)
    assert margin.min() >= -1e-6
    assert 2.0 < r.objective < 3.1043


def test_disk_step_loads_its_parameters_without_cvxpy_validation(
        monkeypatch: pytest.MonkeyPatch, arc_trajectory) -> None:
    """A disk's rows make one-slot problems with about 40 parameter values a solve; cvxpy's
    setter validated each (a projection and an allclose, 16 s of an 82 s straight flight
    with two disks): 2030 validations in the 52 solves of this step. `conic.set_value`
    stores them as they are, so only the margin (a non-negative parameter) is validated."""
    from cvxpy.expressions.leaf import Leaf

    from nlp_isac.backends import conic

    sc = Scenario(slots=4, eavesdropper_error_m=5.0)
    rho = arc_trajectory(sc, 30.0)
    count = {"validated": 0, "solves": 0}
    validate, solve = Leaf._validate_value, conic.solve

    def counted_validate(self, *args, **kwargs):
        count["validated"] += 1
        return validate(self, *args, **kwargs)

    def counted_solve(*args, **kwargs):
        count["solves"] += 1
        return solve(*args, **kwargs)

    monkeypatch.setattr(Leaf, "_validate_value", counted_validate)
    monkeypatch.setattr(conic, "solve", counted_solve)
    bf = sdr.optimize_beamforming(sc, rho, spec=SCHEMES["proposed"])
    assert bf.feasible and count["solves"] >= 20
    assert count["validated"] <= 2


def test_set_value_checks_what_it_skips() -> None:
    from nlp_isac.backends import conic

    p, q = cp.Parameter((2, 3)), cp.Parameter(2, nonneg=True)
    conic.set_value(p, np.arange(6.0).reshape(2, 3))
    np.testing.assert_array_equal(p.value, np.arange(6.0).reshape(2, 3))
    with pytest.raises(ValueError, match="shape"):
        conic.set_value(p, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="complex"):
        conic.set_value(p, np.zeros((2, 3), complex))
    with pytest.raises(ValueError):                 # an attribute: cvxpy's own check
        conic.set_value(q, np.array([1.0, -1.0]))
