"""The schemes (Section IV of the paper) as data: what each one optimizes.

``proposed``             (P1) as stated.
``no_sensing_security``  (P1) without the eavesdropper beampattern cap (13d).
``straight_flight``      uniform-speed straight line; beamforming by the SDR+SCA step.
``mrt``                  the MRT information beam, A_s = 0; the trajectory by SCA (K users:
                         per-user MRT, the power split equally).
``zf``                   zero-forcing user beams (out of the other users' span, and the
                         eavesdroppers' where M allows), A_s by SDP; K <= M. Not in the
                         default scheme lists (`default_schemes`): asked for by name.

Every method, step, plot, study and floor check reads a scheme's semantics, its relations
(``relaxes``, ``baseline_of``) and its display (``label``, ``color``, ...) from its
`SchemeSpec`; none tests a scheme's name.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

from nlp_isac.core.errors import ScenarioError, echo
from nlp_isac.core.scenario import check_user_count

if TYPE_CHECKING:
    from nlp_isac.core.result import Result
    from nlp_isac.core.scenario import Scenario


@dataclass(frozen=True)
class SchemeSpec:
    """What a scheme optimizes, how it relates to the others and how it is shown.

    Attributes
    ----------
    name : str
    sensing_security : bool
        Keep the eavesdropper cap (13d).
    fixed_trajectory : bool
        Straight flight (no trajectory optimization).
    beam : str
        The beamforming step, a key of `nlp_isac.steps.protocol.BEAMFORMING_STEPS`: ``"optimized"``
        (SDR+SCA, or the joint NLP's own beams), ``"mrt"`` (the closed-form MRT beam) or
        ``"zf"`` (zero forcing).
    label : str
        The display name of plots and tables (default: the name).
    short : str
        The abbreviation of progress lines (default: the name).
    color, marker : str
        The matplotlib line colour and marker of the scheme's curves (default: chosen by
        the plot).
    relaxes : str or None
        The scheme this one relaxes: every design of that scheme is feasible here, so this
        one starts from its verified design (`warm_start_for`, run first by `solve_order`)
        and never reports less (a floor check).
    baseline_of : str or None
        The scheme this one is a baseline of: the paper claims that scheme does better
        (a floor check on means, not a guarantee).
    users_within_antennas : bool
        The scheme serves at most M users (zero forcing): `check_scheme_scenario` refuses
        K > M before any solve.
    default : bool
        In the default scheme lists of ``compare``, ``sweep`` and the docs (`default_schemes`).
    """

    name: str
    sensing_security: bool
    fixed_trajectory: bool
    beam: str
    label: str = ""
    short: str = ""
    color: str = ""
    marker: str = ""
    relaxes: str | None = None
    baseline_of: str | None = None
    users_within_antennas: bool = False
    default: bool = True

    def __post_init__(self) -> None:
        for attr in ("label", "short"):
            if not getattr(self, attr):
                object.__setattr__(self, attr, self.name)


SCHEMES: dict[str, SchemeSpec] = {
    "proposed": SchemeSpec("proposed", True, False, "optimized", label="proposed",
                           short="prop", color="tab:blue", marker="o"),
    "no_sensing_security": SchemeSpec("no_sensing_security", False, False, "optimized",
                                      label="without sensing security", short="nss",
                                      color="tab:orange", marker="s", relaxes="proposed"),
    "straight_flight": SchemeSpec("straight_flight", True, True, "optimized",
                                  label="straight flight", short="sf", color="tab:green",
                                  marker="^", baseline_of="proposed"),
    "mrt": SchemeSpec("mrt", True, False, "mrt", label="MRT beamforming", short="mrt",
                      color="tab:purple", marker="D", baseline_of="proposed"),
    "zf": SchemeSpec("zf", True, False, "zf", label="zero forcing", short="zf",
                     color="tab:brown", marker="v", baseline_of="proposed",
                     users_within_antennas=True, default=False),
}


def default_schemes() -> tuple[str, ...]:
    """The schemes run when none are named (`SchemeSpec.default`), in the order of `SCHEMES`."""
    return tuple(s.name for s in SCHEMES.values() if s.default)


def check_scheme_scenario(spec: SchemeSpec, sc: Scenario) -> None:
    """Refuse a scenario scheme ``spec`` cannot serve, before any solve (a `ScenarioError`
    naming the field): more users than antennas for `SchemeSpec.users_within_antennas`."""
    if spec.users_within_antennas:
        check_user_count(sc, sc.antennas, f"scheme {spec.name} (zero forcing, M = "
                         f"{sc.antennas} antennas)")


def own_schemes() -> list[str]:
    """The schemes of their own, neither a relaxation nor a baseline (``proposed``): those
    the others are measured against."""
    return [s.name for s in SCHEMES.values() if s.relaxes is None and s.baseline_of is None]


def relaxations_of(name: str) -> list[str]:
    """The schemes that relax ``name`` (`SchemeSpec.relaxes`), in the order of `SCHEMES`."""
    return [s.name for s in SCHEMES.values() if s.relaxes == name]


def baselines_of(name: str) -> list[str]:
    """The baselines of ``name`` (`SchemeSpec.baseline_of`), in the order of `SCHEMES`."""
    return [s.name for s in SCHEMES.values() if s.baseline_of == name]


def warm_start_for(spec: SchemeSpec, results: Mapping[str, Result]) -> Result | None:
    """The verified result among ``results`` that starts ``spec`` (the one of the scheme it
    relaxes), or None."""
    if spec.relaxes is None:
        return None
    r = results.get(spec.relaxes)
    return r if r is not None and r.verified else None


def solve_order(names: Iterable[str]) -> list[str]:
    """``names`` reordered so that every relaxation runs after the scheme it relaxes (stable
    otherwise)."""
    names = list(dict.fromkeys(names))
    out: list[str] = []

    def visit(name: str, seen: tuple[str, ...] = ()) -> None:
        if name in out or name in seen:
            return
        src = SCHEMES[name].relaxes if name in SCHEMES else None
        if src is not None and src in names:
            visit(src, seen + (name,))
        out.append(name)

    for name in names:
        visit(name)
    return out


def did_you_mean(name: str, known: tuple[str, ...]) -> str:
    close = difflib.get_close_matches(name, known, n=1, cutoff=0.5)
    return (f"did you mean {close[0]!r}? " if close else "") + "choose from " + ", ".join(known)


def scheme_spec(name: str) -> SchemeSpec:
    """The `SchemeSpec` of ``name`` (a `ScenarioError` naming --schemes when unknown)."""
    if name not in SCHEMES:
        raise ScenarioError("--schemes", f"unknown scheme {echo(name)}",
                            did_you_mean(name, tuple(SCHEMES)))
    return SCHEMES[name]
