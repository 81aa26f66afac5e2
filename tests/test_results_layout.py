"""benchmarks/results/ is kept in order: one folder per study, each with a README.md that gives
the question, the command, the commit and the verdict; short file names (variant keys, the
overrides recorded inside the JSON); superseded runs only under a study's history/."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

RESULTS = ROOT / "benchmarks" / "results"
STUDIES = sorted(
    p for p in RESULTS.iterdir() if p.is_dir() and any(p.iterdir())
)  # git has no empty dirs
HEADINGS = ("**Question.**", "**Command.**", "**Commit.**", "**Verdict.**")


def test_results_hold_only_study_folders() -> None:
    assert STUDIES, "no study folders"
    loose = [p.name for p in RESULTS.iterdir() if not p.is_dir()]
    assert not loose, f"results belong in a study's folder: {loose}"
    for study in STUDIES:
        assert (ROOT / "benchmarks" / f"{study.name}.py").is_file(), f"{study.name}: no study"


@pytest.mark.parametrize("study", STUDIES, ids=lambda p: p.name)
def test_every_study_has_a_readme_with_question_command_commit_verdict(study) -> None:
    readme = (study / "README.md").read_text(encoding="utf-8")
    assert readme.startswith(f"# {study.name}: ")
    for heading in HEADINGS:
        assert heading in readme, f"{study.name}/README.md lacks {heading}"
    for path in study.rglob("*"):
        if path.is_dir():
            assert path.name == "history", f"only history/ may sit inside a study: {path}"
            continue
        assert len(path.name) <= 40, f"use a short key and record the overrides inside: {path}"
    plots = [p.relative_to(study).as_posix() for p in study.glob("*.png")]
    assert any(f"]({plot})" in readme for plot in plots), f"{study.name}/README.md shows no plot"


def test_variant_files_record_their_overrides() -> None:
    """A keyed variant's overrides are inside its JSON (core_curve: ``overrides``;
    memory_diagnosis: each result's ``overrides``)."""
    for path in (RESULTS / "core_curve").glob("*.json"):
        assert isinstance(json.loads(path.read_text())["overrides"], dict), path
    for path in (RESULTS / "memory_diagnosis").glob("*.json"):
        for result in json.loads(path.read_text())["results"]:
            assert isinstance(result["overrides"], dict), path
