"""Model files of format 2 hold no pickle (issue 20, item 1): r2i_agent.file_format."""

from __future__ import annotations

import json
import pathlib
import zipfile
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from r2i_agent import R2I, algorithm, file_format, model_file, safe_pickle
from r2i_agent.file_format import array_from_json, array_to_json, space_from_json, space_to_json

TINY: dict[str, Any] = dict(
    preset="cpu", batch_size=2, batch_length=8, learning_starts=32, train_ratio=16
)
S = gym.spaces

SPACES = [
    S.Box(-1.0, 1.0, (3,), np.float32),
    S.Box(np.array([-np.inf, 0.0]), np.array([np.inf, 2.5]), (2,), np.float64),
    S.Box(0, 255, (16, 16, 3), np.uint8),
    S.Discrete(4),
    S.Discrete(5, start=-2),
    S.MultiDiscrete([2, 3, 4]),
    S.MultiDiscrete(np.array([[2, 3], [4, 5]])),
    S.MultiBinary(6),
    S.MultiBinary([2, 3]),
    S.Dict({"pos": S.Box(-1, 1, (2,)), "inner": S.Dict({"d": S.Discrete(3)})}),
]


@pytest.mark.parametrize("space", SPACES, ids=lambda s: type(s).__name__)
def test_spaces_round_trip_through_plain_json(space: gym.Space) -> None:
    text = json.dumps(space_to_json(space), allow_nan=False)  # strict JSON: no Infinity
    back = space_from_json(json.loads(text))
    assert back == space and back.dtype == space.dtype
    if isinstance(space, S.Box):
        assert np.array_equal(back.low, space.low) and np.array_equal(back.high, space.high)


@pytest.mark.parametrize(
    "bad", [{}, {"type": "Tuple"}, {"type": "Box", "low": [0]}, {"type": "Discrete", "n": "x"}]
)
def test_malformed_space_schemas_are_value_errors(bad: dict) -> None:
    with pytest.raises(ValueError):
        space_from_json(bad)


def test_arrays_round_trip_and_object_arrays_are_refused() -> None:
    for array in (np.arange(6, dtype=np.int64).reshape(2, 3), np.ones((2, 4, 4, 3), np.uint8),
                  np.array([True, False]), np.float32([[1.5, -np.inf]])):  # fmt: skip
        back = array_from_json(json.loads(json.dumps(array_to_json(array))))
        assert back.dtype == array.dtype and np.array_equal(back, array)
    assert array_from_json(array_to_json({"a": np.zeros(2)}))["a"].shape == (2,)
    with pytest.raises(TypeError):
        array_to_json(np.array([object()]))
    with pytest.raises(ValueError):
        array_from_json({"dtype": "object", "shape": [1], "base64": ""})


def _entries(path: pathlib.Path) -> dict[str, Any]:
    with zipfile.ZipFile(path) as archive:
        return json.loads(archive.read("data"))


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[R2I, pathlib.Path]:
    model = R2I("r2i/RepeatPrevious-Easy-v0", seed=0, **TINY)
    model.learn(120)
    path = tmp_path_factory.mktemp("format") / "model.zip"
    model.save(path)
    return model, path


def test_a_saved_file_holds_no_pickle_and_loads_without_unpickling(
    trained: tuple[R2I, pathlib.Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    model, path = trained
    data = _entries(path)
    assert data["_r2i_format"] == model_file.SAVE_FORMAT == 2
    assert ":serialized:" not in json.dumps(data)
    assert data[file_format.JSON_ENTRY]["policy_class"] == "MlpPolicy"

    def never(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("a format-2 file was unpickled")

    monkeypatch.setattr(safe_pickle, "restricted_loads", never)
    loaded = R2I.load(path)
    assert loaded.observation_space == model.observation_space
    assert loaded.action_space == model.action_space
    assert loaded.policy_class is model.policy_class
    assert np.array_equal(loaded._last_obs, model._last_obs)
    assert list(loaded.ep_info_buffer) == list(model.ep_info_buffer)
    assert loaded.ep_info_buffer.maxlen == model.ep_info_buffer.maxlen
    obs = np.array([0, 1, 2, 3])
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0],
                          model.predict(obs, deterministic=True)[0])  # fmt: skip


class _FormatOneWriter(R2I):
    """Writes as r2i-agent's format 1 did: SB3's pickles for spaces, policy and buffers."""

    def _excluded_save_params(self) -> list[str]:
        keep = set(file_format.JSON_KEYS)
        return [k for k in super()._excluded_save_params() if k not in keep] + [
            file_format.JSON_ENTRY
        ]


def test_format_one_files_still_load(tmp_path: pathlib.Path) -> None:
    model = R2I("r2i/RepeatPrevious-Easy-v0", seed=0, **TINY)
    model.learn(60)
    model.__class__ = _FormatOneWriter
    model._r2i_format = 1
    path = tmp_path / "old.zip"
    model.save(path)
    data = _entries(path)
    assert data["_r2i_format"] == 1 and file_format.JSON_ENTRY not in data
    assert data["observation_space"][":serialized:"]
    loaded = R2I.load(path)  # through the restricted unpickler
    assert loaded.observation_space == model.observation_space
    assert loaded.policy_class is algorithm.MlpPolicy
    loaded.save(tmp_path / "new.zip")  # migrated: saved again, it is format 2
    assert ":serialized:" not in json.dumps(_entries(tmp_path / "new.zip"))


def test_a_malformed_json_entry_is_a_clear_error(
    trained: tuple[R2I, pathlib.Path], tmp_path: pathlib.Path
) -> None:
    _, path = trained
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            raw = src.read(item.filename)
            if item.filename == "data":
                data = json.loads(raw)
                data[file_format.JSON_ENTRY]["observation_space"] = {"type": "Sphere"}
                raw = json.dumps(data).encode()
            dst.writestr(item, raw)
    with pytest.raises(ValueError, match="observation_space entry is malformed"):
        R2I.load(bad)


def test_custom_objects_still_replace_stored_entries(trained: tuple[R2I, pathlib.Path]) -> None:
    _, path = trained
    loaded = R2I.load(path, custom_objects={"ep_info_buffer": None})
    assert loaded.ep_info_buffer is None
