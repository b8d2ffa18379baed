"""The independent verifier: a design re-checked from its arrays alone.

`verify` recomputes every constraint of (P1) and the objective with the numpy model
(`nlp_isac.model.secrecy`, the rigorous disk bounds of `nlp_isac.model.uncertainty`, the
flight energy of `nlp_isac.model.energy`); it imports no solver, no step and no method
(an import-linter contract in pyproject.toml says so), so a solver's error cannot hide in it.

A design's sensing covariance is dense (N, M, M) or a
`nlp_isac.core.covariance.CovarianceFactor` (A_s = V V^H, V (N, M, R); the joint NLP's form
above `nlp_isac.core.constants.LARGE_M` antennas). A factored design is checked from V alone:
it is Hermitian PSD by construction (so its PSD test is exact: the least eigenvalue is >= 0,
reported as the bound 0), every quadratic form h^H A_s h is ||V^H h||^2 and the power
tr A_s is ||V||_F^2, so nothing is M x M.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass

import numpy as np

from nlp_isac.core.constants import LARGE_M
from nlp_isac.core.covariance import CovarianceFactor, all_finite
from nlp_isac.core.result import DEPRECATED_RATE_NAME, VERIFY_RTOL, beams
from nlp_isac.core.scenario import Scenario
from nlp_isac.model import nodes, secrecy, subspace

__all__ = ["Verification", "min_eigenvalue_bound", "verify"]

#: Up to this many antennas the PSD check computes every eigenvalue (LAPACK); above, a
#: certified lower bound from the steering subspace or a low-rank sketch
#: (`min_eigenvalue_bound`).
EXACT_EIGEN_MAX_M = LARGE_M
#: Columns of the sketch's seeded Gaussian test matrix.
SKETCH_COLUMNS = 48


@dataclass(frozen=True)
class Verification:
    """What the verifier recomputed from the arrays.

    Attributes
    ----------
    ok : bool
    reasons : tuple of str
        Human-readable violations (empty when ``ok``).
    objective : float
        Recomputed objective, bps/Hz (`nlp_isac.model.secrecy.objective_value`; K = 1:
        (1/N) sum [R_u - R_e]^+), as `nlp_isac.core.result.Result.objective`;
        ``avg_secrecy_rate_bps_hz`` is a deprecated alias.
    secrecy_rate_bps_hz : (N,) float
        Per slot sum_k R_k[n].
    worst : dict
        Most negative scaled margin per constraint family.
    user_secrecy_rate_bps_hz : (N, K) float
        Per slot and user R_k[n] = [R_k - max_e R_{e,k}]^+.
    """

    ok: bool
    reasons: tuple[str, ...]
    objective: float
    secrecy_rate_bps_hz: np.ndarray
    worst: dict[str, float]
    user_secrecy_rate_bps_hz: np.ndarray = dataclasses.field(
        default_factory=lambda: np.zeros((0, 0)))

    @property
    def avg_secrecy_rate_bps_hz(self) -> float:
        """Deprecated alias of `objective`."""
        warnings.warn(DEPRECATED_RATE_NAME.format(type(self).__name__), DeprecationWarning,
                      stacklevel=2)
        return self.objective


def min_eigenvalue_bound(H: np.ndarray, tol: float, basis: np.ndarray | None = None
                         ) -> float:
    """A lower bound of the least eigenvalue of the Hermitian matrices ``H`` (N, M, M) over
    the slots, in their unit: exact (`numpy.linalg.eigvalsh`) up to `EXACT_EIGEN_MAX_M`.

    Above, per slot, with Q (M, p) orthonormal, P = Q Q^H and T = Q^H H Q: PHP has the
    eigenvalues of T and M - p zeros, and by Weyl's inequality

        lambda_min(H) >= min(lambda_min(T), 0) - ||H - PHP||_F,

    a bound that costs O(M^2 p) instead of the O(M^3) of every eigenvalue. Q is first
    ``basis[n]`` (N, M, r), when given: the steering vectors of the nodes, so an H in their
    span (``H = PHP``, the residual at round-off) is certified exactly by the r x r T; then
    an orthonormal basis of H Omega (Omega (M, p) a Gaussian test matrix of a fixed seed,
    p = `SKETCH_COLUMNS`), within round-off of lambda_min for an H of rank below p. A slot
    whose bound falls below ``-tol`` under both (no certificate) is computed exactly, so a
    design is refused only on its exact least eigenvalue; the same input gives the same
    bound on every run (the seed is fixed).
    """
    N, M = H.shape[0], H.shape[-1]
    if M <= EXACT_EIGEN_MAX_M or N == 0:
        return float(np.min(np.linalg.eigvalsh(H))) if N else float("inf")
    omega = _test_matrix(M)
    return min(_slot_bound(h, tol, None if basis is None else basis[n], omega)
               for n, h in enumerate(H))


def _test_matrix(M: int) -> np.ndarray:
    """The sketch's Gaussian test matrix (M, `SKETCH_COLUMNS`), of a fixed seed."""
    rng = np.random.default_rng(20261222)
    return (rng.standard_normal((M, SKETCH_COLUMNS))
            + 1j * rng.standard_normal((M, SKETCH_COLUMNS)))


def _slot_bound(h: np.ndarray, tol: float, q: np.ndarray | None, omega: np.ndarray
                ) -> float:
    """`min_eigenvalue_bound` of one Hermitian h (M, M): the steering basis q (M, r) or
    None, then the sketch, then every eigenvalue."""
    bound = -np.inf if q is None else _weyl_bound(h, q)
    if bound < -tol:
        bound = _weyl_bound(h, np.linalg.qr(h @ omega)[0])
    if bound < -tol:
        bound = float(np.min(np.linalg.eigvalsh(h)))
    return bound


def _weyl_bound(h: np.ndarray, Q: np.ndarray, out: np.ndarray | None = None) -> float:
    """``min(lambda_min(Q^H h Q), 0) - ||h - Q Q^H h Q Q^H||_F`` of one Hermitian h (M, M)
    and an orthonormal Q (M, p) (`min_eigenvalue_bound`); ``out``: an (M, M) complex
    buffer for the residual (no temporaries of that size)."""
    T = Q.conj().T @ (h @ Q)                                             # (p, p)
    if out is None:
        residual = float(np.linalg.norm(h - (Q @ T) @ Q.conj().T))
    else:
        np.matmul(Q @ T, Q.conj().T, out=out)
        np.subtract(h, out, out=out)
        residual = float(np.sqrt(np.vdot(out, out).real))
    return min(float(np.min(np.linalg.eigvalsh(0.5 * (T + T.conj().T)))), 0.0) - residual


def verify(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray | CovarianceFactor, *,
           caps: bool = True, rtol: float = VERIFY_RTOL) -> Verification:
    """Re-check a design from its arrays alone.

    Checks shapes and finiteness, the end points (1), the speed limit (2), every target's
    floor (13c), every eavesdropper's cap (13d) at every position of its error disk (by the
    rigorous between-sample bound of `nlp_isac.model.uncertainty`; unless ``caps`` is
    False), the power budget (13e), the flight-energy budget (when the scenario sets one),
    that every A_s[n] is Hermitian PSD, and recomputes the worst-case secrecy rates (every
    eavesdropper, every position of its disk). Each constraint is scaled by its threshold and
    must hold to relative ``rtol``.

    Parameters
    ----------
    rho : (N, 2) float
    b : (N, K, M) complex
        One vector per slot and user: each B_k[n] = b_k b_k^H is rank one by construction;
        a (N, M) array is the beam of a single-user scenario's user.
    A : (N, M, M) complex, or a `CovarianceFactor` of V (N, M, R)
        A factor is PSD by construction (module text): its ``worst["psd"]`` is 0.
    """
    N, M, K = sc.slots, sc.antennas, sc.n_users
    rho = np.asarray(rho)
    b = np.asarray(b)
    b = beams(b) if b.ndim == 2 and K == 1 else b
    A = A if isinstance(A, CovarianceFactor) else np.asarray(A)
    shapes = {"trajectory": (rho.shape, (N, 2)), "b": (b.shape, (N, K, M)),
              "A_s": (A.shape, (N, M, M))}
    bad = [f"{k} has shape {s}, expected {e}" for k, (s, e) in shapes.items() if s != e]
    if bad:
        return Verification(False, tuple(bad), float("nan"), np.full(N, np.nan), {})
    if not (np.all(np.isfinite(rho)) and np.all(np.isfinite(b)) and all_finite(A)):
        return Verification(False, ("non-finite entries",), float("nan"), np.full(N, np.nan), {})
    with np.errstate(all="ignore"):  # a non-finite quantity is a reason below, not a warning
        return _check(sc, rho, b, A, caps, rtol)


def _check(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray | CovarianceFactor,
           caps: bool, rtol: float) -> Verification:
    """`verify` on arrays of the right shapes and finite entries."""
    N = sc.slots
    reasons: list[str] = []
    values = secrecy.evaluate(sc, rho, b, A)      # once: the margins and the rates
    mg = secrecy.margins_of(sc, rho, values)
    worst = {
        "endpoints": mg.endpoints,
        "speed": float(mg.speed.min()),
        "target": float(mg.target.min()),
        "power": float(mg.power.min()),
    }
    if caps:
        worst["eavesdropper"] = float(mg.eavesdropper.min())
    if sc.energy_budget_j is not None:
        worst["energy"] = mg.energy
    # end points are equalities: allow rtol of a slot's displacement
    for name, value in worst.items():
        if value < -rtol:
            family = np.asarray(getattr(mg, name))
            slots = np.unique(np.nonzero(family < -rtol)[-1]) + 1 if family.ndim else []
            where = f" at slots {list(map(int, slots[:6]))}" if len(slots) else ""
            rows = ""
            if family.ndim == 2 and family.shape[0] > 1:  # numbered 1.. as the slots
                bad_rows = np.unique(np.nonzero(family < -rtol)[0]) + 1
                rows = f" ({name}s {list(map(int, bad_rows[:6]))})"
            reasons.append(f"{name} constraint violated by {-value:.3g} (relative){where}"
                           f"{rows}")
    scale = max(sc.p_max_w, 1e-300)
    herm, lam_min = _psd_check(sc, rho, A, rtol * scale)
    if herm > rtol * scale:
        reasons.append(f"A_s not Hermitian (max asymmetry {herm:.3g} W)")
    worst["psd"] = lam_min / scale
    if lam_min < -rtol * scale:
        reasons.append(f"A_s not PSD (min eigenvalue {lam_min:.3g} W)")
    per_user = secrecy.secrecy_of(values.rate_u, values.rate_e)       # (K, N)
    rs = np.sum(per_user, axis=0)
    reasons += _non_finite(mg, worst, rs, caps, sc.energy_budget_j is not None)
    if reasons and not np.all(np.isfinite(rs)):
        return Verification(False, tuple(reasons), float("nan"), np.full(N, np.nan), worst,
                            per_user.T)
    return Verification(not reasons, tuple(reasons), secrecy.objective_value(sc, per_user),
                        rs, worst, per_user.T)


def _psd_check(sc: Scenario, rho: np.ndarray, A: np.ndarray | CovarianceFactor, tol: float
               ) -> tuple[float, float]:
    """(the largest |A - A^H| entry, `min_eigenvalue_bound` of the Hermitian part), W.

    A `CovarianceFactor` V V^H is Hermitian PSD by construction: (0, 0), nothing computed.
    Above `EXACT_EIGEN_MAX_M` antennas slot by slot (no (N, M, M) temporaries), the bound
    first from an orthonormal basis of the steering vectors of every user, target and
    eavesdropper (at its estimate) along rho: a design of the steering subspace is certified
    by its r x r coordinates.
    """
    if isinstance(A, CovarianceFactor):
        return 0.0, 0.0
    if sc.antennas <= EXACT_EIGEN_MAX_M:
        herm = float(np.max(np.abs(A - np.conj(np.swapaxes(A, -1, -2)))))
        return herm, min_eigenvalue_bound(0.5 * (A + np.conj(np.swapaxes(A, -1, -2))), tol)
    basis = subspace.orthonormal_basis(np.moveaxis(nodes.nodes(sc, rho).phi, 0, 2))
    omega = _test_matrix(sc.antennas)
    herm, least = 0.0, float("inf")
    M = sc.antennas
    d, work, size = (np.empty((M, M), complex), np.empty((M, M), complex),
                     np.empty((M, M)))                     # buffers reused slot by slot
    for n, a in enumerate(A):
        np.subtract(a, np.conjugate(a.T, out=d), out=d)                 # a - a^H
        herm = max(herm, float(np.max(np.abs(d, out=size))))
        # the steering bound from a itself: Q^H h Q is the Hermitian part of Q^H a Q, and
        # h - Q Q^H h Q Q^H is that of a - Q Q^H a Q Q^H, whose norm is no smaller
        bound = _weyl_bound(a, basis[n], work)
        if bound < -tol:
            bound = _slot_bound(a - 0.5 * d, tol, None, omega)
        least = min(least, bound)
    return herm, least


def _non_finite(mg: secrecy.Margins, worst: dict[str, float], rs: np.ndarray,
                caps: bool, energy: bool) -> list[str]:
    """A reason per recomputed family (margins, the PSD test, the secrecy rates) holding a
    non-finite value: a comparison with NaN is false, so such a design would pass."""
    families = ["endpoints", "speed", "target", "power"] + (
        ["eavesdropper"] if caps else []) + (["energy"] if energy else [])
    out = [f"{name} margin is not finite (recomputed)" for name in families
           if not np.all(np.isfinite(np.asarray(getattr(mg, name), dtype=float)))]
    if not np.isfinite(worst.get("psd", 0.0)):
        out.append("A_s eigenvalues are not finite (recomputed)")
    if not np.all(np.isfinite(rs)):
        slots = np.flatnonzero(~np.isfinite(rs)) + 1
        out.append(f"secrecy rate is not finite at slots {list(map(int, slots[:6]))} "
                   "(an SINR out of range: noise below what the arrays resolve)")
    return out
