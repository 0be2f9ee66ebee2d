"""``gripperd run`` when something unforeseen breaks: coils off, a clear event, exit 1.

Each case runs the real entry point in a process of its own (``gripperd run`` forks its
control process, which a test process with threads must not do), with a backend that
fails on cue: the HAL seam, patched in by a small driver script.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import pytest
import yaml

from tests.daemon_harness import ROOT, daemon_config

pytestmark = pytest.mark.process

_DRIVER = textwrap.dedent(
    """
    import json, sys
    from gripperd import compose
    from gripperd.commands.main import main
    from hal.sim.backend import SimBackend

    class BrokenBackend(SimBackend):
        written = []

        def _read(self, out, timeout_s):
            self.reads = getattr(self, "reads", 0) + 1
            if self.reads > 200:
                raise ZeroDivisionError("a bug in the backend")
            return super()._read(out, timeout_s)

        def _write(self, command):
            BrokenBackend.written.append(list(command.coil))
            super()._write(command)

    def create(config):
        return BrokenBackend(config.finger, config.control.rate_hz, config.hal.sim)

    compose.backend = create
    code = main(sys.argv[1:])
    with open(sys.argv[-1] + ".written.json", "w") as fh:
        json.dump(BrokenBackend.written, fh)
    sys.exit(code)
    """
)


def _run(tmp_path: Path, *args: str) -> tuple[int, list[dict[str, Any]], Path]:
    config = daemon_config(tmp_path, daemon={"start_enabled": True})
    path = tmp_path / "gripperd.yaml"
    path.write_text(yaml.safe_dump(config))
    driver = tmp_path / "driver.py"
    driver.write_text(_DRIVER)
    marker = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, str(driver), "run", "--config", str(path), *args, str(marker)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        check=False,
    )
    events = [json.loads(x) for x in proc.stderr.splitlines() if x.startswith("{")]
    return proc.returncode, events, Path(config["control_socket"]["path"])


def test_an_exception_in_the_loop_leaves_the_coils_off_and_exits_1(tmp_path: Path) -> None:
    scenario = tmp_path / "step.yaml"
    scenario.write_text(
        "duration_s: 2\nmode: closed_loop\nevents:\n  - {t_s: 0.0, finger: all, alpha_deg: 25}\n"
    )
    code, events, socket_path = _run(
        tmp_path, "--duration", "5", "--scenario", str(scenario), "--trace"
    )
    assert code == 1, events
    names = [e["event"] for e in events]
    assert "loop_exception" in names
    failure = events[names.index("loop_exception")]
    assert "ZeroDivisionError" in failure["error"]
    assert failure["coils"] == "off"
    assert names[-1] == "stopped"
    written = json.loads((tmp_path / "run.written.json").read_text())
    assert any(any(c) for c in written)  # the coils were firing before the bug
    assert written[-1] == [0, 0, 0]  # and the last command switched them off
    assert not socket_path.exists()  # the control process removed its socket
