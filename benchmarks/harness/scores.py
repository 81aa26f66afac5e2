"""Scores for a world model's memory: balanced reward accuracy and linear probes of o_{t-k}.

Shared by the studies ``cap_diagnosis`` (a trained agent) and ``memory_capacity`` (the world
model alone). Pure numpy over arrays the caller computed; no JAX here.

* :func:`balanced_accuracy`: the mean of the sign accuracy on right answers (r > 0) and on
  wrong ones (r < 0), so a constant guess scores 0.5 whatever the mix of the two.
* :func:`lagged_targets`: o_{t-lag} for every step, and where it lies in the same episode and
  the same window as step t.
* :func:`ridge_probe`: a linear read-out (ridge regression onto one-hot targets, argmax) fitted
  on train states and scored on held-out ones. Chance is ``1 / n_classes`` on balanced classes.
* :func:`state_parts`: the parts of a state a probe reads: z, h and each SSM layer's x.
* :func:`by_lag`: the reward accuracy and the probe of h per bin of the answer's lag.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np


def balanced_accuracy(predicted: np.ndarray, reward: np.ndarray, mask: np.ndarray) -> float:
    """Mean over the two reward signs of P(sign(predicted) == sign(reward)), on ``mask``'s
    steps with a non-zero reward. ``nan`` when either sign is absent from the scored steps."""
    predicted, reward = np.asarray(predicted), np.asarray(reward)
    scored = np.asarray(mask, bool) & (reward != 0)
    accuracies = []
    for sign in (1.0, -1.0):
        steps = scored & (np.sign(reward) == sign)
        if not steps.any():
            return float("nan")
        accuracies.append(float(np.mean(np.sign(predicted[steps]) == sign)))
    return float(np.mean(accuracies))


def lagged_targets(
    values: np.ndarray, is_first: np.ndarray, lag: int
) -> tuple[np.ndarray, np.ndarray]:
    """``(target, valid)``, both (B, T): ``target[b, t] = values[b, t - lag]``, valid where
    t - lag >= 0 and no episode starts in (t - lag, t] (the same episode, inside the window)."""
    values, is_first = np.asarray(values), np.asarray(is_first, bool)
    batch, length = is_first.shape
    target = np.zeros_like(values)
    valid = np.zeros((batch, length), bool)
    if lag >= length:
        return target, valid
    target[:, lag:] = values[:, : length - lag]
    # Episode index per step: a reset between t - lag and t changes it.
    episode = np.cumsum(is_first, axis=1)
    valid[:, lag:] = episode[:, lag:] == episode[:, : length - lag]
    return target, valid


def ridge_probe(
    train_x: np.ndarray,
    train_y: np.ndarray,
    test_x: np.ndarray,
    test_y: np.ndarray,
    n_classes: int,
    l2: float = 1e-3,
) -> float:
    """Held-out accuracy of a linear classifier of ``y`` from ``x``: features standardised on
    the train set, ridge regression (penalty ``l2`` per train row) onto one-hot targets with a
    bias, prediction by argmax. Fitted in float64."""
    train_x = np.asarray(train_x, np.float64).reshape(len(train_y), -1)
    test_x = np.asarray(test_x, np.float64).reshape(len(test_y), -1)
    mean, std = train_x.mean(0), train_x.std(0) + 1e-8
    a = np.concatenate([(train_x - mean) / std, np.ones((len(train_x), 1))], 1)
    b = np.concatenate([(test_x - mean) / std, np.ones((len(test_x), 1))], 1)
    onehot = np.eye(n_classes)[np.asarray(train_y, int)]
    gram = a.T @ a + l2 * len(a) * np.eye(a.shape[1])
    weights = np.linalg.solve(gram, a.T @ onehot)
    return float(np.mean(np.argmax(b @ weights, 1) == np.asarray(test_y, int)))


def state_parts(state: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """(..., F) float arrays by part: ``z`` (the stochastic latent, flattened), ``h`` (the
    deterministic output) and, for an S3M, ``x<i>`` (layer i's SSM state as [Re, Im])."""
    stoch = np.asarray(state["stoch"])
    parts = {"z": stoch.reshape((*stoch.shape[:-2], -1)), "h": np.asarray(state["deter"])}
    if "hidden" in state:
        hidden = np.asarray(state["hidden"])  # (..., L, P) complex
        for layer in range(hidden.shape[-2]):
            x = hidden[..., layer, :]
            parts[f"x{layer}"] = np.concatenate([x.real, x.imag], -1)
    return parts


def probe_parts(
    train: Mapping[str, np.ndarray],
    train_y: np.ndarray,
    test: Mapping[str, np.ndarray],
    test_y: np.ndarray,
    n_classes: int,
) -> dict[str, float]:
    """:func:`ridge_probe` of each part, plus ``all`` (every part concatenated). The inputs are
    :func:`state_parts` dicts restricted to the scored rows, (N, F) each."""
    scores = {
        name: ridge_probe(train[name], train_y, test[name], test_y, n_classes) for name in train
    }
    joined = [np.concatenate([d[name] for name in train], -1) for d in (train, test)]
    scores["all"] = ridge_probe(joined[0], train_y, joined[1], test_y, n_classes)
    return scores


# Lag bins for the scores by lag: [1, 2), [2, 4), ..., [64, 128), [128, 256).
LAG_EDGES = [1, 2, 4, 8, 16, 32, 64, 128, 256]


def by_lag(
    paid_lag: np.ndarray,
    predicted: np.ndarray,
    reward: np.ndarray,
    lags: tuple[np.ndarray, np.ndarray],
    parts: tuple[dict[str, np.ndarray], dict[str, np.ndarray]],
    targets: tuple[np.ndarray, np.ndarray],
) -> list[dict[str, Any]]:
    """Per lag bin: the balanced reward accuracy of held-out steps whose paid answer has that
    lag (``paid_lag``, ``predicted``, ``reward``), and the probe from h of the next answer at
    that lag (a probe per bin, fitted on the train rows of that bin; ``lags``, ``parts`` and
    ``targets`` are (train, held-out) pairs of ``memory_tasks.next_answer`` rows). Where a
    task's lag varies (Autoencode: 2j + 1 at playback step j), this says which lags it holds."""
    rows = []
    for low, high in zip(LAG_EDGES[:-1], LAG_EDGES[1:]):
        paid_in = (paid_lag >= low) & (paid_lag < high)
        train_in = (lags[0] >= low) & (lags[0] < high)
        test_in = (lags[1] >= low) & (lags[1] < high)
        if paid_in.sum() < 8 or test_in.sum() < 8 or train_in.sum() < 8:
            continue
        probe = ridge_probe(
            parts[0]["h"][train_in], targets[0][train_in], parts[1]["h"][test_in],
            targets[1][test_in], 4,
        )  # fmt: skip
        rows.append({
            "lags": [low, high - 1],
            "scored_steps": int(paid_in.sum()),
            "reward_accuracy": balanced_accuracy(
                predicted[paid_in], reward[paid_in], np.ones(int(paid_in.sum()), bool)
            ),
            "probe_h": probe,
            "probe_steps": int(test_in.sum()),
        })  # fmt: skip
    return rows
