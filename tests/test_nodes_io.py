"""Input and output of several targets, several eavesdroppers, error disks and an energy
budget (issue 9): the HDF5 node table and per-slot report, read back and re-verified; old
files; the sweep's ``--targets``/``--eavesdroppers``; the CSV export; the figures; refusals on
the command line.

The multi-node design here is feasible by construction for any node placement (no solver):
with total power P <= Gamma_e D^2 / M every beampattern gain is at most M P <= Gamma_e D^2 <=
every cap (d >= D), and A_s = (P_s / M) I gives every target zeta_t >= P_s, above its floor
Gamma_t d_t^2 for a small Gamma_t.
"""

from __future__ import annotations

import csv
from pathlib import Path

import h5py
import numpy as np
import pytest
import xarray as xr
from test_cli import one_error_line
from test_formats import _assert_netcdf_attributes

from nlp_isac.cli import app
from nlp_isac.core.errors import ResultsFileError, ScenarioError
from nlp_isac.core.features import FEATURES
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario, paper_scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.io import h5, results_file
from nlp_isac.methods.registry import finalize
from nlp_isac.model import energy, nodes, report, secrecy
from nlp_isac.report import plots
from nlp_isac.study import sweep_file
from nlp_isac.study.data import SweepConfig, SweepData

DATA = Path(__file__).parent / "data"
ENGINES = [("h5netcdf", {}), ("netcdf4", {"auto_complex": True})]

#: Two targets, two eavesdroppers with error disks 5 m and 10 m (the second one close to
#: the straight flight line x = 300, so it is the worst in every slot), an energy budget.
BASE = Scenario(slots=8, antennas=4, gamma_t=1e-8,
                target_m=((250.0, 480.0), (230.0, 560.0)),
                eavesdropper_m=((420.0, 500.0), (320.0, 520.0)),
                eavesdropper_error_m=(5.0, 10.0))
STRAIGHT_J = energy.flight_energy_j(BASE, secrecy.straight_trajectory(BASE))
SC = BASE.replace(energy_budget_j=1.5 * STRAIGHT_J)


def safe_design(sc: Scenario, rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """b = sqrt(P_b) Phi_u / sqrt(M), A_s = (P_s / M) I with M (P_b + P_s) below every cap."""
    M = sc.antennas
    total = 0.9 * float(np.min(sc.gamma_e_all)) * sc.altitude_m**2 / M
    p_b, p_s = 0.5 * total, 0.5 * total
    phi_u = nodes.nodes(sc, rho).phi[0]
    b = np.sqrt(p_b / M) * phi_u
    A = np.broadcast_to(p_s / M * np.eye(M, dtype=complex), (sc.slots, M, M)).copy()
    return b, A


def design(sc: Scenario = SC, scheme: str = "proposed", bulge_m: float = 20.0) -> Result:
    s = np.linspace(0.0, 1.0, sc.slots)[:, None]
    rho = secrecy.straight_trajectory(sc) + bulge_m * np.sin(np.pi * s) * np.array([-1.0, 0.0])
    b, A = safe_design(sc, rho)
    r = finalize(sc, Result(scheme, "joint_nlp", Status.CONVERGED, rho, b, A, np.zeros(1),
                            {"solve_time_s": 0.1, "iterations": 1, "solver": "test"}),
                 spec=SCHEMES[scheme])
    assert r.verified, r.message
    return r


@pytest.fixture(scope="module")
def multi_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("multi") / "multi.h5"
    results_file.write_results(path, SC, [design(), design(scheme="no_sensing_security",
                                                      bulge_m=30.0)])
    return path


# --------------------------------------------------------------------------- results file
def test_multi_node_round_trip_and_reverify(multi_file: Path) -> None:
    want = {("proposed", "joint_nlp"): design(),
            ("no_sensing_security", "joint_nlp"): design(scheme="no_sensing_security",
                                                         bulge_m=30.0)}
    sc, got = results_file.read_results(multi_file)
    assert sc == SC and sc.n_targets == 2 and sc.n_eavesdroppers == 2
    assert sc.error_m.tolist() == [5.0, 10.0] and sc.energy_budget_j == SC.energy_budget_j
    assert set(got) == set(want)
    for key, r in want.items():
        for name in ("trajectory_m", "b", "A_s", "secrecy_rate_bps_hz"):
            assert getattr(got[key], name).tobytes() == getattr(r, name).tobytes(), name
    again = results_file.reverify(sc, got)
    for key, r in again.items():
        assert r.verified and r.status is Status.CONVERGED
        assert r.objective == pytest.approx(want[key].objective, rel=1e-12)
    with h5py.File(multi_file, "r") as f:
        assert int(f.attrs["format_version"]) == results_file.FORMAT_VERSION == 4
        assert [h5.attr_str(v) for v in f["node"][()]] == [
            "user", "target1", "target2", "eavesdropper1", "eavesdropper2"]
        assert [h5.attr_str(v) for v in f["role"][()]] == list(SC.roles)
        np.testing.assert_array_equal(f["positions_m"][()], SC.nodes_m)
        np.testing.assert_array_equal(f["eavesdropper_error_m"][()], [5.0, 10.0])
        assert f["target"][()].tolist() == [1, 2] and f["eavesdropper"][()].tolist() == [1, 2]
        assert f["leg"][()].tolist() == list(range(1, SC.slots))
        g = f["solutions/proposed/joint_nlp"]
        r = want[("proposed", "joint_nlp")]
        rep = report.slot_report(SC, r.trajectory_m, r.b, r.A_s)
        assert g["rate_eavesdroppers_bps_hz"].shape == (2, SC.slots, 1)   # the one user
        each = g["rate_eavesdroppers_bps_hz"][()][..., 0]
        np.testing.assert_array_equal(each, secrecy.eavesdropper_rates(SC, r.trajectory_m, r.b,
                                                                     r.A_s)[0])
        # the second eavesdropper is the nearer one: the worst in every slot, by its number
        assert g["worst_eavesdropper"][()][:, 0].tolist() == [2] * SC.slots
        assert rep.worst_eavesdropper.tolist() == [1] * SC.slots   # Python's index: 0-based
        np.testing.assert_array_equal(g["rate_eavesdropper_bps_hz"][()][:, 0], each[1])
        assert np.all(each[1] > each[0])
        # against the disk: the worst rate is at least the rate at the estimated position
        nd = nodes.nodes(SC, r.trajectory_m)
        at_centre = np.log2(1.0 + secrecy.sinr(nd.h[nd.eavesdroppers][1], r.beam, r.A_s))
        assert np.all(each[1] >= at_centre) and np.any(each[1] > at_centre * (1 + 1e-6))
        np.testing.assert_allclose(g["secrecy_rate_bps_hz"][()],
                                   np.maximum(g["rate_user_bps_hz"][()][:, 0] - each[1], 0.0),
                                   rtol=0, atol=1e-15)
        margins = secrecy.margins(SC, r.trajectory_m, r.b, r.A_s)
        np.testing.assert_array_equal(g["target_margin"][()], margins.target)
        np.testing.assert_array_equal(g["eavesdropper_margin"][()], margins.eavesdropper)
        assert g["target_margin"].shape == (2, SC.slots)
        assert np.all(g["target_margin"][()] >= 0) and np.all(g["eavesdropper_margin"][()] >= 0)
        e = g["energy_j"][()]
        assert e.shape == (SC.slots - 1,)
        np.testing.assert_array_equal(e, rep.energy_j)
        assert float(e.sum()) == pytest.approx(energy.flight_energy_j(SC, r.trajectory_m))
        assert float(e.sum()) <= SC.energy_budget_j
        for name in ("worst_eavesdropper", "target_margin", "energy_j", "role", "positions_m"):
            ds = g[name] if name in g else f[name]
            assert ds.attrs["units"] and ds.attrs["long_name"], name
        _assert_netcdf_attributes(f)


@pytest.mark.parametrize("engine, kwargs", ENGINES)
def test_xarray_reads_the_node_table_and_report(multi_file: Path, engine: str,
                                                kwargs: dict) -> None:
    tree = xr.open_datatree(multi_file, engine=engine, **kwargs)
    try:
        for node in tree.subtree:
            for dim in node.dims:
                assert not str(dim).startswith("phony"), (node.path, dim)
        assert tree["positions_m"].dims == ("node", "xy")
        assert tree["role"].sel(node="eavesdropper2").item() == "eavesdropper"
        g = tree["solutions/proposed/joint_nlp"]
        assert g["rate_eavesdroppers_bps_hz"].dims == ("eavesdropper", "slot", "user")
        assert g["target_margin"].dims == ("target", "slot")
        assert g["energy_j"].dims == ("leg",)
        # the worst eavesdropper's number selects its rate along the eavesdropper axis
        worst = g["worst_eavesdropper"]
        picked = g["rate_eavesdroppers_bps_hz"].sel(eavesdropper=worst)
        np.testing.assert_array_equal(picked.values, g["rate_eavesdropper_bps_hz"].values)
    finally:
        tree.close()


def test_tampered_report_or_node_table(multi_file: Path, tmp_path: Path) -> None:
    """The report is not trusted (reverify recomputes it); a node table that disagrees with
    the scenario or a report of the wrong shape is a layout error."""
    path = tmp_path / "t.h5"
    path.write_bytes(multi_file.read_bytes())
    with h5py.File(path, "r+") as f:
        f["solutions/proposed/joint_nlp/rate_eavesdropper_bps_hz"][...] = 0.0
    sc, res = results_file.read_results(path)
    again = results_file.reverify(sc, res)
    assert again[("proposed", "joint_nlp")].verified
    rep = report.slot_report(sc, res[("proposed", "joint_nlp")].trajectory_m,
                             res[("proposed", "joint_nlp")].b,
                             res[("proposed", "joint_nlp")].A_s)
    assert np.all(rep.rate_eavesdropper_bps_hz > 0)
    for damage in ("positions", "roles", "shape"):
        path.write_bytes(multi_file.read_bytes())
        with h5py.File(path, "r+") as f:
            if damage == "positions":
                f["positions_m"][0, 0] += 1.0
            elif damage == "roles":
                f["role"][1] = "eavesdropper"
            else:
                g = f["solutions/proposed/joint_nlp"]
                del g["target_margin"]
                g["target_margin"] = np.zeros((3, SC.slots))
        with pytest.raises(ResultsFileError,
                           match="positions_m|roles|target_margin"):
            results_file.read_results(path)


def test_paper_shape_has_no_budget_datasets_and_old_files_read(tmp_path: Path) -> None:
    for name in ("results_v1.h5", "results_v2.h5"):
        sc, res = results_file.read_results(DATA / name)
        assert sc.roles == h5.PAPER_ROLES and not sc.features
        assert ("proposed", "ao") in res
        assert all(r.verified for r in results_file.reverify(sc, res).values())
    for name in ("sweep_v1.h5", "sweep_v2.h5"):
        data = sweep_file.read_sweep(DATA / name)
        assert data.config.roles == h5.PAPER_ROLES
        assert data.positions_m.shape == (data.config.runs, 3, 2)
    data = sweep_file.read_sweep(DATA / "sweep_v2.h5")
    np.testing.assert_array_equal(data.positions_m, data.config.positions())
    # the same command resumes a version-2 sweep (same settings, same placements)
    sweep_file.check_same_sweep(DATA / "sweep_v2.h5", data, SweepConfig(
        antennas=(2, 3), runs=3, seed=4, schemes=("proposed", "mrt"),
        base=data.config.base), data.config.positions())
    assert data.rate_bps_hz[0, 0, 1] == 1.5 and data.status[0, 1, 1] == "failed"
    # appending to a version-2 file upgrades it: node table and report for every solution
    path = tmp_path / "v2.h5"
    path.write_bytes((DATA / "results_v2.h5").read_bytes())
    sc, res = results_file.read_results(path)
    results_file.write_results(path, sc, [res[("straight_flight", "ao")]], mode="a")
    with h5py.File(path, "r") as f:
        assert int(f.attrs["format_version"]) == 4
        assert [h5.attr_str(v) for v in f["node"][()]] == list(h5.PAPER_ROLES)
        g = f["solutions/proposed/ao"]
        assert g["worst_eavesdropper"][()][:, 0].tolist() == [1] * sc.slots
        assert "energy_j" not in g and "leg" not in f  # no budget: no energy datasets
    _, again = results_file.read_results(path)
    assert again[("proposed", "ao")].b.tobytes() == res[("proposed", "ao")].b.tobytes()


# --------------------------------------------------------------------------- sweep file
def test_sweep_config_draws_targets_and_eavesdroppers(tmp_path: Path) -> None:
    paper = SweepConfig(antennas=(4,), runs=3, seed=5)
    cfg = SweepConfig(antennas=(4,), runs=3, seed=5, targets=2, eavesdroppers=3)
    assert cfg.roles == ("user", "target", "target") + ("eavesdropper",) * 3
    pos = cfg.positions()
    assert pos.shape == (3, 6, 2)
    # the paper's user, target and eavesdropper of each run are kept, nodes are added
    np.testing.assert_array_equal(pos[:, [0, 1, 3]], paper.positions())
    sc = cfg.scenario(0, 2, pos)
    assert sc.n_targets == 2 and sc.n_eavesdroppers == 3
    np.testing.assert_array_equal(sc.nodes_m, pos[2])
    data = SweepData.empty(cfg)
    data.rate_bps_hz[:, 0, 1] = 0.5
    data.status[:, 0, 1] = "converged"
    data.solve_time_s[:, 0, 1] = 0.5  # a verified run always records its solve time
    path = sweep_file.write_sweep(tmp_path / "s.h5", data)
    back = sweep_file.read_sweep(path)
    assert back.config == cfg and back.config.targets == 2 and back.config.eavesdroppers == 3
    np.testing.assert_array_equal(back.positions_m, pos)
    with h5py.File(path, "r") as f:
        assert int(f.attrs["format_version"]) == sweep_file.SWEEP_FORMAT_VERSION
        assert [h5.attr_str(v) for v in f["sweep/role"][()]] == list(cfg.roles)
        assert [d.label for d in f["sweep/positions_m"].dims] == ["run", "node", "xy"]
        _assert_netcdf_attributes(f)
    tree = xr.open_datatree(path, engine="h5netcdf")
    try:
        g = tree["sweep"]
        assert g["node"].values.tolist() == ["user", "target1", "target2", "eavesdropper1",
                                             "eavesdropper2", "eavesdropper3"]
        assert g["positions_m"].sel(node="target2", run=2).values.tolist() == \
            pos[2, 2].tolist()
    finally:
        tree.close()
    with pytest.raises(ResultsFileError, match="eavesdroppers: file has 3, asked 2"):
        sweep_file.check_same_sweep(path, back, SweepConfig(
            antennas=(4,), runs=3, seed=5, targets=2, eavesdroppers=2), pos)


@pytest.mark.parametrize("changes, option", [
    ({"eavesdroppers": 0}, "eavesdroppers"),
    ({"targets": 65}, "targets"),
    ({"eavesdroppers": 3, "base": BASE}, "eavesdroppers"),  # 2 radii for 3 nodes
])
def test_bad_node_counts_are_refused(changes: dict, option: str) -> None:
    with pytest.raises(ScenarioError, match=option):
        SweepConfig(antennas=(4,), runs=2, **changes).validate()


def test_sweep_csv_has_every_node(tmp_path: Path) -> None:
    from nlp_isac.cli.commands import export

    cfg = SweepConfig(antennas=(4,), runs=2, seed=1, targets=1, eavesdroppers=2,
                              schemes=("proposed",))
    data = SweepData.empty(cfg)
    export.export_sweep(tmp_path, data)
    with (tmp_path / "sweep_runs.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2
    assert float(rows[1]["eavesdropper2_y_m"]) == data.positions_m[1, 3, 1]
    assert "target_x_m" in rows[0] and "eavesdropper1_x_m" in rows[0]


# --------------------------------------------------------------------------- CSV export
def test_export_of_multi_node_results(multi_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "csv"
    assert app.main(["export", "--results", str(multi_file), "--out", str(out),
                     "--quiet"]) == 0
    with (out / "design_proposed_joint_nlp.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == SC.slots
    r = design()
    rep = report.slot_report(SC, r.trajectory_m, r.b, r.A_s)
    for name in ("beampattern_target2_w", "target2_floor_w", "eavesdropper2_cap_w",
                 "sinr_eavesdropper1", "rate_eavesdropper2_bps_hz", "target1_margin",
                 "eavesdropper2_margin"):
        assert name in rows[0], name
    assert [int(x["worst_eavesdropper"]) for x in rows] == [2] * SC.slots
    np.testing.assert_allclose([float(x["rate_eavesdropper_bps_hz"]) for x in rows],
                               rep.rate_eavesdropper_bps_hz, rtol=1e-15)
    np.testing.assert_allclose([float(x["secrecy_rate_bps_hz"]) for x in rows],
                               r.secrecy_rate_bps_hz, rtol=1e-12)
    np.testing.assert_allclose([float(x["energy_j"]) for x in rows[:-1]], rep.energy_j,
                               rtol=1e-15)
    assert rows[-1]["energy_j"] == ""  # no flight after the last slot


# --------------------------------------------------------------------------- figures
def test_figures_draw_every_node_disks_and_energy(multi_file: Path, tmp_path: Path) -> None:
    from matplotlib.patches import Circle

    sc, res = results_file.read_results(multi_file)
    fig, ax = plots.plot_trajectories(sc, res, method="joint_nlp")
    offsets = np.concatenate([c.get_offsets() for c in ax.collections])
    for p in sc.nodes_m:  # every node is drawn
        assert np.any(np.all(np.isclose(offsets, p), axis=1)), p
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    assert sorted(c.get_radius() for c in circles) == [5.0, 10.0]
    np.testing.assert_allclose(sorted(tuple(c.center) for c in circles),
                               sorted(map(tuple, sc.eavesdroppers)))
    fig, axes = plots.plot_energy(sc, res, method="joint_nlp")
    r = res[("proposed", "joint_nlp")]
    np.testing.assert_allclose(axes[0].get_lines()[0].get_ydata(),
                               energy.energy_per_slot_j(sc, r.trajectory_m))
    levels = [line.get_ydata()[0] for line in axes[1].get_lines()
              if len(set(line.get_ydata())) == 1]
    assert sc.energy_budget_j in levels and energy.min_flight_energy_j(sc) in levels
    out = tmp_path / "figs"
    assert app.main(["figures", "--results", str(multi_file), "--out", str(out),
                     "--method", "joint_nlp", "--formats", "png", "--dpi", "60",
                     "--slot", "4", "--quiet"]) == 0
    assert {p.name for p in out.iterdir()} >= {"trajectories.png", "power.png", "energy.png",
                                               "beampattern_slot4.png"}
    text = plots._slot_numbers(sc, r.trajectory_m[3:4], r.b[3:4], r.A_s[3:4])
    assert "(e2, worst)" in text and "(t" in text and r"$\geq$" in text
    assert "not imposed" not in text
    assert "not imposed" in plots._slot_numbers(sc, r.trajectory_m[3:4], r.b[3:4],
                                                r.A_s[3:4], capped=False)


# --------------------------------------------------------------------------- command line
@pytest.fixture
def budget_toml(tmp_path: Path) -> Path:
    """The 8-slot paper scenario with an energy budget: the AO (trust-region SCA) does not
    honour budgets (issue 9), so it must refuse this scenario before any solve."""
    sc = Scenario(slots=8)
    budget = 1.2 * energy.flight_energy_j(sc, secrecy.straight_trajectory(sc))
    path = tmp_path / "budget.toml"
    path.write_text(sc.replace(energy_budget_j=budget).to_toml(), encoding="utf-8")
    return path


def test_a_method_lacking_a_feature_is_refused_in_one_line(budget_toml: Path, tmp_path: Path,
                                                           capsys, monkeypatch) -> None:
    """Schemes named with --schemes that the chosen methods cannot solve: exit 2 before any
    solve, in every subcommand, one line naming the field and the method that can."""
    from nlp_isac.methods import api

    def no_solve(*args, **kwargs):  # the refusal comes before any solve
        raise AssertionError("solved")

    monkeypatch.setattr(api, "solve", no_solve)
    out = tmp_path / "r.h5"
    assert app.main(["run", "--scenario", str(budget_toml), "--method", "ao", "--schemes",
                     "proposed,straight_flight", "--out", str(out)]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "--schemes" in line and "proposed" in line and "'ao'" in line
    assert "energy budget" in line and "use method ao_ipopt" in line
    assert not out.exists()
    assert app.main(["compare", "--scenario", str(budget_toml), "--methods", "ao",
                     "--schemes", "proposed", "--out", str(out)]) == 2
    assert "use method ao_ipopt" in one_error_line(capsys.readouterr().err)
    sweep_out = tmp_path / "s.h5"
    assert app.main(["sweep", "--scenario", str(budget_toml), "--method", "ao", "--antennas",
                     "4", "--runs", "1", "--schemes", "proposed", "--out", str(sweep_out)]) == 2
    assert "energy_budget_j" in one_error_line(capsys.readouterr().err)
    assert not sweep_out.exists()


def test_the_default_schemes_skip_what_a_method_cannot_solve_with_one_line_each(
        budget_toml: Path, tmp_path: Path, capsys) -> None:
    """The one rule (`api.select`): with the default schemes, run skips each scheme the
    method cannot solve with a line naming the reason and the method that can, and solves
    the rest; compare does the same per method."""
    out = tmp_path / "r.h5"
    assert app.main(["run", "--scenario", str(budget_toml), "--method", "ao", "--out",
                     str(out), "-q"]) == 0
    err = capsys.readouterr().err
    notes = [ln for ln in err.splitlines() if ln.startswith("nlp-isac: note: ao skips ")]
    skipped = {ln.split("ao skips ")[1].split(":")[0] for ln in notes}
    assert skipped == {"proposed", "no_sensing_security", "mrt"}, err
    assert all("energy budget" in ln and "solves it" in ln for ln in notes)
    _, stored = results_file.read_results(out)
    assert set(stored) == {("straight_flight", "ao")} and stored[("straight_flight", "ao")].verified
    sk = api_skip(budget_toml, "mrt", "joint_nlp")
    assert sk is not None and "does not apply" in sk.reason and "ao_ipopt" in sk.able
    assert api_skip(budget_toml, "proposed", "ao_ipopt") is None


def api_skip(toml: Path, scheme: str, method: str):
    from nlp_isac.methods import api

    return api.skip(Scenario.from_toml(toml), scheme, method)


@pytest.mark.parametrize(("lines", "field", "text"), [
    ('eavesdropper_m = [[350.0, 500.0], [330.0, 430.0]]\ngamma_e = [1e-6, 1e-6, 1e-6]\n',
     "gamma_e", "lists 3 values but eavesdropper_m has 2"),
    ('eavesdropper_m = [[350.0, 500.0], [330.0, 430.0]]\neavesdropper_error_m = [5.0, 5.0, 5.0]\n'
     'gamma_e = 1e-6\n', "eavesdropper_error_m", "eavesdropper_m has 2"),
    ('eavesdropper_m = [350.0, 500.0]\neavesdropper_error_m = -1.0\ngamma_e = 1e-6\n',
     "eavesdropper_error_m", ">= 0"),
    ('eavesdropper_m = [350.0, 500.0]\ngamma_e = 1e-6\nenergy_budget_j = 1700.0\n',
     "energy_budget_j", "least energy"),
])
def test_bad_node_input_exits_2_naming_the_field(lines: str, field: str, text: str,
                                                 tmp_path: Path, capsys, monkeypatch) -> None:
    """The issue's bad inputs through the command line (lists of mismatched length, a
    negative radius, a budget below the least energy): exit 2, one line naming the field,
    before any solve."""
    from nlp_isac.methods import api

    base = [ln for ln in paper_scenario().to_toml().splitlines()
            if not ln.startswith(("target_m", "eavesdropper_m", "gamma_t", "gamma_e"))]
    if "target_m" not in lines:
        base += ["target_m = [250.0, 480.0]", "gamma_t = 1e-06"]
    path = tmp_path / "bad.toml"
    path.write_text("\n".join(base) + "\n" + lines, encoding="utf-8")
    def no_solve(*args, **kwargs):
        raise AssertionError("solved")

    monkeypatch.setattr(api, "solve", no_solve)
    out = tmp_path / "r.h5"
    assert app.main(["run", "--scenario", str(path), "--method", "joint_nlp", "--schemes",
                     "proposed", "--out", str(out)]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert field in line and text in line
    assert not out.exists()


def test_compare_leaves_out_default_methods_that_lack_a_feature(monkeypatch, caplog) -> None:
    import dataclasses

    from nlp_isac.cli.commands import compare
    from nlp_isac.methods import api
    from nlp_isac.methods import registry as schemes

    table = api.methods()
    patched = {name: dataclasses.replace(e, features=frozenset(
        {"energy_budget"} if name in ("joint_nlp", "ao_ipopt") else ()))
        for name, e in table.items()}
    monkeypatch.setattr(schemes, "_METHODS", patched)  # what every table lookup reads
    budget = Scenario(slots=8, energy_budget_j=1e5)
    every = list(SCHEMES)
    assert compare.default_methods(budget, list(compare.DEFAULT_METHODS), every) == [
        "ao_ipopt", "joint_nlp"]
    assert "ao (no energy budget)" in caplog.text
    paper = Scenario(slots=8)
    assert compare.default_methods(paper, list(compare.DEFAULT_METHODS), every) == list(
        compare.DEFAULT_METHODS)
    none = {name: dataclasses.replace(e, features=frozenset()) for name, e in table.items()}
    monkeypatch.setattr(schemes, "_METHODS", none)
    # nobody can: keep them all, so that `plan` refuses the scenario naming the field
    assert compare.default_methods(budget, ["ao"], every) == ["ao"]


def _stand_in(sc, spec, options, warm_start, progress) -> Result:
    """A method that returns the feasible-by-construction design (for the sweep's I/O)."""
    rho = secrecy.straight_trajectory(sc)
    b, A = safe_design(sc, rho)
    return Result(spec.name, "stand_in", Status.CONVERGED, rho, b, A, np.zeros(1),
                  {"solve_time_s": 0.0, "iterations": 1, "solver": "stand_in"})


def test_sweep_with_targets_and_eavesdroppers_end_to_end(tmp_path: Path, monkeypatch,
                                                         capsys) -> None:
    """``nlp-isac sweep --targets 2 --eavesdroppers 3``: every run places 6 nodes, solves
    them, stores the node table; the figure of the sweep and the CSV read it back."""
    from nlp_isac.methods import registry
    from nlp_isac.planning import initial

    monkeypatch.setitem(registry._METHODS, "stand_in", registry.MethodEntry(
        _stand_in, lambda spec: spec.name in ("proposed", "straight_flight"), "test stand-in",
        {}, frozenset(FEATURES)))
    # the thresholds check of the initial path is the beamforming helper's (not this test's)
    monkeypatch.setattr(initial, "check_thresholds", lambda *a, **k: None)
    base = tmp_path / "base.toml"
    base.write_text(Scenario(slots=6, gamma_t=1e-8, eavesdropper_error_m=2.0).to_toml(),
                    encoding="utf-8")
    out = tmp_path / "multi_sweep.h5"
    args = ["sweep", "--scenario", str(base), "--targets", "2", "--eavesdroppers", "3",
            "--antennas", "2,4", "--runs", "2", "--seed", "3", "--method", "stand_in",
            "--schemes", "proposed,straight_flight", "--out", str(out), "--quiet"]
    assert app.main(args) == 0
    printed = capsys.readouterr().out
    assert "2 targets and 3 eavesdroppers per run" in printed
    data = sweep_file.read_sweep(out)
    cfg = data.config
    assert (cfg.targets, cfg.eavesdroppers) == (2, 3) and data.positions_m.shape == (2, 6, 2)
    assert data.counts() == {"converged": 8}
    for k in range(2):
        for r in range(2):
            sc = cfg.scenario(k, r, data.positions_m)
            assert sc.error_m.tolist() == [2.0] * 3
            rho = secrecy.straight_trajectory(sc)
            b, A = safe_design(sc, rho)
            assert data.rate_bps_hz[0, k, r] == pytest.approx(
                secrecy.average_secrecy_rate(sc, rho, b, A), rel=1e-12)
    # the same command resumes (nothing to do); other node counts are refused
    assert app.main(args) == 0
    capsys.readouterr()
    other = list(args)
    other[other.index("--eavesdroppers") + 1] = "2"
    assert app.main(other) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "eavesdroppers: file has 3, asked 2" in line and "seed" not in line
    figs = tmp_path / "figs"
    assert app.main(["figures", "--results", str(out), "--out", str(figs), "--formats",
                     "png", "--dpi", "60", "--quiet"]) == 0
    assert (figs / "secrecy_vs_antennas.png").exists()
    fig, ax = plots.plot_secrecy_vs_antennas(data)
    assert fig.legends[0].get_title().get_text().endswith(
        "CI\n2 target(s), 3 eavesdropper(s) per run")


def test_tables_say_what_the_rates_are_worst_cases_over(multi_file: Path) -> None:
    from nlp_isac.cli.commands import common
    from nlp_isac.cli.commands.run import format_table

    sc, res = results_file.read_results(multi_file)
    text = format_table(res, scenario=sc).splitlines()
    assert text[0] == ("2 targets, 2 eavesdroppers (error disks 5, 10 m): rates are the worst "
                       "case over every eavesdropper and every position of its disk; energy "
                       f"budget {sc.energy_budget_j / 1e3:.4g} kJ")
    assert "energy [kJ]" in text[1]
    r = res[("proposed", "joint_nlp")]
    row = next(line for line in text if line.startswith("proposed"))
    assert f"{energy.flight_energy_j(sc, r.trajectory_m) / 1e3:.3f}" in row
    rows = common.results_json(res.values(), scenario=sc)
    assert rows[0]["flight_energy_j"] == pytest.approx(
        energy.flight_energy_j(sc, res[(rows[0]["scheme"], "joint_nlp")].trajectory_m))
    paper = Scenario(slots=8)
    assert common.scenario_note(paper) == ""
    assert "flight_energy_j" not in common.results_json(res.values(), scenario=paper)[0]


def test_paper_scenario_keeps_the_papers_csv_columns() -> None:
    from nlp_isac.cli.commands import export

    sc = Scenario(slots=6)
    r = design(sc.replace(gamma_t=1e-8))
    header, rows = export.design_rows(sc.replace(gamma_t=1e-8), r)
    assert header == ["slot", "x_m", "y_m", "info_power_w", "sensing_power_w",
                      "total_power_w", "sinr_user", "sinr_eavesdropper", "rate_user_bps_hz",
                      "rate_eavesdropper_bps_hz", "secrecy_rate_bps_hz",
                      "beampattern_target_w", "target_floor_w", "beampattern_eavesdropper_w",
                      "eavesdropper_cap_w"]
    assert len(rows) == 6 and all(len(row) == len(header) for row in rows)


def test_reproduce_checks_read_every_node(multi_file: Path) -> None:
    from nlp_isac.cli.commands import reproduce

    sc, res = results_file.read_results(multi_file)
    checks = {c.name: c for c in reproduce.paper_checks(sc, res, "joint_nlp", slot=4)}
    arc = checks["proposed: arc toward user and targets, away from the eavesdroppers"]
    for name in ("user", "target1", "target2", "eavesdropper1", "eavesdropper2"):
        assert name in arc.detail
    low = checks["proposed: every eavesdropper in the low-gain region at slot 4"]
    assert "the most illuminated" in low.detail
    r = res[("proposed", "joint_nlp")]
    rho = r.trajectory_m
    d = np.linalg.norm(rho - sc.targets[1], axis=1).min()
    assert f"target2 {d:.1f} m" in arc.detail


@pytest.mark.parametrize("flag, value", [("--targets", "0"), ("--eavesdroppers", "100")])
def test_node_count_flags_are_bounded(flag: str, value: str, tmp_path: Path, capsys) -> None:
    out = tmp_path / "s.h5"
    assert app.main(["sweep", flag, value, "--antennas", "4", "--runs", "1", "--out",
                     str(out)]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert flag in line and "1 to 64" in line
    assert not out.exists()


def test_multi_node_instances_travel_to_workers() -> None:
    """Sweep tasks are pickled to worker processes: a multi-node scenario survives it."""
    import pickle

    from nlp_isac.study.sweep import InstanceTask

    task = InstanceTask(0, 1, SC, ("proposed",), "joint_nlp", {})
    back = pickle.loads(pickle.dumps(task))
    assert back.scenario == SC and back.scenario.features == SC.features
