"""What a study writes: its JSON, its figure, its command line and its printed report."""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import re
import sys
from collections.abc import Sequence
from typing import Any

from .machine import ROOT

# One folder per study (``results/<study>/``, the study's module name), each with a README.md
# saying what was asked, the command, the commit and the verdict; superseded runs go in its
# history/.
RESULTS = ROOT / "benchmarks" / "results"


def write_json(path: pathlib.Path, result: dict[str, Any]) -> None:
    """Write ``result`` as indented JSON (atomically: a temporary file, then a rename)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(result, indent=1, default=str) + "\n")
    tmp.replace(path)


def study_dir(study: str) -> pathlib.Path:
    """``benchmarks/results/<study>``: where ``python -m benchmarks.<study>`` writes by
    default."""
    return RESULTS / study


def variant_key(overrides: dict[str, Any], key: str | None, base: str) -> str:
    """The short file name of a run with config ``overrides``: ``key`` when one is given, else
    ``base`` for no overrides and ``base-<6 hex digits of the overrides>`` otherwise.

    The overrides themselves are recorded inside the JSON, never spelt out in the file name.
    """
    if key is not None:
        if not key or not all(c.isalnum() or c in "-_." for c in key) or key.startswith("."):
            raise ValueError(f"--key takes letters, digits, '-', '_' and '.', not {key!r}")
        return key
    if not overrides:
        return base
    digest = hashlib.sha1(json.dumps(overrides, sort_keys=True).encode()).hexdigest()[:6]
    return f"{base}-{digest}"


def command_line(study: str, argv: Sequence[str] | None) -> str:
    """The command for the JSON: ``python -m benchmarks.<study> <args>`` (``argv``, or this
    process's arguments when it is None)."""
    args = list(sys.argv[1:] if argv is None else argv)
    return " ".join(["python", "-m", f"benchmarks.{study}", *args])


_SCRIPT = re.compile(r"python (?:\S+/)?benchmarks/(\w+)\.py")


def module_command(command: str) -> str:
    """A recorded command as it runs today: every ``python benchmarks/<study>.py`` (what the
    studies recorded while they were scripts) becomes ``python -m benchmarks.<study>``; the
    JSONs themselves keep what was run."""
    return _SCRIPT.sub(lambda m: f"python -m benchmarks.{m.group(1)}", command)


def mean_sd(values: Sequence[float]) -> str:
    """``"m ± s"`` (population sd) of ``values``, or ``"m"`` for a single one."""
    import numpy as np

    if len(values) == 1:
        return f"{values[0]:.2f}"
    return f"{np.mean(values):.2f} ± {np.std(values):.2f}"


def print_report(
    result: dict[str, Any], table: str, out: str | os.PathLike[str], name: str
) -> None:
    """Print a run's markdown ``table``, its wall time and the files it wrote."""
    print(table)
    print(f"\nwall {result['wall_s']:.0f} s; wrote {out}/{name}.json and {name}.png")


def pyplot() -> Any:
    """``matplotlib.pyplot`` with the non-interactive Agg backend selected."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: str | os.PathLike[str], dpi: int = 100) -> None:
    """Lay ``fig`` out tightly, save it to ``path`` at ``dpi`` and close it."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
