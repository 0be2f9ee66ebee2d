"""Files that appear whole or not at all (no numpy here: gripperctl imports it at start)."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO


def umask_mode() -> int:
    """The mode a plain ``open()`` would give a new file under the current umask."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextlib.contextmanager
def atomic_open(path: Path, *, mode: int | None = None, gid: int = -1) -> Iterator[BinaryIO]:
    """A binary file that appears at ``path`` whole, or not at all.

    The data goes to a temporary file in the same directory; on a clean exit it is
    fsynced, renamed over ``path`` and the directory fsynced, so a reader never sees half
    a file and a crash right after loses nothing.  On an exception the temporary file is
    removed.  ``mode`` (None: mkstemp's 0600) and ``gid`` (-1: unchanged) are set before
    the rename, so the file never appears with other permissions.
    """
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            if gid != -1:
                os.fchown(fh.fileno(), -1, gid)
            if mode is not None:
                os.fchmod(fh.fileno(), mode)
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    with contextlib.suppress(OSError):  # the rename itself survives a power cut
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


def atomic_write(path: Path, data: bytes, *, mode: int | None = None, gid: int = -1) -> None:
    """Write ``path`` whole or not at all (``atomic_open``)."""
    with atomic_open(path, mode=mode, gid=gid) as fh:
        fh.write(data)
