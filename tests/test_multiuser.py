"""K-user beamforming at one slot (nlp_isac.steps.multiuser*): the numpy evaluation against
a direct formula, the SDR + SCA path (K = 1 against the single-user step), the K-user Lemma 1,
the randomization, the SCA on the beams, per-user MRT and zero forcing."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nlp_isac.core.options import BeamformingOptions
from nlp_isac.core.scenario import paper_scenario
from nlp_isac.model import nodes, secrecy
from nlp_isac.model.kernels import steering
from nlp_isac.steps import closed_forms, sdr
from nlp_isac.steps import multiuser as mu
from nlp_isac.steps import multiuser_beams as mb
from nlp_isac.steps import multiuser_closed as mc
from nlp_isac.steps import multiuser_sdr as ms
from nlp_isac.steps.rank_one import rank_one_recovery

SC = paper_scenario()
RHO = secrecy.straight_trajectory(SC)
GEO = nodes.nodes(SC, RHO)


def instance(seed: int, K: int, M: int = 4, J: int = 1, **flags) -> mu.SlotInputs:
    """A slot with K users, one target and J eavesdroppers at distinct random distances
    (the paper's altitude, gains and thresholds)."""
    rng = np.random.default_rng(seed)
    D = SC.altitude_m
    d = D + np.sort(rng.choice(np.arange(5.0, 200.0, 7.0), K + 1 + J, replace=False))
    d = rng.permutation(d)
    phi = steering(d[:, None], D, M)[:, 0]
    h = nodes.channel_gain(SC, d)[:, None] * phi
    dt, de = d[K], d[K + 1:]
    return mu.SlotInputs(h[:K], h[K + 1:], np.arange(J), phi[K:K + 1],
                         np.array([SC.gamma_t * dt**2]), phi[K + 1:], SC.gamma_e * de**2,
                         SC.p_max_w, **flags)


def direct_secrecy(inp: mu.SlotInputs, b: np.ndarray, A: np.ndarray) -> np.ndarray:
    """[log2(1 + SINR_k) - max_r log2(1 + SINR_rk)]^+ by loops over users, streams, rows."""
    K = len(b)
    out = np.zeros(K)
    for k in range(K):
        def sinr(h, others, k=k):
            sig = abs(np.vdot(h, b[k])) ** 2
            inter = sum(abs(np.vdot(h, b[j])) ** 2 for j in range(K) if j != k) if others else 0
            return sig / (inter + np.real(np.vdot(h, A @ h)) + 1.0)
        ru = np.log2(1 + sinr(inp.h_u[k], True))
        re = max(np.log2(1 + sinr(h, not inp.cancels_streams)) for h in inp.h_e)
        out[k] = max(ru - re, 0.0)
    return out


def direct_margins(inp: mu.SlotInputs, b: np.ndarray, A: np.ndarray) -> float:
    """The least relative margin of the floors, caps and power (direct sums)."""
    return direct_covariance_margins(inp, sum(np.outer(v, v.conj()) for v in b) + A)


def direct_relaxed_secrecy(inp: mu.SlotInputs, B: np.ndarray, A: np.ndarray) -> np.ndarray:
    """The users' secrecy rates of covariances B (K, M, M) (h^H B_k h for |h^H b_k|^2), by
    loops over users, streams and rows."""
    K = len(B)

    def q(h: np.ndarray, X: np.ndarray) -> float:
        return float(np.real(np.vdot(h, X @ h)))

    out = np.zeros(K)
    for k in range(K):
        def sinr(h, others, k=k):
            inter = sum(q(h, B[j]) for j in range(K) if j != k) if others else 0.0
            return q(h, B[k]) / (inter + q(h, A) + 1.0)
        re = max(np.log2(1 + sinr(h, not inp.cancels_streams)) for h in inp.h_e)
        out[k] = max(np.log2(1 + sinr(inp.h_u[k], True)) - re, 0.0)
    return out


def direct_covariance_margins(inp: mu.SlotInputs, E: np.ndarray) -> float:
    """The least relative margin of the floors, caps and power of the whole covariance E."""
    zt = np.real(np.einsum("tm,mn,tn->t", inp.phi_t.conj(), E, inp.phi_t))
    ze = np.real(np.einsum("rm,mn,rn->r", inp.phi_e.conj(), E, inp.phi_e))
    m = [np.min(zt / inp.floor_w - 1.0), 1.0 - np.real(np.trace(E)) / inp.p_max_w]
    return min(m + ([np.min(1.0 - ze / inp.cap_w)] if inp.caps else []))


@pytest.mark.parametrize("cancels", [False, True])
def test_slot_values_match_the_direct_formula(cancels: bool) -> None:
    inp = dataclasses.replace(instance(3, 3, 4, 2), cancels_streams=cancels)
    rng = np.random.default_rng(0)
    b = 0.3 * (rng.standard_normal((3, 4)) + 1j * rng.standard_normal((3, 4)))
    G = rng.standard_normal((4, 4)) + 1j * rng.standard_normal((4, 4))
    A = 0.05 * G @ G.conj().T
    np.testing.assert_allclose(mu.user_secrecy(inp, b, A), direct_secrecy(inp, b, A),
                               rtol=1e-12, atol=1e-14)
    v = mu.slot_values(inp, b, A)
    least = min(np.min(v.target_margin), float(v.power_margin), np.min(v.eavesdropper_margin))
    assert least == pytest.approx(direct_margins(inp, b, A), rel=1e-12)
    # a design's covariances B_k = b_k b_k^H give the same values (the relaxation is exact)
    B = np.einsum("ki,kj->kij", b, b.conj())
    np.testing.assert_allclose(mu.user_secrecy(inp, B, A), direct_secrecy(inp, b, A),
                               rtol=1e-12, atol=1e-14)


def test_bad_inputs_name_the_field() -> None:
    inp = instance(0, 2)
    with pytest.raises(ValueError, match="cap_w"):
        dataclasses.replace(inp, cap_w=np.ones(3))
    with pytest.raises(ValueError, match="objective"):
        dataclasses.replace(inp, objective="max")
    with pytest.raises(ValueError, match="user_m"):
        mc.zf_directions(instance(0, 5, M=4))


def test_the_subproblems_are_dpp() -> None:
    for obj in mu.OBJECTIVES:
        for cancels in (False, True):
            assert ms.covariance_problem(2, 4, 1, 2, True, cancels, obj).problem.is_dpp()
            assert mb.beam_problem(2, 4, 1, 2, True, cancels, obj).problem.is_dpp()


@pytest.mark.slow  # (the suite's 10 minutes: -m slow runs it)
def test_k1_reproduces_the_single_user_sdr() -> None:
    """Same subproblems: for K = 1 the covariance SCA is `SdrProblem`'s (its linearization at
    (B, A) equals the one at the Lemma 1 point: h_u^H A h_u and the whole covariance are
    unchanged), so at tight tolerances both reach the same fixed point, to the SCA
    tolerance and the solver's accuracy (the single-user step stops on the N-slot average)."""
    ref = sdr.optimize_beamforming(SC, RHO, options=BeamformingOptions(tolerance=1e-9,
                                                                        max_iterations=200))
    per_slot = secrecy.secrecy_rate(SC, RHO, ref.b, ref.A_s)
    exact = mu.MultiuserOptions(tolerance=1e-10, max_iterations=200, refine=False,
                                candidates=0)
    for n in (0, 23):
        inp = mu.slot_inputs(GEO, n, SC.p_max_w)
        d = ms.sdr_design(inp, exact)
        assert d.feasible and d.rank_one
        assert d.value == pytest.approx(per_slot[n], abs=1e-6)
        refined = ms.sdr_design(inp)
        assert refined.feasible and refined.value >= per_slot[n] - 1e-6


def test_lemma_one_for_k_users() -> None:
    """Whole covariance kept; each user's SINR equals its relaxed value; every eavesdropper's
    SINR only drops; K = 1 is `rank_one_recovery`."""
    inp = instance(5, 3, 4, 2)
    rng = np.random.default_rng(1)
    G = rng.standard_normal((3, 4, 2)) + 1j * rng.standard_normal((3, 4, 2))
    B = 0.1 * G @ np.conj(np.swapaxes(G, 1, 2))
    A = 0.02 * np.eye(4)
    b, A_bar = ms.lemma_one(inp, B, A)
    np.testing.assert_allclose(np.einsum("ki,kj->ij", b, b.conj()) + A_bar, B.sum(0) + A,
                               atol=1e-14)
    relaxed, rec = mu.slot_values(inp, B, A), mu.slot_values(inp, b, A_bar)
    np.testing.assert_allclose(rec.rate_u, relaxed.rate_u, rtol=1e-12)
    assert np.all(rec.rate_e <= relaxed.rate_e + 1e-12)
    one = dataclasses.replace(inp, h_u=inp.h_u[:1])
    b1, A1 = ms.lemma_one(one, B[:1], A)
    rb, rA = rank_one_recovery(B[:1], A[None], inp.h_u[:1])
    np.testing.assert_allclose(b1, rb, atol=1e-15)
    np.testing.assert_allclose(A1, rA[0], atol=1e-15)


@pytest.mark.parametrize("objective", mu.OBJECTIVES)
def test_sdr_design_is_verified_by_the_direct_formula(objective: str) -> None:
    inp = instance(11, 3, 4, 2, objective=objective)
    d = ms.sdr_design(inp, mu.MultiuserOptions(candidates=8))
    assert d.feasible
    assert direct_margins(inp, d.b, d.A_s) >= -1e-6
    np.testing.assert_allclose(d.secrecy, direct_secrecy(inp, d.b, d.A_s), rtol=1e-10,
                               atol=1e-12)
    f = np.sum if objective == "sum" else np.min
    assert d.value == pytest.approx(f(d.secrecy), rel=1e-12)
    # the recovered design is worth at least the relaxation (the K-user Lemma 1)
    assert d.value >= d.stats["relaxed_value"] - 1e-9
    assert d.stats["refined_value"] >= d.stats["recovered_value"] - 1e-12


def test_a_stretched_sca_step_is_feasible_and_worth_at_least_the_step() -> None:
    """`extrapolated` against the direct sums: along the SCA from zero the point it returns
    is PSD, meets the floors, caps and power exactly, and is worth (the direct formula) at
    least the subproblem's solution; some steps are stretched; ``limit`` 1 is the solution."""
    inp = instance(11, 3, 4, 2)
    K, M = inp.shape[:2]
    prob = ms.covariance_problem(*inp.shape, inp.caps, False, "sum")
    prob.load(inp)
    B, A = np.zeros((K, M, M), complex), np.zeros((M, M), complex)
    factors = []
    for _ in range(8):
        prob.linearize(inp, B, A)
        Bn, An, _ = prob.solve("clarabel")
        f1, B1, A1, a1 = ms.extrapolated(inp, (B, A), (Bn, An), 1.0, 1e-7)
        assert a1 == 1.0 and B1 is Bn and A1 is An
        f, B, A, a = ms.extrapolated(inp, (B, A), (Bn, An), 256.0, 1e-7)
        assert f == pytest.approx(np.sum(direct_relaxed_secrecy(inp, B, A)), rel=1e-12)
        assert f >= np.sum(direct_relaxed_secrecy(inp, Bn, An)) - 1e-12
        assert direct_covariance_margins(inp, B.sum(axis=0) + A) >= -1e-12
        for X in (*B, A):
            assert np.min(np.linalg.eigvalsh(X)) >= -1e-12 * max(np.real(np.trace(X)), 1e-300)
        factors.append(a)
    assert max(factors) > 1.0


def test_a_warm_start_at_its_fixed_point_takes_one_solve() -> None:
    """The first step's change is counted from ``init``'s relaxed value (the AO's warm-started
    slots): started at the point it converged to, the SCA solves once and keeps its value."""
    inp = instance(11, 3, 4, 2)
    opts = mu.MultiuserOptions()
    B, A, cold = ms.sdr_sca(inp, opts)
    assert cold["sdr_iterations"] > 1
    _, _, warm = ms.sdr_sca(inp, opts, (B, A))
    assert warm["sdr_iterations"] == 1
    assert warm["relaxed_value"] == pytest.approx(cold["relaxed_value"], rel=opts.tolerance)
    assert warm["relaxed_value"] >= cold["relaxed_value"] - 1e-9


def test_rank_one_detection() -> None:
    """K = 1 at a paper slot: the SDR solution is rank one (Lemma 1); a rank-two B is not."""
    d = ms.sdr_design(mu.slot_inputs(GEO, 5, SC.p_max_w))
    assert d.rank_one and d.stats["rank_ratios"][0] <= 1e-6
    B = np.diag([1.0, 0.5, 0.0, 0.0]).astype(complex)[None]
    assert ms.rank_ratios(B)[0] == pytest.approx(0.5)


def test_randomization_is_deterministic() -> None:
    inp = instance(2, 2)
    rng = np.random.default_rng(3)
    G = rng.standard_normal((2, 4, 3)) + 1j * rng.standard_normal((2, 4, 3))
    B = 0.05 * G @ np.conj(np.swapaxes(G, 1, 2))
    A = np.zeros((4, 4), complex)
    one = [b for b, _ in ms.randomized(inp, B, A, 5, seed=7)]
    two = [b for b, _ in ms.randomized(inp, B, A, 5, seed=7)]
    other = [b for b, _ in ms.randomized(inp, B, A, 5, seed=8)]
    assert len(one) == 5 and all(np.array_equal(x, y) for x, y in zip(one, two, strict=True))
    assert not np.allclose(one[0], other[0])
    for b in one:  # inside the power and the caps, own signal at most the relaxed one
        assert np.sum(np.abs(b) ** 2) <= inp.p_max_w * (1 + 1e-12)
        assert np.all(mu.slot_values(inp, b, A).eavesdropper_margin >= -1e-12)
    opts = mu.MultiuserOptions(candidates=6, seed=4)
    d1, d2 = ms.sdr_design(inp, opts), ms.sdr_design(inp, opts)
    assert np.array_equal(d1.b, d2.b) and d1.stats["kept_candidate"] == d2.stats[
        "kept_candidate"]


def test_zero_forcing_nulls_the_other_users() -> None:
    inp = instance(4, 2, M=4, J=1)
    d = mc.zf_design(inp)
    assert d.feasible and d.stats["nulls_eavesdroppers"]  # M = 4 >= K + E = 3
    cross = np.abs(inp.h_u.conj() @ d.b.T)
    scale = np.linalg.norm(inp.h_u, axis=1)[:, None] * np.linalg.norm(d.b, axis=1)[None]
    off = ~np.eye(2, dtype=bool)
    assert np.all(cross[off] <= 1e-9 * np.maximum(scale[off], 1e-300))
    assert np.all(np.abs(inp.h_e.conj() @ d.b.T) <= 1e-9 * np.max(scale))
    np.testing.assert_allclose(d.secrecy, direct_secrecy(inp, d.b, d.A_s), rtol=1e-10,
                               atol=1e-12)
    assert not mc.zf_directions(instance(4, 3, M=4, J=2))[1]  # K + E = 5 > M


def test_water_filling_by_hand() -> None:
    """1/g = (1, 4), P = 2: mu = 3 with user 1 alone; 1/g = (1, 2), P = 3: mu = 3, both."""
    np.testing.assert_allclose(mc.water_filling(np.array([1.0, 0.25]), 2.0), [2.0, 0.0])
    np.testing.assert_allclose(mc.water_filling(np.array([1.0, 0.5]), 3.0), [2.0, 1.0])


def test_per_user_mrt_at_k1_is_the_mrt_baseline() -> None:
    b0, A0, ok0 = closed_forms.mrt_design(SC, RHO)
    for n in range(SC.slots):
        d = mc.mrt_design(mu.slot_inputs(GEO, n, SC.p_max_w))
        np.testing.assert_allclose(d.b[0], b0[n], atol=1e-13)
        np.testing.assert_allclose(d.A_s, A0[n], atol=1e-13)
        assert d.feasible == ok0[n]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_sum_objective_beats_mrt(seed: int) -> None:
    inp = instance(seed, 2, 4, 1)
    m, d = mc.mrt_design(inp), ms.sdr_design(inp, mu.MultiuserOptions(candidates=4))
    assert d.feasible and m.feasible
    assert d.value >= m.value - 1e-6
    b_eq = np.sqrt(inp.p_max_w / 2) * inp.h_u / np.linalg.norm(inp.h_u, axis=1)[:, None]
    assert np.allclose(np.abs(m.b), np.abs(b_eq) * np.abs(m.b[0, 0] / b_eq[0, 0]))
