"""The linear-algebra kernels of the model: steering vectors, the Dirichlet kernel and the
per-slot quadratic forms, each written once.

The scalar kernels (`sinc`, `dirichlet_magnitude`, `dirichlet_parts`) take an ``ops``
namespace: `NUMPY` (the default) or `nlp_isac.symbolic.ops.CASADI` (CasADi SX), with ``sin``,
``cos``, ``sqrt``, ``where(cond, a, b)``, ``log2_1p(x) = log2(1 + x)`` (numpy:
``log2(1 + x)``; CasADi, which has no log2: ``log1p(x) / ln 2``) and ``stack(list)`` (rows
of values as one array: numpy ``np.stack``, CasADi ``vertcat``), so the NLP graphs and the
numpy model use the same algebra. The forms (`quad`, `beam_gain`, `covariance`) are numpy.

Conventions: the vertical half-wavelength ULA has ``Phi_o[m] = exp(j pi m kappa_o)``,
``kappa_o = cos(theta_o) = D / d_o``, ``m = 0 .. M-1``; two steering vectors have the inner
product ``Phi_i^H Phi_j = D_M(pi (kappa_j - kappa_i))`` with the Dirichlet kernel
``D_M(delta) = sum_{m<M} exp(j m delta) = exp(j (M-1) delta / 2) M sinc(M delta / 2) /
sinc(delta / 2)``, valid for ``|delta| < pi`` (docs/design/slot_algebra.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from nlp_isac.core.constants import LARGE_M

__all__ = ["NUMPY", "SINC_TAYLOR", "SINC_TAYLOR_RADIUS", "beam_gain", "covariance",
           "dirichlet_kernel", "dirichlet_magnitude", "dirichlet_parts", "outer", "quad", "sinc",
           "steering"]

#: ``sinc(y)`` uses its Taylor series for ``y^2 < SINC_TAYLOR_RADIUS^2``.
SINC_TAYLOR_RADIUS = 0.1
#: Taylor coefficients of sinc in y^2: 1 - y^2/3! + y^4/5! - y^6/7! + y^8/9! (truncation error
#: below 3e-18 for |y| < 0.1).
SINC_TAYLOR: tuple[float, ...] = tuple((-1.0) ** k / math.factorial(2 * k + 1) for k in range(5))

#: The numpy ``ops`` namespace of the kernels and of `nlp_isac.model.secrecy.slot_algebra`.
NUMPY = SimpleNamespace(sin=np.sin, cos=np.cos, sqrt=np.sqrt, where=np.where,
                        log2_1p=lambda x: np.log2(1.0 + x), stack=np.stack)


# --------------------------------------------------------------------------- steering
def steering(d_m: np.ndarray, altitude_m: float, antennas: int) -> np.ndarray:
    """Steering vector Phi_o of the vertical ULA: ``Phi[m] = exp(j pi m D / d)``.

    Parameters
    ----------
    d_m : (...,) float
        Distances, metres.
    altitude_m : float
    antennas : int

    Returns
    -------
    (..., M) complex
    """
    m = np.arange(antennas)
    phase = np.pi * np.multiply.outer(altitude_m / np.asarray(d_m, dtype=float), m)
    return np.exp(1j * phase)


# --------------------------------------------------------------------------- Dirichlet kernel
def sinc(y, ops=NUMPY):
    """``sin(y) / y`` (1 at y = 0), unnormalized, accurate to round-off for every y (its
    Taylor series near 0: no 0/0), for numpy arrays or CasADi expressions (``ops``)."""
    if ops is NUMPY:
        y = np.asarray(y, dtype=float)
    y2 = y * y
    small = y2 < SINC_TAYLOR_RADIUS**2
    series = 0
    for coef in reversed(SINC_TAYLOR):      # Horner in y^2
        series = series * y2 + coef
    safe = ops.where(small, 1.0, y)
    return ops.where(small, series, ops.sin(safe) / safe)


def dirichlet_magnitude(delta, M, ops=NUMPY):
    """The real amplitude ``M sinc(M delta / 2) / sinc(delta / 2)`` of the Dirichlet kernel
    (``D_M(delta) = exp(j (M-1) delta / 2)`` times it), ``|delta| < pi``; M may be symbolic."""
    return M * sinc(0.5 * M * delta, ops) / sinc(0.5 * delta, ops)


def dirichlet_parts(delta, M, ops=NUMPY):
    """``D_M(delta) = sum_{m<M} exp(j m delta)`` as (real, imaginary) parts, ``|delta| < pi``."""
    mag = dirichlet_magnitude(delta, M, ops)
    arg = 0.5 * (M - 1) * delta
    return mag * ops.cos(arg), mag * ops.sin(arg)


def dirichlet_kernel(delta: np.ndarray, M: int) -> np.ndarray:
    """``sum_{m=0}^{M-1} exp(j m delta)`` in closed form, for ``|delta| < pi``.

    Parameters
    ----------
    delta : array of float
        Phase differences ``pi (kappa_j - kappa_i)``, radians.
    M : int
        Number of antennas (>= 1).

    Returns
    -------
    complex array of delta's shape
    """
    delta = np.asarray(delta, dtype=float)
    return np.exp(0.5j * (M - 1) * delta) * dirichlet_magnitude(delta, M)


# --------------------------------------------------------------------------- per-slot forms
def quad(v: np.ndarray, X: np.ndarray | CovarianceFactor) -> np.ndarray:
    """Real quadratic form v^H X v per slot.

    Parameters
    ----------
    v : (N, M) complex
    X : (N, M, M) complex Hermitian, or a `CovarianceFactor` (then ``||V^H v||^2``)

    Returns
    -------
    (N,) float
    """
    if isinstance(X, CovarianceFactor):
        return quads((v[None],), X)[0][0]
    return np.real(np.einsum("ni,nij,nj->n", v.conj(), X, v))


@dataclass(frozen=True)
class CovarianceFactor:
    """A sensing covariance ``A = V V^H`` held by its factor V (N, M, R): what `quads` and
    `nlp_isac.model.secrecy.power_w` read without forming the (N, M, M) array."""

    V: np.ndarray

    def __getitem__(self, sel: slice | np.ndarray) -> CovarianceFactor:
        """The factor of the slots ``sel``."""
        return CovarianceFactor(self.V[sel])

    def scaled(self, s: np.ndarray) -> CovarianceFactor:
        """The factor of ``s[n] A[n]`` for s (N,) >= 0."""
        return CovarianceFactor(self.V * np.sqrt(s)[:, None, None])

    def dense(self) -> np.ndarray:
        """``A = V V^H``, (N, M, M) complex."""
        return self.V @ np.conj(np.swapaxes(self.V, -1, -2))


def quads(groups: tuple[np.ndarray, ...], X: np.ndarray | CovarianceFactor
          ) -> tuple[np.ndarray, ...]:
    """`quad` of every row of each group (rows, N, M) against X (N, M, M): a tuple of
    (rows, N) float. Above `nlp_isac.core.constants.LARGE_M` antennas in one pass over X
    (``X V`` by BLAS for all rows at once: X is read once, not once a row); at and below,
    row by row with `quad`, whose rounding the stored results were made with. For a
    `CovarianceFactor`, ``||V^H v||^2`` (O(M R) a row and slot)."""
    sizes = [v.shape[0] for v in groups]
    if isinstance(X, CovarianceFactor):
        W = np.einsum("nmr,knm->knr", X.V.conj(), np.concatenate(groups, axis=0))
        q = np.sum(np.abs(W) ** 2, axis=-1)                              # (rows, N)
        return tuple(np.split(q, np.cumsum(sizes)[:-1], axis=0))
    if X.shape[-1] <= LARGE_M:
        return tuple(np.stack([quad(v[k], X) for k in range(v.shape[0])]) for v in groups)
    V = np.ascontiguousarray(np.moveaxis(np.concatenate(groups, axis=0), 0, 2))  # (N, M, rows)
    q = np.real(np.sum(V.conj() * (X @ V), axis=1)).T                   # (rows, N)
    return tuple(np.split(q, np.cumsum(sizes)[:-1], axis=0))


def beam_gain(v: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|v^H b|^2 per slot, (N,) float, for v, b of shape (N, M)."""
    return np.abs(np.einsum("ni,ni->n", v.conj(), b)) ** 2


def outer(b: np.ndarray) -> np.ndarray:
    """The rank-one covariance b b^H per slot, (N, M, M) complex, for b (N, M)."""
    return np.einsum("ni,nj->nij", b, b.conj())


def covariance(b: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Transmit covariance E = b b^H + A_s, (N, M, M) complex (the paper's E[n])."""
    return outer(b) + A
