"""nlp_isac: secure UAV-enabled ISAC design by nonlinear and convex optimization.

Implements J. Yao et al., "UAV-Enabled Secure ISAC Against Dual Eavesdropping Threats: Joint
Beamforming and Trajectory Design" (IEEE WCL 2025): the paper's AO (SDR+SCA beamforming,
trust-region SCA trajectory), an AO with an exact IPOPT trajectory step, and a direct joint NLP
in CasADi/IPOPT; the paper's baselines, figures and Monte Carlo study.

The public objects (`__all__`): `Scenario` and `paper_scenario` (the problem),
`ScenarioError` (every input error, naming its field), `SCHEMES` and `SchemeSpec` (the
schemes as data), `FEATURES` (what a scenario may ask beyond the paper's problem), `solve`,
`solve_schemes` (the entry point, `nlp_isac.methods.api`; its `methods` is the table of
methods), `register_method` (a plug-in's registration), `Result` and
`Status` (what a method returns), `verify` (the independent verifier). The packages are
layers, each importing only from those below it: core, model, backends, symbolic, steps,
planning, methods, io, study, report, cli (docs/design/layers.md).
"""

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from nlp_isac.core.errors import ScenarioError
    from nlp_isac.core.features import FEATURES
    from nlp_isac.core.result import Result, Status
    from nlp_isac.core.scenario import Scenario, paper_scenario
    from nlp_isac.core.schemes import SCHEMES, SchemeSpec
    from nlp_isac.methods.api import solve, solve_schemes
    from nlp_isac.methods.registry import register_method
    from nlp_isac.model.verify import verify

__all__ = ["FEATURES", "SCHEMES", "Result", "Scenario", "ScenarioError", "SchemeSpec", "Status",
           "__version__", "paper_scenario", "register_method", "solve",
           "solve_schemes", "verify"]

#: Public names loaded on first use (see `__getattr__`), by the module that defines them.
_LAZY = {"ScenarioError": "nlp_isac.core.errors", "FEATURES": "nlp_isac.core.features",
         "Result": "nlp_isac.core.result", "Status": "nlp_isac.core.result",
         "Scenario": "nlp_isac.core.scenario", "paper_scenario": "nlp_isac.core.scenario",
         "SCHEMES": "nlp_isac.core.schemes", "SchemeSpec": "nlp_isac.core.schemes",
         "register_method": "nlp_isac.methods.registry", "verify": "nlp_isac.model.verify",
         "solve": "nlp_isac.methods.api", "solve_schemes": "nlp_isac.methods.api"}


def __getattr__(name: str) -> Any:
    """Every public name (and ``__version__``) on first use, then cached in the module.

    A deliberate exception to imports at the top: ``import nlp_isac`` (which the command
    line and ``python -m nlp_isac`` start with) loads nothing but this module, so that
    ``nlp-isac --help`` does not wait for numpy; `solve` loads the solvers only on a
    method's first run (`nlp_isac.methods.toolkit`).
    """
    if name == "__version__":  # importlib.metadata: a tenth of a second
        from importlib.metadata import PackageNotFoundError, version

        try:
            value = version("nlp_isac")
        except PackageNotFoundError:  # pragma: no cover - running from a source tree
            value = "0.0.0+unknown"
        globals()[name] = value
        return value
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'nlp_isac' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY) | {"__version__"})
