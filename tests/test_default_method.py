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
    toml.write_text("target_m = [[250.0, 480.0], [240.0, 560.0]]\ngamma_t = 0.8e-6\n"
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
