"""The CasADi/IPOPT methods, registered by `nlp_isac.methods.toolkit` (their starts, options
and statistics in detail: docs/design/joint_nlp.md).

``ao_ipopt``
    The paper's AO (`nlp_isac.methods.ao.alternating_optimization`) with the SDR+SCA
    beamforming step and the exact IPOPT trajectory step (P4)
    (`nlp_isac.steps.trajectory_ipopt`). All four schemes.
``joint_nlp``
    The joint NLP of (P1) (`nlp_isac.methods.joint`) from the AO's own starting point (the
    AO with ``max_outer = 0``: initial candidates, one SDR+SCA step each), or from a verified
    ``warm_start`` (with its stored multipliers). Schemes proposed, no_sensing_security,
    straight_flight.
``joint_nlp_from_ao``
    The joint NLP from the ``ao`` result (``ao_ipopt`` with error disks or an energy
    budget), never worse than it; a passed AO result of the same scheme is reused.
``joint_nlp_cold``
    The joint NLP from a cold start (straight flight, MRT b, small isotropic A_s) with
    IPOPT's cold initialization; it ignores ``warm_start``.

Options: ``options["joint"]`` is a `nlp_isac.core.options.JointOptions` (plus
``extra_starts``, verified `Result` designs the NLP also starts from); ``options["ipopt"]``
the raw IPOPT options, reaching every IPOPT solve of the method. ``Result.stats`` holds
``solve_time_s`` (``warm_start_time_s`` + ``nlp_time_s``, without building solvers),
``build_time_s``, ``wall_time_s``, ``iterations`` (IPOPT, all runs), ``return_status`` and
``lam_g`` / ``lam_g_rows`` of the kept run.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from nlp_isac.backends.ipopt import Blocks
from nlp_isac.core.options import (
    AOOptions,
    BeamformingOptions,
    IpoptOptions,
    JointOptions,
    as_section,
    given,
    restrict,
)
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SchemeSpec
from nlp_isac.methods import joint
from nlp_isac.methods.ao import (
    AoSettings,
    alternating_optimization,
    ao_method_features,
    ao_settings,
)
from nlp_isac.methods.joint.users import users_start
from nlp_isac.methods.registry import Progress, methods, run_method
from nlp_isac.methods.toolkit import AO_OPTIONS, joint_applies
from nlp_isac.model import secrecy
from nlp_isac.model.verify import verify
from nlp_isac.steps.protocol import BEAMFORMING_STEPS, TRAJECTORY_STEPS

__all__ = [
    "JOINT_METHODS",
    "JOINT_SOLVER",
    "PER_SLOT_START_ITERATIONS",
    "USERS_START_ITERATIONS",
    "JointSettings",
    "joint_applies",
    "joint_settings",
    "map_multipliers",
    "start_beamforming_options",
    "users_start_options",
]


#: The joint-NLP method names.
JOINT_METHODS = ("joint_nlp", "joint_nlp_from_ao", "joint_nlp_cold")
#: ``stats["solver"]`` of the joint methods.
JOINT_SOLVER = "joint-nlp/casadi-ipopt-mumps"


# --------------------------------------------------------------------------- ao_ipopt
def _ao_ipopt(sc: Scenario, spec: SchemeSpec, options: dict[str, Any],
              warm_start: Result | None, progress: Progress | None) -> Result:
    step = TRAJECTORY_STEPS["ipopt"]
    return alternating_optimization(sc, spec, method="ao_ipopt", trajectory_step=step,
                                    options=ao_settings(options, step),
                                    warm_start=warm_start, progress=progress)


# --------------------------------------------------------------------------- helpers
@dataclass(frozen=True)
class JointSettings:
    """The joint methods' options as dataclasses (built once, at a method's entry, by
    `joint_settings`): ``joint`` for `nlp_isac.methods.joint.solve_joint_nlp` (its
    ``extra_starts`` read by the method, not the solve) and the raw ``ipopt`` options."""

    joint: JointOptions
    ipopt: IpoptOptions


def joint_settings(options: Mapping[str, Any], *, cold: bool = False) -> JointSettings:
    """The `JointSettings` of a method's nested (validated) options: the ``joint`` and
    ``ipopt`` sections as their dataclasses (``cold``: ``warm`` False unless given)."""
    section = given(options, "joint")
    joint_opts = as_section(JointOptions, section)
    if cold and "warm" not in section:
        joint_opts = replace(joint_opts, warm=False)
    return JointSettings(joint_opts, as_section(IpoptOptions, given(options, "ipopt")))


def map_multipliers(stats: dict[str, Any], rows: Blocks) -> np.ndarray | None:
    """Multipliers of an earlier joint solve (``stats["lam_g"]``), mapped family by family.

    Parameters
    ----------
    stats : dict
        ``Result.stats`` of a joint-NLP result (``lam_g``, ``lam_g_rows``).
    rows : Blocks
        Constraint rows of the target solver (`nlp_isac.methods.joint.constraint_rows`).

    Returns
    -------
    (rows.size,) float or None
        Families present in both keep their multipliers (same length required), missing
        families get 0 (e.g. (13d) when going from proposed to no_sensing_security); None when
        nothing can be mapped.
    """
    lam = stats.get("lam_g")
    src = stats.get("lam_g_rows")
    if lam is None or not isinstance(src, dict):
        return None
    lam = np.asarray(lam, dtype=float)
    out = np.zeros(rows.size)
    mapped = False
    for name, sl in rows.items():
        if name in src:
            a, b = (int(v) for v in src[name])
            if b - a == sl.stop - sl.start and b <= len(lam):
                out[sl] = lam[a:b]
                mapped = True
    return out if mapped and np.all(np.isfinite(out)) else None


#: A start of the joint NLP: (label, source Result or None, rho, b, A_s, the verifier's
#: (objective, ok) at it when already known, else None).
JointStart = tuple[str, Result | None, np.ndarray, np.ndarray, Any, tuple[float, bool] | None]


def _start_verdict(sc: Scenario, spec: SchemeSpec, r: Result | None) -> tuple[float, bool]:
    """The verifier's (objective, ok) of ``r`` as a design of this scheme's constraint set and
    shape (objective NaN unless ok), as `nlp_isac.methods.joint.solve_joint_nlp` judges a
    start, so that it need not verify the same arrays again."""
    if r is None or np.asarray(r.trajectory_m).shape != (sc.slots, 2):
        return float("nan"), False
    if spec.fixed_trajectory and not np.allclose(r.trajectory_m, secrecy.straight_trajectory(sc)):
        return float("nan"), False
    v = verify(sc, r.trajectory_m, r.b, r.A_s, caps=spec.sensing_security)
    return (v.objective if v.ok else float("nan")), v.ok


def _progress(progress: Progress | None, spec: SchemeSpec, method: str, **event: Any) -> None:
    if progress:
        progress({"scheme": spec.name, "method": method, **event})


def _run_joint(sc: Scenario, spec: SchemeSpec, method: str, settings: JointSettings,
               starts: Sequence[JointStart],
               *, t0: float, warm_start_time_s: float, progress: Progress | None,
               extra_stats: dict[str, Any], cold: bool = False) -> Result:
    """Run the joint NLP from each start; return the best verified point as a `Result`.

    ``starts`` are `JointStart` ``(label, source Result or None, rho, b, A_s, verdict)``;
    the source's stored multipliers are passed to IPOPT when its constraint families match,
    and a known verdict (`_start_verdict`, on this ``sc``) is not recomputed.
    """
    jopts = replace(settings.joint, extra_starts=())
    best: tuple[float, joint.JointNlpResult, str] | None = None
    runs: list[dict[str, Any]] = []
    history: list[dict[str, Any]] = []
    nlp_time = build_time = 0.0
    iterations = 0
    objective_history: list[float] = []
    for label, source, rho, b, A, verdict in starts:
        lam = None
        if source is not None and not cold:
            rows = joint.constraint_rows(sc.slots, caps=spec.sensing_security,
                                         fixed_trajectory=spec.fixed_trajectory)
            lam = map_multipliers(source.stats, rows)
        _progress(progress, spec, method, event="nlp",
                  message=f"joint NLP from {label}" + (" (with multipliers)" if lam is not None
                                                       else ""))
        out = joint.solve_joint_nlp(sc, rho, b, A, spec=spec, options=jopts,
                                    ipopt=settings.ipopt, lam_g0=lam, start_verdict=verdict)
        nlp_time += out.time_s - out.build_time_s
        build_time += out.build_time_s
        iterations += out.iterations
        if out.start_verified:
            objective_history.append(out.start_objective)
        run = {"start": label, "multipliers": lam is not None, "return_status": out.return_status,
               "status": str(out.status), "iterations": out.iterations,
               "ipopt_time_s": out.ipopt_time_s, "start_objective": out.start_objective,
               "ipopt_objective": out.ipopt_objective, "objective": out.objective,
               "verified": out.verified, "from_ipopt": out.from_ipopt, "message": out.message}
        runs.append(run)
        history.append({"stage": "nlp", **run})
        score = out.objective if out.verified else -np.inf
        if best is None or score > best[0] or (not best[1].verified and out.verified):
            best = (score, out, label)
    assert best is not None
    _, out, label = best
    if out.verified:
        objective_history.append(out.objective)
    stats: dict[str, Any] = {
        **extra_stats,
        **out.stats(),
        "solver": JOINT_SOLVER,
        "warm_start": label,
        "warm_start_time_s": warm_start_time_s,
        "nlp_time_s": nlp_time,
        "build_time_s": build_time,
        "solve_time_s": warm_start_time_s + nlp_time,
        "wall_time_s": time.perf_counter() - t0,
        "iterations": iterations,
        "ipopt_iterations": out.iterations,
        "nlp_runs": runs,
    }
    _progress(progress, spec, method, event="outer", iteration=1, objective=out.objective,
              time_s=time.perf_counter() - t0)
    message = out.message if len(starts) == 1 else f"best of {len(starts)} runs (from {label}): " \
        f"{out.message}"
    return Result(spec.name, method, out.status, out.trajectory_m, out.b, out.A_s,
                  np.asarray(objective_history, dtype=float), stats, message=message,
                  history=history)


def _extra_starts(sc: Scenario, spec: SchemeSpec, settings: JointSettings
                  ) -> list[JointStart]:
    out: list[JointStart] = []
    for r in settings.joint.extra_starts:
        verdict = _start_verdict(sc, spec, r) if isinstance(r, Result) else (np.nan, False)
        if verdict[1]:
            out.append((f"{r.scheme}/{r.method}", r, r.trajectory_m, r.b, r.A_s, verdict))
    return out


def _no_users_start(sc: Scenario, spec: SchemeSpec, stats: dict[str, Any], t0: float
                    ) -> Result:
    """No verified K-user SDR start: a failed result (zero beams), nothing run."""
    N, K, M = sc.slots, sc.n_users, sc.antennas
    start = Result(spec.name, "joint_nlp", Status.FAILED, secrecy.straight_trajectory(sc),
                   np.zeros((N, K, M), complex), np.zeros((N, M, M), complex), np.zeros(0),
                   stats, message="no verified K-user SDR design on any initial trajectory")
    return _infeasible(sc, spec, "joint_nlp", start, t0)


def _infeasible(sc: Scenario, spec: SchemeSpec, method: str, start: Result, t0: float
                ) -> Result:
    """No verified starting design: report the start's status, run nothing."""
    stats = {**start.stats, "solver": JOINT_SOLVER, "solve_time_s": time.perf_counter() - t0,
             "iterations": 0, "warm_start": "none"}
    status = start.status if start.status is not Status.CONVERGED else Status.FAILED
    return Result(spec.name, method, status, start.trajectory_m, start.b, start.A_s,
                  np.zeros(0), stats, message=start.message or "no verified starting design")


# --------------------------------------------------------------------------- the methods
def _joint_nlp(sc: Scenario, spec: SchemeSpec, options: dict[str, Any],
               warm_start: Result | None, progress: Progress | None) -> Result:
    t0 = time.perf_counter()
    settings = joint_settings(options)
    verdict = _start_verdict(sc, spec, warm_start)
    starts: list[JointStart]
    if verdict[1]:
        assert warm_start is not None
        starts = [(f"{warm_start.scheme}/{warm_start.method}", warm_start,
                   warm_start.trajectory_m, warm_start.b, warm_start.A_s, verdict)]
        extra = {"initial_trajectory": f"warm start ({warm_start.scheme}/{warm_start.method})"}
        t_ws = 0.0
    elif sc.n_users > 1:   # the K-user per-slot SDR recovery along the initial trajectories
        found, extra = users_start(sc, spec, users_start_options(given(options, "beamforming")))
        t_ws = time.perf_counter() - t0
        if found is None:
            return _no_users_start(sc, spec, extra, t0)
        starts = [("sdr", None, found[1], found[2], found[3], None)]
    else:
        # the AO's own starting point: initial candidates + one beamforming step each
        start = AoSettings(ao=AOOptions(max_outer=0),
                           beamforming=start_beamforming_options(sc, given(options,
                                                                           "beamforming")))
        sdr = alternating_optimization(sc, spec, method="joint_nlp", options=start)
        t_ws = time.perf_counter() - t0
        extra = {k: sdr.stats[k] for k in ("initial_trajectory", "initial_candidates",
                                           "beamforming_time_s", "beamforming_iterations")
                 if k in sdr.stats}
        verdict = _start_verdict(sc, spec, sdr)
        if not verdict[1]:
            return _infeasible(sc, spec, "joint_nlp", sdr, t0)
        starts = [("sdr", None, sdr.trajectory_m, sdr.b, sdr.A_s, verdict)]
    starts += _extra_starts(sc, spec, settings)
    return _run_joint(sc, spec, "joint_nlp", settings, starts, t0=t0, warm_start_time_s=t_ws,
                      progress=progress, extra_stats=extra)


#: SCA iterations of ``joint_nlp``'s SDR start with several eavesdropper rows.
PER_SLOT_START_ITERATIONS = 1


def start_beamforming_options(sc: Scenario, section: Mapping[str, Any] | None
                              ) -> BeamformingOptions:
    """The beamforming options of ``joint_nlp``'s start: the caller's (validated)
    ``beamforming`` section as its dataclass; with several eavesdropper rows (more than one
    eavesdropper, or an error disk) and no ``max_iterations`` given,
    `PER_SLOT_START_ITERATIONS` SCA iterations.

    There the SDR step solves one SDP per slot and, with disks, exchange rounds per
    iteration (about 0.5 s per SCA iteration on 2 targets and 2 eavesdroppers with 5 m
    disks, against 0.1 s for the paper's one problem over all slots), while the joint NLP,
    which moves the trajectory and exchanges disk samples itself, reached the same design
    from the first verified iterate on the scenarios measured (`scripts/bench_nodes.py`).
    The paper's shape (one exact eavesdropper) keeps the full SDR+SCA start. Its slots'
    programs are solved one by one (``per_slot``, unless the section says otherwise): one
    cvxpy problem over N slots took 20 s to compile at N = 192; on the paper's scenario the
    start moves by 1e-7 relative and the joint NLP's designs by 1e-15 at most.
    """
    section = section or {}
    bf = as_section(BeamformingOptions, section)
    if "per_slot" not in section:
        bf = replace(bf, per_slot=True)
    if (sc.n_eavesdroppers > 1 or sc.uncertain) and "max_iterations" not in section:
        bf = replace(bf, max_iterations=PER_SLOT_START_ITERATIONS)
    return bf


#: SCA iterations per slot of ``joint_nlp``'s K-user SDR start (`users_start_options`).
USERS_START_ITERATIONS = 3


def users_start_options(section: Mapping[str, Any] | None) -> BeamformingOptions:
    """The beamforming options of ``joint_nlp``'s K-user start: the caller's (validated)
    ``beamforming`` section; without ``max_iterations``, `USERS_START_ITERATIONS`.

    The per-slot K-user SDR costs about 0.4 s per SCA iteration and slot at K = 3, M = 8
    (8 slots, two initial candidates: 115 s with the default 30, i.e. 10 used per slot,
    against 3.4 s for the NLP). From 3 iterations the NLP reached the design of the full
    start (7.0594 bps/Hz on a random K = 3, M = 8 placement, the start 6.364 against 6.737);
    from 1 it stopped at a worse one (6.712).
    """
    section = section or {}
    bf = as_section(BeamformingOptions, section)
    if "max_iterations" not in section:
        bf = replace(bf, max_iterations=USERS_START_ITERATIONS)
    return bf


def _warm_ao_method(sc: Scenario, spec: SchemeSpec) -> str:
    """The AO that warm-starts ``joint_nlp_from_ao``: the paper's ``ao`` when it honours the
    scenario's features, else ``ao_ipopt`` (error disks, energy budget: the trust-region step
    takes neither)."""
    return "ao" if sc.features <= methods()["ao"].features_for(spec) else "ao_ipopt"


def _joint_nlp_from_ao(sc: Scenario, spec: SchemeSpec, options: dict[str, Any],
                       warm_start: Result | None, progress: Progress | None) -> Result:
    t0 = time.perf_counter()
    ao_method = _warm_ao_method(sc, spec)
    if (warm_start is not None and warm_start.method == ao_method
            and warm_start.scheme == spec.name and warm_start.verified):
        ao_result = warm_start
        extra = {"ao_reused": True}
    else:
        # the SCA step's "trajectory" section does not apply to the IPOPT step
        ao_opts = restrict(AO_OPTIONS if ao_method == "ao" else _AO_IPOPT_START, options)
        ao_result = run_method(sc, spec.name, ao_method, options=ao_opts,
                               warm_start=warm_start, progress=progress)
        extra = {"ao_reused": False}
    extra.update({"ao_method": ao_method, "ao_objective": ao_result.objective,
                  "ao_status": str(ao_result.status), "ao_iterations": ao_result.iterations,
                  "initial_trajectory": ao_result.stats.get("initial_trajectory")})
    verdict = _start_verdict(sc, spec, ao_result)
    if not verdict[1]:
        return _infeasible(sc, spec, "joint_nlp_from_ao", ao_result, t0)
    starts: list[JointStart] = [(ao_method, ao_result, ao_result.trajectory_m, ao_result.b,
                                 ao_result.A_s, verdict)]
    starts += _extra_starts(sc, spec, joint_settings(options))
    return _run_joint(sc, spec, "joint_nlp_from_ao", joint_settings(options), starts, t0=t0,
                      warm_start_time_s=ao_result.solve_time_s, progress=progress,
                      extra_stats=extra)


def _joint_nlp_cold(sc: Scenario, spec: SchemeSpec, options: dict[str, Any],
                    warm_start: Result | None, progress: Progress | None) -> Result:
    t0 = time.perf_counter()
    rho, b, A = joint.cold_start(sc, spec=spec)
    return _run_joint(sc, spec, "joint_nlp_cold", joint_settings(options, cold=True),
                      [("cold", None, rho, b, A, None)], t0=t0, warm_start_time_s=0.0,
                      progress=progress, extra_stats={"initial_trajectory": "straight"},
                      cold=True)


#: The sections ``joint_nlp_from_ao`` hands to its ``ao_ipopt`` start.
_AO_IPOPT_START = {"ao": AOOptions, "beamforming": BeamformingOptions, "ipopt": IpoptOptions}
#: What the CasADi methods honour (`nlp_isac.core.features.FEATURES`): several targets and
#: eavesdroppers, error disks (disk samples exchanged until the rigorous check passes) and the
#: energy budget (a smooth conservative row of every NLP with a free trajectory).
#: Several users (K >= 2), under either objective (the min by an epigraph variable,
#: `nlp_isac.methods.joint.layout`), also with error disks (each stream's worst distance
#: exchanged into the shared samples, `nlp_isac.symbolic.exchange_samples`).
NLP_FEATURES = frozenset({"multiple_nodes", "uncertainty", "energy_budget", "multiple_users",
                          "disks_with_users", "max_min_fairness"})


def sdr_start_features(spec: SchemeSpec) -> frozenset[str]:
    """``joint_nlp``: what the NLP and its start (the AO's beamforming step; for several users
    the K-user per-slot SDR, `nlp_isac.methods.joint.users`, which takes the least user's
    rate per slot for the min objective and error disks at sampled rows, scaled into the
    caps over each disk) both honour."""
    users = ({"multiple_users", "disks_with_users", "max_min_fairness"}
             if spec.beam == "optimized" else set())
    return NLP_FEATURES & (BEAMFORMING_STEPS[spec.beam].features | users)


def from_ao_features(spec: SchemeSpec) -> frozenset[str]:
    """``joint_nlp_from_ao``: what the NLP and one of its warm-start AOs honour (so not the
    min objective with several users for the optimized beams: neither AO's SDR step takes
    it)."""
    table = methods()
    return NLP_FEATURES & (table["ao"].features_for(spec) | table["ao_ipopt"].features_for(spec))


def cold_features(spec: SchemeSpec) -> frozenset[str]:
    """``joint_nlp_cold``: what the NLP honours."""
    return NLP_FEATURES


#: The per-scheme features of method ``ao_ipopt``.
ao_ipopt_features = ao_method_features("ipopt")
