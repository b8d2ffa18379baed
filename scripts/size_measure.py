"""Measure peak memory and wall time of ``nlp-isac run --schemes proposed`` at several sizes
and compare them with `nlp_isac.planning.initial.size_estimate` (the fit behind the size check).

Usage::

    python scripts/size_measure.py                  # N = 24, 48, 96 at M = 4; M = 32, 64 at N = 24
    python scripts/size_measure.py 24x128 192x4     # chosen (slots x antennas)

Each size runs in a fresh process with one BLAS thread; the peak RSS is that child's
``ru_maxrss``. Large sizes take minutes (N = 192: ~4 min, 5 GB; M = 128: ~80 s, 10 GB).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from nlp_isac.core.scenario import Scenario  # noqa: E402
from nlp_isac.planning.initial import size_estimate  # noqa: E402

DEFAULT = ("24x4", "48x4", "96x4", "24x32", "24x64")


def measure(slots: int, antennas: int, folder: Path) -> tuple[float, float]:
    """(peak RSS in GB, wall seconds) of one run in a fresh process."""
    toml = folder / f"s_{slots}_{antennas}.toml"
    toml.write_text(f"slots = {slots}\nantennas = {antennas}\n", encoding="utf-8")
    code = ("import resource, sys; from nlp_isac.cli.app import main; rc = main(); "
            "print('maxrss_kb', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, "
            "file=sys.stderr); sys.exit(rc)")
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1",
           "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", code, "run", "--scenario", str(toml), "--schemes",
                        "proposed", "--quiet", "--out", str(folder / f"o_{slots}_{antennas}.h5")],
                       env=env, check=False, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    kb = [int(line.split()[1]) for line in p.stderr.splitlines() if line.startswith("maxrss_kb")]
    return (kb[-1] / 1e6 if kb else float("nan")), wall


def main(argv: list[str]) -> int:
    sizes = argv or list(DEFAULT)
    print(f"{'N':>5} {'M':>5} {'RSS [GB]':>9} {'estimate [GB]':>14} {'wall [s]':>9} "
          f"{'estimate [s]':>13}")
    with tempfile.TemporaryDirectory() as tmp:
        for spec in sizes:
            n, m = (int(x) for x in spec.lower().split("x"))
            gb, wall = measure(n, m, Path(tmp))
            mem, secs, _ = size_estimate(Scenario(slots=n, antennas=m))
            print(f"{n:>5} {m:>5} {gb:>9.2f} {mem / 1e9:>14.2f} {wall:>9.1f} {secs:>13.1f}",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
