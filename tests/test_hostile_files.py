"""Hostile model files (issue 33, item 1): the file's tensors are checked against the shapes its
own config implies, with ``jax.eval_shape``, before any model is built, so a config edited to
claim huge sizes is refused without allocating them."""

from __future__ import annotations

import json
import pathlib
import zipfile
from collections.abc import Callable
from typing import Any

import pytest

from r2i_agent import R2I, build, model_file

SMALL = dict(units=16, deter=16, state_size=8, n_layers=1, stoch=4, classes=4,
             encoder_units=16, decoder_units=16, head_units=16, actor_units=16)  # fmt: skip


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    path = tmp_path_factory.mktemp("hostile") / "model.zip"
    R2I("MemoryLength-10", preset="cpu", seed=0, **SMALL).save(path)
    return path


def _with_data(source: pathlib.Path, target: pathlib.Path, edit: Callable[[dict], None]) -> Any:
    """A copy of ``source`` whose ``data`` member ``edit`` changed in place."""
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(target, "w") as zout:
        for item in zin.infolist():
            body = zin.read(item.filename)
            if item.filename == "data":
                data = json.loads(body)
                edit(data)
                body = json.dumps(data).encode()
            zout.writestr(item, body)
    return target


def _edited(source: pathlib.Path, target: pathlib.Path, edit: Callable[[dict], None]) -> Any:
    """A copy of ``source`` whose ``data`` member's config ``edit`` changed in place."""
    return _with_data(source, target, lambda data: edit(data["_config_data"]))


def _never_built(*args: Any, **kwargs: Any) -> Any:
    raise AssertionError("a model was built from a config its tensors do not hold")


def test_a_config_claiming_huge_sizes_is_refused_before_anything_is_built(
    saved: pathlib.Path, tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def huge(config: dict) -> None:
        config["world_model"]["units"] = config["world_model"]["deter"] = 2**20

    hostile = _edited(saved, tmp_path / "huge.zip", huge)
    monkeypatch.setattr(build, "build_core", _never_built)
    with pytest.raises(ValueError, match=r"its config implies world_model tensor '.*' of shape "
                       r"\(\d{7}, 16\), and the file holds \(48, 16\)"):  # fmt: skip
        R2I.load(hostile)


def test_a_config_that_drops_tensors_is_refused_naming_the_group(
    saved: pathlib.Path, tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def fewer_layers(config: dict) -> None:  # one SSM layer less: its tensors are unexpected
        config["world_model"]["ssm"]["n_layers"] = 0

    def more_layers(config: dict) -> None:  # a layer more: the file misses its tensors
        config["world_model"]["ssm"]["n_layers"] = 2

    monkeypatch.setattr(build, "build_core", _never_built)
    with pytest.raises(ValueError, match=r"group 'world_model' does not hold the tensors .*"
                       r"missing \[.*layer_1.*\]"):  # fmt: skip
        R2I.load(_edited(saved, tmp_path / "more.zip", more_layers))
    with pytest.raises(ValueError):  # zero layers: refused by the config or by the shapes
        R2I.load(_edited(saved, tmp_path / "fewer.zip", fewer_layers))


def test_an_intact_file_passes_the_check_and_loads(saved: pathlib.Path) -> None:
    saved_parts = model_file.read(saved)
    config = R2I.load(saved).config
    model_file.check_shapes(saved_parts, config)  # nothing raised
    shapes = model_file.expected_shapes(
        config, saved_parts.data["observation_space"], saved_parts.data["action_space"]
    )
    assert set(shapes) == set(model_file.PARAM_GROUPS)
    for group, want in shapes.items():
        assert {n: tuple(t.shape) for n, t in saved_parts.params[group].items()} == want


BOMB = r"""
import resource, sys, zipfile
from r2i_agent import R2I

source, target = sys.argv[1], sys.argv[2]
deflated = zipfile.ZIP_DEFLATED
with zipfile.ZipFile(source) as zin, zipfile.ZipFile(target, "w", deflated) as zout:
    for item in zin.infolist():
        if item.filename == "world_model.pth":  # 1 GB of zeros, deflated to about 1 MB
            with zout.open(item.filename, "w", force_zip64=True) as f:
                zeros = bytes(1 << 24)
                for _ in range(64):
                    f.write(zeros)
        else:
            zout.writestr(item, zin.read(item.filename))
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
try:
    R2I.load(target)
except ValueError as error:
    print("REFUSED", error)
print("GREW_MB", (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024)
"""


def test_a_zip_bomb_is_refused_before_it_is_decompressed(
    saved: pathlib.Path, tmp_path: pathlib.Path
) -> None:
    """A member declaring 1 GB from about 1 MB compressed is refused by its declared sizes,
    in a child process whose peak RSS grows by far less than the member would take."""
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-c", BOMB, str(saved), str(tmp_path / "bomb.zip")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    out = done.stdout
    assert "REFUSED" in out and "'world_model.pth' declares 1,073,741,824 bytes" in out, out
    grew = float(out.split("GREW_MB")[1])
    assert grew < 500, out


def test_a_replay_whose_array_header_claims_huge_shapes_is_refused(tmp_path: pathlib.Path) -> None:
    """An ``.npz`` member whose ``.npy`` header declares terabytes is refused by its header
    alone, naming the member and the shape; an intact replay file still loads."""
    import io

    import numpy as np

    from r2i_agent.replay import SequenceReplay

    replay = SequenceReplay(64, 1, seed=0)
    for t in range(8):
        replay.add_env(0, {"obs": np.full(3, t, np.float32), "reward": np.float32(t),
                           "is_first": t == 0, "is_last": False, "is_terminal": False,
                           "action": np.int64(0)})  # fmt: skip
    good = tmp_path / "good.npz"
    replay.save(good)
    assert len(SequenceReplay.load(good)) == len(replay)
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": "<f4", "fortran_order": False, "shape": (10**9, 10**4)}
    )
    hostile = tmp_path / "hostile.npz"
    with zipfile.ZipFile(good) as zin, zipfile.ZipFile(hostile, "w") as zout:
        for item in zin.infolist():
            body = zin.read(item.filename)
            if item.filename == "data_0000.npy":
                body = header.getvalue() + bytes(64)
            zout.writestr(item, body)
    with pytest.raises(ValueError, match=r"'data_0000\.npy' declares an array \(1000000000, "
                       r"10000\) of float32 \(40,000,000,000,000 bytes\)"):  # fmt: skip
        SequenceReplay.load(hostile)


def test_every_attribute_a_save_writes_has_a_declared_type(saved: pathlib.Path) -> None:
    """``file_format.ATTRIBUTE_TYPES`` covers what ``R2I.save`` writes, so a new attribute
    cannot go unchecked (or be dropped at load) unnoticed."""
    from r2i_agent import file_format

    with zipfile.ZipFile(saved) as archive:
        data = json.loads(archive.read("data"))
    data.pop(file_format.JSON_ENTRY)
    assert set(data) <= set(file_format.ATTRIBUTE_TYPES), set(data) - set(
        file_format.ATTRIBUTE_TYPES
    )
    assert file_format.check_attributes(data) == []


def test_attributes_of_the_wrong_type_are_refused_and_unknown_ones_dropped(
    saved: pathlib.Path, tmp_path: pathlib.Path
) -> None:
    def edit_data(target: pathlib.Path, change: Callable[[dict], None]) -> pathlib.Path:
        return _with_data(saved, target, change)

    bad = edit_data(tmp_path / "verbose.zip", lambda d: d.update(verbose="loud"))
    with pytest.raises(ValueError, match=r"verbose.zip: its 'verbose' is 'loud', not int"):
        R2I.load(bad)
    negative = edit_data(tmp_path / "steps.zip", lambda d: d.update(num_timesteps=-5))
    with pytest.raises(ValueError, match=r"its 'num_timesteps' is -5, below 0"):
        R2I.load(negative)
    config = edit_data(tmp_path / "config.zip", lambda d: d["_config_data"].update(batch_size="x"))
    with pytest.raises(ValueError, match=r"config.zip: its config is invalid: batch_size"):
        R2I.load(config)
    shadow = edit_data(tmp_path / "shadow.zip", lambda d: d.update(predict=1, learner="x"))
    with pytest.warns(UserWarning, match=r"R2I.save never writes: \['learner', 'predict'\]"):
        model = R2I.load(shadow)
    assert callable(model.predict) and not isinstance(model.learner, str)
    claim = {"dtype": "int64", "shape": [10**6, 10**6], "base64": "AAAAAAAAAAA="}
    huge = edit_data(tmp_path / "obs.zip", lambda d: d["_r2i_json"].update(_last_obs=claim))
    with pytest.raises(ValueError, match=r"_last_obs entry is malformed \(it declares an array "
                       r"\(1000000, 1000000\) of int64"):  # fmt: skip
        R2I.load(huge)


def test_a_file_without_n_envs_is_refused_naming_it(
    saved: pathlib.Path, tmp_path: pathlib.Path
) -> None:
    """Found by the 300-example fuzz run: a file without ``n_envs`` failed with an
    AttributeError; every file R2I writes holds it (``file_format.REQUIRED_ATTRIBUTES``)."""
    target = _with_data(saved, tmp_path / "no_n_envs.zip", lambda data: data.pop("n_envs"))
    with pytest.raises(ValueError, match=r"no_n_envs.zip: its data lacks \['n_envs'\]"):
        R2I.load(target)


def test_a_config_claiming_two_billion_layers_is_refused_at_once(
    saved: pathlib.Path, tmp_path: pathlib.Path
) -> None:
    """Found by the 300-example fuzz run: n_layers = 2**31 made even ``jax.eval_shape`` trace
    layer after layer (a hang, RSS growing); depths are bounded by the file's tensor count."""

    def deep(config: dict) -> None:
        config["world_model"]["ssm"]["n_layers"] = 2**31

    with pytest.raises(ValueError, match=r"n_layers=2147483648 asks for more layers than its"):
        R2I.load(_edited(saved, tmp_path / "deep.zip", deep))
