"""Text for people: a ``status`` reply as a table, and one-line summaries.

The renderers take the reply as the daemon sent it (angles in degrees, times in seconds)
and never fail on a missing or ``null`` field: it shows as ``-``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

_COLUMNS = (
    ("finger", "finger", "d", 6),
    ("alpha", "alpha_deg", ".2f", 7),
    ("phi", "phi_deg", ".1f", 7),
    ("ref a", "ref_alpha_deg", ".2f", 7),
    ("ref phi", "ref_phi_deg", ".1f", 7),
    ("tgt a", "target_alpha_deg", ".2f", 7),
    ("tgt phi", "target_phi_deg", ".1f", 7),
    ("x", "x_deg", ".2f", 7),
    ("y", "y_deg", ".2f", 7),
    ("error", "error_deg", ".2f", 6),
    ("coil", "coil", "d", 4),
)


def num(value: Any, fmt: str = ".2f") -> str:
    """``value`` formatted, or ``-`` when it is null or not a number."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return "-"
    if fmt == "d":
        return str(int(value))
    return format(value, fmt)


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


def status_table(status: Mapping[str, Any]) -> str:
    """A ``status`` reply as a few lines of text: state, fault, fingers, loop, recording."""
    lines = [
        f"state      {status.get('state', '?')} (backend {status.get('backend', '?')}, "
        f"up {num(status.get('uptime_s'), '.1f')} s)",
        f"fault      {fault_text(status.get('fault'))}",
        "",
        "  ".join(title.rjust(width) for title, _, _, width in _COLUMNS) + "  settled",
    ]
    fingers = status.get("fingers")
    for finger in fingers if isinstance(fingers, list) else []:
        if not isinstance(finger, Mapping):
            continue
        cells = [num(finger.get(key), fmt).rjust(width) for _, key, fmt, width in _COLUMNS]
        settled = finger.get("settled")
        cells.append("yes" if settled is True else "no" if settled is False else "-")
        lines.append("  ".join(cells))
    lines += [
        "",
        f"loop       {loop_text(status.get('loop'))}",
        f"recording  {recording_text(status.get('recording'))}",
        "(angles in degrees; x = alpha cos phi, y = alpha sin phi; coil 0: none)",
    ]
    return "\n".join(lines)


def finger_line(status: Mapping[str, Any], finger: int) -> str:
    """One finger's pose, reference and target: ``alpha 10.02 phi 0.1 | ref ... | ...``."""
    fingers = status.get("fingers")
    f: Mapping[str, Any] = {}
    if isinstance(fingers, list) and 0 <= finger < len(fingers):
        item = fingers[finger]
        f = item if isinstance(item, Mapping) else {}
    return (
        f"alpha {num(f.get('alpha_deg'))} phi {num(f.get('phi_deg'), '.1f')} | "
        f"ref {num(f.get('ref_alpha_deg'))}/{num(f.get('ref_phi_deg'), '.1f')} | "
        f"target {num(f.get('target_alpha_deg'))}/{num(f.get('target_phi_deg'), '.1f')} | "
        f"coil {num(f.get('coil'), 'd')}{' settled' if f.get('settled') is True else ''}"
    )
