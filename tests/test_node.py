"""The software gripper node (``gripperd node``): protocol, plant and safety.

The node class is driven directly through ``handle(msg, now)`` / ``poll(now)`` with a fake
clock, and end to end through ``serve`` and the CLI on python-can's ``virtual`` bus (a
unique channel per test).  The reference for the plant is a separate ``SimBackend`` of the
same configuration, run in parallel: the node must reproduce it tick for tick.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import itertools
import json
import math
import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import pytest
import structlog
import structlog.testing
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from gripperd import compose
from gripperd.commands import node as node_cli
from gripperd.commands.node import NodeConfigError, node_config_warnings
from gripperd.schema import GripperdConfig, load_config
from hal.can import codec
from hal.can import protocol as p
from hal.node.node import node_receive_ids, serve
from hal.node.safety import NodeSafety
from hal.types import CoilCommand, Measurement
from tests.hal_support import coil_command

ROOT = Path(__file__).resolve().parent.parent
PERIOD_S = 0.0005  # config/sim.yaml runs at 2 kHz
_channels = itertools.count()


def unique_channel() -> str:
    return f"test_node_{os.getpid()}_{next(_channels)}"


@functools.cache
def base_config() -> GripperdConfig:
    """config/sim.yaml: noise, +-30 % coil gains, lag, one tick of dead time."""
    return load_config(ROOT / "config" / "sim.yaml")


def with_can(cfg: GripperdConfig, **can_keys: Any) -> GripperdConfig:
    can_cfg = dataclasses.replace(cfg.hal.can, **can_keys)
    return dataclasses.replace(cfg, hal=dataclasses.replace(cfg.hal, can=can_cfg))


class Rig:
    """A started node on a fake clock; frames it sends are collected in ``sent``."""

    def __init__(self, cfg: GripperdConfig) -> None:
        self.cfg = cfg
        self.layout = p.LAYOUTS[cfg.hal.can.layout]
        self.now = 0.0
        self.sent: list[tuple[float, can.Message]] = []
        self.node = compose.node(cfg, lambda m: self.sent.append((self.now, m)))
        self.node.start(self.now)
        self.seq = -1
        self.host_counter = 0
        self.estop_counter = 0

    def feed(self, frame_id: int, data: bytes) -> list[can.Message]:
        """Hand one frame to the node; the frames it sent in answer."""
        before = len(self.sent)
        self.node.handle(
            can.Message(arbitration_id=frame_id, data=data, is_extended_id=False), self.now
        )
        return [m for _, m in self.sent[before:]]

    def sync(self) -> list[can.Message]:
        self.seq += 1
        return self.feed(self.layout.sync.frame_id, codec.encode_sync(self.seq))

    def command(self, *coils: int, seq: int | None = None, level: float = 1.0) -> None:
        cmd = coil_command(*coils, level=level)
        self.feed(
            self.layout.command.frame_id,
            codec.encode_command(self.seq if seq is None else seq, cmd),
        )

    def rotating_command(self, k: int) -> None:
        """A gentle open-loop command that keeps the fingers in their workspace."""
        coil = k % 3 + 1
        self.command(coil, coil, coil, level=0.2)

    def host_heartbeat(self, state: p.NodeState = p.NodeState.ACTIVE) -> None:
        self.feed(p.FrameId.HEARTBEAT_GRIPPERD, codec.encode_heartbeat(state, 0, self.host_counter))
        self.host_counter += 1

    def estop(self, action: p.EStopAction, *, challenge: int | None = None, fault: int = 0) -> None:
        """gripperd's ESTOP frame: its counter moves on; a CLEAR echoes the node's challenge."""
        self.estop_counter += 1
        echo = self.node.challenge if challenge is None else challenge
        self.feed(
            p.FrameId.ESTOP_GRIPPERD, codec.encode_estop(action, fault, self.estop_counter, echo)
        )

    def advance(self, dt: float) -> None:
        self.now += dt
        self.node.poll(self.now)

    def heartbeats(self) -> list[tuple[float, codec.Heartbeat]]:
        return [
            (t, codec.decode_heartbeat(bytes(m.data)))
            for t, m in self.sent
            if m.arbitration_id == p.FrameId.HEARTBEAT_NODE
        ]

    def state(self) -> p.NodeState:
        return self.node.state

    def fault(self) -> p.FaultCode:
        return self.node.fault

    @property
    def held_coils(self) -> tuple[int, int, int]:
        h = self.node.sim.actuators.held
        return (h[0], h[1], h[2])


def decode_answer(
    layout: p.LayoutSpec, frames: list[can.Message], out: Measurement
) -> set[tuple[int, int]]:
    """Decode a SYNC's answer into ``out``; the set of (seq, status) pairs it carried."""
    m_per_count = 1.0 / base_config().finger.lvdt_counts_per_m
    tags: set[tuple[int, int]] = set()
    if layout.fd:
        (frame,) = frames
        tags.add(codec.decode_lvdt_all(bytes(frame.data), out, m_per_count))
    else:
        for finger, frame in enumerate(frames):
            tags.add(codec.decode_lvdt_finger(bytes(frame.data), finger, out, m_per_count))
    return tags


def counts(lvdt_m: list[float]) -> list[int]:
    cpm = base_config().finger.lvdt_counts_per_m
    return [codec.to_counts(x, cpm) for x in lvdt_m]


@pytest.fixture
def rig() -> Rig:
    return Rig(base_config())


@pytest.fixture(autouse=True)
def _no_leaked_structlog_config() -> Iterator[None]:
    yield
    structlog.reset_defaults()


# -- physics: SYNC -> LVDT frames equal to the sim backend's own read -------------------------


@pytest.mark.parametrize("layout", ["classic", "fd"])
def test_sync_answers_with_the_sim_backends_readings(layout: str) -> None:
    cfg = with_can(base_config(), layout=layout)
    rig = Rig(cfg)
    spec = rig.layout
    ref = compose.sim_backend(cfg)
    ref.open()
    ref_m, got = Measurement(), Measurement()
    rng = random.Random(3)
    for k in range(300):  # past the u8 wrap of seq
        frames = rig.sync()
        ref.read(ref_m)
        assert [f.arbitration_id for f in frames] == list(spec.lvdt_ids)
        assert [len(f.data) for f in frames] == [s.length for s in spec.lvdt]
        assert all(f.is_fd == spec.fd and not f.is_extended_id for f in frames)
        state = p.NodeState.IDLE if k == 0 else p.NodeState.ACTIVE
        assert decode_answer(spec, frames, got) == {(k & 0xFF, codec.lvdt_status(state))}
        assert counts(got.lvdt_m) == counts(ref_m.lvdt_m)
        assert got.lvdt_m == pytest.approx(ref_m.lvdt_m, abs=1e-12)
        # the same one-hot command on both sides, through the wire's force levels
        cmd = coil_command(*(rng.randrange(4) for _ in range(3)), level=rng.random())
        payload = codec.encode_command(k, cmd)
        rig.feed(spec.command.frame_id, payload)
        codec.decode_command(payload, cmd)
        ref.write(cmd)
        if k % 200 == 0:
            rig.host_heartbeat()
        rig.advance(PERIOD_S)
    for f in range(3):
        assert rig.node.sim.true_state(f) == ref.true_state(f)
    assert rig.node.counters.commands_applied == 300
    assert rig.node.sequence_errors == 0
    ref.close()


# -- commands ---------------------------------------------------------------------------------


def test_in_sequence_command_is_applied_out_of_sequence_ignored(rig: Rig) -> None:
    rig.command(1, 2, 3, seq=0)  # before any SYNC
    assert rig.held_coils == (0, 0, 0)
    rig.sync()
    rig.sync()  # seq 1
    rig.command(1, 2, 3, seq=0)  # answers the previous SYNC: stale
    rig.command(3, 3, 3, seq=200)
    assert rig.held_coils == (0, 0, 0)
    assert rig.state() == p.NodeState.IDLE
    assert rig.node.counters.commands_stale == 3
    rig.command(1, 2, 3)  # seq 1
    assert rig.held_coils == (1, 2, 3)
    assert rig.state() == p.NodeState.ACTIVE
    assert rig.node.counters.commands_applied == 1
    # the next SYNC's answer carries the state
    frames = rig.sync()
    assert {codec.status_state(f.data[-1]) for f in frames} == {p.NodeState.ACTIVE}
    assert rig.node.sequence_errors == 3


def test_a_second_different_command_of_a_tick_drops_the_coils(rig: Rig) -> None:
    """Two senders: the node cannot tell gripperd's command, so neither drives the coils."""
    rig.host_heartbeat()
    rig.sync()
    rig.command(1, 1, 1)
    rig.command(1, 1, 1)  # the same again: a harmless duplicate
    assert rig.held_coils == (1, 1, 1)
    rig.command(3, 3, 3)  # another sender's command for the same SYNC (it won before)
    assert rig.held_coils == (0, 0, 0)
    rig.command(3, 3, 3)
    assert rig.held_coils == (0, 0, 0)  # for the rest of the tick
    c = rig.node.counters
    assert (c.commands_applied, c.commands_repeated, c.commands_conflicting) == (1, 1, 2)
    assert rig.state() == p.NodeState.ACTIVE  # below sequence_max_errors: not latched
    rig.sync()
    rig.command(2, 2, 2)  # the next tick's first command drives the coils again
    assert rig.held_coils == (2, 2, 2)
    rig.command(0, 0, 0, seq=rig.seq - 1)  # stale, but all off is always safe
    assert rig.held_coils == (0, 0, 0)
    assert rig.node.counters.commands_stale == 1


def test_malformed_commands_are_counted_and_ignored(rig: Rig) -> None:
    rig.sync()
    cid = rig.layout.command.frame_id
    good = codec.encode_command(rig.seq, coil_command(1, 2, 3))
    rig.feed(cid, good[:4])  # too short
    rig.feed(cid, good + b"\x00")  # too long
    rig.feed(cid, bytes([rig.seq, 0xC0 | good[1], 255, 255, 255]))  # reserved coil bits
    rig.feed(0x7FE, good)  # an id nobody uses
    rig.node.handle(can.Message(arbitration_id=cid, data=good, is_extended_id=True), rig.now)
    rig.node.handle(
        can.Message(arbitration_id=cid, is_extended_id=False, is_remote_frame=True, dlc=5), rig.now
    )
    rig.node.handle(can.Message(is_error_frame=True), rig.now)
    assert rig.held_coils == (0, 0, 0)
    c = rig.node.counters
    assert (c.bad_frames, c.unknown_frames, c.error_frames) == (4, 2, 1)
    assert c.ignored == 7
    rig.feed(cid, good)  # the valid one of this tick is still accepted
    assert rig.held_coils == (1, 2, 3)


# -- safety -----------------------------------------------------------------------------------


def test_command_timeout_drops_the_coils_and_commands_resume(rig: Rig) -> None:
    timeout = rig.cfg.hal.can.command_timeout_s
    rig.sync()
    rig.command(1, 2, 3)
    t_cmd = rig.now
    for _ in range(5):  # the forces build up
        rig.sync()
    assert all(max(rig.node.sim.coil_forces_n(f)) > 1.0 for f in range(3))
    rig.advance(timeout - 1e-6)
    assert rig.state() == p.NodeState.ACTIVE
    assert rig.held_coils == (1, 2, 3)
    rig.now = t_cmd + timeout
    rig.node.poll(rig.now)
    assert rig.state() == p.NodeState.IDLE
    assert rig.fault() == p.FaultCode.COMMAND_TIMEOUT
    assert rig.held_coils == (0, 0, 0)
    for _ in range(40):  # dead time, then the lag (1 ms) lets the forces decay
        frames = rig.sync()
    assert {codec.status_state(f.data[-1]) for f in frames} == {p.NodeState.IDLE}
    assert all(max(rig.node.sim.coil_forces_n(f)) < 1e-6 for f in range(3))
    rig.host_heartbeat()
    rig.advance(rig.node.next_deadline() - rig.now)  # the next node heartbeat
    beat = rig.heartbeats()[-1][1]
    assert (beat.state, beat.fault) == (p.NodeState.IDLE, p.FaultCode.COMMAND_TIMEOUT)
    assert rig.node.counters.command_timeouts == 1
    # not latched: a valid command resumes
    rig.sync()
    rig.command(3, 0, 1)
    assert (rig.state(), rig.fault()) == (p.NodeState.ACTIVE, p.FaultCode.NONE)
    assert rig.held_coils == (3, 0, 1)


def test_commands_keep_the_command_watchdog_fed(rig: Rig) -> None:
    for k in range(200):  # 0.1 s of ticks, well past the 10 ms timeout
        rig.sync()
        rig.rotating_command(k)
        rig.advance(PERIOD_S)
        if rig.node.counters.syncs % 100 == 0:
            rig.host_heartbeat()
    assert rig.state() == p.NodeState.ACTIVE
    assert rig.node.counters.command_timeouts == 0


def test_lost_host_heartbeat_drops_the_coils_until_it_returns(rig: Rig) -> None:
    node_timeout = rig.cfg.hal.can.node_timeout_s
    rig.host_heartbeat()
    rig.sync()
    rig.command(2, 2, 2)
    # commands keep coming, but the host's heartbeat counter is frozen: as dead as silent
    every = round(rig.cfg.hal.can.heartbeat_period_s / PERIOD_S)
    for k in range(int(node_timeout / PERIOD_S) + 2):
        rig.sync()
        rig.rotating_command(k)
        if k % every == 0:
            frozen = codec.encode_heartbeat(p.NodeState.ACTIVE, 0, 0)
            rig.feed(p.FrameId.HEARTBEAT_GRIPPERD, frozen)
        rig.advance(PERIOD_S)
    assert rig.fault() == p.FaultCode.HEARTBEAT_TIMEOUT
    assert rig.state() == p.NodeState.IDLE
    assert rig.held_coils == (0, 0, 0)
    assert rig.node.counters.host_heartbeats_stale > 0
    rig.sync()
    rig.command(1, 1, 1)  # refused without the host's heartbeat
    assert rig.held_coils == (0, 0, 0)
    assert rig.node.counters.commands_refused >= 1
    rig.host_heartbeat()  # counter 1: the host is back
    assert rig.fault() == p.FaultCode.NONE
    rig.sync()
    rig.command(1, 1, 1)
    assert rig.held_coils == (1, 1, 1)
    assert rig.state() == p.NodeState.ACTIVE
    assert rig.node.counters.host_timeouts == 1


def test_a_restarted_host_is_accepted_at_once_after_a_loss(rig: Rig) -> None:
    for _ in range(50):
        rig.host_heartbeat()
    rig.advance(rig.cfg.hal.can.node_timeout_s + 0.01)
    assert rig.fault() == p.FaultCode.HEARTBEAT_TIMEOUT
    rig.host_counter = 0  # gripperd restarted: its counter starts again, behind the last one
    rig.host_heartbeat()
    assert rig.fault() == p.FaultCode.NONE
    rig.sync()
    rig.command(1, 2, 3)
    assert rig.state() == p.NodeState.ACTIVE


def test_estop_latches_until_clear(rig: Rig) -> None:
    rig.host_heartbeat()
    rig.sync()
    rig.command(1, 2, 3)
    rig.estop(p.EStopAction.STOP)
    assert rig.held_coils == (0, 0, 0)
    assert (rig.state(), rig.fault()) == (p.NodeState.ESTOP, p.FaultCode.ESTOP_REMOTE)
    ticks = rig.node.sim.ticks
    for _ in range(50):  # the plant keeps running, commands are refused
        frames = rig.sync()
        rig.command(1, 2, 3)
        rig.advance(PERIOD_S)
    assert rig.node.sim.ticks == ticks + 50
    assert {codec.status_state(f.data[-1]) for f in frames} == {p.NodeState.ESTOP}
    assert rig.held_coils == (0, 0, 0)
    assert rig.state() == p.NodeState.ESTOP  # no timeout or command unlatches it
    rig.advance(rig.node.next_deadline() - rig.now)
    assert rig.heartbeats()[-1][1].state == p.NodeState.ESTOP
    rig.estop(p.EStopAction.STOP)  # repeated while asserted: still the same stop
    rig.estop(p.EStopAction.CLEAR)
    assert (rig.state(), rig.fault()) == (p.NodeState.IDLE, p.FaultCode.NONE)
    rig.sync()
    rig.command(1, 2, 3)
    assert rig.held_coils == (1, 2, 3)
    assert rig.node.counters.estops == 2


def test_the_nodes_own_estop_button_latches_and_tells_gripperd(rig: Rig) -> None:
    rig.host_heartbeat()
    rig.sync()
    rig.command(1, 2, 3)
    before = len(rig.sent)
    rig.node.local_estop()
    assert rig.held_coils == (0, 0, 0)
    assert (rig.state(), rig.fault()) == (p.NodeState.ESTOP, p.FaultCode.ESTOP_LOCAL)
    stops = [m for _, m in rig.sent[before:] if m.arbitration_id == p.FrameId.ESTOP_NODE]
    assert len(stops) == 1
    stop = codec.decode_estop(bytes(stops[0].data))
    assert (stop.action, stop.fault) == (p.EStopAction.STOP, p.FaultCode.ESTOP_LOCAL)
    frames = rig.sync()
    rig.command(1, 2, 3)
    assert rig.held_coils == (0, 0, 0)  # commands refused while latched
    assert {codec.status_state(f.data[-1]) for f in frames} == {p.NodeState.ESTOP}
    rig.estop(p.EStopAction.CLEAR)  # gripperd's reset edge
    assert rig.state() == p.NodeState.IDLE
    rig.sync()
    rig.command(1, 2, 3)
    assert rig.held_coils == (1, 2, 3)


def test_a_malformed_estop_frame_is_ignored_like_any_other(rig: Rig) -> None:
    rig.sync()
    rig.command(1, 1, 1)
    rig.feed(p.FrameId.ESTOP_GRIPPERD, b"\x01")  # too short
    rig.feed(p.FrameId.ESTOP_GRIPPERD, bytes([7, 0, 0]))  # no such action
    assert (rig.state(), rig.fault()) == (p.NodeState.ACTIVE, p.FaultCode.NONE)
    assert rig.held_coils == (1, 1, 1)
    assert rig.node.counters.bad_frames == 2


def test_plant_fault_latches_fault_with_invalid_readings(rig: Rig) -> None:
    rig.sync()
    rig.command(1, 1, 1)
    # the real plant leaves the hemisphere: |p| near 1, moving outwards fast
    rig.node.sim.plants[0].set_state((0.9999, 0.0), (500.0, 0.0))
    frames = rig.sync()
    assert rig.state() == p.NodeState.FAULT
    assert rig.held_coils == (0, 0, 0)
    estop, *frames = frames  # the e-stop goes out first, then the answer
    assert estop.arbitration_id == p.FrameId.ESTOP_NODE
    assert [f.arbitration_id for f in frames] == list(rig.layout.lvdt_ids)
    out = Measurement()
    ((seq, status),) = decode_answer(rig.layout, frames, out)
    assert seq == rig.seq
    assert codec.status_state(status) == p.NodeState.FAULT
    assert codec.status_invalid(status)
    estops = [m for _, m in rig.sent if m.arbitration_id == p.FrameId.ESTOP_NODE]
    assert codec.decode_estop(bytes(estops[0].data))[:2] == (
        p.EStopAction.STOP,
        p.FaultCode.INTERNAL,
    )
    rig.command(1, 1, 1)
    assert rig.held_coils == (0, 0, 0)
    rig.advance(1.0)  # no timeout unlatches it
    assert rig.state() == p.NodeState.FAULT
    assert rig.heartbeats()[-1][1][:2] == (p.NodeState.FAULT, p.FaultCode.INTERNAL)
    rig.host_heartbeat()  # the host is alive (a CLEAR counts only then)
    rig.estop(p.EStopAction.CLEAR)  # the reset edge: a fresh experiment
    assert rig.state() == p.NodeState.IDLE
    assert rig.node.sim.ticks == 0
    frames = rig.sync()
    assert not any(codec.status_invalid(f.data[-1]) for f in frames)


def test_safety_watchdogs_are_not_armed_before_start_or_while_idle() -> None:
    s = NodeSafety(0.01, 0.3)
    assert s.state == p.NodeState.BOOT
    assert not s.accepts_commands
    s.start(10.0)
    assert s.check(10.2) is None  # IDLE: no command watchdog
    assert s.next_deadline() == pytest.approx(10.3)
    assert s.check(10.3) == p.FaultCode.HEARTBEAT_TIMEOUT
    assert s.check(11.0) is None  # reported once


# -- defence in depth: the host's state, the node's own limits, foreign senders ----------------


def quiet(rig: Rig) -> None:
    """A whole sequence window of ticks (gripperd's SYNCs and COMMANDs) without evidence."""
    for _ in range(rig.cfg.hal.can.sequence_window_ticks):
        rig.sync()
        rig.command(0, 0, 0)
        rig.advance(PERIOD_S)


def estops_sent(rig: Rig, since: int = 0) -> list[codec.EStop]:
    return [
        codec.decode_estop(bytes(m.data))
        for _, m in rig.sent[since:]
        if m.arbitration_id == p.FrameId.ESTOP_NODE
    ]


def answer_states(frames: list[can.Message]) -> set[int]:
    return {codec.status_state(f.data[-1]) for f in frames}


def test_a_faulted_host_makes_the_node_drop_its_coils_and_refuse_every_command(rig: Rig) -> None:
    """Issue 10, defect 8: a second sender drove the fingers while gripperd was faulted."""
    rig.host_heartbeat(p.NodeState.ACTIVE)
    rig.sync()
    rig.command(1, 2, 3)
    assert rig.held_coils == (1, 2, 3)
    rig.host_heartbeat(p.NodeState.FAULT)  # gripperd latched a fault
    assert rig.held_coils == (0, 0, 0)
    assert (rig.state(), rig.fault()) == (p.NodeState.IDLE, p.FaultCode.HOST_FAULT)
    for _ in range(100):
        frames = rig.sync()
        rig.command(3, 3, 3)  # whoever sends it, first of its tick or not
        assert rig.held_coils == (0, 0, 0)
        rig.advance(PERIOD_S)
    assert answer_states(frames) == {p.NodeState.IDLE}
    assert rig.node.counters.commands_refused == 100
    rig.host_heartbeat(p.NodeState.ESTOP)  # an e-stop is a fault of the host too
    rig.sync()
    rig.command(3, 3, 3)
    assert rig.held_coils == (0, 0, 0)
    rig.advance(rig.node.next_deadline() - rig.now)
    beat = rig.heartbeats()[-1][1]
    assert (beat.state, beat.fault) == (p.NodeState.IDLE, p.FaultCode.HOST_FAULT)
    assert all(max(rig.node.sim.coil_forces_n(f)) < 1e-6 for f in range(3))
    rig.host_heartbeat(p.NodeState.IDLE)  # gripperd's reset: not latched on the node
    assert rig.fault() == p.FaultCode.NONE
    rig.sync()
    rig.command(1, 2, 3)
    assert rig.held_coils == (1, 2, 3)
    assert rig.state() == p.NodeState.ACTIVE
    assert rig.node.counters.host_faults == 1


def test_a_second_sender_of_commands_latches_sequence_within_a_few_ticks(rig: Rig) -> None:
    """Issue 10, defect 8: commands repeated after gripperd's were applied (last one won)."""
    n = rig.cfg.hal.can.sequence_max_errors
    rig.host_heartbeat()
    start = rig.node.sim.true_state(0)
    ticks = 0
    while rig.state() != p.NodeState.FAULT:
        ticks += 1
        assert ticks <= n, "no SEQUENCE fault"
        rig.sync()
        rig.command(0, 0, 0)  # gripperd
        rig.command(3, 3, 3)  # the other sender, after it
        assert rig.held_coils == (0, 0, 0)
        rig.advance(PERIOD_S)
    assert ticks == n  # one piece of evidence per tick
    assert rig.fault() == p.FaultCode.SEQUENCE
    (stop,) = estops_sent(rig)
    assert (stop.action, stop.fault) == (p.EStopAction.STOP, p.FaultCode.SEQUENCE)
    rig.sync()
    rig.command(3, 3, 3)
    assert rig.held_coils == (0, 0, 0)  # latched: refused
    end = rig.node.sim.true_state(0)
    assert math.hypot(end[0] - start[0], end[1] - start[1]) < 1e-3  # the finger never moved


def test_a_rogue_stale_sync_stream_latches_sequence(rig: Rig) -> None:
    """Issue 10, defect 12: an old SYNC repeated after each of gripperd's made its commands
    stale at the node, and nothing noticed."""
    rig.host_heartbeat()
    rig.sync()
    old = rig.seq
    ticks = 0
    while rig.state() != p.NodeState.FAULT:
        ticks += 1
        assert ticks <= rig.cfg.hal.can.sequence_max_errors, "no SEQUENCE fault"
        rig.sync()
        rig.feed(rig.layout.sync.frame_id, codec.encode_sync(old))  # the rogue's
        rig.command(1, 1, 1)  # gripperd's: stale now
        rig.advance(PERIOD_S)
    assert rig.fault() == p.FaultCode.SEQUENCE
    c = rig.node.counters
    assert c.syncs_stale + c.commands_stale >= rig.cfg.hal.can.sequence_max_errors
    rig.advance(rig.node.next_deadline() - rig.now)
    beat = rig.heartbeats()[-1][1]
    assert (beat.state, beat.fault) == (p.NodeState.FAULT, p.FaultCode.SEQUENCE)
    assert beat.sequence_errors == rig.node.sequence_errors > 0


def test_lost_syncs_are_not_evidence_and_one_stray_sync_is_tolerated(rig: Rig) -> None:
    """gripperd's skipped ticks (LOST SYNCs) are its own; one random SYNC is not a stream."""
    rig.host_heartbeat()
    for k in range(50):
        rig.seq += 3  # three deadlines skipped each time
        rig.sync()
        rig.rotating_command(k)
        rig.advance(PERIOD_S)
    assert rig.node.sequence_errors == 0
    rig.feed(rig.layout.sync.frame_id, codec.encode_sync(rig.seq + 100))  # from a flood
    for k in range(20):
        rig.sync()
        rig.rotating_command(k)
        rig.advance(PERIOD_S)
    assert rig.state() == p.NodeState.ACTIVE
    assert rig.held_coils == (19 % 3 + 1,) * 3  # the last command, applied
    assert 0 < rig.node.sequence_errors < rig.cfg.hal.can.sequence_max_errors


def lvdt_answers(frames: list[can.Message], rig: Rig) -> list[can.Message]:
    ids = {spec.frame_id for spec in rig.layout.lvdt}
    return [m for m in frames if m.arbitration_id in ids]


def test_the_last_two_ticks_answered_are_not_answered_again(rig: Rig) -> None:
    """A SYNC repeating one of the last two ticks answered (a stray frame) is evidence and
    has no answer: gripperd compares a late copy of those ticks with the frame it took,
    and the node's second, different answer made it latch lvdt_conflict."""
    rig.host_heartbeat()
    assert lvdt_answers(rig.sync(), rig)
    assert lvdt_answers(rig.sync(), rig)
    now = rig.seq
    before = rig.node.sim.true_state(0)
    for stray in (now, now - 1):
        assert not lvdt_answers(rig.feed(rig.layout.sync.frame_id, codec.encode_sync(stray)), rig)
    assert rig.node.sim.true_state(0) == before  # and the plant did not advance for them
    assert lvdt_answers(rig.feed(rig.layout.sync.frame_id, codec.encode_sync(now - 2)), rig)
    c = rig.node.counters
    assert (c.syncs_stale, c.syncs_unanswered) == (3, 2)
    assert len(lvdt_answers(rig.sync(), rig)) == len(rig.layout.lvdt)  # the next tick


def test_after_a_stray_sync_ahead_gripperds_stale_stream_is_answered(rig: Rig) -> None:
    """gripperd's SYNCs are stale after a stray one far ahead: answered all the same (they
    are new ticks), also when a SYNC the send buffer dropped breaks their run."""
    rig.host_heartbeat()
    rig.sync()
    assert lvdt_answers(rig.feed(rig.layout.sync.frame_id, codec.encode_sync(rig.seq + 100)), rig)
    answered = []
    for _ in range(4):
        rig.seq += 2  # a late loop skipping a deadline each time
        answered.append(
            len(lvdt_answers(rig.feed(rig.layout.sync.frame_id, codec.encode_sync(rig.seq)), rig))
        )
    assert answered == [len(rig.layout.lvdt)] * 4
    assert rig.node.counters.syncs_unanswered == 0


@pytest.mark.parametrize("ahead", [1, 2, 3, 4, 100])
def test_one_stray_sync_ahead_costs_at_most_one_tick_and_latches_nothing(
    rig: Rig, ahead: int
) -> None:
    """Whatever it carries, one stray SYNC ahead leaves at most one of gripperd's ticks
    unanswered (it took gripperd's next seq, or gripperd's stream reaches the stray's
    seq while counting back up) and stays below the evidence limit, even with the
    coils-off COMMAND gripperd sends after a tick without an answer.  At live + 3 it
    latched SEQUENCE: the node left two ticks unanswered and their COMMANDs stale."""
    rig.host_heartbeat()
    for k in range(10):
        rig.sync()
        rig.rotating_command(k)
        rig.advance(PERIOD_S)
    rig.feed(rig.layout.sync.frame_id, codec.encode_sync(rig.seq + ahead))
    answered = []
    for _ in range(8):
        answered.append(bool(lvdt_answers(rig.sync(), rig)))
        rig.command(0, 0, 0)  # gripperd writes a COMMAND every tick, answered or not
        rig.advance(PERIOD_S)
    assert answered.count(False) <= 1
    assert all(answered[3:])
    assert rig.state() == p.NodeState.ACTIVE
    assert rig.node.sequence_errors < rig.cfg.hal.can.sequence_max_errors


def test_frames_on_the_nodes_own_identifiers_are_evidence(rig: Rig) -> None:
    rig.host_heartbeat()
    for _ in range(rig.cfg.hal.can.sequence_max_errors):
        rig.feed(rig.layout.lvdt[1].frame_id, bytes(8))  # another node, or a flood
    assert (rig.state(), rig.fault()) == (p.NodeState.FAULT, p.FaultCode.SEQUENCE)
    assert rig.node.counters.foreign_frames == rig.cfg.hal.can.sequence_max_errors


def test_the_nodes_envelope_latches_whoever_commands_and_clear_waits_for_the_finger() -> None:
    """Issue 10, defect 8: the node had no envelope; a sender drove a finger to 90 deg."""
    cfg = with_can(base_config(), node_max_alpha_deg=20.0)
    rig = Rig(cfg)
    rig.host_heartbeat()
    for k in range(2000):
        rig.sync()
        if rig.state() == p.NodeState.FAULT:
            break
        rig.command(1, 0, 0)  # finger 0 pushed outward, full force, every tick
        rig.advance(PERIOD_S)
        if k % 100 == 0:
            rig.host_heartbeat()
    else:
        pytest.fail("the node's envelope never tripped")
    assert rig.fault() == p.FaultCode.ENVELOPE
    assert rig.held_coils == (0, 0, 0)
    p1, p2, _, _ = rig.node.sim.true_state(0)
    # it trips before the finger is out: coils off cannot brake a finger, so the node
    # watches where it would coast to (the bellows' energy against the finger's)
    assert math.degrees(math.asin(math.hypot(p1, p2))) < 20.0
    assert [e.fault for e in estops_sent(rig)] == [p.FaultCode.ENVELOPE]
    rig.command(1, 0, 0)
    assert rig.held_coils == (0, 0, 0)
    rig.host_heartbeat()
    rig.estop(p.EStopAction.CLEAR)  # still moving outwards: the cause holds
    assert rig.state() == p.NodeState.FAULT
    peak = 0.0
    for _ in range(4000):  # coils off: the finger coasts out, the bellows bring it back
        rig.sync()
        rig.advance(PERIOD_S)
        p1, p2, _, _ = rig.node.sim.true_state(0)
        alpha = math.degrees(math.asin(math.hypot(p1, p2)))
        peak = max(peak, alpha)
        if alpha < peak - 10.0:
            break
    assert 18.0 < peak < 21.0  # where it coasted to: hardly past the node's envelope
    rig.host_heartbeat()
    rig.estop(p.EStopAction.CLEAR)
    assert (rig.state(), rig.fault()) == (p.NodeState.IDLE, p.FaultCode.NONE)
    assert rig.node.sim.ticks > 0  # not a plant fault: the physics went on


@pytest.mark.slow
@pytest.mark.parametrize("level", [1.0, 0.5, 0.3])
def test_the_nodes_envelope_holds_a_runaway_finger_near_its_limit(level: float) -> None:
    """A sender holding coil 3 on every finger from rest: without a node envelope the
    fingers left the hemisphere; tripping on the tilt alone (coils off at 40 deg) they
    coasted to 53-77 deg.  Tripping on where they would coast to keeps them near 40."""
    rig = Rig(base_config())  # the default envelope, 40 deg
    limit = rig.cfg.hal.can.node_max_alpha_deg
    rig.host_heartbeat()
    peak = 0.0
    for k in range(3000):
        rig.sync()
        rig.command(3, 3, 3, level=level)
        rig.advance(PERIOD_S)
        if k % 100 == 0:
            rig.host_heartbeat()
        for f in range(3):
            p1, p2, _, _ = rig.node.sim.true_state(f)
            peak = max(peak, math.degrees(math.asin(math.hypot(p1, p2))))
    assert rig.fault() == p.FaultCode.ENVELOPE
    assert rig.node.counters.plant_faults == 0
    assert limit - 5.0 < peak < limit + 1.5


def test_the_nodes_coil_duty_limit_latches_a_coil_held_on() -> None:
    cfg = with_can(base_config(), node_max_coil_on_s=0.02)
    rig = Rig(cfg)
    rig.host_heartbeat()
    for k in range(200):  # alternating coils: never one held on for long
        rig.sync()
        rig.command(1 + k % 2, 0, 0, level=0.2)
        rig.advance(PERIOD_S)
    assert rig.state() == p.NodeState.ACTIVE
    rig.sync()
    rig.command(3, 0, 0, level=0.2)
    t_on = rig.now  # coil 3 switched on
    while rig.state() == p.NodeState.ACTIVE:
        rig.advance(PERIOD_S)
        rig.sync()
        rig.command(3, 0, 0, level=0.2)
        assert rig.now - t_on < 0.03, "the duty limit never tripped"
    assert (rig.state(), rig.fault()) == (p.NodeState.FAULT, p.FaultCode.COIL_DUTY)
    assert rig.now - t_on == pytest.approx(0.02, abs=PERIOD_S + 1e-9)
    assert rig.held_coils == (0, 0, 0)
    rig.host_heartbeat()
    rig.estop(p.EStopAction.CLEAR)  # the coil is off: the cause is gone
    assert rig.state() == p.NodeState.IDLE


def test_only_gripperds_reset_releases_the_nodes_estop(rig: Rig) -> None:
    """Issue 10, defect 12: a well-formed CLEAR from anyone released the node's button."""
    rig.host_heartbeat()
    rig.node.local_estop()
    latched = (p.NodeState.ESTOP, p.FaultCode.ESTOP_LOCAL)
    good = rig.node.challenge
    rig.estop(p.EStopAction.CLEAR, challenge=good + 1)  # not the heartbeat's counter
    rig.estop(p.EStopAction.CLEAR, fault=p.FaultCode.LEAK)  # a CLEAR has no reason
    rig.feed(p.FrameId.ESTOP_GRIPPERD, bytes([0, 0, rig.estop_counter + 1]))  # version 1
    replay = codec.encode_estop(p.EStopAction.CLEAR, 0, rig.estop_counter, good)
    rig.feed(p.FrameId.ESTOP_GRIPPERD, replay)  # a counter that does not move on
    assert (rig.state(), rig.fault()) == latched
    assert rig.node.counters.clears_refused == 3
    assert rig.node.counters.bad_frames == 1
    rig.advance(rig.cfg.hal.can.node_timeout_s + 0.01)  # the host is gone
    rig.estop(p.EStopAction.CLEAR)
    assert (rig.state(), rig.fault()) == latched
    rig.host_heartbeat()
    burned = rig.node.challenge  # refused CLEARs burnt it: one guess per heartbeat
    rig.advance(rig.node.next_deadline() - rig.now)  # a new heartbeat: a new challenge
    assert rig.node.challenge == (burned + 1) & 0xFF
    rig.estop(p.EStopAction.CLEAR, challenge=burned)
    assert (rig.state(), rig.fault()) == latched
    quiet(rig)  # five refusals: a whole window of ticks without one first
    burned = rig.node.challenge
    while rig.node.challenge == burned:  # and a heartbeat sent after the last refusal
        rig.advance(rig.node.next_deadline() - rig.now)
    rig.host_heartbeat()
    rig.estop(p.EStopAction.CLEAR)  # gripperd's reset edge, echoing the last heartbeat
    assert (rig.state(), rig.fault()) == (p.NodeState.IDLE, p.FaultCode.NONE)
    assert rig.node.counters.clears == 1


def test_a_clear_echoing_the_heartbeat_before_the_last_counts_too(rig: Rig) -> None:
    """gripperd may have heard only the previous heartbeat when the node sent a new one."""
    rig.host_heartbeat()
    rig.node.local_estop()
    previous = rig.node.challenge
    rig.advance(rig.node.next_deadline() - rig.now)
    rig.host_heartbeat()
    assert rig.node.challenge == (previous + 1) & 0xFF
    rig.estop(p.EStopAction.CLEAR, challenge=previous)
    assert rig.state() == p.NodeState.IDLE


@pytest.mark.slow
def test_a_random_flood_on_the_estop_identifier_never_releases_the_estop(rig: Rig) -> None:
    """A flood produced a releasing CLEAR by chance (1 in 2304 frames of that id)."""
    gen = random.Random(11)
    rig.host_heartbeat()
    rig.node.local_estop()
    for k in range(30_000):
        rig.feed(p.FrameId.ESTOP_GRIPPERD, gen.randbytes(gen.randrange(9)))
        if rig.state() == p.NodeState.IDLE:
            pytest.fail(f"frame {k} released the e-stop")
        if k % 500 == 0:
            rig.host_heartbeat()
            rig.advance(0.01)
    assert rig.state() in (p.NodeState.ESTOP, p.NodeState.FAULT)
    quiet(rig)  # the flood is over: a quiet window, then gripperd's reset
    rig.host_heartbeat()
    rig.estop(p.EStopAction.CLEAR)
    assert rig.state() == p.NodeState.IDLE


def test_guessing_the_challenge_fast_never_releases_the_estop(rig: Rig) -> None:
    """A sender trying every challenge, its counter following: a refused CLEAR burns the
    challenges heard so far (one guess per heartbeat), and after sequence_max_errors
    refusals the node takes no CLEAR until a whole window has passed without one."""
    rig.host_heartbeat()
    rig.node.local_estop()
    good = rig.node.challenge
    for k in range(1, 257):  # the right one comes first, last but one and last
        rig.estop(p.EStopAction.CLEAR, challenge=good + k)
        rig.now += 1e-5  # 10 us apart
    assert rig.state() == p.NodeState.ESTOP
    assert rig.node.counters.clears_refused == 256
    quiet(rig)
    rig.host_heartbeat()
    rig.estop(p.EStopAction.CLEAR, challenge=good + 7)  # a wrong one burns the challenge
    rig.estop(p.EStopAction.CLEAR, challenge=good)  # then the right one is too late
    assert rig.state() == p.NodeState.ESTOP
    burned = rig.node.challenge
    quiet(rig)
    while rig.node.challenge == burned:  # a new heartbeat: a new challenge
        rig.advance(rig.node.next_deadline() - rig.now)
    rig.host_heartbeat()
    rig.estop(p.EStopAction.CLEAR)  # gripperd's reset edge, echoing it
    assert rig.state() == p.NodeState.IDLE


def test_node_config_warns_about_limits_inside_gripperds() -> None:
    assert node_config_warnings(base_config()) == []
    cfg = with_can(base_config(), node_max_alpha_deg=30.0, node_max_coil_on_s=0.1)
    warnings = node_config_warnings(cfg)
    assert len(warnings) == 2
    assert "inside gripperd's envelope (35 deg)" in warnings[0]
    assert "below supervisor.max_coil_on_s (0.5 s)" in warnings[1]


# -- garbage ----------------------------------------------------------------------------------

_CMD_IDS = {p.COMMAND.frame_id, p.COMMAND_FD.frame_id}


@st.composite
def garbage_frame(draw: st.DrawFn) -> can.Message:
    """Any frame but a well-formed COMMAND: random ids, lengths, payloads and flags."""
    extended = draw(st.booleans())
    top = 0x1FFFFFFF if extended else 0x7FF
    frame_id = draw(st.one_of(st.integers(0, top), st.sampled_from([int(f) for f in p.FrameId])))
    data = draw(st.binary(min_size=0, max_size=64))
    remote = draw(st.booleans())
    error = draw(st.integers(0, 9)) == 0
    well_formed_command = (
        frame_id in _CMD_IDS
        and not (extended or remote or error)
        and len(data) == p.COMMAND_LENGTH
        and data[1] < 0x40
    )
    if well_formed_command:  # make it malformed: reserved coil bits
        data = data[:1] + bytes([data[1] | 0x40]) + data[2:]
    return can.Message(
        arbitration_id=frame_id,
        data=None if remote else data,
        dlc=min(len(data), 8) if remote else None,
        is_extended_id=extended,
        is_remote_frame=remote,
        is_error_frame=error,
        is_fd=len(data) > 8 and not remote,
        check=False,
    )


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(frames=st.lists(garbage_frame(), max_size=60), layout=st.sampled_from(["classic", "fd"]))
def test_garbage_never_raises_and_never_moves_the_coils(
    frames: list[can.Message], layout: str
) -> None:
    rig = Rig(with_can(base_config(), layout=layout))
    for msg in frames:
        rig.node.handle(msg, rig.now)
        rig.advance(0.001)
        assert rig.held_coils == (0, 0, 0)
        assert rig.state() in set(p.NodeState)
    assert rig.node.counters.received == len(frames)


def test_seeded_garbage_between_valid_ticks_does_not_disturb_them() -> None:
    cfg = base_config()
    rig = Rig(cfg)
    ref = compose.sim_backend(cfg)
    ref.open()
    gen = random.Random(7)
    ref_m, got = Measurement(), Measurement()
    listened = set(node_receive_ids(rig.layout))
    others = [i for i in range(0x800) if i not in listened]
    for _ in range(200):
        for _ in range(gen.randrange(4)):  # garbage on ids the node does not act on
            frame_id = gen.choice(others)
            rig.feed(frame_id, gen.randbytes(gen.randrange(9)))
        rig.feed(rig.layout.command.frame_id, gen.randbytes(gen.choice([0, 3, 4, 6, 8])))
        frames = rig.sync()
        ref.read(ref_m)
        decode_answer(rig.layout, frames, got)
        assert counts(got.lvdt_m) == counts(ref_m.lvdt_m)
        cmd = coil_command(*(gen.randrange(4) for _ in range(3)))
        rig.command(*cmd.coil)
        ref.write(cmd)
        rig.host_heartbeat()
        rig.advance(PERIOD_S)
    assert rig.node.counters.commands_applied == 200
    ref.close()


# -- heartbeats and shutdown ------------------------------------------------------------------


def test_heartbeats_at_the_configured_period() -> None:
    cfg = with_can(base_config(), heartbeat_period_s=0.05, node_timeout_s=0.2)
    rig = Rig(cfg)
    while rig.now < 1.0:  # a 1 ms poll grid, the host beating as well
        rig.advance(0.001)
        if round(rig.now * 1000) % 50 == 0:
            rig.host_heartbeat()
    beats = rig.heartbeats()
    times = [t for t, _ in beats]
    assert times[0] == 0.0  # one at start
    assert len(beats) == 21  # 0, 0.05, ..., 1.0
    assert all(abs(t - 0.05 * k) < 0.0011 for k, t in enumerate(times))
    assert [b.counter for _, b in beats] == list(range(21))
    assert {(b.state, b.fault) for _, b in beats} == {(p.NodeState.IDLE, p.FaultCode.NONE)}
    # polled exactly at its deadlines, the grid is exact
    rig2 = Rig(cfg)
    for _ in range(10):
        rig2.advance(rig2.node.next_deadline() - rig2.now)
    assert [t for t, _ in rig2.heartbeats()] == pytest.approx([0.05 * k for k in range(11)])


@pytest.mark.slow
def test_events_are_logged_for_state_changes_and_summaries_never_per_frame() -> None:
    cfg = base_config()  # log.status_interval_s: 5
    with structlog.testing.capture_logs() as logs:
        rig = Rig(cfg)
        for k in range(24_000):  # 12 s of ticks
            rig.sync()
            rig.rotating_command(k)
            if k % 200 == 0:
                rig.host_heartbeat()
            if k == 5000:
                rig.estop(p.EStopAction.STOP)
            if k == 5010:
                rig.estop(p.EStopAction.CLEAR)
            rig.advance(PERIOD_S)
    events = [e["event"] for e in logs]
    assert events.count("node_status") == 2  # at 5 s and 10 s
    assert events.count("estop") == 1
    assert events.count("estop_cleared") == 1
    assert len(events) < 20  # 24 000 ticks, 72 000 frames: events only
    status = next(e for e in logs if e["event"] == "node_status")
    assert status["received"] > 0
    assert status["syncs"] == status["ticks"]
    assert abs(status["ticks"] - 10_000) <= 1  # 5 s on the fake clock (a sum of 0.5 ms steps)
    assert status["ignored"] == status["commands_refused"] == 10  # during the e-stop
    states = [(e["state"], e["fault"]) for e in logs if e["event"] == "node_state"]
    assert states == [
        ("IDLE", "NONE"),
        ("ACTIVE", "NONE"),
        ("ESTOP", "ESTOP_REMOTE"),
        ("IDLE", "NONE"),
        ("ACTIVE", "NONE"),
    ]


def test_stop_turns_the_coils_off_and_sends_a_last_heartbeat(rig: Rig) -> None:
    rig.sync()
    rig.command(1, 2, 3)
    rig.node.stop(rig.now)
    assert rig.held_coils == (0, 0, 0)
    last = rig.sent[-1][1]
    assert last.arbitration_id == p.FrameId.HEARTBEAT_NODE
    assert codec.decode_heartbeat(bytes(last.data)).state == p.NodeState.IDLE
    assert not rig.node.sim.is_open
    n = len(rig.sent)
    rig.node.stop(rig.now)  # idempotent
    rig.node.handle(
        can.Message(arbitration_id=p.SYNC.frame_id, data=b"\x01", is_extended_id=False), rig.now
    )
    assert len(rig.sent) == n
    assert rig.node.counters.unstarted == 1


def test_send_errors_are_counted_not_raised() -> None:
    def refuse(_msg: can.Message) -> None:
        raise can.CanOperationError("transmit buffer full")

    node = compose.node(base_config(), refuse)
    node.start(0.0)
    node.handle(
        can.Message(arbitration_id=p.SYNC.frame_id, data=b"\x00", is_extended_id=False), 0.0
    )
    assert node.counters.send_errors == 4  # the first heartbeat, three LVDT frames
    assert node.counters.syncs == 1


def test_bus_outages_are_logged_once_each() -> None:
    """Only the first receive or send failure of the node's life was ever logged: a
    second link-down left no trace in its log."""
    failing = [True]

    def send(_msg: can.Message) -> None:
        if failing[0]:
            raise can.CanOperationError("Failed to transmit: Network is down")

    with structlog.testing.capture_logs() as logs:
        node = compose.node(base_config(), send)
        node.start(0.0)
        for outage in range(2):
            failing[0] = True
            for k in range(5):
                node.bus_error(can.CanOperationError("Error receiving: Network is down"))
                node.poll(outage + 0.1 * k)
            failing[0] = False
            sync = bytes([outage])  # the next tick (a repeated SYNC is not answered)
            node.handle(
                can.Message(arbitration_id=p.SYNC.frame_id, data=sync, is_extended_id=False),
                outage + 0.5,
            )
    events = [e["event"] for e in logs]
    assert events.count("bus_error") == events.count("bus_resumed") == 2
    assert events.count("send_failed") == events.count("send_resumed") == 2


# -- end to end on the virtual bus ------------------------------------------------------------


class VirtualHost:
    """A minimal gripperd side: SYNC, wait for the LVDT frames, COMMAND, heartbeats."""

    def __init__(self, bus: can.BusABC, layout: p.LayoutSpec) -> None:
        self.bus = bus
        self.layout = layout
        self.seq = -1
        self.counter = 0

    def read(self, out: Measurement) -> None:
        self.seq = (self.seq + 1) & 0xFF
        fd = self.layout.fd
        self.bus.send(
            can.Message(
                arbitration_id=self.layout.sync.frame_id,
                data=codec.encode_sync(self.seq),
                is_extended_id=False,
                is_fd=fd,
            )
        )
        want = dict.fromkeys(self.layout.lvdt_ids)
        deadline = time.monotonic() + 2.0
        while None in want.values():
            msg = self.bus.recv(max(deadline - time.monotonic(), 0.0))
            assert msg is not None, f"no LVDT answer to SYNC {self.seq}"
            if msg.arbitration_id in want:
                want[msg.arbitration_id] = msg
        frames = [m for m in want.values() if m is not None]
        assert {seq for seq, _ in decode_answer(self.layout, frames, out)} == {self.seq}

    def write(self, cmd: CoilCommand) -> None:
        self.bus.send(
            can.Message(
                arbitration_id=self.layout.command.frame_id,
                data=codec.encode_command(self.seq, cmd),
                is_extended_id=False,
                is_fd=self.layout.fd,
            )
        )

    def heartbeat(self) -> None:
        data = codec.encode_heartbeat(p.NodeState.ACTIVE, 0, self.counter)
        self.bus.send(
            can.Message(
                arbitration_id=p.FrameId.HEARTBEAT_GRIPPERD, data=data, is_extended_id=False
            )
        )
        self.counter += 1


@pytest.mark.slow
@pytest.mark.parametrize("layout", ["classic", "fd"])
def test_closed_loop_over_the_virtual_bus_reproduces_the_sim_backend(layout: str) -> None:
    # generous timeouts: a scheduler hiccup of the test must not trip them
    cfg = with_can(
        base_config(),
        interface="virtual",
        channel=unique_channel(),
        layout=layout,
        command_timeout_s=1.0,
        node_timeout_s=5.0,
    )
    spec = p.LAYOUTS[layout]
    host_bus = can.Bus(interface="virtual", channel=cfg.hal.can.channel)
    node_bus = can.Bus(interface="virtual", channel=cfg.hal.can.channel)
    node = compose.node(cfg, node_bus.send)
    stop = threading.Event()
    server = threading.Thread(
        target=serve, args=(node, node_bus), kwargs={"should_stop": stop.is_set}
    )
    server.start()
    try:
        host = VirtualHost(host_bus, spec)
        host.heartbeat()
        ref = compose.sim_backend(cfg)
        ref.open()
        ctl_can, ctl_sim = compose.controller(cfg), compose.controller(cfg)
        m_can, m_sim, c_can, c_sim = Measurement(), Measurement(), CoilCommand(), CoilCommand()
        host.read(m_can)
        ref.read(m_sim)
        for ctl, m in ((ctl_can, m_can), (ctl_sim, m_sim)):
            ctl.reset(m)
            for f in range(3):
                ctl.set_target_deg(f, 20.0, 60.0 + 120.0 * f)
        fired = set()
        for k in range(400):
            host.read(m_can)
            ref.read(m_sim)
            assert counts(m_can.lvdt_m) == counts(m_sim.lvdt_m), f"tick {k}"
            ctl_can.step(m_can, c_can)
            ctl_sim.step(m_sim, c_sim)
            assert c_can.coil == c_sim.coil
            fired.update(c_can.coil)
            host.write(c_can)
            ref.write(c_sim)
            if k % 100 == 0:
                host.heartbeat()
        assert fired >= {1, 2, 3}  # the controller really drove the coils
    finally:
        stop.set()
        server.join(5.0)
        host_bus.shutdown()
        node_bus.shutdown()
    assert not server.is_alive()
    for f in range(3):
        assert node.sim.true_state(f) == ref.true_state(f)
    c = node.counters
    assert (c.syncs, c.commands_applied, c.ignored, c.command_timeouts) == (401, 400, 0, 0)
    assert node.state == p.NodeState.IDLE  # stopped: coils off


def _write_config(tmp_path: Path, channel: str, **can_keys: object) -> Path:
    """config/sim.yaml on the virtual bus ``channel``, JSON logs."""
    doc = yaml.safe_load((ROOT / "config" / "sim.yaml").read_text())
    doc["hal"]["can"] = {"interface": "virtual", "channel": channel, **can_keys}
    doc["log"]["format"] = "json"
    path = tmp_path / "node.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def _parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="gripperd")
    node_cli.add_parser(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(["node", *argv])


@pytest.mark.slow
def test_cli_node_runs_for_duration_on_the_virtual_bus(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    channel = unique_channel()
    path = _write_config(tmp_path, channel, layout="fd", node_timeout_s=5.0)
    listener = can.Bus(interface="virtual", channel=channel)
    host = VirtualHost(can.Bus(interface="virtual", channel=channel), p.FD)
    answers: list[Measurement] = []

    def drive() -> None:  # the host side, while the node runs in this (the main) thread
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:  # the node's first heartbeat: its bus is open
            msg = host.bus.recv(0.1)
            if msg is not None and msg.arbitration_id == p.FrameId.HEARTBEAT_NODE:
                break
        host.heartbeat()
        for _ in range(20):
            m = Measurement()
            host.read(m)
            host.write(coil_command(1, 2, 3))
            answers.append(m)

    driver = threading.Thread(target=drive)
    driver.start()
    try:
        t0 = time.monotonic()
        status = node_cli.handle(_parse("--config", str(path), "--duration", "0.35"))
        elapsed = time.monotonic() - t0
        driver.join(5.0)
        frames = []
        while (msg := listener.recv(0.0)) is not None:
            frames.append(msg)
    finally:
        listener.shutdown()
        host.bus.shutdown()
    assert status == 0
    assert 0.35 <= elapsed < 2.0
    assert len(answers) == 20
    beats = [
        codec.decode_heartbeat(bytes(m.data))
        for m in frames
        if m.arbitration_id == p.FrameId.HEARTBEAT_NODE
    ]
    assert 4 <= len(beats) <= 6  # at start, every 0.1 s, the last one at the end
    assert beats[-1].state == p.NodeState.IDLE  # coils off at the end
    err = capsys.readouterr().err
    events = [json.loads(line) for line in err.splitlines() if line.startswith("{")]
    started = [e for e in events if e["event"] == "node_started"]
    assert len(started) == 1
    assert started[0]["channel"] == channel
    assert started[0]["layout"] == "fd"
    stopped = [e for e in events if e["event"] == "node_stopped"]
    assert stopped[0]["commands_applied"] == 20
    assert stopped[0]["coils"] == "off"


def test_cli_node_refuses_a_link_that_cannot_carry_the_loop(tmp_path: Path) -> None:
    # config/sim.yaml runs 2 kHz; the classic layout needs ~575 us per tick at 1 Mbit/s
    path = _write_config(tmp_path, unique_channel(), layout="classic")
    with pytest.raises(NodeConfigError, match=r"hal\.can: worst-case bus load"):
        node_cli.handle(_parse("--config", str(path), "--duration", "0.1"))


_RUN_NODE = (
    "import argparse, sys\n"
    "from gripperd.commands import node\n"
    "parser = argparse.ArgumentParser()\n"
    "node.add_parser(parser.add_subparsers())\n"
    "args = parser.parse_args(sys.argv[1:])\n"
    "sys.exit(args.handler(args))\n"
)


@pytest.mark.process
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_cli_node_stops_cleanly_on_a_signal(tmp_path: Path, signum: int) -> None:
    path = _write_config(tmp_path, unique_channel(), layout="fd")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-c", _RUN_NODE, "node", "--config", str(path)],
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env=env,
    )
    assert proc.stderr is not None
    try:
        for line in proc.stderr:  # wait until the bus is open
            if '"node_started"' in line:
                break
        else:
            pytest.fail(f"node exited early with {proc.wait()}")
        proc.send_signal(signum)
        rest = proc.stderr.read()
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    stopped = [json.loads(x) for x in rest.splitlines() if '"node_stopped"' in x]
    assert len(stopped) == 1
    assert stopped[0]["coils"] == "off"
    assert stopped[0]["state"] == "IDLE"
    assert "Traceback" not in rest
