"""Parameter-count parity with the official R2I agent (issue 19, item 2).

``official_counts`` derives each component's size from the architecture as the official code
(chandar-lab/Recall2Imagine @ 9db5bfa; official ``ssm_nets.py``, ``nets.py``) builds it: Linear +
LayerNorm blocks
without bias, the S5 layer's Λ, B̃, C̃, D and Δ, the GLU and post-norm, the stats layers, the
heads reading (z, h), the encoder/decoder MLPs and CNNs. It is checked against the official
code's counts at width256, measured by building that code (the constants below), and then
applied to every preset, where our built model must match it exactly.

Two departures are by design and asserted as such:

* our DreamerV3 GRU's posterior reads (h_t, e_t) as DreamerV3's does; the official code builds
  its GRU baseline with the config default ``nonrecurrent_enc: True`` (posterior from e_t only),
  so ours has ``deter x units`` more weights;
* our CNN decoder's three normed transposed convolutions keep a bias (the official ``Conv2D``
  drops it under a norm): ``4d + 2d + d`` more parameters for image models;
* a GRU has no SSM state x, so our full-state policy reads (z, h); the official GRU's
  ``hidden`` is h itself, so its full-state input (deter, stoch, hidden) holds h twice, and
  its actor and critic have ``deter x units`` more weights there.
"""

from __future__ import annotations

import gymnasium as gym
import jax
import numpy as np
import pytest

from r2i_agent.agent import Agent
from r2i_agent.config import PRESETS, R2IConfig, get_preset

# Official agent at width256 (units = deter = P = 256, 3 SSM layers, MLPs 256, hidden-state
# policy) on POPGym RepeatPreviousEasy (one-hot 4 observations, 4 actions), counted by building
# chandar-lab/Recall2Imagine @ 9db5bfa (issue 19's table). Its decoder MLP there has 1 layer.
OFFICIAL_WIDTH256 = {
    "s3m": {"world_model": 3_360_516, "actor": 722_948, "critic": 787_455},
    "gru": {"world_model": 2_502_148},
}
WIDTH256 = dict(
    units=256, deter=256, state_size=256, n_layers=3, encoder_units=256, decoder_units=256,
    head_units=256, actor_units=256, policy_features="hidden", imag_horizon=15,
)  # fmt: skip
VECTOR_ENV = (gym.spaces.Discrete(4), gym.spaces.Discrete(4))  # RepeatPrevious-Easy
IMAGE_ENV = (gym.spaces.Box(0, 255, (64, 64, 3), np.uint8), gym.spaces.Discrete(6))


def _dense(fan_in: int, units: int, norm: bool = True) -> int:
    """Official ``Linear``: a kernel, then a LayerNorm (scale, bias) or a bias."""
    return fan_in * units + (2 * units if norm else units)


def _mlp(fan_in: int, layers: int, units: int, out: int | None = None) -> tuple[int, int]:
    """(parameters, output width) of ``layers`` normed blocks and an optional plain output."""
    total, width = 0, fan_in
    for _ in range(layers):
        total, width = total + _dense(width, units), units
    if out is not None:
        total, width = total + _dense(width, out, norm=False), out
    return total, width


def official_counts(cfg: R2IConfig, obs_size: int | None, image: tuple | None, actions: int):
    """Parameters of the official agent's world model, actor and critic for ``cfg``, built on
    a one-hot vector observation of ``obs_size`` or an ``image`` (H, W, C), and ``actions``."""
    wm, ac, ssm = cfg.world_model, cfg.actor_critic, cfg.world_model.ssm
    latent, H, P, L, D = wm.stoch * wm.classes, wm.units, ssm.state_size, ssm.n_layers, wm.deter
    total, embed = 0, 0
    if obs_size is not None:
        n, embed = _mlp(obs_size, wm.encoder_layers, wm.encoder_units)
        total += n
    if image is not None:
        d, cin = wm.cnn_depth, image[2]
        for stage in range(4):  # Conv k4 s2 without bias, LayerNorm
            cout = d * 2**stage
            total, cin = total + 16 * cin * cout + 2 * cout, cout
        embed += 4 * 4 * 8 * d
    if wm.sequence_model == "s3m":
        total += _dense(latent + actions, H)  # img_in
        per_layer = 2 * P + 2 * P * H + 2 * H * P + H + P  # Λ re/im, B̃, C̃, D, log Δ
        per_layer += 2 * (H * H + H) + 2 * H  # GLU value and gate, post-LayerNorm
        total += L * per_layer + (H * D + D)  # the stack, out_proj (plain, with bias)
        total += D + 2 * L * P  # learned initial deter and hidden (re, im)
        total += _dense(embed, H)  # obs_out: the posterior reads e_t only
    else:
        total += _dense(latent + actions, H) + _dense(H + D, 3 * D) + D  # img_in, GRU, init
        total += _dense(embed, H)  # obs_out with nonrecurrent_enc: True (the default)
    total += _dense(D, H) + 2 * _dense(H, latent, norm=False)  # img_out, img/obs stats
    full_heads = wm.head_features == "full" and wm.sequence_model == "s3m"  # ours (cpu preset)
    feat = latent + D + (2 * L * P if full_heads else 0)
    if obs_size is not None:
        total += _mlp(feat, wm.decoder_layers, wm.decoder_units, out=obs_size)[0]
    if image is not None:
        d = wm.cnn_depth
        total += _dense(feat, 4 * 4 * 8 * d, norm=False)  # 'in': plain Linear
        for cin, cout in ((8 * d, 4 * d), (4 * d, 2 * d), (2 * d, d)):
            total += 16 * cin * cout + 2 * cout  # transposed conv without bias, LayerNorm
        total += 16 * d * image[2] + image[2]  # last transposed conv, with bias
    reward_out = wm.reward_bins if wm.reward_head == "twohot" else 1
    total += _mlp(feat, wm.head_layers, wm.head_units, out=reward_out)[0]
    total += _mlp(feat, wm.head_layers, wm.head_units, out=1)[0]
    x = 2 * L * P if wm.sequence_model == "s3m" else D  # the GRU's 'hidden' is h itself
    policy_in = {"output": latent + D, "hidden": latent + x, "full": latent + D + x}
    feat = policy_in[ac.policy_features]
    actor = _mlp(feat, ac.actor_layers, ac.actor_units, out=actions)[0]
    critic = _mlp(feat, ac.actor_layers, ac.actor_units, out=255)[0]
    return {"world_model": total, "actor": actor, "critic": critic}


def our_counts(cfg: R2IConfig, spaces: tuple) -> dict[str, int]:
    """Parameters of our agent, from the shapes of its initial state (nothing is computed)."""
    state = jax.eval_shape(Agent(cfg, *spaces)._init, jax.random.key(0))
    size = lambda tree: sum(int(np.prod(x.shape)) for x in jax.tree.leaves(tree))  # noqa: E731
    return {
        "world_model": size(state.wm_params),
        "actor": size(state.actor_params),
        "critic": size(state.critic_params),
    }


def expected(cfg: R2IConfig, official: dict[str, int], image: bool) -> dict[str, int]:
    """Our counts: the official ones with our deliberate departures (module docstring)."""
    wm, ac = cfg.world_model, cfg.actor_critic
    ours = dict(official)
    if wm.sequence_model == "gru":
        ours["world_model"] += wm.deter * wm.units  # the posterior reads h_t
        if ac.policy_features == "full":  # (z, h) rather than (h, z, h)
            ours["actor"] -= wm.deter * ac.actor_units
            ours["critic"] -= wm.deter * ac.actor_units
    if image:
        ours["world_model"] += 7 * wm.cnn_depth  # biases of the normed transposed convs
    return ours


@pytest.mark.parametrize("model", ["s3m", "gru"])
def test_width256_matches_the_official_build(model: str) -> None:
    cfg = get_preset("small-memory").override(sequence_model=model, **WIDTH256)
    derived = official_counts(cfg, 4, None, 4)
    for part, count in OFFICIAL_WIDTH256[model].items():
        assert derived[part] == count, part  # the derivation reproduces the official build
    assert our_counts(cfg, VECTOR_ENV) == expected(cfg, derived, image=False)
    if model == "s3m":  # no departure at all: the very numbers of the official build
        assert our_counts(cfg, VECTOR_ENV) == OFFICIAL_WIDTH256["s3m"]


@pytest.mark.parametrize("model", ["s3m", "gru"])
@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_matches_the_derived_official_counts(name: str, model: str) -> None:
    """Each preset on a vector env and, for the image preset, on 64 x 64 x 3 frames."""
    cfg = get_preset(name).override(sequence_model=model)
    official = official_counts(cfg, 4, None, 4)
    assert our_counts(cfg, VECTOR_ENV) == expected(cfg, official, image=False)
    if name == "medium-memory":
        official = official_counts(cfg, None, (64, 64, 3), 6)
        assert our_counts(cfg, IMAGE_ENV) == expected(cfg, official, image=True)


def test_the_counts_see_the_decoder_depth() -> None:
    """The parity check is not vacuous: one more decoder layer changes both sides alike, and
    our count moves by exactly that layer."""
    cfg = get_preset("small-memory").override(**WIDTH256)
    deeper = cfg.override(decoder_layers=2)
    assert our_counts(deeper, VECTOR_ENV)["world_model"] - our_counts(cfg, VECTOR_ENV)[
        "world_model"
    ] == _dense(256, 256)
    assert official_counts(deeper, 4, None, 4)["world_model"] == 3_360_516 + 66_048


def test_paper_initialisation_reaches_the_model() -> None:
    """Issue 19: the config's ``c_init`` reaches every S5 layer (C̃ is sqrt(H) smaller with the
    official scale, from the same draws), and the stats layers use the official uniform init."""
    tiny = dict(units=16, deter=16, state_size=8, n_layers=2, stoch=4, classes=4,
                encoder_units=16, decoder_units=16, head_units=16, actor_units=16)  # fmt: skip
    params = {}
    for c_init in ("r2i", "s5"):
        cfg = get_preset("small-memory").override(c_init=c_init, **tiny)
        params[c_init] = Agent(cfg, *VECTOR_ENV)._init(jax.random.key(3)).wm_params["params"]
    for layer in ("layer_0", "layer_1"):
        c = {k: np.asarray(p["dynamics"]["stack"][layer]["ssm"]["C"]) for k, p in params.items()}
        np.testing.assert_allclose(c["r2i"] * np.sqrt(16), c["s5"], rtol=1e-5, atol=1e-7)
    stats = np.asarray(params["r2i"]["dynamics"]["img_stats"]["Dense_0"]["kernel"])
    limit = np.sqrt(3.0 / ((16 + 16) / 2))  # uniform fan-avg: ±sqrt(3 / fan_avg)
    assert np.abs(stats).max() <= limit and np.abs(stats).max() > 0.9 * limit
    assert np.std(stats) == pytest.approx(limit / np.sqrt(3), rel=0.2)
