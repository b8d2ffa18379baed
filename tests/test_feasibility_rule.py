"""Feasibility where it exists, the true reason where it does not (issue 27, item 5).

The scenario: two eavesdroppers at (350, 500) and (215, 585) m with 5 m error disks, two
targets at (250, 480) and (320, 455) m with floors 1e-6 and 0.8e-6, the paper's values
otherwise. On the straight line, target 1's distance lies in eavesdropper 1's distance
interval at slots 10-12 and in eavesdropper 2's at slot 19 (1-based; hand check below), and
its floor equals the caps (gamma_t = gamma_e): a design there meets both only at equality.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import scheme_spec
from nlp_isac.methods import api
from nlp_isac.methods.registry import finalize, holds_design
from nlp_isac.model import secrecy
from nlp_isac.model.verify import verify
from nlp_isac.planning.initial import slot_spans

TWO_DISKS = dict(eavesdropper_m=[[350.0, 500.0], [215.0, 585.0]], eavesdropper_error_m=5.0,
                 target_m=[[250.0, 480.0], [320.0, 455.0]], gamma_t=[1e-6, 0.8e-6])


def _band_slots_by_hand(sc: Scenario, k: int, j: int) -> list[int]:
    """1-based slots of the straight line where target k's slant distance lies in
    [sqrt(max(0, delta - r)^2 + D^2), sqrt((delta + r)^2 + D^2)], delta the horizontal
    distance to eavesdropper j's estimate."""
    rho = secrecy.straight_trajectory(sc)
    D, r = sc.altitude_m, float(np.broadcast_to(sc.error_m, (sc.n_eavesdroppers,))[j])
    out = []
    for n, q in enumerate(rho):
        d_t = math.hypot(math.dist(q, sc.targets[k]), D)
        delta = math.dist(q, sc.eavesdroppers[j])
        lo, hi = math.hypot(max(0.0, delta - r), D), math.hypot(delta + r, D)
        if lo <= d_t <= hi:
            out.append(n + 1)
    return out


def test_the_band_slots_by_hand() -> None:
    sc = Scenario(**TWO_DISKS)
    assert _band_slots_by_hand(sc, 0, 0) == [10, 11, 12]
    assert _band_slots_by_hand(sc, 0, 1) == [19]
    # target 2's floor is below the caps (ratio 1.25): its band crossings leave room
    assert sc.gamma_e_all[0] / sc.gamma_t_all[1] == pytest.approx(1.25)


def test_slot_spans() -> None:
    assert slot_spans(np.array([19, 10, 11, 12])) == "10-12, 19"
    assert slot_spans(np.array([3])) == "3"
    assert slot_spans(np.array([1, 3, 4])) == "1, 3-4"


def test_holds_design_and_the_placeholder_message() -> None:
    """A method that found no design returns zeros: the verifier's reasons for them (every
    floor violated by 1 at every slot) would hide the method's own reason."""
    sc = Scenario(slots=6)
    rho = secrecy.straight_trajectory(sc)
    zeros = Result("straight_flight", "ao", Status.INFEASIBLE, rho,
                   np.zeros((6, 1, sc.antennas), complex),
                   np.zeros((6, sc.antennas, sc.antennas), complex), np.zeros(0),
                   message="no feasible starting design found; straight: at slots [3]")
    assert not holds_design(zeros)
    r = finalize(sc, zeros, spec=scheme_spec("straight_flight"))
    assert r.status is Status.FAILED and not r.verified
    assert r.message == "no feasible starting design found; straight: at slots [3]"
    # a design that does exist keeps the verifier's reasons
    b = zeros.b.copy()
    b[:, 0, 0] = 1e-9
    r = finalize(sc, replace(zeros, b=b), spec=scheme_spec("straight_flight"))
    assert holds_design(r) and "verification failed: target constraint" in r.message


def test_the_verifier_numbers_nodes_from_1_like_slots() -> None:
    """A design that violates only target 2's floor is reported as ``targets [2]``."""
    sc = Scenario(slots=6, target_m=[[250.0, 480.0], [300.0, 500.0]],
                  gamma_t=[1e-9, 1e-3])
    rho = secrecy.straight_trajectory(sc)
    A = np.broadcast_to(np.eye(sc.antennas) * sc.p_max_w / sc.antennas,
                        (6, sc.antennas, sc.antennas)).astype(complex)
    v = verify(sc, rho, np.zeros((6, sc.antennas), complex), A)
    assert not v.ok
    assert any("(targets [2])" in why for why in v.reasons), v.reasons


def test_an_inaccurate_conic_point_prints_no_numpy_warning() -> None:
    """On a knife-edge straight flight the SDR's solver stops at an inaccurate point, at
    which cvxpy evaluates the objective's log of a negative number: that evaluation is
    cvxpy's, the inaccuracy is reported through the status, and nothing reaches stderr."""
    import warnings

    from nlp_isac.core.options import BeamformingOptions
    from nlp_isac.steps.protocol import BEAMFORMING_STEPS

    sc = Scenario(target_m=[[250.0, 480.0], [240.0, 560.0]],
                  eavesdropper_m=[[350.0, 500.0], [330.0, 420.0]],
                  eavesdropper_error_m=[5.0, 10.0])
    spec = scheme_spec("straight_flight")
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        r = BEAMFORMING_STEPS[spec.beam].solve(sc, secrecy.straight_trajectory(sc), spec=spec,
                                               init=None, options=BeamformingOptions())
    assert not r.feasible   # the knife-edge slots: no design with the step's margins


def _accepting(sc: Scenario, scheme: str) -> list[str]:
    return [m for m in api.methods() if api.why_not(sc, scheme, m) is None]


def test_a_straight_flight_on_a_knife_edge_is_refused_by_every_method() -> None:
    """The rule of a slot feasible only at equality: refused before solving by every method
    that takes the scheme, naming the slots that fail (not the slots where a design exists)
    and the fix."""
    sc = Scenario(**TWO_DISKS)
    accepting = _accepting(sc, "straight_flight")
    assert {"joint_nlp", "ao_ipopt", "global"} <= set(accepting)
    for method in accepting:
        with pytest.raises(ScenarioError) as info:
            api.check_inputs(sc, ["straight_flight"], method)
        text = str(info.value)
        assert "slots 10-12, 19 (of 1-24)" in text, text
        assert "target 1 in eavesdropper 1's band at slots 10-12" in text
        assert "target 1 in eavesdropper 2's band at slot 19" in text
        assert "eavesdropper_error_m" in info.value.fix and "gamma_e" in info.value.fix
    # a floor below the caps leaves room on the band: not refused
    api.check_inputs(sc.replace(gamma_t=[0.8e-6, 0.8e-6]), ["straight_flight"], "joint_nlp")


def test_the_cli_exit_2_names_the_slots(tmp_path, capsys) -> None:
    from nlp_isac.cli import app

    toml = tmp_path / "disks.toml"
    toml.write_text('eavesdropper_m = [[350.0, 500.0], [215.0, 585.0]]\n'
                    'eavesdropper_error_m = 5.0\n'
                    'target_m = [[250.0, 480.0], [320.0, 455.0]]\n'
                    'gamma_t = [1e-6, 0.8e-6]\n')
    out = tmp_path / "r.h5"
    code = app.main(["run", "--scenario", str(toml), "--method", "joint_nlp",
                     "--schemes", "straight_flight", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and not out.exists()
    assert len(err) == 1 and "slots 10-12, 19 (of 1-24)" in err[0], err


def test_a_default_run_leaves_out_the_refused_scheme_with_a_line() -> None:
    """Not asked for by name, a scheme no design meets is skipped with one `Skip` (one line
    for every method), and the other schemes are solved; asked for by name it stays, for
    `check_inputs` to refuse."""
    sc = Scenario(**TWO_DISKS)
    planned = {"joint_nlp": ["proposed", "straight_flight"],
               "ao_ipopt": ["proposed", "straight_flight"]}
    kept, skips = api.without_refused(sc, planned, explicit=False)
    assert kept == {"joint_nlp": ["proposed"], "ao_ipopt": ["proposed"]}
    assert len(skips) == 1 and skips[0].scheme == "straight_flight"
    assert str(skips[0]).startswith("joint_nlp and ao_ipopt skip straight_flight: "
                                    "gamma_t/gamma_e: slots 10-12, 19")
    assert api.without_refused(sc, planned, explicit=True) == (planned, [])
    # nothing refused on the paper's scenario
    paper = Scenario()
    assert api.without_refused(paper, planned, explicit=False) == (planned, [])
    # nothing left: the plan stays, so that check_inputs gives the exit 2
    only = {"joint_nlp": ["straight_flight"]}
    assert api.without_refused(sc, only, explicit=False) == (only, [])


def test_the_skip_rule_and_the_input_check_check_a_fixed_trajectory_once(monkeypatch
                                                                          ) -> None:
    """A default run asks the threshold question twice (`api.without_refused`, then
    `api.check_inputs`); the straight flight's slot-by-slot check is done once per scenario
    (the DP path was already cached)."""
    from nlp_isac.planning import initial
    calls = []
    real = initial.check_fixed_trajectory
    monkeypatch.setattr(initial, "check_fixed_trajectory",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    initial._straight_checked.cache_clear()
    sc = Scenario(slots=8)
    planned = {"ao": ["straight_flight"]}
    kept, skips = api.without_refused(sc, planned, explicit=False)
    assert (kept, skips) == (planned, [])
    api.check_inputs(sc, kept["ao"], "ao")
    assert len(calls) == 1


@pytest.mark.slow
@pytest.mark.parametrize("scheme", ["proposed", "no_sensing_security"])
def test_the_disk_scenario_verifies_under_every_accepting_method(scheme: str) -> None:
    """Issue 27's floor: proposed and no_sensing_security verify under every method that
    accepts the two-disk scenario (minutes: -m slow)."""
    sc = Scenario(**TWO_DISKS)
    for method in _accepting(sc, scheme):
        r = api.solve(sc, scheme, method)
        assert r.verified, (method, r.status, r.message)


def test_an_end_point_is_named_by_its_slot_number() -> None:
    """The end points are checked as the rows [start, end] of a two-row trajectory: a floor
    that only the end point misses is reported at slot N, not at "slot 2"."""
    from nlp_isac.planning import initial

    sc = Scenario(target_m=[300.0, 410.0])   # near the start, 190 m from the end
    ends = np.array([sc.start_m, sc.end_m])
    _, gain, need = initial.slot_feasibility(sc, ends, caps=False)
    room = gain[0] / need[0]                  # floor / best gain at start and end
    assert room[0] > room[1]
    tight = sc.replace(gamma_t=sc.gamma_t_all[0] * float(np.sqrt(room[0] * room[1])))
    with pytest.raises(ScenarioError, match=r"at slot 24 \(UAV at \(300.00, 600.00\) m\)"):
        initial.check_fixed_trajectory(tight, ends, caps=False, slots=np.array([1, 24]))

