"""Tests of the figures (nlp_isac.report.plots) and the figures/export commands."""

from __future__ import annotations

import csv
from pathlib import Path

import designs
import matplotlib.image
import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.image import AxesImage

from nlp_isac.cli import app
from nlp_isac.core import schemes
from nlp_isac.core.result import Result
from nlp_isac.core.scenario import Scenario
from nlp_isac.io import results_file
from nlp_isac.methods.api import solve_schemes
from nlp_isac.model import secrecy as model
from nlp_isac.report import plots
from nlp_isac.study import analysis, sweep_file
from nlp_isac.study.data import INFEASIBLE_INPUT, SweepConfig, SweepData

SC = Scenario(slots=8)
SCHEMES = ("proposed", "no_sensing_security", "straight_flight", "mrt")


@pytest.fixture(scope="module")
def results() -> dict[tuple[str, str], Result]:
    """The four schemes of an 8-slot paper scenario (2 outer iterations, a few seconds)."""
    res = solve_schemes(SC, SCHEMES, options={"ao": {"max_outer": 2}})
    return {(s, r.method): r for s, r in res.items()}


@pytest.fixture(scope="module")
def sweep_data() -> SweepData:
    """A synthetic sweep (no solver): 4 schemes, M = 4, 6, 8, 5 runs."""
    cfg = SweepConfig(antennas=(4, 6, 8), runs=5, seed=0)
    d = SweepData.empty(cfg)
    rng = np.random.default_rng(1)
    for s in range(4):
        d.rate_bps_hz[s] = (np.array([3.0, 4.0, 5.0])[:, None] - 0.7 * s
                            + 0.2 * rng.standard_normal((3, 5)))
    d.rate_bps_hz[3, 0, 4] = np.nan
    d.status[:] = "converged"
    d.status[3, 0, 4] = INFEASIBLE_INPUT
    d.message[3, 0, 4] = "gamma_t: no beam"
    d.instance_time_s[:] = 1.0
    d.solve_time_s[:] = 0.5  # a verified run always records its solve time
    return d


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory, results, sweep_data
          ) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("files")
    res = results_file.write_results(folder / "paper.h5", SC, results)
    sw = sweep_file.write_sweep(folder / "sweep.h5", sweep_data)
    return res, sw


def test_trajectories(results) -> None:
    fig, ax = plots.plot_trajectories(SC, results)
    labels = [line.get_label() for line in ax.get_lines()]
    assert len(ax.get_lines()) == 3  # straight line and the two designs
    assert labels[0] == "straight flight"
    assert labels[1].startswith("proposed") and labels[2].startswith("without sensing")
    np.testing.assert_allclose(ax.get_lines()[1].get_xydata(),
                               results[("proposed", "ao")].trajectory_m)
    assert ax.get_legend() is None and ax.get_title() == ""  # outside; the caption: docs
    legend = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    for name in ("user", "target", "eavesdropper", r"start $\rho_I$", r"end $\rho_F$",
                 "straight flight"):
        assert name in legend
    # values to 4 digits: the paper's two designs differ in the third (3.2853, 3.2940)
    for i, scheme in ((1, "proposed"), (2, "no_sensing_security")):
        assert f"({results[(scheme, 'ao')].objective:.4f} bps/Hz)" in labels[i]
    # the first drawn wide below, the second thin, dashed and hollow on top
    first, second = ax.get_lines()[1:3]
    assert first.get_linewidth() > second.get_linewidth()
    assert second.get_zorder() > first.get_zorder()
    assert first.get_linestyle() != second.get_linestyle()
    assert ax.get_aspect() == 1.0
    assert "(m)" in ax.get_xlabel() and "(m)" in ax.get_ylabel()


def test_power(results) -> None:
    fig, ax = plots.plot_power(SC, results)
    lines = ax.get_lines()
    assert len(lines) == 5  # ||b||^2 and tr(A_s) for two designs, and P_max
    r = results[("proposed", "ao")]
    np.testing.assert_allclose(lines[0].get_ydata(), np.sum(np.abs(r.beam) ** 2, axis=1))
    np.testing.assert_allclose(lines[1].get_ydata(),
                               np.real(np.trace(r.A_s, axis1=1, axis2=2)), atol=1e-12)
    np.testing.assert_array_equal(lines[0].get_xdata(), np.arange(1, SC.slots + 1))
    assert "(W)" in ax.get_ylabel()


def test_beampattern_shares_one_colour_scale(results) -> None:
    fig, axes = plots.plot_beampattern(SC, results, slot=4, resolution=61)
    assert len(axes) == 2
    images = [next(a for a in ax.get_children() if isinstance(a, AxesImage)) for ax in axes]
    clims = [im.get_clim() for im in images]
    assert clims[0] == clims[1]
    assert clims[0][1] == pytest.approx(max(float(im.get_array().max()) for im in images))
    assert all(ax.get_aspect() == 1.0 for ax in axes)
    assert len(fig.axes) == 3  # two panels and one colour bar
    for ax, scheme in zip(axes, ("proposed", "no_sensing_security"), strict=True):
        texts = " ".join(t.get_text() for t in ax.texts)
        assert r"$\gamma_u$" in texts and r"$\gamma_e$" in texts
        r = results[(scheme, "ao")]
        lk = designs.links(SC, r.trajectory_m[3:4])
        g_u = model.sinr(lk.h_u, r.beam[3:4], r.A_s[3:4])[0]
        assert f"{g_u:.3g}" in texts
    # the map is the beampattern of the slot: its value at the eavesdropper matches
    r = results[("proposed", "ao")]
    ext = plots.ground_extent(SC, [r.trajectory_m, results[("no_sensing_security", "ao")]
                                   .trajectory_m])
    g = model.beampattern_map(SC, r.trajectory_m[3], r.b[3], r.A_s[3], np.linspace(
        ext[0], ext[1], 61), np.linspace(ext[2], ext[3], 61))
    np.testing.assert_allclose(images[0].get_array(), g)


def test_secrecy_vs_antennas(sweep_data) -> None:
    fig, ax = plots.plot_secrecy_vs_antennas(sweep_data)
    lines = ax.get_lines()
    assert [line.get_label() for line in lines] == [schemes.SCHEMES[s].label for s in SCHEMES]
    np.testing.assert_array_equal(lines[0].get_xdata(), [4, 6, 8])
    summ = analysis.summarize(sweep_data)
    np.testing.assert_allclose(lines[0].get_ydata(), summ["mean"][0])
    bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert len(bands) == 4
    assert "M" in ax.get_xlabel() and "bps/Hz" in ax.get_ylabel()
    # the legend sits below the axes, inside the figure ("best" put it over the MRT line)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)       # the figure's own canvas draws nothing
    canvas.draw()
    renderer = canvas.get_renderer()
    assert ax.get_legend() is None and len(fig.legends) == 1
    legend = fig.legends[0].get_window_extent(renderer)
    assert legend.y1 <= ax.xaxis.label.get_window_extent(renderer).y0 and legend.y0 >= 0.0
    assert 0.0 <= legend.x0 and legend.x1 <= fig.bbox.x1
    assert [t.get_text() for t in fig.legends[0].get_texts()] == [schemes.SCHEMES[s].label
                                                                  for s in SCHEMES]


def test_convergence_one_panel_per_scheme(results) -> None:
    both = {**results, **{(s, "other"): r for (s, _), r in results.items() if s != "mrt"}}
    fig, axes = plots.plot_convergence(both)
    assert [ax.get_title().replace("\n", " ") for ax in axes] == [
        f"({p}) {schemes.SCHEMES[s].label}" for p, s in zip("abcd", SCHEMES, strict=True)]
    for ax, scheme in zip(axes, SCHEMES, strict=True):
        lines = ax.get_lines()
        methods = ["ao"] + (["other"] if scheme != "mrt" else [])
        assert [ln.get_label().split(" ")[0] for ln in lines] == methods
        for ln, m in zip(lines, methods, strict=True):
            np.testing.assert_allclose(ln.get_ydata(), both[(scheme, m)].objective_history)
        lo, hi = ax.get_xlim()
        assert lo < 0 and hi >= 1  # one-point histories get a visible x range
    assert any("warm start" in ln.get_label() for ax in axes for ln in ax.get_lines())
    fig, axes = plots.plot_convergence(results, schemes=["mrt", "proposed"], width="column")
    assert len(axes) == 2 and fig.get_size_inches()[0] == pytest.approx(3.5)


def test_convergence_one_legend_below_and_plain_ticks(results) -> None:
    """One legend below the panels (inside, legends covered curves and spilled into the next
    panel), a method styled alike in every panel, and the one-point straight-flight panel
    with ticks of at most 4 significant digits (it showed 7-digit ticks)."""
    import dataclasses

    from matplotlib.backends.backend_agg import FigureCanvasAgg

    both = dict(results)
    for (s, _), r in results.items():
        both[(s, "global")] = dataclasses.replace(r, method="global", stats={},
                                                  objective_history=[r.objective + 0.01])
    fig, axes = plots.plot_convergence(both, width="column")
    FigureCanvasAgg(fig).draw()
    assert all(ax.get_legend() is None for ax in axes) and len(fig.legends) == 1
    assert [t.get_text() for t in fig.legends[0].get_texts()] == [
        "ao (warm start in (b))", "global"]
    box = fig.legends[0].get_window_extent()
    for ax in axes:
        assert box.y1 <= ax.get_window_extent().y0  # below every panel
        for ln in ax.get_lines():
            assert ln.get_linestyle() == ("-" if ln.get_label().startswith("ao") else "--")
    straight = axes[SCHEMES.index("straight_flight")]
    assert len(straight.get_lines()[0].get_xdata()) == 1
    lo, hi = straight.get_ylim()
    v = results[("straight_flight", "ao")].objective
    assert hi - lo >= 0.02 * v and lo < v < hi
    for t in straight.yaxis.get_ticklabels():
        assert len(t.get_text().replace(".", "").lstrip("0")) <= 4, t.get_text()


def test_missing_design_is_a_clear_error(results) -> None:
    from nlp_isac.core.errors import ResultsFileError, ScenarioError

    with pytest.raises(ResultsFileError, match="proposed/joint_nlp"):
        plots.plot_trajectories(SC, results, method="joint_nlp")
    with pytest.raises(ScenarioError, match="--slot"):
        plots.plot_beampattern(SC, results, slot=SC.slots + 1)


def test_figures_command_writes_png_and_pdf(files, tmp_path: Path) -> None:
    out = tmp_path / "figs"
    assert app.main(["figures", "--results", str(files[0]), str(files[1]), "--out",
                     str(out), "--slot", "4", "--dpi", "60"]) == 0
    names = ("trajectories", "power", "beampattern_slot4", "convergence",
             "secrecy_vs_antennas")
    for name in names:
        png, pdf = out / f"{name}.png", out / f"{name}.pdf"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert pdf.read_bytes()[:5] == b"%PDF-"
        img = matplotlib.image.imread(png)
        assert img.shape[0] > 100 and img.shape[1] > 100
        assert img[..., :3].std() > 0.05  # not blank
    # one method per scheme: no method comparison
    assert not (out / "method_comparison.csv").exists()
    assert not (out / "performance_profiles.png").exists()


def test_figures_command_errors(files, tmp_path: Path, capsys) -> None:
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"\x00" * 64)
    cases = [
        ["--results", str(junk)],
        ["--results", str(tmp_path / "missing.h5")],
        ["--results", str(files[0]), "--slot", "99"],
        ["--results", str(files[0]), "--method", "nope"],
        ["--results", str(files[0]), "--formats", "png,xyz"],
        ["--results", str(files[1]), str(files[1])],
    ]
    for case in cases:
        assert app.main(["figures", *case, "--out", str(tmp_path / "o")]) == 2, case
        err = capsys.readouterr().err.strip()
        assert err.startswith("nlp-isac: error:") and len(err.splitlines()) == 1


def test_export_command(files, results, sweep_data, tmp_path: Path) -> None:
    out = tmp_path / "csv"
    assert app.main(["export", "--results", str(files[0]), str(files[1]), "--csv",
                     str(out)]) == 0
    with (out / "designs.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {(r["scheme"], r["method"]) for r in rows} == set(results)
    with (out / "design_proposed_ao.csv").open() as fh:
        slots = list(csv.DictReader(fh))
    assert len(slots) == SC.slots
    r = results[("proposed", "ao")]
    np.testing.assert_allclose([float(s["x_m"]) for s in slots], r.trajectory_m[:, 0])
    np.testing.assert_allclose(np.mean([float(s["secrecy_rate_bps_hz"]) for s in slots]),
                               r.objective)
    with (out / "sweep_runs.csv").open() as fh:
        runs = list(csv.DictReader(fh))
    assert len(runs) == 4 * 3 * 5
    nan_row = next(x for x in runs if x["status"] == INFEASIBLE_INPUT)
    assert nan_row["avg_secrecy_rate_bps_hz"] == ""  # NaN is an empty field
    assert nan_row["message"] == "gamma_t: no beam" and nan_row["scheme"] == "mrt"
    # every row names the sweep's method and seed
    assert {(x["method"], x["seed"]) for x in runs} == {("ao", "0")}
    with (out / "sweep_summary.csv").open() as fh:
        summ = list(csv.DictReader(fh))
    assert len(summ) == 12
    assert {(x["method"], x["seed"]) for x in summ} == {("ao", "0")}
    assert float(summ[0]["mean_bps_hz"]) == pytest.approx(
        analysis.summarize(sweep_data)["mean"][0, 0])
    assert Scenario.from_toml(out / "scenario.toml") == SC
    with (out / "convergence.csv").open() as fh:
        conv = list(csv.DictReader(fh))
    assert len(conv) == sum(len(r.objective_history) for r in results.values())


def _all_text_sizes(fig) -> list[float]:
    from matplotlib.text import Text

    return [t.get_fontsize() for t in fig.findobj(Text) if t.get_visible() and t.get_text()]


def test_print_width_and_8pt_text(results, sweep_data) -> None:
    """At their print width every text is at least 8 pt (IEEE: 3.5 in column, 7.16 in
    page)."""
    makers = {
        "trajectories": lambda w: plots.plot_trajectories(SC, results, width=w),
        "power": lambda w: plots.plot_power(SC, results, width=w),
        "beampattern": lambda w: plots.plot_beampattern(SC, results, slot=4, resolution=21,
                                                        width=w),
        "secrecy": lambda w: plots.plot_secrecy_vs_antennas(sweep_data, width=w),
        "convergence": lambda w: plots.plot_convergence(results, width=w),
    }
    for name, make in makers.items():
        for width, inches in (("column", 3.5), ("page", 7.16), (5.0, 5.0), ("4.2", 4.2)):
            fig, _ = make(width)
            assert fig.get_size_inches()[0] == pytest.approx(inches), (name, width)
            sizes = _all_text_sizes(fig)
            assert sizes and min(sizes) >= 8.0, (name, width, min(sizes))
    assert plots.plot_power(SC, results)[0].get_size_inches()[0] == pytest.approx(3.5)
    assert plots.plot_beampattern(SC, results, slot=4, resolution=21)[0].get_size_inches()[
        0] == pytest.approx(7.16)
    from nlp_isac.core.errors import ScenarioError

    for bad in ("wide", 0.5, "30", "nan"):
        with pytest.raises(ScenarioError, match="--width"):
            plots.figure_width(bad)


def test_pdf_fonts_are_truetype_not_type3(results, tmp_path: Path) -> None:
    fig, _ = plots.plot_beampattern(SC, results, slot=4, resolution=21)  # mathtext too
    (pdf,) = plots.save_figure(fig, tmp_path, "bp", formats=("pdf",))
    data = pdf.read_bytes()
    assert b"/Type3" not in data
    assert b"/FontFile2" in data  # embedded TrueType
    (ps,) = plots.save_figure(fig, tmp_path, "bp", formats=("ps",))
    assert b"Type 3" not in ps.read_bytes() and b"/FontType 3" not in ps.read_bytes()


def test_degenerate_sweeps_get_sensible_limits() -> None:
    cfg = SweepConfig(antennas=(4,), runs=1, seed=0)
    d = SweepData.empty(cfg)
    d.rate_bps_hz[:, 0, 0] = [3.3, 3.31, 2.5, 0.3]
    fig, ax = plots.plot_secrecy_vs_antennas(d)
    assert ax.get_ylim()[0] == 0.0 and ax.get_ylim()[1] >= 3.31
    assert ax.get_xlim()[0] < 4 < ax.get_xlim()[1] and ax.get_xlim()[1] - ax.get_xlim()[0] >= 2
    assert ax.get_title() == "" and "of 1 run," in fig.legends[0].get_title().get_text()
    d.rate_bps_hz[:] = np.nan  # nothing verified: still a valid axis
    fig, ax = plots.plot_secrecy_vs_antennas(d)
    assert ax.get_ylim() == (0.0, 1.0)


def test_figures_command_width(files, tmp_path: Path, capsys) -> None:
    out = tmp_path / "w"
    assert app.main(["figures", "--results", str(files[1]), "--out", str(out), "--width",
                     "page", "--formats", "png", "--dpi", "100", "-q"]) == 0
    img = matplotlib.image.imread(out / "secrecy_vs_antennas.png")
    assert img.shape[1] == pytest.approx(716, abs=2)  # 7.16 in at 100 dpi
    assert app.main(["figures", "--results", str(files[1]), "--out", str(out), "--width",
                     "wide"]) == 2
    assert "--width" in capsys.readouterr().err


def test_one_run_has_no_interval(tmp_path: Path) -> None:
    """n = 1: the mean is the run, its spread and 95 % interval are undefined (NaN, an empty
    CSV field), not zero."""
    cfg = SweepConfig(antennas=(4, 6), runs=2, seed=0, schemes=("proposed",))
    d = SweepData.empty(cfg)
    d.rate_bps_hz[0] = [[3.0, np.nan], [4.0, 5.0]]
    summ = analysis.summarize(d)
    assert summ["n"].tolist() == [[1, 2]] and summ["mean"][0, 0] == 3.0
    assert np.isnan(summ["half_width"][0, 0]) and np.isnan(summ["std"][0, 0])
    # n = 2: t_{0.975, 1} = 12.706..., std = 0.7071
    assert summ["half_width"][0, 1] == pytest.approx(12.7062047 * np.sqrt(0.5) / np.sqrt(2))
    from nlp_isac.cli.commands.export import export_sweep

    export_sweep(tmp_path, d)
    with (tmp_path / "sweep_summary.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows[0]["ci95_low_bps_hz"] == "" and rows[0]["std_bps_hz"] == ""
    assert float(rows[1]["ci95_high_bps_hz"]) == pytest.approx(4.5 + 12.7062047 * 0.5)


# --------------------------------------------------------------------------- method comparison
def _toy(results) -> dict[tuple[str, str], Result]:
    """3 instances (schemes) x 2 methods, values and times chosen by hand; joint_nlp fails
    on straight flight (unverified) although it is the faster there."""
    import dataclasses

    table = {"proposed": ((2.0, 1.0), (1.0, 4.0)),
             "no_sensing_security": ((1.5, 2.0), (3.0, 1.0)),
             "straight_flight": ((4.0, 1.0), (None, 0.5))}
    out = {}
    for scheme, rows in table.items():
        for method, (value, t) in zip(("ao", "joint_nlp"), rows, strict=True):
            r = results[(scheme, "ao")]
            out[(scheme, method)] = dataclasses.replace(
                r, method=method, verified=value is not None, stats={"solve_time_s": t},
                objective=float("nan") if value is None else value)
    return out


def test_performance_profiles_by_hand(results) -> None:
    """Dolan–Moré on the toy: value ratios best/F = (1, 2), (2, 1), (1, inf) and time ratios
    (1, 4), (2, 1), (1, inf) (a failed solve never counts, however fast), so
    rho_ao = 2/3 at tau = 1 and 1 from tau = 2; rho_joint_nlp = 1/3 at 1, 2/3 from 2 (value)
    or from 4 (time), and never more."""
    from nlp_isac.report import comparison

    rows = comparison.comparison_rows(_toy(results))
    assert [(r.instance, r.method) for r in rows] == [
        ("no_sensing_security", "ao"), ("no_sensing_security", "joint_nlp"),
        ("proposed", "ao"), ("proposed", "joint_nlp"), ("straight_flight", "ao"),
        ("straight_flight", "joint_nlp")]
    assert [r.ratio for r in rows][:5] == [0.5, 1.0, 1.0, 0.5, 1.0]
    assert np.isnan(rows[5].ratio) and {r.reference for r in rows} == {"best"}
    methods = comparison.methods_of(rows)
    assert methods == ["ao", "joint_nlp"]
    inst, t_cost, v_cost = comparison.profile_costs(rows, methods)
    assert len(inst) == 3
    taus = [1.0, 1.5, 2.0, 3.99, 4.0, 1e9]
    value = comparison.performance_profile(v_cost, taus)
    time = comparison.performance_profile(t_cost, taus)
    third = 1 / 3
    assert value.tolist() == [[2 * third, 2 * third, 1, 1, 1, 1],
                              [third, third, 2 * third, 2 * third, 2 * third, 2 * third]]
    assert time.tolist() == [[2 * third, 2 * third, 1, 1, 1, 1],
                             [third, third, third, third, 2 * third, 2 * third]]
    # the drawn step curves hold the same values
    fig, axes = comparison.plot_performance_profiles(rows)
    ao_time = axes[0].get_lines()[0]
    assert ao_time.get_label() == "ao"
    np.testing.assert_array_equal(ao_time.get_xdata()[:4], [1.0, 1.0, 1.0, 2.0])
    assert ao_time.get_ydata().tolist()[:4] == [2 * third, 2 * third, 2 * third, 1.0]
    assert fig.legends[0].get_title().get_text() == "3 instances"


def test_comparison_uses_the_certified_bound_and_writes_a_table(results, tmp_path) -> None:
    import csv as csv_
    import dataclasses

    from nlp_isac.report import comparison

    toy = _toy(results)
    g = toy[("proposed", "ao")]
    toy[("proposed", "global")] = dataclasses.replace(
        g, method="global", stats={"solve_time_s": 9.0, "upper_bound_bps_hz": 2.5,
                                   "bound_certified": True})
    rows = comparison.comparison_rows(toy)
    prop = {r.method: r for r in rows if r.scheme == "proposed"}
    assert {r.reference for r in prop.values()} == {"bound"}
    assert prop["ao"].ratio == 2.0 / 2.5 and prop["joint_nlp"].ratio == 1.0 / 2.5
    fig, ax = comparison.plot_method_scatter(rows)
    assert ax.get_ylabel() == "value / certified bound (else best value)"
    assert ax.get_xscale() == "log" and ax.get_xlabel() == "solve time (s)"
    ao = ax.collections[0]
    assert ao.get_label().startswith("ao")
    np.testing.assert_array_equal(ao.get_offsets()[:, 1], [0.5, 0.8, 1.0])
    # an uncertified bound is no reference
    toy[("proposed", "global")].stats["bound_certified"] = False
    assert {r.reference for r in comparison.comparison_rows(toy)} == {"best"}
    path = comparison.write_comparison_csv(tmp_path / "t.csv", rows)
    with path.open() as fh:
        table = list(csv_.DictReader(fh))
    assert tuple(table[0]) == comparison.COLUMNS and len(table) == 7
    failed = next(r for r in table if r["scheme"] == "straight_flight"
                  and r["method"] == "joint_nlp")
    assert failed["value_bps_hz"] == "" and failed["ratio"] == "" and failed["time_s"] == "0.5"
    assert float(next(r for r in table if r["instance"] == "proposed"
                      and r["method"] == "ao")["bound_bps_hz"]) == 2.5


def test_comparison_of_a_sweep_of_two_methods() -> None:
    """A (scheme, point, run) is an instance; pairs a method does not solve have no row."""
    from nlp_isac.report import comparison
    from nlp_isac.study.data import NOT_APPLICABLE

    cfg = SweepConfig(antennas=(4, 6), runs=2, seed=0, methods=("ao", "joint_nlp"))
    d = SweepData.empty(cfg)
    ok = d.statuses != NOT_APPLICABLE
    d.rates[ok] = 2.0
    d.rates[1][ok[1]] = 1.0
    d.statuses[ok] = "converged"
    d.solve_times[ok] = 1.0
    rows = comparison.comparison_rows(sweep=d)
    assert len(rows) == int(ok.sum())
    assert {r.instance for r in rows} >= {"proposed|antennas=4|run=0"}
    assert all(r.ratio == (1.0 if r.method == "ao" else 0.5) for r in rows)
    assert plots.compared_rows(None, d) == rows
    assert plots.compared_rows(None, d.for_method("ao")) == []  # one method: no comparison


def test_figures_command_compares_methods(results, tmp_path: Path) -> None:
    """A results file with two methods per scheme (as `compare` writes) gives the
    comparison figures and the tidy table; one method gives neither."""
    import dataclasses

    two = dict(results)
    for (s, _), r in results.items():
        two[(s, "ao_copy")] = dataclasses.replace(
            r, method="ao_copy", stats={**r.stats, "solve_time_s": 2.0 * r.solve_time_s})
    path = results_file.write_results(tmp_path / "compare.h5", SC, two)
    out = tmp_path / "figs"
    assert app.main(["figures", "--results", str(path), "--out", str(out), "--slot", "4",
                     "--formats", "png", "--dpi", "60", "-q"]) == 0
    assert (out / "method_scatter.png").exists() and (out / "performance_profiles.png").exists()
    with (out / "method_comparison.csv").open() as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 8 and {r["method"] for r in table} == {"ao", "ao_copy"}
    assert all(float(r["ratio"]) == 1.0 for r in table)  # the same designs


def test_secrecy_vs_users_leaves_a_missing_point_out() -> None:
    """A refused or unverified point (value None) is a gap (NaN) in its curve, never 0; a
    verified 0 stays 0; K and the schemes are sorted (schemes in SCHEMES order)."""
    from nlp_isac.report.users import plot_secrecy_vs_users, secrecy_table

    rows = [{"objective": "sum", "users": 2, "scheme": "zf", "value": None},
            {"objective": "sum", "users": 1, "scheme": "zf", "value": 2.5},
            {"objective": "sum", "users": 2, "scheme": "proposed", "value": 4.0},
            {"objective": "sum", "users": 1, "scheme": "proposed", "value": 3.0},
            {"objective": "min", "users": 1, "scheme": "proposed", "value": 3.0},
            {"objective": "min", "users": 2, "scheme": "proposed", "value": 0.0}]
    ks, schemes, tables = secrecy_table(rows)
    assert list(ks) == [1, 2] and schemes == ("proposed", "zf")
    np.testing.assert_array_equal(tables["sum"], [[3.0, 4.0], [2.5, np.nan]])
    np.testing.assert_array_equal(tables["min"], [[3.0, 0.0], [np.nan, np.nan]])
    fig, axes = plot_secrecy_vs_users(rows)
    zf = [ln for ln in axes[0].get_lines() if ln.get_label() == "zero forcing"][0]
    np.testing.assert_array_equal(zf.get_ydata(), [2.5, np.nan])


def test_trajectories_and_beampattern_draw_every_user() -> None:
    """With K = 3 users the trajectory figure marks each user (U1..U3 at its position) and
    the beampattern panels name the weakest user; the layout rules hold."""
    from matplotlib.collections import PathCollection
    from test_figures_layout import layout_problems

    from nlp_isac.core.result import Status

    users = ((250.0, 520.0), (330.0, 560.0), (220.0, 430.0))
    sc = Scenario(slots=6, user_m=users)
    rho = model.straight_trajectory(sc)
    b = np.full((6, 3, sc.antennas), 0.1 + 0.0j)
    A = np.broadcast_to(0.1 * np.eye(sc.antennas), (6, sc.antennas, sc.antennas)).astype(complex)
    r = Result("proposed", "ao", Status.CONVERGED, rho, b, A, np.zeros(0),
               objective=1.0)
    results = {("proposed", "ao"): r, ("no_sensing_security", "ao"):
               Result("no_sensing_security", "ao", Status.CONVERGED, rho, b, A, np.zeros(0),
                      objective=1.0)}
    fig, ax = plots.plot_trajectories(sc, results)
    marks = [c for c in ax.collections if isinstance(c, PathCollection)
             and c.get_label() == "users"]
    assert len(marks) == 1
    np.testing.assert_array_equal(marks[0].get_offsets(), np.asarray(users))
    tags = {t.get_text(): t.xy for t in ax.texts}
    assert {k: tuple(v) for k, v in tags.items()} == {f"U{i + 1}": u for i, u in enumerate(users)}
    assert not layout_problems("trajectories K=3", fig)
    fig, axes = plots.plot_beampattern(sc, results, slot=3, resolution=21)
    numbers = [t.get_text() for t in axes[0].texts if "gamma" in t.get_text()]
    assert len(numbers) == 1 and numbers[0].startswith("min $\\gamma_u$ = ")
    assert "(U" in numbers[0] and "on U" in numbers[0]
