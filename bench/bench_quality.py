"""Control quality: scenarios x rates x conditions x controller variants, over seeds.

    python -m bench.bench_quality [--quick] [--workers 2] [--seeds 3] [--out DIR]

Every combination is a run of ``gripperd sweep``'s engine (``gripperd.sweep``: one sweep
per scenario over the keys of ``KEYS``, its ``results.csv`` in ``OUT/quality_sweeps/``),
that is ``gripperd simulate``'s run (the daemon's tick and supervisor on the simulated
gripper and clock, as fast as the machine allows) on ``config/sim.yaml``'s plant (coil
lag 1 ms, one tick of dead time, LVDT quantisation) with:

* scenarios: ``step`` (config/scenarios/step.yaml, (10, 0) -> (20, 60) deg, 0.6 s),
  ``circle`` (config/scenarios/circle.yaml cut to 1.5 s: the move to the start and one
  full turn at 1 turn/s), ``centre path`` (config/scenarios/centre.yaml: through alpha = 0
  and back, then a hold there, 1.2 s), ``centre hold`` (bench/scenarios/hold_centre.yaml:
  from 2 deg off to alpha = 0 and hold it there, 0.6 s);
* rates: 1, 2 and 5 kHz;
* conditions: ``ideal`` (no LVDT noise, exact coil gains), ``noise`` (LVDT noise 2 um rms),
  ``gains`` (each coil's gain drawn in [0.7, 1.3]), ``both``;
* variants: tilt or polar coordinates x SOSM, Levant or filtered-difference estimator x
  integral term off or on (``integral_gain_per_s2`` 400).

Random conditions run with several seeds (``hal.sim.seed`` draws the gains and the
noise); ``ideal`` is deterministic and runs once.  Figures per run (``gripperd.batch.metrics``):
settling to 1 deg after the last target change (the slowest finger; a run with a finger
that never settles is "not settled"); RMS error after settling (mean over the fingers)
and max error (worst finger), from 3/c after the settling instant; tracking RMS to the
reference over the whole run; switching rate (coil changes per second, mean over the
fingers); coil energy E = sum over ticks of force_fraction^2 x dt for the fired coil
[s at rated force] over the whole scenario, mean over the fingers (a voice coil
dissipates I^2 R, and the current is proportional to the force level; multiply by the
coil's dissipation at full force for joules).  Over seeds: mean (min-max).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import functools
import math
import shutil
import sys
import tempfile
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bench.common import (
    BENCH,
    ROOT,
    Section,
    Stopwatch,
    base_config,
    machine_line,
    spread,
    table,
)
from gripperd.scenario.format import Scenario, load_scenario
from gripperd.schema import GripperdConfig
from gripperd.sweep.grid import Run
from gripperd.sweep.pools import LocalPool
from gripperd.sweep.sweep import SweepSpec, execute, open_results, prepare
from gripperd.sweep.task import FINGER_FIGURES, FINGERS

#: name -> (file, duration override [s] or None)
SCENARIOS: dict[str, tuple[Path, float | None]] = {
    "step": (ROOT / "config" / "scenarios" / "step.yaml", None),
    "circle": (ROOT / "config" / "scenarios" / "circle.yaml", 1.5),
    "centre path": (ROOT / "config" / "scenarios" / "centre.yaml", None),
    "centre hold": (BENCH / "scenarios" / "hold_centre.yaml", None),
}
RATES_HZ = (1000, 2000, 5000)
NOISE_M = 2e-6
GAIN_ERROR = 0.3
#: name -> (LVDT noise rms [m], coil gain error bound)
CONDITIONS: dict[str, tuple[float, float]] = {
    "ideal": (0.0, 0.0),
    "noise": (NOISE_M, 0.0),
    "gains": (0.0, GAIN_ERROR),
    "both": (NOISE_M, GAIN_ERROR),
}
COORDINATES = ("tilt", "polar")
ESTIMATORS = ("sosm", "levant", "filtered_difference")
#: The integral term's "on" variant: the shipped configurations' value (config/sim.yaml).
INTEGRAL_GAIN = 400.0
SEEDS = (1, 2, 3)
DEFINITIONS = (
    "Definitions: *settling* to 1 deg after the last target change, the slowest finger; "
    "*RMS* (mean over the fingers) and *max* (worst finger) error of the tip direction to "
    "the target from 3/c (50 ms) after the settling instant; *tracking RMS*: to the "
    "reference, over the whole run; *switching*: coil changes per second, mean over the "
    "fingers; *energy*: sum over ticks of force_fraction^2 x dt of the fired coil, over the "
    "whole scenario, mean over the fingers [s at rated force: multiply by the coil's "
    "dissipation at full force for joules]. With no deadband the controller fires a coil "
    "every tick its sliding variable is not zero, so the energy is close to the scenario's "
    "length unless it fires none (at rest exactly on the target with ideal sensors)."
)
#: Targets of the earlier issues: the step at 2 kHz with noise and gains, in the shipped
#: configuration's variant (``shipped_variant``).
RMS_TARGET_DEG = 0.3
SETTLE_TARGET_S = 0.15


@dataclass(frozen=True, order=True)
class Case:
    """One simulation."""

    scenario: str
    rate_hz: int
    condition: str
    coordinates: str
    estimator: str
    integral: bool
    seed: int

    def key(self) -> tuple[str, int, str, str, str, bool]:
        """The row this run belongs to (every field but the seed)."""
        return (
            self.scenario,
            self.rate_hz,
            self.condition,
            self.coordinates,
            self.estimator,
            self.integral,
        )

    def cost(self) -> float:
        """Relative run time: ticks, more for polar."""
        duration = _scenario(self.scenario).duration_s
        return duration * self.rate_hz * (1.3 if self.coordinates == "polar" else 1.0)


def cases(
    scenarios: Iterable[str] = SCENARIOS,
    rates: Iterable[int] = RATES_HZ,
    conditions: Iterable[str] = CONDITIONS,
    variants: Iterable[tuple[str, str, bool]] | None = None,
    seeds: Sequence[int] = SEEDS,
) -> list[Case]:
    """The matrix: ``ideal`` with the first seed only (it draws nothing)."""
    if variants is None:
        variants = [(c, e, i) for c in COORDINATES for e in ESTIMATORS for i in (False, True)]
    variants = list(variants)
    out = []
    for sc in scenarios:
        for rate in rates:
            for cond in conditions:
                for coords, est, integral in variants:
                    for seed in seeds[:1] if cond == "ideal" else seeds:
                        out.append(Case(sc, rate, cond, coords, est, integral, seed))
    return out


@functools.cache
def _base() -> GripperdConfig:
    return base_config()


def shipped_variant() -> tuple[str, str, bool]:
    """config/sim.yaml's (coordinates, estimator, integral on) as a row of the matrix."""
    cfg = _base()
    ki = cfg.control.integral_gain_per_s2
    if ki not in (0.0, INTEGRAL_GAIN):
        raise ValueError(f"config/sim.yaml's integral gain {ki:g} is not a variant of the matrix")
    return (cfg.control.coordinates, cfg.estimator.kind, ki > 0.0)


@functools.cache
def _scenario(name: str) -> Scenario:
    path, duration = SCENARIOS[name]
    sc = load_scenario(path)
    return sc if duration is None else dataclasses.replace(sc, duration_s=duration)


#: The configuration keys the matrix sweeps (``gripperd sweep``'s grid), in a run's order.
KEYS = (
    "control.rate_hz",
    "hal.sim.lvdt_noise_m",
    "hal.sim.coil_gain_error_max",
    "control.coordinates",
    "estimator.kind",
    "control.integral_gain_per_s2",
)
CONFIG = ROOT / "config" / "sim.yaml"


def run_of(case: Case) -> Run:
    """The sweep's run of ``case``: its values as YAML texts, as on a command line."""
    noise, gain = CONDITIONS[case.condition]
    values = (
        str(case.rate_hz),
        f"{noise:.6e}",  # with a dot: YAML reads 2e-06 as a string
        f"{gain:.6e}",
        case.coordinates,
        case.estimator,
        f"{INTEGRAL_GAIN if case.integral else 0.0:g}",
    )
    return Run(values, case.seed)


def _result(case: Case, row: dict[str, Any]) -> dict[str, Any]:
    """One sweep row as this matrix's figures per finger, and the run's speed."""
    if row.get("error"):
        raise RuntimeError(f"{case}: {row['error']}")
    ff2 = _base().control.force_fraction ** 2
    ticks_s = float(row["ticks"]) / float(case.rate_hz)  # the scenario's ticks times dt
    per = {name: [row[f"f{f}_{name}"] for f in range(FINGERS)] for name in FINGER_FIGURES}
    return {
        "case": case,
        "settling_s": per["settling_time_s"],
        "rms_deg": per["rms_error_deg"],
        "max_deg": per["max_error_deg"],
        "tracking_rms_deg": per["tracking_rms_deg"],
        "switching_hz": per["switching_rate_hz"],
        "energy_s": [on * ticks_s * ff2 for on in per["coil_on_fraction"]],
        "realtime_factor": row["realtime_factor"],
        "wall_s": row["wall_s"],
    }


def run_all(todo: Sequence[Case], workers: int, out: Path) -> list[dict[str, Any]]:
    """Every case through ``gripperd sweep``'s engine (one sweep per scenario in
    ``out/<scenario>``, started afresh), on ``workers`` processes, in ``todo``'s order."""
    by_scenario: dict[str, list[Case]] = defaultdict(list)
    for case in sorted(todo, key=lambda c: -c.cost()):  # the longest first: no idle tail
        by_scenario[case.scenario].append(case)
    done: dict[Case, dict[str, Any]] = {}
    prepared = None
    with LocalPool(workers) as pool:
        for name, group in by_scenario.items():
            runs = {run_of(c): c for c in group}
            path, duration = SCENARIOS[name]
            spec = SweepSpec(
                str(CONFIG),
                (),
                str(path) if duration is None else f"{path} (cut to {duration:g} s)",
                _scenario(name),
                KEYS,
                tuple(runs),
            )
            if prepared is None or not {r.point for r in runs} <= set(prepared.configs):
                prepared = prepare(spec)  # once: the scenarios share the grid points
            directory = out / name.replace(" ", "_")
            shutil.rmtree(directory, ignore_errors=True)
            directory.mkdir(parents=True)
            results = open_results(spec, directory)
            outcome = execute(spec, prepared, results, pool)
            if outcome.interrupted:
                raise KeyboardInterrupt
            if outcome.stopped:
                raise RuntimeError(outcome.stopped)
            done.update({runs[run]: _result(runs[run], row) for run, row in results.rows.items()})
    return [done[c] for c in todo]


# -- aggregation -----------------------------------------------------------------------------------


def _none_if_any(values: Sequence[float | None], how: str) -> float | None:
    if any(v is None for v in values):
        return None
    vals = [float(v) for v in values if v is not None]
    return max(vals) if how == "max" else float(np.mean(vals))


def per_run(r: dict[str, Any]) -> dict[str, Any]:
    """One run's figures over its fingers."""
    return {
        "settled": all(v is not None for v in r["settling_s"]),
        "settling_s": _none_if_any(r["settling_s"], "max"),
        "rms_deg": _none_if_any(r["rms_deg"], "mean"),
        "max_deg": _none_if_any(r["max_deg"], "max"),
        "tracking_rms_deg": float(np.mean(r["tracking_rms_deg"])),
        "switching_hz": float(np.mean(r["switching_hz"])),
        "energy_s": float(np.mean(r["energy_s"])),
        "realtime_factor": r["realtime_factor"],
    }


FIGURES = ("settling_s", "rms_deg", "max_deg", "tracking_rms_deg", "switching_hz", "energy_s")


def aggregate(results: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows over seeds: the runs' figures, in the matrix's order."""
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = defaultdict(list)
    for r in results:
        groups[r["case"].key()].append(per_run(r))
    rows = []
    for key, runs in groups.items():
        sc, rate, cond, coords, est, integral = key
        row: dict[str, Any] = {
            "scenario": sc,
            "rate_hz": rate,
            "condition": cond,
            "coordinates": coords,
            "estimator": est,
            "integral": integral,
            "runs": len(runs),
            "settled": sum(1 for x in runs if x["settled"]),
        }
        for fig in (*FIGURES, "realtime_factor"):
            row[fig] = [x[fig] for x in runs]
        rows.append(row)
    return rows


HEADER = (
    "rate Hz",
    "condition",
    "coords",
    "estimator",
    "integral",
    "settled",
    "settling s",
    "RMS deg",
    "max deg",
    "tracking RMS deg",
    "switching Hz",
    "energy s",
)
_EST_SHORT = {"sosm": "sosm", "levant": "levant", "filtered_difference": "filt. diff."}


def scenario_table(rows: Sequence[dict[str, Any]], scenario: str) -> str:
    order = {c: i for i, c in enumerate(CONDITIONS)}
    sel = sorted(
        (r for r in rows if r["scenario"] == scenario),
        key=lambda r: (
            r["rate_hz"],
            order[r["condition"]],
            COORDINATES.index(r["coordinates"]),
            ESTIMATORS.index(r["estimator"]),
            r["integral"],
        ),
    )
    body = [
        [
            r["rate_hz"],
            r["condition"],
            r["coordinates"],
            _EST_SHORT[r["estimator"]],
            "on" if r["integral"] else "off",
            f"{r['settled']}/{r['runs']}",
            spread(r["settling_s"]),
            spread(r["rms_deg"]),
            spread(r["max_deg"]),
            spread(r["tracking_rms_deg"]),
            spread(r["switching_hz"], 4),
            spread(r["energy_s"]),
        ]
        for r in sel
    ]
    return table(HEADER, body)


def find(rows: Sequence[dict[str, Any]], **want: Any) -> dict[str, Any] | None:
    for r in rows:
        if all(r[k] == v for k, v in want.items()):
            return r
    return None


def write_csv(results: Sequence[dict[str, Any]], path: Path) -> None:
    """Every run, one line: the case and its figures over the fingers."""
    fields = [f.name for f in dataclasses.fields(Case)] + [*FIGURES, "realtime_factor"]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(fields)
        for r in results:
            c, x = r["case"], per_run(r)
            w.writerow([*dataclasses.astuple(c), *(x[f] for f in (*FIGURES, "realtime_factor"))])


def plot(rows: Sequence[dict[str, Any]], path: Path) -> bool:
    """RMS error heat maps, one per scenario: variants x (rate, condition)."""
    try:
        import matplotlib  # noqa: PLC0415 - optional

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # noqa: PLC0415
        from matplotlib.colors import LogNorm  # noqa: PLC0415
    except ImportError:
        return False
    scenarios = [s for s in SCENARIOS if any(r["scenario"] == s for r in rows)]
    rates = sorted({r["rate_hz"] for r in rows})
    conds = [c for c in CONDITIONS if any(r["condition"] == c for r in rows)]
    variants = sorted(
        {(r["coordinates"], r["estimator"], r["integral"]) for r in rows},
        key=lambda v: (COORDINATES.index(v[0]), ESTIMATORS.index(v[1]), v[2]),
    )
    cols = [(rate, c) for rate in rates for c in conds]
    fig, axes = plt.subplots(
        len(scenarios),
        1,
        figsize=(1.0 * len(cols) + 4, 0.45 * len(variants) * len(scenarios) + 2),
        squeeze=False,
    )
    for ax, sc in zip(axes[:, 0], scenarios, strict=True):
        grid = np.full((len(variants), len(cols)), np.nan)
        for r in rows:
            if r["scenario"] != sc:
                continue
            i = variants.index((r["coordinates"], r["estimator"], r["integral"]))
            j = cols.index((r["rate_hz"], r["condition"]))
            vals = [v for v in r["rms_deg"] if v is not None]
            if vals and r["settled"] == r["runs"]:
                grid[i, j] = float(np.mean(vals))
        cmap = plt.get_cmap("viridis").copy()
        cmap.set_bad("0.85")
        im = ax.imshow(grid, aspect="auto", cmap=cmap, norm=LogNorm(vmin=0.02, vmax=3.0))
        for i in range(len(variants)):
            for j in range(len(cols)):
                nan = math.isnan(grid[i, j])
                text = "x" if nan else f"{grid[i, j]:.2f}"
                color = "k" if nan else "w"
                ax.text(j, i, text, ha="center", va="center", fontsize=7, color=color)
        ax.set_xticks(
            range(len(cols)), [f"{rate // 1000} kHz\n{c}" for rate, c in cols], fontsize=7
        )
        ax.set_yticks(
            range(len(variants)),
            [f"{v[0]}, {_EST_SHORT[v[1]]}, I {'on' if v[2] else 'off'}" for v in variants],
            fontsize=7,
        )
        ax.set_title(f"{sc}: RMS error after settling [deg] (x: not measured in every run)")
        fig.colorbar(im, ax=ax, fraction=0.02)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return True


def _targets(rows: Sequence[dict[str, Any]]) -> tuple[list[str], dict[str, Any]]:
    """The earlier issues' targets, measured on the shipped configuration's variant."""
    coords, est, integral = shipped_variant()
    r = find(
        rows,
        scenario="step",
        rate_hz=2000,
        condition="both",
        coordinates=coords,
        estimator=est,
        integral=integral,
    )
    if r is None:
        return [], {}
    rms = [v for v in r["rms_deg"] if v is not None]
    settle = [v for v in r["settling_s"] if v is not None]
    settled_all = r["settled"] == r["runs"]
    rms_ok = settled_all and max(rms) < RMS_TARGET_DEG
    settle_ok = settled_all and max(settle) < SETTLE_TARGET_S
    text = [
        f"Target (step at 2 kHz, LVDT noise and coil gains +-30 %, the shipped {coords}, "
        f"{_EST_SHORT[est]}, integral {'on' if integral else 'off'}, {r['runs']} seed(s)): "
        f"RMS < {RMS_TARGET_DEG:g} deg **{'met' if rms_ok else 'not met'}** "
        f"({spread(r['rms_deg'])} deg); settled < {SETTLE_TARGET_S:g} s "
        f"**{'met' if settle_ok else 'not met'}** ({spread(r['settling_s'])} s).",
    ]
    data = {
        "rms_deg": rms,
        "settling_s": settle,
        "rms_met": rms_ok,
        "settling_met": settle_ok,
        "row": {k: r[k] for k in ("runs", "settled")},
        "variant": {"coordinates": coords, "estimator": est, "integral": integral},
    }
    return text, data


def speed_by_rate(results: Sequence[dict[str, Any]]) -> dict[int, list[float]]:
    out: dict[int, list[float]] = defaultdict(list)
    for r in results:
        if math.isfinite(r["realtime_factor"]):
            out[r["case"].rate_hz].append(r["realtime_factor"])
    return dict(out)


def settings(quick: bool) -> dict[str, Any]:
    """What the matrix covers in each mode."""
    if quick:
        coords, est, integral = shipped_variant()
        return {
            "scenarios": list(SCENARIOS),
            "rates": [2000],
            "conditions": ["ideal", "both"],
            # the shipped variant, the paper's law (integral off) and its polar coordinates
            "variants": list(
                dict.fromkeys(
                    [(coords, est, integral), (coords, est, False), ("polar", "sosm", False)]
                )
            ),
            "seeds": [1],
        }
    return {
        "scenarios": list(SCENARIOS),
        "rates": list(RATES_HZ),
        "conditions": list(CONDITIONS),
        "variants": None,
        "seeds": list(SEEDS),
    }


def section(quick: bool = False, out: Path | None = None, workers: int = 2) -> Section:
    watch = Stopwatch()
    s = settings(quick)
    todo = cases(s["scenarios"], s["rates"], s["conditions"], s["variants"], s["seeds"])
    with tempfile.TemporaryDirectory() as scratch:
        sweeps = (out if out is not None else Path(scratch)) / "quality_sweeps"
        results = run_all(todo, 1 if quick else workers, sweeps)
    rows = aggregate(results)
    durations = {name: _scenario(name).duration_s for name in s["scenarios"]}
    lines = [
        f"{len(todo)} simulations ({len(rows)} rows) through `gripperd sweep`'s engine, one "
        "sweep per scenario (`quality_sweeps/<scenario>/results.csv` beside this report), on "
        f"{1 if quick else workers} worker process(es) in {watch.seconds:.0f} s. Scenario lengths: "
        + ", ".join(f"{k} {v:g} s" for k, v in durations.items())
        + f". Seeds {s['seeds']} for the random conditions, one run for `ideal`. "
        "Each cell is the mean over seeds, (min-max) when they differ; `settled` counts "
        "the runs where every finger settled; `-` where no run gave the figure (not settled, "
        "or settled less than 3/c before the end of the scenario). Definitions below the "
        "tables and in `docs/benchmarks.md`. `python -m bench.bench_quality`; every run is "
        "in `control_quality.csv`.",
        "",
    ]
    target_text, target_data = _targets(rows)
    lines += [*target_text, ""]
    for sc in s["scenarios"]:
        lines += [f"### {sc} ({durations[sc]:g} s)", "", scenario_table(rows, sc), ""]
    lines.append(DEFINITIONS)
    plots = []
    if out is not None:
        write_csv(results, out / "control_quality.csv")
        if plot(rows, out / "control_quality.png"):
            plots.append("control_quality.png")
            lines += ["", "![RMS error per variant](control_quality.png)"]
    data: dict[str, Any] = {
        "settings": {k: v for k, v in s.items() if k != "variants"},
        "simulations": len(todo),
        "workers": 1 if quick else workers,
        "target_step": target_data,
        "speed_by_rate": {str(k): v for k, v in speed_by_rate(results).items()},
        "rows": rows,
    }
    return Section("quality", "Control quality", "\n".join(lines), data, plots, watch.seconds)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 kHz, three variants, one seed")
    parser.add_argument("--workers", type=int, default=2, help="worker processes")
    parser.add_argument("--out", default=None, help="directory for the CSV and the plot")
    args = parser.parse_args(argv)
    out = Path(args.out) if args.out else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    sec = section(args.quick, out, args.workers)
    print(f"# {sec.title} ({machine_line()})\n\n{sec.body}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
