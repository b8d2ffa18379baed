"""The IPOPT backend (through CasADi's ``nlpsol``): base options, raw options, status map,
solver construction and statistics, and the named layout of an NLP's vectors.

Inputs: a CasADi NLP ``{"x", "p", "f", "g"}``, the IPOPT options of one solve. Outputs: a
built ``casadi.Function`` (`nlpsol`), its cache key (`cache_key`), the `SolveStats` of a call
(IPOPT's ``return_status`` mapped to a `nlp_isac.core.result.Status` by `map_status`).

* `BASE_OPTIONS` are the toolkit's IPOPT settings of every NLP (silent, MUMPS, the constraint
  tolerances the verifier's margin needs); a solve's own options go over them.
* `raw_options` is the one place where the user's raw ``options["ipopt"]`` section enters an
  IPOPT solve; only the names of `nlp_isac.backends.allow.IPOPT` pass (checked also when the
  options are validated, before any solve).
* `nlpsol` sets ``option_file_name`` to ``""``: IPOPT reads no options file (by default it
  reads ``ipopt.opt`` in the working directory).
* `NlpLayout` names the blocks of x, p and g (a slice and a shape each), in the spirit of
  CasADi Opti's named handles: ``layout.x["rho"]`` is the slice of that block,
  ``layout.x.shape("rho")`` its shape, ``layout.x.unpack(x)`` a dict of arrays and
  ``layout.x.pack(...)`` the vector.

Invariant: the status map is total (an unknown ``return_status`` is ``SOLVER_ERROR``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np

from nlp_isac.backends import history
from nlp_isac.backends.allow import check_ipopt_options
from nlp_isac.core.options import IpoptOptions
from nlp_isac.core.result import Status

__all__ = [
    "BASE_OPTIONS",
    "STATUS_MAP",
    "Blocks",
    "NlpLayout",
    "SolveStats",
    "cache_key",
    "map_status",
    "nlpsol",
    "raw_options",
    "solve_stats",
]

#: IPOPT options of every NLP of the toolkit (overridable through ``options["ipopt"]``).
BASE_OPTIONS: dict[str, Any] = {
    "print_level": 0,
    "sb": "yes",
    "linear_solver": "mumps",
    "constr_viol_tol": 1e-9,
    "acceptable_constr_viol_tol": 1e-8,
}

#: IPOPT ``return_status`` -> `Status` (anything else is ``SOLVER_ERROR``).
STATUS_MAP: dict[str, Status] = {
    "Solve_Succeeded": Status.CONVERGED,
    "Solved_To_Acceptable_Level": Status.ACCEPTABLE,
    "Maximum_Iterations_Exceeded": Status.ITERATION_LIMIT,
    "Maximum_CpuTime_Exceeded": Status.ITERATION_LIMIT,
    "Maximum_WallTime_Exceeded": Status.ITERATION_LIMIT,
    "Infeasible_Problem_Detected": Status.INFEASIBLE,
}


def map_status(return_status: str) -> Status:
    """Map IPOPT's ``return_status`` string to a `Status`.

    ``Solve_Succeeded`` -> CONVERGED, ``Solved_To_Acceptable_Level`` -> ACCEPTABLE, iteration /
    CPU / wall-time limits -> ITERATION_LIMIT, ``Infeasible_Problem_Detected`` -> INFEASIBLE,
    everything else (``Restoration_Failed``, ``Invalid_Number_Detected``,
    ``Error_In_Step_Computation``, ...) -> SOLVER_ERROR.
    """
    return STATUS_MAP.get(str(return_status), Status.SOLVER_ERROR)


def raw_options(ipopt: IpoptOptions | None) -> dict[str, Any]:
    """The user's raw IPOPT options (``options["ipopt"]``) as they enter a solve: the one
    door from the options to IPOPT (only the names of
    `nlp_isac.backends.allow.IPOPT` pass)."""
    values = {} if ipopt is None else dict(ipopt.values)
    check_ipopt_options(values)
    return values


def cache_key(options: Mapping[str, Any] | None) -> tuple[tuple[str, Any], ...]:
    """`BASE_OPTIONS` with ``options`` over them, as a hashable, order-free key (with the
    solver log's settings while `nlp_isac.backends.history.solver_logs` is on, so that a
    solver built for ``-vv`` is never reused silent, nor the other way round)."""
    logs = {"print_level": 5, "sb": "no"} if history.solver_logs() else {}
    return tuple(sorted({**BASE_OPTIONS, **dict(options or {}), **logs}.items()))


def nlpsol(name: str, nlp: Mapping[str, Any], key: tuple[tuple[str, Any], ...],
           **extra: Any) -> ca.Function:
    """``casadi.nlpsol(name, "ipopt", nlp, ...)`` with the IPOPT options of ``key``
    (`cache_key`), silent and without raising on a failed solve; ``extra`` are further
    nlpsol options (e.g. derivative functions ``grad_f``, ``jac_g``, ``hess_lag``).

    ``option_file_name = ""``: IPOPT reads no options file, whatever the working directory
    holds (its default is ``./ipopt.opt``)."""
    options = {**dict(key), "option_file_name": ""}
    return ca.nlpsol(name, "ipopt", dict(nlp), {"ipopt": options, "print_time": False,
                                               "error_on_fail": False, **extra})


@dataclasses.dataclass(frozen=True)
class SolveStats:
    """What one IPOPT call reports: ``return_status``, its `Status` and the iterations."""

    return_status: str
    status: Status
    iterations: int


def solve_stats(solver: ca.Function) -> SolveStats:
    """The `SolveStats` of the last call of an `nlpsol` solver (its iterations go to the
    solver history being recorded, `nlp_isac.backends.history`)."""
    st = solver.stats()
    return_status = str(st.get("return_status", "unknown"))
    status = map_status(return_status)
    name = solver.name() if hasattr(solver, "name") else type(solver).__name__  # a stand-in
    history.record_ipopt(name, st, status.value)
    return SolveStats(return_status, status, int(st.get("iter_count", 0)))


# --------------------------------------------------------------------------- layout
class Blocks(Mapping[str, slice]):
    """Named blocks of one NLP vector, in order: each name maps to a slice and a shape.

    ``blocks[name]`` is the block's slice of the vector; ``shape(name)`` the numpy shape of
    its entries in C order (a CasADi ``reshape`` of the block reads the reverse shape,
    column-major); an empty block has size 0.
    """

    def __init__(self, entries: Sequence[tuple[str, tuple[int, ...]]]) -> None:
        self._slices: dict[str, slice] = {}
        self._shapes: dict[str, tuple[int, ...]] = {}
        start = 0
        for name, shape in entries:
            shape = tuple(int(n) for n in shape)
            size = math.prod(shape)
            self._slices[name] = slice(start, start + size)
            self._shapes[name] = shape
            start += size
        self.size = start

    def __getitem__(self, name: str) -> slice:
        return self._slices[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._slices)

    def __len__(self) -> int:
        return len(self._slices)

    def shape(self, name: str) -> tuple[int, ...]:
        return self._shapes[name]

    def rows(self) -> dict[str, slice]:
        """``{name: slice}`` of every block, in order."""
        return dict(self._slices)

    def unpack(self, v: np.ndarray) -> dict[str, np.ndarray]:
        """``{name: block of v reshaped}``."""
        v = np.asarray(v).ravel()
        return {k: v[sl].reshape(self._shapes[k]) for k, sl in self._slices.items()}

    def pack(self, values: Mapping[str, Any], fill: float = 0.0) -> np.ndarray:
        """The vector of the given blocks (C-order ravel of each); missing blocks ``fill``."""
        v = np.full(self.size, fill, dtype=float)
        for k, val in values.items():
            v[self._slices[k]] = np.asarray(val, dtype=float).ravel()
        return v

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, Blocks) and self._slices == other._slices
                and self._shapes == other._shapes)

    def __hash__(self) -> int:
        return hash(tuple(self._slices.items()) + tuple(self._shapes.items()))

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}{self._shapes[k]}" for k in self._slices)
        return f"Blocks({inner})"


@dataclasses.dataclass(frozen=True)
class NlpLayout:
    """The named blocks of an NLP's decision vector ``x``, parameter vector ``p`` and
    constraint rows ``g`` (`Blocks` each)."""

    x: Blocks
    p: Blocks
    g: Blocks
