"""``render_mode="human"`` (pygame, optional extra ``human``) and ``"rgb_array"``."""

from __future__ import annotations

import os
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import DependencyNotInstalled

import sddc_gym  # noqa: F401  (registers the envs)
from sddc_gym.envs import ArmForkliftEnv

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


def test_human_without_pygame_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pygame", None)  # import pygame -> ImportError
    with pytest.raises(DependencyNotInstalled, match=r"sddc-gym\[human\]") as exc:
        ArmForkliftEnv(render_mode="human", profile="paper")
    assert "render_mode" in str(exc.value)
    with pytest.raises(DependencyNotInstalled, match=r"sddc-gym\[human\]"):
        gym.make("SDDC-ArmForklift-v0", render_mode="human")


def test_human_mode_draws_a_window() -> None:
    pygame = pytest.importorskip("pygame")
    env = gym.make("SDDC-ArmForklift-Paper-v0", render_mode="human")
    assert "human" in env.metadata["render_modes"]
    assert not isinstance(env, gym.wrappers.HumanRendering)  # native, not gym's fallback wrapper
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.array([1, 1]))
    assert env.render() is None
    surface = pygame.display.get_surface()
    assert surface is not None and surface.get_size() == (480, 360)
    pixels = pygame.surfarray.array3d(surface)
    assert pixels.std() > 0  # something was drawn
    env.close()
    assert not pygame.display.get_init()


def test_rgb_array_unchanged() -> None:
    env = ArmForkliftEnv(render_mode="rgb_array", profile="paper")
    env.reset(seed=0)
    env.step(np.array([0, 1]))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (360, 480, 3)
