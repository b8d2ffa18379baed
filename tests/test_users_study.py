"""``scripts/users_study.py`` at a tiny size (K = 1, 2; 4 slots): each stored point is a
verified design whose per-user rates give its objective, K = 1 is one problem under both
objectives, each point names the method that solved it (ao, else the skip rule's first
able method), and a point no method solves is stored as missing (None), never as 0."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))

import users_study  # noqa: E402


@pytest.mark.slow
def test_users_study_points_are_verified_or_missing() -> None:
    data = users_study.run(slots=4, users=2, seed=1)
    rows = {(r["objective"], r["users"], r["scheme"]): r for r in data["rows"]}
    assert data["user_points_m"][0] == [250.0, 520.0]   # the paper's user first
    assert data["user_points_m"] == [list(p) for p in users_study.user_points(
        users_study.paper_scenario().replace(slots=4), 2, 1)]   # the same draw again
    for (objective, k, _scheme), r in rows.items():
        if r["value"] is None:
            assert r["status"] == "refused" and r["message"] and r["user_values"] is None
            continue
        per = np.asarray(r["user_values"])
        assert per.shape == (k,) and np.all(per >= 0.0)
        want = per.sum() if objective == "sum" else per.min()
        assert r["value"] == pytest.approx(want, rel=1e-12, abs=1e-12)
    for scheme in ("proposed", "straight_flight", "mrt", "zf"):   # K = 1: the same problem
        assert rows[("sum", 1, scheme)]["value"] == rows[("min", 1, scheme)]["value"]
    # each point is solved by ao where the skip rule lets it, else by the first method the
    # rule names (the min objective with two users and an SDR-based scheme: joint_nlp)
    for (objective, k, scheme), r in rows.items():
        sdr = scheme in ("proposed", "no_sensing_security", "straight_flight")
        want = "joint_nlp" if (objective == "min" and k >= 2 and sdr) else "ao"
        assert r["method"] == want, (objective, k, scheme, r["method"])
    assert data["preferred_method"] == "ao"
    for scheme in ("proposed", "no_sensing_security", "straight_flight", "mrt"):
        assert rows[("min", 2, scheme)]["value"] is not None, rows[("min", 2, scheme)]
