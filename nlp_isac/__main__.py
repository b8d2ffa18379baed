"""``python -m nlp_isac``: the command line (`nlp_isac.cli.main`), as ``nlp-isac``."""

import sys

from nlp_isac.cli import main

sys.exit(main())
