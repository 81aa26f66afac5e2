"""``--baseline REV``: another commit of this repository, installed apart for its own workers.

:func:`install_revision` checks the commit out (``git archive``) and installs it into a folder
of its own; :func:`worker_env` is the environment under which a process imports that copy's
``r2i_agent`` (or, without a site folder, this tree's), and this tree's ``benchmarks``.
"""

from __future__ import annotations

import contextlib
import io
import os
import pathlib
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Iterator
from typing import Any

from .machine import ROOT, git


def worker_env(site: str | os.PathLike[str] | None) -> dict[str, str]:
    """The environment of a worker process: ``PYTHONPATH`` is ``site`` (when given), then the
    repository's root, so that the worker imports ``site``'s ``r2i_agent`` (``PYTHONPATH``
    precedes the editable install's finder, which ``sys.meta_path`` consults after the path) or,
    without one, this tree's, and this tree's ``benchmarks`` either way. Its working folder must
    lie outside the repository, whose root would otherwise come first."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([*([str(site)] if site is not None else []), str(ROOT)])
    env.setdefault("JAX_PLATFORMS", "cpu")
    return env


def module_file(site: str | os.PathLike[str] | None, cwd: str | os.PathLike[str]) -> str:
    """``r2i_agent.__file__`` as a worker with ``site`` (None: this tree) imports it."""
    code = "import r2i_agent; print(r2i_agent.__file__)"
    cmd = [sys.executable, "-c", code]
    done = subprocess.run(cmd, cwd=cwd, env=worker_env(site), capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"importing r2i_agent failed:\n{done.stderr[-2000:]}")
    return done.stdout.strip().splitlines()[-1]


def install_revision(rev: str, root: str | os.PathLike[str]) -> dict[str, Any]:
    """Check ``rev`` out into ``root/src`` and install it apart into ``root/site``.

    ``git archive`` of the commit (no worktree is registered in the shared repository), then
    ``pip install --no-deps --no-build-isolation --target root/site`` (not editable: commits
    before issue 31 mapped top-level envs/ and wrappers/ folders into ``r2i_agent``, so a plain
    ``PYTHONPATH`` to their checkout would not import). A worker under :func:`worker_env` of the
    site, with its working folder outside the repository, imports that copy; the returned
    ``module_file`` is checked to lie under ``site``.
    """
    root = pathlib.Path(root)
    t0 = time.perf_counter()
    commit = git("rev-parse", "--verify", f"{rev}^{{commit}}")
    src, site = root / "src", root / "site"
    src.mkdir(parents=True)
    archive = subprocess.run(["git", "archive", "--format=tar", commit], cwd=ROOT,
                             capture_output=True, check=True).stdout  # fmt: skip
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(src, filter="data")
    cmd = [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
           "--no-build-isolation", "--no-compile", "--target", str(site), str(src)]  # fmt: skip
    done = subprocess.run(cmd, cwd=root, capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"pip install of {rev} ({commit}) failed:\n{done.stderr[-3000:]}")
    found = module_file(site, root)
    if not pathlib.Path(found).resolve().is_relative_to(site.resolve()):
        raise RuntimeError(f"a worker with PYTHONPATH={site} imports {found}, not the copy")
    return {"rev": rev, "commit": commit, "site": str(site), "module_file": found,
            "install_s": time.perf_counter() - t0}  # fmt: skip


@contextlib.contextmanager
def installed_revision(rev: str) -> Iterator[dict[str, Any]]:
    """:func:`install_revision` into a temporary folder, removed afterwards."""
    with tempfile.TemporaryDirectory(prefix="r2i-baseline-") as tmp:
        yield install_revision(rev, tmp)
