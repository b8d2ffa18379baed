"""The conic backend: cvxpy's solvers behind one call, their settings, retries and status map.

The steps build their cvxpy problems once per shape, with Parameters (DPP), and call `solve`
with a solver name of `SOLVERS`; it returns the `nlp_isac.core.result.Status` (`STATUS_MAP`),
the solver's own time and cvxpy's status, and turns a solver exception into SOLVER_ERROR.
`SOLVER_DEFAULTS` holds each solver's settings and constraint tightening; `attempts` is the
chain of settings a subproblem the solver gave up on goes down (the step's own solver, then
Clarabel regularized more, then the other solver), and `first_solved` runs it.
`clarabel_batch` solves programs of one shape given as conic data (q, A, b, cones), each
with a fresh Clarabel solver, without cvxpy (the SDR step's slots: no compilation).

`solve` passes only the keyword arguments of `nlp_isac.backends.allow.CONIC` (checked also
when the options are validated, before any solve).

Imports only `nlp_isac.core` (and the backends' `allow`).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any, NamedTuple

import cvxpy as cp
import numpy as np

from nlp_isac.backends import history
from nlp_isac.backends.allow import check_conic_options
from nlp_isac.core.constants import FEAS_MARGIN
from nlp_isac.core.result import Status

__all__ = ["CLARABEL_RETRY_OPTIONS", "CLARABEL_SDP_OPTIONS", "CLARABEL_STATUS", "SOLVERS",
           "SOLVER_DEFAULTS", "STATUS_MAP", "ConicSolve", "attempts", "clarabel_batch",
           "csc_parts", "first_solved", "set_value", "solve", "users_sdp_options"]

#: Per-solver defaults: the relative tightening of the constraints must exceed the solver's
#: feasibility accuracy so that its solutions pass the verifier (relative 1e-6).
SOLVER_DEFAULTS: dict[str, dict[str, Any]] = {
    # warm_start=False: cvxpy would otherwise update the previous Clarabel solver in place,
    # whose result differs in the last digits from a fresh one, so a design would depend on
    # what the process solved before (and a resumed sweep would not reproduce a fresh one)
    "clarabel": {"margin": FEAS_MARGIN, "solver_options": {"warm_start": False}},
    # no warm start: cvxpy would start SCS from the previous SCA subproblem's solution,
    # which at these tolerances leaves points that fail the feasibility re-check
    "scs": {"margin": 3e-5, "solver_options": {"eps_abs": 3e-6, "eps_rel": 3e-6,
                                                "max_iters": 20000, "warm_start": False}},
}

#: Clarabel's settings for a slot it gave up on: its KKT system regularized more (static
#: regularization 1e-6, default 1e-8). At the slot of the eavesdropper at (300, 540) in the
#: paper's scenario, with the floor (13c) and the cap (13d) nearly the same functional, Clarabel
#: stalls at the default at a gap of 1e-3 ("insufficient progress"), while 1e-7 to 1e-6 solve
#: it in under 20 iterations (1e-6 the closest to SCS at 1e-10: 1e-8 in the objective);
#: turning equilibration off or widening its bounds, shorter steps or more iterative refinement
#: did not (the slot is not badly scaled: its constraints are O(1) as they are).
CLARABEL_RETRY_OPTIONS: dict[str, Any] = {"static_regularization_constant": 1e-6}

#: Clarabel's settings for the K-user per-slot SDPs (`users_sdp_options`): without iterative
#: refinement of its KKT solves. Their five dense PSD blocks (2r x 2r each) made the
#: refinement's residuals a third of every solve: 236 solves of the straight flight at K = 4,
#: M = 8 took 19 s instead of 28, to the same design (7.3188960 bps/Hz both, 1e-7 apart);
#: Clarabel still stops at its own tolerances, checked on the true residuals.
CLARABEL_SDP_OPTIONS: dict[str, Any] = {"iterative_refinement_enable": False}

#: The conic solvers by option name (``BeamformingOptions.solver``,
#: ``TrajectoryScaOptions.solver``).
SOLVERS = {"clarabel": "CLARABEL", "scs": "SCS"}
#: cvxpy's problem status -> `nlp_isac.core.result.Status` (any other: SOLVER_ERROR).
STATUS_MAP = {
    cp.OPTIMAL: Status.CONVERGED,
    cp.OPTIMAL_INACCURATE: Status.ACCEPTABLE,
    cp.INFEASIBLE: Status.INFEASIBLE,
    cp.INFEASIBLE_INACCURATE: Status.INFEASIBLE,
    cp.UNBOUNDED: Status.SOLVER_ERROR,
    cp.UNBOUNDED_INACCURATE: Status.SOLVER_ERROR,
    cp.USER_LIMIT: Status.ITERATION_LIMIT,
}


#: Clarabel's own status -> `Status`, as cvxpy maps it (`STATUS_MAP`; any other: SOLVER_ERROR).
CLARABEL_STATUS = {
    "Solved": Status.CONVERGED,
    "AlmostSolved": Status.ACCEPTABLE,
    "PrimalInfeasible": Status.INFEASIBLE,
    "AlmostPrimalInfeasible": Status.INFEASIBLE,
    "MaxIterations": Status.ITERATION_LIMIT,
    "MaxTime": Status.ITERATION_LIMIT,
}


class ConicSolve(NamedTuple):
    """What one `solve` gives: the mapped status, the solver's own seconds and cvxpy's status
    (``"solver error"`` when the solver raised)."""

    status: Status
    solve_time_s: float
    cvxpy_status: str

    @property
    def solved(self) -> bool:
        return self.status in (Status.CONVERGED, Status.ACCEPTABLE)


def set_value(param: cp.Parameter, value: Any) -> None:
    """Load ``value`` into the Parameter ``param`` of a problem built once: a real array of
    its shape, stored as it is when the parameter has no attribute (sign, symmetry) to
    check. cvxpy's own setter projects every value onto the attributes and compares the two
    (``np.allclose``), about 0.6 ms a call: 16 s of an 82 s straight flight with two error
    disks, whose one-slot problems take 76 values a solve. A parameter with attributes goes
    through the setter.

    Raises
    ------
    ValueError
        A value of another shape, or a complex one.
    """
    arr = np.asarray(value)
    if arr.shape != param.shape or np.iscomplexobj(arr):
        raise ValueError(f"value of shape {arr.shape} ({arr.dtype}) for parameter "
                         f"{param.name()} of shape {param.shape} (real)")
    if param.num_attributes:
        param.value = arr
    else:
        param.save_value(arr.astype(float, copy=False))


def solve(problem: cp.Problem, solver: str, solver_options: dict[str, Any]) -> ConicSolve:
    """Solve ``problem`` with the conic solver ``solver`` (a key of `SOLVERS`) and keyword
    arguments ``solver_options`` (admitted by `nlp_isac.backends.allow.check_conic_options`);
    inaccuracy is reported through the status."""
    check_conic_options(solver, solver_options)
    try:
        # inaccuracy is reported through the status; cvxpy's evaluation of the objective
        # at an inaccurate point (a log of a slightly negative argument) is not ours to tell
        with warnings.catch_warnings(), np.errstate(invalid="ignore", divide="ignore"):
            warnings.simplefilter("ignore", UserWarning)
            problem.solve(solver=SOLVERS[solver], **solver_options,
                          **({"verbose": True} if history.solver_logs() else {}))
    except cp.error.SolverError:
        history.record_conic(solver, "conic", None, None, Status.SOLVER_ERROR.value)
        return ConicSolve(Status.SOLVER_ERROR, 0.0, "solver error")
    stats = problem.solver_stats
    t = float(stats.solve_time or 0.0) if stats is not None else 0.0
    status = STATUS_MAP.get(problem.status, Status.SOLVER_ERROR)
    history.record_conic(solver, "conic", getattr(stats, "num_iters", None), problem.value,
                         status.value)
    return ConicSolve(status, t, str(problem.status))


def clarabel_batch(q: np.ndarray, A: np.ndarray, b: np.ndarray,
                   cones: list[tuple[str, int]], solver_options: dict[str, Any]
                   ) -> tuple[list[Status], np.ndarray, float]:
    """S linear conic programs of one shape, each its own fresh Clarabel solve:
    ``min q_k^T x`` s.t. ``A_k x + s = b_k``, ``s`` in the cones.

    Parameters
    ----------
    q : (S, n), A : (S, m, n), b : (S, m) float
    cones : list of (kind, size)
        In row order: ``("nonneg", k)``, ``("exp", 1)`` (3 rows: ``y exp(x / y) <= z``),
        ``("psd", K)`` (K (K + 1) / 2 rows: the upper triangle by columns, off-diagonal
        entries scaled by sqrt 2).
    solver_options : dict
        Clarabel settings as for `solve` (checked); ``warm_start`` is cvxpy's and ignored:
        every solve starts cold, so a result never depends on what was solved before.
        A limit (``max_iter``, ``time_limit``) applies to each program.

    Returns
    -------
    status per program, x (S, n) (NaN where not solved), Clarabel's seconds (sum)

    A program with a non-finite entry is not solved (SOLVER_ERROR: Clarabel would read an
    infinite ``b`` as no bound), nor is a solution with one kept (SOLVER_ERROR).
    """
    import clarabel
    import scipy.sparse as sp

    check_conic_options("clarabel", solver_options)
    settings = clarabel.DefaultSettings()
    settings.verbose = history.solver_logs()
    for key, value in solver_options.items():
        if key != "warm_start":
            setattr(settings, key, value)
    kinds = {"nonneg": clarabel.NonnegativeConeT, "exp": lambda _: clarabel.ExponentialConeT(),
             "psd": clarabel.PSDTriangleConeT}
    K = [kinds[kind](size) for kind, size in cones]
    S, m, n = A.shape
    P = sp.csc_matrix((n, n))
    columns = csc_parts(A)
    x = np.full((S, n), np.nan)
    statuses = []
    seconds = 0.0
    finite = np.isfinite(q).all(axis=1) & np.isfinite(A).all(axis=(1, 2)) \
        & np.isfinite(b).all(axis=1)
    for k in range(S):
        if not finite[k]:
            statuses.append(Status.SOLVER_ERROR)
            history.record_conic("clarabel", "conic", None, None, Status.SOLVER_ERROR.value)
            continue
        A_k = sp.csc_matrix(columns[k], shape=(m, n))
        sol = clarabel.DefaultSolver(P, q[k], A_k, b[k], K, settings).solve()
        st = CLARABEL_STATUS.get(str(sol.status), Status.SOLVER_ERROR)
        seconds += float(sol.solve_time)
        xk = np.asarray(sol.x, dtype=float)
        if st in (Status.CONVERGED, Status.ACCEPTABLE):
            if np.all(np.isfinite(xk)):
                x[k] = xk
            else:
                st = Status.SOLVER_ERROR
        statuses.append(st)
        history.record_conic("clarabel", "conic", int(sol.iterations), sol.obj_val, st.value)
    return statuses, x, seconds


def csc_parts(A: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``(data, indices, indptr)`` of each matrix of the stack A (S, m, n) in compressed
    sparse column form, as ``scipy.sparse.csc_matrix(A[k])`` stores it (the nonzeros of each
    column in row order; a zero, also -0.0, is not stored), for the whole stack at once."""
    S, m, n = A.shape
    At = np.ascontiguousarray(np.swapaxes(A, 1, 2))          # (S, n, m): column-major order
    kk, cc, rr = np.nonzero(At)                              # sorted by (k, column, row)
    data = At[kk, cc, rr]
    per_column = np.bincount(kk * n + cc, minlength=S * n).reshape(S, n)
    indptr = np.zeros((S, n + 1), dtype=np.int32)
    np.cumsum(per_column, axis=1, out=indptr[:, 1:])
    ends = np.cumsum(indptr[:, -1])
    starts = ends - indptr[:, -1]
    rows = rr.astype(np.int32)
    return [(data[a:e], rows[a:e], indptr[k]) for k, (a, e) in enumerate(zip(starts, ends,
                                                                              strict=True))]


def users_sdp_options(solver: str) -> dict[str, Any]:
    """The first attempt's solver options of a K-user per-slot SDP (`SOLVER_DEFAULTS`, and
    for Clarabel `CLARABEL_SDP_OPTIONS`)."""
    options = dict(SOLVER_DEFAULTS[solver]["solver_options"])
    if solver == "clarabel":
        options.update(CLARABEL_SDP_OPTIONS)
    return options


def attempts(solver: str, solver_options: dict[str, Any], margin: float
                  ) -> list[tuple[str, str, dict[str, Any], float]]:
    """The solves of one subproblem (an SDR slot on its own, once its N-slot subproblem
    failed), in order:
    (what, solver, solver options, tightening). The first is the step's own solver and
    settings; then Clarabel with `CLARABEL_RETRY_OPTIONS` and the other conic solver at its
    defaults (each solver at its own tightening, `SOLVER_DEFAULTS`)."""
    clarabel = SOLVER_DEFAULTS["clarabel"]
    own = "as asked"
    if solver == "clarabel":
        return [(own, solver, solver_options, margin),
                ("with Clarabel regularized more", "clarabel",
                 {**solver_options, **CLARABEL_RETRY_OPTIONS}, margin),
                ("with the other conic solver", "scs", SOLVER_DEFAULTS["scs"]["solver_options"],
                 SOLVER_DEFAULTS["scs"]["margin"])]
    return [(own, solver, solver_options, margin),
            ("with the other conic solver", "clarabel", clarabel["solver_options"],
             clarabel["margin"]),
            ("with Clarabel regularized more", "clarabel",
             {**clarabel["solver_options"], **CLARABEL_RETRY_OPTIONS}, clarabel["margin"])]


def first_solved(tried: list[tuple[str, str, dict[str, Any], float]],
                 run: Callable[[str, dict[str, Any], float], tuple[Status, Any]]
                 ) -> tuple[str | None, Status | None, Any]:
    """Go down the chain ``tried`` (of `attempts`) until one solves.

    ``run(solver, solver_options, tightening) -> (status, solution or None)``. Returns (what
    solved it or None, the status of the last failed attempt or None, the solution or None);
    an INFEASIBLE status ends the chain (a certificate: no other settings will help).
    """
    failed: Status | None = None
    for what, name, options, tightening in tried:
        st_n, out = run(name, options, tightening)
        if out is not None:
            return what, failed, out
        failed = st_n
        if st_n is Status.INFEASIBLE:  # a certificate: no other settings will help
            break
    return None, failed, None
