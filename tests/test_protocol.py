"""The typed control protocol: replies parsed and refused field by field, the command table.

The replies the daemon builds (``StatusBuilder``, the loop's commands) parse as the types
gripperctl reads; a reply with a bad, missing or mistyped field is refused with an error
that names it; fields the types do not know (a newer daemon's) are ignored.
"""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path
from typing import Any

import pytest

from gripperd.daemon.commands import protocol_table
from gripperd.daemon.shared import SharedRegion
from gripperd.daemon.status import StatusBuilder
from gripperd.protocol.commands import BY_NAME, COMMANDS
from gripperd.protocol.docs import BEGIN, END, render_doc
from gripperd.protocol.replies import (
    DaemonState,
    ErrorReply,
    JogReply,
    RecordReply,
    ReplyError,
    StateReply,
    StatusReply,
    describe,
    parse_reply,
)
from gripperd.reference import render_protocol

ROOT = Path(__file__).resolve().parents[1]


def _finger(i: int) -> dict[str, Any]:
    return {
        "finger": i,
        "alpha_deg": 10.02,
        "phi_deg": 0.1,
        "ref_alpha_deg": 10.0,
        "ref_phi_deg": 0.0,
        "target_alpha_deg": 10.0,
        "target_phi_deg": 0.0,
        "x_deg": 10.02,
        "y_deg": 0.02,
        "ref_x_deg": 10.0,
        "ref_y_deg": 0.0,
        "target_x_deg": 10.0,
        "target_y_deg": 0.0,
        "error_deg": 0.03,
        "coil": 2,
        "settled": True,
    }


STATUS: dict[str, Any] = {
    "ok": True,
    "state": "enabled",
    "backend": "sim",
    "hot_path": "compiled (mypyc, 24 modules)",
    "uptime_s": 12.3,
    "fault": {
        "code": "measurement_range",
        "message": "finger 1: ...",
        "cause_active": True,
        "causes": ["measurement"],
    },
    "fingers": [_finger(i) for i in range(3)],
    "loop": {
        "rate_hz": 2000.0,
        "ticks": 24600,
        "overruns": 0,
        "skipped": 0,
        "lateness_p50_us": 0.6,
        "lateness_p99_us": 2.1,
        "lateness_max_us": 40.2,
        "compute_p50_us": 48.0,
        "compute_p99_us": 70.1,
        "compute_max_us": None,
        "age_s": 0.001,
    },
    "recording": {"active": True, "path": "/r/a.csv", "seconds": 2.0, "elapsed_s": 0.8},
}


def test_a_status_reply_parses_into_its_types() -> None:
    s = parse_reply(StatusReply, copy.deepcopy(STATUS))
    assert s.state is DaemonState.ENABLED
    assert s.fault is not None
    assert s.fault.causes == ("measurement",)
    assert s.fingers[1].finger == 1
    assert s.fingers[2].target.x_deg == 10.0
    assert s.fingers[0].measured.alpha_deg == 10.02
    assert s.fingers[0].ref.phi_deg == 0.0
    assert s.loop.ticks == 24600
    assert s.loop.compute_max_us is None
    assert s.recording is not None
    assert s.recording.elapsed_s == 0.8
    assert s.recording.rows is None
    assert s.diagnostics is None


def test_unknown_fields_are_ignored_and_diagnostics_is_a_mapping() -> None:
    value = copy.deepcopy(STATUS)
    value["diagnostics"] = {"can": {"bus_state": "active", "rx_frames": 12}}
    value["newer_field"] = [1, 2]
    value["fingers"][0]["newer_finger_field"] = "x"
    s = parse_reply(StatusReply, value)
    assert s.diagnostics == {"can": {"bus_state": "active", "rx_frames": 12}}
    value["diagnostics"] = [1]
    with pytest.raises(ReplyError, match=r"^diagnostics: must be an object or null, got \[1\]$"):
        parse_reply(StatusReply, value)


def _mutated(path: tuple[str | int, ...], value: object) -> dict[str, Any]:
    reply = copy.deepcopy(STATUS)
    target: Any = reply
    for key in path[:-1]:
        target = target[key]
    if value is _DELETE:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return reply


_DELETE = object()


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        (
            ("fingers", 1, "alpha_deg"),
            "x",
            "fingers[1].alpha_deg: must be a number or null, got 'x'",
        ),
        (("fingers", 1, "alpha_deg"), True, "fingers[1].alpha_deg: must be a number or null"),
        (("fingers", 2, "coil"), 2.0, "fingers[2].coil: must be an integer, got 2.0"),
        (("fingers", 0, "settled"), None, "fingers[0].settled: must be true or false, got None"),
        (("fingers", 0, "finger"), 2, "fingers[0].finger: must be 0, got 2"),
        (("fingers", 0, "error_deg"), _DELETE, "fingers[0].error_deg: missing"),
        (("fingers",), [], "fingers: must hold 3 fingers, got 0"),
        (("fingers",), {}, "fingers: must be a list of objects, got {}"),
        (("state",), "asleep", 'state: must be one of "starting", "disabled", "enabled"'),
        (("state",), _DELETE, "state: missing"),
        (("fault",), "estop", "fault: must be an object or null, got 'estop'"),
        (("fault", "causes"), "estop", "fault.causes: must be a list of strings, got 'estop'"),
        (("fault", "causes"), ["estop", 3], "fault.causes[1]: must be a string, got 3"),
        (("loop", "ticks"), None, "loop.ticks: must be an integer, got None"),
        (("recording", "elapsed_s"), _DELETE, "recording.elapsed_s: missing (an active"),
        (("recording", "active"), False, "recording.rows: missing (a written recording"),
        (("uptime_s",), "1", "uptime_s: must be a number, got '1'"),
    ],
)
def test_a_bad_field_is_refused_by_name(
    path: tuple[str | int, ...], value: object, message: str
) -> None:
    with pytest.raises(ReplyError) as caught:
        parse_reply(StatusReply, _mutated(path, value))
    assert str(caught.value).startswith(message)
    assert caught.value.field == message.split(":", maxsplit=1)[0]


def test_ok_must_say_which_reply_it_is() -> None:
    with pytest.raises(ReplyError, match=r"^ok: must be true here, got False"):
        parse_reply(StateReply, {"ok": False, "error": "no"})
    with pytest.raises(ReplyError, match=r"^ok: must be false here"):
        parse_reply(ErrorReply, {"ok": True, "state": "enabled"})
    with pytest.raises(ReplyError, match=r"^ok: must be true or false, got 'yes'"):
        parse_reply(StateReply, {"ok": "yes"})
    with pytest.raises(ReplyError, match=r"^reply: must be a JSON object, got"):
        parse_reply(StateReply, [1])
    refused = parse_reply(ErrorReply, {"ok": False, "error": "cannot reset", "state": "fault"})
    assert refused == ErrorReply("cannot reset", DaemonState.FAULT)
    assert parse_reply(ErrorReply, {"ok": False, "error": "no"}).state is None


def test_small_replies() -> None:
    jog = parse_reply(
        JogReply,
        {
            "ok": True,
            "finger": 1,
            "target_alpha_deg": 0.5,
            "target_phi_deg": None,
            "target_x_deg": 0.35,
            "target_y_deg": 0.35,
        },
    )
    assert jog.target.phi_deg is None
    assert jog.target.x_deg == 0.35
    record = parse_reply(RecordReply, {"ok": True, "path": "/r/x.csv", "seconds": 2})
    assert record.seconds == 2.0
    assert isinstance(record.seconds, float)
    assert parse_reply(StateReply, {"ok": True, "state": "fault"}).state is DaemonState.FAULT


def test_the_daemons_status_parses_from_the_first_publication() -> None:
    """Before the first tick (state starting, nothing measured) and with a recording."""
    shared = SharedRegion(64, 0)
    builder = StatusBuilder(
        shared,
        backend="sim",
        hot_path="interpreted (test)",
        rate_hz=500.0,
        settled_tolerance_deg=0.5,
    )
    values, text = shared.snapshot(locked=False)
    for recording in (
        None,
        {"active": True, "path": "/r/a.csv", "seconds": 1.0, "elapsed_s": 0.2},
        {"active": False, "path": "/r/a.csv", "seconds": 1.0, "rows": 0, "error": "disk"},
    ):
        wire = json.loads(json.dumps(builder.build(recording, values, text)))
        status = parse_reply(StatusReply, wire)
        assert status.state is DaemonState.STARTING
        assert status.loop.lateness_p99_us is None


def test_the_daemon_checks_requests_with_the_protocols_table() -> None:
    table = protocol_table()
    assert table.names == tuple(sorted(c.name for c in COMMANDS))
    assert table.check({"cmd": "jog", "finger": 1, "dx_deg": 1, "dy_deg": 0.5}) is None
    assert table.check({"cmd": "record", "seconds": 2.0, "name": "a.csv"}) is None
    bad = table.check({"cmd": "jog", "finger": True})
    assert bad == {"ok": False, "error": "jog: finger must be int, got True"}
    assert table.check({"cmd": "record"}) == {
        "ok": False,
        "error": "record: missing argument(s) seconds",
    }
    assert BY_NAME["jog"].required == {"finger": int}
    assert set(BY_NAME["jog"].optional) == {"alpha_deg", "phi_deg", "dx_deg", "dy_deg"}


def test_types_in_words() -> None:
    assert describe(float | None) == "a number or null"
    assert describe(tuple[str, ...]) == "a list of strings"
    assert describe(DaemonState).startswith('one of "starting", ')


# ----------------------------------------------------------------------------- the document


def test_the_protocol_reference_is_up_to_date() -> None:
    """docs/control-protocol.md's command table and reply fields are generated."""
    committed = (ROOT / "docs" / "control-protocol.md").read_text(encoding="utf-8")
    assert committed == render_protocol(committed), "run: python -m gripperd.reference protocol"


def test_the_generated_tables_hold_every_command_argument_and_field() -> None:
    text = render_protocol((ROOT / "docs" / "control-protocol.md").read_text(encoding="utf-8"))
    for command in COMMANDS:
        assert f"| `{command.name}` | {command.doc} |" in text
        for argument in command.arguments:
            assert f"`{argument.name}` " in text
        # ... and the prose around the tables says what each command does.
        assert re.search(rf"^### .*`{command.name}`", text, re.M), command.name
    for field in ("`fingers[].ref_y_deg` | a number or null", "`recording.rows`", "`error` |"):
        assert field in text


def test_a_stale_region_is_rendered_again_and_a_missing_one_refused() -> None:
    stale = "\n".join(
        f"INTRO\n{BEGIN.format(name=name)}\nold table\n{END}\nOUTRO"
        for name in ("commands", "replies")
    )
    fresh = render_doc(stale)
    assert "old table" not in fresh
    assert "| `jog` |" in fresh
    assert "`fingers[].settled` | true or false |" in fresh
    assert render_doc(fresh) == fresh
    assert fresh.count("INTRO") == fresh.count("OUTRO") == 2
    with pytest.raises(ValueError, match="expected 2 generated regions, found 1"):
        render_doc(stale.split("OUTRO")[0])
    with pytest.raises(ValueError, match="unknown generated region 'other'"):
        render_doc(stale.replace("generated replies", "generated other"))
