"""One result type for every method, one status vocabulary and the one shape of a design.

A design is ``rho`` (N, 2) m, ``b`` (N, K, M) complex sqrt(W) (the K users' beams; K = 1 for
the paper) and ``A_s`` (N, M, M) complex W. `beams` is the one place a beam array is brought
to (N, K, M): a (N, M) array is one user's beam (the form the single-user steps work in),
so K = 1 designs keep their numbers; `single_beam` is the way back for those steps. What
"verified" means is the independent verifier's (`nlp_isac.model.verify`), at the relative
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


def beams(b: Any, users: int | None = None) -> np.ndarray:
    """The beam array of a design as (N, K, M) (a view where possible).

    Parameters
    ----------
    b : (N, K, M) or (N, M) array
        The K users' beams; a 2-D array is the beam of one user (K = 1).
    users : int, optional
        The expected K.

    Raises
    ------
    ValueError
        For another number of dimensions or of users.
    """
    b = np.asarray(b)
    if b.ndim == 2:
        b = b[:, None, :]
    if b.ndim != 3 or (users is not None and b.shape[1] != users):
        want = "(N, K, M)" if users is None else f"(N, {users}, M)"
        raise ValueError(f"b has shape {b.shape}, expected {want}")
    return b


def single_beam(b: Any) -> np.ndarray:
    """The one user's beam (N, M) of a design with K = 1 (for the single-user steps).

    Raises
    ------
    ValueError
        For a design with several users.
    """
    b3 = beams(b)
    if b3.shape[1] != 1:
        raise ValueError(f"b holds {b3.shape[1]} users' beams; this step serves one user")
    return b3[:, 0, :]


def design_arrays(sc: Scenario, rho: Any, b: Any, A: Any
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A design as fresh float / complex arrays of the scenario's shapes.

    Returns ``rho`` (N, 2) float (a copy), ``b`` (N, K, M) complex (a (N, M) ``b`` is read
    as K = 1, `beams`) and ``A_s`` (N, M, M) complex.

    Raises
    ------
    ValueError
        Naming the expected and the given shapes.
    """
    N, M, K = sc.slots, sc.antennas, sc.n_users
    rho = np.array(rho, dtype=float)
    b = np.asarray(b, dtype=complex)
    b = b[:, None, :] if b.ndim == 2 and K == 1 else b
    A = np.asarray(A, dtype=complex)
    if rho.shape != (N, 2) or b.shape != (N, K, M) or A.shape != (N, M, M):
        raise ValueError(f"expected trajectory {(N, 2)}, b {(N, K, M)}, A_s {(N, M, M)}; "
                         f"got {rho.shape}, {b.shape}, {A.shape}")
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
    b : (N, K, M) complex
        The K users' beams; a (N, M) array given to the constructor is one user's beam and
        is stored as (N, 1, M) (`beams`).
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

    def __post_init__(self) -> None:
        if np.ndim(self.b) == 2:
            self.b = beams(self.b)

    @property
    def beam(self) -> np.ndarray:
        """The one user's beam (N, M) of a single-user design (`single_beam`)."""
        return single_beam(self.b)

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
