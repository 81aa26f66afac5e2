"""How long ``R2I("RepeatPrevious-Hard")`` takes to build (issue 16, items 2 and 5).

One command::

    python -m benchmarks.construction [--quick] [--out DIR] [--repeats K]

Each measurement is a fresh Python process that imports ``r2i_agent`` and builds the model,
timed inside it (``import`` and construction apart). ``cold``: an empty XLA compilation cache,
as on a first run; ``warm``: the same cache again, as on every later run (``R2I`` turns the
persistent cache on, ``r2i_agent/runtime.py``). Presets: the default (``small-memory``, the
paper's) and ``cpu``. Writes ``<out>/construction.json`` and ``.png`` and prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time
from typing import Any

from benchmarks import harness

ENV = "RepeatPrevious-Hard"
TARGET_S = 15.0  # issue 16: the default preset's construction, on this CPU
CHILD = """
import json, sys, time
t0 = time.perf_counter()
from r2i_agent import R2I
t1 = time.perf_counter()
kwargs = json.loads(sys.argv[1])
model = R2I({env!r}, **kwargs)
t2 = time.perf_counter()
print(json.dumps({{"import_s": t1 - t0, "construct_s": t2 - t1, "preset": model.preset}}))
"""


def measure(preset: str | None, cache: pathlib.Path) -> dict[str, Any]:
    """One fresh process: import, then ``R2I(ENV[, preset=...])`` with ``cache`` as XLA cache."""
    env = {**os.environ, "R2I_XLA_CACHE": str(cache), "JAX_PLATFORMS": "cpu"}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    kwargs = {} if preset is None else {"preset": preset}
    out = subprocess.run(
        [sys.executable, "-c", CHILD.format(env=ENV), json.dumps(kwargs)],
        capture_output=True, text=True, env=env, check=True,
    )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def run(out: str | os.PathLike[str], repeats: int, presets: list[str | None]) -> dict[str, Any]:
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rows = []
    for preset in presets:
        for rep in range(repeats):
            with tempfile.TemporaryDirectory(prefix="r2i-xla-") as cache:
                for state in ("cold", "warm"):
                    rec = measure(preset, pathlib.Path(cache))
                    rows.append({"requested_preset": preset, "repeat": rep, "cache": state, **rec})
                    print(f"{rec['preset']} {state}: construct {rec['construct_s']:.1f} s "
                          f"(import {rec['import_s']:.1f} s)", flush=True)  # fmt: skip
    result = {
        "benchmark": "construction",
        "command": harness.command_line("construction", None),
        "env": ENV,
        "target_s": TARGET_S,
        "machine": harness.machine_info(),
        "code": harness.code_version(),
        "records": rows,
        "load_average_end": harness.load_average(),
        "wall_s": time.perf_counter() - t0,
    }
    harness.write_json(out / "construction.json", result)
    plot(result, out / "construction.png")
    return result


def groups(result: dict[str, Any]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    by: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in result["records"]:
        by.setdefault((r["preset"], r["cache"]), []).append(r)
    return by


def markdown(result: dict[str, Any]) -> str:
    lines = ["| preset | XLA cache | construct s (each run) | import s | target |",
             "|---|---|---|---|---|"]  # fmt: skip
    for (preset, cache), rows in groups(result).items():
        times = ", ".join(f"{r['construct_s']:.1f}" for r in rows)
        imports = ", ".join(f"{r['import_s']:.1f}" for r in rows)
        target = f"< {result['target_s']:.0f} s" if preset == "small-memory" else "-"
        lines.append(f"| {preset} | {cache} | {times} | {imports} | {target} |")
    return "\n".join(lines)


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    plt = harness.pyplot()
    by = groups(result)
    fig, ax = plt.subplots(figsize=(6, 3))
    labels = [f"{p}\n{c} cache" for p, c in by]
    for i, rows in enumerate(by.values()):
        ax.scatter([i] * len(rows), [r["construct_s"] for r in rows], color="C0")
        ax.scatter([i] * len(rows), [r["import_s"] for r in rows], color="C1", marker="x")
    ax.axhline(result["target_s"], color="grey", ls=":", lw=1)
    ax.set_xticks(range(len(labels)), labels, fontsize=8)
    ax.set_ylabel("seconds (o construct, x import)")
    ax.set_title(f"R2I({result['env']!r}) construction; {result['machine']['cpu_model']}",
                 fontsize=8)  # fmt: skip
    harness.save_figure(fig, path)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(harness.study_dir("construction")))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="the cpu preset once")
    args = parser.parse_args(argv)
    presets: list[str | None] = ["cpu"] if args.quick else [None, "cpu"]
    result = run(args.out, 1 if args.quick else args.repeats, presets)
    print(markdown(result))
    return result


if __name__ == "__main__":
    main()
