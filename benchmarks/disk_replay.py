"""The on-disk replay at scale (issue 18, item 1): memory, disk use, sample throughput.

One command::

    python -m benchmarks.disk_replay [--quick] [--steps N] [--ram-steps M] [--out DIR]

Writes ``--steps`` records of a 64x64x3 uint8 image (plus the action, reward and flags an
R2I record holds) into ``SequenceReplay(capacity=steps, n_envs=1, directory=...)`` under
``--dir`` (default: a fresh folder in ``benchmarks/results/disk_replay/_data``, removed at
the end), sampling the process's resident memory (``VmRSS``) as it goes; then measures its
disk use (allocated blocks of the chunk files) against the raw bytes of the records, and its
sampling throughput in windows/s (batches of 16 windows of 64 steps, for ``--seconds``). The
same sampling is then timed on an in-RAM ``SequenceReplay`` of ``--ram-steps`` records (by
default the smaller of ``--steps`` and 100k, so that it fits next to everything else on a
shared machine) and on a disk replay of the same size, for a like-for-like comparison.
Writes ``disk_replay.json`` and ``disk_replay.png`` to ``--out``.
"""

from __future__ import annotations

import argparse
import pathlib
import shutil
import tempfile
import time
from typing import Any

import numpy as np

from benchmarks import harness
from r2i_agent.replay import SequenceReplay

IMAGE = (64, 64, 3)
BATCH, LENGTH = 16, 64
MODES = {
    "quick": {"steps": 3000, "ram_steps": 3000, "seconds": 1.0, "chunk_size": 256},
    "full": {"steps": 1_000_000, "ram_steps": 100_000, "seconds": 20.0, "chunk_size": 1024},
}


def rss_bytes(field: str = "VmRSS") -> int:
    """This process's resident set size now (``VmRSS`` of ``/proc/self/status``), or its peak
    so far (``VmHWM``)."""
    for line in pathlib.Path("/proc/self/status").read_text().splitlines():
        if line.startswith(f"{field}:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError(f"no {field} in /proc/self/status")


def record(t: int, base: np.ndarray) -> dict[str, np.ndarray]:
    """Step ``t``: an image that differs per step, and an R2I record's other entries."""
    return {
        "image": (base + np.uint8(t % 251))[None],
        "action": np.full((1, 4), t % 4 == 0, np.float32),
        "reward": np.full(1, t % 7, np.float32),
        "is_first": np.array([t % 500 == 0]),
        "is_last": np.array([t % 500 == 499]),
        "is_terminal": np.array([False]),
    }


def fill(replay: SequenceReplay, steps: int, rss_every: int = 0) -> dict[str, Any]:
    """Add ``steps`` records; return the write rate and (every ``rss_every``) RSS samples."""
    base = np.random.default_rng(0).integers(0, 256, IMAGE, dtype=np.uint8)
    samples = []
    tick = time.perf_counter()
    for t in range(steps):
        replay.add(record(t, base))
        if rss_every and (t % rss_every == 0 or t == steps - 1):
            samples.append([t + 1, rss_bytes()])
    replay.flush()
    wall = time.perf_counter() - tick
    return {"write_s": round(wall, 2), "steps_per_s": round(steps / wall, 1), "rss": samples}


def throughput(replay: SequenceReplay, seconds: float) -> dict[str, float]:
    """Windows sampled per second (batches of ``BATCH`` x ``LENGTH``) for about ``seconds``."""
    replay.sample(BATCH, LENGTH)  # warm-up
    n, tick = 0, time.perf_counter()
    while time.perf_counter() - tick < seconds:
        replay.sample(BATCH, LENGTH)
        n += 1
    wall = time.perf_counter() - tick
    return {"windows_per_s": round(n * BATCH / wall, 1), "batches": n, "wall_s": round(wall, 2)}


def disk_use(directory: pathlib.Path) -> int:
    """Bytes of disk blocks allocated to the files under ``directory``."""
    return sum(p.stat().st_blocks * 512 for p in directory.rglob("*") if p.is_file())


def run(steps: int, ram_steps: int, seconds: float, chunk_size: int, folder: pathlib.Path) -> dict:
    """The whole measurement (see the module doc); ``folder`` is emptied and removed."""
    result: dict[str, Any] = {"steps": steps, "ram_steps": ram_steps, "chunk_size": chunk_size,
                              "batch": [BATCH, LENGTH], "image": list(IMAGE)}  # fmt: skip
    rss_start = rss_bytes()
    big = folder / "big"
    with SequenceReplay(steps, 1, seed=0, directory=big, chunk_size=chunk_size) as replay:
        result["disk_write"] = fill(replay, steps, rss_every=max(1, steps // 200))
        raw = replay.nbytes
        result["raw_bytes"] = raw
        result["disk_bytes"] = disk_use(big)
        result["disk_over_raw"] = round(result["disk_bytes"] / raw, 4)
        result["disk_sample"] = throughput(replay, seconds)
        result["disk_sample"]["rss_after"] = rss_bytes()
    result["rss_start"] = rss_start
    # the process's peak (VmHWM, reset by exec; ru_maxrss would carry a forking parent's peak
    # over): run the script in its own interpreter for it to mean this run
    result["peak_rss_disk"] = rss_bytes("VmHWM")
    shutil.rmtree(big)
    # like for like at a size that fits in RAM: the same records, in RAM and on disk
    small = folder / "small"
    with SequenceReplay(ram_steps, 1, seed=0, directory=small, chunk_size=chunk_size) as replay:
        fill(replay, ram_steps)
        result["disk_sample_small"] = throughput(replay, seconds)
    shutil.rmtree(small)
    ram = SequenceReplay(ram_steps, 1, seed=0)
    result["ram_write"] = {k: v for k, v in fill(ram, ram_steps).items() if k != "rss"}
    result["ram_sample"] = throughput(ram, seconds)
    return result


def plot(result: dict, path: pathlib.Path) -> None:
    """RSS while writing, and windows/s of the disk and RAM replays."""
    plt = harness.pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    rss = np.asarray(result["disk_write"]["rss"], dtype=float)
    left.plot(rss[:, 0], rss[:, 1] / 2**20)
    left.axhline(2048, color="red", linestyle="--", label="2 GB target")
    left.set(xlabel="records written", ylabel="RSS (MiB)", ylim=(0, 2300),
             title=f"disk replay, {result['steps']:,} x 64x64x3 uint8")  # fmt: skip
    left.legend()
    names = [f"disk {result['steps']:,}", f"disk {result['ram_steps']:,}",
             f"RAM {result['ram_steps']:,}"]  # fmt: skip
    rates = [result[k]["windows_per_s"] for k in ("disk_sample", "disk_sample_small", "ram_sample")]
    right.bar(names, rates, color=["C0", "C0", "C1"])
    right.set(ylabel=f"windows/s ({BATCH} x {LENGTH} per batch)", title="sampling")
    harness.save_figure(fig, path)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="a few thousand steps, for a test")
    parser.add_argument("--steps", type=int, help="records written to the disk replay")
    parser.add_argument("--ram-steps", type=int, help="records of the like-for-like comparison")
    parser.add_argument("--seconds", type=float, help="time spent sampling each replay")
    parser.add_argument("--dir", type=pathlib.Path, help="where the replay folders go")
    parser.add_argument("--out", type=pathlib.Path, default=harness.study_dir("disk_replay"))
    args = parser.parse_args(argv)
    mode = MODES["quick" if args.quick else "full"]
    steps = args.steps or mode["steps"]
    ram_steps = min(args.ram_steps or mode["ram_steps"], steps)
    if steps < LENGTH or ram_steps < LENGTH:
        parser.error(f"--steps and --ram-steps must be >= the window length {LENGTH}")
    args.out.mkdir(parents=True, exist_ok=True)
    parent = args.dir or args.out / "_data"
    parent.mkdir(parents=True, exist_ok=True)
    folder = pathlib.Path(tempfile.mkdtemp(dir=parent))
    header = {
        "mode": "quick" if args.quick else "full",
        "machine": harness.machine_info(),
        "code": harness.code_version(),
        "started": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }
    try:
        result = {**header, **run(steps, ram_steps, args.seconds or mode["seconds"],
                                  mode["chunk_size"], folder)}  # fmt: skip
    finally:
        shutil.rmtree(folder, ignore_errors=True)
        if args.dir is None:
            shutil.rmtree(parent, ignore_errors=True)
    result["load_average_end"] = harness.load_average()
    result["verdict"] = {
        "peak_rss_under_2GB": result["peak_rss_disk"] < 2 * 2**30,
        "disk_within_1.1x_raw": result["disk_over_raw"] <= 1.1,
        "disk_over_ram_windows_per_s": round(
            result["disk_sample_small"]["windows_per_s"] / result["ram_sample"]["windows_per_s"], 3
        ),
    }
    harness.write_json(args.out / "disk_replay.json", result)
    plot(result, args.out / "disk_replay.png")
    print({k: result[k] for k in ("peak_rss_disk", "disk_over_raw", "verdict")})
    return result


if __name__ == "__main__":
    main()
