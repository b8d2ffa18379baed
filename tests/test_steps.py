"""Steps and schemes as objects (issue 9): the AO driver talks only to the step protocol, a
scheme's semantics live in its spec."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES, SchemeSpec, solve_order, warm_start_for
from nlp_isac.methods.ao import alternating_optimization
from nlp_isac.methods.api import solve_schemes
from nlp_isac.steps import protocol as steps


class Counting(steps.SdrSca):
    """The SDR+SCA step under another name, counting its calls."""

    name = "counting"

    def __init__(self) -> None:
        self.calls = 0

    def solve(self, *args, **kwargs):
        self.calls += 1
        return super().solve(*args, **kwargs)

    def solver_name(self, options) -> str:
        return "counting"


def test_a_new_beamforming_step_runs_through_the_driver_unchanged(monkeypatch) -> None:
    step = Counting()
    monkeypatch.setitem(steps.BEAMFORMING_STEPS, "counting", step)
    sc = Scenario(slots=8)
    spec = SchemeSpec("custom", True, False, "counting")
    r = alternating_optimization(sc, spec, options={"ao": {"max_outer": 2}})
    assert step.calls >= 2
    assert r.stats["solver"].startswith("counting + trust-region-sca")


def test_solve_order_puts_a_warm_start_source_first() -> None:
    assert solve_order(["no_sensing_security", "mrt", "proposed"]) == [
        "proposed", "no_sensing_security", "mrt"]
    assert solve_order(["no_sensing_security", "mrt"]) == ["no_sensing_security", "mrt"]
    assert solve_order(["mrt", "straight_flight"]) == ["mrt", "straight_flight"]


def test_the_relations_between_schemes_are_spec_fields(monkeypatch) -> None:
    """Relaxations, baselines and labels are `SchemeSpec` fields; a scheme added to
    `SCHEMES` with them is ordered, warm-started and floor-checked with no other change."""
    from nlp_isac.core import schemes
    from nlp_isac.study import analysis
    from nlp_isac.study.data import SweepConfig, SweepData

    assert schemes.own_schemes() == ["proposed"]
    assert schemes.relaxations_of("proposed") == ["no_sensing_security"]
    assert schemes.baselines_of("proposed") == ["straight_flight", "mrt", "zf"]
    assert SCHEMES["mrt"].label == "MRT beamforming" and SCHEMES["mrt"].short == "mrt"
    extra = schemes.SchemeSpec("loose", False, True, "optimized", relaxes="straight_flight",
                               baseline_of="proposed")
    monkeypatch.setitem(SCHEMES, "loose", extra)
    assert extra.label == "loose"  # the name when no label is given
    assert solve_order(["loose", "straight_flight"]) == ["straight_flight", "loose"]
    assert schemes.baselines_of("proposed")[-1] == "loose"
    data = SweepData.empty(SweepConfig(antennas=(4,), runs=2, seed=0))
    data.rate_bps_hz[:] = 1.0
    names = [c.name for c in analysis.floor_checks(data)]
    assert names == ["mean proposed >= mean straight_flight", "mean proposed >= mean mrt",
                     "mean proposed >= mean loose",  # the new baseline, by its field alone
                     "no_sensing_security >= proposed on every paired run"]


def test_warm_start_for_takes_only_a_verified_source() -> None:
    spec = SCHEMES["no_sensing_security"]
    z = np.zeros((2, 2))
    ok = Result("proposed", "ao", Status.CONVERGED, z, np.zeros((2, 1), complex),
                np.zeros((2, 1, 1), complex), np.zeros(0), {}, verified=True)
    bad = dataclasses.replace(ok, verified=False)
    assert warm_start_for(spec, {"proposed": ok}) is ok
    assert warm_start_for(spec, {"proposed": bad}) is None
    assert warm_start_for(SCHEMES["proposed"], {"proposed": ok}) is None


def test_the_relaxation_starts_from_the_proposed_design() -> None:
    sc = Scenario(slots=8)
    out = solve_schemes(sc, ["no_sensing_security", "proposed"], "ao",
                        options={"ao": {"max_outer": 2}})
    assert list(out) == ["no_sensing_security", "proposed"]
    assert out["no_sensing_security"].stats["initial_trajectory"].startswith(
        "warm start (proposed/ao)")
    assert out["no_sensing_security"].objective >= out["proposed"].objective - 1e-12


@pytest.mark.parametrize("beam", list(steps.BEAMFORMING_STEPS))
def test_every_beamforming_step_has_the_protocol(beam: str) -> None:
    step = steps.BEAMFORMING_STEPS[beam]
    assert isinstance(step.name, str) and isinstance(step.features, frozenset)
    assert isinstance(step.follows_trajectory, bool)
    assert (step.acceptor(Scenario(), spec=SCHEMES["proposed"], tol=1e-9) is None) != \
        step.follows_trajectory


def test_the_features_are_written_once() -> None:
    """The steps, the scenario and the refusals read `nlp_isac.core.features.FEATURES`: a
    scenario asks for a feature exactly when its ``asked_by`` names one of its fields."""
    from nlp_isac.core.features import FEATURES
    from nlp_isac.core.scenario import Scenario

    # the IPOPT trajectory step (K fixed beams, the min by an epigraph, the disk samples
    # exchanged per stream) honours every feature, MRT all but error disks with several
    # users (its caps at the rows only), the SDR step all but the min objective with several
    # users (it solves slot by slot)
    assert steps.IpoptTrajectory.features == frozenset(FEATURES)
    assert steps.USERS_FEATURES == frozenset(FEATURES) - {"disks_with_users"}
    assert steps.Mrt.features == steps.USERS_FEATURES
    assert steps.SdrSca.features == frozenset(FEATURES) - {"max_min_fairness"}
    plain = Scenario()
    assert plain.features == frozenset()
    assert all(f.asked_by(plain) is None for f in FEATURES.values())
    for sc, field in ((Scenario(target_m=[[250.0, 480.0], [260.0, 470.0]],
                                gamma_t=[1e-6, 1e-6]), "target_m"),
                      (Scenario(eavesdropper_m=[[350.0, 500.0], [360.0, 410.0]],
                                gamma_e=[1e-6, 1e-6]), "eavesdropper_m"),
                      (Scenario(eavesdropper_error_m=5.0), "eavesdropper_error_m"),
                      (Scenario(objective="min"), None)):
        if field is None:   # one user: "min" is the paper's objective, no feature asked
            assert sc.features == frozenset()
            continue
        (name,) = sc.features
        assert FEATURES[name].asked_by(sc) == field and field in FEATURES[name].fields
