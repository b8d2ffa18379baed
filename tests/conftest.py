"""Shared fixtures: the paper-scenario solve (once per session), feasible test designs, and
no remembered K-user slot designs at the start of a test. The suite runs without compiled
CasADi functions (`nlp_isac.backends.compiled`; tests/test_compiled.py turns them on): no
background compiler, and nothing read from the user's cache."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable

import designs
import numpy as np
import pytest

from nlp_isac.core.result import Result
from nlp_isac.core.scenario import Scenario, paper_scenario

ALL_SCHEMES = ("proposed", "no_sensing_security", "straight_flight", "mrt")
os.environ["NLP_ISAC_COMPILE"] = "0"   # inherited by the CLI processes the tests start


@pytest.fixture(autouse=True)
def _no_remembered_slots() -> None:
    """Each test starts without the process's remembered K-user slot designs
    (`nlp_isac.steps.multiuser_step._remembered`): a test that patches a solver or a rule
    must not be served a design solved without the patch."""
    module = sys.modules.get("nlp_isac.steps.multiuser_step")
    if module is not None:
        module._SLOTS.clear()


# --------------------------------------------------------------------------- helpers
def _random_psd(rng: np.random.Generator, shape: tuple[int, ...], M: int, *,
                rank: int | None = None, scale: float = 1.0) -> np.ndarray:
    """Random complex Hermitian PSD matrices of the given rank (full rank by default)."""
    r = M if rank is None else rank
    V = rng.normal(size=shape + (M, r)) + 1j * rng.normal(size=shape + (M, r))
    return scale * V @ np.conj(np.swapaxes(V, -1, -2)) / (M * r)


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="session")
def arc_trajectory() -> Callable[[Scenario, float], np.ndarray]:
    return designs.arc_trajectory


@pytest.fixture(scope="session")
def simple_beams() -> Callable[..., tuple[np.ndarray, np.ndarray]]:
    return designs.simple_beams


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
    from nlp_isac.methods.api import solve_schemes

    return solve_schemes(paper_scenario(), ALL_SCHEMES)


@pytest.fixture(scope="session")
def small_results(small_scenario: Scenario) -> dict[str, Result]:
    """All four schemes of `small_scenario` by the AO (a few seconds)."""
    from nlp_isac.methods.api import solve_schemes

    return solve_schemes(small_scenario, ALL_SCHEMES)
