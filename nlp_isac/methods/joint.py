"""Direct joint NLP of (P1): trajectory, information beams and sensing covariances by IPOPT.

Problem (P1) is solved as one nonlinear program instead of alternating between the beamforming
step (P2)/(P3) and the trajectory step (P4). The alternation crawls because a fixed beam's null
towards the eavesdropper moves out of place as soon as the UAV moves; the joint NLP moves both
together.

Decision variables (all scaled to O(1))
---------------------------------------
* ``z[n] = (rho[n] - rho_ref[n]) / V_max`` for the interior slots n = 2 .. N-1 (the end points
  (1) ``rho[1] = rho_I``, ``rho[N] = rho_F`` are parameters, so (1) holds exactly).
  ``rho_ref`` is a parameter (the warm start's trajectory), so the warm start is ``z = 0``.
  With a fixed trajectory (straight flight) there is no ``z``: ``rho = rho_ref``.
* ``u[n] = b[n] / sqrt(P_max)`` (real and imaginary parts, ``M`` each).
* ``L[n]``, with ``A_s[n] = P_max L[n] L[n]^H``: a lower-triangular factor with a real
  diagonal (``M`` real diagonal entries, ``M (M-1) / 2`` complex entries below it; a Cholesky
  factor). This is the factorization ``A_s = V V^H`` with ``V = sqrt(P_max) L``: PSD by
  construction, and - unlike a full square factor - without the continuous unitary freedom
  ``V -> V Q`` that would make every optimum non-isolated.

Three decision spaces (option ``parameterization``)
---------------------------------------------------
* ``"full"``: u and L as above, ``M (M + 2)`` real variables per slot; the graph grows as
  O(M^2 N) (at M = 32 building and solving take minutes).
* ``"subspace"``: b and A_s in the span of the steering vectors at the decision trajectory
  itself (`nlp_isac.model.subspace`): ``b[n] = B[n] c[n]``, ``A_s[n] = B[n] L[n] L[n]^H B[n]^H``
  with ``B[n] = Phi(rho[n]) T[n] R[n]^{-1}``, ``Phi = [Phi_u Phi_t Phi_e]``, T[n] (3 x 3, a
  parameter) whitening the Gram matrix at ``rho_ref`` and R[n] the Cholesky factor of
  ``T^H Phi^H Phi T`` at the decision trajectory itself, so that B is orthonormal at every
  rho (`nlp_isac.model.subspace.orthonormalized`; R = I at the start). ``u[n] = c[n] /
  sqrt(P_max)`` (3 complex) and the 3 x 3 lower-triangular L[n]: 15 real variables per slot
  for every M. Projecting any (b, A_s) onto the span keeps every quadratic form of (P1)
  and does not raise the power, so nothing is lost; the quadratic forms are evaluated through
  the closed-form (Dirichlet-kernel) Gram matrix, so the graph does not depend on M - M is a
  parameter and one solver serves every array size. Where steering vectors (nearly) coincide
  at ``rho_ref`` (equidistant nodes; always for M < 3) the whitening keeps only the directions
  with eigenvalue >= ``basis_rtol`` times the largest and fixes the other coordinates at 0;
  once IPOPT's point has moved such a slot away from the coincidence, the NLP is re-solved
  from it with a fresh basis (``basis_updates``). A warm start (SDR beamforming, AO, any
  verified design) enters through its projection; the result is reconstructed in M
  dimensions (b (N, M), A_s (N, M, M)) and verified as before.
* ``"tangent"``: b and A_s in a basis fixed in C^M per slot, ``b[n] = Q[n] c[n]``,
  ``A_s[n] = Q_K[n] L[n] L[n]^H Q_K[n]^H``, with Q[n] orthonormal over the K steering vectors
  at ``rho_ref`` and their derivatives in kappa (`nlp_isac.model.subspace.tangent_map`; Q_K its
  first K columns, the steering directions): 2 K coordinates c and a K x K factor L per
  slot (21 real variables for the paper's K = 3), the forms at the decision trajectory from
  the closed-form cross kernels D and D' (`casadi_model.tangent_trajectory_functions`; M a
  parameter, one solver per N). The basis does not move with the UAV, so it stays regular
  where steering vectors coincide (the moving basis flips there), and it contains the
  steering vectors at the moved trajectory to second order; the NLP is re-solved with the
  basis re-built at its point while the trajectory moves (``basis_updates``) and the basis
  is not all of C^M. A fixed point is a KKT point of (P1). Each IPOPT iteration costs about
  4 times the subspace's (its Hessian carries the kernel derivatives of 2 K^2 cross forms),
  and it needs no fewer iterations than the moving orthonormal basis, so it is an option,
  not the default.
* ``"auto"`` (default): the subspace wherever it is smaller than the array (K < M steering
  nodes: every M >= 4 for the paper's K = 3), the full form where the K steering vectors span
  all of C^M (K >= M: M <= 3 for the paper's nodes, or M = 4 with two eavesdroppers and two
  targets, or error disks whose samples are steering nodes too). The subspace then has no
  fewer coordinates than the full form and only adds its orthonormalization (with disk
  samples K can exceed 20, and its graph grows as K^3 per slot).

Conditioning of the subspace NLP. Three things make the moving basis converge in tens of
IPOPT iterations at every M (before: hundreds, and the 500-iteration limit at M = 32 and 64
on the paper scenario, with IPOPT regularizing its Hessian by 1e-3 to 1e-1 on every
iteration while the trajectory directions had curvature 2e-4 to 2e-2):

* the basis is re-orthonormalized at the decision trajectory (above), so the power is
  ``||c||^2 + ||L||_F^2`` for every rho; with the basis orthonormal only at ``rho_ref`` the
  active power row ``c^H T^H G(rho) T c`` and every form carried the fast, indefinite
  dependence of ``G(rho)`` on the trajectory (the Gram matrix of the fixed-coordinate basis
  reached condition numbers of 7e5 after the UAV had moved 8 m at M = 32);
* ``l_ii >= 0`` (`_diagonal_bounds`): no saddle at ``l_ii = 0`` between ``l_ii`` and
  ``-l_ii``, IPOPT's barrier is the SDP barrier ``-(mu/2) log det S``; the sensing power it
  leaves where none is wanted (``l_ii^2 = mu / (2 g)``) goes back to the beam after the solve
  (`barrier_residue_removed`);
* one phase per slot is fixed (`_phase_fixed`): b and ``exp(j phi) b`` are the same design,
  a zero eigenvalue of the Hessian per slot otherwise.

Weak directions (option ``fixed_rtol``, default 0: off). The whitened basis direction of two
nearly equidistant nodes is ``(Phi_i - Phi_j)`` divided by its tiny norm at ``rho_ref``; moving
with the UAV it shrinks, vanishes and flips sign as the UAV crosses the coincidence, so the
subspace NLP is nearly singular exactly where optima like to sit (one beam serving a user and
a target at the same angle). Since the basis is re-orthonormalized at the decision point
(above) this no longer slows IPOPT down, and the option is not faster than the default. With
``fixed_rtol > 0`` the directions whose Gram eigenvalue at ``rho_ref`` is below ``fixed_rtol``
times the largest are fixed vectors ``Phi(rho_ref) T[:, k]`` (`fixed_directions`,
`casadi_model.hybrid_subspace_trajectory_functions`), and the NLP is re-solved from its point
with a fresh basis while the trajectory moves (at most ``basis_updates`` times: raise it, e.g.
to 10). A fixed point of these re-solves is a KKT point of (P1): the basis then spans the
steering vectors at the trajectory itself.

Objective and constraints
-------------------------
Nodes: the user, T targets and J eavesdroppers; each eavesdropper contributes one *row* (its
estimated position) or, with an error disk, one row per disk sample (E rows per slot in all,
`casadi_model.NodeShape`).

* minimize ``-(1/N) sum_n (R_u[n] - R_e[n])`` (bps/Hz) with one eavesdropper row (the paper's
  form), else ``-(1/N) sum_n (R_u[n] - w[n])`` with the epigraph variables ``w[n] >=
  R_e[n, row]`` for every row (``worst``: the worst eavesdropper and disk position, O(1) in
  bps/Hz): the objective of (P1) without the ``[.]^+`` of
  `eq:secrecy_rate_from_UAV_to_user`, dropped for smoothness (a slot can always reach
  ``R_u - R_e >= 0``); the returned point is judged by the verifier's true worst case;
* (13c) ``zeta_t / (Gamma_t d_t^2) - 1 >= margin`` for every target
  (`eq:sensing_constraint`);
* (13d) ``1 - zeta_e / (Gamma_e d_e^2) >= margin`` for every eavesdropper row
  (`eq:sensing_security_constraint`, only with sensing security);
* (13e) ``1 - (||b||^2 + tr A_s) / P_max >= margin`` (`eq:power_constraint`);
* (2) squared: ``1 - ||rho[n+1] - rho[n]||^2 / V_max^2 >= margin``, n = 1 .. N-1
  (`eq:single_time_slot_maximum_displacement`; squared so that no square root is taken at a
  zero step);
* energy budget (free trajectory only): ``1 - sum_n t_s P~(V_n) / budget >= margin`` with the
  smooth upper bound P~ >= P of the rotary-wing power (`casadi_model.energy_functions`).

``margin`` (default 1e-7) tightens every constraint so that IPOPT's point passes the verifier
(relative 1e-6) strictly. The square roots in the graph are ``d_o = sqrt(d_o^2)`` with
``d_o^2 >= D^2 - eps^2 > 0`` and the smoothed horizontal offset of the disk samples
(`nlp_isac.symbolic`); there is no ``norm_2``.

Error disks
-----------
The cap and the worst rate over a disk are imposed at ``disk_samples`` samples s in [-1, 1]
(NLP parameters: distances ``sqrt((delta + r s)^2 + D^2)``, `nlp_isac.model.uncertainty`); the
first are spread evenly over [-1, 1], the last ``exchange_slots`` are exchanged. After a
solve, `nlp_isac.model.uncertainty.worst_case` finds the worst distances of IPOPT's point; where the
rigorous cap bound is negative (or the refined worst rate exceeds the sampled one by more than
``rate_tol``) an exchange sample is replaced by the worst distance (round robin), the slot's
sampled caps get twice the shortfall as extra room, and the NLP is solved again warm (from the
best verified point if IPOPT failed), at most ``max_exchanges`` times. The best verified point
over all solves is returned.

Bands: where a target's distance lies inside an eavesdropper's disk interval and Gamma_t >=
Gamma_e, the floor and the cap ask for the same beampattern value at the same distance, so no
design meets both with a positive margin (a verified design can only sit there at the
knife edge, within the verifier's tolerance). The samples cannot see this, so with sensing
security and a free trajectory every slot is kept on one side of every such band (rows
``bands``, `casadi_model.band_functions`; the side of the nearer end of the interval at the
start). A start with slots inside a band may end in ``Infeasible_Problem_Detected``; the
verified start is then kept.

Building and caching
--------------------
The model comes from `nlp_isac.symbolic` (``sensing="factor"``, or
`nlp_isac.symbolic.subspace.subspace_trajectory_functions`); the scenario, ``rho_ref`` and
``sqrt(P_max)`` (and for the subspace M, T and ``kappa(rho_ref)``) are NLP *parameters*, so
one ``casadi.nlpsol`` serves every scenario of a shape. Solvers are cached per ``(M, N,
sensing_security, fixed_trajectory, IPOPT options, parameterization, node shape, energy)``
(M left out for the subspace); the graph and its derivative functions (gradient, Jacobian,
Hessian of the Lagrangian: most of a build) once per shape, so a solver of the same shape
with other IPOPT options (the warm start with multipliers of an exchange round) costs a
fraction of the first. `JointSolver.build_time_s` is the time spent building one (reported
separately from solves).

Outcome
-------
`solve_joint_nlp` recomputes the true objective and feasibility of IPOPT's point in numpy
(`nlp_isac.model.verify.verify`) and returns the best verified point among the start and IPOPT's
point - never worse than a verified start - with IPOPT's ``return_status`` mapped to a
`nlp_isac.core.result.Status` by `nlp_isac.steps.trajectory_ipopt.map_ipopt_status`
("acceptable level" is ``ACCEPTABLE``, not ``CONVERGED``), its iteration count, wall time and
multipliers.
IPOPT's acceptable test is set as a stall stop (``stall_iterations``, ``stall_rtol``;
`_ipopt_options`): in its last barrier stage, on a feasible point, it stops once the objective
no longer moves, instead of crawling and entering restoration there.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np

from nlp_isac import symbolic as cm
from nlp_isac.core.options import JOINT_PARAMETERIZATIONS as PARAMETERIZATIONS
from nlp_isac.core.options import JointOptions
from nlp_isac.core.result import VERIFY_RTOL, Status, design_arrays
from nlp_isac.core.scenario import Scenario
from nlp_isac.model import kernels, nodes, subspace
from nlp_isac.model import secrecy as model
from nlp_isac.model.verify import verify
from nlp_isac.steps.trajectory_ipopt import map_ipopt_status

__all__ = [
    "DEFAULT_OPTIONS",
    "PARAMETERIZATIONS",
    "JointNlpResult",
    "JointSolver",
    "cold_start",
    "constraint_rows",
    "joint_solver",
    "resolve_parameterization",
    "solve_joint_nlp",
    "triangular_factor",
]

def resolve_parameterization(name: str, M: int, n_steering: int = 3) -> str:
    """The decision space that option value ``name`` means for M antennas and ``n_steering``
    steering nodes per slot (`nlp_isac.model.nodes.NodeShape.n_steering`; 3 for the paper's).

    ``"auto"``: ``"subspace"`` where ``n_steering < M``, else ``"full"`` (the steering vectors
    then span all of C^M).
    """
    if name == "auto":
        return "subspace" if int(n_steering) < int(M) else "full"
    if name not in PARAMETERIZATIONS:
        raise ValueError(f"options['parameterization'] must be 'auto' or one of "
                         f"{PARAMETERIZATIONS}, got {name!r}")
    return name

#: Options of `solve_joint_nlp` (`nlp_isac.core.options.JointOptions`, plus ``ipopt``: raw IPOPT
#: options, the method's ``options["ipopt"]``); other keys are ignored.
DEFAULT_OPTIONS: dict[str, Any] = {
    **{k: v for k, v in JointOptions().to_dict().items() if k != "extra_starts"}, "ipopt": {}}

#: A re-solve with a fresh basis (`solve_joint_nlp`) needs the trajectory to have moved by more
#: than this fraction of V_max in some slot.
_REBASE_MOVE = 1e-4

#: Scaled NLP error (IPOPT's ``acceptable_tol``) below which a stalled iteration counts
#: (`_ipopt_options`).
_STALL_ERROR = 1e-3

#: IPOPT options fixed by this module (overridable through ``options["ipopt"]``).
_BASE_IPOPT: dict[str, Any] = {
    "print_level": 0,
    "sb": "yes",
    "linear_solver": "mumps",
    "constr_viol_tol": 1e-9,
    "acceptable_constr_viol_tol": 1e-8,
}


# --------------------------------------------------------------------------- layout
@dataclasses.dataclass(frozen=True)
class Layout:
    """Where each block of the decision vector x lives (slices into x).

    ``z`` (2, N-2) column-major (x, y of slot 2, then slot 3, ...), empty with a fixed
    trajectory; ``u_re``, ``u_im`` (M, N), ``l_diag`` (R, N); ``l_re``, ``l_im`` (K, N) with
    ``K = R (R-1) / 2`` the strictly lower entries of L (R x R, R = M unless the sensing
    factor acts on fewer coordinates than the beam) in row-major order of
    `numpy.tril_indices`; every (rows, N) block column-major (slot by slot); ``w`` (N,) the
    epigraph of the worst eavesdropper rate per slot (bps/Hz), empty with one eavesdropper
    row (the paper's form, no epigraph).
    """

    M: int
    N: int
    fixed_trajectory: bool
    z: slice
    u_re: slice
    u_im: slice
    l_diag: slice
    l_re: slice
    l_im: slice
    size: int
    w: slice = dataclasses.field(default_factory=lambda: slice(0, 0))
    R: int = 0

    @classmethod
    def of(cls, M: int, N: int, fixed_trajectory: bool, epigraph: bool = False,
           R: int | None = None) -> Layout:
        """``R``: rows and columns of L (default M; the tangent basis: its first K columns)."""
        R = M if R is None else int(R)
        K = R * (R - 1) // 2
        sizes = [0 if fixed_trajectory else 2 * (N - 2), M * N, M * N, R * N, K * N, K * N,
                 N if epigraph else 0]
        edges = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        sl = [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]
        return cls(M, N, fixed_trajectory, *sl[:6], size=int(edges[-1]), w=sl[6], R=R)

    @property
    def epigraph(self) -> bool:
        return self.w.stop > self.w.start


def triangular_factor(A: np.ndarray) -> np.ndarray:
    """Lower-triangular L with real non-negative diagonal and ``L L^H = A`` (Hermitian PSD A).

    Works for singular A (a Cholesky factorization would not): with ``V = covariance_factor(A)``
    (``V V^H = A``), the QR factorization ``V^H = Q R`` gives ``A = R^H R``; the rows of R are
    rotated so that its diagonal is real and non-negative, and ``L = R^H``.

    Parameters
    ----------
    A : (..., M, M) complex
        Hermitian PSD (negative eigenvalues are clipped), watts or any unit.

    Returns
    -------
    (..., M, M) complex, lower triangular.
    """
    V = cm.covariance_factor(A)
    _, R = np.linalg.qr(np.conj(np.swapaxes(V, -1, -2)))
    d = np.diagonal(R, axis1=-2, axis2=-1)
    mag = np.abs(d)
    phase = np.where(mag > 0.0, d / np.where(mag > 0.0, mag, 1.0), 1.0)
    R = np.conj(phase)[..., :, None] * R
    L = np.conj(np.swapaxes(R, -1, -2))
    return np.tril(L)


def fixed_directions(T: np.ndarray, rtol: float) -> np.ndarray:
    """Which columns of a whitening map T (N, K, K) (`nlp_isac.model.subspace.coordinate_map`) the
    subspace NLP holds fixed in C^M: kept directions whose Gram eigenvalue at the reference,
    ``1 / ||T[:, k]||^2``, is below ``rtol`` times the slot's largest, (N, K) bool.

    Such a direction is (nearly) the difference of two steering vectors of nodes that are
    nearly equidistant from the UAV; moving with the UAV, ``Phi(rho) T[:, k]`` would shrink,
    vanish and flip as the UAV crosses the coincidence (a singular parameterization: IPOPT
    crawls there), while the fixed vector ``Phi(rho_ref) T[:, k]`` stays regular.
    """
    norm2 = np.sum(np.abs(np.asarray(T)) ** 2, axis=1)              # (N, K) 1 / lambda_k
    kept = norm2 > 0.0
    lam = np.where(kept, 1.0 / np.where(kept, norm2, 1.0), 0.0)
    return kept & (lam < float(rtol) * lam.max(axis=1, keepdims=True))


def _split_map(T: np.ndarray, fixed: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(T with the fixed columns zeroed, T with only the fixed columns), complex."""
    T = np.asarray(T, dtype=complex)
    if fixed is None:
        return T, np.zeros_like(T)
    mask = np.asarray(fixed, dtype=bool)[:, None, :]
    return np.where(mask, 0.0, T), np.where(mask, T, 0.0)


def _phase_fixed(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates c (N, r) rotated per slot so that their largest entry is real and
    non-negative, and where that entry is ((N, r) bool, one per slot).

    Every quantity of (P1) depends on b only through ``|Phi_o^H b|^2`` and ``||b||^2``, so
    ``b -> exp(j phi) b`` changes nothing: each slot's objective is flat along a circle, a
    zero eigenvalue of the NLP's Hessian per slot, which keeps IPOPT regularizing the
    Hessian (``delta_w > 0``) on every iteration. Holding the imaginary part of one
    coordinate at 0 removes that freedom without losing any design (any b can be rotated so;
    where that coordinate vanishes it costs nothing either). The largest one at the start
    is chosen, so that the fixed direction is a well-determined one.
    """
    c = np.asarray(c, dtype=complex)
    k = np.argmax(np.abs(c), axis=1)
    ref = c[np.arange(c.shape[0]), k]
    mag = np.abs(ref)
    rot = np.where(mag > 0.0, np.conj(ref) / np.where(mag > 0.0, mag, 1.0), 1.0)
    where = np.zeros(c.shape, dtype=bool)
    where[np.arange(c.shape[0]), k] = True
    return c * rot[:, None], where


def _diagonal_bounds(js: JointSolver, sc: Scenario, rho0: np.ndarray, kept2: np.ndarray
                     ) -> np.ndarray:
    """Where in x the used diagonal entries of L lie ((size,) bool), which get ``l_ii >= 0``.

    Unbounded, ``l_ii`` and ``-l_ii`` give the same A_s, and ``l_ii = 0`` between them is a
    stationary point in that direction whatever the sensing power is worth: a saddle where
    more sensing power along it would help (measured on the paper scenario at M = 32 from the
    ``ao`` design, where A_s = 0 in 23 of 24 slots: curvature -0.018, so IPOPT regularized its
    Hessian by 1e-2 to 1e-1 on every iteration and crawled). With ``l_ii >= 0`` IPOPT's
    barrier ``-mu sum log l_ii = -(mu / 2) log det S`` is the SDP barrier of ``S = L L^H``,
    the Cholesky map is one-to-one on the interior, and the saddle is gone.
    """
    R = js.layout.R
    diag = np.eye(R, dtype=bool)[None] & kept2                              # (N, R, R)
    N = js.layout.N
    flags = js.pack(sc, rho0, np.zeros((N, js.layout.M)), diag * 1.0, rho0)
    return flags != 0.0


def constraint_rows(N: int, *, sensing_security: bool, fixed_trajectory: bool = False,
                    shape: cm.NodeShape = cm.PAPER_SHAPE, energy: bool = False,
                    bands: int = 0) -> dict[str, slice]:
    """Rows of the NLP's g per constraint family, in order (no solver is built).

    With T targets and E = `casadi_model.NodeShape.n_rows` eavesdropper rows (one per exact
    eavesdropper, one per disk sample): ``target`` (13c) T N rows, ``eavesdropper`` (13d) E N
    rows (with sensing security), ``power`` (13e) N rows, ``speed`` (2) N-1 rows (unless the
    trajectory is fixed), ``energy`` 1 row (with a budget, unless the trajectory is fixed),
    ``worst`` E N rows ``w[n] - R_e[n, row] >= 0`` (the epigraph, when E > 1), ``bands``
    ``bands`` N rows (`casadi_model.band_functions`: every slot on its side of each infeasible
    target-in-disk band, with sensing security and a free trajectory); within a family slot by
    slot.
    """
    T, E = shape.targets, shape.n_rows
    sizes = [("target", T * N)]
    if sensing_security:
        sizes.append(("eavesdropper", E * N))
    sizes.append(("power", N))
    if not fixed_trajectory:
        sizes.append(("speed", N - 1))
        if energy:
            sizes.append(("energy", 1))
    if E > 1:
        sizes.append(("worst", E * N))
    if bands and sensing_security and not fixed_trajectory:
        sizes.append(("bands", bands * N))
    rows, start = {}, 0
    for name, k in sizes:
        rows[name] = slice(start, start + k)
        start += k
    return rows


# --------------------------------------------------------------------------- the solver
@dataclasses.dataclass(frozen=True)
class JointSolver:
    """A built joint (P1) solver of one shape.

    Attributes
    ----------
    solver : casadi.Function
        ``casadi.nlpsol`` (IPOPT, MUMPS) over x (see `Layout`) with parameter vector
        ``[casadi_model.scenario_parameters(sc), vec(rho_ref^T) (2 N), sqrt(P_max)]``, then
        for the subspace M, T_re, T_im, then for a node shape with disks the samples
        (`nlp_isac.model.subspace.flat_samples`, column-major).
    evaluate : casadi.Function
        ``(x, p) -> (f, g)``: the NLP's objective and constraint rows (for tests and checks).
    layout : Layout
    sensing_security, fixed_trajectory : bool
    constraint_rows : dict of str -> slice
        Rows of g per family (`constraint_rows`).
    n_constraints : int
    build_time_s : float
        Wall time spent building the graph and the solver, seconds.
    ipopt_options : dict
    parameterization : str
    shape : casadi_model.NodeShape
    energy : bool
        Whether the energy budget is a row of g.
    eavesdropper_rates : casadi.Function
        ``(x, p) -> (E, N)``: the sampled eavesdropper rates R_e per row and slot, bps/Hz.
    """

    solver: ca.Function
    evaluate: ca.Function
    layout: Layout
    sensing_security: bool
    fixed_trajectory: bool
    constraint_rows: dict[str, slice]
    n_constraints: int
    build_time_s: float
    ipopt_options: dict[str, Any]
    parameterization: str = "full"
    shape: cm.NodeShape = cm.PAPER_SHAPE
    energy: bool = False
    eavesdropper_rates: ca.Function | None = None
    bands: tuple[tuple[int, int], ...] = ()
    hybrid: bool = False

    # ------------------------------------------------------------------ packing
    def parameters(self, sc: Scenario, rho_ref: np.ndarray, T: np.ndarray | None = None,
                   samples: np.ndarray | None = None, fixed: np.ndarray | None = None
                   ) -> np.ndarray:
        """NLP parameter vector for scenario ``sc`` and reference trajectory ``rho_ref``.

        The subspace solver also takes M and the coordinate map T (N, K, K)
        (`nlp_isac.model.subspace.coordinate_map`, K = `NodeShape.n_steering`), slot n's T in
        columns ``K n : K (n+1)``; a shape with disks the samples (J, N, S).
        """
        rho_ref = np.asarray(rho_ref, dtype=float)
        N, K = self.layout.N, self.shape.n_steering
        parts = [cm.scenario_parameters(sc), rho_ref.ravel(), [math.sqrt(sc.p_max_w)]]
        width = self.layout.M      # coordinates per slot: K (subspace), 2 K (tangent)
        if self.parameterization in ("subspace", "tangent"):
            if T is None or np.shape(T) != (N, width, width):
                raise ValueError(f"the {self.parameterization} solver needs T of shape "
                                 f"{(N, width, width)}")
            T_move, T_fix = _split_map(T, fixed)
            _, _, _, T_re, T_im = cm.trajectory_inputs(rho_ref, np.zeros((N, width)), T_move)
            parts += [[float(sc.antennas)], T_re.ravel(order="F"), T_im.ravel(order="F")]
        parts.append(subspace.flat_samples(self.shape, samples, N).ravel(order="F"))
        if self.parameterization == "tangent":   # the generators' cosines at rho_ref
            kappa = subspace.steering_cosines(sc, rho_ref, self.shape, samples)   # (N, K)
            parts.append(kappa.T.ravel(order="F"))
        if self.hybrid:
            _, _, _, F_re, F_im = cm.trajectory_inputs(rho_ref, np.zeros((N, K)), T_fix)
            kappa = subspace.steering_cosines(sc, rho_ref, self.shape, samples)   # (N, K)
            parts += [F_re.ravel(order="F"), F_im.ravel(order="F"), kappa.T.ravel(order="F")]
        if "bands" in self.constraint_rows:   # the side of every band, chosen at rho_ref
            above, below = cm.band_sides(sc, rho_ref, self.shape)
            parts += [above.ravel(order="F"), below.ravel(order="F")]
        return np.concatenate(parts)

    def pack(self, sc: Scenario, rho: np.ndarray, b: np.ndarray, L: np.ndarray,
             rho_ref: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
        """Decision vector x of (rho, b, L) (``A_s = L L^H``, L lower triangular), scaled; ``w``
        (N,) the epigraph variables (bps/Hz), 0 when not given."""
        lay = self.layout
        M, N = lay.M, lay.N
        s = math.sqrt(sc.p_max_w)
        x = np.zeros(lay.size)
        if not lay.fixed_trajectory:
            z = (np.asarray(rho, float)[1:-1] - np.asarray(rho_ref, float)[1:-1]) / sc.v_step_m
            x[lay.z] = z.ravel()
        b = np.asarray(b, dtype=complex) / s
        L = np.asarray(L, dtype=complex) / s
        R = lay.R
        if b.shape != (N, M) or L.shape != (N, R, R):
            raise ValueError(f"expected b {(N, M)} and L {(N, R, R)}, got {b.shape}, {L.shape}")
        x[lay.u_re] = b.real.ravel()
        x[lay.u_im] = b.imag.ravel()
        x[lay.l_diag] = np.real(np.diagonal(L, axis1=1, axis2=2)).ravel()
        il = np.tril_indices(R, -1)
        x[lay.l_re] = L[:, il[0], il[1]].real.ravel()
        x[lay.l_im] = L[:, il[0], il[1]].imag.ravel()
        if lay.epigraph and w is not None:
            x[lay.w] = np.asarray(w, dtype=float).ravel()
        return x

    def unpack(self, sc: Scenario, x: np.ndarray, rho_ref: np.ndarray,
               T: np.ndarray | None = None, samples: np.ndarray | None = None,
               fixed: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rho (N, 2) m, b (N, M) sqrt(W), A_s (N, M, M) W) of a decision vector x.

        For the subspace solver, with the coordinate map T (N, K, K) and the samples of the
        solve, b and A_s are reconstructed in M dimensions at the unpacked trajectory:
        ``b = B c``, ``A_s = (B L)(B L)^H`` with ``B = orthonormalized(Phi(rho) T)``.
        """
        rho, b, V = self.unpack_factor(sc, x, rho_ref, T, samples, fixed)
        return rho, b, subspace.factor_covariance(V)

    def unpack_factor(self, sc: Scenario, x: np.ndarray, rho_ref: np.ndarray,
                      T: np.ndarray | None = None, samples: np.ndarray | None = None,
                      fixed: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`unpack` with the sensing covariance as its factor: (rho, b, V), ``A_s = V V^H``;
        V is (N, M, R) sqrt(W) (``B L``; L itself, (N, M, M), for the full form)."""
        rho, b, L = self.coordinates(sc, x, rho_ref)
        if self.parameterization == "tangent":     # the basis is fixed at rho_ref
            if T is None:
                raise ValueError("the tangent solver needs the coordinate map T to unpack")
            B = subspace.tangent_basis(sc, rho_ref, T, self.shape, samples)
            return (rho, *subspace.factor_from_coordinates(B, b, L))
        if self.parameterization == "subspace":
            if T is None:
                raise ValueError("the subspace solver needs the coordinate map T to unpack")
            T_move, T_fix = _split_map(T, fixed)
            B = subspace.orthonormalized(
                subspace.steering_matrix(sc, rho, self.shape, samples) @ T_move
                + subspace.steering_matrix(sc, rho_ref, self.shape, samples) @ T_fix)
            return (rho, *subspace.factor_from_coordinates(B, b, L))
        return rho, b, L

    def coordinates(self, sc: Scenario, x: np.ndarray, rho_ref: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rho (N, 2) m, u (N, r) sqrt(W), L (N, R, R) sqrt(W)) of x, unscaled; r = R = M
        (full), K (subspace: the coordinates c and the factor of S), or r = 2 K, R = K
        (tangent: L acts on the first K basis columns)."""
        lay = self.layout
        M, N = lay.M, lay.N
        x = np.asarray(x, dtype=float).ravel()
        rho = np.array(rho_ref, dtype=float)
        if not lay.fixed_trajectory:
            rho[1:-1] = rho[1:-1] + sc.v_step_m * x[lay.z].reshape(N - 2, 2)
            rho[0], rho[-1] = sc.start_m, sc.end_m
        s = math.sqrt(sc.p_max_w)
        b = s * (x[lay.u_re] + 1j * x[lay.u_im]).reshape(N, M)
        R = lay.R
        L = np.zeros((N, R, R), complex)
        L[:, np.arange(R), np.arange(R)] = x[lay.l_diag].reshape(N, R)
        il = np.tril_indices(R, -1)
        K = len(il[0])
        L[:, il[0], il[1]] = (x[lay.l_re] + 1j * x[lay.l_im]).reshape(N, K)
        L *= s
        return rho, b, L


def joint_solver(M: int, N: int, *, sensing_security: bool, fixed_trajectory: bool = False,
                 ipopt_options: Mapping[str, Any] | None = None,
                 parameterization: str = "full", shape: cm.NodeShape = cm.PAPER_SHAPE,
                 energy: bool = False, bands: tuple[tuple[int, int], ...] = (),
                 hybrid: bool = False) -> JointSolver:
    """The joint (P1) IPOPT solver of shape (M, N), built once per options and then cached.

    Parameters
    ----------
    M, N : int
        Antennas and slots (N >= 3 unless ``fixed_trajectory``; N >= 2 always).
    sensing_security : bool
        Include the eavesdropper cap (13d).
    fixed_trajectory : bool
        Trajectory fixed to the parameter ``rho_ref`` (the straight-flight scheme).
    ipopt_options : mapping, optional
        IPOPT options (no ``ipopt.`` prefix), merged over the module's (print_level 0, MUMPS,
        ...). Part of the cache key.
    parameterization : {"full", "subspace", "tangent"}
        ``"full"``: b (M per slot) and the M x M factor L. ``"subspace"``: the coordinates
        c (K per slot) and the K x K factor of S in the basis ``Phi(rho) T R^{-1}`` (K =
        `NodeShape.n_steering`, see `nlp_isac.model.subspace`); ``"tangent"``: 2 K coordinates c
        and a K x K factor in the basis fixed at ``rho_ref``
        (`nlp_isac.model.subspace.tangent_map`).
        For both the graph does not depend on M (M is a parameter), so one solver serves
        every array size and M is not part of its cache key.
    shape : casadi_model.NodeShape
        Targets and eavesdropper rows (`casadi_model.node_shape`).
    energy : bool
        Include the energy budget (ignored with a fixed trajectory).
    bands : tuple of (k, j)
        Target-eavesdropper pairs whose bands the trajectory keeps out of
        (`casadi_model.band_pairs`; with sensing security and a free trajectory only).
    hybrid : bool
        Subspace only: some basis directions are fixed vectors in C^M
        (`casadi_model.hybrid_subspace_trajectory_functions`, option ``fixed_rtol``); the
        parameter vector then ends with T_f and kappa(rho_ref) (`JointSolver.parameters`).

    Returns
    -------
    JointSolver
        The same object for the same arguments.
    """
    if int(N) < (2 if fixed_trajectory else 3):
        raise ValueError(f"the joint NLP needs N >= 3 slots (2 with a fixed trajectory), "
                         f"got {N}")
    if parameterization not in PARAMETERIZATIONS:
        raise ValueError(f"parameterization must be one of {PARAMETERIZATIONS}, "
                         f"got {parameterization!r}")
    opts = {**_BASE_IPOPT, **dict(ipopt_options or {})}
    key = tuple(sorted(opts.items()))
    return _build(_graph_antennas(M, parameterization), int(N), bool(sensing_security),
                  bool(fixed_trajectory), key, parameterization, shape,
                  bool(energy) and not fixed_trajectory,
                  tuple(bands) if sensing_security and not fixed_trajectory else (),
                  bool(hybrid) and parameterization == "subspace")


def _graph_antennas(M: int, parameterization: str) -> int:
    """The M under which the graphs of ``parameterization`` are built and cached: M for the
    full form, 0 for the subspace forms (M is a parameter of their graph)."""
    return int(M) if parameterization == "full" else 0


@functools.cache
def _build(M: int, N: int, sensing_security: bool, fixed_trajectory: bool,
           ipopt_items: tuple[tuple[str, Any], ...], parameterization: str = "full",
           shape: cm.NodeShape = cm.PAPER_SHAPE, energy: bool = False,
           bands: tuple[tuple[int, int], ...] = (), hybrid: bool = False) -> JointSolver:
    """The solver of one shape and one set of IPOPT options.

    The NLP's graph and its derivative functions (gradient of f, Jacobian of g, Hessian of
    the Lagrangian: most of the build time) are made once per shape (`_graph`); a solver
    with other IPOPT options (e.g. the warm start with multipliers of an exchange round)
    reuses them and only wraps them in a new ``casadi.nlpsol``.
    """
    t0 = time.perf_counter()
    graph = _graph(M, N, sensing_security, fixed_trajectory, parameterization, shape, energy,
                   bands, hybrid)
    opts = dict(ipopt_items)
    derivatives = dict(graph.derivatives)
    solver = ca.nlpsol(graph.tag, "ipopt", graph.nlp, {"ipopt": opts, "print_time": False,
                                                      "error_on_fail": False, **derivatives})
    if not derivatives:   # the first solver of this shape generated them: keep them
        graph.derivatives.update({"grad_f": solver.get_function("nlp_grad_f"),
                                  "jac_g": solver.get_function("nlp_jac_g"),
                                  "hess_lag": solver.get_function("nlp_hess_l")})
    return JointSolver(solver, graph.evaluate, graph.layout, sensing_security,
                       fixed_trajectory, graph.rows, graph.n_constraints,
                       time.perf_counter() - t0, opts, parameterization, shape,
                       energy, graph.rates, bands, hybrid)


@dataclasses.dataclass(frozen=True)
class _Graph:
    """The joint NLP of one shape as CasADi expressions (see `_build`)."""

    tag: str
    nlp: dict[str, ca.SX]
    layout: Layout
    rows: dict[str, slice]
    n_constraints: int
    evaluate: ca.Function
    rates: ca.Function
    #: ``grad_f``, ``jac_g``, ``hess_lag`` once the first solver made them
    derivatives: dict[str, ca.Function] = dataclasses.field(default_factory=dict)


@functools.cache
def _graph(M: int, N: int, sensing_security: bool, fixed_trajectory: bool,
           parameterization: str, shape: cm.NodeShape, energy: bool,
           bands: tuple[tuple[int, int], ...], hybrid: bool = False) -> _Graph:
    sub = parameterization == "subspace"
    tangent = parameterization == "tangent"
    M = shape.n_steering if sub else 2 * shape.n_steering if tangent else M   # per slot
    R = shape.n_steering if tangent else M       # rows of the sensing factor L
    E = shape.n_rows
    lay = Layout.of(M, N, fixed_trajectory, epigraph=E > 1, R=R)
    ix = {name: i for i, name in enumerate(cm.PARAMETER_NAMES)}
    x = ca.SX.sym("x", lay.size)
    p = ca.SX.sym("p", cm.n_parameters(shape))
    rho_ref = ca.reshape(ca.SX.sym("rho_ref", 2 * N), 2, N)   # column n = rho_ref[n]
    s = ca.SX.sym("sqrt_p_max")                                # sqrt(P_max), sqrt(W)
    samples = ca.SX.sym("samples", shape.n_samples, N)         # disk samples, per slot
    sample_args = [samples] if shape.n_samples else []
    if fixed_trajectory:
        rho = rho_ref
    else:
        z = ca.reshape(x[lay.z], 2, N - 2)
        start = p[ix["start_x_m"]:ix["start_x_m"] + 2]
        end = p[ix["end_x_m"]:ix["end_x_m"] + 2]
        rho = ca.horzcat(start, rho_ref[:, 1:N - 1] + p[ix["v_step_m"]] * z, end)
    b_re = s * ca.reshape(x[lay.u_re], M, N)
    b_im = s * ca.reshape(x[lay.u_im], M, N)
    # L per slot (R x R, lower triangular, real diagonal), blocks side by side (R x R N)
    diag = ca.reshape(x[lay.l_diag], R, N)
    K = R * (R - 1) // 2
    off_re = ca.reshape(x[lay.l_re], K, N) if K else None
    off_im = ca.reshape(x[lay.l_im], K, N) if K else None
    il = np.tril_indices(R, -1)
    re_blocks, im_blocks = [], []
    for n in range(N):
        Lr = ca.SX.zeros(R, R)
        Li = ca.SX.zeros(R, R)
        for m in range(R):
            Lr[m, m] = diag[m, n]
        for k, (i, j) in enumerate(zip(il[0], il[1], strict=True)):
            Lr[int(i), int(j)] = off_re[k, n]
            Li[int(i), int(j)] = off_im[k, n]
        re_blocks.append(Lr)
        im_blocks.append(Li)
    V_re = s * ca.horzcat(*re_blocks)
    V_im = s * ca.horzcat(*im_blocks)
    if tangent:
        antennas = ca.SX.sym("M")
        T_re, T_im = ca.SX.sym("T_re", M, M * N), ca.SX.sym("T_im", M, M * N)
        kappa_ref = ca.SX.sym("kappa_ref", shape.n_steering, N)
        extra = [antennas, ca.vec(T_re), ca.vec(T_im)]
        outs = cm.tangent_trajectory_functions(N, shape)(
            rho, b_re, b_im, V_re, V_im, T_re, T_im, p, antennas, *sample_args, kappa_ref)
        extra_after = [ca.vec(kappa_ref)]
    elif sub:
        antennas = ca.SX.sym("M")
        T_re, T_im = ca.SX.sym("T_re", M, M * N), ca.SX.sym("T_im", M, M * N)
        Tf_re, Tf_im = ca.SX.sym("Tf_re", M, M * N), ca.SX.sym("Tf_im", M, M * N)
        kappa_ref = ca.SX.sym("kappa_ref", M, N)
        extra = [antennas, ca.vec(T_re), ca.vec(T_im)]
        if hybrid:
            outs = cm.hybrid_subspace_trajectory_functions(N, shape)(
                rho, b_re, b_im, V_re, V_im, T_re, T_im, p, antennas, *sample_args, Tf_re,
                Tf_im, kappa_ref)
            extra_after = [ca.vec(Tf_re), ca.vec(Tf_im), ca.vec(kappa_ref)]
        else:
            outs = cm.subspace_trajectory_functions(N, shape)(
                rho, b_re, b_im, V_re, V_im, T_re, T_im, p, antennas, *sample_args)
            extra_after = []
    else:
        outs = cm.trajectory_functions(M, N, "factor", shape).all(rho, b_re, b_im, V_re, V_im,
                                                                  p, *sample_args)
        extra, extra_after = [], []
    out = dict(zip(cm.SLOT_OUTPUTS, outs, strict=True))
    if lay.epigraph:
        w = x[lay.w].T                                     # (1, N) worst R_e per slot
        f = -(ca.sum2(out["rate_u"]) - ca.sum2(w)) / N      # -(1/N) sum (R_u - max R_e)
    else:
        f = -ca.sum2(out["secrecy_diff"]) / N              # -(1/N) sum (R_u - R_e), bps/Hz
    rows: dict[str, slice] = {}
    g_parts = []

    def add(name: str, expr: ca.SX) -> None:
        start_row = sum(int(e.shape[0]) for e in g_parts)
        g_parts.append(expr)
        rows[name] = slice(start_row, start_row + int(expr.shape[0]))

    add("target", ca.vec(out["target_margin"]))              # (13c), T per slot
    if sensing_security:
        add("eavesdropper", ca.vec(out["eavesdropper_margin"]))  # (13d), E per slot
    add("power", out["power_margin"].T)                   # (13e)
    if not fixed_trajectory:
        tf = cm.trajectory_functions(1, N, "factor", shape)
        add("speed", tf.speed_margin(rho, p).T)           # (2), squared
        if energy:
            add("energy", cm.energy_functions(N, shape).energy_margin(rho, p))
    if lay.epigraph:
        add("worst", ca.vec(ca.repmat(w, E, 1) - out["rate_e"]))   # w[n] >= R_e[n, row]
    side = []
    if bands:
        above = ca.SX.sym("above", len(bands), N)
        below = ca.SX.sym("below", len(bands), N)
        bf = cm.band_functions(N, shape, bands)
        add("bands", ca.vec(bf.margins(rho, p, above, below)))
        side = [ca.vec(above), ca.vec(below)]
    g = ca.vertcat(*g_parts)
    assert rows == constraint_rows(N, sensing_security=sensing_security,
                                   fixed_trajectory=fixed_trajectory, shape=shape,
                                   energy=energy, bands=len(bands))
    params = ca.vertcat(p, ca.vec(rho_ref), s, *extra, ca.vec(samples), *extra_after, *side)
    nlp = {"x": x, "p": params, "f": f, "g": g}
    space = 'sub' if sub else 'tan' if tangent else f'M{M}'
    tag = (f"joint_{space}_N{N}_{'ss' if sensing_security else 'nss'}"
           f"{'_fixed' if fixed_trajectory else ''}{shape.tag}{'_energy' if energy else ''}"
           f"{'_hybrid' if hybrid else ''}")
    evaluate = ca.Function(tag + "_eval", [x, params], [f, g], ["x", "p"], ["f", "g"])
    rates = ca.Function(tag + "_rate_e", [x, params], [out["rate_e"]], ["x", "p"], ["rate_e"])
    return _Graph(tag, nlp, lay, rows, int(g.shape[0]), evaluate, rates)


# --------------------------------------------------------------------------- starts
def cold_start(sc: Scenario, *, sensing_security: bool, sensing_power: float = 0.05
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cold start: straight flight, MRT information beam, small isotropic A_s.

    Parameters
    ----------
    sensing_power : float
        Fraction of P_max given to ``A_s = (sensing_power P_max / M) I``.

    Returns
    -------
    rho (N, 2) m, b (N, M) sqrt(W), A_s (N, M, M) W
        b is MRT towards the user, ``sqrt((1 - sensing_power) P_max) g_u / ||g_u||``, scaled
        down to meet every eavesdropper's cap (13d) at its estimated position with sensing
        security. The start may violate (13c)/(13d) (and the caps over the error disks);
        IPOPT starts from infeasible points.
    """
    rho = model.straight_trajectory(sc)
    M, D = sc.antennas, sc.altitude_m
    d_u = nodes.distance_m(rho, sc.user_m, D)
    h_u = nodes.channel_gain(sc, d_u)[..., None] * kernels.steering(d_u, D, M)
    u = h_u / np.linalg.norm(h_u, axis=1, keepdims=True)
    b = math.sqrt((1.0 - sensing_power) * sc.p_max_w) * u
    if sensing_security:
        scale = np.ones(sc.slots)
        for e, gamma in zip(sc.eavesdroppers, sc.gamma_e_all, strict=True):
            d_e = nodes.distance_m(rho, e, D)
            gain = kernels.beam_gain(kernels.steering(d_e, D, M), b)
            cap = gamma * d_e**2 * (1.0 - 1e-7)
            scale = np.minimum(scale, np.sqrt(np.minimum(1.0, cap / np.maximum(gain, 1e-300))))
        b = b * scale[:, None]
    A = np.broadcast_to(np.eye(M) * (sensing_power * sc.p_max_w / M),
                        (sc.slots, M, M)).astype(complex)
    return rho, b, A


# --------------------------------------------------------------------------- the solve
@dataclasses.dataclass
class JointNlpResult:
    """Outcome of one joint NLP solve.

    Attributes
    ----------
    trajectory_m : (N, 2) float
    b : (N, M) complex
    A_s : (N, M, M) complex
        The best verified point among the start and IPOPT's point (the start if neither is
        verified and IPOPT's point is not finite; otherwise IPOPT's point).
    objective : float
        Verifier's average secrecy rate at the returned point, bps/Hz.
    verified : bool
        Whether the returned point passes `nlp_isac.model.verify.verify`.
    from_ipopt : bool
        Whether the returned point is IPOPT's (else the start).
    status : Status
        IPOPT's ``return_status`` mapped by `map_ipopt_status`.
    return_status : str
    iterations : int
        IPOPT iterations.
    time_s : float
        Wall time of this call (packing, IPOPT, verification), seconds.
    ipopt_time_s : float
        Wall time of the IPOPT call alone, seconds.
    build_time_s : float
        Time that building the solver took (0 when it was already cached).
    start_objective : float
        Verifier's objective of the start (NaN if it does not verify).
    start_verified : bool
    ipopt_objective : float
        Verifier's objective of IPOPT's point (NaN if it does not verify).
    ipopt_verified : bool
    nlp_objective : float
        IPOPT's final objective, negated: (1/N) sum (R_u - R_e) without [.]^+.
    lam_g : (n_g,) float
        IPOPT's constraint multipliers at its point (CasADi sign convention).
    constraint_rows : dict
    message : str
    parameterization : str
        ``"subspace"`` or ``"full"``: the decision space used.
    basis_rank : (N,) int
        Subspace dimension per slot in the last solve (3 unless steering vectors nearly
        coincided at its start; up to min(6, M) with the tangent basis; M with the full
        parameterization).
    solves : int
        IPOPT solves (more than 1 when a reduced basis was updated, ``basis_updates``, or
        disk samples were exchanged).
    exchanges : int
        Disk-sample exchanges (re-solves with the worst distances found).
    samples : (J, N, S) float or None
        The disk samples of the last solve (None without error disks).
    ipopt_point : (rho, b, A_s) or None
        IPOPT's (finite) point of the last solve, verified or not.
    sampled_rate_e : (E, N) float or None
        The NLP's eavesdropper rates at the samples at ``ipopt_point``, bps/Hz.
    """

    trajectory_m: np.ndarray
    b: np.ndarray
    A_s: np.ndarray
    objective: float
    verified: bool
    from_ipopt: bool
    status: Status
    return_status: str
    iterations: int
    time_s: float
    ipopt_time_s: float
    build_time_s: float
    start_objective: float
    start_verified: bool
    ipopt_objective: float
    ipopt_verified: bool
    nlp_objective: float
    lam_g: np.ndarray
    constraint_rows: dict[str, slice]
    message: str = ""
    parameterization: str = "full"
    basis_rank: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, dtype=int))
    solves: int = 1
    exchanges: int = 0
    samples: np.ndarray | None = None
    ipopt_point: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    sampled_rate_e: np.ndarray | None = None
    fixed_directions: int = 0

    def stats(self) -> dict[str, Any]:
        """JSON-friendly summary for `nlp_isac.core.result.Result.stats`."""
        return {
            "return_status": self.return_status,
            "ipopt_iterations": self.iterations,
            "ipopt_time_s": self.ipopt_time_s,
            "nlp_time_s": self.time_s,
            "build_time_s": self.build_time_s,
            "start_objective": self.start_objective,
            "start_verified": self.start_verified,
            "ipopt_objective": self.ipopt_objective,
            "ipopt_verified": self.ipopt_verified,
            "nlp_objective": self.nlp_objective,
            "from_ipopt": self.from_ipopt,
            "parameterization": self.parameterization,
            "basis_rank_min": int(self.basis_rank.min()) if self.basis_rank.size else 0,
            "nlp_solves": self.solves,
            "disk_exchanges": self.exchanges,
            "lam_g": [float(v) for v in self.lam_g],
            "lam_g_rows": {k: [v.start, v.stop] for k, v in self.constraint_rows.items()},
        }


def _ipopt_options(opts: Mapping[str, Any], *, warm: bool, multipliers: bool) -> dict[str, Any]:
    """The IPOPT options of one solve from the method's options (`DEFAULT_OPTIONS`).

    The stall stop (``stall_iterations`` > 0) is IPOPT's "acceptable" test, set so that it
    fires only in the last barrier stage (complementarity at most ``10 tol``), on a point
    within the constraint tolerance, once the objective has changed by less than
    ``stall_rtol`` (relative) in each of ``stall_iterations`` consecutive iterations and the
    scaled NLP error is below `_STALL_ERROR`. Without it IPOPT sat at one objective for 16
    to 32 iterations of each solve (dual infeasibility 1e-6 to 1e-2, steps cut by the line
    search), then spent 22 more in restoration: the N = 192, T = 12 s case of
    `scripts/bench_scale.py` (495 iterations in two solves; 211 with the stop).
    """
    tol = float(opts["tol"])
    ipopt: dict[str, Any] = {"max_iter": int(opts["max_iter"]), "tol": tol}
    if int(opts["stall_iterations"]) > 0:
        ipopt.update({"acceptable_iter": int(opts["stall_iterations"]),
                      "acceptable_obj_change_tol": float(opts["stall_rtol"]),
                      "acceptable_tol": _STALL_ERROR,
                      "acceptable_compl_inf_tol": 10.0 * tol})
    if opts["max_cpu_time"] is not None:
        ipopt["max_cpu_time"] = float(opts["max_cpu_time"])
    if warm:
        push = float(opts["warm_push"])
        ipopt.update({"mu_init": float(opts["warm_mu_init"]), "bound_push": push,
                      "bound_frac": push, "slack_bound_push": push, "slack_bound_frac": push})
    if multipliers:
        push = float(opts["warm_push"])
        ipopt.update({"mu_init": float(opts["multiplier_mu_init"]),
                      "warm_start_init_point": "yes", "warm_start_bound_push": push,
                      "warm_start_bound_frac": push, "warm_start_slack_bound_push": push,
                      "warm_start_slack_bound_frac": push, "warm_start_mult_bound_push": push})
    ipopt.update(dict(opts["ipopt"] or {}))
    return ipopt


def barrier_residue_removed(sc: Scenario, rho: np.ndarray, b: np.ndarray, V: np.ndarray, *,
                            sensing_security: bool) -> tuple[np.ndarray, np.ndarray]:
    """(b, A_s) without the sensing directions that only the ``l_ii >= 0`` barrier kept open.

    IPOPT stops at a barrier parameter mu > 0, and a diagonal entry whose best value is 0 (no
    sensing power wanted along it) ends at ``l_ii^2 = mu / (2 g)``, g the marginal cost of
    sensing power there: a covariance of 1e-8 to 1e-6 P_max per slot that interferes with the
    user and takes power from the beam (3.5e-8 bps/Hz on average over 20 random M = 6
    instances, where the full form, whose diagonal is unbounded, reaches A_s = 0). Per slot,
    the candidates keep the top k eigen-directions of ``A_s[n] = V[n] V[n]^H``, k = 0 .. R - 1,
    and give the power of the others to the beam (b scaled so that ``||b||^2 + tr A_s`` is
    what it was); a slot takes the candidate of the highest secrecy rate among those that
    keep every one of its margins (13c), (13d) (with sensing security) and (13e) at least
    where it was (or >= 0), and keeps (b, V V^H) as they are when none is better. Slots are
    independent given the trajectory, so the result is at least as good and as feasible in
    every slot.

    Parameters
    ----------
    rho : (N, 2) float
    b : (N, M) complex
        sqrt(W).
    V : (N, M, R) complex
        The factor of the sensing covariances, ``A_s = V V^H``, sqrt(W).

    Returns
    -------
    b : (N, M) complex
    A : (N, M, M) complex
        ``V V^H`` with the chosen slots replaced, the others as they were.
    """
    U, sv, _ = np.linalg.svd(V, full_matrices=False)       # (N, M, R), (N, R) descending
    lam = sv ** 2
    A = subspace.factor_covariance(V)
    beam = np.sum(np.abs(b) ** 2, axis=1)                                 # (N,) W
    total = beam + np.sum(lam, axis=1)

    def scores(bx: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mg = model.margins(sc, rho, bx, X)
        rows = [mg.target, mg.power[None]] + ([mg.eavesdropper] if sensing_security else [])
        return model.secrecy_rate(sc, rho, bx, X), np.concatenate(rows, axis=0)

    rate0, marg0 = scores(b, A)
    floor = np.minimum(marg0, 0.0)
    best_b, best_A, best_rate = b.copy(), A.copy(), rate0.copy()
    for k in range(lam.shape[1]):
        X = subspace.factor_covariance(U[:, :, :k] * sv[:, None, :k])
        # a slot without a beam (below 1e-12 P_max) keeps the freed power unused
        gain = np.sqrt(np.divide(total - np.sum(lam[:, :k], axis=1), beam,
                                 out=np.ones_like(beam), where=beam > 1e-12 * sc.p_max_w))
        bx = b * gain[:, None]
        rate, marg = scores(bx, X)
        take = np.all(marg >= floor, axis=0) & (rate > best_rate)
        best_b[take], best_A[take], best_rate[take] = bx[take], X[take], rate[take]
    return best_b, best_A


def _judge(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray, sensing_security: bool
           ) -> tuple[float, bool]:
    if not (np.all(np.isfinite(rho)) and np.all(np.isfinite(b)) and np.all(np.isfinite(A))):
        return float("nan"), False
    v = verify(sc, rho, b, A, sensing_security=sensing_security, rtol=VERIFY_RTOL)
    return (v.avg_secrecy_rate_bps_hz if v.ok else float("nan")), v.ok


# --------------------------------------------------------------------------- the solve
def solve_joint_nlp(sc: Scenario, rho0: np.ndarray, b0: np.ndarray, A0: np.ndarray, *,
                    sensing_security: bool, fixed_trajectory: bool = False,
                    options: Mapping[str, Any] | None = None,
                    lam_g0: np.ndarray | None = None,
                    parameters: np.ndarray | None = None) -> JointNlpResult:
    """Solve (P1) jointly over (rho, b, A_s) with IPOPT from the start (rho0, b0, A0).

    Parameters
    ----------
    sc : Scenario
    rho0 : (N, 2) float
        Starting trajectory, metres; it is the NLP's ``rho_ref`` (``z = 0``). With
        ``fixed_trajectory`` it is the trajectory (kept as is).
    b0 : (N, M) complex
        Starting information beams, sqrt(W).
    A0 : (N, M, M) complex
        Starting sensing covariances (Hermitian PSD), W. IPOPT starts from the triangular factor
        of ``A0 + sensing_floor P_max I`` (a zero eigenvalue of A_s would otherwise give zero
        gradients in its direction; for the subspace, of the projection ``B^H A0 B`` plus the
        floor on the kept directions); the unperturbed start is what is verified and kept.
    sensing_security : bool
        Keep the eavesdropper caps (13d).
    fixed_trajectory : bool
        Optimize b and A_s only (straight flight).
    options : mapping, optional
        Keys of `DEFAULT_OPTIONS`: ``max_iter``, ``tol``, ``max_cpu_time``, ``margin``,
        ``warm`` (warm-start IPOPT settings: ``mu_init = warm_mu_init``, bound and slack pushes
        ``warm_push``; use False for a cold start), ``stall_iterations``, ``stall_rtol`` (the
        stall stop, `_ipopt_options`), ``multipliers`` (pass ``lam_g0`` with
        ``warm_start_init_point``), ``sensing_floor``, ``parameterization`` (``"auto"``,
        ``"subspace"``, ``"full"``; see the module docstring), ``basis_rtol``,
        ``basis_updates``, ``disk_samples``, ``exchange_slots``, ``max_exchanges``,
        ``rate_tol`` (error disks, see the module docstring), ``ipopt`` (raw IPOPT options).
        IPOPT options are part of the solver cache key.
    lam_g0 : (n_g,) float, optional
        Constraint multipliers of an earlier solve of the same structure (CasADi sign
        convention, e.g. `JointNlpResult.lam_g`); ignored when the length does not match or
        ``options["multipliers"]`` is False.
    parameters : (n_p,) float, optional
        Override of the NLP parameter vector (see `JointSolver.parameters`), e.g. to pose a
        modified problem in tests; the returned point is still verified against ``sc`` (no
        sample exchange).

    Returns
    -------
    JointNlpResult
        The best verified point among the start and IPOPT's points, with IPOPT's status.
    """
    t_start = time.perf_counter()
    opts = {**DEFAULT_OPTIONS, **dict(options or {})}
    rho0, b0, A0 = design_arrays(sc, rho0, b0, A0)
    f0, ok0 = _judge(sc, rho0, b0, A0, sensing_security)
    shape = cm.node_shape(sc, int(opts["disk_samples"]))
    parameterization = resolve_parameterization(str(opts["parameterization"]), sc.antennas,
                                                shape.n_steering)
    energy = sc.energy_budget_j is not None and not fixed_trajectory
    n_ex = int(opts["exchange_slots"])
    samples = cm.initial_samples(shape, sc.slots, n_ex)
    ctx = _Context(sc, opts, parameterization, sensing_security, fixed_trajectory, shape,
                   energy)
    out = ctx.solve(rho0, b0, A0, f0, ok0, lam_g0, parameters, t_start, samples)
    total = out
    # a slot whose basis was reduced (nearly coinciding steering vectors at rho_ref) gets the
    # full basis again once the UAV has moved away: re-solve from the point just found
    # directions held fixed (nearly coinciding steering vectors at rho_ref) are re-based at
    # the point just found once the UAV has moved: a fixed point of these re-solves is a KKT
    # point of (P1) (the basis then spans the steering vectors at the trajectory itself)
    # the tangent basis is fixed at rho_ref: re-based at the point just found while the
    # trajectory moves (unless it spans all of C^M); at a fixed point it contains the steering
    # vectors at the trajectory itself, so the point is a KKT point of (P1)
    full_rank = min(shape.n_steering, sc.antennas)
    rho_base = rho0
    updates = int(opts["basis_updates"]) if parameterization in ("subspace", "tangent") else 0
    rebuilt = False
    for _ in range(updates):
        if not rebuilt and parameters is None and _on_coincidence(
                sc, out, parameterization, opts, shape, samples):
            # IPOPT's point is not verified because the UAV moved onto a coincidence of two
            # steering vectors, where the moving basis degenerates (its Cholesky pivot is
            # floored, so neither B^H B = I nor the power ||c||^2 holds there): re-solve once
            # from that point with the basis built there, reduced at the coincidence
            rebuilt = True
            assert out.ipopt_point is not None
            rho_i, b_i, A_i = out.ipopt_point
            rho_base = rho_i
            nxt = ctx.solve(rho_i, b_i, A_i, float("nan"), False, out.lam_g, None,
                            time.perf_counter(), samples)
            total = _merged(total, nxt, f"basis rebuilt on a coincidence: {nxt.message}")
            if nxt.verified and (not out.verified or nxt.objective >= out.objective):
                out = nxt
            continue
        if not (out.verified and out.from_ipopt and parameters is None):
            break
        moved = np.max(np.abs(out.trajectory_m - rho_base)) > _REBASE_MOVE * sc.v_step_m
        if parameterization == "tangent":
            if not moved or out.basis_rank.min(initial=sc.antennas) >= sc.antennas:
                break
        elif not (moved and (out.basis_rank.min(initial=full_rank) < full_rank
                             or out.fixed_directions > 0)):
            break
        elif not out.fixed_directions:
            _, rank_new = subspace.trajectory_map(sc, out.trajectory_m,
                                                  float(opts["basis_rtol"]), shape, samples)
            if not np.any(rank_new > out.basis_rank):
                break
        rho_base = out.trajectory_m
        nxt = ctx.solve(out.trajectory_m, out.b, out.A_s, out.objective, True, out.lam_g,
                        None, time.perf_counter(), samples)
        total = _merged(total, nxt, f"basis updated: {nxt.message}")
        out = nxt if nxt.verified else out
    best = out
    # error disks: exchange samples for the worst distances of IPOPT's point, re-solve warm,
    # until the rigorous worst case holds and the sampled worst rate is within rate_tol
    turn = np.zeros((shape.eavesdroppers, sc.slots), dtype=int)
    delta = np.zeros((shape.eavesdroppers, sc.slots))
    exchanges = 0
    last = out
    for _ in range(int(opts["max_exchanges"]) if shape.n_samples and parameters is None else 0):
        if last.ipopt_point is None:
            break
        rho_i, b_i, A_i = last.ipopt_point
        samples, changed, info = cm.exchange_samples(
            sc, rho_i, b_i, A_i, samples, shape, sensing_security=sensing_security,
            sampled_rate_e=last.sampled_rate_e, exchange_slots=n_ex,
            rate_tol=float(opts["rate_tol"]), turn=turn)
        if not changed:
            break
        exchanges += 1
        delta += 2.0 * info["shortfall"]    # room for what the samples missed, per slot
        lam = last.lam_g
        if best.verified and not last.ipopt_verified:
            # go on from the best verified point (IPOPT then starts feasible: no row asks
            # more than that point achieves), with the worst distances of IPOPT's point added
            rho_i, b_i, A_i = best.trajectory_m, best.b, best.A_s
            lam = best.lam_g if best.lam_g.shape == last.lam_g.shape else None
        f_i, ok_i = _judge(sc, rho_i, b_i, A_i, sensing_security)
        last = ctx.solve(rho_i, b_i, A_i, f_i, ok_i, lam, None, time.perf_counter(), samples,
                         delta)
        total = _merged(total, last, f"exchange {exchanges} ({changed} samples, cap bound "
                        f"{info['cap_bound_min']:.2e}, rate gap {info['rate_gap_max']:.2e}): "
                        f"{last.message}")
        if last.verified and (not best.verified or last.objective > best.objective):
            best = last
    if best is not out or total is not out:
        best = dataclasses.replace(
            best, iterations=total.iterations, ipopt_time_s=total.ipopt_time_s,
            build_time_s=total.build_time_s, start_objective=f0, start_verified=ok0,
            solves=total.solves, message=total.message,
            from_ipopt=not (np.array_equal(best.trajectory_m, rho0)
                            and np.array_equal(best.b, b0) and np.array_equal(best.A_s, A0)))
    return dataclasses.replace(best, time_s=time.perf_counter() - t_start, exchanges=exchanges,
                               samples=samples if shape.n_samples else None)


def _on_coincidence(sc: Scenario, out: JointNlpResult, parameterization: str,
                    opts: Mapping[str, Any], shape: cm.NodeShape, samples: np.ndarray | None
                    ) -> bool:
    """Whether ``out`` holds an unverified IPOPT point of the moving subspace basis that sits
    where the basis built at that point is reduced (two steering vectors nearly coincide at
    some slot) although the solve's own basis was not reduced there."""
    if parameterization != "subspace" or out.ipopt_point is None or out.ipopt_verified:
        return False
    _, rank = subspace.trajectory_map(sc, out.ipopt_point[0], float(opts["basis_rtol"]),
                                      shape, samples)
    return bool(np.any(rank < out.basis_rank))


def _merged(total: JointNlpResult, nxt: JointNlpResult, note: str) -> JointNlpResult:
    """Running totals (iterations, times, solves, messages) after one more solve."""
    return dataclasses.replace(
        total, iterations=total.iterations + nxt.iterations,
        ipopt_time_s=total.ipopt_time_s + nxt.ipopt_time_s,
        build_time_s=total.build_time_s + nxt.build_time_s, solves=total.solves + nxt.solves,
        message=f"{total.message}; {note}")


@dataclasses.dataclass(frozen=True)
class _Context:
    """What every IPOPT solve of one `solve_joint_nlp` call shares."""

    sc: Scenario
    opts: Mapping[str, Any]
    parameterization: str
    sensing_security: bool
    fixed_trajectory: bool
    shape: cm.NodeShape
    energy: bool

    def solve(self, rho0: np.ndarray, b0: np.ndarray, A0: np.ndarray, f0: float, ok0: bool,
              lam_g0: np.ndarray | None, parameters: np.ndarray | None, t_start: float,
              samples: np.ndarray, disk_delta: np.ndarray | None = None) -> JointNlpResult:
        return _solve_once(self.sc, rho0, b0, A0, f0, ok0, self.opts, self.parameterization,
                           self.sensing_security, self.fixed_trajectory, lam_g0, parameters,
                           t_start, self.shape, self.energy, samples, disk_delta)


def _solve_once(sc: Scenario, rho0: np.ndarray, b0: np.ndarray, A0: np.ndarray, f0: float,
                ok0: bool, opts: Mapping[str, Any], parameterization: str,
                sensing_security: bool, fixed_trajectory: bool, lam_g0: np.ndarray | None,
                parameters: np.ndarray | None, t_start: float,
                shape: cm.NodeShape = cm.PAPER_SHAPE, energy: bool = False,
                samples: np.ndarray | None = None, disk_delta: np.ndarray | None = None
                ) -> JointNlpResult:
    """One IPOPT solve from a checked start (rho0, b0, A0) with verdict (f0, ok0)."""
    N, M = sc.slots, sc.antennas
    sub = parameterization in ("subspace", "tangent")
    bands = tuple(cm.band_pairs(sc, shape)) if sensing_security and not fixed_trajectory \
        else ()
    rows = constraint_rows(N, sensing_security=sensing_security,
                           fixed_trajectory=fixed_trajectory, shape=shape, energy=energy,
                           bands=len(bands))
    n_g = max(sl.stop for sl in rows.values())
    use_lam = (lam_g0 is not None and bool(opts["multipliers"])
               and np.asarray(lam_g0).shape == (n_g,))
    ipopt = _ipopt_options(opts, warm=bool(opts["warm"]), multipliers=use_lam)
    misses = _build.cache_info().misses
    t_build = time.perf_counter()
    js = joint_solver(M, N, sensing_security=sensing_security, fixed_trajectory=fixed_trajectory,
                      ipopt_options=ipopt, parameterization=parameterization, shape=shape,
                      energy=energy, bands=bands, hybrid=float(opts["fixed_rtol"]) > 0.0)
    build_time = time.perf_counter() - t_build if _build.cache_info().misses > misses else 0.0
    K = js.layout.M                        # coordinates per slot (M with the full form)
    rank = np.full(N, K, dtype=int)

    def fallback(status: Status, return_status: str, iters: int, t_ipopt: float,
                 message: str) -> JointNlpResult:
        return JointNlpResult(rho0, b0, A0, f0, ok0, False, status, return_status, iters,
                              time.perf_counter() - t_start, t_ipopt, build_time, f0, ok0,
                              float("nan"), False, float("nan"), np.zeros(js.n_constraints),
                              js.constraint_rows, message, parameterization, rank)

    finite = (np.all(np.isfinite(rho0)) and np.all(np.isfinite(b0)) and np.all(np.isfinite(A0)))
    if not finite:
        return fallback(Status.SOLVER_ERROR, "not_run", 0, 0.0,
                        "non-finite start; IPOPT not run")
    floor = float(opts["sensing_floor"]) * sc.p_max_w
    lbx = np.full(js.layout.size, -np.inf)
    ubx = np.full(js.layout.size, np.inf)
    T = frozen = None
    if sub:
        # the start's coordinates in the orthonormal basis B (B^H B = I_r): the whitened
        # moving basis Phi(rho0) T, or the fixed tangent basis G(rho0) T
        if parameterization == "tangent":
            T, rank = subspace.tangent_map(sc, rho0, float(opts["basis_rtol"]), shape, samples)
            B0 = subspace.tangent_basis(sc, rho0, T, shape, samples)
        else:
            T, rank = subspace.trajectory_map(sc, rho0, float(opts["basis_rtol"]), shape,
                                              samples)
            frozen = fixed_directions(T, float(opts["fixed_rtol"]))
            B0 = subspace.orthonormalized(subspace.steering_matrix(sc, rho0, shape, samples) @ T)
        R = js.layout.R                    # the sensing factor acts on the first R columns
        c0, S0 = subspace.to_coordinates(B0, b0, A0)
        S0 = S0[:, :R, :R]
        kept = np.arange(K)[None, :] < rank[:, None]                      # (N, K)
        kept2 = kept[:, :R, None] & kept[:, None, :R]
        c0, phase_ref = _phase_fixed(c0 * kept)
        L0 = triangular_factor(S0 + floor * kept2 * np.eye(R)[None]) * kept2
        x0 = js.pack(sc, rho0, c0, L0, rho0)
        x_start = js.pack(sc, rho0, c0, triangular_factor(S0) * kept2, rho0)
        # unused coordinates (rows and columns of L beyond the slot's rank) are fixed at 0:
        # flag them with 1 + 1j and see where they land in x (z = 0 at rho_ref); so is the
        # imaginary part of each slot's phase reference (see `_phase_fixed`)
        unused = np.tril(~kept2) * (1.0 + 1.0j)
        fixed = js.pack(sc, rho0, ~kept * (1.0 + 1.0j) + 1j * phase_ref, unused, rho0) != 0.0
        lbx[fixed] = ubx[fixed] = 0.0
        x0[fixed] = 0.0
        # l_ii >= 0: the diagonal of L is a Cholesky factor's (see `_diagonal_bounds`)
        diag = _diagonal_bounds(js, sc, rho0, kept2)
        lbx[diag] = 0.0
        x0[diag] = np.maximum(x0[diag], 0.0)
    else:
        L0 = triangular_factor(A0 + floor * np.eye(M)[None])
        x0 = js.pack(sc, rho0, b0, L0, rho0)
        x_start = js.pack(sc, rho0, b0, triangular_factor(A0), rho0)
    pv = js.parameters(sc, rho0, T, samples, frozen) if parameters is None else \
        np.asarray(parameters, float)
    if js.layout.epigraph:   # w starts at the worst sampled eavesdropper rate
        x0[js.layout.w] = np.max(np.asarray(js.eavesdropper_rates(x0, pv)), axis=0)
        x_start[js.layout.w] = np.max(np.asarray(js.eavesdropper_rates(x_start, pv)), axis=0)
    margin = float(opts["margin"])
    lbg = np.full(js.n_constraints, margin)
    if sensing_security and shape.n_samples:   # room for the beampattern between samples
        lbg[js.constraint_rows["eavesdropper"]] = cm.disk_lower_bounds(
            shape, N, margin, float(opts["disk_margin"]) + (
                0.0 if disk_delta is None else np.asarray(disk_delta)))
    if ok0 and shape.n_samples and parameters is None:
        # a verified start may sit at a knife edge (a floor and a disk's cap met with equality
        # within the verifier's tolerance): a row the start meets by less than the margin
        # asks only what the start achieves, so IPOPT keeps the start's verified margins.
        # The rows are evaluated at the verified start itself, not at x0: the sensing floor
        # added to x0 costs power (and cap room), and a row relaxed to x0's value would let
        # IPOPT's point violate what the verifier checks (power by about M * sensing_floor)
        g0 = np.asarray(js.evaluate(x_start, pv)[1], dtype=float).ravel()
        lbg = np.where(np.isfinite(g0) & (g0 < margin), np.minimum(lbg, g0), lbg)
    kwargs: dict[str, Any] = {"x0": x0, "p": pv, "lbg": lbg, "ubg": np.inf, "lbx": lbx,
                              "ubx": ubx}
    if use_lam:
        kwargs["lam_g0"] = np.asarray(lam_g0, dtype=float)
        kwargs["lam_x0"] = np.zeros(js.layout.size)
    t_ipopt = time.perf_counter()
    try:
        sol = js.solver(**kwargs)
        st = js.solver.stats()
    except RuntimeError as exc:  # evaluation errors escaping error_on_fail=False
        return fallback(Status.SOLVER_ERROR, "exception", 0, time.perf_counter() - t_ipopt,
                        f"IPOPT failed: {exc}")
    t_ipopt = time.perf_counter() - t_ipopt
    return_status = str(st.get("return_status", "unknown"))
    iterations = int(st.get("iter_count", 0))
    status = map_ipopt_status(return_status)
    x = np.asarray(sol["x"], dtype=float).ravel()
    lam_g = np.asarray(sol["lam_g"], dtype=float).ravel()
    nlp_f = -float(np.asarray(sol["f"]).ravel()[0])
    ipopt_point = None
    sampled = None
    if np.all(np.isfinite(x)):
        rho, b, V = js.unpack_factor(sc, x, rho0, T, samples, frozen)
        if sub and np.all(np.isfinite(V)) and np.all(np.isfinite(b)):
            # the sensing power the l_ii >= 0 barrier left open goes back to the beam
            b, A = barrier_residue_removed(sc, rho, b, V, sensing_security=sensing_security)
        else:
            A = subspace.factor_covariance(V)
        fc, okc = _judge(sc, rho, b, A, sensing_security)
        if np.all(np.isfinite(rho)) and np.all(np.isfinite(b)) and np.all(np.isfinite(A)):
            ipopt_point = (rho, b, A)
            sampled = np.asarray(js.eavesdropper_rates(x, pv), dtype=float)
    else:
        rho, b, A, fc, okc = rho0, b0, A0, float("nan"), False
    if okc and (not ok0 or fc >= f0):
        point, verdict, from_ipopt = (rho, b, A, fc, True), "IPOPT point kept", True
    elif ok0:
        point, from_ipopt = (rho0, b0, A0, f0, True), False
        verdict = "IPOPT point not verified, kept the start" if not okc else \
            "IPOPT point not better, kept the start"
    elif np.all(np.isfinite(x)):
        point, verdict, from_ipopt = (rho, b, A, fc, False), "neither point verified", True
    else:
        point, verdict, from_ipopt = (rho0, b0, A0, f0, False), "neither point verified", False
    message = f"IPOPT {return_status} after {iterations} iterations; {verdict}"
    return JointNlpResult(point[0], point[1], point[2], point[3], point[4], from_ipopt, status,
                          return_status, iterations, time.perf_counter() - t_start, t_ipopt,
                          build_time, f0, ok0, fc, okc, nlp_f, lam_g, js.constraint_rows,
                          message, parameterization, rank, ipopt_point=ipopt_point,
                          sampled_rate_e=sampled,
                          fixed_directions=0 if frozen is None else int(frozen.sum()))
