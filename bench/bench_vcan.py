"""CAN latency over vcan0 inside the SocketCAN VM (the runner ``$VCAN_VM``, as in the Makefile).

    python -m bench.bench_vcan [--seconds 5] [--rate 1000]

Runs ``bench.bench_can_latency --interface socketcan --channel vcan0`` inside the VM (this
project's machines have no CAN in their kernel; the VM is User-Mode Linux with one CPU
and slow system calls: behaviour, not the gripper computer's timing) and keeps its
table: per layout the ``lvdt->cmd`` latency (the last LVDT frame's kernel receive stamp
to COMMAND handed to the socket) and the ``read`` round trip, p50/p99, against a minimal
responder process and against the in-process echo bus.  Where the VM recipe is missing
the section says so and why.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bench.common import ROOT, Section, Stopwatch

VM = Path(os.environ.get("VCAN_VM", str(ROOT.parent / "shared" / "vcan" / "run-in-vcan-vm")))
#: The figures of the earlier issue (p50 / p99 [us], lvdt->cmd, 1 kHz, in the VM).
EARLIER = {"classic": (728.0, 4955.0), "fd": (390.0, 569.0)}
TIMEOUT_S = 600.0


def run_in_vm(seconds: float, rate_hz: float) -> tuple[int, str, str]:
    """The benchmark inside the VM: (exit status, stdout, stderr)."""
    cmd = [
        "bash",
        str(VM),
        sys.executable,
        "-m",
        "bench.bench_can_latency",
        "--interface",
        "socketcan",
        "--channel",
        "vcan0",
        "--seconds",
        f"{seconds:g}",
        "--rate",
        f"{rate_hz:g}",
    ]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    try:
        r = subprocess.run(
            cmd, cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT_S, env=env, check=False
        )
    except subprocess.TimeoutExpired:
        return 124, "", f"timed out after {TIMEOUT_S:g} s"
    return r.returncode, r.stdout, r.stderr


def parse_table(text: str) -> list[dict[str, str]]:
    """The markdown table of ``bench_can_latency`` as dicts (header -> cell)."""
    lines = [ln for ln in text.splitlines() if ln.startswith("|")]
    if len(lines) < 3:
        return []
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    return [
        dict(zip(header, (c.strip() for c in ln.strip("|").split("|")), strict=False))
        for ln in lines[2:]
    ]


def _p50_p99(cell: str) -> tuple[float, float] | None:
    try:
        a, b = (float(x) for x in cell.split("/"))
    except ValueError:
        return None
    return a, b


def section(quick: bool = False, seconds: float = 5.0, rate_hz: float = 1000.0) -> Section:
    watch = Stopwatch()
    title = "CAN latency over vcan (SocketCAN VM)"
    if quick:
        why = "skipped: --quick (the VM run takes 15-60 s; `make bench` runs it)"
        return Section("vcan", title, why, {"skipped": why}, skipped=why)
    if not VM.is_file():
        why = f"skipped: no VM recipe at {VM} (this kernel has no CAN; set VCAN_VM)"
        return Section("vcan", title, why, {"skipped": why}, skipped=why)
    status, out, err = run_in_vm(seconds, rate_hz)
    rows = parse_table(out)
    if status != 0 or not rows:
        tail = "\n".join(err.strip().splitlines()[-5:])
        why = f"skipped: the VM run failed (exit status {status}):\n\n```\n{tail}\n```"
        return Section("vcan", title, why, {"skipped": why, "status": status}, skipped=why)
    data: dict[str, Any] = {"rows": rows, "seconds": seconds, "rate_hz": rate_hz}
    compare = []
    for r in rows:
        if not r.get("bus", "").startswith("socketcan"):
            continue
        got = _p50_p99(r.get("lvdt->cmd p50/p99 [us]", ""))
        layout = r.get("layout", "")
        if got is None or layout not in EARLIER:
            continue
        e50, e99 = EARLIER[layout]
        compare.append(
            f"{layout}: lvdt->cmd p50 {got[0]:.0f} us / p99 {got[1]:.0f} us "
            f"(earlier {e50:.0f} / {e99:.0f} us)"
        )
        data[f"{layout}_lvdt_cmd_us"] = got
    table_text = "\n".join(ln for ln in out.splitlines() if ln.startswith("|"))
    body = "\n".join(
        [
            f"`bench.bench_can_latency --interface socketcan --channel vcan0 --seconds "
            f"{seconds:g} --rate {rate_hz:g}` inside `{VM.name}` (User-Mode Linux, one CPU, "
            "system calls ~100x slower than on the host: behaviour and relative figures, not "
            "the gripper computer's timing). `lvdt->cmd`: the last LVDT frame's kernel "
            "receive time to the COMMAND frame handed to the socket; `read`: SYNC out to "
            "the decoded answer (the responder's reaction included).",
            "",
            table_text,
            "",
            "Against the earlier measurement in the same VM: " + "; ".join(compare) + ".",
        ]
    )
    return Section("vcan", title, body, data, seconds=watch.seconds)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="measured seconds per layout")
    parser.add_argument("--rate", type=float, default=1000.0, help="loop rate [Hz]")
    args = parser.parse_args(argv)
    s = section(False, args.seconds, args.rate)
    print(f"# {s.title}\n\n{s.body}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
