"""Typed, validated solver options: one frozen dataclass per step and method.

The nested ``options`` of `nlp_isac.methods.api.solve` is a mapping
``{section: {key: value}}``. Each method accepts a fixed set of sections (registered with
the method, `nlp_isac.methods.registry.register_method`), each a frozen dataclass here:

=================  ==========================  =============================================
section            dataclass                   read by
=================  ==========================  =============================================
``ao``             `AOOptions`                 the AO loop (`nlp_isac.methods.ao`)
``beamforming``    `BeamformingOptions`        the SDR+SCA step (`nlp_isac.steps.sdr`)
``trajectory``     `TrajectoryScaOptions`      the trust-region SCA step (``ao``)
``trajectory``     `TrajectoryIpoptOptions`    the IPOPT trajectory step (``ao_ipopt``)
``joint``          `JointOptions`              the joint NLP (`nlp_isac.methods.joint`)
``global``         `GlobalOptions`             method ``global`` (`nlp_isac.methods.globalopt`)
``ipopt``          `IpoptOptions`              raw IPOPT options, reaching every IPOPT solve
                                               of the method
=================  ==========================  =============================================

`validate` checks a nested mapping against a method's sections before anything is solved:
an unknown section or key is rejected with the closest valid name, a bad value with the
field, the expected type or range and the fix (`ScenarioError`, exit 2 on the command
line). The dataclass defaults are the only defaults: a method turns each section into its
dataclass once, at its entry (`as_section`), and hands the dataclasses down; the steps and
backends read attributes (``opts.max_outer``), never a merged dict.

A new method registers its own frozen dataclass as a section (``options={"global":
GlobalOptions}``); fields declared with `option` also carry a help text, choices and a
range, which `describe` prints (``nlp-isac options``).
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from nlp_isac.core.constants import BASIS_RTOL, NLP_DISK_SAMPLES
from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.result import VERIFY_RTOL

if TYPE_CHECKING:
    from nlp_isac.core.scenario import Scenario

__all__ = [
    "DEFAULT_BOUND_CELLS",
    "DEFAULT_PIXEL_ELEMENTS",
    "JOINT_PARAMETERIZATIONS",
    "PARAMETERIZATIONS",
    "AOOptions",
    "as_dict",
    "as_section",
    "BeamformingOptions",
    "GlobalOptions",
    "IpoptOptions",
    "JointOptions",
    "TrajectoryIpoptOptions",
    "TrajectoryScaOptions",
    "describe",
    "option",
    "parse_section",
    "restrict",
    "validate",
]

#: Decision spaces of the IPOPT trajectory step (`TrajectoryIpoptOptions.parameterization`).
PARAMETERIZATIONS = ("subspace", "full")
#: Decision spaces of the joint NLP (`JointOptions.parameterization`): those of the trajectory
#: step and the fixed tangent basis (`nlp_isac.model.subspace.tangent_map`).
JOINT_PARAMETERIZATIONS = (*PARAMETERIZATIONS, "tangent")


def option(default: Any, help: str, *, kind: type | tuple[type, ...] | None = None,
           choices: Sequence[str] | None = None, low: float | None = None,
           low_open: bool = False, optional: bool = False, internal: bool = False) -> Any:
    """A dataclass field with the metadata `validate` and `describe` use.

    Parameters
    ----------
    default
        Default value (a mapping default is copied per instance).
    help : str
        One line: what it does, with units.
    kind : type or tuple of types, optional
        Expected type: ``int``, ``float``, ``bool``, ``str`` or ``dict`` (default: the type
        of ``default``). An int is accepted for a float.
    choices : sequence of str, optional
        Allowed values of a string option.
    low : float, optional
        Smallest allowed value (``low_open``: strictly greater).
    optional : bool
        None is allowed (default True when ``default`` is None).
    internal : bool
        Set by the toolkit itself (not JSON, not listed by `describe`).
    """
    if kind is None:
        kind = dict if isinstance(default, Mapping) else type(default)
    meta = {"help": help, "kind": kind, "choices": tuple(choices) if choices else None,
            "low": low, "low_open": low_open, "optional": optional or default is None,
            "internal": internal}
    if isinstance(default, Mapping | list):
        frozen = dict(default) if isinstance(default, Mapping) else list(default)
        return dataclasses.field(default_factory=lambda: type(frozen)(frozen), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


class _Section:
    """Mixin of the option dataclasses: ``to_dict`` and validation on construction."""

    def __post_init__(self) -> None:
        section = getattr(self, "SECTION", type(self).__name__)
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            object.__setattr__(self, f.name, _check_value(section, f, getattr(self, f.name)))

    def to_dict(self) -> dict[str, Any]:
        """The options as a plain dict (what `validate` returns and the options command
        prints)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}  # type: ignore[arg-type]


# --------------------------------------------------------------------------- sections
@dataclass(frozen=True)
class AOOptions(_Section):
    """The alternating optimization's outer loop
    (`nlp_isac.methods.ao.alternating_optimization`)."""

    SECTION = "ao"

    max_outer: int = option(30, "outer AO iterations (beamforming + trajectory step each)",
                            low=0)
    tolerance: float = option(5e-4, "an outer iteration gaining less (relative) is small",
                              low=0.0)
    patience: int = option(3, "stop after this many small outer iterations in a row", low=1)
    time_limit_s: float | None = option(None, "wall-clock budget of the AO loop, seconds",
                                        kind=float, low=0.0, low_open=True)


@dataclass(frozen=True)
class BeamformingOptions(_Section):
    """The SDR + SCA beamforming step (P3) (`nlp_isac.steps.sdr.optimize_beamforming`)."""

    SECTION = "beamforming"

    solver: str = option("clarabel", "conic solver of the SDPs", choices=("clarabel", "scs"))
    max_iterations: int = option(30, "SCA iterations of the step", low=0)
    tolerance: float = option(1e-5, "stop when the true objective changes less (relative)",
                              low=0.0)
    solver_options: dict = option({}, "extra keyword arguments of the cvxpy solve call")
    subspace: bool = option(True, "exact reduction to span{Phi_u, Phi_t, Phi_e} (M > 3)")
    margin: float | None = option(None, "relative constraint tightening inside the solver "
                                  "(None: per solver, 1e-7 Clarabel, 3e-5 SCS)", kind=float,
                                  low=0.0)
    fallback: bool = option(True, "solve a failed N-slot subproblem slot by slot; a slot "
                            "failing again: Clarabel regularized more, then the other solver")
    # off for the AO (on for the joint NLP's start): the AO's path follows the subproblems'
    # last digits; on the paper's scenario per_slot moved proposed from 3.28533 (13 outer
    # iterations) to 3.28471 (12), 2e-4, beyond the run table the docs pin
    per_slot: bool = option(False, "Clarabel solves each slot's program from the parameters "
                            "(no cvxpy compilation; the joint NLP's start) instead of one "
                            "cvxpy problem over the slots")


@dataclass(frozen=True)
class TrajectoryScaOptions(_Section):
    """The trust-region SCA trajectory step (P5.l) (`nlp_isac.steps.trajectory_sca`)."""

    SECTION = "trajectory"

    solver: str = option("clarabel", "conic solver of the (P5.l) subproblems",
                         choices=("clarabel", "scs"))
    max_iterations: int = option(60, "(P5.l) solves", low=0)
    initial_radius_m: float | None = option(None, "initial trust radius, m (None: V_max)",
                                            kind=float, low=0.0, low_open=True)
    max_radius_m: float | None = option(None, "largest trust radius, m (None: 4 V_max)",
                                        kind=float, low=0.0, low_open=True)
    min_radius_m: float = option(1e-3, "stop when the trust radius falls below, m", low=0.0,
                                 low_open=True)
    tolerance: float = option(1e-6, "stop after 3 accepted steps improving by less "
                              "(relative)", low=0.0)
    feasibility_tol: float = option(1e-9, "true-constraint test of a candidate (relative)",
                                    low=0.0)
    gradients: str = option("auto", "gradients of the (P5.l) linearization: CasADi AD, the "
                            "paper's formulas (one target, one eavesdropper), or auto (the "
                            "paper's for the paper's nodes, so its results stay bit for bit)",
                            choices=("auto", "casadi", "paper"))


@dataclass(frozen=True)
class _DiskSampling(_Section):
    """Error disks in the CasADi NLPs: the cap and the worst rate at disk samples, exchanged
    for the worst distances found until the rigorous check passes
    (`nlp_isac.symbolic.samples.exchange_samples`)."""

    disk_samples: int = option(NLP_DISK_SAMPLES, "samples per error disk in the NLP", low=2)
    exchange_slots: int = option(2, "disk samples replaced by the worst distances found",
                                 low=0)
    max_exchanges: int = option(8, "re-solves with exchanged disk samples", low=0)
    rate_tol: float = option(1e-3, "gap of the sampled worst eavesdropper rate to the "
                             "refined one that triggers an exchange, bps/Hz", low=0.0)
    disk_margin: float = option(0.0, "tightening of the sampled caps of an error disk (room "
                                "for the beampattern between samples; each exchange adds "
                                "twice the shortfall found per slot)", low=0.0)


@dataclass(frozen=True)
class TrajectoryIpoptOptions(_DiskSampling):
    """The exact trajectory step (P4) by IPOPT (`nlp_isac.steps.trajectory_ipopt`)."""

    SECTION = "trajectory"

    max_iter: int = option(300, "IPOPT iterations", low=0)
    tol: float = option(1e-8, "IPOPT overall tolerance", low=0.0, low_open=True)
    max_cpu_time: float | None = option(None, "IPOPT CPU-time budget, seconds", kind=float,
                                        low=0.0, low_open=True)
    margin: float = option(1e-7, "tightening of every scaled constraint inside the NLP",
                           low=0.0)
    feasibility_tol: float = option(VERIFY_RTOL, "true-constraint test of the start and of "
                                    "IPOPT's point (relative)", low=0.0)
    parameterization: str = option("auto", "fixed beams through their coefficients in the "
                                   "steering span of the start (subspace), as M-vectors "
                                   "(full), or auto (subspace for M > 4 when they lie in it)",
                                   choices=("auto", *PARAMETERIZATIONS))
    span_rtol: float = option(1e-9, "relative residual below which the beams count as in the "
                              "steering span of the start", low=0.0, low_open=True)


@dataclass(frozen=True)
class JointOptions(_DiskSampling):
    """The joint NLP (P1) by IPOPT (`nlp_isac.methods.joint.solve_joint_nlp`)."""

    SECTION = "joint"

    max_iter: int = option(500, "IPOPT iterations", low=0)
    tol: float = option(1e-8, "IPOPT overall tolerance", low=0.0, low_open=True)
    max_cpu_time: float | None = option(None, "IPOPT CPU-time budget, seconds", kind=float,
                                        low=0.0, low_open=True)
    margin: float = option(1e-7, "tightening of every scaled constraint inside the NLP",
                           low=0.0)
    warm: bool = option(True, "warm-start IPOPT settings (small mu_init and pushes)")
    stall_iterations: int = option(5, "IPOPT stops as stalled ('acceptable') after this many "
                                   "consecutive iterations of its last barrier stage that "
                                   "change the objective by less than stall_rtol; 0 keeps "
                                   "IPOPT's own acceptable test", low=0)
    stall_rtol: float = option(1e-9, "relative objective change per iteration below which "
                               "an iteration counts as stalled", low=0.0, low_open=True)
    warm_mu_init: float = option(1e-4, "IPOPT mu_init of a warm start", low=0.0,
                                 low_open=True)
    multiplier_mu_init: float = option(1e-6, "IPOPT mu_init of a warm start with multipliers",
                                       low=0.0, low_open=True)
    warm_push: float = option(1e-6, "bound_push / slack_bound_push of a warm start", low=0.0,
                              low_open=True)
    multipliers: bool = option(True, "use the multipliers of the start when given")
    sensing_floor: float = option(1e-6, "A_s += floor P_max I before factoring the start",
                                  low=0.0)
    parameterization: str = option("auto", "decision space: coordinates in the span of "
                                   "the K steering vectors (subspace; K = 3 for the "
                                   "paper's nodes), the full M x M (for cross-checks), a "
                                   "basis fixed at the start with the steering vectors' "
                                   "derivatives (tangent, re-based while the UAV moves), "
                                   "or auto (subspace where K < M, full where the span is "
                                   "all of C^M)",
                                   choices=("auto", *JOINT_PARAMETERIZATIONS))
    basis_rtol: float = option(BASIS_RTOL, "relative eigenvalue floor of the subspace basis",
                               low=0.0, low_open=True)
    basis_updates: int = option(1, "re-solves with a fresh basis where a slot's basis was "
                                "reduced or held fixed, or (tangent) while the trajectory "
                                "moves", low=0)
    fixed_rtol: float = option(0.0, "subspace directions with Gram eigenvalue below this "
                               "fraction of the largest are fixed vectors, not moving with "
                               "the UAV", low=0.0)
    extra_starts: tuple = option((), "verified Results the NLP also starts from",
                                 kind=(tuple, list), internal=True)


@dataclass(frozen=True)
class IpoptOptions:
    """Raw IPOPT options (names as in the IPOPT documentation, e.g. ``mu_strategy``).

    Passed to every IPOPT solve of the method (the joint NLP and the IPOPT trajectory step),
    over the toolkit's settings. Only admitted names and values pass
    (`nlp_isac.backends.allow.IPOPT`, checked by `nlp_isac.methods.registry.validate_options`
    before any solve).
    """

    SECTION = "ipopt"

    values: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        for key, value in self.values.items():
            if not isinstance(key, str) or not key:
                raise ScenarioError("options.ipopt", f"option name {key!r} is not a string")
            if isinstance(value, bool) or not isinstance(value, str | numbers.Real):
                raise ScenarioError(f"options.ipopt.{key}", f"must be a number or a string, "
                                    f"got {type(value).__name__} {value!r}")

    def to_dict(self) -> dict[str, Any]:
        return dict(self.values)


#: Default work of the global bound's refinement per scheme (``GlobalOptions.bound_cells``):
#: cell bounds computed after the initial cells (a count, so that one input gives one bound on
#: every machine and under any load).
DEFAULT_BOUND_CELLS = 3500
#: Default work of the global bound's last step, the pixel DP
#: (``GlobalOptions.pixel_elements``): elements of its running-maximum passes
#: (`nlp_isac.methods.globalopt.pixels.pixel_costs`).
DEFAULT_PIXEL_ELEMENTS = 4.0e8


@dataclass(frozen=True)
class GlobalOptions:
    """Options of method ``global`` (section ``global``), listed by ``nlp-isac options``."""

    gap_tol: float = option(1e-3, "relative gap (bound - value) / value at which the "
                            "bound's refinement stops, in (0, 1)", low=0.0, low_open=True)
    bound_cells: int | None = option(None, "cell bounds the bound's refinement computes "
                                     "per scheme at most (default "
                                     f"{DEFAULT_BOUND_CELLS})", kind=int, low=0.0)
    pixel_elements: float | None = option(None, "elements the bound's last step, the pixel "
                                          "DP, processes at most (default "
                                          f"{DEFAULT_PIXEL_ELEMENTS:.0e})", kind=float,
                                          low=0.0)
    time_limit_s: float | None = option(None, "optional wall-clock cap of the bound's "
                                        "refinement per scheme, s (default: none; a cap "
                                        "makes the bound depend on the machine's load)",
                                        kind=float, low=0.0, low_open=True)
    grid_spacing_m: float | None = option(None, "spacing of the F* map, m (default "
                                          "V_max/2)", kind=float, low=0.0, low_open=True)
    raster_spacing_m: float | None = option(None, "spacing of the DP raster, m (default "
                                            "V_max/12)", kind=float, low=0.0,
                                            low_open=True)
    band_spacing_m: float | None = option(None, "spacing of the refined map within "
                                          "V_max/2 of the first DP path, m (default "
                                          "V_max/4)", kind=float, low=0.0, low_open=True)
    cell_m: float | None = option(None, "side of the bound's initial cells, m (default "
                                  "V_max/3)", kind=float, low=0.0, low_open=True)
    polish: bool = option(True, "polish the DP path with the joint NLP")
    bound: bool = option(True, "compute the upper bound (false: none is reported)")

    def __post_init__(self) -> None:
        if not float(self.gap_tol) < 1.0:
            raise ScenarioError("options.global.gap_tol", f"is {self.gap_tol!r}",
                                "use a relative gap in (0, 1), e.g. 1e-3")

    def spacings(self, sc: Scenario) -> tuple[float, float, float]:
        V = sc.v_step_m
        return (self.grid_spacing_m or V / 2.0, self.raster_spacing_m or V / 12.0,
                self.band_spacing_m or V / 4.0)


# --------------------------------------------------------------------------- validation
def validate(sections: Mapping[str, type], options: Mapping[str, Any] | None,
             method: str = "") -> dict[str, Any]:
    """Check a nested options mapping against a method's sections, before any solve.

    Parameters
    ----------
    sections : mapping of str -> dataclass type
        The sections the method accepts (``MethodEntry.options``).
    options : mapping or None
        ``{section: {key: value}}``.
    method : str
        For the messages.

    Returns
    -------
    dict
        The options as given (same keys), with each section's values checked and converted
        (e.g. an int where a float is expected stays a number; a list of extra starts a
        tuple).

    Raises
    ------
    ScenarioError
        Naming ``options.<section>`` or ``options.<section>.<key>``, what is wrong and the
        fix (the closest valid name for a typo, the valid names otherwise).
    """
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ScenarioError("options", f"must be a mapping of sections, got "
                            f"{type(options).__name__}", 'e.g. {"ao": {"max_outer": 10}}')
    out: dict[str, Any] = {}
    for name, values in options.items():
        if name not in sections:
            where = f" of method {method!r}" if method else ""
            raise ScenarioError(f"options.{name}", f"unknown section{where}",
                                _suggest(str(name), tuple(sections), "sections"))
        parsed = parse_section(sections[name], values, name)
        given = values.keys() if isinstance(values, Mapping) else ()
        full = as_dict(parsed)
        out[name] = (full if sections[name] is IpoptOptions
                     else {k: full[k] for k in given})
    return out


def as_dict(section: Any) -> dict[str, Any]:
    """A section's options as a plain dict (``to_dict`` of ours, the fields of any other
    dataclass)."""
    if hasattr(section, "to_dict"):
        return section.to_dict()
    return {f.name: getattr(section, f.name) for f in dataclasses.fields(section)}


def restrict(sections: Mapping[str, type], options: Mapping[str, Any] | None
             ) -> dict[str, Any]:
    """The sections of ``options`` that a method accepts (for nested solves and for
    commands that pass one options mapping to several methods)."""
    return {k: v for k, v in dict(options or {}).items() if k in sections}


def given(options: Mapping[str, Any] | None, section: str) -> Mapping[str, Any]:
    """What a caller gave in ``section`` of a nested (validated) options mapping, as given
    (empty when nothing): a method's entry reads its sections by this, then turns each into
    its dataclass (`as_section`)."""
    return (options or {}).get(section) or {}


def as_section(cls: type, values: Any = None) -> Any:
    """One section's options as its dataclass ``cls``: the defaults for None, ``values``
    itself when it already is a ``cls``, else the mapping checked by `parse_section` (the
    fields it does not give at their defaults)."""
    if values is None:
        return cls()
    if isinstance(values, cls):
        return values
    return parse_section(cls, values, getattr(cls, "SECTION", cls.__name__))


def parse_section(cls: type, values: Any, section: str) -> Any:
    """Build the dataclass ``cls`` of one section from a mapping (see `validate`)."""
    if not isinstance(values, Mapping):
        raise ScenarioError(f"options.{section}", f"must be a mapping of options, got "
                            f"{type(values).__name__} {values!r}",
                            f"e.g. {{\"{section}\": {{...}}}}")
    if cls is IpoptOptions:
        return IpoptOptions(dict(values))
    fields = {f.name: f for f in dataclasses.fields(cls)}
    public = tuple(n for n, f in fields.items() if not f.metadata.get("internal"))
    for key in values:
        if key not in fields:
            raise ScenarioError(f"options.{section}.{key}", "unknown option",
                                _suggest(str(key), public, "options"))
    checked = {k: _check_value(section, fields[k], v) for k, v in values.items()}
    try:
        return cls(**checked)
    except ScenarioError:
        raise
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"options.{section}", str(exc)) from exc


def _check_value(section: str, f: dataclasses.Field, value: Any) -> Any:
    """One field's value, checked against its metadata (or its default's type)."""
    where = f"options.{section}.{f.name}"
    meta = f.metadata
    if "kind" in meta:
        kind, optional = meta["kind"], meta["optional"]
    else:  # a plain dataclass field: the type of its default
        default = (f.default if f.default is not dataclasses.MISSING
                   else f.default_factory() if f.default_factory is not dataclasses.MISSING
                   else None)
        kind, optional = (object if default is None else type(default)), default is None
        if isinstance(default, Mapping):
            kind = dict
    if value is None:
        if optional:
            return None
        raise ScenarioError(where, "must not be null", f"give a {_kind_name(kind)}")
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if float in kinds and int not in kinds:
        ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
        value = float(value) if ok else value
        if ok and not math.isfinite(value):
            raise ScenarioError(where, f"must be finite, got {value!r}")
    elif int in kinds:
        ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
        if not ok and isinstance(value, float) and value.is_integer():
            raise ScenarioError(where, f"must be an integer, got {value!r}",
                                f"write {int(value)}")
        value = int(value) if ok else value
    elif bool in kinds:
        ok = isinstance(value, bool)
    elif dict in kinds:
        ok = isinstance(value, Mapping)
        value = dict(value) if ok else value
    elif kinds == (object,):
        ok = True
    elif tuple in kinds or list in kinds:  # JSON has lists only
        ok = isinstance(value, list | tuple)
        value = tuple(value) if ok and tuple in kinds else value
    else:
        ok = isinstance(value, kinds)
    if not ok:
        raise ScenarioError(where, f"must be {_kind_name(kind)}, got {type(value).__name__} "
                            f"{value!r}")
    choices = meta.get("choices")
    if choices and value not in choices:
        hint = difflib.get_close_matches(str(value), choices, n=1, cutoff=0.5)
        raise ScenarioError(where, f"unknown value {value!r}",
                            (f"did you mean {hint[0]!r}? " if hint else "")
                            + "choose from " + ", ".join(choices))
    low = meta.get("low")
    if low is not None and isinstance(value, numbers.Real):
        if value < low or (meta.get("low_open") and value == low):
            rel = ">" if meta.get("low_open") else ">="
            raise ScenarioError(where, f"is {value!r}", f"use a value {rel} {low:g}")
    return value


def _kind_name(kind: Any) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    names = {int: "an integer", float: "a number", bool: "true or false", str: "a string",
             dict: "a mapping", tuple: "a list", list: "a list"}
    return " or ".join(dict.fromkeys(names.get(k, getattr(k, "__name__", str(k)))
                                     for k in kinds))


def _suggest(key: str, known: tuple[str, ...], what: str) -> str:
    close = difflib.get_close_matches(key, known, n=1, cutoff=0.5)
    hint = f"did you mean '{close[0]}'? " if close else ""
    return hint + f"valid {what}: " + ", ".join(known)


# --------------------------------------------------------------------------- listing
def describe(sections: Mapping[str, type]) -> list[str]:
    """Lines listing every option of ``sections``: name, default, meaning."""
    lines: list[str] = []
    for name, cls in sections.items():
        doc = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
        lines.append(f"  [{name}] {doc}")
        if cls is IpoptOptions:
            lines.append(f"    {'<name>':<20} {'':<11} any IPOPT option, e.g. "
                         "{\"mu_strategy\": \"adaptive\"}")
            continue
        for f in dataclasses.fields(cls):
            if f.metadata.get("internal"):
                continue
            default = (f.default if f.default is not dataclasses.MISSING
                       else f.default_factory())  # type: ignore[misc]
            shown = json.dumps(default)
            extra = ""
            if f.metadata.get("choices"):
                extra = " (" + " | ".join(f.metadata["choices"]) + ")"
            lines.append(f"    {f.name:<20} {shown:<11} {f.metadata.get('help', '')}{extra}")
    return lines
