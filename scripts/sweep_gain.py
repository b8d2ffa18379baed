"""Per-run gain of one Monte Carlo sweep over another on the same runs (the docs' "every
run is at least its `ao` run" and the statuses of a study).

Both files must be sweeps of the same antenna numbers and seed (the method may differ); a
shorter sweep is compared on its runs, which are the first runs of the longer one. For every
scheme present in both, the gain ``rate(file) - rate(baseline)`` is taken over the paired
runs where both are finite (verified).

Usage::

    python scripts/sweep_gain.py data/sweep_joint_seed1.h5 --baseline data/sweep_paper_seed1.h5
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from nlp_isac.core.errors import ResultsFileError
from nlp_isac.study import sweep_file
from nlp_isac.study.data import SweepData


def _paired_gains(data: SweepData, base: SweepData
                  ) -> list[tuple[str, int, int, np.ndarray]]:
    """(scheme, its index in ``data``, in ``base``, gain (K, R) bps/Hz) per scheme present in
    both, over the leading runs the two share (run r of a seed is the same node placement in
    a sweep of any length); ValueError when the antennas or those runs' positions differ."""
    if not np.array_equal(data.antennas, base.antennas):
        raise ValueError(f"antennas differ: {data.antennas.tolist()} against "
                         f"{base.antennas.tolist()}")
    R = min(data.positions_m.shape[0], base.positions_m.shape[0])
    a, b = data.positions_m[:R], base.positions_m[:R]
    if a.shape != b.shape or not np.allclose(a, b, rtol=0.0, atol=1e-9):
        raise ValueError("the two sweeps are not of the same node positions (use the same "
                         "--seed, targets and eavesdroppers)")
    return [(scheme, s, base.schemes.index(scheme),
             data.rate_bps_hz[s, :, :R] - base.rate_bps_hz[base.schemes.index(scheme), :, :R])
            for s, scheme in enumerate(data.schemes) if scheme in base.schemes]


def gains(data: SweepData, base: SweepData) -> dict[str, dict[str, float]]:
    """Per scheme present in both: min, mean and max gain (bps/Hz), the number of runs
    compared and the number below the baseline by more than 1e-9."""
    out: dict[str, dict[str, float]] = {}
    for scheme, _, _, g in _paired_gains(data, base):
        g = g[np.isfinite(g)]
        out[scheme] = {"runs": int(g.size), "min": float(g.min(initial=np.inf)),
                       "mean": float(g.mean()) if g.size else float("nan"),
                       "max": float(g.max(initial=-np.inf)),
                       "below": int(np.sum(g < -1e-9))}
    return out


def differing(data: SweepData, base: SweepData, tol: float
              ) -> list[tuple[str, int, int, float, str, str]]:
    """(scheme, M, run, gain, baseline status, status) of every paired run whose gain differs
    from 0 by more than ``tol``."""
    return [(scheme, int(data.antennas[k]), int(r), float(g[k, r]), str(base.status[sb, k, r]),
             str(data.status[s, k, r]))
            for scheme, s, sb, g in _paired_gains(data, base)
            for k, r in zip(*np.nonzero(np.abs(np.nan_to_num(g)) > tol), strict=True)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sweep", type=Path)
    ap.add_argument("--baseline", type=Path, required=True)
    ap.add_argument("--list", type=float, default=None, metavar="TOL",
                    help="also list every run whose gain differs from 0 by more than TOL")
    args = ap.parse_args(argv)
    try:
        data, base = sweep_file.read_sweep(args.sweep), sweep_file.read_sweep(args.baseline)
    except ResultsFileError as e:       # no such file, not a sweep, corrupt
        print(e, file=sys.stderr)
        return 2
    try:
        table = gains(data, base)
    except ValueError as e:
        print(f"{args.sweep} against {args.baseline}: {e}", file=sys.stderr)
        return 2
    print(f"{args.sweep} ({data.config.method}) against {args.baseline} "
          f"({base.config.method})")
    print("statuses:", data.counts())
    print("| scheme | runs | min gain | mean gain | max gain | runs below |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for scheme, g in table.items():
        print(f"| {scheme} | {g['runs']} | {g['min']:+.2e} | {g['mean']:+.4f} | "
              f"{g['max']:+.4f} | {g['below']} |")
    if args.list is not None:
        for scheme, k, r, g, was, now in differing(data, base, args.list):
            print(f"{scheme} M={k} run {r}: {g:+.3e} ({was} -> {now})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
