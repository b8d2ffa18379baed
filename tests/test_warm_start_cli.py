"""``--warm-start FILE`` on run and compare: each scheme starts from the file's verified design
(re-verified on reading), shapes are checked before any solve, and the file is never the
output."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from test_cli import one_error_line

from nlp_isac.cli import app
from nlp_isac.core.scenario import Scenario
from nlp_isac.io import results_file

SC = Scenario(slots=6, antennas=4)
ONE = json.dumps({"ao": {"max_outer": 1}})


@pytest.fixture(scope="module")
def stored(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, float]:
    d = tmp_path_factory.mktemp("warm")
    toml = d / "s.toml"
    toml.write_text(SC.to_toml(), encoding="utf-8")
    path = d / "full.h5"
    assert app.main(["run", "--scenario", str(toml), "--out", str(path), "--schemes",
                     "proposed", "-q"]) == 0
    _, res = results_file.read_results(path)
    assert res[("proposed", "ao")].verified
    return toml, path, res[("proposed", "ao")].objective


def _objective(path: Path, method: str = "ao") -> float:
    _, res = results_file.read_results(path)
    r = res[("proposed", method)]
    assert r.verified
    return r.objective


@pytest.mark.parametrize("command", ["run", "compare"])
def test_one_outer_iteration_from_a_stored_design_keeps_its_value(
        stored: tuple[Path, Path, float], tmp_path: Path, command: str) -> None:
    """The AO never goes below a verified start, so one outer iteration from the stored
    converged design is at least its value, while one cold outer iteration is well below:
    the start is used."""
    toml, path, full = stored
    flag = "--method" if command == "run" else "--methods"
    base = [command, "--scenario", str(toml), flag, "ao", "--schemes", "proposed",
            "--options", ONE, "-q"]
    cold = tmp_path / "cold.h5"
    assert app.main([*base, "--out", str(cold)]) == 0
    warm = tmp_path / "warm.h5"
    assert app.main([*base, "--out", str(warm), "--warm-start", str(path)]) == 0
    assert _objective(cold) < full - 1e-3         # one cold iteration does not get there
    assert _objective(warm) >= full - 1e-9        # 1e-9: the verifier's recomputation


def test_other_shapes_and_the_output_itself_are_refused_before_any_solve(
        stored: tuple[Path, Path, float], tmp_path: Path, capsys) -> None:
    toml, path, _ = stored
    other = tmp_path / "n7.toml"
    other.write_text(Scenario(slots=7, antennas=4).to_toml(), encoding="utf-8")
    out = tmp_path / "x.h5"
    assert app.main(["run", "--scenario", str(other), "--out", str(out), "--warm-start",
                     str(path)]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "--warm-start" in line and "(6, 1, 4)" in line and "(7, 1, 4)" in line
    assert not out.exists()
    before = path.read_bytes()
    assert app.main(["run", "--scenario", str(toml), "--out", str(path), "--warm-start",
                     str(path), "--force"]) == 2
    assert "input file" in one_error_line(capsys.readouterr().err)
    assert path.read_bytes() == before
    assert app.main(["run", "--scenario", str(toml), "--out", str(out), "--warm-start",
                     str(tmp_path / "missing.h5")]) == 2
    assert not out.exists()


def test_the_same_methods_design_first_else_the_best_verified(tmp_path: Path) -> None:
    """`common.warm_starts`: per scheme the verified design of the run's method, else the best
    verified one; a failed design (NaN objective after verification) is never chosen."""
    from dataclasses import replace

    from nlp_isac.cli.commands import common
    from nlp_isac.core.result import Status
    from nlp_isac.methods import api

    ao = api.solve(SC, "proposed", "ao")
    joint = api.solve(SC, "proposed", "joint_nlp")
    broken = replace(api.solve(SC, "mrt", "ao"), method="joint_nlp", status=Status.FAILED,
                     A_s=ao.A_s * 50.0)   # far above the power budget: fails the verifier
    assert ao.verified and joint.verified and joint.objective > ao.objective
    path = results_file.write_results(tmp_path / "two.h5", SC, [ao, joint, broken])
    assert common.warm_starts(path, SC, "ao")["proposed"].method == "ao"
    assert common.warm_starts(path, SC, "joint_nlp")["proposed"].method == "joint_nlp"
    assert common.warm_starts(path, SC, "ao_ipopt")["proposed"].method == "joint_nlp"  # best
    assert "mrt" not in common.warm_starts(path, SC, "joint_nlp")     # its only design failed
