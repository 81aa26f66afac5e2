"""The model-file and replay-file loaders fuzzed at length (issue 33, item 3).

One command::

    python -m benchmarks.fuzz_files [--examples N] [--tiny] [--out DIR]

runs ``tests/test_fuzz_files.py`` (the default suite's fuzz test, with its hypothesis seeds
fixed) in a child process with ``R2I_FUZZ_EXAMPLES=N`` examples per mutation strategy and
target (default 200; the default suite runs 12), and records every outcome it reports: a clean
load, a ``ValueError``, or anything else (a failure). Writes ``<out>/fuzz_files.json`` (the
outcomes counted per target and strategy, the failures in full, the child's peak RSS) and
``fuzz_files.png``, and prints the table.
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
from collections import Counter
from typing import Any

from benchmarks import harness

TEST = "tests/test_fuzz_files.py"


def run(out: str | os.PathLike[str], examples: int) -> dict[str, Any]:
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="r2i-fuzz-") as folder:
        report = pathlib.Path(folder) / "outcomes.json"
        env = {**os.environ, "R2I_FUZZ_EXAMPLES": str(examples), "R2I_FUZZ_REPORT": str(report),
               "JAX_PLATFORMS": "cpu"}  # fmt: skip
        done = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", TEST, "-k",
             "not memory_bound"],
            cwd=harness.ROOT, env=env, capture_output=True, text=True,
        )  # fmt: skip
        outcomes = json.loads(report.read_text()) if report.exists() else []
    counts = Counter((o["target"], o["strategy"], o["outcome"]) for o in outcomes)
    result = {
        "benchmark": "fuzz_files",
        "command": harness.command_line("fuzz_files", None),
        "examples_per_strategy": examples,
        "machine": harness.machine_info(),
        "code": harness.code_version(),
        "pytest_returncode": done.returncode,
        "pytest_tail": done.stdout[-3000:],
        "counts": [
            {"target": t, "strategy": s, "outcome": o, "n": n}
            for (t, s, o), n in sorted(counts.items())
        ],  # fmt: skip
        "failures": [o for o in outcomes if o["outcome"] not in ("loaded", "ValueError")],
        "peak_rss_mb": max((o["max_rss_mb"] for o in outcomes), default=None),
        "mutations": len(outcomes),
        "wall_s": time.perf_counter() - start,
    }
    harness.write_json(out / "fuzz_files.json", result)
    plot(result, out / "fuzz_files.png")
    return result


def markdown(result: dict[str, Any]) -> str:
    """Markdown: per target and strategy, the mutations that loaded, were refused, or failed."""
    rows: dict[tuple[str, str], Counter] = {}
    for c in result["counts"]:
        rows.setdefault((c["target"], c["strategy"]), Counter())[c["outcome"]] += c["n"]
    total = sum(sum(n.values()) for n in rows.values())
    loaded = sum(n["loaded"] for n in rows.values())
    refused = sum(n["ValueError"] for n in rows.values())
    failed = len(result["failures"])
    verdict = (f"**Verdict.** Of {total} mutations, {loaded} loaded cleanly and {refused} were "
               f"refused with a ValueError naming the file; "
               + ("none ended in another exception or a hang." if not failed else
                  f"{failed} ended otherwise (the JSON's failures).")
               + f" Pytest exit code {result['pytest_returncode']}.")  # fmt: skip
    lines = [verdict, "",
             "| target | strategy | mutations | loaded | ValueError | other (failures) |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for (target, strategy), n in rows.items():
        other = sum(v for k, v in n.items() if k not in ("loaded", "ValueError"))
        lines.append(f"| {target} | {strategy} | {sum(n.values())} | {n['loaded']} | "
                     f"{n['ValueError']} | {other} |")  # fmt: skip
    lines += ["", f"{result['mutations']} mutations, {len(result['failures'])} failures; the "
              f"child's peak RSS {result['peak_rss_mb']:.0f} MB; pytest exit code "
              f"{result['pytest_returncode']}; {result['wall_s'] / 60:.0f} min."]  # fmt: skip
    return "\n".join(lines)


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    plt = harness.pyplot()
    rows: dict[str, Counter] = {}
    for c in result["counts"]:
        rows.setdefault(f"{c['target']}\n{c['strategy']}", Counter())[c["outcome"]] += c["n"]
    fig, ax = plt.subplots(figsize=(max(6, len(rows) * 0.9), 3.5))
    names = list(rows)
    bottom = [0] * len(names)
    for outcome, color in (("loaded", "C2"), ("ValueError", "C0"), ("other", "C3")):
        heights = [rows[n][outcome] if outcome != "other" else
                   sum(v for k, v in rows[n].items() if k not in ("loaded", "ValueError"))
                   for n in names]  # fmt: skip
        ax.bar(range(len(names)), heights, bottom=bottom, color=color, label=outcome)
        bottom = [b + h for b, h in zip(bottom, heights)]
    ax.set_xticks(range(len(names)), names, fontsize=6, rotation=60, ha="right")
    ax.set_ylabel("mutations")
    ax.legend(fontsize=7)
    ax.set_title(f"fuzzed loaders, {result['examples_per_strategy']} examples per strategy; "
                 f"{result['machine']['cpu_model']}", fontsize=8)  # fmt: skip
    harness.save_figure(fig, path)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(harness.study_dir("fuzz_files")))
    parser.add_argument("--examples", type=int, default=200)
    parser.add_argument("--tiny", action="store_true", help="2 examples per strategy")
    args = parser.parse_args(argv)
    result = run(args.out, 2 if args.tiny else args.examples)
    print(markdown(result))
    return result


if __name__ == "__main__":
    main()
