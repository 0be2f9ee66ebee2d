"""Which implementation of the hot path runs: compiled by mypyc at install, or interpreted.

``setup.py`` compiles the modules of pyproject.toml's ``[tool.gripperd] compiled`` into C
extensions beside their sources and writes ``hal/_hot_path.json``: what it built, and the
SHA-256 of each source as mypyc read it.  ``decide`` reads that record once, when ``hal``
is first imported.  The extensions run only if the record says they were built for this
Python, every source is the one they were built from, no other extension lies in the
packages, the shared library is there and ``GRIPPERD_PURE`` is not ``1``.  Otherwise every
module that has an extension is loaded from its source, all of them or none, since
compiled modules call each other directly.  docs/hot-path.md.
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
PACKAGES = ("hal", "gripperd")
#: The shared library holding the code of every compiled module (setup.py's group).
SHARED_LIBRARY = "hal._hot__mypyc"


@dataclass(frozen=True)
class HotPath:
    """What runs: ``compiled`` and, if not, ``reason`` (for ``--version`` and ``status``)."""

    compiled: bool
    reason: str  # why the interpreted modules run; "" when compiled
    modules: tuple[str, ...]  # the modules loaded from their sources when interpreted
    stale: bool = False  # extensions are there, but not those of these sources
    rebuild_helps: bool = False  # a new build may compile (make does it: Makefile)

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
        if source is None or not source.is_file():
            return None
        return importlib.util.spec_from_file_location(fullname, source)


def _source(root: Path, module: str) -> Path:
    return root.joinpath(*module.split(".")).with_suffix(".py")


def extension_modules(root: Path, packages: Sequence[str] = PACKAGES) -> set[str]:
    """Every module of the ``packages`` under ``root`` that has an extension file (the
    shared library aside): what would load compiled if nothing stood in the way."""
    found: set[str] = set()
    for package in packages:
        for directory, _, files in os.walk(root / package):
            prefix = Path(directory).relative_to(root).parts
            for name in files:
                for suffix in importlib.machinery.EXTENSION_SUFFIXES:
                    if name.endswith(suffix):
                        module = ".".join((*prefix, name[: -len(suffix)]))
                        if module != SHARED_LIBRARY:
                            found.add(module)
                        break
    return found


def _has_shared_library(root: Path) -> bool:
    stem = root.joinpath(*SHARED_LIBRARY.split("."))
    return any(
        stem.with_name(stem.name + s).is_file() for s in importlib.machinery.EXTENSION_SUFFIXES
    )


def _changed(root: Path, digests: dict[str, str | None]) -> tuple[str, str] | None:
    """The first listed module whose source is not the one its extension was built from,
    with what is wrong; None if every one is."""
    for module, digest in digests.items():
        path = _source(root, module)
        try:
            actual = hashlib.sha256(path.read_bytes()).hexdigest()
        except OSError:
            return module, "is missing"
        if actual != digest:
            return module, "changed since the build"
    return None


def _read_record(root: Path) -> dict[str, object] | None:
    try:
        entry = json.loads((root / "hal" / RECORD_NAME).read_text())
    except (OSError, ValueError):
        return None
    return entry if isinstance(entry, dict) else None


def decide(
    root: Path, environ: dict[str, str] | os._Environ[str], packages: Sequence[str] = PACKAGES
) -> HotPath:
    """Read the build record under ``root`` (the directory holding ``hal/``) and decide."""
    built = extension_modules(root, packages)
    entry = _read_record(root)
    if entry is None:
        return HotPath(False, "not compiled at install (no build record)", tuple(sorted(built)))
    try:
        compiled = entry["compiled"] is True
        reason = str(entry["reason"])
        retry = entry.get("retry") is True
        listed = entry["modules"]
        if not isinstance(listed, dict):
            raise TypeError(listed)
        digests = {str(k): (None if v is None else str(v)) for k, v in listed.items()}
        tag = str(entry["python"])
    except (KeyError, TypeError):
        why = "not compiled at install (its build record is unreadable)"
        return HotPath(False, why, tuple(sorted(built)))
    names = tuple(sorted(built | set(digests)))
    if not compiled:
        return HotPath(False, f"not compiled at install: {reason}", names, rebuild_helps=retry)
    if tag != sys.implementation.cache_tag:
        why = f"compiled for {tag}, this is {sys.implementation.cache_tag}"
        return HotPath(False, why, names, stale=True, rebuild_helps=True)
    pure = environ.get(PURE_ENV, "")
    if pure not in ("", "0"):
        return HotPath(False, f"{PURE_ENV}={pure}", names)
    rebuild = " (rebuild: make venv, or pip install -e .)"
    changed = _changed(root, digests)
    if changed is not None:
        module, what = changed
        why = f"{_source(Path(), module)} {what}{rebuild}"
        return HotPath(False, why, names, stale=True, rebuild_helps=True)
    unlisted = sorted(built - set(digests))
    missing = sorted(set(digests) - built)
    if unlisted or missing or not _has_shared_library(root):
        if unlisted:
            why = f"{unlisted[0]} has an extension the build did not make"
        elif missing:
            why = f"the extension of {missing[0]} is missing"
        else:
            why = f"the shared library {SHARED_LIBRARY} is missing"
        return HotPath(False, why + rebuild, names, stale=True, rebuild_helps=True)
    return HotPath(True, "", tuple(sorted(digests)))


def install(
    root: Path, environ: dict[str, str] | os._Environ[str], packages: Sequence[str] = PACKAGES
) -> HotPath:
    """Decide, and when the interpreted modules must run, put their finder first.

    Said once on stderr when extensions are there but cannot be trusted (stale).
    """
    state = decide(root, environ, packages)
    if not state.compiled and state.modules:
        sys.meta_path.insert(0, _SourceFinder({m: _source(root, m) for m in state.modules}))
        if state.stale:
            print(f"gripperd: running the interpreted hot path: {state.reason}", file=sys.stderr)
    return state


#: The decision of this process (``hal/__init__.py`` makes it before any module loads).
HOT_PATH = install(Path(__file__).resolve().parent.parent, os.environ)
