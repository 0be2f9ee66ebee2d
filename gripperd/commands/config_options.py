"""``--config FILE`` and ``--set KEY=VALUE``: how every subcommand that runs a configuration
takes it (``gripperd.config.settings``; config/README.md)."""

from __future__ import annotations

import argparse
from typing import Any

from gripperd.config.settings import parse_settings
from gripperd.schema import GripperdConfig, load_config

SET_HELP = (
    "set one configuration key on top of the file, checked as the file's keys are "
    "(dotted KEY, YAML VALUE, e.g. --set control.rate_hz=1000); repeatable, the last wins"
)


def add_config_options(p: Any, *, required: bool = True) -> None:
    """``--config FILE`` (``required``) and the repeatable ``--set KEY=VALUE``."""
    p.add_argument("--config", required=required, metavar="FILE", help="YAML configuration file")
    p.add_argument(
        "--set", dest="settings", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP
    )


def load_from_args(args: argparse.Namespace, path: str | None = None) -> GripperdConfig:
    """The configuration of ``--config`` (or ``path``) with its ``--set`` values."""
    return load_config(args.config if path is None else path, parse_settings(args.settings))
