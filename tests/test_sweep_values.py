"""A sweep file refuses what does not fit (unknown schemes, repeated antennas, a verified
status without a rate, negative times, non-finite or outside positions) and carries a digest
of each row tied to its inputs, so an edited value is refused naming the row. No solve."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest

from nlp_isac.core.errors import ResultsFileError
from nlp_isac.core.scenario import Scenario
from nlp_isac.study import sweep_file
from nlp_isac.study.data import InstanceResult, SweepConfig, SweepData

CFG = SweepConfig(antennas=(2, 3), runs=2, seed=3, base=Scenario(slots=6),
                  schemes=("proposed", "mrt"), options={"ao": {"max_outer": 2}})


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A sweep file with every instance recorded (made-up values: nothing here solves)."""
    data = SweepData.empty(CFG)
    for k in range(2):
        for r in range(2):
            data.record(InstanceResult(k, r, np.array([3.0 + k + r / 10, 2.0]),
                                       ("converged", "acceptable"), np.array([1.5, 0.5]),
                                       np.array([4, 3]), ("", "stopped early"), 2.5))
    path = tmp_path_factory.mktemp("sweep") / "s.h5"
    sweep_file.write_sweep(path, data)
    return path


def _edited(src: Path, tmp_path: Path, edit: Callable[[h5py.Group], None]) -> Path:
    path = tmp_path / "edited.h5"
    shutil.copyfile(src, path)
    with h5py.File(path, "r+") as f:
        edit(f["sweep"])
    return path


def test_an_untouched_file_reads_back_with_its_digests(written: Path) -> None:
    data = sweep_file.read_sweep(written)
    assert data.rate_bps_hz[0, 1, 1] == 4.1
    with h5py.File(written, "r") as f:
        stored = f["sweep/row_sha256"][()]
    assert stored.shape == (2, 2) and len({bytes(s) for s in stored.ravel()}) == 4
    assert stored[1, 1].decode() == data.row_digest(1, 1)


def _set(name: str, index: tuple, value) -> Callable[[h5py.Group], None]:
    def edit(g: h5py.Group) -> None:
        arr = g[name][()]
        arr[index] = value
        g[name][...] = arr
    return edit


@pytest.mark.parametrize("edit, text", [
    (_set("avg_secrecy_rate_bps_hz", (0, 1, 0), 99.0),
     "the row M = 3, run 0 does not match its digest"),
    (_set("iterations", (1, 0, 1), 7), "the row M = 2, run 1 does not match its digest"),
    (_set("message", (1, 0, 1), "converged"), "the row M = 2, run 1 does not match"),
    (_set("scheme", (1,), "bogus"), "unknown scheme 'bogus'"),
    (_set("antennas", (1,), 2), "/sweep/antennas repeats an M"),
    (_set("avg_secrecy_rate_bps_hz", (0, 0, 0), np.nan),
     "NaN for a run whose status says it verified"),
    (_set("solve_time_s", (0, 0, 0), -1.0), "/sweep/solve_time_s holds negative"),
    (_set("instance_time_s", (0, 0), np.inf), "/sweep/instance_time_s holds negative or inf"),
    (_set("positions_m", (1, 0, 1), np.nan), "positions_m holds non-finite positions"),
    (_set("positions_m", (1, 0, 1), 1e5), "positions_m holds positions outside the region"),
    (_set("iterations", (0, 0, 0), -5), "/sweep/iterations holds values below -1"),
])
def test_an_edited_or_unfitting_value_is_refused(written: Path, tmp_path: Path, edit,
                                                 text: str) -> None:
    path = _edited(written, tmp_path, edit)
    with pytest.raises(ResultsFileError) as info:
        sweep_file.read_sweep(path)
    assert text in str(info.value), str(info.value)
    assert "\n" not in str(info.value)
