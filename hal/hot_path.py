"""Which implementation of the hot path runs: compiled by mypyc at install, or interpreted.

``setup.py`` compiles the modules of pyproject.toml's ``[tool.gripperd] compiled`` into C
extensions beside their sources and writes ``hal/_hot_path.json``: what it built, and the
SHA-256 of each source it built from.  ``decide`` reads that record once, when ``hal`` is
first imported.  The extensions run only if they were built, ``GRIPPERD_PURE`` is not
``1`` and no source changed since the build (a stale extension would run code the
sources no longer say); otherwise every listed module is loaded from its source, all of
them or none, since compiled modules call each other directly.  docs/hot-path.md.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

RECORD_NAME = "_hot_path.json"
PURE_ENV = "GRIPPERD_PURE"


@dataclass(frozen=True)
class HotPath:
    """What runs: ``compiled`` and, if not, ``reason`` (for ``--version`` and ``status``)."""

    compiled: bool
    reason: str  # why the interpreted modules run; "" when compiled
    modules: tuple[str, ...]  # the modules the build covers (dotted names)
    stale: bool = False  # extensions are there, but built from other sources

    def describe(self) -> str:
        if self.compiled:
            return f"compiled (mypyc, {len(self.modules)} modules)"
        return f"interpreted ({self.reason})"


class _SourceFinder(importlib.abc.MetaPathFinder):
    """Loads the listed modules from their ``.py`` sources, ahead of their extensions."""

    def __init__(self, sources: dict[str, Path]) -> None:
        self._sources = sources

    def find_spec(
        self,
        fullname: str,
        path: Sequence[str] | None,  # noqa: ARG002 - the finder protocol's signature
        target: ModuleType | None = None,  # noqa: ARG002
    ) -> importlib.machinery.ModuleSpec | None:
        source = self._sources.get(fullname)
        if source is None:
            return None
        return importlib.util.spec_from_file_location(fullname, source)


def _source(root: Path, module: str) -> Path:
    return root.joinpath(*module.split(".")).with_suffix(".py")


def _has_extension(root: Path, module: str) -> bool:
    stem = root.joinpath(*module.split("."))
    return any(
        stem.with_name(stem.name + suffix).exists()
        for suffix in importlib.machinery.EXTENSION_SUFFIXES
    )


def _changed(root: Path, modules: dict[str, str | None]) -> list[str]:
    """The listed modules whose source is not the one their extension was built from."""
    changed = []
    for module, digest in modules.items():
        try:
            actual = hashlib.sha256(_source(root, module).read_bytes()).hexdigest()
        except OSError:
            actual = None
        if actual is None or actual != digest or not _has_extension(root, module):
            changed.append(module)
    return changed


def decide(root: Path, environ: dict[str, str] | os._Environ[str]) -> HotPath:
    """Read the build record under ``root`` (the directory holding ``hal/``) and decide."""
    try:
        entry = json.loads((root / "hal" / RECORD_NAME).read_text())
        compiled = entry["compiled"] is True
        reason = str(entry["reason"])
        modules = {str(k): (None if v is None else str(v)) for k, v in entry["modules"].items()}
        tag = str(entry["python"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return HotPath(False, "not compiled at install (no build record)", ())
    names = tuple(modules)
    if not compiled:
        return HotPath(False, f"not compiled at install: {reason}", names)
    if tag != sys.implementation.cache_tag:
        return HotPath(False, f"compiled for {tag}, this is {sys.implementation.cache_tag}", names)
    pure = environ.get(PURE_ENV, "")
    if pure not in ("", "0"):
        return HotPath(False, f"{PURE_ENV}={pure}", names)
    changed = _changed(root, modules)
    if changed:
        more = f" and {len(changed) - 1} more" if len(changed) > 1 else ""
        return HotPath(
            False,
            f"{_source(Path(), changed[0])}{more} changed since the build "
            "(rebuild: make venv, or pip install -e .)",
            names,
            stale=True,
        )
    return HotPath(True, "", names)


def install(root: Path, environ: dict[str, str] | os._Environ[str]) -> HotPath:
    """Decide, and when the interpreted modules must run, put their finder first.

    Said once on stderr when extensions are there but cannot be trusted (sources changed).
    """
    state = decide(root, environ)
    if not state.compiled and state.modules:
        sys.meta_path.insert(0, _SourceFinder({m: _source(root, m) for m in state.modules}))
        if state.stale:
            print(f"gripperd: running the interpreted hot path: {state.reason}", file=sys.stderr)
    return state


#: The decision of this process (``hal/__init__.py`` makes it before any module loads).
HOT_PATH = install(Path(__file__).resolve().parent.parent, os.environ)
