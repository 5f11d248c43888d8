"""``python -m sddc_gym.factory``: see :mod:`sddc_gym.factory.cli`."""

import sys

from .cli import main

sys.exit(main())
