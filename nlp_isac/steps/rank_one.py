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
from nlp_isac.model import subspace

__all__ = ["SPAN_RTOL", "coordinate_recovery", "project_psd", "rank_one_recovery"]

#: A Hermitian PSD X lies in span(Q) when ``tr X - tr Q^H X Q`` (``= tr (I-P) X (I-P)``,
#: P = Q Q^H, zero exactly then) is at most this fraction of ``tr X`` (`rank_one_recovery`).
SPAN_RTOL = 1e-12


def rank_one_recovery(B: np.ndarray, A: np.ndarray, h_u: np.ndarray,
                      basis: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rank-one recovery of Lemma 1 (eqs. (20)-(22)).

    ``b = B g_u / sqrt(g_u^H B g_u)``, ``A_bar = B + A - b b^H``. The transmit covariance
    ``B + A`` is unchanged; ``g_e^H b b^H g_e <= g_e^H B g_e`` (Cauchy-Schwarz), so the
    eavesdropper's rate can only drop.

    Parameters
    ----------
    B, A : (N, M, M) complex Hermitian PSD
    h_u : (N, M) complex
        User channel (any positive scaling of g_u).
    basis : (N, M, r) complex, optional
        An orthonormal basis Q whose span holds h_u (the SDR's steering subspace,
        `nlp_isac.steps.sdr.subspace_basis`). Above `nlp_isac.core.constants.LARGE_M`
        antennas, the slots whose B and A lie in span(Q) (trace test, `SPAN_RTOL`) are
        recovered from their coordinates ``Q^H B Q``, ``Q^H A Q``, ``Q^H h_u`` and lifted
        back: ``Q Z Q^H`` has the eigenvalues of Z and M - r zeros and its PSD projection
        is ``Q proj(Z) Q^H``, so this is the same recovery with r x r eigendecompositions
        instead of M x M (O(M^2 r) a slot, not O(M^3)); other slots, and every slot at and
        below LARGE_M antennas, take the M x M form.

    Returns
    -------
    b : (N, M) complex
        Zero where ``g_u^H B g_u`` is below round-off (B numerically zero or orthogonal to
        g_u).
    A_bar : (N, M, M) complex, Hermitian PSD (tiny negative eigenvalues from round-off are
        clipped).
    """
    if basis is not None and B.shape[-1] > LARGE_M:
        return _recovered_in_span(B, A, h_u, basis)
    Bg = np.einsum("nij,nj->ni", B, h_u)
    gBg = np.real(np.einsum("ni,ni->n", h_u.conj(), Bg))
    scale = np.sqrt(np.maximum(np.real(np.trace(B, axis1=1, axis2=2)), 0.0)) * np.linalg.norm(
        h_u, axis=1)
    ok = gBg > 1e-14 * np.maximum(scale**2, 1e-300)
    b = np.where(ok[:, None], Bg / np.sqrt(np.where(ok, gBg, 1.0))[:, None], 0.0)
    A_bar = B + A - np.einsum("ni,nj->nij", b, b.conj())
    return b, project_psd(A_bar)


def _recovered_in_span(B: np.ndarray, A: np.ndarray, h_u: np.ndarray, Q: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """`rank_one_recovery` with a basis above LARGE_M antennas (its docstring)."""
    ZB, ZA = subspace.compressed(Q, B), subspace.compressed(Q, A)
    inside = _in_span(B, ZB) & _in_span(A, ZA)
    b, A_bar = coordinate_recovery(ZB, ZA, h_u, Q)
    if not np.all(inside):
        out = ~inside
        b[out], A_bar[out] = rank_one_recovery(B[out], A[out], h_u[out])
    return b, A_bar


def coordinate_recovery(ZB: np.ndarray, ZA: np.ndarray, h_u: np.ndarray, Q: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
    """`rank_one_recovery` of ``Q ZB Q^H``, ``Q ZA Q^H`` from the coordinates ZB, ZA
    (N, r, r) in an orthonormal basis Q (N, M, r) whose span holds h_u (N, M): the recovery
    of the coordinates (r x r) with ``Q^H h_u``, lifted back: (b (N, M), A_bar (N, M, M))."""
    c, Z = rank_one_recovery(ZB, ZA, np.einsum("nmr,nm->nr", Q.conj(), h_u))
    return np.einsum("nmr,nr->nm", Q, c), subspace.lifted(Q, Z)


def _in_span(X: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """Per slot, whether the Hermitian PSD X (N, M, M) lies in span(Q) given its coordinates
    ``Z = Q^H X Q``: ``tr X - tr Z = tr (I-P) X (I-P) >= 0`` vanishes exactly when it does
    (`SPAN_RTOL`), (N,) bool."""
    t = np.real(np.trace(X, axis1=1, axis2=2))
    return t - np.real(np.trace(Z, axis1=1, axis2=2)) <= SPAN_RTOL * np.maximum(t, 0.0)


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
