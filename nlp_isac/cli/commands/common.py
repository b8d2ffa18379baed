"""What every subcommand shares: the argument conventions, logging and progress display.

One flag name per concept on every subcommand:

``--scenario PATH``         scenario TOML (default: the paper's)
``--out PATH``              the output file or folder
``--schemes LIST``          comma-separated schemes
``--method NAME``           one method (``run``, ``sweep``, ``reproduce``)
``--methods LIST``          several methods (``compare``)
``--workers K``             worker processes
``--options JSON``          nested solver options (``nlp-isac options METHOD``)
``-q/--quiet``              warnings and errors only, no progress
``-v/--verbose``            more detail (once: per-iteration lines; twice: debug)

Old spellings stay as hidden aliases: ``--no-progress`` (= ``--quiet``), ``--jobs``
(= ``--workers``), ``--method``/``--methods`` for each other, ``--csv`` (= ``--out`` of
``export``).

Messages go through the standard `logging` module (logger ``nlp_isac``, on stderr).
Progress of a sweep is a `tqdm` bar when stderr is a terminal, and one plain log line per
finished instance otherwise.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import shutil
import signal
import sys
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from nlp_isac.core.errors import OutputWriteError, ResultsFileError, ScenarioError

if TYPE_CHECKING:
    from nlp_isac.core.scenario import Scenario

__all__ = [
    "SweepProgress",
    "add_force_outputs",
    "add_json",
    "add_method",
    "add_options",
    "add_methods",
    "add_out",
    "add_overwrite",
    "add_scenario",
    "add_schemes",
    "add_verbosity",
    "add_workers",
    "check_out",
    "load_scenario",
    "parse_int_list",
    "parse_list",
    "method_options",
    "parse_options",
    "print_json",
    "progress_printer",
    "require_out",
    "results_json",
    "user_rates",
    "setup_logging",
    "sigterm_as_interrupt",
    "solver_output_to_stderr",
    "staged_output",
    "useful_workers",
]

log = logging.getLogger("nlp_isac")


# --------------------------------------------------------------------------- arguments
def add_scenario(p: argparse.ArgumentParser, help: str | None = None) -> None:
    """``--scenario PATH``."""
    p.add_argument("--scenario", type=Path, default=None, metavar="PATH",
                   help=help or "scenario TOML (default: the paper's scenario)")


def add_out(p: argparse.ArgumentParser, *, default: Path | None = None, required: bool = False,
            help: str, aliases: tuple[str, ...] = ()) -> None:
    """``--out PATH`` (and hidden old spellings ``aliases`` with the same destination).

    argparse cannot require one of two spellings, so with ``aliases`` a required ``--out``
    is checked by `require_out` in the command instead.
    """
    p.add_argument("--out", type=Path, default=default, required=required and not aliases,
                   metavar="PATH", help=help)
    for alias in aliases:
        p.add_argument(alias, type=Path, dest="out", help=argparse.SUPPRESS)


def require_out(args: argparse.Namespace, fix: str) -> Path:
    """``args.out``, or a `ScenarioError` (exit 2) when it was not given."""
    if args.out is None:
        raise ScenarioError("--out", "is required", fix)
    return Path(args.out)


def add_schemes(p: argparse.ArgumentParser, default: str | None, help: str) -> None:
    """``--schemes LIST``."""
    p.add_argument("--schemes", default=default, metavar="LIST", help=help)


def add_warm_start(p: argparse.ArgumentParser) -> None:
    """``--warm-start FILE``."""
    p.add_argument("--warm-start", type=Path, default=None, metavar="FILE",
                   help="start each scheme from its verified design in this results file "
                   "(same N, K and M; the same method's design first, else the best)")


def warm_starts(path: Path | None, sc: Scenario, method: str) -> dict[str, Any]:
    """The warm start of each scheme from the results file ``path`` (none without one): its
    designs read back and verified again on their own scenario, then per scheme the verified
    design of ``method``, else the best verified one of any method. A file whose designs
    have another shape than ``sc``'s is refused (exit 2) before any solve."""
    if path is None:
        return {}
    from nlp_isac.io import results_file  # deferred, as every io import of this module

    stored_sc, stored = results_file.read_results(path)
    shape = (stored_sc.slots, stored_sc.n_users, stored_sc.antennas)
    want = (sc.slots, sc.n_users, sc.antennas)
    if shape != want:
        raise ScenarioError("--warm-start", f"{path} holds designs of N, K, M = {shape}, "
                            f"this scenario has {want}", "give a results file of the same "
                            "slots, users and antennas")
    checked = results_file.reverify(stored_sc, stored)   # never trust stored flags
    out: dict[str, Any] = {}
    verified = [(key, r) for key, r in sorted(checked.items()) if r.verified]  # finite values
    for (scheme, m), r in sorted(verified, key=lambda kv: (kv[0][1] != method,
                                                           -kv[1].objective)):
        if scheme not in out:
            out[scheme] = r
            log.info("nlp-isac: %s starts from %s/%s of %s", scheme, scheme, m, path)
    if not out:
        log.warning("nlp-isac: warning: --warm-start %s holds no verified design; every "
                    "scheme starts cold", path)
    return out


def tell_skips(skipped: Iterable[Any]) -> None:
    """One line on stderr per (scheme, method) pair not solved (`nlp_isac.methods.api.Skip`):
    the reason and the method that can."""
    for sk in skipped:
        log.warning("nlp-isac: note: %s", sk)


def add_method(p: argparse.ArgumentParser, default: str | None = "ao",
               help_default: str = "%(default)s") -> None:
    """``--method NAME`` (hidden alias ``--methods``)."""
    p.add_argument("--method", default=default, metavar="NAME",
                   help=f"solution method: ao, ao_ipopt, joint_nlp, ... (default: {help_default}"
                   "; list them with `nlp-isac options`)")
    p.add_argument("--methods", dest="method", help=argparse.SUPPRESS)


def add_methods(p: argparse.ArgumentParser, default: str) -> None:
    """``--methods LIST`` (hidden alias ``--method``)."""
    p.add_argument("--methods", default=default, metavar="LIST",
                   help="comma-separated methods (default: %(default)s)")
    p.add_argument("--method", dest="methods", help=argparse.SUPPRESS)


def add_workers(p: argparse.ArgumentParser, *, default: int | None, help: str) -> None:
    """``--workers K`` (hidden alias ``--jobs``)."""
    p.add_argument("--workers", type=int, default=default, metavar="K", help=help)
    p.add_argument("--jobs", type=int, dest="workers", help=argparse.SUPPRESS)


def add_options(p: argparse.ArgumentParser) -> None:
    """``--options JSON``: nested solver options, checked against the method(s)."""
    p.add_argument("--options", metavar="JSON", default=None,
                   help='solver options as JSON, e.g. \'{"ao": {"max_outer": 10}}\' (list '
                   "them with `nlp-isac options METHOD`)")


def add_json(p: argparse.ArgumentParser) -> None:
    """``--json``: one JSON document on stdout instead of the table."""
    p.add_argument("--json", action="store_true",
                   help="print one JSON document (the table's content) instead of the table")


def results_json(results: Iterable[Any], baseline: Mapping[str, Any] | None = None, *,
                 scenario: Scenario | None = None) -> list[dict[str, Any]]:
    """The rows of the results table as JSON-ready dicts (NaN as null).

    One dict per `nlp_isac.core.result.Result`: ``scheme``, ``method``,
    ``avg_secrecy_rate_bps_hz``, ``verified``, ``status``, ``iterations``, ``solve_time_s``,
    ``message``, with ``baseline`` (``{scheme: Result}`` of ``ao``) ``gain_vs_ao``
    (null when either is not verified), and with a ``scenario`` that sets an energy budget
    ``flight_energy_j`` (the design's propulsion energy). With a ``scenario`` of K > 1 users,
    ``user_secrecy_rates_bps_hz`` (each user's average, `user_rates`) and, from the K-user SDR
    step, ``sdr_rank_one_slots`` of ``sdr_slots`` (its solutions already rank one).
    """
    def num(v: float) -> float | None:
        v = float(v)
        return v if math.isfinite(v) else None

    results = list(results)
    glob = global_reference(results)
    rows = []
    for r in results:
        row: dict[str, Any] = {
            "scheme": r.scheme, "method": r.method,
            "avg_secrecy_rate_bps_hz": num(r.objective), "verified": bool(r.verified),
            "status": str(r.status), "iterations": int(r.iterations),
            "solve_time_s": num(r.solve_time_s), "message": str(r.message)}
        if scenario is not None and scenario.energy_budget_j is not None:
            row["flight_energy_j"] = num(flight_energy_j(scenario, r))
        if scenario is not None and scenario.n_users > 1:
            row["user_secrecy_rates_bps_hz"] = [num(v) for v in user_rates(scenario, r)]
            for key in ("sdr_rank_one_slots", "sdr_slots"):
                if key in r.stats:
                    row[key] = int(r.stats[key])
        if baseline is not None:
            ref = baseline.get(r.scheme)
            row["gain_vs_ao"] = (num(r.objective - ref.objective)
                                 if ref is not None and ref.verified and r.verified else None)
        if "upper_bound_bps_hz" in r.stats:
            row["upper_bound_bps_hz"] = num(r.stats["upper_bound_bps_hz"])
            row["bound_certified"] = bool(r.stats.get("bound_certified", False))
        frac = fractions(r, glob.get(r.scheme)) if glob else None
        if frac is not None:
            row["fraction_of_global"], row["fraction_of_bound"] = num(frac[0]), num(frac[1])
        rows.append(row)
    return rows


def user_rates(sc: Scenario, r: Any) -> list[float]:
    """Each user's average secrecy rate (1/N) sum_n R_k[n] of design ``r``, bps/Hz
    (recomputed by the model)."""
    from nlp_isac.model import secrecy

    return [float(v) for v in secrecy.user_average_rates(sc, r.trajectory_m, r.b, r.A_s)]


def flight_energy_j(sc: Scenario, r: Any) -> float:
    """Propulsion energy of design ``r``'s trajectory, J (NaN when it is not finite)."""
    import numpy as np  # deferred: numpy, which nlp-isac --help does not load

    from nlp_isac.model import energy
    rho = np.asarray(r.trajectory_m, dtype=float)
    return float(energy.flight_energy_j(sc, rho)) if np.all(np.isfinite(rho)) else math.nan


def scenario_note(sc: Scenario) -> str:
    """One line on what a scenario beyond the paper's asks ("" for the paper's shape): its
    targets, eavesdroppers, error disks and energy budget."""
    parts = []
    if sc.features & {"multiple_nodes", "uncertainty"}:
        T, J = sc.n_targets, sc.n_eavesdroppers
        nodes = [f"{T} target{'s' if T > 1 else ''}", f"{J} eavesdropper{'s' if J > 1 else ''}"]
        if sc.uncertain:
            nodes[-1] += " (error disks " + ", ".join(f"{r:g}" for r in sc.error_m) + " m)"
        parts.append(", ".join(nodes) + ": rates are the worst case over every eavesdropper"
                     + (" and every position of its disk" if sc.uncertain else ""))
    if sc.energy_budget_j is not None:
        parts.append(f"energy budget {sc.energy_budget_j / 1e3:.4g} kJ")
    return "; ".join(parts)


def global_reference(results: Iterable[Any]) -> dict[str, Any]:
    """The verified ``global`` result of each scheme among ``results`` ({scheme: Result})."""
    return {r.scheme: r for r in results if r.method == "global" and r.verified}


def fractions(r: Any, ref: Any) -> tuple[float, float, bool] | None:
    """(value / global value, value / bound, bound certified) of ``r`` against the global
    result ``ref`` of its scheme; None when either is missing or not verified."""
    if ref is None or not r.verified:
        return None
    g = float(ref.objective)
    ub = float(ref.stats.get("upper_bound_bps_hz", math.nan))
    of_g = r.objective / g if g > 0 else math.nan
    of_b = r.objective / ub if ub > 0 and math.isfinite(ub) else math.nan
    return of_g, of_b, bool(ref.stats.get("bound_certified", False))


def print_json(document: Mapping[str, Any]) -> None:
    """Write ``document`` as one JSON document on stdout (strict JSON: no NaN), with the
    ``"provenance"`` of this process (`nlp_isac.io.provenance.stamp`)."""
    from nlp_isac.io import provenance  # deferred: importlib.metadata (see `flight_energy_j`)

    sys.stdout.write(json.dumps(provenance.stamp(document), indent=2, allow_nan=False) + "\n")
    sys.stdout.flush()


def useful_workers(requested: int, tasks: int | None = None) -> int:
    """``requested`` capped at the CPUs of this machine and at the number of ``tasks``,
    with a notice on stderr when capped (more workers than either only cost memory)."""
    cpus = os.cpu_count() or 1
    cap = min(cpus, tasks) if tasks is not None else cpus
    cap = max(cap, 1)
    if requested > cap:
        why = f"{cpus} CPUs" if cap == cpus else f"{tasks} tasks"
        log.warning("nlp-isac: notice: --workers %d capped at %d (%s)", requested, cap, why)
        return cap
    return requested


def add_verbosity(p: argparse.ArgumentParser) -> None:
    """``-q/--quiet`` and ``-v/--verbose`` (hidden alias ``--no-progress``)."""
    p.add_argument("-q", "--quiet", action="store_true",
                   help="warnings and errors only, no progress")
    p.add_argument("--no-progress", dest="quiet", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("-v", "--verbose", action="count", default=0,
                   help="more detail (-vv: debug)")


# --------------------------------------------------------------------------- parsing
def load_scenario(path: Path | None) -> Scenario:
    """The scenario of ``--scenario`` (the paper's when None); a FIFO, device or folder is
    refused before it is opened (a FIFO would block the reader)."""
    from nlp_isac.core.scenario import Scenario  # deferred: numpy (see `flight_energy_j`)

    if path is None:
        return Scenario()
    from nlp_isac.io import h5  # deferred: h5py, which nlp-isac --version does not load

    problem = h5.regular_file_problem(path)
    if problem is not None:
        raise ScenarioError("--scenario", f"{path} {problem}")
    return Scenario.from_toml(path)


def parse_list(text: str, option: str) -> list[str]:
    """Split a comma-separated option value (a `ScenarioError` naming it when empty)."""
    items = [s.strip() for s in text.split(",") if s.strip()]
    if not items:
        raise ScenarioError(option, "is empty", "give a comma-separated list")
    return items


#: Most values a list flag (``--antennas``) may expand to; a range is measured before it is
#: expanded, so ``4:1000000`` is refused at once.
MAX_LIST_VALUES = 256


def parse_int_list(text: str, option: str = "--antennas") -> tuple[int, ...]:
    """Parse ``"4,6,8"``, ``"4,6,...,18"`` or ``"4:18:2"`` (inclusive end) into integers.

    Raises
    ------
    ScenarioError
        Naming ``option`` when the text is not a list of integers or holds more than
        `MAX_LIST_VALUES` values (checked before a range is expanded).
    """
    text = text.strip()
    values = _int_list(text, option)
    if len(values) > MAX_LIST_VALUES:
        raise ScenarioError(option, f"holds {len(values)} values",
                            f"give at most {MAX_LIST_VALUES}")
    return tuple(values)


def _int_list(text: str, option: str) -> range | tuple[int, ...]:
    """The values of `parse_int_list`'s text: a range stays a (lazy) range."""
    try:
        items = [x.strip() for x in text.split(",")]
        if "..." in items:  # arithmetic progression "4,6,...,18"
            i = items.index("...")
            if i < 2 or i != len(items) - 2 or items.count("...") != 1:
                raise ValueError
            first, second, last = int(items[0]), int(items[1]), int(items[-1])
            step = second - first
            if step <= 0 or (last - first) % step:
                raise ValueError
            return range(first, last + 1, step)
        if ":" in text:
            parts = [int(x) for x in text.split(":")]
            if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] <= 0):
                raise ValueError
            step = parts[2] if len(parts) == 3 else 1
            return range(parts[0], parts[1] + 1, step)
        if text.count(",") >= MAX_LIST_VALUES:
            return range(text.count(",") + 1)  # only its length is looked at: refused
        return tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ScenarioError(option, f"cannot read {text!r}",
                            "give integers like 4,6,8, 4,6,...,18 or 4:18:2") from None


def parse_options(text: str | None) -> dict[str, Any]:
    """The ``--options`` JSON object (``{}`` when not given); its content is checked later
    against the method (`nlp_isac.methods.registry.validate_options`).

    Raises
    ------
    ScenarioError
        If the text is not a JSON object.
    """
    if not text:
        return {}
    try:
        options = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ScenarioError("--options", f"is not valid JSON ({exc})") from None
    if not isinstance(options, dict):
        raise ScenarioError("--options", "must be a JSON object",
                            'e.g. \'{"ao": {"max_outer": 10}}\'')
    return options


#: Set (to "1") by ``-vv``: the backends print their solvers' logs
#: (`nlp_isac.backends.history.SOLVER_LOGS_ENV`, the same name: the backends are not
#: imported here, so that ``--help`` and input errors load no solver).
SOLVER_LOGS_ENV = "NLP_ISAC_SOLVER_LOGS"


def method_options(args: argparse.Namespace) -> dict[str, Any]:
    """``--options`` with ``--sdp-solver`` (when given) as ``beamforming.solver``."""
    options = parse_options(getattr(args, "options", None))
    solver = getattr(args, "sdp_solver", None)
    if solver is not None:
        options["beamforming"] = {**dict(options.get("beamforming", {})), "solver": solver}
    return options


def add_overwrite(p: argparse.ArgumentParser) -> None:
    """``--force`` / ``--append``: what to do with an existing results file at ``--out``
    (both: append, and let a failed design replace a stored verified one)."""
    p.add_argument("--force", action="store_true",
                   help="replace an existing results file at --out (with --append: replace "
                   "stored verified designs by failed ones too)")
    p.add_argument("--append", action="store_true",
                   help="add these results to an existing results file of the same scenario "
                   "(same scheme and method: replaced, except a verified design by a failed "
                   "one)")


def check_out(path: Path, option: str = "--out", *, inputs: Iterable[Path | None] = (),
              fmt: str | None = None, force: bool = False, append: bool = False,
              scenario: Scenario | None = None) -> Path:
    """Check, before any solve, that an output file can be written at ``path``.

    Refused: a directory, a missing or unwritable folder, one of the command's ``inputs``
    (e.g. ``--scenario``), and an existing file that is not an HDF5 file of format ``fmt``
    of this toolkit. With ``fmt`` given, an existing file of that format is replaced only
    with ``force``, or merged with ``append`` (its scenario must equal ``scenario``, and
    every stored design must read back soundly: checked here, before any solve).

    Raises
    ------
    ResultsFileError
        Naming the option, the path and the fix (exit 2).
    """
    if path.is_dir():
        raise ResultsFileError(f"{option} {path}: is a directory, give a file name")
    real = path.resolve()
    if not real.parent.is_dir():
        raise ResultsFileError(f"{option} {path}: folder {real.parent} does not exist "
                               "(create it first)")
    if not os.access(real.parent, os.W_OK | os.X_OK):
        raise ResultsFileError(f"{option} {path}: folder {real.parent} is not writable")
    for inp in inputs:
        if inp is not None and real.exists() and Path(inp).exists() \
                and os.path.samefile(real, inp):
            raise ResultsFileError(f"{option} {path}: is the input file {inp}; refusing to "
                                   "overwrite it (choose another --out)")
    if not real.exists() or fmt is None:
        return path
    from nlp_isac.io import (  # deferred: h5py, which nlp-isac --version does not load
        h5,
        results_file,
    )

    have = h5.file_format(real)
    if have != fmt:
        what = f"an {have!r} file" if have else "not a file of this toolkit"
        raise ResultsFileError(f"{option} {path}: exists and is {what}, not an {fmt!r} "
                               "file; refusing to overwrite it (choose another --out or "
                               "delete it)")
    if append:  # the whole file is read and checked now, not after the solves
        old, _ = results_file.read_results(real)
        if scenario is not None and old != scenario:
            raise ResultsFileError(f"{option} {path}: --append to a file of another scenario "
                                   f"({h5.scenario_diff(old, scenario)})")
    elif not force:
        raise ResultsFileError(f"{option} {path}: exists; pass --force to replace it or "
                               "--append to add these results to it")
    return path


@contextlib.contextmanager
def staged_output(out: Path, *, inputs: Iterable[Path] = (), force: bool = False
                  ) -> Iterator[Path]:
    """A staging folder inside ``out`` whose files move into ``out`` only on success.

    Yields the staging folder ``out/.nlp_isac-staging-<pid>`` (staging folders of killed
    writers are removed first, `nlp_isac.io.files.remove_stale_staging`). When the block
    ends normally, every target is checked (`nlp_isac.io.files.check_targets`: never one of
    ``inputs``, never a file the toolkit did not write unless ``force``), then the files are
    renamed into ``out`` and recorded in its manifest. When the block raises or a check
    fails, the staging folder is removed, and so is ``out`` if this call created it: nothing
    partial is left and no file is replaced.

    Raises
    ------
    ResultsFileError
        If ``out`` cannot be created or written, or a target may not be replaced (exit 2).
    OutputWriteError
        If moving the files fails.
    """
    from nlp_isac.io import files  # deferred, as every io import of this module

    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
        files.remove_stale_staging(out)
        stage = out / f"{files.STAGING_PREFIX}{os.getpid()}"
        stage.mkdir(exist_ok=True)
    except OSError as exc:
        raise ResultsFileError(f"cannot write into {out}: {exc.strerror}") from exc
    try:
        yield stage
        names = sorted(item.name for item in stage.iterdir())
        files.check_targets(out, names, inputs=inputs, force=force)
        for name in names:
            os.replace(stage / name, out / name)
        files.record_outputs(out, names)
    except BaseException as exc:
        shutil.rmtree(stage, ignore_errors=True)
        if created:
            shutil.rmtree(out, ignore_errors=True)
        if isinstance(exc, OSError):
            raise OutputWriteError(f"cannot write into {out}: {exc.strerror or exc}; "
                                   "nothing was written there") from None
        raise
    stage.rmdir()


def add_force_outputs(p: argparse.ArgumentParser) -> None:
    """``--force``: replace files in the output folder that nlp-isac did not write."""
    p.add_argument("--force", action="store_true",
                   help="replace files in --out that nlp-isac did not write (never an input)")


@contextlib.contextmanager
def solver_output_to_stderr() -> Iterator[None]:
    """Send everything written to stdout while the block runs to stderr, at the level of
    file descriptor 1: the solvers' own logs (IPOPT's ``print_level``, cvxpy's ``verbose``,
    written by C code or Python) never mix into the table or the ``--json`` document, and
    workers started meanwhile inherit the same redirection."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        with contextlib.redirect_stdout(sys.stderr):  # Python's own writes to sys.stdout
            yield
    finally:
        with contextlib.suppress(OSError, ValueError):
            sys.stderr.flush()
        os.dup2(saved, 1)
        os.close(saved)


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Turn SIGTERM (``kill``) into KeyboardInterrupt while the block runs, so that every
    command (and the workers it started) stops as on Ctrl-C."""
    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    try:
        old = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not in the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


# --------------------------------------------------------------------------- logging
def setup_logging(args: argparse.Namespace, stream: TextIO | None = None) -> None:
    """Route the ``nlp_isac`` logger to stderr at the level of ``-q``/``-v``.

    ``--quiet``: WARNING; default: INFO; ``-v``: INFO plus per-iteration lines; ``-vv``:
    DEBUG. The handler is replaced on every call (one per process).
    """
    quiet = bool(getattr(args, "quiet", False))
    verbose = int(getattr(args, "verbose", 0) or 0)
    level = logging.WARNING if quiet else (logging.DEBUG if verbose >= 2 else logging.INFO)
    for h in list(log.handlers):
        if getattr(h, "_nlp_isac", False):
            log.removeHandler(h)
    handler = logging.StreamHandler(stream if stream is not None else sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    handler._nlp_isac = True  # type: ignore[attr-defined]
    log.addHandler(handler)
    log.setLevel(level)
    log.propagate = False
    # -vv: the solvers' own logs too (IPOPT, Clarabel, SCS), on stderr through
    # `solver_output_to_stderr`; an environment variable, so spawned workers see it and the
    # options (and a sweep's meaning) stay as they are
    if verbose >= 2 and not quiet:
        os.environ[SOLVER_LOGS_ENV] = "1"
    else:
        os.environ.pop(SOLVER_LOGS_ENV, None)


def progress_printer(args: argparse.Namespace) -> Callable[[dict[str, Any]], None] | None:
    """The AO's per-iteration callback: a log line per outer iteration with ``-v``."""
    if getattr(args, "quiet", False) or not getattr(args, "verbose", 0):
        return None

    def show(ev: dict[str, Any]) -> None:
        if ev["event"] == "start":
            msg = f"start from {ev.get('initial')}, {ev['objective']:.4f} bps/Hz"
        elif ev["event"] == "outer":
            msg = f"iteration {ev['iteration']:3d}: {ev['objective']:.4f} bps/Hz" \
                  f"  ({ev['time_s']:.1f} s)"
        else:
            msg = str(ev.get("message", ev["event"]))
        log.info("  [%s/%s] %s", ev["scheme"], ev["method"], msg)

    return show


class SweepProgress:
    """Progress of a sweep (a `nlp_isac.study.sweep.run_sweep` ``progress`` callback).

    On a terminal: a fixed-format `tqdm` bar (count, percentage, elapsed, remaining); the
    description of each finished instance is printed above it with ``-v``. Elsewhere (a log
    file, CI): one plain log line per finished instance.

    Parameters
    ----------
    stream : text stream, optional
        Default ``sys.stderr``.
    bar : bool, optional
        Force the bar on or off; default: on when ``stream`` is a terminal.
    verbose : bool
        Print each instance's line above the bar too.
    """

    BAR_FORMAT = "sweep {percentage:3.0f}%|{bar:30}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}]"

    def __init__(self, stream: TextIO | None = None, bar: bool | None = None,
                 verbose: bool = False) -> None:
        self.stream = stream if stream is not None else sys.stderr
        isatty = getattr(self.stream, "isatty", lambda: False)
        self.bar = bool(isatty()) if bar is None else bar
        self.verbose = verbose
        self._tqdm: Any = None

    def __call__(self, event: Any) -> None:
        if event.kind == "start":
            if self.bar:
                from tqdm import tqdm  # deferred: tqdm, which nlp-isac --help does not load

                self._tqdm = tqdm(total=event.total, initial=event.done, file=self.stream,
                                  bar_format=self.BAR_FORMAT, dynamic_ncols=False,
                                  leave=True)
            else:
                log.info("sweep: %d/%d instances done, %d to run", event.done, event.total,
                         event.total - event.done)
            return
        if self._tqdm is not None:
            self._tqdm.update(1)
            if self.verbose:
                self._tqdm.write(event.text, file=self.stream)
        else:
            log.info("sweep: %d/%d done, %s", event.done, event.total, event.text)

    def close(self) -> None:
        if self._tqdm is not None:
            self._tqdm.close()
            self._tqdm = None

    @contextlib.contextmanager
    def active(self) -> Iterator[SweepProgress]:
        """Use as ``with progress.active():``; log lines go above the bar meanwhile."""
        try:
            if self.bar:
                from tqdm.contrib.logging import logging_redirect_tqdm  # deferred (tqdm)

                with logging_redirect_tqdm(loggers=[log]):
                    yield self
            else:
                yield self
        finally:
            self.close()
