"""Callbacks and signal handling of a training run: the progress bar and the SIGINT flag (:mod:`baselines.jobs.training`)."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from stable_baselines3.common.callbacks import BaseCallback
from tqdm.auto import tqdm


class TqdmCallback(BaseCallback):
    """A tqdm progress bar over timesteps (positionable, so parallel runs do not collide).

    :param total: total timesteps.
    :param desc: bar label.
    :param position: bar line.
    :param disable: hide the bar.
    """

    def __init__(self, total: int, desc: str, position: int = 0, disable: bool = False) -> None:
        super().__init__()
        self.total, self.desc, self.position, self.disable = total, desc, position, disable
        self.bar: tqdm | None = None

    def _on_training_start(self) -> None:
        self.bar = tqdm(
            total=self.total,
            desc=self.desc,
            position=self.position,
            leave=True,
            disable=self.disable,
            unit="step",
            dynamic_ncols=True,
            mininterval=2.0,
        )

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


@contextmanager
def sigint_sets(flag: threading.Event) -> Iterator[None]:
    """While inside, SIGINT sets ``flag`` instead of raising ``KeyboardInterrupt``.

    A ``KeyboardInterrupt`` raised at an arbitrary bytecode can land in a destructor, where Python
    swallows it and training runs on; a flag checked at step boundaries cannot be lost and never
    interrupts a checkpoint mid-write. Off the main thread (no handler can be installed there) the
    default behaviour is kept.

    :param flag: the event to set.
    """
    try:
        previous = signal.signal(signal.SIGINT, lambda signum, frame: flag.set())
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
