"""One result type for every method, one status vocabulary and the one shape of a design.

A design is ``rho`` (N, 2) m, ``b`` (N, K, M) complex sqrt(W) (the K users' beams; K = 1 for
the paper) and ``A_s`` (N, M, M) complex W, dense or held by its factor
(`nlp_isac.core.covariance.CovarianceFactor`, A_s = V V^H: the joint NLP's designs above
`nlp_isac.core.constants.LARGE_M` antennas). `beams` is the one place a beam array is brought
to (N, K, M): a (N, M) array is one user's beam (the form the single-user steps work in),
so K = 1 designs keep their numbers; `single_beam` is the way back for those steps. What
"verified" means is the independent verifier's (`nlp_isac.model.verify`), at the relative
tolerance `VERIFY_RTOL`.
"""

from __future__ import annotations

import enum
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nlp_isac.core.covariance import CovarianceFactor
from nlp_isac.core.history import SolverHistory
from nlp_isac.core.scenario import Scenario

#: Relative feasibility tolerance of the verifier.
VERIFY_RTOL = 1e-6
#: The warning of the deprecated Python name ``avg_secrecy_rate_bps_hz`` (of `Result` and
#: `nlp_isac.model.verify.Verification`; ``{}``: the class).
DEPRECATED_RATE_NAME = ("{}.avg_secrecy_rate_bps_hz is deprecated: use .objective (the same "
                        "value; files keep the name avg_secrecy_rate_bps_hz)")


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
    as K = 1, `beams`) and ``A_s`` (N, M, M) complex (a `CovarianceFactor` stays one, its
    V complex).

    Raises
    ------
    ValueError
        Naming the expected and the given shapes.
    """
    N, M, K = sc.slots, sc.antennas, sc.n_users
    rho = np.array(rho, dtype=float)
    b = np.asarray(b, dtype=complex)
    b = b[:, None, :] if b.ndim == 2 and K == 1 else b
    A = CovarianceFactor(np.asarray(A.V, dtype=complex)) if isinstance(A, CovarianceFactor) \
        else np.asarray(A, dtype=complex)
    if rho.shape != (N, 2) or b.shape != (N, K, M) or A.shape != (N, M, M):
        raise ValueError(f"expected trajectory {(N, 2)}, b {(N, K, M)}, A_s {(N, M, M)}; "
                         f"got {rho.shape}, {b.shape}, {A.shape}")
    return rho, b, A


@dataclass(repr=False)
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
    A_s : (N, M, M) complex, or a `CovarianceFactor`
        Above `nlp_isac.core.constants.LARGE_M` antennas the joint NLP's design holds its
        factor V (N, M, R), the one source of truth: ``A_s[n]`` forms slot n's M x M matrix,
        ``numpy.asarray(A_s)`` every slot's (N M^2 complex: 403 MB at N = 24, M = 1024),
        on demand; `nlp_isac.core.covariance` reads either form without forming it.
    objective_history : (I,) float
        Verified average secrecy rate after each outer iteration, bps/Hz.
    stats : dict
        ``solve_time_s``, ``iterations``, ``solver`` and method-specific timings.
    verified : bool
    message : str
        Why it stopped, or why verification failed.
    history : list of dict
        Per-iteration records (method-specific).
    solver_history : SolverHistory
        Every solver call of the solve, a row per IPOPT iteration and per conic solve
        (`nlp_isac.core.history`).
    objective : float
        The average secrecy rate of the design, bps/Hz, as recomputed by the verifier (NaN
        before verification). Files store it under the name that carries its unit,
        ``avg_secrecy_rate_bps_hz`` (the HDF5 attribute of a design, the CSV and JSON
        column); ``Result.avg_secrecy_rate_bps_hz`` is a deprecated alias of this field.
    secrecy_rate_bps_hz : (N,) float
        The verifier's per-slot secrecy rate (summed over the users), bps/Hz.
    """

    scheme: str
    method: str
    status: Status
    trajectory_m: np.ndarray
    b: np.ndarray
    A_s: np.ndarray | CovarianceFactor
    objective_history: np.ndarray
    stats: dict[str, Any] = field(default_factory=dict)
    verified: bool = False
    message: str = ""
    history: list[dict[str, Any]] = field(default_factory=list)
    objective: float = float("nan")
    secrecy_rate_bps_hz: np.ndarray = field(default_factory=lambda: np.zeros(0))
    solver_history: SolverHistory = field(default_factory=SolverHistory.empty)

    def __post_init__(self) -> None:
        if np.ndim(self.b) == 2:
            self.b = beams(self.b)

    @property
    def beam(self) -> np.ndarray:
        """The one user's beam (N, M) of a single-user design (`single_beam`)."""
        return single_beam(self.b)

    @property
    def avg_secrecy_rate_bps_hz(self) -> float:
        """Deprecated alias of `objective` (the name the files store it under)."""
        warnings.warn(DEPRECATED_RATE_NAME.format(type(self).__name__), DeprecationWarning,
                      stacklevel=2)
        return self.objective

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

    def __repr__(self) -> str:
        """A few lines, as `scipy.optimize.OptimizeResult` prints: what, how it ended, the value."""
        N, K, M = np.shape(beams(self.b)) if np.ndim(self.b) >= 2 else (0, 0, 0)
        check = "verified" if self.verified else "NOT verified"
        lines = [f"Result({self.scheme} / {self.method}): {self.status}, {check}",
                 f"  objective: {self.objective:.6g} bps/Hz",
                 f"  design: {N} slots, {K} user(s), {M} antennas",
                 f"  iterations: {self.iterations}, solve time: {self.solve_time_s:.3g} s"]
        if len(self.solver_history):
            lines.append(f"  solver history: {self.solver_history!r}")
        if self.message:
            first = self.message.splitlines()[0]
            lines.append("  message: " + (first if len(first) <= 90 else first[:87] + "..."))
        return "\n".join(lines)

    def _repr_html_(self) -> str:
        """The short repr for notebooks."""
        import html

        return "<pre>" + html.escape(repr(self)) + "</pre>"

    def to_xarray(self) -> Any:
        """The design as an `xarray.Dataset` with named dimensions and units.

        Dimensions ``slot`` (N), ``user`` (K), ``antenna`` and ``antenna_col`` (M), ``xy`` (2),
        ``iteration`` and ``history_row`` (the solver history's columns, ``solver_<column>``);
        a factored design has ``A_s_factor`` (slot, antenna, sensing_rank), sqrt(W), with
        A_s = V V^H, instead of the dense ``A_s``; attributes scheme, method, status,
        verified, objective and the scalar stats. Needs xarray (``pip install xarray``).
        """
        try:
            import xarray as xr
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("Result.to_xarray needs xarray: pip install xarray") from exc
        b = beams(self.b)
        data = {
            "trajectory_m": (("slot", "xy"), np.asarray(self.trajectory_m), {"units": "m"}),
            "b": (("slot", "user", "antenna"), b, {"units": "sqrt(W)"}),
            **({"A_s_factor": (("slot", "antenna", "sensing_rank"), self.A_s.V,
                               {"units": "sqrt(W)"})} if isinstance(self.A_s, CovarianceFactor)
               else {"A_s": (("slot", "antenna", "antenna_col"), np.asarray(self.A_s),
                             {"units": "W"})}),
            "objective_history": (("iteration",), np.asarray(self.objective_history, float),
                                  {"units": "bps/Hz"})}
        for name, values in self.solver_history.columns().items():
            data[f"solver_{name}"] = (("history_row",), values, {})
        if np.size(self.secrecy_rate_bps_hz) == b.shape[0]:
            data["secrecy_rate_bps_hz"] = (("slot",), np.asarray(self.secrecy_rate_bps_hz),
                                           {"units": "bps/Hz"})
        scalars = {k: v for k, v in self.stats.items()
                   if isinstance(v, (bool, int, float, str)) and not isinstance(v, np.generic)}
        attrs = {"scheme": self.scheme, "method": self.method, "status": str(self.status),
                 "verified": int(self.verified), "objective_bps_hz": float(self.objective),
                 "message": self.message, **{f"stats_{k}": (int(v) if isinstance(v, bool) else v)
                                             for k, v in scalars.items()}}
        coords = {"xy": ["x", "y"], "slot": np.arange(b.shape[0]), "user": np.arange(b.shape[1])}
        return xr.Dataset({k: xr.Variable(*v) for k, v in data.items()}, coords=coords,
                          attrs=attrs)
