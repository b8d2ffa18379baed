"""Method comparison: a tidy table, a value-against-time scatter and Dolan–Moré profiles.

An *instance* is one problem every method was asked to solve: a scheme of a results file
(`nlp-isac compare`: several methods per scheme), or a (scheme, point, run) of a sweep of
several methods. `comparison_rows` gives one `Row` per (instance, method) it ran on (a
method that does not apply to a scheme, or a sweep entry not run yet, has none):

* ``ratio`` is the value over the certified global bound of the instance (the ``global``
  result's ``stats["upper_bound_bps_hz"]`` with ``stats["bound_certified"]``), else over the
  best verified value of the instance; ``reference`` says which (``"bound"``, ``"best"``).
* an unverified result (failed, infeasible) has no value: NaN, an empty CSV field.

Performance profiles (Dolan and Moré, Math. Program. 91, 2002): for method m,
rho_m(tau) = fraction of the instances where m is within a factor tau of the best method,
r_pm = t_pm / min_m t_pm for the solve time and r_pm = max_m F_pm / F_pm for the value F
(a maximised rate). A failure (unverified, or a value <= 0) has r_pm = inf: it never
counts. The profiles use the instances on which every drawn method ran.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter

from nlp_isac.core.result import Result
from nlp_isac.io import files
from nlp_isac.report.style import figure_width, legend_columns, new_figure, styled
from nlp_isac.study.data import NOT_APPLICABLE, NOT_RUN

__all__ = ["COLUMNS", "Row", "comparison_rows", "methods_of", "performance_profile",
           "plot_method_scatter", "plot_performance_profiles", "profile_ratios",
           "write_comparison_csv"]

#: Ratios r_ps <= 1 + TIE_RTOL count as 1: two methods that reach the same design give
#: values that differ in the last bits (3.098955580640015 and ...0158).
TIE_RTOL = 1e-9
#: Columns of the tidy table (`write_comparison_csv`).
COLUMNS = ("instance", "scheme", "method", "value_bps_hz", "bound_bps_hz", "reference",
           "ratio", "time_s", "status")


@dataclass(frozen=True)
class Row:
    """One (instance, method): verified value (NaN: none), certified bound (NaN: none),
    ``ratio`` = value / reference, the solve time and the status."""

    instance: str
    scheme: str
    method: str
    value: float
    bound: float
    reference: str
    ratio: float
    time_s: float
    status: str


def _bound(results: Mapping[tuple[str, str], Result], scheme: str) -> float:
    g = results.get((scheme, "global"))
    if g is None or not g.stats.get("bound_certified", False):
        return math.nan
    ub = float(g.stats.get("upper_bound_bps_hz", math.nan))
    return ub if math.isfinite(ub) and ub > 0 else math.nan


def _rows(entries: list[tuple[str, str, str, float, float, float, str]]) -> list[Row]:
    """Rows from (instance, scheme, method, value, bound, time, status), the ratio to the
    bound when there is one, else to the best value of the instance."""
    best: dict[str, float] = {}
    for inst, _, _, value, _, _, _ in entries:
        if math.isfinite(value):
            best[inst] = max(best.get(inst, -math.inf), value)
    out = []
    for inst, scheme, method, value, bound, time_s, status in entries:
        ref, den = ("bound", bound) if math.isfinite(bound) else ("best", best.get(inst, 0.0))
        ratio = value / den if math.isfinite(value) and den > 0 else math.nan
        out.append(Row(inst, scheme, method, value, bound, ref, ratio, time_s, status))
    return out


def _from_results(results: Mapping[tuple[str, str], Result]) -> list[tuple[Any, ...]]:
    out = []
    for (scheme, method), r in sorted(results.items()):
        value = float(r.objective) if r.verified else math.nan
        out.append((scheme, scheme, method, value, _bound(results, scheme),
                    float(r.solve_time_s), str(r.status)))
    return out


def _from_sweep(sweep: Any) -> list[tuple[Any, ...]]:
    cfg = sweep.config
    out = []
    for (q, s, p, r), status in np.ndenumerate(sweep.statuses):
        if status in (NOT_APPLICABLE, NOT_RUN):
            continue
        point = ",".join(f"{k}={v}" for k, v in cfg.point(p).items())
        rate = float(sweep.rates[q, s, p, r])
        out.append((f"{cfg.schemes[s]}|{point}|run={r}", cfg.schemes[s], cfg.methods[q],
                    rate, math.nan, float(sweep.solve_times[q, s, p, r]), str(status)))
    return out


def comparison_rows(results: Mapping[tuple[str, str], Result] | None = None,
                    sweep: Any = None) -> list[Row]:
    """The tidy table of ``results`` (``{(scheme, method): Result}``) and/or a sweep
    (`nlp_isac.study.data.SweepData`), one `Row` per (instance, method)."""
    entries: list[tuple[Any, ...]] = []
    if results:
        entries += _from_results(results)
    if sweep is not None:
        entries += _from_sweep(sweep)
    return _rows(entries)


def methods_of(rows: Iterable[Row]) -> list[str]:
    """The methods of ``rows``, ``ao`` first, then by name."""
    return sorted({r.method for r in rows}, key=lambda m: (m != "ao", m))


def profile_ratios(costs: np.ndarray) -> np.ndarray:
    """(P, S) performance ratios r_ps = c_ps / min_s c_ps of (P, S) costs (lower is better);
    a cost that is not finite and > 0 is a failure (inf), as is every method of an instance
    that all fail; a ratio within `TIE_RTOL` of 1 is 1."""
    c = np.asarray(costs, dtype=float)
    c = np.where(np.isfinite(c) & (c > 0), c, np.inf)
    best = c.min(axis=1, keepdims=True)
    with np.errstate(invalid="ignore"):
        r = c / best
    r = np.where(r <= 1.0 + TIE_RTOL, 1.0, r)  # equal values but for rounding: both best
    return np.where(np.isfinite(best), r, np.inf)


def performance_profile(costs: np.ndarray, taus: Sequence[float] | np.ndarray) -> np.ndarray:
    """(S, T) rho_s(tau) = fraction of the P instances with r_ps <= tau (`profile_ratios`)."""
    r = profile_ratios(costs)
    t = np.asarray(taus, dtype=float)
    return np.mean(r[:, :, None] <= t[None, None, :], axis=0)


def profile_costs(rows: Sequence[Row], methods: Sequence[str]
                  ) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(instances, time costs (P, S), value costs 1/F (P, S)) over the instances every one
    of ``methods`` ran on; a failed method has cost inf in both."""
    by: dict[str, dict[str, Row]] = {}
    for r in rows:
        by.setdefault(r.instance, {})[r.method] = r
    inst = [i for i, d in by.items() if all(m in d for m in methods)]
    t = np.full((len(inst), len(methods)), np.inf)
    v = np.full_like(t, np.inf)
    for p, i in enumerate(inst):
        for s, m in enumerate(methods):
            row = by[i][m]
            if math.isfinite(row.value) and row.value > 0:
                v[p, s] = 1.0 / row.value
                if math.isfinite(row.time_s):
                    t[p, s] = max(row.time_s, 1e-9)
    return inst, t, v


def _style(j: int) -> dict[str, Any]:
    return dict(color=f"C{j % 10}", marker="os^Dv<>p"[j % 8],
                ls=("-", "--", ":", "-.")[j % 4])


def _log_ticks(axis: Any) -> None:
    """A log axis labelled 0.1, 0.2, 0.5, 1, 2, 5, ... in plain numbers (matplotlib's
    labelled minor ticks of a short range overlapped)."""
    axis.axes.set_xscale("log")
    axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def _reference_label(rows: Sequence[Row]) -> str:
    refs = {r.reference for r in rows if math.isfinite(r.ratio)}
    if refs == {"bound"}:
        return "value / certified global bound"
    if refs == {"best"} or not refs:
        return "value / best value of the instance"
    return "value / certified bound (else best value)"


@styled
def plot_method_scatter(rows: Sequence[Row], *, width: float | str | None = None
                        ) -> tuple[Figure, Any]:
    """Value ratio (`Row.ratio`) against solve time, one marker per method; the y label
    says whether the ratio is to the certified bound or to the instance's best value."""
    methods = methods_of(rows)
    w = figure_width(width)
    fig, ax = new_figure(w, 0.85 * w)
    for j, m in enumerate(methods):
        mine = [r for r in rows if r.method == m and math.isfinite(r.ratio)
                and math.isfinite(r.time_s)]
        st = _style(j)
        ran = sum(1 for r in rows if r.method == m)
        ax.scatter([max(r.time_s, 1e-3) for r in mine], [r.ratio for r in mine], s=18,
                   marker=st["marker"], facecolor="none" if j else st["color"],
                   edgecolor=st["color"], linewidth=0.9, zorder=3 + j,
                   label=m if len(mine) == ran else f"{m} ({len(mine)} of {ran} verified)")
    _log_ticks(ax.xaxis)
    ax.set_xlabel("solve time (s)")
    ax.set_ylabel(_reference_label(rows))
    ratios = [r.ratio for r in rows if math.isfinite(r.ratio)]
    lo = min(ratios, default=0.9)
    span = max(1.0 - lo, 0.01)
    ax.set_ylim(lo - 0.1 * span, max(1.0, max(ratios, default=1.0)) + 0.1 * span)
    ax.axhline(1.0, color="0.5", lw=0.6, ls=":", zorder=1)
    ax.grid(True, alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=legend_columns(labels, w))
    return fig, ax


def _steps(ratios: np.ndarray, top: float) -> tuple[np.ndarray, np.ndarray]:
    """The profile of one method as a step curve from tau = 1 to ``top``."""
    finite = np.sort(ratios[np.isfinite(ratios)])
    taus = np.concatenate([[1.0], finite, [top]])
    rho = np.searchsorted(finite, taus, side="right") / max(ratios.size, 1)
    return taus, rho


@styled
def plot_performance_profiles(rows: Sequence[Row], *, width: float | str | None = None
                              ) -> tuple[Figure, np.ndarray]:
    """Dolan–Moré profiles of the solve time (top, log tau) and the value (bottom)."""
    methods = methods_of(rows)
    inst, t_cost, v_cost = profile_costs(rows, methods)
    w = figure_width(width)
    fig, axes = new_figure(w, 1.3 * w, nrows=2, ncols=1)
    axes = np.asarray(axes).ravel()
    for ax, cost, what in ((axes[0], t_cost, "time"), (axes[1], v_cost, "value")):
        r = profile_ratios(cost)
        finite = r[np.isfinite(r)]
        top = max(float(finite.max()) if finite.size else 1.0, 1.0)
        top = top * 1.5 if what == "time" else 1.0 + max(1.2 * (top - 1.0), 0.01)
        for j, m in enumerate(methods):
            taus, rho = _steps(r[:, j], top)
            st = _style(j)
            ax.step(taus, rho, where="post", color=st["color"], ls=st["ls"], lw=1.2,
                    zorder=3 + j, label=m)
        if what == "time":
            _log_ticks(ax.xaxis)
        ax.set_xlim(1.0, top)
        ax.set_ylim(-0.03, 1.05)
        ax.yaxis.set_major_locator(MaxNLocator(nbins=5))
        ax.set_xlabel(r"$\tau$: time $\leq \tau\,\times$ the fastest" if what == "time"
                      else r"$\tau$: value $\geq$ the best / $\tau$")
        ax.set_ylabel(r"$\rho_m(\tau)$, " + what)
        ax.grid(True, alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", title=f"{len(inst)} instances",
               ncols=legend_columns(labels, w))
    return fig, axes


def write_comparison_csv(path: str | Path, rows: Sequence[Row]) -> Path:
    """The tidy table (`COLUMNS`) as CSV, staged (NaN: an empty field)."""
    path = Path(path)

    def num(x: float) -> str:
        return repr(float(x)) if math.isfinite(x) else ""

    with files.staged_path(path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([r.instance, r.scheme, r.method, num(r.value), num(r.bound),
                        r.reference, num(r.ratio), num(r.time_s), r.status])
    return path
