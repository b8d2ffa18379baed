"""K-user beamforming at one slot: the inputs, the numpy evaluation and the design type.

`SlotInputs` holds one slot's geometry, noise-normalized like `nlp_isac.model.nodes`: K user
channels, R eavesdropper rows (channels, steering vectors, caps, the eavesdropper owning each
row), T targets (steering vectors, floors), P_max and the model flags. `slot_values` maps a
design (b (K, M), A_s (M, M)) to its rates and margins through
`nlp_isac.model.secrecy.slot_algebra` (one stream per user, the other streams and A_s noise):

* SINR_k = |h_k^H b_k|^2 / (sum_{j!=k} |h_k^H b_j|^2 + h_k^H A_s h_k + 1);
* SINR_{r,k} the same at eavesdropper row r, without the sum over j when the eavesdropper
  cancels the other streams (``cancels_streams``);
* R_k = [log2(1 + SINR_k) - max_r log2(1 + SINR_{r,k})]^+; the objective is sum_k R_k
  (``"sum"``) or min_k R_k (``"min"``);
* the floors, caps and power apply to the whole covariance sum_k b_k b_k^H + A_s.

The algorithms are in `nlp_isac.steps.multiuser_sdr` (SDR + SCA, rank-one recovery, the SCA on
the beams) and `nlp_isac.steps.multiuser_closed` (per-user MRT, zero forcing).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nlp_isac.model.nodes import Nodes
from nlp_isac.model.secrecy import SlotGains, SlotValues, slot_algebra

__all__ = ["OBJECTIVES", "MultiuserDesign", "MultiuserOptions", "SlotInputs", "design",
           "evaluated", "feasible", "objective_value", "scale_design", "slot_inputs", "slot_values",
           "user_secrecy"]

#: The objectives over the users' secrecy rates.
OBJECTIVES = ("sum", "min")
#: Designs are scaled to this fraction of the power and the caps (the verifier's 1e-6).
SCALE_MARGIN = 1e-9


@dataclass(frozen=True)
class SlotInputs:
    """One slot's K-user problem (channels noise-normalized, gains in watts).

    Attributes
    ----------
    h_u : (K, M) complex
        User channels g_k / sigma.
    h_e : (R, M) complex
        Eavesdropper rows' channels; ``owner`` (R,) int the eavesdropper of each row.
    phi_t : (T, M) complex, floor_w : (T,) float
        Target steering vectors and floors Gamma_t d_t^2 (13c), W.
    phi_e : (R, M) complex, cap_w : (R,) float
        Eavesdropper rows' steering vectors and caps Gamma_e d^2 (13d), W.
    p_max_w : float
        Power budget (13e), W.
    caps : bool
        Impose the caps (sensing security).
    cancels_streams : bool
        The eavesdropper removes the other users' streams.
    objective : str
        ``"sum"`` or ``"min"`` of the users' secrecy rates.
    """

    h_u: np.ndarray
    h_e: np.ndarray
    owner: np.ndarray
    phi_t: np.ndarray
    floor_w: np.ndarray
    phi_e: np.ndarray
    cap_w: np.ndarray
    p_max_w: float
    caps: bool = True
    cancels_streams: bool = False
    objective: str = "sum"

    def __post_init__(self) -> None:
        if np.ndim(self.h_u) != 2 or np.shape(self.h_u)[0] < 1:
            raise ValueError(f"h_u must be (K, M) with K >= 1, got {np.shape(self.h_u)}")
        M = np.shape(self.h_u)[1]
        R, T = len(self.h_e), len(self.phi_t)
        for name, shape in (("h_e", (R, M)), ("owner", (R,)), ("phi_t", (T, M)),
                            ("floor_w", (T,)), ("phi_e", (R, M)), ("cap_w", (R,))):
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"{name} must have shape {shape}, got "
                                 f"{np.shape(getattr(self, name))}")
        for name in ("h_u", "h_e", "phi_t", "floor_w", "phi_e", "cap_w"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"{name} must be finite")
        if np.any(np.asarray(self.floor_w) <= 0.0) or np.any(np.asarray(self.cap_w) <= 0.0):
            raise ValueError("floor_w and cap_w must be positive")
        if not (np.isfinite(self.p_max_w) and self.p_max_w > 0.0):
            raise ValueError(f"p_max_w must be positive, got {self.p_max_w}")
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, got {self.objective!r}")

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """(K users, M antennas, T targets, R eavesdropper rows)."""
        K, M = np.shape(self.h_u)
        return K, M, len(self.phi_t), len(self.h_e)


def slot_inputs(geo: Nodes, n: int, p_max_w: float, *, caps: bool = True,
                cancels_streams: bool = False, objective: str = "sum") -> SlotInputs:
    """The `SlotInputs` of slot ``n`` of the nodes ``geo`` (its user rows ``geo.users``)."""
    rows = geo.eavesdroppers
    return SlotInputs(geo.h[geo.users, n], geo.h[rows, n], geo.rows.owner, geo.phi_t[:, n],
                      geo.floor_w[:, n], geo.phi[rows, n], geo.cap_w[:, n], float(p_max_w),
                      caps, cancels_streams, objective)


@dataclass(frozen=True)
class MultiuserOptions:
    """Options of the K-user beamforming at a slot.

    Attributes
    ----------
    solver : str
        Conic solver (`nlp_isac.backends.conic.SOLVERS`).
    max_iterations, tolerance
        SCA iterations of each stage and the relative change of the objective that stops it.
    candidates, seed
        Gaussian randomization: candidates drawn and the seed of their generator.
    refine : bool
        Run the SCA on the beams (`nlp_isac.steps.multiuser_sdr.refine_beams`).
    rank_tol : float
        A B_k is rank one when its second eigenvalue is at most rank_tol times its first.
    extrapolate : float
        The SCA over the relaxation tries each step at 2, 4, ... up to this many times its
        length (`nlp_isac.steps.multiuser_sdr.extrapolated`); 1 turns it off.
    """

    solver: str = "clarabel"
    max_iterations: int = 30
    tolerance: float = 1e-5
    candidates: int = 32
    seed: int = 0
    refine: bool = True
    rank_tol: float = 1e-6
    extrapolate: float = 256.0


@dataclass
class MultiuserDesign:
    """A verified K-user design at one slot.

    Attributes
    ----------
    b : (K, M) complex, sqrt(W)
    A_s : (M, M) complex Hermitian PSD, W
    value : float
        Objective (sum or min of the users' secrecy rates), bps/Hz.
    secrecy : (K,) float
        The users' secrecy rates, bps/Hz.
    feasible : bool
        Floors, caps (when imposed) and power to 1e-6 relative.
    rank_one : bool
        Every B_k of the SDR solution was rank one (`MultiuserOptions.rank_tol`); True for
        the closed forms.
    stats : dict
        What each stage gave (values, iterations, the candidate kept).
    """

    b: np.ndarray
    A_s: np.ndarray
    value: float
    secrecy: np.ndarray
    feasible: bool
    rank_one: bool = True
    stats: dict = field(default_factory=dict)


def _gains(rows: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|v_i^H b_k|^2 for rows v (I, M) and beams b (K, M), or v_i^H B_k v_i for covariances
    B (K, M, M): (I, K)."""
    if b.ndim == 3:
        return np.real(np.einsum("im,kmn,in->ik", rows.conj(), b, rows))
    return np.abs(rows.conj() @ b.T) ** 2


def _power(b: np.ndarray) -> float:
    """sum_k ||b_k||^2, or sum_k tr B_k for covariances, W."""
    if b.ndim == 3:
        return float(np.real(np.trace(b, axis1=1, axis2=2)).sum())
    return float(np.sum(np.abs(b) ** 2))


def _quads(rows: np.ndarray, A: np.ndarray) -> np.ndarray:
    """v_i^H A v_i for rows v (I, M): (I,)."""
    return np.real(np.einsum("im,mn,in->i", rows.conj(), A, rows))


def slot_values(inp: SlotInputs, b: np.ndarray, A: np.ndarray) -> SlotValues:
    """`nlp_isac.model.secrecy.SlotValues` of the design (b (K, M), A_s (M, M)) at ``inp``;
    b may be covariances B (K, M, M) (the relaxation: ``h^H B_k h`` for ``|h^H b_k|^2``).

    One column per stream k: ``rate_u`` (K,), ``rate_e`` (R, K); the beampatterns ``zeta_t``
    (T,), ``zeta_e`` (R,) and the margins are of the whole covariance (the same for every
    stream).
    """
    b, A = np.asarray(b, dtype=complex), np.asarray(A, dtype=complex)
    gu, ge = _gains(inp.h_u, b), _gains(inp.h_e, b)                   # (K, K), (R, K)
    own = np.diag(gu)
    au, ae = _quads(inp.h_u, A), _quads(inp.h_e, A)
    others_e = 0.0 if inp.cancels_streams else np.sum(ge, axis=1, keepdims=True) - ge
    gains = SlotGains(
        signal_u=own, interference_u=np.sum(gu, axis=1) - own + au, noise_u=1.0,
        signal_e=ge, interference_e=others_e + ae[:, None], noise_e=1.0,
        beam_t=np.sum(_gains(inp.phi_t, b), axis=1), sens_t=_quads(inp.phi_t, A),
        floor_t=np.asarray(inp.floor_w, float),
        beam_e=np.sum(_gains(inp.phi_e, b), axis=1), sens_e=_quads(inp.phi_e, A),
        cap_e=np.asarray(inp.cap_w, float),
        power=_power(b) + float(np.real(np.trace(A))), p_max=inp.p_max_w)
    return slot_algebra(gains)


def user_secrecy(inp: SlotInputs, b: np.ndarray, A: np.ndarray) -> np.ndarray:
    """The users' secrecy rates [R_k - max_r R_{r,k}]^+, (K,) bps/Hz."""
    return _secrecy(inp, slot_values(inp, b, A))


def _secrecy(inp: SlotInputs, v: SlotValues) -> np.ndarray:
    """`user_secrecy` from the design's `slot_values` ``v``."""
    worst = np.max(v.rate_e, axis=0) if inp.h_e.shape[0] else 0.0
    return np.maximum(v.rate_u - worst, 0.0)


def objective_value(inp: SlotInputs, secrecy: np.ndarray) -> float:
    """The objective of ``inp`` over the users' secrecy rates (K,): their sum or least."""
    return float(np.sum(secrecy) if inp.objective == "sum" else np.min(secrecy))


def feasible(inp: SlotInputs, b: np.ndarray, A: np.ndarray, rtol: float = 1e-6) -> bool:
    """Whether (b, A_s) meets the floors, the caps (when imposed) and the power, to relative
    ``rtol``, with A_s PSD (to round-off)."""
    return _feasible(inp, slot_values(inp, b, A), A, rtol)


def _feasible(inp: SlotInputs, v: SlotValues, A: np.ndarray, rtol: float) -> bool:
    """`feasible` from the design's `slot_values` ``v`` and its A_s."""
    ok = bool(np.all(v.target_margin >= -rtol) and v.power_margin >= -rtol)
    if inp.caps:
        ok &= bool(np.all(v.eavesdropper_margin >= -rtol))
    scale = max(float(np.real(np.trace(A))), 1e-300)
    return ok and bool(np.min(np.linalg.eigvalsh(0.5 * (A + A.conj().T))) >= -1e-9 * scale)


def evaluated(inp: SlotInputs, b: np.ndarray, A: np.ndarray, rtol: float = 1e-6
              ) -> tuple[np.ndarray, bool]:
    """(`user_secrecy`, `feasible`) of one design from one `slot_values` (the same numbers
    as the two calls)."""
    v = slot_values(inp, b, A)
    return _secrecy(inp, v), _feasible(inp, v, A, rtol)


def design(inp: SlotInputs, b: np.ndarray, A: np.ndarray, rank_one: bool = True,
           **stats: object) -> MultiuserDesign:
    """The `MultiuserDesign` of (b, A_s) at ``inp``, evaluated and checked."""
    s, ok = evaluated(inp, b, A)
    return MultiuserDesign(np.asarray(b, complex), np.asarray(A, complex),
                           objective_value(inp, s), s, ok, rank_one, dict(stats))


def scale_design(inp: SlotInputs, b: np.ndarray, A: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(b, A_s) scaled by one factor s <= 1 into the power and the caps (what the solver's
    round-off or the PSD clipping left over), as `nlp_isac.steps.sdr.scale_into_caps`."""
    power = float(np.sum(np.abs(b) ** 2) + np.real(np.trace(A)))
    s = min(1.0, inp.p_max_w / max(power, 1e-300))
    if inp.caps and inp.shape[3]:
        zeta = (np.sum(np.abs(inp.phi_e.conj() @ b.T) ** 2, axis=1)
                + np.real(np.einsum("rm,mn,rn->r", inp.phi_e.conj(), A, inp.phi_e)))
        s = min(s, float(np.min(inp.cap_w / np.maximum(zeta, 1e-300))))
    return (b, A) if s >= 1.0 else (b * np.sqrt(s), A * s)
