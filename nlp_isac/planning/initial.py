"""Initial trajectories and the threshold feasibility checks that run before any solver.

The paper leaves the AO's initial trajectory open. Straight flight is a poor local optimum
when it passes near the eavesdropper, so the AO starts from the best of several candidates:

* ``straight``: the uniform-speed straight line, when every slot passes the test the DP
  applies to a position (the closed-form check and, with disks, off the knife-edge bands);
* ``dp``: a dynamic-programming path over a grid of the reachable region that maximizes the
  sum over slots of a cheap per-position *proxy* secrecy rate, under the exact speed and
  end-point constraints (1), (2). The proxy is the secrecy rate of the best single beam at
  that position with no sensing covariance: the principal generalized eigenvector of
  ``(I/P + H_u, I/P + H_e)`` (the rank-one secrecy beam), scaled down to meet the
  eavesdropper cap (13d); positions where that beam misses the target floor (13c) count as
  zero, positions where no covariance at all meets (13c) with (13d) are excluded;
* ``dp (energy-weighted)``: with an energy budget that the ``dp`` path exceeds, the same DP
  with every move charged a weighted propulsion energy, the least weight whose path meets
  the budget (`budget_dp_path`): within the budget on admitted positions only (the AO also
  keeps the candidates pulled towards the least-energy flight, `energy.within_budget`).

Several targets and eavesdroppers: the eavesdroppers are rows of distances
(`nodes.EavesdropperRows`; a disk is sampled over its exact distance interval), the secrecy beam
weighs each eavesdropper's rows, the closed-form test takes the least over the rows (a
necessary condition), and with disks the DP path is re-run until the beamforming step's most
robust design keeps target slack at every slot (`_dp_path`).

The same grid tells, before any solve, whether the thresholds can be met at all: a slot whose
reachable positions all fail the closed-form test
(`nlp_isac.steps.closed_forms.max_target_gain_w`) is reported with the threshold to change.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable

import numpy as np

from nlp_isac.core.constants import CLOSED_FORM_DISK_SAMPLES, LARGE_M, SDR_DISK_SAMPLES
from nlp_isac.core.errors import ScenarioError, distinct
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SchemeSpec
from nlp_isac.model import energy, kernels, nodes, secrecy, uncertainty
from nlp_isac.planning.raster import NoPath, Raster, best_path, raster_counts, reachable_raster
from nlp_isac.steps.closed_forms import (
    SUBSPACE_MIN_M,
    max_target_gain_w,
    mrt_design,
    secrecy_beam,
    span_gains_w,
)

#: Grid points per V_max in the DP initializer.
GRID_PER_STEP = 3
#: Largest number of grid points along a side of the DP grid (long paths get a coarser grid).
MAX_GRID_SIDE = 240


#: Largest estimated peak memory (bytes) and time (seconds) of one solve that `check_size`
#: lets through.
MEMORY_LIMIT_B = 8e9
TIME_LIMIT_S = 24 * 3600.0


# --------------------------------------------------------------------------- size estimate
#: The beams of every scheme (`nlp_isac.core.schemes.SchemeSpec.beam`): `size_estimate`'s
#: default, the most a solve of any scheme may need.
ALL_BEAMS = ("optimized", "mrt")


def size_estimate(sc: Scenario, beams: Iterable[str] = ALL_BEAMS, *, path: str = "ao"
                  ) -> tuple[float, float, str]:
    """Rough peak memory and time of one solve of one scheme, and the dominant field.

    ``path`` is what the method builds: ``"ao"`` (an N-slot cvxpy problem per step: every
    AO, and the methods that run one) or ``"nlp"`` (the joint NLP from its per-slot SDR
    start, no N-slot cvxpy problem: ``0.25 GB + 2.2 kB N^2`` for IPOPT's factorization and
    ``0.06 s N``, fitted to ``joint_nlp`` at N = 96, 192, 384: 0.25, 0.25, 0.56 GB peak and
    4, 8, 19 s on the quiet development machine); the proxy terms below are common.

    A fit to ``nlp-isac run --schemes proposed`` on the 2-core development machine
    (`scripts/size_measure.py`: N = 24..192 at M = 4, M = 4..128 at N = 24; within 25 %):

    * memory ``0.25 GB + 130 kB N^2`` (the compiled cvxpy problems grow as N^2)
      ``+ 110 B K M^2`` (the DP proxy's per-position M x M matrices over the K grid points)
      ``+ 2 B N K`` (the DP's back pointers);
    * time ``6.5 ns K M^3`` (the proxy's eigenproblems) ``+ 15 x 0.45 s (N / 24)^1.6``
      (typical outer iterations times the time of one).

    The proxy of the optimized beams is solved in the channels' span from
    `nlp_isac.steps.closed_forms.SUBSPACE_MIN_M` antennas on: when ``beams`` (those of the
    schemes asked for) hold no ``"mrt"`` (whose proxy, the MRT design, keeps an M x M
    sensing covariance per grid point), its terms are ``64 B K M V`` and ``2 ns K M V^2``
    instead (V the channel and steering vectors per position); above
    `nlp_isac.core.constants.LARGE_M` antennas, where it works in their closed-form Gram
    (`proxy_value`), ``160 B K V^2`` and ``0.2 us K V^3`` (measured at M = 1024, V = 3
    and 11: about 110 and 160 B, 0.2 and 0.08 us). The designs' own N x M x M arrays
    (``128 B N M^2``, ``5 ns N M^3`` for their eigendecompositions) are what grows with M.

    Returns
    -------
    memory_b, time_s : float
    field : {"slots", "antennas"}
        The field whose term dominates the memory.
    """
    N, M = float(sc.slots), float(sc.antennas)
    K = float(np.prod(raster_counts(sc, _spacing(sc))))
    if path == "nlp":
        cvx, steady = 2.2e3 * N**2, 0.06 * N
    else:
        cvx, steady = 1.3e5 * N**2, 15 * 0.45 * (N / 24.0) ** 1.6
    if "mrt" in set(beams) or M < SUBSPACE_MIN_M:
        proxy, proxy_s = 110.0 * K * M**2, 6.5e-9 * K * M**3
    else:
        V = 1.0 + sc.n_targets + sum(CLOSED_FORM_DISK_SAMPLES if r > 0 else 1
                                     for r in sc.error_m)
        grid, grid_s = ((160.0 * K * V**2, 2e-7 * K * V**3) if M > LARGE_M
                        else (64.0 * K * M * V, 2e-9 * K * M * V**2))
        proxy = grid + 128.0 * N * M**2
        proxy_s = grid_s + 5e-9 * N * M**3
    memory = 2.5e8 + cvx + proxy + 2.0 * N * K
    seconds = proxy_s + steady
    return memory, seconds, "slots" if cvx + 2.0 * N * K >= proxy else "antennas"


def check_size(sc: Scenario, beams: Iterable[str] = ALL_BEAMS, *, path: str = "ao") -> None:
    """Refuse a scenario whose estimated memory or time (`size_estimate`, for the schemes'
    ``beams`` and the method's ``path``) is over the limits `MEMORY_LIMIT_B`, `TIME_LIMIT_S`,
    with the estimate in the message."""
    memory, seconds, field = size_estimate(sc, beams, path=path)
    if memory <= MEMORY_LIMIT_B and seconds <= TIME_LIMIT_S:
        return
    raise ScenarioError(
        field, f"is {getattr(sc, field)} (with slots = {sc.slots}, antennas = {sc.antennas}): "
        f"one solve would need about {memory / 1e9:.3g} GB of memory and "
        f"{seconds / 3600:.3g} h, over the limits {MEMORY_LIMIT_B / 1e9:g} GB and "
        f"{TIME_LIMIT_S / 3600:g} h",
        "use fewer slots or antennas")


# --------------------------------------------------------------------------- the DP on disks
#: Relative target slack of the most robust design that the DP start keeps, on scenarios
#: with error disks, wherever a path with it exists (`_dp_path`).
DISK_DP_MARGIN = 1e-3
#: Most DP re-runs that exclude positions without that slack.
DISK_DP_ROUNDS = 6


# --------------------------------------------------------------------------- the proxy
def row_secrecy_rate(geo: nodes.Nodes, b: np.ndarray, A: np.ndarray | None) -> np.ndarray:
    """``[R_u - max_r R_e,r]^+`` over the eavesdropper rows, bps/Hz, (N,): the secrecy rate
    (exact for known eavesdroppers; on a disk, the worst over its rows only). ``A`` None: no
    sensing covariance (nothing M x M is allocated)."""
    def sinr(h: np.ndarray) -> np.ndarray:
        return kernels.beam_gain(h, b) if A is None else secrecy.sinr(h, b, A)

    return _secrecy_of_sinr(sinr(geo.h_u), [sinr(h) for h in geo.h_e])


def _secrecy_of_sinr(sinr_u: np.ndarray, sinr_e: Iterable[np.ndarray]) -> np.ndarray:
    """``[R_u - max_r R_e,r]^+`` (N,) bps/Hz from the user's SINR (N,) and the rows' ((N,)
    each)."""
    r_u = secrecy.rate(sinr_u)
    r_e = np.max(np.stack([secrecy.rate(s) for s in sinr_e]), axis=0)
    return np.maximum(r_u - r_e, 0.0)


def proxy_value(sc: Scenario, points: np.ndarray, *, caps: bool, beam: str,
                bands: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Per-position proxy secrecy rate and feasibility, each (K,).

    Parameters
    ----------
    points : (K, 2) float
        Candidate UAV positions, metres.
    beam : {"optimized", "mrt"}
        Proxy beam: the secrecy beam of `secrecy_beam`, or the MRT design of `mrt_design`
        (whose value is the scheme's true per-slot rate for known eavesdroppers). Disks are
        evaluated at their `CLOSED_FORM_DISK_SAMPLES` rows.

    Above `nlp_isac.core.constants.LARGE_M` antennas the optimized beam's proxy is computed
    from the nodes' distances and the closed-form Gram of their steering vectors
    (`nlp_isac.steps.closed_forms.span_gains_w`): no (K, M) array; at and below, from the
    steering vectors.

    Returns
    -------
    value : (K,) float, bps/Hz
    feasible : (K,) bool
        Whether some design may meet the thresholds at that position (`max_target_gain_w`;
        for ``"mrt"``: whether the MRT design meets every target floor), and the position is
        no knife edge of a floor and a disk's cap (`nlp_isac.model.uncertainty.knife_edge`; not
        checked with ``bands=False``).
    """
    if sc.n_users > 1:  # K users: the sum of each user's one-user proxy (a heuristic start)
        parts = [proxy_value(sc.replace(user_m=(float(u[0]), float(u[1]))), points,
                             caps=caps, beam="optimized", bands=bands) for u in sc.users]
        return np.sum([p[0] for p in parts], axis=0), parts[0][1]
    edge = np.zeros(len(points), bool)
    if bands and caps and sc.uncertain:
        edge = uncertainty.knife_edge(sc, points)
    if beam == "optimized" and sc.antennas > LARGE_M:   # no M-vector over the raster
        return _span_proxy(sc, points, caps=caps, edge=edge)
    geo = nodes.nodes(sc, points, CLOSED_FORM_DISK_SAMPLES)
    need = geo.floor_w * (1.0 + 1e-6)
    if beam == "mrt":
        b, A, feasible = mrt_design(sc, geo, rigorous=False)
        feasible = feasible & ~edge
        return np.where(feasible, row_secrecy_rate(geo, b, A), 0.0), feasible
    b = secrecy_beam(sc, geo, caps=caps)
    gain = np.abs(np.einsum("kni,ni->kn", geo.phi_t.conj(), b)) ** 2
    meets = np.all(gain >= need, axis=0)
    feasible = np.all(max_target_gain_w(sc, geo, caps=caps) >= need,
                      axis=0) & ~edge
    return np.where(meets, row_secrecy_rate(geo, b, None), 0.0), feasible


def _span_proxy(sc: Scenario, points: np.ndarray, *, caps: bool, edge: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """`proxy_value` of the optimized beam above `nlp_isac.core.constants.LARGE_M` antennas:
    the same value and test from the closed forms in the steering vectors' Gram matrix
    (`nlp_isac.steps.closed_forms.span_gains_w`), without an M-vector per grid point (one
    user; ``edge`` the knife-edge positions)."""
    d_ut, rows = nodes.node_distances(sc, points, CLOSED_FORM_DISK_SAMPLES)
    zeta, bound = span_gains_w(sc, d_ut, rows, caps=caps)
    T = d_ut.shape[0] - 1
    need = nodes.target_threshold_w(sc, d_ut[1:]) * (1.0 + 1e-6)
    sinr = nodes.channel_gain(sc, np.concatenate([d_ut, rows.d], axis=0)) ** 2 * zeta
    meets = np.all(zeta[1:T + 1] >= need, axis=0)
    feasible = np.all(bound >= need, axis=0) & ~edge
    return np.where(meets, _secrecy_of_sinr(sinr[0], sinr[T + 1:]), 0.0), feasible


# --------------------------------------------------------------------------- the DP path
def dp_grid(sc: Scenario) -> Raster:
    """The DP's raster (`nlp_isac.planning.raster.reachable_raster`): spacing V_max /
    `GRID_PER_STEP`, coarsened (down to V_max) for long paths so that the grid keeps about
    `MAX_GRID_SIDE` points a side."""
    return reachable_raster(sc, _spacing(sc))


def _spacing(sc: Scenario) -> float:
    return min(sc.v_step_m, max(sc.v_step_m / GRID_PER_STEP, sc.max_path_m / MAX_GRID_SIDE))


def dp_trajectory(sc: Scenario, value: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                  *, what: str = "gamma_t",
                  leg_cost: Callable[[np.ndarray], np.ndarray] | None = None) -> np.ndarray:
    """Trajectory maximizing sum_n value(rho[n]) - sum_n leg_cost(|rho[n+1] - rho[n]|)
    over the grid `dp_grid` under (1) and (2) (`nlp_isac.planning.raster.best_path`).

    Parameters
    ----------
    value : callable
        ``value(points (K, 2)) -> (value (K,), feasible (K,))``.
    what : str
        Threshold names for the error message.
    leg_cost : callable, optional
        ``leg_cost(lengths (L,) m) -> (L,)`` in the units of ``value``, charged for every
        move (from rho_I, between grid points, to rho_F); None: no cost.

    Returns
    -------
    (N, 2) float, metres

    Raises
    ------
    ScenarioError
        When no grid path meets the thresholds at every slot.
    """
    grid = dp_grid(sc)
    val, feas = value(grid.points)
    admitted = np.where(feas, val, -np.inf).reshape(grid.shape)
    try:
        rho, _ = best_path(sc, grid, admitted, leg_cost=leg_cost, ties="last")
    except NoPath as exc:
        if exc.slot is None:
            raise ScenarioError(what, "no flyable path meets the beampattern thresholds at "
                                "every slot", "lower gamma_t, raise gamma_e or p_max_w"
                                ) from None
        disk = (" (an error disk's band where a target's floor meets its cap, "
                "uncertainty.knife_edge, counts as not meeting them)" if sc.uncertain else "")
        raise ScenarioError(
            what, f"no reachable position at slot {exc.slot} meets the beampattern "
            f"thresholds{disk}",
            "lower gamma_t, raise gamma_e or p_max_w, "
            + ("shrink eavesdropper_error_m, " if sc.uncertain else "") + "or move the nodes"
        ) from None
    return rho


# --------------------------------------------------------------------------- checks
def threshold_names(caps: bool) -> str:
    return "gamma_t/gamma_e" if caps else "gamma_t"


def slot_feasibility(sc: Scenario, rho: np.ndarray, *, caps: bool,
                     beam: str = "optimized") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-slot test that some design may meet the thresholds at the positions ``rho``.

    Exact for one target and one known eavesdropper; otherwise a necessary condition
    (`max_target_gain_w`: a slot it rejects admits no design).

    Returns
    -------
    ok : (N,) bool
    gain : (T, N) float
        Best target gain, or its upper bound (for ``beam="mrt"``: the MRT design's), watts.
    need : (T, N) float
        Target floors with the 1e-6 margin, watts.
    """
    geo = nodes.nodes(sc, rho, CLOSED_FORM_DISK_SAMPLES)
    need = geo.floor_w * (1.0 + 1e-6)
    if beam == "mrt" and sc.n_users == 1:  # K users: the bound of any design
        b, A, ok = mrt_design(sc, geo)
        gain = np.stack([secrecy.beampattern(phi, b, A) for phi in geo.phi_t])
        return ok, gain, need
    gain = max_target_gain_w(sc, geo, caps=caps)
    return np.all(gain >= need, axis=0), gain, need


def check_fixed_trajectory(sc: Scenario, rho: np.ndarray, *, caps: bool,
                           beam: str = "optimized", slots: np.ndarray | None = None) -> None:
    """Raise `ScenarioError` when some slot of a fixed trajectory admits no feasible beam.

    ``slots`` are the 1-based slot numbers of the rows of ``rho`` (default 1..len(rho);
    the end points alone: ``[1, N]``)."""
    numbers = np.arange(1, len(rho) + 1) if slots is None else np.asarray(slots)
    if caps and sc.uncertain:
        _refuse_fixed_bands(sc, rho, numbers)
    ok, gain, need = slot_feasibility(sc, rho, caps=caps, beam=beam)
    bad = np.flatnonzero(~ok)
    if len(bad):
        n = int(bad[0])
        k = int(np.argmin(gain[:, n] / need[:, n]))
        g, f = distinct(float(gain[k, n]), float(need[k, n]))
        which = f" of target {k + 1}" if sc.n_targets > 1 else ""
        bound = "" if beam == "mrt" or not sc.features else " (an upper bound)"
        raise ScenarioError(
            threshold_names(caps),
            f"at slot {numbers[n]} (UAV at ({rho[n, 0]:.2f}, {rho[n, 1]:.2f}) m) the best "
            f"target gain{which} {g} W{bound} is below the floor gamma_t*d_t^2 = {f} W"
            + (" under the eavesdropper cap" if caps else ""),
            "lower gamma_t, raise gamma_e or p_max_w")


@functools.lru_cache(maxsize=16)
def _dp_path(sc: Scenario, caps: bool, beam: str) -> np.ndarray:
    """End points checked exactly, then the DP path (read-only; cached so that the input
    check and the AO's initial candidates compute it once).

    With error disks the closed-form test of the proxy is only necessary (a relaxation, at
    the rows), so the path may cross positions where no design meets (13c) with (13d) over
    the whole disk, or only barely (the SDR then has no interior). Each slot of the path is
    then checked by the beamforming step's most robust design (`robust_floor_margin`);
    positions with less than `DISK_DP_MARGIN` of target slack, and their grid neighbours,
    are excluded and the DP is run again, up to `DISK_DP_ROUNDS` times (the last path is
    kept if none is clean: the input check stays a necessary condition).
    """
    ends = np.array([sc.start_m, sc.end_m])
    check_fixed_trajectory(sc, ends, caps=caps, beam=beam, slots=np.array([1, sc.slots]))
    try:
        rho = _DpSearch(sc, caps, beam).path(None)
    except ScenarioError:
        if caps and sc.uncertain:
            _refuse_bands(sc, beam)   # say so when the knife-edge bands are the cause
        raise
    rho.setflags(write=False)
    return rho


def slot_spans(slots: np.ndarray) -> str:
    """1-based slot numbers as spans: ``[10, 11, 12, 19]`` -> ``"10-12, 19"``."""
    spans: list[list[int]] = []
    for n in np.unique(np.asarray(slots, dtype=int)).tolist():
        if spans and spans[-1][1] == n - 1:
            spans[-1][1] = n
        else:
            spans.append([n, n])
    return ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in spans)


def _slots_text(slots: np.ndarray) -> str:
    """``"slot 19"`` or ``"slots 10-12, 19"`` (1-based numbers)."""
    return ("slot " if len(slots) == 1 else "slots ") + slot_spans(slots)


def _band_reason(sc: Scenario, k: int, j: int) -> tuple[str, str]:
    """Why a slot on the knife-edge band of (target k, eavesdropper j) leaves no room, and
    the fix (`uncertainty.knife_edge`)."""
    ratio = sc.gamma_e_all[j] / sc.gamma_t_all[k]
    return (f"the target's distance lies in the disk's distance interval: there a point of "
            f"the disk has the target's steering vector, so the floor gamma_t*d_t^2 and the "
            f"cap gamma_e*d_t^2 leave no room (gamma_e/gamma_t = {ratio:.6g}, at most 1 + "
            f"{uncertainty.KNIFE_EDGE_RTOL:g}; a design could only meet both at equality)",
            f"shrink eavesdropper_error_m, raise gamma_e above (1 + "
            f"{uncertainty.KNIFE_EDGE_RTOL:g}) gamma_t, or move the nodes")


def _refuse_fixed_bands(sc: Scenario, rho: np.ndarray, numbers: np.ndarray) -> None:
    """The rule for a fixed trajectory (and the fixed end points) on a knife-edge band: a
    slot where some target's floor and some disk's cap coincide admits a design only at the
    equality of both, which no solver meets with the verifier's margin; every method and
    scheme refuses it before solving, naming the slots (``numbers``: 1-based, of the rows of
    ``rho``) and the pairs."""
    pairs = uncertainty.knife_edge_pairs(sc, rho)                  # (T, J, len(rho))
    if not pairs.any():
        return
    slots = numbers[np.any(pairs, axis=(0, 1))]
    named = [(int(k), int(j)) for k, j in zip(*np.nonzero(np.any(pairs, axis=2)),
                                               strict=True)]
    which = ", ".join(f"target {k + 1} in eavesdropper {j + 1}'s band at "
                      f"{_slots_text(numbers[pairs[k, j]])}" for k, j in named)
    ends = {1: "start_m", sc.slots: "end_m"}
    where = (" (" + " and ".join(ends[int(n)] for n in slots) + ", where every flight is)"
             if len(rho) == 2 and slots.size else f" (of 1-{sc.slots})")
    why, fix = _band_reason(sc, *named[0])
    raise ScenarioError(
        threshold_names(True),
        f"{_slots_text(slots)}{where} {'lies' if len(slots) == 1 else 'lie'} on the "
        f"knife-edge band of an error disk ({which}): "
        f"{why}", fix)


def _refuse_bands(sc: Scenario, beam: str) -> None:
    """When the DP finds no path only because every path on its grid puts some slot on a
    knife-edge band (`uncertainty.knife_edge`: it does find one with the bands admitted),
    raise the `ScenarioError` that says so, naming the target, the eavesdropper and the
    fields to change; else return."""
    search = _DpSearch(sc, True, beam, bands=False)
    try:
        rho = dp_trajectory(sc, search.value, what=search.what)
    except ScenarioError:
        return   # not the bands alone
    pairs = uncertainty.knife_edge_pairs(sc, rho[1:-1])          # (T, J, K)
    k, j = (int(v[0]) for v in np.nonzero(np.any(pairs, axis=2)))
    which = (f" (target {k + 1}, eavesdropper {j + 1})" if sc.n_targets > 1 or
             sc.n_eavesdroppers > 1 else "")
    why, fix = _band_reason(sc, k, j)
    raise ScenarioError(
        threshold_names(True),
        f"every flyable path from start_m to end_m (on the DP grid of {search.h:.3g} m) puts "
        f"some slot on the knife-edge band of the error disk{which}, where {why}", fix)


class _DpSearch:
    """The DP over the proxy map of one scenario (`dp_trajectory`), the map computed once,
    with the robust re-runs of `_dp_path` on scenarios with error disks."""

    def __init__(self, sc: Scenario, caps: bool, beam: str, *,
                 bands: bool = True) -> None:
        self.sc, self.caps, self.beam = sc, caps, beam
        self.bands = bands   # False: knife-edge bands admitted (`_refuse_bands` only)
        self.what = threshold_names(caps)
        grid = dp_grid(sc)
        self.xs, self.ys, self.h = grid.xs, grid.ys, grid.spacing_m
        self.excluded = np.zeros((len(self.ys), len(self.xs)), dtype=bool)
        self._proxy: tuple[np.ndarray, np.ndarray] | None = None
        #: robust target slack per position checked (`robust_floor_margin`)
        self.known: dict[tuple[float, float], float] = {}

    def value(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self._proxy is None or len(self._proxy[0]) != len(p):
            self._proxy = proxy_value(self.sc, p, caps=self.caps,
                                      beam=self.beam, bands=self.bands)
        val, feas = self._proxy
        xs, ys, h = self.xs, self.ys, self.h
        ix = np.clip(np.rint((p[:, 0] - xs[0]) / h).astype(int), 0, len(xs) - 1)
        iy = np.clip(np.rint((p[:, 1] - ys[0]) / h).astype(int), 0, len(ys) - 1)
        return val, feas & ~self.excluded[iy, ix]

    def path(self, leg_cost: Callable[[np.ndarray], np.ndarray] | None,
             robust: bool = True) -> np.ndarray:
        """The DP path with ``leg_cost`` (see `dp_trajectory`); with disks (and ``robust``)
        re-run while some slot lacks robust target slack (`_dp_path`)."""
        sc = self.sc
        rho = dp_trajectory(sc, self.value, what=self.what, leg_cost=leg_cost)
        if not (robust and sc.uncertain and self.caps and self.beam == "optimized"):
            return rho
        xs, ys, h = self.xs, self.ys, self.h
        known = self.known
        for _ in range(DISK_DP_ROUNDS):
            # a slot's slack depends on its position only: check the positions that the
            # earlier rounds' paths did not visit
            keys = [(float(x), float(y)) for x, y in rho[1:-1]]
            new = list(dict.fromkeys(k for k in keys if k not in known))
            if new:
                known.update(zip(new, robust_floor_margin(sc, np.array(new)).tolist(),
                                 strict=True))
            slack = np.array([known[k] for k in keys])
            weak = np.flatnonzero(slack < DISK_DP_MARGIN) + 1
            if len(weak) == 0:
                break
            for n in weak:
                ix = int(np.rint((rho[n, 0] - xs[0]) / h))
                iy = int(np.rint((rho[n, 1] - ys[0]) / h))
                self.excluded[max(iy - 1, 0):iy + 2, max(ix - 1, 0):ix + 2] = True
            try:
                rho = dp_trajectory(sc, self.value, what=self.what, leg_cost=leg_cost)
            except ScenarioError:
                break
        return rho


#: Bisection steps on the energy weight of `budget_dp_path`.
BUDGET_DP_BISECTIONS = 12


@functools.lru_cache(maxsize=16)
def budget_dp_path(sc: Scenario, caps: bool, beam: str = "optimized"
                   ) -> np.ndarray | None:
    """A DP start within the energy budget that avoids what the DP avoids (read-only).

    The DP of `_dp_path` with every move charged ``lam E_leg(length) / E_ref`` (proxy
    bps/Hz; E_leg = t_s P(length / t_s) the move's propulsion energy, `nlp_isac.model.energy`,
    E_ref the least flight energy per move): the least ``lam`` (bisection over
    `BUDGET_DP_BISECTIONS` steps, ``lam`` first doubled until a path meets the budget)
    whose path's exact energy meets ``energy_budget_j``; with disks the robust re-runs of
    `_dp_path` at that weight, and the bisection again on the positions they leave when
    their detours break the budget. Unlike pulling a path towards the
    least-energy flight (`nlp_isac.model.energy.within_budget`), every slot stays on positions the
    proxy map admits: off the knife-edge bands of error disks (the straight line crosses
    the band of the paper's geometry) and, with disks, with robust target slack (the
    re-runs).

    When even the most energy-weighted path is over the budget (the grid's steps zigzag
    about the straight line, about 2 % of the least flight energy on the paper's geometry),
    that path pulled within the budget (`nlp_isac.model.energy.within_budget`) is returned if no
    slot lands on a band.

    Returns
    -------
    (N, 2) float or None
        None without a budget, when the plain DP path already meets it, or when nothing
        within it keeps off the bands.
    """
    budget = sc.energy_budget_j
    if budget is None:
        return None
    plain = _dp_path(sc, caps, beam)
    if energy.flight_energy_j(sc, plain) <= budget:
        return None
    search = _DpSearch(sc, caps, beam)
    e_ref = energy.min_flight_energy_j(sc) / (sc.slots - 1)

    def path(lam: float, robust: bool = False) -> np.ndarray:
        def cost(length: np.ndarray) -> np.ndarray:
            return lam * sc.slot_s * energy.propulsion_power_w(sc, length / sc.slot_s) / e_ref

        return search.path(cost, robust=robust)

    def fits(rho: np.ndarray) -> bool:
        return energy.flight_energy_j(sc, rho) <= budget

    for _ in range(DISK_DP_ROUNDS + 1):
        # the least weight whose path meets the budget on the positions admitted so far
        lo, hi = 0.0, 1.0
        while not fits(path(hi)):
            lo, hi = hi, 2.0 * hi
            if hi > 2.0 ** 16:   # 1 J per move outweighs any proxy value: saturated
                # the grid's least-energy admitted path is over the budget (its steps zigzag
                # about the straight line; detours round a band): pulled within it, if that
                # keeps every slot off the bands
                rho = energy.within_budget(sc, path(hi))
                edge = caps and sc.uncertain and bool(np.any(
                    uncertainty.knife_edge(sc, rho[1:-1])))
                if edge:
                    return None
                rho.setflags(write=False)
                return rho
        for _ in range(BUDGET_DP_BISECTIONS):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if fits(path(mid)) else (mid, hi)
        # with disks: the robust re-runs at that weight; when they detour over the budget,
        # the weight is bisected again on the positions they left
        rho = path(hi, robust=True)
        if fits(rho):
            rho.setflags(write=False)
            return rho
    return None


def robust_floor_margin(sc: Scenario, rho: np.ndarray) -> np.ndarray:
    """Per slot, the least relative target slack ``zeta_t / (Gamma_t d_t^2) - 1`` of the
    beamforming step's most robust design (`nlp_isac.steps.sdr.robust_slots`), which meets
    every cap over every disk; -inf where it finds none. (N,)

    Each slot's value depends on its position alone: ``rho`` may be any (K, 2) positions.
    The floors and caps constrain the whole covariance only, so with several users the
    design is the first user's (its beam plus A_s is a covariance any K beams can split)."""
    # deferred: the SDR step imports cvxpy, which only the DP on error disks needs
    from nlp_isac.steps import sdr

    rho = np.asarray(rho, dtype=float)
    if sc.n_users > 1:   # the slack is the whole covariance's: one user's step splits it
        sc = sc.replace(user_m=tuple(map(float, sc.users[0])))
    geo = nodes.nodes(sc, rho, SDR_DISK_SAMPLES, sdr.EXCHANGE_ROWS)
    N = rho.shape[0]
    b, A, ok = sdr.robust_slots(
        sc, geo, np.arange(N), np.zeros((sc.n_eavesdroppers, N), dtype=int),
        caps=True, use_subspace=True, solver="clarabel",
        solver_options={"warm_start": False})
    mg = secrecy.margins(sc, rho, b, A)
    slack = np.min(mg.target, axis=0)
    feasible = np.all(mg.eavesdropper >= -1e-6, axis=0) & (mg.power >= -1e-6)
    return np.where(feasible, slack, -np.inf)


def check_thresholds(sc: Scenario, *, spec: SchemeSpec) -> None:
    """Reject thresholds that no design of scheme ``spec`` can meet, before any solver runs.

    End points are checked exactly; intermediate slots over the DP grid of the reachable
    region (a path through feasible positions must exist).
    """
    if spec.fixed_trajectory:
        _straight_checked(sc, spec.sensing_security, spec.beam)
    else:
        _dp_path(sc, spec.sensing_security, spec.beam)


@functools.lru_cache(maxsize=16)
def _straight_checked(sc: Scenario, caps: bool, beam: str) -> bool:
    """`check_fixed_trajectory` of the straight flight, once per scenario (cached like
    `_dp_path`: the default run's skip rule and the input check both ask; a refusal raises
    and is not cached)."""
    check_fixed_trajectory(sc, secrecy.straight_trajectory(sc), caps=caps, beam=beam)
    return True


def initial_candidates(sc: Scenario, *, spec: SchemeSpec) -> dict[str, np.ndarray]:
    """Candidate initial trajectories of the AO for scheme ``spec``, by name (see the module
    docstring).

    Raises
    ------
    ScenarioError
        When the thresholds cannot be met (see `check_thresholds`).
    """
    caps, beam = spec.sensing_security, spec.beam
    out = {"dp": _dp_path(sc, caps, beam).copy()}
    straight = secrecy.straight_trajectory(sc)
    # the straight line under the DP's own test of a position (`proxy_value`): it must pass
    # the closed-form check and, with disks, keep off the knife-edge bands (a beamforming
    # step there finds no design with room, only, at best, one at the edge of both)
    edge = caps and sc.uncertain and bool(np.any(
        uncertainty.knife_edge(sc, straight)))
    if not edge and np.all(slot_feasibility(sc, straight, caps=caps,
                                            beam=beam)[0]):
        out["straight"] = straight
    budgeted = budget_dp_path(sc, caps, beam)
    if budgeted is not None:   # the DP path is over the energy budget
        out["dp (energy-weighted)"] = budgeted.copy()
    return out
