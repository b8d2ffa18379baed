"""Feasible-by-construction test designs shared by the test modules."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES, SchemeSpec
from nlp_isac.model import nodes, secrecy


def capped(caps: bool) -> SchemeSpec:
    """The paper's scheme with the eavesdropper cap (13d) (``proposed``) or without it
    (``no_sensing_security``): the two schemes that differ by the cap alone."""
    return SCHEMES["proposed" if caps else "no_sensing_security"]


def arc_trajectory(sc: Scenario, bulge_m: float) -> np.ndarray:
    """Straight flight bowed west (towards the user and target) by ``bulge_m`` at mid-flight."""
    s = np.linspace(0.0, 1.0, sc.slots)[:, None]
    return secrecy.straight_trajectory(sc) + bulge_m * np.sin(np.pi * s) * np.array([-1.0, 0.0])


def simple_beams(sc: Scenario, rho: np.ndarray, *, p_info: float = 0.2, cap_frac: float = 0.8,
                 p_sense: float = 0.75) -> tuple[np.ndarray, np.ndarray]:
    """Feasible beams at ``rho`` by construction.

    b: the user's steering vector projected orthogonally to the eavesdropper's (a null towards
    e), power ``p_info P_max``. A_s = a a^H with a = x u_e + y u_perp, u_e = Phi_e / sqrt(M),
    u_perp the normalized part of Phi_t orthogonal to u_e: the eavesdropper sees ``M |x|^2 =
    cap_frac Gamma_e d_e^2`` and the rest of ``p_sense P_max`` goes to u_perp (the phase of x is
    aligned so both parts add up at the target).
    """
    lk = links(sc, rho)
    M = sc.antennas
    ue = lk.phi_e / np.sqrt(M)

    def perp(v: np.ndarray) -> np.ndarray:
        w = v - np.einsum("ni,ni->n", ue.conj(), v)[:, None] * ue
        return w / np.linalg.norm(w, axis=1, keepdims=True)

    b = np.sqrt(p_info * sc.p_max_w) * perp(lk.phi_u)
    alpha = np.einsum("ni,ni->n", ue.conj(), lk.phi_t)
    cap = nodes.eavesdropper_threshold_w(sc, lk.d_e)
    x = np.sqrt(cap_frac * cap / M) * alpha / np.abs(alpha)
    y = np.sqrt(p_sense * sc.p_max_w - np.abs(x) ** 2)
    a = x[:, None] * ue + y[:, None] * perp(lk.phi_t)
    return b, np.einsum("ni,nj->nij", a, a.conj())


@dataclass(frozen=True)
class Links:
    """The paper-shaped view of `Nodes`: one user, one target, one exactly known
    eavesdropper (see `links`; tests only).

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
    """The `Links` of trajectory ``rho`` (N, 2): only for the paper's shape.

    Raises
    ------
    ValueError
        When the scenario has several targets or eavesdroppers, or an error disk: code
        that reads one d_t / d_e would ignore them; it must use `nlp_isac.model.nodes.nodes` and
        `nlp_isac.model.uncertainty`.
    """
    if sc.features & {"multiple_nodes", "uncertainty"}:
        raise ValueError("designs.links is the one-target, one-known-eavesdropper view; this "
                         f"scenario needs {sorted(sc.features)}: use nodes.nodes")
    nd = nodes.nodes(sc, rho)
    return Links(nd.d[0], nd.d[1], nd.d[2], nd.phi[0], nd.phi[1], nd.phi[2], nd.h[0],
                 nd.h[2])
