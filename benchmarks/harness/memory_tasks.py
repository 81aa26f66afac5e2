"""Memory tasks of known demand for the world model trained alone (``memory_capacity``,
``memory_diagnosis``): the bundled RepeatPrevious (any k) and Autoencode-Easy envs, a coin-flip
oracle's transitions recorded as the agent's replay records them, and the answers each step
pays and must name.

The behaviour policy is an oracle with a coin: at every step that pays, it names the right
suit with probability 1/2 and a uniform wrong one otherwise (uniform where nothing is paid),
so both reward signs are equally common and the reward depends on the memory and the action.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np

if TYPE_CHECKING:
    from r2i_agent.replay import SequenceReplay

N_ENVS = 8


def make_env(task: str) -> gym.Env:
    """The bundled env behind a task name (``repeat<K>`` or ``autoencode``)."""
    if task == "autoencode":
        return gym.make("r2i/Autoencode-Easy-v0").unwrapped
    k = int(task.removeprefix("repeat"))
    num_decks = max(1, -(-3 * k // 52))
    return gym.make("r2i/RepeatPrevious-Easy-v0", k=k, num_decks=num_decks).unwrapped


def task_k(task: str) -> int:
    """Things held at once: k for RepeatPrevious, the deck's 52 for Autoencode-Easy."""
    return 52 if task == "autoencode" else int(task.removeprefix("repeat"))


def oracle(env: gym.Env) -> tuple[int, int]:
    """(the suit the next action must name, the obs index that showed it), or (-1, -1) where
    the next action is not paid. Read from the env's deck, as its own ``_advance`` does."""
    deck = env.deck
    dealt = deck.dealt
    if hasattr(env, "k"):  # RepeatPrevious
        if len(dealt) < env.k:
            return -1, -1
        source = len(dealt) - env.k
    else:  # Autoencode: playing back once the whole deck is dealt
        if len(deck) > 0 or env._to_recall == 0:
            return -1, -1
        source = env._to_recall - 1
    return int(deck.suits[dealt[source]]), source


def collect(task: str, steps_per_env: int, seed: int) -> SequenceReplay:
    """``N_ENVS`` streams of the coin-flip oracle's transitions, recorded as the agent's
    replay records them (step t: o_t, r_t, a_t; an episode's last record holds its final
    observation), plus ``answer`` (the suit a_t must name, -1 if unpaid) and ``answer_lag``
    (steps from the obs that showed it to t)."""
    import r2i_agent  # noqa: F401  (registers the envs)
    from r2i_agent.replay import SequenceReplay

    rng = np.random.default_rng(seed)
    replay = SequenceReplay((steps_per_env + 512) * N_ENVS, N_ENVS, seed=seed)
    for i in range(N_ENVS):
        env = make_env(task)
        obs, _ = env.reset(seed=seed * 1000 + i)
        reward, first, t = 0.0, True, 0
        for _ in range(steps_per_env):
            answer, source = oracle(env)
            if answer < 0:
                action = int(rng.integers(4))
            elif rng.random() < 0.5:
                action = answer
            else:
                action = int((answer + rng.integers(1, 4)) % 4)
            replay.add_env(i, record(obs, action, reward, first, False, False, answer, t - source))
            obs, reward, terminated, truncated, _ = env.step(action)
            first, t = False, t + 1
            if terminated or truncated:
                replay.add_env(i, record(obs, 0, reward, False, True, terminated, -1, 0))
                obs, _ = env.reset()
                reward, first, t = 0.0, True, 0
    return replay


def record(obs, action, reward, first, last, terminal, answer, lag) -> dict[str, np.ndarray]:
    return {
        "obs": np.asarray(obs, np.int64),
        "action": np.int64(action),
        "reward": np.float32(reward),
        "is_first": np.bool_(first),
        "is_last": np.bool_(last),
        "is_terminal": np.bool_(terminal),
        "answer": np.int64(answer),
        "answer_lag": np.int64(lag if answer >= 0 else -1),
    }


def paid_answer(batch: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(the answer paid at step t, whether it counts): the reward r_t pays a_{t-1} against
    ``answer[t-1]``; it counts where that answer was shown inside the window and episode."""
    paid, valid, _ = paid_answer_lag(batch)
    return paid, valid


def paid_answer_lag(batch: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`paid_answer` and the lag from the obs that showed the answer paid at t to t
    (``answer_lag[t-1] + 1``; -1 where nothing is paid)."""
    answer, lag, first = batch["answer"], batch["answer_lag"], batch["is_first"]
    paid = np.full(answer.shape, -1)
    paid[:, 1:] = np.where(first[:, 1:], -1, answer[:, :-1])
    shown = np.full(answer.shape, -1)
    shown[:, 1:] = np.arange(answer.shape[1] - 1)[None] - lag[:, :-1]
    episode = np.cumsum(first, 1)
    idx = np.clip(shown, 0, None)
    same = np.take_along_axis(episode, idx, 1) == episode
    valid = (paid >= 0) & (shown >= 0) & same
    paid_lag = np.full(answer.shape, -1)
    paid_lag[:, 1:] = lag[:, :-1] + 1
    return paid, valid, np.where(valid, paid_lag, -1)


def next_answer(batch: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(the answer a_t must name, whether it counts, its lag from the obs that showed it to
    t): it counts where the answer is paid and was shown inside the window and episode. The
    probe's target: s_t holds o_t and a_{t-1}, nothing of a_t."""
    answer, lag, first = batch["answer"], batch["answer_lag"], batch["is_first"]
    shown = np.arange(answer.shape[1])[None] - lag
    episode = np.cumsum(first, 1)
    same = np.take_along_axis(episode, np.clip(shown, 0, answer.shape[1] - 1), 1) == episode
    valid = (answer >= 0) & (shown >= 0) & same
    return answer, valid, np.where(valid, lag, -1)
