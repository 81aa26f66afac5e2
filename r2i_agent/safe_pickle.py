"""Reading a model file's ``data`` member without running code from the file.

SB3 writes the attributes of a model as JSON and pickles (cloudpickle, base64) the values
JSON cannot hold: the spaces, the policy class, the last observation, the episode buffers.
Its ``load_from_zip_file`` unpickles every such ``{":serialized:": ...}`` entry, and a pickle
can call any importable function, so a crafted model file runs any command it likes on load.

:func:`read_data` parses the JSON and unpickles entries with :class:`RestrictedUnpickler`,
which resolves only the classes and constructors those values need (``ALLOWED``: gymnasium
spaces, numpy arrays, dtypes and random generators, ``collections.deque``, R2I's policy
aliases). Any other global refuses that entry: it is reported, never run. Files written by
other tools can be read with ``allow_pickle=True``, which is SB3's full unpickling and runs
whatever the file holds.
"""

from __future__ import annotations

import base64
import io
import json
import pickle
from collections.abc import Mapping
from typing import Any

__all__ = ["ALLOWED", "RestrictedUnpickler", "UnsafePickleError", "read_data", "restricted_loads"]

_SPACES = ("Box", "Discrete", "MultiDiscrete", "MultiBinary", "Dict", "Tuple", "Text")
ALLOWED: frozenset[tuple[str, str]] = frozenset(
    {(f"gymnasium.spaces.{name.lower()}", name) for name in _SPACES if name != "MultiDiscrete"}
    | {
        ("gymnasium.spaces.multi_discrete", "MultiDiscrete"),
        ("gymnasium.spaces.multi_binary", "MultiBinary"),
        ("collections", "deque"),
        ("collections", "OrderedDict"),
        ("builtins", "set"),
        ("builtins", "frozenset"),
        ("builtins", "complex"),
        ("builtins", "slice"),
        ("numpy", "dtype"),
        ("numpy", "ndarray"),
        ("numpy.random.bit_generator", "SeedSequence"),
        ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence"),
        ("numpy.random._pickle", "__bit_generator_ctor"),
        ("numpy.random._pickle", "__generator_ctor"),
        ("numpy.random._pickle", "__randomstate_ctor"),
        ("numpy.random._pcg64", "PCG64"),
        ("numpy.random._mt19937", "MT19937"),
        ("numpy.random._philox", "Philox"),
        ("numpy.random._sfc64", "SFC64"),
        ("r2i_agent.algorithm", "R2IPolicy"),
        ("r2i_agent.algorithm", "MlpPolicy"),
        ("r2i_agent.algorithm", "CnnPolicy"),
        ("r2i_agent.algorithm", "MultiInputPolicy"),
    }
    # numpy 2 pickles from numpy._core, numpy 1 from numpy.core: both name the same functions.
    | {
        (f"numpy.{core}.{module}", name)
        for core in ("core", "_core")
        for module, name in (
            ("multiarray", "_reconstruct"),
            ("multiarray", "scalar"),
            ("numeric", "_frombuffer"),
        )  # fmt: skip
    }
)
"""``(module, name)`` pairs a model file's pickles may name: data constructors only."""


class UnsafePickleError(ValueError):
    """A pickle that names a global outside :data:`ALLOWED` (it was not run)."""


class RestrictedUnpickler(pickle.Unpickler):
    """``pickle.Unpickler`` that resolves only :data:`ALLOWED` globals."""

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) not in ALLOWED:
            raise UnsafePickleError(f"it names {module}.{name}, which R2I never pickles")
        return super().find_class(module, name)


def restricted_loads(raw: bytes) -> Any:
    """Unpickle ``raw`` with :class:`RestrictedUnpickler`.

    :raises UnsafePickleError: for a global outside :data:`ALLOWED`, or bytes that are not a
        pickle.
    """
    try:
        return RestrictedUnpickler(io.BytesIO(raw)).load()
    except UnsafePickleError:
        raise
    except Exception as error:  # truncated or foreign bytes
        raise UnsafePickleError(f"it is not a readable pickle ({type(error).__name__})") from None


def read_data(
    text: str | bytes,
    custom_objects: Mapping[str, Any] | None = None,
    allow_pickle: bool = False,
) -> tuple[dict[str, Any], dict[str, str]]:
    """The attributes stored in a model's ``data`` member, and the entries refused.

    :param text: the member's JSON.
    :param custom_objects: values that replace stored entries without reading them (SB3).
    :param allow_pickle: unpickle every entry with SB3's ``json_to_data`` (runs any code the
        file holds; only for files you trust).
    :return: ``(data, refused)``; ``refused`` maps each entry left out to the reason.
    """
    if allow_pickle:
        from stable_baselines3.common.save_util import json_to_data

        text = text.decode() if isinstance(text, bytes) else text
        return json_to_data(text, custom_objects=dict(custom_objects or {})), {}
    raw = json.loads(text)
    if not isinstance(raw, dict):
        raise ValueError("the 'data' member is not a JSON object")
    custom = dict(custom_objects or {})
    data: dict[str, Any] = {}
    refused: dict[str, str] = {}
    for key, value in raw.items():
        if key in custom:
            data[key] = custom[key]
        elif isinstance(value, dict) and ":serialized:" in value:
            try:
                data[key] = restricted_loads(base64.b64decode(value[":serialized:"]))
            except UnsafePickleError as error:
                refused[key] = str(error)
            except (ValueError, TypeError):  # not base64
                refused[key] = "its pickle is not base64"
        else:
            data[key] = value
    return data, refused
