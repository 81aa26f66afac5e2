"""benchmarks/ as a package (issue 31, item 3): every study imports as ``benchmarks.<study>`` and
has a ``main``; nothing in benchmarks/ edits ``sys.path``; ``import popgym`` still finds the
real package; every ``python -m benchmarks.<study>`` a README quotes names a study and only its
options; and the one grid runner writes the records the scripts of the branch point wrote."""

from __future__ import annotations

import ast
import json
import os
import pathlib
import re
import subprocess
import sys
import tarfile
from typing import Any

import pytest

from benchmarks import harness

ROOT = pathlib.Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"
STUDIES = sorted(p.stem for p in BENCHMARKS.glob("*.py") if p.stem != "__init__")
MAX_LINES = 600  # as for the package (tests/test_house.py)

# Imports every study in a fresh interpreter (its environment defaults stay out of this one)
# and prints, per study, its file and the help of its command line.
SURVEY = r"""
import contextlib, importlib, io, json, sys
import benchmarks.harness
heavy = sorted(m for m in ("jax", "torch") if m in sys.modules)
out = {"harness_imports": heavy, "studies": {}}
for name in sys.argv[1:]:
    module = importlib.import_module(f"benchmarks.{name}")
    main = getattr(module, "main", None)
    help_text = io.StringIO()
    if callable(main):
        with contextlib.redirect_stdout(help_text), contextlib.suppress(SystemExit):
            main(["--help"])
    out["studies"][name] = {"file": module.__file__, "main": callable(main),
                            "help": help_text.getvalue()}
out["bare"] = sorted(m for m in ("common", "speed", "memory_scores", "memory_capacity")
                     if m in sys.modules)
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def survey() -> dict[str, Any]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = subprocess.run([sys.executable, "-c", SURVEY, *STUDIES], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_every_study_imports_as_a_module_and_has_a_main(survey: dict[str, Any]) -> None:
    assert len(STUDIES) >= 20 and set(survey["studies"]) == set(STUDIES)
    for name, study in survey["studies"].items():
        assert study["main"], name
        assert pathlib.Path(study["file"]) == BENCHMARKS / f"{name}.py"
        assert study["help"].startswith("usage:"), name
    # No study is importable under its bare name, and the harness loads neither JAX nor torch.
    assert survey["bare"] == [] and survey["harness_imports"] == []


def _sys_path_uses(path: pathlib.Path) -> list[int]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return [
        node.lineno
        for node in ast.walk(tree)
        if isinstance(node, ast.Attribute) and node.attr == "path"
        and isinstance(node.value, ast.Name) and node.value.id == "sys"
    ]  # fmt: skip


def test_nothing_in_benchmarks_edits_sys_path() -> None:
    files = [p for p in BENCHMARKS.rglob("*.py") if "results" not in p.relative_to(ROOT).parts]
    assert BENCHMARKS / "harness" / "__init__.py" in files
    bad = {str(p.relative_to(ROOT)): lines for p in files if (lines := _sys_path_uses(p))}
    assert not bad, f"import through the package, not sys.path: {bad}"
    assert not _sys_path_uses(ROOT / "tools" / "mkdocs_hooks.py")
    assert not (ROOT / "tests" / "_bench.py").exists()


def test_benchmark_files_stay_small() -> None:
    sizes = {str(p.relative_to(ROOT)): len(p.read_text(encoding="utf-8").splitlines())
             for p in BENCHMARKS.rglob("*.py") if "results" not in p.parts}  # fmt: skip
    assert not {name: n for name, n in sizes.items() if n > MAX_LINES}, "split these by job"
    assert len([name for name in sizes if "/harness/" in name]) >= 10


def test_popgym_is_the_real_package() -> None:
    """benchmarks/popgym.py is ``benchmarks.popgym`` and shadows nothing."""
    popgym = pytest.importorskip("popgym")
    assert not pathlib.Path(popgym.__file__).resolve().is_relative_to(BENCHMARKS)
    assert hasattr(popgym, "envs")


DOCS = [ROOT / "README.md", BENCHMARKS / "README.md", *sorted((ROOT / "docs").glob("*.md")),
        *sorted((BENCHMARKS / "results").glob("*/README.md"))]  # fmt: skip
COMMAND = re.compile(r"python -m benchmarks\.(\w+)((?:(?!python -m benchmarks\.)[^`\n])*)")


def test_every_quoted_command_names_a_study_and_its_options(survey: dict[str, Any]) -> None:
    """Each ``python -m benchmarks.<study> ...`` in the READMEs and docs names a study, and every
    ``--option`` it gives is one that study's ``--help`` lists; no README quotes a study by its
    file path any more."""
    found, bad = 0, []
    for path in DOCS:
        text = path.read_text(encoding="utf-8")
        assert not re.search(r"python (\S+/)?benchmarks/\w+\.py", text), path
        for match in COMMAND.finditer(text):
            study, args = match.group(1), match.group(2)
            found += 1
            if study == "harness":
                known = "--worker"
            elif study in survey["studies"]:
                known = survey["studies"][study]["help"]
            else:
                bad.append(f"{path.relative_to(ROOT)}: no study {study!r}")
                continue
            for option in re.findall(r"(?<![\w-])--[a-z][\w-]*", args):
                if not re.search(rf"(?<![\w-]){re.escape(option)}(?![\w-])", known):
                    bad.append(f"{path.relative_to(ROOT)}: {study} has no {option}")
    assert found > 50 and not bad, bad


def test_recorded_script_commands_map_to_modules() -> None:
    old = "python benchmarks/long_memory.py --tasks A --seeds 1 + python benchmarks/memory.py"
    assert harness.module_command(old) == (
        "python -m benchmarks.long_memory --tasks A --seeds 1 + python -m benchmarks.memory"
    )
    assert harness.module_command("/usr/bin/time -v python benchmarks/popgym.py --quick") == (
        "/usr/bin/time -v python -m benchmarks.popgym --quick"
    )
    assert harness.module_command("python -m benchmarks.soak") == "python -m benchmarks.soak"
    assert harness.command_line("memory", ["--tiny"]) == "python -m benchmarks.memory --tiny"


# The commit benchmarks/ became a package at: its scripts are the reference of the grid runner.
BRANCH_POINT = "269f9b5"
# Fields that measure time or place, not what was learnt.
TIMING = {"wall_s", "build_s", "train_s", "eval_s", "elapsed_s", "load_average_after", "commit"}


def _without_timing(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _without_timing(v) for k, v in value.items() if k not in TIMING}
    if isinstance(value, list):
        return [_without_timing(v) for v in value]
    return value


def test_the_grid_runner_writes_the_records_the_scripts_wrote(tmp_path: pathlib.Path) -> None:
    """``long_memory --tiny --agents recurrent-ppo`` (seconds) through the branch point's
    ``benchmarks/long_memory.py`` script and through ``python -m benchmarks.long_memory``, both
    with this tree's ``r2i_agent``: the same records and the same plan, timings apart."""
    pytest.importorskip("sb3_contrib")
    try:
        archive = subprocess.run(["git", "archive", "--format=tar", BRANCH_POINT, "benchmarks"],
                                 cwd=ROOT, capture_output=True, check=True).stdout  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        pytest.skip(f"{BRANCH_POINT} is not in this clone's history")
    old_tree = tmp_path / "old"
    old_tree.mkdir()
    tar_path = tmp_path / "old.tar"
    tar_path.write_bytes(archive)
    with tarfile.open(tar_path) as tar:
        tar.extractall(old_tree, filter="data")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    args = ["--tiny", "--agents", "recurrent-ppo", "--out"]
    runs = {
        "old": ([sys.executable, str(old_tree / "benchmarks" / "long_memory.py")], old_tree),
        "new": ([sys.executable, "-m", "benchmarks.long_memory"], ROOT),
    }
    results = {}
    for side, (cmd, cwd) in runs.items():
        out = tmp_path / f"{side}_out"
        done = subprocess.run([*cmd, *args, str(out)], cwd=cwd, env=env, capture_output=True,
                              text=True, timeout=600)  # fmt: skip
        assert done.returncode == 0, done.stderr[-3000:]
        results[side] = json.loads((out / "long_memory.json").read_text())
    old, new = results["old"], results["new"]
    assert new["command"].startswith("python -m benchmarks.long_memory --tiny")
    (record,) = new["records"]
    assert record["agent"] == "recurrent-ppo" and len(record["curve"]) == 2
    assert _without_timing(new["records"]) == _without_timing(old["records"])
    same = ("benchmark", "mode", "torch_threads", "budget", "agents", "targets", "paper_loss")
    assert {k: new[k] for k in same} == {k: old[k] for k in same}
