"""``gripperd check-config --config FILE``: validate a configuration, print what it would run.

``--config`` as in every other subcommand; the positional ``FILE`` of earlier versions is
kept, so scripts that use it go on working (giving both is a usage error).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Iterable
from typing import Any

from gripperd import compose
from gripperd.calibration.store import CalibrationStore
from gripperd.commands.config_options import (
    add_config_options,
    config_digest,
    load_from_args,
    settings_text,
)
from gripperd.control.gripper import coil_levels, weakest_torque_fraction
from gripperd.errors import EXIT_CONFIG, EXIT_OK, EXIT_USAGE
from gripperd.schema import GripperdConfig
from hal.can.config import describe_budget
from hal.hot_path import HOT_PATH


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "check-config",
        help="validate a configuration file and print what it would run",
        description="Validate the file (types, bounds, unknown keys, the rules between keys, "
        "the controller's authority) and print the set-up it describes.  Exit status 0 if "
        f"valid, {EXIT_CONFIG} (EX_CONFIG) if not, {EXIT_USAGE} on a usage error.",
        epilog="Example: gripperd check-config --config config/sim.yaml "
        "(the positional form, gripperd check-config config/sim.yaml, works too)",
    )
    add_config_options(p, required=False)
    p.add_argument("file", nargs="?", metavar="FILE", help="the same, as a positional argument")
    p.set_defaults(handler=handle, parser=p)


def describe(cfg: GripperdConfig) -> list[str]:
    """Human-readable lines: what this configuration runs, with derived figures."""
    c, r = cfg.control, cfg.reference
    accel = cfg.coil_acceleration_rad_s2
    offset = accel * c.period_s / c.c_per_s
    est = cfg.estimator
    integral = (
        "integral off (the paper's law)"
        if c.integral_gain_per_s2 == 0
        else f"integral {c.integral_gain_per_s2:g} 1/s^2 (0: the paper's law)"
    )
    lines = [
        f"backend        {cfg.hal.backend} (read timeout {cfg.hal.read_timeout_s * 1e3:g} ms)",
        f"loop           {c.rate_hz:g} Hz (period {c.period_s * 1e6:.0f} us), sleep "
        f"strategy {cfg.loop.sleep}",
        f"hot path       {HOT_PATH.describe()} (docs/hot-path.md)",
        f"controller     simplex sliding mode, {c.coordinates} coordinates, c = {c.c_per_s:g} 1/s, "
        f"{integral}, LVDT inverse {c.lvdt_inverse}",
        f"estimator      {est.kind}"
        + (f", input filter {cfg.input_filter.cutoff_hz:g} Hz" if cfg.input_filter.enabled else ""),
        *finger_lines(cfg),
        f"envelope       alpha <= {r.max_alpha_deg:g} deg (holdable up to "
        f"{math.degrees(_holdable_rad(cfg)):.1f} deg)",
        f"reference      <= {r.max_speed_rad_s:g} rad/s, <= {r.max_accel_rad_s2:g} rad/s^2",
        f"expected offset of order (dF/I1) Ts / c = {math.degrees(offset):.3f} deg "
        + (
            "(sampled switching; docs/design.md)"
            if c.integral_gain_per_s2 == 0
            else "without the integral term, which removes most of it (docs/design.md)"
        ),
    ]
    if cfg.hal.backend == "can":
        lines += describe_budget(cfg.hal.can, c.rate_hz)
    if cfg.hal.backend == "sim":
        s = cfg.hal.sim
        if s.coil_gain_errors is None:
            gains = f"seed {s.seed}, coil gain error +-{s.coil_gain_error_max * 100:g} %"
        else:  # explicit gains: the seed draws none
            per_finger = "; ".join(" ".join(f"{g:g}" for g in f) for f in s.coil_gain_errors)
            gains = f"seed {s.seed}, coil gains {per_finger} (explicit, per finger)"
        lines.append(
            f"sim            {gains}, lag {s.actuator_lag_s * 1e3:g} ms, dead time "
            f"{s.dead_time_ticks} tick(s), LVDT noise {s.lvdt_noise_m * 1e6:g} um rms"
        )
        for i, built in enumerate(s.fingers):  # the plant as built, unlike the configuration
            if built.describe():
                lines.append(f"sim finger {i}   as built: {built.describe()}")
    return lines


def _holdable_rad(cfg: GripperdConfig) -> float:
    """The tilt every finger can hold on its weakest coil (the authority check's)."""
    c = cfg.control
    return min(
        p.max_alpha_for_authority_rad(
            weakest_torque_fraction(c.force_fraction, s.coil_gains, c.coil_compensation)
        )
        for p, s in zip(cfg.finger_params, cfg.setups, strict=True)
    )


def finger_lines(cfg: GripperdConfig) -> list[str]:
    """What each finger gets: its parameters (``finger:`` with ``fingers:``), its channel
    maps, its LVDT calibration and its coil levels."""
    c = cfg.control
    levels = coil_levels(c.force_fraction, [s.coil_gains for s in cfg.setups])
    lines = []
    for n, (f, s) in enumerate(zip(cfg.finger_params, cfg.setups, strict=True)):
        accel = f.coil_acceleration_rad_s2 * c.force_fraction
        lines.append(
            f"finger {n}       I1 = {f.inertia_kgm2:.3e} kg m^2, d F = {f.coil_torque_nm:.3f} N m, "
            f"k = {f.bending_stiffness_nm_per_rad:g} N m/rad, b = {f.damping_nms_per_rad:g} "
            f"N m s/rad, coil acceleration {accel:.0f} rad/s^2"
        )
        fired = levels[4 * n + 1 : 4 * n + 4] if c.coil_compensation else [c.force_fraction] * 3
        offsets_um = _floats(x * 1e6 for x in s.lvdt_offset_m)
        lines.append(
            f"                 bellows 1 2 3: coil channels {_ints(s.coil_channels)}, LVDT "
            f"channels {_ints(s.lvdt_channels)} signs {_ints(s.lvdt_signs, sign=True)}, "
            f"LVDT gains {_floats(s.lvdt_gain)}, offsets {offsets_um} um, "
            f"coil gains {_floats(s.coil_gains)}, levels {_floats(fired)}"
        )
    return lines


def _ints(values: Iterable[int], *, sign: bool = False) -> str:
    return " ".join(f"{v:+d}" if sign else f"{v:d}" for v in values)


def _floats(values: Iterable[float]) -> str:
    return " ".join(f"{v:.3g}" for v in values)


def calibration_line(cfg: GripperdConfig, store: CalibrationStore) -> str:
    """Which calibration gripperd run would start with (the finger lines include it)."""
    if store.in_force is not None:
        line = f"calibration    {store.path}: {store.in_force.describe()}"
        measured_with = store.in_force.calibration.config_sha256
        if store.config_sha256 and measured_with and measured_with != store.config_sha256:
            line += "; measured with another version of this configuration"
        return line
    if not cfg.calibration.load:
        return f"calibration    not loaded (calibration.load: false; the file is {store.path})"
    return f"calibration    none yet ({store.path}: gripperctl calibrate writes it)"


def handle(args: argparse.Namespace) -> int:
    if (args.config is None) == (args.file is None):
        args.parser.error("give the configuration file once: --config FILE")  # exits 2
    path = args.config if args.config is not None else args.file
    cfg, calibration = compose.calibrated(load_from_args(args, path), config_digest(args, path))
    given = settings_text(args)
    print(f"{path}{' with --set ' + ', '.join(given) if given else ''}: valid")
    for line in [*describe(cfg), calibration_line(cfg, calibration)]:
        print(f"  {line}")
    return EXIT_OK
