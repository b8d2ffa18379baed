"""The CasADi/IPOPT methods (`nlp_isac.methods.nlp`) and ``nlp-isac compare``."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from nlp_isac.cli import app
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.io import results_file
from nlp_isac.methods import joint as joint_nlp
from nlp_isac.methods import nlp as nlp_methods
from nlp_isac.methods.api import methods, solve, solve_schemes
from nlp_isac.model.verify import verify

JOINT = ("proposed", "no_sensing_security", "straight_flight")


@functools.cache
def small() -> tuple[Scenario, dict[str, Result]]:
    """Paper scenario with 6 slots and its ``ao`` results for the joint schemes."""
    sc = Scenario(slots=6)
    return sc, solve_schemes(sc, list(JOINT), "ao")


@functools.cache
def joint_results() -> dict[str, Result]:
    sc, _ = small()
    return solve_schemes(sc, list(JOINT), "joint_nlp")


def test_methods_registered_for_the_right_schemes() -> None:
    table = methods()
    assert set(table["ao_ipopt"].schemes) == set(SCHEMES)
    for name in nlp_methods.JOINT_METHODS:
        assert set(table[name].schemes) == set(JOINT)      # mrt stays AO-only


@pytest.mark.parametrize("scheme", JOINT)
def test_joint_nlp_from_ao_never_below_ao(scheme: str) -> None:
    sc, ao = small()
    r = solve(sc, scheme, "joint_nlp_from_ao", warm_start=ao[scheme])
    assert r.verified and r.method == "joint_nlp_from_ao" and r.scheme == scheme
    assert r.objective >= ao[scheme].objective - 1e-12
    assert r.status is Status.CONVERGED and r.stats["return_status"] == "Solve_Succeeded"
    st = r.stats
    assert st["ao_reused"] is True and st["warm_start"] == "ao"
    assert st["solver"] == nlp_methods.JOINT_SOLVER
    assert st["warm_start_time_s"] == pytest.approx(ao[scheme].solve_time_s)
    assert st["solve_time_s"] == pytest.approx(st["warm_start_time_s"] + st["nlp_time_s"])
    assert st["iterations"] == r.iterations > 0
    assert r.objective_history[0] == pytest.approx(ao[scheme].objective)
    assert r.objective_history[-1] == pytest.approx(r.objective)


def test_joint_nlp_from_ao_runs_the_ao_without_an_ao_warm_start() -> None:
    sc, ao = small()
    r = solve(sc, "straight_flight", "joint_nlp_from_ao")
    assert r.verified and r.stats["ao_reused"] is False
    assert r.objective >= ao["straight_flight"].objective - 1e-9


def test_joint_nlp_all_schemes_verified_relaxation_not_below() -> None:
    sc, ao = small()
    res = joint_results()
    for r in res.values():
        assert r.verified, r.message
        assert r.status is Status.CONVERGED
        assert {"return_status", "iterations", "build_time_s", "solve_time_s",
                "warm_start_time_s", "nlp_time_s", "lam_g"} <= set(r.stats)
    assert res["proposed"].stats["warm_start"] == "sdr"
    assert res["proposed"].stats["initial_trajectory"] in ("dp", "straight")
    # no_sensing_security starts from the proposed design, with its multipliers
    nss = res["no_sensing_security"]
    assert nss.stats["warm_start"] == "proposed/joint_nlp"
    assert nss.stats["nlp_runs"][0]["multipliers"] is True
    assert nss.objective >= res["proposed"].objective - 1e-12
    np.testing.assert_array_equal(res["straight_flight"].trajectory_m,
                                  ao["straight_flight"].trajectory_m)


def test_extra_starts_are_used_and_best_kept() -> None:
    sc, ao = small()
    prop = joint_results()["proposed"]
    r = solve(sc, "no_sensing_security", "joint_nlp_from_ao", warm_start=ao["no_sensing_security"],
              options={"joint": {"extra_starts": [prop]}})
    assert [run["start"] for run in r.stats["nlp_runs"]] == ["ao", "proposed/joint_nlp"]
    assert r.verified and r.objective >= max(prop.objective,
                                             ao["no_sensing_security"].objective) - 1e-12


def test_iteration_limit_status_keeps_best_verified_point() -> None:
    sc, ao = small()
    r = solve(sc, "proposed", "joint_nlp_from_ao", warm_start=ao["proposed"],
              options={"joint": {"max_iter": 1}})
    assert r.status is Status.ITERATION_LIMIT
    assert r.stats["return_status"] == "Maximum_Iterations_Exceeded"
    assert r.verified and r.objective >= ao["proposed"].objective - 1e-12


def test_raw_ipopt_options_reach_the_solver() -> None:
    sc, ao = small()
    r = solve(sc, "proposed", "joint_nlp_from_ao", warm_start=ao["proposed"],
              options={"ipopt": {"max_iter": 2}})
    assert r.stats["return_status"] == "Maximum_Iterations_Exceeded"
    assert r.verified


def test_ao_ipopt_verified_and_named() -> None:
    sc, ao = small()
    r = solve(sc, "proposed", "ao_ipopt", warm_start=ao["proposed"])
    assert r.verified and r.method == "ao_ipopt"
    assert "ipopt" in r.stats["solver"] and "sdr-sca" in r.stats["solver"]
    assert r.objective >= ao["proposed"].objective - 1e-12


def test_cold_method_runs_from_straight_flight() -> None:
    sc, _ = small()
    r = solve(sc, "no_sensing_security", "joint_nlp_cold")
    assert r.verified and r.stats["warm_start"] == "cold"
    assert r.stats["warm_start_time_s"] == 0.0


def test_map_multipliers_by_family() -> None:
    src = joint_nlp.constraint_rows(5, caps=True)
    dst = joint_nlp.constraint_rows(5, caps=False)
    lam = np.arange(src.size, dtype=float)
    stats = {"lam_g": lam.tolist(),
             "lam_g_rows": {k: [v.start, v.stop] for k, v in src.items()}}
    n = dst.size
    out = nlp_methods.map_multipliers(stats, dst)
    assert out is not None and out.shape == (n,)
    np.testing.assert_array_equal(out[dst["target"]], lam[src["target"]])
    np.testing.assert_array_equal(out[dst["power"]], lam[src["power"]])
    np.testing.assert_array_equal(out[dst["speed"]], lam[src["speed"]])
    assert nlp_methods.map_multipliers({}, dst) is None


# --------------------------------------------------------------------------- compare
def write_small(tmp_path: Path) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(Scenario(slots=6).to_toml(), encoding="utf-8")
    return path


@pytest.mark.parametrize("jobs", [1, 2])
def test_compare_command(tmp_path: Path, capsys: pytest.CaptureFixture[str], jobs: int) -> None:
    scen = write_small(tmp_path)
    out = tmp_path / "cmp.h5"
    schemes = "proposed,no_sensing_security,mrt" if jobs == 1 else "proposed,no_sensing_security"
    code = app.main(["compare", "--scenario", str(scen), "--out", str(out), "--methods",
                     "ao,joint_nlp_from_ao", "--schemes", schemes, "--jobs", str(jobs),
                     "--quiet"])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "gain vs ao" in text and "joint_nlp_from_ao" in text
    sc, stored = results_file.read_results(out)
    assert sc == Scenario(slots=6)
    expected = {("proposed", "ao"), ("proposed", "joint_nlp_from_ao"),
                ("no_sensing_security", "ao"), ("no_sensing_security", "joint_nlp_from_ao")}
    if jobs == 1:
        expected |= {("mrt", "ao")}                     # mrt: AO-type methods only
    assert set(stored) == expected
    for (scheme, method), r in stored.items():
        assert r.verified
        spec = SCHEMES[scheme]
        assert verify(sc, r.trajectory_m, r.b, r.A_s, caps=spec.sensing_security).ok
        if method == "joint_nlp_from_ao":
            assert r.stats["ao_reused"] is True      # the AO of the same run was reused
            assert r.objective >= stored[(scheme, "ao")].objective - 1e-12
    nss = stored[("no_sensing_security", "joint_nlp_from_ao")]
    assert nss.objective >= stored[("proposed", "joint_nlp_from_ao")].objective - 1e-12


@pytest.mark.parametrize("argv", [
    ["--methods", "ao,nope"],
    ["--methods", "joint_nlp", "--schemes", "mrt"],
    ["--schemes", "proposed,bogus"],
    ["--jobs", "0"],
])
def test_compare_bad_input_exits_2(tmp_path: Path, argv: list[str],
                                   capsys: pytest.CaptureFixture[str]) -> None:
    code = app.main(["compare", "--out", str(tmp_path / "x.h5"), "--quiet", *argv])
    assert code == 2
    assert "error" in capsys.readouterr().err
    assert not (tmp_path / "x.h5").exists()
