"""Lagrange multiplier of OmniSafe's PPOLag (``omnisafe/common/lagrange.py``), re-implemented.

Rule: the multiplier ``lambda`` is a torch parameter updated by one optimizer step
(Adam by default, ``lr = lambda_lr``) on the loss ``-lambda * (Jc - cost_limit)``,
i.e. gradient *ascent* on ``lambda (Jc - cost_limit)``, then clamped to
``[0, lagrangian_upper_bound]``. ``Jc`` is the measured mean episode cost.
OmniSafe defaults: ``cost_limit = 25``, ``lagrangian_multiplier_init = 0.001``,
``lambda_lr = 0.035``, ``lambda_optimizer = "Adam"``, no upper bound.
"""

from __future__ import annotations

import torch


class Lagrange:
    """Dual variable of one expected-cost constraint ``Jc <= cost_limit``.

    :param cost_limit: the constraint's right-hand side (per episode).
    :param lagrangian_multiplier_init: initial ``lambda`` (floored at 1e-5 as in OmniSafe).
    :param lambda_lr: learning rate of the multiplier's optimizer.
    :param lambda_optimizer: name of a ``torch.optim`` optimizer.
    :param lagrangian_upper_bound: optional upper clamp (``None``: unbounded).
    """

    def __init__(
        self,
        cost_limit: float = 25.0,
        lagrangian_multiplier_init: float = 0.001,
        lambda_lr: float = 0.035,
        lambda_optimizer: str = "Adam",
        lagrangian_upper_bound: float | None = None,
    ) -> None:
        if not hasattr(torch.optim, lambda_optimizer):
            raise ValueError(f"lambda_optimizer: {lambda_optimizer!r} is not a torch.optim optimizer")
        self.cost_limit = float(cost_limit)
        self.lambda_lr = float(lambda_lr)
        self.upper_bound = None if lagrangian_upper_bound is None else float(lagrangian_upper_bound)
        init = max(float(lagrangian_multiplier_init), 1e-5)
        self.multiplier = torch.nn.Parameter(torch.as_tensor(init, dtype=torch.float32), requires_grad=True)
        self.optimizer = getattr(torch.optim, lambda_optimizer)([self.multiplier], lr=self.lambda_lr)

    @property
    def value(self) -> float:
        """Current ``lambda``."""
        return float(self.multiplier.detach())

    def update(self, mean_episode_cost: float) -> float:
        """One multiplier step from the measured ``Jc``; returns the new ``lambda``.

        :param mean_episode_cost: ``Jc``, the mean (undiscounted) episode cost.
        """
        self.optimizer.zero_grad()
        loss = -self.multiplier * (float(mean_episode_cost) - self.cost_limit)
        loss.backward()
        self.optimizer.step()
        self.multiplier.data.clamp_(0.0, self.upper_bound)
        return self.value
