"""The cell DP's links on a fine pixel raster: a tighter upper bound from the same cell bounds.

`pixel_bound` paints the bounds of the cells alive at each slot (`cells.cell_dp`) on pixels of
side ``p`` much smaller than the cells (a pixel takes the largest bound of the alive cells it
meets) and runs the DP over pixels linked when their squares are at most V_max apart: the
slack of the links falls from about ``sqrt(2) s`` per slot (cells of side s) to
``sqrt(2) p``, with no new SDP. One slot costs O(V_max / p) running-maximum passes
(`nlp_isac.planning.raster.footprint_max`). Why it bounds (P1), and the rounding tolerances:
``docs/design/proofs.md``.
"""

from __future__ import annotations

import functools
import math
import time

import numpy as np

from nlp_isac.core.scenario import Scenario
from nlp_isac.planning.raster import footprint_max

__all__ = ["pass_seconds", "pixel_bound", "pixel_costs", "pixel_footprint"]

#: Relative slack of the links and end checks (the rounding of `_boxes`: ``docs/design/proofs.md``).
_TOL = 3e-9
#: Largest frame (pixels) of one DP step: 2^24 doubles, 128 MiB, a few of which are alive.
MAX_FRAME = 2**24


def pixel_footprint(V: float, p: float) -> np.ndarray:
    """Half widths (in pixels) per row offset 0, 1, ... of the pixel pairs at most V apart.

    Returns
    -------
    (K,) int
        ``widths[k]``: the largest ``|dx|`` with pixel squares of side ``p`` at offset
        ``(dx, k)`` (in pixels) at most ``V`` apart.
    """
    R = V / p
    ks = np.arange(int(math.floor(R * (1 + _TOL))) + 2)
    gy = np.maximum(ks - 1, 0).astype(float)
    room = np.sqrt(np.maximum(R * R * (1 + _TOL) ** 2 - gy**2, 0.0))
    return (1 + np.floor(room)).astype(int)


def _boxes(centre: np.ndarray, half: np.ndarray, origin: np.ndarray, p: float
           ) -> tuple[np.ndarray, np.ndarray]:
    """Pixel index ranges ``[lo, hi)`` (x, y) of the pixels meeting each square, (C, 2) each.

    A pixel (i, j) is the closed square ``origin + p [i, i + 1] x p [j, j + 1]``; a square
    whose side is a multiple of p on the pixel grid meets exactly the pixels it covers (the
    rounding tolerance keeps neighbours that only touch it out).
    """
    lo = (centre - half[:, None] - origin) / p
    hi = (centre + half[:, None] - origin) / p
    lo_i = np.floor(lo + 1e-9).astype(np.int64)
    hi_i = np.ceil(hi - 1e-9).astype(np.int64)
    return lo_i, np.maximum(hi_i, lo_i + 1)


def _paint(lo: np.ndarray, hi: np.ndarray, upper: np.ndarray, corner: np.ndarray,
           shape: tuple[int, int]) -> np.ndarray:
    """(Y, X) pixels of a frame at ``corner`` (x, y index) holding the largest bound that
    meets each (``-inf`` elsewhere)."""
    out = np.full(shape, -np.inf)
    flat = out.reshape(-1)
    size = hi - lo
    for kx, ky in np.unique(size, axis=0):
        g = np.flatnonzero((size[:, 0] == kx) & (size[:, 1] == ky))
        ix = (lo[g, 0] - corner[0])[:, None, None] + np.arange(kx)[None, None, :]
        iy = (lo[g, 1] - corner[1])[:, None, None] + np.arange(ky)[None, :, None]
        idx = (iy * shape[1] + ix).reshape(len(g), -1)
        np.maximum.at(flat, idx.ravel(), np.repeat(upper[g], kx * ky))
    return out


def _centres(corner: np.ndarray, shape: tuple[int, int], origin: np.ndarray, p: float
             ) -> tuple[np.ndarray, np.ndarray]:
    xs = origin[0] + p * (corner[0] + np.arange(shape[1]) + 0.5)
    ys = origin[1] + p * (corner[1] + np.arange(shape[0]) + 0.5)
    return xs, ys


def _near(corner: np.ndarray, shape: tuple[int, int], origin: np.ndarray, p: float,
          point: np.ndarray, V: float) -> np.ndarray:
    """(Y, X) bool: pixel square within V of ``point``."""
    xs, ys = _centres(corner, shape, origin, p)
    gx = np.maximum(np.abs(xs - point[0]) - p / 2, 0.0)
    gy = np.maximum(np.abs(ys - point[1]) - p / 2, 0.0)
    return np.hypot(gy[:, None], gx[None, :]) <= V * (1 + _TOL)


def pixel_costs(sc: Scenario, centre: np.ndarray, half: np.ndarray, alive: np.ndarray,
                sides_m: np.ndarray) -> np.ndarray:
    """Element passes of running maxima that `pixel_bound` takes (its work, up to a machine
    constant: `pass_seconds`) for each pixel side, from the frames it builds; ``inf`` where a
    frame would exceed `MAX_FRAME` pixels.

    Parameters
    ----------
    alive : (N, C) bool
    sides_m : (P,) float
        Pixel sides, metres.

    Returns
    -------
    (P,) float
    """
    V = sc.v_step_m
    p = np.asarray(sides_m, float)
    lo = np.asarray(centre) - np.asarray(half)[:, None]
    hi = np.asarray(centre) + np.asarray(half)[:, None]
    boxes = []
    for n in range(1, alive.shape[0] - 1):
        idx = np.flatnonzero(alive[n])
        boxes.append((lo[idx].min(0), hi[idx].max(0)) if len(idx) else None)
    total = np.zeros(len(p))
    for box in boxes:                                  # painting and the end checks
        if box is not None:
            ext = (box[1] - box[0])[None] / p[:, None] + 1.0
            total += 4.0 * ext[:, 0] * ext[:, 1]
    pad = 2.0 * (V / p + 2.0)
    for a, b in zip(boxes[:-1], boxes[1:], strict=True):
        if a is None or b is None:
            continue
        ext = (np.maximum(a[1], b[1]) - np.minimum(a[0], b[0]))[None] / p[:, None] \
            + pad[:, None]
        frame = ext[:, 0] * ext[:, 1]
        total += np.where(frame > MAX_FRAME, np.inf, frame * (V / p + 2.0))
    return total


@functools.cache
def pass_seconds() -> float:
    """Seconds per element of one running-maximum pass on this machine (measured once)."""
    # blocks of equal values and -inf, as painted cell bounds are (the running maximum's
    # cost depends on the data)
    blocks = np.random.default_rng(0).normal(size=(25, 75))
    blocks[blocks < -0.5] = -np.inf
    a = np.repeat(np.repeat(blocks, 8, axis=0), 8, axis=1)
    widths = pixel_footprint(12.0, 0.5)
    runs = []
    for _ in range(3):
        t = time.perf_counter()
        footprint_max(a, widths)
        runs.append((time.perf_counter() - t) / (len(widths) * a.size))
    return min(runs)


def pixel_bound(sc: Scenario, centre: np.ndarray, half: np.ndarray, upper: np.ndarray,
                alive: np.ndarray, *, origin: np.ndarray, pixel_m: float,
                deadline: float = math.inf) -> float | None:
    """Best linked pixel sequence of painted cell bounds over the interior slots (bps/Hz sum).

    Parameters
    ----------
    centre : (C, 2) float
        Cell centres, metres.
    half : (C,) float
        Cell half sides, metres.
    upper : (C,) float
        Cell bounds of F* (bps/Hz; ``-inf``: no design).
    alive : (N, C) bool
        Cells that may hold the UAV at each slot (rows 0 and N-1, the fixed ends, unused).
    origin : (2,) float
        A corner of the pixel grid, metres (cells aligned to it paint exactly).
    pixel_m : float
        Pixel side, metres.
    deadline : float
        `time.perf_counter` time after which the DP gives up (returns None).

    Returns
    -------
    float or None
        The sum (``-inf`` if no sequence exists); None past the deadline.
    """
    N, V = sc.slots, sc.v_step_m
    if N <= 2:
        return 0.0
    p = float(pixel_m)
    origin = np.asarray(origin, float)
    start, end = np.asarray(sc.start_m, float), np.asarray(sc.end_m, float)
    lo, hi = _boxes(np.asarray(centre, float), np.asarray(half, float), origin, p)
    upper = np.asarray(upper, float)
    widths = pixel_footprint(V, p)
    pad = len(widths)
    W = np.zeros((0, 0))
    cW = np.zeros(2, np.int64)
    for n in range(1, N - 1):
        idx = np.flatnonzero(np.asarray(alive[n], bool) & np.isfinite(upper))
        if len(idx) == 0:
            return -math.inf
        corner = lo[idx].min(0)
        shape = tuple(int(v) for v in (hi[idx].max(0) - corner)[::-1])
        U = _paint(lo[idx], hi[idx], upper[idx], corner, shape)
        if n == 1:
            W = np.where(_near(corner, shape, origin, p, start, V), U, -np.inf)
        else:
            # a frame holding the previous slot's pixels and this slot's, padded by the reach
            f_lo = np.minimum(cW, corner) - pad
            f_hi = np.maximum(cW + np.array(W.shape[::-1]),
                              corner + np.array(shape[::-1])) + pad
            frame = np.full((int(f_hi[1] - f_lo[1]), int(f_hi[0] - f_lo[0])), -np.inf)
            oy, ox = int(cW[1] - f_lo[1]), int(cW[0] - f_lo[0])
            frame[oy:oy + W.shape[0], ox:ox + W.shape[1]] = W
            best = footprint_max(frame, widths)
            uy, ux = int(corner[1] - f_lo[1]), int(corner[0] - f_lo[0])
            W = U + best[uy:uy + shape[0], ux:ux + shape[1]]
        cW = corner
        if time.perf_counter() > deadline:
            return None
    W = np.where(_near(cW, W.shape, origin, p, end, V), W, -np.inf)
    return float(np.max(W))
