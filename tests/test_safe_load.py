"""Loading a model file never runs code from it (issue 20, item 1).

A crafted file adds a pickle whose ``__reduce__`` calls ``os.system`` to the ``data`` member,
as a new entry or in place of a space. No public loading path may run it; ``allow_pickle=True``
is the explicit opt-in that does.
"""

from __future__ import annotations

import base64
import collections
import json
import os
import pathlib
import pickle
import warnings
import zipfile
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from r2i_agent import R2I, cli
from r2i_agent.safe_pickle import UnsafePickleError, read_data, restricted_loads

TINY: dict[str, Any] = dict(
    preset="cpu", batch_size=2, batch_length=8, learning_starts=32, train_ratio=16
)
EASY_ID = "r2i/RepeatPrevious-Easy-v0"


class Payload:
    """Pickles to ``os.system("touch <marker>")``."""

    def __init__(self, marker: pathlib.Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple:
        return (os.system, (f"touch {self.marker}",))


def serialized(obj: Any) -> dict[str, str]:
    return {
        ":type:": "<class 'object'>",
        ":serialized:": base64.b64encode(pickle.dumps(obj)).decode(),
    }


def rewrite_data(source: pathlib.Path, target: pathlib.Path, change: dict[str, Any]) -> None:
    """Copy the zip ``source`` to ``target`` with ``change`` merged into its ``data`` JSON."""
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(target, "w") as dst:
        for item in src.infolist():
            raw = src.read(item.filename)
            if item.filename == "data":
                raw = json.dumps({**json.loads(raw), **change}).encode()
            dst.writestr(item, raw)


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    model = R2I(EASY_ID, seed=0, **TINY)
    model.learn(64)  # so _last_obs, the episode buffers and the spaces' generators are stored
    path = tmp_path_factory.mktemp("safe") / "model.zip"
    model.save(path)
    return path


def test_files_saved_by_r2i_load_without_warnings(saved: pathlib.Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = R2I.load(saved)
    assert model.observation_space == gym.spaces.Discrete(4)
    assert model.num_timesteps == 64 and len(model.ep_info_buffer) > 0
    model.predict(np.array([1]))


def test_a_payload_entry_is_ignored_on_every_public_path(
    saved: pathlib.Path, tmp_path: pathlib.Path
) -> None:
    marker = tmp_path / "PWNED"
    evil = tmp_path / "evil.zip"
    rewrite_data(saved, evil, {"evil": serialized(Payload(marker))})
    for kwargs in ({}, {"env": gym.make(EASY_ID)}, {"custom_objects": {"learning_rate": 0.1}}):
        with pytest.warns(UserWarning, match=r"ignored data entries.*evil.*posix.system"):
            model = R2I.load(evil, **kwargs)
        assert not marker.exists()
        assert "evil" not in model.__dict__
        model.predict(np.array([0]))
    other = R2I(EASY_ID, seed=1, **TINY)
    other.set_parameters(str(evil))
    with pytest.warns(UserWarning, match="ignored data entries"):
        assert cli.main(["eval", str(evil), "RepeatPrevious-Easy", "--episodes", "1"]) == 0
    assert not marker.exists()
    # The explicit opt-in is SB3's unpickling: it runs the payload.
    R2I.load(evil, allow_pickle=True)
    assert marker.exists()


def test_a_payload_in_place_of_a_space_is_refused(
    saved: pathlib.Path, tmp_path: pathlib.Path
) -> None:
    marker = tmp_path / "PWNED"
    evil = tmp_path / "evil_space.zip"
    rewrite_data(saved, evil, {"observation_space": serialized(Payload(marker))})
    with pytest.raises(ValueError, match=r"observation_space was not read.*allow_pickle=True"):
        R2I.load(evil)
    assert not marker.exists()


def test_restricted_unpickler_reads_what_sb3_writes() -> None:
    from stable_baselines3.common.save_util import data_to_json

    from r2i_agent.algorithm import MlpPolicy

    seeded = gym.spaces.Discrete(4)
    seeded.seed(3)
    values = {
        "box": gym.spaces.Box(-1, 1, (3,), np.float32),
        "discrete": seeded,
        "multi_discrete": gym.spaces.MultiDiscrete([2, 4]),
        "multi_binary": gym.spaces.MultiBinary(3),
        "dict": gym.spaces.Dict(
            {"a": gym.spaces.Discrete(2), "b": gym.spaces.Box(0, 255, (4, 4, 3), np.uint8)}
        ),  # fmt: skip
        "tuple": gym.spaces.Tuple((gym.spaces.Discrete(2),)),
        "policy": MlpPolicy,
        "array": np.arange(6, dtype=np.float32).reshape(2, 3),
        "deque": collections.deque([{"r": 1.0, "l": 5}], maxlen=100),
        "plain": 3,
    }
    data, refused = read_data(data_to_json(values))
    assert refused == {}
    for key in ("box", "discrete", "multi_discrete", "multi_binary", "dict", "tuple"):
        assert data[key] == values[key]
    assert data["discrete"].sample() == seeded.sample()  # the generator state survived
    assert data["policy"] is MlpPolicy and data["plain"] == 3
    np.testing.assert_array_equal(data["array"], values["array"])
    assert data["deque"] == values["deque"] and data["deque"].maxlen == 100
    custom, _ = read_data(data_to_json(values), custom_objects={"box": "mine", "absent": 1})
    assert custom["box"] == "mine" and "absent" not in custom  # SB3's custom_objects rule


def test_restricted_loads_refuses_other_globals(tmp_path: pathlib.Path) -> None:
    marker = tmp_path / "PWNED"
    with pytest.raises(UnsafePickleError, match="posix.system"):
        restricted_loads(pickle.dumps(Payload(marker)))
    with pytest.raises(UnsafePickleError, match="builtins.eval"):
        restricted_loads(_reduce_eval())
    with pytest.raises(UnsafePickleError, match="not a readable pickle"):
        restricted_loads(b"not a pickle")
    assert not marker.exists()


def _reduce_eval() -> bytes:
    class CallsEval:
        def __reduce__(self) -> tuple:
            return (eval, ("1 + 1",))

    return pickle.dumps(CallsEval())
