"""A short run of the input fuzzer (`scripts/fuzz_inputs.py`): TOML values, option JSON and
tampered results and sweep files through the CLI in-process, with no traceback, no hang, no
false `verified` and no lost file. The full run (2,000+ cases) is the script's."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _fuzzer():
    spec = importlib.util.spec_from_file_location("fuzz_inputs",
                                                  REPO / "scripts" / "fuzz_inputs.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["fuzz_inputs"] = module
    spec.loader.exec_module(module)
    return module


def test_fifty_fuzz_cases_find_nothing() -> None:
    fuzz = _fuzzer()
    summary = fuzz.fuzz(48, seed=7, solves=0, subprocesses=0)
    assert summary["failures"] == [], summary["failures"]
    per_kind = {k: sum(n for key, n in summary["counts"].items() if key.startswith(k + ":"))
                for k in fuzz.KINDS}
    assert per_kind == {k: 12 for k in fuzz.KINDS}        # every case ran and was counted
    # the tampering reaches the readers: some files are refused (exit 2)
    assert summary["counts"].get("results: exit 2", 0) + summary["counts"].get(
        "sweep: exit 2", 0) > 0
