"""The sweep's data model: what a sweep computes (`SweepConfig`) and what it found
(`SweepData`, filled one `InstanceResult` at a time).

A sweep solves `SweepConfig.schemes` by each of `SweepConfig.methods` at every *point*
(the grid, or the zip, of the varied Scenario fields `SweepConfig.vary`, times the antenna
numbers ``antennas``) on every run ``r``; run ``r`` places the nodes at
`SweepConfig.positions` ``[r]`` (the same for every point, method and scheme, so the
results are paired). An *instance* is one (method q, point p, run r). `SweepData` holds per
(method, scheme, point, run) the verified rate, the status (`NOT_RUN`, `INFEASIBLE_INPUT`,
`NOT_APPLICABLE`, `ERROR` or a `nlp_isac.core.result.Status` value), the solve time,
iterations, message and the verified design (trajectory, beams, A_s); an instance is
finished when none of its entries is pending (`PENDING_STATUSES`: they run again).

Arrays are (Q, S, P, R): methods, schemes, points (C order over `SweepConfig.axes`), runs.
A sweep of one method and no varied field keeps the (S, K, R) views ``rate_bps_hz`` etc.
Two sweeps with equal configs compute the same numbers. `SweepConfig.validate` checks names
and ranges before anything runs; its messages name the config's fields, or the labels the
caller gives (the command line passes its flags). `SweepConfig.grown` is the rule for a
file that grows. The file format: `nlp_isac.study.sweep_file`.
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nlp_isac import __version__
from nlp_isac.core.errors import ResultsFileError, ScenarioError, echo
from nlp_isac.core.result import Result, Status
from nlp_isac.core.scenario import (
    MAX_NODES_PER_ROLE,
    PAPER_REGION_M,
    Region,
    Scenario,
    place_nodes,
    random_positions,
)
from nlp_isac.core.schemes import SCHEMES, default_schemes, scheme_spec
from nlp_isac.io import h5, provenance
from nlp_isac.methods import registry
from nlp_isac.planning.initial import check_size

__all__ = ["DESIGN_NAMES", "ERROR", "INFEASIBLE_INPUT", "NOT_APPLICABLE", "NOT_RUN",
           "PAPER_ANTENNAS", "InstanceResult", "SweepConfig", "SweepData", "vary_fields"]

#: Status of a sweep run that has not been solved yet.
NOT_RUN = "not_run"
#: Status of a sweep run whose thresholds no design can meet (rejected before solving).
INFEASIBLE_INPUT = "infeasible_input"
#: Status of a sweep run whose worker raised (retried on resume).
ERROR = "error"
#: Status of a (method, scheme) pair of a several-method sweep that the method does not solve.
NOT_APPLICABLE = "not_applicable"
#: Statuses that a resumed sweep runs again.
PENDING_STATUSES = frozenset({NOT_RUN, ERROR})
#: Most Monte Carlo runs of one sweep (its file holds S x K x runs entries).
MAX_RUNS = 100_000
#: Largest seed (stored as a 64-bit HDF5 attribute).
MAX_SEED = 2**63 - 1
#: Typical time of one sweep instance (four schemes, M = 4..18, one worker; docs/studies).
SECONDS_PER_INSTANCE = 5.0
#: The paper's antenna numbers M = 4, 6, ..., 18.
PAPER_ANTENNAS: tuple[int, ...] = tuple(range(4, 19, 2))
#: Every status a sweep run can have.
SWEEP_STATUSES = frozenset({NOT_RUN, INFEASIBLE_INPUT, NOT_APPLICABLE, ERROR}
                           | {str(s) for s in Status})
#: Statuses of entries that hold no solve (no rate, no design).
NO_SOLVE_STATUSES = frozenset({NOT_RUN, INFEASIBLE_INPUT, NOT_APPLICABLE, ERROR,
                               str(Status.FAILED)})
#: Most points (varied values times antenna numbers) of one sweep.
MAX_POINTS = 100_000
#: The design arrays a sweep keeps per entry, named as the `Result` attributes.
DESIGN_NAMES = ("trajectory_m", "b", "A_s")
#: The varied fields: ``((field, (value, ...)), ...)`` in axis order.
Vary = tuple[tuple[str, tuple[Any, ...]], ...]
#: One stored design: `DESIGN_NAMES` -> array.
Design = dict[str, np.ndarray]


def vary_fields() -> dict[str, type]:
    """The Scenario fields a sweep can vary, with their type (int or float): every numeric
    scalar field but ``antennas`` (the sweep's own axis, ``--antennas``)."""
    out: dict[str, type] = {}
    for f in dataclasses.fields(Scenario):
        kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
        head = kind.split("|")[0].strip()
        if f.name != "antennas" and head in ("int", "float"):
            out[f.name] = int if head == "int" else float
    return out


def _as_vary(vary: Any) -> Vary:
    """``vary`` as `Vary`, each value converted to its field's type (ScenarioError naming the
    field, or listing the valid fields)."""
    fields = vary_fields()
    out = []
    for item in vary or ():
        try:
            name, values = item
        except (TypeError, ValueError):
            raise ScenarioError("vary", f"must hold (field, values) pairs, got {echo(item)}"
                                ) from None
        name = str(name)
        if name not in fields:
            hint = ("it is the sweep's own axis: use --antennas" if name == "antennas"
                    else "vary one of " + ", ".join(fields))
            raise ScenarioError("vary", f"{echo(name)} is not a numeric Scenario field", hint)
        conv = []
        for v in values:
            if fields[name] is int:
                conv.append(_as_int(name, v))
            else:
                try:
                    conv.append(float(v))
                except (TypeError, ValueError):
                    raise ScenarioError(name, f"has {echo(v)}", "give numbers") from None
        out.append((name, tuple(conv)))
    return tuple(out)



def _all_schemes() -> tuple[str, ...]:
    return default_schemes()


@dataclass(frozen=True)
class SweepConfig:
    """What a sweep computes; two sweeps with equal configs produce the same file.

    Parameters
    ----------
    antennas : sequence of int
        Antenna numbers M (each >= 1, no repeats), e.g. `PAPER_ANTENNAS`; the last axis of
        the points.
    runs : int
        Monte Carlo runs R (node placements), >= 1.
    seed : int
        Seed (>= 0) of the node positions; run ``r`` uses its own stream, so the first runs of
        a longer sweep are those of a shorter one.
    schemes : sequence of str
        Scheme names of `nlp_isac.core.schemes.SCHEMES`.
    method : str, optional
        A registered method (`nlp_isac.methods.api.methods`); default ``"ao"``, or the first
        of ``methods``.
    base : Scenario
        Everything but the antennas, the varied fields and the node positions.
    options : mapping
        Nested solver options passed to every solve (JSON-serializable).
    region_m : ((float, float), (float, float))
        ``((x_min, x_max), (y_min, y_max))`` in metres; nodes are uniform in it.
    targets, eavesdroppers : int, optional
        Targets T and eavesdroppers J drawn per run; default those of ``base``. Per-node
        values of ``base`` (``gamma_t``, ``gamma_e``, ``eavesdropper_error_m``) must be one
        value or one per node.
    users : int, optional
        Users K drawn per run (default those of ``base``); with K >= 2 a run whose users the
        Scenario refuses (coincident, or on an eavesdropper) is drawn again
        (`nlp_isac.core.scenario.valid_run_positions`), and every entry also keeps each
        user's average secrecy rate.
    vary : sequence of (str, sequence of float)
        Scenario fields (`vary_fields`) and their values, e.g. ``(("p_max_w", (0.5, 1.0)),)``:
        one axis each (the grid), or one ``point`` axis when ``zipped``.
    zipped : bool
        Zip the varied fields (equal lengths) instead of taking their grid.
    methods : sequence of str, optional
        Several methods, each solving every scheme it applies to (the others are stored
        as `NOT_APPLICABLE`); default ``(method,)``.
    continuation : str, optional
        A varied field (of a grid, a float) to continue along: each point also solves every
        scheme from the verified design of the point before it on that axis (same method,
        run and other fields; `predecessor`) and keeps the better of that and the cold
        solve (`nlp_isac.study.sweep.solve_instance`).
    """

    antennas: tuple[int, ...] = PAPER_ANTENNAS
    runs: int = 100
    seed: int = 0
    schemes: tuple[str, ...] = field(default_factory=_all_schemes)
    method: str | None = None
    base: Scenario = field(default_factory=Scenario)
    options: Mapping[str, Any] = field(default_factory=dict)
    region_m: Region = PAPER_REGION_M
    targets: int | None = None
    eavesdroppers: int | None = None
    vary: Vary = ()
    zipped: bool = False
    methods: tuple[str, ...] | None = None
    continuation: str | None = None
    users: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.base, Scenario):
            raise ScenarioError("base", f"must be a Scenario, got {type(self.base)}")
        object.__setattr__(self, "targets", _as_int(
            "targets", self.base.n_targets if self.targets is None else self.targets))
        object.__setattr__(self, "eavesdroppers", _as_int(
            "eavesdroppers",
            self.base.n_eavesdroppers if self.eavesdroppers is None else self.eavesdroppers))
        object.__setattr__(self, "users", _as_int(
            "users", self.base.n_users if self.users is None else self.users))
        object.__setattr__(self, "antennas", tuple(_int_list("antennas", self.antennas)))
        object.__setattr__(self, "schemes", tuple(self.schemes))
        object.__setattr__(self, "runs", _as_int("runs", self.runs))
        object.__setattr__(self, "seed", _as_int("seed", self.seed))
        methods = (("ao" if self.method is None else str(self.method)),) \
            if self.methods is None else tuple(str(m) for m in self.methods)
        if self.method is not None and methods and str(self.method) not in methods:
            raise ScenarioError("method", f"{echo(self.method)} is not one of methods "
                                f"{list(methods)}", "give one of them, or no method")
        object.__setattr__(self, "methods", methods)
        object.__setattr__(self, "method", methods[0] if methods else str(self.method))
        object.__setattr__(self, "options", _canonical_options(self.options))
        object.__setattr__(self, "region_m", _as_region(self.region_m))
        object.__setattr__(self, "vary", _as_vary(self.vary))
        object.__setattr__(self, "zipped", bool(self.zipped) and bool(self.vary))
        object.__setattr__(self, "continuation", None if not self.continuation
                           else str(self.continuation))

    def validate(self, labels: Mapping[str, str] | None = None) -> None:
        """Check names, ranges and every point's scenario (no solver runs).

        Parameters
        ----------
        labels : mapping, optional
            How the messages name each field (``antennas``, ``runs``, ``seed``, ``targets``,
            ``eavesdroppers``, ``users``, ``schemes``, ``method``, ``vary``); default the
            field's name.
            The command line passes its flags (``--runs``, ...).

        Raises
        ------
        ScenarioError
            Naming the field and the fix; a varied value the Scenario refuses names that
            Scenario field.
        """
        name = dict(labels or {})
        for key in ("antennas", "runs", "seed", "targets", "eavesdroppers", "users",
                    "schemes", "method", "vary", "continuation"):
            name.setdefault(key, key)
        self._check_ranges(name)
        self._check_nodes(name)
        self._check_vary(name)
        self._check_continuation(name)
        for p in range(self.n_points):
            check_size(self.point_scenario(p))
        self._check_schemes_and_method(name)

    def _check_ranges(self, name: Mapping[str, str]) -> None:
        """Antennas, runs and seed."""
        if not self.antennas:
            raise ScenarioError(name["antennas"], "is empty", "give e.g. 4,6,8")
        for m in self.antennas:
            if m < 1:
                raise ScenarioError(name["antennas"], f"contains {m}",
                                    "use at least 1 antenna")
        counts = collections.Counter(self.antennas)  # linear: a long list is no hang
        dup = sorted(m for m, c in counts.items() if c > 1)
        if dup:
            raise ScenarioError(name["antennas"], f"repeats {dup}", "give each M once")
        if self.runs < 1:
            raise ScenarioError(name["runs"], f"is {echo(self.runs)}", "use at least 1 run")
        if self.runs > MAX_RUNS:
            rows = len(self.antennas) * len(self.methods)
            hours = self.runs * rows * SECONDS_PER_INSTANCE / 3600.0
            raise ScenarioError(name["runs"], f"is {echo(self.runs)}: {rows} x "
                                f"{self.runs} instances would take about {hours:.3g} h on one "
                                f"worker (~{SECONDS_PER_INSTANCE:g} s each)",
                                f"use at most {MAX_RUNS} runs")
        if not 0 <= self.seed <= MAX_SEED:
            raise ScenarioError(name["seed"], f"is {echo(self.seed)}",
                                f"use an integer from 0 to 2**63 - 1 = {MAX_SEED}")

    def _check_vary(self, name: Mapping[str, str]) -> None:
        """Varied fields once each, values once each, zipped lists of equal length, a
        bounded number of points, and every value a valid Scenario (its own validation)."""
        fields = [f for f, _ in self.vary]
        dup_f = sorted({f for f in fields if fields.count(f) > 1})
        if dup_f:
            raise ScenarioError(name["vary"], f"repeats the field {dup_f[0]}",
                                "give each field once")
        for f, values in self.vary:
            if not values:
                raise ScenarioError(name["vary"], f"{f} has no values", "give e.g. "
                                    f"{f}=1,2 or {f}=0:10:6")
            if not self.zipped and len(set(values)) != len(values):
                raise ScenarioError(name["vary"], f"{f} repeats a value", "give each once")
            for v in values:  # the Scenario's own validation names the field
                self.base.replace(**{f: v})
        if self.zipped:
            lengths = {f: len(v) for f, v in self.vary}
            if len(set(lengths.values())) > 1:
                raise ScenarioError(name["vary"], f"zipped lists differ in length {lengths}",
                                    "give every zipped field as many values")
            keys = self.point_keys()
            if len(set(keys)) != len(keys):
                raise ScenarioError(name["vary"], "repeats a zipped point",
                                    "give each point once")
        if self.n_points > MAX_POINTS:
            raise ScenarioError(name["vary"], f"gives {self.n_points} points",
                                f"use at most {MAX_POINTS}")

    def _check_continuation(self, name: Mapping[str, str]) -> None:
        """The continued field is a varied float field of a grid."""
        field_ = self.continuation
        if field_ is None:
            return
        fields = [f for f, _ in self.vary]
        if field_ not in fields:
            raise ScenarioError(name["continuation"], f"{echo(field_)} is not a varied field",
                                "give one of " + (", ".join(fields) or "the --vary fields"))
        if self.zipped:
            raise ScenarioError(name["continuation"], "needs a grid, not zipped fields",
                                "drop --zip")
        if vary_fields()[field_] is not float:
            raise ScenarioError(name["continuation"], f"{field_} changes the design's "
                                "shape", "continue along a float field")

    def _check_nodes(self, name: Mapping[str, str]) -> None:
        """Node counts per run, and the base's per-node values for them."""
        for key, count in (("targets", self.targets), ("eavesdroppers", self.eavesdroppers),
                           ("users", self.users)):
            if not 1 <= count <= MAX_NODES_PER_ROLE:
                raise ScenarioError(name[key], f"is {echo(count)}",
                                    f"use 1 to {MAX_NODES_PER_ROLE} nodes per run")
        for value, key, count in (("gamma_t", "targets", self.targets),
                                  ("gamma_e", "eavesdroppers", self.eavesdroppers),
                                  ("eavesdropper_error_m", "eavesdroppers",
                                   self.eavesdroppers)):
            given = getattr(self.base, value)
            n = len(given) if isinstance(given, tuple) else 1
            if n not in (1, count):
                raise ScenarioError(name[key], f"is {count}, but the base scenario gives {n} "
                                    f"values of {value}",
                                    f"give one {value} (used for every node) or {count}")

    def _check_schemes_and_method(self, name: Mapping[str, str]) -> None:
        """Known schemes, once each; registered methods, once each, with valid options; with
        one method, it applies to every scheme; with several, each scheme has one that
        does; every (method, scheme) solved has the features every point needs."""
        # deferred: the whole method table registers every method (cvxpy, casadi), which
        # reading or writing a sweep file does not need
        from nlp_isac.methods import api

        if not self.schemes:
            raise ScenarioError(name["schemes"], "is empty",
                                "choose from " + ", ".join(SCHEMES))
        for scheme in self.schemes:
            scheme_spec(scheme)
        dup_s = sorted({s for s in self.schemes if self.schemes.count(s) > 1})
        if dup_s:
            raise ScenarioError(name["schemes"], f"repeats {dup_s}", "give each scheme once")
        table = api.methods()
        if not self.methods or len(set(self.methods)) != len(self.methods):
            raise ScenarioError(name["method"], f"is {list(self.methods)}",
                                "give one or more methods, each once")
        for method in self.methods:
            if method not in table:
                raise ScenarioError(name["method"], f"unknown method {echo(method)}",
                                    "choose from " + ", ".join(table))
            registry.validate_options(method, self.options)
        if len(self.methods) == 1 and not self.vary:  # one method: it must apply to all
            method = self.methods[0]
            for scheme in self.schemes:
                if scheme not in table[method].schemes:
                    raise ScenarioError(name["method"], f"method {method!r} does not apply "
                                        f"to {scheme!r}", "applies to "
                                        + ", ".join(table[method].schemes))
            sc = self.scenario(0, 0, self.positions(runs=1))
            for scheme in self.schemes:
                registry.check_features(sc, method, scheme)
            return
        ok, why = self.applicability()
        for s, scheme in enumerate(self.schemes):
            if not ok[:, s, :].any():
                raise ScenarioError(name["method"], f"no method of {list(self.methods)} "
                                    f"solves {scheme!r} at any point: " + why[(0, s, 0)],
                                    "drop the scheme, or add a method that solves it")

    def applicability(self) -> tuple[np.ndarray, dict[tuple[int, int, int], str]]:
        """Which method solves which scheme at which point: (Q, S, P) bool, and for each
        (q, s, p) it does not, why (the method does not take the scheme, or lacks a feature
        the point's scenario needs, e.g. error disks; `registry.check_features`)."""
        from nlp_isac.methods import api  # deferred, as in validate

        table = api.methods()
        Q, S, P = len(self.methods), len(self.schemes), self.n_points
        ok = np.ones((Q, S, P), dtype=bool)
        why: dict[tuple[int, int, int], str] = {}
        pos = self.positions(runs=1)
        scenarios = [self.scenario(p, 0, pos) for p in range(P)]
        for q, method in enumerate(self.methods):
            for s, scheme in enumerate(self.schemes):
                if method not in table:
                    continue  # `validate` names it
                for p, sc in enumerate(scenarios):   # the one rule of every subcommand
                    sk = api.skip(sc, scheme, method)
                    if sk is not None:
                        ok[q, s, p] = False
                        why[(q, s, p)] = sk.detail
        return ok, why

    @property
    def options_json(self) -> str:
        """The options as canonical JSON (sorted keys)."""
        return json.dumps(self.options, sort_keys=True)

    # ------------------------------------------------------------------ points
    @property
    def axes(self) -> tuple[tuple[str, tuple[Any, ...]], ...]:
        """The point axes in order: each varied field (one ``point`` axis 0..Z-1 when
        zipped), then ``antennas``."""
        lead: Vary = ((("point", tuple(range(len(self.vary[0][1])))),) if self.zipped
                      else self.vary)
        return tuple(lead) + (("antennas", self.antennas),)

    @property
    def grid_shape(self) -> tuple[int, ...]:
        """Length of each of `axes`."""
        return tuple(len(v) for _, v in self.axes)

    @property
    def n_points(self) -> int:
        """P: the points (C order over `axes`)."""
        return math.prod(self.grid_shape)

    @property
    def fields(self) -> tuple[str, ...]:
        """The varied fields, then ``antennas``: the fields a point sets."""
        return tuple(f for f, _ in self.vary) + ("antennas",)

    def point(self, p: int) -> dict[str, Any]:
        """The Scenario fields point ``p`` sets (each of `fields`)."""
        idx = [int(i) for i in np.unravel_index(p, self.grid_shape)]
        if self.zipped:
            out = {f: values[idx[0]] for f, values in self.vary}
        else:
            out = {f: values[i] for (f, values), i in zip(self.vary, idx[:-1], strict=True)}
        out["antennas"] = self.antennas[idx[-1]]
        return out

    def predecessor(self, p: int) -> int | None:
        """The point before ``p`` on the `continuation` axis (the other fields the same),
        None at its first value or without continuation."""
        if self.continuation is None:
            return None
        axis = [f for f, _ in self.vary].index(self.continuation)
        idx = list(np.unravel_index(p, self.grid_shape))
        if idx[axis] == 0:
            return None
        idx[axis] -= 1
        return int(np.ravel_multi_index(tuple(idx), self.grid_shape))

    def point_keys(self) -> list[tuple[Any, ...]]:
        """Each point's values of `fields`, in point order."""
        return [tuple(self.point(p).values()) for p in range(self.n_points)]

    def point_scenario(self, p: int) -> Scenario:
        """The base scenario with point ``p``'s fields set (nodes as in the base)."""
        return self.base.replace(**self.point(p))

    @property
    def shape(self) -> tuple[int, int, int]:
        """(S, P, R): schemes, points, runs (P = K antenna numbers without varied fields)."""
        return (len(self.schemes), self.n_points, self.runs)

    @property
    def full_shape(self) -> tuple[int, int, int, int]:
        """(Q, S, P, R): methods, schemes, points, runs."""
        return (len(self.methods),) + self.shape

    @property
    def roles(self) -> tuple[str, ...]:
        """Role of each node row (as `Scenario.roles`): user, targets, eavesdroppers."""
        return ("user",) * self.users + ("target",) * self.targets + \
            ("eavesdropper",) * self.eavesdroppers

    def positions(self, runs: int | None = None) -> np.ndarray:
        """Node positions of every run (or of the first ``runs``), (R, K + T + J, 2) metres,
        rows as `roles` (the paper's (R, 3, 2) for one user, target and eavesdropper); with
        K >= 2 users, each run's valid placement (`random_positions` with ``base``)."""
        return random_positions(self.seed, self.runs if runs is None else runs,
                                self.region_m, targets=self.targets,
                                eavesdroppers=self.eavesdroppers, users=self.users,
                                base=self.base)

    def scenario(self, p: int, r: int, positions: np.ndarray | None = None) -> Scenario:
        """The scenario of point ``p`` (the antenna index without varied fields), run ``r``."""
        pos = self.positions() if positions is None else positions
        return place_nodes(self.point_scenario(p), pos[r], targets=self.targets,
                           users=self.users)

    # ------------------------------------------------------------------ growth
    def meaning_diffs(self, asked: SweepConfig) -> list[str]:
        """What differs between this (stored) config and ``asked`` that would change the
        meaning of stored rows: seed, region, node counts (users, targets, eavesdroppers),
        options, the base scenario, the varied fields or the zip. Empty: ``asked`` can grow
        this sweep (`grown`)."""
        diffs = []
        for name in ("seed", "region_m", "users", "targets", "eavesdroppers", "zipped",
                     "continuation"):
            va, vb = getattr(self, name), getattr(asked, name)
            if va != vb:
                diffs.append(f"{name}: file has {_show(va)}, asked {_show(vb)}")
        fa, fb = [f for f, _ in self.vary], [f for f, _ in asked.vary]
        if fa != fb:
            diffs.append(f"varied fields: file has {_show(tuple(fa)) or 'none'}, asked "
                         f"{_show(tuple(fb)) or 'none'}")
        if self.options_json != asked.options_json:
            diffs.append(f"options: file has {self.options_json}, asked {asked.options_json}")
        if self.base != asked.base:
            diffs.append("base scenario: " + h5.scenario_diff(self.base, asked.base,
                                                              ("file has", "asked")))
        return diffs

    def grown(self, asked: SweepConfig) -> SweepConfig:
        """This config grown by ``asked`` (same `meaning_diffs`-free settings): the runs are
        the larger count; antennas, varied values (or zipped points), methods and schemes
        are this config's followed by those ``asked`` adds, in its order."""
        def union(a: tuple[Any, ...], b: tuple[Any, ...]) -> tuple[Any, ...]:
            return tuple(a) + tuple(v for v in b if v not in set(a))

        if self.zipped:
            have = list(zip(*(v for _, v in self.vary), strict=True))
            pts = union(tuple(have), tuple(zip(*(v for _, v in asked.vary), strict=True)))
            vary = tuple((f, tuple(pt[i] for pt in pts)) for i, (f, _) in enumerate(self.vary))
        else:
            vary = tuple((f, union(v, dict(asked.vary)[f])) for f, v in self.vary)
        return dataclasses.replace(
            self, runs=max(self.runs, asked.runs), antennas=union(self.antennas, asked.antennas),
            schemes=union(self.schemes, asked.schemes), method=None,
            methods=union(self.methods, asked.methods), vary=vary)


@dataclass(frozen=True)
class InstanceResult:
    """What a worker returns for one instance; arrays are per scheme, in task order.

    Attributes
    ----------
    k, r : int
        Point index (the antenna index without varied fields) and run index.
    rate_bps_hz : (S,) float
        Verified average secrecy rate, NaN when not verified or infeasible.
    status : tuple of str
    solve_time_s : (S,) float
    iterations : (S,) int
    message : tuple of str
    wall_time_s : float
        Wall time of the whole instance on the worker, seconds.
    q : int
        Method index.
    schemes : tuple of str, optional
        The schemes solved (default all of the config's, in its order).
    designs : tuple of (Design or None), optional
        Each scheme's verified design (`DESIGN_NAMES` -> array), None where none verified.
    user_rates : (S, K) float, optional
        Each user's verified average secrecy rate (NaN where not verified); default: the
        rate itself for one user, NaN for several.
    """

    k: int
    r: int
    rate_bps_hz: np.ndarray
    status: tuple[str, ...]
    solve_time_s: np.ndarray
    iterations: np.ndarray
    message: tuple[str, ...]
    wall_time_s: float
    q: int = 0
    schemes: tuple[str, ...] | None = None
    designs: tuple[Design | None, ...] | None = None
    user_rates: np.ndarray | None = None


@dataclass
class SweepData:
    """A sweep in memory: its config, positions, per-entry outcomes and designs.

    Attributes
    ----------
    config : SweepConfig
    positions_m : (R, K + T + J, 2) float
    rates, solve_times : (Q, S, P, R) float
    statuses, messages : (Q, S, P, R) object (str)
    iteration_counts : (Q, S, P, R) int64
    instance_times : (Q, P, R) float
        Wall time of each instance (all its schemes), NaN: not run.
    designs : dict
        ``(q, s, p, r) -> Design`` of the verified entries that keep one.
    created_utc, modified_utc, nlp_isac_version : str
    created_provenance, last_provenance : dict or None
        The provenance records (`nlp_isac.io.provenance`) of the file's first and last write
        (None: unknown, a file written before they were kept); `write_sweep` keeps the
        first and sets the last.
    user_rates : (Q, S, P, R, K) float
        Each user's verified average secrecy rate (NaN where the rate is); for one user the
        rate itself (default None: filled so).

    A sweep of one method and no varied field also has the (S, K, R) views
    ``rate_bps_hz``, ``status``, ``solve_time_s``, ``iterations``, ``message`` and the
    (K, R) ``instance_time_s``.
    """

    config: SweepConfig
    positions_m: np.ndarray
    rates: np.ndarray
    statuses: np.ndarray
    solve_times: np.ndarray
    iteration_counts: np.ndarray
    messages: np.ndarray
    instance_times: np.ndarray
    designs: dict[tuple[int, int, int, int], Design] = field(default_factory=dict)
    created_utc: str = ""
    modified_utc: str = ""
    nlp_isac_version: str = ""
    created_provenance: dict[str, Any] | None = None
    last_provenance: dict[str, Any] | None = None
    user_rates: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.user_rates is None:
            K = self.config.users
            self.user_rates = (self.rates[..., None].copy() if K == 1
                               else np.full(self.rates.shape + (K,), np.nan))

    @classmethod
    def empty(cls, config: SweepConfig) -> SweepData:
        """A sweep with nothing run yet (pairs a method does not solve: `NOT_APPLICABLE`)."""
        shape = config.full_shape
        now = h5.utc_now()
        status = np.full(shape, NOT_RUN, dtype=object)
        message = np.full(shape, "", dtype=object)
        if len(config.methods) > 1 or config.vary:  # one method over M: it applies (validate)
            ok, why = config.applicability()
            status[~ok] = NOT_APPLICABLE
            for (q, s, p), text in why.items():
                message[q, s, p, :] = text
        return cls(config, config.positions(), np.full(shape, np.nan), status,
                   np.full(shape, np.nan), np.full(shape, -1, dtype=np.int64), message,
                   np.full((shape[0],) + shape[2:], np.nan), {}, now, now, __version__,
                   created_provenance=provenance.provenance())

    # ------------------------------------------------------------ the (S, K, R) views
    def _one(self, values: np.ndarray) -> np.ndarray:
        cfg = self.config
        if len(cfg.methods) != 1 or cfg.vary:
            raise ResultsFileError(
                f"this reads a sweep of one method over M alone; this one has methods "
                f"{list(cfg.methods)} and varied fields {list(cfg.fields[:-1])}: read its "
                "(Q, S, P, R) arrays (rates, statuses, ...) or for_method(name), or open the "
                "file with xarray")
        return values[0]

    @property
    def rate_bps_hz(self) -> np.ndarray:
        """(S, K, R) verified rates of the one method (no varied field)."""
        return self._one(self.rates)

    @property
    def status(self) -> np.ndarray:
        """(S, K, R) statuses of the one method (no varied field)."""
        return self._one(self.statuses)

    @property
    def solve_time_s(self) -> np.ndarray:
        """(S, K, R) solve times of the one method (no varied field)."""
        return self._one(self.solve_times)

    @property
    def iterations(self) -> np.ndarray:
        """(S, K, R) iterations of the one method (no varied field)."""
        return self._one(self.iteration_counts)

    @property
    def message(self) -> np.ndarray:
        """(S, K, R) messages of the one method (no varied field)."""
        return self._one(self.messages)

    @property
    def instance_time_s(self) -> np.ndarray:
        """(K, R) instance wall times of the one method (no varied field)."""
        return self._one(self.instance_times)

    @property
    def antennas(self) -> np.ndarray:
        """(K,) antenna numbers."""
        return np.asarray(self.config.antennas)

    @property
    def schemes(self) -> tuple[str, ...]:
        return self.config.schemes

    def for_method(self, method: str) -> SweepData:
        """The sweep of one of its methods (arrays are views; designs re-keyed)."""
        q = self.config.methods.index(method)
        cfg = dataclasses.replace(self.config, method=None, methods=(method,))
        sl = slice(q, q + 1)
        return dataclasses.replace(
            self, config=cfg, rates=self.rates[sl], statuses=self.statuses[sl],
            solve_times=self.solve_times[sl], iteration_counts=self.iteration_counts[sl],
            messages=self.messages[sl], instance_times=self.instance_times[sl],
            user_rates=self.user_rates[sl],
            designs={(0,) + k[1:]: v for k, v in self.designs.items() if k[0] == q})

    def grown(self, asked: SweepConfig) -> SweepData:
        """This sweep grown to `SweepConfig.grown` ``(asked)``: every stored entry (value,
        status, design) copied exactly to its place in the larger arrays, the new entries
        not run. The caller checks `SweepConfig.meaning_diffs` first."""
        cfg = self.config.grown(asked)
        if cfg == self.config:
            return self
        new = SweepData.empty(cfg)
        new.created_utc, new.created_provenance = self.created_utc, self.created_provenance
        new.nlp_isac_version = self.nlp_isac_version
        old = self.config
        qi = [cfg.methods.index(m) for m in old.methods]
        si = [cfg.schemes.index(s) for s in old.schemes]
        where = {key: i for i, key in enumerate(cfg.point_keys())}
        pi = [where[key] for key in old.point_keys()]
        R = old.runs
        ix = np.ix_(qi, si, pi, range(R))
        for name in ("rates", "statuses", "solve_times", "iteration_counts", "messages",
                     "user_rates"):
            getattr(new, name)[ix] = getattr(self, name)
        new.instance_times[np.ix_(qi, pi, range(R))] = self.instance_times
        for (q, s, p, r), d in self.designs.items():
            new.designs[(qi[q], si[s], pi[p], r)] = d
        return new

    # ------------------------------------------------------------ progress
    def finished(self) -> np.ndarray:
        """(Q, P, R) bool: instances that need no more work."""
        return ~np.any(np.isin(self.statuses, list(PENDING_STATUSES)), axis=1)

    def pending(self) -> list[tuple[int, int, int]]:
        """(q, p, r) of the instances still to run, run-major (every point and method of
        run 0 first), then point-major."""
        fin = self.finished()
        Q, P, R = fin.shape
        return [(q, p, r) for r in range(R) for p in range(P) for q in range(Q)
                if not fin[q, p, r]]

    def pending_schemes(self, q: int, p: int, r: int) -> tuple[str, ...]:
        """The schemes of instance (q, p, r) still to solve."""
        todo = np.isin(self.statuses[q, :, p, r], list(PENDING_STATUSES))
        return tuple(s for s, t in zip(self.config.schemes, todo, strict=True) if t)

    def record(self, res: InstanceResult) -> None:
        """Store one instance's outcome (its schemes only; the instance time adds up)."""
        q, k, r = res.q, res.k, res.r
        names = self.config.schemes if res.schemes is None else res.schemes
        for i, name in enumerate(names):
            s = self.config.schemes.index(name)
            self.rates[q, s, k, r] = res.rate_bps_hz[i]
            self.statuses[q, s, k, r] = str(res.status[i])
            self.solve_times[q, s, k, r] = res.solve_time_s[i]
            self.iteration_counts[q, s, k, r] = res.iterations[i]
            self.messages[q, s, k, r] = str(res.message[i])
            self.user_rates[q, s, k, r] = (
                res.user_rates[i] if res.user_rates is not None
                else res.rate_bps_hz[i] if self.config.users == 1 else np.nan)
            design = None if res.designs is None else res.designs[i]
            self.designs.pop((q, s, k, r), None)
            if design is not None:
                self.designs[(q, s, k, r)] = {n: np.asarray(design[n]) for n in DESIGN_NAMES}
        before = self.instance_times[q, k, r]
        self.instance_times[q, k, r] = res.wall_time_s + (before if np.isfinite(before)
                                                          else 0.0)

    def record_error(self, k: int, r: int, message: str, q: int = 0) -> None:
        """Mark the pending entries of instance (q, k, r) as failed in the worker (retried on
        resume)."""
        todo = np.isin(self.statuses[q, :, k, r], list(PENDING_STATUSES))
        self.rates[q, todo, k, r] = np.nan
        self.user_rates[q, todo, k, r] = np.nan
        self.statuses[q, todo, k, r] = ERROR
        self.solve_times[q, todo, k, r] = np.nan
        self.iteration_counts[q, todo, k, r] = -1
        self.messages[q, todo, k, r] = message

    def result(self, q: int, s: int, p: int, r: int) -> Result | None:
        """The stored verified design of entry (q, s, p, r) as a `Result` (for a warm start, a
        plot or `nlp_isac.model.verify.verify`), None when it keeps none."""
        d = self.designs.get((q, s, p, r))
        if d is None:
            return None
        return Result(self.config.schemes[s], self.config.methods[q],
                      Status(str(self.statuses[q, s, p, r])), d["trajectory_m"], d["b"],
                      d["A_s"], np.zeros(0),
                      {"solve_time_s": float(self.solve_times[q, s, p, r]),
                       "iterations": int(self.iteration_counts[q, s, p, r])},
                      verified=True, message=str(self.messages[q, s, p, r]),
                      objective=float(self.rates[q, s, p, r]))

    # ------------------------------------------------------------ digests
    def row_digest(self, k: int, r: int) -> str:
        """sha256 of instance row ``k`` = q * P + p (method q, point p), run ``r``: its inputs
        (the config, the point, the run and its positions) and its values (every scheme's
        rate, status, time, iterations, message and design, the instance's time), floats
        as exact hex; with several users, each user's rate too. Stored per row, checked on
        reading, so an edited value is refused."""
        cfg = self.config
        q, p = divmod(k, cfg.n_points)
        designs = []
        for s in range(len(cfg.schemes)):
            d = self.designs.get((q, s, p, r))
            designs.append(None if d is None else [_array_digest(d[n]) for n in DESIGN_NAMES])
        row = {"seed": cfg.seed, "method": cfg.methods[q], "options": cfg.options_json,
               "base": cfg.base.to_toml(), "region": _exact(np.asarray(cfg.region_m)),
               "schemes": list(cfg.schemes), "run": int(r),
               "point": {f: (int(v) if isinstance(v, int) else float(v).hex())
                         for f, v in cfg.point(p).items()},
               "positions": _exact(self.positions_m[r]),
               "rate": _exact(self.rates[q, :, p, r]),
               "status": [str(v) for v in self.statuses[q, :, p, r]],
               "solve_time": _exact(self.solve_times[q, :, p, r]),
               "iterations": [int(v) for v in self.iteration_counts[q, :, p, r]],
               "message": [str(v) for v in self.messages[q, :, p, r]],
               "instance_time": _exact(self.instance_times[q, p, r]), "designs": designs}
        if cfg.users > 1:  # one user: the rate is the user's (and the digest as before)
            row["user_rates"] = _exact(self.user_rates[q, :, p, r])
        text = json.dumps(row, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()

    def legacy_row_digest(self, k: int, r: int) -> str:
        """The `row_digest` of sweep files of format versions 1 to 3 (one method, antenna
        index ``k``), to check such a file."""
        cfg = self.config
        row = {"seed": cfg.seed, "method": cfg.method, "options": cfg.options_json,
               "base": cfg.base.to_toml(), "region": _exact(np.asarray(cfg.region_m)),
               "schemes": list(cfg.schemes), "antennas": int(cfg.antennas[k]), "run": int(r),
               "positions": _exact(self.positions_m[r]),
               "rate": _exact(self.rates[0, :, k, r]),
               "status": [str(v) for v in self.statuses[0, :, k, r]],
               "solve_time": _exact(self.solve_times[0, :, k, r]),
               "iterations": [int(v) for v in self.iteration_counts[0, :, k, r]],
               "message": [str(v) for v in self.messages[0, :, k, r]],
               "instance_time": _exact(self.instance_times[0, k:k + 1, r])}
        text = json.dumps(row, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()

    def row_digests(self) -> np.ndarray:
        """(Q * P, R) object array of `row_digest`."""
        Q, _, P, R = self.rates.shape
        return np.array([[self.row_digest(k, r) for r in range(R)] for k in range(Q * P)],
                        dtype=object).reshape(Q * P, R)

    def counts(self) -> dict[str, int]:
        """Number of (method, scheme, point, run) entries per status."""
        values, n = np.unique(self.statuses.astype(str), return_counts=True)
        return {str(v): int(c) for v, c in zip(values, n, strict=True)}


def _exact(values: Any) -> list[str]:
    return [float(v).hex() for v in np.asarray(values, dtype=float).ravel()]


def _array_digest(a: np.ndarray) -> str:
    a = np.ascontiguousarray(a)
    return hashlib.sha256(repr((a.dtype.str, a.shape)).encode() + a.tobytes()).hexdigest()


def _show(value: Any) -> str:
    if isinstance(value, tuple):
        return ",".join(str(v) for v in value) if value and not isinstance(
            value[0], tuple) else str(value)
    return repr(value)


def _int_list(option: str, values: Sequence[Any]) -> list[int]:
    return [_as_int(option, v) for v in values]


def _as_int(option: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise ScenarioError(option, f"must be an integer, got {value!r}")
    return int(value)


def _as_region(region: Any) -> tuple[tuple[float, float], tuple[float, float]]:
    try:
        (x0, x1), (y0, y1) = region
        out = ((float(x0), float(x1)), (float(y0), float(y1)))
    except (TypeError, ValueError):
        raise ScenarioError("region_m", f"must be ((x_min, x_max), (y_min, y_max)), got "
                            f"{region!r}") from None
    if not all(math.isfinite(v) for pair in out for v in pair) or not (
            out[0][0] < out[0][1] and out[1][0] < out[1][1]):
        raise ScenarioError("region_m", f"is {out}", "use finite bounds with min < max")
    return out


def _canonical_options(options: Mapping[str, Any] | None) -> dict[str, Any]:
    try:
        return json.loads(json.dumps(dict(options or {}), sort_keys=True))
    except (TypeError, ValueError) as exc:
        raise ScenarioError("--options", f"must be JSON-serializable: {exc}") from exc

