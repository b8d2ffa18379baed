"""Above LARGE_M antennas the SDR's rank-one recovery and the verifier's PSD check work in the
steering subspace: the same designs and verdicts as the M x M forms, and no M x M
eigendecomposition on that path (counted, not timed)."""

from __future__ import annotations

import numpy as np
import pytest

from nlp_isac.core.constants import LARGE_M
from nlp_isac.core.scenario import Scenario
from nlp_isac.model import nodes, secrecy, subspace
from nlp_isac.model.verify import min_eigenvalue_bound, verify
from nlp_isac.steps import sdr
from nlp_isac.steps.rank_one import rank_one_recovery

M = LARGE_M + 32


def _basis(rng: np.random.Generator, N: int, r: int) -> np.ndarray:
    kappa = rng.uniform(-1.0, 1.0, (N, 1, r))
    phi = np.exp(1j * np.pi * np.arange(M)[None, :, None] * kappa)
    return subspace.orthonormal_basis(phi)


def _psd(rng: np.random.Generator, shape: tuple[int, ...], k: int) -> np.ndarray:
    G = rng.standard_normal((*shape, k)) + 1j * rng.standard_normal((*shape, k))
    return G @ np.conj(np.swapaxes(G, -1, -2))


def test_the_subspace_recovery_is_the_m_by_m_one() -> None:
    """B, A in span(Q): the coordinates' recovery lifted back equals the M x M recovery to
    round-off (b b^H + A_bar = B + A in both); a slot off the span takes the M x M form."""
    rng = np.random.default_rng(2)
    N, r = 4, 3
    Q = _basis(rng, N, r)
    B = subspace.lifted(Q, _psd(rng, (N, r), 2))
    A = subspace.lifted(Q, _psd(rng, (N, r), 3) * np.array([1, 1, 0, 1])[:, None, None])
    A[3] += 1e-3 * _psd(rng, (M,), 2)              # slot 3 leaves the span
    h = 3e4 * Q[:, :, 0] + 1e4 * Q[:, :, 1]
    b_full, A_full = rank_one_recovery(B, A, h)
    b_sub, A_sub = rank_one_recovery(B, A, h, Q)
    scale = np.abs(A_full).max()
    np.testing.assert_allclose(b_sub, b_full, rtol=0, atol=1e-12 * np.abs(b_full).max())
    np.testing.assert_allclose(A_sub, A_full, rtol=0, atol=1e-12 * scale)
    np.testing.assert_array_equal(A_sub[3], A_full[3])      # the M x M form itself
    total = np.einsum("ni,nj->nij", b_sub, b_sub.conj()) + A_sub
    np.testing.assert_allclose(total[:3], (B + A)[:3], rtol=0, atol=1e-12 * scale)


def _exact(H: np.ndarray) -> float:
    return float(np.min(np.linalg.eigvalsh(H)))


@pytest.mark.parametrize("case", ["in_span_psd", "in_span_indefinite", "off_span_psd",
                                  "psd_only_in_span"])
def test_the_steering_certificate_gives_the_exact_verdict(case: str) -> None:
    """The bound from the steering basis never exceeds the exact least eigenvalue, and
    at the verifier's tolerance gives its verdict: in span (certified by the r x r
    coordinates, within round-off of the exact value), off span (PSD, full rank), and an
    H whose coordinates Q^H H Q are PSD while H is not (a negative part off the span)."""
    rng = np.random.default_rng(11)
    N, r, tol = 2, 3, 1e-9
    Q = _basis(rng, N, r)
    S = _psd(rng, (N, r), 2)
    H = subspace.lifted(Q, S)
    v = rng.standard_normal(M) + 1j * rng.standard_normal(M)
    v -= Q[1] @ (Q[1].conj().T @ v)                              # orthogonal to span(Q[1])
    v /= np.linalg.norm(v)
    if case == "in_span_indefinite":
        H = subspace.lifted(Q, S - 2.0 * np.eye(r) * np.array([0, 1])[:, None, None])
    elif case == "off_span_psd":
        H = H + 1e-2 * np.eye(M)
    elif case == "psd_only_in_span":
        H[1] = H[1] - 1e-3 * np.outer(v, v.conj())
        np.testing.assert_allclose(Q[1].conj().T @ H[1] @ Q[1], S[1], atol=1e-12)
    H = 0.5 * (H + np.conj(np.swapaxes(H, -1, -2)))
    exact = _exact(H)
    got = min_eigenvalue_bound(H, tol, Q)
    top = float(np.max(np.linalg.eigvalsh(H)))
    assert got <= exact + 1e-12 * top
    assert (got >= -tol) == (exact >= -tol)
    assert got >= exact - 1e-10 * top
    if case in ("in_span_indefinite", "psd_only_in_span"):
        assert got < -tol


class _Counter:
    """numpy.linalg functions wrapped to count their calls on M x M (or larger) inputs."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, names: tuple[str, ...]) -> None:
        self.calls: dict[str, int] = dict.fromkeys(names, 0)
        for name in names:
            original = getattr(np.linalg, name)

            def counted(X, *args, _f=original, _name=name, **kwargs):
                if np.ndim(X) >= 2 and min(np.shape(X)[-2:]) >= M:
                    self.calls[_name] += 1
                return _f(X, *args, **kwargs)

            monkeypatch.setattr(np.linalg, name, counted)


def test_no_m_by_m_eigendecomposition_above_large_m(monkeypatch: pytest.MonkeyPatch) -> None:
    """The SDR step (its recovery) and the verifier at M > LARGE_M: no eigh, eigvalsh, svd
    or qr of an M x M array (the recovery and the certificate are r x r), and the design
    verifies."""
    sc = Scenario(slots=4, antennas=M)
    rho = secrecy.straight_trajectory(sc)
    counter = _Counter(monkeypatch, ("eigh", "eigvalsh", "svd", "qr"))
    r = sdr.optimize_beamforming(sc, rho)
    v = verify(sc, rho, r.b, r.A_s)
    assert r.feasible and v.ok
    assert r.iterations >= 1
    assert counter.calls == {"eigh": 0, "eigvalsh": 0, "svd": 0, "qr": 0}
    # the design lies in the steering span that certified it
    Q = subspace.orthonormal_basis(np.moveaxis(nodes.nodes(sc, rho).phi, 0, 2))
    np.testing.assert_allclose(subspace.lifted(Q, subspace.compressed(Q, r.A_s)), r.A_s,
                               rtol=0, atol=1e-12 * sc.p_max_w)
    # a negative direction off the span, where Q^H A_s Q stays PSD: refused on the exact
    # least eigenvalue
    rng = np.random.default_rng(4)
    u = rng.standard_normal(M) + 1j * rng.standard_normal(M)
    u -= Q[1] @ (Q[1].conj().T @ u)
    u /= np.linalg.norm(u)
    A = r.A_s.copy()
    A[1] -= 1e-3 * sc.p_max_w * np.outer(u, u.conj())
    bad = verify(sc, rho, r.b, A)
    assert not bad.ok and any("not PSD" in why for why in bad.reasons)
    exact = float(np.min(np.linalg.eigvalsh(0.5 * (A + np.conj(np.swapaxes(A, 1, 2))))))
    assert bad.worst["psd"] * sc.p_max_w == pytest.approx(exact, rel=1e-9)


def test_no_m_by_m_eigendecomposition_in_the_joint_nlp(monkeypatch: pytest.MonkeyPatch
                                                        ) -> None:
    """The whole ``joint_nlp`` method at M > LARGE_M (its SDR start, the NLP's start point,
    the polish and every verification): no eigh, eigvalsh, svd or qr of an M x M array, and
    the result verifies."""
    from nlp_isac.methods import nlp  # noqa: F401  (registers the joint methods)
    from nlp_isac.methods.registry import run_method

    sc = Scenario(slots=4, antennas=M)
    counter = _Counter(monkeypatch, ("eigh", "eigvalsh", "svd", "qr"))
    r = run_method(sc, "proposed", "joint_nlp")
    assert r.verified and r.method == "joint_nlp" and r.stats["iterations"] > 0
    assert counter.calls == {"eigh": 0, "eigvalsh": 0, "svd": 0, "qr": 0}


def test_the_factored_polish_is_the_dense_one(monkeypatch: pytest.MonkeyPatch) -> None:
    """Above LARGE_M antennas `barrier_residue_removed` scores its candidates from their
    factors: the same designs as the M x M scoring (forced here by a LARGE_M above M) to
    round-off, and the quadratic forms and powers of a factor are those of V V^H."""
    from nlp_isac.methods.joint import polish
    from nlp_isac.model import kernels

    rng = np.random.default_rng(8)
    sc = Scenario(slots=6, antennas=M, gamma_t=1e-9, gamma_e=1e-3)   # loose thresholds
    rho = secrecy.straight_trajectory(sc)
    h = nodes.nodes(sc, rho).h_u
    b = 0.7 * h / np.linalg.norm(h, axis=1, keepdims=True)             # MRT, 0.49 W
    V = 0.01 * (rng.standard_normal((6, M, 3)) + 1j * rng.standard_normal((6, M, 3)))
    vecs = nodes.nodes(sc, rho).phi
    A = subspace.factor_covariance(V)
    f = kernels.CovarianceFactor(V)
    for dense, fact in zip(kernels.quads((vecs,), A), kernels.quads((vecs,), f), strict=True):
        np.testing.assert_allclose(fact, dense, rtol=1e-12)
    np.testing.assert_allclose(secrecy.power_w(b, f), secrecy.power_w(b, A), rtol=1e-14)
    b1, A1 = polish.barrier_residue_removed(sc, rho, b, V, caps=True)
    monkeypatch.setattr(polish, "LARGE_M", M)                       # the dense scoring
    b2, A2 = polish.barrier_residue_removed(sc, rho, b, V, caps=True)
    np.testing.assert_allclose(b1, b2, rtol=0, atol=1e-13 * np.abs(b2).max())
    np.testing.assert_allclose(A1, A2, rtol=0, atol=1e-13 * np.abs(A2).max())
    assert np.any(b2 != b) and not np.array_equal(A2, A)            # some slot was polished


def test_no_steering_vectors_over_the_dp_raster_above_large_m(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The input check of a trajectory scheme (`check_thresholds`: the DP's proxy over its
    raster, the end points) at M > LARGE_M builds no (positions, M) steering array over the
    raster: the proxy works in the closed-form Gram (`closed_forms.span_gains_w`); steering
    vectors only at a trajectory's few positions. At LARGE_M antennas the dense proxy, over
    every grid point, is kept (counted: the largest number of positions of a steering call)."""
    from nlp_isac.core.schemes import SCHEMES
    from nlp_isac.model import kernels
    from nlp_isac.planning import initial

    def largest_call(antennas: int) -> int:
        sizes = [0]
        original = kernels.steering

        def counted(d_m, altitude_m, m):
            sizes.append(np.shape(d_m)[-1] if np.ndim(d_m) else 1)   # d: (rows, positions)
            return original(d_m, altitude_m, m)

        with monkeypatch.context() as mp:
            mp.setattr(kernels, "steering", counted)
            mp.setattr(nodes, "steering", counted)
            sc = Scenario(antennas=antennas)
            initial._dp_path.cache_clear()
            initial.check_thresholds(sc, spec=SCHEMES["proposed"])
        return max(sizes)

    raster = len(initial.dp_grid(Scenario()).points)
    assert largest_call(M) <= Scenario().slots < raster
    assert largest_call(LARGE_M) == raster


def test_the_sdr_step_keeps_its_designs_as_factors_above_large_m(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Above LARGE_M antennas (no error disk) the SDR step's recovered designs stay factors
    ``A_s = V V^H`` through the re-checks, the caps' scaling and the next linearization:
    no ``Q Z Q^H`` lift, and the one M x M array formed is the returned design (counted). One
    SCA iteration gives the design of the lifted M x M recovery to round-off; the whole
    step's design verifies."""
    from nlp_isac.core.options import BeamformingOptions
    from nlp_isac.model import kernels

    sc = Scenario(slots=4, antennas=M)
    rho = secrecy.straight_trajectory(sc)
    calls = {"lifted": 0, "dense": 0}

    def counting(name, f):
        def wrapped(*args, **kwargs):
            calls[name] += 1
            return f(*args, **kwargs)
        return wrapped

    with monkeypatch.context() as m:
        m.setattr(subspace, "lifted", counting("lifted", subspace.lifted))
        m.setattr(kernels.CovarianceFactor, "dense",
                  counting("dense", kernels.CovarianceFactor.dense))
        r = sdr.optimize_beamforming(sc, rho)
    assert r.feasible and r.iterations >= 2
    assert calls == {"lifted": 0, "dense": 1}
    assert verify(sc, rho, r.b, r.A_s).ok
    one = BeamformingOptions(max_iterations=1)
    fact = sdr.optimize_beamforming(sc, rho, options=one)
    with monkeypatch.context() as m:   # the M x M recovery of the coordinates
        m.setattr(sdr._SdrRun, "factor_recovered",
                  lambda self, Bw, Aw: self.recovered(Bw, Aw))
        lift = sdr.optimize_beamforming(sc, rho, options=one)
    np.testing.assert_allclose(fact.b, lift.b, rtol=0, atol=1e-12 * np.sqrt(sc.p_max_w))
    top = np.abs(lift.A_s).max()      # small (1.5e-8 W): the floor needs little sensing
    assert top > 0.0
    np.testing.assert_allclose(fact.A_s, lift.A_s, rtol=0, atol=1e-10 * top)
    assert fact.objective == pytest.approx(lift.objective, rel=1e-12)
