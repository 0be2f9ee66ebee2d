"""``gripperd check-config``: ``--config FILE`` like every other subcommand, and what it prints."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from tests.daemon_harness import run_gripperd

pytestmark = pytest.mark.process

ROOT = Path(__file__).resolve().parent.parent


def _check(*args: str) -> subprocess.CompletedProcess[str]:
    return run_gripperd("check-config", *args, timeout_s=60)


def test_config_option_and_positional_file_describe_the_same() -> None:
    by_option = _check("--config", "config/sim.yaml")
    by_position = _check("config/sim.yaml")
    assert by_option.returncode == by_position.returncode == 0, by_option.stderr
    assert by_option.stdout == by_position.stdout
    assert by_option.stdout.startswith("config/sim.yaml: valid\n")


def test_the_file_given_twice_or_not_at_all_is_a_usage_error() -> None:
    for args in ((), ("--config", "config/sim.yaml", "config/vcan.yaml")):
        r = _check(*args)
        assert r.returncode == 2
        assert r.stderr.endswith("error: give the configuration file once: --config FILE\n")


def test_explicit_coil_gains_are_printed(tmp_path: Path) -> None:
    """It printed "coil gain error +-0 %" for explicit gains, which the seed does not draw."""
    cfg = tmp_path / "gains.yaml"
    cfg.write_text(
        "hal:\n  sim:\n    coil_gain_errors: [[1, 1.1, 0.9], [1, 1, 1], [0.8, 1.2, 1]]\n"
    )
    r = _check("--config", str(cfg))
    assert r.returncode == 0, r.stderr
    (sim,) = [line for line in r.stdout.splitlines() if line.strip().startswith("sim ")]
    assert "coil gains 1 1.1 0.9; 1 1 1; 0.8 1.2 1 (explicit, per finger)" in sim
    assert "gain error" not in sim


def test_drawn_coil_gains_are_printed_as_the_error_bound() -> None:
    r = _check("--config", "config/sim.yaml")
    assert "sim            seed 1, coil gain error +-30 %, lag 1 ms" in r.stdout
