"""The layer order of docs/architecture.md, held by walking every module's imports (``ast``,
function-level imports included): an import of a package of the same or a higher rank fails, and
so does any import cycle between modules."""

from __future__ import annotations

import ast
import re
from collections import defaultdict
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "egopose"
DOC = Path(__file__).resolve().parents[1] / "docs" / "architecture.md"
MAX_LINES = 500


def layer_ranks() -> dict[str, int]:
    """The rank table of docs/architecture.md: ``| 3 | `motion`, `features` |`` rows."""
    ranks: dict[str, int] = {}
    for line in DOC.read_text().splitlines():
        m = re.match(r"^\|\s*(\d+)\s*\|(.*)\|\s*$", line)
        if m:
            for name in re.findall(r"`([a-z_]+)`", m.group(2)):
                ranks[name] = int(m.group(1))
    return ranks


def module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports_of(path: Path) -> list[tuple[str, int]]:
    """(absolute module name, line) of every import in a file, at any depth."""
    return imports_in(path.read_text(), module_name(path), path.name == "__init__.py")


def imports_in(source: str, mod: str, is_package: bool) -> list[tuple[str, int]]:
    package = mod.split(".") if is_package else mod.split(".")[:-1]
    out: list[tuple[str, int]] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            out.append((name, node.lineno))
            out += [(f"{name}.{a.name}", node.lineno) for a in node.names]
    return out


def all_modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(SRC.rglob("*.py"))}


def top_package(mod: str) -> str:
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_every_package_has_a_rank() -> None:
    ranks = layer_ranks()
    assert len(ranks) >= 15, "docs/architecture.md lost its rank table"
    tops = {top_package(m) for m in all_modules()} - {""}
    assert tops - set(ranks) == set(), "packages missing from docs/architecture.md"
    assert set(ranks) - tops == set(), "docs/architecture.md names packages that do not exist"


def test_imports_point_down() -> None:
    ranks = layer_ranks()
    bad = []
    for mod, path in all_modules().items():
        here = top_package(mod)
        if not here:
            continue
        for name, line in imports_of(path):
            if not name.startswith("egopose."):
                continue
            there = top_package(name)
            if there != here and there in ranks and ranks[there] >= ranks[here]:
                bad.append(f"{path.relative_to(SRC.parent)}:{line}: {here} imports {name}")
    assert bad == [], "imports against docs/architecture.md:\n" + "\n".join(bad)


def test_no_import_cycles() -> None:
    mods = all_modules()
    edges: dict[str, set[str]] = defaultdict(set)
    for mod, path in mods.items():
        for name, _ in imports_of(path):
            if name in mods and name != mod and not mod.startswith(name + "."):
                edges[mod].add(name)
    # Tarjan's strongly connected components, iteratively.
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    for root in mods:
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    cycles.append(sorted(comp))
    assert cycles == [], f"import cycles: {cycles}"


def test_the_checker_sees_function_level_and_relative_imports() -> None:
    src = "import numpy\ndef f():\n    from egopose.runtime import x\n    from ..data import y\n"
    names = imports_in(src, "egopose.camera.rig", is_package=False)
    assert names == [
        ("numpy", 1),
        ("egopose.runtime", 3),
        ("egopose.runtime.x", 3),
        ("egopose.data", 4),
        ("egopose.data.y", 4),
    ]


@pytest.mark.parametrize("path", sorted(SRC.rglob("*.py")), ids=lambda p: str(p.relative_to(SRC)))
def test_modules_stay_small(path: Path) -> None:
    n = len(path.read_text().splitlines())
    assert n <= MAX_LINES, f"{path.relative_to(SRC.parent)} has {n} lines (> {MAX_LINES}): split it"
