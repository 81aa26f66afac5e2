"""Tests for r2i_agent.agent: training on a fixed batch, compile-once, non-finite protection,
optimisers (official ``jaxutils.py``), and the actor/critic losses and imagination against float64
numpy
references (paper Appendix D; official ``agent.py``, ``jaxutils.py``).

Compiling a train step takes tens of seconds on a small CPU, so each agent is built and compiled
once per module (tiny sizes) and every test starts from a fresh ``init`` state.
"""

from __future__ import annotations

from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from gymnasium import spaces

from r2i_agent.actor_critic import ReturnNorm
from r2i_agent.agent import Agent, TrainState, guarded_update, split_key, world_model_optimizer
from r2i_agent.config import R2IConfig, get_preset
from r2i_agent.world_model import WorldModel, encode_action

B, T, OBS, N_ACT = 4, 16, 4, 3
S, K, D, P, H = 4, 4, 32, 16, 5


def tiny_config(sequence_model: str, policy_features: str = "full") -> R2IConfig:
    """The cpu preset shrunk, with the paper's world-model loss (which these tests check)."""
    return get_preset("cpu").override(
        head_features="output",
        reward_head="twohot",
        reward_outscale=0.0,
        reward_norm_floor=0.0,
        rep_scale=0.1,
        prior_stop_grad=False,
        imag_starts=0,
        head_layers=1,
        batch_size=B,
        batch_length=T,
        sequence_model=sequence_model,
        policy_features=policy_features,
        units=32,
        deter=D,
        stoch=S,
        classes=K,
        n_layers=1,
        state_size=P,
        encoder_units=32,
        head_units=32,
        actor_units=32,
        imag_horizon=H,
    )


class Setup(NamedTuple):
    agent: Agent
    init: Any  # jitted Agent.init


def _setup(sequence_model: str, **overrides: Any) -> Setup:
    agent = Agent(
        tiny_config(sequence_model).override(**overrides),
        spaces.Box(-1.0, 1.0, (OBS,), np.float32),
        spaces.Discrete(N_ACT),
    )
    return Setup(agent, jax.jit(agent.init))


@pytest.fixture(scope="module")
def s3m() -> Setup:
    return _setup("s3m")


@pytest.fixture(scope="module")
def gru() -> Setup:
    return _setup("gru")


@pytest.fixture(scope="module")
def s3m_cpu_loss() -> Setup:
    """The cpu preset's own world-model loss (config.py ``_cpu``)."""
    cpu = get_preset("cpu").world_model
    return _setup(
        "s3m",
        head_features=cpu.head_features,
        reward_head=cpu.reward_head,
        reward_outscale=cpu.reward_outscale,
        rep_scale=cpu.rep_scale,
        prior_stop_grad=cpu.prior_stop_grad,
        reward_norm_floor=cpu.reward_norm_floor,
    )


def make_batch(agent: Agent, seed: int) -> dict[str, np.ndarray]:
    """A replay-like batch: episode starts at t = 0 and mid-sequence, one termination."""
    rng = np.random.default_rng(seed)
    batch = agent.dummy_batch(B, T)
    batch["obs"] = rng.normal(0.0, 1.0, batch["obs"].shape).astype(np.float32)
    batch["action"] = rng.integers(0, N_ACT, batch["action"].shape)
    batch["reward"] = np.round(2 * batch["obs"][..., 0]).astype(np.float32)
    batch["is_first"][:, 0] = True
    batch["is_first"][1, 1 + seed % (T - 1)] = True
    batch["is_terminal"][2, 6] = batch["is_last"][2, 6] = True
    batch["is_first"][2, 7] = True
    return batch


def host_copy(tree: Any) -> Any:
    """Own numpy copies: ``train_step`` donates its input state."""
    return jax.tree.map(lambda x: np.array(x, copy=True), tree)


def train(setup: Setup, steps: int, seed: int = 0) -> tuple[TrainState, list[dict]]:
    batch = make_batch(setup.agent, seed)
    state = setup.init(jax.random.key(seed))
    history = []
    for i in range(steps):
        state, metrics = setup.agent.train_step(state, batch, jax.random.key(1000 + i))
        history.append(metrics)
    return state, jax.device_get(history)


# ------------------------------------------------------------------------------ training


@pytest.mark.parametrize("model_name", ["s3m", "gru", "s3m_cpu_loss"])
def test_train_steps_lower_world_model_loss(model_name: str, request: pytest.FixtureRequest):
    """Issue 3 "Training": 300 train steps on a fixed batch lower the world-model loss (Eq. 4)
    and its prediction terms, every metric stays finite and no update is skipped."""
    setup: Setup = request.getfixturevalue(model_name)
    steps = 300
    state, history = train(setup, steps)
    for i, metrics in enumerate(history):
        bad = [k for k, v in metrics.items() if not np.all(np.isfinite(v))]
        assert not bad, f"step {i}: non-finite {bad}"
    wm = np.array([m["loss/world_model"] for m in history])
    first, last = wm[:5].mean(), wm[-20:].mean()
    assert last < 0.7 * first, (first, last)
    for term in ("loss/dec/obs", "loss/rew"):
        series = np.array([m[term] for m in history])
        assert series[-20:].mean() < 0.7 * series[:5].mean(), term
    expected = {"loss/dec/obs", "loss/rew", "loss/con", "loss/dyn", "loss/rep"}
    assert expected <= set(history[0])
    wm_cfg = setup.agent.config.world_model
    for m in history[::50]:
        total = m["loss/dec/obs"] + m["loss/rew"] + m["loss/con"]
        total += wm_cfg.dyn_scale * m["loss/dyn"] + wm_cfg.rep_scale * m["loss/rep"]
        np.testing.assert_allclose(m["loss/world_model"], total, rtol=1e-5)
        assert m["loss/dyn"] >= 1.0 and m["loss/rep"] >= 1.0  # free bits
    assert int(state.updates) == steps
    np.testing.assert_array_equal(state.skipped, [0, 0, 0])
    assert history[-1]["train/skipped_updates"] == 0
    # The reward-RMS EMA of a fixed batch is that batch's RMS of symlog(r).
    r = make_batch(setup.agent, 0)["reward"].astype(np.float64)
    rms = np.sqrt(np.mean((np.sign(r) * np.log1p(np.abs(r))) ** 2))
    np.testing.assert_allclose(float(state.reward_rms), rms, rtol=1e-4)


def test_train_step_compiles_once(s3m: Setup) -> None:
    """Issue 3 §8: the train step compiles once and never retraces across calls with fresh
    batches (new arrays, new reset patterns, new keys) and the states it returns."""
    agent = s3m.agent
    state = s3m.init(jax.random.key(5))
    state, _ = agent.train_step(state, make_batch(agent, 1), jax.random.key(0))
    size = agent.train_step._cache_size()
    assert size == 1
    for i in range(12):
        batch = make_batch(agent, 100 + i)
        state, metrics = agent.train_step(state, batch, jax.random.key(i))
    jax.block_until_ready(metrics)
    assert agent.train_step._cache_size() == 1
    assert int(state.updates) == 13


def test_policy_step_compiles_once_and_resets(s3m: Setup) -> None:
    """Acting (official ``ssm_nets.py``): one compile per ``deterministic`` value; with is_first the
    carried state is irrelevant (reset to the learned initial state)."""
    agent = s3m.agent
    state = s3m.init(jax.random.key(6))
    params = (state.wm_params, state.actor_params)
    n = 3
    rng = np.random.default_rng(7)
    carry = agent.initial_carry(n)
    assert set(carry) == {"deter", "stoch", "logit", "hidden", "action"}
    garbage = {k: (rng.normal(size=v.shape) * 3).astype(v.dtype) for k, v in carry.items()}
    garbage["action"] = rng.integers(0, N_ACT, (n,))
    obs = {"obs": rng.normal(size=(n, OBS)).astype(np.float32)}
    first = np.ones(n, bool)
    key = jax.random.key(3)
    out_a, act_a = agent.policy_step(params, carry, obs, first, key, deterministic=True)
    out_b, act_b = agent.policy_step(params, garbage, obs, first, key, deterministic=True)
    np.testing.assert_array_equal(act_a, act_b)
    for k in ("deter", "logit", "hidden"):
        np.testing.assert_allclose(out_a[k], out_b[k], rtol=1e-6, atol=1e-6)
    # Without the reset the carry matters.
    out_c, _ = agent.policy_step(params, garbage, obs, ~first, key, deterministic=True)
    assert np.max(np.abs(np.asarray(out_c["deter"]) - np.asarray(out_a["deter"]))) > 1e-3
    carry = out_a
    for i in range(5):
        carry, action = agent.policy_step(params, carry, obs, ~first, jax.random.key(i))
        assert action.shape == (n,) and np.all((np.asarray(action) >= 0) & (action < N_ACT))
    assert agent.policy_step._cache_size() == 2  # deterministic True / False


@pytest.mark.parametrize("model_name", ["s3m", "gru"])
def test_acting_params_give_the_plain_parameters_results(
    model_name: str, request: pytest.FixtureRequest
) -> None:
    """``acting_params`` (the S3M's step kernels, computed once per update) is a speed-up
    only: ten policy steps from the same seed, carry and observations give the same states
    and actions as the plain parameters, with and without resets; the GRU gets its
    parameters back unchanged."""
    setup = request.getfixturevalue(model_name)
    agent = setup.agent
    state = setup.init(jax.random.key(11))
    plain = (state.wm_params, state.actor_params)
    assert set(state.wm_params) == {"params"}  # init stores no kernels in the train state
    acting = agent.acting_params(*plain)
    if model_name == "s3m":
        kernels = acting[0]["kernels"]["dynamics"]["stack"]["layer_0"]["ssm"]
        assert set(kernels) == {"Lambda_bar", "w_in", "w_out"}
        assert kernels["w_in"].shape == (32, 2 * P) and kernels["w_out"].shape == (2 * P, 32)
    else:
        assert set(acting[0]) == {"params"}
    rng = np.random.default_rng(12)
    n = 4
    carries = [agent.initial_carry(n)] * 2
    for i in range(10):
        obs = {"obs": rng.normal(size=(n, OBS)).astype(np.float32)}
        first = rng.random(n) < 0.2 if i else np.ones(n, bool)
        outs = [
            agent.policy_step(p, c, obs, first, jax.random.key(i), deterministic=i % 2 == 0)
            for p, c in zip((plain, acting), carries)
        ]
        (carry_a, act_a), (carry_b, act_b) = outs
        np.testing.assert_array_equal(act_a, act_b)
        for k in carry_a:
            np.testing.assert_allclose(carry_a[k], carry_b[k], rtol=1e-6, atol=1e-6, err_msg=k)
        carries = [carry_a, carry_b]


# --------------------------------------------------------------- non-finite protection


def test_nan_batch_leaves_parameters_unchanged(s3m: Setup) -> None:
    """Issue 3 §7: a non-finite update is skipped and counted, never applied."""
    agent = s3m.agent
    batch = make_batch(agent, 2)
    state = s3m.init(jax.random.key(7))
    state, _ = agent.train_step(state, batch, jax.random.key(0))  # non-trivial opt states
    before = host_copy(state)
    bad = {k: v.copy() for k, v in batch.items()}
    bad["obs"][1, 3, 0] = np.nan
    state, metrics = agent.train_step(state, bad, jax.random.key(1))
    after = host_copy(state)
    assert not np.isfinite(metrics["loss/world_model"])
    for field in (
        "wm_params",
        "wm_opt",
        "actor_params",
        "actor_opt",
        "critic_params",
        "critic_opt",
    ):
        jax.tree.map(np.testing.assert_array_equal, getattr(after, field), getattr(before, field))
    np.testing.assert_array_equal(after.skipped, before.skipped + np.array([1, 1, 1]))
    assert int(metrics["train/skipped_updates"]) == 3
    assert int(after.updates) == int(before.updates) + 1


def test_nan_batch_does_not_poison_later_updates(s3m: Setup) -> None:
    """After a skipped (non-finite) batch, training goes on normally: the return-norm state
    stays finite and the next clean batch updates every network."""
    agent = s3m.agent
    batch = make_batch(agent, 3)
    state = s3m.init(jax.random.key(8))
    state, _ = agent.train_step(state, batch, jax.random.key(0))
    bad = {k: v.copy() for k, v in batch.items()}
    bad["obs"][0, 5, 1] = np.nan
    state, _ = agent.train_step(state, bad, jax.random.key(1))
    assert np.isfinite(float(state.return_norm.low)) and np.isfinite(float(state.return_norm.high))
    skipped = np.asarray(state.skipped).copy()
    state, metrics = agent.train_step(state, batch, jax.random.key(2))
    np.testing.assert_array_equal(state.skipped, skipped)
    assert all(np.isfinite(v) for v in jax.device_get(metrics).values())


def test_split_key_is_jax_random_split() -> None:
    """The jitted host-side key stream gives jax.random.split's keys, in order."""
    key, ref = jax.random.key(7), jax.random.key(7)
    for _ in range(3):
        key, sub = split_key(key)
        ref, ref_sub = jax.random.split(ref)
        for a, b in ((key, ref), (sub, ref_sub)):
            np.testing.assert_array_equal(jax.random.key_data(a), jax.random.key_data(b))


def test_guarded_update() -> None:
    """Issue 3 §7: guarded_update applies finite updates and drops (and counts) non-finite ones
    (a NaN/inf gradient or a NaN loss)."""
    tx = optax.sgd(0.1)
    params = {"w": jnp.array([1.0, 2.0]), "b": jnp.array(3.0)}
    opt = tx.init(params)
    grads = {"w": jnp.array([1.0, -1.0]), "b": jnp.array(2.0)}
    new, _, skipped = guarded_update(tx, grads, opt, params, jnp.float32(0.5))
    np.testing.assert_allclose(new["w"], [0.9, 2.1], rtol=1e-6)
    np.testing.assert_allclose(new["b"], 2.8, rtol=1e-6)
    assert int(skipped) == 0
    for bad_grads, loss in (
        ({"w": jnp.array([np.nan, 0.0]), "b": jnp.array(1.0)}, jnp.float32(0.5)),
        ({"w": jnp.array([1.0, 0.0]), "b": jnp.array(np.inf)}, jnp.float32(0.5)),
        (grads, jnp.float32(np.nan)),
    ):
        new, _, skipped = guarded_update(tx, bad_grads, opt, params, loss)
        jax.tree.map(np.testing.assert_array_equal, new, params)
        assert int(skipped) == 1


def guarded_update_select(tx, grads, opt_state, params, loss):
    """The guarded update as it was up to this change (a select on every leaf), verbatim."""
    updates, new_opt = tx.update(grads, opt_state, params)
    new_params = optax.apply_updates(params, updates)
    leaves = jax.tree.leaves(grads)
    finite = jnp.isfinite(loss) & jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))
    keep = lambda new, old: jnp.where(finite, new, old)  # noqa: E731
    return (
        jax.tree.map(keep, new_params, params),
        jax.tree.map(keep, new_opt, opt_state),
        (~finite).astype(jnp.int32),
    )


def test_guarded_update_cond_equals_the_select_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """The lax.cond guard gives the old select path's results: three train steps of the agent
    (world model with its SSM parameter groups, actor, critic; Adam states included) from the
    same seed and batches, the second one holding a NaN (so one update is skipped). XLA
    fuses the two programs differently, so they agree to float32 rounding (1 ulp seen), not
    bit for bit."""
    import r2i_agent.agent as agent_module

    def run() -> Any:
        setup = _setup("s3m")
        state = setup.init(jax.random.key(0))
        for i in range(3):
            batch = make_batch(setup.agent, i)
            if i == 1:
                batch["obs"][0, 3, 0] = np.nan
            state, metrics = setup.agent.train_step(state, batch, jax.random.key(10 + i))
        return host_copy(state), jax.device_get(metrics)

    new_state, new_metrics = run()
    monkeypatch.setattr(agent_module, "guarded_update", guarded_update_select)
    old_state, old_metrics = run()
    close = partial(np.testing.assert_allclose, rtol=1e-5, atol=1e-8)
    jax.tree.map(close, new_state, old_state)
    jax.tree.map(close, new_metrics, old_metrics)
    assert int(new_state.updates) == 3
    assert int(new_state.skipped[0]) == 1  # the NaN batch's world-model update


def test_train_step_scans_agree() -> None:
    """The train step with the parallel scan and with the sequential one (what ``scan="auto"``
    picks on a CPU): the same seed, state and batch give the same losses and world-model
    gradients step by step, to float32 rounding (the two sum the recurrence in other orders).
    Checked on the metrics of three steps; the parameters after one step agree too."""
    runs = {}
    for scan in ("parallel", "sequential", "auto"):
        setup = _setup("s3m", scan=scan)
        state = setup.init(jax.random.key(0))
        history = []
        for i in range(3):
            state, metrics = setup.agent.train_step(state, make_batch(setup.agent, i),
                                                    jax.random.key(10 + i))  # fmt: skip
            history.append(jax.device_get(metrics))
            if i == 0:
                first = host_copy(state.wm_params)
        runs[scan] = history, first
    (par, par_first), (seq, seq_first) = runs["parallel"], runs["sequential"]
    for a, b in zip(par, seq):
        for k in a:
            np.testing.assert_allclose(a[k], b[k], rtol=2e-4, atol=1e-6, err_msg=k)
    jax.tree.map(partial(np.testing.assert_allclose, rtol=1e-4, atol=2e-6), par_first, seq_first)
    jax.tree.map(np.testing.assert_array_equal, runs["auto"], runs["sequential"])


# --------------------------------------------------------------------- optimisers (jaxutils.py)


def np_adam(grads: list[np.ndarray], lr: float, eps: float) -> list[np.ndarray]:
    """optax.scale_by_adam (b1 0.9, b2 0.999, eps outside the sqrt, bias-corrected) * -lr."""
    m = v = 0.0
    out = []
    for t, g in enumerate(grads, 1):
        m = 0.9 * m + 0.1 * g
        v = 0.999 * v + 0.001 * g**2
        out.append(-lr * (m / (1 - 0.9**t)) / (np.sqrt(v / (1 - 0.999**t)) + eps))
    return out


def np_clip(group: dict[str, np.ndarray], clip: float) -> dict[str, np.ndarray]:
    norm = np.sqrt(sum(np.sum(g**2) for g in group.values()))
    return {k: g * min(1.0, clip / norm) for k, g in group.items()}


def _fake_wm_params(rng: np.random.Generator) -> dict:
    return {
        "dynamics": {
            "stack": {
                "layer_0": {
                    "ssm": {"B": rng.normal(size=(3, 2, 2)), "Lambda_re": rng.normal(size=(3,))}
                }
            },
            "init_deter": rng.normal(size=(4,)),
        },
        "encoder": {
            "Dense_0": {"kernel": rng.normal(size=(2, 4))},
            "LayerNorm_0": {"scale": rng.normal(size=(4,)), "bias": rng.normal(size=(4,))},
        },
    }


def _flat(tree: dict, prefix: str = "") -> dict[str, np.ndarray]:
    out = {}
    for k, v in tree.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}/"))
        else:
            out[f"{prefix}{k}"] = np.asarray(v, np.float64)
    return out


def test_world_model_optimizer_matches_numpy() -> None:
    """Official ``jaxutils.py``: clip by global norm -> Adam(eps) -> x(-lr); every SSM parameter
    name
    (Lambda_re, B, ...) is its own group with its own clip; the rest share one clip."""
    cfg = get_preset("cpu").override(model_lr=1e-3, model_eps=1e-8, model_clip=1.0)
    tx = world_model_optimizer(cfg)
    rng = np.random.default_rng(0)
    params = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), _fake_wm_params(rng))
    opt = tx.init(params)
    grads_seq = [
        jax.tree.map(lambda x, s=s: jnp.asarray(s * rng.normal(size=x.shape), jnp.float32), params)
        for s in (30.0, 0.01, 5.0)
    ]
    got = []
    for grads in grads_seq:
        updates, opt = tx.update(grads, opt, params)
        got.append(_flat(jax.device_get(updates)))
    groups = {
        "B": ["dynamics/stack/layer_0/ssm/B"],
        "Lambda_re": ["dynamics/stack/layer_0/ssm/Lambda_re"],
    }
    flat_names = list(got[0])
    groups["default"] = [n for n in flat_names if n not in groups["B"] + groups["Lambda_re"]]
    clipped = {n: [] for n in flat_names}
    for grads in grads_seq:
        flat = _flat(jax.device_get(grads))
        for names in groups.values():
            for n, g in np_clip({n: flat[n] for n in names}, 1.0).items():
                clipped[n].append(g)
    for n in flat_names:
        ref = np_adam(clipped[n], 1e-3, 1e-8)
        for t in range(3):
            np.testing.assert_allclose(got[t][n], ref[t], rtol=2e-4, atol=1e-9, err_msg=n)
    # One clip over everything would give a different answer (the test can tell).
    name = "dynamics/stack/layer_0/ssm/B"
    joint = [np_clip(_flat(jax.device_get(g)), 1.0)[name] for g in grads_seq]
    alt = np_adam(joint, 1e-3, 1e-8)
    assert not np.allclose(alt[1], got[1][name], rtol=1e-2)


def _weight_decay_updates() -> dict[str, np.ndarray]:
    cfg = get_preset("cpu").override(model_lr=1e-2, model_weight_decay=0.5)
    tx = world_model_optimizer(cfg)
    params = jax.tree.map(
        lambda x: jnp.asarray(x, jnp.float32), _fake_wm_params(np.random.default_rng(1))
    )
    zeros = jax.tree.map(jnp.zeros_like, params)
    updates, _ = tx.update(zeros, tx.init(params), params)
    return {n: (u, _flat(jax.device_get(params))[n]) for n, u in _flat(updates).items()}


def test_world_model_weight_decay_on_kernels_not_ssm() -> None:
    """Official ``jaxutils.py``: decoupled weight decay (after Adam, before -lr) on kernels; never
    on the
    SSM parameter groups."""
    ups = _weight_decay_updates()
    u, p = ups["encoder/Dense_0/kernel"]
    np.testing.assert_allclose(u, -1e-2 * 0.5 * p, rtol=1e-5)
    for name in ("dynamics/stack/layer_0/ssm/B", "dynamics/stack/layer_0/ssm/Lambda_re"):
        np.testing.assert_array_equal(ups[name][0], 0.0)


def test_world_model_weight_decay_skips_norms_and_biases() -> None:
    """Official ``jaxutils.py``: no weight decay on LayerNorm scale/bias, biases, or init_*
    parameters."""
    ups = _weight_decay_updates()
    for name in ("encoder/LayerNorm_0/scale", "encoder/LayerNorm_0/bias", "dynamics/init_deter"):
        np.testing.assert_array_equal(ups[name][0], 0.0, err_msg=name)


def test_actor_critic_optimizers_match_numpy(s3m: Setup) -> None:
    """Official ``jaxutils.py`` / issue 3 §7: actor and critic use clip(actor_clip / critic_clip) ->
    Adam(ac_eps) -> -lr, each with its own clip (issue 19: mmaze clips them apart)."""
    ac = s3m.agent.config.actor_critic
    rng = np.random.default_rng(2)
    params = {"a": jnp.asarray(rng.normal(size=(5,)), jnp.float32)}
    scales = (1e4, 1e-2, 50.0)  # first step clipped at 100
    agent = Agent(s3m.agent.config.override(actor_clip=30.0, critic_clip=70.0),
                  s3m.agent.observation_space, s3m.agent.action_space)  # fmt: skip
    pairs = ((agent.actor_tx, ac.actor_lr, 30.0), (agent.critic_tx, ac.critic_lr, 70.0))
    for tx, lr, clip in pairs:
        opt = tx.init(params)
        grads = [s * rng.normal(size=(5,)) for s in scales]
        got = []
        for g in grads:
            u, opt = tx.update({"a": jnp.asarray(g, jnp.float32)}, opt, params)
            got.append(np.asarray(u["a"]))
        ref = np_adam([np_clip({"a": g}, clip)["a"] for g in grads], lr, ac.ac_eps)
        np.testing.assert_allclose(np.stack(got), np.stack(ref), rtol=2e-4, atol=1e-12)


# ---------------------------------------------- imagination, actor and critic (App. D)

BINS = np.linspace(-20.0, 20.0, 255)


def np_log_softmax(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, np.float64)
    m = x.max(-1, keepdims=True)
    return x - m - np.log(np.exp(x - m).sum(-1, keepdims=True))


def np_symexp(x: np.ndarray) -> np.ndarray:
    return np.sign(x) * np.expm1(np.abs(x))


def np_twohot_mean(logits: np.ndarray) -> np.ndarray:
    return np_symexp(np.sum(np.exp(np_log_softmax(logits)) * BINS, -1))


def np_twohot(value: np.ndarray) -> np.ndarray:
    y = np.clip(np.sign(value) * np.log1p(np.abs(np.asarray(value, np.float64))), -20.0, 20.0)
    k = np.minimum(np.floor((y + 20.0) / (40.0 / 254)).astype(int), 253)
    w = (y - BINS[k]) / (BINS[k + 1] - BINS[k])
    out = np.zeros((*y.shape, 255))
    np.put_along_axis(out, k[..., None], (1 - w)[..., None], -1)
    np.put_along_axis(out, k[..., None] + 1, w[..., None], -1)
    return out


def np_features(states: dict, kind: str) -> np.ndarray:
    """Official ``actor.inputs``: z flattened, h, x as [Re, Im] interleaved, layer-major."""
    z = np.asarray(states["stoch"]).reshape((*states["stoch"].shape[:-2], -1))
    h = np.asarray(states["deter"])
    x = np.asarray(states["hidden"])
    x = np.stack([x.real, x.imag], -1).reshape((*x.shape[:-2], -1))
    parts = {"output": [z, h], "hidden": [z, x], "full": [z, h, x]}[kind]
    return np.concatenate(parts, -1).astype(np.float32)


def _noisy(tree: Any, scale: float, seed: int) -> Any:
    leaves, treedef = jax.tree.flatten(tree)
    rng = np.random.default_rng(seed)
    return jax.tree.unflatten(
        treedef, [x + jnp.asarray(scale * rng.normal(size=x.shape), x.dtype) for x in leaves]
    )


def _start_states(agent: Agent, wm_params: Any, n: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    init = agent.wm.apply(wm_params, (n,), method=WorldModel.initial)
    return {
        "deter": jnp.asarray(rng.normal(size=(n, D)), jnp.float32),
        "stoch": jnp.asarray(np.eye(K)[rng.integers(0, K, (n, S))], jnp.float32),
        "logit": init["logit"],
        "hidden": jnp.asarray(rng.normal(size=(n, 1, P)) + 1j * rng.normal(size=(n, 1, P))).astype(
            jnp.complex64
        ),
    }


@pytest.fixture(scope="module")
def imagined(s3m: Setup) -> dict[str, Any]:
    """A trained-looking state (perturbed heads/critic), start states and one imagined rollout."""
    agent = s3m.agent
    state = s3m.init(jax.random.key(9))
    state = state._replace(
        wm_params=_noisy(state.wm_params, 0.3, 1),
        critic_params=_noisy(state.critic_params, 0.3, 2),
        slow_critic_params=_noisy(state.critic_params, 0.3, 3),
        return_norm=ReturnNorm(jnp.float32(-3.0), jnp.float32(4.0)),
    )
    n = 6
    start = _start_states(agent, state.wm_params, n, seed=4)
    key = jax.random.key(10)
    traj = jax.jit(agent.imagine)(state.wm_params, state.actor_params, start, key)
    return {"state": state, "start": start, "traj": traj, "key": key, "n": n}


def test_imagination_alignment(s3m: Setup, imagined: dict) -> None:
    """Official ``agent.py`` imagination: H + 1 states from the start state, a_t ~ pi(s_t) and
    s_{t+1} = img_step(s_t,
    a_t) in one-step SSM mode (deterministic parts h, x, prior logits checked)."""
    agent, traj, start, n = s3m.agent, imagined["traj"], imagined["start"], imagined["n"]
    wm_params = imagined["state"].wm_params
    assert traj.states["deter"].shape == (H + 1, n, D)
    assert traj.states["hidden"].shape == (H + 1, n, 1, P)
    assert traj.actions.shape == (H, n)
    for k, v in start.items():
        np.testing.assert_array_equal(traj.states[k][0], v)
    actions = np.asarray(traj.actions)
    assert np.all((actions >= 0) & (actions < N_ACT))
    img_step = jax.jit(
        lambda p, s, a: agent.wm.apply(
            p, s, encode_action(agent.act_spec, a), jax.random.key(0), method=WorldModel.img_step
        )
    )
    for t in range(H):
        state_t = {k: v[t] for k, v in traj.states.items()}
        nxt = img_step(wm_params, state_t, traj.actions[t])
        for k in ("deter", "hidden", "logit"):
            np.testing.assert_allclose(
                nxt[k], traj.states[k][t + 1], rtol=1e-5, atol=1e-5, err_msg=f"{k} t={t}"
            )


def test_actor_loss_matches_numpy(s3m: Setup, imagined: dict) -> None:
    """Paper Appendix D, official ``agent.py``, discrete actions: rewards and values are
    twohot means, cont_0 = 1 - is_terminal(start) and cont_t = mode of the continue head,
    lambda-returns from the online critic, weights cumprod(gamma c)/gamma, scale max(1, EMA of
    P95 - P5), loss = -mean(w (log pi(a) sg(R - v) / S + 3e-4 H[pi]))."""
    agent = s3m.agent
    cfg = agent.config.actor_critic
    state, traj, start, n = imagined["state"], imagined["traj"], imagined["start"], imagined["n"]
    start_cont = np.ones(n, np.float32)
    start_cont[1] = 0.0
    loss, aux = jax.jit(agent._actor_loss)(
        state.actor_params,
        state,
        state.wm_params,
        start,
        jnp.asarray(start_cont),
        imagined["key"],
        traj,
    )
    _, returns, weight, norm, metrics = aux

    states = jax.device_get(traj.states)
    feat = np_features(states, agent.feature_kind)
    rew_logits, cont_logit = agent.wm.apply(
        state.wm_params, jnp.asarray(np_features(states, "output")), method=WorldModel.heads
    )
    reward = np_twohot_mean(rew_logits)
    cont = (np.asarray(cont_logit) > 0).astype(np.float64)
    cont[0] = start_cont
    value = np_twohot_mean(agent.critic.apply(state.critic_params, jnp.asarray(feat)))
    ref_ret = np.zeros((H, n))
    nxt = value[H]
    for t in reversed(range(H)):
        nxt = reward[t + 1] + cfg.gamma * cont[t + 1] * (
            (1 - cfg.lam) * value[t + 1] + cfg.lam * nxt
        )
        ref_ret[t] = nxt
    ref_w = np.cumprod(cfg.gamma * cont, 0)[:-1] / cfg.gamma
    low = 0.99 * -3.0 + 0.01 * np.percentile(ref_ret, 5)
    high = 0.99 * 4.0 + 0.01 * np.percentile(ref_ret, 95)
    scale = max(1.0, high - low)
    adv = (ref_ret - value[:-1]) / scale
    raw = np.asarray(agent.actor.apply(state.actor_params, jnp.asarray(feat[:-1])), np.float64)
    probs = 0.99 * np.exp(np_log_softmax(raw)) + 0.01 / N_ACT
    logp = np.log(np.take_along_axis(probs, np.asarray(traj.actions)[..., None], -1)[..., 0])
    ent = -np.sum(probs * np.log(probs), -1)
    ref_loss = -np.mean(ref_w * (logp * adv + cfg.entropy * ent))

    assert (cont[1:] == 0).any() and (cont[1:] == 1).any()  # both continue and terminate
    np.testing.assert_allclose(returns, ref_ret, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(weight, ref_w, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose([norm.low, norm.high], [low, high], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(metrics["actor/return_scale"], scale, rtol=1e-5)
    assert scale > 1.0
    np.testing.assert_allclose(loss, ref_loss, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(metrics["actor/entropy"], ent.mean(), rtol=1e-5)


def test_critic_loss_matches_numpy(s3m: Setup, imagined: dict) -> None:
    """Official ``agent.py``: mean_t w_t [-log p(twohot(sg R_t)) - 1.0 log p(twohot(mean of slow
    critic))]."""
    agent = s3m.agent
    state = imagined["state"]
    rng = np.random.default_rng(11)
    feat = rng.normal(size=(H, 7, S * K + D + 2 * P)).astype(np.float32)
    returns = (5 * rng.normal(size=(H, 7))).astype(np.float32)
    weight = rng.uniform(0, 1, (H, 7)).astype(np.float32)
    loss = jax.jit(agent._critic_loss)(
        state.critic_params, state.slow_critic_params, feat, returns, weight
    )
    logp = np_log_softmax(agent.critic.apply(state.critic_params, jnp.asarray(feat)))
    slow = np_twohot_mean(agent.critic.apply(state.slow_critic_params, jnp.asarray(feat)))
    nll = -np.sum(np_twohot(returns) * logp, -1)
    reg = -np.sum(np_twohot(slow) * logp, -1)
    np.testing.assert_allclose(loss, np.mean(weight * (nll + 1.0 * reg)), rtol=1e-5)


def test_slow_critic_ema(s3m: Setup) -> None:
    """Official ``agent.py``: slow <- 0.98 slow + 0.02 online after every update, starting as a
    copy."""
    agent = s3m.agent
    state = s3m.init(jax.random.key(12))
    jax.tree.map(np.testing.assert_array_equal, state.slow_critic_params, state.critic_params)
    state = state._replace(slow_critic_params=_noisy(state.critic_params, 0.1, 5))
    slow_before = host_copy(state.slow_critic_params)
    state, _ = agent.train_step(state, make_batch(agent, 4), jax.random.key(3))
    expected = jax.tree.map(
        lambda s, o: 0.98 * s + 0.02 * np.asarray(o, np.float64), slow_before, state.critic_params
    )
    jax.tree.map(
        lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7),
        state.slow_critic_params,
        expected,
    )


def test_imag_starts_subsamples_the_posterior_states() -> None:
    """``imag_starts=n`` imagines from n of the B*T posterior states (0, the default: all)."""
    seen: list[int] = []
    for n_starts, expected in ((0, B * T), (8, 8)):
        cfg = tiny_config("s3m").override(imag_starts=n_starts)
        agent = Agent(cfg, spaces.Box(-1.0, 1.0, (OBS,), np.float32), spaces.Discrete(N_ACT))
        imagine = agent.imagine

        def recording(wm_params, actor_params, start, key, imagine=imagine):
            seen.append(start["deter"].shape[0])
            return imagine(wm_params, actor_params, start, key)

        agent.imagine = recording
        state = agent.init(jax.random.key(0))
        state, metrics = agent.train_step(state, make_batch(agent, 0), jax.random.key(1))
        assert all(np.isfinite(v).all() for v in jax.device_get(metrics).values())
        assert seen[-1] == expected
    with pytest.raises(ValueError, match="imag_starts"):
        tiny_config("s3m").override(imag_starts=-1)


@pytest.mark.parametrize("sequence_model", ["s3m", "gru"])
def test_initial_carry_reuses_the_shapes_of_the_init_trace(
    sequence_model: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Construction traces _init once: the carry's shapes come from that trace (issue 16.2)."""
    fresh = _setup(sequence_model).agent
    before = fresh.initial_carry(3)  # no init yet: one eval_shape of _init
    agent = _setup(sequence_model).agent
    state = agent.init(jax.random.key(0))
    with monkeypatch.context() as patch:
        patch.setattr(jax, "eval_shape", lambda *a, **k: pytest.fail("traced _init again"))
        carry = agent.initial_carry(3)
    initial = agent.wm.apply(state.wm_params, (3,), method=WorldModel.initial)
    assert set(carry) == set(initial) | {"action"} == set(before)
    for key, value in initial.items():
        assert carry[key].shape == value.shape == before[key].shape
        assert carry[key].dtype == value.dtype
