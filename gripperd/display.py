"""How a finger's pose is shown to people: degrees, and phi only where it means something.

The controller works in the tilt vector ``p = sin(alpha) (cos phi, sin phi)`` (SI, smooth
through the straight finger).  People read degrees.  The tilt ``alpha`` is always defined;
its direction ``phi`` is not at the straight finger, and just beside it phi is mostly
sensor noise (a finger held within 0.3 deg of the centre wanders over hundreds of degrees
of phi).  So phi is shown only from ``PHI_MIN_ALPHA_DEG`` up (below it: not a number,
``null`` in JSON, empty in CSV), and the tilt plane ``x = alpha cos phi``,
``y = alpha sin phi`` [deg], continuous everywhere, is shown beside it
(docs/control-protocol.md).  Of a backend's diagnostics, people see what says something
(``notable``).  numpy-free: gripperctl imports it at every start.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Final

PHI_MIN_ALPHA_DEG: Final = 1.0
"""Below this tilt [deg] the direction phi is not shown (not a number)."""

NAN: Final = math.nan


def alpha_deg(p1: float, p2: float) -> float:
    """The tilt [deg] of a tilt vector: NaN if unknown, 90 at most."""
    r = math.hypot(p1, p2)
    if math.isnan(r):  # min(1.0, nan) would be 1.0: a tilt of 90 deg
        return NAN
    return math.degrees(math.asin(r)) if r < 1.0 else 90.0


def polar_deg(p1: float, p2: float) -> tuple[float, float]:
    """``(alpha, phi)`` [deg], phi in (-180, 180]; phi is NaN below ``PHI_MIN_ALPHA_DEG``."""
    alpha = alpha_deg(p1, p2)
    if not alpha >= PHI_MIN_ALPHA_DEG:  # also NaN
        return (alpha, NAN)
    phi = math.degrees(math.atan2(p2, p1))
    return (alpha, phi + 360.0 if phi <= -180.0 else phi)


def plane_deg(p1: float, p2: float) -> tuple[float, float]:
    """``(x, y) = alpha (cos phi, sin phi)`` [deg]: the tilt plane, continuous at the centre."""
    r = math.hypot(p1, p2)
    if r == 0.0:
        return (0.0, 0.0)
    alpha = alpha_deg(p1, p2)
    return (alpha * p1 / r, alpha * p2 / r)


def notable(diagnostics: Mapping[str, object]) -> dict[str, object]:
    """A backend's diagnostics without what says nothing: zero counts, false flags and
    empty texts (states always stay: ``bus_state``, ``node_fault none``)."""
    return {k: v for k, v in diagnostics.items() if v}


def polar_of_xy(x_deg: float, y_deg: float) -> tuple[float, float]:
    """``(alpha, phi)`` [deg] of a tilt-plane point: where a jog to it goes (phi 0 at 0)."""
    alpha = math.hypot(x_deg, y_deg)
    return alpha, math.degrees(math.atan2(y_deg, x_deg)) if alpha > 0.0 else 0.0
