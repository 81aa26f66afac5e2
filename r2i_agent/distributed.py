"""Data parallel training over local devices and over hosts (``R2I(..., devices=...)``).

One learner process per host; each runs its own envs and its own replay, samples its own
``batch_size`` windows per train step, and all of them step one SPMD train step together:

* the parameters, optimiser states and the train key live **replicated** on a 1-D
  :class:`jax.sharding.Mesh` over the devices (axis ``"data"``), as
  ``NamedSharding(mesh, P())``;
* each replayed batch is **sharded** over that axis, ``NamedSharding(mesh, P("data"))``
  (:func:`jax.make_array_from_process_local_data`: a process's batch is its share of the
  global one, which thus holds ``batch_size x processes`` windows);
* the jitted train step has those in/out shardings, so XLA (GSPMD) all-reduces the gradients;
  no step here writes a collective by hand.

Acting stays local: ``policy_step`` runs on one local copy of the replicated parameters.

Several hosts: call :func:`initialize` (or set ``R2I_COORDINATOR_ADDRESS``,
``R2I_NUM_PROCESSES`` and ``R2I_PROCESS_ID``, which ``R2I`` reads at construction) in every
process before anything else uses JAX, then build the same ``R2I(..., devices="all")`` in each.
The processes must run the same schedule (same ``n_envs``, budget and config), since every
train step is a collective; :func:`process_seed` gives each its own env and replay seed.
On a CPU, JAX's gloo collectives carry the all-reduce.
"""

from __future__ import annotations

import itertools
import os
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

__all__ = [
    "ENV_COORDINATOR",
    "ENV_NUM_PROCESSES",
    "ENV_PROCESS_ID",
    "DataParallel",
    "ShardedAgent",
    "initialize",
    "barrier",
    "initialize_from_env",
    "process_seed",
    "resolve_devices",
]

ENV_COORDINATOR = "R2I_COORDINATOR_ADDRESS"
ENV_NUM_PROCESSES = "R2I_NUM_PROCESSES"
ENV_PROCESS_ID = "R2I_PROCESS_ID"
_SEED_STRIDE = 1_000_003  # keeps the processes' env and replay seeds apart
_BARRIERS = itertools.count()  # every process builds its models in the same order
COMPILE_TIMEOUT_S = 3600.0
"""How long the processes wait for each other to compile the train step."""


def initialize(
    coordinator_address: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
) -> bool:
    """``jax.distributed.initialize`` for one learner process per host; idempotent.

    Arguments left ``None`` come from ``R2I_COORDINATOR_ADDRESS`` (``host:port`` of process
    0), ``R2I_NUM_PROCESSES`` and ``R2I_PROCESS_ID``; with none of them set, JAX detects the
    cluster itself (SLURM, Open MPI, Cloud TPU...). Returns ``False`` if already initialised.
    Must run before anything else touches JAX's devices.
    """
    if jax.distributed.is_initialized():
        return False
    env = os.environ
    coordinator_address = coordinator_address or env.get(ENV_COORDINATOR) or None
    if num_processes is None and env.get(ENV_NUM_PROCESSES):
        num_processes = _env_int(ENV_NUM_PROCESSES)
    if process_id is None and env.get(ENV_PROCESS_ID):
        process_id = _env_int(ENV_PROCESS_ID)
    jax.distributed.initialize(coordinator_address, num_processes, process_id)
    return True


def initialize_from_env() -> bool:
    """:func:`initialize` when ``R2I_COORDINATOR_ADDRESS`` is set; otherwise nothing."""
    return bool(os.environ.get(ENV_COORDINATOR)) and initialize()


def _env_int(name: str) -> int:
    text = os.environ[name]
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"environment variable {name}={text!r} must be an integer") from None


def barrier(name: str, timeout_s: float = COMPILE_TIMEOUT_S) -> None:
    """Wait until every process has reached ``name`` (no-op in a single-process run).

    It uses the coordination service's barrier, not a device collective, so a slow process
    (compiling, say) may take up to ``timeout_s``; gloo gives a collective's first call only
    30 s to find its peers. JAX's own checkpointing waits on this same barrier.
    """
    from jax._src import distributed as jax_distributed

    client = jax_distributed.global_state.client
    if client is not None and jax.process_count() > 1:
        client.wait_at_barrier(name, int(timeout_s * 1000))


def process_seed(seed: int) -> int:
    """The seed of this process's envs and replay: ``seed`` itself in process 0."""
    return seed + _SEED_STRIDE * jax.process_index()


def resolve_devices(devices: int | str | None) -> list[jax.Device] | None:
    """The mesh devices for ``R2I(devices=...)``, or ``None`` for the plain one-device path.

    ``None`` or ``1`` (one process): one device. An int ``N``: the first ``N`` local devices.
    ``"all"``: every device of every process. With several processes only ``"all"`` (or the
    local device count) is accepted: each process brings all of its devices.
    """
    if devices is None:
        return None
    if devices != "all" and (
        isinstance(devices, bool) or not isinstance(devices, int | np.integer) or devices < 1
    ):
        raise ValueError(f"devices must be None, a positive int or 'all', got {devices!r}.")
    processes = jax.process_count()
    local = jax.local_devices()
    if devices == "all":
        return None if len(jax.devices()) == 1 else list(jax.devices())
    if devices == 1 and processes == 1:
        return None
    if processes > 1:
        if devices != len(local):
            raise ValueError(
                f"devices={devices} with {processes} processes: each process uses all of its "
                f"{len(local)} local devices; pass devices='all'."
            )
        return list(jax.devices())
    if devices > len(local):
        raise ValueError(
            f"devices={devices}, but JAX sees {len(local)} local device(s) ({local[0].platform})."
            " On a CPU, set XLA_FLAGS=--xla_force_host_platform_device_count="
            f"{devices} before JAX is imported; or pass devices='all'."
        )
    return list(local[: int(devices)])


class DataParallel:
    """The mesh and the two shardings of data parallel training (see the module doc)."""

    def __init__(self, devices: list[jax.Device]) -> None:
        self.mesh = Mesh(np.asarray(devices), ("data",))
        self.replicated = NamedSharding(self.mesh, P())
        self.batch = NamedSharding(self.mesh, P("data"))
        me = jax.process_index()
        self.local_count = sum(d.process_index == me for d in devices)
        self.size = len(devices)

    def check_batch_size(self, batch_size: int) -> None:
        """``ValueError`` unless this process's ``batch_size`` splits over its devices."""
        if batch_size % self.local_count:
            lower = batch_size - batch_size % self.local_count
            raise ValueError(
                f"batch_size={batch_size} does not divide by the {self.local_count} devices "
                f"this process shards each batch over; pick a multiple of {self.local_count} "
                f"(e.g. batch_size={max(lower, self.local_count)}) or fewer devices."
            )

    def replicate(self, tree: Any) -> Any:
        """``tree`` (host or device arrays, the same in every process) replicated on the mesh."""

        def put(x: Any) -> jax.Array:
            if isinstance(x, jax.Array) and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
                data = np.asarray(jax.random.key_data(x))
                return jax.random.wrap_key_data(put(data), impl=jax.random.key_impl(x))
            value = np.asarray(x)
            return jax.make_array_from_callback(value.shape, self.replicated, lambda i: value[i])

        return jax.tree.map(put, tree)

    def shard_batch(self, batch: dict[str, np.ndarray]) -> dict[str, jax.Array]:
        """This process's batch as its share of the global batch, split along axis 0."""
        return {
            k: jax.make_array_from_process_local_data(self.batch, np.asarray(v))
            for k, v in batch.items()
        }


class ShardedAgent:
    """An :class:`~r2i_agent.agent.Agent` whose ``train_step`` runs data parallel.

    Everything else is the wrapped agent's; ``policy_step`` gets a local copy of the
    replicated parameters (one device, no collective), so acting never waits on other hosts.
    """

    def __init__(self, agent: Any, parallel: DataParallel) -> None:
        self._agent = agent
        self.parallel = parallel
        repl = parallel.replicated
        self._train_step = jax.jit(
            agent._train_step,
            donate_argnums=0,
            in_shardings=(repl, parallel.batch, repl),
            out_shardings=(repl, repl),
        )
        self._acting: tuple[Any, Any] = (None, None)
        self._compiled: Any = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self._agent, name)

    def train_step(self, state: Any, batch: dict[str, np.ndarray], key: jax.Array) -> Any:
        """One data parallel train step; ``state`` is donated, as ``Agent.train_step``'s."""
        key = self.parallel.replicate(key)
        batch = self.parallel.shard_batch(batch)
        if jax.process_count() == 1:
            return self._train_step(state, batch, key)
        if self._compiled is None:
            # Compile in every process first: the step's first all-reduce must find its peers.
            self._compiled = self._train_step.lower(state, batch, key).compile()
            barrier(f"r2i-train-step-compiled-{next(_BARRIERS)}")
        return self._compiled(state, batch, key)

    def policy_step(self, params: Any, *args: Any, **kwargs: Any) -> Any:
        """``Agent.policy_step`` on this process's first copy of ``params``."""
        first = jax.tree.leaves(params)[0]
        if self._acting[0] is not first:  # new parameters since the last call
            local = jax.tree.map(lambda x: x.addressable_data(0), params)
            self._acting = (first, local)
        return self._agent.policy_step(self._acting[1], *args, **kwargs)
