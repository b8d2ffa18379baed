"""K-user beamforming at one slot (nlp_isac.steps.multiuser*): the numpy evaluation against
a direct formula, the SDR + SCA path (K = 1 against the single-user step), the K-user Lemma 1,
the randomization, the SCA on the beams, per-user MRT and zero forcing."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nlp_isac.backends import conic
from nlp_isac.core.options import BeamformingOptions
from nlp_isac.core.result import Status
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


def test_real_frame_by_hand_and_for_ula_rows() -> None:
    """M = 2, v = (1, e^{j theta}): J conj(v) = e^{-j theta} v, so v' = e^{-j theta / 2} v is
    conjugate-symmetric and U^H v' = sqrt 2 (cos(theta / 2), -sin(theta / 2)); every row of a
    slot (ULA channels and steering vectors) is real in the frame, up to a phase, and keeps
    its norm; a generic complex vector has no such frame."""
    from nlp_isac.steps import multiuser_step as mst

    theta = 0.7
    U = mst.centro_unitary(2)
    np.testing.assert_allclose(U.conj().T @ U, np.eye(2), atol=1e-15)
    v = np.array([1.0, np.exp(1j * theta)])
    np.testing.assert_allclose(U.conj().T @ (np.exp(-0.5j * theta) * v),
                               np.sqrt(2.0) * np.array([np.cos(theta / 2), -np.sin(theta / 2)]),
                               atol=1e-15)
    Q, Y = mst.real_frame(v[None])
    assert Q.shape == (2, 1) and np.isrealobj(Y)
    assert abs(abs(np.vdot(Q[:, 0], v)) - np.sqrt(2.0)) < 1e-14 and abs(Y[0, 0]) == \
        pytest.approx(np.sqrt(2.0), rel=1e-14)
    for M in (4, 5):                       # even and odd M (the middle column of U)
        inp = instance(11, 3, M, 2)
        rows = np.vstack([inp.h_u, inp.h_e, inp.phi_t, inp.phi_e])
        Q, Y = mst.real_frame(rows)
        np.testing.assert_allclose(Q.conj().T @ Q, np.eye(Q.shape[1]), atol=1e-13)
        proj = rows @ Q.conj()                                 # rows of Q^H v
        # the same vector up to a unit phase: |<Y_i, Q^H v_i>| = |Y_i| |Q^H v_i| = |v_i|
        np.testing.assert_allclose(np.abs(np.sum(Y * proj, axis=1)),
                                   np.sum(np.abs(rows) ** 2, axis=1), rtol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(Y, axis=1), np.linalg.norm(rows, axis=1),
                                   rtol=1e-12)
    rng = np.random.default_rng(0)
    assert mst.real_frame(rng.standard_normal((2, 4)) + 1j * rng.standard_normal((2, 4))) \
        is None


def _real_slot(inp: mu.SlotInputs) -> mu.SlotInputs:
    from nlp_isac.steps import multiuser_step as mst

    Y = mst.real_frame(np.vstack([inp.h_u, inp.h_e, inp.phi_t, inp.phi_e]))[1]
    h_u, h_e, phi_t, phi_e = np.split(Y, np.cumsum([len(inp.h_u), len(inp.h_e),
                                                    len(inp.phi_t)]))
    return dataclasses.replace(inp, h_u=h_u, h_e=h_e, phi_t=phi_t, phi_e=phi_e)


@pytest.mark.parametrize("objective", mu.OBJECTIVES)
@pytest.mark.parametrize("cancels", [False, True])
@pytest.mark.parametrize("J", [0, 2])
def test_the_conic_program_is_the_cvxpy_problem(objective: str, cancels: bool, J: int
                                                ) -> None:
    """`CovarianceProblem.conic_data` solved by Clarabel directly and the cvxpy `problem`
    reach the same optimum (to Clarabel's 1e-8), in the complex embedding and over real
    covariances; and the real frame's subproblem has the complex one's optimum (every
    functional of X is that of Re X)."""
    values = []
    for real in (False, True):
        inp = instance(11, 3, 4, J, cancels_streams=cancels, objective=objective)
        inp = _real_slot(inp) if real else inp
        prob = ms.covariance_problem(*inp.shape, inp.caps, cancels, objective, real)
        prob.load(inp)
        K, M = inp.shape[:2]
        prob.linearize(inp, np.stack([0.05 * np.eye(M, dtype=complex)] * K),
                       0.02 * np.eye(M, dtype=complex))
        prob.margin.value = 1e-7
        assert conic.solve(prob.problem, "clarabel", {}).solved
        q, A, b, cones = prob.conic_data(1e-7)
        status, x, _ = conic.clarabel_batch(q, A, b, cones, {})
        assert status[0] is Status.CONVERGED
        const = float(np.sum(prob.ku.value)) if objective == "sum" else 0.0
        assert -q[0] @ x[0] + const == pytest.approx(prob.problem.value, abs=1e-7)
        assert [size for kind, size in cones if kind == "psd"] == [M if real else 2 * M] * (
            K + 1)
        values.append(prob.problem.value)
    assert values[1] == pytest.approx(values[0], abs=1e-7)


def test_the_k_user_sdps_are_real_and_skip_cvxpy(monkeypatch) -> None:
    """At a slot of ULA vectors every SCA subproblem is handed to Clarabel as a conic
    program (no cvxpy solve) with K + 1 PSD blocks of the span's dimension r, not 2r."""
    from nlp_isac.steps import multiuser_step as mst

    inp = instance(11, 3, 8, 1)
    cones_seen, cvxpy_solves = [], []
    batch, solve = conic.clarabel_batch, conic.solve
    monkeypatch.setattr(conic, "clarabel_batch",
                        lambda q, A, b, cones, o: cones_seen.append(cones)
                        or batch(q, A, b, cones, o))
    monkeypatch.setattr(conic, "solve", lambda *a: cvxpy_solves.append(a) or solve(*a))
    d = mst.subspace_sdr_design(inp, mu.MultiuserOptions(refine=False), None)
    r = d.stats["subspace_dim"]
    assert d.feasible and r == 3 + 1 + 1          # K users, a target, one eavesdropper row
    assert cones_seen and not cvxpy_solves
    assert len(cones_seen) == d.stats["sdr_iterations"]
    for cones in cones_seen:
        assert [size for kind, size in cones if kind == "psd"] == [r] * 4


def test_the_sca_goes_on_while_the_steps_barely_shrink(monkeypatch) -> None:
    """Scripted relaxed values: after 0.5 and 0.6 the steps are 2e-5 q^i, q = 0.95, and
    the tolerance 1e-5 (f < 1: absolute). A step below it (i = 14: 2e-5 0.95^14 = 9.8e-6)
    stops the SCA only once the geometric tail step q / (1 - q) = 19 step is below it too:
    step <= 5.26e-7, i = ln(0.0263) / ln(0.95) -> 71, 2 + 71 + 1 = 74 solves in all (the
    rule of a step alone: 17)."""
    q, tol = 0.95, 1e-5
    values = [0.5, 0.6]
    while len(values) < 200:
        values.append(values[-1] + 2e-5 * q ** (len(values) - 2))
    first_small = next(i for i in range(100) if 2e-5 * q**i <= tol)
    last = next(i for i in range(100) if 2e-5 * q**i <= tol and 2e-5 * q**i * q / (1 - q)
                <= tol)
    assert (first_small, last) == (14, 71)
    assert ms.left_estimate(1e-6, 2e-6) == pytest.approx(1e-6)     # q = 1/2: tail = step
    assert ms.left_estimate(1e-6, 1e-6) == np.inf and ms.left_estimate(1.0, np.inf) == 0.0
    inp = instance(11, 2, 4, 1)
    K, M = inp.shape[:2]
    calls = iter(values)
    zero = (np.zeros((K, M, M), complex), np.zeros((M, M), complex))
    monkeypatch.setattr(ms.CovarianceProblem, "solve", lambda self, solver: (*zero, "as asked"))
    monkeypatch.setattr(ms, "extrapolated", lambda *a: (next(calls), *zero, 1.0))
    _, _, stats = ms.sdr_sca(inp, mu.MultiuserOptions(tolerance=tol, max_iterations=500))
    assert stats["sdr_iterations"] == 2 + last + 1


def test_a_design_is_evaluated_once(monkeypatch) -> None:
    """`design` (and each stretched SCA point) evaluates the slot once: `evaluated` gives
    `user_secrecy` and `feasible` from one `slot_values`, the same numbers as the two."""
    inp = instance(11, 3, 4, 2)
    d = ms.sdr_design(inp, mu.MultiuserOptions(candidates=0, refine=False))
    s, ok = mu.evaluated(inp, d.b, d.A_s)
    assert np.array_equal(s, mu.user_secrecy(inp, d.b, d.A_s))
    assert ok == mu.feasible(inp, d.b, d.A_s) and ok
    assert mu.evaluated(inp, 2.0 * d.b, d.A_s)[1] == mu.feasible(inp, 2.0 * d.b, d.A_s) \
        is False                                                    # 4 times the power
    calls = []
    real = mu.slot_values
    monkeypatch.setattr(mu, "slot_values", lambda *a: calls.append(1) or real(*a))
    again = mu.design(inp, d.b, d.A_s)
    assert len(calls) == 1 and again.value == d.value and again.feasible


def test_a_subproblem_clarabel_gives_up_on_goes_to_scs_through_cvxpy(monkeypatch) -> None:
    """Clarabel's conic programs failing (both its attempts), each SCA subproblem is solved
    by SCS through the cvxpy `problem` (the end of `conic.attempts`), to a design that the
    direct check verifies."""
    inp = instance(11, 2, 4, 1)
    tried = []

    def fails(q, A, b, cones, options):
        tried.append(dict(options))
        return [Status.SOLVER_ERROR] * len(q), np.full((len(q), A.shape[2]), np.nan), 0.0

    monkeypatch.setattr(conic, "clarabel_batch", fails)
    d = ms.sdr_design(inp, mu.MultiuserOptions(candidates=0, refine=False))
    assert d.feasible and d.stats["sdr_solve"] == "with the other conic solver"
    assert direct_margins(inp, d.b, d.A_s) >= -1e-6
    assert len(tried) == 2 * d.stats["sdr_iterations"]          # as asked, regularized more
    assert tried[1]["static_regularization_constant"] == 1e-6
