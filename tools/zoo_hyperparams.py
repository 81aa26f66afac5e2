"""Writes ``r2i_agent/zoo/hyperparams/r2i.yml``, rl_zoo3's hyperparameter file for R2I.

    python tools/zoo_hyperparams.py           # rewrite the file
    python tools/zoo_hyperparams.py --check   # exit 1 when it is stale

rl_zoo3 looks an env's entry up by its exact id (else ``default``), so the file names every
bundled id. Each entry is its family's, with the budget ``learn()`` would use for it
(``r2i_agent.budget.default_budget``: a measured one where our results have one, else the
paper's for the suite), and the preset our results support:

* POPGym, BSuite and proprioceptive DMC: ``cpu``, the preset every learning result of this
  project was measured with (it sizes the S3M for the env's declared memory and fits the
  replay windows to its episodes);
* Memory Maze, Atari and pixel DMC: the paper's presets for them (``medium-memory``,
  ``small``): nothing on this project's CPU supports another.

``tests/test_zoo.py`` checks that the shipped file is what this script writes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
TARGET = ROOT / "r2i_agent" / "zoo" / "hyperparams" / "r2i.yml"
HEADER = """\
# R2I's hyperparameters for rl_zoo3, one entry per bundled env id and a default.
# Written by tools/zoo_hyperparams.py (do not edit by hand): the preset our results support
# and the budget learn() uses (r2i_agent/budget.py). Any R2I keyword is a valid entry key:
# a config field (train_ratio, model_lr, batch_length, ...), preset, n_envs, ...
#   python -m r2i_agent.zoo train --algo r2i --env r2i/RepeatPrevious-Easy-v0
"""


def preset_for(env_id: str) -> str:
    """The preset of :mod:`this module's docstring <tools.zoo_hyperparams>`'s rule."""
    if env_id.startswith("r2i/MemoryMaze-"):
        return "medium-memory"
    if env_id.startswith("r2i/atari-") or (
        env_id.startswith("r2i/dmc-") and env_id.endswith("-pixels-v0")
    ):
        return "small"
    return "cpu"


def entries() -> dict[str, dict[str, Any]]:
    """``{env_id: entry}`` for every bundled id, then ``default``."""
    from r2i_agent.budget import default_budget
    from r2i_agent.envs.registration import registered_ids

    # The ids the package registers (not the whole registry: atari_id registers other games
    # on demand, and a test or a user may have done so).
    ids = sorted(registered_ids())
    out: dict[str, dict[str, Any]] = {}
    for env_id in ids:
        preset = preset_for(env_id)
        steps, _ = default_budget(env_id, preset)
        out[env_id] = {"policy": "auto", "preset": preset, "n_timesteps": steps}
    # An env of the user's own (--gym-packages): R2I's own choice of preset, a 1M-step budget.
    out["default"] = {"policy": "auto", "n_timesteps": 1_000_000}
    return out


def render() -> str:
    """The YAML text (flat and ordered, so a diff reads line by line)."""
    lines = [HEADER.rstrip("\n")]
    for env_id, entry in entries().items():
        lines.append(f"{env_id}:")
        lines += [f"  {key}: {value}" for key, value in entry.items()]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 when the file is stale")
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        current = TARGET.read_text(encoding="utf-8") if TARGET.exists() else ""
        if current != text:
            print(f"stale: {TARGET.relative_to(ROOT)} (run python {__file__})", file=sys.stderr)
            return 1
        return 0
    TARGET.write_text(text, encoding="utf-8")
    print(f"wrote {TARGET.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
