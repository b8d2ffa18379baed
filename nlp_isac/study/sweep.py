"""Monte Carlo sweep over the antenna number M (the paper's Fig. "secrecy rate versus M").

One *instance* is one (M, run) pair: the node positions of run ``r``
(`nlp_isac.core.scenario.random_positions` of the seed, the same for every M and scheme, so
schemes and antenna numbers are compared on paired instances) with ``M`` antennas; it solves
every requested scheme in one go (`nlp_isac.methods.api.solve_schemes`, so the relaxation
``no_sensing_security`` is warm-started from ``proposed``).

Instances run on any `concurrent.futures.Executor` (`nlp_isac.study.executors`: in-process, a
local spawn pool, a Dask cluster). Only the driver writes the file, after every finished
instance, atomically, under its lock (`nlp_isac.io.lock`); the data model is in
`nlp_isac.study.data`, the file format and the resume rule in `nlp_isac.study.sweep_file`.
The analysis of a finished sweep is in `nlp_isac.study.analysis`; the progress display belongs
to the command line (`run_sweep` reports to a callback and logs to ``nlp_isac.study.sweep``).
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nlp_isac.core.errors import OutputWriteError, ResultsFileError
from nlp_isac.core.result import Status
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.io import h5
from nlp_isac.io.lock import sweep_lock
from nlp_isac.methods import api
from nlp_isac.study import sweep_file
from nlp_isac.study.data import INFEASIBLE_INPUT, InstanceResult, SweepConfig, SweepData
from nlp_isac.study.executors import InProcessExecutor, deferred_interrupts, window

__all__ = ["InstanceTask", "SweepEvent", "run_sweep", "solve_instance"]

log = logging.getLogger(__name__)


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


def solve_instance(task: InstanceTask) -> InstanceResult:
    """Solve every scheme of one instance (runs on a worker).

    `nlp_isac.methods.api.solve_schemes` with ``infeasible="record"``: a scheme whose
    thresholds no design can meet gets status ``"infeasible_input"`` and NaN instead of an
    exception, and the others are still solved; ``proposed`` runs first and its verified design
    warm-starts ``no_sensing_security``.
    """
    t0 = time.perf_counter()
    results = api.solve_schemes(task.scenario, task.schemes, task.method,
                                options=dict(task.options), infeasible="record")
    n = len(task.schemes)
    rate = np.full(n, np.nan)
    times = np.full(n, np.nan)
    iters = np.full(n, -1, dtype=np.int64)
    status: list[str] = []
    message: list[str] = []
    for i, name in enumerate(task.schemes):
        res = results[name]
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
        times[i] = res.solve_time_s
        iters[i] = res.iterations
    return InstanceResult(task.k, task.r, rate, tuple(status), times, iters, tuple(message),
                          time.perf_counter() - t0)


# =========================================================================== driver
@dataclass(frozen=True)
class SweepEvent:
    """What `run_sweep` tells its ``progress`` callback.

    Attributes
    ----------
    kind : {"start", "instance"}
        ``"start"`` once before the first instance, ``"instance"`` after each commit.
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
    """Run (or resume) a sweep, committing every finished instance to ``out`` at once.

    Parameters
    ----------
    config : SweepConfig
    out : path-like
        Sweep file. If it exists with the same settings, its finished runs are kept and only
        the others are run.
    executor : concurrent.futures.Executor, optional
        Where instances run; default `nlp_isac.study.executors.InProcessExecutor`. The caller owns
        (and shuts down) it.
    max_in_flight : int, optional
        Instances submitted at once; default 2 per worker of a pool (all for Dask).
    progress : callable, optional
        Called with a `SweepEvent` before the first instance and after every commit (the
        command line draws its progress bar from these). Worker errors, "already done" and
        "stopped" are logged to the ``nlp_isac.study.sweep`` logger.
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
    with sweep_lock(target):
        h5.remove_stale_temps(target.resolve())
        positions = config.positions()
        data = _start(config, target, positions)
        pending = data.pending()
        total = len(config.antennas) * config.runs
        if not pending:
            log.info("sweep: all %d instances of %s are already done", total, target)
            return data
        if progress:
            progress(SweepEvent("start", total, total - len(pending)))
        ex = InProcessExecutor() if executor is None else executor
        _Loop(config, target, data, positions, total, progress, on_commit).run(
            ex, pending, max_in_flight or window(ex, len(pending)))
        return data


def _start(config: SweepConfig, target: Path, positions: np.ndarray) -> SweepData:
    """The sweep stored in ``target`` if it holds the same settings, else a new empty one
    (written at once)."""
    if target.exists():
        data = sweep_file.read_sweep(target)
        sweep_file.check_same_sweep(target, data, config, positions)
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

    def run(self, ex: cf.Executor, pending: list[tuple[int, int]], in_flight: int) -> None:
        config, target, data = self.config, self.target, self.data
        done = self.total - len(pending)
        self.stored = int(data.finished().sum())
        todo = list(pending)
        running: dict[cf.Future, tuple[int, int]] = {}
        # a Ctrl-C lands between two waits, not inside one (`deferred_interrupts`); in-process
        # solves run in this thread and stay interruptible
        with deferred_interrupts(active=not isinstance(ex, InProcessExecutor)) as interrupts:
            try:
                while todo or running:
                    while todo and len(running) < in_flight:
                        k, r = todo.pop(0)
                        task = InstanceTask(k, r, config.scenario(k, r, self.positions),
                                            config.schemes, config.method, config.options)
                        running[ex.submit(solve_instance, task)] = (k, r)
                    for fut in interrupts.wait_first(list(running)):
                        k, r = running.pop(fut)
                        done += 1
                        self._commit(fut, k, r, done)
            except OutputWriteError as exc:  # e.g. disk full: one line, the true count
                _cancel(running)
                raise OutputWriteError(f"{exc}; {self.stored}/{self.total} instances are "
                                       f"stored in {target} (make room and run the same "
                                       "command to resume)") from None
            except KeyboardInterrupt:  # Ctrl-C / SIGTERM: one line, told by the command line
                _cancel(running)
                raise KeyboardInterrupt(f"{self.stored}/{self.total} instances are stored in "
                                        f"{target} (run the same command to resume)") from None
            except BaseException:
                _cancel(running)
                log.warning("sweep: stopped; %d/%d instances are stored in %s (run the same "
                            "command to resume)", self.stored, self.total, target)
                raise

    def _commit(self, fut: cf.Future, k: int, r: int, done: int) -> None:
        """Record one finished instance and rewrite the file."""
        config, data = self.config, self.data
        res = _outcome(fut, k, r)
        if res is None:
            data.record_error(k, r, _error_text(fut))
            log.warning("sweep: M=%d run %d failed in the worker: %s (retried on "
                        "resume)", config.antennas[k], r, _error_text(fut))
        else:
            data.record(res)
        sweep_file.write_sweep(self.target, data)
        self.stored = int(data.finished().sum())
        if self.on_commit:
            self.on_commit(data, res)
        if self.progress:
            self.progress(SweepEvent("instance", self.total, done,
                                     _describe(config, k, r, res)))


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


def _describe(cfg: SweepConfig, k: int, r: int, res: InstanceResult | None) -> str:
    head = f"M={cfg.antennas[k]} run {r}"
    if res is None:
        return head + " error"
    short = {name: spec.short for name, spec in SCHEMES.items()}
    parts = []
    for name, v, st in zip(cfg.schemes, res.rate_bps_hz, res.status, strict=True):
        parts.append(f"{short.get(name, name)} {v:.2f}" if np.isfinite(v)
                     else f"{short.get(name, name)} {st}")
    return f"{head} ({res.wall_time_s:.0f}s): " + " ".join(parts)

