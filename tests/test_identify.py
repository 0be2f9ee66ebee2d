"""``gripperd identify``: the plant's figures recovered from the simulated gripper.

Issue 13's acceptance: from a recording of at most 5 s with the configured LVDT noise
(2 um, rounded to counts), for three parameter sets, stiffness, damping, each coil's gain
and the lag within 10 % and the dead time exactly.  The recordings are made by
``gripperd simulate --record`` with the truth; ``gripperd identify`` is run (both through
their real entry points, as processes, the three sets side by side) with config/sim.yaml,
which holds the nominal figures only.  Then: the model is the sim, the trust checks flag
a miswired recording, and every bad input is one clear message, never a traceback.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from gripperd.calibration.recording import load_recording
from gripperd.commands.main import main
from gripperd.identify.model import FingerModel, PlantFigures
from gripperd.schema import load_config
from tests.daemon_harness import GRIPPERD, ROOT

SCENARIO = ROOT / "config" / "scenarios" / "excitation.yaml"
NOMINAL = "config/sim.yaml"


@dataclass(frozen=True)
class Truth:
    name: str
    stiffness: float
    damping: float
    gains: tuple[tuple[float, float, float], ...]
    lag_s: float
    dead_ticks: int
    seed: int

    def settings(self) -> list[str]:
        gains = json.dumps([list(g) for g in self.gains])
        return [
            f"finger.bending_stiffness_nm_per_rad={self.stiffness}",
            f"finger.damping_nms_per_rad={self.damping}",
            f"hal.sim.coil_gain_errors={gains}",
            f"hal.sim.actuator_lag_s={self.lag_s}",
            f"hal.sim.dead_time_ticks={self.dead_ticks}",
            f"hal.sim.seed={self.seed}",
            # A stiffer finger leaves the controller less authority than config/sim.yaml's
            # reference asks for (a check of the closed loop, which this run is not).
            "reference.max_accel_rad_s2=60",
        ]


# config/sim.yaml's nominal figures: 0.15 N m/rad, 0.004 N m s/rad, gains 1, 1 ms, 1 tick.
TRUTHS = (
    Truth(
        "soft-fast",
        0.12,
        0.005,
        ((1.3, 0.7, 1.0), (0.85, 1.2, 1.1), (1.0, 0.9, 0.75)),
        0.0007,
        0,
        3,
    ),
    Truth(
        "stiff-slow",
        0.19,
        0.003,
        ((0.8, 1.1, 1.25), (1.15, 0.95, 0.7), (0.9, 1.3, 1.05)),
        0.0014,
        2,
        4,
    ),
    Truth(
        "damped-late",
        0.16,
        0.0055,
        ((1.1, 0.8, 0.9), (0.7, 1.0, 1.3), (1.25, 1.05, 0.85)),
        0.002,
        3,
        5,
    ),
)


@dataclass
class Outcome:
    truth: Truth
    recording: Path
    out: Path
    identify: subprocess.CompletedProcess[str]


def _run_all(commands: list[list[str]]) -> list[subprocess.CompletedProcess[str]]:
    """Run ``commands`` side by side (the machine's cores), each to its end."""
    procs = [
        subprocess.Popen(
            [*GRIPPERD, *c], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for c in commands
    ]
    done = []
    for p, c in zip(procs, commands, strict=True):
        out, err = p.communicate(timeout=300)
        done.append(subprocess.CompletedProcess(c, p.returncode, out, err))
    return done


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Outcome]:
    base = tmp_path_factory.mktemp("identify")
    simulate = []
    for t in TRUTHS:
        sets = [a for s in t.settings() for a in ("--set", s)]
        simulate.append(
            [
                *("simulate", "--config", NOMINAL, *sets, "--scenario", str(SCENARIO)),
                *("--out", str(base / t.name / "sim"), "--record", str(base / f"{t.name}.csv")),
                *("--no-plot", "--quiet"),
            ]
        )
        (base / t.name).mkdir()
    for r in _run_all(simulate):
        assert r.returncode == 0, r.stderr
    identify = [
        ["identify", "--config", NOMINAL, str(base / f"{t.name}.csv")]
        + ["--out", str(base / t.name / "id"), "--quiet"]
        + ([] if i == 0 else ["--no-plot"])
        for i, t in enumerate(TRUTHS)
    ]
    results = _run_all(identify)
    return {
        t.name: Outcome(t, base / f"{t.name}.csv", base / t.name / "id", r)
        for t, r in zip(TRUTHS, results, strict=True)
    }


def _close(value: float, truth: float, what: str, tolerance: float = 0.10) -> None:
    assert abs(value - truth) <= tolerance * abs(truth), f"{what}: {value:.6g} vs {truth:.6g}"


@pytest.mark.process
@pytest.mark.slow
@pytest.mark.parametrize("truth", TRUTHS, ids=lambda t: t.name)
def test_identify_recovers_the_truth(truth: Truth, outcomes: dict[str, Outcome]) -> None:
    o = outcomes[truth.name]
    assert o.identify.returncode == 0, o.identify.stdout + o.identify.stderr
    assert "Traceback" not in o.identify.stderr
    rec = load_recording(o.recording, 1.0 / 2000.0)
    assert rec.duration_s <= 5.0
    fragment = yaml.safe_load((o.out / "identified.yaml").read_text())
    assert set(fragment) == {"fingers", "hal"}
    assert fragment["hal"] == {
        "sim": {
            "actuator_lag_s": fragment["hal"]["sim"]["actuator_lag_s"],
            "dead_time_ticks": truth.dead_ticks,
        }
    }
    _close(fragment["hal"]["sim"]["actuator_lag_s"], truth.lag_s, "lag")
    assert len(fragment["fingers"]) == 3
    report = json.loads((o.out / "identify.json").read_text())
    assert report["dead_time_ticks"] == truth.dead_ticks
    for f, entry in enumerate(fragment["fingers"]):
        assert set(entry) == {"bending_stiffness_nm_per_rad", "damping_nms_per_rad", "coil_gains"}
        _close(entry["bending_stiffness_nm_per_rad"], truth.stiffness, f"finger {f} stiffness")
        _close(entry["damping_nms_per_rad"], truth.damping, f"finger {f} damping")
        assert len(entry["coil_gains"]) == 3
        for c, (g, g_true) in enumerate(zip(entry["coil_gains"], truth.gains[f], strict=True)):
            _close(g, g_true, f"finger {f} coil {c + 1} gain")
        figures = report["fingers"][f]["figures"]
        _close(figures["actuator_lag_s"]["value"], truth.lag_s, f"finger {f} lag")
        for e in figures.values():  # a 1-sigma for each, small against the 10 %
            assert e["fitted"]
            assert 0.0 < e["sigma"] < 0.01 * abs(e["value"])
        assert report["fingers"][f]["trustworthy"]
        assert 0.8 < report["fingers"][f]["residual_over_noise"] < 1.2
    # The chosen dead time beats its neighbours by far.
    chi2 = {int(n): c for n, c in report["chi2_by_dead_time"].items()}
    assert min(chi2, key=chi2.__getitem__) == truth.dead_ticks
    assert truth.dead_ticks - 1 in chi2 or truth.dead_ticks == 0
    assert truth.dead_ticks + 1 in chi2
    ranked = sorted(chi2.values())
    assert ranked[1] - ranked[0] > 100
    assert f"dead time: {truth.dead_ticks} tick(s)" in o.identify.stdout


@pytest.mark.process
@pytest.mark.slow
def test_identify_writes_the_plot_and_the_header(outcomes: dict[str, Outcome]) -> None:
    o = outcomes[TRUTHS[0].name]
    assert (o.out / "fit.png").read_bytes().startswith(b"\x89PNG")
    head = (o.out / "identified.yaml").read_text().splitlines()
    assert head[0].startswith("# gripperd identify, ")
    assert str(o.recording) in head[0]
    assert head[2].startswith("# residuals: finger 0 ")
    assert "bending_stiffness_nm_per_rad" in o.identify.stdout
    assert "+-" in o.identify.stdout


def _shorter(path: Path, out: Path, ticks: int, edit: Any = None) -> Path:
    """The first ``ticks`` ticks of a recording, its rows edited by ``edit(fields)``."""
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    rows = [line.split(",") for line in lines[1 : 1 + 3 * ticks]]
    if edit is not None:
        for row in rows:
            edit(header, row)
    out.write_text("\n".join([lines[0], *(",".join(r) for r in rows)]) + "\n")
    return out


@pytest.mark.process
@pytest.mark.slow
def test_a_miswired_recording_is_not_trustworthy(
    outcomes: dict[str, Outcome], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Coils 1 and 2 swapped in the file (a miswired finger): flagged, exit status 1."""
    swap = {"1": "2", "2": "1"}

    def edit(header: list[str], row: list[str]) -> None:
        i = header.index("coil")
        row[i] = swap.get(row[i], row[i])

    rec = _shorter(outcomes[TRUTHS[0].name].recording, tmp_path / "swapped.csv", 2000, edit)
    status = main(
        [
            *("identify", "--config", NOMINAL, str(rec), "--out", str(tmp_path / "id")),
            *("--fingers", "0", "--no-plot", "--quiet"),
        ]
    )
    out, err = capsys.readouterr()
    assert status == 1, out + err
    assert "NOT TRUSTWORTHY" in out
    assert "times the LVDT noise" in out
    assert "NOT TRUSTWORTHY" in (tmp_path / "id" / "identified.yaml").read_text()
    report = json.loads((tmp_path / "id" / "identify.json").read_text())
    assert report["fingers"][0]["residual_over_noise"] > 10
    assert [f["finger"] for f in report["fingers"]] == [0]


# -- the model is the sim ----------------------------------------------------------------------
def test_the_model_is_the_sim(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Noise-free, unrounded: the model with the true figures gives the sim's LVDTs to
    the CSV's rounding (1 nm); a tick of dead time or 10 % of lag off does not."""
    scenario = tmp_path / "pulses.yaml"
    scenario.write_text(
        "duration_s: 0.25\nmode: open_loop\ninitial_pose_deg: [[0, 0], [0, 0], [0, 0]]\n"
        "events:\n"
        "  - {t_s: 0.01, finger: all, coil: 1}\n  - {t_s: 0.014, finger: all, coil: 3}\n"
        "  - {t_s: 0.017, finger: 0, coil: 0}\n  - {t_s: 0.02, finger: all, coil: 2}\n"
        "  - {t_s: 0.023, finger: all, coil: 0}\n"
    )
    gains = ((1.2, 0.8, 1.0), (1.0, 1.1, 0.9), (0.9, 1.1, 1.3))
    sets = [
        "hal.sim.lvdt_noise_m=0",
        "hal.sim.lvdt_quantization=false",
        f"hal.sim.coil_gain_errors={json.dumps([list(g) for g in gains])}",
        "hal.sim.dead_time_ticks=2",
        "hal.sim.actuator_lag_s=0.0013",
        "hal.sim.substeps=2",
        "finger.bending_stiffness_nm_per_rad=0.13",
    ]
    rec = tmp_path / "rec.csv"
    args = ["simulate", "--config", NOMINAL, *(a for s in sets for a in ("--set", s))]
    status = main(
        [
            *(*args, "--scenario", str(scenario), "--out", str(tmp_path / "o")),
            *("--record", str(rec), "--no-plot", "--quiet"),
        ]
    )
    capsys.readouterr()
    assert status == 0
    config = load_config(NOMINAL)
    recording = load_recording(rec, config.control.period_s)
    assert recording.duration_s == pytest.approx(0.25)
    for f, record in recording.fingers.items():
        model = FingerModel(config.finger, config.control.period_s, record.coil, substeps=2)
        figures = PlantFigures(0.13, 0.004, gains[f], 0.0013)
        error = np.abs(model.lvdt_m(figures, 2) - record.lvdt_m).max()
        assert error < 1e-9
        assert np.abs(record.lvdt_m).max() > 1e-4  # it moved: 0.1 mm and more
        assert np.abs(model.lvdt_m(figures, 1) - record.lvdt_m).max() > 1e-6
        lag = PlantFigures(0.13, 0.004, gains[f], 0.0013 * 1.1)
        assert np.abs(model.lvdt_m(lag, 2) - record.lvdt_m).max() > 1e-7


# -- bad input: one message, never a traceback -------------------------------------------------
HEADER = "t_s,finger,coil,lvdt1_mm,lvdt2_mm,lvdt3_mm,state,x_deg,y_deg"


def _rows(ticks: int, coil: int = 0, dt: float = 0.0005) -> str:
    return "".join(
        f"{k * dt:.6f},{f},{coil if 20 <= k < 25 else 0},0.0,0.0,0.0,0,0.0,0.0\n"
        for k in range(ticks)
        for f in range(3)
    )


def _identify(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    status = main(["identify", "--config", NOMINAL, *args, "--no-plot", "--quiet"])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return status, out + err


@pytest.mark.parametrize(
    ("text", "status", "message"),
    [
        (None, 2, "cannot read"),
        ("", 2, "not a gripperd recording with LVDT readings: no column(s) t_s"),
        ("t_s,finger,alpha_deg,coil\n0,0,1,0\n", 2, "no column(s) lvdt1_mm, lvdt2_mm"),
        (HEADER + "\n", 2, "has no rows"),
        (HEADER + "\n0.0,0,0,0.1,x,0,0,0,0\n", 2, ":2: lvdt2_mm is 'x', not a number"),
        (HEADER + "\n0.0,0,0,0.1,0,0,0,0\n", 2, ":2: 8 fields for 9 columns"),
        (HEADER + "\n0.0,0,0,0.1,,0,0,0,0\n", 2, ":2: lvdt2_mm is '', not a number"),
        (HEADER + "\n0.0,0,0,0.1,nan,0,0,0,0\n", 2, ":2: an empty or non-finite value"),
        (HEADER + "\n0.0,4,0,0,0,0,0,0,0\n", 2, "finger must be 0..2"),
        (HEADER + "\n0.0,0,7,0,0,0,0,0,0\n", 2, "coil must be 0..3"),
        (HEADER + "\n" + _rows(40, dt=0.001), 2, "recorded at 1000 Hz, but the configuration"),
        (HEADER + "\n" + _rows(40), 1, "no coil fires for finger(s) 0, 1, 2: nothing"),
        (HEADER + "\n0.0,0,0,0,0,0,0,0,0\n", 2, "a single tick is not a recording"),
    ],
    ids=[
        "missing",
        "empty",
        "trace-columns",
        "no-rows",
        "not-a-number",
        "short-row",
        "empty-field",
        "nan",
        "finger",
        "coil",
        "rate",
        "no-excitation",
        "one-tick",
    ],
)
def test_bad_recordings(
    text: str | None,
    status: int,
    message: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    path = tmp_path / "rec.csv"
    if text is not None:
        path.write_text(text)
    got, output = _identify([str(path), "--out", str(tmp_path / "id")], capsys)
    assert got == status, output
    assert message in output
    assert not (tmp_path / "id" / "identified.yaml").exists()


def test_a_binary_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "rec.csv"
    path.write_bytes(b"\xff\xfe\x00garbage" * 50)
    got, output = _identify([str(path)], capsys)
    assert (got, "not a CSV file") == (2, output.split(": ", 1)[1][:14])


def test_a_finger_not_in_the_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "rec.csv"
    path.write_text(
        HEADER + "\n" + "".join(f"{k * 0.0005:.6f},1,0,0,0,0,0,0,0\n" for k in range(30))
    )
    got, output = _identify([str(path), "--fingers", "0,1", "--out", str(tmp_path)], capsys)
    assert got == 2
    assert "has no finger 0 (it has [1])" in output


@pytest.mark.parametrize(
    ("option", "message"),
    [
        (["--force-level", "0"], "--force-level must be in [0.001, 1], got 0"),
        (["--force-level", "x"], "--force-level: a number, not"),
        (["--fingers", "0,5"], "finger 5 is out of range"),
        (["--max-dead-time-ticks", "50"], "must be in 0..20"),
    ],
)
def test_bad_options(
    option: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["identify", "--config", NOMINAL, str(tmp_path / "r.csv"), *option])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_without_scipy_it_says_how_to_install_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "scipy.optimize", None)  # import fails
    path = tmp_path / "rec.csv"
    path.write_text(HEADER + "\n" + _rows(40, coil=1))
    got, output = _identify([str(path), "--out", str(tmp_path / "id")], capsys)
    assert got == 1
    assert "needs scipy: pip install 'gripperd[identify]'" in output


def test_the_noise_estimate_sees_the_noise() -> None:
    from gripperd.identify.fit import QUANTISATION_RMS_COUNTS, noise_counts  # noqa: PLC0415

    rng = np.random.default_rng(7)
    t = np.arange(4000) * 0.0005
    motion = 2000.0 * np.sin(2 * math.pi * 3 * t)[:, None] * np.ones(3)  # counts
    measured = np.round(motion + 4.0 * rng.standard_normal((4000, 3)))
    assert noise_counts(measured) == pytest.approx(4.0, rel=0.06)
    assert noise_counts(np.round(motion)) < 0.4  # the rounding alone
    assert noise_counts(motion) == QUANTISATION_RMS_COUNTS  # at least the rounding
