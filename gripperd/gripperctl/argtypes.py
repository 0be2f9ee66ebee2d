"""argparse helpers: types checked at the command line (exit code 2), and help text."""

from __future__ import annotations

import argparse
import math
import textwrap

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
