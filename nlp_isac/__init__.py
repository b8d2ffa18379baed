"""nlp_isac: secure UAV-enabled ISAC design by nonlinear and convex optimization.

Implements J. Yao et al., "UAV-Enabled Secure ISAC Against Dual Eavesdropping Threats: Joint
Beamforming and Trajectory Design" (IEEE WCL 2025): the paper's AO (SDR+SCA beamforming,
trust-region SCA trajectory), an AO with an exact IPOPT trajectory step, and a direct joint NLP
in CasADi/IPOPT; the paper's baselines, figures and Monte Carlo study.
"""

from importlib.metadata import PackageNotFoundError, version

from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import Scenario, paper_scenario
from nlp_isac.model.verify import verify

try:
    __version__ = version("nlp_isac")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = ["Result", "Scenario", "Status", "__version__", "paper_scenario", "verify"]
