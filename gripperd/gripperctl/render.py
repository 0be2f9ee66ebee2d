"""Text for people: a ``status`` reply as a table, and one-line summaries.

The renderers take the reply as the daemon sent it (angles in degrees, times in seconds)
and never fail on a missing or ``null`` field: it shows as ``-``.  phi shows only where
it is defined, from ``gripperd.display.PHI_MIN_ALPHA_DEG`` of tilt up (whatever the daemon
sent: an older one sends a phi for a straight finger too); x and y say where the finger
is near the centre.  The backend's diagnostics show as ``key=value``, states first, then
the counts that are not zero.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from typing import Any, Final

from gripperd.display import PHI_MIN_ALPHA_DEG, notable
from gripperd.gripperctl.tilt import is_number


def num(value: Any, fmt: str = ".2f") -> str:
    """``value`` formatted, or ``-`` when it is null or not a (finite) number; no ``-0.00``."""
    if not is_number(value):
        return "-"
    if fmt == "d":
        return str(int(value))
    text = format(value, fmt)
    return text[1:] if text.startswith("-") and not text.strip("-0.") else text


def phi_cell(finger: Mapping[str, Any], prefix: str = "") -> str:
    """The phi of pose ``prefix`` (``""``, ``"ref_"``, ``"target_"``), ``-`` if undefined."""
    alpha: Any = finger.get(f"{prefix}alpha_deg")
    if not (is_number(alpha) and alpha >= PHI_MIN_ALPHA_DEG):
        return "-"
    return num(finger.get(f"{prefix}phi_deg"), ".1f")


def pose_text(finger: Mapping[str, Any], prefix: str = "") -> str:
    """``alpha 20.00 phi 60.0 deg``; near the centre ``alpha 0.40 phi - deg (x 0.28 y 0.28)``."""
    text = f"alpha {num(finger.get(f'{prefix}alpha_deg'))} phi {phi_cell(finger, prefix)} deg"
    if phi_cell(finger, prefix) == "-":
        x, y = finger.get(f"{prefix}x_deg"), finger.get(f"{prefix}y_deg")
        if is_number(x) and is_number(y):
            text += f" (x {num(x)} y {num(y)})"
    return text


def _cell(key: str, fmt: str) -> Callable[[Mapping[str, Any]], str]:
    return lambda finger: num(finger.get(key), fmt)


def _phi(prefix: str) -> Callable[[Mapping[str, Any]], str]:
    return lambda finger: phi_cell(finger, prefix)


_COLUMNS = (
    ("finger", _cell("finger", "d"), 6),
    ("alpha", _cell("alpha_deg", ".2f"), 7),
    ("phi", _phi(""), 7),
    ("ref a", _cell("ref_alpha_deg", ".2f"), 7),
    ("ref phi", _phi("ref_"), 7),
    ("tgt a", _cell("target_alpha_deg", ".2f"), 7),
    ("tgt phi", _phi("target_"), 7),
    ("x", _cell("x_deg", ".2f"), 7),
    ("y", _cell("y_deg", ".2f"), 7),
    ("error", _cell("error_deg", ".2f"), 6),
    ("coil", _cell("coil", "d"), 4),
)


def fault_text(fault: Any) -> str:
    """``none``, or ``code: message`` and whether a reset would be refused now."""
    if not isinstance(fault, Mapping):
        return "none"
    text = f"{fault.get('code', '?')}: {fault.get('message', '')}".rstrip(": ")
    if fault.get("cause_active") is True:
        return f"{text} (cause still present: reset would be refused)"
    if fault.get("cause_active") is False:
        return f"{text} (cause gone: `gripperctl reset` clears it)"
    return text


def recording_text(recording: Any) -> str:
    """The ``recording`` field of a status reply in words."""
    if not isinstance(recording, Mapping):
        return "none"
    path = recording.get("path", "?")
    if recording.get("active"):
        return (
            f"recording {num(recording.get('elapsed_s'), '.1f')} / "
            f"{num(recording.get('seconds'), '.1f')} s to {path}"
        )
    if recording.get("error"):
        return f"last recording failed: {recording['error']} ({path})"
    return f"last: {path}, {num(recording.get('rows'), 'd')} rows"


def loop_text(loop: Any) -> str:
    """The ``loop`` figures in one line (rate in Hz, times in microseconds)."""
    if not isinstance(loop, Mapping):
        return "-"
    g = loop.get
    return (
        f"{num(g('rate_hz'), '.0f')} Hz, {num(g('ticks'), 'd')} ticks, "
        f"{num(g('overruns'), 'd')} overruns, {num(g('skipped'), 'd')} skipped; "
        f"lateness p50/p99/max {num(g('lateness_p50_us'), '.1f')}/"
        f"{num(g('lateness_p99_us'), '.1f')}/{num(g('lateness_max_us'), '.1f')} us; "
        f"compute p50/p99/max {num(g('compute_p50_us'), '.1f')}/"
        f"{num(g('compute_p99_us'), '.1f')}/{num(g('compute_max_us'), '.1f')} us"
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


def status_table(status: Mapping[str, Any]) -> str:
    """A ``status`` reply as a few lines of text: state, fault, fingers, loop, recording,
    the backend's diagnostics."""
    lines = [
        f"state      {status.get('state', '?')} (backend {status.get('backend', '?')}, "
        f"up {num(status.get('uptime_s'), '.1f')} s)",
        f"fault      {fault_text(status.get('fault'))}",
        "",
        "  ".join(title.rjust(width) for title, _, width in _COLUMNS) + "  settled",
    ]
    fingers = status.get("fingers")
    for finger in fingers if isinstance(fingers, list) else []:
        if not isinstance(finger, Mapping):
            continue
        cells = [cell(finger).rjust(width) for _, cell, width in _COLUMNS]
        settled = finger.get("settled")
        cells.append("yes" if settled is True else "no" if settled is False else "-")
        lines.append("  ".join(cells))
    lines += [
        "",
        f"loop       {loop_text(status.get('loop'))}",
        f"recording  {recording_text(status.get('recording'))}",
        *diagnostics_lines(status.get("diagnostics")),
        f"(angles in degrees; x = alpha cos phi, y = alpha sin phi; phi - below "
        f"{PHI_MIN_ALPHA_DEG:g} deg of tilt, where it has no meaning; coil 0: none)",
    ]
    return "\n".join(lines)
