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

from nlp_isac.core.scenario import Scenario
from nlp_isac.model import energy, uncertainty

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
class EavesdropperRows:
    """The eavesdroppers' positions as rows of distances along a trajectory.

    An exactly known eavesdropper is one row (its distance). An eavesdropper with an error
    disk is one row at its estimate (``samples = 0``, `nodes`' default), or ``samples`` rows
    at distances uniform in u = D / d over its exact distance interval
    (`nlp_isac.model.uncertainty.distance_interval`, both ends included for ``samples >= 2``),
    plus ``extra`` rows reserved for an exchange (`nlp_isac.steps.sdr`; filled with its
    first sample). Every row is a distance the eavesdropper may be at, so imposing the caps
    and rate terms at the rows only is a relaxation of the worst case over the disk.

    Attributes
    ----------
    owner : (R,) int
        Eavesdropper j of each row.
    d : (R, N) float
        Distances, metres.
    fixed : (R,) bool
        False for the exchange rows.
    active : (R, N) bool
        Whether a row holds a distance at a slot (an exchange row only once it is used).
    """

    owner: np.ndarray
    d: np.ndarray
    fixed: np.ndarray
    active: np.ndarray

    def slots(self, sel: slice | np.ndarray) -> EavesdropperRows:
        """The rows at the slots ``sel``."""
        return EavesdropperRows(self.owner, self.d[:, sel], self.fixed, self.active[:, sel])


def eavesdropper_rows(sc: Scenario, rho: np.ndarray, samples: int = 0, extra: int = 0
                      ) -> EavesdropperRows:
    """`EavesdropperRows` at trajectory (or positions) rho (N, 2): the one generator of the
    rows of every finite model of the disks (beamforming, closed forms, the global method).

    Parameters
    ----------
    samples : int
        Rows per error disk (0: one row at the estimate; 1: the middle of the interval in
        u; >= 2: uniform in u, both ends included).
    extra : int
        Exchange rows per error disk (with ``samples >= 1``).
    """
    rho = np.asarray(rho, dtype=float)
    D = sc.altitude_m
    if samples > 0 and sc.uncertain:
        d_min, d_max = uncertainty.distance_interval(sc, rho)
    owner: list[int] = []
    rows: list[np.ndarray] = []
    fixed: list[bool] = []
    for j in range(sc.n_eavesdroppers):
        if samples > 0 and sc.error_m[j] > 0.0:
            frac = np.linspace(0.0, 1.0, samples) if samples > 1 else np.array([0.5])
            u_lo, u_hi = D / d_max[j], D / d_min[j]
            d = D / (u_lo[None, :] + (u_hi - u_lo)[None, :] * frac[:, None])
            rows += [d, np.repeat(d[:1], extra, axis=0)]
            owner += [j] * (len(frac) + extra)
            fixed += [True] * len(frac) + [False] * extra
        else:  # the estimate's distance
            rows.append(distance_m(rho, sc.eavesdroppers[j], D)[None, :])
            owner.append(j)
            fixed.append(True)
    d = np.concatenate(rows, axis=0)
    fixed_rows = np.array(fixed, dtype=bool)
    return EavesdropperRows(np.array(owner, dtype=int), d, fixed_rows,
                            np.repeat(fixed_rows[:, None], d.shape[1], axis=1))


@dataclass(frozen=True)
class Nodes:
    """The geometry of every steering node along a trajectory (or at any positions, one per
    slot): distances, steering vectors, channels and thresholds (the one place they are
    computed, `nodes`).

    Rows are the user (row 0), the T targets, then the eavesdropper rows (`rows`: one per
    eavesdropper at its estimate, or the sampled distances of its disk,
    `eavesdropper_rows`).

    Attributes
    ----------
    rho : (N, 2) float
        The positions, metres.
    d : (1 + T + R, N) float
        Distances, metres.
    phi : (1 + T + R, N, M) complex
        Steering vectors Phi_o(rho[n]).
    h : (1 + T + R, N, M) complex
        Noise-normalized channels g_o / sigma.
    rows : EavesdropperRows
        The R eavesdropper rows.
    floor_w : (T, N) float
        Target floors Gamma_t d_t^2 (13c), watts.
    cap_w : (R, N) float
        Caps Gamma_e d^2 (13d) of the eavesdropper rows, watts.
    """

    rho: np.ndarray
    d: np.ndarray
    phi: np.ndarray
    h: np.ndarray
    rows: EavesdropperRows
    floor_w: np.ndarray
    cap_w: np.ndarray

    @property
    def user(self) -> int:
        """Row of the user (0)."""
        return 0

    @property
    def targets(self) -> slice:
        """Rows of the targets."""
        return slice(1, 1 + self.floor_w.shape[0])

    @property
    def eavesdroppers(self) -> slice:
        """Rows of the eavesdropper rows."""
        return slice(1 + self.floor_w.shape[0], self.d.shape[0])

    @property
    def h_u(self) -> np.ndarray:
        """The user's channel, (N, M)."""
        return self.h[0]

    @property
    def phi_t(self) -> np.ndarray:
        """The targets' steering vectors, (T, N, M)."""
        return self.phi[self.targets]

    @property
    def phi_e(self) -> np.ndarray:
        """The eavesdropper rows' steering vectors, (R, N, M)."""
        return self.phi[self.eavesdroppers]

    @property
    def h_e(self) -> np.ndarray:
        """The eavesdropper rows' channels, (R, N, M)."""
        return self.h[self.eavesdroppers]

    def slots(self, sel: slice | np.ndarray) -> Nodes:
        """The nodes at the slots ``sel`` (a slice or an index array keeps the slot axis)."""
        return Nodes(self.rho[sel], self.d[:, sel], self.phi[:, sel], self.h[:, sel],
                     self.rows.slots(sel), self.floor_w[:, sel], self.cap_w[:, sel])

    def with_rows(self, sc: Scenario, rows: EavesdropperRows) -> Nodes:
        """The same nodes with other eavesdropper rows."""
        return _assemble(sc, self.rho, self.d[:self.eavesdroppers.start], rows)


def _assemble(sc: Scenario, rho: np.ndarray, d_ut: np.ndarray, rows: EavesdropperRows
              ) -> Nodes:
    """`Nodes` from the distances of the user and targets (1 + T, N) and the rows."""
    D, M = sc.altitude_m, sc.antennas
    d = np.concatenate([d_ut, rows.d], axis=0)
    phi = steering(d, D, M)
    h = channel_gain(sc, d)[..., None] * phi
    return Nodes(rho, d, phi, h, rows, target_threshold_w(sc, d_ut[1:]),
                 sc.gamma_e_all[rows.owner][:, None] * rows.d**2)


def nodes(sc: Scenario, rho: np.ndarray, samples: int = 0, extra: int = 0) -> Nodes:
    """The `Nodes` of trajectory (or positions) ``rho`` (N, 2) in scenario ``sc``;
    ``samples``, ``extra``: the eavesdropper rows (`eavesdropper_rows`; default: one row per
    eavesdropper, at its estimate)."""
    rho = np.asarray(rho, dtype=float)
    D = sc.altitude_m
    d_ut = np.stack([distance_m(rho, p, D) for p in (sc.user_m, *sc.targets)])
    return _assemble(sc, rho, d_ut, eavesdropper_rows(sc, rho, samples, extra))


@dataclass(frozen=True)
class Links:
    """The paper-shaped view of `Nodes`: one user, one target, one exactly known
    eavesdropper (see `links`).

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
        that reads one d_t / d_e would ignore them; it must use `nodes` and
        `nlp_isac.model.uncertainty`.
    """
    if sc.features & {"multiple_nodes", "uncertainty"}:
        raise ValueError("model.links is the one-target, one-known-eavesdropper view; this "
                         f"scenario needs {sorted(sc.features)}: use model.nodes")
    nd = nodes(sc, rho)
    return Links(nd.d[0], nd.d[1], nd.d[2], nd.phi[0], nd.phi[1], nd.phi[2], nd.h[0],
                 nd.h[2])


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


def rate(sinr_value, ops=np):
    """The Shannon rate log2(1 + SINR) in bps/Hz, for numpy arrays or CasADi expressions.

    Parameters
    ----------
    sinr_value : array or casadi expression, any shape
    ops : module, optional
        ``numpy`` (default) or ``casadi``: anything with ``log2``.
    """
    return ops.log2(1.0 + sinr_value)


def eavesdropper_rates(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray,
                       nd: Nodes | None = None) -> np.ndarray:
    """Worst-case rate of each eavesdropper over its disk, (J, N) bps/Hz.

    An exactly known eavesdropper (radius 0) is evaluated at its position; one with a disk
    by `nlp_isac.model.uncertainty.worst_case` (the largest sampled rate, within its rigorous
    bound ``BOUND_RTOL``).
    """
    nd = nodes(sc, rho) if nd is None else nd
    rows = range(nd.eavesdroppers.start, nd.eavesdroppers.stop)
    out = np.stack([rate(sinr(nd.h[k], b, A)) for k in rows])
    if sc.uncertain:
        wc = uncertainty.worst_case(sc, rho, b, A)
        disk = sc.error_m > 0.0
        out[disk] = wc.rate_e[disk]
    return out


def rates(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
    """Achievable rates R_u[n] and worst eavesdropping rate R_e[n] = max over every
    eavesdropper and every position of its disk, in bps/Hz, each (N,)."""
    nd = nodes(sc, rho)
    r_u = rate(sinr(nd.h[0], b, A))
    return r_u, np.max(eavesdropper_rates(sc, rho, b, A, nd), axis=0)


def worst_eavesdropper(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Per slot the worst eavesdropper's rate (N,) bps/Hz and its index j (N,) int."""
    r = eavesdropper_rates(sc, rho, b, A)
    j = np.argmax(r, axis=0)
    return r[j, np.arange(r.shape[1])], j


def secrecy_rate(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Per-slot worst-case secrecy rate R_s[n] = [R_u[n] - max R_e[n]]^+ in bps/Hz, (N,)."""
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
    """Target floors Gamma_t d_t^2, watts (13c): ``d_t`` (T, N) -> (T, N); a (N,) ``d_t``
    is the paper's one target."""
    d_t = np.asarray(d_t)
    g = sc.gamma_t_all
    return (g[:, None] if d_t.ndim == 2 else g[0]) * d_t ** 2


def eavesdropper_threshold_w(sc: Scenario, d_e: np.ndarray) -> np.ndarray:
    """Eavesdropper caps Gamma_e d_e^2, watts (13d): ``d_e`` (J, N) -> (J, N); a (N,)
    ``d_e`` is the paper's one eavesdropper."""
    d_e = np.asarray(d_e)
    g = sc.gamma_e_all
    return (g[:, None] if d_e.ndim == 2 else g[0]) * d_e ** 2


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
    nd = nodes(sc, rho)
    step = np.linalg.norm(np.diff(rho, axis=0), axis=1)
    ends = max(np.linalg.norm(rho[0] - np.asarray(sc.start_m)),
               np.linalg.norm(rho[-1] - np.asarray(sc.end_m)))
    t, e = nd.targets, nd.eavesdroppers
    target = np.stack([beampattern(nd.phi[k], b, A) for k in range(t.start, t.stop)])
    cap = np.stack([beampattern(nd.phi[k], b, A) for k in range(e.start, e.stop)])
    eaves = 1.0 - cap / eavesdropper_threshold_w(sc, nd.d[e])
    if sc.uncertain:
        wc = uncertainty.worst_case(sc, rho, b, A)
        disk = sc.error_m > 0.0
        eaves[disk] = wc.cap_bound[disk]
    budget = sc.energy_budget_j
    return Margins(
        target=target / target_threshold_w(sc, nd.d[t]) - 1.0,
        eavesdropper=eaves,
        power=1.0 - power_w(b, A) / sc.p_max_w,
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
    d = distance_m(ground, uav_m, sc.altitude_m)
    phi = steering(d, sc.altitude_m, sc.antennas)
    E = np.outer(b, b.conj()) + A
    gain = np.real(np.einsum("ki,ij,kj->k", phi.conj(), E, phi))
    return gain.reshape(gx.shape)
