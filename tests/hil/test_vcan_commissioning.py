"""Commissioning over vcan once: ``gripperd node`` with a plant built wrong in known ways,
``gripperd run`` on the can backend, ``gripperctl calibrate zero`` and ``wiring --apply``;
a new pair with the calibration in force: ``calibrate excite``, ``gripperd identify``,
``calibrate identify``; a last pair holding a pose on it all."""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path
from typing import Any

import yaml

from tests.daemon_harness import run_gripperd, wait_status
from tests.hil.conftest import configure, connect_socket, start_pair
from tests.test_gripperctl_support import gripperctl_argv

COUNT_M = 1.0 / 2.0e6
OFFSETS_M = [25e-6, -15e-6, 0.0]
GAINS = [[1.0, 1.0, 1.0], [1.2, 0.8, 1.0], [1.0, 1.0, 1.0]]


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
                "coil_gain_errors": GAINS,
            }
        },
        reference={"max_accel_rad_s2": 20},  # what finger 1's 0.8 coil leaves
    )
    sock = Path(data["control_socket"]["path"])
    calibration = Path(data["record"]["directory"]).parent / "calibration.yaml"
    node, run = start_pair(spawn, hil_config)
    connect_socket(sock, run).close()
    proc = ctl(sock, "calibrate", "zero")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    got = yaml.safe_load(calibration.read_text())["fingers"][0]["lvdt_offset_m"]
    assert all(abs(g - t) <= 2 * COUNT_M for g, t in zip(got, OFFSETS_M, strict=True)), got
    stop(run, node)  # each step measures on the calibration in force: restart
    node, run = start_pair(spawn, hil_config)
    connect_socket(sock, run).close()
    proc = ctl(sock, "calibrate", "wiring", "--apply")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "finger 0 coil 1: pushes bellow 2 (swapped with coil 2)" in proc.stdout
    assert "finger 1 coil 1: OK" in proc.stdout
    stop(run, node)
    node, run = start_pair(spawn, hil_config)
    connect_socket(sock, run).close()
    excite = hil_config.parent / "excite.csv"
    proc = ctl(sock, "calibrate", "excite", str(excite))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = hil_config.parent / "identify"
    # The node's plant advances one period per SYNC: the rows are ticks (--ticks).
    fit = run_gripperd(
        "identify", "--config", str(hil_config), str(excite), "--ticks",
        "--force-level", "0.5", "--out", str(out), "--no-plot", "--quiet",
        timeout_s=600,
    )  # fmt: skip
    assert fit.returncode in (0, 1), fit.stdout + fit.stderr
    fragment = yaml.safe_load((out / "identified.yaml").read_text())
    for f in range(3):
        got = fragment["fingers"][f]["coil_gains"]
        assert all(abs(g - t) <= 0.1 * t for g, t in zip(got, GAINS[f], strict=True)), got
    proc = ctl(sock, "calibrate", "identify", str(out / "identified.yaml"))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    stop(run, node)
    node, run = start_pair(spawn, hil_config)
    client = connect_socket(sock, run)
    steps = client("status")["calibration"]["in_force"]
    assert [w for w in ("identify", "wiring", "zero") if w not in steps] == [], steps
    assert client("enable")["state"] == "enabled"
    assert client("jog", finger=0, alpha_deg=10.0, phi_deg=60.0)["ok"]
    wait_status(client, lambda s: s["fingers"][0]["settled"], timeout_s=120)
    assert client("status")["fault"] is None
    client.close()
    stop(run, node)
