"""The pages for users (README.md and docs/): every generated block is what its data file
renders (`scripts/docs_blocks.py`), the pages carry no provenance, the README's quick start is
the commands CI runs, and every page and data link of the mkdocs site exists."""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
import docs_blocks  # noqa: E402

PAGES = docs_blocks.pages()
FOUND = [(page, m) for page in PAGES for m in docs_blocks.blocks(page)]
_RENDERED: dict[str, str] = {}


def rel(page: Path) -> str:
    return page.relative_to(ROOT).as_posix()


@pytest.mark.parametrize("page, index", [(rel(p), i) for i, (p, _) in enumerate(FOUND)],
                         ids=[f"{rel(p)}:{m['name']}" for p, m in FOUND])
def test_generated_block_is_what_its_data_renders(page: str, index: int,
                                                  request: pytest.FixtureRequest) -> None:
    _, m = FOUND[index]
    name = m["name"]
    assert name in docs_blocks.BLOCKS, f"{page}: unknown generated block {name!r}"
    block = docs_blocks.BLOCKS[name]
    assert m["command"] == block.command, (
        f"{page}: block {name!r} names the command {m['command']!r}, not {block.command!r}")
    if name not in _RENDERED:
        if name == "run-table":          # the table `nlp-isac run` prints, from the solves
            _RENDERED[name] = block.render(request.getfixturevalue("paper_results"))
        else:
            _RENDERED[name] = block.render()
    assert m["body"] == _RENDERED[name], (
        f"{page}: block {name!r} is stale; python scripts/docs_blocks.py --write {name}")


def test_every_block_kind_stands_on_a_page_and_its_data_exists() -> None:
    assert {m["name"] for _, m in FOUND} == set(docs_blocks.BLOCKS)
    for name, block in docs_blocks.BLOCKS.items():
        for source in block.sources:
            assert (ROOT / source).is_file(), f"{name}: {source} is missing"
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "<!-- run-table:begin" in text and "<!-- synopsis:begin" in text


# --------------------------------------------------------------------------- provenance
#: What a page for users does not say: a commit, a date or clock time of a run, who did what.
PROVENANCE = {
    "commit hash": re.compile(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}\b"),
    "UTC": re.compile(r"\bUTC\b"),
    "clock time": re.compile(r"\d\d:\d\d"),
    "date": re.compile(r"\b(19|20)\d\d-\d\d-\d\d\b"),
    "engineer": re.compile(r"engineer", re.I),
    "session": re.compile(r"session", re.I),
    "issue": re.compile(r"issue", re.I),
}
#: (page, exact text) that may stay: none so far (e.g. a link to a bug tracker).
ALLOWED: set[tuple[str, str]] = set()


def provenance(text: str) -> list[str]:
    return [f"{what}: {m.group(0)!r} in {line.strip()[:80]!r}"
            for line in text.splitlines() for what, rx in PROVENANCE.items()
            for m in rx.finditer(line)]


@pytest.mark.parametrize("page", [rel(p) for p in PAGES])
def test_page_carries_no_provenance(page: str) -> None:
    text = (ROOT / page).read_text(encoding="utf-8")
    for allowed_page, snippet in ALLOWED:
        if allowed_page == page:
            text = text.replace(snippet, "")
    assert not provenance(text), "\n".join(provenance(text))


def api_modules() -> list[str]:
    return [m for page in sorted((ROOT / "docs" / "api").glob("*.md"))
            for m in re.findall(r"^::: ([\w.]+)$", page.read_text(encoding="utf-8"), re.M)]


def test_the_api_reference_carries_no_provenance() -> None:
    """The docstrings the API pages show (module, public classes and functions)."""
    modules = api_modules()
    assert "nlp_isac.core.scenario" in modules and "nlp_isac.methods.api" in modules
    bad = []
    for name in modules:
        path = ROOT / (name.replace(".", "/") + ".py")
        if not path.is_file():   # a package: its __init__
            path = ROOT / name.replace(".", "/") / "__init__.py"
        assert path.is_file(), name
        tree = ast.parse(path.read_text(encoding="utf-8"))
        nodes = [tree] + [n for n in ast.walk(tree) if isinstance(
            n, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef)
            and not n.name.startswith("_")]
        for node in nodes:
            doc = ast.get_docstring(node) or ""
            bad += [f"{name}.{getattr(node, 'name', '')}: {p}" for p in provenance(doc)]
    assert not bad, "\n".join(bad)


# --------------------------------------------------------------------------- README
def test_the_quick_start_is_what_ci_runs() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 300
    section = text[text.index("## Quick start"):]
    section = section[:section.index("\n## ", 1)]
    commands = re.findall(r"```bash\n(.*?)\n```", section, re.S)
    assert commands[:2] == [
        "python3 -m venv .venv && .venv/bin/pip install -c constraints.txt -e '.[test]' "
        "&& .venv/bin/nlp-isac run --out results.h5",
        ".venv/bin/python -m pytest -q"]


# --------------------------------------------------------------------------- the site
def test_every_page_is_in_the_nav_and_every_nav_entry_is_a_page() -> None:
    config = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    nav = set(re.findall(r":\s+([\w/.-]+\.md)\s*$", config, re.M))
    pages = {p.relative_to(ROOT / "docs").as_posix() for p in (ROOT / "docs").rglob("*.md")}
    assert nav == pages


def _served_patterns() -> tuple[str, ...]:
    text = (ROOT / "scripts" / "mkdocs_hooks.py").read_text(encoding="utf-8")
    return ast.literal_eval(re.search(r"^SERVED = (\(.*?\))", text, re.M).group(1))


def test_data_links_of_the_pages_exist_and_are_served() -> None:
    """Links into data/ reach files that the mkdocs hook serves (`scripts/mkdocs_hooks.py`:
    the site holds data/ as it is, so a figure is the file its script wrote)."""
    import fnmatch
    import posixpath

    patterns = _served_patterns()
    seen = 0
    for page in (ROOT / "docs").rglob("*.md"):
        here = page.parent.relative_to(ROOT / "docs").as_posix()
        for target in re.findall(r"\]\(([^)#\s]+)", page.read_text(encoding="utf-8")):
            path = posixpath.normpath(posixpath.join(here, target))
            if not path.startswith("data/"):
                continue
            seen += 1
            assert (ROOT / path).is_file(), f"{rel(page)}: {target} is not in data/"
            assert any(fnmatch.fnmatch(path, "*" + pat[1:]) for pat in patterns), (
                f"{rel(page)}: {target} is not served (scripts/mkdocs_hooks.py SERVED)")
    assert seen > 10


def test_the_whole_command_table_is_the_bench_json() -> None:
    """The block ``e2e-table`` shows every case of ``data/bench_e2e.json`` but the random
    placements, with its wall time and outcome, and the placements' summary is the
    median, p95 and max of their times (hand-computed on a small report)."""
    import json

    import bench_e2e

    report = json.loads((ROOT / "data" / "bench_e2e.json").read_text(encoding="utf-8"))
    text = bench_e2e.markdown(report)
    for r in report["cases"]:
        if r["group"] != "random":
            assert bench_e2e._command(r) in text, r["id"]
            assert f"| {bench_e2e._cell(r['wall_s'])} |" in text, r["id"]
    rows = [{"group": "random", "wall_s": w, "status": "verified"} for w in (4.0, 1.0, 3.0, 2.0,
                                                                              10.0)]
    s = bench_e2e.summary(rows)
    assert s["median_s"] == 3.0 and s["max_s"] == 10.0 and s["runs"] == 5
    assert s["p95_s"] == pytest.approx(4.0 + 0.8 * 6.0)   # between the 4th and 5th of 5
    assert s["max_over_median"] == pytest.approx(10.0 / 3.0)
    kept = [{"id": "help", "wall_s": 0.2}, {"id": "N:192", "wall_s": 201.0}]
    bench_e2e._put(kept, {"id": "N:192", "wall_s": 30.0}, merge=True)   # --only N:192
    assert [r["id"] for r in kept] == ["help", "N:192"] and kept[0] == {"id": "help",
                                                                         "wall_s": 0.2}
    assert kept[1]["wall_s"] == 30.0 and "git_commit" in kept[1]["provenance"]
