"""The `Scenario`: geometry, radio and flight parameters of one design problem.

A frozen dataclass with SI units in the field names, validated on construction. Solver options
are kept out of it (they are passed to the solvers). The defaults are the paper's simulation
settings; `data/paper_default.toml` holds the same values.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from nlp_isac.errors import ScenarioError, echo

Point = tuple[float, float]

_POINT_FIELDS = ("start_m", "end_m", "user_m", "target_m", "eavesdropper_m")
_INT_FIELDS = ("slots", "antennas")
_POSITIVE_FIELDS = ("altitude_m", "duration_s", "v_max_m_s", "p_max_w", "gamma_t", "gamma_e")
_FLOAT_FIELDS = _POSITIVE_FIELDS + ("beta0_db", "noise_dbm")

#: Inclusive range of every numeric field (units as in the names; for the points: each
#: coordinate). Wide enough for any physical scenario, narrow enough that every derived
#: quantity (beta_0, sigma^2, the scaled thresholds) stays a normal float. Sizes are further
#: bounded by the memory/time estimate of `nlp_isac.initial.check_size`. README: "Input bounds".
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
}
_UNITS = {"coordinate_m": "m", "altitude_m": "m", "duration_s": "s", "v_max_m_s": "m/s",
          "p_max_w": "W", "beta0_db": "dB", "noise_dbm": "dBm", "gamma_t": "W/m^2",
          "gamma_e": "W/m^2", "slots": "", "antennas": ""}


@dataclass(frozen=True)
class Scenario:
    """One secure UAV-ISAC design problem (the paper's system model, Section II).

    Parameters
    ----------
    start_m, end_m : (float, float)
        Horizontal start and end points rho_I, rho_F of the UAV, metres (eq. (1)).
    user_m, target_m, eavesdropper_m : (float, float)
        Horizontal positions s_u, s_t, s_e of the ground nodes, metres.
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
    gamma_t, gamma_e : float
        Beampattern thresholds Gamma_t, Gamma_e (watts per square metre of distance):
        target floor ``zeta_t >= Gamma_t d_t^2`` (13c), eavesdropper cap
        ``zeta_e <= Gamma_e d_e^2`` (13d).
    """

    start_m: Point = (300.0, 400.0)
    end_m: Point = (300.0, 600.0)
    user_m: Point = (250.0, 520.0)
    target_m: Point = (250.0, 480.0)
    eavesdropper_m: Point = (350.0, 500.0)
    altitude_m: float = 200.0
    duration_s: float = 12.0
    slots: int = 24
    v_max_m_s: float = 25.0
    antennas: int = 4
    p_max_w: float = 1.0
    beta0_db: float = -60.0
    noise_dbm: float = -90.0
    gamma_t: float = 1e-6
    gamma_e: float = 1e-6

    def __post_init__(self) -> None:
        for name in _POINT_FIELDS:
            object.__setattr__(self, name, _as_point(name, getattr(self, name)))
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
        for name in _INT_FIELDS + _FLOAT_FIELDS:
            _check_range(name, getattr(self, name))
        for name in _POINT_FIELDS:
            for value in getattr(self, name):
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

    # ----------------------------------------------------------------- conversion
    def replace(self, **changes: Any) -> Scenario:
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The scenario as plain TOML-ready values (points as lists)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out

    def to_toml(self) -> str:
        """The full scenario as TOML text (every field, `repr`-exact floats)."""
        lines = []
        for key, value in self.to_dict().items():
            if isinstance(value, list):
                lines.append(f"{key} = [{_toml_float(value[0])}, {_toml_float(value[1])}]")
            elif isinstance(value, int):
                lines.append(f"{key} = {value}")
            else:
                lines.append(f"{key} = {_toml_float(value)}")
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


def random_positions(seed: int, runs: int, region_m: Region = PAPER_REGION_M) -> np.ndarray:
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

    Returns
    -------
    (runs, 3, 2) float
        Horizontal positions of the user, target and eavesdropper, metres.
    """
    out = np.empty((runs, 3, 2))
    for r in range(runs):
        out[r] = run_positions(seed, r, region_m)
    return out


def run_positions(seed: int, run: int, region_m: Region = PAPER_REGION_M, *,
                  redraw: int = 0) -> np.ndarray:
    """Positions of random scenario ``run`` of ``seed``, (3, 2) metres (user, target, eve).

    Drawn from ``SeedSequence(seed, spawn_key=(run,))``; ``redraw = j > 0`` draws the j-th
    replacement of that run from ``spawn_key=(run, j)`` (for studies that need scenarios whose
    thresholds can be met: they redraw a run that cannot).
    """
    key = (run,) if redraw == 0 else (run, redraw)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))
    (x0, x1), (y0, y1) = region_m
    u = rng.random((3, 2))
    return np.stack([x0 + (x1 - x0) * u[:, 0], y0 + (y1 - y0) * u[:, 1]], axis=-1)


def place_nodes(base: Scenario, positions: np.ndarray) -> Scenario:
    """``base`` with the user, target and eavesdropper at ``positions`` ((3, 2) metres)."""
    p = np.asarray(positions, dtype=float)
    return base.replace(user_m=(float(p[0, 0]), float(p[0, 1])),
                        target_m=(float(p[1, 0]), float(p[1, 1])),
                        eavesdropper_m=(float(p[2, 0]), float(p[2, 1])))


def random_scenario(seed: int, run: int, base: Scenario | None = None,
                    region_m: Region = PAPER_REGION_M, *, redraw: int = 0) -> Scenario:
    """Random scenario ``run`` of ``seed``: `run_positions` placed into ``base``.

    Parameters
    ----------
    seed, run : int
    base : Scenario, optional
        Everything but the node positions (default the paper's scenario).
    region_m : ((x_min, x_max), (y_min, y_max))
    redraw : int
        0 for the run itself (as in the sweep), j > 0 for its j-th replacement.
    """
    pos = run_positions(seed, run, region_m, redraw=redraw)
    return place_nodes(Scenario() if base is None else base, pos)


# --------------------------------------------------------------------- helpers
def _toml_float(x: float) -> str:
    text = repr(float(x))
    return text if ("e" in text or "." in text or "inf" in text or "nan" in text) else text + ".0"


def _suggest(key: str, known: tuple[str, ...]) -> str:
    import difflib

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
