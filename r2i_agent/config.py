"""Frozen configuration dataclasses and the named presets (paper Appendix C, Tables 1-2).

``R2IConfig`` nests ``WorldModelConfig`` (with ``SSMConfig``) and ``ActorCriticConfig``.
Every field name is unique across the tree, so ``config.override(batch_size=16,
state_size=64)`` reaches any field by its name.
"""

from __future__ import annotations

import dataclasses
import numbers
import typing
from collections.abc import Collection
from dataclasses import dataclass, field
from typing import Any, Literal

SequenceModelName = Literal["s3m", "gru"]
PolicyFeatures = Literal["output", "hidden", "full"]


@dataclass(frozen=True)
class SSMConfig:
    """The S3M stack (paper §3.1, Appendix B)."""

    n_layers: int = 3  # L, stacked SSM layers
    state_size: int = 512  # P, complex state size per layer
    n_blocks: int = 8  # J, HiPPO-N blocks used at initialisation
    dt_min: float = 1e-3
    dt_max: float = 1e-1
    discretization: Literal["bilinear", "zoh"] = "bilinear"
    # Training-time scan over T: "parallel" (the associative scan, paper Appendix C),
    # "sequential" (lax.scan, the same recurrence), or "auto": parallel on GPU/TPU, sequential
    # on CPU, where it is the faster of the two (ssm.resolve_scan).
    scan: Literal["auto", "parallel", "sequential"] = "auto"
    # Scale of C̃'s init: "r2i" std 1/sqrt(P*H), the official code's (its lecun_normal has
    # fan_in P*H; official ``ssm/mimo.py``), or "s5" std 1/sqrt(P), S5's own (sqrt(H) times larger).
    c_init: Literal["r2i", "s5"] = "r2i"
    # True: Re(Λ) is clipped to <= -1e-4 in the forward pass (S5's clip_eigs), so |Λ̄| < 1 and
    # a long scan cannot overflow. Off in the paper and the official code (clip_eigs: False).
    clip_eigs: bool = False


@dataclass(frozen=True)
class WorldModelConfig:
    """Encoder, sequence model, heads and the world-model loss (paper Eq. 1-4)."""

    sequence_model: SequenceModelName = "s3m"
    units: int = 1024  # H, SSM model width and width of the in/out projections
    deter: int = 512  # size of h_t (for the GRU, its recurrent state)
    stoch: int = 32  # categorical latents
    classes: int = 32  # classes per latent
    unimix: float = 0.01
    ssm: SSMConfig = field(default_factory=SSMConfig)
    encoder_layers: int = 1
    encoder_units: int = 512
    cnn_depth: int = 32  # image encoder/decoder base depth d (channels d, 2d, 4d, 8d)
    # Vector decoder MLP: 1 x 512 in the official POPGym config (enc/dec mlp 1 x 512), as deep
    # as the encoder in every official config (official ``configs.yaml``).
    decoder_layers: int = 1
    decoder_units: int = 512
    # True: one-hot vector observations are symlogged like other vectors, in the encoder and
    # in the decoder targets (0 or log 2), as the official code does (symlog_inputs and
    # symlog_mse act on every vector key); False: plain one-hots.
    symlog_onehot: bool = True
    head_layers: int = 2  # reward and continue MLPs
    # Inputs of the decoder, reward and continue heads: "output" (z, h) as in DreamerV3 and
    # R2I, or "full" (z, h, x), which also exposes the SSM states (benchmarks/results/xor_probe).
    head_features: Literal["output", "full"] = "output"
    head_units: int = 512
    # "twohot" (DreamerV3/R2I: 255 bins, linear in symlog space) or "symlog_mse" (one output,
    # regressed onto symlog(r)); benchmarks/results/xor_probe says when it learns faster.
    reward_head: Literal["twohot", "symlog_mse"] = "twohot"
    reward_bins: int = 255
    # Init scale of the reward head's output layer: 0 = zeros (DreamerV3, R2I). A zero output
    # layer is a saddle for rewards that are an XOR of features (results/memory_diagnosis).
    reward_outscale: float = 0.0
    # > 0 (symlog_mse only): the head regresses symlog(r) / s, s = max(EMA of the batches' RMS
    # of symlog(r), this floor), and predicts s * out. Adam's step noise on an O(1)-scaled output
    # swamps rewards of ±1/48 (RepeatPrevious-Easy) but not ±1 (results/memory_diagnosis);
    # 0 = off.
    reward_norm_floor: float = 0.0
    dyn_scale: float = 0.5
    rep_scale: float = 0.1
    free_nats: float = 1.0
    # True: KL_dyn trains the prior head p(z|h) on sg(h) only, so no KL gradient reaches the
    # sequence model (with rep_scale=0 the S3M is shaped by the prediction terms alone).
    prior_stop_grad: bool = False
    model_lr: float = 1e-4
    model_eps: float = 1e-8
    model_clip: float = 1000.0
    model_weight_decay: float = 0.0
    reward_norm_decay: float = 0.99  # EMA decay of the reward RMS (with reward_norm_floor > 0)


@dataclass(frozen=True)
class ActorCriticConfig:
    """Imagination, returns, actor and critic (paper Appendix D)."""

    policy_features: PolicyFeatures = "hidden"
    actor_layers: int = 2
    actor_units: int = 512
    imag_horizon: int = 15
    # Imagination starts: 0 = every posterior state of the batch (paper, DreamerV3); n > 0 =
    # n of them drawn without replacement each train step (cheaper on a CPU).
    imag_starts: int = 0
    gamma: float = 1.0 - 1.0 / 333.0  # official horizon 333; Table 2 rounds to 0.997
    lam: float = 0.95
    entropy: float = 3e-4
    slow_critic_fraction: float = 0.02
    slow_critic_reg: float = 1.0
    retnorm_decay: float = 0.99
    retnorm_max: float = 1.0
    retnorm_low: float = 5.0  # percentile
    retnorm_high: float = 95.0  # percentile
    actor_lr: float = 3e-5
    critic_lr: float = 3e-5
    ac_eps: float = 1e-5
    actor_clip: float = 100.0  # global-norm gradient clips (Table 2: 100 for both)
    critic_clip: float = 100.0


@dataclass(frozen=True)
class R2IConfig:
    """The whole agent: world model, actor-critic and the training loop (paper Algorithm 1)."""

    world_model: WorldModelConfig = field(default_factory=WorldModelConfig)
    actor_critic: ActorCriticConfig = field(default_factory=ActorCriticConfig)
    batch_size: int = 4
    batch_length: int = 1024
    train_ratio: float = 64.0  # replayed steps per env step
    buffer_size: int = 10_000_000  # FIFO capacity in env steps
    learning_starts: int = 0  # random-policy prefill in env steps; 0 means batch_size*batch_length
    # > 0: the face sizes batch_length from the env's longest episode E (``fit_window``): the
    # smallest power of two >= window_episodes * E (and >= batch_length), with batch_size
    # shrunk to keep batch_size * batch_length, so every replayed window holds a whole episode.
    window_episodes: int = 0
    # True: the face sizes the S3M from the env's memory demand (``fit_memory``,
    # :data:`MEMORY_SIZES`), for the past observations the task needs at once.
    fit_memory: bool = False
    preset: str = "small-memory"

    def __post_init__(self) -> None:
        for part in (self, self.world_model, self.actor_critic, self.world_model.ssm):
            _check_field_types(part)
        checks = {
            "batch_size": self.batch_size >= 1,
            "batch_length": self.batch_length >= 2,
            "train_ratio": self.train_ratio > 0,
            "buffer_size": self.buffer_size >= self.batch_length,
            "learning_starts": self.learning_starts >= 0,
            "window_episodes": self.window_episodes >= 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"Invalid {name}={getattr(self, name)!r} in R2IConfig.")
        wm, ac = self.world_model, self.actor_critic
        if wm.sequence_model not in ("s3m", "gru"):
            raise ValueError(f"sequence_model must be 's3m' or 'gru', got {wm.sequence_model!r}.")
        if ac.policy_features not in ("output", "hidden", "full"):
            raise ValueError(
                f"policy_features must be 'output', 'hidden' or 'full', got {ac.policy_features!r}."
            )
        ssm = wm.ssm
        positive = {
            "units": wm.units, "deter": wm.deter, "stoch": wm.stoch, "classes": wm.classes,
            "n_layers": ssm.n_layers, "state_size": ssm.state_size, "n_blocks": ssm.n_blocks,
            "encoder_units": wm.encoder_units, "head_units": wm.head_units,
            "cnn_depth": wm.cnn_depth, "actor_units": ac.actor_units,
            "decoder_units": wm.decoder_units, "actor_clip": ac.actor_clip,
            "critic_clip": ac.critic_clip, "model_clip": wm.model_clip,
            "imag_horizon": ac.imag_horizon, "model_lr": wm.model_lr, "actor_lr": ac.actor_lr,
            "critic_lr": ac.critic_lr, "dt_min": ssm.dt_min,
        }  # fmt: skip
        if wm.decoder_layers < 0:
            raise ValueError(f"decoder_layers must be 0 or more, got {wm.decoder_layers!r}.")
        if ac.imag_starts < 0:
            raise ValueError(f"imag_starts must be 0 (all) or positive, got {ac.imag_starts!r}.")
        for name, value in positive.items():
            if not value > 0:
                raise ValueError(f"{name} must be positive, got {value!r}.")
        ranges = {
            "gamma": (ac.gamma, 0.0, 1.0), "lam": (ac.lam, 0.0, 1.0),
            "unimix": (wm.unimix, 0.0, 1.0), "retnorm_decay": (ac.retnorm_decay, 0.0, 1.0),
            "slow_critic_fraction": (ac.slow_critic_fraction, 0.0, 1.0),
            "reward_norm_decay": (wm.reward_norm_decay, 0.0, 1.0),
        }  # fmt: skip
        for name, (value, low, high) in ranges.items():
            if not low <= value <= high:
                raise ValueError(f"{name} must lie in [{low}, {high}], got {value!r}.")
        if ssm.dt_min > ssm.dt_max:
            raise ValueError(f"dt_min={ssm.dt_min} must not exceed dt_max={ssm.dt_max}.")
        if wm.reward_norm_floor < 0 or (
            wm.reward_norm_floor > 0 and wm.reward_head != "symlog_mse"
        ):
            raise ValueError(
                f"reward_norm_floor={wm.reward_norm_floor!r} with reward_head="
                f"{wm.reward_head!r}: the floor must be >= 0 and applies to 'symlog_mse' only; "
                "pass reward_norm_floor=0 with a twohot head."
            )
        if wm.reward_bins < 2:
            raise ValueError(f"reward_bins must be at least 2, got {wm.reward_bins}.")
        choices = {
            "discretization": (ssm.discretization, ("bilinear", "zoh")),
            "scan": (ssm.scan, ("auto", "parallel", "sequential")),
            "head_features": (wm.head_features, ("output", "full")),
            "c_init": (ssm.c_init, ("r2i", "s5")),
            "reward_head": (wm.reward_head, ("twohot", "symlog_mse")),
        }
        for name, (value, allowed) in choices.items():
            if value not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {value!r}.")
        if ssm.state_size % ssm.n_blocks:
            raise ValueError(
                f"state_size={ssm.state_size} must be a multiple of n_blocks={ssm.n_blocks}."
            )

    @property
    def prefill(self) -> int:
        """Env steps collected with a random policy before training starts."""
        return self.learning_starts or self.batch_size * self.batch_length

    def fit_memory_steps(
        self, memory_steps: int | None, keep: Collection[str] = ()
    ) -> tuple[R2IConfig, str | None]:
        """The S3M sized for a task that needs ``memory_steps`` past observations at once
        (``fit_memory``; RepeatPrevious-k needs k), from :data:`MEMORY_SIZES`; and what it
        chose, in words (``None`` when nothing changed). Fields named in ``keep`` (the
        user's own overrides) are left as they are; a GRU is never resized.
        """
        if not self.fit_memory or not memory_steps or memory_steps <= 0:
            return self, None
        if self.world_model.sequence_model != "s3m":
            return self, None
        most, sizes = next(
            ((most, sizes) for most, sizes in MEMORY_SIZES if memory_steps <= most),
            MEMORY_SIZES[-1],
        )
        changes = {name: value for name, value in sizes.items() if name not in keep}
        if not changes:
            return self, None
        fitted = self.override(**changes)
        wm = fitted.world_model
        beyond = "" if memory_steps <= most else f", the largest measured (for {most})"
        note = (
            f"its S3M sized for {memory_steps} past observations held at once: "
            f"{wm.ssm.n_layers} layers x P {wm.ssm.state_size} x H {wm.units}{beyond}, "
            f"train_ratio {fitted.train_ratio:g}"
        )
        return fitted, note

    def fit_window(self, episode_steps: int | None) -> R2IConfig:
        """Replay windows that hold a whole episode of an env whose episodes last at most
        ``episode_steps`` (``window_episodes`` > 0; otherwise, or when it is unknown, ``self``).

        A window of ``2E`` steps at any offset contains one whole episode of at most E steps,
        so the cue and the step that needs it share a training sequence (paper §3.1: the S3M
        trains on whole replayed sequences). ``batch_size`` shrinks to keep the replayed steps
        per batch, and so the gradient steps per env step at a given ``train_ratio``; it never
        goes below 1, so beyond that windows get longer alone.
        """
        if self.window_episodes <= 0 or not episode_steps or episode_steps <= 0:
            return self
        need = self.window_episodes * int(episode_steps)
        if need <= self.batch_length:
            return self
        window = 1 << (need - 1).bit_length()
        size = max(1, self.batch_size * self.batch_length // window)
        return self.override(
            batch_length=window, batch_size=size, buffer_size=max(self.buffer_size, window)
        )

    def override(self, **overrides: Any) -> R2IConfig:
        """Return a copy with any nested field replaced by its (unique) name."""
        return _override(self, dict(overrides))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> R2IConfig:
        """The inverse of :meth:`to_dict`. A dict written before a field existed gets the value
        that reproduces the model it was saved from (:data:`LEGACY_DEFAULTS`)."""
        wm = dict(data["world_model"])
        ssm = {**LEGACY_DEFAULTS["ssm"], **wm["ssm"]}
        for name, value in LEGACY_DEFAULTS["world_model"].items():
            wm.setdefault(name, wm.get(value, value))  # a field name: copy its value
        ac = dict(data["actor_critic"])
        if "ac_clip" in ac:  # one clip for both, before actor_clip / critic_clip
            clip = ac.pop("ac_clip")
            ac.setdefault("actor_clip", clip)
            ac.setdefault("critic_clip", clip)
        wm["ssm"] = SSMConfig(**ssm)
        return cls(
            world_model=WorldModelConfig(**wm),
            actor_critic=ActorCriticConfig(**ac),
            **{k: v for k, v in data.items() if k not in ("world_model", "actor_critic")},
        )


# Fields added after models were first saved, with the value that rebuilds such a model: the
# S5 C̃ scale, a vector decoder as deep and wide as the heads (a field name), plain one-hots.
LEGACY_DEFAULTS: dict[str, dict[str, Any]] = {
    "ssm": {"c_init": "s5", "clip_eigs": False},
    "world_model": {
        "decoder_layers": "head_layers", "decoder_units": "head_units", "symlog_onehot": False,
    },
}  # fmt: skip


def _check_field_types(config: Any) -> None:
    """Raise ``TypeError`` for a field whose value has the wrong type (``batch_size=2.5``,
    ``units="16"``, ``train_ratio=True``); store numpy scalars as Python ones, ints given for
    floats as floats. Nested config fields are checked by their own call."""
    hints = typing.get_type_hints(type(config))
    for f in dataclasses.fields(config):
        if f.name in _DATACLASS_FIELDS:
            continue
        want, value = hints[f.name], getattr(config, f.name)
        is_bool = isinstance(value, bool) or type(value).__name__ == "bool_"
        if want is int:
            ok, kind = isinstance(value, numbers.Integral) and not is_bool, "an int"
            value = int(value) if ok else value
        elif want is float:
            ok, kind = isinstance(value, numbers.Real) and not is_bool, "a number"
            value = float(value) if ok else value
        elif want is bool:
            ok, kind = is_bool, "True or False"
            value = bool(value) if ok else value
        elif want is str or typing.get_origin(want) is Literal:
            ok, kind = isinstance(value, str), "a string"
        else:  # pragma: no cover - a new field type: teach this check about it
            raise TypeError(f"{type(config).__name__}.{f.name} has unchecked type {want}.")
        if not ok:
            raise TypeError(f"{f.name} must be {kind}, got {value!r} ({type(value).__name__}).")
        object.__setattr__(config, f.name, value)


def field_names(config_type: type = R2IConfig) -> set[str]:
    """Every overridable field name in the config tree."""
    names: set[str] = set()
    for f in dataclasses.fields(config_type):
        sub = _DATACLASS_FIELDS.get(f.name)
        if sub is None:
            names.add(f.name)
        else:
            names |= field_names(sub)
    return names


_DATACLASS_FIELDS: dict[str, type] = {
    "world_model": WorldModelConfig,
    "actor_critic": ActorCriticConfig,
    "ssm": SSMConfig,
}


def _override(config: Any, overrides: dict[str, Any]) -> Any:
    known = field_names(type(config)) if type(config) is R2IConfig else None
    if known is not None:
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise TypeError(
                f"Unknown config field(s) {unknown}. Valid fields: {', '.join(sorted(known))}."
            )
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        if f.name in _DATACLASS_FIELDS:
            sub = getattr(config, f.name)
            sub_names = field_names(type(sub))
            mine = {k: overrides[k] for k in list(overrides) if k in sub_names}
            if mine:
                changes[f.name] = _override(sub, mine)
        elif f.name in overrides:
            changes[f.name] = overrides[f.name]
    return dataclasses.replace(config, **changes)


# --------------------------------------------------------------------------- presets


def _small_memory() -> R2IConfig:
    """Paper Table 1 "Small Memory" (BSuite, POPGym) with Table 2's loop, and the official
    ``popgym`` config (``configs.yaml``) where the paper is silent.

    * S3M sizes: Table 1 (units 1024, h 512, x 512 per layer, 3 layers).
    * Batch 4 x 1024, FIFO 1e7, lrs, clips, KL scales, γ, λ, entropy: Table 2.
    * MLPs (encoder and decoder 1 x 512, heads, actor and critic 2 x 512), the hidden-state
      policy (``actor.inputs: [stoch, hidden]``), train_ratio 64: the ``popgym`` config.
    * C̃ init std 1/sqrt(P*H), symlogged one-hot inputs and targets, γ = 1 - 1/333: the
      official code (``mimo.py`` lecun_normal on (H, P, 2); ``symlog_inputs``,
      ``vector_dist: symlog_mse``; ``horizon: 333``).
    """
    return R2IConfig(
        world_model=WorldModelConfig(
            units=1024, deter=512, ssm=SSMConfig(n_layers=3, state_size=512),
            encoder_layers=1, encoder_units=512, decoder_layers=1, decoder_units=512,
        ),
        actor_critic=ActorCriticConfig(policy_features="hidden"),
        batch_size=4,
        batch_length=1024,
        train_ratio=64,
        preset="small-memory",
    )  # fmt: skip


def _popgym() -> R2IConfig:
    """``small-memory`` with 5 SSM layers: the POPGym sizes of chandar-lab/Recall2Imagine PR #4
    (branch ``popgym``, "config fix", the maintainers' correction of ``main``'s mismatched
    POPGym sizes; official PR #4): units 1024, h 512, x 512."""
    return _small_memory().override(n_layers=5, preset="popgym")


def _bsuite() -> R2IConfig:
    """BSuite as the paper describes it: ``small-memory``'s sizes (Table 1 names BSuite under
    Small Memory) and Table 2's loop, with the output-state policy π(a | z, h) (§4.1: "we
    leverage the output state policy").

    Where the paper is silent this follows the only official BSuite config
    (``configs_backup.yaml``; the repository's README says BSuite is "coming soon", so whether
    it produced the paper's runs is unverified): train_ratio 1024 and encoder/decoder MLPs
    5 x 1024. Its other departures from the paper are not taken: 16 x 256 windows, a 5e6
    buffer, units 512 and x 128 per layer (Tables 1-2 say 4 x 1024, 1e7, 1024 and 512), ZOH
    (Table 2 says bilinear), the hidden-state policy (§4.1 says output state), and
    ``reset_mode: none`` with zero initial states (this project always resets at episode
    starts, to a learned initial state that starts at zero).
    """
    return _small_memory().override(
        policy_features="output", train_ratio=1024, encoder_layers=5, encoder_units=1024,
        decoder_layers=5, decoder_units=1024, preset="bsuite",
    )  # fmt: skip


def _small() -> R2IConfig:
    """Paper Table 1 "Small" (Atari, DMC) with Table 2's loop, and the official ``dmc_proprio``
    config where the paper is silent.

    * S3M sizes: Table 1 (units 512, h 512, x 192 per layer, 5 layers).
    * Batch 4 x 1024 and a 1e7 FIFO: Table 2 ("in all environments"; the official
      ``atari100k`` and ``dmc_*`` configs keep both).
    * train_ratio 512, heads, actor and critic 2 x 512, CNN depth 32, and encoder/decoder MLPs
      5 x 1024 (the config's ``.*\\.layers: 2`` and ``.*\\.units: 512`` leave ``mlp_layers``
      and ``mlp_units`` at the defaults): ``dmc_proprio`` / ``dmc_vision``. Atari100k uses
      train_ratio 1024: pass ``train_ratio=1024``.
    * The output-state policy π(a | z, h): §4.3 for Atari and DMC proprio (DMC vision used the
      hidden-state policy: pass ``policy_features="hidden"``).
    """
    return R2IConfig(
        world_model=WorldModelConfig(
            units=512, deter=512, ssm=SSMConfig(n_layers=5, state_size=192),
            encoder_layers=5, encoder_units=1024, decoder_layers=5, decoder_units=1024,
            cnn_depth=32,
        ),
        actor_critic=ActorCriticConfig(policy_features="output"),
        batch_size=4,
        batch_length=1024,
        train_ratio=512,
        preset="small",
    )  # fmt: skip


def _medium_memory() -> R2IConfig:
    """Paper Table 1 "Medium Memory" (Memory Maze), with the official ``mmaze`` config, the
    code that produced the paper's Memory Maze results, where it departs from Table 2:

    * model lr 3e-4, clip 200, weight decay 1e-2 (Table 2: 1e-4, 1000, none);
    * KL scales dyn 0.8 / rep 0.2 (Table 2: 0.5 / 0.1); entropy 1e-3 (Table 2: 3e-4);
    * actor and critic lr 1e-4 (Table 2: 3e-5); actor clip 200, critic clip 100 (Table 2:
      100 for both; ``mmaze`` sets ``actor_opt.clip: 200`` only);
    * heads, actor and critic 4 x 1024, encoder/decoder MLPs 4 x 400, CNN depth 48, and the
      full-state policy π(a | z, h, x) (§4.2: "we use the full state policy").
    """
    return R2IConfig(
        world_model=WorldModelConfig(
            units=1024, deter=2048, ssm=SSMConfig(n_layers=5, state_size=512),
            encoder_layers=4, encoder_units=400, decoder_layers=4, decoder_units=400,
            cnn_depth=48, head_layers=4, head_units=1024, dyn_scale=0.8, rep_scale=0.2,
            model_lr=3e-4, model_clip=200.0, model_weight_decay=1e-2,
        ),
        actor_critic=ActorCriticConfig(
            policy_features="full", actor_layers=4, actor_units=1024, entropy=1e-3,
            actor_lr=1e-4, critic_lr=1e-4, actor_clip=200.0, critic_clip=100.0,
        ),
        batch_size=4,
        batch_length=1024,
        train_ratio=64,
        preset="medium-memory",
    )  # fmt: skip


def _cpu() -> R2IConfig:
    """Small enough to learn the short BSuite/POPGym memory tasks on 2 CPU cores in minutes.

    Beyond the smaller sizes it departs from the paper's world-model loss where the memory
    tasks need it (benchmarks/results/memory_diagnosis/README.md): the heads read (z, h, x), the
    reward head is a symlog-MSE regressor with a random (not zero) output init and targets
    normalised by a running RMS (``reward_norm_floor``), KL_rep is off and KL_dyn trains the
    prior head only. With DreamerV3's loss the world model does not learn MemoryLength-10's
    XOR reward in the 1500-3000 updates tried; with these it does within 1500, and learns
    RepeatPrevious-Easy's ±1/48 rewards within 1000-1500 (not within 3000 unnormalised).

    The actor-critic departs too: the policy reads (z, h, x) through 2 layers at lr 3e-4, and
    imagines 3 steps instead of the paper's 15. With 15 steps and a 1-layer actor reading
    (z, x) at lr 1e-4 (this preset's earlier settings) the policy trailed the world model's
    own choice by 15-20 points on RepeatPrevious-Easy and stalled near a return of 0.55; with
    these it reaches 0.89 after 20k env steps (benchmarks/results/core_curve/README.md).

    Its 16 x 64 windows are a floor: with ``window_episodes=2`` the face lengthens them to hold
    two of the env's longest episodes (``R2IConfig.fit_window``: 512 x 2 for RepeatPrevious-
    Hard's 155 steps and MemoryLength-200's 201, 256 x 4 for RepeatPrevious-Medium's 103), so
    a long-memory task's cue and recall share a window, at the same replayed steps per env step.

    It keeps the settings its results were measured with where the paper presets now follow
    the official code: S5's C̃ scale (``c_init="s5"``), a 2 x 128 vector decoder, plain (not
    symlogged) one-hot inputs and targets, and γ = 0.997 (Table 2's rounding of 1 - 1/333).
    """
    return R2IConfig(
        world_model=WorldModelConfig(
            units=128,
            deter=128,
            stoch=16,
            classes=16,
            ssm=SSMConfig(n_layers=2, state_size=64, c_init="s5"),
            encoder_layers=1,
            encoder_units=128,
            cnn_depth=16,
            decoder_layers=2,
            decoder_units=128,
            symlog_onehot=False,
            head_layers=2,
            head_units=128,
            head_features="full",
            reward_head="symlog_mse",
            reward_outscale=1.0,
            reward_norm_floor=0.01,
            rep_scale=0.0,
            prior_stop_grad=True,
            model_lr=1e-3,
        ),
        actor_critic=ActorCriticConfig(
            policy_features="full",
            imag_horizon=3,
            imag_starts=256,
            gamma=0.997,
            actor_layers=2,
            actor_units=128,
            actor_lr=3e-4,
            critic_lr=1e-4,
        ),
        batch_size=16,
        batch_length=64,
        train_ratio=256,
        buffer_size=200_000,
        learning_starts=1024,
        window_episodes=2,
        fit_memory=True,
        preset="cpu",
    )


# The S3M that holds k past observations at once, as (largest k, overrides of the cpu
# preset), measured with the world model alone on RepeatPrevious-k (held-out balanced reward
# accuracy >= 0.95 within 2000 updates; benchmarks/results/memory_capacity/README.md): the
# cpu preset's own S3M holds k = 4 but not 8, 16 or 32. Beyond the last row its sizes are
# used, untested. The larger S3M trains at the paper's POPGym train_ratio of 64:
# at the cpu preset's 256 the world model learns its small replay by heart instead
# (benchmarks/results/cap_diagnosis/README.md), and this is the agent measured in
# benchmarks/results/long_memory/README.md ("sized runs").
MEMORY_SIZES: tuple[tuple[int, dict[str, float]], ...] = (
    (4, {}),
    (64, {"n_layers": 3, "state_size": 256, "units": 256, "deter": 256, "train_ratio": 64.0}),
)


PRESETS = {
    "small-memory": _small_memory,
    "popgym": _popgym,
    "bsuite": _bsuite,
    "small": _small,
    "medium-memory": _medium_memory,
    "cpu": _cpu,
}


def get_preset(name: str) -> R2IConfig:
    """A named preset: ``small-memory``, ``popgym``, ``bsuite``, ``small``, ``medium-memory`` or
    ``cpu``."""
    if name not in PRESETS:
        raise ValueError(f"Unknown preset {name!r}. Available presets: {', '.join(PRESETS)}.")
    return PRESETS[name]()
