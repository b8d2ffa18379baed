"""One result type for every method, one status vocabulary, and the independent verifier."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from nlp_isac.core.scenario import Scenario
from nlp_isac.model import secrecy as model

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


@dataclass(frozen=True)
class Verification:
    """What the verifier recomputed from the arrays.

    Attributes
    ----------
    ok : bool
    reasons : tuple of str
        Human-readable violations (empty when ``ok``).
    avg_secrecy_rate_bps_hz : float
        Recomputed objective (1/N) sum [R_u - R_e]^+.
    secrecy_rate_bps_hz : (N,) float
    worst : dict
        Most negative scaled margin per constraint family.
    """

    ok: bool
    reasons: tuple[str, ...]
    avg_secrecy_rate_bps_hz: float
    secrecy_rate_bps_hz: np.ndarray
    worst: dict[str, float]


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


def verify(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray, *,
           sensing_security: bool = True, rtol: float = VERIFY_RTOL) -> Verification:
    """Re-check a design from its arrays alone.

    Checks shapes and finiteness, the end points (1), the speed limit (2), every target's
    floor (13c), every eavesdropper's cap (13d) at every position of its error disk (by the
    rigorous between-sample bound of `nlp_isac.model.uncertainty`; unless ``sensing_security`` is
    False), the power budget (13e), the flight-energy budget (when the scenario sets one),
    that every A_s[n] is Hermitian PSD, and recomputes the worst-case secrecy rates (every
    eavesdropper, every position of its disk). Each constraint is scaled by its threshold and
    must hold to relative ``rtol``.

    Parameters
    ----------
    rho : (N, 2) float
    b : (N, M) complex
        One vector per slot: B[n] = b b^H is rank one by construction.
    A : (N, M, M) complex
    """
    N, M = sc.slots, sc.antennas
    rho = np.asarray(rho)
    b = np.asarray(b)
    A = np.asarray(A)
    shapes = {"trajectory": (rho.shape, (N, 2)), "b": (b.shape, (N, M)),
              "A_s": (A.shape, (N, M, M))}
    bad = [f"{k} has shape {s}, expected {e}" for k, (s, e) in shapes.items() if s != e]
    if bad:
        return Verification(False, tuple(bad), float("nan"), np.full(N, np.nan), {})
    if not (np.all(np.isfinite(rho)) and np.all(np.isfinite(b)) and np.all(np.isfinite(A))):
        return Verification(False, ("non-finite entries",), float("nan"), np.full(N, np.nan), {})
    reasons: list[str] = []
    mg = model.margins(sc, rho, b, A)
    worst = {
        "endpoints": mg.endpoints,
        "speed": float(mg.speed.min()),
        "target": float(mg.target.min()),
        "power": float(mg.power.min()),
    }
    if sensing_security:
        worst["eavesdropper"] = float(mg.eavesdropper.min())
    if sc.energy_budget_j is not None:
        worst["energy"] = mg.energy
    # end points are equalities: allow rtol of a slot's displacement
    for name, value in worst.items():
        if value < -rtol:
            family = np.asarray(getattr(mg, name))
            slots = np.unique(np.nonzero(family < -rtol)[-1]) + 1 if family.ndim else []
            where = f" at slots {list(map(int, slots[:6]))}" if len(slots) else ""
            rows = ""
            if family.ndim == 2 and family.shape[0] > 1:
                bad_rows = np.unique(np.nonzero(family < -rtol)[0])
                rows = f" ({name}s {list(map(int, bad_rows[:6]))})"
            reasons.append(f"{name} constraint violated by {-value:.3g} (relative){where}"
                           f"{rows}")
    herm = np.max(np.abs(A - np.conj(np.swapaxes(A, -1, -2))))
    scale = max(sc.p_max_w, 1e-300)
    if herm > rtol * scale:
        reasons.append(f"A_s not Hermitian (max asymmetry {herm:.3g} W)")
    lam_min = float(np.min(np.linalg.eigvalsh(0.5 * (A + np.conj(np.swapaxes(A, -1, -2))))))
    worst["psd"] = lam_min / scale
    if lam_min < -rtol * scale:
        reasons.append(f"A_s not PSD (min eigenvalue {lam_min:.3g} W)")
    rs = model.secrecy_rate(sc, rho, b, A)
    return Verification(not reasons, tuple(reasons), float(np.mean(rs)), rs, worst)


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


def finalize(sc: Scenario, result: Result, *, sensing_security: bool) -> Result:
    """Run the verifier on ``result`` and fill its objective; failures become ``FAILED``.

    The objective always comes from the verifier's recomputation, never from a solver.
    """
    v = verify(sc, result.trajectory_m, result.b, result.A_s, sensing_security=sensing_security)
    status = result.status
    message = result.message
    if not v.ok:
        status = Status.FAILED
        message = (message + "; " if message else "") + "verification failed: " + "; ".join(
            v.reasons)
    return replace(result, status=status, verified=v.ok, message=message,
                   avg_secrecy_rate_bps_hz=v.avg_secrecy_rate_bps_hz,
                   secrecy_rate_bps_hz=v.secrecy_rate_bps_hz)
