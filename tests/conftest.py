"""Shared test configuration: headless plotting and a CLI runner."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture
def cli_runner():  # type: ignore[no-untyped-def]
    """A click CliRunner with separate stderr (click >= 8.2 keeps it apart)."""
    from click.testing import CliRunner

    return CliRunner()
