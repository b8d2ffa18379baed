"""The global method: certified per-position beamforming optimum, a DP trajectory over the
secrecy map F*, and an upper bound of (P1) by a DP over cells (see `method`; K users:
`users`). Registered as ``global`` by `nlp_isac.methods.toolkit`."""

from nlp_isac.methods.globalopt.method import GlobalOptions
from nlp_isac.methods.globalopt.users import solve_global

__all__ = ["GlobalOptions", "solve_global"]
