"""The per-slot report of one design: what each slot of (rho, b, A_s) gives and needs.

`slot_report` is the one per-slot table of a design (powers, SINRs and rates of every user
and of every eavesdropper on each user's stream, which eavesdropper is the worst, every
target's and eavesdropper's beampattern, threshold and margin, the propulsion energy), read
by the results file (`nlp_isac.io.results_file`), the CSV export, the figures and the
``reproduce`` checks. Pure physics of the arrays: built from `nlp_isac.model.secrecy` and
`nlp_isac.model.energy`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nlp_isac.core.covariance import CovarianceFactor, sensing_power_w
from nlp_isac.core.result import beams
from nlp_isac.core.scenario import Scenario
from nlp_isac.model import energy, nodes, secrecy

__all__ = ["SlotReport", "slot_report"]


@dataclass(frozen=True)
class SlotReport:
    """Per-slot quantities of one design (N slots, K users, T targets, J eavesdroppers).

    Eavesdropper quantities are worst cases over the error disk (`nlp_isac.model.uncertainty`):
    an exactly known eavesdropper is evaluated at its position, one with a disk at its worst
    position for the rate and by the rigorous lower bound for the cap margin; its beampattern
    gain and cap are those at the estimated position. The eavesdroppers' rates are per
    stream: stream k is user k's (`nlp_isac.model.secrecy`). The single-user views
    (`sinr_user`, `rate_user_bps_hz`, `sinr_eavesdroppers`, `rate_eavesdroppers_bps_hz`,
    `worst_eavesdropper`, `rate_eavesdropper_bps_hz`) are row 0 of the per-user fields and
    exist for K = 1 only.

    Attributes
    ----------
    info_power_w, sensing_power_w, total_power_w : (N,) float
        sum_k ||b_k[n]||^2, tr A_s[n] and their sum, W (13e).
    sinr_per_user, rate_per_user_bps_hz : (K, N) float
        gamma_k[n] and R_k[n] = log2(1 + gamma_k[n]).
    sinr_eavesdroppers_per_user, rate_eavesdroppers_per_user_bps_hz : (K, J, N) float
        Worst SINR and rate of each eavesdropper over its disk, on each user's stream.
    worst_eavesdropper_per_user : (K, N) int
        Index j (0-based) of the eavesdropper with the largest rate on stream k in slot n
        (the first of equal ones).
    rate_eavesdropper_per_user_bps_hz : (K, N) float
        R_{e,k}[n], the rate of that eavesdropper.
    secrecy_rate_per_user_bps_hz : (K, N) float
        [R_k[n] - R_{e,k}[n]]^+.
    secrecy_rate_bps_hz : (N,) float
        Their sum over the users (K = 1: [R_u[n] - R_e[n]]^+).
    beampattern_targets_w, target_floors_w, target_margins : (T, N) float
        zeta_t[n] (whole covariance), the floor Gamma_t d_t^2 (13c) and the scaled margin
        zeta_t/floor - 1.
    beampattern_eavesdroppers_w, eavesdropper_caps_w : (J, N) float
        zeta_e[n] and the cap Gamma_e d_e^2 (13d) at the estimated position.
    eavesdropper_margins : (J, N) float
        1 - zeta_e / cap, the least over the disk (a rigorous lower bound).
    energy_j : (N-1,) float
        Propulsion energy of the flight from slot n to n+1, J (`nlp_isac.model.energy`).
    """

    info_power_w: np.ndarray
    sensing_power_w: np.ndarray
    total_power_w: np.ndarray
    sinr_per_user: np.ndarray
    rate_per_user_bps_hz: np.ndarray
    sinr_eavesdroppers_per_user: np.ndarray
    rate_eavesdroppers_per_user_bps_hz: np.ndarray
    worst_eavesdropper_per_user: np.ndarray
    rate_eavesdropper_per_user_bps_hz: np.ndarray
    secrecy_rate_per_user_bps_hz: np.ndarray
    secrecy_rate_bps_hz: np.ndarray
    beampattern_targets_w: np.ndarray
    target_floors_w: np.ndarray
    target_margins: np.ndarray
    beampattern_eavesdroppers_w: np.ndarray
    eavesdropper_caps_w: np.ndarray
    eavesdropper_margins: np.ndarray
    energy_j: np.ndarray

    def _one(self, name: str) -> np.ndarray:
        per_user = getattr(self, name)
        if per_user.shape[0] != 1:
            raise ValueError(f"{per_user.shape[0]} users: read SlotReport.{name}")
        return per_user[0]

    @property
    def sinr_user(self) -> np.ndarray:
        """gamma_u[n] of the one user, (N,) (K = 1)."""
        return self._one("sinr_per_user")

    @property
    def rate_user_bps_hz(self) -> np.ndarray:
        """R_u[n] of the one user, (N,) (K = 1)."""
        return self._one("rate_per_user_bps_hz")

    @property
    def sinr_eavesdroppers(self) -> np.ndarray:
        """Worst SINR of each eavesdropper, (J, N) (K = 1)."""
        return self._one("sinr_eavesdroppers_per_user")

    @property
    def rate_eavesdroppers_bps_hz(self) -> np.ndarray:
        """Worst rate of each eavesdropper, (J, N) (K = 1)."""
        return self._one("rate_eavesdroppers_per_user_bps_hz")

    @property
    def worst_eavesdropper(self) -> np.ndarray:
        """The worst eavesdropper's 0-based index j per slot, (N,) int (K = 1)."""
        return self._one("worst_eavesdropper_per_user")

    @property
    def rate_eavesdropper_bps_hz(self) -> np.ndarray:
        """R_e[n], the worst eavesdropper's rate, (N,) (K = 1)."""
        return self._one("rate_eavesdropper_per_user_bps_hz")


def slot_report(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray) -> SlotReport:
    """The `SlotReport` of design (rho (N, 2) m, b (N, K, M) or (N, M) for K = 1,
    A_s (N, M, M) or its `nlp_isac.core.covariance.CovarianceFactor`, read from V) in
    scenario ``sc``.

    Built from `nlp_isac.model.nodes`, `nlp_isac.model.secrecy` (`evaluate`, `margins`) and
    `nlp_isac.model.energy`; nothing is recomputed here in another way.
    """
    rho = np.asarray(rho, dtype=float)
    b = beams(np.asarray(b, dtype=complex))
    A = A if isinstance(A, CovarianceFactor) else np.asarray(A, dtype=complex)
    nd = nodes.nodes(sc, rho)
    t, e = nd.targets, nd.eavesdroppers
    info = np.sum(np.sum(np.abs(b) ** 2, axis=-1), axis=-1)
    sens = sensing_power_w(A)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        # a design read back that fails verification (bytes changed on disk) may overflow:
        # its table shows inf or nan, the verifier says why; no warning
        v = secrecy.evaluate(sc, rho, b, A, nd)
    g_u, r_u, r_e = v.sinr_u, v.rate_u, v.rate_e                   # (K, N), (K, N), (K, J, N)
    # exactly known eavesdroppers: their SINR as computed (the paper's numbers, bit for
    # bit); a disk: the SINR of its worst position, 2^R - 1
    g_e = np.array(v.sinr_e)
    disk = np.asarray(sc.error_m) > 0.0
    g_e[:, disk] = np.exp2(r_e[:, disk]) - 1.0
    worst = np.argmax(r_e, axis=1)                                  # (K, N)
    r_worst = np.take_along_axis(r_e, worst[:, None, :], axis=1)[:, 0, :]
    per_user = np.maximum(r_u - r_worst, 0.0)
    mg = secrecy.margins_of(sc, rho, v)
    return SlotReport(
        info_power_w=info, sensing_power_w=sens, total_power_w=info + sens,
        sinr_per_user=g_u, rate_per_user_bps_hz=r_u, sinr_eavesdroppers_per_user=g_e,
        rate_eavesdroppers_per_user_bps_hz=r_e,
        worst_eavesdropper_per_user=worst.astype(np.int64),
        rate_eavesdropper_per_user_bps_hz=r_worst, secrecy_rate_per_user_bps_hz=per_user,
        secrecy_rate_bps_hz=np.sum(per_user, axis=0),
        beampattern_targets_w=np.stack([secrecy.beampattern(nd.phi[k], b, A)
                                        for k in range(t.start, t.stop)]),
        target_floors_w=nodes.target_threshold_w(sc, nd.d[t]),
        target_margins=np.asarray(mg.target),
        beampattern_eavesdroppers_w=np.stack([secrecy.beampattern(nd.phi[k], b, A)
                                              for k in range(e.start, e.stop)]),
        eavesdropper_caps_w=nodes.eavesdropper_threshold_w(sc, nd.d[e]),
        eavesdropper_margins=np.asarray(mg.eavesdropper),
        energy_j=energy.energy_per_slot_j(sc, rho),
    )
