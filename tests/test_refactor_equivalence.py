"""Issue 31's refactor against the old path: ``R2I`` built from parts (``build``,
``environment``, ``policies``, ``model_file``, ``learn_hooks``) and one training loop in
``Learner.learn`` trains exactly as the mixin-sliced face of the commit before it did.

That commit is installed apart (the benchmark harness's baseline installer); a worker of each
side trains the same tiny model with the same seed, synchronously and overlapped, saves it,
loads it back and trains on; every leaf of the train state and the replay must be equal bit for
bit, and so must the counters a resume restores.
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from benchmarks import harness

ROOT = pathlib.Path(__file__).resolve().parents[1]

# The last commit with ConstructionMixin, PersistenceMixin and LoopMixin (issue 31, item 1).
OLD = "07fa9c2"

WORKER = r"""
import json, os, sys
import jax, numpy as np
from r2i_agent import R2I

out = sys.argv[1]
small = dict(units=32, deter=32, state_size=16, n_layers=1, stoch=4, classes=4,
             encoder_units=32, decoder_units=32, head_units=32, actor_units=32)
report = {"module": __import__("r2i_agent").__file__}
for overlap in (False, True):
    model = R2I("MemoryLength-10", preset="cpu", n_envs=2, overlap=overlap, seed=3,
                batch_size=2, batch_length=16, learning_starts=64, train_ratio=32, **small)
    model.learn(192)
    path = os.path.join(out, f"model_{overlap}.zip")
    model.save(path)
    model.save_replay_buffer(os.path.join(out, f"replay_{overlap}.pkl"))
    loaded = R2I.load(path, env=model.env)
    loaded.load_replay_buffer(os.path.join(out, f"replay_{overlap}.pkl"))
    loaded.learn(64, reset_num_timesteps=False)
    leaves = jax.tree.leaves(jax.tree.map(np.asarray, loaded.train_state))
    np.savez(os.path.join(out, f"state_{overlap}.npz"), *leaves)
    batch = loaded.learner.replay.sample(2, 16, rng=np.random.default_rng(0))
    np.savez(os.path.join(out, f"batch_{overlap}.npz"), **batch)
    learner = loaded.learner
    report[str(overlap)] = dict(
        num_timesteps=loaded.num_timesteps, n_updates=loaded._n_updates,
        env_steps=learner.env_steps, train_steps=learner.train_steps,
        train_credit=learner.train_credit, episodes=loaded._episode_num,
    )
json.dump(report, open(os.path.join(out, "report.json"), "w"))
"""


@pytest.fixture(scope="module")
def old_site() -> Iterator[dict[str, Any]]:
    with harness.installed_revision(OLD) as inst:
        yield inst


def _run(site: str | None, out: pathlib.Path) -> dict[str, Any]:
    # The old commit's copy (``site``) or, without one, this tree's r2i_agent, as a worker of a
    # study against another commit imports it.
    env = harness.worker_env(site)
    env["JAX_PLATFORMS"] = "cpu"
    out.mkdir()
    done = subprocess.run(
        [sys.executable, "-c", WORKER, str(out)], cwd=out, env=env, capture_output=True,
        text=True, timeout=900,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads((out / "report.json").read_text())


def test_the_face_from_parts_trains_as_the_mixin_face_did(
    old_site: dict[str, Any], tmp_path: pathlib.Path
) -> None:
    old = _run(old_site["site"], tmp_path / "old")
    new = _run(None, tmp_path / "new")
    assert pathlib.Path(old["module"]).is_relative_to(old_site["site"])
    assert pathlib.Path(new["module"]).resolve() == (ROOT / "r2i_agent" / "__init__.py").resolve()
    sides = ("old", "new")
    for overlap in ("False", "True"):
        assert new[overlap] == old[overlap], overlap
        assert new[overlap]["train_steps"] > 0
        for kind in ("state", "batch"):
            old_file, new_file = (tmp_path / side / f"{kind}_{overlap}.npz" for side in sides)
            with np.load(old_file) as a, np.load(new_file) as b:
                assert sorted(a.files) == sorted(b.files)
                for name in a.files:
                    np.testing.assert_array_equal(a[name], b[name], err_msg=f"{kind} {name}")
