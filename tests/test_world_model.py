"""Tests for r2i_agent.world_model and r2i_agent.sequence (paper §3.1 Eq. 1-4; official
``ssm_nets.py``, ``actor.inputs``,
``nets.py``, ``agent.py``).

* Parallel observe == stepping the acting path (``obs_step``) through the same sequence with the
  same resets, for the S3M (random mid-sequence ``is_first``, non-zero learned initial state) and
  the GRU-RSSM. The posterior samples z_t of the sequence pass are fed to the stepped path, so
  every compared quantity (h_t, x_t, prior logits, posterior logits) is deterministic. The same
  harness is run with deliberately wrong references (reset one step early, z_{t-1} or a_{t-1}
  not masked at ``is_first``) to prove that the comparison would catch those defects.
* The world-model loss against a float64 numpy recomputation of Eq. 4 from the network outputs,
  free bits max(1, KL) in constructed regimes, and the exact set of loss terms.
* Policy/critic features (official ``actor.inputs``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium import spaces

from r2i_agent.config import SSMConfig, WorldModelConfig, get_preset
from r2i_agent.spaces import action_spec, obs_spec
from r2i_agent.world_model import WorldModel, features, observe, world_model_loss

B, T, N_ACT, OBS = 3, 13, 3, 5
S, K, D, L, P = 4, 4, 16, 2, 16


def wm_config(sequence_model: str) -> WorldModelConfig:
    return WorldModelConfig(
        sequence_model=sequence_model,
        units=16,
        deter=D,
        stoch=S,
        classes=K,
        ssm=SSMConfig(n_layers=L, state_size=P, n_blocks=8, scan="parallel"),
        encoder_layers=1,
        encoder_units=16,
        decoder_layers=1,
        decoder_units=16,
        head_layers=1,
        head_units=16,
    )


def _map_named(params: Any, fn: Callable[[str, np.ndarray], np.ndarray]) -> Any:
    def leaf(path: tuple, x: jax.Array) -> jax.Array:
        return jnp.asarray(fn(jax.tree_util.keystr(path), np.asarray(x)), x.dtype)

    return jax.tree_util.tree_map_with_path(leaf, params)


def _perturb_initial_state(params: Any, seed: int, expected: int) -> Any:
    """Move the learned initial state (init_deter, init_hidden_re/im) away from zero."""
    rng = np.random.default_rng(seed)
    names = ("init_deter", "init_hidden_re", "init_hidden_im")
    hit: list[str] = []

    def fn(path: str, x: np.ndarray) -> np.ndarray:
        if any(f"['{n}']" in path for n in names):
            hit.append(path)
            return x + rng.normal(0.0, 0.7, x.shape)
        return x

    out = _map_named(params, fn)
    assert len(hit) == expected, hit
    return out


class Model:
    """A tiny world model with its jitted entry points."""

    def __init__(self, sequence_model: str, obs_space: spaces.Space | None = None) -> None:
        self.obs_space = obs_space or spaces.Box(-1.0, 1.0, (OBS,), np.float32)
        self.wm = WorldModel(
            wm_config(sequence_model), obs_spec(self.obs_space), action_spec(spaces.Discrete(N_ACT))
        )
        wm = self.wm
        dummy = {k.name: np.zeros((1, 2, *k.shape), k.dtype) for k in obs_spec(self.obs_space).keys}

        def init(key: jax.Array) -> Any:
            act, first = jnp.zeros((1, 2), jnp.int32), jnp.ones((1, 2), bool)
            return wm.init(key, dummy, act, first, key, method=WorldModel.init_all)

        params = jax.jit(init)(jax.random.key(0))
        self.params = _perturb_initial_state(params, 1, 3 if sequence_model == "s3m" else 1)
        self.encode = jax.jit(lambda p, o: wm.apply(p, o, 2, method=WorldModel.encode))
        self.initial = jax.jit(lambda p: wm.apply(p, (B,), method=WorldModel.initial))
        self.observe = jax.jit(lambda p, e, a, f, s0, k: observe(wm, p, e, a, f, s0, k))
        self.obs_step = jax.jit(
            lambda p, s, a, e, f, k: wm.apply(p, s, a, e, f, k, method=WorldModel.obs_step)
        )
        self.loss = jax.jit(lambda p, b, k: world_model_loss(p, wm, b, k))
        self.decode = jax.jit(lambda p, f: wm.apply(p, f, method=WorldModel.decode))
        self.heads = jax.jit(lambda p, f: wm.apply(p, f, method=WorldModel.heads))


@pytest.fixture(scope="module")
def s3m() -> Model:
    return Model("s3m")


@pytest.fixture(scope="module")
def gru() -> Model:
    return Model("gru")


def _is_first() -> np.ndarray:
    """Row 0: resets at 0, mid-sequence (two in a row) and at T-1. Row 1: no reset at all (the
    carried state0 flows in). Row 2: random resets."""
    flags = np.zeros((B, T), bool)
    flags[0, [0, 4, 5, 9, T - 1]] = True
    rng = np.random.default_rng(2)
    flags[2] = rng.random(T) < 0.35
    flags[2, [0, 7]] = True
    return flags


def _sequence(model: Model, seed: int) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    obs = {"obs": rng.normal(0.0, 1.0, (B, T, OBS)).astype(np.float32)}
    prev_action = np.eye(N_ACT, dtype=np.float32)[rng.integers(0, N_ACT, (B, T))]  # never zero
    state0 = dict(model.initial(model.params))
    state0["deter"] = jnp.asarray(rng.normal(size=(B, D)), jnp.float32)
    state0["stoch"] = jnp.asarray(np.eye(K)[rng.integers(0, K, (B, S))], jnp.float32)
    if "hidden" in state0:
        hidden = rng.normal(size=(B, L, P)) + 1j * rng.normal(size=(B, L, P))
        state0["hidden"] = jnp.asarray(hidden, jnp.complex64)
    return {
        "embed": model.encode(model.params, obs),
        "prev_action": jnp.asarray(prev_action),
        "is_first": jnp.asarray(_is_first()),
        "state0": state0,
    }


def _step_through(
    model: Model, seq: dict[str, Any], post_stoch: jax.Array, mutation: str | None = None
) -> dict[str, np.ndarray]:
    """Step ``obs_step`` over T, feeding the sequence pass's posterior samples as z_t.

    ``mutation`` builds a deliberately wrong reference: "early" resets at t-1 instead of t,
    "stoch" / "action" leave z_{t-1} / a_{t-1} unmasked at an episode start.
    """
    params = model.params
    initial = model.initial(params)
    flags = np.asarray(seq["is_first"])
    if mutation == "early":
        flags = np.concatenate([flags[:, 1:], np.zeros((B, 1), bool)], 1)
    carry = seq["state0"]
    out: dict[str, list] = {"deter": [], "prior_logit": [], "post_logit": [], "hidden": []}
    for t in range(T):
        first = jnp.asarray(flags[:, t])
        action = seq["prev_action"][:, t]
        if mutation in ("stoch", "action"):
            # Reset everything by hand except the entry left unmasked, then step without reset.
            mask = first[:, None]
            keep = {k: v for k, v in initial.items() if not (mutation == "stoch" and k == "stoch")}
            carry = {
                k: (
                    jnp.where(mask.reshape(mask.shape + (1,) * (v.ndim - 2)), keep[k], v)
                    if k in keep
                    else v
                )
                for k, v in carry.items()
            }
            if mutation == "stoch":
                action = jnp.where(mask, 0.0, action)
            first = jnp.zeros_like(first)
        key = jax.random.key(100 + t)
        post, prior = model.obs_step(params, carry, action, seq["embed"][:, t], first, key)
        out["deter"].append(prior["deter"])
        out["prior_logit"].append(prior["logit"])
        out["post_logit"].append(post["logit"])
        np.testing.assert_array_equal(post["deter"], prior["deter"])
        if "hidden" in prior:
            out["hidden"].append(prior["hidden"])
            np.testing.assert_array_equal(post["hidden"], prior["hidden"])
        carry = {**post, "stoch": post_stoch[:, t]}
    return {k: np.stack([np.asarray(x) for x in v], 1) for k, v in out.items() if v}


def _parallel(model: Model, seq: dict[str, Any]) -> tuple[dict[str, np.ndarray], jax.Array]:
    post, prior = model.observe(
        model.params,
        seq["embed"],
        seq["prev_action"],
        seq["is_first"],
        seq["state0"],
        jax.random.key(7),
    )
    for k in prior:
        if k != "stoch" and k != "logit":
            np.testing.assert_array_equal(post[k], prior[k])
    out = {
        "deter": np.asarray(prior["deter"]),
        "prior_logit": np.asarray(prior["logit"]),
        "post_logit": np.asarray(post["logit"]),
    }
    if "hidden" in prior:
        out["hidden"] = np.asarray(prior["hidden"])
    return out, post["stoch"]


def _max_err(a: dict[str, np.ndarray], b: dict[str, np.ndarray], key: str) -> float:
    return float(np.max(np.abs(a[key] - b[key])))


@pytest.mark.parametrize("model_name", ["s3m", "gru"])
def test_parallel_observe_equals_stepped_acting_path(
    model_name: str, request: pytest.FixtureRequest
) -> None:
    """Issue 3 "world model" test; official ``ssm_nets.py``: the sequence pass used for
    training equals the one-step acting path with resets, for h_t, x_t (all layers), prior and
    posterior logits, with mid-sequence resets and a non-zero learned initial state."""
    model: Model = request.getfixturevalue(model_name)
    seq = _sequence(model, seed=3)
    par, post_stoch = _parallel(model, seq)
    assert par["deter"].shape == (B, T, D) and par["prior_logit"].shape == (B, T, S, K)
    if model_name == "s3m":
        assert par["hidden"].shape == (B, T, L, P) and par["hidden"].dtype == np.complex64
    ref = _step_through(model, seq, post_stoch)
    assert set(ref) == set(par)
    for key in ref:
        np.testing.assert_allclose(par[key], ref[key], rtol=1e-5, atol=1e-5, err_msg=key)

    # The harness is sensitive: each classic defect makes the reference disagree by far more
    # than the tolerance, at the reset steps (so the test above would have failed).
    flags = np.asarray(seq["is_first"])
    initial_stoch = np.asarray(model.initial(model.params)["stoch"])
    mid = [(b, t) for b in range(B) for t in range(1, T) if flags[b, t]]
    assert any(
        not np.array_equal(np.asarray(post_stoch)[b, t - 1], initial_stoch[b]) for b, t in mid
    )
    for mutation in ("early", "stoch", "action"):
        wrong = _step_through(model, seq, post_stoch, mutation)
        assert _max_err(par, wrong, "deter") > 1e-2, mutation
        assert _max_err(par, wrong, "prior_logit") > 1e-2, mutation
        if model_name == "s3m" and mutation == "early":
            assert _max_err(par, wrong, "hidden") > 1e-2


def test_reset_makes_history_irrelevant(s3m: Model) -> None:
    """Official ``ssm_nets.py``: after is_first[t] the outputs from t on do not depend on the
    carried state or on anything before t."""
    seq = _sequence(s3m, seed=4)
    par, post_stoch = _parallel(s3m, seq)
    other = _sequence(s3m, seed=5)  # different state0, embeddings and actions
    t0 = 4  # is_first[0, 4] is True
    assert bool(seq["is_first"][0, t0])
    mixed = dict(seq)
    mixed["embed"] = seq["embed"].at[:, :t0].set(other["embed"][:, :t0])
    mixed["prev_action"] = seq["prev_action"].at[:, :t0].set(other["prev_action"][:, :t0])
    mixed["state0"] = other["state0"]
    ref = _step_through(s3m, mixed, post_stoch.at[:, :t0].set(0.0))
    for key in par:
        np.testing.assert_allclose(par[key][0, t0:], ref[key][0, t0:], rtol=1e-5, atol=1e-5)
    assert np.max(np.abs(par["deter"][1, t0:] - ref["deter"][1, t0:])) > 1e-2  # row 1: no reset


def test_initial_state(s3m: Model) -> None:
    """Official ``ssm_nets.py``: deter0 = tanh(w), stoch0 = prior mode at deter0 (one-hot), hidden0
    = w_re + i
    w_im, broadcast over the batch."""
    init = s3m.initial(s3m.params)
    dyn = s3m.params["params"]["dynamics"]
    np.testing.assert_allclose(
        init["deter"],
        np.broadcast_to(np.tanh(np.asarray(dyn["init_deter"], np.float64)), (B, D)),
        rtol=1e-6,
    )
    hidden = np.asarray(dyn["init_hidden_re"]) + 1j * np.asarray(dyn["init_hidden_im"])
    np.testing.assert_allclose(init["hidden"], np.broadcast_to(hidden, (B, L, P)), rtol=1e-6)
    np.testing.assert_array_equal(
        init["stoch"], np.eye(K)[np.argmax(np.asarray(init["logit"]), -1)]
    )
    assert np.abs(hidden).max() > 0.1  # the test runs with a non-zero initial state


# ------------------------------------------------------------------------- loss (Eq. 4)

LOSS_KEYS = {"loss/dec/obs", "loss/rew", "loss/con", "loss/dyn", "loss/rep"}


def _batch(seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    is_first = _is_first()
    is_first[:, 0] = True
    return {
        "obs": rng.normal(0.0, 2.0, (B, T, OBS)).astype(np.float32),
        "action": rng.integers(0, N_ACT, (B, T)).astype(np.int32),
        "reward": (rng.normal(size=(B, T)) * 10.0 ** rng.uniform(-1, 2, (B, T))).astype(np.float32),
        "is_first": is_first,
        "is_last": np.zeros((B, T), bool),
        "is_terminal": rng.random((B, T)) < 0.3,
    }


def _scale_leaf(params: Any, name: str, scale: float, noise: float = 0.0, seed: int = 0) -> Any:
    rng = np.random.default_rng(seed)
    return _map_named(
        params,
        lambda path, x: x * scale + noise * rng.normal(size=x.shape) if name in path else x,
    )


def np_log_softmax(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, np.float64)
    m = x.max(-1, keepdims=True)
    return x - m - np.log(np.exp(x - m).sum(-1, keepdims=True))


def np_symlog(x: np.ndarray) -> np.ndarray:
    return np.sign(x) * np.log1p(np.abs(np.asarray(x, np.float64)))


def np_twohot(value: np.ndarray, n: int = 255) -> np.ndarray:
    bins = np.linspace(-20.0, 20.0, n)
    y = np.clip(np_symlog(value), -20.0, 20.0)
    k = np.minimum(np.floor((y + 20.0) / (40.0 / (n - 1))).astype(int), n - 2)
    w = (y - bins[k]) / (bins[k + 1] - bins[k])
    out = np.zeros((*y.shape, n))
    np.put_along_axis(out, k[..., None], (1 - w)[..., None], -1)
    np.put_along_axis(out, k[..., None] + 1, w[..., None], -1)
    return out


def np_world_model_terms(model: Model, params: Any, batch: dict, key: jax.Array) -> dict:
    """Eq. 4 / official ``nets.py``, ``agent.py`` in float64 numpy from the network outputs
    (posterior, prior, decoder,
    reward and continue logits): per-(B, T) terms."""
    embed = model.encode(params, {"obs": batch["obs"]})
    prev = np.zeros((B, T, N_ACT), np.float32)
    prev[:, 1:] = np.eye(N_ACT)[batch["action"][:, :-1]]
    state0 = model.initial(params)
    post, prior = model.observe(params, embed, prev, batch["is_first"], state0, key)
    feat = np.concatenate([np.asarray(post["stoch"]).reshape(B, T, -1), post["deter"]], -1)
    recon = np.asarray(model.decode(params, jnp.asarray(feat, jnp.float32))["obs"], np.float64)
    rew_logits, cont_logit = (np.asarray(x, np.float64) for x in model.heads(params, feat))
    lq, lp = np_log_softmax(post["logit"]), np_log_softmax(prior["logit"])
    kl = np.sum(np.exp(lq) * (lq - lp), (-2, -1))
    cont = 1.0 - batch["is_terminal"].astype(np.float64)
    log_sig = -np.logaddexp(0.0, -cont_logit)
    log_one_minus = -np.logaddexp(0.0, cont_logit)
    return {
        "post": post,
        "kl": kl,
        "dec/obs": np.sum((recon - np_symlog(batch["obs"])) ** 2, -1),
        "rew": -np.sum(np_twohot(batch["reward"]) * np_log_softmax(rew_logits), -1),
        "con": -(cont * log_sig + (1 - cont) * log_one_minus),
        "dyn": np.maximum(kl, 1.0),
        "rep": np.maximum(kl, 1.0),
    }


@pytest.mark.parametrize("regime", ["init", "uniform", "sharp"])
def test_world_model_loss_matches_numpy(s3m: Model, regime: str) -> None:
    """Paper Eq. 4, official ``nets.py``, ``agent.py``: loss = mean_{B,T}[symlog-MSE (summed) +
    twohot reward NLL +
    Bernoulli(1 - is_terminal) NLL + 0.5 max(1, KL_dyn) + 0.1 max(1, KL_rep)], checked term by
    term in float64. Regimes: "uniform" (KL = 0 everywhere, so dyn = rep = free_nats = 1),
    "sharp" (KL > 1 everywhere, so dyn = KL) and "init" (mixed)."""
    params = _scale_leaf(s3m.params, "['reward_head']['Dense_1']", 1.0, noise=0.3, seed=1)
    if regime == "uniform":
        params = _scale_leaf(params, "_stats']", 0.0)
    elif regime == "sharp":
        params = _scale_leaf(params, "['obs_stats']", 30.0)
    batch = _batch(seed=6)
    key = jax.random.key(11)
    loss, (metrics, post) = s3m.loss(params, batch, key)
    ref = np_world_model_terms(s3m, params, batch, key)
    np.testing.assert_allclose(post["stoch"], ref["post"]["stoch"], atol=1e-6)  # same samples

    assert {k for k in metrics if k.startswith("loss/")} == LOSS_KEYS
    assert all(np.shape(v) == () for v in metrics.values())
    for name in ("dec/obs", "rew", "con", "dyn", "rep"):
        np.testing.assert_allclose(
            metrics[f"loss/{name}"], ref[name].mean(), rtol=2e-5, atol=1e-5, err_msg=name
        )
    np.testing.assert_allclose(metrics["wm/kl_dyn"], ref["kl"].mean(), rtol=2e-5, atol=1e-6)
    np.testing.assert_allclose(metrics["wm/kl_rep"], ref["kl"].mean(), rtol=2e-5, atol=1e-6)
    total = sum(ref[n].mean() for n in ("dec/obs", "rew", "con")) + 0.5 * ref["dyn"].mean()
    total += 0.1 * ref["rep"].mean()
    np.testing.assert_allclose(loss, total, rtol=2e-5)
    # The total equals the terms recombined with the scales.
    m = {k: float(v) for k, v in metrics.items()}
    recombined = m["loss/dec/obs"] + m["loss/rew"] + m["loss/con"]
    recombined += 0.5 * m["loss/dyn"] + 0.1 * m["loss/rep"]
    np.testing.assert_allclose(float(loss), recombined, rtol=1e-6)

    # Free bits: dyn, rep >= free_nats = 1 always; = 1 where KL < 1; = KL where KL > 1.
    assert m["loss/dyn"] >= 1.0 and m["loss/rep"] >= 1.0
    if regime == "uniform":
        assert ref["kl"].max() < 1e-5
        assert m["loss/dyn"] == 1.0 and m["loss/rep"] == 1.0
    elif regime == "sharp":
        assert ref["kl"].min() > 1.0
        np.testing.assert_allclose(m["loss/dyn"], m["wm/kl_dyn"], rtol=1e-6)
        np.testing.assert_allclose(m["loss/rep"], m["wm/kl_rep"], rtol=1e-6)
    else:
        assert (ref["kl"] < 1).any() and (ref["kl"] > 1).any()
        assert m["loss/dyn"] > max(1.0, m["wm/kl_dyn"])


def test_free_bits_gradients(s3m: Model) -> None:
    """Official ``nets.py``: rep = KL(q || sg(p)) sends no gradient to the prior head, dyn =
    KL(sg(q) || p)
    trains it; below 1 nat (free bits, max(1, KL)) neither term has any gradient."""
    batch = _batch(seed=8)
    key = jax.random.key(12)

    def term(params: Any, name: str) -> jax.Array:
        return world_model_loss(params, s3m.wm, batch, key)[1][0][f"loss/{name}"]

    @jax.jit
    def grads(params: Any) -> tuple[Any, Any]:
        return jax.grad(term)(params, "dyn"), jax.grad(term)(params, "rep")

    def norms(g: Any) -> dict[str, float]:
        return {k: float(tree_norm(g["params"]["dynamics"][k])) for k in ("obs_stats", "img_stats")}

    sharp = _scale_leaf(s3m.params, "['obs_stats']", 30.0)
    dyn, rep = map(norms, grads(sharp))
    assert dyn["img_stats"] > 1e-4
    assert rep["obs_stats"] > 1e-4 and rep["img_stats"] == 0.0
    uniform = _scale_leaf(s3m.params, "_stats']", 0.0)
    for g in grads(uniform):
        assert float(tree_norm(g)) == 0.0


def tree_norm(tree: Any) -> jax.Array:
    return jnp.sqrt(sum(jnp.sum(x**2) for x in jax.tree.leaves(tree)))


def test_dict_observation_loss_terms() -> None:
    """Official ``agent.py`` with a Dict observation: one decoder term per key;
    Discrete/MultiDiscrete
    targets are one-hot vectors, symlogged like the vectors (0 or log 2) as in the official code
    (issue 19; ``symlog_onehot``), with the squared error summed."""
    space = spaces.Dict(
        {
            "vec": spaces.Box(-1.0, 1.0, (OBS,), np.float32),
            "cat": spaces.Discrete(4),
            "md": spaces.MultiDiscrete([2, 3]),
        }
    )
    model = Model("gru", space)
    rng = np.random.default_rng(9)
    batch = _batch(seed=9)
    del batch["obs"]
    batch["vec"] = rng.normal(size=(B, T, OBS)).astype(np.float32)
    batch["cat"] = rng.integers(0, 4, (B, T))
    batch["md"] = np.stack([rng.integers(0, 2, (B, T)), rng.integers(0, 3, (B, T))], -1)
    loss, (metrics, post) = model.loss(model.params, batch, jax.random.key(3))
    assert {k for k in metrics if k.startswith("loss/")} == {
        "loss/dec/vec",
        "loss/dec/cat",
        "loss/dec/md",
        "loss/rew",
        "loss/con",
        "loss/dyn",
        "loss/rep",
    }
    feat = np.concatenate([np.asarray(post["stoch"]).reshape(B, T, -1), post["deter"]], -1)
    recon = {k: np.asarray(v, np.float64) for k, v in model.decode(model.params, feat).items()}
    targets = {
        "vec": np_symlog(batch["vec"]),
        "cat": np_symlog(np.eye(4)[batch["cat"]]),
        "md": np_symlog(
            np.concatenate([np.eye(2)[batch["md"][..., 0]], np.eye(3)[batch["md"][..., 1]]], -1)
        ),
    }
    for name, target in targets.items():
        ref = np.sum((recon[name] - target) ** 2, -1).mean()
        np.testing.assert_allclose(metrics[f"loss/dec/{name}"], ref, rtol=2e-5, err_msg=name)
    assert np.isfinite(float(loss))


# ---------------------------------------------------------------------- features (actor.inputs)


def test_policy_features_layout() -> None:
    """Official ``actor.inputs``: "output" = (z, h), "hidden" = (z, x), "full" = (z, h, x); z
    flattened, x as
    [Re, Im] interleaved per state, layer-major. A GRU state (no x) falls back to (z, h)."""
    rng = np.random.default_rng(10)
    stoch = np.eye(K, dtype=np.float32)[rng.integers(0, K, (2, 3, S))]
    deter = rng.normal(size=(2, 3, D)).astype(np.float32)
    hidden = (rng.normal(size=(2, 3, L, P)) + 1j * rng.normal(size=(2, 3, L, P))).astype(
        np.complex64
    )
    state = {
        "stoch": jnp.asarray(stoch),
        "deter": jnp.asarray(deter),
        "hidden": jnp.asarray(hidden),
    }
    z = stoch.reshape(2, 3, S * K)
    x = np.empty((2, 3, 2 * L * P), np.float32)
    for layer in range(L):
        for p in range(P):
            x[..., 2 * (layer * P + p)] = hidden[..., layer, p].real
            x[..., 2 * (layer * P + p) + 1] = hidden[..., layer, p].imag
    expected = {
        "output": np.concatenate([z, deter], -1),
        "hidden": np.concatenate([z, x], -1),
        "full": np.concatenate([z, deter, x], -1),
    }
    sizes = {"output": S * K + D, "hidden": S * K + 2 * L * P, "full": S * K + D + 2 * L * P}
    for kind, ref in expected.items():
        out = np.asarray(features(state, kind))
        assert out.shape == (2, 3, sizes[kind]) and out.dtype == np.float32
        np.testing.assert_array_equal(out, ref, err_msg=kind)
    gru_state = {"stoch": state["stoch"], "deter": state["deter"]}
    for kind in ("output", "hidden", "full"):
        np.testing.assert_array_equal(features(gru_state, kind), expected["output"])


def test_features_of_model_states(s3m: Model) -> None:
    """Feature sizes of a real S3M state: (z, h) = S*K + D, (z, x) = S*K + 2LP, full = both."""
    init = s3m.initial(s3m.params)
    assert features(init, "output").shape == (B, S * K + D)
    assert features(init, "hidden").shape == (B, S * K + 2 * L * P)
    assert features(init, "full").shape == (B, S * K + D + 2 * L * P)


def test_head_features_full_feeds_the_ssm_states_to_the_heads() -> None:
    """``head_features="full"``: decoder, reward and continue heads read (z, h, x), i.e. their
    first kernels take S*K + D + 2*L*P inputs; the default "output" takes S*K + D (official
    ``agent.py``)."""
    dummy = {"obs": np.zeros((1, 2, OBS), np.float32)}
    act, first = jnp.zeros((1, 2), jnp.int32), jnp.ones((1, 2), bool)
    space, actions = spaces.Box(-1.0, 1.0, (OBS,), np.float32), spaces.Discrete(N_ACT)

    def reward_head_width(kind: str) -> int:
        cfg = dataclasses.replace(wm_config("s3m"), head_features=kind)
        wm = WorldModel(cfg, obs_spec(space), action_spec(actions))
        params = jax.eval_shape(
            lambda k: wm.init(k, dummy, act, first, k, method=WorldModel.init_all),
            jax.random.key(0),
        )
        reward = params["params"]["reward_head"]
        return jax.tree.leaves(reward[sorted(reward)[0]])[0].shape[0]

    assert reward_head_width("output") == S * K + D
    assert reward_head_width("full") == S * K + D + 2 * L * P


def test_symlog_mse_reward_head_matches_numpy() -> None:
    """``reward_head="symlog_mse"``: one output o, loss (o - symlog r)^2, prediction symexp(o);
    the default twohot head has ``reward_bins`` outputs."""
    from r2i_agent.world_model import reward_loss, reward_mean

    rng = np.random.default_rng(3)
    out = rng.normal(0.0, 2.0, (5, 7, 1)).astype(np.float32)
    reward = rng.normal(0.0, 5.0, (5, 7)).astype(np.float32)
    cfg = dataclasses.replace(wm_config("s3m"), reward_head="symlog_mse")
    o, r = out[..., 0].astype(np.float64), reward.astype(np.float64)
    symlog = np.sign(r) * np.log1p(np.abs(r))
    np.testing.assert_allclose(reward_loss(cfg, out, reward), (o - symlog) ** 2, rtol=1e-5)
    np.testing.assert_allclose(
        reward_mean(cfg, out), np.sign(o) * np.expm1(np.abs(o)), rtol=1e-5, atol=1e-6
    )
    dummy = {"obs": np.zeros((1, 2, OBS), np.float32)}
    act, first = jnp.zeros((1, 2), jnp.int32), jnp.ones((1, 2), bool)
    space, actions = spaces.Box(-1.0, 1.0, (OBS,), np.float32), spaces.Discrete(N_ACT)
    for config, width in ((cfg, 1), (wm_config("s3m"), wm_config("s3m").reward_bins)):
        wm = WorldModel(config, obs_spec(space), action_spec(actions))
        params = jax.eval_shape(
            lambda k, wm=wm: wm.init(k, dummy, act, first, k, method=WorldModel.init_all),
            jax.random.key(0),
        )
        head = params["params"]["reward_head"]
        assert jax.tree.leaves(head[sorted(head)[-1]])[0].shape[-1] == width


def test_prior_stop_grad_keeps_the_kl_out_of_the_sequence_model(s3m: Model) -> None:
    """``prior_stop_grad=True``: the same KL values, but KL_dyn trains only the prior head
    (``img_out``/``img_stats``) and no KL gradient reaches the S3M; by default it does."""
    batch = _batch(seed=8)
    key = jax.random.key(12)
    sharp = _scale_leaf(s3m.params, "['obs_stats']", 30.0)
    cut = WorldModel(
        dataclasses.replace(wm_config("s3m"), prior_stop_grad=True),
        s3m.wm.obs_spec,
        s3m.wm.act_spec,
    )

    def dyn_grads(wm: WorldModel) -> tuple[dict[str, jax.Array], Any]:
        def dyn(params: Any) -> jax.Array:
            return world_model_loss(params, wm, batch, key)[1][0]["loss/dyn"]

        value, grads = jax.jit(jax.value_and_grad(dyn))(sharp)
        return value, grads["params"]["dynamics"]

    (full_value, full), (cut_value, cutg) = dyn_grads(s3m.wm), dyn_grads(cut)
    np.testing.assert_allclose(float(full_value), float(cut_value), rtol=1e-5)
    for prior_head in ("img_out", "img_stats"):
        assert float(tree_norm(cutg[prior_head])) > 1e-4
    for sequence_part in ("img_in", "stack", "out_proj"):
        assert float(tree_norm(full[sequence_part])) > 1e-6
        assert float(tree_norm(cutg[sequence_part])) == 0.0


def test_reward_outscale_sets_the_reward_head_output_init() -> None:
    """``reward_outscale=0`` (default, DreamerV3) zero-initialises the reward head's output
    layer; a positive scale gives it a fan-avg truncated-normal init of that variance."""
    dummy = {"obs": np.zeros((1, 2, OBS), np.float32)}
    act, first = jnp.zeros((1, 2), jnp.int32), jnp.ones((1, 2), bool)
    space, actions = spaces.Box(-1.0, 1.0, (OBS,), np.float32), spaces.Discrete(N_ACT)
    kernels = {}
    for scale in (0.0, 1.0):
        cfg = dataclasses.replace(wm_config("s3m"), reward_head="symlog_mse", reward_outscale=scale)
        wm = WorldModel(cfg, obs_spec(space), action_spec(actions))
        params = jax.jit(
            lambda k, wm=wm: wm.init(k, dummy, act, first, k, method=WorldModel.init_all)
        )(jax.random.key(0))
        head = params["params"]["reward_head"]
        kernels[scale] = np.asarray(head[sorted(head)[-1]]["Dense_0"]["kernel"])
    assert not kernels[0.0].any()
    fan_in, fan_out = kernels[1.0].shape
    std = kernels[1.0].std()
    assert 0.5 * np.sqrt(2.0 / (fan_in + fan_out)) < std < 1.5 * np.sqrt(2.0 / (fan_in + fan_out))


def test_reward_norm_regresses_symlog_rewards_divided_by_an_ema_rms() -> None:
    """``reward_norm_floor=f > 0``: the symlog_mse head regresses symlog(r) / s and predicts
    symexp(s * out), with s = max(EMA of the batch RMS of symlog(r), f); twohot rejects it."""
    from r2i_agent.world_model import reward_loss, reward_mean, reward_scale, update_reward_rms

    cfg = dataclasses.replace(
        wm_config("s3m"), reward_head="symlog_mse", reward_outscale=1.0, reward_norm_floor=0.05
    )
    rng = np.random.default_rng(4)
    rewards = [rng.normal(0.0, 0.02, (B, T)).astype(np.float32) for _ in range(3)]
    symlog = lambda r: np.sign(r) * np.log1p(np.abs(r))  # noqa: E731
    rms, expected = jnp.float32(0.0), 0.0
    for i, r in enumerate(rewards):
        batch_rms = np.sqrt(np.mean(symlog(r.astype(np.float64)) ** 2))
        expected = batch_rms if i == 0 else 0.99 * expected + 0.01 * batch_rms
        rms = update_reward_rms(cfg, rms, jnp.asarray(r), jnp.asarray(i == 0))
        np.testing.assert_allclose(float(rms), expected, rtol=1e-5)
    bad = np.full((B, T), np.nan, np.float32)
    assert float(update_reward_rms(cfg, rms, jnp.asarray(bad), jnp.asarray(False))) == float(rms)
    assert float(reward_scale(cfg, jnp.float32(0.2))) == pytest.approx(0.2)
    assert float(reward_scale(cfg, jnp.float32(0.001))) == pytest.approx(0.05)  # the floor
    assert reward_scale(dataclasses.replace(cfg, reward_norm_floor=0.0), jnp.float32(0.2)) == 1.0

    out = rng.normal(0.0, 1.0, (B, T, 1)).astype(np.float32)
    r, o = rewards[0].astype(np.float64), out[..., 0].astype(np.float64)
    np.testing.assert_allclose(
        reward_loss(cfg, out, rewards[0], 0.05), (o - symlog(r) / 0.05) ** 2, rtol=1e-5
    )
    np.testing.assert_allclose(
        reward_mean(cfg, out, 0.05), np.sign(0.05 * o) * np.expm1(np.abs(0.05 * o)), rtol=1e-5
    )

    # world_model_loss applies s to the head's output: loss/rew = mean (out - symlog(r) / s)^2.
    space, actions = spaces.Box(-1.0, 1.0, (OBS,), np.float32), spaces.Discrete(N_ACT)
    wm = WorldModel(cfg, obs_spec(space), action_spec(actions))
    batch = {**_batch(seed=5), "reward": rewards[1]}
    params = jax.jit(
        lambda k: wm.init(
            k,
            {"obs": batch["obs"]},
            batch["action"],
            batch["is_first"],
            k,
            method=WorldModel.init_all,
        )  # fmt: skip
    )(jax.random.key(1))
    metrics, post = world_model_loss(params, wm, batch, jax.random.key(2), 0.05)[1]
    head_out, _ = wm.apply(params, features(post, cfg.head_features), method=WorldModel.heads)
    want = np.mean((np.asarray(head_out[..., 0], np.float64) - symlog(rewards[1]) / 0.05) ** 2)
    np.testing.assert_allclose(float(metrics["loss/rew"]), want, rtol=1e-4)

    for bad_cfg in (
        {"reward_norm_floor": -0.1},
        {"reward_norm_floor": 0.1, "reward_head": "twohot"},
        {"reward_norm_decay": 1.5},
    ):
        with pytest.raises(ValueError, match="reward_norm"):
            get_preset("cpu").override(**bad_cfg)
