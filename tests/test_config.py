"""Configuration: every kind of bad value gives its clear message, with file, line and key."""

from __future__ import annotations

from pathlib import Path

import pytest

from gripperd.errors import ConfigError
from gripperd.reference import render_config, render_scenario
from gripperd.schema import GripperdConfig, load_config, load_config_text
from tests.daemon_harness import run_gripperd

ROOT = Path(__file__).resolve().parent.parent


def _problems(text: str) -> list[str]:
    with pytest.raises(ConfigError) as info:
        load_config_text(text, "t.yaml")
    return [str(p) for p in info.value.problems]


def test_empty_file_gives_defaults() -> None:
    assert load_config_text("", "t.yaml") == GripperdConfig()


def test_shipped_configs_are_valid() -> None:
    for path in sorted((ROOT / "config").glob("*.yaml")):
        load_config(path)


def test_bound_violation_names_file_line_key_and_value() -> None:
    text = "control:\n  c_per_s: 30\n  rate_hz: -5\n"
    assert _problems(text) == ["t.yaml:3: control.rate_hz: must be >= 100, got -5"]


def test_wrong_type() -> None:
    assert _problems("finger:\n  mass_kg: heavy\n") == [
        "t.yaml:2: finger.mass_kg: must be a number, got 'heavy'"
    ]
    assert _problems("control:\n  rate_hz: true\n") == [
        "t.yaml:2: control.rate_hz: must be a number, got True"
    ]


def test_unknown_key_is_an_error_with_suggestion() -> None:
    (msg,) = _problems("control:\n  rate_hzz: 1000\n")
    assert msg.startswith("t.yaml:2: control.rate_hzz: unknown key; did you mean 'rate_hz'?")


def test_unknown_section() -> None:
    (msg,) = _problems("controll:\n  rate_hz: 1000\n")
    assert msg.startswith("t.yaml:1: controll: unknown key; did you mean 'control'?")


def test_bad_choice_lists_valid_ones() -> None:
    assert _problems("control:\n  coordinates: cartesian\n") == [
        "t.yaml:2: control.coordinates: must be one of 'tilt', 'polar', got 'cartesian'"
    ]


def test_duplicate_key() -> None:
    (msg,) = _problems("control:\n  rate_hz: 1000\n  rate_hz: 2000\n")
    assert msg == "t.yaml:3: control.rate_hz: duplicate key"


def test_section_must_be_mapping() -> None:
    (msg,) = _problems("control: 5\n")
    assert msg == "t.yaml:1: control: must be a mapping of keys, got 5"


def test_not_yaml() -> None:
    (msg,) = _problems("control:\n  rate_hz: [1, 2\n")
    assert msg.startswith("t.yaml:")
    assert "not valid YAML" in msg


def test_non_finite_number() -> None:
    assert _problems("control:\n  c_per_s: .nan\n") == [
        "t.yaml:2: control.c_per_s: must be a finite number, got .nan"
    ]


def test_list_length_and_items() -> None:
    (msg,) = _problems("hal:\n  sim:\n    initial_pose_deg: [[1, 2], [3, 4]]\n")
    assert msg == "t.yaml:3: hal.sim.initial_pose_deg: must have 3 entries, got 2"


def test_several_problems_reported_at_once() -> None:
    msgs = _problems("control:\n  rate_hz: 0\n  c_per_s: -1\n")
    assert len(msgs) == 2
    assert msgs[0].startswith("t.yaml:2: control.rate_hz")
    assert msgs[1].startswith("t.yaml:3: control.c_per_s")


def test_unknown_backend() -> None:
    (msg,) = _problems("hal:\n  backend: serial\n")
    assert msg.startswith("t.yaml:2: hal.backend: unknown backend 'serial'; valid: can, sim")


def test_authority_check_gives_numbers() -> None:
    (msg,) = _problems("reference:\n  max_accel_rad_s2: 5000\n")
    assert msg.startswith("t.yaml:2: reference.max_accel_rad_s2: 5000 rad/s^2 exceeds")
    assert "N m" in msg


def test_missing_file() -> None:
    with pytest.raises(ConfigError) as info:
        load_config("/nonexistent/x.yaml")
    assert str(info.value) == "/nonexistent/x.yaml: cannot read: No such file or directory"


def test_config_reference_is_up_to_date() -> None:
    """config/README.md is generated from the schema; regenerate with the docs module."""
    committed = (ROOT / "config" / "README.md").read_text()
    assert committed == render_config(), "run: python -m gripperd.reference > config/README.md"


def test_scenario_reference_is_up_to_date() -> None:
    """docs/scenario-format.md is generated from the scenario's declarations."""
    committed = (ROOT / "docs" / "scenario-format.md").read_text()
    assert committed == render_scenario(), (
        "run: python -m gripperd.reference scenario > docs/scenario-format.md"
    )


def test_every_key_is_documented() -> None:
    text = render_config()
    assert "| `control.rate_hz` |" in text
    assert "| `hal.sim.seed` |" in text
    assert "| `estimator.sosm.vm` |" in text


@pytest.mark.process
def test_check_config_cli_ok() -> None:
    r = run_gripperd("check-config", "--config", "config/sim.yaml")
    assert r.returncode == 0, r.stderr
    assert "valid" in r.stdout
    assert "2000 Hz" in r.stdout


@pytest.mark.process
def test_check_config_cli_error_has_no_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("control:\n  rate_hz: -5\n")
    r = run_gripperd("check-config", "--config", str(bad))
    assert r.returncode == 78  # EX_CONFIG
    assert r.stderr.strip() == f"{bad}:2: control.rate_hz: must be >= 100, got -5"
    assert "Traceback" not in r.stderr


def test_fifo_with_a_loop_that_never_sleeps_is_refused() -> None:
    (msg,) = _problems("realtime:\n  sched_fifo_priority: 80\n")
    assert msg.startswith("t.yaml:2: realtime.sched_fifo_priority: SCHED_FIFO with loop.sleep")
    ok = "realtime:\n  sched_fifo_priority: 80\nloop:\n  sleep: sleep\n"
    assert load_config_text(ok, "t.yaml").realtime.sched_fifo_priority == 80


def test_a_rule_about_a_key_at_its_default_points_at_no_line() -> None:
    """The problem named line 2 of the file (the first key), which had nothing to do with it."""
    text = "# a comment\nfinger:\n  coil_force_n: 2\n"
    (msg,) = _problems(text)
    assert msg.startswith(
        "t.yaml: reference.max_alpha_deg (not in the file: default 30): the bellows' restoring "
        "torque at 30 deg"
    )


def test_a_key_at_its_default_in_a_section_of_the_file_has_no_line_either() -> None:
    text = "hal:\n  read_timeout_s: 0.5\nsupervisor:\n  max_coil_on_s: 1\n"
    (msg,) = _problems(text)
    assert msg.startswith("t.yaml: supervisor.stale_ticks (not in the file: default 3): 3 ticks")
    # ... and the same rule about a key that is in the file names its line.
    (msg,) = _problems(text + "  stale_ticks: 20\n")
    assert msg.startswith("t.yaml:5: supervisor.stale_ticks: 20 ticks")


def test_a_section_at_its_defaults_says_so() -> None:
    (msg,) = _problems("control:\n  rate_hz: 5000\nhal:\n  backend: can\n")
    assert msg.startswith("t.yaml: hal.can (not in the file: its defaults): worst-case bus load")


def test_a_bad_value_is_reported_once_not_again_by_a_rule() -> None:
    """The default stands in for a refused value: the rules must not complain about it."""
    assert _problems("supervisor:\n  max_overruns: many\n") == [
        "t.yaml:2: supervisor.max_overruns: must be a whole number, got 'many'"
    ]


def test_the_stall_and_jump_checks_leave_room_for_real_motion() -> None:
    """A stall bound below two periods, or a jump bound the coils can reach in one tick,
    would latch faults on a healthy gripper: refused, with the least value that works."""
    (msg,) = _problems("control:\n  rate_hz: 500\nsupervisor:\n  max_stall_s: 0.003\n")
    assert "supervisor.max_stall_s" in msg
    assert "two periods" in msg
    (msg,) = _problems("control:\n  rate_hz: 200\n")  # 3 x 600 rad/s^2 x 25 ms^2 = 2.6 deg
    assert "supervisor.max_jump_deg" in msg
    assert "at least 2.58 deg" in msg
    load_config_text("control:\n  rate_hz: 200\nsupervisor:\n  max_jump_deg: 3\n", "t.yaml")
