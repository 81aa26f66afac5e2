"""Where does a trained agent's RepeatPrevious cap sit: world model, actor or data? (issue 30, 0)

Loads a trained R2I model (with its replay) on ``r2i/RepeatPrevious-*`` and measures, on its
own replay and on held-out sequences that its policy collects in freshly seeded envs:

* ``wm_reward_balanced``: the world model's balanced accuracy of the predicted reward's sign on
  rewarded steps whose answer lies in the window (``harness.scores.balanced_accuracy``);
* ``probe``: held-out linear-probe accuracy of o_{t-k+1} (the card the actor must name at
  step t) and of o_{t-k} (the one the reward head needs at step t) from z, h and each layer's x;
* the actor against the world model, on the real posterior states s_t: ``wm_choice_correct``
  (the action whose imagined reward r(img_step(s_t, a)) is highest is the right one),
  ``actor_correct`` (the policy's mode is the right one), ``actor_agrees_wm`` (the mode is the
  world model's choice) and ``actor_prob_correct`` (pi(right answer | s_t));
* ``entropy`` (nats; ln 4 = 1.386 is uniform), the imagined reward gap between the right and
  the wrong answers, and the actor loss's advantage scale (``actor/advantage_std``,
  ``actor/return_scale``) against the env's ±1/(N-k) rewards;
* ``env``: ``evaluate_policy`` returns, deterministic and sampled, as the share right.

    python -m benchmarks.cap_diagnosis MODEL.zip [--replay REPLAY] [--env ID] [--out DIR]
                                       [--key NAME] [--batches N] [--heldout-steps N]
    python -m benchmarks.cap_diagnosis --train-steps N [--overrides JSON] [--seed S] ...
    python -m benchmarks.cap_diagnosis --plot DIR   # DIR/cap_diagnosis.png from DIR/*.json

writes ``<out>/<key>.json``. With ``--train-steps`` it first trains
``R2I(env, preset="cpu", seed=S, **overrides)`` for N env steps and saves the model and its
replay as ``<out>/<key>.zip`` and ``<out>/<key>_replay``, then scores that model.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import time
from typing import Any

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import gymnasium as gym  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from benchmarks import harness  # noqa: E402
from r2i_agent import R2I  # noqa: E402
from r2i_agent import distributions as dists  # noqa: E402
from r2i_agent.actor_critic import policy_sample  # noqa: E402
from r2i_agent.replay import SequenceReplay  # noqa: E402
from r2i_agent.train import Learner  # noqa: E402
from r2i_agent.world_model import (  # noqa: E402
    WorldModel,
    encode_action,
    features,
    observe_batch,
    reward_mean,
    reward_scale,
)


def posterior_arrays(model: R2I, batch: dict[str, np.ndarray]) -> dict[str, Any]:
    """Posterior states, predicted rewards, and per-action imagined rewards and policy
    probabilities at every step of ``batch``."""
    agent, state = model.learner.agent, model.learner.state
    wm_cfg = agent.config.world_model
    n_actions = agent.act_spec.size

    @jax.jit
    def run(wm_params, actor_params, rms, batch, key):
        post, _ = observe_batch(agent.wm, wm_params, batch, key)
        scale = reward_scale(wm_cfg, rms)
        logits, _ = agent.wm.apply(
            wm_params, features(post, wm_cfg.head_features), method=WorldModel.heads
        )
        predicted = reward_mean(wm_cfg, logits, scale)
        raw = agent.actor.apply(actor_params, features(post, agent.feature_kind))
        out = policy_sample(agent.act_spec, raw, key, deterministic=True)
        probs = jax.nn.softmax(dists.unimix_logits(raw, 0.01), -1)  # pi(a | s_t), as acting

        def imagined(action: jax.Array) -> jax.Array:
            onehot = encode_action(agent.act_spec, jnp.full(post["deter"].shape[:2], action))
            keys = jax.random.split(jax.random.fold_in(key, action), 4)

            def one(k: jax.Array) -> jax.Array:
                nxt = agent.wm.apply(wm_params, post, onehot, k, method=WorldModel.img_step)
                out = agent.wm.apply(
                    wm_params, features(nxt, wm_cfg.head_features), method=WorldModel.heads
                )[0]
                return reward_mean(wm_cfg, out, scale)

            return jax.vmap(one)(keys).mean(0)  # over 4 samples of z_{t+1}

        imagined_rewards = jnp.stack([imagined(a) for a in range(n_actions)], -1)
        return post, predicted, out.entropy, out.action, probs, imagined_rewards

    post, predicted, entropy, mode, probs, imagined_rewards = jax.device_get(
        run(state.wm_params, state.actor_params, state.reward_rms, batch, jax.random.key(0))
    )
    return {
        "parts": harness.scores.state_parts(post),
        "predicted": predicted,
        "entropy": entropy,
        "mode": mode,
        "probs": probs,
        "imagined": imagined_rewards,
    }


def actor_metrics(model: R2I, batch: dict[str, np.ndarray]) -> dict[str, float]:
    """The actor loss's own metrics on ``batch`` (advantage scale, return scale, entropy)."""
    learner = model.learner
    _, metrics = learner.agent.train_step(
        jax.tree.map(jnp.copy, learner.state), batch, jax.random.key(1)
    )
    names = ("actor/entropy", "actor/return_scale", "actor/advantage_std",
             "actor/advantage_mean", "actor/imag_reward_mean", "loss/rew")  # fmt: skip
    return {name: float(metrics[name]) for name in names if name in metrics}


def collect(model: R2I, env_id: str, seed: int, steps: int, random: bool) -> SequenceReplay:
    """Held-out sequences: ``steps`` env steps of the model's (sampled) policy, or of uniform
    actions, in 8 envs seeded from ``seed``, into a replay of their own."""
    venv = DummyVecEnv([lambda: gym.make(env_id) for _ in range(8)])
    venv.seed(seed)
    learner = Learner(
        model.learner.config, venv, seed=seed, agent=model.learner.agent,
        state=jax.tree.map(jnp.copy, model.learner.state),
        replay=SequenceReplay(steps + 1024, 8, seed=seed),
    )  # fmt: skip
    learner.reset()
    for _ in range(steps // 8):
        learner.env_step(random=random)
    return learner.replay


def score(model: R2I, batches: list[dict], k: int | None) -> tuple[dict[str, Any], dict]:
    """Every measurement on ``batches`` (a list of replay batches), plus the probe data.

    ``k`` is RepeatPrevious's lag; ``None`` for a task without one (Autoencode, whose answer
    lag grows through the playback): then only what needs no answer is scored (the world
    model's balanced reward accuracy on every rewarded step, the actor's agreement with the
    world model's best action, entropy, imagined rewards) and the probe data is ``None``."""
    arrays = [posterior_arrays(model, b) for b in batches]
    cat = lambda f: np.concatenate([f(a, b) for a, b in zip(arrays, batches)], 0)  # noqa: E731
    reward = cat(lambda a, b: b["reward"])
    predicted = cat(lambda a, b: a["predicted"])
    is_first = cat(lambda a, b: b["is_first"])
    if k is None:
        return score_without_lag(arrays, cat, reward, predicted, is_first), None
    obs = cat(lambda a, b: np.asarray(b["obs"]).reshape(b["reward"].shape))
    # Reward at step t pays a_{t-1} against o_{t-k}: scored where o_{t-k} is in the window.
    _, reward_valid = harness.scores.lagged_targets(obs, is_first, k)
    # The actor at step t must name o_{t-k+1}, paid at t + 1 (which must be in the episode).
    answer, answer_valid = harness.scores.lagged_targets(obs, is_first, k - 1)
    paid = np.zeros_like(answer_valid)
    paid[:, :-1] = (reward[:, 1:] != 0) & ~is_first[:, 1:]
    actor_mask = answer_valid & paid
    imagined = cat(lambda a, b: a["imagined"])
    mode, probs = cat(lambda a, b: a["mode"]), cat(lambda a, b: a["probs"])
    entropy = cat(lambda a, b: a["entropy"])
    wm_choice = np.argmax(imagined, -1)
    right = np.take_along_axis(imagined, answer[..., None].astype(int), -1)[..., 0]
    wrong = (imagined.sum(-1) - right) / (imagined.shape[-1] - 1)
    m = actor_mask
    result = {
        "wm_reward_balanced": harness.scores.balanced_accuracy(predicted, reward, reward_valid),
        "wm_choice_correct": float(np.mean(wm_choice[m] == answer[m])),
        "actor_correct": float(np.mean(mode[m] == answer[m])),
        "actor_agrees_wm": float(np.mean(mode[m] == wm_choice[m])),
        "actor_prob_correct": float(np.mean(np.take_along_axis(probs, answer[..., None], -1)[m])),
        "entropy": float(np.mean(entropy[m])),
        "imagined_reward_right": float(np.mean(right[m])),
        "imagined_reward_wrong": float(np.mean(wrong[m])),
        "scored_reward_steps": int((reward_valid & (reward != 0)).sum()),
        "scored_actor_steps": int(m.sum()),
    }
    parts = {name: cat(lambda a, b, name=name: a["parts"][name]) for name in arrays[0]["parts"]}
    return result, {"parts": parts, "obs": obs, "is_first": is_first}


def score_without_lag(arrays: list, cat: Any, reward: np.ndarray, predicted: np.ndarray,
                       is_first: np.ndarray) -> dict[str, Any]:  # fmt: skip
    """:func:`score`'s measurements that need no answer, on the steps before a paid one."""
    paid = np.zeros(reward.shape, bool)
    paid[:, :-1] = (reward[:, 1:] != 0) & ~is_first[:, 1:]
    imagined, mode = cat(lambda a, b: a["imagined"]), cat(lambda a, b: a["mode"])
    entropy = cat(lambda a, b: a["entropy"])
    wm_choice = np.argmax(imagined, -1)
    rewarded = ~is_first & (reward != 0)
    best = np.take_along_axis(imagined, wm_choice[..., None], -1)[..., 0]
    rest = (imagined.sum(-1) - best) / (imagined.shape[-1] - 1)
    return {
        "wm_reward_balanced": harness.scores.balanced_accuracy(predicted, reward, rewarded),
        "actor_agrees_wm": float(np.mean(mode[paid] == wm_choice[paid])),
        "entropy": float(np.mean(entropy[paid])),
        "imagined_reward_best": float(np.mean(best[paid])),
        "imagined_reward_rest": float(np.mean(rest[paid])),
        "reward_right_share": float(np.mean(reward[rewarded] > 0)),
        "scored_reward_steps": int(rewarded.sum()),
        "scored_actor_steps": int(paid.sum()),
    }


def probes(train: dict, test: dict, k: int, n_classes: int = 4) -> dict[str, dict[str, float]]:
    """Linear probes of o_{t-lag} for lag k - 1 and k, fitted on ``train``, scored on ``test``."""
    out = {}
    for lag in (k - 1, k):
        data = []
        for d in (train, test):
            target, valid = harness.scores.lagged_targets(d["obs"], d["is_first"], lag)
            data.append(({n: p[valid] for n, p in d["parts"].items()}, target[valid]))
        out[f"o_t-{lag}"] = harness.scores.probe_parts(*data[0], *data[1], n_classes)
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("model", nargs="?", help="a model saved by R2I.save")
    parser.add_argument("--plot", default=None, help="only plot the JSONs in this folder")
    parser.add_argument("--train-steps", type=int, default=None, help="train one first")
    parser.add_argument("--overrides", type=json.loads, default={}, help="its config overrides")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--replay", default=None, help="its replay (save_replay_buffer)")
    parser.add_argument("--env", default="r2i/RepeatPrevious-Medium-v0")
    parser.add_argument("--out", default=str(harness.study_dir("cap_diagnosis")))
    parser.add_argument("--key", default="cap_diagnosis", help="the JSON's file name")
    parser.add_argument("--batches", type=int, default=16, help="replay batches scored")
    parser.add_argument("--heldout-steps", type=int, default=8192)
    parser.add_argument("--episodes", type=int, default=20, help="evaluate_policy episodes")
    args = parser.parse_args(argv)
    if args.plot:
        folder = pathlib.Path(args.plot)
        reports = [json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))]
        reports = [r for r in reports if r["k"] is not None]  # the lag-free tasks have no probe
        plot(sorted(reports, key=order), folder / "cap_diagnosis.png")
        return {"reports": len(reports)}
    env_id = args.env
    k = getattr(gym.make(env_id).unwrapped, "k", None)  # RepeatPrevious's lag; None otherwise
    k = None if k is None else int(k)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    trained: dict[str, Any] = {}
    if args.train_steps:
        start = time.time()
        model = R2I(env_id, preset="cpu", seed=args.seed, **args.overrides)
        model.learn(args.train_steps)
        args.model, args.replay = str(out / f"{args.key}.zip"), str(out / f"{args.key}_replay")
        model.save(args.model)
        model.save_replay_buffer(args.replay)
        trained = {"overrides": args.overrides, "seed": args.seed, "train_s": time.time() - start}
    elif args.model is None:
        parser.error("give a saved MODEL, or --train-steps to train one")
    model = R2I.load(args.model, env=DummyVecEnv([lambda: gym.make(env_id)]))
    if args.replay:
        model.load_replay_buffer(args.replay)
    cfg = model.learner.config
    shape = (cfg.batch_size * 4, cfg.batch_length)
    sample = lambda replay: replay.sample(*shape)  # noqa: E731
    report: dict[str, Any] = {
        "command": harness.command_line("cap_diagnosis", argv),
        "machine": harness.machine_info(),
        **harness.code_version(),
        "key": args.key,
        "model": args.model,
        "env": env_id,
        "k": k,
        "trained_env_steps": int(model.num_timesteps),
        "train_steps": int(np.asarray(model.learner.state.updates)),
        "batch_shape": list(shape),
        "trained_here": trained or None,
        "config": {"train_ratio": cfg.train_ratio, "batch": [cfg.batch_size, cfg.batch_length]},
    }
    sets = {"replay": [sample(model.learner.replay) for _ in range(args.batches)]}
    for name, random, seed in (("heldout_policy", False, 10_001), ("heldout_random", True, 20_002)):
        replay = collect(model, env_id, seed, args.heldout_steps, random)
        sets[name] = [sample(replay) for _ in range(max(1, args.batches // 2))]
    scored = {}
    for name, batches in sets.items():
        report[name], scored[name] = score(model, batches, k)
        report[name]["actor_loss"] = actor_metrics(model, batches[0])
        print(name, {k_: v for k_, v in report[name].items()}, flush=True)
    report["probe"] = None if k is None else {
        test: probes(scored["replay"], scored[test], k) for test in ("heldout_policy",
                                                                      "heldout_random")
    }  # fmt: skip
    print("probe", report["probe"], flush=True)
    venv = DummyVecEnv([lambda: Monitor(gym.make(env_id))])
    venv.seed(30_003)
    env = {}
    for deterministic in (True, False):
        returns, _ = evaluate_policy(
            model, venv, n_eval_episodes=args.episodes, deterministic=deterministic,
            return_episode_rewards=True,
        )  # fmt: skip
        # An episode's return is (right - wrong) / (answers): the share right is (1 + G) / 2
        # (RepeatPrevious pays N - k answers, Autoencode one per card).
        env["deterministic" if deterministic else "sampled"] = {
            "mean_return": float(np.mean(returns)),
            "share_right": float((1 + np.mean(returns)) / 2),
        }
    report["env"] = env
    print("env", env, flush=True)
    harness.write_json(out / f"{args.key}.json", report)
    return report


def order(report: dict[str, Any]) -> tuple[bool, int, int]:
    """The baseline (most train_ratio) first, then by env steps, the sized fix last."""
    sized = report["key"].startswith("medium_sized")
    return (sized, -int(report["config"]["train_ratio"]), int(report["trained_env_steps"]))


def plot(reports: list[dict[str, Any]], path: pathlib.Path) -> None:
    """One group of bars per diagnosed model: the world model on its replay and held out, the
    probe, the world model's best action, the actor and the env."""
    plt = harness.pyplot()
    names = ["WM replay", "WM held-out", "probe", "WM best action", "actor", "env"]
    fig, ax = plt.subplots(figsize=(9, 3.8))
    width = 0.8 / max(1, len(reports))
    for i, r in enumerate(reports):
        k = r["k"]
        values = [
            r["replay"]["wm_reward_balanced"],
            r["heldout_policy"]["wm_reward_balanced"],
            r["probe"]["heldout_policy"][f"o_t-{k - 1}"]["all"],
            r["replay"]["wm_choice_correct"],
            r["heldout_policy"]["actor_correct"],
            r["env"]["deterministic"]["share_right"],
        ]
        ax.bar(np.arange(len(names)) + i * width, values, width, label=r["key"])
    ax.set_xticks(np.arange(len(names)) + 0.4 - width / 2, names, fontsize=8)
    ax.set(ylim=(0, 1.05), ylabel="accuracy / share right", title="cap_diagnosis")
    ax.legend(fontsize=7)
    harness.save_figure(fig, path)


def table(reports: list[dict[str, Any]]) -> str:
    """Markdown, one row per diagnosed model (the study README's table)."""
    rows = [
        "| run | env steps | train_ratio | updates | WM balanced: own replay / held-out (policy, "
        "random) | probe of the answer, held-out (best part) | WM's best action right | actor "
        "right (replay / held-out) | actor agrees with WM | entropy (nats) | advantage std | "
        "env share right (det. / sampled) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in reports:
        k = r["k"]
        probe = r["probe"]["heldout_policy"][f"o_t-{k - 1}"]
        best = max((v, n) for n, v in probe.items() if n != "all")
        own, pol, rnd = r["replay"], r["heldout_policy"], r["heldout_random"]
        rows.append(
            f"| {r['key']} | {r['trained_env_steps']:,} | {r['config']['train_ratio']:g} | "
            f"{r['train_steps']:,} | {own['wm_reward_balanced']:.3f} / "
            f"{pol['wm_reward_balanced']:.3f}, {rnd['wm_reward_balanced']:.3f} | "
            f"{probe['all']:.3f} ({best[1]} {best[0]:.3f}) | {own['wm_choice_correct']:.3f} | "
            f"{own['actor_correct']:.3f} / {pol['actor_correct']:.3f} | "
            f"{own['actor_agrees_wm']:.3f} | {own['entropy']:.2f} | "
            f"{own['actor_loss']['actor/advantage_std']:.4f} | "
            f"{r['env']['deterministic']['share_right']:.3f} / "
            f"{r['env']['sampled']['share_right']:.3f} |"
        )
    return "\n".join(rows)


def verdict(reports: list[dict[str, Any]]) -> str:
    """The study README's verdict, its numbers read from the reports (the first is the
    baseline; the others change one thing each)."""
    base, others = reports[0], reports[1:]
    k = base["k"]
    own, pol = base["replay"], base["heldout_policy"]
    probe = base["probe"]["heldout_policy"][f"o_t-{k - 1}"]["all"]
    text = (
        f"The cap is the world model's state, with the replay learnt by heart on top. At "
        f"{base['trained_env_steps']:,} env steps ({base['train_steps']:,} updates) the world "
        f"model predicts the reward's sign on its own replay with balanced accuracy "
        f"{own['wm_reward_balanced']:.3f}, but on fresh sequences of the same policy with "
        f"{pol['wm_reward_balanced']:.3f}: it has learnt its replayed episodes by heart. A "
        f"linear probe finds the card the actor must name (o_(t-{k - 1})) in the held-out "
        f"state {probe:.0%} of the time, and the actor names it {pol['actor_correct']:.0%} of "
        f"the time: the actor reads what the state holds. Asked counterfactually, the world "
        f"model's best action is the right one {own['wm_choice_correct']:.0%} of the time "
        f"(imagined reward {own['imagined_reward_right']:+.4f} for the right answer against "
        f"{own['imagined_reward_wrong']:+.4f} for a wrong one; the env pays ±1/(N-k)), so "
        f"imagination cannot teach the policy more."
    )
    for r in others:
        mine = r["replay"]
        if r["key"].startswith("medium_sized"):
            probe = r["probe"]["heldout_policy"][f"o_t-{k - 1}"]["all"]
            text += (
                f" The fix, the S3M sized for the task ({r['trained_env_steps']:,} env steps, "
                f"train_ratio {r['config']['train_ratio']:g}): held-out balanced accuracy "
                f"{r['heldout_random']['wm_reward_balanced']:.3f} on uniform actions, probe "
                f"{probe:.3f}, the world model's best action right "
                f"{mine['wm_choice_correct']:.3f}, the actor right "
                f"{r['heldout_policy']['actor_correct']:.3f}, the env's share right "
                f"{r['env']['deterministic']['share_right']:.3f}."
            )
            continue
        text += (
            f" With train_ratio {r['config']['train_ratio']:g} ({r['trained_env_steps']:,} env "
            f"steps for {r['train_steps']:,} updates) the replay score falls to "
            f"{mine['wm_reward_balanced']:.3f} and the env's share right moves from "
            f"{base['env']['deterministic']['share_right']:.2f} to "
            f"{r['env']['deterministic']['share_right']:.2f}, but the held-out accuracy stays "
            f"at {r['heldout_policy']['wm_reward_balanced']:.2f}."
        )
    return text


if __name__ == "__main__":
    main()
