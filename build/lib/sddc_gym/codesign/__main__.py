"""``python -m sddc_gym.codesign``: see :mod:`sddc_gym.codesign.cli`."""

import sys

from .cli import main

sys.exit(main())
