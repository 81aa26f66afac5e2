"""One learner process of a two-process run on this CPU (``tests/test_distributed``).

``python tests/_multihost_worker.py OUT.json`` with ``R2I_COORDINATOR_ADDRESS``,
``R2I_NUM_PROCESSES`` and ``R2I_PROCESS_ID`` set: ``R2I`` initialises ``jax.distributed``
from them (gloo collectives on the CPU), trains ``R2I("MemoryLength-10", devices="all")``
with a tiny network on its own env and replay, and writes a digest of its parameters, its
update count and a digest of its replay.
"""

from __future__ import annotations

import hashlib
import json
import sys

import jax
import numpy as np

from r2i_agent import R2I
from r2i_agent.runtime import enable_compilation_cache

TINY = dict(
    units=16, encoder_units=16, head_units=16, actor_units=16, state_size=8, n_layers=1, deter=16
)


def digest(tree) -> str:
    """SHA-256 of every leaf's bytes, in pytree order."""
    h = hashlib.sha256()
    for leaf in jax.tree.leaves(tree):
        h.update(np.ascontiguousarray(np.asarray(leaf)).tobytes())
    return h.hexdigest()


def main(out: str) -> None:
    enable_compilation_cache()
    model = R2I(
        "MemoryLength-10", preset="cpu", seed=0, devices="all", batch_size=4, batch_length=16,
        train_ratio=16, learning_starts=128, **TINY,
    )  # fmt: skip
    model.learn(300)
    state = model.train_state
    replay = model.replay_buffer.sample(8, 16, rng=np.random.default_rng(0))
    result = {
        "process": jax.process_index(),
        "processes": jax.process_count(),
        "devices": len(jax.devices()),
        "local_devices": len(jax.local_devices()),
        "updates": int(state.updates),
        "params": digest((state.wm_params, state.actor_params, state.critic_params)),
        "opt": digest((state.wm_opt, state.actor_opt, state.critic_opt)),
        "replay": digest(replay),
    }
    with open(out, "w") as f:
        json.dump(result, f)


if __name__ == "__main__":
    main(sys.argv[1])
