"""What ``gripperd identify`` prints and writes: the table, the configuration fragment
(``identified.yaml``), every figure as JSON (``identify.json``) and the plot of measured
against fitted tilt (``fit.png``, with the plot extra).  docs/identify.md says how to
read them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gripperd.identify.fit import Estimate, FingerResult, Identification
from gripperd.identify.model import Array
from gripperd.plot import png, pyplot
from gripperd.poses import plane_deg


def _g(x: float) -> str:
    """A figure as YAML/JSON-friendly text with 6 significant digits."""
    return f"{x:.6g}"


def _sigma_text(e: Estimate) -> str:
    if not e.fitted:
        return "not fitted"
    return "undetermined" if not math.isfinite(e.sigma) else f"{e.sigma:.2g}"


def finger_table(result: FingerResult) -> str:
    """The lines for one finger: a head line, then one line per figure."""
    fit = result.fit
    verdict = "trustworthy" if result.trustworthy else "NOT TRUSTWORTHY"
    pulses = "/".join(str(n) for n in result.pulses)
    lines = [
        f"finger {result.finger}: {pulses} pulses of coils 1/2/3; residual "
        f"{fit.residual_counts:.3g} counts RMS ({fit.residual_deg:.2g} deg of tilt) for an "
        f"LVDT noise of {result.noise_counts:.3g} counts: {verdict}",
        f"  {'figure':<30} {'value':>11} {'1-sigma':>12} {'configured':>11} {'ratio':>7}",
    ]
    for e in fit.estimates:
        ratio = f"{e.value / e.configured:.3f}" if e.configured else "-"
        lines.append(
            f"  {e.name:<30} {_g(e.value):>11} {_sigma_text(e):>12} {_g(e.configured):>11} "
            f"{ratio:>7}"
        )
    lines += [f"  warning: {w}" for w in result.warnings]
    return "\n".join(lines)


def summary_text(ident: Identification) -> str:
    """The whole table: every finger, then the figures they share."""
    parts = [finger_table(f) for f in ident.fingers]
    profile = ", ".join(f"{n}: {c:.0f}" for n, c in ident.chi2_by_dead_time.items())
    lag = ident.actuator_lag_s
    parts.append(
        f"dead time: {ident.dead_time_ticks} tick(s) = "
        f"{1e3 * ident.dead_time_ticks * ident.period_s:.3g} ms "
        f"(chi-square by dead time: {profile})\n"
        f"actuator lag: {1e3 * lag:.4g} ms +- {1e3 * ident.actuator_lag_sigma_s:.2g} ms "
        "(the fingers' weighted mean)" + "".join(f"\n  warning: {w}" for w in ident.warnings)
    )
    return "\n\n".join(parts)


def fragment_yaml(ident: Identification, header: list[str], fingers_total: int = 3) -> str:
    """``identified.yaml``: the per-finger figures under ``fingers:`` (a finger not
    identified is ``{}``, the defaults), the actuator's under ``hal.sim``."""
    lines = [f"# {h}" if h else "#" for h in header]
    by_finger = {f.finger: f for f in ident.fingers}
    lines.append("fingers:")
    for i in range(fingers_total):
        r = by_finger.get(i)
        if r is None:
            lines.append(f"  - {{}}  # finger {i}: not identified")
            continue
        fig = r.fit.figures()
        gains = ", ".join(_g(g) for g in fig.coil_gains)
        note = "" if r.trustworthy else "  # NOT TRUSTWORTHY: see identify.json"
        lines.append(
            f"  - {{bending_stiffness_nm_per_rad: {_g(fig.bending_stiffness_nm_per_rad)}, "
            f"damping_nms_per_rad: {_g(fig.damping_nms_per_rad)}, "
            f"coil_gains: [{gains}]}}{note}"
        )
    lines += [
        "hal:",
        "  sim:",
        f"    actuator_lag_s: {_g(ident.actuator_lag_s)}",
        f"    dead_time_ticks: {ident.dead_time_ticks}",
    ]
    return "\n".join(lines) + "\n"


def _estimate_dict(e: Estimate) -> dict[str, Any]:
    return {
        "value": e.value,
        "sigma": e.sigma if math.isfinite(e.sigma) else None,
        "configured": e.configured,
        "unit": e.unit,
        "fitted": e.fitted,
    }


def as_json(ident: Identification, context: dict[str, Any]) -> dict[str, Any]:
    """Every figure, its 1-sigma and the checks, with ``context`` (recording, date...)."""
    fingers = []
    for r in ident.fingers:
        fit = r.fit
        fingers.append(
            {
                "finger": r.finger,
                "trustworthy": r.trustworthy,
                "warnings": r.warnings,
                "pulses": list(r.pulses),
                "figures": {e.name: _estimate_dict(e) for e in fit.estimates},
                "dead_time_ticks": fit.dead_time_ticks,
                "own_best_dead_time_ticks": r.best_dead_time_ticks,
                "chi2_by_dead_time": {str(n): c for n, c in r.chi2_by_dead_time.items()},
                "residual_counts_rms": fit.residual_counts,
                "residual_deg_rms": fit.residual_deg,
                "noise_counts_rms": r.noise_counts,
                "residual_over_noise": r.residual_ratio,
                "lvdt_zero_m": list(r.offsets_m),
                "model_evaluations": fit.evaluations,
            }
        )
    return {
        **context,
        "trustworthy": ident.trustworthy,
        "warnings": ident.warnings,
        "force_level": ident.force_level,
        "period_s": ident.period_s,
        "dead_time_ticks": ident.dead_time_ticks,
        "chi2_by_dead_time": {str(n): c for n, c in ident.chi2_by_dead_time.items()},
        "actuator_lag_s": {"value": ident.actuator_lag_s, "sigma": ident.actuator_lag_sigma_s},
        "fingers": fingers,
    }


def fit_png(ident: Identification, title: str = "") -> bytes:
    """Per finger, measured and fitted tilt x/y [deg] against time, and the difference;
    ``PlotUnavailableError`` without matplotlib."""
    plt = pyplot()
    rows = len(ident.fingers)
    fig, axes = plt.subplots(rows, 2, figsize=(15, 3.2 * rows), squeeze=False)
    try:
        for row, r in enumerate(ident.fingers):
            ax, ax_err = axes[row]
            measured = _xy_deg(*r.measured_tilt)
            fitted = _xy_deg(*r.fitted_tilt)
            t = np.arange(len(measured[0])) * ident.period_s
            for name, q, p, colour in zip("xy", measured, fitted, ("C0", "C1"), strict=True):
                ax.plot(t, q, ".", ms=1.5, color=colour, label=f"{name} measured")
                ax.plot(t, p, "-", lw=0.8, color="k", alpha=0.7)
                ax_err.plot(t, q - p, lw=0.5, color=colour, label=name)
            ax.plot([], [], "-", color="k", label="fitted")
            ax.set_ylabel(f"finger {r.finger}: tilt [deg]")
            ax.legend(loc="upper right", fontsize=7)
            ax_err.set_ylabel("measured - fitted [deg]")
            ax_err.legend(loc="upper right", fontsize=7)
        for ax in axes[-1]:
            ax.set_xlabel("t [s]")
        if title:
            fig.suptitle(title)
        fig.tight_layout()
    except BaseException:
        plt.close(fig)
        raise
    return png(fig, dpi=90)


def _xy_deg(p1: Array, p2: Array) -> tuple[Array, Array]:
    """Tilt vectors as the tilt plane's x, y [deg] (gripperd.poses)."""
    return plane_deg(np.stack([p1, p2], axis=-1))
