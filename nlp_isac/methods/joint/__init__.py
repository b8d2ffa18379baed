"""The direct joint NLP of (P1): trajectory, information beams and sensing covariances
together, by IPOPT (the design, its decision spaces and measurements: docs/design/joint_nlp.md).

Decision vector (all O(1)): the scaled trajectory offsets of the interior slots, the scaled
beams and the triangular factor L of each sensing covariance (``A_s = P_max L L^H``), in one
of three decision spaces (``JointOptions.parameterization``): ``full`` (C^M), ``subspace``
(the span of the steering vectors at the decision trajectory, M a parameter) or ``tangent``
(a basis fixed at the start); ``auto`` picks the subspace where it is smaller than C^M.
Objective: minus the average of R_u - R_e (the worst eavesdropper row by an epigraph); rows:
(13c), (13d), (13e), the squared speed limit (2), the energy budget, the disk bands; every
row tightened by ``margin``.

Modules, one concern each:

* `layout`: the named blocks of x, p and g;
* `factors`: the triangular factor, the fixed directions, one phase per slot;
* `build`: the CasADi graph of one shape and its cached IPOPT solver (`JointSolver`);
* `warm`: the cold start, a start's point in x and its bounds, the warm-start IPOPT options;
* `polish`: the barrier's residual sensing power back to the beam;
* `result`: `JointNlpResult`;
* `solve`: `solve_joint_nlp`, the re-solves with a fresh basis and the disk-sample exchanges;
* `users`: the K-user start (the per-slot K-user SDR recovery on the initial trajectories).

K >= 2 users: per-user beams (coordinates) per slot, the worst eavesdropper per stream, the
objective "sum" or "min" (an epigraph ``t``); error disks sampled as for one user, each
stream's worst distance of a disk exchanged into the disk's shared samples.

Invariant: `solve_joint_nlp` returns the best point the numpy verifier accepts among the start
and IPOPT's points, never worse than a verified start.
"""

from nlp_isac.methods.joint.build import JointSolver, joint_solver, resolve_parameterization
from nlp_isac.methods.joint.factors import triangular_factor
from nlp_isac.methods.joint.layout import Layout, constraint_rows
from nlp_isac.methods.joint.polish import barrier_residue_removed
from nlp_isac.methods.joint.result import JointNlpResult
from nlp_isac.methods.joint.solve import solve_joint_nlp
from nlp_isac.methods.joint.warm import cold_start

__all__ = [
    "JointNlpResult",
    "JointSolver",
    "Layout",
    "barrier_residue_removed",
    "cold_start",
    "constraint_rows",
    "joint_solver",
    "resolve_parameterization",
    "solve_joint_nlp",
    "triangular_factor",
]
