"""Shared fixtures: the repository root and the shipped configuration."""

from __future__ import annotations

from pathlib import Path

import pytest

from gripperd.schema import GripperdConfig, load_config

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def sim_config() -> GripperdConfig:
    """config/sim.yaml: 2 kHz, tilt, LVDT noise and coil gain errors of +-30 %."""
    return load_config(ROOT / "config" / "sim.yaml")
