"""``python -m sddc_gym.certificate.validated`` (:func:`.cli.main`)."""

from __future__ import annotations

from .cli import main

raise SystemExit(main())
