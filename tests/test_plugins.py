"""Plug-in methods (issue 22): a method registers by `register_method`, from a module named
by an entry point of group ``nlp_isac.methods`` (loaded on the first `methods` call) or
imported by its user; it chooses its schemes by a predicate on their `SchemeSpec`."""

from __future__ import annotations

import sys
import types
from importlib.metadata import EntryPoint

import pytest

from nlp_isac.core.scenario import Scenario
from nlp_isac.methods import api, registry


def _toy(sc, spec, options, warm_start, progress):
    raise RuntimeError("a toy solves nothing")  # becomes a solver_error result


def test_an_entry_point_registers_a_method(monkeypatch) -> None:
    plugin = types.ModuleType("toy_plugin")
    plugin.register = lambda: registry.register_method(
        "toy", _toy, lambda spec: spec.fixed_trajectory, "a toy plug-in")
    monkeypatch.setitem(sys.modules, "toy_plugin", plugin)
    monkeypatch.setattr(registry, "_METHODS", dict(registry._METHODS))
    monkeypatch.setattr(registry, "_plugins", None)
    eps = [EntryPoint("toy", "toy_plugin:register", registry.PLUGIN_GROUP),
           EntryPoint("broken", "no_such_module_here", registry.PLUGIN_GROUP)]
    monkeypatch.setattr(registry, "entry_points",
                        lambda group: [ep for ep in eps if ep.group == group])
    with pytest.warns(RuntimeWarning, match="'broken'.*not loaded"):
        table = api.methods()
    assert registry.load_plugins() == ["toy"]
    assert table["toy"].schemes == ("straight_flight",)  # the predicate's schemes
    assert list(table)[-1] == "toy"  # a plug-in ranks after the toolkit's methods
    r = api.solve(Scenario(slots=4), "straight_flight", "toy", check=False)
    assert not r.verified and "a toy solves nothing" in r.message


def test_register_method_refuses_an_unknown_scheme(monkeypatch) -> None:
    monkeypatch.setattr(registry, "_METHODS", dict(registry._METHODS))
    with pytest.raises(ValueError, match="unknown schemes"):
        registry.register_method("toy", _toy, ("propsed",))


def test_the_package_lists_its_public_objects() -> None:
    import nlp_isac

    assert all(getattr(nlp_isac, name) is not None for name in nlp_isac.__all__)
    assert nlp_isac.register_method is registry.register_method
    assert set(nlp_isac.__all__) <= set(dir(nlp_isac))
