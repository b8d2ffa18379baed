"""The steering subspace (`nlp_isac.model.subspace`) and the joint NLP over it."""

from __future__ import annotations

import dataclasses
import functools
import math

import designs
import numpy as np
import pytest

from nlp_isac import symbolic
from nlp_isac.core.options import JOINT_PARAMETERIZATIONS, JointOptions
from nlp_isac.core.result import Result
from nlp_isac.core.scenario import Scenario, random_scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.methods import joint as jn
from nlp_isac.methods.api import solve
from nlp_isac.model import kernels
from nlp_isac.model import secrecy as model
from nlp_isac.model import subspace as sub
from nlp_isac.model.verify import verify

SLOTS = 8


def explicit_gram(kappa: np.ndarray, M: int) -> np.ndarray:
    phi = np.exp(1j * np.pi * np.arange(M)[None, :, None] * kappa[:, None, :])
    return np.conj(np.swapaxes(phi, 1, 2)) @ phi


def random_coordinates(rng: np.random.Generator, N: int, r: int = 3
                       ) -> tuple[np.ndarray, np.ndarray]:
    c = rng.normal(size=(N, r)) + 1j * rng.normal(size=(N, r))
    L = np.tril(rng.normal(size=(N, r, r)) + 1j * rng.normal(size=(N, r, r)))
    return 0.3 * c, 0.3 * L


def assert_forms_match(out: dict, sc: Scenario, rho: np.ndarray, b: np.ndarray,
                       A: np.ndarray) -> None:
    """CasADi slot outputs ``out`` equal numpy's rates and margins of the M-dim design."""
    r_u, r_e = model.rates(sc, rho, b, A)
    mg = model.margins(sc, rho, b, A)
    np.testing.assert_allclose(out["rate_u"], r_u, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(out["rate_e"], r_e, rtol=1e-10, atol=1e-12)
    for name in ("target", "eavesdropper", "power"):
        want = np.atleast_2d(getattr(mg, name))[0]
        np.testing.assert_allclose(out[f"{name}_margin"], want, rtol=1e-9,
                                   atol=1e-10 * (1 + np.abs(want).max()))


def mirror_scenario(**kw: object) -> Scenario:
    """User and eavesdropper mirror images about the straight flight line x = 300 m: their
    steering vectors coincide at every slot of the straight trajectory."""
    return Scenario(slots=SLOTS, user_m=(250.0, 520.0), eavesdropper_m=(350.0, 520.0), **kw)


@functools.cache
def ao_design(M: int, scheme: str = "proposed") -> tuple[Scenario, Result]:
    sc = Scenario(slots=SLOTS, antennas=M)
    return sc, solve(sc, scheme, "ao")


# --------------------------------------------------------------------------- the kernel
def test_closed_form_gram_matches_the_explicit_one_for_every_M() -> None:
    rng = np.random.default_rng(3)
    kappa = rng.uniform(0.05, 1.0, size=(12, 3))
    kappa[0, 1] = kappa[0, 0]                 # coinciding nodes
    kappa[1, 2] = kappa[1, 0] + 1e-9          # nearly coinciding
    kappa[2] = [1.0, 1.0, 0.999]              # right above two nodes
    kappa[3, 1] = kappa[3, 0] + 0.3 / 64      # |M delta / 2| near the Taylor switch
    for M in range(1, 65):
        G = sub.gram(kappa, M)
        np.testing.assert_allclose(G, explicit_gram(kappa, M), rtol=0, atol=1e-13 * M)
        np.testing.assert_array_equal(np.diagonal(G, axis1=1, axis2=2), M)


def test_sinc_is_continuous_across_the_taylor_switch() -> None:
    y = kernels.SINC_TAYLOR_RADIUS * np.array([1 - 1e-12, 1 + 1e-12, 0.5, 1e-8, 0.0, -0.7, 3.0])
    np.testing.assert_allclose(kernels.sinc(y), np.sinc(y / np.pi), rtol=1e-15, atol=0)


def test_coordinate_map_whitens_and_drops_coinciding_directions() -> None:
    rng = np.random.default_rng(4)
    kappa = rng.uniform(0.2, 1.0, size=(3, 3))
    kappa[1, 2] = kappa[1, 0]
    for M, ranks in ((1, [1, 1, 1]), (2, [2, 2, 2]), (8, [3, 2, 3])):
        G = sub.gram(kappa, M)
        T, rank = sub.coordinate_map(G)
        np.testing.assert_array_equal(rank, ranks)
        for n in range(3):
            r = rank[n]
            H = np.conj(T[n].T) @ G[n] @ T[n]
            np.testing.assert_allclose(H[:r, :r], np.eye(r), atol=1e-9)
            np.testing.assert_array_equal(T[n][:, r:], 0.0)


# --------------------------------------------------------------------------- the model
@pytest.mark.parametrize("M", [1, 2, 5, 64])
def test_subspace_model_gives_the_rates_and_beampatterns_of_the_full_arrays(M: int) -> None:
    """CasADi's Gram-matrix evaluation equals numpy's on the reconstructed M-dim design."""
    rng = np.random.default_rng(M)
    sc = Scenario(slots=6, antennas=M, p_max_w=1.3, eavesdropper_m=(350.0, 520.0))
    rho = model.straight_trajectory(sc) + rng.normal(scale=30.0, size=(6, 2))
    rho[2] = [300.0, 500.0]                   # equidistant from user and eavesdropper
    T, rank = sub.trajectory_map(sc, rho)
    c, L = random_coordinates(rng, 6)
    used = np.arange(3)[None, :] < rank[:, None]            # dropped coordinates are 0 in the NLP
    c, L = c * used, L * (used[:, :, None] & used[:, None, :])
    rho = rho + rng.normal(scale=2.0, size=(6, 2))           # moved: Phi(rho) T not orthonormal
    rho[2] = [300.0, 500.0]
    b, A = sub.from_coordinates(sub.orthonormalized(sub.steering_matrix(sc, rho) @ T), c, L)
    f = symbolic.subspace_trajectory_functions(6)
    ins = symbolic.trajectory_inputs(rho, c, L)
    _, _, _, T_re, T_im = symbolic.trajectory_inputs(rho, c, T)
    out = dict(zip(symbolic.SLOT_OUTPUTS, (np.asarray(v).ravel() for v in f(
        *ins, T_re, T_im, symbolic.scenario_parameters(sc), M)), strict=True))
    assert_forms_match(out, sc, rho, b, A)


def test_projection_keeps_every_form_and_does_not_raise_the_power(random_psd) -> None:
    rng = np.random.default_rng(5)
    sc = Scenario(slots=5, antennas=9)
    rho = model.straight_trajectory(sc) + rng.normal(scale=20.0, size=(5, 2))
    b = rng.normal(size=(5, 9)) + 1j * rng.normal(size=(5, 9))
    A = random_psd(rng, (5,), 9)
    T, rank = sub.trajectory_map(sc, rho)
    assert np.all(rank == 3)
    B = sub.steering_matrix(sc, rho) @ T
    c, S = sub.to_coordinates(B, b, A)
    b2, A2 = sub.from_coordinates(B, c, jn.triangular_factor(S))
    lk = designs.links(sc, rho)
    for phi in (lk.phi_u, lk.phi_t, lk.phi_e):
        np.testing.assert_allclose(model.beampattern(phi, b2, A2), model.beampattern(phi, b, A),
                                   rtol=1e-10)
    np.testing.assert_allclose(model.rates(sc, rho, b2, A2), model.rates(sc, rho, b, A),
                               rtol=1e-10)
    assert np.all(model.power_w(b2, A2) <= model.power_w(b, A) + 1e-12)
    assert np.all(model.power_w(b2, A2) < 0.9 * model.power_w(b, A))   # M = 9 >> 3


def test_one_subspace_solver_serves_every_array_size() -> None:
    a = jn.joint_solver(4, SLOTS, caps=True, parameterization="subspace")
    b = jn.joint_solver(64, SLOTS, caps=True, parameterization="subspace")
    assert a is b and a.layout.M == 3
    assert a.layout.x.size == 2 * (SLOTS - 2) + 15 * SLOTS
    with pytest.raises(ValueError, match="parameterization"):
        jn.joint_solver(4, SLOTS, caps=True, parameterization="fancy")


# --------------------------------------------------------------------------- solving
@pytest.mark.parametrize("M", [4, 6])
def test_subspace_and_full_optima_agree_from_the_same_start(M: int) -> None:
    sc, ao = ao_design(M)
    out = {p: jn.solve_joint_nlp(sc, ao.trajectory_m, ao.b, ao.A_s, spec=SCHEMES["proposed"],
                                 options=JointOptions(parameterization=p))
           for p in JOINT_PARAMETERIZATIONS}
    for p, o in out.items():
        assert o.verified and o.from_ipopt and o.return_status == "Solve_Succeeded", p
        assert o.parameterization == p
    assert out["subspace"].objective == pytest.approx(out["full"].objective, abs=1e-6)
    assert out["subspace"].objective >= ao.objective
    np.testing.assert_allclose(out["subspace"].trajectory_m, out["full"].trajectory_m, atol=1e-2)
    # not lower: the sensing power that only the l_ii >= 0 barrier kept open goes back to the
    # beam (`barrier_residue_removed`); without that both bases stayed 1.1e-8 (M = 4) and
    # 1.2e-8 (M = 6) below the full form
    for p in ("subspace", "tangent"):
        assert out[p].objective >= out["full"].objective - 1e-9, p


def test_barrier_residue_goes_back_to_the_beam() -> None:
    """A small covariance along the user's steering vector only interferes: it is removed and
    its power given to the beam, slot by slot; a covariance the target floor needs is kept."""
    sc, ao = ao_design(4)
    rho, b = ao.trajectory_m, ao.beam
    # ao's covariance without its own interior-point leftovers: the top direction where it
    # carries power, none elsewhere
    lam, U = np.linalg.eigh(ao.A_s)
    top = np.where(lam[:, -1] > 1e-3 * sc.p_max_w, lam[:, -1], 0.0)
    A = top[:, None, None] * U[:, :, -1, None] * np.conj(U[:, None, :, -1])
    assert verify(sc, rho, b, A).ok and np.any(top > 0.0) and np.any(top == 0.0)
    phi = designs.links(sc, rho)
    # the residue: along the user's steering vector, orthogonal to A's range
    u = phi.phi_u - np.sum(np.conj(U[:, :, -1]) * phi.phi_u, axis=1, keepdims=True) * \
        U[:, :, -1] * (top > 0.0)[:, None]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    eps = 1e-7 * sc.p_max_w
    V = np.stack([np.sqrt(top)[:, None] * U[:, :, -1], np.sqrt(eps) * u], axis=2)  # (N, M, 2)
    A_res = V @ np.conj(np.swapaxes(V, 1, 2))
    b_res = b * np.sqrt(1.0 - eps / np.sum(np.abs(b) ** 2, axis=1))[:, None]
    b2, A2 = jn.barrier_residue_removed(sc, rho, b_res, V, caps=True)
    before = model.secrecy_rate(sc, rho, b_res, A_res)
    after = model.secrecy_rate(sc, rho, b2, A2)
    assert np.all(after > before)
    # per slot the residue goes; the top direction stays, or goes too where the slot keeps
    # its margins without it (the AO's sensing power there is more than the floor needs)
    kept = np.all(np.abs(A2 - A) <= 1e-12 * sc.p_max_w, axis=(1, 2))
    gone = np.all(A2 == 0.0, axis=(1, 2))
    assert np.all(kept | gone) and np.any(kept & (top > 0.0))
    assert np.all(model.margins(sc, rho, b2, A2).target[:, gone] >= 0.0)
    np.testing.assert_allclose(model.power_w(b2, A2), model.power_w(b_res, A_res), rtol=1e-12)
    assert verify(sc, rho, b2, A2).ok
    # the same residue along the target, with the floor raised to what it gives: removing it
    # would break (13c), so (b, A_s) stay as they are
    tgt = phi.phi_t / np.linalg.norm(phi.phi_t, axis=1, keepdims=True)
    V[:, :, 1] = np.sqrt(eps) * tgt
    A_t = V @ np.conj(np.swapaxes(V, 1, 2))
    zeta = model.beampattern(phi.phi_t, b_res, A_t)
    tight = sc.replace(gamma_t=float(np.min(zeta / phi.d_t ** 2)))
    b3, A3 = jn.barrier_residue_removed(tight, rho, b_res, V, caps=True)
    worst = int(np.argmin(zeta / phi.d_t ** 2))
    np.testing.assert_array_equal(A3[worst], A_t[worst])
    np.testing.assert_array_equal(b3[worst], b_res[worst])
    assert np.all(model.margins(tight, rho, b3, A3).target >= 0.0)


@pytest.mark.parametrize("M", [1, 2])
def test_span_smaller_than_three(M: int) -> None:
    """M = 1, 2: the basis has M directions everywhere; the subspace NLP is exact (it matches
    the full one) and its result verifies."""
    sc = Scenario(slots=SLOTS, antennas=M)
    sc = sc.replace(gamma_t=0.25 * sc.gamma_t)     # one antenna cannot meet the paper's floor
    r = solve(sc, "proposed", "joint_nlp", options={"joint": {"parameterization": "subspace"}})
    assert r.verified and r.stats["parameterization"] == "subspace"
    assert r.stats["basis_rank_min"] == M and r.A_s.shape == (SLOTS, M, M)
    full = solve(sc, "proposed", "joint_nlp", options={"joint": {"parameterization": "full"}})
    assert full.verified and full.stats["parameterization"] == "full"
    assert r.objective == pytest.approx(full.objective, abs=1e-6)


@pytest.mark.parametrize("scheme", ["proposed", "straight_flight"])
def test_equidistant_nodes_no_nan_and_verified(scheme: str) -> None:
    sc = mirror_scenario(antennas=6)
    rho = model.straight_trajectory(sc)
    lk = designs.links(sc, rho)
    np.testing.assert_allclose(lk.phi_u, lk.phi_e, atol=1e-15)        # coinciding exactly
    assert np.all(sub.trajectory_map(sc, rho)[1] == 2)
    spec = SCHEMES[scheme]
    r0, b0, A0 = jn.cold_start(sc, spec=spec)
    out = jn.solve_joint_nlp(sc, r0, b0, A0, spec=spec,
                             options=JointOptions(warm=False))
    assert np.all(np.isfinite(out.b)) and np.all(np.isfinite(out.A_s))
    assert np.isfinite(out.nlp_objective)
    assert out.verified and out.from_ipopt, out.message
    v = verify(sc, out.trajectory_m, out.b, out.A_s, caps=spec.sensing_security)
    assert v.ok and v.objective == out.objective
    if scheme == "proposed":
        # the UAV leaves the mirror line, where no secrecy is possible; the basis follows
        assert out.objective > 0.5 and out.solves == 2
        assert np.any(out.basis_rank[1:-1] == 3) and np.all(out.basis_rank[[0, -1]] == 2)
    else:
        assert out.objective == 0.0 and out.solves == 1


def test_auto_parameterization() -> None:
    """auto: the subspace where it is smaller than the array (K < M), the full form where the
    K steering vectors span C^M (the paper's K = 3 at M <= 3; two targets and two disks of 8
    samples, K = 19, at M <= 19)."""
    assert [jn.resolve_parameterization("auto", M) for M in (1, 2, 3, 4, 64)] == [
        "full", "full", "full", "subspace", "subspace"]
    assert jn.resolve_parameterization("auto", 19, 19) == "full"
    assert jn.resolve_parameterization("auto", 20, 19) == "subspace"
    assert jn.resolve_parameterization("subspace", 2) == "subspace"
    assert jn.resolve_parameterization("full", 64) == "full"
    with pytest.raises(ValueError, match="parameterization"):
        jn.resolve_parameterization("fancy", 8)


def test_warm_start_from_each_source_verifies() -> None:
    sc, ao = ao_design(5)
    sdr = solve(sc, "proposed", "joint_nlp")                       # from the SDR beamforming
    from_ao = solve(sc, "proposed", "joint_nlp_from_ao", warm_start=ao)   # from the AO
    full = solve(sc, "proposed", "joint_nlp", options={"joint": {"parameterization": "full"}})
    again = solve(sc, "proposed", "joint_nlp", warm_start=full)     # from any verified Result
    for r in (sdr, from_ao, again):
        assert r.verified and r.stats["parameterization"] == "subspace"
        assert r.b.shape == (SLOTS, 1, 5) and r.A_s.shape == (SLOTS, 5, 5)
        assert verify(sc, r.trajectory_m, r.b, r.A_s, caps=True).ok
    assert from_ao.objective >= ao.objective
    assert again.objective >= full.objective - 1e-9
    assert from_ao.stats["ao_reused"]


@pytest.mark.parametrize("M", [2, 5, 64])
def test_hybrid_basis_gives_the_rates_and_beampatterns_of_the_full_arrays(M: int) -> None:
    """Part of the basis fixed in C^M at rho_ref (B = Phi(rho) T + Phi(rho_ref) T_f): the
    closed-form forms equal numpy's on the reconstructed M-dim design at another rho."""
    rng = np.random.default_rng(10 + M)
    sc = Scenario(slots=6, antennas=M, p_max_w=1.3, eavesdropper_m=(350.0, 520.0))
    ref = model.straight_trajectory(sc) + rng.normal(scale=30.0, size=(6, 2))
    ref[2] = [300.0, 500.0]                   # equidistant from user and eavesdropper
    rho = ref + rng.normal(scale=3.0, size=(6, 2))
    T, _ = sub.trajectory_map(sc, ref)
    frozen = jn.factors.fixed_directions(T, 0.3)
    frozen[4, 0] = True                      # a fixed strong direction, too
    T_move, T_fix = jn.factors.split_map(T, frozen)
    assert np.any(frozen) and not np.all(frozen)
    c, L = random_coordinates(rng, 6)
    B = sub.steering_matrix(sc, rho) @ T_move + sub.steering_matrix(sc, ref) @ T_fix
    b, A = sub.from_coordinates(sub.orthonormalized(B), c, L)
    f = symbolic.hybrid_subspace_trajectory_functions(6)
    ins = symbolic.trajectory_inputs(rho, c, L)
    _, _, _, T_re, T_im = symbolic.trajectory_inputs(rho, c, T_move)
    _, _, _, F_re, F_im = symbolic.trajectory_inputs(rho, c, T_fix)
    kappa = sub.steering_cosines(sc, ref).T
    out = dict(zip(symbolic.SLOT_OUTPUTS, (np.asarray(v).ravel() for v in f(
        *ins, T_re, T_im, symbolic.scenario_parameters(sc), M, F_re, F_im, kappa)), strict=True))
    assert_forms_match(out, sc, rho, b, A)


def test_fixed_directions_are_the_nearly_coinciding_ones() -> None:
    """User and target nearly equidistant at one slot: that slot's weak direction is fixed."""
    sc = Scenario(slots=5, antennas=16)
    rho = model.straight_trajectory(sc)
    rho[2] = [400.0, 500.3]     # user (250, 520) and target (250, 480): almost the same distance
    T, rank = sub.trajectory_map(sc, rho)
    assert rank[2] == 3
    frozen = jn.factors.fixed_directions(T, 0.05)
    assert frozen[2].tolist() == [False, False, True]
    lam = 1.0 / np.sum(np.abs(T) ** 2, axis=1)
    assert np.all(lam[frozen] < 0.05 * lam.max(axis=1, keepdims=True).repeat(3, 1)[frozen])
    assert not np.any(jn.factors.fixed_directions(T, 0.0))


@functools.cache
def _paper_ao(M: int) -> Result:
    return solve(Scenario(antennas=M, slots=24), "proposed", "ao")


def test_fixed_weak_directions_reach_the_same_point() -> None:
    """Paper scenario, M = 8, from the ao design: holding the weak directions fixed and
    re-basing reaches the moving basis's value (1e-6), which improves on ao."""
    sc = Scenario(antennas=8, slots=24)
    ao = _paper_ao(8)
    base = {"parameterization": "subspace"}
    moving = jn.solve_joint_nlp(sc, ao.trajectory_m, ao.b, ao.A_s, spec=SCHEMES["proposed"],
                                options=JointOptions(**base))
    hybrid = jn.solve_joint_nlp(sc, ao.trajectory_m, ao.b, ao.A_s, spec=SCHEMES["proposed"],
                                options=JointOptions(**base, fixed_rtol=0.05, basis_updates=10))
    assert moving.verified and hybrid.verified and hybrid.from_ipopt
    assert verify(sc, hybrid.trajectory_m, hybrid.b, hybrid.A_s, caps=True).ok
    assert hybrid.status == moving.status == "converged"
    assert hybrid.objective == pytest.approx(moving.objective, abs=1e-6)
    assert hybrid.objective > ao.objective + 1e-3


def test_moving_basis_converges_at_m32() -> None:
    """Paper scenario, M = 32, from the ao design: the subspace NLP converges in few IPOPT
    iterations to the tangent form's point (an independent decision space). Before the basis
    was orthonormal at the moving trajectory, with l_ii >= 0 and one phase per slot fixed
    (`nlp_isac.model.subspace.orthonormalized`, `joint.warm.diagonal_bounds`,
    `joint.factors.phase_fixed`), it
    stopped at the 500-iteration limit (9.1566 against 9.1590), with 159 and 224 iterations
    without either of the last two."""
    sc = Scenario(antennas=32, slots=24)
    ao = _paper_ao(32)
    moving = jn.solve_joint_nlp(sc, ao.trajectory_m, ao.b, ao.A_s, spec=SCHEMES["proposed"],
                                options=JointOptions(parameterization="subspace"))
    tangent = jn.solve_joint_nlp(sc, ao.trajectory_m, ao.b, ao.A_s, spec=SCHEMES["proposed"],
                                 options=JointOptions(parameterization="tangent", basis_updates=10))
    assert moving.verified and moving.from_ipopt and moving.status == "converged"
    assert tangent.verified and tangent.status == "converged"
    assert moving.iterations <= 60, moving.message
    assert moving.objective == pytest.approx(tangent.objective, abs=1e-6)
    assert moving.objective > ao.objective + 1e-2
    np.testing.assert_allclose(moving.trajectory_m, tangent.trajectory_m, atol=1e-2)


def test_moving_basis_converges_on_a_random_scenario() -> None:
    """Run 1 of seed 0 of the sweep's generator at M = 8, from its ao design: the subspace NLP
    converges to the tangent form's point. Before the fixes of
    `test_moving_basis_converges_at_m32` it stopped at the iteration limit on an unverified
    point and returned the ao design (6.0879 against 6.1800)."""
    sc = random_scenario(0, 1).replace(antennas=8, slots=24)
    ao = solve(sc, "proposed", "ao")
    moving = jn.solve_joint_nlp(sc, ao.trajectory_m, ao.b, ao.A_s, spec=SCHEMES["proposed"],
                                options=JointOptions(parameterization="subspace"))
    tangent = jn.solve_joint_nlp(sc, ao.trajectory_m, ao.b, ao.A_s, spec=SCHEMES["proposed"],
                                 options=JointOptions(parameterization="tangent", basis_updates=10))
    assert moving.verified and moving.from_ipopt and moving.status == "converged"
    assert moving.iterations <= 60, moving.message
    assert tangent.verified and moving.objective == pytest.approx(tangent.objective, abs=1e-6)
    assert moving.objective > ao.objective + 1e-2


def test_orthonormalized_keeps_the_span_and_survives_a_coincidence() -> None:
    """Q = B R^{-1} (R upper triangular): orthonormal, Gram-Schmidt of B's columns in order,
    zero columns stay zero; a B whose columns coincide (the UAV moved onto an equidistance)
    gives a finite basis instead of a Cholesky error."""
    rng = np.random.default_rng(3)
    B = rng.normal(size=(4, 7, 3)) + 1j * rng.normal(size=(4, 7, 3))
    B[1, :, 2] = 0.0
    Q = sub.orthonormalized(B)
    QhQ = np.conj(np.swapaxes(Q, 1, 2)) @ Q
    np.testing.assert_allclose(QhQ[[0, 2, 3]], np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(QhQ[1, :2, :2], np.eye(2), atol=1e-12)
    np.testing.assert_array_equal(Q[1, :, 2], 0.0)
    C = np.linalg.lstsq(B[0], Q[0], rcond=None)[0]                   # Q = B C
    np.testing.assert_allclose(B[0] @ C, Q[0], atol=1e-12)
    np.testing.assert_allclose(np.tril(C, -1), 0.0, atol=1e-12)      # upper triangular
    Bc = B.copy()
    Bc[2, :, 1] = Bc[2, :, 0]                                         # coinciding columns
    assert np.all(np.isfinite(sub.orthonormalized(Bc)))


def _bisector_projection(sc: Scenario, rho: np.ndarray) -> tuple[np.ndarray, int, float]:
    """``rho`` with its slot nearest to the target-eavesdropper bisector moved onto it (the
    nearest point of the perpendicular bisector of their ground points: equal distances at
    any altitude); returns (trajectory, slot, metres moved)."""
    t, e = np.asarray(sc.target_m, float), np.asarray(sc.eavesdropper_m, float)
    u = (t - e) / np.linalg.norm(t - e)
    off = (rho - 0.5 * (t + e)) @ u                       # signed distance to the bisector
    n = int(np.argmin(np.abs(off[1:-1]))) + 1
    out = rho.copy()
    out[n] -= off[n] * u
    return out, n, float(abs(off[n]))


class _FirstAnswerOnTheBisector:
    """IPOPT whose first answer is what the IPOPT of casadi 3.6 returned on the instance
    below: its slot nearest to the target-eavesdropper bisector exactly on it, its design
    over the power budget by a few 1e-6 there (3.7e-6 measured; here that slot's coordinates
    are scaled by sqrt(1 + `POWER_EXCESS`)). Every later call is IPOPT's own."""

    POWER_EXCESS = 4e-6

    def __init__(self, js: jn.JointSolver, sc: Scenario, rho_ref: np.ndarray) -> None:
        self.js, self.sc, self.rho_ref = js, sc, rho_ref
        self.calls = 0
        self.moved_m = float("nan")
        self.slot = -1

    def __call__(self, **kwargs):
        sol = self.js.solver(**kwargs)
        self.calls += 1
        if self.calls == 1:
            lay, V, N = self.js.layout, self.sc.v_step_m, self.sc.slots
            x = np.asarray(sol["x"], float).ravel().copy()
            rho = self.rho_ref.copy()
            rho[1:-1] += x[lay.x["z"]].reshape(-1, 2) * V
            on, n, self.moved_m = _bisector_projection(self.sc, rho)
            self.slot = n
            x[lay.x["z"]] = ((on - self.rho_ref)[1:-1] / V).ravel()
            for sl in (lay.x[k] for k in ("u_re", "u_im", "l_diag", "l_re", "l_im")):
                k = (sl.stop - sl.start) // N                  # entries per slot
                x[sl.start + n * k:sl.start + (n + 1) * k] *= math.sqrt(1 + self.POWER_EXCESS)
            sol = {**sol, "x": x}
        return sol

    def stats(self) -> dict:
        return self.js.solver.stats()


def test_a_point_on_a_coincidence_is_rebuilt_not_dropped(monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    """A random M = 6 scenario (target and eavesdropper at nearly the same height angle from
    the middle of the flight): from the ao design IPOPT's subspace point puts slot 19 on (the
    IPOPT of casadi 3.6) or within 1e-6 m of (casadi 3.8) the target-eavesdropper bisector.
    On it the moving basis degenerates and the reconstructed design misses the power budget
    (by 3.7e-6, relative, with casadi 3.6). Before, that point was dropped and the ao design
    returned (4.3707 against the full form's 4.3834); now the NLP is re-solved from it with
    the basis built there (reduced at slot 19) and reaches the full form's value. casadi 3.8's
    answer, 1.6e-6 m off the bisector, verifies (and does so moved onto it), so the first
    answer is made casadi 3.6's here (`_FirstAnswerOnTheBisector`): the rebuild is tested
    whatever an IPOPT release does next to the bisector."""
    sc = Scenario(antennas=6, slots=24, start_m=(300.0, 400.0), end_m=(300.0, 600.0),
                  user_m=(251.87383147644425, 538.2411470314419),
                  target_m=(311.8149075813136, 505.669309692075),
                  eavesdropper_m=(269.0877368816405, 599.712009093851))
    ao = solve(sc, "proposed", "ao")
    full = jn.solve_joint_nlp(sc, ao.trajectory_m, ao.b, ao.A_s, spec=SCHEMES["proposed"],
                              options=JointOptions(parameterization="full"))
    # the optimum lies next to the bisector: the forced answer is a point IPOPT nearly returns
    _, n, off = _bisector_projection(sc, full.trajectory_m)
    assert off < 1e-3 * sc.v_step_m
    build = jn.joint_solver
    fake: list[_FirstAnswerOnTheBisector] = []

    def forced(*args, **kwargs) -> jn.JointSolver:
        js = build(*args, **kwargs)
        if kwargs.get("parameterization") != "subspace":
            return js
        if not fake:
            fake.append(_FirstAnswerOnTheBisector(js, sc, ao.trajectory_m))
        return dataclasses.replace(js, solver=fake[0])

    monkeypatch.setattr(jn.build, "joint_solver", forced)
    out = jn.solve_joint_nlp(sc, ao.trajectory_m, ao.b, ao.A_s, spec=SCHEMES["proposed"],
                             options=JointOptions(parameterization="subspace"))
    assert fake and fake[0].calls == 2 and fake[0].slot == n
    assert fake[0].moved_m < 1e-3 * sc.v_step_m           # a point next to IPOPT's own
    # the forced answer, on the bisector with the basis reduced there, fails the power check:
    # the NLP is solved again from it with the basis built there
    assert out.solves == 2 and "coincidence" in out.message, out.message
    assert out.basis_rank.min() == 2 and out.basis_rank[n] == 2   # rebuilt: reduced at n
    assert out.verified and out.from_ipopt
    assert full.verified and out.objective == pytest.approx(full.objective, abs=1e-6)
    assert out.objective > ao.objective + 1e-2
    assert verify(sc, out.trajectory_m, out.b, out.A_s, caps=True).ok


def test_a_near_coincidence_keeps_its_direction() -> None:
    """A random M = 4 scenario whose optimum puts slot 6 next to an equidistance: with the
    basis floor at 1e-8 the direction there was dropped on the re-based solve and the value
    stayed 1.1e-6 below the full form's at the same point; at `BASIS_RTOL` = 1e-10 it is kept
    and the two agree."""
    sc = Scenario(antennas=4, slots=24, start_m=(300.0, 400.0), end_m=(300.0, 600.0),
                  user_m=(286.57144645238674, 490.1565681379741),
                  target_m=(327.2743546537997, 517.3388141246637),
                  eavesdropper_m=(282.894383315489, 459.93774161288786))
    ao = solve(sc, "proposed", "ao")
    out = {p: jn.solve_joint_nlp(sc, ao.trajectory_m, ao.b, ao.A_s, spec=SCHEMES["proposed"],
                                 options=JointOptions(parameterization=p))
           for p in ("subspace", "full")}
    assert all(o.verified and o.from_ipopt for o in out.values())
    np.testing.assert_allclose(out["subspace"].trajectory_m, out["full"].trajectory_m,
                               atol=1e-3 * sc.v_step_m)
    assert out["subspace"].objective == pytest.approx(out["full"].objective, abs=2e-7)
