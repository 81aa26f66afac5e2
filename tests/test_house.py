"""House rules of the source tree (issue 31): the layout, citations and module sizes.

The import layers themselves are import-linter contracts in ``pyproject.toml``, run by
``lint-imports`` in ``.ci/run``; here the contract that names the core's modules is checked to
name all of them, so a new module cannot slip past it.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "r2i_agent"
MAX_LINES = 600

# Documents that live outside this repository: a reader of the package cannot follow them.
OUTSIDE = re.compile(
    r"shared/reference|api_contract|r2i_spec|env_specs|style_anchors|design\.md"
    r"|\b[Ss]pec §|contract §"
)


def _sources() -> list[Path]:
    folders = [PACKAGE, ROOT / "benchmarks", ROOT / "tests", ROOT / "tools", ROOT / "docs"]
    found = [ROOT / "README.md", ROOT / "pyproject.toml"]
    for folder in folders:
        for path in folder.rglob("*"):
            if "results" in path.relative_to(ROOT).parts[:2]:
                continue  # recorded results, not prose
            if path.suffix in (".py", ".md") and path != Path(__file__):
                found.append(path)
    return found


def test_nothing_cites_documents_outside_the_repository() -> None:
    bad = []
    for path in _sources():
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if OUTSIDE.search(line):
                bad.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()[:90]}")
    assert not bad, "cite the paper, the official code or this repository's docs:\n" + "\n".join(
        bad
    )


def test_the_outside_pattern_catches_what_it_is_for() -> None:
    for text in ("see ``shared/reference/env_specs.md`` §2", "(spec §3.6)", "Spec §1.5: x"):
        assert OUTSIDE.search(text), text
    for text in ("paper §3.1", "official ``ssm/mimo.py``", "issue 31 §2"):
        assert not OUTSIDE.search(text), text


def test_no_library_module_is_over_the_size_limit() -> None:
    sizes = {
        str(path.relative_to(ROOT)): len(path.read_text(encoding="utf-8").splitlines())
        for path in PACKAGE.rglob("*.py")
    }
    over = {name: n for name, n in sizes.items() if n > MAX_LINES}
    assert not over, f"split these modules (limit {MAX_LINES} lines): {over}"


def test_the_package_is_laid_out_as_it_is_imported() -> None:
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert "package-dir" not in setuptools
    for name in ("envs", "wrappers"):
        assert (PACKAGE / name / "__init__.py").is_file()
        assert not (ROOT / name).exists(), f"{name}/ belongs inside r2i_agent/"


def test_the_core_contract_names_every_core_module() -> None:
    contracts = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"][
        "contracts"
    ]
    (independent,) = [c for c in contracts if c["name"].startswith("envs and wrappers")]
    assert independent["source_modules"] == ["r2i_agent.envs", "r2i_agent.wrappers"]
    modules = {f"r2i_agent.{p.stem}" for p in PACKAGE.glob("*.py") if p.stem != "__init__"}
    packages = {f"r2i_agent.{p.parent.name}" for p in PACKAGE.glob("*/__init__.py")}
    core = modules | (packages - {"r2i_agent.envs", "r2i_agent.wrappers"})
    assert set(independent["forbidden_modules"]) == core
    (layers,) = [c for c in contracts if c["type"] == "layers"]
    chain = ["train", "agent", "actor_critic", "world_model", "sequence", "ssm"]
    assert [layer.split(".")[-1] for layer in layers["layers"][-len(chain) :]] == chain
    assert layers["layers"][0] == "r2i_agent.cli | r2i_agent.zoo"  # the two command lines
