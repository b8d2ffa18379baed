"""End-to-end command line: exit codes 0 (verified), 1 (a result failed), 2 (bad input, one
line, before any solve), through a real ``nlp-isac`` process and in-process."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from nlp_isac.cli import app
from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.result import Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.io import results_file
from nlp_isac.steps import sdr
from nlp_isac.study.data import SweepConfig

REPO = Path(__file__).resolve().parents[1]
TINY = Scenario(slots=6)


def nlp_isac(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run the command line in a fresh process (as ``nlp-isac`` would)."""
    code = "import sys; from nlp_isac.cli.app import main; sys.exit(main())"
    return subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300,
                          env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin",
                               "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"})


@pytest.fixture
def tiny_toml(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY.to_toml(), encoding="utf-8")
    return path


def one_error_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("nlp-isac: error: "), stderr
    assert "Traceback" not in stderr
    return lines[0]


def test_run_exit_0_writes_a_verified_file(tmp_path: Path, tiny_toml: Path) -> None:
    out = tmp_path / "r.h5"
    p = nlp_isac("run", "--scenario", str(tiny_toml), "--schemes", "straight_flight",
                 "--out", str(out), "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "straight_flight" in p.stdout and "yes" in p.stdout
    sc, results = results_file.read_results(out)
    assert sc == TINY
    assert results[("straight_flight", "ao")].verified
    assert list(tmp_path.glob("*.tmp*")) == []


@pytest.mark.parametrize(("args", "field"), [
    (("run", "--schemes", "propsed"), "--schemes"),
    (("run", "--method", "nope"), "--method:"),  # the flag it was given, not --methods
    (("run", "--scenario", "missing.toml"), "--scenario"),
    (("sweep", "--antennas", "2", "--runs", "1", "--out", "s.h5", "--options",
      json.dumps({"ipopt": {"output_file": "victim.txt"}})), "--options"),
])
def test_bad_input_exit_2_one_line(tmp_path: Path, args: tuple[str, ...], field: str,
                                   monkeypatch, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "victim.txt").write_text("keep me", encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    assert app.main(list(args)) == 2
    assert field in one_error_line(capsys.readouterr().err)
    assert (tmp_path / "victim.txt").read_text(encoding="utf-8") == "keep me"
    assert not (tmp_path / "results.h5").exists() and not (tmp_path / "s.h5").exists()


def test_exit_2_from_a_real_process(tmp_path: Path) -> None:
    (tmp_path / "s.toml").write_text("gamma_t = 5e-324\n", encoding="utf-8")
    p = nlp_isac("run", "--scenario", "s.toml", cwd=tmp_path)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert "gamma_t" in one_error_line(p.stderr)
    assert p.stdout == "" and not (tmp_path / "results.h5").exists()


@pytest.mark.parametrize(("text", "field"), [
    (b"p_max_w = 1e300\n", "p_max_w"),
    (b"gamma_t = 5e-324\n", "gamma_t"),
    (b"slots = 99999999999999999999\n", "slots"),
    (b"slots = 2000\n", "slots"),
    (b"antennas = 2000\n", "antennas"),
    (b"start_m = {x = 300.0, y = 400.0}\n", "start_m"),
    ("# \u00dcberflug\nslots = 8\n".encode("latin-1"), "--scenario"),
    (b"a = " + b"[" * 5000 + b"]" * 5000 + b"\n", "scenario"),
])
def test_hostile_scenarios_exit_2_in_process(tmp_path: Path, text: bytes, field: str,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "s.toml"
    path.write_bytes(text)
    code = app.main(["run", "--scenario", str(path), "--out", str(tmp_path / "r.h5"),
                     "--quiet"])
    assert code == 2
    line = one_error_line(capsys.readouterr().err)
    assert field in line and len(line) < 400


def test_a_failed_result_exits_1(tmp_path: Path, tiny_toml: Path, monkeypatch,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    """Both conic solvers fail on every subproblem: the result is reported, not verified."""
    monkeypatch.setattr(sdr.SdrProblem, "solve",
                        lambda self, solver, opts: (Status.SOLVER_ERROR, None, None, 0.0))
    out = tmp_path / "r.h5"
    code = app.main(["run", "--scenario", str(tiny_toml), "--schemes", "straight_flight",
                     "--out", str(out), "--quiet"])
    assert code == 1
    text = capsys.readouterr().out
    assert "NO" in text and "reason:" in text
    _, results = results_file.read_results(out)
    assert not results[("straight_flight", "ao")].verified


@pytest.mark.parametrize(("args", "field", "text"), [
    (("--seed", str(2**128)), "--seed", "2**63 - 1"),
    (("--seed", "-1"), "--seed", "2**63 - 1"),
    (("--runs", "100000000"), "--runs", " h on one worker"),
    (("--antennas", "2000"), "antennas", "GB of memory"),
])
def test_sweep_flags_are_bounded(tmp_path: Path, monkeypatch, args: tuple[str, ...],
                                 field: str, text: str,
                                 capsys: pytest.CaptureFixture[str]) -> None:

    monkeypatch.chdir(tmp_path)
    cfg = {"--seed": "seed", "--runs": "runs", "--antennas": "antennas"}[args[0]]
    value = (int(args[1]),) if cfg == "antennas" else int(args[1])
    with pytest.raises(ScenarioError):       # the check itself (fails fast if it is gone)
        SweepConfig(**{cfg: value}).validate()
    base = {"--seed": "1", "--runs": "1", "--antennas": "2"}
    base.update(dict(zip(args[::2], args[1::2], strict=True)))
    argv = ["sweep", "--out", "s.h5", *[x for kv in base.items() for x in kv]]
    assert app.main(argv) == 2
    line = one_error_line(capsys.readouterr().err)
    assert field in line and text in line and len(line) < 300
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("flag", ["--schemes", "--method"])
def test_huge_flag_values_are_cut_in_the_message(flag: str, capsys) -> None:
    assert app.main(["run", flag, "x" * 10_000, "--quiet"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert len(line) < 400 and "[...]" in line


#: What a usage text, the options' list and an input error must not wait for.
HEAVY = ("cvxpy", "casadi", "dask", "matplotlib", "xarray")
_LOADED = ("import json, runpy, sys\n"
           "sys.argv = ['nlp-isac', *sys.argv[1:]]\n"
           "try:\n"
           "    runpy.run_module('nlp_isac', run_name='__main__', alter_sys=True)\n"
           "except SystemExit as exc:\n"
           "    code = exc.code\n"
           "print('LOADED ' + json.dumps([code, sorted(m for m in sys.modules if '.' not in m)]),"
           " file=sys.stderr)\n")


def loaded_modules(*args: str, cwd: Path) -> tuple[int, set[str], str]:
    """(exit code, top-level modules imported, stderr) of ``python -m nlp_isac ARGS`` in a
    fresh interpreter."""
    p = subprocess.run([sys.executable, "-c", _LOADED, *args], cwd=cwd, capture_output=True,
                       text=True, timeout=300, env={"PYTHONPATH": str(REPO),
                                                    "PATH": "/usr/bin:/bin"})
    marker = [ln for ln in p.stderr.splitlines() if ln.startswith("LOADED ")]
    assert marker, p.stderr
    code, mods = json.loads(marker[-1][len("LOADED "):])
    return int(code or 0), set(mods), p.stderr


@pytest.mark.parametrize(("args", "code"), [
    (("--help",), 0),
    (("run", "--help"), 0),
    (("figures", "--help"), 0),
    (("reproduce", "--help"), 0),
    (("options",), 0),
    (("options", "joint_nlp"), 0),
    (("options", "joint_nlpp"), 2),
    (("run", "--method", "nope"), 2),
    (("run", "--schemes", "propsed"), 2),
    (("run", "--options", "{not json"), 2),
    (("run", "--options", '{"ao": {"max_outerr": 3}}'), 2),
    (("run", "--scenario", "bad.toml"), 2),
    (("compare", "--methods", "ao,nope"), 2),
])
def test_usage_options_and_input_errors_load_no_solver(tmp_path: Path, args: tuple[str, ...],
                                                        code: int) -> None:
    """``--help``, ``COMMAND --help``, ``options`` and input errors (a bad TOML value, an
    unknown scheme or method, bad ``--options``) answer without importing cvxpy, casadi,
    dask, matplotlib or xarray (seconds of imports); ``--help`` without numpy either."""
    (tmp_path / "bad.toml").write_text("antennas = \"four\"\n", encoding="utf-8")
    got, mods, err = loaded_modules(*args, cwd=tmp_path)
    assert got == code, err
    assert not mods & set(HEAVY), (args, sorted(mods & set(HEAVY)))
    if args == ("--help",):
        assert "numpy" not in mods, "nlp-isac --help imported numpy"
    assert not (tmp_path / "results.h5").exists()


def test_a_run_does_load_the_solver(tmp_path: Path, tiny_toml: Path) -> None:
    """The check above can fail: a real solve through the same runner imports cvxpy."""
    code, mods, err = loaded_modules("run", "--scenario", str(tiny_toml), "--schemes",
                                     "straight_flight", "--out", str(tmp_path / "r.h5"),
                                     "--quiet", cwd=tmp_path)
    assert code == 0, err
    assert "cvxpy" in mods
