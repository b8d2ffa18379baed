"""The warm start of ``scripts/bench_users.py --part monotone``: a K-user design padded with
a beam for one more user (`bench_users.padded`).

A zero beam leaves the covariance, the power and every other user's SINR unchanged, and the
new user's secrecy rate is [0 - 0]^+ = 0, so the padded design verifies with the K design's
objective; the tiny beam of the warm start (1e-10 of the power budget) stays within the
verifier's relative 1e-6.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))

import bench_users  # noqa: E402

from nlp_isac.core.scenario import Scenario  # noqa: E402
from nlp_isac.methods import api  # noqa: E402
from nlp_isac.model import nodes, secrecy  # noqa: E402

USERS = ((250.0, 520.0), (300.0, 560.0), (229.0, 590.0))


@pytest.mark.parametrize("k", [1, 2])
def test_a_zero_beam_keeps_the_design_and_its_objective(k: int) -> None:
    small = Scenario(slots=6, antennas=4, user_m=USERS[0] if k == 1 else USERS[:k])
    r = api.solve(small, "mrt", "ao")
    assert r.verified and r.objective > 0.0
    more = small.replace(user_m=USERS[:k + 1])
    zero, f_zero = bench_users.padded(r, more)
    assert zero.verified and zero.b.shape == (more.slots, k + 1, more.antennas)
    np.testing.assert_array_equal(zero.b[:, :k], r.b)
    assert not np.any(zero.b[:, k])
    np.testing.assert_array_equal(zero.A_s, r.A_s)
    assert f_zero == pytest.approx(r.objective, rel=0, abs=1e-12)
    rates = secrecy.user_secrecy_rates(more, zero.trajectory_m, zero.b, zero.A_s)
    assert np.all(rates[k] == 0.0)                                   # the new user's [0 - 0]^+
    start, f_start = bench_users.padded(r, more, bench_users.NEW_BEAM_SCALE)
    assert start.verified
    power = np.linalg.norm(start.b[:, k], axis=1) ** 2
    np.testing.assert_allclose(power, bench_users.NEW_BEAM_SCALE ** 2 * more.p_max_w, rtol=1e-12)
    phi = nodes.nodes(more, r.trajectory_m).phi[k]                    # along its steering vector
    cos = np.abs(np.sum(np.conj(phi) * start.b[:, k], axis=1)) / (
        np.linalg.norm(phi, axis=1) * np.sqrt(power))
    np.testing.assert_allclose(cos, 1.0, rtol=1e-12)
    assert abs(f_start - r.objective) <= 1e-6    # 1e-10 of the power moves it by ~1e-8


@pytest.mark.slow
def test_the_monotone_floor_on_one_quick_placement() -> None:
    out = bench_users.part_monotone(1, quick=True)
    (row,) = out["rows"]
    assert [s["K"] for s in row["steps"]] == [1, 2, 3, 4]
    assert row["nondecreasing"] and out["floor_met"], row
    for prev, s in zip(row["steps"], row["steps"][1:], strict=False):
        assert s["warm_start"] == "proposed/joint_nlp"      # the padded start was used
        assert s["warm"] >= prev["objective"] - bench_users.VALUE_TOL
        assert s["objective"] == max(s["warm"], s["own"])
