"""What the daemon adds: its per-tick cost, and the control socket's round trips.

    python -m bench.bench_daemon [--ticks N] [--requests N]

1. The same closed loop on the simulated gripper, ticked by ``ControlTick`` alone and by
   the ``Daemon`` around it (e-stop counter, request hint, schedule checks, recording
   hook, watchdog gate, status publication), enabled and disabled: p50/p99 per tick [us].
2. A real ``gripperd run --config config/sim.yaml`` (2 kHz, the default spinning wait),
   its socket in a temporary directory: request -> reply round trips of ``status``
   (answered by the control process) and ``jog`` (applied by the loop between two
   ticks), connections opened and closed without pause, refused recordings, and a 10 s
   recording and its write; with the loop's lateness and missed deadlines meanwhile.
"""

from __future__ import annotations

import argparse
import gc
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from bench.common import ROOT, base_config, machine_line, percentiles_us, table
from gripperd.commands.run import _daemon
from gripperd.daemon.sdnotify import Notifier
from gripperd.daemon.service import Daemon
from gripperd.daemon.shared import SharedRegion
from gripperd.loop import FixedRateLoop
from hal.types import N_FINGERS
from tests.daemon_harness import Client, connect_when_ready


def _durations(fn: Callable[[int, float], object], ticks: int, slot: list[int]) -> list[float]:
    """Each call's duration [us]; ``slot`` continues across blocks of the same ``fn``, so
    its schedule checks see no jump.

    Each call's deadline is ``time.monotonic()`` taken just before it: the clock the
    daemon's tick checks its write against (``ControlTick.clock``), so that the tick is
    on time, as in the loop, and not stalled since a deadline of 0.
    """
    out = [0.0] * ticks
    clock = time.perf_counter_ns
    deadline = time.monotonic
    k = slot[0]
    gc.disable()
    try:
        for i in range(ticks):
            due_s = deadline()
            t0 = clock()
            fn(k + i, due_s)
            out[i] = (clock() - t0) / 1e3
    finally:
        gc.enable()
    slot[0] = k + ticks
    return out


@dataclass(frozen=True)
class TickCost:
    """p50/p99 [us] of ``ControlTick`` alone and of the ``Daemon`` around it, timed in
    alternating blocks; ``fault`` says why the figures are void (None: they hold)."""

    state: str
    control_tick_us: tuple[float, float]
    daemon_us: tuple[float, float]
    #: The daemon publishes its status every ``publish_every`` ticks: p50 [us] of the
    #: daemon's ticks that published, and of the others.
    publish_every: int
    publishing_p50_us: float
    quiet_p50_us: float
    fault: str | None

    @property
    def added_p50_us(self) -> float:
        return self.daemon_us[0] - self.control_tick_us[0]

    def row(self) -> list[object]:
        """A row of ``HEADER``."""
        if self.fault is not None:
            return [self.state, *["-"] * (len(HEADER) - 2), f"void: {self.fault}"]
        b, w = self.control_tick_us, self.daemon_us
        publishing = f"{self.publishing_p50_us:.1f} / {self.quiet_p50_us:.1f}"
        return [self.state, b[0], b[1], w[0], w[1], publishing, self.added_p50_us]


HEADER = (
    "state",
    "ControlTick p50",
    "p99",
    "Daemon p50",
    "p99",
    "Daemon p50 publishing / not",
    "added p50",
)


#: Where ``tick_costs`` jogs the three fingers (as ``bench_compute.whole_tick_rows``).
TARGETS_DEG = tuple((20.0, 60.0 + 120.0 * f) for f in range(N_FINGERS))


def tick_costs(
    ticks: int, blocks: int = 10, states: Sequence[str] = ("enabled", "disabled")
) -> list[TickCost]:
    """Per-tick cost with and without the daemon around the tick, in alternating blocks.

    The daemon is ``gripperd run``'s (``_daemon``: the tick's clock ``time.monotonic``)
    with its loop object attached but not running; no control process (no channel).
    ``enabled``: enabled and the three fingers jogged to ``TARGETS_DEG``.  At the end the
    daemon must still be in that state with no fault latched, else the figures are void.
    """
    out: list[TickCost] = []
    cfg = base_config()
    for state in states:
        shared = SharedRegion(cfg.loop.stats_window, 0)
        daemon = _daemon(cfg, None, None, Notifier(None), shared, None)
        daemon.loop = FixedRateLoop.from_config(
            cfg.control.period_s,
            daemon,
            cfg.loop,
            shared_stats=(shared.lateness, shared.compute),
        )
        tick = daemon.tick
        with tick.backend:
            tick.start()
            daemon.started()
            if state == "enabled":
                daemon.apply({"cmd": "enable"})
                for f, (alpha, phi) in enumerate(TARGETS_DEG):
                    daemon.apply({"cmd": "jog", "finger": f, "alpha_deg": alpha, "phi_deg": phi})
            bare: list[float] = []
            wrapped: list[float] = []
            bare_slot, daemon_slot = [0], [0]
            for _ in range(blocks):
                bare += _durations(tick, ticks // blocks, bare_slot)
                wrapped += _durations(daemon, ticks // blocks, daemon_slot)
            fault = _void(daemon, state)
            daemon.stopped()
        # Publications at slots 0, every, 2 every, ... (the enable made the next one due).
        every = daemon._publish_every
        publishing = [d for i, d in enumerate(wrapped) if i % every == 0]
        quiet = [d for i, d in enumerate(wrapped) if i % every != 0] or publishing
        out.append(
            TickCost(
                state,
                percentiles_us(bare, 1.0),
                percentiles_us(wrapped, 1.0),
                every,
                percentiles_us(publishing, 1.0)[0],
                percentiles_us(quiet, 1.0)[0],
                fault,
            )
        )
    return out


def _void(daemon: Daemon, state: str) -> str | None:
    """Why a timed daemon is not the one meant (a fault latched, another state), or None."""
    sup = daemon.tick.supervisor
    if sup.fault is not None:
        return f"fault {sup.fault} latched while timing: {sup.message}"
    if str(daemon.state) != state:
        return f"the daemon ended {daemon.state}, not {state}"
    return None


def round_trips(seconds: float) -> list[list[object]]:
    """Round trips of one client's requests, and the loop's lateness meanwhile.

    A client asking without pause keeps a core busy itself: with the spinning loop and
    the control process that is three busy processes on this machine's two cores.

    Each phase lasts longer than the loop's 8192-tick statistics window (4.1 s at 2 kHz),
    so the lateness figures of the status that ends it cover that phase alone.
    """
    tmp = Path(tempfile.mkdtemp(prefix="gripperd-bench-"))
    data = yaml.safe_load((ROOT / "config" / "sim.yaml").read_text())
    data["control_socket"] = {"path": str(tmp / "ctl.sock"), "group": None}
    data["log"] = {"format": "json", "status_interval_s": 0}
    data["record"] = {"directory": str(tmp / "records")}
    # Measure, do not fault: a loaded machine may miss deadlines in bursts.
    data["supervisor"] = {"max_overruns": 2000, "max_stall_s": 1.0}
    config = tmp / "sim.yaml"
    config.write_text(yaml.safe_dump(data))
    proc = subprocess.Popen(
        [sys.executable, "-m", "gripperd.commands.main", "run", "--config", str(config)],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    rows: list[list[object]] = []
    try:
        client = connect_when_ready(tmp / "ctl.sock", proc, lambda: "see its log")
        assert client("enable")["ok"]
        time.sleep(seconds)
        idle = client("status")["loop"]
        rows.append(["(no requests)", "-", "-", "-", idle["lateness_p99_us"], idle["skipped"]])
        for name, args, pause_s in (
            ("status, 10 per second (gripperctl status --watch)", {}, 0.1),
            ("status, 100 per second", {}, 0.01),
            ("status, without pause", {}, 0.0),
            ("jog, without pause", {"finger": 0, "dx_deg": 0.0, "dy_deg": 0.0}, 0.0),
        ):
            cmd = name.split(",")[0]
            before = client("status")["loop"]["skipped"]
            xs: list[float] = []
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                t0 = time.perf_counter()
                reply = client(cmd, **args)
                xs.append(time.perf_counter() - t0)
                assert reply["ok"], reply
                if pause_s:
                    time.sleep(pause_s)
            loop = client("status")["loop"]
            ms = np.asarray(xs) * 1e3
            rows.append(
                [
                    name,
                    float(np.percentile(ms, 50)),
                    float(np.percentile(ms, 99)),
                    float(ms.max()),
                    loop["lateness_p99_us"],
                    loop["skipped"] - before,
                ]
            )
        rows.append(_connections(tmp / "ctl.sock", client, seconds))
        rows.append(_refused_recordings(client, seconds))
        # A 10 s recording, then its CSV written by the control process (60000 rows).
        before = client("status")["loop"]["skipped"]
        assert client("record", seconds=10.0, name="bench.csv")["ok"]
        t0 = time.monotonic()
        while client("status")["recording"]["active"]:
            time.sleep(0.1)
        written_s = time.monotonic() - t0 - 10.0
        time.sleep(3.0)  # the statistics window (4.1 s) now covers the write
        loop = client("status")["loop"]
        rows.append(
            [
                f"record 10 s, then its write ({written_s:.1f} s)",
                "-",
                "-",
                "-",
                loop["lateness_p99_us"],
                loop["skipped"] - before,
            ]
        )
        client.close()
    finally:
        proc.terminate()
        proc.wait(30)
    return rows


def _connections(path: Path, client: Client, seconds: float) -> list[object]:
    """Connections opened and closed without pause (issue 10: 10000 cost 620 overruns)."""
    before = client("status")["loop"]["skipped"]
    n = full = 0
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        try:
            c = Client(path)
        except BlockingIOError:  # the listen backlog is full: the control process is behind
            full += 1
            time.sleep(0.001)
            continue
        c.close()
        n += 1
    loop = client("status")["loop"]
    return [
        f"connect/close x {n}",
        "-",
        "-",
        "-",
        loop["lateness_p99_us"],
        loop["skipped"] - before,
    ]


def _refused_recordings(client: Client, seconds: float) -> list[object]:
    """One short recording and 40 refused ones (issue 10: each request allocated 26 MB in
    the loop's process and cost about 49 ms of missed deadlines)."""
    before = client("status")["loop"]["skipped"]
    assert client("record", seconds=seconds, name="short.csv")["ok"]
    for i in range(40):
        assert not client("record", seconds=60.0, name=f"big{i}.csv")["ok"]  # busy
    while client("status")["recording"]["active"]:
        time.sleep(0.05)
    loop = client("status")["loop"]
    what = f"record {seconds:g} s + 40 of 60 s refused"
    return [what, "-", "-", "-", loop["lateness_p99_us"], loop["skipped"] - before]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=20000)
    ap.add_argument("--seconds", type=float, default=4.5, help="per socket phase")
    args = ap.parse_args()
    print(machine_line())
    print("\nPer tick on sim, three fingers [us]:\n")
    print(
        table(
            HEADER,
            [c.row() for c in tick_costs(args.ticks)],
        )
    )
    print("\nControl socket round trips against gripperd run at 2 kHz, one client [ms],")
    print("and the loop's lateness p99 [us] and missed deadlines meanwhile:\n")
    header = ["requests", "p50", "p99", "max", "loop lateness p99", "missed deadlines"]
    print(table(header, round_trips(args.seconds)))


if __name__ == "__main__":
    main()
