"""Build hook: the hot path compiled by mypyc from the typed sources (docs/hot-path.md).

pyproject.toml holds the project; this file only adds the C extensions.  The modules of
``[tool.gripperd] compiled`` become extension modules beside their sources, in one shared
library ``hal/_hot__mypyc``; ``hal/_hot_path.json`` records what was built and the SHA-256
of each source as mypyc read it (``hal.hot_path`` checks it at import, so a source edited
since runs interpreted, never stale).  Without a C compiler or Python's headers, when
mypyc or the C build fails, or with ``GRIPPERD_NO_COMPILE=1``, the package installs
interpreted and the record says why.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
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
NO_COMPILE_ENV = "GRIPPERD_NO_COMPILE"
#: The setup.py commands that build (the others, egg_info for the metadata, do not compile).
BUILDING = {"build", "build_ext", "bdist_wheel", "editable_wheel", "develop", "install"}


def compiled_modules() -> list[str]:
    with (ROOT / "pyproject.toml").open("rb") as f:
        modules: list[str] = tomllib.load(f)["tool"]["gripperd"]["compiled"]
    return modules


def source_of(module: str) -> str:
    return module.replace(".", "/") + ".py"


def say(message: str) -> None:
    print(f"gripperd: {message}", file=sys.stderr, flush=True)


def why_not_here() -> str:
    """Why this machine or this install cannot compile ('' if it can): no build retries."""
    if os.environ.get(NO_COMPILE_ENV, "") not in ("", "0"):
        return f"{NO_COMPILE_ENV}={os.environ[NO_COMPILE_ENV]} at install"
    if sys.implementation.name != "cpython":
        return f"mypyc needs CPython, this is {sys.implementation.name}"
    compiler = (os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc").split()[0]
    if shutil.which(compiler) is None:
        return f"no C compiler ({compiler} not found)"
    headers = Path(sysconfig.get_paths()["include"]) / "Python.h"
    if not headers.is_file():
        return f"no Python headers ({headers} not found: python3-dev)"
    if importlib.util.find_spec("mypyc") is None:
        return "mypyc is not installed in the build environment"
    return ""


class Plan:
    """What this run of setup.py builds: filled by ``extensions``."""

    reason = ""  # why the interpreted modules install ('' when compiling)
    retry = False  # whether another build may compile (a failure, not the machine)
    digests: dict[str, str] = {}  # noqa: RUF012 - one plan per process


def record(out_dir: Path, compiled: bool) -> None:
    """Write the build record into the tree the package is installed from, atomically."""
    entry = {
        "compiled": compiled,
        "reason": Plan.reason,
        "retry": Plan.retry,
        "python": sys.implementation.cache_tag,
        # The source each extension was built from (None: not built), by module.
        "modules": {m: Plan.digests.get(m) if compiled else None for m in compiled_modules()},
    }
    target = out_dir / RECORD
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_suffix(".json.partial")
    partial.write_text(json.dumps(entry, indent=1, sort_keys=True) + "\n")
    os.replace(partial, target)


def failure(exc: BaseException) -> str:
    """A compiler failure in one line (the compiler's own output is above it in the log)."""
    if isinstance(exc, subprocess.CalledProcessError):
        cmd = exc.cmd if isinstance(exc.cmd, str) else " ".join(map(str, exc.cmd[:1]))
        return f"{cmd} exited with status {exc.returncode}"
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0][:200]}" if text else type(exc).__name__


def remove_extensions(out_dir: Path, keep: set[str]) -> None:
    """Take away extension files of modules not in ``keep`` (a failed build's, or those of
    modules no longer listed), so that none of them is imported."""
    for package in ("hal", "gripperd"):
        for path in (out_dir / package).rglob("*"):
            for suffix in importlib.machinery.EXTENSION_SUFFIXES:
                if path.name.endswith(suffix):
                    module = ".".join(path.relative_to(out_dir).parts)[: -len(suffix)]
                    if module not in keep:
                        path.unlink()
                    break


class BuildHotPath(build_ext):
    """build_ext that falls back to the interpreted modules if the C build fails."""

    def run(self) -> None:
        out = ROOT if self.inplace else Path(self.build_lib)
        if Plan.reason or not self.extensions:  # e.g. `setup.py build_ext` after mypy failed
            Plan.reason = Plan.reason or "nothing to compile"
            say(f"installing the interpreted hot path: {Plan.reason}")
            remove_extensions(out, set())
            record(out, False)
            return
        try:
            super().run()
        except Exception as exc:  # any compiler failure: install interpreted
            Plan.reason, Plan.retry = f"the C build failed: {failure(exc)}", True
            say(f"installing the interpreted hot path: {Plan.reason}")
            remove_extensions(out, set())
            record(out, False)
            return
        remove_extensions(out, {*compiled_modules(), f"{GROUP}__mypyc"})
        record(out, True)
        say(f"hot path compiled by mypyc: {len(compiled_modules())} modules")


class BuildPyRecord(build_py):
    """build_py that, for an install without extensions, records why (build_ext, which
    records a compiled build, does not run when there is nothing to compile)."""

    def run(self) -> None:
        super().run()
        if Plan.reason:
            say(f"installing the interpreted hot path: {Plan.reason}")
            out = ROOT if self.editable_mode else Path(self.build_lib)
            remove_extensions(out, set())
            record(out, False)


def extensions() -> list[Any]:
    """mypyc's extensions, when this run builds and the machine can compile."""
    if not BUILDING & set(sys.argv[1:]):
        return []
    Plan.reason = why_not_here()
    if Plan.reason:
        return []
    from mypyc.build import mypycify  # noqa: PLC0415 - there only where it compiles

    modules = compiled_modules()
    # The sources as mypyc reads them now: an edit during the build then shows as stale.
    Plan.digests = {
        m: hashlib.sha256((ROOT / source_of(m)).read_bytes()).hexdigest() for m in modules
    }
    # mypy checks the compiled modules as `make typecheck` does; what they import is only
    # read (its own check is `make typecheck`'s, with the test extra's stubs), and the
    # cache stays in build/, apart from the development tree's.
    mypy_options = ["--follow-imports=silent", "--cache-dir=build/mypy_cache"]
    try:
        built: list[Any] = mypycify(
            [*mypy_options, *(source_of(m) for m in modules)], opt_level="3", group_name=GROUP
        )
    except (SystemExit, Exception) as exc:  # mypy's errors are printed above; it exits
        what = (
            "mypy found errors in the hot path's sources"
            if isinstance(exc, SystemExit)
            else failure(exc)
        )
        Plan.reason, Plan.retry = f"mypyc could not compile: {what}", True
        return []
    for ext in built:
        # The same arithmetic as the interpreter's: no fused multiply-add (docs/hot-path.md).
        ext.extra_compile_args.append("-ffp-contract=off")
    return built


setup(ext_modules=extensions(), cmdclass={"build_ext": BuildHotPath, "build_py": BuildPyRecord})
