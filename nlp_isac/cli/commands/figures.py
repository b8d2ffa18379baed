"""``nlp-isac figures``: the paper's figures (PNG and PDF) from stored results.

Examples
--------
::

    nlp-isac figures --results paper.h5 sweep.h5 --out figs/

A results file (``run``/``reproduce``) gives the trajectory, power, beampattern and
convergence figures; a sweep file (``sweep``) gives the secrecy rate versus M. Several
methods per scheme (a ``compare`` file) or a sweep of several methods also give the method
comparison: ``method_scatter``, ``performance_profiles`` and the table
``method_comparison.csv`` (`nlp_isac.report.comparison`).
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, field
from pathlib import Path

import h5py

from nlp_isac.cli.commands import common
from nlp_isac.core.errors import ResultsFileError, ScenarioError
from nlp_isac.core.result import Result
from nlp_isac.core.scenario import Scenario
from nlp_isac.io import h5, results_file
from nlp_isac.study import sweep_file
from nlp_isac.study.data import SweepData


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``nlp-isac figures``."""
    p.add_argument("--results", required=True, nargs="+", type=Path, metavar="FILE",
                   help="results file(s) and/or a sweep file (HDF5), told apart by format")
    common.add_out(p, required=True, help="folder for the figures (created)")
    p.add_argument("--method", default=None, metavar="NAME",
                   help="method whose designs to draw (default: ao, or the only one stored)")
    p.add_argument("--methods", dest="method", help=argparse.SUPPRESS)
    p.add_argument("--slot", type=int, default=10,
                   help="1-based slot of the beampattern figure (default 10, as in the paper)")
    p.add_argument("--formats", default="png,pdf", metavar="LIST",
                   help="comma-separated file formats (default png,pdf)")
    p.add_argument("--dpi", type=int, default=300,
                   help="resolution of raster formats (default 300)")
    p.add_argument("--width", default=None, metavar="column|page|INCHES",
                   help="print width of every figure: an IEEE column (3.5 in), a page "
                   "(7.16 in) or inches; text is 8 pt at that size (default: column, page "
                   "for the multi-panel figures)")
    p.add_argument("--convergence-axis", default="iterations", choices=("iterations", "time"),
                   metavar="iterations|time",
                   help="x axis of the convergence figure: each method's own iterations (AO "
                   "outer iterations, IPOPT iterations of the joint NLP) or the seconds since "
                   "each solve started, a common axis (default iterations)")
    common.add_force_outputs(p)
    common.add_verbosity(p)


@dataclass
class Inputs:
    """The designs and the sweep read from the files given on the command line."""

    scenario: Scenario | None = None
    results: dict[tuple[str, str], Result] = field(default_factory=dict)
    sweep: SweepData | None = None
    sources: list[Path] = field(default_factory=list)
    #: "scheme/method in FILE" of each design stored as verified that fails the verifier now
    failed_on_reading: list[str] = field(default_factory=list)
    #: every results file as read: (path, its scenario, its re-verified designs), in order
    files: list[tuple[Path, Scenario, dict[tuple[str, str], Result]]] = field(
        default_factory=list)


#: Accepted ``--dpi`` (inclusive): a 6 x 4 inch figure at 1200 dpi has 35 Mpixel.
DPI_RANGE = (10, 1200)


def file_format(path: Path) -> str:
    """The root ``format`` attribute of an HDF5 file (ResultsFileError when unreadable)."""
    problem = h5.regular_file_problem(path)  # a FIFO would block the reader
    if problem is not None:
        raise ResultsFileError(f"{path}: {problem}")
    try:
        with h5py.File(path, "r") as f:
            value = f.attrs.get("format", None)
    except OSError as exc:
        if not h5py.is_hdf5(path):
            raise ResultsFileError(f"{path}: not an HDF5 file (no HDF5 signature)") from exc
        raise h5.open_error(path, exc) from exc
    if value is None:
        raise ResultsFileError(f"{path}: not an nlp_isac file (HDF5 without a 'format' "
                               "attribute)")
    return value.decode() if isinstance(value, bytes) else str(value)


def load_inputs(paths: list[Path], *, one_scenario: bool = True) -> Inputs:
    """Read results and sweep files; with ``one_scenario``, several results files must share
    one scenario (`Inputs.scenario`, `Inputs.results`); otherwise `Inputs.files` holds each
    file's own and `Inputs.scenario` is the last one read.

    Raises
    ------
    ResultsFileError
        For a missing, corrupt or foreign file, the same file twice, two sweep files, or
        (``one_scenario``) results files with different scenarios.
    """
    out = Inputs()
    for path in paths:
        if any(path.resolve() == seen.resolve() for seen in out.sources):
            raise ResultsFileError(f"{path}: is given twice; give each file once")
        fmt = file_format(path)
        if fmt == results_file.FORMAT:
            sc, stored = results_file.read_results(path)
            res = results_file.reverify(sc, stored)  # stored flags and numbers are not trusted
            for key, r in res.items():
                if stored[key].verified and not r.verified:
                    out.failed_on_reading.append(f"{key[0]}/{key[1]} in {path}")
                    common.log.warning("nlp-isac: warning: %s/%s in %s fails the verifier on "
                                       "reading (%s); reported as failed", key[0], key[1], path,
                                       r.message[:200])
            if one_scenario and out.scenario is not None and sc != out.scenario:
                raise ResultsFileError(f"{path}: its scenario differs from that of "
                                       f"{out.sources[0]}; give results of one scenario")
            out.scenario = sc
            out.results.update(res)
            out.files.append((path, sc, res))
        elif fmt == sweep_file.SWEEP_FORMAT:
            if out.sweep is not None:
                raise ResultsFileError(f"{path}: only one sweep file can be drawn at a time")
            out.sweep = sweep_file.read_sweep(path)
        else:
            raise ResultsFileError(f"{path}: is an {fmt!r} file, expected an "
                                   f"{results_file.FORMAT!r} or {sweep_file.SWEEP_FORMAT!r} file")
        out.sources.append(path)
    return out


def parse_formats(text: str) -> tuple[str, ...]:
    """``"png,pdf"`` -> ("png", "pdf") (ScenarioError for an unknown format)."""
    from matplotlib.backend_bases import FigureCanvasBase  # deferred: matplotlib (seconds)

    known = FigureCanvasBase.get_supported_filetypes()
    fmts = tuple(f.strip().lower().lstrip(".") for f in text.split(",") if f.strip())
    if not fmts:
        raise ScenarioError("--formats", "is empty", "e.g. png,pdf")
    for f in fmts:
        if f not in known:
            raise ScenarioError("--formats", f"unknown format {f!r}",
                                "choose from " + ", ".join(sorted(known)))
    if "pgf" in fmts:  # matplotlib's pgf backend runs a TeX program
        import shutil

        import matplotlib

        tex = str(matplotlib.rcParams["pgf.texsystem"])
        if shutil.which(tex) is None:
            raise ScenarioError("--formats", f"pgf needs {tex}, which is not installed",
                                "install a TeX system or choose png, pdf or svg")
    return fmts


def make_output_dir(path: Path) -> None:
    """Create ``path`` (ResultsFileError when impossible)."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ResultsFileError(f"cannot create {path}: {exc.strerror}") from exc
    if not os.access(path, os.W_OK):
        raise ResultsFileError(f"cannot write into {path}")


def run(args: argparse.Namespace) -> int:
    """Entry point of ``nlp-isac figures``."""
    from nlp_isac.report import plots  # deferred: matplotlib, which --help does not load

    formats = parse_formats(args.formats)
    lo, hi = DPI_RANGE
    if not lo <= args.dpi <= hi:
        raise ScenarioError("--dpi", f"is {args.dpi}", f"use {lo} to {hi} dots per inch")
    if args.width is not None:
        plots.figure_width(args.width)  # bad width: exit 2 before reading anything
    inputs = load_inputs(list(args.results))
    if inputs.scenario is not None and inputs.results:
        plots.check_slot(inputs.scenario, args.slot)
    with common.staged_output(args.out, inputs=args.results, force=args.force) as stage:
        written = plots.write_figures(stage, scenario=inputs.scenario,
                                      results=inputs.results or None, sweep=inputs.sweep,
                                      method=args.method, slot=args.slot, formats=formats,
                                      dpi=args.dpi, width=args.width,
                                      convergence_x=args.convergence_axis)
    for path in written:
        print(args.out / Path(path).name)
    return 1 if inputs.failed_on_reading else 0
