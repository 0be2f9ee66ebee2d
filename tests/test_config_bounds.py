"""Every configurable limit has bounds, the rules between keys refuse what cannot run, and
the generated reference (config/README.md) shows values the loader reads back.

Before these bounds, ``supervisor.max_coil_on_s: 1e300`` and ``stale_ticks: 1e30`` switched
the protections off, and ``loop.stats_window: 1e12``, ``supervisor.max_overruns: 2e9``,
``record.max_seconds: 1e12`` and ``hal.sim.substeps: 1e8`` were valid for check-config and
then crashed or hung the daemon (issue 10).
"""

from __future__ import annotations

import dataclasses
import json
import re
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any, get_args, get_origin

import pytest
import yaml

from gripperd.errors import ConfigError
from gripperd.reference import render_config
from gripperd.schema import GripperdConfig, load_config_text
from tests.daemon_harness import run_gripperd

ROOT = Path(__file__).resolve().parent.parent


def _numeric(tp: Any) -> bool:
    """Whether a key's type holds numbers (directly, in a list, or optionally)."""
    if tp in (int, float):
        return True
    return any(_numeric(a) for a in get_args(tp) if a is not type(None))


def _keys(cls: Any, path: str = "") -> Iterator[tuple[str, Any, dataclasses.Field[Any]]]:
    """Every key of the schema: ``(path, type, field)``, lists of sections included."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key, tp = f"{path}{f.name}", hints[f.name]
        if f.metadata.get("section"):
            yield from _keys(tp, key + ".")
            continue
        yield key, tp, f
        item = get_args(tp)[0] if get_origin(tp) in (tuple, list) else None
        if item is not None and dataclasses.is_dataclass(item):
            yield from _keys(item, key + "[].")


def test_the_walk_sees_the_whole_schema() -> None:
    keys = {k for k, _, _ in _keys(GripperdConfig)}
    assert {"supervisor.max_coil_on_s", "hal.sim.faults[].duration_s", "hal.can.bitrate"} <= keys
    assert len(keys) > 80


def test_every_numeric_key_has_a_lower_and_an_upper_bound() -> None:
    missing = []
    for key, tp, f in _keys(GripperdConfig):
        if not _numeric(tp):
            continue
        meta = f.metadata
        lower = meta.get("gt") is not None or meta.get("ge") is not None
        upper = meta.get("lt") is not None or meta.get("le") is not None
        if not (lower and upper):
            missing.append(key)
    assert missing == [], f"numeric keys without both bounds: {missing}"


def test_every_list_of_any_length_is_bounded() -> None:
    unbounded = [
        key
        for key, tp, f in _keys(GripperdConfig)
        if any(get_origin(a) in (tuple, list) for a in (tp, *get_args(tp)))
        and f.metadata.get("length") is None
        and f.metadata.get("max_length") is None
    ]
    assert unbounded == []


def _nested(key: str, value_text: str) -> str:
    parts = key.split(".")
    lines = [f"{'  ' * i}{p}:" for i, p in enumerate(parts[:-1])]
    lines.append(f"{'  ' * (len(parts) - 1)}{parts[-1]}: {value_text}")
    return "\n".join(lines) + "\n"


def _rows() -> list[tuple[str, str, str]]:
    """``(key, default, bounds)`` of every key row of config/README.md."""
    rows = []
    for line in render_config().splitlines():
        m = re.match(r"^\| `([^`]+)` \| [^|]*(?:\\\|[^|]*)* \| `(.*)` \| [^|]* \| ([^|]*) \|", line)
        if m and "[]" not in m.group(1):
            rows.append((m.group(1), m.group(2), m.group(3).strip()))
    return rows


@pytest.mark.slow
def test_the_reference_shows_defaults_the_loader_reads_back() -> None:
    """config/README.md showed `2e+06`, which the loader then refused."""
    rows = _rows()
    assert len(rows) > 80
    defaults = GripperdConfig()
    for key, default, _ in rows:
        cfg = load_config_text(_nested(key, default), "README.md")
        assert cfg == defaults, f"{key}: the reference's default `{default}` reads differently"


def _messages(text: str) -> list[str]:
    try:
        load_config_text(text, "t.yaml")
    except ConfigError as exc:
        return [p.message for p in exc.problems]
    return []


@pytest.mark.slow
def test_the_reference_shows_bounds_the_loader_reads_back() -> None:
    """A bound as printed is accepted as the key's value (the limit is inclusive) or is
    just past what is accepted (exclusive)."""
    checked = 0
    for key, _, bounds in _rows():
        for part in filter(None, (b.strip() for b in bounds.split(","))):
            sign, _, number = part.partition(" ")
            if sign not in (">", ">=", "<", "<=") or key.endswith("]"):
                continue
            if key in (
                "hal.sim.initial_pose_deg",
                "hal.sim.coil_gain_errors",
                "realtime.cpu_affinity",
            ):
                continue  # list keys: their bounds apply to each entry
            text = _nested(key, number)
            if sign in (">=", "<="):  # a rule between keys may refuse it, not the bound
                refusals = [m for m in _messages(text) if m.startswith("must be")]
                assert refusals == [], (key, number, refusals)
            else:
                with pytest.raises(ConfigError, match=re.escape(f"{key}: must be {part}")):
                    load_config_text(text, "t.yaml")
            checked += 1
    assert checked > 120


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "supervisor:\n  max_coil_on_s: 1e300\n",
            "supervisor.max_coil_on_s: must be <= 5, got 1e300",
        ),
        ("supervisor:\n  stale_ticks: 1e30\n", "supervisor.stale_ticks: must be <= 1000, got 1e30"),
        ("loop:\n  stats_window: 1e12\n", "loop.stats_window: must be <= 65536, got 1e12"),
        (
            "supervisor:\n  max_overruns: 2e9\n",
            "supervisor.max_overruns: must be <= 100000, got 2e9",
        ),
        ("record:\n  max_seconds: 1e12\n", "record.max_seconds: must be <= 3600, got 1e12"),
        ("hal:\n  sim:\n    substeps: 1e8\n", "hal.sim.substeps: must be <= 32, got 1e8"),
    ],
)
def test_the_values_of_the_issue_are_refused(text: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config_text(text, "t.yaml")
    assert [p.message for p in info.value.problems] == [message.split(": ", 1)[1]]
    assert str(info.value).endswith(message)


def test_an_overrun_budget_larger_than_its_window_is_refused() -> None:
    ok = "control:\n  rate_hz: 500\nsupervisor:\n  max_overruns: 50\n  overrun_window_s: 0.1\n"
    assert load_config_text(ok, "t.yaml").supervisor.max_overruns == 50
    with pytest.raises(ConfigError) as info:
        load_config_text(ok.replace("50\n", "51\n"), "t.yaml")
    assert str(info.value) == (
        "t.yaml:4: supervisor.max_overruns: 51 overruns within overrun_window_s 0.1 s can never "
        "happen at 500 Hz (50 ticks in the window): the budget would be off; at most 50, or a "
        "longer window"
    )


def test_a_lost_measurement_is_a_fault_within_a_second() -> None:
    """Stale ticks last a period, or a whole read timeout when nothing arrives."""
    ok = "hal:\n  read_timeout_s: 0.1\nsupervisor:\n  stale_ticks: 10\n"
    assert load_config_text(ok, "t.yaml").supervisor.stale_ticks == 10
    with pytest.raises(ConfigError) as info:
        load_config_text(ok.replace("10\n", "11\n"), "t.yaml")
    assert str(info.value) == (
        "t.yaml:4: supervisor.stale_ticks: 11 ticks of up to 100 ms each (the period or "
        "hal.read_timeout_s, whichever is longer) leave a lost measurement without a fault for "
        "1.1 s; at most 1 s: 10 ticks"
    )


def test_a_recording_s_memory_is_bounded() -> None:
    """rate x max_seconds x RECORD_BYTES_PER_TICK (360) <= 1 GiB."""
    cfg = load_config_text("record:\n  max_seconds: 1491\n", "t.yaml")
    assert cfg.record.max_seconds == 1491
    with pytest.raises(ConfigError) as info:
        load_config_text("record:\n  max_seconds: 1492\n", "t.yaml")
    assert str(info.value) == (
        "t.yaml:2: record.max_seconds: 1492 s at 2000 Hz takes 1024 MiB of memory (360 bytes "
        "per tick); at most 1024 MiB: 1491 s at this rate"
    )
    fast = "control:\n  rate_hz: 20000\nrecord:\n  max_seconds: 150\n"
    with pytest.raises(ConfigError, match="at most 1024 MiB: 149 s at this rate"):
        load_config_text(fast, "t.yaml")


@pytest.mark.process
def test_gripperd_runs_at_the_upper_bounds(tmp_path: Path) -> None:
    """What check-config accepts at its limits runs: the daemon starts, ticks and stops."""
    config = {
        "control": {"rate_hz": 500},
        "loop": {"sleep": "sleep", "stats_window": 65536},
        "supervisor": {"max_overruns": 30000, "overrun_window_s": 60, "max_coil_on_s": 5},
        "record": {"max_seconds": 3600, "directory": str(tmp_path / "rec")},
        "daemon": {"commands_per_tick": 64},
        "hal": {"sim": {"substeps": 32, "dead_time_ticks": 1000}},
        "control_socket": {
            "path": str(tmp_path / "ctl.sock"),
            "group": None,
            "max_clients": 256,
            "max_request_bytes": 65536,
            "max_output_bytes": 1 << 20,
        },
        "log": {"format": "json", "status_interval_s": 0},
    }
    path = tmp_path / "max.yaml"
    path.write_text(yaml.safe_dump(config))
    r = run_gripperd("run", "--config", str(path), "--duration", "0.5")
    assert r.returncode == 0, r.stderr[-3000:]
    events = [json.loads(line) for line in r.stderr.splitlines() if line.startswith("{")]
    assert events[-1]["event"] == "stopped"
    assert events[-1]["coils"] == "off"
    assert events[-1]["ticks"] >= 200  # 0.5 s at 500 Hz, give or take a loaded machine
