"""Exit status of the real ``gripperd`` command: 78 (EX_CONFIG) for a file that cannot run,
2 for a usage error, and a systemd unit that does not restart a bad configuration.

A configuration error exited 2, like a usage error, and the unit restarted it five times
(issue 10); ``python -m gripperd`` failed.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from hal.hot_path import HOT_PATH

ROOT = Path(__file__).resolve().parent.parent
EX_CONFIG = 78
EX_USAGE = 2
BAD = "control:\n  c_per_s: -1\n"


def _gripperd(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gripperd", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
        check=False,
    )


@pytest.mark.process
def test_python_dash_m_gripperd_is_the_gripperd_command() -> None:
    r = _gripperd("--version")
    assert r.returncode == 0
    assert r.stdout.strip() == f"gripperd 0.1.0, hot path {HOT_PATH.describe()}"


@pytest.mark.parametrize(
    "args",
    [
        ("check-config", "--config", "{bad}"),
        ("check-config", "{bad}"),
        ("run", "--config", "{bad}", "--duration", "1"),
        (
            "simulate",
            "--config",
            "{bad}",
            "--scenario",
            "config/scenarios/step.yaml",
            "--out",
            "{out}",
        ),
        ("latency-test", "--config", "{bad}", "--seconds", "1"),
        ("node", "--config", "{bad}", "--duration", "1"),
    ],
)
@pytest.mark.process
def test_every_command_that_reads_a_file_exits_78_on_a_bad_one(
    tmp_path: Path, args: tuple[str, ...]
) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(BAD)
    r = _gripperd(*(a.format(bad=bad, out=tmp_path / "out") for a in args))
    assert r.returncode == EX_CONFIG, r.stderr
    assert r.stderr == f"{bad}:2: control.c_per_s: must be > 0, got -1\n"


@pytest.mark.process
def test_a_bad_scenario_exits_78(tmp_path: Path) -> None:
    bad = tmp_path / "scenario.yaml"
    bad.write_text("duration_s: -1\n")
    for command in ("simulate", "run"):
        extra = ["--out", str(tmp_path / "out")] if command == "simulate" else ["--duration", "1"]
        r = _gripperd(command, "--config", "config/sim.yaml", "--scenario", str(bad), *extra)
        assert r.returncode == EX_CONFIG, r.stderr
        assert r.stderr.startswith(f"{bad}:1: duration_s: must be > 0, got -1")


@pytest.mark.process
def test_an_unreadable_file_is_a_configuration_error(tmp_path: Path) -> None:
    r = _gripperd("check-config", "--config", str(tmp_path / "missing.yaml"))
    assert r.returncode == EX_CONFIG
    assert r.stderr == f"{tmp_path / 'missing.yaml'}: cannot read: No such file or directory\n"


@pytest.mark.parametrize(
    "args",
    [
        ("run", "--config", "config/sim.yaml", "--duration", "-1"),
        ("run", "--no-such-option"),
        ("check-config",),
        ("check-config", "--config", "config/sim.yaml", "config/sim.yaml"),
    ],
)
@pytest.mark.process
def test_usage_errors_exit_2(args: tuple[str, ...]) -> None:
    r = _gripperd(*args)
    assert r.returncode == EX_USAGE, r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.process
def test_help_documents_the_exit_status() -> None:
    r = _gripperd("--help")
    assert r.returncode == 0
    assert "exit status:" in r.stdout
    assert "78  configuration or scenario file that cannot run (EX_CONFIG" in r.stdout
    assert "2   usage error" in r.stdout


def test_the_unit_does_not_restart_a_bad_configuration() -> None:
    from tests.test_systemd import UNIT, _one, _settings  # noqa: PLC0415 - its parser

    settings = _settings(UNIT)
    assert _one(settings, "Service.RestartPreventExitStatus").split() == [str(EX_CONFIG)]
    assert _one(settings, "Service.Restart") == "on-failure"
