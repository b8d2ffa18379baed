"""The global method: certified per-position beamforming optimum, a DP trajectory over the
secrecy map F*, and an upper bound of (P1) by a DP over cells (see `method`)."""

from nlp_isac.core.schemes import SCHEMES
from nlp_isac.methods.globalopt.method import (
    POLISH_OPTIONS,
    GlobalOptions,
    global_features,
    solve_global,
)
from nlp_isac.methods.registry import register_method

__all__ = ["GlobalOptions", "solve_global"]

register_method("global", solve_global, SCHEMES,
                "global optimum: certified per-position beamforming, DP over the secrecy map, "
                "joint-NLP polish, and a cell-DP upper bound",
                options={"global": GlobalOptions, **POLISH_OPTIONS}, features=global_features, rank=100)
