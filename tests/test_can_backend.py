"""The ``can`` backend on python-can's ``virtual`` bus, against a scripted node.

Every test runs on the ``virtual`` bus (a channel of its own) and again on SocketCAN
``vcan0`` where there is one (python-can's habit; here, inside the VM: ``make hil``
runs this file too).
The node is a second bus, in a thread (``Node``): it answers each SYNC with the frames
``Node.answer(seq)`` builds with the node-side encoders of ``hal.can.codec``, sends
heartbeats, and records every frame gripperd sends.  Timing figures are in
``bench/bench_can_latency.py``, not here.

python-can's ``virtual`` bus filters in software, with the filters ``open_bus`` sets: it
drops frames of other identifiers, extended frames and error frames (whose identifier
matches no filter).  SocketCAN's kernel filters drop the first two as well, but deliver
error frames.  Tests that need such frames to reach the backend open the bus without
filters (``unfiltered``), as a bus whose filters let everything through.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import functools
import json
import math
import os
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import pytest
from can.interfaces import virtual

from gripperd import compose
from gripperd.schema import GripperdConfig
from hal.can import codec
from hal.can import protocol as p
from hal.can.backend import CLEAR_RETRIES, IDLE_TICKS, SUPERVISOR_FAULT_CODES, CanBackend
from hal.can.bus import open_bus
from hal.can.config import CanConfig
from hal.can.counters import CanCounters
from hal.can.error_frames import (
    CAN_ERR_BUSOFF,
    CAN_ERR_CRTL,
    CAN_ERR_CRTL_ACTIVE,
    CAN_ERR_CRTL_TX_PASSIVE,
)
from hal.can.protocol import (
    CLASSIC,
    FD,
    LAYOUTS,
    EStopAction,
    FaultCode,
    FrameId,
    FrameSpec,
    Layout,
    LayoutSpec,
    NodeState,
)
from hal.errors import HalError, HalFaultError, HalTimeoutError
from hal.model.params import FingerParams
from hal.registry import backend_class
from hal.types import CoilCommand, Measurement
from tests.hal_support import coil_command

COUNTS_PER_M = FingerParams().lvdt_counts_per_m
M_PER_COUNT = 1.0 / COUNTS_PER_M
COUNTS = [1, -2, 300, -4000, 5000, -32767, 32767, 0, 12345]
HEARTBEAT_S = 0.02
NODE_TIMEOUT_S = 0.1
READ_TIMEOUT_S = 0.5  # generous: a loaded CI machine must not turn a round trip into a timeout

Answer = Callable[[int], list[can.Message]]


# -- frames, as the node builds them ------------------------------------------------------------


def frame(spec: FrameSpec | FrameId | int, data: bytes, **kw: Any) -> can.Message:
    """A node frame: 11-bit id, CAN FD with bit-rate switch when ``spec`` is an FD frame."""
    if isinstance(spec, FrameSpec):
        kw.setdefault("is_fd", spec.fd)
        kw.setdefault("bitrate_switch", spec.fd)
        spec = spec.frame_id
    kw.setdefault("is_extended_id", False)
    return can.Message(arbitration_id=int(spec), data=data, **kw)


def metres(counts: list[int]) -> list[float]:
    return [c / COUNTS_PER_M for c in counts]


def lvdt_frames(
    layout: LayoutSpec,
    seq: int,
    counts: list[int] = COUNTS,
    state: NodeState = NodeState.ACTIVE,
) -> list[can.Message]:
    """The node's answer to SYNC(seq): the readings ``counts``, exactly."""
    x = metres(counts)
    if layout.fd:
        return [frame(layout.lvdt[0], codec.encode_lvdt_all(seq, state, x, COUNTS_PER_M))]
    return [
        frame(spec, codec.encode_lvdt_finger(seq, state, f, x, COUNTS_PER_M))
        for f, spec in enumerate(layout.lvdt)
    ]


def heartbeat(
    state: NodeState, counter: int, fault: int = FaultCode.NONE, seq_errors: int = 0
) -> can.Message:
    return frame(FrameId.HEARTBEAT_NODE, codec.encode_heartbeat(state, fault, counter, seq_errors))


def error_frame(error_class: int, data: bytes = bytes(8)) -> can.Message:
    return can.Message(
        arbitration_id=error_class, is_error_frame=True, is_extended_id=False, data=data
    )


def expected_m(counts: list[int]) -> list[float]:
    """What the backend must decode: ``counts x (1 / counts_per_m)``, bit for bit."""
    return [c * M_PER_COUNT for c in counts]


# -- the node --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Chan:
    """Where a test runs: a python-can interface and channel."""

    interface: str
    name: str

    def bus(self) -> can.BusABC:
        """A bus that receives everything (CAN FD frames too)."""
        return can.Bus(interface=self.interface, channel=self.name, fd=True)


class Node:
    """A scripted node in a thread on ``chan``."""

    def __init__(self, chan: Chan, layout: LayoutSpec, *, heartbeats: bool = True) -> None:
        self.layout = layout
        self.bus = chan.bus()
        self.answer: Answer = lambda seq: lvdt_frames(layout, seq)
        self.heartbeats = heartbeats
        self.heartbeat_state = NodeState.ACTIVE
        self.heartbeat_fault: int = FaultCode.NONE
        self.heartbeat_seq_errors = 0
        self.freeze_counter = False
        self._heartbeat_lock = threading.Lock()  # report() never races a heartbeat in flight
        self.received: list[can.Message] = []
        self._stop = threading.Event()
        self._counter = 0
        self._thread = threading.Thread(target=self._run, name=f"node-{chan.name}", daemon=True)
        self._thread.start()

    def send(self, msg: can.Message) -> None:
        self.bus.send(msg)

    def report(self, state: NodeState, fault: int = FaultCode.NONE) -> None:
        """From now on every heartbeat says ``state`` and ``fault``: none built before this
        call is sent after it, and none carries one without the other."""
        with self._heartbeat_lock:
            self.heartbeat_state, self.heartbeat_fault = state, fault

    def reset_counter(self) -> None:
        """The heartbeat counter starts again from 1 (a restarted node)."""
        self._counter = 0

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.bus.shutdown()

    def frames(self, frame_id: int, at_least: int = 0, timeout_s: float = 2.0) -> list[can.Message]:
        """The frames of ``frame_id`` received so far, waiting for ``at_least`` of them."""
        t0 = time.monotonic()
        while True:
            got = [m for m in list(self.received) if m.arbitration_id == frame_id]
            if len(got) >= at_least or time.monotonic() - t0 > timeout_s:
                return got
            time.sleep(0.001)

    def _run(self) -> None:
        next_heartbeat = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if self.heartbeats and now >= next_heartbeat:
                self._send_heartbeat()
                next_heartbeat = now + HEARTBEAT_S
            msg = self.bus.recv(0.002)
            if msg is None:
                continue
            self.received.append(msg)
            if msg.arbitration_id == self.layout.sync.frame_id:
                for answer in self.answer(msg.data[0]):
                    self.bus.send(answer)

    def _send_heartbeat(self) -> None:
        with self._heartbeat_lock:
            if not self.freeze_counter:
                self._counter = (self._counter + 1) & 0xFF
            self.bus.send(
                heartbeat(
                    self.heartbeat_state,
                    self._counter,
                    self.heartbeat_fault,
                    self.heartbeat_seq_errors,
                )
            )


# -- fixtures --------------------------------------------------------------------------------


@pytest.fixture(autouse=True)
def _no_leaked_bus() -> Iterator[None]:
    """Fail a test that leaves a virtual bus open (python-can's own test-suite habit)."""
    before = set(virtual.channels)
    yield
    leaked = sorted(str(c) for c in set(virtual.channels) - before)
    assert not leaked, f"virtual buses left open on {leaked}"


VCAN = os.environ.get("GRIPPERD_HIL_CHANNEL", "vcan0")
HAVE_VCAN = Path(f"/sys/class/net/{VCAN}").exists()


@pytest.fixture(params=["virtual", "socketcan"] if HAVE_VCAN else ["virtual"])
def chan(request: pytest.FixtureRequest) -> Chan:
    if request.param == "virtual":
        return Chan("virtual", f"test-can-{uuid.uuid4().hex}")
    return Chan("socketcan", VCAN)


@pytest.fixture
def node(chan: Chan) -> Iterator[Node]:
    n = Node(chan, CLASSIC)
    yield n
    n.close()


def can_config(chan: Chan, layout: Layout = "classic", **kw: Any) -> CanConfig:
    return CanConfig(
        interface=chan.interface,
        channel=chan.name,
        layout=layout,
        heartbeat_period_s=kw.pop("heartbeat_period_s", HEARTBEAT_S),
        node_timeout_s=kw.pop("node_timeout_s", NODE_TIMEOUT_S),
        **kw,
    )


def make_backend(chan: Chan, layout: Layout = "classic", **kw: Any) -> CanBackend:
    cfg_keys = {
        k: kw.pop(k) for k in list(kw) if k in {f.name for f in dataclasses.fields(CanConfig)}
    }
    kw.setdefault("read_timeout_s", READ_TIMEOUT_S)
    return CanBackend(can_config(chan, layout, **cfg_keys), COUNTS_PER_M, **kw)


def unfiltered(cfg: CanConfig, receive_ids: Iterable[int]) -> can.BusABC:
    """A bus that receives everything: stands in for a bus whose filters let all through."""
    return can.Bus(interface=cfg.interface, channel=cfg.channel, fd=cfg.fd)


def no_answer(_seq: int) -> list[can.Message]:
    return []


def read_until_fault(backend: CanBackend, seconds: float = 5.0) -> HalFaultError:
    """Tick until a read raises ``HalFaultError`` (fail after ``seconds``); return it."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        try:
            backend.read(Measurement())
        except HalFaultError as exc:
            return exc
    pytest.fail(f"no fault within {seconds} s")


class ManualClock:
    """A monotonic clock the test moves by hand.  A read on it waits for its frames however
    long they take (its deadline never comes): use it where the node answers."""

    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


class StepClock(ManualClock):
    """A clock that moves ``step`` [s] each time it is read: a read's deadline comes after
    a known number of looks, whatever the machine's speed."""

    def __init__(self, step: float) -> None:
        super().__init__()
        self.step = step

    def __call__(self) -> float:
        self.t += self.step
        return self.t


def drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (msg := bus.recv(0.0)) is not None:
        out.append(msg)
    return out


@pytest.mark.skipif(not HAVE_VCAN, reason=f"no SocketCAN {VCAN}: the bus tests ran on virtual only")
def test_socketcan_variant_runs() -> None:
    """A marker: where this runs, every bus test below ran on vcan0 too."""


# -- registry and construction -----------------------------------------------------------------


def test_registered_as_can() -> None:
    assert backend_class("can") is CanBackend
    assert CanBackend.name == "can"


def test_created_from_its_section_and_the_context() -> None:
    cfg = GripperdConfig()
    can_cfg = dataclasses.replace(cfg.hal.can, interface="virtual", layout="fd")
    finger = dataclasses.replace(cfg.finger, lvdt_counts_per_m=1e6)
    cfg = dataclasses.replace(
        cfg, finger=finger, hal=dataclasses.replace(cfg.hal, backend="can", can=can_cfg)
    )
    backend = compose.backend(cfg)
    assert isinstance(backend, CanBackend)
    assert backend.config is can_cfg
    assert backend.layout is FD
    assert backend.read_timeout_s == cfg.hal.read_timeout_s
    assert backend.startup_grace_s == can_cfg.node_timeout_s
    assert not backend.is_open


def test_rejects_bad_settings() -> None:
    with pytest.raises(ValueError, match="counts_per_m"):
        CanBackend(CanConfig(), 0.0)
    with pytest.raises(ValueError, match="node_timeout_s"):
        CanBackend(CanConfig(heartbeat_period_s=0.1, node_timeout_s=0.1), COUNTS_PER_M)


def test_open_failure_is_a_fault() -> None:
    backend = CanBackend(CanConfig(interface="no_such_interface"), COUNTS_PER_M)
    with pytest.raises(HalFaultError) as err:
        backend.open()
    assert err.value.code == "bus_open"
    assert not backend.is_open


@pytest.mark.parametrize("layout", [CLASSIC, FD], ids=["classic", "fd"])
def test_lvdt_seq_is_the_second_last_byte(layout: LayoutSpec) -> None:
    """The backend peeks at the seq before decoding (a stale frame never touches ``out``)."""
    for msg in lvdt_frames(layout, 0xA5):
        assert len(msg.data) == layout.lvdt[0].length
        assert msg.data[-2] == 0xA5


# -- the tick -----------------------------------------------------------------------------------


@pytest.mark.parametrize("layout", ["classic", "fd"])
def test_tick_round_trip_decodes_the_exact_counts(chan: Chan, layout: Layout) -> None:
    spec = LAYOUTS[layout]
    node = Node(chan, spec)
    try:
        backend = make_backend(chan, layout)
        m = Measurement()
        with backend:
            for tick in range(1, 6):
                counts = [c // tick for c in COUNTS]
                node.answer = functools.partial(lvdt_frames, spec, counts=counts)
                t0 = time.time()
                backend.read(m)
                t1 = time.time()
                assert m.lvdt_m == expected_m(counts)
                assert m.seq == tick == backend.seq
                assert t0 <= m.t_s <= t1  # the LVDT frame's receive time, wall clock
                backend.write(coil_command(1, 2, 3, level=0.5))
        commands = node.frames(spec.command.frame_id, at_least=6)
        assert [c.data[0] for c in commands[:5]] == [1, 2, 3, 4, 5]
        got = CoilCommand()
        assert codec.decode_command(bytes(commands[0].data), got) == 1
        assert got.coil == [1, 2, 3]
        assert got.force_fraction == [128 / 255] * 3
        assert backend.counters.ticks == 5
        assert backend.counters.timeouts == 0
    finally:
        node.close()


def test_fd_layout_sends_fd_frames(chan: Chan) -> None:
    node = Node(chan, FD)
    try:
        backend = make_backend(chan, "fd")
        m = Measurement()
        with backend:
            backend.read(m)
            backend.write(coil_command(3, 0, 1))
            assert m.lvdt_m == expected_m(COUNTS)
        sync = node.frames(FrameId.SYNC_FD, at_least=1)[0]
        cmd = node.frames(FrameId.COMMAND_FD, at_least=2)[0]
        beat = node.frames(FrameId.HEARTBEAT_GRIPPERD)[0]
        assert sync.is_fd
        assert sync.bitrate_switch
        assert bytes(sync.data) == b"\x01"
        assert cmd.is_fd
        assert cmd.bitrate_switch
        assert len(cmd.data) == 5
        assert not beat.is_fd  # heartbeats are classic frames in both layouts
        assert not node.frames(FrameId.SYNC)
    finally:
        node.close()


def test_timeout_when_no_node_answers(chan: Chan, node: Node) -> None:
    node.answer = no_answer
    clock = StepClock(2.0**-8)  # ~4 ms per look at the clock
    backend = make_backend(chan, read_timeout_s=2.0**-5, clock=clock)
    with backend:
        t0 = clock.t
        with pytest.raises(HalTimeoutError):
            backend.read(Measurement())
        # it gave up once its clock had passed the timeout: 8 steps of 1/256 s, not fewer
        assert clock.t - t0 >= 2.0**-5
        node.answer = lambda seq: lvdt_frames(CLASSIC, seq)[:2]  # finger 2 never answers
        with pytest.raises(HalTimeoutError):
            backend.read(Measurement())
    assert backend.counters.timeouts == 2
    assert backend.counters.lvdt_missing == 3 + 1
    assert backend.counters.ticks == 0


def test_late_answers_of_a_timed_out_tick_are_stale(chan: Chan, node: Node) -> None:
    node.answer = no_answer
    backend = make_backend(chan, read_timeout_s=0.02)
    m = Measurement()
    with backend:
        with pytest.raises(HalTimeoutError):
            backend.read(m)
        node.answer = lambda seq: [
            *lvdt_frames(CLASSIC, seq - 1, [7] * 9),
            *lvdt_frames(CLASSIC, seq),
        ]
        backend.read(m, timeout_s=READ_TIMEOUT_S)
    assert m.lvdt_m == expected_m(COUNTS)
    assert m.seq == 2
    assert backend.counters.lvdt_stale == 3


def test_foreign_frames_are_counted_and_ignored(chan: Chan, node: Node) -> None:
    other = [9] * 9

    def answer(seq: int) -> list[can.Message]:
        good = lvdt_frames(CLASSIC, seq)
        return [
            lvdt_frames(CLASSIC, seq - 1, other)[0],  # stale, before the fresh one
            good[1],
            good[1],  # the same frame again: an identical copy
            frame(CLASSIC.lvdt[2], bytes(good[2].data[:7])),  # one byte short
            lvdt_frames(CLASSIC, seq + 3, other)[2],  # a seq not sent yet
            frame(0x123, bytes(8)),  # unknown identifier
            frame(CLASSIC.lvdt[0], bytes(good[0].data), is_extended_id=True),  # extended
            frame(FD.lvdt[0], bytes(20), is_fd=True),  # the other layout's frame
            good[0],
            lvdt_frames(CLASSIC, seq - 1, other)[0],  # stale, after the fresh one
            frame(FrameId.HEARTBEAT_NODE, bytes(3)),  # short heartbeat
            frame(FrameId.HEARTBEAT_NODE, bytes([9, 0, 1, 0])),  # unknown node state
            good[2],
        ]

    node.answer = answer
    backend = make_backend(chan, bus_factory=unfiltered)
    m = Measurement()
    with backend:
        backend.read(m)  # the tick's last frame comes last: read took in every other one
    assert m.lvdt_m == expected_m(COUNTS)
    c = backend.counters
    assert c.ticks == 1
    assert c.lvdt_stale == 2
    assert c.lvdt_repeated == 1
    assert c.lvdt_ahead == 1  # evidence of another master, but one is not a stream
    assert c.wrong_length == 2
    # extended, 0x123 and LVDT_FD; a classic SocketCAN socket never receives FD frames
    assert c.unknown_id == (3 if chan.interface == "virtual" else 2)
    assert c.bad_payload == 1
    assert c.sequence_errors == 4


def test_filters_of_open_bus_keep_foreign_frames_out(chan: Chan, node: Node) -> None:
    node.answer = lambda seq: [frame(0x123, bytes(8)), *lvdt_frames(CLASSIC, seq)]
    backend = make_backend(chan)
    with backend:
        backend.read(Measurement())
    assert backend.counters.unknown_id == 0
    assert backend.counters.ticks == 1


def test_invalid_readings_make_their_frame_nan_and_are_counted(chan: Chan, node: Node) -> None:
    counts = list(COUNTS)
    counts[4] = -32768  # LVDT_INVALID: finger 1's frame carries no measurement
    node.answer = lambda seq: lvdt_frames(CLASSIC, seq, counts)
    backend = make_backend(chan)
    m = Measurement()
    with backend:
        backend.read(m)
    assert all(math.isnan(x) for x in m.lvdt_m[3:6])
    assert m.lvdt_m[:3] + m.lvdt_m[6:] == expected_m(COUNTS[:3] + COUNTS[6:])
    assert backend.counters.lvdt_invalid == 1


# -- what counts as the tick's answer (issue 10, defects 10-12) ---------------------------------


def test_frames_queued_before_the_sync_are_no_measurement(chan: Chan, node: Node) -> None:
    """Defect 10: frames on the LVDT ids received before the SYNC they matched was sent
    (a flood, a stale queue) were taken as the measurement."""
    backend = make_backend(chan, read_timeout_s=READ_TIMEOUT_S)
    bogus = [7000] * 9
    m = Measurement()
    with backend:
        backend.read(m)
        for msg in lvdt_frames(CLASSIC, backend.seq + 1, bogus):  # the next tick's seq
            node.send(msg)
        time.sleep(0.05)  # in gripperd's receive queue before its SYNC goes out
        backend.read(m)
    assert m.lvdt_m == expected_m(COUNTS)  # the node's answer, not what was queued
    assert backend.counters.lvdt_early == 3
    assert backend.counters.ticks == 2


def test_a_frame_flagged_invalid_ahead_of_the_nodes_is_a_fault(chan: Chan, node: Node) -> None:
    """Defect 11: an LVDT frame flagged INVALID with the tick's seq, sent just ahead of
    the node's own, latched nothing: the backend took it (the first of its finger) and used
    its readings, and dropped the node's as a repeat.  Now its readings are NaN, and the
    node's own frame that follows is a second, different frame for the tick: a fault."""

    def answer(seq: int) -> list[can.Message]:
        good = lvdt_frames(CLASSIC, seq)
        forged = bytearray(good[0].data)
        forged[7] |= p.STATUS_LVDT_INVALID  # only the flag differs
        return [frame(CLASSIC.lvdt[0], bytes(forged)), *good]

    node.answer = answer
    backend = make_backend(chan)
    m = Measurement()
    with backend, pytest.raises(HalFaultError) as err:
        backend.read(m)
    assert err.value.code == "lvdt_conflict"
    assert "LVDT_F0" in err.value.message
    assert all(math.isnan(x) for x in m.lvdt_m[:3])  # what it took is no measurement
    assert backend.counters.lvdt_invalid == 1
    assert backend.counters.lvdt_conflicts == 1


def test_a_frame_flagged_invalid_is_nan_whatever_its_readings(chan: Chan, node: Node) -> None:
    def answer(seq: int) -> list[can.Message]:
        frames = lvdt_frames(CLASSIC, seq)
        flagged = bytearray(frames[2].data)
        flagged[7] |= p.STATUS_LVDT_INVALID
        return [*frames[:2], frame(CLASSIC.lvdt[2], bytes(flagged))]

    node.answer = answer
    backend = make_backend(chan)
    m = Measurement()
    with backend:
        backend.read(m)  # the supervisor latches measurement_invalid on the NaN
    assert m.lvdt_m[:6] == expected_m(COUNTS[:6])
    assert all(math.isnan(x) for x in m.lvdt_m[6:])


@pytest.mark.parametrize("layout", ["classic", "fd"])
def test_two_different_frames_for_one_tick_are_a_fault(chan: Chan, layout: Layout) -> None:
    spec = LAYOUTS[layout]
    node = Node(chan, spec)
    try:
        node.answer = lambda seq: [
            *lvdt_frames(spec, seq),
            lvdt_frames(spec, seq, [c + 1 for c in COUNTS])[-1],  # the same finger, other values
        ]
        backend = make_backend(chan, layout)
        with backend:
            err = read_until_fault(backend)
    finally:
        node.close()
    assert err.code == "lvdt_conflict"  # never resolved either way
    assert backend.counters.lvdt_conflicts == 1


def test_a_late_copy_differing_from_the_frame_taken_is_a_fault(chan: Chan, node: Node) -> None:
    backend = make_backend(chan)
    m = Measurement()
    with backend:
        backend.read(m)
        first = backend.seq
        # the next answer comes with a copy of the last tick's F2: identical, then not
        node.answer = lambda seq: [lvdt_frames(CLASSIC, first)[2], *lvdt_frames(CLASSIC, seq)]
        backend.read(m)
        assert backend.counters.lvdt_repeated == 1  # an identical late copy: harmless
        node.answer = lambda seq: [
            lvdt_frames(CLASSIC, seq - 1, [5] * 9)[2],
            *lvdt_frames(CLASSIC, seq),
        ]
        with pytest.raises(HalFaultError) as err:
            backend.read(m)
    assert err.value.code == "lvdt_conflict"
    assert f"for tick {first + 1}" in err.value.message


def test_the_worst_node_state_of_a_tick_counts(chan: Chan, node: Node) -> None:
    """Defect 12: a FAULT in one LVDT frame was overwritten by the next frame's ACTIVE."""
    node.answer = lambda seq: [
        lvdt_frames(CLASSIC, seq, state=NodeState.FAULT)[0],
        *lvdt_frames(CLASSIC, seq)[1:],
    ]
    backend = make_backend(chan)
    with backend, pytest.raises(HalFaultError) as err:
        backend.read(Measurement())
    assert err.value.code == "node_fault"
    assert backend.node.lvdt_state == NodeState.FAULT


# -- faults -------------------------------------------------------------------------------------


def test_bus_off_error_frame_is_a_fault(chan: Chan, node: Node) -> None:
    passive = bytes([0, CAN_ERR_CRTL_TX_PASSIVE, 0, 0, 0, 0, 0, 0])
    node.answer = lambda seq: [error_frame(CAN_ERR_CRTL, passive), *lvdt_frames(CLASSIC, seq)]
    backend = make_backend(chan, bus_factory=unfiltered)
    with backend:
        backend.read(Measurement())  # error-passive: counted, the tick completes
        assert backend.counters.error_passive == 1
        node.answer = lambda seq: [error_frame(CAN_ERR_BUSOFF), *lvdt_frames(CLASSIC, seq)]
        with pytest.raises(HalFaultError) as err:
            backend.read(Measurement())
        assert err.value.code == "bus_off"
        assert backend.state is NodeState.FAULT
        assert backend.fault == FaultCode.BUS_ERROR
    c = backend.counters
    assert (c.error_frames, c.error_controller, c.error_bus_off) == (2, 1, 1)


def test_diagnostics_report_the_bus_state_the_node_and_every_counter(
    chan: Chan, node: Node
) -> None:
    backend = make_backend(chan, bus_factory=unfiltered)
    assert backend.diagnostics()["bus_state"] == "closed"
    passive = bytes([0, CAN_ERR_CRTL_TX_PASSIVE, 0, 0, 0, 0, 0, 0])
    active = bytes([0, CAN_ERR_CRTL_ACTIVE, 0, 0, 0, 0, 0, 0])
    with backend:
        first = backend.diagnostics()
        assert (first["bus_state"], first["node_state"]) == ("error_active", "unknown")
        while backend.counters.node_heartbeats < 1:
            backend.read(Measurement())
        node.answer = lambda seq: [
            error_frame(CAN_ERR_CRTL, passive),
            frame(0x123, b"\x01"),  # nobody's identifier
            frame(FrameId.LVDT_F1, b"\x00\x01"),  # an LVDT frame of the wrong length
            *lvdt_frames(CLASSIC, seq),
        ]
        backend.read(Measurement())
        d = backend.diagnostics()
        assert json.loads(json.dumps(d, allow_nan=False)) == d  # flat and JSON-ready
        assert all(isinstance(v, (int, float, str, bool)) for v in d.values())
        assert set(CanCounters.__slots__) <= set(d)  # every counter, zero ones too
        assert (d["bus_state"], d["error_passive"], d["error_frames"]) == ("error_passive", 1, 1)
        assert (d["unknown_id"], d["wrong_length"], d["lvdt_stale"]) == (1, 1, 0)
        assert (d["node_state"], d["node_fault"]) == ("active", "none")
        assert (d["host_state"], d["host_fault"], d["estop_asserted"]) == ("idle", "none", False)
        assert (d["interface"], d["channel"]) == (chan.interface, chan.name)
        node.answer = lambda seq: [error_frame(CAN_ERR_CRTL, active), *lvdt_frames(CLASSIC, seq)]
        backend.read(Measurement())
        assert backend.diagnostics()["bus_state"] == "error_active"
        node.answer = lambda seq: lvdt_frames(CLASSIC, seq)
        node.report(NodeState.FAULT, FaultCode.LEAK)
        assert read_until_fault(backend).code == "node_leak"
        d = backend.diagnostics()
        assert (d["node_state"], d["node_fault"]) == ("fault", "leak")
    assert backend.diagnostics()["bus_state"] == "closed"


def test_error_frame_ids_never_pass_for_lvdt_frames(chan: Chan, node: Node) -> None:
    """Error class 0x30 (ACK | TRX) has LVDT_F0's identifier: still an error frame."""
    node.answer = lambda seq: [error_frame(0x30, bytes(8)), *lvdt_frames(CLASSIC, seq)]
    backend = make_backend(chan, bus_factory=unfiltered)
    m = Measurement()
    with backend:
        backend.read(m)
    assert m.lvdt_m == expected_m(COUNTS)
    assert backend.counters.error_ack == 1
    assert backend.counters.wrong_length == 0


def test_node_heartbeat_fault_is_a_fault(chan: Chan, node: Node) -> None:
    backend = make_backend(chan)
    with backend:
        backend.read(Measurement())
        node.report(NodeState.FAULT, FaultCode.LEAK)
        err = read_until_fault(backend)
        assert err.code == "node_leak"
        assert "FAULT" in err.message
        assert backend.node.fault_name == "LEAK"
        with pytest.raises(HalFaultError):  # a condition: raised while it holds
            backend.read(Measurement())
        node.report(NodeState.IDLE)
        node.answer = lambda seq: lvdt_frames(CLASSIC, seq, state=NodeState.IDLE)
        time.sleep(3 * HEARTBEAT_S)
        backend.read(Measurement())
        backend.read(Measurement())  # the node recovered: reads work again


def test_node_state_in_lvdt_frames_is_a_fault(chan: Chan, node: Node) -> None:
    node.answer = lambda seq: lvdt_frames(CLASSIC, seq, state=NodeState.ESTOP)
    backend = make_backend(chan)
    with backend, pytest.raises(HalFaultError) as err:
        backend.read(Measurement())
    assert err.value.code == "node_estop"  # the heartbeat (ACTIVE) has not said why
    assert backend.node.lvdt_state == NodeState.ESTOP


@pytest.mark.parametrize(
    ("reason", "code"),
    [(FaultCode.ESTOP_LOCAL, "estop"), (FaultCode.LEAK, "node_leak")],
    ids=["button", "leak"],
)
def test_node_estop_frame_is_a_fault(chan: Chan, node: Node, reason: int, code: str) -> None:
    """An e-stop for its reason; a node fault it announces (a leak) is that fault."""
    stop = frame(FrameId.ESTOP_NODE, codec.encode_estop(EStopAction.STOP, reason, 1))
    node.answer = lambda seq: [stop, *lvdt_frames(CLASSIC, seq)]
    backend = make_backend(chan)
    with backend, pytest.raises(HalFaultError) as err:
        backend.read(Measurement())
    assert err.value.code == code
    assert codec.fault_name(reason) in err.value.message


def test_malformed_estop_frames_are_counted_and_ignored(chan: Chan, node: Node) -> None:
    """Garbage on the e-stop id is no stop; a node that stops says so in its LVDT frames."""
    clear = codec.encode_estop(EStopAction.CLEAR, FaultCode.NONE, 1)
    node.answer = lambda seq: [
        frame(FrameId.ESTOP_NODE, b"\x07"),  # wrong length
        frame(FrameId.ESTOP_NODE, b"\x01\x00\x00"),  # a STOP of protocol version 1
        frame(FrameId.ESTOP_NODE, b"\x07\x00\x00\x00"),  # unknown action
        frame(FrameId.ESTOP_NODE, clear),  # CLEAR is gripperd's alone
        *lvdt_frames(CLASSIC, seq),
    ]
    backend = make_backend(chan)
    with backend:
        backend.read(Measurement())
    assert backend.counters.wrong_length == 2
    assert backend.counters.bad_payload == 2


def test_heartbeat_loss_is_a_fault(chan: Chan, node: Node) -> None:
    clock = ManualClock()
    backend = make_backend(chan, clock=clock)
    with backend:
        while backend.counters.node_heartbeats < 2:
            backend.read(Measurement())
        node.heartbeats = False
        time.sleep(5 * HEARTBEAT_S)  # one may be on its way: let it arrive
        backend.read(Measurement())
        last = backend.node.last_heartbeat_s
        assert last == clock.t  # heard on the backend's clock
        clock.t = last + NODE_TIMEOUT_S
        backend.read(Measurement())  # node_timeout_s after the last one: not yet
        clock.t += 2.0**-20
        with pytest.raises(HalFaultError) as err:
            backend.read(Measurement())
    assert err.value.code == "heartbeat_timeout"
    assert f"for {NODE_TIMEOUT_S:.3f} s" in err.value.message
    assert backend.fault == FaultCode.HEARTBEAT_TIMEOUT


def test_no_heartbeat_after_open_faults_after_the_grace(chan: Chan) -> None:
    node = Node(chan, CLASSIC, heartbeats=False)
    clock = ManualClock()
    try:
        backend = make_backend(chan, startup_grace_s=0.15, clock=clock)
        with backend:
            t_open = clock.t
            clock.t = t_open + 0.15
            backend.read(Measurement())  # the node answered SYNCs all along
            clock.t += 2.0**-20
            with pytest.raises(HalFaultError) as err:
                backend.read(Measurement())
        assert err.value.code == "heartbeat_timeout"
        assert "of open" in err.value.message
        assert backend.counters.ticks > 0
    finally:
        node.close()


def test_frozen_heartbeat_counter_does_not_feed_the_watchdog(chan: Chan, node: Node) -> None:
    node.freeze_counter = True
    backend = make_backend(chan)
    with backend:
        err = read_until_fault(backend)
    assert err.code == "heartbeat_timeout"
    assert backend.counters.node_heartbeats == 1
    assert backend.counters.node_heartbeat_stale >= 2


# -- sending ------------------------------------------------------------------------------------


class FlakyBus:
    """A bus whose ``send`` fails with ``error`` for the frames ``fail`` selects."""

    def __init__(self, bus: can.BusABC, error: Exception) -> None:
        self.bus = bus
        self.error = error
        self.fail: Callable[[can.Message], bool] = lambda _msg: False
        self.recvs = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.fail(msg):
            raise self.error
        self.bus.send(msg, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        self.recvs += 1
        return self.bus.recv(timeout)

    def shutdown(self) -> None:
        self.bus.shutdown()


def flaky_factory(error: Exception, made: list[FlakyBus]) -> Callable[..., Any]:
    def factory(cfg: CanConfig, receive_ids: Iterable[int]) -> Any:
        made.append(FlakyBus(open_bus(cfg, receive_ids), error))
        return made[-1]

    return factory


ENOBUFS_ERRORS = [
    can.CanOperationError("Failed to transmit: No buffer space available", errno.ENOBUFS),
    OSError(errno.ENOBUFS, "No buffer space available"),
    can.CanOperationError("Transmit buffer full"),
]


@pytest.mark.parametrize("error", ENOBUFS_ERRORS, ids=["can_enobufs", "oserror", "socket_full"])
def test_full_send_buffer_drops_the_frame(chan: Chan, node: Node, error: Exception) -> None:
    made: list[FlakyBus] = []
    backend = make_backend(chan, bus_factory=flaky_factory(error, made))
    m = Measurement()
    with backend:
        made[0].fail = lambda msg: msg.arbitration_id == FrameId.COMMAND
        for _ in range(3):
            backend.read(m)
            backend.write(coil_command(1, 1, 1))  # dropped, not raised
        made[0].fail = lambda msg: msg.arbitration_id == FrameId.SYNC
        recvs = made[0].recvs
        with pytest.raises(HalTimeoutError, match="SYNC dropped"):
            backend.read(m)
        assert made[0].recvs == recvs  # no wait for an answer never asked
        made[0].fail = lambda _msg: False
        backend.read(m)
        backend.write(coil_command(1, 1, 1))
    assert backend.counters.tx_dropped == 3 + 1
    assert backend.counters.ticks == 4
    commands = node.frames(FrameId.COMMAND, at_least=2)
    assert [c.data[0] for c in commands] == [5, 5]  # the tick's, then close's


def test_close_retries_a_dropped_coils_off_command(chan: Chan, node: Node) -> None:
    made: list[FlakyBus] = []
    error = can.CanOperationError("Failed to transmit: No buffer space available", errno.ENOBUFS)
    backend = make_backend(chan, bus_factory=flaky_factory(error, made))
    backend.open()
    backend.read(Measurement())
    backend.write(coil_command(1, 2, 3))
    failures = iter(range(3))  # the coils-off of close finds the buffer full three times
    made[0].fail = lambda msg: msg.arbitration_id == FrameId.COMMAND and next(failures, -1) >= 0
    backend.close()
    assert backend.counters.tx_dropped == 3
    commands = node.frames(FrameId.COMMAND, at_least=2)
    last = CoilCommand()
    codec.decode_command(bytes(commands[-1].data), last)
    assert last.coil == [0, 0, 0]


def test_other_send_errors_are_bus_faults(chan: Chan, node: Node) -> None:
    made: list[FlakyBus] = []
    error = can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN)
    backend = make_backend(chan, bus_factory=flaky_factory(error, made))
    with backend:
        made[0].fail = lambda _msg: True
        with pytest.raises(HalFaultError) as err:
            backend.read(Measurement())
        assert err.value.code == "bus_error"


def test_close_is_idempotent_and_commands_all_coils_off(chan: Chan, node: Node) -> None:
    backend = make_backend(chan)
    m = Measurement()
    backend.open()
    backend.open()  # opening an open backend does nothing
    backend.read(m)
    backend.write(coil_command(1, 2, 3))
    backend.close()
    backend.close()
    assert not backend.is_open
    with pytest.raises(HalError, match="not open"):
        backend.read(m)
    with pytest.raises(HalError, match="not open"):
        backend.estop()
    commands = node.frames(FrameId.COMMAND, at_least=2)
    assert len(commands) == 2
    last = CoilCommand()
    assert codec.decode_command(bytes(commands[-1].data), last) == 1  # the tick's seq
    assert last.coil == [0, 0, 0]


def test_reopen_starts_a_fresh_session(chan: Chan, node: Node) -> None:
    backend = make_backend(chan)
    m = Measurement()
    for _ in range(2):
        with backend:
            backend.read(m)
            backend.read(m)
        assert m.seq == 2
    assert backend.counters.ticks == 4  # counters are kept across sessions


# -- heartbeats and e-stop, on a clock moved by hand -----------------------------------------------


@pytest.fixture
def listener(chan: Chan) -> Iterator[can.BusABC]:
    bus = chan.bus()
    yield bus
    bus.shutdown()


def decoded_heartbeats(frames: list[can.Message]) -> list[codec.Heartbeat]:
    return [
        codec.decode_heartbeat(bytes(m.data))
        for m in frames
        if m.arbitration_id == FrameId.HEARTBEAT_GRIPPERD
    ]


# Periods and steps are binary fractions, so the hand-moved clock adds up exactly.
PERIOD = 0.125
STEP = 2.0**-10  # ~1 ms: a 1 kHz-ish tick


def test_heartbeats_at_the_configured_period(chan: Chan, listener: can.BusABC) -> None:
    clock = ManualClock()
    backend = make_backend(chan, heartbeat_period_s=PERIOD, node_timeout_s=10.0, clock=clock)
    with backend:
        beats = decoded_heartbeats(drain(listener))
        assert [(b.state, b.counter) for b in beats] == [(NodeState.IDLE, 1)]  # at open
        ticks = []
        for k in range(1, 1025):  # 1 s of ticks
            clock.t += STEP
            backend.write(CoilCommand())
            beats = decoded_heartbeats(drain(listener))
            if beats:
                ticks.append(k)
                assert [(b.state, b.fault) for b in beats] == [(NodeState.ACTIVE, 0)]
        assert ticks == [128 * i for i in range(1, 9)]  # every PERIOD / STEP ticks
        assert backend.counters.heartbeats_sent == 9


def test_late_ticks_restart_the_heartbeat_schedule(chan: Chan, listener: can.BusABC) -> None:
    clock = ManualClock()
    backend = make_backend(chan, heartbeat_period_s=PERIOD, node_timeout_s=10.0, clock=clock)
    with backend:
        drain(listener)
        clock.t += 3.5 * PERIOD  # three periods late: one heartbeat, not a burst of three
        backend.write(CoilCommand())
        backend.write(CoilCommand())
        assert len(decoded_heartbeats(drain(listener))) == 1
        clock.t += PERIOD / 2
        backend.write(CoilCommand())
        assert not decoded_heartbeats(drain(listener))
        clock.t += PERIOD / 2  # one period after the late one
        backend.write(CoilCommand())
        assert len(decoded_heartbeats(drain(listener))) == 1


@pytest.mark.slow
def test_read_sends_the_heartbeat_when_writes_stop(chan: Chan, node: Node) -> None:
    clock = ManualClock()
    backend = make_backend(chan, heartbeat_period_s=PERIOD, node_timeout_s=10.0, clock=clock)
    with backend:
        sent = []
        for k in range(1, 1025):  # 1 s of reads without a write
            clock.t += STEP
            before = backend.counters.heartbeats_sent
            backend.read(Measurement())
            if backend.counters.heartbeats_sent > before:
                sent.append(k)
        assert backend.counters.heartbeats_sent == 1 + len(sent)  # with the one of open
    # half a period overdue (when a write would have sent it), then every period
    assert sent == [192 + 128 * i for i in range(7)]
    # close's coils-off write sends the one due at 1024 steps
    beats = node.frames(FrameId.HEARTBEAT_GRIPPERD, at_least=9)
    assert len(beats) == backend.counters.heartbeats_sent == 9


def test_service_sends_heartbeats_and_watches_the_node(chan: Chan, listener: can.BusABC) -> None:
    clock = ManualClock()
    backend = make_backend(chan, heartbeat_period_s=PERIOD, node_timeout_s=3 * PERIOD, clock=clock)
    with backend:
        drain(listener)
        listener.send(heartbeat(NodeState.IDLE, 1))
        clock.t += PERIOD
        backend.service(0.05)
        assert backend.node.state == NodeState.IDLE
        assert backend.node.last_heartbeat_s == clock.t
        assert len(decoded_heartbeats(drain(listener))) == 1
        clock.t += 3 * PERIOD
        backend.service()  # node_timeout_s after the heartbeat: not yet
        clock.t += STEP
        with pytest.raises(HalFaultError) as err:
            backend.service()
        assert err.value.code == "heartbeat_timeout"
        beats = decoded_heartbeats(drain(listener))
        assert beats[-1].state == NodeState.IDLE  # the fault shows in the next heartbeat
        clock.t += PERIOD
        with pytest.raises(HalFaultError):
            backend.service()
        beats = decoded_heartbeats(drain(listener))
        assert (beats[-1].state, beats[-1].fault) == (NodeState.FAULT, FaultCode.HEARTBEAT_TIMEOUT)


def decoded_estops(frames: list[can.Message]) -> list[codec.EStop]:
    return [
        codec.decode_estop(bytes(m.data))
        for m in frames
        if m.arbitration_id == FrameId.ESTOP_GRIPPERD
    ]


def test_open_sends_no_estop_clear(chan: Chan, listener: can.BusABC) -> None:
    backend = make_backend(chan)
    with backend:
        assert not decoded_estops(drain(listener))


def test_estop_is_repeated_until_cleared(chan: Chan, listener: can.BusABC) -> None:
    clock = ManualClock()
    backend = make_backend(chan, heartbeat_period_s=PERIOD, node_timeout_s=10.0, clock=clock)
    with backend:
        drain(listener)
        assert backend.estop(FaultCode.LOOP_OVERRUN)
        assert decoded_estops(drain(listener)) == [
            codec.EStop(EStopAction.STOP, FaultCode.LOOP_OVERRUN, 1)
        ]
        clock.t += PERIOD
        backend.write(CoilCommand())
        frames = drain(listener)
        assert [e.action for e in decoded_estops(frames)] == [EStopAction.STOP]
        assert decoded_heartbeats(frames)[0].state == NodeState.ESTOP
        assert backend.clear_estop()
        assert decoded_estops(drain(listener)) == [
            codec.EStop(EStopAction.CLEAR, FaultCode.NONE, 3)
        ]
        clock.t += PERIOD
        backend.write(CoilCommand())
        frames = drain(listener)
        assert not decoded_estops(frames)
        assert decoded_heartbeats(frames)[0].state == NodeState.IDLE
        assert backend.counters.estops_sent == 3


# -- another sender on the bus (issue 10, defect 12) ----------------------------------------------


def sync_frame(seq: int) -> can.Message:
    return frame(CLASSIC.sync, codec.encode_sync(seq))


def reads_until_fault(backend: CanBackend, limit: int = 50) -> tuple[int, HalFaultError]:
    """Tick (read, write all off) until a read raises ``HalFaultError``: (reads, fault)."""
    for k in range(1, limit + 1):
        try:
            backend.read(Measurement())
        except HalFaultError as exc:
            return k, exc
        backend.write(CoilCommand())
    pytest.fail(f"no fault within {limit} reads")


def test_a_rogue_sync_stream_latches_sequence_within_a_few_ticks(chan: Chan, node: Node) -> None:
    """An old SYNC repeated after each of gripperd's (or a second gripperd): frames on
    gripperd's own identifiers that it did not send."""
    clock = ManualClock()
    node.answer = lambda seq: [sync_frame(seq - 10), *lvdt_frames(CLASSIC, seq)]
    backend = make_backend(chan, clock=clock)
    n = backend.config.sequence_max_errors
    with backend:
        reads, err = reads_until_fault(backend)
        assert err.code == "sequence"
        assert "gripperd's identifier 0x010" in err.message
        assert reads == n  # one foreign SYNC per tick
        assert backend.counters.foreign_frames == n
        assert backend.counters.sequence_faults == 1
        node.answer = lambda seq: lvdt_frames(CLASSIC, seq)  # the rogue stops
        window = backend.config.sequence_window_ticks
        for _ in range(window - 1):  # held until a whole window (ticks) without one
            with pytest.raises(HalFaultError, match="sequence"):
                backend.read(Measurement())
        backend.read(Measurement())  # the cause is gone


def test_lvdt_answers_to_syncs_gripperd_did_not_send_latch_sequence(chan: Chan, node: Node) -> None:
    clock = ManualClock()
    node.answer = lambda seq: [*lvdt_frames(CLASSIC, seq + 7)[:1], *lvdt_frames(CLASSIC, seq)]
    backend = make_backend(chan, clock=clock)
    with backend:
        reads, err = reads_until_fault(backend)
    assert (reads, err.code) == (backend.config.sequence_max_errors, "sequence")
    assert backend.counters.lvdt_ahead == reads


def test_a_rise_of_the_nodes_seq_errors_is_one_piece_of_evidence(chan: Chan, node: Node) -> None:
    """The node counts what it found out of sequence (gripperd used to ignore the count);
    a heartbeat's rise is one piece, however large: a forged one cannot latch alone."""
    clock = ManualClock()
    backend = make_backend(chan, clock=clock)
    n = backend.config.sequence_max_errors
    with backend:
        while backend.counters.node_heartbeats < 2:
            backend.read(Measurement())
        node.heartbeat_seq_errors = 100
        while backend.node.sequence_errors != 100:
            backend.read(Measurement())
        assert backend.counters.node_sequence_errors == 100
        # With n - 1 more pieces the window holds n: the rise counted one.
        node.answer = lambda seq: [sync_frame(seq - 10), *lvdt_frames(CLASSIC, seq)]
        reads, err = reads_until_fault(backend)
    assert err.code == "sequence"
    assert reads == n - 1


def run_with_one_stray_sync(chan: Chan, node: Node, stray: Answer) -> CanBackend:
    """2 x ``sequence_max_errors`` ticks.  Between the first tick's COMMAND and the next
    SYNC this thread sends ``stray(seq)`` (a stray SYNC and the node's answers to it; sent
    here, not by the node's thread, so that they are queued before the next SYNC on any
    bus and however loaded the machine); then the node adds ``n - 2`` single foreign
    frames (``n - 1`` pieces with the stray: one short of a latch)."""
    backend = make_backend(chan, clock=ManualClock())
    n = backend.config.sequence_max_errors
    strays = iter(range(n))
    first_seq: list[int] = []

    def answer(seq: int) -> list[can.Message]:
        k = next(strays, None)
        if k == 0:
            first_seq.append(seq)
        elif k is not None and k < n - 1:
            return [sync_frame(seq - 10), *lvdt_frames(CLASSIC, seq)]
        return lvdt_frames(CLASSIC, seq)

    node.answer = answer
    with backend:
        for tick in range(2 * n):
            backend.read(Measurement())
            backend.write(CoilCommand())
            if tick == 0:
                for msg in stray(first_seq[0]):
                    node.send(msg)
    assert backend.counters.foreign_frames == n - 1
    assert backend.counters.sequence_faults == 0
    return backend


@pytest.mark.parametrize(
    ("stray", "counter"),
    [
        # Ahead of gripperd's, answered by the node for each finger (they counted four).
        (lambda seq: [sync_frame(seq + 9), *lvdt_frames(CLASSIC, seq + 9)], "lvdt_ahead"),
        # gripperd's next seq: the answers arrive before gripperd's own SYNC (early).
        (lambda seq: [sync_frame(seq + 1), *lvdt_frames(CLASSIC, seq + 1)], "lvdt_early"),
    ],
    ids=["ahead", "next-tick"],
)
def test_one_stray_sync_is_one_piece_however_many_frames_answer_it(
    chan: Chan, node: Node, stray: Answer, counter: str
) -> None:
    """A stray SYNC and the node's three answers to it are one piece of evidence."""
    backend = run_with_one_stray_sync(chan, node, stray)
    assert getattr(backend.counters, counter) == 3


def test_a_forged_lvdt_stream_on_one_seq_ahead_still_latches_sequence(
    chan: Chan, node: Node
) -> None:
    """Answers to one foreign SYNC are one piece only as many as the node sends (one per
    LVDT frame id): a stream of forged frames repeating one seq ahead is evidence still."""
    clock = ManualClock()
    forged = lvdt_frames(CLASSIC, 60)[0]  # ahead of the first 60 ticks
    node.answer = lambda seq: [forged, forged, *lvdt_frames(CLASSIC, seq)]
    backend = make_backend(chan, clock=clock)
    n = backend.config.sequence_max_errors
    with backend:
        reads, err = reads_until_fault(backend)
    assert err.code == "sequence"
    assert reads <= 2 * n  # two forged frames a tick, one in three a piece


def test_a_restarted_nodes_seq_errors_are_no_rise(chan: Chan, node: Node) -> None:
    clock = ManualClock()
    node.heartbeat_seq_errors = 200
    backend = make_backend(chan, clock=clock)
    with backend:
        while backend.counters.node_heartbeats < 2:  # the first one is the reference
            backend.read(Measurement())
        node.heartbeats = False  # the node restarts: silent, then counting from 0 again
        time.sleep(5 * HEARTBEAT_S)
        clock.t += NODE_TIMEOUT_S + STEP
        node.heartbeat_seq_errors = 0
        node.reset_counter()
        node.heartbeats = True
        while backend.node.sequence_errors != 0:
            with contextlib.suppress(HalFaultError):  # heartbeat_timeout until it is back
                backend.service(0.01)
    assert backend.counters.node_sequence_errors == 0


def test_our_own_echoed_frames_are_not_foreign(chan: Chan, node: Node) -> None:
    clock = ManualClock()
    backend = make_backend(chan, clock=clock, receive_own_messages=True)
    with backend:
        for _ in range(3 * backend.config.sequence_max_errors):
            backend.read(Measurement())
            backend.write(coil_command(1, 2, 3))
    assert backend.counters.foreign_frames == 0


# -- the node must follow gripperd's commands ------------------------------------------------------


def test_an_idle_node_while_gripperd_commands_it_is_a_fault(chan: Chan, node: Node) -> None:
    """Its commands do not reach the node (stale, refused): it stays IDLE."""
    node.answer = lambda seq: lvdt_frames(CLASSIC, seq, state=NodeState.IDLE)
    backend = make_backend(chan, clock=ManualClock())
    with backend:
        reads, err = reads_until_fault(backend)
    assert err.code == "node_idle"
    assert reads == 1 + IDLE_TICKS  # the first read comes before any command


def test_a_node_reporting_command_timeout_while_commanded_is_that_fault(
    chan: Chan, node: Node
) -> None:
    node.report(NodeState.IDLE, FaultCode.COMMAND_TIMEOUT)
    node.answer = lambda seq: lvdt_frames(CLASSIC, seq, state=NodeState.IDLE)
    backend = make_backend(chan, clock=ManualClock())
    with backend:
        deadline = time.monotonic() + 2.0
        while backend.node.fault != FaultCode.COMMAND_TIMEOUT:  # the node's heartbeat says so
            assert time.monotonic() < deadline, "no heartbeat with COMMAND_TIMEOUT"
            backend.read(Measurement())
        _, err = reads_until_fault(backend)
    assert err.code == "node_command_timeout"
    assert "COMMAND_TIMEOUT" in err.message


def test_no_idle_fault_at_start_or_while_gripperd_is_faulted(chan: Chan, node: Node) -> None:
    answered: list[int] = []

    def answer(seq: int) -> list[can.Message]:
        state = NodeState.ACTIVE if answered else NodeState.IDLE  # IDLE until commanded
        answered.append(seq)
        return lvdt_frames(CLASSIC, seq, state=state)

    node.answer = answer
    backend = make_backend(chan, clock=ManualClock())
    with backend:
        for _ in range(10):
            backend.read(Measurement())
            backend.write(CoilCommand())
        backend.report_fault("envelope")  # the node refuses a faulted host's commands
        node.answer = lambda seq: lvdt_frames(CLASSIC, seq, state=NodeState.IDLE)
        for _ in range(10):
            backend.read(Measurement())
            backend.write(CoilCommand())
        backend.report_fault(None)  # reset: the node is IDLE until its next command
        node.answer = answer
        for _ in range(10):
            backend.read(Measurement())
            backend.write(CoilCommand())


# -- gripperd's state and its reset edge on the wire (issue 10, defects 8 and 12) -------------


def test_the_heartbeat_carries_gripperds_latched_fault_at_once(
    chan: Chan, listener: can.BusABC
) -> None:
    """Defect 8: HEARTBEAT_GRIPPERD said ACTIVE, fault 0 in every latched scenario."""
    clock = ManualClock()
    backend = make_backend(chan, heartbeat_period_s=PERIOD, node_timeout_s=10.0, clock=clock)
    with backend:
        backend.write(CoilCommand())
        clock.t += PERIOD
        backend.write(CoilCommand())
        assert [(b.state, b.fault) for b in decoded_heartbeats(drain(listener))] == [
            (NodeState.IDLE, 0),
            (NodeState.ACTIVE, 0),
        ]
        backend.report_fault("measurement_stale")  # the daemon latched: sent now
        assert [(b.state, b.fault) for b in decoded_heartbeats(drain(listener))] == [
            (NodeState.FAULT, FaultCode.LVDT_TIMEOUT)
        ]
        clock.t += PERIOD
        backend.write(CoilCommand())  # the loop goes on writing coils off
        assert backend.clear_estop()  # a reset whose cause still holds
        clock.t += PERIOD
        backend.write(CoilCommand())
        beats = decoded_heartbeats(drain(listener))
        assert [(b.state, b.fault) for b in beats] == [
            (NodeState.FAULT, FaultCode.LVDT_TIMEOUT)
        ] * 2
        backend.report_fault(None)  # the reset succeeded
        assert [b.state for b in decoded_heartbeats(drain(listener))] == [NodeState.IDLE]
        backend.write(CoilCommand())
        clock.t += PERIOD
        backend.write(CoilCommand())
        assert [(b.state, b.fault) for b in decoded_heartbeats(drain(listener))] == [
            (NodeState.ACTIVE, 0)
        ]
        backend.report_fault("estop", estop=True)  # an operator's stop from the socket
        assert [(b.state, b.fault) for b in decoded_heartbeats(drain(listener))] == [
            (NodeState.ESTOP, FaultCode.ESTOP_LOCAL)
        ]


def test_a_hal_fault_is_reported_with_the_backends_own_code(chan: Chan, node: Node) -> None:
    clock = ManualClock()
    backend = make_backend(chan, clock=clock)
    with backend:
        backend.read(Measurement())
        node.heartbeats = False
        clock.t += 1.0
        with pytest.raises(HalFaultError):
            backend.read(Measurement())
        backend.report_fault("hal")
        assert (backend.state, backend.fault) == (NodeState.FAULT, FaultCode.HEARTBEAT_TIMEOUT)


def test_every_supervisor_fault_has_a_wire_code() -> None:
    from gripperd.safety.supervisor import Fault  # noqa: PLC0415 - the daemon's layer, a test

    assert set(SUPERVISOR_FAULT_CODES) == {str(f) for f in Fault} - {"hal", "estop"}


def test_clear_echoes_the_nodes_challenge_and_is_repeated_while_it_stays_latched(
    chan: Chan, node: Node
) -> None:
    node.report(NodeState.ESTOP)
    backend = make_backend(chan, clock=ManualClock())
    with backend:
        while backend.counters.node_heartbeats < 2:
            with contextlib.suppress(HalFaultError):  # the node is latched: reads say so
                backend.read(Measurement())
        challenge = backend.node.counter
        backend.clear_estop()
        while backend.counters.clears_sent < 1 + CLEAR_RETRIES:
            with contextlib.suppress(HalFaultError):
                backend.service(0.01)
        node.report(NodeState.IDLE)
        for _ in range(10):
            with contextlib.suppress(HalFaultError):
                backend.service(0.01)
    clears = [
        e
        for e in decoded_estops(node.frames(FrameId.ESTOP_GRIPPERD, at_least=1 + CLEAR_RETRIES))
        if e.action is EStopAction.CLEAR
    ]
    assert len(clears) == 1 + CLEAR_RETRIES  # no more: its retries are spent
    assert clears[0].challenge == challenge
    assert [c.challenge for c in clears] == sorted({c.challenge for c in clears})  # new ones
    assert [c.counter for c in clears] == list(range(1, 2 + CLEAR_RETRIES))


def test_a_sync_the_bus_failed_to_send_is_no_tick(chan: Chan, node: Node) -> None:
    """After a link went down, the node must see the SYNC stream go on (+1), not jump."""
    made: list[FlakyBus] = []
    error = can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN)
    backend = make_backend(chan, bus_factory=flaky_factory(error, made))
    with backend:
        backend.read(Measurement())
        made[0].fail = lambda msg: msg.arbitration_id == FrameId.SYNC
        for _ in range(300):
            with pytest.raises(HalFaultError, match="bus_error"):
                backend.read(Measurement())
        assert backend.seq == 1
        made[0].fail = lambda _msg: False
        backend.read(Measurement())
    syncs = [m.data[0] for m in node.frames(FrameId.SYNC, at_least=2)]
    assert syncs == [1, 2]


@pytest.mark.slow
def test_report_fault_never_raises_on_a_bus_that_is_down(chan: Chan, node: Node) -> None:
    """A link down made the daemon's fault hook raise bus_error and end the loop."""
    made: list[FlakyBus] = []
    error = can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN)
    backend = make_backend(chan, bus_factory=flaky_factory(error, made))
    with backend:
        backend.read(Measurement())
        backend.write(CoilCommand())
        made[0].fail = lambda _msg: True
        backend.report_fault("hal")  # no exception
        assert backend.state is NodeState.FAULT
        made[0].fail = lambda _msg: False
        backend.read(Measurement())  # overdue: the heartbeat goes out with the next tick
    beats = decoded_heartbeats(node.frames(FrameId.HEARTBEAT_GRIPPERD, at_least=3))
    assert beats[-1].state is NodeState.FAULT


def test_a_state_change_heartbeat_the_buffer_dropped_goes_with_the_next_write(
    chan: Chan, listener: can.BusABC
) -> None:
    """After a reset the node must hear IDLE before gripperd's commands, not 100 ms later."""
    made: list[FlakyBus] = []
    error = can.CanOperationError("Failed to transmit: No buffer space available", errno.ENOBUFS)
    clock = ManualClock()
    backend = make_backend(
        chan,
        heartbeat_period_s=PERIOD,
        node_timeout_s=10.0,
        clock=clock,
        bus_factory=flaky_factory(error, made),
    )
    with backend:
        backend.report_fault("envelope")
        drain(listener)
        made[0].fail = lambda msg: msg.arbitration_id == FrameId.HEARTBEAT_GRIPPERD
        backend.report_fault(None)  # dropped: the send buffer was full
        made[0].fail = lambda _msg: False
        clock.t += STEP
        backend.write(CoilCommand())
        beats = decoded_heartbeats(drain(listener))
    assert [b.state for b in beats] == [NodeState.IDLE]
