"""Supervised probe: how many samples does the S3M stack need for MemoryLength's XOR reward?

MemoryLength-L pays r = c * a_{T-1} at its last step (c = the cue seen at t = 0, 1; a = the
last action, random here). This probe removes RL and the world model: sequences of T = L + 2
steps with inputs [cue at t < 2, last action as one-hot, time left, 16 random one-hot
"latent noise" categoricals], ``SSMStack`` (2 layers, P = 64, width 128) -> SiLU(Linear) ->
a 2-layer LayerNorm-SiLU head that reads (noise, h), as the world model's reward head reads
(z, h). The target is r at the last step and 0 elsewhere, loss averaged over all steps, with
an MSE or a DreamerV3 twohot (255 symlog bins, zero-init output) head. It reports the sign
accuracy at the last step on 1024 held-out sequences, against updates.

    python benchmarks/xor_probe.py [--quick] [--out benchmarks/results]

writes ``xor_probe.json`` and ``xor_probe.png``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

from r2i_agent import distributions as dists
from r2i_agent.ssm import SSMStack

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

NOISE_LATENTS, NOISE_CLASSES = 16, 16
BINS = 255


class Probe(nn.Module):
    loss: str

    @nn.compact
    def __call__(self, inputs: jax.Array) -> jax.Array:
        u = nn.silu(nn.LayerNorm()(nn.Dense(128)(inputs)))
        y, _ = SSMStack(n_layers=2, state_size=64)(u)
        h = nn.silu(nn.Dense(128)(y))
        feat = jnp.concatenate([inputs[..., 3:], h], -1)
        for _ in range(2):
            feat = nn.silu(nn.LayerNorm()(nn.Dense(128)(feat)))
        if self.loss == "twohot":
            return nn.Dense(BINS, kernel_init=nn.initializers.zeros)(feat)
        return nn.Dense(1)(feat)[..., 0]


def sample(rng: np.random.Generator, n: int, length: int) -> tuple[np.ndarray, np.ndarray]:
    """Inputs (n, T, 3 + 2 + 256) and targets (n, T): r = c * a_{T-2} at the last step."""
    steps = length + 2
    cue = rng.choice([-1.0, 1.0], n)
    action = rng.integers(0, 2, (n, steps))
    inputs = np.zeros((n, steps, 5 + NOISE_LATENTS * NOISE_CLASSES), np.float32)
    inputs[:, :2, 0] = cue[:, None]
    inputs[:, :, 1] = 1 - np.arange(steps) / (steps - 1)
    inputs[:, 1:, 3:5] = np.eye(2)[action[:, :-1]]
    noise = rng.integers(0, NOISE_CLASSES, (n, steps, NOISE_LATENTS))
    inputs[:, :, 5:] = np.eye(NOISE_CLASSES)[noise].reshape(n, steps, -1)
    target = np.zeros((n, steps), np.float32)
    target[:, -1] = cue * (2 * action[:, -2] - 1)
    return inputs, target


def run_probe(
    loss: str, batch: int, lr: float, steps: int, every: int, length: int = 10, seed: int = 0
) -> dict[str, Any]:
    model = Probe(loss)
    rng = np.random.default_rng(seed)
    params = model.init(jax.random.key(seed), sample(rng, 2, length)[0])
    tx = optax.adam(lr)
    opt = tx.init(params)
    bins = dists.twohot_bins(BINS)

    def predict(p: Any, x: jax.Array) -> jax.Array:
        out = model.apply(p, x)
        return dists.twohot_mean(out, bins) if loss == "twohot" else out

    def objective(p: Any, x: jax.Array, y: jax.Array) -> jax.Array:
        out = model.apply(p, x)
        if loss == "twohot":
            return dists.twohot_nll(out, y, bins).mean()
        return ((out - y) ** 2).mean()

    @jax.jit
    def update(p: Any, o: Any, x: jax.Array, y: jax.Array) -> tuple[Any, Any]:
        grads = jax.grad(objective)(p, x, y)
        delta, o = tx.update(grads, o, p)
        return optax.apply_updates(p, delta), o

    held_x, held_y = sample(np.random.default_rng(seed + 1), 1024, length)
    predict_jit = jax.jit(predict)
    curve, start = [], time.time()
    for step in range(steps + 1):
        if step % every == 0:
            pred = np.asarray(predict_jit(params, held_x))[:, -1]
            accuracy = float(np.mean(np.sign(pred) == held_y[:, -1]))
            curve.append({"step": step, "sign_accuracy": accuracy, "seconds": time.time() - start})
            print(f"  {loss} batch {batch} lr {lr} step {step}: {accuracy:.3f}", flush=True)
        if step < steps:
            params, opt = update(params, opt, *sample(rng, batch, length))
    learned = next((c["step"] for c in curve if c["sign_accuracy"] >= 0.95), None)
    return {"loss": loss, "batch": batch, "lr": lr, "memory_length": length,
            "updates_to_95": learned, "curve": curve}  # fmt: skip


def plan(quick: bool) -> tuple[list[tuple[str, int, float]], int]:
    grid = [("mse", 64, 1e-3), ("mse", 16, 1e-3), ("mse", 16, 3e-4), ("twohot", 64, 1e-3)]
    if not quick:
        grid += [("twohot", 256, 1e-3), ("mse", 64, 3e-4)]
    return grid, (3000 if quick else 6000)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="4 settings, 3000 updates each")
    parser.add_argument("--out", default="benchmarks/results")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    grid, steps = plan(args.quick)
    results = [run_probe(loss, batch, lr, steps, 250) for loss, batch, lr in grid]
    report = {
        "command": "python benchmarks/xor_probe.py" + (" --quick" if args.quick else ""),
        "machine": common.machine_info(),
        "results": results,
    }
    common.write_json(out / "xor_probe.json", report)
    plt = common.pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for r in results:
        xs = [c["step"] for c in r["curve"]]
        ys = [c["sign_accuracy"] for c in r["curve"]]
        ax.plot(xs, ys, "o-", ms=3, label=f"{r['loss']}, batch {r['batch']}, lr {r['lr']:g}")
    ax.axhline(0.5, color="grey", lw=0.8, ls="--")
    ax.set(xlabel="updates", ylabel="last-step sign accuracy", ylim=(0.3, 1.02))
    ax.set_title("S3M supervised XOR-memory probe (L = 10)")
    ax.legend(fontsize=7)
    common.save_figure(fig, out / "xor_probe.png", dpi=120)
    return report


if __name__ == "__main__":
    main()
