"""Support of the gripperctl tests (this module holds no tests): a fake daemon, gripperctl.

``FakeServer`` is a real ``AF_UNIX`` listening socket served by a thread: each request
line goes to a handler that returns the raw bytes to answer, ``None`` to stay silent, or
bytes ending in ``CLOSE`` to send the bytes before it and hang up.  ``FakeGripperd`` is
such a handler that speaks docs/control-protocol.md from an in-memory model (states,
fault, targets, envelope, recordings), with knobs for how soon a finger settles and a
recording is written.  A real gripperd for the end-to-end tests is
tests/daemon_harness.py's ``Daemon``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import pwd
import socket
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, Final, Self

from gripperd.display import PHI_MIN_ALPHA_DEG
from gripperd.protocol.record_format import RECORD_COLUMNS
from tests.daemon_harness import run_as

CLOSE: Final = b"<close>"
"""The end of a handler's answer that closes the connection after the bytes before it."""

Handler = Callable[[bytes], bytes | None]


class FakeServer:
    """A thread serving one Unix socket; every connection in its own (daemon) thread.

    ``idle_timeout_s``: a client that sends no complete request for that long is hung up
    on, after ``farewell`` (as gripperd drops idle clients).  ``backlog`` is the listen
    queue; with ``accepting=False`` nothing is accepted until ``accept_now()``.
    """

    def __init__(
        self,
        path: Path,
        handler: Handler,
        *,
        idle_timeout_s: float | None = None,
        farewell: bytes = b"",
        backlog: int = 16,
        accepting: bool = True,
    ) -> None:
        self.path = path
        self.handler = handler
        self.idle_timeout_s = idle_timeout_s
        self.farewell = farewell
        self.backlog = backlog
        self.lines: list[bytes] = []
        self.connections = 0
        self.closed = 0
        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._conns: list[socket.socket] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._accepting = threading.Event()
        if accepting:
            self._accepting.set()

    def accept_now(self) -> None:
        """Start accepting the connections queued so far and every later one."""
        self._accepting.set()

    def start(self) -> Self:
        self._listener.bind(str(self.path))
        self._listener.listen(self.backlog)
        self._listener.settimeout(0.1)
        threading.Thread(target=self._accept, daemon=True, name="fake-accept").start()
        return self

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def requests(self) -> list[dict[str, Any]]:
        """Every request line received so far that was a JSON object."""
        with self._lock:
            lines = list(self.lines)
        out = []
        for line in lines:
            with contextlib.suppress(ValueError):
                value = json.loads(line)
                if isinstance(value, dict):
                    out.append(value)
        return out

    def commands(self) -> list[str]:
        return [str(r.get("cmd")) for r in self.requests()]

    def wait_all_closed(self, timeout_s: float = 10.0) -> None:
        """Until every connection accepted so far has been closed by this server."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                if self.closed >= self.connections:
                    return
            assert time.monotonic() < deadline, "the fake did not close its connections"
            time.sleep(0.005)

    def drop_clients(self) -> None:
        """Hang up on every connected client, keep listening (a daemon dropping clients)."""
        with self._lock:
            conns, self._conns = list(self._conns), []
        for c in conns:
            with contextlib.suppress(OSError):
                c.shutdown(socket.SHUT_RDWR)

    def close(self) -> None:
        """Stop accepting and hang up on every client (a daemon that died)."""
        self._stop.set()
        with contextlib.suppress(OSError):
            self._listener.close()
        with self._lock:
            conns = list(self._conns)
        for c in conns:  # each serving thread closes its own socket
            with contextlib.suppress(OSError):
                c.shutdown(socket.SHUT_RDWR)
        with contextlib.suppress(OSError):
            self.path.unlink()

    def _accept(self) -> None:
        while not self._stop.is_set():
            if not self._accepting.wait(0.05):
                continue
            try:
                conn, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            with self._lock:
                self._conns.append(conn)
                self.connections += 1
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        buf = b""
        try:
            conn.settimeout(self.idle_timeout_s)
            while not self._stop.is_set():
                try:
                    chunk = conn.recv(65536)
                except TimeoutError:  # idle: say goodbye, hang up
                    if self.farewell:
                        conn.sendall(self.farewell)
                    return
                if not chunk:
                    return
                buf += chunk
                while b"\n" in buf:
                    line, _, buf = buf.partition(b"\n")
                    with self._lock:
                        self.lines.append(line)
                    answer = self.handler(line)
                    if answer is not None and answer.endswith(CLOSE):
                        conn.sendall(answer[: -len(CLOSE)])
                        return
                    if answer is not None:
                        conn.sendall(answer)
        except OSError:
            return
        finally:
            with contextlib.suppress(OSError):
                conn.close()
            with self._lock:
                self.closed += 1


def always(answer: bytes | None) -> Handler:
    """A handler that answers every request with ``answer``."""
    return lambda _line: answer


def reply_line(value: dict[str, Any]) -> bytes:
    return json.dumps(value).encode() + b"\n"


class FakeGripperd:
    """docs/control-protocol.md from an in-memory model of the gripper.

    ``settle_after``: status requests after a jog until that finger is at its target and
    ``settled`` (None: never).  ``record_after``: status requests until a recording is
    written (None: never); ``record_error`` makes the write fail.  ``null_phi``: phi is
    ``null`` below ``PHI_MIN_ALPHA_DEG`` as the protocol says (False: an older gripperd that
    sends a phi for a straight finger too).  ``diagnostics``: the backend's (None: an
    older gripperd, whose reply has no such key).
    """

    def __init__(self, record_dir: Path | None = None) -> None:
        self.state = "disabled"
        self.fault: dict[str, Any] | None = None
        self.max_alpha = 30.0
        self.pose = [[10.0, 0.0], [10.0, 120.0], [10.0, -120.0]]
        self.target = [list(p) for p in self.pose]
        self.pending = [0, 0, 0]  # status polls left before each finger settles
        self.settle_after: int | None = 2
        self.record_dir = record_dir
        self.record_after: int | None = 2
        self.record_error: str | None = None
        self.recording: dict[str, Any] | None = None
        self._record_left = 0
        self.null_phi = True
        self.diagnostics: dict[str, Any] | None = None
        self.lock = threading.Lock()

    def __call__(self, line: bytes) -> bytes | None:
        request = json.loads(line)
        with self.lock:
            return reply_line(self.apply(request))

    def apply(self, r: dict[str, Any]) -> dict[str, Any]:
        cmd = r.get("cmd")
        if cmd == "status":
            return self.status()
        if cmd == "enable":
            if self.state == "fault":
                return {"ok": False, "error": f"in fault ({self._fault_str()}): reset first"}
            self.state = "enabled"
            self.target = [list(p) for p in self.pose]
            return {"ok": True, "state": "enabled"}
        if cmd == "disable":
            if self.state != "fault":
                self.state = "disabled"
            return {"ok": True, "state": self.state}
        if cmd == "estop":
            self.state = "fault"
            self.fault = {
                "code": "estop",
                "message": "operator e-stop",
                "cause_active": False,
                "causes": ["estop"],
            }
            return {"ok": True, "state": "fault"}
        if cmd == "reset":
            if self.state == "fault":
                self.state, self.fault = "disabled", None
            return {"ok": True, "state": self.state}
        if cmd == "jog":
            return self.jog(r)
        if cmd == "record":
            return self.record(r)
        return {"ok": False, "error": f"unknown command {cmd!r}"}

    def _fault_str(self) -> str:
        f = self.fault or {}
        return f"{f.get('code')}: {f.get('message')}"

    def jog(self, r: dict[str, Any]) -> dict[str, Any]:
        finger = r.get("finger")
        if not isinstance(finger, int) or not 0 <= finger < 3:
            return {"ok": False, "error": f"no finger {finger}: fingers are 0..2"}
        if self.state == "fault":
            return {"ok": False, "error": f"in fault ({self._fault_str()})"}
        if self.state != "enabled":
            return {"ok": False, "error": "gripper is disabled: enable it first"}
        if "alpha_deg" in r:
            alpha, phi = float(r["alpha_deg"]), float(r["phi_deg"])
        else:
            ta, tp = self.target[finger]
            x = ta * math.cos(math.radians(tp)) + float(r["dx_deg"])
            y = ta * math.sin(math.radians(tp)) + float(r["dy_deg"])
            alpha, phi = math.hypot(x, y), math.degrees(math.atan2(y, x))
        if alpha > self.max_alpha:
            return {
                "ok": False,
                "error": f"target alpha {alpha:.2f} deg is outside the envelope "
                f"(reference.max_alpha_deg = {self.max_alpha:g})",
            }
        self.target[finger] = [alpha, phi]
        self.pending[finger] = self.settle_after if self.settle_after is not None else -1
        return {
            "ok": True,
            "finger": finger,
            "target_alpha_deg": alpha,
            "target_phi_deg": self._phi(alpha, phi),
            "target_x_deg": alpha * math.cos(math.radians(phi)),
            "target_y_deg": alpha * math.sin(math.radians(phi)),
        }

    def record(self, r: dict[str, Any]) -> dict[str, Any]:
        assert self.record_dir is not None
        if self.recording is not None and self.recording.get("active"):
            return {"ok": False, "error": "a recording is already running"}
        name = r.get("name", "record-20261213T120000Z.csv")
        seconds = float(r["seconds"])
        path = str(self.record_dir / name)
        self.recording = {"active": True, "path": path, "seconds": seconds, "elapsed_s": 0.0}
        self._record_left = self.record_after if self.record_after is not None else -1
        return {"ok": True, "path": path, "seconds": seconds}

    def _advance(self) -> None:
        for i in range(3):
            if self.pending[i] > 0:
                self.pending[i] -= 1
                if self.pending[i] == 0:
                    self.pose[i] = list(self.target[i])
        rec = self.recording
        if rec is not None and rec.get("active") and self._record_left > 0:
            self._record_left -= 1
            assert self.record_after is not None
            done = 1.0 - self._record_left / self.record_after
            rec["elapsed_s"] = round(rec["seconds"] * done, 6)
            if self._record_left == 0:
                path = Path(rec["path"])
                if self.record_error is None:
                    path.write_text(recording_csv(), encoding="utf-8")
                    self.recording = {
                        "active": False,
                        "path": rec["path"],
                        "seconds": rec["seconds"],
                        "rows": 6,
                        "error": None,
                    }
                else:
                    self.recording = {
                        "active": False,
                        "path": rec["path"],
                        "seconds": rec["seconds"],
                        "rows": 0,
                        "error": self.record_error,
                    }

    def _phi(self, alpha: float, phi: float) -> float | None:
        return None if self.null_phi and alpha < PHI_MIN_ALPHA_DEG else phi

    def status(self) -> dict[str, Any]:
        self._advance()
        fingers = []
        for i in range(3):
            a, p = self.pose[i]
            ta, tp = self.target[i]
            at_target = self.pending[i] == 0
            ra, rp = (ta, tp) if at_target else ((a + ta) / 2, (p + tp) / 2)
            err = math.hypot(
                a * math.cos(math.radians(p)) - ta * math.cos(math.radians(tp)),
                a * math.sin(math.radians(p)) - ta * math.sin(math.radians(tp)),
            )
            fingers.append(
                {
                    "finger": i,
                    "alpha_deg": a,
                    "phi_deg": self._phi(a, p),
                    "ref_alpha_deg": ra,
                    "ref_phi_deg": self._phi(ra, rp),
                    "target_alpha_deg": ta,
                    "target_phi_deg": self._phi(ta, tp),
                    "x_deg": a * math.cos(math.radians(p)),
                    "y_deg": a * math.sin(math.radians(p)),
                    "ref_x_deg": ra * math.cos(math.radians(rp)),
                    "ref_y_deg": ra * math.sin(math.radians(rp)),
                    "target_x_deg": ta * math.cos(math.radians(tp)),
                    "target_y_deg": ta * math.sin(math.radians(tp)),
                    "error_deg": err,
                    "coil": 0 if at_target else 2,
                    "settled": at_target and err < 0.5,
                }
            )
        reply = {
            "ok": True,
            "state": self.state,
            "backend": "fake",
            "hot_path": "interpreted (a fake daemon)",
            "uptime_s": 1.5,
            "fault": self.fault,
            "fingers": fingers,
            "loop": {
                "rate_hz": 500.0,
                "ticks": 750,
                "overruns": 0,
                "skipped": 0,
                **dict.fromkeys(
                    (f"{what}_{p}_us" for what in ("lateness", "compute") for p in _PERCENTILES),
                    12.5,
                ),
                "age_s": 0.001,
            },
            "recording": self.recording,
        }
        if self.diagnostics is not None:
            reply["diagnostics"] = self.diagnostics
        return reply


_PERCENTILES: Final = ("p50", "p99", "max")


def recording_text(rows: Iterable[Mapping[str, float]]) -> str:
    """A recording in the format of ``RECORD_COLUMNS``: a missing value or NaN is empty.

    Written here field by field, independently of the daemon's recorder.
    """

    def field(value: float | None) -> str:
        return "" if value is None or math.isnan(value) else repr(float(value))

    lines = [",".join(RECORD_COLUMNS)]
    lines += [",".join(field(row.get(c)) for c in RECORD_COLUMNS) for row in rows]
    return "\n".join(lines) + "\n"


def pose_fields(suffix: str, alpha_deg: float, phi_deg: float) -> dict[str, float]:
    """``alpha{suffix}_deg`` .. ``y{suffix}_deg`` of a pose; phi NaN below the threshold."""
    x = alpha_deg * math.cos(math.radians(phi_deg))
    y = alpha_deg * math.sin(math.radians(phi_deg))
    phi = phi_deg if alpha_deg >= PHI_MIN_ALPHA_DEG else math.nan
    return {
        f"alpha{suffix}_deg": alpha_deg,
        f"phi{suffix}_deg": phi,
        f"x{suffix}_deg": x,
        f"y{suffix}_deg": y,
    }


def recording_csv() -> str:
    """A tiny recording with the protocol's columns: two ticks of three fingers."""
    rows = []
    for t in (0.0, 0.002):
        for f in range(3):
            row = {"t_s": t, "lateness_us": 12.5, "finger": f, "state": 1, "coil": 1 + f}
            row |= pose_fields("", 10 + t, 120.0 * f)
            row |= pose_fields("_ref", 10 + t, 120.0 * f)
            row |= pose_fields("_target", 20.0, 120.0 * f)
            row |= {"lvdt1_mm": 0.1, "lvdt2_mm": -0.05, "lvdt3_mm": -0.05}
            rows.append(row)
    return recording_text(rows)


# ----------------------------------------------------------------------------- gripperctl itself

GRIPPERCTL_SCRIPT: Final = Path(sys.executable).parent / "gripperctl"


def gripperctl_argv() -> list[str]:
    """The installed ``gripperctl`` entry point (else the module, in the same interpreter)."""
    if GRIPPERCTL_SCRIPT.exists():
        return [str(GRIPPERCTL_SCRIPT)]
    return [sys.executable, "-m", "gripperd.gripperctl.main"]


def gripperctl_as_nobody(argv: list[str]) -> tuple[int, str]:
    """``gripperctl``'s ``main(argv)`` run as ``nobody`` (no groups): exit code, stderr.

    In a forked child, after setuid: the code is already in memory, so this works wherever
    the checkout lives (a clone under a 0700 directory, which ``nobody`` could not read to
    start a new interpreter from).  Only the socket's permissions are then in the way.
    """
    from gripperd.gripperctl.main import main  # noqa: PLC0415 - loaded before the fork

    nobody = pwd.getpwnam("nobody")
    with tempfile.TemporaryFile("w+", encoding="utf-8") as out:  # opened before setuid

        def child() -> int:
            sys.stderr = sys.stdout = out
            os.chdir("/")
            try:
                code = main(argv)
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 1
            out.flush()
            return code

        code = run_as(nobody.pw_uid, nobody.pw_gid, [], child)
        out.seek(0)
        return code, out.read()
