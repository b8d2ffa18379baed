"""Factors and coordinates of the joint NLP's start: the triangular factor of a covariance,
the whitening map split into moving and fixed directions, one phase fixed per slot.

Inputs and outputs are numpy arrays (shapes in each docstring); nothing here builds or calls a
solver.
"""

from __future__ import annotations

import numpy as np

from nlp_isac import symbolic

__all__ = ["fixed_directions", "phase_fixed", "split_map", "triangular_factor"]

#: The smallest normal float: numpy's ``z / |z|`` overflows to inf for a subnormal |z|
#: (measured: 1e-310 gives inf - inf j), which reached x0 as NaN through a K-user SDR start
#: whose beam of a user left without rate had coordinates of ~1e-310.
_TINY = float(np.finfo(float).tiny)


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
    V = symbolic.covariance_factor(A)
    _, R = np.linalg.qr(np.conj(np.swapaxes(V, -1, -2)))
    d = np.diagonal(R, axis1=-2, axis2=-1)
    mag = np.abs(d)
    ok = mag >= _TINY        # a subnormal entry is 0 here: d / |d| would overflow to inf
    phase = np.where(ok, d / np.where(ok, mag, 1.0), 1.0)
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


def split_map(T: np.ndarray, fixed: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(T with the fixed columns zeroed, T with only the fixed columns), complex."""
    T = np.asarray(T, dtype=complex)
    if fixed is None:
        return T, np.zeros_like(T)
    mask = np.asarray(fixed, dtype=bool)[:, None, :]
    return np.where(mask, 0.0, T), np.where(mask, T, 0.0)


def phase_fixed(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates c (N, r) rotated per slot so that their largest entry is real and
    non-negative, and where that entry is ((N, r) bool, one per slot).

    Every quantity of (P1) depends on b only through ``|Phi_o^H b|^2`` and ``||b||^2``, so
    ``b -> exp(j phi) b`` changes nothing: each slot's objective is flat along a circle, a
    zero eigenvalue of the NLP's Hessian per slot, which keeps IPOPT regularizing the
    Hessian (``delta_w > 0``) on every iteration. Holding the imaginary part of one
    coordinate at 0 removes that freedom without losing any design (any b can be rotated so;
    where that coordinate vanishes it costs nothing either). The largest one at the start
    is chosen, so that the fixed direction is a well-determined one. With several users, c
    (N, U, r): each user's beam has its own phase, fixed the same way.
    """
    c = np.asarray(c, dtype=complex)
    if c.ndim == 3:
        N, U, r = c.shape
        flat, where = phase_fixed(c.reshape(N * U, r))
        return flat.reshape(N, U, r), where.reshape(N, U, r)
    k = np.argmax(np.abs(c), axis=1)
    ref = c[np.arange(c.shape[0]), k]
    mag = np.abs(ref)
    ok = mag >= _TINY        # a subnormal entry (a beam of ~1e-310) is 0: see `_TINY`
    rot = np.where(ok, np.conj(ref) / np.where(ok, mag, 1.0), 1.0)
    where = np.zeros(c.shape, dtype=bool)
    where[np.arange(c.shape[0]), k] = True
    return c * rot[:, None], where
