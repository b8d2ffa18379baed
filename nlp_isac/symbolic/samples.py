"""The disk samples of the NLPs: the starting samples (`initial_samples`), one exchange step
that replaces samples by the worst distances of a design (`exchange_samples`, against the
rigorous `nlp_isac.model.uncertainty.worst_case`), and the lower bounds of the cap rows
(`disk_lower_bounds`). numpy only.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nlp_isac.core.scenario import Scenario
from nlp_isac.model import uncertainty
from nlp_isac.model.nodes import NodeShape, samples_for_distance


def initial_samples(shape: NodeShape, N: int, exchange_slots: int) -> np.ndarray:
    """The starting disk samples (J, N, S), S = max(shape.samples) (0 columns: no disk).

    The first ``S - exchange_slots`` samples of a disk are spread evenly over [-1, 1] (the
    interval's ends included) and stay fixed; the last ``exchange_slots`` start between them
    and are exchanged for the worst distances found (`exchange_samples`).
    """
    S = max(shape.samples)
    out = np.zeros((shape.eavesdroppers, N, S))
    if S == 0:
        return out
    even = np.linspace(-1.0, 1.0, S)
    n_fixed = max(S - int(exchange_slots), min(S, 2))
    base = np.linspace(-1.0, 1.0, n_fixed)
    extra = [v for v in even if np.min(np.abs(base - v)) > 1e-9][:S - n_fixed]
    extra += [0.5 * (base[0] + base[-1])] * (S - n_fixed - len(extra))
    out[:] = np.concatenate([base, extra])
    return out


def exchange_samples(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray,
                     samples: np.ndarray, shape: NodeShape, *, caps: bool,
                     sampled_rate_e: np.ndarray | None, exchange_slots: int, rate_tol: float,
                     turn: np.ndarray) -> tuple[np.ndarray, int, dict[str, float]]:
    """Replace exchange samples by the worst distances of a design (one exchange step).

    Parameters
    ----------
    rho, b, A : the design (N, 2), (N, M) or (N, K, M), (N, M, M)
    samples : (J, N, S) float
        The current disk samples (`initial_samples`), shared by the K streams.
    sampled_rate_e : (E, N) float or None
        The NLP's eavesdropper rates at the samples (`JointSolver.eavesdropper_rates`);
        (K E, N), stream-major, for K >= 2 streams: each stream's worst distance is wanted
        where its refined worst rate exceeds its sampled one.
    exchange_slots : int
        The last ``exchange_slots`` samples of a disk may be replaced.
    rate_tol : float
        A slot's sample set is refined for the rate when the refined worst rate
        (`nlp_isac.model.uncertainty.worst_case`) exceeds the sampled one by more than this, bps/Hz.
    turn : (J, N) int
        Round-robin counters of the exchange slots (updated in place).

    Returns
    -------
    samples : (J, N, S) float
        The new samples (a copy).
    changed : int
        Number of samples replaced (0: nothing to exchange).
    info : dict
        ``cap_bound_min`` (the rigorous lower bound of the scaled cap margin over every disk),
        ``rate_gap_max`` (bps/Hz), ``shortfall`` (J, N): how far the rigorous cap bound falls
        below 0 per disk and slot (0 where it holds), for raising that slot's sampled margin.
    """
    out = np.array(samples, dtype=float)
    wc = uncertainty.worst_case(sc, rho, b, A)
    S = out.shape[2]
    n_ex = min(int(exchange_slots), S)
    s_cap = samples_for_distance(sc, rho, np.asarray(wc.d_cap))
    # per stream k (one for a (N, M) b): the worst eavesdropper distance of that stream
    rate_e, d_rate = np.asarray(wc.rate_e), np.asarray(wc.d_rate)
    if rate_e.ndim == 2:
        rate_e, d_rate = rate_e[None], d_rate[None]
    s_rate = [samples_for_distance(sc, rho, d) for d in d_rate]
    if sampled_rate_e is not None:     # stream-major rows: (K, E, N)
        sampled_rate_e = np.asarray(sampled_rate_e).reshape(len(rate_e), -1,
                                                            np.shape(sampled_rate_e)[-1])
    owner = shape.row_owner
    changed = 0
    info: dict[str, Any] = {"cap_bound_min": float("inf"), "rate_gap_max": 0.0,
                            "shortfall": np.zeros(out.shape[:2])}
    for j, S_j in enumerate(shape.samples):
        if S_j == 0:
            continue
        wants = []
        cap = np.asarray(wc.cap_bound)[j]
        info["cap_bound_min"] = min(info["cap_bound_min"], float(cap.min()))
        if caps:
            wants.append((cap < 0.0, s_cap[j]))
            info["shortfall"][j] = np.maximum(-cap, 0.0)
            changed += int(np.sum(cap < 0.0))
        if sampled_rate_e is not None:
            for k, sampled in enumerate(sampled_rate_e):
                gap = rate_e[k, j] - np.max(sampled[owner == j], axis=0)
                info["rate_gap_max"] = max(info["rate_gap_max"], float(gap.max()))
                wants.append((gap > rate_tol, s_rate[k][j]))
        for need, s_new in wants:
            for n in np.flatnonzero(need):
                if n_ex == 0 or np.min(np.abs(out[j, n] - s_new[n])) <= 1e-9:
                    continue              # already a sample: the NLP imposes it
                k = S - n_ex + int(turn[j, n] % n_ex)
                turn[j, n] += 1
                out[j, n, k] = s_new[n]
                changed += 1
    return out, changed, info


def disk_lower_bounds(shape: NodeShape, N: int, margin: float, delta: np.ndarray,
                      slots: slice | None = None) -> np.ndarray:
    """Lower bounds of the eavesdropper cap rows (E per slot, slot by slot): ``margin``, plus
    ``delta[j, n]`` on the disk-sample rows of eavesdropper j in slot n (the exchange raises
    it where the rigorous bound fell short between samples).

    Parameters
    ----------
    delta : (J, N) float, or a scalar
    slots : slice, optional
        The slots the rows cover (default all N).
    """
    delta = np.broadcast_to(np.asarray(delta, dtype=float),
                            (shape.eavesdroppers, N))[:, slots or slice(None)]   # (J, n)
    per_row = delta[shape.row_owner] * shape.disk_rows[:, None]            # (E, n)
    return (margin + per_row).T.ravel()
