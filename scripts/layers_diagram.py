"""The layers of ``nlp_isac`` as a mermaid diagram, read from the code's imports.

Reads every module under ``nlp_isac/`` with `ast` and keeps, per package (``core``,
``model``, ...), the packages it imports. Imports under ``if TYPE_CHECKING:`` are left
out (annotations only, as in import-linter's contracts); an edge made only of imports
inside functions (the deferred heavy dependencies) is drawn dashed. The packages stand in
the order of the layers contract of ``pyproject.toml``, the top layer first; the modules at
the package's root (``__init__``, ``__main__``) are its front door, not a layer.

The diagram is the generated block ``layers`` of ``docs/design/layers.md``
(``scripts/docs_blocks.py --write layers``; ``tests/test_docs.py`` fails when it is stale).

Usage::

    python scripts/layers_diagram.py          # print the block's text
"""

from __future__ import annotations

import ast
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "nlp_isac"


def layers() -> list[str]:
    """The packages of the first layers contract of ``pyproject.toml``, top first."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    for contract in config["tool"]["importlinter"]["contracts"]:
        if contract["type"] == "layers" and contract.get("containers") == [PACKAGE]:
            return list(contract["layers"])
    raise SystemExit("pyproject.toml: no layers contract on the package")


def _type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST) -> list[tuple[str, bool]]:
    """(imported module, at module level) of every import outside ``if TYPE_CHECKING:``."""
    out: list[tuple[str, bool]] = []

    def visit(node: ast.AST, top: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _type_checking(child):
                for sub in child.orelse:
                    visit(sub, top)
                continue
            if isinstance(child, ast.Import):
                out.extend((alias.name, top) for alias in child.names)
            elif isinstance(child, ast.ImportFrom) and child.module and not child.level:
                out.extend((f"{child.module}.{alias.name}", top) for alias in child.names)
            inner = isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            visit(child, top and not inner)

    visit(tree, True)
    return out


def package_graph() -> dict[tuple[str, str], bool]:
    """``{(importer, imported): at module level somewhere}`` between the packages."""
    edges: dict[tuple[str, str], bool] = {}
    for path in sorted((ROOT / PACKAGE).rglob("*.py")):
        parts = path.relative_to(ROOT / PACKAGE).parts
        if len(parts) < 2:                 # __init__.py, __main__.py: the front door
            continue
        source = parts[0]
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for name, top in _imports(tree):
            bits = name.split(".")
            if bits[0] != PACKAGE or len(bits) < 2 or bits[1] == source:
                continue
            if not (ROOT / PACKAGE / bits[1]).is_dir():
                continue                   # e.g. `from nlp_isac import __version__`
            key = (source, bits[1])
            edges[key] = edges.get(key, False) or top
    return edges


def mermaid() -> str:
    """The diagram: one node per layer, top first; an arrow from importer to imported."""
    order = layers()
    edges = package_graph()
    unknown = sorted({p for e in edges for p in e} - set(order))
    if unknown:
        raise SystemExit(f"packages outside the layers contract: {', '.join(unknown)}")
    rank = {p: i for i, p in enumerate(order)}
    lines = ["```mermaid", "flowchart TD"]
    lines += [f"    {p}[{p}/]" for p in order]
    for (a, b), top in sorted(edges.items(), key=lambda kv: (rank[kv[0][0]], rank[kv[0][1]])):
        lines.append(f"    {a} {'-->' if top else '-.->'} {b}")
    lines.append("```")
    return "\n".join(lines)


def block() -> str:
    """The text of the generated block ``layers``."""
    edges = package_graph()
    deferred = sorted(f"{a} → {b}" for (a, b), top in edges.items() if not top)
    return (mermaid() + "\n\nAn arrow points from a package to a package it imports "
            f"({len(edges)} pairs); a dashed one is only imports inside functions, deferred "
            "because they load a heavy optional dependency"
            + (f" ({', '.join(deferred)})" if deferred else "") + ".")


if __name__ == "__main__":
    sys.stdout.write(block() + "\n")
