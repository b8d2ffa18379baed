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
    assert v.avg_secrecy_rate_bps_hz == mrt.objective
