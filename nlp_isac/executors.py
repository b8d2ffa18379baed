"""Executors for independent solves: in-process, a local spawn pool, a Dask cluster.

Every function returns (or yields) a `concurrent.futures.Executor`, so a caller (the Monte
Carlo sweep `nlp_isac.sweep.run_sweep`, ``nlp-isac compare``, the study scripts) submits
picklable tasks without caring where they run:

`InProcessExecutor`
    Runs each task in the calling thread when it is submitted (no parallelism, no pickling).
`local_process_pool`
    Fresh ('spawn') worker processes with one BLAS/OpenMP thread each (the thread variables
    are set before a worker imports numpy, and `threadpoolctl` limits any BLAS already loaded).
`dask_executor`
    A Dask distributed cluster: a scheduler address, or a `LocalCluster`.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import signal
from collections.abc import Callable, Iterator
from typing import Any

import threadpoolctl

from nlp_isac.errors import ScenarioError

__all__ = ["THREAD_ENV", "InProcessExecutor", "dask_executor", "local_process_pool",
           "window"]

#: Thread-count variables set to 1 in local workers.
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
              "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")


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
    threadpoolctl.threadpool_limits(1)  # BLAS libraries already loaded in this process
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
    also sets them and limits loaded BLAS libraries with threadpoolctl. On exit (also on
    Ctrl-C) queued tasks are cancelled and the workers are terminated.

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


def window(executor: cf.Executor, pending: int) -> int:
    """How many instances to keep submitted at once."""
    n = getattr(executor, "_max_workers", None)
    if isinstance(n, int) and n > 0:
        return 1 if isinstance(executor, InProcessExecutor) else 2 * n
    return max(pending, 1)  # e.g. Dask: let the scheduler hold the queue
