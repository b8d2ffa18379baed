"""Beamforming step (P2)/(P3): SDR + SCA in cvxpy and the rank-one recovery of Lemma 1.

With the trajectory fixed, (P3) is solved by semidefinite relaxation (the rank constraint (14a)
dropped) and successive convex approximation: at iterate l the concave-minus-concave
objective is replaced by the minorizer (15) with the Taylor coefficients delta_u, Lambda_u,
delta_e, Lambda_e of (16)-(19). Each convex subproblem is one cvxpy problem over all N slots,
built once per shape with Parameters (it is DPP), solved by Clarabel (default) or SCS.

Scaling: channels are normalized by the noise, powers by ``P_max`` (variables
``B / P_max``, ``A_s / P_max``), beampattern constraints by their thresholds, so every
constraint of the cvxpy problem is O(1).
"""

from __future__ import annotations

import functools
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from nlp_isac import model, subspace
from nlp_isac.errors import distinct
from nlp_isac.options import BeamformingOptions
from nlp_isac.result import Status
from nlp_isac.scenario import Scenario

#: Relative tightening of the beampattern and power constraints inside the solvers, so that a
#: solution accurate to the solver's tolerance passes the verifier at 1e-6.
FEAS_MARGIN = 1e-7

#: Defaults of the step's options (from `nlp_isac.options.BeamformingOptions`).
DEFAULT_OPTIONS: dict[str, Any] = BeamformingOptions().to_dict()

#: Per-solver defaults: the relative tightening of the constraints must exceed the solver's
#: feasibility accuracy so that its solutions pass the verifier (relative 1e-6).
SOLVER_DEFAULTS: dict[str, dict[str, Any]] = {
    # warm_start=False: cvxpy would otherwise update the previous Clarabel solver in place,
    # whose result differs in the last digits from a fresh one, so a design would depend on
    # what the process solved before (and a resumed sweep would not reproduce a fresh one)
    "clarabel": {"margin": FEAS_MARGIN, "solver_options": {"warm_start": False}},
    # no warm start: cvxpy would start SCS from the previous SCA subproblem's solution,
    # which at these tolerances leaves points that fail the feasibility re-check
    "scs": {"margin": 3e-5, "solver_options": {"eps_abs": 3e-6, "eps_rel": 3e-6,
                                                "max_iters": 20000, "warm_start": False}},
}

_SOLVERS = {"clarabel": "CLARABEL", "scs": "SCS"}
_CVXPY_STATUS = {
    cp.OPTIMAL: Status.CONVERGED,
    cp.OPTIMAL_INACCURATE: Status.ACCEPTABLE,
    cp.INFEASIBLE: Status.INFEASIBLE,
    cp.INFEASIBLE_INACCURATE: Status.INFEASIBLE,
    cp.UNBOUNDED: Status.SOLVER_ERROR,
    cp.UNBOUNDED_INACCURATE: Status.SOLVER_ERROR,
    cp.USER_LIMIT: Status.ITERATION_LIMIT,
}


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


# --------------------------------------------------------------------------- Lemma 1
def rank_one_recovery(B: np.ndarray, A: np.ndarray, h_u: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Rank-one recovery of Lemma 1 (eqs. (20)-(22)).

    ``b = B g_u / sqrt(g_u^H B g_u)``, ``A_bar = B + A - b b^H``. The transmit covariance
    ``B + A`` is unchanged, so every beampattern gain, the power and the user's terms are the
    same; ``g_e^H b b^H g_e <= g_e^H B g_e`` (Cauchy-Schwarz, equality when B is rank one), so
    the eavesdropper's rate can only drop. (The paper's appendix states equality for the
    eavesdropper term, which holds only for rank-one B.)

    Parameters
    ----------
    B, A : (N, M, M) complex Hermitian PSD
    h_u : (N, M) complex
        User channel (any positive scaling of g_u).

    Returns
    -------
    b : (N, M) complex
    A_bar : (N, M, M) complex, Hermitian PSD (tiny negative eigenvalues from round-off are
        clipped).
    """
    Bg = np.einsum("nij,nj->ni", B, h_u)
    gBg = np.real(np.einsum("ni,ni->n", h_u.conj(), Bg))
    scale = np.sqrt(np.maximum(np.real(np.trace(B, axis1=1, axis2=2)), 0.0)) * np.linalg.norm(
        h_u, axis=1)
    # g^H B g is below round-off when B is (numerically) zero or orthogonal to g_u: b = 0.
    ok = gBg > 1e-14 * np.maximum(scale**2, 1e-300)
    b = np.where(ok[:, None], Bg / np.sqrt(np.where(ok, gBg, 1.0))[:, None], 0.0)
    A_bar = B + A - np.einsum("ni,nj->nij", b, b.conj())
    return b, project_psd(A_bar)


def project_psd(X: np.ndarray) -> np.ndarray:
    """Hermitian part of X with negative eigenvalues set to zero, (N, M, M)."""
    H = 0.5 * (X + np.conj(np.swapaxes(X, -1, -2)))
    w, V = np.linalg.eigh(H)
    if np.all(w >= 0.0):
        return H
    return np.einsum("nij,nj,nkj->nik", V, np.maximum(w, 0.0), V.conj())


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


def _triu(antennas: int) -> tuple[np.ndarray, np.ndarray]:
    """Row-major upper-triangle indices of a 2M x 2M matrix."""
    return np.triu_indices(2 * antennas)


def _unvec_matrix(antennas: int) -> sp.csr_matrix:
    """Sparse T with vec_rowmajor(Y) = T @ x for the upper-triangle vector x of symmetric Y."""
    K = 2 * antennas
    iu, ju = _triu(antennas)
    k = np.arange(len(iu))
    rows = np.concatenate([iu * K + ju, (ju * K + iu)[iu != ju]])
    cols = np.concatenate([k, k[iu != ju]])
    return sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(K * K, len(iu)))


def _coeffs(H: np.ndarray) -> np.ndarray:
    """Row n: the vector c with ``c @ x_n = tr(H_n X_n)``, x_n the upper triangle of emb(X_n).

    ``tr(H X) = <emb(H), emb(X)> / 2``; an off-diagonal upper entry stands for two entries.
    """
    M = H.shape[-1]
    iu, ju = _triu(M)
    weight = np.where(iu == ju, 0.5, 1.0)
    return real_embedding(H)[:, iu, ju] * weight


def _outer(v: np.ndarray) -> np.ndarray:
    return np.einsum("ni,nj->nij", v, v.conj())


class SdrProblem:
    """The SCA subproblem of (P3) for all N slots, built once per shape.

    Variables per slot are the upper triangles of the real embeddings (2M x 2M, symmetric
    PSD) of ``B[n] / P_max`` and ``A_s[n] / P_max``. Parameters, one row per slot, are the
    linear functionals of
    ``Hu = P h_u h_u^H``, ``He = P h_e h_e^H`` (noise-normalized channels),
    ``Pt = P Phi_t Phi_t^H / (Gamma_t d_t^2)``, ``Pe = P Phi_e Phi_e^H / (Gamma_e d_e^2)``, and
    of the Taylor gradients ``Lambda_e`` (for B) and ``Lambda_u + Lambda_e`` (for A_s) of
    eqs. (17), (19), in nats. The objective is (15) in nats without its constant terms.
    """

    def __init__(self, slots: int, antennas: int, sensing_security: bool) -> None:
        N, M = slots, antennas
        K = 2 * M
        self.shape = (N, M, sensing_security)
        nu = K * (K + 1) // 2
        par = functools.partial(cp.Parameter, (N, nu))
        self.cu, self.ce, self.ct, self.lb, self.la = par(), par(), par(), par(), par()
        self.cq = par() if sensing_security else None
        # upper triangles of the embeddings of B[n]/P and A_s[n]/P, one row per slot
        self.xb = cp.Variable((N, nu))
        self.xa = cp.Variable((N, nu))
        self._T = _unvec_matrix(M)
        iu, ju = _triu(M)
        diag = np.flatnonzero(iu == ju)

        def psd(x: cp.Expression) -> cp.Constraint:
            return cp.reshape(self._T @ x, (K, K), order="C") >> 0

        def lin(c: cp.Parameter, v: cp.Expression) -> cp.Expression:
            return cp.sum(cp.multiply(c, v), axis=1)

        ve = self.xb + self.xa
        objective = cp.sum(cp.log(lin(self.cu, ve) + 1.0) + cp.log(lin(self.ce, self.xa) + 1.0)
                           - lin(self.lb, self.xb) - lin(self.la, self.xa))
        cons = [psd(self.xb[n]) for n in range(N)] + [psd(self.xa[n]) for n in range(N)]
        #: relative tightening of (13c)-(13e); solver-dependent (see ``SOLVER_DEFAULTS``)
        self.margin = cp.Parameter(nonneg=True, value=FEAS_MARGIN)
        cons += [lin(self.ct, ve) >= 1.0 + self.margin,
                 0.5 * cp.sum(ve[:, diag], axis=1) <= 1.0 - self.margin]
        if sensing_security:
            cons.append(lin(self.cq, ve) <= 1.0 - self.margin)
        self.problem = cp.Problem(cp.Maximize(objective), cons)
        if not self.problem.is_dpp():  # pragma: no cover - guarded by a test
            raise RuntimeError("beamforming subproblem is not DPP")

    def set_geometry(self, sc: Scenario, lk: model.Links, basis: np.ndarray | None = None
                     ) -> None:
        """Load the channel and threshold parameters of one trajectory.

        Parameters
        ----------
        basis : (N, M, r) complex, optional
            Orthonormal per-slot basis Q of the subspace the variables live in (see
            `subspace_basis`); the problem's variables are then ``Q^H X Q``. None: the full
            space (r = M).
        """
        P = sc.p_max_w

        def red(v: np.ndarray) -> np.ndarray:
            return v if basis is None else np.einsum("nmr,nm->nr", basis.conj(), v)

        h_u, h_e, phi_t, phi_e = red(lk.h_u), red(lk.h_e), red(lk.phi_t), red(lk.phi_e)
        if h_u.shape[1] != self.shape[1]:
            raise ValueError(f"basis dimension {h_u.shape[1]} != problem size {self.shape[1]}")
        self._Hu = P * _outer(h_u)
        self._He = P * _outer(h_e)
        self.cu.value = _coeffs(self._Hu)
        self.ce.value = _coeffs(self._He)
        wt = P / model.target_threshold_w(sc, lk.d_t)
        self.ct.value = _coeffs(wt[:, None, None] * _outer(phi_t))
        if self.cq is not None:
            we = P / model.eavesdropper_threshold_w(sc, lk.d_e)
            self.cq.value = _coeffs(we[:, None, None] * _outer(phi_e))

    def set_point(self, B: np.ndarray, A: np.ndarray) -> None:
        """Load the Taylor coefficients (17), (19) at the scaled point (B, A) / P_max."""
        qu = np.real(np.einsum("nij,nji->n", self._Hu, A)) + 1.0
        qe = np.real(np.einsum("nij,nji->n", self._He, B + A)) + 1.0
        lu = _coeffs(self._Hu / qu[:, None, None])
        le = _coeffs(self._He / qe[:, None, None])
        self.lb.value = le
        self.la.value = lu + le

    def solve(self, solver: str, solver_options: dict[str, Any]
              ) -> tuple[Status, np.ndarray | None, np.ndarray | None, float]:
        """Solve; return (status, B / P, A / P, solver seconds)."""
        try:
            with warnings.catch_warnings():  # inaccuracy is reported through the status
                warnings.simplefilter("ignore", UserWarning)
                self.problem.solve(solver=_SOLVERS[solver], **solver_options)
        except cp.error.SolverError:
            return Status.SOLVER_ERROR, None, None, 0.0
        stats = self.problem.solver_stats
        t = float(stats.solve_time or 0.0) if stats is not None else 0.0
        status = _CVXPY_STATUS.get(self.problem.status, Status.SOLVER_ERROR)
        if status not in (Status.CONVERGED, Status.ACCEPTABLE):
            return status, None, None, t
        N, M = self.shape[:2]
        K = 2 * M
        YB = (self.xb.value @ self._T.T).reshape(N, K, K)
        YA = (self.xa.value @ self._T.T).reshape(N, K, K)
        B = project_psd(from_embedding(YB, M))
        A = project_psd(from_embedding(YA, M))
        return status, B, A, t


@functools.lru_cache(maxsize=16)
def sdr_problem(slots: int, dimension: int, sensing_security: bool) -> SdrProblem:
    """The cached `SdrProblem` of one shape (built once per process).

    ``dimension`` is the size of the matrix variables: M for the full problem, or the
    dimension r of the subspace of `subspace_basis`.
    """
    return SdrProblem(slots, dimension, sensing_security)


def subspace_basis(lk: model.Links) -> np.ndarray | None:
    """Orthonormal basis of span{Phi_u, Phi_t, Phi_e} per slot, (N, M, min(M, 3)), or None.

    Every quantity of (P3) is a functional ``tr(H X)`` with H built from these three steering
    vectors, plus the trace. Compressing ``X -> Q Q^H X Q Q^H`` keeps every functional and
    does not raise the trace, so an optimal (B, A_s) of (P3), and of each SCA subproblem,
    lies in this subspace: solving over ``Z = Q^H X Q`` (r x r, r <= 3) is exact, and the
    SDP no longer grows with M. Returns None when M <= 3 (no reduction).
    """
    M = lk.phi_u.shape[1]
    if M <= 3:
        return None
    # span(Phi) is contained in span(Q), always (nlp_isac.subspace: one place for the basis)
    return subspace.orthonormal_basis(np.stack([lk.phi_u, lk.phi_t, lk.phi_e], axis=2))


# --------------------------------------------------------------------------- the step
def scale_into_caps(sc: Scenario, lk: model.Links, b: np.ndarray, A: np.ndarray, *,
                    sensing_security: bool) -> tuple[np.ndarray, np.ndarray]:
    """Scale a slot's design down where the power (13e) or the eavesdropper cap (13d) is
    exceeded by solver round-off (e.g. from clipping tiny negative eigenvalues).

    Scaling by ``s <= 1`` multiplies every gain by s, so it leaves the beam directions and
    the SINRs' structure alone and only eats into the target margin, which the solver's
    constraint tightening provides.
    """
    s = np.minimum(1.0, sc.p_max_w / np.maximum(model.power_w(b, A), 1e-300))
    if sensing_security:
        zeta = model.beampattern(lk.phi_e, b, A)
        cap = model.eavesdropper_threshold_w(sc, lk.d_e)
        s = np.minimum(s, cap / np.maximum(zeta, 1e-300))
    if np.all(s >= 1.0):
        return b, A
    return b * np.sqrt(s)[:, None], A * s[:, None, None]


def is_feasible(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray, *,
                sensing_security: bool, rtol: float = 1e-6) -> bool:
    """Whether (b, A_s) satisfies (13c)-(13e) at trajectory rho, to relative ``rtol``."""
    mg = model.margins(sc, rho, b, A)
    ok = mg.target.min() >= -rtol and mg.power.min() >= -rtol
    if sensing_security:
        ok = ok and mg.eavesdropper.min() >= -rtol
    return bool(ok)


def optimize_beamforming(sc: Scenario, rho: np.ndarray, *, sensing_security: bool = True,
                         init: tuple[np.ndarray, np.ndarray] | None = None,
                         options: dict[str, Any] | None = None) -> BeamformingResult:
    """Solve (P2) at a fixed trajectory by SDR + SCA, eqs. (15)-(19), then Lemma 1.

    Parameters
    ----------
    sc : Scenario
    rho : (N, 2) float
        Fixed trajectory, metres.
    sensing_security : bool
        Keep the eavesdropper beampattern cap (13d).
    init : (b (N, M), A_s (N, M, M)), optional
        Starting point. When it is missing or infeasible at ``rho``, a feasibility step
        (the SCA subproblem linearized at zero; its solution is feasible for (P3)) provides
        the first feasible point.
    options : dict, optional
        See `DEFAULT_OPTIONS`.

    Returns
    -------
    BeamformingResult
        The best verified iterate (never worse than a feasible ``init``).
    """
    opts = {**DEFAULT_OPTIONS, **(options or {})}
    solver = str(opts["solver"]).lower()
    if solver not in _SOLVERS:
        raise ValueError(f"sdp solver must be one of {sorted(_SOLVERS)}, got {solver!r}")
    t0 = time.perf_counter()
    N, M, P = sc.slots, sc.antennas, sc.p_max_w
    rho = np.asarray(rho, dtype=float)
    lk = model.links(sc, rho)
    Q = subspace_basis(lk) if opts["subspace"] else None
    prob = sdr_problem(N, M if Q is None else Q.shape[2], sensing_security)
    prob.set_geometry(sc, lk, Q)
    defaults = SOLVER_DEFAULTS[solver]
    margin = float(opts["margin"] if opts["margin"] is not None else defaults["margin"])
    prob.margin.value = margin
    fallbacks = 0
    solver_options = {**defaults["solver_options"], **dict(opts["solver_options"])}

    def reduce(X: np.ndarray) -> np.ndarray:
        return X if Q is None else np.einsum("nmr,nmk,nks->nrs", Q.conj(), X, Q)

    def lift(Z: np.ndarray) -> np.ndarray:
        return Z if Q is None else np.einsum("nmr,nrs,nks->nmk", Q, Z, Q.conj())

    def evaluate(b: np.ndarray, A: np.ndarray) -> tuple[float, bool]:
        f = model.average_secrecy_rate(sc, rho, b, A)
        return f, is_feasible(sc, rho, b, A, sensing_security=sensing_security)

    best: tuple[float, np.ndarray, np.ndarray] | None = None
    history: list[float] = []
    solver_time = 0.0
    iterations = 0
    status = Status.CONVERGED
    message = ""
    if init is not None:
        b0, A0 = np.asarray(init[0], dtype=complex), np.asarray(init[1], dtype=complex)
        f0, ok0 = evaluate(b0, A0)
        if ok0:
            best = (f0, b0, A0)
            history.append(f0)
    r = prob.shape[1]
    if best is None:  # feasibility step: linearize at zero
        Bl = np.zeros((N, r, r), complex)
        Al = np.zeros((N, r, r), complex)
    else:
        Bl = reduce(np.einsum("ni,nj->nij", best[1], best[1].conj())) / P
        Al = reduce(best[2]) / P
    f_prev = best[0] if best is not None else -np.inf
    for _ in range(int(opts["max_iterations"])):
        prob.set_point(Bl, Al)
        st, Bs, As, ts = prob.solve(solver, solver_options)
        if st is Status.SOLVER_ERROR and opts["fallback"]:
            # e.g. Clarabel's "insufficient progress" on a nearly degenerate slot: one retry
            # of this subproblem with the other conic solver, at its own tightening
            other = "scs" if solver == "clarabel" else "clarabel"
            prob.margin.value = SOLVER_DEFAULTS[other]["margin"]
            st, Bs, As, t2 = prob.solve(other, SOLVER_DEFAULTS[other]["solver_options"])
            prob.margin.value = margin
            ts += t2
            fallbacks += 1
        solver_time += ts
        iterations += 1
        if Bs is None:
            status = st
            message = f"SDP subproblem {st.value}"
            if best is None and st in (Status.INFEASIBLE, Status.SOLVER_ERROR):
                # a conic solver may stall instead of certifying infeasibility: explain
                # with the closed-form per-slot test when it finds the culprit slots
                explained = infeasibility_message(sc, rho, sensing_security)
                if explained is not None:
                    status, message = Status.INFEASIBLE, explained
            break
        b, A = scale_into_caps(sc, lk, *rank_one_recovery(lift(Bs) * P, lift(As) * P, lk.h_u),
                               sensing_security=sensing_security)
        f, ok = evaluate(b, A)
        history.append(f)
        if ok and (best is None or f > best[0]):
            best = (f, b, A)
        if not ok:  # solver inaccuracy: keep the best verified point and stop
            status = Status.SOLVER_ERROR if best is None else Status.ACCEPTABLE
            message = "SDP solution failed the feasibility re-check"
            break
        Bl = reduce(np.einsum("ni,nj->nij", b, b.conj())) / P
        Al = reduce(A) / P
        if abs(f - f_prev) <= float(opts["tolerance"]) * max(1.0, abs(f)):
            status = Status.CONVERGED
            break
        f_prev = f
    else:
        status = Status.ITERATION_LIMIT
    elapsed = time.perf_counter() - t0
    if fallbacks:
        note = f"{fallbacks} subproblem(s) retried with the other conic solver"
        message = f"{message}; {note}" if message else note
    if best is None:
        zeros = (np.zeros((N, M), complex), np.zeros((N, M, M), complex))
        f, _ = evaluate(*zeros)
        return BeamformingResult(zeros[0], zeros[1], f, False,
                                 status if status is not Status.CONVERGED else Status.FAILED,
                                 iterations, history, elapsed, solver_time,
                                 message or "no feasible beamforming found")
    return BeamformingResult(best[1], best[2], best[0], True, status, iterations, history,
                             elapsed, solver_time, message)


def infeasibility_message(sc: Scenario, rho: np.ndarray, sensing_security: bool
                          ) -> str | None:
    """Explain which slots of trajectory rho admit no beam meeting (13c)-(13e).

    None when the closed-form test of `nlp_isac.initial.max_target_gain_w` finds every slot
    feasible.
    """
    from nlp_isac.initial import max_target_gain_w

    lk = model.links(sc, rho)
    gain = max_target_gain_w(sc, lk, sensing_security=sensing_security)
    need = model.target_threshold_w(sc, lk.d_t)
    bad = np.flatnonzero(gain < need * (1.0 + FEAS_MARGIN)) + 1
    what = "gamma_t (target floor)" + (" with gamma_e (eavesdropper cap)"
                                       if sensing_security else "")
    if len(bad) == 0:
        return None
    g, r = distinct(float(gain[bad[0] - 1]), float(need[bad[0] - 1]), 3)
    return (f"{what} cannot be met at slots {bad.tolist()[:8]} of this trajectory: "
            f"best target gain {g} W < required {r} W")
