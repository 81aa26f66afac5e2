"""Model files: what ``R2I.save`` writes beyond SB3's zip layout, and the methods that read it.

``R2I`` inherits :class:`PersistenceMixin`: ``save``, ``load``, ``set_parameters``, the
parameter-group views that SB3's ``get_parameters`` reads, and ``save_replay_buffer`` /
``load_replay_buffer``. The module functions check a file before anything in it is read, and
read it; the pytree <-> tensor encoding is :mod:`r2i_agent.file_format`'s.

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
  as they are, as in a torch ``state_dict`` (``file_format._tree_names``). Dtypes torch cannot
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
:func:`_check_archive` refuses a file that is no zip, fails its CRC check, lacks the JSON
``data`` with the ``_r2i_format`` marker (not R2I's) or a group member, or has a format newer
than :data:`SAVE_FORMAT`; weights holding NaN or inf are refused at load.
"""

from __future__ import annotations

import io
import json
import os
import pathlib
import warnings
import zipfile
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any, TypeVar

import jax
import numpy as np
import torch as th
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.utils import check_for_correct_spaces, get_system_info
from stable_baselines3.common.vec_env.patch_gym import _convert_space

from r2i_agent import file_format, safe_pickle
from r2i_agent.atomic import atomic_write
from r2i_agent.checks import check_finite_tree
from r2i_agent.config import R2IConfig, field_names
from r2i_agent.construction import loading
from r2i_agent.file_format import tree_from_state_dict, tree_state_dict
from r2i_agent.replay import SequenceReplay

if TYPE_CHECKING:
    from r2i_agent.algorithm import R2I

__all__ = [
    "PARAM_GROUPS",
    "SAVE_FORMAT",
    "ParameterGroup",
    "PersistenceMixin",
]

SelfR2I = TypeVar("SelfR2I", bound="R2I")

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
        return tree_state_dict(self._model._group_tree(self._name))

    def load_state_dict(self, state_dict: Mapping[str, Any], strict: bool = True) -> None:
        template = self._model._group_tree(self._name)
        tree = tree_from_state_dict(template, state_dict, strict, self._name)
        self._model._set_group_trees({self._name: tree})

    def __repr__(self) -> str:  # cheap: W&B's callback str()s every attribute
        return f"ParameterGroup({self._name!r})"


# --------------------------------------------------------------------------- files


def _path_name(path: Any) -> str:
    return os.fspath(path) if isinstance(path, str | os.PathLike) else repr(path)


def _with_suffix(path: str | os.PathLike[str], suffix: str) -> str:
    if not isinstance(path, str | os.PathLike):
        raise TypeError(f"Expected a file path, got {type(path).__name__}.")
    text = os.fspath(path)
    return text if pathlib.Path(text).suffix else text + suffix


def _check_archive(path: Any) -> Any:
    """Check that ``path`` is an intact zip written by ``R2I.save``; return what to read.

    :raises FileNotFoundError: if there is no such file.
    :raises ValueError: naming the file and the problem.
    """
    name = _path_name(path)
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
            corrupt = archive.testzip()
            data_text = archive.read("data") if "data" in members else None
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as error:
        raise ValueError(
            f"{problem}: it is not a zip archive, or it is truncated ({error})."
        ) from None
    finally:
        if position is not None:
            source.seek(position)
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


def _read_zip(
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
        return data, params, variables, refused
    except Exception as error:  # torch/pickle errors from a damaged .pth, zip errors...
        raise ValueError(
            f"Cannot load R2I model from {_path_name(path)}: a member could not be read "
            f"({type(error).__name__}: {error})."
        ) from None


# --------------------------------------------------------------------------- R2I methods


class PersistenceMixin:
    """``R2I``'s saving and loading (SB3's ``save`` / ``load`` / ``set_parameters`` /
    ``get_parameters`` semantics, in the file format above)."""

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "config",
            "_learner",
            "_agent",
            "_jax_device",
            "_device_request",
            "_devices_request",
            "_replay_dir",
            "_parallel",
            "_predict_key",
            "_deterministic_key",
            "_carry_template",
            "_state_keys",
            "_interrupt",
            *file_format.JSON_KEYS,  # written as plain JSON in file_format.JSON_ENTRY instead
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return list(PARAM_GROUPS), []

    # The parameter groups, as SB3 finds them with ``recursive_getattr(model, name)``.
    world_model = property(lambda self: ParameterGroup(self, "world_model"))
    actor = property(lambda self: ParameterGroup(self, "actor"))
    critic = property(lambda self: ParameterGroup(self, "critic"))
    slow_critic = property(lambda self: ParameterGroup(self, "slow_critic"))
    optimizer = property(lambda self: ParameterGroup(self, "optimizer"))
    training_state = property(lambda self: ParameterGroup(self, "training_state"))

    def _group_tree(self, name: str) -> Any:
        """The pytree behind one parameter group (see ``PARAM_GROUPS``)."""
        learner = self.learner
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

    def _set_group_trees(self, trees: Mapping[str, Any]) -> None:
        """Replace whole parameter groups (numpy pytrees shaped like ``_group_tree``'s)."""
        learner = self.learner
        put = self._put_state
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

    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """Save the model in SB3's zip format, atomically.

        Members: ``data`` (JSON of the attributes, with the config), ``<group>.pth`` for each
        of ``world_model``, ``actor``, ``critic``, ``slow_critic``, ``optimizer`` and
        ``training_state`` (flat name -> tensor dicts: ``torch.load(f, weights_only=True)``
        reads them), and SB3's version and system info. The replay buffer is not included
        (see :meth:`save_replay_buffer`). A path is written to a temporary file in the same
        folder and moved into place, so a crash never leaves a half-written model.

        :param path: a path (``.zip`` is appended when it has no suffix) or a writable
            binary file object.
        :param exclude: attribute names to leave out, in addition to the default ones.
        :param include: attribute names to save although excluded by default.
        """
        alias = self.policy_class.__name__
        encoded = file_format.encode_entries(
            self.__dict__, alias if alias in self.policy_aliases else "auto"
        )
        setattr(self, file_format.JSON_ENTRY, encoded)
        try:
            if not isinstance(path, str | os.PathLike):
                super().save(path, exclude=exclude, include=include)
                return
            target = pathlib.Path(path)
            if target.suffix == "":
                target = target.with_name(target.name + ".zip")
            target.parent.mkdir(parents=True, exist_ok=True)
            if self._learner is not None:
                self._learner.replay.flush()  # a replay_dir then resumes exactly with the model
            save = super().save
            atomic_write(target, lambda f: save(f, exclude=exclude, include=include))
        finally:
            delattr(self, file_format.JSON_ENTRY)

    def set_parameters(
        self,
        load_path_or_dict: str | pathlib.Path | io.BufferedIOBase | dict[str, Any],
        exact_match: bool = True,
        device: th.device | str = "auto",
    ) -> None:
        """Load parameter groups from a saved model or a ``get_parameters()``-style dict.

        :param load_path_or_dict: a zip written by :meth:`save`, or ``{group: {name: tensor}}``.
        :param exact_match: require every group and every name (``False`` updates what is given).
        :param device: where torch puts the tensors while reading the zip.
        :raises ValueError: naming the file and the unknown, missing or mismatched entries.
        """
        if isinstance(load_path_or_dict, dict):
            params, source = load_path_or_dict, "the given dict"
        else:
            source = _path_name(load_path_or_dict)
            archive = _check_archive(load_path_or_dict)
            _, params, _, _ = _read_zip(archive, device=device, load_data=False)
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
        trees = {}
        for name, state_dict in params.items():
            try:
                trees[name] = tree_from_state_dict(
                    self._group_tree(name), state_dict, exact_match, name
                )
            except ValueError as error:
                raise ValueError(f"Cannot set parameters from {source}: {error}") from None
        self._set_group_trees(trees)

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfR2I],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        allow_pickle: bool = False,
        devices: int | str | None = None,
        replay_dir: str | os.PathLike[str] | None = None,
        **kwargs: Any,
    ) -> SelfR2I:
        """Load a model written by :meth:`save` (SB3's ``load`` semantics, clearer errors).

        To continue training exactly where it stopped::

            model = R2I.load("model.zip", env=env)
            model.load_replay_buffer("replay.pkl")   # optional, see save_replay_buffer
            model.learn(n, reset_num_timesteps=False)

        :param path: the zip (``.zip`` may be left out) or a readable binary file object.
        :param env: the env to continue on; its spaces must match, its number of envs may
            differ. ``None`` gives a model for ``predict`` (and ``set_env`` later).
        :param device: ``"auto"``, ``"cpu"`` or ``"cuda"`` (see the constructor).
        :param custom_objects: values that replace stored attributes without unpickling them.
        :param print_system_info: print the saving and the current system's versions.
        :param force_reset: reset the env before the next ``learn``.
        :param allow_pickle: unpickle the file's ``data`` entries as SB3 does. **This runs any
            code the file holds**: only for trusted files written by other tools. By default
            entries are read by :mod:`r2i_agent.safe_pickle`, which resolves only the spaces,
            arrays, deques and policy aliases R2I writes and refuses anything else unrun
            (ignored with a ``UserWarning``; a refused space is an error).
        :param devices: train data parallel over this many devices (see the constructor).
        :param replay_dir: keep the replay on disk in this folder; a folder that holds the
            replay of an earlier run (``R2I(..., replay_dir=...)``) is resumed, and counts as
            the prefill, as :meth:`load_replay_buffer` does.
        :param kwargs: attributes to change (e.g. ``verbose``, ``tensorboard_log``) and config
            fields that do not change the networks (e.g. ``train_ratio``, ``batch_size``).
        :raises ValueError: naming the file, for a missing member, a truncated, corrupt or
            foreign file, or an env whose spaces differ from the model's.
        """
        name = _path_name(path)
        if print_system_info:
            print("== CURRENT SYSTEM INFO ==")
            get_system_info()
        path = _check_archive(path)
        data, params, _, refused = _read_zip(
            path, device=device, custom_objects=custom_objects,
            print_system_info=print_system_info, allow_pickle=allow_pickle,
        )  # fmt: skip
        check_finite_tree(params or {}, f"R2I model from {name}")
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
                stacklevel=2,
            )
        if data is None or "observation_space" not in data or "action_space" not in data:
            raise ValueError(f"Cannot load R2I model from {name}: its data lacks the spaces.")
        for key in ("observation_space", "action_space"):
            data[key] = _convert_space(data[key])
        if "policy_kwargs" in kwargs and kwargs["policy_kwargs"] != data.get("policy_kwargs"):
            raise ValueError(
                f"The specified policy_kwargs {kwargs['policy_kwargs']} differ from those "
                f"stored in {name}: {data.get('policy_kwargs')}."
            )
        if env is not None:
            env = cls._wrap_env(env, data.get("verbose", 0))
            try:
                check_for_correct_spaces(env, data["observation_space"], data["action_space"])
            except ValueError as error:
                raise ValueError(
                    f"Cannot load R2I model from {name} onto this env: {error}. The model was "
                    f"trained with observation_space={data['observation_space']} and "
                    f"action_space={data['action_space']}."
                ) from None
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
        if config_updates:
            config = R2IConfig.from_dict(model._config_data).override(**config_updates)
            model._config_data = config.to_dict()
        model._setup_model(initialise=False)
        try:
            model.set_parameters(params, exact_match=True)
        except ValueError as error:
            raise ValueError(f"Cannot load R2I model from {name}: {error}") from None
        replay = model.learner.replay
        if len(replay):  # a resumed replay_dir (after the file's counters were restored)
            model._adopt_replay(replay, repr(replay.directory))
        return model

    def save_replay_buffer(self, path: str | os.PathLike[str]) -> None:
        """Save the replay buffer (``.pkl`` is appended when the path has no suffix).

        The file is ``SequenceReplay``'s own ``.npz`` archive (no pickle), written atomically;
        it holds the streams, their flags and the sampling RNG state. A replay kept on disk
        (``replay_dir``) is not copied: it is flushed in place (with a ``UserWarning`` naming
        its folder), and ``R2I.load(..., replay_dir=...)`` resumes it.

        :param path: where to write.
        """
        replay = self.learner.replay
        if replay.directory is not None:
            replay.flush()
            warnings.warn(
                f"This model's replay lives on disk in {replay.directory!r}; save_replay_buffer "
                "flushes it there instead of copying it (the same message each time, so it "
                f"shows once). Resume it with R2I.load(..., replay_dir={replay.directory!r}).",
                UserWarning,
                stacklevel=2,
            )
            return
        replay.save(_with_suffix(path, ".pkl"))

    def load_replay_buffer(self, path: str | os.PathLike[str]) -> None:
        """Load a replay buffer written by :meth:`save_replay_buffer`.

        A buffer holding at least the prefill (``learning_starts``) counts as the prefill, so
        training starts at once. The env is reset before the next ``learn`` so that the
        buffer's streams continue with a fresh episode.

        :param path: the file (``.pkl`` may be left out).
        :raises ValueError: if the file is not a replay buffer, or was recorded with another
            number of envs or other spaces.
        """
        file = _with_suffix(path, ".pkl")
        if not os.path.exists(file) and os.path.exists(path):
            file = os.fspath(path)
        self._adopt_replay(SequenceReplay.load(file), repr(file))

    def _adopt_replay(self, replay: SequenceReplay, source: str) -> None:
        """Train on ``replay`` from now on (checked against the model); it counts as prefill."""
        learner = self.learner
        if replay.n_envs != self.n_envs:
            raise ValueError(
                f"The replay buffer {source} holds {replay.n_envs} env streams but the model runs "
                f"{self.n_envs} envs; load it into a model with n_envs={replay.n_envs}."
            )
        if replay.keys:
            want = {k: (v.shape[2:], v.dtype) for k, v in self._agent.dummy_batch(1, 1).items()}
            if replay.layout() != want:
                raise ValueError(
                    f"The replay buffer {source} was recorded with other spaces: its records "
                    f"are {replay.layout()}, this model's are {want}."
                )
        if learner.replay is not replay:
            learner.replay.close()
        learner.replay = replay
        learner.replay_records_loaded = len(replay)
        self._last_obs = None
        learner.obs = None
