"""Building the joint NLP of (P1): the CasADi graph of one shape and its IPOPT solver, cached.

Inputs: the shape (M, N, the scheme's constraint set, the parameterization, the node shape,
energy, bands) and the IPOPT options of a solve. Output: a `JointSolver`, which packs the
parameter vector of a scenario (`JointSolver.parameters`) and the decision vector of a design
(`JointSolver.pack`), and unpacks IPOPT's point (`JointSolver.unpack`). The blocks of x, p and
g are named by its `nlp_isac.methods.joint.layout.Layout`.

The scenario, ``rho_ref`` and ``sqrt(P_max)`` (and for the subspace forms M, T and the
cosines at ``rho_ref``) are NLP parameters, so one solver serves every scenario of a shape.
The graph and its derivative functions are made once per shape (`_graph`); a solver with other
IPOPT options reuses them (`_build`).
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

from nlp_isac import symbolic
from nlp_isac.backends import ipopt
from nlp_isac.backends.ipopt import Blocks
from nlp_isac.core.options import JOINT_PARAMETERIZATIONS
from nlp_isac.core.scenario import Scenario
from nlp_isac.methods.joint import derivatives
from nlp_isac.methods.joint.factors import split_map
from nlp_isac.methods.joint.layout import Layout, constraint_rows, parameter_blocks
from nlp_isac.model import nodes, subspace
from nlp_isac.symbolic.slot import build_slot_functions

__all__ = ["JointSolver", "joint_solver", "resolve_parameterization"]


def resolve_parameterization(name: str, M: int, n_steering: int = 3) -> str:
    """The decision space that option value ``name`` means for M antennas and ``n_steering``
    steering nodes per slot (`nlp_isac.model.subspace.NodeShape.n_steering`; 3 for the paper's).

    ``"auto"``: ``"subspace"`` where ``n_steering < M``, else ``"full"`` (the steering vectors
    then span all of C^M).
    """
    if name == "auto":
        return "subspace" if int(n_steering) < int(M) else "full"
    if name not in JOINT_PARAMETERIZATIONS:
        raise ValueError(f"options['parameterization'] must be 'auto' or one of "
                         f"{JOINT_PARAMETERIZATIONS}, got {name!r}")
    return name


# --------------------------------------------------------------------------- the solver
@dataclasses.dataclass(frozen=True)
class JointSolver:
    """A built joint (P1) solver of one shape.

    Attributes
    ----------
    solver : casadi.Function
        ``casadi.nlpsol`` (IPOPT, MUMPS) over x with parameter vector p (blocks named by
        ``layout.x`` and ``layout.p``).
    evaluate : casadi.Function
        ``(x, p) -> (f, g)``: the NLP's objective and constraint rows (for tests and checks).
    layout : Layout
        The blocks of x, p and g (``layout.g``: the rows per family, `constraint_rows`).
    caps, fixed_trajectory : bool
    build_time_s : float
        Wall time spent building the graph and the solver, seconds.
    ipopt_options : dict
    parameterization : str
    shape : nlp_isac.model.nodes.NodeShape
    energy : bool
        Whether the energy budget is a row of g.
    eavesdropper_rates : casadi.Function
        ``(x, p) -> (E, N)``: the sampled eavesdropper rates R_e per row and slot, bps/Hz
        ((U E, N) for U users, stream-major: row k E + r).
    """

    solver: ca.Function
    evaluate: ca.Function
    layout: Layout
    caps: bool
    fixed_trajectory: bool
    build_time_s: float
    ipopt_options: dict[str, Any]
    parameterization: str = "full"
    shape: nodes.NodeShape = nodes.PAPER_SHAPE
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
        parts = {"scenario": symbolic.scenario_parameters(sc), "rho_ref": rho_ref,
                 "sqrt_p_max": math.sqrt(sc.p_max_w)}
        width = self.layout.M      # coordinates per slot: K (subspace), 2 K (tangent)
        if self.parameterization in ("subspace", "tangent"):
            if T is None or np.shape(T) != (N, width, width):
                raise ValueError(f"the {self.parameterization} solver needs T of shape "
                                 f"{(N, width, width)}")
            T_move, T_fix = split_map(T, fixed)
            _, _, _, T_re, T_im = symbolic.trajectory_inputs(rho_ref, np.zeros((N, width)), T_move)
            parts.update(antennas=float(sc.antennas), T_re=T_re.ravel(order="F"),
                         T_im=T_im.ravel(order="F"))
        parts["samples"] = subspace.flat_samples(self.shape, samples, N).ravel(order="F")
        if self.parameterization == "tangent":   # the generators' cosines at rho_ref
            kappa = subspace.steering_cosines(sc, rho_ref, self.shape, samples)   # (N, K)
            parts["kappa_ref"] = kappa.T.ravel(order="F")
        if self.hybrid:
            _, _, _, F_re, F_im = symbolic.trajectory_inputs(rho_ref, np.zeros((N, K)), T_fix)
            kappa = subspace.steering_cosines(sc, rho_ref, self.shape, samples)   # (N, K)
            parts.update(Tf_re=F_re.ravel(order="F"), Tf_im=F_im.ravel(order="F"),
                         kappa_ref=kappa.T.ravel(order="F"))
        if "bands" in self.layout.g:   # the side of every band, chosen at rho_ref
            above, below = symbolic.band_sides(sc, rho_ref, self.shape)
            parts.update(above=above.ravel(order="F"), below=below.ravel(order="F"))
        return self.layout.p.pack(parts)

    def pack(self, sc: Scenario, rho: np.ndarray, b: np.ndarray, L: np.ndarray,
             rho_ref: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
        """Decision vector x of (rho, b, L) (``A_s = L L^H``, L lower triangular), scaled; ``w``
        (N,) the epigraph variables (bps/Hz; (N, U) for U users), 0 when not given; b is
        (N, M), or (N, U, M) for U >= 2 users (`Layout.beam_shape`)."""
        lay = self.layout
        N, R = lay.N, lay.R
        s = math.sqrt(sc.p_max_w)
        b = np.asarray(b, dtype=complex) / s
        L = np.asarray(L, dtype=complex) / s
        if b.shape != lay.beam_shape or L.shape != (N, R, R):
            raise ValueError(f"expected b {lay.beam_shape} and L {(N, R, R)}, got {b.shape}, "
                             f"{L.shape}")
        il = np.tril_indices(R, -1)
        blocks = {"u_re": b.real, "u_im": b.imag,
                  "l_diag": np.real(np.diagonal(L, axis1=1, axis2=2)),
                  "l_re": L[:, il[0], il[1]].real, "l_im": L[:, il[0], il[1]].imag}
        if not lay.fixed_trajectory:
            blocks["z"] = (np.asarray(rho, float)[1:-1]
                           - np.asarray(rho_ref, float)[1:-1]) / sc.v_step_m
        if lay.epigraph and w is not None:
            blocks["w"] = w
        return lay.x.pack(blocks)

    def unpack(self, sc: Scenario, x: np.ndarray, rho_ref: np.ndarray,
               T: np.ndarray | None = None, samples: np.ndarray | None = None,
               fixed: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rho (N, 2) m, b (N, M) sqrt(W) ((N, U, M) for U users), A_s (N, M, M) W) of a
        decision vector x.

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
            T_move, T_fix = split_map(T, fixed)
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
        N, R = lay.N, lay.R
        v = lay.x.unpack(np.asarray(x, dtype=float))
        rho = np.array(rho_ref, dtype=float)
        if not lay.fixed_trajectory:
            rho[1:-1] = rho[1:-1] + sc.v_step_m * v["z"]
            rho[0], rho[-1] = sc.start_m, sc.end_m
        s = math.sqrt(sc.p_max_w)
        b = s * (v["u_re"] + 1j * v["u_im"])
        L = np.zeros((N, R, R), complex)
        L[:, np.arange(R), np.arange(R)] = v["l_diag"]
        il = np.tril_indices(R, -1)
        L[:, il[0], il[1]] = v["l_re"] + 1j * v["l_im"]
        L *= s
        return rho, b, L


def joint_solver(M: int, N: int, *, caps: bool, fixed_trajectory: bool = False,
                 ipopt_options: Mapping[str, Any] | None = None,
                 parameterization: str = "full", shape: nodes.NodeShape = nodes.PAPER_SHAPE,
                 energy: bool = False, bands: tuple[tuple[int, int], ...] = (),
                 hybrid: bool = False, fair: bool = False) -> JointSolver:
    """The joint (P1) IPOPT solver of shape (M, N), built once per options and then cached.

    Parameters
    ----------
    M, N : int
        Antennas and slots (N >= 3 unless ``fixed_trajectory``; N >= 2 always).
    caps : bool
        Include the eavesdropper cap (13d).
    fixed_trajectory : bool
        Trajectory fixed to the parameter ``rho_ref`` (the straight-flight scheme).
    ipopt_options : mapping, optional
        IPOPT options (no ``ipopt.`` prefix), merged over `nlp_isac.backends.ipopt.BASE_OPTIONS`
        (print_level 0, MUMPS, ...). Part of the cache key.
    parameterization : {"full", "subspace", "tangent"}
        ``"full"``: b (M per slot) and the M x M factor L. ``"subspace"``: the coordinates
        c (K per slot) and the K x K factor of S in the basis ``Phi(rho) T R^{-1}`` (K =
        `NodeShape.n_steering`, see `nlp_isac.model.subspace`); ``"tangent"``: 2 K coordinates c
        and a K x K factor in the basis fixed at ``rho_ref``
        (`nlp_isac.model.subspace.tangent_map`).
        For both the graph does not depend on M (M is a parameter), so one solver serves
        every array size and M is not part of its cache key.
    shape : nlp_isac.model.nodes.NodeShape
        Targets and eavesdropper rows (`nlp_isac.model.nodes.node_shape`).
    energy : bool
        Include the energy budget (ignored with a fixed trajectory).
    bands : tuple of (k, j)
        Target-eavesdropper pairs whose bands the trajectory keeps out of
        (`nlp_isac.symbolic.band_pairs`; with sensing security and a free trajectory only).
    hybrid : bool
        Subspace only: some basis directions are fixed vectors in C^M
        (`symbolic.hybrid_subspace_trajectory_functions`, option ``fixed_rtol``); the
        parameter vector then ends with T_f and kappa(rho_ref) (`JointSolver.parameters`).
    fair : bool
        With U >= 2 users (``shape.users``): maximize the least user's average secrecy
        difference through an epigraph variable ``t`` (the objective "min") instead of their
        sum.

    Returns
    -------
    JointSolver
        The same object for the same arguments.
    """
    if int(N) < (2 if fixed_trajectory else 3):
        raise ValueError(f"the joint NLP needs N >= 3 slots (2 with a fixed trajectory), "
                         f"got {N}")
    if parameterization not in JOINT_PARAMETERIZATIONS:
        raise ValueError(f"parameterization must be one of {JOINT_PARAMETERIZATIONS}, "
                         f"got {parameterization!r}")
    return _build(graph_antennas(M, parameterization), int(N), bool(caps),
                  bool(fixed_trajectory), ipopt.cache_key(ipopt_options), parameterization,
                  shape, bool(energy) and not fixed_trajectory,
                  tuple(bands) if caps and not fixed_trajectory else (),
                  bool(hybrid) and parameterization == "subspace",
                  bool(fair) and shape.users > 1)


def graph_antennas(M: int, parameterization: str) -> int:
    """The M under which the graphs of ``parameterization`` are built and cached: M for the
    full form, 0 for the subspace forms (M is a parameter of their graph)."""
    return int(M) if parameterization == "full" else 0


@functools.cache
def _build(M: int, N: int, caps: bool, fixed_trajectory: bool,
           ipopt_items: tuple[tuple[str, Any], ...], parameterization: str = "full",
           shape: nodes.NodeShape = nodes.PAPER_SHAPE, energy: bool = False,
           bands: tuple[tuple[int, int], ...] = (), hybrid: bool = False,
           fair: bool = False) -> JointSolver:
    """The solver of one shape and one set of IPOPT options.

    The NLP's graph and its derivative functions (gradient of f, Jacobian of g, Hessian of
    the Lagrangian: most of the build time) are made once per shape (`_graph`); a solver
    with other IPOPT options (e.g. the warm start with multipliers of an exchange round)
    reuses them and only wraps them in a new ``casadi.nlpsol``.
    """
    t0 = time.perf_counter()
    graph = _graph(M, N, caps, fixed_trajectory, parameterization, shape, energy,
                   bands, hybrid, fair)
    given = dict(graph.derivatives)
    solver = ipopt.nlpsol(graph.tag, graph.nlp, ipopt_items, **given)
    made = {"grad_f": "nlp_grad_f", "jac_g": "nlp_jac_g", "hess_lag": "nlp_hess_l"}
    for key, name in made.items():   # those the first solver of this shape generated: keep
        if key not in given:
            graph.derivatives[key] = solver.get_function(name)
    return JointSolver(solver, graph.evaluate, graph.layout, caps,
                       fixed_trajectory, time.perf_counter() - t0, dict(ipopt_items),
                       parameterization, shape, energy, graph.rates, bands, hybrid)


# --------------------------------------------------------------------------- the graph
@dataclasses.dataclass(frozen=True)
class _Graph:
    """The joint NLP of one shape as CasADi expressions (see `_build`)."""

    tag: str
    nlp: dict[str, ca.SX]
    layout: Layout
    evaluate: ca.Function
    rates: ca.Function
    #: ``grad_f``, ``jac_g``, ``hess_lag``: per slot (`nlp_isac.methods.joint.derivatives`), or,
    #: where those do not apply, CasADi's own once the first solver made them
    derivatives: dict[str, ca.Function] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class _Symbols:
    """The decision and parameter symbols of the graph and the design they describe."""

    x: ca.SX
    p: ca.SX
    rho_ref: ca.SX
    s: ca.SX
    samples: ca.SX
    rho: ca.SX
    b_re: ca.SX
    b_im: ca.SX
    V_re: ca.SX
    V_im: ca.SX


def _symbols(lay: Layout, shape: nodes.NodeShape) -> _Symbols:
    """x, the scenario parameters, rho_ref, sqrt(P_max) and the samples as symbols; rho, b
    and the factor V = sqrt(P_max) L (R x R N, the slots' blocks side by side) of x."""
    M, N, R = lay.M, lay.N, lay.R
    ix = {name: i for i, name in enumerate(symbolic.PARAMETER_NAMES)}
    x = ca.SX.sym("x", lay.x.size)
    p = ca.SX.sym("p", symbolic.n_parameters(shape))
    rho_ref = ca.reshape(ca.SX.sym("rho_ref", 2 * N), 2, N)   # column n = rho_ref[n]
    s = ca.SX.sym("sqrt_p_max")                                # sqrt(P_max), sqrt(W)
    samples = ca.SX.sym("samples", shape.n_samples, N)         # disk samples, per slot
    if lay.fixed_trajectory:
        rho = rho_ref
    else:
        z = ca.reshape(x[lay.x["z"]], 2, N - 2)
        start = p[ix["start_x_m"]:ix["start_x_m"] + 2]
        end = p[ix["end_x_m"]:ix["end_x_m"] + 2]
        rho = ca.horzcat(start, rho_ref[:, 1:N - 1] + p[ix["v_step_m"]] * z, end)
    U = lay.users              # beams per slot: user k of slot n in column U n + k
    b_re = s * ca.reshape(x[lay.x["u_re"]], M, U * N)
    b_im = s * ca.reshape(x[lay.x["u_im"]], M, U * N)
    # L per slot (R x R, lower triangular, real diagonal), blocks side by side (R x R N)
    diag = ca.reshape(x[lay.x["l_diag"]], R, N)
    K = R * (R - 1) // 2
    off_re = ca.reshape(x[lay.x["l_re"]], K, N) if K else None
    off_im = ca.reshape(x[lay.x["l_im"]], K, N) if K else None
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
    return _Symbols(x, p, rho_ref, s, samples, rho, b_re, b_im, V_re, V_im)


def _slot_outputs(sy: _Symbols, lay: Layout, parameterization: str, shape: nodes.NodeShape,
                  hybrid: bool
                  ) -> tuple[dict[str, ca.SX], list[ca.SX], list[ca.SX], ca.Function, list[ca.SX]]:
    """The per-slot outputs (`symbolic.SLOT_OUTPUTS`) of the parameterization's model,
    its parameters before and after the samples (M, T; the cosines at rho_ref, T_f), and
    the model at one slot with the arguments of its map over the N slots (for the Hessian,
    `nlp_isac.methods.joint.derivatives`)."""
    M, N = lay.M, lay.N
    sample_args = [sy.samples] if shape.n_samples else []
    design = (sy.rho, sy.b_re, sy.b_im, sy.V_re, sy.V_im)
    if parameterization == "tangent":
        antennas = ca.SX.sym("M")
        T_re, T_im = ca.SX.sym("T_re", M, M * N), ca.SX.sym("T_im", M, M * N)
        kappa_ref = ca.SX.sym("kappa_ref", shape.n_steering, N)
        extra = [antennas, ca.vec(T_re), ca.vec(T_im)]
        args = [*design, T_re, T_im, sy.p, antennas, *sample_args, kappa_ref]
        maps = symbolic.tangent_trajectory_functions
        extra_after = [ca.vec(kappa_ref)]
    elif parameterization == "subspace":
        antennas = ca.SX.sym("M")
        T_re, T_im = ca.SX.sym("T_re", M, M * N), ca.SX.sym("T_im", M, M * N)
        Tf_re, Tf_im = ca.SX.sym("Tf_re", M, M * N), ca.SX.sym("Tf_im", M, M * N)
        kappa_ref = ca.SX.sym("kappa_ref", M, N)
        extra = [antennas, ca.vec(T_re), ca.vec(T_im)]
        if hybrid:
            args = [*design, T_re, T_im, sy.p, antennas, *sample_args, Tf_re, Tf_im, kappa_ref]
            maps = symbolic.hybrid_subspace_trajectory_functions
            extra_after = [ca.vec(Tf_re), ca.vec(Tf_im), ca.vec(kappa_ref)]
        else:
            args = [*design, T_re, T_im, sy.p, antennas, *sample_args]
            maps = symbolic.subspace_trajectory_functions
            extra_after = []
    else:
        args = [*design, sy.p, *sample_args]
        extra, extra_after = [], []
        outs = symbolic.trajectory_functions(M, N, "factor", shape).all(*args)
        slot = build_slot_functions(M, "factor", shape).all
        return dict(zip(symbolic.SLOT_OUTPUTS, outs, strict=True)), extra, extra_after, slot, args
    outs = maps(N, shape)(*args)
    return (dict(zip(symbolic.SLOT_OUTPUTS, outs, strict=True)), extra, extra_after,
            maps(1, shape), args)


def _objective_and_rows(sy: _Symbols, lay: Layout, out: dict[str, ca.SX],
                        caps: bool, shape: nodes.NodeShape, energy: bool,
                        bands: tuple[tuple[int, int], ...]
                        ) -> tuple[ca.SX, ca.SX, Blocks, list[ca.SX]]:
    """(f, g, the rows of g per family, the band sides' parameters)."""
    N, E, U = lay.N, shape.n_rows, lay.users
    if lay.epigraph:
        # (1, N) worst R_e per slot; (U, N) per stream for U users
        w = sy.x[lay.x["w"]].T if U == 1 else ca.reshape(sy.x[lay.x["w"]], U, N)
        f = -(ca.sum2(out["rate_u"]) - ca.sum2(w)) / N      # -(1/N) sum (R_u - max R_e)
    else:
        f = -ca.sum2(out["secrecy_diff"]) / N              # -(1/N) sum (R_u - R_e), bps/Hz
    if U > 1:
        f = ca.sum1(f)                                      # the sum over the users
    fair = None
    if lay.fair:   # "min": t <= (1/N) sum_n (R_k - max R_e,k) for every user k, maximize t
        per_user = ca.sum2(out["rate_u"] - w) if lay.epigraph else ca.sum2(out["secrecy_diff"])
        t = sy.x[lay.x["t"]]
        f, fair = -t, per_user / N - t
    g_parts: list[tuple[str, ca.SX]] = [("target", ca.vec(out["target_margin"]))]   # (13c)
    if caps:
        g_parts.append(("eavesdropper", ca.vec(out["eavesdropper_margin"])))     # (13d)
    g_parts.append(("power", out["power_margin"].T))                            # (13e)
    if not lay.fixed_trajectory:
        tf = symbolic.trajectory_functions(1, N, "factor", shape)
        g_parts.append(("speed", tf.speed_margin(sy.rho, sy.p).T))             # (2), squared
        if energy:
            g_parts.append(("energy", symbolic.energy_functions(N, shape).energy_margin(sy.rho,
                                                                                   sy.p)))
    if lay.epigraph and U == 1:
        g_parts.append(("worst", ca.vec(ca.repmat(w, E, 1) - out["rate_e"])))   # w >= R_e
    elif lay.epigraph:   # w_k >= R_e,k, rows stream-major (k E + r) as ``rate_e``
        ww = ca.vertcat(*[ca.repmat(w[k, :], E, 1) for k in range(U)])
        g_parts.append(("worst", ca.vec(ww - out["rate_e"])))
    side = []
    if bands:
        above = ca.SX.sym("above", len(bands), N)
        below = ca.SX.sym("below", len(bands), N)
        bf = symbolic.band_functions(N, shape, bands)
        g_parts.append(("bands", ca.vec(bf.margins(sy.rho, sy.p, above, below))))
        side = [ca.vec(above), ca.vec(below)]
    if fair is not None:
        g_parts.append(("fair", fair))
    rows = Blocks([(name, (int(e.shape[0]),)) for name, e in g_parts])
    return f, ca.vertcat(*(e for _, e in g_parts)), rows, side


@functools.cache
def _graph(M: int, N: int, caps: bool, fixed_trajectory: bool,
           parameterization: str, shape: nodes.NodeShape, energy: bool,
           bands: tuple[tuple[int, int], ...], hybrid: bool = False, fair: bool = False
           ) -> _Graph:
    sub = parameterization == "subspace"
    tangent = parameterization == "tangent"
    M = shape.n_steering if sub else 2 * shape.n_steering if tangent else M   # per slot
    R = shape.n_steering if tangent else M       # rows of the sensing factor L
    g_rows = constraint_rows(N, caps=caps,
                             fixed_trajectory=fixed_trajectory, shape=shape, energy=energy,
                             bands=len(bands), fair=fair)
    p_blocks = parameter_blocks(N, shape, parameterization, M, hybrid=hybrid,
                                bands=len(bands))
    lay = Layout.of(M, N, fixed_trajectory, epigraph=shape.n_rows > 1, R=R, g=g_rows,
                    p=p_blocks, users=shape.users, fair=fair)
    sy = _symbols(lay, shape)
    out, extra, extra_after, slot, args = _slot_outputs(sy, lay, parameterization, shape,
                                                        hybrid)
    f, g, rows, side = _objective_and_rows(sy, lay, out, caps, shape, energy,
                                           bands)
    assert rows.rows() == g_rows.rows()
    params = ca.vertcat(sy.p, ca.vec(sy.rho_ref), sy.s, *extra, ca.vec(sy.samples),
                        *extra_after, *side)
    assert params.shape[0] == p_blocks.size
    x = sy.x
    nlp = {"x": x, "p": params, "f": f, "g": g}
    space = 'sub' if sub else 'tan' if tangent else f'M{M}'
    tag = (f"joint_{space}_N{N}_{'ss' if caps else 'nss'}"
           f"{'_fixed' if fixed_trajectory else ''}{shape.tag}{'_energy' if energy else ''}"
           f"{'_hybrid' if hybrid else ''}{'_min' if fair else ''}")
    evaluate = ca.Function(tag + "_eval", [x, params], [f, g], ["x", "p"], ["f", "g"])
    rates = ca.Function(tag + "_rate_e", [x, params], [out["rate_e"]], ["x", "p"], ["rate_e"])
    # f and g over symbols in place of the slot outputs, for the per-slot derivatives
    symbols = {k: ca.SX.sym(k, v.shape[0], v.shape[1]) for k, v in out.items()}
    f_o, g_o, _, side_o = _objective_and_rows(sy, lay, symbols, caps, shape, energy, bands)
    if side:                                   # the same band sides as the NLP's parameters
        f_o, g_o = ca.substitute([f_o, g_o], [ca.vertcat(*side_o)], [ca.vertcat(*side)])
    derived = derivatives.slot_derivatives(x, params, slot, N, args,
                                           [symbols[k] for k in symbolic.SLOT_OUTPUTS],
                                           f_o, g_o)
    return _Graph(tag, nlp, lay, evaluate, rates, derived)
