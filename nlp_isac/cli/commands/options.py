"""``nlp-isac options [METHOD]``: every solver option of a method, its default and meaning.

The options are the nested ``--options`` JSON of ``run``, ``compare``, ``sweep`` and
``reproduce`` (and the ``options`` of `nlp_isac.methods.api.solve`), one section per step; see
`nlp_isac.core.options`.
"""

from __future__ import annotations

import argparse

from nlp_isac.core.options import describe
from nlp_isac.methods import toolkit  # noqa: F401  (registers the toolkit's methods)
from nlp_isac.methods.registry import methods, validate_options


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``nlp-isac options``."""
    p.add_argument("method", nargs="?", default=None, metavar="METHOD",
                   help="a method name (default: all methods)")


def run(args: argparse.Namespace) -> int:
    """Entry point of ``nlp-isac options``."""
    table = methods()  # the static table: no solver (nor scipy) is imported
    if args.method is not None:
        validate_options(args.method, None)  # unknown method: exit 2 with did-you-mean
    names = [args.method] if args.method is not None else list(table)
    for i, name in enumerate(names):
        entry = table[name]
        if i:
            print()
        print(f"{name}: {entry.description}")
        print(f"  schemes: {', '.join(entry.schemes)}")
        if not entry.options:
            print("  (no options)")
        for line in describe(entry.options):
            print(line)
    print('\nGive them as JSON, e.g. --options \'{"ao": {"max_outer": 10}}\'.')
    return 0
