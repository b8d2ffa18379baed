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
import logging
import multiprocessing
import os
import re
import signal
from collections.abc import Callable, Iterator
from typing import Any

import threadpoolctl

from nlp_isac.errors import ScenarioError, echo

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


#: Seconds between two checks of a worker's parent (`watch_parent`).
WATCHDOG_PERIOD_S = 0.5


def watch_parent(parent_pid: int, period_s: float = WATCHDOG_PERIOD_S) -> None:
    """Exit this process as soon as its parent ``parent_pid`` is gone.

    A worker whose driver was killed (SIGKILL, a crash) would otherwise live on under PID 1
    forever, holding its memory. On Linux the kernel sends SIGKILL on the parent's death
    (``prctl(PR_SET_PDEATHSIG)``); everywhere a daemon thread checks ``os.getppid()`` every
    ``period_s`` seconds (the parent may also have died before this call).
    """
    import sys
    import threading
    import time

    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG = 1

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(period_s)

    if os.getppid() != parent_pid:
        os._exit(1)
    threading.Thread(target=watch, name="nlp_isac-parent-watchdog", daemon=True).start()


def _init_worker(parent_pid: int | None = None) -> None:
    """Process-pool initializer: one BLAS/OpenMP thread, SIGINT and SIGTERM left to the
    driver (which terminates the pool), exit when the driver dies (`watch_parent`)."""
    for name in THREAD_ENV:
        os.environ[name] = "1"
    threadpoolctl.threadpool_limits(1)  # BLAS libraries already loaded in this process
    with contextlib.suppress(ValueError, OSError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent_pid is not None:
        watch_parent(parent_pid)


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
                                      initializer=_init_worker, initargs=(os.getpid(),))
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
        with _quiet_children():
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
        client = Client(cluster)
    else:
        client = connect_scheduler(address, Client)
    executor = client.get_executor()
    clean = False
    try:
        yield executor
        clean = True
    finally:
        if not clean:  # Ctrl-C, SIGTERM, an error: close without Dask's shutdown chatter
            for name in ("distributed", "tornado", "asyncio"):
                logging.getLogger(name).setLevel(logging.CRITICAL)
        with contextlib.suppress(Exception):
            executor.shutdown(wait=clean)
        with contextlib.suppress(Exception):
            client.close(timeout=None if clean else 10)
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close(timeout=None if clean else 10)


#: Longest wait (seconds) for a Dask scheduler to answer, in total.
SCHEDULER_TIMEOUT_S = 20.0

_ADDRESS = re.compile(r"^(?:(tcp|tls)://)?(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")


def parse_scheduler_address(address: str) -> tuple[str, int]:
    """``tcp://host:port``, ``tls://host:port`` or ``host:port`` -> (host, port).

    Raises
    ------
    ScenarioError
        Naming ``--scheduler`` for anything else.
    """
    m = _ADDRESS.match(address.strip())
    if m is None or not 0 < int(m.group(3)) < 65536:
        raise ScenarioError("--scheduler", f"{echo(address)} is not a scheduler address",
                            "give tcp://host:port (e.g. tcp://127.0.0.1:8786) or 'local'")
    return m.group(2).strip("[]"), int(m.group(3))


def connect_scheduler(address: str, client_cls: Any, timeout_s: float | None = None) -> Any:
    """A Dask ``Client`` connected to ``address``, within ``timeout_s`` in total.

    The TCP connection is probed first, so a refused connection, an unknown host or a
    silent host are told apart; a service that accepts the connection but is no Dask
    scheduler (an HTTP server, say) is given up after the timeout instead of hanging.

    Raises
    ------
    ScenarioError
        One line naming ``--scheduler``: bad address, connection refused, unknown host,
        timed out, or no Dask scheduler answering.
    """
    import socket
    import threading
    import time

    limit = SCHEDULER_TIMEOUT_S if timeout_s is None else timeout_s
    host, port = parse_scheduler_address(address)
    fix = "check the address and that a Dask scheduler runs there"
    t0 = time.monotonic()
    try:
        with socket.create_connection((host, port), timeout=min(limit, 10.0)):
            pass
    except ConnectionRefusedError:
        raise ScenarioError("--scheduler", f"connection refused by {host}:{port}",
                            fix) from None
    except socket.gaierror:
        raise ScenarioError("--scheduler", f"unknown host {echo(host)}", fix) from None
    except TimeoutError:
        raise ScenarioError("--scheduler", f"{host}:{port} did not answer within "
                            f"{min(limit, 10.0):g} s (timed out)", fix) from None
    except OSError as exc:
        raise ScenarioError("--scheduler", f"cannot connect to {host}:{port}: "
                            f"{exc.strerror or exc}", fix) from None
    left = max(limit - (time.monotonic() - t0), 1.0)
    box: dict[str, Any] = {}

    def connect() -> None:
        try:
            box["client"] = client_cls(address, timeout=f"{left}s")
        except BaseException as exc:  # noqa: BLE001 - reported below
            box["error"] = exc

    thread = threading.Thread(target=connect, name="nlp_isac-dask-connect", daemon=True)
    thread.start()
    thread.join(left + 2.0)
    if "client" in box:
        return box["client"]
    error = box.get("error")
    detail = "" if error is None else f" ({type(error).__name__})"
    raise ScenarioError("--scheduler", f"{host}:{port} did not answer as a Dask scheduler "
                        f"within {limit:g} s{detail}", fix)


@contextlib.contextmanager
def _quiet_children() -> Iterator[None]:
    """While a local Dask cluster starts its worker processes: SIGINT ignored (inherited by
    the workers, so a Ctrl-C reaches only the driver, which closes the cluster) and Dask's
    log level ERROR in their environment (no warnings about cancelled tasks on shutdown)."""
    saved = os.environ.get("DASK_LOGGING__DISTRIBUTED")
    os.environ["DASK_LOGGING__DISTRIBUTED"] = "error"
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not in the main thread
        old = None
    try:
        yield
    finally:
        if old is not None:
            signal.signal(signal.SIGINT, old)
        if saved is None:
            os.environ.pop("DASK_LOGGING__DISTRIBUTED", None)
        else:
            os.environ["DASK_LOGGING__DISTRIBUTED"] = saved


def window(executor: cf.Executor, pending: int) -> int:
    """How many instances to keep submitted at once."""
    n = getattr(executor, "_max_workers", None)
    if isinstance(n, int) and n > 0:
        return 1 if isinstance(executor, InProcessExecutor) else 2 * n
    return max(pending, 1)  # e.g. Dask: let the scheduler hold the queue
