"""A sweep: every scheme by every method at every point (varied Scenario fields times the
antenna numbers M) on every Monte Carlo run.

One *instance* is one (method q, point p, run r): the node positions of run ``r``
(`nlp_isac.core.scenario.random_positions` of the seed, the same for every point, method
and scheme, so they are compared on paired instances) in the scenario of point ``p``; it
solves the instance's pending schemes in one go (`nlp_isac.methods.api.solve_schemes`, so
the relaxation ``no_sensing_security`` is warm-started from ``proposed``, solved now or
stored). An existing file grows (`SweepConfig.grown`): only what is missing runs.

Instances run on any `concurrent.futures.Executor` (`nlp_isac.study.executors`: in-process, a
local spawn pool, a Dask cluster). Only the driver writes the file, under its lock
(`nlp_isac.io.lock`), atomically, after each finished instance, or (a large file) once the
time since the last write is `WRITE_BUDGET` times that write's duration, and always on a
stop; the data model is in `nlp_isac.study.data`, the file format and the growth rule in
`nlp_isac.study.sweep_file`. The analysis of a finished sweep is in `nlp_isac.study.analysis`;
the progress display belongs to the command line (`run_sweep` reports to a callback and
logs to ``nlp_isac.study.sweep``).
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import logging
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nlp_isac.core.errors import OutputWriteError, ResultsFileError
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.io import h5
from nlp_isac.io.lock import sweep_lock
from nlp_isac.methods import api
from nlp_isac.model import secrecy
from nlp_isac.study import sweep_file
from nlp_isac.study.data import (
    DESIGN_NAMES,
    INFEASIBLE_INPUT,
    InstanceResult,
    SweepConfig,
    SweepData,
)
from nlp_isac.study.executors import InProcessExecutor, deferred_interrupts, window

__all__ = ["InstanceTask", "SweepEvent", "run_sweep", "solve_instance"]

log = logging.getLogger(__name__)


#: A write of the sweep file waits until the time since the last write is this many times
#: that write's duration (so writing takes at most about 1 / (1 + WRITE_BUDGET) of the time).
WRITE_BUDGET = 4.0


# =========================================================================== one instance
@dataclass(frozen=True)
class InstanceTask:
    """One (method, point, run) instance, as sent to a worker (picklable).

    ``k`` is the point index, ``q`` the method index; ``warm_starts`` holds, by scheme, the
    stored verified design of the scheme it relaxes (`nlp_isac.methods.api.solve_schemes`);
    ``neighbour`` the continuation's: each scheme's design at the point before."""

    k: int
    r: int
    scenario: Scenario
    schemes: tuple[str, ...]
    method: str
    options: Mapping[str, Any]
    q: int = 0
    warm_starts: Mapping[str, Result] = field(default_factory=dict)
    neighbour: Mapping[str, Result] = field(default_factory=dict)


def solve_instance(task: InstanceTask) -> InstanceResult:
    """Solve every scheme of one instance (runs on a worker).

    `nlp_isac.methods.api.solve_schemes` with ``infeasible="record"``: a scheme whose
    thresholds no design can meet gets status ``"infeasible_input"`` and NaN instead of an
    exception, and the others are still solved; ``proposed`` runs first and its verified design
    warm-starts ``no_sensing_security``. With a continuation ``neighbour``, the schemes are
    solved cold and again from the neighbour's designs, and each keeps the better verified
    result (so never below the cold one; its time and iterations are those of both). Each
    verified design is returned with the values.
    """
    t0 = time.perf_counter()
    results = api.solve_schemes(task.scenario, task.schemes, task.method,
                                options=dict(task.options), infeasible="record",
                                warm_starts=task.warm_starts)
    if task.neighbour:
        warm = api.solve_schemes(task.scenario, task.schemes, task.method,
                                 options=dict(task.options), infeasible="record",
                                 warm_starts={**task.warm_starts, **task.neighbour})
        results = {name: _better(results[name], warm[name]) for name in task.schemes}
    n = len(task.schemes)
    rate = np.full(n, np.nan)
    times = np.full(n, np.nan)
    iters = np.full(n, -1, dtype=np.int64)
    status: list[str] = []
    message: list[str] = []
    designs: list[dict[str, np.ndarray] | None] = []
    K = task.scenario.n_users
    users = np.full((n, K), np.nan)
    for i, name in enumerate(task.schemes):
        res = results[name]
        designs.append({n: np.asarray(getattr(res, n)) for n in DESIGN_NAMES}
                       if res.verified else None)
        if res.stats.get("infeasible_input"):
            status.append(INFEASIBLE_INPUT)
            message.append(str(res.message))
            continue
        status.append(str(res.status))
        # why a run failed, and how a verified one stopped short of converging (e.g. the
        # joint NLP's IPOPT status when it kept its verified start)
        message.append("" if res.verified and res.status is Status.CONVERGED
                       else str(res.message))
        rate[i] = res.objective if res.verified else np.nan
        if res.verified:  # one user: the rate is the user's
            users[i] = rate[i] if K == 1 else secrecy.user_average_rates(
                task.scenario, res.trajectory_m, res.b, res.A_s)
        times[i] = res.solve_time_s
        iters[i] = res.iterations
    return InstanceResult(task.k, task.r, rate, tuple(status), times, iters, tuple(message),
                          time.perf_counter() - t0, q=task.q, schemes=tuple(task.schemes),
                          designs=tuple(designs), user_rates=users)


def _better(cold: Result, warm: Result) -> Result:
    """The better verified of a cold and a continued solve of one scheme (the cold one on a
    tie), with the time and iterations of both and ``stats["continuation"]`` telling which
    was kept."""
    keep = warm if warm.verified and (not cold.verified or warm.objective > cold.objective) \
        else cold
    stats = {**keep.stats, "solve_time_s": cold.solve_time_s + warm.solve_time_s,
             "iterations": cold.iterations + warm.iterations,
             "continuation": "kept" if keep is warm else "cold kept"}
    return dataclasses.replace(keep, stats=stats)


# =========================================================================== driver
@dataclass(frozen=True)
class SweepEvent:
    """What `run_sweep` tells its ``progress`` callback.

    Attributes
    ----------
    kind : {"start", "instance"}
        ``"start"`` once before the first instance, ``"instance"`` after each one.
    total : int
        Instances of the sweep.
    done : int
        Instances finished so far (including those of earlier runs of the sweep, resumed).
    text : str
        One line describing the finished instance (rates per scheme, or the error).
    """

    kind: str
    total: int
    done: int
    text: str = ""


def run_sweep(config: SweepConfig, out: str | os.PathLike[str], *,
              executor: cf.Executor | None = None, max_in_flight: int | None = None,
              progress: Callable[[SweepEvent], None] | None = None,
              on_commit: Callable[[SweepData, InstanceResult | None], None] | None = None
              ) -> SweepData:
    """Run (or resume, or grow) a sweep, storing every finished instance in ``out``.

    Parameters
    ----------
    config : SweepConfig
    out : path-like
        Sweep file. If it exists, it grows by what ``config`` adds (runs, antennas, varied
        values, methods, schemes): its entries are kept bit for bit and only the missing
        ones run; settings that would change the meaning of its rows are refused.
    executor : concurrent.futures.Executor, optional
        Where instances run; default `nlp_isac.study.executors.InProcessExecutor`. The caller owns
        (and shuts down) it.
    max_in_flight : int, optional
        Instances submitted at once; default 2 per worker of a pool (all for Dask).
    progress : callable, optional
        Called with a `SweepEvent` before the first instance and after every one (the
        command line draws its progress bar from these). Worker errors, "already done" and
        "stopped" are logged to the ``nlp_isac.study.sweep`` logger.
    on_commit : callable, optional
        Called as ``on_commit(data, result)`` after each instance is recorded.

    Returns
    -------
    SweepData
        The sweep as stored in ``out`` (the grown config: ``data.config``).

    Raises
    ------
    ScenarioError
        For bad settings (before anything runs).
    ResultsFileError
        If ``out`` is not a sweep file, is corrupt, cannot grow into ``config``, is locked by
        another sweep, or cannot be written.
    KeyboardInterrupt
        Re-raised after cancelling queued instances; everything finished is in ``out``.
    """
    config.validate()
    target = Path(out)
    if target.is_dir():
        raise ResultsFileError(f"cannot write {target}: it is a directory")
    if not target.parent.is_dir():
        raise ResultsFileError(f"cannot write {target}: folder {target.parent} does not exist")
    with sweep_lock(target):
        h5.remove_stale_temps(target.resolve())
        data = _start(config, target)
        pending = data.pending()
        total = int(data.finished().size)
        if not pending:
            log.info("sweep: all %d instances of %s are already done", total, target)
            return data
        if progress:
            progress(SweepEvent("start", total, total - len(pending)))
        ex = InProcessExecutor() if executor is None else executor
        _Loop(data.config, target, data, data.positions_m, total, progress, on_commit).run(
            ex, pending, max_in_flight or window(ex, len(pending)))
        return data


def _start(config: SweepConfig, target: Path) -> SweepData:
    """The sweep stored in ``target`` grown by ``config`` (refused when that would change
    the meaning of its rows), else a new empty one; written at once when new or grown."""
    if target.exists():
        have = sweep_file.read_sweep(target)
        runs = max(config.runs, have.config.runs)
        sweep_file.check_same_sweep(target, have, config, config.positions(runs=runs))
        data = have.grown(config)
        if data is have:
            return data
        data.config.validate()  # the stored points with the new methods, and so on
    else:
        data = SweepData.empty(config)
    sweep_file.write_sweep(target, data)
    return data


@dataclass
class _Loop:
    """The driver's loop: submit, wait, record, commit; tell how far it got when stopped."""

    config: SweepConfig
    target: Path
    data: SweepData
    positions: np.ndarray
    total: int
    progress: Callable[[SweepEvent], None] | None
    on_commit: Callable[[SweepData, InstanceResult | None], None] | None
    stored: int = 0  # instances the file holds (told on a stop)
    written_at: float = 0.0  # when the last write ended (perf_counter)
    write_s: float = 0.0  # how long it took
    unwritten: bool = False  # instances recorded since
    open: set[tuple[int, int, int]] = field(default_factory=set)  # not yet attempted

    def run(self, ex: cf.Executor, pending: list[tuple[int, int, int]], in_flight: int
            ) -> None:
        target, data = self.target, self.data
        done = self.total - len(pending)
        self.stored = int(data.finished().sum())
        todo = list(pending)
        running: dict[cf.Future, tuple[int, int, int]] = {}
        self.open = set(pending)
        # a Ctrl-C lands between two waits, not inside one (`deferred_interrupts`); in-process
        # solves run in this thread and stay interruptible
        with deferred_interrupts(active=not isinstance(ex, InProcessExecutor)) as interrupts:
            try:
                while todo or running:
                    while todo and len(running) < in_flight:
                        i = self._next(todo)
                        if i is None and running:
                            break  # every one left waits for its neighbour
                        q, k, r = todo.pop(i or 0)
                        running[ex.submit(solve_instance, self._task(q, k, r))] = (q, k, r)
                    for fut in interrupts.wait_first(list(running)):
                        q, k, r = running.pop(fut)
                        self.open.discard((q, k, r))
                        done += 1
                        self._commit(fut, q, k, r, done, last=not (todo or running))
            except OutputWriteError as exc:  # e.g. disk full: one line, the true count
                _cancel(running)
                raise OutputWriteError(f"{exc}; {self.stored}/{self.total} instances are "
                                       f"stored in {target} (make room and run the same "
                                       "command to resume)") from None
            except KeyboardInterrupt:  # Ctrl-C / SIGTERM: one line, told by the command line
                _cancel(running)
                self._flush()
                raise KeyboardInterrupt(f"{self.stored}/{self.total} instances are stored in "
                                        f"{target} (run the same command to resume)") from None
            except BaseException:
                _cancel(running)
                self._flush()
                log.warning("sweep: stopped; %d/%d instances are stored in %s (run the same "
                            "command to resume)", self.stored, self.total, target)
                raise

    def _next(self, todo: list[tuple[int, int, int]]) -> int | None:
        """Index in ``todo`` of the first instance whose continuation neighbour is done
        (attempted in this loop, or before), None when each waits for one."""
        for i, (q, k, r) in enumerate(todo):
            pred = self.config.predecessor(k)
            if pred is None or (q, pred, r) not in self.open:
                return i
        return None

    def _task(self, q: int, k: int, r: int) -> InstanceTask:
        """The task of instance (q, k, r): its pending schemes, each with its start: the
        stored verified design of the scheme it relaxes (solved earlier), else, with
        continuation, its own design at the neighbouring point."""
        cfg, data = self.config, self.data
        todo = data.pending_schemes(q, k, r)
        pred = cfg.predecessor(k)
        starts: dict[str, Result] = {}
        neighbour: dict[str, Result] = {}
        for name in todo:
            src = SCHEMES[name].relaxes
            if src is not None and src in cfg.schemes and src not in todo:
                res = data.result(q, cfg.schemes.index(src), k, r)
                if res is not None:
                    starts[name] = res
            if pred is not None:
                res = data.result(q, cfg.schemes.index(name), pred, r)
                if res is not None:
                    neighbour[name] = res
        return InstanceTask(k, r, cfg.scenario(k, r, self.positions), todo, cfg.methods[q],
                            cfg.options, q=q, warm_starts=starts, neighbour=neighbour)

    def _commit(self, fut: cf.Future, q: int, k: int, r: int, done: int, last: bool) -> None:
        """Record one finished instance; write the file when due (`WRITE_BUDGET`) or last."""
        config, data = self.config, self.data
        res = _outcome(fut, k, r)
        if res is None:
            data.record_error(k, r, _error_text(fut), q=q)
            log.warning("sweep: %s failed in the worker: %s (retried on resume)",
                        _where(config, q, k, r), _error_text(fut))
        else:
            data.record(res)
        self.unwritten = True
        if last or time.perf_counter() - self.written_at >= WRITE_BUDGET * self.write_s:
            self._flush()
        if self.on_commit:
            self.on_commit(data, res)
        if self.progress:
            self.progress(SweepEvent("instance", self.total, done,
                                     _describe(config, q, k, r, res)))

    def _flush(self) -> None:
        """Write the file if instances were recorded since the last write."""
        if not self.unwritten:
            return
        t0 = time.perf_counter()
        sweep_file.write_sweep(self.target, self.data)
        self.written_at = time.perf_counter()
        self.write_s = self.written_at - t0
        self.unwritten = False
        self.stored = int(self.data.finished().sum())


def _cancel(running: Mapping[cf.Future, Any]) -> None:
    for fut in running:
        fut.cancel()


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


def _where(cfg: SweepConfig, q: int, k: int, r: int) -> str:
    """``M=4 run 0``, with the varied fields and the method when there are several."""
    point = " ".join(("M" if f == "antennas" else f) + f"={v:g}"
                     for f, v in cfg.point(k).items())
    method = f"{cfg.methods[q]} " if len(cfg.methods) > 1 else ""
    return f"{method}{point} run {r}"


def _describe(cfg: SweepConfig, q: int, k: int, r: int, res: InstanceResult | None) -> str:
    head = _where(cfg, q, k, r)
    if res is None:
        return head + " error"
    short = {name: spec.short for name, spec in SCHEMES.items()}
    parts = []
    names = cfg.schemes if res.schemes is None else res.schemes
    for name, v, st in zip(names, res.rate_bps_hz, res.status, strict=True):
        parts.append(f"{short.get(name, name)} {v:.2f}" if np.isfinite(v)
                     else f"{short.get(name, name)} {st}")
    return f"{head} ({res.wall_time_s:.0f}s): " + " ".join(parts)
