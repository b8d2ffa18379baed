"""The sensing covariance of a design, dense or held by its factor.

A design's ``A_s`` is either the dense array (N, M, M) complex, W, or a `CovarianceFactor`:
``A_s[n] = V[n] V[n]^H`` with V (N, M, R) complex, sqrt(W), the factor itself the one source
of truth (no dense copy is kept). Above `nlp_isac.core.constants.LARGE_M` antennas the joint
NLP's designs are factored (its decision variable is that factor, R small), at and below it
every design is dense. The functions here read either form without forming the (N, M, M)
array where the factor suffices; ``numpy.asarray`` of a factor forms it (N M^2 16 bytes).

Invariants: a factor is Hermitian PSD by construction; ``shape`` is that of the dense array.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["CovarianceFactor", "all_finite", "dense_slots", "factor_product", "has_nonzero",
           "same_covariance", "sensing_power_w"]


def factor_product(V: np.ndarray) -> np.ndarray:
    """``V V^H`` (..., M, M) of a factor V (..., M, R)."""
    return V @ np.conj(np.swapaxes(V, -1, -2))


@dataclass(frozen=True, eq=False)
class CovarianceFactor:
    """A sensing covariance ``A = V V^H`` held by its factor V (N, M, R) complex, sqrt(W).

    ``shape`` and ``ndim`` are those of the dense (N, M, M); ``A[index]`` (an index or
    slice of slots) forms the dense matrices of those slots only; ``numpy.asarray(A)`` forms
    every slot's. The model's forms (`nlp_isac.model.kernels.quad`, ``quads``, the power,
    the verifier) read V directly: ``h^H A h = ||V^H h||^2``, ``tr A = ||V||_F^2``.

    Raises
    ------
    ValueError
        For a V that is not 3-D.
    """

    V: np.ndarray

    def __post_init__(self) -> None:
        V = np.asarray(self.V)
        if V.ndim != 3:
            raise ValueError(f"a covariance factor V has shape (N, M, R), got {V.shape}")
        object.__setattr__(self, "V", V)

    @property
    def shape(self) -> tuple[int, int, int]:
        """(N, M, M): the shape of the covariance it stands for."""
        N, M, _ = self.V.shape
        return (N, M, M)

    @property
    def ndim(self) -> int:
        return 3

    @property
    def dtype(self) -> np.dtype:
        return np.result_type(self.V.dtype, np.complex128)

    @property
    def rank(self) -> int:
        """R, the factor's columns (an upper bound of the rank of every slot's A)."""
        return int(self.V.shape[2])

    @property
    def nbytes(self) -> int:
        return int(self.V.nbytes)

    def dense(self) -> np.ndarray:
        """The dense covariance V V^H (N, M, M) complex, W."""
        return factor_product(self.V)

    def scaled(self, s: np.ndarray) -> CovarianceFactor:
        """The factor of ``s[n] A[n]``, s (N,) >= 0."""
        return CovarianceFactor(self.V * np.sqrt(s)[:, None, None])

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        out = self.dense()
        return out if dtype is None else out.astype(dtype, copy=False)

    def __getitem__(self, index: Any) -> np.ndarray:
        """The dense covariance of the slots ``index`` (an int: (M, M); a slice: (n, M, M))."""
        if isinstance(index, tuple):
            raise TypeError("a CovarianceFactor is indexed by slots only (A[n], A[a:b])")
        return factor_product(self.V[index])

    def __len__(self) -> int:
        return int(self.V.shape[0])

    def __repr__(self) -> str:
        N, M, R = self.V.shape
        return f"CovarianceFactor(N={N}, M={M}, R={R})"


def all_finite(A: Any) -> bool:
    """Whether every entry of A (dense, or the factor of a `CovarianceFactor`) is finite."""
    return bool(np.all(np.isfinite(A.V if isinstance(A, CovarianceFactor) else A)))


def has_nonzero(A: Any) -> bool:
    """Whether A has a nonzero entry (a factor: a nonzero entry of V)."""
    return bool(np.any((A.V if isinstance(A, CovarianceFactor) else np.asarray(A)) != 0))


def dense_slots(A: Any, index: Any) -> np.ndarray:
    """The dense covariance of the slots ``index`` (int: (M, M); slice: (n, M, M)) of A,
    dense or factored (only those slots formed)."""
    return A[index] if isinstance(A, CovarianceFactor) else np.asarray(A)[index]


def sensing_power_w(A: Any) -> np.ndarray:
    """tr A_s per slot, (N,) float, W: ``||V[n]||_F^2`` for a factor."""
    if isinstance(A, CovarianceFactor):
        return np.sum(np.abs(A.V) ** 2, axis=(1, 2))
    return np.real(np.trace(A, axis1=-2, axis2=-1))


def same_covariance(a: Any, b: Any) -> bool:
    """Bit for bit the same covariance in the same form (two factors: the same V)."""
    fa, fb = isinstance(a, CovarianceFactor), isinstance(b, CovarianceFactor)
    if fa or fb:
        return fa and fb and np.array_equal(a.V, b.V)
    return bool(np.array_equal(np.asarray(a), np.asarray(b)))
