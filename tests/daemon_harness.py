"""A real ``gripperd run`` process for end-to-end tests, driven through its control socket."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
GRIPPERD = [sys.executable, "-m", "gripperd.commands.main"]


def e2e_config(tmp: Path, **sections: dict[str, Any]) -> dict[str, Any]:
    """A light configuration for tests: 500 Hz, plain sleep (2 cores), socket in ``tmp``.

    The schedule's limits are wide (a stall of up to 1 s, half the deadlines of a second
    missed): the machine running the suite is shared, and only the tests of those limits
    set them tight.
    """
    config: dict[str, Any] = {
        "control": {"rate_hz": 500},
        "loop": {"sleep": "sleep"},
        "supervisor": {"max_stall_s": 1.0, "max_overruns": 250},
        "hal": {
            "backend": "sim",
            "sim": {"seed": 1, "initial_pose_deg": [[10, 0], [10, 120], [10, 240]]},
        },
        "control_socket": {"path": str(tmp / "ctl.sock"), "group": None, "mode": 0o660},
        "record": {"directory": str(tmp / "records")},
        "log": {"format": "json", "status_interval_s": 0},
    }
    for name, values in sections.items():
        merged = dict(config.get(name, {}))
        for key, value in values.items():
            if isinstance(value, dict) and isinstance(merged.get(key), dict):
                merged[key] = {**merged[key], **value}
            else:
                merged[key] = value
        config[name] = merged
    return config


class Client:
    """One connection to the control socket: a JSON line out, a JSON line back."""

    def __init__(self, path: Path, timeout_s: float = 5.0) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.settimeout(timeout_s)
        self.sock.connect(str(path))
        self._file = self.sock.makefile("rwb")

    def raw(self, line: bytes) -> dict[str, Any]:
        self._file.write(line + b"\n")
        self._file.flush()
        reply = self._file.readline()
        if not reply:
            raise ConnectionError("the daemon closed the connection")
        value: dict[str, Any] = json.loads(reply)
        return value

    def __call__(self, cmd: str, **args: Any) -> dict[str, Any]:
        return self.raw(json.dumps({"cmd": cmd, **args}).encode())

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._file.close()
        self.sock.close()


def connect_when_ready(
    path: Path, popen: subprocess.Popen[str], log: Callable[[], str], timeout_s: float = 60.0
) -> Client:
    """A client of the control socket at ``path`` once the loop runs (it has ticked).

    ``popen`` is the daemon: its exit ends the wait (``log()`` says why).
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if popen.poll() is not None:
            raise RuntimeError(f"gripperd exited: {log()}")
        if path.exists():
            with contextlib.suppress(OSError):
                client = Client(path)
                status = client("status")
                if status.get("state") not in (None, "starting") and _ticked(status):
                    return client
                client.close()
        time.sleep(0.05)
    raise TimeoutError(f"the control socket never answered: {log()}")


def _ticked(status: dict[str, Any]) -> bool:
    """Whether the loop has run: the socket answers before it starts (signals sent in
    between would find no loop to stop)."""
    loop = status.get("loop") or {}
    return bool(loop.get("ticks"))


def wait_status(
    client: Client, predicate: Callable[[dict[str, Any]], bool], timeout_s: float = 20.0
) -> dict[str, Any]:
    """Poll ``status`` until ``predicate(status)``; the matching status."""
    deadline = time.monotonic() + timeout_s
    last: dict[str, Any] = {}
    while time.monotonic() < deadline:
        last = client("status")
        if predicate(last):
            return last
        time.sleep(0.02)
    raise TimeoutError(f"condition not met within {timeout_s} s; last status: {last}")


class Daemon:
    """``gripperd run --config`` in a subprocess; its JSON log lines collected by a thread."""

    def __init__(self, tmp: Path, config: dict[str, Any], *args: str) -> None:
        self.tmp = tmp
        self.config_path = tmp / "gripperd.yaml"
        self.config_path.write_text(yaml.safe_dump(config))
        self.socket = Path(config["control_socket"]["path"])
        self.events: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self.popen = subprocess.Popen(
            [*GRIPPERD, "run", "--config", str(self.config_path), *args],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert self.popen.stderr is not None
        self.stderr: list[str] = []
        self._reader = threading.Thread(target=self._read, args=(self.popen.stderr,), daemon=True)
        self._reader.start()
        self.client = connect_when_ready(self.socket, self.popen, self.log_text)

    def _read(self, stream: IO[str]) -> None:
        for raw in stream:
            line = raw.rstrip("\n")
            with self._lock:
                self.stderr.append(line)
                if line.startswith("{"):
                    with contextlib.suppress(json.JSONDecodeError):
                        self.events.append(json.loads(line))

    def log_text(self) -> str:
        with self._lock:
            return "\n".join(self.stderr)

    def event_names(self) -> list[str]:
        with self._lock:
            return [str(e.get("event")) for e in self.events]

    def __call__(self, cmd: str, **args: Any) -> dict[str, Any]:
        return self.client(cmd, **args)

    def status(self) -> dict[str, Any]:
        return self.client("status")

    def wait_for(
        self, predicate: Callable[[dict[str, Any]], bool], timeout_s: float = 20.0
    ) -> dict[str, Any]:
        """Poll ``status`` until ``predicate(status)``; the matching status."""
        return wait_status(self.client, predicate, timeout_s)

    def signal(self, sig: signal.Signals) -> None:
        self.popen.send_signal(sig)

    def stop(self, timeout_s: float = 30.0) -> int:
        """SIGTERM and wait; the exit code."""
        self.client.close()
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
        try:
            code = self.popen.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            code = self.popen.wait()
        self._reader.join(5.0)
        return code


@contextlib.contextmanager
def running(tmp: Path, config: dict[str, Any], *args: str) -> Iterator[Daemon]:
    """A started daemon, always stopped afterwards (SIGTERM, then SIGKILL)."""
    daemon = Daemon(tmp, config, *args)
    try:
        yield daemon
    finally:
        daemon.stop()


def run_as(uid: int, gid: int, groups: list[int], fn: Callable[[], int]) -> int:
    """``fn()``'s result (0..255) from a forked child running as ``uid``/``gid``/``groups``."""
    pid = os.fork()
    if pid == 0:  # the child
        code = 255
        try:
            os.setgroups(groups)
            os.setgid(gid)
            os.setuid(uid)
            code = fn()
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status)
