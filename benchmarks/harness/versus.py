"""The one side-by-side runner: a study that measures this tree against another commit.

``throughput``, ``predict_latency``, ``compile_time`` and ``speed --baseline`` share one
shell::

    with harness.SideBySide("throughput", out, header, baseline, plot, command) as run:
        sides = run.compare(task, repeats, request)   # persistent workers, ABBA
        ...                                           # the study's own records
        run.save()

:class:`SideBySide` writes the JSON header (the study, its command, the time, the commit, the
machine and its load, then the study's own fields, ``"partial": true``), installs
``--baseline REV`` apart (:func:`~benchmarks.harness.baseline.installed_revision`; its commit
goes to ``result["baseline"]``), gives the study :meth:`SideBySide.compare` (the task in a worker
of each version, taking turns; in this process alone when there is no baseline) and
:meth:`SideBySide.child` (one fresh process of a version, for cold starts), and on leaving
writes the finished JSON (wall time, the load at the end, ``"partial": false``) and the plot.
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from .baseline import installed_revision, worker_env
from .machine import code_version, load_average, machine_info
from .output import write_json
from .worker import compare_versions, in_process, turn_order


class SideBySide:
    """One run of a study that compares this tree (``"current"``) with ``baseline`` (a git
    revision, or None: this tree alone). ``result`` is the JSON, ``sites`` each version's
    install folder (None: this tree) by label, ``workdir`` a scratch folder outside the
    repository for the versions' processes."""

    def __init__(
        self,
        name: str,
        out: str | os.PathLike[str],
        header: dict[str, Any],
        baseline: str | None,
        plot: Callable[[dict[str, Any], pathlib.Path], None],
        command: str,
        stem: str | None = None,
    ) -> None:
        self.name, self.baseline, self.plot = name, baseline, plot
        self.out = pathlib.Path(out)
        self.path = self.out / f"{stem or name}.json"
        self._header, self._command = header, command
        self._stack = contextlib.ExitStack()
        self.sites: dict[str, str | None] = {"current": None}
        self.installed: dict[str, Any] | None = None
        self.workdir = ""
        self.result: dict[str, Any] = {}

    def __enter__(self) -> SideBySide:
        self.out.mkdir(parents=True, exist_ok=True)
        self._t0 = time.perf_counter()
        self.result = {
            "benchmark": self.name,
            "command": self._command,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "code": code_version(),
            "machine": machine_info(),
            "load_average_start": load_average(),
            **self._header,
            "partial": True,
        }
        try:
            if self.baseline is not None:
                inst = self._stack.enter_context(installed_revision(self.baseline))
                self.installed = inst
                self.sites["baseline"] = inst["site"]
                self.result["baseline"] = {k: v for k, v in inst.items() if k != "site"}
            self.workdir = self._stack.enter_context(
                tempfile.TemporaryDirectory(prefix="r2i-versions-")
            )
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(self, kind: type[BaseException] | None, *_: Any) -> None:
        self._stack.close()  # the baseline's install goes before the plot is drawn
        if kind is None:
            self.result["partial"] = False
            self.result["load_average_end"] = load_average()
            self.save()
            self.plot(self.result, self.path.with_suffix(".png"))

    def save(self) -> None:
        """Write the JSON as it stands (with the wall time so far)."""
        self.result["wall_s"] = time.perf_counter() - self._t0
        write_json(self.path, self.result)

    def compare(
        self,
        task: dict[str, Any],
        repeats: int,
        request: dict[str, Any],
        on_reply: Callable[[str, int, dict[str, Any]], None] | None = None,
    ) -> dict[str, Any]:
        """``task`` on every version: with a baseline, a worker of each answering ``request``
        ``repeats`` times in turn (:func:`~benchmarks.harness.worker.compare_versions`);
        without one, this tree's side in this process. Returns the sides by label."""
        if self.installed is None:
            return {"current": in_process(task, repeats, request, on_reply)}
        return compare_versions(task, self.installed, repeats, request, on_reply)

    def turns(self, repeats: int) -> Iterator[tuple[int, str]]:
        """``(repeat, version)`` for fresh processes: every version once per repeat, in ABBA
        order, so the two never run at once and neither always goes first."""
        for r in range(repeats):
            for label in turn_order(r, list(self.sites)):
                yield r, label

    def child(self, label: str, module: str, args: Sequence[str], tag: str) -> dict[str, Any]:
        """Run ``python -m <module> <args>`` as a fresh process of version ``label`` (in
        :attr:`workdir`) and return the JSON of its last stdout line that starts with
        ``tag``."""
        cmd = [sys.executable, "-m", module, *args]
        done = subprocess.run(cmd, cwd=self.workdir, env=worker_env(self.sites[label]),
                              capture_output=True, text=True)  # fmt: skip
        lines = [ln for ln in done.stdout.splitlines() if ln.startswith(tag)]
        if done.returncode or not lines:
            raise RuntimeError(f"{module} {' '.join(args)} ({label}) failed:\n"
                               f"{done.stderr[-3000:]}")  # fmt: skip
        return json.loads(lines[-1][len(tag) :])
