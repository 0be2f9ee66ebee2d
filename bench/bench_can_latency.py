"""Per-tick cost and latency of the ``can`` backend against a node on a real or virtual bus.

    python -m bench.bench_can_latency [--rate 1000] [--seconds 5] [--layout both]
        [--interface virtual|socketcan] [--channel vcan0] [--node] [--responder thread]

``CanBackend`` runs ``read`` then ``write`` on the fixed-rate loop (``gripperd.loop``,
strategy ``sleep`` unless ``--spin``) against a minimal responder: a node that answers
each SYNC with the layout's LVDT frames (encoded by ``hal.can.codec``) and sends its
heartbeat, in a thread (``virtual``: the bus lives in one process) or a process
(``socketcan`` default).  With ``--node`` no responder is started: a running ``gripperd
node`` on the same channel answers.  Per tick it records:

- ``read``: wall time of ``read()``: SYNC out, the node's answer, decoding.  It contains
  the responder's reaction time (thread or process wake-ups), so it is a round trip;
- ``write``: wall time of ``write()`` (one COMMAND, the heartbeat when due);
- ``cpu``: CPU time of this thread in ``read()`` + ``write()`` (``thread_time``): the
  backend's own cost, without the wait for the answer;
- ``lvdt->cmd``: from the last LVDT frame's receive timestamp (``msg.timestamp``: the
  kernel's on SocketCAN, the sender's ``time.time()`` on ``virtual``) to the moment
  ``write()`` has handed COMMAND to the interface (``time.time()``).  With no controller
  in between, this is what the backend adds to the control latency.

Unless ``--node``, the same runs again on ``EchoBus``: a bus and node in one object, no
thread, no copy, no system call, so the backend's own per-tick cost shows (there the
LVDT frames are stamped when SYNC is sent, so ``lvdt->cmd`` spans the whole tick).

It prints a markdown table with p50/p99 [us].  vcan and ``virtual`` have no bit timing:
on a real bus add the frames' time on the wire (the ``bus`` column: SYNC + LVDT at the
configured bitrate, worst case, from ``hal.can.budget``).  Run on vcan0 inside the
SocketCAN VM, ``$VCAN_VM`` the runner the Makefile names (UML: slow system calls, one
CPU; behaviour, not timing figures; ``python -m bench.bench_vcan`` does this for the report):

    bash "$VCAN_VM" .venv/bin/python -m bench.bench_can_latency \\
        --interface socketcan --channel vcan0

``--control`` runs the real per-tick work instead: the daemon's ``ControlTick``
(controller and supervisor, compiled unless ``GRIPPERD_PURE=1``) on the ``can`` backend
with the FD layout, on the fixed-rate loop at the FD layout's highest budgeted rate
(``highest_budgeted_rate_hz``: ``hal.can.config``'s budget of config/vcan-vm.yaml's
bitrates within ``max_bus_load``), against the minimal responder process answering with
a pose of the simulated gripper.  It counts the loop's overruns and classifies each
(``classify_overruns``): *caused by compute* when the tick before it spent more than a
period in compute, i.e. outside the backend's ``read`` and ``write`` (wall time: UML's
thread clock ticks in 10 ms jiffies); else *caused by waits/scheduling*: the tick's I/O
(system calls, the node's answer) ran past the next deadline, or the loop woke up late.
It prints one table row and a ``json:`` line.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import multiprocessing
import resource
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import can
import numpy as np
from numpy.typing import NDArray

from bench.common import ROOT, machine_line, percentiles_us, table, variant
from gripperd import compose
from gripperd.commands.latency_test import record_lvdt
from gripperd.daemon.realtime import apply_realtime
from gripperd.loop import FixedRateLoop
from gripperd.loop.config import SleepStrategy
from gripperd.loop.tick import ControlTick
from gripperd.schema import GripperdConfig, load_config
from hal.can import codec
from hal.can.backend import CanBackend
from hal.can.bus import bus_kwargs
from hal.can.config import CanConfig, budget_problems, can_budget
from hal.can.link import make_message
from hal.can.protocol import (
    HEARTBEAT_GRIPPERD,
    HEARTBEAT_NODE,
    LAYOUTS,
    Layout,
    LayoutSpec,
    NodeState,
)
from hal.errors import HalFaultError, HalTimeoutError
from hal.hot_path import HOT_PATH
from hal.model.params import FingerParams
from hal.types import CoilCommand, Measurement

COUNTS_PER_M = FingerParams().lvdt_counts_per_m
READINGS_M = [(i - 4) * 1e-3 for i in range(9)]
WARMUP_S = 0.3
READ_TIMEOUT_S = 0.05
#: Reads without an answer after which a case stops (wrong channel or layout, no node).
MAX_TIMEOUTS = 100
#: The VM's profile (``--control``): its read timeout and tolerant supervisor, layout fd.
VM_CONFIG = ROOT / "config" / "vcan-vm.yaml"


# -- the responder: a minimal node ---------------------------------------------------------------


def serve(
    cfg: CanConfig, stop: Any, ready: Any = None, readings_m: list[float] = READINGS_M
) -> None:
    """Answer SYNC with LVDT frames of ``readings_m`` and send heartbeats until ``stop``."""
    layout = LAYOUTS[cfg.layout]
    bus = can.Bus(
        interface=cfg.interface,
        channel=cfg.channel,
        fd=cfg.fd,
        can_filters=[{"can_id": layout.sync.frame_id, "can_mask": 0x7FF, "extended": False}],
    )
    try:
        if ready is not None:
            ready.set()
        _serve(bus, layout, cfg.heartbeat_period_s, stop, readings_m)
    finally:
        bus.shutdown()


def _serve(
    bus: can.BusABC,
    layout: LayoutSpec,
    period_s: float,
    stop: Any,
    readings_m: list[float] = READINGS_M,
) -> None:
    answers = [make_message(spec) for spec in layout.lvdt]
    beat = make_message(HEARTBEAT_NODE)
    counter = 0
    next_beat = time.monotonic()
    while not stop.is_set():
        now = time.monotonic()
        if now >= next_beat:
            counter = (counter + 1) & 0xFF
            beat.data[:] = codec.encode_heartbeat(NodeState.ACTIVE, 0, counter)
            bus.send(beat)
            next_beat = now + period_s
        msg = bus.recv(max(0.0, min(next_beat - now, 0.05)))
        if msg is not None and len(msg.data) == 1:
            _fill(layout, answers, msg.data[0], readings_m)
            for answer in answers:
                bus.send(answer)


def _fill(
    layout: LayoutSpec,
    answers: list[can.Message],
    seq: int,
    readings_m: list[float] = READINGS_M,
) -> None:
    """Encode the node's answer to SYNC(seq) into ``answers`` (the layout's LVDT frames)."""
    state = NodeState.ACTIVE
    if layout.fd:
        answers[0].data[:] = codec.encode_lvdt_all(seq, state, readings_m, COUNTS_PER_M)
        return
    for finger, msg in enumerate(answers):
        msg.data[:] = codec.encode_lvdt_finger(seq, state, finger, readings_m, COUNTS_PER_M)


class EchoBus(can.BusABC):
    """A bus and a node in one object, in-process: what ``read``/``write`` cost by themselves.

    Sending SYNC(seq) queues the layout's prebuilt LVDT answer for that seq, sending
    gripperd's heartbeat queues a node heartbeat; ``recv`` pops (python-can's ``recv``
    with its software filters).  No thread, no copy, no system call: the backend, the
    codec and python-can's ``Message`` handling alone.
    """

    def __init__(self, layout: LayoutSpec, **kwargs: Any) -> None:
        super().__init__(channel="echo", **kwargs)
        self.channel_info = "echo"
        self._sync_id = layout.sync.frame_id
        self._queue: deque[can.Message] = deque()
        self._answers = [self._answer(layout, seq) for seq in range(256)]
        self._beat = make_message(HEARTBEAT_NODE)
        self._counter = 0

    @staticmethod
    def _answer(layout: LayoutSpec, seq: int) -> list[can.Message]:
        msgs = [make_message(spec) for spec in layout.lvdt]
        _fill(layout, msgs, seq)
        return msgs

    def send(
        self,
        msg: can.Message,
        timeout: float | None = None,  # noqa: ARG002 - BusABC's signature; never blocks
    ) -> None:
        if msg.arbitration_id == self._sync_id:
            now = time.time()
            for answer in self._answers[msg.data[0]]:
                answer.timestamp = now
                self._queue.append(answer)
        elif msg.arbitration_id == HEARTBEAT_GRIPPERD.frame_id:
            self._counter = (self._counter + 1) & 0xFF
            self._beat.data[:] = codec.encode_heartbeat(NodeState.ACTIVE, 0, self._counter)
            self._queue.append(self._beat)

    def _recv_internal(
        self,
        timeout: float | None,  # noqa: ARG002 - BusABC's signature; all is queued already
    ) -> tuple[can.Message | None, bool]:
        return (self._queue.popleft() if self._queue else None), False


class Responder:
    """``serve`` in a thread or a process, started and stopped as a context manager."""

    def __init__(self, cfg: CanConfig, kind: str, readings_m: list[float] = READINGS_M) -> None:
        self.cfg = cfg
        self.kind = kind
        self.readings_m = list(readings_m)
        self._worker: threading.Thread | multiprocessing.process.BaseProcess | None = None
        if kind == "thread":
            self._stop: Any = threading.Event()
            self._ready: Any = threading.Event()
        else:
            self._ctx = multiprocessing.get_context("spawn")
            self._stop = self._ctx.Event()
            self._ready = self._ctx.Event()

    def __enter__(self) -> Responder:
        args = (self.cfg, self._stop, self._ready, self.readings_m)
        if self.kind == "thread":
            self._worker = threading.Thread(target=serve, args=args, daemon=True)
        else:
            self._worker = self._ctx.Process(target=serve, args=args, daemon=True)
        self._worker.start()
        if not self._ready.wait(30.0):
            raise RuntimeError("the responder did not start")
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._worker is not None:
            self._worker.join(5.0)


# -- the measurement -----------------------------------------------------------------------------


@dataclass
class Samples:
    """Per-tick figures [ns], preallocated; ``n`` ticks filled."""

    read: NDArray[np.int64]
    write: NDArray[np.int64]
    cpu: NDArray[np.int64]
    latency: NDArray[np.float64]
    n: int = 0
    timeouts: int = 0

    @classmethod
    def empty(cls, ticks: int) -> Samples:
        return cls(
            np.zeros(ticks, np.int64),
            np.zeros(ticks, np.int64),
            np.zeros(ticks, np.int64),
            np.zeros(ticks, np.float64),
        )


def make_tick(backend: CanBackend, samples: Samples) -> Callable[[int, float], bool]:
    """The loop's tick: read, write, record; stops when the arrays are full."""
    m, cmd = Measurement(), CoilCommand()
    cmd.coil[:] = [1, 2, 3]
    perf, cpu, wall = time.perf_counter_ns, time.thread_time_ns, time.time
    capacity = len(samples.read)

    def tick(k: int, deadline_s: float) -> bool:  # noqa: ARG001 - the loop's signature
        c0 = cpu()
        t0 = perf()
        try:
            backend.read(m)
        except HalTimeoutError:
            samples.timeouts += 1
            return samples.timeouts < MAX_TIMEOUTS  # a node that never answers: give up
        t1 = perf()
        backend.write(cmd)
        t2 = perf()
        departed = wall()
        c1 = cpu()
        i = samples.n
        samples.read[i] = t1 - t0
        samples.write[i] = t2 - t1
        samples.cpu[i] = c1 - c0
        samples.latency[i] = departed - m.t_s
        samples.n = i + 1
        return samples.n < capacity

    return tick


def echo_factory(cfg: CanConfig, receive_ids: Iterable[int]) -> can.BusABC:
    filters = bus_kwargs(cfg, receive_ids)["can_filters"]
    return EchoBus(LAYOUTS[cfg.layout], can_filters=filters)


def run_case(
    cfg: CanConfig, rate_hz: float, seconds: float, spin: bool, *, echo: bool = False
) -> Samples:
    if echo:
        backend = CanBackend(
            cfg, COUNTS_PER_M, read_timeout_s=READ_TIMEOUT_S, bus_factory=echo_factory
        )
    else:
        backend = CanBackend(cfg, COUNTS_PER_M, read_timeout_s=READ_TIMEOUT_S)
    strategy: SleepStrategy = "sleep_spin" if spin else "sleep"
    with backend:
        warmup = Samples.empty(max(1, int(WARMUP_S * rate_hz)))
        FixedRateLoop(1.0 / rate_hz, make_tick(backend, warmup), strategy=strategy).run()
        samples = Samples.empty(int(seconds * rate_hz))
        loop = FixedRateLoop(1.0 / rate_hz, make_tick(backend, samples), strategy=strategy)
        gc.disable()
        try:
            loop.run(2 * len(samples.read))  # the tick stops it once the arrays are full
        finally:
            gc.enable()
    _print_counters(f"{'echo' if echo else cfg.interface} {cfg.layout}", backend, loop)
    return samples


def _print_counters(what: str, backend: CanBackend, loop: FixedRateLoop) -> None:
    nonzero = {k: v for k, v in backend.counters.as_dict().items() if v}
    figures = loop.figures()
    print(
        f"{what}: counters {nonzero}; loop lateness p99 {figures['lateness_p99_us']:.0f} us, "
        f"{int(figures['overruns'])} overruns",
        file=sys.stderr,
    )


def row(bus: str, cfg: CanConfig, rate_hz: float, s: Samples) -> list[object]:
    n = s.n
    if n == 0:
        return [bus, cfg.layout, f"{rate_hz:g}", 0, s.timeouts, *["-"] * (len(HEADER) - 5)]
    r50, r99 = percentiles_us(s.read[:n], 1e-3)
    w50, w99 = percentiles_us(s.write[:n], 1e-3)
    cpu = s.cpu[:n]
    if np.count_nonzero(cpu) < n // 2:  # a tick-based thread clock (UML: 10 ms jiffies)
        cpu_text = "n/a (coarse clock)"
    else:
        c50, c99 = percentiles_us(cpu, 1e-3)
        cpu_text = f"{c50:.1f} / {c99:.1f}"
    l50, l99 = percentiles_us(s.latency[:n], 1e6)
    bus_us = can_budget(cfg, rate_hz).measurement_s * 1e6
    return [
        bus,
        cfg.layout,
        f"{rate_hz:g}",
        n,
        s.timeouts,
        f"{r50:.0f} / {r99:.0f}",
        f"{w50:.1f} / {w99:.1f}",
        cpu_text,
        f"{l50:.1f} / {l99:.1f}",
        f"{bus_us:.0f}",
    ]


HEADER = [
    "bus",
    "layout",
    "rate [Hz]",
    "ticks",
    "timeouts",
    "read p50/p99 [us]",
    "write p50/p99 [us]",
    "cpu read+write p50/p99 [us]",
    "lvdt->cmd p50/p99 [us]",
    "bus SYNC+LVDT [us]",
]


# -- the real per-tick work: ControlTick, FD layout, its highest budgeted rate ----------------


def highest_budgeted_rate_hz(can: CanConfig) -> int:
    """The highest whole loop rate [Hz] that ``budget_problems`` accepts for ``can``: the
    bus budget within ``max_bus_load`` (and a command timeout of two periods at least)."""
    rate = math.floor(can_budget(can, 1.0).max_rate_hz)
    while rate > 0 and budget_problems(can, rate):
        rate -= 1
    return rate


def control_config(interface: str, channel: str) -> GripperdConfig:
    """config/vcan-vm.yaml with the FD layout, at its highest budgeted rate."""
    cfg = load_config(VM_CONFIG)
    can = {"layout": "fd", "interface": interface, "channel": channel}
    fd = variant(cfg, hal={"can": can})
    return variant(fd, control={"rate_hz": float(highest_budgeted_rate_hz(fd.hal.can))})


class TimedCanBackend(CanBackend):
    """``CanBackend`` noting when [ns, ``perf_counter_ns``] its last ``read`` started and
    ended and its last ``write`` started and ended."""

    read_start_ns: int = 0
    read_end_ns: int = 0
    write_start_ns: int = 0
    write_end_ns: int = 0

    def read(self, out: Measurement, timeout_s: float | None = None) -> None:
        self.read_start_ns = time.perf_counter_ns()
        try:
            super().read(out, timeout_s)
        finally:
            self.read_end_ns = time.perf_counter_ns()

    def write(self, command: CoilCommand) -> None:
        self.write_start_ns = time.perf_counter_ns()
        try:
            super().write(command)
        finally:
            self.write_end_ns = time.perf_counter_ns()


@dataclass
class ControlSamples:
    """Per tick of ``ControlTick`` on the loop: its slot, deadline and end [s] on the loop's
    clock; [ns]: its compute (from the end of the backend's read to the start of its
    write: the controller and the supervisor's checks), its time in the backend's read and
    write, its thread CPU time; the involuntary context switches of its thread during it
    (another process ran)."""

    slot: NDArray[np.int64]
    deadline_s: NDArray[np.float64]
    end_s: NDArray[np.float64]
    compute_ns: NDArray[np.int64]
    io_ns: NDArray[np.int64]
    cpu_ns: NDArray[np.int64]
    preempted: NDArray[np.int64]
    n: int = 0

    @classmethod
    def empty(cls, ticks: int) -> ControlSamples:
        i, f = np.zeros(ticks, np.int64), np.zeros(ticks, np.float64)
        return cls(i.copy(), f.copy(), f.copy(), i.copy(), i.copy(), i.copy(), i.copy())


def make_control_tick(
    tick: ControlTick, backend: TimedCanBackend, samples: ControlSamples
) -> Callable[[int, float], bool]:
    """The loop's tick: ``tick``, recorded; stops when the arrays are full."""
    cpu, now = time.thread_time_ns, time.monotonic
    capacity = len(samples.compute_ns)
    b = backend

    def switches() -> int:
        return resource.getrusage(resource.RUSAGE_THREAD).ru_nivcsw

    def run(k: int, deadline_s: float) -> bool:
        s0 = switches()
        c0 = cpu()
        tick(k, deadline_s)
        end_s = now()
        c1 = cpu()
        i = samples.n
        samples.preempted[i] = switches() - s0
        samples.slot[i] = k
        samples.deadline_s[i] = deadline_s
        samples.end_s[i] = end_s
        samples.compute_ns[i] = b.write_start_ns - b.read_end_ns
        samples.io_ns[i] = (b.read_end_ns - b.read_start_ns) + (b.write_end_ns - b.write_start_ns)
        samples.cpu_ns[i] = c1 - c0
        samples.n = i + 1
        return samples.n < capacity

    return run


def classify_overruns(s: ControlSamples, period_s: float) -> dict[str, int]:
    """The loop's overruns between the recorded ticks, each by its cause.

    An overrun is the slot jumping by more than one between two ticks (the loop reached
    a deadline only after the next had passed).  By the tick before it:

    - ``compute``: it spent more than a period in compute (outside the backend's calls)
      and its thread was not preempted meanwhile;
    - ``preempted``: more than a period outside the backend's calls, but another process
      ran during the tick (an involuntary context switch): scheduling, not compute;
    - ``io``: its compute fitted the period and it ended after the deadline two periods
      after its own: its read or write ran long (system calls, the node's answer);
    - ``wakeup``: it ended in time, the loop woke up late (scheduling).

    ``missed``: the deadlines that got no tick.
    """
    n = s.n
    gaps = np.diff(s.slot[:n])
    at = np.flatnonzero(gaps > 1)
    long_compute = s.compute_ns[at] > period_s * 1e9
    preempted = s.preempted[at] > 0
    ran_long = s.end_s[at] >= s.deadline_s[at] + 2.0 * period_s
    return {
        "overruns": len(at),
        "compute": int(np.count_nonzero(long_compute & ~preempted)),
        "preempted": int(np.count_nonzero(long_compute & preempted)),
        "io": int(np.count_nonzero(~long_compute & ran_long)),
        "wakeup": int(np.count_nonzero(~long_compute & ~ran_long)),
        "missed": int((gaps[at] - 1).sum()),
    }


def run_control_case(cfg: GripperdConfig, seconds: float, kind: str) -> dict[str, Any]:
    """``ControlTick`` on the FD layout on the loop for ``seconds`` against the responder;
    the figures ``control_row`` shows (JSON-able)."""
    rate_hz = cfg.control.rate_hz
    period_s = cfg.control.period_s
    pose_m = record_lvdt(cfg, 0)[0]  # the simulated gripper's start pose: a valid answer
    backend = TimedCanBackend(
        cfg.hal.can, cfg.finger.lvdt_counts_per_m, read_timeout_s=cfg.hal.read_timeout_s
    )
    tick = ControlTick(backend, compose.controller(cfg), compose.supervisor(cfg), time.monotonic)
    with Responder(cfg.hal.can, kind, pose_m), backend:
        tick.start()
        refused = apply_realtime(cfg.realtime).refused  # as gripperd run: gc.freeze()
        warmup = ControlSamples.empty(max(1, int(WARMUP_S * rate_hz)))
        FixedRateLoop.from_config(
            period_s, make_control_tick(tick, backend, warmup), cfg.loop
        ).run()
        samples = ControlSamples.empty(int(seconds * rate_hz))
        loop = FixedRateLoop.from_config(
            period_s, make_control_tick(tick, backend, samples), cfg.loop
        )
        loop.run()
    n = samples.n
    compute = samples.compute_ns[:n]
    sup = tick.supervisor
    cpu = samples.cpu_ns[:n]
    return {
        "hot_path": HOT_PATH.describe(),
        "compiled": HOT_PATH.compiled,
        "layout": cfg.hal.can.layout,
        "bitrates_bps": [cfg.hal.can.bitrate, cfg.hal.can.data_bitrate],
        "rate_hz": rate_hz,
        "period_us": period_s * 1e6,
        "loop": cfg.loop.sleep,
        "ticks": n,
        **classify_overruns(samples, period_s),
        "loop_overruns": loop.overruns,
        "compute_us": [*percentiles_us(compute), float(compute.max()) * 1e-3],
        "io_us": list(percentiles_us(samples.io_ns[:n])),
        "cpu_mean_us": float(cpu.sum()) / n * 1e-3,
        "cpu_clock_fine": bool(np.count_nonzero(cpu) >= n // 2),
        "fault": None if sup.fault is None else f"{sup.fault}: {sup.message}",
        "counters": {k: v for k, v in backend.counters.as_dict().items() if v},
        "refused": dict(refused),
    }


CONTROL_HEADER = [
    "hot path",
    "rate [Hz]",
    "ticks",
    "overruns",
    "caused by compute",
    "caused by waits/scheduling (I/O / preempted / wake-up)",
    "missed deadlines",
    "compute p50/p99/max [us]",
    "I/O p50/p99 [us]",
    "CPU per tick, mean [us]",
    "fault latched",
]


def control_row(r: dict[str, Any]) -> list[object]:
    """A row of ``CONTROL_HEADER`` from ``run_control_case``'s figures."""
    c50, c99, cmax = r["compute_us"]
    i50, i99 = r["io_us"]
    return [
        "compiled" if r["compiled"] else "interpreted",
        f"{r['rate_hz']:g}",
        r["ticks"],
        r["overruns"],
        r["compute"],
        f"{r['io'] + r['preempted'] + r['wakeup']} ({r['io']} / {r['preempted']} / {r['wakeup']})",
        r["missed"],
        f"{c50:.1f} / {c99:.1f} / {cmax:.0f}",
        f"{i50:.0f} / {i99:.0f}",
        f"{r['cpu_mean_us']:.0f}",
        r["fault"] or "none",
    ]


def control_main(args: argparse.Namespace) -> int:
    """``--control``: the table row and the ``json:`` line of ``run_control_case``."""
    cfg = control_config(args.interface, args.channel)
    kind = args.responder or ("thread" if args.interface == "virtual" else "process")
    try:
        r = run_control_case(cfg, args.seconds, kind)
    except HalFaultError as exc:
        print(f"fd: {exc}", file=sys.stderr)
        return 1
    can = cfg.hal.can
    print(
        f"ControlTick on the can backend, layout fd at {can.bitrate / 1e6:g}/"
        f"{can.data_bitrate / 1e6:g} Mbit/s, {r['rate_hz']:g} Hz (the highest budgeted rate "
        f"within max_bus_load {can.max_bus_load:g}), loop {r['loop']}, against the minimal "
        f"responder ({kind}); hot path {r['hot_path']}; {machine_line()}\n"
    )
    print(table(CONTROL_HEADER, [control_row(r)]))
    print("json: " + json.dumps(r))
    return 0


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rate", type=float, default=1000.0, help="loop rate [Hz]")
    p.add_argument("--seconds", type=float, default=5.0, help="measured seconds per layout")
    p.add_argument("--interface", default="virtual", help="python-can interface")
    p.add_argument("--channel", default="vcan0", help="python-can channel")
    p.add_argument("--layout", choices=["classic", "fd", "both"], default="both")
    p.add_argument("--node", action="store_true", help="a running 'gripperd node' answers")
    p.add_argument(
        "--responder",
        choices=["thread", "process"],
        default=None,
        help="where the minimal responder runs (default: thread on virtual, else process)",
    )
    p.add_argument(
        "--spin",
        action="store_true",
        help="loop strategy sleep_spin, not sleep (a spinning loop holds the GIL: a thread "
        "responder's heartbeats then come up to 5 ms late)",
    )
    p.add_argument(
        "--control",
        action="store_true",
        help="the real per-tick work instead: ControlTick on the fd layout at its highest "
        "budgeted rate, overruns by cause (--rate and --layout do not apply)",
    )
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.control:
        return control_main(args)
    layouts: list[Layout] = ["classic", "fd"] if args.layout == "both" else [args.layout]
    if args.node and args.layout == "both":
        raise SystemExit("with --node, give --layout: the one the node runs")
    kind = args.responder or ("thread" if args.interface == "virtual" else "process")
    if args.interface == "virtual" and kind == "process":
        raise SystemExit("the virtual bus lives in one process: use --responder thread")
    rows = []
    for layout in layouts:
        cfg = CanConfig(interface=args.interface, channel=args.channel, layout=layout)
        try:
            if args.node:
                samples = run_case(cfg, args.rate, args.seconds, args.spin)
            else:
                with Responder(cfg, kind):
                    samples = run_case(cfg, args.rate, args.seconds, args.spin)
        except HalFaultError as exc:
            print(f"{layout}: {exc}", file=sys.stderr)
            return 1
        rows.append(row(f"{cfg.interface} {cfg.channel}", cfg, args.rate, samples))
    if not args.node:
        for layout in layouts:
            cfg = CanConfig(interface="virtual", channel="echo", layout=layout)
            samples = run_case(cfg, args.rate, args.seconds, args.spin, echo=True)
            rows.append(row("echo (in-process, no bus)", cfg, args.rate, samples))
    who = "a running gripperd node" if args.node else f"the minimal responder ({kind})"
    print(f"CAN backend per tick against {who}; {machine_line()}\n")
    print(table(HEADER, rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
