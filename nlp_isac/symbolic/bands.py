"""The infeasible bands of a target inside an eavesdropper's disk interval: which
(target, eavesdropper) pairs have one (`band_pairs`), which side a slot keeps (`band_sides`),
and the CasADi margins that keep it there (`band_functions`, built once per N, shape, pairs).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from nlp_isac.core.scenario import Scenario
from nlp_isac.model import uncertainty
from nlp_isac.model.nodes import DISK_SMOOTHING, NodeShape, distance_m
from nlp_isac.symbolic.params import Params, parameter_symbol


def band_pairs(sc: Scenario, shape: NodeShape) -> list[tuple[int, int]]:
    """Target-eavesdropper pairs (k, j) whose band is infeasible: eavesdropper j has a disk
    (``shape.samples[j] > 0``) and Gamma_t,k >= Gamma_e,j.

    Where target k's distance lies inside eavesdropper j's disk interval [d_min, d_max], the
    floor (13c) asks zeta(d_t) >= Gamma_t d_t^2 and the cap (13d) zeta(d_t) <= Gamma_e d_t^2
    at the same distance: no design meets both with a margin. The disk samples cannot see this
    (the NLPs impose the cap at fixed samples only), so the NLPs keep each slot on one side of
    every such band (`band_functions`).
    """
    return [(k, j) for k in range(shape.targets) for j, S in enumerate(shape.samples)
            if S > 0 and sc.gamma_t_all[k] >= sc.gamma_e_all[j]]


def band_sides(sc: Scenario, rho: np.ndarray, shape: NodeShape
               ) -> tuple[np.ndarray, np.ndarray]:
    """The side of every band to keep per slot, chosen at trajectory ``rho`` (N, 2).

    Returns
    -------
    above, below : (P, N) float (0 or 1), P = len(band_pairs)
        ``above``: keep d_t >= d_max (the farther side, also where the disk contains the UAV's
        ground point); ``below``: keep d_t <= d_min. Exactly one is 1 per row: the side of the
        nearer end of the interval at ``rho``.
    """
    pairs = band_pairs(sc, shape)
    rho = np.asarray(rho, dtype=float)
    d_min, d_max = uncertainty.distance_interval(sc, rho)
    delta = uncertainty.horizontal_offset_m(sc, rho)
    above = np.zeros((len(pairs), rho.shape[0]))
    for i, (k, j) in enumerate(pairs):
        d_t = distance_m(rho, sc.targets[k], sc.altitude_m)
        up = (d_t - d_min[j] >= d_max[j] - d_t) | (delta[j] <= sc.error_m[j])
        above[i] = up
    return above, 1.0 - above


@dataclass(frozen=True)
class BandFunctions:
    """``margins(rho (2, N), p, above (P, N), below (P, N)) -> (P, N)``, feasible when >= 0:
    ``above``: ``(h_t^2 - (delta_e + r)^2) / D^2`` (d_t >= d_max), ``below``:
    ``(delta_l - r - h_te) / D`` (d_t <= d_min), with the smooth bounds ``delta_e =
    sqrt(h_e^2 + eps^2) >= delta >= delta_l = h_e^2 / sqrt(h_e^2 + eps^2)`` and ``h_te =
    sqrt(h_t^2 + eps^2) >= h_t`` (conservative, no sqrt at 0); rows of `band_pairs`."""

    N: int
    pairs: tuple[tuple[int, int], ...]
    margins: ca.Function


def band_functions(N: int, shape: NodeShape, pairs: tuple[tuple[int, int], ...]
                   ) -> BandFunctions:
    """The band rows of ``pairs`` (`band_pairs`; built once per N, shape and pairs)."""
    return _band_functions(int(N), shape, tuple(pairs))


@functools.cache
def _band_functions(N: int, shape: NodeShape, pairs: tuple[tuple[int, int], ...]
                    ) -> BandFunctions:
    rho = ca.SX.sym("rho", 2, N)
    p = parameter_symbol(shape)
    P = Params(p, shape)
    above = ca.SX.sym("above", len(pairs), N)
    below = ca.SX.sym("below", len(pairs), N)
    D = P["altitude_m"]
    eps2 = (DISK_SMOOTHING * D) ** 2
    rows = []
    for i, (k, j) in enumerate(pairs):
        h_t2 = ca.sum1((rho - ca.repmat(P.target(k), 1, N)) ** 2)
        h_e2 = ca.sum1((rho - ca.repmat(P.eavesdropper(j), 1, N)) ** 2)
        r = P.error(j)
        far = (h_t2 - (ca.sqrt(h_e2 + eps2) + r) ** 2) / D**2
        near = (h_e2 / ca.sqrt(h_e2 + eps2) - r - ca.sqrt(h_t2 + eps2)) / D
        rows.append(above[i, :] * far + below[i, :] * near)
    out = ca.vertcat(*rows) if rows else ca.SX(0, N)
    f = ca.Function(f"bands_N{N}{shape.tag}_P{len(pairs)}", [rho, p, above, below], [out],
                    ["rho", "p", "above", "below"], ["margins"])
    return BandFunctions(N, pairs, f)
