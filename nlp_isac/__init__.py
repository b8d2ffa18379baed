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

from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.features import FEATURES
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario, paper_scenario
from nlp_isac.core.schemes import SCHEMES, SchemeSpec
from nlp_isac.methods.registry import register_method
from nlp_isac.model.verify import verify

if TYPE_CHECKING:
    from nlp_isac.methods.api import solve, solve_schemes

try:
    __version__ = version("nlp_isac")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = ["FEATURES", "SCHEMES", "Result", "Scenario", "ScenarioError", "SchemeSpec", "Status",
           "__version__", "paper_scenario", "register_method", "solve",
           "solve_schemes", "verify"]

#: Public names loaded on first use (see `__getattr__`).
_LAZY = ("solve", "solve_schemes")


def __getattr__(name: str) -> Any:
    """`solve` and `solve_schemes` on first use.

    A deliberate exception to imports at the top: `nlp_isac.methods.api` registers every
    method, which imports cvxpy and casadi (seconds), while ``import nlp_isac`` - the
    scenario, the result type, the verifier - stays light.
    """
    if name in _LAZY:
        from nlp_isac.methods import api  # deferred: cvxpy and casadi (see the docstring)

        return getattr(api, name)
    raise AttributeError(f"module 'nlp_isac' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
