"""Safety and truth under abuse over CAN (issue 10, defects 8-12), with real processes.

``gripperd run`` on the ``can`` backend against ``gripperd node`` on vcan0, commanded
through its control socket; a third party on the bus is a python-can SocketCAN socket in
this process (``Injector``) or can-utils' ``cansend``; what went over the wire is read
with ``candump`` and decoded with cantools from ``config/gripper.dbc``, independently of
the project's codec.  Finger tilts come from the node's LVDT frames by the closed form
``p = 2/(3 d r) B z`` (``d`` the lever arm, ``r`` the area ratio).
"""

from __future__ import annotations

import math
import random
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest
import yaml

from gripperd.schema import load_config
from hal.can.protocol import FaultCode, FrameId, NodeState
from tests.daemon_harness import Client, wait_status
from tests.hil.conftest import (
    CHANNEL,
    DBC,
    configure,
    decode,
    enable_and_hold,
    enable_and_move,
    read_candump,
    start_connected,
)

pytestmark = [pytest.mark.hil, pytest.mark.timeout(240)]

LVDT_IDS = (FrameId.LVDT_F0, FrameId.LVDT_F1, FrameId.LVDT_F2)

Frame = tuple[float, int, bytes]


#: The force level of the injected COMMANDs: one short of full, so they are told apart
#: from gripperd's own (which fire at 255) in the capture.
ATTACK_LEVEL = 254


def command_frame(seq: int, coil: int = 3, level: int = ATTACK_LEVEL) -> can.Message:
    values: dict[str, int] = {"Seq": seq & 0xFF}
    for f in range(3):
        values[f"F{f}_Coil"] = coil
        values[f"F{f}_Force"] = level
    data = DBC.encode_message(FrameId.COMMAND, values, scaling=False)
    return can.Message(arbitration_id=FrameId.COMMAND, data=data, is_extended_id=False)


def lvdt_frame(
    finger: int, seq: int, counts: list[int], state: NodeState, flag: int = 0
) -> can.Message:
    values: dict[str, int] = {f"F{finger}_Lvdt{i}": counts[i] for i in range(3)}
    values |= {"Seq": seq & 0xFF, "LvdtInvalid": flag, "NodeState": int(state)}
    data = DBC.encode_message(LVDT_IDS[finger], values, scaling=False)
    return can.Message(arbitration_id=LVDT_IDS[finger], data=data, is_extended_id=False)


class Injector:
    """A third party on the bus: ``react(msg)`` answers every frame it sees (the frames
    gripperd and the node send), with the frames it returns; ``sent`` counts them."""

    def __init__(self, react: Callable[[can.Message], list[can.Message]]) -> None:
        self.react = react
        self.sent = 0
        self.first_sent_at = math.inf
        self._stop = threading.Event()
        self._bus = can.Bus(interface="socketcan", channel=CHANNEL)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self._bus.recv(0.01)
            if msg is None:
                continue
            for out in self.react(msg):
                try:
                    self._bus.send(out)
                except can.CanError:
                    continue
                if not self.sent:
                    self.first_sent_at = time.time()
                self.sent += 1

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self._bus.shutdown()


@pytest.fixture
def inject() -> Iterator[Callable[[Callable[[can.Message], list[can.Message]]], Injector]]:
    started: list[Injector] = []

    def _start(react: Callable[[can.Message], list[can.Message]]) -> Injector:
        started.append(Injector(react))
        return started[-1]

    yield _start
    for i in started:
        i.stop()


def reset_and_move(client: Client, timeout_s: float = 30.0) -> None:
    """The operator's reset (repeated while its cause holds), then control works again."""
    deadline = time.monotonic() + timeout_s
    while not (reply := client("reset"))["ok"]:
        assert time.monotonic() < deadline, reply
        time.sleep(0.2)
    assert reply == {"ok": True, "state": "disabled"}
    enable_and_move(client)


def stop(run: Any, node: Any) -> None:
    run.popen.send_signal(signal.SIGTERM)
    assert run.finish(timeout_s=30) == 0, run.log_text(20)
    node.popen.send_signal(signal.SIGTERM)
    assert node.finish(timeout_s=30) == 0, node.log_text(20)


def tilts_deg(frames: list[Frame], hil_config: Path, t0: float, t1: float) -> list[float]:
    """Every finger's tilt [deg] from the node's LVDT frames received in ``(t0, t1)``
    (frames flagged invalid carry none)."""
    finger = load_config(hil_config).finger
    g = 2.0 / (3.0 * finger.lever_arm_m * finger.area_ratio)
    out = []
    for ts, ident, data in frames:
        if ident not in LVDT_IDS or not t0 < ts < t1:
            continue
        f = LVDT_IDS.index(FrameId(ident))
        d = decode(ident, data)
        if d["LvdtInvalid"]:  # no measurement in it
            continue
        z = [d[f"F{f}_Lvdt{i}"] for i in range(3)]
        p1 = g * (z[0] - 0.5 * (z[1] + z[2]))
        p2 = g * math.sqrt(3.0) / 2.0 * (z[1] - z[2])
        out.append(math.degrees(math.asin(min(1.0, math.hypot(p1, p2)))))
    return out


def of(
    frames: list[Frame], ident: int, t0: float = -math.inf, t1: float = math.inf
) -> list[dict[str, float]]:
    return [decode(i, d) for ts, i, d in frames if i == ident and t0 < ts < t1]


# -- defect 8: the host's state on the wire; a faulted host's node obeys nobody --------------------


def test_the_heartbeat_carries_gripperds_fault_and_nobody_moves_a_finger_meanwhile(
    hil_config: Path, spawn: Any, candump: Any, inject: Any
) -> None:
    """gripperd latched measurement_invalid (the node's plant reads NaN for 50 ms): its
    heartbeat said ACTIVE, fault 0, and a second sender's coil-on COMMANDs drove the
    fingers out of the hemisphere.  Now the heartbeat says FAULT (LVDT_INVALID) and the
    node, seeing it, refuses every command whoever sends it."""
    nan_50_ms = {"kind": "nan", "finger": 1, "start_s": 5.0, "duration_s": 0.05}
    configure(hil_config, hal={"sim": {"faults": [nan_50_ms]}})
    dump = candump()
    node, run, client = start_connected(spawn, hil_config)  # disabled: the fingers come to rest
    s = wait_status(client, lambda s: s["state"] == "fault", timeout_s=60)
    assert s["fault"]["code"] == "measurement_invalid"
    time.sleep(0.5)  # the node has heard gripperd's fault
    t_attack = time.time()

    def attack(msg: can.Message) -> list[can.Message]:
        if msg.arbitration_id in (FrameId.SYNC, FrameId.COMMAND):  # race ahead, and after
            return [command_frame(msg.data[0])]
        return []

    attacker = inject(attack)
    time.sleep(1.5)
    attacker.stop()
    t_end = time.time()
    assert attacker.sent > 100
    time.sleep(0.3)
    reset_and_move(client)  # gripperd's reset releases what the attack latched on the node
    t_reset = time.time()
    time.sleep(0.3)
    client.close()
    stop(run, node)
    frames = read_candump(dump)
    beats = of(frames, FrameId.HEARTBEAT_GRIPPERD, t_attack - 0.4, t_end)
    assert beats
    assert {(b["State"], b["Fault"]) for b in beats} == {(NodeState.FAULT, FaultCode.LVDT_INVALID)}
    node_beats = of(frames, FrameId.HEARTBEAT_NODE, t_attack - 0.4, t_attack)
    assert {(b["State"], b["Fault"]) for b in node_beats} == {
        (NodeState.IDLE, FaultCode.HOST_FAULT)
    }
    before = max(tilts_deg(frames, hil_config, t_attack - 0.4, t_attack))
    during = tilts_deg(frames, hil_config, t_attack, t_end)
    assert before < 1.0  # at rest
    assert len(during) > 300
    assert max(during) < 1.0, "a finger moved while gripperd was in fault"
    after = of(frames, FrameId.HEARTBEAT_GRIPPERD, t_reset + 0.15, math.inf)
    assert after
    assert all(b["Fault"] == FaultCode.NONE and b["State"] in (1, 2) for b in after)


def test_a_second_sender_cannot_drive_a_finger_while_gripperd_controls_it(
    hil_config: Path, spawn: Any, candump: Any, inject: Any
) -> None:
    """With gripperd healthy the same attack took a finger to 36 deg before gripperd's
    envelope tripped.  The node now drops its coils for a tick with two different
    COMMANDs and latches SEQUENCE within a second (gripperd, which sees COMMANDs on its
    own identifier, latches `sequence` as well); the finger does not move."""
    dump = candump()
    node, run, client = start_connected(spawn, hil_config)
    enable_and_hold(client)  # holding 20 deg

    def attack(msg: can.Message) -> list[can.Message]:
        if msg.arbitration_id in (FrameId.SYNC, FrameId.COMMAND):
            return [command_frame(msg.data[0])]
        return []

    attacker = inject(attack)
    s = wait_status(client, lambda s: s["state"] == "fault")
    time.sleep(1.0)
    attacker.stop()
    t_end = time.time()
    assert "sequence" in s["fault"]["message"], s["fault"]
    reset_and_move(client)
    client.close()
    stop(run, node)
    frames = read_candump(dump)
    t_attack = attacker.first_sent_at
    faulted = [
        ts
        for ts, i, d in frames
        if i in LVDT_IDS and ts > t_attack and decode(i, d)["NodeState"] == NodeState.FAULT
    ]
    assert faulted, "the node never latched"
    # Its frames come in bursts (a Python thread in the VM's one CPU): a stale one is
    # evidence, its first of a tick drives the coils until gripperd's arrives (then that
    # one is), its copies are harmless, and once gripperd is in fault its first of a tick
    # is refused: the count of its frames says little, the time does.
    its = [ts for ts, i, d in frames if i == FrameId.COMMAND and d[2] == ATTACK_LEVEL]
    assert its
    assert faulted[0] - its[0] < 1.0
    node_beats = of(frames, FrameId.HEARTBEAT_NODE, faulted[0], t_end)
    assert node_beats
    assert all(b["Fault"] == FaultCode.SEQUENCE for b in node_beats)
    assert max(tilts_deg(frames, hil_config, t_attack, t_end)) < 23.0  # held 20, barely moved


def test_the_nodes_own_envelope_stops_a_rogue_master(
    hil_config: Path, spawn: Any, candump: Any
) -> None:
    """No gripperd at all: a rogue master (heartbeats, SYNCs, coil 3 on every finger) owns
    the node.  Before, the fingers left the hemisphere; the node's envelope now latches
    before they pass it (it trips on where they would coast to with the coils off)."""
    cfg = load_config(hil_config)
    dump = candump()
    node = spawn("node", "node", "--config", str(hil_config))
    node.wait_event("node_started", timeout_s=60)
    with can.Bus(interface="socketcan", channel=CHANNEL) as bus:
        t_end = time.monotonic() + 3.0
        seq, counter, next_beat = 0, 0, 0.0
        while time.monotonic() < t_end:
            now = time.monotonic()
            if now >= next_beat:
                counter = (counter + 1) & 0xFF
                hb = DBC.encode_message(
                    FrameId.HEARTBEAT_GRIPPERD,
                    {"State": 2, "Fault": 0, "Counter": counter, "SeqErrors": 0},
                )
                bus.send(
                    can.Message(
                        arbitration_id=FrameId.HEARTBEAT_GRIPPERD, data=hb, is_extended_id=False
                    )
                )
                next_beat = now + 0.05
            seq = (seq + 1) & 0xFF
            bus.send(
                can.Message(arbitration_id=FrameId.SYNC, data=bytes([seq]), is_extended_id=False)
            )
            time.sleep(0.001)
            bus.send(command_frame(seq))
            time.sleep(0.001)
    time.sleep(0.3)
    node.popen.send_signal(signal.SIGTERM)
    assert node.finish(timeout_s=30) == 0
    frames = read_candump(dump)
    tilts = tilts_deg(frames, hil_config, -math.inf, math.inf)
    assert max(tilts) > 30.0  # it drove them far ...
    assert max(tilts) < cfg.hal.can.node_max_alpha_deg + 1.5  # ... and no further
    stops = of(frames, FrameId.ESTOP_NODE)
    assert stops
    assert {s["Fault"] for s in stops} == {FaultCode.ENVELOPE}
    fault = node.wait_event("node_fault", timeout_s=5)
    assert fault["fault"] == "ENVELOPE"


# -- defect 9: the link goes down and up ----------------------------------------------------------


def _link(state: str) -> None:
    subprocess.run(["ip", "link", "set", CHANNEL, state], check=True, timeout=10)


@pytest.mark.parametrize("down_s", [1.0, 5.0])
def test_a_link_down_latches_a_fault_gripperd_lives_and_reset_works(
    hil_config: Path, spawn: Any, down_s: float
) -> None:
    node, run, client = start_connected(spawn, hil_config)
    enable_and_move(client)
    try:
        _link("down")
        time.sleep(down_s)
    finally:
        _link("up")
    s = wait_status(client, lambda s: s["state"] == "fault")
    assert s["fault"]["code"] == "hal"
    assert s["fault"]["message"].startswith(("bus_error", "heartbeat_timeout")), s["fault"]
    assert run.popen.poll() is None, "gripperd died with the link"
    assert node.popen.poll() is None, "the node died with the link"
    reset_and_move(client)
    client.close()
    stop(run, node)
    assert "Traceback" not in run.log_text() + "\n" + node.log_text()


def test_ten_short_link_downs_in_a_row(hil_config: Path, spawn: Any) -> None:
    node, run, client = start_connected(spawn, hil_config)
    enable_and_move(client)
    for cycle in range(10):
        try:
            _link("down")
            time.sleep(0.3)
        finally:
            _link("up")
        time.sleep(0.3)
        assert run.popen.poll() is None, f"gripperd died at cycle {cycle + 1}"
        assert node.popen.poll() is None, f"the node died at cycle {cycle + 1}"
        assert client("status")["state"] == "fault"  # latched
    reset_and_move(client)
    client.close()
    stop(run, node)


# -- defects 10 and 11: what is a measurement -----------------------------------------------------


def test_frames_received_before_their_sync_are_never_a_measurement(
    hil_config: Path, spawn: Any, inject: Any
) -> None:
    """A sender that answers SYNC s with finger 0 at 40 deg for tick s + 1: its frame is
    queued before gripperd's next SYNC.  Taken, it would latch envelope (35 deg); it is
    no answer, and the stream latches a fault (a 60 s cangen flood had two such frames
    taken as measurements)."""
    node, run, client = start_connected(spawn, hil_config)
    enable_and_move(client)
    cfg = load_config(hil_config)
    z_m = 1.5 * 0.015 * math.sin(math.radians(40.0))  # finger 0 at (40, 0) deg
    counts = [round(z * cfg.finger.lvdt_counts_per_m) for z in (z_m, -z_m / 2, -z_m / 2)]

    def forge(msg: can.Message) -> list[can.Message]:
        if msg.arbitration_id == FrameId.SYNC:
            return [lvdt_frame(0, msg.data[0] + 1, counts, NodeState.ACTIVE)]
        return []

    attacker = inject(forge)
    s = wait_status(client, lambda s: s["state"] == "fault")
    attacker.stop()
    assert s["fault"]["code"] == "hal", s["fault"]  # never envelope: no forged measurement
    # queued before its SYNC: early, a sequence fault; sent late, after the SYNC: it meets
    # the node's own F0 (sent first) before the tick is complete, a conflict
    assert s["fault"]["message"].startswith(("sequence", "node_sequence", "lvdt_conflict"))
    reset_and_move(client)
    client.close()
    stop(run, node)


def test_a_forged_frame_flagged_invalid_ahead_of_the_nodes_latches_a_fault(
    hil_config: Path, spawn: Any, candump: Any, inject: Any
) -> None:
    """It latched nothing, and 1411 coil-on COMMANDs followed over 5 s."""
    dump = candump()
    node, run, client = start_connected(spawn, hil_config)
    enable_and_move(client)
    last: dict[int, bytes] = {}

    def forge(msg: can.Message) -> list[can.Message]:
        if msg.arbitration_id == FrameId.LVDT_F0:
            last[0] = bytes(msg.data)
        if msg.arbitration_id == FrameId.SYNC and 0 in last:
            data = bytearray(last[0])
            data[6] = msg.data[0]  # this tick's seq
            data[7] |= 0x01  # LvdtInvalid, readings that look fine
            return [can.Message(arbitration_id=FrameId.LVDT_F0, data=data, is_extended_id=False)]
        return []

    attacker = inject(forge)
    s = wait_status(client, lambda s: s["state"] == "fault")
    t_fault = time.time()
    time.sleep(1.0)
    attacker.stop()
    assert s["fault"]["code"] in ("measurement_invalid", "hal"), s["fault"]
    if s["fault"]["code"] == "hal":
        assert s["fault"]["message"].startswith(("lvdt_conflict", "sequence", "node_sequence"))
    reset_and_move(client)
    client.close()
    stop(run, node)
    frames = read_candump(dump)
    t_attack = attacker.first_sent_at
    syncs = [ts for ts, i, _ in frames if i == FrameId.SYNC and t_attack <= ts <= t_fault]
    assert len(syncs) < 200  # status polls every 20 ms: a few ticks, seen late
    on = [c for c in of(frames, FrameId.COMMAND, t_fault + 0.05, t_fault + 1.0)
          if any(int(c[f"F{f}_Coil"]) for f in range(3))]  # fmt: skip
    assert not on, f"{len(on)} coil-on COMMANDs after the fault"


# -- defect 12: foreign streams, the node's e-stop -------------------------------------------------


def test_a_rogue_sync_stream_latches_a_sequence_fault_on_both_sides(
    hil_config: Path, spawn: Any, candump: Any, inject: Any
) -> None:
    """An old SYNC after each of gripperd's made its COMMANDs stale at the node: a finger
    sagged 9 deg with gripperd 'enabled' and no fault."""
    dump = candump()
    # Holding 10 deg, the node's envelope far: a coil held on by ignored COMMANDs while a
    # loaded host slows the rogue's evidence must not reach the envelope trip first.
    data = yaml.safe_load(hil_config.read_text())
    data["hal"]["can"]["node_max_alpha_deg"] = 60.0
    hil_config.write_text(yaml.safe_dump(data))
    node, run, client = start_connected(spawn, hil_config)
    enable_and_hold(client, alpha_deg=10.0)

    def rogue(msg: can.Message) -> list[can.Message]:
        if msg.arbitration_id == FrameId.SYNC:
            old = (msg.data[0] - 10) & 0xFF
            return [
                can.Message(arbitration_id=FrameId.SYNC, data=bytes([old]), is_extended_id=False)
            ]
        return []

    attacker = inject(rogue)
    s = wait_status(client, lambda s: s["state"] == "fault")
    time.sleep(0.5)
    attacker.stop()
    assert "sequence" in s["fault"]["message"], s["fault"]
    reset_and_move(client)
    client.close()
    stop(run, node)
    frames = read_candump(dump)
    t0 = attacker.first_sent_at
    # The node answers every SYNC, in order, with one LVDT_F0 frame: its n-th answer is to
    # the n-th SYNC on the bus.  The SYNC its first FAULT answer answers is the last it had
    # processed when it latched, however far behind a loaded machine made it run.
    syncs = [(ts, d[0]) for ts, i, d in frames if i == FrameId.SYNC]
    answers = [decode(i, d) for _, i, d in frames if i == FrameId.LVDT_F0]
    k = next(n for n, a in enumerate(answers) if a["NodeState"] == NodeState.FAULT)
    assert answers[k]["Seq"] == syncs[k][1], "the node's answers do not follow the SYNCs"
    last = next(seq for ts, seq in reversed(syncs) if ts < t0 - 0.05)  # before the attack
    first = None  # gripperd's SYNCs count up by one; the rogue's are 10 behind
    for n, (ts, seq) in enumerate(syncs[: k + 1]):
        if ts < t0 - 0.05:
            continue
        if seq == (last + 1) & 0xFF:
            last = seq
        elif first is None:
            first = n
    assert first is not None, "the node latched before the rogue's first SYNC"
    # Each rogue SYNC that follows one of ours is a piece of evidence; when the rogue's
    # thread lags, a run of its SYNCs counts up and is partly taken for a restarted host.
    # Either way the evidence must add up within the window the node counts it over.
    can_config = load_config(hil_config).hal.can
    assert k + 1 - first <= can_config.sequence_window_ticks
    node_fault = node.wait_event("node_fault", timeout_s=5)
    assert node_fault["fault"] == "SEQUENCE"


def test_a_second_gripperd_on_the_bus_latches_a_sequence_fault_on_both_sides(
    tmp_path: Path, hil_config: Path, spawn: Any, candump: Any
) -> None:
    """A second `gripperd run` on the same bus made the first one's COMMANDs stale at the
    node, and nobody noticed.  Now the second latches `sequence` too, or refuses to start
    (its first read sees the first one's frames: exit 1, the fault logged).  While both
    stream, the first latches `sequence` and the node SEQUENCE; a second that refused
    after fewer frames than `sequence_max_errors` is a burst below the evidence limit,
    which the first may tolerate.  The node holds its coils off for the first one's FAULT
    heartbeat in any case."""
    dump = candump()
    node, run, client = start_connected(spawn, hil_config)
    enable_and_move(client)
    second_cfg = tmp_path / "second.yaml"
    data = yaml.safe_load(hil_config.read_text())
    data["control_socket"]["path"] = str(tmp_path / "second.sock")
    second_cfg.write_text(yaml.safe_dump(data))
    second = spawn("gripperd-2", "run", "--config", str(second_cfg))
    # the SEQUENCE class: foreign frames, or two different answers for one seq
    kinds = ("sequence", "node_sequence", "lvdt_conflict")
    fault = second.wait_event("fault", timeout_s=60)
    # On a host loaded enough that the VM's one CPU runs two gripperds, the node and
    # candump late, the second may first miss the node's heartbeats: a fault too, coils
    # off; the first one's own fault below still has to be of the SEQUENCE class.
    second_kinds = (*kinds, "heartbeat_timeout")
    assert any(k in str(fault.get("error", "")) for k in second_kinds), fault
    time.sleep(1.5)
    kept_running = second.popen.poll() is None
    s = client("status")
    if kept_running or s["state"] == "fault":
        s = wait_status(client, lambda s: s["state"] == "fault", timeout_s=60)
        assert s["fault"]["message"].startswith(kinds), s["fault"]
    else:  # refused at once: what it sent stayed below the limit, and nothing latched
        limit = load_config(hil_config).hal.can.sequence_max_errors
        assert s["diagnostics"]["foreign_frames"] < limit, s["diagnostics"]
        client("estop")  # the test goes on from a latched first gripperd, as above
        time.sleep(0.6)  # the node's heartbeats of the last 0.5 s show its coils off
    if kept_running:
        second.popen.send_signal(signal.SIGTERM)
    second.finish(timeout_s=30)
    assert second.popen.returncode in (0, 1)
    assert "Traceback" not in second.log_text()
    t1 = time.time()
    if kept_running:  # both streamed: the node saw it too
        assert node.wait_event("node_fault", timeout_s=5)["fault"] == "SEQUENCE"
    time.sleep(0.3)
    reset_and_move(client)  # the second one is gone: the first one resets and runs
    client.close()
    stop(run, node)
    beats = of(read_candump(dump), FrameId.HEARTBEAT_NODE, t1 - 0.5, t1)
    assert beats
    coils_off = {(NodeState.FAULT, FaultCode.SEQUENCE), (NodeState.IDLE, FaultCode.HOST_FAULT)}
    if not kept_running:  # the first one's e-stop above: the node stops for its peer
        coils_off.add((NodeState.ESTOP, FaultCode.ESTOP_REMOTE))
    assert {(b["State"], b["Fault"]) for b in beats} <= coils_off


def test_only_gripperds_reset_releases_the_nodes_estop(
    hil_config: Path, spawn: Any, candump: Any
) -> None:
    """A well-formed CLEAR from anyone released the node's own e-stop button."""
    dump = candump()
    node, run, client = start_connected(spawn, hil_config)
    enable_and_move(client)
    node.popen.send_signal(signal.SIGUSR1)  # the node's e-stop button
    wait_status(client, lambda s: s["state"] == "fault")
    for payload in ("00000001", "000001", "00000102", "00000203"):  # v2 and v1 CLEARs
        subprocess.run(["cansend", CHANNEL, f"001#{payload}"], check=True, timeout=10)
        time.sleep(0.05)
    time.sleep(0.3)
    s = client("status")
    assert s["state"] == "fault"
    # The node's e-stop still holds (a reset would release it: that is the point).
    assert "hal" in s["fault"]["causes"], "someone else's CLEAR released the node's e-stop"
    t_reset = time.time()
    assert client("reset") == {"ok": True, "state": "disabled"}  # gripperd's reset edge
    enable_and_move(client)
    client.close()
    stop(run, node)
    frames = read_candump(dump)
    clears = [c for c in of(frames, FrameId.ESTOP_GRIPPERD, t_reset - 0.01) if c["Action"] == 0]
    assert clears  # gripperd's CLEAR, echoing the node's heartbeat counter
    beats = [b["Counter"] for b in of(frames, FrameId.HEARTBEAT_NODE, t_reset - 0.5, t_reset + 0.1)]
    assert clears[0]["Challenge"] in beats


#: Identifiers a flood must not hit: a well-formed STOP, or a heartbeat that reports FAULT
#: or ESTOP, stops the gripper by design (docs/can-protocol.md, Emergency stop).
STOPPING_IDS = frozenset(
    {
        FrameId.ESTOP_GRIPPERD,
        FrameId.ESTOP_NODE,
        FrameId.HEARTBEAT_GRIPPERD,
        FrameId.HEARTBEAT_NODE,
    }
)


def flood(n: int, seed: int) -> list[can.Message]:
    """``n`` random classic frames (identifier, length, payload; seeded, so every run sends
    the same), none on ``STOPPING_IDS`` and no LVDT frame of the right length: one that
    carries the tick's seq is a second node, which latches ``lvdt_conflict`` by design."""
    rng = random.Random(seed)
    frames: list[can.Message] = []
    while len(frames) < n:
        ident = rng.randrange(0x800)
        data = rng.randbytes(rng.randrange(9))
        if ident in STOPPING_IDS or (ident in LVDT_IDS and len(data) == 8):
            continue
        frames.append(can.Message(arbitration_id=ident, data=data, is_extended_id=False))
    return frames


def stray(kind: str, seq: int) -> can.Message:
    """A stray frame of the right length on SYNC, COMMAND or LVDT_F0 for tick ``seq``."""
    if kind == "sync":
        return can.Message(
            arbitration_id=FrameId.SYNC, data=bytes([seq & 0xFF]), is_extended_id=False
        )
    if kind == "command":
        return command_frame(seq)
    return lvdt_frame(0, seq, [0, 0, 0], NodeState.ACTIVE)


def test_a_random_flood_latches_nothing_and_moves_no_finger(
    hil_config: Path, spawn: Any, candump: Any
) -> None:
    """The foreign-sender evidence is no false alarm: a flood hits gripperd's and the
    node's identifiers by chance (12 of 2048), one frame at a time; among it, stray
    frames of the right length 250 frames apart, their seq relative to the live tick:
    SYNCs at +1, +100, +3, +0 and -1, a COMMAND and an LVDT frame at +100.  A stray SYNC
    ahead used to count five pieces and latch ``sequence``; one at +3 made the node latch
    it; one at +0 or -1 was answered twice and latched ``lvdt_conflict``."""
    frames = flood(2000, seed=10)
    strays = {
        250: ("sync", 1),
        500: ("sync", 100),
        750: ("sync", 3),
        1000: ("command", 100),
        1250: ("sync", 0),
        1500: ("lvdt", 100),
        1750: ("sync", -1),
    }
    dump = candump()
    node, run, client = start_connected(spawn, hil_config)
    enable_and_hold(client)
    t0 = time.time()
    syncs = [{"can_id": FrameId.SYNC, "can_mask": 0x7FF, "extended": False}]
    with can.Bus(interface="socketcan", channel=CHANNEL, can_filters=syncs) as bus:
        live = 0
        for k, garbage in enumerate(frames):  # about 1 kHz, as `cangen -g 1`
            while (heard := bus.recv(0.0)) is not None:  # gripperd's SYNCs: the live tick
                if len(heard.data) == 1:
                    live = heard.data[0]
            kind, offset = strays.get(k, ("", 0))
            bus.send(stray(kind, live + offset) if kind else garbage, timeout=0.1)
            time.sleep(0.001)
    t1 = time.time()
    s = client("status")
    assert s["state"] == "enabled", s["fault"]
    client.close()
    stop(run, node)
    answers, last_sync = [], -1  # the node's: the flood's LVDT_F0 frames rarely match
    for ts, ident, data in read_candump(dump):
        if ident == FrameId.SYNC and len(data) == 1:
            last_sync = data[0]
        elif ident == FrameId.LVDT_F0 and len(data) == 8 and data[6] == last_sync:
            answers.append((ts, ident, data))
    finger0 = tilts_deg(answers, hil_config, t0, t1)
    # about 2000 at the full 1 kHz; the VM shares the host, and a loaded host slows it
    assert len(finger0) > 100
    seen = [ts for ts, _, _ in answers if t0 < ts < t1]
    quarter = 0.25 * (t1 - t0)
    assert seen[0] < t0 + quarter  # through the whole flood
    assert seen[-1] > t1 - quarter
    assert min(finger0) > 18.0
    assert max(finger0) < 22.0  # held at 20 deg within the chatter


# -- defect 13: the VM's profile runs in the VM -------------------------------------------------


def test_the_shipped_vm_profile_holds_a_pose_without_a_fault(hil_config: Path, spawn: Any) -> None:
    """config/vcan-vm.yaml as shipped (paths aside): 10 s enabled, holding, no fault.
    config/vcan.yaml latched an overrun fault within 6 s here."""
    node, run, client = start_connected(spawn, hil_config)
    enable_and_move(client)
    time.sleep(10.0)
    s = client("status")
    assert s["state"] == "enabled", s["fault"]
    assert s["loop"]["ticks"] > 1000  # it ran (slowly: the VM shares a busy host)
    client.close()
    stop(run, node)
