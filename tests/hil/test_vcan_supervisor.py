"""The supervisor over CAN: each bus-side fault trips, drops the coils, latches, resets.

gripperd run on the ``can`` backend against ``gripperd node`` on vcan0, commanded through
its control socket as an operator would; what goes out on the bus is read with candump.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Any

import can
import cantools
import pytest
import yaml

from hal.can.error_frames import CAN_ERR_BUSOFF
from hal.can.protocol import FrameId
from tests.daemon_harness import ROOT, Client, wait_status
from tests.hil.conftest import CHANNEL, connect_socket, read_candump

pytestmark = [pytest.mark.hil, pytest.mark.timeout(180)]

_loaded = cantools.database.load_file(str(ROOT / "config" / "gripper.dbc"), strict=True)
assert isinstance(_loaded, cantools.database.can.Database)
DBC = _loaded


def _coils_of(data: bytes) -> list[int]:
    decoded = DBC.decode_message(FrameId.COMMAND, data, decode_choices=False)
    assert isinstance(decoded, dict)
    return [int(decoded[f"F{f}_Coil"]) for f in range(3)]  # type: ignore[arg-type]


def _pair(spawn: Any, hil_config: Path, **supervisor: Any) -> tuple[Any, Any, Client]:
    data = yaml.safe_load(hil_config.read_text())
    data["supervisor"] = {**data.get("supervisor", {}), **supervisor}
    hil_config.write_text(yaml.safe_dump(data))
    node = spawn("node", "node", "--config", str(hil_config))
    node.wait_event("node_started", timeout_s=60)
    run = spawn("gripperd", "run", "--config", str(hil_config))
    client = connect_socket(Path(data["control_socket"]["path"]), run)
    return node, run, client


def _enable_and_move(client: Client) -> None:
    assert client("enable")["state"] == "enabled"
    assert client("jog", finger=0, alpha_deg=20.0, phi_deg=60.0)["ok"]
    wait_status(client, lambda s: s["fingers"][0]["coil"] != 0)


def _coils_off_between(dump: Path, t_from: float, t_to: float) -> list[list[int]]:
    return [
        _coils_of(d)
        for ts, i, d in read_candump(dump)
        if i == FrameId.COMMAND and t_from < ts < t_to
    ]


def _assert_resets_and_moves_again(client: Client) -> None:
    wait_status(client, lambda s: not s["fault"]["cause_active"])
    assert client("reset") == {"ok": True, "state": "disabled"}
    _enable_and_move(client)


def test_the_nodes_estop_button_trips_latches_and_resets(
    hil_config: Path, spawn: Any, candump: Any
) -> None:
    dump = candump()
    node, run, client = _pair(spawn, hil_config)
    _enable_and_move(client)
    node.popen.send_signal(signal.SIGUSR1)  # the e-stop button on the node
    t_stop = time.time()
    s = wait_status(client, lambda s: s["state"] == "fault")
    assert s["fault"]["code"] == "estop"
    # The node reports ESTOP until it is cleared: a cause the reset itself releases.
    assert "hal" in s["fault"]["causes"]
    assert s["fault"]["cause_active"] is False
    time.sleep(0.5)
    assert client("status")["state"] == "fault"  # latched
    assert not client("enable")["ok"]
    t_reset = time.time()
    # The reset sends ESTOP CLEAR, the node's reset edge; then the cause is gone.
    assert client("reset") == {"ok": True, "state": "disabled"}
    _enable_and_move(client)
    client.close()
    run.popen.send_signal(signal.SIGTERM)
    assert run.finish(timeout_s=30) == 0
    commands = _coils_off_between(dump, t_stop + 0.05, t_reset)
    assert len(commands) > 50
    assert all(c == [0, 0, 0] for c in commands)


def test_losing_the_nodes_heartbeat_trips_latches_and_resets(
    hil_config: Path, spawn: Any, candump: Any
) -> None:
    dump = candump()
    # Stale positions would trip first: let the heartbeat watchdog be the one that acts.
    # 10 reads of up to hal.read_timeout_s (0.1 s) each: 1 s, the longest the configuration
    # accepts, against the 0.3 s heartbeat timeout.
    node, run, client = _pair(spawn, hil_config, stale_ticks=10)
    _enable_and_move(client)
    node.popen.send_signal(signal.SIGSTOP)  # the node freezes: no heartbeat, no answers
    t_stop = time.time()
    s = wait_status(client, lambda s: s["state"] == "fault")
    assert s["fault"]["code"] == "hal"
    assert s["fault"]["message"].startswith("heartbeat_timeout")
    assert s["fault"]["cause_active"]
    refused = client("reset")
    assert not refused["ok"]
    assert "cause is still present" in refused["error"]
    node.popen.send_signal(signal.SIGCONT)
    t_back = time.time()
    _assert_resets_and_moves_again(client)
    client.close()
    run.popen.send_signal(signal.SIGTERM)
    assert run.finish(timeout_s=30) == 0
    commands = _coils_off_between(dump, t_stop + 0.4, t_back)
    assert all(c == [0, 0, 0] for c in commands)


def test_bus_off_trips_latches_and_resets(hil_config: Path, spawn: Any, candump: Any) -> None:
    dump = candump()
    _node, run, client = _pair(spawn, hil_config)
    _enable_and_move(client)
    with can.Bus(interface="socketcan", channel=CHANNEL) as bus:
        # What the CAN controller's driver reports when it goes bus-off (SocketCAN).
        bus.send(
            can.Message(
                arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, is_extended_id=False,
                data=bytes(8),
            )
        )  # fmt: skip
    t_off = time.time()
    s = wait_status(client, lambda s: s["state"] == "fault")
    assert s["fault"]["code"] == "hal"
    assert s["fault"]["message"].startswith("bus_off")
    time.sleep(0.3)
    t_reset = time.time()
    assert client("status")["state"] == "fault"  # latched after the controller restarted
    _assert_resets_and_moves_again(client)
    client.close()
    run.popen.send_signal(signal.SIGTERM)
    assert run.finish(timeout_s=30) == 0
    commands = _coils_off_between(dump, t_off + 0.05, t_reset)
    assert len(commands) > 20
    assert all(c == [0, 0, 0] for c in commands)
