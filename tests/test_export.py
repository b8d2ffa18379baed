"""`nlp-isac export` of several results files: one table over scenarios (a content tag per
scenario), every row tagged by its source, duplicates told, and netCDF with the beams."""

from __future__ import annotations

import csv
import hashlib
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from nlp_isac.cli import app
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import scheme_spec
from nlp_isac.io import results_file
from nlp_isac.methods.registry import finalize

#: two scenarios of different sizes (M = 4 and M = 3, N = 6 and 5): padding is exercised
SCENARIOS = (Scenario(slots=6, antennas=4), Scenario(slots=5, antennas=3, p_max_w=0.5))


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """One results file per scenario, schemes mrt and straight_flight (fast)."""
    d = tmp_path_factory.mktemp("export")
    out = []
    for i, sc in enumerate(SCENARIOS):
        toml = d / f"s{i}.toml"
        toml.write_text(sc.to_toml(), encoding="utf-8")
        path = d / f"r{i}.h5"
        assert app.main(["run", "--scenario", str(toml), "--out", str(path), "--schemes",
                         "mrt,straight_flight", "-q"]) == 0
        out.append(path)
    return out


def test_two_scenarios_give_one_table_with_a_scenario_column(files: list[Path],
                                                             tmp_path: Path) -> None:
    out = tmp_path / "csv"
    assert app.main(["export", "--results", *map(str, files), "--out", str(out), "-q"]) == 0
    rows = _rows(out / "designs.csv")
    # the tag is the scenario's content, computed here from its TOML on its own
    tags = [hashlib.sha256(sc.to_toml().encode()).hexdigest()[:8] for sc in SCENARIOS]
    assert tags[0] != tags[1]
    assert [(r["source"], r["scenario"], r["scheme"]) for r in rows] == [
        (str(f), t, s) for f, t in zip(files, tags, strict=True)
        for s in ("mrt", "straight_flight")]
    for f, tag, sc in zip(files, tags, SCENARIOS, strict=True):
        assert Scenario.from_toml(out / f"scenario_{tag}.toml") == sc
        _, stored = results_file.read_results(f)
        for r in (r for r in rows if r["source"] == str(f)):
            res = stored[(r["scheme"], r["method"])]
            slots = _rows(out / r["design_file"])
            assert len(slots) == sc.slots
            assert float(r["avg_secrecy_rate_bps_hz"]) == res.objective
            np.testing.assert_allclose(np.mean([float(s["secrecy_rate_bps_hz"])
                                                for s in slots]), res.objective, rtol=1e-12)
    assert not (out / "scenario.toml").exists() and not (out / "designs.nc").exists()
    conv = _rows(out / "convergence.csv")
    assert {(c["source"], c["scenario"]) for c in conv} == set(
        zip(map(str, files), tags, strict=True))


def test_one_scenario_keeps_the_plain_names(files: list[Path], tmp_path: Path) -> None:
    out = tmp_path / "one"
    assert app.main(["export", "--results", str(files[0]), "--out", str(out), "-q"]) == 0
    assert Scenario.from_toml(out / "scenario.toml") == SCENARIOS[0]
    assert {r["design_file"] for r in _rows(out / "designs.csv")} == {
        "design_mrt_ao.csv", "design_straight_flight_ao.csv"}


def test_the_same_design_twice_is_told_and_kept_and_the_same_file_twice_refused(
        files: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    copy = tmp_path / "copy.h5"
    copy.write_bytes(files[0].read_bytes())
    out = tmp_path / "dup"
    assert app.main(["export", "--results", str(files[0]), str(copy), "--out", str(out),
                     "-q"]) == 0
    err = capsys.readouterr().err
    assert err.count("is the same design as") == 2 and str(copy) in err
    rows = _rows(out / "designs.csv")
    assert len(rows) == 4 and len({r["design_file"] for r in rows}) == 4
    assert app.main(["export", "--results", str(files[0]), str(files[0]), "--out",
                     str(tmp_path / "twice"), "-q"]) == 2
    assert "given twice" in capsys.readouterr().err
    assert not (tmp_path / "twice").exists()


def test_netcdf_holds_every_design_with_its_beams(files: list[Path], tmp_path: Path) -> None:
    out = tmp_path / "nc"
    assert app.main(["export", "--results", *map(str, files), "--out", str(out), "--netcdf",
                     "-q"]) == 0
    with xr.open_dataset(out / "designs.nc", engine="h5netcdf") as ds:
        assert ds.sizes["design"] == 4 and ds.sizes["antenna"] == 4 and ds.sizes["slot"] == 6
        assert ds["b_real"].dims == ("design", "slot", "user", "antenna")
        assert ds["b_real"].attrs["units"] == "sqrt(W)" and ds.attrs["git_commit"] is not None
        assert "version_numpy" in ds.attrs
        i = 0
        for f, sc in zip(files, SCENARIOS, strict=True):
            _, stored = results_file.read_results(f)
            for key in sorted(stored):
                d = ds.isel(design=i)
                assert (str(d["source"].values), str(d["scheme"].values)) == (str(f), key[0])
                N, M = sc.slots, sc.antennas
                b = d["b_real"].values + 1j * d["b_imag"].values
                np.testing.assert_array_equal(b[:N, :, :M], stored[key].b)
                A = d["A_s_real"].values + 1j * d["A_s_imag"].values
                np.testing.assert_array_equal(A[:N, :M, :M], stored[key].A_s)
                np.testing.assert_array_equal(d["trajectory_m"].values[:N],
                                              stored[key].trajectory_m)
                assert np.isnan(b[N:]).all() and np.isnan(b[:, :, M:]).all()  # padding
                assert float(d["objective_bps_hz"]) == stored[key].objective
                i += 1


def test_another_design_of_the_same_scenario_is_told(files: list[Path], tmp_path: Path,
                                                     capsys: pytest.CaptureFixture) -> None:
    from dataclasses import replace

    sc, stored = results_file.read_results(files[0])
    r = stored[("mrt", "ao")]
    # a moved design, verified again so that its stored flag and numbers are its own
    other = finalize(sc, replace(r, trajectory_m=r.trajectory_m + np.array([0.0, 1e-3])),
                     spec=scheme_spec("mrt"))
    path = results_file.write_results(tmp_path / "other.h5", sc, [other])
    assert app.main(["export", "--results", str(files[0]), str(path), "--out",
                     str(tmp_path / "o"), "-q"]) == 0
    err = capsys.readouterr().err
    assert "mrt/ao in" in err and "a different design from the one in" in err
    assert "straight_flight" not in err          # held by one file only: nothing to tell
