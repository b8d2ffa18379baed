"""The global method's raster and its DP path over the certified value map.

`raster` checks the method's ``grid_spacing_m`` and builds the raster of the reachable region
(`nlp_isac.planning.raster.reachable_raster`); `dp_path` runs the raster DP
(`nlp_isac.planning.raster.best_path`) on a per-point value map and words a missing path as
the method's input error.
"""

from __future__ import annotations

import numpy as np

from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.scenario import Scenario
from nlp_isac.planning.raster import NoPath, Raster, best_path, raster_counts, reachable_raster

__all__ = ["dp_path", "raster"]

#: Most points of the global method's raster.
MAX_RASTER_POINTS = 4_000_000


def raster(sc: Scenario, spacing_m: float) -> Raster:
    """Raster of spacing ``spacing_m`` anchored at rho_I covering the reachable ellipse.

    Raises
    ------
    ScenarioError
        For a non-positive spacing, or one so fine that the raster would exceed
        `MAX_RASTER_POINTS` points.
    """
    h = float(spacing_m)
    if not np.isfinite(h) or h <= 0.0:
        raise ScenarioError("global.grid_spacing_m", f"is {spacing_m!r}",
                            "use a positive spacing in metres")
    nx, ny = raster_counts(sc, h)
    if nx * ny > MAX_RASTER_POINTS:
        raise ScenarioError("global.grid_spacing_m", f"{h:g} m gives {nx * ny} raster points",
                            "use a coarser spacing (at most 4e6 points)")
    return reachable_raster(sc, h)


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
    try:
        return best_path(sc, grid, value, ties="first")
    except NoPath as exc:
        what = ("no flyable raster path meets the thresholds" if exc.slot is None else
                f"no reachable raster point at slot {exc.slot} meets the beampattern "
                "thresholds")
        raise ScenarioError("gamma_t/gamma_e", what,
                            "lower gamma_t, raise gamma_e or p_max_w, or refine the grid"
                            ) from None
