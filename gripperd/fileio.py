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


class PendingFile:
    """A file that will appear at ``path`` whole, or not at all.

    The temporary file is made in ``path``'s directory at once, so a directory that cannot
    be written is found before any data is gathered; ``commit`` fsyncs it, gives it its
    name and fsyncs the directory, so a reader never sees half a file and a crash right
    after loses nothing.  ``mode`` (None: mkstemp's 0600) and ``gid`` (-1: unchanged) are
    set before the file has its name, so it never appears with other permissions.  With
    ``replace`` False an existing file is never replaced: ``commit`` raises
    ``FileExistsError`` and the data stays under ``temporary`` for whoever wants it.
    """

    def __init__(
        self, path: Path, *, mode: int | None = None, gid: int = -1, replace: bool = True
    ) -> None:
        self.path = path
        self.replace = replace
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        self.temporary = Path(tmp)
        try:
            if gid != -1:
                os.fchown(fd, -1, gid)
            if mode is not None:
                os.fchmod(fd, mode)
            self.file: BinaryIO = os.fdopen(fd, "wb")
        except BaseException:
            os.close(fd)
            self.temporary.unlink(missing_ok=True)
            raise

    def commit(self) -> None:
        """Flush, fsync, and give the file its name."""
        fh = self.file
        fh.flush()
        os.fsync(fh.fileno())
        fh.close()
        if self.replace:
            os.replace(self.temporary, self.path)
        else:
            os.link(self.temporary, self.path)  # FileExistsError: never replaced
            self.temporary.unlink()
        with contextlib.suppress(OSError):  # the new name itself survives a power cut
            dir_fd = os.open(self.path.parent, os.O_RDONLY)
            try:
                os.fsync(dir_fd)
            finally:
                os.close(dir_fd)

    def discard(self) -> None:
        """Remove the temporary file (idempotent)."""
        with contextlib.suppress(OSError):
            self.file.close()
        self.temporary.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_open(path: Path, *, mode: int | None = None, gid: int = -1) -> Iterator[BinaryIO]:
    """A binary file that appears at ``path`` whole, or not at all (``PendingFile``); on an
    exception the temporary file is removed."""
    pending = PendingFile(path, mode=mode, gid=gid)
    try:
        yield pending.file
        pending.commit()
    except BaseException:
        pending.discard()
        raise


def atomic_write(path: Path, data: bytes, *, mode: int | None = None, gid: int = -1) -> None:
    """Write ``path`` whole or not at all (``atomic_open``)."""
    with atomic_open(path, mode=mode, gid=gid) as fh:
        fh.write(data)
