"""Where the nodes are: the geometry of the ground nodes seen from the UAV, by role.

A slot's *steering nodes* are the K users, the T targets and the eavesdropper rows (one per
eavesdropper at its estimate, or sampled distances over its error disk: `EavesdropperRows`).
`nodes` computes, once, their distances ``d_o = sqrt(||rho - s_o||^2 + D^2)``, steering
vectors ``Phi_o`` (`nlp_isac.model.kernels.steering`), noise-normalized channels
``h_o = sqrt(beta0 / sigma^2) Phi_o / d_o`` and thresholds (floors Gamma_t d_t^2 (13c), caps
Gamma_e d^2 (13d)); code reads the rows through the role views `Nodes.users`,
`Nodes.targets` and `Nodes.eavesdroppers` (slices of the row axis), never by a literal row.

Inputs: a `Scenario` and positions ``rho`` (N, 2), metres. Outputs: `Nodes` with a row axis
first, then the slot axis (N), then the antenna axis (M).

The node structure the CasADi graphs are built for is a `NodeShape` (T targets, disk samples
per eavesdropper); the NLPs' disk samples s in [-1, 1] sit at the smooth distances
`sample_distances` (the numpy twin of the graphs').
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nlp_isac.core.constants import NLP_DISK_SAMPLES
from nlp_isac.core.scenario import Scenario
from nlp_isac.model import uncertainty
from nlp_isac.model.kernels import steering

__all__ = ["DISK_SMOOTHING", "PAPER_SHAPE", "EavesdropperRows", "NodeShape", "Nodes",
           "channel_gain", "distance_m", "eavesdropper_rows", "eavesdropper_threshold_w",
           "node_distances", "node_shape", "nodes", "row_caps_w", "sample_distances",
           "samples_for_distance", "target_threshold_w"]


#: Users of the paper's problem (a scenario has K = `Scenario.n_users`: `Nodes.users`).
USERS = 1


def distance_m(rho: np.ndarray, node_m: tuple[float, float] | np.ndarray, altitude_m: float
               ) -> np.ndarray:
    """UAV-to-node distance d_o(rho) = sqrt(||rho - s_o||^2 + D^2), metres.

    Parameters
    ----------
    rho : (..., 2) float
        Horizontal UAV position(s), metres.
    node_m : (2,) float
        Horizontal node position s_o, metres.
    altitude_m : float
        Altitude D, metres.

    Returns
    -------
    (...,) float
    """
    diff = np.asarray(rho, dtype=float) - np.asarray(node_m, dtype=float)
    return np.sqrt(np.sum(diff**2, axis=-1) + altitude_m**2)


def channel_gain(sc: Scenario, d_m: np.ndarray) -> np.ndarray:
    """Noise-normalized channel amplitude sqrt(beta0 / sigma^2) / d, shape of ``d_m``."""
    return np.sqrt(sc.beta0 / sc.noise_w) / np.asarray(d_m, dtype=float)


@dataclass(frozen=True)
class EavesdropperRows:
    """The eavesdroppers' positions as rows of distances along a trajectory.

    An exactly known eavesdropper is one row (its distance). An eavesdropper with an error
    disk is one row at its estimate (``samples = 0``, `nodes`' default), or ``samples`` rows
    at distances uniform in u = D / d over its exact distance interval
    (`nlp_isac.model.uncertainty.distance_interval`, both ends included for ``samples >= 2``),
    plus ``extra`` rows reserved for an exchange (`nlp_isac.steps.sdr`; filled with its
    first sample). Every row is a distance the eavesdropper may be at, so imposing the caps
    and rate terms at the rows only is a relaxation of the worst case over the disk.

    Attributes
    ----------
    owner : (R,) int
        Eavesdropper j of each row.
    d : (R, N) float
        Distances, metres.
    fixed : (R,) bool
        False for the exchange rows.
    active : (R, N) bool
        Whether a row holds a distance at a slot (an exchange row only once it is used).
    """

    owner: np.ndarray
    d: np.ndarray
    fixed: np.ndarray
    active: np.ndarray

    def slots(self, sel: slice | np.ndarray) -> EavesdropperRows:
        """The rows at the slots ``sel``."""
        return EavesdropperRows(self.owner, self.d[:, sel], self.fixed, self.active[:, sel])


def eavesdropper_rows(sc: Scenario, rho: np.ndarray, samples: int = 0, extra: int = 0
                      ) -> EavesdropperRows:
    """`EavesdropperRows` at trajectory (or positions) rho (N, 2): the one generator of the
    rows of every finite model of the disks (beamforming, closed forms, the global method).

    Parameters
    ----------
    samples : int
        Rows per error disk (0: one row at the estimate; 1: the middle of the interval in
        u; >= 2: uniform in u, both ends included).
    extra : int
        Exchange rows per error disk (with ``samples >= 1``).
    """
    rho = np.asarray(rho, dtype=float)
    D = sc.altitude_m
    if samples > 0 and sc.uncertain:
        d_min, d_max = uncertainty.distance_interval(sc, rho)
    owner: list[int] = []
    rows: list[np.ndarray] = []
    fixed: list[bool] = []
    for j in range(sc.n_eavesdroppers):
        if samples > 0 and sc.error_m[j] > 0.0:
            frac = np.linspace(0.0, 1.0, samples) if samples > 1 else np.array([0.5])
            u_lo, u_hi = D / d_max[j], D / d_min[j]
            d = D / (u_lo[None, :] + (u_hi - u_lo)[None, :] * frac[:, None])
            rows += [d, np.repeat(d[:1], extra, axis=0)]
            owner += [j] * (len(frac) + extra)
            fixed += [True] * len(frac) + [False] * extra
        else:  # the estimate's distance
            rows.append(distance_m(rho, sc.eavesdroppers[j], D)[None, :])
            owner.append(j)
            fixed.append(True)
    d = np.concatenate(rows, axis=0)
    fixed_rows = np.array(fixed, dtype=bool)
    return EavesdropperRows(np.array(owner, dtype=int), d, fixed_rows,
                            np.repeat(fixed_rows[:, None], d.shape[1], axis=1))


@dataclass(frozen=True)
class Nodes:
    """The geometry of every steering node along a trajectory (or at any positions, one per
    slot): distances, steering vectors, channels and thresholds (the one place they are
    computed, `nodes`).

    Rows are the K users (`users`), the T targets (`targets`), then the eavesdropper rows
    (`eavesdroppers`; `rows`: one per eavesdropper at its estimate, or the sampled distances
    of its disk, `eavesdropper_rows`).

    Attributes
    ----------
    rho : (N, 2) float
        The positions, metres.
    d : (K + T + R, N) float
        Distances, metres.
    phi : (K + T + R, N, M) complex
        Steering vectors Phi_o(rho[n]).
    h : (K + T + R, N, M) complex
        Noise-normalized channels g_o / sigma.
    rows : EavesdropperRows
        The R eavesdropper rows.
    floor_w : (T, N) float
        Target floors Gamma_t d_t^2 (13c), watts.
    cap_w : (R, N) float
        Caps Gamma_e d^2 (13d) of the eavesdropper rows, watts.
    n_users : int
        K, the number of user rows.
    """

    rho: np.ndarray
    d: np.ndarray
    phi: np.ndarray
    h: np.ndarray
    rows: EavesdropperRows
    floor_w: np.ndarray
    cap_w: np.ndarray
    n_users: int = USERS

    @property
    def users(self) -> slice:
        """Rows of the K users."""
        return slice(0, self.n_users)

    @property
    def user(self) -> int:
        """Row of the one user of a single-user scenario (the single-user steps' view).

        Raises
        ------
        ValueError
            With several users: read the rows `users` instead.
        """
        if self.n_users != 1:
            raise ValueError(f"{self.n_users} users: a single-user step cannot serve them "
                             "(read Nodes.users / h_users)")
        return self.users.start

    @property
    def h_users(self) -> np.ndarray:
        """The users' channels, (K, N, M)."""
        return self.h[self.users]

    @property
    def targets(self) -> slice:
        """Rows of the targets."""
        return slice(self.users.stop, self.users.stop + self.floor_w.shape[0])

    @property
    def eavesdroppers(self) -> slice:
        """Rows of the eavesdropper rows."""
        return slice(self.targets.stop, self.d.shape[0])

    @property
    def h_u(self) -> np.ndarray:
        """The one user's channel, (N, M) (single-user scenarios, `user`)."""
        return self.h[self.user]

    @property
    def phi_t(self) -> np.ndarray:
        """The targets' steering vectors, (T, N, M)."""
        return self.phi[self.targets]

    @property
    def phi_e(self) -> np.ndarray:
        """The eavesdropper rows' steering vectors, (R, N, M)."""
        return self.phi[self.eavesdroppers]

    @property
    def h_e(self) -> np.ndarray:
        """The eavesdropper rows' channels, (R, N, M)."""
        return self.h[self.eavesdroppers]

    def slots(self, sel: slice | np.ndarray) -> Nodes:
        """The nodes at the slots ``sel`` (a slice or an index array keeps the slot axis)."""
        return Nodes(self.rho[sel], self.d[:, sel], self.phi[:, sel], self.h[:, sel],
                     self.rows.slots(sel), self.floor_w[:, sel], self.cap_w[:, sel],
                     self.n_users)

    def with_rows(self, sc: Scenario, rows: EavesdropperRows) -> Nodes:
        """The same nodes with other eavesdropper rows."""
        return _assemble(sc, self.rho, self.d[:self.eavesdroppers.start], rows)


def _assemble(sc: Scenario, rho: np.ndarray, d_ut: np.ndarray, rows: EavesdropperRows
              ) -> Nodes:
    """`Nodes` from the distances of the users and targets (K + T, N) and the rows."""
    D, M, K = sc.altitude_m, sc.antennas, sc.n_users
    d = np.concatenate([d_ut, rows.d], axis=0)
    phi = steering(d, D, M)
    h = channel_gain(sc, d)[..., None] * phi
    return Nodes(rho, d, phi, h, rows, target_threshold_w(sc, d_ut[K:]), row_caps_w(sc, rows),
                 K)


def node_distances(sc: Scenario, rho: np.ndarray, samples: int = 0, extra: int = 0
                   ) -> tuple[np.ndarray, EavesdropperRows]:
    """The distances of `nodes` without its M-vectors: the users' and targets' (K + T, N)
    metres, and the eavesdropper rows (`eavesdropper_rows`), at positions ``rho`` (N, 2).
    What the closed forms in the steering vectors' Gram matrix read (O(N), not O(N M))."""
    rho = np.asarray(rho, dtype=float)
    D = sc.altitude_m
    d_ut = np.stack([distance_m(rho, p, D) for p in (*sc.users, *sc.targets)])
    return d_ut, eavesdropper_rows(sc, rho, samples, extra)


def nodes(sc: Scenario, rho: np.ndarray, samples: int = 0, extra: int = 0) -> Nodes:
    """The `Nodes` of trajectory (or positions) ``rho`` (N, 2) in scenario ``sc``;
    ``samples``, ``extra``: the eavesdropper rows (`eavesdropper_rows`; default: one row per
    eavesdropper, at its estimate)."""
    rho = np.asarray(rho, dtype=float)
    return _assemble(sc, rho, *node_distances(sc, rho, samples, extra))


def row_caps_w(sc: Scenario, rows: EavesdropperRows) -> np.ndarray:
    """Caps Gamma_e d^2 (13d) of the eavesdropper rows, (R, N) watts (`Nodes.cap_w`)."""
    return sc.gamma_e_all[rows.owner][:, None] * rows.d**2


def target_threshold_w(sc: Scenario, d_t: np.ndarray) -> np.ndarray:
    """Target floors Gamma_t d_t^2, watts (13c): ``d_t`` (T, N) -> (T, N); a (N,) ``d_t``
    is the paper's one target."""
    d_t = np.asarray(d_t)
    g = sc.gamma_t_all
    return (g[:, None] if d_t.ndim == 2 else g[0]) * d_t ** 2


def eavesdropper_threshold_w(sc: Scenario, d_e: np.ndarray) -> np.ndarray:
    """Eavesdropper caps Gamma_e d_e^2, watts (13d): ``d_e`` (J, N) -> (J, N); a (N,)
    ``d_e`` is the paper's one eavesdropper."""
    d_e = np.asarray(d_e)
    g = sc.gamma_e_all
    return (g[:, None] if d_e.ndim == 2 else g[0]) * d_e ** 2


# --------------------------------------------------------------------------- disk samples, shapes
#: Smoothing of the UAV-to-estimate horizontal distance in the disk samples, as a fraction of
#: the altitude D (``eps = DISK_SMOOTHING * D``).
DISK_SMOOTHING = 1e-3


@dataclass(frozen=True)
class NodeShape:
    """The node structure a CasADi graph is built for.

    Attributes
    ----------
    targets : int
        T >= 1.
    samples : tuple of int
        One entry per eavesdropper (J >= 1): 0 for a position known exactly (one row, no
        sample), S >= 1 for an error disk (S rows, one per disk sample).
    users : int
        K >= 1 users (each with its own beam; the steering nodes start with them).
    cancels : bool
        The eavesdroppers remove the other users' streams
        (`Scenario.eavesdropper_cancels_streams`; only with K >= 2).
    """

    targets: int = 1
    samples: tuple[int, ...] = (0,)
    users: int = USERS
    cancels: bool = False

    def __post_init__(self) -> None:
        if int(self.targets) < 1 or len(self.samples) < 1 or min(self.samples) < 0 \
                or int(self.users) < 1 or (self.cancels and int(self.users) < 2):
            raise ValueError(f"invalid node shape {self}")

    @property
    def eavesdroppers(self) -> int:
        """J."""
        return len(self.samples)

    @property
    def rows(self) -> tuple[int, ...]:
        """Rows per eavesdropper (1 for an exact position, S for a disk)."""
        return tuple(max(int(s), 1) for s in self.samples)

    @property
    def n_rows(self) -> int:
        """Eavesdropper rows per slot (E = sum of `rows`)."""
        return sum(self.rows)

    @property
    def n_samples(self) -> int:
        """Length of the per-slot sample input ``s``."""
        return sum(int(s) for s in self.samples)

    @property
    def n_steering(self) -> int:
        """Steering nodes per slot: K + T + E."""
        return self.users + self.targets + self.n_rows

    @property
    def row_owner(self) -> np.ndarray:
        """Eavesdropper index j of each eavesdropper row, (E,) int."""
        return np.repeat(np.arange(self.eavesdroppers), self.rows)

    @property
    def disk_rows(self) -> np.ndarray:
        """Which eavesdropper rows are disk samples (not an exact position), (E,) bool."""
        return np.repeat(np.asarray(self.samples) > 0, self.rows)

    @property
    def tag(self) -> str:
        """Short name for CasADi function names ('' for the paper's shape)."""
        if self == PAPER_SHAPE:
            return ""
        users = f"_U{self.users}{'c' if self.cancels else ''}" if self.users > 1 else ""
        return f"_T{self.targets}_E{'x'.join(str(s) for s in self.samples)}{users}"


#: The paper's nodes: one target, one exactly known eavesdropper.
PAPER_SHAPE = NodeShape()


def node_shape(sc: Scenario, samples: int = NLP_DISK_SAMPLES) -> NodeShape:
    """The `NodeShape` of scenario ``sc`` with ``samples`` disk samples per uncertain
    eavesdropper (its K users; ``cancels`` only where K >= 2)."""
    K = sc.n_users
    return NodeShape(sc.n_targets, tuple(int(samples) if r > 0.0 else 0 for r in sc.error_m),
                     K, bool(sc.eavesdropper_cancels_streams) and K > 1)


def sample_distances(sc: Scenario, rho: np.ndarray, samples: np.ndarray) -> np.ndarray:
    """The NLPs' distances to the disk samples of every eavesdropper (numpy twin of the graph).

    Parameters
    ----------
    sc : Scenario
    rho : (N, 2) float
        Trajectory, metres.
    samples : (J, N, S) float
        Disk samples s in [-1, 1] (for an eavesdropper without a disk only s = 0 matters).

    Returns
    -------
    (J, N, S) float
        ``sqrt(||rho - e_j||^2 + 2 r_j s delta_j + r_j^2 s^2 + D^2)`` with
        ``delta_j = sqrt(||rho - e_j||^2 + eps^2)``, eps = DISK_SMOOTHING D, metres (see the
        docs/design/symbolic.md).
    """
    rho = np.asarray(rho, dtype=float)
    s = np.asarray(samples, dtype=float)
    D = sc.altitude_m
    h2 = np.sum((rho[None] - sc.eavesdroppers[:, None, :]) ** 2, axis=-1)[..., None]
    r = sc.error_m[:, None, None]
    delta = np.sqrt(h2 + (DISK_SMOOTHING * D) ** 2)
    return np.sqrt(h2 + 2.0 * r * s * delta + (r * s) ** 2 + D**2)


def samples_for_distance(sc: Scenario, rho: np.ndarray, distance_m: np.ndarray) -> np.ndarray:
    """The disk sample s in [-1, 1] whose `sample_distances` at ``rho`` is ``distance_m``.

    Parameters
    ----------
    rho : (N, 2) float
    distance_m : (J, N) float
        Distances in the disks' intervals (e.g. `nlp_isac.model.uncertainty.WorstCase.d_cap`).

    Returns
    -------
    (J, N) float
        The root of ``r^2 s^2 + 2 r delta s + h^2 - (d^2 - D^2) = 0`` nearest to
        ``(sqrt(d^2 - D^2) - delta) / r``, clipped to [-1, 1]; 0 where r = 0.
    """
    rho = np.asarray(rho, dtype=float)
    d = np.asarray(distance_m, dtype=float)
    D = sc.altitude_m
    h2 = np.sum((rho[None] - sc.eavesdroppers[:, None, :]) ** 2, axis=-1)
    r = sc.error_m[:, None]
    delta = np.sqrt(h2 + (DISK_SMOOTHING * D) ** 2)
    # (delta + r s)^2 = d^2 - D^2 + eps^2  (h^2 = delta^2 - eps^2)
    a = np.sqrt(np.maximum(d**2 - D**2, 0.0) + (DISK_SMOOTHING * D) ** 2)
    safe = np.where(r > 0.0, r, 1.0)
    up, down = (a - delta) / safe, (-a - delta) / safe
    s = np.where(np.abs(up) <= 1.0 + 1e-12, up, down)
    return np.where(r > 0.0, np.clip(s, -1.0, 1.0), 0.0)
