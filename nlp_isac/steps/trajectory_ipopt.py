"""Exact trajectory step (P4) as a nonlinear program solved by IPOPT, beams fixed.

With b[n] and A_s[n] fixed, (P4) is solved directly, without the paper's linearizations
(P5.l). Variables: the interior positions rho[2..N-1] (the end points (1) are parameters, so
(1) holds exactly), and with several eavesdropper rows (J eavesdroppers, disk samples) the
epigraph w[n] >= every row's rate. Objective: maximize ``(1/N) sum_n (R_u[n] - R_e[n])``,
(P4) without the ``[.]^+`` (dropped for smoothness). Rows, all O(1) and tightened by
``margin``: (23a) every target's floor, (23b) every eavesdropper row's cap (with sensing
security), (2) squared, and the energy budget (smooth conservative bound). The blocks of x,
p and g are named by `trajectory_layout`.

Error disks are sampled and the samples exchanged for the worst distances of IPOPT's point
until the judge (rigorous over every disk) accepts, as in `nlp_isac.methods.joint`
(docs/design/joint_nlp.md): a verified start's rows met by less than the margin ask only what
the start achieves, and an exchange round whose IPOPT point fails the judge goes on from the
best verified point.

The scenario and the beams are NLP parameters, so one ``casadi.nlpsol`` serves every
scenario and beam of a shape; solvers are cached per ``(M, N, caps, IPOPT
options, parameterization, node shape, energy)``.

Invariant: the step never returns a worse point than ``rho0``: IPOPT's point is returned only
when the judge accepts it (true margins >= -``feasibility_tol``) and its true objective (with
``[.]^+``) is higher, or ``rho0`` itself is infeasible; otherwise ``rho0``, with the mapped
IPOPT status.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable, Mapping
from typing import Any

import casadi as ca
import numpy as np

from nlp_isac import symbolic
from nlp_isac.backends.ipopt import (
    Blocks,
    NlpLayout,
    cache_key,
    nlpsol,
    raw_options,
    solve_stats,
)
from nlp_isac.core.options import IpoptOptions, TrajectoryIpoptOptions
from nlp_isac.core.result import Status, design_arrays, single_beam
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SchemeSpec
from nlp_isac.model import nodes, subspace
from nlp_isac.steps.trajectory_sca import TrajectoryResult, fixed_beam_acceptor

__all__ = [
    "TrajectorySolver",
    "optimize_trajectory_ipopt",
    "span_coefficients",
    "trajectory_layout",
    "trajectory_solver",
]

Accept = Callable[[np.ndarray], tuple[float, bool]]


# --------------------------------------------------------------------------- the NLP
@dataclasses.dataclass(frozen=True)
class TrajectorySolver:
    """A built (P4) solver of one shape.

    Attributes
    ----------
    solver : casadi.Function
        ``casadi.nlpsol`` (IPOPT). Decision vector ``x = vec(rho[2..N-1]^T)`` (2 (N-2),
        column-major, i.e. x0, y0, x1, y1, ...), metres, then with more than one eavesdropper
        row the epigraph ``w`` (N,) of the worst eavesdropper rate per slot (bps/Hz);
        parameter vector as packed by `pack_parameters`.
    M, N : int
    caps : bool
    layout : NlpLayout
        The blocks of x, p and g (`trajectory_layout`).
    build_time_s : float
        Wall time spent building the graph and the solver.
    parameterization : str
    shape : nlp_isac.model.nodes.NodeShape
    energy : bool
    eavesdropper_rates : casadi.Function
        ``(x, p) -> (E, N)``: the sampled eavesdropper rates, bps/Hz.
    evaluate : casadi.Function
        ``(x, p) -> g``: the constraint rows.
    """

    solver: ca.Function
    M: int
    N: int
    caps: bool
    layout: NlpLayout
    build_time_s: float
    parameterization: str = "full"
    shape: nodes.NodeShape = nodes.PAPER_SHAPE
    energy: bool = False
    eavesdropper_rates: ca.Function | None = None
    evaluate: ca.Function | None = None

    @property
    def epigraph(self) -> bool:
        return self.shape.n_rows > 1

    def pack_parameters(self, sc: Scenario, b: np.ndarray, A: np.ndarray,
                        rho_ref: np.ndarray | None = None,
                        samples: np.ndarray | None = None) -> np.ndarray:
        """NLP parameter vector: scenario (`nlp_isac.symbolic.scenario_parameters`), then
        vec(b_re), vec(b_im) (M x N), vec(A_re), vec(A_im) (M x M N), column-major.

        Subspace solver: b and A_s are given by their coefficients ``beta`` (N, K) and
        ``Sigma`` (N, K, K) in the steering vectors at ``rho_ref`` (``b = Phi(rho_ref) beta``,
        see `span_coefficients`), then ``kappa(rho_ref)`` and M. A node shape with disks
        appends the samples (J, N, S) (`nlp_isac.model.subspace.flat_samples`).
        """
        _, b_re, b_im, A_re, A_im = symbolic.trajectory_inputs(np.zeros((self.N, 2)), b, A)
        parts = {"scenario": symbolic.scenario_parameters(sc)}
        parts.update({k: X.ravel(order="F") for k, X in
                      zip(("b_re", "b_im", "A_re", "A_im"), (b_re, b_im, A_re, A_im),
                          strict=True)})
        if self.parameterization == "subspace":
            if rho_ref is None:
                raise ValueError("the subspace trajectory solver needs rho_ref")
            parts.update(kappa_ref=subspace.steering_cosines(sc, rho_ref, self.shape),
                         antennas=float(sc.antennas))
        parts["samples"] = subspace.flat_samples(self.shape, samples, self.N).ravel(order="F")
        return self.layout.p.pack(parts)

    def trajectory(self, sc: Scenario, x: np.ndarray) -> np.ndarray:
        """The trajectory (N, 2) of a decision vector x (the end points from ``sc``)."""
        return np.vstack([np.asarray(sc.start_m), self.layout.x.unpack(x)["rho"],
                          np.asarray(sc.end_m)])


def trajectory_layout(M: int, N: int, *, caps: bool, parameterization: str,
                      shape: nodes.NodeShape, energy: bool, fair: bool = False) -> NlpLayout:
    """The blocks of the (P4) NLP (M: the coordinates per slot of the beams' model).

    x: ``rho`` (N-2, 2) the interior positions, metres; ``w`` (N,) the epigraph of the worst
    eavesdropper rate per slot (bps/Hz; empty with one eavesdropper row); ``t`` (1,) the
    epigraph of the least user's average (``fair``: objective "min" with U >= 2 users). g:
    ``target`` (N-2, T) (23a), ``eavesdropper`` (N-2, E) (23b, with sensing security),
    ``speed`` (N-1,) (2), ``energy`` (1,) (with a budget), ``worst`` (N, E) ``w[n] -
    R_e[n, row] >= 0`` (the epigraph), ``fair`` (U,) ``(1/N) sum_n (R_k - w_k) - t >= 0``.
    p: ``scenario``, ``b_re``, ``b_im`` (N, M), ``A_re``, ``A_im`` (N, M, M), for the
    subspace form ``kappa_ref`` (N, M) and ``antennas``, ``samples``. With U = `NodeShape.users`
    >= 2 the beams are (N, U, M), ``w`` (N, U) and ``worst`` (N, U E) (stream-major).
    """
    E, T, U = shape.n_rows, shape.targets, shape.users
    w = (N if E > 1 else 0,) if U == 1 else (N if E > 1 else 0, U)
    x = Blocks([("rho", (N - 2, 2)), ("w", w)] + ([("t", (1,))] if fair else []))
    g = [("target", (N - 2, T))]
    if caps:
        g.append(("eavesdropper", (N - 2, E)))
    g.append(("speed", (N - 1,)))
    if energy:
        g.append(("energy", (1,)))
    if E > 1:
        g.append(("worst", (N, E) if U == 1 else (N, U * E)))
    if fair:
        g.append(("fair", (U,)))
    beam = (N, M) if U == 1 else (N, U, M)
    p = [("scenario", (symbolic.n_parameters(shape),)), ("b_re", beam), ("b_im", beam),
         ("A_re", (N, M, M)), ("A_im", (N, M, M))]
    if parameterization == "subspace":
        p += [("kappa_ref", (N, M)), ("antennas", (1,))]
    p.append(("samples", (N, shape.n_samples)))
    return NlpLayout(x, Blocks(p), Blocks(g))


def span_coefficients(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray,
                      rtol: float, shape: nodes.NodeShape = nodes.PAPER_SHAPE
                      ) -> tuple[np.ndarray, np.ndarray] | None:
    """Coefficients (beta (N, K), Sigma (N, K, K)) with ``b = Phi(rho) beta`` and
    ``A_s = Phi(rho) Sigma Phi(rho)^H`` to relative residual ``rtol`` per slot, or None when
    (b, A_s) is not in the steering span at rho (`nlp_isac.model.subspace`; Phi: the steering nodes
    of an exact node ``shape``)."""
    T, _ = subspace.trajectory_map(sc, rho, shape=shape)
    B = subspace.steering_matrix(sc, rho, shape) @ T
    c, S = subspace.to_coordinates(B, b, A)
    b2, A2 = B @ c[..., None], B @ S @ np.conj(np.swapaxes(B, 1, 2))
    res_b = np.linalg.norm(b - b2[..., 0], axis=1)
    res_A = np.linalg.norm(A - A2, axis=(1, 2))
    scale = np.linalg.norm(b, axis=1) + np.linalg.norm(A, axis=(1, 2)) + 1e-300
    if np.any(res_b + res_A > rtol * scale):
        return None
    Th = np.conj(np.swapaxes(T, 1, 2))
    return np.einsum("nij,nj->ni", T, c), T @ S @ Th


def trajectory_solver(M: int, N: int, *, caps: bool,
                      ipopt_options: Mapping[str, Any] | None = None,
                      parameterization: str = "full", shape: nodes.NodeShape = nodes.PAPER_SHAPE,
                      energy: bool = False, fair: bool = False) -> TrajectorySolver:
    """The (P4) IPOPT solver for shape (M, N), built once per options and then cached.

    Parameters
    ----------
    M, N : int
        Antennas and slots (N >= 3: with N = 2 there is nothing to optimize).
    caps : bool
        Include (23b).
    ipopt_options : mapping, optional
        IPOPT options (without the ``ipopt.`` prefix), merged over
        `nlp_isac.backends.ipopt.BASE_OPTIONS` (print_level 0, MUMPS, ...). Part of the cache
        key.
    parameterization : {"full", "subspace"}
        ``"full"``: b, A_s as M-dimensional parameters (graph O(M^2 N)). ``"subspace"``: b,
        A_s by their coefficients in the steering vectors at the start trajectory
        (`symbolic.fixed_basis_trajectory_functions`; graph independent of M, which is
        not part of the cache key; only for node shapes without disks).
    shape : nlp_isac.model.nodes.NodeShape
        Targets and eavesdropper rows (`nlp_isac.model.nodes.node_shape`).
    energy : bool
        Include the energy budget.
    fair : bool
        With U >= 2 users (``shape.users``, full form only): the objective "min" through an
        epigraph variable ``t`` instead of the users' sum.

    Returns
    -------
    TrajectorySolver
        The same object for the same ``(M, N, caps, ipopt_options,
        parameterization, shape, energy)``.
    """
    if int(N) < 3:
        raise ValueError(f"the trajectory NLP needs N >= 3 slots, got {N}")
    if parameterization not in ("full", "subspace"):
        raise ValueError(f"parameterization must be 'full' or 'subspace', got "
                         f"{parameterization!r}")
    key = cache_key(ipopt_options)
    if parameterization == "subspace" and (shape.n_samples or shape.users > 1):
        raise ValueError("the subspace trajectory solver needs a node shape without disks "
                         "and with one user")
    M = int(M) if parameterization == "full" else shape.n_steering
    return _build_solver(M, int(N), bool(caps), key, parameterization, shape,
                         bool(energy), bool(fair) and shape.users > 1)


@functools.cache
def _build_solver(M: int, N: int, caps: bool,
                  ipopt_items: tuple[tuple[str, Any], ...], parameterization: str = "full",
                  shape: nodes.NodeShape = nodes.PAPER_SHAPE, energy: bool = False,
                  fair: bool = False) -> TrajectorySolver:
    t0 = time.perf_counter()
    ix = {name: i for i, name in enumerate(symbolic.PARAMETER_NAMES)}
    E, U = shape.n_rows, shape.users
    X = ca.SX.sym("rho_interior", 2, N - 2)
    w = ca.SX.sym("w", U, N if E > 1 else 0)               # epigraph of the worst R_e(,k)
    t = ca.SX.sym("t", 1 if fair else 0)                   # epigraph of the least user
    p = ca.SX.sym("p", symbolic.n_parameters(shape))
    b_re, b_im = ca.SX.sym("b_re", M, U * N), ca.SX.sym("b_im", M, U * N)
    A_re, A_im = ca.SX.sym("A_re", M, M * N), ca.SX.sym("A_im", M, M * N)
    samples = ca.SX.sym("samples", shape.n_samples, N)
    sample_args = [samples] if shape.n_samples else []
    start = p[ix["start_x_m"]:ix["start_x_m"] + 2]
    end = p[ix["end_x_m"]:ix["end_x_m"] + 2]
    rho = ca.horzcat(start, X, end)
    extra = []
    if parameterization == "subspace":   # b, A_s: coefficients beta, Sigma (M = K here)
        kappa_ref, antennas = ca.SX.sym("kappa_ref", M, N), ca.SX.sym("M")
        outs = symbolic.fixed_basis_trajectory_functions(N, shape)(rho, b_re, b_im, A_re, A_im,
                                                             kappa_ref, p, antennas,
                                                             *sample_args)
        extra = [ca.vec(kappa_ref), antennas]
    else:
        outs = symbolic.trajectory_functions(M, N, "covariance", shape).all(rho, b_re, b_im, A_re,
                                                                      A_im, p, *sample_args)
    out = dict(zip(symbolic.SLOT_OUTPUTS, outs, strict=True))
    objective, fair_rows = _objective(out, w, t, N, U, E)
    inner = slice(1, N - 1)
    g = [ca.vec(out["target_margin"][:, inner])]           # (23a), interior slots
    if caps:
        g.append(ca.vec(out["eavesdropper_margin"][:, inner]))   # (23b)
    g.append(symbolic.trajectory_functions(1, N, "factor", shape).speed_margin(rho, p).T)  # (2)
    if energy:
        g.append(symbolic.energy_functions(N, shape).energy_margin(rho, p))
    if E > 1 and U == 1:
        g.append(ca.vec(ca.repmat(w, E, 1) - out["rate_e"]))    # w[n] >= R_e[n, row]
    elif E > 1:     # w_k[n] >= R_e,k[n, row], stream-major as ``rate_e``
        g.append(ca.vec(ca.vertcat(*[ca.repmat(w[k, :], E, 1) for k in range(U)])
                        - out["rate_e"]))
    g = ca.vertcat(*g, *fair_rows)
    params = ca.vertcat(p, ca.vec(b_re), ca.vec(b_im), ca.vec(A_re), ca.vec(A_im), *extra,
                        ca.vec(samples))
    xv = ca.vertcat(ca.vec(X), ca.vec(w), t)
    nlp = {"x": xv, "p": params, "f": objective, "g": g}
    layout = trajectory_layout(M, N, caps=caps, parameterization=parameterization,
                               shape=shape, energy=energy, fair=fair)
    assert (xv.shape[0], params.shape[0], g.shape[0]) == (layout.x.size, layout.p.size,
                                                          layout.g.size)
    shape_tag = "sub" if parameterization == "subspace" else f"M{M}"
    tag = (f"traj_ipopt_{shape_tag}_N{N}_{'ss' if caps else 'nss'}{shape.tag}"
           f"{'_energy' if energy else ''}{'_min' if fair else ''}")
    solver = nlpsol(tag, nlp, ipopt_items)
    rates = ca.Function(tag + "_rate_e", [xv, params], [out["rate_e"]], ["x", "p"], ["rate_e"])
    evaluate = ca.Function(tag + "_g", [xv, params], [g], ["x", "p"], ["g"])
    return TrajectorySolver(solver, M, N, caps, layout,
                            time.perf_counter() - t0, parameterization, shape, energy, rates,
                            evaluate)


def _objective(out: dict[str, ca.SX], w: ca.SX, t: ca.SX, N: int, U: int, E: int
               ) -> tuple[ca.SX, list[ca.SX]]:
    """The objective of (P4) and the ``fair`` rows: -(1/N) sum_n sum_k (R_k - max R_e,k)
    (the epigraph w for E > 1), or for ``t`` (the objective "min") -t with the rows
    ``(1/N) sum_n (R_k - max R_e,k) - t``."""
    if E > 1:
        per_user = ca.sum2(out["rate_u"] - w) / N          # (1/N) sum (R_u - max R_e)
    else:
        per_user = ca.sum2(out["secrecy_diff"]) / N        # (1/N) sum (R_u - R_e)
    if t.shape[0]:
        return -t, [per_user - t]
    if U == 1 and E > 1:   # the one-user graph as it was, operation for operation
        return -(ca.sum2(out["rate_u"]) - ca.sum2(w)) / N, []
    if U == 1:
        return -ca.sum2(out["secrecy_diff"]) / N, []
    return -ca.sum1(per_user), []


# --------------------------------------------------------------------------- the step
def _result(rho: np.ndarray, objective: float, iterations: int, status: Status,
            history: list[float], time_s: float, message: str) -> TrajectoryResult:
    names = {f.name for f in dataclasses.fields(TrajectoryResult)}
    extra = {"message": message} if "message" in names else {}
    return TrajectoryResult(trajectory_m=rho, objective=float(objective),
                            iterations=int(iterations), status=status, history=history,
                            time_s=float(time_s), **extra)


def optimize_trajectory_ipopt(sc: Scenario, rho0: np.ndarray, b: np.ndarray, A: np.ndarray, *,
                              spec: SchemeSpec,
                              options: TrajectoryIpoptOptions | None = None,
                              ipopt: IpoptOptions | None = None,
                              accept: Accept | None = None) -> TrajectoryResult:
    """Solve the trajectory step (P4) exactly with IPOPT, beams (b, A_s) fixed.

    Parameters
    ----------
    sc : Scenario
    rho0 : (N, 2) float
        Starting trajectory, metres (IPOPT's initial point; the fallback result).
    b : (N, M) complex
        Fixed information beams, sqrt(W); (N, K, M) for K >= 2 users (the full form, the
        objective "sum" or "min"; error disks with the samples shared by the streams and
        each stream's worst distance exchanged, `nlp_isac.symbolic.exchange_samples`).
    A : (N, M, M) complex
        Fixed sensing covariances A_s (Hermitian PSD), W.
    spec : SchemeSpec
        The scheme (``spec.sensing_security``: keep the eavesdropper cap (23b)).
    options : TrajectoryIpoptOptions, optional
        The step's options (default: `TrajectoryIpoptOptions()`). The IPOPT options they
        give are part of the solver cache key, so changing them builds (and caches) another
        solver. ``parameterization``: ``"subspace"`` evaluates the fixed beams through their
        coefficients in the steering vectors at rho0 (closed-form Gram matrix, graph
        independent of M) when they lie in that span to ``span_rtol`` - as the beamforming
        step's designs do - else the full form; ``"auto"`` (default) does so for M >
        `nlp_isac.model.subspace.AUTO_FULL_MAX_ANTENNAS`; ``"full"`` never.
    ipopt : IpoptOptions, optional
        The method's raw IPOPT options (``options["ipopt"]``), over the step's.
    accept : callable, optional
        ``accept(rho) -> (objective, feasible)`` judging ``rho0`` and IPOPT's point instead of
        the fixed-beam evaluation (true objective with [.]^+ and the true margins of (1), (2),
        (23a), (23b) to relative ``feasibility_tol``).

    Returns
    -------
    TrajectoryResult
        ``trajectory_m`` is IPOPT's point when it is feasible and better than ``rho0`` (or
        ``rho0`` is infeasible), else ``rho0``; ``status`` is IPOPT's status mapped by
        `nlp_isac.backends.ipopt.map_status` in both cases (non-finite inputs: SOLVER_ERROR
        without running IPOPT); ``iterations`` are IPOPT's; ``history`` is
        ``[objective(rho0)]``, followed by the objective of IPOPT's point when it is accepted;
        ``message`` says which.
    """
    t_start = time.perf_counter()
    opts = options if options is not None else TrajectoryIpoptOptions()
    rho0, b, A = design_arrays(sc, rho0, b, A)
    if sc.n_users == 1:
        b = single_beam(b)  # the trajectory step of one user's beam: its (N, M) form
    if not (np.all(np.isfinite(rho0)) and np.all(np.isfinite(b)) and np.all(np.isfinite(A))):
        return _result(rho0, float("nan"), 0, Status.SOLVER_ERROR, [],
                       time.perf_counter() - t_start, "non-finite rho0, b or A_s; IPOPT not run")
    judge = accept or fixed_beam_acceptor(sc, b, A, caps=spec.sensing_security,
                                          tol=float(opts.feasibility_tol))
    f0, ok0 = judge(rho0)
    if sc.slots < 3:
        return _result(rho0, f0, 0, Status.CONVERGED, [float(f0)],
                       time.perf_counter() - t_start, "no interior slots to optimize")
    problem = _Problem.of(sc, rho0, b, A, opts, ipopt_options(opts, ipopt),
                          caps=spec.sensing_security)
    return problem.solve(rho0, f0, ok0, judge, t_start)


def ipopt_options(opts: TrajectoryIpoptOptions, raw: IpoptOptions | None) -> dict[str, Any]:
    """The IPOPT options of the step's solves, with the user's raw IPOPT options over them."""
    options = {"max_iter": int(opts.max_iter), "tol": float(opts.tol),
               **raw_options(raw)}
    if opts.max_cpu_time is not None:
        options["max_cpu_time"] = float(opts.max_cpu_time)
    return options


@dataclasses.dataclass
class _Problem:
    """The (P4) NLP of one step: the solver, the fixed beams in its parameters, the disk
    samples and the extra room of the sampled caps."""

    sc: Scenario
    b: np.ndarray
    A: np.ndarray
    opts: TrajectoryIpoptOptions
    caps: bool
    ts: TrajectorySolver
    coef: tuple[np.ndarray, np.ndarray] | None
    rho0: np.ndarray
    samples: np.ndarray
    delta: np.ndarray

    @classmethod
    def of(cls, sc: Scenario, rho0: np.ndarray, b: np.ndarray, A: np.ndarray,
           opts: TrajectoryIpoptOptions, options: Mapping[str, Any], *,
           caps: bool) -> _Problem:
        """The solver of the step: the subspace form when asked for (or ``auto`` with
        M > `nlp_isac.model.subspace.AUTO_FULL_MAX_ANTENNAS`) and the beams lie in the
        steering span of rho0, else the full form."""
        N, M = sc.slots, sc.antennas
        par = str(opts.parameterization)
        shape = nodes.node_shape(sc, int(opts.disk_samples))
        energy = sc.energy_budget_j is not None
        samples = symbolic.initial_samples(shape, N, int(opts.exchange_slots))
        coef = None
        if shape.n_samples == 0 and shape.users == 1 and (
                par == "subspace" or (par == "auto" and M > subspace.AUTO_FULL_MAX_ANTENNAS)):
            coef = span_coefficients(sc, rho0, b, A, float(opts.span_rtol), shape)
        ts = trajectory_solver(M, N, caps=caps, ipopt_options=options,
                               parameterization="subspace" if coef is not None else "full",
                               shape=shape, energy=energy,
                               fair=shape.users > 1 and sc.objective == "min")
        return cls(sc, b, A, opts, caps, ts, coef, rho0, samples,
                   np.zeros((shape.eavesdroppers, N)))

    def parameters(self, samples: np.ndarray) -> np.ndarray:
        if self.coef is not None:
            return self.ts.pack_parameters(self.sc, self.coef[0], self.coef[1], self.rho0,
                                           samples)
        return self.ts.pack_parameters(self.sc, self.b, self.A, samples=samples)

    def lower_bounds(self) -> np.ndarray:
        """lbg: every row at least ``margin``; the sampled caps with room for the
        beampattern between samples."""
        shape, N, margin = self.ts.shape, self.sc.slots, float(self.opts.margin)
        lbg = np.full(self.ts.layout.g.size, margin)
        if self.caps and shape.n_samples:
            lbg[self.ts.layout.g["eavesdropper"]] = symbolic.disk_lower_bounds(
                shape, N, margin, float(self.opts.disk_margin) + self.delta, slice(1, N - 1))
        return lbg

    def start_point(self, r: np.ndarray, smp: np.ndarray) -> np.ndarray:
        """x of trajectory r (w at the worst sampled eavesdropper rate of r, per stream for
        several users; t at the least user's average, within the margin)."""
        x = r[1:-1].ravel()
        lay, U = self.ts.layout, self.ts.shape.users
        if self.ts.epigraph or "t" in lay.x:
            x = np.concatenate([x, np.zeros(lay.x.size - x.size)])
        pv = self.parameters(smp) if self.ts.epigraph or "t" in lay.x else None
        if self.ts.epigraph and U == 1:
            x[lay.x["w"]] = np.max(np.asarray(self.ts.eavesdropper_rates(x, pv)), axis=0)
        elif self.ts.epigraph:
            rates = np.asarray(self.ts.eavesdropper_rates(x, pv), dtype=float)   # (U E, N)
            x[lay.x["w"]] = np.max(rates.reshape(U, -1, rates.shape[1]), axis=1).T.ravel()
        if "t" in lay.x:
            g = np.asarray(self.ts.evaluate(x, pv), dtype=float).ravel()      # at t = 0
            x[lay.x["t"]] = np.min(g[lay.g["fair"]]) - float(self.opts.margin)
        return x

    def solve(self, rho0: np.ndarray, f0: float, ok0: bool, judge: Accept, t_start: float
              ) -> TrajectoryResult:
        """IPOPT from rho0, then (error disks) re-solves with exchanged samples."""
        sc, ts, opts, shape = self.sc, self.ts, self.opts, self.ts.shape
        margin = float(opts.margin)
        history = [float(f0)]
        x0 = self.start_point(rho0, self.samples)
        rho, f, ok = rho0, f0, ok0
        x0_ok = ok0          # whether x0 is a verified point (rho0, or the best so far)
        iterations, exchanges, status, return_status = 0, 0, Status.SOLVER_ERROR, "not_run"
        verdicts: list[str] = []
        turn = np.zeros((shape.eavesdroppers, sc.slots), dtype=int)
        for _ in range(1 + (int(opts.max_exchanges) if shape.n_samples else 0)):
            pv = self.parameters(self.samples)
            lbg = self.lower_bounds()
            if x0_ok and shape.n_samples:
                # knife edges (as in `nlp_isac.methods.joint`): a verified start may meet a
                # floor and a disk's cap with equality within the verifier's tolerance; a row
                # it meets by less than the margin asks only what it achieves, so IPOPT
                # starts feasible
                g0 = np.asarray(ts.evaluate(x0, pv), dtype=float).ravel()
                lbg = np.where(np.isfinite(g0) & (g0 < margin), np.minimum(lbg, g0), lbg)
            try:
                sol = ts.solver(x0=x0, p=pv, lbg=lbg, ubg=np.inf)
                stats = solve_stats(ts.solver)
                return_status = stats.return_status
                iterations += stats.iterations
                x = np.asarray(sol["x"], dtype=float).ravel()
            except RuntimeError as exc:  # evaluation errors that escape error_on_fail=False
                return _result(rho, f, iterations, Status.SOLVER_ERROR, history,
                               time.perf_counter() - t_start, f"IPOPT failed: {exc}")
            status = stats.status
            cand = ts.trajectory(sc, x)
            finite = bool(np.all(np.isfinite(x)))
            fc, okc = judge(cand) if finite else (float("nan"), False)
            if okc and (fc > f or not ok):
                rho, f, ok = cand, fc, True
                verdicts.append("IPOPT point accepted")
                history.append(float(f))
            else:
                verdicts.append("IPOPT point infeasible, kept the best point" if not okc
                                else "IPOPT point not better, kept the best point")
            if not (shape.n_samples and finite):
                break
            # error disks: exchange samples for the worst distances of IPOPT's point, re-solve
            self.samples, changed, info = symbolic.exchange_samples(
                sc, cand, self.b, self.A, self.samples, shape,
                caps=self.caps,
                sampled_rate_e=np.asarray(ts.eavesdropper_rates(x, pv), dtype=float),
                exchange_slots=int(opts.exchange_slots), rate_tol=float(opts.rate_tol),
                turn=turn)
            if not changed:
                break
            exchanges += 1
            self.delta += 2.0 * info["shortfall"]    # room for what the samples missed
            if okc or not ok:
                x0, x0_ok = x, okc
            else:   # go on from the best verified point, with the worst distances of IPOPT's
                x0, x0_ok = self.start_point(rho, self.samples), True
        verdict = verdicts[-1] if len(verdicts) == 1 else \
            f"{exchanges} disk-sample exchanges; " + "; ".join(verdicts)
        if rho is rho0:
            verdict = verdict.replace("kept the best point", "kept rho0")
        message = f"IPOPT {return_status} after {iterations} iterations; {verdict}"
        return _result(rho, f, iterations, status, history, time.perf_counter() - t_start,
                       message)
