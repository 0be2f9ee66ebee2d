"""``gripperd run`` when something unforeseen breaks: coils off, a clear event, exit 1.

In process, with a backend that fails on cue (the HAL seam), through the real CLI entry.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
import structlog
import yaml

from gripperd.cli import run as run_module
from gripperd.cli.main import main
from gripperd.config.schema import GripperdConfig
from hal.base import Backend, CoilCommand, Measurement
from hal.sim.backend import SimBackend
from tests.daemon_harness import e2e_config


class BrokenBackend(SimBackend):
    """The simulated gripper, whose code has a bug that shows after ``fail_after`` reads."""

    fail_after = 200

    def __init__(self, config: GripperdConfig) -> None:
        super().__init__(config.finger, config.control.rate_hz, config.hal.sim)
        self.reads = 0
        self.written: list[list[int]] = []

    def _read(self, out: Measurement, timeout_s: float) -> bool:
        self.reads += 1
        if self.reads > self.fail_after:
            raise ZeroDivisionError("a bug in the backend")
        return super()._read(out, timeout_s)

    def _write(self, command: CoilCommand) -> None:
        self.written.append(list(command.coil))
        super()._write(command)


@pytest.fixture(autouse=True)
def _reset_structlog() -> Iterator[None]:
    yield
    structlog.reset_defaults()


def test_an_exception_in_the_loop_leaves_the_coils_off_and_exits_1(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    backends: list[BrokenBackend] = []

    def create(config: GripperdConfig) -> Backend:
        backends.append(BrokenBackend(config))
        return backends[-1]

    monkeypatch.setattr(run_module, "create_backend", create)
    config = e2e_config(tmp_path, daemon={"start_enabled": True})
    path = tmp_path / "gripperd.yaml"
    path.write_text(yaml.safe_dump(config))
    scenario = tmp_path / "step.yaml"
    scenario.write_text(
        "duration_s: 2\nmode: closed_loop\nevents:\n  - {t_s: 0.0, finger: all, alpha_deg: 25}\n"
    )
    code = main(["run", "--config", str(path), "--duration", "5", "--scenario", str(scenario)])
    assert code == 1
    events = [json.loads(x) for x in capsys.readouterr().err.splitlines() if x.startswith("{")]
    names = [e["event"] for e in events]
    assert "loop_exception" in names
    failure = events[names.index("loop_exception")]
    assert "ZeroDivisionError" in failure["error"]
    assert failure["coils"] == "off"
    assert names[-1] == "stopped"
    backend = backends[0]
    assert any(any(c) for c in backend.written)  # the coils were firing before the bug
    assert backend.written[-1] == [0, 0, 0]  # and the last command switched them off
    assert not backend.is_open
    assert not Path(config["control_socket"]["path"]).exists()
