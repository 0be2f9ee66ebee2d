"""Generate the reference of every configuration key from the schema's declarations.

``python -m gripperd.config.docs > config/README.md`` regenerates the file; a test fails
when the committed file is out of date, so the documentation always matches the code.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, get_args, get_origin

_HEADER = """# gripperd configuration reference

One YAML file configures gripperd (`gripperd run --config FILE`, `gripperd simulate`,
`gripperd check-config FILE`).  Every key is optional: a missing key takes the default
below.  Unknown keys are errors, so a typo is never silently ignored.  Errors name the
file, the line and the key path, e.g.

    config/sim.yaml:14: control.rate_hz: must be > 0, got -5

SI units inside (metres, radians, seconds, newtons); angles of poses are in degrees.
This file is generated from the code by `python -m gripperd.config.docs`: do not edit it.
"""


def _type_text(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is typing.Literal:
        return " \\| ".join(f"`{a!r}`".replace("'", '"') for a in get_args(tp))
    if origin in (typing.Union, __import__("types").UnionType):
        parts = [_type_text(a) for a in get_args(tp) if a is not type(None)]
        return " or ".join(parts) + " or null"
    if origin in (tuple, list):
        return f"list of {_type_text(get_args(tp)[0])}"
    return {float: "number", int: "integer", bool: "boolean", str: "text"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _bounds_text(meta: Any) -> str:
    signs = (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<="))
    parts = [f"{s} {meta[k]:g}" for k, s in signs if meta.get(k) is not None]
    if meta.get("length") is not None:
        parts.append(f"{meta['length']} entries")
    return ", ".join(parts)


def _default_text(f: dataclasses.Field[Any]) -> str:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        return "(required)"
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if value is None:
        return "`null`"
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, tuple):
        return "`" + str([list(v) if isinstance(v, tuple) else v for v in value]) + "`"
    return f"`{value:g}`" if isinstance(value, float) else f"`{value}`"


def _section_rows(
    cls: Any, path: str, out: list[str], sections: list[tuple[str, Any, str]]
) -> None:
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{path}.{f.name}" if path else f.name
        tp = hints[f.name]
        if f.metadata.get("section"):
            sections.append((key, tp, f.metadata.get("doc", "")))
            continue
        meta = f.metadata
        unit = meta.get("unit", "")
        bounds = _bounds_text(meta)
        doc = str(meta.get("doc", "")).replace("|", "\\|")
        default = _default_text(f)
        if f.name.endswith("mode") and tp is int and isinstance(f.default, int):
            default = f"`0{f.default:o}`"  # permission bits: octal, as written in YAML
        out.append(f"| `{key}` | {_type_text(tp)} | {default} | {unit} | {bounds} | {doc} |")
        if get_origin(tp) in (tuple, list):
            item = get_args(tp)[0]
            if dataclasses.is_dataclass(item):  # a list of mappings: document their keys
                sections.append((f"{key}[]", item, f"each entry of `{key}`"))


_SCENARIO_HEADER = """# gripperd scenario format

`gripperd simulate --config FILE --scenario SCENARIO --out DIR` runs a scenario on the
simulated gripper.  A scenario is YAML, validated like the configuration (unknown keys
are errors; errors name the file, line and key).  Shipped scenarios: `config/scenarios/`.

    duration_s: 0.6
    mode: closed_loop
    initial_pose_deg: [[10, 0], [10, 0], [10, 0]]
    events:
      - {t_s: 0.1, finger: all, alpha_deg: 20, phi_deg: 60}

Each event is a step target (`alpha_deg`, `phi_deg`), the start of a circle
(`circle_alpha_deg`, `circle_period_s`, starting at `phi_deg`, until the finger's next
event) or, in `open_loop` mode, a coil to fire (`coil`, 0 = none).  Fingers are 0, 1, 2.
This file is generated from the code by `python -m gripperd.config.docs scenario`.
"""


def render(root: Any, header: str = _HEADER) -> str:
    lines = [header]
    pending: list[tuple[str, Any, str]] = []
    top: list[str] = []
    _section_rows(root, "", top, pending)
    while pending:
        key, cls, doc = pending.pop(0)
        rows: list[str] = []
        nested: list[tuple[str, Any, str]] = []
        _section_rows(cls, key, rows, nested)
        if not rows and not nested:
            continue
        pending[0:0] = nested
        lines.append(f"## `{key}`: {doc}\n")
        cls_doc = (cls.__doc__ or "").strip().splitlines()
        if cls_doc:
            lines.append(cls_doc[0] + "\n")
        if rows:
            lines.append("| key | type | default | unit | bounds | meaning |")
            lines.append("|---|---|---|---|---|---|")
            lines.extend(rows)
            lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def render_scenario() -> str:
    """The scenario format: the root keys, then the keys of one event."""
    from gripperd.sim.scenario import Scenario, ScenarioEvent  # noqa: PLC0415

    top: list[str] = []
    _section_rows(Scenario, "", top, [])
    events: list[str] = []
    _section_rows(ScenarioEvent, "events[]", events, [])
    table = ["| key | type | default | unit | bounds | meaning |", "|---|---|---|---|---|---|"]
    return (
        "\n".join(
            [_SCENARIO_HEADER, "## Root", "", *table, *top, "", "## Events", "", *table, *events]
        )
        + "\n"
    )


def main(argv: list[str] | None = None) -> None:
    import sys  # noqa: PLC0415

    args = sys.argv[1:] if argv is None else argv
    if args == ["scenario"]:
        print(render_scenario(), end="")
        return
    from gripperd.config.schema import GripperdConfig  # noqa: PLC0415

    print(render(GripperdConfig), end="")


if __name__ == "__main__":
    main()
