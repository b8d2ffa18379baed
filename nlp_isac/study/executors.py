"""Executors for independent solves: in-process, a local spawn pool, a Dask cluster.

Every function returns (or yields) a `concurrent.futures.Executor`, so a caller (the Monte
Carlo sweep `nlp_isac.study.sweep.run_sweep`, ``nlp-isac compare``, the study scripts) submits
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
import ctypes
import logging
import multiprocessing
import os
import re
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Collection, Iterator
from multiprocessing import resource_tracker
from typing import Any

import threadpoolctl

from nlp_isac.core.errors import ScenarioError, echo

__all__ = ["THREAD_ENV", "DeferredInterrupts", "InProcessExecutor", "dask_executor",
           "deferred_interrupts", "local_process_pool", "window"]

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


#: Longest wait (seconds) for futures between two checks for a deferred Ctrl-C.
INTERRUPT_POLL_S = 0.2


class DeferredInterrupts:
    """The Ctrl-C (SIGINT) and SIGTERM noted inside a `deferred_interrupts` block."""

    def __init__(self) -> None:
        self.active = True
        self.caught: list[tuple[int, Callable[[int, Any], Any]]] = []

    def check(self) -> None:
        """Call the handler of the first signal noted (it raises KeyboardInterrupt)."""
        if self.caught:
            signum, handler = self.caught[0]
            self.caught.clear()
            handler(signum, None)

    def wait_first(self, futures: Collection[cf.Future],
                   poll_s: float = INTERRUPT_POLL_S) -> set[cf.Future]:
        """`concurrent.futures.wait` for the first of ``futures`` (``FIRST_COMPLETED``), in
        slices of ``poll_s`` seconds with a `check` before and after each (a Ctrl-C wins over
        the futures it broke: workers that died of it, say)."""
        self.check()
        while True:
            done, _ = cf.wait(futures, timeout=poll_s, return_when=cf.FIRST_COMPLETED)
            self.check()
            if done:
                return done

    def as_completed(self, futures: Collection[cf.Future],
                     poll_s: float = INTERRUPT_POLL_S) -> Iterator[cf.Future]:
        """`concurrent.futures.as_completed` by `wait_first`: every one of ``futures`` once,
        as it completes, a Ctrl-C raised between two waits (never inside one)."""
        pending = set(futures)
        while pending:
            done = self.wait_first(pending, poll_s)
            pending -= done
            yield from done


@contextlib.contextmanager
def deferred_interrupts(active: bool = True) -> Iterator[DeferredInterrupts]:
    """Run the block with Ctrl-C (SIGINT) and SIGTERM noted, not raised where they land; their
    handlers (Python's KeyboardInterrupt, `sigterm_as_interrupt`'s) run at the block's
    `DeferredInterrupts.check` points and at its end.

    Driving an executor whose futures another thread completes (Dask's event loop, a process
    pool's manager) must not be interrupted at an arbitrary point: a KeyboardInterrupt raised
    while `concurrent.futures.wait` takes the futures' locks one by one leaves them held, so
    that thread blocks forever on them and the shutdown with it; one raised in a finalizer or
    a garbage-collector callback (Dask's scheduler installs one in this process) is printed
    and dropped, and the work goes on. Only Python-level handlers are replaced (an ignored
    SIGINT stays ignored), only in the main thread; ``active=False`` changes nothing (a solve
    that runs in this thread must stay interruptible). Waits inside the block must be short
    (`DeferredInterrupts.wait_first`).
    """
    state = DeferredInterrupts()
    saved: dict[int, Callable[[int, Any], Any]] = {}

    def note(signum: int, frame: Any) -> None:
        if state.active:
            state.caught.append((signum, saved[signum]))
        else:  # left installed by a signal that landed while the block ended
            saved[signum](signum, frame)

    try:
        if active and threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                handler = signal.getsignal(signum)
                if callable(handler):
                    saved[signum] = handler
                    signal.signal(signum, note)
        yield state
    finally:
        state.active = False
        for signum, handler in saved.items():
            signal.signal(signum, handler)
    state.check()


#: Seconds between two checks of a worker's parent (`watch_parent`).
WATCHDOG_PERIOD_S = 0.5


def watch_parent(parent_pid: int, period_s: float = WATCHDOG_PERIOD_S) -> None:
    """Exit this process as soon as its parent ``parent_pid`` is gone.

    A worker whose driver was killed (SIGKILL, a crash) would otherwise live on under PID 1
    forever, holding its memory. On Linux the kernel sends SIGKILL on the parent's death
    (``prctl(PR_SET_PDEATHSIG)``); everywhere a daemon thread checks ``os.getppid()`` every
    ``period_s`` seconds (the parent may also have died before this call).
    """
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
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
        signal.signal(signal.SIGINT, signal.SIG_IGN)   # discards a Ctrl-C pending since start
        if hasattr(signal, "pthread_sigmask"):         # blocked while it started (`_Pool`)
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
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
        pool = _Pool(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                     initargs=(os.getpid(),))
        clean = False
        try:
            yield pool
            clean = True
        finally:
            if clean:
                pool.shutdown(wait=True)
            else:
                _terminate_pool(pool)


class _Pool(cf.ProcessPoolExecutor):
    """A process pool whose workers start with SIGINT blocked (`_sigint_blocked`; the mask is
    inherited through the spawn's exec): a Ctrl-C to the terminal's process group while a
    worker's interpreter starts would otherwise kill it with "Fatal Python error:
    init_import_site" on the shared stderr. The worker's initializer then ignores SIGINT and
    unblocks it; in the driver a Ctrl-C received meanwhile stays pending and is raised once
    the worker is spawned."""

    def _spawn_process(self) -> None:
        with _sigint_blocked():
            super()._spawn_process()   # type: ignore[misc]


def _terminate_pool(pool: cf.ProcessPoolExecutor) -> None:
    procs = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.terminate()
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.join(timeout=5)


#: The local cluster's scheduler: its HTTP server (which it starts even without a dashboard,
#: for ``/health``) on a free port of this host. Left to Dask it asks for 8787, and when another
#: Dask cluster on the machine holds that port (a second sweep, another suite) it prints a
#: four-line "Port 8787 is already in use" UserWarning on stderr.
LOCAL_SCHEDULER_KWARGS = {"dashboard_address": "127.0.0.1:0"}


@contextlib.contextmanager
def dask_executor(address: str | None = None, workers: int = 2) -> Iterator[cf.Executor]:
    """A `concurrent.futures.Executor` on a Dask distributed cluster.

    Parameters
    ----------
    address : str or None
        Scheduler address (``tcp://host:8786``); None or ``"local"`` starts a `LocalCluster` of
        ``workers`` processes with one thread each (Dask's nanny sets ``OMP_NUM_THREADS=1``
        etc. in its workers), its scheduler on free ports of this host (nothing said when
        another cluster holds Dask's default ports). Remote workers need ``nlp_isac``
        installed.
    workers : int
        Workers of the local cluster.

    Raises
    ------
    ScenarioError
        If ``dask[distributed]`` is not installed (``pip install nlp_isac[dask]``) or the
        scheduler cannot be reached.
    """
    try:
        from distributed import Client, LocalCluster  # optional: the dask extra
    except ImportError as exc:
        raise ScenarioError("--scheduler", "needs dask[distributed]",
                            "pip install 'nlp_isac[dask]'") from exc
    local = address in (None, "", "local")
    if local and workers < 1:
        raise ScenarioError("--workers", f"is {workers}", "use at least 1 worker")
    cluster = client = executor = None
    clean = False
    try:
        if local:
            # a Ctrl-C while the cluster starts is raised once it is assigned (and closed below)
            with deferred_interrupts(), _quiet_children():
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       dashboard_address=None,
                                       scheduler_kwargs=dict(LOCAL_SCHEDULER_KWARGS))
            client = Client(cluster)
        else:
            client = connect_scheduler(address, Client)
        executor = client.get_executor()
        yield executor
        clean = True
    finally:
        _close_dask(executor, client, cluster, clean)


#: Longest wait (seconds) for a Dask client, then its local cluster, to close after a Ctrl-C
#: or an error (a clean close waits as long as it takes).
DASK_CLOSE_TIMEOUT_S = 10.0


def _close_dask(executor: Any, client: Any, cluster: Any, clean: bool) -> None:
    """Close what `dask_executor` opened. After a Ctrl-C, SIGTERM or an error: without Dask's
    shutdown chatter, and every step bounded (no `ClientExecutor.shutdown`, whose cancel
    waits without a timeout on the event loop)."""
    if not clean:
        for name in ("distributed", "tornado", "asyncio"):
            logging.getLogger(name).setLevel(logging.CRITICAL)
    timeout = None if clean else DASK_CLOSE_TIMEOUT_S
    if clean and executor is not None:
        with contextlib.suppress(Exception):
            executor.shutdown(wait=True)
    if client is not None:
        with contextlib.suppress(Exception):
            client.close(timeout=timeout)
    if cluster is not None:
        with contextlib.suppress(Exception):
            cluster.close(timeout=timeout)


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
    """While a local Dask cluster starts its worker processes: SIGINT blocked in this thread
    and Dask's log level CRITICAL in their environment.

    The cluster's event-loop thread, started meanwhile, inherits the signal mask, and so do
    the workers it spawns: a Ctrl-C (SIGINT to the terminal's process group) reaches only the
    driver, which closes the cluster, and no worker prints a traceback or a shutdown error
    (a heartbeat cut short, cancelled tasks). A SIGINT received meanwhile stays pending and is
    raised when the block ends (ignoring SIGINT instead, as children inherit that too, would
    lose it).
    """
    saved = os.environ.get("DASK_LOGGING__DISTRIBUTED")
    os.environ["DASK_LOGGING__DISTRIBUTED"] = "critical"
    with _sigint_blocked():       # entered first, left last: a pending SIGINT comes after
        try:
            yield
        finally:
            if saved is None:
                os.environ.pop("DASK_LOGGING__DISTRIBUTED", None)
            else:
                os.environ["DASK_LOGGING__DISTRIBUTED"] = saved


@contextlib.contextmanager
def _sigint_blocked() -> Iterator[None]:
    """SIGINT blocked in this thread for the block (inherited by the threads it starts and
    the processes they spawn); a SIGINT received meanwhile is delivered when it ends. No-op
    where ``signal.pthread_sigmask`` does not exist. Multiprocessing's resource tracker is
    started first: its start unblocks SIGINT in the thread that starts it."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return

    resource_tracker.ensure_running()
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def window(executor: cf.Executor, pending: int) -> int:
    """How many instances to keep submitted at once."""
    n = getattr(executor, "_max_workers", None)
    if isinstance(n, int) and n > 0:
        return 1 if isinstance(executor, InProcessExecutor) else 2 * n
    return max(pending, 1)  # e.g. Dask: let the scheduler hold the queue
