"""``rgb_array`` frames of the arm-forklift env with matplotlib's Agg canvas (no display needed), and the
pygame window of ``render_mode="human"`` (optional extra ``human``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.error import DependencyNotInstalled
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ..arm import reference
from .config import EnvConfig

#: Frame size in pixels (width, height).
FRAME_SIZE = (480, 360)


def render_frame(cfg: EnvConfig, t: float, q: np.ndarray, x: np.ndarray, state: int, level: int, delivered: bool, age: int) -> np.ndarray:
    """Draw one frame.

    Left: the arm (solid) and its reference pose ``q_d(t)`` (dashed), in link-length units;
    right: the forklift's regions (state 0 good channel, the last state shaded as shadow), the
    forklift as a box in its current region, the power level of the last packet and its fate.

    :param t: current time (s).
    :param q: joint angles ``(2,)``.
    :param x: tracking error ``(4,)``.
    :param state: forklift state.
    :param level: power level of the last packet (``-1``: none sent yet).
    :param delivered: fate of the last packet.
    :param age: intervals since the held measurement was taken.
    :return: ``uint8`` array ``(H, W, 3)``.
    """
    w_px, h_px = FRAME_SIZE
    fig = Figure(figsize=(w_px / 80, h_px / 80), dpi=80)
    canvas = FigureCanvasAgg(fig)
    ax_arm = fig.add_axes((0.02, 0.1, 0.56, 0.8))
    ax_fk = fig.add_axes((0.62, 0.1, 0.36, 0.8))
    p = cfg.arm
    reach = p.a1 + p.a2

    def pose(qq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        qq = np.nan_to_num(np.asarray(qq, dtype=float))
        x1, y1 = p.a1 * np.cos(qq[0]), p.a1 * np.sin(qq[0])
        x2, y2 = x1 + p.a2 * np.cos(qq[0] + qq[1]), y1 + p.a2 * np.sin(qq[0] + qq[1])
        return np.array([0.0, x1, x2]), np.array([0.0, y1, y2])

    q_ref, _, _ = reference(t, p)
    rx, ry = pose(q_ref)
    ax_arm.plot(rx, ry, "--", color="0.6", lw=2, label="reference")
    ax, ay = pose(q)
    err = float(np.max(np.abs(np.nan_to_num(x, nan=np.inf))))
    safe = err <= cfg.r_safe
    ax_arm.plot(ax, ay, "-o", color="tab:blue" if safe else "tab:red", lw=3, label="arm")
    # The arm works around the horizontal (|q| ~ 0.1 rad): frame its reach, with a margin for the tip.
    ax_arm.set_xlim(-0.1 * reach, 1.1 * reach)
    ax_arm.set_ylim(-0.6 * reach, 0.6 * reach)
    ax_arm.set_aspect("equal")
    ax_arm.set_xticks([])
    ax_arm.set_yticks([])
    ax_arm.legend(loc="lower left", fontsize=7)
    ax_arm.set_title(f"t = {t:.2f} s   |x|inf = {err:.3g} ({'safe' if safe else 'UNSAFE'})", fontsize=8)

    n = cfg.n_states
    for s in range(n):
        shade = "0.75" if s == n - 1 and n > 1 else "white"
        ax_fk.add_patch(Rectangle((s, 0), 1, 1, facecolor=shade, edgecolor="k"))
        ax_fk.text(s + 0.5, 0.92, "shadow" if (s == n - 1 and n > 1) else f"s{s + 1}", ha="center", fontsize=7)
    ax_fk.add_patch(Rectangle((state + 0.25, 0.1), 0.5, 0.25, facecolor="tab:orange", edgecolor="k"))
    ax_fk.text(state + 0.5, 0.4, "forklift", ha="center", fontsize=7)
    n_levels = cfg.n_levels
    if level >= 0:
        frac = (level + 1) / n_levels
        ax_fk.add_patch(Rectangle((0.05, 0.55), 0.15, 0.3 * frac, facecolor="tab:green", edgecolor="k"))
        fate = "delivered" if delivered else "LOST"
        ax_fk.text(0.25, 0.6, f"power l={level}\npacket {fate}\nage {age}", fontsize=7, color="k" if delivered else "tab:red")
    ax_fk.set_xlim(0, n)
    ax_fk.set_ylim(0, 1)
    ax_fk.set_xticks([])
    ax_fk.set_yticks([])
    canvas.draw()
    frame = np.asarray(canvas.buffer_rgba())[:, :, :3].copy()
    return frame


#: The optional extra that brings pygame (``render_mode="human"``).
HUMAN_EXTRA_HINT = 'render_mode="human" needs pygame: pip install "sddc-gym[human]" (or pip install "pygame>=2.5")'


def require_pygame() -> Any:
    """Import pygame for ``render_mode="human"``, or raise one ``DependencyNotInstalled`` naming the extra."""
    try:
        import pygame
    except ImportError as exc:
        raise DependencyNotInstalled(f"{HUMAN_EXTRA_HINT} ({exc})") from None
    return pygame


class HumanWindow:
    """A pygame window showing the ``rgb_array`` frames (``render_mode="human"``), opened on first use.

    :param fps: frames per second the window is paced at (``metadata["render_fps"]``).
    """

    def __init__(self, fps: float) -> None:
        self.pygame = require_pygame()
        self.fps = fps
        self.window: Any = None
        self.clock: Any = None

    def show(self, frame: np.ndarray) -> None:
        """Blit one ``(H, W, 3)`` frame, pump the event queue and keep the pace."""
        pg = self.pygame
        if self.window is None:
            pg.init()
            pg.display.init()
            pg.display.set_caption("SDDC-ArmForklift")
            self.window = pg.display.set_mode((frame.shape[1], frame.shape[0]))
            self.clock = pg.time.Clock()
        surface = pg.surfarray.make_surface(np.transpose(frame, (1, 0, 2)))
        self.window.blit(surface, (0, 0))
        pg.event.pump()
        pg.display.flip()
        self.clock.tick(self.fps)

    def close(self) -> None:
        """Close the window (if it was opened)."""
        if self.window is not None:
            self.pygame.display.quit()
            self.pygame.quit()
            self.window = None
