"""The worked examples of docs/examples run as a user runs them (a fresh interpreter, the
script's own --quick size) and their numbers say what their pages claim."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _run(script: str, out: Path) -> dict:
    p = subprocess.run([sys.executable, str(REPO / "docs" / "examples" / script), "--quick",
                        "--out", str(out)], capture_output=True, text=True, timeout=600,
                       check=False)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "Traceback" not in p.stderr
    return json.loads(out.read_text(encoding="utf-8"))


def test_warm_start_example(tmp_path: Path) -> None:
    data = _run("warm_start.py", tmp_path / "ws.json")
    rows = data["rows"]
    assert [r["p_max_w"] for r in rows] == [0.5, 1.0, 2.0]
    assert data["provenance"]["versions"]["numpy"]
    # the page's claim: along increasing P_max the warm start is feasible and the AO keeps
    # at least its value, so the warm value never falls below the previous point's
    for before, r in zip(rows, rows[1:], strict=False):
        assert r["warm_bps_hz"] >= before["warm_bps_hz"] - 1e-9
    assert rows[0]["warm_bps_hz"] == rows[0]["cold_bps_hz"]     # the first point is cold


@pytest.mark.slow      # a study: four methods on the paper scenario (16 s)
def test_solver_comparison_example(tmp_path: Path) -> None:
    data = _run("solver_comparison.py", tmp_path / "sc.json")
    rows = data["rows"]
    assert {r["method"] for r in rows} == {"ao", "ao_ipopt", "joint_nlp_from_ao", "global"}
    assert all(r["verified"] for r in rows)
    bound = rows[0]["bound_bps_hz"]
    assert math.isfinite(bound), "the quick run's bound must be certified"
    for r in rows:   # a certified bound is above every verified value
        assert r["value_bps_hz"] <= bound * (1 + 1e-9)
        assert r["of_bound"] == pytest.approx(r["value_bps_hz"] / bound, rel=1e-12)
    best = max(r["value_bps_hz"] for r in rows if r["method"] != "global")
    glob = next(r for r in rows if r["method"] == "global")
    assert glob["value_bps_hz"] >= best - 1e-6     # its DP path is polished by the joint NLP
