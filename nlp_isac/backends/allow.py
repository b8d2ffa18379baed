"""Allow-lists of raw solver options: the names a user may pass to a solver, with their types
and ranges (`Num`, `Choice`): `IPOPT` (``options["ipopt"]``) and `CONIC` per cvxpy solver
(``options["beamforming"]["solver_options"]``), and their checks, called when the options are
validated and again where the options enter a solve (`nlp_isac.backends.ipopt.raw_options`,
`nlp_isac.backends.conic.solve`). No solver is imported here (the registry imports it).

A raw option reaches a solver only if its name is listed and its value fits: anything else
(an unknown name, a library or file path such as IPOPT's ``hsllib`` or SCS's
``write_data_filename``, a value out of range) is refused with a `ScenarioError` naming the
option, before any solve. Inputs: a mapping of raw options and the table of one solver.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
from collections.abc import Mapping
from typing import Any

from nlp_isac.core.errors import ScenarioError, echo

__all__ = ["CONIC", "IPOPT", "Choice", "Num", "check_allowed", "check_conic_options",
           "check_ipopt_options"]


@dataclasses.dataclass(frozen=True)
class Num:
    """A finite number (``integer``: an int) in ``[low, high]`` (``low_open``: ``(low, high]``)."""

    low: float = -math.inf
    high: float = math.inf
    integer: bool = False
    low_open: bool = False

    def problem(self, value: Any) -> str | None:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            return f"must be a number, got {type(value).__name__} {echo(value)}"
        if self.integer and not float(value).is_integer():
            return f"must be an integer, got {echo(value)}"
        v = float(value)
        if not math.isfinite(v):
            return f"must be finite, got {echo(value)}"
        below = v <= self.low if self.low_open else v < self.low
        if below or v > self.high:
            lo = "(" if self.low_open else "["
            return f"must be in {lo}{self.low:g}, {self.high:g}], got {echo(value)}"
        return None


@dataclasses.dataclass(frozen=True)
class Choice:
    """One of ``values`` (strings or booleans, compared exactly)."""

    values: tuple[Any, ...]

    def problem(self, value: Any) -> str | None:
        if any(value is v or (type(value) is type(v) and value == v) for v in self.values):
            return None
        return f"must be one of {', '.join(map(repr, self.values))}, got {echo(value)}"


def check_allowed(values: Mapping[str, Any], table: Mapping[str, Num | Choice],
                  where: str, solver: str) -> None:
    """Refuse any entry of ``values`` not in ``table`` or not fitting its rule.

    Raises
    ------
    ScenarioError
        ``<where>.<name>``: not an admitted option of ``solver`` (with the closest admitted
        name), or what is wrong with its value.
    """
    if not isinstance(values, Mapping):
        raise ScenarioError(where, f"must be a mapping of options, got {type(values).__name__}")
    for name, value in values.items():
        rule = table.get(name) if isinstance(name, str) else None
        if rule is None:
            close = difflib.get_close_matches(str(name), tuple(table), n=1, cutoff=0.6)
            fix = (f"did you mean {close[0]!r}? " if close else "") + (
                f"see docs/trust.md for the {len(table)} admitted names")
            raise ScenarioError(f"{where}.{str(name)[:40]}",
                                f"not an admitted option of {solver}", fix)
        problem = rule.problem(value)
        if problem is not None:
            raise ScenarioError(f"{where}.{name}", problem)


_IP_TOL = Num(0.0, math.inf, low_open=True)
_IP_COUNT = Num(0, 10**9, integer=True)
_YES_NO = Choice(("yes", "no"))
#: The raw IPOPT options a user may set (``options["ipopt"]``), with their admitted values:
#: tolerances, limits, the barrier strategy, scaling, the start point, printing, and
#: MUMPS as the only linear solver. Everything else is refused, in particular every option
#: naming a file or a library (``output_file``, ``option_file_name``, ``hsllib``,
#: ``pardisolib``, ...) and a negative ``obj_scaling_factor`` (maximizing instead).
IPOPT: dict[str, Num | Choice] = {
    **{k: _IP_TOL for k in ("tol", "dual_inf_tol", "constr_viol_tol", "compl_inf_tol",
                         "acceptable_tol", "acceptable_dual_inf_tol",
                         "acceptable_constr_viol_tol", "acceptable_compl_inf_tol",
                         "acceptable_obj_change_tol", "mu_init", "mu_min", "mu_max",
                         "max_cpu_time", "max_wall_time", "bound_push",
                         "bound_relax_factor", "warm_start_bound_push",
                         "warm_start_mult_bound_push", "warm_start_slack_bound_push",
                         "nlp_scaling_max_gradient", "obj_scaling_factor")},
    **{k: Num(0.0, 0.5, low_open=True) for k in ("bound_frac", "warm_start_bound_frac",
                                                   "warm_start_slack_bound_frac")},
    "mu_target": Num(0.0),
    **{k: _IP_COUNT for k in ("max_iter", "acceptable_iter", "max_soc",
                           "limited_memory_max_history", "watchdog_shortened_iter_trigger",
                           "max_refinement_steps", "min_refinement_steps")},
    "print_level": Num(0, 12, integer=True),
    "linear_solver": Choice(("mumps",)),
    "mu_strategy": Choice(("monotone", "adaptive")),
    "mu_oracle": Choice(("probing", "loqo", "quality-function")),
    "hessian_approximation": Choice(("exact", "limited-memory")),
    "nlp_scaling_method": Choice(("gradient-based", "none", "equilibration-based")),
    "fixed_variable_treatment": Choice(("make_parameter", "make_constraint",
                                        "relax_bounds")),
    **{k: _YES_NO for k in ("warm_start_init_point", "honor_original_bounds",
                            "mehrotra_algorithm", "expect_infeasible_problem",
                            "start_with_resto", "check_derivatives_for_naninf", "sb")},
}


_TOL = Num(0.0, 1.0, low_open=True)
_COUNT = Num(1, 10**9, integer=True)
_BOOL = Choice((True, False))
_POSITIVE = Num(0.0, low_open=True)
#: The keyword arguments of a cvxpy solve a user may pass, per solver (settings of Clarabel
#: and SCS: tolerances, iteration and time limits, regularization, scaling, warm start).
#: Refused: ``solver`` (chosen by ``BeamformingOptions.solver``), ``verbose`` (solver logs
#: would break ``--json``), any file (SCS's ``write_data_filename``), any unknown name.
CONIC: dict[str, dict[str, Num | Choice]] = {
    "clarabel": {
        "warm_start": _BOOL, "max_iter": _COUNT, "time_limit": _POSITIVE,
        **{k: _TOL for k in ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_infeas_abs",
                             "tol_infeas_rel", "tol_ktratio", "reduced_tol_gap_abs",
                             "reduced_tol_gap_rel", "reduced_tol_feas",
                             "reduced_tol_infeas_abs", "reduced_tol_infeas_rel",
                             "reduced_tol_ktratio", "max_step_fraction",
                             "static_regularization_constant",
                             "static_regularization_proportional",
                             "dynamic_regularization_eps", "dynamic_regularization_delta",
                             "iterative_refinement_reltol", "iterative_refinement_abstol",
                             "equilibrate_min_scaling")},
        "equilibrate_max_scaling": Num(1.0), "equilibrate_max_iter": Num(0, 10**6, True),
        "iterative_refinement_max_iter": Num(0, 10**6, True),
        "iterative_refinement_stop_ratio": _POSITIVE,
        **{k: _BOOL for k in ("equilibrate_enable", "static_regularization_enable",
                              "dynamic_regularization_enable", "iterative_refinement_enable",
                              "presolve_enable")},
    },
    "scs": {
        "warm_start": _BOOL, "max_iters": _COUNT, "time_limit_secs": _POSITIVE,
        **{k: _TOL for k in ("eps_abs", "eps_rel", "eps_infeas")},
        "alpha": Num(0.0, 2.0, low_open=True), "scale": _POSITIVE, "rho_x": _POSITIVE,
        "acceleration_lookback": Num(-10**4, 10**4, True),
        "acceleration_interval": Num(1, 10**4, True),
        **{k: _BOOL for k in ("adaptive_scale", "normalize", "use_indirect")},
    },
}


def check_ipopt_options(values: Any, where: str = "options.ipopt") -> None:
    """Refuse a raw IPOPT option not in `IPOPT` or out of its range, before any solve."""
    check_allowed(values, IPOPT, where, "IPOPT")


def check_conic_options(solver: str, solver_options: Any,
                        where: str = "options.beamforming.solver_options") -> None:
    """Refuse a cvxpy keyword argument not in ``CONIC[solver]`` or out of its range."""
    check_allowed(solver_options, CONIC[solver], where, {"clarabel": "Clarabel"}.get(
        solver, solver.upper()))
