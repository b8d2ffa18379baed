"""The CasADi model against the numpy model and the paper's trajectory gradient."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from slot_graphs import slot_functions, slot_inputs

from nlp_isac import symbolic
from nlp_isac.core.scenario import Scenario
from nlp_isac.model import secrecy

RTOL = 1e-10
ANTENNAS = (1, 2, 4, 6)
SENSING = ("factor", "covariance")


# --------------------------------------------------------------------------- fixtures
def random_scenario(rng: np.random.Generator, M: int, N: int = 24) -> Scenario:
    """Nodes uniform in [200,400] x [400,600] m, random radio parameters."""
    def node() -> tuple[float, float]:
        return (float(rng.uniform(200, 400)), float(rng.uniform(400, 600)))

    return Scenario(
        user_m=node(), target_m=node(), eavesdropper_m=node(),
        altitude_m=float(rng.uniform(100.0, 300.0)),
        antennas=M, slots=N,
        p_max_w=float(rng.uniform(0.5, 2.0)),
        beta0_db=float(rng.uniform(-65.0, -55.0)),
        noise_dbm=float(rng.uniform(-95.0, -85.0)),
        gamma_t=float(rng.uniform(0.5e-6, 2e-6)),
        gamma_e=float(rng.uniform(0.5e-6, 2e-6)),
    )


def random_point(rng: np.random.Generator, M: int, N: int | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """rho in [200,400] x [400,600] m, complex b, V, and A = V V^H (per slot, or N slots)."""
    shape = () if N is None else (N,)
    rho = np.stack([rng.uniform(200, 400, shape), rng.uniform(400, 600, shape)], axis=-1)
    b = 0.4 * (rng.normal(size=shape + (M,)) + 1j * rng.normal(size=shape + (M,)))
    V = 0.15 * (rng.normal(size=shape + (M, M)) + 1j * rng.normal(size=shape + (M, M)))
    A = V @ np.conj(np.swapaxes(V, -1, -2))
    return rho, b, V, A


def sensing_matrix(sensing: str, V: np.ndarray, A: np.ndarray) -> np.ndarray:
    return V if sensing == "factor" else A


def numpy_slot(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray) -> dict:
    """Numpy reference values of every `SLOT_OUTPUTS` quantity for one slot."""
    r_u, r_e = secrecy.rates(sc, rho[None], b[None], A[None])
    # margins needs N >= 1 for rho; one slot gives an empty speed family, which is fine
    mg = secrecy.margins(sc, rho[None], b[None], A[None])
    return {
        "secrecy_diff": float(r_u[0] - r_e[0]),
        "rate_u": float(r_u[0]),
        "rate_e": float(r_e[0]),
        "target_margin": float(mg.target[0][0]),
        "eavesdropper_margin": float(mg.eavesdropper[0][0]),
        "power_margin": float(mg.power[0]),
    }


def numpy_secrecy_diff(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray) -> float:
    r_u, r_e = secrecy.rates(sc, rho[None], b[None], A[None])
    return float(r_u[0] - r_e[0])


def assert_close(actual: float, expected: float, scale: float = 1.0, rtol: float = RTOL) -> None:
    """Relative comparison, with an absolute floor rtol * scale for values near zero."""
    assert abs(actual - expected) <= rtol * max(abs(expected), scale), (actual, expected)


# --------------------------------------------------------------------------- paper gradient
def paper_secrecy_gradient(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray
                           ) -> np.ndarray:
    """varrho_u - varrho_e (eq:de_second_term_of_equation2), written as in the paper.

    eta_o (eq:eta_of_c) and xi_o (eq:mu_of_c) are sum_p X_pp + 2 sum_{i<j} |X_ij|
    cos(theta_ij + pi (j-i) D / d_o) + (sigma^2/beta0) d_o^2 with X = E resp. A_s;
    iota_o (eq:first-derivative_of_eta) and varsigma_o (eq:first-derivative_of_xi) are
    2 sigma^2/beta0 + sum_{i<j} 2 pi |X_ij| sin(.) (j-i) D / d_o^3, so that
    grad eta_o = iota_o (rho - s_o) and
    varrho_o = log2(e) (iota_o / eta_o - varsigma_o / xi_o) (rho - s_o).
    """
    M, D = sc.antennas, sc.altitude_m
    noise_over_beta = sc.noise_w / sc.beta0
    E = np.outer(b, b.conj()) + A
    iu, ju = np.triu_indices(M, k=1)
    k = (ju - iu).astype(float)

    def eta_iota(X: np.ndarray, d: float) -> tuple[float, float]:
        mag, theta = np.abs(X[iu, ju]), np.angle(X[iu, ju])
        arg = theta + np.pi * k * D / d
        eta = (np.real(np.trace(X)) + 2.0 * np.sum(mag * np.cos(arg)) + noise_over_beta * d**2)
        iota = 2.0 * noise_over_beta + np.sum(2.0 * np.pi * mag * np.sin(arg) * k * D / d**3)
        return float(eta), float(iota)

    def varrho(node: tuple[float, float]) -> np.ndarray:
        s = np.asarray(node)
        d = float(np.sqrt(np.sum((rho - s) ** 2) + D**2))
        eta, iota = eta_iota(E, d)
        xi, varsigma = eta_iota(A, d)
        return secrecy.LOG2E * (iota / eta - varsigma / xi) * (rho - s)

    return varrho(sc.user_m) - varrho(sc.eavesdropper_m)


def paper_secrecy_reference_value(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray
                                  ) -> float:
    """R_u - R_e = log2 eta_u + log2 xi_e - log2 xi_u - log2 eta_e
    (eq:objective_function_expansion_equation2)."""
    M, D = sc.antennas, sc.altitude_m
    E = np.outer(b, b.conj()) + A

    def form(X: np.ndarray, node: tuple[float, float]) -> float:
        d = float(np.sqrt(np.sum((rho - np.asarray(node)) ** 2) + D**2))
        phi = np.exp(1j * np.pi * np.arange(M) * D / d)
        return float(np.real(phi.conj() @ X @ phi) + sc.noise_w / sc.beta0 * d**2)

    return float(np.log2(form(E, sc.user_m)) + np.log2(form(A, sc.eavesdropper_m))
                 - np.log2(form(A, sc.user_m)) - np.log2(form(E, sc.eavesdropper_m)))


# --------------------------------------------------------------------------- value tests
@pytest.mark.parametrize("sensing", SENSING)
@pytest.mark.parametrize("M", ANTENNAS)
def test_slot_values_match_numpy(M: int, sensing: str) -> None:
    rng = np.random.default_rng(100 + M)
    f = slot_functions(M, sensing)
    for _ in range(8):
        sc = random_scenario(rng, M)
        rho, b, V, A = random_point(rng, M)
        args = [*slot_inputs(rho, b, sensing_matrix(sensing, V, A)),
                symbolic.scenario_parameters(sc)]
        ref = numpy_slot(sc, rho, b, A)
        combined = [float(v) for v in f.all(*args)]
        for name, value in zip(symbolic.SLOT_OUTPUTS, combined, strict=True):
            single = float(getattr(f, name)(*args))
            scale = 1.0 if "margin" in name else max(ref["rate_u"], ref["rate_e"], 1e-3)
            assert_close(value, ref[name], scale)
            assert_close(single, ref[name], scale)


@pytest.mark.parametrize("sensing", SENSING)
@pytest.mark.parametrize("M", ANTENNAS)
def test_trajectory_maps_match_numpy(M: int, sensing: str) -> None:
    rng = np.random.default_rng(200 + M)
    N = 7
    sc = random_scenario(rng, M, N)
    rho, b, V, A = random_point(rng, M, N)
    tf = symbolic.trajectory_functions(M, N, sensing)
    args = [*symbolic.trajectory_inputs(rho, b, sensing_matrix(sensing, V, A)),
            symbolic.scenario_parameters(sc)]
    r_u, r_e = secrecy.rates(sc, rho, b, A)
    mg = secrecy.margins(sc, rho, b, A)
    refs = {
        "secrecy_diff": r_u - r_e, "rate_u": r_u, "rate_e": r_e, "target_margin": mg.target[0],
        "eavesdropper_margin": mg.eavesdropper[0], "power_margin": mg.power,
    }
    outs = tf.all(*args)
    scale = max(np.max(r_u), np.max(r_e), 1e-3)
    for name, value in zip(symbolic.SLOT_OUTPUTS, outs, strict=True):
        value = np.asarray(value).ravel()
        assert value.shape == (N,)
        single = np.asarray(getattr(tf, name)(*args)).ravel()
        atol = RTOL * (1.0 if "margin" in name else scale)
        np.testing.assert_allclose(value, refs[name], rtol=RTOL, atol=atol)
        np.testing.assert_allclose(single, refs[name], rtol=RTOL, atol=atol)
    # squared speed margin 1 - ||step||^2 / V^2 = 1 - (1 - numpy margin)^2
    speed = np.asarray(tf.speed_margin(args[0], args[-1])).ravel()
    np.testing.assert_allclose(speed, 1.0 - (1.0 - mg.speed) ** 2, rtol=RTOL, atol=RTOL)
    ends = np.asarray(tf.endpoint_residual(args[0], args[-1])).ravel()
    expected = np.concatenate([rho[0] - sc.start_m, rho[-1] - sc.end_m]) / sc.v_step_m
    np.testing.assert_allclose(ends, expected, rtol=RTOL, atol=RTOL)
    assert np.max(np.linalg.norm(ends.reshape(2, 2), axis=1)) == pytest.approx(
        -mg.endpoints, rel=RTOL)
    # gradients of the map are the per-slot gradients
    grads = np.asarray(tf.secrecy_gradient(*args))
    assert grads.shape == (2, N)
    slot = slot_functions(M, sensing)
    for n in range(N):
        g_n = np.asarray(slot.secrecy_gradient(
            *slot_inputs(rho[n], b[n], sensing_matrix(sensing, V[n], A[n])),
            symbolic.scenario_parameters(sc))).ravel()
        np.testing.assert_allclose(grads[:, n], g_n, rtol=1e-12, atol=1e-15)


def test_factor_form_is_psd_by_construction() -> None:
    """A_s = V V^H: the factor form equals the covariance form with A = V V^H."""
    rng = np.random.default_rng(7)
    M = 4
    sc = random_scenario(rng, M)
    rho, b, V, A = random_point(rng, M)
    p = symbolic.scenario_parameters(sc)
    out_v = slot_functions(M, "factor").all(*slot_inputs(rho, b, V), p)
    out_a = slot_functions(M, "covariance").all(*slot_inputs(rho, b, A), p)
    for x, y in zip(out_v, out_a, strict=True):
        assert_close(float(x), float(y), 1.0)
    W = symbolic.covariance_factor(A)
    np.testing.assert_allclose(W @ W.conj().T, A, atol=1e-13)


def test_paper_expansion_matches_model() -> None:
    """The local reference of eq:objective_function_expansion_equation2 agrees with the model."""
    rng = np.random.default_rng(8)
    for M in ANTENNAS:
        sc = random_scenario(rng, M)
        rho, b, _, A = random_point(rng, M)
        assert_close(paper_secrecy_reference_value(sc, rho, b, A),
                     numpy_secrecy_diff(sc, rho, b, A), 1e-3, rtol=1e-9)


# --------------------------------------------------------------------------- gradient tests
def central_difference(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray,
                       h: float = 1e-3) -> np.ndarray:
    g = np.zeros(2)
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        g[i] = (numpy_secrecy_diff(sc, rho + e, b, A)
                - numpy_secrecy_diff(sc, rho - e, b, A)) / (2 * h)
    return g


@pytest.mark.parametrize("M", ANTENNAS)
def test_gradient_matches_finite_difference_and_paper(M: int) -> None:
    rng = np.random.default_rng(300 + M)
    f = slot_functions(M)
    for _ in range(6):
        sc = random_scenario(rng, M)
        rho, b, V, A = random_point(rng, M)
        g = np.asarray(f.secrecy_gradient(*slot_inputs(rho, b, V),
                                          symbolic.scenario_parameters(sc))).ravel()
        scale = max(np.linalg.norm(g), 1e-6)
        fd = central_difference(sc, rho, b, A)
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-6 * scale)
        paper = paper_secrecy_gradient(sc, rho, b, A)
        np.testing.assert_allclose(g, paper, rtol=1e-9, atol=1e-10 * scale)


def _paper_gradient_difference(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray
                               ) -> np.ndarray:
    """varrho_u - varrho_e (N, 2) from nlp_isac.steps.trajectory_sca.paper_gradients (a missing or
    renamed function or field fails this test: it never skips)."""
    from nlp_isac.steps.trajectory_sca import paper_gradients

    return np.asarray(paper_gradients(sc, rho, b, A).objective_grad)


def test_gradient_matches_trajectory_paper_gradients() -> None:
    rng = np.random.default_rng(400)
    for M in ANTENNAS:
        N = 5
        sc = random_scenario(rng, M, N)
        rho, b, V, A = random_point(rng, M, N)
        tf = symbolic.trajectory_functions(M, N)
        g = np.asarray(tf.secrecy_gradient(*symbolic.trajectory_inputs(rho, b, V),
                                           symbolic.scenario_parameters(sc))).T
        paper = np.asarray(_paper_gradient_difference(sc, rho, b, A)).reshape(N, 2)
        scale = np.max(np.linalg.norm(g, axis=1))
        np.testing.assert_allclose(paper, g, rtol=1e-8, atol=1e-9 * scale)


def test_gradient_finite_directly_above_a_node() -> None:
    """No sqrt/norm at zero: rho exactly above the user (and a zero step) stays finite."""
    M, N = 4, 3
    sc = Scenario(antennas=M, slots=N, start_m=(250.0, 500.0), end_m=(250.0, 510.0))
    rng = np.random.default_rng(9)
    _, b, V, _ = random_point(rng, M)
    f = slot_functions(M)
    rho = np.asarray(sc.user_m)
    g = np.asarray(f.secrecy_gradient(*slot_inputs(rho, b, V), symbolic.scenario_parameters(sc)))
    assert np.all(np.isfinite(g))
    tf = symbolic.trajectory_functions(M, N)
    x = ca.SX.sym("x", 2, N)
    jac = ca.Function("j", [x], [ca.jacobian(tf.speed_margin(x, symbolic.scenario_parameters(sc)),
                                              x)])
    rho_t = np.array([[250.0, 500.0], [250.0, 500.0], [250.0, 510.0]]).T  # zero first step
    assert np.all(np.isfinite(np.asarray(jac(rho_t))))


# --------------------------------------------------------------------------- caching
def test_functions_are_cached_and_serve_any_scenario() -> None:
    M, N = 4, 6
    f = slot_functions(M)
    assert slot_functions(M) is f
    assert slot_functions(M, "factor") is f
    assert slot_functions(M, "covariance") is not f
    tf = symbolic.trajectory_functions(M, N)
    assert symbolic.trajectory_functions(M, N) is tf
    assert symbolic.trajectory_functions(M, N + 1) is not tf

    rng = np.random.default_rng(11)
    rho, b, V, A = random_point(rng, M)
    sc1 = Scenario(antennas=M, slots=N)
    sc2 = sc1.replace(user_m=(330.0, 560.0), eavesdropper_m=(220.0, 430.0), p_max_w=1.7,
                      altitude_m=150.0, gamma_t=2e-6, beta0_db=-58.0)
    for sc in (sc1, sc2):
        args = [*slot_inputs(rho, b, V), symbolic.scenario_parameters(sc)]
        ref = numpy_slot(sc, rho, b, A)
        for name, value in zip(symbolic.SLOT_OUTPUTS, slot_functions(M).all(*args), strict=True):
            assert_close(float(value), ref[name], 1e-3)
    assert slot_functions(M) is f
    assert numpy_slot(sc1, rho, b, A)["power_margin"] != numpy_slot(sc2, rho, b, A)[
        "power_margin"]


def test_parameter_vector_layout() -> None:
    sc = Scenario()
    p = symbolic.scenario_parameters(sc)
    assert p.shape == (symbolic.N_PARAMETERS,) == (len(symbolic.PARAMETER_NAMES),)
    named = dict(zip(symbolic.PARAMETER_NAMES, p, strict=True))
    assert named["gain"] == pytest.approx(np.sqrt(sc.beta0 / sc.noise_w))
    assert named["v_step_m"] == sc.v_step_m
    assert (named["end_x_m"], named["end_y_m"]) == sc.end_m
    with pytest.raises(ValueError):
        slot_functions(2, "cholesky")
