"""Hostile and careless configuration files: a clear error with file, line and key, never a
traceback, a hang or a flood (issue 10, "Inputs that end in a traceback").

Each case was a traceback (OverflowError, ReaderError, ConstructorError, MemoryError) or a
silent acceptance before the loader's limits; the end-to-end cases run the real
``gripperd check-config`` and check its exit status (78) and what it printed.
"""

from __future__ import annotations

import itertools
import os
import subprocess
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gripperd.config.loader import load_text
from gripperd.errors import ConfigError
from gripperd.scenario.format import Scenario
from gripperd.schema import GripperdConfig, load_config, load_config_text
from tests.daemon_harness import run_gripperd

ROOT = Path(__file__).resolve().parent.parent
EX_CONFIG = 78


def _problems(text: str) -> list[str]:
    with pytest.raises(ConfigError) as info:
        load_config_text(text, "t.yaml")
    return [str(p) for p in info.value.problems]


def _one(text: str) -> str:
    (msg,) = _problems(text)
    return msg


def _bomb(levels: int = 8) -> str:
    """A "billion laughs": level i is a list of nine aliases of level i - 1 (9**levels)."""
    names = [f"l{i}" for i in range(levels + 1)]
    lines = [f"{names[0]}: &{names[0]} [x, x, x, x, x, x, x, x, x]"]
    for prev, name in itertools.pairwise(names):
        lines.append(f"{name}: &{name} [{', '.join(['*' + prev] * 9)}]")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- numbers


def test_huge_integers_name_the_key() -> None:
    """401 digits overflowed the float conversion, 5001 the int-string limit."""
    assert _one("control:\n  rate_hz: " + "9" * 401 + "\n") == (
        "t.yaml:2: control.rate_hz: a number of 401 digits is too large"
    )
    assert _one("supervisor:\n  stale_ticks: " + "9" * 5001 + "\n") == (
        "t.yaml:2: supervisor.stale_ticks: a number of 5001 digits is too large"
    )


def test_a_float_too_large_for_a_double_is_not_finite() -> None:
    msg = _one("control:\n  rate_hz: " + "9" * 400 + ".5\n")
    assert msg.startswith("t.yaml:2: control.rate_hz: must be a finite number, got 9999")
    assert msg.endswith("... (402 characters)")


@pytest.mark.parametrize(
    ("text", "value"),
    [("1e6", 1e6), ("1.0e6", 1e6), ("2e+06", 2e6), ("2e3", 2e3), (".5e7", 5e6), ("1_000", 1e3)],
)
def test_yaml_1_2_floats_are_numbers(text: str, value: float) -> None:
    """YAML 1.1 (PyYAML) read these as text: "must be a number, got '1e6'"."""
    cfg = load_config_text(f"finger:\n  lvdt_counts_per_m: {text}\n", "t.yaml")
    assert cfg.finger.lvdt_counts_per_m == value


@pytest.mark.parametrize(("text", "value"), [("5e-6", 5e-6), ("2E-5", 2e-5), ("5.0e-6", 5e-6)])
def test_small_yaml_1_2_floats_are_numbers(text: str, value: float) -> None:
    cfg = load_config_text(f"hal:\n  sim:\n    lvdt_noise_m: {text}\n", "t.yaml")
    assert cfg.hal.sim.lvdt_noise_m == value


def test_integer_keys_take_whole_floats_only() -> None:
    cfg = load_config_text("hal:\n  can:\n    bitrate: 1e6\n    data_bitrate: 2e6\n", "t.yaml")
    assert (cfg.hal.can.bitrate, cfg.hal.can.data_bitrate) == (1_000_000, 2_000_000)
    assert isinstance(cfg.hal.can.bitrate, int)
    assert load_config_text("hal:\n  can:\n    bitrate: 5.5e5\n", "t").hal.can.bitrate == 550_000
    assert _one("supervisor:\n  stale_ticks: 2.5\n") == (
        "t.yaml:2: supervisor.stale_ticks: must be a whole number, got 2.5"
    )


def test_a_leading_zero_is_refused_outside_permission_bits() -> None:
    """010 is 8 in YAML 1.1 and 10 in YAML 1.2: neither reading is silently taken."""
    msg = _one("supervisor:\n  stale_ticks: 010\n")
    assert msg.startswith("t.yaml:2: supervisor.stale_ticks: 010 has a leading zero")
    assert "write 10" in msg
    assert (
        load_config_text("supervisor:\n  stale_ticks: 007\n", "t.yaml").supervisor.stale_ticks == 7
    )
    assert "octal digits are 0-7" in _one("supervisor:\n  stale_ticks: 09\n")


def test_sexagesimal_and_timestamps_are_text() -> None:
    assert _one("control:\n  rate_hz: 1:30\n") == (
        "t.yaml:2: control.rate_hz: must be a number, got '1:30'"
    )
    cfg = load_config_text("record:\n  directory: 2024-01-01\n", "t.yaml")
    assert cfg.record.directory == "2024-01-01"


# ----------------------------------------------------------------------------- YAML features


@pytest.mark.parametrize("char", ["\x00", "\x01", "\x1b", "\x7f"])
def test_control_characters_name_line_and_column(char: str) -> None:
    msg = _one(f"control:\n  rate_hz: 1{char}\n")
    assert msg.startswith(f"t.yaml:2: control character U+{ord(char):04X} at column 13")


@pytest.mark.parametrize(
    ("value", "tag"),
    [
        ("!!python/name:os.system", "!!python/name:os.system"),
        ("!!python/object/apply:os.system [echo]", "!!python/object/apply:os.system"),
        ("!hz 2000", "!hz"),
        ("!!binary aGVsbG8=", "!!binary"),
        ("!!set {a: null}", "!!set"),
    ],
)
def test_tags_are_refused_with_their_line_and_key(value: str, tag: str) -> None:
    assert _one(f"control:\n  rate_hz: {value}\n") == (
        f"t.yaml:2: control.rate_hz: the YAML tag {tag} is not supported: gripperd reads "
        "plain values (numbers, text, true/false, null, lists and mappings)"
    )


def test_core_tags_are_values() -> None:
    cfg = load_config_text("control:\n  rate_hz: !!float 1000\nlog:\n  level: !!str info\n", "t")
    assert cfg.control.rate_hz == 1000.0


def test_a_merge_key_is_refused() -> None:
    msgs = _problems("reference: &r {max_speed_rad_s: 3}\ncontrol:\n  <<: *r\n")
    assert msgs == [
        "t.yaml:3: control: merge keys (<<) are not supported: write the keys out (an alias "
        "can still repeat a whole value)"
    ]


@pytest.mark.parametrize(
    ("text", "kind"),
    [("control:\n  ? [a, b]\n  : 1\n", "a list"), ("? {a: [1]}\n: 1\n", "a mapping")],
)
def test_complex_keys_are_refused(text: str, kind: str) -> None:
    """An unhashable key was a ConstructorError traceback."""
    assert _one(text).endswith(f"keys are names, got {kind} as a key")


def test_an_alias_bomb_as_a_key_is_refused_at_once() -> None:
    """It took 30 s and 1.6 GB before a MemoryError: the key is never expanded now."""
    msgs = _problems(_bomb() + "control:\n  ? *l8\n  : 1\n")
    assert msgs[-1] == "t.yaml:11: control: keys are names, got a list as a key"


def test_an_alias_bomb_as_a_value_is_bounded_by_the_list_lengths() -> None:
    msgs = _problems(_bomb() + "realtime:\n  cpu_affinity: [*l8, *l8]\n")
    assert msgs[-1] == (
        "t.yaml:11: realtime.cpu_affinity[1]: must be a whole number, got a list"
    )  # each entry is looked at, never expanded: 9**8 values each


@pytest.mark.slow
def test_aliases_that_repeat_a_mapping_stop_the_walk() -> None:
    """A scenario's events have no length limit: a small file can still repeat much."""
    event = "&e {t_s: 0.1, finger: all, alpha_deg: 10, phi_deg: 0}"
    text = "events: [" + ", ".join([event] + ["*e"] * 9000) + "]\n"
    with pytest.raises(ConfigError) as info:
        load_text(Scenario, text, "s.yaml")
    assert str(info.value.problems[-1]).startswith("s.yaml:1: more than 50000 values to check")
    assert len(info.value.problems) == 1


@pytest.mark.slow
def test_too_many_values_or_too_deep() -> None:
    assert (
        _one("a: " + "[" * 1000 + "\n") == "t.yaml:1: not valid YAML: nested deeper than 32 levels"
    )
    msg = _one("a: [" + ", ".join(["1"] * 20000) + "]\n")
    assert msg == "t.yaml:1: not valid YAML: more than 10000 values"


def test_many_problems_are_counted_not_all_printed() -> None:
    msgs = _problems("control:\n" + "".join(f"  k{i}: 1\n" for i in range(300)))
    assert len(msgs) == 51
    assert msgs[0].startswith("t.yaml:2: control.k0: unknown key")
    assert msgs[-1] == "t.yaml: 250 more problems not shown"


def test_long_text_is_refused_and_not_echoed() -> None:
    msg = _one("record:\n  directory: " + "x" * 100_000 + "\n")
    assert msg == (
        "t.yaml:2: record.directory: text of 100000 characters is longer than the 4096 allowed"
    )
    msg = _one("log:\n  level: " + "y" * 100_000 + "\n")
    assert len(msg) < 300
    assert msg.endswith(
        "got 'yyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyyy... (100000 characters)'"
    )


def test_a_huge_unknown_key_is_shortened() -> None:
    msg = _one("control:\n  ? " + "k" * 100_000 + "\n  : 1\n")
    assert msg.startswith("t.yaml:2: control." + "k" * 60 + "... (100000 characters): unknown key")
    assert len(msg) < 400


def test_a_choice_is_matched_by_type() -> None:
    """A scenario's ``finger: true`` was finger 1 (True == 1)."""
    text = "events:\n  - {t_s: 0.1, finger: true, alpha_deg: 10}\n"
    with pytest.raises(ConfigError) as info:
        load_text(Scenario, text, "s.yaml")
    assert str(info.value) == (
        "s.yaml:2: events[0].finger: must be one of 'all', 0, 1, 2, got True"
    )
    assert load_text(Scenario, text.replace("true", "1"), "s.yaml").events[0].finger == 1


# ----------------------------------------------------------------------------- files


def test_only_regular_files_are_read(tmp_path: Path) -> None:
    for path, kind in (("/dev/zero", "a character device"), (str(tmp_path), "a directory")):
        with pytest.raises(ConfigError) as info:
            load_config(path)
        assert str(info.value) == (
            f"{path}: {kind}: a configuration is read only from a regular file, whose size "
            "is known (a device or a pipe can be endless)"
        )
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match="a pipe: a configuration is read only"):
        load_config(fifo)  # would block forever in open() or read()


def test_a_file_larger_than_1_mib_is_refused(tmp_path: Path) -> None:
    big = tmp_path / "big.yaml"
    big.write_text("record:\n  directory: " + "x" * (1 << 20) + "\n")
    with pytest.raises(ConfigError) as info:
        load_config(big)
    assert str(info.value) == f"{big}: larger than 1 MiB: not a configuration file"


def test_not_utf8_names_the_line(tmp_path: Path) -> None:
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes(b"# ok\ncontrol:\n  coordinates: tilt \xe9\n")
    with pytest.raises(ConfigError) as info:
        load_config(bad)
    assert str(info.value) == f"{bad}:3: not UTF-8 text: invalid continuation byte"


# ----------------------------------------------------------------------------- the real CLI


def _check_config(path: Path | str) -> subprocess.CompletedProcess[str]:
    return run_gripperd("check-config", "--config", str(path), timeout_s=60)


@pytest.mark.parametrize(
    ("name", "content", "expected"),
    [
        ("digits", "control:\n  rate_hz: " + "9" * 5001 + "\n", ":2: control.rate_hz: a number"),
        ("nul", "control:\n  rate_hz: 1\x00\n", ":2: control character U+0000"),
        ("tag", "control:\n  rate_hz: !!python/name:os.system\n", ":2: control.rate_hz: the YAML"),
        ("bomb", _bomb(9) + "control:\n  ? *l9\n  : 1\n", ":12: control: keys are"),
        ("huge", "record:\n  directory: " + "x" * 50_000_000 + "\n", ": larger than 1 MiB"),
    ],
)
@pytest.mark.process
def test_check_config_refuses_abuse_without_a_traceback(
    tmp_path: Path, name: str, content: str, expected: str
) -> None:
    path = tmp_path / f"{name}.yaml"
    path.write_text(content)
    r = _check_config(path)
    assert r.returncode == EX_CONFIG, r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    assert f"{path}{expected}" in r.stderr
    assert len(r.stderr) < 5000  # the 50 MB value was echoed whole (52 MB)
    assert r.stdout == ""


@pytest.mark.process
def test_check_config_refuses_dev_zero() -> None:
    """/dev/zero was read until a MemoryError after 2.9 GB."""
    r = _check_config("/dev/zero")
    assert r.returncode == EX_CONFIG
    assert r.stderr.startswith("/dev/zero: a character device: a configuration is read only")


# ----------------------------------------------------------------------------- fuzzing

_SIM = (ROOT / "config" / "sim.yaml").read_text()
_YAMLISH = st.text(alphabet=st.sampled_from(list("ab:-[]{}&*!|>'\",.#?<=~%@` 019eE+\n\t\x00")))


@pytest.mark.slow
@settings(
    max_examples=400,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    st.one_of(
        _YAMLISH,
        st.builds(lambda i, s: _SIM[:i] + s + _SIM[i:], st.integers(0, len(_SIM)), _YAMLISH),
    )
)
def test_any_text_is_a_config_or_a_config_error(text: str) -> None:
    """Whatever the text: a configuration or a ``ConfigError``, never another exception."""
    outcome = _load_or_error(text)
    if isinstance(outcome, ConfigError):
        assert outcome.problems
        assert all(str(p).startswith("f.yaml") for p in outcome.problems)
    else:
        assert isinstance(outcome, GripperdConfig)


def _load_or_error(text: str) -> GripperdConfig | ConfigError:
    try:
        return load_config_text(text, "f.yaml")
    except ConfigError as exc:
        return exc
