"""One set of command-line conventions: shared flags, hidden old spellings, the README's
synopsis equal to ``--help``, ``--json``, ``python -m nlp_isac``."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from nlp_isac.cli import app
from nlp_isac.core.scenario import Scenario
from nlp_isac.io import results_file

ROOT = Path(__file__).resolve().parents[1]
TINY = Scenario(slots=6)


def subparsers() -> dict:
    parser = app.build_parser()
    action = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return action.choices


def test_readme_synopsis_is_exactly_help(capsys: pytest.CaptureFixture) -> None:
    for page in ("README.md", "docs/cli.md"):
        text = (ROOT / page).read_text(encoding="utf-8")
        block = re.search(r"<!-- synopsis:begin \(nlp-isac COMMAND --help\) -->\n```text\n"
                          r"(.*?)\n```\n<!-- synopsis:end -->", text, re.S)
        assert block, f"{page} lacks the synopsis block"
        assert block.group(1) == app.synopsis(), (
            f"{page}'s synopsis is stale; rewrite it with "
            "python scripts/docs_blocks.py --write synopsis")
    for name in app.COMMANDS:  # and it is what --help prints
        assert app.main([name, "--help"]) == 0
        out = capsys.readouterr().out
        usage = next(u for u in app.synopsis().split("usage: ")[1:]
                     if u.startswith(f"nlp-isac {name} "))
        assert out.startswith("usage: " + usage.rstrip("\n")), name


def test_same_flags_on_every_subcommand() -> None:
    subs = subparsers()

    def flags(name: str) -> set[str]:
        return {o for a in subs[name]._actions for o in a.option_strings}

    for name in ("run", "compare", "figures", "sweep", "reproduce", "export"):
        assert {"-q", "--quiet", "-v", "--verbose", "--out"} <= flags(name), name
    for name in ("run", "compare", "sweep", "reproduce"):
        assert {"--scenario", "--schemes", "--options"} <= flags(name), name
    for name in ("compare", "sweep", "reproduce"):
        assert "--workers" in flags(name), name
    for name in ("run", "sweep", "reproduce"):
        assert "--method" in flags(name), name
    assert "--methods" in flags("compare")
    assert {"--json"} <= flags("run") & flags("compare")


@pytest.mark.parametrize("argv, dest, value", [
    (["sweep", "--out", "s.h5", "--no-progress"], "quiet", True),
    (["sweep", "--out", "s.h5", "-q"], "quiet", True),
    (["reproduce", "--out", "d", "--no-progress"], "quiet", True),
    (["compare", "--jobs", "2"], "workers", 2),
    (["compare", "--method", "ao"], "methods", "ao"),
    (["run", "--methods", "ao_ipopt"], "method", "ao_ipopt"),
    (["export", "--results", "r.h5", "--csv", "dir"], "out", Path("dir")),
    (["run", "-vv"], "verbose", 2),
])
def test_old_spellings_are_hidden_aliases(argv: list[str], dest: str, value: object,
                                          capsys: pytest.CaptureFixture) -> None:
    args = app.build_parser().parse_args(argv)
    assert getattr(args, dest) == value
    assert app.main([argv[0], "--help"]) == 0
    helptext = capsys.readouterr().out
    for old in ("--no-progress", "--jobs", "--csv"):
        assert old not in helptext
    if argv[0] == "run":
        assert "--methods" not in helptext


def test_run_and_compare_json(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY.to_toml(), encoding="utf-8")
    out = tmp_path / "r.h5"
    code = app.main(["run", "--scenario", str(toml), "--schemes", "straight_flight",
                     "--out", str(out), "--json"])
    captured = capsys.readouterr()
    doc = json.loads(captured.out)  # stdout is one JSON document, nothing else
    assert code == 0 and doc["command"] == "run" and doc["all_verified"] is True
    _, stored = results_file.read_results(out)
    (row,) = doc["results"]
    r = stored[("straight_flight", "ao")]
    assert row["scheme"] == "straight_flight" and row["method"] == "ao"
    assert row["avg_secrecy_rate_bps_hz"] == r.objective and row["verified"] is True
    assert row["status"] == str(r.status) and row["iterations"] == r.iterations

    out2 = tmp_path / "c.h5"
    code = app.main(["compare", "--scenario", str(toml), "--schemes", "straight_flight",
                     "--methods", "ao", "--out", str(out2), "--json", "-q"])
    doc = json.loads(capsys.readouterr().out)
    assert code == 0 and doc["command"] == "compare"
    assert set(doc["method_wall_time_s"]) == {"ao"}
    (row,) = doc["results"]
    assert row["gain_vs_ao"] == 0.0 and row["avg_secrecy_rate_bps_hz"] == r.objective


def test_python_dash_m(tmp_path: Path) -> None:
    p = subprocess.run([sys.executable, "-m", "nlp_isac", "options", "ao"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith("ao: ") and "max_outer" in p.stdout
    p = subprocess.run([sys.executable, "-m", "nlp_isac", "run", "--method", "aoo"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120,
                       env={"PYTHONPATH": str(ROOT), "PATH": ""})
    assert p.returncode == 2 and "did you mean 'ao'" in p.stderr
