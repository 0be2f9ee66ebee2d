"""The can backend's diagnostics in ``gripperctl status``, with real processes on vcan0.

``gripperd run`` against ``gripperd node``; a third party on the bus (``Injector``) sends
a few frames gripperd must count and ignore (garbage, a late answer, a foreign frame on
gripperd's own identifier) and the error frames a CAN controller's driver sends when it
becomes error-passive and active again.  The real ``gripperctl`` CLI must show the
counters rise, the bus state and the node's state, in its table and in ``--json``.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
from pathlib import Path
from typing import Any

import can
import pytest
import yaml

from hal.can.error_frames import CAN_ERR_CRTL, CAN_ERR_CRTL_ACTIVE, CAN_ERR_CRTL_TX_PASSIVE
from hal.can.protocol import FrameId, NodeState
from tests.daemon_harness import Client, wait_status
from tests.hil.conftest import CHANNEL, start_connected
from tests.hil.test_vcan_abuse import inject, lvdt_frame, stop
from tests.test_gripperctl_support import gripperctl_argv

pytestmark = [pytest.mark.hil, pytest.mark.timeout(240)]

__all__ = ["inject"]  # the fixture, used by name

#: The readings of the late LVDT frame (any: it is counted and ignored).
_COUNTS = [0, 0, 0]


def _error_frame(detail: int) -> can.Message:
    """A SocketCAN controller-problem error frame: ``detail`` in data[1]."""
    return can.Message(
        arbitration_id=CAN_ERR_CRTL,
        is_error_frame=True,
        is_extended_id=False,
        data=bytes([0, detail, 0, 0, 0, 0, 0, 0]),
    )


def _send(*frames: can.Message) -> None:
    with can.Bus(interface="socketcan", channel=CHANNEL) as bus:
        for frame in frames:
            bus.send(frame)


def _ctl(socket_path: Path, *argv: str) -> str:
    proc = subprocess.run(
        [*gripperctl_argv(), "--socket", str(socket_path), *argv],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0, (proc.stdout, proc.stderr)
    return proc.stdout


def _shown(table: str) -> dict[str, str]:
    """The ``key=value`` pairs of the diagnostics section of ``gripperctl status``."""
    section = table[table.index("diagnostics  ") : table.index("(angles in degrees")]
    return dict(re.findall(r"(\w+)=(\S+)", section))


def _diagnostics(client: Client) -> dict[str, Any]:
    diagnostics: dict[str, Any] = client("status")["diagnostics"]
    return diagnostics


def test_gripperctl_shows_the_counters_the_bus_state_and_the_nodes_state(
    hil_config: Path, spawn: Any, inject: Any
) -> None:
    node, run, client = start_connected(spawn, hil_config)
    sock = Path(yaml.safe_load(hil_config.read_text())["control_socket"]["path"])
    # Started before gripperd, the node says IDLE (HEARTBEAT_TIMEOUT: no host yet) until
    # gripperd's heartbeat and commands reach it; then ACTIVE, without a fault.
    first = wait_status(client, lambda s: s["diagnostics"].get("node_heartbeats", 0) > 0)
    assert first["diagnostics"]["node_state"] in ("idle", "active")
    healthy = wait_status(
        client,
        lambda s: (
            (s["diagnostics"]["node_state"], s["diagnostics"]["node_fault"]) == ("active", "none")
        ),
    )
    before = healthy["diagnostics"]
    assert (before["interface"], before["channel"]) == ("socketcan", CHANNEL)
    assert before["bus_state"] == "error_active"
    assert (before["host_state"], before["host_fault"]) == ("active", "none")
    shown = _shown(_ctl(sock, "status"))
    assert (shown["bus_state"], shown["node_state"]) == ("error_active", "active")
    assert shown["node_fault"] == "none"
    assert int(shown["node_heartbeats"]) >= before["node_heartbeats"]
    assert "wrong_length" not in shown  # zero: not shown

    sent: list[int] = []

    def garbage(msg: can.Message) -> list[can.Message]:
        """Once, answering a SYNC: two LVDT frames of the wrong length, a late LVDT frame
        (of ten ticks ago), a frame on gripperd's heartbeat identifier it did not send;
        fewer than sequence_max_errors (5) on either side, so nothing latches."""
        if sent or msg.arbitration_id != FrameId.SYNC:
            return []
        seq = msg.data[0]
        sent.append(seq)
        short = can.Message(
            arbitration_id=FrameId.LVDT_F0, data=b"\x01\x02\x03", is_extended_id=False
        )
        late = lvdt_frame(1, seq - 10, _COUNTS, NodeState.ACTIVE)
        foreign = can.Message(
            arbitration_id=FrameId.HEARTBEAT_GRIPPERD, data=b"\x00\x00", is_extended_id=False
        )
        return [short, short, late, foreign]

    inject(garbage)
    _send(_error_frame(CAN_ERR_CRTL_TX_PASSIVE))  # what the driver sends at error-passive

    def counted(s: dict[str, Any]) -> bool:
        d = s["diagnostics"]
        return bool(
            d["wrong_length"] >= before["wrong_length"] + 2
            and d["lvdt_stale"] >= before["lvdt_stale"] + 1
            and d["foreign_frames"] >= before["foreign_frames"] + 1
            and d["error_passive"] >= 1
            and d["bus_state"] == "error_passive"
        )

    status = wait_status(client, counted)
    assert status["fault"] is None  # counted and ignored: nothing latched
    shown = _shown(_ctl(sock, "status"))
    assert shown["bus_state"] == "error_passive"
    assert int(shown["wrong_length"]) >= before["wrong_length"] + 2
    assert int(shown["lvdt_stale"]) >= before["lvdt_stale"] + 1
    assert int(shown["foreign_frames"]) >= before["foreign_frames"] + 1
    assert int(shown["error_frames"]) >= 1
    assert int(shown["error_passive"]) >= 1
    assert shown["node_state"] == "active"
    reply = json.loads(_ctl(sock, "status", "--json"))
    d = reply["diagnostics"]
    assert d["bus_state"] == "error_passive"
    assert d["wrong_length"] >= before["wrong_length"] + 2
    assert d["error_bus_off"] == 0  # --json has every counter, zero ones too

    _send(_error_frame(CAN_ERR_CRTL_ACTIVE))  # back to error-active
    wait_status(client, lambda s: s["diagnostics"]["bus_state"] == "error_active")
    assert _shown(_ctl(sock, "status"))["bus_state"] == "error_active"

    node.popen.send_signal(signal.SIGUSR1)  # the node's e-stop button
    wait_status(client, lambda s: s["state"] == "fault")
    wait_status(client, lambda s: s["diagnostics"]["node_state"] == "estop")
    shown = _shown(_ctl(sock, "status"))
    assert (shown["node_state"], shown["node_fault"]) == ("estop", "estop_local")
    assert shown["host_state"] == "estop"  # gripperd's heartbeat reports the e-stop too
    client.close()
    stop(run, node)
