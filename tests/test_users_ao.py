"""Method ao and the schemes with K > 1 users (issue 26 items 2, 5 and the run/compare lines).

Small scenarios (6 slots, M = 4) through `nlp_isac.methods.api.solve`: every design verifies,
the AO's objective history never decreases, per-user MRT splits the power equally, zero
forcing with K > M is refused before any solve, the K-user trajectory step's hand gradients
match finite differences of the numpy model, and ``run`` prints a per-user line when K > 1.
"""

from __future__ import annotations

import numpy as np
import pytest

from nlp_isac.backends import conic
from nlp_isac.cli import app
from nlp_isac.cli.commands import common
from nlp_isac.cli.commands.run import format_table, user_rates_line
from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.options import BeamformingOptions
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES, default_schemes
from nlp_isac.io import results_file
from nlp_isac.methods import api, registry
from nlp_isac.model import nodes, secrecy
from nlp_isac.model.verify import verify
from nlp_isac.steps import (
    multiuser,
    multiuser_beams,
    multiuser_sdr,
    multiuser_step,
    multiuser_trajectory,
    trajectory_sca,
)

USERS = ((0.0, 60.0), (40.0, 90.0), (-40.0, 120.0))


def users_scenario(k: int, **changes) -> Scenario:
    return Scenario(slots=6, antennas=4, user_m=USERS[:k], **changes)


@pytest.fixture(scope="module")
def proposed_k2():
    sc = users_scenario(2)
    return sc, api.solve(sc, "proposed", "ao")


def assert_verified_ao(sc: Scenario, r) -> None:
    assert r.verified, r.message
    v = verify(sc, r.trajectory_m, r.b, r.A_s, caps=SCHEMES[r.scheme].sensing_security)
    assert v.ok and v.objective == pytest.approx(r.objective, rel=1e-12)
    assert r.b.shape == (sc.slots, sc.n_users, sc.antennas)
    h = np.asarray(r.objective_history)
    assert h.size >= 1 and np.all(np.diff(h) >= 0.0), h  # the AO keeps its best iterate
    assert r.objective == pytest.approx(h[-1], rel=1e-12)  # the last entry is the design


def _straight_slot(sc: Scenario, n: int) -> multiuser.SlotInputs:
    """The K-user slot inputs of slot ``n`` on the straight flight of ``sc``."""
    return multiuser.slot_inputs(nodes.nodes(sc, secrecy.straight_trajectory(sc)), n,
                                 sc.p_max_w)


def test_proposed_k2_verifies_and_never_decreases(proposed_k2) -> None:
    sc, r = proposed_k2
    assert_verified_ao(sc, r)
    # the sum objective: (1/N) sum_n sum_k R_k[n] from the model's per-user rates
    per_user = secrecy.user_secrecy_rates(sc, r.trajectory_m, r.b, r.A_s)
    assert r.objective == pytest.approx(per_user.mean(axis=1).sum(), rel=1e-12)
    # how often the SDR was rank one is reported (K-user stats, one count per slot solve)
    n, ones = r.stats["sdr_slots"], r.stats["sdr_rank_one_slots"]
    assert n >= sc.slots and n % sc.slots == 0 and 0 <= ones <= n
    assert ones == n  # here every slot's SDR solution was rank one (one user served)
    assert r.stats["sdr_rank_one_fraction"] == pytest.approx(ones / n)


def test_an_unserved_user_counts_as_rank_one() -> None:
    # the sum optimum often serves one user of two close ones: the other B_k is solver noise
    # (~1e-8 W, eigenvalues alike) and must not count as a failed rank-one relaxation
    B = np.zeros((2, 4, 4), complex)
    B[0] = 1e-9 * np.eye(4)
    B[1, 0, 0] = 0.9
    assert multiuser_sdr.rank_ratios(B)[0] == pytest.approx(1.0)  # default: no floor
    assert multiuser_sdr.rank_ratios(B, 1e-6).tolist() == [0.0, 0.0]


def test_the_subspace_sdr_is_the_full_one() -> None:
    # M = 8 antennas, K = 2 users, one target, one eavesdropper: the span has r = 4
    # dimensions; the design found there is the full problem's, to the SCA's tolerance 1e-5
    sc = Scenario(slots=6, antennas=8, user_m=[(0.0, 60.0), (200.0, 300.0)])
    geo = nodes.nodes(sc, secrecy.straight_trajectory(sc))
    opts = multiuser.MultiuserOptions()
    for n in (1, 4):
        inp = multiuser.slot_inputs(geo, n, sc.p_max_w)
        full = multiuser_sdr.sdr_design(inp, opts)
        sub = multiuser_step.subspace_sdr_design(inp, opts, None)
        assert sub.stats["subspace_dim"] == 4 and sub.feasible and full.feasible
        assert sub.value == pytest.approx(full.value, rel=1e-5)
        assert sub.b.shape == (2, 8) and sub.A_s.shape == (8, 8)
        # evaluated in the full space: the same numbers as the model's own evaluation
        assert sub.secrecy == pytest.approx(multiuser.user_secrecy(inp, sub.b, sub.A_s),
                                            rel=1e-12)


def test_stretched_sca_steps_reach_more_in_fewer_solves() -> None:
    """Slot 1 of the straight flight in the K = 4, M = 8 case of scripts/bench_users.py's
    ``time`` part: without stretching (`multiuser_sdr.extrapolated`) the SCA over the
    relaxation still rises by ~3.5e-4 bps/Hz a step at its 30-step limit (sensing power moving
    into A_s); stretched it stops at its tolerance in fewer solves, at a higher value."""
    from nlp_isac.core.scenario import random_scenario
    sc = random_scenario(26, 0, Scenario(antennas=8, slots=24), users=4)
    inp = _straight_slot(sc, 0)
    plain = multiuser.MultiuserOptions(extrapolate=1.0, refine=False)
    stretched = multiuser.MultiuserOptions(refine=False)
    a = multiuser_step.subspace_sdr_design(inp, plain, None)
    b = multiuser_step.subspace_sdr_design(inp, stretched, None)
    assert a.feasible and b.feasible
    assert a.stats["sdr_iterations"] == plain.max_iterations      # the limit, still rising
    assert a.stats["relaxed_history"][-1] - a.stats["relaxed_history"][-2] > 1e-4
    assert b.stats["sdr_iterations"] < plain.max_iterations and b.stats["extrapolated_steps"]
    assert b.value > a.value + 1e-2


def test_the_beams_sca_runs_only_without_rank_one(monkeypatch) -> None:
    sc = users_scenario(2)
    inp = _straight_slot(sc, 2)
    calls = []
    real = multiuser_beams.refine_beams
    monkeypatch.setattr(multiuser_beams, "refine_beams",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    d = multiuser_step.subspace_sdr_design(inp, multiuser.MultiuserOptions(), None)
    assert d.rank_one and d.feasible and calls == []  # rank one: the SDR's point is kept
    monkeypatch.setattr(multiuser_sdr, "rank_ratios", lambda B, zero_w=0.0: np.ones(len(B)))
    d = multiuser_step.subspace_sdr_design(inp, multiuser.MultiuserOptions(), None)
    assert not d.rank_one and d.feasible and calls == [1] and "refine_iterations" in d.stats


@pytest.mark.parametrize("scheme", ["straight_flight", "mrt", "zf"])
def test_k3_schemes_verify(scheme: str) -> None:
    sc = users_scenario(3)
    r = api.solve(sc, scheme, "ao")
    assert_verified_ao(sc, r)
    if SCHEMES[scheme].fixed_trajectory:
        assert np.allclose(r.trajectory_m, secrecy.straight_trajectory(sc))


def test_k2_with_several_targets_and_eavesdroppers() -> None:
    # the trajectory step's epigraph over every eavesdropper on every stream
    sc = Scenario(slots=5, antennas=4, user_m=[(0.0, 60.0), (200.0, 300.0)],
                  target_m=[(250.0, 480.0), (100.0, 300.0)],
                  eavesdropper_m=[(350.0, 500.0), (-100.0, 200.0)])
    r = api.solve(sc, "proposed", "ao")
    assert_verified_ao(sc, r)
    assert len(r.objective_history) > 1 and r.objective_history[-1] > r.objective_history[0]


@pytest.mark.parametrize("scheme", ["mrt", "proposed"])
def test_the_cautious_eavesdropper_model(scheme: str) -> None:
    # the eavesdropper removes the other streams: a stricter model, never a higher rate
    sc = users_scenario(2, eavesdropper_cancels_streams=True)
    r = api.solve(sc, scheme, "ao")
    assert_verified_ao(sc, r)
    lenient = secrecy.average_secrecy_rate(sc.replace(eavesdropper_cancels_streams=False),
                                           r.trajectory_m, r.b, r.A_s)
    assert lenient >= r.objective - 1e-12


def test_zf_serves_one_user_too() -> None:
    sc = Scenario(slots=6, antennas=4)
    r = api.solve(sc, "zf", "ao")
    assert_verified_ao(sc, r)
    assert r.stats["solver"].startswith("zero-forcing/")


def test_no_sensing_security_starts_from_proposed(proposed_k2) -> None:
    sc, prop = proposed_k2
    out = api.solve(sc, "no_sensing_security", "ao", warm_start=prop)
    assert_verified_ao(sc, out)
    assert out.objective >= prop.objective - 1e-12  # a relaxation started at its design


def test_mrt_splits_the_power_equally() -> None:
    sc = users_scenario(2, gamma_e=1e3)  # caps far away: the full budget, split in two
    r = api.solve(sc, "mrt", "ao")
    assert_verified_ao(sc, r)
    nd = nodes.nodes(sc, r.trajectory_m)
    h = nd.h[nd.users]                                                  # (K, N, M)
    b = np.transpose(r.b, (1, 0, 2))                                    # (K, N, M)
    power = np.sum(np.abs(b) ** 2, axis=2)                              # (K, N)
    # b_k = sqrt(P / K) h_k / ||h_k||: the same power for each user, along its own channel;
    # P_max / 2 each wherever no sensing covariance was needed for the floors (the end
    # points of this scenario need one, and the MRT power shrinks to make room for it)
    assert power[1] == pytest.approx(power[0], rel=1e-12)
    free = np.real(np.trace(r.A_s, axis1=1, axis2=2)) == 0.0
    assert 0 < np.sum(free) < sc.slots and not free[0]
    assert power[:, free] == pytest.approx(np.full((2, np.sum(free)), sc.p_max_w / 2),
                                           rel=1e-12)
    align = np.abs(np.sum(h.conj() * b, axis=2)) / (np.linalg.norm(h, axis=2)
                                                     * np.linalg.norm(b, axis=2))
    assert align == pytest.approx(np.ones_like(align), rel=1e-12)


def test_zf_with_more_users_than_antennas_is_refused_before_any_solve(monkeypatch) -> None:
    sc = Scenario(slots=6, antennas=2, user_m=USERS)

    def boom(*args, **kwargs):
        raise AssertionError("solved")

    monkeypatch.setattr(multiuser_step.ZeroForcing, "solve", boom)
    monkeypatch.setattr(multiuser_step, "users_sdr", boom)
    with pytest.raises(ScenarioError) as err:
        api.solve_schemes(sc, ["proposed", "zf"])
    assert err.value.field == "user_m" and "zf" in str(err.value)
    assert "3 users" in str(err.value) and "2" in str(err.value)


def test_zf_is_asked_for_by_name() -> None:
    assert "zf" in SCHEMES and "zf" not in default_schemes()
    assert default_schemes() == ("proposed", "no_sensing_security", "straight_flight", "mrt")
    assert "zf" not in api.methods()["global"].schemes  # its value maps know no zf beam
    assert "zf" not in api.methods()["joint_nlp"].schemes


SDR_SCHEMES = ("proposed", "no_sensing_security", "straight_flight")


@pytest.mark.parametrize("scheme", SDR_SCHEMES)
def test_min_objective_with_the_sdr_step_is_skipped_by_the_one_rule(scheme: str,
                                                                   monkeypatch) -> None:
    """ao's SDR step does not take the min objective with K >= 2: the skip rule says so
    (naming the field and the methods that can) before any solve, and `solve` refuses it
    at its input checks."""
    sc = users_scenario(2, objective="min")
    monkeypatch.setattr(multiuser_sdr, "sdr_design", None)  # nothing may be solved
    assert sc.features == {"multiple_users", "max_min_fairness"}
    for method in ("ao", "joint_nlp_from_ao"):   # the last starts from an AO
        why = api.why_not(sc, scheme, method)
        assert why is not None and "max min fairness" in why and "objective" in why, why
    # ao_ipopt: its IPOPT trajectory step takes the min, its SDR step does not
    why = api.why_not(sc, scheme, "ao_ipopt")
    assert why is not None and "max min fairness" in why and "objective" in why, why
    assert api.why_not(sc, scheme, "joint_nlp") is None       # the epigraph NLP takes it
    assert api.why_not(sc, scheme, "joint_nlp_cold") is None
    sk = api.skip(sc, scheme, "ao")
    assert sk.able == ("joint_nlp", "joint_nlp_cold", "global")
    assert str(sk).startswith(f"ao skips {scheme}: ") and "method joint_nlp or" in str(sk)
    with pytest.raises(ScenarioError) as err:
        api.solve(sc, scheme, "ao")
    assert err.value.field == "objective" and "use method joint_nlp" in err.value.fix
    # the closed-form schemes keep ao, and one user is the paper's problem under "min"
    assert api.why_not(sc, "mrt", "ao") is None and api.why_not(sc, "zf", "ao") is None
    one = users_scenario(1, objective="min")
    assert one.features == frozenset() and api.why_not(one, scheme, "ao") is None


@pytest.mark.parametrize("scheme", ["proposed", "straight_flight"])
def test_the_refusal_inside_ao_stays_as_a_guard(scheme: str, monkeypatch) -> None:
    """Called past the rule, the AO still refuses the min objective with the SDR step before
    any solve (`check_ao_users`)."""
    from nlp_isac.methods import ao

    sc = users_scenario(2, objective="min")
    monkeypatch.setattr(multiuser_sdr, "sdr_design", None)  # nothing may be solved
    with pytest.raises(ScenarioError) as err:
        ao.alternating_optimization(sc, SCHEMES[scheme])
    assert err.value.field == "objective" and "\"sum\"" in err.value.fix


def test_run_skips_the_sdr_schemes_under_min_with_one_line_each(tmp_path, capsys,
                                                                 monkeypatch) -> None:
    """``run --method ao`` on K = 2 and ``objective = "min"``: one line per SDR scheme naming
    the field and the methods that can, mrt solved; asked for by name: exit 2."""
    sc = users_scenario(2, objective="min")
    path = tmp_path / "min.toml"
    path.write_text(sc.to_toml(), encoding="utf-8")
    solved: list[list[str]] = []
    real = api.solve_schemes

    def spy(sc, schemes, method, **kw):
        solved.append(list(schemes))
        return real(sc, schemes, method, **kw)

    monkeypatch.setattr(api, "solve_schemes", spy)
    code = app.main(["run", "--scenario", str(path), "--method", "ao", "--options",
                     '{"ao": {"max_outer": 1}}', "--out", str(tmp_path / "r.h5"), "--quiet"])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 0 and solved == [["mrt"]], (code, solved, err)
    assert len(err) == 3, err
    for line, scheme in zip(err, SDR_SCHEMES, strict=True):
        assert f"ao skips {scheme}: " in line and "(asked for by objective)" in line
        assert "method joint_nlp or joint_nlp_cold or global solves it" in line
    for schemes in ("proposed", "straight_flight,mrt"):
        out = tmp_path / "x.h5"
        code = app.main(["run", "--scenario", str(path), "--method", "ao", "--schemes",
                         schemes, "--out", str(out), "--quiet"])
        err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
        assert code == 2 and len(err) == 1 and "--schemes" in err[0], err
        assert "objective" in err[0] and "use method joint_nlp" in err[0]
        assert not out.exists()
    assert solved == [["mrt"]]


ALL_SCHEMES = (*SDR_SCHEMES, "mrt", "zf")


def test_ao_ipopt_serves_several_users_under_the_one_rule(tmp_path) -> None:
    """``ao_ipopt``'s IPOPT trajectory step takes K fixed beams (the sum, or the min by an
    epigraph variable), so its registration honours several users for every scheme: the
    feature check and the skip rule accept it, and ``run --method ao_ipopt`` on K = 2
    writes designs whose IPOPT step ran and that re-verify from the file."""
    sc = users_scenario(2)
    for scheme in ALL_SCHEMES:
        registry.check_features(sc, "ao_ipopt", scheme)          # raised before: one user
        assert api.why_not(sc, scheme, "ao_ipopt") is None
    planned, skips = api.select(sc, ALL_SCHEMES, ["ao_ipopt"], explicit=False)
    assert planned == {"ao_ipopt": list(ALL_SCHEMES)} and skips == []
    assert api.without_refused(sc, planned, explicit=False) == (planned, [])
    # the min objective: the closed-form beams take it, the SDR step does not
    fair = users_scenario(2, objective="min")
    for scheme in ("mrt", "zf"):
        registry.check_features(fair, "ao_ipopt", scheme)
    with pytest.raises(ScenarioError) as err:
        registry.check_features(fair, "ao_ipopt", "proposed")
    assert err.value.field == "objective" and "joint_nlp" in err.value.fix
    path, out = tmp_path / "k2.toml", tmp_path / "r.h5"
    path.write_text(sc.to_toml(), encoding="utf-8")
    code = app.main(["run", "--scenario", str(path), "--method", "ao_ipopt", "--schemes",
                     "proposed,mrt", "--options", '{"ao": {"max_outer": 2}}',
                     "--out", str(out), "--quiet"])
    assert code == 0
    stored, results = results_file.read_results(out)
    assert stored == sc and sorted(results) == [("mrt", "ao_ipopt"), ("proposed", "ao_ipopt")]
    for r in results.values():
        assert_verified_ao(sc, r)
        assert "exact-trajectory/casadi-ipopt" in r.stats["solver"], r.stats["solver"]
    moved = results[("proposed", "ao_ipopt")].trajectory_m
    assert not np.allclose(moved, secrecy.straight_trajectory(sc))   # the trajectory moved


def test_min_objective_with_mrt_raises_the_least_user() -> None:
    sc = users_scenario(2, objective="min")
    r = api.solve(sc, "mrt", "ao")
    assert_verified_ao(sc, r)
    per_user = secrecy.user_secrecy_rates(sc, r.trajectory_m, r.b, r.A_s).mean(axis=1)
    assert r.objective == pytest.approx(per_user.min(), rel=1e-12)  # min_k of the averages
    assert len(r.objective_history) > 1 and r.objective_history[-1] > r.objective_history[0]


def test_hand_gradients_match_finite_differences() -> None:
    sc = users_scenario(3, target_m=[(250.0, 480.0), (100.0, 300.0)],
                        eavesdropper_m=[(350.0, 500.0), (-100.0, 200.0)])
    for cancels in (False, True):
        sc = sc.replace(eavesdropper_cancels_streams=cancels)
        rng = np.random.default_rng(3)
        N, K, M = sc.slots, sc.n_users, sc.antennas
        rho = secrecy.straight_trajectory(sc) + rng.normal(0.0, 20.0, (N, 2))
        b = (rng.normal(size=(N, K, M)) + 1j * rng.normal(size=(N, K, M))) * 0.1
        G = rng.normal(size=(N, M, M)) + 1j * rng.normal(size=(N, M, M))
        A = 0.01 * G @ np.conj(np.swapaxes(G, 1, 2))
        t = multiuser_trajectory.users_terms(sc, rho, b, A)
        v = secrecy.evaluate(sc, rho, b, A)
        assert t["rate_u"] == pytest.approx(v.rate_u, rel=1e-10)          # vs the model
        assert t["rate_e"] == pytest.approx(v.rate_e, rel=1e-10)
        assert t["target"] - 1.0 == pytest.approx(v.target_margin, rel=1e-9, abs=1e-12)
        assert 1.0 - t["cap"] == pytest.approx(v.eavesdropper_margin, rel=1e-9, abs=1e-12)
        step = 1e-4  # metres: central differences, error O(step^2) ~ 1e-9 relative
        for axis in (0, 1):
            d = np.zeros_like(rho)
            d[:, axis] = step
            up, down = (multiuser_trajectory.users_terms(sc, rho + s * d, b, A)
                        for s in (1.0, -1.0))
            for key in ("rate_u", "rate_e", "target", "cap"):
                fd = (up[key] - down[key]) / (2 * step)
                assert t[f"grad_{key}"][..., axis] == pytest.approx(fd, rel=1e-5, abs=1e-10)


@pytest.mark.parametrize("objective", ["sum", "min"])
def test_the_subproblem_predicts_the_first_order_gain(objective: str) -> None:
    # (P5.l)'s scaling (g = grad V / N per user, z the displacement over V_max, the epigraph
    # of the least user): its predicted gain is the objective's change to first order
    sc = Scenario(slots=6, antennas=4, user_m=[(0.0, 60.0), (200.0, 300.0)],
                  objective=objective)
    r = api.solve(sc, "mrt", "ao", options={"ao": {"max_outer": 1}})
    rho, b, A = r.trajectory_m, r.b, r.A_s
    prob, load = multiuser_trajectory.users_problem(sc, b, A, True)
    load(rho)
    f0 = secrecy.average_secrecy_rate(sc, rho, b, A)
    errors = []
    for radius in (1e-2, 1e-3):
        prob.radius.value = radius
        assert conic.solve(prob.problem, "clarabel", {"warm_start": False}).solved
        cand = rho.copy()
        cand[1:-1] += sc.v_step_m * prob.z.value
        gain = secrecy.average_secrecy_rate(sc, cand, b, A) - f0
        assert prob.predicted() > 0.0 and gain > 0.0
        errors.append(abs(gain / prob.predicted() - 1.0))
    assert errors[1] < 2e-3 and errors[1] < errors[0]  # O(radius): the error shrinks with it


def test_per_user_lines_in_the_table(proposed_k2) -> None:
    sc, r = proposed_k2
    table = format_table({"proposed": r}, scenario=sc)
    v = verify(sc, r.trajectory_m, r.b, r.A_s)
    k1, k2 = v.user_secrecy_rate_bps_hz.mean(axis=0)
    assert f"    users: 1 {k1:.4f}  2 {k2:.4f}" in table.splitlines()
    assert user_rates_line(sc, r) == f"    users: 1 {k1:.4f}  2 {k2:.4f}"


def test_per_user_rates_in_the_json(proposed_k2) -> None:
    sc, r = proposed_k2
    (row,) = common.results_json([r], scenario=sc)
    v = verify(sc, r.trajectory_m, r.b, r.A_s)
    assert row["user_secrecy_rates_bps_hz"] == pytest.approx(
        v.user_secrecy_rate_bps_hz.mean(axis=0).tolist(), rel=1e-12)
    assert sum(row["user_secrecy_rates_bps_hz"]) == pytest.approx(r.objective, rel=1e-12)
    assert row["sdr_slots"] == r.stats["sdr_slots"] > 0
    one = Scenario(slots=6, antennas=4)
    (plain,) = common.results_json([api.solve(one, "mrt", "ao")], scenario=one)
    assert "user_secrecy_rates_bps_hz" not in plain and "sdr_slots" not in plain


def test_one_user_table_has_no_user_line() -> None:
    sc = Scenario(slots=6, antennas=4)
    r = api.solve(sc, "straight_flight", "ao")
    table = format_table({"straight_flight": r}, scenario=sc)
    assert "users:" not in table and len(table.splitlines()) == 3  # head, rule, one row


def test_run_prints_the_users_under_each_row(tmp_path, capsys) -> None:
    sc = users_scenario(2)
    path = tmp_path / "k2.toml"
    path.write_text(sc.to_toml(), encoding="utf-8")
    code = app.main(["run", "--scenario", str(path), "--schemes", "mrt,zf",
                     "--out", str(tmp_path / "r.h5"), "--quiet"])
    assert code == 0
    lines = capsys.readouterr().out.splitlines()
    for scheme in ("mrt", "zf"):
        row = next(i for i, ln in enumerate(lines) if ln.startswith(scheme))
        assert lines[row + 1].startswith("    users: 1 ") and " 2 " in lines[row + 1]
    k3 = Scenario(slots=6, antennas=2, user_m=USERS)
    path.write_text(k3.to_toml(), encoding="utf-8")
    code = app.main(["run", "--scenario", str(path), "--schemes", "zf",
                     "--out", str(tmp_path / "z.h5"), "--quiet"])
    assert code == 2 and "user_m" in capsys.readouterr().err
    assert not (tmp_path / "z.h5").exists()


def _saturated_caps_case():
    """K = 2, M = 4, N = 8 (placement 0 of scripts/bench_users.py's generator): the K-user SDR
    design at the straight flight meets the eavesdropper's cap (13d) with equality at some
    slots (the sensing covariance jams it up to the cap)."""
    from nlp_isac.core.scenario import random_scenario
    sc = random_scenario(26, 0, Scenario(antennas=4, slots=8), users=2)
    rho = secrecy.straight_trajectory(sc)
    bf = multiuser_step.users_sdr(sc, rho, spec=SCHEMES["proposed"], init=None,
                                  options=BeamformingOptions())
    assert bf.feasible
    assert np.min(secrecy.margins(sc, rho, bf.b, bf.A_s).eavesdropper) < 1e-9  # saturated
    return sc, rho, bf


def test_a_broken_cap_raises_its_curvature_bound_and_the_resolve_holds() -> None:
    # the linearized cap lets the beampattern's curvature break the true cap at a radius of
    # V_max / 5; learn() bounds that curvature at the broken rows only (2 of the 6 interior
    # slots here), and the re-solve at the same radius gives a step the true constraints
    # accept
    sc, rho, bf = _saturated_caps_case()
    prob, load = multiuser_trajectory.users_problem(sc, bf.b, bf.A_s, True)
    accept = trajectory_sca.fixed_beam_acceptor(sc, bf.b, bf.A_s, caps=True, tol=1e-9)
    f0, _ = accept(rho)
    load(rho)
    prob.radius.value = 0.2
    assert conic.solve(prob.problem, "clarabel", {"warm_start": False}).solved
    cand = rho.copy()
    cand[1:-1] += sc.v_step_m * prob.z.value
    f1, ok = accept(cand)
    assert not ok and f1 > f0                        # better, but over the true cap
    broken = secrecy.margins(sc, cand, bf.b, bf.A_s).eavesdropper[0, 1:-1] < -1e-9
    assert prob.learn(cand)
    curv = prob.caps[0][3].value
    assert 0 < np.sum(broken) < broken.size
    assert np.all(curv[broken] > 0.0) and np.all(curv[~broken] == 0.0)
    assert np.all(prob.floors[0][3].value == 0.0)    # the floors held: nothing learned
    assert conic.solve(prob.problem, "clarabel", {"warm_start": False}).solved
    again = rho.copy()
    again[1:-1] += sc.v_step_m * prob.z.value
    f2, ok2 = accept(again)
    assert ok2 and f2 > f0
    # a new step (new beams) forgets the bounds
    prob2, _ = multiuser_trajectory.users_problem(sc, bf.b, bf.A_s, True)
    assert prob2 is prob and np.all(prob.caps[0][3].value == 0.0)


def test_the_k_user_step_goes_past_a_saturated_cap(monkeypatch) -> None:
    # with the paper's rule (halve on every rejected step) the trust region collapses onto
    # the saturated caps; bounding their curvature gains several times more in the step
    # (the bound corrections, which every step gets first, off in both runs: they alone
    # also get past it)
    sc, rho, bf = _saturated_caps_case()
    spec = SCHEMES["proposed"]
    monkeypatch.setattr(trajectory_sca, "correct_bounds", lambda *a, **k: False)
    learned = trajectory_sca.optimize_trajectory_sca(sc, rho, bf.b, bf.A_s, spec=spec)
    monkeypatch.setattr(multiuser_trajectory.UsersTrustRegionProblem, "learn",
                        lambda self, candidate: False)
    halved = trajectory_sca.optimize_trajectory_sca(sc, rho, bf.b, bf.A_s, spec=spec)
    assert halved.message == "trust region below its minimum radius"
    assert learned.objective - bf.objective > 3.0 * (halved.objective - bf.objective) > 0.0


def _counting(monkeypatch) -> list[dict]:
    """Every conic solve's options, in order (`conic.solve` and each program of
    `conic.clarabel_batch` wrapped)."""
    calls: list[dict] = []
    real, batch = conic.solve, conic.clarabel_batch

    def counted(problem, solver, options):
        calls.append(dict(options))
        return real(problem, solver, options)

    def counted_batch(q, A, b, cones, options):
        calls.extend(dict(options) for _ in range(len(q)))
        return batch(q, A, b, cones, options)

    monkeypatch.setattr(conic, "solve", counted)
    monkeypatch.setattr(conic, "clarabel_batch", counted_batch)
    return calls


def test_a_slot_met_again_is_not_solved_again(monkeypatch) -> None:
    # the K-user slot design is a function of its inputs: the straight flight solved after
    # proposed's straight candidate (the same slots) costs no solve and gives the same arrays
    # and counts
    sc = users_scenario(2)
    rho = secrecy.straight_trajectory(sc)
    monkeypatch.setattr(multiuser_step, "_SLOTS", type(multiuser_step._SLOTS)())
    calls = _counting(monkeypatch)
    spec, bf = SCHEMES["proposed"], BeamformingOptions()
    first = multiuser_step.users_sdr(sc, rho, spec=spec, init=None, options=bf)
    solved = len(calls)
    assert solved >= sc.slots                       # at least one SDP a slot
    again = multiuser_step.users_sdr(sc, rho, spec=spec, init=None, options=bf)
    assert len(calls) == solved                     # nothing solved the second time
    assert np.array_equal(again.b, first.b) and np.array_equal(again.A_s, first.A_s)
    assert again.iterations == first.iterations and again.objective == first.objective
    again.b[0] = 0.0                                # a copy: the memory is not aliased
    third = multiuser_step.users_sdr(sc, rho, spec=spec, init=None, options=bf)
    assert np.array_equal(third.b, first.b)
    # another slot input (the caps off) or another start is solved
    multiuser_step.users_sdr(sc, rho, spec=SCHEMES["no_sensing_security"], init=None,
                             options=bf)
    assert len(calls) > solved
    # a bounded memory
    assert len(multiuser_step._SLOTS) <= multiuser_step.SLOT_MEMORY


def test_the_k_user_sdps_skip_clarabels_refinement_to_the_same_design(monkeypatch) -> None:
    # the K-user per-slot SDPs ask Clarabel for no iterative refinement (a third of each
    # solve at K = 4, M = 8); the design is the one the refined solves give, to 1e-6
    sc = users_scenario(2)
    inp = _straight_slot(sc, 2)
    calls = _counting(monkeypatch)
    opts = multiuser.MultiuserOptions()
    fast = multiuser_step.subspace_sdr_design(inp, opts, None)
    assert calls and all(c.get("iterative_refinement_enable") is False for c in calls)
    monkeypatch.setattr(conic, "CLARABEL_SDP_OPTIONS", {})
    refined = multiuser_step.subspace_sdr_design(inp, opts, None)
    assert "iterative_refinement_enable" not in calls[-1]
    assert fast.feasible and refined.feasible
    assert fast.value == pytest.approx(refined.value, rel=1e-6)
    # one user: the paper's SDR step keeps Clarabel's defaults
    one = Scenario(slots=4, antennas=4)
    del calls[:]
    api.solve(one, "straight_flight", "ao")
    assert calls and all("iterative_refinement_enable" not in c for c in calls)


def test_no_gaussian_candidates_for_a_rank_one_relaxation(monkeypatch) -> None:
    # every B_k rank one: each Gaussian candidate is the Lemma-1 beam up to a phase per user,
    # so none is drawn; drawn anyway (the previous rule), the best of them gains < 1e-5
    sc = users_scenario(2)
    inp = _straight_slot(sc, 2)
    drawn = []
    real = multiuser_sdr.randomized
    monkeypatch.setattr(multiuser_sdr, "randomized",
                        lambda *a: drawn.append(a[3]) or real(*a))
    opts = multiuser.MultiuserOptions(refine=False)
    d = multiuser_sdr.sdr_design(inp, opts)
    assert d.rank_one and d.feasible and drawn == [0] and d.stats["kept_candidate"] == 0
    B, A, _ = multiuser_sdr.sdr_sca(inp, opts)
    best = max(multiuser.design(inp, b, As).value
               for b, As in real(inp, B, A, opts.candidates, opts.seed))
    assert best <= d.value + 1e-5
    # not rank one: the candidates are drawn
    monkeypatch.setattr(multiuser_sdr, "rank_ratios", lambda B, zero_w=0.0: np.ones(len(B)))
    d = multiuser_sdr.sdr_design(inp, opts)
    assert not d.rank_one and drawn[-1] == opts.candidates


def test_remembered_slot_designs_stay_within_their_byte_budget(monkeypatch) -> None:
    # an A_s is M x M: the memory counts bytes as well as entries (at M = 1024, 512 entries
    # would hold 8 GB); a budget of two designs keeps at most two, the newest
    sc = users_scenario(2)
    rho = secrecy.straight_trajectory(sc)
    monkeypatch.setattr(multiuser_step, "_SLOTS", type(multiuser_step._SLOTS)())
    spec, bf = SCHEMES["proposed"], BeamformingOptions()
    first = multiuser_step.users_sdr(sc, rho, spec=spec, init=None, options=bf)
    one = multiuser_step._design_bytes(next(iter(multiuser_step._SLOTS.values())))
    assert one == (first.b[0].nbytes + first.A_s[0].nbytes
                   + 8 * sc.n_users)          # b (K, M), A_s (M, M), secrecy (K,)
    assert len(multiuser_step._SLOTS) >= sc.slots
    monkeypatch.setattr(multiuser_step, "_SLOTS", type(multiuser_step._SLOTS)())
    monkeypatch.setattr(multiuser_step, "SLOT_MEMORY_BYTES", 2 * one)
    multiuser_step.users_sdr(sc, rho, spec=spec, init=None, options=bf)
    assert 1 <= len(multiuser_step._SLOTS) <= 2
