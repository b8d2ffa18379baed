"""Beamforming step (P2)/(P3): SDR + SCA in cvxpy and the rank-one recovery of Lemma 1.

With the trajectory fixed, (P3) is solved by semidefinite relaxation (the rank constraint (14a)
dropped) and successive convex approximation: at iterate l the concave-minus-concave
objective is replaced by the minorizer (15) with the Taylor coefficients delta_u, Lambda_u,
delta_e, Lambda_e of (16)-(19). Each convex subproblem is one cvxpy problem over all N slots,
built once per shape with Parameters (it is DPP), solved by Clarabel (default) or SCS; with
``per_slot`` Clarabel solves each slot's program straight from the Parameters (no cvxpy
compilation: `SdrProblem.conic_data`). When
the solver gives up on it, its slots are solved on their own (the one-slot problem, also built
once), and a slot that fails again goes down `nlp_isac.backends.conic.attempts`: Clarabel
regularized more, then the other solver, on that slot only.

Several targets and eavesdroppers: every target's floor (13c) and every
eavesdropper's cap (13d) are constraints; the worst eavesdropper enters by an epigraph t_n over
the linearized rates of all eavesdropper rows (`SdrProblem`). An eavesdropper with an error
disk is a set of rows: `SDR_DISK_SAMPLES` distances of its exact interval plus `EXCHANGE_ROWS`
filled by an exchange with `nlp_isac.model.uncertainty.worst_case` (the worst cap and rate
distances of each solution, then a re-solve), the caps at a disk's rows tightened by
`DISK_CAP_MARGIN`; `scale_into_caps` removes what the rigorous bound still finds. The problem
separates over the slots: with more than one row it is solved slot by slot (the compilation of
one joint problem grows as (N R)^2), and a slot whose solution fails the re-check keeps its
last verified design (or, at the start, the most robust one of `FloorProblem`). The reported
objective is always the true worst case (`nlp_isac.model.secrecy.average_secrecy_rate`).

Scaling: channels are normalized by the noise, powers by ``P_max`` (variables
``B / P_max``, ``A_s / P_max``), beampattern constraints by their thresholds, so every
constraint of the cvxpy problem is O(1).
"""

from __future__ import annotations

import collections
import contextlib
import functools
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from nlp_isac.backends import conic
from nlp_isac.core.constants import (
    CLOSED_FORM_DISK_SAMPLES,
    FEAS_MARGIN,
    LARGE_M,
    SDR_DISK_SAMPLES,
)
from nlp_isac.core.covariance import CovarianceFactor
from nlp_isac.core.errors import distinct
from nlp_isac.core.options import BeamformingOptions
from nlp_isac.core.result import Status, beams, single_beam
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES, SchemeSpec
from nlp_isac.model import nodes, secrecy, subspace, uncertainty
from nlp_isac.model.nodes import EavesdropperRows, Nodes
from nlp_isac.steps import closed_forms
from nlp_isac.steps.rank_one import coordinate_recovery, project_psd, rank_one_recovery

#: Further rows per error disk for the exchange: the worst distances found between the
#: samples (`exchange`); when all are used, the oldest is replaced.
EXCHANGE_ROWS = 6
#: Most exchange rounds (re-solves of one SCA subproblem with new distances).
MAX_EXCHANGE_ROUNDS = 8
#: Relative tightening of the caps (13d) at a disk's sampled distances: room for the excess
#: between them, so that the exchange needs no distances closer than about
#: sqrt(2 DISK_CAP_MARGIN / curvature) in u (near-duplicate rows stall the conic solver).
DISK_CAP_MARGIN = 1e-4
#: A worst distance closer than this fraction of the disk's interval (in u = D / d) to one of
#: its rows is not added (`DISK_CAP_MARGIN` covers it; what is left is scaled away).
EXCHANGE_MIN_GAP = 2e-3
#: An eavesdropper's worst rate over its disk may exceed the largest at its rows by this much
#: (bps/Hz) before its distance is added.
RATE_EXCHANGE_TOL = 1e-6

@dataclass
class BeamformingResult:
    """Outcome of the beamforming step at a fixed trajectory.

    Attributes
    ----------
    b : (N, M) complex
        Rank-one information beams recovered by Lemma 1 (eq. (20)).
    A_s : (N, M, M) complex
        Sensing covariances (eq. (22)), PSD.
    objective : float
        True average secrecy rate (1/N) sum [R_u - R_e]^+ at (b, A_s), bps/Hz.
    feasible : bool
        Whether (b, A_s) satisfies (13c)-(13e) at the trajectory (to 1e-6).
    status : Status
    iterations : int
        SCA iterations (convex solves).
    history : list of float
        True objective after each SCA iteration.
    time_s : float
        Wall time of the step; ``solver_time_s`` the part inside the conic solver.
    """

    b: np.ndarray
    A_s: np.ndarray
    objective: float
    feasible: bool
    status: Status
    iterations: int
    history: list[float] = field(default_factory=list)
    time_s: float = 0.0
    solver_time_s: float = 0.0
    message: str = ""


# --------------------------------------------------------------------------- cvxpy problem
def real_embedding(H: np.ndarray) -> np.ndarray:
    """Real symmetric embedding [[Re H, -Im H], [Im H, Re H]] of Hermitian H, (..., 2M, 2M).

    For Hermitian H, X: ``tr(H X) = tr(emb(H) emb(X)) / 2``, and X is PSD iff emb(X) is.
    """
    return np.block([[H.real, -H.imag], [H.imag, H.real]])


def from_embedding(Y: np.ndarray, antennas: int) -> np.ndarray:
    """Hermitian X from a real symmetric 2M x 2M matrix Y, (..., M, M).

    Any PSD Y maps to a PSD X with the same value of every functional ``tr(emb(H) Y)/2``
    (average of Y and J Y J^T, which has the embedding structure), so the real relaxation
    needs no structure constraints.
    """
    M = antennas
    Y11, Y12 = Y[..., :M, :M], Y[..., :M, M:]
    Y21, Y22 = Y[..., M:, :M], Y[..., M:, M:]
    return 0.5 * (Y11 + Y22) + 0.5j * (Y21 - Y12)


@functools.cache
def _triu(antennas: int) -> tuple[np.ndarray, np.ndarray]:
    """Row-major upper-triangle indices of a 2M x 2M matrix (read-only: shared)."""
    iu, ju = np.triu_indices(2 * antennas)
    iu.flags.writeable = ju.flags.writeable = False
    return iu, ju


@functools.cache
def symmetric_unvec(n: int) -> sp.csr_matrix:
    """Sparse T (n^2, n (n + 1) / 2) with vec_rowmajor(X) = T @ x for the row-major upper
    triangle x of a symmetric n x n X (read-only: shared)."""
    iu, ju = np.triu_indices(n)
    k = np.arange(len(iu))
    off = iu != ju
    rows = np.concatenate([iu * n + ju, (ju * n + iu)[off]])
    cols = np.concatenate([k, k[off]])
    return sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n * n, len(iu)))


def _unvec_matrix(antennas: int) -> sp.csr_matrix:
    """`symmetric_unvec` of the 2M x 2M real embedding (`_triu`'s order)."""
    return symmetric_unvec(2 * antennas)


@functools.cache
def svec_order(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Clarabel's PSD triangle of an n x n matrix (the upper triangle by columns, the
    off-diagonal entries times sqrt 2) against the row-major upper triangle: (order: the
    row-major index of each Clarabel entry, scale: sqrt 2 or 1), each (n (n + 1) / 2,)."""
    iu, ju = np.triu_indices(n)
    order = np.lexsort((iu, ju))
    scale = np.where(iu[order] == ju[order], 1.0, np.sqrt(2.0))
    for a in (order, scale):
        a.flags.writeable = False
    return order, scale


@functools.cache
def _svec(antennas: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`svec_order` of the 2M x 2M embedding, with diag: 1.0 on the diagonal entries, (nu,)."""
    order, scale = svec_order(2 * antennas)
    return order, scale, (scale == 1.0).astype(float)


def _coeffs(H: np.ndarray) -> np.ndarray:
    """Row n: the vector c with ``c @ x_n = tr(H_n X_n)``, x_n the upper triangle of emb(X_n).

    ``tr(H X) = <emb(H), emb(X)> / 2``; an off-diagonal upper entry stands for two entries.
    """
    rows, cols, real, weight = _coeff_index(H.shape[-1])
    h = H[..., rows, cols]
    return np.where(real, h.real, -h.imag) * weight


@functools.cache
def _coeff_index(antennas: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where `_coeffs` reads each upper-triangle entry (i, j) of emb(H) in H: (rows, cols,
    real, weight), each (nu,): ``emb(H)[i, j]`` is ``Re H[rows, cols]`` where ``real``, else
    ``-Im H[rows, cols]`` (the block above the diagonal), weighted 1/2 on the diagonal."""
    M = antennas
    iu, ju = _triu(M)
    rows, cols = np.where(iu >= M, iu - M, iu), np.where(ju >= M, ju - M, ju)
    out = (rows, cols, (ju < M) | (iu >= M), np.where(iu == ju, 0.5, 1.0))
    for a in out:
        a.flags.writeable = False
    return out


def _outer(v: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...j->...ij", v, v.conj())


class SdrProblem:
    """The SCA subproblem of (P3) for all N slots, built once per shape.

    Variables per slot are the upper triangles of the real embeddings (2M x 2M, symmetric
    PSD) of ``B[n] / P_max`` and ``A_s[n] / P_max``. Parameters, one row per slot, are the
    linear functionals of ``Hu = P h_u h_u^H`` (noise-normalized channels),
    ``Pt_k = P Phi_tk Phi_tk^H / (Gamma_t,k d_tk^2)`` for every target k (13c), and, for every
    eavesdropper row r (`nlp_isac.model.nodes.EavesdropperRows`: a known eavesdropper, or a
    sampled distance of an error disk), ``He_r = P h_r h_r^H`` and
    ``Pe_r = P Phi_r Phi_r^H / (Gamma_e d_r^2)`` (13d).

    Objective, in nats, the minorizer (15) with the Taylor coefficients (16)-(19):

    * one eavesdropper row (the paper's problem): (15) without its constant terms;
    * R > 1 rows (several eavesdroppers, or disks): the worst eavesdropper by an epigraph,
      ``sum_n log(1 + Hu.(B+A)) - Lambda_u.A - t_n`` with, for every row r,
      ``t_n >= kappa_r + Lambda_e,r.(B+A) - log(1 + He_r.A)`` (the linearized upper bound of
      R_e,r: log of the concave numerator replaced by its tangent), so t_n bounds the largest
      linearized R_e,r.
    """

    def __init__(self, slots: int, antennas: int, caps: bool, targets: int = 1,
                 rows: int = 1) -> None:
        N, M, T, R = slots, antennas, targets, rows
        K = 2 * M
        self.shape = (N, M, caps, T, R)
        nu = K * (K + 1) // 2
        par = functools.partial(cp.Parameter, (N, nu))
        self.cu = par()
        self.ct = [par() for _ in range(T)]
        self.ce = [par() for _ in range(R)]
        self.cq = [par() for _ in range(R)] if caps else []
        # upper triangles of the embeddings of B[n]/P and A_s[n]/P, one row per slot
        self.xb = cp.Variable((N, nu))
        self.xa = cp.Variable((N, nu))
        self._T = _unvec_matrix(M)
        if R == 1:
            self.lb, self.la = par(), par()
        else:
            self.lu = par()
            self.le = [par() for _ in range(R)]
            self.kappa = [cp.Parameter(N) for _ in range(R)]
            self.t = cp.Variable(N)
        #: relative tightening of (13c)-(13e); solver-dependent
        #: (`nlp_isac.backends.conic.SOLVER_DEFAULTS`)
        self.margin = cp.Parameter(nonneg=True, value=FEAS_MARGIN)
        #: the problem per conic solver, on the same variables and parameters: cvxpy keeps
        #: the compilation of the last solver only, so one problem that alternated between
        #: Clarabel and its SCS fallback was compiled again at every switch (about 11 s at
        #: N = 192, two switches per SCA iteration where Clarabel kept failing)
        self._by_solver: dict[str, cp.Problem] = {}
        #: Clarabel on each slot's program (`solve`); set by the step from its options
        self.per_slot = False

    @functools.cached_property
    def problem(self) -> cp.Problem:
        """The subproblem as one cvxpy problem over the N slots (DPP), built on first use:
        Clarabel solves the slots from the parameters without it (`solve`)."""
        N, M, _, _, R = self.shape
        K = 2 * M
        iu, ju = _triu(M)
        diag = np.flatnonzero(iu == ju)

        def psd(x: cp.Expression) -> cp.Constraint:
            return cp.reshape(self._T @ x, (K, K), order="C") >> 0

        def lin(c: cp.Parameter, v: cp.Expression) -> cp.Expression:
            return cp.sum(cp.multiply(c, v), axis=1)

        ve = self.xb + self.xa
        if R == 1:
            objective = cp.sum(cp.log(lin(self.cu, ve) + 1.0)
                               + cp.log(lin(self.ce[0], self.xa) + 1.0)
                               - lin(self.lb, self.xb) - lin(self.la, self.xa))
        else:
            objective = cp.sum(cp.log(lin(self.cu, ve) + 1.0) - lin(self.lu, self.xa) - self.t)
        cons = [psd(self.xb[n]) for n in range(N)] + [psd(self.xa[n]) for n in range(N)]
        cons += [lin(ct, ve) >= 1.0 + self.margin for ct in self.ct]
        cons.append(0.5 * cp.sum(ve[:, diag], axis=1) <= 1.0 - self.margin)
        cons += [lin(cq, ve) <= 1.0 - self.margin for cq in self.cq]
        if R > 1:
            cons += [cp.log(lin(ce, self.xa) + 1.0) >= kap + lin(le, ve) - self.t
                     for ce, le, kap in zip(self.ce, self.le, self.kappa, strict=True)]
        problem = cp.Problem(cp.Maximize(objective), cons)
        if not problem.is_dpp():  # pragma: no cover - guarded by a test
            raise RuntimeError("beamforming subproblem is not DPP")
        return problem

    def _problem(self, solver: str) -> cp.Problem:
        """The problem compiled for ``solver`` (`problem` itself for the first solver)."""
        if solver not in self._by_solver:
            self._by_solver[solver] = self.problem if not self._by_solver else cp.Problem(
                self.problem.objective, self.problem.constraints)
        return self._by_solver[solver]

    def set_geometry(self, sc: Scenario, geo: Nodes, basis: np.ndarray | None = None
                     ) -> None:
        """Load the channel and threshold parameters of one trajectory.

        Parameters
        ----------
        geo : Nodes
            User, targets and eavesdropper rows (`nlp_isac.model.nodes.nodes`).
        basis : (N, M, r) complex, optional
            Orthonormal per-slot basis Q of the subspace the variables live in (see
            `subspace_basis`); the problem's variables are then ``Q^H X Q``. None: the full
            space (r = M).
        """
        P = sc.p_max_w
        N, r, _, T, R = self.shape
        if geo.phi_t.shape[0] != T or geo.h_e.shape[0] != R:
            raise ValueError(f"geometry with {geo.phi_t.shape[0]} targets and "
                             f"{geo.h_e.shape[0]} eavesdropper rows != problem {T}, {R}")

        def red(v: np.ndarray) -> np.ndarray:
            return v if basis is None else np.einsum("nmr,...nm->...nr", basis.conj(), v)

        h_u, phi_t, h_e, phi_e = red(geo.h_u), red(geo.phi_t), red(geo.h_e), red(geo.phi_e)
        if h_u.shape[-1] != r:
            raise ValueError(f"basis dimension {h_u.shape[-1]} != problem size {r}")
        self._Hu = P * _outer(h_u)
        # a row without a distance at a slot (an unused exchange row) drops out: zero
        # coefficients, and its epigraph row made slack in `set_point`
        self._active = geo.rows.active
        self._He = [P * _outer(h) * a[:, None, None] for h, a in zip(h_e, self._active,
                                                                     strict=True)]
        conic.set_value(self.cu, _coeffs(self._Hu))
        for c, H in zip(self.ce, self._He, strict=True):
            conic.set_value(c, _coeffs(H))
        # a disk's rows keep DISK_CAP_MARGIN, for the excess between the sampled distances
        _load_thresholds(sc, geo, phi_t, phi_e, self.ct, self.cq, DISK_CAP_MARGIN)

    def _rows(self) -> list[cp.Parameter]:
        """Every parameter with one row per slot, in a fixed order."""
        rows = [self.cu, *self.ct, *self.ce, *self.cq]
        if self.shape[4] == 1:
            return rows + [self.lb, self.la]
        return rows + [self.lu, *self.le, *self.kappa]

    def load_slot(self, joint: SdrProblem, n: int) -> None:
        """Load slot ``n`` of the loaded problem ``joint`` (same shape but N) into this
        one-slot problem: its rows of every parameter, as they are (not the margin)."""
        if self.shape[0] != 1 or self.shape[1:] != joint.shape[1:]:
            raise ValueError(f"slot of a {joint.shape} problem into a {self.shape} one")
        for mine, theirs in zip(self._rows(), joint._rows(), strict=True):
            conic.set_value(mine, theirs.value[n:n + 1])

    @contextlib.contextmanager
    def stand_in(self, slots: np.ndarray, n: int) -> Iterator[None]:
        """Within the block, slot ``n``'s rows stand in for those of ``slots`` (the problem
        separates over the slots: the other slots' solutions are those of the problem as
        loaded); the rows are restored after it."""
        saved = [p.value for p in self._rows()]
        for p, v in zip(self._rows(), saved, strict=True):
            w = v.copy()
            w[slots] = v[n]
            conic.set_value(p, w)
        try:
            yield
        finally:
            for p, v in zip(self._rows(), saved, strict=True):
                conic.set_value(p, v)

    def set_point(self, B: np.ndarray, A: np.ndarray) -> None:
        """Load the Taylor coefficients (17), (19) at the scaled point (B, A) / P_max (in the
        problem's coordinates: ``Q^H X Q / P`` with a basis)."""
        qu = np.real(np.einsum("nij,nji->n", self._Hu, A)) + 1.0
        qe = [np.real(np.einsum("nij,nji->n", H, B + A)) + 1.0 for H in self._He]
        lu = _coeffs(self._Hu / qu[:, None, None])
        le = [_coeffs(H / q[:, None, None]) for H, q in zip(self._He, qe, strict=True)]
        if self.shape[4] == 1:
            conic.set_value(self.lb, le[0])
            conic.set_value(self.la, lu + le[0])
            return
        conic.set_value(self.lu, lu)
        for p, v in zip(self.le, le, strict=True):
            conic.set_value(p, v)
        for p, q, a in zip(self.kappa, qe, self._active, strict=True):
            conic.set_value(p, np.where(a, np.log(q) - 1.0 + 1.0 / q, -1.0))  # t >= -1: slack

    def conic_data(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[tuple[str, int]]]:
        """The loaded subproblem of each slot as a conic program (q (N, n), A (N, m, n),
        b (N, m), cones) of `nlp_isac.backends.conic.clarabel_batch`, the same program as
        `problem`'s slot.

        x per slot: the two triangles in Clarabel's order (`_svec`), then two epigraph
        variables of the logs (one eavesdropper row: tau_u, tau_e; several: tau_u, t).
        Rows: the floors (13c), the power (13e), the caps (13d) (non-negative); one
        exponential cone per log; the two PSD blocks.
        """
        N, M, _, _, R = self.shape
        K = 2 * M
        order, scale, diag = _svec(M)
        nu = len(order)
        n = 2 * nu + 2
        margin = float(self.margin.value)

        def cl(p: cp.Parameter) -> np.ndarray:       # coefficients of the svec triangle
            return np.asarray(p.value, dtype=float)[:, order] / scale

        rows: list[np.ndarray] = []
        rhs: list[float | np.ndarray] = []

        def row(ve: np.ndarray | float = 0.0, va: np.ndarray | float = 0.0,
                aux: tuple[float, float] = (0.0, 0.0), b: float | np.ndarray = 0.0) -> None:
            a = np.zeros((N, n))
            a[:, :nu] = ve
            a[:, nu:2 * nu] = np.asarray(ve) + np.asarray(va)
            a[:, 2 * nu:] = aux
            rows.append(a)
            rhs.append(b)

        for ct in self.ct:                                   # ct.(B+A) >= 1 + margin
            row(ve=-cl(ct), b=-(1.0 + margin))
        row(ve=0.5 * diag, b=1.0 - margin)                   # tr(B+A)/P <= 1 - margin
        for cq in self.cq:                                   # cq.(B+A) <= 1 - margin
            row(ve=cl(cq), b=1.0 - margin)
        n_lin = len(rows)
        cu = cl(self.cu)
        # (tau_u, 1, 1 + cu.(B+A)) in K_exp: tau_u <= log(1 + cu.(B+A))
        row(aux=(-1.0, 0.0)), row(b=1.0), row(ve=-cu, b=1.0)
        q = np.zeros((N, n))
        q[:, 2 * nu] = -1.0
        if R == 1:   # (tau_e, 1, 1 + ce.A) in K_exp
            row(aux=(0.0, -1.0)), row(b=1.0), row(va=-cl(self.ce[0]), b=1.0)
            q[:, :nu], q[:, nu:2 * nu], q[:, 2 * nu + 1] = cl(self.lb), cl(self.la), -1.0
        else:        # (kappa_r + le_r.(B+A) - t, 1, 1 + ce_r.A) in K_exp, every row r
            for ce, le, kap in zip(self.ce, self.le, self.kappa, strict=True):
                row(ve=-cl(le), aux=(0.0, 1.0), b=np.asarray(kap.value, dtype=float))
                row(b=1.0), row(va=-cl(ce), b=1.0)
            q[:, nu:2 * nu], q[:, 2 * nu + 1] = cl(self.lu), 1.0
        n_exp = (len(rows) - n_lin) // 3
        psd = np.zeros((N, 2 * nu, n))
        psd[:, np.arange(2 * nu), np.arange(2 * nu)] = -1.0
        A = np.concatenate([np.stack(rows, axis=1), psd], axis=1)
        b = np.concatenate([np.stack([np.broadcast_to(v, (N,)) for v in rhs], axis=1),
                            np.zeros((N, 2 * nu))], axis=1)
        cones = [("nonneg", n_lin)] + [("exp", 1)] * n_exp + [("psd", K)] * 2
        return q, A, b, cones

    def triangles(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(xb, xa) (N, nu), the upper triangles in `problem`'s order, of the conic
        programs' solutions x (N, n) (`conic_data`)."""
        order, scale, _ = _svec(self.shape[1])
        nu = len(order)
        xb = np.empty((x.shape[0], nu))
        xa = np.empty((x.shape[0], nu))
        xb[:, order] = x[:, :nu] / scale
        xa[:, order] = x[:, nu:2 * nu] / scale
        return xb, xa

    def solve(self, solver: str, solver_options: dict[str, Any]
              ) -> tuple[Status, np.ndarray | None, np.ndarray | None, float]:
        """Solve; return (status, B / P, A / P, solver seconds).

        With `per_slot`, Clarabel solves each slot on its own, from the parameters
        (`conic_data`; the problem separates over the slots, and one N-slot cvxpy problem
        took 20 s to compile and 1.2 s a solve at N = 192 against about 2 ms a slot); the
        status is the worst slot's (a failed slot fails the whole solve, as one N-slot
        problem would): INFEASIBLE, else SOLVER_ERROR (the step then solves the slots on
        their own, down `nlp_isac.backends.conic.attempts`), else the first failed slot's.
        Otherwise, and for SCS, the N-slot cvxpy `problem` is solved.
        """
        if solver == "clarabel" and self.per_slot:
            q, A, b, cones = self.conic_data()
            statuses, x, t = conic.clarabel_batch(q, A, b, cones, solver_options)
            failed = [st for st in statuses if st not in (Status.CONVERGED, Status.ACCEPTABLE)]
            if failed:
                worst = next((w for w in (Status.INFEASIBLE, Status.SOLVER_ERROR)
                              if w in failed), failed[0])
                return worst, None, None, t
            status = Status.CONVERGED if all(st is Status.CONVERGED for st in statuses) \
                else Status.ACCEPTABLE
            xb, xa = self.triangles(x)
        else:
            out = conic.solve(self._problem(solver), solver, solver_options)
            status, t = out.status, out.solve_time_s
            if not out.solved:
                return status, None, None, t
            xb, xa = self.xb.value, self.xa.value
        N, M = self.shape[:2]
        K = 2 * M
        YB = (xb @ self._T.T).reshape(N, K, K)
        YA = (xa @ self._T.T).reshape(N, K, K)
        B = project_psd(from_embedding(YB, M))
        A = project_psd(from_embedding(YA, M))
        return status, B, A, t


def _load_thresholds(sc: Scenario, geo: Nodes, phi_t: np.ndarray, phi_e: np.ndarray,
                     ct: list[cp.Parameter], cq: list[cp.Parameter], disk_margin: float
                     ) -> None:
    """Set the floor (13c) and cap (13d) functionals ``P Phi Phi^H / threshold`` of the
    (reduced) steering vectors; an inactive eavesdropper row gets zero, a disk's rows the
    relative tightening ``disk_margin``."""
    P = sc.p_max_w
    wt = P / geo.floor_w                                               # (T, n)
    for c, row in zip(ct, _coeffs(wt[..., None, None] * _outer(phi_t)), strict=True):
        conic.set_value(c, row)
    if not cq:
        return
    disk = sc.error_m[geo.rows.owner] > 0.0
    cap = geo.cap_w * np.where(disk, 1.0 - disk_margin, 1.0)[:, None]
    we = P / cap * geo.rows.active                                     # (R, n)
    for c, row in zip(cq, _coeffs(we[..., None, None] * _outer(phi_e)), strict=True):
        conic.set_value(c, row)


class FloorProblem:
    """The most robust design of one slot: ``max t`` s.t. every target gain is at least t
    times its floor (13c), every cap (13d) at the eavesdropper rows and the power (13e), over
    the transmit covariance ``E / P_max`` (real embedding, PSD). Strictly feasible (E = 0
    meets every cap), so an interior point method solves it accurately even where (P3) barely
    has a feasible point; `optimize_beamforming` falls back on it for such slots.
    """

    def __init__(self, antennas: int, targets: int, rows: int) -> None:
        M, K = antennas, 2 * antennas
        nu = K * (K + 1) // 2
        self.shape = (M, targets, rows)
        par = functools.partial(cp.Parameter, (1, nu))
        self.ct = [par() for _ in range(targets)]
        self.cq = [par() for _ in range(rows)]
        self.xe = cp.Variable((1, nu))
        self.t = cp.Variable()
        self._T = _unvec_matrix(M)
        iu, ju = _triu(M)
        diag = np.flatnonzero(iu == ju)
        self.margin = cp.Parameter(nonneg=True, value=FEAS_MARGIN)

        def lin(c: cp.Parameter) -> cp.Expression:
            return cp.sum(cp.multiply(c, self.xe))

        cons = [cp.reshape(self._T @ self.xe[0], (K, K), order="C") >> 0,
                0.5 * cp.sum(self.xe[0, diag]) <= 1.0 - self.margin]
        cons += [lin(c) >= self.t for c in self.ct]
        cons += [lin(c) <= 1.0 - self.margin for c in self.cq]
        self.problem = cp.Problem(cp.Maximize(self.t), cons)
        if not self.problem.is_dpp():  # pragma: no cover - guarded by a test
            raise RuntimeError("floor subproblem is not DPP")

    def solve(self, sc: Scenario, geo: Nodes, basis: np.ndarray | None, solver: str,
              solver_options: dict[str, Any]) -> tuple[float, np.ndarray | None]:
        """Solve at the one-slot geometry ``geo``: (t, E (1, M, M) watts) or (nan, None)."""
        def red(v: np.ndarray) -> np.ndarray:
            return v if basis is None else np.einsum("nmr,...nm->...nr", basis.conj(), v)

        _load_thresholds(sc, geo, red(geo.phi_t), red(geo.phi_e), self.ct, self.cq, 0.0)
        if not conic.solve(self.problem, solver, solver_options).solved:
            return float("nan"), None
        M = self.shape[0]
        Y = (self.xe.value @ self._T.T).reshape(1, 2 * M, 2 * M)
        E = project_psd(from_embedding(Y, M)) * sc.p_max_w
        return float(self.t.value), _SdrRun.lift(E, basis)


@functools.lru_cache(maxsize=16)
def floor_problem(dimension: int, targets: int, rows: int) -> FloorProblem:
    """The cached `FloorProblem` of one shape."""
    return FloorProblem(dimension, targets, rows)


@functools.lru_cache(maxsize=16)
def sdr_problem(slots: int, dimension: int, caps: bool, targets: int = 1,
                rows: int = 1) -> SdrProblem:
    """The cached `SdrProblem` of one shape (built once per process).

    ``dimension`` is the size of the matrix variables: M for the full problem, or the
    dimension r of the subspace of `subspace_basis`; ``targets`` T and eavesdropper ``rows``
    R (`nlp_isac.model.nodes.EavesdropperRows`).
    """
    return SdrProblem(slots, dimension, caps, targets, rows)


def subspace_basis(geo: Nodes) -> np.ndarray | None:
    """Orthonormal basis of the span of every steering vector of (P3) per slot, or None.

    The vectors are the user's, every target's and every eavesdropper row's (1 + T + R).
    Every quantity of the sampled (P3) is a functional ``tr(H X)`` with H built from them,
    plus the trace. Compressing ``X -> Q Q^H X Q Q^H`` keeps every functional and does not
    raise the trace, so an optimal (B, A_s) of (P3), and of each SCA subproblem, lies in this
    subspace: solving over ``Z = Q^H X Q`` (r x r, r = 1 + T + R) is exact, and the SDP no
    longer grows with M. Returns None when M <= r (no reduction); else (N, M, r).
    """
    vectors = geo.phi                                   # (K, N, M): every row
    M = vectors.shape[2]
    if M <= vectors.shape[0]:
        return None
    # span(Phi) is contained in span(Q), always (nlp_isac.model.subspace: one place for the basis)
    return subspace.orthonormal_basis(np.moveaxis(vectors, 0, 2))


# --------------------------------------------------------------------------- the step
def scale_into_caps(sc: Scenario, geo: Nodes, b: np.ndarray, A: np.ndarray, *,
                    caps: bool) -> tuple[np.ndarray, np.ndarray]:
    """Scale a slot's design down where the power (13e) or a cap (13d) is exceeded: by solver
    round-off (e.g. from clipping tiny negative eigenvalues) or, on an error disk, between
    the sampled distances (rigorous bound of `nlp_isac.model.uncertainty.worst_case`).

    Scaling by ``s <= 1`` multiplies every gain by s, so it leaves the beam directions and
    the SINRs' structure alone and only eats into the target margin, which the solver's
    constraint tightening provides (on a disk the exchange of `optimize_beamforming` keeps
    the excess small).
    """
    s = np.minimum(1.0, sc.p_max_w / np.maximum(secrecy.power_w(b, A), 1e-300))
    if caps:
        exact = sc.error_m[geo.rows.owner] == 0.0
        for r in np.flatnonzero(exact):
            zeta = secrecy.beampattern(geo.phi_e[r], b, A)
            s = np.minimum(s, geo.cap_w[r] / np.maximum(zeta, 1e-300))
        if sc.uncertain:
            wc = uncertainty.worst_case(sc, geo.rho, b, A)
            bound = wc.cap_bound[sc.error_m > 0.0]
            # the true ratio zeta / cap is at most 1 - bound, and scales with s
            s = np.minimum(s, np.min((1.0 - 1e-9) / np.maximum(1.0 - bound, 1e-300), axis=0))
    if np.all(s >= 1.0):
        return b, A
    if isinstance(A, CovarianceFactor):
        return b * np.sqrt(s)[:, None], A.scaled(s)
    return b * np.sqrt(s)[:, None], A * s[:, None, None]


def slot_feasible(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray, *,
                  caps: bool, rtol: float = 1e-6) -> np.ndarray:
    """Per slot, whether (b, A_s) satisfies (13c)-(13e) at trajectory rho to relative
    ``rtol`` (every target, every eavesdropper over its whole disk:
    `nlp_isac.model.secrecy.margins`), (N,) bool."""
    return _feasible_slots(secrecy.margins(sc, rho, b, A), caps=caps, rtol=rtol)


def _feasible_slots(mg: secrecy.Margins, *, caps: bool, rtol: float) -> np.ndarray:
    """`slot_feasible` from the design's margins, (N,) bool."""
    ok = np.all(mg.target >= -rtol, axis=0) & (mg.power >= -rtol)
    if caps:
        ok &= np.all(mg.eavesdropper >= -rtol, axis=0)
    return ok


def is_feasible(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray, *,
                caps: bool, rtol: float = 1e-6) -> bool:
    """Whether (b, A_s) satisfies (13c)-(13e) at trajectory rho, to relative ``rtol``."""
    return bool(np.all(slot_feasible(sc, rho, b, A, caps=caps,
                                     rtol=rtol)))


def robust_slots(sc: Scenario, geo: Nodes, slots: np.ndarray, filled: np.ndarray, *,
                 caps: bool, use_subspace: bool, solver: str,
                 solver_options: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Designs of the `FloorProblem` (the most target slack) at ``slots``, with the exchange
    on the disks, rank-one recovered and scaled into the caps.

    Returns
    -------
    b (S, M), A_s (S, M, M), ok (S,) bool: whether each meets (13c)-(13e).
    """
    M = sc.antennas
    out_b = np.zeros((len(slots), M), complex)
    out_A = np.zeros((len(slots), M, M), complex)
    ok = np.zeros(len(slots), bool)
    for i, n in enumerate(slots):
        g = geo.slots(slice(n, n + 1))
        used = filled[:, n:n + 1]
        for _ in range(MAX_EXCHANGE_ROUNDS + 1):
            Q = subspace_basis(g) if use_subspace else None
            T, R = g.phi_t.shape[0], g.h_e.shape[0] if caps else 0
            _, E = floor_problem(M if Q is None else Q.shape[2], T, R).solve(
                sc, g, Q, solver, solver_options)
            if E is None:
                break
            b, A = rank_one_recovery(E, np.zeros_like(E), g.h_u, Q)
            if not sc.uncertain:
                break
            rows, used, _ = exchange(sc, g, b, A, used, caps=caps,
                                     min_gap=0.0)
            if rows is None:
                break
            g = g.with_rows(sc, rows)
        if E is None:
            continue
        b, A = scale_into_caps(sc, g, b, A, caps=caps)
        out_b[i], out_A[i] = b[0], A[0]
        ok[i] = slot_feasible(sc, g.rho, b, A, caps=caps)[0]
    return out_b, out_A, ok


def exchange(sc: Scenario, geo: Nodes, b: np.ndarray, A: np.ndarray, filled: np.ndarray,
             *, caps: bool, min_gap: float = EXCHANGE_MIN_GAP
             ) -> tuple[EavesdropperRows | None, np.ndarray, np.ndarray]:
    """One round of the exchange on the error disks: where the design (b, A_s) violates a cap
    between the sampled distances (rigorous bound < 0), or an eavesdropper's worst rate over
    its disk exceeds the largest at its rows by `RATE_EXCHANGE_TOL`, the worst distance found
    by `nlp_isac.model.uncertainty.worst_case` replaces the eavesdropper's oldest exchange row at
    that slot.

    Parameters
    ----------
    filled : (J, N) int
        Exchange rows used so far per eavesdropper and slot (updated copy returned).

    Returns
    -------
    rows : EavesdropperRows or None
        The new rows; None when nothing was added (the design passes the rigorous cap check
        and its worst rates are at the rows, or no new distance is left to add).
    filled : (J, N) int
    changed : (N,) bool
        The slots that got a new distance.
    """
    rows = geo.rows
    wc = uncertainty.worst_case(sc, geo.rho, b, A)
    r_rows = np.stack([secrecy.rate(secrecy.sinr(h, b, A)) for h in geo.h_e])  # (R, N)
    r_rows = np.where(rows.active, r_rows, -np.inf)
    d, active = rows.d.copy(), rows.active.copy()
    filled = filled.copy()
    changed = np.zeros(d.shape[1], dtype=bool)
    D = sc.altitude_m
    d_min, d_max = uncertainty.distance_interval(sc, geo.rho)
    for j in np.flatnonzero(sc.error_m > 0.0):
        width = D / d_min[j] - D / d_max[j]
        mine = rows.owner == j
        slots_extra = np.flatnonzero(mine & ~rows.fixed)
        if len(slots_extra) == 0:
            continue
        worst_row = np.max(r_rows[mine], axis=0)
        wants = [(wc.rate_e[j] > worst_row + RATE_EXCHANGE_TOL, wc.d_rate[j])]
        if caps:
            wants.insert(0, (wc.cap_bound[j] < 0.0, wc.d_cap[j]))
        for need, dist in wants:
            for n in np.flatnonzero(need):
                have = D / d[mine & active[:, n], n]
                if np.min(np.abs(have - D / dist[n])) <= max(min_gap * width[n],
                                                             1e-12 * have[0]):
                    continue  # next to a row: DISK_CAP_MARGIN covers it
                k = slots_extra[filled[j, n] % len(slots_extra)]
                d[k, n] = dist[n]
                active[k, n] = True
                filled[j, n] += 1
                changed[n] = True
    if not np.any(changed):
        return None, filled, changed
    return EavesdropperRows(rows.owner, d, rows.fixed, active), filled, changed


def optimize_beamforming(sc: Scenario, rho: np.ndarray, *,
                         spec: SchemeSpec = SCHEMES["proposed"],
                         init: tuple[np.ndarray, np.ndarray] | None = None,
                         options: BeamformingOptions | None = None) -> BeamformingResult:
    """Solve (P2) at a fixed trajectory by SDR + SCA, eqs. (15)-(19), then Lemma 1.

    Every target's floor (13c), every eavesdropper's cap (13d) and its rate term enter each
    SCA subproblem. An eavesdropper with an error disk enters at `SDR_DISK_SAMPLES` distances of
    its interval plus `EXCHANGE_ROWS` exchange rows: after each subproblem the worst
    distances of the recovered design (`exchange`) are added and the subproblem is solved
    again, up to `MAX_EXCHANGE_ROUNDS` times, so that the rigorous cap check passes; what is
    left between the samples is removed by `scale_into_caps`. The objective is always the
    true worst case (`nlp_isac.model.secrecy.average_secrecy_rate`).

    Parameters
    ----------
    sc : Scenario
    rho : (N, 2) float
        Fixed trajectory, metres.
    spec : SchemeSpec
        The scheme (``spec.sensing_security``: keep the eavesdropper beampattern caps (13d)).
    init : (b (N, M), A_s (N, M, M)), optional
        Starting point. When it is missing or infeasible at ``rho``, a feasibility step
        (the SCA subproblem linearized at zero; its solution is feasible for (P3)) provides
        the first feasible point.
    options : BeamformingOptions, optional
        The step's options (default: `BeamformingOptions()`).

    Returns
    -------
    BeamformingResult
        The best verified iterate (never worse than a feasible ``init``).
    """
    opts = options if options is not None else BeamformingOptions()
    t0 = time.perf_counter()
    run = _SdrRun(sc, rho, spec.sensing_security, opts)
    # ---- start: a feasible init, else the feasibility step (linearized at zero)
    best = run.start(init)
    history = [best[0]] if best is not None else []
    b_l, A_l = (best[1], best[2]) if best is not None else run.zeros()
    f_prev = best[0] if best is not None else -np.inf
    iterations = 0
    status = Status.CONVERGED
    message = ""
    # ---- the SCA loop
    for _ in range(int(opts.max_iterations)):
        st, Bw, Aw = run.subproblem(b_l, A_l)
        iterations += 1
        if Bw is None:
            status, message = run.failed_subproblem(st, best)
            break
        b, A = run.recover(Bw, Aw, best)
        f, ok = run.evaluate(b, A)
        history.append(f)
        if ok and (best is None or f > best[0]):
            best = (f, b, A)
        if not ok:  # solver inaccuracy: keep the best verified point and stop
            status, message = run.failed_recheck(b, A, best)
            break
        b_l, A_l = b, A
        if abs(f - f_prev) <= float(opts.tolerance) * max(1.0, abs(f)):
            status = Status.CONVERGED
            break
        f_prev = f
    else:
        status = Status.ITERATION_LIMIT
    # ---- stats
    return run.result(best, status, message, iterations, history, time.perf_counter() - t0)


class _SdrRun:
    """One beamforming step's state: the geometry (re-sampled by the exchange on the disks),
    the cached cvxpy problem of its shape, the solver settings, the slots that stalled the
    N-slot problem and the counts that the step's message reports."""

    def __init__(self, sc: Scenario, rho: np.ndarray, caps: bool,
                 opts: BeamformingOptions) -> None:
        solver = str(opts.solver).lower()
        if solver not in conic.SOLVERS:
            raise ValueError(f"sdp solver must be one of {sorted(conic.SOLVERS)}, "
                             f"got {solver!r}")
        self.sc, self.caps, self.opts, self.solver = (sc, caps, opts, solver)
        self.N, self.M, self.P = sc.slots, sc.antennas, sc.p_max_w
        self.rho = np.asarray(rho, dtype=float)
        self.geo = nodes.nodes(sc, self.rho, SDR_DISK_SAMPLES, EXCHANGE_ROWS)
        T, R = self.geo.phi_t.shape[0], self.geo.h_e.shape[0]
        self.use_subspace = bool(opts.subspace)
        self.Q = subspace_basis(self.geo) if self.use_subspace else None
        # above LARGE_M antennas the subproblems' solutions stay coordinates in the basis
        # `Qw` until their recovery (`recovered`): no M x M lift, compression or eigh; without
        # error disks the recovered designs stay factors A_s = V V^H (V = Q L, N x M x r)
        # through the checks and the next linearization, formed M x M once, in `result`
        self.coords = self.Q is not None and self.M > LARGE_M
        self.factored = self.coords and not sc.uncertain
        self.Qw = self.Q
        # (P3) separates over the slots. The paper's shape is one problem over all N slots;
        # with several eavesdropper rows one problem per slot (cvxpy's compilation grows about
        # as (N R)^2: 54 s at N = 24, R = 11 against 0.1 s for one slot)
        self.block = self.N if R == 1 else 1
        self.prob = sdr_problem(self.block, self.M if self.Q is None else self.Q.shape[2],
                                caps, T, R)
        defaults = conic.SOLVER_DEFAULTS[solver]
        self.margin = float(opts.margin if opts.margin is not None else defaults["margin"])
        self.prob.margin.value = self.margin
        self.split = 0  # N-slot subproblems that failed and were solved slot by slot
        # the slots that stalled the N-slot subproblem (at its latest slot-by-slot solve),
        # and the slots retried on their own, by the attempt that solved them
        self.hard = np.zeros(self.N, dtype=bool)
        self.retried: collections.Counter[str] = collections.Counter()
        self.exchanges = 0
        self.kept = 0
        self.filled = np.zeros((sc.n_eavesdroppers, self.N), dtype=int)
        self.solver_options = {**defaults["solver_options"], **dict(opts.solver_options)}
        self.attempts = conic.attempts(solver, self.solver_options, self.margin)
        self.solver_time = 0.0

    # ---- points and their evaluation
    def zeros(self) -> tuple[np.ndarray, np.ndarray | CovarianceFactor]:
        if self.factored:
            return np.zeros((self.N, self.M), complex), CovarianceFactor(
                np.zeros((self.N, self.M, 1), complex))
        return (np.zeros((self.N, self.M), complex),
                np.zeros((self.N, self.M, self.M), complex))

    def evaluate(self, b: np.ndarray, A: np.ndarray) -> tuple[float, bool]:
        """True objective and feasibility of (b, A_s) at the trajectory (those of
        `secrecy.average_secrecy_rate` and `is_feasible`, from one evaluation)."""
        v = secrecy.evaluate(self.sc, self.rho, beams(b), A)
        f = secrecy.objective_value(self.sc, secrecy.secrecy_of(v.rate_u, v.rate_e))
        mg = secrecy.margins_of(self.sc, self.rho, v)
        return f, bool(np.all(_feasible_slots(mg, caps=self.caps, rtol=1e-6)))

    def start(self, init: tuple[np.ndarray, np.ndarray] | None
              ) -> tuple[float, np.ndarray, np.ndarray] | None:
        """(objective, b, A_s) of ``init`` when it is feasible, else None."""
        if init is None:
            return None
        b0 = single_beam(np.asarray(init[0], dtype=complex))   # a Result's (N, 1, M) too
        A0 = np.asarray(init[1], dtype=complex)
        f0, ok0 = self.evaluate(b0, A0)
        return (f0, b0, A0) if ok0 else None

    @staticmethod
    def lift(Z: np.ndarray, basis: np.ndarray | None) -> np.ndarray:
        """``Q Z Q^H``: above LARGE_M antennas by BLAS products (the three-operand einsum
        loops over every (m, r, s, k), 0.2 s a call at M = 1024), below by the einsum the
        stored results were made with."""
        if basis is None:
            return Z
        if basis.shape[1] > LARGE_M:
            return subspace.lifted(basis, Z)
        return np.einsum("nmr,nrs,nks->nmk", basis, Z, basis.conj())

    def point(self, b: np.ndarray, A: np.ndarray, basis: np.ndarray | None
              ) -> tuple[np.ndarray, np.ndarray]:
        """(B, A_s) / P in the problem's coordinates: projected on span(Q) (exact for every
        SCA iterate, which lies in it; a warm start from elsewhere is projected). Above
        LARGE_M antennas ``c = Q^H b``, ``c c^H`` and ``Q^H A Q`` (BLAS, no M x M b b^H)."""
        P = self.P
        if basis is not None and basis.shape[1] > LARGE_M:
            c = np.einsum("nmr,nm->nr", basis.conj(), b)
            if isinstance(A, CovarianceFactor):     # Q^H V V^H Q
                W = np.conj(np.swapaxes(basis, -1, -2)) @ A.V
                return (np.einsum("ni,nj->nij", c, c.conj()) / P,
                        W @ np.conj(np.swapaxes(W, -1, -2)) / P)
            return (np.einsum("ni,nj->nij", c, c.conj()) / P,
                    subspace.compressed(basis, A) / P)
        B = np.einsum("ni,nj->nij", b, b.conj())
        if basis is None:
            return B / P, A / P
        return (np.einsum("nmr,nmk,nks->nrs", basis.conj(), B, basis) / P,
                np.einsum("nmr,nmk,nks->nrs", basis.conj(), A, basis) / P)

    # ---- solving one subproblem
    def solve_once(self, joint: bool) -> tuple[Status, np.ndarray | None, np.ndarray | None]:
        """The loaded subproblem; a failed N-slot one (``joint``) slot by slot."""
        prob, N, hard = self.prob, self.N, self.hard
        prob.per_slot = bool(self.opts.per_slot)    # the cached problem serves every step
        if not (joint and self.opts.fallback):
            st, Bs, As, ts = prob.solve(self.solver, self.solver_options)
            self.solver_time += ts
            return st, Bs, As
        known = np.flatnonzero(hard)
        if 0 < len(known) < N:
            # slots that stalled the N-slot problem at an earlier SCA iteration of this step
            # (its geometry is the same): on their own, while a healthy slot stands in for
            # them in the N-slot problem
            own = self.solve_by_slot(known)
            with prob.stand_in(known, int(np.flatnonzero(~hard)[0])):
                st, Bs, As, ts = prob.solve(self.solver, self.solver_options)
            self.solver_time += ts
            if Bs is not None:
                Bs[known], As[known] = own[1], own[2]
                return st, Bs, As
        else:
            st, Bs, As, ts = prob.solve(self.solver, self.solver_options)
            self.solver_time += ts
            if st is not Status.SOLVER_ERROR:
                return st, Bs, As
        # e.g. Clarabel's "insufficient progress": one nearly degenerate slot stalls the whole
        # N-slot problem (where the UAV is about as far from a target as from an eavesdropper,
        # the floor (13c) and the cap (13d) are nearly the same functional). (P3) separates
        # over the slots: each slot on its own, and only a slot that fails again goes down
        # `nlp_isac.backends.conic.attempts` (SCS on the whole problem took 8 s a time)
        self.split += 1
        st, Bs, As = self.solve_by_slot(np.arange(N))
        return (st, None, None) if np.all(np.isnan(Bs[:, 0, 0])) else (Status.CONVERGED, Bs, As)

    def solve_by_slot(self, slots: np.ndarray) -> tuple[Status, np.ndarray, np.ndarray]:
        """``slots`` of the N-slot subproblem loaded in ``prob``, each on its own:
        (status of the last failed attempt, B / P, A / P (len(slots), r, r)), NaN at a slot
        no attempt of `nlp_isac.backends.conic.attempts` solved; `hard` marks the slots
        whose first one failed."""
        prob, attempts = self.prob, self.attempts
        one = prob if self.N == 1 else sdr_problem(1, *prob.shape[1:])
        one.per_slot = bool(self.opts.per_slot)

        def attempt(name: str, options: dict[str, Any], tightening: float
                    ) -> tuple[Status, tuple[np.ndarray, np.ndarray] | None]:
            one.margin.value = tightening
            st_n, B_n, A_n, ts = one.solve(name, options)
            self.solver_time += ts
            return st_n, None if B_n is None else (B_n[0], A_n[0])

        # with one slot, the failed problem was the slot's first attempt
        tried = attempts[1:] if one is prob else attempts
        r = prob.shape[1]
        Bs = np.full((len(slots), r, r), np.nan, complex)
        As = np.full((len(slots), r, r), np.nan, complex)
        st = Status.SOLVER_ERROR
        for i, n in enumerate(slots):
            if one is not prob:
                one.load_slot(prob, n)
            how, failed, out = conic.first_solved(tried, attempt)
            if failed is not None:
                st = failed
            if out is not None:
                Bs[i], As[i] = out
            how = how or "unsolved"
            one.margin.value = self.margin
            self.hard[n] = how != attempts[0][0]
            if self.hard[n]:
                self.retried[how] += 1
        return st, Bs, As

    def solve_slots(self, which: np.ndarray, b_l: np.ndarray, A_l: np.ndarray
                    ) -> tuple[Status, np.ndarray | None, np.ndarray | None]:
        """The subproblems of the slots ``which`` (all of them for one joint problem),
        linearized at (b_l, A_l): (status, B, A_s) in watts, M-dimensional (with `coords`,
        their coordinates in the slots' basis Q), or None."""
        N, P, block, Q = self.N, self.P, self.block, self.Q
        d = Q.shape[2] if self.coords else self.M
        B_out = np.zeros((len(which), d, d), complex)
        A_out = np.zeros((len(which), d, d), complex)
        blocks = [slice(0, N)] if block == N else [slice(n, n + 1) for n in which]
        for i, sl in enumerate(blocks):
            basis = None if Q is None else Q[sl]
            self.prob.set_geometry(self.sc, self.geo if block == N else self.geo.slots(sl),
                                   basis)
            self.prob.set_point(*self.point(b_l[sl], A_l[sl], basis))
            st, Bs, As = self.solve_once(block == N)
            out = slice(0, N) if block == N else slice(i, i + 1)
            if Bs is None:
                if block == N:
                    return st, None, None
                # one slot's subproblem failed: NaN marks it, its last design is kept
                B_out[out] = A_out[out] = np.nan
                continue
            if self.coords:
                B_out[out], A_out[out] = Bs * P, As * P
            else:
                B_out[out], A_out[out] = self.lift(Bs, basis) * P, self.lift(As, basis) * P
        return Status.CONVERGED, B_out, A_out

    def subproblem(self, b_l: np.ndarray, A_l: np.ndarray
                   ) -> tuple[Status, np.ndarray | None, np.ndarray | None]:
        """One SCA subproblem linearized at (b_l, A_l), with the exchange rounds on the error
        disks: (status, B, A_s) in watts (NaN at a slot that failed; with `coords`, their
        coordinates in `Qw`), or None."""
        sc, every = self.sc, np.arange(self.N)
        st, Bw, Aw = self.solve_slots(every, b_l, A_l)
        self.Qw = self.Q
        rounds = 0
        while Bw is not None and sc.uncertain and rounds < MAX_EXCHANGE_ROUNDS:
            b, A = self.recovered(np.nan_to_num(Bw), np.nan_to_num(Aw))
            rows, self.filled, changed = exchange(sc, self.geo, b, A, self.filled,
                                                  caps=self.caps)
            if rows is None:
                break
            self.exchanges += 1  # re-solve the changed slots with the new distances
            rounds += 1
            self.geo = self.geo.with_rows(sc, rows)
            self.Q = subspace_basis(self.geo) if self.use_subspace else None
            which = every if self.block == self.N else np.flatnonzero(changed)
            st, Bn, An = self.solve_slots(which, b_l, A_l)
            if Bn is None:
                Bw = None
                break
            Bw[which], Aw[which] = Bn, An
            if self.coords:   # the re-solved slots' coordinates are in the new basis
                self.Qw = self.Qw.copy()
                self.Qw[which] = self.Q[which]
        return st, Bw, Aw

    def factor_recovered(self, Bw: np.ndarray, Aw: np.ndarray
                         ) -> tuple[np.ndarray, CovarianceFactor]:
        """`recovered` of coordinates in `Qw` (with `factored`), A_s kept as its factor
        ``Q L`` (``Z = L L^H`` by an r x r eigendecomposition of the recovered coordinates,
        negative round-off clipped): the same design, nothing M x M."""
        Q = self.Qw
        c, Z = rank_one_recovery(Bw, Aw, np.einsum("nmr,nm->nr", Q.conj(), self.geo.h_u))
        w, U = np.linalg.eigh(0.5 * (Z + np.conj(np.swapaxes(Z, -1, -2))))
        L = U * np.sqrt(np.maximum(w, 0.0))[:, None, :]
        return np.einsum("nmr,nr->nm", Q, c), CovarianceFactor(Q @ L)

    def recovered(self, Bw: np.ndarray, Aw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lemma 1 of a subproblem's solution (`subproblem`): of its coordinates in `Qw`
        with `coords` (`nlp_isac.steps.rank_one.coordinate_recovery`), else M x M."""
        if self.coords:
            return coordinate_recovery(Bw, Aw, self.geo.h_u, self.Qw)
        return rank_one_recovery(Bw, Aw, self.geo.h_u)

    # ---- from a subproblem's solution to a verified design
    def recover(self, Bw: np.ndarray, Aw: np.ndarray,
                best: tuple[float, np.ndarray, np.ndarray] | None
                ) -> tuple[np.ndarray, np.ndarray]:
        """Lemma 1 and the scaling into the caps; a slot that failed or fails the re-check
        keeps its last verified design (before there is one: the most robust design)."""
        sc, ss = self.sc, self.caps
        failed = np.isnan(Bw[:, 0, 0])
        Bw[failed] = Aw[failed] = 0.0
        recovered = (self.factor_recovered(Bw, Aw) if self.factored
                     else self.recovered(Bw, Aw))
        b, A = scale_into_caps(sc, self.geo, *recovered, caps=ss)
        good = slot_feasible(sc, self.rho, b, A, caps=ss) & ~failed
        if not np.all(good):
            # (P3) separates over the slots: a slot whose solution fails the re-check (solver
            # inaccuracy, e.g. where (13c) with (13d) barely holds) keeps its last verified
            # design, or, before there is one, gets the most robust design of the slot
            bad = np.flatnonzero(~good)
            b, A = b.copy(), _dense(A).copy()   # the rare replacement: M x M
            if best is not None:
                b[bad], A[bad] = best[1][bad], _dense(best[2][bad])
            else:
                rb, rA, rok = robust_slots(sc, self.geo, bad, self.filled,
                                           caps=ss,
                                           use_subspace=self.use_subspace, solver=self.solver,
                                           solver_options=self.solver_options)
                b[bad], A[bad] = rb, rA
            self.kept += len(bad)
        return b, A

    def failed_subproblem(self, st: Status, best: tuple[float, np.ndarray, np.ndarray] | None
                          ) -> tuple[Status, str]:
        """Status and message when a subproblem found no solution."""
        status, message = st, f"SDP subproblem {st.value}"
        if best is None and st in (Status.INFEASIBLE, Status.SOLVER_ERROR):
            # a conic solver may stall instead of certifying infeasibility: explain
            # with the closed-form per-slot test when it finds the culprit slots
            explained = infeasibility_message(self.sc, self.rho, self.caps)
            if explained is not None:
                status, message = Status.INFEASIBLE, explained
        return status, message

    def failed_recheck(self, b: np.ndarray, A: np.ndarray,
                       best: tuple[float, np.ndarray, np.ndarray] | None
                       ) -> tuple[Status, str]:
        """Status and message when a recovered design fails the feasibility re-check."""
        status = Status.SOLVER_ERROR if best is None else Status.ACCEPTABLE
        message = "SDP solution failed the feasibility re-check"
        if best is None:
            bad = np.flatnonzero(~slot_feasible(self.sc, self.rho, b, A,
                                                caps=self.caps)) + 1
            explained = infeasibility_message(self.sc, self.rho, self.caps)
            status, message = ((Status.INFEASIBLE, explained) if explained is not None
                               else (status, f"{message} at slots {bad.tolist()[:8]}"))
        return status, message

    # ---- stats
    def result(self, best: tuple[float, np.ndarray, np.ndarray] | None, status: Status,
               message: str, iterations: int, history: list[float], elapsed: float
               ) -> BeamformingResult:
        """The step's result, its message with the notes of the fallbacks taken."""
        N = self.N
        notes = [message] if message else []
        if self.split:
            notes.append(f"{self.split} {N}-slot subproblem(s) failed and were solved slot "
                         "by slot")
        if self.retried:
            notes.append(f"{self.retried.total()} slot subproblem(s) retried on their own ("
                         + ", ".join(f"{k} {what}" for what, k in sorted(self.retried.items()))
                         + ")")
        if self.exchanges:
            notes.append(f"{self.exchanges} exchange round(s) on the error disks")
        if self.kept:
            notes.append(f"{self.kept} slot solution(s) failed the re-check and were replaced")
        message = "; ".join(notes)
        if best is None:
            zeros = self.zeros()
            f, _ = self.evaluate(*zeros)
            return BeamformingResult(zeros[0], _dense(zeros[1]), f, False,
                                     status if status is not Status.CONVERGED
                                     else Status.FAILED, iterations, history, elapsed,
                                     self.solver_time, message or "no feasible beamforming found")
        return BeamformingResult(best[1], _dense(best[2]), best[0], True, status, iterations,
                                 history, elapsed, self.solver_time, message)


def _dense(A: np.ndarray | CovarianceFactor) -> np.ndarray:
    """A sensing covariance as its (N, M, M) array (a factor formed)."""
    return A.dense() if isinstance(A, CovarianceFactor) else A


def infeasibility_message(sc: Scenario, rho: np.ndarray, caps: bool
                          ) -> str | None:
    """Explain which slots of trajectory rho admit no beam meeting (13c)-(13e).

    None when the closed-form test of `nlp_isac.steps.closed_forms.max_target_gain_w` finds
    every slot feasible (for several nodes or disks it is a necessary condition only).
    """
    geo = nodes.nodes(sc, rho, CLOSED_FORM_DISK_SAMPLES)
    gain = closed_forms.max_target_gain_w(sc, geo, caps=caps)
    need = geo.floor_w
    short = gain < need * (1.0 + FEAS_MARGIN)                     # (T, N)
    bad = np.flatnonzero(np.any(short, axis=0)) + 1
    what = "gamma_t (target floor)" + (" with gamma_e (eavesdropper cap)"
                                       if caps else "")
    if len(bad) == 0:
        return None
    n = bad[0] - 1
    k = int(np.argmin(gain[:, n] / need[:, n]))
    g, r = distinct(float(gain[k, n]), float(need[k, n]), 3)
    which = f" (target {k + 1})" if sc.n_targets > 1 else ""
    return (f"{what} cannot be met at slots {bad.tolist()[:8]} of this trajectory: "
            f"best target gain{which} {g} W < required {r} W")
