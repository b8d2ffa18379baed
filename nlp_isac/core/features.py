"""The scenario features: what a scenario can ask beyond the paper's problem, written once.

`FEATURES` maps each feature's name to its `Feature`: the scenario fields that ask for it, a
description, and ``asked_by``, which names the field of a given scenario that asks for it
(None when the scenario does not). `nlp_isac.core.scenario.Scenario.features` is the set of
names a scenario asks for; a method states the features it honours
(`nlp_isac.methods.registry.register_method`), and a scenario asking for another one is
refused before any solve, naming the field ``asked_by`` gives. `in_order` lists a set of
names in the order of `FEATURES`, so a refusal names the first lacking feature of that
order (``multiple_users`` before ``disks_with_users`` and ``max_min_fairness``, which only a
scenario with several users asks for).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from nlp_isac.core.scenario import Scenario


@dataclass(frozen=True)
class Feature:
    """One scenario feature.

    Attributes
    ----------
    name : str
    fields : tuple of str
        The scenario fields (TOML keys) that can ask for it.
    description : str
    asked_by : callable Scenario -> str or None
        The field of the scenario that asks for it, or None when the scenario does not.
    """

    name: str
    fields: tuple[str, ...]
    description: str
    asked_by: Callable[[Scenario], str | None]


def _nodes(sc: Scenario) -> str | None:
    if sc.n_eavesdroppers > 1:
        return "eavesdropper_m"
    return "target_m" if sc.n_targets > 1 else None


FEATURES: dict[str, Feature] = {f.name: f for f in (
    Feature("multiple_nodes", ("target_m", "eavesdropper_m"),
            "several targets or eavesdroppers (lists of points)", _nodes),
    Feature("uncertainty", ("eavesdropper_error_m",),
            "error disks around the eavesdroppers (a radius > 0)",
            lambda sc: "eavesdropper_error_m" if sc.uncertain else None),
    Feature("energy_budget", ("energy_budget_j",),
            "a budget on the propulsion energy of the flight",
            lambda sc: "energy_budget_j" if sc.energy_budget_j is not None else None),
    Feature("multiple_users", ("user_m",),
            "several users (a list of points), each with its own beam",
            lambda sc: "user_m" if sc.n_users > 1 else None),
    Feature("disks_with_users", ("eavesdropper_error_m",),
            "error disks with several users (the worst position of each disk for each "
            "user's stream)",
            lambda sc: "eavesdropper_error_m" if sc.uncertain and sc.n_users > 1 else None),
    Feature("max_min_fairness", ("objective",),
            'the least of several users\' average secrecy rates as the objective '
            '(objective = "min" with K >= 2; for one user it is the paper\'s objective)',
            lambda sc: "objective" if sc.n_users > 1 and sc.objective == "min" else None),
)}


#: The fix of every step's refusal of error disks with several users (``disks_with_users``).
DISKS_WITH_USERS_FIX = "use method joint_nlp, or set eavesdropper_error_m = 0, or use one user"


def in_order(names: Iterable[str]) -> list[str]:
    """The feature ``names`` in the order of `FEATURES` (unknown names last, sorted)."""
    names = set(names)
    return [n for n in FEATURES if n in names] + sorted(names - set(FEATURES))
