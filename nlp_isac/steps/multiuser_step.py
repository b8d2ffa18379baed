"""K-user beamforming steps over a whole trajectory: the per-slot algorithms of
`nlp_isac.steps.multiuser_sdr` and `nlp_isac.steps.multiuser_closed` run slot by slot.

* `users_sdr` (the ``"optimized"`` beam for K > 1): `multiuser_sdr.sdr_design` at every slot,
  warm-started from the slot's previous design; a slot keeps its previous design when that is
  feasible at the trajectory and worth more (so, the sum objective separating over the
  slots, a warm-started step never returns less than its start). It counts the slots whose
  SDR solution was already rank one (`UsersBeamformingResult`). Each slot is solved over the
  span of its channels and steering vectors (`subspace_sdr_design`): r <= K + T + 2R, not M,
  in a frame where ULA vectors are real (`real_frame`: real r x r covariances);
  a slot whose inputs and start were solved before in the process is not solved again
  (`_remembered`: the straight flight's slots after proposed's straight candidate).
* `closed_design` (``"mrt"`` for K > 1, ``"zf"`` for every K): per-user MRT with the power
  split equally, or zero forcing with A_s from the SDP of `multiuser_closed.zf_design`.
  `ZeroForcing` is the beamforming step of scheme ``zf``: its beam follows the trajectory,
  as MRT's does.

Error disks with K > 1: the SDR step imposes its per-slot caps and eavesdropper rates at
`DISK_ROWS` distances per disk, then scales each slot into the caps over the whole disk by
the rigorous bound (`into_disk_caps`). Refused before any solve (`ScenarioError`): the
``"min"`` objective with K > 1 for the SDR step (min_k (1/N) sum_n R_k[n] does not separate
over the slots, and this step solves slot by slot), and error disks with K > 1 for the
closed-form beams (their caps are checked at the eavesdropper rows only).

Inputs: a `Scenario`, a trajectory rho (N, 2) m; outputs: b (N, K, M) sqrt(W), A_s
(N, M, M) W in a `nlp_isac.steps.sdr.BeamformingResult`.
"""

from __future__ import annotations

import collections
import copy
import dataclasses
import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.features import DISKS_WITH_USERS_FIX, FEATURES
from nlp_isac.core.options import BeamformingOptions
from nlp_isac.core.result import Status, beams
from nlp_isac.core.scenario import Scenario, check_user_count
from nlp_isac.core.schemes import SchemeSpec
from nlp_isac.model import nodes, secrecy, uncertainty
from nlp_isac.model.verify import verify
from nlp_isac.steps import multiuser_beams, multiuser_closed, multiuser_sdr
from nlp_isac.steps.multiuser import (
    MultiuserDesign,
    MultiuserOptions,
    SlotInputs,
    design,
    slot_inputs,
)
from nlp_isac.steps.sdr import BeamformingResult, slot_feasible
from nlp_isac.steps.trajectory_sca import fixed_beam_acceptor

__all__ = ["UsersBeamformingResult", "ZeroForcing", "check_users_model", "closed_design",
           "multiuser_options", "users_sdr"]

Accept = Callable[[np.ndarray], tuple[float, bool]]


@dataclass
class UsersBeamformingResult(BeamformingResult):
    """A K-user step's `BeamformingResult` with its rank-one count: ``rank_one_slots`` of the
    ``sdr_slots`` SDR solutions had every B_k rank one (`MultiuserOptions.rank_tol`)."""

    rank_one_slots: int = 0
    sdr_slots: int = 0


def multiuser_options(options: BeamformingOptions) -> MultiuserOptions:
    """The per-slot options from the step's: its solver, SCA iterations and tolerance."""
    return MultiuserOptions(solver=str(options.solver).lower(),
                            max_iterations=int(options.max_iterations),
                            tolerance=float(options.tolerance))


def check_users_model(sc: Scenario, *, optimized: bool) -> None:
    """Refuse what the K-user steps do not solve (module docstring), naming the field."""
    if sc.n_users < 2:
        return
    if sc.uncertain and not optimized:
        raise ScenarioError("eavesdropper_error_m", "error disks with several users are not "
                            "supported by the K-user closed-form beams (their caps are "
                            "checked at the eavesdropper rows only)",
                            DISKS_WITH_USERS_FIX)
    if optimized and sc.objective == "min":
        raise ScenarioError("objective", "\"min\" (max-min fairness over the users' average "
                            "rates) does not separate over the slots, and the K-user SDR "
                            "step of method ao solves slot by slot",
                            "use objective = \"sum\", or the scheme mrt or zf (closed-form "
                            "beams, the trajectory step takes the min objective)")


def _inputs(sc: Scenario, geo: nodes.Nodes, n: int, caps: bool) -> SlotInputs:
    return slot_inputs(geo, n, sc.p_max_w, caps=caps,
                       cancels_streams=sc.eavesdropper_cancels_streams,
                       objective=sc.objective)


#: Rows per error disk of the per-slot problems (uniform in u = D / d, both ends of
#: the disk's distance interval included): their caps and eavesdropper rates are imposed at
#: these distances, then each slot is scaled into the caps over the whole disk
#: (`into_disk_caps`).
DISK_ROWS = 9


def into_disk_caps(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(b, A_s) with each slot scaled into every cap over every disk: by 1 / (1 - m) where
    the rigorous lower bound m of the slot's least scaled cap margin
    (`nlp_isac.model.uncertainty.worst_case`) is negative (a beampattern is linear in the
    covariance, so the cap margin becomes >= 0); unchanged elsewhere. b (N, K, M)."""
    low = np.min(np.asarray(uncertainty.worst_case(sc, rho, b, A).cap_bound), axis=0)   # (N,)
    s = np.where(low < 0.0, 1.0 / (1.0 - np.minimum(low, 0.0)), 1.0)
    return b * np.sqrt(s)[:, None, None], A * s[:, None, None]


def users_sdr(sc: Scenario, rho: np.ndarray, *, spec: SchemeSpec,
              init: tuple[np.ndarray, np.ndarray] | None,
              options: BeamformingOptions) -> UsersBeamformingResult:
    """The K-user SDR + SCA step at trajectory ``rho`` (module docstring); ``init`` (b
    (N, K, M), A_s (N, M, M)) warm-starts every slot."""
    check_users_model(sc, optimized=True)
    t0 = time.perf_counter()
    caps = spec.sensing_security
    rho = np.asarray(rho, dtype=float)
    geo = nodes.nodes(sc, rho, DISK_ROWS if sc.uncertain else 0)
    N, K, M = sc.slots, sc.n_users, sc.antennas
    opts = multiuser_options(options)
    b, A = np.zeros((N, K, M), complex), np.zeros((N, M, M), complex)
    keep = np.zeros(N, bool)
    if init is not None:
        b0, A0 = beams(np.asarray(init[0], complex), K), np.asarray(init[1], complex)
        keep = slot_feasible(sc, rho, b0, A0, caps=caps)
    rank_one = iterations = 0
    ok = np.ones(N, bool)
    for n in range(N):
        inp = _inputs(sc, geo, n, caps)
        start = (np.einsum("ki,kj->kij", b0[n], b0[n].conj()), A0[n]) if keep[n] else None
        d = _remembered(inp, opts, start)
        ratios = d.stats.get("rank_ratios")  # absent when no SDR subproblem was solved
        rank_one += ratios is not None and bool(np.all(ratios <= opts.rank_tol))
        iterations += int(d.stats.get("sdr_iterations", 0)) + int(
            d.stats.get("refine_iterations", 0))
        if keep[n]:
            old = design(inp, b0[n], A0[n])
            if not d.feasible or old.value >= d.value:
                d = old
        b[n], A[n], ok[n] = d.b, d.A_s, d.feasible
    if caps and sc.uncertain:
        b, A = into_disk_caps(sc, rho, b, A)
    return _result(sc, rho, b, A, caps, ok, iterations, t0, rank_one, N)


#: How many K-user slot designs `_remembered` keeps (least recently used out) ...
SLOT_MEMORY = 512
#: ... and how many bytes of design arrays at most (an A_s is M x M: at M = 1024 one slot's
#: design is 16 MB, and 512 of them would be 8 GB).
SLOT_MEMORY_BYTES = 64 * 2**20
_SLOTS: collections.OrderedDict[bytes, MultiuserDesign] = collections.OrderedDict()


def _design_bytes(d: MultiuserDesign) -> int:
    """The bytes of a design's arrays (b, A_s, secrecy)."""
    return int(d.b.nbytes + d.A_s.nbytes + np.asarray(d.secrecy).nbytes)


def _slot_key(inp: SlotInputs, opts: MultiuserOptions,
              start: tuple[np.ndarray, np.ndarray] | None) -> bytes:
    """A digest of everything `subspace_sdr_design` reads: the slot's arrays and flags, the
    options and the start."""
    h = hashlib.blake2b(digest_size=20)
    for field in dataclasses.fields(inp):
        value = getattr(inp, field.name)
        h.update(np.ascontiguousarray(value).tobytes() if isinstance(value, np.ndarray)
                 else repr(value).encode())
    h.update(repr(opts).encode())
    for part in start or ():
        h.update(np.ascontiguousarray(part).tobytes())
    h.update(b"start" if start is not None else b"cold")
    return h.digest()


def _remembered(inp: SlotInputs, opts: MultiuserOptions,
                start: tuple[np.ndarray, np.ndarray] | None) -> MultiuserDesign:
    """`subspace_sdr_design`, solved once per distinct input in a process: a deterministic
    function of its inputs (every conic solve starts cold), so a slot met again (the straight
    flight's slots after proposed's straight candidate, a fixed end point whose design is
    already its fixed point) gets a copy of the same design, iteration counts included."""
    key = _slot_key(inp, opts, start)
    found = _SLOTS.get(key)
    if found is None:
        found = subspace_sdr_design(inp, opts, start)
        _SLOTS[key] = found
        held = sum(_design_bytes(d) for d in _SLOTS.values())
        while _SLOTS and (len(_SLOTS) > SLOT_MEMORY or held > SLOT_MEMORY_BYTES):
            held -= _design_bytes(_SLOTS.popitem(last=False)[1])
    else:
        _SLOTS.move_to_end(key)
    return copy.deepcopy(found)


#: Relative singular-value floor of the span of a slot's channels and steering vectors
#: (`subspace_sdr_design`); what is dropped below it is re-checked in the full space.
SUBSPACE_RTOL = 1e-12
#: How far, relative to its norm, a vector may be from conjugate-symmetric up to a phase
#: (``J conj(v) = s v``, `real_frame`): the round-off of a ULA steering vector is ~1e-15.
CENTRO_RTOL = 1e-12


def centro_unitary(M: int) -> np.ndarray:
    """The unitary U (M x M) whose columns are conjugate-symmetric (``J conj(u) = u``, J the
    exchange matrix) and span them over the reals: ``(e_i + e_{M-1-i}) / sqrt 2``, the middle
    ``e_{(M-1)/2}`` when M is odd, ``j (e_i - e_{M-1-i}) / sqrt 2``; so ``U^H v`` is real for
    every conjugate-symmetric v."""
    k = M // 2
    U = np.zeros((M, M), complex)
    i = np.arange(k)
    U[i, i] = U[M - 1 - i, i] = 1.0 / np.sqrt(2.0)
    if M % 2:
        U[k, k] = 1.0
    U[i, M - k + i], U[M - 1 - i, M - k + i] = 1j / np.sqrt(2.0), -1j / np.sqrt(2.0)
    return U


def real_frame(rows: np.ndarray, rtol: float = SUBSPACE_RTOL
               ) -> tuple[np.ndarray, np.ndarray] | None:
    """An orthonormal Q (M x r) of the span of ``rows`` (I, M) in which every row is real up
    to a phase: (Q, Y) with Y (I, r) real, ``Y_i = s_i^{1/2} Q^H v_i``, |s_i| = 1; or None when
    some row is not conjugate-symmetric up to a phase (`CENTRO_RTOL`).

    A ULA steering vector ``exp(j pi m u)``, m = 0..M-1, is ``exp(j pi (M-1) u / 2)`` times a
    conjugate-symmetric vector, and the channels are real multiples of steering vectors; as
    every quantity of a slot is a quadratic form ``v^H X v`` (or ``|v^H b|^2``), a phase per
    row changes none of them, and the slot's problem in these coordinates has real vectors
    (`nlp_isac.steps.multiuser_sdr.real_slot`)."""
    M = rows.shape[1]
    norm2 = np.sum(np.abs(rows) ** 2, axis=1)
    flipped = rows[:, ::-1].conj()                                      # J conj(v)
    s = np.sum(rows.conj() * flipped, axis=1) / np.maximum(norm2, 1e-300)
    s = np.where(norm2 > 0.0, s, 1.0)
    if np.any(np.linalg.norm(flipped - s[:, None] * rows, axis=1)
              > CENTRO_RTOL * np.sqrt(norm2)):
        return None
    U = centro_unitary(M)
    Z = (np.sqrt(s)[:, None] * rows) @ U.conj()                         # rows of (U^H v')^T
    if np.any(np.abs(Z.imag) > CENTRO_RTOL * np.sqrt(norm2)[:, None]):
        return None
    W, sv, _ = np.linalg.svd(Z.real.T, full_matrices=False)
    r = int(np.sum(sv > rtol * sv[0])) if sv.size and sv[0] > 0.0 else 0
    Qr = W[:, :max(r, 1)]
    return U @ Qr, Z.real @ Qr


def subspace_sdr_design(inp: SlotInputs, opts: MultiuserOptions,
                        start: tuple[np.ndarray, np.ndarray] | None) -> MultiuserDesign:
    """`multiuser_sdr.sdr_design` over the span Q (M x r) of the slot's user channels,
    eavesdropper rows and target and eavesdropper steering vectors, mapped back and
    evaluated at ``inp`` itself.

    Every quantity of the slot is a functional v^H X v (or |v^H b|^2) with v in that span, so
    X -> Q^H X Q keeps them all and does not raise the power (tr Q^H X Q <= tr X): the
    relaxation's optimum, every candidate and the beams' SCA live in the span, and the
    problem has r <= K + T + 2R instead of M dimensions (the same design, faster for large
    M). When the vectors are conjugate-symmetric up to a phase (ULA steering vectors and
    their channels, `real_frame`), Q is chosen so that they are real in it, up to a phase
    each (which no quantity sees): the relaxation is then solved over real symmetric r x r
    covariances (`nlp_isac.steps.multiuser_sdr.CovarianceProblem`), not 2r x 2r embeddings.
    ``start`` (B (K, M, M), A_s) enters projected (its real part in a real frame: the same
    functionals and trace, PSD). The SCA on the beams runs only when some B_k is not rank
    one (`_refined`)."""
    M = inp.shape[1]
    rows = np.vstack([inp.h_u, inp.h_e, inp.phi_t, inp.phi_e])
    frame = real_frame(rows)
    if frame is not None:
        Q, Y = frame
        ends = np.cumsum([len(inp.h_u), len(inp.h_e), len(inp.phi_t)])
        h_u, h_e, phi_t, phi_e = np.split(Y, ends)
        small = dataclasses.replace(inp, h_u=h_u, h_e=h_e, phi_t=phi_t, phi_e=phi_e)
        r = Q.shape[1]
    else:
        U, sv, _ = np.linalg.svd(rows.T, full_matrices=False)
        r = int(np.sum(sv > SUBSPACE_RTOL * sv[0]))
        if r >= M:
            return _refined(inp, opts, start)
        Q = U[:, :r]                                      # (M, r) orthonormal columns
        c = Q.conj()
        small = dataclasses.replace(inp, h_u=inp.h_u @ c, h_e=inp.h_e @ c,
                                    phi_t=inp.phi_t @ c, phi_e=inp.phi_e @ c)
    if start is not None:
        c = Q.conj()
        start = (np.einsum("mi,kmn,nj->kij", c, start[0], Q), c.T @ start[1] @ Q)
        if frame is not None:
            start = (start[0].real.astype(complex), start[1].real.astype(complex))
    d = _refined(small, opts, start)
    b, A = d.b @ Q.T, Q @ d.A_s @ Q.conj().T
    out = design(inp, b, 0.5 * (A + A.conj().T), d.rank_one, **d.stats, subspace_dim=r)
    out.feasible = out.feasible and d.feasible
    return out


def _refined(inp: SlotInputs, opts: MultiuserOptions,
             start: tuple[np.ndarray, np.ndarray] | None) -> MultiuserDesign:
    """`multiuser_sdr.sdr_design`, its SCA on the beams skipped when every B_k was rank one:
    the recovered beams are then the relaxation's SCA point itself (a stationary point of
    the beams' problem too), and the refinement, the step's costliest part at K = 4 (10 s of
    12 at a slot), measured no gain there beyond the SCA's tolerance."""
    d = multiuser_sdr.sdr_design(inp, dataclasses.replace(opts, refine=False), start)
    if not (opts.refine and d.feasible and not d.rank_one):
        return d
    refined = multiuser_beams.refine_beams(inp, d.b, d.A_s, opts)
    stats = {**d.stats, **refined.stats}
    if refined.feasible and refined.value > d.value:
        d = refined
    d.rank_one, d.stats = False, stats
    return d


def _result(sc: Scenario, rho: np.ndarray, b: np.ndarray, A: np.ndarray, caps: bool,
            ok: np.ndarray, iterations: int, t0: float, rank_one: int = 0, sdr_slots: int = 0
            ) -> UsersBeamformingResult:
    """The step's result, verified over the whole trajectory."""
    f = secrecy.average_secrecy_rate(sc, rho, b, A)
    feasible = bool(np.all(ok)) and bool(np.all(slot_feasible(sc, rho, b, A, caps=caps)))
    bad = np.flatnonzero(~ok) + 1
    message = "" if feasible else (f"no feasible K-user design at slots {bad.tolist()[:8]}"
                                   if len(bad) else "the design failed the re-check")
    return UsersBeamformingResult(b, A, f, feasible,
                                  Status.CONVERGED if feasible else Status.FAILED,
                                  iterations, [f], time.perf_counter() - t0, 0.0, message,
                                  rank_one_slots=rank_one, sdr_slots=sdr_slots)


def closed_design(sc: Scenario, where: np.ndarray | nodes.Nodes, beam: str, *,
                  caps: bool = True, solver: str = "clarabel"
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The per-slot closed-form K-user design at each position: ``beam`` ``"mrt"`` (per-user
    MRT, equal split) or ``"zf"`` (zero forcing): (b (N, K, M), A_s (N, M, M), feasible (N,)).

    A slot where zero forcing has no direction for some user (its channel in the span of the
    others': the steering depends on the distance only, so two users equidistant from the
    UAV) is infeasible there (zero beams), not an error: the trajectory can move off it.
    """
    geo = where if isinstance(where, nodes.Nodes) else nodes.nodes(sc, where)
    N, K, M = geo.rho.shape[0], sc.n_users, sc.antennas
    b, A = np.zeros((N, K, M), complex), np.zeros((N, M, M), complex)
    ok = np.zeros(N, bool)
    for n in range(N):
        inp = _inputs(sc, geo, n, caps)
        try:
            d: MultiuserDesign = (multiuser_closed.mrt_design(inp) if beam == "mrt"
                                  else multiuser_closed.zf_design(inp, solver))
        except ValueError:  # zero forcing: a user channel in the others' span (K <= M)
            continue
        b[n], A[n], ok[n] = d.b, d.A_s, d.feasible
    return b, A, ok


class ZeroForcing:
    """The beamforming step of scheme ``zf`` (`closed_design` with ``"zf"``): zero-forcing
    user beams, water-filled powers, A_s from an SDP with the beams fixed. For K = 1 the ZF
    direction is the user's channel (MRT's) with all the power it can take, and A_s the
    sensing covariance leaking least into the user that meets the floors. Like MRT its beam
    follows the trajectory; it ignores ``init`` and the SCA options."""

    name = "zf"
    features: ClassVar[frozenset[str]] = frozenset(FEATURES) - {"uncertainty",
                                                                 "disks_with_users"}
    follows_trajectory = True

    def design(self, sc: Scenario, rho: np.ndarray, caps: bool = True
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The zero-forcing (b (N, K, M), A_s, feasible (N,)) at trajectory ``rho``."""
        check_user_count(sc, sc.antennas, f"scheme zf (zero forcing, M = {sc.antennas} "
                         "antennas)")
        check_users_model(sc, optimized=False)
        return closed_design(sc, rho, "zf", caps=caps)

    def solve(self, sc: Scenario, rho: np.ndarray, *, spec: SchemeSpec,
              init: tuple[np.ndarray, np.ndarray] | None,
              options: BeamformingOptions) -> BeamformingResult:
        t0 = time.perf_counter()
        b, A, ok = self.design(sc, rho, spec.sensing_security)
        f = secrecy.average_secrecy_rate(sc, rho, b, A)
        good = bool(np.all(ok)) and verify(sc, rho, b, A, caps=spec.sensing_security).ok
        return BeamformingResult(b, A, f, good, Status.CONVERGED if good else Status.FAILED,
                                 0, [f], time.perf_counter() - t0, 0.0,
                                 "" if good else "zero-forcing design infeasible")

    def acceptor(self, sc: Scenario, *, spec: SchemeSpec, tol: float) -> Accept | None:
        def accept(rho: np.ndarray) -> tuple[float, bool]:
            b, A, ok = self.design(sc, rho, spec.sensing_security)
            f, good = fixed_beam_acceptor(sc, b, A, caps=spec.sensing_security, tol=tol)(rho)
            return f, good and bool(np.all(ok))

        return accept

    def solver_name(self, options: BeamformingOptions) -> str:
        return f"zero-forcing/cvxpy-{str(options.solver).lower()}"
