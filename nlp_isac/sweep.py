"""Monte Carlo sweep over the antenna number M (the paper's Fig. "secrecy rate versus M").

One *instance* is one (M, run) pair: the node positions of run ``r`` (drawn from the seed,
the same for every M and scheme, so schemes and antenna numbers are compared on paired
instances) with ``M`` antennas; it solves every requested scheme in one go, so the relaxation
``no_sensing_security`` is warm-started from ``proposed`` (`nlp_isac.schemes.solve_schemes`).

Instances run on any `concurrent.futures.Executor`: in-process (`InProcessExecutor`, the
default), a local process pool (`local_process_pool`, one BLAS thread per worker), or a Dask
cluster (`dask_executor`, a scheduler address or a `LocalCluster`).

Storage and resume
------------------
Only the driver writes the file. The driver keeps the whole sweep in memory (a few hundred
kilobytes at paper scale) and, after **every** finished instance, rewrites the file
atomically (`nlp_isac.storage.atomic_h5`: temporary file, fsync, `os.replace`). We chose the
atomic rewrite over appending slices in ``"a"`` mode because HDF5 has no journal: a process
killed while h5py updates a file in place can leave its metadata inconsistent and the whole
file unreadable, whereas a rename is all-or-nothing. So a kill between instances loses
nothing finished, a kill during a write leaves the previous complete file, and at most the
instances in flight are lost. The rewrite costs milliseconds per instance against seconds to
minutes of solving. A lock file ``.<name>.lock`` (POSIX ``flock``) stops two drivers from
writing the same file.

Running the same sweep again with an existing ``out`` skips the finished runs (status other
than ``not_run`` or ``error``) if the file holds the same settings (seed, antennas, runs,
schemes, method, options, base scenario, region and positions); with other settings it is an
error naming the differences.

File layout (format ``"nlp_isac-sweep"``, version 1)::

    /                          attrs: format, format_version, nlp_isac_version, created_utc,
                                      modified_utc
    /sweep                     attrs: seed, method, runs, nlp_isac_version, options_json,
                                      base_scenario_toml, region_m (2, 2)
    /sweep/antennas            (K,)       int64
    /sweep/schemes             (S,)       str
    /sweep/positions_m         (R, 3, 2)  float64   user, target, eavesdropper (x, y) in m
    /sweep/avg_secrecy_rate_bps_hz (S, K, R) float64 NaN when not run / not verified
    /sweep/status              (S, K, R)  str       "not_run", "infeasible_input", "error",
                                                    or a `nlp_isac.result.Status` value
    /sweep/solve_time_s        (S, K, R)  float64   NaN when not run
    /sweep/iterations          (S, K, R)  int64     -1 when not run
    /sweep/message             (S, K, R)  str       why a run failed or was infeasible
    /sweep/instance_time_s     (K, R)     float64   wall time of the whole instance (all
                                                    schemes, on the worker), NaN when not run
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import json
import math
import multiprocessing
import os
import re
import shutil
import signal
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TextIO

import h5py
import numpy as np

from nlp_isac import schemes as schemes_mod
from nlp_isac import storage
from nlp_isac.errors import ResultsFileError, ScenarioError
from nlp_isac.scenario import Scenario

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "PAPER_ANTENNAS",
    "PAPER_REGION_M",
    "Check",
    "InProcessExecutor",
    "InstanceResult",
    "InstanceTask",
    "SweepConfig",
    "SweepData",
    "dask_executor",
    "draw_positions",
    "floor_checks",
    "local_process_pool",
    "read_sweep",
    "run_sweep",
    "solve_instance",
    "summarize",
    "timing_table",
    "write_sweep",
]

#: Root ``format`` attribute of a sweep file.
FORMAT = "nlp_isac-sweep"
#: Root ``format_version`` attribute written by this module.
FORMAT_VERSION = 1
#: The paper's antenna numbers M = 4, 6, ..., 18.
PAPER_ANTENNAS: tuple[int, ...] = tuple(range(4, 19, 2))
#: The paper's node region [200, 400] x [400, 600] m, as ((x_min, x_max), (y_min, y_max)).
PAPER_REGION_M: tuple[tuple[float, float], tuple[float, float]] = ((200.0, 400.0),
                                                                   (400.0, 600.0))
#: Status of a run that has not been solved yet.
NOT_RUN = "not_run"
#: Status of a run whose thresholds no design can meet (rejected before solving).
INFEASIBLE_INPUT = "infeasible_input"
#: Status of a run whose worker raised (retried on resume).
ERROR = "error"
#: Statuses that a resumed sweep runs again.
PENDING_STATUSES = frozenset({NOT_RUN, ERROR})
#: Thread-count variables set to 1 in local workers.
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
              "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")

_NODES = ("user", "target", "eavesdropper")
_STR = h5py.string_dtype(encoding="utf-8")


# =========================================================================== configuration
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
        Scheme names of `nlp_isac.schemes.SCHEMES`.
    method : str
        A registered method (`nlp_isac.schemes.methods`).
    base : Scenario
        Everything but the antennas and node positions (start/end, altitude, power, ...).
    options : mapping
        Nested solver options passed to every solve (JSON-serializable).
    region_m : ((float, float), (float, float))
        ``((x_min, x_max), (y_min, y_max))`` in metres; nodes are uniform in it.
    """

    antennas: tuple[int, ...] = PAPER_ANTENNAS
    runs: int = 100
    seed: int = 0
    schemes: tuple[str, ...] = tuple(schemes_mod.SCHEMES)
    method: str = "ao"
    base: Scenario = field(default_factory=Scenario)
    options: Mapping[str, Any] = field(default_factory=dict)
    region_m: tuple[tuple[float, float], tuple[float, float]] = PAPER_REGION_M

    def __post_init__(self) -> None:
        object.__setattr__(self, "antennas", tuple(_int_list("--antennas", self.antennas)))
        object.__setattr__(self, "schemes", tuple(self.schemes))
        object.__setattr__(self, "runs", _as_int("--runs", self.runs))
        object.__setattr__(self, "seed", _as_int("--seed", self.seed))
        object.__setattr__(self, "method", str(self.method))
        object.__setattr__(self, "options", _canonical_options(self.options))
        object.__setattr__(self, "region_m", _as_region(self.region_m))
        if not isinstance(self.base, Scenario):
            raise ScenarioError("--scenario", f"must be a Scenario, got {type(self.base)}")

    def validate(self) -> None:
        """Check names and ranges (no solver runs).

        Raises
        ------
        ScenarioError
            Naming the option (``--antennas``, ``--runs``, ``--seed``, ``--schemes``,
            ``--method``) and the fix.
        """
        if not self.antennas:
            raise ScenarioError("--antennas", "is empty", "give e.g. 4,6,8")
        for m in self.antennas:
            if m < 1:
                raise ScenarioError("--antennas", f"contains {m}", "use at least 1 antenna")
        dup = sorted({m for m in self.antennas if self.antennas.count(m) > 1})
        if dup:
            raise ScenarioError("--antennas", f"repeats {dup}", "give each M once")
        if self.runs < 1:
            raise ScenarioError("--runs", f"is {self.runs}", "use at least 1 run")
        if self.seed < 0:
            raise ScenarioError("--seed", f"is {self.seed}", "use a non-negative integer")
        if not self.schemes:
            raise ScenarioError("--schemes", "is empty",
                                "choose from " + ", ".join(schemes_mod.SCHEMES))
        for name in self.schemes:
            schemes_mod.scheme_spec(name)
        dup_s = sorted({s for s in self.schemes if self.schemes.count(s) > 1})
        if dup_s:
            raise ScenarioError("--schemes", f"repeats {dup_s}", "give each scheme once")
        table = schemes_mod.methods()
        if self.method not in table:
            raise ScenarioError("--method", f"unknown method {self.method!r}",
                                "choose from " + ", ".join(table))
        for name in self.schemes:
            if name not in table[self.method].schemes:
                raise ScenarioError("--method", f"method {self.method!r} does not apply to "
                                    f"{name!r}", "applies to "
                                    + ", ".join(table[self.method].schemes))

    @property
    def options_json(self) -> str:
        """The options as canonical JSON (sorted keys)."""
        return json.dumps(self.options, sort_keys=True)

    @property
    def shape(self) -> tuple[int, int, int]:
        """(S, K, R): schemes, antenna numbers, runs."""
        return (len(self.schemes), len(self.antennas), self.runs)

    def positions(self) -> np.ndarray:
        """Node positions of every run, (R, 3, 2) metres (user, target, eavesdropper)."""
        return draw_positions(self.seed, self.runs, self.region_m)

    def scenario(self, k: int, r: int, positions: np.ndarray | None = None) -> Scenario:
        """The scenario of instance (antenna index ``k``, run ``r``)."""
        pos = self.positions() if positions is None else positions
        p = pos[r]
        return self.base.replace(antennas=self.antennas[k],
                                 user_m=(float(p[0, 0]), float(p[0, 1])),
                                 target_m=(float(p[1, 0]), float(p[1, 1])),
                                 eavesdropper_m=(float(p[2, 0]), float(p[2, 1])))


def draw_positions(seed: int, runs: int,
                   region_m: tuple[tuple[float, float], tuple[float, float]] = PAPER_REGION_M
                   ) -> np.ndarray:
    """Uniform node positions for ``runs`` Monte Carlo runs.

    Run ``r`` draws from ``SeedSequence(seed, spawn_key=(r,))``, so positions do not depend on
    ``runs`` (the first 20 runs of a 100-run sweep are those of a 20-run sweep).

    Parameters
    ----------
    seed : int
        Non-negative seed.
    runs : int
    region_m : ((x_min, x_max), (y_min, y_max))
        Metres.

    Returns
    -------
    (runs, 3, 2) float
        Horizontal positions of the user, target and eavesdropper, metres.
    """
    (x0, x1), (y0, y1) = region_m
    out = np.empty((runs, 3, 2))
    for r in range(runs):
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(r,)))
        u = rng.random((3, 2))
        out[r, :, 0] = x0 + (x1 - x0) * u[:, 0]
        out[r, :, 1] = y0 + (y1 - y0) * u[:, 1]
    return out


# =========================================================================== one instance
@dataclass(frozen=True)
class InstanceTask:
    """One (M, run) instance, as sent to a worker (picklable)."""

    k: int
    r: int
    scenario: Scenario
    schemes: tuple[str, ...]
    method: str
    options: Mapping[str, Any]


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


def solve_instance(task: InstanceTask) -> InstanceResult:
    """Solve every scheme of one instance (runs on a worker).

    Each scheme's thresholds are checked first (`nlp_isac.schemes.check_inputs`); a scheme
    that no design can satisfy gets status ``"infeasible_input"`` and NaN instead of an
    exception, and the others are still solved. As in `nlp_isac.schemes.solve_schemes`,
    ``proposed`` runs first and its verified design warm-starts ``no_sensing_security`` (the
    inputs are checked once, not again by ``solve_schemes``: at M = 18 a check costs ~0.4 s
    per scheme).
    """
    t0 = time.perf_counter()
    sc, method = task.scenario, task.method
    status: dict[str, str] = {}
    message: dict[str, str] = {}
    feasible = []
    for name in task.schemes:
        try:
            schemes_mod.check_inputs(sc, [name], method)
            feasible.append(name)
        except ScenarioError as exc:
            status[name], message[name] = INFEASIBLE_INPUT, str(exc)
    results: dict[str, Any] = {}
    for name in sorted(feasible, key=lambda s: s != "proposed"):
        warm = None
        prop = results.get("proposed")
        if name == "no_sensing_security" and prop is not None and prop.verified:
            warm = prop
        try:
            results[name] = schemes_mod.solve(sc, name, method, options=dict(task.options),
                                              warm_start=warm, check=False)
        except ScenarioError as exc:  # raised inside a solve (e.g. no initial path)
            status[name], message[name] = INFEASIBLE_INPUT, str(exc)
    n = len(task.schemes)
    rate = np.full(n, np.nan)
    times = np.full(n, np.nan)
    iters = np.full(n, -1, dtype=np.int64)
    for i, name in enumerate(task.schemes):
        res = results.get(name)
        if res is None:
            continue
        status[name] = str(res.status)
        message[name] = "" if res.verified else str(res.message)
        rate[i] = res.objective if res.verified else np.nan
        times[i] = res.solve_time_s
        iters[i] = res.iterations
    return InstanceResult(task.k, task.r, rate, tuple(status[s] for s in task.schemes), times,
                          iters, tuple(message.get(s, "") for s in task.schemes),
                          time.perf_counter() - t0)


# =========================================================================== sweep data
@dataclass
class SweepData:
    """A sweep in memory: its config, positions and per-run outcomes.

    Attributes
    ----------
    config : SweepConfig
    positions_m : (R, 3, 2) float
    rate_bps_hz, solve_time_s : (S, K, R) float
    status, message : (S, K, R) object (str)
    iterations : (S, K, R) int64
    instance_time_s : (K, R) float
    created_utc, modified_utc, nlp_isac_version : str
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

    @classmethod
    def empty(cls, config: SweepConfig) -> SweepData:
        """A sweep with nothing run yet."""
        from nlp_isac import __version__

        shape = config.shape
        now = _utc_now()
        return cls(config, config.positions(), np.full(shape, np.nan),
                   np.full(shape, NOT_RUN, dtype=object), np.full(shape, np.nan),
                   np.full(shape, -1, dtype=np.int64), np.full(shape, "", dtype=object),
                   np.full(shape[1:], np.nan), now, now, __version__)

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

    def counts(self) -> dict[str, int]:
        """Number of (scheme, M, run) entries per status."""
        values, n = np.unique(self.status.astype(str), return_counts=True)
        return {str(v): int(c) for v, c in zip(values, n, strict=True)}


def summarize(data: SweepData, *, paired: bool = False, level: float = 0.95
              ) -> dict[str, np.ndarray]:
    """Mean average secrecy rate per scheme and M with a confidence interval.

    Parameters
    ----------
    data : SweepData
    paired : bool
        Use, for each M, only the runs where every scheme has a verified rate (a paired
        comparison); otherwise each scheme uses all its verified runs.
    level : float
        Confidence level of the Student-t interval of the mean.

    Returns
    -------
    dict
        ``mean``, ``half_width`` (the interval is mean +- half_width), ``std``, ``n`` (number of
        runs used), each (S, K); NaN where no run is available.
    """
    from scipy import stats

    x = np.array(data.rate_bps_hz, dtype=float)
    if paired:
        ok = np.all(np.isfinite(x), axis=0, keepdims=True)
        x = np.where(ok, x, np.nan)
    n = np.sum(np.isfinite(x), axis=-1)
    S, K = n.shape
    mean = np.full((S, K), np.nan)
    std = np.full((S, K), np.nan)
    half = np.full((S, K), np.nan)
    for s in range(S):
        for k in range(K):
            v = x[s, k][np.isfinite(x[s, k])]
            if v.size == 0:
                continue
            mean[s, k] = v.mean()
            if v.size > 1:
                std[s, k] = v.std(ddof=1)
                t = stats.t.ppf(0.5 + level / 2.0, v.size - 1)
                half[s, k] = t * std[s, k] / math.sqrt(v.size)
            else:
                std[s, k] = half[s, k] = 0.0
    return {"mean": mean, "half_width": half, "std": std, "n": n}


# =========================================================================== file I/O
def write_sweep(path: str | os.PathLike[str], data: SweepData) -> Path:
    """Write a sweep file atomically (see the module docstring for the layout).

    Raises
    ------
    ResultsFileError
        If the file cannot be written.
    """
    target = Path(path)
    cfg = data.config
    data.modified_utc = _utc_now()
    with storage.atomic_h5(target) as f:
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = np.int64(FORMAT_VERSION)
        f.attrs["nlp_isac_version"] = data.nlp_isac_version
        f.attrs["created_utc"] = data.created_utc
        f.attrs["modified_utc"] = data.modified_utc
        g = f.create_group("sweep")
        g.attrs["seed"] = np.int64(cfg.seed)
        g.attrs["method"] = cfg.method
        g.attrs["runs"] = np.int64(cfg.runs)
        g.attrs["nlp_isac_version"] = data.nlp_isac_version
        g.attrs["options_json"] = cfg.options_json
        g.attrs["base_scenario_toml"] = cfg.base.to_toml()
        g.attrs["region_m"] = np.asarray(cfg.region_m, dtype=np.float64)
        g.create_dataset("antennas", data=np.asarray(cfg.antennas, dtype=np.int64))
        g.create_dataset("schemes", data=np.asarray(cfg.schemes, dtype=object), dtype=_STR)
        g.create_dataset("positions_m", data=np.asarray(data.positions_m, dtype=np.float64))
        g.create_dataset("avg_secrecy_rate_bps_hz",
                         data=np.asarray(data.rate_bps_hz, dtype=np.float64))
        g.create_dataset("status", data=data.status.astype(object), dtype=_STR)
        g.create_dataset("solve_time_s", data=np.asarray(data.solve_time_s, dtype=np.float64))
        g.create_dataset("iterations", data=np.asarray(data.iterations, dtype=np.int64))
        g.create_dataset("message", data=data.message.astype(object), dtype=_STR)
        g.create_dataset("instance_time_s",
                         data=np.asarray(data.instance_time_s, dtype=np.float64))
        g["positions_m"].attrs["nodes"] = ",".join(_NODES)
    return target


def read_sweep(path: str | os.PathLike[str]) -> SweepData:
    """Read a sweep file, checking its format and layout.

    Raises
    ------
    ResultsFileError
        If the file is missing, not HDF5, corrupt, of another format (e.g. a results file) or
        has an unexpected layout; the message names the file and the problem.
    """
    p = Path(path)
    with storage.open_results_file(p, FORMAT) as f:
        try:
            return _read_sweep_from(p, f)
        except ResultsFileError:
            raise
        except (OSError, RuntimeError, KeyError, TypeError, ValueError) as exc:
            raise ResultsFileError(f"{p}: corrupt or unreadable sweep file ({exc})") from exc


def _read_sweep_from(p: Path, f: h5py.File) -> SweepData:
    if "sweep" not in f or not isinstance(f["sweep"], h5py.Group):
        raise ResultsFileError(f"{p}: unexpected layout, group /sweep is missing")
    g = f["sweep"]
    for name in ("seed", "method", "runs", "options_json", "base_scenario_toml", "region_m"):
        if name not in g.attrs:
            raise ResultsFileError(f"{p}: unexpected layout, /sweep lacks attribute {name!r}")

    def ds(name: str, ndim: int) -> np.ndarray:
        if name not in g or not isinstance(g[name], h5py.Dataset):
            raise ResultsFileError(f"{p}: unexpected layout, dataset /sweep/{name} is missing")
        arr = g[name][()]
        if np.ndim(arr) != ndim:
            raise ResultsFileError(f"{p}: /sweep/{name} has {np.ndim(arr)} dimensions, "
                                   f"expected {ndim}")
        return arr

    antennas = ds("antennas", 1)
    schemes = tuple(storage.attr_str(s) for s in ds("schemes", 1))
    try:
        base = Scenario.from_toml_text(storage.attr_str(g.attrs["base_scenario_toml"]),
                                       source=f"{p}:/sweep/base_scenario_toml")
        options = json.loads(storage.attr_str(g.attrs["options_json"]))
        cfg = SweepConfig(antennas=tuple(int(m) for m in antennas), runs=int(g.attrs["runs"]),
                          seed=int(g.attrs["seed"]), schemes=schemes,
                          method=storage.attr_str(g.attrs["method"]), base=base, options=options,
                          region_m=np.asarray(g.attrs["region_m"], dtype=float).tolist())
    except (ScenarioError, json.JSONDecodeError) as exc:
        raise ResultsFileError(f"{p}: invalid sweep settings ({exc})") from exc
    S, K, R = cfg.shape
    data = SweepData(
        config=cfg,
        positions_m=ds("positions_m", 3).astype(float),
        rate_bps_hz=ds("avg_secrecy_rate_bps_hz", 3).astype(float),
        status=np.vectorize(storage.attr_str, otypes=[object])(ds("status", 3)),
        solve_time_s=ds("solve_time_s", 3).astype(float),
        iterations=ds("iterations", 3).astype(np.int64),
        message=np.vectorize(storage.attr_str, otypes=[object])(ds("message", 3)),
        instance_time_s=ds("instance_time_s", 2).astype(float),
        created_utc=storage.attr_str(f.attrs.get("created_utc", "")),
        modified_utc=storage.attr_str(f.attrs.get("modified_utc", "")),
        nlp_isac_version=storage.attr_str(g.attrs.get("nlp_isac_version",
                                             f.attrs.get("nlp_isac_version", ""))),
    )
    expect = {"positions_m": (R, 3, 2), "avg_secrecy_rate_bps_hz": (S, K, R),
              "status": (S, K, R), "solve_time_s": (S, K, R), "iterations": (S, K, R),
              "message": (S, K, R), "instance_time_s": (K, R)}
    got = {"positions_m": data.positions_m, "avg_secrecy_rate_bps_hz": data.rate_bps_hz,
           "status": data.status, "solve_time_s": data.solve_time_s,
           "iterations": data.iterations, "message": data.message,
           "instance_time_s": data.instance_time_s}
    for name, shape in expect.items():
        if got[name].shape != shape:
            raise ResultsFileError(f"{p}: /sweep/{name} has shape {got[name].shape}, expected "
                                   f"{shape} (schemes x antennas x runs)")
    return data


def _compare(p: Path, have: SweepData, want: SweepConfig, positions: np.ndarray) -> None:
    """Raise when an existing sweep file holds other settings than those asked for."""
    a = have.config
    diffs = []
    for name in ("seed", "antennas", "runs", "schemes", "method", "region_m"):
        va, vb = getattr(a, name), getattr(want, name)
        if va != vb:
            diffs.append(f"{name}: file has {_show(va)}, asked {_show(vb)}")
    if a.options_json != want.options_json:
        diffs.append(f"options: file has {a.options_json}, asked {want.options_json}")
    if a.base != want.base:
        diffs.append("base scenario: " + storage.scenario_diff(a.base, want.base,
                                                                ("file has", "asked")))
    if not diffs and not np.array_equal(have.positions_m, positions):
        diffs.append("node positions differ (drawn by another numpy version?)")
    if diffs:
        raise ResultsFileError(
            f"{p} holds a different sweep ({'; '.join(diffs)}); use another --out or delete "
            "the file to start over")


# =========================================================================== executors
class InProcessExecutor(cf.Executor):
    """Runs each task in the calling thread when it is submitted (no parallelism)."""

    _max_workers = 1

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> cf.Future:
        fut: cf.Future = cf.Future()
        fut.set_running_or_notify_cancel()
        try:
            fut.set_result(fn(*args, **kwargs))
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as exc:  # noqa: BLE001 - reported through the future
            fut.set_exception(exc)
        return fut


def _init_worker() -> None:
    """Process-pool initializer: one BLAS/OpenMP thread, SIGINT left to the driver."""
    for name in THREAD_ENV:
        os.environ[name] = "1"
    with contextlib.suppress(ImportError):
        import threadpoolctl  # optional; limits BLAS already loaded in this process

        threadpoolctl.threadpool_limits(1)
    with contextlib.suppress(ValueError, OSError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def _thread_env() -> Iterator[None]:
    """Set the thread-count variables to 1 for child processes started meanwhile."""
    saved = {name: os.environ.get(name) for name in THREAD_ENV}
    os.environ.update({name: "1" for name in THREAD_ENV})
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


@contextlib.contextmanager
def local_process_pool(workers: int) -> Iterator[cf.ProcessPoolExecutor]:
    """A process pool of ``workers`` fresh ('spawn') processes with one BLAS thread each.

    The thread variables (``OMP_NUM_THREADS`` ...) are set in this process's environment while
    the pool lives, so every worker starts with them before it imports numpy; the initializer
    also sets them (and uses threadpoolctl when installed). On exit (also on Ctrl-C) queued
    tasks are cancelled and the workers are terminated.

    Raises
    ------
    ScenarioError
        If ``workers < 1``.
    """
    if workers < 1:
        raise ScenarioError("--workers", f"is {workers}", "use at least 1 worker")
    ctx = multiprocessing.get_context("spawn")
    with _thread_env():
        pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                      initializer=_init_worker)
        clean = False
        try:
            yield pool
            clean = True
        finally:
            if clean:
                pool.shutdown(wait=True)
            else:
                _terminate_pool(pool)


def _terminate_pool(pool: cf.ProcessPoolExecutor) -> None:
    procs = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.terminate()
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.join(timeout=5)


@contextlib.contextmanager
def dask_executor(address: str | None = None, workers: int = 2) -> Iterator[cf.Executor]:
    """A `concurrent.futures.Executor` on a Dask distributed cluster.

    Parameters
    ----------
    address : str or None
        Scheduler address (``tcp://host:8786``); None or ``"local"`` starts a `LocalCluster` of
        ``workers`` processes with one thread each (Dask's nanny sets ``OMP_NUM_THREADS=1``
        etc. in its workers). Remote workers need ``nlp_isac`` installed.
    workers : int
        Workers of the local cluster.

    Raises
    ------
    ScenarioError
        If ``dask[distributed]`` is not installed (``pip install nlp_isac[dask]``) or the
        scheduler cannot be reached.
    """
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise ScenarioError("--scheduler", "needs dask[distributed]",
                            "pip install 'nlp_isac[dask]'") from exc
    cluster = None
    if address in (None, "", "local"):
        if workers < 1:
            raise ScenarioError("--workers", f"is {workers}", "use at least 1 worker")
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    else:
        try:
            client = Client(address, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise ScenarioError("--scheduler", f"cannot connect to {address}: {exc}",
                                "check the address and that the scheduler runs") from exc
    executor = client.get_executor()
    clean = False
    try:
        yield executor
        clean = True
    finally:
        with contextlib.suppress(Exception):
            executor.shutdown(wait=clean)
        with contextlib.suppress(Exception):
            client.close()
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close()


def _window(executor: cf.Executor, pending: int) -> int:
    """How many instances to keep submitted at once."""
    n = getattr(executor, "_max_workers", None)
    if isinstance(n, int) and n > 0:
        return 1 if isinstance(executor, InProcessExecutor) else 2 * n
    return max(pending, 1)  # e.g. Dask: let the scheduler hold the queue


# =========================================================================== progress
class Progress:
    """Progress of a sweep: a one-line bar on a terminal, plain log lines otherwise.

    Parameters
    ----------
    total : int
        Instances in the sweep.
    done : int
        Instances already finished before this session (resumed).
    stream : text stream
        Default ``sys.stderr``.
    bar : bool or None
        Force the bar on or off; None shows it when ``stream`` is a TTY.
    """

    def __init__(self, total: int, done: int = 0, stream: TextIO | None = None,
                 bar: bool | None = None) -> None:
        self.total = total
        self.done = done
        self.start_done = done
        self.stream = stream if stream is not None else sys.stderr
        isatty = getattr(self.stream, "isatty", lambda: False)
        self.bar = bool(isatty()) if bar is None else bar
        self.t0 = time.monotonic()
        self._open = False

    def eta_s(self) -> float:
        """Seconds left at this session's throughput (NaN before the first instance)."""
        n = self.done - self.start_done
        if n <= 0:
            return float("nan")
        return (time.monotonic() - self.t0) / n * (self.total - self.done)

    def message(self, text: str) -> None:
        """Print a line (above the bar on a terminal)."""
        if self._open:
            self.stream.write("\r\x1b[2K")
        self.stream.write(text + "\n")
        self.stream.flush()
        if self._open:
            self._draw("")

    def update(self, info: str) -> None:
        """One more instance finished; ``info`` describes it."""
        self.done += 1
        if self.bar:
            self._draw(info)
        else:
            self.stream.write(f"sweep: {self.done}/{self.total} done, {info}, "
                              f"elapsed {_hms(time.monotonic() - self.t0)}, "
                              f"ETA {_hms(self.eta_s())}\n")
            self.stream.flush()

    def start(self) -> None:
        if self.bar:
            self._draw("starting")
        else:
            self.stream.write(f"sweep: {self.done}/{self.total} instances done, "
                              f"{self.total - self.done} to run\n")
            self.stream.flush()

    def close(self) -> None:
        if self._open:
            self.stream.write("\n")
            self.stream.flush()
            self._open = False

    def _draw(self, info: str) -> None:
        width = shutil.get_terminal_size((100, 20)).columns
        frac = self.done / self.total if self.total else 1.0
        tail = (f" {self.done}/{self.total} {100 * frac:3.0f}% "
                f"{_hms(time.monotonic() - self.t0)} ETA {_hms(self.eta_s())}")
        if info:
            tail += f"  {info}"
        cells = max(10, min(40, width - len(tail) - 3))
        full = int(round(frac * cells))
        line = "[" + "#" * full + "." * (cells - full) + "]" + tail
        self.stream.write("\r\x1b[2K" + line[: max(width - 1, 20)])
        self.stream.flush()
        self._open = True


def _hms(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "--"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else (f"{m}m{s:02d}s" if m else f"{s}s")


# =========================================================================== driver
def run_sweep(config: SweepConfig, out: str | os.PathLike[str], *,
              executor: cf.Executor | None = None, max_in_flight: int | None = None,
              progress: Progress | bool | None = None,
              on_commit: Callable[[SweepData, InstanceResult | None], None] | None = None
              ) -> SweepData:
    """Run (or resume) a sweep, committing every finished instance to ``out`` at once.

    Parameters
    ----------
    config : SweepConfig
    out : path-like
        Sweep file. If it exists with the same settings, its finished runs are kept and only
        the others are run.
    executor : concurrent.futures.Executor, optional
        Where instances run; default `InProcessExecutor`. The caller owns (and shuts down) it.
    max_in_flight : int, optional
        Instances submitted at once; default 2 per worker of a pool (all for Dask).
    progress : Progress, bool or None
        A `Progress`; True/None for the default on stderr (bar on a TTY, log lines
        otherwise); False for silence.
    on_commit : callable, optional
        Called as ``on_commit(data, result)`` after each commit (for tests and callers).

    Returns
    -------
    SweepData
        The sweep as stored in ``out``.

    Raises
    ------
    ScenarioError
        For bad settings (before anything runs).
    ResultsFileError
        If ``out`` is not a sweep file, is corrupt, holds other settings, is locked by another
        sweep, or cannot be written.
    KeyboardInterrupt
        Re-raised after cancelling queued instances; everything finished is in ``out``.
    """
    config.validate()
    target = Path(out)
    if target.is_dir():
        raise ResultsFileError(f"cannot write {target}: it is a directory")
    if not target.parent.is_dir():
        raise ResultsFileError(f"cannot write {target}: folder {target.parent} does not exist")
    with _lock(target):
        _remove_stale_temps(target)
        positions = config.positions()
        if target.exists():
            data = read_sweep(target)
            _compare(target, data, config, positions)
        else:
            data = SweepData.empty(config)
            write_sweep(target, data)
        pending = data.pending()
        K, R = len(config.antennas), config.runs
        if progress is False:
            prog = None
        elif isinstance(progress, Progress):
            prog = progress
        else:
            prog = Progress(K * R, K * R - len(pending))
        if not pending:
            if prog:
                prog.message(f"sweep: all {K * R} instances of {target} are already done")
            return data
        if prog:
            prog.start()
        own = executor is None
        ex = InProcessExecutor() if own else executor
        window = max_in_flight or _window(ex, len(pending))
        todo = list(pending)
        running: dict[cf.Future, tuple[int, int]] = {}
        try:
            while todo or running:
                while todo and len(running) < window:
                    k, r = todo.pop(0)
                    task = InstanceTask(k, r, config.scenario(k, r, positions), config.schemes,
                                        config.method, config.options)
                    running[ex.submit(solve_instance, task)] = (k, r)
                done, _ = cf.wait(list(running), return_when=cf.FIRST_COMPLETED)
                for fut in done:
                    k, r = running.pop(fut)
                    res = _outcome(fut, k, r)
                    if res is None:
                        data.record_error(k, r, _error_text(fut))
                        if prog:
                            prog.message(f"sweep: M={config.antennas[k]} run {r} failed in "
                                         f"the worker: {_error_text(fut)} (retried on resume)")
                    else:
                        data.record(res)
                    write_sweep(target, data)
                    if on_commit:
                        on_commit(data, res)
                    if prog:
                        prog.update(_describe(config, k, r, res))
        except BaseException:
            for fut in running:
                fut.cancel()
            if prog:
                prog.close()
                fin = int(data.finished().sum())
                prog.message(f"sweep: stopped; {fin}/{K * R} instances are stored in {target} "
                             "(run the same command to resume)")
            raise
        if prog:
            prog.close()
        return data


def _outcome(fut: cf.Future, k: int, r: int) -> InstanceResult | None:
    """The worker's result, None when it raised; a broken pool aborts the sweep."""
    try:
        return fut.result()
    except (cf.BrokenExecutor, cf.CancelledError):
        raise
    except Exception:  # a bug or a lost worker: record and go on
        return None


def _error_text(fut: cf.Future) -> str:
    exc = fut.exception()
    return f"{type(exc).__name__}: {exc}".splitlines()[0][:300]


def _describe(cfg: SweepConfig, k: int, r: int, res: InstanceResult | None) -> str:
    head = f"M={cfg.antennas[k]} run {r}"
    if res is None:
        return head + " error"
    short = {"proposed": "prop", "no_sensing_security": "nss", "straight_flight": "sf",
             "mrt": "mrt"}
    parts = []
    for name, v, st in zip(cfg.schemes, res.rate_bps_hz, res.status, strict=True):
        parts.append(f"{short.get(name, name)} {v:.2f}" if np.isfinite(v)
                     else f"{short.get(name, name)} {st}")
    return f"{head} ({res.wall_time_s:.0f}s): " + " ".join(parts)


@contextlib.contextmanager
def _lock(target: Path) -> Iterator[None]:
    """Exclusive lock on ``.<name>.lock`` next to ``target`` (POSIX only; no-op elsewhere)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    lock_path = target.with_name(f".{target.name}.lock")
    try:
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise ResultsFileError(f"cannot write {target}: cannot create {lock_path.name}: "
                               f"{exc.strerror}") from exc
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ResultsFileError(f"{target} is being written by another sweep (lock "
                                   f"{lock_path.name} is held); wait for it or use another "
                                   "--out") from None
        yield
    finally:
        os.close(fd)


def _remove_stale_temps(target: Path) -> None:
    """Delete temporary files of `atomic_h5` left by killed writers of ``target``."""
    pattern = re.compile(rf"^\.{re.escape(target.name)}\.(\d+)\.[0-9a-f]+\.tmp$")
    for entry in target.parent.iterdir():
        m = pattern.match(entry.name)
        if not m:
            continue
        pid = int(m.group(1))
        if pid == os.getpid() or _alive(pid):
            continue
        with contextlib.suppress(OSError):
            entry.unlink()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


# =========================================================================== helpers
def parse_int_list(text: str, option: str = "--antennas") -> tuple[int, ...]:
    """Parse ``"4,6,8"``, ``"4,6,...,18"`` or ``"4:18:2"`` (inclusive end) into integers.

    Raises
    ------
    ScenarioError
        Naming ``option`` when the text is not a list of integers.
    """
    text = text.strip()
    try:
        items = [x.strip() for x in text.split(",")]
        if "..." in items:  # arithmetic progression "4,6,...,18"
            i = items.index("...")
            if i < 2 or i != len(items) - 2 or items.count("...") != 1:
                raise ValueError
            first, second, last = int(items[0]), int(items[1]), int(items[-1])
            step = second - first
            if step <= 0 or (last - first) % step:
                raise ValueError
            return tuple(range(first, last + 1, step))
        if ":" in text:
            parts = [int(x) for x in text.split(":")]
            if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] <= 0):
                raise ValueError
            step = parts[2] if len(parts) == 3 else 1
            return tuple(range(parts[0], parts[1] + 1, step))
        return tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ScenarioError(option, f"cannot read {text!r}",
                            "give integers like 4,6,8, 4,6,...,18 or 4:18:2") from None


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


def _show(value: Any) -> str:
    if isinstance(value, tuple):
        return ",".join(str(v) for v in value) if value and not isinstance(
            value[0], tuple) else str(value)
    return repr(value)


def _utc_now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


# =========================================================================== checks, timing
@dataclass(frozen=True)
class Check:
    """One pass/fail check of a study, with the numbers behind it."""

    name: str
    ok: bool
    detail: str


def floor_checks(data: SweepData, *, rtol: float = 1e-6) -> list[Check]:
    """The paper's qualitative claims about the sweep, checked on paired runs.

    For every M: the mean of ``proposed`` is at least that of ``straight_flight`` and of
    ``mrt`` (over the runs where both have a verified rate); ``no_sensing_security`` is at
    least ``proposed`` on every paired run (to ``rtol``); and the mean of ``proposed`` rises
    with M. Checks whose schemes were not run are left out.
    """
    idx = {s: i for i, s in enumerate(data.schemes)}
    x = data.rate_bps_hz
    ants = data.config.antennas
    out: list[Check] = []
    if "proposed" not in idx:
        return out
    p = x[idx["proposed"]]
    for other in ("straight_flight", "mrt"):
        if other not in idx:
            continue
        o = x[idx[other]]
        bad, parts = [], []
        for k, m in enumerate(ants):
            both = np.isfinite(p[k]) & np.isfinite(o[k])
            if not both.any():
                continue
            mp, mo = float(p[k][both].mean()), float(o[k][both].mean())
            parts.append(f"M={m}: {mp:.3f} vs {mo:.3f} (n={int(both.sum())})")
            if mp < mo:
                bad.append(m)
        out.append(Check(f"mean proposed >= mean {other}", not bad and bool(parts),
                         "; ".join(parts) + (f"; fails at M={bad}" if bad else "")))
    if "no_sensing_security" in idx:
        q = x[idx["no_sensing_security"]]
        both = np.isfinite(p) & np.isfinite(q)
        gap = np.where(both, q - p, np.inf)
        tol = rtol * np.maximum(1.0, np.abs(np.where(both, p, 0.0)))
        worse = both & (gap < -tol)
        worst = float(np.min(np.where(both, gap, np.inf))) if both.any() else float("nan")
        out.append(Check("no_sensing_security >= proposed on every paired run",
                         bool(both.any()) and not worse.any(),
                         f"{int(both.sum())} paired runs, {int(worse.sum())} below, smallest "
                         f"difference {worst:.3g} bps/Hz"))
    means = [float(np.nanmean(p[k])) if np.isfinite(p[k]).any() else float("nan")
             for k in range(len(ants))]
    if len(ants) > 1:
        order = np.argsort(ants)
        seq = [means[i] for i in order]
        rising = all(b > a for a, b in zip(seq, seq[1:], strict=False))
        out.append(Check("mean proposed rises with M", rising,
                         ", ".join(f"M={ants[i]}: {means[i]:.3f}" for i in order)))
    return out


def timing_table(data: SweepData, *, runs: int | None = None) -> dict[str, Any]:
    """Measured wall time per instance and M, and the projected time of a full sweep.

    Parameters
    ----------
    runs : int, optional
        Runs of the projected sweep (default the config's).

    Returns
    -------
    dict
        ``antennas``, ``n``, ``median_s``, ``mean_s``, ``max_s`` (lists per M, from the
        instance wall times on the workers, all schemes included) and ``projected_serial_s``:
        ``runs * sum_M mean_s`` (one worker; divide by the number of workers for a pool).
    """
    runs = data.config.runs if runs is None else runs
    t = data.instance_time_s
    out: dict[str, Any] = {"antennas": list(data.config.antennas), "n": [], "median_s": [],
                           "mean_s": [], "max_s": []}
    for k in range(len(data.config.antennas)):
        v = t[k][np.isfinite(t[k])]
        out["n"].append(int(v.size))
        out["median_s"].append(float(np.median(v)) if v.size else float("nan"))
        out["mean_s"].append(float(v.mean()) if v.size else float("nan"))
        out["max_s"].append(float(v.max()) if v.size else float("nan"))
    out["projected_serial_s"] = float(runs * np.nansum(out["mean_s"]))
    out["projected_runs"] = runs
    return out
