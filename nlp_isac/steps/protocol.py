"""The steps of the alternating optimization as named objects behind one protocol.

A *beamforming step* designs (b, A_s) at a fixed trajectory; a *trajectory step* moves the
trajectory at fixed beams. The AO driver (`nlp_isac.methods.ao`) only talks to these
protocols, so a scheme's beam is chosen by name in its `nlp_isac.core.schemes.SchemeSpec`
and no driver branches on it. Each step states the scenario
`FEATURES <nlp_isac.core.features.FEATURES>` it honours; a method built from steps honours
what all of them do.

Beamforming steps (`BEAMFORMING_STEPS`, keyed by ``SchemeSpec.beam``):

``SdrSca``  the paper's SDR + SCA step (P3) in cvxpy with the Lemma-1 rank-one recovery.
``Mrt``     the MRT baseline: a closed-form beam that follows the trajectory, so the
            trajectory step judges every move with the beam recomputed at it.
``ZeroForcing``  zero-forcing user beams (`nlp_isac.steps.multiuser_step`), A_s by SDP.

For K > 1 users ``SdrSca`` runs the K-user SDR step (`nlp_isac.steps.multiuser_step.users_sdr`)
and ``Mrt`` per-user MRT with the power split equally; the trust-region SCA takes the K-user
sum or min objective (`nlp_isac.steps.multiuser_trajectory`), and so does the IPOPT step (the
K fixed beams, the min by an epigraph variable). What each step honours is its
``features`` (``SdrSca`` not ``max_min_fairness``: the min objective with several users; the
closed forms not ``disks_with_users``), which
the methods' registration reads; `check_ao_users` still refuses, before any solve, what the
K-user steps do not take, as a guard for a caller that bypasses the registry.

Trajectory steps (`TRAJECTORY_STEPS`):

``TrustRegionSca``   the paper's trust-region SCA (P5.l) in cvxpy.
``IpoptTrajectory``  the exact (P4) as a CasADi NLP, solved by IPOPT.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, Protocol

import numpy as np

from nlp_isac.core.features import FEATURES
from nlp_isac.core.options import (
    BeamformingOptions,
    IpoptOptions,
    TrajectoryIpoptOptions,
    TrajectoryScaOptions,
)
from nlp_isac.core.result import Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SchemeSpec
from nlp_isac.model import secrecy
from nlp_isac.model.verify import verify
from nlp_isac.steps import closed_forms, multiuser_step, multiuser_trajectory
from nlp_isac.steps.sdr import BeamformingResult, optimize_beamforming
from nlp_isac.steps.trajectory_ipopt import optimize_trajectory_ipopt  # CasADi on demand
from nlp_isac.steps.trajectory_sca import (
    TrajectoryResult,
    fixed_beam_acceptor,
    optimize_trajectory_sca,
)

Accept = Callable[[np.ndarray], tuple[float, bool]]
#: The features only a scenario with several users asks for.
USERS_ONLY = frozenset({"multiple_users", "max_min_fairness"})
#: Every scenario feature (`nlp_isac.core.features.FEATURES`) but error disks with several
#: users (``disks_with_users``: the K-user closed forms impose the caps at the eavesdropper
#: rows only): the MRT beamforming step serves K users under either objective
#: (`nlp_isac.steps.multiuser_step`).
USERS_FEATURES = frozenset(FEATURES) - {"disks_with_users"}
#: The SDR step serves K users, also with error disks (`nlp_isac.steps.multiuser_step`), but
#: not ``max_min_fairness``: it solves slot by slot, and the least of the users' averages does
#: not separate over the slots (`check_ao_users`).
SDR_FEATURES = frozenset(FEATURES) - {"max_min_fairness"}


class BeamformingStep(Protocol):
    """A beamforming step: (b, A_s) at a fixed trajectory.

    Attributes
    ----------
    name : str
    features : frozenset of str
        The scenario features it honours.
    follows_trajectory : bool
        The beam is a function of the trajectory (MRT): a trajectory step must judge a
        move with the beam recomputed at it (`acceptor`).
    """

    name: str
    features: frozenset[str]
    follows_trajectory: bool

    def solve(self, sc: Scenario, rho: np.ndarray, *, spec: SchemeSpec,
              init: tuple[np.ndarray, np.ndarray] | None,
              options: BeamformingOptions) -> BeamformingResult:
        """The design at ``rho`` (N, 2); ``init`` a previous (b, A_s) to warm-start from."""
        ...

    def acceptor(self, sc: Scenario, *, spec: SchemeSpec, tol: float) -> Accept | None:
        """How a trajectory step judges a candidate trajectory, or None: at fixed beams."""
        ...

    def solver_name(self, options: BeamformingOptions) -> str:
        """The step's part of ``Result.stats["solver"]``."""
        ...


class SdrSca:
    """The paper's SDR + SCA beamforming step (`nlp_isac.steps.sdr.optimize_beamforming`)."""

    name = "sdr_sca"
    #: at a fixed trajectory the energy budget does not constrain the beams
    features: ClassVar[frozenset[str]] = SDR_FEATURES
    follows_trajectory = False

    def solve(self, sc: Scenario, rho: np.ndarray, *, spec: SchemeSpec,
              init: tuple[np.ndarray, np.ndarray] | None,
              options: BeamformingOptions) -> BeamformingResult:
        if sc.n_users > 1:
            return multiuser_step.users_sdr(sc, rho, spec=spec, init=init, options=options)
        return optimize_beamforming(sc, rho, spec=spec, init=init,
                                    options=options)

    def acceptor(self, sc: Scenario, *, spec: SchemeSpec, tol: float) -> Accept | None:
        return None

    def solver_name(self, options: BeamformingOptions) -> str:
        return f"sdr-sca/cvxpy-{str(options.solver).lower()}"


class Mrt:
    """The MRT baseline beam (`nlp_isac.steps.closed_forms.mrt_design`); A_s only where the target
    floor needs it. It ignores ``init`` and ``options``: it has a closed form. For K > 1:
    per-user MRT with the power split equally (`nlp_isac.steps.multiuser_step.closed_design`)."""

    name = "mrt"
    features: ClassVar[frozenset[str]] = USERS_FEATURES
    follows_trajectory = True

    def design(self, sc: Scenario, rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The MRT (b, A_s) at trajectory ``rho``."""
        if sc.n_users > 1:
            b, A, _ = multiuser_step.closed_design(sc, rho, "mrt",
                                                   caps=True)
            return b, A
        b, A, _ = closed_forms.mrt_design(sc, rho)
        return b, A

    def solve(self, sc: Scenario, rho: np.ndarray, *, spec: SchemeSpec,
              init: tuple[np.ndarray, np.ndarray] | None,
              options: BeamformingOptions) -> BeamformingResult:
        b, A = self.design(sc, rho)
        f = secrecy.average_secrecy_rate(sc, rho, b, A)
        ok = verify(sc, rho, b, A, caps=spec.sensing_security).ok
        return BeamformingResult(b, A, f, ok, Status.CONVERGED, 0, [f])

    def acceptor(self, sc: Scenario, *, spec: SchemeSpec, tol: float) -> Accept | None:
        def accept(rho: np.ndarray) -> tuple[float, bool]:
            b, A = self.design(sc, rho)
            return fixed_beam_acceptor(sc, b, A, caps=spec.sensing_security,
                                       tol=tol)(rho)

        return accept

    def solver_name(self, options: BeamformingOptions) -> str:
        return "mrt"


class TrajectoryStep(Protocol):
    """A trajectory step at fixed beams (or with the beam of ``accept``)."""

    name: str
    features: frozenset[str]
    solver_name: str
    #: the dataclass of the method's ``trajectory`` section
    options_type: type

    def __call__(self, sc: Scenario, rho0: np.ndarray, b: np.ndarray, A: np.ndarray, *,
                 spec: SchemeSpec, options: Any, ipopt: IpoptOptions | None = None,
                 accept: Accept | None = None) -> TrajectoryResult:
        """The step from ``rho0`` (N, 2) for scheme ``spec``; ``options`` the method's
        ``trajectory`` section as the step's `options_type`; ``ipopt`` the method's raw IPOPT
        options (read by the steps that solve with IPOPT)."""
        ...


class TrustRegionSca:
    """The paper's trust-region SCA trajectory step (`optimize_trajectory_sca`)."""

    name = "trust_region_sca"
    #: error disks and energy budgets: the IPOPT step (the paper's linearization has neither);
    #: the K-user step takes the min objective by an epigraph (`multiuser_trajectory`)
    features: ClassVar[frozenset[str]] = frozenset({"multiple_nodes"}) | USERS_ONLY
    solver_name = "trust-region-sca/cvxpy"
    options_type = TrajectoryScaOptions

    def __call__(self, sc: Scenario, rho0: np.ndarray, b: np.ndarray, A: np.ndarray, *,
                 spec: SchemeSpec, options: Any, ipopt: IpoptOptions | None = None,
                 accept: Accept | None = None) -> TrajectoryResult:
        return optimize_trajectory_sca(sc, rho0, b, A, spec=spec, options=options,
                                       accept=accept)


class IpoptTrajectory:
    """The exact (P4) trajectory step
    (`nlp_isac.steps.trajectory_ipopt.optimize_trajectory_ipopt`)."""

    name = "ipopt_trajectory"
    #: K users under either objective (`nlp_isac.steps.trajectory_ipopt`: the beams
    #: (N, K, M), the "min" by an epigraph variable), also with error disks (the samples
    #: exchanged per stream)
    features: ClassVar[frozenset[str]] = frozenset(FEATURES)
    solver_name = "exact-trajectory/casadi-ipopt-mumps"
    options_type = TrajectoryIpoptOptions

    def __call__(self, sc: Scenario, rho0: np.ndarray, b: np.ndarray, A: np.ndarray, *,
                 spec: SchemeSpec, options: Any, ipopt: IpoptOptions | None = None,
                 accept: Accept | None = None) -> TrajectoryResult:
        return optimize_trajectory_ipopt(sc, rho0, b, A, spec=spec, options=options,
                                         ipopt=ipopt, accept=accept)


#: Beamforming steps by ``SchemeSpec.beam``.
BEAMFORMING_STEPS: dict[str, BeamformingStep] = {"optimized": SdrSca(), "mrt": Mrt(),
                                                  "zf": multiuser_step.ZeroForcing()}
#: Trajectory steps by name.
TRAJECTORY_STEPS: dict[str, TrajectoryStep] = {"trust_region_sca": TrustRegionSca(),
                                               "ipopt": IpoptTrajectory()}


def ao_features(beam: str, fixed_trajectory: bool, trajectory: TrajectoryStep
                ) -> frozenset[str]:
    """What an AO honours for one scheme: what its beamforming step and (unless the
    trajectory is fixed) its trajectory step both do. A fixed (straight) trajectory honours an
    energy budget by itself: its energy is checked against the budget before any solve."""
    step = BEAMFORMING_STEPS[beam]
    if fixed_trajectory:
        return step.features | {"energy_budget"}
    return step.features & trajectory.features


def check_ao_users(sc: Scenario, spec: SchemeSpec, trajectory: TrajectoryStep) -> None:
    """Refuse, before any solve, what an AO's K-user steps do not take (a `ScenarioError`
    naming the field): error disks with several users for the closed-form beams and the
    trust-region trajectory step, and the ``"min"`` objective with several users for the
    optimized beams (the SDR step solves slot by slot, and the least
    of the users' averages does not separate over the slots; MRT and zero forcing take it,
    their trajectory step by an epigraph)."""
    if sc.n_users < 2:
        return
    multiuser_step.check_users_model(sc, optimized=spec.beam == "optimized")
    if not spec.fixed_trajectory and trajectory.name == "trust_region_sca":
        multiuser_trajectory.check_users_trajectory(sc)
