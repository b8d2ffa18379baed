"""Command line: ``nlp-isac run | compare | figures | sweep | reproduce | export | options``.

Each subcommand lives in ``nlp_isac/cli/commands/<name>.py`` and defines ``HELP``,
``add_arguments(parser)`` and ``run(args) -> int``. Exit codes: 0 when every requested
result verified, 1 when one failed, 2 on bad input (a one-line message, no traceback).

``nlp-isac --version`` prints the package's version and the versions and git commit every
output records (`nlp_isac.io.provenance`); it is answered before the subcommands (and the
solvers they import) are loaded.
"""

from __future__ import annotations

import argparse
import os
import sys
from types import ModuleType

from nlp_isac import __version__
from nlp_isac.cli.commands import common
from nlp_isac.core.errors import OutputWriteError, ResultsFileError, ScenarioError, echo
from nlp_isac.io import provenance

#: Subcommand names, in the order ``--help`` lists them (their modules: `subcommands`).
COMMANDS = ("run", "compare", "figures", "sweep", "reproduce", "export", "options")
#: Width of ``--help`` (fixed, so that the README's synopsis is exactly ``--help``'s).
HELP_WIDTH = 92


def _formatter(prog: str) -> argparse.HelpFormatter:
    return argparse.HelpFormatter(prog, width=HELP_WIDTH, max_help_position=30)


def version_text() -> str:
    """What ``--version`` prints: ``nlp-isac <version>``, then one line per library and the
    git commit (`nlp_isac.io.provenance.describe`)."""
    return f"nlp-isac {__version__}\n{provenance.describe()}"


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


def subcommands() -> dict[str, ModuleType]:
    """The subcommand modules by name, in the order of `COMMANDS`."""
    # deferred: the subcommands import the solvers (cvxpy, casadi); --version answers first
    from nlp_isac.cli.commands import compare, export, figures, options, reproduce, run, sweep

    modules = {"run": run, "compare": compare, "figures": figures, "sweep": sweep,
               "reproduce": reproduce, "export": export, "options": options}
    return {name: modules[name] for name in COMMANDS}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nlp-isac", description="Secure UAV-enabled ISAC design (AO, CasADi/IPOPT).",
        formatter_class=_formatter)
    parser.add_argument("--version", action=_VersionAction,
                        help="show the version, the versions of the libraries and the git "
                        "commit, and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in subcommands().items():
        p = sub.add_parser(name, help=module.HELP, description=module.HELP,
                           formatter_class=_formatter)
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
    if _asks_version(args_in):  # fast: no subcommand module (cvxpy, casadi) is imported
        try:
            sys.stdout.write(version_text() + "\n")
            sys.stdout.flush()
        except KeyboardInterrupt:
            print("nlp-isac: interrupted", file=sys.stderr)
            return 130
        return 0
    try:  # a Ctrl-C while the modules load is one line too
        parser = build_parser()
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
