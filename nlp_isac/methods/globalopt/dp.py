"""Dynamic programming over a raster of the reachable region: the best flyable grid path.

A path visits one raster point per interior slot n = 2 .. N-1 (``rho[1] = rho_I`` and
``rho[N] = rho_F`` are fixed, eq. (1)); consecutive points are at most V_max apart (eq. (2)),
and slot n's point lies within ``(n-1) V_max`` of rho_I and ``(N-n) V_max`` of rho_F (else
no flyable path passes it). The DP maximizes the sum of a per-point value map.

The transition "best predecessor within V_max" is a maximum filter with a disk footprint. On
the raster the disk ``{(dx, dy): h sqrt(dx^2 + dy^2) <= V_max}`` is exactly the union of the
rectangles ``[-w(k), w(k)] x [-k, k]``, ``w(k) = floor(sqrt(R^2 - k^2))``, ``R = V_max / h``
(w decreases in k), that is of the rows ``+-k`` of half width ``w(k)``: one running-maximum
pass per row offset (`scipy.ndimage.maximum_filter1d`) and shifted row maxima
(`footprint_max`), so a slot costs O(R) passes instead of O(R^2).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import ndimage

from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.scenario import Scenario

__all__ = ["Raster", "disk_max", "dp_path", "footprint_max", "raster"]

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


def raster(sc: Scenario, spacing_m: float) -> Raster:
    """Raster of spacing ``spacing_m`` anchored at rho_I covering the reachable ellipse.

    Raises
    ------
    ScenarioError
        For a non-positive spacing, or one so fine that the raster would exceed 4e6 points.
    """
    h = float(spacing_m)
    if not np.isfinite(h) or h <= 0.0:
        raise ScenarioError("global.grid_spacing_m", f"is {spacing_m!r}",
                            "use a positive spacing in metres")
    start, end = np.asarray(sc.start_m), np.asarray(sc.end_m)
    centre = 0.5 * (start + end)
    a = 0.5 * sc.max_path_m                                  # semi-major axis
    half = np.array([a, a])                                   # bounding square of the ellipse
    lo, hi = centre - half - h, centre + half + h
    nx_lo, nx_hi = int(np.ceil((start[0] - lo[0]) / h)), int(np.ceil((hi[0] - start[0]) / h))
    ny_lo, ny_hi = int(np.ceil((start[1] - lo[1]) / h)), int(np.ceil((hi[1] - start[1]) / h))
    size = (nx_lo + nx_hi + 1) * (ny_lo + ny_hi + 1)
    if size > 4_000_000:
        raise ScenarioError("global.grid_spacing_m", f"{h:g} m gives {size} raster points",
                            "use a coarser spacing (at most 4e6 points)")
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


def dp_path(sc: Scenario, grid: Raster, value: np.ndarray) -> tuple[np.ndarray, float]:
    """The flyable raster path maximizing the sum of ``value`` over the interior slots.

    Parameters
    ----------
    grid : Raster
    value : (Y, X) float
        Per-point value (bps/Hz); ``-inf`` where no design meets the thresholds.

    Returns
    -------
    rho : (N, 2) float
        Trajectory (metres) with ``rho[0] = rho_I``, ``rho[-1] = rho_F``.
    total : float
        Sum of ``value`` over the interior slots of rho.

    Raises
    ------
    ScenarioError
        When no raster path meets the thresholds at every slot.
    """
    N, V = sc.slots, sc.v_step_m
    start, end = np.asarray(sc.start_m), np.asarray(sc.end_m)
    h = grid.spacing_m
    gx, gy = np.meshgrid(grid.xs, grid.ys)
    d_start = np.hypot(gx - start[0], gy - start[1])
    d_end = np.hypot(gx - end[0], gy - end[1])
    tol = _TOL * V
    radius = V / h
    value = np.asarray(value, dtype=float)
    if N == 2:
        return np.array([start, end]), 0.0
    scores = []
    score = np.where((d_start <= V + tol) & (d_end <= (N - 2) * V + tol), value, -np.inf)
    scores.append(score)
    for n in range(2, N - 1):
        allowed = (d_start <= n * V + tol) & (d_end <= (N - 1 - n) * V + tol)
        score = np.where(allowed, disk_max(score, radius) + value, -np.inf)
        if not np.any(np.isfinite(score)):
            raise ScenarioError("gamma_t/gamma_e", f"no reachable raster point at slot {n + 1} "
                                "meets the beampattern thresholds",
                                "lower gamma_t, raise gamma_e or p_max_w, or refine the grid")
        scores.append(score)
    final = np.where(d_end <= V + tol, score, -np.inf)
    if not np.any(np.isfinite(final)):
        raise ScenarioError("gamma_t/gamma_e", "no flyable raster path meets the thresholds",
                            "lower gamma_t, raise gamma_e or p_max_w, or refine the grid")
    flat = int(np.argmax(final))
    total = float(final.ravel()[flat])
    iy, ix = np.unravel_index(flat, final.shape)
    path = [(int(iy), int(ix))]
    R = int(np.floor(radius + _TOL))
    for score in reversed(scores[:-1]):
        y0, y1 = max(iy - R, 0), min(iy + R + 1, score.shape[0])
        x0, x1 = max(ix - R, 0), min(ix + R + 1, score.shape[1])
        win = score[y0:y1, x0:x1].copy()
        wy, wx = np.mgrid[y0:y1, x0:x1]
        win[np.hypot(wy - iy, wx - ix) > radius + _TOL] = -np.inf
        k = int(np.argmax(win))
        iy, ix = int(wy.ravel()[k]), int(wx.ravel()[k])
        path.append((iy, ix))
    path.reverse()
    rho = np.empty((N, 2))
    rho[0], rho[-1] = start, end
    for n, (iy, ix) in enumerate(path, start=1):
        rho[n] = (grid.xs[ix], grid.ys[iy])
    return rho, total
