"""Reference values of the tests by cvxpy, solved to high accuracy and checked in their own
right before anything is compared with them.

A default solve is not a reference: Clarabel 0.11 returns ``optimal_inaccurate`` on the f(t)
SDP of `test_globalopt` with its constraints violated by 7.7e-6 (and a value 1.9e-5 above
the optimum, above the project's rigorous bound), whatever its tolerances. `solve` therefore
asks SCS for eps 1e-10 first (splitting conic solver: slow but accurate on these small
SDPs), then Clarabel with tight tolerances, and keeps the first answer whose status is
``optimal`` and whose largest constraint violation, recomputed by cvxpy from the returned
point, is at most `VIOLATION_TOL`; it fails the test otherwise.

The constraints of a reference problem must be written at scale O(1) (each divided by its
threshold): `VIOLATION_TOL` and `RTOL` are relative to that.
"""

from __future__ import annotations

import warnings

import cvxpy as cp
import numpy as np

#: SCS's absolute and relative tolerance (its residuals and duality gap, scaled).
SCS_EPS = 1e-10
#: Clarabel's gap and feasibility tolerances, the fallback's.
CLARABEL_TOL = 1e-10
#: Largest constraint violation a reference may have (constraints at scale O(1)); SCS at
#: eps 1e-10 measured 1e-14 to 4e-10 on the tests' problems.
VIOLATION_TOL = 1e-8
#: Relative accuracy of a reference's value, for the tolerances of the comparisons: the value
#: of a point with violations v moves by about (dual multiplier) x v, multipliers O(value) in
#: the scaled problems, so VIOLATION_TOL; measured: SCS's f(t) values lie 1e-10 to 1.4e-9
#: below the project's rigorous upper bounds (`test_globalopt`).
RTOL = 1e-8

ATTEMPTS: tuple[tuple[str, dict], ...] = (
    ("SCS", {"eps_abs": SCS_EPS, "eps_rel": SCS_EPS, "max_iters": 1_000_000}),
    ("CLARABEL", {"tol_gap_abs": CLARABEL_TOL, "tol_gap_rel": CLARABEL_TOL,
                  "tol_feas": CLARABEL_TOL, "max_iter": 500}),
)


def violation(prob: cp.Problem) -> float:
    """Largest violation of any constraint of ``prob`` at its current point (cvxpy's own
    `Constraint.violation`, recomputed from the variables' values); inf without a point."""
    worst = 0.0
    for c in prob.constraints:
        v = c.violation()
        if v is None:
            return float("inf")
        v = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(v)):
            return float("inf")
        worst = max(worst, float(np.max(v, initial=0.0)))
    return worst


def solve(prob: cp.Problem) -> float:
    """The value of ``prob`` from the first solver of `ATTEMPTS` whose answer is ``optimal``
    with every constraint met to `VIOLATION_TOL`; fails (AssertionError, naming each
    attempt's status and violation) when none is."""
    tried = []
    for solver, options in ATTEMPTS:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)   # "Solution may be inaccurate"
                prob.solve(solver=solver, **options)
        except cp.error.SolverError as exc:
            tried.append(f"{solver}: {exc}")
            continue
        v = violation(prob) if prob.status == cp.OPTIMAL else float("inf")
        if prob.status == cp.OPTIMAL and v <= VIOLATION_TOL:
            return float(prob.value)
        tried.append(f"{solver}: status {prob.status}, violation {v:.3g}")
    raise AssertionError("no trustworthy reference: " + "; ".join(tried))
