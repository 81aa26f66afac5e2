"""The model-file codec: what ``R2I.save`` writes beyond SB3's zip layout, and how it is read.

:func:`write` writes a model; :func:`read` checks a file before anything in it is read
(:func:`check_archive`), then reads its attributes and parameter groups; :func:`set_parameters`
puts parameter groups into a model (``R2I.set_parameters`` and ``R2I.load``), through the
views (:class:`ParameterGroup`) that SB3's ``get_parameters`` reads. The pytree <-> tensor
encoding is :mod:`r2i_agent.file_format`'s.

File format :data:`SAVE_FORMAT` = 2. A model file is SB3's zip with these members:

* ``data``: JSON of the model's attributes (SB3's ``data_to_json``), with the config in
  ``_config_data`` (``R2IConfig.to_dict()``), the format in ``_r2i_format`` and the values SB3
  would pickle (the spaces, the policy alias, the last observation, the episode buffers) as
  plain JSON in ``_r2i_json`` (:mod:`r2i_agent.file_format` documents that schema);
* ``<group>.pth`` for each of :data:`PARAM_GROUPS`, a flat ``{name: tensor}`` dict that
  ``torch.load(member, weights_only=True)`` reads without any JAX code:

  - ``world_model``, ``actor``, ``critic``, ``slow_critic``: the Flax parameters
    (``TrainState.wm_params``, ``actor_params``, ``critic_params``, ``slow_critic_params``),
    e.g. ``params.MLP_0.Dense_0.Dense_0.kernel``;
  - ``optimizer``: the optax states of the three optimisers, under ``world_model.``,
    ``actor.`` and ``critic.`` (e.g. ``actor.1.mu.params.MLP_0.Dense_0.Dense_0.kernel``);
  - ``training_state``: ``return_norm.low``, ``return_norm.high``, ``reward_rms``,
    ``updates``, ``skipped`` (from the ``TrainState``), ``rng_key`` (the ``Learner``'s PRNG
    key data) and the ``Learner``'s counters ``env_steps``, ``train_steps``,
    ``train_credit``, ``replay_records_loaded``: all that an exact resume needs;

  a tensor's name is its leaf's pytree path joined with dots, dict keys and sequence indices
  as they are, as in a torch ``state_dict`` (``file_format.tree_names``). Dtypes torch cannot
  hold (bfloat16, unsigned ints wider than 8 bits) are stored bit-exactly as the signed int of
  the same width (``file_format.to_tensor``) and viewed back on load;
* SB3's own ``pytorch_variables.pth`` (an empty dict: R2I has no torch variables),
  ``_stable_baselines3_version`` and ``system_info.txt``.

The replay buffer is not in the model file: ``save_replay_buffer`` writes ``SequenceReplay``'s
own ``.npz`` archive (no pickle).

Versions. In format 1 the ``data`` entries JSON cannot hold were SB3's base64 cloudpickles;
such files still load, their entries read by the restricted unpickler of
:mod:`r2i_agent.safe_pickle` (which resolves the policy aliases under their public path,
``r2i_agent.algorithm``), and saving one again writes format 2. Since format 2 those entries
are plain JSON in ``_r2i_json``, so a file R2I writes holds no pickle at all. Before reading,
:func:`check_archive` refuses a file that is no zip, fails its CRC check, lacks the JSON
``data`` with the ``_r2i_format`` marker (not R2I's) or a group member, or has a format newer
than :data:`SAVE_FORMAT`; weights holding NaN or inf are refused at load.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import pathlib
import warnings
import zipfile
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any, NamedTuple, TypeVar

import jax
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.utils import check_for_correct_spaces, get_system_info
from stable_baselines3.common.vec_env.patch_gym import _convert_space

from r2i_agent import file_format, safe_pickle
from r2i_agent.atomic import atomic_write
from r2i_agent.build import loading, shared_agent
from r2i_agent.checks import check_finite_tree
from r2i_agent.config import R2IConfig, field_names
from r2i_agent.environment import wrap_env
from r2i_agent.file_format import tree_from_state_dict, tree_names, tree_state_dict
from r2i_agent.limits import oversized_member, oversized_tensor
from r2i_agent.policies import POLICY_ALIASES
from r2i_agent.spaces import action_spec, obs_spec
from r2i_agent.train import Learner

if TYPE_CHECKING:
    from stable_baselines3.common.type_aliases import GymEnv
    from stable_baselines3.common.vec_env import VecEnv

    from r2i_agent.algorithm import R2I

SelfR2I = TypeVar("SelfR2I", bound="R2I")

__all__ = [
    "EXCLUDED",
    "PARAM_GROUPS",
    "SAVE_FORMAT",
    "ParameterGroup",
    "Saved",
    "check_archive",
    "check_shapes",
    "expected_shapes",
    "read",
    "restore",
    "set_parameters",
    "write",
]

# Version of what ``save`` writes beyond SB3's own layout (the parameter groups below).
SAVE_FORMAT = 2
# The parameter groups, each one ``<name>.pth`` member holding a flat name -> tensor dict.
PARAM_GROUPS = ("world_model", "actor", "critic", "slow_critic", "optimizer", "training_state")
# Where each group lives: TrainState fields, and the Learner's counters (all exact on resume).
_PARAM_FIELDS = {
    "world_model": "wm_params",
    "actor": "actor_params",
    "critic": "critic_params",
    "slow_critic": "slow_critic_params",
}
_OPTIMIZER_FIELDS = {"world_model": "wm_opt", "actor": "actor_opt", "critic": "critic_opt"}
_TRAINING_FIELDS = ("return_norm", "reward_rms", "updates", "skipped")
_LEARNER_COUNTERS = {
    "env_steps": np.int64,
    "train_steps": np.int64,
    "train_credit": np.float64,
    "replay_records_loaded": np.int64,
}


# The face's attributes that are never saved: rebuilt by ``_setup_model``, or written as plain
# JSON in ``file_format.JSON_ENTRY`` instead.
EXCLUDED = (
    "config", "_learner", "_agent", "_jax_device", "_device_request", "_devices_request",
    "_replay_dir", "_parallel", "_predict_key", "_deterministic_key", "_carry_template",
    "_state_keys", "_interrupt", *file_format.JSON_KEYS,
)  # fmt: skip


class ParameterGroup:
    """A torch-module-like view of one parameter group of an :class:`R2I` model.

    SB3's ``get_parameters`` / ``set_parameters`` / ``save`` / ``load`` call ``state_dict()``
    and ``load_state_dict(sd, strict=...)`` on the names from ``_get_torch_save_params``;
    this object answers them from (and into) the model's JAX state.
    """

    def __init__(self, model: R2I, name: str) -> None:
        self._model = model
        self._name = name

    def state_dict(self) -> dict[str, th.Tensor]:
        return tree_state_dict(group_tree(self._model.learner, self._name))

    def load_state_dict(self, state_dict: Mapping[str, Any], strict: bool = True) -> None:
        template = group_tree(self._model.learner, self._name)
        tree = tree_from_state_dict(template, state_dict, strict, self._name)
        set_group_trees(self._model.learner, {self._name: tree})

    def __repr__(self) -> str:  # cheap: W&B's callback str()s every attribute
        return f"ParameterGroup({self._name!r})"


def group_tree(learner: Learner, name: str) -> Any:
    """The pytree behind one parameter group (see :data:`PARAM_GROUPS`)."""
    state = learner.state
    if name in _PARAM_FIELDS:
        return getattr(state, _PARAM_FIELDS[name])
    if name == "optimizer":
        return {group: getattr(state, f) for group, f in _OPTIMIZER_FIELDS.items()}
    if name == "training_state":
        return {
            **{f: getattr(state, f) for f in _TRAINING_FIELDS},
            "rng_key": jax.random.key_data(learner.key),
            **{c: dtype(getattr(learner, c)) for c, dtype in _LEARNER_COUNTERS.items()},
        }
    raise ValueError(f"Unknown parameter group {name!r}; R2I has {', '.join(PARAM_GROUPS)}.")


def set_group_trees(learner: Learner, trees: Mapping[str, Any]) -> None:
    """Replace whole parameter groups (numpy pytrees shaped like :func:`group_tree`'s), each
    placed as the learner trains (``Learner.place``: on its device, or replicated)."""
    put = learner.place
    changes: dict[str, Any] = {}
    for name, tree in trees.items():
        if name in _PARAM_FIELDS:
            changes[_PARAM_FIELDS[name]] = put(tree)
        elif name == "optimizer":
            changes.update({f: put(tree[group]) for group, f in _OPTIMIZER_FIELDS.items()})
        elif name == "training_state":
            changes.update({f: put(tree[f]) for f in _TRAINING_FIELDS})
        else:
            raise ValueError(
                f"Unknown parameter group {name!r}; R2I has {', '.join(PARAM_GROUPS)}."
            )
    learner.state = learner.state._replace(**changes)
    if "training_state" in trees:
        tree = trees["training_state"]
        impl = jax.random.key_impl(learner.key)
        learner.key = jax.random.wrap_key_data(np.asarray(tree["rng_key"]), impl=impl)
        for counter in _LEARNER_COUNTERS:
            setattr(learner, counter, np.asarray(tree[counter]).item())


# --------------------------------------------------------------------------- files


def path_name(path: Any) -> str:
    """A path or file object, as error messages name it."""
    return os.fspath(path) if isinstance(path, str | os.PathLike) else repr(path)


def with_suffix(path: str | os.PathLike[str], suffix: str) -> str:
    """``path`` with ``suffix`` appended when it has none."""
    if not isinstance(path, str | os.PathLike):
        raise TypeError(f"Expected a file path, got {type(path).__name__}.")
    text = os.fspath(path)
    return text if pathlib.Path(text).suffix else text + suffix


def check_archive(path: Any) -> Any:
    """Check that ``path`` is an intact zip written by ``R2I.save``; return what to read.

    :raises FileNotFoundError: if there is no such file.
    :raises ValueError: naming the file and the problem.
    """
    name = path_name(path)
    source = path
    if isinstance(path, str | os.PathLike):
        source = pathlib.Path(path)
        if not source.exists() and source.with_name(source.name + ".zip").exists():
            source = source.with_name(source.name + ".zip")
            name = str(source)
        if not source.exists():
            raise FileNotFoundError(f"No R2I model at {name}.")
        if source.is_dir():
            raise ValueError(f"Cannot load R2I model from {name}: it is a folder.")
    position = None if isinstance(source, pathlib.Path) else source.tell()
    problem = f"Cannot load R2I model from {name}"
    try:
        with zipfile.ZipFile(source) as archive:
            members = archive.namelist()
            # Declared sizes first: nothing is decompressed (not even by the CRC check) for a
            # member that claims to expand past the bound (a zip bomb).
            inflated = oversized_member(archive)
            corrupt = None if inflated else archive.testzip()
            data_text = None if inflated or "data" not in members else archive.read("data")
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as error:
        raise ValueError(
            f"{problem}: it is not a zip archive, or it is truncated ({error})."
        ) from None
    finally:
        if position is not None:
            source.seek(position)
    if inflated:
        raise ValueError(f"{problem}: {inflated}.")
    if corrupt is not None:
        raise ValueError(f"{problem}: member {corrupt!r} is corrupt (its CRC check fails).")
    if data_text is None:
        raise ValueError(
            f"{problem}: it has no 'data' member, so it was not written by R2I.save "
            f"(members: {members[:8]})."
        )
    try:
        data = json.loads(data_text)
    except ValueError:
        raise ValueError(f"{problem}: its 'data' member is not JSON.") from None
    if not isinstance(data, dict) or "_r2i_format" not in data:
        policy = data.get("policy_class", {}) if isinstance(data, dict) else {}
        module = policy.get("__module__") if isinstance(policy, dict) else None
        origin = f" (its policy comes from {module})" if module else ""
        raise ValueError(
            f"{problem}: it is not an R2I model{origin}; it has no R2I format marker. "
            "Load it with the algorithm that saved it."
        )
    if not isinstance(data["_r2i_format"], int) or data["_r2i_format"] > SAVE_FORMAT:
        raise ValueError(
            f"{problem}: it has format {data['_r2i_format']!r}, newer than this r2i-agent "
            f"reads ({SAVE_FORMAT}); upgrade r2i-agent."
        )
    absent = [f"{group}.pth" for group in PARAM_GROUPS if f"{group}.pth" not in members]
    if absent:
        raise ValueError(f"{problem}: members {absent} are missing (the file is incomplete).")
    return source


def read_zip(
    path: Any,
    load_data: bool = True,
    custom_objects: dict[str, Any] | None = None,
    allow_pickle: bool = False,
    **kwargs: Any,
) -> tuple[dict[str, Any] | None, dict[str, Any], Any, dict[str, str]]:
    """The ``data`` attributes (read by :func:`r2i_agent.safe_pickle.read_data`: no code from
    the file runs unless ``allow_pickle``), the parameter groups (SB3's
    ``load_from_zip_file``, ``torch.load(weights_only=True)``), the torch variables and the
    data entries refused; errors while reading members become ``ValueError``."""
    try:
        data, refused = None, {}
        if load_data:
            position = None if isinstance(path, str | os.PathLike) else path.tell()
            with zipfile.ZipFile(path) as archive:
                text = archive.read("data")
            if position is not None:
                path.seek(position)
            data, refused = safe_pickle.read_data(text, custom_objects, allow_pickle)
            data = file_format.decode_entries(data)  # format 2: the plain-JSON attributes
            data.update(custom_objects or {})  # which still replace what the file holds
        _, params, variables = load_from_zip_file(path, load_data=False, **kwargs)
    except Exception as error:  # torch/pickle errors from a damaged .pth, zip errors...
        raise ValueError(
            f"Cannot load R2I model from {path_name(path)}: a member could not be read "
            f"({type(error).__name__}: {error})."
        ) from None
    inflated = oversized_tensor(params or {})  # before anything copies a tensor
    if inflated is not None:
        raise ValueError(f"Cannot load R2I model from {path_name(path)}: {inflated}.")
    return data, params, variables, refused


# --------------------------------------------------------------------------- the codec


def write(
    model: R2I,
    path: str | pathlib.Path | io.BufferedIOBase,
    exclude: Iterable[str] | None = None,
    include: Iterable[str] | None = None,
) -> None:
    """Write ``model`` in the format above (``R2I.save``): to a path atomically, ``.zip``
    appended when it has no suffix, or to a writable binary file object."""
    alias = model.policy_class.__name__
    encoded = file_format.encode_entries(
        model.__dict__, alias if alias in model.policy_aliases else "auto"
    )
    setattr(model, file_format.JSON_ENTRY, encoded)

    def save(f: Any) -> None:
        BaseAlgorithm.save(model, f, exclude=exclude, include=include)

    try:
        if not isinstance(path, str | os.PathLike):
            save(path)
            return
        target = pathlib.Path(path)
        if target.suffix == "":
            target = target.with_name(target.name + ".zip")
        target.parent.mkdir(parents=True, exist_ok=True)
        if model.replay_buffer is not None:
            model.replay_buffer.flush()  # a replay_dir then resumes exactly with the model
        atomic_write(target, save)
    finally:
        delattr(model, file_format.JSON_ENTRY)


class Saved(NamedTuple):
    """A model file's parts, as :func:`read` returns them."""

    name: str  # the file, as messages name it
    data: dict[str, Any]  # the face's attributes, spaces converted
    params: dict[str, Any]  # {group: {name: tensor}}


def read(
    path: str | pathlib.Path | io.BufferedIOBase,
    device: th.device | str = "auto",
    custom_objects: dict[str, Any] | None = None,
    print_system_info: bool = False,
    allow_pickle: bool = False,
) -> Saved:
    """Check and read a file :func:`write` wrote (``R2I.load``): no code from it runs unless
    ``allow_pickle``; refused entries are ignored with a ``UserWarning`` (an error for a space).

    :raises FileNotFoundError: if there is no such file.
    :raises ValueError: naming the file, for a missing member, a truncated, corrupt or foreign
        file, or weights holding NaN or inf.
    """
    name = path_name(path)
    if print_system_info:
        print("== CURRENT SYSTEM INFO ==")
        get_system_info()
    path = check_archive(path)
    data, params, _, refused = read_zip(
        path, device=device, custom_objects=custom_objects,
        print_system_info=print_system_info, allow_pickle=allow_pickle,
    )  # fmt: skip
    check_finite_tree(params or {}, f"R2I model from {name}")
    try:
        unknown = file_format.check_attributes(data or {}, trusted=custom_objects or {})
    except ValueError as error:
        raise ValueError(f"Cannot load R2I model from {name}: {error}.") from None
    if unknown:
        warnings.warn(
            f"R2I.load ignored data entries of {name} that R2I.save never writes: "
            f"{unknown[:8]}{' ...' if len(unknown) > 8 else ''}.",
            UserWarning,
            stacklevel=3,
        )
        for key in unknown:
            data.pop(key)  # type: ignore[union-attr]
    for key in ("observation_space", "action_space"):
        if key in refused:
            raise ValueError(
                f"Cannot load R2I model from {name}: its {key} was not read: "
                f"{refused[key]}. R2I.save never writes such a pickle, so the file was "
                "written by other code or tampered with. Only if you trust it, "
                "R2I.load(path, allow_pickle=True) unpickles it (running its code)."
            )
    if refused:
        reasons = "; ".join(f"{k}: {v}" for k, v in sorted(refused.items()))
        warnings.warn(
            f"R2I.load ignored data entries of {name} that would run code from the file "
            f"({reasons}). Pass allow_pickle=True only for a file you trust.",
            UserWarning,
            stacklevel=3,
        )
    if data is None or "observation_space" not in data or "action_space" not in data:
        raise ValueError(f"Cannot load R2I model from {name}: its data lacks the spaces.")
    for key in ("observation_space", "action_space"):
        data[key] = _convert_space(data[key])
    policy = data.get("policy_class", "auto")
    if isinstance(policy, str) and policy not in (*POLICY_ALIASES, "auto"):
        raise ValueError(
            f"Cannot load R2I model from {name}: its policy_class {policy!r:.40} is none of "
            f"{', '.join(POLICY_ALIASES)} or 'auto'."
        )
    try:  # the spaces R2I can act in, before anything is built for them
        obs_spec(data["observation_space"]), action_spec(data["action_space"])
    except (TypeError, ValueError) as error:
        raise ValueError(f"Cannot load R2I model from {name}: its spaces: {error}") from None
    return Saved(name, data, params)


def restore(
    cls: type[SelfR2I],
    saved: Saved,
    env: GymEnv | None,
    device: th.device | str,
    force_reset: bool,
    devices: int | str | None,
    replay_dir: str | os.PathLike[str] | None,
    kwargs: dict[str, Any],
) -> SelfR2I:
    """The model of a file :func:`read` read, built on ``env`` (``R2I.load``): the face
    constructed without its networks, the saved attributes and ``kwargs`` (attributes and
    config fields) set, then set up and filled with the saved parameters."""
    name, data = saved.name, saved.data
    if "policy_kwargs" in kwargs and kwargs["policy_kwargs"] != data.get("policy_kwargs"):
        raise ValueError(
            f"The specified policy_kwargs {kwargs['policy_kwargs']} differ from those "
            f"stored in {name}: {data.get('policy_kwargs')}."
        )
    if env is not None:
        env = wrap_env(env, data.get("verbose", 0))
        check_env(env, saved)
        if force_reset:
            data["_last_obs"] = None
        data["n_envs"] = env.num_envs
    elif "env" in data:
        env = data["env"]
    policy = data.pop("policy_class", "auto")  # an alias (format 2) or the class
    with loading():  # the file's config replaces the one built here: announce nothing
        model = cls(
            policy=policy, env=env, device=device, devices=devices, replay_dir=replay_dir,
            _init_setup_model=False,
        )  # fmt: skip
    model.__dict__.update(data)
    config_fields = field_names()
    config_updates = {k: v for k, v in kwargs.items() if k in config_fields}
    attributes = {k: v for k, v in kwargs.items() if k not in config_fields}
    unknown = sorted(k for k in attributes if k not in model.__dict__)
    if unknown:
        raise TypeError(
            f"R2I.load() got unexpected keyword argument(s) {unknown}: pass saved attributes "
            "(e.g. verbose, tensorboard_log, seed) or config fields (e.g. train_ratio)."
        )
    model.__dict__.update(attributes)
    try:
        config = R2IConfig.from_dict(model._config_data)
    except (KeyError, TypeError, ValueError) as error:
        problem = f"lacks {error}" if isinstance(error, KeyError) else f"is invalid: {error}"
        raise ValueError(f"Cannot load R2I model from {name}: its config {problem}") from None
    if config_updates:
        config = config.override(**config_updates)
        model._config_data = config.to_dict()
    check_shapes(saved, config)  # before anything the config sizes is allocated
    model._setup_model(initialise=False)
    try:
        model.set_parameters(saved.params, exact_match=True)
    except ValueError as error:
        raise ValueError(f"Cannot load R2I model from {name}: {error}") from None
    replay = model.learner.replay
    if len(replay):  # a resumed replay_dir (after the file's counters were restored)
        model._adopt_replay(replay, repr(replay.directory))
    return model


def expected_shapes(
    config: R2IConfig, observation_space: Any, action_space: Any
) -> dict[str, dict[str, tuple[int, ...]]]:
    """``{group: {tensor name: shape}}`` that a model of ``config`` on these spaces saves,
    from ``jax.eval_shape`` of its initialisation: nothing is allocated, however large the
    config's sizes are."""
    _, init = shared_agent(config, observation_space, action_space)
    state = jax.eval_shape(init, jax.random.key(0))
    key_data = jax.eval_shape(lambda: jax.random.key_data(jax.random.key(0)))
    trees = {group: getattr(state, field) for group, field in _PARAM_FIELDS.items()}
    trees["optimizer"] = {group: getattr(state, f) for group, f in _OPTIMIZER_FIELDS.items()}
    trees["training_state"] = {
        **{f: getattr(state, f) for f in _TRAINING_FIELDS},
        "rng_key": key_data,
        **{c: jax.ShapeDtypeStruct((), dtype) for c, dtype in _LEARNER_COUNTERS.items()},
    }
    return {
        group: {name: tuple(leaf.shape) for name, leaf in tree_names(tree)}
        for group, tree in trees.items()
    }


def check_shapes(saved: Saved, config: R2IConfig) -> None:
    """``ValueError`` unless the file's tensors have exactly the names and shapes its own
    config implies (:func:`expected_shapes`), checked before any model is built: a config
    edited to claim sizes its tensors do not hold is refused without allocating them."""
    data, name = saved.data, saved.name
    # Depths first: tracing builds each layer in Python, so 2**31 layers would hang even
    # jax.eval_shape. Every layer has a tensor, so no depth exceeds the file's tensor count.
    tensors = sum(len(group) for group in saved.params.values() if isinstance(group, Mapping))
    parts = (config.world_model, config.world_model.ssm, config.actor_critic)
    for part in parts:
        for field in dataclasses.fields(part):
            depth = getattr(part, field.name)
            if field.name.endswith("layers") and isinstance(depth, int) and depth > tensors:
                raise ValueError(
                    f"Cannot load R2I model from {name}: its config's {field.name}={depth} "
                    f"asks for more layers than its {tensors} tensors can hold."
                )
    expected = expected_shapes(config, data["observation_space"], data["action_space"])
    for group, want in expected.items():
        have = saved.params.get(group, {})
        missing, unexpected = sorted(set(want) - set(have)), sorted(set(have) - set(want))
        if missing or unexpected:
            raise ValueError(
                f"Cannot load R2I model from {name}: group {group!r} does not hold the tensors "
                f"its config implies: missing {missing[:3]} ({len(missing)}), unexpected "
                f"{unexpected[:3]} ({len(unexpected)}). The config and the tensors disagree: "
                "the file is damaged or was edited."
            )
        for tensor, shape in want.items():
            held = tuple(have[tensor].shape)
            if held != shape:
                raise ValueError(
                    f"Cannot load R2I model from {name}: its config implies {group} tensor "
                    f"{tensor!r} of shape {shape}, and the file holds {held}. The config and "
                    "the tensors disagree: the file is damaged or was edited."
                )


def check_env(env: VecEnv, saved: Saved) -> None:
    """``ValueError`` naming the file unless ``env`` has the saved model's spaces."""
    data = saved.data
    try:
        check_for_correct_spaces(env, data["observation_space"], data["action_space"])
    except ValueError as error:
        raise ValueError(
            f"Cannot load R2I model from {saved.name} onto this env: {error}. The model was "
            f"trained with observation_space={data['observation_space']} and "
            f"action_space={data['action_space']}."
        ) from None


def set_parameters(
    model: R2I,
    load_path_or_dict: str | pathlib.Path | io.BufferedIOBase | dict[str, Any],
    exact_match: bool = True,
    device: th.device | str = "auto",
) -> None:
    """Put parameter groups from a model file or a ``{group: {name: tensor}}`` dict into
    ``model`` (``R2I.set_parameters``), checked whole before any is replaced."""
    if isinstance(load_path_or_dict, dict):
        params, source = load_path_or_dict, "the given dict"
    else:
        source = path_name(load_path_or_dict)
        archive = check_archive(load_path_or_dict)
        _, params, _, _ = read_zip(archive, device=device, load_data=False)
    check_finite_tree(params, f"parameters from {source}")
    unknown = sorted(set(params) - set(PARAM_GROUPS))
    if unknown:
        raise ValueError(
            f"Cannot set parameters from {source}: unknown group(s) {unknown}; R2I has "
            f"{', '.join(PARAM_GROUPS)}."
        )
    missing = sorted(set(PARAM_GROUPS) - set(params))
    if exact_match and missing:
        raise ValueError(
            f"Cannot set parameters from {source}: missing group(s) {missing} "
            "(pass exact_match=False to update only some groups)."
        )
    learner, trees = model.learner, {}
    for name, state_dict in params.items():
        try:
            template = group_tree(learner, name)
            trees[name] = tree_from_state_dict(template, state_dict, exact_match, name)
        except ValueError as error:
            raise ValueError(f"Cannot set parameters from {source}: {error}") from None
    set_group_trees(learner, trees)
