"""Self-describing files: xarray reads results and sweep files with named dimensions and units
(h5netcdf and netCDF4 engines), and version-1 files stay readable.

``tests/data/results_v1.h5`` and ``tests/data/sweep_v1.h5`` were written by the version-1
writer (the code before the format bump): a 6-slot scenario solved by the AO (proposed,
straight_flight), and a 2-scheme, 2-M, 3-run sweep with hand-set numbers.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import xarray as xr

from nlp_isac.core.result import Status
from nlp_isac.io import provenance, results_file
from nlp_isac.study import sweep_file
from nlp_isac.study.data import SweepConfig, SweepData

DATA = Path(__file__).parent / "data"
RESULTS_V1 = DATA / "results_v1.h5"
SWEEP_V1 = DATA / "sweep_v1.h5"
ENGINES = [("h5netcdf", {}), ("netcdf4", {"auto_complex": True})]

SOLUTION_DIMS = {"trajectory_m": ("slot", "xy"), "b": ("slot", "user", "antenna"),
                 "A_s": ("slot", "antenna", "antenna_col"), "secrecy_rate_bps_hz": ("slot",),
                 "objective_history": ("iteration",)}
#: The per-slot report of version 4 (recomputed from the arrays, not read back as a Result).
REPORT_DIMS = {"rate_user_bps_hz": ("slot", "user"), "rate_eavesdropper_bps_hz": ("slot", "user"),
               "worst_eavesdropper": ("slot", "user"),
               "secrecy_rate_user_bps_hz": ("slot", "user"),
               "rate_eavesdroppers_bps_hz": ("eavesdropper", "slot", "user"),
               "target_margin": ("target", "slot"),
               "eavesdropper_margin": ("eavesdropper", "slot")}
SWEEP_DIMS = {"positions_m": ("run", "node", "xy"), "role": ("node",),
              "avg_secrecy_rate_bps_hz": ("scheme", "antennas", "run"),
              "status": ("scheme", "antennas", "run"),
              "solve_time_s": ("scheme", "antennas", "run"),
              "iterations": ("scheme", "antennas", "run"),
              "message": ("scheme", "antennas", "run"),
              "instance_time_s": ("antennas", "run")}


def test_version_1_files_are_read() -> None:
    with h5py.File(RESULTS_V1, "r") as f:
        assert int(f.attrs["format_version"]) == 1
        assert f["solutions/proposed/ao"].attrs["verified"].dtype == np.bool_
    sc, res = results_file.read_results(RESULTS_V1)
    assert sc.slots == 6 and set(res) == {("proposed", "ao"), ("straight_flight", "ao")}
    prop = res[("proposed", "ao")]
    assert prop.verified and prop.status is Status.ITERATION_LIMIT
    assert prop.b.shape == (6, 1, 4) and prop.b.dtype == np.complex128  # (slot, user, antenna)
    assert abs(prop.objective - 2.593809950289652) < 1e-12
    data = sweep_file.read_sweep(SWEEP_V1)
    assert data.config.schemes == ("proposed", "mrt") and data.config.antennas == (2, 3)
    assert data.config.region_m == ((200.0, 400.0), (400.0, 600.0))
    assert data.rate_bps_hz[0, 1, 2] == 1.25 and np.isnan(data.rate_bps_hz[1, 0, 2])
    assert data.status[1, 0, 2] == "infeasible_input"


@pytest.fixture(scope="module")
def v2_files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The v1 fixtures rewritten by this version, plus a 4-scheme 4-run sweep (S = R)."""
    folder = tmp_path_factory.mktemp("v2")
    sc, res = results_file.read_results(RESULTS_V1)
    results = folder / "results.h5"
    results_file.write_results(results, sc, res)
    cfg = SweepConfig(antennas=(2, 3, 5), runs=4, seed=2, base=sc)
    d = SweepData.empty(cfg)
    d.rate_bps_hz[:] = np.arange(48, dtype=float).reshape(4, 3, 4) / 7
    d.status[:] = "converged"
    d.solve_time_s[:] = 0.25  # a verified run always records its solve time
    d.message[0, 0, 0] = "a message"
    d.iterations[:] = 3
    sweep = folder / "sweep.h5"
    sweep_file.write_sweep(sweep, d)
    return results, sweep


def test_current_layout(v2_files: tuple[Path, Path]) -> None:
    results, sweep = v2_files
    with h5py.File(results, "r") as f:
        assert int(f.attrs["format_version"]) == results_file.FORMAT_VERSION == 4
        g = f["solutions/proposed/ao"]
        for name, dims in {**SOLUTION_DIMS, **REPORT_DIMS}.items():
            ds = g[name]
            assert [d.label for d in ds.dims] == list(dims)
            assert all(len(d) == 1 for d in ds.dims)  # a scale attached to every axis
            assert ds.attrs["units"] and ds.attrs["long_name"]
        assert g["b"].attrs["units"] == "W^0.5" and g["A_s"].attrs["units"] == "W"
        assert g.attrs["verified"].dtype == np.int8
        _assert_netcdf_attributes(f)
    with h5py.File(sweep, "r") as f:
        _assert_netcdf_attributes(f)
        assert int(f.attrs["format_version"]) == sweep_file.SWEEP_FORMAT_VERSION == 4
        g = f["sweep"]
        assert g.attrs["region_m"].shape == (4,)
        for name, dims in SWEEP_DIMS.items():
            assert [d.label for d in g[name].dims] == list(dims)
            assert g[name].attrs["units"] and g[name].attrs["long_name"]


def _assert_netcdf_attributes(f: h5py.File) -> None:
    """Every attribute of every group and dataset is one netCDF reads: a scalar or 1-D
    array, no boolean (netCDF4 failed on the 2-D region_m and dropped the boolean
    verified)."""
    objects = [f]
    f.visititems(lambda name, obj: objects.append(obj))
    for obj in objects:
        for name, value in obj.attrs.items():
            if name in ("DIMENSION_LIST", "REFERENCE_LIST", "CLASS", "NAME"):
                continue  # HDF5's own dimension-scale bookkeeping, which netCDF reads
            assert np.ndim(value) <= 1, (obj.name, name)
            assert np.asarray(value).dtype != np.bool_, (obj.name, name)


@pytest.mark.parametrize("engine, kwargs", ENGINES)
def test_xarray_reads_a_results_file(v2_files: tuple[Path, Path], engine: str, kwargs: dict
                                     ) -> None:
    results, _ = v2_files
    sc, res = results_file.read_results(results)
    tree = xr.open_datatree(results, engine=engine, **kwargs)
    try:
        for node in tree.subtree:
            for dim in node.dims:
                assert not str(dim).startswith("phony"), (node.path, dim)
        for (scheme, method), r in res.items():
            node = tree[f"solutions/{scheme}/{method}"]
            for name, dims in SOLUTION_DIMS.items():
                var = node[name]
                assert var.dims == dims, (name, var.dims)
                assert var.attrs["units"] and var.attrs["long_name"], name
                np.testing.assert_array_equal(var.values, getattr(r, name))
            assert var.values.dtype == np.float64
            assert node["b"].values.dtype == np.complex128
            for name, dims in REPORT_DIMS.items():
                assert node[name].dims == dims, name
            assert int(node.attrs["verified"]) == int(r.verified)
            assert node.attrs["status"] == str(r.status)
        assert tree["slot"].values.tolist() == list(range(1, sc.slots + 1))
        assert tree["xy"].values.tolist() == ["x", "y"]
        assert tree["slot"].attrs["units"] == "1"
        assert tree.attrs["format"] == "nlp_isac-results"
        # the provenance root attributes (issue 21) are plain netCDF attributes too
        assert tree.attrs["version_numpy"] == provenance.versions()["numpy"]
        assert json.loads(tree.attrs["versions_json"]) == provenance.versions()
        assert int(tree.attrs["git_dirty"]) in (-1, 0, 1)
    finally:
        tree.close()


@pytest.mark.parametrize("engine, kwargs", ENGINES)
def test_xarray_reads_a_sweep_file(v2_files: tuple[Path, Path], engine: str, kwargs: dict
                                   ) -> None:
    _, sweep = v2_files
    data = sweep_file.read_sweep(sweep)
    tree = xr.open_datatree(sweep, engine=engine, **kwargs)
    try:
        g = tree["sweep"]
        assert dict(g.sizes) == {"scheme": 4, "antennas": 3, "run": 4, "node": 3, "xy": 2}
        for name, dims in SWEEP_DIMS.items():
            assert g[name].dims == dims and g[name].attrs["units"], name
        np.testing.assert_array_equal(g["avg_secrecy_rate_bps_hz"].values, data.rate_bps_hz)
        np.testing.assert_array_equal(g["positions_m"].values, data.positions_m)
        assert g["status"].values.tolist() == data.status.tolist()
        assert g["message"].values[0, 0, 0] == "a message"
        assert g["scheme"].values.tolist() == list(data.schemes)
        assert g["antennas"].values.tolist() == [2, 3, 5]
        assert g["node"].values.tolist() == ["user", "target", "eavesdropper"]
        # selecting by label: the rate of proposed at M = 5, run 3
        v = g["avg_secrecy_rate_bps_hz"].sel(scheme="proposed", antennas=5, run=3)
        assert float(v) == data.rate_bps_hz[0, 2, 3]
        np.testing.assert_array_equal(np.asarray(g.attrs["region_m"]),
                                      [200.0, 400.0, 400.0, 600.0])
    finally:
        tree.close()


def test_appending_to_a_version_1_file_upgrades_it(tmp_path: Path) -> None:
    path = tmp_path / "old.h5"
    shutil.copy(RESULTS_V1, path)
    sc, res = results_file.read_results(path)
    new = res[("straight_flight", "ao")]
    results_file.write_results(path, sc, [new], mode="a")
    with h5py.File(path, "r") as f:
        assert int(f.attrs["format_version"]) == results_file.FORMAT_VERSION
        kept = f["solutions/proposed/ao/b"]
        assert [d.label for d in kept.dims] == ["slot", "user", "antenna"]
    _, again = results_file.read_results(path)
    np.testing.assert_array_equal(again[("proposed", "ao")].b, res[("proposed", "ao")].b)
    tree = xr.open_datatree(path, engine="h5netcdf")
    assert tree["solutions/proposed/ao/A_s"].dims == ("slot", "antenna", "antenna_col")
    tree.close()
