"""Command line: ``nlp-isac run | compare | figures | sweep | reproduce | export | options``.

Each subcommand lives in ``nlp_isac/cli/commands/<name>.py`` and defines
``add_arguments(parser)`` and ``run(args) -> int``; its one-line help is in `COMMANDS`. Exit
codes: 0 when every requested result verified, 1 when one failed, 2 on bad input (a one-line
message, no traceback).

Light where the user waits: ``nlp-isac --help`` imports no subcommand module (their helps are
`COMMANDS`), ``nlp-isac COMMAND ...`` imports only that command's module, and the modules
import their solvers (cvxpy, casadi) only inside ``run``, after the input checks.
``nlp-isac --version`` prints the package's version and the versions and git commit every
output records (`nlp_isac.io.provenance`).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from types import ModuleType

import nlp_isac
from nlp_isac.cli.commands import common
from nlp_isac.core.errors import OutputWriteError, ResultsFileError, ScenarioError, echo

#: The subcommands and their one-line helps, in the order ``--help`` lists them (their
#: modules: `subcommand`).
COMMANDS: dict[str, str] = {
    "run": "solve the paper's scheme and baselines on one scenario, write an HDF5 file",
    "compare": "run several methods (AO, AO with IPOPT trajectory, joint NLP) on one scenario "
               "side by side",
    "figures": "draw the paper's figures (PNG and PDF) from results and sweep files",
    "sweep": "Monte Carlo sweep of the average secrecy rate over M and any Scenario field "
             "(resumable, growable)",
    "reproduce": "reproduce the paper: its scenario, every figure and the Monte Carlo sweep",
    "export": "export results and sweep files to CSV",
    "options": "list the solver options of a method (default: every method) with defaults "
               "and meaning",
}
#: Width of ``--help`` (fixed, so that the README's synopsis is exactly ``--help``'s).
HELP_WIDTH = 92


def _formatter(prog: str) -> argparse.HelpFormatter:
    return argparse.HelpFormatter(prog, width=HELP_WIDTH, max_help_position=30)


def version_text() -> str:
    """What ``--version`` prints: ``nlp-isac <version>``, then one line per library and the
    git commit (`nlp_isac.io.provenance.describe`)."""
    from nlp_isac.io import provenance  # deferred: ctypes, subprocess; only --version needs it

    return f"nlp-isac {nlp_isac.__version__}\n{provenance.describe()}"


class _VersionAction(argparse.Action):
    """``--version``: print `version_text` and exit 0 (argparse's own takes a fixed string)."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS,
                 default: str = argparse.SUPPRESS, help: str | None = None) -> None:
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0,
                         help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        sys.stdout.write(version_text() + "\n")  # on stdout, as argparse's own
        parser.exit()


def _asks_version(argv: list[str]) -> bool:
    """Whether argparse would act on ``--version`` (or an abbreviation of it) before anything
    else: it comes before the subcommand and before any ``-h/--help``."""
    for arg in argv:
        if not arg.startswith("-") or arg == "--":
            return False  # the subcommand (or an operand): --version after it is its error
        if arg.startswith("--v") and "--version".startswith(arg):
            return True
        if arg in ("-h", "--help") or (arg.startswith("--h") and "--help".startswith(arg)):
            return False
    return False


def subcommand(name: str) -> ModuleType:
    """The module of subcommand ``name`` (`nlp_isac.cli.commands`), imported now."""
    return importlib.import_module(f"nlp_isac.cli.commands.{name}")


def subcommands() -> dict[str, ModuleType]:
    """Every subcommand module by name, in the order of `COMMANDS`."""
    return {name: subcommand(name) for name in COMMANDS}


def _command_in(argv: Sequence[str]) -> str | None:
    """The subcommand ``argv`` names (its first operand: the top level has options only)."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser of ``nlp-isac``; with ``argv``, only the subcommand it names gets its
    arguments (and its module imported): the others are only listed by ``--help``."""
    parser = argparse.ArgumentParser(
        prog="nlp-isac", description="Secure UAV-enabled ISAC design (AO, CasADi/IPOPT).",
        formatter_class=_formatter)
    parser.add_argument("--version", action=_VersionAction,
                        help="show the version, the versions of the libraries and the git "
                        "commit, and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    wanted = set(COMMANDS) if argv is None else {_command_in(argv)}
    for name, help_text in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text,
                           formatter_class=_formatter)
        if name in wanted:
            module = subcommand(name)
            module.add_arguments(p)
            p.set_defaults(_run=module.run)
    return parser


def synopsis() -> str:
    """The usage lines of every subcommand, as ``nlp-isac COMMAND --help`` prints them (the
    synopsis of the README and of docs/cli.md is this text)."""
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return "\n".join(sub.choices[name].format_usage().strip() for name in COMMANDS)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; every failure is one line on stderr, never a traceback: bad
    input (a path the system refuses, such as a name too long) exits 2, a failed write 1, a
    reader that closed the pipe (``| head``) ends quietly (`_quiet_broken_pipe`)."""
    try:
        return _main(argv)
    except BrokenPipeError:
        return _quiet_broken_pipe()


def _quiet_broken_pipe() -> int:
    """Stdout's reader went away: point stdout at /dev/null (so the interpreter's final
    flush does not fail again) and exit 1, the way the Python docs advise (``signal``)."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
    return 1


def _main(argv: list[str] | None) -> int:
    args_in = sys.argv[1:] if argv is None else list(argv)
    # the command line draws into files only: a bogus or GUI MPLBACKEND would otherwise make
    # importing matplotlib fail (or open windows)
    os.environ["MPLBACKEND"] = "Agg"
    if _asks_version(args_in):  # fast: no subcommand module is imported
        try:
            sys.stdout.write(version_text() + "\n")
            sys.stdout.flush()
        except KeyboardInterrupt:
            print("nlp-isac: interrupted", file=sys.stderr)
            return 130
        return 0
    try:  # a Ctrl-C while the modules load is one line too
        parser = build_parser(args_in)
        try:
            args = parser.parse_args(args_in)
        except SystemExit as exc:  # argparse: 2 on bad usage, 0 on --help
            return int(exc.code or 0)
        common.setup_logging(args)
        with common.sigterm_as_interrupt():  # every command: SIGTERM stops as Ctrl-C does
            code = int(args._run(args))
            sys.stdout.flush()  # a closed pipe fails here, inside the handlers below
            return code
    except (ScenarioError, ResultsFileError) as exc:
        print(f"nlp-isac: error: {exc}", file=sys.stderr)
        return 2
    except OutputWriteError as exc:  # checked output, failed write (e.g. disk full)
        print(f"nlp-isac: error: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        raise  # main: quietly
    except OSError as exc:  # a path the system refuses (name too long, no permission, ...)
        where = f"{echo(str(exc.filename), 160)}: " if exc.filename else ""
        print(f"nlp-isac: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # one line (a sweep says what its file holds)
        detail = str(exc).splitlines()[0] if str(exc) else ""
        print("nlp-isac: interrupted" + (f": {detail}" if detail else ""), file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
