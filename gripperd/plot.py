"""Figures of a trace or a recording, per finger (needs the ``plot`` extra: matplotlib).

One row of five panels per finger (docs/gripperctl.md, ``plot``), from the columns of a
recording (docs/control-protocol.md) or of a simulation trace (docs/scenario-format.md);
``gripperctl plot`` and ``gripperd simulate`` both draw with ``figure_png``.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from gripperd.display import PHI_MIN_ALPHA_DEG
from gripperd.errors import GripperdError
from gripperd.fileio import atomic_write, umask_mode

Array = NDArray[np.float64]
Columns = dict[str, Array]

DUTY_WINDOW_S: Final = 0.01
"""The window of the coil-duty panel [s]."""
POSES: Final = (("", "", "-", 1.2), ("_ref", " ref", "--", 1.0), ("_target", " target", ":", 1.2))
"""Column suffix, legend suffix, line style and width of the pose, reference and target."""


class PlotUnavailableError(GripperdError, RuntimeError):
    """matplotlib is not installed."""


def read_trace(path: Path) -> Columns:
    """A ``trace.csv`` (or a recording) as columns by name; an empty field is NaN."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    names = data.dtype.names or ()
    return {name: np.asarray(data[name], dtype=float) for name in names}


def defined_phi_deg(alpha_deg: Array, phi_deg: Array) -> Array:
    """phi where alpha >= ``PHI_MIN_ALPHA_DEG``, NaN elsewhere (also in older files)."""
    with np.errstate(invalid="ignore"):
        out: Array = np.where(alpha_deg >= PHI_MIN_ALPHA_DEG, phi_deg, np.nan)
    return out


def unwrap_segments_deg(phi_deg: Array, near_deg: Array | None = None) -> Array:
    """phi without +-180 deg jumps within each run of numbers; NaN stays NaN.

    A turn through +-180 deg is not a jump of the finger, but across a gap (the finger
    passed near the centre) nothing connects one direction to the next: each run starts
    again in (-180, 180], or, with ``near_deg`` (the target's phi, as drawn), on the turn
    nearest to it where that is a number, so that -179 and 180 are drawn together.
    """
    phi = np.asarray(phi_deg, dtype=float)
    ok = np.isfinite(phi)
    if not ok.any():
        return np.full_like(phi, np.nan)
    d = np.diff(np.where(ok, phi, 0.0))
    corr = np.where(ok[1:] & ok[:-1], -360.0 * np.round(d / 360.0), 0.0)
    c = np.concatenate([[0.0], np.cumsum(corr)])
    start = ok & ~np.concatenate([[False], ok[:-1]])
    starts = np.flatnonzero(start)
    seg = np.maximum(np.cumsum(start) - 1, 0)
    shift = -c[starts]
    if near_deg is not None:
        near = np.asarray(near_deg, dtype=float)[starts]
        turns = np.round((near - phi[starts]) / 360.0)
        shift += np.where(np.isfinite(turns), 360.0 * turns, 0.0)
    out: Array = np.where(ok, phi + c + shift[seg], np.nan)
    return out


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the file-only Agg backend, or ``PlotUnavailableError``."""
    try:
        import matplotlib  # noqa: PLC0415 - the optional plot extra

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # noqa: PLC0415
    except ImportError as exc:
        raise PlotUnavailableError("plots need matplotlib: pip install 'gripperd[plot]'") from exc
    return plt


def png(fig: Any, dpi: int) -> bytes:
    """``fig`` as PNG bytes; the figure is closed."""
    plt = pyplot()
    try:
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
    finally:
        plt.close(fig)
    return buf.getvalue()


def figure(columns: Columns, fingers: list[int], title: str = "") -> Any:
    """The matplotlib figure of ``fingers`` (close it with ``matplotlib.pyplot.close``).

    Its axes are five per finger, in the order of this module's docstring.  Raises
    ``PlotUnavailableError`` without matplotlib.
    """
    plt = pyplot()
    fig, axes = plt.subplots(len(fingers), 5, figsize=(21, 3.4 * len(fingers)), squeeze=False)
    try:
        for row, finger in enumerate(fingers):
            sel = columns["finger"] == finger
            _finger_row(axes[row], finger, {k: v[sel] for k, v in columns.items()})
        if title:
            fig.suptitle(title)
        fig.tight_layout()
    except BaseException:
        plt.close(fig)
        raise
    return fig


def figure_png(columns: Columns, fingers: list[int], title: str = "", dpi: int = 80) -> bytes:
    """``figure`` as PNG bytes."""
    return png(figure(columns, fingers, title), dpi)


def plot_trace(columns: Columns, out: Path, title: str = "") -> None:
    """Write the figure of every finger in ``columns`` to ``out`` (atomically)."""
    fingers = sorted({int(f) for f in columns["finger"]})
    atomic_write(out, figure_png(columns, fingers, title, dpi=90), mode=umask_mode())


def _finger_row(axes: Any, finger: int, c: Columns) -> None:
    ax_a, ax_xy, ax_f, ax_c, ax_p = axes
    t = c["t_s"]
    near = unwrap_segments_deg(defined_phi_deg(c["alpha_target_deg"], c["phi_target_deg"]))
    for suffix, label, style, width in POSES:
        steps = "steps-post" if suffix == "_target" else "default"
        ax_a.plot(
            t, c[f"alpha{suffix}_deg"], style, lw=width, drawstyle=steps, label=f"alpha{label}"
        )
        for axis, colour in (("x", "C0"), ("y", "C1")):
            ax_xy.plot(
                t,
                c[f"{axis}{suffix}_deg"],
                style,
                color=colour,
                lw=width,
                drawstyle=steps,
                label=f"{axis}{label}",
            )
        phi = defined_phi_deg(c[f"alpha{suffix}_deg"], c[f"phi{suffix}_deg"])
        ax_f.plot(
            t, unwrap_segments_deg(phi, near), style, lw=width, drawstyle=steps, label=f"phi{label}"
        )
    ax_a.set_ylabel(f"finger {finger}\nalpha [deg]")
    ax_xy.set_ylabel("tilt plane x, y [deg]")
    ax_f.set_ylabel(f"phi [deg] (where alpha >= {PHI_MIN_ALPHA_DEG:g})")
    if not np.any(c["alpha_deg"] >= PHI_MIN_ALPHA_DEG):
        ax_f.text(
            0.5,
            0.5,
            f"alpha < {PHI_MIN_ALPHA_DEG:g} deg throughout:\nphi is not defined",
            ha="center",
            va="center",
            transform=ax_f.transAxes,
        )
    _coil_panel(ax_c, t, c["coil"], c.get("state"))
    targets = np.unique(
        np.round(np.column_stack([c["x_target_deg"], c["y_target_deg"]]), 3), axis=0
    )
    ax_p.plot(c["x_deg"], c["y_deg"], lw=1.2, label="tip")
    ax_p.plot(c["x_ref_deg"], c["y_ref_deg"], "--", lw=1.0, label="ref")
    ax_p.plot(targets[:, 0], targets[:, 1], "x", ms=8, label="targets")
    ax_p.plot(c["x_deg"][:1], c["y_deg"][:1], "o", ms=5, label="start")
    ax_p.set_aspect("equal", adjustable="datalim")
    ax_p.set_xlabel("x = alpha cos phi [deg]")
    ax_p.set_ylabel("y = alpha sin phi [deg]")
    for ax in (ax_a, ax_xy, ax_f, ax_c):
        ax.set_xlabel("t [s]")
        if len(t) > 1:
            ax.set_xlim(float(t[0]), float(t[-1]))
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7)


def _coil_panel(ax: Any, t: Array, coil: Array, state: Array | None) -> None:
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    window = max(1, min(len(t), round(DUTY_WINDOW_S / max(1e-9, dt))))  # "same": <= len(t)
    kernel = np.ones(window) / window
    for i in (1, 2, 3):
        duty = np.convolve((coil == i).astype(float), kernel, mode="same")
        ax.plot(t, duty, lw=0.8, label=f"coil {i}")
    if state is not None:
        disabled = np.asarray(state) < 0.5
        if disabled.any():
            ax.fill_between(t, 0, 1, where=disabled, color="0.85", step="post", label="not enabled")
    ax.set_ylabel(f"coil duty ({DUTY_WINDOW_S * 1e3:g} ms)")
    ax.set_ylim(-0.05, 1.05)
