"""The default method of ``run`` honours every feature (issue 27, item 4): ``ao`` where it
solves the requested schemes, else ``ao_ipopt`` (the AO with the IPOPT trajectory step, which
takes error disks and energy budgets for every scheme), told in one note."""

from __future__ import annotations

from pathlib import Path

import pytest

from nlp_isac.cli import app
from nlp_isac.core.scenario import Scenario, paper_scenario
from nlp_isac.core.schemes import default_schemes
from nlp_isac.methods import api

DISKS = dict(target_m=[[250.0, 480.0], [240.0, 560.0]], gamma_t=0.8e-6,
             eavesdropper_m=[[350.0, 500.0], [330.0, 420.0]], eavesdropper_error_m=[5.0, 10.0])


def test_ao_stays_the_default_where_it_solves_every_scheme() -> None:
    assert api.default_method(paper_scenario(), default_schemes()) == ("ao", None)
    # several users: ao takes them
    two = paper_scenario().replace(user_m=[[250.0, 520.0], [260.0, 545.0]])
    assert api.default_method(two, default_schemes()) == ("ao", None)
    # with disks, ao still solves the straight flight alone
    assert api.default_method(Scenario(**DISKS), ["straight_flight"]) == ("ao", None)


@pytest.mark.parametrize("extra, field", [({}, "eavesdropper_error_m"),
                                          ({"eavesdropper_error_m": 0.0,
                                            "energy_budget_j": 2500.0}, "energy_budget_j")])
def test_a_feature_ao_lacks_makes_ao_ipopt_the_default(extra: dict, field: str) -> None:
    sc = Scenario(**{**DISKS, **extra})
    method, why = api.default_method(sc, default_schemes())
    assert method == "ao_ipopt" and field in str(why), why
    assert all(api.why_not(sc, s, "ao_ipopt") is None for s in default_schemes())


def test_the_cli_tells_the_method_it_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """Checked up to the solve (the solve itself is the methods' tests' business)."""
    toml = tmp_path / "disks.toml"
    toml.write_text("slots = 8\ntarget_m = [[250.0, 480.0], [240.0, 560.0]]\ngamma_t = 0.8e-6\n"
                    "eavesdropper_m = [[350.0, 500.0], [330.0, 420.0]]\n"
                    "eavesdropper_error_m = [5.0, 10.0]\n")
    asked: list[tuple[str, list[str]]] = []

    class Stop(Exception):
        pass

    def stop(sc, schemes, method, **kwargs):  # type: ignore[no-untyped-def]
        asked.append((method, list(schemes)))
        raise Stop

    monkeypatch.setattr(api, "solve_schemes", stop)
    with pytest.raises(Stop):
        app.main(["run", "--scenario", str(toml), "--out", str(tmp_path / "r.h5")])
    assert asked == [("ao_ipopt", list(default_schemes()))]
    err = capsys.readouterr().err
    assert ("note: method ao_ipopt (not ao: method 'ao' does not support uncertainty (asked "
            "for by eavesdropper_error_m)") in err, err
    # named, ao is run and skips what it cannot solve, with a line each
    asked.clear()
    with pytest.raises(Stop):
        app.main(["run", "--scenario", str(toml), "--method", "ao",
                  "--out", str(tmp_path / "r.h5")])
    assert asked == [("ao", ["straight_flight"])]
    assert capsys.readouterr().err.count("ao skips") == 3


def test_an_input_error_comes_alone(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The note on the method waits until every input is checked: an error is one line."""
    toml = tmp_path / "disks.toml"
    toml.write_text("eavesdropper_error_m = 5.0\ngamma_t = 0.8e-6\n")
    assert app.main(["run", "--scenario", str(toml), "--schemes", "proposed,propsed",
                     "--out", str(tmp_path / "r.h5")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "propsed" in err[0], err


def test_the_sweep_default_follows_its_points(tmp_path: Path,
                                              caplog: pytest.LogCaptureFixture) -> None:
    """`sweep` without --method: ao on the paper's points, ao_ipopt when a varied field gives
    some point a disk; a file that exists keeps its own methods (a resume adds none)."""
    from nlp_isac.cli.commands import sweep as sweep_cmd
    from nlp_isac.study import sweep

    parser = app.build_parser()

    def config(*extra: str, out: Path = tmp_path / "x.h5"):  # type: ignore[no-untyped-def]
        args = parser.parse_args(["sweep", "--antennas", "2", "--runs", "1", "--out",
                                  str(out), *extra])
        return sweep_cmd.config_from_args(args)

    assert config().methods == ("ao",)
    assert "note: method" not in caplog.text
    cfg = config("--vary", "eavesdropper_error_m=0,5")
    assert cfg.methods == ("ao_ipopt",)
    assert "note: method ao_ipopt (not ao: method 'ao' does not support uncertainty" in \
        caplog.text
    # named, the method is the one named
    assert config("--vary", "eavesdropper_error_m=0,5", "--method", "ao").methods == ("ao",)
    # a resume keeps the file's methods
    small = Scenario(slots=4, antennas=2)
    toml = tmp_path / "small.toml"
    toml.write_text("slots = 4\nantennas = 2\n")
    first = config("--scenario", str(toml), "--schemes", "straight_flight",
                   out=tmp_path / "s.h5")
    assert first.methods == ("ao",) and first.base == small
    sweep.run_sweep(first, tmp_path / "s.h5")
    again = config("--scenario", str(toml), "--schemes", "straight_flight",
                   "--vary", "eavesdropper_error_m=0,5", out=tmp_path / "s.h5")
    assert again.methods == ("ao",)
