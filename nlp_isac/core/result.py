"""One result type for every method and one status vocabulary.

What "verified" means is the independent verifier's (`nlp_isac.model.verify`), at the relative
tolerance `VERIFY_RTOL`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nlp_isac.core.scenario import Scenario

#: Relative feasibility tolerance of the verifier.
VERIFY_RTOL = 1e-6


class Status(enum.StrEnum):
    """Outcome of a solve. Every backend's codes are mapped into these.

    ``CONVERGED``        the method met its own stopping test;
    ``ACCEPTABLE``       IPOPT stopped at its "acceptable" tolerances (not "succeeded");
    ``ITERATION_LIMIT``  stopped by an iteration or time budget;
    ``INFEASIBLE``       the solver found the problem (locally) infeasible;
    ``SOLVER_ERROR``     the backend failed (restoration failure, NaN in evaluation, crash);
    ``FAILED``           the returned point did not pass the verifier.

    A result is usable when it is ``verified``; the status then tells how the method stopped.
    """

    CONVERGED = "converged"
    ACCEPTABLE = "acceptable"
    ITERATION_LIMIT = "iteration_limit"
    INFEASIBLE = "infeasible"
    SOLVER_ERROR = "solver_error"
    FAILED = "failed"


def design_arrays(sc: Scenario, rho: Any, b: Any, A: Any
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A design as fresh float / complex arrays of the scenario's shapes.

    Returns ``rho`` (N, 2) float (a copy), ``b`` (N, M) complex and ``A_s`` (N, M, M) complex.

    Raises
    ------
    ValueError
        Naming the expected and the given shapes.
    """
    N, M = sc.slots, sc.antennas
    rho = np.array(rho, dtype=float)
    b = np.asarray(b, dtype=complex)
    A = np.asarray(A, dtype=complex)
    if rho.shape != (N, 2) or b.shape != (N, M) or A.shape != (N, M, M):
        raise ValueError(f"expected trajectory {(N, 2)}, b {(N, M)}, A_s {(N, M, M)}; got "
                         f"{rho.shape}, {b.shape}, {A.shape}")
    return rho, b, A


@dataclass
class Result:
    """The outcome of one method on one scheme and scenario.

    Attributes
    ----------
    scheme, method : str
        E.g. ``"proposed"``, ``"ao"``.
    status : Status
    trajectory_m : (N, 2) float
    b : (N, M) complex
    A_s : (N, M, M) complex
    objective_history : (K,) float
        Verified average secrecy rate after each outer iteration, bps/Hz.
    stats : dict
        ``solve_time_s``, ``iterations``, ``solver`` and method-specific timings.
    verified : bool
    message : str
        Why it stopped, or why verification failed.
    history : list of dict
        Per-iteration records (method-specific).
    """

    scheme: str
    method: str
    status: Status
    trajectory_m: np.ndarray
    b: np.ndarray
    A_s: np.ndarray
    objective_history: np.ndarray
    stats: dict[str, Any] = field(default_factory=dict)
    verified: bool = False
    message: str = ""
    history: list[dict[str, Any]] = field(default_factory=list)
    avg_secrecy_rate_bps_hz: float = float("nan")
    secrecy_rate_bps_hz: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def objective(self) -> float:
        """Average secrecy rate, bps/Hz (recomputed by the verifier)."""
        return self.avg_secrecy_rate_bps_hz

    @property
    def ok(self) -> bool:
        """True when the result passed the verifier."""
        return self.verified

    @property
    def solve_time_s(self) -> float:
        return float(self.stats.get("solve_time_s", float("nan")))

    @property
    def iterations(self) -> int:
        return int(self.stats.get("iterations", 0))
