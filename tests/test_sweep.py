"""Tests of the Monte Carlo sweep (nlp_isac.study.sweep) and its commands (sweep, reproduce).

Real solves use a tiny study (6 slots, M = 2 and 3, 2 runs, at most 2 outer AO iterations, a
few seconds); the driver's bookkeeping is also tested with a fake instance solver.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import fake_sweeps
import h5py
import numpy as np
import pytest

from nlp_isac.cli import app
from nlp_isac.cli.commands import common
from nlp_isac.cli.commands.sweep import FLAGS
from nlp_isac.core.errors import ResultsFileError, ScenarioError
from nlp_isac.core.scenario import Scenario, random_positions
from nlp_isac.core.schemes import SCHEMES, default_schemes
from nlp_isac.io import lock, results_file
from nlp_isac.study import analysis, executors, sweep, sweep_file
from nlp_isac.study.data import (
    ERROR,
    INFEASIBLE_INPUT,
    NOT_RUN,
    PAPER_ANTENNAS,
    InstanceResult,
    SweepConfig,
    SweepData,
)

BASE = Scenario(slots=6)
OPTIONS = {"ao": {"max_outer": 2}}
TINY = SweepConfig(antennas=(2, 3), runs=2, seed=3, base=BASE, options=OPTIONS)


def cli_args(out: Path, toml: Path, *extra: str) -> list[str]:
    return ["sweep", "--antennas", "2,3", "--runs", "2", "--seed", "3", "--out", str(out),
            "--scenario", str(toml), "--options", json.dumps(OPTIONS), "-q",
            *extra]


@pytest.fixture(scope="module")
def base_toml(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("scenario") / "tiny.toml"
    path.write_text(BASE.to_toml(), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> SweepData:
    """The tiny sweep, uninterrupted and in-process."""
    out = tmp_path_factory.mktemp("ref") / "ref.h5"
    sweep.run_sweep(TINY, out)
    return sweep_file.read_sweep(out)


#: Relative agreement of two solves of one instance in processes with different histories
#: (in-process, pool and Dask workers, before and after a resume). The solvers are called with
#: ``warm_start=False``, so a solve does not depend on what the process solved before and the
#: numbers agree to round-off (with cvxpy's default warm start they differed by up to 1e-2).
SOLVE_RTOL = 1e-9


def assert_same_numbers(a: SweepData, b: SweepData) -> None:
    np.testing.assert_allclose(a.rate_bps_hz, b.rate_bps_hz, rtol=SOLVE_RTOL, atol=1e-9)
    assert a.finished().all() and b.finished().all()
    assert set(a.status.ravel()) <= {"converged", "acceptable", "iteration_limit"}
    np.testing.assert_array_equal(a.positions_m, b.positions_m)
    assert a.config == b.config


def fake_instance(task: sweep.InstanceTask) -> InstanceResult:
    """A deterministic stand-in for `solve_instance` (no solver)."""
    n = len(task.schemes)
    return fake_sweeps.converged(task, np.array([task.scenario.antennas + 0.1 * task.r
                                                 + 0.01 * i for i in range(n)]))


# =========================================================================== configuration
def test_positions_are_uniform_paired_and_prefix_stable() -> None:
    p5 = random_positions(7, 5)
    assert p5.shape == (5, 3, 2)
    np.testing.assert_array_equal(random_positions(7, 2), p5[:2])
    assert not np.array_equal(random_positions(8, 2), p5[:2])
    big = random_positions(0, 400)
    assert big[..., 0].min() >= 200 and big[..., 0].max() <= 400
    assert big[..., 1].min() >= 400 and big[..., 1].max() <= 600
    # roughly uniform: means near the centre of the region
    assert abs(big[..., 0].mean() - 300) < 10 and abs(big[..., 1].mean() - 500) < 10
    # every M of a run uses the same nodes
    s2, s3 = TINY.scenario(0, 1), TINY.scenario(1, 1)
    assert (s2.antennas, s3.antennas) == (2, 3)
    assert s2.user_m == s3.user_m and s2.eavesdropper_m == s3.eavesdropper_m
    assert s2.user_m == tuple(TINY.positions()[1, 0])
    assert s2.start_m == BASE.start_m and s2.slots == 6


@pytest.mark.parametrize("changes, option", [
    ({"antennas": ()}, "--antennas"),
    ({"antennas": (0, 2)}, "--antennas"),
    ({"antennas": (2, 2)}, "--antennas"),
    ({"runs": 0}, "--runs"),
    ({"seed": -1}, "--seed"),
    ({"schemes": ("proposed", "nope")}, "--schemes"),
    ({"schemes": ()}, "--schemes"),
    ({"method": "nope"}, "--method"),
])
def test_bad_settings_are_rejected(changes: dict, option: str) -> None:
    """The message names the field, or the flag the command line gives as its label."""
    cfg = SweepConfig(**{**dict(antennas=(2,), runs=1), **changes})
    with pytest.raises(ScenarioError, match=option.removeprefix("--")):
        cfg.validate()
    with pytest.raises(ScenarioError, match=option):
        cfg.validate(FLAGS)


def test_parse_int_list() -> None:
    assert common.parse_int_list("4,6,...,18") == PAPER_ANTENNAS
    assert common.parse_int_list("4:18:2") == PAPER_ANTENNAS
    assert common.parse_int_list("2, 3") == (2, 3)
    for bad in ("a,b", "4,...,18", "4,6,...,17", "4:x"):
        with pytest.raises(ScenarioError, match="--antennas"):
            common.parse_int_list(bad)


# =========================================================================== real solves
def test_sweep_file_layout_and_paired_results(reference: SweepData, tmp_path: Path
                                              ) -> None:
    S, K, R = TINY.shape
    d = reference
    assert d.rate_bps_hz.shape == (S, K, R) and d.status.shape == (S, K, R)
    assert np.all(np.isfinite(d.rate_bps_hz))
    assert d.finished().all() and d.pending() == []
    # the relaxation is warm-started from the proposed design on every paired run
    idx = {s: i for i, s in enumerate(d.schemes)}
    assert np.all(d.rate_bps_hz[idx["no_sensing_security"]]
                  >= d.rate_bps_hz[idx["proposed"]] - 1e-9)
    assert np.all(d.instance_time_s > 0)
    path = tmp_path / "copy.h5"
    sweep_file.write_sweep(path, d)
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == sweep_file.SWEEP_FORMAT
        g = f["sweep"]
        assert g["antennas"][()].tolist() == [2, 3]
        assert [s.decode() for s in g["scheme"][()]] == list(TINY.schemes)
        assert g["positions_m"].shape == (R, 3, 2)
        for name in ("avg_secrecy_rate_bps_hz", "status", "solve_time_s"):
            assert g[name].shape == (S, K, R)
        assert int(g.attrs["seed"]) == 3 and g.attrs["method"] == "ao"
        assert g.attrs["nlp_isac_version"]
    again = sweep_file.read_sweep(path)
    assert again.config == TINY
    assert_same_numbers(again, d)


def test_interrupted_sweep_resumes_with_the_same_numbers(reference: SweepData,
                                                         tmp_path: Path) -> None:
    out = tmp_path / "s.h5"
    commits: list[tuple[int, int]] = []

    def stop_after_two(data: SweepData, res: InstanceResult | None) -> None:
        commits.append((res.k, res.r))
        if len(commits) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(TINY, out, progress=False, on_commit=stop_after_two)
    partial = sweep_file.read_sweep(out)
    done = partial.finished()
    assert int(done.sum()) == 2
    assert np.isnan(partial.rate_bps_hz[:, ~done[0]]).all()
    assert set(partial.status[:, ~done[0]].ravel()) == {NOT_RUN}
    resumed: list[tuple[int, int]] = []
    sweep.run_sweep(TINY, out, progress=False,
                    on_commit=lambda d, r: resumed.append((r.k, r.r)))
    assert sorted(resumed + commits) == sorted((k, r) for k in range(2) for r in range(2))
    assert not set(resumed) & set(commits)  # finished runs are not redone
    final = sweep_file.read_sweep(out)
    for name in ("rate_bps_hz", "status", "solve_time_s", "iterations", "instance_time_s"):
        np.testing.assert_array_equal(getattr(final, name)[..., done[0]],
                                      getattr(partial, name)[..., done[0]])  # kept bit-exact
    assert final.created_utc == partial.created_utc
    assert_same_numbers(final, reference)


def test_killed_sweep_process_resumes(reference: SweepData, base_toml: Path,
                                      tmp_path: Path) -> None:
    """SIGKILL the CLI mid-sweep: the file stays valid, the same command finishes it."""
    out = tmp_path / "killed.h5"
    cmd = [sys.executable, "-m", "nlp_isac", *cli_args(out, base_toml)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists() and sweep_file.read_sweep(out).finished().sum() >= 1:
                break
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    left = sweep_file.read_sweep(out)  # valid after a kill at an arbitrary point
    assert left.finished().sum() >= 1
    assert app.main(cli_args(out, base_toml)) == 0
    assert_same_numbers(sweep_file.read_sweep(out), reference)
    assert not list(tmp_path.glob(".killed.h5.*.tmp"))  # stale temporary files removed


#: The M = 2 half of the tiny study (its instances are those of `TINY` at k = 0).
HALF = SweepConfig(antennas=(2,), runs=2, seed=3, base=BASE, options=OPTIONS)


def assert_matches_reference_half(data: SweepData, reference: SweepData) -> None:
    assert data.finished().all()
    np.testing.assert_array_equal(data.positions_m, reference.positions_m)
    np.testing.assert_allclose(data.rate_bps_hz[:, 0], reference.rate_bps_hz[:, 0],
                               rtol=SOLVE_RTOL, atol=1e-9)


def test_local_process_pool_two_workers(reference: SweepData, tmp_path: Path) -> None:
    before = {k: os.environ.get(k) for k in executors.THREAD_ENV}
    with executors.local_process_pool(2) as ex:
        env = [ex.submit(os.getenv, k).result() for k in executors.THREAD_ENV]
        data = sweep.run_sweep(HALF, tmp_path / "pool.h5", executor=ex)
    assert env == ["1"] * len(executors.THREAD_ENV)  # one BLAS/OpenMP thread per worker
    assert {k: os.environ.get(k) for k in executors.THREAD_ENV} == before  # parent restored
    assert_matches_reference_half(data, reference)


def test_dask_local_cluster_two_workers(reference: SweepData, tmp_path: Path) -> None:
    import distributed  # noqa: F401  (the test extra installs it: missing is a failure)

    with executors.dask_executor("local", workers=2) as ex:
        data = sweep.run_sweep(HALF, tmp_path / "dask.h5", executor=ex)
        pids = {ex.submit(os.getpid).result() for _ in range(6)}
        env = ex.submit(os.getenv, "OMP_NUM_THREADS").result()
    assert os.getpid() not in pids  # ran on the cluster's worker processes
    assert env == "1"
    assert_matches_reference_half(sweep_file.read_sweep(tmp_path / "dask.h5"), reference)
    assert_matches_reference_half(data, reference)


def test_infeasible_thresholds_are_recorded_not_raised(tmp_path: Path) -> None:
    cfg = SweepConfig(antennas=(2,), runs=2, seed=0, base=Scenario(slots=6, gamma_t=1.0),
                            options=OPTIONS)
    data = sweep.run_sweep(cfg, tmp_path / "inf.h5")
    assert set(data.status.ravel()) == {INFEASIBLE_INPUT}
    assert np.isnan(data.rate_bps_hz).all()
    assert "gamma_t" in data.message[0, 0, 0]
    assert data.finished().all()  # not retried on resume


def test_a_verified_run_that_stopped_short_says_how() -> None:
    """The joint NLP stopped by its iteration limit keeps its verified ao start: the sweep
    stores the rate and IPOPT's return in the message (it stored an empty message)."""
    task = sweep.InstanceTask(0, 0, BASE.replace(antennas=2), ("proposed",),
                              "joint_nlp_from_ao", {**OPTIONS, "joint": {"max_iter": 1}})
    res = sweep.solve_instance(task)
    assert res.status == ("iteration_limit",) and np.isfinite(res.rate_bps_hz[0])
    assert "Maximum_Iterations_Exceeded" in res.message[0], res.message


def test_one_infeasible_scheme_leaves_the_others(monkeypatch: pytest.MonkeyPatch,
                                                 tmp_path: Path) -> None:
    from nlp_isac.methods import api

    real = api.check_inputs

    def check(sc: Scenario, names: list[str], method: str = "ao") -> None:
        if "mrt" in names:
            raise ScenarioError("gamma_e", "mrt cannot meet it (test)")
        real(sc, names, method)

    monkeypatch.setattr(api, "check_inputs", check)
    cfg = SweepConfig(antennas=(2,), runs=1, seed=3, base=BASE, options=OPTIONS,
                            schemes=("proposed", "no_sensing_security", "mrt"))
    data = sweep.run_sweep(cfg, tmp_path / "one.h5")
    assert data.status[2, 0, 0] == INFEASIBLE_INPUT
    assert np.isnan(data.rate_bps_hz[2, 0, 0])
    assert np.isfinite(data.rate_bps_hz[:2, 0, 0]).all()
    assert data.rate_bps_hz[1, 0, 0] >= data.rate_bps_hz[0, 0, 0] - 1e-9


# =========================================================================== driver (fake solver)
def test_existing_file_with_other_settings_is_refused(monkeypatch: pytest.MonkeyPatch,
                                                      tmp_path: Path, capsys) -> None:
    monkeypatch.setattr(sweep, "solve_instance", fake_instance)
    out = tmp_path / "s.h5"
    sweep.run_sweep(TINY, out)
    before = out.read_bytes()
    for changes, word in (({"seed": 4}, "seed"), ({"region_m": ((0, 500), (0, 900))},
                                                   "region_m"),
                          ({"eavesdroppers": 2}, "eavesdroppers"),
                          ({"vary": (("p_max_w", (1.0,)),)}, "varied fields"),
                          ({"options": {}}, "options"),
                          ({"base": Scenario(slots=7)}, "slots")):
        cfg = SweepConfig(**{**TINY.__dict__, **changes})
        with pytest.raises(ResultsFileError, match=word) as exc:
            sweep.run_sweep(cfg, out)
        assert "another --out" in str(exc.value)
    assert out.read_bytes() == before
    # through the command line: exit 2, one line
    code = app.main(["sweep", "--antennas", "2,3", "--runs", "2", "--seed", "9", "--out",
                     str(out), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "different sweep" in err


def test_worker_errors_are_recorded_and_retried(monkeypatch: pytest.MonkeyPatch,
                                                tmp_path: Path,
                                                caplog: pytest.LogCaptureFixture) -> None:
    calls = {"n": 0}

    def flaky(task: sweep.InstanceTask) -> InstanceResult:
        calls["n"] += 1
        if (task.k, task.r) == (1, 0):
            raise RuntimeError("boom")
        return fake_instance(task)

    monkeypatch.setattr(sweep, "solve_instance", flaky)
    out = tmp_path / "e.h5"
    with caplog.at_level("WARNING", logger="nlp_isac.study.sweep"):
        data = sweep.run_sweep(TINY, out)
    assert set(data.status[:, 1, 0]) == {ERROR}
    assert "RuntimeError: boom" in data.message[0, 1, 0]
    assert "failed in the worker" in caplog.text
    assert data.pending() == [(0, 1, 0)]
    monkeypatch.setattr(sweep, "solve_instance", fake_instance)
    data = sweep.run_sweep(TINY, out)
    assert data.pending() == [] and ERROR not in data.counts()


def test_a_second_driver_on_the_same_file_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "locked.h5"
    with lock.sweep_lock(out), pytest.raises(ResultsFileError, match="another sweep"):
        sweep.run_sweep(TINY, out)


def test_progress_bar_and_log_lines(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Not a terminal: one plain log line per finished instance; a terminal: a tqdm bar of
    fixed width (the same length whatever the instance's text)."""
    monkeypatch.setattr(sweep, "solve_instance", fake_instance)
    log = io.StringIO()
    common.setup_logging(argparse.Namespace(quiet=False, verbose=0), stream=log)
    prog = common.SweepProgress(stream=log)
    with prog.active():
        sweep.run_sweep(TINY, tmp_path / "a.h5", progress=prog)
    lines = log.getvalue().splitlines()
    assert lines[0] == "sweep: 0/4 instances done, 4 to run"
    assert len(lines) == 5
    assert lines[-1].startswith("sweep: 4/4 done, M=3 run 1") and "prop 3.10 nss 3.11" in lines[-1]
    assert "\r" not in log.getvalue()  # a StringIO is no terminal
    bar = io.StringIO()
    prog = common.SweepProgress(stream=bar, bar=True)
    with prog.active():
        sweep.run_sweep(TINY, tmp_path / "b.h5", progress=prog)
    frames = [f for f in bar.getvalue().replace("\n", "\r").split("\r") if f.strip()]
    assert frames[-1].startswith("sweep 100%|") and "4/4" in frames[-1]
    assert len({len(f.split("[")[0]) for f in frames}) == 1  # bar part has a fixed width
    common.setup_logging(argparse.Namespace(quiet=True, verbose=0))


def test_corrupt_foreign_and_truncated_files(monkeypatch: pytest.MonkeyPatch,
                                             tmp_path: Path, capsys) -> None:
    monkeypatch.setattr(sweep, "solve_instance", fake_instance)
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"this is not HDF5" * 100)
    with pytest.raises(ResultsFileError, match="junk.h5"):
        sweep_file.read_sweep(junk)
    with pytest.raises(ResultsFileError):
        sweep.run_sweep(TINY, junk)
    assert junk.read_bytes() == b"this is not HDF5" * 100  # never overwritten
    results = tmp_path / "results.h5"
    results_file.write_results(results, BASE, [])
    with pytest.raises(ResultsFileError, match="expected 'nlp_isac-sweep'"):
        sweep_file.read_sweep(results)
    good = tmp_path / "good.h5"
    sweep.run_sweep(TINY, good)
    truncated = tmp_path / "truncated.h5"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(ResultsFileError, match="truncated.h5"):
        sweep_file.read_sweep(truncated)
    broken = tmp_path / "broken.h5"
    broken.write_bytes(good.read_bytes())
    with h5py.File(broken, "a") as f:
        del f["sweep/status"]
    with pytest.raises(ResultsFileError, match="status"):
        sweep_file.read_sweep(broken)
    with h5py.File(broken, "a") as f:
        f["sweep/status"] = np.zeros((1, 1, 1), dtype="S3")
    with pytest.raises(ResultsFileError, match="shape"):
        sweep_file.read_sweep(broken)
    code = app.main(["sweep", "--antennas", "2,3", "--runs", "2", "--out", str(junk),
                     "--no-progress"])
    assert code == 2 and "junk.h5" in capsys.readouterr().err


@pytest.mark.parametrize("extra, word", [
    (["--runs", "0"], "--runs"),
    (["--antennas", "0,2"], "--antennas"),
    (["--schemes", "proposed,bogus"], "--schemes"),
    (["--method", "bogus"], "--method"),
    (["--workers", "0"], "--workers"),
    (["--options", "{bad json"], "--options"),
])
def test_cli_bad_input_is_one_line_exit_2(extra: list[str], word: str, tmp_path: Path,
                                          capsys) -> None:
    args = ["sweep", "--antennas", "2", "--runs", "1", "--out", str(tmp_path / "x.h5"),
            "--no-progress", *extra]
    assert app.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and word in err
    assert not (tmp_path / "x.h5").exists()


def test_summary_and_floor_checks() -> None:
    cfg = SweepConfig(antennas=(4, 6), runs=3, seed=0)
    d = SweepData.empty(cfg)
    base = np.array([[1.0, 2.0, 3.0], [2.0, 3.0, 4.0]])  # (K, R)
    d.rate_bps_hz[0] = base            # proposed
    d.rate_bps_hz[1] = base + 0.1      # no sensing security
    d.rate_bps_hz[2] = base - 0.5      # straight flight
    d.rate_bps_hz[3] = base - 1.0      # mrt
    d.rate_bps_hz[3, 0, 2] = np.nan    # one infeasible mrt run
    d.status[:] = "converged"
    s = analysis.summarize(d)
    np.testing.assert_allclose(s["mean"][0], [2.0, 3.0])
    np.testing.assert_allclose(s["half_width"][0], [4.302652729911275 / np.sqrt(3)] * 2)
    assert s["n"][3].tolist() == [2, 3]
    assert analysis.summarize(d, paired=True)["n"][0].tolist() == [2, 3]
    checks = {c.name: c for c in analysis.floor_checks(d)}
    assert len(checks) == 4 and all(c.ok for c in checks.values())
    d.rate_bps_hz[1, 0, 1] = 1.5  # the relaxation below proposed on one run
    d.rate_bps_hz[0, 1] = [0.5, 0.5, 0.5]  # and the mean falls with M
    checks = {c.name: c for c in analysis.floor_checks(d)}
    assert not checks["no_sensing_security >= proposed on every paired run"].ok
    assert not checks["mean proposed rises with M"].ok
    t = analysis.timing_table(d)
    assert t["n"] == [0, 0]


# =========================================================================== reproduce
@pytest.mark.slow      # a study (14 s); CI runs `nlp-isac reproduce --quick` after the suite
def test_reproduce_on_a_tiny_study(base_toml: Path, tmp_path: Path) -> None:
    out = tmp_path / "repro"
    args = ["reproduce", "--out", str(out), "--scenario", str(base_toml), "--antennas", "2,3",
            "--runs", "1", "--seed", "3", "--options", json.dumps(OPTIONS), "--slot", "3",
            "--no-progress"]
    code = app.main(args)
    assert code in (0, 1)  # a tiny study need not show every claim of the paper
    for name in ("paper.h5", "sweep.h5", "report.md", "csv/sweep_runs.csv",
                 "csv/designs.csv", "figures/trajectories.png", "figures/power.pdf",
                 "figures/beampattern_slot3.png", "figures/secrecy_vs_antennas.png",
                 "figures/convergence.png"):
        assert (out / name).stat().st_size > 0, name
    report = (out / "report.md").read_text()
    assert "mean proposed >= mean straight_flight" in report and "## Timing" in report
    mtime = (out / "paper.h5").stat().st_mtime_ns
    assert app.main(args) == code  # everything reused
    assert (out / "paper.h5").stat().st_mtime_ns == mtime


@pytest.mark.slow
def test_reproduce_quick_within_five_minutes(tmp_path: Path) -> None:
    t0 = time.perf_counter()
    code = app.main(["reproduce", "--quick", "--out", str(tmp_path / "q"), "--no-progress"])
    assert time.perf_counter() - t0 < 300
    assert code == 0, (tmp_path / "q" / "report.md").read_text()


def test_default_schemes_follow_the_method() -> None:
    from nlp_isac.cli.commands import sweep as sweep_cmd
    from nlp_isac.methods.api import methods

    parser = app.build_parser()
    args = parser.parse_args(["sweep", "--antennas", "2", "--runs", "1", "--out", "x.h5"])
    assert sweep_cmd.config_from_args(args).schemes == default_schemes()
    narrow = [m for m, e in methods().items() if set(e.schemes) != set(SCHEMES)]
    for m in narrow:
        args = parser.parse_args(["sweep", "--antennas", "2", "--runs", "1", "--out", "x.h5",
                                  "--method", m])
        assert set(sweep_cmd.config_from_args(args).schemes) == set(methods()[m].schemes)


def test_one_random_scenario_generator_for_sweep_bench_and_studies(monkeypatch) -> None:
    """"Seed 1, run r" is the same node placement in the sweep, the benchmark and the solver
    study (one generator, `nlp_isac.core.scenario.random_scenario`)."""
    import importlib

    from nlp_isac.core.scenario import random_scenario

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "scripts"))
    bench = importlib.import_module("bench")
    study = importlib.import_module("compare_solvers")
    cfg = SweepConfig(antennas=(4,), runs=3, seed=1)
    for r, sc in enumerate(bench.random_scenarios(3, 1)):
        ref = random_scenario(1, r)
        assert sc == ref
        assert cfg.scenario(0, r) == ref.replace(antennas=4)
    sc, attempts = study.random_scenario(1, 0)
    assert attempts == 1 and sc.user_m == random_scenario(1, 0).user_m
    assert random_scenario(1, 0, redraw=1).user_m != random_scenario(1, 0).user_m


def test_sweep_gain_script_compares_paired_runs(reference: SweepData,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """`scripts/sweep_gain.py` (the docs' per-run comparisons of two studies): the gain
    per scheme over paired runs (a shorter sweep: its runs, the first of the longer one), the
    runs below the baseline, and a clear error for sweeps of other positions."""
    import dataclasses
    import importlib

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "scripts"))
    sg = importlib.import_module("sweep_gain")
    lower = dataclasses.replace(reference, rates=reference.rates.copy())
    lower.rate_bps_hz[0, 0, 0] -= 0.25
    g = sg.gains(reference, lower)
    first = reference.schemes[0]
    assert g[first]["max"] == pytest.approx(0.25) and g[first]["below"] == 0
    assert g[first]["runs"] == np.isfinite(reference.rate_bps_hz[0]).sum()
    assert sg.gains(lower, reference)[first]["below"] == 1
    assert sg.gains(lower, reference)[first]["min"] == pytest.approx(-0.25)
    (row,) = sg.differing(lower, reference, 1e-9)
    assert row[:3] == (first, reference.antennas[0], 0) and row[3] == pytest.approx(-0.25)
    R = reference.positions_m.shape[0]
    head = dataclasses.replace(lower, positions_m=lower.positions_m[:1],
                               rates=lower.rates[..., :1])
    assert sg.gains(head, reference)[first]["runs"] == np.isfinite(
        reference.rate_bps_hz[0, :, :1]).sum() < np.isfinite(reference.rate_bps_hz[0]).sum()
    assert sg.gains(head, reference)[first]["min"] == pytest.approx(-0.25) and R > 1
    moved = dataclasses.replace(reference, positions_m=reference.positions_m + 1.0)
    with pytest.raises(ValueError, match="same node positions"):
        sg.gains(moved, reference)
    assert sg.main([str(Path(__file__)), "--baseline", str(Path(__file__))]) == 2
