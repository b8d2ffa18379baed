"""Starting the joint NLP: the cold start, a start's point in x with its bounds (the unused
coordinates and one phase per slot fixed, ``l_ii >= 0``), and the warm-start IPOPT options.

Inputs: a design (rho0, b0, A0) and the built `JointSolver`. Outputs: IPOPT's x0, the
unperturbed start's x (for the knife-edge rows), lbx/ubx, and the coordinate map of the
subspace forms (`start_point`); the IPOPT options of one solve (`ipopt_options`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from nlp_isac.core.options import JointOptions
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SchemeSpec
from nlp_isac.methods.joint.build import JointSolver
from nlp_isac.methods.joint.factors import fixed_directions, phase_fixed, triangular_factor
from nlp_isac.model import kernels, nodes, secrecy, subspace

__all__ = ["STALL_ERROR", "Start", "beam_floor", "cold_start", "diagonal_bounds",
           "ipopt_options", "start_point"]

#: Scaled NLP error (IPOPT's ``acceptable_tol``) below which a stalled iteration counts
#: (`ipopt_options`).
STALL_ERROR = 1e-3


def cold_start(sc: Scenario, *, spec: SchemeSpec, sensing_power: float = 0.05
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cold start of scheme ``spec``: straight flight, MRT information beam, small
    isotropic A_s.

    Parameters
    ----------
    spec : SchemeSpec
        With ``sensing_security``, b is scaled into the eavesdroppers' caps.
    sensing_power : float
        Fraction of P_max given to ``A_s = (sensing_power P_max / M) I``.

    Returns
    -------
    rho (N, 2) m, b (N, M) sqrt(W), A_s (N, M, M) W
        b is MRT towards the user, ``sqrt((1 - sensing_power) P_max) g_u / ||g_u||``, scaled
        down to meet every eavesdropper's cap (13d) at its estimated position with sensing
        security. The start may violate (13c)/(13d) (and the caps over the error disks);
        IPOPT starts from infeasible points. With K >= 2 users b is (N, K, M): per-user MRT
        with the beam power split equally, one scale for all beams.
    """
    rho = secrecy.straight_trajectory(sc)
    M, D = sc.antennas, sc.altitude_m
    if sc.n_users > 1:
        return _cold_users(sc, rho, spec, sensing_power)
    d_u = nodes.distance_m(rho, sc.user_m, D)
    h_u = nodes.channel_gain(sc, d_u)[..., None] * kernels.steering(d_u, D, M)
    u = h_u / np.linalg.norm(h_u, axis=1, keepdims=True)
    b = math.sqrt((1.0 - sensing_power) * sc.p_max_w) * u
    if spec.sensing_security:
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


def _cold_users(sc: Scenario, rho: np.ndarray, spec: SchemeSpec, sensing_power: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`cold_start` with K >= 2 users: per-user MRT, equal split, scaled into the caps."""
    N, M, K = sc.slots, sc.antennas, sc.n_users
    geo = nodes.nodes(sc, rho)
    h = geo.h_users                                                        # (K, N, M)
    u = np.swapaxes(h / np.linalg.norm(h, axis=2, keepdims=True), 0, 1)    # (N, K, M)
    b = math.sqrt((1.0 - sensing_power) * sc.p_max_w / K) * u
    if spec.sensing_security:
        zeta = np.stack([secrecy.beampattern(geo.phi[r], b, np.zeros((N, M, M)))
                         for r in range(geo.eavesdroppers.start, geo.eavesdroppers.stop)])
        cap = geo.cap_w * (1.0 - 1e-7)
        scale = np.sqrt(np.minimum(1.0, np.min(cap / np.maximum(zeta, 1e-300), axis=0)))
        b = b * scale[:, None, None]
    A = np.broadcast_to(np.eye(M) * (sensing_power * sc.p_max_w / M), (N, M, M)).astype(complex)
    return rho, b, A


def diagonal_bounds(js: JointSolver, sc: Scenario, rho0: np.ndarray, kept2: np.ndarray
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
    flags = js.pack(sc, rho0, np.zeros(js.layout.beam_shape), diag * 1.0, rho0)
    return flags != 0.0


@dataclasses.dataclass(frozen=True)
class Start:
    """A start's point in x: ``x0`` (IPOPT's, with the sensing floor), ``x_start`` (the start
    itself), the bounds, and for the subspace forms the coordinate map T (N, K, K), its fixed
    directions and the basis rank per slot."""

    x0: np.ndarray
    x_start: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    T: np.ndarray | None
    frozen: np.ndarray | None
    rank: np.ndarray


def start_point(js: JointSolver, sc: Scenario, rho0: np.ndarray, b0: np.ndarray,
                A0: np.ndarray, opts: JointOptions, shape: nodes.NodeShape,
                samples: np.ndarray | None) -> Start:
    """The start (rho0, b0, A0) in the decision space of ``js`` (see `Start`); A0 dense
    (N, M, M) or a `nlp_isac.core.covariance.CovarianceFactor` (the subspace forms read its
    coordinates from V).

    IPOPT starts from the triangular factor of ``A0 + sensing_floor P_max I`` (on the kept
    directions for the subspace forms), so that no direction of A_s starts with a zero
    gradient; with several users, from beams of at least that power (`beam_floor`).
    """
    N, M = sc.slots, sc.antennas
    K = js.layout.M                        # coordinates per slot (M with the full form)
    rank = np.full(N, K, dtype=int)
    floor = float(opts.sensing_floor) * sc.p_max_w
    lbx = np.full(js.layout.x.size, -np.inf)
    ubx = np.full(js.layout.x.size, np.inf)
    b_ipopt = beam_floor(sc, rho0, b0, floor)
    if js.parameterization not in ("subspace", "tangent"):
        A0 = np.asarray(A0)    # the full form's factor is M x M: a CovarianceFactor formed
        L0 = triangular_factor(A0 + floor * np.eye(M)[None])
        x0 = js.pack(sc, rho0, b_ipopt, L0, rho0)
        x_start = js.pack(sc, rho0, b0, triangular_factor(A0), rho0)
        return Start(x0, x_start, lbx, ubx, None, None, rank)
    # the start's coordinates in the orthonormal basis B (B^H B = I_r): the whitened
    # moving basis Phi(rho0) T, or the fixed tangent basis G(rho0) T
    frozen = None
    if js.parameterization == "tangent":
        T, rank = subspace.tangent_map(sc, rho0, float(opts.basis_rtol), shape, samples)
        B0 = subspace.tangent_basis(sc, rho0, T, shape, samples)
    else:
        T, rank = subspace.trajectory_map(sc, rho0, float(opts.basis_rtol), shape, samples)
        frozen = fixed_directions(T, float(opts.fixed_rtol))
        B0 = subspace.orthonormalized(subspace.steering_matrix(sc, rho0, shape, samples) @ T)
    R = js.layout.R                    # the sensing factor acts on the first R columns
    c0, S0 = subspace.to_coordinates(B0, b0, A0)
    S0 = S0[:, :R, :R]
    kept = np.arange(K)[None, :] < rank[:, None]                      # (N, K)
    kept2 = kept[:, :R, None] & kept[:, None, :R]
    kept_c = kept if c0.ndim == 2 else kept[:, None, :]               # per user's beam
    if b_ipopt is b0:
        c0, phase_ref = phase_fixed(c0 * kept_c)
        c_ipopt = c0
    else:   # the floored beams set the phase references (the start's own are ~0 there)
        c_ipopt, phase_ref = phase_fixed(subspace.to_coordinates(B0, b_ipopt, A0)[0] * kept_c)
        c0 = _rotated_as(c0 * kept_c, phase_ref)
    L0 = triangular_factor(S0 + floor * kept2 * np.eye(R)[None]) * kept2
    x0 = js.pack(sc, rho0, c_ipopt, L0, rho0)
    x_start = js.pack(sc, rho0, c0, triangular_factor(S0) * kept2, rho0)
    # unused coordinates (rows and columns of L beyond the slot's rank) are fixed at 0:
    # flag them with 1 + 1j and see where they land in x (z = 0 at rho_ref); so is the
    # imaginary part of each slot's phase reference (see `phase_fixed`)
    unused = np.tril(~kept2) * (1.0 + 1.0j)
    fixed = js.pack(sc, rho0, ~kept_c * (1.0 + 1.0j) + 1j * phase_ref, unused, rho0) != 0.0
    lbx[fixed] = ubx[fixed] = 0.0
    x0[fixed] = 0.0
    # l_ii >= 0: the diagonal of L is a Cholesky factor's (see `diagonal_bounds`)
    diag = diagonal_bounds(js, sc, rho0, kept2)
    lbx[diag] = 0.0
    x0[diag] = np.maximum(x0[diag], 0.0)
    return Start(x0, x_start, lbx, ubx, T, frozen, rank)


def beam_floor(sc: Scenario, rho0: np.ndarray, b0: np.ndarray, floor: float) -> np.ndarray:
    """IPOPT's start of the beams: ``b0`` itself for one user; with K >= 2 users (b0 (N, K,
    M)) the beams of a user whose power is below ``floor`` (W) in every slot become
    ``sqrt(floor)`` times its unit channel direction (``b0`` itself, the same object, when
    no user is unserved).

    A zero beam is a stationary point of its user's rate (``|h^H b|^2`` is quadratic in b)
    and of every other row, so IPOPT never leaves it: a user the start serves nothing (a
    design of K - 1 users with a zero beam added) would stay unserved. Slots where the start
    turned one user's beam off are left as they are: seeding them too led IPOPT to a worse
    local optimum on a random K = 3, M = 8 placement (6.912 against 7.059 bps/Hz).
    """
    if np.ndim(b0) != 3:
        return b0
    weak = np.sum(np.abs(b0) ** 2, axis=2) < floor                           # (N, K)
    weak &= np.all(weak, axis=0, keepdims=True)        # only users the start leaves unserved
    if not np.any(weak):
        return b0
    h = np.swapaxes(nodes.nodes(sc, rho0).h_users, 0, 1)                    # (N, K, M)
    u = h / np.linalg.norm(h, axis=2, keepdims=True)
    return np.where(weak[..., None], math.sqrt(floor) * u, b0)


def _rotated_as(c: np.ndarray, where: np.ndarray) -> np.ndarray:
    """c (N, U, r) rotated per beam so that its entry at ``where`` (one per beam) is real
    and non-negative, as IPOPT's start holds it (a zero entry leaves its beam as it is)."""
    at = np.sum(np.where(where, c, 0.0), axis=-1, keepdims=True)
    mag = np.abs(at)
    ok = mag >= float(np.finfo(float).tiny)
    return c * np.where(ok, np.conj(at) / np.where(ok, mag, 1.0), 1.0)


def ipopt_options(opts: JointOptions, raw: Mapping[str, Any], *, warm: bool,
                  multipliers: bool) -> dict[str, Any]:
    """The IPOPT options of one solve from the method's options, with ``raw`` (the user's raw
    IPOPT options, `nlp_isac.backends.ipopt.raw_options`) over them.

    The stall stop (``stall_iterations`` > 0) is IPOPT's "acceptable" test, set so that it
    fires only in the last barrier stage (complementarity at most ``10 tol``), on a point
    within the constraint tolerance, once the objective has changed by less than
    ``stall_rtol`` (relative) in each of ``stall_iterations`` consecutive iterations and the
    scaled NLP error is below `STALL_ERROR`. Without it IPOPT sat at one objective for 16
    to 32 iterations of each solve (dual infeasibility 1e-6 to 1e-2, steps cut by the line
    search), then spent 22 more in restoration: the N = 192, T = 12 s case of
    `scripts/bench_scale.py` (495 iterations in two solves; 211 with the stop).
    """
    tol = float(opts.tol)
    ipopt: dict[str, Any] = {"max_iter": int(opts.max_iter), "tol": tol}
    if int(opts.stall_iterations) > 0:
        ipopt.update({"acceptable_iter": int(opts.stall_iterations),
                      "acceptable_obj_change_tol": float(opts.stall_rtol),
                      "acceptable_tol": STALL_ERROR,
                      "acceptable_compl_inf_tol": 10.0 * tol})
    if opts.max_cpu_time is not None:
        ipopt["max_cpu_time"] = float(opts.max_cpu_time)
    if warm:
        push = float(opts.warm_push)
        ipopt.update({"mu_init": float(opts.warm_mu_init), "bound_push": push,
                      "bound_frac": push, "slack_bound_push": push, "slack_bound_frac": push})
    if multipliers:
        push = float(opts.warm_push)
        ipopt.update({"mu_init": float(opts.multiplier_mu_init),
                      "warm_start_init_point": "yes", "warm_start_bound_push": push,
                      "warm_start_bound_frac": push, "warm_start_slack_bound_push": push,
                      "warm_start_slack_bound_frac": push, "warm_start_mult_bound_push": push})
    ipopt.update(raw)
    return ipopt
