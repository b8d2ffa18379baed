"""Shared fixtures: the paper-scenario solve (once per session) and feasible test designs."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from nlp_isac import model
from nlp_isac.result import Result
from nlp_isac.scenario import Scenario, paper_scenario

ALL_SCHEMES = ("proposed", "no_sensing_security", "straight_flight", "mrt")


# --------------------------------------------------------------------------- helpers
def _arc_trajectory(sc: Scenario, bulge_m: float) -> np.ndarray:
    """Straight flight bowed west (towards the user and target) by ``bulge_m`` at mid-flight."""
    s = np.linspace(0.0, 1.0, sc.slots)[:, None]
    return model.straight_trajectory(sc) + bulge_m * np.sin(np.pi * s) * np.array([-1.0, 0.0])


def _simple_beams(sc: Scenario, rho: np.ndarray, *, p_info: float = 0.2, cap_frac: float = 0.8,
                  p_sense: float = 0.75) -> tuple[np.ndarray, np.ndarray]:
    """Beams that are feasible by construction wherever Phi_t is not parallel to Phi_e.

    b: the user's steering vector projected orthogonally to the eavesdropper's (a null towards
    e), power ``p_info P_max``. A_s = a a^H, a = x u_e + y u_perp (u_e = Phi_e / sqrt(M),
    u_perp the normalized part of Phi_t orthogonal to u_e): the eavesdropper sees
    ``M |x|^2 = cap_frac Gamma_e d_e^2``; the rest of ``p_sense P_max`` goes to u_perp, and the
    phase of x is aligned so that both parts add up at the target.
    """
    lk = model.links(sc, rho)
    M = sc.antennas
    ue = lk.phi_e / np.sqrt(M)

    def perp(v: np.ndarray) -> np.ndarray:
        w = v - np.einsum("ni,ni->n", ue.conj(), v)[:, None] * ue
        return w / np.linalg.norm(w, axis=1, keepdims=True)

    b = np.sqrt(p_info * sc.p_max_w) * perp(lk.phi_u)
    alpha = np.einsum("ni,ni->n", ue.conj(), lk.phi_t)
    cap = model.eavesdropper_threshold_w(sc, lk.d_e)
    x = np.sqrt(cap_frac * cap / M) * alpha / np.abs(alpha)
    y = np.sqrt(p_sense * sc.p_max_w - np.abs(x) ** 2)
    a = x[:, None] * ue + y[:, None] * perp(lk.phi_t)
    return b, np.einsum("ni,nj->nij", a, a.conj())


def _random_psd(rng: np.random.Generator, shape: tuple[int, ...], M: int, *,
                rank: int | None = None, scale: float = 1.0) -> np.ndarray:
    """Random complex Hermitian PSD matrices of the given rank (full rank by default)."""
    r = M if rank is None else rank
    V = rng.normal(size=shape + (M, r)) + 1j * rng.normal(size=shape + (M, r))
    return scale * V @ np.conj(np.swapaxes(V, -1, -2)) / (M * r)


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="session")
def arc_trajectory() -> Callable[[Scenario, float], np.ndarray]:
    return _arc_trajectory


@pytest.fixture(scope="session")
def simple_beams() -> Callable[..., tuple[np.ndarray, np.ndarray]]:
    return _simple_beams


@pytest.fixture(scope="session")
def random_psd() -> Callable[..., np.ndarray]:
    return _random_psd


@pytest.fixture(scope="session")
def small_scenario() -> Scenario:
    """The paper scenario with 8 slots (V_max = 37.5 m): solves in a few seconds."""
    return Scenario(slots=8)


@pytest.fixture(scope="session")
def paper_results() -> dict[str, Result]:
    """All four schemes of the paper scenario by the AO, solved once per session (~20 s)."""
    from nlp_isac.schemes import solve_schemes

    return solve_schemes(paper_scenario(), ALL_SCHEMES)


@pytest.fixture(scope="session")
def small_results(small_scenario: Scenario) -> dict[str, Result]:
    """All four schemes of `small_scenario` by the AO (a few seconds)."""
    from nlp_isac.schemes import solve_schemes

    return solve_schemes(small_scenario, ALL_SCHEMES)
