"""Hardware-in-the-loop tests on SocketCAN vcan0, with real processes.

They need a kernel with SocketCAN and vcan0 up.  ``make test`` runs them directly where
the host has vcan0, and otherwise inside the SocketCAN VM the Makefile's ``VCAN_VM``
runs (a small VM with SocketCAN).  On a machine with neither they skip, saying why.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cantools
import pytest
import yaml

from tests.daemon_harness import (
    ROOT,
    Client,
    Process,
    connect_when_ready,
    merge_sections,
    wait_status,
)

CHANNEL = os.environ.get("GRIPPERD_HIL_CHANNEL", "vcan0")
_RATE = os.environ.get("GRIPPERD_HIL_RATE_HZ")
HIL_RATE_HZ = float(_RATE) if _RATE else None


_loaded = cantools.database.load_file(str(ROOT / "config" / "gripper.dbc"), strict=True)
assert isinstance(_loaded, cantools.database.can.Database)
DBC = _loaded
"""config/gripper.dbc: the tests' own decoder of what crosses the bus."""


def decode(ident: int, data: bytes) -> dict[str, float]:
    """A frame's signals as numbers (no value-table names), decoded with the DBC."""
    decoded = DBC.decode_message(ident, data, decode_choices=False)
    assert isinstance(decoded, dict)
    # with decode_choices=False every signal value is an int or a float
    return {str(k): float(v) for k, v in decoded.items()}  # type: ignore[arg-type]


def _vcan_available() -> str | None:
    """None when vcan0 can be used, else the reason it cannot."""
    if not Path(f"/sys/class/net/{CHANNEL}").exists():
        return f"no {CHANNEL} here (run `make hil`, which uses the SocketCAN VM of VCAN_VM)"
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        s.bind((CHANNEL,))
        s.close()
    except OSError as exc:
        return f"cannot open a CAN_RAW socket on {CHANNEL}: {exc}"
    if shutil.which("candump") is None or shutil.which("cangen") is None:
        return "can-utils (candump, cangen) are not installed"
    return None


_REASON = _vcan_available()


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    if _REASON is None:
        return
    skip = pytest.mark.skip(reason=_REASON)
    for item in items:
        if "tests/hil" in str(item.fspath):
            item.add_marker(skip)


@pytest.fixture
def hil_config(tmp_path: Path) -> Path:
    """config/vcan-vm.yaml as shipped (the VM's profile), with this test's socket and
    recording paths, the channel and JSON logs; ``GRIPPERD_HIL_RATE_HZ`` sets the rate."""
    data = yaml.safe_load((ROOT / "config" / "vcan-vm.yaml").read_text())
    if HIL_RATE_HZ is not None:
        data["control"]["rate_hz"] = HIL_RATE_HZ
    data.setdefault("log", {})["format"] = "json"
    data["hal"]["can"]["channel"] = CHANNEL
    data["control_socket"] = {"path": str(tmp_path / "ctl.sock"), "group": None, "mode": 0o600}
    data["record"] = {"directory": str(tmp_path / "records")}
    path = tmp_path / "vcan.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture
def spawn() -> Iterator[Any]:
    """``spawn(name, *args)``: ``gripperd ARGS`` as a ``Process``, SIGKILLed at the end if
    it still runs."""
    procs: list[Process] = []

    def _spawn(name: str, *args: str) -> Process:
        proc = Process(name, *args)
        procs.append(proc)
        return proc

    yield _spawn
    for p in procs:
        if p.popen.poll() is None:
            p.popen.send_signal(signal.SIGKILL)
            p.popen.wait(timeout=10)


@pytest.fixture
def candump(tmp_path: Path) -> Iterator[Any]:
    """Record the bus with can-utils' candump -L (a log line per frame, host timestamps)."""
    started: list[subprocess.Popen[bytes]] = []
    path = tmp_path / "candump.log"

    def _start() -> Path:
        fh = path.open("wb")
        p = subprocess.Popen(
            ["candump", "-L", CHANNEL],
            stdout=fh,
            stderr=subprocess.DEVNULL,
            # SIGINT ends it below, even if this run inherited SIGINT ignored (a job in the
            # background of a shell script)
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # noqa: PLW1509
        )
        started.append(p)
        time.sleep(0.2)
        return path

    yield _start
    for p in started:
        p.send_signal(signal.SIGINT)
        p.wait(timeout=10)


def read_candump(path: Path) -> list[tuple[float, int, bytes]]:
    """(timestamp, id, data) of every frame of a ``candump -L`` log (classic and FD)."""
    frames = []
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) < 3:
            continue
        ts = float(parts[0].strip("()"))
        ident, _, payload = parts[2].partition("#")
        if payload.startswith("#"):  # CAN FD: ID##<flags><data>
            payload = payload[2:]
        if payload.startswith("R"):
            continue
        frames.append((ts, int(ident, 16), bytes.fromhex(payload)))
    return frames


def connect_socket(path: Path, run: Process, timeout_s: float = 60.0) -> Client:
    """A client of ``run``'s control socket, once it answers past ``starting``."""
    return connect_when_ready(path, run.popen, lambda: run.log_text(20), timeout_s)


def configure(hil_config: Path, **sections: dict[str, Any]) -> dict[str, Any]:
    """``hil_config`` with ``sections`` merged in (``merge_sections``), written back."""
    data: dict[str, Any] = merge_sections(yaml.safe_load(hil_config.read_text()), sections)
    hil_config.write_text(yaml.safe_dump(data))
    return data


def start_pair(spawn: Any, config: Path, *run_args: str) -> tuple[Process, Process]:
    """``gripperd node`` on ``config``, then (once it has started) ``gripperd run``."""
    node = spawn("node", "node", "--config", str(config))
    node.wait_event("node_started", timeout_s=60)
    run = spawn("gripperd", "run", "--config", str(config), *run_args)
    return node, run


def start_connected(spawn: Any, config: Path) -> tuple[Process, Process, Client]:
    """``start_pair``, and a client of gripperd's control socket once it answers."""
    node, run = start_pair(spawn, config)
    path = Path(yaml.safe_load(config.read_text())["control_socket"]["path"])
    return node, run, connect_socket(path, run)


def enable_and_move(client: Client, alpha_deg: float = 20.0) -> None:
    """Enable, jog finger 0, and wait until its coils fire."""
    assert client("enable")["state"] == "enabled"
    assert client("jog", finger=0, alpha_deg=alpha_deg, phi_deg=60.0)["ok"]
    wait_status(client, lambda s: s["fingers"][0]["coil"] != 0)


def enable_and_hold(client: Client, alpha_deg: float = 20.0) -> None:
    """``enable_and_move``, then wait until finger 0 holds its target (settled): a fixed
    wait is too short where a loaded host slows the VM."""
    enable_and_move(client, alpha_deg)
    wait_status(client, lambda s: s["fingers"][0]["settled"], timeout_s=60)
