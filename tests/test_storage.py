"""Tests of the HDF5 plumbing (nlp_isac.io.h5) and the results file (nlp_isac.io.results_file)."""

from __future__ import annotations

import dataclasses
import json
import os
from datetime import datetime
from pathlib import Path

import h5py
import numpy as np
import pytest

import nlp_isac
from nlp_isac.core.errors import OutputWriteError, ResultsFileError
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.io import h5, results_file
from nlp_isac.io.h5 import atomic_h5, open_h5
from nlp_isac.io.results_file import read_results, read_scenario, write_results
from nlp_isac.methods import api
from nlp_isac.methods.registry import finalize
from nlp_isac.model import secrecy

SC = Scenario(slots=6, antennas=3)


def random_result(scheme: str = "proposed", method: str = "ao", seed: int = 0,
                  sc: Scenario = SC) -> Result:
    rng = np.random.default_rng(seed)
    N, M = sc.slots, sc.antennas
    return Result(
        scheme=scheme,
        method=method,
        status=Status.CONVERGED,
        trajectory_m=rng.normal(size=(N, 2)) * 100.0,
        b=rng.normal(size=(N, M)) + 1j * rng.normal(size=(N, M)),
        A_s=rng.normal(size=(N, M, M)) + 1j * rng.normal(size=(N, M, M)),
        objective_history=rng.random(5),
        stats={"solve_time_s": np.float64(rng.random()), "iterations": np.int64(7),
               "solver": "clarabel", "timings": {"sdr_s": np.float32(0.5)},
               "per_iter": np.arange(3), "status_enum": Status.ACCEPTABLE},
        verified=True,
        message="converged after 7 iterations",
        history=[{"it": 1, "obj": np.float64(1.5)}, {"it": 2, "obj": 2.5}],
        objective=float(rng.random()),
        secrecy_rate_bps_hz=rng.random(N),
    )


def assert_results_equal(got: Result, want: Result) -> None:
    for name in ("trajectory_m", "b", "A_s", "objective_history", "secrecy_rate_bps_hz"):
        a, b = getattr(got, name), getattr(want, name)
        assert a.shape == np.shape(b), name
        # bit-equal: compare the raw bytes, not just values
        assert np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes(), name
    assert got.scheme == want.scheme and got.method == want.method
    assert got.status is Status(want.status)
    assert got.verified is bool(want.verified)
    assert got.message == want.message
    if np.isnan(want.objective):
        assert np.isnan(got.objective)
    else:
        assert got.objective == want.objective
    assert got.stats == json.loads(json.dumps(results_file._jsonable(want.stats)))
    assert got.history == json.loads(json.dumps(results_file._jsonable(want.history)))
    assert got.iterations == want.iterations
    assert got.solve_time_s == pytest.approx(want.solve_time_s, nan_ok=True)


def tmp_files(folder: Path) -> list[Path]:
    return [p for p in folder.iterdir() if p.name.endswith(".tmp")]


# --------------------------------------------------------------------------- round trip
def test_round_trip_random_arrays(tmp_path: Path) -> None:
    r = random_result()
    out = write_results(tmp_path / "res.h5", SC, [r])
    assert out == tmp_path / "res.h5"
    sc, results = read_results(out)
    assert sc == SC
    assert read_scenario(out) == SC
    assert set(results) == {("proposed", "ao")}
    assert_results_equal(results[("proposed", "ao")], r)
    assert results[("proposed", "ao")].stats["timings"] == {"sdr_s": 0.5}
    assert results[("proposed", "ao")].stats["status_enum"] == "acceptable"
    assert tmp_files(tmp_path) == []


def test_layout_matches_spec(tmp_path: Path) -> None:
    r = random_result()
    path = write_results(tmp_path / "res.h5", SC, [r])
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == "nlp_isac-results"
        assert int(f.attrs["format_version"]) == 4
        assert f.attrs["nlp_isac_version"] == nlp_isac.__version__
        created = datetime.fromisoformat(f.attrs["created_utc"])
        assert created.utcoffset() is not None and created.utcoffset().total_seconds() == 0
        assert Scenario.from_toml_text(f.attrs["scenario_toml"]) == SC
        sgrp = f["scenario"]
        assert set(sgrp.attrs) == set(SC.to_dict())  # the paper's 15 fields, no more
        for name in SC.to_dict():
            value = getattr(SC, name)
            if isinstance(value, tuple):
                assert sgrp.attrs[name].dtype == np.float64
                assert sgrp.attrs[name].shape == (2,)
                assert tuple(sgrp.attrs[name]) == value
            else:
                assert sgrp.attrs[name] == value
        g = f["solutions/proposed/ao"]
        N, M = SC.slots, SC.antennas
        assert g["trajectory_m"].shape == (N, 2) and g["trajectory_m"].dtype == np.float64
        assert g["b"].shape == (N, 1, M) and g["b"].dtype == np.complex128  # (slot, user, ..)
        assert g["A_s"].shape == (N, M, M) and g["A_s"].dtype == np.complex128
        assert g["secrecy_rate_bps_hz"].shape == (N,)
        assert g["objective_history"].shape == (5,)
        assert g["objective_history"].dtype == np.float64
        assert g.attrs["status"] == "converged"
        assert bool(g.attrs["verified"]) is True
        assert g.attrs["iterations"] == 7
        assert g.attrs["solver"] == "clarabel"
        assert g.attrs["solve_time_s"] == r.stats["solve_time_s"]
        assert g.attrs["avg_secrecy_rate_bps_hz"] == r.objective
        assert g.attrs["message"] == r.message
        assert json.loads(g.attrs["stats_json"])["iterations"] == 7
        assert json.loads(g.attrs["history_json"])[0] == {"it": 1, "obj": 1.5}
        # the node table and the per-slot report of the paper's three nodes (version 4: a
        # user axis of length 1)
        assert [h5.attr_str(v) for v in f["role"][()]] == list(h5.PAPER_ROLES)
        np.testing.assert_array_equal(f["positions_m"][()], SC.nodes_m)
        assert g["worst_eavesdropper"].shape == (N, 1) and g["target_margin"].shape == (1, N)
        assert g["rate_eavesdroppers_bps_hz"].shape == (1, N, 1)
        assert "energy_j" not in g  # no energy budget


def test_round_trip_finalized_failed_result(tmp_path: Path) -> None:
    N, M = SC.slots, SC.antennas
    raw = Result("proposed", "joint_nlp", Status.CONVERGED, secrecy.straight_trajectory(SC),
                 np.zeros((N, M), complex), np.zeros((N, M, M), complex),
                 np.array([0.0, 0.1]), stats={"solve_time_s": 0.25, "iterations": 2,
                                              "solver": "ipopt"})
    r = finalize(SC, raw, spec=SCHEMES["proposed"])
    assert r.status is Status.FAILED and not r.verified  # zero power misses the target floor
    path = write_results(tmp_path / "res.h5", SC, {("proposed", "joint_nlp"): r})
    _, results = read_results(path)
    got = results[("proposed", "joint_nlp")]
    assert_results_equal(got, r)
    assert "verification failed" in got.message
    assert got.stats["solver"] == "ipopt"


def test_result_without_stats_and_nan_objective(tmp_path: Path) -> None:
    r = Result("mrt", "fixed", Status.SOLVER_ERROR, np.zeros((6, 2)), np.zeros((6, 3), complex),
               np.zeros((6, 3, 3), complex), np.zeros(0))
    path = write_results(tmp_path / "res.h5", SC, [r])
    got = read_results(path)[1][("mrt", "fixed")]
    assert_results_equal(got, r)
    assert got.stats == {} and got.history == []
    assert np.isnan(got.solve_time_s) and got.iterations == 0


# --------------------------------------------------------------------------- append
def test_append_merges_and_replaces(tmp_path: Path) -> None:
    path = tmp_path / "res.h5"
    # random arrays are no design: stored as failed, they are kept bit-exact on appending
    r1 = dataclasses.replace(random_result("proposed", "ao", 1), verified=False,
                             status=Status.FAILED)
    r2 = random_result("proposed", "joint_nlp", 2)
    write_results(path, SC, [r1, r2])
    with h5py.File(path, "r") as f:
        created = f.attrs["created_utc"]
    r2_new = random_result("proposed", "joint_nlp", 3)
    r3 = random_result("no_sensing_security", "ao", 4)
    write_results(path, SC, [r2_new, r3], mode="a")
    sc, results = read_results(path)
    assert sc == SC
    assert set(results) == {("proposed", "ao"), ("proposed", "joint_nlp"),
                            ("no_sensing_security", "ao")}
    assert_results_equal(results[("proposed", "ao")], r1)
    assert_results_equal(results[("proposed", "joint_nlp")], r2_new)
    assert_results_equal(results[("no_sensing_security", "ao")], r3)
    assert not np.array_equal(results[("proposed", "joint_nlp")].b, r2.b)
    with h5py.File(path, "r") as f:
        assert f.attrs["created_utc"] == created
        assert f.attrs["format"] == "nlp_isac-results"
    assert tmp_files(tmp_path) == []


def test_write_mode_replaces_whole_file(tmp_path: Path) -> None:
    path = tmp_path / "res.h5"
    write_results(path, SC, [random_result("a", "x", 1), random_result("b", "y", 2)])
    write_results(path, SC, [random_result("c", "z", 3)], mode="w")
    assert set(read_results(path)[1]) == {("c", "z")}


def test_append_to_missing_file_creates_it(tmp_path: Path) -> None:
    path = tmp_path / "new.h5"
    r = random_result()
    write_results(path, SC, [r], mode="a")
    assert_results_equal(read_results(path)[1][("proposed", "ao")], r)


def test_append_with_other_scenario_errors(tmp_path: Path) -> None:
    path = tmp_path / "res.h5"
    write_results(path, SC, [random_result()])
    before = path.read_bytes()
    other = SC.replace(p_max_w=2.0, gamma_e=5e-7)
    with pytest.raises(ResultsFileError) as info:
        write_results(path, other, [random_result("proposed", "ao", 9, sc=other)], mode="a")
    msg = str(info.value)
    assert str(path) in msg and "p_max_w" in msg and "gamma_e" in msg
    assert "antennas" not in msg
    assert path.read_bytes() == before
    assert tmp_files(tmp_path) == []


def test_append_to_foreign_file_errors_and_keeps_it(tmp_path: Path) -> None:
    path = tmp_path / "foreign.h5"
    with h5py.File(path, "w") as f:
        f["data"] = np.arange(4)
    before = path.read_bytes()
    with pytest.raises(ResultsFileError, match="format"):
        write_results(path, SC, [random_result()], mode="a")
    assert path.read_bytes() == before
    assert tmp_files(tmp_path) == []


# --------------------------------------------------------------------------- atomicity
@pytest.mark.parametrize("mode", ["w", "a"])
def test_failure_mid_write_keeps_previous_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                               mode: str) -> None:
    path = tmp_path / "res.h5"
    r1 = random_result("proposed", "ao", 1)
    write_results(path, SC, [r1])
    before = path.read_bytes()

    real = results_file._write_solution
    calls = []

    def failing(sols: h5py.Group, r: Result, sc: Scenario) -> None:
        calls.append(r.method)
        real(sols, r, sc)  # the file being built now holds a partial write
        if len(calls) == 2:
            raise RuntimeError("disk on fire")

    monkeypatch.setattr(results_file, "_write_solution", failing)
    with pytest.raises(RuntimeError, match="disk on fire"):
        write_results(path, SC, [random_result("proposed", "ao", 5),
                                 random_result("proposed", "x", 6),
                                 random_result("proposed", "y", 7)], mode=mode)
    assert calls == ["ao", "x"]
    assert path.read_bytes() == before
    sc, results = read_results(path)
    assert sc == SC and set(results) == {("proposed", "ao")}
    assert_results_equal(results[("proposed", "ao")], r1)
    assert tmp_files(tmp_path) == []


def test_failure_on_first_write_leaves_no_target(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    def boom(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(results_file, "_write_header", boom)
    path = tmp_path / "res.h5"
    with pytest.raises(KeyboardInterrupt):
        write_results(path, SC, [random_result()])
    assert list(tmp_path.iterdir()) == []


def test_atomic_h5_renames_on_success_and_cleans_on_error(tmp_path: Path) -> None:
    path = tmp_path / "sweep.h5"
    with atomic_h5(path) as f:
        assert not path.exists() and list(tmp_path.iterdir()) == []   # built in memory
        f.attrs["format"] = "nlp_isac-sweep"
        f.attrs["format_version"] = 1
        f["x"] = np.arange(3)
    assert tmp_files(tmp_path) == []
    with open_h5(path, "nlp_isac-sweep") as g:
        assert list(g["x"][()]) == [0, 1, 2]
    before = path.read_bytes()
    with pytest.raises(ValueError, match="stop"), atomic_h5(path) as f:
        f["y"] = np.ones(10)
        raise ValueError("stop")
    assert path.read_bytes() == before
    assert tmp_files(tmp_path) == []


def test_atomic_h5_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(ResultsFileError, match="does not exist"), \
            atomic_h5(tmp_path / "nope" / "x.h5"):
        pass


# --------------------------------------------------------------------------- bad files
def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "missing.h5"
    for fn in (read_results, read_scenario):
        with pytest.raises(ResultsFileError) as info:
            fn(path)
        assert str(path) in str(info.value) and "no such file" in str(info.value)


def test_random_bytes_file(tmp_path: Path) -> None:
    path = tmp_path / "junk.h5"
    path.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(ResultsFileError) as info:
        read_results(path)
    assert str(path) in str(info.value) and "not an HDF5 file" in str(info.value)
    with pytest.raises(ResultsFileError, match="not an HDF5 file"):
        read_scenario(path)


def test_truncated_file(tmp_path: Path) -> None:
    path = tmp_path / "res.h5"
    write_results(path, SC, [random_result()])
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ResultsFileError) as info:
        read_results(path)
    assert str(path) in str(info.value)
    assert "corrupt" in str(info.value) or "truncated" in str(info.value)


def test_foreign_hdf5_file(tmp_path: Path) -> None:
    path = tmp_path / "foreign.h5"
    with h5py.File(path, "w") as f:
        f["measurements"] = np.arange(10.0)
    with pytest.raises(ResultsFileError) as info:
        read_results(path)
    msg = str(info.value)
    assert str(path) in msg and "nlp_isac-results" in msg and "format" in msg
    assert "measurements" in msg


def test_wrong_format_and_version(tmp_path: Path) -> None:
    path = write_results(tmp_path / "res.h5", SC, [random_result()])
    with pytest.raises(ResultsFileError, match="expected 'nlp_isac-sweep'"):
        open_h5(path, "nlp_isac-sweep")
    with h5py.File(path, "a") as f:
        f.attrs["format_version"] = 99
    with pytest.raises(ResultsFileError, match="version 99"):
        read_results(path)


@pytest.mark.parametrize("damage", ["drop_dataset", "drop_attr", "bad_status", "no_solutions",
                                    "bad_toml", "mirror_mismatch", "bad_json", "dataset_group"])
def test_unexpected_layout(tmp_path: Path, damage: str) -> None:
    path = write_results(tmp_path / "res.h5", SC, [random_result()])
    with h5py.File(path, "a") as f:
        g = f["solutions/proposed/ao"]
        if damage == "drop_dataset":
            del g["A_s"]
            expect = "A_s"
        elif damage == "drop_attr":
            del g.attrs["status"]
            expect = "status"
        elif damage == "bad_status":
            g.attrs["status"] = "great"
            expect = "great"
        elif damage == "no_solutions":
            del f["solutions"]
            expect = "solutions"
        elif damage == "bad_toml":
            f.attrs["scenario_toml"] = "slots = = 3"
            expect = "scenario"
        elif damage == "mirror_mismatch":
            f["scenario"].attrs["slots"] = 7
            expect = "slots"
        elif damage == "bad_json":
            g.attrs["stats_json"] = "{not json"
            expect = "stats_json"
        else:
            f["solutions/proposed/extra"] = np.zeros(3)
            expect = "not a group"
    with pytest.raises(ResultsFileError) as info:
        read_results(path)
    assert str(path) in str(info.value) and expect in str(info.value)


# --------------------------------------------------------------------------- bad input
def test_invalid_input_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "res.h5"
    with pytest.raises(ValueError, match="mode"):
        write_results(path, SC, [], mode="x")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="'/'"):
        write_results(path, SC, [random_result("a/b", "ao")])
    with pytest.raises(ValueError, match="two results"):
        write_results(path, SC, [random_result(), random_result()])
    with pytest.raises(ValueError, match="does not match"):
        write_results(path, SC, {("proposed", "other"): random_result()})
    with pytest.raises(ValueError, match="single Result"):
        write_results(path, SC, random_result())  # type: ignore[arg-type]
    bad = random_result()
    bad.trajectory_m = bad.trajectory_m + 1j
    with pytest.raises(ValueError, match="trajectory_m"):
        write_results(path, SC, [bad])
    assert not path.exists()
    assert tmp_files(tmp_path) == []


def test_empty_results_file(tmp_path: Path) -> None:
    path = write_results(tmp_path / "res.h5", SC, [])
    sc, results = read_results(path)
    assert sc == SC and results == {}


# --------------------------------------------------------------------------- full disk
def enospc_after(monkeypatch: pytest.MonkeyPatch, nbytes: int) -> None:
    """Make the writer's `os.write` fail with ENOSPC once ``nbytes`` have been written."""
    import errno

    left = [nbytes]

    def write(fd: int, data: memoryview) -> int:
        if left[0] <= 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        n = os.write(fd, data[: left[0]])
        left[0] -= n
        return n

    monkeypatch.setattr(h5, "_os_write", write)


@pytest.mark.parametrize("mode", ["w", "a"])
def test_full_disk_is_an_ordinary_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                        mode: str) -> None:
    path = tmp_path / "res.h5"
    write_results(path, SC, [random_result("proposed", "ao", 1)])
    before = path.read_bytes()
    enospc_after(monkeypatch, 1000)
    with pytest.raises(OutputWriteError, match="No space left on device") as info:
        write_results(path, SC, [random_result("proposed", "x", 2)], mode=mode)
    assert "errno 28" in str(info.value) and "\n" not in str(info.value)
    assert path.read_bytes() == before                      # the old file is intact
    assert tmp_files(tmp_path) == []                        # the temporary file is gone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res.h5"]


def test_a_symlink_stays_a_link(tmp_path: Path) -> None:
    real = tmp_path / "real.h5"
    link = tmp_path / "link.h5"
    write_results(real, SC, [random_result("proposed", "ao", 1)])
    link.symlink_to(real)
    write_results(link, SC, [random_result("proposed", "x", 2)], mode="a")
    assert link.is_symlink() and link.resolve() == real
    assert set(read_results(real)[1]) == {("proposed", "ao"), ("proposed", "x")}


def test_append_keeps_a_tampered_design_only_as_failed(tmp_path: Path) -> None:
    """A design stored as verified whose arrays fail the verifier (here b tripled: 9 P_max,
    objective edited to 99) is copied by an append as failed, with the verifier's reason
    and its recomputed objective, not as the stored verified 99."""
    path = tmp_path / "res.h5"
    sc = Scenario(slots=6)
    good = api.solve(sc, "mrt", "ao", options={"ao": {"max_outer": 1}})
    assert good.verified
    write_results(path, sc, [good])
    with h5py.File(path, "r+") as f:
        g = f["solutions/mrt/ao"]
        g["b"][...] = 3 * g["b"][...]
        g.attrs["avg_secrecy_rate_bps_hz"] = 99.0
    _, raw = read_results(path)
    assert raw[("mrt", "ao")].verified            # the file claims it...
    write_results(path, sc, [dataclasses.replace(good, method="joint_nlp")], mode="a")
    _, back = read_results(path)
    kept = back[("mrt", "ao")]
    assert not kept.verified and kept.status is Status.FAILED
    assert "fails the verifier on reading" in kept.message and kept.objective != 99.0


def test_reproduce_reverifies_a_stored_paper_file(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """``reproduce`` reused an existing file on its stored flags: b tripled and objective 99
    gave "[pass] every design verified: proposed 99.000". Now the stored design fails the
    verifier on reading, is solved again, and what is returned is the fresh design."""
    from nlp_isac.cli.commands import reproduce

    sc = Scenario(slots=6)
    good = api.solve(sc, "mrt", "ao", options={"ao": {"max_outer": 1}})
    path = tmp_path / "paper.h5"
    write_results(path, sc, [good])
    lines: list[str] = []
    calls: list[list[str]] = []

    def solve_again(sc_, names, method, options=None):
        calls.append(list(names))
        return {n: good for n in names}

    monkeypatch.setattr(reproduce, "solve_schemes", solve_again)
    res = reproduce.paper_results(path, sc, ("mrt",), "ao", {}, lines.append)
    assert calls == [] and res[("mrt", "ao")].verified        # untouched: reused
    with h5py.File(path, "r+") as f:
        g = f["solutions/mrt/ao"]
        g["b"][...] = 3 * g["b"][...]
        g.attrs["avg_secrecy_rate_bps_hz"] = 99.0
    res = reproduce.paper_results(path, sc, ("mrt",), "ao", {}, lines.append)
    assert calls == [["mrt"]]
    assert any("fails the verifier on reading" in line for line in lines), lines
    r = res[("mrt", "ao")]
    assert r.verified and r.objective == pytest.approx(good.objective, rel=1e-12)
    checks = reproduce.paper_checks(sc, res, "ao", 1)
    assert "99.000" not in checks[0].detail
