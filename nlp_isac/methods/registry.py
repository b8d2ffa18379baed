"""The method registry: which methods exist, what they solve, and how one is run.

The toolkit's methods (``ao``, the CasADi/IPOPT methods, ``global``) are registered by
`nlp_isac.methods.toolkit`, a static table that imports none of their solver code: each
function is a `Deferred` reference, imported on its first call (`nlp_isac.methods.api`
imports the table, so listing the methods or checking options loads no solver). A plug-in
registers by the same call, in a module imported by its user or named by an entry point of
group ``nlp_isac.methods`` (loaded on the first `methods` call). This module imports no
method.
A method that runs another one calls `run_method` (never `nlp_isac.methods.api.solve`);
every result it returns is verified by `finalize`. The schemes themselves are data in
`nlp_isac.core.schemes`, the scenario features in `nlp_isac.core.features`.
"""

from __future__ import annotations

import dataclasses
import importlib
import time
import traceback
import warnings
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from importlib.metadata import entry_points
from typing import Any

import numpy as np

from nlp_isac.backends import allow, history
from nlp_isac.core.covariance import has_nonzero
from nlp_isac.core.errors import ScenarioError, echo
from nlp_isac.core.features import FEATURES, in_order
from nlp_isac.core.options import BeamformingOptions, validate
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import (
    SCHEMES,
    SchemeSpec,
    did_you_mean,
    scheme_spec,
)
from nlp_isac.model import secrecy
from nlp_isac.model.verify import verify

#: A progress callback: called with a dict after each outer iteration.
Progress = Callable[[dict[str, Any]], None]
Method = Callable[[Scenario, SchemeSpec, dict[str, Any], Result | None, Progress | None], Result]

#: Where a method stands in every table, figure and loop over `methods()` unless it says:
#: after the toolkit's own (ranks 0 to 100), ties by name. The order must not depend on the
#: order in which the methods' modules happened to be imported.
PLUGIN_RANK = 1000.0


@dataclass(frozen=True)
class MethodEntry:
    """A registered method: its function, the schemes it applies to, its description and
    option sections.

    ``applies`` is a predicate on a `SchemeSpec`, read whenever `schemes` is (a scheme added
    to `SCHEMES` later is covered by it too). ``options`` maps each section of the nested
    options the method reads (``"ao"``, ``"beamforming"``, ...) to its frozen dataclass
    (`nlp_isac.core.options`); any other section is rejected before a solve.
    """

    fn: Method
    applies: Callable[[SchemeSpec], bool]
    description: str
    options: Mapping[str, type] = field(default_factory=dict)
    features: frozenset[str] | Callable[[SchemeSpec], frozenset[str]] = frozenset()
    rank: float = PLUGIN_RANK

    @property
    def schemes(self) -> tuple[str, ...]:
        """The names of the schemes of `SCHEMES` the method applies to, in that order."""
        return tuple(s.name for s in SCHEMES.values() if self.applies(s))

    def features_for(self, spec: SchemeSpec) -> frozenset[str]:
        """The scenario features the method honours for scheme ``spec``."""
        f = self.features
        return frozenset(f(spec) if callable(f) else f)


_METHODS: dict[str, MethodEntry] = {}


@dataclass(frozen=True)
class Deferred:
    """A callable named ``"package.module:attribute"``, imported on its first call: how a
    method's function (or features) is registered without importing its solver code."""

    target: str

    def resolve(self) -> Callable[..., Any]:
        """The named object (its module imported now, once)."""
        module, _, attr = self.target.partition(":")
        return getattr(importlib.import_module(module), attr)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.resolve()(*args, **kwargs)


def register_method(name: str, fn: Method | Deferred,
                    schemes: Callable[[SchemeSpec], bool] | Iterable[str],
                    description: str = "",
                    options: Mapping[str, type] | None = None,
                    features: Iterable[str] | Callable[[SchemeSpec], frozenset[str]] = (),
                    rank: float = PLUGIN_RANK) -> None:
    """Register a method under ``name`` for the given schemes.

    Parameters
    ----------
    fn : callable, or Deferred
        The method; a `Deferred` reference is imported on the method's first run.
    schemes : callable SchemeSpec -> bool, or iterable of str
        The schemes the method applies to: a predicate on their `SchemeSpec` (e.g.
        ``lambda spec: spec.beam == "optimized"``; `MethodEntry.schemes` is then every scheme
        of `SCHEMES` it accepts, in that order, also one added later), `SCHEMES` itself
        (every scheme, also one added later) or their names.
    options : mapping of str -> dataclass type, optional
        The option sections the method reads, each a frozen dataclass (the toolkit's in
        `nlp_isac.core.options`, or the method's own); `solve` validates a caller's options
        against them before solving. Default: no options.
    features : iterable of str, or callable SchemeSpec -> frozenset of str
        The `nlp_isac.core.features.FEATURES` the method honours (per scheme, for a
        callable). A scenario that needs another one is refused by `check_inputs` before any
        solve (never silently ignored).
    rank : float, optional
        Where the method stands in `methods()` (lower first, ties by name); default
        `PLUGIN_RANK`, after the toolkit's methods.
    """
    unknown = set() if callable(features) else set(features) - set(FEATURES)
    if unknown:
        raise ValueError(f"method {name!r}: unknown features {sorted(unknown)}; "
                         f"known: {sorted(FEATURES)}")
    for section, cls in dict(options or {}).items():
        if not dataclasses.is_dataclass(cls) or not isinstance(cls, type):
            raise TypeError(f"method {name!r}: options section {section!r} must be a "
                            f"dataclass type, got {cls!r}")
    applies = schemes if callable(schemes) else _every_scheme if schemes is SCHEMES else None
    if applies is None:
        names = frozenset(schemes)
        if names - set(SCHEMES):
            raise ValueError(f"method {name!r}: unknown schemes {sorted(names - set(SCHEMES))}; "
                             f"known: {sorted(SCHEMES)}")
        applies = _named(names)
    _METHODS[name] = MethodEntry(fn, applies, description, dict(options or {}),
                                 features if callable(features) else frozenset(features),
                                 float(rank))


def _every_scheme(spec: SchemeSpec) -> bool:
    return True


def _named(names: frozenset[str]) -> Callable[[SchemeSpec], bool]:
    """The predicate of a method registered with a list of scheme names."""
    return lambda spec: spec.name in names


def check_features(sc: Scenario, method: str, scheme: str) -> None:
    """Refuse a scenario that needs a feature ``method`` does not honour for ``scheme``.

    Raises
    ------
    ScenarioError
        Naming the scenario field, the method and the methods that can solve it.
    """
    table = methods()
    spec = scheme_spec(scheme)
    lacking = in_order(sc.features - table[method].features_for(spec))
    if not lacking:
        return
    able = [name for name, entry in table.items()
            if scheme in entry.schemes and sc.features <= entry.features_for(spec)]
    feature = lacking[0]
    fix = (f"use method {' or '.join(able)}" if able
           else f"no method honours all of this scenario's features for {scheme} yet")
    raise ScenarioError(FEATURES[feature].asked_by(sc) or feature,
                        f"needs {feature.replace('_', ' ')}, which method {method!r} does not "
                        f"support for scheme {scheme}", fix)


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
                            did_you_mean(method, tuple(table)))
    check_options(options)
    out = validate(table[method].options, options, method)
    check_raw_solver_options(out)
    return out


def check_raw_solver_options(options: Mapping[str, Any]) -> None:
    """The raw solver options of validated ``options`` against the backends' allow-lists
    (`nlp_isac.backends.allow`), before any solve; a `ScenarioError` naming the first
    option refused."""
    if "ipopt" in options:
        allow.check_ipopt_options(options["ipopt"])
    beam = options.get("beamforming") or {}
    if "solver_options" in beam:
        solver = beam.get("solver", BeamformingOptions().solver)
        allow.check_conic_options(solver, beam["solver_options"])


def methods() -> dict[str, MethodEntry]:
    """The methods registered so far (the toolkit's by `nlp_isac.methods.toolkit`, which
    `nlp_isac.methods.api` imports) and the plug-ins' (`load_plugins`, on the first call),
    by rank, then name: the same order whatever order their modules were imported in."""
    load_plugins()
    return dict(sorted(_METHODS.items(), key=lambda kv: (kv[1].rank, kv[0])))


#: The entry point group of plug-in methods: each entry point names a module whose import
#: registers its methods (`register_method`), or a callable that does when called.
PLUGIN_GROUP = "nlp_isac.methods"
_plugins: list[str] | None = None  # the names of the plug-ins loaded, once loaded


def load_plugins() -> list[str]:
    """Load the entry points of `PLUGIN_GROUP` once (later calls only return their names).

    A plug-in that fails to load is skipped with a `RuntimeWarning` naming it: a broken
    third-party package does not stop the toolkit's own methods.
    """
    global _plugins
    if _plugins is not None:
        return list(_plugins)
    _plugins = []  # before loading: a plug-in that calls `methods` does not recurse
    for ep in entry_points(group=PLUGIN_GROUP):
        try:
            obj = ep.load()
            if callable(obj):
                obj()
        except Exception as exc:  # any error of third-party code: skip that plug-in
            warnings.warn(f"plug-in {ep.name!r} ({ep.value}) of {PLUGIN_GROUP} not loaded: "
                          f"{type(exc).__name__}: {exc}", RuntimeWarning, stacklevel=2)
            continue
        _plugins.append(ep.name)
    return list(_plugins)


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


def holds_design(result: Result) -> bool:
    """False for the placeholder a method returns when it found no design: all-zero arrays
    under a status that says so (``infeasible`` or ``solver_error``); zero arrays a method
    reports as its solution are a design, and the verifier's reasons are told."""
    found_none = result.status in (Status.INFEASIBLE, Status.SOLVER_ERROR)
    return not found_none or bool(np.any(result.b != 0) or has_nonzero(result.A_s))


def finalize(sc: Scenario, result: Result, *, spec: SchemeSpec) -> Result:
    """Run the verifier on ``result`` (a design of scheme ``spec``) and fill its objective;
    failures become ``FAILED``.

    The objective always comes from the verifier's recomputation, never from a solver.
    """
    v = verify(sc, result.trajectory_m, result.b, result.A_s, caps=spec.sensing_security)
    status = result.status
    message = result.message
    if not v.ok:
        status = Status.FAILED
        if holds_design(result):   # a placeholder's violations would name every slot
            message = (message + "; " if message else "") + "verification failed: " + (
                "; ".join(v.reasons))
        elif not message:
            message = "no design found"
    return replace(result, status=status, verified=v.ok, message=message,
                   objective=v.objective,
                   secrecy_rate_bps_hz=v.secrecy_rate_bps_hz)


def run_method(sc: Scenario, scheme: str, method: str, *,
               options: Mapping[str, Any] | None = None, warm_start: Result | None = None,
               progress: Progress | None = None) -> Result:
    """Run registered ``method`` on ``scheme`` of ``sc``; the result is always verified.

    What a method calls to run another one (the AO start of ``joint_nlp_from_ao``, the
    polish of ``global``), and what `nlp_isac.methods.api.solve` calls after its input checks:
    the options are validated against the method's sections and the scenario's features
    checked (a method is never run on a silently simplified problem); the thresholds and
    sizes are the caller's to check. The method solves `Scenario.without_duplicates`; the
    result is verified on ``sc`` itself (`finalize`). A backend that raises gives a
    ``SOLVER_ERROR`` result (the warm start's point, if any), never an exception, except
    `ScenarioError` and `KeyboardInterrupt`.
    """
    spec = scheme_spec(scheme)
    opts = validate_options(method, options)
    core = sc.without_duplicates()  # repeated nodes only repeat constraints: solve without
    check_features(core, method, scheme)  # a method calling another must not drop a feature
    entry = methods()[method]
    t0 = time.perf_counter()
    try:
        with history.recording() as rec:
            result = entry.fn(core, spec, opts, warm_start, progress)
        result = replace(result, solver_history=rec.table())
    except (ScenarioError, KeyboardInterrupt):
        raise
    except Exception as exc:  # a backend crashed: report, keep the warm start if any
        rho = secrecy.straight_trajectory(sc)
        b = np.zeros((sc.slots, sc.n_users, sc.antennas), complex)
        A = np.zeros((sc.slots, sc.antennas, sc.antennas), complex)
        if warm_start is not None:
            rho, b, A = warm_start.trajectory_m, warm_start.b, warm_start.A_s
        result = Result(scheme, method, Status.SOLVER_ERROR, rho, b, A, np.zeros(0),
                        {"solve_time_s": time.perf_counter() - t0, "iterations": 0,
                         "solver": method,
                         "traceback": traceback.format_exc(limit=5)},
                        message=f"{type(exc).__name__}: {exc}")
    return finalize(sc, result, spec=spec)
