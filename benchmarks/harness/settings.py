"""Named settings the studies share: the model sizes that ``speed``, ``predict_latency`` and
``compile_time`` time (:data:`SIZES`), DreamerV3's world-model loss (:data:`PAPER_LOSS`), and
a setting's train step as either version's face builds it (:func:`compiled_train_step`, the
worker factory :func:`train_step_worker`), timed this tree against another commit
(:func:`train_steps_side_by_side`)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

from .flops import timed
from .worker import VERSIONS, compare_versions

ENV_ID = "r2i/RepeatPrevious-Easy-v0"
"""The env whose spaces the timed settings are built on."""

# Sizes: config field overrides on the "small-memory" preset (on PRESETS[setting] where named).
SIZES: dict[str, dict[str, Any]] = {
    # The anchor: the reference's POPGym config shrunk to width 256.
    "width256": dict(
        units=256, deter=256, state_size=256, n_layers=3, encoder_units=256, head_units=256,
        decoder_units=256, actor_units=256, policy_features="hidden", imag_horizon=15,
    ),
    # The sizes the reference's POPGym config really produces (MLPs 512 wide).
    "popgym512": dict(
        units=512, deter=1024, state_size=128, n_layers=3, encoder_units=512, head_units=512,
        actor_units=512, policy_features="hidden", imag_horizon=15,
    ),
    # The "cpu" preset as it is (its sizes; the batch shapes come from the plan).
    "cpu": {},
    # For the test only.
    "tiny": dict(
        units=16, deter=16, state_size=8, n_layers=1, n_blocks=1, stoch=4, classes=4,
        encoder_units=16, decoder_units=16, head_units=16, head_layers=1, actor_units=16,
        actor_layers=1,
        reward_bins=17, policy_features="hidden", imag_horizon=3,
    ),
}  # fmt: skip

PRESETS = {"cpu": "cpu"}  # the preset each setting overrides, when not "small-memory"


def setting_preset(setting: str) -> str:
    """The preset a setting of :data:`SIZES` overrides."""
    return PRESETS.get(setting, "small-memory")


# DreamerV3's world-model loss on the cpu preset's sizes (the cpu preset's departures undone:
# heads on (z, h), a zero-initialised twohot reward head, KL_rep 0.1, KL_dyn into the model).
PAPER_LOSS = {
    "head_features": "output",
    "reward_head": "twohot",
    "reward_outscale": 0.0,
    "reward_norm_floor": 0.0,
    "rep_scale": 0.1,
    "prior_stop_grad": False,
}


def random_batch(agent: Any, batch_size: int, batch_length: int) -> dict[str, Any]:
    """A replay-shaped batch of random actions (0-3), observations and rewards (seed 0)."""
    import numpy as np

    rng = np.random.default_rng(0)
    batch = agent.dummy_batch(batch_size, batch_length)
    batch["action"] = rng.integers(0, 4, batch["action"].shape).astype(batch["action"].dtype)
    for k in agent.obs_spec.keys:
        batch[k.name] = rng.random(batch[k.name].shape).astype(k.dtype)
    batch["reward"] = rng.random(batch["reward"].shape).astype(np.float32)
    return batch


def compiled_train_step(
    env_id: str, preset: str, overrides: dict[str, Any], batch_size: int, batch_length: int
) -> dict[str, Any]:
    """This version's ``R2I(env_id, preset=..., **overrides)`` and its jitted train step,
    lowered and compiled on one random batch of the given shape (the face's own window is
    not used). Returns the model, ``compiled``, its ``args`` (state, batch, key), and the
    seconds of ``lower_s`` and ``compile_s``. Used by both versions' workers and by
    ``compile_time``, so it calls only what every version's face has."""
    import jax

    from r2i_agent import R2I

    model = R2I(env_id, preset=preset, seed=0, **overrides)
    agent = model._agent
    batch = jax.device_put(random_batch(agent, batch_size, batch_length))
    key = jax.random.key(0)
    t0 = time.perf_counter()
    lowered = agent.train_step.lower(model.train_state, batch, key)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    return {"model": model, "compiled": compiled, "args": (model.train_state, batch, key),
            "lower_s": t1 - t0, "compile_s": t2 - t1}  # fmt: skip


def train_step_worker(task: dict[str, Any]) -> tuple[dict[str, Any], Callable]:
    """Worker factory: :func:`compiled_train_step` of the task, then ``serve({"calls": K})``
    times K steps."""
    built = compiled_train_step(task["env_id"], task["preset"], task["overrides"],
                                task["batch_size"], task["batch_length"])  # fmt: skip
    compiled, model = built["compiled"], built["model"]
    state, batch, key = built["args"]
    compile_s = built["lower_s"] + built["compile_s"]
    first_s, (state, _) = timed(compiled, state, batch, key)
    holder = [state]

    def serve(request: dict[str, Any]) -> dict[str, Any]:
        times = []
        for _ in range(int(request["calls"])):
            dt, (holder[0], _) = timed(compiled, holder[0], batch, key)
            times.append(dt)
        return {"times_s": times}

    cfg = model.config
    info = {"compile_s": compile_s, "first_call_s": first_s,
            "face_window": [cfg.batch_size, cfg.batch_length]}  # fmt: skip
    return info, serve


def train_step_summary(side: dict[str, Any]) -> dict[str, Any]:
    """One version's side of :func:`train_steps_side_by_side` (or ``unsupported``)."""
    if "unsupported" in side:
        return {"unsupported": side["unsupported"]}
    times = [t for reply in side["replies"] for t in reply["times_s"]]
    return {
        "module_file": side["ready"]["module_file"],
        "compile_s": side["ready"]["compile_s"],
        "first_call_s": side["ready"]["first_call_s"],
        "face_window": side["ready"]["face_window"],
        "times_s": times,
        "repeat_median_ms": [1e3 * statistics.median(r["times_s"]) for r in side["replies"]],
        "train_step_ms": 1e3 * statistics.median(times) if times else None,
    }


def train_steps_side_by_side(
    plan: Sequence[tuple[str, Sequence[tuple[int, int]]]], baseline: dict[str, Any],
    repeats: int, calls: int, save: Callable[[list[dict[str, Any]]], None] | None = None,
) -> list[dict[str, Any]]:  # fmt: skip
    """The s3m train step of every (setting, shapes) of ``plan`` at each of its (batch size,
    batch length) shapes, this tree against the installed ``baseline``: a
    :func:`train_step_worker` per version, ``repeats`` turns of ``calls`` steps each
    (:func:`~benchmarks.harness.worker.compare_versions`). ``save`` gets the records so far
    after every shape."""
    records: list[dict[str, Any]] = []
    for setting, shapes in plan:
        for b, t in shapes:
            task = {"factory": "benchmarks.harness.settings:train_step_worker", "env_id": ENV_ID,
                    "preset": setting_preset(setting), "overrides": SIZES[setting],
                    "batch_size": b, "batch_length": t}  # fmt: skip
            sides = compare_versions(task, baseline, repeats, {"calls": calls})
            rec: dict[str, Any] = {"setting": setting, "preset": task["preset"],
                                   "batch_size": b, "batch_length": t, "repeats": repeats,
                                   "calls_per_repeat": calls}  # fmt: skip
            rec.update({label: train_step_summary(sides[label]) for label in VERSIONS})
            cur, old = rec["current"].get("train_step_ms"), rec["baseline"].get("train_step_ms")
            rec["baseline_over_current"] = old / cur if cur and old else None
            records.append(rec)
            if save is not None:
                save(records)
    return records
