"""Lemma 1 of the paper: the rank-one recovery of an SDR solution, and the PSD projection.

Inputs are per-slot (or per-position) Hermitian PSD matrices B, A (the information and
sensing covariances of a relaxed design) and the user's channel; the output is a beam b and
a sensing covariance whose sum ``b b^H + A_bar`` is ``B + A``, so every beampattern gain and
the power are unchanged, the user's SINR is the same and every eavesdropper's can only drop.
The SDR step (`nlp_isac.steps.sdr`) and the global method's per-position optimum
(`nlp_isac.methods.globalopt.position`) both call `rank_one_recovery`; the proof is in
``docs/design/steps.md``.
"""

from __future__ import annotations

import numpy as np

from nlp_isac.core.constants import LARGE_M

__all__ = ["project_psd", "rank_one_recovery"]


def rank_one_recovery(B: np.ndarray, A: np.ndarray, h_u: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Rank-one recovery of Lemma 1 (eqs. (20)-(22)).

    ``b = B g_u / sqrt(g_u^H B g_u)``, ``A_bar = B + A - b b^H``. The transmit covariance
    ``B + A`` is unchanged; ``g_e^H b b^H g_e <= g_e^H B g_e`` (Cauchy-Schwarz), so the
    eavesdropper's rate can only drop.

    Parameters
    ----------
    B, A : (N, M, M) complex Hermitian PSD
    h_u : (N, M) complex
        User channel (any positive scaling of g_u).

    Returns
    -------
    b : (N, M) complex
        Zero where ``g_u^H B g_u`` is below round-off (B numerically zero or orthogonal to
        g_u).
    A_bar : (N, M, M) complex, Hermitian PSD (tiny negative eigenvalues from round-off are
        clipped).
    """
    Bg = np.einsum("nij,nj->ni", B, h_u)
    gBg = np.real(np.einsum("ni,ni->n", h_u.conj(), Bg))
    scale = np.sqrt(np.maximum(np.real(np.trace(B, axis1=1, axis2=2)), 0.0)) * np.linalg.norm(
        h_u, axis=1)
    ok = gBg > 1e-14 * np.maximum(scale**2, 1e-300)
    b = np.where(ok[:, None], Bg / np.sqrt(np.where(ok, gBg, 1.0))[:, None], 0.0)
    A_bar = B + A - np.einsum("ni,nj->nij", b, b.conj())
    return b, project_psd(A_bar)


def project_psd(X: np.ndarray) -> np.ndarray:
    """Hermitian part of X with negative eigenvalues set to zero, (N, M, M).

    Above `nlp_isac.core.constants.LARGE_M` antennas the product V diag(w+) V^H is a BLAS
    matrix product (the einsum took 0.85 s a call at M = 1024); below, the einsum, whose
    rounding the stored results of the paper's sizes were made with."""
    H = 0.5 * (X + np.conj(np.swapaxes(X, -1, -2)))
    w, V = np.linalg.eigh(H)
    if np.all(w >= 0.0):
        return H
    if X.shape[-1] > LARGE_M:
        return (V * np.maximum(w, 0.0)[..., None, :]) @ np.conj(np.swapaxes(V, -1, -2))
    return np.einsum("nij,nj,nkj->nik", V, np.maximum(w, 0.0), V.conj())
