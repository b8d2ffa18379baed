"""Polishing IPOPT's point of the joint NLP: the sensing power that only the ``l_ii >= 0``
barrier kept open goes back to the beam, slot by slot (`barrier_residue_removed`).

Input: a design (rho, b, V) with ``A_s = V V^H``. Output: (b, A_s), at least as good and as
feasible in every slot (numpy only); A_s is dense (N, M, M) at and below
`nlp_isac.core.constants.LARGE_M` antennas and a `nlp_isac.core.covariance.CovarianceFactor`
(N, M, R) above.
"""

from __future__ import annotations

import numpy as np

from nlp_isac.core.constants import LARGE_M
from nlp_isac.core.result import beams
from nlp_isac.core.scenario import Scenario
from nlp_isac.model import kernels, secrecy, subspace

__all__ = ["barrier_residue_removed"]


def barrier_residue_removed(sc: Scenario, rho: np.ndarray, b: np.ndarray, V: np.ndarray, *,
                            caps: bool) -> tuple[np.ndarray, np.ndarray]:
    """(b, A_s) without the sensing directions that only the ``l_ii >= 0`` barrier kept open.

    IPOPT stops at a barrier parameter mu > 0, and a diagonal entry whose best value is 0 (no
    sensing power wanted along it) ends at ``l_ii^2 = mu / (2 g)``, g the marginal cost of
    sensing power there: a covariance of 1e-8 to 1e-6 P_max per slot that interferes with the
    user and takes power from the beam (3.5e-8 bps/Hz on average over 20 random M = 6
    instances, where the full form, whose diagonal is unbounded, reaches A_s = 0). Per slot,
    the candidates keep the top k eigen-directions of ``A_s[n] = V[n] V[n]^H``, k = 0 .. R - 1,
    and give the power of the others to the beam (b scaled so that ``||b||^2 + tr A_s`` is
    what it was); a slot takes the candidate of the highest secrecy rate among those that
    keep every one of its margins (13c), (13d) (with sensing security) and (13e) at least
    where it was (or >= 0), and keeps (b, V V^H) as they are when none is better. Slots are
    independent given the trajectory, so the result is at least as good and as feasible in
    every slot. With several users (b (N, K, M)) all beams are scaled by one factor and a
    candidate must also keep every user's secrecy rate in the slot at least where it was, so
    that both objectives ("sum", "min") can only grow.

    Parameters
    ----------
    rho : (N, 2) float
    b : (N, M) or (N, K, M) complex
        sqrt(W).
    V : (N, M, R) complex
        The factor of the sensing covariances, ``A_s = V V^H``, sqrt(W).

    Returns
    -------
    b : (N, M) or (N, K, M) complex
    A : (N, M, M) complex, or a CovarianceFactor (N, M, R) above ``LARGE_M`` antennas
        ``V V^H`` with the chosen slots replaced, the others as they were (a chosen slot's
        dropped columns zero in the factor).
    """
    U, sv, _ = np.linalg.svd(V, full_matrices=False)       # (N, M, R), (N, R) descending
    lam = sv ** 2
    users = np.ndim(b) == 3
    # above LARGE_M antennas the candidates are scored from their factors
    # (`kernels.CovarianceFactor`) and the chosen design is returned as its factor
    factored = V.shape[1] > LARGE_M
    A = kernels.CovarianceFactor(V) if factored else subspace.factor_covariance(V)
    beam = np.sum(np.abs(b) ** 2, axis=(1, 2) if users else 1)            # (N,) W
    total = beam + np.sum(lam, axis=1)

    def scores(bx: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-user secrecy rates (K, N) (one row for the point form) and margins."""
        # one evaluation for the margins and the rates (those of `secrecy.margins` and
        # `secrecy.user_secrecy_rates`, the same arithmetic: one pass over X, not two)
        v = secrecy.evaluate(sc, rho, beams(bx), X)
        rows = [v.target_margin, v.power_margin[None]] + (
            [v.eavesdropper_margin] if caps else [])
        return secrecy.secrecy_of(v.rate_u, v.rate_e), np.concatenate(rows, axis=0)

    per0, marg0 = scores(b, A)
    floor = np.minimum(marg0, 0.0)
    best_b, best_A, best = b.copy(), (V.copy() if factored else A.copy()), per0.copy()
    R = lam.shape[1]
    for k in range(R):
        if factored:     # the top k directions, the others' columns zero: (N, M, R)
            W = U * np.where(np.arange(R) < k, sv, 0.0)[:, None, :]
            X = kernels.CovarianceFactor(W)
        else:
            X = W = subspace.factor_covariance(U[:, :, :k] * sv[:, None, :k])
        # a slot without a beam (below 1e-12 P_max) keeps the freed power unused
        gain = np.sqrt(np.divide(total - np.sum(lam[:, :k], axis=1), beam,
                                 out=np.ones_like(beam), where=beam > 1e-12 * sc.p_max_w))
        bx = b * gain.reshape((-1,) + (1,) * (b.ndim - 1))
        per, marg = scores(bx, X)
        # every user's rate kept (the sum only counts if none drops); with one user this
        # is the rate raised
        take = (np.all(marg >= floor, axis=0) & np.all(per >= best, axis=0)
                & (np.sum(per, axis=0) > np.sum(best, axis=0)))
        best_b[take], best_A[take], best[:, take] = bx[take], W[take], per[:, take]
    return best_b, (kernels.CovarianceFactor(best_A) if factored else best_A)
