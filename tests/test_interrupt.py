"""Ctrl-C during ``learn()`` (issue 30, item 3): it stops within seconds at the next boundary,
the model is whole (predict, save, learn on), and the interpreter exits without a traceback
from an open progress bar."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading

import pytest

from r2i_agent.interrupt import DeferredInterrupt

SCRIPT = textwrap.dedent(
    """
    import os, signal, threading, time
    import numpy as np
    from stable_baselines3.common.callbacks import BaseCallback
    from r2i_agent import R2I

    class CtrlC(BaseCallback):
        # After the prefill, a timer sends SIGINT while the loop trains and acts.
        def _on_step(self):
            if self.num_timesteps == 160:
                threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT)).start()
                self.model.sent_at = time.perf_counter() + 0.5
            return True

    small = dict(units=32, deter=32, state_size=16, n_layers=1, stoch=4, classes=4,
                 encoder_units=32, decoder_units=32, head_units=32, actor_units=32)
    model = R2I("MemoryLength-10", preset="cpu", seed=0, batch_size=2, batch_length=16,
                learning_starts=64, train_ratio=32, verbose=0, **small)
    try:
        model.learn(1_000_000, callback=CtrlC(), progress_bar=True)
    except KeyboardInterrupt:
        waited = time.perf_counter() - model.sent_at
        print(f"STOPPED {waited:.2f} {model.num_timesteps}", flush=True)
    steps = model.num_timesteps
    obs = model.env.reset()
    action, state = model.predict(obs, episode_start=np.ones(1, bool))
    model.save(os.environ["OUT"])
    model.learn(16, reset_num_timesteps=False)
    assert model.num_timesteps >= steps + 16, (steps, model.num_timesteps)
    print("WHOLE", flush=True)
    """
)


def test_ctrl_c_stops_learn_promptly_with_the_model_whole(tmp_path) -> None:
    env = {**os.environ, "OUT": str(tmp_path / "model.zip"), "JAX_PLATFORMS": "cpu"}
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=600, env=env
    )
    assert done.returncode == 0, done.stderr[-3000:]
    stopped = [line for line in done.stdout.splitlines() if line.startswith("STOPPED")]
    assert stopped, done.stdout[-2000:] + done.stderr[-3000:]
    waited, steps = float(stopped[0].split()[1]), int(stopped[0].split()[2])
    assert waited < 5.0 and 160 <= steps < 1_000_000
    assert "WHOLE" in done.stdout
    assert (tmp_path / "model.zip").exists()
    # No traceback at interpreter exit (the progress bar is closed on the way out).
    for text in ("Traceback", "Exception ignored", "sys.meta_path is None"):
        assert text not in done.stderr, done.stderr[-3000:]
    assert "stopping at the next update" in done.stderr


def test_deferred_interrupt_holds_the_first_sigint_and_raises_at_check() -> None:
    with DeferredInterrupt() as interrupt:
        os.kill(os.getpid(), signal.SIGINT)
        assert interrupt.stop_requested()
        with pytest.raises(KeyboardInterrupt):
            interrupt.check()
        with pytest.raises(KeyboardInterrupt):  # the second one raises at once
            os.kill(os.getpid(), signal.SIGINT)
            signal.getsignal(signal.SIGINT)  # (a bytecode boundary for the handler to run)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_deferred_interrupt_changes_nothing_off_the_main_thread() -> None:
    seen = []

    def body() -> None:
        with DeferredInterrupt() as interrupt:
            seen.append(interrupt.stop_requested())
            interrupt.check()

    thread = threading.Thread(target=body)
    thread.start()
    thread.join()
    assert seen == [False]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
