"""Solver histories: what every solver call of one solve did, iteration by iteration.

A `SolverHistory` is a table of R rows: one per IPOPT iteration of each IPOPT call
(iteration 0 is the start, so a call of I iterations gives I + 1 rows) and one per conic solve
(Clarabel or SCS, its iteration count in ``iteration``). Columns, each (R,):

* ``call`` int: 0-based number of the solver call within the solve (nondecreasing);
* ``solver`` str: ``"ipopt"``, ``"clarabel"`` or ``"scs"``; ``name`` str: what was solved
  (the NLP's name, e.g. ``"joint"``, ``"trajectory"``; ``"conic"`` for a subproblem);
* ``iteration`` int; ``objective`` float: the solver's own objective of the problem as it
  was built (IPOPT: scaled and minimized; conic: cvxpy's or Clarabel's value), not the
  secrecy rate (`Result.objective_history` holds that, after each outer iteration);
* ``inf_pr``, ``inf_du``, ``mu``, ``alpha_pr``, ``alpha_du`` float: IPOPT's primal and dual
  infeasibility, barrier parameter and step sizes (NaN on conic rows);
* ``status`` str: the call's outcome (a `nlp_isac.core.result.Status` value) on each of its
  rows.

Filled by `nlp_isac.backends.history` while a method runs (`nlp_isac.methods.registry`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

__all__ = ["COLUMNS", "FLOAT_COLUMNS", "INT_COLUMNS", "STR_COLUMNS", "SolverHistory"]

INT_COLUMNS = ("call", "iteration")
STR_COLUMNS = ("solver", "name", "status")
FLOAT_COLUMNS = ("objective", "inf_pr", "inf_du", "mu", "alpha_pr", "alpha_du")
#: Every column, in the order of the table.
COLUMNS = ("call", "solver", "name", "iteration", *FLOAT_COLUMNS, "status")


@dataclass(frozen=True, eq=False)
class SolverHistory:
    """The rows of every solver call of one solve (module docstring); columns (R,)."""

    call: np.ndarray
    solver: np.ndarray
    name: np.ndarray
    iteration: np.ndarray
    objective: np.ndarray
    inf_pr: np.ndarray
    inf_du: np.ndarray
    mu: np.ndarray
    alpha_pr: np.ndarray
    alpha_du: np.ndarray
    status: np.ndarray

    def __post_init__(self) -> None:
        lengths = {np.shape(getattr(self, c)) for c in COLUMNS}
        if len(lengths) != 1 or len(next(iter(lengths))) != 1:
            raise ValueError(f"SolverHistory columns must be 1-D of one length, got {lengths}")

    @classmethod
    def empty(cls) -> SolverHistory:
        return cls.from_rows(())

    @classmethod
    def from_rows(cls, rows: Iterable[Mapping[str, Any]]) -> SolverHistory:
        """The table of rows (dicts by column; a missing float is NaN)."""
        rows = list(rows)
        cols: dict[str, np.ndarray] = {}
        for c in INT_COLUMNS:
            cols[c] = np.array([int(r[c]) for r in rows], dtype=np.int64)
        for c in STR_COLUMNS:
            cols[c] = np.array([str(r[c]) for r in rows], dtype=object)
        for c in FLOAT_COLUMNS:
            cols[c] = np.array([float(r.get(c, np.nan)) for r in rows], dtype=np.float64)
        return cls(**cols)

    def __len__(self) -> int:
        return int(self.call.shape[0])

    @property
    def calls(self) -> int:
        """Number of solver calls."""
        return len(np.unique(self.call))

    def columns(self) -> dict[str, np.ndarray]:
        """Column name -> array, in `COLUMNS` order."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def of(self, solver: str) -> SolverHistory:
        """The rows of one solver."""
        keep = self.solver == solver
        return SolverHistory(**{c: v[keep] for c, v in self.columns().items()})

    def __repr__(self) -> str:
        kinds = ", ".join(f"{s}: {int(np.sum(self.solver == s))}"
                          for s in dict.fromkeys(self.solver.tolist()))
        return f"SolverHistory({len(self)} rows, {self.calls} calls{'; ' + kinds if kinds else ''})"
