"""The generated references: config/README.md, docs/scenario-format.md, and the tables of
docs/control-protocol.md.

``python -m gripperd.reference > config/README.md`` (and ``... scenario >
docs/scenario-format.md``) regenerate them, ``... protocol`` rewrites the generated
regions of docs/control-protocol.md in place (run from the repository's root); a test
fails when a committed file is out of date, so the documentation always matches the code.
"""

from __future__ import annotations

import sys
from pathlib import Path

from gripperd.config.docs import render, section_rows
from gripperd.config.loader import MAX_TEXT_CHARS
from gripperd.config.yaml_source import MAX_DEPTH, MAX_FILE_BYTES, MAX_NODES
from gripperd.protocol.docs import render_doc
from gripperd.scenario.format import Scenario, ScenarioEvent
from gripperd.schema import GripperdConfig

CONFIG_HEADER = f"""# gripperd configuration reference

One YAML file configures gripperd (`gripperd run --config FILE`, `gripperd simulate`,
`gripperd sweep`, `gripperd check-config --config FILE`).  Every key is optional: a
missing key takes the default below.  Unknown keys are errors, so a typo is never
silently ignored.  Errors name the file, the line and the key path, e.g.

    config/sim.yaml:14: control.rate_hz: must be >= 100, got -5

and a rule about a key the file does not set says so, with the default it checked:

    config/sim.yaml: reference.max_alpha_deg (not in the file: default 30): the bellows' ...

Every gripperd command that reads a file exits with status 78 (`EX_CONFIG`) when the
file cannot run, 2 on a usage error.

On the command line, `--set KEY=VALUE` (repeatable; `run`, `simulate`, `sweep`,
`check-config`, `node`, `latency-test`) sets one key on top of the file: KEY is dotted
(`control.rate_hz`, `hal.sim.seed`), VALUE is YAML (`1000`, `sleep`, `[1, 2]`; empty is
null).  It is checked exactly as the file's keys are, and its problems name the option:

    --set control.rate_hz=-5: control.rate_hz: must be >= 100, got -5

A setting replaces the value at its key: a mapping VALUE (`--set 'hal.sim={{seed: 3}}'`)
replaces the whole section, so set keys one by one to keep the file's others.  The last
setting of a key wins.  `gripperd run` logs its settings in the `started` event, and
`simulate`, `sweep` and `latency-test` write them into their summaries (`gripperd sweep
--grid KEY=V1,V2` gives a key several values, docs/sweep.md).  gripperctl reads
`control_socket.path` from the file: give it `--socket` for a path set with `--set`.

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

This file is generated from the code by `python -m gripperd.reference`: do not edit it.
"""


SCENARIO_HEADER = """# gripperd scenario format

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
This file is generated from the code by `python -m gripperd.reference scenario`.
"""


SCENARIO_OUTPUT = """\
## Output

The run is the daemon's: its control tick and safety supervisor in the fixed-rate loop,
on a simulated clock.  A fault the supervisor latches (docs/safety.md) holds every coil
off to the end of the run, as the daemon's *fault* state does with nobody to reset it.

`DIR/trace.csv`: one row per finger per tick, columns by name: `t_s` (from the first
measurement: tick k's row is at (k + 1) periods, when its measurement was taken; the
times of `hal.sim.faults` count from the backend's start, one period earlier), `finger`;
for the plant's true pose (no suffix), the reference (`_ref`), the target (`_target`) and
the pose the controller measured (`_meas`) each `alpha*_deg`, `phi*_deg`, `x*_deg`, `y*_deg`
(`alpha_deg, phi_deg, x_deg, y_deg, alpha_ref_deg, ..., y_meas_deg`); `coil` (0: none);
`error_deg` (the tip-direction angle to the target).  x = alpha cos phi, y = alpha sin
phi, continuous through the centre; phi is empty below 1 deg of tilt
(`gripperd.display.PHI_MIN_ALPHA_DEG`), where it is noise, as in a recording.

`DIR/summary.json`: per finger the settling time, errors and switching figures; the run's
`fault` (null, or the supervisor's trip: `code`, `message`, `tick`, `t_s`); its
`duration_s` (simulated), `wall_s` and `realtime_factor` (the loop alone), and `timing`:
`load_s`, `loop_s`, `trace_s`, `record_s` (with `--record`), `plot_s` and `command_s`
(the whole command after Python's start-up) in wall-clock seconds.  `DIR/plot.png`: the
figure of `gripperctl plot` (docs/gripperctl.md, *record and plot*).  `--record FILE.csv`
also writes the run as `gripperctl record` would record it on the daemon (the same
recorder, the columns of docs/control-protocol.md, the LVDT readings included: what
`gripperd identify` fits, docs/identify.md).  While it runs, progress goes to stderr
(`--quiet`: none); the last lines printed name each of these times.  After a trip one
line on stderr names the fault and its tick, and the exit status is 1.
"""


def render_config() -> str:
    """config/README.md: every key of the configuration."""
    return render(GripperdConfig, CONFIG_HEADER)


def render_scenario() -> str:
    """The scenario format: the root keys, then the keys of one event."""
    top = section_rows(Scenario, "")
    events = section_rows(ScenarioEvent, "events[]")
    table = ["| key | type | default | unit | bounds | meaning |", "|---|---|---|---|---|---|"]
    return (
        "\n".join(
            [SCENARIO_HEADER, "## Root", "", *table, *top, "", "## Events", "", *table, *events]
        )
        + "\n\n"
        + SCENARIO_OUTPUT
    )


PROTOCOL_DOC = "docs/control-protocol.md"


def render_protocol(text: str) -> str:
    """docs/control-protocol.md (``text``) with its command and reply tables rendered."""
    return render_doc(text)


def main(argv: list[str] | None = None) -> None:
    """Print the configuration reference, or with ``scenario`` the scenario format; with
    ``protocol [FILE]`` rewrite the generated regions of FILE (docs/control-protocol.md)."""

    args = sys.argv[1:] if argv is None else argv
    if args == ["scenario"]:
        print(render_scenario(), end="")
        return
    if args[:1] == ["protocol"] and len(args) <= 2:
        path = Path(args[1] if len(args) == 2 else PROTOCOL_DOC)
        path.write_text(render_protocol(path.read_text(encoding="utf-8")), encoding="utf-8")
        return
    print(render_config(), end="")


if __name__ == "__main__":
    main()
