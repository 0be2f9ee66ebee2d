"""gripperd on the `can` backend against `gripperd node` over SocketCAN vcan0.

Real processes (the installed entry points' module), real SocketCAN, can-utils' candump
and cangen.  The node's plant advances one control period per SYNC, so a run over CAN is
the same experiment as the same run on the `sim` backend.
"""

from __future__ import annotations

import math
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gripperd.plot import read_trace
from gripperd.schema import load_config
from hal.can.budget import frame_time_s
from hal.can.config import can_budget
from hal.can.protocol import FRAMES, FaultCode, FrameId
from tests.daemon_harness import wait_status
from tests.hil.conftest import (
    CHANNEL,
    configure,
    decode,
    read_candump,
    start_connected,
    start_pair,
)

pytestmark = pytest.mark.hil


STEP = """
duration_s: 1.0
mode: closed_loop
events:
  - {t_s: 0.2, finger: all, alpha_deg: 20, phi_deg: 60}
"""


def _final_error_deg(trace: dict[str, np.ndarray], finger: int) -> float:
    """RMS distance [deg] of the measured tip from the step's target over the last 0.2 s."""
    sel = trace["finger"] == finger
    last = trace["t_s"][sel] > trace["t_s"][sel].max() - 0.2
    a = np.radians(trace["alpha_deg"][sel][last])
    f = np.radians(trace["phi_deg"][sel][last])
    p = np.stack([np.sin(a) * np.cos(f), np.sin(a) * np.sin(f)], axis=-1)
    q = np.array(
        [
            math.sin(math.radians(20)) * math.cos(math.radians(60)),
            math.sin(math.radians(20)) * math.sin(math.radians(60)),
        ]
    )
    return float(np.degrees(np.sqrt(np.mean(np.sum((p - q) ** 2, axis=-1)))))


@pytest.mark.parametrize("layout", ["classic", "fd"])
def test_step_over_can_settles_as_in_sim(
    tmp_path: Path, hil_config: Path, spawn: Any, candump: Any, layout: str
) -> None:
    configure(hil_config, hal={"can": {"layout": layout}})
    scenario = tmp_path / "step.yaml"
    scenario.write_text(STEP)
    dump = candump()
    node, run = start_pair(
        spawn,
        hil_config,
        "--duration",
        "1.2",
        "--scenario",
        str(scenario),
        "--trace",
        str(tmp_path / "can.csv"),
    )
    assert run.finish(timeout_s=120) == 0, run.log_text(20)
    node.popen.send_signal(signal.SIGTERM)
    assert node.finish(timeout_s=30) == 0, node.log_text(20)
    trace = read_trace(tmp_path / "can.csv")
    # The same scenario on the sim backend: the same plant, tick for tick.
    sim_cfg = tmp_path / "sim.yaml"
    sim_cfg.write_text(hil_config.read_text().replace("backend: can", "backend: sim"))
    sim = spawn(
        "sim",
        "run",
        "--config",
        str(sim_cfg),
        "--duration",
        "1.2",
        "--scenario",
        str(scenario),
        "--trace",
        str(tmp_path / "sim.csv"),
    )
    assert sim.finish(timeout_s=120) == 0
    ref = read_trace(tmp_path / "sim.csv")
    for f in range(3):
        assert _final_error_deg(ref, f) < 1.0  # the sim's own figure at this rate
        assert abs(_final_error_deg(trace, f) - _final_error_deg(ref, f)) < 0.5

    # --- the recorded traffic ------------------------------------------------------------
    frames = read_candump(dump)
    assert frames, "candump recorded nothing"
    command_id = FrameId.COMMAND_FD if layout == "fd" else FrameId.COMMAND
    sync_id = FrameId.SYNC_FD if layout == "fd" else FrameId.SYNC
    commands = [decode(i, d) for _, i, d in frames if i == command_id]
    rate_hz = load_config(hil_config).control.rate_hz
    assert len(commands) > 0.9 * 1.2 * rate_hz  # one per executed tick
    for c in commands:
        for f in range(3):
            assert int(c[f"F{f}_Coil"]) in (0, 1, 2, 3)  # one coil or none per finger
    syncs = [decode(i, d)["Seq"] for _, i, d in frames if i == sync_id]
    steps = np.diff(np.asarray(syncs, dtype=int)) % 256
    assert np.all(steps == 1), "SYNC counters must advance by one"
    # every frame of the protocol decodes with the DBC
    for _, ident, data in frames:
        decode(ident, data)
    # measured bus load within the configured budget (worst-case bits of the real frames)
    cfg = load_config(hil_config)
    specs = {f.frame_id: f for f in FRAMES}
    t = [ts for ts, _, _ in frames]
    busy = sum(
        frame_time_s(specs[i], cfg.hal.can.bitrate, cfg.hal.can.data_bitrate) for _, i, _ in frames
    )
    load = busy / (max(t) - min(t))
    predicted = can_budget(cfg.hal.can, cfg.control.rate_hz).load
    assert load <= predicted * 1.05  # never above the worst case at the nominal rate
    assert load <= cfg.hal.can.max_bus_load


def test_killing_the_node_faults_gripperd_and_stops_commands(
    hil_config: Path, spawn: Any, candump: Any
) -> None:
    dump = candump()
    node, run, client = start_connected(spawn, hil_config)
    assert client("enable")["state"] == "enabled"
    assert client("jog", finger=1, alpha_deg=20.0, phi_deg=0.0)["ok"]
    wait_status(client, lambda s: s["fingers"][1]["coil"] != 0)  # coils firing
    client.close()
    time.sleep(0.5)
    node.popen.send_signal(signal.SIGKILL)
    t_kill = time.time()
    fault = run.wait_event("fault", timeout_s=30)  # latched, coils off; gripperd keeps running
    assert fault["coils"] == "off"
    time.sleep(0.5)
    assert run.popen.poll() is None, "a fault latches; it does not end the daemon"
    run.popen.send_signal(signal.SIGTERM)
    assert run.finish(timeout_s=30) == 0
    frames = read_candump(dump)
    last_node = max(
        ts for ts, i, _ in frames if i in (FrameId.LVDT_F0, FrameId.LVDT_F1, FrameId.LVDT_F2)
    )
    assert last_node <= t_kill + 0.05
    after = [decode(i, d) for ts, i, d in frames if i == FrameId.COMMAND and ts > last_node]
    # the command of the node's last answered tick, then only coils-off commands
    assert len(after) >= 2
    for c in after[1:]:
        assert all(int(c[f"F{f}_Coil"]) == 0 for f in range(3))


def test_node_drops_coils_when_gripperd_stops(hil_config: Path, spawn: Any, candump: Any) -> None:
    cfg = load_config(hil_config)
    dump = candump()
    node, run = start_pair(spawn, hil_config)
    run.wait_event("started", timeout_s=60)
    time.sleep(1.0)
    run.popen.send_signal(signal.SIGKILL)  # no goodbye: the node's own timeout must act
    time.sleep(1.0)
    assert node.popen.poll() is None, "the node must survive gripperd"
    node.popen.send_signal(signal.SIGTERM)
    assert node.finish(timeout_s=30) == 0
    frames = read_candump(dump)
    last_cmd = max(ts for ts, i, _ in frames if i == FrameId.COMMAND)
    beats = [
        (ts, decode(i, d)) for ts, i, d in frames if i == FrameId.HEARTBEAT_NODE and ts > last_cmd
    ]
    timeouts = [ts for ts, b in beats if int(b["Fault"]) == FaultCode.COMMAND_TIMEOUT]
    assert timeouts, "the node never reported COMMAND_TIMEOUT"
    assert (
        timeouts[0] - last_cmd
        <= cfg.hal.can.command_timeout_s + cfg.hal.can.heartbeat_period_s + 0.05
    )
    active = 2  # NodeState.ACTIVE
    assert all(int(b["State"]) != active for ts, b in beats if ts >= timeouts[0])


def test_garbage_flood_crashes_nothing_and_moves_no_finger(
    tmp_path: Path, hil_config: Path, spawn: Any
) -> None:
    node, run = start_pair(spawn, hil_config, "--duration", "4", "--trace", str(tmp_path / "t.csv"))
    run.wait_event("started", timeout_s=60)
    time.sleep(0.5)
    gen = subprocess.run(
        ["cangen", CHANNEL, "-g", "1", "-I", "r", "-L", "r", "-D", "r", "-n", "2000"],
        timeout=60,
        check=False,
        capture_output=True,
    )
    assert gen.returncode == 0, gen.stderr
    assert run.finish(timeout_s=60) == 0, run.log_text(20)
    assert node.popen.poll() is None, "the node crashed"
    node.popen.send_signal(signal.SIGTERM)
    assert node.finish(timeout_s=30) == 0
    trace = read_trace(tmp_path / "t.csv")
    for f in range(3):
        sel = trace["finger"] == f
        # In the tilt plane [deg]: defined at the straight finger, where phi is not.
        dx = trace["x_deg"][sel] - trace["x_target_deg"][sel]
        dy = trace["y_deg"][sel] - trace["y_target_deg"][sel]
        off = np.hypot(dx, dy)[len(dx) // 8 :]
        # the hold band at 1 kHz is about 0.7 deg (bench_step); a garbage command that got
        # through would throw the finger several degrees
        assert off.max() < 1.5, f"finger {f} moved {off.max():.2f} deg during the flood"
