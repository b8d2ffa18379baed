"""The outcome of the joint NLP: one solve's `JointNlpResult`, its statistics, and the running
totals over the re-solves of one call (`merged`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from nlp_isac.backends.ipopt import Blocks
from nlp_isac.core.result import Status

__all__ = ["JointNlpResult", "merged"]


@dataclasses.dataclass
class JointNlpResult:
    """Outcome of one joint NLP solve.

    Attributes
    ----------
    trajectory_m : (N, 2) float
    b : (N, M) complex
        (N, K, M) for K >= 2 users.
    A_s : (N, M, M) complex
        The best verified point among the start and IPOPT's point (the start if neither is
        verified and IPOPT's point is not finite; otherwise IPOPT's point).
    objective : float
        Verifier's average secrecy rate at the returned point, bps/Hz.
    verified : bool
        Whether the returned point passes `nlp_isac.model.verify.verify`.
    from_ipopt : bool
        Whether the returned point is IPOPT's (else the start).
    status : Status
        IPOPT's ``return_status`` mapped by `nlp_isac.backends.ipopt.map_status`.
    return_status : str
    iterations : int
        IPOPT iterations.
    time_s : float
        Wall time of this call (packing, IPOPT, verification), seconds.
    ipopt_time_s : float
        Wall time of the IPOPT call alone, seconds.
    build_time_s : float
        Time that building the solver took (0 when it was already cached).
    start_objective : float
        Verifier's objective of the start (NaN if it does not verify).
    start_verified : bool
    ipopt_objective : float
        Verifier's objective of IPOPT's point (NaN if it does not verify).
    ipopt_verified : bool
    nlp_objective : float
        IPOPT's final objective, negated: (1/N) sum (R_u - R_e) without [.]^+.
    lam_g : (n_g,) float
        IPOPT's constraint multipliers at its point (CasADi sign convention).
    constraint_rows : Blocks
        The rows of g per family (`nlp_isac.methods.joint.layout.constraint_rows`).
    message : str
    parameterization : str
        ``"subspace"`` or ``"full"``: the decision space used.
    basis_rank : (N,) int
        Subspace dimension per slot in the last solve (3 unless steering vectors nearly
        coincided at its start; up to min(6, M) with the tangent basis; M with the full
        parameterization).
    solves : int
        IPOPT solves (more than 1 when a reduced basis was updated, ``basis_updates``, or
        disk samples were exchanged).
    exchanges : int
        Disk-sample exchanges (re-solves with the worst distances found).
    samples : (J, N, S) float or None
        The disk samples of the last solve (None without error disks).
    ipopt_point : (rho, b, A_s) or None
        IPOPT's (finite) point of the last solve, verified or not.
    sampled_rate_e : (E, N) float or None
        The NLP's eavesdropper rates at the samples at ``ipopt_point``, bps/Hz.
    """

    trajectory_m: np.ndarray
    b: np.ndarray
    A_s: np.ndarray
    objective: float
    verified: bool
    from_ipopt: bool
    status: Status
    return_status: str
    iterations: int
    time_s: float
    ipopt_time_s: float
    build_time_s: float
    start_objective: float
    start_verified: bool
    ipopt_objective: float
    ipopt_verified: bool
    nlp_objective: float
    lam_g: np.ndarray
    constraint_rows: Blocks
    message: str = ""
    parameterization: str = "full"
    basis_rank: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, dtype=int))
    solves: int = 1
    exchanges: int = 0
    samples: np.ndarray | None = None
    ipopt_point: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    sampled_rate_e: np.ndarray | None = None
    fixed_directions: int = 0

    def stats(self) -> dict[str, Any]:
        """JSON-friendly summary for `nlp_isac.core.result.Result.stats`."""
        return {
            "return_status": self.return_status,
            "ipopt_iterations": self.iterations,
            "ipopt_time_s": self.ipopt_time_s,
            "nlp_time_s": self.time_s,
            "build_time_s": self.build_time_s,
            "start_objective": self.start_objective,
            "start_verified": self.start_verified,
            "ipopt_objective": self.ipopt_objective,
            "ipopt_verified": self.ipopt_verified,
            "nlp_objective": self.nlp_objective,
            "from_ipopt": self.from_ipopt,
            "parameterization": self.parameterization,
            "basis_rank_min": int(self.basis_rank.min()) if self.basis_rank.size else 0,
            "nlp_solves": self.solves,
            "disk_exchanges": self.exchanges,
            "lam_g": [float(v) for v in self.lam_g],
            "lam_g_rows": {k: [v.start, v.stop] for k, v in self.constraint_rows.items()},
        }


def merged(total: JointNlpResult, nxt: JointNlpResult, note: str) -> JointNlpResult:
    """Running totals (iterations, times, solves, messages) after one more solve."""
    return dataclasses.replace(
        total, iterations=total.iterations + nxt.iterations,
        ipopt_time_s=total.ipopt_time_s + nxt.ipopt_time_s,
        build_time_s=total.build_time_s + nxt.build_time_s, solves=total.solves + nxt.solves,
        message=f"{total.message}; {note}")
