"""``gripperctl plot FILE.csv -o FILE.png``: a recording as figures (the ``plot`` extra).

One row of four panels per finger: alpha and phi against their reference and target over
time (the step response of the paper's Fig. 6-7), the activity of the three coils (share
of the ticks each fired in a 10 ms window, with the disabled stretches shaded), and the tip
path in the tilt plane (x = alpha cos phi, y = alpha sin phi).  Angles in degrees, time in
seconds from the start of the recording.
"""

from __future__ import annotations

import argparse
import io
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from gripperd.ctl import argtypes
from gripperd.ctl.context import Context
from gripperd.ctl.errors import EXIT_OK, UsageError
from gripperd.daemon.record_format import RECORD_COLUMNS
from gripperd.fileio import atomic_write, umask_mode

COLUMNS: Final = RECORD_COLUMNS
"""The recording's columns (docs/control-protocol.md, ``record``)."""
DUTY_WINDOW_S: Final = 0.01

if TYPE_CHECKING:  # numpy is imported when a plot is made, not at every gripperctl start
    import numpy as np
    from numpy.typing import NDArray

    Columns = dict[str, NDArray[np.float64]]


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "plot",
        help="plot a recording: step response, coil activity, tip path (needs matplotlib)",
        description=argtypes.paragraph(
            "Plot a recording made by `gripperctl record`: per finger, alpha and phi "
            "against their reference and target over time (the step response, like the "
            "paper's Fig. 6-7), the coil activity, and the tip path in the tilt plane.  Needs "
            "matplotlib: pip install 'gripperd[plot]'.  Works without a daemon."
        ),
        epilog="examples:\n"
        "  gripperctl plot step.csv -o step.png\n"
        "  gripperctl plot step.csv -o finger1.png --finger 1 --title 'tank test 3'",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", metavar="FILE.csv", help="a recording (gripperctl record)")
    p.add_argument("-o", "--output", required=True, metavar="FILE.png", help="the image to write")
    p.add_argument(
        "--finger",
        type=int,
        action="append",
        default=None,
        help="plot only this finger (repeatable; default: every finger in the file)",
    )
    p.add_argument("--title", default=None, help="figure title (default: the file name)")
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace, ctx: Context) -> int:
    source, out = Path(args.file), Path(args.output)
    if not out.parent.is_dir():
        raise UsageError(f"cannot write {out}: the directory {out.parent} does not exist")
    columns = read_recording(source)
    fingers = sorted({int(f) for f in columns["finger"]})
    if args.finger:
        missing = sorted(set(args.finger) - set(fingers))
        if missing:
            raise UsageError(f"{source} has no finger {missing[0]} (it has {fingers})")
        fingers = sorted(set(args.finger))
    png = render_png(columns, fingers, args.title if args.title is not None else source.name)
    write_atomic(out, png)
    ctx.print(f"wrote {out} ({len(fingers)} finger(s), {_duration(columns):.3g} s)")
    return EXIT_OK


def read_recording(path: Path) -> Columns:
    """A recording's columns by name; ``UsageError`` for a file that is not one."""
    import numpy as np  # noqa: PLC0415

    try:
        with path.open(encoding="utf-8") as fh:
            header = fh.readline().strip()
            names = [n.strip() for n in header.split(",")] if header else []
            missing = [c for c in COLUMNS if c not in names]
            if missing:
                raise UsageError(
                    f"{path} is not a gripperd recording: no column(s) {', '.join(missing)} "
                    f"(the header is {header[:100]!r})"
                )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
                data = np.loadtxt(fh, delimiter=",", ndmin=2, dtype=float)
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror or exc}") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path}: not a CSV of numbers: {exc}") from None
    if data.size == 0:
        raise UsageError(f"{path} has no rows")
    if data.shape[1] != len(names):
        raise UsageError(f"{path}: {data.shape[1]} values per row for {len(names)} columns")
    return {name: np.asarray(data[:, i], dtype=float) for i, name in enumerate(names)}


def _duration(columns: Columns) -> float:
    t = columns["t_s"]
    return float(t.max() - t.min()) if len(t) else 0.0


def render_png(columns: Columns, fingers: list[int], title: str) -> bytes:
    """The figure as PNG bytes; ``UsageError`` without matplotlib."""

    try:
        import matplotlib  # noqa: PLC0415 - the optional plot extra

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # noqa: PLC0415
    except ImportError:
        raise UsageError(
            "plot needs matplotlib, which is not installed: pip install 'gripperd[plot]'"
        ) from None
    fig, axes = plt.subplots(len(fingers), 4, figsize=(17, 3.4 * len(fingers)), squeeze=False)
    try:
        for row, finger in enumerate(fingers):
            sel = columns["finger"] == finger
            _finger_row(axes[row], finger, {k: v[sel] for k, v in columns.items()})
        if title:
            fig.suptitle(title)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=80)
    finally:
        plt.close(fig)
    return buf.getvalue()


def _finger_row(axes: Any, finger: int, c: Columns) -> None:
    import numpy as np  # noqa: PLC0415

    ax_a, ax_f, ax_c, ax_p = axes
    t = c["t_s"]
    ax_a.plot(t, c["alpha_deg"], lw=1.2, label="alpha")
    ax_a.plot(t, c["alpha_ref_deg"], "--", lw=1.0, label="alpha ref")
    ax_a.plot(t, c["alpha_target_deg"], ":", lw=1.2, drawstyle="steps-post", label="target")
    ax_a.set_ylabel(f"finger {finger}\nalpha [deg]")
    # phi unwrapped for display: a turn through +-180 deg is not a jump of the finger
    ax_f.plot(t, unwrapped_deg(c["phi_deg"]), lw=1.2, label="phi")
    ax_f.plot(t, unwrapped_deg(c["phi_ref_deg"]), "--", lw=1.0, label="phi ref")
    ax_f.plot(
        t, unwrapped_deg(c["phi_target_deg"]), ":", lw=1.2, drawstyle="steps-post", label="target"
    )
    ax_f.set_ylabel("phi [deg]")
    _coil_panel(ax_c, t, c["coil"], c["state"])
    x, y = tilt_xy(c["alpha_deg"], c["phi_deg"])
    xr, yr = tilt_xy(c["alpha_ref_deg"], c["phi_ref_deg"])
    targets = np.unique(
        np.round(np.column_stack(tilt_xy(c["alpha_target_deg"], c["phi_target_deg"])), 3), axis=0
    )
    xt, yt = targets[:, 0], targets[:, 1]
    ax_p.plot(x, y, lw=1.2, label="tip")
    ax_p.plot(xr, yr, "--", lw=1.0, label="ref")
    ax_p.plot(xt, yt, "x", ms=8, label="targets")
    ax_p.plot(x[:1], y[:1], "o", ms=5, label="start")
    ax_p.set_aspect("equal", adjustable="datalim")
    ax_p.set_xlabel("x = alpha cos phi [deg]")
    ax_p.set_ylabel("y = alpha sin phi [deg]")
    for ax in (ax_a, ax_f, ax_c):
        ax.set_xlabel("t [s]")
    for ax in (ax_a, ax_f, ax_c, ax_p):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7)


def _coil_panel(ax: Any, t: NDArray[np.float64], coil: NDArray[np.float64], state: Any) -> None:
    import numpy as np  # noqa: PLC0415

    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    window = max(1, round(DUTY_WINDOW_S / max(1e-9, dt)))
    kernel = np.ones(window) / window
    for i in (1, 2, 3):
        duty = np.convolve((coil == i).astype(float), kernel, mode="same")
        ax.plot(t, duty, lw=0.8, label=f"coil {i}")
    disabled = np.asarray(state) < 0.5
    if disabled.any():
        ax.fill_between(t, 0, 1, where=disabled, color="0.85", step="post", label="not enabled")
    ax.set_ylabel(f"coil duty ({DUTY_WINDOW_S * 1e3:g} ms)")
    ax.set_ylim(-0.05, 1.05)


def tilt_xy(
    alpha_deg: NDArray[np.float64], phi_deg: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Tilt-plane coordinates (degrees) of poses in degrees."""
    import numpy as np  # noqa: PLC0415

    phi = np.radians(phi_deg)
    return alpha_deg * np.cos(phi), alpha_deg * np.sin(phi)


def unwrapped_deg(phi_deg: NDArray[np.float64]) -> NDArray[np.float64]:
    """phi without the +-180 deg jumps, in degrees."""
    import numpy as np  # noqa: PLC0415

    out: NDArray[np.float64] = np.degrees(np.unwrap(np.radians(phi_deg)))
    return out


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``path`` whole or not at all, with a plain file's mode under the umask."""
    atomic_write(path, data, mode=umask_mode())
