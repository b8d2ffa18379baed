"""Analysis of designs and of a Monte Carlo sweep: the per-slot report of one design, means
with confidence intervals, the paper's qualitative claims as pass/fail checks, and timing
tables.

`slot_report` is the one per-slot table of a design (powers, SINRs and rates of the user and
of every eavesdropper, which eavesdropper is the worst, every target's and eavesdropper's
beampattern, threshold and margin, the propulsion energy), read by the results file
(`nlp_isac.io.storage`), the CSV export, the figures and the ``reproduce`` checks. The other
functions take a `nlp_isac.io.storage.SweepData` (as read by `nlp_isac.io.storage.read_sweep`) and
return plain arrays, dicts or `Check` records; nothing here solves or writes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from nlp_isac.core.scenario import Scenario
from nlp_isac.model import secrecy as model

if TYPE_CHECKING:
    from nlp_isac.io.storage import SweepData

__all__ = ["Check", "SlotReport", "floor_checks", "slot_report", "summarize", "timing_table"]


@dataclass(frozen=True)
class SlotReport:
    """Per-slot quantities of one design (N slots, T targets, J eavesdroppers).

    Eavesdropper quantities are worst cases over the error disk (`nlp_isac.model.uncertainty`):
    an exactly known eavesdropper is evaluated at its position, one with a disk at its worst
    position for the rate and by the rigorous lower bound for the cap margin; its beampattern
    gain and cap are those at the estimated position.

    Attributes
    ----------
    info_power_w, sensing_power_w, total_power_w : (N,) float
        ||b[n]||^2, tr A_s[n] and their sum, W (13e).
    sinr_user, rate_user_bps_hz : (N,) float
        gamma_u[n] and R_u[n] = log2(1 + gamma_u[n]).
    sinr_eavesdroppers, rate_eavesdroppers_bps_hz : (J, N) float
        Worst SINR and rate of each eavesdropper over its disk.
    worst_eavesdropper : (N,) int
        Index j (0-based) of the eavesdropper with the largest rate in slot n (the first of
        equal ones).
    rate_eavesdropper_bps_hz : (N,) float
        R_e[n], the rate of the worst eavesdropper.
    secrecy_rate_bps_hz : (N,) float
        [R_u[n] - R_e[n]]^+.
    beampattern_targets_w, target_floors_w, target_margins : (T, N) float
        zeta_t[n], the floor Gamma_t d_t^2 (13c) and the scaled margin zeta_t/floor - 1.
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
    sinr_user: np.ndarray
    rate_user_bps_hz: np.ndarray
    sinr_eavesdroppers: np.ndarray
    rate_eavesdroppers_bps_hz: np.ndarray
    worst_eavesdropper: np.ndarray
    rate_eavesdropper_bps_hz: np.ndarray
    secrecy_rate_bps_hz: np.ndarray
    beampattern_targets_w: np.ndarray
    target_floors_w: np.ndarray
    target_margins: np.ndarray
    beampattern_eavesdroppers_w: np.ndarray
    eavesdropper_caps_w: np.ndarray
    eavesdropper_margins: np.ndarray
    energy_j: np.ndarray


def slot_report(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray) -> SlotReport:
    """The `SlotReport` of design (rho (N, 2) m, b (N, M), A_s (N, M, M)) in scenario ``sc``.

    Built from `nlp_isac.model.secrecy` (`nodes`, `eavesdropper_rates`, `margins`) and
    `nlp_isac.model.energy`; nothing is recomputed here in another way.
    """
    from nlp_isac.model import energy

    rho = np.asarray(rho, dtype=float)
    b = np.asarray(b, dtype=complex)
    A = np.asarray(A, dtype=complex)
    nd = model.nodes(sc, rho)
    t, e = nd.targets, nd.eavesdroppers
    info = np.sum(np.abs(b) ** 2, axis=-1)
    sens = np.real(np.trace(A, axis1=-2, axis2=-1))
    g_u = model.sinr(nd.h[nd.user], b, A)
    r_u = np.log2(1.0 + g_u)
    r_e = model.eavesdropper_rates(sc, rho, b, A, nd)
    # exactly known eavesdroppers: their SINR as computed (the paper's numbers, bit for
    # bit); a disk: the SINR of its worst position, 2^R - 1
    g_e = np.stack([model.sinr(nd.h[k], b, A) for k in range(e.start, e.stop)])
    disk = np.asarray(sc.error_m) > 0.0
    g_e[disk] = np.exp2(r_e[disk]) - 1.0
    worst = np.argmax(r_e, axis=0)
    r_worst = r_e[worst, np.arange(r_e.shape[1])]
    mg = model.margins(sc, rho, b, A)
    return SlotReport(
        info_power_w=info, sensing_power_w=sens, total_power_w=info + sens,
        sinr_user=g_u, rate_user_bps_hz=r_u, sinr_eavesdroppers=g_e,
        rate_eavesdroppers_bps_hz=r_e, worst_eavesdropper=worst.astype(np.int64),
        rate_eavesdropper_bps_hz=r_worst,
        secrecy_rate_bps_hz=np.maximum(r_u - r_worst, 0.0),
        beampattern_targets_w=np.stack([model.beampattern(nd.phi[k], b, A)
                                        for k in range(t.start, t.stop)]),
        target_floors_w=model.target_threshold_w(sc, nd.d[t]),
        target_margins=np.asarray(mg.target),
        beampattern_eavesdroppers_w=np.stack([model.beampattern(nd.phi[k], b, A)
                                              for k in range(e.start, e.stop)]),
        eavesdropper_caps_w=model.eavesdropper_threshold_w(sc, nd.d[e]),
        eavesdropper_margins=np.asarray(mg.eavesdropper),
        energy_j=energy.energy_per_slot_j(sc, rho),
    )


def summarize(data: SweepData, *, paired: bool = False, level: float = 0.95
              ) -> dict[str, np.ndarray]:
    """Mean average secrecy rate per scheme and M with a confidence interval.

    Parameters
    ----------
    data : SweepData
    paired : bool
        Use, for each M, only the runs where every scheme has a verified rate (a paired
        comparison); otherwise each scheme uses all its verified runs.
    level : float
        Confidence level of the Student-t interval of the mean.

    Returns
    -------
    dict
        ``mean``, ``half_width`` (the interval is mean +- half_width), ``std``, ``n`` (number of
        runs used), each (S, K). ``mean`` is NaN where no run is available; ``std`` and
        ``half_width`` are NaN where fewer than two runs are (one run says nothing about
        the spread).
    """
    from scipy import stats

    x = np.array(data.rate_bps_hz, dtype=float)
    if paired:
        ok = np.all(np.isfinite(x), axis=0, keepdims=True)
        x = np.where(ok, x, np.nan)
    n = np.sum(np.isfinite(x), axis=-1)
    S, K = n.shape
    mean = np.full((S, K), np.nan)
    std = np.full((S, K), np.nan)
    half = np.full((S, K), np.nan)
    for s in range(S):
        for k in range(K):
            v = x[s, k][np.isfinite(x[s, k])]
            if v.size == 0:
                continue
            mean[s, k] = v.mean()
            if v.size > 1:
                std[s, k] = v.std(ddof=1)
                t = stats.t.ppf(0.5 + level / 2.0, v.size - 1)
                half[s, k] = t * std[s, k] / math.sqrt(v.size)
            # one run: the spread and the interval are undefined (NaN), not zero
    return {"mean": mean, "half_width": half, "std": std, "n": n}



@dataclass(frozen=True)
class Check:
    """One pass/fail check of a study, with the numbers behind it."""

    name: str
    ok: bool
    detail: str


def floor_checks(data: SweepData, *, rtol: float = 1e-6) -> list[Check]:
    """The paper's qualitative claims about the sweep, checked on paired runs.

    For every M: the mean of ``proposed`` is at least that of ``straight_flight`` and of
    ``mrt`` (over the runs where both have a verified rate); ``no_sensing_security`` is at
    least ``proposed`` on every paired run (to ``rtol``); and the mean of ``proposed`` rises
    with M. Checks whose schemes were not run are left out.
    """
    idx = {s: i for i, s in enumerate(data.schemes)}
    x = data.rate_bps_hz
    ants = data.config.antennas
    out: list[Check] = []
    if "proposed" not in idx:
        return out
    p = x[idx["proposed"]]
    for other in ("straight_flight", "mrt"):
        if other not in idx:
            continue
        o = x[idx[other]]
        bad, parts = [], []
        for k, m in enumerate(ants):
            both = np.isfinite(p[k]) & np.isfinite(o[k])
            if not both.any():
                continue
            mp, mo = float(p[k][both].mean()), float(o[k][both].mean())
            parts.append(f"M={m}: {mp:.3f} vs {mo:.3f} (n={int(both.sum())})")
            if mp < mo:
                bad.append(m)
        out.append(Check(f"mean proposed >= mean {other}", not bad and bool(parts),
                         "; ".join(parts) + (f"; fails at M={bad}" if bad else "")))
    if "no_sensing_security" in idx:
        q = x[idx["no_sensing_security"]]
        both = np.isfinite(p) & np.isfinite(q)
        gap = np.where(both, q - p, np.inf)
        tol = rtol * np.maximum(1.0, np.abs(np.where(both, p, 0.0)))
        worse = both & (gap < -tol)
        worst = float(np.min(np.where(both, gap, np.inf))) if both.any() else float("nan")
        out.append(Check("no_sensing_security >= proposed on every paired run",
                         bool(both.any()) and not worse.any(),
                         f"{int(both.sum())} paired runs, {int(worse.sum())} below, smallest "
                         f"difference {worst:.3g} bps/Hz"))
    means = [float(np.nanmean(p[k])) if np.isfinite(p[k]).any() else float("nan")
             for k in range(len(ants))]
    if len(ants) > 1:
        order = np.argsort(ants)
        seq = [means[i] for i in order]
        rising = all(b > a for a, b in zip(seq, seq[1:], strict=False))
        out.append(Check("mean proposed rises with M", rising,
                         ", ".join(f"M={ants[i]}: {means[i]:.3f}" for i in order)))
    return out


def timing_table(data: SweepData, *, runs: int | None = None) -> dict[str, Any]:
    """Measured wall time per instance and M, and the projected time of a full sweep.

    Parameters
    ----------
    runs : int, optional
        Runs of the projected sweep (default the config's).

    Returns
    -------
    dict
        ``antennas``, ``n``, ``median_s``, ``mean_s``, ``max_s`` (lists per M, from the
        instance wall times on the workers, all schemes included) and ``projected_serial_s``:
        ``runs * sum_M mean_s`` (one worker; divide by the number of workers for a pool).
    """
    runs = data.config.runs if runs is None else runs
    t = data.instance_time_s
    out: dict[str, Any] = {"antennas": list(data.config.antennas), "n": [], "median_s": [],
                           "mean_s": [], "max_s": []}
    for k in range(len(data.config.antennas)):
        v = t[k][np.isfinite(t[k])]
        out["n"].append(int(v.size))
        out["median_s"].append(float(np.median(v)) if v.size else float("nan"))
        out["mean_s"].append(float(v.mean()) if v.size else float("nan"))
        out["max_s"].append(float(v.max()) if v.size else float("nan"))
    out["projected_serial_s"] = float(runs * np.nansum(out["mean_s"]))
    out["projected_runs"] = runs
    return out
