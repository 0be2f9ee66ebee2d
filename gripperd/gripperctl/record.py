"""``gripperctl record --seconds N FILE.csv``: have gripperd record, then copy its file.

The daemon records every tick for N seconds and writes the CSV into its
``record.directory`` (atomically).  gripperctl sends ``record``, polls ``status`` until
``recording`` shows that file written (``active: false``), then copies it to FILE.csv
atomically: a temporary file in FILE's directory, fsync, ``os.replace``, so FILE.csv is
either the old file or the whole new one.  Columns: docs/control-protocol.md.  While it
waits, the recording's progress (from ``status``) goes to stderr (``gripperd.progress``;
``--quiet``: none).
"""

from __future__ import annotations

import argparse
import grp
import os
import shutil
import time
from pathlib import Path
from typing import Any, Final

from gripperd.fileio import atomic_open, umask_mode
from gripperd.gripperctl import argtypes
from gripperd.gripperctl.client import ControlClient
from gripperd.gripperctl.context import Context
from gripperd.gripperctl.errors import (
    EXIT_OK,
    CtlError,
    PermissionDeniedError,
    UsageError,
    WaitTimeoutError,
)
from gripperd.gripperctl.render import num, recording_text
from gripperd.progress import Progress

POLL_S: Final = 0.2
"""Seconds between two status polls while the daemon records."""


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "record",
        help="record N seconds of every tick and save the CSV as FILE",
        description=argtypes.paragraph(
            "Ask gripperd to record every tick for N seconds (measured pose, "
            "reference, target, coil, state per finger), wait until its file is written, and "
            "copy it to FILE atomically.  The daemon keeps its own copy in record.directory.  "
            "Plot it with `gripperctl plot FILE -o FILE.png`."
        ),
        epilog="examples:\n"
        "  gripperctl record --seconds 2 step.csv\n"
        "  gripperctl record --seconds 3 out/step.csv & gripperctl jog 1 --alpha 20 --phi 60\n"
        "  gripperctl record --seconds 5 --name tank-test-3.csv run3.csv\n"
        "\n"
        "exit 5 when the file is not written within N + --timeout seconds.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--seconds",
        type=argtypes.seconds,
        required=True,
        metavar="N",
        help="how long to record (at most the daemon's record.max_seconds)",
    )
    p.add_argument(
        "--name",
        default=None,
        help="file name in the daemon's record.directory (plain name ending in .csv; "
        "default: the daemon's record-<UTC time>.csv)",
    )
    p.add_argument(
        "--timeout",
        dest="wait_timeout",
        type=argtypes.seconds,
        default=30.0,
        metavar="S",
        help="wait at most N + S seconds for the file (default 30), then exit code 5",
    )
    p.add_argument(
        "-q", "--quiet", action="store_true", help="no progress on stderr while it records"
    )
    p.add_argument("file", metavar="FILE.csv", help="where to save the recording")
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace, ctx: Context) -> int:
    dest = Path(args.file)
    check_destination(dest)
    with ctx.client() as client:
        reply = client.record(args.seconds, args.name)
        source = reply.path
        if not source:
            raise CtlError("gripperd accepted the recording but did not say where it goes")
        seconds = reply.seconds or args.seconds
        ctx.print(f"recording {seconds:g} s to {source} ...")
        progress = Progress("record", seconds, stream=ctx.err, enabled=not args.quiet)
        try:
            rows = wait_written(client, source, seconds + args.wait_timeout, progress)
        except KeyboardInterrupt:
            progress.close()
            ctx.warn(f"interrupted: gripperd goes on recording and writes {source}")
            raise
        finally:
            progress.close()
    copy_atomic(Path(source), dest)
    ctx.print(f"saved {dest} ({num(rows, 'd')} rows; gripperd's copy: {source})")
    return EXIT_OK


def check_destination(dest: Path) -> None:
    """Refuse a destination that cannot be written, before the recording starts."""
    if dest.is_dir():
        raise UsageError(f"{dest} is a directory: give a file name, e.g. {dest / 'record.csv'}")
    parent = dest.parent
    if not parent.is_dir():
        raise UsageError(f"cannot save to {dest}: the directory {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise PermissionDeniedError(f"cannot save to {dest}: {parent} is not writable for you")


def wait_written(
    client: ControlClient, path: str, timeout_s: float, progress: Progress | None = None
) -> int | None:
    """Poll ``status`` until the recording to ``path`` is written; its row count.

    ``progress`` is told the recording's ``elapsed_s`` at every poll.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        recording = client.status().recording
        if recording is not None and recording.path == path:
            elapsed = recording.elapsed_s
            if progress is not None and recording.active and elapsed is not None:
                writing = elapsed >= progress.total_s
                progress.update(elapsed, "writing the file" if writing else "")
            if not recording.active:
                if recording.error:
                    raise CtlError(f"the recording failed: {recording.error} ({path})")
                return recording.rows
        elif os.path.exists(path):
            return None  # ours was written and another recording has started since
        else:
            raise CtlError(
                f"gripperd's status no longer shows the recording to {path}: "
                f"{recording_text(recording)}"
            )
        if time.monotonic() >= deadline:
            raise WaitTimeoutError(f"gripperd did not write {path} within {timeout_s:g} s")
        time.sleep(POLL_S)


def copy_atomic(source: Path, dest: Path) -> None:
    """Copy ``source`` to ``dest`` through a temporary file in ``dest``'s directory."""
    try:
        fin = source.open("rb")
    except PermissionError:
        raise PermissionDeniedError(_unreadable(source)) from None
    except FileNotFoundError:
        raise CtlError(
            f"gripperd's status says the recording {source} is written (active: false), "
            "but there is no such file here: gripperd runs in another mount namespace "
            "(systemd PrivateTmp=, a container) or reported it before the file was there"
        ) from None
    with fin, atomic_open(dest, mode=umask_mode()) as fout:
        shutil.copyfileobj(fin, fout, 1 << 20)


def _unreadable(path: Path) -> str:
    try:
        gid = path.stat().st_gid
        group = grp.getgrgid(gid).gr_name
    except (OSError, KeyError):
        return f"cannot read gripperd's recording {path}: permission denied"
    return (
        f"cannot read gripperd's recording {path}: permission denied (group {group}); "
        f"join the group (`sudo usermod -aG {group} $USER`, then log in again) or copy it "
        "as its owner"
    )
