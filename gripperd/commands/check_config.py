"""``gripperd check-config --config FILE``: validate a configuration, print what it would run.

``--config`` as in every other subcommand; the positional ``FILE`` of earlier versions is
kept, so scripts that use it go on working (giving both is a usage error).
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from gripperd.commands.config_options import add_config_options, load_from_args, settings_text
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
    f, c, r = cfg.finger, cfg.control, cfg.reference
    accel = f.coil_acceleration_rad_s2 * c.force_fraction
    offset = accel * c.period_s / c.c_per_s
    est = cfg.estimator
    lines = [
        f"backend        {cfg.hal.backend} (read timeout {cfg.hal.read_timeout_s * 1e3:g} ms)",
        f"loop           {c.rate_hz:g} Hz (period {c.period_s * 1e6:.0f} us), sleep "
        f"strategy {cfg.loop.sleep}",
        f"hot path       {HOT_PATH.describe()} (docs/hot-path.md)",
        f"controller     simplex sliding mode, {c.coordinates} coordinates, c = {c.c_per_s:g} 1/s, "
        f"integral {'off' if c.integral_gain_per_s2 == 0 else f'{c.integral_gain_per_s2:g} 1/s^2'}"
        f", LVDT inverse {c.lvdt_inverse}",
        f"estimator      {est.kind}"
        + (f", input filter {cfg.input_filter.cutoff_hz:g} Hz" if cfg.input_filter.enabled else ""),
        f"finger         I1 = {f.inertia_kgm2:.3e} kg m^2, d F = {f.coil_torque_nm:.3f} N m, "
        f"coil acceleration {accel:.0f} rad/s^2",
        f"envelope       alpha <= {r.max_alpha_deg:g} deg (holdable up to "
        f"{math.degrees(f.max_alpha_for_authority_rad()):.1f} deg)",
        f"reference      <= {r.max_speed_rad_s:g} rad/s, <= {r.max_accel_rad_s2:g} rad/s^2",
        f"expected offset of order (dF/I1) Ts / c = {math.degrees(offset):.3f} deg "
        "(sampled switching; docs/design.md)",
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


def handle(args: argparse.Namespace) -> int:
    if (args.config is None) == (args.file is None):
        args.parser.error("give the configuration file once: --config FILE")  # exits 2
    path = args.config if args.config is not None else args.file
    cfg = load_from_args(args, path)
    given = settings_text(args)
    print(f"{path}{' with --set ' + ', '.join(given) if given else ''}: valid")
    for line in describe(cfg):
        print(f"  {line}")
    return EXIT_OK
