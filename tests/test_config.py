"""Tests for r2i_agent.config: presets (paper Appendix "Algorithm Hyperparameters", Tables 1-2;
official ``configs.yaml``), nested ``override``, frozenness, dict round trips and validation."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import pathlib
from typing import Any

import pytest

from r2i_agent.config import (
    PRESETS,
    ActorCriticConfig,
    R2IConfig,
    SSMConfig,
    WorldModelConfig,
    field_names,
    get_preset,
)

TOOLS = pathlib.Path(__file__).resolve().parents[1] / "tools"

ALL_PRESETS = ("small-memory", "popgym", "bsuite", "small", "medium-memory", "cpu")

# Paper Table 1 ("S3M size configurations"): h_t size, x_t size per layer, SSM layers, units.
TABLE_1 = {
    "small-memory": (512, 512, 3, 1024),
    "small": (512, 192, 5, 512),
    "medium-memory": (2048, 512, 5, 1024),
}


def test_all_presets_exist_and_are_named() -> None:
    """Issue 3 §8: the paper presets plus ``cpu``; each is an R2IConfig naming itself."""
    assert set(PRESETS) == set(ALL_PRESETS)
    for name in ALL_PRESETS:
        cfg = get_preset(name)
        assert isinstance(cfg, R2IConfig)
        assert cfg.preset == name
        assert get_preset(name) == cfg  # deterministic, fresh each call
    with pytest.raises(ValueError, match="small-memory"):
        get_preset("large")


@pytest.mark.parametrize("name", sorted(TABLE_1))
def test_table_1_sizes(name: str) -> None:
    """Paper Table 1: h_t size, x_t size per layer, number of SSM layers, SSM units."""
    wm = get_preset(name).world_model
    assert (wm.deter, wm.ssm.state_size, wm.ssm.n_layers, wm.units) == TABLE_1[name]


def test_popgym_preset_uses_pr4_sizes() -> None:
    """Official ``configs.yaml``: H 1024, P 512, L 5, deter 512, enc 1x512, heads 2x512,
    (stoch, hidden) policy inputs, 4 x 1024 batches, train ratio 64."""
    cfg = get_preset("popgym")
    wm, ac = cfg.world_model, cfg.actor_critic
    assert (wm.units, wm.ssm.state_size, wm.ssm.n_layers, wm.deter) == (1024, 512, 5, 512)
    assert (wm.encoder_layers, wm.encoder_units) == (1, 512)
    assert (wm.decoder_layers, wm.decoder_units) == (1, 512)  # decoder.mlp_layers: 1
    assert (wm.head_layers, wm.head_units, ac.actor_layers, ac.actor_units) == (2, 512, 2, 512)
    assert ac.policy_features == "hidden"
    assert (cfg.batch_size, cfg.batch_length, cfg.train_ratio) == (4, 1024, 64)


@pytest.mark.parametrize("name", ["small-memory", "popgym", "bsuite", "small", "medium-memory"])
def test_table_2_shared_hyperparameters(name: str) -> None:
    """Paper Table 2 values shared by every domain (official ``configs.yaml``)."""
    cfg = get_preset(name)
    wm, ac = cfg.world_model, cfg.actor_critic
    assert (wm.stoch, wm.classes, wm.unimix) == (32, 32, 0.01)
    assert wm.ssm.n_blocks == 8 and (wm.ssm.dt_min, wm.ssm.dt_max) == (1e-3, 1e-1)
    assert wm.ssm.discretization == "bilinear"
    assert wm.reward_bins == 255 and wm.free_nats == 1.0
    assert wm.model_eps == 1e-8
    assert ac.imag_horizon == 15 and ac.gamma == 1 - 1 / 333 and ac.lam == 0.95  # horizon 333
    assert wm.ssm.c_init == "r2i" and not wm.ssm.clip_eigs and wm.symlog_onehot
    assert ac.slow_critic_fraction == 0.02 and ac.slow_critic_reg == 1.0  # EMA decay 0.98
    assert ac.retnorm_decay == 0.99 and (ac.retnorm_low, ac.retnorm_high) == (5.0, 95.0)
    assert ac.retnorm_max == 1.0
    assert ac.ac_eps == 1e-5
    if name == "medium-memory":  # official ``configs.yaml`` mmaze column
        assert (wm.dyn_scale, wm.rep_scale) == (0.8, 0.2)
        assert (wm.model_lr, wm.model_clip, wm.model_weight_decay) == (3e-4, 200.0, 1e-2)
        assert (ac.actor_lr, ac.critic_lr, ac.entropy) == (1e-4, 1e-4, 1e-3)
        assert ac.policy_features == "full"
        assert (wm.encoder_layers, wm.encoder_units, wm.cnn_depth) == (4, 400, 48)
        assert (wm.decoder_layers, wm.decoder_units) == (4, 400)
        assert (ac.actor_clip, ac.critic_clip) == (200.0, 100.0)  # actor_opt.clip: 200 only
        assert (wm.head_layers, wm.head_units, ac.actor_layers, ac.actor_units) == (
            4,
            1024,
            4,
            1024,
        )
    else:
        assert (wm.dyn_scale, wm.rep_scale) == (0.5, 0.1)
        assert (wm.model_lr, wm.model_clip, wm.model_weight_decay) == (1e-4, 1000.0, 0.0)
        assert (ac.actor_lr, ac.critic_lr, ac.entropy) == (3e-5, 3e-5, 3e-4)
        assert (ac.actor_clip, ac.critic_clip) == (100.0, 100.0)
    # Table 2 "in all environments": FIFO 1e7, batch 4 x 1024 (issue 19 item 1 for "small").
    assert (cfg.buffer_size, cfg.batch_size, cfg.batch_length) == (10_000_000, 4, 1024)


def test_bsuite_and_small_presets_follow_the_paper_then_the_official_configs() -> None:
    """Issue 19: BSuite's output-state policy (official code) with configs_backup's train_ratio and
    MLPs;
    Small's dmc_proprio train_ratio and 5 x 1024 encoder/decoder."""
    bsuite, small = get_preset("bsuite"), get_preset("small")
    assert bsuite.actor_critic.policy_features == "output" and bsuite.train_ratio == 1024
    wm = bsuite.world_model
    assert (wm.units, wm.deter, wm.ssm.state_size, wm.ssm.n_layers) == (1024, 512, 512, 3)
    assert (wm.encoder_layers, wm.encoder_units, wm.decoder_layers, wm.decoder_units) == (
        5, 1024, 5, 1024,
    )  # fmt: skip
    wm = small.world_model
    assert small.actor_critic.policy_features == "output" and small.train_ratio == 512
    assert (wm.encoder_layers, wm.encoder_units, wm.decoder_layers, wm.decoder_units) == (
        5, 1024, 5, 1024,
    )  # fmt: skip
    assert (wm.head_layers, wm.head_units, wm.cnn_depth) == (2, 512, 32)


def test_a_config_saved_before_the_new_fields_rebuilds_the_same_model() -> None:
    """Issue 19: dicts without c_init, clip_eigs, decoder_*, symlog_onehot, actor/critic clips
    (model files of earlier versions) load with the values those models were built with."""
    data = get_preset("medium-memory").to_dict()
    for name in ("c_init", "clip_eigs"):
        del data["world_model"]["ssm"][name]
    for name in ("decoder_layers", "decoder_units", "symlog_onehot"):
        del data["world_model"][name]
    del data["actor_critic"]["actor_clip"], data["actor_critic"]["critic_clip"]
    data["actor_critic"]["ac_clip"] = 200.0
    old = R2IConfig.from_dict(data)
    wm, ac = old.world_model, old.actor_critic
    assert (wm.ssm.c_init, wm.ssm.clip_eigs, wm.symlog_onehot) == ("s5", False, False)
    assert (wm.decoder_layers, wm.decoder_units) == (wm.head_layers, wm.head_units) == (4, 1024)
    assert (ac.actor_clip, ac.critic_clip) == (200.0, 200.0)
    new = get_preset("medium-memory")
    assert R2IConfig.from_dict(new.to_dict()) == new


def test_cpu_preset_is_small() -> None:
    """The ``cpu`` preset is a valid, much smaller config (issue 3 §8)."""
    cfg = get_preset("cpu")
    big = get_preset("small-memory")
    assert cfg.world_model.units < big.world_model.units
    assert cfg.world_model.ssm.state_size < big.world_model.ssm.state_size
    assert cfg.world_model.ssm.state_size % cfg.world_model.ssm.n_blocks == 0
    assert cfg.prefill == cfg.learning_starts > 0


def test_override_reaches_nested_fields() -> None:
    """``override`` sets fields at any depth by their unique name and leaves the rest alone."""
    base = get_preset("cpu")
    cfg = base.override(
        batch_size=3, units=40, state_size=24, discretization="zoh", gamma=0.9, sequence_model="gru"
    )
    assert cfg.batch_size == 3
    assert cfg.world_model.units == 40 and cfg.world_model.sequence_model == "gru"
    assert cfg.world_model.ssm.state_size == 24 and cfg.world_model.ssm.discretization == "zoh"
    assert cfg.actor_critic.gamma == 0.9
    # Untouched fields keep the preset's values, and the original is not modified.
    assert cfg.world_model.deter == base.world_model.deter
    assert cfg.world_model.ssm.n_layers == base.world_model.ssm.n_layers
    assert cfg.actor_critic.lam == base.actor_critic.lam
    assert base.batch_size == 16 and base.world_model.units == 128
    assert base.override() == base


def test_field_names_unique_and_complete() -> None:
    """Every leaf field name is unique across the tree, so override-by-name is unambiguous."""
    leaves: list[str] = []
    for cls in (R2IConfig, WorldModelConfig, ActorCriticConfig, SSMConfig):
        leaves += [f.name for f in dataclasses.fields(cls)]
    nested = {"world_model", "actor_critic", "ssm"}
    leaf_names = [n for n in leaves if n not in nested]
    assert len(leaf_names) == len(set(leaf_names))
    assert field_names() == set(leaf_names)


def test_override_rejects_unknown_fields() -> None:
    """An unknown name is an error that lists the valid fields (nothing is silently ignored)."""
    cfg = get_preset("cpu")
    with pytest.raises(TypeError, match="batch_sise"):
        cfg.override(batch_sise=8)
    with pytest.raises(TypeError, match="Valid fields"):
        cfg.override(units=8, not_a_field=1)


def test_configs_are_frozen() -> None:
    """Frozen dataclasses at every level."""
    cfg = get_preset("cpu")
    for obj, name in (
        (cfg, "batch_size"),
        (cfg.world_model, "units"),
        (cfg.world_model.ssm, "state_size"),
        (cfg.actor_critic, "gamma"),
    ):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(obj, name, 1)
    hash(cfg)  # frozen and hashable: usable as a static jit argument


@pytest.mark.parametrize("name", ALL_PRESETS)
def test_to_dict_from_dict_round_trip(name: str) -> None:
    """to_dict -> (JSON) -> from_dict gives back an equal config."""
    cfg = get_preset(name).override(units=24, discretization="zoh", lam=0.5)
    data = cfg.to_dict()
    assert isinstance(data["world_model"]["ssm"], dict)
    assert R2IConfig.from_dict(data) == cfg
    assert R2IConfig.from_dict(json.loads(json.dumps(data))) == cfg


@pytest.mark.parametrize(
    "overrides",
    [
        {"batch_size": 0},
        {"batch_length": 1},
        {"train_ratio": 0.0},
        {"buffer_size": 10, "batch_length": 32},
        {"learning_starts": -1},
        {"sequence_model": "lstm"},
        {"policy_features": "latent"},
        {"state_size": 60, "n_blocks": 8},
    ],
)
def test_invalid_values_raise_value_error(overrides: dict[str, Any]) -> None:
    """Invalid values are rejected with a ValueError naming the field, via override or ctor."""
    with pytest.raises(ValueError, match=next(iter(overrides))):
        get_preset("cpu").override(**overrides)


def test_invalid_values_raise_in_constructor_and_from_dict() -> None:
    """Validation also runs on direct construction and on from_dict."""
    with pytest.raises(ValueError, match="batch_size"):
        R2IConfig(batch_size=0)
    data = get_preset("cpu").to_dict()
    data["world_model"]["sequence_model"] = "transformer"
    with pytest.raises(ValueError, match="sequence_model"):
        R2IConfig.from_dict(data)


@pytest.mark.parametrize(
    "overrides",
    [
        pytest.param({"discretization": "euler"}, id="discretization"),
        pytest.param({"scan": "fast"}, id="scan"),
        pytest.param({"imag_horizon": 0}, id="imag_horizon"),
        pytest.param({"gamma": 1.5}, id="gamma"),
        pytest.param({"lam": -0.1}, id="lam"),
        pytest.param({"unimix": 1.5}, id="unimix"),
        pytest.param({"units": 0}, id="units"),
        pytest.param({"state_size": 0}, id="state_size"),
        pytest.param({"reward_bins": 1}, id="reward_bins"),
        pytest.param({"dt_min": 0.2, "dt_max": 0.1}, id="dt_range"),
        pytest.param({"head_features": "hidden"}, id="head_features"),
    ],
)
def test_other_invalid_values_raise_value_error(overrides: dict[str, Any]) -> None:
    """Out-of-range or unknown values of the other fields should be ValueErrors too."""
    try:
        get_preset("cpu").override(**overrides)
    except ValueError:
        return
    raise AssertionError(f"{overrides} was accepted")


def test_presets_table_reads_every_preset_and_names_each_source() -> None:
    """Issue 19: the README table has a column per preset, its values are the presets' own, and
    every cell carries a source from the legend (the cpu preset's departures marked ``cpu``)."""
    spec = importlib.util.spec_from_file_location("preset_table", TOOLS / "preset_table.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    LEGEND, presets_table = module.LEGEND, module.presets_table

    lines = presets_table().splitlines()
    header = lines[0].split(" | ")
    assert len(header) == len(PRESETS) + 1 and all(f"`{n}`" in lines[0] for n in PRESETS)
    rows = {line.split(" | ")[0].lstrip("| "): line for line in lines[3:] if line.startswith("|")}
    assert "4 x 1024 <sup>T2</sup>" in rows["batch"] and "16 x 64 <sup>cpu</sup>" in rows["batch"]
    assert "5 x 1024 <sup>bs</sup>" in rows["decoder MLP"]
    assert "200 / 100 <sup>mm</sup>" in rows["actor / critic clip"]
    for line in rows.values():
        cells = line.strip("|").split(" | ")[1:]
        assert all(cell.split("<sup>")[1].split("</sup>")[0] in LEGEND for cell in cells), line
