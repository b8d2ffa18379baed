"""Command line: ``nlp-isac run | compare | figures | sweep | reproduce | export | options``.

Each subcommand lives in ``nlp_isac/commands/<name>.py`` and defines ``HELP``,
``add_arguments(parser)`` and ``run(args) -> int``. Exit codes: 0 when every requested
result verified, 1 when one failed, 2 on bad input (a one-line message, no traceback).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from nlp_isac.commands import common
from nlp_isac.errors import OutputWriteError, ResultsFileError, ScenarioError

#: Subcommand modules, in the order ``--help`` lists them.
COMMANDS = ("run", "compare", "figures", "sweep", "reproduce", "export", "options")


def build_parser() -> argparse.ArgumentParser:
    from nlp_isac import __version__

    parser = argparse.ArgumentParser(
        prog="nlp-isac", description="Secure UAV-enabled ISAC design (AO, CasADi/IPOPT).")
    parser.add_argument("--version", action="version", version=f"nlp-isac {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        module = importlib.import_module(f"nlp_isac.commands.{name}")
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: 2 on bad usage, 0 on --help
        return int(exc.code or 0)
    common.setup_logging(args)
    try:
        return int(args._run(args))
    except (ScenarioError, ResultsFileError) as exc:
        print(f"nlp-isac: error: {exc}", file=sys.stderr)
        return 2
    except OutputWriteError as exc:  # checked output, failed write (e.g. disk full)
        print(f"nlp-isac: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("nlp-isac: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
