"""The layout of every figure `nlp_isac.report.plots.iter_figures` draws (the ones
`write_figures` saves), at IEEE column width and at the default widths, measured on the
rendered canvas.

For the paper-like 8-slot scenario and for one with 3 targets and 2 eavesdroppers (and an
energy budget, so that the energy figure is drawn too), with two methods per design scheme
(so that the method-comparison figures are drawn) and a synthetic sweep of two methods:

* no legend box, and no text box, contains a data point: the renderer's bounding boxes
  (``legend.get_window_extent()``) against every visible point of every Line2D and
  PathCollection, transformed to pixels by the artist's own transform (``ax.transData`` for
  data coordinates), and every legend lies inside the figure;
* no figure title, and panel titles only as labels "(a) ...";
* one unit style, "x (m)": no "[" in any axis or colour-bar label;
* every text at least 8 pt; linear tick labels with at most 5 digits;
* no two curves of one axes drawn alike but for their colour (one would hide the other).
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PathCollection
from matplotlib.colors import to_rgba
from matplotlib.text import Text

from nlp_isac.core.result import Result
from nlp_isac.core.scenario import Scenario, random_scenario
from nlp_isac.methods.api import solve_schemes
from nlp_isac.model import energy
from nlp_isac.report import plots
from nlp_isac.study.data import NOT_APPLICABLE, SweepConfig, SweepData

SCHEMES = ("proposed", "no_sensing_security", "straight_flight", "mrt")


def _with_second_method(res: dict[str, Result], third: bool = False
                        ) -> dict[tuple[str, str], Result]:
    """``{(scheme, "ao"): ...}`` plus a ``global`` entry per design scheme: the AO design
    with a certified bound 2 % above it (a real global solve takes minutes; the figures'
    layout is what is tested here); ``third``: and a copy named ``joint_nlp_from_ao`` of
    every scheme's (a long name in the legends)."""
    out = {(s, r.method): r for s, r in res.items()}
    if third:
        for s, r in res.items():
            out[(s, "joint_nlp_from_ao")] = dataclasses.replace(
                r, method="joint_nlp_from_ao",
                stats={**r.stats, "solve_time_s": 3.0 * r.solve_time_s})
    for s in ("proposed", "no_sensing_security"):
        r = res[s]
        out[(s, "global")] = dataclasses.replace(
            r, method="global", objective_history=np.asarray([r.objective]),
            stats={**r.stats, "upper_bound_bps_hz": 1.02 * r.objective,
                   "bound_certified": True, "solve_time_s": 20.0 * r.solve_time_s})
    return out


@pytest.fixture(scope="module")
def paper_like() -> tuple[Scenario, dict[tuple[str, str], Result]]:
    sc = Scenario(slots=8)
    res = solve_schemes(sc, SCHEMES, options={"ao": {"max_outer": 2}})
    return sc, _with_second_method(res, third=True)


@pytest.fixture(scope="module")
def many_nodes() -> tuple[Scenario, dict[tuple[str, str], Result]]:
    sc = random_scenario(7, 1, Scenario(slots=8), targets=3, eavesdroppers=2)
    res = solve_schemes(sc, SCHEMES, options={"ao": {"max_outer": 2}})
    assert all(r.verified for r in res.values())
    # drawn with an energy budget (which AO does not impose), so the energy figure is too
    budget = dataclasses.replace(sc, energy_budget_j=3.0 * energy.min_flight_energy_j(sc))
    return budget, _with_second_method(res)


@pytest.fixture(scope="module")
def sweep() -> SweepData:
    """A synthetic sweep (no solver) of two methods: 4 schemes, M = 4, 6, 8, 3 runs."""
    cfg = SweepConfig(antennas=(4, 6, 8), runs=3, seed=0, methods=("ao", "joint_nlp"))
    d = SweepData.empty(cfg)
    rng = np.random.default_rng(1)
    for q in range(2):
        ok = d.statuses[q] != NOT_APPLICABLE
        rates = (np.array([3.0, 4.0, 5.0])[None, :, None] - 0.7 * np.arange(4)[:, None, None]
                 - 0.1 * q + 0.2 * rng.standard_normal((4, 3, 3)))
        d.rates[q] = np.where(ok, rates, np.nan)
        d.statuses[q] = np.where(ok, "converged", d.statuses[q])
        d.solve_times[q] = np.where(ok, (1.0 + 3 * q) * rng.uniform(0.5, 2.0, (4, 3, 3)),
                                    np.nan)
    d.instance_times[:] = 1.0
    return d


def _points(ax) -> np.ndarray:
    """Pixel positions of every visible data point of ``ax`` (inside its box)."""
    pts = [np.zeros((0, 2))]
    for line in ax.get_lines():
        if line.get_visible() and len(line.get_xdata()):
            xy = np.column_stack([line.get_xdata(), line.get_ydata()]).astype(float)
            pts.append(line.get_transform().transform(xy))
    for coll in ax.collections:
        if isinstance(coll, PathCollection) and coll.get_visible():
            off = np.asarray(coll.get_offsets(), dtype=float)
            if off.size:
                pts.append(coll.get_offset_transform().transform(off))
    xy = np.concatenate(pts)
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    box = ax.bbox
    inside = ((xy[:, 0] >= box.x0 - 0.5) & (xy[:, 0] <= box.x1 + 0.5)
              & (xy[:, 1] >= box.y0 - 0.5) & (xy[:, 1] <= box.y1 + 0.5))
    return xy[inside]


def _fill(line) -> str:
    """A line's markers: filled in its own colour, or the colour they are filled with."""
    face = line.get_markerfacecolor()
    same = to_rgba(face) == to_rgba(line.get_color())
    return "own colour" if same else str(face)


def layout_problems(name: str, fig) -> list[str]:
    """Every rule of this module that ``fig`` breaks, as readable lines."""
    FigureCanvasAgg(fig).draw()  # a Figure's own canvas lays nothing out
    bad = []
    axes = [ax for ax in fig.axes if ax.get_visible()]
    points = np.concatenate([_points(ax) for ax in axes])
    boxes = [("legend", leg) for leg in fig.legends]
    boxes += [("legend", ax.get_legend()) for ax in axes if ax.get_legend() is not None]
    boxes += [("text box", t) for ax in axes for t in ax.texts
              if t.get_visible() and t.get_bbox_patch() is not None]
    for what, artist in boxes:
        ext = artist.get_window_extent()
        covered = [p for p in points if ext.x0 < p[0] < ext.x1 and ext.y0 < p[1] < ext.y1]
        if covered:
            bad.append(f"{name}: a {what} covers {len(covered)} data point(s)")
        if what == "legend" and not (ext.x0 >= -1 and ext.y0 >= -1
                                     and ext.x1 <= fig.bbox.x1 + 1
                                     and ext.y1 <= fig.bbox.y1 + 1):
            bad.append(f"{name}: a legend leaves the figure ({ext} vs {fig.bbox})")
    if fig.get_suptitle():
        bad.append(f"{name}: a figure title")
    data_axes = [ax for ax in axes if ax.get_lines() or ax.collections]
    for ax in axes:
        title = ax.get_title()
        if title and (len(data_axes) == 1 or not re.match(r"\([a-z]\) ", title)):
            bad.append(f"{name}: a title {title!r} (captions go in the docs)")
        for label in (ax.get_xlabel(), ax.get_ylabel()):
            if "[" in label:
                bad.append(f"{name}: unit in brackets: {label!r}")
        for axis, scale in ((ax.xaxis, ax.get_xscale()), (ax.yaxis, ax.get_yscale())):
            if scale != "linear":
                continue
            for tick in axis.get_ticklabels():
                digits = sum(ch.isdigit() for ch in tick.get_text())
                if tick.get_visible() and digits > 5:
                    bad.append(f"{name}: tick {tick.get_text()!r} has {digits} digits")
        styles = [(ln.get_linestyle(), ln.get_marker(), _fill(ln), ln.get_linewidth(),
                   ln.get_markersize()) for ln in ax.get_lines() if len(ln.get_xdata()) > 1]
        if len(set(styles)) < len(styles):
            bad.append(f"{name}: two curves drawn alike but for colour ({styles})")
    small = [t.get_fontsize() for t in fig.findobj(Text) if t.get_visible() and t.get_text()
             and t.get_fontsize() < 8.0]
    if small:
        bad.append(f"{name}: text below 8 pt ({sorted(set(small))})")
    return bad


def _all_figures(sc, results, sweep_data, width) -> dict[str, object]:
    figs = dict(plots.iter_figures(scenario=sc, results=results, sweep=sweep_data, slot=4,
                                   width=width, map_spacing_m=4.0 * sc.v_step_m))
    assert {"trajectories", "power", "beampattern_slot4", "convergence",
            "secrecy_map_proposed", "secrecy_map_no_sensing_security", "method_scatter",
            "performance_profiles"} <= set(figs)
    return figs


#: A column for every figure, and the widths `nlp-isac figures` uses by default (a page for
#: the beampattern and convergence panels).
WIDTHS = ("column", None)


@pytest.mark.parametrize("width", WIDTHS)
def test_paper_like_figures_keep_their_layout(paper_like, sweep, width) -> None:
    sc, results = paper_like
    figs = _all_figures(sc, results, sweep, width)
    assert {"secrecy_vs_antennas_ao", "secrecy_vs_antennas_joint_nlp"} <= set(figs)
    problems = [p for name, fig in figs.items() for p in layout_problems(name, fig)]
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("width", ["column", pytest.param(None, marks=pytest.mark.slow)])
def test_many_node_figures_keep_their_layout(many_nodes, width) -> None:
    sc, results = many_nodes
    figs = _all_figures(sc, results, None, width)
    assert "energy" in figs
    problems = [p for name, fig in figs.items() for p in layout_problems(name, fig)]
    assert not problems, "\n".join(problems)


def test_the_layout_check_sees_a_covered_point() -> None:
    """The check itself: a legend inside the axes over the data, a title, "[m]", a 7-digit
    tick and two curves alike are each reported."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(3.5, 3.0))
    ax = fig.subplots()
    x = np.linspace(0, 1, 50)
    ax.plot(x, 3.123456 + 1e-6 * x, label="a")
    ax.plot(x, 3.123456 + 2e-6 * x, label="b")
    ax.ticklabel_format(axis="y", useOffset=False)
    ax.legend(loc="center")
    ax.set_title("a title")
    ax.set_xlabel("x [m]")
    text = "\n".join(layout_problems("toy", fig))
    for what in ("legend covers", "a title", "brackets", "digits", "alike"):
        assert what in text, (what, text)
    fig = Figure(figsize=(3.5, 3.0))
    ax = fig.subplots()
    ax.plot(x, x, label="a")
    fig.legend(loc="center left", bbox_to_anchor=(0.9, 0.5))  # half out of the figure
    assert [p for p in layout_problems("toy", fig) if "leaves the figure" in p]


@pytest.fixture(scope="module")
def with_joint(paper_like) -> dict[tuple[str, str], Result]:
    """The paper-like designs and real ``joint_nlp`` solves (their IPOPT iterations in the
    solver history) of the three schemes it solves (about 3 s)."""
    sc, results = paper_like
    joint = solve_schemes(sc, SCHEMES[:3], method="joint_nlp")
    assert all(len(r.solver_history.of("ipopt")) > 3 for r in joint.values())
    return {**results, **{(s, r.method): r for s, r in joint.items()}}


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("x", plots.CONVERGENCE_AXES)
def test_convergence_on_each_axis_keeps_its_layout(with_joint, x, width) -> None:
    """Outer and IPOPT iterations (two rows of panels) and the time axis (log): no legend
    over data, labelled axes, 8-pt text, short ticks."""
    fig, axes = plots.plot_convergence(with_joint, x=x, width=width)
    labels = {ax.get_xlabel() for ax in axes} - {""}
    want = ({plots.OUTER_AXIS, plots.IPOPT_AXIS} if x == "iterations"
            else {plots.TIME_AXIS})
    assert labels == want
    assert len(axes) == (4 + 3 if x == "iterations" else 4)
    problems = layout_problems(f"convergence ({x})", fig)
    assert not problems, "\n".join(problems)


def _users_rows() -> list[dict]:
    """Rows of the secrecy-against-K study (`nlp_isac.report.users`): five schemes, K = 1..6,
    values as the study's (sum rising, min collapsing to near 0), zero forcing refused above
    K = 4 and the SDR schemes refused with the min objective for K > 1 (None)."""
    rows = []
    for obj in ("sum", "min"):
        for k in range(1, 7):
            for s, name in enumerate(SCHEMES + ("zf",)):
                value = (3.2 + 0.3 * k - 0.8 * s if obj == "sum" else 3.2 / k ** 3 - 0.01 * s)
                if (name == "zf" and k > 4) or (obj == "min" and k > 1 and s < 3):
                    value = None
                rows.append({"objective": obj, "users": k, "scheme": name,
                             "value": None if value is None else max(value, 0.0)})
    return rows


@pytest.mark.parametrize("width", ("column", "page"))
def test_secrecy_vs_users_keeps_its_layout(width) -> None:
    from nlp_isac.report.users import plot_secrecy_vs_users

    fig, axes = plot_secrecy_vs_users(_users_rows(), width=width)
    assert len(axes) == 2
    problems = layout_problems("secrecy_vs_users", fig)
    assert not problems, "\n".join(problems)
