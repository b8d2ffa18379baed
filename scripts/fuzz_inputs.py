"""Fuzz the command line's inputs: TOML values, option JSON, and attribute, value and shape
tampering of a results file and of a sweep file, each case run as the CLI
(`nlp_isac.cli.app.main` in-process, a few as subprocesses), from a seeded numpy generator.

Asserted on every case: exit status 0, 1 or 2 and no traceback; no hang (a 30 s alarm per
case); no design reported verified unless the independent verifier passes it on the file's
arrays with that objective; no lost file (a file kept in the output folder and the inputs
unchanged, unless the command's own output). Input cases stop before solving: the solve is
replaced by a sentinel that records the inputs got through validation (``--solve N`` lets
the first N of them solve for real).

Usage::

    python scripts/fuzz_inputs.py                 # 2,000 cases, data/fuzz_inputs.json
    python scripts/fuzz_inputs.py --cases 50 --no-write

Writes ``data/fuzz_inputs.json`` (counts per kind and outcome, failures, provenance) and
renders the docs block ``fuzz-inputs`` (`scripts/docs_blocks.py`). Exit 1 on any failure.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import math
import signal
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

import h5py
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from nlp_isac.cli import app  # noqa: E402
from nlp_isac.core.scenario import Scenario  # noqa: E402
from nlp_isac.core.schemes import SCHEMES  # noqa: E402
from nlp_isac.io import provenance, results_file  # noqa: E402
from nlp_isac.methods import api  # noqa: E402
from nlp_isac.model.verify import verify  # noqa: E402
from nlp_isac.study import sweep_file  # noqa: E402
from nlp_isac.study.data import InstanceResult, SweepConfig, SweepData  # noqa: E402

CASE_TIMEOUT_S = 30
KINDS = ("toml", "options", "results", "sweep")
FIELDS = tuple(Scenario.field_names())
OPTION_KEYS = {"ao": ("max_outer", "tolerance", "patience", "time_limit_s"),
               "beamforming": ("solver", "max_iterations", "tolerance", "solver_options",
                               "margin", "subspace"),
               "ipopt": ("max_iter", "tol", "mu_strategy", "hsllib", "linear_solver",
                         "output_file", "print_level", "obj_scaling_factor", "bogus"),
               "trajectory": ("solver", "max_iterations"), "bogus": ("x",)}


class Hang(Exception):
    """A case ran past `CASE_TIMEOUT_S`."""


class WouldSolve(Exception):
    """The inputs passed validation (a fast case stops here)."""


def value(rng: np.random.Generator):
    """A hostile or plain JSON/TOML-able value."""
    pool = [0, -1, 1, 2, 10**12, -10**30, 1e308, -1e-320, 0.5, 3.3, float("nan"),
            float("inf"), -float("inf"), "", "x", "clarabel", "mumps", "a" * 300, True, False,
            [], [1.0, 2.0], [[1.0, 2.0]], [1.0, float("nan")], {"a": 1}, None, 50.0, -200.0]
    v = pool[int(rng.integers(len(pool)))]
    if rng.random() < 0.3 and isinstance(v, int | float) and not isinstance(v, bool):
        v = float(rng.normal() * 10.0 ** int(rng.integers(-3, 8)))
    return v


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) \
            else repr(v)
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return '""' if v is None else json.dumps(v) if isinstance(v, str) else str(v)


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = app.main(argv)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 2
    return int(code), out.getvalue(), err.getvalue()


def snapshot(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


class Fuzzer:
    def __init__(self, work: Path, seed: int, solves: int) -> None:
        self.work, self.rng, self.solves = work, np.random.default_rng(seed), solves
        self.counts: Counter[str] = Counter()
        self.failures: list[dict] = []
        self.subprocesses = 0
        self.sc = Scenario(slots=6)
        self.results_h5 = work / "inputs" / "r.h5"
        self.sweep_h5 = work / "inputs" / "s.h5"
        self.results_h5.parent.mkdir(parents=True)
        good = api.solve(self.sc, "mrt", "ao", options={"ao": {"max_outer": 1}})
        results_file.write_results(self.results_h5, self.sc, [good])
        cfg = SweepConfig(antennas=(2, 3), runs=2, seed=3, base=self.sc,
                          schemes=("proposed", "mrt"), options={"ao": {"max_outer": 1}})
        data = SweepData.empty(cfg)
        for k in range(2):
            for r in range(2):
                data.record(InstanceResult(k, r, np.array([3.0, 2.0]), ("converged",
                            "converged"), np.array([1.0, 1.0]), np.array([2, 2]), ("", ""),
                            2.0))
        sweep_file.write_sweep(self.sweep_h5, data)

    # ------------------------------------------------------------------ one case
    def case(self, kind: str, i: int, subprocess_run: bool) -> None:
        d = self.work / f"c{i}"
        d.mkdir()
        out = d / "out"
        out.mkdir()
        (out / "keep.txt").write_text("a user's file\n")
        argv, inputs = getattr(self, f"_{kind}")(d, out)
        before = snapshot(d)
        signal.alarm(CASE_TIMEOUT_S)
        try:
            if subprocess_run:
                self.subprocesses += 1
                p = subprocess.run([sys.executable, "-m", "nlp_isac", *argv], cwd=d,
                                   capture_output=True, text=True, timeout=CASE_TIMEOUT_S,
                                   env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
                code, stdout, stderr = p.returncode, p.stdout, p.stderr
            else:
                code, stdout, stderr = run_cli(argv)
            outcome = f"exit {code}"
        except WouldSolve:
            code, stdout, stderr, outcome = 0, "", "", "validated"
        except (Hang, subprocess.TimeoutExpired):
            return self.fail(kind, i, argv, "hang over 30 s")
        except BaseException as exc:  # noqa: BLE001 - any escape is a finding
            return self.fail(kind, i, argv, f"escaped {type(exc).__name__}: {exc}"[:300])
        finally:
            signal.alarm(0)
        self.counts[f"{kind}: {outcome}"] += 1
        if "Traceback" in stderr or code not in (0, 1, 2):
            return self.fail(kind, i, argv, f"exit {code}: {stderr[-300:]}")
        after = snapshot(d)
        lost = [n for n, h in before.items() if after.get(n) != h and n in inputs]
        if lost:
            return self.fail(kind, i, argv, f"changed or lost {lost}")
        if stdout.lstrip().startswith("{"):  # --json: a verified result has a finite rate
            with contextlib.suppress(ValueError):
                for r in json.loads(stdout).get("results", []):
                    if r.get("verified") and not math.isfinite(
                            float(r.get("avg_secrecy_rate_bps_hz") or "nan")):
                        return self.fail(kind, i, argv, f"verified with rate {r}"[:300])
        if kind == "results" and (out / "designs.csv").exists():
            self.check_verified(kind, i, argv, d / "r.h5", out / "designs.csv")
        shutil_rm(d)

    def fail(self, kind: str, i: int, argv: list[str], what: str) -> None:
        self.counts[f"{kind}: FAILURE"] += 1
        self.failures.append({"kind": kind, "case": i, "argv": argv[:8], "what": what})

    def check_verified(self, kind: str, i: int, argv: list[str], h5: Path, csv: Path) -> None:
        """A row reported verified must pass the verifier on the file's arrays, with the
        verifier's objective."""
        import csv as csv_mod
        rows = list(csv_mod.DictReader(csv.open()))
        for row in rows:
            if row.get("verified") != "True":
                continue
            try:
                with h5py.File(h5, "r") as f:
                    g = f[f"solutions/{row['scheme']}/{row['method']}"]
                    arrays = [g[n][()] for n in ("trajectory_m", "b", "A_s")]
                v = verify(self.sc, *arrays,
                           caps=SCHEMES[row["scheme"]].sensing_security)
            except Exception as exc:  # noqa: BLE001
                return self.fail(kind, i, argv, f"verified row, arrays unreadable: {exc}")
            rate = float(row["avg_secrecy_rate_bps_hz"] or "nan")
            if not (v.ok and math.isclose(rate, v.objective, rel_tol=1e-9)):
                return self.fail(kind, i, argv, f"reported verified {rate} but the verifier "
                                 f"says ok={v.ok} {v.objective}")

    # ------------------------------------------------------------------ generators
    def _toml(self, d: Path, out: Path) -> tuple[list[str], set[str]]:
        lines = ["slots = 6", "antennas = 2"] if self.rng.random() < 0.05 else []
        for _ in range(int(self.rng.integers(0 if lines else 1, 4))):
            name = FIELDS[int(self.rng.integers(len(FIELDS)))] if self.rng.random() < 0.9 \
                else "bogus_field"
            lines.append(f"{name} = {toml_value(value(self.rng))}")
        if self.rng.random() < 0.05:
            lines.append("[[broken")
        (d / "s.toml").write_text("\n".join(lines) + "\n")
        return (["run", "--scenario", str(d / "s.toml"), "--schemes", "mrt", "--out",
                 str(out / "r.h5"), "-q", "--json", "--options", '{"ao": {"max_outer": 1}}'],
                {"s.toml", "out/keep.txt"})

    def _options(self, d: Path, out: Path) -> tuple[list[str], set[str]]:
        opts: dict = {}
        for _ in range(int(self.rng.integers(1, 3))):
            sec = list(OPTION_KEYS)[int(self.rng.integers(len(OPTION_KEYS)))]
            keys = OPTION_KEYS[sec]
            opts.setdefault(sec, {})[keys[int(self.rng.integers(len(keys)))]] = value(self.rng)
        text = json.dumps(opts) if self.rng.random() < 0.95 else "{not json"
        method = ("ao", "ao_ipopt", "joint_nlp")[int(self.rng.integers(3))]
        scheme = "proposed" if method == "joint_nlp" else "mrt"
        return (["run", "--schemes", scheme, "--method", method, "--out", str(out / "r.h5"),
                 "-q", "--options", text], {"out/keep.txt"})

    def _tamper(self, src: Path, dst: Path, group: str, names: list[str]) -> None:
        dst.write_bytes(src.read_bytes())
        with h5py.File(dst, "r+") as f:
            g = f[group]
            for _ in range(int(self.rng.integers(1, 3))):
                with contextlib.suppress(Exception):  # a tampering h5py refuses: skip it
                    self._tamper_one(g, names)

    def _tamper_one(self, g: h5py.Group, names: list[str]) -> None:
        r, name = self.rng.random(), names[int(self.rng.integers(len(names)))]
        if r < 0.3 and g.attrs:
            keys = list(g.attrs)
            pool = ['{"solve_time_s": "slow"}', "[1, 2", "x", 99.0, np.nan, -1, 1, 0,
                    np.arange(3.0), "converged", "bogus"]
            g.attrs[keys[int(self.rng.integers(len(keys)))]] = pool[
                int(self.rng.integers(len(pool)))]
        elif r < 0.55 and name in g:
            arr = g[name][()]
            if np.ndim(arr) and np.issubdtype(np.asarray(arr).dtype, np.number):
                arr = np.array(arr)
                at = int(self.rng.integers(arr.size))
                if np.issubdtype(arr.dtype, np.integer):
                    arr.flat[at] = [-5, 10**9, 2, 0][int(self.rng.integers(4))]
                else:
                    arr.flat[at] *= [3.0, np.nan, -1.0, 1e300][int(self.rng.integers(4))]
                g[name][...] = arr
        elif r < 0.8 and name in g:
            shape = tuple(int(n) for n in self.rng.integers(0, 5, size=int(
                self.rng.integers(0, 4))))
            attrs = dict(g[name].attrs)
            del g[name]
            g.create_dataset(name, data=np.zeros(shape))
            for k, v in attrs.items():
                with contextlib.suppress(Exception):
                    g[name].attrs[k] = v
        elif name in g:
            del g[name]

    def _results(self, d: Path, out: Path) -> tuple[list[str], set[str]]:
        names = ["trajectory_m", "b", "A_s", "objective_history", "secrecy_rate_bps_hz"]
        self._tamper(self.results_h5, d / "r.h5", "solutions/mrt/ao", names)
        return (["export", "--results", str(d / "r.h5"), "--out", str(out)],
                {"r.h5", "out/keep.txt"})

    def _sweep(self, d: Path, out: Path) -> tuple[list[str], set[str]]:
        names = ["avg_secrecy_rate_bps_hz", "status", "solve_time_s", "iterations",
                 "positions_m", "instance_time_s", "antennas", "row_sha256"]
        self._tamper(self.sweep_h5, d / "r.h5", "sweep", names)
        return (["export", "--results", str(d / "r.h5"), "--out", str(out)],
                {"r.h5", "out/keep.txt"})


def shutil_rm(d: Path) -> None:
    import shutil
    shutil.rmtree(d, ignore_errors=True)


def fuzz(cases: int, seed: int = 0, solves: int = 2, subprocesses: int = 4) -> dict:
    """Run ``cases`` cases (kinds in turn); returns the summary."""
    def alarm(signum, frame):
        raise Hang()

    old = signal.signal(signal.SIGALRM, alarm)
    real = api.solve_schemes
    solved = [0]

    def gate(*args, **kwargs):
        if solved[0] < solves:
            solved[0] += 1
            return real(*args, **kwargs)
        raise WouldSolve()

    api.solve_schemes = gate
    try:
        with tempfile.TemporaryDirectory(prefix="nlp_isac-fuzz-") as tmp:
            fz = Fuzzer(Path(tmp), seed, solves)
            for i in range(cases):
                kind = KINDS[i % len(KINDS)]  # subprocesses: the read paths (they do not solve)
                fz.case(kind, i, subprocess_run=i < 4 * subprocesses and kind in ("results",
                                                                                   "sweep"))
    finally:
        signal.signal(signal.SIGALRM, old)
        api.solve_schemes = real
    return {"cases": cases, "seed": seed, "solved": solved[0], "subprocesses": fz.subprocesses,
            "counts": dict(sorted(fz.counts.items())), "failures": fz.failures}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    summary = fuzz(args.cases, args.seed)
    print(json.dumps(summary, indent=1))
    if not args.no_write:
        out = REPO / "data" / "fuzz_inputs.json"
        previous = json.loads(out.read_text()) if out.exists() else None
        out.write_text(json.dumps(provenance.stamp(summary, previous), indent=1) + "\n")
        subprocess.run([sys.executable, str(REPO / "scripts" / "docs_blocks.py"), "--write",
                        "fuzz-inputs"], cwd=REPO, check=False)
    return 1 if summary["failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
