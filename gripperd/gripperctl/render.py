"""Text for people: a ``status`` reply as a table, and one-line summaries.

The renderers take the typed replies of ``gripperd.protocol.replies`` (angles in
degrees, times in seconds), checked when they arrived; a ``null`` shows as ``-``.  phi
shows only where it is defined, from ``gripperd.display.PHI_MIN_ALPHA_DEG`` of tilt up
(whatever the daemon sent); x and y say where the finger is near the centre.  The
backend's diagnostics show as ``key=value``, states first, then the counts not zero.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from typing import Any, Final

from gripperd.display import PHI_MIN_ALPHA_DEG, notable
from gripperd.gripperctl.tilt import is_number
from gripperd.protocol.replies import (
    CalibrationStatus,
    FaultStatus,
    FingerStatus,
    LoopStatus,
    Pose,
    RecordingStatus,
    StatusReply,
)


def num(value: object, fmt: str = ".2f") -> str:
    """``value`` formatted, or ``-`` when it is null or not a (finite) number; no ``-0.00``."""
    if not is_number(value):
        return "-"
    if fmt == "d":
        return str(int(value))
    text = format(value, fmt)
    return text[1:] if text.startswith("-") and not text.strip("-0.") else text


def phi_cell(pose: Pose) -> str:
    """The phi of a pose, ``-`` where it is not defined."""
    alpha = pose.alpha_deg
    if not (is_number(alpha) and alpha >= PHI_MIN_ALPHA_DEG):
        return "-"
    return num(pose.phi_deg, ".1f")


def pose_text(pose: Pose) -> str:
    """``alpha 20.00 phi 60.0 deg``; near the centre ``alpha 0.40 phi - deg (x 0.28 y 0.28)``."""
    text = f"alpha {num(pose.alpha_deg)} phi {phi_cell(pose)} deg"
    if phi_cell(pose) == "-":
        x, y = pose.x_deg, pose.y_deg
        if is_number(x) and is_number(y):
            text += f" (x {num(x)} y {num(y)})"
    return text


Cell = Callable[[FingerStatus], str]

_COLUMNS: tuple[tuple[str, Cell, int], ...] = (
    ("finger", lambda f: num(f.finger, "d"), 6),
    ("alpha", lambda f: num(f.alpha_deg), 7),
    ("phi", lambda f: phi_cell(f.measured), 7),
    ("ref a", lambda f: num(f.ref_alpha_deg), 7),
    ("ref phi", lambda f: phi_cell(f.ref), 7),
    ("tgt a", lambda f: num(f.target_alpha_deg), 7),
    ("tgt phi", lambda f: phi_cell(f.target), 7),
    ("x", lambda f: num(f.x_deg), 7),
    ("y", lambda f: num(f.y_deg), 7),
    ("error", lambda f: num(f.error_deg), 6),
    ("coil", lambda f: num(f.coil, "d"), 4),
)


def fault_text(fault: FaultStatus | None) -> str:
    """``none``, or ``code: message`` and whether a reset would be refused now."""
    if fault is None:
        return "none"
    text = f"{fault.code}: {fault.message}".rstrip(": ")
    if fault.cause_active:
        return f"{text} (cause still present: reset would be refused)"
    return f"{text} (cause gone: `gripperctl reset` clears it)"


def recording_text(recording: RecordingStatus | None) -> str:
    """The ``recording`` field of a status reply in words."""
    if recording is None:
        return "none"
    path = recording.path
    if recording.active:
        return (
            f"recording {num(recording.elapsed_s, '.1f')} / "
            f"{num(recording.seconds, '.1f')} s to {path}"
        )
    if recording.error:
        return f"last recording failed: {recording.error} ({path})"
    return f"last: {path}, {num(recording.rows, 'd')} rows"


def loop_text(loop: LoopStatus) -> str:
    """The ``loop`` figures in one line (rate in Hz, times in microseconds)."""
    return (
        f"{num(loop.rate_hz, '.0f')} Hz, {num(loop.ticks, 'd')} ticks, "
        f"{num(loop.overruns, 'd')} overruns, {num(loop.skipped, 'd')} skipped; "
        f"lateness p50/p99/max {num(loop.lateness_p50_us, '.1f')}/"
        f"{num(loop.lateness_p99_us, '.1f')}/{num(loop.lateness_max_us, '.1f')} us; "
        f"compute p50/p99/max {num(loop.compute_p50_us, '.1f')}/"
        f"{num(loop.compute_p99_us, '.1f')}/{num(loop.compute_max_us, '.1f')} us"
    )


#: The width the diagnostics are wrapped to, and the indent of their continuation lines.
_WIDTH: Final = 100
_INDENT: Final = " " * 13


def _token(key: str, value: Any) -> str:
    if isinstance(value, bool):
        return f"{key}={'yes' if value else 'no'}"
    if isinstance(value, float):
        return f"{key}={value:.6g}"
    if isinstance(value, str) and (not value or any(c.isspace() or c in '"=' for c in value)):
        return f"{key}={json.dumps(value)}"
    return f"{key}={value}"


def _packed(tokens: list[str], first: str) -> list[str]:
    """``tokens`` in lines of at most ``_WIDTH`` characters, after ``first`` or the indent."""
    lines: list[str] = []
    line = first
    for token in tokens:
        if line.strip() and len(line) + 1 + len(token) > _WIDTH:
            lines.append(line)
            line = _INDENT
        line += token if line.endswith(" ") else " " + token
    lines.append(line)
    return lines


def diagnostics_lines(diagnostics: Any) -> list[str]:
    """The backend's diagnostics: texts and flags (states) first, then the counts that are
    not zero; ``none`` when the daemon sent none."""
    shown = notable(diagnostics) if isinstance(diagnostics, Mapping) else {}
    if not shown:
        return ["diagnostics  none"]
    states = [_token(k, v) for k, v in shown.items() if isinstance(v, (str, bool))]
    counts = [_token(k, v) for k, v in shown.items() if not isinstance(v, (str, bool))]
    lines = _packed(states, "diagnostics  ") if states else []
    if counts:
        lines += _packed(counts, _INDENT if lines else "diagnostics  ")
    return lines


def calibration_text(cal: CalibrationStatus | None) -> str:
    """Which calibration is in force, and one written since (in force at the next start)."""
    if cal is None:
        return "not said (a gripperd older than this gripperctl)"
    text = f"{cal.file}: {cal.in_force or 'none in force'}"
    if cal.written_since_start:
        text += f"; written since: {cal.written_since_start} (in force at the next start)"
    return text


def status_table(status: StatusReply) -> str:
    """A ``status`` reply as a few lines of text: state, fault, fingers, loop, recording,
    the backend's diagnostics."""
    lines = [
        f"state      {status.state} (backend {status.backend}, up {num(status.uptime_s, '.1f')} s)",
        f"fault      {fault_text(status.fault)}",
        f"hot path   {status.hot_path or 'not said (a gripperd older than this gripperctl)'}",
        "",
        "  ".join(title.rjust(width) for title, _, width in _COLUMNS) + "  settled",
    ]
    for finger in status.fingers:
        cells = [cell(finger).rjust(width) for _, cell, width in _COLUMNS]
        cells.append("yes" if finger.settled else "no")
        lines.append("  ".join(cells))
    lines += [
        "",
        f"loop       {loop_text(status.loop)}",
        f"recording  {recording_text(status.recording)}",
        f"calibration {calibration_text(status.calibration)}",
        *diagnostics_lines(status.diagnostics),
        f"(angles in degrees; x = alpha cos phi, y = alpha sin phi; phi - below "
        f"{PHI_MIN_ALPHA_DEG:g} deg of tilt, where it has no meaning; coil 0: none)",
    ]
    return "\n".join(lines)
