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
from collections.abc import Callable
from pathlib import Path

import numpy as np
import yaml

from bench.common import ROOT, base_config, machine_line, percentiles_us, table
from gripperd.commands.run import _daemon
from gripperd.daemon.sdnotify import Notifier
from gripperd.daemon.shared import SharedRegion
from tests.daemon_harness import Client, connect_when_ready


def _durations(fn: Callable[[int, float], object], ticks: int, slot: list[int]) -> list[float]:
    """Each call's duration [us]; ``slot`` continues across blocks of the same ``fn``, so
    its schedule checks see no jump."""
    out = [0.0] * ticks
    clock = time.perf_counter_ns
    k = slot[0]
    gc.disable()
    try:
        for i in range(ticks):
            t0 = clock()
            fn(k + i, 0.0)
            out[i] = (clock() - t0) / 1e3
    finally:
        gc.enable()
    slot[0] = k + ticks
    return out


def tick_costs(ticks: int, blocks: int = 10) -> list[list[object]]:
    """Per-tick cost with and without the daemon around the tick, in alternating blocks."""
    rows: list[list[object]] = []
    cfg = base_config()
    for enabled in (True, False):
        shared = SharedRegion(cfg.loop.stats_window, 0)
        daemon = _daemon(cfg, None, None, Notifier(None), shared, None)
        tick = daemon.tick
        with tick.backend:
            tick.start()
            daemon.started()
            if enabled:
                daemon.apply({"cmd": "enable"})
                for f in range(3):
                    daemon.apply({"cmd": "jog", "finger": f, "alpha_deg": 20.0, "phi_deg": 60.0})
            bare: list[float] = []
            wrapped: list[float] = []
            bare_slot, daemon_slot = [0], [0]
            for _ in range(blocks):
                bare += _durations(tick, ticks // blocks, bare_slot)
                wrapped += _durations(daemon, ticks // blocks, daemon_slot)
            daemon.stopped()
        b = percentiles_us(bare, 1.0)
        w = percentiles_us(wrapped, 1.0)
        state = "enabled" if enabled else "disabled"
        rows.append([state, b[0], b[1], w[0], w[1], w[0] - b[0]])
    return rows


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
            ["state", "ControlTick p50", "p99", "Daemon p50", "p99", "added p50"],
            tick_costs(args.ticks),
        )
    )
    print("\nControl socket round trips against gripperd run at 2 kHz, one client [ms],")
    print("and the loop's lateness p99 [us] and missed deadlines meanwhile:\n")
    header = ["requests", "p50", "p99", "max", "loop lateness p99", "missed deadlines"]
    print(table(header, round_trips(args.seconds)))


if __name__ == "__main__":
    main()
