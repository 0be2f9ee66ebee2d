"""The backend's diagnostics travel from the loop to ``status`` at a few Hz, never per tick.

The loop's ``Daemon`` and the control process's ``ControlRouter`` are built in this
process on the two ends of a real channel (the pipes ``gripperd run`` forks across), on
the sim backend with a scheduled fault; ``test_daemon_e2e`` runs the same through real
processes.
"""

from __future__ import annotations

import asyncio
import dataclasses
import itertools
import math
import time
from collections.abc import Iterator
from typing import Any

import pytest

from gripperd import compose
from gripperd.commands.run import _daemon
from gripperd.daemon.channel import ChannelEnd, channel_pair
from gripperd.daemon.control_process import ControlRouter
from gripperd.daemon.sdnotify import Notifier
from gripperd.daemon.service import DIAGNOSTICS_EVERY_S, Daemon
from gripperd.daemon.shared import SharedRegion
from gripperd.schema import GripperdConfig
from hal.backend import Diagnostics
from hal.sim.config import SimFault

RATE_HZ = 500.0
FAULT_START_S = 0.5


@pytest.fixture
def config(sim_config: GripperdConfig) -> GripperdConfig:
    fault = SimFault(kind="nan", finger=2, start_s=FAULT_START_S, duration_s=10.0)
    hal = dataclasses.replace(
        sim_config.hal, sim=dataclasses.replace(sim_config.hal.sim, faults=(fault,))
    )
    control = dataclasses.replace(sim_config.control, rate_hz=RATE_HZ)
    return dataclasses.replace(sim_config, hal=hal, control=control)


@pytest.fixture
def ends() -> Iterator[tuple[ChannelEnd, ChannelEnd]]:
    loop_end, control_end = channel_pair()
    yield loop_end, control_end
    loop_end.close()
    control_end.close()


def _daemon_on(config: GripperdConfig, shared: SharedRegion, channel: ChannelEnd) -> Daemon:
    return _daemon(config, None, None, Notifier(None), shared, channel)


def _run(daemon: Daemon, ticks: int) -> None:
    """``ticks`` ticks as fast as they go, each on time (its deadline: now)."""
    for k in range(ticks):
        daemon(k, time.monotonic())


def _diagnostics_sent(control_end: ChannelEnd) -> list[dict[str, Any]]:
    control_end.poll()
    events = [m for m in control_end.inbox if m.get("event") == "diagnostics"]
    control_end.inbox.clear()
    return [e["values"] for e in events]


def test_the_loop_reads_the_backend_a_few_times_a_second_only(
    config: GripperdConfig, ends: tuple[ChannelEnd, ChannelEnd]
) -> None:
    loop_end, control_end = ends
    daemon = _daemon_on(config, SharedRegion(16, 0), loop_end)
    backend = daemon.tick.backend
    reads = []
    original = backend.diagnostics

    def counted() -> Diagnostics:
        reads.append(daemon.executed)
        return original()

    backend.diagnostics = counted  # type: ignore[method-assign]
    seconds = 2.0
    with backend:
        daemon.tick.start()
        daemon.started()
        _run(daemon, round(seconds * RATE_HZ))
    every = round(DIAGNOSTICS_EVERY_S * RATE_HZ)
    assert DIAGNOSTICS_EVERY_S >= 0.1  # a few Hz at most
    assert len(reads) == math.ceil(seconds * RATE_HZ / every)  # from the first tick on
    assert reads[0] == 1
    assert all(b - a == every for a, b in itertools.pairwise(reads))
    sent = _diagnostics_sent(control_end)
    assert len(sent) == len(reads)
    assert sent[0]["faults_active"] == 0
    assert sent[-1]["faults_active"] == 1
    assert sent[-1]["active_faults"] == "faults[0] nan finger 2"


def test_status_carries_the_diagnostics_the_loop_sent_last(
    config: GripperdConfig, ends: tuple[ChannelEnd, ChannelEnd]
) -> None:
    loop_end, control_end = ends
    shared = SharedRegion(16, 0)
    daemon = _daemon_on(config, shared, loop_end)
    router = ControlRouter(compose.daemon_setup(config), shared, control_end)

    def status() -> dict[str, Any]:
        router._from_loop()  # what the event loop does when the pipe is readable
        return asyncio.run(router.handle({"cmd": "status"}))

    assert status()["diagnostics"] == {}  # nothing heard from the loop yet
    with daemon.tick.backend:
        daemon.tick.start()
        daemon.started()
        _run(daemon, 1)
        first = status()["diagnostics"]
        assert (first["faults_scheduled"], first["faults_active"]) == (1, 0)
        _run(daemon, round((FAULT_START_S + 2 * DIAGNOSTICS_EVERY_S) * RATE_HZ))
        later = status()
    assert later["diagnostics"]["faults_active"] == 1
    assert later["diagnostics"]["active_faults"] == "faults[0] nan finger 2"
    assert later["diagnostics"]["time_s"] > FAULT_START_S
    assert later["fault"]["code"] == "measurement_invalid"  # the fault it shows, tripped
