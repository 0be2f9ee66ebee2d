"""The control protocol's commands: each one's arguments with their types, and its reply.

The daemon's ``CommandTable`` checks every request against this table before anything is
applied; gripperctl reads each command's reply as the class named here
(``gripperd.protocol.replies``); docs/control-protocol.md's command table is generated
from it.  numpy-free.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from gripperd.protocol.replies import (
    CalibrateReply,
    JogReply,
    PulseReply,
    RecordReply,
    StateReply,
    StatusReply,
)


@dataclass(frozen=True, slots=True)
class Argument:
    """One argument of a command: its name, JSON type (``int`` refuses ``true`` and
    ``1.5``; ``float`` takes ``1``), and whether a request may leave it out."""

    name: str
    type: type
    doc: str
    required: bool = True


@dataclass(frozen=True, slots=True)
class Command:
    """One command: its name, a one-line doc, its arguments and its reply's class."""

    name: str
    doc: str
    reply: type
    arguments: tuple[Argument, ...] = ()

    @property
    def required(self) -> dict[str, type]:
        return {a.name: a.type for a in self.arguments if a.required}

    @property
    def optional(self) -> dict[str, type]:
        return {a.name: a.type for a in self.arguments if not a.required}


def _optional(name: str, tp: type, doc: str) -> Argument:
    return Argument(name, tp, doc, required=False)


COMMANDS: Final = (
    Command(
        "status", "the state, the fault, each finger's pose, the loop, the recording", StatusReply
    ),
    Command("enable", "drive the coils: every finger holds the pose it is in", StateReply),
    Command("disable", "every coil off; positions still read", StateReply),
    Command("estop", "latch fault estop, every coil off at the next tick; any state", StateReply),
    Command("reset", "clear the latched fault once its cause is gone (ends disabled)", StateReply),
    Command(
        "jog",
        "a new target for one finger: alpha_deg and phi_deg, or dx_deg and dy_deg",
        JogReply,
        (
            Argument("finger", int, "0..2"),
            _optional("alpha_deg", float, "absolute target tilt, >= 0"),
            _optional("phi_deg", float, "its direction"),
            _optional("dx_deg", float, "relative, from the current target, along x"),
            _optional("dy_deg", float, "along y"),
        ),
    ),
    Command(
        "record",
        "record every tick for seconds into a CSV file in record.directory",
        RecordReply,
        (
            Argument("seconds", float, "> 0, at most record.max_seconds"),
            _optional("name", str, "a plain file name ending in .csv"),
        ),
    ),
    Command(
        "pulse",
        "fire one coil of one finger for a bounded time, while disabled (the wiring check)",
        PulseReply,
        (
            Argument("finger", int, "0..2"),
            Argument("coil", int, "the bellow, 1..3 (its coil channel: fingers[f].coil_channels)"),
            Argument("level", float, "force level, > 0, at most calibration.max_pulse_level"),
            Argument("seconds", float, "> 0, at most calibration.max_pulse_s"),
        ),
    ),
    Command(
        "calibrate",
        "merge a commissioning step into the calibration file (in force at the next start)",
        CalibrateReply,
        (
            Argument("step", str, "zero, wiring or identify"),
            Argument("fingers", list, "per finger, an object of calibrated keys, or null"),
            Argument("summary", str, "one line: what was measured"),
        ),
    ),
)
"""Every command of the control socket, in the order of docs/control-protocol.md."""

BY_NAME: Final = {c.name: c for c in COMMANDS}
