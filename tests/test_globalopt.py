"""The global method: certified per-position optimum, DP, cell bound, method ``global``."""

from __future__ import annotations

import math

import cvxpy as cp
import designs
import numpy as np
import pytest
import references
from hypothesis import given, settings
from hypothesis import strategies as st

from nlp_isac.core.constants import GLOBAL_DISK_SAMPLES
from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.scenario import Scenario, random_scenario
from nlp_isac.methods.api import solve
from nlp_isac.methods.globalopt import cells, dp, ipm
from nlp_isac.methods.globalopt import method as gm
from nlp_isac.methods.globalopt import position as gp
from nlp_isac.methods.globalopt.method import per_slot_optimum
from nlp_isac.model import kernels, nodes, secrecy
from nlp_isac.model.verify import verify
from nlp_isac.planning import raster
from nlp_isac.steps.sdr import optimize_beamforming


def _points(sc: Scenario, k: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    centre = 0.5 * (np.asarray(sc.start_m) + np.asarray(sc.end_m))
    return centre + rng.uniform(-60.0, 60.0, size=(k, 2))


#: Two targets and two exactly known eavesdroppers, the paper's geometry otherwise.
MULTI = dict(target_m=((250.0, 480.0), (330.0, 420.0)), gamma_t=(1e-6, 5e-7),
             eavesdropper_m=((350.0, 440.0), (260.0, 400.0)))


def _f_cvxpy(sc: Scenario, rho: np.ndarray, t: float, caps: bool) -> float:
    """f(t) by cvxpy over full M x M Hermitian matrices (an independent formulation), every
    target and every (exactly known) eavesdropper from `nodes.nodes`."""
    nd = nodes.nodes(sc, rho[None])
    M, P = sc.antennas, sc.p_max_w
    hu = nd.h[nd.user, 0]
    B = cp.Variable((M, M), hermitian=True)
    A = cp.Variable((M, M), hermitian=True)
    xi = cp.Variable(nonneg=True)

    def q(v: np.ndarray, X: cp.Expression) -> cp.Expression:
        return cp.real(v.conj() @ X @ v)

    cons = [B >> 0, A >> 0, q(hu, A) + xi == 1, cp.real(cp.trace(B + A)) / P <= xi]
    for i, k in enumerate(range(nd.targets.start, nd.targets.stop)):
        tt = sc.gamma_t_all[i] * nd.d[k, 0] ** 2
        cons.append(q(nd.phi[k, 0], B + A) / tt >= xi)
    for j, k in enumerate(range(nd.eavesdroppers.start, nd.eavesdroppers.stop)):
        he, pe = nd.h[k, 0], nd.phi[k, 0]
        cons.append(q(he, B + A) + xi <= t * (q(he, A) + xi))
        if caps:
            cons.append(q(pe, B + A) / (sc.gamma_e_all[j] * nd.d[k, 0] ** 2) <= xi)
    return references.solve(cp.Problem(cp.Maximize(q(hu, B) + 1.0), cons))


#: Accuracy of `gp.solve_f`'s primal estimate f: rows that converge after 30 iterations stop
#: at relative gap and residuals 1e-7 (`ipm.solve_batch`), so f is within a few 1e-7 of
#: f(t) (measured: 1.0e-7 below the reference at worst).
F_RTOL = 1e-6


@pytest.mark.parametrize("antennas,sensing,multi", [(4, True, False), (6, False, False),
                                                   (2, True, False), (4, True, True),
                                                   (6, True, True)])
def test_f_matches_cvxpy_and_upper_is_a_bound(antennas: int, sensing: bool, multi: bool
                                              ) -> None:
    """The batched SDP of f(t), for one and for several targets and eavesdroppers (then the
    steering subspace is all of C^M at M = 4, a 5-dimensional one at M = 6), against an
    accurate reference (`references.solve`). The bound holds to the reference's accuracy;
    the primal estimate ``f`` never exceeds the bound and is within F_RTOL of the
    reference."""
    sc = Scenario(antennas=antennas, **(MULTI if multi else {}))
    pts = _points(sc, 3, antennas)
    data = gp.position_data(sc, pts, caps=sensing)
    keep = np.flatnonzero(gp.max_target_ratio(data) > 1.001)
    assert len(keep) >= 2
    for k in keep[:2]:
        d = data.take(np.array([k]))
        for frac in (0.3, 0.8):
            t = 1.0 + frac * (d.t_max()[0] - 1.0)
            res = gp.solve_f(d, np.array([t]), margin=0.0)
            ref = _f_cvxpy(sc, pts[k], t, sensing)
            assert res.f_upper[0] >= ref * (1 - references.RTOL)
            assert res.f[0] <= res.f_upper[0]
            assert res.f[0] == pytest.approx(ref, rel=F_RTOL)


def test_a_singular_row_leaves_the_batch_instead_of_stopping_it() -> None:
    """A row whose Schur complement is exactly singular (met by the branch and bound's cell
    bounds: LAPACK's "Singular matrix" stopped the whole batch) gets NaN and leaves the
    batch with its last finite point; the other rows are solved as before."""
    rng = np.random.default_rng(5)
    A = rng.normal(size=(3, 4, 4))
    M = A @ np.swapaxes(A, 1, 2) + np.eye(4)
    M[1] = 0.0
    rhs = rng.normal(size=(3, 4))
    out = ipm._solve_rows(M, rhs)
    assert np.all(np.isnan(out[1]))
    want = np.linalg.solve(M[[0, 2]], rhs[[0, 2], :, None])[..., 0]
    np.testing.assert_allclose(out[[0, 2]], want)


def test_dual_bound_is_valid_for_any_dual_point() -> None:
    """The certificate holds for a perturbed (infeasible) dual point too."""
    sc = Scenario()
    d = gp.position_data(sc, _points(sc, 4, 3), caps=True)
    t = 1.0 + 0.5 * (d.t_max() - 1.0)
    prob, tr, xm = gp.f_problem(d, t, margin=0.0)
    res = ipm.solve_batch(prob)
    f = 1.0 + np.real(np.einsum("ki,kij,kj->k", d.u.conj(), res.X[0], d.u))
    rng = np.random.default_rng(0)
    y = res.y + rng.normal(scale=0.05, size=res.y.shape)
    bound = 1.0 - ipm.dual_bound(prob, y, tr, xm)
    assert np.all(bound >= f * (1 - 1e-8))
    # and the unperturbed one is tight
    tight = 1.0 - ipm.dual_bound(prob, res.y, tr, xm)
    np.testing.assert_allclose(tight, f, rtol=1e-6)


def test_closed_form_eigen_of_real_2x2_blocks_matches_lapack() -> None:
    """The IPM's closed-form eigen decomposition of real 2 x 2 blocks (the cell bounds'
    SDPs) agrees with LAPACK, also on diagonal, scalar and nearly singular blocks."""
    rng = np.random.default_rng(2)
    X = rng.normal(size=(500, 2, 2))
    X = X + np.swapaxes(X, 1, 2)
    X[:5] = np.eye(2)
    X[5:10, 0, 1] = X[5:10, 1, 0] = 0.0
    X[10:15] = np.diag([1e-13, 2.0])
    X[15:20] = np.array([[0.0, 0.0], [0.0, -3.0]])
    w, V = ipm._eigh(X)
    np.testing.assert_allclose(w, np.linalg.eigvalsh(X), atol=1e-14 * np.abs(X).max())
    np.testing.assert_allclose(V @ (w[:, :, None] * np.swapaxes(V, 1, 2)), X, atol=1e-13)
    np.testing.assert_allclose(np.swapaxes(V, 1, 2) @ V, np.broadcast_to(np.eye(2), X.shape),
                               atol=1e-14)
    np.testing.assert_allclose(ipm._eigvalsh_min(X), np.linalg.eigvalsh(X)[:, 0], atol=1e-13)


def test_tail_cut_keeps_every_dual_bound_valid(monkeypatch: pytest.MonkeyPatch) -> None:
    """Rows stopped on the batch's tail are unconverged, and their dual points still bound
    f(t) from above (relaxed cell data: real arithmetic). The tail starts early here, so
    that many rows are cut."""
    sc = Scenario()
    centre = _points(sc, 300, 8)
    half = np.full(300, 0.5)
    du_min, _ = cells._distance_range(sc, centre, half, sc.user_m)
    ch = cells.chosen_eavesdropper(sc, centre, half, 0)
    c0, kappa = cells.aligned_transport(*cells.cosine_range(sc.antennas, ch.diff_lo,
                                                            ch.diff_hi))
    d = cells.relaxed_data(sc, du_min, ch, c0, kappa, sensing_security=True)
    assert not np.iscomplexobj(d.u) and not np.iscomplexobj(d.e)
    t = 1.0 + 0.3 * (d.t_max() - 1.0)
    full = gp.solve_f(d, t, margin=0.0)
    monkeypatch.setattr(ipm, "TAIL_ITER", 4)
    cut = gp.solve_f(d, t, margin=0.0, tail=1.0)
    assert np.count_nonzero(full.ok) > 250 and np.count_nonzero(cut.ok) < 10
    assert np.all(cut.f_upper[full.ok] >= full.f[full.ok] * (1.0 - 1e-9))
    np.testing.assert_allclose(cut.f_upper[cut.ok], full.f_upper[cut.ok], rtol=1e-6)


@pytest.mark.parametrize("seed", range(4))
def test_cell_dp_matches_brute_force_over_cell_sequences(seed: int) -> None:
    """The cell DP's total, path and per-slot best sums through each cell against
    enumerating every sequence of cells (links: squares at most V_max apart; slot masks) on
    five slots; with cells left out of some slots too (the branch and bound's pruning)."""
    sc = Scenario(slots=5, start_m=(0.0, 0.0), end_m=(30.0, 0.0), v_max_m_s=5.0)  # 12 m/slot
    rng = np.random.default_rng(seed)
    C = 24
    centre = rng.uniform([-5.0, -12.0], [35.0, 12.0], size=(C, 2))
    half = rng.choice([1.0, 2.5, 4.0], size=C)
    cs = cells.CellSet(centre, half, rng.uniform(0.0, 5.0, C))
    # sparse slots leave cells that no live cell of the slot before reaches (the DP drops
    # them from the slot: the links of the next step must still be read right)
    for alive in (None, rng.uniform(size=(sc.slots, C)) < 0.7,
                  rng.uniform(size=(sc.slots, C)) < 0.35):
        _check_cell_dp(sc, cs, alive)


def _check_cell_dp(sc: Scenario, cs: cells.CellSet, alive: np.ndarray | None) -> None:
    V, C = sc.v_step_m, len(cs.half)
    centre, half = cs.centre, cs.half
    total, through, path = cells.cell_dp(sc, cs, alive)
    masks = cells._slot_masks(sc, cs)
    if alive is not None:
        masks &= alive

    def gap(a: int, b: int) -> float:
        g = np.maximum(np.abs(centre[a] - centre[b]) - half[a] - half[b], 0.0)
        return float(np.hypot(*g))

    best, best_through = -np.inf, np.full((sc.slots, C), -np.inf)
    for seq in np.ndindex(C, C, C):
        if not all(masks[n + 1, c] for n, c in enumerate(seq)):
            continue
        if gap(seq[0], seq[1]) > V or gap(seq[1], seq[2]) > V:
            continue
        val = float(cs.upper[list(seq)].sum())
        best = max(best, val)
        for n, c in enumerate(seq, start=1):
            best_through[n, c] = max(best_through[n, c], val)
    assert np.isfinite(best)
    assert total == pytest.approx(best, abs=1e-12)
    assert float(cs.upper[path].sum()) == pytest.approx(best, abs=1e-12)
    np.testing.assert_allclose(through, best_through, atol=1e-12)


def test_left_extension_bounds_f_below_b() -> None:
    sc = Scenario()
    d = gp.position_data(sc, _points(sc, 3, 5), caps=True)
    b = 1.0 + 0.7 * (d.t_max() - 1.0)
    res = gp.solve_f(d, b, margin=0.0)
    for frac in (0.99, 0.9, 0.6):
        t = 1.0 + frac * (b - 1.0)
        ext = gp.extend_left(res.extension, d, t, b)
        true = gp.solve_f(d, t, margin=0.0).f
        assert np.all(ext >= true * (1 - 1e-7))
        assert np.all(ext <= res.f_upper * (1 + 1e-9))


@pytest.mark.parametrize("sensing", [True, False])
def test_left_extension_is_a_dual_point_of_f_at_t(sensing: bool) -> None:
    """The proof of `extend_left`, checked: the dual point of f(b) with y_0 raised by the
    extension's delta is (up to the penalties already paid at b) a dual point of f(t), so
    its rigorous bound (`ipm.dual_bound` of the SDP at t) is no larger than the extension.
    A delta beyond the cone term's (the A~ block's slack must stay PSD) breaks this."""
    sc = Scenario()
    d = gp.position_data(sc, _points(sc, 12, 7), caps=sensing)
    b = 1.0 + 0.5 * (d.t_max() - 1.0)
    prob, tr, xm = gp.f_problem(d, b, margin=0.0)
    y = ipm.solve_batch(prob).y
    # raise y_0 until the A~ block's slack is singular along u (still a dual point of f(b)):
    # then only the eavesdropper rows' room lets y_0 rise further at t < b
    Z_A = gp.dual_extension(prob, y, np.zeros(len(y)), d.rows).Z_A
    y[:, 0] += 1.0 / np.real(np.einsum("ki,ki->k", d.u.conj(),
                                       np.linalg.solve(Z_A, d.u[:, :, None])[:, :, 0]))
    ext = gp.dual_extension(prob, y, 1.0 - ipm.dual_bound(prob, y, tr, xm), d.rows)
    for frac in (0.99, 0.9, 0.6, 0.2):
        t = 1.0 + frac * (b - 1.0)
        val = gp.extend_left(ext, d, t, b)
        y_t = y.copy()
        y_t[:, 0] += ext.bound - val
        prob_t, tr_t, xm_t = gp.f_problem(d, t, margin=0.0)
        direct = 1.0 - ipm.dual_bound(prob_t, y_t, tr_t, xm_t)
        assert np.all(direct <= val + 1e-7 * np.abs(val))


def test_left_extension_keeps_the_shifted_slacks_feasible() -> None:
    """The two conditions of `extend_left`'s proof on random dual slacks: the rise delta of
    y_0 keeps ``Z_A + S - delta u u^H`` PSD and ``z_xi + sum s - delta >= 0``. The cone
    condition binds where Z_A is (nearly) singular along u, which converged duals of the
    paper's positions rarely are; here half the slacks are built that way."""
    rng = np.random.default_rng(11)
    K, r, R = 200, 3, 2
    u = rng.normal(size=(K, r)) + 1j * rng.normal(size=(K, r))
    e = rng.normal(size=(K, R, r)) + 1j * rng.normal(size=(K, R, r))
    V = rng.normal(size=(K, r, r)) + 1j * rng.normal(size=(K, r, r))
    Z = V @ np.conj(np.swapaxes(V, 1, 2))
    # half of them singular along u: Z minus its largest multiple of u u^H
    w = 1.0 / np.real(np.einsum("ki,ki->k", u.conj(), np.linalg.solve(Z, u[:, :, None])[..., 0]))
    Z[: K // 2] -= (w[:, None, None] * np.einsum("ki,kj->kij", u, u.conj()))[: K // 2]
    ext = gp.DualExtension(np.full(K, 50.0), rng.uniform(0.0, 2.0, (K, R)), Z,
                           rng.uniform(0.0, 5.0, K))
    data = gp.PositionData(u, e, None, None, np.ones(K))
    b = np.full(K, 3.0)
    for t in (2.9, 2.0, 1.0):
        tv = np.full(K, t)
        delta = ext.bound - gp.extend_left(ext, data, tv, b)
        s = ext.slope * (b - tv)[:, None]
        S = np.einsum("kR,kRi,kRj->kij", s, e, e.conj())
        shifted = Z + S - delta[:, None, None] * np.einsum("ki,kj->kij", u, u.conj())
        scale = 1.0 + np.linalg.norm(Z + S, axis=(1, 2))
        assert np.all(np.linalg.eigvalsh(shifted)[:, 0] >= -1e-9 * scale)
        assert np.all(ext.z_xi + s.sum(axis=1) - delta >= -1e-9 * scale)


@pytest.mark.parametrize("sensing", [True, False])
def test_bracket_contains_brute_force_optimum(sensing: bool) -> None:
    """The certified bracket contains max over a fine t grid of log2(f(t)/t) (cvxpy)."""
    sc = Scenario()
    rho = _points(sc, 2, 11 + sensing)
    data = gp.position_data(sc, rho, caps=sensing)
    opt = gp.certified_optimum(data, rel_tol=1e-4, abs_tol=1e-5, margin=0.0, max_rounds=30)
    for k in range(2):
        tmax = data.take(np.array([k])).t_max()[0]
        grid = np.exp(np.linspace(0.0, math.log(tmax), 25))[1:]
        brute = max(math.log2(_f_cvxpy(sc, rho[k], t, sensing) / t) for t in grid)
        assert opt.lower[k] <= opt.upper[k]
        # each reference f(t) is accurate to references.RTOL: log2(f / t) to RTOL / ln 2
        assert opt.upper[k] >= brute - references.RTOL / math.log(2)
        assert opt.upper[k] - opt.lower[k] <= 5e-3 * opt.lower[k]


@pytest.mark.parametrize("seed", [0, 1])
def test_certified_optimum_beats_sdr_sca_from_several_starts(seed: int) -> None:
    sc = random_scenario(3, seed).replace(slots=4)
    rho = _points(sc, 4, seed)
    b, A, lo, up, _ = per_slot_optimum(sc, rho, sensing_security=True, rel_tol=1e-4)
    v = verify(sc, np.vstack([sc.start_m, rho[1:3], sc.end_m]), b, A)
    del v
    rates = secrecy.secrecy_rate(sc, rho, b, A)
    np.testing.assert_allclose(rates, lo, atol=1e-9)
    mg = secrecy.margins(sc, rho, b, A)
    assert mg.target.min() >= -1e-6 and mg.eavesdropper.min() >= -1e-6
    assert mg.power.min() >= -1e-6
    rng = np.random.default_rng(seed)
    for _ in range(3):
        M = sc.antennas
        b0 = (rng.normal(size=(4, M)) + 1j * rng.normal(size=(4, M))) * 1e-3
        sdr = optimize_beamforming(sc, rho, init=(b0, np.zeros((4, M, M), complex)))
        if sdr.feasible:
            per_slot = secrecy.secrecy_rate(sc, rho, sdr.b, sdr.A_s)
            assert np.all(per_slot <= up + 1e-9)
            assert np.all(per_slot <= lo + 1e-4)


@settings(max_examples=8, deadline=None)
@given(cx=st.floats(-70, 70), cy=st.floats(-70, 70), half=st.sampled_from([0.5, 2.0, 6.0]),
       seed=st.integers(0, 2**16))
def test_cell_bound_holds_for_random_designs_and_points(cx: float, cy: float, half: float,
                                                        seed: int) -> None:
    sc = Scenario()
    centre = 0.5 * (np.asarray(sc.start_m) + np.asarray(sc.end_m)) + [cx, cy]
    ub, _ = cells.cell_bounds(sc, centre[None], np.array([half]), sensing_security=True,
                              rel_tol=5e-3)
    rng = np.random.default_rng(seed)
    pts = centre + rng.uniform(-half, half, size=(6, 2))
    M, P = sc.antennas, sc.p_max_w
    lk = designs.links(sc, pts)
    for k in range(len(pts)):
        b = rng.normal(size=M) + 1j * rng.normal(size=M)
        V = rng.normal(size=(M, 2)) + 1j * rng.normal(size=(M, 2))
        A = V @ V.conj().T * rng.uniform(0, 1)
        bb = np.outer(b, b.conj())
        s = P / np.real(np.trace(bb + A))              # full power
        cap = nodes.eavesdropper_threshold_w(sc, lk.d_e[k:k + 1])[0]
        ze = np.real(lk.phi_e[k].conj() @ (bb + A) @ lk.phi_e[k]) * s
        s = s * min(1.0, cap / ze)                      # under the cap
        rate = secrecy.secrecy_rate(sc, pts[k:k + 1], (b * math.sqrt(s))[None], (A * s)[None])[0]
        if ub[0] == -np.inf:       # an infeasible cell: no design meets the floor anywhere
            zt = secrecy.beampattern(lk.phi_t[k:k + 1], (b * math.sqrt(s))[None], (A * s)[None])
            assert zt[0] < nodes.target_threshold_w(sc, lk.d_t[k:k + 1])[0]
        else:
            assert rate <= ub[0] + 1e-9
    # and the cell value is at least F* sampled densely inside the cell
    dense = centre + np.stack(np.meshgrid(np.linspace(-half, half, 4),
                                          np.linspace(-half, half, 4)), -1).reshape(-1, 2)
    opt = gp.certified_optimum(gp.position_data(sc, dense, caps=True),
                               rel_tol=1e-3, abs_tol=1e-3)
    feas = opt.feasible
    if ub[0] > -np.inf:
        assert np.all(opt.lower[feas] <= ub[0] + 1e-9)
    else:
        assert not feas.any()


def _aligned_pairs(sc: Scenario, centre: np.ndarray, half: np.ndarray, rng: np.random.Generator
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Random points of the cells and the user's and eavesdropper's steering vectors there,
    the eavesdropper's multiplied by the unit phase that makes their inner product real
    (it changes none of its quadratic forms): (C, 2), (C, M, 2)."""
    D, M = sc.altitude_m, sc.antennas
    p = centre + rng.uniform(-1.0, 1.0, centre.shape) * half[:, None]
    pu = kernels.steering(nodes.distance_m(p, sc.user_m, D), D, M)
    pe = kernels.steering(nodes.distance_m(p, sc.eavesdropper_m, D), D, M)
    ip = np.einsum("cm,cm->c", pu.conj(), pe)
    pe = pe * (np.conj(ip) / np.abs(ip))[:, None]
    return p, np.stack([pu, pe], axis=-1)


@pytest.mark.parametrize("samples", [33, 2])
def test_aligned_transport_carries_every_design_of_the_cell(samples: int) -> None:
    """At random points of random cells (M = 6, 1.5 m to 12.5 m): the cosine lies in
    `cosine_range` (with 2 samples, the interval's ends, only the Lipschitz remainder covers
    the inside), and the transport ``T^H = Phi G0^{-1} Phi0^H`` keeps a random design's four
    quadratic forms with power at most kappa times larger."""
    sc = Scenario(antennas=6)
    M = sc.antennas
    rng = np.random.default_rng(2)
    C = 40
    centre = 0.5 * (np.asarray(sc.start_m) + np.asarray(sc.end_m)) + rng.uniform(-90, 90,
                                                                                   (C, 2))
    half = rng.choice([0.75, 3.0, 6.25], C)
    ch = cells.chosen_eavesdropper(sc, centre, half, 0)
    c_lo, c_hi = cells.cosine_range(M, ch.diff_lo, ch.diff_hi, samples=samples,
                                    max_samples=samples)
    c0, kappa = cells.aligned_transport(c_lo, c_hi)
    assert np.all((c_lo <= c0) & (c0 <= c_hi)) and np.all(kappa >= 1.0)
    phi0 = np.zeros((C, M, 2), complex)
    phi0[:, :, 0] = kernels.steering(np.full(C, sc.altitude_m), sc.altitude_m, M)  # all ones
    # a pair with cosine c0: the second vector = c0 Phi_u + sqrt(1 - c0^2) (orthogonal part)
    w = np.exp(2j * np.pi * np.arange(M) / M)          # orthogonal to all ones, norm sqrt(M)
    phi0[:, :, 1] = c0[:, None] * phi0[:, :, 0] + np.sqrt(1 - c0**2)[:, None] * w
    G0 = np.einsum("cmi,cmj->cij", phi0.conj(), phi0)
    for _ in range(25):
        _, phi = _aligned_pairs(sc, centre, half, rng)
        G = np.einsum("cmi,cmj->cij", phi.conj(), phi)
        c = np.real(G[:, 0, 1]) / M
        assert np.all((c_lo - 1e-12 <= c) & (c <= c_hi + 1e-12))
        lam = np.max(np.real(np.linalg.eigvals(np.linalg.solve(G0, G))), axis=1)
        assert np.all(lam <= kappa * (1 + 1e-9))
        # the transport of a random design: same forms, power within kappa
        V = rng.normal(size=(C, M, 3)) + 1j * rng.normal(size=(C, M, 3))
        X = V @ np.conj(np.swapaxes(V, 1, 2))
        T = phi0 @ np.linalg.solve(G0, np.conj(np.swapaxes(phi, 1, 2)))
        X0 = T @ X @ np.conj(np.swapaxes(T, 1, 2))
        forms = np.real(np.einsum("cmi,cmn,cni->ci", phi.conj(), X, phi))
        forms0 = np.real(np.einsum("cmi,cmn,cni->ci", phi0.conj(), X0, phi0))
        np.testing.assert_allclose(forms0, forms, rtol=1e-8)
        tr, tr0 = (np.real(np.trace(Y, axis1=1, axis2=2)) for Y in (X, X0))
        assert np.all(tr0 <= kappa * tr * (1 + 1e-9))


@pytest.mark.parametrize(("antennas", "sensing"), [
    (2, True), pytest.param(3, False, marks=pytest.mark.slow), (8, True)])
def test_cell_bounds_hold_on_random_scenarios_and_the_equidistance_line(antennas: int,
                                                                        sensing: bool) -> None:
    """Random placements (the sweep's generator), other array sizes, cells straddling the
    line where the user and the eavesdropper are equidistant (their steering vectors
    coincide): every cell's bound is above the certified designs on a 3 x 3 grid of it."""
    sc = random_scenario(5, 1).replace(antennas=antennas)
    rng = np.random.default_rng(antennas)
    u, e = np.asarray(sc.user_m), np.asarray(sc.eavesdropper_m)
    along = np.array([-(e - u)[1], (e - u)[0]]) / np.linalg.norm(e - u)
    mid = 0.5 * (np.asarray(sc.start_m) + np.asarray(sc.end_m))
    centre = np.vstack([mid + rng.uniform(-100, 100, (4, 2)),
                        0.5 * (u + e) + np.outer(rng.uniform(-80, 80, 4), along)])
    half = rng.choice([0.25, 1.5, 6.25], len(centre))
    ub, _ = cells.cell_bounds(sc, centre, half, sensing_security=sensing, rel_tol=1e-3)
    g = np.linspace(-1.0, 1.0, 3)
    offs = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    pts = (centre[:, None] + offs[None] * half[:, None, None]).reshape(-1, 2)
    opt = gp.certified_optimum(gp.position_data(sc, pts, caps=sensing),
                               rel_tol=1e-4, abs_tol=1e-4)
    lo = np.where(np.isfinite(opt.lower), opt.lower, -np.inf).reshape(len(centre), -1)
    assert np.all(lo <= ub[:, None] + 1e-9)


def test_cell_bounds_are_close_to_the_sampled_optimum_along_the_best_path() -> None:
    """1 m cells at points of the paper's best trajectory: the bound is above F* sampled on a
    5 x 5 grid of each cell, by at most 0.04 bps/Hz summed over the four cells (0.019 with
    the cosine difference's centred range, `cells.difference_range`; 0.12 with its decoupled
    range alone; the transport of the complex Gram matrices, without the phase alignment,
    gave 0.23)."""
    sc = Scenario()
    pts = np.array([[240.6, 421.9], [210.9, 467.2], [199.2, 510.2], [241.8, 576.2]])
    half = np.full(len(pts), 0.5)
    ub, _ = cells.cell_bounds(sc, pts, half, sensing_security=True, rel_tol=1e-3)
    g = np.linspace(-0.5, 0.5, 5)
    offs = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    dense = (pts[:, None] + offs[None]).reshape(-1, 2)
    opt = gp.certified_optimum(gp.position_data(sc, dense, caps=True),
                               rel_tol=1e-4, abs_tol=1e-4)
    sup = opt.upper.reshape(len(pts), -1).max(axis=1)
    assert np.all(ub >= sup - 1e-9)
    assert np.sum(ub - sup) <= 0.04


def test_dp_path_is_flyable_and_optimal_on_a_small_raster() -> None:
    sc = Scenario(slots=6)
    grid = dp.raster(sc, 5.0)
    rng = np.random.default_rng(0)
    value = rng.uniform(0, 1, grid.shape)
    rho, total = dp.dp_path(sc, grid, value)
    assert np.allclose(rho[0], sc.start_m) and np.allclose(rho[-1], sc.end_m)     # (1)
    steps = np.linalg.norm(np.diff(rho, axis=0), axis=1)
    assert np.all(steps <= sc.v_step_m * (1 + 1e-9))                            # (2)
    # the returned total is the path's value, and no random flyable path beats it
    ix = np.searchsorted(grid.xs, rho[1:-1, 0])
    iy = np.searchsorted(grid.ys, rho[1:-1, 1])
    assert total == pytest.approx(float(value[iy, ix].sum()))
    pts = grid.points
    vals = value.ravel()
    for _ in range(200):
        path = [np.asarray(sc.start_m)]
        acc = 0.0
        ok = True
        for n in range(1, sc.slots - 1):
            d = np.linalg.norm(pts - path[-1], axis=1)
            de = np.linalg.norm(pts - np.asarray(sc.end_m), axis=1)
            cand = np.flatnonzero((d <= sc.v_step_m) & (de <= (sc.slots - 1 - n) * sc.v_step_m))
            if len(cand) == 0:
                ok = False
                break
            k = rng.choice(cand)
            path.append(pts[k])
            acc += vals[k]
        if ok:
            assert acc <= total + 1e-12


def test_disk_max_matches_brute_force() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(size=(17, 13))
    radius = 3.7
    out = raster.disk_max(a, radius)
    ys, xs = np.mgrid[0:17, 0:13]
    for iy in range(17):
        for ix in range(13):
            mask = np.hypot(ys - iy, xs - ix) <= radius + 1e-9
            assert out[iy, ix] == a[mask].max()


def test_global_matches_brute_force_on_three_slots() -> None:
    """N = 3: only rho[2] is free, in the lens |rho - rho_I|, |rho - rho_F| <= V_max."""
    sc = Scenario(slots=3, duration_s=1.5, start_m=(300.0, 400.0), end_m=(300.0, 420.0),
                  v_max_m_s=25.0)                   # V_max = 12.5 m, ends 20 m apart
    res = solve(sc, "proposed", "global", options={"global": {"bound_cells": 200}})
    assert res.verified
    V = sc.v_step_m
    xs = np.arange(300.0 - V, 300.0 + V + 1e-9, 1.0)
    ys = np.arange(410.0 - V, 410.0 + V + 1e-9, 1.0)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.stack([gx.ravel(), gy.ravel()], 1)
    # the lens's two boundary arcs, densely (the best point uses the full speed)
    half_angle = math.acos(10.0 / V)
    ang = np.linspace(-half_angle, half_angle, 301)
    arc_a = np.asarray(sc.start_m) + V * np.stack([np.sin(ang), np.cos(ang)], 1)
    arc_b = np.asarray(sc.end_m) - V * np.stack([np.sin(ang), np.cos(ang)], 1)
    pts = np.vstack([pts, arc_a * (1 - 1e-12) + 1e-12 * 410.0, arc_b])
    lens = (np.linalg.norm(pts - sc.start_m, axis=1) <= V + 1e-9) & (
        np.linalg.norm(pts - sc.end_m, axis=1) <= V + 1e-9)
    opt = gp.certified_optimum(gp.position_data(sc, pts[lens], caps=True),
                               rel_tol=1e-4, abs_tol=1e-5)
    ends = gp.certified_optimum(gp.position_data(sc, np.array([sc.start_m, sc.end_m]),
                                                 caps=True), rel_tol=1e-4)
    brute = (np.max(opt.lower) + ends.lower.sum()) / 3.0
    assert res.objective >= brute - 1e-4          # at least the best sampled point
    assert res.objective <= brute + 2e-3          # and the dense samples come within 2e-3
    assert res.stats["upper_bound_bps_hz"] >= res.objective
    free = res.trajectory_m[1]
    assert np.linalg.norm(free - sc.start_m) <= V * (1 + 1e-9)
    assert np.linalg.norm(free - sc.end_m) <= V * (1 + 1e-9)


@pytest.mark.parametrize("run", [0, pytest.param(1, marks=pytest.mark.slow)])
def test_bound_exceeds_other_methods_on_small_random_instances(run: int) -> None:
    """One random instance by default, a second with -m slow (the suite's time)."""
    sc = random_scenario(7, run).replace(slots=5, duration_s=2.5, end_m=(300.0, 440.0))
    g = solve(sc, "proposed", "global", options={"global": {"bound_cells": 200}})
    assert g.verified and g.stats["bound_certified"]
    for method in ("ao", "joint_nlp"):
        r = solve(sc, "proposed", method)
        if r.verified:
            assert r.objective <= g.stats["upper_bound_bps_hz"] + 1e-9
            assert r.objective <= g.objective + 1e-6 or method == "joint_nlp"


@pytest.mark.parametrize("bad", [{"grid_spacing_m": 0.0}, {"raster_spacing_m": -1.0},
                                 {"gap_tol": 0.0}, {"gap_tol": -1e-3}, {"gap_tol": 1.5},
                                 {"gap_tl": 1e-3}])
def test_bad_global_options_are_input_errors(bad: dict) -> None:
    with pytest.raises(ScenarioError):
        solve(Scenario(), "proposed", "global", options={"global": bad})


def test_bad_global_options_exit_2_on_the_command_line(tmp_path, capsys) -> None:
    from nlp_isac.cli import main

    code = main(["run", "--method", "global", "--schemes", "straight_flight", "--out",
                 str(tmp_path / "x.h5"), "--options", '{"global": {"grid_spacing_m": 0}}'])
    assert code == 2
    assert "grid_spacing_m" in capsys.readouterr().err
    assert not (tmp_path / "x.h5").exists()


def test_the_default_budget_reads_no_clock(monkeypatch: pytest.MonkeyPatch) -> None:
    """The default work budget is counts only (no deadline, the clock never read); a
    ``time_limit_s`` adds a deadline that many seconds from now."""
    import types

    def no_clock() -> float:
        raise AssertionError("the default bound read the clock")

    monkeypatch.setattr(gm, "time", types.SimpleNamespace(perf_counter=no_clock))
    work = gm._work(gm.GlobalOptions())
    assert work == cells.Work(gm.DEFAULT_BOUND_CELLS, gm.DEFAULT_PIXEL_ELEMENTS, math.inf)
    assert gm._work(gm.GlobalOptions(bound_cells=7, pixel_elements=9.0)) == cells.Work(
        7, 9.0, math.inf)
    monkeypatch.setattr(gm, "time", types.SimpleNamespace(perf_counter=lambda: 100.0))
    assert gm._work(gm.GlobalOptions(time_limit_s=5.0)).deadline == 105.0


def test_the_default_bound_is_the_same_on_a_machine_100x_slower(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """With the default options the bound stops on work, not on the clock: with every clock
    the method and its bound read running 100 times faster than real time (a machine 100x
    slower, or a loaded one), the bound, the value and the work done are the same."""
    import time
    import types

    from nlp_isac.methods.globalopt import pixels

    sc = Scenario(slots=5, duration_s=2.5, end_m=(300.0, 440.0))
    options = {"global": {"polish": False, "bound_cells": 120}}
    quick = solve(sc, "proposed", "global", options=options)
    slow = types.SimpleNamespace(perf_counter=lambda: 100.0 * time.perf_counter())
    for mod in (gm, cells, pixels):
        monkeypatch.setattr(mod, "time", slow)
    late = solve(sc, "proposed", "global", options=options)
    assert quick.stats["bound_work"]["rounds"] >= 1 and quick.stats["bound_work"]["stop"] in (
        "cells", "gap")
    assert late.stats["upper_bound_bps_hz"] == pytest.approx(
        quick.stats["upper_bound_bps_hz"], abs=1e-12, rel=0)
    assert late.objective == quick.objective
    assert late.stats["bound_work"] == quick.stats["bound_work"]
    assert late.stats["bound_history"] == quick.stats["bound_history"]


@pytest.mark.slow  # about 20 s; the default run keeps a bound-vs-values check
def test_a_run_stopped_by_its_work_budget_reports_its_bound_truthfully() -> None:
    sc = Scenario(slots=5, duration_s=2.5, end_m=(300.0, 440.0))
    events: list[dict] = []
    r = solve(sc, "proposed", "global", options={"global": {"bound_cells": 40}},
              progress=events.append)
    assert r.verified
    # progress shows the value and the bound closing: bounds never rise, the last is reported
    shown = [float(e["message"].split("bound ")[1].split()[0]) for e in events
             if e["event"] == "bound" and "cells" in e.get("message", "")]
    assert shown and all(b <= a + 1e-12 for a, b in zip(shown, shown[1:], strict=False))
    assert shown[-1] == pytest.approx(r.stats["upper_bound_bps_hz"], abs=5e-5)
    ub = r.stats["upper_bound_bps_hz"]
    gap_closed = ub - r.objective <= r.stats["gap_tol"] * r.objective
    assert (r.status == "converged") == gap_closed
    if not gap_closed:
        assert r.status == "iteration_limit"
    # whatever it says, the bound is a bound: no method beats it
    assert solve(sc, "proposed", "ao").objective <= ub + 1e-9
    assert r.stats["bound_certified"] is True


def test_straight_flight_global_is_certified_per_slot() -> None:
    sc = Scenario(slots=6, duration_s=3.0, end_m=(300.0, 460.0))
    r = solve(sc, "straight_flight", "global")
    ao = solve(sc, "straight_flight", "ao")
    assert r.verified and r.status == "converged"
    assert r.objective >= ao.objective - 1e-6
    assert r.stats["gap_bps_hz"] <= 1e-3 * r.objective
    assert np.allclose(r.trajectory_m, secrecy.straight_trajectory(sc))


def test_bounds_hold_for_designs_the_verifier_accepts() -> None:
    """A design that violates the constraints by the verifier's tolerance (1e-6) still stays
    below the reported per-slot bound: the bound is of the relaxed problem."""
    sc = Scenario(slots=4, duration_s=2.0, end_m=(300.0, 430.0))
    rho = secrecy.straight_trajectory(sc)
    b, A, lo, up, _ = per_slot_optimum(sc, rho, sensing_security=True, rel_tol=1e-3,
                                       bound=True)
    assert np.all(up >= lo)
    # scaling the design by (1 + 1e-6) keeps it within the verifier's tolerance
    s = 1.0 + 0.9e-6
    big = secrecy.secrecy_rate(sc, rho, b * math.sqrt(s), A * s)
    assert verify(sc, rho, b * math.sqrt(s), A * s).ok
    assert np.all(big <= up + 1e-12)


@pytest.mark.slow
def test_global_is_never_below_joint_nlp_on_the_study_instance() -> None:
    """Run 16 of seed 1 at M = 8: the joint NLP from its own SDR start found 2.7e-4 more than
    the polished DP path before global also polished from that start."""
    sc = random_scenario(1, 16).replace(antennas=8)
    g = solve(sc, "proposed", "global", options={"global": {"bound_cells": 400}})
    j = solve(sc, "proposed", "joint_nlp")
    assert g.objective >= j.objective - 1e-6


# --------------------------------------------------------------------------- issue 9: nodes
#: One exactly known eavesdropper and one with a 6 m error disk; two targets.
DISKS = dict(target_m=((250.0, 480.0), (330.0, 420.0)), gamma_t=(1e-6, 5e-7),
             eavesdropper_m=((350.0, 440.0), (260.0, 400.0)), eavesdropper_error_m=(0.0, 6.0))


def _designs_under_caps(sc: Scenario, rho: np.ndarray, rng: np.random.Generator
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random designs at full power scaled into every cap over every disk (the rigorous
    margin of `model.margins` is linear in the scale); (b, A, meets every floor)."""
    K, M, P = len(rho), sc.antennas, sc.p_max_w
    b = rng.normal(size=(K, M)) + 1j * rng.normal(size=(K, M))
    V = rng.normal(size=(K, M, 2)) + 1j * rng.normal(size=(K, M, 2))
    A = np.einsum("kmi,kni->kmn", V, V.conj()) * rng.uniform(0, 1, (K, 1, 1))
    s = P / secrecy.power_w(b, A)
    b, A = b * np.sqrt(s)[:, None], A * s[:, None, None]
    c = np.min(secrecy.margins(sc, rho, b, A).eavesdropper, axis=0)
    s = np.minimum(1.0, (1.0 - 1e-9) / (1.0 - c))
    b, A = b * np.sqrt(s)[:, None], A * s[:, None, None]
    mg = secrecy.margins(sc, rho, b, A)
    assert np.all(mg.eavesdropper >= -1e-12)
    return b, A, np.all(mg.target >= 0.0, axis=0)


def test_interval_bound_holds_with_several_eavesdropper_rows() -> None:
    """interval_upper (the concave-chord bound from the dual point of f(b)) is at least
    log2(f(t)/t) on a dense t grid of [a, b], with two eavesdroppers and a sampled disk."""
    sc = Scenario(**DISKS)
    d = gp.position_data(sc, _points(sc, 3, 21), caps=True)
    assert d.rows == 1 + GLOBAL_DISK_SAMPLES     # the exact eavesdropper, the disk's samples
    b = 1.0 + 0.6 * (d.t_max() - 1.0)
    a = 1.0 + 0.4 * (d.t_max() - 1.0)
    res = gp.solve_f(d, b, margin=0.0)
    iv = gp.interval_upper(res.extension, d, a, b)
    for frac in np.linspace(0.0, 1.0, 9):
        t = a + frac * (b - a)
        f = gp.solve_f(d, t, margin=0.0)
        assert np.all(iv >= np.log2(f.f / t) - 1e-7)
    # and it is no looser than monotonicity alone, f(t) <= f(b)
    assert np.all(iv <= np.log2(res.f_upper / a) + 1e-9)


def test_sampled_disk_relaxation_bounds_the_robust_value() -> None:
    """With error disks the per-slot designs hold on the whole disk (rigorous margins and
    4000 distances per disk), their value is the worst case, and the sampled relaxation's
    bound is above it and above every random robust design."""
    from nlp_isac.model import uncertainty

    sc = Scenario(**DISKS)
    rho = _points(sc, 4, 22)
    b, A, lo, up, _ = per_slot_optimum(sc, rho, sensing_security=True, rel_tol=1e-3,
                                       bound=True)
    assert np.all(np.isfinite(lo))
    mg = secrecy.margins(sc, rho, b, A)
    assert mg.target.min() >= -1e-7 and mg.eavesdropper.min() >= -1e-7
    dense_margin, _ = uncertainty.dense_check(sc, rho, b, A)
    assert dense_margin.min() >= -1e-7
    np.testing.assert_allclose(lo, secrecy.secrecy_rate(sc, rho, b, A), atol=1e-12)
    assert np.all(up >= lo)
    rng = np.random.default_rng(3)
    for _ in range(20):
        bb, AA, ok = _designs_under_caps(sc, rho, rng)
        rate = secrecy.secrecy_rate(sc, rho, bb, AA)
        assert np.all(rate[ok] <= up[ok] + 1e-9)


def test_cell_bounds_hold_with_several_eavesdroppers_and_disks() -> None:
    """Random robust designs at random points of random cells stay below the cell bound; so
    does F* (the certified designs) on a 3 x 3 grid of each cell."""
    sc = Scenario(**DISKS)
    rng = np.random.default_rng(4)
    centre = _points(sc, 6, 23)
    half = np.array([0.5, 2.0, 6.0, 0.5, 2.0, 6.0])
    ub, _ = cells.cell_bounds(sc, centre, half, sensing_security=True, rel_tol=5e-3)
    # the disk's eavesdropper alone already bounds: the minimum over eavesdroppers is kept
    for c in range(len(centre)):
        pts = centre[c] + rng.uniform(-half[c], half[c], size=(8, 2))
        for _ in range(4):
            bb, AA, ok = _designs_under_caps(sc, pts, rng)
            assert np.all(secrecy.secrecy_rate(sc, pts, bb, AA)[ok] <= ub[c] + 1e-9)
    g = np.linspace(-1.0, 1.0, 3)
    offs = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    grid = (centre[:, None, :] + offs[None] * half[:, None, None]).reshape(-1, 2)
    _, _, lo, _, _ = per_slot_optimum(sc, grid, sensing_security=True, rel_tol=1e-2)
    assert np.all(lo.reshape(len(centre), -1) <= ub[:, None] + 1e-9)


def test_chosen_eavesdropper_interval_contains_the_clamped_distance() -> None:
    """The interval of c_e - c_u over a cell holds for the clamped disk distance at points of
    the cell, and its d_max bounds that distance (ChosenEavesdropper's proof)."""
    from nlp_isac.model import uncertainty

    sc = Scenario(**DISKS)
    rng = np.random.default_rng(5)
    centre = _points(sc, 30, 24)
    half = rng.uniform(0.5, 8.0, 30)
    ch = cells.chosen_eavesdropper(sc, centre, half, 1)
    D = sc.altitude_m
    for _ in range(10):
        pts = centre + rng.uniform(-1, 1, (30, 2)) * half[:, None]
        d_u = nodes.nodes(sc, pts).d[0]
        d_min, d_max = uncertainty.distance_interval(sc, pts)
        d_e = np.clip(d_u, d_min[1], d_max[1])
        diff = D / d_e - D / d_u
        assert np.all(diff >= ch.diff_lo - 1e-12) and np.all(diff <= ch.diff_hi + 1e-12)
        assert np.all(d_e <= ch.d_max + 1e-9)


def _cosine_difference(sc: Scenario, p: np.ndarray, node: np.ndarray) -> np.ndarray:
    """``D/d_node - D/d_u`` at points p (..., 2): the brute-force reference."""
    D = sc.altitude_m

    def c(o: np.ndarray) -> np.ndarray:
        return D / np.sqrt(np.sum((p - np.asarray(o, float)) ** 2, axis=-1) + D * D)
    return c(node) - c(sc.user_m)


def _cosine_difference_gradient(sc: Scenario, p: np.ndarray, node: np.ndarray
                                ) -> np.ndarray:
    """The gradient of `_cosine_difference` at one point p (2,): ``grad D/d_o = -D (p - o)
    / d_o^3``."""
    D = sc.altitude_m

    def g(o: np.ndarray) -> np.ndarray:
        v = p - np.asarray(o, float)
        return -D * v / (np.sum(v**2) + D * D) ** 1.5
    return g(node) - g(sc.user_m)


def _exact_difference_range(sc: Scenario, centre: np.ndarray, half: float
                            ) -> tuple[float, float]:
    """The exact range of ``c_e - c_u`` over one square: scipy's bounded minimizer from the
    best point of a 21 x 21 grid, each way, its status checked."""
    from scipy.optimize import minimize

    e = np.asarray(sc.eavesdropper_m, float)
    g = np.linspace(-1.0, 1.0, 21)
    grid = centre + np.stack(np.meshgrid(g, g), -1).reshape(-1, 2) * half
    box = [(centre[i] - half, centre[i] + half) for i in range(2)]
    ext = []
    for sign in (1.0, -1.0):
        vals = sign * _cosine_difference(sc, grid, e)
        res = minimize(lambda p, s=sign: s * _cosine_difference(sc, p, e),
                       grid[int(np.argmin(vals))], bounds=box, method="L-BFGS-B",
                       jac=lambda p, s=sign: s * _cosine_difference_gradient(sc, p, e),
                       options={"ftol": 1e-12, "gtol": 1e-9})
        assert res.success, res.message
        ext.append(sign * min(float(res.fun), float(vals.min())))
    return ext[0], ext[1]


def test_difference_range_encloses_the_exact_range_and_is_tight() -> None:
    """`cells.difference_range` against the exact range of ``c_e - c_u`` over each square
    (`_exact_difference_range`): it contains it on squares from 0.5 m to 80 m, also right
    above the user and the eavesdropper; on 2 m squares at points of the paper's best
    trajectory (west of both nodes, where the two gradients point the same way) it is within
    15 % of the exact width (the gradient box's excess, about 3 h / d per term: measured 5 to
    10 %), where the decoupled range is more than 1.5 times as wide (measured 1.9 to 4)."""
    sc = Scenario()
    e, u = np.asarray(sc.eavesdropper_m, float), np.asarray(sc.user_m, float)
    rng = np.random.default_rng(11)
    C = 40
    centre = rng.uniform([150.0, 380.0], [420.0, 640.0], (C, 2))
    centre[:3] = u + rng.uniform(-1, 1, (3, 2))
    centre[3:6] = e + rng.uniform(-1, 1, (3, 2))
    half = rng.choice([0.25, 1.0, 2.0, 10.0, 40.0], C)
    lo, hi = cells.difference_range(sc, centre, half, e, u)
    for k in range(C):
        true_lo, true_hi = _exact_difference_range(sc, centre[k], half[k])
        assert lo[k] <= true_lo and hi[k] >= true_hi
    path = np.array([[258.6, 427.9], [225.2, 464.8], [210.3, 499.1], [217.8, 547.3],
                     [276.2, 592.4]])
    hp = np.full(len(path), 1.0)
    lo_p, hi_p = cells.difference_range(sc, path, hp, e, u)
    D = sc.altitude_m
    du_min, du_max = cells._distance_range(sc, path, hp, u)
    de_min, de_max = cells._distance_range(sc, path, hp, e)
    decoupled = (D / de_min - D / du_max) - (D / de_max - D / du_min)
    for k in range(len(path)):
        true_lo, true_hi = _exact_difference_range(sc, path[k], 1.0)
        assert lo_p[k] <= true_lo and hi_p[k] >= true_hi
        assert hi_p[k] - lo_p[k] <= 1.15 * (true_hi - true_lo)
        assert decoupled[k] > 1.5 * (hi_p[k] - lo_p[k])


@pytest.mark.slow  # about 10 s; the default run keeps the path's cells (close_to_the_sampled)
def test_cell_bounds_hold_against_dense_f_star_where_the_cosine_range_matters(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Cells of 2 m and 4 m on the paper's best trajectory (its start, middle and end, where
    the floor binds) and on the equidistance line: F* at a 5 x 5 grid of each cell (the
    certified designs' rates) stays below the cell bound. The instance can tell a sound
    bound from an unsound one: with the cosine's range collapsed to its value at the centre
    (an enclosure too narrow), F* exceeds the bound in some cell."""
    sc = Scenario()
    centre = np.array([[258.6, 427.9], [213.8, 487.1], [209.3, 523.9], [288.0, 596.6],
                       [300.0, 510.0]])
    half = np.array([1.0, 2.0, 1.0, 1.0, 2.0])
    ub, _ = cells.cell_bounds(sc, centre, half, sensing_security=True, rel_tol=1e-3)
    g = np.linspace(-1.0, 1.0, 5)
    offs = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    dense = (centre[:, None, :] + offs[None] * half[:, None, None]).reshape(-1, 2)
    opt = gp.certified_optimum(gp.position_data(sc, dense, caps=True), rel_tol=1e-3,
                               abs_tol=1e-3)
    sup = opt.lower.reshape(len(centre), -1).max(axis=1)
    assert np.all(np.isfinite(sup)) and np.all(sup <= ub + 1e-9)

    def collapsed(sc_, c, h, node, ref):
        mid, _ = cells._distance_range(sc_, c, 0.0 * h, node)
        mr, _ = cells._distance_range(sc_, c, 0.0 * h, ref)
        v = sc_.altitude_m / mid - sc_.altitude_m / mr
        return v, v

    monkeypatch.setattr(cells, "difference_range", collapsed)
    bad, _ = cells.cell_bounds(sc, centre, half, sensing_security=True, rel_tol=1e-3)
    assert np.any(sup > bad + 1e-3)


@pytest.mark.slow  # about 20 s; the default run keeps a bound-vs-values check
def test_global_on_several_nodes_and_a_disk_is_verified_and_bounded() -> None:
    """Method global on two targets, two eavesdroppers (one with a disk), N = 4: a verified
    design whose value is at most its certified bound, which is above every verified value of
    the other methods that honour the scenario and above the straight flight's global value
    (a flyable design of the same problem)."""
    from nlp_isac.core.schemes import scheme_spec
    from nlp_isac.methods.api import methods

    sc = Scenario(slots=4, duration_s=2.0, end_m=(300.0, 430.0), **DISKS)
    g = solve(sc, "proposed", "global", options={"global": {"bound_cells": 200}},
              check=False)
    assert g.verified and g.stats["bound_certified"]
    ub = g.stats["upper_bound_bps_hz"]
    assert g.objective <= ub
    straight = solve(sc, "straight_flight", "global", check=False)
    assert straight.verified and straight.objective <= ub + 1e-9
    table, spec = methods(), scheme_spec("proposed")
    for method in ("ao", "joint_nlp"):
        if sc.features <= table[method].features_for(spec):  # once it honours them
            r = solve(sc, "proposed", method, check=False)
            if r.verified:
                assert r.objective <= ub + 1e-9


def test_global_refuses_an_energy_budget_but_straight_flight_honours_it() -> None:
    from nlp_isac.model import energy

    sc = Scenario(slots=4, duration_s=2.0, end_m=(300.0, 430.0))
    sc = sc.replace(energy_budget_j=2.0 * energy.flight_energy_j(sc,
                                                                 secrecy.straight_trajectory(sc)))
    for scheme in ("proposed", "no_sensing_security"):
        with pytest.raises(ScenarioError, match="energy_budget_j"):
            solve(sc, scheme, "global")
    r = solve(sc, "straight_flight", "global", options={"global": {"bound": False}})
    assert r.verified


@pytest.mark.slow  # (the suite's 10 minutes: -m slow runs it)
def test_straight_flight_through_a_target_in_a_disk_band_is_verified() -> None:
    """Slot 2 of 3 has target 0's distance inside the disk's distance interval with Gamma_t =
    Gamma_e: floor and cap meet at one distance, so no design has the solver's tightening
    to spare; the slot is solved within the verifier's tolerance by the t-search itself
    (`method._edge_designs`, which serves the slots of a free flight's path that land on a
    band; before, it got no design). The straight flight itself is refused before solving,
    by `global` as by every method (the one rule of tests/test_feasibility_rule.py); run
    without the input check, the method still meets it."""
    sc0 = Scenario(**{**DISKS, "eavesdropper_m": ((350.0, 440.0), (260.0, 400.0)),
                      "eavesdropper_error_m": (5.0, 0.0)})
    rho = secrecy.straight_trajectory(sc0)
    sc = sc0.replace(start_m=tuple(rho[6]), end_m=tuple(rho[8]), slots=3,
                     duration_s=2 * sc0.duration_s / (sc0.slots - 1))
    rho = secrecy.straight_trajectory(sc)
    assert gm._meeting_caps(sc, rho)[1, 0, 0]            # the premise: floor meets cap
    b, A, lower, _, _ = per_slot_optimum(sc, rho, sensing_security=True, rel_tol=5e-4)
    assert np.all(np.isfinite(lower)) and np.all(gm._slot_ok(sc, rho, b, A, True))
    with pytest.raises(ScenarioError, match=r"slot 2 \(of 1-3\) lies on the knife-edge band"):
        solve(sc, "straight_flight", "global", options={"global": {"bound": False}})
    r = solve(sc, "straight_flight", "global", options={"global": {"bound": False}},
              check=False)
    assert r.verified and r.objective > 0.0


def test_a_floor_met_only_at_equality_by_a_known_eavesdropper_gets_a_design() -> None:
    """On the target-eavesdropper bisector of the paper scenario (Gamma_t = Gamma_e, the
    eavesdropper known exactly) floor and cap are one quadratic form, met only at equality:
    the tightened t-search is infeasible there (before, no design), the relaxed one gives a
    design that `_slot_ok` (1e-7) and so the verifier (1e-6) accept."""
    sc = Scenario()
    t, e = np.asarray(sc.target_m, float), np.asarray(sc.eavesdropper_m, float)
    u = (t - e) / np.linalg.norm(t - e)
    pts = 0.5 * (t + e) + np.array([[-30.0], [25.0]]) * np.array([-u[1], u[0]])
    nd = nodes.nodes(sc, pts)
    np.testing.assert_allclose(nd.d[nd.targets], nd.d[nd.eavesdroppers], rtol=1e-14)
    b, A, lower, _, _ = per_slot_optimum(sc, pts, sensing_security=True, rel_tol=5e-4)
    assert np.all(np.isfinite(lower)) and np.all(lower > 0.0)
    assert np.all(gm._slot_ok(sc, pts, b, A, True))
    np.testing.assert_allclose(lower, secrecy.secrecy_rate(sc, pts, b, A), rtol=1e-9)


def test_stationary_row_is_the_derivative_of_the_scaled_cap(random_psd) -> None:
    """`position_data`'s stationary row is, on designs in the basis' span, proportional to
    d/du [u^2 Phi(u)^H E Phi(u)] (the scaled cap's derivative; u = D / d), by central
    differences (step 1e-6 in u: error ~1e-12 relative)."""
    sc = Scenario(antennas=6)
    rng = np.random.default_rng(4)
    pts = _points(sc, 3, 4)
    D, M = sc.altitude_m, sc.antennas
    d = rng.uniform(205.0, 215.0, size=(3, 2))
    data = gp.position_data(sc, pts, caps=True, stationary=d)
    Q, H = data.basis, data.stationary                            # (K, M, r), (K, S, r, r)
    X = random_psd(rng, (5, 3), Q.shape[-1])                      # (5 designs, K, r, r)
    E = np.einsum("kmr,jkrs,kns->jkmn", Q, X, Q.conj())

    def scaled(uu: np.ndarray) -> np.ndarray:                     # u^2 Phi^H E Phi, (j, K, S)
        phi = kernels.steering(D / uu, D, M)
        return uu**2 * np.real(np.einsum("ksm,jkmn,ksn->jks", phi.conj(), E, phi))

    h = 1e-6
    deriv = (scaled(D / d + h) - scaled(D / d - h)) / (2 * h)
    row = np.real(np.einsum("ksab,jkba->jks", H, X))
    ratio = row / deriv
    np.testing.assert_allclose(ratio, np.broadcast_to(ratio[:1], ratio.shape), rtol=1e-6)
    assert np.all(np.abs(ratio) > 0.0)


@pytest.mark.slow
def test_global_never_returns_a_dp_design_that_fails_the_rigorous_check() -> None:
    """N = 8 with two targets and two eavesdroppers (one with a disk): the DP path's design
    fails the rigorous check at one slot (2.1001 when its zero slot is counted); the method
    returns the best verified polish instead (1.9502 measured), never the failing design."""
    sc = Scenario(slots=8, duration_s=4.0, end_m=(300.0, 470.0), **DISKS)
    g = solve(sc, "proposed", "global", options={"global": {"bound_cells": 400}})
    assert g.verified
    j = solve(sc, "proposed", "joint_nlp")
    assert not j.verified or g.objective >= j.objective - 1e-6


#: The MRT cell bound's scenarios: the paper's, two targets and two known eavesdroppers, and
#: an error disk (where no cell is proven free of the floor repair).
MRT_CASES = [Scenario(), Scenario(**MULTI), Scenario(antennas=8),
             Scenario(eavesdropper_error_m=(5.0,))]


@pytest.mark.parametrize("sc", MRT_CASES, ids=["paper", "multi", "m8", "disk"])
def test_mrt_cell_bounds_hold_at_every_point_of_their_cells(sc: Scenario) -> None:
    """`mrtcells.mrt_cell_bounds` is at least the MRT design's worst-case rate
    (`closed_forms.mrt_design`, `secrecy.secrecy_rate`) at random points of random cells of
    several sizes (points included: side 0), and converges to it on small cells where the
    repair cannot run; the fixed ends' bound is the design's own rate."""
    from nlp_isac.methods.globalopt import mrtcells
    from nlp_isac.steps import closed_forms

    rng = np.random.default_rng(3)
    for half in (0.0, 0.25, 2.0, 10.0):
        # the rigorous disk check and the several targets' repair LPs are costly
        n = 6 if sc.uncertain else 60 if sc.n_targets > 1 else 300
        centre = rng.uniform([150.0, 350.0], [450.0, 650.0], size=(n, 2))
        hv = np.full(len(centre), half)
        ub, sdps = mrtcells.mrt_cell_bounds(sc, centre, hv)
        assert sdps == 0 and np.all(ub >= 0.0)
        for _ in range(1 if sc.uncertain else 3):
            pts = centre + rng.uniform(-1.0, 1.0, size=centre.shape) * half
            b, A, ok = closed_forms.mrt_design(sc, pts)
            v = secrecy.secrecy_rate(sc, pts, b, A)
            assert np.all(ub[ok] >= v[ok] - 1e-12)
        if half == 0.0 and not sc.uncertain:
            plain = mrtcells.no_repair(sc, centre, hv)
            assert plain.mean() > 0.3          # most points need no repair
            b, A, ok = closed_forms.mrt_design(sc, centre)
            v = secrecy.secrecy_rate(sc, centre, b, A)
            assert np.all(np.abs(A[plain]) == 0.0)     # proven: no repair there
            assert np.allclose(ub[plain], np.maximum(v[plain], 0.0), atol=1e-6)
    ends = np.array([sc.start_m, sc.end_m])
    b, A, _ = closed_forms.mrt_design(sc, ends)
    assert np.allclose(mrtcells.mrt_end_bounds(sc, ends), secrecy.secrecy_rate(sc, ends, b, A),
                       atol=1e-8)


@pytest.mark.slow  # (the suite's 10 minutes: -m slow runs it)
def test_the_mrt_bound_is_its_own_and_the_same_alone_or_with_proposed() -> None:
    """The MRT scheme's bound is a function of the scenario, the scheme and the options: run
    alone, after the proposed scheme in one call, and alone again, its stats are identical;
    it is no bound of (P1) (far below the proposed value) yet above the AO's MRT value."""
    from nlp_isac.methods.api import solve_schemes

    sc = Scenario(slots=5, duration_s=2.5, end_m=(300.0, 440.0))
    options = {"global": {"polish": False, "bound_cells": 40}}
    keys = ("upper_bound_bps_hz", "bound_work", "bound_history", "bound_history_cells",
            "bound_relaxation", "bound_pixel_m", "min_cell_m", "cells_evaluated")
    alone = solve(sc, "mrt", "global", options=options)
    both = solve_schemes(sc, ["proposed", "mrt"], "global", options=options)
    again = solve(sc, "mrt", "global", options=options)
    for r in (both["mrt"], again):
        assert {k: r.stats[k] for k in keys} == {k: alone.stats[k] for k in keys}
    ub = alone.stats["upper_bound_bps_hz"]
    assert alone.verified and alone.stats["bound_certified"] and alone.stats["bound_sdps"] == 0
    assert alone.objective <= ub < both["proposed"].objective
    assert "MRT" in alone.stats["bound_relaxation"]["cell"]
    ao = solve(sc, "mrt", "ao")
    assert ao.verified and ao.objective <= ub + 1e-9
