"""Recordings: what the loop stores per tick comes out of the CSV in degrees, whole."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any, cast

import pytest

from gripperd.control.finger import FingerController
from gripperd.daemon.record_format import RECORD_COLUMNS
from gripperd.daemon.recorder import Recording, RecordWriter, check_name


def _finger(alpha_deg: float, phi_deg: float) -> Any:
    a, f = math.radians(alpha_deg), math.radians(phi_deg)
    p1, p2 = math.sin(a) * math.cos(f), math.sin(a) * math.sin(f)
    ref = SimpleNamespace(p1=p1, p2=p2, target_p1=p1, target_p2=p2)
    return SimpleNamespace(p1=p1, p2=p2, reference=ref)


def _recording(ticks: int, tmp: Path) -> Recording:
    rec = Recording(tmp / "r.csv", ticks * 0.001, 0.001)
    for k in range(ticks):
        fingers = [_finger(1.0 + 0.01 * k, 10.0 * f - 170.0) for f in range(3)]
        full = rec.add(cast(list[FingerController], fingers), [k % 4, 0, 3], k % 2 == 0)
        assert full == (k == ticks - 1)
    return rec


@pytest.mark.parametrize("chunk", [1, 7, 600])
def test_every_tick_comes_out_in_degrees_across_chunks(tmp_path: Path, chunk: int) -> None:
    rec = _recording(50, tmp_path)
    out = io.BytesIO()
    assert rec.write_csv(out, rows_per_chunk=chunk) == 150
    rows = list(csv.DictReader(io.StringIO(out.getvalue().decode())))
    assert tuple(rows[0]) == RECORD_COLUMNS
    assert len(rows) == 150
    for i, row in enumerate(rows):
        k, f = divmod(i, 3)
        assert int(row["finger"]) == f
        assert float(row["t_s"]) == pytest.approx(k * 0.001)
        assert float(row["alpha_deg"]) == pytest.approx(1.0 + 0.01 * k, abs=1e-5)
        assert float(row["phi_deg"]) == pytest.approx(10.0 * f - 170.0, abs=1e-4)
        assert float(row["alpha_target_deg"]) == pytest.approx(1.0 + 0.01 * k, abs=1e-5)
        assert int(row["coil"]) == [k % 4, 0, 3][f]
        assert int(row["state"]) == (1 if k % 2 == 0 else 0)


def test_the_writer_writes_atomically_with_mode(tmp_path: Path) -> None:
    rec = _recording(10, tmp_path)
    writer = RecordWriter(0o640)
    writer.start()
    writer.submit(rec)
    assert writer.last_written.wait(10)
    writer.close()
    assert rec.error is None
    assert rec.rows == 30
    assert (rec.path.stat().st_mode & 0o777) == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.csv"]  # no temporary left
    assert rec.path.read_bytes() == rec.csv_bytes()


def test_a_failed_write_is_reported_not_raised(tmp_path: Path) -> None:
    rec = _recording(5, tmp_path)
    rec.path = tmp_path / "missing-dir" / "r.csv"
    writer = RecordWriter(0o640)
    writer.start()
    writer.submit(rec)
    assert writer.last_written.wait(10)
    writer.close()
    assert rec.error is not None
    assert "No such file" in rec.error


@pytest.mark.parametrize("name", ["../x.csv", "/etc/x.csv", "a/b.csv", "x.txt", ".hidden.csv", ""])
def test_record_names_are_plain_csv_file_names(name: str) -> None:
    with pytest.raises(ValueError, match="plain file name"):
        check_name(name)
    assert check_name("step-1_a.csv") == "step-1_a.csv"
