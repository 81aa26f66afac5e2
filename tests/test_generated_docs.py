"""The generated parts of README.md and the docs match their sources (``tools/generated.py``):
the README's "what works, on what hardware" table and the docs' environments table."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tool(name: str) -> ModuleType:
    """``tools/<name>.py``, loaded as a module."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


GENERATED = _tool("generated")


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


FIGURES = _tool("figures")


@pytest.mark.parametrize("path", FIGURES.documents(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_figure_is_read_from_its_json_and_none_is_typed_by_hand(path: Path) -> None:
    """Issue 31, item 4: a number in the docs, the README or a results README's verdict is a
    generated block or a figure, and each figure still says what its JSON says."""
    assert not FIGURES.stale([path]), "rewrite: python tools/figures.py"
    assert not FIGURES.unsourced(path), "make each a figure (tools/figures.py) or a block"


def test_a_figure_is_rewritten_from_its_json() -> None:
    record = FIGURES.load("construction/construction.json")
    cold = FIGURES.pick(record.records, requested_preset="cpu", repeat=0, cache="cold")
    expr = 'pick(d.records, requested_preset="cpu", repeat=0, cache="cold").construct_s'
    text = f"built in <!-- fig construction/construction.json: {expr} :: .2f -->99<!-- /fig --> s"
    assert FIGURES.refresh(text) == text.replace("-->99<", f"-->{cold['construct_s']:.2f}<")
    with pytest.raises(LookupError, match="records match"):
        FIGURES.pick(record.records, cache="cold")  # several match: not one figure


def test_hand_typed_measurements_are_found_outside_code_links_and_figures(
    tmp_path: Path,
) -> None:
    docs = ROOT / "docs"
    page = docs / "_figures_probe.md"
    page.write_text(
        "A step takes 1.5 s, 3.2x the GRU's, 40 % of the time.\n"
        "Shapes are not ratios: 4 x 256, 64x64 frames; `12 s` in code; [a link](r/1.5x.md);\n"
        "a figure <!-- fig construction/construction.json: d.target_s :: .0f -->15<!-- /fig -->"
        " s.\n",
        encoding="utf-8",
    )
    try:
        found = [hit.rsplit(": ", 1)[1] for hit in FIGURES.unsourced(page)]
    finally:
        page.unlink()
    assert found == ["1.5 s", "3.2x", "40 %"]
    study = FIGURES.RESULTS / "_probe"
    study.mkdir()
    try:
        (study / "README.md").write_text(
            "| table | 0.75 |\n\n**Verdict.** Balanced accuracy 0.97,\nthen 0.5 on Hard.\n\n"
            "After the verdict 0.33 is free.\n",
            encoding="utf-8",
        )
        found = [hit.rsplit(": ", 1)[1] for hit in FIGURES.unsourced(study / "README.md")]
    finally:
        (study / "README.md").unlink()
        study.rmdir()
    assert found == ["0.97", "0.5"]  # the verdict's decimals, over its two lines; not the rest
