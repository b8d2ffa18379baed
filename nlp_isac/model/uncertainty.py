"""Eavesdroppers known up to an error disk: the worst case over a distance interval.

Eavesdropper j is somewhere in the horizontal disk of radius r_j around its estimate e_j; the
vertical ULA sees it only through its distance d, so a disk maps exactly to the interval

    d in [d_min, d_max],  d_min = sqrt(max(0, delta - r)^2 + D^2),
                          d_max = sqrt((delta + r)^2 + D^2),  delta = ||rho - e_j||

(`distance_interval`). `worst_case` takes the worst cap margin and eavesdropping rate over
the whole interval, never only at samples: in u = D / d every gain is a trigonometric
polynomial with a bounded second derivative, so between samples a chord bound holds; pieces
whose bound may exceed the best sampled value by more than `BOUND_RTOL` are split (a
one-dimensional branch and bound). `WorstCase` carries the values, their rigorous bounds and
the worst distances. An eavesdropper with r = 0 is evaluated at its one distance.

Finite models of a disk take it at rows of distances (`nlp_isac.model.nodes.eavesdropper_rows`);
the NLPs at disk samples (`nlp_isac.model.nodes.sample_distances`). The bound's derivation is
in docs/design/uncertainty.md.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from nlp_isac.core.covariance import CovarianceFactor
from nlp_isac.core.result import beams
from nlp_isac.core.scenario import Scenario
from nlp_isac.model import kernels

#: Target relative slack of the between-sample bounds over the sampled values.
BOUND_RTOL = 1e-9
#: Samples of the first pass over each interval (uniform in u).
MIN_SAMPLES = 33
#: Each undecided piece is split into this many.
SPLIT = 8
#: Most refinement passes (the bound stays rigorous, only looser, when they run out).
MAX_LEVELS = 12


def horizontal_offset_m(sc: Scenario, rho: np.ndarray) -> np.ndarray:
    """Horizontal distance delta = ||rho[n] - e_j|| of the UAV to each estimate, (J, N) m."""
    rho = np.asarray(rho, dtype=float)
    diff = rho[None, :, :] - sc.eavesdroppers[:, None, :]
    return np.sqrt(np.sum(diff * diff, axis=-1))


def distance_interval(sc: Scenario, rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact range [d_min, d_max] of the UAV's distance to each eavesdropper's disk.

    Parameters
    ----------
    rho : (N, 2) float
        Trajectory, metres.

    Returns
    -------
    d_min, d_max : (J, N) float
        Metres; d_min = D where the disk contains the UAV's ground point.
    """
    delta = horizontal_offset_m(sc, rho)
    r = sc.error_m[:, None]
    D2 = sc.altitude_m ** 2
    return np.sqrt(np.maximum(delta - r, 0.0) ** 2 + D2), np.sqrt((delta + r) ** 2 + D2)


# --------------------------------------------------------------------------- gains in u
def diagonal_sums(X: np.ndarray | CovarianceFactor) -> np.ndarray:
    """t_k = sum_m X[m, m + k] for k = 0 .. M - 1, (N, M) complex, of X (N, M, M).

    For a `CovarianceFactor` (X = V V^H) from V: t_k = sum_r sum_m V[m, r] conj(V[m + k, r]),
    the columns' autocorrelations, by FFTs of length 2M (O(M log M R) a slot, no M x M)."""
    if isinstance(X, CovarianceFactor):
        M = X.V.shape[1]
        F = np.fft.fft(X.V, n=2 * M, axis=1)                       # (N, 2M, R)
        return np.fft.fft(np.sum(np.abs(F) ** 2, axis=-1), axis=-1)[:, :M] / (2 * M)
    M = X.shape[-1]
    return np.stack([np.trace(X, offset=k, axis1=-2, axis2=-1) for k in range(M)], axis=-1)


def gain_in_u(t: np.ndarray, u: np.ndarray) -> np.ndarray:
    """g(u) = t_0 + 2 Re sum_{k>0} t_k exp(j pi k u) per slot.

    Parameters
    ----------
    t : (N, M) complex
        `diagonal_sums` of a Hermitian X.
    u : (N, S) float

    Returns
    -------
    (N, S) float
    """
    k = np.arange(t.shape[-1])
    ph = np.exp(1j * np.pi * u[..., None] * k)  # (N, S, M)
    w = np.where(k == 0, 1.0, 2.0)
    return np.real(np.einsum("nsk,nk->ns", ph, w * t))


def curvature_bound(t: np.ndarray) -> np.ndarray:
    """C = pi^2 sum_k k^2 |t_k| (both signs of k), bounding |g''(u)|, (N,) float."""
    k = np.arange(t.shape[-1])
    return np.pi ** 2 * 2.0 * np.sum(k * k * np.abs(t), axis=-1)


@dataclass(frozen=True)
class WorstCase:
    """Worst case over every eavesdropper's disk, per eavesdropper and slot.

    The rate fields are per stream k, (K, J, N), for a design with K beams (N, K, M), and
    (J, N) for one beam (N, M); the eavesdropper on stream k hears the other streams as noise
    unless `Scenario.eavesdropper_cancels_streams`.

    Attributes
    ----------
    rate_e : (K, J, N) or (J, N) float
        Worst eavesdropping rate found (the largest sampled), bps/Hz.
    rate_bound : (K, J, N) or (J, N) float
        Rigorous upper bound of the worst rate over the whole interval, bps/Hz.
    d_rate : (K, J, N) or (J, N) float
        Distance of ``rate_e``, metres.
    cap_margin : (J, N) float
        Least sampled scaled cap margin 1 - zeta_e / (Gamma_e d^2) (13d) of the whole
        covariance sum_k b_k b_k^H + A_s.
    cap_bound : (J, N) float
        Rigorous lower bound of that margin over the whole interval.
    d_cap : (J, N) float
        Distance of ``cap_margin``, metres.
    samples : (J,) int
        Slots in which each eavesdropper was searched over an interval (0 when r_j = 0).
    """

    rate_e: np.ndarray
    rate_bound: np.ndarray
    d_rate: np.ndarray
    cap_margin: np.ndarray
    cap_bound: np.ndarray
    d_cap: np.ndarray
    samples: np.ndarray


def _maximize(evaluate, bound, lo: np.ndarray, hi: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Maximize P functions of u, each on its interval [lo[i], hi[i]], with rigorous upper
    bounds, all intervals at once (each is searched independently).

    ``evaluate(u (S,), i (S,)) -> (S,)``: function i[s] at u[s];
    ``bound(u_a, u_b, f_a, f_b, i) -> (Q,)``: an upper bound of function i[q] on each piece
    [u_a, u_b]. Each interval is sampled at `MIN_SAMPLES` points; pieces whose bound
    exceeds their function's best value by more than `BOUND_RTOL` (relative) are split into
    `SPLIT` and evaluated again (a one-dimensional branch and bound), at most `MAX_LEVELS`
    times.

    Returns
    -------
    best, u_best, upper : (P,) float
        The largest value found per interval, where, and an upper bound of its maximum.
    """
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    P = len(lo)
    u = lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, MIN_SAMPLES)[None, :]
    own = np.repeat(np.arange(P), MIN_SAMPLES).reshape(P, MIN_SAMPLES)
    f = evaluate(u.ravel(), own.ravel()).reshape(P, MIN_SAMPLES)
    k = np.argmax(f, axis=1)
    best, u_best = f[np.arange(P), k], u[np.arange(P), k]
    ua, ub, fa, fb = u[:, :-1].ravel(), u[:, 1:].ravel(), f[:, :-1].ravel(), f[:, 1:].ravel()
    owner = own[:, :-1].ravel()
    upper = best.copy()
    frac = np.linspace(0.0, 1.0, SPLIT + 1)[1:-1]
    for _ in range(MAX_LEVELS):
        ubd = bound(ua, ub, fa, fb, owner)
        ref = best[owner]
        keep = ubd > ref + BOUND_RTOL * np.maximum(np.abs(ref), 1e-300)
        np.maximum.at(upper, owner[~keep], ubd[~keep])        # pieces settled
        if not np.any(keep):
            break
        ua, ub, fa, fb, owner = ua[keep], ub[keep], fa[keep], fb[keep], owner[keep]
        inner = ua[:, None] + (ub - ua)[:, None] * frac[None, :]   # (Q, SPLIT - 1)
        fi = evaluate(inner.ravel(), np.repeat(owner, SPLIT - 1)).reshape(inner.shape)
        kq = np.argmax(fi, axis=1)
        q = np.arange(len(kq))
        fq, uq = fi[q, kq], inner[q, kq]
        # per interval the first piece with the largest new value, where it beats the best
        order = np.lexsort((q, -fq, owner))
        first = order[np.r_[True, owner[order][1:] != owner[order][:-1]]]
        win = first[fq[first] > best[owner[first]]]
        best[owner[win]], u_best[owner[win]] = fq[win], uq[win]
        pts = np.concatenate([ua[:, None], inner, ub[:, None]], axis=1)
        vals = np.concatenate([fa[:, None], fi, fb[:, None]], axis=1)
        ua, ub = pts[:, :-1].ravel(), pts[:, 1:].ravel()
        fa, fb = vals[:, :-1].ravel(), vals[:, 1:].ravel()
        owner = np.repeat(owner, SPLIT)
    else:
        np.maximum.at(upper, owner, bound(ua, ub, fa, fb, owner))
    return best, u_best, np.maximum(upper, best)


def _gain_rows(t: np.ndarray, u: np.ndarray) -> np.ndarray:
    """g_i(u_i) = t_i0 + 2 Re sum_{k>0} t_ik exp(j pi k u_i) (`gain_in_u`, row by row) for
    t (S, M) complex, u (S,) float; (S,) float."""
    M = t.shape[-1]
    if M == 1:
        return np.real(t[:, 0])
    z = np.exp(1j * np.pi * u)
    acc = 2.0 * t[:, M - 1]
    for k in range(M - 2, 0, -1):                # Horner in z = exp(j pi u)
        acc = acc * z + 2.0 * t[:, k]
    return np.real(acc * z + t[:, 0])


_LAST: list[tuple[tuple, WorstCase]] = []


def worst_case(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray) -> WorstCase:
    """Worst eavesdropping rate (per stream) and cap margin over every disk, with rigorous
    bounds.

    The last result is kept: the verifier, `nlp_isac.model.secrecy.rates` and `margins` ask for the
    same design in a row.

    Parameters
    ----------
    rho : (N, 2) float
    b : (N, K, M) or (N, M) complex
    A : (N, M, M) complex, or a `CovarianceFactor` (PSD by construction)

    Returns
    -------
    WorstCase
        For r_j = 0 the values at the one distance (bounds equal to them).
    """
    rho = np.ascontiguousarray(rho, dtype=float)
    one = np.ndim(b) == 2
    b = np.ascontiguousarray(beams(b), dtype=complex)
    if isinstance(A, CovarianceFactor):     # read from its factor V (N, M, R)
        A = CovarianceFactor(np.ascontiguousarray(A.V, dtype=complex))
        form = ("factor", A.V.shape, A.V.tobytes())
    else:
        A = np.ascontiguousarray(A, dtype=complex)
        form = (A.tobytes(),)
    key = (sc, rho.shape, b.shape, rho.tobytes(), b.tobytes(), *form)
    if _LAST and _LAST[0][0] == key:
        out_wc = _LAST[0][1]
    else:
        out_wc = _worst_case(sc, rho, b, A)
        for value in vars(out_wc).values():  # shared by the cache: read-only
            value.flags.writeable = False
        _LAST[:] = [(key, out_wc)]
    if one:
        return dataclasses.replace(out_wc, **{k: getattr(out_wc, k)[0] for k in _STREAM_FIELDS})
    return out_wc


#: The per-stream fields of `WorstCase`.
_STREAM_FIELDS = ("rate_e", "rate_bound", "d_rate")


def _stream_sums(sc: Scenario, b: np.ndarray, A: np.ndarray
                 ) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
    """`diagonal_sums` per stream k of its beam b_k b_k^H and of what the eavesdropper hears
    as interference on it (A_s, plus the other streams unless they are cancelled), and of
    the whole covariance: (K of (N, M), K of (N, M), (N, M)) complex."""
    K = b.shape[1]
    t_b = [diagonal_sums(kernels.outer(b[:, k])) for k in range(K)]
    t_A = diagonal_sums(A)
    t_I = []
    for k in range(K):
        others = [t_b[j] for j in range(K) if j != k]
        t_I.append(t_A + sum(others[1:], others[0]) if others and
                   not sc.eavesdropper_cancels_streams else t_A)
    t_E = sum(t_b[1:], t_b[0]) + t_A
    return t_b, t_I, t_E


def _worst_case(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray) -> WorstCase:
    J, N, K = sc.n_eavesdroppers, rho.shape[0], b.shape[1]
    M = b.shape[-1]
    D = sc.altitude_m
    c2 = sc.beta0 / sc.noise_w
    gam = sc.gamma_e_all
    d_min, d_max = distance_interval(sc, rho)
    out = {k: np.empty((K, J, N) if k in _STREAM_FIELDS else (J, N))
           for k in ("rate_e", "rate_bound", "d_rate", "cap_margin", "cap_bound", "d_cap")}
    samples = np.zeros(J, dtype=int)
    t_bs, t_Is, t_E = _stream_sums(sc, b, A)
    k = np.arange(M)
    w = np.where(k == 0, 1.0, 2.0)
    C_E = curvature_bound(t_E)
    G0 = np.sum(w * np.abs(t_E), axis=-1)                # |g_E| <= G0
    G1 = np.pi * np.sum(w * k * np.abs(t_E), axis=-1)    # |g_E'| <= G1
    # g_I >= g_A >= M lambda_min(A_s): the other streams only add PSD terms
    # (0 for a factor: V V^H is PSD by construction)
    floor_A = np.zeros(N) if isinstance(A, CovarianceFactor) else M * np.minimum(
        np.linalg.eigvalsh(0.5 * (A + np.conj(np.swapaxes(A, -1, -2))))[:, 0], 0.0)
    u_lo, u_hi = D / d_max, D / d_min                    # (J, N): the intervals in u
    one = (sc.error_m[:, None] == 0.0) | (u_hi <= u_lo)
    scale = gam * D * D                                  # (J,)

    def excess_functions(jj: np.ndarray, nn: np.ndarray):
        """The cap excess of the intervals (jj[i], nn[i]) and its bound between samples
        (module text), as functions of (u, i)."""

        def excess(u: np.ndarray, i: np.ndarray) -> np.ndarray:
            return _gain_rows(t_E[nn[i]], u) * u * u / scale[jj[i]] - 1.0

        def excess_bound(ua, ub, fa, fb, i) -> np.ndarray:
            h, n = ub - ua, nn[i]
            curv = (C_E[n] * ub * ub + 4.0 * G1[n] * ub + 2.0 * G0[n]) / scale[jj[i]]
            return np.maximum(fa, fb) + h * h / 8.0 * curv

        return excess, excess_bound

    # an exactly known eavesdropper (or a degenerate interval): its one distance
    jj, nn = np.nonzero(one)
    excess, _ = excess_functions(jj, nn)
    u1, i1 = u_lo[jj, nn], np.arange(len(jj))
    e1 = excess(u1, i1)
    out["cap_margin"][jj, nn] = out["cap_bound"][jj, nn] = -e1
    out["d_cap"][jj, nn] = D / u1
    jj2, nn2 = np.nonzero(~one)                          # the intervals searched
    if len(jj2):
        excess, excess_bound = excess_functions(jj2, nn2)
        lo, hi = u_lo[jj2, nn2], u_hi[jj2, nn2]
        e, e_u, e_up = _maximize(excess, excess_bound, lo, hi)
        np.add.at(samples, jj2, 1)
        out["cap_margin"][jj2, nn2], out["cap_bound"][jj2, nn2] = -e, -e_up
        out["d_cap"][jj2, nn2] = D / e_u
    for s in range(K):
        _stream_rates(t_bs[s], t_Is[s], floor_A, (D, c2), (u_lo, u_hi, one),
                      {name: out[name][s] for name in _STREAM_FIELDS})
    return WorstCase(samples=samples, **out)


def _stream_rates(t_b: np.ndarray, t_I: np.ndarray, floor_A: np.ndarray,
                  consts: tuple[float, float], intervals: tuple, out: dict[str, np.ndarray]
                  ) -> None:
    """The worst eavesdropping rate on one stream (beam sums ``t_b``, interference sums
    ``t_I``, (N, M)) over every interval, into ``out`` (rate_e, rate_bound, d_rate (J, N))."""
    D, c2 = consts
    u_lo, u_hi, one = intervals
    C_b, C_A = curvature_bound(t_b), curvature_bound(t_I)

    def functions(nn: np.ndarray):
        def sinr(u: np.ndarray, i: np.ndarray) -> np.ndarray:
            n = nn[i]
            return _gain_rows(t_b[n], u) / (_gain_rows(t_I[n], u) + (D / u) ** 2 / c2)

        def sinr_bound(ua, ub, fa, fb, i) -> np.ndarray:
            n = nn[i]
            h2 = (ub - ua) ** 2 / 8.0
            num_a, num_b = _gain_rows(t_b[n], ua), _gain_rows(t_b[n], ub)
            den_a = _gain_rows(t_I[n], ua) + (D / ua) ** 2 / c2
            den_b = _gain_rows(t_I[n], ub) + (D / ub) ** 2 / c2
            curv_den = C_A[n] + 6.0 * D * D / (c2 * ua ** 4)   # |den''| on the piece
            den = np.minimum(den_a, den_b) - h2 * curv_den
            den = np.maximum(den, (D / ub) ** 2 / c2 + floor_A[n])
            first = np.maximum(np.maximum(num_a, num_b) + h2 * C_b[n], 0.0) / den
            # second order: with lam the larger end value, num - lam den is at most 0 at
            # both ends and its curvature at most C_b + |lam| curv_den, so on the piece
            # num / den <= lam + max(0, its chord bound) / den (the first order bound
            # above leaves a slack of h |sinr'|: its pieces near the maximum never settle)
            lam = np.maximum(fa, fb)
            top = np.maximum(num_a - lam * den_a, num_b - lam * den_b)
            second = lam + np.maximum(top + h2 * (C_b[n] + np.abs(lam) * curv_den), 0.0) / den
            return np.minimum(first, second)

        return sinr, sinr_bound

    jj, nn = np.nonzero(one)
    sinr, _ = functions(nn)
    u1 = u_lo[jj, nn]
    g1 = sinr(u1, np.arange(len(jj)))
    out["d_rate"][jj, nn] = D / u1
    out["rate_e"][jj, nn] = out["rate_bound"][jj, nn] = np.log2(1.0 + np.maximum(g1, 0.0))
    jj, nn = np.nonzero(~one)
    if len(jj):
        sinr, sinr_bound = functions(nn)
        g, g_u, g_up = _maximize(sinr, sinr_bound, u_lo[jj, nn], u_hi[jj, nn])
        out["rate_e"][jj, nn] = np.log2(1.0 + np.maximum(g, 0.0))
        out["rate_bound"][jj, nn] = np.log2(1.0 + np.maximum(g_up, 0.0))
        out["d_rate"][jj, nn] = D / g_u


def dense_check(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray,
                samples: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """Cap margins and eavesdropping rates at ``samples`` distances per disk (the
    verification study's check), uniformly spaced in distance over [d_min, d_max].

    Parameters
    ----------
    b : (N, K, M) or (N, M) complex

    Returns
    -------
    margin : (J, N) float
        Least scaled cap margin 1 - zeta_e / (Gamma_e d^2) among the samples.
    rate : (K, J, N) float ((J, N) for a (N, M) ``b``)
        Largest eavesdropping rate on each stream among the samples, bps/Hz.
    """
    rho = np.asarray(rho, dtype=float)
    b3 = beams(b)
    J, N, K = sc.n_eavesdroppers, rho.shape[0], b3.shape[1]
    D = sc.altitude_m
    c2 = sc.beta0 / sc.noise_w
    d_min, d_max = distance_interval(sc, rho)
    A = A if isinstance(A, CovarianceFactor) else np.asarray(A, dtype=complex)
    t_bs, t_Is, t_E = _stream_sums(sc, b3, A)
    if not isinstance(A, CovarianceFactor):   # the dense sum's own rounding, as stored
        t_E = diagonal_sums(sum((kernels.outer(b3[:, k]) for k in range(K)), A))
    margin, rate = np.empty((J, N)), np.empty((K, J, N))
    frac = np.linspace(0.0, 1.0, samples)
    for j in range(J):
        d = d_min[j][:, None] + (d_max[j] - d_min[j])[:, None] * frac[None, :]
        u = D / d
        margin[j] = np.min(1.0 - gain_in_u(t_E, u) / (sc.gamma_e_all[j] * d * d), axis=1)
        for k in range(K):
            rate[k, j] = np.max(np.log2(1.0 + gain_in_u(t_bs[k], u) /
                                        (gain_in_u(t_Is[k], u) + d * d / c2)), axis=1)
    return margin, rate[0] if np.ndim(b) == 2 else rate


def contains_user(sc: Scenario) -> np.ndarray:
    """Which eavesdroppers' disks contain a user's position, (J,) bool (any of the K users).

    An eavesdropper that may stand where a user stands sees that user's channel, so its
    worst-case rate on that user's stream equals the user's and that user's worst-case
    secrecy rate is 0 in every slot (for K = 1: the objective is 0).
    """
    gap = np.linalg.norm(sc.eavesdroppers[None] - sc.users[:, None], axis=-1)   # (K, J)
    return np.any(gap <= sc.error_m[None], axis=0)


#: Relative slack below which a target floor in a disk's band counts as a knife edge.
KNIFE_EDGE_RTOL = 1e-3


def knife_edge(sc: Scenario, points: np.ndarray) -> np.ndarray:
    """Positions where some target's floor and some disk's cap leave (almost) no room, (K,).

    Where a target's distance d_t lies in eavesdropper j's interval [d_min, d_max], the
    disk has a point at the target's distance, hence with the target's steering vector and
    beampattern gain: the floor Gamma_t d_t^2 <= zeta_t <= Gamma_e d_t^2 (13c, 13d) leaves a
    ratio of at most Gamma_e / Gamma_t. Below 1 + `KNIFE_EDGE_RTOL` (the paper's thresholds
    are equal) only designs on the edge of both constraints remain there, so trajectory
    starts avoid these positions (a flight can hop over such a band when it is narrower than
    a slot's step).

    Parameters
    ----------
    points : (K, 2) float
        UAV horizontal positions, metres.
    """
    inside, tight, disk = _band_terms(sc, points)
    return np.any(inside & tight[:, :, None] & disk, axis=(0, 1))


def knife_edge_pairs(sc: Scenario, points: np.ndarray) -> np.ndarray:
    """`knife_edge` per (target k, eavesdropper j) pair: (T, J, K) bool."""
    inside, tight, disk = _band_terms(sc, points)
    return inside & tight[:, :, None] & disk


def _band_terms(sc: Scenario, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(inside (T, J, K): target k's distance in disk j's interval, tight (T, J): Gamma_e,j
    <= Gamma_t,k (1 + `KNIFE_EDGE_RTOL`), disk (1, J, 1): radius > 0) of `knife_edge`."""
    points = np.asarray(points, dtype=float)
    d_min, d_max = distance_interval(sc, points)                       # (J, K)
    D2 = sc.altitude_m ** 2
    d_t = np.sqrt(np.sum((points[None] - sc.targets[:, None]) ** 2, axis=-1) + D2)  # (T, K)
    tight = sc.gamma_e_all[None, :] <= sc.gamma_t_all[:, None] * (1.0 + KNIFE_EDGE_RTOL)
    inside = (d_t[:, None] >= d_min[None]) & (d_t[:, None] <= d_max[None])  # (T, J, K)
    return inside, tight, (sc.error_m > 0.0)[None, :, None]
