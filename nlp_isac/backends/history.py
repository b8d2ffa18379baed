"""Recording solver histories: every solver call made inside `recording()` adds its rows;
and whether the solvers print their own logs (`solver_logs`, ``nlp-isac -vv``).

Inputs: the backends' calls (`record_ipopt` from `nlp_isac.backends.ipopt.solve_stats`,
`record_conic` from `nlp_isac.backends.conic`). Output: the `Recorder`'s
`nlp_isac.core.history.SolverHistory`.

Recordings nest (a method that runs another: the inner one's calls are also the outer
one's) and are per thread and per context (`contextvars`): concurrent solves in threads or
processes never see each other's calls. Outside any recording nothing is kept.
"""

from __future__ import annotations

import contextlib
import contextvars
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

from nlp_isac.core.history import FLOAT_COLUMNS, SolverHistory

__all__ = ["SOLVER_LOGS_ENV", "Recorder", "record_conic", "record_ipopt", "recording",
           "solver_logs"]

#: When set to "1" (``nlp-isac -vv``), every solver prints its own log (to stdout, which the
#: command line sends to stderr); the results do not change.
SOLVER_LOGS_ENV = "NLP_ISAC_SOLVER_LOGS"


def solver_logs() -> bool:
    """Whether the solvers print their own logs (`SOLVER_LOGS_ENV`)."""
    return os.environ.get(SOLVER_LOGS_ENV) == "1"

#: IPOPT's names (CasADi's ``stats()["iterations"]``) of the float columns.
_IPOPT_KEYS = {"objective": "obj", **{c: c for c in FLOAT_COLUMNS if c != "objective"}}


class Recorder:
    """The rows of one recording, numbered by call."""

    def __init__(self) -> None:
        self._rows: list[dict[str, Any]] = []
        self._calls = 0

    def add(self, rows: Sequence[dict[str, Any]]) -> None:
        for row in rows:
            row["call"] = self._calls
        self._rows.extend(rows)
        self._calls += 1

    def table(self) -> SolverHistory:
        return SolverHistory.from_rows(self._rows)


_ACTIVE: contextvars.ContextVar[tuple[Recorder, ...]] = contextvars.ContextVar(
    "nlp_isac_solver_histories", default=())


@contextlib.contextmanager
def recording() -> Iterator[Recorder]:
    """Record the solver calls of the block (in this context) into the yielded `Recorder`."""
    rec = Recorder()
    token = _ACTIVE.set((*_ACTIVE.get(), rec))
    try:
        yield rec
    finally:
        _ACTIVE.reset(token)


def _add(make: Any) -> None:
    active = _ACTIVE.get()
    if not active:
        return
    rows = make()
    for rec in active:
        rec.add([dict(r) for r in rows])


def _number(v: Any) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return math.nan
    return x


def record_ipopt(name: str, stats: Mapping[str, Any], status: str) -> None:
    """One IPOPT call: a row per entry of CasADi's ``stats["iterations"]``."""
    def make() -> list[dict[str, Any]]:
        its = stats.get("iterations") or {}
        n = len(its.get("obj", ()))
        return [{"solver": "ipopt", "name": name, "status": status, "iteration": i,
                 **{c: _number(its[k][i]) if k in its and i < len(its[k]) else math.nan
                    for c, k in _IPOPT_KEYS.items()}} for i in range(n)]
    _add(make)


def record_conic(solver: str, name: str, iterations: int | None, objective: Any,
                 status: str) -> None:
    """One conic solve: one row (its iteration count, -1 when the solver gives none)."""
    _add(lambda: [{"solver": solver, "name": name, "status": status,
                   "iteration": -1 if iterations is None else int(iterations),
                   "objective": _number(objective)}])
