"""``python -m bench.report --quick`` (``make bench-quick``): the report and all its sections.

Only the structure is checked: no timing figure is pass/fail on this shared machine.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.process

ROOT = Path(__file__).resolve().parent.parent

SECTIONS = (
    "## Machine",
    "## Headline",
    "## Targets of the earlier issues",
    "## Per-tick compute, three fingers",
    "## Loop lateness on sim",
    "## CAN latency over vcan (SocketCAN VM)",
    "## Batch simulation speed",
    "## Control quality",
    "## Differentiators alone",
    "## Run",
)
SCENARIOS = ("### step", "### circle", "### centre path", "### centre hold")


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("bench")
    r = subprocess.run(
        [sys.executable, "-m", "bench.report", "--quick", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    return out


def test_report_has_every_section(report: Path) -> None:
    text = (report / "report.md").read_text()
    positions = [text.find(f"\n{s}\n") for s in SECTIONS]
    assert all(p >= 0 for p in positions), [
        s for s, p in zip(SECTIONS, positions, strict=True) if p < 0
    ]
    assert positions == sorted(positions)
    for s in SCENARIOS:
        assert f"\n{s} (" in text
    assert "failed:" not in text
    # the machine is named
    for item in ("- CPU: ", "- kernel: ", "- Python: ", "- date: "):
        assert item in text


def test_sections_have_their_tables(report: Path) -> None:
    text = (report / "report.md").read_text()
    for header in (
        "| component | variant | p50 [us] | p99 [us] |",
        "| rate Hz | wait | RT set-up | ticks | p50 us | p99 us |",
        "| rate Hz | closed loop, best |",
        "| rate Hz | condition | coords | estimator | integral | settled | settling s |",
        "| estimator | signal | T 1 ms: mu0 / mu1 |",
        "| figure | value |",
        "| target | measured | verdict | why |",
    ):
        assert header in text, header
    for rate in ("| 1000 | sleep | off |", "| 2000 | sleep | on |", "| 5000 | sleep_spin 100 us |"):
        assert rate in text, rate
    assert "Real-time set-up applied: " in text
    # issue 12: the whole daemon tick, compiled beside interpreted, and its target row
    assert "| whole daemon tick on sim | Daemon around ControlTick: " in text
    assert "| whole daemon tick on sim (Daemon around ControlTick) | " in text
    assert (
        "| whole daemon tick on sim (Daemon around ControlTick, supervisor included): "
        "p50 under 15 us | "
    ) in text
    assert "| ControlTick alone on sim (read + supervisor + controller + write): " in text
    # quick mode skips the VM and says so, also in issue 12's target row for it
    assert "skipped: --quick" in text
    assert (
        "on vcan in the VM: no overruns caused by compute | skipped | - | skipped: --quick"
    ) in text


def test_results_csv_headline_and_plots(report: Path) -> None:
    results = json.loads((report / "results.json").read_text())
    assert results["quick"] is True
    assert set(results["sections"]) == {
        "compute",
        "lateness",
        "vcan",
        "speed",
        "quality",
        "differentiators",
    }
    assert results["machine"]["cpus"] >= 1
    lines = (report / "control_quality.csv").read_text().splitlines()
    assert lines[0].startswith("scenario,rate_hz,condition,coordinates,estimator,integral,seed")
    assert len(lines) == 1 + results["sections"]["quality"]["data"]["simulations"]
    assert "| figure | value |" in (report / "headline.md").read_text()
    pytest.importorskip("matplotlib")
    for png in ("lateness_2khz.png", "control_quality.png", "differentiators.png"):
        assert (report / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png
