"""Argument helpers of the studies: name lists, seeds, the grid studies' options and modes."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from typing import TypeVar

T = TypeVar("T")


class PlanError(ValueError):
    """A run plan that cannot be carried out as asked (unknown task or agent, bad budget)."""


def select(
    kind: str, items: list[T], names: Sequence[str] | None, name: Callable[[T], str]
) -> list[T]:
    """The ``items`` whose ``name`` is in ``names`` (all of them if ``names`` is None), in order.

    Raises :class:`PlanError` naming the unknown ones and the choices.
    """
    if names is None:
        return items
    known = [name(item) for item in items]
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise PlanError(f"unknown {kind} name(s) {unknown or list(names)}; this mode has: "
                         f"{', '.join(known)}.")  # fmt: skip
    return [item for item in items if name(item) in names]


def comma_list(text: str) -> list[str]:
    """``"a,b"`` -> ``["a", "b"]`` (an argparse type)."""
    return [part.strip() for part in text.split(",") if part.strip()]


def seed_arg(text: str) -> int | list[int]:
    """``--seeds``: ``"3"`` is a count (seeds 0, 1, 2); ``"1,2"`` names the seeds, and ``"2,"``
    names seed 2 alone."""
    try:
        return [int(s) for s in text.split(",") if s] if "," in text else int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--seeds takes a count or a list like 1,2, not {text!r}"
        ) from None


def add_mode_flags(
    parser: argparse.ArgumentParser, flags: Sequence[tuple[str, str]], exclusive: bool
) -> None:
    """One ``--<mode>`` switch per ``(mode, help)`` of ``flags``, mutually exclusive or not."""
    group = parser.add_mutually_exclusive_group() if exclusive else parser
    for mode, text in flags:
        group.add_argument(f"--{mode}", action="store_true", help=text)


def chosen_mode(args: argparse.Namespace, flags: Sequence[tuple[str, str]], default: str) -> str:
    """The first mode of ``flags`` whose switch is on, else ``default``."""
    return next((mode for mode, _ in flags if getattr(args, mode)), default)


def add_run_arguments(parser: argparse.ArgumentParser, train_ratio_default: str) -> None:
    """Add ``--out``, ``--steps``, ``--seeds``, ``--r2i-train-ratio``, ``--tasks``,
    ``--agents`` and ``--merge`` (the grid studies)."""
    parser.add_argument("--out", default=None, help="default: benchmarks/results/<study>")
    parser.add_argument("--steps", type=int, default=None, help="env-step budget per run")
    help = "K: seeds 0 .. K-1; or a comma-separated list of seeds, such as 1,2 (or 2, alone)"
    parser.add_argument("--seeds", type=seed_arg, default=None, help=help)
    help = f"R2I replayed steps per env step ({train_ratio_default})"
    parser.add_argument("--r2i-train-ratio", type=float, default=None, help=help)
    only = "comma-separated {} names: run only these of the mode's {}s"
    parser.add_argument("--tasks", type=comma_list, help=only.format("task", "task"))
    parser.add_argument("--agents", type=comma_list, help=only.format("agent", "agent"))
    merge = "instead of running, combine earlier runs of one plan (other tasks or seeds)"
    parser.add_argument("--merge", nargs="+", metavar="JSON", help=merge)


def add_checkpoint_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--eval-every`` and ``--checkpoint-dir`` (the grid studies of long runs)."""
    parser.add_argument("--eval-every", type=int, default=None, help="env steps between evals")
    parser.add_argument(
        "--checkpoint-dir", default=None,
        help="save each R2I run's model and replay after every evaluation, and resume from them",
    )  # fmt: skip
