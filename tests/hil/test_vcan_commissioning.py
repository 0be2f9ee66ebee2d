"""Commissioning over vcan once: ``gripperd node`` with a plant built wrong in known ways,
``gripperd run`` on the can backend, ``gripperctl calibrate zero`` and ``wiring --apply``,
then a new pair with the calibration in force holding a pose."""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path
from typing import Any

import yaml

from tests.daemon_harness import wait_status
from tests.hil.conftest import configure, connect_socket, start_pair
from tests.test_gripperctl_support import gripperctl_argv

COUNT_M = 1.0 / 2.0e6
OFFSETS_M = [25e-6, -15e-6, 0.0]


def ctl(socket: Path, *argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*gripperctl_argv(), "--socket", str(socket), *argv],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def stop(*procs: Any) -> None:
    for p in procs:
        p.popen.send_signal(signal.SIGTERM)
        assert p.finish(timeout_s=30) == 0, p.log_text(20)


def test_commissioning_a_miswired_node_over_vcan(hil_config: Path, spawn: Any) -> None:
    data = configure(
        hil_config,
        hal={
            "sim": {
                "initial_pose_deg": [[0, 0], [0, 0], [0, 0]],
                "lvdt_noise_m": 2e-6,
                "fingers": [{"coil_bellows": [2, 1, 3], "lvdt_offset_m": OFFSETS_M}],
            }
        },
    )
    sock = Path(data["control_socket"]["path"])
    calibration = Path(data["record"]["directory"]).parent / "calibration.yaml"
    node, run = start_pair(spawn, hil_config)
    connect_socket(sock, run).close()
    proc = ctl(sock, "calibrate", "zero")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    got = yaml.safe_load(calibration.read_text())["fingers"][0]["lvdt_offset_m"]
    assert all(abs(g - t) <= 2 * COUNT_M for g, t in zip(got, OFFSETS_M, strict=True)), got
    proc = ctl(sock, "calibrate", "wiring", "--apply")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "finger 0 coil 1: pushes bellow 2 (swapped with coil 2)" in proc.stdout
    assert "finger 1 coil 1: OK" in proc.stdout
    stop(run, node)
    node, run = start_pair(spawn, hil_config)
    client = connect_socket(sock, run)
    assert client("status")["calibration"]["in_force"].startswith("written ")
    assert client("enable")["state"] == "enabled"
    assert client("jog", finger=0, alpha_deg=10.0, phi_deg=60.0)["ok"]
    wait_status(client, lambda s: s["fingers"][0]["settled"], timeout_s=120)
    assert client("status")["fault"] is None
    client.close()
    stop(run, node)
