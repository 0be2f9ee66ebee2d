"""The control protocol's requests: parsing a line, and the table that checks arguments.

A request is one JSON object with a ``"cmd"`` string; its reply one JSON object with
``"ok"`` (docs/control-protocol.md).  ``CommandTable`` maps command names to their
arguments and types (``protocol_table``: those of ``gripperd.protocol.commands``) and
refuses unknown commands, missing, unexpected or mistyped arguments before anything is
applied.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from typing import Any

from gripperd.errors import GripperdError
from gripperd.protocol.commands import COMMANDS
from gripperd.protocol.replies import DaemonState, Reply, Request

__all__ = [
    "CommandError",
    "CommandTable",
    "Reply",
    "Request",
    "encode_reply",
    "error_reply",
    "parse_request",
    "protocol_table",
    "state_reply",
]


class CommandError(GripperdError):
    """A command's own refusal: its message becomes the error reply's ``error``."""


def error_reply(message: str, state: DaemonState | None = None) -> Reply:
    """``{"ok": false, "error": message}``, with ``"state"`` if given."""
    if state is None:
        return {"ok": False, "error": message}
    return {"ok": False, "error": message, "state": str(state)}


def state_reply(state: DaemonState) -> Reply:
    """``{"ok": true, "state": state}``: the reply of a command that changes the state."""
    return {"ok": True, "state": str(state)}


def encode_reply(reply: Reply) -> bytes:
    try:
        text = json.dumps(reply, allow_nan=False, separators=(",", ":"))
    except (TypeError, ValueError) as exc:
        text = json.dumps(error_reply(f"internal error: reply is not JSON ({exc})"))
    return text.encode() + b"\n"


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not valid JSON")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):  # 1e400: valid JSON, but no number a command can use
        raise ValueError(f"number {text[:20]} is out of range")
    return value


def parse_request(line: bytes) -> Request | str:
    """One request line to its object, or the error message for the reply."""
    try:
        value = json.loads(
            line.decode("utf-8"), parse_constant=_reject_constant, parse_float=_finite_float
        )
    except UnicodeDecodeError:
        return "malformed request: not UTF-8"
    except (ValueError, RecursionError) as exc:
        return f"malformed request: {exc}"
    if not isinstance(value, dict):
        return f"request must be a JSON object, got {type(value).__name__}"
    cmd = value.get("cmd")
    if not isinstance(cmd, str):
        return 'request needs "cmd": a string'
    return value


ArgType = type | tuple[type, ...]


class _Command:
    __slots__ = ("fn", "optional", "required")

    def __init__(
        self,
        fn: Callable[..., Reply] | None,
        required: dict[str, ArgType],
        optional: dict[str, ArgType],
    ) -> None:
        self.fn = fn
        self.required = required
        self.optional = optional


def _type_ok(value: Any, tp: ArgType) -> bool:
    types = tp if isinstance(tp, tuple) else (tp,)
    if isinstance(value, bool):
        return bool in types
    if float in types and isinstance(value, int):
        return abs(value) < 1e300  # JSON 1 is a fine 1.0; 10**400 is no number of ours
    return isinstance(value, types)


def _type_text(tp: ArgType) -> str:
    types = tp if isinstance(tp, tuple) else (tp,)
    return " or ".join(t.__name__ for t in types)


class CommandTable:
    """Command name -> callable, with each command's arguments checked before the call.

    ``add("jog", fn, required={"finger": int}, optional={"speed": float})``: a request
    ``{"cmd": "jog", "finger": 1}`` calls ``fn(finger=1)``.  ``int`` arguments refuse
    booleans; ``float`` ones accept whole numbers.  ``fn`` returns the reply (``"ok": true``
    is added unless it says otherwise) or raises ``CommandError`` for an error reply.
    Without ``fn`` the table only checks the command's arguments (``check``), for a caller
    that applies it elsewhere (the daemon hands it to the loop).
    """

    def __init__(self) -> None:
        self._commands: dict[str, _Command] = {}

    def add(
        self,
        name: str,
        fn: Callable[..., Reply] | None = None,
        *,
        required: Mapping[str, ArgType] | None = None,
        optional: Mapping[str, ArgType] | None = None,
    ) -> None:
        if name in self._commands:
            raise ValueError(f"command {name!r} is already registered")
        req = dict(required or {})
        opt = dict(optional or {})
        if "cmd" in req or "cmd" in opt or set(req) & set(opt):
            raise ValueError(f"command {name!r}: bad argument names")
        self._commands[name] = _Command(fn, req, opt)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(sorted(self._commands))

    def check(self, request: Request) -> Reply | None:
        """The error reply for a request this table would refuse, else None (no call)."""
        cmd = request.get("cmd")
        command = self._commands.get(cmd) if isinstance(cmd, str) else None
        if command is None:
            known = ", ".join(self.names)
            return error_reply(f"unknown command {cmd!r} (known: {known})")
        args = {k: v for k, v in request.items() if k != "cmd"}
        unexpected = sorted(set(args) - set(command.required) - set(command.optional))
        if unexpected:
            return error_reply(f"{cmd}: unexpected argument(s) {', '.join(unexpected)}")
        missing = sorted(set(command.required) - set(args))
        if missing:
            return error_reply(f"{cmd}: missing argument(s) {', '.join(missing)}")
        for key, value in args.items():
            tp = command.required.get(key) or command.optional[key]
            if not _type_ok(value, tp):
                return error_reply(f"{cmd}: {key} must be {_type_text(tp)}, got {value!r}")
        return None

    def __call__(self, request: Request) -> Reply:
        """Check then run the request's command; every failure is an error reply."""
        error = self.check(request)
        if error is not None:
            return error
        command = self._commands[request["cmd"]]
        if command.fn is None:
            return error_reply(f"{request['cmd']}: checked here, applied elsewhere")
        args = {k: v for k, v in request.items() if k != "cmd"}
        try:
            reply = command.fn(**args)
        except CommandError as exc:
            return error_reply(str(exc))
        if "ok" not in reply:
            reply = {"ok": True, **reply}
        return reply


def protocol_table() -> CommandTable:
    """The table of the protocol's commands, checks only: the daemon applies them."""
    table = CommandTable()
    for command in COMMANDS:
        table.add(command.name, required=command.required, optional=command.optional)
    return table
