"""``DIR/results.csv`` and ``DIR/sweep.json``: every run's row, kept as runs end.

Each row is appended and flushed to disk as its run ends, so an interrupted sweep (Ctrl-C,
a lost machine) keeps every run that ended.  ``sweep.json`` says which sweep the
directory holds (configuration, settings, scenario and grid keys); the same sweep again
reads the rows back and runs only what is missing or failed.  docs/sweep.md.
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

from gripperd.errors import GripperdError
from gripperd.fileio import atomic_write, umask_mode
from gripperd.sweep import interrupts
from gripperd.sweep.grid import Run, SweepUsageError
from gripperd.sweep.task import FIGURES

RESULTS: Final = "results.csv"
IDENTITY: Final = "sweep.json"
LOCK: Final = ".sweep.lock"
STATUS_OK: Final = "ok"
STATUS_FAULT: Final = "fault"
STATUS_ERROR: Final = "error"


FIXED: Final = ("seed", "status", "fault", "error", *FIGURES)
"""The columns after the swept keys."""
STATUSES: Final = (STATUS_OK, STATUS_FAULT, STATUS_ERROR)
#: sweep.json's entries kept for people, not compared (a sweep may be run from elsewhere).
INFORMATIVE: Final = ("config", "scenario")


def columns(keys: Sequence[str]) -> list[str]:
    """The header of ``results.csv``: the swept keys, the seed, the outcome, the figures;
    a swept key that is one of the other columns' names is refused."""
    clash = sorted(set(keys) & set(FIXED))
    if clash:
        raise SweepUsageError(f"--grid {clash[0]}: the name of a column of {RESULTS}")
    return [*keys, *FIXED]


def status_of(row: dict[str, Any]) -> str:
    if row.get("error"):
        return STATUS_ERROR
    return STATUS_FAULT if row.get("fault") else STATUS_OK


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def _number(text: str) -> float | None:
    return float(text) if text else None


def _kept(value: Any) -> Any:
    """A figure as the file keeps it: not a number is no figure (an empty cell)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


class ResultsFile:
    """``results.csv`` of one sweep: the rows read back, and new rows appended."""

    def __init__(self, directory: Path, keys: Sequence[str]) -> None:
        self.path = directory / RESULTS
        self.keys = list(keys)
        self.header = columns(keys)
        self.rows: dict[Run, dict[str, Any]] = {}
        """Every row of the file, by run, in the file's order (a later row of a run wins)."""
        self._lines: dict[Run, list[str]] = {}  # the rows read, as the file had them
        self._lock: Any = None

    def lock(self) -> None:
        """Hold the directory for this process (released when it exits): two sweeps
        appending to one file would mix their rows."""
        path = self.path.parent / LOCK
        try:
            fh = path.open("a")
        except OSError as exc:
            raise GripperdError(f"{path}: cannot open: {exc.strerror}") from None
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            raise SweepUsageError(
                f"{self.path.parent} is in use by another gripperd sweep: wait for it, "
                "or choose another --out"
            ) from None
        self._lock = fh

    def load(self) -> None:
        """Read the rows of an earlier run of this sweep (none if there is no file)."""
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return
        except (OSError, ValueError) as exc:  # unreadable, or not text
            raise GripperdError(f"{self.path}: cannot read: {exc}") from None
        if text and not text.endswith("\n"):  # the last line, cut when the machine stopped
            text = text[: text.rfind("\n") + 1]
        reader = csv.DictReader(io.StringIO(text))
        if reader.fieldnames != self.header:
            raise SweepUsageError(
                f"{self.path}: its columns are another sweep's (or another version's): "
                "choose another --out, or remove the directory"
            )
        for line, raw in enumerate(reader, start=2):
            if None in raw or any(v is None for v in raw.values()):
                continue  # a line cut short when the machine stopped: run again
            if raw["status"] not in STATUSES:
                raise GripperdError(
                    f"{self.path}:{line}: status {raw['status'][:20]!r} is not one of "
                    f"{', '.join(STATUSES)}"
                )
            try:
                run = Run(tuple(raw[k] for k in self.keys), int(raw["seed"]))
                self.rows[run] = self._parsed(raw)
                self._lines[run] = [raw[k] for k in self.header]
            except ValueError as exc:
                raise GripperdError(f"{self.path}:{line}: not a row of this sweep: {exc}") from None

    @staticmethod
    def _parsed(raw: dict[str, str]) -> dict[str, Any]:
        row: dict[str, Any] = {"status": raw["status"], "fault": raw["fault"]}
        row["error"] = raw["error"]
        for name in FIGURES:
            row[name] = _number(raw[name])
        return row

    def start(self, keep: Sequence[Run]) -> None:
        """Rewrite the file with the rows of ``keep`` only (those the sweep will not run
        again), in order, before new rows are appended."""
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(self.header)
        for run in keep:  # as they were: a row read back is not formatted again
            writer.writerow(self._lines.get(run) or self._line(run, self.rows[run]))
        try:
            atomic_write(self.path, buf.getvalue().encode(), mode=umask_mode())
        except OSError as exc:
            raise GripperdError(f"{self.path}: cannot write: {exc.strerror}") from None
        self.rows = {run: self.rows[run] for run in keep}
        self._lines = {}

    def _line(self, run: Run, row: dict[str, Any]) -> list[str]:
        status = row.get("status") or status_of(row)
        head = [*run.point, str(run.seed), status, row.get("fault", ""), row.get("error", "")]
        return head + [_cell(row.get(name)) for name in FIGURES]

    def append(self, run: Run, row: dict[str, Any]) -> None:
        """Add one run's row and flush it to disk."""
        row = {k: _kept(v) for k, v in row.items()} | {"status": status_of(row)}
        row.setdefault("fault", "")
        row.setdefault("error", "")
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(self._line(run, row))
        with interrupts.deferred():  # a Ctrl-C now: after the row is in the file and here
            try:
                with self.path.open("a") as f:
                    f.write(buf.getvalue())
                    f.flush()
                    os.fsync(f.fileno())
            except OSError as exc:
                raise GripperdError(f"{self.path}: cannot write: {exc.strerror}") from None
            self.rows[run] = row


def check_identity(directory: Path, identity: dict[str, Any]) -> None:
    """Refuse a directory that holds another sweep; record this one's identity."""
    path = directory / IDENTITY
    try:
        earlier = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        earlier = None
    except (OSError, ValueError) as exc:
        raise GripperdError(f"{path}: unreadable ({exc}): remove it to start over") from None
    if earlier is not None:
        if not isinstance(earlier, dict):
            raise GripperdError(f"{path}: not a sweep's identity: remove it to start over")
        compared = (identity.keys() | earlier.keys()) - set(INFORMATIVE)
        differs = sorted(k for k in compared if earlier.get(k) != identity.get(k))
        if differs:
            raise SweepUsageError(
                f"{directory} holds another sweep ({', '.join(differs)} differ): "
                "choose another --out, or remove the directory"
            )
    try:
        atomic_write(
            path,
            (json.dumps(identity, indent=1, sort_keys=True) + "\n").encode(),
            mode=umask_mode(),
        )
    except OSError as exc:
        raise GripperdError(f"{path}: cannot write: {exc.strerror}") from None
