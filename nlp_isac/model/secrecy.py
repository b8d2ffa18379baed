"""The slot algebra of the paper (Section II): rates, secrecy rates, beampatterns and margins,
written once over an ``ops`` namespace, and the numpy model built on it.

`slot_algebra` maps a slot's gains (`SlotGains`: per user and eavesdropper row the signal
``|h^H b|^2``, interference ``h^H A_s h`` and noise; per target and eavesdropper row the beam
and sensing parts of the beampattern and its threshold; the power) to `SlotValues` (rates,
secrecy differences, beampatterns and scaled margins), for numpy arrays (``ops =
nlp_isac.model.kernels.NUMPY``) or CasADi expressions (`nlp_isac.symbolic.ops.CASADI`): the
numpy model here, the CasADi graphs of `nlp_isac.symbolic` and the global method's closed forms
all call it. docs/design/slot_algebra.md lists where each formula lives.

Conventions of the numpy model
------------------------------
* ``rho`` is the horizontal UAV trajectory, shape ``(N, 2)``, metres.
* ``b`` is the information beam, shape ``(N, M)`` complex, sqrt(W).
* ``A`` is the sensing covariance ``A_s``, shape ``(N, M, M)`` complex Hermitian PSD, W.
* Channels are *noise-normalized* (`nlp_isac.model.nodes`): ``h_o = g_o / sigma``, so an SINR
  is ``|h_u^H b|^2 / (h_u^H A h_u + 1)``; beampattern gains stay in watts.
* Eavesdroppers with an error disk are evaluated at their worst case over the disk
  (`nlp_isac.model.uncertainty.worst_case`), the others at their position.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from nlp_isac.core.scenario import Scenario
from nlp_isac.model import energy, uncertainty
from nlp_isac.model.kernels import NUMPY, beam_gain, quad, steering
from nlp_isac.model.nodes import Nodes, distance_m, nodes

LOG2E = 1.0 / np.log(2.0)


# --------------------------------------------------------------------------- the slot algebra
@dataclass(frozen=True)
class SlotGains:
    """A slot's gains, rows first (numpy arrays (rows, ...) or CasADi column vectors).

    Attributes
    ----------
    signal_u, interference_u, noise_u
        Per user: ``|h^H b|^2``, ``h^H A_s h`` and the noise power in the same units (1 for
        noise-normalized channels; ``d^2 / g^2`` for steering vectors, g^2 = beta0 / sigma^2).
    signal_e, interference_e, noise_e
        The same per eavesdropper row.
    beam_t, sens_t, floor_t
        Per target: ``|Phi^H b|^2``, ``Phi^H A_s Phi`` (W) and the floor Gamma_t d^2 (13c).
    beam_e, sens_e, cap_e
        Per eavesdropper row: the same and the cap Gamma_e d^2 (13d).
    power, p_max
        ``||b||^2 + tr A_s`` and P_max, watts (13e).
    """

    signal_u: Any
    interference_u: Any
    noise_u: Any
    signal_e: Any
    interference_e: Any
    noise_e: Any
    beam_t: Any
    sens_t: Any
    floor_t: Any
    beam_e: Any
    sens_e: Any
    cap_e: Any
    power: Any
    p_max: Any


@dataclass(frozen=True)
class SlotValues:
    """The outputs of `slot_algebra`, rows first.

    Attributes
    ----------
    rate_u, rate_e
        log2(1 + SINR) of the users and of the eavesdropper rows, bps/Hz.
    secrecy_diff
        R_u - R_e per eavesdropper row (the [.]^+ of the secrecy rate not applied).
    zeta_t, zeta_e
        Beampatterns Phi^H (b b^H + A_s) Phi of the targets and eavesdropper rows, W.
    target_margin, eavesdropper_margin, power_margin
        zeta_t / floor - 1 (13c), 1 - zeta_e / cap (13d), 1 - power / P_max (13e).
    """

    rate_u: Any
    rate_e: Any
    secrecy_diff: Any
    zeta_t: Any
    zeta_e: Any
    target_margin: Any
    eavesdropper_margin: Any
    power_margin: Any


def rate(sinr_value, ops=NUMPY):
    """The Shannon rate log2(1 + SINR) in bps/Hz, for numpy arrays or CasADi expressions.

    Parameters
    ----------
    sinr_value : array or casadi expression, any shape
    ops : namespace, optional
        `nlp_isac.model.kernels.NUMPY` (default) or `nlp_isac.symbolic.ops.CASADI`.
    """
    return ops.log2_1p(sinr_value)


def slot_algebra(g: SlotGains, ops=NUMPY) -> SlotValues:
    """Rates, secrecy differences, beampatterns and margins of one slot (or of N slots along
    a trailing axis) from its gains, for numpy (``ops = NUMPY``) or CasADi."""
    rate_u = rate(g.signal_u / (g.interference_u + g.noise_u), ops)
    rate_e = rate(g.signal_e / (g.interference_e + g.noise_e), ops)
    zeta_t = g.beam_t + g.sens_t
    zeta_e = g.beam_e + g.sens_e
    return SlotValues(
        rate_u=rate_u,
        rate_e=rate_e,
        secrecy_diff=rate_u - rate_e,
        zeta_t=zeta_t,
        zeta_e=zeta_e,
        target_margin=zeta_t / g.floor_t - 1.0,
        eavesdropper_margin=1.0 - zeta_e / g.cap_e,
        power_margin=1.0 - g.power / g.p_max,
    )


def secrecy_of(rate_u, rate_e) -> np.ndarray:
    """The worst-case secrecy rate [R_u - max_rows R_e]^+ (numpy), from (N,) and (R, N)."""
    return np.maximum(rate_u - np.max(rate_e, axis=0), 0.0)


# --------------------------------------------------------------------------- numpy gains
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


def beampattern(phi: np.ndarray, b: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Beampattern gain zeta = Phi^H (b b^H + A_s) Phi per slot, watts, (N,)."""
    return beam_gain(phi, b) + quad(phi, A)


def power_w(b: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Transmit power ||b||^2 + tr(A_s) per slot, watts, (N,)."""
    return np.sum(np.abs(b) ** 2, axis=-1) + np.real(np.trace(A, axis1=-2, axis2=-1))


def slot_gains(sc: Scenario, nd: Nodes, b: np.ndarray, A: np.ndarray) -> SlotGains:
    """The numpy `SlotGains` of a design (b, A) at the nodes ``nd``, each (rows, N)."""
    def rows(v: np.ndarray, form, x: np.ndarray) -> np.ndarray:
        return np.stack([form(v[k], x) for k in range(v.shape[0])])

    h_u, h_e = nd.h[nd.users], nd.h[nd.eavesdroppers]
    phi_t, phi_e = nd.phi[nd.targets], nd.phi[nd.eavesdroppers]
    return SlotGains(
        signal_u=rows(h_u, beam_gain, b), interference_u=rows(h_u, quad, A), noise_u=1.0,
        signal_e=rows(h_e, beam_gain, b), interference_e=rows(h_e, quad, A), noise_e=1.0,
        beam_t=rows(phi_t, beam_gain, b), sens_t=rows(phi_t, quad, A), floor_t=nd.floor_w,
        beam_e=rows(phi_e, beam_gain, b), sens_e=rows(phi_e, quad, A), cap_e=nd.cap_w,
        power=power_w(b, A), p_max=sc.p_max_w)


def evaluate(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray,
             nd: Nodes | None = None) -> SlotValues:
    """`slot_algebra` of the design (rho, b, A) over its N slots in numpy, with every
    eavesdropper that has an error disk at its worst case over the disk: its rows of
    ``rate_e`` hold the largest sampled rate and of ``eavesdropper_margin`` the rigorous lower
    bound of the cap margin (`nlp_isac.model.uncertainty.worst_case`); one row per
    eavesdropper (J, N)."""
    rho = np.asarray(rho, dtype=float)
    nd = nodes(sc, rho) if nd is None else nd
    out = slot_algebra(slot_gains(sc, nd, b, A))
    if sc.uncertain:
        wc = uncertainty.worst_case(sc, rho, b, A)
        disk = sc.error_m > 0.0
        out.rate_e[disk] = wc.rate_e[disk]
        out.eavesdropper_margin[disk] = wc.cap_bound[disk]
        out = dataclasses.replace(out, secrecy_diff=out.rate_u - out.rate_e)
    return out


# --------------------------------------------------------------------------- the numpy model
def eavesdropper_rates(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray,
                       nd: Nodes | None = None) -> np.ndarray:
    """Worst-case rate of each eavesdropper over its disk, (J, N) bps/Hz.

    An exactly known eavesdropper (radius 0) is evaluated at its position; one with a disk
    by `nlp_isac.model.uncertainty.worst_case` (the largest sampled rate, within its rigorous
    bound ``BOUND_RTOL``).
    """
    return evaluate(sc, rho, b, A, nd).rate_e


def rates(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
    """Achievable rates R_u[n] and worst eavesdropping rate R_e[n] = max over every
    eavesdropper and every position of its disk, in bps/Hz, each (N,)."""
    v = evaluate(sc, rho, b, A)
    return v.rate_u[0], np.max(v.rate_e, axis=0)


def worst_eavesdropper(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Per slot the worst eavesdropper's rate (N,) bps/Hz and its index j (N,) int."""
    r = eavesdropper_rates(sc, rho, b, A)
    j = np.argmax(r, axis=0)
    return r[j, np.arange(r.shape[1])], j


def secrecy_rate(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Per-slot worst-case secrecy rate R_s[n] = [R_u[n] - max R_e[n]]^+ in bps/Hz, (N,)."""
    v = evaluate(sc, rho, b, A)
    return secrecy_of(v.rate_u[0], v.rate_e)


def average_secrecy_rate(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray) -> float:
    """Objective of (P1): (1/N) sum_n R_s[n], bps/Hz."""
    return float(np.mean(secrecy_rate(sc, rho, b, A)))


@dataclass(frozen=True)
class Margins:
    """Scaled constraint margins of (P1); each is feasible when >= 0.

    Attributes
    ----------
    target : (T, N) float
        zeta_t / (Gamma_t d_t^2) - 1  (13c), every target.
    eavesdropper : (J, N) float
        1 - zeta_e / (Gamma_e d_e^2)  (13d), every eavesdropper, the least over its disk (a
        rigorous lower bound, `nlp_isac.model.uncertainty`).
    power : (N,) float
        1 - (||b||^2 + tr A_s) / P_max  (13e).
    speed : (N-1,) float
        1 - ||rho[n+1] - rho[n]|| / V_max  (2).
    endpoints : float
        -max(||rho[1] - rho_I||, ||rho[N] - rho_F||) / V_max  (1); 0 when exact.
    energy : float
        1 - E / energy_budget_j (`nlp_isac.model.energy`); +inf without a budget.
    """

    target: np.ndarray
    eavesdropper: np.ndarray
    power: np.ndarray
    speed: np.ndarray
    endpoints: float
    energy: float = float("inf")


def margins(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray) -> Margins:
    """Scaled margins of every constraint of (P1) at (rho, b, A_s)."""
    rho = np.asarray(rho, dtype=float)
    v = evaluate(sc, rho, b, A)
    step = np.linalg.norm(np.diff(rho, axis=0), axis=1)
    ends = max(np.linalg.norm(rho[0] - np.asarray(sc.start_m)),
               np.linalg.norm(rho[-1] - np.asarray(sc.end_m)))
    budget = sc.energy_budget_j
    return Margins(
        target=v.target_margin,
        eavesdropper=v.eavesdropper_margin,
        power=v.power_margin,
        speed=1.0 - step / sc.v_step_m,
        endpoints=-float(ends) / sc.v_step_m,
        energy=float("inf") if budget is None else 1.0 - energy.flight_energy_j(sc, rho) /
        budget,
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
    phi = steering(distance_m(ground, uav_m, sc.altitude_m), sc.altitude_m, sc.antennas)
    K = phi.shape[0]
    gain = beampattern(phi, np.broadcast_to(b, (K, b.shape[-1])),
                       np.broadcast_to(A, (K,) + A.shape))
    return gain.reshape(gx.shape)
