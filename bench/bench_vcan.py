"""CAN latency over vcan0 inside the SocketCAN VM (the runner ``$VCAN_VM``, as in the Makefile).

    python -m bench.bench_vcan [--seconds 5] [--rate 1000]

Runs ``bench.bench_can_latency --interface socketcan --channel vcan0`` inside the VM (this
project's machines have no CAN in their kernel; the VM is User-Mode Linux with one CPU
and slow system calls: behaviour, not the gripper computer's timing) and keeps its
table: per layout the ``lvdt->cmd`` latency (the last LVDT frame's kernel receive stamp
to COMMAND handed to the socket) and the ``read`` round trip, p50/p99, against a minimal
responder process and against the in-process echo bus.

Then the real per-tick work (issue 12): ``bench.bench_can_latency --control`` twice in
the VM, compiled and interpreted (``GRIPPERD_PURE=1`` passes into the guest: the runner
exports the environment, and the guest's run says which hot path it loaded): the
``ControlTick`` on the FD layout at its highest budgeted rate on the fixed-rate loop, its
overruns by cause.  Where the VM recipe is missing or its run fails the section says so
and why.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bench.bench_can_latency import CONTROL_HEADER, control_config, control_row
from bench.common import ROOT, Section, Stopwatch, table
from hal.hot_path import HOT_PATH, PURE_ENV

VM = Path(os.environ.get("VCAN_VM", str(ROOT.parent / "shared" / "vcan" / "run-in-vcan-vm")))
#: The figures of the earlier issue (p50 / p99 [us], lvdt->cmd, 1 kHz, in the VM).
EARLIER = {"classic": (728.0, 4955.0), "fd": (390.0, 569.0)}
TIMEOUT_S = 600.0


def run_in_vm(
    seconds: float, rate_hz: float, *extra: str, pure: bool | None = None
) -> tuple[int, str, str]:
    """``bench_can_latency`` inside the VM: (exit status, stdout, stderr).  ``pure``: run
    it interpreted (True) or as this process's hot path is (False); None: this process's
    environment as it is."""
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
        *extra,
    ]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    if pure is not None:
        env.pop(PURE_ENV, None)
        if pure:
            env[PURE_ENV] = "1"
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


def _failure(status: int, err: str) -> str:
    tail = "\n".join(err.strip().splitlines()[-5:])
    return f"the VM run failed (exit status {status}):\n\n```\n{tail}\n```"


def fd_rate_hz() -> float:
    """The FD layout's highest budgeted rate [Hz] that ``--control`` runs at."""
    return control_config("socketcan", "vcan0").control.rate_hz


def fd_control(seconds: float) -> dict[str, Any]:
    """The real per-tick work in the VM, compiled then interpreted: ``run_control_case``'s
    figures per hot path (None where its run failed, ``skipped`` says why)."""
    out: dict[str, Any] = {"rate_hz": fd_rate_hz()}
    why: list[str] = []
    for key, pure in (("compiled", False), ("interpreted", True)):
        status, text, err = run_in_vm(seconds, 1000.0, "--control", pure=pure)
        lines = [ln for ln in text.splitlines() if ln.startswith("json: ")]
        if status != 0 or not lines:
            out[key] = None
            why.append(f"{key}: {_failure(status, err)}")
            continue
        r = json.loads(lines[-1].removeprefix("json: "))
        if r["compiled"] != (not pure and HOT_PATH.compiled):
            why.append(f"{key}: the guest's hot path was {r['hot_path']}")
        out[key] = r
    out["skipped"] = "; ".join(why) or None
    compiled = out["compiled"]
    out["met"] = None if compiled is None or not compiled["compiled"] else compiled["compute"] == 0
    return out


def _control_text(fd: dict[str, Any], seconds: float) -> str:
    rows = [control_row(fd[k]) for k in ("compiled", "interpreted") if fd.get(k)]
    cfg = control_config("socketcan", "vcan0")
    can = cfg.hal.can
    lines = [
        "### CAN FD at its highest budgeted rate: the real per-tick work",
        "",
        f"`bench.bench_can_latency --control --interface socketcan --channel vcan0 --seconds "
        f"{seconds:g}` in the VM, compiled and interpreted (`GRIPPERD_PURE=1`): the "
        f"`ControlTick` (controller, supervisor) on the `can` backend, layout fd at "
        f"{can.bitrate / 1e6:g}/{can.data_bitrate / 1e6:g} Mbit/s (config/vcan-vm.yaml's "
        f"bitrates), on the fixed-rate loop (`{cfg.loop.sleep}`) at {fd['rate_hz']:g} Hz, "
        f"the highest rate `hal.can.config`'s budget accepts within max_bus_load "
        f"{can.max_bus_load:g}, against the minimal responder process. *Compute*: the "
        "tick's wall time from the end of the backend's read to the start of its write "
        "(an upper bound: the VM's clock reads are system calls, and a host descheduling "
        "the VM shows as compute); an overrun is caused by compute when the tick before it "
        "spent more than a period in compute without being preempted (docs/benchmarks.md).",
        "",
    ]
    if rows:
        lines += [table(CONTROL_HEADER, rows), ""]
    if fd["skipped"]:
        lines += [f"skipped: {fd['skipped']}", ""]
    return "\n".join(lines)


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
        why = f"skipped: {_failure(status, err)}"
        return Section("vcan", title, why, {"skipped": why, "status": status}, skipped=why)
    fd = fd_control(seconds)
    data: dict[str, Any] = {
        "rows": rows,
        "seconds": seconds,
        "rate_hz": rate_hz,
        "fd_control": fd,
    }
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
            "",
            _control_text(fd, seconds),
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
