"""``gripperctl plot FILE.csv -o FILE.png``: a recording as figures (the ``plot`` extra).

Per finger, one row of panels (``gripperd.plot``): alpha against its reference and
target over time (the step response of the paper's Fig. 6-7); the tilt plane's x and y
the same way; phi only where it is defined (alpha >= 1 deg); the coil activity; the tip
path in the tilt plane.  Columns are read by name (docs/control-protocol.md, ``record``);
a recording of an older gripperd, without the tilt-plane columns, gets them from its
alpha and phi.  Angles in degrees, time in seconds from the start of the recording.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from gripperd.fileio import atomic_write, umask_mode
from gripperd.gripperctl import argtypes
from gripperd.gripperctl.context import Context
from gripperd.gripperctl.errors import EXIT_OK, UsageError

if TYPE_CHECKING:  # numpy is imported when a plot is made, not at every gripperctl start
    import numpy as np
    from numpy.typing import NDArray

    Columns = dict[str, NDArray[np.float64]]

POSES: Final = ("", "_ref", "_target")
"""The poses of a recording, by column suffix: measured, reference, target."""
NEEDED: Final = (
    "t_s",
    "finger",
    "state",
    "coil",
    *(f"{q}{pose}_deg" for pose in POSES for q in ("alpha", "phi", "x", "y")),
)
"""The columns the figure is drawn from (a recording has more: docs/control-protocol.md)."""
_EMPTY_FIELD: Final = re.compile(r"(?:^|(?<=,))(?=,|$)", re.MULTILINE)


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "plot",
        help="plot a recording: step response, tilt plane, coil activity (needs matplotlib)",
        description=argtypes.paragraph(
            "Plot a recording made by `gripperctl record`: per finger, alpha against its "
            "reference and target over time (the step response, like the paper's Fig. "
            "6-7), the tilt-plane x and y the same way, phi where it is defined (alpha >= 1 "
            "deg), the coil activity, and the tip path in the tilt plane.  Needs "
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
    """A recording's columns by name (an empty field is NaN); ``UsageError`` if not one."""
    import numpy as np  # noqa: PLC0415

    try:
        with path.open(encoding="utf-8") as fh:
            header = fh.readline().strip()
            body = fh.read()
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise UsageError(f"{path}: not a CSV of numbers: {exc}") from None
    names = [n.strip() for n in header.split(",")] if header else []
    _check_header(path, header, names)
    body = body.strip()
    if not body:
        raise UsageError(f"{path} has no rows")
    body = _EMPTY_FIELD.sub("nan", body)
    try:
        data = np.loadtxt(body.splitlines(), delimiter=",", ndmin=2, dtype=float)
    except ValueError as exc:
        raise UsageError(f"{path}: not a CSV of numbers: {exc}") from None
    if data.shape[1] != len(names):
        raise UsageError(f"{path}: {data.shape[1]} values per row for {len(names)} columns")
    columns = {name: np.asarray(data[:, i], dtype=float) for i, name in enumerate(names)}
    for pose in POSES:
        if f"x{pose}_deg" not in columns:  # an older recording: alpha/phi only
            alpha, phi = columns[f"alpha{pose}_deg"], np.radians(columns[f"phi{pose}_deg"])
            centre = alpha == 0.0  # whatever phi says there
            columns[f"x{pose}_deg"] = np.where(centre, 0.0, alpha * np.cos(phi))
            columns[f"y{pose}_deg"] = np.where(centre, 0.0, alpha * np.sin(phi))
    return columns


def _check_header(path: Path, header: str, names: list[str]) -> None:
    have = set(names)
    plane = [f"{q}{pose}_deg" for pose in POSES for q in ("x", "y")]
    needed = [c for c in NEEDED if c not in plane]
    if have & set(plane):  # the tilt plane is given (not an older recording): all of it
        needed += plane
    missing = [c for c in needed if c not in have]
    if missing:
        raise UsageError(
            f"{path} is not a gripperd recording: no column(s) {', '.join(missing)} "
            f"(the header is {header[:100]!r})"
        )


def _duration(columns: Columns) -> float:
    t = columns["t_s"]
    return float(t.max() - t.min()) if len(t) else 0.0


def render_png(columns: Columns, fingers: list[int], title: str) -> bytes:
    """The figure as PNG bytes; ``UsageError`` without matplotlib."""
    from gripperd.plot import PlotUnavailableError, figure_png  # noqa: PLC0415 - numpy

    try:
        return figure_png(columns, fingers, title)
    except PlotUnavailableError:
        raise UsageError(
            "plot needs matplotlib, which is not installed: pip install 'gripperd[plot]'"
        ) from None


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``path`` whole or not at all, with a plain file's mode under the umask."""
    atomic_write(path, data, mode=umask_mode())
