"""What a result records about where it ran: the machine, the load, the code's commit."""

from __future__ import annotations

import os
import pathlib
import platform
import subprocess
import sys
from typing import Any

ROOT = pathlib.Path(__file__).resolve().parents[2]
"""The repository's root folder (the one that holds ``benchmarks/`` and ``r2i_agent/``)."""


def _cpu_model() -> str:
    cpu = platform.processor() or "unknown"
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return cpu


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages, or ``None`` where the OS has none."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def machine_info() -> dict[str, Any]:
    """CPU, cores, load, platform, Python, the JAX stack and JAX's backend and device."""
    import flax
    import jax
    import optax

    device = jax.devices()[0]
    return {
        "cpu_model": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "affinity_cores": len(os.sched_getaffinity(0)),
        "load_average": load_average(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "jax": jax.__version__,
        "jaxlib": getattr(jax.lib, "__version__", None),
        "flax": flax.__version__,
        "optax": optax.__version__,
        "backend": jax.default_backend(),
        "device": str(device),
        "device_kind": device.device_kind,
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
    }


def git(*args: str) -> str:
    """``git <args>`` in the repository, its stripped stdout (raises if git fails)."""
    done = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True)
    return done.stdout.strip()


def code_version() -> dict[str, Any]:
    """The git commit of the checkout and the tracked files modified in it (``git`` needed)."""
    try:
        modified = git("status", "--porcelain", "--untracked-files=no").splitlines()
        return {"commit": git("rev-parse", "HEAD"), "modified": [m.split()[-1] for m in modified]}
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None, "modified": None}


def limit_torch_threads(n: int = 1) -> int:
    """Run torch (RecurrentPPO) on ``n`` intra-op threads; return the number set.

    On this project's shared 2-core machine torch's default (2 threads) made a 256-step
    ``RecurrentPPO.learn`` take 63 s instead of 1.3 s: the threads spin against other jobs.
    """
    import torch

    torch.set_num_threads(n)
    return torch.get_num_threads()
