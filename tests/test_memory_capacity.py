"""The memory scores (``harness.scores``) and the studies memory_capacity and agent_cost
(issue 30).

The scores on hand-made and synthetic cases with known answers; the capacity benchmark's data
against the env's own rewards, and its tiny mode end to end (JSON schema, plot, verdict).
"""

from __future__ import annotations

import importlib
import json
import pathlib
from types import ModuleType

import numpy as np
import pytest

from benchmarks import harness


@pytest.fixture(scope="module")
def scores() -> ModuleType:
    return harness.scores


@pytest.fixture(scope="module")
def capacity() -> ModuleType:
    return importlib.import_module("benchmarks.memory_capacity")


def test_balanced_accuracy_by_hand(scores: ModuleType) -> None:
    reward = np.array([1.0, 1.0, 1.0, -1.0, 0.0, -1.0])
    predicted = np.array([0.5, 0.2, -0.1, -0.3, 9.0, 0.4])
    mask = np.ones(6, bool)
    # Right answers: 2 of 3 signs right; wrong answers: 1 of 2; the zero reward is not scored.
    assert scores.balanced_accuracy(predicted, reward, mask) == pytest.approx((2 / 3 + 1 / 2) / 2)
    # A constant guess scores 0.5 however unbalanced the signs are.
    assert scores.balanced_accuracy(np.ones(6), reward, mask) == 0.5
    mask[3] = mask[5] = False
    assert np.isnan(scores.balanced_accuracy(predicted, reward, mask))


def test_lagged_targets_stay_inside_the_episode(scores: ModuleType) -> None:
    values = np.arange(8)[None]
    is_first = np.zeros((1, 8), bool)
    is_first[0, [0, 5]] = True
    target, valid = scores.lagged_targets(values, is_first, 2)
    assert valid[0].tolist() == [False, False, True, True, True, False, False, True]
    assert target[0, valid[0]].tolist() == [0, 1, 2, 5]
    assert not scores.lagged_targets(values, is_first, 8)[1].any()


def test_probe_reads_a_state_that_holds_the_answer_and_not_a_random_one(
    scores: ModuleType,
) -> None:
    rng = np.random.default_rng(0)
    obs = rng.integers(0, 4, (64, 40))
    is_first = np.zeros(obs.shape, bool)
    is_first[:, 0] = True
    k = 8
    # A state that holds the last 2k observations one-hot (a shift register), plus noise.
    onehots = np.eye(4)[obs]
    register = np.stack([np.roll(onehots, lag, axis=1) for lag in range(2 * k)], 2)
    holding = register.reshape(*obs.shape, -1) + 0.1 * rng.normal(size=(*obs.shape, 8 * k))
    random = rng.normal(size=holding.shape)
    target, valid = scores.lagged_targets(obs, is_first, k)
    half = obs.shape[0] // 2
    for state, low, high in ((holding, 0.98, 1.0), (random, 0.18, 0.32)):
        x, y = state[valid].reshape(-1, state.shape[-1]), target[valid]
        rows = valid[:half].sum()
        accuracy = scores.ridge_probe(x[:rows], y[:rows], x[rows:], y[rows:], 4)
        assert low <= accuracy <= high


def test_state_parts_split_z_h_and_each_layer(scores: ModuleType) -> None:
    state = {
        "stoch": np.zeros((2, 3, 4, 5)),
        "deter": np.zeros((2, 3, 7)),
        "hidden": np.zeros((2, 3, 2, 6), np.complex64),
    }
    parts = scores.state_parts(state)
    assert {n: p.shape for n, p in parts.items()} == {
        "z": (2, 3, 20),
        "h": (2, 3, 7),
        "x0": (2, 3, 12),
        "x1": (2, 3, 12),
    }
    assert set(scores.state_parts({"stoch": state["stoch"], "deter": state["deter"]})) == {
        "z",
        "h",
    }


@pytest.mark.parametrize("task", ["repeat8", "autoencode"])
def test_capacity_data_pays_the_oracle_answer(capacity: ModuleType, task: str) -> None:
    replay = harness.memory_tasks.collect(task, 600, seed=3)
    batch = replay.sample(4, 256)
    paid, valid = harness.memory_tasks.paid_answer(batch)
    rewarded = valid & (batch["reward"] != 0)
    assert rewarded.sum() > 100
    previous = np.zeros_like(batch["action"])
    previous[:, 1:] = batch["action"][:, :-1]
    # The env pays + exactly where the action named the oracle's answer.
    assert np.array_equal(batch["reward"][rewarded] > 0, previous[rewarded] == paid[rewarded])
    # About half right, as the behaviour policy is built.
    assert 0.4 < np.mean(batch["reward"][rewarded] > 0) < 0.6
    if task == "repeat8":  # the answer paid at t is o_{t-k}, shown inside the window
        obs = batch["obs"]
        rows, cols = np.nonzero(valid)
        assert np.array_equal(obs[rows, cols - 8], paid[rows, cols])


def test_capacity_tiny_run_writes_records_plot_and_verdict(
    capacity: ModuleType, tmp_path: pathlib.Path
) -> None:
    capacity.main(["--tiny", "--out", str(tmp_path)])
    data = json.loads((tmp_path / "memory_capacity.json").read_text())
    assert (tmp_path / "memory_capacity.png").stat().st_size > 0
    keys = ("model", "task", "k", "sizes", "updates", "reward_accuracy", "probe_accuracy",
            "s_per_update", "flops_per_update", "seed", "commit")  # fmt: skip
    assert len(data["records"]) == 4  # 2 configs x 1 task x 2 update counts
    for rec in data["records"]:
        assert all(key in rec for key in keys)
        assert rec["model"] in ("s3m", "gru")
        assert 0.0 <= rec["reward_accuracy"] <= 1.0
        assert rec["flops_per_update"] > 0 and rec["s_per_update"] > 0
        expected = {"z", "h", "all"} | ({"x0", "x1"} if rec["model"] == "s3m" else set())
        assert set(rec["probe_accuracy"]) == expected
    assert isinstance(data["verdict"], str)
    merged = capacity.merge([str(tmp_path / "memory_capacity.json")] * 2, tmp_path / "m", "cmd")
    assert len(merged["records"]) == 4 and len(merged["merged_from"]) == 2
    # A merge of merges keeps every run, not one entry per merged file.
    again = capacity.merge([str(tmp_path / "m" / "memory_capacity.json")] * 2, tmp_path / "n", "c")
    assert len(again["merged_from"]) == 4 and again["merged_from"][0]["command"] is not None


def test_capacity_verdict_names_the_cheapest_holder(capacity: ModuleType) -> None:
    def rec(config: str, model: str, task: str, acc: float, s: float, dt_max: float = 0.1) -> dict:
        layers = 3 if config == "s3m-b" else 2
        sizes = ({"layers": layers, "P": 64, "units": 128, "dt_min": 0.001, "dt_max": dt_max}
                 if model == "s3m" else {"units": 256, "deter": 256})  # fmt: skip
        return {"config": config, "model": model, "task": task, "updates": 3000, "seed": 0,
                "sizes": sizes, "reward_accuracy": acc, "probe_accuracy": {"h": 0.3},
                "s_per_update": s, "flops_per_update": 1e9}  # fmt: skip

    records = [
        rec("s3m-a", "s3m", "repeat32", 0.97, 0.2),
        rec("s3m-b", "s3m", "repeat32", 0.99, 0.4),
        rec("s3m-a-fast", "s3m", "repeat32", 0.50, 0.2, dt_max=1.0),
        rec("gru-a", "gru", "repeat32", 0.96, 0.5),
        rec("s3m-a", "s3m", "repeat64", 0.80, 0.2),
        rec("gru-a", "gru", "repeat64", 0.60, 0.5),
    ]
    text = capacity.verdict(records)
    assert "`s3m-a` k = 32 held, k = 64 not (0.800)" in text
    assert "The Delta range at 2 x P 64 x H 128, k = 32" in text
    assert "[0.001, 0.1] 0.970 after 3000, [0.001, 1] 0.500 after 3000" in text
    # More seeds of one Delta range: its lowest, said so, not whichever seed came last.
    again = {**rec("s3m-a-fast", "s3m", "repeat32", 0.40, 0.2, dt_max=1.0), "seed": 1}
    text = capacity.verdict([*records, again])
    assert "[0.001, 1] 0.400 (the lowest of 2 seeds) after 3000" in text
    text = capacity.verdict([*records, {**again, "reward_accuracy": 0.9}])
    assert "[0.001, 1] 0.500 (the lowest of 2 seeds) after 3000" in text
    assert "k = 32: the cheapest S3M holding 0.95 balanced reward accuracy on every seed (1)" in (
        text
    )
    assert "`s3m-a` (0.200 s per update; every seed there by 3000 updates)" in text
    assert "`gru-a` (0.500 s per update, 2.50x the S3M's)" in text
    assert "k = 64: no S3M tried holds 0.95; no GRU tried (gru-a) holds it." in text


def test_agent_cost_compares_the_sized_s3m_with_grus_on_its_batch() -> None:
    import gymnasium as gym

    agent_cost = importlib.import_module("benchmarks.agent_cost")
    found = agent_cost.configs(gym.make("r2i/RepeatPrevious-Medium-v0"), [128, 512])
    assert list(found) == ["s3m-sized", "gru-128", "gru-512"]
    s3m = found["s3m-sized"]
    assert (s3m.world_model.ssm.n_layers, s3m.world_model.ssm.state_size) == (3, 256)
    for name in ("gru-128", "gru-512"):
        gru = found[name]
        assert gru.world_model.sequence_model == "gru"
        assert gru.world_model.units == gru.world_model.deter == int(name.split("-")[1])
        assert (gru.batch_size, gru.batch_length, gru.train_ratio) == (
            s3m.batch_size, s3m.batch_length, s3m.train_ratio)  # fmt: skip


def test_scores_by_lag_find_the_lags_a_model_holds(capacity: ModuleType) -> None:
    """A model right on every lag-1 step and at chance elsewhere scores 1.0 in the [1, 1] bin
    and about 0.5 in the others; the probe of h reads the answer only where h holds it."""
    rng = np.random.default_rng(0)
    n = 4000
    lag = rng.choice([1, 3, 5, 41, 43], n)
    answer = rng.integers(4, size=n)
    reward = np.where(rng.random(n) < 0.5, 1.0, -1.0)
    predicted = np.where(lag == 1, reward, rng.choice([1.0, -1.0], n))
    h = rng.normal(size=(n, 6))
    h[lag == 1, :4] += 4 * np.eye(4)[answer[lag == 1]]  # the answer is in h only at lag 1
    half = n // 2
    rows = harness.scores.by_lag(
        lag[half:], predicted[half:], reward[half:], (lag[:half], lag[half:]),
        ({"h": h[:half]}, {"h": h[half:]}), (answer[:half], answer[half:]),
    )  # fmt: skip
    bins = {tuple(r["lags"]): r for r in rows}
    assert set(bins) == {(1, 1), (2, 3), (4, 7), (32, 63)}
    assert bins[(1, 1)]["reward_accuracy"] == 1.0 and bins[(1, 1)]["probe_h"] > 0.95
    for key in ((2, 3), (4, 7), (32, 63)):
        assert abs(bins[key]["reward_accuracy"] - 0.5) < 0.1
        assert bins[key]["probe_h"] < 0.4
    assert sum(r["scored_steps"] for r in rows) == n - half


def test_the_next_answer_probe_does_not_read_the_last_action(capacity: ModuleType) -> None:
    """Under the coin-flip oracle, a_{t-1} names the answer paid at t half the time, so a probe
    of that answer from one-hot(a_{t-1}) scores about 0.5 with no memory at all; the answer a_t
    must name is read from it at chance (0.25), and it is o_{t-k+1} on RepeatPrevious."""
    scores = harness.scores
    replay = harness.memory_tasks.collect("repeat8", 3000, seed=5)
    batches = [replay.sample(8, 128) for _ in range(8)]
    rows = {"paid": ([], []), "next": ([], [])}
    for batch in batches:
        previous = np.zeros_like(batch["action"])
        previous[:, 1:] = batch["action"][:, :-1]
        feature = np.eye(4)[previous]
        paid, valid = harness.memory_tasks.paid_answer(batch)
        upcoming, counts, lag = harness.memory_tasks.next_answer(batch)
        assert np.all(lag[counts] == 7)
        r, c = np.nonzero(counts)
        assert np.array_equal(batch["obs"][r, c - 7], upcoming[r, c])
        rows["paid"][0].append(feature[valid])
        rows["paid"][1].append(paid[valid])
        rows["next"][0].append(feature[counts])
        rows["next"][1].append(upcoming[counts])
    probes = {}
    for name, (x, y) in rows.items():
        x, y = np.concatenate(x), np.concatenate(y)
        half = len(y) // 2
        probes[name] = scores.ridge_probe(x[:half], y[:half], x[half:], y[half:], 4)
    assert 0.45 < probes["paid"] < 0.6, probes
    assert probes["next"] < 0.32, probes
