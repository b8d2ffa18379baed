"""The paper's scheme and its three baselines, the method registry, and `solve`.

Schemes (Section IV):

``proposed``             (P1) as stated.
``no_sensing_security``  (P1) without the eavesdropper beampattern cap (13d).
``straight_flight``      uniform-speed straight line; beamforming by the SDR+SCA step.
``mrt``                  MRT information beam ``sqrt(min(P_max, P_c)) g_u/||g_u||`` (P_c the
                         largest power meeting (13d)), A_s = 0; trajectory by the trust-region
                         SCA, alternating because the beam follows rho; (13c) stays a
                         constraint.

Methods are chosen by name (``ao`` here; the CasADi/IPOPT modes register themselves). Every
result leaves `solve` verified by `nlp_isac.methods.registry.finalize`.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import time
import traceback
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from nlp_isac.core import options as opt
from nlp_isac.core.errors import ScenarioError, echo
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.methods.ao import Progress, alternating_optimization
from nlp_isac.model import energy
from nlp_isac.model import secrecy as model
from nlp_isac.model.verify import verify
from nlp_isac.planning import initial
from nlp_isac.steps import protocol as steps


@dataclass(frozen=True)
class SchemeSpec:
    """What a scheme optimizes: its whole semantics, read by every method.

    Attributes
    ----------
    name : str
    sensing_security : bool
        Keep the eavesdropper cap (13d).
    fixed_trajectory : bool
        Straight flight (no trajectory optimization).
    beam : str
        The beamforming step, a key of `nlp_isac.steps.protocol.BEAMFORMING_STEPS`: ``"optimized"``
        (SDR+SCA, or the joint NLP's own beams) or ``"mrt"`` (the closed-form MRT beam).
    warm_start_from : str or None
        A scheme whose verified design is feasible here and starts this one (a relaxation
        starts from the scheme it relaxes, so it never reports less): `solve_schemes` runs
        that scheme first (`warm_start_for`).
    """

    name: str
    sensing_security: bool
    fixed_trajectory: bool
    beam: str
    warm_start_from: str | None = None


SCHEMES: dict[str, SchemeSpec] = {
    "proposed": SchemeSpec("proposed", True, False, "optimized"),
    "no_sensing_security": SchemeSpec("no_sensing_security", False, False, "optimized",
                                      warm_start_from="proposed"),
    "straight_flight": SchemeSpec("straight_flight", True, True, "optimized"),
    "mrt": SchemeSpec("mrt", True, False, "mrt"),
}


def warm_start_for(spec: SchemeSpec, results: Mapping[str, Result]) -> Result | None:
    """The verified result among ``results`` that starts ``spec`` (its
    ``warm_start_from``), or None."""
    if spec.warm_start_from is None:
        return None
    r = results.get(spec.warm_start_from)
    return r if r is not None and r.verified else None


def solve_order(names: Iterable[str]) -> list[str]:
    """``names`` reordered so that every scheme runs after the scheme it warm-starts from
    (stable otherwise)."""
    names = list(dict.fromkeys(names))
    out: list[str] = []

    def visit(name: str, seen: tuple[str, ...] = ()) -> None:
        if name in out or name in seen:
            return
        src = SCHEMES[name].warm_start_from if name in SCHEMES else None
        if src is not None and src in names:
            visit(src, seen + (name,))
        out.append(name)

    for name in names:
        visit(name)
    return out


Method = Callable[[Scenario, SchemeSpec, dict[str, Any], Result | None, Progress | None], Result]


@dataclass(frozen=True)
class MethodEntry:
    """A registered method: its function, schemes, description and option sections.

    ``options`` maps each section of the nested options the method reads (``"ao"``,
    ``"beamforming"``, ...) to its frozen dataclass (`nlp_isac.core.options`); any other section
    is rejected before a solve.
    """

    fn: Method
    schemes: tuple[str, ...]
    description: str
    options: Mapping[str, type] = field(default_factory=dict)
    features: frozenset[str] | Callable[[SchemeSpec], frozenset[str]] = frozenset()

    def features_for(self, spec: SchemeSpec) -> frozenset[str]:
        """The scenario features the method honours for scheme ``spec``."""
        f = self.features
        return frozenset(f(spec) if callable(f) else f)


_METHODS: dict[str, MethodEntry] = {}

#: Modules that register further methods when imported.
_PLUGINS = ("nlp_isac.methods.nlp", "nlp_isac.methods.globalopt")


#: What a scenario can ask beyond the paper's problem (`Scenario.features`), and the
#: scenario field that asks for it.
FEATURES: dict[str, str] = {
    "multiple_nodes": "target_m / eavesdropper_m (several points)",
    "uncertainty": "eavesdropper_error_m",
    "energy_budget": "energy_budget_j",
}


def register_method(name: str, fn: Method, schemes: Iterable[str], description: str = "",
                    options: Mapping[str, type] | None = None,
                    features: Iterable[str] | Callable[[SchemeSpec], frozenset[str]] = ()
                    ) -> None:
    """Register a method under ``name`` for the given schemes.

    Parameters
    ----------
    options : mapping of str -> dataclass type, optional
        The option sections the method reads, each a frozen dataclass (the toolkit's in
        `nlp_isac.core.options`, or the method's own); `solve` validates a caller's options
        against them before solving. Default: no options.
    features : iterable of str, or callable SchemeSpec -> frozenset of str
        The `FEATURES` the method honours (per scheme, for a callable). A scenario that
        needs another one is refused by `check_inputs` before any solve (never silently
        ignored).
    """
    unknown = set() if callable(features) else set(features) - set(FEATURES)
    if unknown:
        raise ValueError(f"method {name!r}: unknown features {sorted(unknown)}; "
                         f"known: {sorted(FEATURES)}")
    for section, cls in dict(options or {}).items():
        if not dataclasses.is_dataclass(cls) or not isinstance(cls, type):
            raise TypeError(f"method {name!r}: options section {section!r} must be a "
                            f"dataclass type, got {cls!r}")
    _METHODS[name] = MethodEntry(fn, tuple(schemes), description, dict(options or {}),
                                 features if callable(features) else frozenset(features))


def check_features(sc: Scenario, method: str, scheme: str) -> None:
    """Refuse a scenario that needs a feature ``method`` does not honour for ``scheme``.

    Raises
    ------
    ScenarioError
        Naming the scenario field, the method and the methods that can solve it.
    """
    table = methods()
    spec = scheme_spec(scheme)
    lacking = sorted(sc.features - table[method].features_for(spec))
    if not lacking:
        return
    able = [name for name, entry in table.items()
            if scheme in entry.schemes and sc.features <= entry.features_for(spec)]
    feature = lacking[0]
    fix = (f"use method {' or '.join(able)}" if able
           else f"no method honours all of this scenario's features for {scheme} yet")
    where = {"multiple_nodes": "eavesdropper_m" if sc.n_eavesdroppers > 1 else "target_m",
             "uncertainty": "eavesdropper_error_m", "energy_budget": "energy_budget_j"}
    raise ScenarioError(where[feature],
                        f"needs {feature.replace('_', ' ')}, which method {method!r} does not "
                        f"support for scheme {scheme}", fix)


def check_uncertainty(sc: Scenario) -> None:
    """Refuse a scenario whose worst-case secrecy is zero in every slot: an eavesdropper
    disk that contains the user's position (the eavesdropper may stand on the user)."""
    from nlp_isac.model import uncertainty

    inside = np.flatnonzero(uncertainty.contains_user(sc))
    if inside.size:
        j = int(inside[0])
        gap = float(np.linalg.norm(sc.eavesdroppers[j] - np.asarray(sc.user_m)))
        raise ScenarioError(
            "eavesdropper_error_m",
            f"eavesdropper {j + 1}'s disk (radius {sc.error_m[j]:g} m) contains user_m "
            f"({gap:.3g} m away): the eavesdropper may stand where the user is, so the "
            "worst-case secrecy rate is 0 in every slot whatever the design",
            f"use a radius below {gap:.3g} m, or move the user or the eavesdropper")


def validate_options(method: str, options: Mapping[str, Any] | None) -> dict[str, Any]:
    """``options`` checked against the sections of ``method`` (see `nlp_isac.core.options`).

    Raises
    ------
    ScenarioError
        Unknown method, section or key (with did-you-mean), or a bad value.
    """
    table = methods()
    if method not in table:
        raise ScenarioError("--method", f"unknown method {echo(method)}",
                            _did_you_mean(method, tuple(table)))
    check_options(options)
    return opt.validate(table[method].options, options, method)


def methods() -> dict[str, MethodEntry]:
    """All registered methods (loading the optional ones on first use)."""
    for mod in _PLUGINS:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise
    return dict(_METHODS)


def _ao(sc: Scenario, spec: SchemeSpec, options: dict[str, Any], warm_start: Result | None,
        progress: Progress | None) -> Result:
    return alternating_optimization(sc, sensing_security=spec.sensing_security,
                                    fixed_trajectory=spec.fixed_trajectory, beam=spec.beam,
                                    scheme=spec.name, method="ao", options=options,
                                    warm_start=warm_start, progress=progress)


def ao_method_features(trajectory: str) -> Callable[[SchemeSpec], frozenset[str]]:
    """The per-scheme features of an AO with trajectory step ``trajectory`` (a key of
    `nlp_isac.steps.protocol.TRAJECTORY_STEPS`): what its steps honour."""
    step = steps.TRAJECTORY_STEPS[trajectory]
    return lambda spec: steps.ao_features(spec.beam, spec.fixed_trajectory, step)


#: Option sections of the AO with the trust-region SCA trajectory step.
AO_OPTIONS: dict[str, type] = {"ao": opt.AOOptions, "beamforming": opt.BeamformingOptions,
                               "trajectory": opt.TrajectoryScaOptions}

register_method("ao", _ao, SCHEMES, "the paper's AO: SDR+SCA beamforming, trust-region SCA "
                "trajectory (cvxpy)", options=AO_OPTIONS,
                features=ao_method_features("trust_region_sca"))


def _did_you_mean(name: str, known: tuple[str, ...]) -> str:
    close = difflib.get_close_matches(name, known, n=1, cutoff=0.5)
    return (f"did you mean {close[0]!r}? " if close else "") + "choose from " + ", ".join(known)


def scheme_spec(name: str) -> SchemeSpec:
    """The `SchemeSpec` of ``name`` (a `ScenarioError` naming --schemes when unknown)."""
    if name not in SCHEMES:
        raise ScenarioError("--schemes", f"unknown scheme {echo(name)}",
                            _did_you_mean(name, tuple(SCHEMES)))
    return SCHEMES[name]


#: Raw solver option names that make a backend write (or read) a file: IPOPT's
#: ``output_file``/``option_file_name``, SCS's ``write_data_filename``/``log_csv_filename``,
#: CasADi's ``dump*``; any name ending in ``file``, ``filename``, ``file_name`` or ``_dir``.
FILE_OPTIONS = frozenset({"output_file", "option_file_name", "write_data_filename",
                          "log_csv_filename", "dump", "dump_in", "dump_out", "dump_dir"})


def check_options(options: Mapping[str, Any] | None, where: str = "--options") -> None:
    """Refuse solver options that would make a solver write or read files.

    A raw option such as ``{"ipopt": {"output_file": "/any/file"}}`` would truncate that
    file; the toolkit writes only its own outputs (checked before any solve).

    Raises
    ------
    ScenarioError
        Naming the option's path and the value.
    """
    def walk(node: Any, path: str) -> None:
        if isinstance(node, Mapping):
            for key, value in node.items():
                name = str(key)
                sub = f"{path}.{name}" if path else name
                low = name.lower()
                if low in FILE_OPTIONS or low.endswith(("file", "filename", "file_name",
                                                        "_dir")):
                    raise ScenarioError(where, f"{echo(sub)} = {echo(value)} would make a "
                                        "solver write or read a file",
                                        "leave it out: solver output files are not supported")
                walk(value, sub)

    walk(options, "")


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
    initial.check_size(sc)
    table = methods()
    validate_options(method, options)
    if method not in table:
        raise ScenarioError("--method", f"unknown method {echo(method)}",
                            _did_you_mean(method, tuple(table)))
    check_uncertainty(sc)
    for name in schemes:
        spec = scheme_spec(name)
        if name not in table[method].schemes:
            raise ScenarioError("--method", f"method {method!r} does not apply to {name!r}",
                                "applies to " + ", ".join(table[method].schemes))
        check_features(sc, method, name)
        if spec.fixed_trajectory and sc.energy_budget_j is not None:
            need = energy.flight_energy_j(sc, model.straight_trajectory(sc))
            if need > sc.energy_budget_j:
                raise ScenarioError("energy_budget_j",
                                    f"scheme {name}: the straight flight needs {need:.6g} J, "
                                    f"above the budget {sc.energy_budget_j:.6g} J",
                                    f"raise the budget, or leave {name} out of --schemes")
        try:
            initial.check_thresholds(sc, sensing_security=spec.sensing_security,
                                     beam=spec.beam, fixed_trajectory=spec.fixed_trajectory)
        except ScenarioError as exc:
            raise ScenarioError(exc.field, f"scheme {name}: {exc.problem}",
                                exc.fix + (f", or leave {name} out of --schemes"
                                           if exc.fix else "")) from exc


def infeasible_result(sc: Scenario, scheme: str, method: str, message: str) -> Result:
    """A failed `Result` for a scheme whose thresholds cannot be met (nothing was solved).

    Marked by ``stats["infeasible_input"] = True`` (a sweep stores it as
    ``"infeasible_input"``, not as a solver's ``infeasible``).
    """
    return Result(scheme, method, Status.INFEASIBLE, model.straight_trajectory(sc),
                  np.zeros((sc.slots, sc.antennas), complex),
                  np.zeros((sc.slots, sc.antennas, sc.antennas), complex), np.zeros(0),
                  {"solve_time_s": 0.0, "iterations": 0, "solver": method,
                   "infeasible_input": True},
                  verified=False, message=message)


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
    spec = scheme_spec(scheme)
    opts = validate_options(method, options)  # always: cheap, and before any solve
    core = sc.without_duplicates()  # repeated nodes only repeat constraints: solve without
    if check:
        check_inputs(core, [scheme], method)
    else:  # a method calling another one must not make it ignore a feature
        check_features(core, method, scheme)
    entry = methods()[method]
    t0 = time.perf_counter()
    try:
        result = entry.fn(core, spec, opts, warm_start, progress)
    except (ScenarioError, KeyboardInterrupt):
        raise
    except Exception as exc:  # a backend crashed: report, keep the warm start if any
        rho = model.straight_trajectory(sc)
        b = np.zeros((sc.slots, sc.antennas), complex)
        A = np.zeros((sc.slots, sc.antennas, sc.antennas), complex)
        if warm_start is not None:
            rho, b, A = warm_start.trajectory_m, warm_start.b, warm_start.A_s
        result = Result(scheme, method, Status.SOLVER_ERROR, rho, b, A, np.zeros(0),
                        {"solve_time_s": time.perf_counter() - t0, "iterations": 0,
                         "solver": method,
                         "traceback": traceback.format_exc(limit=5)},
                        message=f"{type(exc).__name__}: {exc}")
    return finalize(sc, result, sensing_security=spec.sensing_security)


def solve_schemes(sc: Scenario, schemes: Iterable[str], method: str = "ao", *,
                  options: dict[str, Any] | None = None, progress: Progress | None = None,
                  infeasible: str = "raise") -> dict[str, Result]:
    """Solve several schemes; inputs are checked for all of them before any solve.

    A scheme with ``warm_start_from`` (``no_sensing_security``, the relaxation of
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
        warm = warm_start_for(SCHEMES[name], out)
        try:
            out[name] = solve(sc, name, method, options=options, warm_start=warm,
                              progress=progress, check=False)
        except ScenarioError as exc:  # raised inside a solve (e.g. no initial path)
            if infeasible == "raise":
                raise
            out[name] = infeasible_result(sc, name, method, str(exc))
    return {name: out[name] for name in names}
