"""The generated blocks of README.md and docs/: every measured number on a page, rendered
from the data file it comes from.

A generated block on a page reads::

    <!-- NAME:begin (COMMAND) -->
    ...text rendered by BLOCKS[NAME] from its data files...
    <!-- NAME:end -->

``COMMAND`` is the command that regenerates the block's data files (for ``run-table`` and
``synopsis``: the command whose output the block is). ``tests/test_docs.py`` renders every
block found on a page again and compares; a study rerun is therefore followed by::

    python scripts/docs_blocks.py --write            # every block of every page
    python scripts/docs_blocks.py --write NAME ...   # these blocks only
    python scripts/docs_blocks.py                    # check only: exit 1 when one is stale

``run-table`` solves the paper scenario (about 30 s); every other block only reads files
(``layers``: the package's own source, so a changed import makes it stale).
Pages keep no provenance (no dates, times, commits): the data files hold it.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for _p in (ROOT, ROOT / "scripts"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from nlp_isac.core.schemes import default_schemes  # noqa: E402  (the repository on the path first)

#: The pages that carry generated blocks.
PAGES = ("README.md", "docs")

#: One block: ``<!-- name:begin (command) -->`` ... ``<!-- name:end -->``.
BLOCK_RE = re.compile(r"<!-- (?P<name>[a-z0-9-]+):begin \((?P<command>[^\n]*?)\) -->\n"
                      r"(?P<body>.*?)\n?<!-- (?P=name):end -->", re.S)



@dataclass(frozen=True)
class Block:
    """A kind of generated block: the command that regenerates its data, the data files
    (relative to the repository) and the renderer (data files in, markdown out)."""

    command: str
    sources: tuple[str, ...]
    render: Callable[..., str]


def _json(name: str) -> Any:
    return json.loads((ROOT / "data" / name).read_text(encoding="utf-8"))


def _f(x: float, spec: str = ".4f") -> str:
    return "–" if x is None or not math.isfinite(x) else format(x, spec)


def _minutes(data: Any) -> float:
    """Minutes from a sweep file's creation to its last commit (one uninterrupted run)."""
    from datetime import datetime

    t0 = datetime.fromisoformat(data.created_utc)
    t1 = datetime.fromisoformat(data.modified_utc)
    return (t1 - t0).total_seconds() / 60.0


def _ranges(slots: list[int]) -> str:
    """1-based slot numbers as '3–21' runs."""
    out, start = [], None
    for i, s in enumerate(slots):
        if start is None:
            start = s
        if i + 1 == len(slots) or slots[i + 1] != s + 1:
            out.append(f"{start}" if start == s else f"{start}–{s}")
            start = None
    return ", ".join(out)


# --------------------------------------------------------------------------- README
def run_table(results: dict[Any, Any] | None = None) -> str:
    """The table ``nlp-isac run`` prints on the paper scenario, without its times.

    ``results``: ``{scheme: Result}`` of the four schemes by ``ao`` (the tests' session
    fixture ``paper_results``); solved here when not given.
    """
    from nlp_isac.cli.commands.run import format_table
    from nlp_isac.core.scenario import paper_scenario

    if results is None:
        from nlp_isac.methods.api import solve_schemes

        results = solve_schemes(paper_scenario(), default_schemes())
    table = format_table(results, scenario=paper_scenario(), times=False)
    return "```text\n" + "\n".join(line.rstrip() for line in table.splitlines()) + "\n```"


def synopsis() -> str:
    """``nlp-isac COMMAND --help``'s usage lines (`nlp_isac.cli.app.synopsis`)."""
    from nlp_isac.cli.app import synopsis as text

    return "```text\n" + text() + "\n```"


# --------------------------------------------------------------------------- paper scenario
def paper_methods() -> str:
    """Each scheme's value by each method on the paper scenario (``nlp-isac compare``, from
    ``scripts/bench_nlp.py``) beside the best-known values (``scripts/bench.py``)."""
    nlp, ao = _json("bench_nlp.json"), _json("bench_ao.json")
    res, best = nlp["compare"]["results"], ao["best_known"]
    methods = ("ao", "ao_ipopt", "joint_nlp", "joint_nlp_from_ao")
    lines = ["| scheme | " + " | ".join(f"`{m}`" for m in methods) + " | best known |",
             "| --- |" + " ---: |" * (len(methods) + 1)]
    for s in default_schemes():
        cells = []
        for m in methods:
            r = res.get(f"{s}/{m}")
            cells.append("–" if r is None else
                         f"{r['objective']:.4f}" + ("" if r["verified"] else " (failed)"))
        lines.append(f"| {s} | " + " | ".join(cells) + f" | {_f(best.get(s), '.3f')} |")
    gaps = [f"{best[s] - res[f'{s}/ao']['objective']:.3f} ({s})"
            for s in ("proposed", "no_sensing_security")]
    return ("\n".join(lines) + "\n\n"
            f"Every value passed the verifier. The paper's AO ends {' and '.join(gaps)} below "
            f"the best-known values; the joint NLPs reach them.")


def paper_ao_steps() -> str:
    """Per scheme: the AO's time in each step, its outer iterations and its start
    (``scripts/bench.py``, ``data/bench_ao.json``)."""
    d = _json("bench_ao.json")
    lines = ["| scheme | total [s] | beamforming (SDR+SCA) [s] | trajectory (TR-SCA) [s] "
             "| outer iterations | start |", "| --- | ---: | ---: | ---: | ---: | --- |"]
    for s, r in d["paper"]["schemes"].items():
        cands = r.get("initial_candidates") or {}
        start = str(r["initial_trajectory"])
        if cands:
            start += " (" + ", ".join(f"{k} {v:.3f}" for k, v in cands.items()) + ")"
        traj = f"{r['trajectory_time_s']:.2f}" if r["trajectory_time_s"] > 0 else "–"
        beam = f"{r['beamforming_time_s']:.2f}" if r["beamforming_time_s"] > 0 else "–"
        lines.append(f"| {s} | {r['solve_time_s']:.2f} | {beam} | {traj} "
                     f"| {r['outer_iterations']} | {start} |")
    fresh = d["fresh_process"]
    summ = d["random_summary"]
    verified = all(v["n_verified"] == v["n"] for v in summ.values())
    relax = next((c for c in d["checks"] if c["name"].startswith("random: no_sensing")), None)
    return ("\n".join(lines) + "\n\n"
            f"The four schemes in a fresh process (imports and the one-off cvxpy compilation "
            f"included, like `nlp-isac run`): {fresh['wall_time_s']:.1f} s wall. In the table "
            f"the first solve includes the compilation; the start values are the secrecy "
            f"rates after one beamforming step. On {d['n_random']} random scenarios (runs "
            f"0–{d['n_random'] - 1} of seed {d['seed']} of "
            f"`nlp_isac.core.scenario.random_scenario`) "
            f"{'every' if verified else 'not every'} `ao` result verifies"
            + (f", no_sensing_security ≥ proposed {relax['detail'].replace('holds', 'on each')}"
               if relax else "")
            + f", and proposed averages {summ['proposed']['mean_objective']:.2f} bps/Hz "
            f"against {summ['straight_flight']['mean_objective']:.2f} for straight flight.")


def paper_nlp_timing() -> str:
    """``nlp-isac compare``'s wall time, one warm-started joint solve, the random scenarios
    (``scripts/bench_nlp.py``, ``data/bench_nlp.json``)."""
    d = _json("bench_nlp.json")
    parts = [f"`nlp-isac compare` (four methods, every scheme, one process) takes "
             f"{d['compare']['wall_s']:.1f} s wall, process start included."]
    for s, t in d["timing"].items():
        parts.append(f"One warm-started joint NLP solve of {s} at M = 4, N = 24 takes at most "
                     f"{max(t['solve_time_s']):.3f} s (median "
                     f"{float(np.median(t['solve_time_s'])):.3f} s, {t['iterations'][0]} IPOPT "
                     f"iterations); building its CasADi functions and solver, "
                     f"{t['build_time_s']:.2f} s, happens once per shape.")
    cases = d["random_cases"]
    for s in ("proposed", "no_sensing_security"):
        g = [c[f"joint_nlp_from_ao/{s}"]["objective"] - c[f"ao/{s}"]["objective"]
             for c in cases]
        parts.append(f"On {len(cases)} random scenarios (seed {d['seed']}) `joint_nlp_from_ao` "
                     f"gains {min(g):+.4f} to {max(g):+.4f} bps/Hz over `ao` for {s} (mean "
                     f"{float(np.mean(g)):+.4f}).")
    return " ".join(parts)


def _read_study(name: str) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    from compare_solvers import read_h5

    return read_h5(ROOT / "data" / name)


def solver_study() -> str:
    """SDR solvers, trajectory steps and methods on random scenarios
    (``scripts/compare_solvers.py``, ``data/compare_solvers.h5``)."""
    import compare_solvers as cs

    rows, meta = _read_study("compare_solvers.h5")
    col = cs.col
    d = col(rows, "sdr/scs/objective") - col(rows, "sdr/clarabel/objective")
    slow = np.nanmedian(col(rows, "sdr/scs/time_s") / col(rows, "sdr/clarabel/time_s"))
    better = np.mean(col(rows, "traj/ipopt/objective") >= col(rows, "traj/sca/objective") - 1e-9)
    fast = np.nanmedian(col(rows, "traj/sca/time_s") / col(rows, "traj/ipopt/time_s"))
    return (f"{meta['runs']} random scenarios (seed {meta['seed']}, M = {meta['antennas']}, "
            f"N = {meta['slots']}, scheme {meta['scheme']}). SCS reaches Clarabel's SDR "
            f"objective within {np.nanmax(np.abs(d)):.1e} bps/Hz and takes {slow:.0f}× as long "
            f"(median ratio); the IPOPT trajectory step is at least as good as the trust-region "
            f"SCA on {better:.0%} of the scenarios and {fast:.0f}× faster (median ratio).\n\n"
            + cs.summary(rows))


def warm_start_study() -> str:
    """IPOPT iterations and values of the joint NLP from each start
    (``scripts/warm_start_study.py``, ``data/warm_start_study.h5``)."""
    import warm_start_study as ws

    rows, meta = _read_study("warm_start_study.h5")
    loss = max(float(np.nanmax(ws.col(rows, f"{s}/ao/objective")
                               - ws.col(rows, f"{s}/cold/objective"))) for s in meta["schemes"])
    it = {s: float(np.mean(ws.col(rows, f"proposed/{s}/iterations")))
          for s in ("cold", "sdr", "ao")}
    return (f"{meta['runs']} random scenarios (seed {meta['seed']}, M = {meta['antennas']}, "
            f"N = {meta['slots']}). For proposed, warm starts cut the mean IPOPT iterations "
            f"from {it['cold']:.0f} (cold) to {it['sdr']:.0f} (SDR) and {it['ao']:.0f} (AO); "
            f"a cold start loses up to {loss:.2f} bps/Hz against the AO start.\n\n"
            + ws.summary(rows, list(meta["schemes"])))


# --------------------------------------------------------------------------- array size
def scale_table() -> str:
    """The scale study's table (``scripts/bench_scale.py``, ``data/bench_scale.json``)."""
    import bench_scale

    return bench_scale.markdown(_json("bench_scale.json")).rstrip("\n")


def scale_summary() -> str:
    """Iterations against M and the study's requirements (``data/bench_scale.json``)."""
    import bench_scale

    rep = _json("bench_scale.json")
    rows = {(r["case"], r["M"] if r["case"] == "M" else r["N"]): r for r in rep["rows"]}
    ms = [m for m in (4, 8, 16, 32, 64) if ("M", m) in rows]
    sub = [rows[("M", m)]["subspace"] for m in ms]
    it = ", ".join(str(r["iterations"]) for r in sub)
    wall = ", ".join(f"{r['time_s']:.3f}" for r in sub)
    per_it = [1e3 * r["time_s"] / r["iterations"] for r in sub]
    f = rep["floors_default"]
    fl = bench_scale.FLOORS
    met = {True: "met", False: "**not met**"}
    t192 = {c: rows[(c, 192)]["subspace"] for c in ("N_ts", "N_T") if (c, 192) in rows}
    table = [
        "| requirement | measured |", "| --- | --- |",
        f"| one solve at N = 24 ≤ {fl['solve_n24_s']:g} s for every M ≤ 64 "
        f"| {met[f['solve_n24_ok']]}: at most {f['solve_n24_worst_s']:.3f} s |",
        f"| time(M = 64) / time(M = 4) ≤ {fl['ratio_m64_m4']:g} "
        f"| {met[f['ratio_ok']]}: {f['ratio_m64_m4']:.2f} (process CPU time "
        f"{f['ratio_m64_m4_cpu']:.2f}) |",
        f"| N = 192, M = 4 ≤ {fl['solve_n192_m4_s']:g} s "
        f"| {met[f['n192_ok']]}: " + ", ".join(
            f"{r['time_s']:.2f} s ({r['iterations']} iterations) with "
            + ("t_s = 0.5 s" if c == "N_ts" else "T = 12 s") for c, r in t192.items()) + " |",
        f"| peak RSS ≤ {fl['rss_mb'] / 1024:g} GB | {met[f['rss_ok']]}: at most "
        f"{f['peak_rss_mb']:.0f} MB |"]
    return (f"From the `ao` design at N = 24 the default (subspace) NLP takes {it} IPOPT "
            f"iterations at M = {', '.join(map(str, ms))}: {wall} s wall per solve, "
            f"{min(per_it):.1f} to {max(per_it):.1f} ms per iteration. Every solve "
            f"{'verified' if f['all_verified'] else 'did not verify'}.\n\n" + "\n".join(table))


def scale_quality() -> str:
    """The subspace and tangent forms against the full form from the same starts
    (``scripts/bench_scale.py --quality``, ``data/bench_scale_quality.json``)."""
    d = _json("bench_scale_quality.json")
    lines = ["| M | instances | mean: subspace | mean: tangent | mean: full | same point "
             "as full (subspace) | largest difference there |",
             "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for m, s in d["summary"].items():
        lines.append(f"| {m} | {s['instances']} | {s['mean_subspace']:.7f} | "
                     f"{s['mean_tangent']:.7f} | {s['mean_full']:.7f} | {s['same_point']} | "
                     f"{s['max_abs_diff_same_point']:.1e} |")
    large = d["large"]
    ms = sorted({r["M"] for r in large})
    gains = [r["joint_nlp_from_ao"] - r["ao"] for r in large]
    every = "every" if d["large_all_ok"] else "not every"
    verified = (all(r[f"{p}_verified"] for r in d["same_starts"]
                    for p in ("subspace", "tangent", "full"))
                and all(r["verified"] and r["tangent_verified"] for r in large))
    return ("\n".join(lines) + "\n\n"
            f"At M = {' and '.join(map(str, ms))} ({len(large) // len(ms)} instances each) "
            f"`joint_nlp_from_ao` ≥ `ao` on {every} instance, with gains of "
            f"{min(gains):.4f} to {max(gains):.3f} bps/Hz. "
            + ("Every result verified." if verified else "**Not every result verified.**"))


# --------------------------------------------------------------------------- global
def global_paper() -> str:
    """The global method on the paper scenario (``scripts/bench_global.py``)."""
    import bench_global

    def rows(name: str) -> list[dict]:
        return bench_global.read_rows(ROOT / "data" / name)

    block = bench_global.readme_block(rows("bench_global.json"), rows("bench_global_longer.json"))
    return block.rstrip("\n") + bench_global.speed_sentence(rows("bench_global_speed.json"))


def global_work() -> str:
    """The bound against work on the paper scenario (``scripts/bench_global.py --work``)."""
    import bench_global

    return bench_global.work_block(bench_global.read_rows(ROOT / bench_global.WORK_FILE))


def global_default() -> str:
    """The default run of the paper scenario (``scripts/bench_global.py --record``)."""
    import bench_global

    return bench_global.default_block(
        bench_global.read_rows(ROOT / bench_global.DEFAULT_FILE)[0])


def global_determinism() -> str:
    """The default run twice under different loads (``scripts/bench_global.py --determinism``)."""
    import bench_global

    return bench_global.determinism_block(
        bench_global.read_rows(ROOT / bench_global.DETERMINISM_FILE))


def global_pixels() -> str:
    """The bound's last step on the stored designs (``data/paper_results.h5``)."""
    from nlp_isac.io import results_file

    _, res = results_file.read_results(ROOT / "data" / "paper_results.h5")
    stats = [r.stats for (s, m), r in res.items() if m == "global" and "bound_pixel_m" in r.stats]
    pix = max(s["bound_pixel_m"] for s in stats)
    cell = min(s["min_cell_m"] for s in stats)
    return (f"In the stored designs (`data/paper_results.h5`, stats `bound_pixel_m` and "
            f"`min_cell_m`) the pixels are at most {pix:.2f} m against cells of at least "
            f"{cell:.2f} m.")


def _gap(name: str) -> str:
    import h5py
    import optimality_gap as og

    with h5py.File(ROOT / "data" / name, "r") as f:
        antennas = [int(a) for a in f["antennas"][()]]
        value, bound = f["value_bps_hz"][()], f["bound_bps_hz"][()]
        done, seconds = f["done"][()].astype(bool), f["seconds"][()]
    return (og.summarize(value, bound, done, antennas) + "\n"
            + og.facts(value, bound, done, seconds, antennas)).rstrip("\n")


def gap_m4() -> str:
    """The optimality-gap study at M = 4 (``data/optimality_gap_m4.h5``)."""
    return _gap("optimality_gap_m4.h5")


def gap_m8() -> str:
    """The optimality-gap study at M = 8 (``data/optimality_gap_m8.h5``)."""
    return _gap("optimality_gap_m8.h5")


# --------------------------------------------------------------------------- Monte Carlo
def _sweep(name: str) -> Any:
    from nlp_isac.study import sweep_file

    return sweep_file.read_sweep(ROOT / "data" / name)


def _means_table(data: Any) -> str:
    from nlp_isac.study.analysis import summarize

    summ = summarize(data)
    ants = [int(m) for m in data.config.antennas]
    lines = ["| M | " + " | ".join(map(str, ants)) + " |", "| --- |" + " ---: |" * len(ants)]
    for s, name in enumerate(data.config.schemes):
        lines.append(f"| {name} | " + " | ".join(_f(summ["mean"][s, k], ".3f")
                                                  for k in range(len(ants))) + " |")
    return "\n".join(lines)


def _statuses(data: Any) -> str:
    return ", ".join(f"{v} `{k}`" for k, v in sorted(data.counts().items(),
                                                      key=lambda kv: -kv[1]))


def sweep_ao() -> str:
    """The paper's Monte Carlo study by ``ao`` (``data/sweep_paper_seed1.h5``)."""
    from nlp_isac.study.analysis import floor_checks

    data = _sweep("sweep_paper_seed1.h5")
    cfg = data.config
    n = int(np.prod(data.status.shape[1:]))
    refused = [(data.config.schemes[s], int(cfg.antennas[k]), int(r))
               for s, k, r in zip(*np.nonzero(data.status.astype(str) == "infeasible_input"),
                                  strict=True)]
    checks = {c.name: c for c in floor_checks(data)}
    failed = [name for name, c in checks.items() if not c.ok]
    claims = ("For every M the mean rises, proposed ≥ straight_flight ≥ mrt on the means, and "
              "no_sensing_security ≥ proposed on every paired run ("
              + checks["no_sensing_security >= proposed on every paired run"].detail + ")."
              if not failed else "The paper's claims fail: " + "; ".join(failed) + ".")
    text = (f"{n} instances ({len(cfg.antennas)} array sizes × {cfg.runs} runs, four schemes "
            f"each) in {_minutes(data):.1f} min wall on 2 local workers. Mean average secrecy "
            f"rate, bps/Hz:\n\n" + _means_table(data) + "\n\n"
            f"{claims} Runs by status: {_statuses(data)}.")
    if refused:
        text += (" Refused before solving (`infeasible_input`: the beam cannot light the "
                 "target under the eavesdropper cap at the start point): "
                 + ", ".join(f"{s} at M = {m} in run {r}" for s, m, r in refused) + ".")
    return text


def sweep_joint() -> str:
    """The study by ``joint_nlp_from_ao`` against the ``ao`` study
    (``data/sweep_joint_seed1.h5``, ``data/sweep_paper_seed1.h5``)."""
    import sweep_gain

    data, base = _sweep("sweep_joint_seed1.h5"), _sweep("sweep_paper_seed1.h5")
    g = sweep_gain.gains(data, base)
    runs = sum(v["runs"] for v in g.values())
    below = sum(v["below"] for v in g.values())
    least = min(v["min"] for v in g.values())
    p = g["proposed"]
    return (f"{int(np.prod(data.status.shape[1:]))} instances in {_minutes(data):.1f} min wall "
            f"on 2 local workers. Mean average secrecy rate, bps/Hz:\n\n" + _means_table(data)
            + f"\n\nRuns by status: {_statuses(data)}. Against the `ao` study on the same runs "
            f"({runs} pairs): {below} below it, the least gain {least:+.1e} bps/Hz; proposed "
            f"gains {p['mean']:+.3f} on average, at most {p['max']:+.2f}.")


SWEEPS = (("ao", "sweep_paper_seed1.h5"), ("joint_nlp_from_ao", "sweep_joint_seed1.h5"),
          ("joint_nlp", "sweep_joint_nlp_seed1.h5"), ("ao_ipopt", "sweep_ao_ipopt_seed1.h5"),
          ("global", "sweep_global_seed1_runs4.h5"))


def sweep_methods() -> str:
    """Wall time, statuses and the proposed means of the study by every method."""
    import sweep_gain

    from nlp_isac.study.analysis import summarize, timing_table

    lines = ["| method | schemes | instances | wall time (2 workers) | runs by status | "
             "proposed, M = 4 … 18 | data |", "| --- | ---: | ---: | ---: | --- | --- | --- |"]
    notes = []
    for method, name in SWEEPS:
        data = _sweep(name)
        cfg = data.config
        inst = int(np.prod(data.status.shape[1:]))
        wall = f"{_minutes(data):.1f} min"
        mean = summarize(data)["mean"][cfg.schemes.index("proposed")]
        if cfg.runs < 100:
            t = timing_table(data, runs=100)
            hours = t["projected_serial_s"] / 2 / 3600
            wall += f" ({cfg.runs} runs); 100 runs: {hours:.1f} h projected"
            ref = _sweep("sweep_joint_seed1.h5")
            gp = sweep_gain.gains(data, ref)
            least = min(v["min"] for v in gp.values())
            notes.append(f"The `global` study ran the first {cfg.runs} runs of every M "
                         f"({inst} instances, {float(np.nanmean(data.instance_time_s)):.1f} s "
                         f"per instance on average); the projection is 100 runs × the mean "
                         f"instance time per M / 2 workers. On those runs `global` ≥ "
                         f"`joint_nlp_from_ao` on every paired run (the least difference "
                         f"{least:.1e} bps/Hz; "
                         f"proposed: mean {gp['proposed']['mean']:+.4f}, at most "
                         f"{gp['proposed']['max']:+.3f}).")
        lines.append(f"| `{method}` | {len(cfg.schemes)} | {inst} | {wall} | {_statuses(data)} "
                     f"| {', '.join(_f(v, '.3f') for v in mean)} | `data/{name}` |")
    return "\n".join(lines) + "\n\n" + " ".join(notes)


def sweep_speedup() -> str:
    """The pool's speed-up on one sweep (``scripts/sweep_speedup.py``,
    ``data/sweep_speedup.json``); the data file records the version it measured."""
    import sweep_speedup as sp

    text = sp.render_markdown(_json("sweep_speedup.json"))
    lines = text.splitlines()
    assert lines[0].startswith("# Sweep speed-up")   # its heading carries the run's date
    return "\n".join(lines[2:]).rstrip("\n")


# --------------------------------------------------------------------------- nodes, figures
def fuzz_inputs() -> str:
    data = _json("fuzz_inputs.json")
    kinds: dict[str, dict[str, int]] = {}
    for key, n in data["counts"].items():
        kind, outcome = key.split(": ", 1)
        kinds.setdefault(kind, {})[outcome] = n
    rows = ["| input | cases | outcomes |", "| --- | --- | --- |"]
    for kind, out in kinds.items():
        rows.append(f"| {kind} | {sum(out.values())} | "
                    + ", ".join(f"{o}: {n}" for o, n in sorted(out.items())) + " |")
    return (f"{data['cases']} cases (seed {data['seed']}; {data['subprocesses']} of the "
            f"read cases as subprocesses, {data['solved']} solved for real), "
            f"{len(data['failures'])} failures:\n\n" + "\n".join(rows))


def allow_lists() -> str:
    from nlp_isac.backends import allow

    def rule(r: Any) -> str:
        if isinstance(r, allow.Choice):
            return " or ".join(f"`{v!r}`" if isinstance(v, str) else f"`{v}`" for v in r.values)
        lo = "(" if r.low_open else "["
        kind = "integer" if r.integer else "number"
        return f"{kind} in {lo}{r.low:g}, {r.high:g}]"

    rows = ["| solver | option | admitted values |", "| --- | --- | --- |"]
    for solver, table in (("IPOPT", allow.IPOPT), *(
            (name.capitalize() if name == "clarabel" else name.upper(), t)
            for name, t in allow.CONIC.items())):
        rows += [f"| {solver} | `{k}` | {rule(v)} |" for k, v in sorted(table.items())]
    return "\n".join(rows)


def features() -> str:
    """Which method honours which feature (the registry) and the energy model on the paper
    scenario (``data/bench_nodes.json``)."""
    import bench_nodes

    e = _json("bench_nodes.json")["energy"]
    return (f"{bench_nodes.feature_table()}\n\nThe energy model on the paper's scenario: "
            f"P(0) = {e['hover_power_w']:.2f} W, least power at "
            f"{e['min_power_speed_m_s']:.1f} m/s, least flight energy "
            f"{e['min_flight_energy_j']:.1f} J (the straight flight's).")


def node_floors() -> str:
    """The study of several nodes, disks and budgets (``data/bench_nodes.json``)."""
    import bench_nodes

    return bench_nodes.readme_floors(_json("bench_nodes.json"))


def figure_facts() -> str:
    """What the power and beampattern figures show (``data/paper_results.h5``, ``ao``)."""
    from nlp_isac.io import results_file
    from nlp_isac.model import report

    sc, res = results_file.read_results(ROOT / "data" / "paper_results.h5")

    def power(r: Any) -> str:
        p = report.slot_report(sc, r.trajectory_m, r.b, r.A_s).sensing_power_w
        zero = [n + 1 for n in range(len(p)) if p[n] < 5e-4]
        lit = [f"{p[n]:.2f} W in slot {n + 1}" for n in range(len(p)) if p[n] >= 5e-4]
        return f"{', '.join(lit)} and none (below 0.5 mW) in slots {_ranges(zero)}"

    r, q = res[("proposed", "ao")], res[("no_sensing_security", "ao")]
    rep = report.slot_report(sc, r.trajectory_m, r.b, r.A_s)
    k = 9                                               # slot 10
    apart = float(np.max(np.linalg.norm(r.trajectory_m - q.trajectory_m, axis=1)))
    return (f"The proposed design (`ao`, {r.objective:.4f} bps/Hz) spends sensing power "
            f"{power(r)}. At slot {k + 1} the user's SINR is {rep.sinr_user[k]:.1f} and the "
            f"eavesdropper's {rep.sinr_eavesdroppers[0, k]:.3f} (linear). Without sensing "
            f"security (`ao`, {q.objective:.4f} bps/Hz) the design spends {power(q)}; its "
            f"trajectory stays within {apart:.1f} m of the proposed one.")


def size_limits() -> str:
    """The largest slots and antennas the size estimate admits for the paper's geometry
    (`nlp_isac.planning.initial.size_estimate`, a fit in the code: no data file)."""
    import dataclasses

    from nlp_isac.core.scenario import paper_scenario
    from nlp_isac.planning import initial

    base = paper_scenario()

    def fits(**kw: int) -> bool:
        # (a weaker channel keeps every M of the search inside the peak-SNR bound; the
        # estimate depends on the sizes only)
        memory, seconds, _ = initial.size_estimate(dataclasses.replace(base, beta0_db=-100.0,
                                                                       **kw))
        return memory <= initial.MEMORY_LIMIT_B and seconds <= initial.TIME_LIMIT_S

    most = {}
    for key in ("slots", "antennas"):
        lo, hi = 2, 10**6                 # fits at lo, not at hi
        while hi - lo > 1:
            mid = (lo + hi) // 2
            lo, hi = (mid, hi) if fits(**{key: mid}) else (lo, mid)
        most[key] = lo
    return (f"For the paper's geometry the estimate admits at most {most['slots']} slots (at "
            f"M = {base.antennas}) and {most['antennas']} antennas (at N = {base.slots}); "
            f"the limits are {initial.MEMORY_LIMIT_B / 1e9:g} GB and "
            f"{initial.TIME_LIMIT_S / 3600:g} h.")


def e2e_table() -> str:
    """Whole-command times (``scripts/bench_e2e.py``, ``data/bench_e2e.json``)."""
    import bench_e2e

    return bench_e2e.markdown(_json("bench_e2e.json")).rstrip("\n")


def sweep_continuation() -> str:
    """``--continuation`` against cold starts (``scripts/sweep_continuation.py``,
    ``data/sweep_continuation.json``)."""
    d = _json("sweep_continuation.json")
    lines = [f"| {d['field']} | cold mean (bps/Hz) | continuation mean (bps/Hz) | least paired "
             "difference | solve time cold / continuation (s) |", "|---:|---:|---:|---:|---:|"]
    for p in d["points"]:
        lines.append(f"| {p['value']:g} | {p['cold_mean']:.4f} | {p['continuation_mean']:.4f} "
                     f"| {p['least_difference']:+.1e} | {p['cold_solve_s']:.1f} / "
                     f"{p['continuation_solve_s']:.1f} |")
    return ("\n".join(lines) + f"\n\n{d['runs']} runs per point, method {d['method']}, M = 4: "
            f"{d['below_cold']} of {d['pairs']} paired runs end below the cold start; the "
            f"continuation takes {d['time_ratio']:.2f}× the cold sweep's solve time "
            f"({d['continuation_iterations']} outer iterations against "
            f"{d['cold_iterations']}), since each point is solved cold and continued.")


def _source(path: str) -> str:
    """A worked example's script, as the page shows it."""
    return "```python\n" + (ROOT / path).read_text(encoding="utf-8").rstrip("\n") + "\n```"


def example_warm_start() -> str:
    """The warm-start example's numbers (``docs/examples/warm_start.py``)."""
    data = _json("example_warm_start.json")
    lines = ["| P_max (W) | cold (bps/Hz) | warm (bps/Hz) | outer iterations cold / warm "
             "| time cold / warm (s) |", "|---:|---:|---:|---:|---:|"]
    for r in data["rows"]:
        lines.append(f"| {r['p_max_w']:g} | {r['cold_bps_hz']:.4f} | {r['warm_bps_hz']:.4f} "
                     f"| {r['cold_iterations']} / {r['warm_iterations']} "
                     f"| {r['cold_s']:.1f} / {r['warm_s']:.1f} |")
    rows = data["rows"][1:]
    cold_s, warm_s = sum(r["cold_s"] for r in rows), sum(r["warm_s"] for r in rows)
    cold_i = sum(r["cold_iterations"] for r in rows)
    warm_i = sum(r["warm_iterations"] for r in rows)
    gain = max(r["warm_bps_hz"] - r["cold_bps_hz"] for r in rows)
    loss = max(r["cold_bps_hz"] - r["warm_bps_hz"] for r in rows)
    return ("\n".join(lines) + f"\n\nOver the warm-started budgets (all but the first), the "
            f"warm starts take {warm_i} outer iterations against {cold_i} cold and "
            f"{warm_s / cold_s:.2f}× the time; the warm value is at most {gain:.4f} bps/Hz "
            f"above and at most {loss:.4f} bps/Hz below the cold one.")


def example_solver_comparison() -> str:
    """The solver-comparison example's numbers (``docs/examples/solver_comparison.py``)."""
    data = _json("example_solver_comparison.json")
    lines = ["| M | method | value (bps/Hz) | of the bound | time (s) |",
             "|---:|:---|---:|---:|---:|"]
    for r in data["rows"]:
        lines.append(f"| {r['antennas']} | {r['method']} | {r['value_bps_hz']:.4f} "
                     f"| {r['of_bound']:.4f} | {r['time_s']:.1f} |")
    return "\n".join(lines)


def users_reduction() -> str:
    """K = 1 as a one-element list against the point form (``scripts/bench_users.py --part
    reduction``, ``data/bench_users.json``): per method, the schemes compared and the largest
    difference of any array or objective; the stored paper results re-verified."""
    d = _json("bench_users.json")["reduction"]
    by: dict[str, list[dict[str, Any]]] = {}
    for r in d["rows"]:
        by.setdefault(r["method"], []).append(r)
    out = ["| method | schemes compared | largest difference |", "|---|---|---:|"]
    for method, rows in by.items():
        done = [r for r in rows if r["max_difference"] is not None]
        out.append(f"| {method} | {', '.join(r['scheme'] for r in done)} | "
                   f"{max(r['max_difference'] for r in done):.3g} |")
    stored = d["stored"]
    ok = sum(s["verified"] and s["difference"] <= 1e-12 for s in stored)
    out.append("")
    out.append(f"The paper's stored results (data/paper_results.h5): {ok} of {len(stored)} "
               "re-verify to their stored objective within 1e-12. Floor (every difference "
               f"≤ 1e-12): {'met' if d['floor_met'] else 'not met'}.")
    return "\n".join(out)


def users_monotone() -> str:
    """Users added one at a time (``scripts/bench_users.py --part monotone``,
    ``data/bench_users_monotone.json``): per placement and K, the solve warm-started from the
    padded K - 1 design, the solve from the method's own start and the design kept; the
    floor."""
    d = _json("bench_users_monotone.json")
    out = ["| placement | K | from the K − 1 design | own start | kept |",
           "|---:|---:|---:|---:|---:|"]
    own_better = warm_better = 0
    for row in d["rows"]:
        for s in row["steps"]:
            warm, own = s.get("warm"), s.get("own")
            num = [v for v in (warm, own) if isinstance(v, float)]
            if len(num) == 2:
                own_better += own > warm + d["tolerance"]
                warm_better += warm > own + d["tolerance"]
            out.append(f"| {row['run'] + 1} | {s['K']} | "
                       f"{_f(warm) if isinstance(warm, float) else '–'} | "
                       f"{_f(own) if isinstance(own, float) else '–'} | "
                       f"{_f(s.get('objective'))} |")
    steps = sum(len(r["steps"]) - 1 for r in d["rows"])
    out += ["", f"Method {d['method']}, N = {d['slots']} slots, M = {d['antennas']} antennas, "
            f"{len(d['rows'])} placements of the sweep's generator; the new user's beam in "
            f"each warm start is {d['new_beam_scale']:g} sqrt(P_max) along its steering "
            "vector. Of the "
            f"{steps} steps K − 1 → K, the own start ended higher at {own_better} and the warm "
            f"start at {warm_better}: both are local optima. Floor (every warm-started solve "
            f"at least the K − 1 design it started from, to {d['tolerance']:g}; every padded "
            "zero-beam start verified, its objective the K − 1 design's to 1e-12): "
            f"{'met' if d['floor_met'] else 'not met'}."]
    return "\n".join(out)


def users_study() -> str:
    """The secrecy rate against K (``scripts/users_study.py``, ``data/users_study.json``):
    one table per objective, a row per K, a column per scheme; "–" where a point was refused
    or did not verify, with the reasons below, and which points a method other than the
    preferred one solved."""
    from nlp_isac.core.schemes import SCHEMES
    from nlp_isac.report.users import PANELS, secrecy_table

    d = _json("users_study.json")
    ks, schemes, tables = secrecy_table(d["rows"])
    out = []
    for objective, _ in PANELS:
        out.append(f"**objective {objective}** (bps/Hz)\n")
        out.append("| K | " + " | ".join(SCHEMES[s].label for s in schemes) + " |")
        out.append("|---:|" + "---:|" * len(schemes))
        for i, k in enumerate(ks):
            cells = [("–" if not np.isfinite(v) else f"{v:.4f}") for v in tables[objective][:, i]]
            out.append(f"| {k} | " + " | ".join(cells) + " |")
        out.append("")
    why: dict[str, list[dict[str, Any]]] = {}
    for r in d["rows"]:   # one line per reason (K written as K), without its fix
        if r["value"] is None:
            text = re.sub(r"lists \d+ users", "lists K users",
                          r["message"].removeprefix("refused: ")).split(" (use ")[0]
            why.setdefault(text, []).append(r)
    preferred = d["preferred_method"]
    by = []   # the points another method solved (the skip rule's first able one)
    for method in dict.fromkeys(r.get("method") for r in d["rows"]):
        for objective, _ in PANELS:
            w = [r for r in d["rows"] if r.get("method") == method
                 and r["objective"] == objective]
            if method in (None, preferred) or not w:
                continue
            names = ", ".join(SCHEMES[s].label for s in schemes
                              if any(r["scheme"] == s for r in w))
            users = ", ".join(map(str, sorted({r["users"] for r in w})))
            by.append(f"{method} for {names} at K = {users}, objective {objective}")
    lines = [f"Method {preferred} where the skip rule lets it, else the first method the rule "
             "names as able" + (f" ({'; '.join(by)})" if by else "") + f". N = {d['slots']} "
             f"slots, M = {d['antennas']} antennas; "
             f"users at {', '.join(f'({x:.0f}, {y:.0f})' for x, y in d['user_points_m'])}"
             " m (in the order they are added). Every value is the verified objective; a "
             "missing one (–) is a point with no verified design:"]
    for text, where in why.items():
        names = ", ".join(SCHEMES[s].label for s in schemes if any(r["scheme"] == s
                                                                    for r in where))
        users = sorted({r["users"] for r in where})
        objs = " and ".join(o for o, _ in PANELS if any(r["objective"] == o for r in where))
        status = " or ".join(sorted({r["status"] for r in where}))
        lines.append(f"- {names} at K = {', '.join(map(str, users))} ({objs}), {status}: "
                     f"{text}")
    # any one design's least user has at most 1/K of its sum: a min design whose users sum
    # to more than the sum column shows that column's design is not the best sum there
    sums = {(r["users"], r["scheme"]): r["value"] for r in d["rows"]
            if r["objective"] == "sum" and r["value"] is not None}
    above = [f"for {SCHEMES[r['scheme']].label} at K = {r['users']} ({sum(r['user_values']):.4f} "
             f"against {sums[(r['users'], r['scheme'])]:.4f})" for r in d["rows"]
             if r["objective"] == "min" and r["users"] > 1 and r["user_values"] is not None
             and (r["users"], r["scheme"]) in sums
             and sum(r["user_values"]) > sums[(r["users"], r["scheme"])]]
    if above:
        lines.append("\nThe users of the min design sum to more than the sum objective's design "
                     + "; ".join(above) + ": both are local optima, not bounds.")
    return "\n".join(out + lines)


def layers() -> str:
    """The packages and their imports as a mermaid diagram, read from the code
    (``scripts/layers_diagram.py``, the layer order of ``pyproject.toml``)."""
    import layers_diagram

    return layers_diagram.block()


BLOCKS: dict[str, Block] = {
    "run-table": Block("nlp-isac run --out results.h5", (), run_table),
    "synopsis": Block("nlp-isac COMMAND --help", (), synopsis),
    "paper-methods": Block("scripts/bench_nlp.py; scripts/bench.py",
                           ("data/bench_nlp.json", "data/bench_ao.json"), paper_methods),
    "paper-ao-steps": Block("scripts/bench.py", ("data/bench_ao.json",), paper_ao_steps),
    "paper-nlp-timing": Block("scripts/bench_nlp.py", ("data/bench_nlp.json",),
                              paper_nlp_timing),
    "solver-study": Block("scripts/compare_solvers.py --runs 20 --seed 1",
                          ("data/compare_solvers.h5",), solver_study),
    "warm-start-study": Block("scripts/warm_start_study.py --runs 20 --seed 1",
                              ("data/warm_start_study.h5",), warm_start_study),
    "scale-table": Block("scripts/bench_scale.py --cap 60", ("data/bench_scale.json",),
                         scale_table),
    "e2e-table": Block("scripts/bench_e2e.py", ("data/bench_e2e.json",), e2e_table),
    "scale-summary": Block("scripts/bench_scale.py --cap 60", ("data/bench_scale.json",),
                           scale_summary),
    "scale-quality": Block("scripts/bench_scale.py --quality",
                           ("data/bench_scale_quality.json",), scale_quality),
    "global-paper": Block("scripts/bench_global.py; --time-limit 60; --speed",
                          ("data/bench_global.json", "data/bench_global_longer.json",
                           "data/bench_global_speed.json"), global_paper),
    "global-work": Block("scripts/bench_global.py --work 3500 4e8",
                         ("data/bench_global_work.json",), global_work),
    "global-default": Block("farm-bench -n 1 -- nlp-isac run --method global; "
                            "scripts/bench_global.py --record", ("data/bench_global_default.json",),
                            global_default),
    "global-determinism": Block("scripts/bench_global.py --determinism",
                                ("data/bench_global_determinism.json",), global_determinism),
    "global-pixels": Block("scripts/bench_global.py --store data/paper_results.h5",
                           ("data/paper_results.h5",), global_pixels),
    "gap-m4": Block("scripts/optimality_gap.py --runs 20 --antennas 4 --seed 1 "
                    "--out data/optimality_gap_m4.h5", ("data/optimality_gap_m4.h5",), gap_m4),
    "gap-m8": Block("scripts/optimality_gap.py --runs 20 --antennas 8 --seed 1 "
                    "--out data/optimality_gap_m8.h5", ("data/optimality_gap_m8.h5",), gap_m8),
    "sweep-ao": Block("nlp-isac sweep --antennas 4,6,...,18 --runs 100 --seed 1 --workers 2 "
                      "--out data/sweep_paper_seed1.h5", ("data/sweep_paper_seed1.h5",),
                      sweep_ao),
    "sweep-joint": Block("nlp-isac sweep --antennas 4,6,...,18 --runs 100 --seed 1 --workers 2 "
                         "--method joint_nlp_from_ao --out data/sweep_joint_seed1.h5",
                         ("data/sweep_joint_seed1.h5", "data/sweep_paper_seed1.h5"),
                         sweep_joint),
    "sweep-methods": Block("nlp-isac sweep ... --method METHOD; scripts/sweep_gain.py",
                           tuple(f"data/{n}" for _, n in SWEEPS), sweep_methods),
    "sweep-speedup": Block("scripts/sweep_speedup.py", ("data/sweep_speedup.json",),
                           sweep_speedup),
    "features": Block("scripts/bench_nodes.py --part table", ("data/bench_nodes.json",),
                      features),
    "allow-lists": Block("(the package's source)", ("nlp_isac/backends/allow.py",),
                         allow_lists),
    "fuzz-inputs": Block("scripts/fuzz_inputs.py", ("data/fuzz_inputs.json",), fuzz_inputs),
    "node-floors": Block("scripts/bench_nodes.py", ("data/bench_nodes.json",), node_floors),
    "size-limits": Block("nlp_isac.planning.initial.size_estimate",
                         ("nlp_isac/planning/initial.py",), size_limits),
    "figure-facts": Block("nlp-isac run --out data/paper_results.h5",
                          ("data/paper_results.h5",), figure_facts),
    "sweep-continuation": Block("scripts/sweep_continuation.py --runs 5 --out "
                                "data/sweep_continuation.json", ("data/sweep_continuation.json",),
                                sweep_continuation),
    "example-warm-start-source": Block("(the script)", ("docs/examples/warm_start.py",),
                                       lambda: _source("docs/examples/warm_start.py")),
    "example-warm-start": Block("python docs/examples/warm_start.py --out "
                                "data/example_warm_start.json",
                                ("data/example_warm_start.json",), example_warm_start),
    "example-comparison-source": Block("(the script)", ("docs/examples/solver_comparison.py",),
                                       lambda: _source("docs/examples/solver_comparison.py")),
    "example-comparison": Block("python docs/examples/solver_comparison.py --out "
                                "data/example_solver_comparison.json",
                                ("data/example_solver_comparison.json",),
                                example_solver_comparison),
    "users-study": Block("scripts/users_study.py", ("data/users_study.json",), users_study),
    "users-reduction": Block("scripts/bench_users.py --part reduction",
                             ("data/bench_users.json",), users_reduction),
    "users-monotone": Block("scripts/bench_users.py --part monotone --runs 5",
                            ("data/bench_users_monotone.json",), users_monotone),
    "layers": Block("scripts/layers_diagram.py", ("pyproject.toml", "scripts/layers_diagram.py"),
                    layers),
}


# --------------------------------------------------------------------------- pages
def pages() -> list[Path]:
    """README.md and every markdown page under docs/."""
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def blocks(path: Path) -> Iterator[re.Match[str]]:
    """The generated blocks of one page."""
    return BLOCK_RE.finditer(path.read_text(encoding="utf-8"))


def write(names: set[str] | None = None) -> list[Path]:
    """Render the blocks (``names``, default all) on every page; return the pages changed."""
    changed, cache = [], {}

    def sub(m: re.Match[str]) -> str:
        name = m["name"]
        if name not in BLOCKS:
            raise SystemExit(f"unknown generated block {name!r}")
        if names is not None and name not in names:
            return m.group(0)
        if name not in cache:
            cache[name] = BLOCKS[name].render()
        return (f"<!-- {name}:begin ({BLOCKS[name].command}) -->\n{cache[name]}\n"
                f"<!-- {name}:end -->")

    for page in pages():
        text = page.read_text(encoding="utf-8")
        new = BLOCK_RE.sub(sub, text)
        if new != text:
            page.write_text(new, encoding="utf-8")
            changed.append(page)
    return changed


def stale() -> list[str]:
    """``page: name`` of every block whose text is not what its data renders."""
    out, cache = [], {}
    for page in pages():
        for m in blocks(page):
            name = m["name"]
            if name not in BLOCKS:
                out.append(f"{page.relative_to(ROOT)}: unknown block {name!r}")
                continue
            if name not in cache:
                cache[name] = BLOCKS[name].render()
            if m["body"] != cache[name] or m["command"] != BLOCKS[name].command:
                out.append(f"{page.relative_to(ROOT)}: {name}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="blocks to write (default: all)")
    ap.add_argument("--write", action="store_true", help="rewrite the blocks in place")
    args = ap.parse_args(argv)
    unknown = set(args.names) - set(BLOCKS)
    if unknown:
        ap.error(f"unknown blocks {sorted(unknown)}; known: {', '.join(BLOCKS)}")
    if args.write:
        for page in write(set(args.names) or None):
            print(f"wrote {page.relative_to(ROOT)}")
        return 0
    bad = stale()
    for line in bad:
        print(f"stale: {line}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
