"""``nlp-isac sweep``: the Monte Carlo study of the average secrecy rate versus M.

Examples
--------
::

    nlp-isac sweep --antennas 4,6,...,18 --runs 100 --seed 1 --out sweep.h5 --workers 2
    nlp-isac sweep --antennas 4,6 --runs 5 --seed 1 --out s.h5 --scheduler local --workers 4
    nlp-isac sweep ... --scheduler tcp://10.0.0.5:8786     # an existing Dask cluster
    nlp-isac sweep --antennas 4 --runs 20 --targets 2 --eavesdroppers 3 --method joint_nlp \
        --out multi.h5                 # 2 targets and 3 eavesdroppers placed per run

Run the same command again to resume an interrupted sweep.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from nlp_isac.cli.commands import common
from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.schemes import default_schemes
from nlp_isac.io import h5
from nlp_isac.methods import api, registry
from nlp_isac.study import executors, sweep
from nlp_isac.study.analysis import summarize
from nlp_isac.study.data import ERROR, SweepConfig, SweepData

#: The flag of each `SweepConfig` field, as the config's messages name it to a user here.
FLAGS = {name: f"--{name}" for name in ("antennas", "runs", "seed", "targets",
                                        "eavesdroppers", "schemes", "method")}


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``nlp-isac sweep``."""
    p.add_argument("--antennas", default="4,6,...,18", metavar="LIST",
                   help="antenna numbers M: '4,6,8', '4,6,...,18' or '4:18:2' "
                   "(default: the paper's 4,6,...,18)")
    p.add_argument("--runs", type=int, default=100, help="Monte Carlo runs (default 100)")
    p.add_argument("--seed", type=int, default=1, help="seed of the node positions (default 1)")
    p.add_argument("--targets", type=int, default=None, metavar="T",
                   help="targets drawn per run (default: those of --scenario, 1 for the "
                   "paper)")
    p.add_argument("--eavesdroppers", type=int, default=None, metavar="J",
                   help="eavesdroppers drawn per run (default: those of --scenario, 1 for "
                   "the paper); error radii and thresholds come from --scenario")
    common.add_out(p, required=True,
                   help="sweep HDF5 file (resumed when it exists with the same settings)")
    add_execution_arguments(p)


def add_execution_arguments(p: argparse.ArgumentParser) -> None:
    """Options shared with ``nlp-isac reproduce``: schemes, method, scenario, executor."""
    common.add_schemes(p, None, "comma-separated schemes (default: all four, or those the "
                       "method applies to)")
    common.add_method(p)
    common.add_scenario(p, help="base scenario TOML (start/end, altitude, power, ...); node "
                        "positions and M are set per run (default: the paper's)")
    common.add_options(p)
    common.add_workers(p, default=None, help="run on K local worker processes (one BLAS "
                       "thread each); with --scheduler local, the number of Dask workers "
                       "(default: in-process)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run on a Dask cluster: a scheduler address (tcp://host:8786) or "
                   "'local' for a LocalCluster of --workers processes (needs dask[distributed])")
    common.add_verbosity(p)


def config_from_args(args: argparse.Namespace, *, antennas: tuple[int, ...] | None = None,
                     runs: int | None = None) -> SweepConfig:
    """Build and validate the `SweepConfig` of the command line (ScenarioError on bad input)."""
    base = common.load_scenario(args.scenario)
    # checked and converted (1 -> 1.0 for a float option), so that equal settings give an
    # equal sweep file and a resume is not refused over a spelling
    options = registry.validate_options(args.method, common.parse_options(args.options))
    if args.schemes is None:
        entry = api.methods().get(args.method)
        names = tuple(s for s in default_schemes() if entry is None or s in entry.schemes)
    else:
        names = tuple(s.strip() for s in args.schemes.split(",") if s.strip())
    ants = antennas if antennas is not None else common.parse_int_list(args.antennas)
    cfg = SweepConfig(antennas=ants, runs=args.runs if runs is None else runs,
                              seed=args.seed, schemes=names, method=args.method, base=base,
                              options=options, targets=getattr(args, "targets", None),
                              eavesdroppers=getattr(args, "eavesdroppers", None))
    cfg.validate(FLAGS)
    return cfg


@contextlib.contextmanager
def executor_from_args(args: argparse.Namespace, tasks: int | None = None
                       ) -> Iterator[cf.Executor | None]:
    """The executor chosen by ``--workers``/``--scheduler`` (None: in-process); local workers
    are capped at the CPUs and at ``tasks`` (`nlp_isac.cli.commands.common.useful_workers`)."""
    if args.workers is not None and args.workers < 1:
        raise ScenarioError("--workers", f"is {args.workers}", "use at least 1 worker")
    workers = args.workers
    if args.scheduler == "local" or (workers is not None and not args.scheduler):
        workers = common.useful_workers(workers or 2, tasks)
    if args.scheduler:
        with executors.dask_executor(args.scheduler, workers or 2) as ex:
            yield ex
    elif workers is not None:
        with executors.local_process_pool(workers) as ex:
            yield ex
    else:
        yield None


def execute(cfg: SweepConfig, out: Path, args: argparse.Namespace
            ) -> SweepData:
    """Run the sweep of ``cfg`` into ``out`` with the executor and progress of ``args``."""
    progress = common.SweepProgress(verbose=bool(args.verbose))
    tasks = len(cfg.antennas) * cfg.runs
    with common.sigterm_as_interrupt(), common.solver_output_to_stderr(), \
            executor_from_args(args, tasks) as ex, progress.active():
        try:
            return sweep.run_sweep(cfg, out, executor=ex,
                                   progress=None if args.quiet else progress)
        except cf.BrokenExecutor as exc:
            raise SweepAborted(f"a worker process died ({exc}); the finished runs are in "
                               f"{out}, run the same command to resume") from exc


class SweepAborted(RuntimeError):
    """The executor broke (a worker died); finished runs are stored."""


def report(data: SweepData, stream: Any = None) -> int:
    """Print per-M means and status counts; return 1 when a run failed, else 0."""
    stream = stream or sys.stdout
    summ = summarize(data)
    cfg = data.config
    width = max(len(s) for s in cfg.schemes)
    nodes = "" if cfg.roles == h5.PAPER_ROLES else (
        f", {cfg.targets} target{'s' if cfg.targets > 1 else ''} and {cfg.eavesdroppers} "
        f"eavesdropper{'s' if cfg.eavesdroppers > 1 else ''} per run")
    stream.write(f"average secrecy rate (bps/Hz), mean over verified runs [n], method "
                 f"{cfg.method}{nodes}\n")
    stream.write(" " * (width + 2) + "".join(f"{'M=' + str(m):>14}" for m in cfg.antennas)
                 + "\n")
    for s, name in enumerate(cfg.schemes):
        cells = "".join(
            f"{summ['mean'][s, k]:>9.3f} [{int(summ['n'][s, k]):>2}]"
            if np.isfinite(summ["mean"][s, k]) else f"{'-':>14}"
            for k in range(len(cfg.antennas)))
        stream.write(f"{name:<{width + 2}}{cells}\n")
    counts = data.counts()
    stream.write("runs by status: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
                 + "\n")
    bad = sum(v for k, v in counts.items() if k in ("failed", ERROR))
    return 1 if bad else 0


def run(args: argparse.Namespace) -> int:
    """Entry point of ``nlp-isac sweep``."""
    cfg = config_from_args(args)
    common.check_out(args.out, inputs=[args.scenario])  # a foreign file: read_sweep refuses
    try:
        data = execute(cfg, args.out, args)
    except SweepAborted as exc:
        print(f"nlp-isac: error: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {args.out}")
    return report(data)
