"""Sweeps over any numeric Scenario field, by several methods, in files that grow.

The floor of issue 25 at a small size (a 2 x 2 grid of p_max_w and gamma_e, 2 runs grown to
3, the AO on a 6-slot scenario): xarray opens the file's dimensions by name, the second call
solves only the new runs and the first runs stay bit-identical; settings that would change
the meaning of stored rows are refused naming what differs; a stored design is verified
again from the file and warm-starts a scheme added later. The full-size floor is the slow
test at the end.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import xarray as xr

from nlp_isac.cli import app
from nlp_isac.core.errors import ResultsFileError, ScenarioError
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.model.verify import verify
from nlp_isac.study import sweep, sweep_file
from nlp_isac.study.data import NOT_APPLICABLE, InstanceResult, SweepConfig

DATA = Path(__file__).parent / "data"
BASE = Scenario(slots=6)
OPTIONS = {"ao": {"max_outer": 2}}
VARY = (("p_max_w", (0.5, 1.0)), ("gamma_e", (1e-6, 2e-6)))
#: Arrays of an entry that a grown file must keep bit for bit.
KEPT = ("rates", "statuses", "solve_times", "iteration_counts", "messages")


def same(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit-identical arrays (strings compared as strings)."""
    if a.dtype == object or b.dtype == object:
        return a.shape == b.shape and a.tolist() == b.tolist()
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def fake_instance(task: sweep.InstanceTask) -> InstanceResult:
    """A deterministic stand-in for `solve_instance` (no solver, no design)."""
    n = len(task.schemes)
    sc = task.scenario
    rate = np.array([sc.p_max_w + sc.antennas + 0.1 * task.r + 0.01 * i + task.q
                     for i in range(n)])
    return InstanceResult(task.k, task.r, rate, ("converged",) * n, np.full(n, 0.5),
                          np.ones(n, dtype=np.int64), ("",) * n, 0.01, q=task.q,
                          schemes=task.schemes)


@pytest.fixture
def counted(monkeypatch: pytest.MonkeyPatch) -> list[tuple[int, int, int, tuple[str, ...]]]:
    """The real `solve_instance`, recording each task's (q, point, run, schemes)."""
    calls: list[tuple[int, int, int, tuple[str, ...]]] = []
    real = sweep.solve_instance

    def solve(task: sweep.InstanceTask) -> InstanceResult:
        calls.append((task.q, task.k, task.r, task.schemes))
        return real(task)

    monkeypatch.setattr(sweep, "solve_instance", solve)
    return calls


@pytest.fixture
def faked(monkeypatch: pytest.MonkeyPatch) -> list[tuple[int, int, int, tuple[str, ...]]]:
    calls: list[tuple[int, int, int, tuple[str, ...]]] = []

    def solve(task: sweep.InstanceTask) -> InstanceResult:
        calls.append((task.q, task.k, task.r, task.schemes))
        return fake_instance(task)

    monkeypatch.setattr(sweep, "solve_instance", solve)
    return calls


def _cli(out: Path, toml: Path, runs: int, *extra: str) -> list[str]:
    return ["sweep", "--scenario", str(toml), "--vary", "p_max_w=0.5,1",
            "--vary", "gamma_e=1e-6:2e-6:2", "--runs", str(runs), "--method", "ao",
            "--schemes", "proposed,mrt", "--options", json.dumps(OPTIONS), "--out", str(out),
            "-q", *extra]


# =========================================================================== the floor, small
def test_floor_small_grid_grows_by_runs_bit_identically(tmp_path: Path, counted: list,
                                                        capsys: pytest.CaptureFixture) -> None:
    toml = tmp_path / "tiny.toml"
    toml.write_text(BASE.to_toml(), encoding="utf-8")
    out = tmp_path / "grid.h5"
    assert app.main(_cli(out, toml, 2)) == 0
    assert sorted((k, r) for _, k, r, _ in counted) == [(k, r) for k in range(4)
                                                        for r in range(2)]
    first = sweep_file.read_sweep(out)
    cfg = first.config
    assert cfg.vary == VARY and cfg.antennas == (4,) and cfg.grid_shape == (2, 2, 1)
    assert np.isfinite(first.rates).all() and len(first.designs) == 4 * 2 * 2
    # xarray: every varied field a dimension, selected by name and value
    with xr.open_dataset(out, group="sweep", engine="h5netcdf") as ds:
        rate = ds["avg_secrecy_rate_bps_hz"]
        assert rate.dims == ("scheme", "p_max_w", "gamma_e", "antennas", "run")
        assert ds["p_max_w"].values.tolist() == [0.5, 1.0]
        assert ds["p_max_w"].attrs["units"] == "W" and ds["gamma_e"].attrs["units"] == "W/m^2"
        v = rate.sel(scheme="proposed", p_max_w=1.0, gamma_e=2e-6, antennas=4, run=1)
        p = cfg.point_keys().index((1.0, 2e-6, 4))
        assert float(v) == first.rates[0, 0, p, 1]
        assert ds["b"].dims == ("scheme", "p_max_w", "gamma_e", "antennas", "run", "slot",
                                "user", "antenna")
        np.testing.assert_array_equal(
            ds["b"].sel(scheme="mrt", p_max_w=1.0, gamma_e=2e-6, antennas=4, run=1).values,
            first.designs[(0, 1, p, 1)]["b"])
    # more power, more secrecy (paired runs, proposed)
    by = first.rates[0, 0].reshape(2, 2, 2)
    assert np.all(by[1] >= by[0] - 1e-9)
    # the same command with --runs 3: only run 2 is solved, the first runs are kept exactly
    counted.clear()
    before = {k: {n: a.tobytes() for n, a in d.items()} for k, d in first.designs.items()}
    assert app.main(_cli(out, toml, 3)) == 0
    assert sorted((k, r) for _, k, r, _ in counted) == [(k, 2) for k in range(4)]
    grown = sweep_file.read_sweep(out)
    assert grown.config.runs == 3
    for name in KEPT:
        assert same(getattr(first, name), getattr(grown, name)[..., :2]), name
    assert first.instance_times.tobytes() == grown.instance_times[..., :2].tobytes()
    for k, arrays in before.items():
        assert {n: a.tobytes() for n, a in grown.designs[k].items()} == arrays
    assert np.isfinite(grown.rates[..., 2]).all()
    assert grown.created_utc == first.created_utc
    # a third call asks nothing new: nothing runs, the file is untouched
    counted.clear()
    data = out.read_bytes()
    assert app.main(_cli(out, toml, 3)) == 0
    assert counted == [] and out.read_bytes() == data
    capsys.readouterr()


def test_a_stored_design_is_verified_again_from_the_file(tmp_path: Path) -> None:
    cfg = SweepConfig(antennas=(3,), runs=1, seed=2, base=BASE, options=OPTIONS,
                      schemes=("proposed",), vary=(("altitude_m", (150.0, 200.0)),))
    out = tmp_path / "d.h5"
    data = sweep.run_sweep(cfg, out)
    back = sweep_file.read_sweep(out)
    for p in range(2):
        res = back.result(0, 0, p, 0)
        assert res is not None and res.trajectory_m.shape == (6, 2)
        assert res.b.shape == (6, 1, 3) and res.A_s.shape == (6, 3, 3)  # b (N, K, M)
        sc = back.config.scenario(p, 0)
        assert sc.altitude_m == (150.0, 200.0)[p] and sc.antennas == 3
        v = verify(sc, res.trajectory_m, res.b, res.A_s,
                   caps=SCHEMES["proposed"].sensing_security)
        assert v.ok and v.objective == data.rates[0, 0, p, 0]
    # a design that no longer verifies (written with a consistent digest) is refused
    bad = sweep_file.read_sweep(out)
    d = bad.designs[(0, 0, 1, 0)]
    d["trajectory_m"] = d["trajectory_m"] + 40.0  # the end points move
    sweep_file.write_sweep(tmp_path / "bad.h5", bad)
    with pytest.raises(ResultsFileError, match="altitude_m=200.0, antennas=3, run 0 fails "
                       "the verifier"):
        sweep_file.read_sweep(tmp_path / "bad.h5")
    # an edited design breaks its row's digest
    shutil.copy(out, tmp_path / "edited.h5")
    with h5py.File(tmp_path / "edited.h5", "r+") as f:
        b = f["sweep/b"][()]
        b[0, 0, 0, 0, 0, 0] *= 1.001
        f["sweep/b"][...] = b
    with pytest.raises(ResultsFileError, match="does not match its digest"):
        sweep_file.read_sweep(tmp_path / "edited.h5")


def test_a_scheme_added_later_starts_from_the_stored_design(tmp_path: Path,
                                                            counted: list) -> None:
    cfg = SweepConfig(antennas=(3,), runs=2, seed=5, base=BASE, options=OPTIONS,
                      schemes=("proposed",), vary=(("p_max_w", (1.0,)),))
    out = tmp_path / "s.h5"
    first = sweep.run_sweep(cfg, out)
    counted.clear()
    more = SweepConfig(**{**cfg.__dict__, "schemes": ("proposed", "no_sensing_security")})
    grown = sweep.run_sweep(more, out)
    assert counted == [(0, 0, r, ("no_sensing_security",)) for r in range(2)]
    assert grown.rates[0, 0].tobytes() == first.rates[0, 0].tobytes()
    # the relaxation started from the stored proposed design: never below it
    assert np.all(grown.rates[0, 1] >= grown.rates[0, 0] - 1e-9)


def test_continuation_starts_each_point_from_its_neighbours_design(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[tuple[int, dict[str, bytes]]] = []
    real = sweep.solve_instance

    def spy(task: sweep.InstanceTask) -> InstanceResult:
        seen.append((task.k, {n: r.trajectory_m.tobytes() + r.b.tobytes()
                              for n, r in task.neighbour.items()}))
        return real(task)

    monkeypatch.setattr(sweep, "solve_instance", spy)
    solves: list[float] = []   # p_max_w of every solve_schemes call
    real_schemes = sweep.api.solve_schemes

    def count(sc, *args, **kwargs):  # type: ignore[no-untyped-def]
        solves.append(sc.p_max_w)
        return real_schemes(sc, *args, **kwargs)

    monkeypatch.setattr(sweep.api, "solve_schemes", count)
    cfg = SweepConfig(antennas=(3,), runs=1, seed=2, base=BASE, options=OPTIONS,
                      schemes=("proposed", "no_sensing_security"),
                      vary=(("p_max_w", (0.5, 1.0)), ("gamma_e", (1e-6,))),
                      continuation="p_max_w")
    assert [cfg.predecessor(p) for p in range(2)] == [None, 0]
    data = sweep.run_sweep(cfg, tmp_path / "c.h5")
    assert [k for k, _ in seen] == [0, 1] and seen[0][1] == {}
    for s, name in enumerate(cfg.schemes):  # each scheme from its own design at p_max_w 0.5
        d = data.designs[(0, s, 0, 0)]
        assert seen[1][1][name] == d["trajectory_m"].tobytes() + d["b"].tobytes()
    assert np.isfinite(data.rates).all()
    assert sweep_file.read_sweep(tmp_path / "c.h5").config.continuation == "p_max_w"
    # the better of the cold and the continued solve: never below the cold sweep
    cold = sweep.run_sweep(SweepConfig(**{**cfg.__dict__, "continuation": None}),
                           tmp_path / "cold.h5")
    assert np.all(data.rates >= cold.rates) and data.rates[:, :, 0].tobytes() == \
        cold.rates[:, :, 0].tobytes()  # the first point has no neighbour: cold alone
    # the second point solved twice (cold, then from its neighbour), the first once; then
    # the cold sweep once per point (counted, not timed: times depend on the machine's load)
    assert solves == [0.5, 1.0, 1.0, 0.5, 1.0]
    # without continuation the same file is another sweep
    with pytest.raises(ResultsFileError, match="continuation: file has 'p_max_w', asked None"):
        sweep.run_sweep(SweepConfig(**{**cfg.__dict__, "continuation": None}),
                        tmp_path / "c.h5")


@pytest.mark.parametrize("changes, word", [
    ({"continuation": "gamma_e"}, "'gamma_e' is not a varied field"),
    ({"continuation": "slots", "vary": (("slots", (6, 8)),)}, "changes the design's shape"),
    ({"continuation": "p_max_w", "zipped": True,
      "vary": (("p_max_w", (0.5, 1.0)), ("altitude_m", (150, 200)))}, "not zipped"),
])
def test_bad_continuation_is_refused(changes: dict, word: str) -> None:
    cfg = SweepConfig(**{**dict(antennas=(2,), runs=1, base=BASE,
                                vary=(("p_max_w", (0.5, 1.0)),)), **changes})
    with pytest.raises(ScenarioError, match=word):
        cfg.validate()


# =========================================================================== growth and refusal
def test_methods_values_and_schemes_grow_and_only_the_missing_run(tmp_path: Path,
                                                                  faked: list) -> None:
    cfg = SweepConfig(antennas=(2,), runs=2, seed=1, base=BASE, schemes=("proposed", "mrt"),
                      vary=(("p_max_w", (0.5, 1.0)),))
    out = tmp_path / "g.h5"
    first = sweep.run_sweep(cfg, out)
    assert len(faked) == 4
    faked.clear()
    more = SweepConfig(antennas=(2,), runs=2, seed=1, base=BASE, schemes=("proposed", "mrt"),
                       vary=(("p_max_w", (2.0, 0.5)),), methods=("ao", "joint_nlp"))
    data = sweep.run_sweep(more, out)
    c = data.config
    assert c.methods == ("ao", "joint_nlp") and c.vary == (("p_max_w", (0.5, 1.0, 2.0)),)
    # ao at the new value, joint_nlp everywhere (proposed only: it does not take mrt)
    assert sorted(faked) == sorted([(0, 2, r, ("proposed", "mrt")) for r in range(2)]
                                   + [(1, p, r, ("proposed",)) for p in range(3)
                                      for r in range(2)])
    assert set(data.statuses[1, 1].ravel()) == {NOT_APPLICABLE}
    assert "does not apply to 'mrt'" in data.messages[1, 1, 0, 0]
    assert data.rates[0, :, :2].tobytes() == first.rates[0].tobytes()
    with xr.open_dataset(out, group="sweep", engine="h5netcdf") as ds:
        rate = ds["avg_secrecy_rate_bps_hz"]
        assert rate.dims == ("method", "scheme", "p_max_w", "antennas", "run")
        # `method` clashes with sel's own argument: select it with a dict
        sel = rate.sel({"method": "joint_nlp"}).sel(scheme="proposed", p_max_w=2.0)
        np.testing.assert_array_equal(sel.values[0], data.rates[1, 0, 2])
    with pytest.raises(ResultsFileError, match="read its"):
        data.rate_bps_hz  # noqa: B018 - the (S, K, R) view needs one method, no varied field
    one = data.for_method("joint_nlp")
    assert one.config.methods == ("joint_nlp",) and one.rates.shape == (1, 2, 3, 2)


@pytest.mark.parametrize("changes, word", [
    ({"seed": 2}, "seed: file has 1, asked 2"),
    ({"base": Scenario(slots=7)}, "base scenario: slots"),
    ({"options": {"ao": {"max_outer": 3}}}, "options: file has"),
    ({"vary": (("gamma_e", (1e-6,)),)}, "varied fields: file has p_max_w, asked gamma_e"),
    ({"vary": (("p_max_w", (0.5, 1.0)), ("gamma_e", (1e-6, 2e-6))), "zipped": True},
     "zipped: file has False, asked True"),
    ({"eavesdroppers": 2}, "eavesdroppers: file has 1, asked 2"),
])
def test_growth_that_changes_stored_rows_is_refused(tmp_path: Path, faked: list,
                                                    changes: dict, word: str) -> None:
    cfg = SweepConfig(antennas=(2,), runs=2, seed=1, base=BASE, schemes=("proposed",),
                      vary=(("p_max_w", (0.5, 1.0)),), options=OPTIONS)
    out = tmp_path / "r.h5"
    sweep.run_sweep(cfg, out)
    before = out.read_bytes()
    faked.clear()
    asked = SweepConfig(**{**cfg.__dict__, **changes})
    with pytest.raises(ResultsFileError, match="different sweep") as exc:
        sweep.run_sweep(asked, out)
    assert word in str(exc.value) and "meaning of its stored rows" in str(exc.value)
    assert faked == [] and out.read_bytes() == before


def test_zipped_fields_share_one_point_axis(tmp_path: Path, faked: list) -> None:
    cfg = SweepConfig(antennas=(2, 3), runs=1, seed=1, base=BASE, schemes=("proposed",),
                      vary=(("p_max_w", (0.5, 1.0, 2.0)), ("altitude_m", (150, 180, 200))),
                      zipped=True)
    out = tmp_path / "z.h5"
    data = sweep.run_sweep(cfg, out)
    assert cfg.grid_shape == (3, 2) and data.rates.shape == (1, 1, 6, 1)
    assert cfg.point(3) == {"p_max_w": 1.0, "altitude_m": 180.0, "antennas": 3}
    with xr.open_dataset(out, group="sweep", engine="h5netcdf") as ds:
        rate = ds["avg_secrecy_rate_bps_hz"]
        assert rate.dims == ("scheme", "point", "antennas", "run")
        assert rate.coords["p_max_w"].dims == ("point",)
        assert rate.coords["altitude_m"].values.tolist() == [150.0, 180.0, 200.0]
        picked = rate.where(rate.p_max_w == 2.0, drop=True).sel(antennas=3)
        assert float(picked.squeeze()) == data.rates[0, 0, 5, 0]
    # a zipped sweep grows by points
    more = SweepConfig(**{**cfg.__dict__, "vary": (("p_max_w", (4.0,)), ("altitude_m", (120,)))})
    faked.clear()
    grown = sweep.run_sweep(more, out)
    assert grown.config.grid_shape == (4, 2) and len(faked) == 2
    assert sweep_file.read_sweep(out).config == grown.config


def test_files_written_by_earlier_versions_read_and_grow(tmp_path: Path, faked: list) -> None:
    # version 3: a study of the docs, written by the code before varied fields
    v3 = Path(__file__).resolve().parents[1] / "data" / "sweep_paper_seed1.h5"
    with h5py.File(v3, "r") as f:
        assert int(f.attrs["format_version"]) == 3
    paper = sweep_file.read_sweep(v3)  # values and every row digest checked
    assert paper.rate_bps_hz.shape == (4, 8, 100) and not paper.designs
    for name in ("sweep_v1.h5", "sweep_v2.h5"):
        old = sweep_file.read_sweep(DATA / name)
        assert old.config.methods == (old.config.method,) and not old.config.vary
        assert old.rates.shape == (1,) + old.rate_bps_hz.shape
    path = tmp_path / "v2.h5"
    shutil.copy(DATA / "sweep_v2.h5", path)
    old = sweep_file.read_sweep(path)
    asked = SweepConfig(**{**old.config.__dict__, "runs": old.config.runs + 1})
    grown = sweep.run_sweep(asked, path)
    R = old.config.runs
    pending = sorted((q, k, r, old.pending_schemes(q, k, r)) for q, k, r in old.pending())
    assert pending  # the fixture holds an unfinished run: resumed with the new run
    assert sorted(faked) == sorted(pending + [(0, k, R, old.config.schemes)
                                              for k in range(len(old.config.antennas))])
    kept = ~np.isin(old.statuses, ["not_run", "error"])
    for name in KEPT:
        assert same(getattr(grown, name)[..., :R][kept], getattr(old, name)[kept]), name
    with h5py.File(path, "r") as f:
        assert int(f.attrs["format_version"]) == sweep_file.SWEEP_FORMAT_VERSION == 4
        assert [d.label for d in f["sweep/status"].dims] == ["scheme", "antennas", "run"]


# =========================================================================== bad input
@pytest.mark.parametrize("extra, words", [
    (["--vary", "p_max=1,2"], ["--vary", "'p_max' is not a numeric Scenario field",
                               "p_max_w", "eavesdropper_error_m"]),
    (["--vary", "antennas=2,3"], ["--vary", "use --antennas"]),
    (["--vary", "p_max_w=-1,1"], ["p_max_w"]),
    (["--vary", "p_max_w=1,x"], ["--vary", "p_max_w: cannot read"]),
    (["--vary", "p_max_w"], ["--vary", "FIELD=v1,v2"]),
    (["--vary", "slots=6:9:3"], ["--vary", "slots takes integers"]),
    (["--vary", "p_max_w=1,2", "--vary", "gamma_e=1e-6", "--zip"], ["--vary",
                                                                    "differ in length"]),
    (["--vary", "p_max_w=1,1"], ["--vary", "repeats a value"]),
    (["--vary", "p_max_w=1", "--vary", "p_max_w=2"], ["--vary", "repeats the field"]),
    (["--vary", "eavesdropper_error_m=1,2", "--method", "ao"],
     ["no method of ['ao'] solves 'proposed'", "uncertainty"]),
])
def test_bad_vary_is_one_line_exit_2_before_any_solve(
        extra: list[str], words: list[str], tmp_path: Path, faked: list,
        capsys: pytest.CaptureFixture) -> None:
    code = app.main(["sweep", "--runs", "1", "--out", str(tmp_path / "x.h5"),
                     "--schemes", "proposed", "--no-progress", *extra])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, err
    assert faked == [] and not (tmp_path / "x.h5").exists()


def test_vary_values_parse_and_convert() -> None:
    from nlp_isac.cli.commands.sweep import parse_vary

    assert parse_vary(["eavesdropper_error_m=0:10:6"]) == (
        ("eavesdropper_error_m", (0.0, 2.0, 4.0, 6.0, 8.0, 10.0)),)
    assert parse_vary(["slots=6,8", "p_max_w=1"]) == (("slots", (6, 8)), ("p_max_w", (1.0,)))
    cfg = SweepConfig(antennas=(2,), runs=1, vary=(("slots", (6.0, 8)),))
    assert cfg.vary == (("slots", (6, 8)),) and isinstance(cfg.point(1)["slots"], int)
    with pytest.raises(ScenarioError, match="vary one of"):
        SweepConfig(vary=(("start_m", (1.0,)),))


# =========================================================================== the full floor
@pytest.mark.slow
def test_floor_full_size(tmp_path: Path) -> None:
    """The issue's floor as given: 12 points x 2 methods x 5 runs of the paper's scenario,
    then 5 more runs (long: the joint NLP over error disks starts from `ao_ipopt`)."""
    out = tmp_path / "floor.h5"
    args = ["sweep", "--vary", "p_max_w=0.25,0.5,1,2", "--vary", "eavesdropper_error_m=0,2,5",
            "--methods", "ao,joint_nlp_from_ao", "--out", str(out), "-q"]
    assert app.main([*args, "--runs", "5"]) == 0
    first = sweep_file.read_sweep(out)
    assert app.main([*args, "--runs", "10"]) == 0
    grown = sweep_file.read_sweep(out)
    for name in KEPT:
        assert same(getattr(grown, name)[..., :5], getattr(first, name)), name
    with xr.open_dataset(out, group="sweep", engine="h5netcdf") as ds:
        assert ds["avg_secrecy_rate_bps_hz"].dims == (
            "method", "scheme", "p_max_w", "eavesdropper_error_m", "antennas", "run")
        assert ds.sizes["run"] == 10
