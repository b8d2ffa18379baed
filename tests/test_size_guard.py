"""The size guard estimates what the chosen method's path allocates (issue 27, item 1)."""

from __future__ import annotations

import pytest

from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.scenario import Scenario
from nlp_isac.methods import api
from nlp_isac.planning import initial


def test_the_size_guard_follows_the_method_path() -> None:
    """N = 384: the AO's N-slot cvxpy problems (130 kB N^2, about 19 GB) are refused; the joint
    NLP from its per-slot SDR start (2.2 kB N^2: 0.56 GB measured) is admitted, unless its
    options ask for the N-slot start."""
    sc = Scenario(slots=384, duration_s=192.0)
    ao, _, field = initial.size_estimate(sc, {"optimized"})
    nlp, _, _ = initial.size_estimate(sc, {"optimized"}, path="nlp")
    assert field == "slots" and ao > initial.MEMORY_LIMIT_B > 1e9 > nlp
    assert ao - nlp == pytest.approx((1.3e5 - 2.2e3) * 384 ** 2)
    api.check_inputs(sc, ["proposed"], "joint_nlp")
    for method, options in (("ao", None), ("joint_nlp_from_ao", None),
                            ("joint_nlp", {"beamforming": {"per_slot": False}})):
        with pytest.raises(ScenarioError, match="slots: is 384"):
            api.check_inputs(sc, ["proposed"], method, options)
