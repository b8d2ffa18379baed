"""numpy packing of designs into the real inputs of the CasADi maps (`trajectory_inputs`) and
the factor of a sensing covariance (`covariance_factor`).
"""

from __future__ import annotations

import numpy as np


def covariance_factor(A: np.ndarray) -> np.ndarray:
    """A factor V with V V^H = A for Hermitian PSD A (negative eigenvalues clipped to 0).

    Parameters
    ----------
    A : (..., M, M) complex
        Sensing covariance(s), watts.

    Returns
    -------
    (..., M, M) complex
        ``V = U diag(sqrt(max(lambda, 0)))`` from the eigendecomposition of the Hermitian part.
    """
    A = np.asarray(A, dtype=complex)
    H = 0.5 * (A + np.conj(np.swapaxes(A, -1, -2)))
    lam, U = np.linalg.eigh(H)
    return U * np.sqrt(np.maximum(lam, 0.0))[..., None, :]


def trajectory_inputs(rho: np.ndarray, b: np.ndarray, S: np.ndarray) -> list[np.ndarray]:
    """Real arguments ``[rho, b_re, b_im, S_re, S_im]`` of a `TrajectoryFunctions` map.

    Parameters
    ----------
    rho : (N, 2) float
        Trajectory in the model's layout; returned transposed, (2, N).
    b : (N, M) or (N, K, M) complex
        Returned as (M, N) real and imaginary parts; K beams as (M, K N), user k of slot n
        in column ``n K + k`` (the per-slot (M, K) input of a K-user graph, mapped).
    S : (N, M, M) complex
        V[n] or A_s[n]; returned as (M, M N) with slot n in columns ``n M : (n+1) M``.
    """
    rho = np.asarray(rho, dtype=float)
    b = np.asarray(b, dtype=complex)
    S = np.asarray(S, dtype=complex)
    if b.ndim == 3:
        N, K, M = b.shape
        b = b.reshape(N * K, M)
    else:
        N, M = b.shape

    def blocks(X: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(X.transpose(1, 0, 2).reshape(M, N * M))

    return [rho.T.copy(), b.real.T.copy(), b.imag.T.copy(), blocks(S.real), blocks(S.imag)]
