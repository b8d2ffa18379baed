"""Nothing lost and nothing false, the files and processes: no output overwrites a file that
is not the toolkit's, appends are locked and keep verified designs, writes are staged and
leave nothing behind, reads bound what they allocate, and every problem is one line."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from nlp_isac.cli import app as cli
from nlp_isac.core.errors import ResultsFileError
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.io import h5, results_file

REPO = Path(__file__).resolve().parents[1]
TINY = Scenario(slots=6, antennas=2)


def design(sc: Scenario, scheme: str = "mrt", method: str = "ao", *, verified: bool = True,
           value: float = 1.0) -> Result:
    """A stored design of ``sc`` (arrays of the right shapes; only storage is tested)."""
    N, M = sc.slots, sc.antennas
    rho = np.linspace(sc.start_m, sc.end_m, N)
    return Result(scheme=scheme, method=method,
                  status=Status.CONVERGED if verified else Status.FAILED,
                  trajectory_m=rho, b=np.full((N, M), 0.01 + 0j),
                  A_s=np.zeros((N, M, M), complex), objective_history=np.array([0.0, value]),
                  stats={"solve_time_s": 0.1, "iterations": 1, "solver": "test"},
                  verified=verified, message="" if verified else "failed on purpose",
                  objective=value, secrecy_rate_bps_hz=np.full(N, value))


def error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("nlp-isac: error: "), err
    assert "Traceback" not in err
    return lines[0]


# --------------------------------------------------------------------------- staged writes
def test_an_interrupted_write_leaves_no_temporary_file(tmp_path: Path, monkeypatch) -> None:
    target = tmp_path / "r.h5"
    target.write_bytes(b"old")

    def interrupted(fd: int, data: memoryview) -> int:
        os.write(fd, data[:10])
        raise KeyboardInterrupt

    monkeypatch.setattr(h5, "_os_write", interrupted)
    with pytest.raises(KeyboardInterrupt):
        h5.write_bytes_atomic(target, b"x" * 1000)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.h5"]
    assert target.read_bytes() == b"old"


# --------------------------------------------------------------------------- bounded input
@pytest.mark.parametrize("antennas", ["1:300", "4:1000000", "1:60000", "4,6,...,2000000",
                                      ",".join(["4"] * 100000)])
def test_a_huge_antenna_list_is_refused_at_once(antennas: str, tmp_path: Path,
                                                capsys) -> None:
    import time

    t0 = time.perf_counter()
    code = cli.main(["sweep", "--antennas", antennas, "--runs", "1",
                     "--out", str(tmp_path / "s.h5")])
    assert time.perf_counter() - t0 < 5.0  # measured: 45 s and a hang before the bound
    assert code == 2
    line = error_line(capsys)
    assert "--antennas" in line and "at most 256" in line


def test_repeated_antennas_are_found_in_linear_time() -> None:
    import time

    from nlp_isac.core.errors import ScenarioError
    from nlp_isac.study.data import SweepConfig

    t0 = time.perf_counter()
    with pytest.raises(ScenarioError, match=r"repeats \[4\]"):
        SweepConfig(antennas=(4,) * 30000 + (5,), runs=1).validate()
    assert time.perf_counter() - t0 < 2.0  # quadratic: ~10 s


def nlp_isac(*args: str, cwd: Path, timeout: float = 120,
             env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """The command line in a fresh process (as ``nlp-isac`` would)."""
    code = "import sys; from nlp_isac.cli.app import main; sys.exit(main())"
    base = {"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", "MPLBACKEND": "Agg",
            "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, env={**base, **(env or {})})


@pytest.mark.parametrize("flag", ["--scenario", "--results"])
def test_a_fifo_as_input_is_refused_not_waited_on(flag: str, tmp_path: Path) -> None:
    fifo = tmp_path / "in.fifo"
    os.mkfifo(fifo)
    args = (["run", "--scenario", str(fifo), "--out", str(tmp_path / "r.h5")]
            if flag == "--scenario" else
            ["export", "--results", str(fifo), "--out", str(tmp_path / "csv")])
    proc = nlp_isac(*args, cwd=tmp_path, timeout=60)  # blocked forever before the check
    assert proc.returncode == 2, proc.stderr
    assert "FIFO" in proc.stderr and "Traceback" not in proc.stderr


# --------------------------------------------------------------------------- tracebacks
@pytest.fixture(scope="module")
def solved() -> Result:
    """The verified ``mrt/ao`` design of `TINY` (solved once, under a second)."""
    from nlp_isac.methods import api

    r = api.solve(TINY, "mrt", "ao")
    assert r.verified
    return r


@pytest.fixture
def results_h5(tmp_path: Path, solved: Result) -> Path:
    """A results file of `TINY` with its verified ``mrt/ao`` design."""
    path = tmp_path / "r.h5"
    results_file.write_results(path, TINY, [solved])
    return path


def test_a_file_name_too_long_is_one_line(results_h5: Path, tmp_path: Path, capsys) -> None:
    code = cli.main(["export", "--results", str(results_h5), "--out",
                     str(tmp_path / ("x" * 300))])
    assert code == 2
    assert "too long" in error_line(capsys)


def test_pgf_without_tex_is_refused_before_reading(results_h5: Path, tmp_path: Path,
                                                   monkeypatch, capsys) -> None:
    import shutil

    monkeypatch.setattr(shutil, "which", lambda name, *a, **k: None)
    code = cli.main(["figures", "--results", str(results_h5), "--out", str(tmp_path / "f"),
                     "--formats", "png,pgf"])
    assert code == 2
    assert "--formats" in error_line(capsys)
    assert not (tmp_path / "f").exists()


def test_a_bogus_matplotlib_backend_does_not_stop_figures(results_h5: Path,
                                                          tmp_path: Path) -> None:
    proc = nlp_isac("figures", "--results", str(results_h5), "--out", str(tmp_path / "f"),
                    "--formats", "png", "--slot", "2", cwd=tmp_path,
                    env={"MPLBACKEND": "bogus"})
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert (tmp_path / "f" / "convergence.png").stat().st_size > 1000


@pytest.mark.parametrize("command", [["options"], ["export", "--results", "{h5}", "--out",
                                                   "{csv}"]])
def test_a_closed_pipe_ends_quietly(command: list[str], results_h5: Path,
                                    tmp_path: Path) -> None:
    args = [a.format(h5=results_h5, csv=tmp_path / "csv") for a in command]
    code = "import sys; from nlp_isac.cli.app import main; sys.exit(main())"
    env = {"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", "MPLBACKEND": "Agg"}
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the first line (as `| head -0`)
    proc = subprocess.run([sys.executable, "-c", code, *args], stdout=write_end,
                          stderr=subprocess.PIPE, text=True, timeout=120, env=env)
    os.close(write_end)
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr
    assert proc.returncode in (0, 1), proc.stderr


def test_non_numeric_stats_are_refused_on_reading(results_h5: Path, tmp_path: Path,
                                                  capsys) -> None:
    with h5py.File(results_h5, "a") as f:
        f["solutions/mrt/ao"].attrs["stats_json"] = '{"solve_time_s": "slow"}'
    with pytest.raises(ResultsFileError, match="solve_time_s"):
        results_file.read_results(results_h5)
    assert cli.main(["export", "--results", str(results_h5), "--out",
                     str(tmp_path / "csv")]) == 2
    assert "stats_json" in error_line(capsys)


# --------------------------------------------------------------------------- bounded reads
def _declare_huge(path: Path, where: str, shape: tuple[int, ...], dtype: str = "f8") -> None:
    """Replace dataset ``where`` by one that declares ``shape`` (chunked, nothing stored:
    the file stays small)."""
    with h5py.File(path, "a") as f:
        del f[where]
        f.create_dataset(where, shape=shape, dtype=dtype, chunks=(1024,) * len(shape))


def test_a_huge_declared_history_is_refused_before_reading(results_h5: Path, tmp_path: Path,
                                                           capsys) -> None:
    _declare_huge(results_h5, "solutions/mrt/ao/objective_history", (10**11,))
    assert results_h5.stat().st_size < 1 << 20
    with pytest.raises(ResultsFileError, match="objective_history"):
        results_file.read_results(results_h5)
    assert cli.main(["export", "--results", str(results_h5), "--out",
                     str(tmp_path / "csv")]) == 2
    assert "objective_history" in error_line(capsys)


def test_a_huge_declared_node_table_is_refused_before_reading(results_h5: Path) -> None:
    _declare_huge(results_h5, "positions_m", (10**6, 10**5))
    with pytest.raises(ResultsFileError, match="positions_m"):
        results_file.read_results(results_h5)


def test_a_huge_declared_sweep_array_is_refused_before_reading(tmp_path: Path) -> None:
    from nlp_isac.study import sweep_file
    from nlp_isac.study.data import SweepConfig, SweepData

    cfg = SweepConfig(antennas=(2,), runs=1, schemes=("mrt",), base=TINY)
    path = tmp_path / "s.h5"
    sweep_file.write_sweep(path, SweepData.empty(cfg))
    sweep_file.read_sweep(path)
    for name, shape in (("antennas", (10**11,)), ("avg_secrecy_rate_bps_hz",
                                                  (10**4, 10**4, 10**4))):
        broken = tmp_path / f"{name}.h5"
        broken.write_bytes(path.read_bytes())
        _declare_huge(broken, f"sweep/{name}", shape, "i8" if name == "antennas" else "f8")
        with pytest.raises(ResultsFileError, match=name):
            sweep_file.read_sweep(broken)


# --------------------------------------------------------------------------- output folders
def test_export_never_overwrites_its_input_even_with_force(results_h5: Path, tmp_path: Path,
                                                           capsys) -> None:
    d = tmp_path / "d"
    d.mkdir()
    own = d / "designs.csv"
    own.write_bytes(results_h5.read_bytes())
    for force in ([], ["--force"]):
        assert cli.main(["export", "--results", str(own), "--out", str(d), *force]) == 2
        assert "input" in error_line(capsys)
        assert own.read_bytes() == results_h5.read_bytes()
    assert sorted(p.name for p in d.iterdir()) == ["designs.csv"]


@pytest.mark.parametrize("command,name", [("export", "scenario.toml"),
                                          ("figures", "convergence.png")])
def test_a_users_file_in_the_output_folder_is_kept(command: str, name: str, results_h5: Path,
                                                   tmp_path: Path, capsys) -> None:
    d = tmp_path / "d"
    d.mkdir()
    (d / name).write_text("the user's own", encoding="utf-8")
    extra = ["--formats", "png", "--slot", "2"] if command == "figures" else []
    assert cli.main([command, "--results", str(results_h5), "--out", str(d), *extra]) == 2
    assert "--force" in error_line(capsys)
    assert (d / name).read_text(encoding="utf-8") == "the user's own"
    # a second run over the toolkit's own files needs no --force; a changed file does
    assert cli.main([command, "--results", str(results_h5), "--out", str(d), *extra,
                     "--force"]) == 0
    assert (d / name).read_bytes() != b"the user's own"
    capsys.readouterr()
    assert cli.main([command, "--results", str(results_h5), "--out", str(d), *extra]) == 0
    (d / name).write_text("edited", encoding="utf-8")
    assert cli.main([command, "--results", str(results_h5), "--out", str(d), *extra]) == 2
    assert (d / name).read_text(encoding="utf-8") == "edited"


def test_reproduce_refuses_a_users_file_before_solving(tmp_path: Path, monkeypatch,
                                                       capsys) -> None:
    from nlp_isac.cli.commands import reproduce

    (tmp_path / "figures").mkdir()
    (tmp_path / "figures" / "power.png").write_bytes(b"mine")
    monkeypatch.setattr(reproduce, "paper_results", lambda *a, **k: pytest.fail("solved"))
    assert cli.main(["reproduce", "--quick", "--out", str(tmp_path)]) == 2
    assert "power.png" in error_line(capsys)
    assert (tmp_path / "figures" / "power.png").read_bytes() == b"mine"


def test_an_interrupted_figure_leaves_no_partial_file(tmp_path: Path, monkeypatch) -> None:
    import matplotlib.figure

    from nlp_isac.report import plots

    fig = matplotlib.figure.Figure()
    fig.add_subplot().plot([0, 1], [1, 0])
    plots.save_figure(fig, tmp_path, "f", formats=("pdf",))
    good = (tmp_path / "f.pdf").read_bytes()
    real = matplotlib.figure.Figure.savefig

    def interrupted(self, fname, **kw):
        real(self, fname, **kw)
        with open(fname, "r+b") as fh:  # the drawing stopped half-way (Ctrl-C while writing)
            fh.truncate(100)
        raise KeyboardInterrupt

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", interrupted)
    with pytest.raises(KeyboardInterrupt):
        plots.save_figure(fig, tmp_path, "f", formats=("pdf",))
    with pytest.raises(KeyboardInterrupt):
        plots.save_figure(fig, tmp_path, "g", formats=("pdf",))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.pdf"]
    assert (tmp_path / "f.pdf").read_bytes() == good and good.rstrip().endswith(b"%%EOF")


def test_a_killed_writers_staging_folder_is_removed_by_the_next_run(results_h5: Path,
                                                                    tmp_path: Path) -> None:
    d = tmp_path / "figs"
    d.mkdir()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    stale = d / f".nlp_isac-staging-{int(dead.stdout)}"  # that process has ended
    stale.mkdir()
    (stale / "power.pdf").write_bytes(b"%PDF-1.4 truncated")
    stale_file = d / f".power.pdf.{int(dead.stdout)}.0123abcd.tmp"  # a killed save_figure
    stale_file.write_bytes(b"%PDF-1.4 truncated")
    users = d / ".notes.1.tmp"  # not a staged file's name: kept
    users.write_bytes(b"mine")
    assert cli.main(["figures", "--results", str(results_h5), "--out", str(d), "--formats",
                     "png", "--slot", "2"]) == 0
    assert not stale.exists() and not stale_file.exists() and users.exists()
    assert not any(p.name.startswith(".nlp_isac-staging") for p in d.iterdir())


# --------------------------------------------------------------------------- appends
def test_a_failed_design_does_not_replace_a_verified_one(results_h5: Path, solved: Result,
                                                         caplog) -> None:
    failed = design(TINY, "mrt", "ao", verified=False, value=0.0)
    results_file.write_results(results_h5, TINY, [failed], mode="a")
    _, stored = results_file.read_results(results_h5)
    assert stored[("mrt", "ao")].verified
    assert stored[("mrt", "ao")].objective == solved.objective
    assert "kept the verified mrt/ao" in caplog.text
    results_file.write_results(results_h5, TINY, [failed], mode="a", keep_verified=False)
    _, stored = results_file.read_results(results_h5)
    assert not stored[("mrt", "ao")].verified  # --append --force: replaced


def test_run_append_keeps_the_verified_design_unless_forced(results_h5: Path, monkeypatch,
                                                            tmp_path: Path, capsys) -> None:
    from nlp_isac.methods import api

    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY.to_toml(), encoding="utf-8")
    failed = design(TINY, "mrt", "ao", verified=False, value=0.0)
    monkeypatch.setattr(api, "solve_schemes", lambda *a, **k: {"mrt": failed})
    args = ["run", "--scenario", str(toml), "--schemes", "mrt", "--out", str(results_h5),
            "--append", "-q"]
    assert cli.main(args) == 1
    assert "kept the verified mrt/ao" in capsys.readouterr().err
    assert results_file.read_results(results_h5)[1][("mrt", "ao")].verified
    assert cli.main([*args, "--force"]) == 1
    assert not results_file.read_results(results_h5)[1][("mrt", "ao")].verified


def test_append_onto_a_corrupt_design_fails_before_solving(results_h5: Path, monkeypatch,
                                                           tmp_path: Path, capsys) -> None:
    from nlp_isac.methods import api

    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY.to_toml(), encoding="utf-8")
    with h5py.File(results_h5, "a") as f:
        del f["solutions/mrt/ao/b"]
    monkeypatch.setattr(api, "solve_schemes", lambda *a, **k: pytest.fail("solved"))
    assert cli.main(["run", "--scenario", str(toml), "--schemes", "proposed", "--out",
                     str(results_h5), "--append"]) == 2
    assert "solutions/mrt/ao/b" in error_line(capsys)


APPENDER = """
import sys, time
from pathlib import Path
sys.path[:0] = [{repo!r}, {tests!r}]
from nlp_isac.io import h5, results_file
from test_trust_files import TINY, design
path, scheme, hook = Path(sys.argv[1]), sys.argv[2], sys.argv[3:]
children = []
if hook:  # hold the file between its read and its write until the other appender ran
    real = h5.write_bytes_atomic
    def slow(*a, **k):
        marker, other = Path(hook[0]), hook[1:]
        import subprocess
        child = subprocess.Popen([sys.executable, __file__, str(path), *other])
        children.append(child)
        while not marker.exists():  # the other appender is about to take the lock
            time.sleep(0.01)
        try:  # unlocked, it writes and exits at once; locked, it waits for this write
            child.wait(timeout=5)
        except subprocess.TimeoutExpired:
            pass
        real(*a, **k)
    h5.write_bytes_atomic = slow
else:
    Path(str(path) + ".started").touch()
results_file.write_results(path, TINY, [design(TINY, scheme)], mode="a")
assert all(child.wait(timeout=120) == 0 for child in children)
"""


def test_two_concurrent_appends_keep_both_designs(tmp_path: Path) -> None:
    path = tmp_path / "r.h5"
    results_file.write_results(path, TINY, [design(TINY, "proposed")])
    script = tmp_path / "appender.py"
    import nlp_isac

    script.write_text(APPENDER.format(repo=str(Path(nlp_isac.__file__).parents[1]),
                                      tests=str(Path(__file__).resolve().parent)),
                      encoding="utf-8")
    marker = Path(str(path) + ".started")
    proc = subprocess.run([sys.executable, str(script), str(path), "mrt", str(marker),
                           "no_sensing_security"], capture_output=True, text=True, timeout=300,
                          env={"PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr
    _, stored = results_file.read_results(path)
    assert sorted(stored) == [("mrt", "ao"), ("no_sensing_security", "ao"), ("proposed", "ao")]
    assert not list(tmp_path.glob(".*.lock")) and not list(tmp_path.glob(".*.tmp"))


# --------------------------------------------------------------------------- messages
HOLDER = """
import sys, h5py
f = h5py.File(sys.argv[1], "a")  # an HDF5 writer keeps the file open (and locked)
print("open", flush=True)
sys.stdin.read()
"""


@pytest.mark.parametrize("command", ["export", "figures", "run"])
def test_a_file_held_by_another_writer_is_called_busy_not_corrupt(
        command: str, results_h5: Path, tmp_path: Path, capsys) -> None:
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(results_h5)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "open"
        if command == "run":
            toml = tmp_path / "tiny.toml"
            toml.write_text(TINY.to_toml(), encoding="utf-8")
            args = ["run", "--scenario", str(toml), "--schemes", "mrt", "--out",
                    str(results_h5), "--append"]
        else:
            args = [command, "--results", str(results_h5), "--out", str(tmp_path / "o")]
        assert cli.main(args) == 2
        line = error_line(capsys)
    finally:
        holder.communicate("", timeout=60)
    assert "another program" in line
    assert "corrupt" not in line and "delete" not in line


def test_solver_output_goes_to_stderr_and_json_stays_valid(tmp_path: Path, monkeypatch,
                                                           capfd, solved: Result) -> None:
    import json

    from nlp_isac.methods import api

    def chatty(*a, **k):  # as IPOPT (C code, fd 1) and cvxpy (Python print) write their logs
        os.write(1, b"This is Ipopt version 3.14\n")
        print("CVXPY v1.5 verbose", flush=True)
        return {"mrt": solved}

    monkeypatch.setattr(api, "solve_schemes", chatty)
    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY.to_toml(), encoding="utf-8")
    assert cli.main(["run", "--scenario", str(toml), "--schemes", "mrt", "--out",
                     str(tmp_path / "r.h5"), "--json"]) == 0
    out, err = capfd.readouterr()
    doc = json.loads(out)  # the whole of stdout is one JSON document
    assert doc["all_verified"] is True
    assert "Ipopt" in err and "CVXPY" in err
