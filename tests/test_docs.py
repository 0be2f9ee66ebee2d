"""The documentation matches the tree, and the repository stands alone.

docs/architecture.md and docs/design.md name files and definitions that exist, and
architecture.md lists the import contracts of pyproject.toml as they are; the links of the
Markdown pages resolve; no tracked file points outside the repository, except the line that
names the optional SocketCAN VM runner ``make hil`` uses where the kernel has no vcan.
"""

from __future__ import annotations

import ast
import re
import subprocess
import tomllib
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
MAPS = ("architecture.md", "design.md")

_CODE = re.compile(r"`([^`\s]+)`")
_LINK = re.compile(r"\]\(([^)\s#]+)(?:#[^)\s]*)?\)")
_PATHLIKE = re.compile(r"^[\w.{},/-]+$")


def _expand(token: str) -> list[str]:
    """Shell-style braces: ``a/{b,c}.py`` is ``a/b.py`` and ``a/c.py``."""
    m = re.search(r"\{([^{}]*)\}", token)
    if m is None:
        return [token]
    head, tail = token[: m.start()], token[m.end() :]
    return [p for alt in m.group(1).split(",") for p in _expand(head + alt + tail)]


def _named_paths(text: str) -> set[str]:
    """Repository paths written in backticks: a token with a slash, before any ``::``."""
    paths: set[str] = set()
    for token in _CODE.findall(text):
        path = token.split("::", 1)[0]
        if "/" in path and _PATHLIKE.match(path) and "://" not in token:
            paths.update(_expand(path))
    return paths


def _named_definitions(text: str) -> set[tuple[str, str]]:
    """``file::name`` references: ``name`` a function or class, ``Class.method`` a method."""
    refs: set[tuple[str, str]] = set()
    for token in _CODE.findall(text):
        path, sep, name = token.partition("::")
        if sep and "/" in path:
            refs.add((path, name))
    return refs


def _defines(path: Path, dotted: str) -> bool:
    body: list[ast.stmt] = ast.parse(path.read_text(encoding="utf-8")).body
    for part in dotted.split("."):
        found = [
            node
            for node in body
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef)
            and node.name == part
        ]
        if not found:
            return False
        body = found[0].body
    return True


@pytest.mark.parametrize("page", MAPS)
def test_every_path_named_exists(page: str) -> None:
    paths = _named_paths((DOCS / page).read_text(encoding="utf-8"))
    assert len(paths) >= 30, sorted(paths)  # the parser sees the page's paths
    assert sorted(p for p in paths if not (ROOT / p).exists()) == []


def test_brace_expansion() -> None:
    assert _expand("hal/{a,b}/{c,d}.py") == ["hal/a/c.py", "hal/a/d.py", "hal/b/c.py", "hal/b/d.py"]
    assert _named_paths("see `hal/model/{lvdt,nothing}.py` and `hal.sim.faults`") == {
        "hal/model/lvdt.py",
        "hal/model/nothing.py",
    }


@pytest.mark.parametrize("page", MAPS)
def test_every_definition_named_exists(page: str) -> None:
    refs = _named_definitions((DOCS / page).read_text(encoding="utf-8"))
    if page == "design.md":
        assert len(refs) >= 30, sorted(refs)
    missing = [
        f"{path}::{name}"
        for path, name in sorted(refs)
        if not ((ROOT / path).is_file() and _defines(ROOT / path, name))
    ]
    assert missing == []


def test_the_definition_check_sees_a_missing_name() -> None:
    finger = ROOT / "gripperd" / "control" / "finger.py"
    assert _defines(finger, "FingerController.step")
    assert not _defines(finger, "FingerController.no_such_method")
    assert not _defines(finger, "NoSuchClass")


def _markdown_pages() -> list[Path]:
    return [ROOT / "README.md", *sorted(DOCS.glob("*.md")), ROOT / "systemd" / "README.md"]


@pytest.mark.parametrize("page", _markdown_pages(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page: Path) -> None:
    targets = [
        t for t in _LINK.findall(page.read_text(encoding="utf-8")) if not re.match(r"\w+:", t)
    ]
    assert sorted(t for t in targets if not (page.parent / t).exists()) == []


def _contracts() -> list[dict[str, Any]]:
    with (ROOT / "pyproject.toml").open("rb") as f:
        contracts: list[dict[str, Any]] = tomllib.load(f)["tool"]["importlinter"]["contracts"]
    return contracts


def _doc_layers(text: str, contract_id: str) -> list[str]:
    """The ```text block that follows the paragraph naming ``contract_id``, one layer a line."""
    m = re.search(rf"^`{re.escape(contract_id)}`[^\n]*\n\n```text\n(.*?)```", text, re.M | re.S)
    assert m is not None, f"docs/architecture.md has no layer block for {contract_id}"
    return [" | ".join(s.strip() for s in line.split("|")) for line in m.group(1).splitlines()]


def test_architecture_lists_the_import_contracts() -> None:
    text = (DOCS / "architecture.md").read_text(encoding="utf-8")
    contracts = _contracts()
    assert {c["type"] for c in contracts} == {"forbidden", "layers", "acyclic_siblings"}
    for c in contracts:
        cid = str(c["id"])
        line = re.search(rf"^`{re.escape(cid)}`.*$", text, re.M)
        assert line is not None, f"contract {cid} is not on docs/architecture.md"
        named = set(_CODE.findall(line.group(0)))
        if c["type"] == "layers":
            layers = [" | ".join(s.strip() for s in x.split("|")) for x in c["layers"]]
            assert _doc_layers(text, cid) == layers
        elif c["type"] == "forbidden":
            assert set(c["source_modules"]) | set(c["forbidden_modules"]) <= named
        else:
            assert set(c["ancestors"]) <= named


def test_the_layer_parser_reads_the_block_after_its_contract() -> None:
    text = "`a`: top\n\n```text\nx.one\nx.two |  x.three\n```\n\n`b`:\n\n```text\ny\n```\n"
    assert _doc_layers(text, "a") == ["x.one", "x.two | x.three"]
    assert _doc_layers(text, "b") == ["y"]


#: Lines of a module docstring, at most: what the module is for, and where docs/ says more.
MAX_MODULE_DOCSTRING_LINES = 12


def test_module_docstrings_are_short() -> None:
    long = []
    for package in ("gripperd", "hal"):
        for path in sorted((ROOT / package).rglob("*.py")):
            doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8")), clean=False)
            if doc is not None and len(doc.splitlines()) > MAX_MODULE_DOCSTRING_LINES:
                long.append(f"{path.relative_to(ROOT)}: {len(doc.splitlines())} lines")
    assert long == []


# What would point outside the repository: the development machines' shared directory
# (its SocketCAN VM, its notes, the seed paper's text).  Written so that this file does not
# match itself.
_OUTSIDE = re.compile(r"\.\./shared\b|DESIGN-NOTE[S]|sliding-mode-gripper-pape[r]|\"shared\"\s*/")

#: (path, line) pairs allowed to match: the optional VM runner `make hil` uses where the
#: kernel has no vcan, named once in the Makefile (``VCAN_VM``) and defaulted likewise by
#: the bench's VM section (which honours ``$VCAN_VM``).
_ALLOWED = {
    ("Makefile", r"VCAN_VM \?= \.\./shared/vcan/run-in-vcan-vm"),
    ("bench/bench_vcan.py", r'VM = Path\(os\.environ\.get\("VCAN_VM", .*"run-in-vcan-vm"\)\)\)'),
}


def _tracked_files() -> list[str]:
    try:
        out = subprocess.run(
            ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
        )
    except (OSError, subprocess.CalledProcessError) as exc:
        pytest.skip(f"not a git checkout ({exc})")
    return out.stdout.splitlines()


def _outside_references(files: list[str]) -> list[tuple[str, str]]:
    found = []
    for name in files:
        path = ROOT / name
        if not path.is_file():
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for line in text.splitlines():
            if _OUTSIDE.search(line):
                found.append((name, line.strip()))
    return found


def test_no_file_points_outside_the_repository() -> None:
    files = _tracked_files()
    assert "Makefile" in files
    assert "tests/test_docs.py" in files
    found = _outside_references(files)
    offenders = [
        f"{name}: {line}"
        for name, line in found
        if not any(name == p and re.fullmatch(rx, line) for p, rx in _ALLOWED)
    ]
    assert offenders == []
    # The VM runner is still where make hil looks for it.
    assert any(name == "Makefile" for name, _ in found)


def test_the_search_finds_what_it_looks_for() -> None:
    up = ".."  # split, so that this file does not match the search
    assert _OUTSIDE.search(f"see {up}/shared/DESIGN" + "-NOTES.md")
    assert _OUTSIDE.search('ROOT.parent / "shared"' + ' / "vcan"')
    assert _OUTSIDE.search("the paper (seed/sliding-mode-gripper" + "-paper.txt)")
    assert not _OUTSIDE.search("gripperd/daemon/shared.py: the shared memory")
