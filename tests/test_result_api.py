"""The result's face to a Python user: a short repr (like OptimizeResult), HTML for notebooks,
and `to_xarray` with named dimensions that holds the stored arrays unchanged."""

from __future__ import annotations

import numpy as np
import pytest

import nlp_isac
from nlp_isac.core.result import Result
from nlp_isac.model.verify import verify


@pytest.fixture(scope="module")
def mrt(small_scenario) -> Result:
    return nlp_isac.solve(small_scenario, "mrt")


def test_repr_is_short_and_says_what_and_how_it_ended(mrt: Result) -> None:
    text = repr(mrt)
    lines = text.splitlines()
    assert len(lines) <= 10, text
    assert lines[0] == f"Result(mrt / ao): {mrt.status}, verified"
    assert f"{mrt.objective:.6g} bps/Hz" in text
    assert "8 slots, 1 user(s), 4 antennas" in text
    assert len(text) < 1000          # the dataclass repr printed every array (tens of kB)
    assert "<pre>" in mrt._repr_html_() and "&lt;" not in repr(mrt)


def test_repr_of_a_failed_result_says_not_verified_and_cuts_the_message(mrt: Result) -> None:
    import dataclasses

    bad = dataclasses.replace(mrt, verified=False, message="line one " * 40 + "\nsecond")
    text = repr(bad)
    assert "NOT verified" in text.splitlines()[0]
    assert "second" not in text and text.splitlines()[-1].endswith("...")


def test_to_xarray_keeps_the_design_with_named_dimensions(small_scenario, mrt: Result) -> None:
    ds = mrt.to_xarray()
    assert ds["b"].dims == ("slot", "user", "antenna")
    assert ds["A_s"].dims == ("slot", "antenna", "antenna_col")
    assert ds["trajectory_m"].attrs["units"] == "m"
    np.testing.assert_array_equal(ds["b"].values, mrt.b)
    np.testing.assert_array_equal(ds["A_s"].values, mrt.A_s)
    np.testing.assert_array_equal(ds["trajectory_m"].values, mrt.trajectory_m)
    assert ds.attrs["scheme"] == "mrt" and ds.attrs["verified"] == 1
    # what xarray holds is the design itself: the verifier gives the same value from it
    v = verify(small_scenario, ds["trajectory_m"].values, ds["b"].values, ds["A_s"].values)
    assert v.objective == mrt.objective


def test_the_objective_has_one_python_name_and_the_old_one_warns(small_scenario,
                                                                 mrt: Result) -> None:
    """``objective`` is the field; ``avg_secrecy_rate_bps_hz`` (the name files store it
    under) still reads the same value, with a DeprecationWarning, on Result and
    Verification alike; it is no constructor keyword any more."""
    import dataclasses

    assert "objective" in {f.name for f in dataclasses.fields(Result)}
    assert "avg_secrecy_rate_bps_hz" not in {f.name for f in dataclasses.fields(Result)}
    v = verify(small_scenario, mrt.trajectory_m, mrt.b, mrt.A_s)
    for obj in (mrt, v):
        with pytest.warns(DeprecationWarning, match=r"\.avg_secrecy_rate_bps_hz is "
                          r"deprecated: use \.objective"):
            old = obj.avg_secrecy_rate_bps_hz
        assert old == obj.objective and np.isfinite(old)
    with pytest.raises(TypeError, match="avg_secrecy_rate_bps_hz"):
        Result("proposed", "ao", mrt.status, mrt.trajectory_m, mrt.b, mrt.A_s,
               mrt.objective_history, avg_secrecy_rate_bps_hz=1.0)


def _old_name_uses(source: str) -> list[int]:
    """Lines of ``source`` that read, set or pass the deprecated Python name (an attribute
    or a keyword argument; a string such as a file's column name does not count)."""
    import ast

    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and node.attr == "avg_secrecy_rate_bps_hz":
            lines.append(node.lineno)
        elif isinstance(node, ast.keyword) and node.arg == "avg_secrecy_rate_bps_hz":
            lines.append(node.value.lineno)
    return lines


def test_no_module_of_the_package_uses_the_deprecated_name() -> None:
    from pathlib import Path

    # the check itself sees both forms, and not the file name in a string
    assert _old_name_uses("r.avg_secrecy_rate_bps_hz\nResult(avg_secrecy_rate_bps_hz=1)\n"
                          "g.attrs['avg_secrecy_rate_bps_hz'] = r.objective\n") == [1, 2]
    root = Path(nlp_isac.__file__).parent
    found = {str(p.relative_to(root)): _old_name_uses(p.read_text(encoding="utf-8"))
             for p in sorted(root.rglob("*.py"))}
    assert len(found) > 50
    assert {k: v for k, v in found.items() if v} == {}
