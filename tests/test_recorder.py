"""Recordings: what the loop stores per tick comes out of the CSV in degrees, whole."""

from __future__ import annotations

import csv
import io
import math
from types import SimpleNamespace
from typing import Any, cast

import pytest

from gripperd.control.finger import FingerController
from gripperd.daemon.recorder import RecordBuffer, check_name, write_csv
from gripperd.display import PHI_MIN_ALPHA_DEG
from gripperd.protocol.record_format import RECORD_COLUMNS

PERIOD = 0.001


def _tilt(alpha_deg: float, phi_deg: float) -> tuple[float, float]:
    a, f = math.radians(alpha_deg), math.radians(phi_deg)
    return math.sin(a) * math.cos(f), math.sin(a) * math.sin(f)


def _finger(k: int, f: int) -> Any:
    """Finger ``f`` at tick ``k``: a pose whose every value the test can recompute."""
    p1, p2 = _tilt(0.5 + 0.01 * k, 10.0 * f - 170.0)  # crosses PHI_MIN_ALPHA_DEG at k = 50
    r1, r2 = _tilt(2.0, 30.0 * f)
    t1, t2 = _tilt(3.0, -60.0)
    ref = SimpleNamespace(p1=r1, p2=r2, target_p1=t1, target_p2=t2)
    return SimpleNamespace(
        p1=p1, p2=p2, reference=ref, v1=0.1 * k, v2=-0.2 * f, sx=1e-3 * k, sy=f + 0.5
    )


def _recording(ticks: int) -> RecordBuffer:
    rec = RecordBuffer(ticks + 5)
    rec.start(ticks)
    for k in range(ticks):
        fingers = cast(list[FingerController], [_finger(k, f) for f in range(3)])
        lvdt = [1e-6 * (9 * k + i) for i in range(9)]
        deadline = 1000.0 + k * PERIOD + (0.05 if k >= 20 else 0.0)  # 50 ms skipped at 20
        full = rec.add(deadline, 1e-6 * k, k % 2 == 0, fingers, [k % 4, 0, 3], lvdt)
        assert full == (k == ticks - 1)
    return rec


def _rows(rec: RecordBuffer, chunk: int = 600) -> list[dict[str, str]]:
    out = io.BytesIO()
    assert write_csv(rec.values(), out, rows_per_chunk=chunk) == 3 * rec.ticks
    rows = list(csv.DictReader(io.StringIO(out.getvalue().decode())))
    assert rows
    assert tuple(rows[0]) == RECORD_COLUMNS
    return rows


@pytest.mark.slow
@pytest.mark.parametrize("chunk", [1, 7, 600])
def test_every_tick_comes_out_in_degrees_across_chunks(chunk: int) -> None:
    rec = _recording(80)
    rows = _rows(rec, chunk)
    assert len(rows) == 240
    for i, row in enumerate(rows):
        k, f = divmod(i, 3)
        finger = _finger(k, f)
        assert int(row["finger"]) == f
        # The time axis is the deadlines', not executed ticks times the period.
        t = k * PERIOD + (0.05 if k >= 20 else 0.0)
        assert float(row["t_s"]) == pytest.approx(t, abs=1e-6)
        assert float(row["lateness_us"]) == pytest.approx(k, abs=0.05)
        assert int(row["state"]) == (1 if k % 2 == 0 else 0)
        alpha = 0.5 + 0.01 * k
        assert float(row["alpha_deg"]) == pytest.approx(alpha, abs=1e-5)
        if alpha >= PHI_MIN_ALPHA_DEG + 1e-9:
            assert float(row["phi_deg"]) == pytest.approx(10.0 * f - 170.0, abs=1e-3)
        elif alpha < PHI_MIN_ALPHA_DEG - 1e-9:
            assert row["phi_deg"] == ""  # not defined beside the straight finger
        phi = math.radians(10.0 * f - 170.0)
        assert float(row["x_deg"]) == pytest.approx(alpha * math.cos(phi), abs=1e-5)
        assert float(row["y_deg"]) == pytest.approx(alpha * math.sin(phi), abs=1e-5)
        assert float(row["alpha_ref_deg"]) == pytest.approx(2.0, abs=1e-5)
        assert float(row["phi_ref_deg"]) == pytest.approx(30.0 * f, abs=1e-4)
        assert float(row["alpha_target_deg"]) == pytest.approx(3.0, abs=1e-5)
        assert float(row["phi_target_deg"]) == pytest.approx(-60.0, abs=1e-4)
        assert int(row["coil"]) == [k % 4, 0, 3][f]
        assert float(row["p1_rate_per_s"]) == pytest.approx(finger.v1, rel=1e-5, abs=1e-9)
        assert float(row["p2_rate_per_s"]) == pytest.approx(finger.v2, rel=1e-5, abs=1e-9)
        assert float(row["s1_per_s"]) == pytest.approx(finger.sx, rel=1e-5, abs=1e-9)
        assert float(row["s2_per_s"]) == pytest.approx(finger.sy, rel=1e-5)
        for i_lvdt in range(3):  # raw readings in mm
            expected = 1e-3 * (9 * k + 3 * f + i_lvdt)
            assert float(row[f"lvdt{i_lvdt + 1}_mm"]) == pytest.approx(expected, abs=1e-6)


def test_an_unknown_pose_is_empty_not_ninety_degrees() -> None:
    rec = RecordBuffer(1)
    rec.start(1)
    fingers = [_finger(60, f) for f in range(3)]
    fingers[1].p1 = fingers[1].p2 = math.nan  # a broken LVDT
    rec.add(0.0, 0.0, True, cast(list[FingerController], fingers), [0, 0, 0], [0.0] * 9)
    rows = _rows(rec)
    assert rows[1]["alpha_deg"] == rows[1]["phi_deg"] == rows[1]["x_deg"] == ""
    assert float(rows[0]["alpha_deg"]) == pytest.approx(1.1, abs=1e-5)


def test_a_recording_cut_short_writes_what_was_stored() -> None:
    rec = RecordBuffer(100)
    rec.start(100)
    for k in range(7):
        rec.add(k * PERIOD, 0.0, True, [_finger(k, f) for f in range(3)], [1, 2, 3], [0.0] * 9)
    assert not rec.full
    assert len(_rows(rec)) == 21


def test_a_buffer_holds_no_more_than_its_capacity() -> None:
    rec = RecordBuffer(10)
    with pytest.raises(ValueError, match="does not fit"):
        rec.start(11)
    with pytest.raises(ValueError, match="must hold"):
        RecordBuffer(10, memoryview(bytearray(8 * 10)).cast("d"))


@pytest.mark.parametrize(
    "name",
    ["../x.csv", "/etc/x.csv", "a/b.csv", "x.txt", ".hidden.csv", "", "nl.csv\n", "a b.csv"],
)
def test_record_names_are_plain_csv_file_names(name: str) -> None:
    with pytest.raises(ValueError, match="plain file name"):
        check_name(name)
    assert check_name("step-1_a.csv") == "step-1_a.csv"
