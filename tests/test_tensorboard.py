"""What ``tensorboard_log=DIR`` writes, read back with TensorBoard's own ``EventAccumulator``
(issue 32, item 3): the tags below, and one step axis across ``learn`` calls that continue
with ``reset_num_timesteps=False``, in one run folder, as SB3 does. docs/tensorboard.md lists
:data:`TAGS` (a generated block)."""

from __future__ import annotations

import pathlib

import pytest

pytest.importorskip("tensorboard")
from tensorboard.backend.event_processing.event_accumulator import (  # noqa: E402
    EventAccumulator,
)

from r2i_agent import R2I  # noqa: E402

TAGS: dict[str, str] = {
    "train/world_model_loss": "the world-model loss L(θ) (paper Eq. 3, §3.1)",
    "train/rew_loss": "the reward term of the prediction loss L_pred (Eq. 4)",
    "train/con_loss": "the continue term of L_pred (Eq. 4)",
    "train/dec_obs_loss": "the observation (decoder) term of L_pred (Eq. 4); one `dec_<key>_loss` "
    "per observation key",
    "train/dyn_loss": "the dynamics loss L_dyn (Eq. 5)",
    "train/rep_loss": "the representation loss L_rep (Eq. 6)",
    "train/actor_loss": "the actor's loss (REINFORCE with normalised returns and entropy)",
    "train/critic_loss": "the critic's loss (twohot λ-returns, slow-critic regulariser)",
    "train/actor_entropy": "the policy's entropy on imagined states",
    "train/actor_return_scale": "the return normaliser's scale S (max(1, P95 - P5))",
    "train/skipped_share": "the share of the last 100 updates skipped for non-finite values",
    "train/skipped_updates": "updates skipped in the last train call",
    "rollout/ep_rew_mean": "the mean return of the last 100 training episodes",
    "rollout/ep_len_mean": "their mean length",
    "rollout/success_rate": "their share of successes, for envs that report `is_success`",
    "time/fps": "env steps per second of this `learn` call",
}


def _scalars(run: pathlib.Path) -> dict[str, list[int]]:
    events = EventAccumulator(str(run))
    events.Reload()
    return {tag: [e.step for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]}


def test_tensorboard_holds_every_tag_and_a_second_learn_continues_its_step_axis(
    tmp_path: pathlib.Path,
) -> None:
    model = R2I("MemoryLength-10", preset="cpu", seed=0, tensorboard_log=str(tmp_path),
                batch_size=2, batch_length=8, learning_starts=16, train_ratio=16)  # fmt: skip
    model.learn(44, log_interval=1)
    first = _scalars(tmp_path / "R2I_1")
    model.learn(44, log_interval=1, reset_num_timesteps=False)
    assert [p.name for p in tmp_path.iterdir()] == ["R2I_1"]  # the same run folder
    both = _scalars(tmp_path / "R2I_1")
    missing = sorted(set(TAGS) - set(both))
    assert not missing, f"not in the event files: {missing}"
    for tag in ("train/world_model_loss", "rollout/ep_rew_mean", "time/fps"):
        later = both[tag][len(first[tag]) :]
        assert later, tag
        assert min(later) > max(first[tag]), (tag, first[tag], later)  # one axis, continued
        assert max(later) <= model.num_timesteps == 88
