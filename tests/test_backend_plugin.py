"""A backend another package registers under the ``gripperd.backends`` entry point gets its
own section ``hal.<name>:``, validated by the same loader with file:line:key errors, and
the daemon runs it.  The package is a real distribution on ``PYTHONPATH`` (a dist-info
with an ``entry_points.txt``), seen by real ``gripperd`` processes.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.process

PLUGIN = '''
"""A gripper at rest, from another package."""
from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

from hal.backend import Backend, BackendContext
from hal.keys import param
from hal.types import CoilCommand, Measurement


@dataclasses.dataclass(frozen=True, slots=True)
class RestConfig:
    offset_m: float = param(0.0, doc="What every LVDT reads", unit="m", ge=-0.01, le=0.01)
    report: str = param("", doc="Where open() writes what it was given")


class RestBackend(Backend):
    name = "rest"
    config_class = RestConfig

    def __init__(self, section: RestConfig, context: BackendContext) -> None:
        super().__init__(context.read_timeout_s)
        self.section = section
        self.rate_hz = context.rate_hz
        self.seq = 0
        self.writes = 0

    @classmethod
    def create(cls, section: Any, context: BackendContext) -> Backend:
        return cls(section, context)

    def _open(self) -> None:
        Path(self.section.report).write_text(
            json.dumps({"offset_m": self.section.offset_m, "rate_hz": self.rate_hz})
        )

    def _read(self, out: Measurement, timeout_s: float) -> bool:
        for i in range(len(out.lvdt_m)):
            out.lvdt_m[i] = self.section.offset_m
        self.seq += 1
        out.seq = self.seq
        out.t_s = time.monotonic()
        return True

    def _write(self, command: CoilCommand) -> None:
        self.writes += 1

    def _close(self) -> None:
        data = json.loads(Path(self.section.report).read_text())
        data["writes"] = self.writes
        Path(self.section.report).write_text(json.dumps(data))
'''


@pytest.fixture
def site(tmp_path: Path) -> Path:
    """A directory holding the distribution ``rest-backend`` and its module."""
    root = tmp_path / "site"
    dist = root / "rest_backend-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: rest-backend\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[gripperd.backends]\nrest = rest_backend:RestBackend\n")
    (root / "rest_backend.py").write_text(PLUGIN)
    return root


def gripperd(site: Path, *args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(site))
    return subprocess.run(
        [sys.executable, "-m", "gripperd", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )


def config(tmp_path: Path, rest: str) -> Path:
    """A configuration selecting the plugin, with ``rest`` as its section (from line 12)."""
    lines = [
        "control:",
        "  rate_hz: 500",
        "control_socket:",
        f"  path: {tmp_path / 'ctl.sock'}",
        "  group: null",
        "record:",
        f"  directory: {tmp_path / 'records'}",
        "hal:",
        "  backend: rest",
        "  rest:",
        *(f"    {line}" for line in rest.splitlines()),
    ]
    path = tmp_path / "plugin.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_bad_value_in_the_plugins_section_names_file_line_and_key(
    tmp_path: Path, site: Path
) -> None:
    path = config(tmp_path, "offset_m: 0.5\n")
    proc = gripperd(site, "check-config", "--config", str(path))
    assert proc.returncode == 78, proc.stderr
    assert f"{path}:11: hal.rest.offset_m: must be <= 0.01, got 0.5" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_an_unknown_key_in_the_plugins_section_is_refused(tmp_path: Path, site: Path) -> None:
    path = config(tmp_path, "offset_m: 0.0\ngain: 2\n")
    proc = gripperd(site, "check-config", "--config", str(path))
    assert proc.returncode == 78, proc.stderr
    assert f"{path}:12: hal.rest.gain" in proc.stderr
    assert "unknown key" in proc.stderr


def test_without_the_distribution_the_backend_is_unknown(tmp_path: Path, site: Path) -> None:
    path = config(tmp_path, "offset_m: 0.0\n")
    proc = gripperd(tmp_path / "empty", "check-config", "--config", str(path))
    assert proc.returncode == 78, proc.stderr
    assert "hal.rest" in proc.stderr or "unknown backend 'rest'" in proc.stderr


def test_the_daemon_runs_the_plugin_with_its_section(tmp_path: Path, site: Path) -> None:
    report = tmp_path / "report.json"
    path = config(tmp_path, f"offset_m: 0.0\nreport: {report}\n")
    assert gripperd(site, "check-config", "--config", str(path)).returncode == 0
    proc = gripperd(site, "run", "--config", str(path), "--duration", "0.2")
    assert proc.returncode == 0, proc.stderr
    got = json.loads(report.read_text())
    assert got["offset_m"] == 0.0
    assert got["rate_hz"] == 500
    assert got["writes"] >= 100  # the loop wrote every tick of 0.2 s at 500 Hz (and off)
