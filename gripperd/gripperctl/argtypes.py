"""argparse helpers: types checked at the command line (exit code 2), and help text."""

from __future__ import annotations

import argparse
import math
import textwrap
from collections.abc import Callable

from hal.types import N_FINGERS

FINGERS_TEXT = ", ".join(str(i) for i in range(N_FINGERS - 1)) + f" or {N_FINGERS - 1}"


def paragraph(text: str) -> str:
    """``text`` wrapped at 79 columns (the help formatter keeps it as it is)."""
    return textwrap.fill(" ".join(text.split()), width=79)


def finger(text: str) -> int:
    """A finger number, 0 .. N_FINGERS - 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"a finger is a number {FINGERS_TEXT}, not {text!r}"
        ) from None
    if not 0 <= value < N_FINGERS:
        raise argparse.ArgumentTypeError(
            f"finger {value} is out of range: the gripper has fingers {FINGERS_TEXT}"
        )
    return value


def fingers(text: str) -> tuple[int, ...]:
    """A comma-separated list of distinct fingers, ``0,1,2``, in the order given."""
    out = tuple(finger(t.strip()) for t in text.split(",") if t.strip())
    if not out or len(set(out)) != len(out):
        raise argparse.ArgumentTypeError(f"a list of distinct fingers like 0,1,2, got {text!r}")
    return out


def bounded(lo: float, hi: float, what: str) -> Callable[[str], float]:
    """The type of a finite number in ``[lo, hi]`` (``what``: the option, for messages)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what}: a number, not {text!r}") from None
        if not (math.isfinite(value) and lo <= value <= hi):
            raise argparse.ArgumentTypeError(f"{what} must be in [{lo:g}, {hi:g}], got {text}")
        return value

    return parse


def degrees(text: str) -> float:
    """A finite angle in degrees."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"an angle in degrees, not {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"an angle must be finite, not {text!r}")
    return value


def positive_degrees(text: str) -> float:
    """A finite angle > 0 in degrees (a tolerance, a step)."""
    value = degrees(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0 degrees, got {text}")
    return value


def seconds(text: str) -> float:
    """A finite duration > 0 in seconds."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a duration in seconds, not {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a duration > 0 seconds, got {text}")
    return value


def count(text: str) -> int:
    """A whole number >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a whole number, not {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value
