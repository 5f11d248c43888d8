"""Floor-plan pictures of the factory rungs (``python -m sddc_gym.factory plot``; docs/factory.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..channel import rayleigh_outage
from .floor import FactoryFloor, cell_loss_db

#: Resolution of the committed PNGs (small files).
DPI = 80
_ROUTE_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple")


def cell_outage(floor: FactoryFloor) -> np.ndarray:
    """``out[y][x]``: outage at the highest power with one forklift in cell ``(x, y)`` and no other blocker.

    :param floor: the floor.
    """
    loss = np.array([[cell_loss_db(floor, (x, y)) for x in range(floor.width)] for y in range(floor.height)])
    psi = 10.0 ** (-loss.ravel() / 20.0)
    top = np.array([floor.power_levels[-1]])
    theta = rayleigh_outage(psi, top, floor.noise_power, floor.snr_threshold, floor.sigma)[:, 0]
    return theta.reshape(floor.height, floor.width)


def draw_floor(floor: FactoryFloor, title: str, path: str | Path) -> None:
    """Draw the floor: cells coloured by one-forklift outage at max power, routes, AP, arm, line of sight.

    Written atomically (temporary file, then rename).

    :param floor: the floor.
    :param title: figure title.
    :param path: destination PNG.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..files import atomic_write_bytes

    out = cell_outage(floor)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    im = ax.imshow(out, origin="lower", extent=(0, floor.width, 0, floor.height), cmap="Greys", vmin=0.0, vmax=max(float(out.max()), 0.05))
    fig.colorbar(im, ax=ax, fraction=0.035, pad=0.02, label="outage at max power, one forklift in the cell")
    ax.set_xticks(range(floor.width + 1))
    ax.set_yticks(range(floor.height + 1))
    ax.grid(color="0.75", linewidth=0.6)
    for k, route in enumerate(floor.routes):
        colour = _ROUTE_COLOURS[k % len(_ROUTE_COLOURS)]
        pts = np.array(route, dtype=float) + 0.5
        loop = np.vstack([pts, pts[:1]])
        ax.plot(loop[:, 0], loop[:, 1], "-", color=colour, linewidth=2, alpha=0.8)
        for i, (a, b) in enumerate(zip(loop[:-1], loop[1:])):
            ax.annotate("", xy=a + 0.6 * (b - a), xytext=a + 0.3 * (b - a), arrowprops={"arrowstyle": "->", "color": colour, "lw": 1.5})
            ax.text(a[0] - 0.3, a[1] + 0.2, str(i), color=colour, fontsize=7)
        ax.plot(pts[:, 0], pts[:, 1], "s", color=colour, markersize=7, label=f"forklift {k} ({len(route)} cells)")
    ax.plot([floor.ap[0], floor.arm[0]], [floor.ap[1], floor.arm[1]], "--", color="tab:red", linewidth=1.5, label="line of sight")
    ax.plot(*floor.ap, "^", color="tab:red", markersize=11, label="access point")
    ax.plot(*floor.arm, "*", color="gold", markeredgecolor="k", markersize=15, label="arm")
    ax.set_xlim(0, floor.width)
    ax.set_ylim(0, floor.height)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3, fontsize=7, frameon=False)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
