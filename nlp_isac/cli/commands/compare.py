"""``nlp-isac compare``: several methods on the same scenario, side by side.

Runs each method (default ``ao, ao_ipopt, joint_nlp, joint_nlp_from_ao``) on every requested
scheme it applies to (``mrt`` only for the AO-type methods), prints one table - per scheme the
verified average secrecy rate, verified or not, solve time, iterations, IPOPT/AO status and
the gain over ``ao`` - and writes every result to one HDF5 file
(``/solutions/<scheme>/<method>/``, `nlp_isac.io.results_file.write_results`).

``joint_nlp_from_ao`` reuses the ``ao`` results of the same run (the AO is not run twice); its
no_sensing_security run also starts from its proposed design, so the relaxation never reports
less than the proposed scheme. By default everything runs in this process (``--workers 1``: the
methods share the compiled cvxpy problems and CasADi solvers, ~17 s on the paper scenario);
``--workers K`` runs the methods as tasks on K spawned worker processes (one BLAS thread each),
which pays off only when the solves are long compared with importing and building (measured on
the paper scenario with 2 cores: 22 s with ``--workers 2``).

Exit status: 0 when every result verified, 1 when one did not, 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from nlp_isac.cli.commands import common
from nlp_isac.cli.commands.run import format_table
from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.options import restrict
from nlp_isac.core.result import Result
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import (
    SCHEMES,
    default_schemes,
    solve_order,
    warm_start_for,
)
from nlp_isac.io import results_file
from nlp_isac.methods import api
from nlp_isac.study.executors import deferred_interrupts, local_process_pool

#: Default ``--methods``.
DEFAULT_METHODS = ("ao", "ao_ipopt", "joint_nlp", "joint_nlp_from_ao")

def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``nlp-isac compare``."""
    common.add_scenario(p)
    common.add_out(p, default=Path("compare.h5"),
                   help="output HDF5 file (default: compare.h5)")
    common.add_methods(p, ",".join(DEFAULT_METHODS))
    common.add_schemes(p, ",".join(default_schemes()), "comma-separated schemes; each method runs "
                       "those it applies to (default: %(default)s)")
    p.add_argument("--sdp-solver", choices=("clarabel", "scs"), default=None,
                   help="conic solver of the SDR beamforming step (default: clarabel)")
    common.add_options(p)
    common.add_warm_start(p)
    common.add_workers(p, default=1, help="worker processes, one method per task (default 1: "
                       "run in this process)")
    common.add_overwrite(p)
    common.add_json(p)
    common.add_verbosity(p)


# --------------------------------------------------------------------------- planning
def default_methods(sc: Scenario, methods: list[str], schemes: list[str]) -> list[str]:
    """The default methods that honour the scenario's features (`Scenario.features`) for
    every requested scheme they apply to, with a notice naming those left out; all of them
    when none does (`plan` then refuses the scenario, naming the methods that can solve
    it). Methods named with ``--methods`` are never dropped: one that cannot honour the
    scenario is refused."""
    table = api.methods()

    def lacking(m: str) -> set[str]:
        entry = table[m]
        return {f for s in schemes if s in SCHEMES and s in entry.schemes
                for f in sc.features - entry.features_for(SCHEMES[s])}

    able = [m for m in methods if m in table and not lacking(m)]
    left = [m for m in methods if m not in able]
    if able and left:
        why = "; ".join(f"{m} (no {', '.join(sorted(lacking(m)))})" for m in left
                        if m in table)
        common.log.warning("nlp-isac: notice: leaving out methods that cannot honour this "
                           "scenario: %s", why.replace("_", " "))
        return able
    return methods


def plan(sc: Scenario, methods: list[str], schemes: list[str],
         options: dict[str, Any] | None = None, *, explicit: bool = True
         ) -> dict[str, list[str]]:
    """The schemes each method runs: the requested ones it solves on ``sc``
    (`nlp_isac.methods.api.select`; ``explicit``: the schemes were named by the user), the
    others told on stderr (inputs checked first).

    ``options`` is shared by the methods: each gets the sections it reads
    (`nlp_isac.core.options.restrict`), and a section that no method reads is an error.

    Raises
    ------
    ScenarioError
        Unknown method or scheme, a method applying to none of the requested schemes, bad
        options, or thresholds that no design can meet.
    """
    table = api.methods()
    for m in methods:  # the names first: they need no method's code
        if m not in table:
            raise ScenarioError("--methods", f"unknown method {m!r}",
                                "choose from " + ", ".join(table))
    # the one rule: a pair a method cannot solve is skipped with a line; a scheme asked for
    # by name that no chosen method solves is an error
    out, skipped = api.select(sc, schemes, methods, explicit=explicit)
    out, refused = api.without_refused(sc, out, explicit=explicit)
    skipped += refused   # a default scheme no design meets: a line, the others solved
    read = {s for m in methods for s in table[m].options}
    for section in options or {}:
        if section not in read:
            raise ScenarioError(f"options.{section}", "is read by none of the methods "
                                + ", ".join(methods), "valid sections: " + ", ".join(sorted(read)))
    for m in out:
        api.check_inputs(sc, out[m], m, restrict(table[m].options, options))
    common.tell_skips(skipped)   # once every input is checked: no note before an error
    return out


def run_method(sc: Scenario, method: str, schemes: list[str], options: dict[str, Any],
               ao_results: dict[str, Result] | None = None,
               progress: Callable[[dict[str, Any]], None] | None = None,
               warm: dict[str, Result] | None = None) -> dict[str, Result]:
    """Solve ``schemes`` with ``method``; ``joint_nlp_from_ao`` reuses ``ao_results``; the
    others start from ``warm`` (by scheme, ``--warm-start``) where given.

    Other methods go through `nlp_isac.methods.api.solve_schemes` (no_sensing_security
    warm-started from proposed).
    """
    options = restrict(api.methods()[method].options, options)
    if method != "joint_nlp_from_ao" or not ao_results:
        return api.solve_schemes(sc, schemes, method, options=options, progress=progress,
                                 warm_starts=warm)
    out: dict[str, Result] = {}
    for name in solve_order(schemes):
        opts = options
        source = warm_start_for(SCHEMES[name], out)
        if source is not None:
            joint = dict(options.get("joint", {}))
            joint["extra_starts"] = [source]
            opts = {**options, "joint": joint}
        out[name] = api.solve(sc, name, method, options=opts, warm_start=ao_results.get(name),
                              progress=progress, check=False)
    return {name: out[name] for name in schemes}


def _task(sc_toml: str, method: str, schemes: list[str], options: dict[str, Any],
          ao_results: dict[str, Result] | None, warm: dict[str, Result] | None = None
          ) -> tuple[dict[str, Result], float]:
    t0 = time.perf_counter()
    sc = Scenario.from_toml_text(sc_toml)
    return (run_method(sc, method, schemes, options, ao_results, warm=warm),
            time.perf_counter() - t0)


def compare(sc: Scenario, planned: dict[str, list[str]], options: dict[str, Any], *,
            workers: int = 1, progress: Callable[[dict[str, Any]], None] | None = None,
            warm: dict[str, dict[str, Result]] | None = None
            ) -> tuple[dict[str, dict[str, Result]], dict[str, float]]:
    """Run every planned method; return ``{method: {scheme: Result}}`` and per-method walls.

    With ``workers > 1`` the methods run as tasks on a pool of spawned processes;
    ``joint_nlp_from_ao`` is submitted once the ``ao`` task (if planned) has finished.
    """
    results: dict[str, dict[str, Result]] = {}
    walls: dict[str, float] = {}
    from_ao = "joint_nlp_from_ao"
    dependent = from_ao in planned and "ao" in planned
    if workers <= 1:
        for m, schemes in planned.items():
            if m == from_ao and dependent and "ao" not in results:
                continue
            t0 = time.perf_counter()
            results[m] = run_method(sc, m, schemes, options, results.get("ao"), progress,
                                    warm=(warm or {}).get(m))
            walls[m] = time.perf_counter() - t0
            if m == "ao" and dependent and from_ao not in results:
                t0 = time.perf_counter()
                results[from_ao] = run_method(sc, from_ao, planned[from_ao], options,
                                              results["ao"], progress)
                walls[from_ao] = time.perf_counter() - t0
        return {m: results[m] for m in planned}, walls
    toml = sc.to_toml()
    # a Ctrl-C lands between two waits, not inside one (`deferred_interrupts`)
    with local_process_pool(workers) as pool, deferred_interrupts() as interrupts:
        first = ["ao"] if "ao" in planned else []
        first += [m for m in planned if m not in ("ao", from_ao) or (m == from_ao
                                                                      and not dependent)]
        futures = {pool.submit(_task, toml, m, planned[m], options, None,
                               (warm or {}).get(m)): m for m in first}
        while futures:
            done = interrupts.wait_first(futures)
            for fut in done:
                m = futures.pop(fut)
                results[m], walls[m] = fut.result()
                if m == "ao" and dependent:
                    futures[pool.submit(_task, toml, from_ao, planned[from_ao], options,
                                        results["ao"])] = from_ao
    return {m: results[m] for m in planned}, walls


def run(args: argparse.Namespace) -> int:
    sc = common.load_scenario(args.scenario)
    methods = list(dict.fromkeys(common.parse_list(args.methods, "--methods")))
    schemes = list(dict.fromkeys(common.parse_list(args.schemes, "--schemes")))
    if args.methods == ",".join(DEFAULT_METHODS):
        methods = default_methods(sc, methods, schemes)
    if args.workers < 1:
        raise ScenarioError("--workers", f"is {args.workers}", "use at least 1")
    options = common.method_options(args)
    planned = plan(sc, methods, schemes, options,  # bad input: exit 2 before any solve
                   explicit=args.schemes != ",".join(default_schemes()))
    common.check_out(args.out, inputs=[args.scenario] + ([] if args.append else
                                                         [args.warm_start]),
                     fmt=results_file.FORMAT, force=args.force, append=args.append,
                     scenario=sc)
    warm = {m: common.warm_starts(args.warm_start, sc, m) for m in planned} \
        if args.warm_start is not None else None
    workers = common.useful_workers(args.workers, len(planned)) if args.workers > 1 else 1
    t0 = time.perf_counter()
    with common.solver_output_to_stderr():  # solver logs never reach the table or JSON
        results, walls = compare(sc, planned, options, workers=workers,
                                 progress=common.progress_printer(args), warm=warm)
    wall = time.perf_counter() - t0
    methods = [m for m in methods if m in results]   # a method left with no scheme: skipped
    flat = [results[m][s] for s in schemes for m in methods if s in results[m]]
    results_file.write_results(args.out, sc, flat, mode="a" if args.append else "w",
                               keep_verified=not args.force)
    baseline = results.get("ao")
    if args.json:
        common.print_json({"command": "compare", "out": str(args.out), "wall_time_s": wall,
                           "workers": args.workers,
                           "method_wall_time_s": {m: walls[m] for m in methods},
                           "all_verified": all(r.verified for r in flat),
                           "results": common.results_json(flat, baseline, scenario=sc)})
        return 0 if all(r.verified for r in flat) else 1
    print(format_table({(r.scheme, r.method): r for r in flat}, baseline, scenario=sc))
    print("method wall times: " + ", ".join(f"{m} {walls[m]:.1f} s" for m in methods))
    print(f"wall time {wall:.1f} s ({workers} worker{'s' if workers > 1 else ''}); "
          f"wrote {args.out}")
    sys.stdout.flush()
    return 0 if all(r.verified for r in flat) else 1
