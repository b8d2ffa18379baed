"""Alternating optimization (the paper's Section III): beamforming step, trajectory step, repeat.

Every iterate is feasible: the beamforming step returns its best verified point and the
trajectory step only accepts steps that keep the true constraints, so the objective after each
outer iteration is the verified average secrecy rate, and it never decreases.

Initial trajectory (left open by the paper): the best, after one beamforming step, of the
candidates of `nlp_isac.planning.initial.initial_candidates` (a dynamic-programming path over a
proxy secrecy map, and the straight line when feasible), each pulled within the energy budget
(`nlp_isac.model.energy.within_budget`) when the scenario sets one; or the point of a verified warm
start.

Registered as method ``ao`` (the trust-region SCA trajectory step) by `nlp_isac.methods.toolkit`,
beside ``ao_ipopt``, the same loop with the IPOPT trajectory step (`nlp_isac.methods.nlp`).
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nlp_isac.core.options import (
    AOOptions,
    BeamformingOptions,
    IpoptOptions,
    as_section,
    given,
)
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SchemeSpec
from nlp_isac.methods.registry import Progress
from nlp_isac.model import energy, secrecy
from nlp_isac.model.verify import verify
from nlp_isac.planning import initial
from nlp_isac.steps.protocol import (
    BEAMFORMING_STEPS,
    TRAJECTORY_STEPS,
    BeamformingStep,
    TrajectoryStep,
    ao_features,
    check_ao_users,
)
from nlp_isac.steps.sdr import BeamformingResult


def _zeros_like_design(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    shape = (sc.slots, sc.antennas) if sc.n_users == 1 else (sc.slots, sc.n_users, sc.antennas)
    return (np.zeros(shape, complex),
            np.zeros((sc.slots, sc.antennas, sc.antennas), complex))


@dataclass(frozen=True)
class AoSettings:
    """The AO's options, each section its dataclass (built once, at a method's entry, by
    `ao_settings`).

    Attributes
    ----------
    ao : AOOptions
    beamforming : BeamformingOptions
    trajectory : dataclass or None
        The trajectory step's ``options_type`` (None: its defaults).
    ipopt : IpoptOptions
        The method's raw IPOPT options (read by an IPOPT trajectory step).
    """

    ao: AOOptions = field(default_factory=AOOptions)
    beamforming: BeamformingOptions = field(default_factory=BeamformingOptions)
    trajectory: Any = None
    ipopt: IpoptOptions = field(default_factory=IpoptOptions)


def ao_settings(options: Mapping[str, Any] | AoSettings | None,
                trajectory_step: TrajectoryStep) -> AoSettings:
    """The AO's `AoSettings` from a method's nested (validated) options: each section turned
    into its dataclass (`nlp_isac.core.options.as_section`); an `AoSettings` as it is."""
    if isinstance(options, AoSettings):
        return options
    return AoSettings(as_section(AOOptions, given(options, "ao")),
                      as_section(BeamformingOptions, given(options, "beamforming")),
                      as_section(trajectory_step.options_type, given(options, "trajectory")),
                      as_section(IpoptOptions, given(options, "ipopt")))


def alternating_optimization(sc: Scenario, spec: SchemeSpec, *, method: str = "ao",
                             trajectory_step: TrajectoryStep = TRAJECTORY_STEPS[
                                 "trust_region_sca"],
                             options: AoSettings | Mapping[str, Any] | None = None,
                             warm_start: Result | None = None,
                             progress: Progress | None = None) -> Result:
    """Run the AO of the paper for scheme ``spec``.

    Parameters
    ----------
    spec : SchemeSpec
        The scheme: ``sensing_security`` (keep the eavesdropper cap (13d)),
        ``fixed_trajectory`` (straight flight: only the beamforming step runs) and ``beam``
        (the beamforming step, a key of `nlp_isac.steps.protocol.BEAMFORMING_STEPS`).
    trajectory_step : TrajectoryStep
        `nlp_isac.steps.protocol.TrustRegionSca` (the paper) or `IpoptTrajectory`.
    options : AoSettings or mapping, optional
        The `AoSettings`, or the nested ``{"ao": ..., "beamforming": ..., "trajectory": ...,
        "ipopt": ...}`` they are built from (`ao_settings`, once, here).
    warm_start : Result, optional
        A verified design to start from (e.g. the proposed design for the relaxation without
        sensing security).

    Returns
    -------
    Result
        Unverified (the caller runs `nlp_isac.methods.registry.finalize`), holding the best verified
        iterate, with the objective after every outer iteration.
    """
    bstep: BeamformingStep = BEAMFORMING_STEPS[spec.beam]
    check_ao_users(sc, spec, trajectory_step)  # K users: what the steps take, before a solve
    settings = ao_settings(options, trajectory_step)
    bf_opts, scheme, fixed_trajectory = settings.beamforming, spec.name, spec.fixed_trajectory
    t0 = time.perf_counter()
    stats: dict[str, Any] = {}
    beams = _BeamCalls(bstep, sc, spec, bf_opts)
    # ---- start
    start = _starting_point(sc, beams, warm_start, spec=spec, stats=stats)
    if start is None:
        b, A = _zeros_like_design(sc)
        rho = secrecy.straight_trajectory(sc)
        return Result(scheme, method, Status.INFEASIBLE, rho, b, A, np.zeros(0),
                      {"solve_time_s": time.perf_counter() - t0, "iterations": 0,
                       "solver": _solver_name(bstep, bf_opts, trajectory_step), **stats},
                      message="no feasible starting design found"
                      + "".join(f"; {name}: {why}" for name, why in
                                stats.get("initial_failures", {}).items()))
    rho, bf = start
    if progress:
        progress({"event": "start", "scheme": scheme, "method": method,
                  "objective": bf.objective, "initial": stats.get("initial_trajectory")})
    # ---- the outer loop
    loop = _OuterLoop(rho, bf.b, bf.A_s, bf.objective)
    if fixed_trajectory:
        loop.status, loop.message = bf.status, bf.message or "beamforming step finished"
    else:
        loop.run(sc, beams, trajectory_step, settings, spec=spec, progress=progress,
                 method=method, t0=t0, stats=stats)
    # ---- stats
    stats.update({
        "solve_time_s": time.perf_counter() - t0,
        "iterations": len(loop.objective_history) - 1,
        "solver": _solver_name(bstep, bf_opts, trajectory_step, fixed_trajectory),
        "beamforming_time_s": beams.time_s,
        "trajectory_time_s": loop.t_tr,
        "beamforming_iterations": beams.iterations,
        "trajectory_iterations": loop.it_tr,
        **beams.users_stats(),
    })
    return Result(scheme, method, loop.status, loop.rho, loop.b, loop.A,
                  np.asarray(loop.objective_history), stats, message=loop.message,
                  history=loop.history)


class _BeamCalls:
    """The beamforming step as the AO calls it, its time and iterations summed."""

    def __init__(self, step: BeamformingStep, sc: Scenario, spec: SchemeSpec,
                 options: BeamformingOptions) -> None:
        self.step, self.sc, self.spec, self.options = step, sc, spec, options
        self.time_s = 0.0
        self.iterations = 0
        self.rank_one_slots = self.sdr_slots = 0

    def __call__(self, rho: np.ndarray, init: tuple[np.ndarray, np.ndarray] | None
                 ) -> BeamformingResult:
        r = self.step.solve(self.sc, rho, spec=self.spec, init=init,
                            options=self.options)
        self.time_s += r.time_s
        self.iterations += r.iterations
        self.rank_one_slots += int(getattr(r, "rank_one_slots", 0))
        self.sdr_slots += int(getattr(r, "sdr_slots", 0))
        return r

    def users_stats(self) -> dict[str, Any]:
        """For the K-user SDR step (K > 1): how many of its per-slot SDR solutions, over
        every call, were already rank one (no such keys for one user)."""
        if self.sdr_slots == 0:
            return {}
        return {"sdr_rank_one_slots": self.rank_one_slots, "sdr_slots": self.sdr_slots,
                "sdr_rank_one_fraction": self.rank_one_slots / self.sdr_slots}


def _starting_point(sc: Scenario, beams: _BeamCalls, warm_start: Result | None, *,
                    spec: SchemeSpec, stats: dict[str, Any]
                    ) -> tuple[np.ndarray, BeamformingResult] | None:
    """(rho, its beamforming step) to start from: a verified warm start, else the best
    initial candidate after one beamforming step (``stats`` records which), or None."""
    start: tuple[np.ndarray, BeamformingResult] | None = None
    fixed_trajectory = spec.fixed_trajectory
    if warm_start is not None and warm_start.trajectory_m.shape == (sc.slots, 2):
        v = verify(sc, warm_start.trajectory_m, warm_start.b, warm_start.A_s,
                   caps=spec.sensing_security)
        if v.ok and (not fixed_trajectory or np.allclose(warm_start.trajectory_m,
                                                         secrecy.straight_trajectory(sc))):
            rho = np.array(warm_start.trajectory_m, dtype=float)
            b0 = warm_start.beam if sc.n_users == 1 else warm_start.b
            # the beamforming steps work on dense covariances (a factored A_s formed)
            start = (rho, beams(rho, (b0, np.asarray(warm_start.A_s))))
            stats["initial_trajectory"] = f"warm start ({warm_start.scheme}/{warm_start.method})"
    if start is None:
        if fixed_trajectory:
            candidates = {"straight": secrecy.straight_trajectory(sc)}
        else:
            candidates = initial.initial_candidates(sc, spec=spec)
            # a start over the energy budget is pulled towards the least-energy flight
            for name, rho in list(candidates.items()):
                fit = energy.within_budget(sc, rho)
                if fit is not rho:
                    del candidates[name]
                    candidates[f"{name} (within the energy budget)"] = fit
        scores, failures = {}, {}
        for name, rho in candidates.items():
            r = beams(rho, None)
            scores[name] = r.objective if r.feasible else float("-inf")
            if not r.feasible:
                failures[name] = r.message or r.status.value
            if r.feasible and (start is None or r.objective > start[1].objective):
                start = (rho, r)
                stats["initial_trajectory"] = name
        stats["initial_candidates"] = scores
        if start is None and failures:
            stats["initial_failures"] = failures   # each candidate's beamforming message
    return start


class _OuterLoop:
    """The AO's outer iterations from a verified design: the best verified iterate, the
    objective after each iteration, and why the loop stopped."""

    def __init__(self, rho: np.ndarray, b: np.ndarray, A: np.ndarray, f: float) -> None:
        self.rho, self.b, self.A, self.f = rho, b, A, f
        self.objective_history = [f]
        self.history: list[dict[str, Any]] = []
        self.status = Status.ITERATION_LIMIT
        self.message = ""
        self.t_tr = 0.0
        self.it_tr = 0

    def run(self, sc: Scenario, beams: _BeamCalls, trajectory_step: TrajectoryStep,
            settings: AoSettings, *, spec: SchemeSpec, progress: Progress | None,
            method: str, t0: float, stats: dict[str, Any]) -> None:
        """Trajectory step, beamforming step, repeat (a step that fails or crashes stops
        the loop at the last verified iterate)."""
        accept = beams.step.acceptor(sc, spec=spec, tol=1e-9)
        ao, scheme = settings.ao, spec.name
        small = 0
        for k in range(1, int(ao.max_outer) + 1):
            t_it = time.perf_counter()
            rho, b, A, f = self.rho, self.b, self.A, self.f
            try:
                tr = trajectory_step(sc, rho, b, A, spec=spec, options=settings.trajectory,
                                     ipopt=settings.ipopt, accept=accept)
                self.t_tr += tr.time_s
                self.it_tr += tr.iterations
                rho_new = tr.trajectory_m
                new = beams(rho_new, (b, A))
            except Exception as exc:  # a backend crashed: keep the last verified iterate
                self.status = Status.SOLVER_ERROR
                self.message = f"outer iteration {k}: {type(exc).__name__}: {exc}"
                stats["traceback"] = traceback.format_exc(limit=5)
                break
            gain = new.objective - f if new.feasible else float("nan")
            if gain > 0.0:
                self.rho, self.b, self.A, self.f = rho_new, new.b, new.A_s, new.objective
            f = self.f
            self.objective_history.append(f)
            self.history.append({"iteration": k, "objective": f,
                                 "trajectory_objective": tr.objective,
                                 "trajectory_iterations": tr.iterations,
                                 "trajectory_status": str(tr.status),
                                 "beamforming_iterations": new.iterations,
                                 "beamforming_status": str(new.status),
                                 "time_s": time.perf_counter() - t_it})
            if not new.feasible:  # the step lost feasibility: stop at the last verified point
                self.status = (new.status if new.status not in (Status.CONVERGED,
                                                                Status.ACCEPTABLE)
                               else Status.SOLVER_ERROR)
                self.message = f"outer iteration {k}: beamforming step failed ({new.message})"
                break
            if progress:
                progress({"event": "outer", "scheme": scheme, "method": method,
                          "iteration": k, "objective": f,
                          "time_s": time.perf_counter() - t0})
            small = small + 1 if gain <= float(ao.tolerance) * max(1.0, abs(f)) else 0
            if small >= int(ao.patience):
                self.status = Status.CONVERGED
                self.message = f"outer improvement below tolerance {small} times in a row"
                break
            limit = ao.time_limit_s
            if limit is not None and time.perf_counter() - t0 > float(limit):
                self.status, self.message = Status.ITERATION_LIMIT, "time limit reached"
                break
        else:
            self.message = "maximum number of outer iterations reached"


def _solver_name(bstep: BeamformingStep, bf_opts: BeamformingOptions, step: TrajectoryStep,
                 fixed: bool = False) -> str:
    parts = [bstep.solver_name(bf_opts)]
    if not fixed:
        parts.append(step.solver_name)
    return " + ".join(parts)


# --------------------------------------------------------------------------- the method
def _ao(sc: Scenario, spec: SchemeSpec, options: dict[str, Any], warm_start: Result | None,
        progress: Progress | None) -> Result:
    step = TRAJECTORY_STEPS["trust_region_sca"]
    return alternating_optimization(sc, spec, method="ao", trajectory_step=step,
                                    options=ao_settings(options, step),
                                    warm_start=warm_start, progress=progress)


def ao_method_features(trajectory: str) -> Callable[[SchemeSpec], frozenset[str]]:
    """The per-scheme features of an AO with trajectory step ``trajectory`` (a key of
    `nlp_isac.steps.protocol.TRAJECTORY_STEPS`): what its steps honour."""
    step = TRAJECTORY_STEPS[trajectory]
    return lambda spec: ao_features(spec.beam, spec.fixed_trajectory, step)


#: The per-scheme features of method ``ao`` (registered by `nlp_isac.methods.toolkit`).
ao_sca_features = ao_method_features("trust_region_sca")
