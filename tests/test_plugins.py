"""Plug-in methods (issue 22): a method registers by `register_method`, from a module named
by an entry point of group ``nlp_isac.methods`` (loaded on the first `methods` call) or
imported by its user; it chooses its schemes by a predicate on their `SchemeSpec`."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import types
from importlib.metadata import EntryPoint
from pathlib import Path

import numpy as np
import pytest

import nlp_isac
from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES, SchemeSpec
from nlp_isac.methods import api, registry
from nlp_isac.model import secrecy
from nlp_isac.steps import closed_forms

REPO = Path(__file__).resolve().parents[1]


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


# --------------------------------------------------------------------------- adding one
#: A plug-in method in a module of its own, the whole of what a new method needs: one file
#: (docs/design/contracts.md, "Adding a method"). The MRT beam (closed form) on the straight
#: flight, for the schemes whose beam is MRT.
PLUGIN = '''"""A plug-in method: the MRT beam on the straight flight."""
import numpy as np

from nlp_isac import register_method
from nlp_isac.core.result import Result, Status
from nlp_isac.model import secrecy
from nlp_isac.steps import closed_forms


def straight_mrt(sc, spec, options, warm_start, progress):
    rho = secrecy.straight_trajectory(sc)
    b, A, _ = closed_forms.mrt_design(sc, rho)
    return Result(spec.name, "straight_mrt", Status.CONVERGED, rho, b, A, np.zeros(1),
                  {"solve_time_s": 0.0, "iterations": 0, "solver": "closed form"})


register_method("straight_mrt", straight_mrt, lambda spec: spec.beam == "mrt",
                "the MRT beam on the straight flight", features=("multiple_nodes",))
'''


def _plugin_dir(tmp_path: Path) -> Path:
    """``tmp_path`` holding the plug-in module and the metadata of an installed
    distribution that names it as an entry point of group ``nlp_isac.methods``."""
    (tmp_path / "straight_mrt_plugin.py").write_text(PLUGIN, encoding="utf-8")
    info = tmp_path / "straight_mrt_plugin-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: straight-mrt-plugin\n"
                                   "Version: 1.0\n", encoding="utf-8")
    (info / "entry_points.txt").write_text(
        f"[{registry.PLUGIN_GROUP}]\nstraight_mrt = straight_mrt_plugin\n", encoding="utf-8")
    return tmp_path


def _hand_value(sc: Scenario) -> float:
    rho = secrecy.straight_trajectory(sc)
    b, A, _ = closed_forms.mrt_design(sc, rho)
    return secrecy.average_secrecy_rate(sc, rho, b, A)


def test_a_new_method_runs_end_to_end_by_import(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(registry, "_METHODS", dict(registry._METHODS))
    monkeypatch.syspath_prepend(str(_plugin_dir(tmp_path)))
    monkeypatch.delitem(sys.modules, "straight_mrt_plugin", raising=False)
    importlib.import_module("straight_mrt_plugin")  # the user's import registers it
    assert api.methods()["straight_mrt"].schemes == ("mrt",)
    sc = Scenario(slots=8)
    r = nlp_isac.solve(sc, "mrt", "straight_mrt")
    assert r.verified, r.message
    assert r.objective == pytest.approx(_hand_value(sc), rel=1e-12)
    with pytest.raises(ScenarioError, match="does not apply"):
        nlp_isac.solve(sc, "proposed", "straight_mrt")


def test_a_new_method_runs_end_to_end_by_entry_point(tmp_path: Path) -> None:
    out, toml = tmp_path / "r.h5", tmp_path / "s.toml"
    sc = Scenario(slots=8)
    toml.write_text(sc.to_toml(), encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(_plugin_dir(tmp_path)), str(REPO)])}
    proc = subprocess.run([sys.executable, "-m", "nlp_isac", "run", "--method", "straight_mrt",
                           "--schemes", "mrt", "--scenario", str(toml), "--out", str(out),
                           "--json"],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["all_verified"] is True
    (row,) = doc["results"]
    assert (row["scheme"], row["method"], row["verified"]) == ("mrt", "straight_mrt", True)
    assert row["avg_secrecy_rate_bps_hz"] == pytest.approx(_hand_value(sc), rel=1e-12)
    assert out.is_file()


def test_a_new_scheme_by_its_fields_alone_is_solved(monkeypatch) -> None:
    """A scheme is one `SchemeSpec` in `SCHEMES` (core/schemes.py): the methods whose
    predicates admit it solve it, its relaxation starts from the scheme it relaxes, and it
    never reports less."""
    spec = SchemeSpec("straight_no_cap", False, True, "optimized", label="straight, no cap",
                      relaxes="straight_flight")
    monkeypatch.setitem(SCHEMES, spec.name, spec)
    assert spec.name in api.methods()["joint_nlp"].schemes   # by the predicate
    assert spec.name in api.methods()["ao"].schemes          # every scheme
    sc = Scenario(slots=8)
    out = nlp_isac.solve_schemes(sc, [spec.name, "straight_flight"], "ao")
    assert list(out) == [spec.name, "straight_flight"]
    new, base = out[spec.name], out["straight_flight"]
    assert new.verified and base.verified
    np.testing.assert_array_equal(new.trajectory_m, secrecy.straight_trajectory(sc))
    assert new.stats["initial_trajectory"].startswith("warm start (straight_flight/ao)")
    assert new.objective >= base.objective - 1e-12
