"""The packages are layers (issue 22): import-linter's contracts in pyproject.toml hold, a
broken contract is reported, ``import nlp_isac`` stays light, and the mutation list still
points at the code it mutates."""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: Runs import-linter's command line on a config file (argv[1]; default pyproject.toml).
_LINT = ("import sys; from importlinter.cli import lint_imports; "
         "sys.exit(lint_imports(config_filename=(sys.argv[1:] or [None])[0], no_cache=True, "
         "no_logo=True))")


def lint_imports(*config: str) -> subprocess.CompletedProcess[str]:
    """import-linter on the package: its API in this interpreter (the test extra), else the
    ``lint-imports`` command beside it or on PATH (e.g. a tools venv). Run in a fresh
    process from the repository root, without a cache (nothing is written there)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    try:
        import importlinter  # noqa: F401
        cmd = [sys.executable, "-c", _LINT, *config]
    except ImportError:
        beside = Path(sys.executable).with_name("lint-imports")
        exe = str(beside) if beside.exists() else shutil.which("lint-imports")
        assert exe, "import-linter is not installed: pip install -e '.[test]'"
        cmd = [exe, "--no-cache", *config]
    return subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)


def test_the_import_contracts_hold() -> None:
    """Every contract of ``[tool.importlinter]`` is kept: the layers cli > report > study >
    io > methods > planning > steps > symbolic > model > core, no cycle inside a package,
    the methods' entry point above them and their registry below, the verifier and the
    physics free of solvers."""
    p = lint_imports()
    out = p.stdout + p.stderr
    assert p.returncode == 0, out
    assert "0 broken" in out and "KEPT" in out, out


def test_a_broken_contract_is_reported(tmp_path: Path) -> None:
    """The check is not vacuous: a contract the package breaks (the command line imports
    the core) fails, naming the import."""
    config = tmp_path / "broken.toml"
    config.write_text('[tool.importlinter]\nroot_package = "nlp_isac"\n\n'
                      '[[tool.importlinter.contracts]]\nname = "cli without core"\n'
                      'type = "forbidden"\nsource_modules = ["nlp_isac.cli"]\n'
                      'forbidden_modules = ["nlp_isac.core"]\n', encoding="utf-8")
    p = lint_imports(str(config))
    out = p.stdout + p.stderr
    assert p.returncode != 0, out
    assert "cli without core BROKEN" in out and "nlp_isac.core" in out, out


def test_import_nlp_isac_is_light() -> None:
    """``import nlp_isac`` gives the scenario, the result type and the verifier without
    cvxpy or casadi; ``solve`` loads them on first use and is the api's."""
    code = ("import sys, nlp_isac; heavy = [m for m in ('cvxpy', 'casadi') if m in sys.modules];"
            " print(heavy); from nlp_isac import solve, solve_schemes;"
            " from nlp_isac.methods import api;"
            " print(solve is api.solve and solve_schemes is api.solve_schemes)")
    p = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["[]", "True"], p.stdout


def test_every_mutation_still_matches_exactly_once(monkeypatch, capsys) -> None:
    """``scripts/mutation_check.py --check-patterns``: after code moves, each mutation's text
    is still found exactly once in the package and the tests it names exist (a mutation
    matching nothing would be reported ``missing`` only by the hour-long kill check)."""
    import importlib

    monkeypatch.syspath_prepend(str(REPO / "scripts"))
    check = importlib.import_module("mutation_check")
    assert check.main(["--check-patterns"]) == 0, capsys.readouterr().out


def test_methods_keep_their_order_whatever_the_import_order() -> None:
    """`methods()` (every table, figure and feature list loops over it) is ordered by rank,
    not by the order the methods' modules were imported in: a fresh interpreter importing
    the global method before the NLP methods (as a test module or a user script may) lists
    the same methods in the same order as one importing the entry point."""
    code = ("import sys\n"
            "for m in sys.argv[1:]:\n"
            "    __import__(m)\n"
            "from nlp_isac.methods.registry import methods\n"
            "print(' '.join(methods()))\n")
    orders = set()
    for first in (["nlp_isac.methods.globalopt", "nlp_isac.methods.api"],
                  ["nlp_isac.methods.nlp", "nlp_isac.methods.api"],
                  ["nlp_isac.methods.api"]):
        out = subprocess.run([sys.executable, "-c", code, *first], capture_output=True,
                             text=True, check=True, cwd=REPO,
                             env={**os.environ, "PYTHONPATH": str(REPO)})
        orders.add(out.stdout.strip())
    assert orders == {"ao ao_ipopt joint_nlp joint_nlp_from_ao joint_nlp_cold global"}


# --------------------------------------------------------------------------- shape rules
#: The longest a function or method may be: ``end_lineno - lineno + 1`` of its ``def``, its
#: docstring included (decorators not).
MAX_FUNCTION_LINES = 80
#: The longest a module docstring may be, in lines (what, inputs, outputs, invariants; proofs,
#: measurements and history go to docs/design/).
MAX_MODULE_DOCSTRING_LINES = 30


def shape_problems(source: str, where: str) -> list[str]:
    """What in ``source`` breaks the package's shape rules: a function over
    `MAX_FUNCTION_LINES`, a module docstring over `MAX_MODULE_DOCSTRING_LINES`, the name
    ``DEFAULT_OPTIONS``, an annotation ``spec: Any``, and ``importlib.import_module`` with a
    literal module name (a plug-in registers by entry point or by an import)."""
    tree = ast.parse(source)
    out = []
    doc = ast.get_docstring(tree, clean=False)
    if doc is not None and len(doc.splitlines()) > MAX_MODULE_DOCSTRING_LINES:
        out.append(f"{where}: module docstring of {len(doc.splitlines())} lines")
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            n = node.end_lineno - node.lineno + 1
            if n > MAX_FUNCTION_LINES:
                out.append(f"{where}:{node.lineno}: {node.name} has {n} lines")
        if isinstance(node, ast.Name | ast.alias) and "DEFAULT_OPTIONS" in (
                getattr(node, "id", None), getattr(node, "name", None),
                getattr(node, "asname", None)):
            out.append(f"{where}:{node.lineno}: DEFAULT_OPTIONS")
        if (isinstance(node, ast.arg) and node.arg == "spec" and node.annotation is not None
                and ast.unparse(node.annotation) in ("Any", "typing.Any")):
            out.append(f"{where}:{node.lineno}: spec: Any")
        if (isinstance(node, ast.Call) and ast.unparse(node.func).endswith("import_module")
                and node.args and isinstance(node.args[0], ast.Constant)):
            out.append(f"{where}:{node.lineno}: import_module({node.args[0].value!r})")
    return out


def test_the_package_keeps_its_shape_rules() -> None:
    problems = []
    for path in sorted((REPO / "nlp_isac").rglob("*.py")):
        problems += shape_problems(path.read_text(), str(path.relative_to(REPO)))
    assert not problems, "\n".join(problems)


def test_the_shape_rules_catch_what_they_name() -> None:
    long_body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    doc = '"""' + "line\n" * (MAX_MODULE_DOCSTRING_LINES + 1) + '"""\n'
    source = (doc + "import importlib\nfrom typing import Any\n"
              "DEFAULT_OPTIONS = {}\n"
              f"def long():\n{long_body}\n"
              f"def short():\n{long_body.splitlines()[0]}\n"
              "def typed(spec: Any) -> None:\n    importlib.import_module('nlp_isac.x')\n")
    found = shape_problems(source, "m.py")
    assert len(found) == 5, found
    assert found[0] == f"m.py: module docstring of {MAX_MODULE_DOCSTRING_LINES + 1} lines"
    assert any(f"long has {MAX_FUNCTION_LINES + 1} lines" in p for p in found)
    assert not any("short" in p for p in found)
    assert sum("DEFAULT_OPTIONS" in p for p in found) == 1
    assert any("spec: Any" in p for p in found)
    assert any("import_module('nlp_isac.x')" in p for p in found)
