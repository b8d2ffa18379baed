"""Worker processes die with their driver, SIGTERM stops every command like Ctrl-C, and a
bad ``--scheduler`` is a bounded, one-line error."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.scenario import Scenario
from nlp_isac.study import executors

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


def test_workers_die_with_a_sigkilled_driver(tmp_path: Path, tiny: Path) -> None:
    p = start(sweep_args(tiny, "s.h5", "--workers", "2", "-q"), tmp_path)
    workers: set[int] = set()
    try:
        assert wait_for(lambda: len(children(p.pid)) >= 2, 60), "workers did not start"
        time.sleep(1.0)
        workers = children(p.pid)                 # the workers and the resource tracker
        os.kill(p.pid, signal.SIGKILL)
        p.wait(10)
        survivors = [w for w in workers if not wait_for(lambda w=w: not alive(w), 5.0)]
        assert survivors == [], "workers outlived their driver"
    finally:
        for w in workers | children(p.pid):       # orphans hold the pipes open: end them
            if alive(w):
                os.kill(w, signal.SIGKILL)
        p.kill()
        p.communicate(timeout=30)


def test_watchdog_exits_when_the_parent_is_gone() -> None:
    code = ("import sys, time; from nlp_isac.study.executors import watch_parent; "
            "watch_parent(int(sys.argv[1]), 0.05); time.sleep(60)")
    # the watched process's parent is a shell that exits at once: the watchdog must notice
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    sh = subprocess.run(["sh", "-c", f"{sys.executable} -c \"{code}\" $$ >/dev/null 2>&1 & "
                         "echo $!"], capture_output=True, text=True, env=env, timeout=30)
    pid = int(sh.stdout.split()[0])
    assert wait_for(lambda: not alive(pid), 10.0)


def test_sigterm_stops_compare_and_its_workers(tmp_path: Path, tiny: Path) -> None:
    pool = min(2, os.cpu_count() or 1)           # --workers is capped at the CPUs
    p = start(["compare", "--scenario", str(tiny), "--out", "c.h5", "--methods",
               "ao,ao_ipopt", "--workers", str(pool), "-q"], tmp_path)
    try:
        if pool > 1:
            assert wait_for(lambda: len(children(p.pid)) >= 2, 60), "workers did not start"
        else:
            time.sleep(3.0)
        workers = children(p.pid)
        time.sleep(0.5)
        os.kill(p.pid, signal.SIGTERM)
        _, err = p.communicate(timeout=30)
    finally:
        p.kill()
    assert p.returncode == 130, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines == ["nlp-isac: interrupted"], err
    assert wait_for(lambda: not any(alive(w) for w in workers), 5.0)


def test_ctrl_c_with_a_local_dask_cluster_prints_one_line(tmp_path: Path, tiny: Path) -> None:
    import distributed  # noqa: F401  (installed by the test extra: missing is a failure)

    p = start(sweep_args(tiny, "d.h5", "--scheduler", "local", "--workers", "1"), tmp_path)
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 90:         # the first finished instance
            line = p.stderr.readline()
            if "done," in line and " 0/" not in line:
                break
        os.killpg(p.pid, signal.SIGINT)           # a terminal's Ctrl-C: the whole group
        _, err = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == 130
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("nlp-isac: interrupted: "), err
    assert "instances are stored in d.h5" in lines[0]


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
                                                      runs: int, detail: str) -> None:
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


def stderr_lines(p: subprocess.Popen[str], timeout: float = 40.0) -> list[str]:
    """The non-empty stderr lines of ``p`` once it exits (within ``timeout`` s, else
    TimeoutExpired); its process group is killed in any case (workers left behind)."""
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
