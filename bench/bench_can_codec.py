"""CAN codec cost per tick (p50/p99, microseconds) and the worst-case bus budget.

    python -m bench.bench_can_codec [--ticks N]

Per tick gripperd encodes one SYNC, decodes the LVDT answer (three frames classic, one
FD) into a ``Measurement`` and encodes one COMMAND; that is what is timed, on payloads
the node-side encoders made from recorded-like readings.  cantools on the DBC does the
same work for comparison.  The budget part prints the worst-case bus load at 1 kHz on
classic CAN at 1 Mbit/s and the highest loop rate each layout allows at 70 %.
"""

from __future__ import annotations

import argparse
import random
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bench.common import ROOT, machine_line, table, time_calls
from hal.can.budget import bus_budget
from hal.can.codec import (
    decode_lvdt_all,
    decode_lvdt_finger,
    encode_command,
    encode_lvdt_all,
    encode_lvdt_finger,
    encode_sync,
)
from hal.can.protocol import CLASSIC, FD, NodeState
from hal.model.params import FingerParams
from hal.types import CoilCommand, Measurement

DBC = ROOT / "config" / "gripper.dbc"


def make_readings(ticks: int, counts_per_m: float) -> list[list[float]]:
    rng = random.Random(0)
    return [[rng.randint(-8000, 8000) / counts_per_m for _ in range(9)] for _ in range(ticks)]


def struct_ticks(readings: list[list[float]], counts_per_m: float) -> dict[str, Any]:
    m_per_count = 1.0 / counts_per_m
    m, cmd = Measurement(), CoilCommand()
    cmd.coil[:] = [1, 2, 3]
    cmd.force_fraction[:] = [1.0, 0.5, 0.25]
    classic = [
        [encode_lvdt_finger(k & 255, NodeState.ACTIVE, f, r, counts_per_m) for f in range(3)]
        for k, r in enumerate(readings)
    ]
    fd = [
        encode_lvdt_all(k & 255, NodeState.ACTIVE, r, counts_per_m) for k, r in enumerate(readings)
    ]

    def classic_tick(k: int) -> object:
        encode_sync(k)
        f0, f1, f2 = classic[k]
        decode_lvdt_finger(f0, 0, m, m_per_count)
        decode_lvdt_finger(f1, 1, m, m_per_count)
        decode_lvdt_finger(f2, 2, m, m_per_count)
        return encode_command(k, cmd)

    def fd_tick(k: int) -> object:
        encode_sync(k)
        decode_lvdt_all(fd[k], m, m_per_count)
        return encode_command(k, cmd)

    return {"classic": (classic_tick, classic), "fd": (fd_tick, fd)}


def cantools_ticks(dbc: Path, frames: dict[str, Any]) -> dict[str, Callable[[int], object]]:
    import cantools  # noqa: PLC0415 - a test dependency, only for the comparison

    db = cantools.database.load_file(dbc)
    assert isinstance(db, cantools.database.can.Database)
    cmd: dict[str, float] = {"Seq": 0, "F0_Coil": 1, "F1_Coil": 2, "F2_Coil": 3}
    cmd |= {"F0_Force": 100.0, "F1_Force": 50.0, "F2_Force": 25.0}
    classic, fd = frames["classic"][1], frames["fd"][1]
    ids = CLASSIC.lvdt_ids

    def classic_tick(k: int) -> object:
        db.encode_message(CLASSIC.sync.frame_id, {"Seq": k & 255})
        for f in range(3):
            db.decode_message(ids[f], classic[k][f])
        return db.encode_message(CLASSIC.command.frame_id, cmd)

    def fd_tick(k: int) -> object:
        db.encode_message(FD.sync.frame_id, {"Seq": k & 255})
        db.decode_message(FD.lvdt[0].frame_id, fd[k])
        return db.encode_message(FD.command.frame_id, cmd)

    return {"classic": classic_tick, "fd": fd_tick}


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--ticks", type=int, default=20000)
    args = ap.parse_args()
    counts_per_m = FingerParams().lvdt_counts_per_m
    samples = make_readings(args.ticks, counts_per_m)
    ours = struct_ticks(samples, counts_per_m)
    rows: list[tuple[object, ...]] = []
    for layout in ("classic", "fd"):
        rows.append((layout, "struct (hal.can.codec)", *time_calls(ours[layout][0], args.ticks)))
    try:
        theirs = cantools_ticks(DBC, ours)
    except ImportError:
        theirs = {}
    for layout, tick in theirs.items():
        rows.append((layout, "cantools on the DBC", *time_calls(tick, min(args.ticks, 5000))))
    print(f"CAN codec per tick: SYNC + LVDT decode + COMMAND, three fingers ({machine_line()})\n")
    print(table(("layout", "codec", "p50 [us]", "p99 [us]"), rows))

    print("\nWorst-case bus budget (bit stuffing; heartbeats 2 x 10 Hz)\n")
    one_khz = bus_budget("classic", 1000.0, 1e6, 5e6, 0.1, 0.7)
    budget_rows = [
        (
            "classic 1 Mbit/s",
            one_khz.tick_s * 1e6,
            one_khz.measurement_s * 1e6,
            f"{one_khz.load * 100:.1f} %",
            f"{one_khz.max_rate_hz:.0f}",
        )
    ]
    for name, layout, bitrate, data_bitrate in (
        ("classic 500 kbit/s", "classic", 500e3, 500e3),
        ("fd 1/2 Mbit/s", "fd", 1e6, 2e6),
        ("fd 1/5 Mbit/s", "fd", 1e6, 5e6),
        ("fd 1/8 Mbit/s", "fd", 1e6, 8e6),
    ):
        bb = bus_budget(layout, 1000.0, bitrate, data_bitrate, 0.1, 0.7)
        budget_rows.append(
            (
                name,
                bb.tick_s * 1e6,
                bb.measurement_s * 1e6,
                f"{bb.load * 100:.1f} %",
                f"{bb.max_rate_hz:.0f}",
            )
        )
    header = ("bus", "tick [us]", "SYNC+LVDT [us]", "load at 1 kHz", "max rate at 70 % [Hz]")
    print(table(header, budget_rows))


if __name__ == "__main__":
    main()
