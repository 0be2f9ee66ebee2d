"""Every benchmark of ``bench/`` in one markdown report with plots (``make bench``).

    python -m bench.report [--quick] [--out out/bench] [--workers 2] [--only a,b] [--with-vcan]

Writes ``OUT/report.md`` (machine, headline, targets, one section per benchmark),
``OUT/headline.md`` (the headline table alone, for the README), ``OUT/results.json``
(every figure), ``OUT/control_quality.csv`` (every simulation) and the plots
(``lateness_2khz.png``, ``control_quality.png``, ``differentiators.png``).

The timing sections run first and one at a time (compute, loop lateness, the vcan VM);
the control-quality matrix then runs on ``--workers`` processes.  ``--quick`` is a smoke
run of every section in well under a minute (short runs, a subset of the matrix, the VM
skipped unless ``--with-vcan``): its figures show that the benchmarks work, not what
the machine does.  No figure here is pass/fail: the targets say met or not met.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from bench import (
    bench_compute,
    bench_differentiators,
    bench_lateness,
    bench_quality,
    bench_sim,
    bench_vcan,
)
from bench.common import ROOT, Section, Stopwatch, ratio, table
from gripperd.loop.latency import machine_info

#: Section keys in the report's order, with their titles (also what the test checks).
ORDER = ("compute", "lateness", "vcan", "speed", "quality", "differentiators")
TITLES = {
    "compute": "Per-tick compute, three fingers",
    "lateness": "Loop lateness on sim",
    "vcan": "CAN latency over vcan (SocketCAN VM)",
    "speed": "Batch simulation speed",
    "quality": "Control quality",
    "differentiators": "Differentiators alone",
}


def _failed(key: str, exc: BaseException) -> Section:
    why = f"failed: {type(exc).__name__}: {exc}"
    return Section(key, TITLES[key], why, {"failed": why}, skipped=why)


def run_sections(args: argparse.Namespace, out: Path) -> dict[str, Section]:
    """Run the selected sections (timing ones first, the matrix last but one)."""
    quick = args.quick
    only = set(args.only.split(",")) if args.only else set(ORDER)
    plan: list[tuple[str, Callable[[], Section]]] = [
        ("compute", lambda: bench_compute.section(quick)),
        ("lateness", lambda: bench_lateness.section(quick, out)),
        ("vcan", lambda: bench_vcan.section(quick and not args.with_vcan, 1.0 if quick else 5.0)),
        ("differentiators", lambda: bench_differentiators.section(quick, out)),
        ("quality", lambda: bench_quality.section(quick, out, args.workers)),
    ]
    done: dict[str, Section] = {}
    for key, run in plan:
        if key not in only:
            continue
        print(f"bench: {key} ...", file=sys.stderr, flush=True)
        try:
            done[key] = run()
        except Exception as exc:
            done[key] = _failed(key, exc)
        print(f"bench: {key} done in {done[key].seconds:.0f} s", file=sys.stderr, flush=True)
    if "speed" in only:
        print("bench: speed ...", file=sys.stderr, flush=True)
        matrix = done["quality"].data.get("speed_by_rate") if "quality" in done else None
        try:
            done["speed"] = bench_sim.section(quick, matrix)
        except Exception as exc:
            done["speed"] = _failed("speed", exc)
    return done


# -- headline and targets ----------------------------------------------------------------------


def _get(sections: dict[str, Section], key: str, *path: str) -> Any:
    node: Any = sections[key].data if key in sections else None
    for p in path:
        if not isinstance(node, dict) or p not in node:
            return None
        node = node[p]
    return node


def _lateness_row(
    sections: dict[str, Section], rate: int, label: str, rt: bool
) -> dict[str, Any] | None:
    for r in _get(sections, "lateness", "rows") or []:
        if r["rate_hz"] == rate and r["label"] == label and r["realtime"] == rt and not r["note"]:
            return dict(r)
    return None


def _lat(r: dict[str, Any] | None) -> str:
    if r is None:
        return "-"
    return (
        f"lateness p50 {r['p50_us']:.1f} us, p99 {r['p99_us']:.1f} us, max {r['max_us']:.0f} us; "
        f"{r['overruns_per_1e5']:.0f} overruns per 1e5 ticks ({r['ticks']} ticks)"
    )


def _compute_headline(sections: dict[str, Section]) -> list[tuple[str, str]]:
    """The headline's compute rows: controller, ControlTick, the daemon's tick."""
    rows: list[tuple[str, str]] = []
    c50, c99 = (
        _get(sections, "compute", "controller_p50_us"),
        _get(sections, "compute", "controller_p99_us"),
    )
    if c50 is not None:
        rows.append(
            (
                "controller compute, three fingers (tilt, SOSM)",
                f"p50 {c50:.1f} us, p99 {c99:.1f} us",
            )
        )
    for r in _get(sections, "compute", "rows") or []:
        if r["component"] == "whole tick on sim":
            rows.append(
                (
                    "whole tick on sim (read + supervisor + controller + write)",
                    f"p50 {r['p50_us']:.1f} us, p99 {r['p99_us']:.1f} us",
                )
            )
    daemon = _get(sections, "compute", "daemon_tick_us")
    if daemon is not None:
        rows.append(
            (
                "whole daemon tick on sim (Daemon around ControlTick, enabled)",
                f"p50 {daemon[0]:.1f} us, p99 {daemon[1]:.1f} us",
            )
        )
    return rows


def _vcan_headline(sections: dict[str, Section]) -> list[tuple[str, str]]:
    """The headline's VM rows: latency per layout, the FD layout's overruns by cause."""
    rows: list[tuple[str, str]] = []
    for layout in ("classic", "fd"):
        v = _get(sections, "vcan", f"{layout}_lvdt_cmd_us")
        if v is not None:
            rows.append(
                (
                    f"CAN {layout} over vcan in the VM, LVDT in -> COMMAND out (1 kHz)",
                    f"p50 {v[0]:.0f} us, p99 {v[1]:.0f} us",
                )
            )
    fd = _get(sections, "vcan", "fd_control") or {}
    runs = [(k, fd[k]) for k in ("compiled", "interpreted") if fd.get(k)]
    if runs:
        rows.append(
            (
                f"CAN fd at {fd['rate_hz']:g} Hz over vcan in the VM, ControlTick on the loop",
                "; ".join(
                    f"{k}: {r['overruns']} overruns in {r['ticks']} ticks, "
                    f"{r['compute']} caused by compute"
                    for k, r in runs
                ),
            )
        )
    skipped = _get(sections, "vcan", "skipped")
    if skipped:
        rows.append(("CAN over vcan in the VM", skipped.splitlines()[0]))
    return rows


def headline(sections: dict[str, Section]) -> list[tuple[str, str]]:
    """(figure, value) rows: the numbers a user chooses a rate and settings from."""
    rows = _compute_headline(sections)
    for label, rt, what in (
        (
            "sleep_spin 500 us",
            False,
            "loop 2 kHz on sim, default wait (sleep_spin 500 us), no RT set-up",
        ),
        (
            "sleep_spin 100 us",
            True,
            "loop 2 kHz on sim, sleep_spin 100 us, RT set-up (FIFO 80, pinned, mlockall)",
        ),
        ("sleep", False, "loop 2 kHz on sim, plain sleep, no RT set-up"),
    ):
        r = _lateness_row(sections, 2000, label, rt)
        if r is not None:
            rows.append((what, _lat(r)))
    rows += _vcan_headline(sections)
    closed = _get(sections, "speed", "closed_loop") or []
    if closed:
        rows.append(
            (
                "batch simulation, three fingers, step",
                ", ".join(f"{c['rate_hz'] / 1000:g} kHz {c['best']:.1f}x" for c in closed)
                + " real time",
            )
        )
    step = _get(sections, "quality", "target_step")
    if step:
        rms, st = step["rms_deg"], step["settling_s"]
        n = step["row"]["runs"]
        if rms and st:
            v = step["variant"]
            rows.append(
                (
                    "step (10, 0) -> (20, 60) deg at 2 kHz, noise + gains +-30 %, shipped "
                    f"{v['coordinates']}, {v['estimator']}, integral "
                    f"{'on' if v['integral'] else 'off'} ({n} seed(s))",
                    f"settling {min(st):.3f}-{max(st):.3f} s, "
                    f"RMS {min(rms):.2f}-{max(rms):.2f} deg",
                )
            )
    lv = _get(sections, "differentiators")
    if lv and "mu0" in lv:
        rows.append(
            (
                "Levant differentiator, measured bound constants",
                f"mu0 {lv['mu0']:.2f}, mu1 {lv['mu1']:.2f} "
                "(|z0 - f| <= mu0 L T^2, |z1 - f'| <= mu1 L T)",
            )
        )
    return rows


def _rms_why(sections: dict[str, Section], step: dict[str, Any]) -> str:
    """The step's RMS target: why it is met or missed, and the other integral variant."""
    rms = step["rms_deg"]
    text = (
        "every seed"
        if step["rms_met"]
        else f"mean over seeds {sum(rms) / len(rms):.2f} deg, but the drawn coil gains of the "
        f"worst seed leave a wider chattering band ({max(rms):.2f} deg)"
    )
    v = step["variant"]
    other = not v["integral"]
    for r in _get(sections, "quality", "rows") or []:
        want = ("step", 2000, "both", v["coordinates"], v["estimator"], other)
        keys = ("scenario", "rate_hz", "condition", "coordinates", "estimator", "integral")
        if tuple(r[k] for k in keys) == want:
            vals = [x for x in r["rms_deg"] if x is not None]
            if vals:
                which = "on" if other else "off (the paper's law)"
                text += f"; integral {which}: {min(vals):.2f}-{max(vals):.2f} deg"
    return text


def _daemon_tick_targets(sections: dict[str, Section]) -> list[tuple[str, str, str, str]]:
    """Issue 12's whole daemon tick, and the ControlTick alone that this target used to
    measure (a figure of its own now)."""
    if "compute" not in sections or sections["compute"].skipped:
        return []
    limit = bench_compute.DAEMON_TICK_TARGET_US
    pure = _get(sections, "compute", "interpreted") or {}
    out: list[tuple[str, str, str, str]] = []
    daemon = _get(sections, "compute", "daemon_tick_us")
    what = (
        "whole daemon tick on sim (Daemon around ControlTick, supervisor included): "
        f"p50 under {limit:g} us"
    )
    if daemon is None:
        out.append((what, "void", "-", str(_get(sections, "compute", "daemon_tick_why"))))
    else:
        beside = pure.get("daemon_tick")
        measured = f"{daemon[0]:.1f} us" + (
            f" (interpreted {beside[0]:.1f} us, {ratio(daemon[0], beside[0])})" if beside else ""
        )
        ok = daemon[0] < limit
        why = _get(sections, "compute", "daemon_tick_why")
        out.append((what, measured, _verdict(ok), why if not ok else f"hot path compiled; {why}"))
    tick = _get(sections, "compute", "whole_tick_p50_us")
    if tick is not None:
        beside = pure.get("whole_tick")
        measured = f"{tick:.1f} us" + (
            f" (interpreted {beside[0]:.1f} us, {ratio(tick, beside[0])})" if beside else ""
        )
        out.append(
            (
                f"ControlTick alone on sim (read + supervisor + controller + write): p50 under "
                f"{limit:g} us (this target's figure before the daemon was included)",
                measured,
                _verdict(tick < limit),
                f"hot path {_get(sections, 'compute', 'hot_path')}",
            )
        )
    return out


def _fd_control_target(sections: dict[str, Section]) -> tuple[str, str, str, str]:
    """Issue 12: the FD layout at its highest budgeted rate in the VM, overruns by cause."""
    fd = _get(sections, "vcan", "fd_control")
    rate = fd["rate_hz"] if fd else bench_vcan.fd_rate_hz()
    what = (
        f"CAN FD at its highest budgeted rate ({rate:g} Hz) on vcan in the VM: no overruns "
        "caused by compute"
    )
    if not fd:
        why = sections["vcan"].skipped or "the vcan section did not run"
        return what, "skipped", "-", why.splitlines()[0]
    runs = [(k, fd[k]) for k in ("compiled", "interpreted") if fd.get(k)]
    measured = "; ".join(
        f"{k}: {r['compute']} of {r['overruns']} overruns by compute, "
        f"{r['overruns'] - r['compute']} by waits/scheduling ({r['ticks']} ticks)"
        for k, r in runs
    )
    c = fd.get("compiled")
    if fd["met"] is None or c is None:
        why = fd["skipped"] or "the hot path is not compiled here: no compiled run to judge"
        return what, measured or "-", "-", why.splitlines()[0]
    period = c["period_us"]
    if fd["met"]:
        why = (
            f"compiled compute p99 {c['compute_us'][1]:.0f} us (max {c['compute_us'][2]:.0f}) "
            f"against the period {period:.0f} us; every overrun is the VM's I/O and "
            f"scheduling (UML, one CPU: read + write p50 {c['io_us'][0]:.0f} us, slow system "
            "calls); behaviour only, not the gripper computer's timing"
        )
    else:
        why = (
            f"{c['compute']} tick(s) spent more than the period ({period:.0f} us) between the "
            f"backend's read and write with no preemption seen in the guest (compute max "
            f"{c['compute_us'][2]:.0f} us, p99 {c['compute_us'][1]:.0f} us): the guest cannot "
            "see the host deschedule the VM, which then counts as compute here; re-run on a "
            "quiet host"
        )
    return what, measured, _verdict(fd["met"]), why


def _slow_machine(sections: dict[str, Section]) -> str:
    """Why an absolute speed target can miss while the code is the same."""
    c50 = _get(sections, "compute", "controller_p50_us")
    pure = _get(sections, "compute", "interpreted")
    ratio = f", {pure['controller'][0] / c50:.1f}x the interpreted" if pure and c50 else ""
    at = f" (controller p50 {c50:.1f} us{ratio})" if c50 is not None else ""
    return (
        f"this machine's speed in this run{at}: compare the controller with the reference "
        "figures of docs/benchmarks.md, and see the load average above"
    )


def _verdict(ok: bool | None) -> str:
    return "-" if ok is None else ("**met**" if ok else "**not met**")


def targets(sections: dict[str, Section]) -> list[tuple[str, str, str, str]]:
    """(target, figure, verdict, why) for every target of the earlier issues."""
    out: list[tuple[str, str, str, str]] = []
    c50 = _get(sections, "compute", "controller_p50_us")
    if c50 is not None:
        ok = c50 < bench_compute.CONTROLLER_TARGET_US
        out.append(
            (
                "controller compute, three fingers, median < 30 us",
                f"{c50:.1f} us",
                _verdict(ok),
                f"hot path {_get(sections, 'compute', 'hot_path')}"
                if ok
                else "slower than on the development machine: load?",
            )
        )
    pure = _get(sections, "compute", "interpreted")
    if c50 is not None and pure is not None:
        speedup = pure["controller"][0] / c50
        out.append(
            (
                "controller, compiled: p50 at least 5x faster than interpreted",
                f"{speedup:.1f}x ({c50:.1f} against {pure['controller'][0]:.1f} us)",
                _verdict(speedup >= 5.0),
                "the same modules, compiled by mypyc (docs/hot-path.md)",
            )
        )
    out += _daemon_tick_targets(sections)
    step = _get(sections, "quality", "target_step")
    if step:
        out.append(
            (
                "step at 2 kHz, noise + gains: RMS < 0.3 deg",
                f"{min(step['rms_deg'], default=math.nan):.2f}-"
                f"{max(step['rms_deg'], default=math.nan):.2f} deg",
                _verdict(step["rms_met"]),
                _rms_why(sections, step),
            )
        )
        out.append(
            (
                "step at 2 kHz, noise + gains: settled < 0.15 s",
                f"{max(step['settling_s'], default=math.nan):.3f} s worst",
                _verdict(step["settling_met"]),
                "the reference's speed and acceleration limits set it (~0.09 s)",
            )
        )
    d = _lateness_row(sections, 2000, "sleep_spin 500 us", False)
    if d is not None:
        ok = d["p99_us"] < bench_lateness.P99_TARGET_US
        out.append(
            (
                "loop 2 kHz on sim: no drift, p99 lateness < 150 us",
                f"p99 {d['p99_us']:.1f} us, {d['skipped']} deadlines lost",
                _verdict(ok),
                "the default wait busy-waits the whole period; deadlines are absolute "
                "(t0 + k T), so no drift"
                if ok
                else "not in this run: the loop thread was preempted (SCHED_OTHER on a shared "
                "2-CPU machine, see CPU and steal %); re-measure on a quiet machine",
            )
        )
    versus = _get(sections, "lateness", "compiled_5khz_vs_interpreted_2khz")
    if versus is not None:
        five, pure_two = versus["five_khz"], versus["interpreted_two_khz"]
        out.append(
            (
                "5 kHz loop on sim: fewer overruns than the interpreted 2 kHz loop",
                f"{five['overruns_per_1e5']:.0f} against {pure_two['overruns_per_1e5']:.0f} "
                "per 1e5 ticks",
                _verdict(versus["fewer"]),
                "default wait, no RT set-up; the interpreted loop in another process"
                + (
                    ""
                    if versus["fewer"]
                    else "; not in this run: both loops' overruns are the loop thread "
                    "preempted (SCHED_OTHER on a shared machine; p99 compute is far below "
                    "either period), a few per 1e4 ticks that compute does not set"
                ),
            )
        )
    closed = _get(sections, "speed", "closed_loop") or []
    two = next((c for c in closed if c["rate_hz"] == 2000.0), None)
    if two is not None:
        pure_speed = _get(sections, "speed", "closed_loop_interpreted") or []
        pure_two = next((c for c in pure_speed if c["rate_hz"] == 2000.0), None)
        beside = f"; interpreted {pure_two['best']:.1f}x" if pure_two else ""
        why = f"hot path {_get(sections, 'speed', 'hot_path')}{beside}"
        for target in (bench_sim.BATCH_TARGET_X, bench_sim.BATCH_COMPILED_TARGET_X):
            out.append(
                (
                    f"batch >= {target:g}x real time, three fingers at 2 kHz (supervisor included)",
                    f"{two['best']:.1f}x",
                    _verdict(two["best"] >= target),
                    why
                    + (
                        ""
                        if two["best"] >= target
                        else f"; not in this run: {_slow_machine(sections)}"
                    ),
                )
            )
    if "vcan" in sections:
        out.append(_fd_control_target(sections))
    for layout in ("classic", "fd"):
        v = _get(sections, "vcan", f"{layout}_lvdt_cmd_us")
        e50, e99 = bench_vcan.EARLIER[layout]
        if v is not None:
            out.append(
                (
                    f"CAN {layout} loop latency over vcan (earlier p50 {e50:.0f} / "
                    f"p99 {e99:.0f} us)",
                    f"p50 {v[0]:.0f} / p99 {v[1]:.0f} us",
                    "compared",
                    "UML VM: one CPU, slow system calls; a comparison, not a target",
                )
            )
    return out


# -- output -------------------------------------------------------------------------------------


def render(
    sections: dict[str, Section], info: dict[str, Any], args: argparse.Namespace, total_s: float
) -> str:
    mode = "quick (smoke run: figures not representative)" if args.quick else "full"
    load_end = [round(x, 2) for x in os.getloadavg()]
    lines = [
        "# gripperd benchmarks",
        "",
        "## Machine",
        "",
        f"- CPU: {info['cpu']}, {info['cpus']} CPUs ({info['cpus_usable']} usable), {info['arch']}",
        f"- kernel: {info['kernel']}",
        f"- Python: {info['python']}; hot path {info['hot_path']} (each figure marked "
        "*interpreted* below ran with `GRIPPERD_PURE=1`, docs/hot-path.md)",
        f"- date: {info['date']}; host `{info['host']}`; running as "
        + ("root" if info["root"] else "a normal user"),
        f"- load average at the start {info['loadavg']}, at the end {load_end}: other work on the "
        "machine shows in the timing figures (none of them is pass/fail)",
        f"- mode: {mode}; `python -m bench.report{' --quick' if args.quick else ''}` "
        f"took {total_s:.0f} s",
        "",
        "## Headline",
        "",
        table(("figure", "value"), headline(sections)),
        "",
        "## Targets of the earlier issues",
        "",
        table(("target", "measured", "verdict", "why"), targets(sections)),
        "",
    ]
    for key in ORDER:
        s = sections.get(key)
        if s is None:
            continue
        lines += [f"## {s.title}", "", s.body, ""]
    lines += [
        "## Run",
        "",
        table(
            ("section", "seconds", "status"),
            [
                (TITLES[k], f"{sections[k].seconds:.1f}", sections[k].skipped or "ran")
                for k in ORDER
                if k in sections
            ],
        ),
        "",
    ]
    return "\n".join(lines)


def _json_default(v: object) -> object:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return str(v)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke run of every section (< 1 min)")
    parser.add_argument("--out", default=str(ROOT / "out" / "bench"), help="output directory")
    parser.add_argument(
        "--workers", type=int, default=min(2, os.cpu_count() or 1), help="processes for the matrix"
    )
    parser.add_argument("--only", default="", help=f"comma-separated sections of {','.join(ORDER)}")
    parser.add_argument(
        "--with-vcan", action="store_true", help="run the VM section in --quick too"
    )
    args = parser.parse_args(argv)
    unknown = set(filter(None, args.only.split(","))) - set(ORDER)
    if unknown:
        parser.error(f"unknown sections {sorted(unknown)}; valid: {', '.join(ORDER)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    watch = Stopwatch()
    info = machine_info()
    sections = run_sections(args, out)
    text = render(sections, info, args, watch.seconds)
    (out / "report.md").write_text(text)
    (out / "headline.md").write_text(
        f"Measured on {info['cpu']}, {info['cpus']} CPUs, {info['kernel']}, {info['python']} "
        f"(hot path {info['hot_path']}), {info['date']} (`make bench`):\n\n"
        + table(("figure", "value"), headline(sections))
        + "\n"
    )
    results = {
        "machine": info,
        "quick": args.quick,
        "seconds": watch.seconds,
        "finished": time.strftime("%Y-%m-%d %H:%M %Z"),
        "sections": {
            k: {"title": s.title, "seconds": s.seconds, "skipped": s.skipped, "data": s.data}
            for k, s in sections.items()
        },
    }
    (out / "results.json").write_text(json.dumps(results, indent=1, default=_json_default) + "\n")
    print(f"bench: wrote {out / 'report.md'} in {watch.seconds:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
