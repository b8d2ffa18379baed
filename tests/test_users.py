"""Several users: the scenario keys, the K-user model (hand-computed SINRs and rates, sum and
min objectives, the cautious eavesdropper), K = 1 bit for bit the paper's numbers, the one
slot algebra over numpy and CasADi for K = 2, the verifier and the disk worst case per
stream, the results file with a user axis, the input checks, and the methods refusing
K > 1 with the feature message."""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import xarray as xr

from nlp_isac.cli import app
from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.result import Result, Status, beams, design_arrays, single_beam
from nlp_isac.core.scenario import (
    MIN_USER_SEPARATION_M,
    Scenario,
    check_user_count,
    paper_scenario,
    place_nodes,
    random_positions,
    random_scenario,
)
from nlp_isac.io import results_file
from nlp_isac.methods import api
from nlp_isac.model import nodes, report, secrecy, uncertainty
from nlp_isac.model.verify import verify
from nlp_isac.symbolic.ops import CASADI

DATA = Path(__file__).resolve().parents[1] / "data"
#: Two users, the paper's target and eavesdropper.
TWO = paper_scenario().replace(user_m=((250.0, 520.0), (330.0, 430.0)))


def random_design(sc: Scenario, seed: int = 0, scale: float = 0.1
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A random (rho, b (N, K, M), A_s PSD) near the straight flight."""
    rng = np.random.default_rng(seed)
    N, M, K = sc.slots, sc.antennas, sc.n_users
    rho = secrecy.straight_trajectory(sc) + rng.normal(0.0, 10.0, (N, 2))
    b = scale * (rng.normal(size=(N, K, M)) + 1j * rng.normal(size=(N, K, M)))
    X = scale * (rng.normal(size=(N, M, M)) + 1j * rng.normal(size=(N, M, M)))
    return rho, b, X @ np.conj(np.swapaxes(X, -1, -2))


# --------------------------------------------------------------------------- the scenario
def test_user_m_takes_a_list_and_k1_serializes_as_before() -> None:
    sc = paper_scenario()
    assert sc.n_users == 1 and sc.users.tolist() == [[250.0, 520.0]]
    assert len(sc.to_dict()) == 15 and "objective" not in sc.to_dict()
    assert "eavesdropper_cancels_streams" not in sc.to_toml()
    assert Scenario.from_toml(DATA / "paper_default.toml") == sc
    assert sc.replace(user_m=[[250.0, 520.0]]) == sc          # a one-point list: the point
    assert sc.features == frozenset() and sc.roles == ("user", "target", "eavesdropper")
    two = TWO.replace(objective="min", eavesdropper_cancels_streams=True)
    assert two.n_users == 2 and two.features == {"multiple_users", "max_min_fairness"}
    assert TWO.features == {"multiple_users"}           # the sum objective asks for no more
    assert two.roles[:3] == ("user", "user", "target")
    assert two.nodes_m[:2].tolist() == [[250.0, 520.0], [330.0, 430.0]]
    text = two.to_toml()
    assert 'objective = "min"' in text and "eavesdropper_cancels_streams = true" in text
    assert Scenario.from_toml_text(text) == two


@pytest.mark.parametrize(("changes", "field", "words"), [
    ({"user_m": ((250.0, 520.0), (250.5, 520.0))}, "user_m", "coincident"),
    ({"user_m": ((250.0, 520.0), (350.0, 500.6))}, "user_m", "on top of it"),
    ({"objective": "max"}, "objective", '"min"'),
    ({"eavesdropper_cancels_streams": 1}, "eavesdropper_cancels_streams", "true or false"),
    ({"user_m": ()}, "user_m", "empty"),
])
def test_bad_user_keys_name_the_field(changes: dict, field: str, words: str) -> None:
    with pytest.raises(ScenarioError) as exc:
        paper_scenario().replace(**changes)
    assert exc.value.field == field and words in str(exc.value)


def test_the_separation_rule_is_one_metre_and_only_for_several_users() -> None:
    assert MIN_USER_SEPARATION_M == 1.0
    TWO.replace(user_m=((250.0, 520.0), (351.0, 500.0)))            # 1 m: admitted
    # one user on an eavesdropper stays the paper's admitted problem (its secrecy is 0)
    assert paper_scenario().replace(user_m=(350.0, 500.0)).n_users == 1
    with pytest.raises(ScenarioError, match="zero-forcing serves at most 1"):
        check_user_count(TWO, 1, "zero-forcing")
    check_user_count(TWO, 2, "zero-forcing")


def test_a_user_on_an_eavesdropper_exits_2_before_any_solve(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "s.toml"
    path.write_text("user_m = [[250.0, 520.0], [350.2, 500.0]]\n", encoding="utf-8")
    assert app.main(["run", "--scenario", str(path), "--out", str(tmp_path / "r.h5"),
                     "--quiet"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "user_m" in err[0] and "1 m" in err[0], err
    assert not (tmp_path / "r.h5").exists()


def test_random_users_keep_the_one_user_placement() -> None:
    one = random_positions(3, 4)
    three = random_positions(3, 4, users=3)
    assert three.shape == (4, 5, 2)
    np.testing.assert_array_equal(three[:, 0], one[:, 0])           # user 1
    np.testing.assert_array_equal(three[:, 3:], one[:, 1:])         # target, eavesdropper
    sc = random_scenario(3, 1, users=3)
    assert sc.n_users == 3 and np.array_equal(sc.nodes_m, three[1])
    assert place_nodes(paper_scenario(), three[1], users=3) == sc


# --------------------------------------------------------------------------- the model
def _tiny_nodes(sc: Scenario, h_u: np.ndarray, h_e: np.ndarray, phi_t: np.ndarray
                ) -> nodes.Nodes:
    """`Nodes` of one slot with explicit channels (K users, one target, one eavesdropper)."""
    h = np.concatenate([h_u, phi_t, h_e])[:, None, :].astype(complex)
    rows = nodes.EavesdropperRows(np.array([0]), np.ones((1, 1)), np.array([True]),
                                  np.ones((1, 1), bool))
    return nodes.Nodes(np.zeros((1, 2)), np.ones((h.shape[0], 1)), h, h, rows,
                       np.array([[2.0]]), np.array([[40.0]]), n_users=len(h_u))


@pytest.mark.parametrize("cancels", [False, True])
def test_hand_computed_two_user_slot(cancels: bool) -> None:
    """M = 2, explicit vectors: h_1 = (1, 0), h_2 = (0, 1), h_e = (1, 1), b_1 = (2, 1),
    b_2 = (1, 3), A_s = diag(0.5, 0.25), target Phi_t = (1, -1)."""
    sc = TWO.replace(antennas=2, eavesdropper_cancels_streams=cancels)
    nd = _tiny_nodes(sc, np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([[1.0, 1.0]]),
                     np.array([[1.0, -1.0]]))
    b = np.array([[[2.0, 1.0], [1.0, 3.0]]], dtype=complex)                # (N, K, M)
    A = np.diag([0.5, 0.25]).astype(complex)[None]
    v = secrecy.users_algebra(secrecy.user_gains(sc, nd, b, A))
    # |h_k^H b_j|^2: user 1 (4 own, 1 from b_2), user 2 (9 own, 1 from b_1); h_k^H A h_k
    sinr_1, sinr_2 = 4.0 / (1.0 + 0.5 + 1.0), 9.0 / (1.0 + 0.25 + 1.0)
    assert (sinr_1, sinr_2) == (1.6, 4.0)
    # eavesdropper: |h_e^H b_1|^2 = 9, |h_e^H b_2|^2 = 16, h_e^H A h_e = 0.75
    other = (0.0, 0.0) if cancels else (16.0, 9.0)
    sinr_e = (9.0 / (other[0] + 0.75 + 1.0), 16.0 / (other[1] + 0.75 + 1.0))
    np.testing.assert_allclose(v.sinr_u[:, 0], [sinr_1, sinr_2], rtol=1e-15)
    np.testing.assert_allclose(v.sinr_e[:, 0, 0], sinr_e, rtol=1e-15)
    want_u = [math.log2(1 + sinr_1), math.log2(1 + sinr_2)]
    want_e = [math.log2(1 + s) for s in sinr_e]
    np.testing.assert_allclose(v.rate_u[:, 0], want_u, rtol=1e-15)
    np.testing.assert_allclose(v.rate_e[:, 0, 0], want_e, rtol=1e-15)
    np.testing.assert_allclose(v.secrecy_diff[:, 0, 0], np.subtract(want_u, want_e),
                               rtol=1e-13)
    # the beampattern of the whole covariance: |Phi^H b_1|^2 + |Phi^H b_2|^2 + Phi^H A Phi
    assert v.zeta_t[0, 0] == pytest.approx(1.0 + 4.0 + 0.75, rel=1e-15)
    assert v.zeta_e[0, 0] == pytest.approx(9.0 + 16.0 + 0.75, rel=1e-15)
    assert v.target_margin[0, 0] == pytest.approx(5.75 / 2.0 - 1.0, rel=1e-15)
    assert v.eavesdropper_margin[0, 0] == pytest.approx(1.0 - 25.75 / 40.0, rel=1e-15)
    # the power: ||b_1||^2 + ||b_2||^2 + tr A_s = 5 + 10 + 0.75
    assert secrecy.power_w(b, A)[0] == pytest.approx(15.75, rel=1e-15)
    if not cancels:  # user 1's secrecy is positive, user 2's is clipped at 0 elsewhere
        assert want_u[0] > want_e[0] and want_u[1] > want_e[1]


def test_the_model_against_an_explicit_formula_and_both_objectives() -> None:
    rho, b, A = random_design(TWO, seed=1)
    nd = nodes.nodes(TWO, rho)
    g = nd.h                                                          # (K + T + J, N, M)

    def gain(v, x):
        return np.abs(np.einsum("ni,ni->n", v.conj(), x)) ** 2

    def quad(v):
        return np.real(np.einsum("ni,nij,nj->n", v.conj(), A, v))

    r_u = np.stack([np.log2(1 + gain(g[k], b[:, k]) / (gain(g[k], b[:, 1 - k]) + quad(g[k])
                                                         + 1)) for k in range(2)])
    h_e = g[nd.eavesdroppers][0]
    r_e = np.stack([np.log2(1 + gain(h_e, b[:, k]) / (gain(h_e, b[:, 1 - k]) + quad(h_e) + 1))
                    for k in range(2)])
    ru, re = secrecy.rates(TWO, rho, b, A)
    np.testing.assert_allclose(ru, r_u, rtol=1e-13)
    np.testing.assert_allclose(re, r_e, rtol=1e-13)
    per_user = np.maximum(r_u - r_e, 0.0)
    np.testing.assert_allclose(secrecy.user_secrecy_rates(TWO, rho, b, A), per_user,
                               rtol=1e-12, atol=1e-15)
    total = secrecy.average_secrecy_rate(TWO, rho, b, A)
    assert total == pytest.approx(np.mean(per_user.sum(axis=0)), rel=1e-12)
    low = secrecy.average_secrecy_rate(TWO.replace(objective="min"), rho, b, A)
    assert low == pytest.approx(np.min(per_user.mean(axis=1)), rel=1e-12)
    assert low <= total / 2 + 1e-15
    np.testing.assert_allclose(secrecy.secrecy_rate(TWO, rho, b, A), per_user.sum(axis=0),
                               rtol=1e-12)
    # a cautious eavesdropper hears each stream without the other: never a lower rate
    _, re_c = secrecy.rates(TWO.replace(eavesdropper_cancels_streams=True), rho, b, A)
    assert np.all(re_c >= re) and np.any(re_c > re * (1 + 1e-6))
    # the beampattern and the power are those of the whole covariance
    mg = secrecy.margins(TWO, rho, b, A)
    E = np.einsum("nki,nkj->nij", b, b.conj()) + A
    phi_t = nd.phi[nd.targets][0]
    zeta = np.real(np.einsum("ni,nij,nj->n", phi_t.conj(), E, phi_t))
    np.testing.assert_allclose(mg.target[0], zeta / nd.floor_w[0] - 1, rtol=1e-12)
    power = np.sum(np.abs(b) ** 2, axis=(1, 2)) + np.real(np.trace(A, axis1=1, axis2=2))
    np.testing.assert_allclose(mg.power, 1 - power / TWO.p_max_w, rtol=1e-12)


@pytest.mark.parametrize("radius", [0.0, 12.0])
def test_k1_is_the_paper_model_bit_for_bit(radius: float) -> None:
    """A (N, M) beam and the same beam as (N, 1, M) give the same bits everywhere."""
    sc = paper_scenario().replace(eavesdropper_error_m=radius)
    rho, b3, A = random_design(sc, seed=4)
    b = b3[:, 0]
    ru, re = secrecy.rates(sc, rho, b, A)
    ru3, re3 = secrecy.rates(sc, rho, b3, A)
    assert ru.shape == (sc.slots,) and ru3.shape == (1, sc.slots)
    assert np.array_equal(ru3[0], ru) and np.array_equal(re3[0], re)
    assert secrecy.average_secrecy_rate(sc, rho, b, A) == \
        secrecy.average_secrecy_rate(sc, rho, b3, A) == \
        secrecy.average_secrecy_rate(sc.replace(objective="min"), rho, b3, A)
    m, m3 = secrecy.margins(sc, rho, b, A), secrecy.margins(sc, rho, b3, A)
    for name in ("target", "eavesdropper", "power"):
        assert np.array_equal(getattr(m, name), getattr(m3, name)), name
    v, v3 = verify(sc, rho, b, A), verify(sc, rho, b3, A)
    assert v.objective == v3.objective
    assert np.array_equal(v.secrecy_rate_bps_hz, np.maximum(ru - re, 0.0))
    assert v3.user_secrecy_rate_bps_hz.shape == (sc.slots, 1)


def test_k1_files_written_before_the_user_axis_read_the_same() -> None:
    """A results file of version 3 (b (N, M): the paper's results as the docs stored them
    before the user axis, kept in tests/data) reads as K = 1 and re-verifies to its stored
    values (1e-12)."""
    import h5py

    path = Path(__file__).resolve().parent / "data" / "results_v3.h5"
    with h5py.File(path, "r") as f:
        assert int(f.attrs["format_version"]) == 3
        stored = {k: float(f[f"solutions/{k}"].attrs["avg_secrecy_rate_bps_hz"])
                  for k in ("proposed/ao", "mrt/ao")}
        b_old = f["solutions/proposed/ao/b"][()]
    sc, res = results_file.read_results(path)
    again = results_file.reverify(sc, res)
    assert b_old.ndim == 2 and np.array_equal(res[("proposed", "ao")].b[:, 0], b_old)
    for key, value in stored.items():
        r = again[tuple(key.split("/"))]
        assert r.verified and r.objective == pytest.approx(value, rel=1e-12, abs=1e-12)


# --------------------------------------------------------------------------- CasADi
def test_casadi_and_numpy_share_the_k_user_algebra() -> None:
    rng = np.random.default_rng(11)
    K, R, T = 2, 3, 2
    sizes = {"signal_u": K, "interference_u": K, "noise_u": K, "signal_e": R,
             "interference_e": R, "noise_e": R, "beam_t": T, "sens_t": T, "floor_t": T,
             "beam_e": R, "sens_e": R, "cap_e": R, "power": 1, "p_max": 1}
    streams = ("signal_u", "signal_e", "beam_t", "beam_e")
    for cancels in (False, True):
        values, syms, flat_syms, flat_vals = {}, {}, [], []
        for name, n in sizes.items():
            count = K if name in streams else 1
            vals = [rng.uniform(0.1, 3.0, n) for _ in range(count)]
            ss = [ca.SX.sym(f"{name}{j}", n) for j in range(count)]
            values[name] = tuple(vals) if name in streams else vals[0]
            syms[name] = tuple(ss) if name in streams else ss[0]
            flat_syms += ss
            flat_vals += vals
        num = secrecy.users_algebra(secrecy.UserGains(**values, cancels=cancels))
        sym = secrecy.users_algebra(secrecy.UserGains(**syms, cancels=cancels), CASADI)
        outs = ("rate_u", "rate_e", "secrecy_diff", "sinr_u", "sinr_e", "zeta_t",
                "target_margin", "eavesdropper_margin", "power_margin")
        f = ca.Function("users", flat_syms, [getattr(sym, k) for k in outs])
        for k, got in zip(outs, f(*flat_vals), strict=True):
            np.testing.assert_allclose(np.asarray(got).ravel(), np.ravel(getattr(num, k)),
                                       rtol=1e-14, atol=1e-15, err_msg=k)
        # stream-major in CasADi: row k R + r is stream k, eavesdropper row r
        assert f(*flat_vals)[1].shape == (K * R, 1)


# --------------------------------------------------------------------------- disks, verifier
def test_the_disk_worst_case_per_stream_against_a_dense_check() -> None:
    sc = TWO.replace(eavesdropper_error_m=15.0)
    rho, b, A = random_design(sc, seed=2)
    wc = uncertainty.worst_case(sc, rho, b, A)
    margin, dense = uncertainty.dense_check(sc, rho, b, A, samples=4000)
    assert wc.rate_e.shape == dense.shape == (2, 1, sc.slots)
    assert np.all(wc.rate_bound >= dense - 1e-12)                    # a rigorous bound
    np.testing.assert_allclose(wc.rate_e, dense, rtol=1e-6, atol=1e-9)
    assert np.all(wc.cap_bound <= margin + 1e-12)
    # each stream's worst position differs: the per-stream search is not one search
    assert not np.allclose(wc.d_rate[0], wc.d_rate[1])
    # the one-beam form is the first stream of a one-user design
    one = uncertainty.worst_case(sc.replace(user_m=sc.user_m[0]), rho, b[:, 0], A)
    assert one.rate_e.shape == (1, sc.slots)


@pytest.mark.parametrize("cancels", [False, True])
def test_the_disk_worst_case_per_stream_by_hand(cancels: bool) -> None:
    """A design seen alike in every direction (every beam and A_s on the first antenna
    element, whose steering entry is 1): each gain is the power on that element, so the SINR
    of eavesdropper j on stream k is p_k / (I_k + d^2 / c2), largest at the disk's nearest
    point d_min = sqrt((||rho - e_j|| - r_j)^2 + D^2); I_k = p_A plus the other stream's
    power unless the eavesdropper cancels streams. The verifier's per-user rates are
    [R_k - max_j R_e,k]^+ with these, and a dense check agrees."""
    sc = TWO.replace(slots=5, eavesdropper_m=((350.0, 500.0), (200.0, 430.0)),
                     gamma_e=(1e-6, 1e-6), eavesdropper_error_m=(20.0, 5.0),
                     eavesdropper_cancels_streams=cancels)
    N, M = sc.slots, sc.antennas
    rho = secrecy.straight_trajectory(sc)
    p = np.array([0.4, 0.1])                  # W on the element, streams 1 and 2
    p_A = 0.05
    b = np.zeros((N, 2, M), complex)
    b[:, :, 0] = np.sqrt(p)
    A = np.zeros((N, M, M), complex)
    A[:, 0, 0] = p_A
    c2, D = sc.beta0 / sc.noise_w, sc.altitude_m
    heard = p_A + (np.zeros(2) if cancels else p[::-1])                    # (K,)
    delta = np.linalg.norm(rho[None] - np.asarray(sc.eavesdropper_m)[:, None], axis=-1)
    r = np.asarray(sc.eavesdropper_error_m)[:, None]
    d_min = np.sqrt(np.maximum(delta - r, 0.0) ** 2 + D * D)              # (J, N)
    hand_e = np.log2(1.0 + p[:, None, None] / (heard[:, None, None] + d_min[None] ** 2 / c2))
    wc = uncertainty.worst_case(sc, rho, b, A)
    np.testing.assert_allclose(wc.rate_e, hand_e, rtol=1e-12)
    np.testing.assert_allclose(wc.d_rate, np.broadcast_to(d_min, (2, *d_min.shape)),
                               rtol=1e-9)
    d_u = np.linalg.norm(rho[None] - sc.users[:, None], axis=-1) ** 2 + D * D   # (K, N)
    I_u = p_A + p[::-1]                       # the users never cancel
    hand_u = np.log2(1.0 + p[:, None] / (I_u[:, None] + d_u / c2))
    hand = np.maximum(hand_u - hand_e.max(axis=1), 0.0)
    v = verify(sc, rho, b, A, caps=False)
    np.testing.assert_allclose(v.user_secrecy_rate_bps_hz.T, hand, rtol=1e-12, atol=1e-15)
    assert v.objective == pytest.approx(hand.mean(axis=1).sum(), rel=1e-12)
    _, dense = uncertainty.dense_check(sc, rho, b, A, samples=4000)
    np.testing.assert_allclose(dense, hand_e, rtol=1e-12)   # d_min is a sample (the end)


def test_the_verifier_recomputes_per_user_rates() -> None:
    rho, b, A = random_design(TWO, seed=3, scale=0.01)
    v = verify(TWO, rho, b, A, caps=False)
    assert v.user_secrecy_rate_bps_hz.shape == (TWO.slots, 2)
    np.testing.assert_array_equal(v.user_secrecy_rate_bps_hz.T,
                                  secrecy.user_secrecy_rates(TWO, rho, b, A))
    assert v.objective == secrecy.average_secrecy_rate(TWO, rho, b, A)
    bad = verify(TWO, rho, b[:, :1], A)
    assert not bad.ok and "b has shape" in bad.reasons[0] and "(24, 2, 4)" in bad.reasons[0]
    rep = report.slot_report(TWO, rho, b, A)
    assert rep.rate_per_user_bps_hz.shape == (2, TWO.slots)
    np.testing.assert_array_equal(rep.secrecy_rate_per_user_bps_hz,
                                  secrecy.user_secrecy_rates(TWO, rho, b, A))
    with pytest.raises(ValueError, match="2 users"):
        _ = rep.rate_user_bps_hz


def test_the_one_design_shape() -> None:
    sc = paper_scenario()
    rho, b3, A = random_design(sc)
    assert beams(b3[:, 0]).shape == (sc.slots, 1, sc.antennas)
    assert design_arrays(sc, rho, b3[:, 0], A)[1].shape == (sc.slots, 1, sc.antennas)
    assert np.array_equal(single_beam(b3), b3[:, 0])
    r = Result("proposed", "ao", Status.CONVERGED, rho, b3[:, 0], A, np.zeros(0))
    assert r.b.shape == (sc.slots, 1, sc.antennas) and np.array_equal(r.beam, b3[:, 0])
    with pytest.raises(ValueError, match="2 users"):
        single_beam(np.zeros((3, 2, 4)))
    with pytest.raises(ValueError, match="expected"):
        design_arrays(TWO, rho, b3[:, 0], A)


# --------------------------------------------------------------------------- storage
def test_a_two_user_results_file_round_trips_and_xarray_reads_it(tmp_path: Path) -> None:
    sc = TWO.replace(objective="min", eavesdropper_cancels_streams=True)
    rho, b, A = random_design(sc, seed=5, scale=0.01)
    v = verify(sc, rho, b, A)
    r = Result("proposed", "ao", Status.CONVERGED, rho, b, A,
               np.array([v.objective]),
               {"solve_time_s": 1.0, "iterations": 1, "solver": "test"}, verified=v.ok,
               objective=v.objective,
               secrecy_rate_bps_hz=v.secrecy_rate_bps_hz)
    path = results_file.write_results(tmp_path / "two.h5", sc, [r])
    sc2, res = results_file.read_results(path)
    assert sc2 == sc and sc2.n_users == 2
    got = res[("proposed", "ao")]
    assert got.b.shape == (sc.slots, 2, sc.antennas) and got.b.tobytes() == b.tobytes()
    again = results_file.reverify(sc2, res)[("proposed", "ao")]
    assert again.verified == v.ok
    assert again.objective == v.objective
    tree = xr.open_datatree(path, engine="h5netcdf")
    try:
        g = tree["solutions/proposed/ao"]
        assert g["b"].dims == ("slot", "user", "antenna")
        assert g["rate_user_bps_hz"].dims == ("slot", "user")
        assert g["secrecy_rate_user_bps_hz"].dims == ("slot", "user")
        assert g["rate_eavesdroppers_bps_hz"].dims == ("eavesdropper", "slot", "user")
        assert tree["user"].values.tolist() == [1, 2]
        assert [str(x) for x in tree["role"].values[:2]] == ["user", "user"]
        np.testing.assert_array_equal(g["secrecy_rate_user_bps_hz"].values,
                                      v.user_secrecy_rate_bps_hz)
        np.testing.assert_array_equal(g["b"].values, b)
        # the stored per-user rates are the model's, user 2 selected by its label
        ru, _ = secrecy.rates(sc, rho, b, A)
        np.testing.assert_array_equal(g["rate_user_bps_hz"].sel(user=2).values, ru[1])
    finally:
        tree.close()


# --------------------------------------------------------------------------- refusals
def test_global_refuses_mrt_with_several_users_naming_the_feature() -> None:
    """``global`` serves K users for the optimized beams (tests/test_global_users.py); its
    bound's reduction does not hold for MRT, which it refuses before any solve."""
    with pytest.raises(ScenarioError) as exc:
        api.check_inputs(TWO, ["mrt"], "global")
    assert exc.value.field == "user_m"
    assert "needs multiple users" in str(exc.value) and "'global'" in str(exc.value)
    assert "scheme mrt" in str(exc.value)
    assert "use method ao" in str(exc.value)   # the K-user AO is named as the fix
    with pytest.raises(ScenarioError, match="multiple users"):
        api.solve(TWO, "mrt", "global")
    api.check_inputs(TWO, ["proposed", "no_sensing_security", "straight_flight"], "global")
    # under "min" the prerequisite is still named first (FEATURES order, not the alphabet)
    with pytest.raises(ScenarioError) as exc:
        api.check_inputs(TWO.replace(objective="min"), ["mrt"], "global")
    assert exc.value.field == "user_m" and "needs multiple users" in str(exc.value)
    assert "use method ao" in str(exc.value)


def test_disks_with_several_users_are_refused_by_the_methods_that_lack_them(
        tmp_path, capsys) -> None:
    """Error disks with K > 1 (feature ``disks_with_users``) are served by the joint NLP and
    by the AO with the IPOPT trajectory step (the SDR beams): ``ao`` (whose trust-region step
    takes no disk) and ``global`` are refused by the API and every subcommand before any
    solve, naming eavesdropper_error_m and the methods that serve them."""
    from nlp_isac.cli import app

    sc = TWO.replace(eavesdropper_error_m=5.0)
    assert "disks_with_users" in sc.features
    able = ("ao_ipopt", "joint_nlp", "joint_nlp_from_ao", "joint_nlp_cold")
    for method in ("ao", "global"):
        with pytest.raises(ScenarioError) as exc:
            api.solve(sc, "proposed", method)
        assert exc.value.field == "eavesdropper_error_m"
        assert f"use method {' or '.join(able)}" in exc.value.fix
        assert api.skip(sc, "proposed", method).able == able
    assert api.skip(sc, "mrt", "ao_ipopt").able == ()     # the closed forms: rows only
    toml = tmp_path / "s.toml"
    toml.write_text(sc.to_toml(), encoding="utf-8")
    for cmd in (["run", "--method", "global"], ["compare", "--methods", "ao,global"],
                ["sweep", "--runs", "1", "--antennas", "4", "--method", "global"]):
        out = tmp_path / f"{cmd[0]}.h5"
        assert app.main([*cmd, "--schemes", "proposed", "--scenario", str(toml),
                         "--out", str(out)]) == 2, cmd
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "eavesdropper_error_m" in err[0], err
        assert "joint_nlp" in err[0], err
        assert not out.exists()
