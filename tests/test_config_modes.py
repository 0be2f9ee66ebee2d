"""Permission bits in the configuration: written in octal, never open to every local user.

``control_socket.mode: 0777`` (any local user commands the gripper) was accepted without a
word, and ``mode: 600`` (decimal, a likely typo) silently became 0o1130, which locks the
owner out (issue 10).
"""

from __future__ import annotations

import pytest

from gripperd.errors import ConfigError
from gripperd.schema import load_config_text


def _socket_mode(text: str) -> int:
    return load_config_text(f"control_socket:\n  mode: {text}\n", "t.yaml").control_socket.mode


def _socket_problem(text: str) -> str:
    with pytest.raises(ConfigError) as info:
        load_config_text(f"control_socket:\n  mode: {text}\n", "t.yaml")
    (problem,) = info.value.problems
    assert (problem.line, problem.key_path) == (2, "control_socket.mode")
    return problem.message


@pytest.mark.parametrize(
    ("text", "mode"),
    [("0660", 0o660), ("0o660", 0o660), ("0600", 0o600), ("0o600", 0o600), ("432", 0o660)],
)
def test_octal_forms_and_the_decimal_value(text: str, mode: int) -> None:
    """0660 (YAML 1.1), 0o660 (YAML 1.2) and 432 (what yaml.dump writes for 0o660)."""
    assert _socket_mode(text) == mode


@pytest.mark.parametrize("text", ["0777", "0666", "0662", "0661", "0o606", "0604"])
def test_a_socket_mode_with_bits_for_others_is_refused(text: str) -> None:
    message = _socket_problem(text)
    assert message.startswith(f"0{int(text.replace('0o', '0'), 8):o} (")
    assert "lets every local user command the gripper" in message
    assert "e.g. 0660 with control_socket.group, or 0600" in message


def test_a_socket_mode_without_owner_read_and_write_is_refused() -> None:
    assert _socket_problem("0460") == (
        "0460 (r--rw----) does not give the owner read and write: e.g. 0660 or 0600"
    )
    assert "owner read and write" in _socket_problem("0260")


@pytest.mark.parametrize(("typo", "octal"), [("600", "1130"), ("660", "1224"), ("640", "1200")])
def test_the_decimal_typo_says_how_to_write_it(typo: str, octal: str) -> None:
    assert _socket_problem(typo) == (
        f"{typo} is a decimal number, 0o{octal} in octal, which sets special bits; permission "
        f"bits are octal: write 0{typo}"
    )


@pytest.mark.parametrize("text", ["04660", "02660", "01660", "0o7660"])
def test_setuid_setgid_and_sticky_are_refused(text: str) -> None:
    assert _socket_problem(text).endswith(
        "sets the setuid, setgid or sticky bit (or more): permission bits are at most 0777"
    )


@pytest.mark.parametrize("text", ["6.6e2", "-0600", "true", "'0660'"])
def test_other_forms_are_refused(text: str) -> None:
    with pytest.raises(ConfigError, match=r"control_socket\.mode"):
        _socket_mode(text)


def test_record_file_mode_has_no_bits_for_others() -> None:
    cfg = load_config_text("record:\n  file_mode: 0o640\n", "t.yaml")
    assert cfg.record.file_mode == 0o640
    assert load_config_text("record:\n  file_mode: 0600\n", "t.yaml").record.file_mode == 0o600
    with pytest.raises(ConfigError) as info:
        load_config_text("record:\n  file_mode: 0644\n", "t.yaml")
    assert str(info.value) == (
        "t.yaml:2: record.file_mode: 0644 (rw-r--r--) lets every local user at the recordings: "
        'give "other" no bits, e.g. 0640 (the operators read them through control_socket.group)'
    )
    with pytest.raises(ConfigError, match=r"record.file_mode: 640 is a decimal number"):
        load_config_text("record:\n  file_mode: 640\n", "t.yaml")
