"""Cold compile time of the train step, this tree against another commit (issue 17: "compile
of the train step under 20 s at width256").

One command::

    python -m benchmarks.compile_time [--baseline REV] [--setting width256] [--shape 4x1024]
                                      [--repeats 2] [--out DIR] [--tiny]

``--baseline REV`` is installed apart as for every study run against another commit (``git
archive`` + ``pip install --target``; ``harness.SideBySide``). Every repeat starts one fresh
process per version, in ABBA order, so the two never run at once; R2I's persistent compilation
cache is off in both. A process builds
``R2I(env, preset=..., **harness.SIZES[setting])`` through its own version's face, then times the
train step on one random batch of the shape: ``lower``, ``compile``, and its first two calls.
The time to the first train step is lower + compile + the first call's excess over the second
(XLA:CPU can leave work to the first call). Writes ``compile_time.json`` and ``.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import sys
import time
from typing import Any

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ["R2I_XLA_CACHE"] = "off"  # cold compiles, here and in the children

from benchmarks import harness  # noqa: E402

TAG = "COMPILE_TIME "


def child(setting: str, batch_size: int, batch_length: int) -> dict[str, Any]:
    """In a fresh process: this version's face, its train step timed from cold."""
    import jax

    preset, sizes = harness.setting_preset(setting), harness.SIZES[setting]
    built = harness.compiled_train_step(harness.ENV_ID, preset, sizes, batch_size, batch_length)
    compiled, model = built["compiled"], built["model"]
    t2 = time.perf_counter()
    state, _ = jax.block_until_ready(compiled(*built["args"]))
    t3 = time.perf_counter()
    _, batch, key = built["args"]
    jax.block_until_ready(compiled(state, batch, key))
    t4 = time.perf_counter()
    import r2i_agent

    try:  # the scan "auto" resolves to (older versions have no "auto")
        from r2i_agent.ssm import resolve_scan
    except ImportError:
        resolve_scan = str
    first, second = t3 - t2, t4 - t3
    scan = model.config.world_model.ssm.scan
    lower_s, compile_s = built["lower_s"], built["compile_s"]
    return {"lower_s": lower_s, "compile_s": compile_s, "first_call_s": first,
            "second_call_s": second,
            "to_first_step_s": lower_s + compile_s + max(0.0, first - second),
            "scan": scan, "scan_resolved": resolve_scan(scan), "module_file": r2i_agent.__file__,
            "jax_backend": jax.default_backend()}  # fmt: skip


def run(setting: str, shape: tuple[int, int], repeats: int, baseline: str | None, out: str,
        command: str) -> dict[str, Any]:  # fmt: skip
    """Time the cold start of ``repeats`` fresh processes per version (this tree, and
    ``baseline`` if one is given), in turns; write compile_time.json (after every process)
    and .png; return the result."""
    header = {"setting": setting, "size_overrides": harness.SIZES[setting], "batch": list(shape),
              "repeats": repeats, "records": []}  # fmt: skip
    with harness.SideBySide("compile_time", out, header, baseline, plot, command) as run:
        result = run.result
        names = {"current": "current", "baseline": f"baseline {baseline}"}
        for r, version in run.turns(repeats):
            label = names[version]
            args = ["--child", setting, f"{shape[0]}x{shape[1]}"]
            rec = {"version": label, "repeat": r,
                   **run.child(version, "benchmarks.compile_time", args, TAG)}  # fmt: skip
            result["records"].append(rec)
            print(f"{label}: {rec['to_first_step_s']:.1f} s to the first train step "
                  f"(lower {rec['lower_s']:.1f}, compile {rec['compile_s']:.1f}, "
                  f"scan {rec['scan_resolved']})", flush=True)  # fmt: skip
            run.save()
        result["summary"] = {
            label: statistics.median(r["to_first_step_s"] for r in result["records"]
                                     if r["version"] == label)
            for label in dict.fromkeys(r["version"] for r in result["records"])
        }  # fmt: skip
    return result


def markdown(result: dict[str, Any]) -> str:
    b, t = result["batch"]
    lines = ["| version | scan | repeat | lower s | compile s | first-call excess s | "
             "to first step s |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in result["records"]:
        excess = max(0.0, r["first_call_s"] - r["second_call_s"])
        lines.append(
            f"| {r['version']} | {r['scan_resolved']} | {r['repeat']} | {r['lower_s']:.1f} | "
            f"{r['compile_s']:.1f} | {excess:.1f} | {r['to_first_step_s']:.1f} |"
        )
    lines.append("")
    medians = ", ".join(f"{k} {v:.1f} s" for k, v in result["summary"].items())
    lines.append(
        f"Median time to the first train step ({result['setting']}, {b} x {t}): {medians}."
    )
    return "\n".join(lines)


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    plt = harness.pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.2))
    labels = list(result["summary"])
    for i, label in enumerate(labels):
        recs = [r for r in result["records"] if r["version"] == label]
        lower = [r["lower_s"] for r in recs]
        comp = [r["compile_s"] for r in recs]
        xs = [i + 0.3 * (j - (len(recs) - 1) / 2) for j in range(len(recs))]
        ax.bar(xs, lower, width=0.25, color="tab:grey", label="lower" if i == 0 else None)
        ax.bar(xs, comp, width=0.25, bottom=lower, color="tab:blue",
               label="compile" if i == 0 else None)  # fmt: skip
        ax.bar(xs, [r["to_first_step_s"] - lo - c for r, lo, c in zip(recs, lower, comp)],
               width=0.25, bottom=[lo + c for lo, c in zip(lower, comp)], color="tab:orange",
               label="first-call excess" if i == 0 else None)  # fmt: skip
    ax.set_xticks(range(len(labels)), labels)
    ax.axhline(20, color="grey", ls=":", lw=1)
    ax.set_ylabel("s to the first train step")
    b, t = result["batch"]
    ax.set_title(f"compile_time.py: {result['setting']} {b} x {t}, cold", fontsize=9)
    ax.legend(fontsize=7)
    harness.save_figure(fig, path)


def main(argv: list[str] | None = None) -> dict[str, Any] | None:
    args_in = sys.argv[1:] if argv is None else argv
    if args_in[:1] == ["--child"]:
        b, t = map(int, args_in[2].split("x"))
        print(TAG + json.dumps(child(args_in[1], b, t)), flush=True)
        return None
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default=None, metavar="REV")
    parser.add_argument("--setting", default="width256")
    parser.add_argument("--shape", default="4x1024", help="B x T of the batch, e.g. 4x1024")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--tiny", action="store_true", help="test-sized: setting tiny, 2x4")
    parser.add_argument("--out", default=str(harness.study_dir("compile_time")))
    args = parser.parse_args(args_in)
    setting, shape = ("tiny", "2x4") if args.tiny else (args.setting, args.shape)
    b, t = map(int, shape.split("x"))
    command = harness.command_line("compile_time", args_in)
    result = run(setting, (b, t), args.repeats, args.baseline, args.out, command)
    print(markdown(result))
    return result


if __name__ == "__main__":
    main()
