"""Real gripperd processes for the end-to-end tests: one configuration, one daemon class.

``run_gripperd`` runs a subcommand to its end.  ``daemon_config`` is the light
configuration every test daemon starts from; ``Daemon`` is ``gripperd run`` on it, driven
through its control socket (``running`` stops it afterwards); ``Process`` is any gripperd
entry point whose log lines are collected (the HIL tests' ``gripperd node`` too).  The
fake daemon of the gripperctl tests is tests/test_gripperctl_support.py.
"""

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
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import IO, Any

import yaml

from hal.sim.config import REST_POSE_DEG

ROOT = Path(__file__).resolve().parents[1]
GRIPPERD = [sys.executable, "-m", "gripperd.commands.main"]


def run_gripperd(*args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    """``gripperd ARGS`` run to its end from the checkout, its output captured as text."""
    return subprocess.run(
        [*GRIPPERD, *args], capture_output=True, text=True, cwd=ROOT, timeout=timeout_s, check=False
    )


def merge_sections(
    config: dict[str, Any], sections: Mapping[str, Mapping[str, Any]]
) -> dict[str, Any]:
    """``config`` with each of ``sections`` merged into its section, a key's dict into
    that key's dict (``hal={"sim": {"seed": 2}}`` keeps the rest of ``hal.sim``)."""
    for name, values in sections.items():
        merged = dict(config.get(name) or {})
        for key, value in values.items():
            if isinstance(value, dict) and isinstance(merged.get(key), dict):
                merged[key] = {**merged[key], **value}
            else:
                merged[key] = value
        config[name] = merged
    return config


def daemon_config(tmp: Path, **sections: dict[str, Any]) -> dict[str, Any]:
    """A light configuration for tests: 500 Hz, plain sleep (2 cores), sim, files in ``tmp``.

    The sim starts the fingers tilted by 10 deg, phi defined (``hal=AT_REST``: straight).
    The schedule's limits are wide (a stall of up to 1 s, half the deadlines of a second
    missed): the machine running the suite is shared, and a burst of missed deadlines
    would otherwise latch a fault, or block a reset for a whole window, in the middle of a
    test about something else; only the tests of those limits set them tight.  JSON logs,
    parsed into ``Daemon.events``.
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
    return merge_sections(config, sections)


AT_REST: dict[str, Any] = {"sim": {"initial_pose_deg": [list(p) for p in REST_POSE_DEG]}}
"""``daemon_config(tmp, hal=AT_REST)``: the fingers straight at start (the sim's default),
phi undefined, instead of tilted."""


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


class Process:
    """``gripperd ARGS`` in a subprocess; its output lines collected by a thread, the JSON
    ones (log events) parsed.  ``name`` says which process a failure is about."""

    def __init__(self, name: str, *args: str) -> None:
        self.name = name
        self.lines: list[str] = []
        self.events: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self.popen = subprocess.Popen(
            [*GRIPPERD, *args],
            cwd=ROOT,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        assert self.popen.stdout is not None
        self._reader = threading.Thread(target=self._read, args=(self.popen.stdout,), daemon=True)
        self._reader.start()

    def _read(self, stream: IO[str]) -> None:
        for raw in stream:
            line = raw.rstrip("\n")
            with self._lock:
                self.lines.append(line)
                if line.startswith("{"):
                    with contextlib.suppress(json.JSONDecodeError):
                        self.events.append(json.loads(line))

    def log_text(self, last: int | None = None) -> str:
        """The output so far (its ``last`` lines)."""
        with self._lock:
            return "\n".join(self.lines[-last:] if last else self.lines)

    def event_names(self) -> list[str]:
        with self._lock:
            return [str(e.get("event")) for e in self.events]

    def _find(self, name: str) -> dict[str, Any] | None:
        with self._lock:
            return next((e for e in self.events if e.get("event") == name), None)

    def wait_event(self, name: str, timeout_s: float = 60.0) -> dict[str, Any]:
        """The first log event called ``name``, once it is out."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            found = self._find(name)
            if found is not None:
                return found
            if self.popen.poll() is not None:
                self._reader.join(timeout=2)
                found = self._find(name)
                if found is not None:
                    return found
                break
            time.sleep(0.02)
        raise AssertionError(
            f"{self.name}: no {name!r} event within {timeout_s} s:\n{self.log_text(30)}"
        )

    def finish(self, timeout_s: float = 60.0) -> int:
        """Its exit code, once it has exited by itself, and its output read."""
        self.popen.wait(timeout=timeout_s)
        self._reader.join(timeout=5)
        return self.popen.returncode

    def signal(self, sig: signal.Signals) -> None:
        self.popen.send_signal(sig)


class Daemon(Process):
    """``gripperd run --config`` on ``config``, started once its loop runs.

    ``d(cmd, **args)`` is a request on the daemon's own connection (``client``), held for
    the daemon's life: a daemon that outlives ``control_socket.idle_timeout_s`` without a
    request (a module's fixture) needs a longer one.
    """

    def __init__(self, tmp: Path, config: dict[str, Any], *args: str) -> None:
        self.tmp = tmp
        self.config = config
        self.config_path = tmp / "gripperd.yaml"
        self.config_path.write_text(yaml.safe_dump(config))
        self.socket = Path(config["control_socket"]["path"])
        super().__init__("gripperd", "run", "--config", str(self.config_path), *args)
        try:
            self.client = connect_when_ready(self.socket, self.popen, self.log_text)
        except BaseException:
            self.popen.kill()
            self.finish()
            raise

    def __call__(self, cmd: str, **args: Any) -> dict[str, Any]:
        return self.client(cmd, **args)

    def status(self) -> dict[str, Any]:
        return self.client("status")

    def wait_for(
        self, predicate: Callable[[dict[str, Any]], bool], timeout_s: float = 20.0
    ) -> dict[str, Any]:
        """Poll ``status`` until ``predicate(status)``; the matching status."""
        return wait_status(self.client, predicate, timeout_s)

    def stop(self, timeout_s: float = 30.0) -> int:
        """SIGTERM and wait (then SIGKILL); the exit code."""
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
