"""Layer 10, the top: the command line ``nlp-isac``.

`app` holds the parser and `main` (the console script's entry point, exported here), and
`commands` one module per subcommand.
"""

from nlp_isac.cli.app import main

__all__ = ["main"]
