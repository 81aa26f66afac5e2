"""Data parallel training (``R2I(devices=...)``) and multi-host runs, on this CPU.

JAX fixes its device count when it is imported, and this pytest process already imported it
with one device, so the checks run in fresh processes: ``_parallel_checks.py`` with
``XLA_FLAGS=--xla_force_host_platform_device_count=2``, and two ``_multihost_worker.py``
processes joined by ``jax.distributed`` (gloo collectives) through the ``R2I_*`` variables.
"""

from __future__ import annotations

import json
import os
import pathlib
import socket
import subprocess
import sys

import pytest

from r2i_agent import distributed

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent
TIMEOUT_S = 900


def _run(args: list[str], env: dict[str, str] | None = None) -> None:
    out = subprocess.run([sys.executable, *args], cwd=ROOT, env={**os.environ, **(env or {})},
                         capture_output=True, text=True, timeout=TIMEOUT_S)  # fmt: skip
    assert out.returncode == 0, out.stderr[-4000:]


@pytest.fixture(scope="module")
def checks(tmp_path_factory) -> dict:
    path = tmp_path_factory.mktemp("parallel") / "checks.json"
    _run([str(HERE / "_parallel_checks.py"), str(path)])
    return json.loads(path.read_text())


def test_one_train_step_on_two_devices_equals_one_device(checks):
    one = checks["one_step"]
    assert one["devices"] == 2 and one["two_replicated"] and one["two_devices"] == [0, 1]
    params = one["params"]
    assert params["update_norm"] > 1e-3  # the step did change the parameters
    # the same update up to float rounding (the all-reduce sums in another order)
    assert params["update_rel_diff"] < 1e-3, params
    assert params["not_close"] < 1e-3, params
    assert checks["one_step"]["metrics"]["not_close"] == 0.0, checks["one_step"]["metrics"]


def test_r2i_learn_on_two_devices_follows_the_one_device_run(checks):
    learn = checks["learn"]
    assert learn["updates"][0] == learn["updates"][1] > 0
    # tens of Adam steps later the rounding differences have grown, but stay small
    assert learn["params"]["max_abs"] < 2e-3 and learn["params"]["not_close"] < 1e-2, learn
    assert learn["same_action"]


def test_construction_errors_name_the_fix(checks):
    errors = checks["errors"]
    assert "batch_size=3 does not divide by the 2 devices" in errors["batch"]
    assert "batch_size=2" in errors["batch"]
    assert "xla_force_host_platform_device_count=4" in errors["many"]


def test_one_device_needs_no_mesh():
    assert distributed.resolve_devices(None) is None
    assert distributed.resolve_devices(1) is None
    assert distributed.resolve_devices("all") is None  # this process sees one device
    for bad in (0, -1, 2.5, "two", True):
        with pytest.raises(ValueError, match="devices"):
            distributed.resolve_devices(bad)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_two_processes_hold_identical_parameters(tmp_path):
    port = _free_port()
    procs = []
    for i in range(2):
        env = {"JAX_PLATFORMS": "cpu", "XLA_FLAGS": "",
               distributed.ENV_COORDINATOR: f"localhost:{port}",
               distributed.ENV_NUM_PROCESSES: "2", distributed.ENV_PROCESS_ID: str(i)}  # fmt: skip
        procs.append(subprocess.Popen(
            [sys.executable, str(HERE / "_multihost_worker.py"), str(tmp_path / f"{i}.json")],
            cwd=ROOT, env={**os.environ, **env}, stderr=subprocess.PIPE, text=True,
        ))  # fmt: skip
    try:
        errs = [p.communicate(timeout=TIMEOUT_S)[1] for p in procs]
    finally:
        for p in procs:
            p.kill()
    for p, err in zip(procs, errs):
        assert p.returncode == 0, err[-4000:]
    a, b = (json.loads((tmp_path / f"{i}.json").read_text()) for i in range(2))
    assert (a["process"], b["process"]) == (0, 1)
    assert a["processes"] == 2 and a["devices"] == 2 and a["local_devices"] == 1
    assert a["updates"] == b["updates"] > 0
    assert a["params"] == b["params"] and a["opt"] == b["opt"]  # bit-identical after k steps
    assert a["replay"] != b["replay"]  # each learned from its own envs


@pytest.mark.slow
@pytest.mark.learning
def test_memory_length_10_learns_on_two_devices(tmp_path):
    """As ``test_algorithm.test_memory_length_10_cpu_preset_learns``, with ``devices=2``."""
    path = tmp_path / "learn.json"
    _run([str(HERE / "_parallel_checks.py"), str(path), "learn"])
    assert json.loads(path.read_text())["mean"] >= 0.9
