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
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from gripperd.config.settings import Setting
from gripperd.errors import GripperdError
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
from gripperd.sweep.pools import DaskPool, SchedulerAddressError
from gripperd.sweep.results import ResultsFile, check_identity, columns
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


def test_a_line_cut_inside_its_last_number_is_not_a_row(tmp_path: Path) -> None:
    results = ResultsFile(tmp_path, ["control.c_per_s"])
    results.start([])
    results.append(Run(("40",), 1), _row(1.5))
    whole = results.path.read_text()
    results.path.write_text(whole + whole.splitlines()[1][:-2])  # "...,1.5" cut to "...,1"
    again = ResultsFile(tmp_path, ["control.c_per_s"])
    again.load()
    assert list(again.rows) == [Run(("40",), 1)]


def test_a_row_with_an_unknown_status_is_refused_with_its_line(tmp_path: Path) -> None:
    results = ResultsFile(tmp_path, ["a.x"])
    results.start([])
    results.append(Run(("1",), 1), _row(1.0))
    results.path.write_text(results.path.read_text().replace(",ok,", ",weird,"))
    with pytest.raises(GripperdError, match=r"results.csv:2: status 'weird' is not one of"):
        ResultsFile(tmp_path, ["a.x"]).load()


def test_a_figure_that_is_not_a_number_is_kept_as_none_as_the_file_has_it(
    tmp_path: Path,
) -> None:
    results = ResultsFile(tmp_path, ["a.x"])
    results.start([])
    results.append(Run(("1",), 1), _row(float("nan")))
    assert results.rows[Run(("1",), 1)]["rms_error_deg"] is None
    again = ResultsFile(tmp_path, ["a.x"])
    again.load()
    assert again.rows == results.rows


def test_a_swept_key_named_like_a_column_is_refused() -> None:
    with pytest.raises(SweepUsageError, match="--grid status: the name of a column"):
        columns(["status"])


def test_a_directory_is_one_sweeps_at_a_time(tmp_path: Path) -> None:
    first = ResultsFile(tmp_path, ["a.x"])
    first.lock()
    with pytest.raises(SweepUsageError, match="in use by another gripperd sweep"):
        ResultsFile(tmp_path, ["a.x"]).lock()


def test_an_identity_that_is_not_a_mapping_is_refused(tmp_path: Path) -> None:
    (tmp_path / "sweep.json").write_text("[1]")
    with pytest.raises(GripperdError, match="not a sweep's identity"):
        check_identity(tmp_path, {"keys": []})


def test_the_paths_are_not_compared_the_contents_are(tmp_path: Path) -> None:
    same = {"config": "config/sim.yaml", "config_sha256": "a", "keys": ["x"]}
    check_identity(tmp_path, same)
    check_identity(tmp_path, {**same, "config": "./config/sim.yaml"})  # the same file
    with pytest.raises(SweepUsageError, match=r"\(config_sha256 differ\)"):
        check_identity(tmp_path, {**same, "config_sha256": "b"})


def test_a_huge_grid_is_refused_before_any_run_is_made() -> None:
    axes = [Axis(f"k.x{i}", tuple(str(v) for v in range(1000))) for i in range(3)]
    with pytest.raises(SweepUsageError, match="1000000000 runs, at most"):
        product(axes, (1,))


@pytest.mark.parametrize(
    "address", ["", "foo", "http://x:1", "tcp://[::1", "ucx://h:1", "tcp://h:0", "tcp://h:x"]
)
def test_a_scheduler_address_is_checked_before_any_connection(address: str) -> None:
    with pytest.raises(SchedulerAddressError, match="--scheduler"):
        DaskPool(address)
    DaskPool("tcp://10.0.0.5:8786")  # no connection until entered
    DaskPool("tls://scheduler.example:8786")


def test_a_resumed_sweeps_rate_counts_only_the_runs_of_this_run() -> None:
    now = [0.0]
    p = Progress("sweep", 80, stream=io.StringIO(), tty=True, clock=lambda: now[0], unit="runs")
    p.restart(70)  # 70 rows from the earlier run
    now[0] = 5.0
    text = p.text(75)
    assert "1 runs/s" in text
    assert "5 s left" in text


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


def _circle(tmp: Path, duration_s: float) -> Path:
    """The shipped circle, turning for ``duration_s``: runs of a chosen length."""
    text = (ROOT / "config" / "scenarios" / "circle.yaml").read_text()
    path = tmp / f"circle_{duration_s:g}s.yaml"
    path.write_text(text.replace("duration_s: 2.0", f"duration_s: {duration_s}"))
    return path


def _group_sweep(out: Path, scenario: Path, *extra: str) -> subprocess.Popen[str]:
    """The sweep in a process group of its own, as a shell's foreground job: a signal to
    the group reaches its workers too, as Ctrl-C on a terminal does."""
    args = ["sweep", "--config", CONFIG, "--scenario", str(scenario), "--out", str(out)]
    return subprocess.Popen(
        [*GRIPPERD, *args, "--no-plot", *extra],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _workers(pid: int) -> list[int]:
    """The sweep's worker processes (spawned interpreters, not the resource tracker)."""
    try:
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return []
    found = []
    for child in children:
        try:
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
        except OSError:
            continue
        if b"spawn_main" in cmdline:
            found.append(int(child))
    return found


def _cpu_s(pid: int) -> float:
    """CPU time of process ``pid`` so far [s] (user + system; 0 once it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime


def _session_empty(sid: int, timeout_s: float = 20.0) -> bool:
    """Whether session ``sid`` has no process left within ``timeout_s`` (the resource
    tracker of multiprocessing ends a moment after the command)."""
    deadline = time.monotonic() + timeout_s
    while _session_alive(sid):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def _session_alive(sid: int) -> list[int]:
    """Processes still in session ``sid``."""
    alive = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[3]) == sid:  # field 6 of stat: the session
            alive.append(int(stat.parent.name))
    return alive


def _wait_for(
    what: Callable[[], object], proc: subprocess.Popen[str], timeout_s: float = 120
) -> None:
    deadline = time.monotonic() + timeout_s
    while not what():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, f"not within {timeout_s} s"
        time.sleep(0.02)


@pytest.mark.process
@pytest.mark.slow
def test_ctrl_c_on_the_group_keeps_the_runs_in_flight_without_a_traceback(
    tmp_path: Path,
) -> None:
    out = tmp_path / "sweep"
    proc = _group_sweep(
        out,
        _circle(tmp_path, 10.0),
        "--grid",
        "control.c_per_s=40,60",
        "--seeds",
        "1-20",
        "--jobs",
        "2",
    )
    _wait_for(
        lambda: len(_csv(out / "results.csv")) >= 2 if (out / "results.csv").exists() else False,
        proc,
    )
    rows_at_signal = len(_csv(out / "results.csv"))
    os.killpg(proc.pid, signal.SIGINT)
    _stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr  # nor from a worker: they ignore Ctrl-C
    waited = re.search(r"waiting for the (\d+) run\(s\) in flight", stderr)
    in_flight = int(waited.group(1)) if waited else 0
    assert in_flight <= 2
    rows = _csv(out / "results.csv")
    assert len(rows) >= rows_at_signal + in_flight  # those in flight ended as rows
    assert all(x["status"] == "ok" for x in rows)
    assert f"interrupted with {len(rows)} of 40 runs done" in stderr
    assert _session_empty(proc.pid), _session_alive(proc.pid)


@pytest.mark.process
@pytest.mark.slow
def test_a_second_ctrl_c_drops_the_runs_in_flight_at_once(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    # runs of minutes: only a stop that does not wait for them can end within the timeout
    proc = _group_sweep(out, _circle(tmp_path, 3000.0), "--seeds", "1-4", "--jobs", "2")
    # both workers simulating: more CPU time than starting a worker takes (< 1 s)
    _wait_for(lambda: len(_workers(proc.pid)) == 2, proc)
    _wait_for(lambda: min(_cpu_s(w) for w in _workers(proc.pid)) > 2.0, proc)
    assert proc.stderr is not None
    os.killpg(proc.pid, signal.SIGINT)
    line = proc.stderr.readline()  # the first line on stderr says what it waits for
    assert "sweep: stopping: waiting for the 2 run(s) in flight (Ctrl-C again" in line
    t0 = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)
    _stdout, stderr = proc.communicate(timeout=60)
    assert time.monotonic() - t0 < 30
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert "interrupted with 0 of 4 runs done" in stderr
    assert "0 of 4 runs done" in (out / "summary.md").read_text()
    assert _session_empty(proc.pid), _session_alive(proc.pid)  # no worker left behind


@pytest.mark.process
@pytest.mark.slow
def test_a_worker_that_dies_fails_its_run_alone(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    proc = _group_sweep(out, _circle(tmp_path, 20.0), "--seeds", "1-6", "--jobs", "2")
    _wait_for(lambda: len(_workers(proc.pid)) == 2, proc)
    victim = _workers(proc.pid)[0]
    os.kill(victim, signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=600)
    rows = _csv(out / "results.csv")
    assert len(rows) == 6, stderr  # no run lost
    failed = [x for x in rows if x["status"] == "error"]
    # It had its run (it gets one at its start), which fails alone; killed in the instant
    # between two runs, it had none, and a fresh worker takes the next.
    assert len(failed) <= 1
    assert proc.returncode == len(failed), stderr  # 1: a run failed
    if failed:
        assert "its process ended with exit status -9" in failed[0]["error"]
        assert "sweep: 6 of 6 runs (5 ok, 0 faulted, 1 failed" in stdout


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
