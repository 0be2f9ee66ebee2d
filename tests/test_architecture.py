"""The import layers of docs/architecture.md hold, and their check catches a breach.

``lint-imports`` (run by ``make lint``) checks the contracts of pyproject.toml; these tests
show that it passes on the tree, that it fails on a forbidden import, and, independently of
import-linter, that the module graph has no cycle and that no hal module imports gripperd.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def _lint_imports(cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache"],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def _copy_tree(dest: Path) -> None:
    for name in ("gripperd", "hal"):
        shutil.copytree(ROOT / name, dest / name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", dest)


@pytest.mark.process
def test_the_contracts_hold() -> None:
    result = _lint_imports(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout


@pytest.mark.parametrize(
    ("module", "line", "broken"),
    [
        ("hal/types.py", "import gripperd.schema", "hal is the lower layer"),
        ("gripperd/control/simplex.py", "import gripperd.loop.tick", "gripperd's layers"),
        ("hal/model/geometry.py", "import hal.sim.plant", "hal's layers"),
    ],
)
@pytest.mark.process
def test_a_forbidden_import_breaks_a_contract(
    tmp_path: Path, module: str, line: str, broken: str
) -> None:
    _copy_tree(tmp_path)
    with (tmp_path / module).open("a", encoding="utf-8") as f:
        f.write(f"\n{line}  # noqa: E402\n")
    result = _lint_imports(tmp_path)
    assert result.returncode != 0, result.stdout
    assert f"{broken}" in result.stdout
    assert "BROKEN" in result.stdout


def _cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for root in sorted(graph.modules):
        if root in index:
            continue
        work = [(root, iter(sorted(graph.find_modules_directly_imported_by(root))))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append(
                        (child, iter(sorted(graph.find_modules_directly_imported_by(child))))
                    )
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def test_the_module_graph_has_no_cycle() -> None:
    graph = grimp.build_graph("gripperd", "hal", cache_dir=None)
    assert len(graph.modules) > 100
    assert _cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle() -> None:
    graph = grimp.ImportGraph()
    for name in ("p", "p.a", "p.b", "p.c"):
        graph.add_module(name)
    graph.add_import(importer="p.a", imported="p.b")
    graph.add_import(importer="p.b", imported="p.a")
    graph.add_import(importer="p.c", imported="p.a")
    assert _cycles(graph) == [["p.a", "p.b"]]


_IMPORTS_GRIPPERD = re.compile(r"^\s*(?:from|import)\s+gripperd\b", re.M)


def test_no_hal_module_imports_gripperd() -> None:
    """What the contract says, by a plain search of the sources (TYPE_CHECKING included)."""
    offenders = [
        str(p.relative_to(ROOT))
        for p in sorted((ROOT / "hal").rglob("*.py"))
        if _IMPORTS_GRIPPERD.search(p.read_text(encoding="utf-8"))
    ]
    assert offenders == []


@pytest.mark.process
def test_gripperctl_imports_neither_numpy_nor_the_controller() -> None:
    """Finding the socket and talking to it needs neither (0.4 s of numpy at every call)."""
    code = (
        "import sys; import gripperd.gripperctl.main, gripperd.gripperctl.paths; "
        "print(sorted(m for m in sys.modules if m == 'numpy' or m.startswith("
        "('gripperd.control', 'gripperd.schema', 'hal.model'))))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    assert out.stdout.strip() == "[]"
