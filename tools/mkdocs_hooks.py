"""MkDocs hooks (``hooks:`` in mkdocs.yml): one source of truth for the docs.

* Each study's ``benchmarks/results/<study>/README.md`` becomes the page
  ``benchmarks/<study>/README.md`` (served as ``benchmarks/<study>/``), and its plots (also
  under ``history/``) go beside it, so the README's relative image links work unchanged; the
  "Benchmarks" section of the nav lists them all (``generated.studies()``).
* ``<!-- readme:NAME -->`` on a docs page is replaced by the content of README.md's block
  ``NAME`` (``<!-- NAME:start -->`` ... ``<!-- NAME:end -->``): the status table, the presets.
  Links in it that point into ``benchmarks/results/<study>/`` are rewritten to the study pages.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

# MkDocs loads this file with its own folder first on the path, so its neighbour imports by name.
import generated
from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"

INCLUDE = re.compile(r"^<!-- readme:([\w-]+) -->$", re.M)  # on a line of its own
RESULT_LINK = re.compile(r"\]\(benchmarks/results/([\w-]+)/README\.md\)")


def on_config(config: Any) -> Any:
    """The "Benchmarks" section of the nav: its index page, then every study's page."""
    for item in config["nav"]:
        if isinstance(item, dict) and "Benchmarks" in item:
            pages = [f"benchmarks/{study}/README.md" for study in generated.studies()]
            item["Benchmarks"] = ["benchmarks.md", *pages]
    return config


def on_files(files: Files, config: Any) -> Files:
    for path in sorted(RESULTS.rglob("*")):
        if path.is_file() and (path.name == "README.md" or path.suffix == ".png"):
            uri = "benchmarks/" + path.relative_to(RESULTS).as_posix()
            files.append(File.generated(config, uri, abs_src_path=str(path)))
    return files


def on_page_markdown(markdown: str, page: Any, config: Any, files: Files) -> str:
    if not INCLUDE.search(markdown):
        return markdown
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    depth = page.file.src_uri.count("/")
    up = "../" * depth

    def include(match: re.Match[str]) -> str:
        block = generated.read_block(readme, match.group(1))
        return RESULT_LINK.sub(lambda m: f"]({up}benchmarks/{m.group(1)}/README.md)", block)

    return INCLUDE.sub(include, markdown)
