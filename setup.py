"""Build hook: the hot path compiled by mypyc from the typed sources (docs/hot-path.md).

pyproject.toml holds the project; this file only adds the C extensions.  The modules of
``[tool.gripperd] compiled`` become extension modules beside their sources, in one shared
library ``hal/_hot__mypyc``; ``hal/_hot_path.json`` records what was built and from which
sources (``hal.hot_path`` checks it at import, so a source edited since the build runs
interpreted, never stale).  Without a C compiler, or with ``GRIPPERD_PURE=1`` set at
install, the package installs interpreted and the record says why.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
from pathlib import Path
from typing import Any

from setuptools import setup
from setuptools.command.build_ext import build_ext
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
RECORD = Path("hal") / "_hot_path.json"
GROUP = "hal._hot"  # the shared library: hal/_hot__mypyc.<abi>.so


def compiled_modules() -> list[str]:
    with (ROOT / "pyproject.toml").open("rb") as f:
        modules: list[str] = tomllib.load(f)["tool"]["gripperd"]["compiled"]
    return modules


def source_of(module: str) -> str:
    return module.replace(".", "/") + ".py"


def say(message: str) -> None:
    print(f"gripperd: {message}", file=sys.stderr, flush=True)


def why_interpreted() -> str:
    """Why this install cannot compile ('' if it can)."""
    if os.environ.get("GRIPPERD_PURE", "") not in ("", "0"):
        return f"GRIPPERD_PURE={os.environ['GRIPPERD_PURE']} at install"
    if sys.implementation.name != "cpython":
        return f"mypyc needs CPython, this is {sys.implementation.name}"
    compiler = (os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc").split()[0]
    if shutil.which(compiler) is None:
        return f"no C compiler ({compiler} not found)"
    if importlib.util.find_spec("mypyc") is None:
        return "mypyc is not installed in the build environment"
    return ""


def record(out_dir: Path, compiled: bool, reason: str) -> None:
    """Write the build record into the tree the package is installed from."""
    entry = {
        "compiled": compiled,
        "reason": reason,
        "python": sys.implementation.cache_tag,
        # The source each extension was built from (None: not built), by module.
        "modules": {
            m: hashlib.sha256((ROOT / source_of(m)).read_bytes()).hexdigest() if compiled else None
            for m in compiled_modules()
        },
    }
    target = out_dir / RECORD
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(entry, indent=1, sort_keys=True) + "\n")


def failure(exc: Exception) -> str:
    """A compiler failure in one line (the compiler's own output is above it in the log)."""
    if isinstance(exc, subprocess.CalledProcessError):
        cmd = exc.cmd if isinstance(exc.cmd, str) else " ".join(map(str, exc.cmd[:1]))
        return f"{cmd} exited with status {exc.returncode}"
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0][:200]}" if text else type(exc).__name__


class BuildHotPath(build_ext):
    """build_ext that falls back to the interpreted modules if the C build fails."""

    def run(self) -> None:
        out = ROOT if self.inplace else Path(self.build_lib)
        try:
            super().run()
        except Exception as exc:
            reason = f"the C build failed: {failure(exc)}"
            say(f"installing the interpreted hot path: {reason}")
            self._remove_built(out)
            record(out, False, reason)
            return
        record(out, True, "")
        say(f"hot path compiled by mypyc: {len(compiled_modules())} modules")

    def _remove_built(self, out: Path) -> None:
        """Take away what a failed build left, so that no half-built module is imported."""
        for ext in self.extensions:
            path = out / self.get_ext_filename(ext.name)
            path.unlink(missing_ok=True)


class BuildPyRecord(build_py):
    """build_py that, for an install without extensions, records why (build_ext, which
    records a compiled build, does not run when there is nothing to compile)."""

    def run(self) -> None:
        super().run()
        reason = why_interpreted()
        if reason:
            say(f"installing the interpreted hot path: {reason}")
            record(ROOT if self.editable_mode else Path(self.build_lib), False, reason)


def extensions() -> list[Any]:
    if why_interpreted():
        return []
    from mypyc.build import mypycify  # noqa: PLC0415 - there only where it compiles

    # mypy checks the compiled modules as `make typecheck` does; what they import is only
    # read (its own check is `make typecheck`'s, with the test extra's stubs), and the
    # cache stays in build/, apart from the development tree's.
    mypy_options = ["--follow-imports=silent", "--cache-dir=build/mypy_cache"]
    return mypycify(
        [*mypy_options, *(source_of(m) for m in compiled_modules())],
        opt_level="3",
        group_name=GROUP,
    )


setup(ext_modules=extensions(), cmdclass={"build_ext": BuildHotPath, "build_py": BuildPyRecord})
