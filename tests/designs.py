"""Feasible-by-construction test designs shared by the test modules."""

from __future__ import annotations

import numpy as np

from nlp_isac.core.scenario import Scenario
from nlp_isac.model import secrecy as model


def arc_trajectory(sc: Scenario, bulge_m: float) -> np.ndarray:
    """Straight flight bowed west (towards the user and target) by ``bulge_m`` at mid-flight."""
    s = np.linspace(0.0, 1.0, sc.slots)[:, None]
    return model.straight_trajectory(sc) + bulge_m * np.sin(np.pi * s) * np.array([-1.0, 0.0])


def simple_beams(sc: Scenario, rho: np.ndarray, *, p_info: float = 0.2, cap_frac: float = 0.8,
                 p_sense: float = 0.75) -> tuple[np.ndarray, np.ndarray]:
    """Feasible beams at ``rho`` by construction.

    b: the user's steering vector projected orthogonally to the eavesdropper's (a null towards
    e), power ``p_info P_max``. A_s = a a^H with a = x u_e + y u_perp, u_e = Phi_e / sqrt(M),
    u_perp the normalized part of Phi_t orthogonal to u_e: the eavesdropper sees ``M |x|^2 =
    cap_frac Gamma_e d_e^2`` and the rest of ``p_sense P_max`` goes to u_perp (the phase of x is
    aligned so both parts add up at the target).
    """
    lk = model.links(sc, rho)
    M = sc.antennas
    ue = lk.phi_e / np.sqrt(M)

    def perp(v: np.ndarray) -> np.ndarray:
        w = v - np.einsum("ni,ni->n", ue.conj(), v)[:, None] * ue
        return w / np.linalg.norm(w, axis=1, keepdims=True)

    b = np.sqrt(p_info * sc.p_max_w) * perp(lk.phi_u)
    alpha = np.einsum("ni,ni->n", ue.conj(), lk.phi_t)
    cap = model.eavesdropper_threshold_w(sc, lk.d_e)
    x = np.sqrt(cap_frac * cap / M) * alpha / np.abs(alpha)
    y = np.sqrt(p_sense * sc.p_max_w - np.abs(x) ** 2)
    a = x[:, None] * ue + y[:, None] * perp(lk.phi_t)
    return b, np.einsum("ni,nj->nij", a, a.conj())
