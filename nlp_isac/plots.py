"""The paper's figures from stored results (matplotlib, no pyplot state).

Every function takes stored designs (``{(scheme, method): Result}`` as returned by
`nlp_isac.storage.read_results`, or a `nlp_isac.storage.SweepData`) and returns ``(fig, ax)``
(``ax`` is an array of two axes for the beampattern). Figures are plain
`matplotlib.figure.Figure` objects, so nothing depends on an interactive backend; save them
with `save_figure` or ``fig.savefig``.

=========================  ===========================================================
function                   paper figure
=========================  ===========================================================
`plot_trajectories`        trajectories of the proposed design and the benchmark without
                           sensing security, with the straight line and the nodes
`plot_power`               power allocation ||b[n]||^2 and tr(A_s[n]) over the slots
`plot_beampattern`         beampattern gain over the ground at one slot (two panels)
`plot_secrecy_vs_antennas` average secrecy rate versus M with 95 % confidence bands
`plot_convergence`         average secrecy rate after each outer iteration
=========================  ===========================================================
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from nlp_isac import model
from nlp_isac.errors import ResultsFileError, ScenarioError
from nlp_isac.result import Result
from nlp_isac.scenario import Scenario

__all__ = [
    "LABELS",
    "plot_beampattern",
    "plot_convergence",
    "plot_power",
    "plot_secrecy_vs_antennas",
    "plot_trajectories",
    "save_figure",
    "write_figures",
]

Results = Mapping[tuple[str, str], Result]

#: Display names of the schemes.
LABELS: dict[str, str] = {
    "proposed": "proposed",
    "no_sensing_security": "without sensing security",
    "straight_flight": "straight flight",
    "mrt": "MRT beamforming",
}
#: Line colours of the schemes.
COLORS: dict[str, str] = {
    "proposed": "tab:blue",
    "no_sensing_security": "tab:orange",
    "straight_flight": "tab:green",
    "mrt": "tab:purple",
}
_MARKERS = {"proposed": "o", "no_sensing_security": "s", "straight_flight": "^", "mrt": "D"}
_METHOD_STYLES = ("-", "--", ":", "-.")
_NODE_STYLE = {
    "user": dict(marker="^", color="tab:blue", label="user"),
    "target": dict(marker="D", color="tab:green", label="target"),
    "eavesdropper": dict(marker="X", color="tab:red", label="eavesdropper"),
}
DESIGN_SCHEMES = ("proposed", "no_sensing_security")


# --------------------------------------------------------------------------- helpers
def _label(scheme: str) -> str:
    return LABELS.get(scheme, scheme)


def _color(scheme: str, i: int = 0) -> str:
    return COLORS.get(scheme, f"C{(i + 4) % 10}")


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


def _new_figure(width: float = 6.4, height: float = 4.8, ncols: int = 1
                ) -> tuple[Figure, Any]:
    fig = Figure(figsize=(width, height), layout="constrained")
    ax = fig.subplots(1, ncols)
    return fig, ax


def _plot_nodes(ax: Any, sc: Scenario, *, labels: bool = True, size: float = 90.0) -> None:
    for node, style in _NODE_STYLE.items():
        x, y = getattr(sc, f"{node}_m")
        ax.scatter([x], [y], s=size, marker=style["marker"], color=style["color"],
                   edgecolor="black", linewidth=0.8, zorder=5,
                   label=style["label"] if labels else None)


def check_slot(sc: Scenario, slot: int) -> int:
    """0-based index of the 1-based ``slot`` (ScenarioError naming --slot when out of range)."""
    if not 1 <= slot <= sc.slots:
        raise ScenarioError("--slot", f"is {slot}", f"choose a slot in 1..{sc.slots}")
    return slot - 1


# --------------------------------------------------------------------------- figures
def plot_trajectories(sc: Scenario, results: Results, *, method: str | None = None,
                      schemes: Sequence[str] = DESIGN_SCHEMES, ax: Any = None
                      ) -> tuple[Figure, Any]:
    """UAV trajectories with the straight line, start/end and the three ground nodes.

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

    Returns
    -------
    (Figure, Axes)
        Axes in metres with equal aspect ratio.
    """
    fig, ax = _new_figure(8.2, 5.6) if ax is None else (ax.figure, ax)
    straight = model.straight_trajectory(sc)
    ax.plot(straight[:, 0], straight[:, 1], color="0.5", ls="--", lw=1.2,
            label="straight flight")
    for i, scheme in enumerate(schemes):
        r = pick(results, scheme, method)
        rho = np.asarray(r.trajectory_m)
        ax.plot(rho[:, 0], rho[:, 1], color=_color(scheme, i), marker=_MARKERS.get(scheme, "o"),
                ms=4, lw=1.6, label=f"{_label(scheme)} ({r.objective:.2f} bps/Hz)")
    (x0, y0), (x1, y1) = sc.start_m, sc.end_m
    ax.scatter([x0], [y0], s=110, marker="o", facecolor="white", edgecolor="black", zorder=6,
               label=r"start $\rho_I$")
    ax.scatter([x1], [y1], s=110, marker="s", facecolor="black", edgecolor="black", zorder=6,
               label=r"end $\rho_F$")
    _plot_nodes(ax, sc)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"UAV trajectories (M = {sc.antennas}, N = {sc.slots})")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, borderaxespad=0.0)
    return fig, ax


def plot_power(sc: Scenario, results: Results, *, method: str | None = None,
               schemes: Sequence[str] = DESIGN_SCHEMES, ax: Any = None
               ) -> tuple[Figure, Any]:
    """Information power ||b[n]||^2 (solid) and sensing power tr(A_s[n]) (dashed) per slot.

    Returns
    -------
    (Figure, Axes)
        Slots 1..N on the x axis, watts on the y axis; two lines per scheme.
    """
    fig, ax = _new_figure(6.4, 4.2) if ax is None else (ax.figure, ax)
    slots = np.arange(1, sc.slots + 1)
    for i, scheme in enumerate(schemes):
        r = pick(results, scheme, method)
        info = np.sum(np.abs(np.asarray(r.b)) ** 2, axis=-1)
        sens = np.real(np.trace(np.asarray(r.A_s), axis1=-2, axis2=-1))
        c = _color(scheme, i)
        m = _MARKERS.get(scheme, "o")
        # later schemes are drawn on top with smaller markers, so overlapping lines stay visible
        size, width, z = 6.5 - 2.5 * min(i, 1), 2.2 - 0.8 * min(i, 1), 3 + i
        ax.plot(slots, info, color=c, marker=m, ms=size, lw=width, zorder=z,
                label=rf"{_label(scheme)}: $\|b[n]\|^2$")
        ax.plot(slots, sens, color=c, marker=m, ms=size, lw=width, ls="--", mfc="white",
                zorder=z, label=rf"{_label(scheme)}: tr$(A_s[n])$")
    ax.axhline(sc.p_max_w, color="0.4", lw=0.8, ls=":", label=r"$P_{\max}$")
    ax.set_xlabel("time slot n")
    ax.set_ylabel("power (W)")
    ax.set_xlim(0.5, sc.slots + 0.5)
    ax.set_ylim(-0.03 * sc.p_max_w, 1.08 * sc.p_max_w)
    ax.set_title("Power allocation between communication and sensing")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="center right", fontsize=8, framealpha=0.9)
    return fig, ax


def ground_extent(sc: Scenario, trajectories: Iterable[np.ndarray], margin_m: float = 40.0
                   ) -> tuple[float, float, float, float]:
    pts = [np.asarray([sc.start_m, sc.end_m, sc.user_m, sc.target_m, sc.eavesdropper_m])]
    pts += [np.asarray(t) for t in trajectories]
    allp = np.concatenate(pts)
    lo = allp.min(axis=0) - margin_m
    hi = allp.max(axis=0) + margin_m
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def plot_beampattern(sc: Scenario, results: Results, *, slot: int = 10,
                     method: str | None = None, schemes: Sequence[str] = DESIGN_SCHEMES,
                     resolution: int = 241, extent_m: Sequence[float] | None = None
                     ) -> tuple[Figure, np.ndarray]:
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
    maps = [model.beampattern_map(sc, np.asarray(r.trajectory_m)[n], np.asarray(r.b)[n],
                                  np.asarray(r.A_s)[n], xs, ys) for r in designs]
    vmax = max(float(m.max()) for m in maps)
    panel_h = 4.3
    width = len(designs) * (panel_h * (x1 - x0) / (y1 - y0) + 0.8) + 1.3
    fig, axes = _new_figure(width, panel_h + 0.9, ncols=len(designs))
    axes = np.atleast_1d(axes)
    image = None
    for ax, scheme, r, gain in zip(axes, schemes, designs, maps, strict=True):
        image = ax.imshow(gain, origin="lower", extent=(x0, x1, y0, y1), cmap="viridis",
                          vmin=0.0, vmax=vmax, interpolation="bilinear", aspect="equal")
        rho = np.asarray(r.trajectory_m)
        ax.plot(rho[:, 0], rho[:, 1], color="white", lw=0.8, alpha=0.6, ls="-")
        ax.scatter([rho[n, 0]], [rho[n, 1]], s=160, marker="*", color="white",
                   edgecolor="black", zorder=6, label=f"UAV at slot {slot}")
        _plot_nodes(ax, sc)
        lk = model.links(sc, rho[n:n + 1])
        b = np.asarray(r.b)[n:n + 1]
        A = np.asarray(r.A_s)[n:n + 1]
        g_u = float(model.sinr(lk.h_u, b, A)[0])
        g_e = float(model.sinr(lk.h_e, b, A)[0])
        z_t = float(model.beampattern(lk.phi_t, b, A)[0])
        z_e = float(model.beampattern(lk.phi_e, b, A)[0])
        cap = float(model.eavesdropper_threshold_w(sc, lk.d_e)[0])
        centre = (0.5 * (x0 + x1), 0.5 * (y0 + y1))
        _annotate(ax, sc.user_m, rf"$\gamma_u$ = {g_u:.3g}", centre)
        _annotate(ax, sc.eavesdropper_m, rf"$\gamma_e$ = {g_e:.3g}" + "\n"
                  + rf"$\zeta_e$ = {z_e:.2g} W" + "\n" + f"(cap {cap:.2g} W)", centre)
        _annotate(ax, sc.target_m, rf"$\zeta_t$ = {z_t:.3g} W", centre)
        ax.set_title(f"{_label(scheme)}, slot {slot}")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
    axes[0].legend(loc="lower left", fontsize=7, framealpha=0.85)
    cbar = fig.colorbar(image, ax=list(axes), shrink=0.9)
    cbar.set_label("beampattern gain (W)")
    return fig, axes


def _annotate(ax: Any, xy: tuple[float, float], text: str, centre: tuple[float, float]
              ) -> None:
    """Label a node, placing the text toward the middle of the panel so it stays inside."""
    right = xy[0] <= centre[0]
    above = xy[1] <= centre[1]
    ax.annotate(text, xy=xy, xytext=(9 if right else -9, 8 if above else -8),
                textcoords="offset points", fontsize=8, color="black", zorder=7,
                ha="left" if right else "right", va="bottom" if above else "top",
                bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="0.5", alpha=0.85))


def plot_secrecy_vs_antennas(data: Any, *, paired: bool = False, level: float = 0.95,
                             ax: Any = None) -> tuple[Figure, Any]:
    """Average secrecy rate versus M, one line per scheme, with confidence bands.

    Parameters
    ----------
    data : nlp_isac.storage.SweepData
    paired : bool
        Use only the runs where every scheme has a verified rate (see
        `nlp_isac.analysis.summarize`).
    level : float
        Confidence level of the band (Student-t interval of the mean).

    Returns
    -------
    (Figure, Axes)
    """
    from nlp_isac.analysis import summarize

    summ = summarize(data, paired=paired, level=level)
    fig, ax = _new_figure(6.4, 4.6) if ax is None else (ax.figure, ax)
    m = np.asarray(data.antennas)
    for s, scheme in enumerate(data.schemes):
        mean, half = summ["mean"][s], summ["half_width"][s]
        c = _color(scheme, s)
        # the relaxation often coincides with the proposed design: draw the first scheme
        # wider, below the others, so that both stay visible
        first = s == 0
        ax.plot(m, mean, color=c, marker=_MARKERS.get(scheme, "o"), lw=3.0 if first else 1.6,
                ms=9 if first else 5.5, zorder=2 if first else 3, label=_label(scheme))
        ok = np.isfinite(mean) & np.isfinite(half)
        ax.fill_between(m[ok], (mean - half)[ok], (mean + half)[ok], color=c, alpha=0.18,
                        lw=0)
    n = summ["n"]
    runs = f"{int(n.min())}" if n.min() == n.max() else f"{int(n.min())}-{int(n.max())}"
    ax.set_xlabel("number of antennas M")
    ax.set_ylabel("average secrecy rate (bps/Hz)")
    ax.set_xticks(m)
    ax.set_title(f"Average secrecy rate versus M ({runs} runs, {round(100 * level)}% CI)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=9)
    return fig, ax


def plot_convergence(results: Results, *, schemes: Sequence[str] | None = None,
                     methods: Sequence[str] | None = None, ax: Any = None
                     ) -> tuple[Figure, Any]:
    """Average secrecy rate after each outer iteration, per scheme and method.

    Iteration 0 is the initial design (after the first beamforming step); a scheme that
    stops at once (straight flight) shows one marker.

    Returns
    -------
    (Figure, Axes)
    """
    fig, ax = _new_figure(6.4, 4.4) if ax is None else (ax.figure, ax)
    keys = sorted(results, key=lambda k: (list(LABELS).index(k[0]) if k[0] in LABELS
                                          else len(LABELS), k[0], k[1]))
    all_methods = sorted({m for _, m in keys}, key=lambda m: (m != "ao", m))
    style = {m: _METHOD_STYLES[i % len(_METHOD_STYLES)] for i, m in enumerate(all_methods)}
    drawn = 0
    for i, (scheme, method) in enumerate(keys):
        if (schemes is not None and scheme not in schemes) or (
                methods is not None and method not in methods):
            continue
        hist = np.asarray(results[(scheme, method)].objective_history, dtype=float)
        if hist.size == 0:
            continue
        notes = [method] if len(all_methods) > 1 else []
        warm = str(results[(scheme, method)].stats.get("initial_trajectory", ""))
        if warm.startswith("warm start"):
            notes.append("warm start")
        label = _label(scheme) + (f" ({', '.join(notes)})" if notes else "")
        first = method == all_methods[0]
        ax.plot(np.arange(hist.size), hist, color=_color(scheme, i), ls=style[method],
                marker=_MARKERS.get(scheme, "o"), ms=5 if first else 6, lw=1.5,
                mfc=None if first else "white", label=label)
        drawn += 1
    if drawn == 0:
        raise ResultsFileError("the results hold no objective history to plot")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("outer iteration")
    ax.set_ylabel("average secrecy rate (bps/Hz)")
    ax.set_title("Convergence")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return fig, ax


# --------------------------------------------------------------------------- output
def save_figure(fig: Figure, out_dir: str | os.PathLike[str], name: str, *,
                formats: Sequence[str] = ("png", "pdf"), dpi: int = 150) -> list[Path]:
    """Save ``fig`` as ``out_dir/name.<format>`` for each format; return the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for fmt in formats:
        path = out / f"{name}.{fmt}"
        fig.savefig(path, dpi=dpi)
        paths.append(path)
    return paths


def write_figures(out_dir: str | os.PathLike[str], *, scenario: Scenario | None = None,
                  results: Results | None = None, sweep: Any = None,
                  method: str | None = None, slot: int = 10,
                  formats: Sequence[str] = ("png", "pdf"), dpi: int = 150) -> list[Path]:
    """Write every figure the inputs allow.

    With ``scenario`` and ``results``: ``trajectories``, ``power``, ``beampattern_slot<N>``
    (when both design schemes are stored) and ``convergence``; with ``sweep``:
    ``secrecy_vs_antennas``.

    Returns
    -------
    list of Path
        The files written.
    """
    written: list[Path] = []
    if results is not None and scenario is not None:
        have = {s for s, _ in results}
        designs = [s for s in DESIGN_SCHEMES if s in have]
        if designs:
            fig, _ = plot_trajectories(scenario, results, method=method, schemes=designs)
            written += save_figure(fig, out_dir, "trajectories", formats=formats, dpi=dpi)
            fig, _ = plot_power(scenario, results, method=method, schemes=designs)
            written += save_figure(fig, out_dir, "power", formats=formats, dpi=dpi)
            fig, _ = plot_beampattern(scenario, results, slot=slot, method=method,
                                      schemes=designs)
            written += save_figure(fig, out_dir, f"beampattern_slot{slot}", formats=formats,
                                   dpi=dpi)
        fig, _ = plot_convergence(results)
        written += save_figure(fig, out_dir, "convergence", formats=formats, dpi=dpi)
    if sweep is not None:
        fig, _ = plot_secrecy_vs_antennas(sweep)
        written += save_figure(fig, out_dir, "secrecy_vs_antennas", formats=formats, dpi=dpi)
    return written
