"""Typed, validated solver options (nlp_isac.core.options) and ``nlp-isac options``."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cvxpy as cp
import pytest

from nlp_isac.cli import app
from nlp_isac.core import options as opt
from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.scenario import Scenario
from nlp_isac.methods import api, registry
from nlp_isac.steps import trajectory_ipopt
from nlp_isac.study.data import SweepConfig

SC = Scenario(slots=6)


@pytest.fixture
def no_solve(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Every conic solve fails loudly: the options must be rejected before any."""
    calls: list[str] = []

    def forbidden(*args, **kwargs):
        calls.append("solve")
        raise AssertionError("a solver ran before the options were checked")

    monkeypatch.setattr(cp.Problem, "solve", forbidden)
    return calls


@pytest.mark.parametrize("options, field, texts", [
    ({"ao": {"max_outr": 1}}, "options.ao.max_outr", ["did you mean 'max_outer'"]),
    ({"aoo": {"max_outer": 1}}, "options.aoo", ["did you mean 'ao'", "unknown section"]),
    ({"beamforming": {"solvr": "scs"}}, "options.beamforming.solvr",
     ["did you mean 'solver'"]),
    ({"beamforming": {"solver": "clarabl"}}, "options.beamforming.solver",
     ["did you mean 'clarabel'", "choose from clarabel, scs"]),
    ({"ao": {"max_outer": 2.5}}, "options.ao.max_outer", ["must be an integer"]),
    ({"ao": {"max_outer": 3.0}}, "options.ao.max_outer", ["write 3"]),
    ({"ao": {"max_outer": -1}}, "options.ao.max_outer", [">= 0"]),
    ({"ao": {"patience": True}}, "options.ao.patience", ["must be an integer"]),
    ({"ao": {"tolerance": "small"}}, "options.ao.tolerance", ["must be a number"]),
    ({"ao": {"tolerance": float("nan")}}, "options.ao.tolerance", ["finite"]),
    ({"ao": {"time_limit_s": 0}}, "options.ao.time_limit_s", ["> 0"]),
    ({"beamforming": {"subspace": 1}}, "options.beamforming.subspace", ["true or false"]),
    ({"ao": 3}, "options.ao", ["must be a mapping"]),
    ({"joint": {"max_iter": 5}}, "options.joint", ["valid sections: ao, beamforming, "
                                                    "trajectory"]),
    ({"ipopt": {"mu_strategy": "adaptive"}}, "options.ipopt", ["unknown section"]),
])
def test_bad_options_are_rejected_before_any_solve(options: dict, field: str, texts: list[str],
                                                  no_solve: list[str]) -> None:
    for call in (lambda: api.solve(SC, "proposed", "ao", options=options),
                 lambda: api.solve_schemes(SC, ["proposed", "mrt"], "ao", options=options,
                                           infeasible="record")):
        with pytest.raises(ScenarioError) as info:
            call()
        assert info.value.field == field, str(info.value)
        for text in texts:
            assert text in str(info.value), (text, str(info.value))
    assert no_solve == []


def test_method_sections_differ_and_check_their_own_fields(no_solve: list[str]) -> None:
    # the IPOPT trajectory step has max_iter/tol, not the SCA's radii; ipopt is accepted
    registry.validate_options("ao_ipopt", {"trajectory": {"max_iter": 5},
                                          "ipopt": {"mu_strategy": "adaptive"}})
    with pytest.raises(ScenarioError, match="options.trajectory.initial_radius_m"):
        registry.validate_options("ao_ipopt", {"trajectory": {"initial_radius_m": 3.0}})
    with pytest.raises(ScenarioError, match="did you mean 'parameterization'"):
        registry.validate_options("joint_nlp", {"joint": {"parametrization": "full"}})
    with pytest.raises(ScenarioError, match="did you mean 'full'"):
        registry.validate_options("joint_nlp", {"joint": {"parameterization": "ful"}})
    with pytest.raises(ScenarioError, match=r"options.ipopt.max_iter: must be a number"):
        registry.validate_options("joint_nlp", {"ipopt": {"max_iter": [1]}})
    # only the given keys come back (what a sweep file stores), values converted
    assert registry.validate_options("ao", {"ao": {"tolerance": 1}}) == {"ao": {"tolerance": 1.0}}
    assert no_solve == []


def test_valid_option_takes_effect() -> None:
    """``max_outer`` bounds the AO's outer iterations (a typo of it used to be ignored)."""
    one = api.solve(SC, "proposed", "ao", options={"ao": {"max_outer": 1}})
    assert one.iterations <= 1 and len(one.objective_history) <= 2
    assert one.verified


def test_one_ipopt_namespace_reaches_the_trajectory_step(monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    seen: list[dict] = []
    original = trajectory_ipopt.trajectory_solver

    def spy(M, N, *, caps, ipopt_options=None, **kw):
        seen.append(dict(ipopt_options or {}))
        return original(M, N, caps=caps, ipopt_options=ipopt_options,
                        **kw)

    monkeypatch.setattr(trajectory_ipopt, "trajectory_solver", spy)
    r = api.solve(SC, "proposed", "ao_ipopt",
                      options={"ao": {"max_outer": 1}, "ipopt": {"mu_strategy": "adaptive"},
                               "trajectory": {"max_iter": 50}})
    assert seen and all(s.get("mu_strategy") == "adaptive" and s["max_iter"] == 50
                        for s in seen)
    assert r.verified


def test_a_method_registers_its_own_dataclass(monkeypatch: pytest.MonkeyPatch) -> None:
    @dataclasses.dataclass(frozen=True)
    class ToyOptions:
        depth: int = 3
        rule: str = "best"
        seeds: tuple = (1, 2)
        limit: float | None = None

        def __post_init__(self) -> None:
            if self.rule not in ("best", "depth"):
                raise ValueError(f"rule must be best or depth, got {self.rule!r}")

    got: list[dict] = []

    def toy(sc, spec, options, warm_start, progress):
        got.append(options)
        raise RuntimeError("stop here")  # becomes a solver_error result

    monkeypatch.setattr(registry, "_METHODS", dict(registry._METHODS))
    registry.register_method("toy", toy, ("proposed",), "a toy",
                            options={"toy": ToyOptions, "ao": opt.AOOptions})
    with pytest.raises(ScenarioError, match="options.toy.dept: unknown option .*'depth'"):
        api.solve(SC, "proposed", "toy", options={"toy": {"dept": 2}}, check=False)
    with pytest.raises(ScenarioError, match="options.toy.depth: must be an integer"):
        api.solve(SC, "proposed", "toy", options={"toy": {"depth": "2"}}, check=False)
    with pytest.raises(ScenarioError, match="options.toy: rule must be best or depth"):
        api.solve(SC, "proposed", "toy", options={"toy": {"rule": "x"}}, check=False)
    assert registry.validate_options("toy", {"toy": {"seeds": [3, 4], "limit": 2.5}}) == {
        "toy": {"seeds": (3, 4), "limit": 2.5}}  # a JSON list fills a tuple field
    with pytest.raises(ScenarioError, match="options.toy.seeds: must be a list"):
        registry.validate_options("toy", {"toy": {"seeds": 3}})
    assert "depth" in "\n".join(opt.describe({"toy": ToyOptions}))
    r = api.solve(SC, "proposed", "toy", options={"toy": {"depth": 5}}, check=False)
    assert got == [{"toy": {"depth": 5}}] and not r.verified and "stop here" in r.message
    with pytest.raises(TypeError, match="dataclass"):
        registry.register_method("bad", toy, ("proposed",), options={"x": dict})


def test_defaults_come_from_the_dataclasses() -> None:
    # a method turns each section into its dataclass once (given keys over the defaults)
    assert opt.as_section(opt.AOOptions) == opt.AOOptions()
    bf = opt.BeamformingOptions(max_iterations=3)
    assert opt.as_section(opt.BeamformingOptions, bf) is bf
    assert opt.as_section(opt.BeamformingOptions, {"max_iterations": 3}) == bf
    with pytest.raises(ScenarioError, match="options.trajectory.gradients"):
        opt.as_section(opt.TrajectoryScaOptions, {"gradients": "hand"})
    # a default that fails its own range is caught when the class is instantiated
    with pytest.raises(ScenarioError, match="options.ao.patience"):
        opt.AOOptions(patience=0)


def test_sweep_config_rejects_bad_options_before_writing(tmp_path: Path,
                                                         no_solve: list[str]) -> None:
    cfg = SweepConfig(antennas=(2,), runs=1, base=SC,
                              options={"beamforming": {"solver": "clarabl"}})
    with pytest.raises(ScenarioError, match="did you mean 'clarabel'"):
        cfg.validate()
    out = tmp_path / "s.h5"
    code = app.main(["sweep", "--antennas", "2", "--runs", "1", "--out", str(out), "-q",
                     "--options", json.dumps({"ao": {"max_outr": 3}})])
    assert code == 2 and not out.exists() and no_solve == []


def test_sweep_options_are_canonical(tmp_path: Path) -> None:
    from nlp_isac.cli.commands import sweep as sweep_cmd

    def cfg(text: str) -> SweepConfig:
        args = app.build_parser().parse_args(["sweep", "--out", str(tmp_path / "s.h5"),
                                              "--antennas", "2", "--runs", "1",
                                              "--options", text])
        return sweep_cmd.config_from_args(args)

    a, b = cfg('{"ao": {"tolerance": 1}}'), cfg('{"ao": {"tolerance": 1.0}}')
    assert a.options_json == b.options_json == '{"ao": {"tolerance": 1.0}}'


def test_cli_options_exit_2_and_listing(tmp_path: Path, capsys: pytest.CaptureFixture,
                                        no_solve: list[str]) -> None:
    toml = tmp_path / "s.toml"
    toml.write_text(SC.to_toml(), encoding="utf-8")
    for argv in (["run", "--options", '{"aoo": {}}'],
                 ["run", "--options", "[1]"],
                 ["run", "--method", "aoo"],
                 ["compare", "--methods", "ao,joint_nlp", "--options", '{"jont": {}}'],
                 ["compare", "--options", '{"joint": {"max_itr": 3}}']):
        code = app.main([*argv, "--scenario", str(toml), "--out", str(tmp_path / "x.h5"),
                         "-q"])
        err = capsys.readouterr().err.strip()
        assert code == 2 and len(err.splitlines()) == 1 and err.startswith("nlp-isac: error:")
    assert "did you mean 'ao'" in cli_err(["run", "--method", "aoo", "--scenario", str(toml)],
                                           capsys)
    assert not (tmp_path / "x.h5").exists() and no_solve == []

    assert app.main(["options"]) == 0
    text = capsys.readouterr().out
    for name, entry in api.methods().items():
        assert text.count(f"{name}: {entry.description}") == 1
    for cls in (opt.AOOptions, opt.BeamformingOptions, opt.TrajectoryScaOptions,
                opt.TrajectoryIpoptOptions, opt.JointOptions):
        for f in dataclasses.fields(cls):
            if not f.metadata.get("internal"):
                assert f"    {f.name:<20} " in text, f.name
    assert "extra_starts" not in text
    assert app.main(["options", "ao"]) == 0
    one = capsys.readouterr().out
    assert "[trajectory]" in one and "initial_radius_m" in one and "[joint]" not in one
    assert app.main(["options", "aoo"]) == 2
    assert "did you mean 'ao'" in capsys.readouterr().err


def cli_err(argv: list[str], capsys: pytest.CaptureFixture) -> str:
    assert app.main(argv) == 2
    return capsys.readouterr().err
