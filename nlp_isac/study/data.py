"""The sweep's data model: what a Monte Carlo sweep computes (`SweepConfig`) and what it
found (`SweepData`, filled one `InstanceResult` at a time).

A sweep solves the schemes of `SweepConfig.schemes` by `SweepConfig.method` on every
instance (antenna number ``antennas[k]``, run ``r``); run ``r`` places the nodes at
`SweepConfig.positions` ``[r]`` (the same for every M and scheme, so the results are
paired). `SweepData` holds per (scheme, M, run) the verified rate, the status (`NOT_RUN`,
`INFEASIBLE_INPUT`, `ERROR` or a `nlp_isac.core.result.Status` value), the solve time,
iterations and message; an instance is finished when none of its entries is pending
(`PENDING_STATUSES`: a resumed sweep runs them again).

Two sweeps with equal configs compute the same numbers. `SweepConfig.validate` checks names
and ranges before anything runs; its messages name the config's fields, or the labels the
caller gives (the command line passes its flags). The file format: `nlp_isac.study.sweep_file`.
"""

from __future__ import annotations

import collections
import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nlp_isac import __version__
from nlp_isac.core.errors import ScenarioError, echo
from nlp_isac.core.result import Status
from nlp_isac.core.scenario import (
    MAX_NODES_PER_ROLE,
    PAPER_REGION_M,
    Region,
    Scenario,
    place_nodes,
    random_positions,
)
from nlp_isac.core.schemes import SCHEMES, default_schemes, scheme_spec
from nlp_isac.io import h5, provenance
from nlp_isac.methods import registry
from nlp_isac.planning.initial import check_size

__all__ = ["ERROR", "INFEASIBLE_INPUT", "NOT_RUN", "PAPER_ANTENNAS", "InstanceResult",
           "SweepConfig", "SweepData"]

#: Status of a sweep run that has not been solved yet.
NOT_RUN = "not_run"
#: Status of a sweep run whose thresholds no design can meet (rejected before solving).
INFEASIBLE_INPUT = "infeasible_input"
#: Status of a sweep run whose worker raised (retried on resume).
ERROR = "error"
#: Statuses that a resumed sweep runs again.
PENDING_STATUSES = frozenset({NOT_RUN, ERROR})
#: Most Monte Carlo runs of one sweep (its file holds S x K x runs entries).
MAX_RUNS = 100_000
#: Largest seed (stored as a 64-bit HDF5 attribute).
MAX_SEED = 2**63 - 1
#: Typical time of one sweep instance (four schemes, M = 4..18, one worker; docs/studies).
SECONDS_PER_INSTANCE = 5.0
#: The paper's antenna numbers M = 4, 6, ..., 18.
PAPER_ANTENNAS: tuple[int, ...] = tuple(range(4, 19, 2))
#: Every status a sweep run can have.
SWEEP_STATUSES = frozenset({NOT_RUN, INFEASIBLE_INPUT, ERROR} | {str(s) for s in Status})


def _all_schemes() -> tuple[str, ...]:
    return default_schemes()


@dataclass(frozen=True)
class SweepConfig:
    """What a sweep computes; two sweeps with equal configs produce the same file.

    Parameters
    ----------
    antennas : sequence of int
        Antenna numbers M (each >= 1, no repeats), e.g. `PAPER_ANTENNAS`.
    runs : int
        Monte Carlo runs R (node placements), >= 1.
    seed : int
        Seed (>= 0) of the node positions; run ``r`` uses its own stream, so the first runs of
        a longer sweep are those of a shorter one.
    schemes : sequence of str
        Scheme names of `nlp_isac.core.schemes.SCHEMES`.
    method : str
        A registered method (`nlp_isac.methods.api.methods`).
    base : Scenario
        Everything but the antennas and node positions (start/end, altitude, power, ...).
    options : mapping
        Nested solver options passed to every solve (JSON-serializable).
    region_m : ((float, float), (float, float))
        ``((x_min, x_max), (y_min, y_max))`` in metres; nodes are uniform in it.
    targets, eavesdroppers : int, optional
        Targets T and eavesdroppers J drawn per run (``--targets``, ``--eavesdroppers``);
        default those of ``base`` (the paper's one each). Per-node values of ``base``
        (``gamma_t``, ``gamma_e``, ``eavesdropper_error_m``) must be one value or one per
        node.
    """

    antennas: tuple[int, ...] = PAPER_ANTENNAS
    runs: int = 100
    seed: int = 0
    schemes: tuple[str, ...] = field(default_factory=_all_schemes)
    method: str = "ao"
    base: Scenario = field(default_factory=Scenario)
    options: Mapping[str, Any] = field(default_factory=dict)
    region_m: Region = PAPER_REGION_M
    targets: int | None = None
    eavesdroppers: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.base, Scenario):
            raise ScenarioError("base", f"must be a Scenario, got {type(self.base)}")
        object.__setattr__(self, "targets", _as_int(
            "targets", self.base.n_targets if self.targets is None else self.targets))
        object.__setattr__(self, "eavesdroppers", _as_int(
            "eavesdroppers",
            self.base.n_eavesdroppers if self.eavesdroppers is None else self.eavesdroppers))
        object.__setattr__(self, "antennas", tuple(_int_list("antennas", self.antennas)))
        object.__setattr__(self, "schemes", tuple(self.schemes))
        object.__setattr__(self, "runs", _as_int("runs", self.runs))
        object.__setattr__(self, "seed", _as_int("seed", self.seed))
        object.__setattr__(self, "method", str(self.method))
        object.__setattr__(self, "options", _canonical_options(self.options))
        object.__setattr__(self, "region_m", _as_region(self.region_m))

    def validate(self, labels: Mapping[str, str] | None = None) -> None:
        """Check names and ranges (no solver runs).

        Parameters
        ----------
        labels : mapping, optional
            How the messages name each field (``antennas``, ``runs``, ``seed``, ``targets``,
            ``eavesdroppers``, ``schemes``, ``method``); default the field's name. The
            command line passes its flags (``--runs``, ...).

        Raises
        ------
        ScenarioError
            Naming the field and the fix.
        """
        name = dict(labels or {})
        for key in ("antennas", "runs", "seed", "targets", "eavesdroppers", "schemes",
                    "method"):
            name.setdefault(key, key)
        self._check_ranges(name)
        self._check_nodes(name)
        for m in self.antennas:
            check_size(self.base.replace(antennas=m))
        self._check_schemes_and_method(name)

    def _check_ranges(self, name: Mapping[str, str]) -> None:
        """Antennas, runs and seed."""
        if not self.antennas:
            raise ScenarioError(name["antennas"], "is empty", "give e.g. 4,6,8")
        for m in self.antennas:
            if m < 1:
                raise ScenarioError(name["antennas"], f"contains {m}",
                                    "use at least 1 antenna")
        counts = collections.Counter(self.antennas)  # linear: a long list is no hang
        dup = sorted(m for m, c in counts.items() if c > 1)
        if dup:
            raise ScenarioError(name["antennas"], f"repeats {dup}", "give each M once")
        if self.runs < 1:
            raise ScenarioError(name["runs"], f"is {echo(self.runs)}", "use at least 1 run")
        if self.runs > MAX_RUNS:
            hours = self.runs * len(self.antennas) * SECONDS_PER_INSTANCE / 3600.0
            raise ScenarioError(name["runs"], f"is {echo(self.runs)}: {len(self.antennas)} x "
                                f"{self.runs} instances would take about {hours:.3g} h on one "
                                f"worker (~{SECONDS_PER_INSTANCE:g} s each)",
                                f"use at most {MAX_RUNS} runs")
        if not 0 <= self.seed <= MAX_SEED:
            raise ScenarioError(name["seed"], f"is {echo(self.seed)}",
                                f"use an integer from 0 to 2**63 - 1 = {MAX_SEED}")

    def _check_nodes(self, name: Mapping[str, str]) -> None:
        """Node counts per run, and the base's per-node values for them."""
        for key, count in (("targets", self.targets), ("eavesdroppers", self.eavesdroppers)):
            if not 1 <= count <= MAX_NODES_PER_ROLE:
                raise ScenarioError(name[key], f"is {echo(count)}",
                                    f"use 1 to {MAX_NODES_PER_ROLE} nodes per run")
        for value, key, count in (("gamma_t", "targets", self.targets),
                                  ("gamma_e", "eavesdroppers", self.eavesdroppers),
                                  ("eavesdropper_error_m", "eavesdroppers",
                                   self.eavesdroppers)):
            given = getattr(self.base, value)
            n = len(given) if isinstance(given, tuple) else 1
            if n not in (1, count):
                raise ScenarioError(name[key], f"is {count}, but the base scenario gives {n} "
                                    f"values of {value}",
                                    f"give one {value} (used for every node) or {count}")

    def _check_schemes_and_method(self, name: Mapping[str, str]) -> None:
        """Known schemes, once each; a registered method that applies to each of them, with
        valid options and the features every run needs."""
        # deferred: the whole method table registers every method (cvxpy, casadi), which
        # reading or writing a sweep file does not need
        from nlp_isac.methods import api

        if not self.schemes:
            raise ScenarioError(name["schemes"], "is empty",
                                "choose from " + ", ".join(SCHEMES))
        for scheme in self.schemes:
            scheme_spec(scheme)
        dup_s = sorted({s for s in self.schemes if self.schemes.count(s) > 1})
        if dup_s:
            raise ScenarioError(name["schemes"], f"repeats {dup_s}", "give each scheme once")
        table = api.methods()
        if self.method not in table:
            raise ScenarioError(name["method"], f"unknown method {echo(self.method)}",
                                "choose from " + ", ".join(table))
        registry.validate_options(self.method, self.options)
        for scheme in self.schemes:
            if scheme not in table[self.method].schemes:
                raise ScenarioError(name["method"], f"method {self.method!r} does not apply "
                                    f"to {scheme!r}", "applies to "
                                    + ", ".join(table[self.method].schemes))
        # every run has the same features (node counts, the base's disks and budget)
        first = self.scenario(0, 0, self.positions(runs=1))
        for scheme in self.schemes:
            registry.check_features(first, self.method, scheme)

    @property
    def options_json(self) -> str:
        """The options as canonical JSON (sorted keys)."""
        return json.dumps(self.options, sort_keys=True)

    @property
    def shape(self) -> tuple[int, int, int]:
        """(S, K, R): schemes, antenna numbers, runs."""
        return (len(self.schemes), len(self.antennas), self.runs)

    @property
    def roles(self) -> tuple[str, ...]:
        """Role of each node row (as `Scenario.roles`): user, targets, eavesdroppers."""
        return ("user",) + ("target",) * self.targets + ("eavesdropper",) * self.eavesdroppers

    def positions(self, runs: int | None = None) -> np.ndarray:
        """Node positions of every run (or of the first ``runs``), (R, 1 + T + J, 2) metres,
        rows as `roles` (the paper's (R, 3, 2) for one target and one eavesdropper)."""
        return random_positions(self.seed, self.runs if runs is None else runs,
                                self.region_m, targets=self.targets,
                                eavesdroppers=self.eavesdroppers)

    def scenario(self, k: int, r: int, positions: np.ndarray | None = None) -> Scenario:
        """The scenario of instance (antenna index ``k``, run ``r``)."""
        pos = self.positions() if positions is None else positions
        return place_nodes(self.base.replace(antennas=self.antennas[k]), pos[r],
                           targets=self.targets)



@dataclass(frozen=True)
class InstanceResult:
    """What a worker returns for one instance; arrays are per scheme, in task order.

    Attributes
    ----------
    k, r : int
        Antenna index and run index.
    rate_bps_hz : (S,) float
        Verified average secrecy rate, NaN when not verified or infeasible.
    status : tuple of str
    solve_time_s : (S,) float
    iterations : (S,) int
    message : tuple of str
    wall_time_s : float
        Wall time of the whole instance on the worker, seconds.
    """

    k: int
    r: int
    rate_bps_hz: np.ndarray
    status: tuple[str, ...]
    solve_time_s: np.ndarray
    iterations: np.ndarray
    message: tuple[str, ...]
    wall_time_s: float


@dataclass
class SweepData:
    """A sweep in memory: its config, positions and per-run outcomes.

    Attributes
    ----------
    config : SweepConfig
    positions_m : (R, 1 + T + J, 2) float
    rate_bps_hz, solve_time_s : (S, K, R) float
    status, message : (S, K, R) object (str)
    iterations : (S, K, R) int64
    instance_time_s : (K, R) float
    created_utc, modified_utc, nlp_isac_version : str
    created_provenance, last_provenance : dict or None
        The provenance records (`nlp_isac.io.provenance`) of the file's first and last write
        (None: unknown, a file written before they were kept); `write_sweep` keeps the
        first and sets the last.
    """

    config: SweepConfig
    positions_m: np.ndarray
    rate_bps_hz: np.ndarray
    status: np.ndarray
    solve_time_s: np.ndarray
    iterations: np.ndarray
    message: np.ndarray
    instance_time_s: np.ndarray
    created_utc: str = ""
    modified_utc: str = ""
    nlp_isac_version: str = ""
    created_provenance: dict[str, Any] | None = None
    last_provenance: dict[str, Any] | None = None

    @classmethod
    def empty(cls, config: SweepConfig) -> SweepData:
        """A sweep with nothing run yet."""
        shape = config.shape
        now = h5.utc_now()
        return cls(config, config.positions(), np.full(shape, np.nan),
                   np.full(shape, NOT_RUN, dtype=object), np.full(shape, np.nan),
                   np.full(shape, -1, dtype=np.int64), np.full(shape, "", dtype=object),
                   np.full(shape[1:], np.nan), now, now, __version__,
                   created_provenance=provenance.provenance())

    @property
    def antennas(self) -> np.ndarray:
        """(K,) antenna numbers."""
        return np.asarray(self.config.antennas)

    @property
    def schemes(self) -> tuple[str, ...]:
        return self.config.schemes

    def finished(self) -> np.ndarray:
        """(K, R) bool: instances that need no more work."""
        return ~np.any(np.isin(self.status, list(PENDING_STATUSES)), axis=0)

    def pending(self) -> list[tuple[int, int]]:
        """(k, r) of the instances still to run, run-major (all M of run 0 first)."""
        fin = self.finished()
        K, R = fin.shape
        return [(k, r) for r in range(R) for k in range(K) if not fin[k, r]]

    def record(self, res: InstanceResult) -> None:
        """Store one instance's outcome."""
        k, r = res.k, res.r
        self.rate_bps_hz[:, k, r] = res.rate_bps_hz
        self.status[:, k, r] = np.asarray(res.status, dtype=object)
        self.solve_time_s[:, k, r] = res.solve_time_s
        self.iterations[:, k, r] = res.iterations
        self.message[:, k, r] = np.asarray(res.message, dtype=object)
        self.instance_time_s[k, r] = res.wall_time_s

    def record_error(self, k: int, r: int, message: str) -> None:
        """Mark instance (k, r) as failed in the worker (it is retried on resume)."""
        self.rate_bps_hz[:, k, r] = np.nan
        self.status[:, k, r] = ERROR
        self.solve_time_s[:, k, r] = np.nan
        self.iterations[:, k, r] = -1
        self.message[:, k, r] = message
        self.instance_time_s[k, r] = np.nan

    def row_digest(self, k: int, r: int) -> str:
        """sha256 of instance (k, r): its inputs (the config, M, the run and its positions)
        and its values (every scheme's rate, status, time, iterations and message, the
        instance's time), floats as exact hex. Stored per row, checked on reading, so an
        edited value is refused."""
        cfg = self.config

        def exact(values: np.ndarray) -> list[str]:
            return [float(v).hex() for v in np.asarray(values, dtype=float).ravel()]

        row = {"seed": cfg.seed, "method": cfg.method, "options": cfg.options_json,
               "base": cfg.base.to_toml(), "region": exact(np.asarray(cfg.region_m)),
               "schemes": list(cfg.schemes), "antennas": int(cfg.antennas[k]), "run": int(r),
               "positions": exact(self.positions_m[r]),
               "rate": exact(self.rate_bps_hz[:, k, r]),
               "status": [str(v) for v in self.status[:, k, r]],
               "solve_time": exact(self.solve_time_s[:, k, r]),
               "iterations": [int(v) for v in self.iterations[:, k, r]],
               "message": [str(v) for v in self.message[:, k, r]],
               "instance_time": exact(self.instance_time_s[k:k + 1, r])}
        text = json.dumps(row, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()

    def row_digests(self) -> np.ndarray:
        """(K, R) object array of `row_digest`."""
        K, R = self.instance_time_s.shape
        return np.array([[self.row_digest(k, r) for r in range(R)] for k in range(K)],
                        dtype=object).reshape(K, R)

    def counts(self) -> dict[str, int]:
        """Number of (scheme, M, run) entries per status."""
        values, n = np.unique(self.status.astype(str), return_counts=True)
        return {str(v): int(c) for v, c in zip(values, n, strict=True)}



def _int_list(option: str, values: Sequence[Any]) -> list[int]:
    return [_as_int(option, v) for v in values]


def _as_int(option: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise ScenarioError(option, f"must be an integer, got {value!r}")
    return int(value)


def _as_region(region: Any) -> tuple[tuple[float, float], tuple[float, float]]:
    try:
        (x0, x1), (y0, y1) = region
        out = ((float(x0), float(x1)), (float(y0), float(y1)))
    except (TypeError, ValueError):
        raise ScenarioError("region_m", f"must be ((x_min, x_max), (y_min, y_max)), got "
                            f"{region!r}") from None
    if not all(math.isfinite(v) for pair in out for v in pair) or not (
            out[0][0] < out[0][1] and out[1][0] < out[1][1]):
        raise ScenarioError("region_m", f"is {out}", "use finite bounds with min < max")
    return out


def _canonical_options(options: Mapping[str, Any] | None) -> dict[str, Any]:
    try:
        return json.loads(json.dumps(dict(options or {}), sort_keys=True))
    except (TypeError, ValueError) as exc:
        raise ScenarioError("--options", f"must be JSON-serializable: {exc}") from exc

