"""The `Scenario`: geometry, radio and flight parameters of one design problem.

A frozen dataclass with SI units in the field names, validated on construction. Solver options
are kept out of it (they are passed to the solvers). The defaults are the paper's simulation
settings; `data/paper_default.toml` holds the same values.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from nlp_isac.core import propulsion
from nlp_isac.core.errors import ScenarioError, echo
from nlp_isac.core.features import FEATURES

Point = tuple[float, float]

_POINT_FIELDS = ("start_m", "end_m")
#: Node fields that take one point or a list of points (K users, T targets, J eavesdroppers).
_NODE_FIELDS = ("user_m", "target_m", "eavesdropper_m")
#: Per-node fields: a scalar or one value per node of the named node field.
_PER_NODE_FIELDS = {"gamma_t": "target_m", "gamma_e": "eavesdropper_m",
                    "eavesdropper_error_m": "eavesdropper_m"}
_INT_FIELDS = ("slots", "antennas")
#: Constants of the rotary-wing propulsion power model (Zeng, Xu, Zhang, IEEE TWC 2019).
ENERGY_FIELDS = ("blade_profile_power_w", "induced_power_w", "rotor_tip_speed_m_s",
                 "mean_rotor_induced_velocity_m_s", "fuselage_drag_ratio", "air_density_kg_m3",
                 "rotor_solidity", "rotor_disc_area_m2")
_POSITIVE_FIELDS = ("altitude_m", "duration_s", "v_max_m_s", "p_max_w") + ENERGY_FIELDS
_FLOAT_FIELDS = _POSITIVE_FIELDS + ("beta0_db", "noise_dbm")
#: Largest admitted peak SNR, beta_0 P_max M / (sigma^2 H^2) (70 dB; the paper's is 20 dB):
#: the SNR at a node right below the UAV with all power beamed to it. The verifier admits
#: A_s eigenvalues down to -1e-6 P_max (`nlp_isac.core.result.VERIFY_RTOL`), which lower an
#: SINR's denominator by up to 1e-6 times the peak SNR in units of the noise: above this
#: bound that could turn it negative (a NaN rate) and the rates would rest on digits below
#: the solvers' accuracy (docs/trust.md).
PEAK_SNR_MAX = 1e7
#: Most users / targets / eavesdroppers of one scenario.
MAX_NODES_PER_ROLE = 64
#: Least horizontal distance, metres, between two users and between a user and an
#: eavesdropper's estimated position, in a scenario with several users (`Scenario`
#: refuses closer ones: their channels, hence their streams, cannot be told apart).
MIN_USER_SEPARATION_M = 1.0
#: The values of `Scenario.objective`: the sum of the users' average secrecy rates, or the
#: least of them (max-min fairness).
OBJECTIVES = ("sum", "min")

#: Inclusive range of every numeric field (units as in the names; for the points: each
#: coordinate). Wide enough for any physical scenario, narrow enough that every derived
#: quantity (beta_0, sigma^2, the scaled thresholds) stays a normal float. Sizes are further
#: bounded by the memory/time estimate of `nlp_isac.planning.initial.check_size`
#: (docs/scenarios.md).
BOUNDS: dict[str, tuple[float, float]] = {
    "coordinate_m": (-1e6, 1e6),
    "altitude_m": (1e-3, 1e5),
    "duration_s": (1e-3, 1e7),
    "slots": (2, 1_000_000),
    "v_max_m_s": (1e-3, 1e5),
    "antennas": (1, 1_000_000),
    "p_max_w": (1e-9, 1e6),
    "beta0_db": (-200.0, 50.0),
    "noise_dbm": (-200.0, 50.0),
    "gamma_t": (1e-15, 1e6),
    "gamma_e": (1e-15, 1e6),
    "eavesdropper_error_m": (0.0, 1e5),
    "energy_budget_j": (1e-6, 1e12),
    "blade_profile_power_w": (1e-6, 1e7),
    "induced_power_w": (1e-6, 1e7),
    "rotor_tip_speed_m_s": (1e-3, 1e4),
    "mean_rotor_induced_velocity_m_s": (1e-3, 1e3),
    "fuselage_drag_ratio": (1e-6, 1e3),
    "air_density_kg_m3": (1e-6, 1e3),
    "rotor_solidity": (1e-6, 1.0),
    "rotor_disc_area_m2": (1e-6, 1e4),
}
_UNITS = {"coordinate_m": "m", "altitude_m": "m", "duration_s": "s", "v_max_m_s": "m/s",
          "p_max_w": "W", "beta0_db": "dB", "noise_dbm": "dBm", "gamma_t": "W/m^2",
          "gamma_e": "W/m^2", "slots": "", "antennas": "", "eavesdropper_error_m": "m",
          "energy_budget_j": "J", "blade_profile_power_w": "W", "induced_power_w": "W",
          "rotor_tip_speed_m_s": "m/s", "mean_rotor_induced_velocity_m_s": "m/s",
          "fuselage_drag_ratio": "", "air_density_kg_m3": "kg/m^3", "rotor_solidity": "",
          "rotor_disc_area_m2": "m^2"}


@dataclass(frozen=True)
class Scenario:
    """One secure UAV-ISAC design problem (the paper's system model, Section II).

    Parameters
    ----------
    start_m, end_m : (float, float)
        Horizontal start and end points rho_I, rho_F of the UAV, metres (eq. (1)).
    user_m : (float, float) or sequence of them
        Horizontal positions s_k of the K >= 1 users, metres; one user is stored as a point
        (the paper), several as a tuple of points (array `users` (K, 2)). With K >= 2, two
        users closer than `MIN_USER_SEPARATION_M` horizontally, or a user that close to an
        eavesdropper's estimated position, are refused.
    target_m, eavesdropper_m : (float, float) or sequence of them
        Horizontal positions of the T >= 1 targets and the J >= 1 eavesdroppers (their
        estimated positions), metres. One node is stored as a point (the paper), several as
        a tuple of points; new code reads the arrays `targets` (T, 2), `eavesdroppers` (J, 2).
    altitude_m : float
        Flight altitude D, metres.
    duration_s : float
        Service duration T, seconds; the slot length is ``t_s = T / N``.
    slots : int
        Number of slots N (at least 2).
    v_max_m_s : float
        Maximum speed, m/s; the per-slot displacement bound is ``V_max = v_max t_s`` (eq. (2)).
    antennas : int
        Number M of antennas of the vertical half-wavelength ULA.
    p_max_w : float
        Per-slot transmit power budget P_max, watts (eq. (13e)).
    beta0_db : float
        Channel power gain at 1 m, dB. The paper prints "-30 dBm"; its published SINRs only
        fit -60 dB (linear 1e-6), the default here.
    noise_dbm : float
        Receiver noise power sigma^2, dBm.
    gamma_t, gamma_e : float or sequence of float
        Beampattern thresholds Gamma_t, Gamma_e (watts per square metre of distance):
        target floor ``zeta_t >= Gamma_t d_t^2`` (13c) of every target, eavesdropper cap
        ``zeta_e <= Gamma_e d_e^2`` (13d) of every eavesdropper; a scalar or one value per
        node (arrays `gamma_t_all` (T,), `gamma_e_all` (J,)).
    eavesdropper_error_m : float or sequence of float
        Radius of the horizontal disk around each estimated eavesdropper position that
        contains the true one, metres (default 0: known exactly); array `error_m` (J,). The
        secrecy rate is against the worst position of every disk and the cap (13d) holds
        on the whole disk (`nlp_isac.model.uncertainty`).
    energy_budget_j : float or None
        Cap on the propulsion energy of the flight, joules (`nlp_isac.model.energy`); None (the
        default): no limit.
    blade_profile_power_w, induced_power_w, rotor_tip_speed_m_s,
    mean_rotor_induced_velocity_m_s, fuselage_drag_ratio, air_density_kg_m3, rotor_solidity,
    rotor_disc_area_m2 : float
        Constants P0, P_i, U_tip, v0, d0, rho_air, s, A of the rotary-wing power model
        P(V) (Zeng, Xu and Zhang, IEEE TWC 2019), with that paper's values as defaults.
    objective : {"sum", "min"}
        With several users: maximize (1/N) sum_n sum_k R_k[n] ("sum", the default) or
        min_k (1/N) sum_n R_k[n] ("min", max-min fairness); both are the paper's objective
        for K = 1 (`nlp_isac.model.secrecy.objective_value`).
    eavesdropper_cancels_streams : bool
        False (the default): an eavesdropper decoding stream k hears the other users'
        streams as noise; True: the cautious model, it removes them (only A_s and its
        noise remain). No effect for K = 1.
    """

    start_m: Point = (300.0, 400.0)
    end_m: Point = (300.0, 600.0)
    user_m: Point | tuple[Point, ...] = (250.0, 520.0)
    target_m: Point | tuple[Point, ...] = (250.0, 480.0)
    eavesdropper_m: Point | tuple[Point, ...] = (350.0, 500.0)
    altitude_m: float = 200.0
    duration_s: float = 12.0
    slots: int = 24
    v_max_m_s: float = 25.0
    antennas: int = 4
    p_max_w: float = 1.0
    beta0_db: float = -60.0
    noise_dbm: float = -90.0
    gamma_t: float | tuple[float, ...] = 1e-6
    gamma_e: float | tuple[float, ...] = 1e-6
    eavesdropper_error_m: float | tuple[float, ...] = 0.0
    energy_budget_j: float | None = None
    blade_profile_power_w: float = 79.86
    induced_power_w: float = 88.63
    rotor_tip_speed_m_s: float = 120.0
    mean_rotor_induced_velocity_m_s: float = 4.03
    fuselage_drag_ratio: float = 0.6
    air_density_kg_m3: float = 1.225
    rotor_solidity: float = 0.05
    rotor_disc_area_m2: float = 0.503
    objective: str = "sum"
    eavesdropper_cancels_streams: bool = False

    def __post_init__(self) -> None:
        for name in _POINT_FIELDS:
            object.__setattr__(self, name, _as_point(name, getattr(self, name)))
        for name in _NODE_FIELDS:
            object.__setattr__(self, name, _as_points(name, getattr(self, name)))
        for name, node_field in _PER_NODE_FIELDS.items():
            count = len(_point_list(getattr(self, node_field)))
            object.__setattr__(self, name,
                               _as_per_node(name, getattr(self, name), count, node_field))
        if self.energy_budget_j is not None:
            object.__setattr__(self, "energy_budget_j",
                               _as_float("energy_budget_j", self.energy_budget_j))
        for name in _INT_FIELDS:
            object.__setattr__(self, name, _as_int(name, getattr(self, name)))
        for name in _FLOAT_FIELDS:
            object.__setattr__(self, name, _as_float(name, getattr(self, name)))
        if self.slots < 2:
            raise ScenarioError("slots", f"is {echo(self.slots)}", "use at least 2 slots")
        if self.antennas < 1:
            raise ScenarioError("antennas", f"is {echo(self.antennas)}",
                                "use at least 1 antenna")
        for name in _POSITIVE_FIELDS:
            if not getattr(self, name) > 0.0:
                raise ScenarioError(name, f"is {getattr(self, name)!r}", "it must be positive")
        for name in ("gamma_t", "gamma_e"):
            for value in _values(getattr(self, name)):
                if not value > 0.0:
                    raise ScenarioError(name, f"has {value!r}", "every threshold must be "
                                        "positive")
        for value in _values(self.eavesdropper_error_m):
            if value < 0.0:
                raise ScenarioError("eavesdropper_error_m", f"has {echo(value)}",
                                    "a radius must be >= 0 (0: position known exactly)")
        for name in _INT_FIELDS + _FLOAT_FIELDS:
            _check_range(name, getattr(self, name))
        for name in _PER_NODE_FIELDS:
            for value in _values(getattr(self, name)):
                _check_range(name, value)
        for name in _POINT_FIELDS:
            for value in getattr(self, name):
                _check_range("coordinate_m", value, name)
        for name in _NODE_FIELDS:
            for point in _point_list(getattr(self, name)):
                for value in point:
                    _check_range("coordinate_m", value, name)
        straight = math.dist(self.start_m, self.end_m)
        reach = self.max_path_m
        if straight > reach * (1.0 + 1e-12):
            raise ScenarioError(
                "end_m",
                f"is {straight:.2f} m from start_m but at most (N-1)*v_max*t_s = {reach:.2f} m "
                "can be flown",
                "move end_m closer, or raise v_max_m_s, duration_s or slots",
            )
        self._check_peak_snr()
        self._check_users()
        if self.energy_budget_j is not None:
            _check_range("energy_budget_j", self.energy_budget_j)
            propulsion.check_budget(self)  # after the fields it reads are validated

    def _check_users(self) -> None:
        """Validate `objective`, `eavesdropper_cancels_streams` and, with several users,
        their separations (`MIN_USER_SEPARATION_M`)."""
        if not isinstance(self.objective, str) or self.objective not in OBJECTIVES:
            raise ScenarioError("objective", f"is {echo(self.objective)}",
                                'use objective = "sum" (sum of the users\' secrecy rates) or '
                                '"min" (max-min fairness)')
        if not isinstance(self.eavesdropper_cancels_streams, bool):
            got = echo(self.eavesdropper_cancels_streams)
            raise ScenarioError("eavesdropper_cancels_streams", f"must be true or false, got {got}",
                                "write eavesdropper_cancels_streams = true (the cautious "
                                "model) or false")
        if self.n_users < 2:
            return
        u, e, gap = self.users, self.eavesdroppers, MIN_USER_SEPARATION_M
        for i in range(len(u)):
            for k in range(i + 1, len(u)):
                if math.dist(u[i], u[k]) < gap:
                    raise ScenarioError(
                        "user_m", f"users {i + 1} and {k + 1} are {math.dist(u[i], u[k]):.3g} m "
                        "apart (coincident)", f"keep users at least {gap:g} m apart "
                        "horizontally, or merge them into one user")
            for j in range(len(e)):
                if math.dist(u[i], e[j]) < gap:
                    raise ScenarioError(
                        "user_m", f"user {i + 1} is {math.dist(u[i], e[j]):.3g} m from "
                        f"eavesdropper {j + 1} (on top of it)", f"keep every user at least "
                        f"{gap:g} m horizontally from every eavesdropper_m")

    @property
    def peak_snr(self) -> float:
        """beta_0 P_max M / (sigma^2 H^2): the SNR at a node right below the UAV."""
        return self.beta0 * self.p_max_w * self.antennas / (self.noise_w * self.altitude_m ** 2)

    def _check_peak_snr(self) -> None:
        """Refuse a scenario whose `peak_snr` exceeds `PEAK_SNR_MAX` (naming beta0_db and
        its admitted range given the other fields)."""
        if self.peak_snr <= PEAK_SNR_MAX:
            return
        db = 10.0 * math.log10(self.peak_snr)
        top = self.beta0_db - db + 10.0 * math.log10(PEAK_SNR_MAX)
        low = BOUNDS["beta0_db"][0]
        fix = (f"with these noise_dbm, p_max_w, antennas and altitude_m, beta0_db must be in "
               f"[{low:g}, {top:.2f}]; or raise noise_dbm or altitude_m" if top >= low else
               "no beta0_db is admitted with these noise_dbm, p_max_w, antennas and "
               "altitude_m: raise noise_dbm or altitude_m, or lower p_max_w or antennas")
        raise ScenarioError(
            "beta0_db", f"gives a peak SNR beta0*p_max_w*antennas/(noise*altitude^2) of "
            f"{db:.1f} dB, above the admitted {10 * math.log10(PEAK_SNR_MAX):.0f} dB", fix)

    # ----------------------------------------------------------------- derived quantities
    @property
    def slot_s(self) -> float:
        """Slot length t_s = T / N, seconds."""
        return self.duration_s / self.slots

    @property
    def v_step_m(self) -> float:
        """Maximum displacement per slot V_max = v_max t_s, metres (eq. (2))."""
        return self.v_max_m_s * self.slot_s

    @property
    def max_path_m(self) -> float:
        """Longest flyable path (N - 1) V_max, metres."""
        return (self.slots - 1) * self.v_step_m

    @property
    def beta0(self) -> float:
        """Reference channel power gain beta_0, linear."""
        return 10.0 ** (self.beta0_db / 10.0)

    @property
    def noise_w(self) -> float:
        """Noise power sigma^2, watts."""
        return 10.0 ** ((self.noise_dbm - 30.0) / 10.0)

    # ----------------------------------------------------------------- node arrays
    @property
    def users(self) -> np.ndarray:
        """User positions, (K, 2) float, metres."""
        return np.array(_point_list(self.user_m), dtype=float).reshape(-1, 2)

    @property
    def n_users(self) -> int:
        """Number K of users."""
        return len(_point_list(self.user_m))

    @property
    def targets(self) -> np.ndarray:
        """Target positions, (T, 2) float, metres."""
        return np.array(_point_list(self.target_m), dtype=float).reshape(-1, 2)

    @property
    def eavesdroppers(self) -> np.ndarray:
        """Estimated eavesdropper positions, (J, 2) float, metres."""
        return np.array(_point_list(self.eavesdropper_m), dtype=float).reshape(-1, 2)

    @property
    def n_targets(self) -> int:
        """Number T of targets."""
        return len(_point_list(self.target_m))

    @property
    def n_eavesdroppers(self) -> int:
        """Number J of eavesdroppers."""
        return len(_point_list(self.eavesdropper_m))

    @property
    def gamma_t_all(self) -> np.ndarray:
        """Target thresholds Gamma_t, (T,) float, W/m^2 (13c)."""
        return np.broadcast_to(np.asarray(self.gamma_t, dtype=float), (self.n_targets,)).copy()

    @property
    def gamma_e_all(self) -> np.ndarray:
        """Eavesdropper thresholds Gamma_e, (J,) float, W/m^2 (13d)."""
        return np.broadcast_to(np.asarray(self.gamma_e, dtype=float),
                               (self.n_eavesdroppers,)).copy()

    @property
    def error_m(self) -> np.ndarray:
        """Error-disk radii of the eavesdroppers, (J,) float, metres."""
        return np.broadcast_to(np.asarray(self.eavesdropper_error_m, dtype=float),
                               (self.n_eavesdroppers,)).copy()

    @property
    def uncertain(self) -> bool:
        """Whether any eavesdropper position is uncertain (a radius > 0)."""
        return bool(np.any(self.error_m > 0.0))

    @property
    def nodes_m(self) -> np.ndarray:
        """Every ground node, (K + T + J, 2) float, metres: rows users, targets,
        eavesdroppers."""
        return np.vstack([self.users, self.targets, self.eavesdroppers])

    @property
    def roles(self) -> tuple[str, ...]:
        """Role of each row of `nodes_m`: "user" (K times), "target" (T), "eavesdropper"
        (J)."""
        return ("user",) * self.n_users + ("target",) * self.n_targets + \
            ("eavesdropper",) * self.n_eavesdroppers

    @property
    def features(self) -> frozenset[str]:
        """What this scenario needs beyond the paper's problem: the names of the
        `nlp_isac.core.features.FEATURES` it asks for."""
        return frozenset(name for name, f in FEATURES.items() if f.asked_by(self) is not None)

    def without_duplicates(self) -> Scenario:
        """The same problem with exact duplicate nodes dropped.

        A target repeated with its threshold, or an eavesdropper repeated with its
        threshold and radius, adds only copies of constraints and of the worst-case term
        (the worst of two equal rates is that rate). Methods solve this scenario (fewer,
        non-degenerate constraints) and the verifier judges the design on the original, so
        such a repetition changes no result.
        """
        def distinct(points, *per):
            keep: list[int] = []
            seen: set[tuple] = set()
            for i, p in enumerate(points):
                key = (tuple(p),) + tuple(float(v[i]) for v in per)
                if key not in seen:
                    seen.add(key)
                    keep.append(i)
            return keep

        def pick(value, keep, count):
            vals = _values(value)
            if len(vals) == 1:
                return value
            out = tuple(vals[i] for i in keep)
            return out[0] if len(out) == 1 else out

        def pts(points, keep):
            out = tuple((float(points[i][0]), float(points[i][1])) for i in keep)
            return out[0] if len(out) == 1 else out

        t = distinct(self.targets, self.gamma_t_all)
        e = distinct(self.eavesdroppers, self.gamma_e_all, self.error_m)
        if len(t) == self.n_targets and len(e) == self.n_eavesdroppers:
            return self
        return self.replace(target_m=pts(self.targets, t),
                            gamma_t=pick(self.gamma_t, t, self.n_targets),
                            eavesdropper_m=pts(self.eavesdroppers, e),
                            gamma_e=pick(self.gamma_e, e, self.n_eavesdroppers),
                            eavesdropper_error_m=pick(self.eavesdropper_error_m, e,
                                                      self.n_eavesdroppers))

    # ----------------------------------------------------------------- conversion
    def replace(self, **changes: Any) -> Scenario:
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The scenario as plain TOML-ready values (points as lists, node lists as lists of
        lists).

        The fields added for several nodes, error disks and energy budgets are left out
        while they hold their defaults' meaning (no disk, no budget: the energy constants
        then play no part; the default objective and eavesdropper model), so a
        paper-shaped scenario gives the same 15 keys as before.
        """
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "eavesdropper_error_m" and not self.uncertain:
                continue
            if f.name in _USER_MODEL_FIELDS and value == f.default:
                continue
            if (f.name == "energy_budget_j" or f.name in ENERGY_FIELDS) and \
                    self.energy_budget_j is None:
                continue
            if isinstance(value, tuple):
                value = [list(v) if isinstance(v, tuple) else v for v in value]
            out[f.name] = value
        return out

    def to_toml(self) -> str:
        """The full scenario as TOML text (`repr`-exact floats; see `to_dict`)."""
        lines = []
        for key, value in self.to_dict().items():
            lines.append(f"{key} = {_toml_value(value)}")
        return "\n".join(lines) + "\n"

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """The TOML keys a scenario file may contain."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "scenario") -> Scenario:
        """Build a scenario from a mapping; missing keys take the paper's values.

        Raises
        ------
        ScenarioError
            For an unknown key (with the closest valid key as a hint) or a bad value.
        """
        known = cls.field_names()
        for key in data:
            if key not in known:
                name = key if len(key) <= 40 else key[:35] + "[...]"
                raise ScenarioError(name, f"unknown key in {source}", _suggest(key, known))
        return cls(**dict(data))

    @classmethod
    def from_toml(cls, path: str | Path) -> Scenario:
        """Load a scenario TOML file (keys as in `data/paper_default.toml`)."""
        path = Path(path)
        try:
            with path.open("rb") as fh:
                raw = fh.read(MAX_FILE_BYTES + 1)
        except OSError as exc:
            raise ScenarioError("--scenario", f"cannot read {path}: {exc.strerror}") from exc
        if len(raw) > MAX_FILE_BYTES:
            raise ScenarioError("--scenario", f"{path} is larger than {MAX_FILE_BYTES} bytes",
                                "a scenario file holds 15 short lines")
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ScenarioError("--scenario", f"{path} is not UTF-8 text (byte {exc.start}: "
                                f"{raw[exc.start:exc.start + 1]!r})",
                                "save it as UTF-8") from None
        return cls.from_toml_text(text, source=str(path))

    @classmethod
    def from_toml_text(cls, text: str, source: str = "scenario") -> Scenario:
        """Parse scenario TOML text."""
        text = text.removeprefix("\ufeff")  # a UTF-8 byte-order mark is accepted
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(source, f"is not valid TOML: {exc}") from None
        except ValueError as exc:  # e.g. an integer literal of thousands of digits
            raise ScenarioError(source, f"is not a valid scenario: {echo(str(exc), 80)}"
                                ) from None
        except RecursionError:
            raise ScenarioError(source, "is nested too deeply to be a scenario",
                                "write each field as a number or a point [x, y]") from None
        return cls.from_dict(data, source=source)


#: Largest scenario file read (bytes); the full scenario takes about 400.
MAX_FILE_BYTES = 1 << 16


def paper_scenario() -> Scenario:
    """The paper's simulation scenario (all defaults)."""
    return Scenario()


# --------------------------------------------------------------------- random scenarios
Region = tuple[tuple[float, float], tuple[float, float]]

#: The paper's node region [200, 400] x [400, 600] m, as ((x_min, x_max), (y_min, y_max)).
PAPER_REGION_M: Region = ((200.0, 400.0), (400.0, 600.0))


def random_positions(seed: int, runs: int, region_m: Region = PAPER_REGION_M, *,
                     targets: int = 1, eavesdroppers: int = 1, users: int = 1,
                     base: Scenario | None = None) -> np.ndarray:
    """Uniform ground-node positions of ``runs`` random scenarios (the one generator).

    Run ``r`` is `run_positions` ``(seed, r)``, so positions do not depend on ``runs`` (the
    first 20 runs of a 100-run sweep are those of a 20-run sweep) and "seed 1, run 3" is the
    same placement in the sweep, the benchmarks and the studies.

    Parameters
    ----------
    seed : int
        Non-negative seed.
    runs : int
    region_m : ((x_min, x_max), (y_min, y_max))
        Metres; default the paper's region.
    targets, eavesdroppers, users : int
        Nodes per role (T, J, K >= 1).
    base : Scenario, optional
        With K >= 2 users: a run whose users ``base`` refuses (`valid_run_positions`: two
        users, or a user and an eavesdropper, closer than `MIN_USER_SEPARATION_M`) is drawn
        again. Without it, or with one user, every run is `run_positions` itself.

    Returns
    -------
    (runs, K + T + J, 2) float
        Horizontal positions, metres, rows as `Scenario.nodes_m`: users, targets,
        eavesdroppers.
    """
    out = np.empty((runs, users + targets + eavesdroppers, 2))
    for r in range(runs):
        if base is not None and users > 1:
            out[r] = valid_run_positions(base, seed, r, region_m, targets=targets,
                                         eavesdroppers=eavesdroppers, users=users)
        else:
            out[r] = run_positions(seed, r, region_m, targets=targets,
                                   eavesdroppers=eavesdroppers, users=users)
    return out


#: Draws `valid_run_positions` tries for one run before it gives up.
MAX_REDRAWS = 1000


def valid_run_positions(base: Scenario, seed: int, run: int, region_m: Region = PAPER_REGION_M,
                        *, targets: int = 1, eavesdroppers: int = 1, users: int = 1
                        ) -> np.ndarray:
    """`run_positions` of run ``run``, or its first replacement (``redraw = 1, 2, ...``)
    whose users ``base`` accepts when placed at them (`place_nodes`: the Scenario's own
    checks of ``user_m``, no user within `MIN_USER_SEPARATION_M` of another user or of an
    eavesdropper); deterministic in (seed, run). (K + T + J, 2) metres.

    Raises
    ------
    ScenarioError
        Naming ``users`` when `MAX_REDRAWS` draws hold no valid placement (a region too
        small for K separated users).
    """
    for redraw in range(MAX_REDRAWS):
        pos = run_positions(seed, run, region_m, redraw=redraw, targets=targets,
                            eavesdroppers=eavesdroppers, users=users)
        try:
            place_nodes(base, pos, targets=targets, users=users)
        except ScenarioError as exc:
            if exc.field != "user_m":
                raise
            continue
        return pos
    raise ScenarioError("users", f"{users} users: no valid placement in {MAX_REDRAWS} draws "
                        f"of run {run} in the region {region_m} m",
                        f"use fewer users or a larger region (users keep "
                        f"{MIN_USER_SEPARATION_M:g} m apart and from every eavesdropper)")


def run_positions(seed: int, run: int, region_m: Region = PAPER_REGION_M, *,
                  redraw: int = 0, targets: int = 1, eavesdroppers: int = 1,
                  users: int = 1) -> np.ndarray:
    """Positions of random scenario ``run`` of ``seed``, (K + T + J, 2) metres (rows users,
    targets, eavesdroppers; the paper's (3, 2) for K = T = J = 1).

    Drawn from ``SeedSequence(seed, spawn_key=(run,))``; ``redraw = j > 0`` draws the j-th
    replacement of that run from ``spawn_key=(run, j)`` (for studies that need scenarios whose
    thresholds can be met: they redraw a run that cannot). The first three rows are drawn
    first, as (user 1, target 1, eavesdropper 1), then further targets, further
    eavesdroppers and further users, so a run with more nodes keeps the placement of its
    one-user, one-target, one-eavesdropper version and adds nodes to it.
    """
    if targets < 1 or eavesdroppers < 1 or users < 1:
        raise ValueError("users, targets and eavesdroppers must be >= 1")
    key = (run,) if redraw == 0 else (run, redraw)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))
    (x0, x1), (y0, y1) = region_m
    n = 1 + targets + eavesdroppers
    u = rng.random((n + users - 1, 2))
    pts = np.stack([x0 + (x1 - x0) * u[:, 0], y0 + (y1 - y0) * u[:, 1]], axis=-1)
    # draw order: user 1, target 1, eavesdropper 1, further targets, further
    # eavesdroppers, further users
    order = [0] + list(range(n, n + users - 1)) + [1] + list(range(3, 2 + targets)) + [2] + \
        list(range(2 + targets, n))
    return pts[order]


def place_nodes(base: Scenario, positions: np.ndarray, targets: int | None = None,
                users: int = 1) -> Scenario:
    """``base`` with its ground nodes at ``positions`` ((K + T + J, 2) metres, rows as
    `Scenario.nodes_m`).

    ``users`` is K (default 1); ``targets`` is T (default: the base's T when the row count
    allows it, else 1). Per-node values of the base (thresholds, radii) are kept when their
    count matches, else their first value is used for every node.
    """
    p = np.asarray(positions, dtype=float)
    K = int(users)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < K + 2 or K < 1:
        raise ValueError(f"positions must be (K + T + J, 2) with K = {users}, T, J >= 1; "
                         f"got {p.shape}")
    rest = p.shape[0] - K
    T = targets if targets is not None else (base.n_targets if rest - base.n_targets
                                             >= 1 else 1)
    J = rest - T
    if T < 1 or J < 1:
        raise ValueError(f"positions {p.shape} do not hold {K} users, {T} targets and an "
                         "eavesdropper")

    def pts(rows: np.ndarray) -> Point | tuple[Point, ...]:
        out = tuple((float(x), float(y)) for x, y in rows)
        return out[0] if len(out) == 1 else out

    def per(value: float | tuple[float, ...], count: int) -> float | tuple[float, ...]:
        values = _values(value)
        return value if len(values) in (1, count) else values[0]

    return base.replace(user_m=pts(p[:K]), target_m=pts(p[K:K + T]),
                        eavesdropper_m=pts(p[K + T:]), gamma_t=per(base.gamma_t, T),
                        gamma_e=per(base.gamma_e, J),
                        eavesdropper_error_m=per(base.eavesdropper_error_m, J))


def random_scenario(seed: int, run: int, base: Scenario | None = None,
                    region_m: Region = PAPER_REGION_M, *, redraw: int = 0, targets: int = 1,
                    eavesdroppers: int = 1, users: int = 1) -> Scenario:
    """Random scenario ``run`` of ``seed``: `run_positions` placed into ``base``.

    Parameters
    ----------
    seed, run : int
    base : Scenario, optional
        Everything but the node positions (default the paper's scenario).
    region_m : ((x_min, x_max), (y_min, y_max))
    redraw : int
        0 for the run itself (as in the sweep), j > 0 for its j-th replacement.
    targets, eavesdroppers, users : int
        Nodes per role (T, J, K).
    """
    pos = run_positions(seed, run, region_m, redraw=redraw, targets=targets,
                        eavesdroppers=eavesdroppers, users=users)
    return place_nodes(Scenario() if base is None else base, pos, targets=targets, users=users)


# --------------------------------------------------------------------- helpers
#: Fields of the K-user model, left out of `Scenario.to_dict` at their defaults.
_USER_MODEL_FIELDS = ("objective", "eavesdropper_cancels_streams")


def check_user_count(sc: Scenario, limit: int, who: str) -> None:
    """Refuse a scenario with more users than ``who`` (a scheme or method) serves: the hook
    of a scheme whose user beams need K <= ``limit`` (zero-forcing: K <= M antennas).

    Raises
    ------
    ScenarioError
        Naming ``user_m``.
    """
    if sc.n_users > limit:
        raise ScenarioError("user_m", f"lists {sc.n_users} users but {who} serves at most "
                            f"{limit}", f"use at most {limit} users, or another scheme")


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    return _toml_float(value)


def _point_list(value: Point | tuple[Point, ...]) -> tuple[Point, ...]:
    """The points of a node field: one point -> a one-tuple of it."""
    if len(value) and isinstance(value[0], tuple):
        return value  # type: ignore[return-value]
    return (value,)  # type: ignore[return-value]


def _values(value: float | tuple[float, ...]) -> tuple[float, ...]:
    return value if isinstance(value, tuple) else (value,)


def _as_points(name: str, value: Any) -> Point | tuple[Point, ...]:
    """One point (kept as a point) or a non-empty list of points (a one-element list is
    normalized to its point)."""
    if (not isinstance(value, str | bytes | Mapping) and hasattr(value, "__len__")
            and len(value) > 0 and all(hasattr(v, "__len__") and not isinstance(v, str | bytes)
                                       for v in value)):
        if len(value) > MAX_NODES_PER_ROLE:
            raise ScenarioError(name, f"lists {len(value)} nodes",
                                f"at most {MAX_NODES_PER_ROLE} are supported")
        points = tuple(_as_point(f"{name}[{i}]", v) for i, v in enumerate(value))
        return points[0] if len(points) == 1 else points
    if hasattr(value, "__len__") and not isinstance(value, str | bytes | Mapping) and \
            len(value) == 0:
        raise ScenarioError(name, "is an empty list", f"give at least one point: {name} = "
                            "[x, y] or [[x1, y1], [x2, y2]]")
    return _as_point(name, value)


def _as_per_node(name: str, value: Any, count: int, node_field: str) -> float | tuple[float, ...]:
    """A scalar (for every node) or one value per node of ``node_field``."""
    if isinstance(value, str | bytes | Mapping) or not hasattr(value, "__len__"):
        return _as_float(name, value)
    values = tuple(_as_float(f"{name}[{i}]", v) for i, v in enumerate(value))
    if len(values) == 1:
        return values[0]
    if len(values) != count:
        raise ScenarioError(name, f"lists {len(values)} values but {node_field} has {count} "
                            f"point{'s' if count != 1 else ''}",
                            f"give one value per point of {node_field}, or a single value "
                            "for all")
    return values


def _toml_float(x: float) -> str:
    text = repr(float(x))
    return text if ("e" in text or "." in text or "inf" in text or "nan" in text) else text + ".0"


def _suggest(key: str, known: tuple[str, ...]) -> str:
    close = difflib.get_close_matches(key, known, n=1, cutoff=0.5)
    hint = f"did you mean '{close[0]}'? " if close else ""
    return hint + "valid keys: " + ", ".join(known)


def _check_range(key: str, value: float, name: str | None = None) -> None:
    """Raise `ScenarioError` naming ``name`` (default ``key``) when ``value`` is outside
    ``BOUNDS[key]``."""
    lo, hi = BOUNDS[key]
    if lo <= value <= hi:
        return
    unit = f" {_UNITS[key]}" if _UNITS[key] else ""
    what = "each coordinate " if key == "coordinate_m" else ""
    raise ScenarioError(name or key, f"is {echo(value)}, outside the supported range",
                        f"{what}must lie in [{lo:g}, {hi:g}]{unit}")


def _as_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ScenarioError(name, f"must be a number, got {type(value).__name__} {echo(value)}")
    try:
        value = float(value)
    except OverflowError:  # an integer beyond the float range
        raise ScenarioError(name, f"is {echo(value)}, outside the supported range") from None
    if not math.isfinite(value):
        raise ScenarioError(name, f"must be finite, got {value!r}")
    return value


def _as_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        hint = ""
        if isinstance(value, float) and value.is_integer():
            hint = f"write {name} = {int(value)}"
        raise ScenarioError(name, f"must be an integer, got {type(value).__name__} "
                            f"{echo(value)}", hint)
    return int(value)


def _as_point(name: str, value: Any) -> Point:
    if isinstance(value, Mapping):
        keys = sorted(str(k) for k in value)
        hint = f"write {name} = [x, y]"
        if set(keys) == {"x", "y"}:
            hint = f"write {name} = [{echo(value['x'], 20)}, {echo(value['y'], 20)}]"
        raise ScenarioError(name, f"must be a point [x, y] in metres, got a table with keys "
                            f"{echo(keys)}", hint)
    if isinstance(value, str | bytes) or not hasattr(value, "__len__") or len(value) != 2:
        raise ScenarioError(name, f"must be a point [x, y] in metres, got {echo(value)}")
    return (_as_float(name, value[0]), _as_float(name, value[1]))
