"""The real-time set-up: applied where permitted, refused with the OS's reason otherwise.

Settings are applied for real and put back (``undo_realtime``) within each test; the
autouse fixture checks that no test leaves the process in SCHED_FIFO, pinned, locked or
frozen.  Refusals are real too: a forked child drops to user ``nobody`` (when run as
root) and lets the kernel refuse.
"""

from __future__ import annotations

import gc
import json
import os
import pwd
import resource
from collections.abc import Iterator
from typing import Any

import pytest
import structlog
from structlog.testing import capture_logs

from gripperd.config.loader import load_text
from gripperd.daemon import realtime
from gripperd.daemon.config import RealtimeConfig
from gripperd.daemon.realtime import (
    RealtimeReport,
    apply_realtime,
    undo_realtime,
    warn_refusals,
)
from gripperd.errors import ConfigError

NOTHING = RealtimeConfig(gc_freeze=False)


def _vm_locked_kib() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmLck:"):
                return int(line.split()[1])
    return 0


def _state() -> tuple[int, int, set[int], int]:
    return (
        os.sched_getscheduler(0),
        os.sched_getparam(0).sched_priority,
        os.sched_getaffinity(0),
        gc.get_freeze_count(),
    )


@pytest.fixture(autouse=True)
def _leaves_process_as_found() -> Iterator[None]:
    before = _state()
    yield
    after = _state()
    if after != before:  # put it back anyway, then fail
        os.sched_setscheduler(0, before[0], os.sched_param(before[1]))
        os.sched_setaffinity(0, before[2])
        gc.unfreeze()
    assert after == before


def _applied_or_skip(report: RealtimeReport, key: str) -> None:
    if key in report.refused:
        undo_realtime(report)
        pytest.skip(f"not permitted here: {report.refused[key]}")
    assert key in report.applied


@pytest.mark.slow
def test_defaults_only_freeze_the_gc() -> None:
    cfg = RealtimeConfig()
    assert cfg.sched_fifo_priority == 0
    assert cfg.cpu_affinity is None
    assert not cfg.lock_memory
    assert cfg.gc_freeze
    sched = os.sched_getscheduler(0)
    report = apply_realtime(cfg)
    try:
        assert set(report.applied) == {"gc_freeze"}
        assert report.ok
        assert os.sched_getscheduler(0) == sched
    finally:
        undo_realtime(report)


def test_sched_fifo_applied_when_permitted() -> None:
    report = apply_realtime(RealtimeConfig(sched_fifo_priority=10, gc_freeze=False))
    _applied_or_skip(report, "sched_fifo_priority")
    try:
        assert os.sched_getscheduler(0) == os.SCHED_FIFO
        assert os.sched_getparam(0).sched_priority == 10
        assert "SCHED_FIFO priority 10" in report.applied["sched_fifo_priority"]
    finally:
        undo_realtime(report)
    assert os.sched_getscheduler(0) != os.SCHED_FIFO


def test_cpu_affinity_pins_every_thread_and_is_restored() -> None:
    before = os.sched_getaffinity(0)
    cpu = min(before)
    report = apply_realtime(RealtimeConfig(cpu_affinity=(cpu,), gc_freeze=False))
    _applied_or_skip(report, "cpu_affinity")
    try:
        for tid in os.listdir("/proc/self/task"):
            assert os.sched_getaffinity(int(tid)) == {cpu}
    finally:
        undo_realtime(report)
    assert os.sched_getaffinity(0) == before


@pytest.mark.slow
def test_lock_memory_applied_when_permitted() -> None:
    report = apply_realtime(RealtimeConfig(lock_memory=True, gc_freeze=False))
    _applied_or_skip(report, "lock_memory")
    try:
        assert _vm_locked_kib() > 0
    finally:
        undo_realtime(report)
    assert _vm_locked_kib() == 0


@pytest.mark.slow
def test_gc_freeze_moves_start_up_objects_out_of_the_collector() -> None:
    report = apply_realtime(RealtimeConfig(gc_freeze=True))
    try:
        assert gc.get_freeze_count() > 0
        assert gc.isenabled()  # frozen, not disabled: cycles made in the loop still go
        assert "gc_freeze" in report.applied
    finally:
        undo_realtime(report)
    assert gc.get_freeze_count() == 0


def test_cpu_that_does_not_exist_is_refused_with_a_reason() -> None:
    before = os.sched_getaffinity(0)
    missing = (os.cpu_count() or 1) + 7
    report = apply_realtime(RealtimeConfig(cpu_affinity=(0, missing), gc_freeze=False))
    reason = report.refused["cpu_affinity"]
    assert f"no CPU {missing}" in reason
    assert "refused" in reason
    assert "cpu_affinity" not in report.applied
    assert os.sched_getaffinity(0) == before  # not pinned to the CPUs that do exist


def test_one_warning_lists_every_refusal() -> None:
    report = RealtimeReport(
        applied={"gc_freeze": "gc.freeze()"},
        refused={
            "lock_memory": "mlockall(MCL_CURRENT | MCL_FUTURE) refused: Cannot allocate memory",
            "sched_fifo_priority": "SCHED_FIFO priority 80 refused: Operation not permitted",
        },
    )
    with capture_logs() as events:
        assert warn_refusals(report, structlog.get_logger("test"))
    assert len(events) == 1
    (event,) = events
    assert event["log_level"] == "warning"
    assert event["event"] == "realtime_refused"
    assert event["refused"] == report.refused
    assert event["summary"].startswith("SCHED_FIFO priority 80 refused")  # config order
    assert "Cannot allocate memory" in event["summary"]
    assert event["applied"] == ["gc_freeze"]


def test_no_warning_when_nothing_was_refused() -> None:
    with capture_logs() as events:
        assert not warn_refusals(RealtimeReport(applied={"gc_freeze": "x"}), structlog.get_logger())
    assert events == []


def test_report_as_dict_is_json() -> None:
    report = apply_realtime(NOTHING)
    assert json.loads(json.dumps(report.as_dict())) == {"applied": {}, "refused": {}}


def _child_as_unprivileged_user(cfg: RealtimeConfig) -> dict[str, Any]:
    """Fork; in the child drop root to ``nobody``, apply ``cfg``, send back the report.

    A fork, not a new interpreter: the interpreter may live where ``nobody`` cannot read
    it.  Everything the child needs is imported (and libc loaded) before the fork.  The
    child lowers its RLIMIT_MEMLOCK to 64 KiB (any process may lower a limit), so that
    mlockall of a whole Python process is refused whatever the host's default.
    """
    realtime._libc()
    dropped = False
    if os.geteuid() == 0:
        try:
            nobody = pwd.getpwnam("nobody")
        except KeyError:
            pytest.skip("no user 'nobody' to drop to")
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        status = 0
        try:
            os.close(read_fd)
            resource.setrlimit(resource.RLIMIT_MEMLOCK, (64 * 1024, 64 * 1024))
            if os.geteuid() == 0:
                try:
                    os.setgroups([])
                    os.setgid(nobody.pw_gid)
                    os.setuid(nobody.pw_uid)
                    dropped = True
                except PermissionError:
                    pass  # root without CAP_SETUID (a container): unprivileged already
            report = apply_realtime(cfg)
            with capture_logs() as events:
                warn_refusals(report, structlog.get_logger("child"))
            sent = {
                "report": report.as_dict(),
                "events": events,
                "uid": os.getuid(),
                "dropped": dropped,
                "went_on": True,
            }
            undo_realtime(report)
            os.write(write_fd, json.dumps(sent).encode())
        except BaseException as exc:
            os.write(write_fd, json.dumps({"error": repr(exc)}).encode())
            status = 1
        finally:
            os._exit(status)
    os.close(write_fd)
    chunks = []
    while chunk := os.read(read_fd, 65536):
        chunks.append(chunk)
    os.close(read_fd)
    _, status = os.waitpid(pid, 0)
    out: dict[str, Any] = json.loads(b"".join(chunks))
    if "error" in out:
        pytest.skip(f"could not run an unprivileged child here: {out['error']}")
    assert os.waitstatus_to_exitcode(status) == 0
    return out


@pytest.mark.slow
def test_unprivileged_process_gets_refusals_with_the_os_reason_and_goes_on() -> None:
    cfg = RealtimeConfig(
        sched_fifo_priority=80,
        cpu_affinity=((os.cpu_count() or 1) + 3,),
        lock_memory=True,
        gc_freeze=True,
    )
    out = _child_as_unprivileged_user(cfg)
    assert out["went_on"]
    refused = out["report"]["refused"]
    applied = out["report"]["applied"]
    if not out["dropped"] and "sched_fifo_priority" in applied:
        pytest.skip("the child kept its privileges (not root, but CAP_SYS_NICE or RTPRIO)")
    assert refused["sched_fifo_priority"].startswith(
        "SCHED_FIFO priority 80 refused: Operation not permitted (needs CAP_SYS_NICE"
    )
    if out["dropped"] or "lock_memory" in refused:
        assert refused["lock_memory"].startswith(
            "mlockall(MCL_CURRENT | MCL_FUTURE) refused: Cannot allocate memory"
            " (the process is larger than RLIMIT_MEMLOCK, 64 KiB"
        )
    assert "no CPU" in refused["cpu_affinity"]
    assert "gc_freeze" in applied  # the rest still applied
    warnings = [e for e in out["events"] if e["log_level"] == "warning"]
    assert len(warnings) == 1
    assert warnings[0]["refused"] == refused
    for reason in refused.values():
        assert reason in warnings[0]["summary"]


@pytest.mark.parametrize(
    ("yaml_text", "message"),
    [
        ("sched_fifo_priority: 100", "sched_fifo_priority"),
        ("sched_fifo_priority: -1", "sched_fifo_priority"),
        ("cpu_affinity: [-1]", "cpu_affinity"),
        ("cpu_affinity: []", "at least one CPU"),
        ("lock_memory: 1", "true or false"),
    ],
)
def test_config_bounds(yaml_text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_text(RealtimeConfig, yaml_text, "rt.yaml")


def test_config_from_yaml() -> None:
    cfg = load_text(
        RealtimeConfig,
        "sched_fifo_priority: 80\ncpu_affinity: [1]\nlock_memory: true\ngc_freeze: false\n",
        "rt.yaml",
    )
    assert cfg == RealtimeConfig(80, (1,), True, False)
    assert load_text(RealtimeConfig, "cpu_affinity: null", "rt.yaml").cpu_affinity is None
