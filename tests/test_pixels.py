"""The pixel DP (`globalopt.pixels`): its footprint, its agreement with the cell DP, and that
it bounds every flyable trajectory."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nlp_isac.core.scenario import Scenario
from nlp_isac.methods.globalopt import cells, dp, pixels
from nlp_isac.planning import raster

#: Six slots, 12 m per slot, ends 40 m apart: a lens wide enough to bend the path.
SC = Scenario(slots=6, start_m=(0.0, 0.0), end_m=(40.0, 0.0), v_max_m_s=5.0)


def test_footprint_max_matches_brute_force() -> None:
    rng = np.random.default_rng(3)
    a = rng.normal(size=(19, 23))
    a[rng.uniform(size=a.shape) < 0.2] = -np.inf
    widths = [4, 5, -1, 2, 0, 3]                   # any widths, a left-out offset among them
    out = raster.footprint_max(a, widths)
    for y in range(a.shape[0]):
        for x in range(a.shape[1]):
            vals = [a[y + k, x + d] for k in range(-5, 6) for d in range(-6, 7)
                    if 0 <= y + k < a.shape[0] and 0 <= x + d < a.shape[1]
                    and abs(d) <= widths[abs(k)]]
            assert out[y, x] == max(vals, default=-np.inf)


@pytest.mark.parametrize(("V", "p"), [(12.5, 0.26), (12.0, 1.0), (12.0, 3.0), (5.0, 0.7)])
def test_pixel_footprint_is_the_pixel_pairs_at_most_V_apart(V: float, p: float) -> None:
    """V / p whole (pairs exactly V apart belong) and not."""
    w = pixels.pixel_footprint(V, p)
    K = int(V / p) + 4
    for dy in range(K):
        for dx in range(K):
            gap = math.hypot(max(dx - 1, 0) * p, max(dy - 1, 0) * p)
            linked = dy < len(w) and dx <= w[dy]
            assert linked == (gap <= V * (1 + 1e-9)), (dx, dy)


def _grid_cells(sc: Scenario, h: float, rng: np.random.Generator) -> cells.CellSet:
    """Square cells of side h, aligned with rho_I, over the reachable region, random bounds."""
    start = np.asarray(sc.start_m)
    k = np.arange(-8, 20)
    gx, gy = np.meshgrid(start[0] + h * k, start[1] + h * np.arange(-12, 13))
    centre = np.stack([gx.ravel(), gy.ravel()], axis=1)
    half = np.full(len(centre), h / 2)
    keep = cells._slot_masks(sc, cells.CellSet(centre, half, half))[1:-1].any(axis=0)
    upper = rng.uniform(0.0, 5.0, int(keep.sum()))
    upper[rng.uniform(size=len(upper)) < 0.05] = -np.inf        # no design in a few cells
    return cells.CellSet(centre[keep], half[keep], upper)


@pytest.mark.parametrize("seed", range(3))
def test_pixels_of_the_cells_size_give_the_cell_dp(seed: int) -> None:
    """With every cell one pixel, the pixel DP is the cell DP: same links, same sums; with
    cells left out of some slots too."""
    rng = np.random.default_rng(seed)
    h = SC.v_step_m / 3
    cs = _grid_cells(SC, h, rng)
    origin = np.asarray(SC.start_m) - h / 2
    for alive in (None, rng.uniform(size=(SC.slots, len(cs.half))) < 0.8):
        masks = cells._slot_masks(SC, cs) if alive is None else cells._slot_masks(SC, cs) & alive
        total, _, _ = cells.cell_dp(SC, cs, masks)
        px = pixels.pixel_bound(SC, cs.centre, cs.half, cs.upper, masks, origin=origin,
                                pixel_m=h)
        assert px == pytest.approx(total, abs=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_pixel_bound_bounds_every_flyable_trajectory(seed: int) -> None:
    """Cells of several sizes (random splits of the base grid). The best flyable path on a
    fine point raster, with each point worth the largest bound of the cells holding it, is a
    lower estimate of the best trajectory; every pixel DP must be at least that, whether its
    pixels nest in the cells or not, and pixels nesting in every cell give at most the cell
    DP (they only cut links)."""
    rng = np.random.default_rng(10 + seed)
    h = SC.v_step_m / 3
    cs = _grid_cells(SC, h, rng)
    for _ in range(2):
        which = np.flatnonzero(rng.uniform(size=len(cs.half)) < 0.4)
        cs, idx, _ = cells.split(cs, which)
        cs.upper[idx] = np.minimum(cs.upper[idx], rng.uniform(0.0, 5.0, len(idx)))
    masks = cells._slot_masks(SC, cs)
    grid = dp.raster(SC, h / 12)
    pts = grid.points
    inside = np.all(np.abs(pts[:, None, :] - cs.centre[None]) <= cs.half[None, :, None]
                    + 1e-12, axis=2)
    value = np.where(inside, cs.upper[None], -np.inf).max(axis=1).reshape(grid.shape)
    _, best = dp.dp_path(SC, grid, value)
    total, _, _ = cells.cell_dp(SC, cs, masks)
    origin = np.asarray(SC.start_m) - h / 2
    for p in (h / 2, h / 4, h / 8, 0.37 * h):       # the last does not nest in the cells
        px = pixels.pixel_bound(SC, cs.centre, cs.half, cs.upper, masks, origin=origin,
                                pixel_m=p)
        assert px >= best - 1e-12
        if p <= 2 * np.min(cs.half) and math.log2(h / p).is_integer():
            assert px <= total + 1e-12


class WorkClock:
    """A `time` stand-in whose clock moves by ``tick`` seconds at every reading (a machine as
    slow or as loaded as one likes)."""

    def __init__(self, tick: float) -> None:
        self.now, self.tick = 0.0, tick

    def perf_counter(self) -> float:
        self.now += self.tick
        return self.now


#: Eight slots over a short lens, the cells bounded with sensing security.
SC8 = Scenario(slots=8, start_m=(240.0, 440.0), end_m=(280.0, 460.0), v_max_m_s=5.0)


def _bnb(work: cells.Work) -> dict:
    return cells.branch_and_bound(SC8, bound_fn=cells.f_star_bounds(True, 1e-3),
                                  incumbent=0.0, end_bounds=0.0, cell_m=SC8.v_step_m / 3,
                                  gap_tol=1e-3, work=work,
                                  max_split=30)     # several rounds of few cells


def test_branch_and_bound_ends_with_a_tighter_pixel_dp() -> None:
    """The last bound is the pixel DP's, at most every cell DP's before it; the work done is
    the budget's (a round that starts within it is finished)."""
    out = _bnb(cells.Work(cells=300, pixel_elements=2e7))
    assert out["rounds"] >= 2                  # the cells were refined before the pixel DP
    assert out["stop"] == "cells" and out["cells_refined"] >= 300
    assert out["cells_refined"] == out["history_cells"][-1] - out["history_cells"][0]
    assert out["pixel_m"] is not None and out["pixel_m"] < SC8.v_step_m / 3
    assert 0 < out["pixel_elements"] <= 2e7
    assert out["bound"] == out["history"][-1] < out["cell_bound"] == min(out["history"][:-1])


def test_the_bound_is_the_same_under_any_clock(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without a time cap no decision reads the clock: a clock 100x slower than the real one
    (every reading a second later) gives the same bound, to the last bit."""
    work = cells.Work(cells=300, pixel_elements=2e7)
    quick = _bnb(work)
    monkeypatch.setattr(cells, "time", WorkClock(1.0))
    monkeypatch.setattr(pixels, "time", WorkClock(1.0))
    slow = _bnb(work)
    assert slow["bound"] == pytest.approx(quick["bound"], abs=1e-12, rel=0)
    for key in ("history", "cells_evaluated", "sdps", "rounds", "pixel_m", "pixel_elements"):
        assert slow[key] == quick[key], key


def test_a_time_cap_still_stops_the_refinement(monkeypatch: pytest.MonkeyPatch) -> None:
    """With a cap (`Work.deadline`) a slow clock stops the rounds before the cell budget."""
    clock = WorkClock(0.25)
    monkeypatch.setattr(cells, "time", clock)
    monkeypatch.setattr(pixels, "time", WorkClock(0.0))    # the pixel DP never runs late
    monkeypatch.setattr(cells, "pass_seconds", lambda: 8.3e-9)   # measured here, fixed
    out = _bnb(cells.Work(cells=10**6, pixel_elements=2e8, deadline=clock.now + 2.0))
    assert out["stop"] == "time" and out["cells_refined"] < 10**6
    assert out["bound"] <= out["cell_bound"]


@pytest.mark.parametrize("k", [2, 8])
def test_four_slots_pixel_bound_matches_enumerating_pixel_pairs(k: int) -> None:
    """N = 4 (two free slots): the bound against every pair of pixels, slot 2's within V_max
    of rho_I, slot 3's within V_max of rho_F, at most V_max apart (the pixel squares'
    distances), each worth its cell's bound; bounds rising away from rho_I, so that the
    pixels that reach no end at full speed would win."""
    sc = Scenario(slots=4, duration_s=2.0, start_m=(300.0, 400.0), end_m=(300.0, 430.0),
                  v_max_m_s=25.0)                   # V_max = 12.5 m, ends 30 m apart
    rng = np.random.default_rng(7)
    V, h = sc.v_step_m, sc.v_step_m / 3
    cs = _grid_cells(sc, h, rng)
    far = np.hypot(*(cs.centre - np.asarray(sc.start_m)).T)
    cs.upper[:] = far + rng.uniform(0.0, 1.0, len(far))
    masks = cells._slot_masks(sc, cs)
    p = h / k
    origin = np.asarray(sc.start_m) - h / 2
    px = pixels.pixel_bound(sc, cs.centre, cs.half, cs.upper, masks, origin=origin,
                            pixel_m=p)
    offsets = p * np.stack(np.meshgrid(np.arange(k), np.arange(k)), -1).reshape(-1, 2)

    def slot_pixels(n: int, end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = np.flatnonzero(masks[n])
        lo = (cs.centre[c] - h / 2)[:, None, :] + offsets[None]
        lo, val = lo.reshape(-1, 2), np.repeat(cs.upper[c], k * k)
        gap = np.maximum(np.maximum(lo - end, end - lo - p), 0.0)
        near = np.hypot(gap[:, 0], gap[:, 1]) <= V * (1 + 1e-12)
        return lo[near], val[near]

    lo1, v1 = slot_pixels(1, np.asarray(sc.start_m))
    lo2, v2 = slot_pixels(2, np.asarray(sc.end_m))
    gap = np.maximum(np.abs(lo1[:, None] - lo2[None]) - p, 0.0)
    linked = np.hypot(gap[..., 0], gap[..., 1]) <= V * (1 + 1e-12)
    best = float(np.max(np.where(linked, v1[:, None] + v2[None], -np.inf)))
    assert px == pytest.approx(best, abs=1e-12)


def test_a_cell_edge_a_rounding_away_from_a_pixel_edge_is_still_reached() -> None:
    """Cell A's left edge lies 5e-10 pixels left of a pixel edge, so its pixels (found with a
    1e-9 tolerance) leave out the pixel holding that sliver; the sliver is within V_max of
    rho_I, the pixel A starts at is V_max + 1e-10 p away. A's bound must still count."""
    sc = Scenario(slots=3, duration_s=1.5, start_m=(300.0, 400.0), end_m=(300.0, 400.0),
                  v_max_m_s=25.0)                   # V_max = 12.5 m, rho_F = rho_I
    V, p, k = sc.v_step_m, 0.5, 30
    origin = np.array([300.0 + V + 1e-10 * p - k * p, 400.0 - p / 2])
    half = np.array([2 * p, 1.0])
    centre = np.array([[origin[0] + p * (k - 5e-10) + half[0], 400.0], [300.0, 400.0]])
    px = pixels.pixel_bound(sc, centre, half, np.array([1.0, 0.0]), np.ones((3, 2), bool),
                            origin=origin, pixel_m=p)
    assert px == 1.0
