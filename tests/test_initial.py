"""initial.py: closed forms, the secrecy and MRT beams, the MRT repair, the DP path and the
input check that runs before any solve (exit 2 on the command line)."""

from __future__ import annotations

import itertools

import cvxpy as cp
import designs
import numpy as np
import pytest
import references
import scipy.linalg

from nlp_isac.core.constants import LARGE_M
from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.scenario import Scenario, paper_scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.model import kernels, nodes
from nlp_isac.model import secrecy as model
from nlp_isac.planning import initial
from nlp_isac.steps import closed_forms


def sdp_max_target_gain(sc: Scenario, lk: designs.Links, n: int, caps: bool) -> float:
    """max Phi_t^H E Phi_t over E >= 0, tr E <= P (and Phi_e^H E Phi_e <= cap) by an SDP, W:
    E = P X with every constraint scaled to O(1), solved accurately (`references.solve`)."""
    M, P = sc.antennas, sc.p_max_w
    X = cp.Variable((M, M), hermitian=True)
    pt, pe = lk.phi_t[n], lk.phi_e[n]
    cons = [X >> 0, cp.real(cp.trace(X)) <= 1.0]
    if caps:
        cap = float(nodes.eavesdropper_threshold_w(sc, lk.d_e)[n])
        cons.append(cp.real(pe.conj() @ X @ pe) * (P / cap) <= 1.0)
    return P * references.solve(cp.Problem(cp.Maximize(cp.real(pt.conj() @ X @ pt)), cons))


# --------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("caps", [True, False])
def test_max_target_gain_matches_an_sdp(caps: bool) -> None:
    """The closed form (exact up to round-off) against an accurate SDP: to the reference's
    accuracy, `references.RTOL`. (Clarabel at its defaults returned optimal_inaccurate at
    point 2, its cap violated by 1.3e-5 relative and its value 2.2e-6 above the closed form;
    the closed form agrees with SCS at eps 1e-10 to 2.1e-9.)"""
    rng = np.random.default_rng(3)
    sc = Scenario(antennas=5, gamma_e=3e-7)
    pts = np.column_stack([rng.uniform(150, 450, 6), rng.uniform(350, 650, 6)])
    lk = designs.links(sc, pts)
    closed = closed_forms.max_target_gain_w(sc, nodes.nodes(sc, pts),
                                            caps=caps)[0]
    sdp = [sdp_max_target_gain(sc, lk, n, caps) for n in range(len(pts))]
    np.testing.assert_allclose(closed, sdp, rtol=references.RTOL)
    if caps:   # the cap binds somewhere: the gain is below M P there
        assert np.any(closed < sc.antennas * sc.p_max_w * (1 - 1e-3))
    else:
        np.testing.assert_allclose(closed, sc.antennas * sc.p_max_w)


def test_secrecy_beam_is_the_generalized_eigenvector() -> None:
    rng = np.random.default_rng(0)
    sc = Scenario(antennas=4, gamma_e=1e-3)   # cap far away: the beam keeps full power
    pts = np.column_stack([rng.uniform(200, 400, 5), rng.uniform(400, 600, 5)])
    lk = designs.links(sc, pts)
    b = closed_forms.secrecy_beam(sc, nodes.nodes(sc, pts), caps=True)
    np.testing.assert_allclose(np.linalg.norm(b, axis=1) ** 2, sc.p_max_w, rtol=1e-12)
    eye = np.eye(sc.antennas)

    def ratio(n: int, v: np.ndarray) -> float:
        return float((1 + abs(lk.h_u[n].conj() @ v) ** 2) / (1 + abs(lk.h_e[n].conj() @ v) ** 2))

    for n in range(len(pts)):
        Qu = eye / sc.p_max_w + np.outer(lk.h_u[n], lk.h_u[n].conj())
        Qe = eye / sc.p_max_w + np.outer(lk.h_e[n], lk.h_e[n].conj())
        w, V = scipy.linalg.eigh(Qu, Qe)
        v = V[:, -1] / np.linalg.norm(V[:, -1]) * np.sqrt(sc.p_max_w)
        assert ratio(n, b[n]) == pytest.approx(ratio(n, v), rel=1e-9)
        for _ in range(50):  # no random full-power beam does better
            z = rng.normal(size=sc.antennas) + 1j * rng.normal(size=sc.antennas)
            z *= np.sqrt(sc.p_max_w) / np.linalg.norm(z)
            assert ratio(n, z) <= ratio(n, b[n]) * (1 + 1e-12)


def test_secrecy_beam_and_mrt_beam_respect_the_cap() -> None:
    sc = paper_scenario()
    rho = model.straight_trajectory(sc)
    lk = designs.links(sc, rho)
    cap = nodes.eavesdropper_threshold_w(sc, lk.d_e)
    for b in (closed_forms.secrecy_beam(sc, nodes.nodes(sc, rho), caps=True),
              closed_forms.mrt_beam(sc, rho)):
        assert np.all(kernels.beam_gain(lk.phi_e, b) <= cap)
        assert np.all(np.sum(abs(b) ** 2, axis=1) <= sc.p_max_w * (1 + 1e-12))
    b = closed_forms.mrt_beam(sc, rho)
    # the MRT direction is the user's channel (|cos| = 1)
    cos = abs(np.einsum("ni,ni->n", b.conj(), lk.h_u)) / (
        np.linalg.norm(b, axis=1) * np.linalg.norm(lk.h_u, axis=1))
    np.testing.assert_allclose(cos, 1.0, rtol=1e-12)
    # power is min(P, cap power): full power where the cap does not bind
    gain_full = kernels.beam_gain(lk.phi_e, np.sqrt(sc.p_max_w) * lk.h_u
                                / np.linalg.norm(lk.h_u, axis=1, keepdims=True))
    free = gain_full <= cap
    np.testing.assert_allclose(np.sum(abs(b[free]) ** 2, axis=1), sc.p_max_w, rtol=1e-12)
    np.testing.assert_allclose(kernels.beam_gain(lk.phi_e, b)[~free], cap[~free] * (1 - 1e-7),
                               rtol=1e-9)


# --------------------------------------------------------------------------- the MRT repair
def test_mrt_repair_restores_the_target_floor_at_the_end_point() -> None:
    """At rho_F the MRT beam misses (13c); a sensing beam orthogonal to Phi_e restores it."""
    sc = paper_scenario()
    pts = np.array([sc.start_m, sc.end_m])
    lk = designs.links(sc, pts)
    need = nodes.target_threshold_w(sc, lk.d_t)
    plain = closed_forms.mrt_beam(sc, pts)
    assert kernels.beam_gain(lk.phi_t, plain)[1] < need[1]        # the case repaired
    b, A, ok = closed_forms.mrt_design(sc, pts)
    assert ok.all()
    assert model.beampattern(lk.phi_t, b, A)[1] >= need[1]
    assert np.all(model.power_w(b, A) <= sc.p_max_w)
    # no leakage of the repair towards the eavesdropper; A_s rank one Hermitian PSD
    assert abs(lk.phi_e[1].conj() @ A[1] @ lk.phi_e[1]) < 1e-9 * np.trace(A[1]).real
    np.testing.assert_allclose(A[1], A[1].conj().T, atol=1e-15)
    eig = np.linalg.eigvalsh(A[1])
    assert eig[-1] > 0 and np.all(eig[:-1] > -1e-12 * eig[-1])
    assert np.all(eig[:-1] < 1e-9 * eig[-1])
    # where the MRT beam meets the floor, A_s = 0
    if kernels.beam_gain(lk.phi_t, plain)[0] >= need[0] * (1 + 1e-7):
        assert np.all(A[0] == 0)
    # the repaired design passes the verifier's families at those positions
    assert np.all(kernels.beam_gain(lk.phi_e, b) + np.real(
        np.einsum("ni,nij,nj->n", lk.phi_e.conj(), A, lk.phi_e))
        <= nodes.eavesdropper_threshold_w(sc, lk.d_e))


def test_mrt_repair_is_impossible_with_one_antenna() -> None:
    """M = 1: no direction orthogonal to Phi_e; feasible exactly when P >= gamma_t d_t^2."""
    pts = np.array([[250.0, 480.0]])                      # above the target: d_t = 200 m
    for gamma_t, expect in ((2e-5, True), (3e-5, False)):  # floor 0.8 W / 1.2 W, P = 1 W
        sc = Scenario(antennas=1, gamma_t=gamma_t, gamma_e=1.0)
        b, A, ok = closed_forms.mrt_design(sc, pts)
        assert bool(ok[0]) is expect
        assert np.all(A == 0)
        assert np.sum(abs(b) ** 2) == pytest.approx(sc.p_max_w, rel=1e-12)


# --------------------------------------------------------------------------- the DP path
def brute_force_best(sc: Scenario, value: np.ndarray, xs: np.ndarray, ys: np.ndarray
                     ) -> float:
    """Best sum of the grid value over every flyable grid path with 2 inner slots (N = 4)."""
    V = sc.v_step_m
    tol = 1e-9 * V
    gx, gy = np.meshgrid(xs, ys)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    val = value.ravel()
    start, end = np.asarray(sc.start_m), np.asarray(sc.end_m)
    first = np.flatnonzero(np.linalg.norm(pts - start, axis=1) <= V + tol)
    last = np.flatnonzero(np.linalg.norm(pts - end, axis=1) <= V + tol)
    best = -np.inf
    for i, j in itertools.product(first, last):
        if np.linalg.norm(pts[i] - pts[j]) <= V + tol:
            best = max(best, val[i] + val[j])
    return best


def test_dp_path_is_optimal_on_its_grid_and_flyable() -> None:
    sc = Scenario(slots=4)                      # V = 75 m, 225 m of reach for 200 m
    grid = initial.dp_grid(sc)
    xs, ys, h = grid.xs, grid.ys, grid.spacing_m
    rng = np.random.default_rng(7)
    table = rng.uniform(0.0, 1.0, (len(ys), len(xs)))

    def value(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ix = np.rint((points[:, 0] - xs[0]) / h).astype(int)
        iy = np.rint((points[:, 1] - ys[0]) / h).astype(int)
        return table[iy, ix], np.ones(len(points), bool)

    rho = initial.dp_trajectory(sc, value)
    assert rho.shape == (4, 2)
    np.testing.assert_array_equal(rho[0], sc.start_m)
    np.testing.assert_array_equal(rho[-1], sc.end_m)
    steps = np.linalg.norm(np.diff(rho, axis=0), axis=1)
    assert np.all(steps <= sc.v_step_m * (1 + 1e-9))
    got = float(np.sum(value(rho[1:-1])[0]))
    assert got == pytest.approx(brute_force_best(sc, table, xs, ys), rel=1e-12)


def test_dp_follows_a_hand_made_value() -> None:
    """Value = x coordinate: the path bulges east as far as the speed limit allows."""
    sc = Scenario(slots=8)

    def east(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return points[:, 0], np.ones(len(points), bool)

    rho = initial.dp_trajectory(sc, east)
    straight = model.straight_trajectory(sc)
    assert np.sum(rho[1:-1, 0]) > np.sum(straight[1:-1, 0]) + 50.0
    assert np.all(np.linalg.norm(np.diff(rho, axis=0), axis=1) <= sc.v_step_m * (1 + 1e-9))


def test_dp_reports_the_slot_without_feasible_positions() -> None:
    sc = Scenario(slots=8)

    def band(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # nothing feasible in a band every path must cross (y in [495, 505])
        ok = np.abs(points[:, 1] - 500.0) > 5.0 + 40.0
        return np.ones(len(points)), ok

    with pytest.raises(ScenarioError) as info:
        initial.dp_trajectory(sc, band, what="gamma_t/gamma_e")
    assert info.value.field == "gamma_t/gamma_e"
    assert "slot" in str(info.value) and "lower gamma_t" in str(info.value)


def test_grid_is_anchored_at_the_start_and_covers_the_reach() -> None:
    for sc in (paper_scenario(), Scenario(slots=4), Scenario(slots=200, duration_s=120.0)):
        grid = initial.dp_grid(sc)
        xs, ys, h = grid.xs, grid.ys, grid.spacing_m
        assert np.min(np.abs(xs - sc.start_m[0])) < 1e-9 * h
        assert np.min(np.abs(ys - sc.start_m[1])) < 1e-9 * h
        assert h <= sc.v_step_m * (1 + 1e-12)
        centre = 0.5 * (np.asarray(sc.start_m) + np.asarray(sc.end_m))
        r = 0.5 * sc.max_path_m
        assert xs[0] <= centre[0] - r and xs[-1] >= centre[0] + r
        assert ys[0] <= centre[1] - r and ys[-1] >= centre[1] + r
        assert len(xs) <= 2 * initial.MAX_GRID_SIDE + 8   # bounded for long paths


# --------------------------------------------------------------------------- input checks
def test_check_thresholds_accepts_the_paper_scenario_and_caches_the_path() -> None:
    sc = paper_scenario()
    for spec in SCHEMES.values():
        initial.check_thresholds(sc, spec=spec)
    cands = initial.initial_candidates(sc, spec=SCHEMES["proposed"])
    assert set(cands) == {"dp", "straight"}
    cands["dp"][3] = 0.0                  # a caller's change does not reach the cache
    again = initial.initial_candidates(sc, spec=SCHEMES["proposed"])
    assert not np.array_equal(again["dp"][3], [0.0, 0.0])
    ok, gain, need = initial.slot_feasibility(sc, again["dp"], caps=True)
    assert ok.all() and np.all(gain >= need)


def test_straight_candidate_left_out_when_the_straight_line_fails() -> None:
    sc = Scenario(gamma_t=1.2e-6)           # straight flight infeasible (test_scenario.py)
    cands = initial.initial_candidates(sc, spec=SCHEMES["proposed"])
    assert set(cands) == {"dp"}
    with pytest.raises(ScenarioError):
        initial.check_thresholds(sc, spec=SCHEMES["straight_flight"])


def test_straight_candidate_left_out_when_it_crosses_a_knife_edge_band() -> None:
    """With a 5 m disk every flight of the paper's scenario crosses the band where the
    target's floor meets the disk's cap (`uncertainty.knife_edge`): the straight line
    passes the closed-form test there, but the DP's test of a position rejects it, and so
    must the candidates (its beamforming step finds no design with room: 2 s for nothing
    on the 2-target, 2-eavesdropper scenario of bench_nodes)."""
    from nlp_isac.model import uncertainty

    sc = paper_scenario().replace(eavesdropper_error_m=5.0)
    straight = model.straight_trajectory(sc)
    assert np.any(uncertainty.knife_edge(sc, straight))
    assert initial.slot_feasibility(sc, straight, caps=True)[0].all()
    assert set(initial.initial_candidates(sc, spec=SCHEMES["proposed"])) == {"dp"}
    # without the caps (13d) there is no knife edge
    nss = SCHEMES["no_sensing_security"]
    assert set(initial.initial_candidates(sc, spec=nss)) == {"dp", "straight"}


def test_disk_dp_rounds_check_each_position_once(monkeypatch: pytest.MonkeyPatch) -> None:
    """With disks the DP path is re-run while some slot lacks robust target slack; a
    position's slack depends on the position alone, so the rounds check only positions no
    earlier path visited (the multi-node scenario of bench_nodes: 35 positions, not 72),
    and the path is the one every position's own check gives."""
    sc = Scenario(target_m=((250.0, 480.0), (240.0, 560.0)),
                  eavesdropper_m=((350.0, 500.0), (330.0, 430.0)), eavesdropper_error_m=5.0)
    seen: list[tuple[float, float]] = []
    rounds = []
    real = initial.robust_floor_margin

    def spy(sc: Scenario, rho: np.ndarray) -> np.ndarray:
        rounds.append(len(rho))
        seen.extend(map(tuple, np.asarray(rho).tolist()))
        return real(sc, rho)

    monkeypatch.setattr(initial, "robust_floor_margin", spy)
    initial._dp_path.cache_clear()
    rho = initial._dp_path(sc, True, "optimized")
    assert len(rounds) >= 2                         # the DP was re-run
    assert len(seen) == len(set(seen))              # no position checked twice
    slack = real(sc, rho)[1:-1]
    assert np.all(slack >= initial.DISK_DP_MARGIN)
    initial._dp_path.cache_clear()


def readme_multi(budget: float) -> Scenario:
    """docs/python.md's two-target, two-eavesdropper scenario (5 m disks) with a budget."""
    return Scenario(target_m=((250.0, 480.0), (240.0, 560.0)),
                    eavesdropper_m=((350.0, 500.0), (330.0, 430.0)), eavesdropper_error_m=5.0,
                    energy_budget_j=budget)


def test_budget_start_keeps_off_the_knife_edge_band_within_the_budget() -> None:
    """At 2500 J the DP path is over the budget, and pulling it towards the least-energy
    flight (`energy.within_budget`) puts slots on the knife-edge band, where the AO's
    beamforming step finds no design. The energy-weighted DP start meets the budget on
    positions the DP admits: off the band, with robust target slack."""
    from nlp_isac.model import energy, uncertainty

    sc = readme_multi(2500.0)
    plain = initial._dp_path(sc, True, "optimized")
    assert energy.flight_energy_j(sc, plain) > sc.energy_budget_j
    pulled = energy.within_budget(sc, plain)
    assert np.any(uncertainty.knife_edge(sc, pulled[1:-1]))
    cands = initial.initial_candidates(sc, spec=SCHEMES["proposed"])
    rho = cands["dp (energy-weighted)"]
    assert energy.flight_energy_j(sc, rho) <= sc.energy_budget_j
    assert np.all(np.linalg.norm(np.diff(rho, axis=0), axis=1) <= sc.v_step_m * (1 + 1e-9))
    assert np.array_equal(rho[[0, -1]], [sc.start_m, sc.end_m])
    assert not np.any(uncertainty.knife_edge(sc, rho[1:-1]))
    assert np.all(initial.robust_floor_margin(sc, rho)[1:-1] >= initial.DISK_DP_MARGIN)
    # no candidate without a budget, nor when the DP path already meets it
    assert initial.budget_dp_path(sc.replace(energy_budget_j=None), True) is None
    assert initial.budget_dp_path(sc.replace(energy_budget_j=2600.0), True) is None


def test_dp_leg_cost_trades_proxy_value_for_energy() -> None:
    """dp_trajectory with a leg cost: a larger weight never gives a path of more energy on
    the paper's map, and a huge one flies the least-energy grid path (within 3 % of the
    least flight energy, 1771 J: the grid's steps zigzag about the straight line)."""
    from nlp_isac.model import energy

    sc = paper_scenario()

    def value(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return initial.proxy_value(sc, p, caps=True, beam="optimized")

    def cost(lam: float):
        return lambda L: lam * sc.slot_s * energy.propulsion_power_w(sc, L / sc.slot_s)

    plain = initial.dp_trajectory(sc, value)
    e = [energy.flight_energy_j(sc, initial.dp_trajectory(sc, value, leg_cost=cost(lam)))
         for lam in (0.0, 1e-3, 1e-2, 1e3)]
    assert e[0] == energy.flight_energy_j(sc, plain)
    assert e[0] >= e[1] >= e[2] >= e[3]
    assert e[3] <= energy.min_flight_energy_j(sc) * 1.03
    # a budget below the grid's least-energy path (0.5 % over the least flight energy): that
    # path pulled within the budget (no disk, so no band to land on)
    tight = sc.replace(energy_budget_j=1.005 * energy.min_flight_energy_j(sc))
    assert e[3] > tight.energy_budget_j
    rho = initial.budget_dp_path(tight, True)
    assert rho is not None and energy.flight_energy_j(tight, rho) <= tight.energy_budget_j


def test_infeasible_end_point_is_named() -> None:
    sc = Scenario(gamma_t=1e-3)             # 40 W floor > M P = 4 W everywhere
    with pytest.raises(ScenarioError) as info:
        initial.check_thresholds(sc, spec=SCHEMES["no_sensing_security"])
    assert info.value.field == "gamma_t"
    assert "slot 1" in str(info.value) and "below the floor" in str(info.value)


def test_below_the_floor_message_has_enough_digits_to_be_true() -> None:
    """A gain just under the floor must not print as equal to it."""
    sc = paper_scenario()
    rho = model.straight_trajectory(sc)
    lk = designs.links(sc, rho[:1])
    # choose gamma_t so that the floor (with the 1e-6 margin) is a hair above M P at slot 1
    d2 = float(lk.d_t[0]) ** 2
    bad = Scenario(gamma_t=sc.antennas * sc.p_max_w / d2 * (1 + 1e-7) / (1 + 1e-6) * (1 + 2e-6))
    with pytest.raises(ScenarioError) as info:
        initial.check_fixed_trajectory(bad, rho, caps=False)
    text = str(info.value)
    import re
    gain, floor = (float(x) for x in re.findall(r"gain ([0-9.e+-]+) W is below the floor "
                                                r"gamma_t\*d_t\^2 = ([0-9.e+-]+) W", text)[0])
    assert gain < floor, text


def test_the_proxy_beam_at_many_antennas_is_the_full_pencil_in_the_channels_span(
        monkeypatch) -> None:
    """From `SUBSPACE_MIN_M` antennas on, `secrecy_beam` solves its pencil in the span of
    the user's and the rows' channels: the same secrecy rate and target gain as the M x M
    form (which it no longer builds: at M = 1024 the proxy allocates nothing M x M)."""
    import tracemalloc

    rng = np.random.default_rng(3)
    pts = np.column_stack([rng.uniform(150, 450, 12), rng.uniform(350, 650, 12)])
    for err in (0.0, 5.0):
        sc = Scenario(antennas=64, eavesdropper_error_m=err)
        geo = nodes.nodes(sc, pts, 9)
        fast = closed_forms.secrecy_beam(sc, geo, caps=True)
        with monkeypatch.context() as m:
            m.setattr(closed_forms, "SUBSPACE_MIN_M", 10**9)   # the M x M form
            full = closed_forms.secrecy_beam(sc, geo, caps=True)
        rate = [initial.row_secrecy_rate(geo, b, None) for b in (fast, full)]
        np.testing.assert_allclose(rate[0], rate[1], rtol=1e-9, atol=1e-12)
        assert np.all(rate[1] > 0)   # a real comparison: the rates are not clipped at 0
        gain = [np.abs(np.einsum("kni,ni->kn", geo.phi_t.conj(), b)) ** 2 for b in (fast, full)]
        np.testing.assert_allclose(gain[0], gain[1], rtol=1e-8)
    sc = Scenario(antennas=1024)
    geo = nodes.nodes(sc, pts, 9)
    tracemalloc.start()
    initial.proxy_value(sc, pts, caps=True, beam="optimized")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 12 * 1024 * 1024 * 16 / 4, peak  # well below one M x M matrix per point



def _random_scenario(rng: np.random.Generator, antennas: int) -> Scenario:
    """Two targets, two eavesdroppers (one with an error disk) at random places of the
    paper's area, random thresholds around the paper's."""
    def place() -> tuple[float, float]:
        return float(rng.uniform(200, 400)), float(rng.uniform(420, 580))

    return Scenario(antennas=antennas, user_m=place(), target_m=(place(), place()),
                    eavesdropper_m=(place(), place()),
                    eavesdropper_error_m=(float(rng.uniform(2, 20)), 0.0),
                    gamma_t=tuple(float(g) for g in 10 ** rng.uniform(-6.5, -5.5, 2)),
                    gamma_e=tuple(float(g) for g in 10 ** rng.uniform(-6, -5, 2)))


def _dense_proxy(monkeypatch: pytest.MonkeyPatch, sc: Scenario, pts: np.ndarray, caps: bool,
                 pencil: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """`proxy_value` of the optimized beam from the steering vectors (LARGE_M forced above
    M): by the full M x M pencil (``pencil``: SUBSPACE_MIN_M forced above M too), else by
    the pencil in the channels' QR span."""
    with monkeypatch.context() as m:
        m.setattr(initial, "LARGE_M", 10**9)
        if pencil:
            m.setattr(closed_forms, "SUBSPACE_MIN_M", 10**9)
        return initial.proxy_value(sc, pts, caps=caps, beam="optimized")


def test_the_proxy_above_large_m_is_the_dense_one_from_the_gram(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Above LARGE_M antennas `proxy_value` (optimized beam) works from the closed-form Gram
    of the steering vectors (`closed_forms.span_gains_w`): the same feasibility and, to
    1e-9 bps/Hz, the same value as the full M x M pencil, on the paper's nodes (with and
    without a disk) and a random scenario (two targets, two eavesdroppers), with and
    without the caps. The tolerance: the Gram route squares the steering vectors'
    condition number (a disk's nine rows are nearly parallel), about 1e-10 measured here;
    near the perpendicular bisector of the user and an eavesdropper (equal distances, equal
    steering vectors) it loses more, and random positions are not on it."""
    antennas = 2 * LARGE_M
    rng = np.random.default_rng(antennas)
    pts = np.column_stack([rng.uniform(150, 450, 60), rng.uniform(350, 650, 60)])
    verdicts = set()
    for sc in (Scenario(antennas=antennas), Scenario(antennas=antennas, eavesdropper_error_m=5.0),
               _random_scenario(rng, antennas)):
        for caps in (True, False):
            fast, fast_ok = initial.proxy_value(sc, pts, caps=caps, beam="optimized")
            dense, dense_ok = _dense_proxy(monkeypatch, sc, pts, caps)
            np.testing.assert_array_equal(fast_ok, dense_ok)
            np.testing.assert_allclose(fast, dense, rtol=0, atol=1e-9)
            assert np.sum(dense > 0) > len(pts) // 10     # real values are compared
            verdicts.update(dense_ok.tolist())
    assert verdicts == {True, False}                      # both verdicts are compared


@pytest.mark.parametrize("err", [0.0, 5.0])
def test_the_dp_above_large_m_flies_the_dense_proxys_path(
        monkeypatch: pytest.MonkeyPatch, err: float) -> None:
    """The DP over the Gram proxy picks the path of the DP over the proxy from the steering
    vectors (in the channels' QR span, the form before; paper scenario at 2 LARGE_M
    antennas, with and without a disk; at 1024 antennas, checked once by hand: the same
    path, in 0.04 s against 1.7 s)."""
    sc = Scenario(antennas=2 * LARGE_M, eavesdropper_error_m=err)
    fast = initial.dp_trajectory(sc, lambda p: initial.proxy_value(
        sc, p, caps=True, beam="optimized"))
    dense = initial.dp_trajectory(sc, lambda p: _dense_proxy(monkeypatch, sc, p, True,
                                                             pencil=False))
    np.testing.assert_array_equal(fast, dense)
