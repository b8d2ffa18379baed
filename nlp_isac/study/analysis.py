"""Analysis of a Monte Carlo sweep: means with confidence intervals, the paper's qualitative
claims as pass/fail checks, and timing tables.

The functions take a `nlp_isac.study.data.SweepData` (as read by
`nlp_isac.study.sweep_file.read_sweep`) and return plain arrays, dicts or `Check` records;
nothing here solves or writes. The per-slot report of one design is `nlp_isac.model.report`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from nlp_isac.core.schemes import baselines_of, own_schemes, relaxations_of
from nlp_isac.study.data import SweepData

__all__ = ["Check", "floor_checks", "summarize", "summarize_rates", "timing_table"]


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
    return summarize_rates(data.rate_bps_hz, paired=paired, level=level)


def summarize_rates(rates: np.ndarray, *, paired: bool = False, level: float = 0.95
                    ) -> dict[str, np.ndarray]:
    """`summarize` of a (S, P, R) array of rates (schemes, points, runs), e.g. one method's
    ``SweepData.rates[q]``; each result is (S, P)."""
    from scipy import stats  # deferred: scipy.stats takes seconds to import (the intervals)

    x = np.array(rates, dtype=float)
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

    For every M: the mean of ``proposed`` (the scheme of its own,
    `nlp_isac.core.schemes.own_schemes`) is at least that of each of its baselines
    (``straight_flight``, ``mrt``; over the runs where both have a verified rate); each of its
    relaxations (``no_sensing_security``) is at least it on every paired run (to ``rtol``);
    and its mean rises with M. Checks whose schemes were not run are left out.
    """
    idx = {s: i for i, s in enumerate(data.schemes)}
    x = data.rate_bps_hz
    ants = data.config.antennas
    out: list[Check] = []
    name = next(iter(own_schemes()), "")
    if name not in idx:
        return out
    p = x[idx[name]]
    for other in (s for s in baselines_of(name) if s in idx):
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
        out.append(Check(f"mean {name} >= mean {other}", not bad and bool(parts),
                         "; ".join(parts) + (f"; fails at M={bad}" if bad else "")))
    for relax in (s for s in relaxations_of(name) if s in idx):
        q = x[idx[relax]]
        both = np.isfinite(p) & np.isfinite(q)
        gap = np.where(both, q - p, np.inf)
        tol = rtol * np.maximum(1.0, np.abs(np.where(both, p, 0.0)))
        worse = both & (gap < -tol)
        worst = float(np.min(np.where(both, gap, np.inf))) if both.any() else float("nan")
        out.append(Check(f"{relax} >= {name} on every paired run",
                         bool(both.any()) and not worse.any(),
                         f"{int(both.sum())} paired runs, {int(worse.sum())} below, smallest "
                         f"difference {worst:.3g} bps/Hz"))
    means = [float(np.nanmean(p[k])) if np.isfinite(p[k]).any() else float("nan")
             for k in range(len(ants))]
    if len(ants) > 1:
        order = np.argsort(ants)
        seq = [means[i] for i in order]
        rising = all(b > a for a, b in zip(seq, seq[1:], strict=False))
        out.append(Check(f"mean {name} rises with M", rising,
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
