"""The entry point: `solve` one scheme, `solve_schemes` several, after `check_inputs`.

Importing this module registers every method of the toolkit (`nlp_isac.methods.toolkit`: a
static table whose solver code is imported on a method's first run), so `methods` here is the
whole table, and this module imports neither cvxpy nor casadi. `check_inputs` refuses,
before anything is solved, what no method can solve (unknown names, bad options, sizes,
thresholds no design meets, features a method lacks); `solve` then runs the method through
`nlp_isac.methods.registry.run_method`, which verifies every result.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from nlp_isac.core.errors import ScenarioError, echo
from nlp_isac.core.features import FEATURES, in_order
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import (
    SCHEMES,
    check_scheme_scenario,
    did_you_mean,
    scheme_spec,
    solve_order,
    warm_start_for,
)
from nlp_isac.methods import toolkit  # noqa: F401  (registers the toolkit's methods)
from nlp_isac.methods.registry import (
    Progress,
    check_features,
    methods,
    run_method,
    validate_options,
)
from nlp_isac.model import energy, secrecy, uncertainty
from nlp_isac.planning import initial

__all__ = ["DEFAULT_METHODS", "SCHEMES", "Skip", "check_inputs", "check_scheme_thresholds",
           "check_uncertainty", "default_method", "infeasible_result", "methods", "select",
           "skip", "solve", "solve_schemes", "why_not", "without_refused"]


def check_uncertainty(sc: Scenario) -> None:
    """Refuse a scenario in which a user's worst-case secrecy is zero in every slot: an
    eavesdropper disk that contains a user's position (the eavesdropper may stand on it)."""
    inside = np.flatnonzero(uncertainty.contains_user(sc))
    if inside.size:
        j = int(inside[0])
        gaps = np.linalg.norm(sc.users - sc.eavesdroppers[j], axis=1)
        k = int(np.argmin(gaps))
        gap = float(gaps[k])
        who = "user_m" if sc.n_users == 1 else f"user {k + 1} of user_m"
        raise ScenarioError(
            "eavesdropper_error_m",
            f"eavesdropper {j + 1}'s disk (radius {sc.error_m[j]:g} m) contains {who} "
            f"({gap:.3g} m away): the eavesdropper may stand where the user is, so the "
            "user's worst-case secrecy rate is 0 in every slot whatever the design",
            f"use a radius below {gap:.3g} m, or move the user or the eavesdropper")


@dataclass(frozen=True)
class Skip:
    """A requested (scheme, method) pair that is not solved: why, and the methods of the
    table that would solve the scheme on this scenario."""

    scheme: str
    method: str
    reason: str
    able: tuple[str, ...]
    fix: str = ""

    @property
    def detail(self) -> str:
        """The reason and the fix."""
        fix = self.fix or (f"method {' or '.join(self.able)} solves it" if self.able
                           else "no method solves it on this scenario yet")
        return f"{self.reason}; {fix}"

    def __str__(self) -> str:
        verb = "skip" if " and " in self.method else "skips"
        return f"{self.method} {verb} {self.scheme}: {self.detail}"


def why_not(sc: Scenario, scheme: str, method: str) -> str | None:
    """Why registered ``method`` cannot solve ``scheme`` on ``sc`` (it does not take the
    scheme, or lacks a feature the scenario needs), or None when it can; the one rule every
    subcommand applies (`select`, the sweep's `SweepConfig.applicability`)."""
    entry = methods()[method]
    if scheme not in entry.schemes:
        return f"method {method!r} does not apply to {scheme!r}"
    lacking = in_order(sc.features - entry.features_for(scheme_spec(scheme)))
    if lacking:
        field = FEATURES[lacking[0]].asked_by(sc) or lacking[0]
        return (f"method {method!r} does not support {lacking[0].replace('_', ' ')} "
                f"(asked for by {field}) for {scheme}")
    return None


#: The default method of ``run``, in order of preference: the paper's AO, then the AO with
#: the IPOPT trajectory step, which honours error disks and energy budgets for every scheme.
DEFAULT_METHODS = ("ao", "ao_ipopt")


def default_method(sc: Scenario, schemes: Iterable[str]) -> tuple[str, str | None]:
    """The method a command runs when none is named: the first of `DEFAULT_METHODS` that
    solves every requested scheme on ``sc`` (`why_not`), else the one that solves the most;
    and why ``ao`` was passed over (None when it is ``ao``)."""
    if not sc.features:   # the paper's problem: ao (and no method's code loaded to say so)
        return DEFAULT_METHODS[0], None
    names = [n for n in dict.fromkeys(schemes) if n in SCHEMES]
    served = {m: sum(why_not(sc, n, m) is None for n in names) for m in DEFAULT_METHODS}
    best = max(DEFAULT_METHODS, key=lambda m: (served[m], -DEFAULT_METHODS.index(m)))
    if best == DEFAULT_METHODS[0]:
        return best, None
    reason = next(why for n in names
                  if (why := why_not(sc, n, DEFAULT_METHODS[0])) is not None)
    return best, reason


def skip(sc: Scenario, scheme: str, method: str) -> Skip | None:
    """The `Skip` of the pair, with the methods that can solve the scheme; None if none."""
    reason = why_not(sc, scheme, method)
    if reason is None:
        return None
    able = tuple(m for m in methods() if why_not(sc, scheme, m) is None)
    return Skip(scheme, method, reason, able)


def select(sc: Scenario, schemes: Iterable[str], chosen: Iterable[str], *,
           explicit: bool) -> tuple[dict[str, list[str]], list[Skip]]:
    """The one rule for schemes a method cannot solve: per method of ``chosen``, the
    requested schemes it solves on ``sc``, and a `Skip` for every other pair (told on
    stderr by the commands, one line each).

    Raises
    ------
    ScenarioError
        ``--schemes`` when a scheme asked for ``explicit``-ly is solved by none of the
        chosen methods, or when no pair is left at all; naming the methods that can.
    """
    sc = sc.without_duplicates()
    names = list(dict.fromkeys(schemes))
    for name in names:
        scheme_spec(name)
    table = methods()
    for m in chosen:
        if m not in table:
            raise ScenarioError("--method", f"unknown method {echo(m)}",
                                did_you_mean(m, tuple(table)))
    out: dict[str, list[str]] = {m: [] for m in dict.fromkeys(chosen)}
    skipped: list[Skip] = []
    for m in out:
        for name in names:
            sk = skip(sc, name, m)
            if sk is None:
                out[m].append(name)
            else:
                skipped.append(sk)
    for name in names:
        if not any(name in v for v in out.values()) and (explicit or len(names) == 1):
            sk = next(k for k in skipped if k.scheme == name)
            fix = (f"use method {' or '.join(sk.able)}" if sk.able else
                   f"leave {name} out of --schemes: no method solves it on this scenario")
            raise ScenarioError("--schemes", f"{name} is solved by none of the methods "
                                f"{', '.join(out)} ({sk.reason})", fix)
    if not any(out.values()):
        raise ScenarioError("--schemes", "none of the schemes is solved by the methods "
                            f"{', '.join(out)}", "; ".join(str(k) for k in skipped[:1]))
    return {m: v for m, v in out.items() if v}, skipped


def check_inputs(sc: Scenario, schemes: Iterable[str], method: str = "ao",
                 options: Mapping[str, Any] | None = None) -> None:
    """Validate scheme and method names, the options and the thresholds of every scheme,
    before solving.

    Raises
    ------
    ScenarioError
        Naming the field (``--schemes``, ``--method``, ``options.<section>.<key>``,
        ``gamma_t``/``gamma_e``) and the fix.
    """
    sc = sc.without_duplicates()  # what the methods solve (see `solve`)
    schemes = list(schemes)
    _check_size(sc, schemes, method, options)
    table = methods()
    validate_options(method, options)
    if method not in table:
        raise ScenarioError("--method", f"unknown method {echo(method)}",
                            did_you_mean(method, tuple(table)))
    check_uncertainty(sc)
    for name in schemes:
        spec = scheme_spec(name)
        check_scheme_scenario(spec, sc)  # e.g. zero forcing with more users than antennas
        if name not in table[method].schemes:
            raise ScenarioError("--method", f"method {method!r} does not apply to {name!r}",
                                "applies to " + ", ".join(table[method].schemes))
        check_features(sc, method, name)
        check_scheme_thresholds(sc, name)


#: The methods that build no N-slot cvxpy problem (the joint NLP from its per-slot SDR start):
#: the size guard's ``"nlp"`` path (`nlp_isac.planning.initial.size_estimate`).
NLP_PATH_METHODS = frozenset({"joint_nlp", "joint_nlp_cold"})


def _check_size(sc: Scenario, schemes: Iterable[str], method: str | None = None,
                options: Mapping[str, Any] | None = None) -> None:
    """The size guard for what these schemes' path allocates with ``method`` (None: the AO's,
    the largest) and its ``options`` (a joint NLP asked for one N-slot SDR start,
    ``beamforming.per_slot = false``, builds the AO's problem), before anything else runs."""
    per_slot = dict(dict(options or {}).get("beamforming") or {}).get("per_slot", True)
    nlp = method in NLP_PATH_METHODS and per_slot is not False
    initial.check_size(sc, {SCHEMES[n].beam for n in schemes if n in SCHEMES}
                       or initial.ALL_BEAMS, path="nlp" if nlp else "ao")


def check_scheme_thresholds(sc: Scenario, name: str) -> None:
    """Refuse scheme ``name`` when no design of it meets the scenario's thresholds or energy
    budget (whatever the method), before solving.

    Raises
    ------
    ScenarioError
        ``scheme NAME: ...``, naming the field and the fix (or leaving the scheme out).
    """
    spec = scheme_spec(name)
    if spec.fixed_trajectory and sc.energy_budget_j is not None:
        need = energy.flight_energy_j(sc, secrecy.straight_trajectory(sc))
        if need > sc.energy_budget_j:
            raise ScenarioError("energy_budget_j",
                                f"scheme {name}: the straight flight needs {need:.6g} J, "
                                f"above the budget {sc.energy_budget_j:.6g} J",
                                f"raise the budget, or leave {name} out of --schemes")
    try:
        initial.check_thresholds(sc, spec=spec)
    except ScenarioError as exc:
        raise ScenarioError(exc.field, f"scheme {name}: {exc.problem}",
                            exc.fix + (f", or leave {name} out of --schemes"
                                       if exc.fix else "")) from exc


def without_refused(sc: Scenario, planned: Mapping[str, list[str]], *, explicit: bool
                    ) -> tuple[dict[str, list[str]], list[Skip]]:
    """The schemes of ``planned`` (method -> schemes, from `select`) that are not asked for
    by name and that no design can solve on ``sc`` (`check_scheme_thresholds`) are left out
    with a `Skip` each, so that e.g. a straight flight on a knife-edge band does not stop the
    other schemes of a default run; asked for by name (``explicit``), or when nothing would
    be left, they stay, for `check_inputs` to refuse with exit 2."""
    if explicit:
        return dict(planned), []
    sc = sc.without_duplicates()
    names = list(dict.fromkeys(n for v in planned.values() for n in v))
    for m, v in planned.items():   # the threshold checks allocate: a huge scenario first
        _check_size(sc, v, m)
    check_uncertainty(sc)
    refused: dict[str, ScenarioError] = {}
    for name in names:
        try:
            check_scheme_thresholds(sc, name)
        except ScenarioError as exc:
            refused[name] = exc
    out = {m: [n for n in names if n not in refused] for m, names in planned.items()}
    if not refused or not any(out.values()):
        return dict(planned), []
    skips = []
    for name, exc in refused.items():   # one line per scheme: the reason is the scenario's
        by = " and ".join(m for m, names in planned.items() if name in names)
        problem = exc.problem.removeprefix(f"scheme {name}: ")
        skips.append(Skip(name, by, f"{exc.field}: {problem}", (), fix=exc.fix))
    return {m: v for m, v in out.items() if v}, skips


def infeasible_result(sc: Scenario, scheme: str, method: str, message: str) -> Result:
    """A failed `Result` for a scheme whose thresholds cannot be met (nothing was solved).

    Marked by ``stats["infeasible_input"] = True`` (a sweep stores it as
    ``"infeasible_input"``, not as a solver's ``infeasible``).
    """
    return Result(scheme, method, Status.INFEASIBLE, secrecy.straight_trajectory(sc),
                  np.zeros((sc.slots, sc.n_users, sc.antennas), complex),
                  np.zeros((sc.slots, sc.antennas, sc.antennas), complex), np.zeros(0),
                  {"solve_time_s": 0.0, "iterations": 0, "solver": method,
                   "infeasible_input": True},
                  verified=False, message=message)


def solve(sc: Scenario, scheme: str = "proposed", method: str = "ao", *,
          options: dict[str, Any] | None = None, warm_start: Result | None = None,
          progress: Progress | None = None, check: bool = True) -> Result:
    """Solve one scheme of a scenario with one method; the result is always verified.

    The method solves `Scenario.without_duplicates` (a node repeated exactly only repeats
    constraints); the result is verified on ``sc`` itself.

    Parameters
    ----------
    sc : Scenario
    scheme : str
        One of `SCHEMES`.
    method : str
        A registered method: ``"ao"``, ``"ao_ipopt"``, ``"joint_nlp"``, ...
    options : dict, optional
        Nested backend options, e.g. ``{"ao": {"max_outer": 10},
        "beamforming": {"solver": "scs"}, "ipopt": {"mu_strategy": "adaptive"}}``; checked
        against the method's sections (`nlp_isac.core.options`, ``nlp-isac options METHOD``)
        before anything runs.
    warm_start : Result, optional
        A verified design to start from.
    progress : callable, optional
        Called with a dict after each outer iteration.
    check : bool
        Run `check_inputs` first (raises `ScenarioError` on bad input).

    Returns
    -------
    Result
        ``verified`` tells whether the stored arrays pass the verifier; a solver failure
        gives a status and the last verified point, never an exception.
    """
    scheme_spec(scheme)  # the errors in the order of the checks: scheme, options, inputs
    validate_options(method, options)  # always: cheap, and before any solve
    if check:
        check_inputs(sc.without_duplicates(), [scheme], method)
    return run_method(sc, scheme, method, options=options, warm_start=warm_start,
                      progress=progress)


def solve_schemes(sc: Scenario, schemes: Iterable[str], method: str = "ao", *,
                  options: dict[str, Any] | None = None, progress: Progress | None = None,
                  infeasible: str = "raise",
                  warm_starts: Mapping[str, Result] | None = None) -> dict[str, Result]:
    """Solve several schemes; inputs are checked for all of them before any solve.

    A scheme with ``relaxes`` (``no_sensing_security``, the relaxation of
    ``proposed``) runs after that scheme when both are asked for, starting from its
    verified design (`warm_start_for`), so the relaxation never reports less.

    Parameters
    ----------
    infeasible : {"raise", "record"}
        What to do with a scheme whose thresholds cannot be met: raise `ScenarioError`
        before anything is solved (the command line), or return an unverified
        ``INFEASIBLE`` result for it and solve the others (Monte Carlo sweeps). Such a
        result has ``stats["infeasible_input"] = True``; so has one whose solve raised
        `ScenarioError` (e.g. no flyable initial path) in ``"record"`` mode.
    warm_starts : mapping, optional
        A verified design to start each scheme from (by scheme name), used unless the
        scheme relaxes one solved and verified here: e.g. a sweep's stored ``proposed``
        design for a ``no_sensing_security`` added later, or a neighbouring point's design.
    """
    names = list(dict.fromkeys(schemes))
    out: dict[str, Result] = {}
    validate_options(method, options)  # bad options are an input error in either mode
    if infeasible == "raise":
        check_inputs(sc, names, method)
    else:
        check_inputs(sc, [], method)
        for name in names:
            try:
                check_inputs(sc, [name], method)
            except ScenarioError as exc:
                out[name] = infeasible_result(sc, name, method, str(exc))
    for name in solve_order(n for n in names if n not in out):
        warm = warm_start_for(SCHEMES[name], out) or dict(warm_starts or {}).get(name)
        try:
            out[name] = solve(sc, name, method, options=options, warm_start=warm,
                              progress=progress, check=False)
        except ScenarioError as exc:  # raised inside a solve (e.g. no initial path)
            if infeasible == "raise":
                raise
            out[name] = infeasible_result(sc, name, method, str(exc))
    return {name: out[name] for name in names}
