"""The calibration file: what commissioning measured, loaded at start over ``fingers:``.

A YAML file with a ``calibration:`` header (when, the configuration's hash, the layout
it was measured on, each step's summary) and a ``fingers:`` list holding only what was
measured (LVDT offsets, channel maps, coil gains, ...), validated with the bounds of
``fingers:``.  A file measured on another layout (rate, backend, the configuration's
own channel maps) is refused: its maps and offsets describe other channels.
docs/commissioning.md.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Literal

import yaml

from gripperd.config.loader import load_file, load_text
from gripperd.errors import ConfigError, ConfigProblem
from gripperd.fileio import atomic_write
from hal.keys import optional_like, param, section
from hal.model.fingers import FingerSetup
from hal.types import N_FINGERS

MAPS: Final = ("coil_channels", "lvdt_channels", "lvdt_signs")
#: What ``status`` shows of each finger's setup in force: the channel maps, the LVDT
#: calibration and the coil gains (gripperctl calibrate builds on them).
IN_FORCE: Final = (*MAPS, "lvdt_gain", "lvdt_offset_m", "coil_gains")
Step = Literal["zero", "wiring", "identify"]
#: The keys each step may write.
STEP_KEYS: Final = {
    "zero": ("lvdt_offset_m",),
    "wiring": IN_FORCE,  # the maps, and what follows a channel when they change
    "identify": ("coil_gains", "bending_stiffness_nm_per_rad", "damping_nms_per_rad"),
}
#: The keys of ``fingers:`` a calibration may hold: what some step writes.
CALIBRATED: Final = tuple(dict.fromkeys(k for keys in STEP_KEYS.values() for k in keys))
#: The longest list a calibrated value holds (one number per bellow).
_MAX_VALUES = 3


def _measured(name: str) -> Any:
    return optional_like(FingerSetup, name, doc=f"fingers[f].{name} as measured (null: not)")


@dataclass(frozen=True, slots=True)
class CalibratedFinger:
    """What commissioning measured of one finger (null: not measured, the config's holds)."""

    lvdt_offset_m: tuple[float, float, float] | None = _measured("lvdt_offset_m")
    lvdt_gain: tuple[float, float, float] | None = _measured("lvdt_gain")
    lvdt_channels: tuple[int, int, int] | None = _measured("lvdt_channels")
    lvdt_signs: tuple[int, int, int] | None = _measured("lvdt_signs")
    coil_channels: tuple[int, int, int] | None = _measured("coil_channels")
    coil_gains: tuple[float, float, float] | None = _measured("coil_gains")
    bending_stiffness_nm_per_rad: float | None = _measured("bending_stiffness_nm_per_rad")
    damping_nms_per_rad: float | None = _measured("damping_nms_per_rad")

    def over(self, setup: FingerSetup) -> FingerSetup:
        """``setup`` with what was measured."""
        given = {k: v for k in CALIBRATED if (v := getattr(self, k)) is not None}
        return dataclasses.replace(setup, **given) if given else setup


@dataclass(frozen=True, slots=True)
class Layout:
    """What a calibration was measured on: it holds on that layout only."""

    rate_hz: float = param(0.0, doc="control.rate_hz", unit="Hz", ge=0, le=20000)
    backend: str = param("", doc="hal.backend")
    coil_channels: tuple[tuple[int, ...], ...] = param(
        (), doc="The configuration's fingers[f].coil_channels", ge=1, le=3, max_length=3
    )
    lvdt_channels: tuple[tuple[int, ...], ...] = param(
        (), doc="The configuration's fingers[f].lvdt_channels", ge=1, le=3, max_length=3
    )
    lvdt_signs: tuple[tuple[int, ...], ...] = param(
        (), doc="The configuration's fingers[f].lvdt_signs", ge=-1, le=1, max_length=3
    )


@dataclass(frozen=True, slots=True)
class StepRecord:
    """One step of commissioning, as it was written."""

    step: Step = param("zero", doc="zero, wiring or identify")
    written_utc: str = param("", doc="When (ISO 8601, UTC)")
    summary: str = param("", doc="What it measured, in one line")


@dataclass(frozen=True, slots=True)
class Header:
    """The calibration file's ``calibration:`` section."""

    written_utc: str = param("", doc="When the file was last written (ISO 8601, UTC)")
    config_sha256: str = param("", doc="SHA-256 of the configuration it was measured with")
    layout: Layout = section(Layout, doc="The layout it was measured on")
    steps: tuple[StepRecord, ...] = param((), doc="Each step written, last first", max_length=16)

    def validate(self) -> list[tuple[str, str]]:
        if not (self.layout.rate_hz > 0 and self.layout.backend and self.written_utc):
            return [
                (
                    "layout",
                    "missing (rate_hz, backend, the maps) or no written_utc: this file was "
                    "not written by gripperd; move it away and calibrate again",
                )
            ]
        return []


@dataclass(frozen=True, slots=True)
class CalibrationFile:
    """The whole calibration file."""

    calibration: Header = section(Header, doc="When, on what, which steps")
    fingers: tuple[CalibratedFinger, ...] = param(
        (), doc="What was measured, per finger", max_length=N_FINGERS
    )

    def finger(self, f: int) -> CalibratedFinger:
        return self.fingers[f] if f < len(self.fingers) else CalibratedFinger()

    def over(self, setups: Sequence[FingerSetup]) -> tuple[FingerSetup, ...]:
        """``setups`` (the configuration's ``fingers:``, padded) with what was measured."""
        return tuple(self.finger(f).over(s) for f, s in enumerate(setups))

    def describe(self) -> str:
        """One line for ``status`` and ``check-config``."""
        steps = ", ".join(f"{s.step} {s.written_utc}" for s in self.calibration.steps)
        return f"written {self.calibration.written_utc} ({steps or 'no step'})"


def layout_of(rate_hz: float, backend: str, setups: Sequence[FingerSetup]) -> Layout:
    """The layout of a configuration (its own maps, before any calibration)."""
    return Layout(
        rate_hz=rate_hz,
        backend=backend,
        coil_channels=tuple(s.coil_channels for s in setups),
        lvdt_channels=tuple(s.lvdt_channels for s in setups),
        lvdt_signs=tuple(s.lvdt_signs for s in setups),
    )


def layout_problem(recorded: Layout, current: Layout) -> str | None:
    """Why a calibration measured on ``recorded`` does not hold on ``current``, or None."""
    names = {"rate_hz": "control.rate_hz", "backend": "hal.backend"}
    for f in dataclasses.fields(Layout):
        was, now = getattr(recorded, f.name), getattr(current, f.name)
        if was != now:
            key = names.get(f.name, f"fingers[f].{f.name}")
            return f"it was measured with {key} {_text(was)}, this configuration has {_text(now)}"
    return None


def _text(value: Any) -> str:
    if isinstance(value, tuple):
        return str([list(v) if isinstance(v, tuple) else v for v in value])
    return f"{value:g}" if isinstance(value, float) else str(value)


def read(path: Path) -> CalibrationFile | None:
    """The calibration file at ``path`` (None if there is none), or ``ConfigError``."""
    try:
        if not path.exists():
            return None
    except OSError as exc:  # a directory this user cannot search
        raise ConfigError(
            [ConfigProblem(str(path), None, "", f"cannot read: {exc.strerror or exc}")]
        ) from None
    return load_file(CalibrationFile, path)


def check_layout(cal: CalibrationFile, path: Path, current: Layout) -> None:
    """``ConfigError`` (saying what to do) when ``cal`` was measured on another layout."""
    why = layout_problem(cal.calibration.layout, current)
    if why is not None:
        raise ConfigError(
            [
                ConfigProblem(
                    str(path),
                    None,
                    "",
                    f"calibration refused: {why}; recalibrate on this layout (move the file "
                    f"away first: mv {path} {path}.old) or set calibration.load: false",
                )
            ]
        )


def utc_now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def updated(
    cal: CalibrationFile | None,
    step: Step,
    measured: Sequence[dict[str, Any] | None],
    summary: str,
    *,
    layout: Layout,
    config_sha256: str,
    now_utc: str,
) -> CalibrationFile:
    """``cal`` (or a new file) with one step's measurements merged in, per finger and key.

    ``measured[f]`` holds only keys of ``CALIBRATED``; its values are checked with the
    bounds of ``fingers:`` by loading the result (``text`` then ``parse``).
    """
    fingers = []
    for f in range(N_FINGERS):
        old = dataclasses.asdict(cal.finger(f)) if cal is not None else {}
        new = measured[f] if f < len(measured) else None
        merged = {k: old.get(k) for k in CALIBRATED}
        for key, value in (new or {}).items():
            if key not in STEP_KEYS[step]:
                allowed = ", ".join(STEP_KEYS[step])
                raise ValueError(f"fingers[{f}]: step {step} writes {allowed}, not {key!r}")
            if not _plain_value(value):
                raise ValueError(f"fingers[{f}].{key}: a number or a list of up to 3 numbers")
            merged[key] = value
        fingers.append({k: _plain(v) for k, v in merged.items() if v is not None})
    steps = [{"step": step, "written_utc": now_utc, "summary": summary}]
    if cal is not None:
        steps += [dataclasses.asdict(s) for s in cal.calibration.steps if s.step != step]
    data = {
        "calibration": {
            "written_utc": now_utc,
            "config_sha256": config_sha256,
            "layout": _plain(dataclasses.asdict(layout)),
            "steps": steps[:16],
        },
        "fingers": fingers,
    }
    return parse(text(data), "<calibration>")


def _plain_value(value: Any) -> bool:
    """A number, or a list of at most three numbers: what a calibrated key holds."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return True
    return (
        isinstance(value, list)
        and len(value) <= _MAX_VALUES
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    )


def _plain(value: Any) -> Any:
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def text(data: dict[str, Any]) -> str:
    """The file's text for ``data`` (the header comment, then YAML)."""
    head = (
        "# gripperd calibration: written by `gripperctl calibrate` (docs/commissioning.md),\n"
        "# loaded by gripperd at start over the configuration's fingers: section.\n"
    )
    return head + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=96)


def parse(content: str, source: str) -> CalibrationFile:
    return load_text(CalibrationFile, content, source)


def to_text(cal: CalibrationFile) -> str:
    data = _plain(dataclasses.asdict(cal))
    data["fingers"] = [{k: v for k, v in f.items() if v is not None} for f in data["fingers"]]
    return text(data)


def write(path: Path, cal: CalibrationFile, *, mode: int = 0o644) -> None:
    """Write ``cal`` to ``path`` atomically (whole or not at all)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, to_text(cal).encode(), mode=mode)
