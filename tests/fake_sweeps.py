"""Stand-ins for `nlp_isac.study.sweep.solve_instance` shared by the sweep tests: no solver,
deterministic numbers, every scheme ``converged``."""

from __future__ import annotations

import numpy as np

from nlp_isac.study import sweep
from nlp_isac.study.data import InstanceResult


def converged(task: sweep.InstanceTask, rate: np.ndarray,
              user_rates: np.ndarray | None = None) -> InstanceResult:
    """The `InstanceResult` of ``task`` with these rates (n_schemes,) (and per-user rates
    (n_schemes, K)), 0.5 s and one iteration per scheme."""
    n = len(task.schemes)
    return InstanceResult(task.k, task.r, rate, ("converged",) * n, np.full(n, 0.5),
                          np.ones(n, dtype=np.int64), ("",) * n, 0.01, q=task.q,
                          schemes=task.schemes, user_rates=user_rates)
