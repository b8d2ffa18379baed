"""The system model of the paper (Section II), in numpy, vectorized over slots.

This module is the single source of truth for the physics: the cvxpy and CasADi models, the
gradients of the trajectory step and the verifier are all built from it or tested against it.

Conventions
-----------
* ``rho`` is the horizontal UAV trajectory, shape ``(N, 2)``, metres.
* ``b`` is the information beam, shape ``(N, M)`` complex, sqrt(W).
* ``A`` is the sensing covariance ``A_s``, shape ``(N, M, M)`` complex Hermitian PSD, W.
* Channels are *noise-normalized*: ``h_o = g_o / sigma``, so an SINR is
  ``|h_u^H b|^2 / (h_u^H A h_u + 1)``; beampattern gains stay in watts.
* The vertical half-wavelength ULA has steering vector
  ``Phi_o[m] = exp(j pi m D / d_o)``, ``m = 0 .. M-1`` (the paper's ``cos(theta_o) = D/d_o``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nlp_isac.scenario import Scenario

LOG2E = 1.0 / np.log(2.0)


# --------------------------------------------------------------------------- geometry
def distance_m(rho: np.ndarray, node_m: tuple[float, float] | np.ndarray, altitude_m: float
               ) -> np.ndarray:
    """UAV-to-node distance d_o(rho) = sqrt(||rho - s_o||^2 + D^2), metres.

    Parameters
    ----------
    rho : (..., 2) float
        Horizontal UAV position(s), metres.
    node_m : (2,) float
        Horizontal node position s_o, metres.
    altitude_m : float
        Altitude D, metres.

    Returns
    -------
    (...,) float
    """
    diff = np.asarray(rho, dtype=float) - np.asarray(node_m, dtype=float)
    return np.sqrt(np.sum(diff**2, axis=-1) + altitude_m**2)


def steering(d_m: np.ndarray, altitude_m: float, antennas: int) -> np.ndarray:
    """Steering vector Phi_o of the vertical ULA (Section II).

    ``Phi[m] = exp(j 2 pi (k/lambda) m cos(theta))`` with ``k = lambda/2`` and
    ``cos(theta) = D/d``, i.e. ``exp(j pi m D / d)``.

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


def channel_gain(sc: Scenario, d_m: np.ndarray) -> np.ndarray:
    """Noise-normalized channel amplitude sqrt(beta0 / sigma^2) / d, shape of ``d_m``."""
    return np.sqrt(sc.beta0 / sc.noise_w) / np.asarray(d_m, dtype=float)


@dataclass(frozen=True)
class Links:
    """Distances, steering vectors and noise-normalized channels along a trajectory.

    Attributes
    ----------
    d_u, d_t, d_e : (N,) float
        Distances to user, target and eavesdropper, metres.
    phi_u, phi_t, phi_e : (N, M) complex
        Steering vectors Phi_o(rho[n]).
    h_u, h_e : (N, M) complex
        Channels g_u / sigma and g_e / sigma (noise-normalized).
    """

    d_u: np.ndarray
    d_t: np.ndarray
    d_e: np.ndarray
    phi_u: np.ndarray
    phi_t: np.ndarray
    phi_e: np.ndarray
    h_u: np.ndarray
    h_e: np.ndarray


def links(sc: Scenario, rho: np.ndarray) -> Links:
    """Compute the `Links` of trajectory ``rho`` (N, 2) in scenario ``sc``."""
    rho = np.asarray(rho, dtype=float)
    D, M = sc.altitude_m, sc.antennas
    d_u = distance_m(rho, sc.user_m, D)
    d_t = distance_m(rho, sc.target_m, D)
    d_e = distance_m(rho, sc.eavesdropper_m, D)
    phi_u, phi_t, phi_e = (steering(d, D, M) for d in (d_u, d_t, d_e))
    h_u = channel_gain(sc, d_u)[..., None] * phi_u
    h_e = channel_gain(sc, d_e)[..., None] * phi_e
    return Links(d_u, d_t, d_e, phi_u, phi_t, phi_e, h_u, h_e)


# --------------------------------------------------------------------------- signals
def quad(v: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Real quadratic form v^H X v per slot.

    Parameters
    ----------
    v : (N, M) complex
    X : (N, M, M) complex Hermitian

    Returns
    -------
    (N,) float
    """
    return np.real(np.einsum("ni,nij,nj->n", v.conj(), X, v))


def beam_gain(v: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|v^H b|^2 per slot, (N,) float, for v, b of shape (N, M)."""
    return np.abs(np.einsum("ni,ni->n", v.conj(), b)) ** 2


def covariance(b: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Transmit covariance E = b b^H + A_s, (N, M, M) complex (the paper's E[n])."""
    return np.einsum("ni,nj->nij", b, b.conj()) + A


def sinr(h: np.ndarray, b: np.ndarray, A: np.ndarray) -> np.ndarray:
    """SINR |h^H b|^2 / (h^H A h + 1) of a noise-normalized channel h (eqs. gamma_u, gamma_e).

    Parameters
    ----------
    h : (N, M) complex
    b : (N, M) complex
    A : (N, M, M) complex

    Returns
    -------
    (N,) float
    """
    return beam_gain(h, b) / (quad(h, A) + 1.0)


def rates(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
    """Achievable rates R_u[n], R_e[n] in bps/Hz, each (N,)."""
    lk = links(sc, rho)
    return np.log2(1.0 + sinr(lk.h_u, b, A)), np.log2(1.0 + sinr(lk.h_e, b, A))


def secrecy_rate(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Per-slot secrecy rate R_s[n] = [R_u[n] - R_e[n]]^+ in bps/Hz, (N,)."""
    r_u, r_e = rates(sc, rho, b, A)
    return np.maximum(r_u - r_e, 0.0)


def average_secrecy_rate(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray) -> float:
    """Objective of (P1): (1/N) sum_n R_s[n], bps/Hz."""
    return float(np.mean(secrecy_rate(sc, rho, b, A)))


def beampattern(phi: np.ndarray, b: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Beampattern gain zeta = Phi^H (b b^H + A_s) Phi per slot, watts, (N,)."""
    return beam_gain(phi, b) + quad(phi, A)


def power_w(b: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Transmit power ||b||^2 + tr(A_s) per slot, watts, (N,)."""
    return np.sum(np.abs(b) ** 2, axis=-1) + np.real(np.trace(A, axis1=-2, axis2=-1))


def target_threshold_w(sc: Scenario, d_t: np.ndarray) -> np.ndarray:
    """Target floor Gamma_t d_t^2, watts (13c)."""
    return sc.gamma_t * np.asarray(d_t) ** 2


def eavesdropper_threshold_w(sc: Scenario, d_e: np.ndarray) -> np.ndarray:
    """Eavesdropper cap Gamma_e d_e^2, watts (13d)."""
    return sc.gamma_e * np.asarray(d_e) ** 2


@dataclass(frozen=True)
class Margins:
    """Scaled constraint margins of (P1); each is feasible when >= 0.

    Attributes
    ----------
    target : (N,) float
        zeta_t / (Gamma_t d_t^2) - 1  (13c).
    eavesdropper : (N,) float
        1 - zeta_e / (Gamma_e d_e^2)  (13d).
    power : (N,) float
        1 - (||b||^2 + tr A_s) / P_max  (13e).
    speed : (N-1,) float
        1 - ||rho[n+1] - rho[n]|| / V_max  (2).
    endpoints : float
        -max(||rho[1] - rho_I||, ||rho[N] - rho_F||) / V_max  (1); 0 when exact.
    """

    target: np.ndarray
    eavesdropper: np.ndarray
    power: np.ndarray
    speed: np.ndarray
    endpoints: float


def margins(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray) -> Margins:
    """Scaled margins of every constraint of (P1) at (rho, b, A_s)."""
    rho = np.asarray(rho, dtype=float)
    lk = links(sc, rho)
    step = np.linalg.norm(np.diff(rho, axis=0), axis=1)
    ends = max(np.linalg.norm(rho[0] - np.asarray(sc.start_m)),
               np.linalg.norm(rho[-1] - np.asarray(sc.end_m)))
    return Margins(
        target=beampattern(lk.phi_t, b, A) / target_threshold_w(sc, lk.d_t) - 1.0,
        eavesdropper=1.0 - beampattern(lk.phi_e, b, A) / eavesdropper_threshold_w(sc, lk.d_e),
        power=1.0 - power_w(b, A) / sc.p_max_w,
        speed=1.0 - step / sc.v_step_m,
        endpoints=-float(ends) / sc.v_step_m,
    )


def straight_trajectory(sc: Scenario) -> np.ndarray:
    """Uniform-speed straight line from rho_I to rho_F over N slots, (N, 2) metres."""
    s = np.linspace(0.0, 1.0, sc.slots)[:, None]
    return (1.0 - s) * np.asarray(sc.start_m) + s * np.asarray(sc.end_m)


def beampattern_map(sc: Scenario, uav_m: np.ndarray, b: np.ndarray, A: np.ndarray,
                    xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Beampattern gain over a ground grid for one slot, watts.

    Parameters
    ----------
    uav_m : (2,) float
        UAV horizontal position.
    b : (M,) complex
    A : (M, M) complex
    xs, ys : (X,), (Y,) float
        Grid coordinates, metres.

    Returns
    -------
    (Y, X) float
    """
    gx, gy = np.meshgrid(xs, ys)
    ground = np.stack([gx, gy], axis=-1).reshape(-1, 2)
    d = distance_m(ground, uav_m, sc.altitude_m)
    phi = steering(d, sc.altitude_m, sc.antennas)
    E = np.outer(b, b.conj()) + A
    gain = np.real(np.einsum("ki,ij,kj->k", phi.conj(), E, phi))
    return gain.reshape(gx.shape)
