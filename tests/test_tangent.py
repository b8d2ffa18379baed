"""The fixed tangent basis of the joint NLP (``parameterization="tangent"``,
`nlp_isac.model.subspace.tangent_map`, `nlp_isac.symbolic.basis.tangent_trajectory_functions`)."""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np
import pytest
from test_subspace import assert_forms_match, mirror_scenario

from nlp_isac import symbolic
from nlp_isac.core.options import JointOptions
from nlp_isac.core.result import Result
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.methods import joint as jn
from nlp_isac.methods.api import solve
from nlp_isac.model import secrecy
from nlp_isac.model import subspace as sub
from nlp_isac.model.verify import verify
from nlp_isac.symbolic import basis

SLOTS = 8


def _kernels(delta: np.ndarray, M: int) -> tuple[np.ndarray, np.ndarray]:
    m = np.arange(M)[:, None]
    e = np.exp(1j * m * delta[None, :])
    return e.sum(axis=0), (1j * m * e).sum(axis=0)


def test_kernel_derivative_matches_the_explicit_sum_for_every_M() -> None:
    """D(delta) = sum_m exp(j m delta) and D'(delta) = sum_m j m exp(j m delta) in closed
    form, at 0, near the Taylor switch of both sincs and far from it."""
    f = basis._kernel_with_derivative()
    for M in range(1, 65):
        delta = np.array([0.0, 1e-9, -3e-7, 0.2 / M, 0.1999 / M, 0.2001 / M, 0.19, 0.21, -1.3,
                          2.9, -3.1])
        want_d, want_dd = _kernels(delta, M)
        got = [np.asarray(v).ravel() for v in f(ca.DM(delta).T, M)]
        np.testing.assert_allclose(got[0] + 1j * got[1], want_d, rtol=0, atol=1e-12 * M)
        np.testing.assert_allclose(got[2] + 1j * got[3], want_dd, rtol=0, atol=1e-11 * M**2)


@pytest.mark.parametrize("M", [1, 2, 3, 5, 8, 64])
def test_tangent_basis_is_orthonormal_and_contains_the_steering_vectors(M: int) -> None:
    rng = np.random.default_rng(20 + M)
    sc = Scenario(slots=6, antennas=M, eavesdropper_m=(350.0, 520.0))
    rho = secrecy.straight_trajectory(sc) + rng.normal(scale=30.0, size=(6, 2))
    rho[2] = [300.0, 500.0]                   # equidistant from user and eavesdropper
    T, rank = sub.tangent_map(sc, rho)
    Q = sub.tangent_basis(sc, rho, T)
    assert T.shape == (6, 6, 6) and Q.shape == (6, M, 6)
    assert np.all(rank <= min(6, M)) and np.all(rank >= min(2, M))
    assert np.all(rank[[0, 1, 3, 4, 5]] >= min(3, M))       # the steering vectors at least
    if M <= 3:                                # the steering vectors alone span C^M
        assert np.all(rank[[0, 1, 3, 4, 5]] == M)
    for n in range(6):
        r = rank[n]
        np.testing.assert_allclose(np.conj(Q[n].T) @ Q[n], np.diag([1.0] * r + [0.0] * (6 - r)),
                                   atol=1e-9)
    P = Q @ np.conj(np.swapaxes(Q, 1, 2))
    phi = sub.steering_matrix(sc, rho)
    np.testing.assert_allclose(P @ phi, phi, atol=1e-9 * np.sqrt(M))
    if M >= 8:
        # moving away from rho, Phi leaves the span only to second order in kappa (the
        # derivatives are in it): far closer than to the span of the steering vectors alone
        Q0 = sub.orthonormal_basis(phi)
        P0 = Q0 @ np.conj(np.swapaxes(Q0, 1, 2))
        moved = sub.steering_matrix(sc, rho + 4.0 / M * rng.normal(size=(6, 2)))
        res = np.linalg.norm(moved - P @ moved, axis=1).max(axis=1)
        res0 = np.linalg.norm(moved - P0 @ moved, axis=1).max(axis=1)
        assert np.all(res[[0, 1, 3, 4, 5]] < 0.1 * res0[[0, 1, 3, 4, 5]]), (res, res0)


@pytest.mark.parametrize("M", [2, 5, 64])
def test_tangent_model_gives_the_rates_and_beampatterns_of_the_full_arrays(M: int) -> None:
    """The basis fixed at rho_ref, the forms evaluated at another rho through the closed-form
    cross kernels: CasADi equals numpy on the reconstructed M-dim design."""
    rng = np.random.default_rng(30 + M)
    sc = Scenario(slots=6, antennas=M, p_max_w=1.3, eavesdropper_m=(350.0, 520.0))
    ref = secrecy.straight_trajectory(sc) + rng.normal(scale=30.0, size=(6, 2))
    ref[2] = [300.0, 500.0]
    rho = ref + rng.normal(scale=3.0, size=(6, 2))
    T, rank = sub.tangent_map(sc, ref)
    kept = np.arange(6)[None, :] < rank[:, None]    # the NLP fixes the others at 0
    c = 0.3 * (rng.normal(size=(6, 6)) + 1j * rng.normal(size=(6, 6))) * kept
    L = 0.3 * np.tril(rng.normal(size=(6, 3, 3)) + 1j * rng.normal(size=(6, 3, 3)))
    L = L * (kept[:, :3, None] & kept[:, None, :3])
    Q = sub.tangent_basis(sc, ref, T)
    b = np.einsum("nmk,nk->nm", Q, c)
    V = Q[..., :3] @ L
    A = V @ np.conj(np.swapaxes(V, 1, 2))
    f = symbolic.tangent_trajectory_functions(6)
    ins = symbolic.trajectory_inputs(rho, c, np.zeros((6, 6, 6)))[:3] + symbolic.trajectory_inputs(
        rho, c[:, :3], L)[3:]
    _, _, _, T_re, T_im = symbolic.trajectory_inputs(rho, c, T)
    kappa = sub.steering_cosines(sc, ref).T
    out = dict(zip(symbolic.SLOT_OUTPUTS, (np.asarray(v).ravel() for v in f(
        *ins, T_re, T_im, symbolic.scenario_parameters(sc), M, kappa)), strict=True))
    assert_forms_match(out, sc, rho, b, A)


def test_one_tangent_solver_serves_every_array_size() -> None:
    a = jn.joint_solver(4, SLOTS, caps=True, parameterization="tangent")
    b = jn.joint_solver(64, SLOTS, caps=True, parameterization="tangent")
    assert a is b and a.layout.M == 6 and a.layout.R == 3
    assert a.layout.x.size == 2 * (SLOTS - 2) + (12 + 9) * SLOTS


@functools.cache
def _ao(M: int, slots: int = SLOTS) -> tuple[Scenario, Result]:
    sc = Scenario(slots=slots, antennas=M)
    return sc, solve(sc, "proposed", "ao")


@pytest.mark.parametrize("M", [4, 6])
def test_tangent_and_full_optima_agree_from_the_same_start(M: int) -> None:
    sc, ao = _ao(M)
    out = {p: jn.solve_joint_nlp(sc, ao.trajectory_m, ao.b, ao.A_s, spec=SCHEMES["proposed"],
                                 options=JointOptions(parameterization=p))
           for p in ("tangent", "full")}
    for p, o in out.items():
        assert o.verified and o.from_ipopt and o.return_status == "Solve_Succeeded", p
    t = out["tangent"]
    assert t.parameterization == "tangent" and t.b.shape == (SLOTS, M)
    assert t.objective == pytest.approx(out["full"].objective, abs=1e-6)
    np.testing.assert_allclose(t.trajectory_m, out["full"].trajectory_m, atol=1e-2)
    assert verify(sc, t.trajectory_m, t.b, t.A_s, caps=True).ok


@pytest.mark.parametrize("M", [1, 2])
def test_tangent_span_of_small_arrays(M: int) -> None:
    sc = Scenario(slots=SLOTS, antennas=M)
    sc = sc.replace(gamma_t=0.25 * sc.gamma_t)
    t = solve(sc, "proposed", "joint_nlp", options={"joint": {"parameterization": "tangent"}})
    full = solve(sc, "proposed", "joint_nlp", options={"joint": {"parameterization": "full"}})
    assert t.verified and t.stats["parameterization"] == "tangent"
    assert t.stats["basis_rank_min"] == M and t.A_s.shape == (SLOTS, M, M)
    assert t.objective == pytest.approx(full.objective, abs=1e-6)


def test_tangent_equidistant_nodes_no_nan_and_verified() -> None:
    sc = mirror_scenario(antennas=6)
    r0, b0, A0 = jn.cold_start(sc, spec=SCHEMES["proposed"])
    out = jn.solve_joint_nlp(sc, r0, b0, A0, spec=SCHEMES["proposed"],
                             options=JointOptions(warm=False, parameterization="tangent"))
    assert np.all(np.isfinite(out.b)) and np.all(np.isfinite(out.A_s))
    assert out.verified and out.from_ipopt and out.objective > 0.5, out.message
    assert verify(sc, out.trajectory_m, out.b, out.A_s, caps=True).ok


def test_tangent_rebases_to_the_kkt_point_of_the_moving_basis() -> None:
    """Paper scenario, M = 16, from the ao design: the first solve in the basis fixed at the
    ao trajectory stops short of (P1)'s KKT point (the UAV moved); re-based at its point, the
    second solve reaches the moving subspace's value (same point). The tangent bases drop
    directions below 1e-8 of the largest eigenvalue (at the default 1e-10 they keep more
    derivative directions and the first solve ends within 1e-9 of the point)."""
    sc, ao = _ao(16, 24)
    moving = jn.solve_joint_nlp(sc, ao.trajectory_m, ao.b, ao.A_s, spec=SCHEMES["proposed"],
                                options=JointOptions(parameterization="subspace"))
    fixed = {"parameterization": "tangent", "basis_rtol": 1e-8}
    once = jn.solve_joint_nlp(sc, ao.trajectory_m, ao.b, ao.A_s, spec=SCHEMES["proposed"],
                              options=JointOptions(**fixed, basis_updates=0))
    tangent = jn.solve_joint_nlp(sc, ao.trajectory_m, ao.b, ao.A_s, spec=SCHEMES["proposed"],
                                 options=JointOptions(**fixed))
    assert moving.verified and once.verified and tangent.verified
    assert tangent.solves == 2 and once.solves == 1
    assert tangent.objective == pytest.approx(moving.objective, abs=5e-10)
    assert tangent.objective > once.objective + 1e-9
    np.testing.assert_allclose(tangent.trajectory_m, moving.trajectory_m, atol=1e-3)
