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
"""

from __future__ import annotations

import argparse
import gc
import multiprocessing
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

from bench.common import machine_line, percentiles_us, table
from gripperd.loop import FixedRateLoop
from gripperd.loop.config import SleepStrategy
from hal.can import codec
from hal.can.backend import CanBackend
from hal.can.bus import bus_kwargs
from hal.can.config import CanConfig, can_budget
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
from hal.model.params import FingerParams
from hal.types import CoilCommand, Measurement

COUNTS_PER_M = FingerParams().lvdt_counts_per_m
READINGS_M = [(i - 4) * 1e-3 for i in range(9)]
WARMUP_S = 0.3
READ_TIMEOUT_S = 0.05
#: Reads without an answer after which a case stops (wrong channel or layout, no node).
MAX_TIMEOUTS = 100


# -- the responder: a minimal node ---------------------------------------------------------------


def serve(cfg: CanConfig, stop: Any, ready: Any = None) -> None:
    """Answer SYNC with LVDT frames and send heartbeats until ``stop`` is set."""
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
        _serve(bus, layout, cfg.heartbeat_period_s, stop)
    finally:
        bus.shutdown()


def _serve(bus: can.BusABC, layout: LayoutSpec, period_s: float, stop: Any) -> None:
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
            _fill(layout, answers, msg.data[0])
            for answer in answers:
                bus.send(answer)


def _fill(layout: LayoutSpec, answers: list[can.Message], seq: int) -> None:
    """Encode the node's answer to SYNC(seq) into ``answers`` (the layout's LVDT frames)."""
    state = NodeState.ACTIVE
    if layout.fd:
        answers[0].data[:] = codec.encode_lvdt_all(seq, state, READINGS_M, COUNTS_PER_M)
        return
    for finger, msg in enumerate(answers):
        msg.data[:] = codec.encode_lvdt_finger(seq, state, finger, READINGS_M, COUNTS_PER_M)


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

    def __init__(self, cfg: CanConfig, kind: str) -> None:
        self.cfg = cfg
        self.kind = kind
        self._worker: threading.Thread | multiprocessing.process.BaseProcess | None = None
        if kind == "thread":
            self._stop: Any = threading.Event()
            self._ready: Any = threading.Event()
        else:
            self._ctx = multiprocessing.get_context("spawn")
            self._stop = self._ctx.Event()
            self._ready = self._ctx.Event()

    def __enter__(self) -> Responder:
        args = (self.cfg, self._stop, self._ready)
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
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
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
