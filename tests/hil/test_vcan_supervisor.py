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
import pytest

from hal.can.error_frames import CAN_ERR_BUSOFF
from hal.can.protocol import FrameId
from tests.daemon_harness import Client, wait_status
from tests.hil.conftest import (
    CHANNEL,
    configure,
    decode,
    enable_and_move,
    read_candump,
    start_connected,
)

pytestmark = [pytest.mark.hil, pytest.mark.timeout(180)]


def _coils_of(data: bytes) -> list[int]:
    return [int(decode(FrameId.COMMAND, data)[f"F{f}_Coil"]) for f in range(3)]


def _coils_off_between(dump: Path, t_from: float, t_to: float) -> list[list[int]]:
    return [
        _coils_of(d)
        for ts, i, d in read_candump(dump)
        if i == FrameId.COMMAND and t_from < ts < t_to
    ]


def _assert_resets_and_moves_again(client: Client) -> None:
    wait_status(client, lambda s: not s["fault"]["cause_active"])
    assert client("reset") == {"ok": True, "state": "disabled"}
    enable_and_move(client)


def test_the_nodes_estop_button_trips_latches_and_resets(
    hil_config: Path, spawn: Any, candump: Any
) -> None:
    dump = candump()
    node, run, client = start_connected(spawn, hil_config)
    enable_and_move(client)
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
    enable_and_move(client)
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
    configure(hil_config, supervisor={"stale_ticks": 10})
    node, run, client = start_connected(spawn, hil_config)
    enable_and_move(client)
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
    _node, run, client = start_connected(spawn, hil_config)
    enable_and_move(client)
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
