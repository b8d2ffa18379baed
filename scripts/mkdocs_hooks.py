"""mkdocs hook: serve the figures and data files of ``data/`` under ``data/`` of the site.

The study pages show the figures the scripts write next to their data (``data/*.png``,
``data/figures/*.png``) and link the data files their numbers come from; mkdocs serves only
files under ``docs_dir``, so this hook adds them to the site as they are, without a copy in
the repository. ``mkdocs build --strict`` then checks every such link like any other.
Imports nothing but mkdocs.
"""

from __future__ import annotations

from pathlib import Path

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[1]
#: What the site serves from data/ (not the scripts' .md outputs: the pages hold the text).
SERVED = ("*.png", "*.json", "*.h5", "*.toml")


def on_files(files: Files, config: dict) -> Files:
    for pattern in SERVED:
        for path in sorted((ROOT / "data").rglob(pattern)):
            files.append(File(path.relative_to(ROOT).as_posix(), str(ROOT),
                              config["site_dir"], config["use_directory_urls"]))
    return files
