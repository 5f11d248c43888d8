"""``ExtendedPPO`` runs SB3's own ``PPO.train``; its extra loss term enters every minibatch step."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch as th
from stable_baselines3 import PPO

from baselines.config.envs import make_instance, make_train_env
from baselines.learners.extended_ppo import ExtendedPPO
from baselines.learners.registry import folderless_logger

# one epoch, one minibatch (the whole rollout), plain SGD: one optimizer step per update
KW = dict(n_steps=16, batch_size=32, n_epochs=1, learning_rate=0.1, gamma=0.8, seed=0, device="cpu", max_grad_norm=1e9)
KW["policy_kwargs"] = dict(net_arch=[8, 8], optimizer_class=th.optim.SGD)


class _Weighted(ExtendedPPO):
    """Adds ``c * |W|^2`` of the action head's weight to every minibatch loss."""

    c = 0.5

    def _extra_loss(self) -> th.Tensor:
        return self.c * (self.policy.action_net.weight**2).sum()


def _trained(cls: type[PPO]) -> tuple[PPO, th.Tensor]:
    inst = make_instance(T=0.05, profile="paper")
    model = cls("MlpPolicy", make_train_env(inst, 2, "forklift", seed=0), **KW)
    model.set_logger(folderless_logger())  # no empty /tmp/SB3-<time> folder
    before = model.policy.action_net.weight.detach().clone()
    model.learn(32)  # one rollout of 2 x 16 steps, one update
    return model, before


def test_without_extra_loss_it_is_sb3_ppo() -> None:
    plain, _ = _trained(PPO)
    ext, _ = _trained(ExtendedPPO)
    for (name, a), b in zip(plain.policy.state_dict().items(), ext.policy.state_dict().values(), strict=True):
        assert th.equal(a, b), name


def test_extra_loss_gradient_enters_the_step_and_the_hook_is_removed() -> None:
    plain, w0 = _trained(ExtendedPPO)
    ext, w0_ext = _trained(_Weighted)
    assert th.equal(w0, w0_ext)
    # SGD: w1 = w0 - lr (g_loss + g_extra), and g_extra = 2 c w0 at the one step
    delta = ext.policy.action_net.weight.detach() - plain.policy.action_net.weight.detach()
    assert th.allclose(delta, -KW["learning_rate"] * 2 * _Weighted.c * w0, atol=1e-6)
    assert "zero_grad" not in vars(ext.policy.optimizer)  # the per-train() seam does not outlive train()
