"""A batched primal-dual interior-point method for many tiny complex (or real) SDPs at once.

The global method solves tens of thousands of SDPs of the same shape: per (position, t) two
r x r Hermitian PSD blocks (r <= 3) plus a few scalars and 4-5 equality constraints. A general
conic solver spends milliseconds on each; here every problem is one row of numpy arrays and all
of them take the same steps together, so one iteration costs a few batched 3 x 3 and 5 x 5
linear-algebra calls for thousands of problems.

Problem (per row k, standard primal form)::

    min  sum_j <C_j, X_j> + c^T x
    s.t. sum_j <A_ij, X_j> + a_i^T x = b_i,   i = 1..m
         X_j Hermitian PSD (r_j x r_j),  x >= 0

with dual ``max b^T y`` s.t. ``Z_j = C_j - sum_i y_i A_ij >= 0``, ``z = c - sum_i y_i a_i >= 0``.

Method: infeasible-start path following with the HKM direction and Mehrotra's
predictor-corrector (Helmberg, Rendl, Vanderbei, Wolkowicz 1996; Kojima, Shindoh, Hara 1997;
Monteiro 1997), per-row step lengths, rows leaving the batch when converged.

Certificate: `dual_bound` turns *any* y into a rigorous lower bound of the primal optimum, given
bounds on the primal variables' traces: for every feasible X,
``<C, X> = sum_j <Z_j, X_j> + z^T x + b^T y >= b^T y + sum_j min(0, lambda_min(Z_j)) tr_max_j
+ sum_p min(0, z_p) x_max_p`` with Z, z recomputed exactly from y. An inexact or unconverged
solve therefore still gives a valid (if looser) bound.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["BatchSdp", "IpmResult", "dual_bound", "solve_batch"]


@dataclasses.dataclass(frozen=True)
class BatchSdp:
    """K SDPs of one shape.

    Attributes
    ----------
    A : list of (K, m, r_j, r_j) complex, or float
        Constraint matrices of each PSD block (Hermitian; real symmetric ones, with real C,
        make the method run in real arithmetic).
    C : list of (K, r_j, r_j) complex (or float)
        Objective matrices of each PSD block.
    a : (K, m, p) float
        Constraint coefficients of the non-negative variables.
    c : (K, p) float
    b : (K, m) float
    """

    A: list[np.ndarray]
    C: list[np.ndarray]
    a: np.ndarray
    c: np.ndarray
    b: np.ndarray

    def take(self, idx: np.ndarray) -> BatchSdp:
        return BatchSdp([x[idx] for x in self.A], [x[idx] for x in self.C], self.a[idx],
                        self.c[idx], self.b[idx])


@dataclasses.dataclass(frozen=True)
class IpmResult:
    """Primal-dual point of every row.

    Attributes
    ----------
    X : list of (K, r_j, r_j) complex (float for real data)
    x : (K, p) float
    y : (K, m) float
    converged : (K,) bool
        Relative gap and residuals below the tolerance.
    iterations : int
    """

    X: list[np.ndarray]
    x: np.ndarray
    y: np.ndarray
    converged: np.ndarray
    iterations: int


def _herm(X: np.ndarray) -> np.ndarray:
    return 0.5 * (X + np.conj(np.swapaxes(X, -1, -2)))


def _ip(A: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Re tr(A X) over the last two axes (Hermitian A, X)."""
    return np.real(np.einsum("...ab,...ba->...", A, X))


def _op(A: np.ndarray, X: np.ndarray) -> np.ndarray:
    """A(X)_i = <A_i, X>: (K, m) from A (K, m, r, r) and X (K, r, r) (a batched matmul of
    the flattened blocks: sum_ab A_i[a, b] X[b, a])."""
    K, m, r, _ = A.shape
    Xt = np.swapaxes(X, 1, 2).reshape(K, r * r, 1)
    return np.real(np.matmul(A.reshape(K, m, r * r), Xt)[:, :, 0])


def _adj(A: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A^T y = sum_i y_i A_i: (K, r, r)."""
    K, m, r, _ = A.shape
    return np.matmul(y[:, None, :].astype(A.dtype), A.reshape(K, m, r * r)).reshape(K, r, r)


def _eigh(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending) and eigenvectors of Hermitian X (K, r, r).

    Real 2 x 2 blocks (the cell bounds' SDPs) take the closed form -- ``m -+ rho`` with
    ``m = (a + d) / 2``, ``rho = hypot((a - d) / 2, b)`` and the rotation by
    ``theta = atan2(2 b, a - d) / 2`` -- instead of one LAPACK call per matrix, which costs
    most of an iteration there. Only the iterations use it; the certificate (`dual_bound`)
    keeps LAPACK.
    """
    if X.shape[-1] != 2 or np.iscomplexobj(X):
        return np.linalg.eigh(X)
    a, b, d = X[:, 0, 0], 0.5 * (X[:, 0, 1] + X[:, 1, 0]), X[:, 1, 1]
    m, rho = 0.5 * (a + d), np.hypot(0.5 * (a - d), b)
    th = 0.5 * np.arctan2(2.0 * b, a - d)
    c, s = np.cos(th), np.sin(th)
    V = np.empty(X.shape)
    V[:, 0, 0], V[:, 1, 0] = -s, c          # eigenvalue m - rho
    V[:, 0, 1], V[:, 1, 1] = c, s           # eigenvalue m + rho
    return np.stack([m - rho, m + rho], axis=1), V


def _eigvalsh_min(X: np.ndarray) -> np.ndarray:
    """Smallest eigenvalue of Hermitian X (K, r, r) (closed form for real 2 x 2, `_eigh`)."""
    if X.shape[-1] != 2 or np.iscomplexobj(X):
        return np.linalg.eigvalsh(X)[:, 0]
    a, b, d = X[:, 0, 0], 0.5 * (X[:, 0, 1] + X[:, 1, 0]), X[:, 1, 1]
    return 0.5 * (a + d) - np.hypot(0.5 * (a - d), b)


def _inv_sqrt(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(S, X^-1) with ``S S^H = X^-1`` for Hermitian positive definite X (eigenvalues floored
    at 1e-300; non-finite rows replaced by the identity)."""
    ok = np.all(np.isfinite(X), axis=(1, 2))
    w, V = _eigh(np.where(ok[:, None, None], _herm(X), np.eye(X.shape[-1])))
    w = np.maximum(w, 1e-300)
    S = V / np.sqrt(w)[:, None, :]
    return S, _herm(S @ np.conj(np.swapaxes(S, 1, 2)))


def _max_step(S: np.ndarray, dX: np.ndarray) -> np.ndarray:
    """Largest alpha with X + alpha dX PSD (inf when dX keeps it), per row, from
    ``S S^H = X^-1`` (`_inv_sqrt`)."""
    ok = np.all(np.isfinite(dX), axis=(1, 2))
    eye = np.eye(dX.shape[-1])
    T = _herm(np.conj(np.swapaxes(S, 1, 2)) @ np.where(ok[:, None, None], dX, 0.0) @ S)
    T = np.where(np.all(np.isfinite(T), axis=(1, 2))[:, None, None], T, -eye)
    lam = _eigvalsh_min(T)
    with np.errstate(divide="ignore"):
        return np.where(ok, np.where(lam < 0.0, -1.0 / lam, np.inf), 0.0)


def _max_step_lp(x: np.ndarray, dx: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(dx < 0.0, -x / dx, np.inf)
    return np.min(ratio, axis=1, initial=np.inf)


@dataclasses.dataclass
class _Iterate:
    """The active rows' point, residuals and factorizations within one iteration."""

    P: BatchSdp
    Xa: list[np.ndarray]
    Za: list[np.ndarray]
    xa: np.ndarray
    za: np.ndarray
    Rp: np.ndarray
    Rd: list[np.ndarray]
    rd: np.ndarray
    Zi: list[np.ndarray]
    SX: list[np.ndarray]
    SZ: list[np.ndarray]
    M: np.ndarray


Direction = tuple[list[np.ndarray], np.ndarray, np.ndarray, list[np.ndarray], np.ndarray]


def _solve_rows(M: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``M[k]^{-1} rhs[k]`` for every row; a row whose M is singular (every constraint of a
    degenerate row redundant, round-off) gets NaN, so that it leaves the batch at the next
    iteration with its last finite point instead of stopping the whole batch."""
    try:
        return np.linalg.solve(M, rhs[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:
        out = np.full(rhs.shape, np.nan)
        for k in range(len(M)):
            try:
                out[k] = np.linalg.solve(M[k], rhs[k])
            except np.linalg.LinAlgError:
                pass
        return out


def _direction(it_: _Iterate, smu: np.ndarray, corr: list[np.ndarray] | None,
               corr_lp: np.ndarray | None) -> Direction:
    G = []
    for j, (Xj, Zij, Rdj) in enumerate(zip(it_.Xa, it_.Zi, it_.Rd, strict=True)):
        Gj = smu[:, None, None] * Zij - Xj - Xj @ Rdj @ Zij
        if corr is not None:
            Gj = Gj - corr[j] @ Zij
        G.append(Gj)
    g = smu[:, None] / it_.za - it_.xa - it_.xa * it_.rd / it_.za
    if corr_lp is not None:
        g = g - corr_lp / it_.za
    AG = sum(_op(Aj, Gj) for Aj, Gj in zip(it_.P.A, G, strict=True)) + np.einsum(
        "kip,kp->ki", it_.P.a, g)
    dy = _solve_rows(it_.M, it_.Rp - AG)
    dZ = [Rdj - _adj(Aj, dy) for Aj, Rdj in zip(it_.P.A, it_.Rd, strict=True)]
    dz = it_.rd - np.einsum("kip,ki->kp", it_.P.a, dy)
    dX = []
    for j, (Xj, Zij, dZj) in enumerate(zip(it_.Xa, it_.Zi, dZ, strict=True)):
        D = smu[:, None, None] * Zij - Xj - Xj @ dZj @ Zij
        if corr is not None:
            D = D - corr[j] @ Zij
        dX.append(_herm(D))
    cl = 0.0 if corr_lp is None else corr_lp
    dx = smu[:, None] / it_.za - it_.xa - (it_.xa * dz + cl) / it_.za
    return dX, dx, dy, dZ, dz

def _steps(it_: _Iterate, dX: list[np.ndarray], dx: np.ndarray, dZ: list[np.ndarray],
           dz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ap = _max_step_lp(it_.xa, dx)
    ad = _max_step_lp(it_.za, dz)
    for Sx, dXj, Sz, dZj in zip(it_.SX, dX, it_.SZ, dZ, strict=True):
        ap = np.minimum(ap, _max_step(Sx, dXj))
        ad = np.minimum(ad, _max_step(Sz, _herm(dZj)))
    return ap, ad



#: Iterations after which a batch may stop on its tail (`solve_batch`).
TAIL_ITER = 25


def solve_batch(prob: BatchSdp, *, tol: float = 1e-9, max_iter: int = 50,
                tail: float = 0.0) -> IpmResult:
    """Solve every row of ``prob`` (see the module docstring). Rows that break down (an
    infeasible row, round-off) leave the batch with their last finite point.

    ``tail``: after `TAIL_ITER` iterations the batch stops once at most this fraction of its
    rows is still running; those rows keep their last point, unconverged. Each iteration
    costs a fixed overhead whatever the rows left, so a few slow rows can double a batch's
    time. Use it where any dual point will do (`dual_bound` is rigorous for every y).
    """
    with np.errstate(all="ignore"):
        return _solve_batch(prob, tol, max_iter, tail)


def _solve_batch(prob: BatchSdp, tol: float, max_iter: int, tail: float = 0.0
                 ) -> IpmResult:
    K, m = prob.b.shape
    p = prob.c.shape[1]
    dims = [C.shape[-1] for C in prob.C]
    n_total = sum(dims) + p
    # real data (every block real symmetric) keeps real arithmetic: the same method, half
    # the work of complex Hermitian blocks
    dtype = np.result_type(*prob.A, *prob.C, np.float64)
    X = [np.broadcast_to(np.eye(r, dtype=dtype), (K, r, r)).copy() for r in dims]
    Z = [x.copy() for x in X]
    x = np.ones((K, p))
    z = np.ones((K, p))
    y = np.zeros((K, m))
    converged = np.zeros(K, bool)
    b_norm = 1.0 + np.linalg.norm(prob.b, axis=1)
    c_norm = 1.0 + np.sqrt(sum(np.real(np.einsum("kab,kab->k", C.conj(), C)) for C in prob.C)
                           + np.sum(prob.c**2, axis=1))
    active = np.arange(K)
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - reported
        P = prob.take(active)
        Xa = [Xj[active] for Xj in X]
        Za = [Zj[active] for Zj in Z]
        xa, za, ya = x[active], z[active], y[active]
        # residuals and convergence
        AX = sum(_op(Aj, Xj) for Aj, Xj in zip(P.A, Xa, strict=True)) + np.einsum(
            "kip,kp->ki", P.a, xa)
        Rp = P.b - AX
        Rd = [Cj - Zj - _adj(Aj, ya) for Aj, Cj, Zj in zip(P.A, P.C, Za, strict=True)]
        rd = P.c - za - np.einsum("kip,ki->kp", P.a, ya)
        pobj = sum(_ip(Cj, Xj) for Cj, Xj in zip(P.C, Xa, strict=True)) + np.sum(P.c * xa, 1)
        dobj = np.sum(P.b * ya, axis=1)
        gap = sum(_ip(Xj, Zj) for Xj, Zj in zip(Xa, Za, strict=True)) + np.sum(xa * za, 1)
        mu = gap / n_total
        dres = np.sqrt(sum(np.real(np.einsum("kab,kab->k", R.conj(), R)) for R in Rd)
                       + np.sum(rd**2, axis=1))
        done = _done(pobj, dobj, Rp, dres, b_norm[active], c_norm[active], tol, it)
        converged[active[done]] = True
        # rows that diverge (an infeasible or unbounded problem, round-off) leave the batch
        sane = np.isfinite(mu) & (mu < 1e14) & np.all(np.isfinite(ya), axis=1)
        for Xj, Zj in zip(Xa, Za, strict=True):
            sane &= np.all(np.isfinite(Xj), axis=(1, 2)) & np.all(np.isfinite(Zj), axis=(1, 2))
        keep = ~done & sane
        if it > TAIL_ITER and np.count_nonzero(keep) <= tail * K:
            keep[:] = False
        if not keep.any():
            active = active[keep]
            break
        if not keep.all():
            active = active[keep]
            P = P.take(np.flatnonzero(keep))
            Xa = [Xj[keep] for Xj in Xa]
            Za = [Zj[keep] for Zj in Za]
            xa, za, ya = xa[keep], za[keep], ya[keep]
            Rp, rd, mu = Rp[keep], rd[keep], mu[keep]
            Rd = [R[keep] for R in Rd]
        SX = [_inv_sqrt(Xj)[0] for Xj in Xa]
        SZ, Zi = zip(*(_inv_sqrt(Zj) for Zj in Za), strict=True)
        M = _schur_complement(P, Xa, list(Zi), xa, za, m)
        it_ = _Iterate(P, Xa, Za, xa, za, Rp, Rd, rd, list(Zi), SX, list(SZ), M)
        dX, dx, dy, dZ, dz, ap, ad = _predictor_corrector(it_, mu, n_total)
        newX = [_herm(Xa[j] + ap[:, None, None] * dX[j]) for j in range(len(X))]
        newZ = [_herm(Za[j] + ad[:, None, None] * _herm(dZ[j])) for j in range(len(X))]
        newx, newz, newy = xa + ap[:, None] * dx, za + ad[:, None] * dz, ya + ad[:, None] * dy
        # a step that breaks down (round-off near the end) is not taken: the row keeps its
        # last finite point and leaves the batch
        fine = _taken(newX, newZ, newx, newz, newy, ap, ad)
        rows = active[fine]
        for j in range(len(X)):
            X[j][rows] = newX[j][fine]
            Z[j][rows] = newZ[j][fine]
        x[rows], z[rows], y[rows] = newx[fine], newz[fine], newy[fine]
        active = rows
        if len(active) == 0:
            break
    finite = np.all(np.isfinite(y), axis=1) & np.all(np.isfinite(x), axis=1)
    for Xj in X:
        finite &= np.all(np.isfinite(Xj), axis=(1, 2))
    return IpmResult(X, x, y, converged & finite, it)


def _done(pobj: np.ndarray, dobj: np.ndarray, Rp: np.ndarray, dres: np.ndarray,
          b_norm: np.ndarray, c_norm: np.ndarray, tol: float, it: int) -> np.ndarray:
    """The rows that have converged at iteration ``it``, (K,) bool."""
    # residuals stall near 1e-9 as the Schur complement loses accuracy: 10 tol for them
    done = ((np.abs(pobj - dobj) <= tol * (1.0 + np.abs(pobj) + np.abs(dobj)))
            & (np.linalg.norm(Rp, axis=1) <= 10.0 * tol * b_norm)
            & (dres <= 10.0 * tol * c_norm))
    # late rows whose gap and residuals are small but stall above tol stop too
    if it >= 30:
        done |= ((np.abs(pobj - dobj) <= 1e-7 * (1.0 + np.abs(pobj) + np.abs(dobj)))
                 & (np.linalg.norm(Rp, axis=1) <= 1e-7 * b_norm)
                 & (dres <= 1e-7 * c_norm))
    return done


def _taken(newX: list[np.ndarray], newZ: list[np.ndarray], newx: np.ndarray,
           newz: np.ndarray, newy: np.ndarray, ap: np.ndarray, ad: np.ndarray) -> np.ndarray:
    """The rows whose step is taken: a finite new point after steps longer than 1e-12."""
    fine = (np.all(np.isfinite(newx), 1) & np.all(np.isfinite(newz), 1)
            & np.all(np.isfinite(newy), 1) & (ap > 1e-12) & (ad > 1e-12))
    for Xj, Zj in zip(newX, newZ, strict=True):
        fine &= np.all(np.isfinite(Xj), axis=(1, 2)) & np.all(np.isfinite(Zj), axis=(1, 2))
    return fine


def _schur_complement(P: BatchSdp, Xa: list[np.ndarray], Zi: list[np.ndarray],
                      xa: np.ndarray, za: np.ndarray, m: int) -> np.ndarray:
    """Schur complement M_il = <A_i, X A_l Z^-1> = sum_ab A_i[a,b] T_l[b,a] (+ LP part),
    symmetrized, with a tiny ridge, (K, m, m)."""
    M = np.einsum("kip,kp,klp->kil", P.a, xa / za, P.a)
    for Aj, Xj, Zij in zip(P.A, Xa, Zi, strict=True):
        T = Xj[:, None] @ Aj @ Zij[:, None]
        r2 = Aj.shape[-1] ** 2
        M = M + np.real(Aj.reshape(len(Xj), m, r2)
                        @ np.swapaxes(np.swapaxes(T, -1, -2).reshape(len(Xj), m, r2), 1, 2))
    M = 0.5 * (M + np.swapaxes(M, 1, 2))
    # a tiny ridge keeps M invertible where a constraint is (nearly) redundant
    return M + (1e-14 * np.max(np.abs(np.diagonal(M, axis1=1, axis2=2)), axis=1)
                + 1e-300)[:, None, None] * np.eye(m)


def _predictor_corrector(it_: _Iterate, mu: np.ndarray, n_total: int) -> tuple:
    """Mehrotra's predictor-corrector direction at ``it_`` and its step lengths (the
    fraction 0.98 of the way to the boundary, at most 1): (dX, dx, dy, dZ, dz, ap, ad)."""
    Xa, Za, xa, za = it_.Xa, it_.Za, it_.xa, it_.za
    zero = np.zeros(len(xa))
    dX, dx, dy, dZ, dz = _direction(it_, zero, None, None)
    ap, ad = _steps(it_, dX, dx, dZ, dz)
    ap1, ad1 = np.minimum(1.0, ap), np.minimum(1.0, ad)
    gap_aff = np.sum((xa + ap1[:, None] * dx) * (za + ad1[:, None] * dz), axis=1)
    for Xj, dXj, Zj, dZj in zip(Xa, dX, Za, dZ, strict=True):
        gap_aff = gap_aff + _ip(Xj + ap1[:, None, None] * dXj,
                                Zj + ad1[:, None, None] * _herm(dZj))
    sigma = np.clip(np.maximum(gap_aff, 0.0) / np.maximum(mu * n_total, 1e-300), 0.0,
                    1.0) ** 3
    corr = [dXj @ dZj for dXj, dZj in zip(dX, dZ, strict=True)]
    dX, dx, dy, dZ, dz = _direction(it_, sigma * mu, corr, dx * dz)
    ap, ad = _steps(it_, dX, dx, dZ, dz)
    tau = 0.98
    return dX, dx, dy, dZ, dz, np.minimum(1.0, tau * ap), np.minimum(1.0, tau * ad)


def dual_bound(prob: BatchSdp, y: np.ndarray, trace_max: list[np.ndarray],
               x_max: np.ndarray) -> np.ndarray:
    """Rigorous lower bound of every row's primal optimum from any dual vector y, (K,).

    Parameters
    ----------
    trace_max : list of (K,) float
        Upper bounds of ``tr X_j`` over the primal feasible set.
    x_max : (K, p) float
        Upper bounds of the non-negative variables over the primal feasible set.
    """
    bound = np.sum(prob.b * y, axis=1)
    for Aj, Cj, tm in zip(prob.A, prob.C, trace_max, strict=True):
        Zj = _herm(Cj - _adj(Aj, y))
        lam = np.linalg.eigvalsh(Zj)[:, 0]
        bound = bound + np.minimum(lam, 0.0) * tm
    z = prob.c - np.einsum("kip,ki->kp", prob.a, y)
    return bound + np.sum(np.minimum(z, 0.0) * x_max, axis=1)
