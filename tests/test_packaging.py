"""Packaging facts a user relies on: one version, typed packages, a changelog entry for it."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import baselines
import sddc_gym

ROOT = Path(__file__).resolve().parents[1]


def test_version_is_written_once_and_installed_from_there():
    # pyproject.toml reads the version from sddc_gym.__version__ (dynamic); the installed metadata must agree
    assert importlib.metadata.version("sddc-gym") == sddc_gym.__version__
    assert 'version = "' not in (ROOT / "pyproject.toml").read_text().split("[project]")[1].split("\n[")[0]


def test_packages_are_marked_typed():
    for pkg in (sddc_gym, baselines):
        assert (Path(pkg.__file__).parent / "py.typed").is_file(), pkg.__name__


def test_changelog_has_an_entry_for_the_version():
    text = (ROOT / "CHANGELOG.md").read_text()
    assert "## [Unreleased]" in text or f"## [{sddc_gym.__version__}]" in text
