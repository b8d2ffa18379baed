"""Solver histories: a row per IPOPT iteration and per conic solve, recorded per solve (nested
solves included, concurrent ones apart), stored in HDF5 and read back checked."""

from __future__ import annotations

import threading
from pathlib import Path

import casadi as ca
import cvxpy as cp
import h5py
import numpy as np
import pytest

from nlp_isac.backends import conic, history, ipopt
from nlp_isac.core.errors import ResultsFileError
from nlp_isac.core.history import COLUMNS, SolverHistory
from nlp_isac.core.scenario import Scenario
from nlp_isac.io import results_file
from nlp_isac.methods import api

SMALL = Scenario(slots=6, antennas=4)


def _rosenbrock() -> ca.Function:
    x = ca.SX.sym("x", 2)
    nlp = {"x": x, "f": (1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2, "g": x[0] + x[1]}
    return ipopt.nlpsol("rosen", nlp, ipopt.cache_key({}))


def test_an_ipopt_call_gives_a_row_per_iteration_with_ipopts_own_numbers() -> None:
    solver = _rosenbrock()
    with history.recording() as rec:
        solver(x0=[-1.2, 1.0], lbg=-10, ubg=10)
        st = ipopt.solve_stats(solver)
    h = rec.table()
    its = solver.stats()["iterations"]
    assert st.iterations >= 5 and len(h) == st.iterations + 1     # iteration 0 is the start
    np.testing.assert_array_equal(h.iteration, np.arange(st.iterations + 1))
    np.testing.assert_array_equal(h.objective, its["obj"])
    np.testing.assert_array_equal(h.mu, its["mu"])
    np.testing.assert_array_equal(h.alpha_pr, its["alpha_pr"])
    assert set(h.solver) == {"ipopt"} and set(h.name) == {"rosen"}
    assert set(h.status) == {"converged"} and set(h.call) == {0}
    assert h.objective[0] == pytest.approx(24.2)   # f(-1.2, 1) = 2.2^2 + 100 * 0.44^2
    assert h.objective[-1] == pytest.approx(0.0, abs=1e-12)   # the minimum at (1, 1)


def test_a_conic_solve_is_one_row_and_nothing_is_kept_outside_a_recording() -> None:
    x = cp.Variable()
    prob = cp.Problem(cp.Minimize(cp.square(x - 3) + 1), [x >= 0])
    conic.solve(prob, "clarabel", {})      # outside: not recorded anywhere
    with history.recording() as rec:
        conic.solve(prob, "clarabel", {})
        conic.solve(prob, "scs", {"eps_abs": 1e-9, "eps_rel": 1e-9})
    h = rec.table()
    assert len(h) == 2 and h.call.tolist() == [0, 1]
    assert h.solver.tolist() == ["clarabel", "scs"]
    assert h.objective == pytest.approx([1.0, 1.0], abs=1e-6) and (h.iteration > 0).all()
    assert np.isnan(h.inf_pr).all()


def test_recordings_nest_and_threads_keep_their_own() -> None:
    solver = _rosenbrock()
    tables: dict[str, SolverHistory] = {}

    def work(name: str, calls: int) -> None:
        own = _rosenbrock()     # a CasADi function is not to be called from two threads at once
        with history.recording() as rec:
            for _ in range(calls):
                own(x0=[-1.2, 1.0], lbg=-10, ubg=10)
                ipopt.solve_stats(own)
        tables[name] = rec.table()

    with history.recording() as outer:
        with history.recording() as inner:
            solver(x0=[0.0, 0.0], lbg=-10, ubg=10)
            ipopt.solve_stats(solver)
        solver(x0=[0.0, 0.0], lbg=-10, ubg=10)
        ipopt.solve_stats(solver)
        threads = [threading.Thread(target=work, args=(str(k), k)) for k in (1, 2, 3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert inner.table().calls == 1 and outer.table().calls == 2   # threads not in outer
    assert [tables[str(k)].calls for k in (1, 2, 3)] == [1, 2, 3]


def test_joint_nlp_holds_a_row_per_ipopt_iteration_and_the_file_keeps_it(
        tmp_path: Path) -> None:
    r = api.solve(SMALL, "proposed", "joint_nlp_from_ao")
    assert r.verified
    h = r.solver_history
    ip = h.of("ipopt")
    for call in np.unique(ip.call):             # each IPOPT call: iterations 0..I
        its = ip.iteration[ip.call == call]
        np.testing.assert_array_equal(its, np.arange(len(its)))
    assert len(ip) >= r.stats.get("ipopt_iterations", r.iterations)
    assert len(h.of("clarabel")) > 0            # the AO start's conic solves are included
    assert np.all(np.diff(h.call) >= 0)
    path = results_file.write_results(tmp_path / "r.h5", SMALL, [r])
    _, back = results_file.read_results(path)
    got = back[("proposed", "joint_nlp_from_ao")].solver_history
    for c in COLUMNS:
        np.testing.assert_array_equal(getattr(got, c), getattr(h, c), err_msg=c)
    ds = r.to_xarray()
    assert ds["solver_inf_pr"].dims == ("history_row",) and ds.sizes["history_row"] == len(h)


@pytest.mark.parametrize("damage", ["length", "dtype", "missing"])
def test_a_damaged_history_is_refused_naming_it(tmp_path: Path, damage: str) -> None:
    r = api.solve(SMALL, "mrt", "ao")
    assert len(r.solver_history) > 0
    path = results_file.write_results(tmp_path / "r.h5", SMALL, [r])
    with h5py.File(path, "a") as f:
        g = f["solutions/mrt/ao/solver_history"]
        del g["mu"]
        if damage == "length":
            g["mu"] = np.zeros(len(r.solver_history) + 1)
        elif damage == "dtype":
            g["mu"] = np.array(["x"] * len(r.solver_history), dtype=object)
    with pytest.raises(ResultsFileError, match="solver_history"):
        results_file.read_results(path)


def test_a_file_without_the_group_reads_an_empty_history(tmp_path: Path) -> None:
    r = api.solve(SMALL, "mrt", "ao")
    path = results_file.write_results(tmp_path / "r.h5", SMALL, [r])
    with h5py.File(path, "a") as f:
        del f["solutions/mrt/ao/solver_history"]
    _, back = results_file.read_results(path)
    assert len(back[("mrt", "ao")].solver_history) == 0


@pytest.mark.slow  # (the suite's 10 minutes: -m slow runs it)
def test_vv_prints_the_solvers_logs_on_stderr_only(tmp_path: Path) -> None:
    """``-vv``: IPOPT's own iteration log reaches stderr, never the --json document on
    stdout; without it no solver log is printed; the results are the same."""
    import json
    import subprocess
    import sys

    toml = tmp_path / "s.toml"
    toml.write_text(SMALL.to_toml(), encoding="utf-8")
    out = {}
    for flag in ("-vv", "-q"):
        p = subprocess.run([sys.executable, "-m", "nlp_isac", "run", "--scenario", str(toml),
                            "--schemes", "proposed", "--method", "joint_nlp", "--json",
                            "--out", str(tmp_path / f"r{flag}.h5"), flag],
                           capture_output=True, text=True, timeout=300, check=False)
        assert p.returncode == 0, p.stderr[-2000:]
        doc = json.loads(p.stdout)                 # stdout is the JSON document alone
        out[flag] = (doc["results"][0]["avg_secrecy_rate_bps_hz"], p.stderr)
    assert "iter    objective    inf_pr" in out["-vv"][1]
    assert "inf_pr" not in out["-q"][1]
    assert out["-vv"][0] == out["-q"][0]
