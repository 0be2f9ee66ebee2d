"""``gripperd latency-test``, the real entry point: output, the stated rule, bad arguments.

No timing figure is asserted (this machine is shared and noisy): only that the figures are
there, consistent with each other, and that the recommended rate follows the rule the
command states, recomputed here from the printed figures.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
from pathlib import Path

import pytest

from tests.daemon_harness import GRIPPERD, ROOT, run_gripperd

pytestmark = pytest.mark.process


#: The rule, written down independently of gripperd.loop.latency: the highest of these
#: rates whose period is at least twice (max lateness + p99 compute of the tick).
RATES_HZ = (100, 200, 500, 1000, 2000, 5000, 10000)
FACTOR = 2.0


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return run_gripperd("latency-test", *args)


def _rule(max_lateness_us: float, compute_p99_us: float) -> int | None:
    budget_us = FACTOR * (max_lateness_us + compute_p99_us)
    safe = [r for r in RATES_HZ if 1e6 / r >= budget_us]
    return max(safe) if safe else None


def _table(stdout: str) -> list[dict[str, str]]:
    rows = [ln for ln in stdout.splitlines() if ln.startswith("|")]
    header = [c.strip() for c in rows[0].strip("|").split("|")]
    return [
        dict(zip(header, (c.strip() for c in ln.strip("|").split("|")), strict=True))
        for ln in rows[2:]
    ]


def test_text_output_states_the_rule_and_follows_it() -> None:
    r = _run("--config", "config/sim.yaml", "--seconds", "1")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "Traceback" not in r.stderr
    for start in ("gripperd latency-test: config/sim.yaml", "machine: ", "tick: ", "loop: "):
        assert any(ln.startswith(start) for ln in out.splitlines()), start
    assert "real-time set-up applied: " in out
    assert "real-time set-up refused: " in out
    rows = _table(out)
    assert len(rows) == 1
    row = rows[0]
    assert float(row["rate Hz"]) == 2000.0  # control.rate_hz of config/sim.yaml
    ticks = int(row["ticks"])
    assert ticks == 2000
    lat = [float(row[f"lateness {q} us"]) for q in ("p50", "p99", "p99.9", "max")]
    assert lat == sorted(lat)
    c50, c99 = float(row["compute p50 us"]), float(row["compute p99 us"])
    assert 0 < c50 <= c99
    # the rule is stated, and the recommendation follows it from the printed figures
    assert "rule: " in out
    assert "2 x (max lateness + p99 compute of the control tick)" in out
    m = re.search(r"highest safe loop rate: (\d+) Hz", out)
    expected = _rule(lat[3], c99)
    if expected is None:
        assert "highest safe loop rate: none" in out
    else:
        assert m is not None, out
        assert int(m.group(1)) == expected
    # the arithmetic line names the same figures
    line = next(ln for ln in out.splitlines() if ln.startswith("max lateness "))
    assert f"max lateness {lat[3]:.1f} us" in line
    assert f"compute p99 {c99:.1f} us" in line
    assert "warning: a short run" in out
    # Work shorter than a few seconds prints no progress into a log (stderr is a pipe).
    assert "latency-test: " not in r.stderr


def test_progress_on_a_terminal_and_quiet() -> None:
    """A line updated in place on a terminal (stderr); nothing with --quiet."""
    import pexpect  # type: ignore[import-untyped]  # noqa: PLC0415

    argv = ["latency-test", "--config", "config/sim.yaml", "--seconds", "1.5"]
    argv += ["--rate", "200", "500", "--tick", "empty"]
    child = pexpect.spawn(GRIPPERD[0], [*GRIPPERD[1:], *argv], cwd=ROOT, encoding="utf-8")
    child.expect(r"\rlatency-test: \d+\.\d / 3\.0 s \(\d+ %\), (200|500) Hz, rate [12] of 2, ")
    child.expect(r"\r\x1b\[K")  # cleared before the results
    child.expect("gripperd latency-test: config/sim.yaml")
    child.expect(pexpect.EOF, timeout=120)
    child.close()
    assert child.exitstatus == 0
    child = pexpect.spawn(
        GRIPPERD[0], [*GRIPPERD[1:], *argv, "--quiet"], cwd=ROOT, encoding="utf-8", timeout=120
    )
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 0
    assert "gripperd latency-test: " in child.before
    assert "latency-test: " not in child.before.replace("gripperd latency-test: ", "")


def test_progress_in_a_log_says_it_is_alive() -> None:
    """Not a terminal (systemd, a log): a plain line now and then, stdout untouched."""
    r = _run("--config", "config/sim.yaml", "--seconds", "7", "--rate", "200", "--tick", "empty")
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("latency-test: ")]
    assert lines, r.stderr
    for line in lines:
        assert re.fullmatch(r"latency-test: \d+\.\d / 7\.0 s \(\d+ %\), 200 Hz, \d+ s left", line)
    assert "latency-test: " not in r.stdout.replace("gripperd latency-test: ", "")


def test_json_several_rates_empty_tick() -> None:
    r = _run(
        "--config",
        "config/sim.yaml",
        "--seconds",
        "0.5",
        "--rate",
        "1000",
        "5000",
        "--tick",
        "empty",
        "--json",
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert set(out) >= {
        "config",
        "machine",
        "tick",
        "loop",
        "realtime",
        "runs",
        "rule",
        "recommendation",
        "recommended_rate_hz",
        "warnings",
    }
    assert set(out["machine"]) >= {"cpu", "cpus", "kernel", "python", "date"}
    assert out["tick"] == "empty"
    assert [run["rate_hz"] for run in out["runs"]] == [1000.0, 5000.0]
    for run in out["runs"]:
        assert run["ticks"] == round(0.5 * run["rate_hz"])
        assert run["lateness_p50_us"] <= run["lateness_p99_us"] <= run["lateness_p999_us"]
        assert run["lateness_p999_us"] <= run["lateness_max_us"]
        assert run["overruns"] >= 0
    rec = out["recommendation"]
    worst = max(run["lateness_max_us"] for run in out["runs"])
    assert rec["max_lateness_us"] == pytest.approx(round(worst, 1))
    assert rec["compute_p99_us"] > 0  # measured in unpaced ticks
    assert rec["safety_factor"] == FACTOR
    assert out["recommended_rate_hz"] == _rule(rec["max_lateness_us"], rec["compute_p99_us"])
    assert math.isclose(
        rec["budget_us"], FACTOR * (rec["max_lateness_us"] + rec["compute_p99_us"]), rel_tol=1e-9
    )
    assert out["realtime"]["applied"].keys() >= {"gc_freeze"}  # config/sim.yaml's default


def test_refused_realtime_setup_is_a_warning(tmp_path: Path) -> None:
    cfg = tmp_path / "rt.yaml"
    cfg.write_text(
        (ROOT / "config" / "sim.yaml").read_text() + "\nrealtime:\n  cpu_affinity: [999]\n"
    )
    r = _run("--config", str(cfg), "--seconds", "0.3")
    assert r.returncode == 0, r.stderr
    assert "real-time set-up refused: CPU affinity 999 refused: no CPU 999" in r.stdout
    assert "warning: the real-time set-up was refused in part" in r.stdout
    assert "realtime_refused" in r.stderr  # the daemon's one warning event


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--config", "config/sim.yaml", "--seconds", "0"], "--seconds must be"),
        (["--config", "config/sim.yaml", "--seconds", "nan"], "--seconds must be"),
        (["--config", "config/sim.yaml", "--rate", "-5"], "--rate must be"),
        (["--config", "config/sim.yaml", "--rate", "1e9"], "--rate must be"),
        (["--config", "config/sim.yaml", "--seconds", "0.0001"], "not even one tick"),
        (["--config", "config/sim.yaml", "--rate", "fast"], "invalid float value"),
        (["--config", "config/sim.yaml", "--tick", "busy"], "invalid choice"),
        (["--seconds", "1"], "--config"),
    ],
)
def test_bad_arguments_exit_2_without_traceback(args: list[str], message: str) -> None:
    r = _run(*args)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert message in r.stderr
    assert r.stdout == ""


def test_fifo_with_a_whole_period_spin_is_refused(tmp_path: Path) -> None:
    cfg = tmp_path / "fifo.yaml"
    cfg.write_text(
        (ROOT / "config" / "sim.yaml").read_text()
        + "\nrealtime:\n  sched_fifo_priority: 10\nloop:\n  sleep: sleep_spin\n  spin_s: 0.0001\n"
    )
    r = _run("--config", str(cfg), "--rate", "20000", "--seconds", "0.1")
    assert r.returncode == 2
    assert "never sleeps" in r.stderr
    assert "Traceback" not in r.stderr
