"""The steering subspace: span{Phi_u, Phi_t, Phi_e} per slot, its closed-form Gram matrix and
the maps between M-dimensional designs and their coordinates in it.

Why the subspace is exact
-------------------------
Every quantity of (P1) - the SINRs (`eq:secrecy_rate_from_UAV_to_user`), the beampatterns
(13c), (13d) - is a quadratic form ``Phi_o^H b``, ``Phi_o^H A_s Phi_o`` in the three steering
vectors ``Phi_o = Phi(rho, s_o)``, ``o in {u, t, e}``, and the power (13e) is
``||b||^2 + tr A_s``. With P the orthogonal projector onto ``span{Phi_u, Phi_t, Phi_e}``,
``b -> P b`` and ``A_s -> P A_s P`` keep every form and do not raise the power. So nothing is
lost by designing ``b = Phi T c`` and ``A_s = Phi T S T^H Phi^H`` with ``Phi = [Phi_u Phi_t
Phi_e]`` (M x 3), a fixed 3 x r coordinate map T and ``c in C^r``, ``S = L L^H`` (r x r).

Closed-form Gram matrix
-----------------------
``Phi_o[m] = exp(j pi m kappa_o)``, ``kappa_o = cos(theta_o) = D / d_o`` (`nlp_isac.model`), so

    G_ij = Phi_i^H Phi_j = sum_{m=0}^{M-1} exp(j m delta),  delta = pi (kappa_j - kappa_i),
         = exp(j (M-1) delta / 2) M sinc(M delta / 2) / sinc(delta / 2)   (Dirichlet kernel)

with ``sinc(y) = sin(y) / y``. Since ``kappa in (0, 1]``, ``|delta / 2| < pi / 2`` and the
denominator ``sinc(delta / 2) >= 2 / pi`` never vanishes; ``sinc`` itself is evaluated by its
Taylor series for ``|y| < SINC_TAYLOR_RADIUS`` (no 0/0 at coinciding nodes). The same formula
is built in CasADi by `nlp_isac.casadi_model` (M a parameter), so the NLP graph does not grow
with M.

Degenerate geometry
-------------------
Where two nodes are (nearly) equidistant from the UAV their steering vectors (nearly)
coincide and G is (nearly) singular; for M < 3 it is singular everywhere. `coordinate_map`
whitens G at a reference trajectory: ``T = U_r diag(lambda_r)^{-1/2}`` over the eigenpairs with
``lambda >= rtol lambda_max``, so that the basis ``B = Phi T`` is orthonormal at the reference
(``B^H B = I_r``) and its unused columns are zero. The per-slot rank r (1..3) is returned so
the NLP can fix the unused coordinates.
"""

from __future__ import annotations

import math

import numpy as np

from nlp_isac import model
from nlp_isac.scenario import Scenario

__all__ = [
    "AUTO_FULL_MAX_ANTENNAS",
    "BASIS_RTOL",
    "SINC_TAYLOR_RADIUS",
    "SINC_TAYLOR",
    "coordinate_map",
    "dirichlet_kernel",
    "from_coordinates",
    "gram",
    "orthonormal_basis",
    "sinc",
    "steering_cosines",
    "steering_matrix",
    "to_coordinates",
    "trajectory_map",
]

#: The joint NLP and the IPOPT trajectory step keep the full M-dimensional form up to this many
#: antennas by default (``parameterization="auto"``): at M <= 4 it has at most 24 real
#: variables per slot against the subspace's 15, and on the benchmark
#: (`scripts/bench_scale.py`) it needs fewer IPOPT iterations and less time.
AUTO_FULL_MAX_ANTENNAS = 4
#: Relative eigenvalue floor of G below which a direction is dropped from the basis.
BASIS_RTOL = 1e-8
#: ``sinc(y)`` uses its Taylor series for ``y^2 < SINC_TAYLOR_RADIUS^2``.
SINC_TAYLOR_RADIUS = 0.1
#: Taylor coefficients of sinc in y^2: 1 - y^2/3! + y^4/5! - y^6/7! + y^8/9! (truncation error
#: below 3e-18 for |y| < 0.1).
SINC_TAYLOR: tuple[float, ...] = tuple((-1.0) ** k / math.factorial(2 * k + 1) for k in range(5))


# --------------------------------------------------------------------------- the kernel
def sinc(y: np.ndarray) -> np.ndarray:
    """``sin(y) / y`` (1 at y = 0), unnormalized, accurate to round-off for every y."""
    y = np.asarray(y, dtype=float)
    y2 = y * y
    small = y2 < SINC_TAYLOR_RADIUS**2
    series = np.polynomial.polynomial.polyval(y2, SINC_TAYLOR)
    safe = np.where(small, 1.0, y)
    return np.where(small, series, np.sin(safe) / safe)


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
    mag = M * sinc(0.5 * M * delta) / sinc(0.5 * delta)
    return np.exp(0.5j * (M - 1) * delta) * mag


def steering_cosines(sc: Scenario, rho: np.ndarray) -> np.ndarray:
    """``kappa_o = D / d_o`` of the user, target and eavesdropper, (N, 3), dimensionless."""
    rho = np.asarray(rho, dtype=float)
    D = sc.altitude_m
    d = [model.distance_m(rho, node, D) for node in (sc.user_m, sc.target_m, sc.eavesdropper_m)]
    return D / np.stack(d, axis=-1)


def gram(kappa: np.ndarray, M: int) -> np.ndarray:
    """Closed-form Gram matrix ``G = Phi^H Phi`` of the steering vectors, (..., K, K) complex.

    Parameters
    ----------
    kappa : (..., K) float
        ``cos(theta_o)`` of K nodes (the columns of Phi).
    M : int
        Number of antennas.
    """
    kappa = np.asarray(kappa, dtype=float)
    delta = math.pi * (kappa[..., None, :] - kappa[..., :, None])   # [i, j] = pi(k_j - k_i)
    return dirichlet_kernel(delta, int(M))


def steering_matrix(sc: Scenario, rho: np.ndarray) -> np.ndarray:
    """Explicit ``Phi = [Phi_u Phi_t Phi_e]`` per slot, (N, M, 3) complex."""
    kappa = steering_cosines(sc, rho)
    m = np.arange(sc.antennas)
    return np.exp(1j * math.pi * m[None, :, None] * kappa[:, None, :])


def orthonormal_basis(phi: np.ndarray) -> np.ndarray:
    """An orthonormal basis Q (N, M, 3) whose span contains the columns of phi (N, M, 3).

    (QR; for the SDP of the beamforming step, where the steering vectors are fixed.)
    """
    Q, _ = np.linalg.qr(np.asarray(phi, dtype=complex))
    return Q


# --------------------------------------------------------------------------- coordinates
def coordinate_map(G: np.ndarray, rtol: float = BASIS_RTOL) -> tuple[np.ndarray, np.ndarray]:
    """Whitening coordinate map T with ``T^H G T = I_r`` on the kept directions.

    Parameters
    ----------
    G : (N, 3, 3) complex
        Gram matrices at the reference trajectory.
    rtol : float
        Eigenvalues below ``rtol * lambda_max`` (per slot) are dropped.

    Returns
    -------
    T : (N, 3, 3) complex
        Columns ``u_k / sqrt(lambda_k)`` in decreasing order of lambda, zero for dropped k.
    rank : (N,) int
        Number of kept directions per slot (1 .. 3).
    """
    H = 0.5 * (G + np.conj(np.swapaxes(G, -1, -2)))
    lam, U = np.linalg.eigh(H)
    lam, U = lam[:, ::-1], U[:, :, ::-1]
    keep = lam >= rtol * lam[:, :1]
    scale = np.where(keep, 1.0 / np.sqrt(np.where(keep, lam, 1.0)), 0.0)
    return U * scale[:, None, :], keep.sum(axis=1)


def trajectory_map(sc: Scenario, rho: np.ndarray, rtol: float = BASIS_RTOL
                   ) -> tuple[np.ndarray, np.ndarray]:
    """`coordinate_map` of the closed-form Gram matrices along trajectory rho (N, 2)."""
    return coordinate_map(gram(steering_cosines(sc, rho), sc.antennas), rtol)


def to_coordinates(B: np.ndarray, b: np.ndarray, A: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates of the projected design in an orthonormal basis B (N, M, r).

    ``c = B^H b`` (N, r) and ``S = B^H A B`` (N, r, r): ``B c = P b`` and ``B S B^H = P A P``
    with P the projector onto span(B) (zero columns of B give zero coordinates).
    """
    Bh = np.conj(np.swapaxes(B, -1, -2))
    return np.einsum("nkm,nm->nk", Bh, b), Bh @ A @ B


def from_coordinates(B: np.ndarray, c: np.ndarray, L: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """``b = B c`` (N, M) and ``A_s = (B L)(B L)^H`` (N, M, M) of c (N, r), L (N, r, r)."""
    b = np.einsum("nmk,nk->nm", B, c)
    V = B @ L
    return b, V @ np.conj(np.swapaxes(V, -1, -2))
