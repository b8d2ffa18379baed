"""Versions in every output (issue 21): `nlp_isac.io.provenance`, the HDF5 and JSON writers of the
package and its scripts, and ``nlp-isac --version``."""

from __future__ import annotations

import copy
import dataclasses
import importlib
import importlib.metadata
import json
import os
import platform
import re
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

import nlp_isac
from nlp_isac.cli import app
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.io import h5, provenance, results_file
from nlp_isac.study import sweep, sweep_file
from nlp_isac.study.data import InstanceResult, SweepConfig, SweepData

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = Path(nlp_isac.__file__).resolve().parent
TINY = Scenario(slots=6)
#: A record as an older nlp_isac on older libraries would have written it.
OLD = {"versions": {**provenance.versions(), "nlp_isac": "0.0.1", "casadi": "3.6.0"},
       "git_commit": "0123456789abcdef0123456789abcdef01234567", "git_dirty": True}


def _git(*args: str) -> str | None:
    """``git args`` in the package folder, as the test sees it (None when git fails)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("GIT_")}
    try:
        proc = subprocess.run(["git", *args], cwd=PACKAGE, capture_output=True, text=True,
                              env=env, timeout=30, check=False)
    except OSError:
        return None
    return proc.stdout if proc.returncode == 0 else None


def _old_provenance(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make this process write `OLD` (an earlier write by an older version)."""
    monkeypatch.setattr(provenance, "provenance", lambda: copy.deepcopy(OLD))


def _scripts(monkeypatch: pytest.MonkeyPatch, name: str):
    monkeypatch.syspath_prepend(str(ROOT / "scripts"))
    return importlib.import_module(name)


def _result(sc: Scenario = TINY) -> Result:
    rng = np.random.default_rng(0)
    N, M = sc.slots, sc.antennas
    return Result(scheme="proposed", method="ao", status=Status.CONVERGED,
                  trajectory_m=rng.normal(size=(N, 2)) * 100.0,
                  b=rng.normal(size=(N, M)) + 0j, A_s=np.zeros((N, M, M), complex),
                  objective_history=rng.random(3), stats={"solver": "clarabel"},
                  verified=True, objective=1.0,
                  secrecy_rate_bps_hz=rng.random(N))


def assert_current(rec: dict | None) -> None:
    """``rec`` is this process's record: metadata versions, the commit of the checkout."""
    assert rec is not None
    assert rec == provenance.provenance()
    assert set(rec["versions"]) == set(provenance.NAMES)


def assert_current_attrs(attrs: h5py.AttributeManager) -> None:
    rec = provenance.provenance()
    assert json.loads(attrs["versions_json"]) == rec["versions"]
    for name, value in rec["versions"].items():
        assert attrs[f"version_{name}"] == value
    assert attrs["git_commit"] == (rec["git_commit"] or "")
    assert attrs["git_dirty"].dtype == np.int8   # netCDF has no boolean
    assert provenance.from_attrs(attrs) == rec


# =========================================================================== the record
def test_versions_are_the_installed_distributions() -> None:
    v = provenance.versions()
    assert tuple(v) == provenance.NAMES
    assert v["python"] == platform.python_version()
    for name in ("numpy", "scipy", "cvxpy", "clarabel", "scs", "casadi", "h5py", "nlp_isac"):
        assert v[name] == importlib.metadata.version(name), name
    assert v["nlp_isac"] == nlp_isac.__version__
    assert provenance.distribution_version("no-such-distribution-xyz") == "not installed"


def test_reading_the_versions_imports_no_solver() -> None:
    code = ("import sys, json; from nlp_isac.io import provenance; provenance.provenance(); "
            "print(json.dumps(sorted(m for m in ('cvxpy', 'casadi', 'clarabel', 'scs', "
            "'h5py', 'scipy') if m in sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={**os.environ, "PYTHONPATH": str(ROOT)}).stdout
    assert json.loads(out) == []


def test_ipopt_version_is_the_one_ipopt_prints() -> None:
    """The version read from casadi's IPOPT library is the one IPOPT's banner names in a
    solve through casadi."""
    code = ("import casadi as ca\nx = ca.SX.sym('x')\n"
            "s = ca.nlpsol('s', 'ipopt', {'x': x, 'f': (x - 1) ** 2}, "
            "{'ipopt.print_level': 5, 'ipopt.sb': 'no', 'print_time': False})\ns(x0=0)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    m = re.search(r"This is Ipopt version (\d+\.\d+\.\d+)", out)
    assert m, out[:500]
    assert provenance.ipopt_version() == m.group(1)


def test_ipopt_version_unknown_without_a_library(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(provenance, "_casadi_folder", lambda: tmp_path)
    assert provenance.ipopt_version.__wrapped__() == "unknown"   # no library
    (tmp_path / "libipopt.so.3").write_bytes(b"not a shared library")
    (tmp_path / "libipopt.3.dylib").write_bytes(b"")
    assert provenance.ipopt_version.__wrapped__() == "unknown"   # does not load
    monkeypatch.setattr(provenance, "_casadi_folder", lambda: None)
    assert provenance.ipopt_version.__wrapped__() == "unknown"   # no casadi


def test_commit_is_head_of_the_checkout(monkeypatch: pytest.MonkeyPatch) -> None:
    head = _git("rev-parse", "HEAD")
    assert head is not None, "the suite runs from a git checkout (a clone, as CI's)"
    status = _git("status", "--porcelain", "--untracked-files=no")
    rec = provenance.provenance()
    assert rec["git_commit"] == head.strip()
    assert rec["git_dirty"] is bool(status.strip())
    # uncached, and whatever git repository the caller's environment points at
    monkeypatch.setenv("GIT_DIR", "/nonexistent")
    assert provenance.git_state(PACKAGE) == (head.strip(), bool(status.strip()))


def test_no_commit_outside_a_checkout(tmp_path: Path) -> None:
    """A copy of the package outside any checkout records no commit (and says so)."""
    copy_dir = tmp_path / "site"
    shutil.copytree(PACKAGE, copy_dir / "nlp_isac",
                    ignore=shutil.ignore_patterns("__pycache__"))
    code = ("import json, nlp_isac; from nlp_isac.io import provenance; "
            "from nlp_isac.cli import app as cli; "
            "print(json.dumps({'file': nlp_isac.__file__, **provenance.provenance()}))")
    env = {**os.environ, "PYTHONPATH": str(copy_dir)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=tmp_path, env=env).stdout
    doc = json.loads(out)
    assert Path(doc["file"]).resolve().parent == (copy_dir / "nlp_isac").resolve()
    assert doc["git_commit"] is None and doc["git_dirty"] is None
    assert doc["versions"] == provenance.versions()
    text = subprocess.run([sys.executable, "-m", "nlp_isac", "--version"], capture_output=True,
                          text=True, check=True, cwd=tmp_path, env=env).stdout
    assert "git       none (not a git checkout)" in text


def test_no_commit_for_an_untracked_copy_inside_another_checkout(tmp_path: Path) -> None:
    assert shutil.which("git"), "the suite needs git (it runs from a clone)"
    repo = tmp_path / "other"
    repo.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("GIT_")}
    for args in (["init", "-q"], ["-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q",
                                   "--allow-empty", "-m", "x"]):
        subprocess.run(["git", *args], cwd=repo, check=True, env=env, capture_output=True)
    shutil.copytree(PACKAGE, repo / "nlp_isac", ignore=shutil.ignore_patterns("__pycache__"))
    assert provenance.git_state(repo / "nlp_isac") == (None, None)
    assert provenance.git_state(tmp_path / "missing") == (None, None)


def test_no_commit_when_git_is_missing_or_hangs(monkeypatch: pytest.MonkeyPatch,
                                                tmp_path: Path) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))          # no git on the PATH
    assert provenance.git_state(PACKAGE) == (None, None)

    def hang(*args, **kwargs):
        raise subprocess.TimeoutExpired(args[0], provenance.GIT_TIMEOUT_S)

    monkeypatch.setattr(provenance.subprocess, "run", hang)
    assert provenance.git_state(PACKAGE) == (None, None)


def test_stamp_keeps_the_first_record_of_a_rewritten_document() -> None:
    now = provenance.provenance()
    doc = provenance.stamp({"a": 1})
    assert doc == {"a": 1, "provenance": now}
    assert provenance.stamp({"a": 2}, previous={"a": 1, "provenance": OLD}) == {
        "a": 2, "provenance": now, "created_provenance": OLD}
    twice = provenance.stamp({"a": 3}, previous={"provenance": now, "created_provenance": OLD})
    assert twice["created_provenance"] == OLD
    assert "created_provenance" not in provenance.stamp({"a": 3}, previous={"a": 1})  # unknown


# =========================================================================== package files
def test_run_writes_the_provenance_into_the_file_and_the_json(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY.to_toml(), encoding="utf-8")
    out = tmp_path / "r.h5"
    code = app.main(["run", "--scenario", str(toml), "--schemes", "straight_flight",
                     "--out", str(out), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert code == 0
    assert_current(doc["provenance"])
    with h5py.File(out, "r") as f:
        assert_current_attrs(f.attrs)
    assert h5.file_provenance(out) == (provenance.provenance(), provenance.provenance())


def test_appending_keeps_the_first_writes_provenance(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "r.h5"
    with monkeypatch.context() as m:
        _old_provenance(m)
        results_file.write_results(path, TINY, [_result()])
    assert h5.file_provenance(path) == (OLD, OLD)
    results_file.write_results(path, TINY, [dataclasses.replace(_result(), method="joint_nlp")],
                          mode="a")
    last, first = h5.file_provenance(path)
    assert last == provenance.provenance() and first == OLD
    with h5py.File(path, "r") as f:
        assert_current_attrs(f.attrs)
        assert f.attrs["nlp_isac_version"] == nlp_isac.__version__
    _, res = results_file.read_results(path)
    assert set(res) == {("proposed", "ao"), ("proposed", "joint_nlp")}


def test_files_without_provenance_still_read_and_append(tmp_path: Path) -> None:
    """The v1 fixture (and the files in data/) predate provenance."""
    v1 = Path(__file__).parent / "data" / "results_v1.h5"
    assert h5.file_provenance(v1) == (None, None)
    sc, res = results_file.read_results(v1)
    path = tmp_path / "r.h5"
    shutil.copy(v1, path)
    with h5py.File(path, "a") as f:   # a foreign attribute, and one of a later version's
        f.attrs["note"] = "kept"
        f.attrs["version_future_lib"] = "9.9"
    results_file.write_results(path, sc, [dataclasses.replace(res[("proposed", "ao")],
                                                         method="copy")], mode="a")
    last, first = h5.file_provenance(path)
    assert last == provenance.provenance() and first is None   # its first write is unknown
    with h5py.File(path, "r") as f:
        assert f.attrs["note"] == "kept" and "version_future_lib" not in f.attrs
    assert len(results_file.read_results(path)[1]) == 3
    data = sweep_file.read_sweep(Path(__file__).parent / "data" / "sweep_v1.h5")
    assert data.created_provenance is None and data.last_provenance is None


def test_a_sweep_resumed_by_another_version_is_the_same_sweep(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A sweep started by an older version resumes (provenance is not a setting); the file
    then holds the first write's record and the last one's."""
    cfg = SweepConfig(antennas=(2,), runs=2, seed=3, base=TINY,
                              schemes=("straight_flight",))
    path = tmp_path / "s.h5"
    with monkeypatch.context() as m:
        _old_provenance(m)
        data = SweepData.empty(cfg)
        sweep_file.write_sweep(path, data)
    assert h5.file_provenance(path) == (OLD, OLD)

    def fake_instance(task: sweep.InstanceTask) -> InstanceResult:
        n = len(task.schemes)
        return InstanceResult(task.k, task.r, np.full(n, 1.5), ("converged",) * n,
                                      np.full(n, 0.5), np.ones(n, dtype=np.int64), ("",) * n,
                                      0.01)

    monkeypatch.setattr(sweep, "solve_instance", fake_instance)
    data = sweep.run_sweep(cfg, path)
    assert data.finished().all()
    assert data.created_provenance == OLD and data.last_provenance == provenance.provenance()
    back = sweep_file.read_sweep(path)
    assert back.created_provenance == OLD and back.last_provenance == provenance.provenance()
    with h5py.File(path, "r") as f:
        assert_current_attrs(f.attrs)
    sweep_file.check_same_sweep(path, back, cfg, cfg.positions())   # no difference


# =========================================================================== --version
def test_version_prints_every_library_and_the_commit(capsys: pytest.CaptureFixture) -> None:
    assert app.main(["--version"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"nlp-isac {nlp_isac.__version__}"
    rec = provenance.provenance()
    table = dict(line.split(None, 1) for line in lines[1:])
    assert list(table) == [*provenance.NAMES, "git"]
    for name, value in rec["versions"].items():
        assert table[name] == value
    if rec["git_commit"] is not None:
        assert table["git"].startswith(rec["git_commit"])
    # argparse's own handling (e.g. an abbreviation) prints the same
    with pytest.raises(SystemExit) as exc:
        app.build_parser().parse_args(["--vers"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.splitlines() == lines


def test_version_loads_no_solver() -> None:
    code = ("import sys; from nlp_isac.cli.app import main; rc = main(['--version']); "
            "print(sorted(m for m in ('cvxpy', 'casadi', 'matplotlib', 'h5py') "
            "if m in sys.modules), file=sys.stderr); sys.exit(rc)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.stderr.strip() == "[]"
    assert proc.stdout.startswith("nlp-isac ")


# =========================================================================== scripts
def test_every_writer_records_the_provenance() -> None:
    """A guard for writers added later: each module that creates an HDF5 file calls
    `provenance.to_attrs`, and each JSON written to a file goes through `provenance.stamp`
    (or a script's helper on it)."""
    missing = []
    for path in sorted([*ROOT.glob("scripts/*.py"), *(ROOT / "nlp_isac").rglob("*.py")]):
        text = path.read_text(encoding="utf-8")
        if path.name == "provenance.py" or path.as_posix().endswith("nlp_isac/io/h5.py"):
            continue  # the plumbing: its callers record the provenance
        h5_writes = re.search(r"h5py\.File\([^)]*[\"']w[\"']|with (h5\.)?atomic_h5\(", text)
        if h5_writes and "to_attrs(" not in text:
            missing.append(f"{path.name}: HDF5 without provenance.to_attrs")
        for n, line in enumerate(text.splitlines(), 1):
            if "json.dumps(" in line and re.search(r"write_text\(|_atomic_write\(", line) \
                    and not re.search(r"stamp\(|_stamped\(", line):
                missing.append(f"{path.name}:{n}: JSON without provenance.stamp")
    assert not missing, missing


def test_compare_solvers_and_warm_start_study_files(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    cs = _scripts(monkeypatch, "compare_solvers")
    ws = _scripts(monkeypatch, "warm_start_study")
    assert ws.write_h5 is cs.write_h5
    path = tmp_path / "study.h5"
    cs.write_h5(path, [{"a/x": 1.0, "a/s": "ok"}, {"a/x": 2.0, "a/s": "no"}], {"runs": 2})
    with h5py.File(path, "r") as f:
        assert_current_attrs(f.attrs)
    rows, meta = cs.read_h5(path)
    assert meta == {"runs": 2} and [r["a/x"] for r in rows] == [1.0, 2.0]


def test_optimality_gap_keeps_the_first_writes_provenance(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    og = _scripts(monkeypatch, "optimality_gap")
    path = tmp_path / "gap.h5"
    shape = (1, 2)
    args = (path, 1, [4], 2, dict(og.NODE_ATTRS),
            np.full((*shape, len(og.SCHEMES), len(og.METHODS)), np.nan),
            np.full((*shape, len(og.SCHEMES)), np.nan), np.zeros(shape, bool),
            np.full((*shape, len(og.METHODS)), np.nan))
    og._write(*args, OLD)
    with h5py.File(path, "r") as f:
        assert_current_attrs(f.attrs)
        assert provenance.created_from_attrs(f.attrs) == OLD
    # the study resumes: it reads its first write's record back and keeps it
    monkeypatch.setattr(og, "solve_instance", lambda sc, t: (
        np.full((len(og.SCHEMES), len(og.METHODS)), 1.0), np.full(len(og.SCHEMES), 2.0),
        {m: 0.0 for m in og.METHODS}))
    monkeypatch.setattr(og, "plot", lambda *a, **k: None)
    assert og.main(["--runs", "2", "--antennas", "4", "--seed", "1", "--out", str(path)]) == 0
    last, first = h5.file_provenance(path)
    assert last == provenance.provenance() and first == OLD
    assert og._read(path, 1, [4], 2, dict(og.NODE_ATTRS))[2].all()


def test_bench_global_rows_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bg = _scripts(monkeypatch, "bench_global")
    path = tmp_path / "rows.json"
    bg.write_rows(path, [{"antennas": 4}])
    doc = json.loads(path.read_text(encoding="utf-8"))
    assert doc["rows"] == [{"antennas": 4}]
    assert_current(doc["provenance"])
    assert bg.read_rows(path) == [{"antennas": 4}]
    path.write_text(json.dumps([{"antennas": 8}]), encoding="utf-8")   # written before
    assert bg.read_rows(path) == [{"antennas": 8}]


def test_bench_scale_reports(monkeypatch: pytest.MonkeyPatch) -> None:
    bs = _scripts(monkeypatch, "bench_scale")
    doc = json.loads(bs._stamped({"rows": []}))
    assert_current(doc["provenance"])
    rerendered = json.loads(bs._stamped({"rows": []}, {"rows": [], "provenance": OLD}))
    assert rerendered["created_provenance"] == OLD
    old = {"created_utc": "t0", "rows": [{"case": "M", "M": 4, "N": 24}]}
    new = {"created_utc": "t1", "provenance": OLD, "rows": [{"case": "M", "M": 8, "N": 24}]}
    rows = bs.merged_rows([old, new])
    assert [r["measured_provenance"] for r in rows] == [None, OLD]


def test_bench_json(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bench = _scripts(monkeypatch, "bench")
    rec = {"objective": 1.0, "verified": True, "status": "converged", "message": "",
           "solve_time_s": 0.1, "beamforming_time_s": 0.0, "trajectory_time_s": 0.0,
           "outer_iterations": 1, "beamforming_iterations": 1, "trajectory_iterations": 1,
           "initial_trajectory": "straight", "initial_candidates": None,
           "objective_history": [1.0]}
    monkeypatch.setattr(bench, "run_scenario", lambda sc, label: {
        "scenario": sc.to_dict(), "schemes": {s: dict(rec) for s in bench.SCHEME_NAMES},
        "total_time_s": 0.1})
    out = tmp_path / "bench.json"
    bench.main(["--random", "0", "--skip-cli", "--output", str(out)])
    doc = json.loads(out.read_text(encoding="utf-8"))
    assert_current(doc["provenance"])
    assert doc["version"] == nlp_isac.__version__   # the older keys stay
