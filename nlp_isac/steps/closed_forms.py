"""Closed-form beams and bounds at given UAV positions, without a solver.

For a trajectory (or any positions) and its `nlp_isac.model.nodes.Nodes`:

* `gain_under_cap_w`, `max_target_gain_w`: the best target gain under the power budget and
  one eavesdropper cap (exact for one target and one known eavesdropper; the least over the
  rows otherwise, an upper bound), the test behind every "the thresholds cannot be met";
* `secrecy_beam`: the rank-one secrecy beam (principal generalized eigenvector), scaled to
  the caps;
* `mrt_beam`, `mrt_design`: the MRT baseline (scheme ``mrt``), with the least sensing
  covariance that restores the target floors where MRT alone misses them;
* `cap_ratio_bound`, `cap_scale`: the share of each cap (13d) a beam uses, rigorous over the
  error disks, and the amplitude that brings it under every cap;
* `span_gains_w`: the secrecy beam's gains and the target-gain bound from the nodes'
  distances alone (the steering vectors' closed-form Gram: no M-vector), for the DP's proxy
  above `nlp_isac.core.constants.LARGE_M` antennas.

Read by the SDR step's infeasibility message (`nlp_isac.steps.sdr`), the MRT step
(`nlp_isac.steps.protocol`), the initial trajectories and input checks
(`nlp_isac.planning.initial`) and the global method. Below all of them, so that the steps and
the planning layer need not import each other both ways.
"""

from __future__ import annotations

import numpy as np
from scipy import optimize

from nlp_isac.core.constants import CLOSED_FORM_DISK_SAMPLES
from nlp_isac.core.scenario import Scenario
from nlp_isac.model import nodes, subspace, uncertainty

__all__ = ["CAP_MARGIN", "SPAN_GRAM_RTOL", "SPAN_RTOL", "cap_ratio_bound", "cap_scale",
           "gain_under_cap_w", "max_target_gain_w", "mrt_beam", "mrt_design", "secrecy_beam",
           "sensing_directions", "span_gains_w"]

#: Relative singular-value floor of the numerical span of the eavesdroppers' steering vectors
#: that the MRT repair keeps its sensing beams out of (the leakage left is bounded rigorously).
SPAN_RTOL = 1e-6
#: Relative margin by which the closed-form designs stay inside the caps (13d), the power
#: (13e) and above the floors (13c), so that the verifier's 1e-6 test holds.
CAP_MARGIN = 1e-7


# --------------------------------------------------------------------------- closed forms
def gain_under_cap_w(sc: Scenario, phi_t: np.ndarray, phi_e: np.ndarray, cap: np.ndarray
                     ) -> np.ndarray:
    """``max Phi_t^H E Phi_t`` over ``E >= 0``, ``tr E <= P_max``, ``Phi_e^H E Phi_e <= cap``.

    With two constraints a rank-one E is optimal; writing ``w = x u_e + y u_perp``
    (``u_e = Phi_e / sqrt(M)``) gives the closed form ``(|alpha| x + |beta| y)^2`` with
    ``alpha = u_e^H Phi_t``, ``|beta|^2 = M - |alpha|^2``.

    Parameters
    ----------
    phi_t, phi_e : (..., M) complex
        Broadcasting steering vectors.
    cap : (...) float
        Cap, watts.

    Returns
    -------
    (...) float, watts
    """
    alpha = np.abs(np.sum(phi_e.conj() * phi_t, axis=-1)) / np.sqrt(sc.antennas)
    return _gain_for_alpha(sc, alpha, cap)


def _gain_for_alpha(sc: Scenario, alpha: np.ndarray, cap: np.ndarray) -> np.ndarray:
    """`gain_under_cap_w` from ``alpha = |u_e^H Phi_t|`` (broadcasting with ``cap``)."""
    M, P = sc.antennas, sc.p_max_w
    beta = np.sqrt(np.maximum(M - alpha**2, 0.0))
    x_free = np.sqrt(P) * alpha / np.sqrt(M)
    x_cap = np.sqrt(cap / M)
    x = np.minimum(x_free, x_cap)
    y = np.sqrt(np.maximum(P - x**2, 0.0))
    return np.where(x_free <= x_cap, M * P, (alpha * x + beta * y) ** 2)


def max_target_gain_w(sc: Scenario, geo: nodes.Nodes, *, caps: bool) -> np.ndarray:
    """Upper bound of each target's beampattern gain over the feasible designs, (T, N) watts.

    The least over the eavesdropper rows of `gain_under_cap_w` (each drops every other
    constraint, so each is a relaxation): a slot where it is below a target's floor admits no
    design. For one target and one exactly known eavesdropper it is the exact optimum.
    """
    T, N = geo.floor_w.shape
    if not caps:
        return np.full((T, N), sc.antennas * sc.p_max_w)
    g = gain_under_cap_w(sc, geo.phi_t[:, None], geo.phi_e[None], geo.cap_w[None])
    return np.min(g, axis=1)


def sensing_directions(sc: Scenario, geo: nodes.Nodes) -> np.ndarray:
    """Per target, the beam direction of most target gain per share of the caps,
    ``w_k ~ (sum_r Phi_r Phi_r^H / cap_r + I / P_max)^{-1} Phi_tk`` (rows r of the
    eavesdroppers), unit norm, (T, N, M)."""
    M = sc.antennas
    G = np.einsum("rn,rni,rnj->nij", 1.0 / geo.cap_w, geo.phi_e, geo.phi_e.conj())
    G += np.eye(M)[None] / sc.p_max_w
    w = np.linalg.solve(G[None], geo.phi_t[..., None])[..., 0]
    return w / np.linalg.norm(w, axis=2, keepdims=True)


#: Antennas from which `secrecy_beam` solves its pencil in the span of the channels (below, the
#: M x M form is as cheap and is kept as it was).
SUBSPACE_MIN_M = 32


def _row_weights(rows: nodes.EavesdropperRows) -> np.ndarray:
    """1 / (rows of the same eavesdropper): each eavesdropper weighs 1 in a sum over rows."""
    return 1.0 / np.bincount(rows.owner)[rows.owner]


def secrecy_beam(sc: Scenario, geo: nodes.Nodes, *, caps: bool) -> np.ndarray:
    """A good single beam without sensing covariance, scaled to the caps, (N, M) complex.

    The principal generalized eigenvector of ``(I/P + h_u h_u^H, I/P + sum_r w_r h_r h_r^H)``
    at full power (rows r of the eavesdroppers, each eavesdropper's rows weighing 1 in
    total); for one known eavesdropper it maximizes ``(1 + |h_u^H b|^2) / (1 + |h_e^H b|^2)``.
    It is scaled down, when needed, to meet the caps (13d) at the rows. From
    `SUBSPACE_MIN_M` antennas on, the pencil is solved in the span of the user's and the rows'
    channels (on its complement both forms are I/P: the generalized eigenvalue there is 1, and
    a beam there has no secrecy rate), so the cost does not grow as M^3.
    """
    M, P = sc.antennas, sc.p_max_w
    h_u, h_e = geo.h_u, geo.h_e                      # (N, M), (R, N, M)
    w = _row_weights(geo.rows)
    basis = None
    if M >= SUBSPACE_MIN_M and 1 + len(w) < M:
        # the pencil is I/P on the complement of span{h_u, h_r}: solve it in that span
        basis, _ = np.linalg.qr(np.concatenate([h_u[:, :, None],
                                                np.moveaxis(h_e, 0, 2)], axis=2))  # (N, M, r)
        h_u = np.einsum("nmi,nm->ni", basis.conj(), h_u)
        h_e = np.einsum("nmi,rnm->rni", basis.conj(), h_e)
    v = _pencil_vector(h_u, h_e, w, P)
    if basis is not None:
        v = np.einsum("nmi,ni->nm", basis, v)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    b = np.sqrt(P) * v
    if caps:
        b *= _sampled_cap_scale(geo, b)[:, None]
    return b


def _pencil_vector(h_u: np.ndarray, h_e: np.ndarray, w: np.ndarray, P: float,
                   keep: np.ndarray | None = None) -> np.ndarray:
    """The principal generalized eigenvector ``v = L^{-H} y`` (not normalized), (N, r), of
    ``(I/P + h_u h_u^H, I/P + sum_r w_r h_r h_r^H)`` in coordinates: h_u (N, r), h_e (R, N, r),
    row weights w (R,) (`secrecy_beam`). ``keep`` (N, r) bool: coordinates off the span
    (zero columns of a whitening map, where every h is 0) get 0 instead of 1/P in the first
    form, so the principal vector never lies there (None: every coordinate kept)."""
    eye = np.eye(h_u.shape[1])[None]
    first = eye if keep is None else eye * keep[:, None, :]
    Qu = first / P + np.einsum("ni,nj->nij", h_u, h_u.conj())
    if len(w) == 1:
        Qe = eye / P + np.einsum("ni,nj->nij", h_e[0], h_e[0].conj())
    else:
        Qe = eye / P + np.einsum("r,rni,rnj->nij", w, h_e, h_e.conj())
    L = np.linalg.cholesky(Qe)
    Li = np.linalg.inv(L)
    C = Li @ Qu @ np.conj(np.swapaxes(Li, 1, 2))
    _, V = np.linalg.eigh(C)
    return np.einsum("nji,nj->ni", Li.conj(), V[:, :, -1])  # L^{-H} y


def _sampled_cap_scale(geo: nodes.Nodes, b: np.ndarray) -> np.ndarray:
    """Amplitude factor <= 1 bringing beam b under the caps at the rows, (N,)."""
    return _cap_amplitude(np.abs(np.einsum("rni,ni->rn", geo.phi_e.conj(), b)) ** 2, geo.cap_w)


def _cap_amplitude(gain: np.ndarray, cap_w: np.ndarray) -> np.ndarray:
    """Amplitude factor <= 1 bringing the gains (R, N) W at the rows under their caps
    ``cap_w`` (R, N) W, less `CAP_MARGIN`, (N,)."""
    cap = cap_w * (1.0 - CAP_MARGIN)
    return np.sqrt(np.minimum(1.0, np.min(cap / np.maximum(gain, 1e-300), axis=0)))


#: Relative eigenvalue floor of the span's Gram matrix in `span_gains_w`: the Gram route
#: squares the steering vectors' condition number, so it drops only directions near the
#: round-off of G (about 1e-16 of its largest eigenvalue); at `nlp_isac.core.constants.BASIS_RTOL`
#: (1e-10) the dropped directions of an error disk's nearly parallel rows cost up to 1e-7 bps/Hz
#: of proxy value, here about 1e-11 against the M x M pencil (tests/test_initial.py).
SPAN_GRAM_RTOL = 1e-14


def span_gains_w(sc: Scenario, d_ut: np.ndarray, rows: nodes.EavesdropperRows, *, caps: bool
                 ) -> tuple[np.ndarray, np.ndarray]:
    """`secrecy_beam`'s beampattern gains at every node and `max_target_gain_w`, for one
    user, from the nodes' distances alone: no M-vector, O(V^3) a position whatever M.

    The secrecy beam lies in ``span{Phi_u, Phi_r}`` (the pencil is I/P on its complement).
    In its whitened basis ``Q = [Phi_u Phi_r] T`` (`nlp_isac.model.subspace.coordinate_map`
    of their Gram matrix, ``T^H G_ss T = I`` on the kept directions) every steering vector
    has the coordinates ``Q^H Phi_o = T^H G_so``, G the closed-form Gram of all the nodes
    (`nlp_isac.model.subspace.gram`, a Dirichlet kernel). So the pencil is solved in those
    coordinates and a beam ``b = Q y`` has the gains ``|Phi_o^H b|^2 = |(T^H G_so)^H y|^2``
    and the power ``||y||^2``; the cap bound reads ``|Phi_r^H Phi_t| = |G_rt|``. The same
    quantities as `secrecy_beam` and `max_target_gain_w`, in other floating-point rounding
    (directions of the span below `SPAN_GRAM_RTOL` of its largest are dropped: nodes that
    nearly coincide).

    Parameters
    ----------
    d_ut : (1 + T, N) float
        The user's and the targets' distances, metres (`nlp_isac.model.nodes.node_distances`).
    rows : nodes.EavesdropperRows
        The R eavesdropper rows.

    Returns
    -------
    zeta : (1 + T + R, N) float
        ``|Phi_o^H b|^2`` of the secrecy beam, scaled to the caps when ``caps``, at the user,
        the targets and the rows (the rows of `nlp_isac.model.nodes.Nodes`), watts.
    bound : (T, N) float
        `max_target_gain_w`, watts.
    """
    M, P = sc.antennas, sc.p_max_w
    T = d_ut.shape[0] - 1
    d = np.concatenate([d_ut, rows.d], axis=0)                         # (V, N)
    G = subspace.gram(sc.altitude_m / d.T, M)                           # (N, V, V)
    span = np.r_[0, T + 1:d.shape[0]]
    Tw, rank = subspace.coordinate_map(G[:, span][:, :, span], SPAN_GRAM_RTOL)  # (N, r, r)
    X = np.conj(np.swapaxes(Tw, 1, 2)) @ G[:, span, :]                  # (N, r, V): Q^H Phi
    keep = np.arange(len(span))[None, :] < rank[:, None]                # (N, r)
    g = nodes.channel_gain(sc, d)                                       # (V, N)
    h_u = X[:, :, 0] * g[0][:, None]
    h_e = np.moveaxis(X[:, :, T + 1:], 2, 0) * g[T + 1:, :, None]       # (R, N, r)
    v = _pencil_vector(h_u, h_e, _row_weights(rows), P, keep) * keep
    y = np.sqrt(P) * v / np.linalg.norm(v, axis=1, keepdims=True)
    zeta = np.abs(np.einsum("nro,nr->on", X.conj(), y)) ** 2           # (V, N)
    cap_w = nodes.row_caps_w(sc, rows)
    if caps:
        zeta = zeta * _cap_amplitude(zeta[T + 1:], cap_w)[None] ** 2
        alpha = np.abs(G[:, 1:T + 1, T + 1:]).transpose(1, 2, 0) / np.sqrt(M)   # (T, R, N)
        bound = np.min(_gain_for_alpha(sc, alpha, cap_w[None]), axis=1)
    else:
        bound = np.full((T, d.shape[1]), M * P)
    return zeta, bound


def cap_ratio_bound(sc: Scenario, geo: nodes.Nodes, v: np.ndarray, *, rigorous: bool = True
                    ) -> np.ndarray:
    """Upper bound of ``max_d |Phi(d)^H v|^2 / (Gamma_e d^2)`` over each eavesdropper's
    positions, (J, N): the fraction of every cap (13d) a beam v (N, M) uses.

    Exactly known eavesdroppers: the value at the one distance. Disks: ``rigorous`` gives
    1 - `nlp_isac.model.uncertainty.worst_case`'s rigorous margin bound (valid on the whole
    interval); otherwise the largest value at the rows (for the cheap proxy map).
    """
    gain = np.abs(np.einsum("rni,ni->rn", geo.phi_e.conj(), v)) ** 2
    row_ratio = gain / geo.cap_w
    J = sc.n_eavesdroppers
    out = np.stack([np.max(row_ratio[geo.rows.owner == j], axis=0) for j in range(J)])
    if rigorous and sc.uncertain:
        N, M = v.shape
        wc = uncertainty.worst_case(sc, geo.rho, v, np.zeros((N, M, M), complex))
        disk = sc.error_m > 0.0
        out[disk] = np.maximum(1.0 - wc.cap_bound[disk], out[disk])
    return out


def _nodes(sc: Scenario, where: np.ndarray | nodes.Nodes) -> nodes.Nodes:
    """The nodes at a trajectory (N, 2), disks at `CLOSED_FORM_DISK_SAMPLES`, or ``where``
    itself when it already is a `nodes.Nodes`."""
    if isinstance(where, nodes.Nodes):
        return where
    return nodes.nodes(sc, where, CLOSED_FORM_DISK_SAMPLES)


def cap_scale(sc: Scenario, where: np.ndarray | nodes.Nodes, b: np.ndarray, *,
              rigorous: bool = True) -> np.ndarray:
    """Amplitude factor <= 1 bringing beam b under every cap (13d) over every disk, (N,).

    ``where``: a trajectory (N, 2) or its `nodes.Nodes`.
    """
    geo = _nodes(sc, where)
    if not sc.uncertain:  # the exact caps (the paper's formula)
        return _sampled_cap_scale(geo, b)
    ratio = np.max(cap_ratio_bound(sc, geo, b, rigorous=rigorous), axis=0)
    return np.sqrt(np.minimum(1.0, (1.0 - CAP_MARGIN) / np.maximum(ratio, 1e-300)))


def mrt_beam(sc: Scenario, where: np.ndarray | nodes.Nodes, *,
             rigorous: bool = True) -> np.ndarray:
    """MRT baseline beam ``sqrt(min(P_max, P_c)) g_u / ||g_u||``, (N, M) complex.

    ``P_c`` is the largest power meeting every cap (13d) over every disk (less a 1e-7
    relative margin, so that the verifier's 1e-6 test holds; on a disk, less the rigorous
    bound's slack of `nlp_isac.model.uncertainty.BOUND_RTOL`).
    """
    geo = _nodes(sc, where)
    u = geo.h_u / np.linalg.norm(geo.h_u, axis=1, keepdims=True)
    b = np.sqrt(sc.p_max_w) * u
    return b * cap_scale(sc, geo, b, rigorous=rigorous)[:, None]


def mrt_design(sc: Scenario, where: np.ndarray | nodes.Nodes, *,
               rigorous: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The MRT baseline design at each position: (b (N, M), A_s (N, M, M), feasible (N,)).

    ``A_s = 0`` wherever the MRT beam of `mrt_beam` meets every target floor (13c). Where it
    cannot (in the paper scenario: the fixed end point rho_F), A_s = 0 would make the baseline
    infeasible, so the smallest sensing covariance ``sum_k p_k w_k w_k^H`` that restores (13c)
    is added, with ``w_k`` the part of target k's steering vector orthogonal to the
    eavesdroppers' steering vectors (each disk by the numerical span of its rows; what leaks
    is bounded by `cap_ratio_bound` and kept inside every cap); the MRT power is lowered only
    if the budget (13e) or a cap requires it. One target: closed form; several: a linear
    program in (MRT power, p_k) per slot (most MRT power, then least sensing power).
    ``feasible`` is False where even that fails (e.g. M = 1).

    Parameters
    ----------
    where : (N, 2) trajectory (or positions) or its `nodes.Nodes`
    rigorous : bool
        Bound the caps over whole disks (`cap_ratio_bound`); False: at the rows only (the
        proxy map of the DP start).
    """
    geo = _nodes(sc, where)
    margin = 1.0 + CAP_MARGIN
    b = mrt_beam(sc, geo, rigorous=rigorous)
    N, M = b.shape
    T = geo.floor_w.shape[0]
    A = np.zeros((N, M, M), complex)
    need = geo.floor_w * margin                                        # (T, N)
    a_gain = np.abs(np.einsum("kni,ni->kn", geo.phi_t.conj(), b)) ** 2  # (T, N)
    feasible = np.all(a_gain >= need, axis=0)
    if M < 2 or np.all(feasible):
        return b, A, feasible
    q = np.sum(np.abs(b) ** 2, axis=1)                                  # MRT power (N,)
    u = b / np.sqrt(np.maximum(q, 1e-300))[:, None]
    alpha = cap_ratio_bound(sc, geo, u, rigorous=rigorous)             # (J, N) per watt
    # first keep the sensing beams out of every eavesdropper's span (no leakage at all);
    # where that leaves too little target gain, out of the saturated caps' only
    saturated = alpha * q >= (1.0 - CAP_MARGIN) * (1.0 - 1e-6)
    q_new, p_new, w = q.copy(), np.zeros((T, N)), np.zeros((T, N, M), complex)
    fixable = np.zeros(N, bool)
    # last, the direction of most target gain per share of the caps (leaks a little)
    for avoid in (np.ones_like(saturated), saturated, None):
        todo = np.flatnonzero(~feasible & ~fixable)
        if len(todo) == 0:
            break
        qn, pn, wn, fx = _repair(sc, geo, todo, None if avoid is None else avoid[:, todo],
                                 q[todo], a_gain[:, todo], need[:, todo], alpha[:, todo],
                                 rigorous=rigorous)
        q_new[todo], p_new[:, todo], w[:, todo], fixable[todo] = qn, pn, wn, fx
    scale = np.sqrt(np.where(fixable, q_new / np.maximum(q, 1e-300), 1.0))
    b = b * scale[:, None]
    A = np.where(fixable[:, None, None],
                 np.einsum("kn,kni,knj->nij", np.where(fixable, p_new, 0.0), w, w.conj()), 0.0)
    return b, A, feasible | fixable


def _repair(sc: Scenario, geo: nodes.Nodes, slots: np.ndarray, avoid: np.ndarray | None,
            q: np.ndarray, a_gain: np.ndarray, need: np.ndarray, alpha: np.ndarray, *,
            rigorous: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The sensing repair of `mrt_design` at ``slots`` (S,): sensing directions w_k, the part
    of each target's steering vector orthogonal to the rows of the eavesdroppers ``avoid``
    (J, S) (None: ``w_k ~ (sum_r Phi_r Phi_r^H / cap_r + I / P)^{-1} Phi_tk``, the most target
    gain per share of the caps), and the MRT power q' and sensing powers p_k. Returns
    (q' (S,), p (T, S), w (T, S, M), feasible (S,))."""
    M = sc.antennas
    sub = geo.slots(slots)
    T = sub.floor_w.shape[0]
    w = sub.phi_t.copy()
    if avoid is None:
        w = sensing_directions(sc, sub)
    for i in range(len(slots) if avoid is not None else 0):
        rows = avoid[sub.rows.owner, i]
        if np.any(rows):
            U = _span(sub.phi_e[rows, i, :])
            w[:, i] = sub.phi_t[:, i] - (sub.phi_t[:, i] @ U.conj()) @ U.T
    wn = np.linalg.norm(w, axis=2)
    ok_w = np.all(wn > 1e-9 * np.sqrt(M), axis=0)
    w = w / np.where(wn > 1e-9 * np.sqrt(M), wn, 1.0)[:, :, None]
    a = a_gain / np.maximum(q, 1e-300)                                  # gain per watt (T, S)
    # c[k, l] = gain of sensing direction w_l at target k; lam: its share of every cap
    c = np.abs(np.einsum("kni,lni->kln", sub.phi_t.conj(), w)) ** 2    # (T, T, S)
    lam = np.stack([cap_ratio_bound(sc, sub, w[k], rigorous=rigorous) for k in range(T)],
                   axis=1)                                              # (J, T, S)
    budget = sc.p_max_w * (1.0 - CAP_MARGIN)
    if T == 1:
        q_new, p0, fixable = _repair_one_target(q, a[0], c[0, 0], need[0], alpha, lam[:, 0],
                                                budget)
        p_new = p0[None]
    else:
        q_new, p_new, fixable = q.copy(), np.zeros((T, len(slots))), np.zeros(len(slots), bool)
        for i in range(len(slots)):
            sol = _repair_lp(q[i], a[:, i], c[:, :, i], need[:, i], alpha[:, i],
                             lam[:, :, i], budget)
            if sol is not None:
                q_new[i], p_new[:, i], fixable[i] = sol[0], sol[1], True
    return q_new, p_new, w, fixable & ok_w


def _span(vectors: np.ndarray) -> np.ndarray:
    """Orthonormal basis (M, r) of the numerical span of ``vectors`` (R, M): singular values
    above `SPAN_RTOL` of the largest."""
    U, s, _ = np.linalg.svd(vectors.T, full_matrices=False)
    return U[:, s > SPAN_RTOL * s[0]]


def _repair_one_target(q: np.ndarray, a: np.ndarray, c: np.ndarray, need: np.ndarray,
                       alpha: np.ndarray, lam: np.ndarray, budget: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One target: the largest MRT power q' <= q with sensing power p(q') = (need - q' a) / c
    inside the budget (q' + p <= budget) and the caps (q' alpha_j + p lam_j <= 1 - margin;
    only caps the sensing beam leaks into). Per slot (N,); returns (q', p, feasible)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        p_s = np.maximum(need - q * a, 0.0) / np.maximum(c, 1e-300)
        over = q + p_s > budget
        # the budget: q (1 - a/c) <= budget - need/c  (needs c > a)
        q_max = (budget - need / c) / (1.0 - a / c)
        q_new = np.where(over, np.clip(q_max, 0.0, q), q)
        ok = np.isfinite(q_new) & (~over | ((c > a) & (q_max >= 0.0)))
        # caps the sensing beam leaks into: q (alpha - a lam / c) <= 1 - m - need lam / c
        leaks = lam > 1e-12 * np.maximum(alpha, 1e-300)
        k = alpha - a * lam / c
        rhs = 1.0 - CAP_MARGIN - need * lam / c
        upper = np.where(leaks & (k > 0.0), rhs / k, np.inf)
        q_new = np.minimum(q_new, np.min(upper, axis=0))
        ok &= np.all(~leaks | (k * q_new <= rhs + 1e-12 * np.abs(rhs)), axis=0)
        p_new = np.maximum(need - q_new * a, 0.0) / np.maximum(c, 1e-300)
    ok &= (q_new >= 0.0) & (q_new + p_new <= budget * (1.0 + 1e-12))
    return q_new, p_new, ok


def _repair_lp(q: float, a: np.ndarray, c: np.ndarray, need: np.ndarray, alpha: np.ndarray,
               lam: np.ndarray, budget: float) -> tuple[float, np.ndarray] | None:
    """Several targets at one slot: maximize the MRT power q' <= q, then minimize the sensing
    power sum p_k, s.t. floors ``a_k q' + sum_l c_kl p_l >= need_k``, the budget
    ``q' + sum p <= budget`` and the caps ``alpha_j q' + sum_l lam_jl p_l <= 1 - margin``.
    None when infeasible."""
    T = len(a)
    A_ub = np.vstack([-np.column_stack([a, c]),
                      np.concatenate([[1.0], np.ones(T)])[None, :],
                      np.column_stack([alpha, lam])])
    b_ub = np.concatenate([-need, [budget], np.full(len(alpha), 1.0 - CAP_MARGIN)])
    bounds = [(0.0, q)] + [(0.0, None)] * T
    first = optimize.linprog(np.concatenate([[-1.0], np.zeros(T)]), A_ub=A_ub, b_ub=b_ub,
                             bounds=bounds, method="highs")
    if first.status != 0:
        return None
    q_best = float(first.x[0])
    bounds[0] = (q_best * (1.0 - 1e-9), q)
    second = optimize.linprog(np.concatenate([[0.0], np.ones(T)]), A_ub=A_ub, b_ub=b_ub,
                              bounds=bounds, method="highs")
    x = second.x if second.status == 0 else first.x
    return float(x[0]), np.maximum(x[1:], 0.0)
