"""The verifier's PSD check at large M: a certified lower bound of the least eigenvalue from a
low-rank sketch (`nlp_isac.model.verify.min_eigenvalue_bound`), exact where it matters."""

from __future__ import annotations

import numpy as np
import pytest

from nlp_isac.model.verify import EXACT_EIGEN_MAX_M, min_eigenvalue_bound


def _low_rank(rng: np.random.Generator, N: int, M: int, r: int) -> np.ndarray:
    G = rng.standard_normal((N, M, r)) + 1j * rng.standard_normal((N, M, r))
    H = G @ np.conj(np.swapaxes(G, -1, -2)) / M
    return 0.5 * (H + np.conj(np.swapaxes(H, -1, -2)))


def test_small_arrays_are_exact() -> None:
    rng = np.random.default_rng(1)
    H = _low_rank(rng, 3, EXACT_EIGEN_MAX_M, 70) - 0.1 * np.eye(EXACT_EIGEN_MAX_M)
    assert min_eigenvalue_bound(H, 1e-6) == float(np.min(np.linalg.eigvalsh(H)))


@pytest.mark.parametrize("r", [1, 5, 20])
def test_a_low_rank_psd_design_is_certified_within_round_off(r: int) -> None:
    """Rank r < 48 columns: the bound is at most the exact least eigenvalue (0 up to
    round-off) and within 1e-10 of the largest eigenvalue below it."""
    rng = np.random.default_rng(r)
    H = _low_rank(rng, 4, 96, r)
    exact = float(np.min(np.linalg.eigvalsh(H)))
    top = float(np.max(np.linalg.eigvalsh(H)))
    got = min_eigenvalue_bound(H, 1e-6 * top)
    assert got <= exact + 1e-12 * top
    assert got >= exact - 1e-10 * top
    assert min_eigenvalue_bound(H, 1e-6 * top) == got   # the same on every call (fixed seed)


def test_a_negative_eigenvalue_is_found_exactly() -> None:
    """A low-rank PSD part plus a negative direction outside the sketch's reach (full rank):
    no certificate, so the slot's exact least eigenvalue is returned."""
    rng = np.random.default_rng(7)
    H = _low_rank(rng, 2, 96, 3)
    v = rng.standard_normal(96) + 1j * rng.standard_normal(96)
    v /= np.linalg.norm(v)
    H[1] = H[1] - 1e-3 * np.outer(v, v.conj()) + 1e-4 * np.eye(96)  # full rank
    exact = float(np.min(np.linalg.eigvalsh(H)))
    assert exact < -1e-4
    assert min_eigenvalue_bound(H, 1e-9) == pytest.approx(exact, rel=1e-12, abs=0)


def test_the_bound_is_below_every_exact_value() -> None:
    """Mixed ranks and small negative parts: never above the exact least eigenvalue."""
    rng = np.random.default_rng(3)
    for r in (2, 40, 60, 90):
        H = _low_rank(rng, 3, 80, r) - 1e-7 * np.eye(80)
        assert min_eigenvalue_bound(H, 1e-3) <= float(np.min(np.linalg.eigvalsh(H))) + 1e-12


def test_the_large_m_psd_projection_is_the_einsum_one() -> None:
    """Above LARGE_M antennas `project_psd` multiplies by BLAS: the same matrix as the
    einsum form to round-off, Hermitian, and PSD to round-off."""
    from nlp_isac.core.constants import LARGE_M
    from nlp_isac.steps.rank_one import project_psd

    rng = np.random.default_rng(5)
    M = LARGE_M + 16
    X = _low_rank(rng, 2, M, 6) - 0.05 * np.eye(M)
    got = project_psd(X)
    w, V = np.linalg.eigh(X)
    want = np.einsum("nij,nj,nkj->nik", V, np.maximum(w, 0.0), V.conj())
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    np.testing.assert_allclose(got, np.conj(np.swapaxes(got, -1, -2)), rtol=0, atol=1e-15)
    assert np.linalg.eigvalsh(got).min() >= -1e-12 * np.abs(want).max()
