"""The schemes (Section IV of the paper) as data: what each one optimizes.

``proposed``             (P1) as stated.
``no_sensing_security``  (P1) without the eavesdropper beampattern cap (13d).
``straight_flight``      uniform-speed straight line; beamforming by the SDR+SCA step.
``mrt``                  the MRT information beam, A_s = 0; the trajectory by SCA.

Every method, step, plot and study reads a scheme's semantics from its `SchemeSpec`; no
module below ``methods`` tests a scheme's name.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

from nlp_isac.core.errors import ScenarioError, echo

if TYPE_CHECKING:
    from nlp_isac.core.result import Result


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


def did_you_mean(name: str, known: tuple[str, ...]) -> str:
    close = difflib.get_close_matches(name, known, n=1, cutoff=0.5)
    return (f"did you mean {close[0]!r}? " if close else "") + "choose from " + ", ".join(known)


def scheme_spec(name: str) -> SchemeSpec:
    """The `SchemeSpec` of ``name`` (a `ScenarioError` naming --schemes when unknown)."""
    if name not in SCHEMES:
        raise ScenarioError("--schemes", f"unknown scheme {echo(name)}",
                            did_you_mean(name, tuple(SCHEMES)))
    return SCHEMES[name]
