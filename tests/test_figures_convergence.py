"""The convergence figure draws each method on its own iterations, or all on time
(`nlp_isac.report.plots.plot_convergence`): hand-built results with known histories, so
every line's x and y and every axis label are known."""

from __future__ import annotations

import numpy as np
import pytest

from nlp_isac.cli import app
from nlp_isac.core.history import SolverHistory
from nlp_isac.core.result import Result, Status
from nlp_isac.report import plots

N, M = 4, 2


def _result(method: str, history: list[float], *, scheme: str = "proposed",
            rows: list[dict] | None = None, stats: dict | None = None,
            records: list[dict] | None = None) -> Result:
    return Result(scheme, method, Status.CONVERGED, np.zeros((N, 2)),
                  np.zeros((N, M), complex), np.zeros((N, M, M), complex),
                  np.asarray(history, dtype=float), dict(stats or {}), verified=True,
                  history=list(records or []), objective=history[-1],
                  solver_history=SolverHistory.from_rows(rows or []))


def _ipopt(name: str, objectives: list[float]) -> list[dict]:
    return [{"solver": "ipopt", "name": name, "iteration": i, "objective": f,
             "status": "converged", "inf_pr": 0.0} for i, f in enumerate(objectives)]


#: A joint NLP's history: an SDR start (conic), two joint NLP calls and, between them, a
#: trajectory NLP of another method (e.g. the AO start of joint_nlp_from_ao), not drawn.
_CALLS = [[{"solver": "clarabel", "name": "conic", "iteration": 11, "objective": 50.0,
            "status": "converged"}],
          _ipopt("joint_sub_N4_ss", [-1.0, -1.5, -1.8, -2.0]),
          _ipopt("traj_ipopt_M2_N4_ss", [-7.0, -8.0]),
          _ipopt("joint_sub_N4_ss", [-2.0, -2.1, -2.2])]
JOINT_ROWS = [{**row, "call": c} for c, rows in enumerate(_CALLS) for row in rows]


def _lines(ax) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    return {ln.get_label(): (np.asarray(ln.get_xdata(), float),
                             np.asarray(ln.get_ydata(), float)) for ln in ax.get_lines()}


def test_ao_on_outer_iterations_and_the_joint_nlp_on_its_ipopt_iterations() -> None:
    results = {("proposed", "ao"): _result("ao", [1.0, 1.4, 1.6]),
               ("proposed", "joint_nlp"): _result("joint_nlp", [1.2, 2.2], rows=JOINT_ROWS),
               ("mrt", "ao"): _result("ao", [0.2, 0.3], scheme="mrt")}
    fig, axes = plots.plot_convergence(results)
    assert [ax.get_title() for ax in axes] == ["(a) proposed", "(b) MRT beamforming",
                                               "(c) proposed"]
    assert [ax.get_xlabel() for ax in axes] == ["AO outer iteration"] * 2 + ["IPOPT iteration"]
    assert axes[0].get_ylabel() == "avg. secrecy rate (bps/Hz)"
    assert axes[2].get_ylabel() == "NLP objective \u2212f (bps/Hz)"
    ao = _lines(axes[0])
    assert list(ao) == ["ao"]
    np.testing.assert_array_equal(ao["ao"][0], [0.0, 1.0, 2.0])
    np.testing.assert_array_equal(ao["ao"][1], [1.0, 1.4, 1.6])
    joint = _lines(axes[2])
    assert list(joint) == ["joint_nlp"]
    # x: IPOPT iterations so far (the second call's start at the first's 3 iterations), a
    # break between calls; y: -f, the conic and the trajectory NLP's rows left out
    np.testing.assert_array_equal(joint["joint_nlp"][0], [0, 1, 2, 3, np.nan, 3, 4, 5])
    np.testing.assert_array_equal(joint["joint_nlp"][1],
                                  [1.0, 1.5, 1.8, 2.0, np.nan, 2.0, 2.1, 2.2])
    assert len(fig.legends) == 1
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["ao", "joint_nlp"]


def test_a_joint_nlp_without_ipopt_rows_keeps_its_outer_history() -> None:
    """A file written before solver histories: the verified start and end, on the outer
    axis (the label says so), rather than nothing."""
    r = _result("joint_nlp_from_ao", [1.2, 2.2])
    label, x, y = plots.convergence_line(r)
    assert label == "AO outer iteration"
    np.testing.assert_array_equal(x, [0.0, 1.0])
    np.testing.assert_array_equal(y, [1.2, 2.2])


def test_time_axis_places_every_verified_point_at_its_measured_time() -> None:
    ao = _result("ao", [1.0, 1.4, 1.6], stats={"solve_time_s": 2.0},
                 records=[{"iteration": 1, "time_s": 0.5}, {"iteration": 2, "time_s": 0.25}])
    joint = _result("joint_nlp", [1.2, 2.2], rows=JOINT_ROWS,
                    stats={"solve_time_s": 1.5, "warm_start_time_s": 0.8})
    warm = _result("joint_nlp_cold", [0.9, 2.1], scheme="mrt",
                   stats={"solve_time_s": 3.0, "warm_start_time_s": 0.0})
    glob = _result("global", [2.3], stats={"solve_time_s": 5.0})
    results = {("proposed", "ao"): ao, ("proposed", "joint_nlp"): joint,
               ("proposed", "global"): glob, ("mrt", "joint_nlp_cold"): warm}
    fig, axes = plots.plot_convergence(results, x="time")
    assert len(axes) == 2 and [ax.get_xlabel() for ax in axes] == ["time since start (s)"] * 2
    assert all(ax.get_xscale() == "log" for ax in axes)
    assert axes[0].get_ylabel() == "avg. secrecy rate (bps/Hz)"
    got = _lines(axes[0])
    # the AO: each point at the solve time less the iterations after it
    np.testing.assert_allclose(got["ao"][0], [1.25, 1.75, 2.0])
    np.testing.assert_array_equal(got["ao"][1], [1.0, 1.4, 1.6])
    np.testing.assert_array_equal(got["joint_nlp"][0], [0.8, 1.5])
    np.testing.assert_array_equal(got["joint_nlp"][1], [1.2, 2.2])
    np.testing.assert_array_equal(got["global"][0], [5.0])
    # a start at t = 0 has no place on the log axis: the end only
    cold = _lines(axes[1])["joint_nlp_cold"]
    np.testing.assert_array_equal(cold[0], [3.0])
    np.testing.assert_array_equal(cold[1], [2.1])


def test_time_needs_a_solve_time_and_an_unknown_axis_is_refused() -> None:
    label, x, y = plots.convergence_line(_result("ao", [1.0, 1.4]), x="time")
    assert label == "time since start (s)" and x.size == 0 and y.size == 0
    with pytest.raises(ValueError, match="x is 'seconds'"):
        plots.convergence_line(_result("ao", [1.0]), x="seconds")
    for results in ({("proposed", "ao"): _result("ao", [1.0])}, {}):
        with pytest.raises(ValueError, match="x is 'seconds'"):
            plots.plot_convergence(results, x="seconds")


def test_the_command_line_offers_the_axes_of_the_figure(tmp_path, capsys) -> None:
    import argparse

    from nlp_isac.cli.commands import figures

    parser = argparse.ArgumentParser()
    figures.add_arguments(parser)
    opt = next(a for a in parser._actions if a.dest == "convergence_axis")
    assert tuple(opt.choices) == plots.CONVERGENCE_AXES and opt.default == "iterations"
    # a bad choice: exit 2 naming the option, before any file is read
    assert app.main(["figures", "--results", str(tmp_path / "none.h5"), "--out",
                     str(tmp_path / "o"), "--convergence-axis", "seconds"]) == 2
    err = capsys.readouterr().err
    assert "--convergence-axis" in err and "none.h5" not in err
