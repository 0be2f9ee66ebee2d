"""What the daemon adds: its per-tick cost, and the control socket's round trips.

    python -m bench.bench_daemon [--ticks N] [--requests N]

1. The same closed loop on the simulated gripper, ticked by ``ControlTick`` alone and by
   the ``Daemon`` around it (mailbox check, overrun budget, recording hook, watchdog
   gate, state), enabled and disabled: p50/p99 per tick [us].
2. A real ``gripperd run --config config/sim.yaml`` (2 kHz, the default spinning wait),
   its socket in a temporary directory: request -> reply round trips of ``status``
   (answered in the server thread) and ``jog`` (applied by the loop between two ticks).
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

from bench.common import ROOT, base_config, machine_line, table
from gripperd.cli.run import _daemon
from gripperd.daemon.sdnotify import Notifier
from tests.daemon_harness import Client

_K = [0]  # tick slots continue across blocks (the overrun budget sees no jump)


def _durations(fn: Callable[[int, float], object], ticks: int) -> list[float]:
    """Each call's duration [us]."""
    out = [0.0] * ticks
    clock = time.perf_counter_ns
    k = _K[0]
    gc.disable()
    try:
        for i in range(ticks):
            t0 = clock()
            fn(k + i, 0.0)
            out[i] = (clock() - t0) / 1e3
    finally:
        gc.enable()
    _K[0] = k + ticks
    return out


def tick_costs(ticks: int, blocks: int = 10) -> list[list[object]]:
    """Per-tick cost with and without the daemon around the tick, in alternating blocks."""
    rows: list[list[object]] = []
    cfg = base_config()
    for enabled in (True, False):
        daemon = _daemon(cfg, None, None, Notifier(None))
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
            for _ in range(blocks):
                bare += _durations(tick, ticks // blocks)
                wrapped += _durations(daemon, ticks // blocks)
            daemon.stopped()
        b = np.percentile(bare, [50, 99])
        w = np.percentile(wrapped, [50, 99])
        state = "enabled" if enabled else "disabled"
        rows.append([state, b[0], b[1], w[0], w[1], w[0] - b[0]])
    return rows


def round_trips(seconds: float) -> list[list[object]]:
    """Round trips of one client's requests, and the loop's lateness meanwhile.

    A client asking without pause keeps a core busy itself: with the spinning loop and
    the server thread that is three busy threads on this machine's two cores.

    Each phase lasts longer than the loop's 8192-tick statistics window (4.1 s at 2 kHz),
    so the lateness figures of the status that ends it cover that phase alone.
    """
    tmp = Path(tempfile.mkdtemp(prefix="gripperd-bench-"))
    data = yaml.safe_load((ROOT / "config" / "sim.yaml").read_text())
    data["control_socket"] = {"path": str(tmp / "ctl.sock"), "group": None}
    data["log"] = {"format": "json", "status_interval_s": 0}
    data["record"] = {"directory": str(tmp / "records")}
    config = tmp / "sim.yaml"
    config.write_text(yaml.safe_dump(data))
    proc = subprocess.Popen(
        [sys.executable, "-m", "gripperd.cli.main", "run", "--config", str(config)],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    rows: list[list[object]] = []
    try:
        deadline = time.monotonic() + 60
        while not (tmp / "ctl.sock").exists():
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError("gripperd did not start")
            time.sleep(0.05)
        client = Client(tmp / "ctl.sock")
        client("enable")
        time.sleep(seconds)
        idle = client("status")["loop"]
        rows.append(["(no requests)", "-", "-", "-", idle["lateness_p99_us"], idle["overruns"]])
        for name, args, pause_s in (
            ("status, 10 per second (gripperctl status --watch)", {}, 0.1),
            ("status, 100 per second", {}, 0.01),
            ("status, without pause", {}, 0.0),
            ("jog, without pause", {"finger": 0, "dx_deg": 0.0, "dy_deg": 0.0}, 0.0),
        ):
            cmd = name.split(",")[0]
            before = client("status")["loop"]["overruns"]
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
                    loop["overruns"] - before,
                ]
            )
        # A 10 s recording, then its CSV written by the writer thread (60000 rows).
        before = client("status")["loop"]["overruns"]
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
                loop["overruns"] - before,
            ]
        )
        client.close()
    finally:
        proc.terminate()
        proc.wait(30)
    return rows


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
    print("and the loop's lateness p99 [us] and overruns meanwhile:\n")
    header = ["requests", "p50", "p99", "max", "loop lateness p99", "overruns"]
    print(table(header, round_trips(args.seconds)))


if __name__ == "__main__":
    main()
