"""The steering subspace: the span of every steering vector per slot, its closed-form Gram
matrix and the maps between M-dimensional designs and their coordinates in it.

Every quantity of (P1) is a quadratic form in the steering vectors of the nodes, so designs
``b = Phi T c``, ``A_s = Phi T S T^H Phi^H`` lose nothing (``Phi = [Phi_u Phi_t... Phi_e...]``,
M x K, disk samples included). The Gram matrix ``G_ij = Phi_i^H Phi_j`` is the Dirichlet
kernel of ``pi (kappa_j - kappa_i)`` (`nlp_isac.model.kernels`), so the NLP graphs
(`nlp_isac.symbolic`) do not grow with M. `coordinate_map` whitens G at a reference trajectory
(per-slot rank r), `orthonormalized` re-orthonormalizes at the decision point (Cholesky), and
`tangent_map` fixes a basis of steering vectors and their derivatives in kappa at a reference.

The node structure the graphs are built for (`NodeShape`) and the disk-sample distances are
in `nlp_isac.model.nodes`.
docs/design/subspace.md gives why the subspace is exact and the degenerate cases.
"""

from __future__ import annotations

import math

import numpy as np

from nlp_isac.core.constants import BASIS_RTOL
from nlp_isac.core.scenario import Scenario
from nlp_isac.model import kernels, nodes
from nlp_isac.model.nodes import PAPER_SHAPE, NodeShape, sample_distances

__all__ = [
    "flat_samples",
    "steering_distances",
    "AUTO_FULL_MAX_ANTENNAS",
    "BASIS_RTOL",
    "CHOLESKY_PIVOT_FLOOR",
    "compressed",
    "coordinate_map",
    "factor_covariance",
    "factor_from_coordinates",
    "from_coordinates",
    "gram",
    "lifted",
    "orthonormal_basis",
    "orthonormalized",
    "steering_cosines",
    "steering_matrix",
    "to_coordinates",
    "trajectory_map",
    "tangent_basis",
    "tangent_generators",
    "tangent_map",
]

#: The IPOPT trajectory step keeps the full M-dimensional form up to this many antennas by
#: default (``parameterization="auto"``): at M <= 4 it has at most 24 real variables per slot
#: against the subspace's 15, and on the benchmark
#: (`scripts/bench_scale.py`, paper scenario from ``ao``) it is as fast (0.080 s against
#: 0.093 s at M = 4, N = 24).
AUTO_FULL_MAX_ANTENNAS = 4
#: Floor of the Cholesky pivots in `orthonormalized` (and the NLP graph): the basis is
#: orthonormal at the reference, so the pivots are O(1) there; they vanish only where the UAV
#: has moved onto a coincidence of two kept steering directions.
CHOLESKY_PIVOT_FLOOR = 1e-14
def flat_samples(shape: NodeShape, samples: np.ndarray | None, N: int) -> np.ndarray:
    """The per-slot sample input ``s`` of the CasADi functions, (n_samples, N).

    Parameters
    ----------
    shape : NodeShape
    samples : (J, N, S) float or None
        Disk samples per eavesdropper and slot; only the eavesdroppers with a disk
        (``shape.samples[j] > 0``) are read, their first ``shape.samples[j]`` entries.
    N : int
    """
    if shape.n_samples == 0:
        return np.zeros((0, N))
    s = np.asarray(samples, dtype=float)
    if s.ndim != 3 or s.shape[:2] != (shape.eavesdroppers, N):
        raise ValueError(f"samples must have shape (J, N, S) = ({shape.eavesdroppers}, {N}, S), "
                         f"got {s.shape}")
    rows = [s[j, :, :S].T for j, S in enumerate(shape.samples) if S > 0]
    return np.vstack(rows)


def steering_distances(sc: Scenario, rho: np.ndarray, shape: NodeShape = PAPER_SHAPE,
                       samples: np.ndarray | None = None) -> np.ndarray:
    """Distances of every steering node of ``shape`` (its users, targets, eavesdropper rows:
    the estimate, or its disk samples), (N, K) metres, as the CasADi graphs compute them."""
    rho = np.asarray(rho, dtype=float)
    D = sc.altitude_m
    cols = [nodes.distance_m(rho, u, D) for u in sc.users[:shape.users]]
    cols += [nodes.distance_m(rho, t, D) for t in sc.targets]
    ev = sc.eavesdroppers
    disk = None if shape.n_samples == 0 else sample_distances(sc, rho, samples)
    for j, S in enumerate(shape.samples):
        if S == 0:
            cols.append(nodes.distance_m(rho, ev[j], D))
        else:
            cols += [disk[j, :, k] for k in range(S)]
    return np.stack(cols, axis=-1)


def steering_cosines(sc: Scenario, rho: np.ndarray, shape: NodeShape = PAPER_SHAPE,
                     samples: np.ndarray | None = None) -> np.ndarray:
    """``kappa_o = D / d_o`` of every steering node (`steering_distances`), (N, K),
    dimensionless (the paper's nodes: user, target, eavesdropper)."""
    return sc.altitude_m / steering_distances(sc, rho, shape, samples)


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
    return kernels.dirichlet_kernel(delta, int(M))


def steering_matrix(sc: Scenario, rho: np.ndarray, shape: NodeShape = PAPER_SHAPE,
                    samples: np.ndarray | None = None) -> np.ndarray:
    """Explicit ``Phi = [Phi_u Phi_t... Phi_e...]`` per slot, (N, M, K) complex."""
    kappa = steering_cosines(sc, rho, shape, samples)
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
    G : (N, K, K) complex
        Gram matrices at the reference trajectory.
    rtol : float
        Eigenvalues below ``rtol * lambda_max`` (per slot) are dropped.

    Returns
    -------
    T : (N, K, K) complex
        Columns ``u_k / sqrt(lambda_k)`` in decreasing order of lambda, zero for dropped k.
    rank : (N,) int
        Number of kept directions per slot (1 .. K; at most M, the rank of Phi).
    """
    H = 0.5 * (G + np.conj(np.swapaxes(G, -1, -2)))
    lam, U = np.linalg.eigh(H)
    lam, U = lam[:, ::-1], U[:, :, ::-1]
    keep = lam >= rtol * lam[:, :1]
    scale = np.where(keep, 1.0 / np.sqrt(np.where(keep, lam, 1.0)), 0.0)
    return U * scale[:, None, :], keep.sum(axis=1)


def trajectory_map(sc: Scenario, rho: np.ndarray, rtol: float = BASIS_RTOL,
                   shape: NodeShape = PAPER_SHAPE, samples: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """`coordinate_map` of the closed-form Gram matrices of every steering node of ``shape``
    along trajectory rho (N, 2): (N, K, K) and the rank per slot (at most min(K, M))."""
    return coordinate_map(gram(steering_cosines(sc, rho, shape, samples), sc.antennas), rtol)


def tangent_generators(kappa: np.ndarray, M: int) -> np.ndarray:
    """The generators ``[Phi_1 .. Phi_K, dPhi_1/dkappa .. dPhi_K/dkappa]`` of the tangent
    basis, explicitly, (N, M, 2K) complex.

    Parameters
    ----------
    kappa : (N, K) float
        ``cos(theta_k)`` of the K steering nodes at the reference positions.
    M : int
        Antennas. ``Phi_k[m] = exp(j pi m kappa_k)``, ``dPhi_k/dkappa [m] = j pi m Phi_k[m]``.
    """
    m = np.arange(int(M), dtype=float)[None, :, None]
    phi = np.exp(1j * math.pi * m * np.asarray(kappa, dtype=float)[:, None, :])
    return np.concatenate([phi, 1j * math.pi * m * phi], axis=-1)


def _orthonormal_columns(X: np.ndarray, rtol: float, ref: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SVD of X (N, M, k) truncated at ``sigma^2 >= rtol ref^2`` (ref (N,) per slot):
    (Q (N, M, k) orthonormal kept columns, zero others; C (N, k, k) with ``Q = X C``;
    keep (N, k) bool)."""
    N, _, k = X.shape
    U, sv, Vh = np.linalg.svd(X, full_matrices=False)               # sv (N, min(M, k))
    j = sv.shape[1]
    sig = np.zeros((N, k))
    sig[:, :j] = sv
    keep = (sig > 0.0) & (sig**2 >= rtol * np.asarray(ref)[:, None] ** 2)
    inv = np.where(keep, 1.0 / np.where(keep, sig, 1.0), 0.0)
    C = np.zeros((N, k, k), dtype=complex)
    C[:, :, :j] = np.conj(np.swapaxes(Vh, -1, -2)) * inv[:, None, :j]
    Q = np.zeros((N, X.shape[1], k), dtype=complex)
    Q[:, :, :j] = U * keep[:, None, :j]
    return Q, C, keep


def tangent_map(sc: Scenario, rho: np.ndarray, rtol: float = BASIS_RTOL,
                shape: NodeShape = PAPER_SHAPE, samples: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """Coordinate map of the fixed tangent basis at the reference trajectory rho (N, 2).

    The steering vectors come first: their unit-norm columns are orthonormalized by an SVD
    per slot (singular directions with ``sigma^2 < rtol sigma_max^2`` dropped: nodes that
    nearly coincide), so the basis contains every ``Phi_k(rho)`` (to that tolerance). Then
    the unit-norm derivatives, with their part in that span removed, add the directions of
    their SVD with ``sigma^2 >= rtol`` (a derivative already in the span, or beyond rank M,
    adds nothing).

    Returns
    -------
    T : (N, 2K, 2K) complex
        ``Q = G T`` (G the raw `tangent_generators`) is orthonormal on the kept columns (the
        steering directions first), zero on the dropped ones (`tangent_basis`).
    rank : (N,) int
        Kept columns per slot (at most min(2K, M)); they are the first ``rank`` ones.
    """
    G = tangent_generators(steering_cosines(sc, rho, shape, samples), sc.antennas)
    N, _, width = G.shape
    K = width // 2
    norms = np.linalg.norm(G, axis=1)                                   # (N, 2K)
    nz = norms > 0.0
    scale = np.where(nz, 1.0 / np.where(nz, norms, 1.0), 0.0)          # 0 for dPhi at M = 1
    Gn = G * scale[:, None, :]
    Q1, C1, keep1 = _orthonormal_columns(Gn[..., :K], rtol,
                                         np.linalg.norm(Gn[..., :K], 2, axis=(1, 2)))
    Q1h = np.conj(np.swapaxes(Q1, -1, -2))
    R = Gn[..., K:] - Q1 @ (Q1h @ Gn[..., K:])                          # outside span(Q1)
    _, C2, keep2 = _orthonormal_columns(R, rtol, np.ones(N))
    # Q2 = R C2 = Gn_d C2 - Gn_phi C1 (Q1^H Gn_d C2)
    T = np.zeros((N, width, width), dtype=complex)
    T[:, :K, :K] = C1
    T[:, :K, K:] = -C1 @ (Q1h @ Gn[..., K:] @ C2)
    T[:, K:, K:] = C2
    T = scale[:, :, None] * T
    # kept columns first: steering directions, then derivative directions
    order = np.argsort(~np.concatenate([keep1, keep2], axis=1), axis=1, kind="stable")
    T = np.take_along_axis(T, order[:, None, :], axis=2)
    return T, (keep1.sum(axis=1) + keep2.sum(axis=1)).astype(int)


def tangent_basis(sc: Scenario, rho: np.ndarray, T: np.ndarray,
                  shape: NodeShape = PAPER_SHAPE, samples: np.ndarray | None = None
                  ) -> np.ndarray:
    """The fixed tangent basis ``Q = G(rho) T`` (N, M, 2K) of `tangent_map` at rho (N, 2)."""
    G = tangent_generators(steering_cosines(sc, rho, shape, samples), sc.antennas)
    return G @ np.asarray(T, dtype=complex)


def orthonormalized(B: np.ndarray) -> np.ndarray:
    """``B R^{-1}`` with ``B^H B = R^H R`` (Cholesky, R upper triangular): the basis of the
    same span, orthonormal, that the subspace NLP uses at a moved trajectory (numpy twin of
    `nlp_isac.symbolic`'s graph).

    Parameters
    ----------
    B : (N, M, r) complex
        Basis per slot with linearly independent non-zero columns; zero columns (directions
        dropped by `coordinate_map`) stay zero.

    Returns
    -------
    (N, M, r) complex
        Gram-Schmidt of B's columns in order: ``Q^H Q = I`` on the non-zero columns.
    """
    B = np.asarray(B, dtype=complex)
    r = B.shape[-1]
    H = np.conj(np.swapaxes(B, -1, -2)) @ B
    unused = np.sum(np.abs(B) ** 2, axis=-2) == 0.0                  # (N, r)
    H = H + unused[..., None] * np.eye(r)
    # H = R^H R column by column, pivots floored as in the graph (a B that has become
    # singular, the UAV on a coincidence, gives a finite basis, not an error)
    R = np.zeros_like(H)
    for j in range(r):
        piv = H[..., j, j].real - np.sum(np.abs(R[..., :j, j]) ** 2, axis=-1)
        R[..., j, j] = np.sqrt(np.maximum(piv, CHOLESKY_PIVOT_FLOOR))
        for i in range(j + 1, r):
            R[..., j, i] = (H[..., j, i] - np.sum(np.conj(R[..., :j, j]) * R[..., :j, i],
                                                  axis=-1)) / R[..., j, j]
    eye = np.broadcast_to(np.eye(r), R.shape)
    return B @ np.linalg.solve(R, eye)


def to_coordinates(B: np.ndarray, b: np.ndarray, A: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates of the projected design in an orthonormal basis B (N, M, r).

    ``c = B^H b`` (N, r) and ``S = B^H A B`` (N, r, r): ``B c = P b`` and ``B S B^H = P A P``
    with P the projector onto span(B) (zero columns of B give zero coordinates); for K
    beams b (N, K, M), c is (N, K, r).
    """
    Bh = np.conj(np.swapaxes(B, -1, -2))
    if np.ndim(b) == 3:
        return np.einsum("nrm,nkm->nkr", Bh, b), Bh @ A @ B
    return np.einsum("nkm,nm->nk", Bh, b), Bh @ A @ B


def from_coordinates(B: np.ndarray, c: np.ndarray, L: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """``b = B c`` (N, M) and ``A_s = (B L)(B L)^H`` (N, M, M) of c (N, r), L (N, r, r)."""
    b, V = factor_from_coordinates(B, c, L)
    return b, factor_covariance(V)


def compressed(Q: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``Q^H X Q`` (N, r, r) of X (N, M, M) in the basis Q (N, M, r) (BLAS products, O(M^2 r)
    a slot)."""
    return np.conj(np.swapaxes(Q, -1, -2)) @ (X @ Q)


def lifted(Q: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """``Q Z Q^H`` (N, M, M) of coordinates Z (N, r, r) in the basis Q (N, M, r) (BLAS
    products, O(M^2 r) a slot)."""
    return (Q @ Z) @ np.conj(np.swapaxes(Q, -1, -2))


def factor_covariance(V: np.ndarray) -> np.ndarray:
    """``A_s = V V^H`` (N, M, M) of a factor V (N, M, R)."""
    return kernels.CovarianceFactor(V).dense()


def factor_from_coordinates(B: np.ndarray, c: np.ndarray, L: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray]:
    """``b = B c`` (N, M) and the factor ``V = B L`` (N, M, R) of ``A_s = V V^H`` of c (N, r)
    and L (N, r', R) (r' <= r: L acts on the first r' columns of B); for K beams c (N, K, r),
    b is (N, K, M)."""
    if np.ndim(c) == 3:
        return np.einsum("nmr,nkr->nkm", B, c), B[:, :, :L.shape[1]] @ L
    return np.einsum("nmk,nk->nm", B, c), B[:, :, :L.shape[1]] @ L
