"""The paper's figures from stored results (matplotlib, no pyplot state).

Every function takes stored designs (``{(scheme, method): Result}`` as returned by
`nlp_isac.io.results_file.read_results`, or a `nlp_isac.study.data.SweepData`) and returns
``(fig, ax)`` (``ax`` is an array of two axes for the beampattern). Figures are plain
`matplotlib.figure.Figure` objects, so nothing depends on an interactive backend; save them
with `save_figure` or ``fig.savefig``.

=========================  ===========================================================
function                   paper figure
=========================  ===========================================================
`plot_trajectories`        trajectories of the proposed design and the benchmark without
                           sensing security, with the straight line and the nodes
`plot_power`               power allocation ||b[n]||^2 and tr(A_s[n]) over the slots
`plot_energy`              propulsion energy per slot and its running total against the
                           budget (scenarios with ``energy_budget_j``; not in the paper)
`plot_beampattern`         beampattern gain over the ground at one slot (two panels)
`plot_secrecy_vs_antennas` average secrecy rate versus M with 95 % confidence bands
`plot_convergence`         the objective along each method's own iterations (AO outer,
                           IPOPT) or against time, one panel per scheme and axis
`plot_secrecy_map`         the per-position optimum F*(rho) over the reachable region
                           (method ``global``) with every method's trajectory drawn over
                           it (not in the paper)
=========================  ===========================================================

Journal style (`nlp_isac.report.style`): print width ``"column"`` (3.5 in), ``"page"``
(7.16 in) or inches, 8-pt text, TrueType fonts in PDF/PS; no titles (panel labels "(a) ..."),
legends outside the data (tests/test_figures_layout.py). Several methods: the comparison
figures of `nlp_isac.report.comparison` (`iter_figures`, `write_figures`). Degenerate data
(one M, one iteration) keeps sensible axis limits.
"""

from __future__ import annotations

import math
import os
import textwrap
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib import patheffects
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Ellipse
from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter

from nlp_isac.core import covariance
from nlp_isac.core.errors import OutputWriteError, ResultsFileError, ScenarioError
from nlp_isac.core.result import Result
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.io import files
from nlp_isac.model import energy, secrecy
from nlp_isac.model.report import slot_report
from nlp_isac.report import comparison
from nlp_isac.report.style import (
    STYLE,
    WIDTHS_IN,
    figure_width,
    legend_columns,
    new_figure,
    styled,
)
from nlp_isac.study.analysis import summarize

__all__ = [
    "CONVERGENCE_AXES",
    "IPOPT_AXIS",
    "OUTER_AXIS",
    "STYLE",
    "TIME_AXIS",
    "WIDTHS_IN",
    "compared_rows",
    "convergence_line",
    "figure_width",
    "iter_figures",
    "plot_beampattern",
    "plot_convergence",
    "plot_energy",
    "plot_power",
    "plot_secrecy_map",
    "plot_secrecy_vs_antennas",
    "plot_trajectories",
    "save_figure",
    "write_figures",
]

Results = Mapping[tuple[str, str], Result]

_METHOD_STYLES = ("-", "--", ":", "-.")
_NODE_STYLE = {
    "user": dict(marker="^", color="tab:blue", label="user"),
    "target": dict(marker="D", color="tab:green", label="target"),
    "eavesdropper": dict(marker="X", color="tab:red", label="eavesdropper"),
}
#: The schemes whose designs the trajectory, power and beampattern figures draw: those that
#: are no baseline (`nlp_isac.core.schemes.SchemeSpec.baseline_of`).
DESIGN_SCHEMES = tuple(s.name for s in SCHEMES.values() if s.baseline_of is None)

# --------------------------------------------------------------------------- helpers
def _label(scheme: str) -> str:
    return SCHEMES[scheme].label if scheme in SCHEMES else scheme


def _color(scheme: str, i: int = 0) -> str:
    return (SCHEMES[scheme].color if scheme in SCHEMES else "") or f"C{(i + 4) % 10}"


def _marker(scheme: str) -> str:
    return (SCHEMES[scheme].marker if scheme in SCHEMES else "") or "o"


def _capped(scheme: str) -> bool:
    """Whether ``scheme`` keeps the eavesdropper cap (13d) (an unknown name: it does)."""
    return SCHEMES[scheme].sensing_security if scheme in SCHEMES else True


def pick(results: Results, scheme: str, method: str | None = None) -> Result:
    """The stored design of ``scheme`` (with ``method``, or the only/"ao" one).

    Raises
    ------
    ResultsFileError
        When the results hold no design for ``scheme`` (and ``method``).
    """
    have = sorted(k for k in results if k[0] == scheme)
    if method is not None:
        if (scheme, method) in results:
            return results[(scheme, method)]
    elif have:
        methods = [m for _, m in have]
        return results[(scheme, "ao" if "ao" in methods else methods[0])]
    held = ", ".join(f"{s}/{m}" for s, m in sorted(results)) or "nothing"
    want = f"{scheme}/{method}" if method else scheme
    raise ResultsFileError(f"the results hold no design for {want} (they hold {held})")


def _plot_nodes(ax: Any, sc: Scenario, *, labels: bool = True, size: float = 36.0) -> None:
    """Every ground node: each user, each target and each eavesdropper (numbered 1.. when a
    role has several, as the ``user``, ``target`` and ``eavesdropper`` axes of the HDF5
    files: U1..UK, t1.., e1..), and the error disk around each eavesdropper with a radius > 0
    (dashed circle)."""
    groups = {"user": np.asarray(sc.users, dtype=float),
              "target": np.asarray(sc.targets, dtype=float),
              "eavesdropper": np.asarray(sc.eavesdroppers, dtype=float)}
    for node, pts in groups.items():
        style = _NODE_STYLE[node]
        name = style["label"] + ("s" if len(pts) > 1 else "")
        ax.scatter(pts[:, 0], pts[:, 1], s=size, marker=style["marker"], color=style["color"],
                   edgecolor="black", linewidth=0.5, zorder=5,
                   label=name if labels else None)
        if len(pts) > 1:
            tag = "U" if node == "user" else node[0]
            for i, (x, y) in enumerate(pts, start=1):
                ax.annotate(f"{tag}{i}", (x, y), xytext=(3, 3), textcoords="offset points",
                            fontsize=8, color=style["color"], zorder=6,  # readable over a path
                            path_effects=[patheffects.withStroke(linewidth=2.0,
                                                                 foreground="white")])
    first = True
    for (x, y), r in zip(groups["eavesdropper"], np.asarray(sc.error_m, dtype=float),
                         strict=True):
        if r > 0:
            ax.add_patch(Circle((x, y), r, fill=False, ls="--", lw=0.8,
                                color=_NODE_STYLE["eavesdropper"]["color"], zorder=4,
                                label="error disk" if labels and first else None))
            first = False


_PANEL = "abcdefghijklmnopqrstuvwxyz"


def _method_style(method: str, methods: Sequence[str]) -> dict[str, Any]:
    """Colour, dashes and marker of ``method`` among ``methods`` (the same in every panel;
    hollow markers after the first, so that coinciding curves stay visible)."""
    j = list(methods).index(method)
    return dict(color=f"C{j % 10}", ls=_METHOD_STYLES[j % len(_METHOD_STYLES)],
                marker="os^Dv<>p"[j % 8], ms=4.0 if j == 0 else 3.0, lw=1.0,
                mfc=None if j == 0 else "white", zorder=3 + j)


def _value_limits(ax: Any, values: np.ndarray) -> None:
    """y limits around ``values`` spanning at least 2 % of their size (at least 0.01 bps/Hz):
    a panel whose values differ by 1e-6 (straight flight, one point) showed 7-digit ticks."""
    ys = values[np.isfinite(values)]
    if ys.size:
        lo, hi = float(ys.min()), float(ys.max())
        span = max(hi - lo, 0.02 * max(abs(hi), 0.5))
        mid = 0.5 * (lo + hi)
        lo, hi = min(lo, mid - 0.5 * span), max(hi, mid + 0.5 * span)
        ax.set_ylim(lo - 0.08 * span, hi + 0.08 * span)
    ax.yaxis.set_major_locator(MaxNLocator(nbins=5, steps=[1, 2, 2.5, 5, 10]))
    ax.ticklabel_format(axis="y", useOffset=False)


def check_slot(sc: Scenario, slot: int) -> int:
    """0-based index of the 1-based ``slot`` (ScenarioError naming --slot when out of range)."""
    if not 1 <= slot <= sc.slots:
        raise ScenarioError("--slot", f"is {slot}", f"choose a slot in 1..{sc.slots}")
    return slot - 1


# --------------------------------------------------------------------------- figures
@styled
def plot_trajectories(sc: Scenario, results: Results, *, method: str | None = None,
                      schemes: Sequence[str] = DESIGN_SCHEMES, ax: Any = None,
                      width: float | str | None = None) -> tuple[Figure, Any]:
    """UAV trajectories with the straight line, start/end and every ground node (each user,
    target and eavesdropper; several of a role are labelled U1..UK, t1.., e1..).

    Parameters
    ----------
    sc : Scenario
    results : mapping
        ``{(scheme, method): Result}``.
    method : str, optional
        Which method's designs to draw (default ``"ao"`` when stored).
    schemes : sequence of str
        Schemes to draw (default the proposed design and the benchmark without sensing
        security, as in the paper).
    ax : matplotlib Axes, optional
    width : "column", "page" or inches, optional
        Print width (default a column); the legend goes below the axes.

    Returns
    -------
    (Figure, Axes)
        Axes in metres with equal aspect ratio.
    """
    w = figure_width(width)
    fig, ax = new_figure(w, 1.25 * w) if ax is None else (ax.figure, ax)
    straight = secrecy.straight_trajectory(sc)
    ax.plot(straight[:, 0], straight[:, 1], color="0.5", ls="--", lw=1.0,
            label="straight flight")
    for i, scheme in enumerate(schemes):
        r = pick(results, scheme, method)
        rho = np.asarray(r.trajectory_m)
        # designs that nearly coincide (the relaxation next to the proposed one): the first
        # wide with filled markers below, the others thin, dashed, hollow markers on top
        ax.plot(rho[:, 0], rho[:, 1], color=_color(scheme, i), marker=_marker(scheme),
                ms=4.5 if i == 0 else 3.0, lw=2.0 if i == 0 else 0.9,
                ls="-" if i == 0 else _METHOD_STYLES[1 + (i - 1) % 3],
                mfc=None if i == 0 else "white", zorder=2 + i,
                label=f"{_label(scheme)} ({r.objective:.4f} bps/Hz)")
    (x0, y0), (x1, y1) = sc.start_m, sc.end_m
    ax.scatter([x0], [y0], s=40, marker="o", facecolor="white", edgecolor="black", zorder=6,
               label=r"start $\rho_I$")
    ax.scatter([x1], [y1], s=40, marker="s", facecolor="black", edgecolor="black", zorder=6,
               label=r"end $\rho_F$")
    _plot_nodes(ax, sc)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    lines = [i for i, h in enumerate(handles) if hasattr(h, "get_xydata")]
    marks = [i for i in range(len(handles)) if i not in lines]
    # outside the axes, so that no legend covers a node or a path: the points above, the
    # flight paths below, one per row (with their values they fill a column)
    fig.legend([handles[i] for i in marks], [labels[i] for i in marks],
               loc="outside upper center", ncols=3, handletextpad=0.3, columnspacing=1.0)
    fig.legend([handles[i] for i in lines], [labels[i] for i in lines],
               loc="outside lower center", ncols=1)
    return fig, ax


@styled
def plot_power(sc: Scenario, results: Results, *, method: str | None = None,
               schemes: Sequence[str] = DESIGN_SCHEMES, ax: Any = None,
               width: float | str | None = None) -> tuple[Figure, Any]:
    """Information power ||b[n]||^2 (solid) and sensing power tr(A_s[n]) (dashed) per slot.

    Returns
    -------
    (Figure, Axes)
        Slots 1..N on the x axis, watts on the y axis; two lines per scheme; the legend
        below the axes.
    """
    w = figure_width(width)
    fig, ax = new_figure(w, 0.95 * w) if ax is None else (ax.figure, ax)
    slots = np.arange(1, sc.slots + 1)
    for i, scheme in enumerate(schemes):
        r = pick(results, scheme, method)
        info = np.sum(np.sum(np.abs(np.asarray(r.b)) ** 2, axis=-1), axis=-1)  # (N, K, M)
        sens = covariance.sensing_power_w(r.A_s)
        c = _color(scheme, i)
        m = _marker(scheme)
        # later schemes are drawn on top with smaller markers, so overlapping lines stay visible
        size, lw, z = 4.5 - 1.7 * min(i, 1), 1.5 - 0.6 * min(i, 1), 3 + i
        ax.plot(slots, info, color=c, marker=m, ms=size, lw=lw, zorder=z,
                label=rf"{_label(scheme)}: $\|b[n]\|^2$")
        ax.plot(slots, sens, color=c, marker=m, ms=size, lw=lw, ls="--", mfc="white",
                zorder=z, label=rf"{_label(scheme)}: tr$(A_s[n])$")
    ax.axhline(sc.p_max_w, color="0.4", lw=0.8, ls=":", label=r"$P_{\max}$")
    ax.set_xlabel("time slot n")
    ax.set_ylabel("power (W)")
    ax.set_xlim(0.5, sc.slots + 0.5)
    ax.set_ylim(-0.03 * sc.p_max_w, 1.08 * sc.p_max_w)
    ax.grid(True, alpha=0.3)
    # colour = scheme, line style = quantity: short entries that fit a column

    handles = [Line2D([], [], color=_color(sch, i), marker=_marker(sch), ms=3.5,
                      label=_label(sch)) for i, sch in enumerate(schemes)]
    handles += [Line2D([], [], color="0.3", label=r"$\|b[n]\|^2$ (solid)"),
                Line2D([], [], color="0.3", ls="--", label=r"tr$(A_s[n])$ (dashed)"),
                Line2D([], [], color="0.4", lw=0.8, ls=":", label=r"$P_{\max}$")]
    fig.legend(handles=handles, loc="outside lower center", ncols=2)
    return fig, ax


@styled
def plot_energy(sc: Scenario, results: Results, *, method: str | None = None,
                schemes: Sequence[str] = DESIGN_SCHEMES, width: float | str | None = None
                ) -> tuple[Figure, np.ndarray]:
    """Propulsion energy of each slot and its running total against the budget.

    Top: the energy t_s P(V[n]) of the flight from slot n to n+1 (rotary-wing model,
    `nlp_isac.model.energy.energy_per_slot_j`), one line per scheme. Bottom: the cumulative
    energy, with the least energy any flight from rho_I to rho_F needs
    (`nlp_isac.model.energy.min_flight_energy_j`, dotted) and the budget ``energy_budget_j``
    (when set, dashed) as horizontal lines; a design within budget ends below the budget.

    Returns
    -------
    (Figure, ndarray of two Axes)
    """
    w = figure_width(width)
    fig, axes = new_figure(w, 1.45 * w, nrows=2, ncols=1, sharex=True)
    axes = np.asarray(axes).ravel()
    legs = np.arange(1, sc.slots)
    for i, scheme in enumerate(schemes):
        r = pick(results, scheme, method)
        e = energy.energy_per_slot_j(sc, np.asarray(r.trajectory_m))
        c, m = _color(scheme, i), _marker(scheme)
        size, lw = 4.5 - 1.7 * min(i, 1), 1.5 - 0.6 * min(i, 1)
        axes[0].plot(legs, e, color=c, marker=m, ms=size, lw=lw, zorder=3 + i,
                     label=_label(scheme))
        axes[1].plot(legs, np.cumsum(e), color=c, marker=m, ms=size, lw=lw, zorder=3 + i,
                     label=f"{_label(scheme)} ({np.sum(e) / 1e3:.4g} kJ)")
    least = energy.min_flight_energy_j(sc)
    axes[1].axhline(least, color="0.5", lw=0.8, ls=":",
                    label=f"least energy to reach $\\rho_F$ ({least / 1e3:.3g} kJ)")
    if sc.energy_budget_j is not None:
        axes[1].axhline(sc.energy_budget_j, color="tab:red", lw=1.0, ls="--",
                        label=f"budget ({sc.energy_budget_j / 1e3:.3g} kJ)")
    axes[0].set_ylabel("energy per slot (J)")
    axes[1].set_ylabel("cumulative energy (J)")
    axes[1].set_xlabel("flight from slot n to n+1")
    axes[1].set_xlim(0.5, sc.slots - 0.5)
    axes[1].xaxis.set_major_locator(MaxNLocator(integer=True))
    for ax in axes:
        ax.grid(True, alpha=0.3)
    # one legend below the axes (the colours are the same in both panels)
    fig.legend(*axes[1].get_legend_handles_labels(), loc="outside lower center", ncols=1)
    return fig, axes


def ground_extent(sc: Scenario, trajectories: Iterable[np.ndarray], margin_m: float = 40.0
                   ) -> tuple[float, float, float, float]:
    """(x_min, x_max, y_min, y_max), metres, holding the start and end points, every node
    with its error disk, and the trajectories, with ``margin_m`` around them."""
    r = np.asarray(sc.error_m, dtype=float)[:, None]
    eve = np.asarray(sc.eavesdroppers, dtype=float)
    pts = [np.asarray([sc.start_m, sc.end_m]), np.asarray(sc.nodes_m, dtype=float),
           eve - r, eve + r]
    pts += [np.asarray(t) for t in trajectories]
    allp = np.concatenate(pts)
    lo = allp.min(axis=0) - margin_m
    hi = allp.max(axis=0) + margin_m
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def _slot_numbers(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray, *,
                  capped: bool = True) -> str:
    """The annotation of a beampattern panel: SINRs and beampattern gains of one slot
    (arrays of that slot: rho (1, 2), b (1, M), A (1, M, M)).

    The paper's scenario shows gamma_u, gamma_e, zeta_t and zeta_e against its cap. With
    several nodes or error disks: the worst eavesdropper's SINR (over its disk) and its
    number, and the least scaled margin over the targets' floors and the eavesdroppers'
    caps (over their disks), with the node that has it; ``capped`` False (a scheme without
    sensing security) marks the cap as not imposed. With several users (b (1, K, M)): the
    least user SINR and the largest eavesdropper SINR over every user's stream, with the
    user (U1..UK) and the eavesdropper, then the margins.
    """
    rep = slot_report(sc, rho, b, A)
    if sc.n_users > 1:
        u = int(np.argmin(rep.sinr_per_user[:, 0]))
        ue, j = (int(i) for i in np.unravel_index(
            np.argmax(rep.sinr_eavesdroppers_per_user[:, :, 0]),
            rep.sinr_eavesdroppers_per_user.shape[:2]))
        head = (rf"min $\gamma_u$ = {rep.sinr_per_user[u, 0]:.3g} (U{u + 1}), max $\gamma_e$ = "
                f"{rep.sinr_eavesdroppers_per_user[ue, j, 0]:.3g} (e{j + 1} on U{ue + 1})")
        return head + "\n" + _margin_lines(sc, rep, capped)
    g_u = float(rep.sinr_user[0])
    j = int(rep.worst_eavesdropper[0])
    g_e = float(rep.sinr_eavesdroppers[j, 0])
    if not sc.features & {"multiple_nodes", "uncertainty"}:
        z_t = float(rep.beampattern_targets_w[0, 0])
        z_e = float(rep.beampattern_eavesdroppers_w[0, 0])
        cap = float(rep.eavesdropper_caps_w[0, 0])
        return (rf"$\gamma_u$ = {g_u:.3g}, $\gamma_e$ = {g_e:.3g}" + "\n"
                + rf"$\zeta_t$ = {z_t:.3g} W" + "\n"
                + rf"$\zeta_e$ = {z_e:.2g} W (cap {cap:.2g} W)")
    return (rf"$\gamma_u$ = {g_u:.3g}, $\gamma_e$ = {g_e:.3g} (e{j + 1}, worst)" + "\n"
            + _margin_lines(sc, rep, capped))


def _margin_lines(sc: Scenario, rep: Any, capped: bool) -> str:
    """The two margin lines of `_slot_numbers`: the least target floor and eavesdropper cap
    margins of the slot, with their nodes."""
    t = int(np.argmin(rep.target_margins[:, 0]))
    k = int(np.argmin(rep.eavesdropper_margins[:, 0]))
    bound = r"$\geq$" if sc.uncertain else "="  # over a disk: the rigorous lower bound
    return (rf"min $\zeta_t$/floor $-$ 1 = {rep.target_margins[t, 0]:.2g} (t{t + 1})" + "\n"
            + rf"min 1 $-$ $\zeta_e$/cap {bound} {rep.eavesdropper_margins[k, 0]:.2g} "
            f"(e{k + 1}{'' if capped else ', not imposed'})")


@styled
def plot_beampattern(sc: Scenario, results: Results, *, slot: int = 10,
                     method: str | None = None, schemes: Sequence[str] = DESIGN_SCHEMES,
                     resolution: int = 241, extent_m: Sequence[float] | None = None,
                     width: float | str | None = None) -> tuple[Figure, np.ndarray]:
    """Beampattern gain Phi^H (b b^H + A_s) Phi over the ground plane at one slot.

    One panel per scheme with a shared colour scale (watts), the nodes and the UAV's
    horizontal position marked, and the user's and eavesdropper's SINR (linear) annotated.

    Parameters
    ----------
    slot : int
        1-based slot number (the paper shows slot 10).
    resolution : int
        Grid points per axis.
    extent_m : (x_min, x_max, y_min, y_max), optional
        Ground region in metres (default: nodes and trajectories with a 40 m margin).
    width : "column", "page" or inches, optional
        Print width (default a page); below 5 in the panels are stacked.

    Returns
    -------
    (Figure, ndarray of Axes)
    """
    n = check_slot(sc, slot)
    designs = [pick(results, s, method) for s in schemes]
    if extent_m is None:
        extent_m = ground_extent(sc, [r.trajectory_m for r in designs])
    x0, x1, y0, y1 = (float(v) for v in extent_m)
    xs = np.linspace(x0, x1, resolution)
    ys = np.linspace(y0, y1, resolution)
    maps = [secrecy.beampattern_map(sc, np.asarray(r.trajectory_m)[n], np.asarray(r.b)[n],
                                  covariance.dense_slots(r.A_s, n), xs, ys) for r in designs]
    vmax = max(float(m.max()) for m in maps)
    if not vmax > 0:
        vmax = 1.0  # nothing radiated: a flat map still gets a colour scale
    w = figure_width(width, "page")
    k = len(designs)
    rows, cols = (1, k) if w >= 5.0 else (k, 1)
    panel_w = (w - 1.0 - 0.45 * cols) / cols  # the colour bar and the y labels take the rest
    height = rows * (panel_w * (y1 - y0) / (x1 - x0) + 0.85) + 0.3
    fig, axes = new_figure(w, height, nrows=rows, ncols=cols)
    axes = np.atleast_1d(axes).ravel()
    image = None
    for p, (ax, scheme, r, gain) in enumerate(zip(axes, schemes, designs, maps, strict=True)):
        image = ax.imshow(gain, origin="lower", extent=(x0, x1, y0, y1), cmap="viridis",
                          vmin=0.0, vmax=vmax, interpolation="bilinear", aspect="equal")
        rho = np.asarray(r.trajectory_m)
        ax.plot(rho[:, 0], rho[:, 1], color="white", lw=0.6, alpha=0.6, ls="-")
        ax.scatter([rho[n, 0]], [rho[n, 1]], s=70, marker="*", color="white",
                   edgecolor="black", zorder=6, label=f"UAV at slot {slot}")
        _plot_nodes(ax, sc)
        # the numbers below the x label (labels next to nearby nodes would overlap, and a
        # box in a corner covered the path)
        ax.annotate(_slot_numbers(sc, rho[n:n + 1], np.asarray(r.b)[n:n + 1],
                                  covariance.dense_slots(r.A_s, slice(n, n + 1)),
                                  capped=_capped(scheme)),
                    xy=(0.5, 0.0), xycoords="axes fraction", xytext=(0, -30),
                    textcoords="offset points", ha="center", va="top")
        ax.set_title(f"({_PANEL[p]}) {_label(scheme)}, slot {slot}")  # panel label
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
    cbar = fig.colorbar(image, ax=list(axes), shrink=0.9)
    # below the panels: inside, a legend covered the path or a node
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncols=3,
               handletextpad=0.3, columnspacing=1.0)
    cbar.set_label("beampattern gain (W)")
    return fig, axes


@styled
def plot_secrecy_vs_antennas(data: Any, *, paired: bool = False, level: float = 0.95,
                             ax: Any = None, width: float | str | None = None
                             ) -> tuple[Figure, Any]:
    """Average secrecy rate versus M, one line per scheme, with confidence bands.

    Parameters
    ----------
    data : nlp_isac.study.data.SweepData
    paired : bool
        Use only the runs where every scheme has a verified rate (see
        `nlp_isac.study.analysis.summarize`).
    level : float
        Confidence level of the band (Student-t interval of the mean; none for one run).
    width : "column", "page" or inches, optional
        Print width (default a column).

    Returns
    -------
    (Figure, Axes)
        The y axis starts at 0 (secrecy rates are non-negative); one M gets a margin.
    """
    summ = summarize(data, paired=paired, level=level)
    w = figure_width(width)
    own = ax is None
    fig, ax = new_figure(w, 0.8 * w) if own else (ax.figure, ax)
    m = np.asarray(data.antennas)
    for s, scheme in enumerate(data.schemes):
        mean, half = summ["mean"][s], summ["half_width"][s]
        c = _color(scheme, s)
        # the relaxation often coincides with the proposed design: draw the first scheme
        # wider, below the others, so that both stay visible
        first = s == 0
        ax.plot(m, mean, color=c, marker=_marker(scheme), lw=2.2 if first else 1.0,
                ms=6 if first else 3.5, zorder=2 if first else 3, label=_label(scheme))
        ok = np.isfinite(mean) & np.isfinite(half)
        ax.fill_between(m[ok], (mean - half)[ok], (mean + half)[ok], color=c, alpha=0.18,
                        lw=0)
    n = summ["n"]
    runs = f"{int(n.min())}" if n.min() == n.max() else f"{int(n.min())}-{int(n.max())}"
    runs += " run" if runs == "1" else " runs"
    ax.set_xlabel("number of antennas M")
    ax.set_ylabel("average secrecy rate (bps/Hz)")
    ax.set_xticks(m)
    if m.size == 1 or m.min() == m.max():
        ax.set_xlim(float(m.min()) - 1.0, float(m.max()) + 1.0)
    top = np.nanmax(np.where(np.isfinite(summ["half_width"]),
                             summ["mean"] + summ["half_width"], summ["mean"]),
                    initial=0.0)
    ax.set_ylim(0.0, 1.12 * top if np.isfinite(top) and top > 0 else 1.0)
    cfg = data.config
    nodes = "" if (cfg.users, cfg.targets, cfg.eavesdroppers) == (1, 1, 1) else (
        f"\n{cfg.users} users ({cfg.base.objective}), " if cfg.users > 1 else "\n") + \
        f"{cfg.targets} target(s), {cfg.eavesdroppers} eavesdropper(s) per run"
    # what the curves are goes in the legend's title (no figure title: IEEE captions)
    title = f"mean of {runs}, {round(100 * level)}% CI{nodes}"
    ax.grid(True, alpha=0.3)
    if own:   # below the axes: inside, "best" had put it over the MRT line of the study
        fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncols=2,
                   title=title)
    else:
        ax.legend(loc="best", title=title)
    return fig, ax


#: The x axes `plot_convergence` offers: each method's own iterations, or the solve's time.
CONVERGENCE_AXES = ("iterations", "time")
#: The axis labels of the convergence figure: x by kind of curve, and the y of each kind.
OUTER_AXIS, IPOPT_AXIS, TIME_AXIS = ("AO outer iteration", "IPOPT iteration",
                                     "time since start (s)")
_RATE_LABEL = "avg. secrecy rate (bps/Hz)"
_Y_LABELS = {OUTER_AXIS: _RATE_LABEL, TIME_AXIS: _RATE_LABEL,
             IPOPT_AXIS: "NLP objective \u2212f (bps/Hz)"}


def _joint_iterations(r: Result) -> tuple[np.ndarray, np.ndarray]:
    """The IPOPT iterations of the joint NLP calls of ``r`` (solver history rows of solver
    ``ipopt`` whose name starts with ``joint``): x the IPOPT iterations so far (call c's
    iteration i at the iterations of calls before c plus i, so the last x is their total)
    and y = -objective, the NLP's objective (P1) in bps/Hz at IPOPT's iterate (the NLP
    minimizes f = -(1/N) sum_n (R_u - R_e); IPOPT reports f unscaled); NaN between calls."""
    h = r.solver_history
    keep = (h.solver == "ipopt") & np.array([str(n).startswith("joint") for n in h.name],
                                            dtype=bool)
    calls, its, f = h.call[keep], h.iteration[keep], h.objective[keep]
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    done = 0
    for c in dict.fromkeys(calls.tolist()):
        k = calls == c
        if xs:
            xs.append(np.array([np.nan]))
            ys.append(np.array([np.nan]))
        xs.append(done + its[k].astype(float))
        ys.append(-f[k])
        done += int(its[k].max())
    if not xs:
        return np.zeros(0), np.zeros(0)
    return np.concatenate(xs), np.concatenate(ys)


def _history_times(r: Result) -> np.ndarray:
    """Seconds since the solve's start of each point of ``r.objective_history`` (NaN where
    the result holds no time for it); the last point is the solve's end, ``solve_time_s``.

    The AO's outer iterations (``history`` records with ``iteration`` and ``time_s``, one per
    point after the first): each point at the solve time less the times of the iterations
    after it. A joint NLP (``stats["warm_start_time_s"]``): its starts when the warm start
    was ready, its verified end at the solve time. Anything else: the last point only. The
    solve time is the method's own ``solve_time_s`` (a joint NLP's leaves out building the
    solver)."""
    oh = np.asarray(r.objective_history, dtype=float)
    t = np.full(oh.size, np.nan)
    end = r.solve_time_s
    if not oh.size or not np.isfinite(end):
        return t
    steps = [h["time_s"] for h in r.history
             if isinstance(h, Mapping) and "iteration" in h and "time_s" in h]
    start = r.stats.get("warm_start_time_s")
    if len(steps) == oh.size - 1 and np.all(np.isfinite(np.asarray(steps, dtype=float))):
        after = np.concatenate([np.cumsum(np.asarray(steps, dtype=float)[::-1])[::-1], [0.0]])
        t = end - after
    elif isinstance(start, int | float) and r.verified and oh.size >= 2:
        t[:-1] = float(start)
    t[-1] = end
    return t


def convergence_line(r: Result, x: str = "iterations") -> tuple[str, np.ndarray, np.ndarray]:
    """``(x label, x, y)`` of the curve of ``r`` on the convergence figure.

    ``x = "iterations"``: a joint NLP (method ``joint_nlp*``) with IPOPT rows of the joint
    NLP in its solver history on `IPOPT_AXIS` (`_joint_iterations`: y is the NLP's objective
    -f at each IPOPT iterate, bps/Hz, not verified); any other result on `OUTER_AXIS`, its
    ``objective_history`` (the verified average secrecy rate after each outer iteration,
    bps/Hz; iteration 0 is the initial design). ``x = "time"``: `TIME_AXIS`, the
    ``objective_history`` points whose time the result holds (`_history_times`).

    Raises
    ------
    ValueError
        For an ``x`` not in `CONVERGENCE_AXES`.
    """
    if x not in CONVERGENCE_AXES:
        raise ValueError(f"x is {x!r}; choose one of {', '.join(CONVERGENCE_AXES)}")
    oh = np.asarray(r.objective_history, dtype=float)
    if x == "time":
        t = _history_times(r)
        known = np.isfinite(t) & (t > 0.0)  # a log axis: a point at t = 0 is left out
        return TIME_AXIS, t[known], oh[known]
    if r.method.startswith("joint_nlp"):
        xs, ys = _joint_iterations(r)
        if xs.size:
            return IPOPT_AXIS, xs, ys
    return OUTER_AXIS, np.arange(oh.size, dtype=float), oh


def _convergence_panels(curves: Mapping[tuple[str, str], tuple[str, np.ndarray, np.ndarray]],
                        w: float) -> tuple[Figure, list[tuple[Any, str, str, bool]], int]:
    """The figure of `plot_convergence` at width ``w`` (inches), its panels ``(axes, x axis,
    scheme, whether it carries the x label)``, rows of panels for each x axis in turn, and
    the number of columns."""
    kinds = [a for a in (OUTER_AXIS, IPOPT_AXIS, TIME_AXIS)
             if any(c[0] == a for c in curves.values())]
    blocks = [(a, list(dict.fromkeys(s for (s, _), c in curves.items() if c[0] == a)))
              for a in kinds]
    cols = min(max(len(p) for _, p in blocks), 4 if w >= 5.0 else 2)
    rows = sum(math.ceil(len(p) / cols) for _, p in blocks)
    fig, grid = new_figure(w, rows * min(0.95 * w / cols, 2.3) + 0.45, nrows=rows,
                           ncols=cols)
    grid = np.atleast_1d(grid).reshape(rows, cols)
    panels = []
    row = 0
    for kind, schemes_of in blocks:
        n = len(schemes_of)
        for i, scheme in enumerate(schemes_of):  # the x label where no panel is below
            panels.append((grid[row + i // cols, i % cols], kind, scheme, i + cols >= n))
        for i in range(n, math.ceil(n / cols) * cols):
            grid[row + i // cols, i % cols].set_visible(False)
        row += math.ceil(n / cols)
    return fig, panels, cols


def _convergence_limits(ax: Any, kind: str, xs: np.ndarray, ys: np.ndarray) -> None:
    """Axis limits and ticks of a convergence panel of x axis ``kind`` over the points
    ``xs``, ``ys``: iterations on integer ticks, one iteration visible at least; time on a
    log axis with plain-number ticks 1, 2, 5 per decade (1, 3 over more than a decade,
    which would crowd a narrow panel); the values by `_value_limits`."""
    if kind == TIME_AXIS:
        decades = math.log10(float(np.max(xs)) / float(np.min(xs)))
        ax.set_xscale("log")
        ax.xaxis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)
                                              if decades <= 1.0 else (1.0, 3.0)))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(NullFormatter())
    else:
        longest = max(float(np.nanmax(xs)), 1.0)
        ax.xaxis.set_major_locator(MaxNLocator(nbins=5, integer=True))
        pad = 0.5 if kind == OUTER_AXIS else max(0.5, 0.03 * longest)
        ax.set_xlim(-pad, longest + pad)
    _value_limits(ax, ys)


@styled
def plot_convergence(results: Results, *, schemes: Sequence[str] | None = None,
                     methods: Sequence[str] | None = None, x: str = "iterations",
                     width: float | str | None = None) -> tuple[Figure, np.ndarray]:
    """The objective along each method's own iterations, or against time: one panel per
    scheme and x axis, one line per method (`convergence_line`).

    ``x = "iterations"``: the joint NLPs (``joint_nlp*``) on "IPOPT iteration", the NLP's
    own objective -f (bps/Hz, at IPOPT's iterates, unverified) from the solver history;
    every other method (``ao``, ``ao_ipopt``; ``global`` as one marker; a joint NLP read
    from a file without a solver history) on "AO outer iteration", the verified average
    secrecy rate after each outer iteration (iteration 0 is the initial design); a row of
    panels for each of the two axes present.
    ``x = "time"``: every method's verified rate against the seconds since its solve started
    (log scale), one row of panels: a common axis.

    Parameters
    ----------
    schemes, methods : sequence of str, optional
        What to draw (default everything with a history).
    x : "iterations" or "time"
        The x axis (`CONVERGENCE_AXES`).
    width : "column", "page" or inches, optional
        Print width (default a page: panels side by side; a column puts two per row).

    Returns
    -------
    (Figure, ndarray of Axes)
        One axes per drawn panel: for each x axis (outer iterations, then IPOPT iterations),
        one per scheme in the order of `SCHEMES`.

    Raises
    ------
    ValueError for an unknown ``x``; ResultsFileError when nothing selected has a history.
    """
    if x not in CONVERGENCE_AXES:
        raise ValueError(f"x is {x!r}; choose one of {', '.join(CONVERGENCE_AXES)}")
    keys = sorted(results, key=lambda k: (list(SCHEMES).index(k[0]) if k[0] in SCHEMES
                                          else len(SCHEMES), k[0], k[1]))
    keys = [k for k in keys
            if (schemes is None or k[0] in schemes) and (methods is None or k[1] in methods)]
    curves = {k: convergence_line(results[k], x) for k in keys}
    curves = {k: c for k, c in curves.items() if np.isfinite(c[2]).any()}
    if not curves:
        raise ResultsFileError("the results hold no objective history to plot")
    all_methods = sorted({m for _, m in curves}, key=lambda m: (m != "ao", m))
    w = figure_width(width, "page")
    fig, panels, cols = _convergence_panels(curves, w)
    warm: dict[str, list[str]] = {}  # method -> the panels where it was warm-started
    for p, (ax, kind, scheme, xlabel) in enumerate(panels):
        mine = {m: c for (s, m), c in curves.items() if s == scheme and c[0] == kind}
        for method, (_, xs, ys) in mine.items():
            label = method
            if str(results[(scheme, method)].stats.get("initial_trajectory",
                                                       "")).startswith("warm start"):
                label += " (warm start)"
                warm.setdefault(method, []).append(f"({_PANEL[p]})")
            style = _method_style(method, all_methods)
            if kind != OUTER_AXIS:
                style["markevery"] = max(1, xs.size // 10)  # tens of IPOPT iterations
            ax.plot(xs, ys, label=label, **style)
        _convergence_limits(ax, kind, np.concatenate([c[1] for c in mine.values()]),
                            np.concatenate([c[2] for c in mine.values()]))
        name = f"({_PANEL[p]}) {_label(scheme)}"  # a panel label, not a title
        ax.set_title(textwrap.fill(name, 18) if w / cols < 2.2 else name)  # column: wrap
        ax.grid(True, alpha=0.3)
        if ax.get_subplotspec().colspan.start == 0:
            ax.set_ylabel(_Y_LABELS[kind])
        if xlabel:
            ax.set_xlabel(kind)
    # one legend below the panels (a method has one style in every panel): inside, the
    # legends covered curves and spilled into the next panel
    same = len(warm) == len(all_methods) and len({tuple(v) for v in warm.values()}) == 1
    title = f"warm start in {', '.join(next(iter(warm.values())))}" if same else None
    handles = [Line2D([], [], **_method_style(m, all_methods),
                      label=m + (f" (warm start in {', '.join(warm[m])})"
                                 if m in warm and not same else "")) for m in all_methods]
    fig.legend(handles=handles, loc="outside lower center", title=title,
               ncols=legend_columns([h.get_label() for h in handles], w))
    return fig, np.array([ax for ax, *_ in panels], dtype=object)


# --------------------------------------------------------------------------- output
def save_figure(fig: Figure, out_dir: str | os.PathLike[str], name: str, *,
                formats: Sequence[str] = ("png", "pdf"), dpi: int = 150) -> list[Path]:
    """Save ``fig`` as ``out_dir/name.<format>`` for each format; return the paths.

    Each file is staged (`nlp_isac.io.files.staged_path`: a temporary file in the same
    folder, flushed, renamed): a Ctrl-C or a kill never leaves a truncated figure, and a
    failing backend (pgf without TeX) is an `OutputWriteError`.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for fmt in formats:
        path = out / f"{name}.{fmt}"
        with files.staged_path(path) as tmp, matplotlib.rc_context(STYLE):  # TrueType fonts
            try:
                fig.savefig(tmp, dpi=dpi, format=fmt)
            except (RuntimeError, OSError) as exc:
                raise OutputWriteError(f"cannot write {path}: {exc}") from exc
        paths.append(path)
    return paths


@styled
def plot_secrecy_map(sc: Scenario, results: Results, *, scheme: str = "proposed",
                     spacing_m: float | None = None, ax: Any = None,
                     width: float | str | None = None) -> tuple[Figure, Any]:
    """Heat map of F*(rho), the certified per-position optimum of (P2), with trajectories.

    F*(rho) is the best secrecy rate any beamforming reaches with the UAV at rho
    (`nlp_isac.methods.globalopt.position`); (P1) is the best flyable path over this map. Every
    method's trajectory for ``scheme`` in ``results`` is drawn over it (the ``global`` one
    bold), with the nodes: where a path leaves the bright ridge, its method stopped at a local
    optimum.

    Parameters
    ----------
    scheme : str
        ``"proposed"`` (with the eavesdropper cap (13d)) or ``"no_sensing_security"``.
    spacing_m : float, optional
        Map resolution (default V_max / 3); the map is computed here (about 3000 positions).

    Returns
    -------
    (Figure, Axes)
    """
    # deferred: the global method imports cvxpy and casadi, which no other figure needs
    from nlp_isac.methods.globalopt import dp
    from nlp_isac.methods.globalopt.method import value_map

    sensing = _capped(scheme)
    h = float(spacing_m) if spacing_m is not None else sc.v_step_m / 3.0
    grid = dp.raster(sc, h)
    pts = grid.points
    start, end = np.asarray(sc.start_m), np.asarray(sc.end_m)
    reach = (np.linalg.norm(pts - start, axis=1) + np.linalg.norm(pts - end, axis=1)
             <= sc.max_path_m + 1e-9)
    vals = np.full(len(pts), np.nan)
    v, _, _ = value_map(sc, pts[reach], sensing_security=sensing)
    vals[reach] = np.where(np.isfinite(v), v, np.nan)
    w = figure_width(width)
    fig, ax = new_figure(w, 1.02 * w) if ax is None else (ax.figure, ax)
    X = vals.reshape(grid.shape)
    dx = 0.5 * h
    mesh = ax.imshow(X, origin="lower", cmap="viridis", interpolation="nearest",
                     extent=(grid.xs[0] - dx, grid.xs[-1] + dx, grid.ys[0] - dx,
                             grid.ys[-1] + dx), vmin=0.0)
    cbar = fig.colorbar(mesh, ax=ax, shrink=0.8)
    cbar.set_label(r"$F^*(\rho)$ (bps/Hz)")
    c = 0.5 * (start + end)
    a = 0.5 * sc.max_path_m
    bsemi = math.sqrt(max(a**2 - (0.5 * np.linalg.norm(end - start)) ** 2, 0.0))
    angle = math.degrees(math.atan2(*(end - start)[::-1]))
    ax.add_patch(Ellipse(tuple(c), 2 * a, 2 * bsemi, angle=angle, fill=False, ls=":",
                         lw=0.6, color="white"))
    mine = sorted(((m, r) for (s_, m), r in results.items() if s_ == scheme),
                  key=lambda mr: mr[0] != "global")  # global first: bold, below the others
    for i, (m, r) in enumerate(mine):
        rho = np.asarray(r.trajectory_m)
        bold = m == "global"
        ax.plot(rho[:, 0], rho[:, 1], color="white" if bold else f"C{(i + 1) % 10}",
                lw=1.6 if bold else 0.9, ls="-" if bold else _METHOD_STYLES[i % 4],
                marker="o" if bold else None, ms=2.2, mec="black", mew=0.3,
                path_effects=[patheffects.withStroke(linewidth=2.4, foreground="black")]
                if bold else None, label=f"{m} ({r.objective:.4f} bps/Hz)")
    _plot_nodes(ax, sc, size=28.0)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    pad = 15.0
    ax.set_xlim(c[0] - a - pad, c[0] + a + pad)
    ax.set_ylim(c[1] - a - pad, c[1] + a + pad)
    handles, labels = ax.get_legend_handles_labels()
    paths = [i for i, h in enumerate(handles) if hasattr(h, "get_xydata")]
    points = [i for i in range(len(handles)) if i not in paths]
    # outside the map, at 8 pt: the nodes above, the paths with their values below
    fig.legend([handles[i] for i in points], [labels[i] for i in points],
               loc="outside upper center", ncols=4, handletextpad=0.3, columnspacing=0.8)
    fig.legend([handles[i] for i in paths], [labels[i] for i in paths],
               loc="outside lower center", ncols=1)
    return fig, ax


def iter_figures(*, scenario: Scenario | None = None, results: Results | None = None,
                 sweep: Any = None, method: str | None = None, slot: int = 10,
                 width: float | str | None = None, map_spacing_m: float | None = None,
                 convergence_x: str = "iterations") -> Iterator[tuple[str, Figure]]:
    """``(name, figure)`` of every figure the inputs allow, one at a time (see
    `write_figures`); ``map_spacing_m`` is the secrecy maps' resolution (default V_max / 3),
    ``convergence_x`` the x axis of the convergence figure (`plot_convergence`)."""
    if results is not None and scenario is not None:
        have = {s for s, _ in results}
        designs = [s for s in DESIGN_SCHEMES if s in have]
        kw = dict(method=method, schemes=designs, width=width)
        if designs:
            yield "trajectories", plot_trajectories(scenario, results, **kw)[0]
            yield "power", plot_power(scenario, results, **kw)[0]
            if scenario.energy_budget_j is not None:
                yield "energy", plot_energy(scenario, results, **kw)[0]
            yield f"beampattern_slot{slot}", plot_beampattern(scenario, results, slot=slot,
                                                              **kw)[0]
        yield "convergence", plot_convergence(results, x=convergence_x, width=width)[0]
        for scheme in DESIGN_SCHEMES:  # the secrecy map where a global result is present
            if (scheme, "global") in results:
                yield f"secrecy_map_{scheme}", plot_secrecy_map(
                    scenario, results, scheme=scheme, spacing_m=map_spacing_m,
                    width=width)[0]
    if sweep is not None and not sweep.config.vary:  # against M: one figure per method
        ms = sweep.config.methods
        for m in ms:
            name = "secrecy_vs_antennas" + (f"_{m}" if len(ms) > 1 else "")
            yield name, plot_secrecy_vs_antennas(sweep.for_method(m), width=width)[0]
    rows = compared_rows(results, sweep)
    if rows:
        yield "method_scatter", comparison.plot_method_scatter(rows, width=width)[0]
        yield "performance_profiles", comparison.plot_performance_profiles(
            rows, width=width)[0]


def compared_rows(results: Results | None, sweep: Any) -> list[Any]:
    """The method-comparison table (`nlp_isac.report.comparison.comparison_rows`) of the
    schemes of ``results`` solved by at least 2 methods and of a sweep of at least 2
    methods; [] when that leaves fewer than 2 methods."""
    count: dict[str, int] = {}
    for s, _ in results or {}:
        count[s] = count.get(s, 0) + 1
    compared = {k: r for k, r in (results or {}).items() if count[k[0]] >= 2}
    many_sweep = sweep is not None and len(sweep.config.methods) >= 2
    rows = comparison.comparison_rows(compared, sweep if many_sweep else None)
    return rows if len(comparison.methods_of(rows)) >= 2 else []


def write_figures(out_dir: str | os.PathLike[str], *, scenario: Scenario | None = None,
                  results: Results | None = None, sweep: Any = None,
                  method: str | None = None, slot: int = 10,
                  formats: Sequence[str] = ("png", "pdf"), dpi: int = 300,
                  width: float | str | None = None, convergence_x: str = "iterations"
                  ) -> list[Path]:
    """Write every figure the inputs allow.

    With ``scenario`` and ``results``: ``trajectories``, ``power``, ``energy`` (when the
    scenario sets an energy budget), ``beampattern_slot<N>`` (when both design schemes are
    stored), ``convergence`` and, for each design scheme with a ``global`` result,
    ``secrecy_map_<scheme>``; with ``sweep`` (no varied field): ``secrecy_vs_antennas``
    (``secrecy_vs_antennas_<method>`` for each method of a several-method sweep). When the
    results hold 2 or more methods for a scheme, or the sweep 2 or more methods:
    ``method_scatter``, ``performance_profiles`` and the table ``method_comparison.csv``
    (`nlp_isac.report.comparison`). ``width`` applies to every figure (default: a column for
    the single-panel figures, a page for the beampattern and convergence panels);
    ``convergence_x`` is the convergence figure's x axis, ``"iterations"`` (each method's
    own) or ``"time"`` (`plot_convergence`).

    Returns
    -------
    list of Path
        The files written.
    """
    written: list[Path] = []
    for name, fig in iter_figures(scenario=scenario, results=results, sweep=sweep,
                                  method=method, slot=slot, width=width,
                                  convergence_x=convergence_x):
        written += save_figure(fig, out_dir, name, formats=formats, dpi=dpi)
    rows = compared_rows(results, sweep)
    if rows:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        written.append(comparison.write_comparison_csv(Path(out_dir) / "method_comparison.csv",
                                                       rows))
    return written
