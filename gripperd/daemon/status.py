"""The ``status`` reply, built by the control process from what the loop published.

The loop publishes plain numbers (``gripperd.daemon.shared``); this turns them into the
reply of docs/control-protocol.md: degrees, phi only where it is defined
(``gripperd.display``), ``null`` for what is not known, and the loop's figures with their
percentiles computed here, never in the loop.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import Any, Final

from gripperd.daemon import shared as sh
from gripperd.daemon.service import FAULTS, cause_names
from gripperd.daemon.states import STATES, DaemonState
from gripperd.display import plane_deg, polar_deg
from gripperd.loop.stats import shared_max_s, shared_summary
from hal.model.kinematics import angle_between_tips
from hal.types import N_FINGERS

FIGURES_MAX_AGE_S: Final = 0.25
"""How old the percentiles in a reply may be [s] (counters are always fresh)."""


def known(value: float) -> float | None:
    """JSON has no NaN: a value that is not known is null."""
    return value if math.isfinite(value) else None


def rounded(figures: dict[str, float]) -> dict[str, float | int | None]:
    """Loop figures for a log line or a reply: counts as integers, times to 0.1 us;
    null when not known yet."""
    return {
        k: (int(v) if k in ("ticks", "overruns", "skipped") else round(v, 1))
        if math.isfinite(v)
        else None
        for k, v in figures.items()
    }


class StatusBuilder:
    """Builds ``status`` replies from a ``SharedRegion`` (the control process)."""

    def __init__(
        self,
        shared: sh.SharedRegion,
        *,
        backend: str,
        hot_path: str,
        rate_hz: float,
        settled_tolerance_deg: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._shared = shared
        self._backend = backend
        self._hot_path = hot_path
        self._rate_hz = rate_hz
        self._settled = settled_tolerance_deg
        self._clock = clock
        self._figures: dict[str, float] = {}
        self._figures_at = -math.inf

    def state(self) -> DaemonState:
        """The state as last published (no lock: one float)."""
        return STATES[int(self._shared.status[sh.STATE])]

    def percentiles(self) -> dict[str, float]:
        """Lateness and compute p50/p99 [us] of the loop's window (a sort: cached for a
        while), and their all-time max [us] (always fresh: a stall shows at once)."""
        now = self._clock()
        if now - self._figures_at > FIGURES_MAX_AGE_S:
            lateness = shared_summary(self._shared.lateness)
            compute = shared_summary(self._shared.compute)
            self._figures = {
                "lateness_p50_us": lateness["p50_us"],
                "lateness_p99_us": lateness["p99_us"],
                "compute_p50_us": compute["p50_us"],
                "compute_p99_us": compute["p99_us"],
            }
            self._figures_at = now
        return {
            **self._figures,
            "lateness_max_us": shared_max_s(self._shared.lateness) * 1e6,
            "compute_max_us": shared_max_s(self._shared.compute) * 1e6,
        }

    def loop_figures(self, values: list[float]) -> dict[str, float | int | None]:
        """The ``loop`` object: rate, counters, percentiles, and how old the snapshot is."""
        figures = {
            "rate_hz": self._rate_hz,
            "ticks": values[sh.TICKS],
            "overruns": values[sh.OVERRUNS],
            "skipped": values[sh.SKIPPED],
            **self.percentiles(),
        }
        out = rounded(figures)
        published = values[sh.PUBLISHED_S]
        out["age_s"] = round(self._clock() - published, 3) if published > 0 else None
        return out

    def build(
        self,
        recording: dict[str, Any] | None,
        values: list[float],
        text: str,
        *,
        diagnostics: Mapping[str, Any] | None = None,
    ) -> dict[str, Any]:
        """The whole ``status`` reply, from a snapshot (``SharedRegion.snapshot``) and the
        backend's diagnostics as the loop last sent them."""
        state = STATES[int(values[sh.STATE])]
        fault_index = int(values[sh.FAULT])
        fault = None
        if 0 <= fault_index < len(FAULTS):
            fault = {
                "code": str(FAULTS[fault_index]),
                "message": text,
                "cause_active": values[sh.RESET_BLOCKED] > 0.0,
                "causes": cause_names(values[sh.CAUSES]),
            }
        started = values[sh.STARTED_S]
        return {
            "ok": True,
            "state": str(state),
            "backend": self._backend,
            "hot_path": self._hot_path,
            "uptime_s": round(self._clock() - started, 3) if started > 0 else 0.0,
            "fault": fault,
            "fingers": [self._finger(values, f) for f in range(N_FINGERS)],
            "loop": self.loop_figures(values),
            "recording": recording,
            "diagnostics": dict(diagnostics or {}),
        }

    def _finger(self, values: list[float], f: int) -> dict[str, Any]:
        i = sh.FINGERS + f * sh.FINGER_VALUES
        p1, p2, r1, r2, t1, t2, coil, settled = values[i : i + sh.FINGER_VALUES]
        a, phi = polar_deg(p1, p2)
        ra, rphi = polar_deg(r1, r2)
        ta, tphi = polar_deg(t1, t2)
        x, y = plane_deg(p1, p2)
        rx, ry = plane_deg(r1, r2)
        tx, ty = plane_deg(t1, t2)
        err = math.degrees(angle_between_tips(p1, p2, t1, t2))
        return {
            "finger": f,
            "alpha_deg": known(a),
            "phi_deg": known(phi),
            "ref_alpha_deg": known(ra),
            "ref_phi_deg": known(rphi),
            "target_alpha_deg": known(ta),
            "target_phi_deg": known(tphi),
            "x_deg": known(x),
            "y_deg": known(y),
            "ref_x_deg": known(rx),
            "ref_y_deg": known(ry),
            "target_x_deg": known(tx),
            "target_y_deg": known(ty),
            "error_deg": known(err),
            "coil": int(coil),
            "settled": settled > 0.0 and err < self._settled,
        }
