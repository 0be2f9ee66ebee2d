"""The Makefile's two commands: ``make run`` installs what ``gripperd run`` needs, no more.

``make run`` installed the test and plot extras (469 MB, 41 packages, against 104 MB and
10 for the daemon's own dependencies; issue 10).  ``make -n`` prints what a fresh machine
would run, without running it.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
pytestmark = [
    pytest.mark.process,
    pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed"),
]


def _plan(target: str, venv: Path) -> list[str]:
    r = subprocess.run(
        ["make", "-n", "--no-print-directory", f"VENV={venv}", target],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
        check=True,
    )
    return r.stdout.splitlines()


def test_make_run_on_a_fresh_machine_installs_no_extras(tmp_path: Path) -> None:
    plan = _plan("run", tmp_path / "venv")
    installs = [line for line in plan if " -m pip install " in line]
    assert installs[1].endswith("pip install --quiet -e .")  # compiles the hot path
    # ... and recompiles only where that can help (a source edited since), never here.
    assert installs[2].startswith("if ")
    assert "--no-deps -e ." in installs[2]
    assert not any("optional-dependencies" in line for line in installs), installs  # no extras
    assert f"{tmp_path / 'venv'}/bin/gripperd --version" in plan  # says what runs
    assert plan[-1] == f"exec {tmp_path / 'venv'}/bin/gripperd run --config config/sim.yaml"


def test_make_test_on_a_fresh_machine_installs_the_test_extras(tmp_path: Path) -> None:
    plan = _plan("test", tmp_path / "venv")
    assert plan[0] == f"python3 -m venv {tmp_path / 'venv'}"
    # pip, the package once (its install compiles the hot path), then the extras'
    # requirements alone, read from pyproject.toml, so that nothing compiles twice.  (The
    # plan goes on with what `make hil` would do on a fresh machine.)
    installs = [line for line in plan if " -m pip install " in line][:3]
    assert installs[1].endswith("pip install --quiet -e .")
    assert "optional-dependencies" in installs[2]
    assert '["test"]' in installs[2]
    assert any(line.endswith("/bin/mypy") for line in plan)


def test_make_run_after_make_test_installs_nothing(tmp_path: Path) -> None:
    venv = tmp_path / "venv"
    venv.mkdir()
    for stamp in (".installed-run", ".installed", ".compiled"):
        (venv / stamp).touch()  # newer than pyproject.toml and every source: up to date
    assert _plan("run", venv) == [f"exec {venv}/bin/gripperd run --config config/sim.yaml"]
