"""The compiled hot path: which one runs, and that it computes what the sources say.

docs/hot-path.md.  The decision is tested on a tree of its own (a record, sources and a
stand-in extension); the equivalence on the real build, in two fresh processes, one of
them forced interpreted.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import json
import os
import subprocess
import sys
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hal.hot_path import HOT_PATH, PURE_ENV, RECORD_NAME, decide, install

ROOT = Path(__file__).resolve().parent.parent
SUFFIX = importlib.machinery.EXTENSION_SUFFIXES[0]
PKGS = ("hal", "hpx")  # the packages of a test tree


def _tree(tmp_path: Path, *, compiled: bool = True, tag: str | None = None) -> Path:
    """A root with ``hal/`` (the record) and one listed module ``hpx.mod``: its source,
    and in place of its extension a file that is no extension at all (importing it fails)."""
    pkg = tmp_path / "hpx"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    source = pkg / "mod.py"
    source.write_text("WHERE = 'source'\n")
    (pkg / f"mod{SUFFIX}").write_bytes(b"not an ELF file")
    digest = hashlib.sha256(source.read_bytes()).hexdigest()
    (tmp_path / "hal").mkdir()
    record = {
        "compiled": compiled,
        "reason": "" if compiled else "no C compiler (cc not found)",
        "python": tag or sys.implementation.cache_tag,
        "modules": {"hpx.mod": digest if compiled else None},
    }
    (tmp_path / "hal" / RECORD_NAME).write_text(json.dumps(record))
    (tmp_path / "hal" / f"_hot__mypyc{SUFFIX}").write_bytes(b"the shared library's stand-in")
    return tmp_path


def test_a_record_whose_sources_are_unchanged_runs_compiled(tmp_path: Path) -> None:
    state = decide(_tree(tmp_path), {}, PKGS)
    assert state.compiled
    assert state.reason == ""
    assert state.modules == ("hpx.mod",)
    assert state.describe() == "compiled (mypyc, 1 modules)"


def test_gripperd_pure_forces_the_interpreted_modules(tmp_path: Path) -> None:
    root = _tree(tmp_path)
    assert decide(root, {PURE_ENV: "0"}, PKGS).compiled
    state = decide(root, {PURE_ENV: "1"}, PKGS)
    assert not state.compiled
    assert state.describe() == "interpreted (GRIPPERD_PURE=1)"


def test_a_source_edited_since_the_build_runs_interpreted_and_names_it(tmp_path: Path) -> None:
    root = _tree(tmp_path)
    (root / "hpx" / "mod.py").write_text("WHERE = 'edited'\n")
    state = decide(root, {}, PKGS)
    assert not state.compiled
    assert state.stale
    assert state.reason.startswith("hpx/mod.py changed since the build")


def test_a_missing_extension_runs_interpreted(tmp_path: Path) -> None:
    root = _tree(tmp_path)
    (root / "hpx" / f"mod{SUFFIX}").unlink()
    assert not decide(root, {}, PKGS).compiled


@pytest.mark.parametrize(
    ("make", "reason"),
    [
        (lambda p: _tree(p, compiled=False), "not compiled at install: no C compiler"),
        (lambda p: _tree(p, tag="cpython-399"), "compiled for cpython-399"),
        (lambda p: p, "not compiled at install (no build record)"),
    ],
)
def test_what_was_not_built_for_this_python_runs_interpreted_and_says_why(
    tmp_path: Path, make: Callable[[Path], Path], reason: str
) -> None:
    root = make(tmp_path)
    state = decide(root, {}, PKGS)
    assert not state.compiled
    assert state.reason.startswith(reason)


@pytest.fixture
def importable(tmp_path: Path) -> Iterator[Path]:
    """``tmp_path`` on ``sys.path``; what a test imports or installs from it is taken back."""
    meta_path = list(sys.meta_path)
    sys.path.insert(0, str(tmp_path))
    yield tmp_path
    sys.path.remove(str(tmp_path))
    sys.meta_path[:] = meta_path
    for name in [n for n in sys.modules if n == "hpx" or n.startswith("hpx.")]:
        del sys.modules[name]


def test_the_interpreted_modules_load_from_their_sources_ahead_of_the_extension(
    importable: Path,
) -> None:
    """Without the finder the import picks the extension (and fails on the stand-in);
    with it, the source."""
    root = _tree(importable)
    with pytest.raises(ImportError):
        __import__("hpx.mod")
    del sys.modules["hpx"]
    state = install(root, {PURE_ENV: "1"}, PKGS)
    assert not state.compiled
    module = __import__("hpx.mod", fromlist=["WHERE"])
    assert module.WHERE == "source"
    assert module.__file__ == str(root / "hpx" / "mod.py")


@pytest.mark.parametrize("record", [None, "garbage{", '{"compiled": true}'])
def test_extensions_without_a_usable_record_are_not_loaded(
    importable: Path, record: str | None
) -> None:
    """No record, or one that cannot be read: whatever the extensions are, the sources run."""
    root = _tree(importable)
    path = root / "hal" / RECORD_NAME
    if record is None:
        path.unlink()
    else:
        path.write_text(record)
    state = install(root, {}, PKGS)
    assert not state.compiled
    assert state.modules == ("hpx.mod",)
    assert __import__("hpx.mod", fromlist=["WHERE"]).WHERE == "source"


def test_an_extension_the_build_did_not_make_runs_interpreted(importable: Path) -> None:
    """A module taken off the list keeps its old extension in the tree: not trusted."""
    root = _tree(importable)
    (root / "hpx" / "other.py").write_text("WHERE = 'source'\n")
    (root / "hpx" / f"other{SUFFIX}").write_bytes(b"not an ELF file")
    state = install(root, {}, PKGS)
    assert not state.compiled
    assert state.stale
    assert state.reason.startswith("hpx.other has an extension the build did not make")
    assert __import__("hpx.other", fromlist=["WHERE"]).WHERE == "source"


def test_a_stale_build_is_said_once_on_stderr(
    importable: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = _tree(importable)
    (root / "hpx" / "mod.py").write_text("WHERE = 'edited'\n")
    install(root, {}, PKGS)
    assert capsys.readouterr().err == (
        "gripperd: running the interpreted hot path: hpx/mod.py changed since the build "
        "(rebuild: make venv, or pip install -e .)\n"
    )
    assert __import__("hpx.mod", fromlist=["WHERE"]).WHERE == "edited"


# -- the real build ---------------------------------------------------------------------------
def _build_record() -> dict[str, object]:
    path = ROOT / "hal" / RECORD_NAME
    return json.loads(path.read_text()) if path.exists() else {}


def _expect_compiled() -> None:
    """The suite runs against the compiled build; only a machine without a C compiler (the
    install said so) or GRIPPERD_PURE=1 may run it interpreted."""
    if os.environ.get(PURE_ENV, "") not in ("", "0"):
        pytest.skip(f"{PURE_ENV} is set: this run checks the interpreted modules")
    if str(_build_record().get("reason", "")).startswith("no C compiler"):
        pytest.skip(f"installed without a C compiler: {HOT_PATH.reason}")


def test_the_suite_runs_the_compiled_hot_path() -> None:
    _expect_compiled()
    assert HOT_PATH.compiled, HOT_PATH.reason
    import hal.sim.plant  # noqa: PLC0415 - one listed module, as imported
    import hal.types  # noqa: PLC0415

    assert str(hal.types.__file__).endswith(SUFFIX)
    assert str(hal.sim.plant.__file__).endswith(SUFFIX)
    assert set(HOT_PATH.modules) == set(_listed())


#: The controllers compared: the shipped one, and the other coordinates, differentiators
#: and the integral term (each compiled code path at least once).
VARIANTS = {
    "shipped": [],
    "polar-levant": ["control.coordinates=polar", "estimator.kind=levant"],
    "fd-integral": ["estimator.kind=filtered_difference", "control.integral_gain_per_s2=400"],
}

_TRACES = """
import json, sys
import numpy as np
import hal
from gripperd.compose import run_scenario
from gripperd.config.settings import parse_setting
from gripperd.scenario.format import load_scenario
from gripperd.schema import load_config

variants = json.loads(sys.argv[2])
arrays = {}
for variant, settings in variants.items():
    cfg = load_config("config/sim.yaml", [parse_setting(s) for s in settings])
    for name in ("step", "circle", "centre", "open_loop"):
        r = run_scenario(cfg, load_scenario(f"config/scenarios/{name}.yaml"))
        for field in ("t_s", "tilt", "tilt_meas", "tilt_ref", "tilt_target", "coil"):
            arrays[f"{variant}.{name}.{field}"] = getattr(r, field)
np.savez(sys.argv[1], **arrays)
files = {m: sys.modules[m].__file__ for m in json.loads(sys.argv[3])}
print(json.dumps({"compiled": hal.hot_path.HOT_PATH.compiled, "files": files}))
"""


def _listed() -> list[str]:
    with (ROOT / "pyproject.toml").open("rb") as f:
        listed: list[str] = tomllib.load(f)["tool"]["gripperd"]["compiled"]
    return listed


def _traces(out: Path, pure: bool) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    env = {k: v for k, v in os.environ.items() if k != PURE_ENV}
    if pure:
        env[PURE_ENV] = "1"
    r = subprocess.run(
        [sys.executable, "-c", _TRACES, str(out), json.dumps(VARIANTS), json.dumps(_listed())],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
        check=True,
    )
    with np.load(out) as data:
        return json.loads(r.stdout), {k: data[k] for k in data.files}


@pytest.mark.process
@pytest.mark.slow
def test_compiled_and_interpreted_give_identical_traces(tmp_path: Path) -> None:
    """Every shipped scenario under three controllers, every recorded array, bit for bit
    (docs/hot-path.md says why no tolerance is needed); each process loaded every listed
    module as it says (extensions, or sources)."""
    _expect_compiled()
    compiled, fast = _traces(tmp_path / "compiled.npz", pure=False)
    interpreted, slow = _traces(tmp_path / "interpreted.npz", pure=True)
    assert compiled["compiled"]
    assert not interpreted["compiled"]
    assert all(f.endswith(SUFFIX) for f in compiled["files"].values()), compiled["files"]
    assert all(f.endswith(".py") for f in interpreted["files"].values()), interpreted["files"]
    assert fast.keys() == slow.keys()
    assert len(fast) == 3 * 4 * 6
    for key in fast:
        assert fast[key].shape == slow[key].shape, key
        assert np.array_equal(fast[key], slow[key]), key
    assert fast["shipped.circle.coil"].any()  # the runs did something
    assert not np.array_equal(fast["shipped.step.tilt"], fast["polar-levant.step.tilt"])
