"""What reaches a solver: IPOPT reads no options file of the working directory, and raw
IPOPT options and cvxpy keyword arguments pass only from the backends' allow-lists, checked
before any solve (exit 2 on the command line)."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import cvxpy as cp
import pytest

from nlp_isac.backends import allow, conic, ipopt
from nlp_isac.cli import app as cli
from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.scenario import Scenario
from nlp_isac.methods import api, registry
from nlp_isac.methods.joint import build


def _hostile_cwd(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    victim = tmp_path / "victim.txt"
    work = tmp_path / "cwd"
    work.mkdir()
    (work / "ipopt.opt").write_text(f"output_file {victim}\nobj_scaling_factor -1\n"
                                    "max_iter 0\n")
    monkeypatch.chdir(work)
    return victim


def test_ipopt_reads_no_options_file_of_the_working_directory(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A tiny NLP built by the backend, min (x - 1)^2: with the hostile ipopt.opt read, IPOPT
    would write the victim file and maximize (or stop at iteration 0 at x = 0)."""
    victim = _hostile_cwd(tmp_path, monkeypatch)
    x = ca.SX.sym("x")
    solver = ipopt.nlpsol("toy", {"x": x, "f": (x - 1) ** 2}, ipopt.cache_key({}))
    out = solver(x0=0.0)
    assert float(out["x"]) == pytest.approx(1.0, abs=1e-6)
    assert ipopt.solve_stats(solver).status.value == "converged"
    assert not victim.exists()


def test_joint_nlp_ignores_a_hostile_ipopt_opt(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """The paper scenario's joint NLP in a directory holding ipopt.opt: the same design as in
    a clean directory (3.3010 vs 3.1043 when the file was read) and no file written."""
    sc = Scenario()
    clean = api.solve(sc, "proposed", "joint_nlp")
    victim = _hostile_cwd(tmp_path, monkeypatch)
    build._build.cache_clear()  # IPOPT reads an options file when its solver is built
    hostile = api.solve(sc, "proposed", "joint_nlp")
    assert not victim.exists()
    assert hostile.verified and clean.verified
    assert hostile.objective == pytest.approx(clean.objective, rel=1e-9)


@pytest.mark.parametrize("values, field, text", [
    ({"hsllib": "/tmp/lib.so", "linear_solver": "ma27"}, "options.ipopt.hsllib",
     "not an admitted option"),
    ({"pardisolib": "/tmp/lib.so"}, "options.ipopt.pardisolib", "not an admitted option"),
    ({"linear_solver": "ma27"}, "options.ipopt.linear_solver", "one of 'mumps'"),
    ({"output_file": "/tmp/x"}, "options.ipopt.output_file", "not an admitted option"),
    ({"option_file_name": "/tmp/x"}, "options.ipopt.option_file_name", "not an admitted"),
    ({"no_such_option": 1}, "options.ipopt.no_such_option", "not an admitted option"),
    ({"max_iter": -1}, "options.ipopt.max_iter", "must be in [0"),
    ({"max_iter": 2.5}, "options.ipopt.max_iter", "must be an integer"),
    ({"tol": float("nan")}, "options.ipopt.tol", "must be finite"),
    ({"obj_scaling_factor": -1}, "options.ipopt.obj_scaling_factor", "must be in (0"),
    ({"mu_strategy": "fast"}, "options.ipopt.mu_strategy", "one of 'monotone'"),
    ({"mu_strategy": "adaptive", "print_level": 13}, "options.ipopt.print_level", "[0, 12]"),
])
def test_raw_ipopt_options_pass_only_from_the_allow_list(values: dict, field: str,
                                                         text: str) -> None:
    with pytest.raises(ScenarioError) as info:
        allow.check_ipopt_options(values)
    assert info.value.field == field and text in str(info.value), str(info.value)
    with pytest.raises(ScenarioError):  # when the options are validated, before any solve
        registry.validate_options("joint_nlp", {"ipopt": values})
    with pytest.raises(ScenarioError):  # the one door to IPOPT refuses it too
        ipopt.raw_options(ipopt.IpoptOptions(values))


def test_admitted_raw_options_pass() -> None:
    good = {"mu_strategy": "adaptive", "max_iter": 50, "tol": 1e-9, "linear_solver": "mumps"}
    assert registry.validate_options("joint_nlp", {"ipopt": good})["ipopt"] == good
    assert registry.validate_options("ao", {"beamforming": {
        "solver": "scs", "solver_options": {"eps_abs": 1e-7, "max_iters": 5000}}})
    # every option the toolkit itself passes is admitted
    for name, d in conic.SOLVER_DEFAULTS.items():
        allow.check_conic_options(name, d["solver_options"])
    allow.check_conic_options("clarabel", conic.CLARABEL_RETRY_OPTIONS)
    allow.check_ipopt_options({k: v for k, v in ipopt.BASE_OPTIONS.items()})


@pytest.mark.parametrize("solver, kwargs, field, text", [
    ("clarabel", {"solver": "SCS"}, "solver_options.solver", "not an admitted option of Clar"),
    ("clarabel", {"no_such_kw": 1}, "solver_options.no_such_kw", "not an admitted option"),
    ("clarabel", {"verbose": True}, "solver_options.verbose", "not an admitted option"),
    ("clarabel", {"max_iter": -1}, "solver_options.max_iter", "must be in [1"),
    ("clarabel", {"warm_start": 1}, "solver_options.warm_start", "one of True, False"),
    ("scs", {"write_data_filename": "/tmp/x"}, "solver_options.write_data_filename",
     "not an admitted option of SCS"),
    ("scs", {"max_iter": 100}, "solver_options.max_iter", "did you mean 'max_iters'"),
    ("scs", {"eps_abs": float("inf")}, "solver_options.eps_abs", "must be finite"),
])
def test_cvxpy_keywords_pass_only_from_the_allow_list(solver: str, kwargs: dict, field: str,
                                                      text: str) -> None:
    with pytest.raises(ScenarioError):
        registry.validate_options("ao", {"beamforming": {"solver": solver,
                                                         "solver_options": kwargs}})
    with pytest.raises(ScenarioError) as info:
        allow.check_conic_options(solver, kwargs)
    assert info.value.field == f"options.beamforming.{field}", str(info.value)
    assert text in str(info.value), str(info.value)


@pytest.mark.parametrize("options", [
    '{"ipopt": {"no_such_option": 1}}', '{"ipopt": {"max_iter": -1}}',
    '{"beamforming": {"solver_options": {"no_such_kw": 1}}}',
    '{"beamforming": {"solver_options": {"solver": "SCS"}}}',
])
def test_bad_raw_options_exit_2_before_any_solve(options: str, tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch,
                                                 capsys: pytest.CaptureFixture) -> None:
    def forbidden(*args, **kwargs):
        raise AssertionError("a solver ran before the options were checked")

    monkeypatch.setattr(cp.Problem, "solve", forbidden)
    monkeypatch.setattr(ca, "nlpsol", forbidden)
    out = tmp_path / "r.h5"
    method = "ao" if "beamforming" in options else "ao_ipopt"
    code = cli.main(["run", "--schemes", "mrt", "--method", method, "--out", str(out), "-q",
                     "--options", options])
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "options." in err
    assert not out.exists()
