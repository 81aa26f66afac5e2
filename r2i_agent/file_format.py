"""Encodings of a model file's contents: plain JSON for what SB3 would pickle into ``data``
(format 2), and flat name -> tensor dicts for the JAX pytrees of the ``<group>.pth`` members.

SB3's ``save`` pickles every attribute that ``json.dumps`` cannot write: the spaces, the policy
class, the last observation and the episode-info deques. Since format 2 R2I writes those as
the plain JSON below, in one ``data`` entry (:data:`JSON_ENTRY`), so a file that R2I wrote
holds no pickle at all; loading it needs no unpickling (issue 20, item 1). Files of format 1
(pickled entries) are read by the restricted unpickler of :mod:`r2i_agent.safe_pickle`.

Space schema (``{"type": ...}`` plus the fields below; bounds as lists, with ``"inf"`` and
``"-inf"`` for unbounded entries, since JSON has no infinity):

* ``Box``: ``low``, ``high``, ``shape``, ``dtype``;
* ``Discrete``: ``n``, ``start``;
* ``MultiDiscrete``: ``nvec``, ``start``, ``dtype``;
* ``MultiBinary``: ``n`` (an int or a list);
* ``Dict``: ``spaces``, an object of sub-spaces (in order).

Arrays: ``{"dtype": "float32", "shape": [...], "base64": "<C-order bytes>"}`` (numeric dtypes
only); a dict of arrays for dict observations.

Pytrees: :func:`tree_state_dict` names each leaf by its path, as a torch ``state_dict`` does
(:func:`tree_names`), and :func:`to_tensor` stores it bit-exactly; :func:`tree_from_state_dict`
rebuilds the pytree, checking names, shapes and dtypes. :mod:`r2i_agent.model_file`
documents the members and groups.
"""

from __future__ import annotations

import base64
import collections
import math
from collections.abc import Iterable, Mapping
from typing import Any

import jax
import numpy as np
import torch as th
from gymnasium import spaces

__all__ = [
    "ATTRIBUTE_TYPES",
    "JSON_ENTRY",
    "JSON_KEYS",
    "array_from_json",
    "array_to_json",
    "check_attributes",
    "decode_entries",
    "encode_entries",
    "from_tensor",
    "space_from_json",
    "space_to_json",
    "to_tensor",
    "tree_from_state_dict",
    "tree_state_dict",
]

JSON_ENTRY = "_r2i_json"
"""The ``data`` entry that holds the JSON-encoded attributes."""
JSON_KEYS = (
    "observation_space",
    "action_space",
    "policy_class",
    "_last_obs",
    "_last_episode_starts",
    "_last_original_obs",
    "ep_info_buffer",
    "ep_success_buffer",
)
"""Attributes written in :data:`JSON_ENTRY` instead of SB3's pickles."""


def _bounds(values: np.ndarray) -> list:
    flat = np.asarray(values, np.float64).reshape(-1)
    return [x if np.isfinite(x) else ("inf" if x > 0 else "-inf") for x in flat.tolist()]


def _unbounds(values: list, shape: tuple[int, ...]) -> np.ndarray:
    return np.array([float(x) for x in values], np.float64).reshape(shape)


def space_to_json(space: spaces.Space) -> dict[str, Any]:
    """The JSON schema of ``space`` (Box, Discrete, MultiDiscrete, MultiBinary, Dict)."""
    if isinstance(space, spaces.Box):
        return {"type": "Box", "low": _bounds(space.low), "high": _bounds(space.high),
                "shape": list(space.shape), "dtype": str(space.dtype)}  # fmt: skip
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, spaces.MultiDiscrete):
        return {"type": "MultiDiscrete", "nvec": np.asarray(space.nvec).tolist(),
                "start": np.asarray(space.start).tolist(), "dtype": str(space.dtype)}  # fmt: skip
    if isinstance(space, spaces.MultiBinary):
        n = space.n
        return {"type": "MultiBinary", "n": int(n) if np.ndim(n) == 0 else list(n)}
    if isinstance(space, spaces.Dict):
        return {"type": "Dict", "spaces": {k: space_to_json(s) for k, s in space.spaces.items()}}
    raise TypeError(f"Cannot write {space!r} to a model file: no JSON schema for it.")


def space_from_json(data: Any) -> spaces.Space:
    """The space :func:`space_to_json` wrote; ``ValueError`` for anything else."""
    try:
        kind = data["type"]
        if kind == "Box":
            shape = tuple(int(x) for x in data["shape"])
            dtype = np.dtype(data["dtype"])
            low, high = _unbounds(data["low"], shape), _unbounds(data["high"], shape)
            return spaces.Box(low.astype(dtype), high.astype(dtype), shape, dtype)
        if kind == "Discrete":
            return spaces.Discrete(int(data["n"]), start=int(data["start"]))
        if kind == "MultiDiscrete":
            dtype = np.dtype(data["dtype"])
            return spaces.MultiDiscrete(
                np.array(data["nvec"], dtype), dtype=dtype, start=np.array(data["start"], dtype)
            )
        if kind == "MultiBinary":
            n = data["n"]
            return spaces.MultiBinary(int(n) if isinstance(n, int) else [int(x) for x in n])
        if kind == "Dict":
            return spaces.Dict({k: space_from_json(s) for k, s in data["spaces"].items()})
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(f"not a valid space schema ({type(error).__name__}: {error})") from None
    raise ValueError(f"unknown space type {kind!r}")


def array_to_json(array: Any) -> Any:
    """A numeric array (or a dict of them, or None) as JSON; see the module docstring."""
    if array is None:
        return None
    if isinstance(array, Mapping):
        return {k: array_to_json(v) for k, v in array.items()}
    array = np.ascontiguousarray(array)
    if array.dtype.kind not in "biuf":
        raise TypeError(f"Cannot write a {array.dtype} array to a model file.")
    return {"dtype": str(array.dtype), "shape": list(array.shape),
            "base64": base64.b64encode(array.tobytes()).decode("ascii")}  # fmt: skip


def array_from_json(data: Any) -> Any:
    """The array (or dict of arrays, or None) :func:`array_to_json` wrote."""
    if data is None:
        return None
    if "base64" not in data:
        return {k: array_from_json(v) for k, v in data.items()}
    dtype = np.dtype(data["dtype"])
    if dtype.kind not in "biuf":
        raise ValueError(f"array of dtype {dtype} in a model file")
    shape = [int(x) for x in data["shape"]]
    if any(n < 0 for n in shape):
        raise ValueError(f"array shape {shape} has a negative size")
    text = data["base64"]
    if not isinstance(text, str):
        raise ValueError("its base64 is not a string")
    # The declared size, checked against the text before anything is decoded.
    size = math.prod(shape) * dtype.itemsize
    if len(text) != 4 * -(-size // 3):
        raise ValueError(
            f"it declares an array {tuple(shape)} of {dtype} ({size:,} bytes) but its base64 "
            f"holds {len(text) * 3 // 4:,} bytes"
        )
    raw = base64.b64decode(text, validate=True)
    return np.frombuffer(raw, dtype).reshape(shape).copy()


def _plain(value: Any) -> Any:
    """An episode-info entry with numpy scalars as Python ones."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    return value.item() if isinstance(value, np.generic) else value


def encode_entries(attributes: Mapping[str, Any], policy_alias: str) -> dict[str, Any]:
    """The :data:`JSON_KEYS` of a model's ``attributes`` (``__dict__``) as one JSON object."""
    return {
        "observation_space": space_to_json(attributes["observation_space"]),
        "action_space": space_to_json(attributes["action_space"]),
        "policy_class": policy_alias,
        "_last_obs": array_to_json(attributes.get("_last_obs")),
        "_last_episode_starts": array_to_json(attributes.get("_last_episode_starts")),
        "_last_original_obs": array_to_json(attributes.get("_last_original_obs")),
        "ep_info_buffer": [_plain(x) for x in attributes.get("ep_info_buffer") or ()],
        "ep_success_buffer": [_plain(x) for x in attributes.get("ep_success_buffer") or ()],
    }


# Every attribute ``R2I.save`` writes in ``data`` besides :data:`JSON_ENTRY`, with the types
# it may have (tests/test_hostile_files.py checks this against what a save writes).
ATTRIBUTE_TYPES: dict[str, tuple[type, ...]] = {
    "verbose": (int,),
    "policy_kwargs": (dict,),
    "num_timesteps": (int,),
    "_total_timesteps": (int,),
    "_num_timesteps_at_start": (int,),
    "seed": (int, type(None)),
    "action_noise": (type(None),),
    "start_time": (int, float),
    "learning_rate": (int, float),
    "tensorboard_log": (str, type(None)),
    "_episode_num": (int,),
    "use_sde": (bool,),
    "sde_sample_freq": (int,),
    "_current_progress_remaining": (int, float),
    "_stats_window_size": (int,),
    "_n_updates": (int,),
    "n_envs": (int,),
    "_r2i_format": (int,),
    "_config_data": (dict,),
    "overlap": (bool, type(None)),
}
# What every file R2I wrote holds (format 1 too) and a model cannot be built without.
REQUIRED_ATTRIBUTES = ("n_envs", "_config_data")
# Counters that cannot be negative, and sizes that must be at least 1.
_AT_LEAST = {"num_timesteps": 0, "_total_timesteps": 0, "_num_timesteps_at_start": 0,
             "_episode_num": 0, "_n_updates": 0, "n_envs": 1, "_stats_window_size": 1}  # fmt: skip


def check_attributes(data: Mapping[str, Any], trusted: Iterable[str] = ()) -> list[str]:
    """Check the attributes a file's ``data`` sets on the model (SB3 sets them all): each that
    :data:`ATTRIBUTE_TYPES` names must have its type and range. Return the names it does not
    know (beyond :data:`JSON_KEYS` and ``trusted``, the caller's ``custom_objects``): the
    caller drops them, so a file cannot shadow a method or set what R2I never saved.

    :raises ValueError: naming the attribute, its value and the type it must have.
    """
    absent = [key for key in REQUIRED_ATTRIBUTES if key not in data]
    if absent:
        raise ValueError(f"its data lacks {absent}")
    unknown = []
    for key, value in data.items():
        if key in trusted or key in JSON_KEYS:
            continue
        kinds = ATTRIBUTE_TYPES.get(key)
        if kinds is None:
            unknown.append(key)
            continue
        if not isinstance(value, kinds) or (bool not in kinds and isinstance(value, bool)):
            names = " or ".join("None" if k is type(None) else k.__name__ for k in kinds)
            raise ValueError(f"its {key!r} is {value!r:.80}, not {names}")
        if key in _AT_LEAST and value < _AT_LEAST[key]:
            raise ValueError(f"its {key!r} is {value!r}, below {_AT_LEAST[key]}")
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"its {key!r} is {value!r}, not a finite number")
    return sorted(unknown)


def decode_entries(data: dict[str, Any]) -> dict[str, Any]:
    """``data`` with its :data:`JSON_ENTRY` (if any) decoded back into the attributes.

    :raises ValueError: if the entry is malformed (the message says which attribute).
    """
    encoded = data.pop(JSON_ENTRY, None)
    if encoded is None:
        return data
    if not isinstance(encoded, dict):
        raise ValueError(f"its {JSON_ENTRY!r} entry is not a JSON object")
    window = int(data.get("_stats_window_size", 100))
    decoders = {
        "observation_space": space_from_json,
        "action_space": space_from_json,
        "policy_class": str,
        "_last_obs": array_from_json,
        "_last_episode_starts": array_from_json,
        "_last_original_obs": array_from_json,
        "ep_info_buffer": lambda v: collections.deque(v, maxlen=window),
        "ep_success_buffer": lambda v: collections.deque(v, maxlen=window),
    }
    for key, decode in decoders.items():
        if key in encoded:
            try:
                data[key] = decode(encoded[key])
            except (KeyError, TypeError, ValueError) as error:
                raise ValueError(f"its {key} entry is malformed ({error})") from None
    return data


# --------------------------------------------------------------------------- pytrees <-> tensors


def tree_names(tree: Any) -> list[tuple[str, Any]]:
    """``(name, leaf)`` per leaf, named like a torch state_dict (``params.Dense_0.kernel``)."""
    named = [
        (jax.tree_util.keystr(path, simple=True, separator="."), leaf)
        for path, leaf in jax.tree_util.tree_leaves_with_path(tree)
    ]
    if len({name for name, _ in named}) != len(named):
        raise RuntimeError("Two pytree leaves map to the same state_dict name.")
    return named


def to_tensor(value: Any) -> th.Tensor:
    """A private copy of an array as a torch tensor, bit-exact.

    Dtypes torch cannot hold (bfloat16 from ml_dtypes, unsigned ints wider than 8 bits) are
    stored as the signed integer of the same width; :func:`from_tensor` views them back.
    """
    array = np.array(value, copy=True)
    if array.dtype.kind == "u" and array.dtype.itemsize > 1:
        array = array.view(f"int{8 * array.dtype.itemsize}")
    try:
        return th.from_numpy(array)
    except TypeError:
        return th.from_numpy(array.view(f"int{8 * array.dtype.itemsize}"))


def from_tensor(value: Any, like: Any, name: str) -> np.ndarray:
    """``value`` (a tensor or array) as a numpy array with the shape and dtype of ``like``.

    :raises ValueError: on a shape mismatch, or a dtype that cannot be converted exactly.
    """
    array = value.detach().cpu().numpy() if isinstance(value, th.Tensor) else np.asarray(value)
    want_dtype = np.dtype(like.dtype)
    want_shape = tuple(like.shape)
    if tuple(array.shape) != want_shape:
        raise ValueError(f"{name!r} has shape {tuple(array.shape)}, the model needs {want_shape}")
    if array.dtype != want_dtype:
        if (
            array.dtype.kind == "i"
            and want_dtype.kind in "uV"  # stored bit-exactly by ``to_tensor``
            and array.dtype.itemsize == want_dtype.itemsize
        ):
            array = array.view(want_dtype)
        elif array.dtype.kind == want_dtype.kind and array.dtype.kind in "fc":
            array = array.astype(want_dtype)
        else:
            raise ValueError(f"{name!r} has dtype {array.dtype}, the model needs {want_dtype}")
    return np.array(array, copy=True)


def tree_state_dict(tree: Any) -> dict[str, th.Tensor]:
    """A flat name -> tensor dict of a pytree (see :func:`tree_names` for the names)."""
    return {name: to_tensor(leaf) for name, leaf in tree_names(tree)}


def tree_from_state_dict(
    template: Any, state_dict: Mapping[str, Any], strict: bool = True, group: str = ""
) -> Any:
    """Rebuild ``template``'s pytree from a flat dict made by :func:`tree_state_dict`.

    :param template: a pytree with the wanted structure, shapes and dtypes (its values are
        kept for names missing from ``state_dict`` when ``strict=False``).
    :param state_dict: name -> tensor or array.
    :param strict: require exactly the template's names, as ``torch.nn.Module`` does.
    :param group: a name for error messages.
    :raises ValueError: naming the missing, unexpected or mismatched entries.
    """
    named = tree_names(template)
    names = [name for name, _ in named]
    prefix = f"{group}: " if group else ""
    if strict:
        missing = sorted(set(names) - set(state_dict))
        unexpected = sorted(set(state_dict) - set(names))
        if missing or unexpected:
            raise ValueError(
                f"{prefix}parameter names do not match the model: missing {missing[:5]}"
                f"{' ...' if len(missing) > 5 else ''} ({len(missing)}), unexpected "
                f"{unexpected[:5]}{' ...' if len(unexpected) > 5 else ''} ({len(unexpected)})."
                " Was it saved by a model with another config or other spaces?"
            )
    leaves = []
    for name, like in named:
        if name in state_dict:
            try:
                leaves.append(from_tensor(state_dict[name], like, name))
            except ValueError as error:
                raise ValueError(f"{prefix}{error}") from None
        else:
            leaves.append(like)
    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(template), leaves)
