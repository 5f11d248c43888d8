"""SB3 PPO with two hooks: a pre-update step and an extra loss term per minibatch, on SB3's own ``train()``.

``ExtendedPPO.train`` runs :meth:`_before_update` once, then ``stable_baselines3.PPO.train``
unchanged, so an SB3 upgrade changes this class exactly as it changes PPO.

* :meth:`_before_update` needs no hook: it runs after the rollout (advantages computed) and before
  SB3's first minibatch, inside ``train()`` as before, so what it logs lands in the same dump.
* :meth:`_extra_loss` has no SB3 extension point: ``PPO.train`` builds the minibatch loss inline and
  offers no loss hook, callback or policy method through which a term that is not a function of
  ``evaluate_actions``' outputs could enter it. The smallest seam is the policy optimizer's
  ``zero_grad``, which ``PPO.train`` calls exactly once per minibatch, right before
  ``loss.backward()``, ``clip_grad_norm_`` and ``optimizer.step()``. During ``train()`` that call
  also backpropagates the extra term, so the gradient-norm clipping and the step see
  ``grad(loss) + grad(extra)``, the gradient of ``loss + extra``. Two gradients per parameter add the
  same in either order, so the weights are those of adding the term to the loss (checked
  bit for bit against the former copy of ``PPO.train`` on the shipped learners).

Not the same as that copy: SB3's ``train/loss`` excludes the extra term (logged as
``train/extra_loss``), and with ``target_kl`` set, the minibatch that stops the epoch no longer
evaluates the extra term (no shipped config sets ``target_kl``).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import torch as th
from stable_baselines3 import PPO


class ExtendedPPO(PPO):
    """PPO with :meth:`_before_update` and :meth:`_extra_loss` hooks (see module docstring)."""

    def _before_update(self) -> None:
        """Called once per rollout, before the policy epochs (default: nothing)."""

    def _extra_loss(self) -> th.Tensor | None:
        """A term added to every minibatch loss, inside the gradient clipping (default: none)."""
        return None

    def train(self) -> None:
        """:meth:`_before_update`, then SB3's ``PPO.train`` with :meth:`_extra_loss` in every minibatch."""
        self._before_update()
        extra_losses: list[float] = []
        with self._extra_loss_in_zero_grad(extra_losses):
            super().train()
        if extra_losses:
            self.logger.record("train/extra_loss", float(np.mean(extra_losses)))

    @contextmanager
    def _extra_loss_in_zero_grad(self, record: list[float]) -> Iterator[None]:
        """Make the policy optimizer's ``zero_grad`` also backpropagate :meth:`_extra_loss` (module docstring).

        :param record: receives the value of each extra term.
        """
        optimizer = self.policy.optimizer
        plain_zero_grad = optimizer.zero_grad

        def zero_grad_then_extra(set_to_none: bool = True) -> None:
            plain_zero_grad(set_to_none=set_to_none)
            extra = self._extra_loss()
            if extra is not None:
                record.append(float(extra.item()))
                extra.backward()

        optimizer.zero_grad = zero_grad_then_extra  # type: ignore[method-assign]  # an instance attribute, removed below
        try:
            yield
        finally:
            del optimizer.zero_grad
