"""Closed-loop quality of the shipped step at several rates, conditions and variants.

    python -m bench.bench_step [--rates 1000,2000,5000] [--scenario config/scenarios/step.yaml]

Conditions: ideal (no noise, exact coil gains) and real (LVDT noise and coil gain errors of
+-30 %, the config's defaults).  Variants: tilt / polar coordinates, integral term off / on.
Figures are per finger averaged over the three fingers, the worst finger in brackets.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from bench.common import ROOT, base_config, machine_line, table, variant
from gripperd.batch.metrics import summarize_finger
from gripperd.compose import run_scenario
from gripperd.scenario.format import load_scenario
from gripperd.schema import GripperdConfig

INTEGRAL_GAIN = 400.0


def conditions(cfg: GripperdConfig) -> dict[str, GripperdConfig]:
    return {
        "ideal": variant(cfg, hal={"sim": {"lvdt_noise_m": 0.0, "coil_gain_error_max": 0.0}}),
        "noise+gain": cfg,
    }


def measure(cfg: GripperdConfig, scenario_path: Path) -> tuple[list[object], float]:
    scenario = load_scenario(scenario_path)
    result = run_scenario(cfg, scenario)
    s = [summarize_finger(result, f) for f in range(3)]
    ts = [x.settling_time_s for x in s]
    rms = [x.rms_error_deg for x in s]
    mx = [x.max_error_deg for x in s]
    sw = [x.switching_rate_hz for x in s]

    def agg(v: list[float | None]) -> str:
        if any(x is None for x in v):
            return "not settled"
        vals = [float(x) for x in v if x is not None]
        return f"{np.mean(vals):.3f} ({max(vals):.3f})"

    return [agg(ts), agg(rms), agg(mx), f"{np.mean(sw):.0f}"], result.realtime_factor


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", default="1000,2000,5000")
    ap.add_argument("--scenario", default=str(ROOT / "config" / "scenarios" / "step.yaml"))
    args = ap.parse_args()
    base = base_config()
    rows = []
    for rate in (float(r) for r in args.rates.split(",")):
        for cond, cfg in conditions(base).items():
            for coords in ("tilt", "polar"):
                for ki in (0.0, INTEGRAL_GAIN):
                    c = variant(
                        cfg,
                        control={
                            "rate_hz": rate,
                            "coordinates": coords,
                            "integral_gain_per_s2": ki,
                        },
                    )
                    figures, rt = measure(c, Path(args.scenario))
                    rows.append(
                        [f"{rate:g}", cond, coords, "on" if ki else "off", *figures, f"{rt:.0f}x"]
                    )
    print(f"Step {Path(args.scenario).name} ({machine_line()})\n")
    print(
        "Settling to 1 deg [s], RMS and max error after settling [deg]: mean over the three "
        "fingers (worst); switching rate [Hz]; batch speed.\n"
    )
    print(
        table(
            (
                "rate Hz",
                "condition",
                "coords",
                "integral",
                "settling s",
                "RMS deg",
                "max deg",
                "switch Hz",
                "speed",
            ),
            rows,
        )
    )


if __name__ == "__main__":
    main()
