"""Which control socket gripperctl talks to.

In order: ``--socket PATH``; the environment variable ``GRIPPERD_SOCKET``;
``control_socket.path`` of ``--config FILE`` or, when it exists, of the installed
configuration ``/etc/gripperd/gripperd.yaml``; else ``/run/gripperd/control.sock``.

Only the ``control_socket`` section is read, with gripperd's own loader
(``load_file_section``), so gripperctl does not import the controller the whole schema
pulls in.  A section that loader refuses (a key this version does not know, say) is read as
plain YAML for the one key ``control_socket.path``: gripperctl only needs to know where the
socket is, the daemon validates the rest.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import yaml

from gripperd.config.loader import load_file_section
from gripperd.errors import GripperdError
from gripperd.gripperctl.errors import UsageError
from gripperd.protocol.config import ControlSocketConfig

ENV_SOCKET: Final = "GRIPPERD_SOCKET"
INSTALLED_CONFIG: Final = Path("/etc/gripperd/gripperd.yaml")
DEFAULT_SOCKET: Final = "/run/gripperd/control.sock"


@dataclass(frozen=True, slots=True)
class SocketPath:
    """A socket path and a few words on where it came from (for error messages)."""

    path: str
    source: str


def resolve_socket(
    socket_arg: str | None,
    config_arg: str | None,
    environ: Mapping[str, str] | None = None,
    installed_config: Path = INSTALLED_CONFIG,
) -> SocketPath:
    """The socket to use, by the rules of this module's docstring.

    An explicit ``--config`` that cannot be read or has no usable path is a ``UsageError``;
    the installed configuration is only a default, so a problem with it falls through to
    ``DEFAULT_SOCKET`` (and is named in ``source``).
    """
    env = os.environ if environ is None else environ
    if socket_arg:
        return SocketPath(socket_arg, "from --socket")
    if env.get(ENV_SOCKET):
        return SocketPath(env[ENV_SOCKET], f"from {ENV_SOCKET}")
    if config_arg:
        path = socket_from_config(Path(config_arg))
        if path is None:
            return SocketPath(DEFAULT_SOCKET, f"the default: {config_arg} sets no socket path")
        return SocketPath(path, f"control_socket.path in {config_arg}")
    if installed_config.exists():
        try:
            path = socket_from_config(installed_config)
        except UsageError as exc:
            return SocketPath(DEFAULT_SOCKET, f"the default; {exc}")
        if path is not None:
            return SocketPath(path, f"control_socket.path in {installed_config}")
    return SocketPath(DEFAULT_SOCKET, "the default")


def socket_from_config(path: Path) -> str | None:
    """``control_socket.path`` of the configuration file ``path`` (None: not set)."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"cannot read the configuration {path}: {exc.strerror or exc}") from None
    try:
        section = load_file_section(ControlSocketConfig, path, "control_socket")
    except GripperdError:
        return _raw_socket_path(path, text)  # refused by this version: read the one key
    return None if section is None else section.path


def _raw_socket_path(path: Path, text: str) -> str | None:
    try:
        data: Any = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise UsageError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        return None
    section = data.get("control_socket")
    if section is None:
        return None
    value = section.get("path") if isinstance(section, dict) else None
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise UsageError(f"{path}: control_socket.path must be a path, got {value!r}")
    return value
