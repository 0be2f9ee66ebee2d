"""``--set KEY=VALUE``: values from the command line, checked as the file's, errors naming
the option (gripperd/config/settings.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from gripperd.config.settings import MAX_SETTINGS, Setting, graft, parse_setting
from gripperd.config.yaml_source import compose
from gripperd.control.config import ControlConfig
from gripperd.errors import ConfigError
from gripperd.schema import GripperdConfig, load_config_text
from tests.daemon_harness import run_gripperd

ROOT = Path(__file__).resolve().parent.parent
FILE = "control:\n  rate_hz: 2000\n  c_per_s: 60\nhal:\n  backend: sim\n"


def _load(*settings: str, text: str = FILE) -> GripperdConfig:
    return load_config_text(text, "g.yaml", [parse_setting(s) for s in settings])


def _problems(*settings: str, text: str = FILE) -> list[str]:
    with pytest.raises(ConfigError) as info:
        _load(*settings, text=text)
    return [str(p) for p in info.value.problems]


def test_a_setting_replaces_the_files_value_and_adds_what_the_file_lacks() -> None:
    cfg = _load("control.rate_hz=1000", "hal.sim.seed=7", "loop.sleep=sleep")
    assert cfg.control.rate_hz == 1000.0
    assert cfg.control.c_per_s == 60.0  # the file's other key
    assert cfg.hal.sim.seed == 7
    assert cfg.loop.sleep == "sleep"


def test_the_last_setting_of_a_key_wins_and_an_empty_file_takes_settings() -> None:
    cfg = _load("control.rate_hz=1000", "control.rate_hz=500", text="")
    assert cfg.control.rate_hz == 500.0


def test_a_mapping_value_replaces_the_whole_section() -> None:
    cfg = _load("control={rate_hz: 1000}")
    assert cfg.control.rate_hz == 1000.0
    assert cfg.control.c_per_s == ControlConfig().c_per_s  # the default, not the file's 60


@pytest.mark.parametrize(
    ("setting", "problem"),
    [
        ("control.rate_hz=-5", "--set control.rate_hz=-5: control.rate_hz: must be >= 100"),
        ("control.rat_hz=5", "--set control.rat_hz=5: control.rat_hz: unknown key; did you mean"),
        ("control.rate_hz=", "--set control.rate_hz=: control.rate_hz: must be a number, got "),
        ("control.rate_hz=#5", "--set control.rate_hz=#5: control.rate_hz: must be a number, got "),
        ("contrl.rate_hz=1", "--set contrl.rate_hz=1: contrl: unknown key; did you mean 'control'"),
        (
            "hal.sim.initial_pose_deg=[[10, 0], [10, 120], [10, x]]",
            "--set hal.sim.initial_pose_deg=[[10, 0], [10, 120], [10, x]]: "
            "hal.sim.initial_pose_deg[2][1]: must be a number",
        ),
        ("control.rate_hz=[1", "--set control.rate_hz=[1: not valid YAML"),
        ("control.rate_hz.x=3", "--set control.rate_hz.x=3: control.rate_hz is a value, not a "),
        ("record.file_mode=0o777", "--set record.file_mode=0o777: record.file_mode: 0777"),
    ],
)
def test_a_bad_setting_is_refused_by_option(setting: str, problem: str) -> None:
    problems = _problems(setting)
    assert len(problems) == 1
    assert problems[0].startswith(problem), problems


def test_the_files_own_problems_keep_their_lines_beside_a_settings() -> None:
    text = FILE + "loop:\n  sleep: never\n"
    problems = _problems("control.rate_hz=-5", text=text)
    assert problems[0].startswith("g.yaml:7: loop.sleep:")
    assert problems[1].startswith("--set control.rate_hz=-5: control.rate_hz:")


def test_a_setting_that_fixes_a_bad_file_value_wins() -> None:
    cfg = _load("control.rate_hz=1000", text=FILE.replace("2000", "-5"))
    assert cfg.control.rate_hz == 1000.0


@pytest.mark.parametrize(
    ("argument", "problem"),
    [
        ("control.rate_hz", "expected KEY=VALUE"),
        ("=5", "'' is not a dotted key"),
        ("1abc=5", "'1abc' is not a dotted key"),
        ("control..rate_hz=5", "is not a dotted key"),
        ("a" * 201 + "=1", "too long"),
    ],
)
def test_a_setting_that_is_no_key_value_is_refused(argument: str, problem: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_setting(argument)
    assert problem in str(info.value)
    assert str(info.value).startswith("--set ")


def test_a_key_under_a_value_names_where_the_value_came_from() -> None:
    problems = _problems("control.rate_hz=1000", "control.rate_hz.x=1")
    assert problems == [
        "--set control.rate_hz.x=1: control.rate_hz is a value, not a section "
        "(--set control.rate_hz=1000)"
    ]
    assert _problems("control.rate_hz.x=1")[0].endswith("(g.yaml:2)")


def test_a_null_section_or_file_takes_settings() -> None:
    assert _load("hal.sim.seed=3", text="hal: ~\n").hal.sim.seed == 3
    assert _load("hal.sim.seed=3", text="~\n").hal.sim.seed == 3


def test_a_setting_does_not_write_through_an_alias_of_the_file() -> None:
    """The file's ``b`` is ``a`` (one node, twice): a setting of ``b`` leaves ``a`` alone."""
    root = compose("a: &x {c: {d: 0}}\nb: *x\n", "g.yaml")
    origins: dict[str, Setting] = {}
    new = graft(root, parse_setting("b.c.d=5"), "g.yaml", origins)
    new = graft(new, parse_setting("b.e=6"), "g.yaml", origins)
    assert origins.keys() == {"b.c.d", "b.e"}
    a_node = compose("a: &x {c: {d: 0}}\nb: *x\n", "g.yaml")
    assert root is not None
    assert a_node is not None
    assert str(root.value[0][1]) == str(a_node.value[0][1])  # the file's tree, unchanged
    b = {k.value: v for k, v in new.value}["b"]
    assert {k.value for k, _ in b.value} == {"c", "e"}


@pytest.mark.process
def test_a_malformed_setting_is_a_usage_error() -> None:
    r = run_gripperd("check-config", "--config", "config/sim.yaml", "--set", "control.rate_hz")
    assert r.returncode == 2
    assert "argument --set: expected KEY=VALUE" in r.stderr


@pytest.mark.process
def test_settings_are_bounded_in_number() -> None:
    settings = [arg for i in range(MAX_SETTINGS + 1) for arg in ("--set", f"hal.sim.seed={i}")]
    r = run_gripperd("check-config", "--config", "config/sim.yaml", *settings)
    assert r.returncode == 2
    assert f"--set: at most {MAX_SETTINGS} settings" in r.stderr


# -- every subcommand that takes a configuration, through its real entry point -------------------
@pytest.mark.process
@pytest.mark.parametrize(
    "command",
    [
        ["run"],
        ["simulate", "--scenario", "config/scenarios/step.yaml", "--out", "OUT"],
        ["check-config"],
        ["node"],
        ["latency-test"],
        ["identify", "OUT"],
    ],
)
def test_every_subcommand_checks_its_settings(command: list[str], tmp_path: Path) -> None:
    args = [str(tmp_path) if a == "OUT" else a for a in command]
    r = run_gripperd(*args, "--config", "config/sim.yaml", "--set", "control.rate_hz=-5")
    assert r.returncode == 78, r.stderr
    assert "--set control.rate_hz=-5: control.rate_hz: must be >= 100, got -5" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.process
def test_check_config_shows_what_a_setting_changed() -> None:
    r = run_gripperd(
        "check-config",
        "config/sim.yaml",
        "--set",
        "control.rate_hz=1000",
        "--set",
        "loop.sleep=sleep",
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(
        "config/sim.yaml with --set control.rate_hz=1000, loop.sleep=sleep: valid"
    )
    assert "loop           1000 Hz (period 1000 us), sleep strategy sleep" in r.stdout
