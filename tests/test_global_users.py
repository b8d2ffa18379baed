"""Method ``global`` with K >= 2 users: the single-user reduction behind its bound, the bound
above every verified value, the refusals, and K = 1 unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.result import Status
from nlp_isac.core.scenario import Scenario, random_scenario
from nlp_isac.methods import api
from nlp_isac.methods.globalopt import users as gu
from nlp_isac.methods.globalopt.method import per_slot_optimum
from nlp_isac.model import secrecy
from nlp_isac.model.verify import verify
from nlp_isac.steps.multiuser import MultiuserOptions

#: K = 2 on a random placement (the sweep's generator), 6 slots, M = 4.
TWO = random_scenario(26, 0, Scenario(antennas=4, slots=6), users=2)
#: Coarse options: a map of about 25 points, initial cells of side V_max, a small budget, no
#: polish (the bound does not depend on the value but through max(value, .)).
V = TWO.v_step_m
QUICK = {"global": {"grid_spacing_m": V, "raster_spacing_m": V / 4, "cell_m": V,
                    "bound_cells": 16, "pixel_elements": 2e5, "gap_tol": 1e-2,
                    "polish": False}}
#: Value comparisons: the verifier's objective is recomputed from the arrays (1e-9 relative
#: covers the solvers' last digits).
TOL = 1e-9


def _random_design(sc: Scenario, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    N, K, M = sc.slots, sc.n_users, sc.antennas
    rho = secrecy.straight_trajectory(sc) + rng.uniform(-20, 20, (N, 2))
    b = (rng.standard_normal((N, K, M)) + 1j * rng.standard_normal((N, K, M))) * 0.2
    G = rng.standard_normal((N, M, M)) + 1j * rng.standard_normal((N, M, M))
    return rho, b, 0.05 * G @ np.conj(np.swapaxes(G, 1, 2))


@pytest.mark.parametrize("cancels", [False, True])
def test_a_user_of_k_is_a_single_user_design_with_the_others_in_the_sensing_covariance(
        cancels: bool) -> None:
    """The reduction of docs/design/proofs.md: user k's secrecy rate equals (others as noise)
    or is at most (the eavesdropper cancels the streams) the single-user rate of (b_k,
    A_s + sum_{j != k} b_j b_j^H), and every floor, cap and power margin is the same."""
    sc = random_scenario(26, 3, Scenario(antennas=4, slots=6), users=3).replace(
        eavesdropper_cancels_streams=cancels)
    rho, b, A = _random_design(sc, 1)
    ru, re = secrecy.rates(sc, rho, b, A)                              # (K, N) each
    r = secrecy.user_secrecy_rates(sc, rho, b, A)
    mk = secrecy.margins(sc, rho, b, A)
    for k, one in enumerate(gu.single_users(sc)):
        others = [j for j in range(sc.n_users) if j != k]
        Ak = A + np.einsum("njm,njl->nml", b[:, others], b[:, others].conj())
        ru1, re1 = secrecy.rates(one, rho, b[:, k], Ak)
        np.testing.assert_allclose(ru[k], ru1, rtol=1e-12)   # the same interference
        if cancels:
            assert np.all(re[k] >= re1 - 1e-12)
            assert np.any(re[k] > re1 + 1e-3)   # the cancelling eavesdropper is stronger
        else:
            np.testing.assert_allclose(re[k], re1, rtol=1e-12)
        assert np.all(r[k] <= secrecy.user_secrecy_rates(one, rho, b[:, k], Ak)[0] + 1e-12)
        m1 = secrecy.margins(one, rho, b[:, k], Ak)
        for field in ("target", "eavesdropper", "power"):
            np.testing.assert_allclose(getattr(m1, field), getattr(mk, field), rtol=1e-12,
                                       atol=1e-12)


def test_the_k_user_slot_value_is_below_the_sum_of_the_users_certified_optima() -> None:
    """At a few positions the K-user per-slot SDR design (the map's) is at most sum_k F*_k,
    each F*_k the certified (P2) bound of user k alone."""
    pts = np.array([[300.0, 450.0], [280.0, 500.0], [330.0, 560.0], [260.0, 420.0]])
    v, b, A = gu.slot_values(TWO, pts, caps=True, options=MultiuserOptions(max_iterations=3))
    assert np.all(np.isfinite(v)) and np.all(v > 0.0)
    ups = [per_slot_optimum(one, pts, sensing_security=True, rel_tol=5e-4, bound=True)[3]
           for one in gu.single_users(TWO)]
    assert np.all(v <= np.sum(ups, axis=0) + TOL)
    # each user's own rate is below its own F*: the per-user statement, not only the sum
    r = secrecy.user_secrecy_rates(TWO, pts, b, A)
    assert np.all(r <= np.array(ups) + TOL)


@pytest.mark.parametrize("objective", ["sum", pytest.param("min", marks=pytest.mark.slow)])
def test_bound_is_certified_and_above_the_verified_value(objective: str) -> None:
    sc = TWO.replace(objective=objective)
    r = api.solve(sc, "proposed", "global", options=QUICK)
    assert r.verified and r.b.shape == (sc.slots, 2, sc.antennas)
    assert r.stats["bound_certified"] is True
    assert r.stats["users"] == 2
    ub = r.stats["upper_bound_bps_hz"]
    assert np.isfinite(ub) and ub >= r.objective - TOL
    assert r.objective == pytest.approx(verify(sc, r.trajectory_m, r.b, r.A_s).
                                        objective, rel=1e-12)
    assert objective in r.stats["bound_relaxation"]["users"] or "least" in \
        r.stats["bound_relaxation"]["users"]
    if objective == "min":
        per = r.stats["bound_per_user_bps_hz"]
        assert len(per) == 2 and ub == pytest.approx(min(per))
        # the least of the users' averages is at most each user's bound
        per_user = np.mean(secrecy.user_secrecy_rates(sc, r.trajectory_m, r.b, r.A_s), axis=1)
        assert np.all(per_user <= np.asarray(per) + TOL)


@pytest.mark.slow
def test_straight_flight_bound_is_the_users_single_user_bounds_summed_or_least() -> None:
    """On the straight line the K-user bound is, per user, the one-user method's bound of
    that user alone: summed for "sum", the least for "min"."""
    opts = {"global": {"polish": False, "gap_tol": 1e-2}}
    singles = [api.solve(one, "straight_flight", "global", options=opts).stats[
        "upper_bound_bps_hz"] for one in gu.single_users(TWO)]
    for objective, combine in (("sum", sum), ("min", min)):
        r = api.solve(TWO.replace(objective=objective), "straight_flight", "global",
                      options=opts)
        assert r.verified and r.stats["bound_certified"]
        np.testing.assert_allclose(r.stats["bound_per_user_bps_hz"], singles, rtol=1e-12)
        assert r.stats["upper_bound_bps_hz"] == pytest.approx(
            max(combine(singles), r.objective), rel=1e-12)
        assert r.stats["upper_bound_bps_hz"] >= r.objective - TOL


@pytest.mark.slow
def test_a_far_weak_user_keeps_the_bound_finite_and_certified() -> None:
    far = TWO.replace(user_m=(TWO.users[0].tolist(), [900.0, 1200.0]))
    r = api.solve(far, "proposed", "global", options=QUICK)
    assert r.verified and r.stats["bound_certified"]
    assert np.isfinite(r.stats["upper_bound_bps_hz"])
    assert r.stats["upper_bound_bps_hz"] >= r.objective - TOL


def test_mrt_is_refused_with_several_users_naming_the_scheme() -> None:
    """The K = 1 MRT scheme fixes A_s by its beam, so the single-user reduction does not
    hold there: refused before any solve, naming the scheme and the field."""
    with pytest.raises(ScenarioError) as exc:
        api.check_inputs(TWO, ["mrt"], "global")
    assert exc.value.field == "user_m" and "mrt" in str(exc.value)
    assert "global" in str(exc.value)
    assert api.why_not(TWO, "mrt", "global") is not None
    for scheme in ("proposed", "no_sensing_security", "straight_flight"):
        assert api.why_not(TWO, scheme, "global") is None


@pytest.mark.slow
def test_one_user_as_a_one_element_list_is_the_point_form() -> None:
    point = Scenario(slots=6, antennas=4)
    listed = point.replace(user_m=[point.user_m])
    assert listed == point and listed.n_users == 1
    V1 = point.v_step_m
    opts = {"global": {"polish": False, "grid_spacing_m": V1, "raster_spacing_m": V1 / 4,
                       "band_spacing_m": V1 / 2, "bound": False}}
    a = api.solve(point, "proposed", "global", options=opts)
    b = api.solve(listed, "proposed", "global", options=opts)
    assert "users" not in a.stats     # the one-user path
    np.testing.assert_array_equal(a.trajectory_m, b.trajectory_m)
    np.testing.assert_array_equal(a.b, b.b)
    np.testing.assert_array_equal(a.A_s, b.A_s)
    assert a.objective == b.objective and a.stats["dp_value_bps_hz"] == b.stats[
        "dp_value_bps_hz"]


@pytest.mark.slow
def test_bound_is_above_ao_and_joint_nlp_from_ao_and_global_is_not_below_them() -> None:
    """The bound (its value's role is only max(value, .)) is above the designs of the other
    methods on the same scenario, and the polished global design is at least theirs."""
    ao = api.solve(TWO, "proposed", "ao")
    jn = api.solve(TWO, "proposed", "joint_nlp_from_ao", warm_start=ao)
    assert ao.verified and jn.verified and jn.objective >= ao.objective - 1e-6
    bare = api.solve(TWO, "proposed", "global", options=QUICK)
    assert bare.stats["upper_bound_bps_hz"] >= jn.objective - TOL
    opts = {"global": {**QUICK["global"], "polish": True}}
    full = api.solve(TWO, "proposed", "global", options=opts)
    assert full.verified and full.status in (Status.CONVERGED, Status.ITERATION_LIMIT)
    assert full.objective >= jn.objective - 1e-6
    assert full.stats["upper_bound_bps_hz"] >= full.objective - TOL


@pytest.mark.slow
def test_min_objective_global_is_not_below_joint_nlp_and_accepts_a_warm_start() -> None:
    sc = TWO.replace(objective="min")
    jn = api.solve(sc, "proposed", "joint_nlp")
    opts = {"global": {**QUICK["global"], "polish": True}}
    g = api.solve(sc, "proposed", "global", options=opts, warm_start=jn)
    assert g.verified and g.objective >= jn.objective - 1e-6
    assert g.stats["upper_bound_bps_hz"] >= g.objective - TOL
