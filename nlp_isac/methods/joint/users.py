"""The joint NLP's start with K >= 2 users: the K-user per-slot SDR recovery
(`nlp_isac.steps.multiuser_sdr.sdr_design`: SDR + SCA, the K-user Lemma 1, Gaussian
randomization, the SCA on the beams) at every slot of each initial trajectory, the best
verified design kept (`users_start`).

Initial trajectories (`initial_trajectories`): the AO's candidates
(`nlp_isac.planning.initial.initial_candidates`: the DP path over the users' summed proxy,
the straight flight where it passes the closed-form test), each pulled into the energy budget
as the AO does; the straight flight alone for a fixed trajectory. The per-slot problems
take the scenario's objective per slot (the sum, or the least user's rate for ``"min"``)
and its eavesdropper model (`Scenario.eavesdropper_cancels_streams`); error disks as the AO's
K-user step takes them (`nlp_isac.steps.multiuser_step.DISK_ROWS` rows per disk, then each
slot scaled into the caps over the whole disk, `into_disk_caps`).

Inputs: a `Scenario` with K >= 2 users, the scheme and the beamforming options; output: the
start's name, (rho (N, 2) m, b (N, K, M) sqrt(W), A_s (N, M, M) W) and statistics, or None
when no candidate verifies.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from nlp_isac.core.options import BeamformingOptions
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SchemeSpec
from nlp_isac.model import energy, nodes, secrecy
from nlp_isac.model.verify import verify
from nlp_isac.planning import initial
from nlp_isac.steps import multiuser, multiuser_sdr, multiuser_step

__all__ = ["UsersStart", "initial_trajectories", "users_sdr", "users_start"]

#: (name, rho, b, A_s, stats) of a verified start.
UsersStart = tuple[str, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]


def initial_trajectories(sc: Scenario, spec: SchemeSpec) -> dict[str, np.ndarray]:
    """The initial trajectories of the K-user start by name (module docstring)."""
    if spec.fixed_trajectory:
        return {"straight": secrecy.straight_trajectory(sc)}
    out = {}
    for name, rho in initial.initial_candidates(sc, spec=spec).items():
        fit = energy.within_budget(sc, rho)    # over the budget: towards the least energy
        out[name if fit is rho else f"{name} (within the energy budget)"] = fit
    return out


def users_sdr(sc: Scenario, rho: np.ndarray, *, caps: bool,
              options: multiuser.MultiuserOptions
              ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """`multiuser_sdr.sdr_design` at every slot of ``rho``: (b (N, K, M), A_s (N, M, M),
    stats with ``rank_one_slots``, the slots whose SDR solution was rank one, and
    ``sdr_iterations``); ``rho`` may be any N positions (each solved as one slot)."""
    geo = nodes.nodes(sc, rho, multiuser_step.DISK_ROWS if sc.uncertain else 0)
    N, K, M = len(rho), sc.n_users, sc.antennas
    b, A = np.zeros((N, K, M), complex), np.zeros((N, M, M), complex)
    rank_one = iterations = 0
    for n in range(N):
        inp = multiuser.slot_inputs(geo, n, sc.p_max_w, caps=caps,
                                    cancels_streams=sc.eavesdropper_cancels_streams,
                                    objective=sc.objective)
        d = multiuser_sdr.sdr_design(inp, options)
        b[n], A[n] = d.b, d.A_s
        rank_one += bool(d.rank_one)
        iterations += int(d.stats.get("sdr_iterations", 0))
    if caps and sc.uncertain:
        b, A = multiuser_step.into_disk_caps(sc, rho, b, A)
    return b, A, {"rank_one_slots": rank_one, "sdr_iterations": iterations}


def users_start(sc: Scenario, spec: SchemeSpec, bf: BeamformingOptions
                ) -> tuple[UsersStart | None, dict[str, Any]]:
    """The best verified K-user SDR design over `initial_trajectories`, and the statistics
    (``initial_candidates``: each candidate's objective, -inf when it does not verify;
    ``initial_trajectory``; ``beamforming_time_s``); None when no candidate verifies."""
    t0 = time.perf_counter()
    opts = multiuser.MultiuserOptions(solver=str(bf.solver).lower(),
                                      max_iterations=max(1, int(bf.max_iterations)),
                                      tolerance=float(bf.tolerance))
    caps = spec.sensing_security
    best: UsersStart | None = None
    scores: dict[str, float] = {}
    for name, rho in initial_trajectories(sc, spec).items():
        b, A, st = users_sdr(sc, rho, caps=caps, options=opts)
        v = verify(sc, rho, b, A, caps=caps)
        scores[name] = v.objective if v.ok else float("-inf")
        if v.ok and (best is None or scores[name] > best[4]["objective"]):
            best = (name, rho, b, A, {**st, "objective": scores[name]})
    stats: dict[str, Any] = {"initial_candidates": scores,
                             "beamforming_time_s": time.perf_counter() - t0}
    if best is not None:
        stats.update(initial_trajectory=best[0], rank_one_slots=best[4]["rank_one_slots"],
                     beamforming_iterations=best[4]["sdr_iterations"])
    return best, stats
