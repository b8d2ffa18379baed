"""The raster DP: the best flyable grid path under the end points (1) and the speed (2).

A path visits one raster point per interior slot n = 2 .. N-1 (``rho[1] = rho_I`` and
``rho[N] = rho_F`` are fixed, eq. (1)); consecutive points are at most V_max apart (eq. (2)),
and slot n's point lies within ``(n-1) V_max`` of rho_I and ``(N-n) V_max`` of rho_F (else
no flyable path passes it). `best_path` maximizes the sum of a per-point value map (Y, X)
(``-inf``: not admitted), optionally minus a cost per move. The initial trajectories
(`nlp_isac.planning.initial`) and the global method (`nlp_isac.methods.globalopt`) both run it.

Without a move cost the transition "best predecessor within V_max" is a maximum filter with a
disk footprint, the union of the rows ``+-k`` of half width ``w(k) = floor(sqrt(R^2 - k^2))``
(``R = V_max / h``): one running-maximum pass per row offset (`footprint_max`), O(R) passes
per slot; the path is read back from the stored scores. With a move cost every offset of the
disk is a candidate of its own and the DP keeps back pointers.

Which of equal predecessors a path takes is fixed (``ties``), so a path is reproducible.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from scipy import ndimage

from nlp_isac.core.scenario import Scenario

__all__ = ["NoPath", "Raster", "best_path", "disk_max", "footprint_max", "raster_counts",
           "reachable_raster"]

_TOL = 1e-9


@dataclasses.dataclass(frozen=True)
class Raster:
    """A regular grid anchored at rho_I.

    Attributes
    ----------
    xs, ys : (X,), (Y,) float
        Coordinates, metres.
    spacing_m : float
    """

    xs: np.ndarray
    ys: np.ndarray
    spacing_m: float

    @property
    def points(self) -> np.ndarray:
        """All points, (Y * X, 2), row-major (y outer)."""
        gx, gy = np.meshgrid(self.xs, self.ys)
        return np.stack([gx.ravel(), gy.ravel()], axis=1)

    @property
    def shape(self) -> tuple[int, int]:
        return (len(self.ys), len(self.xs))


class NoPath(Exception):
    """No raster path meets the value map's admitted points at every slot.

    ``slot`` is the first slot (1-based) with no reachable admitted point, or None when every
    slot has one but none reaches rho_F. Each caller turns it into its own `ScenarioError`.
    """

    def __init__(self, slot: int | None) -> None:
        super().__init__(slot)
        self.slot = slot


def _layout(sc: Scenario, h: float) -> tuple[int, int, int, int]:
    """Points of the raster of spacing h left/right/below/above rho_I: the bounding square
    of the reachable ellipse, one spacing wider."""
    start, end = np.asarray(sc.start_m), np.asarray(sc.end_m)
    centre = 0.5 * (start + end)
    a = 0.5 * sc.max_path_m                                  # semi-major axis
    half = np.array([a, a])                                   # bounding square of the ellipse
    lo, hi = centre - half - h, centre + half + h
    nx_lo, nx_hi = int(np.ceil((start[0] - lo[0]) / h)), int(np.ceil((hi[0] - start[0]) / h))
    ny_lo, ny_hi = int(np.ceil((start[1] - lo[1]) / h)), int(np.ceil((hi[1] - start[1]) / h))
    return nx_lo, nx_hi, ny_lo, ny_hi


def raster_counts(sc: Scenario, spacing_m: float) -> tuple[int, int]:
    """Points of `reachable_raster` along x and y (without building it)."""
    nx_lo, nx_hi, ny_lo, ny_hi = _layout(sc, float(spacing_m))
    return nx_lo + nx_hi + 1, ny_lo + ny_hi + 1


def reachable_raster(sc: Scenario, spacing_m: float) -> Raster:
    """Raster of spacing ``spacing_m`` (> 0) anchored at rho_I covering the reachable
    ellipse."""
    h = float(spacing_m)
    nx_lo, nx_hi, ny_lo, ny_hi = _layout(sc, h)
    start = np.asarray(sc.start_m)
    xs = start[0] + h * np.arange(-nx_lo, nx_hi + 1)
    ys = start[1] + h * np.arange(-ny_lo, ny_hi + 1)
    return Raster(xs, ys, h)


def _disk_widths(radius: float) -> list[int]:
    """Half widths ``w(k) = floor(sqrt(radius^2 - k^2))`` per row offset k of the raster disk
    of ``radius`` (in points)."""
    R = int(np.floor(radius + _TOL))
    return [int(np.floor(np.sqrt(max(radius**2 - k**2, 0.0)) + _TOL)) for k in range(R + 1)]


def footprint_max(score: np.ndarray, widths: np.ndarray | list[int]) -> np.ndarray:
    """``out[y, x] = max score[y + k, x + d]`` over ``|k| < len(widths)``, ``|d| <= widths[|k|]``.

    A symmetric footprint given by its half widths per row offset (a negative width leaves
    that offset out); points outside the array count as ``-inf``. One running-maximum pass
    (`scipy.ndimage.maximum_filter1d`) per row offset, then shifted row maxima.

    Parameters
    ----------
    score : (Y, X) float
    widths : (K,) int
    """
    out = np.full(score.shape, -np.inf)
    Y = score.shape[0]
    for k, w in enumerate(widths):
        if w < 0 or k >= Y:
            continue
        m = ndimage.maximum_filter1d(score, size=2 * int(w) + 1, axis=1, mode="constant",
                                     cval=-np.inf)
        np.maximum(out[:Y - k], m[k:], out=out[:Y - k])       # row y takes row y + k
        if k:
            np.maximum(out[k:], m[:Y - k], out=out[k:])       # and row y - k
    return out


def disk_max(score: np.ndarray, radius: float) -> np.ndarray:
    """``out[p] = max score[q]`` over raster points q with ``|p - q| <= radius`` (in points).

    Points outside the array count as ``-inf``.
    """
    return footprint_max(score, _disk_widths(radius))


def _shift(a: np.ndarray, dy: int, dx: int, fill: float) -> np.ndarray:
    """out[y, x] = a[y - dy, x - dx] (fill outside)."""
    out = np.full_like(a, fill)
    ny, nx = a.shape
    ys_dst = slice(max(dy, 0), ny + min(dy, 0))
    xs_dst = slice(max(dx, 0), nx + min(dx, 0))
    ys_src = slice(max(-dy, 0), ny + min(-dy, 0))
    xs_src = slice(max(-dx, 0), nx + min(-dx, 0))
    out[ys_dst, xs_dst] = a[ys_src, xs_src]
    return out


def best_path(sc: Scenario, grid: Raster, value: np.ndarray, *,
              leg_cost: Callable[[np.ndarray], np.ndarray] | None = None,
              ties: str = "first") -> tuple[np.ndarray, float]:
    """The flyable raster path maximizing ``sum_n value(rho[n]) - sum_n leg_cost(|rho[n+1] -
    rho[n]|)`` over the interior slots.

    Parameters
    ----------
    grid : Raster
    value : (Y, X) float
        Per-point value; ``-inf`` where a point is not admitted.
    leg_cost : callable, optional
        ``leg_cost(lengths (L,) m) -> (L,)`` in the units of ``value``, charged for every
        move (from rho_I, between raster points, to rho_F); None: no cost.
    ties : {"first", "last"}
        Of equal best predecessors, the first or the last in row-major order (without a move
        cost; with one, the first offset of the disk in (dy, dx) order).

    Returns
    -------
    rho : (N, 2) float
        Trajectory (metres) with ``rho[0] = rho_I``, ``rho[-1] = rho_F``.
    total : float
        The maximized sum.

    Raises
    ------
    NoPath
        When no raster path meets the admitted points at every slot.
    """
    N, V = sc.slots, sc.v_step_m
    start, end = np.asarray(sc.start_m), np.asarray(sc.end_m)
    if N == 2:
        return np.array([start, end], dtype=float), 0.0
    h = grid.spacing_m
    gx, gy = np.meshgrid(grid.xs, grid.ys)
    d_start = np.hypot(gx - start[0], gy - start[1])
    d_end = np.hypot(gx - end[0], gy - end[1])
    tol = _TOL * V
    value = np.asarray(value, dtype=float)
    # slot 2 (index 1): reachable from rho_I directly
    score = np.where((d_start <= V + tol) & (d_end <= (N - 2) * V + tol), value, -np.inf)
    if leg_cost is not None:
        score = score - leg_cost(d_start)
        step = _CostedStep(V, h, leg_cost)
    scores = [score]
    for n in range(2, N - 1):
        allowed = (d_start <= n * V + tol) & (d_end <= (N - 1 - n) * V + tol)
        best = disk_max(score, V / h) if leg_cost is None else step.forward(score)
        score = np.where(allowed & np.isfinite(best), best + value, -np.inf)
        if not np.any(np.isfinite(score)):
            raise NoPath(n + 1)
        scores.append(score)
    final = np.where(d_end <= V + tol, score, -np.inf)
    if leg_cost is not None:
        final = final - leg_cost(d_end)
    if not np.any(np.isfinite(final)):
        raise NoPath(None)
    flat = int(np.argmax(final))
    total = float(final.ravel()[flat])
    iy, ix = (int(i) for i in np.unravel_index(flat, final.shape))
    path = [(iy, ix)]
    for k, earlier in enumerate(reversed(scores[:-1])):
        if leg_cost is None:
            iy, ix = _predecessor(earlier, iy, ix, V / h, ties)
        else:
            iy, ix = step.back(len(scores) - 2 - k, iy, ix)
        path.append((iy, ix))
    path.reverse()
    rho = np.empty((N, 2))
    rho[0], rho[-1] = start, end
    for n, (iy, ix) in enumerate(path, start=1):
        rho[n] = (grid.xs[ix], grid.ys[iy])
    return rho, total


def _predecessor(score: np.ndarray, iy: int, ix: int, radius: float, ties: str
                 ) -> tuple[int, int]:
    """The best point of ``score`` within ``radius`` (points) of (iy, ix): of equal ones
    the first (``ties="first"``) or the last in row-major order."""
    R = int(np.floor(radius + _TOL))
    y0, y1 = max(iy - R, 0), min(iy + R + 1, score.shape[0])
    x0, x1 = max(ix - R, 0), min(ix + R + 1, score.shape[1])
    win = score[y0:y1, x0:x1].copy()
    wy, wx = np.mgrid[y0:y1, x0:x1]
    win[np.hypot(wy - iy, wx - ix) > radius + _TOL] = -np.inf
    if ties == "first":
        k = int(np.argmax(win))
    else:
        k = win.size - 1 - int(np.argmax(win.ravel()[::-1]))
    return int(wy.ravel()[k]), int(wx.ravel()[k])


class _CostedStep:
    """The transition with a cost per move: every offset of the disk a candidate of its own,
    the best one's index kept per slot (back pointers)."""

    def __init__(self, V: float, h: float, leg_cost: Callable[[np.ndarray], np.ndarray]
                 ) -> None:
        tol = _TOL * V
        r = int(np.floor(V / h + 1e-9))
        self.offsets = [(dy, dx) for dy in range(-r, r + 1) for dx in range(-r, r + 1)
                        if np.hypot(dx, dy) * h <= V + tol]
        self.cost = leg_cost(np.array([np.hypot(dx, dy) * h for dy, dx in self.offsets]))
        self.arg: list[np.ndarray] = []

    def forward(self, score: np.ndarray) -> np.ndarray:
        best = np.full(score.shape, -np.inf)
        arg = np.zeros(score.shape, dtype=np.int16)
        for k, (dy, dx) in enumerate(self.offsets):
            cand = _shift(score, dy, dx, -np.inf) - self.cost[k]
            better = cand > best
            best = np.where(better, cand, best)
            arg = np.where(better, k, arg)
        self.arg.append(arg)
        return best

    def back(self, i: int, iy: int, ix: int) -> tuple[int, int]:
        """The predecessor of (iy, ix) at transition ``i``."""
        dy, dx = self.offsets[int(self.arg[i][iy, ix])]
        return iy - dy, ix - dx
