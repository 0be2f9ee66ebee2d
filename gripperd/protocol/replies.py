"""The control protocol's replies, typed, and the parser that checks one received.

On the wire a request and a reply are each one JSON object (``Request``, ``Reply``).
``parse_reply(StatusReply, value)`` checks a reply against one of the frozen dataclasses
here and returns it typed, or raises ``ReplyError`` naming the first bad field
(``fingers[1].alpha_deg: must be a number or null, got 'x'``).  Fields not declared here
are ignored: a newer gripperd may add some.  numpy-free (gripperctl imports it at every
start); docs/control-protocol.md lists every field, generated from these classes.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Final, TypeVar

from gripperd.errors import GripperdError
from hal.types import N_FINGERS

Request = dict[str, Any]
"""A request as it crosses the wire: ``{"cmd": name, **arguments}``."""
Reply = dict[str, Any]
"""A reply as it crosses the wire: ``{"ok": true, ...}`` or ``{"ok": false, "error": ...}``."""

T = TypeVar("T")


class DaemonState(StrEnum):
    """The daemon's states as ``status`` and the state replies name them
    (``gripperd.daemon.states`` has their transitions)."""

    STARTING = "starting"
    DISABLED = "disabled"
    ENABLED = "enabled"
    FAULT = "fault"
    SHUTDOWN = "shutdown"


class ReplyError(GripperdError):
    """A reply that is not the protocol's; ``field`` is the path of the bad field."""

    def __init__(self, field: str, problem: str) -> None:
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}")


def doc(text: str, default: Any = dataclasses.MISSING) -> Any:
    """A reply field with its one-line doc; with ``default`` it may be absent."""
    return dataclasses.field(default=default, metadata={"doc": text})


@dataclass(frozen=True, slots=True)
class Pose:
    """One pose of a finger [deg]: not a reply of its own, a view of ``FingerStatus``."""

    alpha_deg: float | None
    phi_deg: float | None
    x_deg: float | None
    y_deg: float | None


# -- the replies ----------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class ErrorReply:
    """``{"ok": false, ...}``: any command refused, nothing changed."""

    error: str = doc("why, a sentence for a person")
    state: DaemonState | None = doc("the state (a refused `reset` says it)", None)


@dataclass(frozen=True, slots=True)
class StateReply:
    """The reply of ``enable``, ``disable``, ``estop``, ``reset``."""

    state: DaemonState = doc("the state after the command")


@dataclass(frozen=True, slots=True)
class JogReply:
    """The reply of ``jog``: the finger's new target."""

    finger: int = doc("the finger jogged, 0..2")
    target_alpha_deg: float = doc("its new target's tilt")
    target_phi_deg: float | None = doc("its direction (null below 1 deg of tilt)")
    target_x_deg: float = doc("the target in the tilt plane, x = alpha cos(phi)")
    target_y_deg: float = doc("y = alpha sin(phi)")

    @property
    def target(self) -> Pose:
        return Pose(
            self.target_alpha_deg, self.target_phi_deg, self.target_x_deg, self.target_y_deg
        )


@dataclass(frozen=True, slots=True)
class RecordReply:
    """The reply of ``record``, at once: where the file goes."""

    path: str = doc("the file gripperd writes, in record.directory")
    seconds: float = doc("how long it records")


@dataclass(frozen=True, slots=True)
class PulseReply:
    """The reply of ``pulse``, once the loop has taken it."""

    finger: int = doc("the finger pulsed, 0..2")
    coil: int = doc("the bellow whose coil fires, 1..3")
    ticks: int = doc("how many ticks the coil fires, from the next tick")


@dataclass(frozen=True, slots=True)
class CalibrateReply:
    """The reply of ``calibrate``: the file is written."""

    file: str = doc("the calibration file written")
    message: str = doc("what was done, and when it takes effect")


@dataclass(frozen=True, slots=True)
class CalibrationStatus:
    """``status``'s ``calibration``: the calibration file and what is in force."""

    file: str = doc("the calibration file (calibration.file)")
    in_force: str | None = doc("the calibration loaded at start (when, which steps), or null")
    written_since_start: str | None = doc(
        "a calibration written since, which takes effect at the next start, or null"
    )
    fingers: tuple[Mapping[str, Any], ...] = doc(
        "per finger, the channel maps, LVDT calibration and coil gains in force"
    )


@dataclass(frozen=True, slots=True)
class FaultStatus:
    """``status``'s ``fault``: the latched fault."""

    code: str = doc("the fault code (docs/safety.md)")
    message: str = doc("what tripped it")
    cause_active: bool = doc("whether a reset would be refused now")
    causes: tuple[str, ...] = doc("the causes that hold now")


@dataclass(frozen=True, slots=True)
class FingerStatus:
    """One of ``status``'s ``fingers``: measured pose, reference, target, coil [deg]."""

    finger: int = doc("0..2")
    alpha_deg: float | None = doc("measured tilt (null: not known)")
    phi_deg: float | None = doc("measured direction of the tilt (null below 1 deg)")
    ref_alpha_deg: float | None = doc("the reference generator's current point")
    ref_phi_deg: float | None = doc("its direction")
    target_alpha_deg: float | None = doc("the target")
    target_phi_deg: float | None = doc("its direction")
    x_deg: float | None = doc("measured pose in the tilt plane, x = alpha cos(phi)")
    y_deg: float | None = doc("y = alpha sin(phi)")
    ref_x_deg: float | None = doc("x of the reference")
    ref_y_deg: float | None = doc("y of the reference")
    target_x_deg: float | None = doc("x of the target")
    target_y_deg: float | None = doc("y of the target")
    error_deg: float | None = doc("angle between the measured pose and the target")
    coil: int = doc("the coil written at the last tick (0: none, 1..3)")
    settled: bool = doc("the reference is at the target and error_deg within tolerance")

    @property
    def measured(self) -> Pose:
        return Pose(self.alpha_deg, self.phi_deg, self.x_deg, self.y_deg)

    @property
    def ref(self) -> Pose:
        return Pose(self.ref_alpha_deg, self.ref_phi_deg, self.ref_x_deg, self.ref_y_deg)

    @property
    def target(self) -> Pose:
        return Pose(
            self.target_alpha_deg, self.target_phi_deg, self.target_x_deg, self.target_y_deg
        )


@dataclass(frozen=True, slots=True)
class LoopStatus:
    """``status``'s ``loop``: counters, and figures of the last ticks [us] (null: none yet)."""

    rate_hz: float = doc("the loop's rate")
    ticks: int = doc("ticks run")
    overruns: int = doc("deadlines reached only after the next had passed")
    skipped: int = doc("deadlines missed")
    lateness_p50_us: float | None = doc("lateness of the last ticks, median")
    lateness_p99_us: float | None = doc("99th percentile")
    lateness_max_us: float | None = doc("since the start")
    compute_p50_us: float | None = doc("compute time of the last ticks, median")
    compute_p99_us: float | None = doc("99th percentile")
    compute_max_us: float | None = doc("since the start")
    age_s: float | None = doc("how old the snapshot is")


@dataclass(frozen=True, slots=True)
class RecordingStatus:
    """``status``'s ``recording``: the one under way, else the last one."""

    active: bool = doc("recording, or writing the file")
    path: str = doc("its file")
    seconds: float = doc("how long it records")
    elapsed_s: float | None = doc("while active: recorded so far", None)
    rows: int | None = doc("once written: rows in the file (0 on an error)", None)
    error: str | None = doc("once written: why the file could not be written", None)

    def problems(self) -> Iterator[tuple[str, str]]:
        if self.active and self.elapsed_s is None:
            yield "elapsed_s", "missing (an active recording has it)"
        if not self.active and self.rows is None:
            yield "rows", "missing (a written recording has it)"


@dataclass(frozen=True, slots=True)
class StatusReply:
    """The reply of ``status``."""

    state: DaemonState = doc("the daemon's state")
    backend: str = doc("the backend's name")
    uptime_s: float = doc("since the loop started")
    fault: FaultStatus | None = doc("the latched fault, null if none")
    fingers: tuple[FingerStatus, ...] = doc("one per finger, in order")
    loop: LoopStatus = doc("the loop's figures")
    recording: RecordingStatus | None = doc("the recording under way or the last one")
    diagnostics: Mapping[str, Any] | None = doc("the backend's diagnostics", None)
    hot_path: str | None = doc(
        "what runs the tick: compiled (mypyc) or interpreted, and why (docs/hot-path.md); "
        "null from a gripperd older than the field",
        None,
    )
    calibration: CalibrationStatus | None = doc(
        "the calibration file and what is in force; null from a gripperd older than the field",
        None,
    )

    def problems(self) -> Iterator[tuple[str, str]]:
        if len(self.fingers) != N_FINGERS:
            yield "fingers", f"must hold {N_FINGERS} fingers, got {len(self.fingers)}"
        for i, finger in enumerate(self.fingers):
            if finger.finger != i:
                yield f"fingers[{i}].finger", f"must be {i}, got {finger.finger}"


SUCCESS_REPLIES: Final = (
    StateReply,
    JogReply,
    RecordReply,
    StatusReply,
    PulseReply,
    CalibrateReply,
)


# -- the parser -----------------------------------------------------------------------------
def parse_reply(cls: type[T], value: object) -> T:
    """``value`` (a decoded reply) as ``cls``: an ``"ok": true`` reply, or with
    ``ErrorReply`` an ``"ok": false`` one; ``ReplyError`` if it is not."""
    if not isinstance(value, dict):
        raise ReplyError("reply", f"must be a JSON object, got {_shown(value)}")
    ok = value.get("ok")
    if not isinstance(ok, bool):
        raise ReplyError("ok", f"must be true or false, got {_shown(ok)}")
    if ok is (cls is ErrorReply):
        raise ReplyError("ok", f"must be {'false' if ok else 'true'} here, got {_shown(ok)}")
    return _object(cls, value, "")


def _object(cls: type[T], value: object, path: str) -> T:
    if not isinstance(value, dict):
        raise ReplyError(path or "reply", f"must be an object, got {_shown(value)}")
    hints = _hints(cls)
    args: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        where = f"{path}.{f.name}" if path else f.name
        if f.name not in value:
            if f.default is dataclasses.MISSING:
                raise ReplyError(where, "missing")
            continue
        args[f.name] = _value(hints[f.name], value[f.name], where)
    parsed = cls(**args)
    problems = getattr(parsed, "problems", None)
    for name, problem in problems() if problems is not None else ():
        raise ReplyError(f"{path}.{name}" if path else name, problem)
    return parsed


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    hints = _HINTS.get(cls)
    if hints is None:
        hints = _HINTS[cls] = typing.get_type_hints(cls)
    return hints


def _nullable(tp: Any) -> tuple[Any, bool]:
    """``X | None`` -> ``(X, True)``; any other type -> ``(tp, False)``."""
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        inner = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(inner) == 1:
            return inner[0], True
    return tp, False


def _value(tp: Any, value: object, where: str) -> Any:
    inner, nullable = _nullable(tp)
    if value is None and nullable:
        return None
    converted = _convert(inner, value, where)
    if converted is _BAD:
        raise ReplyError(
            where, f"must be {describe(inner)}{' or null' if nullable else ''}, got {_shown(value)}"
        )
    return converted


_BAD: Final = object()


def _convert(tp: Any, value: object, where: str) -> Any:
    if typing.get_origin(tp) is tuple:
        if not isinstance(value, list):
            return _BAD
        item = typing.get_args(tp)[0]
        return tuple(_value(item, v, f"{where}[{i}]") for i, v in enumerate(value))
    if tp is bool:
        return value if isinstance(value, bool) else _BAD
    if isinstance(value, bool):  # JSON true is no number
        return _BAD
    if tp is int:
        return value if isinstance(value, int) else _BAD
    if tp is float:
        ok = isinstance(value, (int, float)) and math.isfinite(value)
        return float(value) if ok else _BAD  # type: ignore[arg-type]
    if tp is str:
        return value if isinstance(value, str) else _BAD
    if isinstance(tp, type) and issubclass(tp, StrEnum):
        return tp(value) if isinstance(value, str) and value in tuple(tp) else _BAD
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return _object(tp, value, where) if isinstance(value, dict) else _BAD
    if typing.get_origin(tp) is Mapping:
        return value if isinstance(value, dict) else _BAD
    raise TypeError(f"{where}: no parser for {tp!r}")  # pragma: no cover - a bad declaration


def describe(tp: Any) -> str:
    """A field's type in words (error messages, docs/control-protocol.md)."""
    inner, nullable = _nullable(tp)
    if nullable:
        return f"{describe(inner)} or null"
    if typing.get_origin(inner) is tuple:
        return f"a list of {_plural(describe(typing.get_args(inner)[0]))}"
    if isinstance(inner, type) and issubclass(inner, StrEnum):
        return "one of " + ", ".join(f'"{v}"' for v in inner)
    if dataclasses.is_dataclass(inner) or typing.get_origin(inner) is Mapping:
        return "an object"
    return _WORDS.get(inner, repr(inner))


_WORDS: Final[dict[Any, str]] = {
    bool: "true or false",
    int: "an integer",
    float: "a number",
    str: "a string",
}


def _plural(text: str) -> str:
    return {"a string": "strings", "an object": "objects", "an integer": "integers"}.get(text, text)


def _shown(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
