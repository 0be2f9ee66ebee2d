"""``--config FILE`` and ``--set KEY=VALUE``: how every subcommand that runs a configuration
takes it (``gripperd.config.settings``; config/README.md)."""

from __future__ import annotations

import argparse
import hashlib
from pathlib import Path
from typing import Any

from gripperd.config.settings import MAX_SETTINGS, Setting, owner, parse_setting
from gripperd.errors import ConfigError, GripperdError
from gripperd.schema import GripperdConfig, load_config

SET_HELP = (
    "set one configuration key on top of the file, checked as the file's keys are "
    "(dotted KEY, YAML VALUE, e.g. --set control.rate_hz=1000); repeatable, the last wins"
)


def _setting(argument: str) -> Setting:
    """argparse's type for ``--set``: a malformed one is a usage error (exit status 2)."""
    try:
        return parse_setting(argument)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(exc.problems[0].message) from None


def add_config_options(p: Any, *, required: bool = True) -> None:
    """``--config FILE`` (``required``) and the repeatable ``--set KEY=VALUE``."""
    p.add_argument("--config", required=required, metavar="FILE", help="YAML configuration file")
    p.add_argument(
        "--set",
        dest="settings",
        action="append",
        default=[],
        type=_setting,
        metavar="KEY=VALUE",
        help=SET_HELP,
    )


def load_from_args(args: argparse.Namespace, path: str | None = None) -> GripperdConfig:
    """The configuration of ``--config`` (or ``path``) with its ``--set`` values."""
    settings: list[Setting] = args.settings
    if len(settings) > MAX_SETTINGS:
        raise GripperdError(f"--set: at most {MAX_SETTINGS} settings, got {len(settings)}")
    return load_config(args.config if path is None else path, settings)


def config_digest(args: argparse.Namespace, path: str | None = None) -> str:
    """SHA-256 of the configuration file (``--config``, or ``path``) and the ``--set``
    values (the calibration file records what it was measured with)."""
    digest = hashlib.sha256(Path(args.config if path is None else path).read_bytes())
    for text in settings_text(args):
        digest.update(b"\0" + text.encode())
    return digest.hexdigest()


def settings_text(args: argparse.Namespace) -> list[str]:
    """The ``--set`` of the command line as ``KEY=VALUE`` (for logs and summaries)."""
    return [setting.option.removeprefix("--set ") for setting in args.settings]


def source_of(args: argparse.Namespace, key: str) -> str:
    """Where ``key``'s value came from: the last ``--set`` of it (or of a section holding
    it), else the file."""
    setting = owner({s.key: s for s in args.settings}, key)  # later settings win
    return str(args.config) if setting is None else setting.option
