"""The worker processes that time this tree and ``--baseline``'s side by side.

A :class:`Worker` is a ``python -m benchmarks.harness --worker`` process under
:func:`~benchmarks.harness.baseline.worker_env` of one version: one JSON line in (the task),
then one JSON reply line per request line. :func:`compare_versions` runs a task in a worker of
each version and sends them requests in turn (ABBA order), so the two never run at once.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from typing import Any

from .baseline import worker_env

WORKER_TAG = "@@speed-worker@@ "
VERSIONS = ("current", "baseline")


class WorkerError(RuntimeError):
    pass


def turn_order(repeat: int, labels: Sequence[str] = VERSIONS) -> list[str]:
    """The versions in the order they run at ``repeat``: as given on even repeats, reversed on
    odd ones (ABBA), so neither version always goes first."""
    return list(labels) if repeat % 2 == 0 else list(labels)[::-1]


class Worker:
    """A worker process: one JSON line in (the task), then one JSON reply line per request
    line; the worker's own stdout and stderr go to ``log``.

    ``task["factory"]`` is ``"module:function"`` of a study (``benchmarks.<study>:...``) or of the
    harness; the function gets the task and returns ``(info, serve)``: ``info`` goes back at once
    (``ready``), ``serve(request)`` answers every later request. A task the version cannot build
    answers ``{"error": ...}``.
    """

    def __init__(self, label: str, task: dict[str, Any], site: str | None, workdir: str) -> None:
        self.label = label
        self.log_path = pathlib.Path(workdir) / f"{label}.log"
        self._log = open(self.log_path, "w")  # noqa: SIM115  (closed in close())
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "benchmarks.harness", "--worker"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log, cwd=workdir,
            env=worker_env(site), text=True,
        )  # fmt: skip
        self.ready = self.ask(task)

    def log_tail(self, n: int = 3000) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")[-n:]

    def ask(self, message: dict[str, Any]) -> dict[str, Any]:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        try:
            self.proc.stdin.write(json.dumps(message) + "\n")
            self.proc.stdin.flush()
        except BrokenPipeError:
            raise WorkerError(f"{self.label} worker died:\n{self.log_tail()}") from None
        while True:
            line = self.proc.stdout.readline()
            if not line:
                raise WorkerError(f"{self.label} worker died:\n{self.log_tail()}")
            if line.startswith(WORKER_TAG):
                reply = json.loads(line[len(WORKER_TAG) :])
                if "error" in reply and "ready" in reply:
                    raise WorkerError(f"{self.label} worker: {reply['error']}")
                return reply

    def close(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(BrokenPipeError, OSError):
                assert self.proc.stdin is not None
                self.proc.stdin.write(json.dumps({"op": "quit"}) + "\n")
                self.proc.stdin.close()
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()


def factory(task: dict[str, Any]) -> Callable[[dict[str, Any]], tuple[dict[str, Any], Callable]]:
    """The function ``task["factory"]`` (``"module:function"``) names."""
    module, name = task["factory"].split(":")
    return getattr(importlib.import_module(module), name)


def worker_main() -> None:
    """The worker side of :class:`Worker` (``python -m benchmarks.harness --worker``)."""
    proto = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # what the libraries print goes to the log, not into the replies
    sys.stdout = sys.stderr

    def say(obj: dict[str, Any]) -> None:
        proto.write(WORKER_TAG + json.dumps(obj, default=str) + "\n")
        proto.flush()

    import r2i_agent

    task = json.loads(sys.stdin.readline())
    try:
        info, serve = factory(task)(task)
    except Exception as e:  # a version that cannot build the task: say why
        say({"error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()[-3000:]})
        return
    say({**info, "module_file": r2i_agent.__file__, "pid": os.getpid()})
    for line in sys.stdin:
        request = json.loads(line)
        if request.get("op") == "quit":
            break
        try:
            say(serve(request))
        except Exception as e:
            say({"error": f"{type(e).__name__}: {e}", "ready": False,
                 "traceback": traceback.format_exc()[-3000:]})  # fmt: skip
            return


def compare_versions(
    task: dict[str, Any],
    baseline: dict[str, Any],
    repeats: int,
    request: dict[str, Any],
    on_reply: Callable[[str, int, dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Run ``task`` in a worker of this tree and one of the installed ``baseline`` (started in
    turn, so their builds and compiles do not overlap), then send ``request`` ``repeats`` times
    to each, alternating in ABBA order (current first on even repeats): the two never run at
    once. Returns ``{"current": {...}, "baseline": {...}}``, each with its ``ready`` info and its
    ``replies``, or ``unsupported`` (the error) where that version could not build the task."""
    sites = {"current": None, "baseline": baseline["site"]}
    out: dict[str, dict[str, Any]] = {}
    workers: dict[str, Worker] = {}
    with tempfile.TemporaryDirectory(prefix="r2i-worker-") as workdir:
        try:
            for label in VERSIONS:
                t = time.perf_counter()
                w = Worker(label, task, sites[label], workdir)
                ready = dict(w.ready, startup_s=time.perf_counter() - t)
                if "error" in ready:
                    out[label] = {"unsupported": ready["error"], "trace": ready.get("traceback")}
                    w.close()
                    continue
                site, found = sites[label], pathlib.Path(ready["module_file"]).resolve()
                if site is not None and not found.is_relative_to(pathlib.Path(site).resolve()):
                    raise WorkerError(f"the baseline worker imported {found}, not {site}")
                workers[label] = w
                out[label] = {"ready": ready, "replies": []}
            for r in range(repeats):
                for label in (v for v in turn_order(r) if v in workers):
                    reply = workers[label].ask(request)
                    if "error" in reply:
                        raise WorkerError(f"{label} worker: {reply['error']}")
                    out[label]["replies"].append(reply)
                    if on_reply is not None:
                        on_reply(label, r, reply)
        finally:
            for w in workers.values():
                w.close()
    return out


def in_process(
    task: dict[str, Any],
    repeats: int,
    request: dict[str, Any],
    on_reply: Callable[[str, int, dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """This tree's side of :func:`compare_versions` alone, in this process (no ``--baseline``):
    ``{"ready": ..., "replies": [...]}``."""
    ready, serve = factory(task)(task)
    replies = []
    for r in range(repeats):
        replies.append(serve(request))
        if on_reply is not None:
            on_reply("current", r, replies[-1])
    return {"ready": ready, "replies": replies}
