"""Supervised probe: what does the S3M stack need to learn MemoryLength's XOR reward?

MemoryLength-L pays r = c * a_{T-1} at its last step (c = the cue seen at t = 0, 1; a = the
last action, random here). This probe removes RL and the world model: sequences of T = L + 2
steps with inputs [cue at t < 2, last action as one-hot, time left, 16 random one-hot
"latent noise" categoricals], ``SSMStack`` (2 layers, P = 64, width 128) -> SiLU(Linear) ->
a 2-layer LayerNorm-SiLU head. As the world model's reward head reads (z, h) or (z, h, x),
the head reads (noise, h) (``output``) or (noise, h, x) (``full``): never the inputs' cue or
action directly. The target is r at the last step and 0 elsewhere, loss averaged over all
steps, with an MSE or a DreamerV3 twohot (255 symlog bins) head whose output layer starts at
zeros (DreamerV3's reward head) or lecun-normal (flax's default). ``aux`` adds a decoder that
reconstructs every input from (noise, h[, x]), as the world model's decoder shares its trunk.
It reports the last-step sign accuracy on 1024 held-out sequences against updates.

    python -m benchmarks.xor_probe [--quick] [--out benchmarks/results/xor_probe]

writes ``xor_probe.json`` and ``xor_probe.png``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

from benchmarks import harness
from r2i_agent import distributions as dists
from r2i_agent.ssm import SSMStack, complex_to_features

NOISE_LATENTS, NOISE_CLASSES = 16, 16
BINS = 255


class Setting(NamedTuple):
    loss: str = "mse"  # "mse" | "twohot"
    out_init: str = "lecun"  # "lecun" | "zeros"
    feats: str = "output"  # "output": (noise, h) | "full": (noise, h, x)
    aux: bool = False  # add an input-reconstruction decoder on the same features
    batch: int = 16
    lr: float = 1e-3

    @property
    def label(self) -> str:
        aux = ", + decoder" if self.aux else ""
        return (
            f"{self.loss}, {self.out_init} out, {self.feats}{aux}, batch {self.batch}, "
            f"lr {self.lr:g}"
        )


def _mlp(x: jax.Array) -> jax.Array:
    for _ in range(2):
        x = nn.silu(nn.LayerNorm()(nn.Dense(128)(x)))
    return x


class Probe(nn.Module):
    setting: Setting

    @nn.compact
    def __call__(self, inputs: jax.Array) -> tuple[jax.Array, jax.Array | None]:
        """(prediction head output, reconstruction of the inputs or None)."""
        st = self.setting
        u = nn.silu(nn.LayerNorm()(nn.Dense(128)(inputs)))
        y, xs = SSMStack(n_layers=2, state_size=64)(u)
        parts = [inputs[..., 5:], nn.silu(nn.Dense(128)(y))]
        if st.feats == "full":
            parts.append(complex_to_features(xs))
        feat = jnp.concatenate(parts, -1)
        init = nn.initializers.zeros if st.out_init == "zeros" else nn.initializers.lecun_normal()
        out = nn.Dense(BINS if st.loss == "twohot" else 1, kernel_init=init)(_mlp(feat))
        recon = nn.Dense(inputs.shape[-1])(_mlp(feat)) if st.aux else None
        return (out if st.loss == "twohot" else out[..., 0]), recon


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
    setting: Setting, steps: int, every: int, length: int = 10, seed: int = 0
) -> dict[str, Any]:
    model = Probe(setting)
    rng = np.random.default_rng(seed)
    params = model.init(jax.random.key(seed), sample(rng, 2, length)[0])
    tx = optax.adam(setting.lr)
    opt = tx.init(params)
    bins = dists.twohot_bins(BINS)
    twohot = setting.loss == "twohot"

    def predict(p: Any, x: jax.Array) -> jax.Array:
        out, _ = model.apply(p, x)
        return dists.twohot_mean(out, bins) if twohot else out

    def objective(p: Any, x: jax.Array, y: jax.Array) -> jax.Array:
        out, recon = model.apply(p, x)
        loss = dists.twohot_nll(out, y, bins).mean() if twohot else ((out - y) ** 2).mean()
        if recon is not None:
            loss = loss + ((recon - x) ** 2).sum(-1).mean()
        return loss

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
            print(f"  {setting.label} step {step}: {accuracy:.3f}", flush=True)
        if step < steps:
            params, opt = update(params, opt, *sample(rng, setting.batch, length))
    learned = next((c["step"] for c in curve if c["sign_accuracy"] >= 0.95), None)
    return {**setting._asdict(), "label": setting.label, "memory_length": length,
            "updates_to_95": learned, "curve": curve}  # fmt: skip


def plan(quick: bool) -> tuple[list[Setting], int]:
    grid = [
        Setting(),
        Setting(feats="full"),
        Setting(feats="full", out_init="zeros"),
        Setting(feats="full", aux=True),
        Setting(loss="twohot", out_init="zeros", feats="full"),
    ]
    if not quick:
        grid += [
            Setting(loss="twohot", feats="full"),
            Setting(batch=64),
            Setting(lr=3e-4),
            Setting(loss="twohot", out_init="zeros", feats="full", batch=64),
        ]
    return grid, (3000 if quick else 6000)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="5 settings, 3000 updates each")
    parser.add_argument("--out", default=str(harness.study_dir("xor_probe")))
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    grid, steps = plan(args.quick)
    results = [run_probe(setting, steps, 250) for setting in grid]
    report = {
        "command": harness.command_line("xor_probe", argv),
        "machine": harness.machine_info(),
        "results": results,
    }
    harness.write_json(out / "xor_probe.json", report)
    plt = harness.pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for r in results:
        xs = [c["step"] for c in r["curve"]]
        ys = [c["sign_accuracy"] for c in r["curve"]]
        ax.plot(xs, ys, "o-", ms=3, label=r["label"])
    ax.axhline(0.5, color="grey", lw=0.8, ls="--")
    ax.set(xlabel="updates", ylabel="last-step sign accuracy", ylim=(0.3, 1.02))
    ax.set_title("S3M supervised XOR-memory probe (L = 10)")
    ax.legend(fontsize=7)
    harness.save_figure(fig, out / "xor_probe.png", dpi=120)
    return report


if __name__ == "__main__":
    main()
