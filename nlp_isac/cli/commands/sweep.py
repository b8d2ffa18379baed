"""``nlp-isac sweep``: a Monte Carlo study over the antenna number M and any numeric
Scenario field, by one or several methods; its file grows.

Examples
--------
::

    nlp-isac sweep --antennas 4,6,...,18 --runs 100 --seed 1 --out sweep.h5 --workers 2
    nlp-isac sweep --vary p_max_w=0.25,0.5,1,2 --vary eavesdropper_error_m=0:10:6 --runs 5 \
        --methods ao,joint_nlp_from_ao --out power.h5     # a grid: 4 x 6 points, M = 4
    nlp-isac sweep --vary p_max_w=0.5,1 --vary gamma_e=1e-6,1e-5 --zip ... # 2 points
    nlp-isac sweep --antennas 4,6 --runs 5 --seed 1 --out s.h5 --scheduler local --workers 4
    nlp-isac sweep --antennas 4 --runs 20 --targets 2 --eavesdroppers 3 --method joint_nlp \
        --out multi.h5                 # 2 targets and 3 eavesdroppers placed per run
    nlp-isac sweep --antennas 4 --runs 20 --users 3 --out users.h5   # 3 users per run

Run the same command again to resume an interrupted sweep; run it with more runs, values,
methods or schemes to grow the file (only what is missing runs).
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import sys
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from nlp_isac.cli.commands import common
from nlp_isac.core.errors import ResultsFileError, ScenarioError, echo
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import default_schemes
from nlp_isac.io import h5
from nlp_isac.methods import api, registry
from nlp_isac.study import executors, sweep, sweep_file
from nlp_isac.study.analysis import summarize_rates
from nlp_isac.study.data import ERROR, PAPER_ANTENNAS, SweepConfig, SweepData, vary_fields

#: The flag of each `SweepConfig` field, as the config's messages name it to a user here.
FLAGS = {name: f"--{name}" for name in ("antennas", "runs", "seed", "targets",
                                        "eavesdroppers", "users", "schemes", "method",
                                        "vary", "continuation")}


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``nlp-isac sweep``."""
    p.add_argument("--antennas", default=None, metavar="LIST",
                   help="antenna numbers M: '4,6,8', '4,6,...,18' or '4:18:2' "
                   "(default: the paper's 4,6,...,18; with --vary, the scenario's M)")
    p.add_argument("--vary", action="append", default=None, metavar="FIELD=VALUES",
                   help="a numeric Scenario field and its values, 'p_max_w=0.5,1,2' or "
                   "'eavesdropper_error_m=0:10:6' (start:stop:count, evenly spaced); repeat "
                   "for a grid")
    p.add_argument("--zip", action="store_true",
                   help="zip the --vary lists (equal lengths) instead of taking their grid")
    p.add_argument("--continuation", default=None, metavar="FIELD",
                   help="also solve each point from the verified design of the point "
                   "before it along this --vary field (in its --vary order) and keep the "
                   "better of that and the cold solve")
    p.add_argument("--runs", type=int, default=100, help="Monte Carlo runs (default 100)")
    p.add_argument("--seed", type=int, default=1, help="seed of the node positions (default 1)")
    p.add_argument("--targets", type=int, default=None, metavar="T",
                   help="targets drawn per run (default: those of --scenario, 1 for the "
                   "paper)")
    p.add_argument("--eavesdroppers", type=int, default=None, metavar="J",
                   help="eavesdroppers drawn per run (default: those of --scenario, 1 for "
                   "the paper); error radii and thresholds come from --scenario")
    p.add_argument("--users", type=int, default=None, metavar="K",
                   help="users drawn per run (default: those of --scenario, 1 for the "
                   "paper); a run with coincident users or a user on an eavesdropper is "
                   "drawn again")
    common.add_out(p, required=True,
                   help="sweep HDF5 file (resumed when it exists with the same settings)")
    add_execution_arguments(p)


def add_execution_arguments(p: argparse.ArgumentParser) -> None:
    """Options shared with ``nlp-isac reproduce``: schemes, method, scenario, executor."""
    common.add_schemes(p, None, "comma-separated schemes (default: all four, or those the "
                       "method applies to)")
    common.add_method(p, None, "ao, or ao_ipopt where ao does not honour the points' disks "
                      "or energy budget")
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
    """Build and validate the `SweepConfig` of the command line (ScenarioError on bad input).

    ``--method`` (alias ``--methods``) may list several methods, comma-separated."""
    base = common.load_scenario(args.scenario)
    note = None
    if args.method is None:   # not named: ao, or the default method that solves every point
        args.method, note = _default_method(args, base, antennas)
    methods = tuple(m.strip() for m in str(args.method).split(",") if m.strip())
    if not methods:
        raise ScenarioError("--method", "is empty", "give e.g. ao or ao,joint_nlp_from_ao")
    raw = common.parse_options(args.options)
    # checked and converted (1 -> 1.0 for a float option), so that equal settings give an
    # equal sweep file and a resume is not refused over a spelling
    options = raw
    for method in methods:
        options = registry.validate_options(method, raw)
    skips: list[api.Skip] = []
    if args.schemes is None:   # the schemes some method solves; the others told, one line each
        planned, skipped = api.select(base, default_schemes(), methods, explicit=False)
        names = tuple(s for s in default_schemes() if any(s in v for v in planned.values()))
        skips = [k for k in skipped if k.scheme not in names]
    else:
        names = tuple(s.strip() for s in args.schemes.split(",") if s.strip())
    vary = parse_vary(getattr(args, "vary", None) or [])
    if antennas is not None:
        ants = antennas
    elif getattr(args, "antennas", None) is not None:
        ants = common.parse_int_list(args.antennas)
    else:
        ants = (base.antennas,) if vary else PAPER_ANTENNAS
    cfg = _sweep_config(args, base, antennas=ants, runs=args.runs if runs is None else runs,
                        schemes=names, methods=methods, options=options,
                        continuation=getattr(args, "continuation", None))
    if note is not None:      # once the settings are valid (a refusal comes alone)
        common.log.warning("nlp-isac: note: method %s (not ao: %s)", args.method, note)
    common.tell_skips(skips)
    return cfg


def _sweep_config(args: argparse.Namespace, base: Scenario, *, antennas: tuple[int, ...],
                  runs: int, schemes: tuple[str, ...], methods: tuple[str, ...],
                  options: Mapping[str, Any] | None = None,
                  continuation: str | None = None) -> SweepConfig:
    """The validated `SweepConfig` of these settings and the command line's node counts,
    varied fields and ``--zip`` (the real one, and the default-method probe's)."""
    cfg = SweepConfig(antennas=antennas, runs=runs, seed=args.seed, schemes=schemes,
                      methods=methods, base=base,
                      options={} if options is None else options,
                      targets=getattr(args, "targets", None),
                      eavesdroppers=getattr(args, "eavesdroppers", None),
                      users=getattr(args, "users", None),
                      vary=parse_vary(getattr(args, "vary", None) or []),
                      zipped=bool(getattr(args, "zip", False)), continuation=continuation)
    cfg.validate(FLAGS)
    return cfg


def _default_method(args: argparse.Namespace, base: Scenario,
                    antennas: tuple[int, ...] | None) -> tuple[str, str | None]:
    """`nlp_isac.methods.api.default_method` over the sweep's points (run 0 of each, with the
    drawn node counts and the varied fields): the first default method that solves the
    requested schemes everywhere it can, and why ``ao`` was passed over (None for ao). A
    sweep file that exists keeps its own methods (a resume adds none)."""
    out = getattr(args, "out", None)
    if out is not None and Path(out).is_file():   # a resume keeps the file's methods
        try:
            return ",".join(sweep_file.read_sweep(out, verify_designs=False).config.methods), None
        except (ResultsFileError, OSError, KeyError, ValueError):
            pass   # not a readable sweep: the checks below say so
    schemes = (default_schemes() if args.schemes is None else
               tuple(s.strip() for s in args.schemes.split(",") if s.strip()))
    try:
        probe = _sweep_config(args, base, antennas=antennas or (base.antennas,), runs=1,
                              schemes=tuple(schemes), methods=(api.DEFAULT_METHODS[0],))
        points = [probe.scenario(p, 0) for p in range(probe.n_points)]
    except (ScenarioError, ValueError):
        return api.DEFAULT_METHODS[0], None   # the real checks below say what is wrong
    picks = [api.default_method(sc, schemes) for sc in points]
    if all(c == api.DEFAULT_METHODS[0] for c, _ in picks):
        return api.DEFAULT_METHODS[0], None
    served = {m: sum(api.why_not(sc, n, m) is None for sc in points for n in schemes)
              for m in api.DEFAULT_METHODS}
    chosen = max(api.DEFAULT_METHODS, key=lambda m: (served[m], -api.DEFAULT_METHODS.index(m)))
    return chosen, (next(why for c, why in picks if why) if chosen != api.DEFAULT_METHODS[0]
                    else None)


def parse_vary(items: list[str]) -> tuple[tuple[str, tuple[float | int, ...]], ...]:
    """The ``--vary FIELD=VALUES`` flags: ``FIELD=v1,v2,...`` or ``FIELD=start:stop:count``
    (``count`` evenly spaced values from start to stop inclusive).

    Raises
    ------
    ScenarioError
        Naming ``--vary`` and the field: an unknown field (with the valid ones), unreadable
        values, more than `nlp_isac.cli.commands.common.MAX_LIST_VALUES` values, a
        non-integer value of an integer field.
    """
    fields = vary_fields()
    out = []
    for item in items:
        name, eq, text = item.partition("=")
        name = name.strip()
        if not eq or not text.strip():
            raise ScenarioError("--vary", f"cannot read {echo(item)}",
                                "give FIELD=v1,v2,... or FIELD=start:stop:count")
        if name not in fields:
            hint = ("it has its own flag: use --antennas" if name == "antennas"
                    else "valid fields: " + ", ".join(fields))
            raise ScenarioError("--vary", f"{echo(name)} is not a numeric Scenario field", hint)
        values = _numbers(name, text.strip())
        if fields[name] is int:
            if not all(float(v).is_integer() for v in values):
                raise ScenarioError("--vary", f"{name} takes integers, got {text.strip()}")
            values = [int(v) for v in values]
        out.append((name, tuple(values)))
    return tuple(out)


def _numbers(name: str, text: str) -> list[float]:
    """The values of one ``--vary`` (see `parse_vary`)."""
    try:
        if ":" in text:
            start, stop, count = text.split(":")
            n = int(count)
            if not 1 <= n <= common.MAX_LIST_VALUES:
                raise ScenarioError("--vary", f"{name}: count {n} is out of range",
                                    f"give 1 to {common.MAX_LIST_VALUES}")
            return [float(v) for v in np.linspace(float(start), float(stop), n)]
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ScenarioError("--vary", f"{name}: cannot read {echo(text)}",
                            "give numbers like 0.5,1,2 or a range start:stop:count") from None
    if len(values) > common.MAX_LIST_VALUES:
        raise ScenarioError("--vary", f"{name} holds {len(values)} values",
                            f"give at most {common.MAX_LIST_VALUES}")
    if not all(np.isfinite(values)):
        raise ScenarioError("--vary", f"{name}: {echo(text)} holds a non-finite value")
    return values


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
    tasks = len(cfg.methods) * cfg.n_points * cfg.runs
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
    """Print the means per method, scheme and point, and the status counts; return 1 when a
    run failed, else 0."""
    stream = stream or sys.stdout
    cfg = data.config
    width = max(len(s) for s in cfg.schemes)
    nodes = "" if cfg.roles == h5.PAPER_ROLES else (
        (f", {cfg.users} users ({cfg.base.objective} objective)" if cfg.users > 1 else "")
        + f", {cfg.targets} target{'s' if cfg.targets > 1 else ''} and {cfg.eavesdroppers} "
        f"eavesdropper{'s' if cfg.eavesdroppers > 1 else ''} per run")
    for q, method in enumerate(cfg.methods):
        summ = summarize_rates(data.rates[q])
        stream.write(f"average secrecy rate (bps/Hz), mean over verified runs [n], method "
                     f"{method}{nodes}\n")
        if not cfg.vary:
            _table(stream, cfg, summ, width)
            continue
        heads = [("M" if f == "antennas" else f) for f in cfg.fields]
        cols = [max(len(h), 8) for h in heads]
        stream.write("  ".join(f"{h:>{c}}" for h, c in zip(heads, cols, strict=True))
                     + "".join(f"{s:>{max(len(s), 9) + 7}}" for s in cfg.schemes) + "\n")
        for p in range(cfg.n_points):
            vals = "  ".join(f"{v:>{c}g}" for v, c in zip(cfg.point(p).values(), cols,
                                                           strict=True))
            cells = "".join(_cell(summ, s, p, max(len(name), 9) + 7)
                            for s, name in enumerate(cfg.schemes))
            stream.write(vals + cells + "\n")
    counts = data.counts()
    stream.write("runs by status: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
                 + "\n")
    bad = sum(v for k, v in counts.items() if k in ("failed", ERROR))
    return 1 if bad else 0


def _cell(summ: dict[str, np.ndarray], s: int, p: int, width: int) -> str:
    if not np.isfinite(summ["mean"][s, p]):
        return f"{'-':>{width}}"
    return f"{summ['mean'][s, p]:>{width - 5}.3f} [{int(summ['n'][s, p]):>2}]"


def _table(stream: Any, cfg: SweepConfig, summ: dict[str, np.ndarray], width: int) -> None:
    """One method's table of a sweep over M only: a row per scheme, a column per M."""
    stream.write(" " * (width + 2) + "".join(f"{'M=' + str(m):>14}" for m in cfg.antennas)
                 + "\n")
    for s, name in enumerate(cfg.schemes):
        cells = "".join(_cell(summ, s, k, 14) for k in range(len(cfg.antennas)))
        stream.write(f"{name:<{width + 2}}{cells}\n")


def skipped(cfg: SweepConfig) -> list[str]:
    """One line per (method, scheme) that some points leave out, with the reason (stored as
    ``not_applicable``)."""
    if len(cfg.methods) == 1 and not cfg.vary:
        return []
    ok, why = cfg.applicability()
    out = []
    for q, method in enumerate(cfg.methods):
        for s, scheme in enumerate(cfg.schemes):
            miss = [p for p in range(cfg.n_points) if not ok[q, s, p]]
            if miss:
                where = "" if len(miss) == cfg.n_points else \
                    f" at {len(miss)} of {cfg.n_points} points"
                out.append(f"{method} skips {scheme}{where}: {why[(q, s, miss[0])]}")
    return out


def run(args: argparse.Namespace) -> int:
    """Entry point of ``nlp-isac sweep``."""
    cfg = config_from_args(args)
    common.check_out(args.out, inputs=[args.scenario])  # a foreign file: read_sweep refuses
    if not args.quiet:
        for line in skipped(cfg):
            print(f"nlp-isac sweep: {line}", file=sys.stderr)
    try:
        data = execute(cfg, args.out, args)
    except SweepAborted as exc:
        print(f"nlp-isac: error: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {args.out}")
    return report(data)
