"""Nothing lost, nothing trusted blindly: output checks before any solve, overwrite rules,
a full disk, files read back (re-verified, shapes, links), the sweep lock through links."""

from __future__ import annotations

import csv
import errno
import os
from pathlib import Path

import h5py
import numpy as np
import pytest
from designs import arc_trajectory, simple_beams

from nlp_isac.cli import app
from nlp_isac.core.errors import OutputWriteError, ResultsFileError
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario, paper_scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.io import h5, lock, results_file
from nlp_isac.methods import api
from nlp_isac.methods.registry import finalize
from nlp_isac.study import sweep, sweep_file
from nlp_isac.study.data import SweepConfig, SweepData

TINY = Scenario(slots=6)


def one_error_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("nlp-isac: error: ") and "Traceback" not in stderr
    return lines[0]


@pytest.fixture
def no_solve(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    calls: list[str] = []

    def forbidden(*args, **kwargs):
        calls.append("solve")
        raise AssertionError("solved before the output was checked")

    monkeypatch.setattr(api, "solve", forbidden)
    return calls


@pytest.fixture
def tiny_toml(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY.to_toml(), encoding="utf-8")
    return path


def run_cli(*args: str) -> int:
    return app.main(["run", *args, "--quiet"])


def enospc(monkeypatch: pytest.MonkeyPatch, after_calls: int = 0) -> None:
    """`os.write` of the atomic writer fails with ENOSPC from call ``after_calls`` on."""
    count = [0]

    def write(fd: int, data: memoryview) -> int:
        count[0] += 1
        if count[0] > after_calls:
            raise OSError(errno.ENOSPC, "No space left on device")
        return os.write(fd, data)

    monkeypatch.setattr(h5, "_os_write", write)


# =========================================================================== run / compare
@pytest.mark.parametrize("victim", ["text", "sweep", "scenario", "directory", "no_folder"])
@pytest.mark.parametrize("command", ["run", "compare"])
def test_outputs_that_are_not_ours_are_refused_before_solving(
        tmp_path: Path, tiny_toml: Path, no_solve: list[str], victim: str, command: str,
        capsys: pytest.CaptureFixture[str]) -> None:
    if victim == "text":
        out = tmp_path / "notes.h5"
        out.write_text("my notes", encoding="utf-8")
    elif victim == "sweep":
        out = tmp_path / "study.h5"
        cfg = SweepConfig(antennas=(2,), runs=1, seed=0, base=TINY)
        sweep_file.write_sweep(out, SweepData.empty(cfg))
    elif victim == "scenario":
        out = tiny_toml
    elif victim == "directory":
        out = tmp_path / "folder"
        out.mkdir()
    else:
        out = tmp_path / "no_such_folder" / "x.h5"
    before = out.read_bytes() if out.is_file() else None
    extra = ["--methods", "ao"] if command == "compare" else []
    code = app.main([command, "--scenario", str(tiny_toml), "--out", str(out), "--schemes",
                     "straight_flight", "--quiet", "--force", *extra])
    assert code == 2
    line = one_error_line(capsys.readouterr().err)
    assert "--out" in line
    reason = {"scenario": "is the input file", "no_folder": "does not exist",
              "directory": "is a directory", "text": "not a file of this toolkit",
              "sweep": "'nlp_isac-sweep' file"}[victim]
    assert reason in line                       # the precise reason
    assert no_solve == []
    if before is not None:
        assert out.read_bytes() == before


def test_existing_results_need_force_or_append(tmp_path: Path, tiny_toml: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.h5"
    base = ["--scenario", str(tiny_toml), "--out", str(out)]
    assert run_cli(*base, "--schemes", "straight_flight") == 0
    first = out.read_bytes()
    capsys.readouterr()
    assert run_cli(*base, "--schemes", "mrt") == 2                      # neither flag
    assert "--force" in one_error_line(capsys.readouterr().err)
    assert out.read_bytes() == first
    assert run_cli(*base, "--schemes", "mrt", "--append") == 0          # adds mrt
    assert set(results_file.read_results(out)[1]) == {("straight_flight", "ao"), ("mrt", "ao")}
    assert run_cli(*base, "--schemes", "mrt", "--force") == 0           # replaces the file
    assert set(results_file.read_results(out)[1]) == {("mrt", "ao")}
    other = tmp_path / "other.toml"
    other.write_text(TINY.replace(antennas=3).to_toml(), encoding="utf-8")
    capsys.readouterr()
    assert run_cli("--scenario", str(other), "--out", str(out), "--append") == 2
    assert "antennas" in one_error_line(capsys.readouterr().err)
    # both: an append in which a failed design may replace a verified one (here none fails)
    assert app.main(["run", *base, "--schemes", "straight_flight", "--force", "--append"]) == 0
    assert set(results_file.read_results(out)[1]) == {("straight_flight", "ao"), ("mrt", "ao")}


def test_full_disk_exit_1_one_line_old_file_intact(tmp_path: Path, tiny_toml: Path,
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.h5"
    base = ["--scenario", str(tiny_toml), "--out", str(out), "--schemes", "straight_flight"]
    assert run_cli(*base) == 0
    before = out.read_bytes()
    capsys.readouterr()
    enospc(monkeypatch)
    assert run_cli(*base, "--force") == 1
    line = one_error_line(capsys.readouterr().err)
    assert "No space left on device" in line
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.h5", "tiny.toml"]


# =========================================================================== sweep
def test_sweep_on_a_full_disk_tells_the_true_count(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "s.h5"
    cfg = SweepConfig(antennas=(2,), runs=4, seed=0, base=TINY,
                              options={"ao": {"max_outer": 1}}, schemes=("mrt",))
    enospc(monkeypatch, after_calls=2)         # the empty file and one instance fit
    with pytest.raises(OutputWriteError) as info:
        sweep.run_sweep(cfg, out)
    stored = int(sweep_file.read_sweep(out).finished().sum())
    assert stored == 1
    assert f"{stored}/4 instances are stored" in str(info.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]   # no temp, no lock


def test_sweep_lock_holds_through_a_symlink_and_leaves_no_lock_file(tmp_path: Path) -> None:
    real = tmp_path / "real.h5"
    link = tmp_path / "link.h5"
    link.symlink_to(real)
    with lock.sweep_lock(real):
        with pytest.raises(ResultsFileError, match="another sweep"), \
                lock.sweep_lock(link):
            pass
        assert (tmp_path / ".real.h5.lock").exists()
    assert not (tmp_path / ".real.h5.lock").exists()
    with lock.sweep_lock(link):      # free again
        pass
    cfg = SweepConfig(antennas=(2,), runs=1, seed=0, base=TINY, schemes=("mrt",),
                              options={"ao": {"max_outer": 1}})
    sweep.run_sweep(cfg, link)
    assert link.is_symlink() and real.is_file()                 # the link stays a link
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.h5", "real.h5"]


# =========================================================================== read back
@pytest.fixture
def verified_file(tmp_path: Path) -> Path:
    sc = paper_scenario()
    rho = arc_trajectory(sc, 50.0)
    b, A = simple_beams(sc, rho)
    r = finalize(sc, Result("proposed", "ao", Status.CONVERGED, rho, b, A, np.zeros(1)),
                 spec=SCHEMES["proposed"])
    assert r.verified
    path = tmp_path / "good.h5"
    results_file.write_results(path, sc, [r])
    return path


def export(path: Path, out: Path) -> int:
    return app.main(["export", "--results", str(path), "--out", str(out), "--quiet"])


def designs_csv(out: Path) -> dict[str, str]:
    with (out / "designs.csv").open(encoding="utf-8") as fh:
        return next(csv.DictReader(fh))


def test_tampered_design_is_reported_failed_whatever_its_flag(verified_file: Path,
                                                              tmp_path: Path) -> None:
    assert export(verified_file, tmp_path / "ok") == 0
    good = float(designs_csv(tmp_path / "ok")["avg_secrecy_rate_bps_hz"])
    with h5py.File(verified_file, "r+") as f:
        g = f["solutions/proposed/ao"]
        g["b"][...] = g["b"][()] * 100.0                  # 40000 W against a 1 W budget
        g.attrs["avg_secrecy_rate_bps_hz"] = 99.0
    assert export(verified_file, tmp_path / "bad") == 1
    row = designs_csv(tmp_path / "bad")
    assert row["verified"] == "0" and row["status"] == "failed"
    assert float(row["avg_secrecy_rate_bps_hz"]) not in (99.0, good)   # recomputed
    assert "power" in row["message"]


@pytest.mark.filterwarnings("error::RuntimeWarning")   # the table shows inf, not a warning
def test_random_bytes_in_a_design_fail_verification(verified_file: Path,
                                                    tmp_path: Path) -> None:
    with h5py.File(verified_file, "r+") as f:
        ds = f["solutions/proposed/ao/A_s"]
        raw = np.random.default_rng(0).integers(0, 256, ds.size * 16, dtype=np.uint8)
        ds[...] = raw.view(np.complex128).reshape(ds.shape)
    assert export(verified_file, tmp_path / "out") == 1
    assert designs_csv(tmp_path / "out")["verified"] == "0"


def test_wrong_shapes_and_links_exit_2_and_leave_nothing(verified_file: Path, tmp_path: Path,
                                                         capsys) -> None:
    with h5py.File(verified_file, "r+") as f:
        del f["solutions/proposed/ao/b"]
        f["solutions/proposed/ao/b"] = np.zeros((3, 4), complex)
    out = tmp_path / "out"
    assert export(verified_file, out) == 2
    assert "shape" in one_error_line(capsys.readouterr().err)
    assert not out.exists()
    assert app.main(["figures", "--results", str(verified_file), "--out", str(out)]) == 2
    assert not out.exists()
    linked = tmp_path / "linked.h5"
    results_file.write_results(linked, TINY, [])
    with h5py.File(linked, "r+") as f:
        f["solutions/evil"] = h5py.ExternalLink(str(verified_file), "/solutions/proposed")
    with pytest.raises(ResultsFileError, match="external link"):
        results_file.read_results(linked)


def test_failure_while_writing_leaves_no_partial_folder(verified_file: Path, tmp_path: Path,
                                                        monkeypatch, capsys) -> None:
    from nlp_isac.cli.commands import export as export_cmd

    real = export_cmd.write_csv
    calls = []

    def fail_second(path, header, rows):
        calls.append(path.name)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(path, header, rows)

    monkeypatch.setattr(export_cmd, "write_csv", fail_second)
    out = tmp_path / "out"
    assert export(verified_file, out) == 1
    assert "No space left" in one_error_line(capsys.readouterr().err)
    assert not out.exists()
    out.mkdir()
    (out / "keep.txt").write_text("x", encoding="utf-8")
    calls.clear()
    assert export(verified_file, out) == 1
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


def test_sweep_file_with_garbage_status_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "s.h5"
    cfg = SweepConfig(antennas=(2,), runs=2, seed=0, base=TINY, schemes=("mrt",))
    sweep_file.write_sweep(path, SweepData.empty(cfg))
    with h5py.File(path, "r+") as f:
        f["sweep/status"][0, 0, 0] = "done!!"
        f["sweep/avg_secrecy_rate_bps_hz"][0, 0, 0] = 250002.94
    with pytest.raises(ResultsFileError, match="unknown values"):
        sweep_file.read_sweep(path)
    with h5py.File(path, "r+") as f:
        f["sweep/status"][0, 0, 0] = "not_run"
    with pytest.raises(ResultsFileError, match="not solved"):
        sweep_file.read_sweep(path)


@pytest.mark.parametrize("dpi", ["0", "100000"])
def test_dpi_is_bounded(verified_file: Path, tmp_path: Path, dpi: str, capsys) -> None:
    assert app.main(["figures", "--results", str(verified_file), "--out",
                     str(tmp_path / "f"), "--dpi", dpi]) == 2
    assert "--dpi" in one_error_line(capsys.readouterr().err)
