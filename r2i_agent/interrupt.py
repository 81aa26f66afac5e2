"""Ctrl-C during ``learn()``: stop at the next env step or update boundary, keeping the model.

A jitted train step donates its input state, so a ``KeyboardInterrupt`` raised between the
step's return and the assignment of its result would leave the model holding deleted arrays.
:class:`DeferredInterrupt` holds the first SIGINT until the loop reaches a boundary
(:meth:`DeferredInterrupt.check`), where it raises ``KeyboardInterrupt`` with the model whole:
``predict``, ``save`` and a later ``learn(..., reset_num_timesteps=False)`` all work. A second
Ctrl-C raises at once, as Python's default does.
"""

from __future__ import annotations

import signal
import sys
import threading
from types import FrameType, TracebackType
from typing import Any


class DeferredInterrupt:
    """A context manager that defers SIGINT to :meth:`check`. Outside the main thread, or when
    the process has its own SIGINT handler, it changes nothing and :meth:`check` never raises
    (a foreign handler keeps its own behaviour)."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: Any = None
        self._installed = False

    def __enter__(self) -> DeferredInterrupt:
        if threading.current_thread() is threading.main_thread():
            previous = signal.getsignal(signal.SIGINT)
            if previous is signal.default_int_handler:
                self._previous = previous
                signal.signal(signal.SIGINT, self._handle)
                self._installed = True
        return self

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.requested:  # the second Ctrl-C: now
            raise KeyboardInterrupt
        self.requested = True
        print(
            "\nR2I: Ctrl-C: stopping at the next update (the model keeps what it learned); "
            "press Ctrl-C again to stop at once.",
            file=sys.stderr,
            flush=True,
        )

    def stop_requested(self) -> bool:
        """Whether a Ctrl-C arrived (for loops that end early at a boundary of their own)."""
        return self.requested

    def check(self) -> None:
        """Raise ``KeyboardInterrupt`` if a Ctrl-C arrived since entering."""
        if self.requested:
            raise KeyboardInterrupt

    def __exit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._previous)
            self._installed = False


def close_progress_bars(callback: Any) -> None:
    """Close SB3 progress bars in ``callback`` (a ``CallbackList`` is searched): ``learn``
    skips ``on_training_end`` when it raises, and a bar left open raises at interpreter exit
    from its ``__del__`` (``ImportError: sys.meta_path is None``)."""
    for inner in getattr(callback, "callbacks", ()):
        close_progress_bars(inner)
    bar = getattr(callback, "pbar", None)
    if bar is not None and hasattr(bar, "close"):
        bar.close()
