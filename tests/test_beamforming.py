"""The beamforming step: Lemma 1, the cvxpy SCA subproblem (15) against numpy, and the step."""

from __future__ import annotations

import dataclasses

import cvxpy as cp
import designs
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nlp_isac.backends import conic
from nlp_isac.core.options import BeamformingOptions
from nlp_isac.core.result import Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.model import kernels, nodes, secrecy
from nlp_isac.model.verify import verify
from nlp_isac.steps import sdr
from nlp_isac.steps.rank_one import rank_one_recovery

LOG2E = secrecy.LOG2E


# --------------------------------------------------------------------------- helpers
def random_psd(rng: np.random.Generator, N: int, M: int, rank: int | None = None,
               scale: float = 1.0) -> np.ndarray:
    r = M if rank is None else rank
    V = rng.normal(size=(N, M, r)) + 1j * rng.normal(size=(N, M, r))
    return scale * V @ np.conj(np.swapaxes(V, 1, 2)) / (M * r)


def cvec(rng: np.random.Generator, N: int, M: int, scale: float = 1.0) -> np.ndarray:
    return scale * (rng.normal(size=(N, M)) + 1j * rng.normal(size=(N, M)))


def hquad(h: np.ndarray, X: np.ndarray) -> np.ndarray:
    return np.real(np.einsum("ni,nij,nj->n", h.conj(), X, h))


def sdr_rate(h: np.ndarray, B: np.ndarray, A: np.ndarray) -> np.ndarray:
    """log2(1 + h^H B h / (h^H A h + 1)): the rate of the relaxed (P3) with B not rank one."""
    return np.log2(1.0 + hquad(h, B) / (hquad(h, A) + 1.0))


def outer(v: np.ndarray) -> np.ndarray:
    return np.einsum("ni,nj->nij", v, v.conj())


# --------------------------------------------------------------------------- Lemma 1
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), M=st.sampled_from([1, 2, 3, 4, 6]),
       N=st.integers(1, 4), rank_one=st.booleans())
def test_rank_one_recovery_lemma1(seed: int, M: int, N: int, rank_one: bool) -> None:
    rng = np.random.default_rng(seed)
    B = random_psd(rng, N, M, rank=1 if rank_one else None)
    A = random_psd(rng, N, M, scale=0.5)
    h_u = cvec(rng, N, M, scale=3.0)
    h_e = cvec(rng, N, M, scale=2.0)
    b, A_bar = rank_one_recovery(B, A, h_u)
    scale = float(np.max(np.linalg.norm(B + A, axis=(1, 2))))
    # b b^H + A_bar = B + A, A_bar Hermitian PSD
    np.testing.assert_allclose(outer(b) + A_bar, B + A, atol=1e-12 * scale)
    np.testing.assert_allclose(A_bar, np.conj(np.swapaxes(A_bar, 1, 2)), atol=1e-14 * scale)
    assert np.min(np.linalg.eigvalsh(A_bar)) >= -1e-12 * scale
    # user rate unchanged: |h_u^H b|^2 = h_u^H B h_u and h_u^H A_bar h_u = h_u^H A h_u
    r_u_before = sdr_rate(h_u, B, A)
    r_u_after = np.log2(1.0 + secrecy.sinr(h_u, b, A_bar))
    np.testing.assert_allclose(r_u_after, r_u_before, rtol=1e-10, atol=1e-12)
    # every beampattern gain and the power unchanged
    for _ in range(3):
        phi = np.exp(1j * rng.uniform(0, 2 * np.pi, size=(N, M)))
        np.testing.assert_allclose(secrecy.beampattern(phi, b, A_bar), hquad(phi, B + A),
                                   rtol=1e-10, atol=1e-12 * scale)
    np.testing.assert_allclose(secrecy.power_w(b, A_bar),
                               np.real(np.trace(B + A, axis1=1, axis2=2)), rtol=1e-12)
    # eavesdropper rate: never more (Cauchy-Schwarz); equal only for rank-one B
    r_e_before = sdr_rate(h_e, B, A)
    r_e_after = np.log2(1.0 + secrecy.sinr(h_e, b, A_bar))
    assert np.all(r_e_after <= r_e_before + 1e-12)
    if rank_one:
        np.testing.assert_allclose(r_e_after, r_e_before, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(A_bar, A, atol=1e-12 * scale)


def test_rank_one_recovery_full_rank_b_strictly_lowers_eavesdropper_rate() -> None:
    """The appendix claims g_e^H B_bar g_e = g_e^H B g_e; with a full-rank B it is smaller
    (here by a clear margin), so the lemma's equality holds for R_u only."""
    rng = np.random.default_rng(5)
    B = random_psd(rng, 3, 4)
    A = random_psd(rng, 3, 4, scale=0.2)
    h_u, h_e = cvec(rng, 3, 4, 3.0), cvec(rng, 3, 4, 3.0)
    b, A_bar = rank_one_recovery(B, A, h_u)
    assert np.all(kernels.beam_gain(h_e, b) < hquad(h_e, B) * (1 - 1e-3))
    assert np.all(np.log2(1 + secrecy.sinr(h_e, b, A_bar)) < sdr_rate(h_e, B, A) - 1e-4)


def test_rank_one_recovery_of_a_rank_one_b_returns_b() -> None:
    rng = np.random.default_rng(8)
    v = cvec(rng, 2, 3)
    A = random_psd(rng, 2, 3)
    b, A_bar = rank_one_recovery(outer(v), A, cvec(rng, 2, 3))
    # b = v up to a phase
    phase = np.einsum("ni,ni->n", v.conj(), b) / np.sum(np.abs(v) ** 2, axis=1)
    np.testing.assert_allclose(np.abs(phase), 1.0, rtol=1e-12)
    np.testing.assert_allclose(b, phase[:, None] * v, atol=1e-12)
    np.testing.assert_allclose(A_bar, A, atol=1e-12)


def test_rank_one_recovery_of_zero_b() -> None:
    rng = np.random.default_rng(9)
    A = random_psd(rng, 2, 4)
    b, A_bar = rank_one_recovery(np.zeros((2, 4, 4), complex), A, cvec(rng, 2, 4))
    assert np.all(np.isfinite(b)) and np.all(b == 0)
    np.testing.assert_allclose(A_bar, A, atol=1e-15)


def test_surrogate_after_recovery_is_never_lower() -> None:
    """(15) at (B_bar, A_bar) vs (B, A): the log2(g_e^H A_s g_e + sigma^2) term can only grow
    (the appendix claims equality), all other terms are unchanged."""
    rng = np.random.default_rng(11)
    N, M = 4, 4
    B, A = random_psd(rng, N, M), random_psd(rng, N, M, scale=0.3)
    Bl, Al = random_psd(rng, N, M), random_psd(rng, N, M, scale=0.3)
    h_u, h_e = cvec(rng, N, M, 3.0), cvec(rng, N, M, 3.0)
    b, A_bar = rank_one_recovery(B, A, h_u)
    before = surrogate_15(h_u, h_e, B, A, Bl, Al)
    after = surrogate_15(h_u, h_e, outer(b), A_bar, Bl, Al)
    assert np.all(after >= before - 1e-12)
    assert np.all(after > before + 1e-6)       # full-rank B: strictly


def surrogate_15(h_u: np.ndarray, h_e: np.ndarray, B: np.ndarray, A: np.ndarray,
                 Bl: np.ndarray, Al: np.ndarray) -> np.ndarray:
    """R_hat^(l)[n] of eq. (15) with noise-normalized channels, bits (the sigma^2 of each log
    term cancels between the first two and the delta terms)."""
    qu_l = hquad(h_u, Al) + 1.0
    qe_l = hquad(h_e, Bl + Al) + 1.0
    return (np.log2(hquad(h_u, B + A) + 1.0) + np.log2(hquad(h_e, A) + 1.0)
            - (np.log2(qu_l) + LOG2E * hquad(h_u, A - Al) / qu_l)
            - (np.log2(qe_l) + LOG2E * (hquad(h_e, B - Bl) + hquad(h_e, A - Al)) / qe_l))


# --------------------------------------------------------------------------- embedding
def test_real_embedding_identities() -> None:
    rng = np.random.default_rng(2)
    H = random_psd(rng, 3, 4) + 0.3j * np.eye(4)          # not PSD, any complex
    H = 0.5 * (H + np.conj(np.swapaxes(H, 1, 2)))         # Hermitian
    X = random_psd(rng, 3, 4)
    lhs = np.real(np.einsum("nij,nji->n", H, X))
    rhs = 0.5 * np.einsum("nij,nji->n", sdr.real_embedding(H), sdr.real_embedding(X))
    np.testing.assert_allclose(lhs, rhs, rtol=1e-12)
    np.testing.assert_allclose(sdr.from_embedding(sdr.real_embedding(X), 4), X, atol=1e-15)
    Y = sdr.real_embedding(X)
    np.testing.assert_allclose(Y, np.swapaxes(Y, 1, 2), atol=0)           # symmetric
    # a PSD Y without the embedding structure maps to a PSD X with equal functionals
    W = rng.normal(size=(3, 8, 8))
    Y = W @ np.swapaxes(W, 1, 2)
    Xy = sdr.from_embedding(Y, 4)
    assert np.min(np.linalg.eigvalsh(Xy)) >= -1e-12
    np.testing.assert_allclose(np.real(np.einsum("nij,nji->n", H, Xy)),
                               0.5 * np.einsum("nij,nji->n", sdr.real_embedding(H), Y),
                               rtol=1e-12)



@pytest.mark.parametrize("M", [1, 2, 4, 5])
def test_coefficients_read_the_embedding_from_its_blocks(M: int) -> None:
    """`_coeffs` reads each upper-triangle entry of emb(H) from H itself (no 2M x 2M
    embedding a row): the same numbers, bit for bit, and tr(H X) from them."""
    rng = np.random.default_rng(M)
    Z = rng.normal(size=(2, 3, M, M)) + 1j * rng.normal(size=(2, 3, M, M))
    H = Z + np.conj(np.swapaxes(Z, -1, -2))
    iu, ju = sdr._triu(M)
    full = sdr.real_embedding(H)[..., iu, ju] * np.where(iu == ju, 0.5, 1.0)
    np.testing.assert_array_equal(sdr._coeffs(H), full)
    X = random_psd(rng, 3, M)
    x = sdr.real_embedding(X)[:, iu, ju]
    np.testing.assert_allclose(np.einsum("ni,ni->n", sdr._coeffs(H[0]), x),
                               np.real(np.einsum("nij,nji->n", H[0], X)), rtol=1e-12)

# --------------------------------------------------------------------------- cvxpy vs numpy
@pytest.mark.parametrize("caps", [True, False])
def test_sdr_problem_is_dpp(caps: bool) -> None:
    prob = sdr.sdr_problem(6, 3, caps)
    assert prob.problem.is_dpp()
    assert prob is sdr.sdr_problem(6, 3, caps)       # cached per shape


def load_variables(prob: sdr.SdrProblem, B: np.ndarray, A: np.ndarray) -> None:
    """Assign the variables from the real embeddings of (already scaled) B and A: the upper
    triangle, row-major, of each 2r x 2r embedding."""
    iu, ju = np.triu_indices(2 * B.shape[-1])
    prob.xb.value = sdr.real_embedding(B)[:, iu, ju]
    prob.xa.value = sdr.real_embedding(A)[:, iu, ju]


@pytest.mark.parametrize("space", ["full", "subspace"])
@pytest.mark.parametrize("caps", [True, False])
def test_cvxpy_objective_and_constraints_match_numpy(small_scenario: Scenario, arc_trajectory,
                                                     simple_beams, caps: bool,
                                                     space: str) -> None:
    """The cvxpy objective at assigned variable values against (15) computed by hand from the
    numpy model; the constraint expressions against secrecy.margins. The test beams lie in
    span{Phi_u, Phi_t, Phi_e}, so the subspace-reduced problem must give the same numbers."""
    sc = small_scenario.replace(p_max_w=1.5)            # P != 1 exercises the 1/P scaling
    N, M, P = sc.slots, sc.antennas, sc.p_max_w
    rho = arc_trajectory(sc, 50.0)
    b, A = simple_beams(sc, rho)                                     # the evaluation point
    b_l, A_l = simple_beams(sc, rho, p_info=0.1, cap_frac=0.5, p_sense=0.7)  # linearization
    assert verify(sc, rho, b, A).ok and verify(sc, rho, b_l, A_l).ok
    B, B_l = outer(b), outer(b_l)
    lk = designs.links(sc, rho)
    if space == "full":
        Q = None
        prob = sdr.sdr_problem(N, M, caps)
    else:
        Q = sdr.subspace_basis(nodes.nodes(sc, rho))
        assert Q is not None and Q.shape == (N, M, 3)
        prob = sdr.sdr_problem(N, 3, caps)

    def reduce(X: np.ndarray) -> np.ndarray:
        return X if Q is None else np.einsum("nmr,nmk,nks->nrs", Q.conj(), X, Q)

    prob.set_geometry(sc, nodes.nodes(sc, rho), Q)
    prob.set_point(reduce(B_l) / P, reduce(A_l) / P)
    load_variables(prob, reduce(B) / P, reduce(A) / P)

    # (15) by hand, in nats, without its constant terms
    qu_l = kernels.quad(lk.h_u, A_l) + 1.0
    qe_l = kernels.beam_gain(lk.h_e, b_l) + kernels.quad(lk.h_e, A_l) + 1.0
    g_u, g_e = kernels.beam_gain(lk.h_u, b), kernels.beam_gain(lk.h_e, b)
    a_u, a_e = kernels.quad(lk.h_u, A), kernels.quad(lk.h_e, A)
    nats = (np.log(g_u + a_u + 1.0) + np.log(a_e + 1.0)
            - g_e / qe_l - a_u / qu_l - a_e / qe_l)
    assert prob.problem.objective.value == pytest.approx(float(np.sum(nats)), rel=1e-10)
    # ... plus the constants: the paper's (15) in bits, and it minorizes R_u - R_e
    const = np.sum(-np.log(qu_l) - np.log(qe_l) + kernels.quad(lk.h_u, A_l) / qu_l
                   + (kernels.beam_gain(lk.h_e, b_l) + kernels.quad(lk.h_e, A_l)) / qe_l)
    r_hat = LOG2E * (prob.problem.objective.value + const)
    assert r_hat == pytest.approx(float(np.sum(surrogate_15(lk.h_u, lk.h_e, B, A, B_l, A_l))),
                                  rel=1e-10)
    r_u, r_e = secrecy.rates(sc, rho, b, A)
    assert r_hat <= float(np.sum(r_u - r_e)) + 1e-12
    assert r_hat < float(np.sum(r_u - r_e)) - 1e-3          # strictly, away from the point

    # constraints: target / Gamma_t d_t^2, power / P_max, eavesdropper / Gamma_e d_e^2
    mg = secrecy.margins(sc, rho, b, A)
    lower, upper = [], []
    for c in prob.problem.constraints:
        if isinstance(c, cp.constraints.Inequality):
            lo, hi = c.args
            if lo.shape == ():                   # bound <= expression (N,)
                lower.append((float(lo.value), hi.value))
            else:                                # expression (N,) <= bound
                upper.append((lo.value, float(hi.value)))
        else:                                    # the PSD cones hold at the assigned point
            assert np.max(c.violation()) <= 1e-12
    assert len(lower) == 1 and len(upper) == (2 if caps else 1)
    # the bounds are 1, tightened by a small relative margin
    assert 1.0 <= lower[0][0] <= 1.0 + 1e-3
    np.testing.assert_allclose(lower[0][1], mg.target[0] + 1.0, rtol=1e-10)
    expected_upper = [1.0 - mg.power] + ([1.0 - mg.eavesdropper[0]] if caps else [])
    for expected in expected_upper:
        hits = [c for v, c in upper if np.allclose(v, expected, rtol=1e-10, atol=0)]
        assert len(hits) == 1 and 1.0 - 1e-3 <= hits[0] <= 1.0


def test_cvxpy_objective_is_tight_at_the_linearization_point(small_scenario: Scenario,
                                                             arc_trajectory,
                                                             simple_beams) -> None:
    """At (B, A) = (B^(l), A^(l)) the minorizer (15) equals R_u - R_e."""
    sc = small_scenario
    N, M, P = sc.slots, sc.antennas, sc.p_max_w
    rho = arc_trajectory(sc, 30.0)
    b, A = simple_beams(sc, rho)
    lk = designs.links(sc, rho)
    prob = sdr.sdr_problem(N, M, True)
    prob.set_geometry(sc, nodes.nodes(sc, rho))
    prob.set_point(outer(b) / P, A / P)
    load_variables(prob, outer(b) / P, A / P)
    qu = kernels.quad(lk.h_u, A) + 1.0
    qe = kernels.beam_gain(lk.h_e, b) + kernels.quad(lk.h_e, A) + 1.0
    const = np.sum(-np.log(qu) - np.log(qe) + (qu - 1.0) / qu + (qe - 1.0) / qe)
    r_u, r_e = secrecy.rates(sc, rho, b, A)
    assert LOG2E * (prob.problem.objective.value + const) == pytest.approx(
        float(np.sum(r_u - r_e)), rel=1e-10)


def test_subspace_basis_spans_the_steering_vectors(small_scenario: Scenario,
                                                   arc_trajectory) -> None:
    sc = small_scenario.replace(antennas=6)
    rho = arc_trajectory(sc, 30.0)
    lk = designs.links(sc, rho)
    Q = sdr.subspace_basis(nodes.nodes(sc, rho))
    assert Q.shape == (sc.slots, 6, 3)
    np.testing.assert_allclose(np.conj(np.swapaxes(Q, 1, 2)) @ Q,
                               np.broadcast_to(np.eye(3), (sc.slots, 3, 3)), atol=1e-12)
    for phi in (lk.phi_u, lk.phi_t, lk.phi_e):
        proj = np.einsum("nmr,nkr,nk->nm", Q, Q.conj(), phi)
        np.testing.assert_allclose(proj, phi, atol=1e-12)
    assert sdr.subspace_basis(nodes.nodes(sc.replace(antennas=3), lk_rho(sc))) is None


def lk_rho(sc: Scenario) -> np.ndarray:
    return secrecy.straight_trajectory(sc)


# --------------------------------------------------------------------------- the step
def assert_feasible_result(sc: Scenario, rho: np.ndarray, r: sdr.BeamformingResult,
                           caps: bool = True) -> None:
    assert r.feasible
    assert r.b.shape == (sc.slots, sc.antennas)
    assert r.A_s.shape == (sc.slots, sc.antennas, sc.antennas)
    v = verify(sc, rho, r.b, r.A_s, caps=caps)
    assert v.ok, v.reasons
    assert r.objective == pytest.approx(v.objective, rel=1e-12)


def test_step_from_feasible_init_never_worse(small_scenario: Scenario, arc_trajectory,
                                             simple_beams) -> None:
    sc = small_scenario
    rho = arc_trajectory(sc, 50.0)
    b0, A0 = simple_beams(sc, rho)
    f0 = secrecy.average_secrecy_rate(sc, rho, b0, A0)
    r = sdr.optimize_beamforming(sc, rho, init=(b0, A0),
                                options=BeamformingOptions(max_iterations=8))
    assert_feasible_result(sc, rho, r)
    assert r.objective >= f0 and r.objective > f0 + 1.0       # 0.175 -> ~2.43
    assert r.history[0] == pytest.approx(f0, rel=1e-12)
    assert r.history[-1] == pytest.approx(r.objective, rel=1e-12)
    # history: true objective after each SCA iteration, non-decreasing (minorizer + Lemma 1)
    assert len(r.history) == r.iterations + 1
    assert np.all(np.diff(r.history) >= -1e-7)
    assert r.status in (Status.CONVERGED, Status.ITERATION_LIMIT)
    assert r.time_s >= r.solver_time_s > 0.0
    # restarting from the result: never worse
    r2 = sdr.optimize_beamforming(sc, rho, init=(r.b, r.A_s),
                                 options=BeamformingOptions(max_iterations=2))
    assert_feasible_result(sc, rho, r2)
    assert r2.objective >= r.objective


def test_step_iteration_limit(small_scenario: Scenario, arc_trajectory, simple_beams) -> None:
    sc = small_scenario
    rho = arc_trajectory(sc, 50.0)
    b0, A0 = simple_beams(sc, rho)
    r = sdr.optimize_beamforming(sc, rho, init=(b0, A0),
                                options=BeamformingOptions(max_iterations=2))
    assert r.status == Status.ITERATION_LIMIT and r.iterations == 2
    assert_feasible_result(sc, rho, r)


@pytest.mark.parametrize("init", ["none", "infeasible"])
def test_step_without_feasible_init(small_scenario: Scenario, arc_trajectory,
                                    init: str) -> None:
    """The feasibility step (linearized at zero) gives the first feasible point."""
    sc = small_scenario
    rho = arc_trajectory(sc, 50.0)
    start = None
    if init == "infeasible":
        start = (np.zeros((sc.slots, sc.antennas), complex),
                 np.zeros((sc.slots, sc.antennas, sc.antennas), complex))
        assert not sdr.is_feasible(sc, rho, *start, caps=True)
    r = sdr.optimize_beamforming(sc, rho, init=start)
    assert_feasible_result(sc, rho, r)
    assert r.status == Status.CONVERGED
    assert len(r.history) == r.iterations
    assert np.all(np.diff(r.history) >= -1e-7)
    assert r.objective > 2.0


def test_relaxation_without_sensing_security(small_scenario: Scenario, arc_trajectory) -> None:
    sc = small_scenario
    rho = arc_trajectory(sc, 50.0)
    r = sdr.optimize_beamforming(sc, rho, spec=SCHEMES["proposed"])
    free = sdr.optimize_beamforming(sc, rho, spec=SCHEMES["no_sensing_security"], init=(r.b, r.A_s))
    assert_feasible_result(sc, rho, free, caps=False)
    assert free.objective >= r.objective


def test_scs_with_tight_tolerances_matches_clarabel(arc_trajectory) -> None:
    sc = Scenario(slots=6, antennas=2)
    rho = arc_trajectory(sc, 40.0)
    ref = sdr.optimize_beamforming(sc, rho)
    # tight tolerances; no warm start, so the result does not depend on earlier solves of the
    # cached problem
    r = sdr.optimize_beamforming(sc, rho, options=BeamformingOptions(
        solver="scs",
        solver_options={"eps_abs": 1e-9, "eps_rel": 1e-9, "warm_start": False}))
    assert_feasible_result(sc, rho, ref)
    assert_feasible_result(sc, rho, r)
    assert abs(r.objective - ref.objective) < 3e-3


def scs_versus_clarabel(sc: Scenario, rho: np.ndarray) -> tuple[sdr.BeamformingResult,
                                                                 sdr.BeamformingResult]:
    """(Clarabel, SCS with the default options) on fresh problems: the cached problem of the
    shape is rebuilt, so SCS starts cold whatever ran before in this process."""
    sdr.sdr_problem.cache_clear()
    ref = sdr.optimize_beamforming(sc, rho)
    return ref, sdr.optimize_beamforming(sc, rho, options=BeamformingOptions(solver="scs"))


def test_scs_default_options_match_clarabel(arc_trajectory) -> None:
    sc = Scenario(slots=6, antennas=2)
    rho = arc_trajectory(sc, 40.0)
    ref, r = scs_versus_clarabel(sc, rho)
    assert_feasible_result(sc, rho, ref)
    assert_feasible_result(sc, rho, r)
    assert abs(r.objective - ref.objective) < 3e-3


def test_scs_default_options_match_clarabel_m4(small_scenario: Scenario,
                                               arc_trajectory) -> None:
    sc = small_scenario
    rho = arc_trajectory(sc, 50.0)
    ref, r = scs_versus_clarabel(sc, rho)
    assert_feasible_result(sc, rho, ref)
    assert_feasible_result(sc, rho, r)
    assert abs(r.objective - ref.objective) < 3e-3


def test_scs_cold_started_matches_clarabel_m4(arc_trajectory) -> None:
    sc = Scenario(slots=6)
    rho = arc_trajectory(sc, 40.0)
    sdr.sdr_problem.cache_clear()
    ref = sdr.optimize_beamforming(sc, rho)
    r = sdr.optimize_beamforming(sc, rho, options=BeamformingOptions(solver="scs",
                                                  solver_options={"warm_start": False}))
    assert_feasible_result(sc, rho, r)
    assert abs(r.objective - ref.objective) < 3e-3


def test_invalid_solver_name(small_scenario: Scenario) -> None:
    with pytest.raises(ValueError, match="clarabel"):
        sdr.optimize_beamforming(small_scenario, secrecy.straight_trajectory(small_scenario),
                                options=BeamformingOptions(solver="mosek"))


def bisector_geometry() -> tuple[Scenario, np.ndarray]:
    """Slot 4 at (300, 490) m, where d_t = d_e: Phi_t = Phi_e, so the target gain is at most
    the eavesdropper cap Gamma_e d^2 < Gamma_t d^2 when Gamma_t = 1.5 Gamma_e."""
    sc = Scenario(slots=8, gamma_t=1.5e-6)
    rho = secrecy.straight_trajectory(sc)
    rho[3] = (300.0, 490.0)
    lk = designs.links(sc, rho)
    assert lk.d_t[3] == pytest.approx(lk.d_e[3], rel=1e-14)
    return sc, rho


def test_infeasible_slot_is_reported_scs() -> None:
    sc, rho = bisector_geometry()
    r = sdr.optimize_beamforming(sc, rho, options=BeamformingOptions(solver="scs"))
    assert not r.feasible
    assert r.status == Status.INFEASIBLE
    assert "slots [4]" in r.message and "gamma_t" in r.message
    assert np.isfinite(r.objective)


@pytest.mark.parametrize("geometry", ["one_slot", "all_slots"])
def test_infeasible_thresholds_do_not_raise(geometry: str) -> None:
    if geometry == "one_slot":
        sc, rho = bisector_geometry()
    else:
        sc = Scenario(slots=8, gamma_t=1e-3)
        rho = secrecy.straight_trajectory(sc)
    r = sdr.optimize_beamforming(sc, rho)
    assert not r.feasible
    assert r.status in (Status.INFEASIBLE, Status.SOLVER_ERROR, Status.FAILED)
    assert np.isfinite(r.objective)
    assert np.all(np.isfinite(r.b)) and np.all(np.isfinite(r.A_s))
    assert r.message


def test_infeasible_everywhere_names_all_slots() -> None:
    """gamma_t d_t^2 >= 40 W > M P_max: every slot is reported."""
    sc = Scenario(slots=8, gamma_t=1e-3)
    r = sdr.optimize_beamforming(sc, secrecy.straight_trajectory(sc))
    assert not r.feasible and r.status == Status.INFEASIBLE
    assert "slots [1, 2, 3, 4, 5, 6, 7, 8]" in r.message and "gamma_t" in r.message


def test_infeasible_slot_is_named_with_default_solver() -> None:
    sc, rho = bisector_geometry()
    r = sdr.optimize_beamforming(sc, rho)
    assert not r.feasible
    assert "slots [4]" in r.message and "gamma_t" in r.message


def near_bisector_geometry() -> tuple[Scenario, np.ndarray]:
    """The eavesdropper at (300, 540) m (issue 21), slot 3 of the straight flight 4 mm short
    of y = 58700 / 120 m, where d_t = d_e on x = 300: d_t - d_e = -1.2 mm, so Phi_t is nearly
    Phi_e and the floor (13c) and the cap (13d) (Gamma_t = Gamma_e) nearly the same
    functional, met only in a thin sliver. Clarabel stalls on that slot at its defaults
    ("insufficient progress"), on its own and in the 6-slot problem (from 2 to 10 mm short
    of that point; at 1 mm and less it returns inaccurate solutions instead)."""
    sc = Scenario(slots=6, eavesdropper_m=(300.0, 540.0))
    rho = secrecy.straight_trajectory(sc)
    rho[2] = (300.0, 58700.0 / 120.0 - 4e-3)
    lk = designs.links(sc, rho)
    assert lk.d_t[2] - lk.d_e[2] == pytest.approx(-1.16e-3, rel=1e-2)
    return sc, rho


@pytest.mark.parametrize("per_slot", [False, True])
def test_a_slot_that_stalls_clarabel_is_retried_on_its_own(monkeypatch: pytest.MonkeyPatch,
                                                           per_slot: bool) -> None:
    """The 6-slot problem fails; every slot is solved on its own and only the near-bisector
    slot fails again, which Clarabel with more regularization solves: SCS is never called
    (it took 8 s a time on the 24-slot problem), and the design verifies. Clarabel on each
    slot's program (``per_slot``) stalls at the same slot and takes the same path."""
    sc, rho = near_bisector_geometry()
    geo = nodes.nodes(sc, rho)
    probe = sdr.SdrProblem(sc.slots, 3, True)
    probe.set_geometry(sc, geo, sdr.subspace_basis(geo))
    rows = probe.cu.value.copy()             # the user channel of each slot: which slot it is
    real_solve = sdr.SdrProblem.solve
    calls = []

    def solve(self, solver, solver_options):
        out = real_solve(self, solver, solver_options)
        regularized = "static_regularization_constant" in solver_options
        slot = int(np.flatnonzero(np.all(rows == self.cu.value[0], axis=1))[0])
        calls.append((self.shape[0], slot if self.shape[0] == 1 else None, solver,
                      regularized, out[0]))
        return out

    monkeypatch.setattr(sdr.SdrProblem, "solve", solve)
    r = sdr.optimize_beamforming(sc, rho, options=BeamformingOptions(max_iterations=3,
                                                                     per_slot=per_slot))
    assert_feasible_result(sc, rho, r)
    assert {c[2] for c in calls} == {"clarabel"}
    joint = [c[4] for c in calls if c[0] == sc.slots]
    assert Status.SOLVER_ERROR in joint and len(joint) == r.iterations
    stalled = {c[1] for c in calls if c[0] == 1 and not c[3] and c[4] is not Status.CONVERGED}
    assert stalled == {2}
    assert all(c[1] == 2 and c[4] is Status.CONVERGED for c in calls if c[3])
    assert "retried on their own" in r.message and "with Clarabel regularized more" in r.message


def test_the_placement_of_issue_21_never_hands_the_whole_sdp_to_scs(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The eavesdropper at (300, 540) m in the paper's scenario, and a slot of the straight
    flight 3 mm from the point equidistant from target and eavesdropper (where the AO's
    trajectory ended a slot by its third iteration, before the step's second-order
    corrections): Clarabel stalls on the 24-slot SDP. SCS ran on the whole SDP there (6
    solves, 33 s of the command's 36.7 s); now no 24-slot problem goes to SCS, and the
    design verifies."""
    sc = Scenario(eavesdropper_m=(300.0, 540.0))
    rho = secrecy.straight_trajectory(sc)
    rho[10, 1] = 58700.0 / 120.0 - 3e-3      # |rho - t| = |rho - e| at y = 489.1667 m
    real_solve = sdr.SdrProblem.solve
    calls = []

    def solve(self, solver, solver_options):
        out = real_solve(self, solver, solver_options)
        calls.append((self.shape[0], solver, out[0]))
        return out

    monkeypatch.setattr(sdr.SdrProblem, "solve", solve)
    bf = sdr.optimize_beamforming(sc, rho, spec=SCHEMES["proposed"],
                                  options=BeamformingOptions(max_iterations=3))
    assert bf.feasible and verify(sc, rho, bf.b, bf.A_s).ok, bf.message
    # the point of the test: the slot stalls Clarabel on the whole SDP
    assert (sc.slots, "clarabel", Status.SOLVER_ERROR) in calls
    assert not [c for c in calls if c[0] == sc.slots and c[1] == "scs"]


def test_subspace_reduction_gives_the_full_problems_optimum(arc_trajectory) -> None:
    """M = 5 > 3: the SDP over span{Phi_u, Phi_t, Phi_e} reaches the full SDP's optimum."""
    sc = Scenario(slots=6, antennas=5)
    rho = arc_trajectory(sc, 40.0)
    reduced = sdr.optimize_beamforming(sc, rho)
    full = sdr.optimize_beamforming(sc, rho, options=BeamformingOptions(subspace=False))
    assert_feasible_result(sc, rho, reduced)
    assert_feasible_result(sc, rho, full)
    assert reduced.objective == pytest.approx(full.objective, abs=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_step_history_monotone_random_geometry(seed: int) -> None:
    """Nodes uniform in [200,400] x [400,600] m, the straight line: every SCA iterate is
    verified and the true objective never decreases (minorizer (15) + Lemma 1)."""
    rng = np.random.default_rng(seed)
    pts = [(float(rng.uniform(200, 400)), float(rng.uniform(400, 600))) for _ in range(3)]
    sc = Scenario(slots=6, user_m=pts[0], target_m=pts[1], eavesdropper_m=pts[2])
    rho = secrecy.straight_trajectory(sc)
    r = sdr.optimize_beamforming(sc, rho)
    assert_feasible_result(sc, rho, r)
    assert r.status == Status.CONVERGED
    assert len(r.history) == r.iterations >= 2
    assert np.all(np.diff(r.history) >= -1e-7), r.history
    assert r.objective == max(r.history)


def test_a_solver_switch_does_not_recompile(small_scenario: Scenario, arc_trajectory,
                                            simple_beams, monkeypatch: pytest.MonkeyPatch
                                            ) -> None:
    """Clarabel, then its SCS fallback, then Clarabel again: SCS's compilation is kept
    (cvxpy keeps only the last solver's per problem: one problem recompiled at every switch,
    11 s a time at N = 192), Clarabel's solves compile nothing (the slots' conic programs
    come from the parameters), and both give the same subproblem's solution."""
    sc = small_scenario
    N, M, P = sc.slots, sc.antennas, sc.p_max_w
    rho = arc_trajectory(sc, 50.0)
    b, A = simple_beams(sc, rho)
    sdr.sdr_problem.cache_clear()
    prob = sdr.sdr_problem(N, M, True)
    prob.per_slot = True
    prob.set_geometry(sc, nodes.nodes(sc, rho))
    prob.set_point(outer(b) / P, A / P)
    chains = []
    construct = cp.Problem._construct_chain

    def counted(self, *args, **kwargs):
        chains.append(kwargs.get("solver", args[0] if args else None))
        return construct(self, *args, **kwargs)

    monkeypatch.setattr(cp.Problem, "_construct_chain", counted)
    out = {}
    for solver in ("clarabel", "scs", "clarabel", "scs"):
        st, B, A_s, _ = prob.solve(solver, conic.SOLVER_DEFAULTS[solver]["solver_options"])
        assert st is Status.CONVERGED, solver
        out.setdefault(solver, []).append(np.real(np.trace(B, axis1=1, axis2=2)))
    assert chains == ["SCS"]
    np.testing.assert_allclose(out["clarabel"][0], out["clarabel"][1], rtol=1e-9)
    np.testing.assert_allclose(out["scs"][0], out["clarabel"][0], rtol=1e-3)
    prob.per_slot = False            # one cvxpy problem: compiled for each solver once
    chains.clear()
    for solver in ("clarabel", "scs", "clarabel"):
        assert prob.solve(solver, conic.SOLVER_DEFAULTS[solver]["solver_options"])[0] \
            is Status.CONVERGED
    assert chains == ["CLARABEL"]
    sdr.sdr_problem.cache_clear()


@pytest.mark.parametrize("rows", [1, 3])
def test_clarabel_slot_programs_solve_the_cvxpy_problem(small_scenario: Scenario,
                                                         arc_trajectory, simple_beams,
                                                         rows: int) -> None:
    """The slots' conic programs (`SdrProblem.conic_data`, solved by Clarabel one by one) are
    the cvxpy problem's slots: their solution, loaded into the cvxpy variables, meets every
    constraint of the N-slot cvxpy problem and reaches the optimum cvxpy's own Clarabel solve
    finds (1e-7 relative), for one eavesdropper row (two logs) and for the epigraph of
    several rows (three eavesdroppers)."""
    sc = small_scenario
    rho = arc_trajectory(sc, 50.0)
    b, A = simple_beams(sc, rho)                 # the point of the linearization
    if rows > 1:
        sc = dataclasses.replace(sc, eavesdropper_m=((350.0, 500.0), (150.0, 420.0),
                                                     (420.0, 300.0)))
    N, M, P = sc.slots, sc.antennas, sc.p_max_w
    geo = nodes.nodes(sc, rho)
    assert geo.h_e.shape[0] == rows
    prob = sdr.SdrProblem(N, M, True, 1, rows)
    prob.set_geometry(sc, geo)
    prob.set_point(outer(b) / P, A / P)
    q, Ac, bc, cones = prob.conic_data()
    statuses, x, _ = conic.clarabel_batch(q, Ac, bc, cones, {})
    assert all(st is Status.CONVERGED for st in statuses)
    assert conic.solve(prob.problem, "clarabel", {}).solved
    optimum = prob.problem.value
    xb, xa = prob.triangles(x)
    prob.xb.value, prob.xa.value = xb, xa
    if rows > 1:
        prob.t.value = x[:, -1]
    for c in prob.problem.constraints:
        assert np.all(c.violation() <= 1e-7), c
    assert prob.problem.objective.value == pytest.approx(optimum, rel=1e-7)


def test_per_slot_step_reaches_the_n_slot_problems_objective(arc_trajectory) -> None:
    """The step with each slot's program solved by Clarabel (``per_slot``, the joint NLP's
    start) reaches the objective of the step over one N-slot cvxpy problem, verified, and
    the joint NLP's start asks for it."""
    from nlp_isac.methods.nlp import start_beamforming_options

    sc = Scenario(slots=8)
    rho = arc_trajectory(sc, 50.0)
    ref = sdr.optimize_beamforming(sc, rho)
    r = sdr.optimize_beamforming(sc, rho, options=BeamformingOptions(per_slot=True))
    assert_feasible_result(sc, rho, ref)
    assert_feasible_result(sc, rho, r)
    assert r.objective == pytest.approx(ref.objective, rel=1e-6)
    assert start_beamforming_options(sc, None).per_slot
    assert not start_beamforming_options(sc, {"per_slot": False}).per_slot


# --------------------------------------------------------------------------- clarabel_batch
def test_csc_parts_store_each_matrix_as_scipy_does() -> None:
    """`conic.csc_parts` (one pass over the stack) gives each matrix the arrays that
    ``scipy.sparse.csc_matrix`` of it stores: Clarabel gets the same data, so the same solve."""
    import scipy.sparse as sp

    rng = np.random.default_rng(3)
    A = rng.standard_normal((7, 9, 5))
    A[rng.random(A.shape) < 0.6] = 0.0
    A[1] = 0.0                  # an all-zero matrix
    A[2, :, 3] = -0.0           # a negative zero is not stored either
    A[4, :, 0] = 0.0            # an empty first column
    A[5] = 1.0                  # a dense one
    for k, parts in enumerate(conic.csc_parts(A)):
        want = sp.csc_matrix(A[k])
        got = sp.csc_matrix(parts, shape=A[k].shape)
        for name in ("indptr", "indices", "data"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
            assert getattr(got, name).dtype == getattr(want, name).dtype, (k, name)


def test_clarabel_batch_psd_triangle_is_the_upper_triangle_by_columns() -> None:
    """min <C, X> s.t. tr X = 1, X PSD (3 x 3) is C's smallest eigenvalue at X = v v^T
    (numpy's eigenvector): Clarabel's x is v v^T's upper triangle by columns, (0,0), (0,1),
    (1,1), (0,2), (1,2), (2,2), the off-diagonal entries times sqrt 2 (by rows, or
    unscaled, the objective and x would differ)."""
    C = np.array([[4.0, 1.0, -2.0], [1.0, 3.0, 0.5], [-2.0, 0.5, 1.0]])
    cols = [(0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2)]
    r2 = np.sqrt(2.0)
    c = np.array([C[i, j] * (1.0 if i == j else r2) for i, j in cols])   # <C, X> = c @ x
    tr = np.array([1.0 if i == j else 0.0 for i, j in cols])
    A = np.vstack([tr, -tr, -np.eye(6)])[None]          # tr X <= 1, -tr X <= -1, x in PSD
    b = np.concatenate([[1.0, -1.0], np.zeros(6)])[None]
    st, x, _ = conic.clarabel_batch(c[None], A, b, [("nonneg", 2), ("psd", 3)], {})
    w, V = np.linalg.eigh(C)
    X = np.outer(V[:, 0], V[:, 0])
    assert st == [Status.CONVERGED]
    assert c @ x[0] == pytest.approx(w[0], abs=1e-7)
    np.testing.assert_allclose(x[0], [X[i, j] * (1.0 if i == j else r2) for i, j in cols],
                               atol=1e-6)


def test_clarabel_batch_exp_cone_statuses_and_non_finite_data() -> None:
    """Three programs of one shape: max tau s.t. (tau, 1, z) in K_exp, i.e. exp(tau) <= z
    (y exp(x / y) <= z), and tau <= u: z = 3 gives log 3; u = -1 with 0 <= tau infeasible;
    a NaN in the data is not handed to Clarabel. Only solved programs have an x."""
    q = np.array([[-1.0]] * 3)
    A = np.array([[[-1.0], [0.0], [0.0], [1.0], [-1.0]]] * 3)
    b = np.array([[0.0, 1.0, 3.0, 10.0, 0.0], [0.0, 1.0, 3.0, -1.0, 0.0],
                  [0.0, 1.0, 3.0, 10.0, 10.0]])
    A[2, 4, 0] = np.nan
    st, x, _ = conic.clarabel_batch(q, A, b, [("exp", 1), ("nonneg", 2)], {})
    assert st == [Status.CONVERGED, Status.INFEASIBLE, Status.SOLVER_ERROR]
    assert x[0, 0] == pytest.approx(np.log(3.0), rel=1e-7)
    assert np.all(np.isnan(x[1:]))
    b[0, 4] = -2.0                        # tau >= 2 > log 3 with the iteration limit 1
    st, x, _ = conic.clarabel_batch(q[:1], A[:1], b[:1], [("exp", 1), ("nonneg", 2)],
                                    {"max_iter": 1})
    assert st == [Status.ITERATION_LIMIT] and np.all(np.isnan(x))


@pytest.mark.parametrize("slots, worst", [
    ([Status.CONVERGED, Status.ACCEPTABLE], Status.ACCEPTABLE),
    ([Status.ITERATION_LIMIT, Status.SOLVER_ERROR], Status.SOLVER_ERROR),
    ([Status.SOLVER_ERROR, Status.INFEASIBLE], Status.INFEASIBLE),
    ([Status.CONVERGED, Status.ITERATION_LIMIT], Status.ITERATION_LIMIT)])
def test_per_slot_status_is_the_worst_slots(small_scenario: Scenario, arc_trajectory,
                                            simple_beams, monkeypatch: pytest.MonkeyPatch,
                                            slots: list[Status], worst: Status) -> None:
    """The slots solved on their own (the last two with these statuses): a failed slot
    fails the solve, INFEASIBLE (a certificate) before SOLVER_ERROR (which sends the step's
    slots down their own fallback, an iteration limit among them) before an iteration
    limit; the design only when every slot is solved."""
    sc = small_scenario
    rho = arc_trajectory(sc, 50.0)
    b, A = simple_beams(sc, rho)
    slots = [Status.CONVERGED] * (sc.slots - 2) + slots
    prob = sdr.SdrProblem(sc.slots, sc.antennas, True)
    prob.per_slot = True
    prob.set_geometry(sc, nodes.nodes(sc, rho))
    prob.set_point(outer(b) / sc.p_max_w, A / sc.p_max_w)
    real = conic.clarabel_batch

    def batch(*args):
        _, x, t = real(*args)
        return list(slots), x, t

    monkeypatch.setattr(conic, "clarabel_batch", batch)
    st, B, A_s, _ = prob.solve("clarabel", {})
    assert st is worst
    assert (B is None) is (worst not in (Status.CONVERGED, Status.ACCEPTABLE))
