"""Reproduce the paper's Section VI ("Simulation Results") and write a report (entry point).

``python -m sddc_gym.experiments.paper [--quick] [--out results/paper/] [--docs [docs/paper-reproduction.md]]``

The work is split by item: :mod:`.item1_tracking` (Fig. 3a), :mod:`.item2_mati` (Fig. 3b),
:mod:`.item2b_disturbance` (Theorems 3.3/3.4), :mod:`.item3_bounds` (Fig. 4), :mod:`.item4_codesign`
(Fig. 5), :mod:`.item5_fading` (Fig. 6); each is data, plot, claims and body functions
(:class:`~.common.Item`). :mod:`.settings` holds the sizes, :mod:`.report` the markdown,
:mod:`.cli` the runner and the command line.
"""

from __future__ import annotations

from .cli import ITEM_KEYS, ITEMS, main, run
from .settings import Settings, full_settings, quick_settings

__all__ = ["ITEMS", "ITEM_KEYS", "Settings", "full_settings", "main", "quick_settings", "run"]

if __name__ == "__main__":
    raise SystemExit(main())
