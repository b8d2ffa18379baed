"""The slot algebra of the paper (Section II) for K users: rates, secrecy rates, beampatterns
and margins, written once over an ``ops`` namespace, and the numpy model built on it.

`slot_algebra` maps one stream's gains (`SlotGains`) to `SlotValues`; `users_algebra` maps the
K streams' gains (`UserGains`: every node's gain of every beam b_j) to `UserValues`: user k's
SINR |h_k^H b_k|^2 / (sum_{j!=k} |h_k^H b_j|^2 + h_k^H A_s h_k + 1), the eavesdroppers' on
stream k (the other streams are noise to them, or removed with
`Scenario.eavesdropper_cancels_streams`), the beampatterns of the whole covariance
sum_k b_k b_k^H + A_s. Both run over numpy (``ops = nlp_isac.model.kernels.NUMPY``) or CasADi
(`nlp_isac.symbolic.ops.CASADI`); for K = 1 `users_algebra` is `slot_algebra`, operation for
operation. docs/design/slot_algebra.md lists where each formula lives.

Conventions of the numpy model
------------------------------
* ``rho`` is the horizontal UAV trajectory, shape ``(N, 2)``, metres.
* ``b`` holds the information beams, shape ``(N, K, M)`` complex, sqrt(W)
  (`nlp_isac.core.result.beams`); a ``(N, M)`` array is one user's beam, and outputs with a
  stream axis then drop it (the single-user steps' form).
* ``A`` is the sensing covariance ``A_s``, shape ``(N, M, M)`` complex Hermitian PSD, W.
* Channels are *noise-normalized* (`nlp_isac.model.nodes`): ``h_o = g_o / sigma``.
* Eavesdroppers with an error disk are evaluated at their worst case over the disk, for
  each stream (`nlp_isac.model.uncertainty.worst_case`), the others at their position.
* R_k[n] = [R_k - max_e R_{e,k}]^+; the objective (`objective_value`) is the mean over the
  slots of sum_k R_k[n] (``objective = "sum"``) or min_k of the users' means (``"min"``).
"""

from __future__ import annotations

import dataclasses
import functools
import operator
from dataclasses import dataclass
from typing import Any

import numpy as np

from nlp_isac.core.covariance import sensing_power_w
from nlp_isac.core.result import beams
from nlp_isac.core.scenario import Scenario
from nlp_isac.model import energy, uncertainty
from nlp_isac.model.kernels import NUMPY, beam_gain, quad, quads, steering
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
    sinr_u, sinr_e
        The SINRs of ``rate_u`` and ``rate_e``.
    """

    rate_u: Any
    rate_e: Any
    secrecy_diff: Any
    zeta_t: Any
    zeta_e: Any
    target_margin: Any
    eavesdropper_margin: Any
    power_margin: Any
    sinr_u: Any = None
    sinr_e: Any = None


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
    sinr_u = g.signal_u / (g.interference_u + g.noise_u)
    sinr_e = g.signal_e / (g.interference_e + g.noise_e)
    rate_u = rate(sinr_u, ops)
    rate_e = rate(sinr_e, ops)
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
        sinr_u=sinr_u,
        sinr_e=sinr_e,
    )


def secrecy_of(rate_u, rate_e) -> np.ndarray:
    """The worst-case secrecy rate [R_u - max_rows R_e]^+ (numpy), from (N,) and (R, N), or
    per stream from (K, N) and (K, R, N) to (K, N)."""
    return np.maximum(rate_u - np.max(rate_e, axis=-2), 0.0)


@dataclass(frozen=True)
class UserGains:
    """A slot's gains with K streams, rows first (numpy arrays (rows, ...) or CasADi
    column vectors); the per-stream fields are tuples of K entries, entry j for beam b_j.

    Attributes
    ----------
    signal_u : tuple of K
        Entry j: ``|h_k^H b_j|^2`` of every user k (K rows).
    interference_u, noise_u
        Per user: ``h_k^H A_s h_k`` and the noise (as in `SlotGains`).
    signal_e : tuple of K
        Entry j: ``|h_r^H b_j|^2`` of every eavesdropper row r (R rows).
    interference_e, noise_e
        Per eavesdropper row: ``h_r^H A_s h_r`` and the noise.
    beam_t : tuple of K
        Entry j: ``|Phi_t^H b_j|^2`` of every target (T rows), W.
    sens_t, floor_t
        Per target ``Phi^H A_s Phi`` and the floor (13c), W.
    beam_e : tuple of K
        Entry j: ``|Phi_r^H b_j|^2`` of every eavesdropper row, W.
    sens_e, cap_e
        Per eavesdropper row ``Phi^H A_s Phi`` and the cap (13d), W.
    power, p_max
        ``sum_k ||b_k||^2 + tr A_s`` and P_max, watts (13e).
    cancels : bool
        The eavesdroppers remove the other streams (`Scenario.eavesdropper_cancels_streams`).
    """

    signal_u: tuple
    interference_u: Any
    noise_u: Any
    signal_e: tuple
    interference_e: Any
    noise_e: Any
    beam_t: tuple
    sens_t: Any
    floor_t: Any
    beam_e: tuple
    sens_e: Any
    cap_e: Any
    power: Any
    p_max: Any
    cancels: bool = False


@dataclass(frozen=True)
class UserValues:
    """The outputs of `users_algebra`.

    Attributes
    ----------
    rate_u
        log2(1 + SINR_k) of the K users (K rows), bps/Hz.
    rate_e, secrecy_diff
        Per stream k the eavesdropper rows' log2(1 + SINR_{e,k}) and R_k - R_{e,k}: numpy
        (K, R, ...), CasADi one column of K R rows, stream-major (row k R + r).
    zeta_t, zeta_e, target_margin, eavesdropper_margin, power_margin
        As in `SlotValues`, of the whole covariance sum_k b_k b_k^H + A_s.
    sinr_u, sinr_e
        The SINRs of ``rate_u`` and ``rate_e`` (shaped as they are).
    """

    rate_u: Any
    rate_e: Any
    secrecy_diff: Any
    zeta_t: Any
    zeta_e: Any
    target_margin: Any
    eavesdropper_margin: Any
    power_margin: Any
    sinr_u: Any = None
    sinr_e: Any = None


def _total(items: tuple) -> Any:
    """The sum of the entries (the one entry itself for K = 1: no added operation)."""
    return functools.reduce(operator.add, items)


def _row(x: Any, k: int) -> Any:
    """Row k of a per-user quantity (a scalar noise is every row's)."""
    return x if isinstance(x, int | float) else x[k]


def users_algebra(g: UserGains, ops=NUMPY) -> UserValues:
    """Rates of every user and of every eavesdropper row on every stream, secrecy
    differences, beampatterns and margins of one slot (or of N slots along a trailing axis),
    for numpy (``ops = NUMPY``) or CasADi; `slot_algebra` for K = 1."""
    K = len(g.signal_u)
    rate_u, rate_e, diff, sinr_u, sinr_e = [], [], [], [], []
    for k in range(K):
        others = [j for j in range(K) if j != k]
        leak_u = [_row(g.signal_u[j], k) for j in others]
        i_u = _row(g.interference_u, k)
        i_e = g.interference_e
        if others and not g.cancels:
            i_e = i_e + _total(tuple(g.signal_e[j] for j in others))
        v = slot_algebra(SlotGains(
            signal_u=_row(g.signal_u[k], k), interference_u=i_u + _total(tuple(leak_u))
            if leak_u else i_u, noise_u=_row(g.noise_u, k),
            signal_e=g.signal_e[k], interference_e=i_e, noise_e=g.noise_e,
            beam_t=_total(g.beam_t), sens_t=g.sens_t, floor_t=g.floor_t,
            beam_e=_total(g.beam_e), sens_e=g.sens_e, cap_e=g.cap_e,
            power=g.power, p_max=g.p_max), ops)
        rate_u.append(v.rate_u)
        rate_e.append(v.rate_e)
        diff.append(v.secrecy_diff)
        sinr_u.append(v.sinr_u)
        sinr_e.append(v.sinr_e)
        if k == 0:
            first = v
    return UserValues(rate_u=ops.stack(rate_u), rate_e=ops.stack(rate_e),
                      secrecy_diff=ops.stack(diff), zeta_t=first.zeta_t, zeta_e=first.zeta_e,
                      target_margin=first.target_margin,
                      eavesdropper_margin=first.eavesdropper_margin,
                      power_margin=first.power_margin, sinr_u=ops.stack(sinr_u),
                      sinr_e=ops.stack(sinr_e))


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
    """Beampattern gain zeta = Phi^H (sum_k b_k b_k^H + A_s) Phi per slot, watts, (N,), for
    b (N, K, M) or (N, M)."""
    b3 = beams(b)
    return _total(tuple(beam_gain(phi, b3[:, k]) for k in range(b3.shape[1]))) + quad(phi, A)


def power_w(b: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Transmit power sum_k ||b_k||^2 + tr(A_s) per slot, watts, (N,), for b (N, K, M) or
    (N, M) and A (N, M, M) or a `nlp_isac.core.covariance.CovarianceFactor`."""
    info = np.sum(np.abs(b) ** 2, axis=-1)
    if np.ndim(b) == 3:
        info = np.sum(info, axis=-1)
    return info + sensing_power_w(A)             # a factor: tr V V^H = ||V||_F^2


def user_gains(sc: Scenario, nd: Nodes, b: np.ndarray, A: np.ndarray) -> UserGains:
    """The numpy `UserGains` of a design (b (N, K, M) or (N, M), A) at the nodes ``nd``,
    each entry (rows, N)."""
    def rows(v: np.ndarray, form, x: np.ndarray) -> np.ndarray:
        return np.stack([form(v[k], x) for k in range(v.shape[0])])

    b3 = beams(b, nd.n_users)
    streams = [b3[:, j] for j in range(b3.shape[1])]
    h_u, h_e = nd.h[nd.users], nd.h[nd.eavesdroppers]
    phi_t, phi_e = nd.phi[nd.targets], nd.phi[nd.eavesdroppers]
    q_u, q_e, q_t, q_s = quads((h_u, h_e, phi_t, phi_e), A)
    return UserGains(
        signal_u=tuple(rows(h_u, beam_gain, x) for x in streams),
        interference_u=q_u, noise_u=1.0,
        signal_e=tuple(rows(h_e, beam_gain, x) for x in streams),
        interference_e=q_e, noise_e=1.0,
        beam_t=tuple(rows(phi_t, beam_gain, x) for x in streams), sens_t=q_t,
        floor_t=nd.floor_w,
        beam_e=tuple(rows(phi_e, beam_gain, x) for x in streams), sens_e=q_s,
        cap_e=nd.cap_w, power=power_w(b3, A), p_max=sc.p_max_w,
        cancels=sc.eavesdropper_cancels_streams)


def evaluate(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray,
             nd: Nodes | None = None) -> UserValues:
    """`users_algebra` of the design (rho, b, A) over its N slots in numpy, with every
    eavesdropper that has an error disk at its worst case over the disk: its rows of
    ``rate_e`` hold the largest sampled rate (per stream) and of ``eavesdropper_margin`` the
    rigorous lower bound of the cap margin (`nlp_isac.model.uncertainty.worst_case`); one
    row per eavesdropper: ``rate_u`` (K, N), ``rate_e`` and ``secrecy_diff`` (K, J, N) (for
    a (N, M) ``b``: (J, N)), the margins (T, N), (J, N), (N,)."""
    rho = np.asarray(rho, dtype=float)
    nd = nodes(sc, rho) if nd is None else nd
    out = users_algebra(user_gains(sc, nd, b, A))
    if sc.uncertain:
        wc = uncertainty.worst_case(sc, rho, beams(b), A)
        disk = sc.error_m > 0.0
        out.rate_e[:, disk] = wc.rate_e[:, disk]
        out.eavesdropper_margin[disk] = wc.cap_bound[disk]
        out = dataclasses.replace(out, secrecy_diff=out.rate_u[:, None] - out.rate_e)
    if np.ndim(b) == 2:
        out = dataclasses.replace(out, rate_e=out.rate_e[0], secrecy_diff=out.secrecy_diff[0],
                                  sinr_e=out.sinr_e[0])
    return out


# --------------------------------------------------------------------------- the numpy model
def eavesdropper_rates(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray,
                       nd: Nodes | None = None) -> np.ndarray:
    """Worst-case rate of each eavesdropper over its disk on each stream, (K, J, N) bps/Hz
    ((J, N) for a (N, M) ``b``).

    An exactly known eavesdropper (radius 0) is evaluated at its position; one with a disk
    by `nlp_isac.model.uncertainty.worst_case` (the largest sampled rate, within its rigorous
    bound ``BOUND_RTOL``).
    """
    return evaluate(sc, rho, b, A, nd).rate_e


def rates(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
    """Achievable rates R_k[n] of the users and worst eavesdropping rates R_{e,k}[n] on
    their streams (max over every eavesdropper and every position of its disk), bps/Hz,
    each (K, N) (each (N,) for a (N, M) ``b``)."""
    v = evaluate(sc, rho, b, A)
    if np.ndim(b) == 2:
        return v.rate_u[0], np.max(v.rate_e, axis=0)
    return v.rate_u, np.max(v.rate_e, axis=1)


def worst_eavesdropper(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Per stream and slot the worst eavesdropper's rate, bps/Hz, and its 0-based index j
    (int, into ``sc.eavesdropper_m``), each (K, N) ((N,) for a (N, M) ``b``)."""
    r = eavesdropper_rates(sc, rho, b, A)
    j = np.argmax(r, axis=-2)
    return np.take_along_axis(r, j[..., None, :], axis=-2)[..., 0, :], j


def user_secrecy_rates(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray
                       ) -> np.ndarray:
    """Per-user, per-slot worst-case secrecy rates R_k[n] = [R_k[n] - max_e R_{e,k}[n]]^+,
    (K, N) bps/Hz (K = 1 for a (N, M) ``b``)."""
    v = evaluate(sc, rho, beams(b), A)
    return secrecy_of(v.rate_u, v.rate_e)


def user_average_rates(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray
                       ) -> np.ndarray:
    """Each user's average secrecy rate (1/N) sum_n R_k[n] (`user_secrecy_rates`), (K,)
    bps/Hz."""
    return user_secrecy_rates(sc, rho, b, A).mean(axis=1)


def objective_value(sc: Scenario, per_user: np.ndarray) -> float:
    """The objective of (P1) from the per-user secrecy rates (K, N), bps/Hz:
    (1/N) sum_n sum_k R_k[n] for ``sc.objective == "sum"``, min_k (1/N) sum_n R_k[n] for
    ``"min"`` (both (1/N) sum_n R_s[n] for K = 1)."""
    r = np.asarray(per_user, dtype=float)
    if sc.objective == "min":
        return float(np.min(np.mean(r, axis=1)))
    return float(np.mean(np.sum(r, axis=0)))


def secrecy_rate(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Per-slot worst-case secrecy rate summed over the users, sum_k R_k[n], bps/Hz, (N,)
    (the paper's R_s[n] = [R_u[n] - max R_e[n]]^+ for K = 1)."""
    return np.sum(user_secrecy_rates(sc, rho, b, A), axis=0)


def average_secrecy_rate(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray) -> float:
    """Objective of (P1), bps/Hz (`objective_value` of `user_secrecy_rates`): for K = 1
    (1/N) sum_n R_s[n]."""
    return objective_value(sc, user_secrecy_rates(sc, rho, b, A))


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
        1 - (sum_k ||b_k||^2 + tr A_s) / P_max  (13e).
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
    return margins_of(sc, rho, evaluate(sc, rho, b, A))


def margins_of(sc: Scenario, rho: np.ndarray, v: UserValues) -> Margins:
    """`margins` from the design's `evaluate` values ``v`` at trajectory rho (N, 2): for a
    caller that also needs the rates, one evaluation (one pass over A_s) for both."""
    rho = np.asarray(rho, dtype=float)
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
    P = phi.shape[0]
    b = np.asarray(b)
    gain = beampattern(phi, np.broadcast_to(b, (P,) + b.shape),
                       np.broadcast_to(A, (P,) + A.shape))
    return gain.reshape(gx.shape)
