"""Rewrite references to the flat modules of nlp_isac to the layered layout (issue 22).

The modules moved unchanged into packages by layer (``nlp_isac/model.py`` is now
``nlp_isac/model/secrecy.py``, ``nlp_isac/beamforming.py`` is ``nlp_isac/steps/sdr.py``, ...:
`MOVES`). This script rewrites what refers to them:

* ``from nlp_isac import a, b as c``: each moved module is imported from its package under
  the local name it had (``from nlp_isac.model import secrecy as model``), so the code that
  uses it is unchanged (and so merges);
* the names that left their module to break an import cycle (`NAMES`: ``verify`` is in
  `nlp_isac.model.verify`, ...): in ``from M import ...``, as ``alias.name`` of an imported
  module (the defining module is then imported too) and as dotted paths;
* every dotted path ``nlp_isac.<old>[.<name>]``: imports, ``import nlp_isac.<old>`` and its
  uses, module paths and code in strings (``importlib``, ``python -m``, logger names, the
  code a test runs in a subprocess), and, with ``--docs``, docstrings, comments and Markdown.

Run it once on code written against the flat layout (a branch from before the move), e.g.::

    python scripts/rewrite_imports.py --code $(git diff --name-only main -- '*.py')
    python scripts/rewrite_imports.py --docs $(git diff --name-only main -- '*.py' '*.md')

A path that is already new is left alone (``nlp_isac.cli.main``, the old ``main`` of
``cli.py``, is the same function in the new layout: the entry point `nlp_isac.cli` exports).
"""

from __future__ import annotations

import argparse
import ast
import io
import re
import sys
import tokenize
from pathlib import Path

#: Old module (below ``nlp_isac``) -> its new dotted path; a package's submodules follow it.
MOVES: dict[str, str] = {
    "scenario": "core.scenario",
    "errors": "core.errors",
    "result": "core.result",
    "options": "core.options",
    "model": "model.secrecy",
    "energy": "model.energy",
    "uncertainty": "model.uncertainty",
    "subspace": "model.subspace",
    "casadi_model": "symbolic.graphs",
    "steps": "steps.protocol",
    "beamforming": "steps.sdr",
    "trajectory": "steps.trajectory_sca",
    "trajectory_nlp": "steps.trajectory_ipopt",
    "initial": "planning.initial",
    "schemes": "methods.registry",
    "ao": "methods.ao",
    "nlp_methods": "methods.nlp",
    "joint_nlp": "methods.joint",
    "globalopt": "methods.globalopt",
    "storage": "io.storage",
    "sweep": "study.sweep",
    "executors": "study.executors",
    "analysis": "study.analysis",
    "plots": "report.plots",
    "provenance": "io.provenance",
    "cli": "cli.app",
    "commands": "cli.commands",
}
#: New modules of packages that reuse an old module's name: a path that continues with one of
#: them is already new.
_NEW_CHILDREN: dict[str, tuple[str, ...]] = {
    "model": ("secrecy", "energy", "uncertainty", "subspace", "verify", "report"),
    "steps": ("protocol", "sdr", "trajectory_sca", "trajectory_ipopt", "closed_forms"),
    "cli": ("app", "commands", "main"),
}
#: Names that left their module to break an import cycle: module (new path) -> name -> the
#: module that now defines it.
NAMES: dict[str, dict[str, str]] = {
    "nlp_isac.core.result": {"verify": "nlp_isac.model.verify",
                             "Verification": "nlp_isac.model.verify",
                             "finalize": "nlp_isac.methods.registry"},
    "nlp_isac.planning.initial": dict.fromkeys(
        ("DISK_SAMPLES", "SPAN_RTOL", "CAP_MARGIN", "gain_under_cap_w", "max_target_gain_w",
         "sensing_directions", "_row_weights", "secrecy_beam", "_sampled_cap_scale",
         "cap_ratio_bound", "cap_scale", "mrt_beam", "mrt_design", "_repair", "_span",
         "_repair_one_target", "_repair_lp"), "nlp_isac.steps.closed_forms"),
    "nlp_isac.study.analysis": dict.fromkeys(("SlotReport", "slot_report"),
                                             "nlp_isac.model.report"),
    "nlp_isac.study.sweep": {"InstanceResult": "nlp_isac.study.data"},
    # the storage module split by concept (``open_results_file`` is now `nlp_isac.io.h5.open_h5`)
    "nlp_isac.io.storage": {
        **dict.fromkeys(("atomic_h5", "write_bytes_atomic", "remove_stale_temps", "file_format",
                         "file_provenance", "attr_str", "node_names", "check_roles",
                         "PAPER_ROLES", "scenario_diff", "_os_write"), "nlp_isac.io.h5"),
        **dict.fromkeys(("FORMAT", "FORMAT_VERSION", "READABLE_VERSIONS", "write_results",
                         "read_results", "read_scenario", "reverify", "_jsonable",
                         "_write_solution", "_write_header"), "nlp_isac.io.results_file"),
        "sweep_lock": "nlp_isac.io.lock",
        **dict.fromkeys(("SweepConfig", "SweepData", "InstanceResult", "NOT_RUN",
                         "INFEASIBLE_INPUT", "ERROR", "PENDING_STATUSES", "SWEEP_STATUSES",
                         "MAX_RUNS", "MAX_SEED", "SECONDS_PER_INSTANCE", "PAPER_ANTENNAS"),
                        "nlp_isac.study.data"),
        **dict.fromkeys(("SWEEP_FORMAT", "SWEEP_FORMAT_VERSION", "SWEEP_READABLE_VERSIONS",
                         "write_sweep", "read_sweep", "check_same_sweep"),
                        "nlp_isac.study.sweep_file"),
        **dict.fromkeys(("ResultsFileError", "ScenarioError", "OutputWriteError"),
                        "nlp_isac.core.errors")},
    # the registry apart from the entry point (outside nlp_isac/methods: a method calls
    # registry.run_method and registry.methods, never the api)
    "nlp_isac.methods.registry": {
        **dict.fromkeys(("check_uncertainty", "check_inputs", "infeasible_result", "solve",
                         "solve_schemes", "methods"), "nlp_isac.methods.api"),
        **dict.fromkeys(("AO_OPTIONS", "ao_method_features", "_ao"), "nlp_isac.methods.ao")},
}
#: Defining modules whose moved names are imported by name (``from nlp_isac.study.data import
#: SweepData``), not used as ``module.name``: a module named ``data`` would be shadowed by the
#: ``data`` variables of its users.
BY_NAME = frozenset({"nlp_isac.study.data", "nlp_isac.core.errors"})
_OLD = "|".join(sorted(MOVES, key=len, reverse=True))
_DOTTED = re.compile(rf"(?<![\w.])nlp_isac\.({_OLD})(?![\w])(\.\w+)?")


_IMPORTED = re.compile(r" import (\w+)")


def _dotted(match: re.Match[str]) -> str:
    old, rest = match.group(1), match.group(2) or ""
    children = _NEW_CHILDREN.get(old, ())
    if rest and rest[1:] in children:
        return match.group(0)
    # ``from nlp_isac.model import secrecy`` (in a string of code): already new
    after = _IMPORTED.match(match.string, match.end())
    if not rest and after and after.group(1) in children:
        return match.group(0)
    return f"nlp_isac.{MOVES[old]}{rest}"


def _from_nlp_isac(node: ast.ImportFrom, indent: str, comment: str) -> list[str]:
    """``from nlp_isac import ...`` as one statement per package (aliases on their own)."""
    plain: dict[str, list[str]] = {}
    aliased: list[str] = []
    for a in node.names:
        local = a.asname or a.name
        if a.name not in MOVES:
            plain.setdefault("nlp_isac", []).append(
                a.name if a.asname is None else f"{a.name} as {a.asname}")
            continue
        parent, leaf = f"nlp_isac.{MOVES[a.name]}".rsplit(".", 1)
        if leaf == local:
            plain.setdefault(parent, []).append(leaf)
        else:
            aliased.append(f"from {parent} import {leaf} as {local}")
    lines = [f"from {p} import {', '.join(sorted(n))}" for p, n in sorted(plain.items())]
    lines += sorted(aliased)
    tail = f"  {comment}" if comment else ""
    return [f"{indent}{line}{tail}\n" for line in lines]


_FROM_IN_STRING = re.compile(r"from nlp_isac import (\w+(?: as \w+)?(?:, \w+(?: as \w+)?)*)")


def _from_in_strings(text: str) -> str:
    """``from nlp_isac import a, b`` inside the strings that hold code (a test's subprocess
    script): the statements of `_from_nlp_isac`, joined by ``"; "``."""
    paths, _ = _spans(text)

    def one(m: re.Match[str]) -> str:
        names = [n.split(" as ") for n in m.group(1).split(", ")]
        node = ast.ImportFrom(module="nlp_isac", level=0, names=[
            ast.alias(name=n[0], asname=n[1] if len(n) > 1 else None) for n in names])
        return "; ".join(line.strip() for line in _from_nlp_isac(node, "", ""))

    out, pos = [], 0
    for a, b in sorted(paths):
        out += [text[pos:a], _FROM_IN_STRING.sub(one, text[a:b])]
        pos = b
    return "".join(out) + text[pos:]


def _spans(text: str) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """Character ranges of (module paths and code in strings, other strings and comments)."""
    starts = [0]
    for line in text.splitlines(keepends=True):
        starts.append(starts[-1] + len(line))
    paths, docs = [], []
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type not in (tokenize.STRING, tokenize.COMMENT):
            continue
        span = (starts[tok.start[0] - 1] + tok.start[1], starts[tok.end[0] - 1] + tok.end[1])
        body = tok.string.lstrip("rRbBfFuU").lstrip("\"'")
        is_path = tok.type == tokenize.STRING and (
            body.startswith("nlp_isac.") or "from nlp_isac" in body or "import nlp_isac" in body)
        (paths if is_path else docs).append(span)
    return paths, docs


def _new_imports(text: str) -> list[tuple[int, int]]:
    """Character ranges of ``from nlp_isac.<package> import <its new modules>`` statements
    of the packages that reuse an old module's name (already new: left alone)."""
    starts = [0]
    for line in text.splitlines(keepends=True):
        starts.append(starts[-1] + len(line))
    out = []
    for node in ast.walk(ast.parse(text)):
        if (isinstance(node, ast.ImportFrom) and node.level == 0 and node.module
                and node.module.startswith("nlp_isac.")):
            children = _NEW_CHILDREN.get(node.module.removeprefix("nlp_isac."), ())
            if children and all(a.name in children for a in node.names):
                out.append((starts[node.lineno - 1] + node.col_offset,
                            starts[node.end_lineno - 1] + node.end_col_offset))
    return out


def _moved_from(text: str) -> str:
    """``from M import a, b`` of a module of `NAMES`: one statement per defining module."""
    lines = text.splitlines(keepends=True)
    nodes = [n for n in ast.walk(ast.parse(text)) if isinstance(n, ast.ImportFrom)
             and n.level == 0 and n.module in NAMES]
    for node in sorted(nodes, key=lambda n: n.lineno, reverse=True):
        moved = NAMES[node.module]
        if not any(a.name in moved for a in node.names):
            continue
        first, last = node.lineno - 1, node.end_lineno - 1
        head, tail = lines[first][:node.col_offset], lines[last][node.end_col_offset:]
        if head.strip() or (tail.strip() and not tail.strip().startswith("#")):
            raise SystemExit(f"line {node.lineno}: import shares its line; rewrite by hand")
        by_module: dict[str, list[str]] = {}
        for a in node.names:
            spelled = a.name if a.asname is None else f"{a.name} as {a.asname}"
            by_module.setdefault(moved.get(a.name, node.module), []).append(spelled)
        comment = f"  {tail.strip()}" if tail.strip() else ""
        lines[first:last + 1] = [f"{head}from {m} import {', '.join(n)}{comment}\n"
                                 for m, n in sorted(by_module.items())]
    return "".join(lines)


def _moved_attributes(text: str) -> str:
    """``alias.name`` of a moved name, where ``alias`` is a module of `NAMES`: the defining
    module's last component, imported next to the import of ``alias`` that the use follows
    (the nearest one above it) when that import is not yet beside it; the names of a module
    of `BY_NAME` are imported by name instead. The import of ``alias`` is left (unused once
    every use moved: ``ruff check --select F401 --fix`` removes it)."""
    tree = ast.parse(text)
    bound: dict[str, list[tuple[str, ast.stmt]]] = {}   # local name -> [(module, import)]
    have: set[tuple[int, str]] = set()                  # (import line, module) added
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            for a in node.names:
                full = f"{node.module}.{a.name}"
                if full in NAMES:
                    bound.setdefault(a.asname or a.name, []).append((full, node))
    if not bound:
        return text
    imports = [n for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module]
    paths, docs = _spans(text)
    skip = paths + docs
    starts = [0]
    for line in text.splitlines(keepends=True):
        starts.append(starts[-1] + len(line))
    adds: dict[int, list[tuple[str, str]]] = {}    # line after which -> (indent, statement)
    out, pos = [], 0
    pattern = re.compile(r"(?<![\w.])(" + "|".join(map(re.escape, bound)) + r")\.(\w+)\b")
    for m in pattern.finditer(text):
        if any(a <= m.start() < b for a, b in skip):
            continue
        line = next(k for k in range(len(starts)) if starts[k + 1] > m.start()) + 1
        above = [(mod, n) for mod, n in bound[m.group(1)] if n.lineno <= line]
        if not above:
            continue
        module, node = max(above, key=lambda x: x[1].lineno)
        target = NAMES[module].get(m.group(2))
        if target is None:
            continue
        parent, leaf = target.rsplit(".", 1)
        if target in BY_NAME:   # import the name itself
            parent, leaf, used = target, m.group(2), m.group(2)
        else:
            used = f"{leaf}.{m.group(2)}"
        out += [text[pos:m.start()], used]
        pos = m.end()
        beside = any(n.module == parent and any((a.asname or a.name) == leaf for a in n.names)
                     and n.col_offset == node.col_offset and n.lineno <= line
                     for n in imports)
        if not beside and (node.end_lineno, parent, leaf) not in have:
            adds.setdefault(node.end_lineno, []).append(
                (" " * node.col_offset, f"from {parent} import {leaf}"))
            have.add((node.end_lineno, parent, leaf))
    text = "".join(out) + text[pos:]
    lines = text.splitlines(keepends=True)
    for after, stmts in sorted(adds.items(), reverse=True):
        lines[after:after] = [f"{indent}{stmt}\n" for indent, stmt in stmts]
    return "".join(lines)


def _moved_dotted(text: str, inside: bool | None) -> str:
    """``nlp_isac.M.name`` of a moved name -> its defining module; ``inside``: only in
    docstrings and comments (True), only outside them (False), everywhere (None)."""
    keys = sorted((f"{m}.{n}", t) for m, names in NAMES.items() for n, t in names.items())
    if not keys:
        return text
    table = {k: f"{t}.{k.rsplit('.', 1)[1]}" for k, t in keys}
    pattern = re.compile(r"(?<![\w.])(" + "|".join(re.escape(k) for k, _ in keys)
                         + r")(?![\w])")
    docs = _spans(text)[1] if inside is not None else []
    out, pos = [], 0
    for m in pattern.finditer(text):
        in_docs = any(a <= m.start() < b for a, b in docs)
        if inside is not None and in_docs != inside:
            continue
        out += [text[pos:m.start()], table[m.group(1)]]
        pos = m.end()
    return "".join(out) + text[pos:]


def rewrite_code(text: str) -> str:
    """Imports, code and module-path strings of one Python source."""
    _, docs = _spans(text)
    skip = docs + _new_imports(text)
    out, pos = [], 0
    for m in _DOTTED.finditer(text):
        if any(a <= m.start() < b for a, b in skip):
            continue
        out += [text[pos:m.start()], _dotted(m)]
        pos = m.end()
    text = "".join(out) + text[pos:]
    lines = text.splitlines(keepends=True)
    for node in sorted((n for n in ast.walk(ast.parse(text)) if isinstance(n, ast.ImportFrom)
                        and n.module == "nlp_isac" and n.level == 0),
                       key=lambda n: n.lineno, reverse=True):
        first, last = node.lineno - 1, node.end_lineno - 1
        head, tail = lines[first][:node.col_offset], lines[last][node.end_col_offset:]
        if head.strip() or (tail.strip() and not tail.strip().startswith("#")):
            raise SystemExit(f"line {node.lineno}: import shares its line; rewrite by hand")
        lines[first:last + 1] = _from_nlp_isac(node, head, tail.strip())
    text = _from_in_strings("".join(lines))
    return _moved_dotted(_moved_attributes(_moved_from(text)), inside=False)


def rewrite_docs(text: str, python: bool) -> str:
    """Docstrings and comments of a Python source, or the whole of a text file."""
    if not python:
        return _moved_dotted(_DOTTED.sub(_dotted, text), inside=None)
    _, docs = _spans(text)
    out, pos = [], 0
    for m in _DOTTED.finditer(text):
        if not any(a <= m.start() < b for a, b in docs):
            continue
        out += [text[pos:m.start()], _dotted(m)]
        pos = m.end()
    return _moved_dotted("".join(out) + text[pos:], inside=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    group = ap.add_mutually_exclusive_group(required=True)
    group.add_argument("--code", action="store_true",
                       help="imports, code and module-path strings of Python files")
    group.add_argument("--docs", action="store_true",
                       help="docstrings and comments of Python files; text files entirely")
    ap.add_argument("files", nargs="+", type=Path)
    args = ap.parse_args(argv)
    changed = 0
    for path in args.files:
        text = path.read_text(encoding="utf-8")
        python = path.suffix == ".py"
        if args.code:
            new = rewrite_code(text) if python else text
        else:
            new = rewrite_docs(text, python)
        if new != text:
            path.write_text(new, encoding="utf-8")
            changed += 1
    print(f"rewrote {changed} of {len(args.files)} files", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
