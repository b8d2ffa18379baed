"""Worker processes die with their driver, SIGTERM stops every command like Ctrl-C, and a
bad ``--scheduler`` is a bounded, one-line error."""

from __future__ import annotations

import contextlib
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.scenario import Scenario
from nlp_isac.study import executors, sweep_file

REPO = Path(__file__).resolve().parents[1]
#: The command line in a child process; SIGINT gets Python's default handler even when this
#: test runs in the background (``cmd &`` leaves SIGINT ignored, and children inherit that)
CODE = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
        "from nlp_isac.cli.app import main; sys.exit(main())")


def start(args: list[str], cwd: Path, code: str = CODE) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO), "MPLBACKEND": "Agg"}
    return subprocess.Popen([sys.executable, "-c", code, *args], cwd=cwd, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)


def children(pid: int) -> set[int]:
    """Live (non-zombie) processes whose parent is ``pid``."""
    out = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            out.add(int(entry.name))
    return out


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] != "Z"


def wait_for(cond, timeout: float) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if cond():
            return True
        time.sleep(0.1)
    return cond()


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(Scenario(slots=6).to_toml(), encoding="utf-8")
    return path


def sweep_args(tiny: Path, out: str, *extra: str) -> list[str]:
    return ["sweep", "--antennas", "2,3", "--runs", "30", "--scenario", str(tiny), "--out",
            out, "--options", '{"ao": {"max_outer": 1}}', *extra]


#: Longest wait (s) for a child to be ready (its workers started, an instance finished, its
#: watchdog at work): generous, as a loaded machine may be slow; readiness ends it sooner.
READY_S = 90.0

#: Longest wait (s) for a child to exit after its Ctrl-C or SIGTERM: the product's own bound
#: (a Dask client, then its cluster, closed within DASK_CLOSE_TIMEOUT_S each) and 40 s for the
#: rest (a pool's workers joined, interpreter exit) on a loaded machine; a hang is for ever.
EXIT_S = 2 * executors.DASK_CLOSE_TIMEOUT_S + 40.0

#: A sweep's progress line for a finished instance (``-q`` not given, stderr no terminal).
DONE = re.compile(r"^sweep: (\d+)/(\d+) done, ")


class Stderr:
    """A child's stderr, read line by line by a thread as it comes: a test waits for the line
    that says the child is ready (`wait_for`), with a bound, instead of sleeping a fixed time;
    `rest` gives the lines that follow, once the child has exited."""

    def __init__(self, p: subprocess.Popen[str]) -> None:
        self.p = p
        self.seen: list[str] = []
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        assert self.p.stderr is not None
        for line in self.p.stderr:
            self._lines.put(line.rstrip("\n"))
        self._lines.put(None)

    def wait_for(self, pred: Callable[[str], object], timeout: float = READY_S) -> str:
        """The first line for which ``pred`` is true; AssertionError when the child exits or
        ``timeout`` seconds pass first (with what it printed)."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                line = self._lines.get(timeout=max(deadline - time.monotonic(), 0.0))
            except queue.Empty:
                raise AssertionError(f"no such line within {timeout:g} s: {self.seen}") from None
            if line is None:
                raise AssertionError(f"exited ({self.p.wait()}) first: {self.seen}")
            self.seen.append(line)
            if pred(line):
                return line

    def rest(self, timeout: float) -> list[str]:
        """The non-empty lines after the last `wait_for`, once the child has exited (within
        ``timeout`` s, else TimeoutExpired) and every process holding its stderr with it;
        `close` in any case."""
        try:
            self.p.wait(timeout)
            self._thread.join(timeout)
        finally:
            self.close()
        lines: list[str] = []
        while not self._lines.empty():
            line = self._lines.get()
            if line is not None and line.strip():
                lines.append(line)
        return lines

    def close(self) -> None:
        """Kill the child's process group (workers left behind; nothing if gone) and close
        its pipes; again: nothing."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.p.pid, signal.SIGKILL)
        self._thread.join(30)
        if self.p.returncode is None or not (self.p.stdout is None or self.p.stdout.closed):
            self.p.communicate()


@pytest.fixture
def dask_port_taken() -> Iterator[None]:
    """Dask's default scheduler HTTP port (127.0.0.1:8787) held, as another Dask cluster on the
    machine holds it (another suite, a second sweep): a local cluster must then say nothing
    about it ("Port 8787 is already in use" broke the one-line Ctrl-C message). Already held
    by someone else: the same case."""
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    with contextlib.suppress(OSError):
        sock.bind(("127.0.0.1", 8787))
        sock.listen()
    try:
        yield
    finally:
        sock.close()


def test_workers_die_with_a_sigkilled_driver(tmp_path: Path, tiny: Path) -> None:
    p = start(sweep_args(tiny, "s.h5", "--workers", "2"), tmp_path)
    err = Stderr(p)
    workers: set[int] = set()
    try:
        err.wait_for(DONE.match)                  # an instance finished: the workers run
        # both workers and the resource tracker (the pool spawns a worker per submit)
        assert wait_for(lambda: len(children(p.pid)) >= 3, READY_S), children(p.pid)
        workers = children(p.pid)
        os.kill(p.pid, signal.SIGKILL)
        p.wait(10)
        # a worker still starting exits in its initializer (its parent is gone), when a loaded
        # machine lets it get there: a generous bound, met at once by a running worker
        assert wait_for(lambda: not any(alive(w) for w in workers), READY_S), \
            "workers outlived their driver"
    finally:
        for w in workers | children(p.pid):       # orphans hold the pipes open: end them
            if alive(w):
                os.kill(w, signal.SIGKILL)
        err.close()


def test_watchdog_exits_when_the_parent_is_gone() -> None:
    code = ("import sys, time; from nlp_isac.study.executors import watch_parent; "
            f"watch_parent(int(sys.argv[1]), 0.05); time.sleep({10 * READY_S:g})")
    # the watched process's parent is a shell that exits at once: the watchdog must notice
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    sh = subprocess.run(["sh", "-c", f"{sys.executable} -c \"{code}\" $$ >/dev/null 2>&1 & "
                         "echo $!"], capture_output=True, text=True, env=env, timeout=30)
    pid = int(sh.stdout.split()[0])
    # the process exits in watch_parent, once it has started and imported nlp_isac: as late as
    # a loaded machine lets it (a generous bound, not a fixed time; its sleep outlasts the
    # bound, so only the watchdog ends it in time)
    try:
        assert wait_for(lambda: not alive(pid), READY_S)
    finally:
        if alive(pid):
            os.kill(pid, signal.SIGKILL)


def test_sigterm_stops_compare_and_its_workers(tmp_path: Path, tiny: Path) -> None:
    pool = min(2, os.cpu_count() or 1)           # --workers is capped at the CPUs
    p = start(["compare", "--scenario", str(tiny), "--out", "c.h5", "--methods",
               "ao,ao_ipopt", "--workers", str(pool), "-q" if pool > 1 else "-v"], tmp_path)
    err = Stderr(p)
    try:
        # ready: every worker spawned with the resource tracker (in the driver: inside the
        # wait), or in-process the AO at work (a SIGTERM before the command's handler is set
        # would kill it outright)
        if pool > 1:
            assert wait_for(lambda: len(children(p.pid)) >= pool + 1, READY_S), \
                "workers did not start"
        else:
            err.wait_for(lambda ln: "iteration" in ln)
        workers = children(p.pid)
        os.kill(p.pid, signal.SIGTERM)
        lines = err.rest(EXIT_S)
    finally:
        err.close()
    assert p.returncode == 130, lines
    assert [ln for ln in lines if not ln.startswith("  [")] == ["nlp-isac: interrupted"], lines
    assert wait_for(lambda: not any(alive(w) for w in workers), 5.0)


def test_ctrl_c_with_a_local_dask_cluster_prints_one_line(tmp_path: Path, tiny: Path,
                                                          dask_port_taken: None) -> None:
    import distributed  # noqa: F401  (installed by the test extra: missing is a failure)

    p = start(sweep_args(tiny, "d.h5", "--scheduler", "local", "--workers", "1"), tmp_path)
    err = Stderr(p)
    try:
        first = err.wait_for(DONE.match)          # the first finished instance
        os.killpg(p.pid, signal.SIGINT)           # a terminal's Ctrl-C: the whole group
        lines = err.rest(EXIT_S)
    finally:
        err.close()
    assert p.returncode == 130 and lines, lines
    assert err.seen[:-1] == ["sweep: 0/60 instances done, 60 to run"], err.seen  # no chatter
    # an instance that finished before the Ctrl-C took effect (the test is late on a loaded
    # machine, or the driver was committing it) is told and stored as usual; then one line
    *progress, last = lines
    assert all(DONE.match(ln) for ln in progress), lines
    stored = int(DONE.match(([first] + progress)[-1])[1])  # type: ignore[index]
    assert last == (f"nlp-isac: interrupted: {stored}/60 instances are stored in d.h5 (run the "
                    "same command to resume)"), lines
    assert int(sweep_file.read_sweep(tmp_path / "d.h5").finished().sum()) == stored


#: Child code sending a terminal's Ctrl-C (SIGINT to its process group) at a chosen moment
#: of a local-Dask sweep, then running the command line.
HOOKED = ("import os, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler)\n"
          "def ctrl_c(): os.killpg(0, signal.SIGINT)\n"
          "{hook}\n"
          "from nlp_isac.cli.app import main; sys.exit(main())")
#: The moment: while `concurrent.futures.wait` takes the futures' locks (as the original
#: loop does) for the first time, after the sixth; a KeyboardInterrupt raised there left
#: them held and Dask's event loop blocked on them, so the sweep never exited.
IN_WAIT = """
import concurrent.futures._base as cfb
def enter(self, fired=[]):
    for i, future in enumerate(self.futures):
        future._condition.acquire()
        if i == min(5, len(self.futures) - 1) and not fired:
            fired.append(1)
            ctrl_c()
cfb._AcquireFutures.__enter__ = enter
"""
#: The moment: the cluster and its worker are up, `LocalCluster()` returns (a Ctrl-C while
#: SIGINT was ignored for the workers' sake was lost and the sweep ran to its end).
IN_STARTUP = """
import distributed
class Cluster(distributed.LocalCluster):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        ctrl_c()
distributed.LocalCluster = Cluster
"""


STORED = ": 0/{runs} instances are stored in d.h5 (run the same command to resume)"


@pytest.mark.parametrize("hook, runs, detail", [(IN_WAIT, 30, STORED), (IN_STARTUP, 2, "")],
                         ids=["inside-wait", "cluster-startup"])
def test_ctrl_c_at_a_racy_moment_of_a_local_dask_sweep(tmp_path: Path, tiny: Path, hook: str,
                                                      runs: int, detail: str,
                                                      dask_port_taken: None) -> None:
    import distributed  # noqa: F401

    p = start(["sweep", "--antennas", "2", "--runs", str(runs), "--scenario", str(tiny),
               "--out", "d.h5", "--options", '{"ao": {"max_outer": 1}}', "--scheduler", "local",
               "--workers", "1", "-q"], tmp_path, HOOKED.format(hook=hook))
    lines = stderr_lines(p)                       # unfixed: hung for ever / ran every instance
    assert p.returncode == 130, lines
    assert lines == ["nlp-isac: interrupted" + detail.format(runs=runs)]
    assert (tmp_path / "d.h5").exists() == bool(detail)  # before the sweep: no file begun


def test_ctrl_c_inside_a_wait_of_compare_with_workers(tmp_path: Path, tiny: Path) -> None:
    """The same race with a process pool: `compare` printed its line, then hung for ever at
    exit (the pool's manager thread blocked on the locks left held)."""
    p = start(["compare", "--scenario", str(tiny), "--out", "c.h5", "--methods", "ao,ao_ipopt",
               "--workers", "2", "-q"], tmp_path, HOOKED.format(hook=IN_WAIT))
    lines = stderr_lines(p)
    assert p.returncode == 130, lines
    assert lines == ["nlp-isac: interrupted"]


#: A pool driven by `DeferredInterrupts.as_completed` with the same Ctrl-C inside a wait.
AS_COMPLETED = """
import time
from nlp_isac.study.executors import deferred_interrupts, local_process_pool
done = 0
try:
    with local_process_pool(2) as pool, deferred_interrupts() as interrupts:
        futures = [pool.submit(time.sleep, 0.3) for _ in range(8)]
        for fut in interrupts.as_completed(futures):
            fut.result()
            done += 1
finally:
    print(f"{done} done", file=sys.stderr)
"""


def test_as_completed_of_a_pool_survives_a_ctrl_c_inside_a_wait(tmp_path: Path) -> None:
    """The scripts' loops over a process pool: with `concurrent.futures.as_completed` the
    Ctrl-C left the futures' locks held and the process hung at exit; by
    `DeferredInterrupts.as_completed` it stops at the next wait with a KeyboardInterrupt
    (`concurrent.futures.as_completed` inside `deferred_interrupts` runs every task first)."""
    code = HOOKED.replace("from nlp_isac.cli.app import main; sys.exit(main())", "").format(
        hook=IN_WAIT) + AS_COMPLETED
    lines = stderr_lines(start([], tmp_path, code))
    assert lines and lines[-1] == "KeyboardInterrupt", lines
    assert lines[0] != "8 done", lines            # stopped at the wait, not after every task


def test_as_completed_yields_every_future_once() -> None:
    with executors.deferred_interrupts() as interrupts:
        pool = executors.InProcessExecutor()
        futures = [pool.submit(pow, 2, k) for k in range(5)]
        got = [f.result() for f in interrupts.as_completed(futures)]
    assert sorted(got) == [1, 2, 4, 8, 16]


def stderr_lines(p: subprocess.Popen[str], timeout: float = READY_S + EXIT_S) -> list[str]:
    """The non-empty stderr lines of ``p`` once it exits (within ``timeout`` s, else
    TimeoutExpired); its process group is killed in any case (workers left behind). The
    default covers a start-up on a loaded machine, then the exit after its own Ctrl-C (40 s
    left 20 s beyond the Dask close's own bound: about twice a start-up measured at load 8)."""
    try:
        _, err = p.communicate(timeout=timeout)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
    return [ln for ln in err.splitlines() if ln.strip()]


# --------------------------------------------------------------------------- --scheduler
@pytest.mark.parametrize("address", ["bogus", "http://127.0.0.1:8786", "tcp://host",
                                     "tcp://127.0.0.1:99999", "x" * 500])
def test_malformed_scheduler_address(address: str) -> None:
    with pytest.raises(ScenarioError) as info:
        executors.parse_scheduler_address(address)
    assert info.value.field == "--scheduler" and len(str(info.value)) < 200


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_refused_connection_says_so() -> None:
    from distributed import Client

    with pytest.raises(ScenarioError, match="connection refused"):
        executors.connect_scheduler(f"tcp://127.0.0.1:{free_port()}", Client, timeout_s=5)


def test_a_service_that_is_no_scheduler_is_given_up_in_bounded_time() -> None:
    """A server that accepts and never answers (as ``python -m http.server`` does to Dask's
    handshake; a Dask Client then hangs despite its timeout): bounded wait, one line."""
    from distributed import Client

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    port = server.getsockname()[1]
    conns: list[socket.socket] = []

    def accept() -> None:
        with server:
            while True:
                try:
                    c, _ = server.accept()
                except OSError:
                    return
                conns.append(c)

    threading.Thread(target=accept, daemon=True).start()
    box: dict[str, BaseException] = {}

    def connect() -> None:
        try:
            executors.connect_scheduler(f"tcp://127.0.0.1:{port}", Client, timeout_s=2)
        except BaseException as exc:  # noqa: BLE001 - inspected below
            box["error"] = exc

    t0 = time.monotonic()
    caller = threading.Thread(target=connect, daemon=True)
    caller.start()
    caller.join(15.0)
    assert not caller.is_alive(), "connect_scheduler hung"
    assert time.monotonic() - t0 < 8
    assert isinstance(box.get("error"), ScenarioError), box
    assert "did not answer as a Dask scheduler" in str(box["error"])
    server.close()
    for c in conns:
        c.close()


def test_workers_are_capped_at_the_useful_number(caplog: pytest.LogCaptureFixture) -> None:
    from nlp_isac.cli.commands import common

    cpus = os.cpu_count() or 1
    common.log.propagate = True
    try:
        with caplog.at_level("WARNING", logger="nlp_isac"):
            assert common.useful_workers(cpus + 62) == cpus
            assert common.useful_workers(8, tasks=1) == 1
            assert common.useful_workers(1, tasks=5) == 1
    finally:
        common.log.propagate = False
    notes = list(dict.fromkeys(r.getMessage() for r in caplog.records))  # once per handler
    assert len(notes) == 2 and all("capped at" in n for n in notes), notes
    assert f"--workers {cpus + 62} capped at {cpus} ({cpus} CPUs)" in notes[0]
