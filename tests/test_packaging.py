"""Packaging: a built wheel installs and imports as ``r2i_agent`` only; the editable install too.

Issue 2, item 1 and issue 31, item 2: the package is laid out as it is imported. ``envs`` and
``wrappers`` are folders of ``r2i_agent/`` (no setuptools ``package-dir`` mapping), never the
generic top-level names ``envs`` / ``wrappers``, and both editable and wheel installs work.

The wheel is built from a copy of the source tree in a temporary folder (so nothing is written
into the repository while others run tests) and installed with ``--no-deps`` into a fresh venv
created with ``--system-site-packages``, so the dependencies come from this interpreter.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
SETUPTOOLS_CFG = PYPROJECT["tool"]["setuptools"]
# Laid out as imported: every package's sources sit at its dotted path under the repository.
PACKAGE_DIR: dict[str, str] = {"r2i_agent": "r2i_agent"}
PACKAGES: list[str] = SETUPTOOLS_CFG["packages"]
IGNORED = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", ".*")

# Run inside the venv, from a folder outside the repository.
CHECK_SCRIPT = r"""
import importlib, json, pkgutil, sys, sysconfig
import r2i_agent, r2i_agent.envs, r2i_agent.wrappers
import gymnasium as gym

files = {m: sys.modules[m].__file__ for m in ("r2i_agent", "r2i_agent.envs", "r2i_agent.wrappers")}
for pkg in (r2i_agent.envs, r2i_agent.wrappers):
    for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
        files[info.name] = importlib.import_module(info.name).__file__

generic = {}
for name in ("envs", "wrappers"):
    try:
        importlib.import_module(name)
        generic[name] = sys.modules[name].__file__
    except ModuleNotFoundError:
        generic[name] = None

env = gym.make("r2i/RepeatPrevious-Easy-v0")
obs, _ = env.reset(seed=0)
assert env.observation_space.contains(obs)
obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
assert env.observation_space.contains(obs)
ids = r2i_agent.bundled_ids()
missing = [i for i in ids if i not in gym.registry]
for i in ids:  # builds every env, importing each entry-point module
    gym.make(i).reset(seed=0)
for name, module in list(sys.modules.items()):  # nothing may leak in from the repository
    if name == "r2i_agent" or name.startswith("r2i_agent."):
        files.setdefault(name, getattr(module, "__file__", None))
print(json.dumps({
    "files": files,
    "generic": generic,
    "purelib": sysconfig.get_paths()["purelib"],
    "made": env.spec.id,
    "n_ids": len(ids),
    "missing": missing,
    "version": r2i_agent.__version__,
}))
"""


def _clean_env() -> dict[str, str]:
    """This process's environment without anything that would put the repo on ``sys.path``."""
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}


def _run(cmd: list[str], cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(
        cmd, cwd=cwd, env=_clean_env(), capture_output=True, text=True, timeout=timeout
    )
    assert proc.returncode == 0, (
        f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    )
    return proc


def _expected_wheel_files() -> set[str]:
    """Every ``.py`` file of every package in the source tree, at its path inside the wheel."""
    expected: set[str] = set()
    for package in sorted(_source_packages() | set(PACKAGES)):
        top = package.split(".")[0]
        # the longest package-dir prefix decides where the package's sources live
        prefix = max(
            (p for p in PACKAGE_DIR if package == p or package.startswith(p + ".")), key=len
        )
        rest = package[len(prefix) :].lstrip(".").split(".") if package != prefix else []
        src = REPO / PACKAGE_DIR[prefix] / Path(*rest)
        assert (src / "__init__.py").is_file(), f"{package}: no {src}/__init__.py"
        assert top == "r2i_agent", f"{package} is not under r2i_agent"
        for py in src.glob("*.py"):
            expected.add("/".join([*package.split("."), py.name]))
    return expected


def _source_packages() -> set[str]:
    """Every folder with an ``__init__.py`` under a mapped folder, as a dotted package name."""
    found: set[str] = set()
    for package, folder in PACKAGE_DIR.items():
        root = REPO / folder
        for init in root.rglob("__init__.py"):
            rel = init.parent.relative_to(root)
            if any(part.startswith((".", "__")) for part in rel.parts):
                continue
            found.add(".".join([package, *rel.parts]) if rel.parts else package)
    return found


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A wheel built with ``python -m build --wheel --no-isolation`` from a copy of the repo."""
    if importlib.util.find_spec("build") is None:
        pytest.skip("the `build` package is not installed (it comes with the dev extra)")
    if importlib.util.find_spec("setuptools") is None:
        pytest.skip("setuptools is not installed, so a --no-isolation build is impossible")
    tmp = tmp_path_factory.mktemp("wheel")
    src, out = tmp / "src", tmp / "dist"
    src.mkdir()
    for item in REPO.iterdir():  # the top-level files (pyproject.toml, README.md, ...)
        if item.is_file() and not item.name.startswith("."):
            shutil.copy2(item, src / item.name)
    for folder in sorted(set(PACKAGE_DIR.values())):
        shutil.copytree(REPO / folder, src / folder, ignore=IGNORED)
    # --skip-dependency-check: the build-system requirements are for isolated builds; here the
    # interpreter's own setuptools builds (setuptools >= 70.1 needs no separate `wheel`).
    _run(
        [sys.executable, "-m", "build", "--wheel", "--no-isolation", "--skip-dependency-check"]
        + ["--outdir", str(out), str(src)],
        cwd=tmp,
        timeout=180,
    )
    wheels = list(out.glob("*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


def test_declared_packages_match_the_source_tree() -> None:
    assert set(PACKAGES) == _source_packages(), "[tool.setuptools] packages is out of date"
    assert "package-dir" not in SETUPTOOLS_CFG, "the package folder is its import path"
    assert not (REPO / "envs").exists() and not (REPO / "wrappers").exists()


def test_wheel_contents(wheel: Path) -> None:
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        dist_info = next(n.split("/")[0] for n in names if n.endswith(".dist-info/METADATA"))
        metadata = zf.read(f"{dist_info}/METADATA").decode()
        entry_points = zf.read(f"{dist_info}/entry_points.txt").decode()
    assert wheel.name.startswith("r2i_agent-0.1.0-py3-none-any")
    assert {n.split("/")[0] for n in names} == {"r2i_agent", dist_info}
    missing = _expected_wheel_files() - names
    assert not missing, f"missing from the wheel: {sorted(missing)}"
    assert not [n for n in names if n.startswith(("envs/", "wrappers/", "tests/"))]
    assert "Name: r2i-agent" in metadata
    assert "Requires-Python: >=3.11" in metadata
    for extra in ("maze", "dmc", "pettingzoo", "ref", "dev"):
        assert f"Provides-Extra: {extra}" in metadata
    for dep in ("gymnasium", "jax", "flax", "optax", "numpy", "stable-baselines3"):
        assert f"Requires-Dist: {dep}" in metadata
    assert "r2i = r2i_agent.cli:main" in entry_points


@pytest.fixture(scope="module")
def wheel_venv(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh ``--system-site-packages`` venv with the wheel installed (``--no-deps``)."""
    if importlib.util.find_spec("venv") is None:
        pytest.skip("the venv module is not available in this Python")
    root = tmp_path_factory.mktemp("venv")
    venv_dir = root / "venv"
    _run(
        [sys.executable, "-m", "venv", "--without-pip", "--system-site-packages", str(venv_dir)],
        root,
    )
    python = venv_dir / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    purelib = Path(
        _run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], root
        ).stdout.strip()
    )
    if sys.prefix != sys.base_prefix:
        # This interpreter is itself a venv: --system-site-packages would expose the *base*
        # interpreter's packages, not ours. Chain our site-packages so the deps are present.
        ours = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
        lines = [f"import site; site.addsitedir({p!r})" for p in sorted(ours)]
        (purelib / "_r2i_test_outer_site.pth").write_text("\n".join(lines) + "\n")
    # pip comes from the system site-packages. --ignore-installed: the editable r2i-agent of
    # this interpreter is visible from the venv; install beside it, never uninstall it.
    _run(
        [str(python), "-m", "pip", "install", "--no-deps", "--no-index", "--ignore-installed"]
        + ["--disable-pip-version-check", "--no-compile", str(wheel)],
        root,
        timeout=180,
    )
    return python


def _inside(path: str | None, folder: Path) -> bool:
    return path is not None and Path(path).resolve().is_relative_to(folder.resolve())


def test_wheel_installs_and_imports_outside_the_repo(wheel_venv: Path, tmp_path: Path) -> None:
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    proc = _run([str(wheel_venv), "-c", CHECK_SCRIPT], elsewhere)
    report: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    purelib = Path(report["purelib"])
    assert _inside(str(purelib), wheel_venv.parent.parent), purelib

    files: dict[str, str] = report["files"]
    assert Path(files["r2i_agent.envs"]) == purelib / "r2i_agent" / "envs" / "__init__.py"
    assert Path(files["r2i_agent.wrappers"]) == purelib / "r2i_agent" / "wrappers" / "__init__.py"
    for module, file in files.items():
        assert _inside(file, purelib), f"{module} imported from {file}, not the venv"
        assert not _inside(file, REPO), f"{module} imported from the repository: {file}"
    for package in sorted(_source_packages() | set(PACKAGES)):
        if package.startswith(("r2i_agent.envs", "r2i_agent.wrappers")):
            assert package in files, f"{package} is not importable from the wheel"

    assert report["generic"] == {"envs": None, "wrappers": None}, report["generic"]
    assert report["made"] == "r2i/RepeatPrevious-Easy-v0"
    assert report["n_ids"] >= 88 and report["missing"] == []
    assert report["version"] == PYPROJECT["project"]["version"]


def test_editable_install_maps_to_the_repo(tmp_path: Path) -> None:
    # Ask a fresh interpreter outside the repo: in this process the repo's own
    # r2i_agent.egg-info (on sys.path through the rootdir) would shadow the installed metadata.
    probe = (
        "import importlib.metadata as md, json\n"
        "try:\n"
        "    text = md.distribution('r2i-agent').read_text('direct_url.json')\n"
        "except md.PackageNotFoundError:\n"
        "    text = None\n"
        "print(json.dumps(text))\n"
    )
    text = json.loads(_run([sys.executable, "-c", probe], tmp_path).stdout.strip())
    if text is None:
        pytest.skip('r2i-agent is not installed (run `pip install -e ".[dev]"`)')
    direct_url = json.loads(text or "{}")
    if not direct_url.get("dir_info", {}).get("editable"):
        pytest.skip("r2i-agent is installed, but not as an editable install")
    installed_from = Path(direct_url["url"].removeprefix("file://")).resolve()
    if installed_from != REPO.resolve():
        pytest.skip(f"the editable install points at another checkout, {installed_from}")
    code = (
        "import importlib, json, r2i_agent, r2i_agent.envs, r2i_agent.wrappers\n"
        "generic = {}\n"
        "for name in ('envs', 'wrappers'):\n"
        "    try:\n"
        "        generic[name] = importlib.import_module(name).__file__\n"
        "    except ModuleNotFoundError:\n"
        "        generic[name] = None\n"
        "print(json.dumps({'pkg': r2i_agent.__file__, 'envs': r2i_agent.envs.__file__,\n"
        "    'wrappers': r2i_agent.wrappers.__file__, 'generic': generic}))\n"
    )
    report = json.loads(_run([sys.executable, "-c", code], tmp_path).stdout.strip())
    assert Path(report["pkg"]).resolve() == REPO / "r2i_agent" / "__init__.py"
    assert Path(report["envs"]).resolve() == REPO / "r2i_agent" / "envs" / "__init__.py"
    assert Path(report["wrappers"]).resolve() == REPO / "r2i_agent" / "wrappers" / "__init__.py"
    assert report["generic"] == {"envs": None, "wrappers": None}, report["generic"]
