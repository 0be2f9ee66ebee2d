"""``gripperd sweep``: the grid, the rows, resuming, Ctrl-C, and agreement with ``simulate``.

The end-to-end tests run the real command in a process, on local workers and on a Dask
cluster the test starts; the agreement test runs ``gripperd simulate`` by hand for two
grid points and checks that ``results.csv`` and ``summary.md`` say what it says.
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from gripperd.config.settings import Setting
from gripperd.progress import Progress
from gripperd.sweep.grid import (
    MAX_SEED,
    Axis,
    Run,
    SweepUsageError,
    check_axes,
    parse_axis,
    parse_seeds,
    product,
)
from gripperd.sweep.results import ResultsFile, columns
from gripperd.sweep.summary import number_text
from gripperd.sweep.task import FIGURES, HAND_FIGURES
from tests.daemon_harness import GRIPPERD, ROOT, run_gripperd

STEP = "config/scenarios/step.yaml"
CONFIG = "config/sim.yaml"


# -- the grid --------------------------------------------------------------------------------


def test_an_axis_is_a_key_and_its_yaml_values() -> None:
    assert parse_axis("control.c_per_s=40, 60,80") == Axis("control.c_per_s", ("40", "60", "80"))
    assert parse_axis("estimator.kind=sosm,levant").values == ("sosm", "levant")


@pytest.mark.parametrize(
    ("argument", "says"),
    [
        ("control.c_per_s", "expected KEY=V1,V2"),
        ("control.c_per_s=", "expected KEY=V1,V2"),
        ("control.c_per_s=40,,60", "an empty value"),
        ("control.c_per_s=40,40", "a value given twice"),
        ("1control=3", "is not a dotted key"),
        ("hal.sim.seed=1,2", "with --seeds"),
    ],
)
def test_a_bad_axis_is_a_usage_error_naming_the_option(argument: str, says: str) -> None:
    with pytest.raises(SweepUsageError) as err:
        parse_axis(argument)
    assert str(err.value).startswith(f"--grid {argument}")
    assert says in str(err.value)
    assert err.value.exit_code == 2


def test_seeds_are_ranges_and_lists_each_once_in_order() -> None:
    assert parse_seeds("1-3") == (1, 2, 3)
    assert parse_seeds("5,1-3,2") == (5, 1, 2, 3)
    assert parse_seeds(f"{MAX_SEED}") == (MAX_SEED,)
    for bad in ("3-1", "-1", "x", "1-", f"{MAX_SEED + 1}", "1-5000"):
        with pytest.raises(SweepUsageError, match="--seeds"):
            parse_seeds(bad)


def test_the_runs_are_the_product_with_the_seed_fastest() -> None:
    axes = [Axis("a.x", ("1", "2")), Axis("b.y", ("p", "q"))]
    runs = product(axes, (7, 8))
    assert runs[:3] == [Run(("1", "p"), 7), Run(("1", "p"), 8), Run(("1", "q"), 7)]
    assert len(runs) == 8
    assert len(set(runs)) == 8
    assert product([], (1, 2)) == [Run((), 1), Run((), 2)]


def test_one_key_in_two_axes_is_refused() -> None:
    with pytest.raises(SweepUsageError, match="the same key in two"):
        check_axes([Axis("a.x", ("1",)), Axis("a.x", ("2",))], [Setting("b.y", "1")])


def test_the_progress_of_runs_is_a_bar_a_count_a_rate_and_the_time_left() -> None:
    now = [0.0]
    p = Progress("sweep", 40, stream=io.StringIO(), tty=True, clock=lambda: now[0], unit="runs")
    now[0] = 10.0
    text = p.text(10)
    assert text.startswith("sweep: [######" + "." * 18 + "] 10 / 40 runs (25 %)")
    assert "1 runs/s" in text
    assert "30 s left" in text


# -- results.csv -----------------------------------------------------------------------------


def _row(value: float) -> dict[str, object]:
    return dict.fromkeys(FIGURES, value) | {"fault": "", "error": ""}


def test_rows_read_back_and_a_line_cut_short_is_run_again(tmp_path: Path) -> None:
    results = ResultsFile(tmp_path, ["control.c_per_s"])
    results.start([])
    a, b = Run(("40",), 1), Run(("60",), 1)
    results.append(a, _row(0.1 + 0.2))  # not a round number: the file keeps every digit
    results.append(b, _row(2.0))
    with results.path.open("a") as f:
        f.write("80,1,ok,,,0.6,12")  # the last line, cut when the machine stopped
    again = ResultsFile(tmp_path, ["control.c_per_s"])
    again.load()
    assert set(again.rows) == {a, b}
    assert again.rows[a]["rms_error_deg"] == 0.1 + 0.2
    assert again.rows[b]["status"] == "ok"


def test_another_sweeps_columns_are_refused(tmp_path: Path) -> None:
    (tmp_path / "results.csv").write_text(",".join(columns(["a.x"])) + "\n")
    with pytest.raises(SweepUsageError, match="another sweep"):
        ResultsFile(tmp_path, ["b.y"]).load()


# -- the command, end to end ------------------------------------------------------------------


def _sweep_args(out: Path, *extra: str) -> list[str]:
    return ["sweep", "--config", CONFIG, "--scenario", STEP, "--out", str(out), *extra]


def _csv(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.open()))


def _simulate(tmp: Path, *settings: str) -> dict[str, object]:
    out = tmp / "_".join(s.replace("=", "-") for s in settings)
    args = ["simulate", "--config", CONFIG, "--scenario", STEP, "--out", str(out), "--no-plot"]
    for s in settings:
        args += ["--set", s]
    r = run_gripperd(*args)
    assert r.returncode == 0, r.stderr
    summary: dict[str, object] = json.loads((out / "summary.json").read_text())
    return summary


#: The figures that depend on the machine's speed, not on the simulation.
TIMING = ("realtime_factor", "wall_s")


@pytest.mark.process
@pytest.mark.slow
def test_the_sweep_agrees_with_simulate_run_by_hand_for_two_grid_points(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    grid = ["--grid", "control.c_per_s=40,80", "--grid", "control.integral_gain_per_s2=0,400"]
    r = run_gripperd(*_sweep_args(out, *grid, "--seeds", "1-2", "--jobs", "2", "--no-plot"))
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("sweep: 8 of 8 runs (8 ok, 0 faulted, 0 failed; 0 from an earlier")
    assert r.stderr == ""  # not a terminal: no progress bar
    rows = {
        (x["control.c_per_s"], x["control.integral_gain_per_s2"], x["seed"]): x
        for x in _csv(out / "results.csv")
    }
    assert len(rows) == 8
    summary_md = (out / "summary.md").read_text()
    for c, ki in (("40", "0"), ("80", "400")):
        by_seed = []
        for seed in ("1", "2"):
            ref = _simulate(
                tmp_path,
                f"control.c_per_s={c}",
                f"control.integral_gain_per_s2={ki}",
                f"hal.sim.seed={seed}",
            )
            row = rows[(c, ki, seed)]
            fingers = ref["fingers"]
            assert isinstance(fingers, dict)
            for f in range(3):
                for name, value in fingers[str(f)].items():
                    got = row[f"f{f}_{name}"]
                    assert (float(got) if got else None) == value, (c, ki, seed, f, name)
            assert float(row["duration_s"]) == ref["duration_s"]
            rms = [fingers[str(f)]["rms_error_deg"] for f in range(3)]
            by_seed.append(sum(rms) / 3)
        # summary.md: the mean over the seeds (min-max), of the mean over the fingers
        mean = number_text(sum(by_seed) / 2)
        lo, hi = number_text(min(by_seed)), number_text(max(by_seed))
        line = next(
            ln for ln in summary_md.splitlines() if ln.startswith("| ") and f"| {c} | {ki} |" in ln
        )
        cells = [x.strip() for x in line.strip("|").split("|")]
        rms_cell = cells[4 + list(HAND_FIGURES).index("rms_error_deg")]
        assert rms_cell == (mean if lo == hi else f"{mean} ({lo}-{hi})")
    # best first: the ranks follow the mean RMS error
    ranked = [ln for ln in summary_md.splitlines() if ln.startswith("| ") and ln[2].isdigit()]
    means = [float(ln.split("|")[5].split()[0]) for ln in ranked]
    assert means == sorted(means)
    assert len(means) == 4


@pytest.mark.process
def test_a_run_that_cannot_load_is_a_row_with_its_error_and_the_others_run(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    r = run_gripperd(*_sweep_args(out, "--grid", "control.c_per_s=40,-5", "--jobs", "1"))
    assert r.returncode == 1  # a run failed
    assert "Traceback" not in r.stderr
    assert (
        "grid point control.c_per_s=-5: --grid control.c_per_s=-5: control.c_per_s: must be > 0"
        in r.stderr
    )
    rows = {x["control.c_per_s"]: x for x in _csv(out / "results.csv")}
    assert rows["40"]["status"] == "ok"
    assert float(rows["40"]["rms_error_deg"]) > 0
    assert rows["-5"]["status"] == "error"
    assert "must be > 0" in rows["-5"]["error"]
    assert "## Failed runs" in (out / "summary.md").read_text()
    assert (out / "plot_control.c_per_s.png").stat().st_size > 1000


@pytest.mark.process
def test_a_directory_of_another_sweep_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    assert (
        run_gripperd(*_sweep_args(out, "--grid", "control.c_per_s=40", "--no-plot")).returncode == 0
    )
    r = run_gripperd(*_sweep_args(out, "--grid", "control.rate_hz=1000", "--no-plot"))
    assert r.returncode == 2
    assert f"{out} holds another sweep (keys differ)" in r.stderr


@pytest.mark.process
def test_usage_errors_name_the_option_without_a_traceback(tmp_path: Path) -> None:
    for extra, says in (
        (["--grid", "control.c_per_s=40,"], "--grid control.c_per_s=40,: an empty value"),
        (["--seeds", "9-1"], "--seeds 9-1"),
        (["--jobs", "0"], "--jobs"),
        (["--scheduler", "tcp://127.0.0.1:9", "--seeds", "1"], "cannot reach the Dask scheduler"),
    ):
        r = run_gripperd(*_sweep_args(tmp_path / "x", *extra), timeout_s=60)
        assert r.returncode in (1, 2), (extra, r.stderr)
        assert says in r.stderr, (extra, r.stderr)
        assert "Traceback" not in r.stderr, (extra, r.stderr)


def _wait_for_rows(path: Path, n: int, proc: subprocess.Popen[str], timeout_s: float = 120) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and len(path.read_text().splitlines()) >= n + 1:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError(f"{path}: fewer than {n} rows after {timeout_s} s")


@pytest.mark.process
@pytest.mark.slow
def test_ctrl_c_keeps_what_is_done_and_the_same_sweep_resumes(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    # 80 runs of the circle (4000 ticks each): seconds of work, so that the interrupt,
    # sent as soon as 3 rows are on disk, comes long before the end
    args = [
        *GRIPPERD,
        "sweep",
        "--config",
        CONFIG,
        "--scenario",
        "config/scenarios/circle.yaml",
        "--out",
        str(out),
        "--grid",
        "control.c_per_s=40,60",
        "--seeds",
        "1-40",
        "--jobs",
        "2",
        "--no-plot",
    ]
    total = 80
    proc = subprocess.Popen(
        args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    _wait_for_rows(out / "results.csv", 3, proc)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    before = _csv(out / "results.csv")
    assert 3 <= len(before) < total
    assert all(x["status"] == "ok" for x in before)  # whole rows, none cut
    assert f"interrupted with {len(before)} of {total} runs done" in stderr
    assert "summary.md" in stdout  # the summary of what is done
    assert f"{len(before)} of {total} runs done" in (out / "summary.md").read_text()
    r = run_gripperd(*args[len(GRIPPERD) :])
    assert r.returncode == 0, r.stderr
    assert f"{len(before)} from an earlier run of this sweep" in r.stdout
    after = _csv(out / "results.csv")
    assert len(after) == total
    assert after[: len(before)] == before  # kept as they were
    runs = {(x["control.c_per_s"], x["seed"]) for x in after}
    assert runs == {(c, str(s)) for c in ("40", "60") for s in range(1, 41)}


@pytest.mark.process
def test_a_progress_bar_on_a_terminal_and_none_with_quiet(tmp_path: Path) -> None:
    import pexpect  # type: ignore[import-untyped]  # noqa: PLC0415

    argv = _sweep_args(tmp_path / "x", "--grid", "control.c_per_s=40,60", "--no-plot")
    for quiet in (False, True):
        child = pexpect.spawn(
            GRIPPERD[0],
            [*GRIPPERD[1:], *argv, *(["--quiet"] if quiet else [])],
            cwd=ROOT,
            encoding="utf-8",
            timeout=120,
        )
        child.expect(pexpect.EOF)
        child.close()
        assert child.exitstatus == 0, child.before
        bar = re.search(r"\rsweep: \[\.{24}\] 0 / 2 runs \(0 %\), - runs/s, \? left", child.before)
        assert (bar is None) == quiet, child.before
        assert "sweep: 2 of 2 runs" in child.before


@pytest.fixture(scope="module")
def dask_scheduler() -> Iterator[str]:
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    )
    try:
        yield str(cluster.scheduler_address)
    finally:
        cluster.close()


@pytest.mark.process
@pytest.mark.slow
def test_the_same_sweep_on_a_local_dask_cluster_gives_the_same_rows(
    tmp_path: Path, dask_scheduler: str
) -> None:
    grid = ["--grid", "control.c_per_s=40,80", "--seeds", "1-2", "--no-plot"]
    local = run_gripperd(*_sweep_args(tmp_path / "local", *grid, "--jobs", "2"))
    assert local.returncode == 0, local.stderr
    dask = run_gripperd(*_sweep_args(tmp_path / "dask", *grid, "--scheduler", dask_scheduler))
    assert dask.returncode == 0, dask.stderr
    assert f"on the Dask scheduler at {dask_scheduler}" in dask.stdout

    def rows(name: str) -> dict[tuple[str, str], dict[str, str]]:
        return {
            (x["control.c_per_s"], x["seed"]): {k: v for k, v in x.items() if k not in TIMING}
            for x in _csv(tmp_path / name / "results.csv")
        }

    assert rows("dask") == rows("local")
    assert len(rows("dask")) == 4
    # the local sweep grows on the cluster: only the new seed's runs go there
    more = ["--grid", "control.c_per_s=40,80", "--seeds", "1-3", "--no-plot"]
    grown = run_gripperd(*_sweep_args(tmp_path / "local", *more, "--scheduler", dask_scheduler))
    assert grown.returncode == 0, grown.stderr
    assert "sweep: 6 of 6 runs (6 ok, 0 faulted, 0 failed; 4 from an earlier run" in grown.stdout
    assert len(rows("local")) == 6


def test_the_interpreter_is_this_one() -> None:  # the e2e tests run this checkout's gripperd
    assert GRIPPERD[0] == sys.executable
    assert os.path.isdir(ROOT / "gripperd" / "sweep")
