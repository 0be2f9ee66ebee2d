"""``--set KEY=VALUE``: a value given on the command line, checked exactly as the file's.

Each setting is grafted into the file's YAML tree before the tree is validated, so a
setting takes the same conversions, bounds and cross-key rules as the file, and a problem
with it names the option instead of a line: ``--set control.rate_hz=-5: control.rate_hz:
must be >= 100, got -5``.  VALUE is YAML (``1000``, ``sleep``, ``[1, 2]``, ``{seed: 3}``);
an empty VALUE is null.  A setting replaces the value at its key (a mapping VALUE replaces
the whole section: set its keys one by one to keep the file's others); later settings of
one key win over earlier ones and over the file.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, Final

from yaml.nodes import MappingNode, Node, ScalarNode

from gripperd.config.text import shorten
from gripperd.config.yaml_source import MAP, NULL, STR, compose
from gripperd.errors import ConfigError, ConfigProblem

OPTION: Final = "--set"
#: Longest KEY and VALUE of one setting [characters].
MAX_KEY_CHARS: Final = 200
MAX_VALUE_CHARS: Final = 10_000
#: Most settings on one command line.
MAX_SETTINGS: Final = 100

_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*$")


@dataclass(frozen=True, slots=True)
class Setting:
    """One ``--set KEY=VALUE``: the dotted ``key`` and its YAML ``text``; ``flag`` is the
    option that gave it (``gripperd sweep``'s ``--grid`` gives settings too)."""

    key: str
    text: str
    flag: str = OPTION

    @property
    def option(self) -> str:
        """How the command line said it (the source of its problems)."""
        return f"{self.flag} {self.key}={shorten(self.text, 60)}"


def _refuse(argument: str, message: str, flag: str = OPTION) -> ConfigError:
    return ConfigError([ConfigProblem(f"{flag} {shorten(argument, 80)}", None, "", message)])


def parse_setting(argument: str) -> Setting:
    """``KEY=VALUE`` as a ``Setting``, or ``ConfigError`` naming the option."""
    key, sep, text = argument.partition("=")
    key = key.strip()
    if not sep:
        raise _refuse(argument, "expected KEY=VALUE, e.g. control.rate_hz=1000")
    if len(key) > MAX_KEY_CHARS or len(text) > MAX_VALUE_CHARS:
        raise _refuse(
            argument, f"too long (KEY at most {MAX_KEY_CHARS}, VALUE {MAX_VALUE_CHARS} characters)"
        )
    if not _KEY.match(key):
        raise _refuse(argument, f"{key!r} is not a dotted key such as control.rate_hz")
    return Setting(key, text)


def graft(
    root: Node | None, setting: Setting, source: str, origins: dict[str, Setting]
) -> MappingNode:
    """``root`` (the file's tree, ``source``) with ``setting``'s value at its key.

    The mappings on the way are copied, not changed (an alias of the file may share one);
    a null section counts as an empty one.  ``origins`` gets the key paths this setting
    made or replaced, so that their problems are said of it.
    """
    try:
        value = compose(setting.text, setting.option)
    except ConfigError as exc:  # not YAML: said of the option, without a line of its own
        raise _refuse(
            f"{setting.key}={setting.text}", exc.problems[0].message, setting.flag
        ) from None
    if value is None:  # empty, or only a comment: null
        value = compose("~", setting.option)
        assert value is not None  # "~" composes to a node
    mark = value.start_mark
    top = _as_mapping(root, mark)
    if top is None:
        raise _refuse(
            f"{setting.key}={setting.text}", f"{source} is not a mapping of sections", setting.flag
        )
    parts = setting.key.split(".")
    node = top
    for depth, part in enumerate(parts[:-1]):
        here = ".".join(parts[: depth + 1])
        index = _index(node, part)
        if index is None:
            child = MappingNode(MAP, [], mark, mark)
            origins[here] = setting
            node.value.append((ScalarNode(STR, part, mark, mark), child))
        else:
            key_node, given = node.value[index]
            copy = _as_mapping(given, mark)
            if copy is None:
                by = origins.get(here)
                at = by.option if by is not None else f"{source}:{given.start_mark.line + 1}"
                raise _refuse(
                    f"{setting.key}={setting.text}",
                    f"{here} is a value, not a section ({at})",
                    setting.flag,
                )
            node.value[index] = (key_node, copy)
            child = copy
        node = child
    last = parts[-1]
    node.value = [(k, v) for k, v in node.value if not _is_key(k, last)]
    node.value.append((ScalarNode(STR, last, mark, mark), value))
    origins[setting.key] = setting
    return top


def _is_key(node: Node, name: str) -> bool:
    return isinstance(node, ScalarNode) and node.value == name


def _index(mapping: MappingNode, name: str) -> int | None:
    """The index of the last entry of ``mapping`` whose key is ``name`` (it wins)."""
    found = None
    for i, (key_node, _) in enumerate(mapping.value):
        if _is_key(key_node, name):
            found = i
    return found


def _as_mapping(node: Node | None, mark: Any) -> MappingNode | None:
    """A copy of ``node`` to change if it is a mapping, an empty one for null (or no
    node); None for anything else."""
    if node is None or (isinstance(node, ScalarNode) and node.tag == NULL):
        return MappingNode(MAP, [], mark, mark)
    if isinstance(node, MappingNode):
        return MappingNode(node.tag, list(node.value), node.start_mark, node.end_mark)
    return None


def owner(origins: dict[str, Setting], key_path: str) -> Setting | None:
    """The setting that gave ``key_path``, or a section or list holding it, if any."""
    path = key_path
    while path:
        setting = origins.get(path)
        if setting is not None:
            return setting
        cut = max(path.rfind("."), path.rfind("["))
        path = path[:cut] if cut > 0 else ""
    return None
