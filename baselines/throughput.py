"""Counting a learner's optimizer steps, the one measure of "updates" every learner shares.

The learners update different networks at different cadences: PPO runs epochs of minibatches
over a rollout, SAC one gradient step per env step, the adversarial learners add discriminator
steps, OPOLO an inverse model, DIFO a diffusion model, BC only batches. What they all do is call
``torch.optim.Optimizer.step``. :class:`OptimizerStepCounter` counts those calls, over every
optimizer in the process, while it is active, so ``count / env_steps`` and ``count / seconds``
compare learners on one scale.

Example:
    >>> with OptimizerStepCounter() as counter:   # doctest: +SKIP
    ...     learner.learn(50_000)
    >>> counter.count                               # doctest: +SKIP
    98304
"""

from __future__ import annotations

from typing import Any

from torch.optim.optimizer import register_optimizer_step_post_hook


class OptimizerStepCounter:
    """Counts ``torch.optim`` optimizer steps taken while it is entered (a context manager).

    It registers a global post-step hook, so it counts every optimizer of the process (run one
    learner at a time in it). Entering twice goes on counting from where it was; the hook is
    removed on exit, exceptions included. Counting reads nothing and changes nothing, so
    training is the same bit for bit.

    Args:
        start: the count to go on from (a resumed run's earlier steps).
    """

    def __init__(self, start: int = 0) -> None:
        self.count = int(start)
        self._handle: Any = None

    def _hook(self, optimizer: Any, args: Any, kwargs: Any) -> None:
        self.count += 1

    def __enter__(self) -> OptimizerStepCounter:
        if self._handle is None:
            self._handle = register_optimizer_step_post_hook(self._hook)
        return self

    def __exit__(self, *exc_info: Any) -> None:
        if self._handle is not None:
            self._handle.remove()
            self._handle = None
