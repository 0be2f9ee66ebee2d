"""Generate the reference of every configuration key from the schema's declarations.

``python -m gripperd.config.docs > config/README.md`` regenerates the file; a test fails
when the committed file is out of date, so the documentation always matches the code.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, get_args, get_origin

from gripperd.config.loader import MAX_TEXT_CHARS
from gripperd.config.text import octal_text, value_text, yaml_number
from gripperd.config.yaml_source import MAX_DEPTH, MAX_FILE_BYTES, MAX_NODES

_HEADER = f"""# gripperd configuration reference

One YAML file configures gripperd (`gripperd run --config FILE`, `gripperd simulate`,
`gripperd check-config --config FILE`).  Every key is optional: a missing key takes the
default below.  Unknown keys are errors, so a typo is never silently ignored.  Errors name
the file, the line and the key path, e.g.

    config/sim.yaml:14: control.rate_hz: must be >= 100, got -5

and a rule about a key the file does not set says so, with the default it checked:

    config/sim.yaml: reference.max_alpha_deg (not in the file: default 30): the bellows' ...

Every gripperd command that reads a file exits with status 78 (`EX_CONFIG`) when the
file cannot run, 2 on a usage error.

SI units inside (metres, radians, seconds, newtons); angles of poses are in degrees.
Every number has a lower and an upper bound (the safety limits' are what the hardware
and the loop can mean), and rules between keys bound what they make together (the
overrun budget and the ticks in its window, a recording's memory, how long a lost
measurement may go unnoticed).

How values are written:

- Numbers as in YAML 1.2: `2000`, `0.5`, `1e6`, `5e-6`, `2.0e-6`, `1_000_000`.  Integer
  keys also take a whole number written as a float (`bitrate: 1e6`), not `2.5`.
- An integer with a leading zero (`010`) means octal in YAML 1.1 and decimal in YAML 1.2,
  so it is refused, except in permission bits (`control_socket.mode`,
  `record.file_mode`), which are octal: `0660` or `0o660`.  Their decimal value (`432`,
  as `yaml.dump` writes it) is read as decimal; `600` (decimal, 0o1130) is refused with
  how to write it (`0600`).
- Booleans: `true`/`false` (YAML 1.1's `yes`/`no`/`on`/`off` too); `null` or `~`.
- Text up to {MAX_TEXT_CHARS} characters; quote text that would read as a number.
- Plain YAML only: tags (`!!python/name`, `!custom`) and merge keys (`<<`) are refused;
  anchors and aliases are allowed.
- A file is a regular file (not a device or a pipe) of at most {MAX_FILE_BYTES >> 20} MiB
  of UTF-8 text without control characters: at most {MAX_NODES} values, nested at most
  {MAX_DEPTH} deep.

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

    def number(x: float) -> str:
        return octal_text(int(x)) if meta.get("octal") else yaml_number(x)

    parts = [f"{s} {number(meta[k])}" for k, s in signs if meta.get(k) is not None]
    if meta.get("length") is not None:
        parts.append(f"{meta['length']} entries")
    if meta.get("max_length") is not None:
        parts.append(f"at most {meta['max_length']} entries")
    return ", ".join(parts)


def _default_text(f: dataclasses.Field[Any]) -> str:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        return "(required)"
    if isinstance(value, str):
        return f'`"{value}"`'
    return f"`{value_text(value, octal=bool(f.metadata.get('octal')))}`"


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
        find = f.metadata.get("sections_of")
        if find is not None:  # other packages' backends installed here, each its section
            for name, section_cls in sorted(find().items()):
                where = f"{path}.{name}" if path else name
                sections.append((where, section_cls, f"backend {name!r} (another package)"))
            continue
        meta = f.metadata
        unit = meta.get("unit", "")
        bounds = _bounds_text(meta)
        doc = str(meta.get("doc", "")).replace("|", "\\|")
        default = _default_text(f)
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
    from gripperd.batch.scenario import Scenario, ScenarioEvent  # noqa: PLC0415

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
