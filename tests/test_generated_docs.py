"""The generated parts of README.md and the docs match their sources (``tools/generated.py``):
the README's "what works, on what hardware" table and the docs' environments table."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _generated() -> ModuleType:
    spec = importlib.util.spec_from_file_location("generated", ROOT / "tools" / "generated.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


GENERATED = _generated()


@pytest.mark.parametrize("name", [name for _, name, _ in GENERATED.BLOCKS])
def test_generated_block_is_up_to_date(name: str) -> None:
    assert not GENERATED.stale_blocks(only=name), "regenerate: python tools/generated.py"


def test_blocks_are_replaced_between_their_markers() -> None:
    text = "a\n<!-- x:start -->\nold\n<!-- x:end -->\nb\n"
    new = GENERATED.replace_block(text, "x", "new\nlines")
    assert new == "a\n<!-- x:start -->\nnew\nlines\n<!-- x:end -->\nb\n"
    assert GENERATED.read_block(new, "x") == "new\nlines\n"
    with pytest.raises(KeyError):
        GENERATED.read_block(text, "y")


def test_readme_is_a_front_door() -> None:
    """Under about 150 lines with the presets block filled in; the install, main-job and test
    commands; the markers the presets table is generated between."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(readme.splitlines()) <= 150 + 5
    for command in (
        'python -m pip install -e ".[dev]"',
        "r2i train MemoryLength-10",
        "python -m pytest",
    ):
        assert command in readme, command
    assert "## Paper presets" in readme
    assert "<!-- presets:start -->" in readme and "<!-- presets:end -->" in readme


def test_status_table_counts_the_committed_records() -> None:
    """The table is read from the JSON, not typed: R2I's MemoryLength-100 cell says how many of
    the committed seeds succeeded."""
    import json

    records = json.loads((ROOT / "benchmarks/results/memory/memory.json").read_text())["records"]
    runs = [r for r in records if r["agent"] == "r2i" and r["task"] == "MemoryLength-100"]
    won = sum(bool(r["success"]) for r in runs)
    row = next(
        line for line in GENERATED.status_table().splitlines() if "| MemoryLength-100 |" in line
    )
    assert f"R2I {won}/{len(runs)}" in row
